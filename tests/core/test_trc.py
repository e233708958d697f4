"""TRC reader: real OpenSim / Pose2Sim files, axes and units, joint plausibility, bad input."""
from pathlib import Path

import numpy as np
import pytest

from core.errors import EmptyInputError, InputFormatError, InvalidValueError, UnknownJointError
from core.io import read_motion
from core.io.markers import compute_joint_centres
from core.io.trc import read_trc, read_trc_markers, to_z_up
from core.skeleton import JOINTS

ROOT = Path(__file__).resolve().parents[2]
GAIT = ROOT / "sample_data" / "opensim" / "Gait2354"
WALK = GAIT / "subject01_walk1.trc"
STATIC = GAIT / "subject01_static.trc"
MARKERS = ROOT / "sample_data" / "markers"
RAJ_WALK = MARKERS / "motion_capture_walk.trc"
RAJ_STATIC = MARKERS / "static_walk_1_first30.trc"
P2S = MARKERS / "S00_P00_T00_StaticTrial_0-12.trc"


@pytest.fixture(scope="module")
def walk():
    return read_trc(WALK, static=STATIC)


def _length(m, a, b):
    return np.linalg.norm(m.joint(a) - m.joint(b), axis=1)


# ---------------------------------------------------------------------------- real files
def test_gait2354_markers_header_units_and_axes():
    md = read_trc_markers(WALK)
    assert md.positions.shape == (151, 41, 3)
    assert md.fps == 60.0 and md.time0 == 0.0
    assert md.names[:3] == ("R.ASIS", "L.ASIS", "V.Sacral") and md.names[-1] == "Top.Head"
    # frame 1, R.ASIS in the file: 617.247620 1055.275020 170.781980 mm (x fwd, y up, z right)
    # -> metres, (x, y, z) -> (z, x, y); exact up to float parsing
    np.testing.assert_allclose(md.positions[0, 0], [0.17078198, 0.61724762, 1.05527502],
                               rtol=0, atol=1e-12)
    assert np.isfinite(md.positions).all()  # this file has no gaps


def test_gait2354_walk_without_static_lacks_knees_and_ankles():
    m = read_trc(WALK)
    # the walking trial carries thigh/shank clusters only: no epicondyle / malleolus markers
    assert set(m.missing) == {"l_knee", "r_knee", "l_ankle", "r_ankle"}
    assert m.n_frames == 151 and m.fps == 60.0


def test_gait2354_walk_with_static_has_every_joint(walk):
    assert walk.joints == JOINTS and walk.missing == ()
    assert np.isfinite(walk.positions).all()
    jc = compute_joint_centres(read_trc_markers(WALK), static=read_trc_markers(STATIC))
    assert jc.marker_set == "opensim_gait2354"
    for j in ("l_knee", "r_knee", "l_ankle", "r_ankle"):
        assert jc.rules[j].startswith("CAST from static trial"), jc.rules[j]
    assert jc.rules["r_hip"].startswith("Harrington 2007")


def test_gait2354_z_up_and_right_handed(walk):
    head, pelvis = walk.joint("head"), walk.joint("pelvis")
    assert np.all(head[:, 2] > pelvis[:, 2] + 0.4)
    assert 0.85 < pelvis[:, 2].mean() < 1.1  # hip-centre height of an adult (measured 0.97 m)
    for s in "lr":
        ank = walk.joint(f"{s}_ankle")[:, 2]
        assert 0.03 < ank.min() < 0.12 and ank.max() < 0.35  # ankles near the floor
        foot = np.minimum(walk.joint(f"{s}_heel")[:, 2], walk.joint(f"{s}_toe")[:, 2])
        assert foot.min() < 0.08
    # right-handed with X right, Y forward, Z up: (right - left) x forward points up
    right = walk.joint("r_hip") - walk.joint("l_hip")
    fwd = walk.joint("r_toe") - walk.joint("r_heel")
    up = np.cross(right, fwd)
    assert np.all(up[:, 2] > 0)
    assert np.all(right[:, 0] > 0)  # the subject's right is +X


