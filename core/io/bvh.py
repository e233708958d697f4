"""BVH (Biovision Hierarchy) reader: hierarchy, motion, forward kinematics, canonical joints.

:func:`read_bvh` returns a :class:`core.types.Motion3D` in metres, right-handed, Z up.
:func:`load_bvh` gives the parsed file (:class:`BvhFile`) and :func:`bvh_forward_kinematics`
the positions and orientations of every hierarchy joint and End Site, in file units and axes.

Conventions (the ones the CMU "MotionBuilder-friendly" conversion and Blender's importer use)
---------------------------------------------------------------------------------------------
* Rotation channels are Euler angles in degrees, applied in the order they are listed:
  ``CHANNELS 3 Zrotation Yrotation Xrotation`` means ``R_local = Rz(z) @ Ry(y) @ Rx(x)``, and a
  point ``p`` of a child segment is ``p_parent = R_local @ p + t``.  Any order and any subset
  of the three axes is accepted.
* Position channels give the joint's translation in its parent's frame and *replace* the
  matching components of ``OFFSET`` (Blender's convention; for the usual root with
  ``OFFSET 0 0 0`` this equals adding them).
* Axes: BVH is Y up.  ``(x, y, z)_bvh -> (x, -z, y)``, a +90 deg rotation about X (what
  Blender's importer does with its default ``forward=-Z, up=Y``): the subject stands along +Z,
  BVH's -Z (forward in CMU) becomes +Y, handedness is kept (determinant +1).
* Units: see :func:`detect_bvh_scale`.  CMU units become metres with the factor 0.056444.

Canonical joints (table)
------------------------
Names are matched case-insensitively, ignoring ``_ - . :`` and a ``namespace:`` prefix, and
with any of the side forms ``Left<Part>``, ``L<Part>``, ``<Part>Left``, ``<Part>L`` (right alike).
Each canonical joint takes the *origin* of the first candidate found (or an End Site where said):

=============  ===================================================================================
canonical      BVH joint (first found)
=============  ===================================================================================
pelvis         midpoint of the two hip joints' origins (the canonical definition); the root's
               origin when a hip is missing.  In CMU files the hip midpoint lies 1.9 units
               (about 10 cm) below the ``Hips`` origin.
lumbar         ``LowerBack``, ``Spine``, ``Abdomen``, ``Spine0``, ``Torso``.  (CMU: ``LowerBack``,
               whose origin is the ``Hips`` origin.)
thorax         files with a ``LowerBack`` joint (CMU/ASF layout): ``Spine``.  Others:
               ``Spine1``, ``Chest``, ``Spine2``, ``Spine3``, ``UpperChest``.  (CMU's ``Spine1``
               origin coincides with ``Neck``'s, so it cannot be the thorax there.)
neck           ``Neck``, ``Neck1``, ``Neck01``.
head           the End Site of ``Head`` (as :mod:`core.skeleton` defines), else ``Head``'s origin.
shoulders      ``Arm``, ``UpArm``, ``UpperArm``, ``Humerus``, ``Shoulder``  (CMU ``LeftArm``;
               ``LeftShoulder`` is CMU's clavicle and is picked only when no arm joint exists,
               as in the ``Collar/Shoulder/Elbow`` layout).
elbows         ``ForeArm``, ``LowArm``, ``LowerArm``, ``Elbow``, ``Radius``.
wrists         ``Hand``, ``Wrist``.
hips           ``UpLeg``, ``Thigh``, ``UpperLeg``, ``Hip``, ``Femur``.
knees          ``Leg``, ``LowLeg``, ``LowerLeg``, ``Shin``, ``Knee``, ``Calf``, ``Tibia``.
ankles         ``Foot``, ``Ankle``.
toes           ``ToeBase``, ``Toe``, ``Toes``, ``Ball``; else the ankle joint's End Site.
heels          none in CMU: *derived* (``derive_heel=True``, the default) as a point rigidly
               attached to the ankle joint.  In the rest pose (all rotations zero; the CMU rest
               pose has the sole level) it sits at the toe joint's height and behind the ankle
               by :data:`HEEL_BACK_FRACTION` of the horizontal ankle-to-toe distance.  It follows
               the foot's orientation in every frame.  With ``derive_heel=False`` the heels are
               reported in ``missing``.
=============  ===================================================================================

Hierarchy joints not in the table are used for the kinematics and otherwise ignored; canonical
joints not found are reported in ``Motion3D.missing``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from ..errors import EmptyInputError, InputFormatError, InvalidValueError
from ..skeleton import JOINTS
from ..types import Motion3D

PathLike = Union[str, Path]

#: CMU length unit in metres (the database's documented scale).
CMU_UNIT_M = 0.056444

#: The heel sits behind the ankle by this fraction of the horizontal ankle-to-toe distance
#: (anatomy: ankle centre to metatarsal heads about 13 cm, heel contact 3-5 cm behind the ankle).
HEEL_BACK_FRACTION = 0.35

#: BVH (Y up) -> MonoKinetics (Z up): (x, y, z) -> (x, -z, y).
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

_AXES = {"x": 0, "y": 1, "z": 2}
_CHANNEL_RE = re.compile(r"^([XYZ])(position|rotation)$", re.IGNORECASE)


@dataclass(frozen=True)
class BvhFile:
    """A parsed BVH file (file units and axes, nothing converted).

    Attributes
    ----------
    path : str
        The file.
    names : tuple of str
        Node names in file order; End Sites are named ``"<parent>_End"``.
    parents : tuple of int
        Index of every node's parent (-1 for the root); parents come first.
    offsets : ndarray, shape (N, 3)
        ``OFFSET`` of every node, file units.
    channels : tuple of tuple of str
        Channel names of every node (empty for End Sites), e.g. ``("Zrotation", ...)``.
    channel_start : tuple of int
        Column of every node's first channel in :attr:`motion`.
    is_end : tuple of bool
        True for End Sites.
    motion : ndarray, shape (F, C)
        One row per frame, C = total number of channels.
    frame_time : float
        Seconds per frame, as printed.
    fps : float
        Frame rate: the nearest whole number of Hz when ``1 / fps`` agrees with the printed
        frame time to its last printed decimal (``.0083333`` -> 120, ``0.0333333`` -> 30),
        else ``1 / frame_time``.
    motion_line : int
        1-based line of the first motion row (row ``i`` is line ``motion_line + i`` when the
        file has no blank lines between rows).
    """

    path: str
    names: Tuple[str, ...]
    parents: Tuple[int, ...]
    offsets: np.ndarray
    channels: Tuple[Tuple[str, ...], ...]
    channel_start: Tuple[int, ...]
    is_end: Tuple[bool, ...]
    motion: np.ndarray
    frame_time: float
    fps: float
    motion_line: int

    @property
    def n_frames(self) -> int:
        return self.motion.shape[0]

    def index(self, name: str) -> int:
        return self.names.index(name)

    def rotation_columns(self) -> np.ndarray:
        """Columns of :attr:`motion` that are rotation channels."""
        cols = [self.channel_start[i] + k for i, ch in enumerate(self.channels)
                for k, c in enumerate(ch) if c.lower().endswith("rotation")]
        return np.array(cols, dtype=int)


# ----------------------------------------------------------------------------------- parsing
def _tokens(lines: Sequence[str], start: int, stop: int):
    for ln in range(start, stop):
        for tok in lines[ln].split():
            yield tok, ln + 1


def load_bvh(path: PathLike) -> BvhFile:
    """Parse a BVH file.

    Parameters
    ----------
    path : str or Path
        The ``.bvh`` file.

    Returns
    -------
    BvhFile

    Raises
    ------
    InputFormatError
        Missing ``HIERARCHY`` / ``MOTION``, a malformed hierarchy, a truncated file, a row with
        the wrong number of values, or more / fewer rows than ``Frames:`` says (message names
        the line).
    InvalidValueError
        A non-numeric or non-finite value (names the line).
    EmptyInputError
        ``Frames: 0`` or an empty file.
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
    motion_idx = next((i for i, l in enumerate(lines) if l.strip().upper() == "MOTION"), None)
    first = next(i for i, l in enumerate(lines) if l.strip())
    if lines[first].strip().upper() != "HIERARCHY":
        raise InputFormatError("not a BVH file: the first line must be 'HIERARCHY'",
                               path=path, line=first + 1)
    hier_end = motion_idx if motion_idx is not None else len(lines)
    names, parents, offsets, channels, is_end = _parse_hierarchy(path, lines, first + 1, hier_end)
    if motion_idx is None:
        raise InputFormatError("no MOTION section (file truncated after the hierarchy?)",
                               path=path, line=len(lines))
    starts, c = [], 0
    for ch in channels:
        starts.append(c)
        c += len(ch)
    n_channels = c
    frames, frame_time, fps, row0 = _parse_motion_header(path, lines, motion_idx)
    motion = _parse_rows(path, lines, row0, frames, n_channels)
    return BvhFile(path=str(path), names=tuple(names), parents=tuple(parents),
                   offsets=np.asarray(offsets, dtype=float).reshape(-1, 3),
                   channels=tuple(tuple(ch) for ch in channels), channel_start=tuple(starts),
                   is_end=tuple(is_end), motion=motion, frame_time=frame_time,
                   fps=fps, motion_line=row0 + 1)


