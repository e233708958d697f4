"""The data types every reader produces and every later stage consumes.

* :class:`Tracks2D` — 2D joint tracks from one camera, (F, J, 2) pixels, with a visibility mask.
* :class:`Motion3D` — 3D joint positions, (F, J, 3) metres, Z up, plus force plates and events.

Both hold canonical joints only (see :mod:`core.skeleton`), in canonical order, and say which
canonical joints their source could not supply (``missing``).  Both save to / load from ``.npz``
with ``allow_pickle=False``.
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .errors import InputFormatError, InvalidValueError, ShapeError, UnknownJointError
from .skeleton import JOINT_INDEX, JOINTS, missing_joints

FORMAT_VERSION = 1


def _check_joints(joints: Sequence[str], source: Optional[str]) -> Tuple[str, ...]:
    joints = tuple(joints)
    seen = set()
    for j in joints:
        if j not in JOINT_INDEX:
            raise UnknownJointError("not a canonical joint", path=source, joint=j)
        if j in seen:
            raise UnknownJointError("duplicate joint", path=source, joint=j)
        seen.add(j)
    order = [JOINT_INDEX[j] for j in joints]
    if order != sorted(order):
        raise UnknownJointError(
            "joints must be in canonical order (core.skeleton.JOINTS)", path=source
        )
    return joints


def _first_bad_frame(mask_bad: np.ndarray) -> Tuple[int, int]:
    f, j = np.argwhere(mask_bad)[0][:2]
    return int(f), int(j)


@dataclass(frozen=True)
class Tracks2D:
    """2D joint tracks of one person seen by one camera.

    Attributes
    ----------
    xy : ndarray, shape (F, J, 2)
        Pixel coordinates (x right, y down, origin at the image's top-left corner).  Where a
        point is not visible the value is NaN (missing) or the rejected low-confidence detection;
        solvers must consult ``visible``, never the values.
    visible : ndarray of bool, shape (F, J)
        True where the point was detected with enough confidence.
    confidence : ndarray, shape (F, J)
        Detector confidence in [0, 1] (1 where the format has none; 0 where missing).
    fps : float
        Frame rate in Hz.
    image_size : (int, int)
        (width, height) in pixels; (0, 0) when the source does not say.
    joints : tuple of str
        Canonical joint names of the J columns, in canonical order.
    source : str
        The file or folder the tracks came from.
    missing : tuple of str
        Canonical joints the source could not supply at all.
    """

    xy: np.ndarray
    visible: np.ndarray
    confidence: np.ndarray
    fps: float
    image_size: Tuple[int, int]
    joints: Tuple[str, ...]
    source: str = ""
    missing: Tuple[str, ...] = ()

    def __post_init__(self) -> None:
        src = self.source or None
        xy = np.asarray(self.xy, dtype=float)
        if xy.ndim != 3 or xy.shape[2] != 2:
            raise ShapeError(f"tracks must have shape (F, J, 2), got {xy.shape}", path=src)
        F, J, _ = xy.shape
        vis = np.asarray(self.visible, dtype=bool)
        conf = np.asarray(self.confidence, dtype=float)
        if vis.shape != (F, J):
            raise ShapeError(f"visible must have shape ({F}, {J}), got {vis.shape}", path=src)
        if conf.shape != (F, J):
            raise ShapeError(f"confidence must have shape ({F}, {J}), got {conf.shape}", path=src)
        joints = _check_joints(self.joints, src)
        if len(joints) != J:
            raise ShapeError(f"{len(joints)} joint names for {J} columns", path=src)
        if F < 2:
            raise InvalidValueError(f"need at least 2 frames, got {F}", path=src)
        bad = vis & ~np.isfinite(xy).all(axis=2)
        if bad.any():
            f, j = _first_bad_frame(bad)
            raise InvalidValueError("visible point is NaN/inf", path=src, frame=f, joint=joints[j])
        if np.isinf(xy).any():
            f, j = _first_bad_frame(np.isinf(xy).any(axis=2))
            raise InvalidValueError("infinite coordinate", path=src, frame=f, joint=joints[j])
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise InvalidValueError(f"fps must be positive, got {self.fps}", path=src)
        w, h = (int(v) for v in self.image_size)
        if w < 0 or h < 0:
            raise InvalidValueError(f"image size must be non-negative, got {(w, h)}", path=src)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "visible", vis)
        object.__setattr__(self, "confidence", conf)
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "image_size", (w, h))
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "missing", tuple(self.missing) or missing_joints(joints))

    @property
    def n_frames(self) -> int:
        return self.xy.shape[0]

    @property
    def n_joints(self) -> int:
        return self.xy.shape[1]

    @property
    def occlusion_fraction(self) -> float:
        """Fraction of (frame, joint) points that are not visible."""
        return float(1.0 - self.visible.mean())

    def select(self, joints: Sequence[str]) -> "Tracks2D":
        """The same tracks restricted to ``joints`` (canonical order is kept)."""
        keep = [i for i, j in enumerate(self.joints) if j in set(joints)]
        return replace(
            self,
            xy=self.xy[:, keep],
            visible=self.visible[:, keep],
            confidence=self.confidence[:, keep],
            joints=tuple(self.joints[i] for i in keep),
            missing=missing_joints(self.joints[i] for i in keep),
        )

    def frames(self, start: int, stop: int) -> "Tracks2D":
        """Frames ``start:stop``."""
        return replace(
            self,
            xy=self.xy[start:stop],
            visible=self.visible[start:stop],
            confidence=self.confidence[start:stop],
        )

    def save_npz(self, path: "str | Path") -> None:
        meta = dict(kind="Tracks2D", version=FORMAT_VERSION, fps=self.fps,
                    image_size=list(self.image_size), joints=list(self.joints),
                    source=self.source, missing=list(self.missing))
        np.savez_compressed(path, xy=self.xy, visible=self.visible,
                            confidence=self.confidence, meta=np.array(json.dumps(meta)))

    @classmethod
    def load_npz(cls, path: "str | Path") -> "Tracks2D":
        meta, arrays = _load_npz(path, "Tracks2D")
        return cls(xy=arrays["xy"], visible=arrays["visible"], confidence=arrays["confidence"],
                   fps=meta["fps"], image_size=tuple(meta["image_size"]),
                   joints=tuple(meta["joints"]), source=meta["source"],
                   missing=tuple(meta["missing"]))


@dataclass(frozen=True)
class ForcePlate:
    """One force plate's measurements in the motion's frame (metres, Z up).

    Attributes
    ----------
    force : ndarray, shape (N, 3)
        Ground reaction force on the subject, N.
    cop : ndarray, shape (N, 3)
        Centre of pressure, m (NaN where the plate is unloaded).
    moment : ndarray, shape (N, 3)
        Free moment about the CoP (or the plate moment when the source gives only that), N m.
    rate : float
        Sample rate in Hz (analog rate; usually a multiple of the motion's fps).
    name : str
        Plate label (e.g. ``"right"``, ``"plate1"``).
    corners : ndarray, shape (4, 3), optional
        Plate corners, m, when the source has them.
    """

    force: np.ndarray
    cop: np.ndarray
    moment: np.ndarray
    rate: float
    name: str = ""
    corners: Optional[np.ndarray] = None

    def __post_init__(self) -> None:
        for attr in ("force", "cop", "moment"):
            a = np.asarray(getattr(self, attr), dtype=float)
            if a.ndim != 2 or a.shape[1] != 3:
                raise ShapeError(f"force plate {attr} must have shape (N, 3), got {a.shape}")
            object.__setattr__(self, attr, a)
        n = self.force.shape[0]
        if self.cop.shape[0] != n or self.moment.shape[0] != n:
            raise ShapeError("force plate force, cop and moment must have the same length")
        if self.corners is not None:
            object.__setattr__(self, "corners", np.asarray(self.corners, dtype=float).reshape(4, 3))
        object.__setattr__(self, "rate", float(self.rate))

    @property
    def time(self) -> np.ndarray:
        return np.arange(self.force.shape[0]) / self.rate


@dataclass(frozen=True)
class Event:
    """A labelled instant (e.g. a heel strike) from the source file."""

    label: str
    time: float
    context: str = ""  # e.g. "Left", "Right"


@dataclass(frozen=True)
class Motion3D:
    """3D joint positions of one person.

    Attributes
    ----------
    positions : ndarray, shape (F, J, 3)
        Canonical joint positions, metres, right-handed, Z up.  NaN where a joint is missing in a
        frame (e.g. a marker gap).
    fps : float
        Frame rate in Hz.
    joints : tuple of str
        Canonical joint names of the J columns, in canonical order.
    source : str
        The file the motion came from.
    missing : tuple of str
        Canonical joints the source could not supply at all.
    force_plates : tuple of ForcePlate
        Force plates in the same frame, when the source has them.
    events : tuple of Event
        Labelled events, when the source has them.
    time0 : float
        Time of frame 0 in seconds (e.g. OpenSim files that start at 0.4 s).
    """

    positions: np.ndarray
    fps: float
    joints: Tuple[str, ...]
    source: str = ""
    missing: Tuple[str, ...] = ()
    force_plates: Tuple[ForcePlate, ...] = ()
    events: Tuple[Event, ...] = ()
    time0: float = 0.0

    def __post_init__(self) -> None:
        src = self.source or None
        pos = np.asarray(self.positions, dtype=float)
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise ShapeError(f"positions must have shape (F, J, 3), got {pos.shape}", path=src)
        joints = _check_joints(self.joints, src)
        if len(joints) != pos.shape[1]:
            raise ShapeError(f"{len(joints)} joint names for {pos.shape[1]} columns", path=src)
        if pos.shape[0] < 2:
            raise InvalidValueError(f"need at least 2 frames, got {pos.shape[0]}", path=src)
        if np.isinf(pos).any():
            f, j = _first_bad_frame(np.isinf(pos).any(axis=2))
            raise InvalidValueError("infinite coordinate", path=src, frame=f, joint=joints[j])
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise InvalidValueError(f"fps must be positive, got {self.fps}", path=src)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "missing", tuple(self.missing) or missing_joints(joints))
        object.__setattr__(self, "force_plates", tuple(self.force_plates))
        object.__setattr__(self, "events", tuple(self.events))
        object.__setattr__(self, "time0", float(self.time0))

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def time(self) -> np.ndarray:
        return self.time0 + np.arange(self.n_frames) / self.fps

    def joint(self, name: str) -> np.ndarray:
        """(F, 3) trajectory of one joint."""
        try:
            return self.positions[:, self.joints.index(name)]
        except ValueError:
            raise UnknownJointError("joint not in this motion", path=self.source or None,
                                    joint=name) from None

    def select(self, joints: Sequence[str]) -> "Motion3D":
        keep = [i for i, j in enumerate(self.joints) if j in set(joints)]
        return replace(self, positions=self.positions[:, keep],
                       joints=tuple(self.joints[i] for i in keep),
                       missing=missing_joints(self.joints[i] for i in keep))

    def frames(self, start: int, stop: int) -> "Motion3D":
        """Frames ``start:stop`` (force plates and events are kept whole; ``time0`` shifts)."""
        start = range(self.n_frames)[start] if start < 0 else start
        return replace(self, positions=self.positions[start:stop],
                       time0=self.time0 + start / self.fps)

    def resample(self, fps: float) -> "Motion3D":
        """Linear resampling of the positions to ``fps`` (NaN gaps stay NaN)."""
        t_old = np.arange(self.n_frames) / self.fps
        n_new = int(np.floor(t_old[-1] * fps + 1e-9)) + 1
        t_new = np.arange(n_new) / fps
        pos = self.positions
        out = np.empty((n_new,) + pos.shape[1:])
        flat = pos.reshape(self.n_frames, -1)
        outf = out.reshape(n_new, -1)
        for c in range(flat.shape[1]):
            outf[:, c] = np.interp(t_new, t_old, flat[:, c])
        return replace(self, positions=out, fps=float(fps))

    def save_npz(self, path: "str | Path") -> None:
        meta = dict(kind="Motion3D", version=FORMAT_VERSION, fps=self.fps,
                    joints=list(self.joints), source=self.source, missing=list(self.missing),
                    time0=self.time0,
                    events=[dict(label=e.label, time=e.time, context=e.context)
                            for e in self.events],
                    plates=[dict(name=p.name, rate=p.rate, has_corners=p.corners is not None)
                            for p in self.force_plates])
        arrays: Dict[str, np.ndarray] = {"positions": self.positions}
        for i, p in enumerate(self.force_plates):
            arrays[f"plate{i}_force"] = p.force
            arrays[f"plate{i}_cop"] = p.cop
            arrays[f"plate{i}_moment"] = p.moment
            if p.corners is not None:
                arrays[f"plate{i}_corners"] = p.corners
        np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load_npz(cls, path: "str | Path") -> "Motion3D":
        meta, arrays = _load_npz(path, "Motion3D")
        plates = []
        for i, p in enumerate(meta["plates"]):
            plates.append(ForcePlate(force=arrays[f"plate{i}_force"], cop=arrays[f"plate{i}_cop"],
                                     moment=arrays[f"plate{i}_moment"], rate=p["rate"],
                                     name=p["name"],
                                     corners=arrays.get(f"plate{i}_corners")))
        events = [Event(e["label"], e["time"], e["context"]) for e in meta["events"]]
        return cls(positions=arrays["positions"], fps=meta["fps"], joints=tuple(meta["joints"]),
                   source=meta["source"], missing=tuple(meta["missing"]),
                   force_plates=tuple(plates), events=tuple(events), time0=meta["time0"])


def _load_npz(path: "str | Path", kind: str) -> Tuple[dict, Dict[str, np.ndarray]]:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise InputFormatError("file not found", path=path) from None
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise InputFormatError(f"not a readable .npz file ({exc})", path=path) from None
    if "meta" not in arrays:
        raise InputFormatError("no 'meta' entry; not a MonoKinetics file", path=path)
    meta = json.loads(str(arrays.pop("meta")))
    if meta.get("kind") != kind:
        raise InputFormatError(f"holds a {meta.get('kind')!r}, expected {kind!r}", path=path)
    if meta.get("version") != FORMAT_VERSION:
        raise InputFormatError(
            f"format version {meta.get('version')} not supported (expected {FORMAT_VERSION})",
            path=path)
    return meta, arrays
