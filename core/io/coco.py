"""COCO-17 keypoint JSON: the dataset style and the detection-result style.

* **Dataset style**: an object with ``images`` (``id``, ``file_name``, ``width``, ``height``) and
  ``annotations`` (``image_id``, ``keypoints`` = 17 x (x, y, v) flat, optional ``iscrowd``,
  ``track_id``, ``score``).  Every image is a frame; an image without a usable annotation is an
  empty frame (all points invisible).
* **Result style**: a list of ``{"image_id", "keypoints", "score", ...}`` (what COCO evaluation,
  MMPose and Detectron2 write).  The frames are the image ids taken as frame numbers, from the
  smallest to the largest; ids with no detection are empty frames.

Third value of each keypoint: if every third value of an annotation is 0, 1 or 2 they are COCO
visibility flags (0 = not labelled: missing; 1 = labelled but occluded and 2 = visible: both
visible, confidence 1, because the position is known); otherwise they are detection scores
(confidence, thresholded by ``min_confidence``; a score of 0 = missing).

Frame order (dataset style): by the last number in ``file_name`` when every image has one and
they are all different, otherwise by image ``id``.  Several annotations in one image: as for
OpenPose, ``person_index`` or ``track_id`` selects, otherwise the person is tracked
(:mod:`core.io.person_tracking`).  Only ``category_id`` 1 (person) is read when categories are
given.  The file has no frame rate: ``fps`` is required.
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from ..errors import EmptyInputError, InputFormatError, InvalidValueError
from ..types import Tracks2D
from .keypoint_layouts import LAYOUTS, keypoints_to_tracks
from .person_tracking import merge_people, track_person

PathLike = Union[str, Path]
_NUMBER = re.compile(r"(\d+)")
_K = 17
#: Largest span of result-style image ids accepted relative to their count (ids must be frames).
_MAX_ID_SPAN_RATIO = 10


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _load(path: Path):
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputFormatError("file not found", path=path) from None
    except UnicodeDecodeError:
        raise InputFormatError("not a UTF-8 text file", path=path) from None
    if not text.strip():
        raise EmptyInputError("empty file", path=path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFormatError(f"invalid JSON: {exc.msg} (column {exc.colno})", path=path,
                               line=exc.lineno) from None


def _keypoints(ann: dict, where: str, path: Path, min_confidence: float, frame: int
               ) -> Tuple[np.ndarray, np.ndarray]:
    """(17, 2) xy and (17,) confidence of one annotation."""
    flat = ann.get("keypoints")
    if not isinstance(flat, list):
        raise InputFormatError(f"{where}: no 'keypoints' list", path=path, frame=frame)
    if len(flat) != 3 * _K:
        raise InputFormatError(
            f"{where}: {len(flat)} keypoint values, expected {3 * _K} (COCO-17: 17 x (x, y, v))",
            path=path, frame=frame)
    for n, v in enumerate(flat):
        if not _is_number(v):
            raise InvalidValueError(f"{where}: non-numeric value {v!r}", path=path, frame=frame,
                                    joint=LAYOUTS["COCO_17"][n // 3])
    a = np.asarray(flat, dtype=float).reshape(_K, 3)
    v = a[:, 2]
    if not np.isfinite(v).all() or (v < 0).any():
        k = int(np.argwhere(~np.isfinite(v) | (v < 0))[0][0])
        raise InvalidValueError(f"{where}: visibility/score {v[k]} is not a number >= 0",
                                path=path, frame=frame, joint=LAYOUTS["COCO_17"][k])
    flags = bool(np.isin(v, (0.0, 1.0, 2.0)).all())
    conf = np.where(v > 0, 1.0, 0.0) if flags else v.copy()
    xy = a[:, :2].copy()
    bad = np.isinf(xy).any(axis=1) | ((conf > 0) & (conf >= min_confidence)
                                      & np.isnan(xy).any(axis=1))
    if bad.any():
        k = int(np.argwhere(bad)[0][0])
        raise InvalidValueError(f"{where}: visible point is NaN/inf", path=path, frame=frame,
                                joint=LAYOUTS["COCO_17"][k])
    xy[conf <= 0] = np.nan
    conf[conf <= 0] = 0.0
    return xy, conf


def read_coco_json(
    path: PathLike,
    *,
    fps: Optional[float] = None,
    image_size: Optional[Tuple[int, int]] = None,
    min_confidence: float = 0.3,
    person_index: Optional[int] = None,
    track_id: Optional[int] = None,
    max_jump: Optional[float] = 1.0,
    merge_distance: Optional[float] = None,
) -> Tracks2D:
    """Read a COCO-17 keypoints JSON file (dataset or result style) as one person's tracks.

    Parameters
    ----------
    path : str or Path
        The ``.json`` file.
    fps : float
        Frame rate in Hz.  Required: COCO files do not store it.
    image_size : (int, int), optional
        (width, height); by default taken from ``images`` (all must agree), else (0, 0).
    min_confidence : float
        Scores below it are kept but invisible (flags 1 and 2 have confidence 1).
    person_index : int, optional
        Take the i-th annotation of every image (file order) instead of tracking.
    track_id : int, optional
        Take the annotations with this ``track_id`` (PoseTrack-style files).
    max_jump, merge_distance : float or None
        Tracking gates (see :mod:`core.io.person_tracking`); COCO detectors do not split
        bodies, so merging is off by default.

    Returns
    -------
    Tracks2D
        The canonical joints COCO-17 supplies (``neck`` = shoulders' midpoint, ``head`` = ears'
        midpoint, ``pelvis`` = hips' midpoint); heels, toes, lumbar, thorax are ``missing``.
    """
    path = Path(path)
    if fps is None:
        raise InputFormatError("COCO keypoint files do not store the frame rate; pass fps=",
                               path=path)
    data = _load(path)
    size_from_images: Optional[Tuple[int, int]] = None
    if isinstance(data, list):
        anns = data
        frame_of_image: Dict[object, int] = {}
        ids = []
        for n, ann in enumerate(anns):
            if not isinstance(ann, dict) or "image_id" not in ann:
                raise InputFormatError(f"result {n}: not an object with 'image_id'", path=path)
            if not isinstance(ann["image_id"], int) or isinstance(ann["image_id"], bool):
                raise InputFormatError(
                    f"result {n}: image_id {ann['image_id']!r} is not an integer frame number "
                    "(result-style files need integer ids; use a dataset-style file with "
                    "'images')", path=path)
            ids.append(ann["image_id"])
        if not ids:
            raise EmptyInputError("no detections in the result list", path=path)
        lo, hi = min(ids), max(ids)
        if hi - lo + 1 > _MAX_ID_SPAN_RATIO * len(set(ids)) + 10:
            raise InputFormatError(
                f"image ids {lo}..{hi} are too sparse to be frame numbers "
                f"({len(set(ids))} distinct ids); use a dataset-style file with 'images'",
                path=path)
        frame_of_image = {i: i - lo for i in range(lo, hi + 1)}
        n_frames = hi - lo + 1
    elif isinstance(data, dict):
        if "annotations" not in data or not isinstance(data["annotations"], list):
            raise InputFormatError("not a COCO keypoints file: no 'annotations' list", path=path)
        if not isinstance(data.get("images"), list):
            raise InputFormatError("not a COCO keypoints file: no 'images' list", path=path)
        anns = data["annotations"]
        images = data["images"]
        if not images:
            raise EmptyInputError("no images", path=path)
        for n, im in enumerate(images):
            if not isinstance(im, dict) or "id" not in im:
                raise InputFormatError(f"image {n}: no 'id'", path=path)
        ids = [im["id"] for im in images]
        if len(set(ids)) != len(ids):
            dup = next(i for i in ids if ids.count(i) > 1)
            raise InputFormatError(f"image id {dup} appears twice", path=path)
        nums = [_NUMBER.findall(str(im.get("file_name", ""))) for im in images]
        by_name = all(nums) and len({int(m[-1]) for m in nums}) == len(nums)
        if by_name:
            order = sorted(range(len(images)), key=lambda i: int(nums[i][-1]))
        else:
            try:
                order = sorted(range(len(images)), key=lambda i: images[i]["id"])
            except TypeError:
                raise InputFormatError("image ids of mixed types cannot be ordered",
                                       path=path) from None
        frame_of_image = {images[i]["id"]: f for f, i in enumerate(order)}
        n_frames = len(images)
        sizes = set()
        for n, im in enumerate(images):
            if "width" in im or "height" in im:
                w, h = im.get("width"), im.get("height")
                if not (_is_number(w) and _is_number(h) and w >= 0 and h >= 0):
                    raise InvalidValueError(f"image {n}: bad width/height {w!r} x {h!r}",
                                            path=path)
                sizes.add((int(w), int(h)))
        if len(sizes) > 1:
            raise InputFormatError(f"images of different sizes {sorted(sizes)}: one video "
                                   "clip per file", path=path)
        if sizes:
            size_from_images = sizes.pop()
        cats = data.get("categories")
        person_cats = None
        if isinstance(cats, list) and cats:
            person_cats = {c.get("id") for c in cats
                           if isinstance(c, dict) and c.get("name", "person") == "person"}
            for c in cats:
                kn = c.get("keypoints") if isinstance(c, dict) else None
                if c.get("id") in person_cats and isinstance(kn, list) and len(kn) != _K:
                    raise InputFormatError(
                        f"category {c.get('id')} has {len(kn)} keypoints; only COCO-17 is "
                        "supported", path=path)
        if person_cats is not None:
            anns = [a for a in anns if not isinstance(a, dict)
                    or a.get("category_id", 1) in person_cats]
    else:
        raise InputFormatError("not a COCO keypoints file (expected an object or a list)",
                               path=path)
    if n_frames < 2:
        raise InvalidValueError(f"need at least 2 frames, got {n_frames}", path=path)

    per_xy: List[list] = [[] for _ in range(n_frames)]
    per_c: List[list] = [[] for _ in range(n_frames)]
    for n, ann in enumerate(anns):
        where = f"annotation {n}"
        if not isinstance(ann, dict):
            raise InputFormatError(f"{where}: not an object", path=path)
        if "image_id" not in ann:
            raise InputFormatError(f"{where}: no 'image_id'", path=path)
        if ann["image_id"] not in frame_of_image:
            raise InputFormatError(f"{where}: image_id {ann['image_id']!r} is not in 'images'",
                                   path=path)
        if ann.get("iscrowd", 0):
            continue
        if track_id is not None and ann.get("track_id") != track_id:
            continue
        f = frame_of_image[ann["image_id"]]
        xy, conf = _keypoints(ann, where, path, min_confidence, f)
        per_xy[f].append(xy)
        per_c[f].append(conf)
    if not any(per_xy):
        what = f" with track_id {track_id}" if track_id is not None else ""
        raise EmptyInputError(f"no person keypoint annotation{what}", path=path)
    if track_id is not None:
        for f in range(n_frames):
            if len(per_xy[f]) > 1:
                raise InputFormatError(f"track_id {track_id} appears {len(per_xy[f])} times",
                                       path=path, frame=f)
    arr_xy = [np.array(p).reshape(-1, _K, 2) for p in per_xy]
    arr_c = [np.array(p).reshape(-1, _K) for p in per_c]
    if person_index is not None:
        if int(person_index) < 0:
            raise InvalidValueError(f"person_index must be >= 0, got {person_index}", path=path)
        chosen = [(int(person_index),) if len(a) > person_index else () for a in arr_xy]
    else:
        chosen = track_person(arr_xy, arr_c, max_jump=max_jump, merge_distance=merge_distance)
    xy = np.full((n_frames, _K, 2), np.nan)
    conf = np.zeros((n_frames, _K))
    for f, parts in enumerate(chosen):
        if parts:
            xy[f], conf[f] = merge_people(arr_xy[f], arr_c[f], parts)
    size = image_size or size_from_images or (0, 0)
    return keypoints_to_tracks(xy, conf, LAYOUTS["COCO_17"], fps=fps, image_size=size,
                               source=str(path), min_confidence=min_confidence)
