"""Forward kinematics, batched over a leading axis, and Jacobians.

Every function takes ``q`` of shape (29,) or (B, 29) and returns arrays with the same leading
shape (none, or B).  Conventions are in :mod:`core.physics.model`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np

from ..errors import InvalidValueError, ShapeError
from .model import TOPOLOGY, BodyModel

_T = TOPOLOGY
_NSEG = len(_T.parent)
_NDOF = len(_T.dof_segment)

_E3 = np.eye(3)
_PARENT1 = _T.parent + 1          # index into arrays with the world frame at slot 0
_ANC_F = _T.anc_seg.astype(float)  # (13, 13)
_ROT = _T.rot_dofs                # (26,) rotational DOFs; "rot index" r <-> DOF _ROT[r]
_NROT = len(_ROT)
_ROT_SEG = _T.rot_slot[:, 0]
_ROT_SLOT = _T.rot_slot[:, 1]
_ROT_AXIS = _T.dof_axis[_ROT]
_ROT_SIGN = _T.dof_sign[_ROT]
_ROT_OF_DOF = np.full(_NDOF, _NROT)
_ROT_OF_DOF[_ROT] = np.arange(_NROT)
# elementary rotation of every rotational DOF, flattened 3x3 (Rodrigues about a unit axis):
# R = a a^T + cos (I - a a^T) + sin [a]x ; row _NROT is the identity (padding)
_EBASE = np.zeros((_NROT + 1, 9))
_EBASE[_NROT] = _E3.ravel()
_CP1 = np.empty(_NROT, int)
_CP2 = np.empty(_NROT, int)
_SP = np.empty(_NROT, int)
_MSP = np.empty(_NROT, int)
for _r, _a in enumerate(_ROT_AXIS):
    _b, _c = (_a + 1) % 3, (_a + 2) % 3
    _EBASE[_r, 4 * _a] = 1.0
    _CP1[_r], _CP2[_r] = 4 * _b, 4 * _c
    _SP[_r], _MSP[_r] = 3 * _c + _b, 3 * _b + _c     # [a]x: +1 at (c, b), -1 at (b, c)
_R26 = np.arange(_NROT)
# slot layout (13, 3) of rot indices, padded with the identity row
_SLOT_ROT = np.where(_T.slot_sign != 0, _ROT_OF_DOF[_T.slot_dof], _NROT)
# Levi-Civita as (3, 9): [a]x = (a @ _EPS9).reshape(3, 3)
_EPS9 = np.zeros((3, 9))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _EPS9[_k, 3 * _i + _j] = -1.0
    _EPS9[_k, 3 * _j + _i] = 1.0
_I1 = np.array([1, 2, 0])
_I2 = np.array([2, 0, 1])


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


def _fk(model: BodyModel, q: np.ndarray) -> Kinematics:
    """FK of a batch ``q`` (B, 29), no checks."""
    B = q.shape[0]
    ang = q[:, _ROT] * _ROT_SIGN                                  # (B, 26)
    c, s = np.cos(ang), np.sin(ang)
    E = np.empty((B, _NROT + 1, 9))
    E[:] = _EBASE
    E[:, _R26, _CP1] = c
    E[:, _R26, _CP2] = c
    E[:, _R26, _SP] = s
    E[:, _R26, _MSP] = -s
    Es = E.reshape(B, _NROT + 1, 3, 3)[:, _SLOT_ROT]            # (B, 13, slot, 3, 3)
    E01 = Es[:, :, 0] @ Es[:, :, 1]
    Rj = E01 @ Es[:, :, 2]                                        # joint rotations
    Rall = np.empty((B, _NSEG + 1, 3, 3))
    Rall[:, 0] = _E3
    for lvl in _T.levels:
        Rall[:, lvl + 1] = Rall[:, _PARENT1[lvl]] @ Rj[:, lvl]
    R = Rall[:, 1:]
    Rp = Rall[:, _PARENT1]
    d = (Rp @ model.joint_offset[:, :, None])[..., 0]   # matmul: ~3x faster than einsum here
    origin = q[:, None, 0:3] + _ANC_F @ d
    com = origin + (R @ model.com[:, :, None])[..., 0]
    # axis of slot j = R_parent (E_0 .. E_j) e_axis_j: a column of the partial products
    P = np.stack([Es[:, :, 0], E01, Rj], axis=2).swapaxes(-1, -2)  # (B, 13, slot, col, row)
    local = P[:, _ROT_SEG, _ROT_SLOT, _ROT_AXIS] * _ROT_SIGN[:, None]  # (B, 26, 3)
    axis = np.einsum("bkij,bkj->bki", Rp[:, _ROT_SEG], local)
    return Kinematics(R=R, R_parent=Rp, origin=origin, com=com, rot_axis=axis,
                      rot_point=origin[:, _ROT_SEG])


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
    out = _points(_fk(model, qb), model.site_segment, model.site_local)
    return out[0] if single else out


def contact_positions(model: BodyModel, q) -> np.ndarray:
    """Contact point positions (P, 3) or (B, P, 3)."""
    qb, single = check_q(q)
    out = _points(_fk(model, qb), model.contact_segment, model.contact_local)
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
