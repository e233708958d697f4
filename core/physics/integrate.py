"""Dormand-Prince 5(4) adaptive Runge-Kutta integration in numpy, batched.

Batching: all B members advance with **one shared step size**; the error of a step is the RMS
norm of every member's local error estimate (scaled by ``atol + rtol |y|``), and the step is
accepted when the *largest* member norm is <= 1.  Each member therefore meets the tolerance
individually; a batch takes the steps its hardest member needs.  Sharing the step keeps the
whole integration a sequence of large vectorised RHS calls, and gives finite-difference
perturbations (fitting) one common discretisation, which keeps their differences smooth.

Dense output at the requested times uses the 4th-order continuous extension of Dormand-Prince
(Hairer, Norsett & Wanner, *Solving ODEs I*, Sec. II.6), so frame times never shorten steps.

The last stage is evaluated at the accepted state and reused as the next step's first (FSAL):
6 right-hand sides per step.  Step sizes follow a PI controller (Hairer's DOPRI5 choice,
``h_new = h * 0.9 err^-(0.2 - 0.75 beta) err_prev^beta`` with ``beta = 0.04``, clamped to
[0.2, 10]), which on the contact-stiff body model rejects fewer steps than a pure I controller
(``beta = 0``) at the same accuracy; ``pi_beta`` selects it.  Stage combinations are one
matrix-vector product for small states and explicit sums for large ones (a large GEMV would be
multi-threaded by OpenBLAS, erratic on a loaded 2-core machine).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from ..errors import CancelledError, InvalidValueError, ShapeError, SolverError

# Dormand & Prince (1980) coefficients
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
_A = [
    [],
    [1 / 5],
    [3 / 40, 9 / 40],
    [44 / 45, -56 / 15, 32 / 9],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
    [35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84],
]
# einsum, not tensordot: a (s, B n) GEMV would be multi-threaded by OpenBLAS (slow when loaded)
_AS = [np.array(row, dtype=float) for row in _A]
_B5 = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0])
_B4 = np.array([5179 / 57600, 0.0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100,
                1 / 40])
_E = _B5 - _B4
# dense output (Hairer's contd5 coefficients)
_D = np.array([-12715105075 / 11282082432, 0.0, 87487479700 / 32700410799,
               -10690763975 / 1880347072, 701980252875 / 199316789632,
               -1453857185 / 822651844, 69997945 / 29380423])


@dataclass
class IntegrationStats:
    """Counters of one integration."""

    n_steps: int = 0
    n_rejected: int = 0
    n_rhs: int = 0
    h_min: float = np.inf
    h_max: float = 0.0


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(x * x, axis=-1))


#: states with at most this many numbers combine stages by one GEMV (OpenBLAS runs a GEMV of
#: m x n >= 9216 on several threads, which is erratic on a loaded 2-core machine)
_GEMV_MAX = 1024


def _combo(c: np.ndarray, K: np.ndarray, s: int, scale: float,
           out: Optional[np.ndarray] = None, base: Optional[np.ndarray] = None) -> np.ndarray:
    """``base + scale * sum_i c_i K_i`` over the first ``s`` stages (zero coefficients
    skipped)."""
    if K[0].size <= _GEMV_MAX:
        r = (c[:s] * scale) @ K[:s].reshape(s, -1)
        r = r.reshape(K.shape[1:])
        if base is not None:
            r += base
        return r
    out = np.multiply(K[0], c[0] * scale, out=out) if c[0] != 0 else np.zeros(K.shape[1:])
    for i in range(1, s):
        if c[i] != 0:
            out += K[i] * (c[i] * scale)
    if base is not None:
        out += base
    return out


def _setup(y0, t_eval, t0: float, rtol: float, atol: float,
           stats: Optional[IntegrationStats]):
    """Checked inputs of an integration: (y (B, n) copy, t_eval, stats, output array)."""
    y = np.array(y0, dtype=float)
    if y.ndim != 2:
        raise ShapeError(f"y0 must have shape (B, n), got {y.shape}")
    te = np.asarray(t_eval, dtype=float)
    if te.ndim != 1 or te.size == 0:
        raise ShapeError(f"t_eval must be a non-empty 1-D array, got shape {te.shape}")
    if np.any(np.diff(te) < 0) or te[0] < t0 - 1e-12:
        raise InvalidValueError("t_eval must be non-decreasing and start at or after t0")
    if not (rtol > 0 and atol > 0):
        raise InvalidValueError(f"rtol and atol must be positive, got {rtol}, {atol}")
    st = stats if stats is not None else IntegrationStats()
    return y, te, st, np.empty((te.size,) + y.shape)


def _fill(out: np.ndarray, te: np.ndarray, i_out: int, t: float, y: np.ndarray) -> int:
    """Write ``y`` at the output times up to ``t`` (within rounding); the next index."""
    while i_out < te.size and te[i_out] <= t + 1e-14:
        out[i_out] = y
        i_out += 1
    return i_out


def _guard(st: IntegrationStats, max_steps: int, t: float, t_end: float, h: float,
           min_step: float, why: str) -> None:
    """The step-count and step-size limits, as :class:`SolverError` with ``time``."""
    if st.n_steps + st.n_rejected >= max_steps:
        err_ = SolverError(f"more than {max_steps} steps before t = {t_end:.6g} s "
                           f"(stopped at t = {t:.6g} s)")
        err_.time = t
        raise err_
    if h < min_step:
        err_ = SolverError(f"step size fell below {min_step:g} s at t = {t:.6g} s ({why})")
        err_.time = t
        raise err_


def _member_errors(err_vec: np.ndarray, y: np.ndarray, y_new: np.ndarray, rtol: float,
                   atol: float) -> np.ndarray:
    """Per-member RMS of a step's error estimate scaled by ``atol + rtol max(|y|, |y_new|)``
    (``err_vec`` is scaled in place)."""
    scale = np.maximum(np.abs(y), np.abs(y_new))
    scale *= rtol
    scale += atol
    err_vec /= scale
    return np.sqrt(np.einsum("bn,bn->b", err_vec, err_vec) / y.shape[1])


def _frames_until(te: np.ndarray, i_out: int, t_new: float) -> int:
    """One past the last output time inside the accepted step ending at ``t_new``."""
    j = i_out
    while j < te.size and te[j] <= t_new + 1e-12:
        j += 1
    return j


def _accepted(st: IntegrationStats, h: float, t: float, y: np.ndarray, t0: float, span: float,
              check, should_cancel, progress) -> None:
    """Book-keeping after an accepted step: counters, divergence check, cancel, progress."""
    st.n_steps += 1
    st.h_min = min(st.h_min, h)
    st.h_max = max(st.h_max, h)
    if check is not None:
        check(t, y)
    if should_cancel is not None and should_cancel():
        raise CancelledError(f"integration cancelled at t = {t:.6g} s")
    if progress is not None and st.n_steps % 50 == 0:
        progress(min(1.0, (t - t0) / max(span, 1e-300)), f"t = {t:.3f} s")


def _monitored(monitor, t: float, y: np.ndarray, err_m: np.ndarray, f: np.ndarray
               ) -> np.ndarray:
    """After an accepted step: ``f`` (the derivative at ``y``, the next step's first stage)
    with the rows of the members ``monitor(t, y, err_m)`` freezes zeroed (a copy then)."""
    if monitor is None:
        return f
    frozen = monitor(t, y, err_m)
    if frozen is None or not len(frozen):
        return f
    f = f.copy()
    f[np.asarray(frozen, dtype=int)] = 0.0
    return f


def dopri5(fun: Callable[[float, np.ndarray], np.ndarray], t0: float, y0: np.ndarray,
           t_eval: np.ndarray, *, rtol: float = 1e-6, atol: float = 1e-8,
           max_step: float = np.inf, first_step: Optional[float] = None,
           min_step: float = 1e-12, max_steps: int = 10_000_000,
           check: Optional[Callable[[float, np.ndarray], None]] = None,
           should_cancel: Optional[Callable[[], bool]] = None,
           progress: Optional[Callable[[float, str], None]] = None,
           stats: Optional[IntegrationStats] = None, pi_beta: float = 0.04,
           monitor: Optional[Callable[[float, np.ndarray, np.ndarray], object]] = None
           ) -> np.ndarray:
    """Integrate ``y' = fun(t, y)`` for a batch of states from ``t0`` to ``t_eval[-1]``.

    Parameters
    ----------
    fun : callable (t, y (B, n)) -> (B, n)
    t0 : float
    y0 : ndarray, shape (B, n)
    t_eval : ndarray, shape (F,)
        Output times, non-decreasing, all >= t0.
    rtol, atol : float
        Tolerances of the per-member RMS error norm.
    max_step, first_step, min_step : float
        Step bounds (s); a step below ``min_step`` raises :class:`SolverError` (stiffness or
        a singularity).
    check : callable (t, y) -> None, optional
        Called after every accepted step; raise :class:`SolverError` to stop (divergence).
    should_cancel : callable () -> bool, optional
        Polled every accepted step; True raises :class:`CancelledError`.
    progress : callable (fraction, message), optional
    stats : IntegrationStats, optional
        Filled with step counters.
    pi_beta : float
        Weight of the previous error in the PI step-size controller (0 = I controller).
    monitor : callable (t, y, member errors (B,)) -> member indices or None, optional
        Called after every accepted step (after ``check``) with the step's error norm per
        member; the members it returns are frozen from then on (their derivative at the new
        state is zeroed; ``fun`` must keep returning zero for them), e.g. to take a member that
        holds the shared step size down out of the batch (:func:`core.physics.fit_sim.
        simulate_batch` with ``park_stragglers``).

    Returns
    -------
    ndarray, shape (F, B, n)
        States at ``t_eval``.
    """
    y, te, st, out = _setup(y0, t_eval, t0, rtol, atol, stats)
    t_end = float(te[-1])
    t = float(t0)
    k1 = fun(t, y)
    st.n_rhs += 1
    i_out = _fill(out, te, 0, t, y)
    if i_out == te.size:
        return out
    span = t_end - t
    if first_step is None:
        scale = atol + rtol * np.abs(y)
        d0 = np.max(_rms(y / scale))
        d1 = np.max(_rms(k1 / scale))
        h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        h0 = min(h0, span, max_step)
        y1 = y + h0 * k1
        f1 = fun(t + h0, y1)
        st.n_rhs += 1
        d2 = np.max(_rms((f1 - k1) / scale)) / h0
        h1 = max(1e-6, h0 * 1e-3) if max(d1, d2) <= 1e-15 else (0.01 / max(d1, d2)) ** 0.2
        h = min(100 * h0, h1)
    else:
        h = float(first_step)
    # the initial guess never starts below the floor (only rejections may take h there)
    h = min(max(h, min_step), max_step, span)
    K = np.empty((7,) + y.shape)
    rejected_last = False
    nonfinite, bad_member = False, 0
    expo = 0.2 - 0.75 * pi_beta
    err_old = 1e-4
    while t < t_end:
        _guard(st, max_steps, t, t_end, h, min_step,
               f"non-finite derivatives in batch member {bad_member}" if nonfinite
               else f"stiff or singular dynamics; worst batch member {bad_member}")
        last = t + h >= t_end - 1e-12 * max(1.0, abs(t_end))
        if last:
            h = t_end - t
        K[0] = k1
        for s_ in range(1, 6):
            K[s_] = fun(t + _C[s_] * h, _combo(_AS[s_], K, s_, h, base=y))
        y_new = _combo(_AS[6], K, 6, h, base=y)
        K[6] = fun(t + h, y_new)
        st.n_rhs += 6
        err_m = _member_errors(_combo(_E, K, 7, h), y, y_new, rtol, atol)   # per member RMS
        err = float(err_m.max())
        nonfinite = not np.isfinite(err)
        if nonfinite:
            finite = np.isfinite(err_m)
            err = np.inf
            bad_member = int(np.argmin(finite))
        if err <= 1.0:
            t_new = t + h
            # dense output for the frame times inside (t, t_new]
            j = _frames_until(te, i_out, t_new)
            if j > i_out:
                theta = ((te[i_out:j] - t) / h)[:, None, None]
                ydiff = y_new - y
                bspl = h * K[0] - ydiff
                r5 = _combo(_D, K, 7, h)
                th1 = 1.0 - theta
                out[i_out:j] = y + theta * (ydiff + th1 * (bspl + theta * (
                    ydiff - h * K[6] - bspl + th1 * r5)))
                i_out = j
            y, t = y_new, (t_end if last else t_new)
            k1 = K[6].copy()
            _accepted(st, h, t, y, t0, span, check, should_cancel, progress)
            k1 = _monitored(monitor, t, y, err_m, k1)
            if err == 0:
                factor = 10.0
            else:
                factor = min(10.0, max(0.2, 0.9 * err ** -expo * err_old ** pi_beta))
            err_old = max(err, 1e-4)
            if rejected_last:
                factor = min(factor, 1.0)
            rejected_last = False
            h = min(h * factor, max_step)
        else:
            st.n_rejected += 1
            rejected_last = True
            bad_member = bad_member if nonfinite else int(np.argmax(err_m))
            if not np.isfinite(err):
                h *= 0.2
            else:
                h *= max(0.2, 0.9 * err ** -expo)
    _fill(out, te, i_out, np.inf, y)   # times equal to t_end within rounding
    return out
