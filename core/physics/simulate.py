"""Forward simulation of the body model: springs (Eq. 7), contact (Eq. 8), ABA, DP5(4).

The body moves only through gravity, the joint springs and ground contact: no root forces.
Spring parameters may change at phase boundaries (``phase_times``); the integration restarts at
every boundary so that no step straddles a discontinuity of the right-hand side.

Divergence is reported as :class:`core.errors.SolverError` naming the time, the nearest output
frame and the batch member: non-finite states; generalised velocities above ``max_velocity``;
total energy (kinetic + gravitational + spring) above its initial value by more than
``max_energy_gain`` (the model has no actuation, so any real gain is numerical); with contact, a
contact point more than ``max_penetration`` below the floor (falling through it).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence, Union

import numpy as np

from ..errors import InvalidValueError, ShapeError, SolverError
from . import _batch, _engine
from .dynamics import Workspace, _dynamic_state
from .forces import ContactParams, SpringParams
from .integrate import IntegrationStats, dopri5
from .kinematics import _contact_points, _site_points, as_batch, engine_state
from .model import BodyModel

NDOF = BodyModel.n_dof

#: Step floor of the batched body simulations (fitting and inference), s.  Healthy walking and
#: lifting phases step at >= ~1e-5 s (the stiff contact); a batch member that needs less is
#: stiffening towards a singularity, and since a batch shares one step it would hold every
#: member at its steps (at a floor of 1e-9 s: the 115_09 lift fit 1016 s instead of 277 s, a
#: 100-frame walk a minute at ~1e-9 s steps).  Below it the member is frozen
#: (:func:`core.physics.fit_sim.simulate_batch`) or the simulation fails with the frame.
BODY_MIN_STEP = 1e-6

#: Integrators of :func:`simulate` and :func:`core.physics.fit_sim.simulate_batch`: ``"dp5"``
#: (Dormand-Prince 5(4), the paper's; the default) or ``"rosw"`` (a Rosenbrock-W method with
#: the damping implicit, :mod:`core.physics.rosw`; beyond the paper, for the contact stiffness).
INTEGRATORS = ("dp5", "rosw")


def check_integrator(integrator: str) -> str:
    if integrator not in INTEGRATORS:
        raise InvalidValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    return integrator


def integrate_phase(integrator: str, rhs, model: BodyModel, springs: SpringParams,
                    contact: Optional[ContactParams], t0: float, y: np.ndarray,
                    times: np.ndarray, **kw) -> np.ndarray:
    """One phase of a body simulation with ``integrator`` (:data:`INTEGRATORS`); ``kw`` are
    :func:`core.physics.integrate.dopri5`'s options."""
    if check_integrator(integrator) == "dp5":
        return dopri5(rhs, t0, y, times, **kw)
    from .rosw import BodyDamping, rosw34
    # the linearisation reuses the kinematics and mass matrix of the right-hand side's
    # evaluation at the same state (``rhs.engine``: the engine RHS behind a wrapper)
    source = getattr(rhs, "engine", rhs)
    source = source if hasattr(source, "linearisation") else None
    if source is not None and hasattr(source, "crba_below"):
        from .rosw import CRBA_BELOW
        source.crba_below = CRBA_BELOW
    return rosw34(rhs, BodyDamping(model, springs, contact, source=source), t0, y, times, **kw)


def _state_rhs(model: BodyModel, springs: SpringParams, contact: Optional[ContactParams],
               ws: Optional[Workspace] = None):
    """``y' = f(t, y)`` for states ``y = [q, qd]`` (B, 58): gravity, springs (Eq. 7), contact
    (Eq. 8), no root forces.

    The returned callable (a :class:`core.physics._engine.RHS`) evaluates one state with the
    single-state path of :mod:`._single`, a few with :mod:`._small`, batches with
    :mod:`._batch`; it keeps its last evaluation for the divergence checks.  ``ws`` is
    accepted for backward compatibility and unused.
    """
    return _engine.RHS(model, springs, contact)


