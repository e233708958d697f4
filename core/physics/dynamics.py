"""Rigid-body dynamics of the body model: fast forward dynamics, inverse dynamics, energy.

Three independent formulations, cross-checked by the tests:

* :func:`core.physics.tmt.mass_matrix` / :func:`core.physics.tmt.tmt_forward_dynamics` -- the
  paper's TMT method (Eq. 9), ``M_gen = J^T M J`` with explicit 78 x 29 Jacobians.  The
  documented formulation; O(n^2) assembly plus a dense 29 x 29 solve.
* :func:`forward_dynamics` -- in world-frame spatial vectors (Plucker coordinates at the world
  origin, angular part first): for a few states the composite-rigid-body mass matrix, a
  Newton-Euler bias and one Cholesky solve (:func:`crba`, fewest numpy calls), for batches the
  articulated-body algorithm (Featherstone's ABA, :func:`aba`), each multi-DOF joint one step
  of the recursion and all segments of one tree depth processed together (3 + 3 passes), the
  3 x 3 joint and 6 x 6 root systems inverted in closed form.  The implementations live in
  :mod:`._engine` (batch-first arrays), :mod:`._batch` (batch-last arrays, large batches) and
  :mod:`._single` (one state, used by single simulations); see their docstrings for why.
* :func:`inverse_dynamics` -- recursive Newton-Euler with 3-vectors (a loop over the 13
  segments), returning generalised forces, including the 6 root forces a motion would need.

Gravity enters ABA as a fictitious acceleration of the world (``a_world = -g``).
"""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from ..errors import ShapeError
from . import _batch, _engine
from .kinematics import (Kinematics, _contact_points, _fk, _public, _site_points, as_batch,
                         check_q, cross, engine_state)
from .model import TOPOLOGY, BodyModel

_T = TOPOLOGY
_NSEG = len(_T.parent)
_NDOF = len(_T.dof_segment)
_E3 = np.eye(3)
_ANC_DOF_F = _T.anc_dof.astype(float)          # (13, 29)
_DSEG = _T.dof_segment
_ROT = _T.rot_dofs
#: batches smaller than this use CRBA + a dense solve (fewer numpy calls), larger ones ABA
ABA_MIN_BATCH = _engine.ABA_MIN_BATCH

skew = _engine.skew
inv3 = _engine.inv3
solve6 = _engine.solve6
spd_solve = _engine.spd_solve


