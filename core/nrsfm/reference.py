"""Reference formulations of both sub-problems of Eq. (6) with cvxpy (the paper used CVX).

For tests and benchmarks only: cvxpy is imported inside the functions; inference never needs it.
The formulations are written from the paper's matrices, independently of the numpy solver's
tricks (visible-centring, Kronecker normal equations, Gauss-Newton cameras):

* **Weight step** (:func:`weights_step_cvxpy`), exact.  With ``A = [1, B D] (x) I_3`` (Eq. 4-5,
  the leading column of ones carries ``Q_0``), ``S = A Q`` (3f x j) and the block-diagonal camera
  matrix ``K`` (2f x 3f) of Eq. (1):
  ``min_{D, t} || M o (W_2d - K A Q - t 1^T) ||_F^2 + lambda ||B D||_F^2``, where ``M`` is the
  visibility mask (occluded points' equations are multiplied by zero, Sec. 6.2.2) and ``t``
  (2f) the per-frame translations, here free variables instead of being eliminated by centring.
  A convex quadratic program: the numpy solver must reach the same optimum.
* **Camera step** (:func:`camera_step_cvxpy`), a convex relaxation.  For fixed shapes ``S_i``
  the camera of frame ``i`` solves ``min_{M, t} sum_j ||w_ij - t - M S_ij||^2`` subject to
  ``M M^T = s^2 I_2`` (scaled orthonormal rows), a non-convex quadratically constrained quadratic
  program in ``z = [vec(M^T); t]``.  Its Shor semidefinite relaxation lifts ``Z = [z; 1][z; 1]^T``
  to a PSD matrix with ``Z_99 = 1``; the objective and both constraints
  (``|m_1|^2 = |m_2|^2``, ``m_1 . m_2 = 0``) are linear in ``Z``.  The relaxation's optimum is a
  lower bound on the true optimum; where the camera read off ``Z`` attains it (``Z`` of rank
  one; reported per frame as ``tight``) that camera is the certified global optimum, which is what
  the numpy camera step is checked against.  In practice the relaxation is tight for most frames
  of a human pose; where it is not, the bound still bounds the numpy cost from below.
  (Why not the paper's "convex" camera step, an affine least squares: its camera is not
  scaled orthonormal, and projecting it afterwards is exactly the numpy solver's closed-form
  initial value, which is not the minimiser in general.)

:func:`alternate_cvxpy` alternates the two (the paper's scheme) for the benchmark and the
full-pipeline comparison.
"""
from __future__ import annotations

import time
from typing import Dict, Optional, Tuple

import numpy as np

from ..errors import SolverError
from .model import MotionModel
from .solver import Problem, _model_arrays, objective

__all__ = ["weights_step_cvxpy", "camera_step_cvxpy", "alternate_cvxpy"]


def _solve(problem, solver: Optional[str]) -> None:
    """Solve with CLARABEL at tight tolerances (or the named solver with its defaults)."""
    if solver is None or solver == "CLARABEL":
        problem.solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12,
                      tol_ktratio=1e-10, max_iter=500)
    else:
        problem.solve(solver=solver)


def _paper_arrays(prob: Problem, model: MotionModel) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """W_2d (2f x j, normalised, not centred), mask (2f x j), Q (3(k+1) x j)."""
    F, _, J = prob.raw.shape
    w2d = prob.raw.reshape(2 * F, J)  # rows: frame 0 x, frame 0 y, frame 1 x, ...
    mask = np.repeat(prob.mask.astype(float), 2, axis=0)
    q = _model_arrays(model).reshape(-1, J)  # (3(k+1), J)
    return w2d, mask, q


def _camera_matrix(rot: np.ndarray, s: np.ndarray):
    """Block-diagonal K (2f x 3f) of Eq. (1), sparse."""
    import scipy.sparse as sp
    blocks = [s[i] * rot[i, :2] for i in range(len(s))]
    return sp.block_diag(blocks, format="csr")


