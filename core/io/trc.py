"""TRC marker files (OpenSim / Motion Analysis track row column format).

Layout (tab-separated)::

    line 1  PathFileType  4  (X/Y/Z)  <file name>
    line 2  DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  ...
    line 3  <the values of line 2>
    line 4  Frame#  Time  <marker 1>  <blank>  <blank>  <marker 2> ...
    line 5  <blank>  <blank>  X1  Y1  Z1  X2  Y2  Z2 ...
    (an optional blank line)
    data    <frame>  <time>  x1  y1  z1  x2 ...     (an empty cell is a gap)

Units ``mm``, ``cm`` or ``m`` are converted to metres.

Axes.  TRC files written for OpenSim (and Pose2Sim's ``pose-3d`` files) are Y up.  With
``up_axis="y"`` (the default) coordinates are mapped to MonoKinetics' right-handed Z-up frame by
the cyclic permutation ``(x, y, z)_trc -> (z, x, y)``, i.e. ``X = z_trc, Y = x_trc, Z = y_trc``.
A cyclic permutation is a proper rotation (determinant +1), so handedness is kept.  For OpenSim's
convention (x forward, y up, z to the subject's right) this gives X right, Y forward, Z up, the
canonical skeleton's own axes; for Pose2Sim it undoes the export ``(X, Y, Z)_trc = (Y, Z, X)_world``
exactly, so the points land back in the calibration's world frame.  ``up_axis="z"`` keeps the
coordinates unchanged (for TRC files that are already Z up).
"""
from __future__ import annotations

from pathlib import Path
from typing import List, Mapping, Optional, Union

import numpy as np

from ..errors import EmptyInputError, InputFormatError, InvalidValueError, UnknownJointError
from ..types import Motion3D
from .markers import MarkerData, MarkerSet, markers_to_motion

PathLike = Union[str, Path]

__all__ = ["read_trc", "read_trc_markers", "UNIT_SCALE", "to_z_up"]

#: Length unit -> metres.
UNIT_SCALE = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "meters": 1.0, "metres": 1.0,
              "millimeters": 1e-3, "millimetres": 1e-3}


def to_z_up(points: np.ndarray, up_axis: str, *, path: Optional[PathLike] = None) -> np.ndarray:
    """Map ``(..., 3)`` coordinates with the given up axis to the right-handed Z-up frame.

    ``"y"``: ``(x, y, z) -> (z, x, y)`` (cyclic, determinant +1); ``"z"``: unchanged.
    """
    up = str(up_axis).lower()
    if up == "z":
        return points
    if up == "y":
        return points[..., [2, 0, 1]]
    raise InvalidValueError(f"up_axis must be 'y' or 'z', got {up_axis!r}", path=path)


def _split_cells(line: str) -> List[str]:
    line = line.rstrip("\r\n")
    return line.split("\t") if "\t" in line else line.split()