def state_derivative(model: BodyModel, q, qd, springs: Optional[SpringParams] = None,
                     contact: Optional[ContactParams] = None) -> np.ndarray:
    """qdd (29,) / (B, 29) of the full model: springs, contact, gravity (one RHS call)."""
    qb, single = as_batch(q, NDOF, "q")
    qdb, _ = as_batch(qd, NDOF, "qd")
    if qb.shape != qdb.shape:
        raise ShapeError(f"q and qd must have the same shape, got {qb.shape}, {qdb.shape}")
    rhs = _state_rhs(model, springs or SpringParams.zero(), contact)
    out = rhs(0.0, np.concatenate([qb, qdb], axis=1))[:, NDOF:]
    return out[0] if single else out


def energy(model: BodyModel, q: np.ndarray, qd: np.ndarray,
           springs: Optional[SpringParams] = None) -> np.ndarray:
    """Kinetic + gravitational (+ spring) energy (B,) of (B, 29) states, J."""
    md = _engine.model_data(model)
    st = _dynamic_state(model, engine_state(model, q), qd)
    if isinstance(st, _batch.BState):
        e = _batch.state_energy(_batch.batch_data(md), st)
    else:
        e = _engine.state_energy(md, st)
    if springs is not None:
        e = e + springs.potential(q)
    return e