def weights_step_cvxpy(prob: Problem, model: MotionModel, rot: np.ndarray, s: np.ndarray, *,
                       solver: Optional[str] = None) -> Tuple[np.ndarray, float]:
    """The exact weight step, written as the paper's matrix program (see module doc).

    Parameters
    ----------
    prob : Problem
        From :func:`core.nrsfm.solver.build_problem`.
    model : MotionModel
    rot, s : ndarray
        Cameras (F, 3, 3) and scales (F,) in normalised units.
    solver : str, optional
        cvxpy solver name (default: CLARABEL).

    Returns
    -------
    weights : ndarray, shape (b, k)
    value : float
        The optimal objective as cvxpy reports it (normalised units).
    """
    import cvxpy as cp

    F, _, J = prob.raw.shape
    k, b = model.n_components, prob.n_bases
    w2d, mask, q = _paper_arrays(prob, model)
    kmat = _camera_matrix(rot, s)
    d = cp.Variable((b, k))
    t = cp.Variable((2 * F, 1))
    a_small = cp.hstack([np.ones((F, 1)), prob.basis @ d])  # (F, k+1)
    a_mat = cp.kron(a_small, np.eye(3))  # (3F, 3(k+1)), Eq. (4)-(5)
    shapes = a_mat @ q  # (3F, J), Eq. (3)
    resid = cp.multiply(mask, w2d - kmat @ shapes - t @ np.ones((1, J)))
    cost = cp.sum_squares(resid) + prob.ridge * cp.sum_squares(prob.basis @ d)
    problem = cp.Problem(cp.Minimize(cost))
    _solve(problem, solver)
    if d.value is None or problem.status not in ("optimal", "optimal_inaccurate"):
        raise SolverError(f"cvxpy weight step failed: {problem.status}")
    return np.asarray(d.value), float(problem.value)


