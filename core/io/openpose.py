"""OpenPose JSON folders: one ``*.json`` per frame with ``people[*].pose_keypoints_2d``.

Each person's ``pose_keypoints_2d`` is a flat list ``x0, y0, c0, x1, y1, c1, ...`` in pixels;
OpenPose writes ``0, 0, 0`` for an undetected point (read as missing: NaN, confidence 0).
The same format is written by Pose2Sim, AlphaPose (``--format cmu``) and RTMPose wrappers.

* Layout from the number of keypoints per person: 18 COCO_18, 17 COCO_17, 26 HALPE_26, and 25,
  which is BODY_25 or BODY_25B: ``layout="auto"`` tells them apart by geometry
  (:func:`core.io.keypoint_layouts.detect_body25_layout`); pass ``layout=`` to force one.
* Frame order: the last number in each file name (``cam01.0012.json``,
  ``video_000000000012_keypoints.json``); missing numbers are frames with no detection (frame
  numbers spanning more than 10 times the number of files are refused as not being frames).
* One person: ``person_index=i`` takes ``people[i]`` in every frame; by default the person is
  tracked (:func:`core.io.person_tracking.track_person`).
* Neither the frame rate nor the image size is stored in these files: ``fps`` is required and
  ``image_size`` is (0, 0) unless given.
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import List, Optional, Tuple, Union

import numpy as np

from ..errors import EmptyInputError, InputFormatError, InvalidValueError
from ..types import Tracks2D
from .keypoint_layouts import LAYOUTS, keypoints_to_tracks, resolve_layout
from .person_tracking import merge_people, track_person

PathLike = Union[str, Path]
_NUMBER = re.compile(r"(\d+)")


def _frame_number(path: Path) -> int:
    stem = path.name[: -len(".json")] if path.name.lower().endswith(".json") else path.stem
    nums = _NUMBER.findall(stem)
    if not nums:
        raise InputFormatError("no frame number in the file name", path=path)
    return int(nums[-1])


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def read_openpose_json(path: PathLike, *, frame: Optional[int] = None,
                       min_confidence: float = 0.3) -> Tuple[np.ndarray, np.ndarray]:
    """All people of one OpenPose JSON file.

    Parameters
    ----------
    path : str or Path
        One OpenPose ``*.json`` file.
    frame : int, optional
        Frame index, used in error messages.
    min_confidence : float
        Used only to decide whether a NaN coordinate is an error (a NaN point with a
        confidence at or above it).

    Returns
    -------
    xy : ndarray, shape (P, K, 2)
        Keypoints of the P people (NaN where missing); P may be 0 (then K is 0).
    confidence : ndarray, shape (P, K)
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise InputFormatError(f"cannot read file ({exc})", path=path, frame=frame) from None
    except UnicodeDecodeError:
        raise InputFormatError("not a UTF-8 text file", path=path, frame=frame) from None
    if not text.strip():
        raise EmptyInputError("empty JSON file", path=path, frame=frame)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFormatError(f"invalid JSON: {exc.msg} (column {exc.colno})", path=path,
                               line=exc.lineno, frame=frame) from None
    if not isinstance(data, dict) or not isinstance(data.get("people"), list):
        raise InputFormatError("not an OpenPose file: no 'people' list", path=path, frame=frame)
    people = []
    for p, person in enumerate(data["people"]):
        if not isinstance(person, dict) or "pose_keypoints_2d" not in person:
            raise InputFormatError(f"person {p} has no 'pose_keypoints_2d'", path=path,
                                   frame=frame)
        flat = person["pose_keypoints_2d"]
        if not isinstance(flat, list):
            raise InputFormatError(f"person {p}: 'pose_keypoints_2d' is not a list", path=path,
                                   frame=frame)
        if not flat:  # OpenPose run without the body model: no body keypoints for this person
            continue
        for n, v in enumerate(flat):
            if not _is_number(v):
                raise InvalidValueError(f"person {p}: non-numeric value {v!r}", path=path,
                                        frame=frame, joint=f"keypoint {n // 3}")
        if len(flat) % 3:
            raise InputFormatError(
                f"person {p}: {len(flat)} values is not a multiple of 3 (x, y, confidence): "
                "truncated keypoint list", path=path, frame=frame)
        people.append(np.asarray(flat, dtype=float).reshape(-1, 3))
    if not people:
        return np.zeros((0, 0, 2)), np.zeros((0, 0))
    counts = {a.shape[0] for a in people}
    if len(counts) > 1:
        raise InputFormatError(f"people with different keypoint counts {sorted(counts)}",
                               path=path, frame=frame)
    arr = np.stack(people)
    xy, conf = arr[..., :2].copy(), arr[..., 2].copy()
    x, y, c = arr[..., 0], arr[..., 1], arr[..., 2]
    checks = (
        (~np.isfinite(c) | (c < 0), "confidence {c} is not a number >= 0"),
        (np.isinf(x) | np.isinf(y), "infinite coordinate"),
        ((c > 0) & (c >= min_confidence) & (np.isnan(x) | np.isnan(y)),
         "visible point (confidence {c}) is NaN"),
    )
    for bad, what in checks:
        if bad.any():
            p, k = (int(v) for v in np.argwhere(bad)[0])
            raise InvalidValueError(f"person {p}: " + what.format(c=c[p, k]), path=path,
                                    frame=frame, joint=f"keypoint {k}")
    missing = conf <= 0
    xy[missing] = np.nan
    conf[missing] = 0.0
    return xy, conf


