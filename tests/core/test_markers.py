"""Joint-centre rules on synthetic markers: exact formulas, invariance, CAST, detection, errors."""
from pathlib import Path

import numpy as np
import pytest

from core.errors import InvalidValueError, ShapeError, UnknownJointError
from core.io.markers import (DEFAULT_WIDTHS, MARKER_SETS, MarkerData, MarkerSet,
                             compute_joint_centres, detect_marker_set, hip_centres_harrington,
                             lumbar_centre_reed, markers_to_motion, neck_centre_reed,
                             pelvis_frame, rigid_fit, shoulder_centre_rab, static_mean)

ROOT = Path(__file__).resolve().parents[2]


def _rot(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


# A standing pelvis in the canonical axes (X right, Y forward, Z up), metres.
R_ASIS = np.array([[0.125, 0.0, 1.0]])
L_ASIS = np.array([[-0.125, 0.0, 1.0]])
MID_PSIS = np.array([[0.0, -0.16, 1.0]])


def test_pelvis_frame_is_orthonormal_right_handed():
    o, ax = pelvis_frame(R_ASIS, L_ASIS, MID_PSIS)
    np.testing.assert_allclose(o, [[0, 0, 1.0]], atol=1e-15)
    # x anterior (+Y), y superior (+Z), z right (+X)
    np.testing.assert_allclose(ax[0], [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-15)
    assert np.isclose(np.linalg.det(ax[0]), 1.0)


def test_harrington_coefficients_exact():
    r, l = hip_centres_harrington(R_ASIS, L_ASIS, MID_PSIS)
    # PW = 250 mm, PD = 160 mm: x = -0.24*160 - 9.9 = -48.3, y = -0.30*250 - 10.9 = -85.9,
    # z = 0.33*250 + 7.3 = 89.8 (mm, pelvis frame) -> canonical axes
    np.testing.assert_allclose(r, [[0.0898, -0.0483, 1.0 - 0.0859]], atol=1e-12)
    np.testing.assert_allclose(l, [[-0.0898, -0.0483, 1.0 - 0.0859]], atol=1e-12)
    r2, _ = hip_centres_harrington(R_ASIS, L_ASIS, MID_PSIS, pelvic_width=0.2, pelvic_depth=0.1)
    np.testing.assert_allclose(r2, [[0.0733, -0.0339, 1.0 - 0.0709]], atol=1e-12)


def test_harrington_rigid_invariance():
    rng = np.random.default_rng(1)
    rot = np.stack([_rot(rng) for _ in range(5)])
    t = rng.normal(size=(5, 3))
    move = lambda p: np.einsum("fij,fj->fi", rot, np.repeat(p, 5, axis=0)) + t  # noqa: E731
    r0, l0 = hip_centres_harrington(R_ASIS, L_ASIS, MID_PSIS)
    r1, l1 = hip_centres_harrington(move(R_ASIS), move(L_ASIS), move(MID_PSIS))
    np.testing.assert_allclose(r1, move(r0), atol=1e-12)  # pure geometry: round-off only
    np.testing.assert_allclose(l1, move(l0), atol=1e-12)


def test_reed_lumbar_and_neck_and_rab_shoulder():
    lj = lumbar_centre_reed(R_ASIS, L_ASIS, MID_PSIS)
    np.testing.assert_allclose(lj, [[0.0, -0.264 * 0.25, 1.0 + 0.126 * 0.25]], atol=1e-12)
    c7 = np.array([[0.0, -0.08, 1.45]])
    ij = np.array([[0.0, 0.07, 1.45]])  # 0.15 m in front of C7
    up = np.array([[0.0, 0.0, 1.0]])
    neck = neck_centre_reed(c7, ij, up)
    a = np.deg2rad(8)
    np.testing.assert_allclose(neck, c7 + 0.55 * 0.15 * np.array([[0, np.cos(a), np.sin(a)]]),
                               atol=1e-12)
    acr = np.array([[0.18, 0.0, 1.45]])
    np.testing.assert_allclose(shoulder_centre_rab(acr, 2 * up, 0.36),
                               [[0.18, 0.0, 1.45 - 0.17 * 0.36]], atol=1e-12)


def test_rigid_fit_recovers_motion_and_ignores_gaps():
    rng = np.random.default_rng(2)
    ref = rng.normal(size=(5, 3)) * 0.1
    rot = np.stack([_rot(rng) for _ in range(20)])
    t = rng.normal(size=(20, 3))
    cur = np.einsum("fij,kj->fki", rot, ref) + t[:, None]
    cur[3, 1] = np.nan  # a gap: 4 markers left
    cur[7, :3] = np.nan  # only 2 markers: no fit
    R, tt = rigid_fit(ref, cur)
    good = np.arange(20) != 7
    np.testing.assert_allclose(R[good], rot[good], atol=1e-10)  # noise-free: exact
    np.testing.assert_allclose(tt[good], t[good], atol=1e-10)
    assert np.isnan(R[7]).all() and np.isnan(tt[7]).all()
    with pytest.raises(ShapeError):
        rigid_fit(ref, cur[:, :3])


def test_rigid_fit_never_returns_a_reflection():
    rng = np.random.default_rng(3)
    ref = rng.normal(size=(4, 3))
    cur = (ref * [1, 1, -1])[None]  # mirrored cluster: best proper rotation, det +1
    R, _ = rigid_fit(ref, cur)
    assert np.isclose(np.linalg.det(R[0]), 1.0)


# ---------------------------------------------------------------------------- a synthetic body
def _body(n=4, *, with_medial=True, names=None):
    """A standing subject in the OpenSim Gait2354 naming, all frames equal."""
    pts = {
        "R.ASIS": [0.125, 0.0, 1.0], "L.ASIS": [-0.125, 0.0, 1.0], "V.Sacral": [0.0, -0.16, 1.0],
        "R.Knee.Lat": [0.15, 0.0, 0.52], "L.Knee.Lat": [-0.15, 0.0, 0.52],
        "R.Ankle.Lat": [0.14, 0.0, 0.09], "L.Ankle.Lat": [-0.14, 0.0, 0.09],
        "R.Heel": [0.1, -0.06, 0.05], "L.Heel": [-0.1, -0.06, 0.05],
        "R.Toe.Med": [0.06, 0.15, 0.03], "R.Toe.Lat": [0.14, 0.14, 0.03],
        "L.Toe.Med": [-0.06, 0.15, 0.03], "L.Toe.Lat": [-0.14, 0.14, 0.03],
        "R.Acromium": [0.18, -0.02, 1.45], "L.Acromium": [-0.18, -0.02, 1.45],
        "R.Temple": [0.07, 0.06, 1.62], "L.Temple": [-0.07, 0.06, 1.62],
        # thigh and shank clusters
        "R.Thigh.Upper": [0.16, 0.02, 0.80], "R.Thigh.Front": [0.12, 0.07, 0.70],
        "R.Thigh.Rear": [0.16, -0.04, 0.65],
        "R.Shank.Upper": [0.14, 0.02, 0.40], "R.Shank.Front": [0.11, 0.06, 0.33],
        "R.Shank.Rear": [0.14, -0.04, 0.28],
    }
    if with_medial:
        pts.update({"R.Knee.Med": [0.03, 0.0, 0.52], "L.Knee.Med": [-0.03, 0.0, 0.52],
                    "R.Ankle.Med": [0.05, 0.0, 0.09], "L.Ankle.Med": [-0.05, 0.0, 0.09]})
    keys = list(pts) if names is None else names
    pos = np.repeat(np.array([[pts[k] for k in keys]]), n, axis=0)
    return MarkerData(tuple(keys), pos, 100.0, "synthetic")


def test_rules_on_a_standing_body():
    jc = compute_joint_centres(_body())
    assert jc.marker_set == "opensim_gait2354"
    np.testing.assert_allclose(jc.positions["r_knee"][0], [0.09, 0.0, 0.52], atol=1e-12)
    np.testing.assert_allclose(jc.positions["l_ankle"][0], [-0.095, 0.0, 0.09], atol=1e-12)
    np.testing.assert_allclose(jc.positions["r_toe"][0], [0.10, 0.145, 0.03], atol=1e-12)
    np.testing.assert_allclose(jc.positions["pelvis"][0], [0.0, -0.0483, 1.0 - 0.0859],
                               atol=1e-12)
    np.testing.assert_allclose(jc.positions["neck"][0], [0.0, -0.02, 1.45], atol=1e-12)
    np.testing.assert_allclose(jc.positions["thorax"][0],
                               0.5 * (jc.positions["lumbar"][0] + jc.positions["neck"][0]))
    assert {"neck", "thorax", "head"} <= set(jc.approximate)
    assert set(jc.missing) == {"l_elbow", "l_wrist", "r_elbow", "r_wrist"}
    # the shoulder drops along the trunk axis (pelvis -> acromion midpoint)
    trunk = jc.positions["neck"][0] - jc.positions["pelvis"][0]
    drop = np.array([0.18, -0.02, 1.45]) - jc.positions["r_shoulder"][0]
    np.testing.assert_allclose(np.cross(drop, trunk), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(drop), 0.17 * 0.36, atol=1e-12)


def test_lateral_only_knee_shift_and_widths():
    md = _body(with_medial=False)
    jc = compute_joint_centres(md)
    lat = md.marker("R.Knee.Lat")[0]
    knee = jc.positions["r_knee"][0]
    np.testing.assert_allclose(np.linalg.norm(knee - lat), DEFAULT_WIDTHS["knee"] / 2,
                               atol=1e-12)
    assert knee[0] < lat[0]  # medial (towards -X for the right leg)
    thigh = jc.positions["r_hip"][0] - lat
    assert abs(np.dot(knee - lat, thigh)) < 1e-12  # perpendicular to the thigh axis
    assert "r_knee" in jc.approximate and "l_ankle" in jc.approximate
    jc2 = compute_joint_centres(md, widths={"knee": 0.1})
    np.testing.assert_allclose(np.linalg.norm(jc2.positions["l_knee"][0] -
                                              md.marker("L.Knee.Lat")[0]), 0.05, atol=1e-12)
    with pytest.raises(InvalidValueError, match="unknown width"):
        compute_joint_centres(md, widths={"hip": 0.1})
    with pytest.raises(InvalidValueError, match=r"width 'knee' must be in \(0, 0.5\)"):
        compute_joint_centres(md, widths={"knee": -1.0})


def test_cast_recovers_knee_centres_from_a_static_trial():
    rng = np.random.default_rng(4)
    static = _body(3)
    truth = compute_joint_centres(static)
    # dynamic trial: no knee/ankle markers; the right shank cluster moves rigidly
    keep = [n for n in static.names if "Knee" not in n and "Ankle" not in n]
    dyn_pos = np.repeat(static.positions[:1, [static.names.index(n) for n in keep]], 6, axis=0)
    shank = [keep.index(n) for n in keep if n.startswith("R.Shank")]
    rot = np.stack([_rot(rng) for _ in range(6)])
    t = rng.normal(size=(6, 3)) * 0.05
    centre = np.array([0.1, 0.0, 0.4])
    dyn_pos[:, shank] = np.einsum("fij,fkj->fki", rot, dyn_pos[:, shank] - centre) + \
        centre + t[:, None]
    dyn = MarkerData(tuple(keep), dyn_pos, 100.0, "dyn")
    assert "r_knee" not in compute_joint_centres(dyn).positions
    jc = compute_joint_centres(dyn, static=static)
    expect = np.einsum("fij,j->fi", rot, truth.positions["r_knee"][0] - centre) + centre + t
    np.testing.assert_allclose(jc.positions["r_knee"], expect, atol=1e-12)  # noise-free
    assert jc.rules["r_knee"].startswith("CAST from static trial") and "r_shank" in \
        jc.rules["r_knee"]
    assert "l_knee" not in jc.positions  # the left leg has no cluster in this set-up


def test_static_mean_and_widths_from_static():
    static = _body(3)
    sm = static_mean(static)
    assert sm.positions.shape == (1, static.n_markers, 3)
    dyn = _body(with_medial=False)
    jc = compute_joint_centres(dyn, static=static)
    # without clusters for the left knee, the lateral shift uses the static's knee width 0.12 m
    np.testing.assert_allclose(np.linalg.norm(jc.positions["l_knee"][0] -
                                              dyn.marker("L.Knee.Lat")[0]), 0.06, atol=1e-12)


def test_all_nan_marker_counts_as_absent():
    md = _body()
    pos = md.positions.copy()
    pos[:, md.names.index("R.Knee.Med")] = np.nan
    jc = compute_joint_centres(MarkerData(md.names, pos, md.fps, "x"))
    assert "shifted medially" in jc.rules["r_knee"]  # the lateral-only rule, for the clip


@pytest.mark.parametrize("names, expected", [
    (["R.ASIS", "L.ASIS", "V.Sacral", "R.Thigh.Upper", "R.Shank.Upper", "R.Heel", "R.Toe.Tip",
      "R.Acromium", "Top.Head"], "opensim_gait2354"),
    (["L_IAS", "R_IAS", "L_IPS", "R_IPS", "L_FLE", "L_FME", "CV7", "SNJ"], "qualisys_isb"),
    (["RASI", "LASI", "SACR", "RKNE", "LKNE", "RANK", "LANK", "RHEE", "RTOE", "C7", "CLAV"],
     "plugin_gait"),
    (["Nose", "Neck", "RShoulder", "RElbow", "RWrist", "RHip", "RKnee", "RAnkle", "LHip"],
     "openpose"),
    (["subj:asisr", "SUBJ:ASISL", "subj:PSISr", "subj:PSISl", "subj:T1", "subj:STER",
      "subj:XIPH", "subj:EPICl"], "pyomeca_upper"),
])
def test_detect_marker_set(names, expected):
    assert detect_marker_set(names).name == expected


def test_detect_rejects_unknown_and_two_subjects():
    with pytest.raises(UnknownJointError, match="no known marker set"):
        detect_marker_set(["a", "b", "c", "d"], source="f.c3d")
    md = MarkerData(("s1:RASI", "s2:RASI", "LASI", "SACR"), np.zeros((2, 4, 3)), 100.0, "two")
    with pytest.raises(UnknownJointError, match="multi-subject"):
        compute_joint_centres(md, "plugin_gait")


def test_custom_marker_set_and_bad_roles():
    custom = MarkerSet("mine", "test", roles={"r_heel": ("HeelR",), "l_heel": ("HeelL",)})
    md = MarkerData(("HeelR", "HeelL"), np.ones((3, 2, 3)), 50.0, "c")
    m = markers_to_motion(md, custom)
    assert m.joints == ("l_heel", "r_heel") and m.fps == 50.0 and len(m.missing) == 19
    with pytest.raises(UnknownJointError, match="unknown roles"):
        MarkerSet("bad", "x", roles={"r_kneecap": ("K",)})
    nothing = MarkerSet("none", "x", roles={"r_heel": ("Absent",)})
    with pytest.raises(UnknownJointError, match="no canonical joint can be computed"):
        markers_to_motion(md, nothing)


def test_marker_data_validation():
    with pytest.raises(ShapeError, match=r"\(F, M, 3\)"):
        MarkerData(("a",), np.zeros((3, 1, 2)), 10.0)
    with pytest.raises(ShapeError, match="2 marker names for 1 markers"):
        MarkerData(("a", "b"), np.zeros((3, 1, 3)), 10.0)
    with pytest.raises(UnknownJointError, match="duplicate marker name"):
        MarkerData(("a", "a"), np.zeros((3, 2, 3)), 10.0)
    pos = np.zeros((3, 1, 3))
    pos[1, 0, 2] = np.inf
    with pytest.raises(InvalidValueError, match="frame 1: joint 'a': infinite"):
        MarkerData(("a",), pos, 10.0, "f")
    with pytest.raises(InvalidValueError, match="fps"):
        MarkerData(("a",), np.zeros((3, 1, 3)), 0.0)
    md = MarkerData(("a",), np.arange(9.0).reshape(3, 1, 3), 10.0, "f", time0=1.0)
    assert md.frames(1, 3).time0 == pytest.approx(1.1) and md.frames(1, 3).n_frames == 2
    with pytest.raises(UnknownJointError, match="marker not in this file"):
        md.marker("b")
    with pytest.raises(ShapeError, match="MarkerData"):
        compute_joint_centres(np.zeros((3, 1, 3)))


def test_docs_cover_every_marker_set():
    text = (ROOT / "docs" / "marker_rules.md").read_text(encoding="utf-8")
    for name in MARKER_SETS:
        assert f"`{name}`" in text, name
    for ref in ("Harrington", "Reed", "Rab", "Dumas", "Cappozzo", "Söderkvist"):
        assert ref in text
