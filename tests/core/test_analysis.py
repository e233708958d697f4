"""Analysis (core.analysis): lifting effort, lift segmentation, summaries, plausibility."""
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from core.analysis import (G, JOINT_DOFS, Lift, bone_length_stats, foot_penetration,
                           foot_sliding, lift_report, lumbar_effort, segment_lifts, summary)
from core.errors import InvalidValueError, ShapeError, UnknownJointError
from core.result import CameraPath, Result
from core.skeleton import DOF_NAMES, JOINTS, bone_index_pairs
from core.types import Motion3D

ROOT = Path(__file__).resolve().parents[2]
MOCAP = ROOT / "sample_data" / "mocap"
J = {j: i for i, j in enumerate(JOINTS)}
#: A standing template (m): every joint at a fixed offset from the pelvis.
TEMPLATE = np.array([
    [0, 0, 0.95], [0, 0, 1.05], [0, 0, 1.25], [0, 0, 1.45], [0, 0, 1.62],
    [-0.18, 0, 1.42], [-0.2, 0, 1.15], [-0.2, 0, 0.9], [0.18, 0, 1.42], [0.2, 0, 1.15],
    [0.2, 0, 0.9], [-0.09, 0, 0.92], [-0.1, 0, 0.5], [-0.1, 0, 0.08], [-0.1, -0.05, 0.0],
    [-0.1, 0.15, 0.0], [0.09, 0, 0.92], [0.1, 0, 0.5], [0.1, 0, 0.08], [0.1, -0.05, 0.0],
    [0.1, 0.15, 0.0]])


def motion_with_dips(dips, F=300, fps=30.0, what="hands"):
    """Standing still, with cosine dips of the wrists (or the whole body): (start, end, depth)."""
    pos = np.repeat(TEMPLATE[None], F, axis=0).copy()
    h = np.zeros(F)
    for a, b, depth in dips:
        k = np.arange(a, b + 1)
        h[k] = -depth * 0.5 * (1 - np.cos(2 * np.pi * (k - a) / (b - a)))
    cols = [J["l_wrist"], J["r_wrist"]] if what == "hands" else list(range(len(JOINTS)))
    pos[:, cols, 2] += h[:, None]
    return Motion3D(positions=pos, fps=fps, joints=JOINTS)


def make_result(F=90, fps=30.0, lumbar=None, torques=None, foot_forces=None, positions=None,
                camera=None, category="lifting"):
    pos = np.repeat(TEMPLATE[None], F, 0) if positions is None else positions
    nb = len(bone_index_pairs(JOINTS))
    lumbar = np.zeros(F) if lumbar is None else lumbar
    return Result(fps=fps, joints=JOINTS, positions=pos, q=np.zeros((F, 29)),
                  qdot=np.zeros((F, 29)),
                  torques=np.zeros((F, 29)) if torques is None else torques,
                  contact_points=("l_heel", "r_heel"), contact_forces=np.zeros((F, 2, 3)),
                  foot_forces=np.zeros((F, 2, 3)) if foot_forces is None else foot_forces,
                  cop=np.full((F, 2, 3), np.nan), phases=np.zeros(F, int), lumbar_torque=lumbar,
                  e_lv=float(np.sum(lumbar ** 2)), body_mass=80.0, body_height=1.75,
                  nrsfm_positions=pos, bone_lengths_nrsfm=np.zeros((F, nb)),
                  reprojection_px=2.0, knn_distance=0.5, camera=camera, category=category)


# --------------------------------------------------------------------------- E_lv
def test_lumbar_effort_by_hand():
    tau = np.array([1.0, -2.0, 3.0])
    assert lumbar_effort(tau, 30.0) == 14.0              # 1 + 4 + 9 N^2 m^2
    assert lumbar_effort(tau, 30.0, kind="integral") == 14.0 / 30.0
    assert lumbar_effort(tau, 30.0, kind="mean") == 14.0 / 3.0


def test_lumbar_effort_rate_dependence():
    """The paper's sum doubles with the frame rate; the integral does not."""
    def tau(fps):
        t = np.arange(int(2 * fps)) / fps  # 2 s, whole periods
        return 100.0 * np.sin(2 * np.pi * t)
    s30, s60 = lumbar_effort(tau(30), 30), lumbar_effort(tau(60), 60)
    np.testing.assert_allclose(s60 / s30, 2.0, rtol=1e-9)  # whole periods: exact sums
    np.testing.assert_allclose(lumbar_effort(tau(30), 30, kind="integral"),
                               lumbar_effort(tau(60), 60, kind="integral"), rtol=1e-9)
    # int_0^2 (100 sin)^2 dt = 100^2 * 1 (mean of sin^2 is 1/2, over 2 s)
    np.testing.assert_allclose(lumbar_effort(tau(60), 60, kind="integral"), 1e4, rtol=1e-9)


