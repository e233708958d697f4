"""Forward kinematics, batched over a leading axis, and Jacobians.

Every function takes ``q`` of shape (29,) or (B, 29) and returns arrays with the same leading
shape (none, or B).  Conventions are in :mod:`core.physics.model`.

The computation itself runs in :mod:`._engine` (few states: batch-first arrays, ``matmul``) or
:mod:`._batch` (many states: batch-last arrays); this module converts to the documented
batch-first, skeleton-order layouts.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Tuple

import numpy as np

from ..errors import InvalidValueError, ShapeError
from . import _batch, _engine
from .model import TOPOLOGY, BodyModel

_T = TOPOLOGY
_NSEG = len(_T.parent)
_NDOF = len(_T.dof_segment)

_E3 = np.eye(3)
_ROT = _T.rot_dofs                # (26,) rotational DOFs; "rot index" r <-> DOF _ROT[r]
# Levi-Civita as (3, 9): [a]x = (a @ _EPS9).reshape(3, 3)
_EPS9 = _engine.EPS9


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (both faster than ``np.cross``).

    Small arrays: index gathers (few numpy calls); large arrays: strided component views
    (gathers on a length-3 axis are ~10x slower per element at scale).
    """
    if a.size < 1500 and b.size < 1500:
        # a x b = [a]x b: two small matmuls beat four index gathers
        return ((a @ _EPS9).reshape(a.shape[:-1] + (3, 3)) @ b[..., None])[..., 0]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def as_batch(x, n: int, name: str) -> Tuple[np.ndarray, bool]:
    """``x`` as a float array (B, n); the flag says whether the input had no batch axis."""
    a = np.asarray(x, dtype=float)
    if a.ndim == 1 and a.shape[0] == n:
        return a[None, :], True
    if a.ndim == 2 and a.shape[1] == n:
        return a, False
    raise ShapeError(f"{name} must have shape ({n},) or (B, {n}), got {a.shape}")


@dataclass
class Kinematics:
    """Positions and orientations of all segments for a batch of configurations.

    Attributes (B = batch size)
    ---------------------------
    R : (B, 13, 3, 3)      segment orientations (columns = segment axes in world).
    R_parent : (B, 13, 3, 3)  orientation of each segment's parent (identity for the root).
    origin : (B, 13, 3)    segment origins (proximal joints), m.
    com : (B, 13, 3)       segment centres of mass, m.
    rot_axis : (B, 26, 3)  world direction of every rotational DOF (unit), in DOF order.
    rot_point : (B, 26, 3) a point on each of those axes (its segment's origin).
    axis, dof_point : (B, 29, 3)  the same over all 29 DOFs (translations: e_x, e_y, e_z and
                           zero points).
    """

    R: np.ndarray
    R_parent: np.ndarray
    origin: np.ndarray
    com: np.ndarray
    rot_axis: np.ndarray
    rot_point: np.ndarray
    #: the engine's internal state these arrays came from (reused by dynamics), or None
    engine_state: object = field(default=None, repr=False, compare=False)

    @property
    def axis(self) -> np.ndarray:
        out = np.empty((self.R.shape[0], _NDOF, 3))
        out[:, 0:3] = _E3
        out[:, _ROT] = self.rot_axis
        return out

    @property
    def dof_point(self) -> np.ndarray:
        out = np.zeros((self.R.shape[0], _NDOF, 3))
        out[:, _ROT] = self.rot_point
        return out


_SKEL_PARENT = _T.parent
_ROT_SEG_SK = _T.dof_segment[_ROT]


def engine_state(model: BodyModel, q: np.ndarray, pool=None):
    """Internal kinematic state of a batch q (B, 29): :mod:`._batch` layout for large
    batches (arrays from ``pool``, a :class:`._batch.Pool`, when given), :mod:`._engine`
    layout otherwise."""
    md = _engine.model_data(model)
    if q.shape[0] >= _engine.BATCH_MIN:
        return _batch.fk(_batch.batch_data(md), np.ascontiguousarray(q.T),
                         pool if pool is not None else _batch.fresh)
    return _engine.fk(md, q)


def _public(st) -> Kinematics:
    """Kinematics (batch-first, skeleton order) of an engine state."""
    if isinstance(st, _batch.BState):
        B = st.B
        R = np.ascontiguousarray(st.R[:, :, _engine.POS].transpose(3, 2, 0, 1))
        origin = np.ascontiguousarray(st.origin[:, _engine.POS].transpose(2, 1, 0))
        com = np.ascontiguousarray(st.com[:, _engine.POS].transpose(2, 1, 0))
        ax = st.AX.transpose(0, 2, 3, 1).reshape(_NSEG * 3, B, 3)[_batch.ROT_FLAT]
        axis = np.ascontiguousarray(ax.transpose(1, 0, 2))
    else:
        B = st.B
        R = _engine.seg_to_public(st.R)
        origin = _engine.seg_to_public(st.origin)
        com = _engine.seg_to_public(st.com)
        axis = _engine.slots_to_dof(_engine.axes(st))
    Rp = np.empty_like(R)
    Rp[:, 0] = _E3
    Rp[:, 1:] = R[:, _SKEL_PARENT[1:]]
    return Kinematics(R=R, R_parent=Rp, origin=origin, com=com, rot_axis=axis,
                      rot_point=origin[:, _ROT_SEG_SK], engine_state=st)


