"""Rigid-body dynamics of the body model: fast forward dynamics, inverse dynamics, energy.

Three independent formulations, cross-checked by the tests:

* :func:`core.physics.tmt.mass_matrix` / :func:`core.physics.tmt.tmt_forward_dynamics` -- the
  paper's TMT method (Eq. 9), ``M_gen = J^T M J`` with explicit 78 x 29 Jacobians.  The
  documented formulation; O(n^2) assembly plus a dense 29 x 29 solve.
* :func:`forward_dynamics` -- the articulated-body algorithm (Featherstone's ABA) in world-frame
  spatial vectors (Plucker coordinates at the world origin, angular part first).  Each
  multi-DOF joint is one step of the recursion with a 6 x 3 motion subspace (1- and 2-DOF joints
  padded with zero columns), and all segments of one tree depth are processed together, so the
  recursion is 3 + 3 passes of numpy operations over (B, segments-at-that-depth) arrays.  No
  dense solve: the 3 x 3 joint and 6 x 6 root systems are inverted in closed form.  This is the
  one simulations use.
* :func:`inverse_dynamics` -- recursive Newton-Euler with 3-vectors (a loop over the 13
  segments), returning generalised forces, including the 6 root forces a motion would need.

Gravity enters ABA as a fictitious acceleration of the world (``a_world = -g``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from ..errors import ShapeError
from .kinematics import Kinematics, _fk, as_batch, check_q, cross
from .model import TOPOLOGY, BodyModel

_T = TOPOLOGY
_NSEG = len(_T.parent)
_NDOF = len(_T.dof_segment)
_E3 = np.eye(3)

# joint slots into an (B, 30, ...) DOF array whose row 29 is a zero pad
_JSLOT = np.where(_T.slot_sign != 0, _T.slot_dof, _NDOF)         # (13, 3)
_PAD_EYE = np.zeros((_NSEG, 3, 3))
for _s in range(_NSEG):
    for _j in range(3):
        if _T.slot_sign[_s, _j] == 0:
            _PAD_EYE[_s, _j, _j] = 1.0
_NSLOTS = [int(max(np.count_nonzero(_T.slot_sign[i]) for i in lvl)) for lvl in _T.levels]
_LVL_SLOT = [_JSLOT[lvl][:, :k] for lvl, k in zip(_T.levels, _NSLOTS)]
_LVL_PAD = [_PAD_EYE[lvl][:, :k, :k] for lvl, k in zip(_T.levels, _NSLOTS)]
_ANC_DOF_F = _T.anc_dof.astype(float)          # (13, 29)
_STRICT_F = _T.strict_anc_dof.astype(float)    # (29, 29)
_ANC_SEG_F = _T.anc_seg.astype(float)          # (13, 13) [s, a]: a is s or an ancestor
_DESC_F = _ANC_SEG_F.T.copy()                  # [a, s]: s is a or a descendant of a
_DSEG = _T.dof_segment
# CRBA assembly mask: A[l, k] = 1 when DOF l's segment is k's segment or an ancestor of it,
# halved where both hold (same joint) so that M = H * A + (H * A)^T
_AMASK = _T.anc_seg[_DSEG][:, _DSEG].T.astype(float)
_AMASK = _AMASK - 0.5 * (_AMASK * _AMASK.T)
#: batches smaller than this use CRBA + a dense solve (fewer numpy calls), larger ones ABA
ABA_MIN_BATCH = 16
_OWN_F = _T.own_dof.astype(float)              # (13, 29)
_ROT = _T.rot_dofs
_LEVELS = _T.levels
# per level > 0: unique parents and the (parents x children) incidence matrix
_AGG = []
for _lvl in _LEVELS[1:]:
    _par = _T.parent[_lvl]
    _pu = np.unique(_par)
    _AGG.append((_pu, (_par[None, :] == _pu[:, None]).astype(float)))
# Levi-Civita as a (3, 9) matrix: skew(c) = (c @ _EPS).reshape(3, 3)
_EPS = np.zeros((3, 9))
for _i in range(3):
    for _j in range(3):
        for _k in range(3):
            _EPS[_k, 3 * _i + _j] = -float(np.linalg.det(_E3[[_i, _j, _k]]))
# spatial inertia about the origin, linear in the features
# [Ic (9), m c c^T (9), m |c|^2, m c (3), m]:  [[Ic + m(|c|^2 - c c^T), m [c]x], [-m [c]x, m 1]]
_G6 = np.zeros((23, 36))
for _i in range(3):
    for _j in range(3):
        _G6[3 * _i + _j, 6 * _i + _j] = 1.0
        _G6[9 + 3 * _i + _j, 6 * _i + _j] = -1.0
        for _k in range(3):
            _G6[19 + _k, 6 * _i + 3 + _j] = _EPS[_k, 3 * _i + _j]
            _G6[19 + _k, 6 * (3 + _i) + _j] = -_EPS[_k, 3 * _i + _j]
    _G6[18, 7 * _i] = 1.0
    _G6[22, 7 * (3 + _i)] = 1.0
_R1 = np.array([1, 2, 0])[:, None]
_R2 = np.array([2, 0, 1])[:, None]
_C1 = np.array([1, 2, 0])[None, :]
_C2 = np.array([2, 0, 1])[None, :]
_MA = np.array([0, 0, 1])
_MB = np.array([0, 1, 0])
_MF = np.array([0, 1, 0])
_MG = np.array([0, 1, 1])


def skew(c: np.ndarray) -> np.ndarray:
    """Cross-product matrices (..., 3, 3) of vectors (..., 3)."""
    return (c @ _EPS).reshape(c.shape[:-1] + (3, 3))


def inv3(M: np.ndarray) -> np.ndarray:
    """Closed-form inverse of (..., 3, 3) matrices (adjugate / determinant)."""
    cof = M[..., _R1, _C1] * M[..., _R2, _C2] - M[..., _R1, _C2] * M[..., _R2, _C1]
    det = np.sum(M[..., 0, :] * cof[..., 0, :], axis=-1)
    return np.swapaxes(cof, -1, -2) / det[..., None, None]


def solve6(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve symmetric positive definite (..., 6, 6) systems by 3 x 3 block elimination."""
    A11, A12, A22 = A[..., :3, :3], A[..., :3, 3:], A[..., 3:, 3:]
    b1, b2 = b[..., :3, None], b[..., 3:, None]
    A22i = inv3(A22)
    G = A12 @ A22i
    x1 = inv3(A11 - G @ np.swapaxes(A12, -1, -2)) @ (b1 - G @ b2)
    x2 = A22i @ (b2 - np.swapaxes(A12, -1, -2) @ x1)
    return np.concatenate([x1, x2], axis=-2)[..., 0]


