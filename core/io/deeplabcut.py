"""DeepLabCut CSV: ``scorer`` / ``bodyparts`` / ``coords`` header rows, then one row per frame.

Layouts accepted::

    scorer,DLC_resnet50_...,DLC_resnet50_...,DLC_resnet50_...,...
    bodyparts,LeftKnee,LeftKnee,LeftKnee,...
    coords,x,y,likelihood,...
    0,512.3,880.1,0.98,...

* multi-animal files (an ``individuals`` row between ``scorer`` and ``bodyparts``): pick one with
  ``individual=`` (default: the first individual listed; the ``single`` group of unique body
  parts is read only when named);
* labelled-data files: several leading index columns (``labeled-data,video,img000.png``) and no
  ``likelihood`` (confidence 1 where a point is labelled; empty cells = unlabelled).

Body-part names are mapped to canonical joints by :func:`core.io.keypoint_layouts.
keypoint_from_name` (case-insensitive, ``LeftKnee`` / ``left_knee`` / ``knee_l`` / ``LKnee``
...), then by the mapping rules of :mod:`core.io.keypoint_layouts` (pelvis from the hips' midpoint,
head from the ears' midpoint or the nose, ...).  An unknown body part raises
:class:`UnknownJointError` naming it, unless ``ignore_unknown=True`` (the ignored names are then
appended to ``notes`` when a list is passed).  Frames are the data rows in file order.  The file
has no frame rate: ``fps`` is required.
"""
from __future__ import annotations

import csv
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from ..errors import EmptyInputError, InputFormatError, InvalidValueError, UnknownJointError
from ..types import Tracks2D
from .keypoint_layouts import keypoints_from_names, keypoints_to_tracks

PathLike = Union[str, Path]
_COORDS = ("x", "y", "likelihood")


def _rows(path: Path) -> List[Tuple[int, List[str]]]:
    try:
        with open(path, "r", encoding="utf-8-sig", newline="") as fh:
            text = fh.read()
    except FileNotFoundError:
        raise InputFormatError("file not found", path=path) from None
    except UnicodeDecodeError:
        raise InputFormatError("not a UTF-8 text file", path=path) from None
    if not text.strip():
        raise EmptyInputError("empty file", path=path)
    lines = text.splitlines()
    first = lines[0]
    if "," not in first:
        for d, name in ((";", "';'"), ("\t", "tab")):
            if d in first:
                raise InputFormatError(f"wrong delimiter {name}: DeepLabCut CSV uses ','",
                                       path=path, line=1)
    out = []
    for n, row in enumerate(csv.reader(lines), start=1):
        if not row or all(not c.strip() for c in row):
            continue
        out.append((n, [c.strip() for c in row]))
    return out


