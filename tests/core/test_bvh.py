"""BVH reader: parsing, forward kinematics, axes, units, CMU T-pose, canonical joints, errors."""
from pathlib import Path

import numpy as np
import pytest

from core.errors import EmptyInputError, InputFormatError, InvalidValueError
from core.io import read_motion
from core.io.bvh import (CMU_UNIT_M, bvh_forward_kinematics, detect_bvh_scale,
                         detect_tpose_frames, load_bvh, map_bvh_joints, read_bvh)
from core.skeleton import JOINTS, bone_index_pairs

ROOT = Path(__file__).resolve().parents[2]
BVH = ROOT / "sample_data" / "mocap" / "bvh"


def _frames_declared(path):
    for line in Path(path).read_text().splitlines():
        if line.startswith("Frames:"):
            return int(line.split()[1])
    raise AssertionError("no Frames line")


# ------------------------------------------------------------------------- real CMU files
@pytest.mark.parametrize("name, n_tpose, fps", [("07_01.bvh", 1, 120.0), ("07_12.bvh", 2, 120.0),
                                                ("115_06_30fps.bvh", 1, 30.0)])
def test_cmu_frame_count_rate_and_tpose(name, n_tpose, fps):
    path = BVH / name
    m = read_bvh(path)
    assert detect_tpose_frames(load_bvh(path)) == n_tpose
    assert m.n_frames == _frames_declared(path) - n_tpose
    assert m.fps == fps  # .0083333 / 0.0333333 snapped to whole Hz
    np.testing.assert_allclose(m.time0, n_tpose / fps, rtol=1e-12)  # file time of 1st kept row
    assert m.joints == JOINTS and m.missing == ()  # heels derived, everything else mapped
    assert read_bvh(path, drop_tpose=False).n_frames == _frames_declared(path)
    assert read_bvh(path, drop_tpose=3).n_frames == _frames_declared(path) - 3


def test_07_12_second_all_zero_frame_is_dropped():
    bvh = load_bvh(BVH / "07_12.bvh")
    assert np.all(bvh.motion[1] == 0.0)  # the converter's extra frame
    m = read_bvh(BVH / "07_12.bvh")
    # with it kept the pelvis would sit at the origin (0, 0, ~-0.1 m) in frame 0
    assert m.joint("pelvis")[0, 2] > 0.7
    kept = read_bvh(BVH / "07_12.bvh", drop_tpose=1)
    assert kept.n_frames == m.n_frames + 1 and kept.joint("pelvis")[0, 2] < 0.0


def test_cmu_units_give_metres_and_z_up():
    bvh = load_bvh(BVH / "07_01.bvh")
    factor, unit = detect_bvh_scale(bvh)
    assert unit == "cmu" and factor == CMU_UNIT_M
    pos, _ = bvh_forward_kinematics(bvh)
    hips_height = pos[1:, bvh.index("Hips"), 1] * factor  # BVH Y is up
    assert 0.85 <= hips_height.mean() <= 1.0
    m = read_bvh(BVH / "07_01.bvh")
    # the Z coordinate of the output is the BVH Y: (x, y, z) -> (x, -z, y)
    np.testing.assert_allclose(m.joint("pelvis")[:, 2] + 0.0,
                               0.5 * factor * (pos[1:, bvh.index("LeftUpLeg"), 1]
                                               + pos[1:, bvh.index("RightUpLeg"), 1]),
                               atol=1e-12)  # pure arithmetic identity
    np.testing.assert_allclose(m.joint("pelvis")[:, 1],
                               -0.5 * factor * (pos[1:, bvh.index("LeftUpLeg"), 2]
                                                + pos[1:, bvh.index("RightUpLeg"), 2]),
                               atol=1e-12)
    pelvis, head = m.joint("pelvis"), m.joint("head")
    assert np.all(head[:, 2] > pelvis[:, 2] + 0.4)
    assert 0.75 <= pelvis[:, 2].mean() <= 0.95  # hip-centre midpoint, ~10 cm below Hips
    feet = np.stack([m.joint(j)[:, 2] for j in ("l_heel", "l_toe", "r_heel", "r_toe")], axis=1)
    lowest = feet.min(axis=1)
    # measured for 07_01: lowest foot point 0.007-0.07 m; the CMU floor is at z = 0
    assert -0.03 < lowest.min() < 0.03 and lowest.max() < 0.1
    scaled = read_bvh(BVH / "07_01.bvh", scale=1.0)
    np.testing.assert_allclose(scaled.positions * CMU_UNIT_M, m.positions, rtol=1e-12)


