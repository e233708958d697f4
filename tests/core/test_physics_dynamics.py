"""Equations of motion: TMT (Eq. 9) vs ABA vs recursive Newton-Euler vs kinetic energy."""
import numpy as np
import pytest

from core.errors import InvalidValueError, ShapeError
from core.physics import (BodyModel, ContactParams, SpringParams, contact_positions,
                          forward_dynamics, inverse_dynamics, kinetic_energy, mass_matrix,
                          momentum, point_wrenches, state_derivative, tmt_forward_dynamics,
                          tmt_terms)
from core.physics.kinematics import forward_kinematics
from tests.core.test_physics_model import LENGTHS


@pytest.fixture(scope="module")
def model():
    return BodyModel.from_segment_lengths(LENGTHS, 75.0)


def _states(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(0, 0.5, (n, 29))
    q[:, :3] += [0.3, -0.2, 1.0]
    qd = rng.normal(0, 1.0, (n, 29))
    return q, qd


def test_mass_matrix_symmetric_positive_definite(model):
    q, _ = _states(6)
    M = mass_matrix(model, q)
    assert M.shape == (6, 29, 29)
    np.testing.assert_allclose(M, np.swapaxes(M, 1, 2), atol=1e-13)  # symmetric to rounding
    assert np.linalg.eigvalsh(M).min() > 1e-4
    # the translational block is the total mass times identity (exact up to rounding)
    np.testing.assert_allclose(M[:, :3, :3], np.broadcast_to(75.0 * np.eye(3), (6, 3, 3)),
                               rtol=1e-12, atol=1e-12)


def test_mass_matrix_equals_kinetic_energy_hessian(model):
    # T(q, qd) = 1/2 qd^T M qd is exactly quadratic in qd: polarisation gives M exactly,
    # from an energy computed by a different route (spatial twists, not Jacobians)
    q, _ = _states(1, seed=5)
    q = q[0]
    I = np.eye(29)
    T = np.array([kinetic_energy(model, q, I[i]) for i in range(29)])
    M = mass_matrix(model, q)
    for i in range(29):
        for j in range(i, 29):
            Tij = kinetic_energy(model, q, I[i] + I[j])
            m_ij = Tij - T[i] - T[j] if i != j else 2 * T[i]
            # rounding of sums of ~1e2 terms of size <= 1e2
            np.testing.assert_allclose(m_ij, M[i, j], atol=1e-10, rtol=1e-10)


def test_rnea_equals_tmt_mass_matrix_plus_bias(model):
    q, qd = _states(5, seed=1)
    qdd = np.random.default_rng(2).normal(0, 2, (5, 29))
    Mg, h = tmt_terms(model, q, qd)
    tau = inverse_dynamics(model, q, qd, qdd)
    # ID(q, qd, qdd) = M qdd - h; magnitudes ~1e3 N, rounding ~1e-12 relative
    np.testing.assert_allclose(tau, (Mg @ qdd[..., None])[..., 0] - h, atol=1e-8)
    # ID(q, qd, 0) is the bias (gravity + convective)
    np.testing.assert_allclose(inverse_dynamics(model, q, qd, np.zeros_like(q)), -h, atol=1e-8)


def test_forward_of_inverse_dynamics_roundtrip(model):
    q, qd = _states(7, seed=3)
    qdd = np.random.default_rng(4).normal(0, 3, (7, 29))
    tau = inverse_dynamics(model, q, qd, qdd)   # includes root forces
    np.testing.assert_allclose(forward_dynamics(model, q, qd, tau), qdd, atol=1e-8)
    np.testing.assert_allclose(tmt_forward_dynamics(model, q, qd, tau), qdd, atol=1e-8)
    # single state without batch axis
    np.testing.assert_allclose(forward_dynamics(model, q[0], qd[0], tau[0]), qdd[0], atol=1e-8)


def test_aba_equals_tmt_with_springs_and_contact(model):
    q, qd = _states(6, seed=7)
    q[:, 2] = 0.85           # feet near and below the floor: contact active for some points
    q[:, 3:] *= 0.3
    springs = SpringParams(kappa=np.linspace(50, 400, 23), q_rest=0.1, damping=3.0)
    contact = ContactParams(kappa_v=3e4, d_v=300, d_h=200)
    qdd = state_derivative(model, q, qd, springs, contact)
    # contact forces computed independently from the contact-point Jacobians
    kin = forward_kinematics(model, q)
    pts = contact_positions(model, q)
    from core.physics import point_jacobian
    Jc = point_jacobian(model, kin, model.contact_segment, pts)
    vel = np.einsum("bpic,bc->bpi", Jc, qd)
    F = contact.forces(pts, vel)
    assert np.abs(F[..., 2]).max() > 10  # the test does exercise contact
    tau = springs.torques(q, qd)
    ref = tmt_forward_dynamics(model, q, qd, tau, contact_forces=F)
    # both ~1e2-1e3 rad/s^2 in magnitude; dense solve rounding ~1e-12 relative
    np.testing.assert_allclose(qdd, ref, rtol=1e-8, atol=1e-7)


@pytest.mark.parametrize("B", [2, 40])
def test_aba_and_crba_each_equal_tmt(model, B):
    # B = 40 also exercises the large-array code paths (strided cross products)
    from core.physics.dynamics import aba, crba, spatial_state
    from core.physics.kinematics import forward_kinematics as fk
    q, qd = _states(B, seed=21)
    rng = np.random.default_rng(22)
    tau = rng.normal(0, 10, (B, 29))            # with root forces
    F = rng.normal(0, 100, (B, model.n_contacts, 3))
    kin = fk(model, q)
    pts = contact_positions(model, q)
    f_ext = point_wrenches(pts, F, model.contact_segment)
    sp = spatial_state(model, kin, qd)
    ref = tmt_forward_dynamics(model, q, qd, tau, contact_forces=F)
    # accelerations up to ~1e4 rad/s^2 for random states; dense-solve rounding ~1e-12 relative
    scale = np.abs(ref).max()
    np.testing.assert_allclose(aba(model, sp, tau, f_ext), ref, atol=1e-9 * scale)
    np.testing.assert_allclose(crba(model, sp, tau, f_ext), ref, atol=1e-9 * scale)
    np.testing.assert_allclose(forward_dynamics(model, q, qd, tau, f_ext), ref,
                               atol=1e-9 * scale)


def test_point_wrenches_match_jacobian_transpose(model):
    q, qd = _states(3, seed=9)
    kin = forward_kinematics(model, q)
    pts = contact_positions(model, q)
    F = np.random.default_rng(1).normal(0, 50, pts.shape)
    from core.physics import point_jacobian
    Jc = point_jacobian(model, kin, model.contact_segment, pts)
    gen = np.einsum("bpic,bpi->bc", Jc, F)
    f_ext = point_wrenches(pts, F, model.contact_segment)
    # tau = -ID(with external wrench) + ID(without) is the generalised external force
    zero = np.zeros_like(q)
    gen2 = inverse_dynamics(model, q, qd, zero) - inverse_dynamics(model, q, qd, zero, f_ext)
    np.testing.assert_allclose(gen2, gen, atol=1e-9)


def test_no_gravity_free_body_conserves_momentum_rate(model):
    # without gravity and external forces, d/dt of the linear momentum is zero:
    # total mass times COM acceleration from FD must vanish
    m0 = BodyModel.from_segment_lengths(LENGTHS, 75.0, gravity=(0, 0, 0))
    q, qd = _states(4, seed=11)
    tau = np.zeros_like(q)
    tau[:, 6:] = np.random.default_rng(0).normal(0, 20, (4, 23))  # internal torques only
    qdd = forward_dynamics(m0, q, qd, tau)
    eps = 1e-6
    P1, L1 = momentum(m0, q + eps * qd + 0.5 * eps ** 2 * qdd, qd + eps * qdd)
    P0, L0 = momentum(m0, q - eps * qd + 0.5 * eps ** 2 * qdd, qd - eps * qdd)
    # central difference of momenta ~1e2 kg m/s: truncation O(eps^2 * 1e3), rounding 1e-8
    np.testing.assert_allclose((P1 - P0) / (2 * eps), 0.0, atol=2e-3)
    np.testing.assert_allclose((L1 - L0) / (2 * eps), 0.0, atol=2e-3)


def test_bad_shapes_and_values(model):
    with pytest.raises(ShapeError, match="qd"):
        forward_dynamics(model, np.zeros(29), np.zeros(28))
    with pytest.raises(ShapeError, match="same shape"):
        forward_dynamics(model, np.zeros((2, 29)), np.zeros((3, 29)))
    with pytest.raises(ShapeError, match="f_ext"):
        forward_dynamics(model, np.zeros(29), np.zeros(29), f_ext=np.zeros((12, 6)))
    # internal DOF 4 is model DOF 10, the neck's lateral bending
    with pytest.raises(InvalidValueError, match=r"'head.lateral_bending'.*kappa\[4\]"):
        SpringParams(kappa=[1.0] * 4 + [-1.0] + [1.0] * 18, q_rest=0, damping=0)
    with pytest.raises(InvalidValueError, match="damping"):
        SpringParams(kappa=1.0, q_rest=0, damping=-0.1)
    with pytest.raises(ShapeError, match=r"\(23,\)"):
        SpringParams(kappa=np.ones(29), q_rest=0, damping=0)
    with pytest.raises(InvalidValueError, match="kappa_v"):
        ContactParams(kappa_v=-1.0)


def test_workspace_reuses_one_kinematics_pass(model):
    from core.physics import Workspace, joint_positions
    q, qd = _states(3, seed=13)
    ws = Workspace(model).update(q, qd)
    np.testing.assert_allclose(ws.joint_positions(), joint_positions(model, q), atol=1e-14)
    # composite-rigid-body mass matrix == TMT J^T M J (rounding of ~1e2-sized entries)
    np.testing.assert_allclose(ws.mass_matrix(), mass_matrix(model, q), atol=1e-10)
    tau = np.zeros_like(q)
    np.testing.assert_allclose(ws.forward_dynamics(tau), forward_dynamics(model, q, qd, tau),
                               atol=1e-12)
    with pytest.raises(ShapeError, match="needs velocities"):
        Workspace(model).update(q).mass_matrix()
