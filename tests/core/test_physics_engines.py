"""The four evaluation paths of the equations of motion agree with each other and with TMT.

``core.physics`` evaluates one state with ``_single`` (fewest numpy calls), a few states with
``_small`` (the same arrangement with a batch axis) or ``_engine`` (batch-first arrays; CRBA or
ABA) and batches with ``_batch`` (batch-last arrays, ABA).  Every path is checked against the
paper's TMT formulation (Eq. 9, ``core.physics.tmt``) with contact forces computed
independently from the contact-point Jacobians, on models whose segment inertias are not
diagonal and whose contact points are not grouped by foot (the less-used branches of the
engines), and on batch sizes on both sides of the thresholds.
"""
import dataclasses

import numpy as np
import pytest

from core.physics import (BodyModel, ContactParams, SpringParams, Workspace, contact_positions,
                          dopri5, forward_dynamics, forward_kinematics, joint_positions,
                          point_jacobian, simulate, tmt_forward_dynamics)
from core.physics import _batch, _engine, _single, _small
from core.physics.simulate import _state_rhs, energy
from tests.core.test_physics_model import LENGTHS


def _rot(rng):
    a = rng.normal(size=3)
    a /= np.linalg.norm(a)
    t = rng.uniform(0.3, 2.5)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


@pytest.fixture(scope="module")
def models():
    base = BodyModel.from_segment_lengths(LENGTHS, 75.0)
    rng = np.random.default_rng(3)
    # rotated (non-diagonal) segment inertias
    I = np.array([R @ Ii @ R.T for R, Ii in zip((_rot(rng) for _ in range(13)), base.inertia)])
    rotated = dataclasses.replace(base, inertia=I)
    # contact points interleaved between the feet (not grouped by segment)
    order = np.array([0, 4, 1, 5, 2, 6, 3, 7])
    mixed = dataclasses.replace(base, contact_names=tuple(np.array(base.contact_names)[order]),
                                contact_segment=base.contact_segment[order],
                                contact_local=base.contact_local[order])
    return {"template": base, "rotated": rotated, "mixed": mixed}


def _states(model, B, seed):
    rng = np.random.default_rng(seed)
    q = model.neutral_q() + rng.normal(0, 0.4, (B, 29))
    q[:, 3:6] *= 0.3
    # lowest contact point 5 mm below the floor: contact active
    q[:, 2] -= contact_positions(model, q)[..., 2].min(axis=1) + 0.005
    qd = rng.normal(0, 1.0, (B, 29))
    return q, qd


def _reference(model, q, qd, springs, contact):
    """TMT forward dynamics with springs and independently computed contact forces."""
    kin = forward_kinematics(model, q)
    pts = contact_positions(model, q)
    Jc = point_jacobian(model, kin, model.contact_segment, pts)
    vel = np.einsum("bpic,bc->bpi", Jc, qd)
    F = contact.forces(pts, vel)
    tau = springs.torques(q, qd)
    return tmt_forward_dynamics(model, q, qd, tau, contact_forces=F), F


SPRINGS = SpringParams(kappa=np.linspace(50, 400, 23), q_rest=0.1, damping=np.linspace(1, 5, 23))
CONTACT = ContactParams(kappa_v=3e4, d_v=300.0, d_h=200.0)


@pytest.mark.parametrize("name", ["template", "rotated", "mixed"])
@pytest.mark.parametrize("B", [1, 5, 40])
def test_every_path_equals_tmt(models, name, B):
    model = models[name]
    q, qd = _states(model, B, seed=B)
    ref, F = _reference(model, q, qd, SPRINGS, CONTACT)
    assert np.abs(F[..., 2]).max() > 10          # contact does act
    y = np.concatenate([q, qd], axis=1)
    md = _engine.model_data(model)
    sp = _engine.Springs(SPRINGS)
    scale = np.abs(ref).max()
    # accelerations up to ~1e3-1e4; the paths differ from TMT's dense solve by rounding
    tol = dict(rtol=0, atol=1e-9 * scale)
    # dispatching right-hand side (single / batch-first / batch-last by B)
    np.testing.assert_allclose(_state_rhs(model, SPRINGS, CONTACT)(0.0, y)[:, 29:], ref, **tol)
    # the batch-last engine at any B
    qdd_b, _ = _batch.rhs(_batch.batch_data(md), _batch.Springs(sp), CONTACT, y)
    np.testing.assert_allclose(qdd_b.T, ref, **tol)
    # the batch-first engine, both algorithms
    st = _engine.state(md, q, qd)
    _, fe, fs = _engine.contact_wrenches(md, st, CONTACT)
    tau_s = sp.torques(st)
    np.testing.assert_allclose(_engine.crba(md, st, tau_s, fe, f_seg=fs), ref, **tol)
    np.testing.assert_allclose(_engine.aba(md, st, tau_s, fe, f_seg=fs), ref, **tol)
    # the single-state path, member by member
    one = _single.Single(md)
    for b in range(min(B, 3)):
        np.testing.assert_allclose(one(y[b], sp, CONTACT), ref[b], **tol)
    # the few-state path at any B, twice (its buffers are reused)
    few = _small.Small(md, B)
    np.testing.assert_allclose(few(y, sp, CONTACT), ref, **tol)
    np.testing.assert_allclose(few(y[::-1].copy(), sp, CONTACT), ref[::-1], **tol)


