"""OpenSim ``.mot`` / ``.sto`` tables: reader, writer, ground reaction forces.

File layout (as OpenSim writes it; checked against the Gait2354, Gait10dof18musc and Rajagopal
example files)::

    <name>
    version=1
    nRows=<rows>
    nColumns=<columns, time included>
    inDegrees=yes|no
    [other key=value lines and free text]
    endheader
    time<TAB>label1<TAB>label2 ...
    <row of numbers, tab separated>

Header lines may carry trailing tabs and rows may end with a tab; both are accepted.

* :func:`read_opensim_table` / :func:`write_opensim_table`: the table, round trip.
* :func:`read_grf_mot`: ground reaction forces as :class:`core.types.ForcePlate` objects, one per
  ``<stem>_v{x,y,z}`` / ``<stem>_p{x,y,z}`` / ``<torque stem>_{x,y,z}`` column group, e.g.
  ``ground_force`` (Gait2354 right foot), ``1_ground_force`` (left), ``ground_force_r`` /
  ``ground_force_l`` (Rajagopal).  Axes go from OpenSim's Y up to MonoKinetics' Z up by the
  same proper rotation :mod:`core.io.trc` applies to OpenSim markers, so that forces and markers
  of one lab share a frame: ``(x, y, z) -> (z, x, y)`` (OpenSim X forward, Y up, Z right ->
  X right, Y forward, Z up, the canonical skeleton's own axes).  (BVH uses Blender's importer
  mapping ``(x, -z, y)`` instead; the two differ only by a rotation about the vertical.)
* :func:`read_opensim_motion` (what :func:`core.io.read_motion` calls for ``.mot`` / ``.sto``):
  a GRF file becomes a :class:`Motion3D` with **zero joints** that carries the force plates
  (``fps`` = the GRF sample rate, ``time0`` = the first time); coordinate (IK) and moment (ID)
  tables hold no joint positions, so they raise and point to :func:`read_opensim_table`.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from ..errors import EmptyInputError, InputFormatError, InvalidValueError, ShapeError
from ..types import ForcePlate, Motion3D

PathLike = Union[str, Path]

#: OpenSim (Y up) -> MonoKinetics (Z up): (x, y, z) -> (z, x, y), as core.io.trc does.
Y_UP_TO_Z_UP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

_STANDARD_KEYS = ("version", "nRows", "nColumns", "inDegrees")


@dataclass(frozen=True)
class OpenSimTable:
    """An OpenSim storage table.

    Attributes
    ----------
    name : str
        First header line (e.g. ``"Coordinates"``).
    columns : tuple of str
        Column labels, ``time`` excluded.
    data : ndarray, shape (N, C)
        Values (degrees where ``in_degrees`` and the column is an angle; OpenSim does not say
        which columns are angles).
    time : ndarray, shape (N,)
        Seconds.
    in_degrees : bool
        The header's ``inDegrees``.
    header : dict of str to str
        Every ``key=value`` header line as written (``version``, ``nRows``, ``nColumns``,
        ``inDegrees`` and any other).
    comments : tuple of str
        Header lines that are not ``key=value`` (free text, blank lines), in order.
    source : str
        The file read ("" for a table built in memory).
    """

    name: str
    columns: Tuple[str, ...]
    data: np.ndarray
    time: np.ndarray
    in_degrees: bool = False
    header: Dict[str, str] = field(default_factory=dict)
    comments: Tuple[str, ...] = ()
    source: str = ""

    def __post_init__(self) -> None:
        data = np.asarray(self.data, dtype=float)
        time = np.asarray(self.time, dtype=float)
        cols = tuple(str(c) for c in self.columns)
        if data.ndim != 2:
            raise ShapeError(f"data must have shape (N, C), got {data.shape}",
                             path=self.source or None)
        if time.shape != (data.shape[0],):
            raise ShapeError(f"time must have shape ({data.shape[0]},), got {time.shape}",
                             path=self.source or None)
        if len(cols) != data.shape[1]:
            raise ShapeError(f"{len(cols)} column labels for {data.shape[1]} data columns",
                             path=self.source or None)
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "columns", cols)
        object.__setattr__(self, "in_degrees", bool(self.in_degrees))
        object.__setattr__(self, "header", dict(self.header))
        object.__setattr__(self, "comments", tuple(self.comments))

    @property
    def n_rows(self) -> int:
        return self.data.shape[0]

    def column(self, label: str) -> np.ndarray:
        """(N,) values of one column (``"time"`` gives the time)."""
        if label == "time":
            return self.time
        try:
            return self.data[:, self.columns.index(label)]
        except ValueError:
            raise InputFormatError(f"no column {label!r}", path=self.source or None) from None

    @property
    def rate(self) -> float:
        """Sample rate in Hz from the first and last time."""
        if self.n_rows < 2 or self.time[-1] <= self.time[0]:
            raise InvalidValueError("need 2 rows with increasing time for a sample rate",
                                    path=self.source or None)
        return (self.n_rows - 1) / float(self.time[-1] - self.time[0])


# ------------------------------------------------------------------------------ reading
def read_opensim_table(path: PathLike) -> OpenSimTable:
    """Read an OpenSim ``.mot`` / ``.sto`` file.

    Raises
    ------
    InputFormatError
        No ``endheader`` line, no column labels, no ``time`` column, a row with the wrong
        number of values, or ``nRows`` / ``nColumns`` disagreeing with the data (the message
        names the line).
    InvalidValueError
        A non-numeric value (names the line and column).
    EmptyInputError
        An empty file or a table without rows.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig", errors="replace")
    except FileNotFoundError:
        raise InputFormatError("file not found", path=path) from None
    except OSError as exc:
        raise InputFormatError(f"cannot read file ({exc})", path=path) from None
    lines = text.splitlines()
    if not any(l.strip() for l in lines):
        raise EmptyInputError("empty file", path=path)
    end = next((i for i, l in enumerate(lines) if l.strip().lower() == "endheader"), None)
    if end is None:
        raise InputFormatError("no 'endheader' line: not an OpenSim .mot/.sto file",
                               path=path, line=1)
    name = ""
    header: Dict[str, str] = {}
    header_lines: Dict[str, int] = {}
    comments: List[str] = []
    for i in range(end):
        raw = lines[i].rstrip()
        s = raw.strip()
        if i == 0 and "=" not in s:
            name = s
            continue
        key, sep, value = s.partition("=")
        if sep and key.strip() and " " not in key.strip():
            header[key.strip()] = value.strip()
            header_lines[key.strip()] = i + 1
        else:
            comments.append(raw)
    k = end + 1
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k >= len(lines):
        raise InputFormatError("no column labels after 'endheader'", path=path, line=end + 1)
    label_line = k + 1
    labels = [c.strip() for c in (lines[k].split("\t") if "\t" in lines[k] else lines[k].split())]
    while labels and not labels[-1]:
        labels.pop()
    if not labels or labels[0].lower() != "time":
        raise InputFormatError(f"the first column must be 'time', got {labels[:1]}",
                               path=path, line=label_line)
    if any(not c for c in labels):
        raise InputFormatError("empty column label", path=path, line=label_line)
    ncol = len(labels)
    rows: List[List[str]] = []
    row_lines: List[int] = []
    for i in range(k + 1, len(lines)):
        vals = lines[i].split()
        if not vals:
            continue
        if len(vals) != ncol:
            raise InputFormatError(f"row has {len(vals)} values, the labels name {ncol} columns",
                                   path=path, line=i + 1)
        rows.append(vals)
        row_lines.append(i + 1)
    try:
        arr = np.array(rows, dtype=float).reshape(len(rows), ncol)
    except ValueError:
        for vals, ln in zip(rows, row_lines):
            for c, v in enumerate(vals):
                try:
                    float(v)
                except ValueError:
                    raise InvalidValueError(f"non-numeric value {v!r}", path=path, line=ln,
                                            joint=labels[c]) from None
        raise  # pragma: no cover
    if arr.shape[0] == 0:
        raise EmptyInputError("the table has no rows", path=path, line=label_line)
    n_rows_key = "nRows" if "nRows" in header else ("datarows" if "datarows" in header else None)
    n_cols_key = ("nColumns" if "nColumns" in header
                  else ("datacolumns" if "datacolumns" in header else None))
    for key, actual in ((n_rows_key, arr.shape[0]), (n_cols_key, ncol)):
        if key is None:
            continue
        try:
            declared = int(header[key])
        except ValueError:
            raise InvalidValueError(f"'{key}={header[key]}' is not an integer", path=path,
                                    line=header_lines[key]) from None
        if declared != actual:
            what = "rows" if key in ("nRows", "datarows") else "columns (time included)"
            raise InputFormatError(f"header says {key}={declared}, the file has {actual} {what}",
                                   path=path, line=header_lines[key])
    if np.isinf(arr[:, 0]).any() or np.isnan(arr[:, 0]).any():
        r = int(np.argwhere(~np.isfinite(arr[:, 0]))[0][0])
        raise InvalidValueError("non-finite time", path=path, line=row_lines[r])
    in_deg = header.get("inDegrees", "no").strip().lower() in ("yes", "true", "1")
    return OpenSimTable(name=name, columns=tuple(labels[1:]), data=arr[:, 1:], time=arr[:, 0],
                        in_degrees=in_deg, header=header, comments=tuple(comments),
                        source=str(path))


