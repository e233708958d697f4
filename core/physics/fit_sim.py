"""Batched forward simulation for fitting: divergence masks members instead of raising.

:func:`core.physics.simulate` stops a whole batch with :class:`core.errors.SolverError` as soon as
one member diverges.  During fitting a batch is one finite-difference Jacobian (the base point
plus one perturbation per parameter) or a trial point of the optimiser, and a diverging member
is information ("this direction is bad"), not a failure.  :func:`simulate_batch` is a thin
wrapper over the same public pieces -- :func:`core.physics.integrate.dopri5`,
:class:`core.physics.dynamics.Workspace`, :class:`SpringParams`, :class:`ContactParams`,
:func:`core.physics.dynamics.point_wrenches` -- with the same right-hand side as
:func:`core.physics.simulate` (springs, Eq. 7; contact, Eq. 8; ABA forward dynamics), but it
*freezes* a member (zero derivative from then on) when its derivative becomes non-finite
(at any stage) or, after an accepted step, a generalised velocity exceeds ``max_velocity`` or a
contact point is more than ``max_penetration`` below the floor or the pelvis pitches beyond
``max_tilt`` (fallen; also the gimbal lock of the root angles), and reports which members died
and when.  When the integrator's step size collapses (:class:`core.errors.SolverError`), the
member it names is frozen from the start of that phase and the phase is integrated again.

All members share one step size (the integrator's batching), so a finite-difference batch sees
one common discretisation and its differences are smooth in the parameters.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import Callable, Optional, Sequence

import numpy as np

from ..errors import ShapeError, SolverError
from .dynamics import Workspace
from .forces import ContactParams, SpringParams
from .integrate import IntegrationStats
from .model import BodyModel
from .simulate import BODY_MIN_STEP, _state_rhs, check_integrator, integrate_phase

NDOF = BodyModel.n_dof


@dataclass
class BatchSimulation:
    """Output of :func:`simulate_batch`.

    Attributes
    ----------
    t : ndarray (n,)
        Output times, s.
    q, qd : ndarray (n, B, 29)
        States at the output times (frozen after a member died).
    alive : ndarray (B,) of bool
        False for members that diverged.
    died_at : ndarray (B,)
        Time a member was frozen (inf for members alive at the end), s.
    stats : IntegrationStats
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    alive: np.ndarray
    died_at: np.ndarray
    stats: IntegrationStats


def _rhs(model: BodyModel, springs: SpringParams, contact: Optional[ContactParams],
         dead: np.ndarray, died_at: np.ndarray):
    """The right-hand side :func:`core.physics.simulate` integrates (its ``_state_rhs``:
    springs, contact, gravity), with frozen members."""
    core_rhs = _state_rhs(model, springs, contact)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        fin = np.isfinite(y).all(axis=1)
        if not fin.all():
            y = np.where(fin[:, None], y, 0.0)
        with np.errstate(all="ignore"):
            out = np.array(core_rhs(t, y), dtype=float)
        # a non-finite derivative (even at a trial stage) means the member has diverged
        new = ~(np.isfinite(out).all(axis=1) & fin) & ~dead
        if new.any():
            died_at[new] = t
            dead[new] = True
        out[dead] = 0.0
        return out

    rhs.engine = core_rhs           # for the Rosenbrock-W linearisation (integrate_phase)
    return rhs


#: A member is parked (see :func:`simulate_batch`) when its error norm exceeds PARK_RATIO
#: times every other live member's on PARK_STEPS accepted steps in a row: the others could
#: then take steps about PARK_RATIO^(1/order) times longer (2x for Rosenbrock-W's order 3).
PARK_RATIO = 8.0
PARK_STEPS = 20


class _Parker:
    """The integrator's ``monitor``: parks (freezes, by the shared ``dead`` mask) a member
    that alone limits the step size, and remembers where: ``parked[m] = (t, y_m)``."""

    def __init__(self, dead: np.ndarray) -> None:
        self.dead = dead
        self.parked: dict = {}
        self.streak = (-1, 0)            # (member, accepted steps in a row it alone limited)

    def __call__(self, t: float, y: np.ndarray, err_m: np.ndarray):
        live = ~self.dead
        if live.sum() < 2:
            return None
        e = np.where(live & np.isfinite(err_m), err_m, -np.inf)
        m = int(np.argmax(e))
        second = float(np.max(np.delete(e, m)))
        hit = np.isfinite(e[m]) and e[m] > PARK_RATIO * max(second, 1e-300)
        keep = (self.streak[1] + 1 if self.streak[0] == m else 1) if hit else 0
        self.streak = (m, keep)
        if keep < PARK_STEPS:
            return None
        self.parked[m] = (float(t), y[m].copy())
        self.dead[m] = True
        self.streak = (-1, 0)
        return [m]


