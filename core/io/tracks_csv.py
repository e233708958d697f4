"""MonoKinetics 2D track CSV (``# monokinetics-tracks v1``): reader and writer.

The format is specified, with a full example, in ``docs/tracks_csv.md``.  In short::

    # monokinetics-tracks v1
    # fps: 60
    # image_width: 1088
    # image_height: 1920
    # source: pose2sim_balancing_cam01_json
    frame,pelvis_x,pelvis_y,pelvis_c,pelvis_v,neck_x,neck_y,neck_c,neck_v
    0,434.1625,731.218,0.649799,1,463.158,463.215,0.64987,1
    1,434.16,731.2,0.2,0,,,0,0

One row per frame; per canonical joint the columns ``<joint>_x``, ``<joint>_y`` (pixels, x right,
y down, origin top-left; required), ``<joint>_c`` (confidence in [0, 1]; optional, default 1) and
``<joint>_v`` (visible, 0 or 1; optional).  Empty x and y cells = a missing point.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from ..errors import EmptyInputError, InputFormatError, InvalidValueError, UnknownJointError
from ..skeleton import JOINT_INDEX
from ..types import Tracks2D

PathLike = Union[str, Path]

MAGIC = "# monokinetics-tracks"
VERSION = "v1"
#: Confidence threshold applied when a joint has no ``_v`` column and none is given.
DEFAULT_MIN_CONFIDENCE = 0.3
_FIELDS = ("x", "y", "c", "v")
_META = re.compile(r"^#\s*([A-Za-z_][A-Za-z0-9_]*)\s*:\s*(.*?)\s*$")


def _parse_float(cell: str, path: Path, line: int, frame: int, joint: str, what: str) -> float:
    if cell == "":
        return math.nan
    try:
        v = float(cell)
    except ValueError:
        raise InvalidValueError(f"non-numeric {what} value '{cell}'", path=path, line=line,
                                frame=frame, joint=joint) from None
    if math.isinf(v):
        raise InvalidValueError(f"infinite {what} value", path=path, line=line, frame=frame,
                                joint=joint)
    return v


def read_tracks_csv(
    path: PathLike,
    *,
    fps: Optional[float] = None,
    image_size: Optional[Tuple[int, int]] = None,
    min_confidence: Optional[float] = None,
) -> Tracks2D:
    """Read a MonoKinetics track CSV.

    Parameters
    ----------
    path : str or Path
        The ``.csv`` file.
    fps : float, optional
        Overrides the file's ``# fps:`` line (required when the file has none).
    image_size : (int, int), optional
        Overrides the file's ``# image_width:`` / ``# image_height:`` lines.
    min_confidence : float, optional
        ``None`` (default): a joint's ``_v`` column decides visibility when present, otherwise a
        point is visible when its confidence is >= 0.3.  A number: a point is visible only
        where its confidence is also >= the number (re-thresholding a file).

    Returns
    -------
    Tracks2D
        Joints in canonical order (whatever the column order); ``source`` is ``path``.

    Raises
    ------
    EmptyInputError, InputFormatError, InvalidValueError, UnknownJointError
        Naming the file and the line (and frame / joint) at fault.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputFormatError("file not found", path=path) from None
    except UnicodeDecodeError:
        raise InputFormatError("not a UTF-8 text file", path=path) from None
    if not text.strip():
        raise EmptyInputError("empty file", path=path)
    lines = text.splitlines()

    first = lines[0].strip()
    if not first.lower().startswith(MAGIC):
        raise InputFormatError(f"first line must be '{MAGIC} {VERSION}'", path=path, line=1)
    version = first[len(MAGIC):].strip()
    if version != VERSION:
        raise InputFormatError(f"format version '{version}' not supported (expected "
                               f"'{VERSION}')", path=path, line=1)

    meta: Dict[str, Tuple[str, int]] = {}
    n = 1
    while n < len(lines) and (not lines[n].strip() or lines[n].lstrip().startswith("#")):
        m = _META.match(lines[n].strip())
        if m:
            key = m.group(1).lower()
            if key in meta:
                raise InputFormatError(f"metadata '{key}' given twice (first on line "
                                       f"{meta[key][1]})", path=path, line=n + 1)
            meta[key] = (m.group(2), n + 1)
        n += 1
    if n >= len(lines):
        raise EmptyInputError("no header row after the metadata", path=path, line=len(lines))
    header_line = n + 1
    header_text = lines[n]
    if "," not in header_text:
        for d, name in ((";", "';'"), ("\t", "tab")):
            if d in header_text:
                raise InputFormatError(f"wrong delimiter {name}: the format uses ','",
                                       path=path, line=header_line)
    header = [h.strip() for h in header_text.split(",")]
    if header[0].lower() != "frame":
        raise InputFormatError(f"the header's first column must be 'frame', got '{header[0]}'",
                               path=path, line=header_line)
    columns: Dict[str, Dict[str, int]] = {}
    for i, name in enumerate(header[1:], start=1):
        joint, _, field = name.rpartition("_")
        if not joint or field not in _FIELDS:
            raise InputFormatError(
                f"column {i + 1} '{name}': expected '<joint>_x', '_y', '_c' or '_v'",
                path=path, line=header_line)
        if joint not in JOINT_INDEX:
            raise UnknownJointError(f"column {i + 1} '{name}': not a canonical joint",
                                    path=path, line=header_line, joint=joint)
        cols = columns.setdefault(joint, {})
        if field in cols:
            raise UnknownJointError(f"duplicate column '{name}'", path=path, line=header_line,
                                    joint=joint)
        cols[field] = i
    if not columns:
        raise InputFormatError("the header names no joint columns", path=path, line=header_line)
    for joint, cols in columns.items():
        if "x" not in cols or "y" not in cols:
            raise InputFormatError("joint needs both an _x and a _y column", path=path,
                                   line=header_line, joint=joint)
    joints = sorted(columns, key=JOINT_INDEX.__getitem__)

    rows: List[Tuple[int, List[str]]] = []
    for m in range(n + 1, len(lines)):
        raw = lines[m]
        if not raw.strip():
            continue
        if raw.lstrip().startswith("#"):
            raise InputFormatError("comment/metadata lines must come before the header",
                                   path=path, line=m + 1)
        rows.append((m + 1, [c.strip() for c in raw.split(",")]))
    if not rows:
        raise EmptyInputError("no data rows after the header", path=path, line=header_line)
    if len(rows) < 2:
        raise InvalidValueError(f"need at least 2 frames, got {len(rows)}", path=path,
                                line=rows[0][0])

    thr_given = min_confidence is not None
    thr = DEFAULT_MIN_CONFIDENCE if min_confidence is None else float(min_confidence)
    if not (math.isfinite(thr) and 0.0 <= thr <= 1.0):
        raise InvalidValueError(f"min_confidence must be in [0, 1], got {min_confidence}",
                                path=path)
    F, J = len(rows), len(joints)
    xy = np.full((F, J, 2), np.nan)
    vis = np.zeros((F, J), dtype=bool)
    conf = np.zeros((F, J))
    prev = None
    for f, (line, cells) in enumerate(rows):
        if len(cells) != len(header):
            what = "truncated row" if len(cells) < len(header) else "too many cells"
            raise InputFormatError(f"{what}: {len(cells)} cells, the header has {len(header)}",
                                   path=path, line=line, frame=f)
        try:
            number = int(cells[0])
        except ValueError:
            raise InvalidValueError(f"frame number '{cells[0]}' is not an integer", path=path,
                                    line=line, frame=f) from None
        if prev is not None and number != prev + 1:
            raise InputFormatError(f"frame numbers must increase by 1: {prev} then {number}",
                                   path=path, line=line, frame=f)
        prev = number
        for j, joint in enumerate(joints):
            cols = columns[joint]
            x = _parse_float(cells[cols["x"]], path, line, f, joint, "x")
            y = _parse_float(cells[cols["y"]], path, line, f, joint, "y")
            if math.isnan(x) != math.isnan(y):
                raise InvalidValueError("only one of x and y is given", path=path, line=line,
                                        frame=f, joint=joint)
            has_xy = not math.isnan(x)
            c_cell = cells[cols["c"]] if "c" in cols else ""
            c = _parse_float(c_cell, path, line, f, joint, "confidence")
            if math.isnan(c):
                c = 1.0 if has_xy else 0.0
            elif not 0.0 <= c <= 1.0:
                raise InvalidValueError(f"confidence {c} outside [0, 1]", path=path, line=line,
                                        frame=f, joint=joint)
            v_cell = cells[cols["v"]] if "v" in cols else ""
            if v_cell == "":
                v = c > 0 and c >= thr
            elif v_cell in ("0", "1"):
                v = v_cell == "1"
                if thr_given:
                    v = v and c > 0 and c >= thr
            else:
                raise InvalidValueError(f"visible flag must be 0 or 1, got '{v_cell}'",
                                        path=path, line=line, frame=f, joint=joint)
            if v and not has_xy:
                raise InvalidValueError("visible point has empty/NaN coordinates", path=path,
                                        line=line, frame=f, joint=joint)
            if has_xy:
                xy[f, j] = (x, y)
            conf[f, j] = c
            vis[f, j] = v

    def meta_number(key: str, kind=float):
        value, line = meta[key]
        try:
            out = kind(value)
        except ValueError:
            raise InvalidValueError(f"metadata '{key}': '{value}' is not a number", path=path,
                                    line=line) from None
        if not (math.isfinite(out) and out >= 0):
            raise InvalidValueError(f"metadata '{key}': {value} is not a non-negative number",
                                    path=path, line=line)
        return out

    if fps is None:
        if "fps" not in meta:
            raise InputFormatError("no '# fps:' metadata line; pass fps=", path=path)
        fps = meta_number("fps")
        if fps <= 0:
            raise InvalidValueError("metadata 'fps' must be positive", path=path,
                                    line=meta["fps"][1])
    if image_size is None:
        has_w, has_h = "image_width" in meta, "image_height" in meta
        if has_w != has_h:
            key = "image_width" if has_w else "image_height"
            raise InputFormatError("give both image_width and image_height or neither",
                                   path=path, line=meta[key][1])
        image_size = ((meta_number("image_width", int), meta_number("image_height", int))
                      if has_w else (0, 0))
    return Tracks2D(xy=xy, visible=vis, confidence=conf, fps=fps, image_size=image_size,
                    joints=tuple(joints), source=str(path))


