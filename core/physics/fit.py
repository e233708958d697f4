"""Forward-dynamics fitting of the physical parameters Theta to a target motion (Sec. 4, Eq. 10).

Theta = [q0, qdot0, kappa, q_rest, d] with one spring set (kappa, q_rest, d over the 23 internal
DOFs, Eq. 7) per motion phase, plus the per-motion contact parameters (kappa_v, d_v, d_h) of
Eq. 8.  The fit minimises Eq. 10 exactly::

    E(Theta) = w0/T sum_t |[q, qd]_mod,t - [q, qd]_targ,t|^2          (state distance, SI units)
             + w1/T sum_t (tau_t . tau_t + taudot_t . taudot_t)          (effort + jerk, Eq. 7)
             + w2/T sum_t sum_c g_c,t |v_c,t^xy|^2                       (foot sliding)

over the T frames of the clip (the state distance ``|.|^2`` is the identity metric on [q, qd] with
``tracking="state"``; the default ``tracking="joints"`` measures it in the joint-position metric
of :func:`tracking_metric`, see below), with ``[q, qd]_mod = D(Theta, t)`` the Dormand-Prince simulation
of the model from ``(q0, qdot0)``, ``tau_t`` the spring torques of the active phase, ``taudot``
their time derivative by central differences over the frames, ``v_c^xy = (J_c qdot)_xy`` the
horizontal velocity of contact point c and ``g_c = sigma(s2 (z0 - z_c))`` the contact gate of
Eq. 8 (the paper sums "the velocity of the feet contact points on the ground"; the gate is the
model's own on-the-ground indicator).  Paper weights (w0, w1, w2): (1, 1e-2, 1e-2) walking,
(1, 5e-4, 1e-2) lifting.

The state distance.  The paper sums ``|[q, qd]_mod - [q, qd]_targ|^2`` without saying how
radians, metres, rad/s and m/s are weighed against each other.  Taken literally (identity
metric), on real CMU gait cycles about 95 % of it is the internal joints' *velocity* error;
the root position hardly counts (0.3 m of drift costs less than 0.1), and a fit lowers the
objective while the body drifts and falls (07_01: 14.8 cm mean joint error after the SQP,
02_01: 43.3 cm).  ``tracking="joints"`` keeps Eq. 10's form (a quadratic form in the state
error) with the metric of the joint positions: ``A_t = J_t / sigma`` (J_t the Jacobian of the
21 canonical joints at the target state of frame t, sigma = 3 cm; velocities times
tau_v = 0.1 s; a small ridge), so the tracking term is, to first order, the summed squared
joint-position and joint-velocity error.  With 2-3 SQP iterations per phase (150-250 s per
cycle) 02_01 is then tracked to 3.7 cm (2 per phase) and 07_01 to 2.9 cm (3 per phase, one per
growing horizon), against 20.8 / 19.5 cm for the inverse-dynamics initialisation.

How it is made tractable (everything here is training-time code; scipy is imported lazily)
------------------------------------------------------------------------------------------
1. **Target**: IK of the motion (or the given q), root angles unwrapped, optionally low-passed
   (4th-order zero-lag Butterworth, ``cutoff_hz``), ``qd`` and ``qdd`` by central differences;
   floor at a low quantile of the lowest contact point (:func:`estimate_floor`).
2. **Linear initialisation from inverse dynamics**: RNEA of the target gives the generalised
   forces; the 6 root components must come from the ground, so per frame the contact-point
   forces are the bounded least-squares solution of ``J_c,root^T F = tau_root`` over the points
   near the floor (``F_z >= 0``, small ridge); the internal torques are then
   ``tau_int = ID - J_c^T F``.  ``tau_int = -kappa q + (kappa q_rest) - d qd`` is linear in
   (kappa, kappa q_rest, d) per DOF and phase: a 3-unknown bounded least squares
   (kappa, d >= 0, ``scipy.optimize.lsq_linear``, :func:`springs_from_torques`).  On a motion
   produced by the model itself this recovers the springs exactly (test).
3. **Bounds**: kappa, d, d_v, d_h >= 0, kappa_v >= :data:`KAPPA_V_MIN`, and upper bounds per
   DOF relative to its inertia (:func:`spring_caps`) that keep the explicit DP5 affordable.
4. **Sequential phase-by-phase single shooting, no state resets** ("shorten horizons"): phase 0
   fits (q0, qdot0, springs_0); phase k > 0 fits springs_k starting from the *simulated* end
   state of phase k - 1, so the concatenated motion is one continuous simulation (as the paper
   requires).  Each stage grows its horizon (0.1 s, doubling, ``grow_iterations`` per step) and
   also tracks ``lookahead_s`` of the next phase (next springs fixed), so that it does not end
   in a state the next phase cannot recover from; the jerk across the boundary into the stage
   is in its objective.  The per-motion contact parameters are then fitted on the full
   horizon (``polish="contact"``; ``"all"`` polishes all of Theta).
5. **SQP**: default ``method="gauss-newton"``: bound-constrained Gauss-Newton with
   Levenberg-Marquardt damping (each QP subproblem solved by ``scipy.optimize.lsq_linear``, three
   damping values tried in one batched simulation); ``"trust-constr"`` (scipy's trust-region
   SQP / interior point, Gauss-Newton Hessian ``2 J^T J``) and ``"slsqp"`` (scipy's SLSQP, BFGS
   Hessian) are available and measured to need several times more simulations here.
6. **Finite-difference Jacobians as one batched simulation**: the base point and one
   perturbation per parameter are the members of one batch; the members share the integrator's
   steps, so the differences see one common discretisation.  Diverging members are frozen, not
   fatal (:func:`core.physics.fit_sim.simulate_batch`), and penalised (:data:`DEAD_PENALTY`).
7. **Several starts** (``n_starts``): the ID initialisation, then seeded log-normal perturbations
   of it; the best final objective wins.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from .. import skeleton as sk
from ..errors import CancelledError, InvalidValueError, ShapeError, SolverError
from ..types import Motion3D
from .dynamics import Workspace, inverse_dynamics
from .fit_sim import simulate_batch
from .forces import ContactParams, SpringParams, sigmoid
from .ik import inverse_kinematics
from .kinematics import contact_positions, forward_kinematics, point_jacobian
from .model import BodyModel
from .phases import CATEGORIES, PhaseTable, check_phase_table, phase_table
from .simulate import BODY_MIN_STEP, SimulationResult, simulate

NDOF = sk.N_DOF
NINT = sk.N_INTERNAL_DOF

#: Optimisers of :func:`fit_motion`.
METHODS = ("gauss-newton", "trust-constr", "slsqp")
#: Eq. 10 weights (w0, w1, w2) per motion category (paper, Sec. 4).
PAPER_WEIGHTS: Dict[str, Tuple[float, float, float]] = {
    "walking": (1.0, 1e-2, 1e-2),
    "lifting": (1.0, 5e-4, 1e-2),
}
#: Upper bounds of the fitted parameters (keep the dynamics non-stiff for the explicit DP5).
UPPER = {"kappa": 3000.0, "damping": 100.0, "kappa_v": 3.0e5, "d_v": 5.0e3, "d_h": 2.0e4}
#: Per-DOF caps relative to the DOF's inertia (see :func:`spring_caps`), 1/s^2 and 1/s.
KAPPA_PER_INERTIA = 2.0e5
DAMPING_PER_INERTIA = 1.0e3
#: Lower bound of the contact stiffness (a softer floor lets the body sink through it).
KAPPA_V_MIN = 5.0e3
#: Objective added for a simulation that diverged (scaled by 0.5 + the lost horizon fraction).
DEAD_PENALTY = 1.0e6
#: State distances of Eq. 10's first term (``tracking`` of :func:`fit_motion`).
TRACKING = ("state", "joints")
#: Initial contact parameters (per contact point): kappa_v N/m, d_v N s/m, d_h N s/m.
CONTACT_INIT = (5.0e4, 5.0e2, 2.0e3)


# --------------------------------------------------------------------------------------------
# Theta
# --------------------------------------------------------------------------------------------

def theta_size(n_phases: int) -> int:
    """Length of the Theta vector: 29 + 29 + 3 * 23 * n_phases + 3."""
    return 2 * NDOF + 3 * NINT * int(n_phases) + 3


def _layout(n_phases: int) -> Dict[str, object]:
    base = 2 * NDOF
    ph = [(slice(base + 3 * NINT * p, base + 3 * NINT * p + NINT),
           slice(base + 3 * NINT * p + NINT, base + 3 * NINT * p + 2 * NINT),
           slice(base + 3 * NINT * p + 2 * NINT, base + 3 * NINT * (p + 1)))
          for p in range(n_phases)]
    n = theta_size(n_phases)
    return {"q0": slice(0, NDOF), "qd0": slice(NDOF, 2 * NDOF), "phases": ph,
            "contact": slice(n - 3, n), "n": n}


@dataclass(frozen=True)
class Theta:
    """The fitted physical parameters of one motion (Sec. 4).

    Attributes
    ----------
    q0, qd0 : ndarray (29,)
        Initial state.
    kappa, q_rest, damping : ndarray (n_phases, 23)
        Spring stiffness (N m/rad, >= 0), rest angle (rad), damping (N m s/rad, >= 0) per phase
        and internal DOF (:data:`core.skeleton.DOF_NAMES` [6:]).
    kappa_v, d_v, d_h : float
        Contact stiffness (N/m), vertical and horizontal damping (N s/m) per contact point
        (>= 0).
    category : {"walking", "lifting"}
    """

    q0: np.ndarray
    qd0: np.ndarray
    kappa: np.ndarray
    q_rest: np.ndarray
    damping: np.ndarray
    kappa_v: float
    d_v: float
    d_h: float
    category: str = "walking"

    def __post_init__(self) -> None:
        if self.category not in CATEGORIES:
            raise InvalidValueError(f"Theta category must be one of {CATEGORIES}, "
                                    f"got {self.category!r}")
        for name in ("q0", "qd0"):
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != (NDOF,):
                raise ShapeError(f"Theta.{name} must have shape ({NDOF},), got {a.shape}")
            if not np.isfinite(a).all():
                k = int(np.argmax(~np.isfinite(a)))
                raise InvalidValueError(f"Theta.{name}[{k}] is NaN/inf", joint=sk.DOF_NAMES[k])
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        shape = None
        for name in ("kappa", "q_rest", "damping"):
            a = np.array(getattr(self, name), dtype=float)
            if a.ndim == 1:
                a = a[None]
            if a.ndim != 2 or a.shape[1] != NINT:
                raise ShapeError(f"Theta.{name} must have shape (n_phases, {NINT}), "
                                 f"got {np.shape(getattr(self, name))}")
            if shape is not None and a.shape != shape:
                raise ShapeError(f"Theta.{name} has shape {a.shape}, kappa has {shape}")
            shape = a.shape
            bad = ~np.isfinite(a)
            if name != "q_rest":
                bad |= a < 0
            if bad.any():
                p, k = (int(i) for i in np.argwhere(bad)[0])
                what = "must be finite" + ("" if name == "q_rest" else " and >= 0")
                raise InvalidValueError(f"Theta.{name}[phase {p}] = {a[p, k]:.6g} {what}",
                                        joint=sk.DOF_NAMES[6 + k])
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        for name in ("kappa_v", "d_v", "d_h"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0):
                raise InvalidValueError(f"Theta.{name} = {v} must be finite and >= 0")
            object.__setattr__(self, name, v)

    @property
    def n_phases(self) -> int:
        return int(self.kappa.shape[0])

    @property
    def size(self) -> int:
        return theta_size(self.n_phases)

    def to_vector(self) -> np.ndarray:
        """Flat vector: q0, qd0, per phase (kappa, q_rest, damping), kappa_v, d_v, d_h."""
        parts = [self.q0, self.qd0]
        for p in range(self.n_phases):
            parts += [self.kappa[p], self.q_rest[p], self.damping[p]]
        parts.append(np.array([self.kappa_v, self.d_v, self.d_h]))
        return np.concatenate(parts)

    @classmethod
    def from_vector(cls, vector, n_phases: int, category: str = "walking") -> "Theta":
        """Inverse of :meth:`to_vector`; a vector of the wrong size raises :class:`ShapeError`."""
        v = np.asarray(vector, dtype=float)
        n = theta_size(n_phases)
        if v.ndim != 1 or v.size != n:
            raise ShapeError(f"Theta vector for {n_phases} phase(s) must have shape ({n},), "
                             f"got {v.shape}")
        L = _layout(n_phases)
        ph = L["phases"]
        return cls(q0=v[L["q0"]], qd0=v[L["qd0"]],
                   kappa=np.array([v[a] for a, _, _ in ph]),
                   q_rest=np.array([v[b] for _, b, _ in ph]),
                   damping=np.array([v[c] for _, _, c in ph]),
                   kappa_v=v[-3], d_v=v[-2], d_h=v[-1], category=category)

    def springs(self) -> List[SpringParams]:
        """One :class:`SpringParams` per phase."""
        return [SpringParams(self.kappa[p], self.q_rest[p], self.damping[p])
                for p in range(self.n_phases)]

    def contact(self, floor_height: float = 0.0) -> ContactParams:
        return ContactParams(self.kappa_v, self.d_v, self.d_h, floor_height)

    def to_dict(self) -> dict:
        """JSON-ready dictionary (lists of floats)."""
        return {"category": self.category, "n_phases": self.n_phases,
                "q0": self.q0.tolist(), "qd0": self.qd0.tolist(),
                "kappa": self.kappa.tolist(), "q_rest": self.q_rest.tolist(),
                "damping": self.damping.tolist(), "kappa_v": self.kappa_v, "d_v": self.d_v,
                "d_h": self.d_h}


def check_theta(theta: Theta, category: str, n_phases: int) -> Theta:
    """Raise :class:`InvalidValueError` when ``theta`` is of another category or phase count."""
    if not isinstance(theta, Theta):
        raise InvalidValueError(f"expected a Theta, got {type(theta).__name__}")
    if theta.category != category:
        raise InvalidValueError(f"Theta is for {theta.category!r} motions, this is a "
                                f"{category!r} motion")
    if theta.n_phases != n_phases:
        raise InvalidValueError(f"Theta has {theta.n_phases} phase(s), the phase table has "
                                f"{n_phases}")
    return theta


# --------------------------------------------------------------------------------------------
# Eq. 10
# --------------------------------------------------------------------------------------------

def _weights(category: str, weights) -> Tuple[float, float, float]:
    if category not in CATEGORIES:
        raise InvalidValueError(f"category must be one of {CATEGORIES}, got {category!r}")
    w = PAPER_WEIGHTS[category] if weights is None else tuple(float(x) for x in weights)
    if len(w) != 3 or not all(np.isfinite(x) and x >= 0 for x in w):
        raise InvalidValueError(f"weights must be three finite values >= 0, got {weights}")
    return w  # type: ignore[return-value]


def tracking_metric(model: BodyModel, q_targ: np.ndarray, sigma: float = 0.03,
                    tau_v: float = 0.1, ridge: float = 0.05) -> Tuple[np.ndarray, np.ndarray]:
    """The ``tracking="joints"`` state distance of Eq. 10: per-frame matrices (A_q, A_qd), each
    (T, 63 + 29, 29), so that ``|A_q,t dq|^2 + |A_qd,t dqd|^2`` is the state error measured where
    it shows.

    ``A_q,t = [J_t / sigma; (ridge / sigma) 1]`` with ``J_t`` (63 x 29) the Jacobian of the 21
    canonical joint positions at the target state of frame t: to first order ``|J_t dq|^2`` is
    the summed squared joint-position error (m^2) that the coordinate error ``dq`` causes, and
    ``|J_t dqd|^2`` the joint-velocity error ((m/s)^2).  ``sigma`` (m) is the error unit
    (a 3 cm error of every joint costs 21), ``tau_v`` (s) the time scale that turns velocity
    errors into position errors, and the small ridge (``ridge`` m per rad) keeps DOFs that a
    pose cannot show (upper-arm rotation with a straight elbow) from drifting freely.  The
    paper's "squared distance between states" with the identity metric (``tracking="state"``)
    instead sums radians, metres, rad/s and m/s unweighted; on real gait cycles ~95 % of it is
    then the internal joints' velocity error and the fit lets the body drift (see
    docs/physics.md).
    """
    from .kinematics import joint_positions
    q_t = np.asarray(q_targ, dtype=float)
    kin = forward_kinematics(model, q_t)
    pos = joint_positions(model, q_t)
    J = point_jacobian(model, kin, np.asarray(model.site_segment), pos)   # (T, 21, 3, 29)
    T = q_t.shape[0]
    A = np.concatenate([J.reshape(T, -1, NDOF) / float(sigma),
                        np.broadcast_to(np.eye(NDOF) * (float(ridge) / float(sigma)),
                                        (T, NDOF, NDOF))], axis=1)
    return A, A * float(tau_v)


def _track(A: Optional[np.ndarray], d: np.ndarray) -> np.ndarray:
    """``A_t d_t`` over (T, [B,] 29) errors (identity metric when ``A`` is None)."""
    if A is None:
        return d
    return np.einsum("trj,t...j->t...r", A, d)


def eq10_residuals(q_mod, qd_mod, q_targ, qd_targ, tau, fps: float, contact_vel_xy,
                   contact_gate, weights: Sequence[float], n_total: Optional[int] = None,
                   metric: Optional[Tuple[np.ndarray, np.ndarray]] = None) -> np.ndarray:
    """Residual vector whose squared norm is Eq. 10, per frame: (T, [B,] 58 + 46 + 2 P).

    Parameters
    ----------
    q_mod, qd_mod : (T, [B,] 29)   simulated states
    q_targ, qd_targ : (T, 29)      target states
    tau : (T, [B,] 23)             spring torques (Eq. 7), N m
    fps : float                    frame rate (taudot by central differences, ``np.gradient``)
    contact_vel_xy : (T, [B,] P, 2)  horizontal contact-point velocities, m/s
    contact_gate : (T, [B,] P)     contact gates g in [0, 1]
    weights : (w0, w1, w2)
    n_total : int, optional        the T of Eq. 10 when these frames are part of a longer clip
    metric : (A_q, A_qd), optional  state-distance matrices of these frames
                                   (:func:`tracking_metric`; None: identity)
    """
    T = q_mod.shape[0]
    n = T if n_total is None else int(n_total)
    w0, w1, w2 = weights
    extra = q_mod.ndim - 2
    qt = np.asarray(q_targ).reshape((T,) + (1,) * extra + (NDOF,))
    qdt = np.asarray(qd_targ).reshape((T,) + (1,) * extra + (NDOF,))
    taud = np.gradient(tau, 1.0 / fps, axis=0) if T > 1 else np.zeros_like(tau)
    slide = np.sqrt(np.clip(contact_gate, 0, None))[..., None] * contact_vel_xy
    Aq, Aqd = (None, None) if metric is None else metric
    return np.concatenate([
        np.sqrt(w0 / n) * _track(Aq, q_mod - qt), np.sqrt(w0 / n) * _track(Aqd, qd_mod - qdt),
        np.sqrt(w1 / n) * tau, np.sqrt(w1 / n) * taud,
        np.sqrt(w2 / n) * slide.reshape(slide.shape[:-2] + (-1,))], axis=-1)


def eq10_terms(q_mod, qd_mod, q_targ, qd_targ, tau, fps: float, contact_vel_xy, contact_gate,
               weights: Sequence[float],
               metric: Optional[Tuple[np.ndarray, np.ndarray]] = None) -> Dict[str, float]:
    """The three weighted terms of Eq. 10 and their sum (single trajectory, (T, ...) arrays)."""
    T = q_mod.shape[0]
    w0, w1, w2 = weights
    Aq, Aqd = (None, None) if metric is None else metric
    dq = np.concatenate([_track(Aq, q_mod - q_targ), _track(Aqd, qd_mod - qd_targ)], axis=-1)
    taud = np.gradient(tau, 1.0 / fps, axis=0) if T > 1 else np.zeros_like(tau)
    track = w0 / T * float(np.sum(dq * dq))
    effort = w1 / T * float(np.sum(tau * tau) + np.sum(taud * taud))
    slide = w2 / T * float(np.sum(contact_gate * np.sum(contact_vel_xy ** 2, axis=-1)))
    return {"tracking": track, "effort": effort, "sliding": slide,
            "total": track + effort + slide}


def contact_kinematics(model: BodyModel, q: np.ndarray, qd: np.ndarray, floor_height: float,
                       s2: float = 3.0e3) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contact-point heights, horizontal velocities and gates for states (..., 29).

    Returns ``z`` (..., P), ``v_xy`` (..., P, 2), ``gate`` (..., P) with
    ``gate = sigma(s2 (z0 - z))`` (Eq. 8).
    """
    lead = q.shape[:-1]
    ws = Workspace(model).update(q.reshape(-1, NDOF), qd.reshape(-1, NDOF), checked=False)
    pos = ws.contact_positions()
    vel = ws.point_velocities(model.contact_segment, pos)
    P = model.n_contacts
    z = pos[..., 2].reshape(lead + (P,))
    return (z, vel[..., :2].reshape(lead + (P, 2)),
            sigmoid(s2 * (floor_height - z)))