# ------------------------------------------------------------------------------ writing
def write_opensim_table(table: OpenSimTable, path: PathLike, *, precision: int = 8) -> None:
    """Write ``table`` in OpenSim's storage format (see the module docstring).

    ``nRows`` / ``nColumns`` / ``inDegrees`` are written from the table itself, every other
    ``header`` entry and the ``comments`` follow in their order, then ``endheader``, the tab
    separated labels and the rows (each value ``%16.<precision>f``, as OpenSim's Storage
    writes them, tab separated, LF line ends).
    """
    if not isinstance(table, OpenSimTable):
        raise InvalidValueError(f"expected an OpenSimTable, got {type(table).__name__}")
    path = Path(path)
    n, c = table.data.shape
    head = [table.name or path.stem,
            f"version={table.header.get('version', '1')}",
            f"nRows={n}",
            f"nColumns={c + 1}",
            f"inDegrees={'yes' if table.in_degrees else 'no'}"]
    head += [f"{k}={v}" for k, v in table.header.items()
             if k not in _STANDARD_KEYS and k not in ("datarows", "datacolumns")]
    head += list(table.comments)
    head += ["endheader", "\t".join(("time",) + table.columns)]
    fmt = f"%16.{int(precision)}f"
    full = np.column_stack([table.time, table.data])
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("\n".join(head) + "\n")
        np.savetxt(fh, full, fmt=fmt, delimiter="\t")


