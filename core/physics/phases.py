"""Phase tables of a clip: which spring set (Eq. 7) is active in which frames.

The paper gives every motion phase its own spring parameters and puts the phase boundaries at
the extrema of the first two base-shape coefficients (Sec. 4, Fig. 2).  :func:`phase_table`
builds the table from, in this order of preference:

1. ``coefficients`` (F, k): the NRSfM / Eq. 11 mixing coefficients of the clip -- the paper's
   rule, through :func:`core.segmentation.phase_boundaries`.
2. a walking ``motion``: the gait events (foot strike and foot off of both feet) inside the
   clip.  One gait cycle gives the four classical phases (loading double support, single
   stance, pre-swing double support, swing of the reference foot); this is what the extrema of
   the first two walking coefficients mark in Fig. 2, read directly off the feet.
3. any ``motion`` (lifting, or walking without usable gait events): the paper's rule with the
   coefficients replaced by the scores of the clip's own first two principal components of the
   pelvis-relative poses (the clip's own base shapes instead of the category's).
4. the documented fallback of :func:`core.segmentation.phase_boundaries`: ``n_fallback``
   equal phases, used when nothing else gives a boundary (``method`` says ``"...-fallback"``).

A :class:`PhaseTable` stores frame *edges* ``[0, b_1, ..., b_{n-1}, F]``: phase ``p`` holds the
frames ``edges[p] <= f < edges[p + 1]``; a boundary frame belongs to the later phase, so the
spring switch happens at the time of frame ``b_i`` (as in :func:`core.physics.simulate`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import InvalidValueError, ShapeError
from ..segmentation import phase_boundaries
from ..types import Motion3D

CATEGORIES = ("walking", "lifting")


@dataclass(frozen=True)
class PhaseTable:
    """Frame ranges of the motion phases of one clip.

    Attributes
    ----------
    edges : ndarray of int, shape (n_phases + 1,)
        ``[0, b_1, ..., F]``, strictly increasing.
    fps : float
        Frame rate, Hz.
    method : str
        How the boundaries were found (``"coefficients"``, ``"gait-events"``, ``"pca"``,
        ``"equal"``, ``"given"``; ``"-fallback"`` appended when the equal split was used).
    """

    edges: np.ndarray
    fps: float
    method: str = "given"

    def __post_init__(self) -> None:
        e = np.asarray(self.edges)
        if e.ndim != 1 or e.size < 2:
            raise ShapeError(f"phase edges must be a 1-D array [0, ..., F] of length >= 2, "
                             f"got shape {e.shape}")
        if not np.all(np.isfinite(e)) or np.any(e != np.round(e)):
            raise InvalidValueError(f"phase edges must be whole frame numbers, got {e.tolist()}")
        e = e.astype(int)
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise InvalidValueError(f"fps must be positive, got {self.fps}")
        if e[0] != 0:
            raise InvalidValueError(f"the first phase must start at frame 0, not {e[0]}",
                                    frame=int(e[0]))
        bad = np.flatnonzero(np.diff(e) <= 0)
        if bad.size:
            i = int(bad[0])
            raise InvalidValueError(f"phase {i} is empty: edges must increase strictly "
                                    f"(edges[{i}] = {e[i]}, edges[{i + 1}] = {e[i + 1]})",
                                    frame=int(e[i + 1]))
        e.setflags(write=False)
        object.__setattr__(self, "edges", e)
        object.__setattr__(self, "fps", float(self.fps))

    @classmethod
    def from_boundaries(cls, boundaries: Sequence[int], n_frames: int, fps: float,
                        method: str = "given") -> "PhaseTable":
        """Table from interior boundary frames (where a new phase starts, excluding 0)."""
        b = np.asarray(boundaries, dtype=float).reshape(-1)
        return cls(np.concatenate([[0], b, [n_frames]]), fps, method)

    @property
    def n_phases(self) -> int:
        return int(self.edges.size - 1)

    @property
    def n_frames(self) -> int:
        return int(self.edges[-1])

    @property
    def boundaries(self) -> np.ndarray:
        """Interior boundary frames (n_phases - 1,)."""
        return self.edges[1:-1]

    def boundary_times(self, t0: float = 0.0) -> np.ndarray:
        """Times of the spring switches, s (for :func:`core.physics.simulate`'s ``phase_times``)."""
        return t0 + self.boundaries / self.fps

    def labels(self) -> np.ndarray:
        """Phase index of every frame (F,)."""
        return np.searchsorted(self.edges[1:-1], np.arange(self.n_frames), side="right")

    def slices(self) -> List[slice]:
        return [slice(int(a), int(b)) for a, b in zip(self.edges[:-1], self.edges[1:])]

    def lengths(self) -> np.ndarray:
        return np.diff(self.edges)

    def to_dict(self) -> dict:
        return {"edges": self.edges.tolist(), "fps": self.fps, "method": self.method}


def check_phase_table(table, n_frames: int, fps: Optional[float] = None, *,
                      min_frames: int = 2) -> PhaseTable:
    """Validate that a phase table covers a clip of ``n_frames`` frames exactly.

    ``table`` is a :class:`PhaseTable` or a sequence of edges ``[0, ..., F]``.  Raises
    :class:`InvalidValueError` naming the offending phase and frame when the table starts
    after frame 0, stops before or after the last frame, or has a phase shorter than
    ``min_frames`` frames.
    """
    if not isinstance(table, PhaseTable):
        if fps is None:
            raise InvalidValueError("fps is needed to build a phase table from edges")
        table = PhaseTable(np.asarray(table), fps)
    elif fps is not None and abs(table.fps - fps) > 1e-9 * fps:
        raise InvalidValueError(f"phase table is for {table.fps} fps, the clip has {fps} fps")
    if table.n_frames != n_frames:
        raise InvalidValueError(
            f"phase table covers frames 0..{table.n_frames - 1} but the clip has {n_frames} "
            f"frames (last edge must be {n_frames})", frame=int(min(table.n_frames, n_frames)))
    short = np.flatnonzero(table.lengths() < min_frames)
    if short.size:
        p = int(short[0])
        raise InvalidValueError(f"phase {p} has {int(table.lengths()[p])} frame(s); each phase "
                                f"needs at least {min_frames}", frame=int(table.edges[p]))
    return table


# --------------------------------------------------------------------------------------------
# gait events
# --------------------------------------------------------------------------------------------

def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return x
    pad = n // 2
    xp = np.pad(x, (pad, n - 1 - pad), mode="edge")
    return np.convolve(xp, np.ones(n) / n, mode="valid")


def stance_mask(motion: Motion3D, side: str, *, speed_fraction: float = 0.3,
                smooth_s: float = 0.05, min_stance_s: float = 0.1) -> np.ndarray:
    """Frames (F,) in which a foot is on the ground.

    A foot is in stance while the slower of its heel and toe (ankle without them) moves
    horizontally at less than ``speed_fraction`` of the 95th percentile of that speed (heel
    strike keeps the heel still, push-off the toe); stances shorter than ``min_stance_s`` are
    dropped.
    """
    if side not in ("l", "r"):
        raise InvalidValueError(f"side must be 'l' or 'r', got {side!r}")
    names = [n for n in (f"{side}_heel", f"{side}_toe") if n in motion.joints] or [f"{side}_ankle"]
    speeds = []
    for n in names:
        p = motion.joint(n)[:, :2]
        if not np.isfinite(p).all():
            f = int(np.argwhere(~np.isfinite(p))[0][0])
            raise InvalidValueError("gap in the foot trajectory", path=motion.source or None,
                                    frame=f, joint=n)
        v = np.linalg.norm(np.gradient(p, axis=0), axis=1) * motion.fps
        speeds.append(_smooth(v, max(1, int(round(smooth_s * motion.fps)))))
    v = np.min(speeds, axis=0)
    stance = v < speed_fraction * np.percentile(v, 95)
    n_min = max(1, int(round(min_stance_s * motion.fps)))
    out = stance.copy()
    # drop short stance runs
    f = 0
    while f < len(out):
        if out[f]:
            g = f
            while g < len(out) and out[g]:
                g += 1
            if g - f < n_min:
                out[f:g] = False
            f = g
        else:
            f += 1
    return out


def gait_events(motion: Motion3D, **kw) -> List[Tuple[int, str, str]]:
    """Foot strikes and foot offs inside a clip as ``(frame, side, "strike" | "off")``, sorted.

    A strike is the first stance frame after a swing, an off the first swing frame after a
    stance (:func:`stance_mask`); the clip's first frame is never an event.
    """
    ev = []
    for side in ("l", "r"):
        s = stance_mask(motion, side, **kw)
        for f in np.flatnonzero(s[1:] & ~s[:-1]) + 1:
            ev.append((int(f), side, "strike"))
        for f in np.flatnonzero(~s[1:] & s[:-1]) + 1:
            ev.append((int(f), side, "off"))
    return sorted(ev)


def pca_coefficients(motion: Motion3D, k: int = 2) -> np.ndarray:
    """Scores (F, k) of the clip's first ``k`` principal components of pelvis-relative poses.

    Stand-in for the base-shape coefficients when a clip has no NRSfM reconstruction (the
    clip's own base shapes instead of the category's, Eq. 11 with Q from the clip).
    """
    pos = np.asarray(motion.positions, dtype=float)
    rel = pos - pos[:, [motion.joints.index("pelvis")]] if "pelvis" in motion.joints else pos
    X = rel.reshape(rel.shape[0], -1)
    ok = np.isfinite(X).all(axis=0)
    X = X[:, ok]
    X = X - X.mean(axis=0)
    if X.shape[1] == 0:
        raise InvalidValueError("no joint is present in every frame", path=motion.source or None)
    U, s, _ = np.linalg.svd(X, full_matrices=False)
    return U[:, :k] * s[:k]


def _merge(bounds: Sequence[int], n_frames: int, min_phase: int) -> List[int]:
    out: List[int] = []
    for b in sorted(set(int(x) for x in bounds)):
        if b < min_phase or n_frames - b < min_phase:
            continue
        if out and b - out[-1] < min_phase:
            continue
        out.append(b)
    return out


def phase_table(n_frames: int, fps: float, *, coefficients: Optional[np.ndarray] = None,
                motion: Optional[Motion3D] = None, category: str = "walking",
                min_phase_s: float = 0.08, n_fallback: int = 2) -> PhaseTable:
    """The phase table of a clip (see the module docstring for the order of the rules).

    Parameters
    ----------
    n_frames, fps : int, float
        Clip length and frame rate.
    coefficients : ndarray (F, k), optional
        Base-shape coefficients per frame (the paper's rule).
    motion : Motion3D, optional
        The clip itself (gait events, or its own principal components).
    category : {"walking", "lifting"}
    min_phase_s : float
        Minimum phase duration, s; closer boundaries are merged away.
    n_fallback : int
        Number of equal phases when no rule yields a boundary.
    """
    if category not in CATEGORIES:
        raise InvalidValueError(f"category must be one of {CATEGORIES}, got {category!r}")
    if not (np.isfinite(fps) and fps > 0):
        raise InvalidValueError(f"fps must be positive, got {fps}")
    min_phase = max(2, int(round(min_phase_s * fps)))
    if n_frames < 2 * min_phase:
        # too short to split: one phase
        return PhaseTable(np.array([0, n_frames]), fps, "single")
    if motion is not None and motion.n_frames != n_frames:
        raise InvalidValueError(f"motion has {motion.n_frames} frames, expected {n_frames}",
                                path=motion.source or None)
    if coefficients is not None:
        C = np.asarray(coefficients, dtype=float)
        if C.ndim != 2 or C.shape[0] != n_frames:
            raise ShapeError(f"coefficients must have shape ({n_frames}, k), got {C.shape}")
        b, fb = phase_boundaries(C, min_phase=min_phase, n_fallback=n_fallback)
        return PhaseTable.from_boundaries(b, n_frames, fps,
                                          "coefficients-fallback" if fb else "coefficients")
    if motion is not None:
        if category == "walking":
            try:
                ev = gait_events(motion)
            except InvalidValueError:
                ev = []
            b = _merge([f for f, _, _ in ev], n_frames, min_phase)
            if b:
                return PhaseTable.from_boundaries(b, n_frames, fps, "gait-events")
        b, fb = phase_boundaries(pca_coefficients(motion), min_phase=min_phase,
                                 n_fallback=n_fallback)
        return PhaseTable.from_boundaries(b, n_frames, fps, "pca-fallback" if fb else "pca")
    step = n_frames / n_fallback
    b = [int(round(step * i)) for i in range(1, n_fallback)]
    return PhaseTable.from_boundaries(b, n_frames, fps, "equal")


def events_summary(table: PhaseTable) -> Dict[str, object]:
    """Compact description of a table (for reports)."""
    return {"method": table.method, "edges": table.edges.tolist(),
            "durations_s": (table.lengths() / table.fps).round(4).tolist()}