def camera_step_cvxpy(prob: Problem, model: MotionModel, weights: np.ndarray, *,
                      solver: Optional[str] = None
                      ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The camera step as one batched Shor SDP relaxation (see module doc).

    Returns
    -------
    rot : ndarray, shape (F, 3, 3)
        Cameras read off the lifted solution (projected onto exact orthonormality).
    s : ndarray, shape (F,)
    bound : ndarray, shape (F,)
        Per-frame optimal value of the relaxation: a lower bound of the camera cost.
    tight : ndarray of bool, shape (F,)
        Frames where the relaxation is tight: the camera read off ``Z`` (its leading eigenvector,
        projected onto exact orthonormality, translation re-optimised) costs no more than
        ``bound`` (to 1e-7 relative); there it is certified globally optimal.
    """
    import cvxpy as cp

    F, _, J = prob.raw.shape
    alpha = prob.basis @ np.asarray(weights, dtype=float)
    body = model.poses(alpha)  # (F, J, 3) raw model shapes (not centred on the visible joints)
    zs, objs, cons = [], [], []
    data: Dict[int, Tuple[np.ndarray, float]] = {}
    for i in np.flatnonzero(prob.valid):
        vis = prob.mask[i]
        pts = body[i, vis]  # (n, 3)
        obs = prob.raw[i][:, vis].T  # (n, 2)
        n = len(pts)
        # residual_j = obs_j - A_j z, z = [m1 (3), m2 (3), t (2)]
        amat = np.zeros((n, 2, 8))
        amat[:, 0, 0:3] = pts
        amat[:, 1, 3:6] = pts
        amat[:, 0, 6] = 1.0
        amat[:, 1, 7] = 1.0
        hq = np.einsum("npa,npb->ab", amat, amat)
        lq = np.einsum("npa,np->a", amat, obs)
        c0 = float((obs ** 2).sum())
        qbar = np.zeros((9, 9))
        qbar[:8, :8] = hq
        qbar[:8, 8] = -lq
        qbar[8, :8] = -lq
        qbar[8, 8] = c0
        z = cp.Variable((9, 9), PSD=True)
        zs.append((i, z))
        data[int(i)] = (qbar, c0)
        objs.append(cp.trace(qbar @ z))
        cons += [z[8, 8] == 1,
                 cp.trace(z[0:3, 0:3]) == cp.trace(z[3:6, 3:6]),
                 cp.trace(z[0:3, 3:6]) == 0]
    problem = cp.Problem(cp.Minimize(cp.sum(cp.hstack(objs))), cons)
    _solve(problem, solver)
    if problem.status not in ("optimal", "optimal_inaccurate"):
        raise SolverError(f"cvxpy camera relaxation failed: {problem.status}")
    rot = np.tile(np.eye(3), (F, 1, 1))
    s = np.zeros(F)
    bound = np.zeros(F)
    tight = np.zeros(F, dtype=bool)
    for i, z in zs:
        qbar, _ = data[int(i)]
        zv = np.asarray(z.value)
        zv = 0.5 * (zv + zv.T)
        bound[i] = float(np.trace(qbar @ zv))
        val, vec = np.linalg.eigh(zv)
        top = vec[:, -1] * np.sqrt(max(val[-1], 0.0))
        top = top / top[8] if abs(top[8]) > 1e-12 else top
        m = np.stack([top[0:3], top[3:6]])
        u, sv, vt = np.linalg.svd(m, full_matrices=False)
        r2 = u @ vt
        if np.linalg.det(np.vstack([r2, np.cross(r2[0], r2[1])])) < 0:  # pragma: no cover
            r2 = -r2
        rot[i] = np.vstack([r2, np.cross(r2[0], r2[1])])
        # optimal scale and translation for this orientation (both enter linearly)
        hq = qbar[:8, :8]
        basis = np.zeros((8, 3))
        basis[0:3, 0], basis[3:6, 0] = r2[0], r2[1]
        basis[6, 1] = basis[7, 2] = 1.0
        lhs = basis.T @ hq @ basis
        rhs = -basis.T @ qbar[:8, 8]
        coef = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        s[i] = abs(float(coef[0]))
        zz = basis @ coef
        cost = float(zz @ hq @ zz + 2 * zz @ qbar[:8, 8] + qbar[8, 8])
        tight[i] = cost <= bound[i] + 1e-7 * max(abs(bound[i]), 1e-12) + 1e-12
    return rot, s, bound, tight


def alternate_cvxpy(prob: Problem, model: MotionModel, weights0: np.ndarray, *,
                    rot0: Optional[np.ndarray] = None, s0: Optional[np.ndarray] = None,
                    n_iter: int = 50, tol: float = 1e-8, target: Optional[float] = None,
                    solver: Optional[str] = None) -> Dict[str, object]:
    """The paper's scheme with the cvxpy sub-problems: camera SDP, weight QP, alternately.

    Starts with a camera step on the shapes of ``weights0`` (or from the cameras ``rot0``,
    ``s0`` when given).  Stops when the relative decrease of the objective (evaluated by
    :func:`core.nrsfm.solver.objective`, the function the numpy solver reports) falls below
    ``tol``, or as soon as the objective is within ``tol`` (relative) of ``target``.

    Returns
    -------
    dict
        ``rot``, ``s``, ``weights``, ``objective``, ``n_iter``, ``seconds``, ``history``
        (objective after every iteration) and ``times`` (elapsed seconds at each).
    """
    t0 = time.perf_counter()
    weights = np.array(weights0, dtype=float)
    if rot0 is None or s0 is None:
        rot, s, _, _ = camera_step_cvxpy(prob, model, weights, solver=solver)
    else:
        rot, s = np.array(rot0, dtype=float), np.array(s0, dtype=float)
    obj = objective(prob, rot, s, weights)[0]
    history, times = [obj], [time.perf_counter() - t0]
    it = 0
    for it in range(1, n_iter + 1):
        weights, _ = weights_step_cvxpy(prob, model, rot, s, solver=solver)
        rot, s, _, _ = camera_step_cvxpy(prob, model, weights, solver=solver)
        new = objective(prob, rot, s, weights)[0]
        history.append(new)
        times.append(time.perf_counter() - t0)
        done = abs(obj - new) <= tol * max(obj, 1e-300)
        obj = new
        if done or (target is not None and obj <= target * (1 + tol)):
            break
    return dict(rot=rot, s=s, weights=weights, objective=obj, n_iter=it,
                seconds=time.perf_counter() - t0, history=history, times=times)