def _fk(model: BodyModel, q: np.ndarray) -> Kinematics:
    """FK of a batch ``q`` (B, 29), no checks."""
    return _public(engine_state(model, q))


def _site_points(model: BodyModel, st, seg: np.ndarray, local: np.ndarray) -> np.ndarray:
    """World points (B, n, 3) fixed in skeleton segments ``seg`` of an engine state."""
    iseg = _engine.POS[seg]
    if isinstance(st, _batch.BState):
        loc = tuple(np.asarray(local, dtype=float)[:, j, None] for j in range(3))
        p = _batch.local_points(st.R[:, :, iseg], loc)
        p += st.origin[:, iseg]
        return np.ascontiguousarray(p.transpose(2, 1, 0))
    return np.ascontiguousarray(np.swapaxes(_engine.points(st, iseg, np.asarray(local)), 0, 1))


def _contact_points(st) -> np.ndarray:
    """Contact points (B, P, 3) of an engine state."""
    if isinstance(st, _batch.BState):
        return np.ascontiguousarray(st.cpos.transpose(2, 1, 0))
    return np.ascontiguousarray(np.swapaxes(st.cpos, 0, 1))


def check_q(q, name: str = "q") -> Tuple[np.ndarray, bool]:
    """Validate generalised coordinates (29,) / (B, 29): shape and finiteness."""
    qb, single = as_batch(q, _NDOF, name)
    if not np.isfinite(qb).all():
        b, k = np.argwhere(~np.isfinite(qb))[0]
        raise InvalidValueError(f"{name}[{'' if single else f'{b}, '}{k}] "
                                f"({model_dof_name(k)}) is NaN/inf")
    return qb, single


def model_dof_name(k: int) -> str:
    return BodyModel.dof_names[int(k)]


def forward_kinematics(model: BodyModel, q) -> Kinematics:
    """Segment orientations, origins, COMs and DOF axes for ``q`` (29,) or (B, 29).

    The returned arrays always carry the batch axis (B = 1 for a single configuration).
    """
    qb, _ = check_q(q)
    return _fk(model, qb)


def _points(kin: Kinematics, seg: np.ndarray, local: np.ndarray) -> np.ndarray:
    return kin.origin[:, seg] + (kin.R[:, seg] @ local[:, :, None])[..., 0]


def joint_positions(model: BodyModel, q) -> np.ndarray:
    """Canonical joint positions (21, 3) or (B, 21, 3) for ``q`` (29,) or (B, 29)."""
    qb, single = check_q(q)
    out = _site_points(model, engine_state(model, qb), model.site_segment, model.site_local)
    return out[0] if single else out


def contact_positions(model: BodyModel, q) -> np.ndarray:
    """Contact point positions (P, 3) or (B, P, 3)."""
    qb, single = check_q(q)
    out = _contact_points(engine_state(model, qb))
    return out[0] if single else out


def point_jacobian(model: BodyModel, kin: Kinematics, seg: np.ndarray,
                   points: np.ndarray) -> np.ndarray:
    """Jacobians d(point)/dq (B, n, 3, 29) of world points fixed in segments ``seg`` (n,).

    ``points`` (B, n, 3) are the current world positions.
    """
    B, n = points.shape[0], points.shape[1]
    J = np.zeros((B, n, 3, _NDOF))
    J[:, :, :, 0:3] = _E3
    lever = points[:, :, None, :] - kin.rot_point[:, None, :, :]           # (B, n, 26, 3)
    cols = cross(np.broadcast_to(kin.rot_axis[:, None, :, :], lever.shape), lever)
    mask = _T.anc_dof[seg][:, _ROT]                                         # (n, 26)
    J[:, :, :, _ROT] = np.swapaxes(cols * mask[None, :, :, None], -1, -2)
    return J


def segment_jacobians(model: BodyModel, kin: Kinematics) -> Tuple[np.ndarray, np.ndarray]:
    """COM linear-velocity and angular-velocity Jacobians, each (B, 13, 3, 29)."""
    Jv = point_jacobian(model, kin, np.arange(_NSEG), kin.com)
    Jw = np.zeros_like(Jv)
    mask = _T.anc_dof[:, _ROT]                                              # (13, 26)
    Jw[:, :, :, _ROT] = np.swapaxes(kin.rot_axis[:, None, :, :] * mask[None, :, :, None], -1, -2)
    return Jv, Jw