def read_deeplabcut_csv(
    path: PathLike,
    *,
    fps: Optional[float] = None,
    image_size: Optional[Tuple[int, int]] = None,
    min_confidence: float = 0.3,
    ignore_unknown: bool = False,
    individual: Optional[str] = None,
    notes: Optional[list] = None,
) -> Tracks2D:
    """Read a DeepLabCut CSV file as one subject's canonical tracks.

    Parameters
    ----------
    path : str or Path
        The ``.csv`` file.
    fps : float
        Frame rate in Hz.  Required: DeepLabCut CSV files do not store it.
    image_size : (int, int), optional
        (width, height) in pixels; (0, 0) when not given.
    min_confidence : float
        Points with a smaller likelihood are kept but invisible.
    ignore_unknown : bool
        Skip body parts that denote no canonical joint instead of raising.
    individual : str, optional
        Individual to read from a multi-animal file (default: the first).
    notes : list, optional
        If given, human-readable notes are appended to it (e.g. the ignored body parts).

    Returns
    -------
    Tracks2D

    Raises
    ------
    InputFormatError, EmptyInputError, InvalidValueError, UnknownJointError
        Naming the file, the line and the body part at fault.
    """
    path = Path(path)
    if fps is None:
        raise InputFormatError("DeepLabCut CSV files do not store the frame rate; pass fps=",
                               path=path)
    rows = _rows(path)
    if not rows or rows[0][1][0].lower() != "scorer":
        line = rows[0][0] if rows else 1
        raise InputFormatError("not a DeepLabCut CSV: the first row must start with 'scorer'",
                               path=path, line=line)
    multi = len(rows) > 1 and rows[1][1][0].lower() == "individuals"
    n_head = 4 if multi else 3
    names = ("scorer", "individuals", "bodyparts", "coords") if multi else (
        "scorer", "bodyparts", "coords")
    if len(rows) < n_head:
        raise InputFormatError(f"truncated header: expected the rows {', '.join(names)}",
                               path=path, line=rows[-1][0])
    for (line, row), name in zip(rows[:n_head], names):
        if row[0].lower() != name:
            raise InputFormatError(f"header row should start with '{name}', got '{row[0]}'",
                                   path=path, line=line)
        if len(row) != len(rows[0][1]):
            raise InputFormatError(f"header row has {len(row)} cells, the scorer row "
                                   f"{len(rows[0][1])}", path=path, line=line)
    coords_line, coords = rows[n_head - 1]
    parts_line, parts = rows[n_head - 2]
    indiv = rows[1][1] if multi else [""] * len(coords)
    data_cols = [i for i, c in enumerate(coords) if c.lower() in _COORDS]
    if not data_cols:
        raise InputFormatError("no x / y / likelihood columns in the coords row", path=path,
                               line=coords_line)
    n_index = data_cols[0]
    for i in range(n_index, len(coords)):
        if coords[i].lower() not in _COORDS:
            raise InputFormatError(f"column {i + 1}: unknown coordinate '{coords[i]}' "
                                   "(expected x, y or likelihood)", path=path, line=coords_line)

    # group the columns by (individual, body part)
    groups: Dict[Tuple[str, str], Dict[str, int]] = {}
    for i in data_cols:
        key = (indiv[i], parts[i])
        if not parts[i]:
            raise InputFormatError(f"column {i + 1}: empty body-part name", path=path,
                                   line=parts_line)
        g = groups.setdefault(key, {})
        c = coords[i].lower()
        if c in g:
            raise UnknownJointError(f"duplicate body part: two '{c}' columns", path=path,
                                    line=parts_line, joint=parts[i])
        g[c] = i
    individuals = list(dict.fromkeys(k[0] for k in groups))
    if multi:
        if individual is None:
            choice = next((k for k in individuals if k.lower() != "single"), individuals[0])
        elif individual in individuals:
            choice = individual
        else:
            raise InputFormatError(f"no individual {individual!r}; the file has "
                                   f"{', '.join(individuals)}", path=path, line=rows[1][0])
    else:
        if individual is not None:
            raise InputFormatError("individual= given, but this is a single-animal file",
                                   path=path)
        choice = ""
    chosen = [(k[1], g) for k, g in groups.items() if k[0] == choice]
    for part, g in chosen:
        if "x" not in g or "y" not in g:
            raise InputFormatError("body part lacks an x or a y column", path=path,
                                   line=coords_line, joint=part)
    kps, ignored = keypoints_from_names([p for p, _ in chosen], source=str(path),
                                        line=parts_line, ignore_unknown=ignore_unknown)
    if ignored and notes is not None:
        notes.append(f"{path}: ignored body parts with no canonical joint: {', '.join(ignored)}")
    keep = [(kp, part, g) for kp, (part, g) in zip(kps, chosen) if kp is not None]
    if not keep:
        raise UnknownJointError("no body part maps to a canonical joint", path=path,
                                line=parts_line)

    body = rows[n_head:]
    if not body:
        raise EmptyInputError("no data rows after the header", path=path, line=coords_line)
    if len(body) < 2:
        raise InvalidValueError(f"need at least 2 frames, got {len(body)}", path=path,
                                line=body[0][0])
    width = len(coords)
    F, K = len(body), len(keep)
    xy = np.full((F, K, 2), np.nan)
    conf = np.zeros((F, K))
    for f, (line, row) in enumerate(body):
        if len(row) != width:
            what = "truncated row" if len(row) < width else "too many cells"
            raise InputFormatError(f"{what}: {len(row)} cells, the header has {width}",
                                   path=path, line=line, frame=f)
        for k, (kp, part, g) in enumerate(keep):
            vals = {}
            for c, i in g.items():
                cell = row[i]
                if cell == "":
                    vals[c] = np.nan
                    continue
                try:
                    vals[c] = float(cell)
                except ValueError:
                    raise InvalidValueError(f"non-numeric {c} value '{cell}'", path=path,
                                            line=line, frame=f, joint=part) from None
            x, y = vals["x"], vals["y"]
            if np.isinf(x) or np.isinf(y):
                raise InvalidValueError("infinite coordinate", path=path, line=line, frame=f,
                                        joint=part)
            has_xy = np.isfinite(x) and np.isfinite(y)
            if "likelihood" in vals:
                c = vals["likelihood"]
                if np.isnan(c):  # an empty likelihood cell: no confidence, not visible
                    c = 0.0
                if not (0.0 <= c <= 1.0):
                    raise InvalidValueError(f"likelihood {c} outside [0, 1]", path=path,
                                            line=line, frame=f, joint=part)
            else:
                c = 1.0 if has_xy else 0.0
            if not has_xy:
                if c > 0 and c >= min_confidence:
                    raise InvalidValueError(
                        f"visible point (likelihood {c}) has NaN/empty coordinates",
                        path=path, line=line, frame=f, joint=part)
                continue
            xy[f, k] = (x, y)
            conf[f, k] = c
    return keypoints_to_tracks(xy, conf, [kp for kp, _, _ in keep], fps=fps,
                               image_size=image_size or (0, 0), source=str(path),
                               min_confidence=min_confidence)