def _parse_hierarchy(path, lines, start, stop):
    toks = list(_tokens(lines, start, stop))
    names: List[str] = []
    parents: List[int] = []
    offsets: List[List[float]] = []
    channels: List[List[str]] = []
    is_end: List[bool] = []
    stack: List[int] = []
    pending: Optional[int] = None  # node declared, '{' expected
    i = 0
    last_line = toks[-1][1] if toks else start

    def need(k: int) -> None:
        if i + k >= len(toks):
            raise InputFormatError("hierarchy ends unexpectedly (file truncated?)",
                                   path=path, line=last_line)

    def num(tok: str, ln: int) -> float:
        try:
            v = float(tok)
        except ValueError:
            raise InvalidValueError(f"non-numeric value {tok!r} in the hierarchy",
                                    path=path, line=ln) from None
        if not np.isfinite(v):
            raise InvalidValueError(f"non-finite value {tok!r} in the hierarchy",
                                    path=path, line=ln)
        return v

    roots = 0
    while i < len(toks):
        tok, ln = toks[i]
        key = tok.upper()
        if key in ("ROOT", "JOINT"):
            need(1)
            if key == "ROOT":
                roots += 1
                if stack or roots > 1:
                    raise InputFormatError("only one ROOT at the top level is supported",
                                           path=path, line=ln)
            elif not stack:
                raise InputFormatError("JOINT outside of any ROOT", path=path, line=ln)
            name = toks[i + 1][0]
            if name in names:
                raise InputFormatError(f"duplicate joint name {name!r}", path=path, line=ln)
            names.append(name)
            parents.append(stack[-1] if stack else -1)
            offsets.append([0.0, 0.0, 0.0])
            channels.append([])
            is_end.append(False)
            pending = len(names) - 1
            i += 2
        elif key == "END":
            need(1)
            if not stack:
                raise InputFormatError("End Site outside of any joint", path=path, line=ln)
            names.append(f"{names[stack[-1]]}_End")
            parents.append(stack[-1])
            offsets.append([0.0, 0.0, 0.0])
            channels.append([])
            is_end.append(True)
            pending = len(names) - 1
            i += 2  # 'End' 'Site'
        elif tok == "{":
            if pending is None:
                raise InputFormatError("'{' without a joint", path=path, line=ln)
            stack.append(pending)
            pending = None
            i += 1
        elif tok == "}":
            if not stack:
                raise InputFormatError("unbalanced '}'", path=path, line=ln)
            stack.pop()
            i += 1
        elif key == "OFFSET":
            need(3)
            if not stack:
                raise InputFormatError("OFFSET outside of a joint", path=path, line=ln)
            offsets[stack[-1]] = [num(t, l) for t, l in toks[i + 1:i + 4]]
            i += 4
        elif key == "CHANNELS":
            need(1)
            if not stack or is_end[stack[-1]]:
                raise InputFormatError("CHANNELS outside of a joint", path=path, line=ln)
            try:
                n = int(toks[i + 1][0])
            except ValueError:
                raise InvalidValueError(f"channel count {toks[i + 1][0]!r} is not an integer",
                                        path=path, line=ln) from None
            if not 0 <= n <= 6:
                raise InputFormatError(f"{n} channels (0-6 allowed)", path=path, line=ln)
            need(1 + n)
            chans = [t for t, _ in toks[i + 2:i + 2 + n]]
            for t, l in toks[i + 2:i + 2 + n]:
                if not _CHANNEL_RE.match(t):
                    raise InputFormatError(f"unknown channel {t!r}", path=path, line=l,
                                           joint=names[stack[-1]])
            channels[stack[-1]] = chans
            i += 2 + n
        else:
            raise InputFormatError(f"unexpected token {tok!r} in the hierarchy",
                                   path=path, line=ln)
    if stack or pending is not None:
        raise InputFormatError("hierarchy not closed (missing '}'; file truncated?)",
                               path=path, line=last_line)
    if not names:
        raise InputFormatError("hierarchy has no ROOT", path=path, line=start + 1)
    return names, parents, offsets, channels, is_end


