"""C3D motion-capture files through ezc3d: markers -> canonical joints, force plates, events.

``ezc3d`` (a maintained C3D library) is imported lazily inside the readers, so importing this
module needs numpy only.

What is read
------------
* **Markers** (``POINT``): 3D points in ``POINT:UNITS`` (mm, cm or m) -> metres.  Points that
  ezc3d marks invalid (negative residual) are NaN.  Points listed as model outputs
  (``POINT:ANGLES / FORCES / MOMENTS / POWERS / SCALARS / REACTIONS``) are not markers and are
  dropped.  When ``POINT:LABELS`` repeats a label (BMC_Gait.c3d has two ``RKNE``: lateral and
  medial) and ``POINT:DESCRIPTIONS`` are unique, the descriptions are used as marker names.
  Subject prefixes (``Daphnee:ASISr``) are kept in the names and ignored when matching marker
  sets.
* **Axes**: C3D labs are usually Z up (Vicon, Qualisys, BTS...), and coordinates are then kept
  as they are.  ``up_axis="y"`` maps a Y-up lab with the same cyclic permutation as the TRC
  reader, ``(x, y, z) -> (z, x, y)``; ``"auto"`` picks ``"y"`` only when ``POINT:Y_SCREEN`` is
  ``+Y`` (``Y_SCREEN`` describes a default view and is unreliable otherwise: Qualisys.c3d says
  ``-Z`` for a Z-up lab).
* **Force plates**: ezc3d's platform filter (types 1-4) gives, per plate and analog sample, the
  force, the moment at the plate origin, the centre of pressure and the free moment ``Tz``, all
  in the lab frame.  The force is the ground reaction on the subject (checked on Qualisys.c3d and
  BMC_Gait.c3d: vertical component positive, antero-posterior braking then propulsion).  They are
  converted to N, N m and metres and mapped with the markers' axes, so plates and markers share
  one Z-up frame.  Where the vertical force is below ``fz_threshold`` (default 20 N) the plate is
  unloaded: CoP is NaN and the free moment 0.  :attr:`core.types.ForcePlate.moment` holds the free
  moment about the CoP.
* **Events** (``EVENT:LABELS / CONTEXTS / TIMES``; times are minutes and seconds, on the same
  clock as the frames: frame ``k`` is at ``(first_frame + k) / rate``).  Without
  ``EVENT:CONTEXTS`` a label ``L...`` / ``R...`` such as ``LHS`` or ``RTO`` gets context
  ``"Left"`` / ``"Right"``.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import List, Mapping, Optional, Tuple, Union

import numpy as np

from ..errors import EmptyInputError, InputFormatError, InvalidValueError, UnknownJointError
from ..types import Event, ForcePlate, Motion3D
from .markers import MarkerData, MarkerSet, markers_to_motion
from .trc import UNIT_SCALE, to_z_up

PathLike = Union[str, Path]

__all__ = ["read_c3d", "read_c3d_markers", "read_c3d_force_plates", "read_c3d_events"]

_MOMENT_SCALE = {"nmm": 1e-3, "n.mm": 1e-3, "n*mm": 1e-3, "n mm": 1e-3, "nm": 1.0, "n.m": 1.0,
                 "n*m": 1.0, "n m": 1.0}
_NON_MARKER_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")


def _open(path: PathLike, *, force_plates: bool = False):
    """The ezc3d object of ``path``; typed errors for missing or unreadable files."""
    p = Path(path)
    if not p.is_file():
        raise InputFormatError("file not found", path=p)
    with open(p, "rb") as fh:
        head = fh.read(2)
    if len(head) == 0:
        raise EmptyInputError("empty file", path=p)
    if len(head) < 2 or head[1] != 0x50:
        raise InputFormatError("not a C3D file (byte 2 of the header is not 0x50)", path=p)
    import ezc3d  # lazy: only C3D reading needs it

    try:
        return ezc3d.c3d(str(p), extract_forceplat_data=force_plates)
    except Exception as exc:  # ezc3d raises OSError / RuntimeError / ValueError variants
        what = "force plates of " if force_plates else ""
        raise InputFormatError(f"cannot read the {what}C3D file ({exc})", path=p) from None


def _param(c3d, group: str, name: str, default=None):
    try:
        return c3d["parameters"][group][name]["value"]
    except (KeyError, TypeError):
        return default


def _strings(value) -> List[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    return [str(v) for v in np.asarray(value, dtype=object).ravel()]


def _up_axis(c3d, up_axis: str, path: Path) -> str:
    up = str(up_axis).lower()
    if up == "auto":
        ys = _strings(_param(c3d, "POINT", "Y_SCREEN"))
        return "y" if ys and ys[0].strip().upper() == "+Y" else "z"
    if up not in ("y", "z"):
        raise InvalidValueError(f"up_axis must be 'auto', 'y' or 'z', got {up_axis!r}", path=path)
    return up


def _marker_table(c3d, path: Path) -> Tuple[List[str], np.ndarray]:
    """(names, (F, M, 3) positions in file units) of the marker points."""
    pts = np.asarray(c3d["data"]["points"], dtype=float)
    n_points = pts.shape[1] if pts.ndim == 3 else 0
    if n_points == 0 or pts.shape[2] == 0:
        raise EmptyInputError("C3D file has no 3D points (no markers)", path=path)
    labels = _strings(_param(c3d, "POINT", "LABELS"))
    for extra in ("LABELS2", "LABELS3", "LABELS4"):
        labels += _strings(_param(c3d, "POINT", extra))
    labels = [l.strip() for l in labels[:n_points]]
    labels += [f"point{i + 1}" for i in range(len(labels), n_points)]
    descriptions = [d.strip() for d in _strings(_param(c3d, "POINT", "DESCRIPTIONS"))[:n_points]]
    if len(set(labels)) != len(labels):
        if len(descriptions) == n_points and all(descriptions) and \
                len(set(descriptions)) == n_points:
            labels = descriptions
        else:
            dup = next(l for l in labels if labels.count(l) > 1)
            raise UnknownJointError("marker label appears twice in POINT:LABELS and "
                                    "POINT:DESCRIPTIONS cannot tell them apart", path=path,
                                    joint=dup)
    not_markers = set()
    for g in _NON_MARKER_GROUPS:
        not_markers |= {s.strip() for s in _strings(_param(c3d, "POINT", g))}
    keep = [i for i, l in enumerate(labels) if l not in not_markers]
    if not keep:
        raise EmptyInputError("C3D file has no marker points (only model outputs)", path=path)
    xyz = np.transpose(pts[:3, keep, :], (2, 1, 0))  # (F, M, 3)
    return [labels[i] for i in keep], xyz


def _point_scale(c3d, path: Path) -> float:
    units = _strings(_param(c3d, "POINT", "UNITS"))
    unit = units[0].strip().lower() if units else "mm"
    if unit not in UNIT_SCALE:
        raise InputFormatError(f"unknown POINT:UNITS {unit!r}; expected mm, cm or m", path=path)
    return UNIT_SCALE[unit]


def _point_rate_and_time0(c3d, path: Path) -> Tuple[float, float]:
    rate = c3d["header"]["points"]["frame_rate"]
    r = _param(c3d, "POINT", "RATE")
    if r is not None and np.size(r):
        rate = float(np.ravel(r)[0])
    if not (np.isfinite(rate) and rate > 0):
        raise InvalidValueError(f"POINT:RATE must be positive, got {rate}", path=path)
    first = int(c3d["header"]["points"]["first_frame"])  # ezc3d: 0-based
    return float(rate), first / float(rate)


def _markers_from(c3d, path: Path, up_axis: str) -> MarkerData:
    names, xyz = _marker_table(c3d, path)
    rate, time0 = _point_rate_and_time0(c3d, path)
    pos = to_z_up(xyz * _point_scale(c3d, path), _up_axis(c3d, up_axis, path), path=path)
    return MarkerData(names=tuple(names), positions=pos, fps=rate, source=str(path), time0=time0)


def read_c3d_markers(path: PathLike, *, up_axis: str = "auto") -> MarkerData:
    """Markers of a C3D file as :class:`core.io.markers.MarkerData` (metres, Z up, NaN gaps).

    Raises
    ------
    InputFormatError
        Missing or unreadable file.
    EmptyInputError
        A C3D without 3D points.
    UnknownJointError
        Repeated marker labels that the descriptions cannot disambiguate.
    """
    p = Path(path)
    return _markers_from(_open(p), p, up_axis)


def _plates_from(c3d, path: Path, up_axis: str, fz_threshold: float) -> Tuple[ForcePlate, ...]:
    platforms = c3d["data"].get("platform", []) if hasattr(c3d["data"], "get") else []
    rate = float(c3d["header"]["analogs"]["frame_rate"])
    up = _up_axis(c3d, up_axis, path)
    plates = []
    for i, pf in enumerate(platforms):
        pos_unit = str(pf.get("unit_position", "mm")).strip().lower()
        mom_unit = str(pf.get("unit_moment", "Nmm")).strip().lower()
        force_unit = str(pf.get("unit_force", "N")).strip().lower()
        if pos_unit not in UNIT_SCALE or mom_unit not in _MOMENT_SCALE or force_unit != "n":
            raise InputFormatError(f"force plate {i + 1}: unsupported units (force "
                                   f"{force_unit!r}, moment {mom_unit!r}, position "
                                   f"{pos_unit!r})", path=path)
        ls, ms = UNIT_SCALE[pos_unit], _MOMENT_SCALE[mom_unit]
        force = to_z_up(np.asarray(pf["force"], dtype=float).T, up)
        cop = to_z_up(np.asarray(pf["center_of_pressure"], dtype=float).T * ls, up)
        free = to_z_up(np.asarray(pf["Tz"], dtype=float).T * ms, up)
        corners = to_z_up(np.asarray(pf["corners"], dtype=float).T * ls, up)
        unloaded = ~(np.abs(force[:, 2]) >= fz_threshold)
        cop = cop.copy()
        free = free.copy()
        cop[unloaded] = np.nan
        free[unloaded] = 0.0
        force = np.where(np.isfinite(force), force, 0.0)
        plates.append(ForcePlate(force=force, cop=cop, moment=free, rate=rate,
                                 name=f"plate{i + 1}", corners=corners))
    return tuple(plates)


def read_c3d_force_plates(path: PathLike, *, up_axis: str = "auto",
                          fz_threshold: float = 20.0) -> Tuple[ForcePlate, ...]:
    """Force plates of a C3D file (see the module docstring); ``()`` when it has none."""
    p = Path(path)
    if not (np.isfinite(fz_threshold) and fz_threshold >= 0):
        raise InvalidValueError(f"fz_threshold must be >= 0 N, got {fz_threshold}", path=p)
    return _plates_from(_open(p, force_plates=True), p, up_axis, fz_threshold)


def _events_from(c3d, path: Path) -> Tuple[Event, ...]:
    labels = [l.strip() for l in _strings(_param(c3d, "EVENT", "LABELS"))]
    if not labels:
        return ()
    used = _param(c3d, "EVENT", "USED")
    n = int(np.ravel(used)[0]) if used is not None and np.size(used) else len(labels)
    times = np.asarray(_param(c3d, "EVENT", "TIMES", []), dtype=float)
    if times.ndim == 1:
        times = times.reshape(-1, 2).T if times.size == 2 * n else times[None]
    if times.ndim != 2 or times.shape[-1] < n:
        raise InputFormatError(f"EVENT:TIMES has shape {times.shape} for {n} events", path=path)
    seconds = times[0] * 60.0 + times[1] if times.shape[0] >= 2 else times[0]
    contexts = [c.strip() for c in _strings(_param(c3d, "EVENT", "CONTEXTS"))]
    out = []
    for k in range(min(n, len(labels))):
        ctx = contexts[k] if k < len(contexts) else ""
        if not ctx:
            m = re.match(r"^([LR])[A-Z]{1,3}$", labels[k])
            ctx = {"L": "Left", "R": "Right"}[m.group(1)] if m else ""
        out.append(Event(label=labels[k], time=float(seconds[k]), context=ctx))
    return tuple(sorted(out, key=lambda e: e.time))


def read_c3d_events(path: PathLike) -> Tuple[Event, ...]:
    """Events of a C3D file, sorted by time (seconds on the frames' clock)."""
    p = Path(path)
    return _events_from(_open(p), p)


def read_c3d(path: PathLike, *, marker_set: Union[str, MarkerSet] = "auto",
             static: Union[None, PathLike, MarkerData] = None,
             widths: Optional[Mapping[str, float]] = None, up_axis: str = "auto",
             force_plates: bool = True, fz_threshold: float = 20.0) -> Motion3D:
    """Read a C3D file as canonical joints with its force plates and events.

    Parameters
    ----------
    path : str or Path
        The ``.c3d`` file.
    marker_set : str or MarkerSet
        ``"auto"`` or a key of :data:`core.io.markers.MARKER_SETS` (``"qualisys_isb"``,
        ``"bmc_gait"``, ``"plugin_gait"``, ``"pyomeca_upper"``...), or a custom set.
    static : path or MarkerData, optional
        A static trial (C3D path or markers) for joints the dynamic markers cannot locate.
    widths : mapping, optional
        Knee / ankle / elbow marker widths (m) for lateral-marker-only joints.
    up_axis : {"auto", "z", "y"}
        The lab's vertical axis (see the module docstring).
    force_plates : bool
        Read the force plates (ezc3d platform filter).  ``False`` skips them (e.g. for a plate
        type ezc3d does not support).
    fz_threshold : float
        Vertical force (N) below which a plate counts as unloaded.

    Returns
    -------
    Motion3D
        Canonical joints (``missing`` lists what the marker set cannot give), ``force_plates``
        in the same Z-up frame, ``events`` and ``time0`` on the file's clock.

    Raises
    ------
    InputFormatError
        Missing or unreadable file (the message names the path).
    EmptyInputError
        A C3D without 3D points.
    UnknownJointError
        Unknown marker set, or no canonical joint computable.
    """
    p = Path(path)
    if not (np.isfinite(fz_threshold) and fz_threshold >= 0):
        raise InvalidValueError(f"fz_threshold must be >= 0 N, got {fz_threshold}", path=p)
    c3d = _open(p, force_plates=force_plates)
    markers = _markers_from(c3d, p, up_axis)
    plates = _plates_from(c3d, p, up_axis, fz_threshold) if force_plates else ()
    events = _events_from(c3d, p)
    if static is not None and not isinstance(static, MarkerData):
        static = read_c3d_markers(static, up_axis=up_axis)
    return markers_to_motion(markers, marker_set, static=static, widths=widths,
                             force_plates=plates, events=events)