def test_gait2354_hip_centres_plausible(walk):
    md = read_trc_markers(WALK)
    rasis, lasis = md.marker("R.ASIS"), md.marker("L.ASIS")
    d = _length(walk, "r_hip", "l_hip")
    assert np.all((0.15 < d) & (d < 0.25))  # measured 0.187 m
    mid = 0.5 * (rasis + lasis)
    lat = (rasis - lasis) / np.linalg.norm(rasis - lasis, axis=1, keepdims=True)
    for s, asis in (("r", rasis), ("l", lasis)):
        hip = walk.joint(f"{s}_hip")
        assert np.all(hip[:, 2] < asis[:, 2] - 0.05)  # below the ASIS
        # medial: closer to the mid-sagittal plane than the ASIS
        assert np.all(np.abs(np.sum((hip - mid) * lat, axis=1))
                      < np.abs(np.sum((asis - mid) * lat, axis=1)))


def test_gait2354_segment_lengths_constant(walk):
    for s in "lr":
        thigh = _length(walk, f"{s}_hip", f"{s}_knee")
        shank = _length(walk, f"{s}_knee", f"{s}_ankle")
        assert 0.38 < thigh.mean() < 0.5 and 0.38 < shank.mean() < 0.5
        assert thigh.std() < 0.005  # measured 2.6 / 4.5 mm (soft tissue between clusters)
        # knee and ankle both ride on the shank cluster: rigid, constant to round-off
        assert shank.std() < 1e-9
    for a, b in (("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"), ("neck", "head")):
        assert _length(walk, a, b).std() < 0.004  # measured 2.0, 3.2, 3.4 mm


def test_read_motion_dispatches_trc():
    m = read_motion(WALK, static=STATIC)
    assert m.joints == JOINTS and m.n_frames == 151


def test_rajagopal_lateral_only_and_cast():
    m = read_trc(RAJ_WALK)
    assert m.n_frames == 238 and m.fps == 100.0 and m.missing == ("head",)
    jc = compute_joint_centres(read_trc_markers(RAJ_WALK))
    assert jc.marker_set == "opensim_rajagopal"
    assert "shifted medially" in jc.rules["r_knee"] and "r_knee" in jc.approximate
    # lateral-only knee: distance to the lateral marker is half the default width (0.12 m)
    lat = read_trc_markers(RAJ_WALK).marker("R.Knee")
    np.testing.assert_allclose(np.linalg.norm(m.joint("r_knee") - lat, axis=1), 0.06,
                               atol=1e-12)  # exact by construction
    for s in "lr":
        assert _length(m, f"{s}_hip", f"{s}_knee").std() < 0.004  # measured 1.8 / 2.9 mm
    mc = read_trc(RAJ_WALK, static=RAJ_STATIC)
    assert mc.missing == ("head",)
    for s in "lr":
        assert _length(mc, f"{s}_knee", f"{s}_ankle").std() < 1e-9
        assert _length(mc, f"{s}_hip", f"{s}_knee").std() < 0.006  # measured 4.7 / 5.0 mm
    d = _length(mc, "r_hip", "l_hip")
    assert np.all((0.15 < d) & (d < 0.25))


def test_rajagopal_static_hip_centres_near_the_authors():
    md = read_trc_markers(RAJ_STATIC)
    assert md.positions.shape == (30, 64, 3)
    jc = compute_joint_centres(md)
    for s, ref in (("r", "R_HJC"), ("l", "L_HJC")):
        d = np.linalg.norm(jc.positions[f"{s}_hip"] - md.marker(ref), axis=1)
        # Harrington vs the file's own (unstated method) hip centres: measured 3.8 / 3.2 cm
        assert d.max() < 0.05
    # with both epicondyles in the static trial the knee is their midpoint, which is the
    # authors' R.KneeJoint / L.KneeJoint marker to the file's precision (0.001 mm)
    np.testing.assert_allclose(jc.positions["r_knee"], md.marker("R.KneeJoint"), atol=2e-6)