def read_openpose_folder(
    path: PathLike,
    *,
    fps: Optional[float] = None,
    image_size: Optional[Tuple[int, int]] = None,
    min_confidence: float = 0.3,
    layout: str = "auto",
    person_index: Optional[int] = None,
    max_jump: Optional[float] = 1.0,
    merge_distance: Optional[float] = 0.1,
) -> Tracks2D:
    """Read a folder of OpenPose per-frame JSON files as the tracks of one person.

    Parameters
    ----------
    path : str or Path
        Folder holding one ``*.json`` per frame.
    fps : float
        Frame rate in Hz.  Required: OpenPose files do not store it.
    image_size : (int, int), optional
        (width, height) in pixels; (0, 0) when not given.
    min_confidence : float
        Points below this confidence are kept but invisible.
    layout : str
        ``"auto"`` (default) or one of ``BODY_25``, ``BODY_25B``, ``COCO_18``, ``COCO_17``,
        ``HALPE_26``.
    person_index : int, optional
        Take ``people[person_index]`` in every frame (frames with fewer people are empty)
        instead of tracking.
    max_jump : float or None
        Tracking gate (see :mod:`core.io.person_tracking`).
    merge_distance : float or None
        Merge gate for one body split into two detections (see :mod:`core.io.person_tracking`);
        ``None`` never merges.

    Returns
    -------
    Tracks2D
        ``source`` is the folder; joints the layout cannot supply are in ``missing``.

    Raises
    ------
    InputFormatError, EmptyInputError, InvalidValueError
        Naming the file (and frame / keypoint) at fault.
    """
    folder = Path(path)
    if not folder.is_dir():
        raise InputFormatError("not a folder of OpenPose JSON files", path=folder)
    if fps is None:
        raise InputFormatError("OpenPose JSON files do not store the frame rate; pass fps=",
                               path=folder)
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".json" and p.is_file())
    if not files:
        raise EmptyInputError("folder holds no *.json files", path=folder)
    numbers = {}
    for p in files:
        n = _frame_number(p)
        if n in numbers:
            raise InputFormatError(f"frame number {n} also in '{numbers[n].name}'", path=p)
        numbers[n] = p
    order = sorted(numbers)
    first = order[0]
    n_frames = order[-1] - first + 1
    if n_frames > 10 * len(order) + 10:
        raise InputFormatError(
            f"frame numbers {first}..{order[-1]} in {len(order)} files are too sparse to be "
            "consecutive video frames (is the last number in the file names the frame?)",
            path=folder)
    if n_frames < 2:
        raise InvalidValueError(f"need at least 2 frames, got {n_frames}", path=folder)

    per_frame_xy: List[np.ndarray] = [np.zeros((0, 0, 2))] * n_frames
    per_frame_c: List[np.ndarray] = [np.zeros((0, 0))] * n_frames
    n_kp = None
    first_file = None
    for n in order:
        f = n - first
        xy, conf = read_openpose_json(numbers[n], frame=f, min_confidence=min_confidence)
        if xy.shape[0]:
            if n_kp is None:
                n_kp, first_file = xy.shape[1], numbers[n].name
            elif xy.shape[1] != n_kp:
                raise InputFormatError(
                    f"{xy.shape[1]} keypoints per person, but {n_kp} in '{first_file}'",
                    path=numbers[n], frame=f)
        per_frame_xy[f], per_frame_c[f] = xy, conf
    if n_kp is None:
        raise EmptyInputError("no person detected in any frame", path=folder)
    for f in range(n_frames):
        if per_frame_xy[f].shape[0] == 0:
            per_frame_xy[f] = np.zeros((0, n_kp, 2))
            per_frame_c[f] = np.zeros((0, n_kp))

    all_xy = np.concatenate(per_frame_xy)
    all_c = np.concatenate(per_frame_c)
    name = resolve_layout(n_kp, layout, xy=all_xy, confidence=all_c,
                          min_confidence=min_confidence, source=str(folder))

    if person_index is not None:
        if int(person_index) < 0:
            raise InvalidValueError(f"person_index must be >= 0, got {person_index}",
                                    path=folder)
        chosen = [(int(person_index),) if per_frame_xy[f].shape[0] > person_index else ()
                  for f in range(n_frames)]
    else:
        chosen = track_person(per_frame_xy, per_frame_c, max_jump=max_jump,
                              merge_distance=merge_distance)
    xy = np.full((n_frames, n_kp, 2), np.nan)
    conf = np.zeros((n_frames, n_kp))
    for f, parts in enumerate(chosen):
        if parts:
            xy[f], conf[f] = merge_people(per_frame_xy[f], per_frame_c[f], parts)
    return keypoints_to_tracks(xy, conf, LAYOUTS[name], fps=fps,
                               image_size=image_size or (0, 0), source=str(folder),
                               min_confidence=min_confidence)
