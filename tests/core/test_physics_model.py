"""Body model: anthropometry, reference geometry, forward kinematics, bad input."""
from pathlib import Path

import numpy as np
import pytest

from core import skeleton as sk
from core.anthropometry import TABLES, de_leva_table, segment_inertia
from core.errors import InvalidValueError, ModelFileError, ShapeError, UnknownJointError
from core.physics import (BodyModel, contact_positions, forward_kinematics, joint_positions,
                          mean_bone_lengths, point_jacobian, template_pose)
from core.types import Motion3D

ROOT = Path(__file__).resolve().parents[2]
WALK = ROOT / "sample_data" / "mocap" / "walking" / "07_01.npz"

LENGTHS = {"lumbar": 0.10, "thorax": 0.20, "neck": 0.25, "head": 0.15, "l_shoulder": 0.18,
           "r_shoulder": 0.18, "l_elbow": 0.30, "r_elbow": 0.30, "l_wrist": 0.25,
           "r_wrist": 0.25, "l_hip": 0.09, "r_hip": 0.09, "l_knee": 0.42, "r_knee": 0.42,
           "l_ankle": 0.41, "r_ankle": 0.41, "l_heel": 0.09, "r_heel": 0.09, "l_toe": 0.16,
           "r_toe": 0.16}


@pytest.fixture(scope="module")
def model():
    return BodyModel.from_segment_lengths(LENGTHS, 75.0)


def test_masses_sum_to_body_mass_and_follow_de_leva(model):
    # exact up to rounding: masses are rescaled to the body mass
    np.testing.assert_allclose(model.mass.sum(), 75.0, rtol=1e-12)
    t = de_leva_table("male")
    i = sk.SEGMENT_INDEX["l_thigh"]
    # de Leva thigh 14.16 %; the table sums to 100.0 %, so the rescaling changes < 0.1 %
    np.testing.assert_allclose(model.mass[i], t["thigh"][0] * 75.0, rtol=1e-3)
    # thigh COM 40.95 % of the hip-knee length below the hip, on the axis (floating point)
    np.testing.assert_allclose(model.com[i], [0, 0, -0.4095 * 0.42], atol=1e-12)
    # foot and trunk: COMs of the combined / derived segments lie inside the segments
    foot = sk.SEGMENT_INDEX["r_foot"]
    assert model.com[foot, 1] > 0 and -0.09 < model.com[foot, 2] < 0
    trunk = sk.SEGMENT_INDEX["trunk"]
    assert 0.0 < model.com[trunk, 2] < 0.45


@pytest.mark.parametrize("table", TABLES)
def test_every_table_gives_positive_definite_inertias(table):
    m = BodyModel.from_segment_lengths(LENGTHS, 60.0, table=table)
    np.testing.assert_allclose(m.mass.sum(), 60.0, rtol=1e-12)  # rescaled exactly
    for i in range(13):
        assert np.linalg.eigvalsh(m.inertia[i]).min() > 0, sk.SEGMENTS[i].name
    # left and right are mirror images: same masses, mirrored x
    l, r = sk.SEGMENT_INDEX["l_thigh"], sk.SEGMENT_INDEX["r_thigh"]
    np.testing.assert_allclose(m.mass[l], m.mass[r], rtol=1e-12)
    np.testing.assert_allclose(m.com[l] * [-1, 1, 1], m.com[r], atol=1e-12)


def test_reference_pose_and_neutral_q(model):
    P = template_pose(LENGTHS)
    for i, (p, c) in enumerate(sk.BONES):
        d = np.linalg.norm(P[sk.JOINT_INDEX[c]] - P[sk.JOINT_INDEX[p]])
        np.testing.assert_allclose(d, model.bone_lengths[i], rtol=1e-12)
    q = model.neutral_q()
    np.testing.assert_allclose(joint_positions(model, q), P + q[:3], atol=1e-12)
    # the lowest contact points touch the floor; the sole is flat
    z = contact_positions(model, q)[:, 2]
    np.testing.assert_allclose(z, 0.0, atol=1e-12)
    assert len(model.contact_names) == 8 and model.contact_names[0] == "l_heel_medial"
    m2 = BodyModel.from_segment_lengths(LENGTHS, 75.0, contact="heel_toe")
    assert m2.contact_names == ("l_heel", "l_toe", "r_heel", "r_toe")


def test_dof_signs_follow_the_documented_convention(model):
    q = model.neutral_q()
    P = joint_positions(model, q)

    def moved(dof, joint, angle=0.3):
        qq = q.copy()
        qq[model.dof_index(dof)] = angle
        return joint_positions(model, qq)[sk.JOINT_INDEX[joint]] - P[sk.JOINT_INDEX[joint]]

    assert moved("l_thigh.flexion", "l_knee")[1] > 0.1      # hip flexion: knee forward
    assert moved("r_shank.flexion", "r_ankle")[1] < -0.1    # knee flexion: ankle backward
    assert moved("trunk.flexion", "neck")[1] > 0.1          # lumbar flexion: bend forward
    assert moved("l_thigh.abduction", "l_knee")[0] < -0.1   # abduction: outwards, both sides
    assert moved("r_thigh.abduction", "r_knee")[0] > 0.1
    assert moved("l_foot.flexion", "l_toe")[2] > 0.03       # ankle flexion = dorsiflexion
    assert moved("r_forearm.flexion", "r_wrist")[1] > 0.05  # elbow flexion: forearm forward