def test_lumbar_effort_bad_input():
    with pytest.raises(InvalidValueError, match="frame 2"):
        lumbar_effort(np.array([1.0, 2.0, np.nan]), 30)
    with pytest.raises(ShapeError):
        lumbar_effort(np.zeros((3, 2)), 30)
    with pytest.raises(InvalidValueError, match="fps"):
        lumbar_effort(np.ones(3), 0)
    with pytest.raises(InvalidValueError, match="kind"):
        lumbar_effort(np.ones(3), 30, kind="rms")
    with pytest.raises(InvalidValueError, match="empty"):
        lumbar_effort(np.ones(0), 30)


# ---------------------------------------------------------------------- lift segments
def test_segment_lifts_on_hand_made_dips():
    m = motion_with_dips([(40, 100, 0.5), (180, 240, 0.45)])
    lifts = segment_lifts(m)
    assert len(lifts) == 2 and all(l.signal == "hands" for l in lifts)
    for lift, (a, b, depth) in zip(lifts, [(40, 100, 0.5), (180, 240, 0.45)]):
        assert abs(lift.bottom - (a + b) / 2) <= 1
        # the tolerance is 10 % of the depth: a cosine dip is within it for ~20 % of its
        # half-length at each end, i.e. ~6 frames here, plus smoothing
        assert a <= lift.start <= a + 8 and b - 8 <= lift.end <= b
        np.testing.assert_allclose(lift.depth_m, depth, rtol=0.06)  # smoothing shaves the tip


def test_segment_lifts_pelvis_and_none():
    m = motion_with_dips([(60, 120, 0.4)], what="body")
    (lift,) = segment_lifts(m, signal="pelvis")
    assert lift.signal == "pelvis" and abs(lift.bottom - 90) <= 1
    assert segment_lifts(motion_with_dips([(60, 120, 0.1)])) == []  # arm swing, not a lift
    assert segment_lifts(motion_with_dips([])) == []
    hands = motion_with_dips([(60, 120, 0.4)])
    assert len(segment_lifts(hands)) == 1 and segment_lifts(hands, signal="pelvis") == []
    noj = Motion3D(positions=hands.positions[:, :5], fps=30.0, joints=JOINTS[:5])
    assert segment_lifts(noj) == []  # auto falls back to the pelvis, which stays put
    with pytest.raises(UnknownJointError):
        segment_lifts(noj, signal="hands")
    with pytest.raises(InvalidValueError):
        segment_lifts(np.zeros((3, 21, 3)))


@pytest.mark.parametrize("clip,n", [("115_02", 1), ("115_06", 1), ("115_09", 1),
                                    ("115_10", 1), ("02_06", 6)])
def test_segment_lifts_on_real_lifts(clip, n):
    m = Motion3D.load_npz(MOCAP / "lifting" / f"{clip}.npz")
    lifts = segment_lifts(m)
    assert len(lifts) == n  # 02_06: "bend over, scoop up, rise" six times
    for l in lifts:
        assert l.start < l.bottom < l.end and l.depth_m > 0.3


def test_no_lifts_in_walking():
    for clip in ("07_01", "08_07"):  # 08_07: exaggerated stride, large arm swing
        m = Motion3D.load_npz(MOCAP / "walking" / f"{clip}.npz")
        assert segment_lifts(m) == []


def test_lift_report_by_hand():
    F = 300
    m = motion_with_dips([(40, 100, 0.5)], F=F)
    lumbar = np.zeros(F)
    lumbar[50:90] = 120.0
    lumbar[70] = -150.0
    res = make_result(F=F, lumbar=lumbar, positions=m.positions)
    (rep,) = lift_report(res)
    assert rep.start <= 50 and rep.end >= 89
    expected = 39 * 120.0 ** 2 + 150.0 ** 2  # every non-zero frame lies inside the lift
    np.testing.assert_allclose(rep.e_lv, expected, rtol=1e-12)
    np.testing.assert_allclose(rep.e_lv_integral, expected / 30.0, rtol=1e-12)
    assert rep.peak_torque_Nm == 120.0 and rep.peak_abs_torque_Nm == 150.0
    assert rep.peak_frame == 70 and rep.peak_torque_Nm_per_kg == 150.0 / 80.0
    assert len(rep.torque_Nm) == rep.end - rep.start + 1 == len(rep.time_s)
    np.testing.assert_allclose(rep.time_s[0], rep.start / 30.0)
    json.dumps(rep.as_dict(), allow_nan=False)
    # explicit lifts
    (r2,) = lift_report(res, lifts=[Lift(70, 70, 70, 0.0, "hands")])
    assert r2.e_lv == 150.0 ** 2
    with pytest.raises(InvalidValueError, match="outside"):
        lift_report(res, lifts=[Lift(10, 400, 20, 0.0, "hands")])


