"""The TMT method of the paper (Eq. 9), literally: the documented reference formulation.

Dependent coordinates are the 13 segment COM positions and orientations; their velocities
``xdot = J qdot`` (J: 78 x 29, per segment 3 COM-velocity rows then 3 angular-velocity rows).
With ``M = diag(m_s I_3, I_s)`` (world-frame inertias about the COMs)::

    M_gen qdd = tau + J^T (M (a_g - G) + F_c) - J_w^T (w x I w)                    (Eq. 9)

``G = Jdot qdot`` is the convective acceleration; the gyroscopic term ``w x I w`` of the
rotational rows (implicit in the paper's ``G``) is written out.  Contact forces enter through
the contact-point Jacobians, ``J_c^T F_c``.

Cost: assembling ``J^T M J`` and a dense solve are O(n^2) and O(n^3); this module is the
cross-check for the fast :func:`core.physics.dynamics.forward_dynamics`, not the production path.
"""
from __future__ import annotations

from typing import Tuple

import numpy as np

from ..errors import ShapeError
from .dynamics import _check_pair, spd_solve
from .kinematics import _fk, check_q, cross, point_jacobian, segment_jacobians
from .model import TOPOLOGY, BodyModel

_T = TOPOLOGY
_ROT = _T.rot_dofs
_NSEG = len(_T.parent)
_NDOF = len(_T.dof_segment)


def _jtmj(model: BodyModel, kin, Jv: np.ndarray, Jw: np.ndarray,
          Ic: np.ndarray) -> np.ndarray:
    """``J^T M J`` from the (B, 13, 3, 29) COM and angular Jacobians (stacked matmuls)."""
    B = Jv.shape[0]
    Jv2 = Jv.reshape(B, -1, _NDOF)
    mJv = (Jv * model.mass[:, None, None]).reshape(B, -1, _NDOF)
    IJw = (Ic @ Jw).reshape(B, -1, _NDOF)
    return np.swapaxes(Jv2, -1, -2) @ mJv + np.swapaxes(Jw.reshape(B, -1, _NDOF), -1, -2) @ IJw


def mass_matrix(model: BodyModel, q) -> np.ndarray:
    """Generalised mass matrix ``J^T M J`` (29, 29) or (B, 29, 29)."""
    qb, single = check_q(q)
    kin = _fk(model, qb)
    Jv, Jw = segment_jacobians(model, kin)
    Ic = kin.R @ model.inertia @ np.swapaxes(kin.R, -1, -2)
    Mg = _jtmj(model, kin, Jv, Jw, Ic)
    return Mg[0] if single else Mg


def _convective(kin, qd: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Convective accelerations ``Jdot qdot`` of the COMs and angular velocities, (B, 13, 3)
    each, and the segment angular velocities (B, 13, 3)."""
    a = kin.rot_axis                                          # (B, 26, 3)
    p = kin.rot_point
    qr = qd[:, _ROT, None]
    strict = _T.strict_anc_dof[np.ix_(_ROT, _ROT)].astype(float)   # (26, 26)
    w_pre = strict @ (a * qr)                                  # angular velocity before DOF k
    a_dot = cross(w_pre, a)                                    # axes turn with their link
    # velocity of each DOF's joint point: it is fixed in the link before the DOF
    anc_rot = _T.anc_dof[:, _ROT].astype(float)                # (13, 26)
    w_seg = anc_rot @ (a * qr)                                 # (B, 13, 3)
    # velocity of a point x fixed in segment s: v_root + sum_k anc[s,k] a_k x (x - p_k) qd_k
    def point_velocity(x, mask):
        lever = x[:, :, None, :] - p[:, None, :, :]            # (B, n, 26, 3)
        contrib = cross(np.broadcast_to(a[:, None], lever.shape), lever) * qr[:, None]
        return qd[:, None, 0:3] + np.sum(contrib * mask[None, :, :, None], axis=2)

    # joint point of DOF k sits on the origin of its segment, moved by DOFs strictly before it
    seg_k = _T.dof_segment[_ROT]
    p_dot = point_velocity(kin.origin[:, seg_k], strict)       # (B, 26, 3)
    c_dot = point_velocity(kin.com, anc_rot)                   # (B, 13, 3)
    lever = kin.com[:, :, None, :] - p[:, None, :, :]          # (B, 13, 26, 3)
    rel_v = c_dot[:, :, None, :] - p_dot[:, None, :, :]
    terms = (cross(np.broadcast_to(a_dot[:, None], lever.shape), lever)
             + cross(np.broadcast_to(a[:, None], rel_v.shape), rel_v)) * qr[:, None]
    Gv = np.sum(terms * anc_rot[None, :, :, None], axis=2)
    Gw = anc_rot @ (a_dot * qr)
    return Gv, Gw, w_seg


def tmt_terms(model: BodyModel, q, qd, contact_forces=None) -> Tuple[np.ndarray, np.ndarray]:
    """``(M_gen, h)`` with ``M_gen qdd = tau + h`` (Eq. 9) for (B, 29) states.

    ``h = J^T (M (a_g - G) + F_c) - J_w^T (w x I w)``; ``contact_forces`` (B, P, 3) act at the
    model's contact points.
    """
    qb, qdb, single = _check_pair(q, qd)
    kin = _fk(model, qb)
    Jv, Jw = segment_jacobians(model, kin)
    Ic = kin.R @ model.inertia @ np.swapaxes(kin.R, -1, -2)
    Mg = _jtmj(model, kin, Jv, Jw, Ic)
    Gv, Gw, w = _convective(kin, qdb)
    lin = model.mass[:, None] * (model.gravity - Gv)                       # (B, 13, 3)
    Iw = (Ic @ w[..., None])[..., 0]
    ang = -(Ic @ Gw[..., None])[..., 0] - cross(w, Iw)
    h = np.einsum("bsic,bsi->bc", Jv, lin) + np.einsum("bsic,bsi->bc", Jw, ang)
    if contact_forces is not None:
        F = np.asarray(contact_forces, dtype=float).reshape(qb.shape[0], model.n_contacts, 3)
        pts = kin.origin[:, model.contact_segment] + (
            kin.R[:, model.contact_segment] @ model.contact_local[:, :, None])[..., 0]
        Jc = point_jacobian(model, kin, model.contact_segment, pts)
        h = h + np.einsum("bpic,bpi->bc", Jc, F)
    return (Mg[0], h[0]) if single else (Mg, h)


def tmt_forward_dynamics(model: BodyModel, q, qd, tau=None, contact_forces=None) -> np.ndarray:
    """qdd from Eq. 9 by a dense (Cholesky) solve (reference implementation)."""
    Mg, h = tmt_terms(model, q, qd, contact_forces)
    if tau is not None:
        t = np.asarray(tau, dtype=float)
        if t.shape != h.shape:
            raise ShapeError(f"tau must have shape {h.shape}, got {t.shape}")
        h = h + t
    if Mg.ndim == 2:
        return spd_solve(Mg[None], h[None])[0]
    return spd_solve(Mg, h)
