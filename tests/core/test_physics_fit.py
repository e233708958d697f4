"""Forward-dynamics fitting: Theta, Eq. 10, the ID-based linear initialisation, phase tables,
bad input.  (The optimiser itself: test_physics_fit_synthetic.py.)"""
from pathlib import Path

import numpy as np
import pytest

from core import skeleton as sk
from core.errors import InvalidValueError, ShapeError
from core.physics import BodyModel, ContactParams, SpringParams, simulate, state_derivative
from core.physics.dynamics import inverse_dynamics, point_wrenches
from core.physics.fit import (PAPER_WEIGHTS, Theta, check_theta, eq10_residuals, eq10_terms,
                              fit_motion, inverse_dynamics_torques, springs_from_torques,
                              theta_size)
from core.physics.phases import (PhaseTable, check_phase_table, gait_events, pca_coefficients,
                                 phase_table)
from core.segmentation import gait_cycles
from core.types import Motion3D
from tests.core.test_physics_model import LENGTHS

ROOT = Path(__file__).resolve().parents[2]
WALK = ROOT / "sample_data" / "mocap" / "walking" / "07_01.npz"
LIFT = ROOT / "sample_data" / "mocap" / "lifting" / "115_02.npz"
NI = sk.N_INTERNAL_DOF


@pytest.fixture(scope="module")
def zero_g():
    return BodyModel.from_segment_lengths(LENGTHS, 75.0, gravity=(0, 0, 0))


@pytest.fixture(scope="module")
def model():
    return BodyModel.from_segment_lengths(LENGTHS, 75.0)


def _theta(n_phases=2, category="walking", seed=0):
    rng = np.random.default_rng(seed)
    return Theta(q0=rng.normal(0, 0.1, 29), qd0=rng.normal(0, 0.5, 29),
                 kappa=rng.uniform(10, 200, (n_phases, NI)),
                 q_rest=rng.normal(0, 0.2, (n_phases, NI)),
                 damping=rng.uniform(0.5, 5, (n_phases, NI)), kappa_v=5e4, d_v=500, d_h=2000,
                 category=category)


# ---------------------------------------------------------------------------- Theta
def test_theta_vector_round_trip_and_layout():
    th = _theta(3)
    v = th.to_vector()
    assert v.shape == (theta_size(3),) == (58 + 3 * 69 + 3,)
    back = Theta.from_vector(v, 3)
    for name in ("q0", "qd0", "kappa", "q_rest", "damping"):
        np.testing.assert_array_equal(getattr(back, name), getattr(th, name))  # exact copy
    # layout: phase 1's damping block and the contact triple sit where documented
    np.testing.assert_array_equal(v[58 + 69 + 46:58 + 2 * 69], th.damping[1])
    np.testing.assert_array_equal(v[-3:], [5e4, 500, 2000])
    sp = th.springs()
    assert len(sp) == 3 and isinstance(sp[2], SpringParams)
    np.testing.assert_array_equal(sp[2].kappa, th.kappa[2])


def test_theta_bad_size_category_and_negative_parameters():
    v = _theta(2).to_vector()
    with pytest.raises(ShapeError, match=r"2 phase\(s\) must have shape \(199,\)"):
        Theta.from_vector(v[:-1], 2)
    with pytest.raises(ShapeError):
        Theta.from_vector(v, 3)
    with pytest.raises(InvalidValueError, match="category"):
        Theta.from_vector(v, 2, category="running")
    th = _theta(2)
    kap = th.kappa.copy()
    kap[1, 9] = -1.0
    with pytest.raises(InvalidValueError, match=r"kappa\[phase 1\]") as e:
        Theta(th.q0, th.qd0, kap, th.q_rest, th.damping, 5e4, 500, 2000)
    assert e.value.joint == sk.DOF_NAMES[6 + 9]
    dmp = th.damping.copy()
    dmp[0, 0] = -0.1
    with pytest.raises(InvalidValueError, match="damping") as e:
        Theta(th.q0, th.qd0, th.kappa, th.q_rest, dmp, 5e4, 500, 2000)
    assert e.value.joint == "trunk.flexion"
    with pytest.raises(InvalidValueError, match="d_h"):
        Theta(th.q0, th.qd0, th.kappa, th.q_rest, th.damping, 5e4, 500, -1.0)
    with pytest.raises(InvalidValueError, match="'lifting' motions, this is a 'walking'"):
        check_theta(_theta(2, "lifting"), "walking", 2)
    with pytest.raises(InvalidValueError, match="phase table has 3"):
        check_theta(_theta(2), "walking", 3)