def cross_motion(v: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Spatial motion cross product ``v x m`` over the last axis (6 = angular, linear)."""
    if v.size < 1500:
        v2 = v.reshape(v.shape[:-1] + (2, 3))
        m2 = m.reshape(m.shape[:-1] + (2, 3))
        X = cross(v2[..., _MA, :], m2[..., _MB, :])   # w x mw, w x mv, v0 x mw
        return np.concatenate([X[..., 0, :], X[..., 1, :] + X[..., 2, :]], axis=-1)
    out = np.empty(np.broadcast_shapes(v.shape, m.shape))
    w, v0, mw = v[..., :3], v[..., 3:], m[..., :3]
    out[..., :3] = cross(w, mw)
    out[..., 3:] = cross(w, m[..., 3:])
    out[..., 3:] += cross(v0, mw)
    return out


def cross_force(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Spatial force cross product ``v x* f`` (6 = moment, force)."""
    if v.size < 1500:
        v2 = v.reshape(v.shape[:-1] + (2, 3))
        f2 = f.reshape(f.shape[:-1] + (2, 3))
        X = cross(v2[..., _MF, :], f2[..., _MG, :])   # w x n, v0 x F, w x F
        return np.concatenate([X[..., 0, :] + X[..., 1, :], X[..., 2, :]], axis=-1)
    out = np.empty(np.broadcast_shapes(v.shape, f.shape))
    w, F = v[..., :3], f[..., 3:]
    out[..., :3] = cross(w, f[..., :3])
    out[..., :3] += cross(v[..., 3:], F)
    out[..., 3:] = cross(w, F)
    return out


@dataclass
class Spatial:
    """World-frame spatial quantities of a batch of states (see :func:`spatial_state`).

    S : (B, 30, 6) motion subspace of every DOF (row 29 is a zero pad).
    V : (B, 13, 6) segment twists (angular velocity, velocity of the point at the origin).
    c : (B, 13, 6) velocity-product accelerations ``Sdot qdot`` of every joint.
    I6 : (B, 13, 6, 6) segment spatial inertias about the world origin.
    """

    kin: Kinematics
    S: np.ndarray
    V: np.ndarray
    c: np.ndarray
    I6: np.ndarray


def motion_subspaces(kin: Kinematics) -> np.ndarray:
    """(B, 30, 6) motion subspace of every DOF, world Plucker coordinates; row 29 is zero."""
    B = kin.R.shape[0]
    S = np.zeros((B, _NDOF + 1, 6))
    S[:, _ROT, :3] = kin.rot_axis
    S[:, _ROT, 3:] = cross(kin.rot_point, kin.rot_axis)
    S[:, 0:3, 3:] = _E3
    return S


def spatial_state(model: BodyModel, kin: Kinematics, qd: np.ndarray) -> Spatial:
    """Motion subspaces, twists, bias accelerations and spatial inertias (no checks)."""
    B = qd.shape[0]
    S = motion_subspaces(kin)
    SQ = S[:, :_NDOF] * qd[:, :, None]
    V = _ANC_DOF_F @ SQ
    c = _OWN_F @ cross_motion(_STRICT_F @ SQ, SQ)
    Ic = (kin.R @ model.inertia) @ np.ascontiguousarray(np.swapaxes(kin.R, -1, -2))
    mc = model.mass[:, None] * kin.com
    feats = np.concatenate([
        Ic.reshape(B, _NSEG, 9),
        (mc[..., :, None] * kin.com[..., None, :]).reshape(B, _NSEG, 9),
        np.sum(mc * kin.com, axis=-1, keepdims=True),
        mc,
        np.broadcast_to(model.mass[:, None], (B, _NSEG, 1))], axis=-1)
    # stacked (B, 13, 23) @ (23, 36): small per-member GEMMs; one (13 B, 23) GEMM would be
    # multi-threaded by OpenBLAS, which is ~10x slower on a loaded 2-core machine
    I6 = (feats @ _G6).reshape(B, _NSEG, 6, 6)
    return Spatial(kin=kin, S=S, V=V, c=c, I6=I6)


def point_wrenches(points: np.ndarray, forces: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Spatial wrenches (B, 13, 6) about the world origin of point forces (B, n, 3) applied
    at world points (B, n, 3) fixed in segments ``seg`` (n,)."""
    B = points.shape[0]
    w = np.concatenate([cross(points, forces), forces], axis=-1)     # (B, n, 6)
    agg = (seg[None, :] == np.arange(_NSEG)[:, None]).astype(float)  # (13, n)
    return agg @ w if B else np.zeros((0, _NSEG, 6))


def _mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product over the last two / one axes."""
    return np.einsum("...ij,...j->...i", M, v)


def _mtv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched transposed matrix-vector product ``M^T v``."""
    return np.einsum("...ji,...j->...i", M, v)


def aba(model: BodyModel, sp: Spatial, tau: np.ndarray,
        f_ext: Optional[np.ndarray] = None) -> np.ndarray:
    """Articulated-body forward dynamics: qdd (B, 29) from generalised forces ``tau`` (B, 29)
    and external wrenches ``f_ext`` (B, 13, 6) about the world origin (no checks).

    Per tree depth (leaves first) with the k <= 3 DOFs of each joint as rows ``St`` (k x 6):
    ``U^T = St IA``, ``D = U^T St^T``, ``u = tau - St pA``, ``Ia = IA - U D^-1 U^T``,
    ``pa = pA + Ia c + U D^-1 u``, accumulated into the parents; then the root's 6 x 6 system
    and a forward pass ``qdd = D^-1 (u - U^T a')``, ``a = a' + S qdd``.
    """
    kin, S, V, c, I6 = sp.kin, sp.S, sp.V, sp.c, sp.I6
    B = tau.shape[0]
    pA = cross_force(V, _mv(I6, V))
    if f_ext is not None:
        pA -= f_ext
    IA = I6.copy()
    tau_ext = np.concatenate([tau, np.zeros((B, 1))], axis=1)
    saved = []
    for L in range(len(_LEVELS) - 1, 0, -1):
        lvl, slots = _LEVELS[L], _LVL_SLOT[L]
        pu, C = _AGG[L - 1]
        n, k = slots.shape
        IAi, pAi, St = IA[:, lvl], pA[:, lvl], S[:, slots]      # St: (B, n, k, 6)
        Ut = St @ IAi                                            # U^T (IA symmetric)
        Dm = Ut @ np.swapaxes(St, -1, -2)
        Di = 1.0 / Dm if k == 1 else inv3(Dm + _LVL_PAD[L])
        u = tau_ext[:, slots] - _mv(St, pAi)
        DUt = Di @ Ut
        Ia = IAi - np.swapaxes(Ut, -1, -2) @ DUt
        pa = pAi + _mv(Ia, c[:, lvl]) + _mtv(DUt, u)
        IA[:, pu] += (C @ Ia.reshape(B, n, 36)).reshape(B, len(pu), 6, 6)
        pA[:, pu] += C @ pa
        saved.append((Di, u, DUt, St))
    # floating root: the 6-DOF joint transmits f = S0^-T tau_root
    f0 = -pA[:, 0]
    A = np.swapaxes(kin.rot_axis[:, 0:3], -1, -2)              # columns: rz, rx, ry axes
    p0 = kin.origin[:, 0]
    if np.any(tau[:, 0:6]):
        F = tau[:, 0:3]
        n = _mv(inv3(np.swapaxes(A, -1, -2)), tau[:, 3:6]) - cross(F, p0)
        f0 = f0 + np.concatenate([n, F], axis=-1)
    a0 = solve6(IA[:, 0], f0)
    g = np.zeros(6)
    g[3:] = -model.gravity
    x = a0 - g - c[:, 0]
    qdd = np.empty((B, _NDOF + 1))
    qdd[:, 3:6] = _mv(inv3(A), x[:, :3])
    qdd[:, 0:3] = x[:, 3:] - cross(p0, x[:, :3])
    acc = np.empty((B, _NSEG, 6))
    acc[:, 0] = a0
    for L, (Di, u, DUt, St) in zip(range(1, len(_LEVELS)), saved[::-1]):
        lvl = _LEVELS[L]
        ap = acc[:, _T.parent[lvl]] + c[:, lvl]
        qj = _mv(Di, u) - _mv(DUt, ap)
        acc[:, lvl] = ap + _mtv(St, qj)
        qdd[:, _LVL_SLOT[L]] = qj
    return qdd[:, :_NDOF]


def crba(model: BodyModel, sp: Spatial, tau: np.ndarray,
         f_ext: Optional[np.ndarray] = None) -> np.ndarray:
    """Forward dynamics by the composite-rigid-body mass matrix and a world-frame Newton-Euler
    bias, ``qdd = M^-1 (tau - b)``, with a dense solve (no checks; cheaper than :func:`aba`
    in numpy for a handful of states)."""
    S, V, I6 = sp.S[:, :_NDOF], sp.V, sp.I6
    M = composite_mass_matrix(model, sp)
    g = np.zeros(6)
    g[3:] = -model.gravity
    acc = _ANC_SEG_F @ sp.c + g                                   # bias accelerations
    IV = _mv(I6, V)
    f = _mv(I6, acc) + cross_force(V, IV)
    if f_ext is not None:
        f -= f_ext
    bias = np.sum(S * (_DESC_F @ f)[:, _DSEG], axis=-1)
    return spd_solve(M, tau - bias)


_AUG = np.zeros((2 * _NDOF, 2 * _NDOF))
_AUG[_NDOF:, :_NDOF] = np.eye(_NDOF)
_AUG[:_NDOF, _NDOF:] = np.eye(_NDOF)
_AUG[_NDOF:, _NDOF:] = 1e20 * np.eye(_NDOF)


def spd_solve(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve SPD systems (B, 29, 29) x = (B, 29) with one Cholesky factorisation.

    ``np.linalg.solve`` (LU) is multi-threaded by OpenBLAS even at n = 29 and takes 0.02-6 ms
    per call on a loaded machine; ``cholesky`` is not.  The Cholesky factor of the augmented
    matrix ``[[M, I], [I, c I]]`` (c huge, only there to keep it positive definite) holds
    ``L^-T`` in its lower-left block, so ``M^-1 b = L^-T (L^-T)^T b`` needs no triangular solve.
    """
    A = np.empty((M.shape[0], 2 * _NDOF, 2 * _NDOF))
    A[:] = _AUG
    A[:, :_NDOF, :_NDOF] = M
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        from ..errors import SolverError
        raise SolverError("mass matrix is not positive definite (degenerate model)") from None
    X = L[:, _NDOF:, :_NDOF]                                   # L^-T
    return _mv(X, _mtv(X, b))


def fast_forward_dynamics(model: BodyModel, sp: Spatial, tau: np.ndarray,
                          f_ext: Optional[np.ndarray] = None) -> np.ndarray:
    """:func:`aba` for batches of at least :data:`ABA_MIN_BATCH` states, :func:`crba` below."""
    if tau.shape[0] >= ABA_MIN_BATCH:
        return aba(model, sp, tau, f_ext)
    return crba(model, sp, tau, f_ext)


def composite_mass_matrix(model: BodyModel, sp: Spatial) -> np.ndarray:
    """Mass matrix (B, 29, 29) by composite rigid bodies (equals :func:`core.physics.tmt
    .mass_matrix`; used by :func:`crba`)."""
    S, I6 = sp.S[:, :_NDOF], sp.I6
    B = S.shape[0]
    Icomp = (_DESC_F @ I6.reshape(B, _NSEG, 36)).reshape(B, _NSEG, 6, 6)
    H = (S @ np.swapaxes(_mv(Icomp[:, _DSEG], S), -1, -2)) * _AMASK
    return H + np.swapaxes(H, -1, -2)


class Workspace:
    """Mutable scratch space for one batch of states (pinocchio's ``Data``).

    :meth:`update` runs forward kinematics (and, given velocities, the spatial quantities)
    once; the methods then reuse them.  The model stays immutable; a workspace belongs to one
    caller (not thread-safe).

    >>> ws = Workspace(model).update(q, qd)          # doctest: +SKIP
    >>> ws.contact_positions(), ws.forward_dynamics(tau)   # doctest: +SKIP
    """

    def __init__(self, model: BodyModel) -> None:
        self.model = model
        self.q: Optional[np.ndarray] = None
        self.qd: Optional[np.ndarray] = None
        self.kin: Optional[Kinematics] = None
        self.spatial: Optional[Spatial] = None

    def update(self, q, qd=None, checked: bool = True) -> "Workspace":
        """Set the states (B, 29) (and velocities); ``checked=False`` skips validation."""
        if checked:
            q = check_q(q, "q")[0]
            if qd is not None:
                qd = check_q(qd, "qd")[0]
                if qd.shape != q.shape:
                    raise ShapeError(f"q and qd must have the same shape, got {q.shape} and "
                                     f"{qd.shape}")
        self.q, self.qd = q, qd
        self.kin = _fk(self.model, q)
        self.spatial = spatial_state(self.model, self.kin, qd) if qd is not None else None
        return self

    def _need_velocities(self) -> Spatial:
        if self.spatial is None:
            raise ShapeError("this quantity needs velocities: call update(q, qd)")
        return self.spatial

    def points(self, seg: np.ndarray, local: np.ndarray) -> np.ndarray:
        """World positions (B, n, 3) of points ``local`` (n, 3) fixed in segments ``seg``."""
        k = self.kin
        return k.origin[:, seg] + (k.R[:, seg] @ local[:, :, None])[..., 0]

    def joint_positions(self) -> np.ndarray:
        return self.points(self.model.site_segment, self.model.site_local)

    def contact_positions(self) -> np.ndarray:
        return self.points(self.model.contact_segment, self.model.contact_local)

    def point_velocities(self, seg: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Velocities (B, n, 3) of world points ``pos`` fixed in segments ``seg``."""
        V = self._need_velocities().V[:, seg]
        return V[..., 3:] + cross(V[..., :3], pos)

    def mass_matrix(self) -> np.ndarray:
        return composite_mass_matrix(self.model, self._need_velocities())

    def forward_dynamics(self, tau: np.ndarray, f_ext: Optional[np.ndarray] = None) -> np.ndarray:
        """qdd (B, 29) for generalised forces (B, 29) and wrenches (B, 13, 6)."""
        return fast_forward_dynamics(self.model, self._need_velocities(), tau, f_ext)


def _check_pair(q, qd):
    qb, single = check_q(q, "q")
    qdb, single2 = check_q(qd, "qd")
    if qb.shape != qdb.shape:
        raise ShapeError(f"q and qd must have the same shape, got {qb.shape} and {qdb.shape}")
    return qb, qdb, single


def _check_wrenches(f_ext, B):
    if f_ext is None:
        return None
    f = np.asarray(f_ext, dtype=float)
    if f.shape == (_NSEG, 6):
        f = np.broadcast_to(f, (B, _NSEG, 6))
    if f.shape != (B, _NSEG, 6):
        raise ShapeError(f"f_ext must have shape ({_NSEG}, 6) or ({B}, {_NSEG}, 6), "
                         f"got {f.shape}")
    return f


def forward_dynamics(model: BodyModel, q, qd, tau=None, f_ext=None) -> np.ndarray:
    """Generalised accelerations (ABA).

    Parameters
    ----------
    q, qd : array (29,) or (B, 29)
    tau : array (29,) or (B, 29), optional
        Generalised forces (root entries are root forces; the physical model has none).
    f_ext : array (13, 6) or (B, 13, 6), optional
        External wrenches on the segments, about the world origin (moment, force); see
        :func:`point_wrenches`.

    Returns
    -------
    qdd : ndarray, same shape as ``q``
    """
    qb, qdb, single = _check_pair(q, qd)
    B = qb.shape[0]
    tb = np.zeros_like(qb) if tau is None else as_batch(tau, _NDOF, "tau")[0]
    tb = np.broadcast_to(tb, qb.shape)
    sp = spatial_state(model, _fk(model, qb), qdb)
    out = fast_forward_dynamics(model, sp, tb, _check_wrenches(f_ext, B))
    return out[0] if single else out


def inverse_dynamics(model: BodyModel, q, qd, qdd, f_ext=None) -> np.ndarray:
    """Generalised forces tau (29,) / (B, 29) that produce ``qdd`` (recursive Newton-Euler).

    The first 6 entries are the root forces the motion would need (zero for a motion the
    unactuated model can perform); ``f_ext`` as in :func:`forward_dynamics`.
    """
    qb, qdb, single = _check_pair(q, qd)
    qddb, _ = check_q(qdd, "qdd")
    if qddb.shape != qb.shape:
        raise ShapeError(f"qdd must have the shape of q {qb.shape}, got {qddb.shape}")
    B = qb.shape[0]
    fe = _check_wrenches(f_ext, B)
    kin = _fk(model, qb)
    axis = kin.axis
    g = model.gravity
    w = np.zeros((B, _NSEG, 3))
    wd = np.zeros((B, _NSEG, 3))
    ao = np.zeros((B, _NSEG, 3))       # acceleration of each segment's origin
    force = np.zeros((B, _NSEG, 3))
    moment = np.zeros((B, _NSEG, 3))   # about the segment's COM
    Ic = kin.R @ model.inertia @ np.swapaxes(kin.R, -1, -2)
    for s in range(_NSEG):
        p = int(_T.parent[s])
        if p < 0:
            wp = np.zeros((B, 3))
            wdp = np.zeros((B, 3))
            ao[:, s] = qddb[:, 0:3]
        else:
            wp, wdp = w[:, p], wd[:, p]
            r = kin.origin[:, s] - kin.origin[:, p]
            ao[:, s] = ao[:, p] + cross(wdp, r) + cross(wp, cross(wp, r))
        wi, wdi = wp, wdp
        for k in _T.seg_dofs[s]:
            if not _T.dof_is_rot[k]:
                continue
            a = axis[:, k]
            wdi = wdi + a * qddb[:, k, None] + cross(wi, a) * qdb[:, k, None]
            wi = wi + a * qdb[:, k, None]
        w[:, s], wd[:, s] = wi, wdi
        rc = kin.com[:, s] - kin.origin[:, s]
        ac = ao[:, s] + cross(wdi, rc) + cross(wi, cross(wi, rc))
        force[:, s] = model.mass[s] * (ac - g)
        Iw = (Ic[:, s] @ wi[..., None])[..., 0]
        moment[:, s] = (Ic[:, s] @ wdi[..., None])[..., 0] + cross(wi, Iw)
    # backward: force/moment each segment receives from its parent, moments about origins
    f_tot = force.copy()
    n_tot = moment + cross(kin.com - kin.origin, force)
    if fe is not None:
        # wrench about the world origin -> about the segment origin
        f_tot -= fe[..., 3:]
        n_tot -= fe[..., :3] - cross(kin.origin, fe[..., 3:])
    tau = np.zeros((B, _NDOF))
    for s in range(_NSEG - 1, -1, -1):
        for k in _T.seg_dofs[s]:
            if _T.dof_is_rot[k]:
                tau[:, k] = np.sum(axis[:, k] * n_tot[:, s], axis=-1)
            else:
                tau[:, k] = f_tot[:, s, _T.dof_axis[k]]
        p = int(_T.parent[s])
        if p >= 0:
            f_tot[:, p] += f_tot[:, s]
            n_tot[:, p] += n_tot[:, s] + cross(kin.origin[:, s] - kin.origin[:, p], f_tot[:, s])
    return tau[0] if single else tau


def _velocities(model: BodyModel, kin: Kinematics, qd: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Segment angular velocities and COM velocities (B, 13, 3) each."""
    V = _ANC_DOF_F @ (motion_subspaces(kin)[:, :_NDOF] * qd[:, :, None])
    w, v0 = V[..., :3], V[..., 3:]
    return w, v0 + cross(w, kin.com)


def kinetic_energy(model: BodyModel, q, qd) -> np.ndarray:
    """Kinetic energy (scalar or (B,)), J."""
    qb, qdb, single = _check_pair(q, qd)
    kin = _fk(model, qb)
    w, vc = _velocities(model, kin, qdb)
    Ic = kin.R @ model.inertia @ np.swapaxes(kin.R, -1, -2)
    t = 0.5 * np.sum(model.mass * np.sum(vc * vc, -1), -1) + 0.5 * np.sum(
        w * (Ic @ w[..., None])[..., 0], axis=(-1, -2))
    return t[0] if single else t


def potential_energy(model: BodyModel, q) -> np.ndarray:
    """Gravitational potential energy (scalar or (B,)), J, zero at z = 0."""
    qb, single = check_q(q)
    kin = _fk(model, qb)
    v = -np.sum(model.mass * (kin.com @ model.gravity), axis=-1)
    return v[0] if single else v


def momentum(model: BodyModel, q, qd) -> Tuple[np.ndarray, np.ndarray]:
    """Linear momentum and angular momentum about the world origin, (3,) / (B, 3) each."""
    qb, qdb, single = _check_pair(q, qd)
    kin = _fk(model, qb)
    w, vc = _velocities(model, kin, qdb)
    Ic = kin.R @ model.inertia @ np.swapaxes(kin.R, -1, -2)
    p = model.mass[:, None] * vc
    L = np.sum(cross(kin.com, p) + (Ic @ w[..., None])[..., 0], axis=1)
    P = p.sum(axis=1)
    return (P[0], L[0]) if single else (P, L)


def center_of_mass(model: BodyModel, q) -> np.ndarray:
    """Whole-body centre of mass (3,) / (B, 3)."""
    qb, single = check_q(q)
    c = np.einsum("s,bsk->bk", model.mass, _fk(model, qb).com) / model.mass.sum()
    return c[0] if single else c