@pytest.mark.parametrize("name, lo, hi", [("07_01.bvh", 3.2, 4.3), ("07_12.bvh", 3.2, 4.3)])
def test_walking_distance_and_handedness(name, lo, hi):
    m = read_bvh(BVH / name)
    pelvis = m.joint("pelvis")
    travel = pelvis[-1, :2] - pelvis[0, :2]
    assert lo <= np.linalg.norm(travel) <= hi  # 07_01: 3.58 m, 07_12: 4.14 m
    forward = np.append(travel / np.linalg.norm(travel), 0.0)
    left = np.cross([0.0, 0.0, 1.0], forward)  # right-handed, Z up: left = up x forward
    lateral = (m.joint("l_hip") - m.joint("r_hip")) @ left
    assert np.all(lateral > 0.1)  # the left hip is on the subject's left in every frame
    assert np.all((m.joint("l_shoulder") - m.joint("r_shoulder")) @ left > 0.2)
    # toes point forward of the heels on average
    assert np.mean((m.joint("l_toe") - m.joint("l_heel")) @ forward) > 0.08


def test_bone_lengths_constant_over_time():
    m = read_bvh(BVH / "07_01.bvh")
    for p, c in bone_index_pairs(m.joints):
        length = np.linalg.norm(m.positions[:, c] - m.positions[:, p], axis=1)
        if (m.joints[p], m.joints[c]) == ("neck", "head"):
            # neck -> head spans three BVH links (Neck, Neck1, Head): not rigid; measured 0.8 mm
            assert length.std() < 0.005
        else:
            # one rigid BVH link (or rigid midpoint / derived heel): float rounding only
            assert length.std() < 1e-9, (m.joints[p], m.joints[c])
            assert length.mean() > 0.01, (m.joints[p], m.joints[c])


def test_derived_heel_rule():
    m = read_bvh(BVH / "07_01.bvh")
    for s in ("l", "r"):
        ankle, toe, heel = m.joint(f"{s}_ankle"), m.joint(f"{s}_toe"), m.joint(f"{s}_heel")
        assert np.all(np.einsum("fi,fi->f", heel - ankle, toe - ankle) < 0)  # behind the ankle
        # rigid with the foot
        assert np.linalg.norm(heel - toe, axis=1).std() < 1e-9
    no_heel = read_bvh(BVH / "07_01.bvh", derive_heel=False)
    assert no_heel.missing == ("l_heel", "r_heel")
    np.testing.assert_allclose(no_heel.joint("l_toe"), m.joint("l_toe"), atol=0)  # same FK


def test_read_motion_dispatches_bvh():
    m = read_motion(BVH / "115_06_30fps.bvh")
    assert m.fps == 30.0 and m.n_frames == 90


# ------------------------------------------------------------------------ synthetic files
def _write(tmp_path, text, name="t.bvh"):
    p = tmp_path / name
    p.write_text(text)
    return p


CHAIN = """HIERARCHY
ROOT Hips
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {order}
  JOINT Spine
  {{
    OFFSET 0 1 0
    CHANNELS 0
    End Site
    {{
      OFFSET 0 1 0
    }}
  }}
}}
MOTION
Frames: 2
Frame Time: 0.01
{rows}
"""


