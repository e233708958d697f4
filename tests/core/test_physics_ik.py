"""Inverse kinematics: IK(FK(q)) == q, real CMU walking, bad input."""
from pathlib import Path

import numpy as np
import pytest

from core import skeleton as sk
from core.errors import InvalidValueError, ShapeError, UnknownJointError
from core.physics import (BodyModel, euler_zxy, forward_kinematics, inverse_kinematics,
                          joint_positions, segment_shapes, template_pose)
from core.types import Motion3D
from tests.core.test_physics_model import LENGTHS

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def model():
    return BodyModel.from_segment_lengths(LENGTHS, 75.0)


def _synthetic_q(F=25, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, F)
    q = np.zeros((F, 29))
    q[:, 0] = 1.2 * t
    q[:, 2] = 0.9
    q[:, 3] = 0.4 + 0.3 * t
    q[:, 4] = 0.1 * np.sin(3 * t)
    q[:, 6:] = 0.3 * np.sin(2 * np.pi * t[:, None] * rng.uniform(0.5, 1.5, 23)
                            + rng.uniform(0, 6, 23))
    for name in ("l_forearm.flexion", "r_forearm.flexion", "l_shank.flexion",
                 "r_shank.flexion"):
        # bent elbows and knees keep the upper-arm / thigh rotations observable
        q[:, sk.DOF_NAMES.index(name)] += 0.6
    return q


def test_euler_zxy_inverts_the_root_rotation(model):
    q = np.zeros((6, 29))
    q[:, 3:6] = np.random.default_rng(1).uniform(-1.2, 1.2, (6, 3))
    R = forward_kinematics(model, q).R[:, 0]
    np.testing.assert_allclose(euler_zxy(R), q[:, 3:6], atol=1e-12)  # closed form


def test_ik_of_fk_recovers_q(model):
    q = _synthetic_q()
    res = inverse_kinematics(model, joint_positions(model, q), smoothing=1e-10)
    # exact data: the residual vanishes to the solver tolerance, angles to ~1e-6 rad
    assert np.nanmax(res.residual) < 1e-6
    np.testing.assert_allclose(res.q, q, atol=1e-5)
    assert res.iterations.max() < 50


def test_ik_skips_missing_targets_on_request(model):
    q = _synthetic_q(F=8, seed=2)
    P = joint_positions(model, q)
    P[3, sk.JOINT_INDEX["l_wrist"]] = np.nan
    with pytest.raises(InvalidValueError, match="frame 3: joint 'l_wrist'"):
        inverse_kinematics(model, P)
    res = inverse_kinematics(model, P, missing="skip", smoothing=1e-10)
    assert np.isnan(res.residual[3, sk.JOINT_INDEX["l_wrist"]])
    # the other joints still pin the pose; without the wrist, elbow flexion and upper-arm
    # rotation (DOFs 14, 13) are unobservable in frame 3 and stay near the warm start
    free = [13, 14]
    np.testing.assert_allclose(np.delete(res.q, free, axis=1), np.delete(q, free, axis=1),
                               atol=1e-4)
    np.testing.assert_allclose(res.q[[0, 1, 2, 4, 5, 6, 7]], q[[0, 1, 2, 4, 5, 6, 7]],
                               atol=1e-5)


def test_ik_fits_real_cmu_walking_with_small_residual():
    mo = Motion3D.load_npz(ROOT / "sample_data" / "mocap" / "walking" / "07_01.npz")
    m = BodyModel.from_motion(mo, body_mass=70.0)
    res = inverse_kinematics(m, mo.frames(0, 60))
    per_joint = res.per_joint()
    # measured: 0.6-8 mm per joint (mean 5 mm RMS): the rigid 13-segment body with mean
    # bone lengths explains the mocap to well under 2 cm
    assert max(per_joint.values()) < 0.02, per_joint
    assert np.nanmean(res.rms) < 0.012
    # the motion's mean trunk/foot shapes beat the generic template on the same frames
    generic = BodyModel.from_motion(mo, body_mass=70.0, shapes="template")
    res_g = inverse_kinematics(generic, mo.frames(0, 60))
    assert np.nanmean(res.rms) < np.nanmean(res_g.rms)


def test_segment_shapes_reproduce_a_rigid_template(model):
    q = _synthetic_q(F=6, seed=3)
    P = joint_positions(model, q)
    shapes = segment_shapes(P)
    pose = template_pose(model.bone_lengths, shapes)
    # the model itself is rigid: its mean shapes rebuild its reference pose (rounding)
    np.testing.assert_allclose(pose, model.reference_pose, atol=1e-9)


def test_ik_bad_input(model):
    P = joint_positions(model, _synthetic_q(F=3))
    with pytest.raises(ShapeError, match=r"\(F, 21, 3\)"):
        inverse_kinematics(model, P[:, :20])
    keep = [j for j in sk.JOINTS if j != "pelvis"]
    with pytest.raises(UnknownJointError, match="'pelvis'"):
        inverse_kinematics(model, P[:, 1:], joints=keep)
    with pytest.raises(UnknownJointError, match="'knee'"):
        inverse_kinematics(model, P[:, :2], joints=("pelvis", "knee"))
    with pytest.raises(ShapeError, match="q_init"):
        inverse_kinematics(model, P, q_init=np.zeros(28))