# ---------------------------------------------------------------------------- Eq. 10
def test_eq10_terms_on_a_hand_computed_case():
    T, P = 2, 8
    q_m, qd_m = np.zeros((T, 29)), np.zeros((T, 29))
    q_t, qd_t = np.zeros((T, 29)), np.zeros((T, 29))
    q_m[0, 7] = 0.1          # 0.1 rad off in frame 0
    qd_m[1, 2] = -0.2        # 0.2 m/s off in frame 1
    tau = np.zeros((T, NI))
    tau[:, 0] = [1.0, 3.0]   # torque 1 -> 3 N m over one frame at 10 fps: taudot = 20 N m/s
    vxy = np.zeros((T, P, 2))
    gate = np.zeros((T, P))
    vxy[1, 3] = [0.3, 0.4]   # |v|^2 = 0.25 m^2/s^2, gate 0.5
    gate[1, 3] = 0.5
    vxy[0, 5] = [9.0, 9.0]   # a point in the air (gate 0) must not count
    w = (1.0, 0.01, 0.1)
    terms = eq10_terms(q_m, qd_m, q_t, qd_t, tau, 10.0, vxy, gate, w)
    # by hand: tracking (0.01 + 0.04) / 2; effort 0.01 / 2 (1 + 9 + 20^2 + 20^2);
    # sliding 0.1 / 2 * 0.5 * 0.25
    np.testing.assert_allclose(terms["tracking"], 0.025, rtol=1e-12)   # exact arithmetic
    np.testing.assert_allclose(terms["effort"], 4.05, rtol=1e-12)
    np.testing.assert_allclose(terms["sliding"], 0.00625, rtol=1e-12)
    np.testing.assert_allclose(terms["total"], 0.025 + 4.05 + 0.00625, rtol=1e-12)
    r = eq10_residuals(q_m, qd_m, q_t, qd_t, tau, 10.0, vxy, gate, w)
    assert r.shape == (T, 58 + 46 + 2 * P)
    np.testing.assert_allclose(np.sum(r * r), terms["total"], rtol=1e-12)  # same sum
    # batched form: a second member with zero errors adds nothing of member 0's
    rb = eq10_residuals(np.stack([q_m, q_t], 1), np.stack([qd_m, qd_t], 1), q_t, qd_t,
                        np.stack([tau, tau], 1), 10.0, np.stack([vxy, vxy], 1),
                        np.stack([gate, gate], 1), w)
    np.testing.assert_allclose(np.sum(rb[:, 0] ** 2), terms["total"], rtol=1e-12)
    np.testing.assert_allclose(np.sum(rb[:, 1] ** 2), terms["effort"] + terms["sliding"],
                               rtol=1e-12)


def test_paper_weights():
    assert PAPER_WEIGHTS["walking"] == (1.0, 1e-2, 1e-2)
    assert PAPER_WEIGHTS["lifting"] == (1.0, 5e-4, 1e-2)