@pytest.mark.parametrize("B", [1, 3, 30])
def test_batched_spring_parameters_and_root_forces(models, B):
    model = models["rotated"]
    q, qd = _states(model, B, seed=11)
    rng = np.random.default_rng(12)
    springs = SpringParams(kappa=rng.uniform(50, 500, (B, 23)), q_rest=rng.normal(0, .2, (B, 23)),
                           damping=rng.uniform(0, 5, (B, 23)))
    contact = ContactParams(kappa_v=rng.uniform(1e4, 5e4, B), d_v=rng.uniform(100, 500, B),
                            d_h=rng.uniform(100, 500, B))
    ref, _ = _reference(model, q, qd, springs, contact)
    y = np.concatenate([q, qd], axis=1)
    got = _state_rhs(model, springs, contact)(0.0, y)[:, 29:]
    # per-member parameters broadcast over the batch axis in every layout (rounding only)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    # generalised forces on all 29 DOFs, root included, and arbitrary wrenches
    tau = rng.normal(0, 20, (B, 29))
    f_ext = rng.normal(0, 50, (B, 13, 6))                  # wrenches about the origin
    ref2 = tmt_forward_dynamics(model, q, qd, tau + _wrench_forces(model, q, f_ext))
    got2 = forward_dynamics(model, q, qd, tau, f_ext)
    np.testing.assert_allclose(got2, ref2, rtol=0, atol=1e-9 * np.abs(ref2).max())


def _wrench_forces(model, q, f_ext):
    """Generalised forces of wrenches about the origin, sum_s J_s^T f_s, with the spatial
    Jacobian columns S_k = [a_k; p_k x a_k] built here from the kinematics (np.cross)."""
    kin = forward_kinematics(model, q)
    S = np.zeros(q.shape + (6,))
    S[:, 0:3, 3:] = np.eye(3)
    rot = model.topology.rot_dofs
    S[:, rot, :3] = kin.rot_axis
    S[:, rot, 3:] = np.cross(kin.rot_point, kin.rot_axis)
    anc = model.topology.anc_dof.astype(float)            # (13, 29): DOF k moves segment s
    return np.einsum("sk,bkj,bsj->bk", anc, S, f_ext)