def test_pose2sim_openpose_keypoints_map_directly():
    md = read_trc_markers(P2S)
    assert md.positions.shape == (12, 21, 3) and md.fps == 60.0
    np.testing.assert_allclose(md.time0, 1 / 60, rtol=1e-12)  # first Time cell
    m = read_trc(P2S)
    assert set(m.missing) == {"lumbar", "thorax"}
    jc = compute_joint_centres(md)
    assert jc.marker_set == "openpose"
    for joint, kp in (("r_knee", "RKnee"), ("l_ankle", "LAnkle"), ("r_toe", "RBigToe"),
                      ("r_heel", "RHeel"), ("neck", "Neck"), ("head", "Head")):
        np.testing.assert_array_equal(m.joint(joint), md.marker(kp))
    np.testing.assert_allclose(m.joint("pelvis"),
                               0.5 * (md.marker("RHip") + md.marker("LHip")), atol=1e-15)
    # metres, Z up: standing, head 1.7 m, toes on the floor; X right, Y forward (world frame)
    assert np.all(m.joint("head")[:, 2] > 1.5) and np.all(m.joint("r_toe")[:, 2] < 0.08)
    assert np.all(m.joint("r_hip")[:, 0] > m.joint("l_hip")[:, 0])
    assert np.all(m.joint("r_toe")[:, 1] > m.joint("r_heel")[:, 1])