def _parse_motion_header(path, lines, motion_idx):
    i = motion_idx + 1
    vals = {}
    for key in ("frames", "frame time"):
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise InputFormatError(f"file ends before the '{key.title()}:' line (truncated?)",
                                   path=path, line=len(lines))
        head, sep, value = lines[i].partition(":")
        if not sep or head.strip().lower() != key:
            raise InputFormatError(f"expected '{key.title()}: <value>', got {lines[i].strip()!r}",
                                   path=path, line=i + 1)
        vals[key] = (value.strip(), i + 1)
        i += 1
    (fs, fl), (ts, tl) = vals["frames"], vals["frame time"]
    try:
        frames = int(fs)
    except ValueError:
        raise InvalidValueError(f"'Frames: {fs}' is not an integer", path=path, line=fl) from None
    try:
        frame_time = float(ts)
    except ValueError:
        raise InvalidValueError(f"'Frame Time: {ts}' is not a number", path=path,
                                line=tl) from None
    if frames < 0:
        raise InvalidValueError(f"negative frame count {frames}", path=path, line=fl)
    if frames == 0:
        raise EmptyInputError("'Frames: 0': the file holds no motion", path=path, line=fl)
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise InvalidValueError(f"frame time must be positive, got {ts}", path=path, line=tl)
    return frames, frame_time, _snap_fps(ts, frame_time), i