# ------------------------------------------------------------------------ summary
def test_summary_by_hand():
    F = 60
    t = np.arange(F) / 30.0
    tau = np.zeros((F, 29))
    knee = DOF_NAMES.index("l_shank.flexion")
    hip = [DOF_NAMES.index(f"r_thigh.{d}") for d in ("flexion", "abduction", "rotation")]
    tau[:, knee] = -90.0 * np.sin(2 * np.pi * t)
    tau[:, hip[0]] = 40.0
    tau[:, hip[1]] = -65.0
    ff = np.zeros((F, 2, 3))
    ff[:, 0, 2] = 700.0
    ff[10, 0, 2] = 900.0
    ff[:, 1, 2] = np.linspace(0, 600, F)
    lumbar = np.full(F, 30.0)
    cam = CameraPath(position=np.zeros((F, 3)), rotation=np.broadcast_to(np.eye(3), (F, 3, 3)),
                     model="weak_perspective", scale=np.ones(F), focal_px=np.full(F, np.nan),
                     image_size=(640, 480), residual_px=np.r_[np.full(F - 1, 2.0), np.nan])
    res = make_result(F=F, torques=tau, foot_forces=ff, lumbar=lumbar, camera=cam)
    s = summary(res)
    json.dumps(s, allow_nan=False)  # strict JSON for the batch output
    assert s["frames"] == 60 and s["duration_s"] == 2.0 and s["fps"] == 30.0
    np.testing.assert_allclose(s["peak_torque_Nm"]["l_shank.flexion"],
                               90.0 * np.abs(np.sin(2 * np.pi * t)).max())
    np.testing.assert_allclose(s["peak_torque_Nm_per_kg"]["l_shank.flexion"],
                               s["peak_torque_Nm"]["l_shank.flexion"] / 80.0)
    assert "pelvis.tx" not in s["peak_torque_Nm"] and len(s["peak_torque_Nm"]) == 23
    assert s["peak_joint_torque_Nm"]["r_hip"] == 65.0  # the largest of its three DOF
    assert s["peak_joint_torque_Nm"]["l_knee"] == s["peak_torque_Nm"]["l_shank.flexion"]
    assert set(s["peak_joint_torque_Nm"]) == {j for j, _ in JOINT_DOFS}
    assert {"lumbar", "neck", "l_knee", "r_ankle", "l_elbow"} <= set(s["peak_joint_torque_Nm"])
    assert s["peak_vertical_grf_N"] == {"l_foot": 900.0, "r_foot": 600.0, "total": 1300.0}
    np.testing.assert_allclose(s["peak_vertical_grf_bw"]["total"], 1300.0 / (80.0 * G))
    np.testing.assert_allclose(s["e_lv_N2m2"], 60 * 900.0)
    np.testing.assert_allclose(s["e_lv_integral_N2m2s"], 60 * 900.0 / 30.0)
    assert s["peak_lumbar_torque_Nm"] == 30.0
    assert s["knn_distance"] == 0.5 and s["reprojection_px"] == 2.0
    assert s["camera_model"] == "weak_perspective" and s["camera_residual_px"] == 2.0
    np.testing.assert_allclose(list(s["bone_length_std_m"].values()), 0.0, atol=1e-12)
    assert s["foot_penetration_max_m"] == 0.0 and s["lifts"] == 0
    res_nan = replace(res, knn_distance=float("nan"))
    assert summary(res_nan)["knn_distance"] is None
    with pytest.raises(InvalidValueError, match="Result"):
        summary({"frames": 1})