def _rows(value, idx: np.ndarray, ndim: int):
    """Members ``idx`` of a per-member parameter (``ndim`` dimensions when it is per member:
    2 for spring arrays (B, 23), 1 for contact values (B,)), else the shared value."""
    a = np.asarray(value, dtype=float)
    if a.ndim != ndim:
        return value
    return a[idx[0]] if idx.size == 1 else a[idx]


def _unpark(parker: _Parker, Y: np.ndarray, times: np.ndarray, model: BodyModel,
            sp: SpringParams, contact: Optional[ContactParams], dead: np.ndarray,
            died_at: np.ndarray, kw: dict) -> None:
    """Integrate the parked members on their own from where they were parked (grouped by
    that time) and write their states into ``Y`` (len(times), B, 58)."""
    by_time: dict = {}
    for m, (tp, ym) in parker.parked.items():
        by_time.setdefault(tp, []).append((m, ym))
    for tp, members in sorted(by_time.items()):
        idx = np.array([m for m, _ in members])
        dead[idx] = False
        later = np.flatnonzero(times > tp)
        if later.size == 0:
            continue
        sub_sp = SpringParams(kappa=_rows(sp.kappa, idx, 2), q_rest=_rows(sp.q_rest, idx, 2),
                              damping=_rows(sp.damping, idx, 2))
        sub_ct = None if contact is None else replace(
            contact, **{a: _rows(getattr(contact, a), idx, 1)
                        for a in ("kappa_v", "d_v", "d_h")})
        sub = simulate_batch(model, np.stack([ym for _, ym in members]), times[later],
                             [sub_sp], sub_ct, t0=tp, park_stragglers=True, **kw)
        Y[np.ix_(later, idx)] = np.concatenate([sub.q, sub.qd], axis=-1)
        dead[idx] = ~sub.alive
        died_at[idx] = np.where(sub.alive, died_at[idx], sub.died_at)


def _checker(model: BodyModel, contact: Optional[ContactParams], dead: np.ndarray,
             died_at: np.ndarray, max_velocity: float, max_penetration: float,
             max_tilt: float):
    """Divergence tests on accepted steps only (trial stages of rejected steps may be wild)."""
    cseg, cloc = model.contact_segment, model.contact_local
    ws = Workspace(model)
    count = [0]

    def check(t: float, y: np.ndarray) -> None:
        bad = ~np.isfinite(y).all(axis=1) | (np.abs(y[:, NDOF:]).max(axis=1) > max_velocity)
        bad |= np.abs(y[:, 4]) > max_tilt                 # pelvis pitched flat: fallen
        count[0] += 1
        if contact is not None and count[0] % 5 == 0:     # as simulate's check_every
            ws.update(np.where(np.isfinite(y[:, :NDOF]), y[:, :NDOF], 0.0), checked=False)
            z = ws.points(cseg, cloc)[..., 2]
            bad |= (contact.floor_height - z.min(axis=1)) > max_penetration
        new = bad & ~dead
        if new.any():
            died_at[new] = t
            dead[new] = True

    return check