def test_angles_near_pi_in_both_layouts(models):
    # the batch-last layout builds rotations from tan(angle / 2): check it at +-pi
    model = models["template"]
    B = 24
    q = np.zeros((B, 29))
    q[:, 2] = 1.0
    q[:, 3:] = np.linspace(-np.pi, np.pi, B)[:, None] * np.linspace(-1, 1, 26)[None, :]
    q[0, 3:] = np.pi
    q[1, 3:] = -np.pi
    big = forward_kinematics(model, q)                      # batch-last engine
    small = forward_kinematics(model, q[:3])                # batch-first engine (cos, sin)
    for name in ("R", "R_parent", "origin", "com", "rot_axis", "rot_point"):
        # different trigonometric routes to the same rotations: rounding only
        np.testing.assert_allclose(getattr(big, name)[:3], getattr(small, name), atol=2e-14)
    R = big.R
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-13)           # orthonormal to rounding

    # the few-state path takes the half-angle tangent too (more than TAN_MIN angles): its
    # accelerations equal the single-state path's (cos, sin) member by member
    md = _engine.model_data(model)
    sp = _engine.Springs(SPRINGS)
    y = np.concatenate([q, np.random.default_rng(8).normal(0, 1.0, (B, 29))], axis=1)
    assert y.shape[0] * 39 > _engine.TAN_MIN
    got = _small.Small(md, B)(y, sp, None)
    one = _single.Single(md)
    ref = np.stack([one(y[b], sp, None) for b in range(B)])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_workspace_is_the_same_in_both_layouts(models):
    model = models["mixed"]
    q, qd = _states(model, 20, seed=5)
    tau = np.random.default_rng(6).normal(0, 10, (20, 29))
    big = Workspace(model).update(q, qd)                   # 20 >= threshold: batch-last
    small = Workspace(model).update(q[:4], qd[:4])         # batch-first
    assert isinstance(big.state, _batch.BState) and isinstance(small.state, _engine.State)
    seg, pos = model.contact_segment, big.contact_positions()
    pairs = [(big.contact_positions()[:4], small.contact_positions()),
             (big.joint_positions()[:4], small.joint_positions()),
             (big.point_velocities(seg, pos)[:4], small.point_velocities(seg, pos[:4])),
             (big.mass_matrix()[:4], small.mass_matrix()),
             (big.forward_dynamics(tau)[:4], small.forward_dynamics(tau[:4])),
             (big.kin.R[:4], small.kin.R), (big.spatial.I6[:4], small.spatial.I6),
             (big.spatial.S[:4], small.spatial.S), (big.spatial.c[:4], small.spatial.c)]
    for a, b in pairs:
        # same quantities by two layouts: rounding of values up to ~1e3
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(joint_positions(model, q[:4]), small.joint_positions(), atol=1e-14)


@pytest.mark.parametrize("B", [1, 3, 20])
def test_checks_reuse_the_last_evaluation(models, B):
    model = models["template"]
    q, qd = _states(model, B, seed=8)
    y = np.concatenate([q, qd], axis=1)
    rhs = _state_rhs(model, SPRINGS, CONTACT)
    rhs(0.0, y)
    e_fresh = energy(model, q, qd, SPRINGS)
    # reused state and a fresh evaluation: the same numbers (rounding)
    np.testing.assert_allclose(rhs.energy(y), e_fresh, rtol=1e-12)
    np.testing.assert_allclose(rhs.contact_heights(y), contact_positions(model, q)[..., 2],
                               atol=1e-14)
    other = y + 0.01
    np.testing.assert_allclose(rhs.energy(other), energy(model, other[:, :29], other[:, 29:],
                                                         SPRINGS), rtol=1e-12)


@pytest.mark.parametrize("beta", [0.0, 0.04])
def test_step_size_controllers_meet_the_tolerance(beta):
    w = np.array([[1.0], [4.0]])

    def f(t, y):
        return np.concatenate([y[:, 1:2], -(w ** 2) * y[:, 0:1]], axis=1)

    t = np.linspace(0, 3, 31)
    Y = dopri5(f, 0.0, np.array([[1.0, 0.0], [0.0, 4.0]]), t, rtol=1e-9, atol=1e-11,
               pi_beta=beta)
    exact = np.stack([np.stack([np.cos(t), -np.sin(t)], 1),
                      np.stack([np.sin(4 * t), 4 * np.cos(4 * t)], 1)], axis=1)
    # 1e-9 tolerance over 2 periods of the fast member: global error far below 1e-6
    np.testing.assert_allclose(Y, exact, atol=1e-6)


def test_batch_layout_simulation_equals_single_simulations(models):
    model = models["template"]
    B = 13                                                  # batch-last engine
    rng = np.random.default_rng(9)
    q0 = np.tile(model.neutral_q(), (B, 1))
    q0[:, 6:] += rng.normal(0, 0.05, (B, 23))
    q0[:, 2] += 0.01
    t = np.linspace(0, 0.1, 6)
    springs = SpringParams(kappa=800.0, q_rest=0.0, damping=5.0)
    batch = simulate(model, q0, np.zeros((B, 29)), t, springs, CONTACT, rtol=1e-7, atol=1e-9)
    for b in (0, 7):
        one = simulate(model, q0[b], np.zeros(29), t, springs, CONTACT, rtol=1e-7, atol=1e-9)
        # shared vs own step sequences, both at 1e-7: states agree to ~1e-6
        np.testing.assert_allclose(batch.q[:, b], one.q, atol=1e-5)