def _fmt(v: float) -> str:
    return repr(float(v))


def write_tracks_csv(tracks: Tracks2D, path: PathLike, *, source: Optional[str] = None) -> None:
    """Write ``tracks`` as a MonoKinetics track CSV (all four columns per joint).

    Every value is written with Python's shortest round-trip representation, so reading the
    file back gives the same arrays bit for bit.  A point with a non-finite coordinate is
    written as missing (empty x and y).

    Parameters
    ----------
    tracks : Tracks2D
    path : str or Path
        Output ``.csv`` file (overwritten).
    source : str, optional
        The ``# source:`` line (default ``tracks.source``).
    """
    if not isinstance(tracks, Tracks2D):
        raise InvalidValueError(f"expected a Tracks2D, got {type(tracks).__name__}", path=path)
    path = Path(path)
    src = tracks.source if source is None else source
    src = " ".join(str(src).split())
    w, h = tracks.image_size
    out = [f"{MAGIC} {VERSION}", f"# fps: {_fmt(tracks.fps)}", f"# image_width: {w}",
           f"# image_height: {h}"]
    if src:
        out.append(f"# source: {src}")
    if tracks.missing:
        out.append(f"# missing: {' '.join(tracks.missing)}")
    out.append(",".join(["frame"] + [f"{j}_{c}" for j in tracks.joints for c in _FIELDS]))
    finite = np.isfinite(tracks.xy).all(axis=2)
    for f in range(tracks.n_frames):
        cells = [str(f)]
        for j in range(tracks.n_joints):
            if finite[f, j]:
                cells += [_fmt(tracks.xy[f, j, 0]), _fmt(tracks.xy[f, j, 1])]
            else:
                cells += ["", ""]
            c = tracks.confidence[f, j]
            cells += [_fmt(c) if np.isfinite(c) else "", "1" if tracks.visible[f, j] else "0"]
        out.append(",".join(cells))
    path.write_text("\n".join(out) + "\n", encoding="utf-8")
