"""Our equations of motion against Pinocchio (an independent, compiled rigid-body library).

The same body is built as a Pinocchio model (``tools/pinocchio_ref.py``: same q, v, axes,
offsets, masses, COMs, inertias, gravity).  ABA, the mass matrix (CRBA) and inverse dynamics
(RNEA) must agree to rounding, and so must the whole simulation right-hand side (springs of
Eq. 7 + the contact of Eq. 8 + gravity), with the contact points' positions, velocities and
Jacobians taken from Pinocchio's own frames.

``pin`` is in requirements-dev.txt; the full suite (``scripts/test.sh``, CI) fails without it.
"""
import os

import numpy as np
import pytest

from core.physics import (BodyModel, ContactParams, SpringParams, contact_positions,
                          forward_dynamics, inverse_dynamics, mass_matrix, state_derivative)

if os.environ.get("MONOKINETICS_REQUIRE_BPY") == "1":
    import pinocchio as pin                       # the full suite: a missing pin is a failure
else:
    pin = pytest.importorskip("pinocchio")

from tools.pinocchio_ref import add_contact_frames, pinocchio_model  # noqa: E402


@pytest.fixture(scope="module")
def body():
    # a real subject's proportions: bone lengths and segment shapes of a CMU walk
    from pathlib import Path
    from core.io import read_motion
    root = Path(__file__).resolve().parents[2]
    motion = read_motion(root / "sample_data" / "mocap" / "walking" / "07_01.npz")
    return BodyModel.from_motion(motion, body_mass=68.0)


@pytest.fixture(scope="module")
def pmodel(body):
    return pinocchio_model(body)


def _states(n, seed):
    rng = np.random.default_rng(seed)
    q = rng.normal(0, 0.6, (n, 29))
    q[:, :3] += [0.3, -0.2, 1.0]
    return q, rng.normal(0, 1.5, (n, 29)), rng.normal(0, 30.0, (n, 29))


def test_aba_matches_pinocchio_single_and_batched(body, pmodel):
    m, d = pmodel
    q, qd, tau = _states(40, 1)
    ref = np.stack([pin.aba(m, d, q[i], qd[i], tau[i]).copy() for i in range(len(q))])
    scale = np.abs(ref).max()
    for B in (1, 3, 40):                       # CRBA path for few states, ABA for batches
        ours = forward_dynamics(body, q[:B], qd[:B], tau[:B])
        np.testing.assert_allclose(ours, ref[:B], rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(forward_dynamics(body, q[5], qd[5], tau[5]), ref[5],
                               rtol=0, atol=1e-10 * scale)


def test_mass_matrix_and_inverse_dynamics_match_pinocchio(body, pmodel):
    m, d = pmodel
    q, qd, _ = _states(8, 2)
    qdd = np.random.default_rng(3).normal(0, 2.0, (8, 29))
    M = mass_matrix(body, q)
    tau = inverse_dynamics(body, q, qd, qdd)
    for i in range(len(q)):
        Mp = pin.crba(m, d, q[i])
        Mp = np.triu(Mp) + np.triu(Mp, 1).T              # Pinocchio fills the upper triangle
        np.testing.assert_allclose(M[i], Mp, rtol=0, atol=1e-11 * np.abs(Mp).max())
        tp = pin.rnea(m, d, q[i], qd[i], qdd[i])
        np.testing.assert_allclose(tau[i], tp, rtol=0, atol=1e-10 * np.abs(tp).max())


def test_simulation_rhs_with_springs_and_contact_matches_pinocchio(body, pmodel):
    m, d = pmodel
    ids = add_contact_frames(m, body)                 # contact points as Pinocchio frames
    d = m.createData()
    rng = np.random.default_rng(4)
    springs = SpringParams(kappa=rng.uniform(0, 200, 23), q_rest=rng.normal(0, 0.3, 23),
                           damping=rng.uniform(0, 5, 23))
    contact = ContactParams(kappa_v=4e4, d_v=400.0, d_h=300.0, floor_height=0.0)
    checked_contact = 0
    for i in range(12):
        q = body.neutral_q()
        q[6:] += rng.normal(0, 0.25, 23)
        q[3:6] += rng.normal(0, 0.1, 3)
        q[2] -= contact_positions(body, q)[:, 2].min() + rng.uniform(-0.004, 0.01)
        qd = rng.normal(0, 0.8, 29)
        ours = state_derivative(body, q, qd, springs, contact)
        pin.forwardKinematics(m, d, q, qd)
        pin.updateFramePlacements(m, d)
        pos = np.stack([d.oMf[f].translation.copy() for f in ids])
        vel = np.stack([pin.getFrameVelocity(m, d, f, pin.LOCAL_WORLD_ALIGNED).linear.copy()
                        for f in ids])
        np.testing.assert_allclose(pos, contact_positions(body, q), atol=1e-12)
        F = contact.forces(pos[None], vel[None])[0]                       # Eq. 8, (P, 3)
        checked_contact += int(np.any(F[:, 2] > 1.0))
        tau = springs.torques(q[None], qd[None])[0]
        pin.computeJointJacobians(m, d, q)
        for f, Fc in zip(ids, F):
            J = pin.getFrameJacobian(m, d, f, pin.LOCAL_WORLD_ALIGNED)[:3]
            tau = tau + J.T @ Fc
        ref = pin.aba(m, d, q, qd, tau)
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    assert checked_contact >= 6            # most states really press on the ground
