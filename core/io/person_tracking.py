"""Pick one person per frame out of multi-person detections (OpenPose, COCO results).

Tracking works on *detected* keypoints (finite, confidence > 0), whatever ``min_confidence`` the
reader later applies, so that a person whose points are all weak in some frame is still followed
and its (then invisible) points are still delivered.  Rule (:func:`track_person`):

1. The track starts in the first frame that has a person with at least two detected keypoints,
   on the person with the largest ``size * mean confidence`` (size = diagonal of the bounding box
   of the detected keypoints, mean confidence over all keypoints): the largest, most confident
   person, normally the one the camera is filming.
2. In every later frame the person nearest to the track is taken: the median distance over the
   keypoints detected in both to the track's last seen position of each keypoint (or, if they
   share none, the distance between the centroids of their detected points).
3. A nearest person further away than ``max_jump`` times the tracked person's size is not taken
   (the frame is left empty: all points invisible); ``max_jump=None`` disables the gate.
4. Split detections are merged: OpenPose sometimes reports one body as two "people" (e.g. the
   upper body and the legs, as in frame 37 of the Pose2Sim demo's raw ``cam01_json``, where
   the legs' half also reports a spurious right wrist).  Another person within
   ``merge_distance`` times the tracked size of the track (median distance, so one stray point
   does not matter) that detects keypoints the chosen one lacks is merged into it; a keypoint
   reported by both is taken from the more confident detection.

Frames before the start and frames without any person are empty.
"""
from __future__ import annotations

from typing import List, Optional, Sequence, Tuple

import numpy as np


def _detected(xy: np.ndarray, conf: np.ndarray) -> np.ndarray:
    return np.isfinite(xy).all(axis=-1) & (conf > 0)


def _size(xy: np.ndarray, det: np.ndarray) -> float:
    if det.sum() < 2:
        return 0.0
    p = xy[det]
    return float(np.hypot(*(p.max(axis=0) - p.min(axis=0))))


def track_person(
    xy: Sequence[np.ndarray],
    confidence: Sequence[np.ndarray],
    *,
    max_jump: Optional[float] = 1.0,
    merge_distance: Optional[float] = 0.1,
) -> List[Tuple[int, ...]]:
    """Indices of the tracked person in every frame.

    Parameters
    ----------
    xy : sequence of ndarray, each shape (P_f, K, 2)
        Keypoints of the P_f people detected in frame f (P_f may be 0); NaN where missing.
    confidence : sequence of ndarray, each shape (P_f, K)
        Confidence (0 where missing).
    max_jump : float or None
        Gate, in units of the tracked person's size (see the module docstring).
    merge_distance : float or None
        Merge gate for split detections, in units of the tracked size; ``None`` never merges.

    Returns
    -------
    list of tuple of int
        For every frame, the indices of the chosen person: the main detection first, then any
        split parts merged into it (see :func:`merge_people`); ``()`` for an empty frame.
    """
    n = len(xy)
    chosen: List[Tuple[int, ...]] = [()] * n
    ref_xy: Optional[np.ndarray] = None
    ref_seen: Optional[np.ndarray] = None
    ref_size = 0.0
    for f in range(n):
        people, conf = np.asarray(xy[f], dtype=float), np.asarray(confidence[f], dtype=float)
        if people.shape[0] == 0:
            continue
        det = _detected(people, conf)
        sizes = np.array([_size(people[p], det[p]) for p in range(people.shape[0])])
        dist = np.full(people.shape[0], np.inf)
        if ref_xy is None:
            if not (sizes > 0).any():
                continue
            score = sizes * np.where(det, conf, 0.0).mean(axis=1)
            best = int(np.argmax(np.where(sizes > 0, score, -1.0)))
        else:
            for p in range(people.shape[0]):
                both = det[p] & ref_seen
                if both.any():
                    dist[p] = np.median(np.linalg.norm(people[p, both] - ref_xy[both], axis=1))
                elif det[p].any():
                    dist[p] = np.linalg.norm(people[p, det[p]].mean(axis=0)
                                             - ref_xy[ref_seen].mean(axis=0))
            best = int(np.argmin(dist))
            if not np.isfinite(dist[best]):
                continue
            if max_jump is not None and dist[best] > max_jump * max(ref_size, 1e-9):
                continue
        parts = [best]
        if ref_xy is not None and merge_distance is not None:
            taken = det[best].copy()
            for p in np.argsort(dist):
                if p != best and dist[p] <= merge_distance * ref_size and (det[p] & ~taken).any():
                    parts.append(int(p))
                    taken |= det[p]
        chosen[f] = tuple(parts)
        if ref_xy is None:
            ref_xy = np.full(people.shape[1:], np.nan)
            ref_seen = np.zeros(people.shape[1], dtype=bool)
        merged_xy, merged_c = merge_people(people, conf, chosen[f])
        mdet = _detected(merged_xy, merged_c)
        ref_xy[mdet] = merged_xy[mdet]
        ref_seen |= mdet
        size = _size(merged_xy, mdet)
        if size > 0:
            ref_size = size
    return chosen


def merge_people(xy: np.ndarray, confidence: np.ndarray, parts: Sequence[int]
                 ) -> Tuple[np.ndarray, np.ndarray]:
    """One person's keypoints from the detections ``parts`` of one frame.

    Parameters
    ----------
    xy : ndarray, shape (P, K, 2)
    confidence : ndarray, shape (P, K)
    parts : sequence of int
        Indices into the P people, main detection first (as :func:`track_person` returns).

    Returns
    -------
    xy : ndarray, shape (K, 2)
        The main detection; a keypoint it did not detect, or detected less confidently than a
        later part, is taken from that part.  All NaN if ``parts`` is empty.
    confidence : ndarray, shape (K,)
    """
    xy = np.asarray(xy, dtype=float)
    confidence = np.asarray(confidence, dtype=float)
    K = xy.shape[1]
    if not len(parts):
        return np.full((K, 2), np.nan), np.zeros(K)
    out_xy, out_c = xy[parts[0]].copy(), confidence[parts[0]].copy()
    have = _detected(out_xy, out_c)
    for p in parts[1:]:
        take = _detected(xy[p], confidence[p]) & (~have | (confidence[p] > out_c))
        out_xy[take], out_c[take] = xy[p, take], confidence[p, take]
        have |= take
    return out_xy, out_c