def simulate_batch(model: BodyModel, y0: np.ndarray, t_eval: np.ndarray,
                   springs: Sequence[SpringParams], contact: Optional[ContactParams], *,
                   phase_times: Sequence[float] = (), t0: Optional[float] = None,
                   rtol: float = 1e-4, atol: float = 1e-6, max_step: float = np.inf,
                   min_step: float = BODY_MIN_STEP, max_velocity: float = 200.0,
                   max_penetration: float = 0.05, max_tilt: float = 1.3,
                   stats: Optional[IntegrationStats] = None,
                   should_cancel: Optional[Callable[[], bool]] = None,
                   integrator: str = "dp5", park_stragglers: bool = False) -> BatchSimulation:
    """Simulate a batch of states ``y0 = [q, qd]`` (B, 58) to the times ``t_eval``.

    ``springs`` holds one (batched or shared) :class:`SpringParams` per phase, switching at
    ``phase_times`` (a boundary time belongs to the later phase, as in
    :func:`core.physics.simulate`).  Members that diverge are frozen (see the module
    docstring); the integrator's own failures (step below ``min_step``) still raise
    :class:`core.errors.SolverError`.  ``integrator``: ``"dp5"`` or ``"rosw"``
    (:data:`core.physics.simulate.INTEGRATORS`).

    ``park_stragglers`` (off by default; fitting needs one shared discretisation): a member
    that alone holds the shared step size down -- its error norm above :data:`PARK_RATIO`
    times every other live member's on :data:`PARK_STEPS` accepted steps in a row -- is
    frozen, the others go on with longer steps, and it is integrated on its own (the same
    way, recursively) from where it was parked.  Every member still meets the tolerance; only
    the step sequence differs.  The members' results then depend on the batch's composition
    within the tolerance, no longer exactly.
    """
    check_integrator(integrator)
    y = np.array(y0, dtype=float)
    if y.ndim != 2 or y.shape[1] != 2 * NDOF:
        raise ShapeError(f"y0 must have shape (B, {2 * NDOF}), got {y.shape}")
    te = np.asarray(t_eval, dtype=float)
    if te.ndim != 1 or te.size == 0:
        raise ShapeError(f"t_eval must be a non-empty 1-D array, got shape {te.shape}")
    sets = list(springs)
    pt = np.asarray(phase_times, dtype=float).reshape(-1)
    if len(sets) != pt.size + 1:
        raise ShapeError(f"{len(sets)} spring sets for {pt.size + 1} phases")
    B = y.shape[0]
    start = float(te[0] if t0 is None else t0)
    dead = np.zeros(B, bool)
    died_at = np.full(B, np.inf)
    st = stats if stats is not None else IntegrationStats()
    out = np.empty((te.size, B, 2 * NDOF))
    bounds = [start] + list(pt) + [float(te[-1])]
    done = 0
    for ph, sp in enumerate(sets):
        ta, tb = bounds[ph], bounds[ph + 1]
        sel = (te >= ta) & ((te < tb) if ph < len(sets) - 1 else (te <= tb))
        sel[:done] = False
        n = int(sel.sum())
        if tb <= ta:
            out[done:done + n] = y
            done += n
            continue
        times = np.concatenate([te[sel], [tb]])
        for attempt in range(B + 1):
            dead_in, died_in = dead.copy(), died_at.copy()
            rhs = _rhs(model, sp, contact, dead, died_at)
            check = _checker(model, contact, dead, died_at, max_velocity, max_penetration,
                             max_tilt)
            parker = _Parker(dead) if park_stragglers and B > 1 else None
            try:
                Y = integrate_phase(integrator, rhs, model, sp, contact, ta, y, times,
                                    rtol=rtol, atol=atol, max_step=max_step,
                                    min_step=min_step, stats=st,
                                    should_cancel=should_cancel, check=check,
                                    monitor=parker)
                if parker is not None and parker.parked:
                    _unpark(parker, Y, times, model, sp, contact, dead, died_at,
                            dict(rtol=rtol, atol=atol, max_step=max_step, min_step=min_step,
                                 max_velocity=max_velocity, max_penetration=max_penetration,
                                 max_tilt=max_tilt, stats=st, should_cancel=should_cancel,
                                 integrator=integrator))
                break
            except SolverError as exc:
                # the step size collapsed: freeze the member the integrator names (or, when it
                # names none, every member still alive) from the start of this phase and redo
                # the phase -- the other members' results must not depend on it
                m = re.search(r"batch member (\d+)", str(exc))
                dead[:], died_at[:] = dead_in, died_in
                culprit = [int(m.group(1))] if m else list(np.flatnonzero(~dead))
                if all(dead[c] for c in culprit) or attempt == B:
                    raise
                for c in culprit:
                    dead[c], died_at[c] = True, ta
        out[done:done + n] = Y[:-1]
        done += n
        y = Y[-1]
    out = np.where(np.isfinite(out), out, 0.0)
    return BatchSimulation(t=te.copy(), q=out[..., :NDOF], qd=out[..., NDOF:], alive=~dead,
                           died_at=died_at, stats=st)