@dataclass
class SimulationResult:
    """A simulated motion at the output times.

    Attributes
    ----------
    t : ndarray, shape (F,)
    q, qd : ndarray, shape (F, 29), or (F, B, 29) for a batch
    model : BodyModel
    springs : list of SpringParams (one per phase)
    phase_times : ndarray, shape (n_phases - 1,)
    contact : ContactParams or None
    stats : IntegrationStats
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    model: BodyModel
    springs: list
    phase_times: np.ndarray
    contact: Optional[ContactParams]
    stats: IntegrationStats = field(default_factory=IntegrationStats)
    batched: bool = False

    def _flat(self):
        F = self.t.size
        q = self.q.reshape(-1, NDOF)
        qd = self.qd.reshape(-1, NDOF)
        return F, q, qd

    def _shape(self, a: np.ndarray) -> np.ndarray:
        lead = (self.t.size, -1) if self.batched else (self.t.size,)
        return a.reshape(lead + a.shape[1:])

    def phase_index(self) -> np.ndarray:
        """Phase of every output frame (F,) (a boundary time belongs to the later phase)."""
        return np.searchsorted(self.phase_times, self.t, side="right")

    def joint_positions(self) -> np.ndarray:
        """Canonical joint positions with global translation, (F, [B,] 21, 3), m."""
        _, q, _ = self._flat()
        st = engine_state(self.model, q)
        return self._shape(_site_points(self.model, st, self.model.site_segment,
                                        self.model.site_local))

    def joint_torques(self) -> np.ndarray:
        """Spring torques of Eq. 7 on the 23 internal DOFs, (F, [B,] 23), N m."""
        F, q, qd = self._flat()
        B = q.shape[0] // F
        ph = np.repeat(self.phase_index(), B)
        tau = np.empty((q.shape[0], NDOF - 6))
        for i, sp in enumerate(self.springs):
            sel = ph == i
            if not np.any(sel):
                continue
            k = np.broadcast_to(sp.kappa, (F, B, NDOF - 6)).reshape(-1, NDOF - 6)[sel]
            r = np.broadcast_to(sp.q_rest, (F, B, NDOF - 6)).reshape(-1, NDOF - 6)[sel]
            d = np.broadcast_to(sp.damping, (F, B, NDOF - 6)).reshape(-1, NDOF - 6)[sel]
            tau[sel] = -k * (q[sel, 6:] - r) - d * qd[sel, 6:]
        return self._shape(tau)

    def lumbar_flexion_torque(self) -> np.ndarray:
        """The lower-back flexion torque (F, [B]) used by the health score, N m."""
        return self.joint_torques()[..., self.model.dof_index("trunk.flexion") - 6]

    def contact_points(self) -> np.ndarray:
        """Contact point positions (F, [B,] P, 3)."""
        _, q, _ = self._flat()
        return self._shape(_contact_points(engine_state(self.model, q)))

    def contact_forces(self) -> np.ndarray:
        """Ground reaction force on every contact point (F, [B,] P, 3), N."""
        F, q, qd = self._flat()
        P = self.model.n_contacts
        if self.contact is None:
            return self._shape(np.zeros((q.shape[0], P, 3)))
        ws = Workspace(self.model).update(q, qd, checked=False)
        cseg = self.model.contact_segment
        pos = ws.contact_positions()
        vel = ws.point_velocities(cseg, pos)
        B = q.shape[0] // F
        c = self.contact
        if max(c.kappa_v.size, c.d_v.size, c.d_h.size) > 1:
            # per-member parameters: tile over frames
            tile = lambda a: np.tile(np.broadcast_to(a, (B,)), F)  # noqa: E731
            c = ContactParams(tile(c.kappa_v), tile(c.d_v), tile(c.d_h), c.floor_height,
                              c.s1, c.s2)
        return self._shape(c.forces(pos, vel))

    def grf(self, side: Optional[str] = None) -> np.ndarray:
        """Ground reaction force (F, [B,] 3) on one foot (``"l"`` / ``"r"``) or both."""
        f = self.contact_forces()
        if side is None:
            return f.sum(axis=-2)
        return f[..., self.model.foot_contacts(side), :].sum(axis=-2)

    def cop(self, side: Optional[str] = None, min_force: float = 1.0) -> np.ndarray:
        """Centre of pressure on the floor (F, [B,] 3); NaN where the vertical force is below
        ``min_force`` N."""
        f = self.contact_forces()
        x = self.contact_points()
        if side is not None:
            idx = self.model.foot_contacts(side)
            f, x = f[..., idx, :], x[..., idx, :]
        fz = f[..., 2]
        tot = fz.sum(axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            c = np.sum(x * fz[..., None], axis=-2) / tot[..., None]
        c[..., 2] = self.contact.floor_height if self.contact is not None else 0.0
        c[tot < min_force] = np.nan
        return c

    def energy(self) -> np.ndarray:
        """Kinetic + gravitational energy (F, [B]) (springs excluded), J."""
        _, q, qd = self._flat()
        return self._shape(energy(self.model, q, qd))


def _as_springs(springs) -> list:
    if springs is None:
        return [SpringParams.zero()]
    if isinstance(springs, SpringParams):
        return [springs]
    out = list(springs)
    for i, s in enumerate(out):
        if not isinstance(s, SpringParams):
            raise InvalidValueError(f"springs[{i}] is not a SpringParams")
    if not out:
        raise InvalidValueError("springs is an empty sequence")
    return out


def simulate(model: BodyModel, q0, qd0, t_eval, springs: Union[None, SpringParams,
             Sequence[SpringParams]] = None, contact: Optional[ContactParams] = None, *,
             phase_times: Sequence[float] = (), t0: Optional[float] = None,
             rtol: float = 1e-4, atol: float = 1e-6, max_step: float = np.inf,
             min_step: float = 1e-10,
             max_velocity: float = 200.0, max_energy_gain: Optional[float] = None,
             max_penetration: float = 0.05, check_every: int = 5,
             progress: Optional[Callable[[float, str], None]] = None,
             should_cancel: Optional[Callable[[], bool]] = None,
             integrator: str = "dp5") -> SimulationResult:
    """Simulate the model from ``(q0, qd0)`` and return the states at ``t_eval``.

    Parameters
    ----------
    model : BodyModel
    q0, qd0 : array (29,) or (B, 29)
        Initial state; a batch simulates B members with one shared step size.
    t_eval : array (F,)
        Output times, s (e.g. the frame times).
    springs : SpringParams or sequence of SpringParams
        Joint springs, one set per phase (``len(phase_times) + 1`` sets); None = no springs.
    contact : ContactParams, optional
        Ground contact (Eq. 8); None = free flight.
    phase_times : sequence of float
        Phase boundaries, strictly increasing, inside ``(t0, t_eval[-1])``.
    t0 : float, optional
        Start time (default ``t_eval[0]``).
    rtol, atol, max_step, min_step : float
        Integrator settings (:func:`core.physics.integrate.dopri5`); a step below
        ``min_step`` raises :class:`SolverError` (stiff or singular dynamics).  The default
        1e-4 / 1e-6 (the fitting and pipeline settings) is well inside 1 mm: on 1 s of
        walking with 8 contact points (``benchmarks/bench_physics.py``), against a 1e-9
        reference, the joint positions differ by at most 0.02 mm and the vertical GRF by
        1.3 N (of 1.8 kN peaks) with 497 steps; 1e-5 / 1e-7 gives 0.01 mm with 713 steps,
        1e-3 / 1e-5 0.17 mm with 395 steps.  Below ~400 steps per second the step is limited
        by the stability of the stiff contact, not by accuracy.
    max_velocity, max_energy_gain, max_penetration : float
        Divergence thresholds: rad/s or m/s; J (default: body weight x 1 m + 10 % of the
        initial energy + 1 J, per phase); m.
    check_every : int
        Run the energy / floor checks every this many accepted steps.
    integrator : {"dp5", "rosw"}
        Dormand-Prince 5(4) (the paper's, the default) or the Rosenbrock-W method of
        :mod:`core.physics.rosw` (damping implicit: longer steps on the stiff contact).

    Returns
    -------
    SimulationResult
    """
    check_integrator(integrator)
    qb, single = as_batch(q0, NDOF, "q0")
    qdb, _ = as_batch(qd0, NDOF, "qd0")
    if qdb.shape != qb.shape:
        raise ShapeError(f"q0 and qd0 must have the same shape, got {qb.shape}, {qdb.shape}")
    for name, a in (("q0", qb), ("qd0", qdb)):
        if not np.isfinite(a).all():
            b, k = np.argwhere(~np.isfinite(a))[0]
            raise InvalidValueError(f"{name}[{b}, {k}] ({model.dof_names[k]}) is NaN/inf")
    te = np.asarray(t_eval, dtype=float)
    if te.ndim != 1 or te.size == 0:
        raise ShapeError(f"t_eval must be a non-empty 1-D array, got shape {te.shape}")
    start = float(te[0] if t0 is None else t0)
    sets = _as_springs(springs)
    pt = np.asarray(phase_times, dtype=float).reshape(-1)
    if len(sets) != pt.size + 1:
        raise InvalidValueError(f"{len(sets)} spring sets for {pt.size + 1} phases "
                                f"({pt.size} phase boundaries)")
    if pt.size and (np.any(np.diff(pt) <= 0) or pt[0] <= start or pt[-1] >= te[-1]):
        raise InvalidValueError(
            f"phase boundaries must be strictly increasing inside ({start}, {te[-1]}), got {pt}")
    B = qb.shape[0]
    for i, s in enumerate(sets):
        for nm in ("kappa", "q_rest", "damping"):
            a = getattr(s, nm)
            if a.ndim == 2 and a.shape[0] != B:
                raise ShapeError(f"springs[{i}].{nm} has {a.shape[0]} rows for a batch of {B}")
    if contact is not None:
        for nm in ("kappa_v", "d_v", "d_h"):
            a = getattr(contact, nm)
            if a.ndim == 1 and a.size not in (1, B):
                raise ShapeError(f"contact.{nm} has {a.size} values for a batch of {B}")
    weight_metre = model.total_mass * float(np.linalg.norm(model.gravity)) * 1.0

    y = np.concatenate([qb, qdb], axis=1)
    out = np.empty((te.size, B, 2 * NDOF))
    stats = IntegrationStats()
    bounds = [start] + list(pt) + [float(te[-1])]
    frame_of = lambda t: int(np.clip(np.searchsorted(te, t), 0, te.size - 1))  # noqa: E731
    done = 0
    for ph, sp in enumerate(sets):
        ta, tb = bounds[ph], bounds[ph + 1]
        sel = (te >= ta) & ((te < tb) if ph < len(sets) - 1 else (te <= tb))
        sel[:done] = False
        times = np.concatenate([te[sel], [tb]])
        rhs = _state_rhs(model, sp, contact)
        e0 = rhs.energy(y)
        gain = (weight_metre + 0.1 * np.abs(e0) + 1.0 if max_energy_gain is None
                else np.full(B, float(max_energy_gain)))
        counter = [0]

        def check(t, yy, e0=e0, gain=gain, rhs=rhs):
            if not np.isfinite(yy).all():
                b = int(np.argmax(~np.isfinite(yy).all(axis=1)))
                raise SolverError(f"simulation diverged at t = {t:.4f} s (batch member {b}): "
                                  "state is NaN/inf", frame=frame_of(t))
            v = np.abs(yy[:, NDOF:]).max(axis=1)
            if np.any(v > max_velocity):
                b = int(np.argmax(v))
                k = int(np.argmax(np.abs(yy[b, NDOF:])))
                raise SolverError(f"simulation diverged at t = {t:.4f} s (batch member {b}): "
                                  f"velocity of {model.dof_names[k]} = {yy[b, NDOF + k]:.3g} "
                                  f"exceeds {max_velocity}", frame=frame_of(t))
            counter[0] += 1
            if counter[0] % check_every:
                return
            # the last right-hand side evaluation (FSAL) was at this accepted state: reuse it
            de = rhs.energy(yy) - e0
            if np.any(de > gain):
                b = int(np.argmax(de))
                raise SolverError(f"simulation diverged at t = {t:.4f} s (batch member {b}): "
                                  f"energy grew by {de[b]:.3g} J (limit {gain[b]:.3g} J)",
                                  frame=frame_of(t))
            if contact is not None:
                z = rhs.contact_heights(yy)
                depth = contact.floor_height - z.min(axis=1)
                if np.any(depth > max_penetration):
                    b = int(np.argmax(depth))
                    c = model.contact_names[int(np.argmin(z[b]))]
                    raise SolverError(f"simulation diverged at t = {t:.4f} s (batch member {b})"
                                      f": contact point {c} is {depth[b]:.3f} m below the "
                                      "floor (fell through it)", frame=frame_of(t))

        def prog(frac, msg, ta=ta, tb=tb):
            if progress is not None:
                total = bounds[-1] - bounds[0]
                progress(((ta - bounds[0]) + frac * (tb - ta)) / max(total, 1e-300), msg)

        try:
            Y = integrate_phase(integrator, rhs, model, sp, contact, ta, y, times, rtol=rtol,
                                atol=atol, max_step=max_step, min_step=min_step, check=check,
                                should_cancel=should_cancel,
                                progress=prog if progress else None, stats=stats)
        except SolverError as exc:
            if exc.frame is None and hasattr(exc, "time"):
                raise SolverError(exc.message, frame=frame_of(exc.time)) from None
            raise
        n = int(sel.sum())
        out[done:done + n] = Y[:-1]
        done += n
        y = Y[-1]
    if progress is not None:
        progress(1.0, "simulation done")
    q, qd = out[..., :NDOF], out[..., NDOF:]
    if single:
        q, qd = q[:, 0], qd[:, 0]
    return SimulationResult(t=te.copy(), q=q, qd=qd, model=model, springs=sets,
                            phase_times=pt, contact=contact, stats=stats, batched=not single)