def read_trc_markers(path: PathLike, *, up_axis: str = "y") -> MarkerData:
    """Read a TRC file into :class:`core.io.markers.MarkerData` (metres, Z up, NaN gaps).

    Parameters
    ----------
    path : str or Path
        The ``.trc`` file.
    up_axis : {"y", "z"}
        The file's vertical axis (see the module docstring).

    Raises
    ------
    EmptyInputError
        Empty file, or a header without data rows.
    InputFormatError
        Wrong header, unknown units, truncated rows, NumFrames / NumMarkers not matching.
    InvalidValueError
        A non-numeric cell (the message names the line and the marker).
    UnknownJointError
        Two markers with the same name.
    """
    p = Path(path)
    if not p.is_file():
        raise InputFormatError("file not found", path=p)
    try:
        text = p.read_text(encoding="utf-8-sig", errors="strict")
    except UnicodeDecodeError:
        text = p.read_text(encoding="latin-1")
    lines = text.splitlines()
    if not any(l.strip() for l in lines):
        raise EmptyInputError("empty TRC file", path=p)
    if not lines[0].strip().lower().startswith("pathfiletype"):
        raise InputFormatError(
            f"not a TRC file: line 1 must start with 'PathFileType', got {lines[0][:40]!r}",
            path=p, line=1)
    if len(lines) < 5:
        raise InputFormatError("TRC header needs 5 lines (PathFileType, keys, values, marker "
                               "names, X1 Y1 Z1...)", path=p, line=len(lines))

    keys = lines[1].split()
    values = lines[2].split()
    if not keys or keys[0].lower() not in ("datarate", "camerarate"):
        raise InputFormatError("line 2 must list DataRate, CameraRate, NumFrames, NumMarkers, "
                               f"Units...; got {lines[1][:60]!r}", path=p, line=2)
    if len(values) != len(keys):
        raise InputFormatError(f"{len(keys)} header keys on line 2 but {len(values)} values",
                               path=p, line=3)
    header = {k.lower(): v for k, v in zip(keys, values)}
    for required in ("numframes", "nummarkers", "units"):
        if required not in header:
            raise InputFormatError(f"header has no {required!r} field", path=p, line=2)
    try:
        fps = float(header.get("datarate", header.get("camerarate")))
        n_frames = int(float(header["numframes"]))
        n_markers = int(float(header["nummarkers"]))
    except ValueError:
        raise InvalidValueError("DataRate, NumFrames and NumMarkers must be numbers, got "
                                f"{lines[2].strip()!r}", path=p, line=3) from None
    if not (np.isfinite(fps) and fps > 0):
        raise InvalidValueError(f"DataRate must be positive, got {fps}", path=p, line=3)
    if n_markers <= 0:
        raise EmptyInputError(f"NumMarkers is {n_markers}: no markers", path=p, line=3)
    unit = header["units"].lower()
    if unit not in UNIT_SCALE:
        raise InputFormatError(f"unknown length unit {header['units']!r}; expected mm, cm or m",
                               path=p, line=3)
    scale = UNIT_SCALE[unit]

    cells = _split_cells(lines[3])
    if len(cells) < 2 or cells[0].strip().lower() != "frame#" or \
            cells[1].strip().lower() != "time":
        raise InputFormatError("line 4 must start with 'Frame#' and 'Time' followed by the "
                               "marker names", path=p, line=4)
    names = [c.strip() for c in cells[2:] if c.strip()]
    if len(names) != n_markers:
        raise InputFormatError(f"header says NumMarkers={n_markers} but line 4 names "
                               f"{len(names)} markers", path=p, line=4)
    seen = set()
    for n in names:
        if n in seen:
            raise UnknownJointError("marker name appears twice in the TRC header", path=p,
                                    line=4, joint=n)
        seen.add(n)
    coord = lines[4].split()
    if len(coord) != 3 * n_markers or not coord or coord[0].upper() != "X1":
        raise InputFormatError(f"line 5 must hold X1 Y1 Z1 ... for {n_markers} markers "
                               f"({3 * n_markers} labels), got {len(coord)}", path=p, line=5)

    n_cols = 2 + 3 * n_markers
    rows: List[List[str]] = []
    row_lines: List[int] = []
    for i in range(5, len(lines)):
        line = lines[i]
        if not line.strip():
            continue
        c = line.rstrip("\r\n").split("\t") if "\t" in line else line.split()
        if len(c) > n_cols:
            extra = [x for x in c[n_cols:] if x.strip()]
            if extra:
                raise InputFormatError(f"{len(c)} cells, more than the {n_cols} of Frame#, Time "
                                       f"and {n_markers} markers", path=p, line=i + 1)
            c = c[:n_cols]
        elif len(c) < n_cols:
            raise InputFormatError(f"truncated row: {len(c)} cells, expected {n_cols} (Frame#, "
                                   f"Time and X/Y/Z of {n_markers} markers)", path=p, line=i + 1)
        rows.append(c)
        row_lines.append(i + 1)
    if not rows:
        raise EmptyInputError("TRC file has a header but no data rows", path=p)
    if len(rows) != n_frames:
        raise InputFormatError(f"header says NumFrames={n_frames} but the file has "
                               f"{len(rows)} data rows", path=p, line=3)

    flat = [x.strip() or "nan" for r in rows for x in r]
    try:
        data = np.array(flat, dtype=float).reshape(len(rows), n_cols)
    except ValueError:
        for r, ln in zip(rows, row_lines):
            for k, x in enumerate(r):
                try:
                    float(x.strip() or "nan")
                except ValueError:
                    where = ("Frame#", "Time")[k] if k < 2 else \
                        f"{names[(k - 2) // 3]} {'XYZ'[(k - 2) % 3]}"
                    raise InvalidValueError(f"non-numeric value {x.strip()!r} in column "
                                            f"{where}", path=p, line=ln,
                                            joint=names[(k - 2) // 3] if k >= 2 else None
                                            ) from None
        raise  # pragma: no cover - unreachable
    if np.isinf(data).any():
        r, k = np.argwhere(np.isinf(data))[0]
        raise InvalidValueError("infinite value", path=p, line=row_lines[r],
                                joint=names[(k - 2) // 3] if k >= 2 else None)
    time = data[:, 1]
    if not np.isfinite(time).all():
        r = int(np.argmax(~np.isfinite(time)))
        raise InvalidValueError("missing Time value", path=p, line=row_lines[r])
    pos = data[:, 2:].reshape(len(rows), n_markers, 3) * scale
    pos = to_z_up(pos, up_axis, path=p)
    return MarkerData(names=tuple(names), positions=pos, fps=fps, source=str(p),
                      time0=float(time[0]))


def read_trc(path: PathLike, *, marker_set: Union[str, MarkerSet] = "auto",
             static: Union[None, PathLike, MarkerData] = None,
             widths: Optional[Mapping[str, float]] = None, up_axis: str = "y") -> Motion3D:
    """Read a TRC file as canonical joints (:class:`core.types.Motion3D`, metres, Z up).

    Parameters
    ----------
    path : str or Path
        The ``.trc`` file.
    marker_set : str or MarkerSet
        ``"auto"`` (detected from the marker names), or a key of
        :data:`core.io.markers.MARKER_SETS` (``"opensim_gait2354"``, ``"opensim_rajagopal"``,
        ``"openpose"``...), or a custom :class:`~core.io.markers.MarkerSet`.
    static : path or MarkerData, optional
        A static standing trial of the same subject (TRC path or markers).  Needed for joints the
        dynamic markers cannot locate: e.g. OpenSim's ``subject01_walk1.trc`` has no knee or
        ankle markers, which ``subject01_static.trc`` supplies (see ``docs/marker_rules.md``).
    widths : mapping, optional
        Knee / ankle / elbow marker widths (m) for lateral-marker-only joints.
    up_axis : {"y", "z"}
        The file's vertical axis (default Y, the OpenSim convention).

    Returns
    -------
    Motion3D
        ``missing`` lists the canonical joints the marker set cannot give.
    """
    markers = read_trc_markers(path, up_axis=up_axis)
    if static is not None and not isinstance(static, MarkerData):
        static = read_trc_markers(static, up_axis=up_axis)
    return markers_to_motion(markers, marker_set, static=static, widths=widths)