# --------------------------------------------------------------- plausibility metrics
def test_bone_length_stats_rigid_and_oscillating():
    F = 120
    rng = np.random.default_rng(0)
    pos = np.repeat(TEMPLATE[None], F, 0) + rng.normal(0, 1, (F, 1, 3))  # rigid translation
    st = bone_length_stats(pos, JOINTS)
    np.testing.assert_allclose(st["bones"]["l_knee-l_ankle"]["mean_m"], 0.42, rtol=1e-12)
    np.testing.assert_allclose(st["max_std_m"], 0.0, atol=1e-12)  # float rounding only
    assert len(st["bones"]) == 20
    a = 0.02
    k = np.arange(F)
    pos[:, J["l_ankle"], 2] -= a * np.sin(2 * np.pi * k / 30)  # 4 whole periods
    st = bone_length_stats(pos, JOINTS)
    shank = st["bones"]["l_knee-l_ankle"]
    np.testing.assert_allclose(shank["std_m"], a / np.sqrt(2), rtol=1e-9)  # std of a sine
    np.testing.assert_allclose(shank["mean_m"], 0.42, rtol=1e-12)
    assert st["max_std_m"] == max(b["std_m"] for b in st["bones"].values())
    with pytest.raises(ShapeError):
        bone_length_stats(pos[:, :3], JOINTS)


def test_foot_penetration_by_hand():
    F = 10
    pos = np.repeat(TEMPLATE[None], F, 0)
    pos[3, J["l_heel"], 2] = -0.02
    pos[4, J["r_toe"], 2] = -0.005
    pos[4, J["l_heel"], 2] = -0.001
    pen = foot_penetration(pos, JOINTS)
    assert pen["max_m"] == 0.02
    np.testing.assert_allclose(pen["mean_m"], (0.02 + 0.005) / F)
    np.testing.assert_allclose(pen["frames_fraction"], 0.2)
    assert pen["per_point_max_m"]["r_toe"] == 0.005 and pen["per_point_max_m"]["r_heel"] == 0
    with pytest.raises(UnknownJointError):
        foot_penetration(pos[:, :5], JOINTS[:5])


def test_foot_sliding_by_hand():
    F, fps = 31, 30.0
    pos = np.repeat(TEMPLATE[None], F, 0)
    t = np.arange(F) / fps
    pos[:, J["l_heel"], 0] += 0.1 * t            # slides at 0.1 m/s on the ground
    pos[:, [J["r_heel"], J["r_toe"]], 2] = 0.2   # right foot in the air
    s = foot_sliding(pos, JOINTS, fps)
    assert s["per_point"]["l_heel"]["mean_speed_m_s"] == pytest.approx(0.1, rel=1e-9)
    assert s["per_point"]["l_heel"]["distance_m"] == pytest.approx(0.1, rel=1e-9)  # 1 s
    assert s["per_point"]["l_toe"]["mean_speed_m_s"] == 0.0
    assert np.isnan(s["per_point"]["r_heel"]["mean_speed_m_s"])
    np.testing.assert_allclose(s["mean_speed_m_s"], 0.05, rtol=1e-9)  # two points in contact
    np.testing.assert_allclose(s["max_speed_m_s"], 0.1, rtol=1e-9)
    np.testing.assert_allclose(s["contact_fraction"], 0.5)
    # an explicit contact mask: the heel only touches in the first half
    mask = np.zeros((F, 4), bool)
    mask[:16, 0] = True
    s2 = foot_sliding(pos, JOINTS, fps, contact=mask)
    np.testing.assert_allclose(s2["distance_m"], 0.1 * 15 / 30, rtol=1e-9)
    # ground=None: contact relative to each point's own lowest height (mocap joint centres)
    lifted = pos.copy()
    lifted[..., 2] += 0.06
    s3 = foot_sliding(lifted, JOINTS, fps, ground=None)
    np.testing.assert_allclose(s3["distance_m"], s["distance_m"], rtol=1e-9)
    assert foot_sliding(lifted, JOINTS, fps)["contact_fraction"] == 0.0
    with pytest.raises(ShapeError):
        foot_sliding(pos, JOINTS, fps, contact=mask[:, :2])


def test_real_walk_plausibility_numbers():
    m = Motion3D.load_npz(MOCAP / "walking" / "07_01.npz")
    st = bone_length_stats(m.positions, m.joints)
    assert st["max_std_m"] < 0.005  # BVH-derived joints: near-rigid bones
    s = foot_sliding(m.positions, m.joints, m.fps, ground=None)
    assert 0.0 < s["contact_fraction"] < 0.8 and s["mean_speed_m_s"] < 0.5