def _snap_fps(printed: str, frame_time: float) -> float:
    """Whole-number frame rate when the printed frame time is its rounding or truncation."""
    mantissa = printed.lower().split("e")[0]
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    whole = round(1.0 / frame_time)
    if whole >= 1 and "e" not in printed.lower() and \
            abs(1.0 / whole - frame_time) <= 10.0 ** (-decimals) * (1 + 1e-9):
        return float(whole)
    return 1.0 / frame_time


def _parse_rows(path, lines, row0, frames, n_channels) -> np.ndarray:
    rows: List[str] = []
    row_lines: List[int] = []
    for ln in range(row0, len(lines)):
        s = lines[ln].strip()
        if not s:
            continue
        rows.append(s)
        row_lines.append(ln + 1)
    if len(rows) < frames:
        if rows:
            last = rows[-1].split()
            if len(last) != n_channels:
                raise InputFormatError(
                    f"frame {len(rows) - 1} has {len(last)} values, the hierarchy has "
                    f"{n_channels} channels (file truncated?)", path=path, line=row_lines[-1])
        raise InputFormatError(
            f"file ends after {len(rows)} of the {frames} frames 'Frames:' announces "
            f"(truncated?)", path=path, line=len(lines))
    if len(rows) > frames:
        raise InputFormatError(
            f"{len(rows)} motion rows but 'Frames: {frames}'", path=path,
            line=row_lines[frames])
    flat: List[str] = []
    for k, (s, ln) in enumerate(zip(rows, row_lines)):
        vals = s.split()
        if len(vals) != n_channels:
            hint = " (file truncated?)" if k == len(rows) - 1 else ""
            raise InputFormatError(
                f"frame {k} has {len(vals)} values, the hierarchy has {n_channels} channels"
                + hint, path=path, line=ln)
        flat.extend(vals)
    try:
        data = np.array(flat, dtype=float).reshape(frames, n_channels)
    except ValueError:
        for s, ln in zip(rows, row_lines):
            for v in s.split():
                try:
                    float(v)
                except ValueError:
                    raise InvalidValueError(f"non-numeric value {v!r}", path=path,
                                            line=ln) from None
        raise  # pragma: no cover - every value parsed singly but not together
    bad = ~np.isfinite(data)
    if bad.any():
        r = int(np.argwhere(bad)[0][0])
        raise InvalidValueError("non-finite value (nan/inf)", path=path, line=row_lines[r],
                                frame=r)
    return data