# ---------------------------------------------------------------------------- ID init
def _model_motion(model, contact, t_end, n_phases, seed=1):
    """A motion of the model itself with known springs (n_phases sets) at 60 fps."""
    rng = np.random.default_rng(seed)
    q0 = model.neutral_q() + np.concatenate([[0, 0, 0.0], rng.normal(0, 0.05, 3),
                                             rng.normal(0, 0.2, 23)])
    if contact is None:
        q0[2] += 5.0                     # in the air
    qd0 = np.concatenate([rng.normal(0, 0.3, 6), rng.normal(0, 2.0, 23)])
    fps = 60.0
    t = np.arange(int(round(t_end * fps)) + 1) / fps
    edges = np.linspace(0, t.size, n_phases + 1).round().astype(int)
    table = PhaseTable(edges, fps)
    springs = [SpringParams(rng.uniform(20, 300, NI), rng.normal(0, 0.3, NI),
                            rng.uniform(0.5, 5.0, NI)) for _ in range(n_phases)]
    sim = simulate(model, q0, qd0, t, springs, contact, phase_times=table.boundary_times(),
                   rtol=1e-9, atol=1e-11)
    return sim, table, springs


def test_linear_initialisation_recovers_springs_exactly_from_the_model_itself(zero_g):
    sim, table, springs = _model_motion(zero_g, None, 0.5, 2)
    lab = table.labels()
    qdd = np.stack([state_derivative(zero_g, sim.q[f], sim.qd[f], springs[lab[f]])
                    for f in range(sim.t.size)])
    tau_int, forces, root = inverse_dynamics_torques(zero_g, sim.q, sim.qd, qdd,
                                                     floor_height=-100.0)
    # free flight: the root needs no force and no contact point is loaded
    np.testing.assert_allclose(root, 0.0, atol=1e-7)       # RNEA == ABA to rounding
    assert not forces.any()
    np.testing.assert_allclose(tau_int, sim.joint_torques(), rtol=1e-7, atol=1e-7)
    kappa, rest, damp = springs_from_torques(sim.q, sim.qd, tau_int, table, ridge_angle=0,
                                             ridge_velocity=0)
    for p, sp in enumerate(springs):
        # exact data, 3 unknowns per DOF from 15 frames: recovered to solver precision
        np.testing.assert_allclose(kappa[p], sp.kappa, rtol=1e-5)
        np.testing.assert_allclose(damp[p], sp.damping, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(rest[p], sp.q_rest, atol=1e-5)
    # the default ridge (against unidentifiable stiffness) moves them by about its documented
    # relative amount, (2e-3 rad / std q)^2: at most ~1 % for the least-moving DOF here
    k2, _, _ = springs_from_torques(sim.q, sim.qd, tau_int, table)
    np.testing.assert_allclose(k2, kappa, rtol=2e-2)


def test_linear_initialisation_with_ground_contact(model):
    """Standing on the floor: the torques follow from ID with the simulated contact wrenches;
    the distributed estimate of inverse_dynamics_torques supplies the root forces."""
    contact = ContactParams(5e4, 500, 2000)
    sim, table, springs = _model_motion(model, contact, 0.25, 1, seed=3)
    q = sim.q.copy()
    assert contact_min(model, q) < 0.002        # the feet are on the ground
    lab = table.labels()
    qdd = np.stack([state_derivative(model, sim.q[f], sim.qd[f], springs[lab[f]], contact)
                    for f in range(sim.t.size)])
    cf = sim.contact_forces()
    W = point_wrenches(sim.contact_points(), cf, model.contact_segment)
    tau = inverse_dynamics(model, sim.q, sim.qd, qdd, f_ext=W)
    np.testing.assert_allclose(tau[:, :6], 0.0, atol=1e-6)  # no root forces in the model
    kappa, rest, damp = springs_from_torques(sim.q, sim.qd, tau[:, 6:], table, ridge_angle=0,
                                             ridge_velocity=0)
    np.testing.assert_allclose(kappa[0], springs[0].kappa, rtol=1e-4)
    np.testing.assert_allclose(damp[0], springs[0].damping, rtol=1e-3, atol=1e-3)
    # the contact estimate balances the root: residual small against body weight (736 N)
    _, forces, root = inverse_dynamics_torques(model, sim.q, sim.qd, qdd)
    assert np.abs(root[:, 2]).max() < 0.02 * 736.0
    # the total vertical force is determined by the root: equal to 2 % or 15 N (first frame:
    # the body touches down with a few newtons the 3 cm contact window rounds away)
    np.testing.assert_allclose(forces[..., 2].sum(axis=1), cf[..., 2].sum(axis=1),
                               rtol=0.02, atol=15.0)


def contact_min(model, q):
    from core.physics import contact_positions
    return float(contact_positions(model, q)[..., 2].min())


def test_springs_from_torques_bounds_and_shapes():
    F = 20
    rng = np.random.default_rng(0)
    ph = 2 * np.pi * np.arange(F) / F
    q = 0.2 * np.sin(ph)[:, None] * np.ones(NI)       # q and qd orthogonal, zero mean
    qd = np.cos(ph)[:, None] * np.ones(NI)
    tau = 40.0 * q + 3.0 * qd        # a *negative* stiffness and damping: clipped at 0
    kap, rest, damp = springs_from_torques(q, qd, tau, PhaseTable([0, F], 60.0))
    assert np.all(kap >= 0) and np.all(damp >= 0)
    np.testing.assert_allclose(damp, 0.0, atol=1e-9)
    np.testing.assert_allclose(kap, 0.0, atol=1e-9)
    # a joint that does not move: the ridge keeps kappa small instead of at the upper bound
    qc = np.full((F, NI), 0.3) + 1e-5 * rng.normal(size=(F, NI))
    kap, rest, _ = springs_from_torques(qc, 0 * qd, np.full((F, NI), 12.0),
                                        PhaseTable([0, F], 60.0))
    assert kap.max() < 13.0          # |c| / max_rest_offset = 12 N m/rad, not 3000
    np.testing.assert_allclose(-kap * (qc.mean(0) - rest), 12.0, rtol=1e-3)  # torque kept
    with pytest.raises(ShapeError):
        springs_from_torques(q, qd, tau[:, :5], PhaseTable([0, F], 60.0))
    with pytest.raises(InvalidValueError, match="covers frames 0..18"):
        springs_from_torques(q, qd, tau, PhaseTable([0, F - 1], 60.0))


# ---------------------------------------------------------------------------- phases
def test_phase_table_validation_names_the_phase():
    with pytest.raises(InvalidValueError, match="start at frame 0"):
        PhaseTable([2, 10, 20], 60.0)
    with pytest.raises(InvalidValueError, match="phase 1 is empty"):
        PhaseTable([0, 10, 10, 20], 60.0)
    with pytest.raises(InvalidValueError, match="the clip has 25 frames"):
        check_phase_table([0, 10, 20], 25, 60.0)
    with pytest.raises(InvalidValueError, match="phase 1 has 1 frame"):
        check_phase_table([0, 10, 11, 25], 25, 60.0)
    with pytest.raises(InvalidValueError, match="30.0 fps"):
        check_phase_table(PhaseTable([0, 25], 30.0), 25, 60.0)
    t = check_phase_table([0, 10, 25], 25, 60.0)
    np.testing.assert_array_equal(t.labels()[[0, 9, 10, 24]], [0, 0, 1, 1])
    np.testing.assert_allclose(t.boundary_times(), [10 / 60.0])


def test_walking_cycle_gets_the_four_gait_phases():
    m = Motion3D.load_npz(WALK)
    a, b = gait_cycles(m, "l")[0]
    clip = m.frames(a, b)
    t = phase_table(clip.n_frames, clip.fps, motion=clip, category="walking")
    assert t.method == "gait-events"
    assert t.n_phases == 4
    ev = gait_events(clip)
    kinds = [(side, kind) for _, side, kind in ev]
    # a left cycle: right toe off, right strike, left toe off, (left strike at the end)
    assert kinds[:3] == [("r", "off"), ("r", "strike"), ("l", "off")]
    d = t.lengths() / clip.fps
    assert 0.05 < d[0] < 0.25 and d[1] > 0.3     # double support short, single stance long


def test_lifting_phases_from_the_clips_principal_components():
    m = Motion3D.load_npz(LIFT)
    t = phase_table(m.n_frames, m.fps, motion=m, category="lifting")
    assert t.method == "pca" and t.n_phases >= 2
    c = pca_coefficients(m)
    assert c.shape == (m.n_frames, 2)
    # the first boundary is an extremum of one of the two coefficients
    b = t.boundaries[0]
    assert any((c[b, k] - c[b - 1, k]) * (c[b + 1, k] - c[b, k]) <= 0 for k in range(2))


def test_phase_table_rules_and_fallback():
    C = np.column_stack([np.sin(np.linspace(0, 2 * np.pi, 60)), np.zeros(60)])
    t = phase_table(60, 30.0, coefficients=C)
    assert t.method == "coefficients"
    np.testing.assert_array_equal(t.boundaries, [np.argmax(C[:, 0]), np.argmin(C[:, 0])])
    t = phase_table(60, 30.0, coefficients=np.zeros((60, 2)))
    assert t.method == "coefficients-fallback" and t.n_phases == 2
    assert phase_table(60, 30.0).method == "equal"
    assert phase_table(3, 30.0).n_phases == 1
    with pytest.raises(ShapeError):
        phase_table(60, 30.0, coefficients=np.zeros((59, 2)))
    with pytest.raises(InvalidValueError, match="category"):
        phase_table(60, 30.0, category="running")


# ---------------------------------------------------------------------------- fit_motion input
def test_fit_motion_bad_input(zero_g):
    q = np.tile(zero_g.neutral_q(), (20, 1))
    with pytest.raises(ShapeError, match=r"\(F, 29\)"):
        fit_motion(zero_g, q[:, :28], 60.0)
    with pytest.raises(InvalidValueError, match="fps"):
        fit_motion(zero_g, q)
    bad = q.copy()
    bad[7, 12] = np.nan
    with pytest.raises(InvalidValueError, match="NaN") as e:
        fit_motion(zero_g, bad, 60.0)
    assert e.value.frame == 7 and e.value.joint == sk.DOF_NAMES[12]
    with pytest.raises(InvalidValueError, match="category"):
        fit_motion(zero_g, q, 60.0, category="running")
    with pytest.raises(InvalidValueError, match="weights"):
        fit_motion(zero_g, q, 60.0, weights=(1, -1, 0))
    with pytest.raises(InvalidValueError, match="covers frames 0..18"):
        fit_motion(zero_g, q, 60.0, phases=[0, 10, 19])
    with pytest.raises(InvalidValueError, match="'lifting' motions"):
        fit_motion(zero_g, q, 60.0, phases=[0, 10, 20], theta0=_theta(2, "lifting"))
    with pytest.raises(InvalidValueError, match="method"):
        fit_motion(zero_g, q, 60.0, method="newton")
    with pytest.raises(InvalidValueError, match="tracking"):
        fit_motion(zero_g, q, 60.0, tracking="markers")
    with pytest.raises(InvalidValueError, match="tracking_sigma"):
        fit_motion(zero_g, q, 60.0, tracking="joints", tracking_sigma=0.0)


def test_joint_tracking_metric_is_the_joint_position_error_to_first_order(model):
    # |A_q dq|^2 = sum_j |p_j(q + dq) - p_j(q)|^2 / sigma^2 + the ridge, to first order in dq;
    # |A_qd dqd|^2 the same for velocities times tau_v^2 (FK of q + dqd * eps, exact linear map)
    from core.physics import joint_positions
    from core.physics.fit import tracking_metric
    rng = np.random.default_rng(5)
    q = np.tile(model.neutral_q(), (3, 1)) + rng.normal(0, 0.3, (3, 29))
    sigma, tau_v, ridge = 0.03, 0.1, 0.05
    Aq, Aqd = tracking_metric(model, q, sigma, tau_v, ridge)
    assert Aq.shape == (3, 63 + 29, 29)
    np.testing.assert_allclose(Aqd, tau_v * Aq)
    dq = rng.normal(0, 1e-6, (3, 29))
    dp = joint_positions(model, q + dq) - joint_positions(model, q)
    want = np.sum(dp ** 2, axis=(1, 2)) / sigma ** 2 + (ridge / sigma) ** 2 * np.sum(dq ** 2, 1)
    got = np.sum(np.einsum("trj,tj->tr", Aq, dq) ** 2, axis=1)
    np.testing.assert_allclose(got, want, rtol=1e-4)
    # a root translation of 1 cm moves all 21 joints by 1 cm: 21 (1/3)^2 + the ridge
    d = np.zeros((3, 29))
    d[:, 1] = 0.01
    np.testing.assert_allclose(np.sum(np.einsum("trj,tj->tr", Aq, d) ** 2, axis=1),
                               21 * (0.01 / sigma) ** 2 + (ridge / sigma * 0.01) ** 2)
    # eq10 with the metric = the metric applied to the state errors
    w = (1.0, 0.0, 0.0)
    z = np.zeros((3, 23))
    r = eq10_residuals(q + d, q * 0, q, q * 0, z, 60.0, np.zeros((3, 8, 2)), np.zeros((3, 8)),
                       w, metric=(Aq, Aqd))
    terms = eq10_terms(q + d, q * 0, q, q * 0, z, 60.0, np.zeros((3, 8, 2)), np.zeros((3, 8)),
                       w, metric=(Aq, Aqd))
    assert np.isclose(np.sum(r ** 2), terms["tracking"])
    assert np.isclose(terms["tracking"], 21 * (0.01 / sigma) ** 2 + (ridge / sigma * 0.01) ** 2)


def test_fit_motion_can_be_cancelled_and_reports_progress(zero_g):
    from core.errors import CancelledError
    rng = np.random.default_rng(2)
    q = np.tile(zero_g.neutral_q(), (8, 1)) + rng.normal(0, 0.01, (8, 29))
    seen = []
    with pytest.raises(CancelledError):
        fit_motion(zero_g, q, 60.0, floor_height=-100.0, phases=[0, 8],
                   progress=lambda f, m: seen.append((f, m)), should_cancel=lambda: True)
    assert seen and seen[0][0] == 0.0 and all(0.0 <= f <= 1.0 for f, _ in seen)


def test_gauss_newton_survives_trial_points_the_integrator_gives_up_on():
    # a quadratic whose trial simulations fail (SolverError: the step size collapsed) beyond
    # |x| = 0.5: the optimiser treats them as rejected steps and still improves, and a failing
    # linearisation ends it at the best point so far instead of raising
    from core.errors import SolverError
    from core.physics.fit import _gauss_newton
    target = np.array([0.3, -0.2])

    class Prob:
        fail_jacobian = False

        def run(self, X, *a):
            if np.abs(X).max() > 0.5:
                raise SolverError("step size fell below 1e-06 s (worst batch member 0)")
            return (X - target, None, None, np.ones(len(X), bool))

    prob = Prob()

    def jacobian(x):
        if prob.fail_jacobian:
            raise SolverError("step size fell below 1e-06 s")
        return np.eye(2), x - target

    x0 = np.zeros(2)
    f0 = float(target @ target)
    lo, hi = np.full(2, -5.0), np.full(2, 5.0)
    x, f = _gauss_newton(prob, lambda v: v, jacobian, x0, f0, lo, hi, 20, None, None, None,
                         None)
    assert f < 1e-3 * f0 and np.allclose(x, target, atol=0.03)
    prob.fail_jacobian = True
    x, f = _gauss_newton(prob, lambda v: v, jacobian, x0, f0, lo, hi, 20, None, None, None,
                         None)
    assert f == f0 and np.array_equal(x, x0)