def test_up_axis_option():
    y = read_trc_markers(WALK)
    z = read_trc_markers(WALK, up_axis="z")
    np.testing.assert_array_equal(y.positions, z.positions[..., [2, 0, 1]])
    perm = np.eye(3)[[2, 0, 1]]
    assert np.isclose(np.linalg.det(perm), 1.0)  # a proper rotation: handedness kept
    v = np.array([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(to_z_up(v, "y"), perm @ v)  # (x, y, z) -> (z, x, y)
    np.testing.assert_array_equal(to_z_up(v, "y"), [3.0, 1.0, 2.0])
    with pytest.raises(InvalidValueError, match="up_axis"):
        read_trc_markers(WALK, up_axis="x")


def test_unknown_marker_set_name():
    with pytest.raises(UnknownJointError, match="unknown marker set"):
        read_trc(WALK, marker_set="vicon_full_body")


# ---------------------------------------------------------------------------- synthetic files
HEADER = ("PathFileType\t4\t(X/Y/Z)\tt.trc\n"
          "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
          "OrigDataStartFrame\tOrigNumFrames\n"
          "100.00\t100.00\t{nf}\t{nm}\t{unit}\t100.00\t1\t{nf}\n")


def _trc(tmp_path, names, rows, *, nf=None, unit="mm", name="t.trc"):
    nm = len(names)
    text = HEADER.format(nf=len(rows) if nf is None else nf, nm=nm, unit=unit)
    text += "Frame#\tTime\t" + "\t\t\t".join(names) + "\t\t\t\n"
    text += "\t\t" + "\t".join(f"{a}{i + 1}" for i in range(nm) for a in "XYZ") + "\t\n\n"
    for k, r in enumerate(rows):
        text += f"{k + 1}\t{k / 100:.6f}\t" + "\t".join(r) + "\n"
    p = tmp_path / name
    p.write_text(text)
    return p


def _good_rows(n=3, m=2):
    return [[f"{1000 * (i + 1) + j:.3f}" for i in range(m) for j in range(3)] for _ in range(n)]


def test_synthetic_round_values_gaps_and_units(tmp_path):
    rows = _good_rows()
    rows[1][3:6] = ["", "", ""]  # marker B missing in frame 2 (blank cells = gap)
    md = read_trc_markers(_trc(tmp_path, ["A", "B"], rows))
    assert md.names == ("A", "B") and md.positions.shape == (3, 2, 3) and md.fps == 100.0
    np.testing.assert_allclose(md.positions[0, 0], [1.002, 1.000, 1.001], atol=1e-12)
    assert np.isnan(md.positions[1, 1]).all() and np.isfinite(md.positions[[0, 2], 1]).all()
    m_units = read_trc_markers(_trc(tmp_path, ["A", "B"], _good_rows(), unit="m", name="m.trc"))
    np.testing.assert_allclose(m_units.positions[0, 0], [1002.0, 1000.0, 1001.0], atol=1e-9)


def test_gap_in_a_marker_makes_its_joint_nan_in_that_frame_only(tmp_path):
    md = read_trc_markers(WALK)
    lines = WALK.read_text().splitlines()
    cells = lines[5 + 1 + 10].split("\t")  # data row of frame 11 (line 17)
    k = 2 + 3 * md.names.index("R.Toe.Med")
    cells[k:k + 3] = ["", "", ""]
    lines[5 + 1 + 10] = "\t".join(cells)
    p = tmp_path / "gap.trc"
    p.write_text("\n".join(lines) + "\n")
    m = read_trc(p)
    toe = m.joint("r_toe")
    assert np.isnan(toe[10]).all() and np.isfinite(np.delete(toe, 10, axis=0)).all()
    assert np.isfinite(m.joint("r_heel")).all()


def test_empty_file(tmp_path):
    p = tmp_path / "empty.trc"
    p.write_text("")
    with pytest.raises(EmptyInputError, match="empty"):
        read_trc_markers(p)


def test_missing_file(tmp_path):
    with pytest.raises(InputFormatError, match="not found"):
        read_trc(tmp_path / "nope.trc")


def test_wrong_first_line(tmp_path):
    p = _trc(tmp_path, ["A", "B"], _good_rows())
    p.write_text("Hello\n" + p.read_text().split("\n", 1)[1])
    with pytest.raises(InputFormatError, match=r"t\.trc:1: not a TRC file"):
        read_trc_markers(p)


def test_wrong_header_keys(tmp_path):
    p = _trc(tmp_path, ["A", "B"], _good_rows())
    lines = p.read_text().split("\n")
    lines[1] = "Rate\tFrames"
    p.write_text("\n".join(lines))
    with pytest.raises(InputFormatError, match=r":2: line 2 must list DataRate"):
        read_trc_markers(p)


def test_truncated_row(tmp_path):
    rows = _good_rows()
    rows[2] = rows[2][:4]
    p = _trc(tmp_path, ["A", "B"], rows)
    with pytest.raises(InputFormatError, match=r":9: truncated row: 6 cells, expected 8"):
        read_trc_markers(p)


def test_non_numeric_cell_names_line_and_marker(tmp_path):
    rows = _good_rows()
    rows[1][4] = "abc"
    p = _trc(tmp_path, ["A", "B"], rows)
    with pytest.raises(InvalidValueError, match=r":8: joint 'B': non-numeric value 'abc' "
                                                r"in column B Y"):
        read_trc_markers(p)


def test_numframes_mismatch(tmp_path):
    p = _trc(tmp_path, ["A", "B"], _good_rows(), nf=5)
    with pytest.raises(InputFormatError, match="NumFrames=5 but the file has 3 data rows"):
        read_trc_markers(p)


def test_nummarkers_mismatch(tmp_path):
    p = _trc(tmp_path, ["A", "B"], _good_rows())
    text = p.read_text().replace("\t2\tmm", "\t3\tmm", 1)
    p.write_text(text)
    with pytest.raises(InputFormatError, match="NumMarkers=3 but line 4 names 2"):
        read_trc_markers(p)


def test_duplicate_marker_names(tmp_path):
    p = _trc(tmp_path, ["A", "A"], _good_rows())
    with pytest.raises(UnknownJointError, match=r":4: joint 'A': marker name appears twice"):
        read_trc_markers(p)


def test_unknown_units(tmp_path):
    p = _trc(tmp_path, ["A", "B"], _good_rows(), unit="inch")
    with pytest.raises(InputFormatError, match=r":3: unknown length unit 'inch'"):
        read_trc_markers(p)


def test_header_without_rows(tmp_path):
    p = _trc(tmp_path, ["A", "B"], [], nf=0)
    with pytest.raises(EmptyInputError, match="no data rows"):
        read_trc_markers(p)


def test_extra_values_in_a_row(tmp_path):
    rows = _good_rows()
    rows[0] = rows[0] + ["7.0"]
    p = _trc(tmp_path, ["A", "B"], rows)
    with pytest.raises(InputFormatError, match=r":7: 9 cells, more than the 8"):
        read_trc_markers(p)


def test_unknown_marker_names_need_a_marker_set(tmp_path):
    p = _trc(tmp_path, ["A", "B"], _good_rows())
    with pytest.raises(UnknownJointError, match="no known marker set"):
        read_trc(p)
