"""Inverse kinematics: canonical 3D joints (F, J, 3) -> model coordinates q (F, 29).

Bone lengths are those of the model (fixed); each frame is solved by damped Gauss-Newton
(Levenberg-Marquardt) on the joint-position residual, warm-started from the previous frame's
solution with a weak pull towards it (``smoothing``) that also settles rotations the joint
centres cannot observe (e.g. the upper-arm rotation when the elbow is straight).  The first
frame starts from the pelvis position, a pelvis orientation from the hips and the neck, and
zero internal angles.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from .. import skeleton as sk
from ..errors import InvalidValueError, ShapeError, UnknownJointError
from .dynamics import spd_solve
from .kinematics import _fk, _points, point_jacobian
from .model import BodyModel


@dataclass
class IKResult:
    """Result of :func:`inverse_kinematics`.

    Attributes
    ----------
    q : ndarray, shape (F, 29)
        Model coordinates per frame.
    residual : ndarray, shape (F, J)
        Distance between the model's joint and the target joint, m (NaN where the target is
        missing).
    joints : tuple of str
        The J target joints, in the order of ``residual``'s columns.
    iterations : ndarray, shape (F,)
        Gauss-Newton iterations used per frame.
    """

    q: np.ndarray
    residual: np.ndarray
    joints: tuple
    iterations: np.ndarray

    @property
    def rms(self) -> np.ndarray:
        """RMS residual per frame (F,), m."""
        return np.sqrt(np.nanmean(self.residual ** 2, axis=1))

    def per_joint(self) -> dict:
        """Mean residual per joint over the frames, m."""
        return {j: float(np.nanmean(self.residual[:, i])) for i, j in enumerate(self.joints)}


def euler_zxy(R: np.ndarray) -> np.ndarray:
    """Angles (rz, rx, ry) with ``R = Rz(rz) Rx(rx) Ry(ry)`` for rotation matrices (..., 3, 3)."""
    rx = np.arcsin(np.clip(R[..., 2, 1], -1.0, 1.0))
    rz = np.arctan2(-R[..., 0, 1], R[..., 1, 1])
    ry = np.arctan2(-R[..., 2, 0], R[..., 2, 2])
    return np.stack([rz, rx, ry], axis=-1)


def _root_guess(target: np.ndarray, idx: dict) -> np.ndarray:
    q = np.zeros(sk.N_DOF)
    pelvis = target[idx["pelvis"]]
    q[0:3] = pelvis
    try:
        x = target[idx["r_hip"]] - target[idx["l_hip"]]
        up = target[idx["neck"]] - pelvis
    except KeyError:
        return q
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(up))):
        return q
    x = x / np.linalg.norm(x)
    z = up - x * float(up @ x)
    z = z / np.linalg.norm(z)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    q[3:6] = euler_zxy(R)
    return q


def inverse_kinematics(model: BodyModel, positions, joints: Sequence[str] = sk.JOINTS, *,
                       q_init: Optional[np.ndarray] = None, missing: str = "error",
                       max_iter: int = 50, tol: float = 1e-6, smoothing: float = 1e-6,
                       source: Optional[str] = None) -> IKResult:
    """Model coordinates that best reproduce canonical joint positions.

    Parameters
    ----------
    model : BodyModel
    positions : ndarray (F, J, 3) or core.types.Motion3D
        Target joint positions, m, Z up (the motion's own ``joints`` are used for a Motion3D).
    joints : sequence of str
        Canonical names of the J columns.
    q_init : ndarray (29,), optional
        Start of the first frame (default: from pelvis, hips and neck).
    missing : {"error", "skip"}
        What a NaN target does: raise :class:`InvalidValueError` naming the frame and joint,
        or drop that joint's residual in that frame.
    max_iter, tol : int, float
        Gauss-Newton iterations per frame; stop when the step is below ``tol`` (rad or m).
    smoothing : float
        Weight of ``|q - q_previous_frame|^2`` relative to the squared residual (m^2).

    Returns
    -------
    IKResult
    """
    if hasattr(positions, "positions") and hasattr(positions, "joints"):
        source = source or getattr(positions, "source", None) or None
        joints = positions.joints
        positions = positions.positions
    pos = np.asarray(positions, dtype=float)
    joints = tuple(joints)
    if pos.ndim != 3 or pos.shape[2] != 3 or pos.shape[1] != len(joints):
        raise ShapeError(f"positions must have shape (F, {len(joints)}, 3), got {pos.shape}",
                         path=source)
    if missing not in ("error", "skip"):
        raise InvalidValueError(f"missing must be 'error' or 'skip', got {missing!r}")
    for j in joints:
        if j not in sk.JOINT_INDEX:
            raise UnknownJointError("not a canonical joint", path=source, joint=j)
    for need in ("pelvis", "l_hip", "r_hip"):
        if need not in joints:
            raise UnknownJointError("inverse kinematics needs this joint", path=source,
                                    joint=need)
    bad = ~np.isfinite(pos).all(axis=2)
    if missing == "error" and bad.any():
        f, j = np.argwhere(bad)[0]
        raise InvalidValueError("target joint is NaN/inf (use missing='skip' to ignore it)",
                                path=source, frame=int(f), joint=joints[j])
    idx = {j: i for i, j in enumerate(joints)}
    site = np.array([sk.JOINT_INDEX[j] for j in joints])
    seg, loc = model.site_segment[site], model.site_local[site]
    F, J = pos.shape[:2]
    q_out = np.zeros((F, sk.N_DOF))
    resid = np.full((F, J), np.nan)
    iters = np.zeros(F, int)
    q = (np.asarray(q_init, dtype=float).copy() if q_init is not None
         else _root_guess(pos[0], idx))
    if q.shape != (sk.N_DOF,):
        raise ShapeError(f"q_init must have shape ({sk.N_DOF},), got {q.shape}")
    eye = np.eye(sk.N_DOF)

    def cost_and_parts(qq, target, valid, q_prev):
        kin = _fk(model, qq[None])
        x = _points(kin, seg, loc)[0]
        r = np.where(valid[:, None], x - target, 0.0)
        return float(np.sum(r * r) + smoothing * np.sum((qq - q_prev) ** 2)), kin, x, r

    for f in range(F):
        target = np.where(bad[f][:, None], 0.0, pos[f])
        valid = ~bad[f]
        if valid.sum() < 3:
            raise InvalidValueError(f"only {int(valid.sum())} valid joints; need 3 or more",
                                    path=source, frame=f)
        ip = idx["pelvis"]
        if f > 0 and valid[ip] and not bad[f - 1, ip]:
            # predict: carry the root translation along with the target pelvis
            q[0:3] += pos[f, ip] - pos[f - 1, ip]
        q_prev = q.copy()
        lam = 1e-3
        cost, kin, x, r = cost_and_parts(q, target, valid, q_prev)
        it = 0
        for it in range(1, max_iter + 1):
            Jp = point_jacobian(model, kin, seg, x[None])[0]             # (J, 3, 29)
            Jp = Jp * valid[:, None, None]
            Jm = Jp.reshape(-1, sk.N_DOF)
            H = Jm.T @ Jm + smoothing * eye
            g = Jm.T @ r.reshape(-1) + smoothing * (q - q_prev)
            step = None
            for _ in range(12):
                A = H + lam * (np.diag(np.diag(H)) + 1e-9 * eye)
                dq = -spd_solve(A[None], g[None])[0]
                c_new, kin_n, x_n, r_n = cost_and_parts(q + dq, target, valid, q_prev)
                if c_new <= cost:
                    step = dq
                    lam = max(lam / 3.0, 1e-9)
                    break
                lam *= 4.0
            if step is None:
                break
            q = q + step
            improvement = cost - c_new
            cost, kin, x, r = c_new, kin_n, x_n, r_n
            if np.max(np.abs(step)) < tol or improvement < 1e-8 * max(cost, 1e-12):
                break
        q_out[f] = q
        iters[f] = it
        d = np.linalg.norm(x - pos[f], axis=1)
        resid[f] = np.where(valid, d, np.nan)
    return IKResult(q=q_out, residual=resid, joints=joints, iterations=iters)
