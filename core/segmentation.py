"""Cutting motions into training sequences and motion phases.

* :func:`gait_cycles` — walking clips into gait cycles (heel strike to heel strike of one foot),
  the training sequences of the walking model (Sec. 6: one v_k per sequence).
* :func:`phase_boundaries` / :func:`phase_labels` — motion phases with their own spring sets
  (Sec. 4, Fig. 2): boundaries at the extrema of the first two base-shape coefficients.
"""
from __future__ import annotations

from typing import List, Sequence, Tuple

import numpy as np

from .errors import InvalidValueError, ShapeError, SolverError
from .types import Motion3D


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return x
    pad = n // 2
    xp = np.pad(x, (pad, n - 1 - pad), mode="edge")
    return np.convolve(xp, np.ones(n) / n, mode="valid")


def foot_strikes(motion: Motion3D, side: str = "l", *, speed_fraction: float = 0.3,
                 min_stance_s: float = 0.1, smooth_s: float = 0.05) -> np.ndarray:
    """Frames where a foot lands (swing -> stance transitions).

    A foot is in stance while the horizontal speed of its heel (ankle when there is no heel) is
    below ``speed_fraction`` times its 95th-percentile speed, for at least ``min_stance_s``.

    Parameters
    ----------
    motion : Motion3D
    side : {"l", "r"}
    Returns
    -------
    ndarray of int, the first stance frame of every stance after a swing.
    """
    if side not in ("l", "r"):
        raise InvalidValueError(f"side must be 'l' or 'r', got {side!r}")
    name = f"{side}_heel" if f"{side}_heel" in motion.joints else f"{side}_ankle"
    p = motion.joint(name)[:, :2]
    if not np.isfinite(p).all():
        bad = int(np.argwhere(~np.isfinite(p))[0][0])
        raise InvalidValueError("gap in the foot trajectory", path=motion.source or None,
                                frame=bad, joint=name)
    v = np.linalg.norm(np.gradient(p, axis=0), axis=1) * motion.fps
    v = _moving_average(v, max(1, int(round(smooth_s * motion.fps))))
    thr = speed_fraction * np.percentile(v, 95)
    stance = v < thr
    n_min = max(1, int(round(min_stance_s * motion.fps)))
    starts = np.flatnonzero(stance[1:] & ~stance[:-1]) + 1
    keep = [s for s in starts if stance[s:s + n_min].all() and s + n_min <= len(stance)]
    return np.asarray(keep, dtype=int)


def gait_cycles(motion: Motion3D, side: str = "l", *, min_s: float = 0.6, max_s: float = 2.0
                ) -> List[Tuple[int, int]]:
    """Gait cycles as ``(start, stop)`` frame ranges (stop exclusive, = next strike + 1).

    One cycle runs from a foot strike of ``side`` to its next strike; cycles shorter than
    ``min_s`` or longer than ``max_s`` seconds are discarded (mis-detections, turns, stops).
    """
    strikes = foot_strikes(motion, side)
    cycles = []
    for a, b in zip(strikes[:-1], strikes[1:]):
        if min_s <= (b - a) / motion.fps <= max_s:
            cycles.append((int(a), int(b) + 1))
    return cycles


def phase_boundaries(coefficients: np.ndarray, *, min_phase: int = 5, rel_prominence: float = 0.1,
                     n_fallback: int = 2) -> Tuple[np.ndarray, bool]:
    """Phase boundaries at the extrema of the first two base-shape coefficients (Fig. 2).

    Parameters
    ----------
    coefficients : (F, k) array, k >= 1
        Mixing coefficients alpha of the base poses per frame (``A = B D``, Eq. 5).
    min_phase : int
        Minimum phase length in frames; boundaries closer than this to each other or to the clip
        ends are merged away.
    rel_prominence : float
        An extremum counts when the coefficient moves by at least this fraction of its range
        between it and its neighbouring extrema (suppresses jitter).
    n_fallback : int
        Number of equal-length phases used when the coefficients have no usable extremum
        (documented fallback; the second return value says it was used).

    Returns
    -------
    boundaries : ndarray of int
        Sorted frame indices where a new phase starts (excluding 0).
    fallback : bool
        True when no extremum was usable and the equal split was used.
    """
    C = np.asarray(coefficients, dtype=float)
    if C.ndim != 2 or C.shape[1] < 1:
        raise ShapeError(f"coefficients must have shape (F, k), got {C.shape}")
    F = C.shape[0]
    if F < 2 * min_phase:
        raise InvalidValueError(f"{F} frames are too few for phases of at least {min_phase}")
    cand: List[int] = []
    for l in range(min(2, C.shape[1])):
        a = C[:, l]
        rng = np.ptp(a)
        if rng <= 0:
            continue
        da = np.diff(a)
        ext = np.flatnonzero(np.sign(da[1:]) * np.sign(da[:-1]) < 0) + 1
        # prominence: keep extrema that differ enough from the previous kept extremum / start
        kept, last = [], a[0]
        for e in ext:
            if abs(a[e] - last) >= rel_prominence * rng:
                kept.append(int(e))
                last = a[e]
        cand.extend(kept)
    bounds: List[int] = []
    for b in sorted(set(cand)):
        if b < min_phase or F - b < min_phase:
            continue
        if bounds and b - bounds[-1] < min_phase:
            continue
        bounds.append(b)
    if not bounds:
        step = F / n_fallback
        return np.asarray([int(round(step * i)) for i in range(1, n_fallback)], dtype=int), True
    return np.asarray(bounds, dtype=int), False


def phase_labels(n_frames: int, boundaries: Sequence[int]) -> np.ndarray:
    """Per-frame phase index (0 before the first boundary, 1 after it, ...)."""
    b = np.asarray(boundaries, dtype=int)
    if b.size and (np.any(np.diff(b) <= 0) or b[0] <= 0 or b[-1] >= n_frames):
        raise InvalidValueError(
            f"phase boundaries must increase strictly inside (0, {n_frames}), got {b.tolist()}")
    return np.searchsorted(b, np.arange(n_frames), side="right")