def test_rotation_order_follows_channel_order(tmp_path):
    rows = "1 2 3 90 90 0\n1 2 3 90 90 0"
    zx = _write(tmp_path, CHAIN.format(order="Zrotation Xrotation Yrotation", rows=rows), "a.bvh")
    xz = _write(tmp_path, CHAIN.format(order="Xrotation Zrotation Yrotation", rows=rows), "b.bvh")
    pz, _ = bvh_forward_kinematics(load_bvh(zx))
    px, _ = bvh_forward_kinematics(load_bvh(xz))
    # Rz(90) Rx(90) (0,1,0) = Rz(90) (0,0,1) = (0,0,1); Rx(90) Rz(90) (0,1,0) = (-1,0,0)
    np.testing.assert_allclose(pz[0, 1], [1, 2, 4], atol=1e-12)  # root (1,2,3) + (0,0,1)
    np.testing.assert_allclose(px[0, 1], [0, 2, 3], atol=1e-12)  # root + (-1,0,0)
    np.testing.assert_allclose(pz[0, 2], [1, 2, 5], atol=1e-12)  # End Site follows Spine


def test_y_up_to_z_up_and_metres_detection(tmp_path):
    # a metre-scale skeleton: hips 0.9 m above the foot, standing at BVH (0.5, 0.9, -2)
    text = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT LeftThigh
  {
    OFFSET 0.1 0 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT LeftShin
    {
      OFFSET 0 -0.45 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      JOINT LeftFoot
      {
        OFFSET 0 -0.45 0
        CHANNELS 3 Zrotation Yrotation Xrotation
        End Site
        {
          OFFSET 0 -0.05 0.15
        }
      }
    }
  }
  JOINT mixamorig:Chest
  {
    OFFSET 0 0.3 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT Tail
    {
      OFFSET 0 0 -0.2
      CHANNELS 3 Zrotation Yrotation Xrotation
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.02
0.5 0.9 -2 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
0.5 0.9 -2.1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
0.5 0.9 -2.2 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
"""
    p = _write(tmp_path, text)
    bvh = load_bvh(p)
    assert detect_bvh_scale(bvh) == (1.0, "m")
    assert len(bvh.names) == 7 and bvh.is_end.count(True) == 1
    m = read_bvh(p, drop_tpose=False)
    assert m.fps == 50.0
    # (x, y, z)_bvh -> (x, -z, y): Chest at BVH (0.5, 1.2, -2) -> (0.5, 2, 1.2)
    np.testing.assert_allclose(m.joint("thorax")[0], [0.5, 2.0, 1.2], atol=1e-12)
    np.testing.assert_allclose(m.joint("l_hip")[0], [0.6, 2.0, 0.9], atol=1e-12)
    np.testing.assert_allclose(m.joint("l_toe")[0], [0.6, 1.85, -0.05], atol=1e-12)  # End Site
    # heel: at toe height, 0.35 x 0.15 m behind the ankle (BVH +z is the toe direction)
    np.testing.assert_allclose(m.joint("l_heel")[0], [0.6, 2.0525, -0.05], atol=1e-12)
    np.testing.assert_allclose(m.joint("pelvis")[:, 1], [2.0, 2.1, 2.2], atol=1e-12)  # root
    # 'Tail' (unknown) is ignored; only what the table finds is delivered, the rest is missing
    assert m.joints == ("pelvis", "thorax", "l_hip", "l_knee", "l_ankle", "l_heel", "l_toe")
    assert set(m.missing) == set(JOINTS) - set(m.joints)
    assert map_bvh_joints(bvh)["pelvis"] == 0  # only one hip: the root


def test_auto_tpose_keeps_synthetic_whole_number_files(tmp_path):
    rows = "\n".join(["0 0 0 0 0 0"] * 5)
    p = _write(tmp_path, CHAIN.format(order="Zrotation Xrotation Yrotation",
                                      rows=rows).replace("Frames: 2", "Frames: 5"))
    bvh = load_bvh(p)
    assert detect_tpose_frames(bvh) == 0  # a run of 5 whole-number poses is data, not a T-pose
    # no leg below the root: the unit comes from the rest pose's extent, 2 units -> metres
    assert detect_bvh_scale(bvh) == (1.0, "m")
    assert read_bvh(p).n_frames == 5


def test_unit_detection_refuses_ambiguous_sizes(tmp_path):
    rows = "0 0 0 0 0 0\n0 0 0 1.5 0 0"
    text = CHAIN.format(order="Zrotation Xrotation Yrotation", rows=rows)
    p = _write(tmp_path, text.replace("OFFSET 0 1 0", "OFFSET 0 -1.6 0"))
    with pytest.raises(InvalidValueError, match="pass scale="):
        read_bvh(p, drop_tpose=False)  # 3.2 units: between metres and CMU units
    m = read_bvh(p, scale=0.3048, drop_tpose=False)  # feet
    np.testing.assert_allclose(m.joint("pelvis")[0, 2], 0.0, atol=1e-12)


GOOD = CHAIN.format(order="Zrotation Xrotation Yrotation", rows="0 0 0 0.5 0 0\n0 0 0 1.5 0 0")


def _lines(text):
    return text.splitlines()


@pytest.mark.parametrize("mutate, err, match, line", [
    (lambda t: t.replace("0 0 0 1.5 0 0", "0 0 0 1.5 0"), InputFormatError,
     "frame 1 has 5 values, the hierarchy has 6 channels", 20),
    (lambda t: t.replace("0 0 0 1.5 0 0", "0 0 0 1.5 x 0"), InvalidValueError,
     "non-numeric value 'x'", 20),
    (lambda t: t.replace("0 0 0 1.5 0 0", "0 0 0 nan 0 0"), InvalidValueError, "non-finite", 20),
    (lambda t: t.replace("Frames: 2", "Frames: 3"), InputFormatError,
     "file ends after 2 of the 3 frames", None),
    (lambda t: t.replace("Frames: 2", "Frames: 1"), InputFormatError,
     "2 motion rows but 'Frames: 1'", 20),
    (lambda t: t.split("MOTION")[0], InputFormatError, "no MOTION section", None),
    (lambda t: "\n".join(_lines(t)[:8]), InputFormatError, "hierarchy not closed", None),
    (lambda t: t.replace("Frames: 2", "Frames: two"), InvalidValueError, "not an integer", 17),
    (lambda t: t.replace("Zrotation Xrotation", "Zrotation Wrotation"), InputFormatError,
     "unknown channel 'Wrotation'", 5),
    (lambda t: t.replace("HIERARCHY", "HIERARCHIE"), InputFormatError, "not a BVH file", 1),
    (lambda t: t.replace("OFFSET 0 1 0", "OFFSET 0 one 0", 1), InvalidValueError,
     "non-numeric value 'one' in the hierarchy", 8),
    (lambda t: t.replace("Frame Time: 0.01", "Frame Time: 0"), InvalidValueError,
     "frame time must be positive", 18),
])
def test_bad_files_raise_typed_errors_naming_the_line(tmp_path, mutate, err, match, line):
    p = _write(tmp_path, mutate(GOOD))
    with pytest.raises(err, match=match) as info:
        read_bvh(p, drop_tpose=False, scale=1.0)
    assert info.value.path == str(p)
    if line is not None:
        assert info.value.line == line
        assert f"{p}:{line}:" in str(info.value)


def test_truncated_last_row_names_its_line(tmp_path):
    p = _write(tmp_path, GOOD.rstrip("\n")[:-4])  # cut inside the last row
    with pytest.raises(InputFormatError, match="truncated") as info:
        read_bvh(p, scale=1.0)
    assert info.value.line == 20


def test_too_few_frames(tmp_path):
    p = _write(tmp_path, GOOD.replace("Frames: 2", "Frames: 1").replace("0 0 0 1.5 0 0\n", ""))
    with pytest.raises(InvalidValueError, match="need at least 2 frames"):
        read_bvh(p, scale=1.0)
    p0 = _write(tmp_path, GOOD.replace("Frames: 2", "Frames: 0").split("Frame Time")[0]
                + "Frame Time: 0.01\n", "zero.bvh")
    with pytest.raises(EmptyInputError):
        read_bvh(p0, scale=1.0)
    # a CMU-like file of one T-pose + one captured frame leaves one frame: refused
    p1 = _write(tmp_path, GOOD.replace("0 0 0 0.5 0 0", "0 0 0 0 0 0"), "tpose.bvh")
    assert detect_tpose_frames(load_bvh(p1)) == 1
    with pytest.raises(InvalidValueError, match="T-pose"):
        read_bvh(p1, scale=1.0)


def test_missing_file():
    with pytest.raises(InputFormatError, match="file not found"):
        read_bvh(ROOT / "no_such_file.bvh")