# ----------------------------------------------------------------------------- kinematics
def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotation matrices about one coordinate axis; ``angle`` in radians."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def bvh_forward_kinematics(bvh: BvhFile, frames: Optional[np.ndarray] = None
                           ) -> Tuple[np.ndarray, np.ndarray]:
    """Global positions and orientations of every node, vectorised over frames.

    Parameters
    ----------
    bvh : BvhFile
    frames : array of int, optional
        Frames to evaluate (default all).

    Returns
    -------
    positions : ndarray, shape (F, N, 3)
        Node origins (End Sites included), file units and axes.
    rotations : ndarray, shape (F, N, 3, 3)
        Global orientation of every node's frame (End Sites: their parent's).
    """
    motion = bvh.motion if frames is None else bvh.motion[np.asarray(frames, dtype=int)]
    F, N = motion.shape[0], len(bvh.names)
    pos = np.empty((F, N, 3))
    rot = np.empty((F, N, 3, 3))
    for n in range(N):
        t = np.broadcast_to(bvh.offsets[n], (F, 3)).copy()
        R = None
        c0 = bvh.channel_start[n]
        for k, ch in enumerate(bvh.channels[n]):
            m = _CHANNEL_RE.match(ch)
            axis = _AXES[m.group(1).lower()]
            col = motion[:, c0 + k]
            if m.group(2).lower() == "position":
                t[:, axis] = col
            else:
                Rk = _axis_rotation(axis, np.deg2rad(col))
                R = Rk if R is None else R @ Rk
        p = bvh.parents[n]
        if p < 0:
            pos[:, n] = t
            rot[:, n] = np.eye(3) if R is None else R
        else:
            pos[:, n] = pos[:, p] + np.einsum("fij,fj->fi", rot[:, p], t)
            rot[:, n] = rot[:, p] if R is None else rot[:, p] @ R
    return pos, rot


def rest_positions(bvh: BvhFile) -> np.ndarray:
    """(N, 3) node origins in the rest pose (all channels zero, offsets only), file units."""
    N = len(bvh.names)
    pos = np.zeros((N, 3))
    for n in range(N):
        p = bvh.parents[n]
        pos[n] = bvh.offsets[n] + (pos[p] if p >= 0 else 0.0)
    return pos


# ---------------------------------------------------------------------------------- units
def detect_bvh_scale(bvh: BvhFile) -> Tuple[float, str]:
    """Metres per file unit, from the rest pose's hip height.

    Rule: ``h`` = height of the root above the lowest node of the rest pose (offsets only, Y up;
    for a standing humanoid, the hip height).  When the root is not above the rest pose's
    lowest point (h < 1e-9) the rest pose's total Y extent is used instead.

    ======================  ==================  ===========
    h (file units)          unit                metres/unit
    ======================  ==================  ===========
    0.3 - 2.5               metres              1
    4 - 30                  CMU units           0.056444
    30 - 250                centimetres         0.01
    300 - 2500              millimetres         0.001
    ======================  ==================  ===========

    CMU hip heights are 14-18 units (0.8-1.0 m).  Anything else (e.g. inches, feet) raises
    :class:`InvalidValueError`; pass ``scale=`` to :func:`read_bvh` then.

    Returns
    -------
    (factor, unit_name)
    """
    rest = rest_positions(bvh)
    y = rest[:, 1]
    h = float(y[0] - y.min())
    if h < 1e-9:
        h = float(y.max() - y.min())
    for lo, hi, factor, unit in ((0.3, 2.5, 1.0, "m"), (4.0, 30.0, CMU_UNIT_M, "cmu"),
                                 (30.0, 250.0, 0.01, "cm"), (300.0, 2500.0, 0.001, "mm")):
        if lo <= h <= hi:
            return factor, unit
    raise InvalidValueError(
        f"cannot tell the length unit: rest-pose hip height is {h:g} file units (expected "
        "0.3-2.5 m, 4-30 CMU units, 30-250 cm or 300-2500 mm); pass scale=<metres per unit>",
        path=bvh.path)


