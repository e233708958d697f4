"""Simulations: conservation laws, free fall, standing equilibrium, phases, divergence."""
import numpy as np
import pytest

from core.errors import InvalidValueError, ShapeError, SolverError
from core.physics import (BodyModel, ContactParams, SpringParams, center_of_mass, momentum,
                          simulate)
from tests.core.test_physics_model import LENGTHS

G = 9.81


@pytest.fixture(scope="module")
def model():
    return BodyModel.from_segment_lengths(LENGTHS, 75.0)


@pytest.fixture(scope="module")
def zero_g():
    return BodyModel.from_segment_lengths(LENGTHS, 75.0, gravity=(0, 0, 0))


@pytest.fixture(scope="module")
def free_motion(zero_g):
    """1 s of free motion: no gravity, springs, damping or contact; tight tolerance."""
    rng = np.random.default_rng(0)
    q0 = zero_g.neutral_q() + rng.normal(0, 0.2, 29)
    qd0 = rng.normal(0, 0.7, 29)
    t = np.linspace(0, 1, 11)
    return simulate(zero_g, q0, qd0, t, None, None, rtol=1e-10, atol=1e-12)


def test_energy_drift_below_1e_6_over_one_second(free_motion, zero_g):
    e = free_motion.energy()
    assert e[0] > 1.0  # the body does move (kinetic energy of several J)
    drift = np.abs(e - e[0]).max() / e[0]
    assert drift < 1e-6, drift


def test_linear_and_angular_momentum_conserved_in_free_flight(free_motion, zero_g):
    P, L = momentum(zero_g, free_motion.q, free_motion.qd)
    # ~1e1 kg m/s and kg m^2/s; integration at rtol 1e-10 keeps them to ~1e-8 relative
    np.testing.assert_allclose(P, np.broadcast_to(P[0], P.shape), atol=1e-6 * np.abs(P).max())
    np.testing.assert_allclose(L, np.broadcast_to(L[0], L.shape), atol=1e-6 * np.abs(L).max())


def test_free_fall_follows_g_t2_over_2_with_internal_motion(model):
    rng = np.random.default_rng(2)
    q0 = model.neutral_q() + rng.normal(0, 0.2, 29)
    q0[2] += 3.0
    qd0 = rng.normal(0, 1.0, 29)
    springs = SpringParams(kappa=150.0, q_rest=0.2, damping=2.0)   # internal forces only
    t = np.linspace(0, 0.5, 11)
    res = simulate(model, q0, qd0, t, springs, None, rtol=1e-9, atol=1e-11)
    c = center_of_mass(model, res.q)
    P0, _ = momentum(model, q0, qd0)
    v0 = P0 / model.total_mass
    expected = c[0] + v0 * t[:, None] + 0.5 * np.array([0, 0, -G]) * t[:, None] ** 2
    # the COM of an unactuated body is ballistic whatever the joints do (1e-9 tolerance)
    np.testing.assert_allclose(c, expected, atol=1e-7)
    assert abs(expected[-1, 2] - c[0, 2] - v0[2] * 0.5) > 1.2  # fell by g t^2 / 2 = 1.23 m


@pytest.fixture(scope="module")
def standing(model):
    q0 = model.neutral_q()
    q0[2] += 0.01                                   # dropped from 1 cm
    springs = SpringParams(kappa=3000.0, q_rest=0.0, damping=10.0)
    contact = ContactParams(kappa_v=3e4, d_v=300.0, d_h=300.0)
    t = np.linspace(0, 0.8, 41)
    return simulate(model, q0, np.zeros(29), t, springs, contact)


def test_standing_body_settles_with_grf_equal_to_body_weight(standing, model):
    grf = standing.grf()
    w = model.total_mass * G
    late = standing.t >= 0.6
    # at rest the vertical contact force carries the weight; residual sway < 1 %
    np.testing.assert_allclose(grf[late, 2], w, rtol=0.01)
    # horizontal: friction damping only, the body still rocks slightly fore-aft (< 3 % BW)
    np.testing.assert_allclose(grf[late, :2], 0.0, atol=0.03 * w)
    # both feet carry about half; the CoP of each foot lies inside its sole (2 mm slack: the
    # body still rocks slowly on the heels -- a lightly damped mode of the Eq. 8 contact --
    # and sigma(s1 F_v) lets a lifted point pull with a few mN)
    for side in ("l", "r"):
        f = standing.grf(side)[late, 2]
        np.testing.assert_allclose(f, w / 2, rtol=0.05)
        cop = standing.cop(side)[late]
        pts = standing.contact_points()[late][:, model.foot_contacts(side)]
        assert np.all(cop[:, :2] >= pts[..., :2].min(axis=1) - 2e-3)
        assert np.all(cop[:, :2] <= pts[..., :2].max(axis=1) + 2e-3)
    # penetration a few mm, no ground penetration of the body beyond the contact model
    assert -0.01 < standing.contact_points()[-1, :, 2].min() < 0


def test_result_outputs_are_consistent(standing, model):
    F = standing.t.size
    assert standing.joint_positions().shape == (F, 21, 3)
    tau = standing.joint_torques()
    expected = -3000.0 * standing.q[:, 6:] - 10.0 * standing.qd[:, 6:]   # Eq. 7
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(standing.lumbar_flexion_torque(), tau[:, 0], atol=0)
    forces = standing.contact_forces()
    np.testing.assert_allclose(forces.sum(axis=1), standing.grf(), atol=1e-9)
    np.testing.assert_allclose(standing.grf("l") + standing.grf("r"), standing.grf(), atol=1e-9)