def test_fk_batched_equals_single_and_jacobian_matches_finite_differences(model):
    rng = np.random.default_rng(3)
    q = rng.normal(0, 0.4, (4, 29))
    batch = joint_positions(model, q)
    for b in range(4):
        np.testing.assert_allclose(batch[b], joint_positions(model, q[b]), atol=1e-14)
    kin = forward_kinematics(model, q[:1])
    pts = contact_positions(model, q[:1])
    J = point_jacobian(model, kin, model.contact_segment, pts)[0]
    eps = 1e-6
    for k in range(29):
        dq = np.zeros(29)
        dq[k] = eps
        num = (contact_positions(model, q[0] + dq)
               - contact_positions(model, q[0] - dq)) / (2 * eps)
        # central differences: O(eps^2) truncation, ~1e-10 rounding
        np.testing.assert_allclose(J[:, :, k], num, atol=1e-8, err_msg=sk.DOF_NAMES[k])


def test_from_motion_uses_mean_bone_lengths():
    mo = Motion3D.load_npz(WALK)
    L = mean_bone_lengths(mo.positions, mo.joints)
    generic = BodyModel.from_motion(mo, body_mass=70.0, shapes="template")
    np.testing.assert_allclose(generic.bone_lengths, L, rtol=1e-12)
    # default: the rigid trunk and feet take the motion's mean shape; limbs keep mean lengths
    m = BodyModel.from_motion(mo, body_mass=70.0)
    limbs = [i for i, (p, c) in enumerate(sk.BONES)
             if c.split("_")[-1] in ("elbow", "wrist", "knee", "ankle", "hip", "head", "lumbar")]
    np.testing.assert_allclose(m.bone_lengths[limbs], L[limbs], rtol=1e-12)
    # trunk and foot bones from the mean shape differ from mean lengths by millimetres only
    np.testing.assert_allclose(m.bone_lengths, L, atol=0.01)
    knee = sk.BONES.index(("l_hip", "l_knee"))
    d = np.linalg.norm(mo.joint("l_knee") - mo.joint("l_hip"), axis=1)
    np.testing.assert_allclose(m.bone_lengths[knee], d.mean(), rtol=1e-12)
    assert 0.3 < m.bone_lengths[knee] < 0.5


def test_bad_lengths_and_parameters_are_typed_errors():
    bad = dict(LENGTHS, l_knee=0.0)
    with pytest.raises(InvalidValueError, match="'l_knee'.*l_hip-l_knee"):
        BodyModel.from_segment_lengths(bad, 75.0)
    with pytest.raises(InvalidValueError, match="'r_toe'"):
        BodyModel.from_segment_lengths({k: v for k, v in LENGTHS.items() if k != "r_toe"}, 75)
    with pytest.raises(UnknownJointError, match="'l_foot'"):
        BodyModel.from_segment_lengths(dict(LENGTHS, l_foot=0.2), 75.0)
    with pytest.raises(ShapeError, match=r"\(20,\)"):
        BodyModel.from_segment_lengths(np.ones(19), 75.0)
    with pytest.raises(InvalidValueError, match="body mass"):
        BodyModel.from_segment_lengths(LENGTHS, -1.0)
    with pytest.raises(InvalidValueError, match="unknown anthropometric table"):
        BodyModel.from_segment_lengths(LENGTHS, 75.0, table="chandler")
    with pytest.raises(InvalidValueError, match="contact layout"):
        BodyModel.from_segment_lengths(LENGTHS, 75.0, contact="one")
    m = BodyModel.from_segment_lengths(LENGTHS, 75.0)
    with pytest.raises(ShapeError, match=r"\(29,\) or \(B, 29\)"):
        joint_positions(m, np.zeros(28))
    q = np.zeros(29)
    q[7] = np.nan
    with pytest.raises(InvalidValueError, match="trunk.lateral_bending"):
        joint_positions(m, q)
    with pytest.raises(UnknownJointError, match="'knee'"):
        m.dof_index("knee")
    assert not m.mass.flags.writeable  # the model is immutable


def test_missing_joint_in_motion_and_missing_table(tmp_path):
    mo = Motion3D.load_npz(WALK)
    pos = mo.positions.copy()
    pos[:, sk.JOINT_INDEX["l_wrist"]] = np.nan
    with pytest.raises(InvalidValueError, match="'l_wrist'"):
        mean_bone_lengths(pos, mo.joints)
    with pytest.raises(ModelFileError, match="not found"):
        segment_inertia(template_pose(LENGTHS), 70.0, data_dir=tmp_path)
    (tmp_path / "BSPmale_ZdeLeva.txt").write_text("Segment\tEndpoints\tMass\nHead\tx\n")
    with pytest.raises(ModelFileError, match=":2: expected 7"):
        segment_inertia(template_pose(LENGTHS), 70.0, data_dir=tmp_path)