# ------------------------------------------------------------------------- T-pose frames
def _is_converter_pose(row: np.ndarray, rot_cols: np.ndarray, root_rot_cols: np.ndarray) -> bool:
    r = row[rot_cols]
    return bool(np.all(row[root_rot_cols] == 0.0) and np.all(r == np.round(r)))


def detect_tpose_frames(bvh: BvhFile) -> int:
    """Number of leading converter rest-pose frames (0, 1 or 2) that ``drop_tpose="auto"`` drops.

    Rule: a frame is a *converter pose* when its root rotation channels are exactly zero and
    every rotation channel is a whole number of degrees (the CMU converter writes a T-pose
    such as ``0 0 0 ... -21 0 0 ... 21 ...`` as frame 0; 07_12 adds an all-zero frame 1;
    captured frames carry 4 decimals and are never whole).  A leading run of 1 or 2 converter
    poses followed by a captured frame is dropped; a longer run (or a file of converter poses
    only, e.g. a key-framed or synthetic file) is kept whole.
    """
    rot_cols = bvh.rotation_columns()
    root_rot = np.array([bvh.channel_start[0] + k for k, c in enumerate(bvh.channels[0])
                         if c.lower().endswith("rotation")], dtype=int)
    if rot_cols.size == 0:
        return 0
    run = 0
    while run < min(3, bvh.n_frames) and _is_converter_pose(bvh.motion[run], rot_cols, root_rot):
        run += 1
    if run in (1, 2) and run < bvh.n_frames:
        return run
    return 0


# ---------------------------------------------------------------------- canonical joints
_SIDE_PARTS = {
    "shoulder": ("arm", "uparm", "upperarm", "humerus", "shoulder"),
    "elbow": ("forearm", "lowarm", "lowerarm", "elbow", "radius"),
    "wrist": ("hand", "wrist"),
    "hip": ("upleg", "thigh", "upperleg", "hip", "femur"),
    "knee": ("leg", "lowleg", "lowerleg", "shin", "knee", "calf", "tibia"),
    "ankle": ("foot", "ankle"),
    "toe": ("toebase", "toe", "toes", "ball"),
}
_SIDE_WORDS = {"l": ("left", "l"), "r": ("right", "r")}
_MID = {
    "lumbar": ("lowerback", "spine", "abdomen", "spine0", "torso"),
    "thorax": ("spine1", "chest", "spine2", "spine3", "upperchest"),
    "neck": ("neck", "neck1", "neck01"),
    "head": ("head",),
}


def _norm(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.rsplit(":", 1)[-1].lower())


def map_bvh_joints(bvh: BvhFile) -> Dict[str, Union[int, Tuple[int, int]]]:
    """Which BVH node gives each canonical joint (see the module table).

    Returns
    -------
    dict
        canonical name -> node index, or ``("mid", i, j)`` for a midpoint of two nodes
        (pelvis).  Heels are never in it (they are derived in :func:`read_bvh`).
    """
    lookup: Dict[str, int] = {}
    for i, (n, end) in enumerate(zip(bvh.names, bvh.is_end)):
        if not end:
            lookup.setdefault(_norm(n), i)
    found: Dict[str, object] = {}

    def first(cands):
        for c in cands:
            if c in lookup:
                return lookup[c]
        return None

    for side, words in _SIDE_WORDS.items():
        for part, cands in _SIDE_PARTS.items():
            forms = [f for c in cands for f in
                     (words[0] + c, words[1] + c, c + words[0], c + words[1])]
            idx = first(forms)
            if idx is not None:
                found[f"{side}_{part}"] = idx
        if f"{side}_toe" not in found and f"{side}_ankle" in found:
            a = found[f"{side}_ankle"]
            ends = [i for i, (p, e) in enumerate(zip(bvh.parents, bvh.is_end)) if e and p == a]
            if ends:
                found[f"{side}_toe"] = ends[0]
    cmu_layout = "lowerback" in lookup
    for name, cands in _MID.items():
        if name == "thorax" and cmu_layout:
            cands = ("spine",)
        idx = first(cands)
        if idx is not None:
            found[name] = idx
    if "head" in found:
        ends = [i for i, (p, e) in enumerate(zip(bvh.parents, bvh.is_end))
                if e and p == found["head"]]
        if ends:
            found["head"] = ends[0]
    if "l_hip" in found and "r_hip" in found:
        found["pelvis"] = ("mid", found["l_hip"], found["r_hip"])
    else:
        found["pelvis"] = 0
    return found  # type: ignore[return-value]


