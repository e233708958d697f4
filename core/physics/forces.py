"""Generalised forces of the model: joint springs (Eq. 7) and ground contact (Eq. 8).

Joint springs, per internal DOF j (23 of them; the root has none -- no root forces)::

    tau_j = -kappa_j (q_j - q_rest_j) - d_j qdot_j                               (Eq. 7)

Contact, per contact point c at height z_c with velocity v_c (the paper's e_y is our e_z)::

    g   = sigma(s2 (z0 - z_c))                       gate: ~1 below the floor, ~0 above it
    F_v = (-kappa_v (z_c - z0) - d_v zdot_c) g        vertical spring-damper
    F_c = F_v sigma(s1 F_v) e_z - d_h v_c,xy g        no pulling (sigma(s1 F_v)), friction damping
                                                                                  (Eq. 8)

with ``sigma(x) = 1 / (1 + exp(-x))`` and ``[s1, s2] = [30, 3e3]`` (F_v in N, heights in m).
The friction term damps the horizontal (x, y) velocity of the point; the paper's "rotational
horizontal components" of ``J_c qdot`` are covered by using several points per sole.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..errors import InvalidValueError, ShapeError
from ..skeleton import DOF_NAMES, N_INTERNAL_DOF

S1 = 30.0
S2 = 3.0e3


def sigmoid(x: np.ndarray) -> np.ndarray:
    """Logistic function, overflow-free (``0.5 (1 + tanh(x / 2))``)."""
    return 0.5 + 0.5 * np.tanh(0.5 * x)


def _per_dof(value, name: str, nonneg: bool) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(N_INTERNAL_DOF, float(a))
    if a.shape[-1:] != (N_INTERNAL_DOF,) or a.ndim > 2:
        raise ShapeError(f"{name} must have shape ({N_INTERNAL_DOF},) or (B, {N_INTERNAL_DOF}) "
                         f"over the internal DOFs, got {a.shape}")
    bad = ~np.isfinite(a) | ((a < 0) if nonneg else False)
    if np.any(bad):
        idx = np.argwhere(bad)[0]
        k = int(idx[-1])
        what = "must be finite and >= 0" if nonneg else "must be finite"
        raise InvalidValueError(f"{name}[{k}] = {a[tuple(idx)]} {what}",
                                joint=DOF_NAMES[6 + k])
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class SpringParams:
    """Torsional springs on the 23 internal DOFs (Eq. 7), one phase.

    Attributes
    ----------
    kappa : ndarray, shape (23,) or (B, 23)
        Stiffness, N m / rad (>= 0).
    q_rest : ndarray, shape (23,) or (B, 23)
        Rest angles, rad.
    damping : ndarray, shape (23,) or (B, 23)
        Damping, N m s / rad (>= 0).

    Scalars broadcast to all DOFs.  A leading batch axis gives every batch member its own set.
    """

    kappa: np.ndarray
    q_rest: np.ndarray
    damping: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "kappa", _per_dof(self.kappa, "kappa", True))
        object.__setattr__(self, "q_rest", _per_dof(self.q_rest, "q_rest", False))
        object.__setattr__(self, "damping", _per_dof(self.damping, "damping", True))

    @classmethod
    def zero(cls) -> "SpringParams":
        """No springs, no damping."""
        return cls(0.0, 0.0, 0.0)

    def torques(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Generalised spring forces (B, 29) (zeros on the root) for q, qd (B, 29)."""
        tau = np.zeros_like(q)
        tau[:, 6:] = -self.kappa * (q[:, 6:] - self.q_rest) - self.damping * qd[:, 6:]
        return tau

    def potential(self, q: np.ndarray) -> np.ndarray:
        """Elastic energy (B,) stored in the springs."""
        return 0.5 * np.sum(self.kappa * (q[:, 6:] - self.q_rest) ** 2, axis=-1)


def _scalar_or_batch(value, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim > 1:
        raise ShapeError(f"{name} must be a scalar or have shape (B,), got {a.shape}")
    if np.any(~np.isfinite(a) | (a < 0)):
        raise InvalidValueError(f"{name} must be finite and >= 0, got {value}")
    return a


@dataclass(frozen=True)
class ContactParams:
    """Ground contact parameters of Eq. 8 (per motion; scalars or one per batch member).

    Attributes
    ----------
    kappa_v : float or (B,)
        Vertical stiffness per contact point, N/m.
    d_v : float or (B,)
        Vertical damping per contact point, N s/m.
    d_h : float or (B,)
        Horizontal friction damping per contact point, N s/m.
    floor_height : float
        Ground plane height z0, m.
    s1, s2 : float
        Sigmoid sharpness (paper: 30 per N, 3e3 per m).
    """

    kappa_v: float = 5.0e4
    d_v: float = 5.0e2
    d_h: float = 5.0e2
    floor_height: float = 0.0
    s1: float = S1
    s2: float = S2

    def __post_init__(self) -> None:
        for name in ("kappa_v", "d_v", "d_h"):
            object.__setattr__(self, name, _scalar_or_batch(getattr(self, name), name))
        if not np.isfinite(self.floor_height):
            raise InvalidValueError(f"floor height must be finite, got {self.floor_height}")
        for name in ("s1", "s2"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise InvalidValueError(f"{name} must be positive, got {getattr(self, name)}")

    def forces(self, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Contact forces (B, P, 3) on points at ``pos`` moving with ``vel`` (B, P, 3)."""
        kv, dv, dh = (np.reshape(getattr(self, n), (-1, 1)) for n in ("kappa_v", "d_v", "d_h"))
        depth = self.floor_height - pos[..., 2]                 # > 0 below the floor
        gate = sigmoid(self.s2 * depth)
        fv = (kv * depth - dv * vel[..., 2]) * gate
        out = np.empty_like(pos)
        out[..., 2] = fv * sigmoid(self.s1 * fv)
        out[..., :2] = (-dh * gate)[..., None] * vel[..., :2]
        return out

    def forces_pb(self, pos: np.ndarray, vel: np.ndarray,
                  out: Optional[np.ndarray] = None) -> np.ndarray:
        """:meth:`forces` for points-first arrays (P, B, 3): the parameters (scalars or (B,))
        broadcast over the batch axis."""
        if out is None:
            out = np.empty(pos.shape)
        # transpose views (np.moveaxis costs ~10 us a call in its argument checks)
        o = out.transpose(2, 0, 1)
        self.forces_soa(pos.transpose(2, 0, 1), vel.transpose(2, 0, 1), out=o)
        return out

    def forces_soa(self, pos: np.ndarray, vel: np.ndarray,
                   out: Optional[np.ndarray] = None) -> np.ndarray:
        """:meth:`forces` for component-first arrays (3, P, B) (parameters broadcast over
        the last, batch axis)."""
        depth = self.floor_height - pos[2]                  # > 0 below the floor
        gate = sigmoid(self.s2 * depth)
        fv = self.kappa_v * depth
        fv -= self.d_v * vel[2]
        fv *= gate
        if out is None:
            out = np.empty(pos.shape)
        np.multiply(fv, sigmoid(self.s1 * fv), out=out[2])
        gate *= -self.d_h
        np.multiply(gate, vel[:2], out=out[:2])
        return out


def no_contact() -> Optional[ContactParams]:
    """Marker for simulations without ground contact (free flight)."""
    return None