def spring_torques(theta_kappa, theta_rest, theta_damp, labels, q, qd) -> np.ndarray:
    """Eq. 7 torques (T, [B,] 23) for per-phase parameters (n_phases, [B,] 23) -- or (B,
    n_phases, 23) with a batch -- and frame labels (T,)."""
    if q.ndim == 3:                      # batched: parameters (B, n_phases, 23)
        kk, rr, dd = (np.swapaxes(np.asarray(a), 0, 1)[labels]
                      for a in (theta_kappa, theta_rest, theta_damp))
    else:
        kk, rr, dd = (np.asarray(a)[labels] for a in (theta_kappa, theta_rest, theta_damp))
    return -kk * (q[..., 6:] - rr) - dd * qd[..., 6:]


# --------------------------------------------------------------------------------------------
# target preparation and the ID initialisation
# --------------------------------------------------------------------------------------------

def _lowpass(x: np.ndarray, fps: float, cutoff_hz: Optional[float]) -> np.ndarray:
    if cutoff_hz is None or x.shape[0] < 8:
        return x
    from scipy.signal import butter, filtfilt
    wn = min(0.99, cutoff_hz / (0.5 * fps))
    b, a = butter(4, wn)
    return filtfilt(b, a, x, axis=0, padlen=min(3 * max(len(a), len(b)), x.shape[0] - 1))


