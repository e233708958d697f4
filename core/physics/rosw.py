"""A linearly implicit (Rosenbrock-W) integrator for the contact-stiff body model; beyond the
paper, which integrates with Dormand-Prince 5 (:func:`core.physics.integrate.dopri5` stays the
reference and the default).

Why: the contact damping of Eq. 8 (friction ``d_h`` and vertical ``d_v`` on the light foot
segments) and the joint damping of Eq. 7 give the right-hand side real eigenvalues of several
thousand 1/s (``benchmarks/bench_physics.py``, section 5): an explicit method is stable only for
``h |lambda| <= 3.3``, about 0.5 ms with the bundled models' contact, whatever the tolerance.
Without the damping terms the bound is about 7 ms.  A W-method treats a matrix ``W`` implicitly
and everything else explicitly, and keeps its order for *any* ``W`` (Hairer & Wanner, *Solving
ODEs II*, Sec. IV.7), so ``W`` can be just the damping part of the Jacobian, frozen over a step.

Method: ROS34PW2 (Rang & Angermann 2005; 4 stages, order 3, embedded order 2, L-stable as a
Rosenbrock method), in the transformed variables ``u_i = sum_j gamma_ij k_j`` (Hairer & Wanner
IV.7, Eq. 7.25) so that no stage multiplies by ``W``::

    (1 / (h gamma) I - W) u_i = f(y0 + sum_{j<i} a_ij u_j) + sum_{j<i} (c_ij / h) u_j
    y1 = y0 + sum_i m_i u_i,  error = sum_i (m_i - m^_i) u_i

The stage right-hand sides of an autonomous system need no time derivative.  Output at the frame
times by cubic Hermite interpolation between accepted steps from ``y`` and ``f(y)`` at both ends
(``f(y1)`` is the next step's first stage, so a step costs 4 right-hand sides).  Steps share one
size over the batch as in :func:`core.physics.integrate.dopri5` (every member meets the
tolerance).

For the body (:class:`BodyDamping`) the state is ``y = [q, qd]`` and ``W = [[0, 0], [0, -M^-1 K]]``
with ``K = sum_p J_p^T C_p J_p + diag(d)``: ``J_p`` the contact point Jacobians, ``C_p`` the
derivative of the contact force (Eq. 8) with respect to the point velocity (minus; clipped at
0), ``d`` the joint damping (Eq. 7).  The stage solve is then ``x_q = h gamma r_q`` and one SPD
system ``(M + h gamma K) x_qd = h gamma M r_qd`` per member, factored once per step size.
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from ._engine import _AUG, inverse_factor
from .dynamics import Workspace
from .forces import sigmoid
from .integrate import (IntegrationStats, _accepted, _fill, _frames_until, _guard,
                        _member_errors, _monitored, _setup)
from .model import TOPOLOGY

# ROS34PW2 (Rang & Angermann, BIT 45, 2005): alpha (a), gamma (g, lower, diagonal GAMMA), b, b^
GAMMA = 4.3586652150845900e-01
_ALPHA = np.array([[0.0, 0.0, 0.0, 0.0],
                   [8.7173304301691801e-01, 0.0, 0.0, 0.0],
                   [8.4457060015369423e-01, -1.1299064236484185e-01, 0.0, 0.0],
                   [0.0, 0.0, 1.0, 0.0]])
_GAM = np.array([[GAMMA, 0.0, 0.0, 0.0],
                 [-8.7173304301691801e-01, GAMMA, 0.0, 0.0],
                 [-9.0338057013044082e-01, 5.4180672388095326e-02, GAMMA, 0.0],
                 [2.4212380706095346e-01, -1.2232505839045147e+00, 5.4526025533510214e-01,
                  GAMMA]])
_B = np.array([2.4212380706095346e-01, -1.2232505839045147e+00, 1.5452602553351020e+00,
               4.3586652150845900e-01])
_BHAT = np.array([3.7810903145819369e-01, -9.6042292212423178e-02, 0.5,
                  2.1793326075422950e-01])
# transformed coefficients (Hairer & Wanner IV.7, Eq. 7.25)
_GINV = np.linalg.inv(_GAM)
_A = _ALPHA @ _GINV                       # stage arguments y0 + sum_j A_ij u_j
_CC = np.diag(1.0 / np.diag(_GAM)) - _GINV   # C_ij (j < i): + C_ij / h u_j
_M = _B @ _GINV
_ME = (_B - _BHAT) @ _GINV
ORDER = 3
#: Step-size controller (an I controller, ``h *= SAFETY err^(-1/3)``): safety factor, largest
#: growth per step.  On the benchmark walk a PI controller (Gustafsson's 0.7/3, 0.4/3) rejected
#: fewer steps but took more right-hand sides in all (2645 against 2184), and so did safety
#: 0.8.  W is recomputed at every accepted step: reusing it for 2 or 3 steps, which a W-method
#: allows, rejected more steps and saved nothing.
SAFETY, MAX_GROWTH = 0.9, 5.0
#: Batches below this size take a composite-rigid-body path of the right-hand side (which
#: yields the mass matrix the linearisation reuses; since the eighth session the few-state one,
#: :mod:`core.physics._small`) instead of the articulated-body one from
#: :data:`core.physics._engine.ABA_MIN_BATCH` on.  Time per step (4 right-hand sides, one
#: linearisation, 4 stage solves) of a batch captured from the pipeline, the batch-first
#: composite-rigid-body path (measured before the few-state one) over the articulated-body
#: path, best of 10 x 40 steps: 0.78 at 12 states, 0.82 at 20, 0.84 at 27, 1.11 at 36, 1.15
#: at 48.
CRBA_BELOW = 30


def _combo(c: np.ndarray, U: np.ndarray, base: Optional[np.ndarray], inplace: bool = False
           ) -> np.ndarray:
    """``base + sum_j c_j U_j`` (a few small arrays: plain in-place sums beat tensordot's
    ~80 us of argument handling)."""
    out = base if inplace else (np.zeros(U.shape[1:]) if base is None else base.copy())
    for cj, uj in zip(c, U):
        if cj != 0.0:
            out += cj * uj
    return out


def rosw34(fun: Callable[[float, np.ndarray], np.ndarray],
           lin: Callable[[np.ndarray], object], t0: float, y0: np.ndarray,
           t_eval: np.ndarray, *, rtol: float = 1e-4, atol: float = 1e-6,
           max_step: float = np.inf, first_step: Optional[float] = None,
           min_step: float = 1e-12, max_steps: int = 10_000_000,
           check: Optional[Callable[[float, np.ndarray], None]] = None,
           should_cancel: Optional[Callable[[], bool]] = None,
           progress: Optional[Callable[[float, str], None]] = None,
           stats: Optional[IntegrationStats] = None,
           monitor: Optional[Callable[[float, np.ndarray, np.ndarray], object]] = None
           ) -> np.ndarray:
    """Integrate the autonomous ``y' = fun(t, y)`` for a batch of states (B, n) to ``t_eval``.

    ``lin(y)`` returns an object whose ``solve(hg, r)`` gives ``x`` (B, n) with
    ``(I / hg - W(y)) x = r`` for the W of the step starting at ``y`` (see the module
    docstring); the other arguments and the return value are those of
    :func:`core.physics.integrate.dopri5`.
    """
    y, te, st, out = _setup(y0, t_eval, t0, rtol, atol, stats)
    t_end = float(te[-1])
    t = float(t0)
    f0 = np.asarray(fun(t, y), dtype=float)
    st.n_rhs += 1
    i_out = _fill(out, te, 0, t, y)
    if i_out == te.size:
        return out
    span = t_end - t
    h = min(1e-3 if first_step is None else float(first_step), span, max_step)
    h = max(h, min_step)
    U = np.empty((4,) + y.shape)
    rejected_last = False
    bad_member = 0
    lin_y = None
    while t < t_end:
        _guard(st, max_steps, t, t_end, h, min_step,
               f"stiff or singular dynamics; worst batch member {bad_member}")
        last = t + h >= t_end - 1e-12 * max(1.0, abs(t_end))
        if last:
            h = t_end - t
        if lin_y is None:
            lin_y = lin(y)                       # W frozen over the step (a W-method)
        hg = h * GAMMA
        solve = lin_y.factor(hg)
        with np.errstate(all="ignore"):
            for i in range(4):
                if i == 0:
                    r = f0.copy()
                else:
                    r = np.array(fun(t + h, _combo(_A[i, :i], U, y)), dtype=float)
                    _combo(_CC[i, :i] / h, U, r, inplace=True)
                    st.n_rhs += 1
                U[i] = solve(r)
            y_new = _combo(_M, U, y)
            err_m = _member_errors(_combo(_ME, U, None), y, y_new, rtol, atol)
        err = float(err_m.max()) if np.all(np.isfinite(err_m)) else np.inf
        if err <= 1.0:
            f1 = np.asarray(fun(t + h, y_new), dtype=float)
            st.n_rhs += 1
            t_new = t + h
            j = _frames_until(te, i_out, t_new)
            if j > i_out:
                # cubic Hermite from (y, f0) and (y_new, f1)
                th = ((te[i_out:j] - t) / h)[:, None, None]
                th2, th3 = th * th, th * th * th
                out[i_out:j] = ((2 * th3 - 3 * th2 + 1) * y + (th3 - 2 * th2 + th) * (h * f0)
                                + (3 * th2 - 2 * th3) * y_new + (th3 - th2) * (h * f1))
                i_out = j
            y, f0, t = y_new, f1, (t_end if last else t_new)
            lin_y = None
            _accepted(st, h, t, y, t0, span, check, should_cancel, progress)
            f0 = _monitored(monitor, t, y, err_m, f0)
            factor = MAX_GROWTH if err == 0 else min(MAX_GROWTH, max(
                0.2, SAFETY * err ** (-1.0 / ORDER)))
            if rejected_last:
                factor = min(factor, 1.0)
            rejected_last = False
            h = min(h * factor, max_step)
        else:
            st.n_rejected += 1
            rejected_last = True
            fin = np.isfinite(err_m)
            bad_member = int(np.argmin(fin)) if not fin.all() else int(np.argmax(err_m))
            h *= 0.2 if not np.isfinite(err) else max(0.2, SAFETY * err ** (-1.0 / ORDER))
    _fill(out, te, i_out, np.inf, y)   # times equal to t_end within rounding
    return out


class _BodyFactor:
    """The damping linearisation of one state batch: ``factor(hg)`` -> stage solver."""

    def __init__(self, M: np.ndarray, K: np.ndarray, n: int) -> None:
        self.M, self.K, self.n = M, K, n

    def factor(self, hg: float) -> Callable[[np.ndarray], np.ndarray]:
        n = self.n
        aug = np.empty((self.M.shape[0],) + _AUG.shape)
        aug[:] = _AUG
        np.multiply(self.K, hg, out=aug[:, :n, :n])
        aug[:, :n, :n] += self.M
        # factored once per step size for the 4 stages (no LU, which OpenBLAS multi-threads)
        X = inverse_factor(aug, "M + h gamma K")
        XT = np.swapaxes(X, -1, -2)
        MX = hg * self.M

        def solve(r: np.ndarray) -> np.ndarray:
            x = np.empty_like(r)
            np.multiply(r[:, :n], hg, out=x[:, :n])
            b = (MX @ r[:, n:, None])
            x[:, n:] = (X @ (XT @ b))[..., 0]
            return x

        return solve


class BodyDamping:
    """``lin`` of :func:`rosw34` for the body model: the contact damping (Eq. 8) and joint
    damping (Eq. 7) part of the Jacobian, ``W = [[0, 0], [0, -M^-1 K]]`` (module docstring).

    ``springs`` is one phase's :class:`core.physics.forces.SpringParams` (its damping; scalar
    or per member), ``contact`` a :class:`core.physics.forces.ContactParams` or None.
    """

    def __init__(self, model, springs, contact, source=None) -> None:
        self.contact = contact
        # the right-hand side (core.physics._engine.RHS) whose last evaluation may be reused
        self.source = source
        self.ws = Workspace(model)
        self.n = model.n_dof
        cseg = np.asarray(model.contact_segment)
        # mask[p, k]: DOF k moves contact point p (its segment or an ancestor's)
        self.mask = TOPOLOGY.anc_seg[cseg][:, TOPOLOGY.dof_segment].astype(float)
        d = np.asarray(springs.damping, dtype=float)
        self.damping = d if d.ndim == 2 else d[None]

    def _jacobians(self, S: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Contact point Jacobians (B, P, 3, 29) from the world motion subspaces S (B, 29, 6)
        (angular, linear at the origin) and the points (B, P, 3): ``v_p = v_O + omega x p``
        per DOF column, for the DOFs that move the point's segment."""
        J = np.cross(S[:, None, :, :3], pos[:, :, None]) + S[:, None, :, 3:]   # (B, P, 29, 3)
        J *= self.mask[None, :, :, None]
        return np.swapaxes(J, -1, -2)

    def point_jacobians(self, q: np.ndarray, update: bool = True) -> np.ndarray:
        """Contact point Jacobians (B, P, 3, 29) (``v_p = J_p qd``) and positions (B, P, 3);
        ``update=False``: of the workspace's current states."""
        if update:
            self.ws.update(q, checked=False)
        kin = self.ws.kin
        axis, point = kin.axis, kin.dof_point                         # (B, 29, 3)
        S = np.concatenate([axis, np.cross(point, axis)], axis=-1)     # (B, 29, 6)
        S[:, 0:3] = 0.0                                                # root translation
        S[:, 0:3, 3:] = axis[:, 0:3]
        pos = self.ws.contact_positions()                            # (B, P, 3)
        return self._jacobians(S, pos), pos

    def __call__(self, y: np.ndarray) -> _BodyFactor:
        n = self.n
        B = y.shape[0]
        # the source's kinematics and mass matrix at this very state, when it has them
        got = (self.source.linearisation(y)
               if self.source is not None and np.isfinite(y).all() else None)
        if got is None:
            y = np.where(np.isfinite(y), y, 0.0)
            self.ws.update(y[:, :n], y[:, n:], checked=False)
            M = self.ws.mass_matrix()
        else:
            M, S, pos = got
        qd = y[:, n:]
        K = np.zeros((B, n, n))
        idx = np.arange(6, n)
        K[:, idx, idx] = self.damping
        c = self.contact
        if c is not None:
            if got is None:
                J, pos = self.point_jacobians(y[:, :n], update=False)
            else:
                J = self._jacobians(S, pos)
            P = pos.shape[1]
            Jf = J.reshape(B, 3 * P, n)
            vel = (Jf @ qd[:, :, None]).reshape(B, P, 3)
            kv, dv, dh = (np.reshape(getattr(c, a), (-1, 1)) for a in ("kappa_v", "d_v", "d_h"))
            depth = c.floor_height - pos[..., 2]
            gate = sigmoid(c.s2 * depth)
            fv = (kv * depth - dv * vel[..., 2]) * gate
            s = sigmoid(c.s1 * fv)
            C = np.empty(pos.shape)
            C[..., :2] = (dh * gate)[..., None]
            # -dF_z / d v_z of F_v sigma(s1 F_v), clipped at 0 (W may be any matrix)
            C[..., 2] = np.maximum(dv * gate * (s + c.s1 * fv * s * (1.0 - s)), 0.0)
            JC = Jf * np.sqrt(C).reshape(B, 3 * P, 1)
            K += np.swapaxes(JC, -1, -2) @ JC                     # sum_p J_p^T C_p J_p
        return _BodyFactor(M, K, n)