def cross_motion(v: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Spatial motion cross product ``v x m`` over the last axis (6 = angular, linear)."""
    return _engine.crossm(v, m)


def cross_force(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Spatial force cross product ``v x* f`` (6 = moment, force)."""
    return _engine.crossf(v, f)


class Spatial:
    """World-frame spatial quantities of a batch of states (see :func:`spatial_state`).

    S : (B, 30, 6) motion subspace of every DOF (row 29 is a zero pad).
    V : (B, 13, 6) segment twists (angular velocity, velocity of the point at the origin).
    c : (B, 13, 6) velocity-product accelerations ``Sdot qdot`` of every joint.
    I6 : (B, 13, 6, 6) segment spatial inertias about the world origin.

    The arrays are converted from the engine's internal state on first access.
    """

    def __init__(self, model: BodyModel, kin: Kinematics, state, qd: np.ndarray) -> None:
        self.model, self.kin, self.state, self.qd = model, kin, state, qd
        self._cache = {}

    def _get(self, name):
        if name not in self._cache:
            self._cache[name] = _spatial_public(self.state, name)
        return self._cache[name]

    S = property(lambda self: self._get("S"))
    V = property(lambda self: self._get("V"))
    c = property(lambda self: self._get("c"))
    I6 = property(lambda self: self._get("I6"))


def _spatial_public(st, name: str) -> np.ndarray:
    B = st.B
    if isinstance(st, _batch.BState):
        if name == "S":
            S = np.zeros((B, _NDOF + 1, 6))
            S[:, 0:3, 3:] = _E3
            S[:, _ROT] = st.S.transpose(0, 2, 3, 1).reshape(_NSEG * 3, B, 6)[
                _batch.ROT_FLAT].transpose(1, 0, 2)
            return S
        if name == "I6" and st.I6 is None:          # consumed by an in-place ABA
            _batch.inertias(st.bd, st)
        a = {"V": st.V, "c": st.c, "I6": st.I6}[name]
        a = a[:, _engine.POS] if a.ndim == 3 else a[:, :, _engine.POS]
        return np.ascontiguousarray(np.moveaxis(a, -1, 0).swapaxes(1, -1)
                                    if a.ndim == 3 else a.transpose(3, 2, 0, 1))
    if name == "S":
        S = np.zeros((B, _NDOF + 1, 6))
        S[:, :_NDOF] = _engine.dof_subspaces(st)
        return S
    return _engine.seg_to_public({"V": st.V, "c": st.c, "I6": st.I6}[name])


def motion_subspaces(kin: Kinematics) -> np.ndarray:
    """(B, 30, 6) motion subspace of every DOF, world Plucker coordinates; row 29 is zero."""
    B = kin.R.shape[0]
    S = np.zeros((B, _NDOF + 1, 6))
    S[:, _ROT, :3] = kin.rot_axis
    S[:, _ROT, 3:] = cross(kin.rot_point, kin.rot_axis)
    S[:, 0:3, 3:] = _E3
    return S


def _dynamic_state(model: BodyModel, st, qd: np.ndarray, pool=None):
    """Add velocities and inertias to an engine state (in place) for qd (B, 29)."""
    md = _engine.model_data(model)
    if isinstance(st, _batch.BState):
        bd = _batch.batch_data(md)
        P = pool if pool is not None else _batch.fresh
        _batch.motion(bd, st, np.ascontiguousarray(qd.T), P)
        _batch.inertias(bd, st, P)
    else:
        _engine.motion(md, st, qd)
        _engine.inertias(md, st)
    return st


def spatial_state(model: BodyModel, kin: Kinematics, qd: np.ndarray) -> Spatial:
    """Motion subspaces, twists, bias accelerations and spatial inertias (no checks).

    ``kin`` must come from :func:`core.physics.forward_kinematics` (it carries the engine
    state the quantities are computed from)."""
    st = kin.engine_state
    if st is None:
        raise ShapeError("kinematics must come from forward_kinematics")
    return Spatial(model, kin, _dynamic_state(model, st, qd), qd)


def point_wrenches(points: np.ndarray, forces: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Spatial wrenches (B, 13, 6) about the world origin of point forces (B, n, 3) applied
    at world points (B, n, 3) fixed in segments ``seg`` (n,)."""
    B = points.shape[0]
    w = np.concatenate([cross(points, forces), forces], axis=-1)     # (B, n, 6)
    agg = (seg[None, :] == np.arange(_NSEG)[:, None]).astype(float)  # (13, n)
    return agg @ w if B else np.zeros((0, _NSEG, 6))


def _q_of(st) -> np.ndarray:
    return st.qT.T if isinstance(st, _batch.BState) else st.q


def _forward(model: BodyModel, st, tau: np.ndarray, f_ext: Optional[np.ndarray],
             method: str, pool=None) -> np.ndarray:
    """qdd (B, 29) of an engine state with velocities: ``method`` "aba" or "crba"."""
    md = _engine.model_data(model)
    if isinstance(st, _batch.BState):
        if method == "crba":                     # CRBA only in the batch-first engine
            st2 = _engine.state(md, _q_of(st), np.ascontiguousarray(st.qdT.T))
            return _forward(model, st2, tau, f_ext, method)
        bd = _batch.batch_data(md)
        tT = np.ascontiguousarray(tau.T)
        fe = None if f_ext is None else np.ascontiguousarray(
            np.asarray(f_ext).transpose(2, 1, 0)[:, _engine.ORDER])
        return _batch.aba(bd, st, tT[_batch.SLOT_DOF_T], fe, tau_root=tT[:6], inplace=True,
                          P=pool if pool is not None else _batch.fresh).T.copy()
    fe = None if f_ext is None else _engine.seg_from_public(np.asarray(f_ext))
    ts = _engine.slots(tau)
    if method == "aba":
        return _engine.aba(md, st, ts, fe, tau_root=tau[:, :6])
    return _engine.crba(md, st, ts, fe, tau_root=tau[:, :6])


def aba(model: BodyModel, sp: Spatial, tau: np.ndarray,
        f_ext: Optional[np.ndarray] = None) -> np.ndarray:
    """Articulated-body forward dynamics: qdd (B, 29) from generalised forces ``tau`` (B, 29)
    and external wrenches ``f_ext`` (B, 13, 6) about the world origin (no checks).

    Per tree depth (leaves first) with the k <= 3 DOFs of each joint as rows ``St`` (k x 6):
    ``U^T = St IA``, ``D = U^T St^T``, ``u = tau - St pA``, ``Ia = IA - U D^-1 U^T``,
    ``pa = pA + Ia c + U D^-1 u``, accumulated into the parents; then the root's 6 x 6 system
    and a forward pass ``qdd = D^-1 (u - U^T a')``, ``a = a' + S qdd``.
    """
    return _forward(model, sp.state, tau, f_ext, "aba")


def crba(model: BodyModel, sp: Spatial, tau: np.ndarray,
         f_ext: Optional[np.ndarray] = None) -> np.ndarray:
    """Forward dynamics by the composite-rigid-body mass matrix and a world-frame Newton-Euler
    bias, ``qdd = M^-1 (tau - b)``, with one Cholesky solve (no checks; cheaper than
    :func:`aba` in numpy for a handful of states)."""
    return _forward(model, sp.state, tau, f_ext, "crba")


def fast_forward_dynamics(model: BodyModel, sp: Spatial, tau: np.ndarray,
                          f_ext: Optional[np.ndarray] = None) -> np.ndarray:
    """:func:`aba` for batches of at least :data:`ABA_MIN_BATCH` states, :func:`crba` below."""
    return _forward(model, sp.state, tau, f_ext,
                    "aba" if tau.shape[0] >= ABA_MIN_BATCH else "crba")


def composite_mass_matrix(model: BodyModel, sp: Spatial) -> np.ndarray:
    """Mass matrix (B, 29, 29) by composite rigid bodies (equals :func:`core.physics.tmt
    .mass_matrix`)."""
    st = sp.state
    md = _engine.model_data(model)
    if isinstance(st, _batch.BState):
        st = _engine.state(md, _q_of(st), np.ascontiguousarray(st.qdT.T))
    return _engine.mass_matrix(md, st)


class Workspace:
    """Mutable scratch space for one batch of states (pinocchio's ``Data``).

    :meth:`update` runs forward kinematics (and, given velocities, the spatial quantities)
    once; the methods then reuse them.  The model stays immutable; a workspace belongs to one
    caller (not thread-safe).  Large batches are evaluated in a batch-last layout internally,
    in arrays the workspace reuses from one :meth:`update` to the next; every method returns
    the documented batch-first arrays (fresh copies).

    >>> ws = Workspace(model).update(q, qd)          # doctest: +SKIP
    >>> ws.contact_positions(), ws.forward_dynamics(tau)   # doctest: +SKIP
    """

    def __init__(self, model: BodyModel) -> None:
        self.model = model
        self.q: Optional[np.ndarray] = None
        self.qd: Optional[np.ndarray] = None
        self.state = None
        self._kin: Optional[Kinematics] = None
        self._spatial: Optional[Spatial] = None
        self._V = None
        self._pool = _batch.Pool()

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
        st = engine_state(self.model, q, self._pool)
        if qd is not None:
            _dynamic_state(self.model, st, qd, self._pool)
        self.state, self._kin, self._spatial, self._V = st, None, None, None
        return self

    @property
    def kin(self) -> Optional[Kinematics]:
        """Kinematics of the current states (converted on first access)."""
        if self._kin is None and self.state is not None:
            self._kin = _public(self.state)
        return self._kin

    @property
    def spatial(self) -> Optional[Spatial]:
        if self._spatial is None and self.qd is not None:
            self._spatial = Spatial(self.model, self.kin, self.state, self.qd)
        return self._spatial

    def _need_velocities(self):
        if self.qd is None:
            raise ShapeError("this quantity needs velocities: call update(q, qd)")
        return self.state

    def points(self, seg: np.ndarray, local: np.ndarray) -> np.ndarray:
        """World positions (B, n, 3) of points ``local`` (n, 3) fixed in segments ``seg``."""
        return _site_points(self.model, self.state, np.asarray(seg), local)

    def joint_positions(self) -> np.ndarray:
        return self.points(self.model.site_segment, self.model.site_local)

    def contact_positions(self) -> np.ndarray:
        return _contact_points(self.state)

    def _twists(self) -> np.ndarray:
        """Segment twists (B, 13, 6) in skeleton order."""
        if self._V is None:
            st = self._need_velocities()
            if isinstance(st, _batch.BState):
                self._V = np.ascontiguousarray(st.V[:, _engine.POS].transpose(2, 1, 0))
            else:
                self._V = _engine.seg_to_public(st.V)
        return self._V

    def point_velocities(self, seg: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Velocities (B, n, 3) of world points ``pos`` fixed in segments ``seg``."""
        V = self._twists()[:, seg]
        return V[..., 3:] + cross(V[..., :3], pos)

    def mass_matrix(self) -> np.ndarray:
        st = self._need_velocities()
        md = _engine.model_data(self.model)
        if isinstance(st, _batch.BState):
            st = _engine.state(md, self.q, self.qd)
        return _engine.mass_matrix(md, st)

    def forward_dynamics(self, tau: np.ndarray, f_ext: Optional[np.ndarray] = None) -> np.ndarray:
        """qdd (B, 29) for generalised forces (B, 29) and wrenches (B, 13, 6)."""
        st = self._need_velocities()
        return _forward(self.model, st, tau, f_ext,
                        "aba" if tau.shape[0] >= ABA_MIN_BATCH else "crba", self._pool)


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
    tb = np.ascontiguousarray(np.broadcast_to(tb, qb.shape))
    st = _dynamic_state(model, engine_state(model, qb), qdb)
    out = _forward(model, st, tb, _check_wrenches(f_ext, B),
                   "aba" if B >= ABA_MIN_BATCH else "crba")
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