# ---------------------------------------------------------------------------------- GRF
_FORCE_V = re.compile(r"^(?P<stem>.*force.*)_v(?P<axis>[xyz])$", re.IGNORECASE)


def _grf_groups(columns: Tuple[str, ...]) -> List[Tuple[str, List[int], List[int], List[int]]]:
    """(force stem, v columns, p columns, torque columns) per plate; -1 where absent."""
    index = {c: i for i, c in enumerate(columns)}
    stems: List[str] = []
    for c in columns:
        m = _FORCE_V.match(c)
        if m and m.group("stem") not in stems:
            stems.append(m.group("stem"))
    out = []
    for stem in stems:
        v = [index.get(f"{stem}_v{a}", -1) for a in "xyz"]
        if min(v) < 0:
            continue
        p = [index.get(f"{stem}_p{a}", -1) for a in "xyz"]
        tstem = re.sub("force", "torque", stem, flags=re.IGNORECASE)
        t = [index.get(f"{tstem}_{a}", -1) for a in "xyz"]
        out.append((stem, v, p, t))
    return out


def _external_loads_names(xml_path: Path) -> Dict[str, str]:
    """force stem -> plate name from an OpenSim ExternalLoads XML (``<ExternalForce>``)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(xml_path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputFormatError(f"cannot parse the ExternalLoads XML ({exc})",
                               path=xml_path) from None
    names: Dict[str, str] = {}
    for ef in root.iter("ExternalForce"):
        fid = (ef.findtext("force_identifier") or "").strip()
        body = (ef.findtext("applied_to_body") or "").strip()
        if not fid:
            continue
        stem = fid[:-2] if fid.endswith("_v") else fid.rstrip("_")
        names[stem] = _side_name(body) or ef.get("name", "") or stem
    return names


def _side_name(label: str) -> str:
    low = label.lower()
    if re.search(r"(^|_)r(_|$)", low) or low.startswith("right"):
        return "right"
    if re.search(r"(^|_)l(_|$)", low) or low.startswith("left"):
        return "left"
    return ""


def read_grf_mot(path: PathLike, *, external_loads: Optional[PathLike] = None,
                 cop_threshold: float = 10.0) -> Tuple[ForcePlate, ...]:
    """Ground reaction forces of an OpenSim GRF ``.mot`` as force plates (Z up).

    Parameters
    ----------
    path : str or Path
        The GRF ``.mot`` / ``.sto``.
    external_loads : str or Path, optional
        OpenSim ExternalLoads XML naming which body each force acts on.  Default: the
        ``<stem>.xml`` beside ``path`` when it exists.  A plate acting on a ``*_r`` body is
        named ``"right"``, on a ``*_l`` body ``"left"``.  Without XML the name comes from the
        column stem (``ground_force_r`` -> ``"right"``) or is the stem itself
        (``"ground_force"``, ``"1_ground_force"``).
    cop_threshold : float
        CoP is set to NaN where the force magnitude is below this (N): the CoP of an unloaded
        plate is meaningless (Rajagopal's file holds hundreds of metres there).

    Returns
    -------
    tuple of ForcePlate
        ``force`` N, ``cop`` m, ``moment`` = the file's ground torque (about the CoP, N m),
        ``rate`` from the time column, in the column order of the file.

    Raises
    ------
    InputFormatError
        No ``*force*_v{x,y,z}`` column group, non-uniform time, plus everything
        :func:`read_opensim_table` raises.
    """
    table = read_opensim_table(path)
    return _plates_from_table(table, Path(path), external_loads, cop_threshold)


def _plates_from_table(table: OpenSimTable, path: Path, external_loads, cop_threshold
                       ) -> Tuple[ForcePlate, ...]:
    groups = _grf_groups(table.columns)
    if not groups:
        raise InputFormatError("no ground reaction force columns (<stem>_vx, _vy, _vz)",
                               path=path)
    rate = _uniform_rate(table, path)
    xml = Path(external_loads) if external_loads is not None else path.with_suffix(".xml")
    names = _external_loads_names(xml) if (external_loads is not None or xml.is_file()) else {}
    plates = []
    for stem, v, p, t in groups:
        force = table.data[:, v] @ Y_UP_TO_Z_UP.T
        if min(p) >= 0:
            cop = table.data[:, p] @ Y_UP_TO_Z_UP.T
        else:
            cop = np.full_like(force, np.nan)
        cop = np.where((np.linalg.norm(force, axis=1) < cop_threshold)[:, None], np.nan, cop)
        moment = np.zeros_like(force)
        for a, col in enumerate(t):
            if col >= 0:
                moment[:, a] = table.data[:, col]
        moment = moment @ Y_UP_TO_Z_UP.T
        name = names.get(stem) or _side_name(stem) or stem
        plates.append(ForcePlate(force=force, cop=cop, moment=moment, rate=rate, name=name))
    return tuple(plates)


def _uniform_rate(table: OpenSimTable, path: Path) -> float:
    rate = table.rate
    dt = 1.0 / rate
    expect = table.time[0] + np.arange(table.n_rows) * dt
    dev = np.abs(table.time - expect)
    if dev.max() > 0.5 * dt:
        r = int(dev.argmax())
        raise InputFormatError(f"time is not uniformly sampled near t={table.time[r]:g} s",
                               path=path, line=None)
    return float(rate)


def is_grf_table(table: OpenSimTable) -> bool:
    """True when the table has at least one ``<stem>_v{x,y,z}`` force column group."""
    return bool(_grf_groups(table.columns))


def read_opensim_motion(path: PathLike, **kwargs) -> Motion3D:
    """A GRF ``.mot`` as a :class:`Motion3D` with zero joints carrying the force plates.

    Keyword arguments go to :func:`read_grf_mot` (``external_loads``, ``cop_threshold``).

    Raises
    ------
    InputFormatError
        The table is not a GRF table (IK coordinates, ID moments...): those hold no joint
        positions; read them with :func:`read_opensim_table`.
    """
    path = Path(path)
    table = read_opensim_table(path)
    if not is_grf_table(table):
        raise InputFormatError(
            f"OpenSim table {table.name!r} holds {', '.join(table.columns[:3])}, ...: model "
            "coordinates or forces, not joint positions or ground reaction forces; read it with "
            "core.io.opensim.read_opensim_table", path=path)
    plates = _plates_from_table(table, path, kwargs.pop("external_loads", None),
                                kwargs.pop("cop_threshold", 10.0))
    if kwargs:
        raise InvalidValueError(f"unexpected arguments {sorted(kwargs)}", path=path)
    return Motion3D(positions=np.zeros((table.n_rows, 0, 3)), fps=plates[0].rate, joints=(),
                    source=str(path), force_plates=plates, time0=float(table.time[0]))