def test_batched_simulation_equals_single(model):
    rng = np.random.default_rng(5)
    q0 = np.tile(model.neutral_q(), (2, 1))
    q0[:, 6:] += rng.normal(0, 0.05, (2, 23))
    springs = SpringParams(kappa=np.stack([np.full(23, 800.0), np.full(23, 600.0)]),
                           q_rest=0.0, damping=5.0)
    contact = ContactParams(kappa_v=3e4, d_v=300.0, d_h=300.0)
    t = np.linspace(0, 0.1, 6)
    batch = simulate(model, q0, np.zeros((2, 29)), t, springs, contact, rtol=1e-7, atol=1e-9)
    assert batch.q.shape == (6, 2, 29) and batch.grf().shape == (6, 2, 3)
    for b in range(2):
        sb = SpringParams(kappa=springs.kappa[b], q_rest=0.0, damping=5.0)
        one = simulate(model, q0[b], np.zeros(29), t, sb, contact, rtol=1e-7, atol=1e-9)
        # different (shared vs own) step sequences, both at 1e-7: states agree to ~1e-6
        np.testing.assert_allclose(batch.q[:, b], one.q, atol=1e-5)
        np.testing.assert_allclose(batch.grf()[:, b], one.grf(), atol=2.0)  # N, of ~700 N


def test_phases_switch_spring_sets(zero_g):
    q0 = zero_g.neutral_q()
    k = zero_g.dof_index("l_shank.flexion") - 6
    rest_a = np.zeros(23)
    rest_b = np.zeros(23)
    rest_b[k] = 0.8
    sets = [SpringParams(200.0, rest_a, 20.0), SpringParams(200.0, rest_b, 20.0)]
    t = np.linspace(0, 1.0, 21)
    res = simulate(zero_g, q0, np.zeros(29), t, sets, None, phase_times=[0.5])
    knee = res.q[:, 6 + k]
    np.testing.assert_allclose(knee[t <= 0.5], 0.0, atol=1e-9)   # at rest in phase 1
    assert knee[-1] > 0.3                                         # pulled towards 0.8 after
    assert res.phase_index().tolist() == [0] * 10 + [1] * 11
    tau = res.joint_torques()
    np.testing.assert_allclose(tau[10, k], -200.0 * (knee[10] - 0.8) - 20.0 * res.qd[10, 6 + k],
                               rtol=1e-12)
    with pytest.raises(InvalidValueError, match="2 spring sets for 3 phases"):
        simulate(zero_g, q0, np.zeros(29), t, sets, None, phase_times=[0.3, 0.6])
    with pytest.raises(InvalidValueError, match="phase boundaries"):
        simulate(zero_g, q0, np.zeros(29), t, sets, None, phase_times=[1.5])


def test_divergence_is_reported_as_solver_error(model):
    q0 = model.neutral_q()
    t = np.linspace(0, 1.0, 11)
    soft = ContactParams(kappa_v=20.0, d_v=1.0, d_h=1.0)            # cannot carry the body
    with pytest.raises(SolverError, match=r"frame \d+: .*below the floor") as err:
        simulate(model, q0, np.zeros(29), t, SpringParams(3000.0, 0.0, 10.0), soft)
    assert err.value.frame is not None and err.value.frame > 0
    qd0 = np.zeros(29)
    qd0[10] = 500.0
    with pytest.raises(SolverError, match="velocity of head.lateral_bending"):
        simulate(model, q0, qd0, t, None, None)
    with pytest.raises(SolverError, match="energy grew"):
        simulate(model, q0 + np.r_[0, 0, 1.0, np.zeros(26)], np.zeros(29), t, None, None,
                 max_energy_gain=-1.0, check_every=1)


def test_bad_simulation_input(model):
    t = np.linspace(0, 0.1, 3)
    with pytest.raises(ShapeError, match="q0"):
        simulate(model, np.zeros(28), np.zeros(29), t)
    bad = model.neutral_q()
    bad[12] = np.inf
    with pytest.raises(InvalidValueError, match=r"q0\[0, 12\] \(l_upper_arm.abduction\)"):
        simulate(model, bad, np.zeros(29), t)
    with pytest.raises(ShapeError, match="batch of 2"):
        simulate(model, np.zeros((2, 29)), np.zeros((2, 29)), t,
                 SpringParams(np.ones((3, 23)), 0.0, 0.0))
    with pytest.raises(ShapeError, match="t_eval"):
        simulate(model, np.zeros(29), np.zeros(29), np.zeros((2, 2)))


def test_stiff_failure_names_the_frame(model):
    # a step-size floor above what the contact needs: the integrator gives up, the error
    # names the simulation time and the nearest output frame
    q0 = model.neutral_q()
    q0[2] += 0.05
    t = np.linspace(0, 0.5, 6)
    with pytest.raises(SolverError, match=r"frame \d+: step size fell below"):
        simulate(model, q0, np.zeros(29), t, SpringParams(3000.0, 0.0, 10.0),
                 ContactParams(3e4, 300.0, 300.0), min_step=5e-3)
