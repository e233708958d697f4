"""The Rosenbrock-W integrator (core.physics.rosw): order, stiff stability, the body's damping
linearisation, and agreement with the Dormand-Prince reference on contact-stiff walking."""
import numpy as np
import pytest

from core.errors import InvalidValueError
from core.physics import BodyModel, ContactParams, SpringParams, simulate
from core.physics._engine import BATCH_MIN, SMALL_BELOW
from core.physics.dynamics import Workspace
from core.physics.fit_sim import simulate_batch
from core.physics.integrate import IntegrationStats, dopri5
from core.physics.rosw import BodyDamping, rosw34
from tests.core.test_physics_model import LENGTHS


class _Exact:
    """``lin`` for a linear system y' = A y with W = A (or any given W)."""

    def __init__(self, W):
        self.W = np.asarray(W, float)

    def __call__(self, y):
        return self

    def factor(self, hg):
        inv = np.linalg.inv(np.eye(len(self.W)) / hg - self.W)
        return lambda r: r @ inv.T


def _linear_system():
    # a stiff decay (-1e4 1/s) coupled to a slow oscillator (1 rad/s)
    A = np.array([[-1e4, 1e4 - 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    y0 = np.array([[0.0, 1.0, 0.0]])
    t = np.linspace(0.0, 2.0, 21)
    w, V = np.linalg.eig(A)
    exact = np.stack([(V @ np.diag(np.exp(w * ti)) @ np.linalg.solve(V, y0[0])).real
                      for ti in t])
    return A, y0, t, exact


def test_stiff_linear_system_with_exact_w_takes_long_steps_and_is_accurate():
    A, y0, t, exact = _linear_system()
    st = IntegrationStats()
    out = rosw34(lambda t_, y: y @ A.T, _Exact(A), 0.0, y0, t, rtol=1e-6, atol=1e-9, stats=st)
    np.testing.assert_allclose(out[:, 0], exact, atol=2e-5)
    # the stiff mode would hold an explicit method at h <= 3.3e-4 s: >= 6000 steps over 2 s
    assert st.n_steps < 400, st.n_steps
    st5 = IntegrationStats()
    dopri5(lambda t_, y: y @ A.T, 0.0, y0, t, rtol=1e-6, atol=1e-9, stats=st5)
    assert st5.n_steps > 10 * st.n_steps


def test_order_three_for_any_w():
    # W-method: third order whatever W is (here W = 0 and W = half the Jacobian) on a smooth
    # nonlinear problem; fixed steps (rtol huge, max_step h) halve -> error / 8
    def fun(t_, y):
        return np.stack([y[:, 1], -np.sin(y[:, 0]) - 0.1 * y[:, 1]], axis=1)
    y0 = np.array([[1.0, 0.0]])
    t = np.array([0.0, 1.0])
    ref = dopri5(fun, 0.0, y0, t, rtol=1e-12, atol=1e-14)[-1]
    for W in (np.zeros((2, 2)), 0.5 * np.array([[0.0, 1.0], [-np.cos(1.0), -0.1]])):
        errs = []
        for h in (0.1, 0.05, 0.025):
            out = rosw34(fun, _Exact(W), 0.0, y0, t, rtol=1e9, atol=1e9, max_step=h,
                         first_step=h)
            errs.append(np.abs(out[-1] - ref).max())
        rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
        assert np.all(rates > 2.6), (W, errs, rates)


@pytest.fixture(scope="module")
def model():
    return BodyModel.from_segment_lengths(LENGTHS, 75.0)


@pytest.mark.parametrize("B", [3, BATCH_MIN + 2])
def test_contact_point_jacobians_give_the_point_velocities(model, B):
    rng = np.random.default_rng(B)
    q = model.neutral_q() + rng.normal(0, 0.3, (B, 29))
    qd = rng.normal(0, 1.0, (B, 29))
    bd = BodyDamping(model, SpringParams(100.0, 0.0, 1.0), ContactParams())
    J, pos = bd.point_jacobians(q)
    ws = Workspace(model).update(q, qd)
    v = ws.point_velocities(model.contact_segment, ws.contact_positions())
    np.testing.assert_allclose(np.einsum("bpik,bk->bpi", J, qd), v, atol=1e-12)
    np.testing.assert_allclose(pos, ws.contact_positions(), atol=1e-12)


@pytest.mark.parametrize("depth", [3e-3, 2e-6])
def test_damping_matrix_is_the_velocity_jacobian_of_the_damping_forces(model, depth):
    # K qd = -(generalised contact damping force + joint damping), to first order in qd, with
    # the lowest points ``depth`` in the floor (at 2e-6 m F_v is ~0.05 N, where the no-pull
    # factor sigma(s1 F_v) of Eq. 8 bends); checked against finite differences of the RHS
    from core.physics.simulate import state_derivative
    q = model.neutral_q()
    q[2] -= depth + min(p[2] for p in _contacts(model, q))
    rng = np.random.default_rng(1)
    qd = rng.normal(0, 0.05, 29)
    qd[:3] = 0.0                       # no sliding: the points stay at ``depth``
    springs = SpringParams(kappa=200.0, q_rest=0.0, damping=4.0)
    contact = ContactParams(kappa_v=5e4, d_v=500.0, d_h=2000.0)
    f = BodyDamping(model, springs, contact)(np.concatenate([q, qd])[None])
    ws = Workspace(model).update(q[None], qd[None])
    M = ws.mass_matrix()[0]
    eps = 1e-6
    jac = np.empty((29, 29))
    for k in range(29):
        dq = np.zeros(29)
        dq[k] = eps
        jac[:, k] = (state_derivative(model, q, qd + dq, springs, contact)
                     - state_derivative(model, q, qd - dq, springs, contact)) / (2 * eps)
    # d qdd / d qd = -M^-1 K + (Coriolis terms, small at these velocities)
    np.testing.assert_allclose(M @ jac, -f.K[0], atol=2e-3 * np.abs(f.K).max())


def _contacts(model, q):
    return Workspace(model).update(q[None]).contact_positions()[0]


def _walk(model):
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    from bench_physics import walking_setup
    q0, qd0, sets, _ = walking_setup(model)
    return q0, qd0, sets, ContactParams(kappa_v=5e4, d_v=500.0, d_h=2000.0)


def test_contact_walk_matches_dormand_prince_in_fewer_steps(model):
    q0, qd0, sets, ct = _walk(model)
    t = np.linspace(0.0, 0.6, 37)
    kw = dict(phase_times=[0.5])
    ref = simulate(model, q0, qd0, t, sets, ct, rtol=1e-7, atol=1e-9, **kw)
    dp5 = simulate(model, q0, qd0, t, sets, ct, rtol=1e-4, atol=1e-6, **kw)
    rw = simulate(model, q0, qd0, t, sets, ct, rtol=1e-3, atol=1e-5, integrator="rosw", **kw)
    P0 = ref.joint_positions()
    assert np.abs(rw.joint_positions() - P0).max() < 2e-3          # m
    assert np.abs(rw.grf() - ref.grf()).max() < 0.01 * np.abs(ref.grf()).max()
    assert ref.grf()[:, 2].max() > 500.0                             # really in contact
    assert rw.stats.n_steps < 0.5 * dp5.stats.n_steps, (rw.stats.n_steps, dp5.stats.n_steps)


def test_batched_rosw_equals_single_members(model):
    q0, qd0, sets, ct = _walk(model)
    t = np.linspace(0.0, 0.3, 13)
    rng = np.random.default_rng(3)
    Q = np.stack([q0, q0 + rng.normal(0, 0.02, 29)])
    Q[:, 2] = q0[2]
    QD = np.stack([qd0, qd0])
    kw = dict(rtol=1e-3, atol=1e-5, integrator="rosw")
    both = simulate(model, Q, QD, t, sets[0], ct, **kw)
    for b in range(2):
        one = simulate(model, Q[b], QD[b], t, sets[0], ct, **kw)
        # shared steps differ from a member's own, within the tolerance
        assert np.abs(both.joint_positions()[:, b] - one.joint_positions()).max() < 2e-3
    y0 = np.concatenate([Q, QD], axis=1)
    bs = simulate_batch(model, y0, t, [sets[0]], ct, **kw)
    np.testing.assert_allclose(bs.q, both.q, atol=1e-12)
    assert bs.alive.all()


def test_unknown_integrator_is_an_error(model):
    with pytest.raises(InvalidValueError, match="integrator"):
        simulate(model, model.neutral_q(), np.zeros(29), [0.0, 0.1], None, None,
                 integrator="euler")
    with pytest.raises(InvalidValueError, match="integrator"):
        simulate_batch(model, np.zeros((1, 58)), np.array([0.0, 0.1]),
                       [SpringParams.zero()], None, integrator="rk4")


@pytest.mark.parametrize("B", [1, 4, BATCH_MIN + 1, max(SMALL_BELOW, BATCH_MIN)])
def test_linearisation_reuses_the_rhs_evaluation_at_the_same_state(model, B):
    # the damping linearisation from the right-hand side's kinematics and mass matrix equals
    # the one computed afresh (single-state, few-state and composite-rigid-body paths); at the
    # ABA batch sizes, and at any other state, there is nothing to reuse
    from core.physics.simulate import _state_rhs
    rng = np.random.default_rng(B)
    q = model.neutral_q() + rng.normal(0, 0.3, (B, 29))
    q[:, 2] -= np.stack([_contacts(model, qi)[:, 2].min() for qi in q]) + 2e-3
    y = np.concatenate([q, rng.normal(0, 1.0, (B, 29))], axis=1)
    springs = SpringParams(kappa=np.full((B, 23), 200.0), q_rest=np.zeros((B, 23)),
                           damping=rng.uniform(1.0, 5.0, (B, 23)))
    contact = ContactParams(kappa_v=5e4, d_v=500.0, d_h=2000.0)
    rhs = _state_rhs(model, springs, contact)
    rhs(0.0, y)
    assert (rhs.linearisation(y) is not None) == (B < max(SMALL_BELOW, BATCH_MIN))
    assert rhs.linearisation(y.copy()) is None
    fresh = BodyDamping(model, springs, contact)(y)
    reused = BodyDamping(model, springs, contact, source=rhs)(y)
    np.testing.assert_allclose(reused.M, fresh.M, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(reused.K, fresh.K, rtol=1e-12, atol=1e-9)
    assert np.abs(fresh.K).max() > 100.0                    # the contact terms are there


@pytest.mark.parametrize("integrator, tol", [("rosw", (1e-3, 1e-5)), ("dp5", (1e-4, 1e-6))])
def test_a_member_that_holds_the_shared_step_down_is_parked_and_finished_alone(model,
                                                                               monkeypatch,
                                                                               integrator, tol):
    # member 1's springs are 4x stiffer: alone it needs ~1.7x the steps of the others.
    # With park_stragglers it is taken out of the batch and integrated on its own; every
    # member then stays within the tolerance of its own simulation (closer than in the shared
    # steps), with per-member contact values (as the pipeline's first phase has)
    import core.physics.fit_sim as fs
    parked = []

    class Spy(fs._Parker):
        def __call__(self, t, y, err_m):
            out = super().__call__(t, y, err_m)
            if out:
                parked.extend(out)
            return out
    monkeypatch.setattr(fs, "_Parker", Spy)
    q0, qd0, sets, _ = _walk(model)
    B = 3
    ct = ContactParams(kappa_v=np.full(B, 5e4), d_v=np.full(B, 500.0), d_h=np.full(B, 2000.0))
    kappa = np.full((B, 23), 300.0)
    kappa[1] *= 4.0
    sp = SpringParams(kappa=kappa, q_rest=np.repeat(sets[0].q_rest[None], B, 0),
                      damping=np.full((B, 23), 3.0))
    y0 = np.repeat(np.concatenate([q0, qd0])[None], B, 0)
    t = np.linspace(0.0, 0.4, 25)
    kw = dict(rtol=tol[0], atol=tol[1], integrator=integrator)
    shared = simulate_batch(model, y0, t, [sp], ct, **kw)
    assert not parked
    bs = simulate_batch(model, y0, t, [sp], ct, park_stragglers=True, **kw)
    assert parked == [1]
    assert bs.alive.all()
    ct1 = ContactParams(kappa_v=5e4, d_v=500.0, d_h=2000.0)
    for b in range(B):
        own = simulate(model, q0, qd0, t, SpringParams(kappa=kappa[b], q_rest=sets[0].q_rest,
                                                       damping=3.0), ct1, **kw)
        dev = np.abs(bs.q[:, b] - own.q).max()
        assert dev < 1e-3, (b, dev)
        if b != 1:
            assert dev < np.abs(shared.q[:, b] - own.q).max()


def test_rosw_batches_below_crba_below_take_the_mass_matrix_path(model, monkeypatch):
    """The integration sets the right-hand side's ``crba_below`` (CRBA_BELOW): a batch of 20
    (above the few-state and articulated-body thresholds) then evaluates through the composite-rigid-body
    path, whose mass matrix the linearisation reuses; the states equal those of the
    articulated-body path (CRBA_BELOW = 0) to rounding amplified by the step control."""
    from core.physics import rosw
    from core.physics.simulate import _state_rhs, integrate_phase
    B = max(SMALL_BELOW, BATCH_MIN + 1)             # above the few-state and ABA thresholds
    assert B < rosw.CRBA_BELOW
    q0, qd0, sets, ct = _walk(model)
    rng = np.random.default_rng(5)
    Q = q0 + rng.normal(0, 0.01, (B, 29))
    Q[:, 2] = q0[2]
    y0 = np.concatenate([Q, np.repeat(qd0[None], B, 0)], axis=1)
    t = np.linspace(0.0, 0.1, 6)
    out = {}
    for below in (rosw.CRBA_BELOW, 0):
        monkeypatch.setattr(rosw, "CRBA_BELOW", below)
        rhs = _state_rhs(model, sets[0], ct)
        Y = integrate_phase("rosw", rhs, model, sets[0], ct, 0.0, y0, t, rtol=1e-4,
                            atol=1e-6)
        assert rhs.crba_below == below
        assert (rhs.linearisation(rhs.last_y) is not None) == (below > B)
        out[below] = Y
    # joint angles and root position (the same dynamics; steps may differ in the last digits)
    np.testing.assert_allclose(out[0][..., :29], out[max(out)][..., :29], atol=1e-5)