def _heel_offset(rest: np.ndarray, ankle: int, toe: int) -> np.ndarray:
    """Heel position relative to the ankle in the rest pose (file axes, Y up)."""
    d = rest[toe] - rest[ankle]
    return np.array([-HEEL_BACK_FRACTION * d[0], d[1], -HEEL_BACK_FRACTION * d[2]])


# ----------------------------------------------------------------------------------- reader
def read_bvh(path: PathLike, *, drop_tpose: Union[str, bool, int] = "auto",
             scale: Optional[float] = None, derive_heel: bool = True) -> Motion3D:
    """Read a BVH file as canonical joint positions (metres, Z up).

    Parameters
    ----------
    path : str or Path
        The ``.bvh`` file.
    drop_tpose : "auto", bool or int
        ``"auto"``: drop the leading converter rest-pose frames found by
        :func:`detect_tpose_frames` (CMU: frame 0; 07_12: frames 0 and 1).  ``True``: drop
        those, or frame 0 when none is detected.  ``False``: keep every frame.  An int: drop
        that many leading frames.
    scale : float, optional
        Metres per file unit; default from :func:`detect_bvh_scale` (CMU: 0.056444).
    derive_heel : bool
        Derive the heels by the rule in the module docstring (default), or report them missing.

    Returns
    -------
    Motion3D
        ``fps`` = :attr:`BvhFile.fps`; ``time0`` = the file time of the first kept frame;
        ``source`` = the path.  Canonical joints the hierarchy lacks are in ``missing``.

    Raises
    ------
    InputFormatError, InvalidValueError, EmptyInputError
        See :func:`load_bvh`; also when fewer than 2 frames remain.
    """
    bvh = load_bvh(path)
    if drop_tpose == "auto":
        n_drop = detect_tpose_frames(bvh)
    elif drop_tpose is True:
        n_drop = detect_tpose_frames(bvh) or 1
    elif drop_tpose is False or drop_tpose is None:
        n_drop = 0
    elif isinstance(drop_tpose, (int, np.integer)) and drop_tpose >= 0:
        n_drop = int(drop_tpose)
    else:
        raise InvalidValueError(f"drop_tpose must be 'auto', True, False or a frame count, "
                                f"got {drop_tpose!r}", path=path)
    keep = np.arange(n_drop, bvh.n_frames)
    if keep.size < 2:
        raise InvalidValueError(
            f"need at least 2 frames, the file has {bvh.n_frames}"
            + (f" and {n_drop} T-pose frame(s) are dropped" if n_drop else ""),
            path=path, line=bvh.motion_line)
    if scale is None:
        factor, _ = detect_bvh_scale(bvh)
    else:
        factor = float(scale)
        if not (np.isfinite(factor) and factor > 0):
            raise InvalidValueError(f"scale must be positive, got {scale!r}", path=path)

    pos, rot = bvh_forward_kinematics(bvh, keep)
    found = map_bvh_joints(bvh)
    out: Dict[str, np.ndarray] = {}
    for name, src in found.items():
        if isinstance(src, tuple):
            out[name] = 0.5 * (pos[:, src[1]] + pos[:, src[2]])
        else:
            out[name] = pos[:, src]
    if derive_heel:
        rest = rest_positions(bvh)
        for side in ("l", "r"):
            a, t = found.get(f"{side}_ankle"), found.get(f"{side}_toe")
            if a is None or t is None:
                continue
            h = _heel_offset(rest, int(a), int(t))
            out[f"{side}_heel"] = pos[:, a] + np.einsum("fij,j->fi", rot[:, a], h)
    joints = tuple(j for j in JOINTS if j in out)
    P = np.stack([out[j] for j in joints], axis=1) if joints else np.zeros((keep.size, 0, 3))
    P = factor * (P @ Y_UP_TO_Z_UP.T)
    return Motion3D(positions=P, fps=bvh.fps, joints=joints, source=str(path),
                    time0=n_drop / bvh.fps)