def prepare_target(model: BodyModel, target, fps: Optional[float] = None, *,
                   cutoff_hz: Optional[float] = 6.0, target_qd: Optional[np.ndarray] = None
                   ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, float, Optional[np.ndarray]]:
    """Target states for fitting.

    Returns ``q`` (F, 29) (IK of a Motion3D with root angles unwrapped, low-passed), ``qd``,
    ``qdd`` (central differences; ``target_qd`` replaces ``qd`` when given), ``fps`` and the IK
    residual per frame and joint (None for a given q).
    """
    resid = None
    if isinstance(target, Motion3D):
        fps = target.fps if fps is None else float(fps)
        ik = inverse_kinematics(model, target, missing="skip")
        q = ik.q
        resid = ik.residual
    else:
        q = np.asarray(target, dtype=float)
        if q.ndim != 2 or q.shape[1] != NDOF:
            raise ShapeError(f"target_q must have shape (F, {NDOF}), got {q.shape}")
        if fps is None:
            raise InvalidValueError("fps is needed with a target_q array")
    if not (np.isfinite(fps) and fps > 0):
        raise InvalidValueError(f"fps must be positive, got {fps}")
    if not np.isfinite(q).all():
        f, k = (int(i) for i in np.argwhere(~np.isfinite(q))[0])
        raise InvalidValueError("target q is NaN/inf", frame=f, joint=sk.DOF_NAMES[k])
    if q.shape[0] < 3:
        raise InvalidValueError(f"target has {q.shape[0]} frame(s); fitting needs at least 3")
    q = q.copy()
    q[:, 3:] = np.unwrap(q[:, 3:], axis=0)
    q = _lowpass(q, fps, cutoff_hz)
    dt = 1.0 / fps
    if target_qd is not None:
        qd = np.asarray(target_qd, dtype=float)
        if qd.shape != q.shape:
            raise ShapeError(f"target_qd must have shape {q.shape}, got {qd.shape}")
    else:
        qd = np.gradient(q, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    return q, qd, qdd, float(fps), resid


def estimate_floor(model: BodyModel, q: np.ndarray, fps: float, quantile: float = 0.05
                   ) -> float:
    """Floor height for fitting a target: a low ``quantile`` of the height of the lowest contact
    point per frame.

    The model's sole (a rigid foot with one ankle DOF and contact points at the heel and ball
    joints) cannot reproduce the recorded feet exactly, so the lowest point of a stance foot
    wanders by 1-2 cm over the stance.  A floor at the median would put the target's feet
    centimetres *into* the ground at heel strike and push-off (impulsive contact and friction
    forces at the first frame); a low quantile puts the ground under (almost) every target
    frame, at the price of the simulated body standing up to ~1-2 cm lower than the target.
    """
    del fps
    kin_q = np.asarray(q, dtype=float)
    z = contact_positions(model, kin_q)[..., 2]
    return float(np.quantile(z.min(axis=1), quantile))


def inverse_dynamics_torques(model: BodyModel, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                             floor_height: float = 0.0, *, contact_height: float = 0.03,
                             contact_speed: float = 1.0, ridge: float = 1e-3
                             ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Internal joint torques of a target motion with the ground forces it needs.

    Per frame, the 6 root generalised forces of RNEA (which no actuator of the model provides)
    are assigned to the contact points within ``contact_height`` of the floor and slower than
    ``contact_speed`` (bounded least squares, ``F_z >= 0``, ridge ``ridge |F|^2``).

    Returns
    -------
    tau_internal : (F, 23)   ID torques minus the contact points' share, N m
    forces : (F, P, 3)       estimated contact-point forces, N
    root_residual : (F, 6)   root generalised forces the contact could not supply
    """
    from scipy.optimize import lsq_linear
    tau = inverse_dynamics(model, q, qd, qdd)
    kin = forward_kinematics(model, q)
    pos = contact_positions(model, q)
    Jc = point_jacobian(model, kin, model.contact_segment, pos)        # (F, P, 3, 29)
    vel = np.einsum("fpij,fj->fpi", Jc, qd)
    F, P = q.shape[0], model.n_contacts
    forces = np.zeros((F, P, 3))
    for f in range(F):
        act = ((pos[f, :, 2] - floor_height) < contact_height) & (
            np.linalg.norm(vel[f, :, :2], axis=1) < contact_speed)
        if not act.any():
            continue
        na = int(act.sum())
        A = Jc[f, act].reshape(-1, NDOF)[:, :6].T
        AA = np.vstack([A, np.sqrt(ridge) * np.eye(3 * na)])
        b = np.concatenate([tau[f, :6], np.zeros(3 * na)])
        lb = np.full(3 * na, -np.inf)
        lb[2::3] = 0.0
        res = lsq_linear(AA, b, bounds=(lb, np.full(3 * na, np.inf)), method="bvls")
        forces[f, act] = res.x.reshape(na, 3)
    gen = np.einsum("fpij,fpi->fj", Jc, forces)
    return (tau - gen)[:, 6:], forces, (tau - gen)[:, :6]


def springs_from_torques(q: np.ndarray, qd: np.ndarray, tau: np.ndarray, table: PhaseTable,
                         *, ridge_angle: float = 2e-3, ridge_velocity: float = 2e-2,
                         max_rest_offset: float = 1.0,
                         caps: Optional[Tuple[np.ndarray, np.ndarray]] = None
                         ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares spring parameters per phase from torques (the ID initialisation).

    Per phase p and internal DOF j, ``tau_j = -kappa q_j + b - d qd_j`` is linear in
    ``(kappa, b = kappa q_rest, d)``; it is solved with ``kappa, d >= 0`` (bounded least
    squares).  ``q_rest = b / kappa`` (the phase's mean angle when kappa = 0).

    A joint that hardly moves in a phase leaves kappa undetermined (any stiffness with the
    matching rest angle explains a constant torque) and the bare least squares then picks the
    upper bound, a needlessly stiff ODE.  A ridge ``n (ridge_angle kappa)^2 + n (ridge_velocity
    d)^2`` (n frames) shrinks kappa and d where the angle varies by less than about
    ``ridge_angle`` rad (the velocity by less than ``ridge_velocity`` rad/s) and changes them by
    a relative ``(ridge_angle / std q)^2`` otherwise (1e-4 for 0.2 rad); zero ridges give the
    exact least squares.  The torque at the phase's mean angle, ``c = kappa (q_rest - mean)``,
    is kept by raising kappa to at least ``|c| / max_rest_offset`` (rest angles within
    ``max_rest_offset`` rad of the mean).  ``caps`` = (kappa_max, d_max) per DOF (default
    :data:`UPPER`; :func:`fit_motion` uses :func:`spring_caps`).

    Parameters
    ----------
    q, qd : (F, 29) or (F, 23)   states (only the internal DOFs are used)
    tau : (F, 23)                torques, N m
    table : PhaseTable

    Returns
    -------
    kappa, q_rest, damping : (n_phases, 23)
    """
    from scipy.optimize import lsq_linear
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    if q.shape[1] == NDOF:
        q, qd = q[:, 6:], qd[:, 6:]
    tau = np.asarray(tau, dtype=float)
    if tau.shape != q.shape or q.shape[1] != NINT:
        raise ShapeError(f"q, qd and tau must have shape (F, {NINT}) over the internal DOFs, "
                         f"got {q.shape}, {tau.shape}")
    table = check_phase_table(table, q.shape[0])
    P = table.n_phases
    kappa, rest, damp = (np.zeros((P, NINT)) for _ in range(3))
    kmax, dmax = (np.broadcast_to(c, (NINT,)) for c in
                  (caps if caps is not None else (UPPER["kappa"], UPPER["damping"])))
    lo = np.array([0.0, -np.inf, 0.0])
    for p, sl in enumerate(table.slices()):
        for j in range(NINT):
            hi = np.array([kmax[j], np.inf, dmax[j]])
            qj, qdj, tj = q[sl, j], qd[sl, j], tau[sl, j]
            # centre and scale the columns for conditioning (exact reparametrisation)
            mq, sq = qj.mean(), max(qj.std(), 1e-6)
            sd = max(np.abs(qdj).max(), 1e-6)
            A = np.column_stack([-(qj - mq) / sq, np.ones_like(qj), -qdj / sd])
            n = len(qj)
            A = np.vstack([A, [np.sqrt(n) * ridge_angle / sq, 0, 0],
                           [0, 0, np.sqrt(n) * ridge_velocity / sd]])
            # x = [kappa sq, b - kappa mq, d sd]
            res = lsq_linear(A, np.concatenate([tj, [0.0, 0.0]]),
                             bounds=(lo * [sq, 1, sd], hi * [sq, 1, sd]), method="bvls",
                             tol=1e-12)
            # bvls may return -1e-16 for a bound of 0: clamp to the feasible box
            k, c, d = max(res.x[0] / sq, 0.0), res.x[1], max(res.x[2] / sd, 0.0)
            # the torque at the mean angle, c, needs kappa (q_rest - mean) = c: keep the rest
            # angle within max_rest_offset of the mean (a weak spring far from its rest angle)
            k = min(max(k, abs(c) / max_rest_offset), kmax[j])
            kappa[p, j], damp[p, j] = k, d
            rest[p, j] = mq + c / k if k > 0 else mq
    return kappa, rest, damp


# --------------------------------------------------------------------------------------------
# the fitting problem
# --------------------------------------------------------------------------------------------

@dataclass
class FitResult:
    """Result of :func:`fit_motion`.

    Attributes
    ----------
    theta : Theta
    phases : PhaseTable
    simulation : SimulationResult
        The simulated motion of ``theta`` over the clip (``t = frame / fps``).
    target_q, target_qd : ndarray (F, 29)
    objective : float
        Eq. 10 at ``theta``; ``terms`` has its tracking / effort / sliding parts.
    initial_objective : float
        Eq. 10 at the ID initialisation (first start).
    tracking_rms : dict
        RMS of ``q_mod - q_targ`` per DOF over the clip (rad; m for root tx, ty, tz).
    joint_error : dict
        Mean distance between simulated and target canonical joints per joint, m.
    mean_joint_error : float
        Mean over joints and frames, m.
    effort, jerk : float
        Mean over frames of ``tau . tau`` (N^2 m^2) and ``taudot . taudot`` (N^2 m^2 / s^2).
    foot_sliding : float
        Contact-gate-weighted mean horizontal speed of the contact points, m/s.
    n_simulations : int
        Simulated trajectories (members of all batches).
    n_batches : int
        Batched integrator runs.
    wall_time : float
        s.
    floor_height : float
    weights : tuple
    category : str
    history : list of dict
        One row per stage: start, stage, objective before and after, simulations.
    start_objectives : list of float
    ik_residual : dict or None
        Mean IK residual per target joint, m (when the target was a Motion3D).
    tracking : str
        The state distance of the fit (``fit_motion(tracking=...)``); ``objective`` and
        ``terms`` use it.
    diverged : bool
        True when :func:`core.physics.simulate` rejected the final Theta (the simulation is then
        the frozen-member batch simulation).
    message : str
    """

    theta: Theta
    phases: PhaseTable
    simulation: SimulationResult
    target_q: np.ndarray
    target_qd: np.ndarray
    objective: float
    terms: Dict[str, float]
    initial_objective: float
    tracking_rms: Dict[str, float]
    joint_error: Dict[str, float]
    mean_joint_error: float
    effort: float
    jerk: float
    foot_sliding: float
    n_simulations: int
    n_batches: int
    wall_time: float
    floor_height: float
    weights: Tuple[float, float, float]
    category: str
    history: List[dict] = field(default_factory=list)
    start_objectives: List[float] = field(default_factory=list)
    diverged: bool = False
    message: str = ""
    ik_residual: Optional[Dict[str, float]] = None
    tracking: str = "joints"

    def summary(self) -> dict:
        """JSON-ready numbers (no arrays)."""
        return {"category": self.category, "tracking": self.tracking,
                "objective": self.objective, "terms": self.terms,
                "initial_objective": self.initial_objective,
                "mean_joint_error_m": self.mean_joint_error,
                "joint_error_m": self.joint_error, "tracking_rms": self.tracking_rms,
                "effort": self.effort, "jerk": self.jerk, "foot_sliding_m_s": self.foot_sliding,
                "n_simulations": self.n_simulations, "n_batches": self.n_batches,
                "wall_time_s": self.wall_time, "floor_height_m": self.floor_height,
                "weights": list(self.weights), "phases": self.phases.to_dict(),
                "start_objectives": self.start_objectives, "diverged": self.diverged,
                "ik_residual_m": self.ik_residual,
                "message": self.message, "history": self.history}


class _Problem:
    """Eq. 10 over a clip, evaluated for batches of flat Theta vectors."""

    def __init__(self, model, q_t, qd_t, fps, table, weights, floor, rtol, atol,
                 should_cancel, max_step, min_step):
        self.model, self.q_t, self.qd_t, self.fps = model, q_t, qd_t, fps
        self.table, self.w, self.floor = table, weights, floor
        self.rtol, self.atol, self.max_step = rtol, atol, max_step
        self.min_step = min_step
        self.should_cancel = should_cancel
        self.T = q_t.shape[0]
        self.P = table.n_phases
        self.L = _layout(self.P)
        self.labels = table.labels()
        self.n_sims = 0
        self.n_batches = 0
        self.caps: Optional[Tuple[np.ndarray, np.ndarray]] = None
        self.metric: Optional[Tuple[np.ndarray, np.ndarray]] = None

    def _cancel(self):
        if self.should_cancel is not None and self.should_cancel():
            raise CancelledError("fitting cancelled")

    def params(self, X: np.ndarray):
        ph = self.L["phases"]
        kap = np.stack([X[:, a] for a, _, _ in ph], axis=1)          # (B, P, 23)
        rest = np.stack([X[:, b] for _, b, _ in ph], axis=1)
        damp = np.stack([X[:, c] for _, _, c in ph], axis=1)
        return kap, rest, damp

    def run(self, X: np.ndarray, f0: int, f_end: int, y_start: Optional[np.ndarray] = None,
            tau_prev: Optional[np.ndarray] = None):
        """Simulate frames ``f0 .. f_end - 1`` (``f0`` a phase edge) for a batch of Theta
        vectors X (B, N).

        The start is ``(q0, qd0)`` of each member when ``f0 == 0``, else ``y_start`` (58,).
        ``tau_prev`` (2, 23): the (fixed) torques of frames ``f0 - 2, f0 - 1``, so that the jerk
        at frame ``f0 - 1`` -- across the phase boundary -- is part of the residual.

        Returns residuals (B, R), states (n + 1, B, 58) of frames ``f0 .. f_end`` (the last only
        when ``f_end < T``), torques (n, B, 23) and the alive mask (B,).
        """
        self._cancel()
        X = np.atleast_2d(X)
        B = X.shape[0]
        e = self.table.edges
        last = min(f_end + 1, self.T)
        frames = np.arange(f0, last)
        t = frames / self.fps
        y0 = (X[:, :2 * NDOF] if f0 == 0 or y_start is None
              else np.broadcast_to(y_start, (B, 2 * NDOF)))
        kap, rest, damp = self.params(X)
        k0 = int(self.labels[f0])
        k1 = int(self.labels[last - 1])
        sets = [SpringParams(np.maximum(kap[:, p], 0), rest[:, p], np.maximum(damp[:, p], 0))
                for p in range(k0, k1 + 1)]
        cp = X[:, -3:]
        contact = ContactParams(np.maximum(cp[:, 0], 0), np.maximum(cp[:, 1], 0),
                                np.maximum(cp[:, 2], 0), self.floor)
        sim = simulate_batch(self.model, y0, t, sets, contact,
                             phase_times=e[k0 + 1:k1 + 1] / self.fps, t0=f0 / self.fps,
                             rtol=self.rtol, atol=self.atol, max_step=self.max_step,
                             min_step=self.min_step, should_cancel=self.should_cancel)
        self.n_sims += B
        self.n_batches += 1
        n = f_end - f0
        q, qd = sim.q[:n], sim.qd[:n]                               # (n, B, 29)
        lab = self.labels[f0:f_end]
        tau = spring_torques(kap, rest, damp, lab, q, qd)
        _, vxy, gate = contact_kinematics(self.model, q, qd, self.floor, contact.s2)
        metric = None if self.metric is None else tuple(A[f0:f_end] for A in self.metric)
        r = eq10_residuals(q, qd, self.q_t[f0:f_end], self.qd_t[f0:f_end], tau, self.fps, vxy,
                           gate, self.w, n_total=self.T, metric=metric)
        parts = [np.swapaxes(r, 0, 1).reshape(B, -1)]
        if tau_prev is not None and f0 >= 2:
            # jerk of the frames around the boundary, central differences across it
            ext = np.concatenate([np.broadcast_to(tau_prev[:, None], (2, B, NINT)), tau[:2]])
            jd = np.gradient(ext, 1.0 / self.fps, axis=0)[1]           # frame f0 - 1
            parts.append(np.sqrt(self.w[1] / self.T) * jd)
        # a diverged (frozen) member must never look good: a large penalty that grows with the
        # part of the horizon it did not survive
        span = max(t[-1] - t[0], 1e-12)
        lost = np.where(sim.alive, 0.0, 0.5 + np.clip((t[-1] - sim.died_at) / span, 0, 1))
        parts.append(np.sqrt(DEAD_PENALTY * lost)[:, None])
        states = np.concatenate([sim.q, sim.qd], axis=-1)
        return np.concatenate(parts, axis=1), states, tau, sim.alive

    def full(self, x: np.ndarray) -> float:
        """Eq. 10 (+ divergence penalty) of one Theta over the whole clip."""
        r = self.run(x[None], 0, self.T)[0][0]
        return float(r @ r)


def _scales(x: np.ndarray, L: dict) -> np.ndarray:
    s = np.empty_like(x)
    s[L["q0"]] = 0.05
    s[L["qd0"]] = 0.5
    for a, b, c in L["phases"]:
        s[a] = np.maximum(50.0, np.abs(x[a]))
        s[b] = 0.2
        s[c] = np.maximum(2.0, np.abs(x[c]))
    s[-3:] = [2.0e4, 2.0e2, 5.0e2]
    return s


def spring_caps(model: BodyModel, q: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Upper bounds (23,) of stiffness and damping per internal DOF that keep the explicit
    integration affordable: ``kappa <= 2e5 I_j`` (natural frequency <= 450 rad/s) and
    ``d <= 1e3 I_j`` (decay rate <= 1000 /s), with ``I_j`` the DOF's diagonal mass-matrix entry
    at ``q`` (29,), capped by :data:`UPPER`.  For the foot (I ~ 0.005 kg m^2) that is 1000 N m/rad
    and 5 N m s/rad: a damping of 80 there (what a least-squares fit may pick for a joint that
    barely moves) forces 0.2 ms steps on DP5.
    """
    from .tmt import mass_matrix
    I = np.diag(np.asarray(mass_matrix(model, np.asarray(q, dtype=float)[None]))[0])[6:]
    return (np.minimum(UPPER["kappa"], KAPPA_PER_INERTIA * I),
            np.minimum(UPPER["damping"], DAMPING_PER_INERTIA * I))


def _bounds(L: dict, caps: Optional[Tuple[np.ndarray, np.ndarray]] = None
            ) -> Tuple[np.ndarray, np.ndarray]:
    n = L["n"]
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    kmax, dmax = caps if caps is not None else (UPPER["kappa"], UPPER["damping"])
    for a, _, c in L["phases"]:
        lo[a], hi[a] = 0.0, kmax
        lo[c], hi[c] = 0.0, dmax
    lo[-3:] = [KAPPA_V_MIN, 0.0, 0.0]
    hi[-3:] = [UPPER["kappa_v"], UPPER["d_v"], UPPER["d_h"]]
    return lo, hi


def _optimize_stage(prob: _Problem, theta: np.ndarray, active: np.ndarray, f0: int, f_end: int,
                    y_start, tau_prev, maxiter: int, method: str, fd_step: float,
                    scale: np.ndarray) -> Tuple[np.ndarray, float, float]:
    """SQP on the ``active`` entries of ``theta`` over frames f0 .. f_end - 1; returns
    (theta, objective before, objective after)."""
    from scipy.optimize import Bounds, minimize
    lo_all, hi_all = _bounds(prob.L, prob.caps)
    s = scale[active]
    lo, hi = lo_all[active] / s, hi_all[active] / s
    x0 = np.clip(theta[active] / s, lo, hi)
    base = theta.copy()
    cache: Dict[str, object] = {}

    def full_of(x):
        v = base.copy()
        v[active] = x * s
        return v

    def resid(x):
        key = x.tobytes()
        if cache.get("rkey") != key:
            r = prob.run(full_of(x)[None], f0, f_end, y_start, tau_prev)[0]
            cache["rkey"], cache["r"] = key, r[0]
        return cache["r"]

    def fun(x):
        r = resid(x)
        return float(r @ r)

    def jacobian(x):
        key = x.tobytes()
        if cache.get("jkey") == key:
            return cache["J"], cache["r0"]
        n = x.size
        h = np.full(n, fd_step)
        flip = x + h > hi
        h[flip] = -fd_step
        X = np.repeat(full_of(x)[None], n + 1, axis=0)
        X[1 + np.arange(n), active] += h * s
        R, _, _, alive = prob.run(X, f0, f_end, y_start, tau_prev)
        r0 = R[0]
        J = (R[1:] - r0) / h[:, None]                                # (n, R)
        if alive[0]:
            J[~alive[1:]] = 0.0        # a discontinuity, not a derivative
        cache["jkey"], cache["J"], cache["r0"] = key, J, r0
        cache["rkey"], cache["r"] = key, r0
        return J, r0

    def grad(x):
        J, r0 = jacobian(x)
        return 2.0 * J @ r0

    def hess(x):
        J, _ = jacobian(x)
        return 2.0 * J @ J.T + 1e-9 * np.eye(x.size)

    f_start = fun(x0)
    if maxiter <= 0:
        return theta, f_start, f_start
    if method == "gauss-newton":
        x, f = _gauss_newton(prob, full_of, jacobian, x0, f_start, lo, hi, maxiter, f0, f_end,
                             y_start, tau_prev)
        return full_of(x), f_start, f
    bounds = Bounds(lo, hi)
    if method == "trust-constr":
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(fun, x0, method="trust-constr", jac=grad, hess=hess, bounds=bounds,
                           options={"maxiter": maxiter, "initial_tr_radius": 1.0,
                                    "xtol": 1e-6, "gtol": 1e-8, "verbose": 0})
    elif method == "slsqp":
        res = minimize(fun, x0, method="SLSQP", jac=grad, bounds=list(zip(lo, hi)),
                       options={"maxiter": maxiter, "ftol": 1e-10})
    else:
        raise InvalidValueError(f"method must be one of {METHODS}, got {method!r}")
    x = np.clip(res.x, lo, hi)
    f = fun(x)
    if f > f_start:                      # never return a worse point than the start
        x, f = x0, f_start
    return full_of(x), f_start, f


def _gauss_newton(prob: _Problem, full_of, jacobian, x0, f_start, lo, hi, maxiter, f0, f_end,
                  y_start, tau_prev) -> Tuple[np.ndarray, float]:
    """Bound-constrained Gauss-Newton SQP with Levenberg-Marquardt damping.

    Every iteration linearises the residual vector (one batched finite-difference simulation)
    and solves the bound-constrained quadratic subproblem
    ``min |J^T dx + r|^2 + lam |D dx|^2, lo <= x + dx <= hi`` (``scipy.optimize.lsq_linear``,
    ``D`` = column norms of J, Marquardt's scaling) for three damping values at once; the three
    trial points are simulated as one batch and the best one that lowers the objective is taken.
    """
    from scipy.optimize import lsq_linear
    x, f = x0.copy(), f_start
    lam = 1e-2
    n = x.size
    stall = 0
    for _ in range(maxiter):
        try:
            J, r = jacobian(x)                            # J: (n, R)
        except SolverError:
            break              # no derivative here (the integrator gave up): keep the best x
        d = np.sqrt(np.sum(J * J, axis=1)) + 1e-8
        cands = []
        for mult in (0.1, 1.0, 10.0):
            A = np.vstack([J.T, np.sqrt(lam * mult) * np.diag(d)])
            b = np.concatenate([-r, np.zeros(n)])
            sol = lsq_linear(A, b, bounds=(lo - x, np.maximum(hi - x, lo - x + 1e-15)),
                             method="bvls")
            cands.append((mult, np.clip(x + sol.x, lo, hi)))
        X = np.stack([full_of(c) for _, c in cands])
        try:
            R = prob.run(X, f0, f_end, y_start, tau_prev)[0]
            fs = np.sum(R * R, axis=1)
        except SolverError:
            # the integrator gave up on every trial point (steps below the floor): a rejected
            # step, as when none lowers the objective
            fs = np.full(len(cands), np.inf)
        i = int(np.argmin(fs))
        if fs[i] < f:
            rel = (f - fs[i]) / max(f, 1e-300)
            x, f = cands[i][1], float(fs[i])
            lam = max(1e-8, lam * cands[i][0] / 3.0)
            stall = stall + 1 if rel < 1e-4 else 0
            if stall >= 2:
                break
        else:
            lam *= 100.0
            if lam > 1e8:
                break
    return x, f


def _perturbed_start(theta: np.ndarray, L: dict, rng: np.random.Generator,
                     caps=None) -> np.ndarray:
    v = theta.copy()
    for a, _, c in L["phases"]:
        v[a] = v[a] * np.exp(rng.normal(0.0, 0.3, NINT)) + rng.uniform(0, 20, NINT)
        v[c] = v[c] * np.exp(rng.normal(0.0, 0.3, NINT)) + rng.uniform(0, 1, NINT)
    v[-3] = np.exp(rng.uniform(np.log(2e4), np.log(1.2e5)))
    v[-2] = np.exp(rng.uniform(np.log(2e2), np.log(2e3)))
    v[-1] = np.exp(rng.uniform(np.log(5e2), np.log(8e3)))
    lo, hi = _bounds(L, caps)
    return np.clip(v, lo, hi)


def fit_motion(model: BodyModel, target_q: Union[np.ndarray, Motion3D], fps: Optional[float]
               = None, *, category: str = "walking",
               weights: Optional[Sequence[float]] = None,
               phases: Union[None, PhaseTable, Sequence[int]] = None, n_starts: int = 1,
               seed: int = 0, theta0: Optional[Theta] = None,
               target_qd: Optional[np.ndarray] = None, cutoff_hz: Optional[float] = 6.0,
               floor_height: Optional[float] = None, phase_iterations: int = 10,
               grow_iterations: int = 3, lookahead_s: float = 0.1,
               polish_iterations: int = 3, polish: str = "contact",
               method: str = "gauss-newton", tracking: str = "joints",
               tracking_sigma: float = 0.03, tracking_tau: float = 0.1,
               rtol: float = 1e-4, atol: float = 1e-6, max_step: float = 0.01,
               min_step: float = BODY_MIN_STEP, fd_step: float = 1e-4,
               progress: Optional[Callable[[float, str], None]] = None,
               should_cancel: Optional[Callable[[], bool]] = None) -> FitResult:
    """Fit Theta to a target motion by Eq. 10 (see the module docstring for the method).

    Parameters
    ----------
    model : BodyModel
        The subject's model (bone lengths of the motion, :meth:`BodyModel.from_motion`).
    target_q : ndarray (F, 29) or Motion3D
        Target model coordinates, or a motion (solved by :func:`inverse_kinematics`).
    fps : float, optional
        Frame rate (default: the motion's).
    category : {"walking", "lifting"}
        Selects the paper's weights and the phase rule.
    weights : (w0, w1, w2), optional
        Eq. 10 weights (default :data:`PAPER_WEIGHTS` [category]).
    phases : PhaseTable or edges [0, ..., F], optional
        Default :func:`core.physics.phases.phase_table` (gait events for a walking motion, the
        clip's principal components otherwise, equal halves for a bare q).
    n_starts, seed : int
        Number of SQP starts (first: the ID initialisation) and the seed of the others.
    theta0 : Theta, optional
        Start from this Theta instead of the ID initialisation (same category and phases).
    target_qd : ndarray (F, 29), optional
        Target velocities (default: central differences of the target q).
    cutoff_hz : float or None
        Low-pass cut-off of the target (None: no filtering).
    floor_height : float, optional
        Ground height z0 (default :func:`estimate_floor` of the target).
    phase_iterations, grow_iterations, polish_iterations : int
        SQP iterations of a phase stage on its full horizon, on each shorter (growing) horizon
        before it, and of the final full-horizon polish.
    polish : {"contact", "all"}
        Parameters of the full-horizon polish: the per-motion contact parameters (kappa_v,
        d_v, d_h; they act in every phase, so they are fitted on the whole clip, never by a
        phase stage) or all of Theta (expensive: one simulation per parameter of the whole clip
        per iteration).
    lookahead_s : float
        A phase stage also tracks this much of the next phase (whose springs stay fixed), so
        that its end state is one the next phase can continue from.
    method : {"gauss-newton", "trust-constr", "slsqp"}
        SQP variant: bound-constrained Gauss-Newton with Levenberg-Marquardt damping (QP
        subproblems by ``scipy.optimize.lsq_linear``; default, by far the fewest simulations
        per unit of progress on this problem), scipy's ``trust-constr`` with the Gauss-Newton
        Hessian, or scipy's ``SLSQP`` (BFGS Hessian).
    rtol, atol, max_step : float
        Integrator settings of the fitting simulations (the final simulation uses the same).
    min_step : float
        Step floor of the batched fitting simulations (s): a member whose steps fall below it
        is frozen (:data:`core.physics.simulate.BODY_MIN_STEP`, 1e-6 s; the earlier 1e-9 s
        let one stiffening member of a finite-difference batch hold the whole batch at ~1e-9 s
        steps: the 115_09 lift 1016 s instead of 277 s, at the same 3.1 cm tracking error).
    tracking : {"state", "joints"}
        State distance of Eq. 10's first term: ``"state"`` the identity metric on
        ``[q, qdot]`` (the paper's wording), ``"joints"`` the joint-position metric of
        :func:`tracking_metric` (errors in units of ``tracking_sigma`` m, velocities times
        ``tracking_tau`` s).
    fd_step : float
        Finite-difference step in scaled parameter units.
    progress, should_cancel : callables, optional

    Returns
    -------
    FitResult
    """
    t_start = time.perf_counter()
    w = _weights(category, weights)
    if not isinstance(model, BodyModel):
        raise InvalidValueError(f"model must be a BodyModel, got {type(model).__name__}")
    if int(n_starts) < 1:
        raise InvalidValueError(f"n_starts must be >= 1, got {n_starts}")
    if method not in METHODS:
        raise InvalidValueError(f"method must be one of {METHODS}, got {method!r}")
    if polish not in ("contact", "all"):
        raise InvalidValueError(f"polish must be 'contact' or 'all', got {polish!r}")
    if tracking not in TRACKING:
        raise InvalidValueError(f"tracking must be one of {TRACKING}, got {tracking!r}")
    for name, v in (("tracking_sigma", tracking_sigma), ("tracking_tau", tracking_tau)):
        if not (np.isfinite(v) and v > 0):
            raise InvalidValueError(f"{name} must be positive, got {v}")
    motion = target_q if isinstance(target_q, Motion3D) else None
    q_t, qd_t, qdd_t, fps, ik_resid = prepare_target(model, target_q, fps,
                                                      cutoff_hz=cutoff_hz, target_qd=target_qd)
    F = q_t.shape[0]
    if phases is None:
        table = phase_table(F, fps, motion=motion, category=category)
    else:
        table = check_phase_table(phases, F, fps)
    P = table.n_phases
    floor = estimate_floor(model, q_t, fps) if floor_height is None else float(floor_height)
    if not np.isfinite(floor):
        raise InvalidValueError(f"floor height must be finite, got {floor_height}")
    L = _layout(P)

    def report(frac, msg):
        if progress is not None:
            progress(float(min(1.0, max(0.0, frac))), msg)

    # ---- initialisation -------------------------------------------------------------------
    caps = spring_caps(model, q_t[0])
    if theta0 is not None:
        check_theta(theta0, category, P)
        init = theta0.to_vector()
    else:
        report(0.0, "inverse dynamics initialisation")
        tau_int, _, _ = inverse_dynamics_torques(model, q_t, qd_t, qdd_t, floor)
        kap, rest, damp = springs_from_torques(q_t, qd_t, tau_int, table, caps=caps)
        init = Theta(q_t[0], qd_t[0], kap, rest, damp, *CONTACT_INIT,
                     category=category).to_vector()
    prob = _Problem(model, q_t, qd_t, fps, table, w, floor, rtol, atol, should_cancel,
                    max_step, min_step)
    prob.caps = caps
    if tracking == "joints":
        prob.metric = tracking_metric(model, q_t, tracking_sigma, tracking_tau)
    rng = np.random.default_rng(seed)
    history: List[dict] = []
    n_stages = P + (1 if polish_iterations > 0 else 0)
    best = None
    start_objs = []
    init_obj = None
    e = table.edges
    look = max(0, int(round(lookahead_s * fps)))
    grow0 = max(3, int(round(0.1 * fps)))
    for s in range(int(n_starts)):
        theta = init.copy() if s == 0 else _perturbed_start(init, L, rng, caps)
        scale = _scales(theta, L)
        f_init = prob.full(theta)
        if s == 0:
            init_obj = f_init
        y_start, tau_prev = None, None
        for k in range(P):
            report((s + k / n_stages) / n_starts, f"start {s + 1}: phase {k + 1}/{P}")
            a, b, c = L["phases"][k]
            idx = [np.arange(a.start, c.stop)]
            if k == 0:
                idx = [np.arange(0, 2 * NDOF)] + idx
            active = np.concatenate(idx)
            f0, f1 = int(e[k]), int(e[k + 1])
            stop = F if k == P - 1 else min(F, f1 + look)
            horizons, m = [], grow0
            while f0 + m < stop:
                horizons.append(f0 + m)
                m *= 2
            horizons.append(stop)
            n0 = prob.n_sims
            before = None
            for i, fe in enumerate(horizons):
                iters = phase_iterations if i == len(horizons) - 1 else grow_iterations
                theta, fa, fb = _optimize_stage(prob, theta, active, f0, fe, y_start, tau_prev,
                                                iters, method, fd_step, scale)
                before = fa if before is None else before
            _, states, tau, _ = prob.run(theta[None], f0, f1, y_start, tau_prev)
            y_start = states[f1 - f0, 0] if f1 < F else None
            tau_prev = tau[-2:, 0] if tau.shape[0] >= 2 else None
            history.append({"start": s, "stage": f"phase {k}", "frames": [f0, stop],
                            "horizons": horizons, "objective_first_horizon": before,
                            "objective_after": fb, "simulations": prob.n_sims - n0})
        if polish_iterations > 0:
            report((s + P / n_stages) / n_starts, f"start {s + 1}: full-horizon polish")
            n0 = prob.n_sims
            sel = (np.arange(L["n"]) if polish == "all"
                   else np.arange(L["n"] - 3, L["n"]))
            theta, fa, fb = _optimize_stage(prob, theta, sel, 0, F, None, None,
                                            polish_iterations, method, fd_step, scale)
            history.append({"start": s, "stage": f"polish ({polish})", "frames": [0, F],
                            "objective_before": fa, "objective_after": fb,
                            "simulations": prob.n_sims - n0})
        f_final = prob.full(theta)
        start_objs.append(f_final)
        if best is None or f_final < best[1]:
            best = (theta, f_final)
    theta_v = best[0]
    theta = Theta.from_vector(np.concatenate([theta_v[:-3], np.maximum(theta_v[-3:], 0)]), P,
                              category)
    report(0.99, "final simulation")
    result = _finish(model, theta, table, q_t, qd_t, fps, w, floor, rtol, atol, max_step, prob,
                     prob.metric)
    result.tracking = tracking
    result.initial_objective = float(init_obj)
    result.history = history
    result.start_objectives = [float(x) for x in start_objs]
    result.n_simulations = prob.n_sims
    result.n_batches = prob.n_batches
    if ik_resid is not None:
        result.ik_residual = {j: float(np.nanmean(ik_resid[:, i]))
                              for i, j in enumerate(motion.joints)}
    result.wall_time = time.perf_counter() - t_start
    report(1.0, "fit done")
    return result


def evaluate_theta(model: BodyModel, theta: Theta, target_q: np.ndarray, target_qd: np.ndarray,
                   fps: float, phases: Union[PhaseTable, Sequence[int]], *,
                   weights: Optional[Sequence[float]] = None, floor_height: float = 0.0,
                   rtol: float = 1e-4, atol: float = 1e-6, max_step: float = 0.01,
                   tracking: str = "joints", tracking_sigma: float = 0.03,
                   tracking_tau: float = 0.1) -> FitResult:
    """Simulate a given Theta and score it against a target exactly as :func:`fit_motion`
    reports its fits (no optimisation; ``n_simulations`` counts the one simulation)."""
    if tracking not in TRACKING:
        raise InvalidValueError(f"tracking must be one of {TRACKING}, got {tracking!r}")
    q_t = np.asarray(target_q, dtype=float)
    qd_t = np.asarray(target_qd, dtype=float)
    if q_t.ndim != 2 or q_t.shape[1] != NDOF or qd_t.shape != q_t.shape:
        raise ShapeError(f"target_q and target_qd must have shape (F, {NDOF}), got "
                         f"{q_t.shape}, {qd_t.shape}")
    table = check_phase_table(phases, q_t.shape[0], fps)
    check_theta(theta, theta.category, table.n_phases)
    w = _weights(theta.category, weights)
    t0 = time.perf_counter()
    metric = (tracking_metric(model, q_t, tracking_sigma, tracking_tau)
              if tracking == "joints" else None)
    res = _finish(model, theta, table, q_t, qd_t, fps, w, floor_height, rtol, atol, max_step,
                  None, metric)
    res.tracking = tracking
    res.wall_time = time.perf_counter() - t0
    res.n_simulations, res.n_batches = 1, 1
    return res


def _finish(model, theta: Theta, table: PhaseTable, q_t, qd_t, fps, w, floor, rtol, atol,
            max_step, prob, metric=None) -> FitResult:
    F = q_t.shape[0]
    t = np.arange(F) / fps
    springs = theta.springs()
    contact = theta.contact(floor)
    diverged, message = False, "ok"
    try:
        sim = simulate(model, theta.q0, theta.qd0, t, springs, contact,
                       phase_times=table.boundary_times(), rtol=rtol, atol=atol,
                       max_step=max_step)
    except SolverError as exc:
        diverged, message = True, f"final simulation diverged: {exc}"
        bs = simulate_batch(model, np.concatenate([theta.q0, theta.qd0])[None], t, springs,
                            contact, phase_times=table.boundary_times(), rtol=rtol, atol=atol,
                            max_step=max_step)
        sim = SimulationResult(t=t, q=bs.q[:, 0], qd=bs.qd[:, 0], model=model,
                               springs=springs, phase_times=table.boundary_times(),
                               contact=contact, stats=bs.stats)
    q, qd = sim.q, sim.qd
    tau = sim.joint_torques()
    # contact-point velocities by the point Jacobians (independent of the dynamics code)
    kin = forward_kinematics(model, q)
    pos = contact_positions(model, q)
    vel = np.einsum("fpij,fj->fpi", point_jacobian(model, kin, model.contact_segment, pos), qd)
    vxy = vel[..., :2]
    gate = sigmoid(contact.s2 * (floor - pos[..., 2]))
    terms = eq10_terms(q, qd, q_t, qd_t, tau, fps, vxy, gate, w, metric)
    err = q - q_t
    rms = np.sqrt(np.mean(err ** 2, axis=0))
    jp = sim.joint_positions()
    from .kinematics import joint_positions
    jt = joint_positions(model, q_t)
    d = np.linalg.norm(jp - jt, axis=-1)                            # (F, 21)
    taud = np.gradient(tau, 1.0 / fps, axis=0)
    speed = np.linalg.norm(vxy, axis=-1)
    sliding = float(np.sum(gate * speed) / max(np.sum(gate), 1e-12))
    return FitResult(
        theta=theta, phases=table, simulation=sim, target_q=q_t, target_qd=qd_t,
        objective=terms["total"], terms=terms, initial_objective=float("nan"),
        tracking_rms={n: float(v) for n, v in zip(sk.DOF_NAMES, rms)},
        joint_error={j: float(v) for j, v in zip(sk.JOINTS, d.mean(axis=0))},
        mean_joint_error=float(d.mean()), effort=float(np.mean(np.sum(tau ** 2, axis=1))),
        jerk=float(np.mean(np.sum(taud ** 2, axis=1))), foot_sliding=sliding,
        n_simulations=0, n_batches=0, wall_time=0.0, floor_height=float(floor),
        weights=tuple(w), category=theta.category, diverged=diverged, message=message)
