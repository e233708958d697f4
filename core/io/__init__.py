"""Readers and writers of 2D track files and 3D motion-capture files.

Two entry points detect the format from the path and return the common types:

* :func:`read_tracks` -> :class:`core.types.Tracks2D`
  MonoKinetics CSV (``.csv`` with a ``# monokinetics-tracks`` first line), DeepLabCut CSV
  (``.csv`` with scorer/bodyparts/coords header rows), OpenPose JSON folders (a directory of
  per-frame ``*_keypoints.json``), COCO-17 keypoints JSON (one ``.json`` with ``annotations``).
* :func:`read_motion` -> :class:`core.types.Motion3D`
  BVH, TRC, C3D, OpenSim ``.mot`` / ``.sto`` (coordinates or GRF), MonoKinetics ``.npz``.

Format modules are imported lazily so that importing :mod:`core.io` stays cheap.
"""
from __future__ import annotations

from pathlib import Path
from typing import Union

from ..errors import InputFormatError
from ..types import Motion3D, Tracks2D

PathLike = Union[str, Path]

TRACK_FORMATS = ("monokinetics-csv", "deeplabcut-csv", "openpose-json", "coco-json", "npz")
MOTION_FORMATS = ("bvh", "trc", "c3d", "opensim", "npz")


def detect_track_format(path: PathLike) -> str:
    """Name of the 2D track format of ``path`` (one of :data:`TRACK_FORMATS`)."""
    p = Path(path)
    if not p.exists():
        raise InputFormatError("file or folder not found", path=p)
    if p.is_dir():
        if any(p.glob("*.json")):
            return "openpose-json"
        raise InputFormatError("folder holds no OpenPose *.json files", path=p)
    suffix = p.suffix.lower()
    if suffix == ".npz":
        return "npz"
    if suffix == ".json":
        return "coco-json"
    if suffix == ".csv":
        with open(p, "r", encoding="utf-8-sig", errors="replace") as fh:
            first = fh.readline().strip().lower()
        if first.startswith("# monokinetics-tracks"):
            return "monokinetics-csv"
        if first.startswith("scorer"):
            return "deeplabcut-csv"
        raise InputFormatError(
            "unrecognised CSV: expected a '# monokinetics-tracks' first line "
            "or a DeepLabCut 'scorer' header row", path=p, line=1)
    raise InputFormatError(f"unsupported 2D track file type '{suffix}'", path=p)


def read_tracks(path: PathLike, **kwargs) -> Tracks2D:
    """Read any supported 2D track file or folder (see the module docstring)."""
    fmt = detect_track_format(path)
    if fmt == "monokinetics-csv":
        from .tracks_csv import read_tracks_csv as reader
    elif fmt == "deeplabcut-csv":
        from .deeplabcut import read_deeplabcut_csv as reader
    elif fmt == "openpose-json":
        from .openpose import read_openpose_folder as reader
    elif fmt == "coco-json":
        from .coco import read_coco_json as reader
    else:
        return Tracks2D.load_npz(path)
    return reader(path, **kwargs)


def detect_motion_format(path: PathLike) -> str:
    """Name of the 3D motion format of ``path`` (one of :data:`MOTION_FORMATS`)."""
    p = Path(path)
    if not p.is_file():
        raise InputFormatError("file not found", path=p)
    suffix = p.suffix.lower()
    table = {".bvh": "bvh", ".trc": "trc", ".c3d": "c3d", ".mot": "opensim", ".sto": "opensim",
             ".npz": "npz"}
    if suffix not in table:
        raise InputFormatError(f"unsupported motion file type '{suffix}'", path=p)
    return table[suffix]


def read_motion(path: PathLike, **kwargs) -> Motion3D:
    """Read any supported 3D motion file (see the module docstring)."""
    fmt = detect_motion_format(path)
    if fmt == "bvh":
        from .bvh import read_bvh as reader
    elif fmt == "trc":
        from .trc import read_trc as reader
    elif fmt == "c3d":
        from .c3d import read_c3d as reader
    elif fmt == "opensim":
        from .opensim import read_opensim_motion as reader
    else:
        return Motion3D.load_npz(path)
    return reader(path, **kwargs)
