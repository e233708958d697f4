"""C3D reader (ezc3d): markers -> joints, force plates, events, bad input."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ezc3d  # a pinned dependency (requirements-dev.txt): fail, never skip, without it

from core.errors import (EmptyInputError, InputFormatError, InvalidValueError,  # noqa: E402
                         UnknownJointError)
from core.io import read_motion  # noqa: E402
from core.io.c3d import (read_c3d, read_c3d_events, read_c3d_force_plates,  # noqa: E402
                         read_c3d_markers)
from core.io.markers import compute_joint_centres  # noqa: E402
from core.skeleton import JOINTS  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
C3D = ROOT / "sample_data" / "c3d"
QUALISYS = C3D / "Qualisys.c3d"
BMC = C3D / "BMC_Gait.c3d"
PYOMECA = C3D / "markers_analogs_first50.c3d"


@pytest.fixture(scope="module")
def qualisys():
    return read_c3d(QUALISYS)


@pytest.fixture(scope="module")
def bmc():
    return read_c3d(BMC)


def _length(m, a, b):
    return np.linalg.norm(m.joint(a) - m.joint(b), axis=1)


# ---------------------------------------------------------------------------- Qualisys
def test_qualisys_markers_units_and_clock():
    md = read_c3d_markers(QUALISYS)
    assert md.positions.shape == (340, 55, 3) and md.fps == 200.0
    assert md.names[:4] == ("L_IAS", "L_IPS", "R_IPS", "R_IAS")
    # header first frame 705 (1-based) -> frame 0 at 704 / 200 s
    np.testing.assert_allclose(md.time0, 3.52, rtol=0, atol=1e-12)
    raw = ezc3d.c3d(str(QUALISYS))["data"]["points"]
    np.testing.assert_allclose(md.positions * 1e3, np.transpose(raw[:3], (2, 1, 0)),
                               rtol=0, atol=1e-9)  # mm -> m, Z-up lab kept as is


def test_qualisys_every_joint_anatomical(qualisys):
    assert qualisys.joints == JOINTS and qualisys.missing == ()
    assert qualisys.n_frames == 340 and qualisys.fps == 200.0
    assert np.isfinite(qualisys.positions).all()
    jc = compute_joint_centres(read_c3d_markers(QUALISYS))
    assert jc.marker_set == "qualisys_isb" and jc.approximate == ()
    assert jc.rules["r_knee"] == "midpoint of femoral epicondyles"
    assert jc.rules["neck"].startswith("Reed 1999 / Dumas 2007 C7/T1")
    assert jc.rules["thorax"] == "midpoint of T8 (T10) and xiphoid"


def test_qualisys_z_up_and_plausible(qualisys):
    head, pelvis = qualisys.joint("head"), qualisys.joint("pelvis")
    assert np.all(head[:, 2] > pelvis[:, 2] + 0.5)
    order = ["pelvis", "lumbar", "thorax", "neck", "head"]  # the spine goes up
    z = np.stack([qualisys.joint(j)[:, 2].mean() for j in order])
    assert np.all(np.diff(z) > 0.05)
    for s in "lr":
        assert 0.05 < qualisys.joint(f"{s}_ankle")[:, 2].min() < 0.12
        assert qualisys.joint(f"{s}_toe")[:, 2].min() < 0.05
    d = _length(qualisys, "r_hip", "l_hip")
    assert np.all((0.15 < d) & (d < 0.25))  # measured 0.173 m
    md = read_c3d_markers(QUALISYS)
    for s, asis in (("r", "R_IAS"), ("l", "L_IAS")):
        a = md.marker(asis)
        hip = qualisys.joint(f"{s}_hip")
        assert np.all(hip[:, 2] < a[:, 2] - 0.05)
        # medial: the left ASIS is at +Y (walking along +X), so the left hip has smaller Y
        sign = 1 if s == "l" else -1
        assert np.all(sign * (a[:, 1] - hip[:, 1]) > 0.01)
    for s in "lr":
        assert _length(qualisys, f"{s}_hip", f"{s}_knee").std() < 0.008  # measured 6.6/5.5 mm
        assert _length(qualisys, f"{s}_knee", f"{s}_ankle").std() < 0.005  # measured 3.6/3.4
        assert _length(qualisys, f"{s}_shoulder", f"{s}_elbow").std() < 0.004


def test_qualisys_force_plates(qualisys):
    plates = qualisys.force_plates
    assert len(plates) == 2
    peaks = []
    for p in plates:
        assert p.rate == 2000.0 and p.force.shape == (3400, 3)
        fz = p.force[:, 2]
        peaks.append(fz.max())
        loaded = fz >= 20.0
        # CoP inside the plate (corners in metres, same frame as the markers) where loaded
        lo, hi = p.corners.min(axis=0), p.corners.max(axis=0)
        cop = p.cop[loaded]
        assert np.all((cop[:, :2] >= lo[:2]) & (cop[:, :2] <= hi[:2]))
        np.testing.assert_allclose(cop[:, 2], 0.0, atol=1e-9)  # plates level with the floor
        assert np.isnan(p.cop[~loaded]).all() and np.all(p.moment[~loaded] == 0)
        assert np.abs(p.moment).max() < 10.0  # free moment, N m (measured 3.4 / 4.1)
        assert np.abs(fz).min() >= 0 and fz.min() > -20  # ground reaction on the subject: up
    # INDEX.md / ezc3d: peak vertical GRF 808 / 840 N
    np.testing.assert_allclose(peaks, [808.43, 839.72], atol=0.01)


def test_qualisys_events_and_plate_timing(qualisys):
    ev = qualisys.events
    assert [e.label for e in ev] == ["LHS", "RTO", "RHS", "LTO", "LHS", "RTO", "RHS"]
    assert [e.context for e in ev] == ["Left", "Right", "Right", "Left", "Left", "Right",
                                       "Right"]
    np.testing.assert_allclose([e.time for e in ev],
                               [3.59, 3.685, 4.05, 4.16, 4.535, 4.65, 5.03], atol=1e-6)
    assert all(qualisys.time[0] <= e.time <= qualisys.time[-1] for e in ev)
    # plate 1 takes the left heel strike at 3.59 s; plate 2 the right one at 4.05 s
    for p, t_hs, t_to in ((qualisys.force_plates[0], 3.59, 4.16),
                          (qualisys.force_plates[1], 4.05, 4.65)):
        on = np.flatnonzero(p.force[:, 2] > 20.0)
        t_on, t_off = qualisys.time0 + on[0] / p.rate, qualisys.time0 + on[-1] / p.rate
        assert abs(t_on - t_hs) < 0.02 and abs(t_off - t_to) < 0.03
    assert read_c3d_events(QUALISYS) == ev


def test_read_motion_dispatches_c3d():
    m = read_motion(QUALISYS, force_plates=False)
    assert m.joints == JOINTS and m.force_plates == () and len(m.events) == 7


# ---------------------------------------------------------------------------- BMC_Gait
def test_bmc_duplicate_labels_resolved_by_descriptions(bmc):
    md = read_c3d_markers(BMC)
    assert md.positions.shape == (487, 33, 3) and md.fps == 100.0 and md.time0 == 0.0
    assert "R.Knee.Medial" in md.names and "L.Ankle.Medial" in md.names
    assert len(set(md.names)) == 33
    assert compute_joint_centres(md).marker_set == "bmc_gait"
    assert bmc.missing == ("head",)
    # the medial knee (second RKNE) is medial: nearer the midline (pelvis Y) than the lateral
    lat, med = md.marker("R.Knee"), md.marker("R.Knee.Medial")
    mid = bmc.joint("pelvis")[:, 1]
    ok = np.isfinite(lat[:, 1]) & np.isfinite(mid)
    assert np.all(np.abs(med[ok, 1] - mid[ok]) < np.abs(lat[ok, 1] - mid[ok]))


def test_bmc_gaps_and_plausibility(bmc):
    pelvis = bmc.joint("pelvis")
    visible = np.isfinite(pelvis).all(axis=1)
    assert 0.3 < visible.mean() < 0.5  # markers seen in 40 % of the 487 frames
    assert np.isnan(bmc.positions[~visible][:, bmc.joints.index("l_hip")]).all()
    v = visible
    both = v & np.isfinite(bmc.joint("neck")).all(axis=1)  # C7 / IJ have their own gaps
    assert both.sum() > 150
    assert np.all(bmc.joint("neck")[both, 2] > pelvis[both, 2] + 0.4)
    for s in "lr":
        assert _length(bmc, f"{s}_hip", f"{s}_knee")[v].std() < 0.005  # measured 3.2 / 4.0 mm
        assert _length(bmc, f"{s}_knee", f"{s}_ankle")[v].std() < 0.006  # measured 4.8 / 4.1
    d = _length(bmc, "r_hip", "l_hip")[v]
    assert np.all((0.15 < d) & (d < 0.25))


def test_bmc_force_plates(bmc):
    assert len(bmc.force_plates) == 2 and bmc.events == ()
    peaks = [p.force[:, 2].max() for p in bmc.force_plates]
    np.testing.assert_allclose(peaks, [798.66, 855.40], atol=0.01)  # ezc3d platform filter
    for p in bmc.force_plates:
        assert p.rate == 1000.0
        lo, hi = p.corners.min(axis=0), p.corners.max(axis=0)
        cop = p.cop[p.force[:, 2] > 100.0]  # the heel-strike transient is noisy below 100 N
        assert np.all((cop[:, :2] >= lo[:2]) & (cop[:, :2] <= hi[:2]))


# ---------------------------------------------------------------------------- pyomeca
def test_pyomeca_upper_body_only():
    m = read_c3d(PYOMECA)
    assert m.n_frames == 50 and m.fps == 100.0 and m.force_plates == () and m.events == ()
    assert set(m.missing) == {"head", "l_shoulder", "l_elbow", "l_wrist", "l_knee", "l_ankle",
                              "l_heel", "l_toe", "r_knee", "r_ankle", "r_heel", "r_toe"}
    md = read_c3d_markers(PYOMECA)
    assert md.names[8] == "Daphnee:ASISr"  # subject prefix kept in names, ignored in matching
    np.testing.assert_allclose(m.joint("r_elbow"),
                               0.5 * (md.marker("Daphnee:EPICl") + md.marker("Daphnee:EPICm")),
                               atol=1e-15)
    assert compute_joint_centres(md).marker_set == "pyomeca_upper"
    ok = np.isfinite(m.joint("neck")).all(axis=1) & np.isfinite(m.joint("pelvis")).all(axis=1)
    assert np.all(m.joint("neck")[ok, 2] > m.joint("pelvis")[ok, 2] + 0.3)


def test_up_axis_y_maps_like_trc():
    z = read_c3d_markers(PYOMECA)
    y = read_c3d_markers(PYOMECA, up_axis="y")
    np.testing.assert_array_equal(y.positions, z.positions[..., [2, 0, 1]])
    with pytest.raises(InvalidValueError, match="up_axis"):
        read_c3d_markers(PYOMECA, up_axis="up")


# ---------------------------------------------------------------------------- bad input
def _write(path, labels, n_frames=10, rate=100.0, descriptions=None):
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(labels)
    if descriptions is not None:
        c["parameters"]["POINT"]["DESCRIPTIONS"]["value"] = tuple(descriptions)
    rng = np.random.default_rng(0)
    pts = np.ones((4, len(labels), n_frames))
    pts[:3] = rng.normal(500.0, 100.0, (3, len(labels), n_frames))
    c["data"]["points"] = pts
    c.write(str(path))
    return path


def test_c3d_without_points(tmp_path):
    c = ezc3d.c3d()
    c["parameters"]["ANALOG"]["RATE"]["value"] = [1000.0]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = ("EMG1",)
    c["data"]["analogs"] = np.zeros((1, 1, 100))
    c["data"]["points"] = np.zeros((4, 0, 10))  # 10 frames, no point
    p = tmp_path / "analog_only.c3d"
    c.write(str(p))
    with pytest.raises(EmptyInputError, match=r"analog_only\.c3d: C3D file has no 3D points"):
        read_c3d(p)


def test_not_a_c3d(tmp_path):
    p = tmp_path / "fake.c3d"
    p.write_text("PathFileType 4 (X/Y/Z)\n")
    with pytest.raises(InputFormatError, match=r"fake\.c3d: not a C3D file"):
        read_c3d(p)


def test_truncated_c3d(tmp_path):
    p = tmp_path / "cut.c3d"
    p.write_bytes(QUALISYS.read_bytes()[:3000])
    with pytest.raises(InputFormatError, match=r"cut\.c3d: cannot read the"):
        read_c3d(p)


def test_empty_and_missing_c3d(tmp_path):
    p = tmp_path / "empty.c3d"
    p.write_bytes(b"")
    with pytest.raises(EmptyInputError, match="empty file"):
        read_c3d_markers(p)
    with pytest.raises(InputFormatError, match="not found"):
        read_c3d(tmp_path / "nope.c3d")


def test_duplicate_labels_without_descriptions(tmp_path):
    p = _write(tmp_path / "dup.c3d", ["RASI", "LASI", "RASI"])
    with pytest.raises(UnknownJointError, match="joint 'RASI': marker label appears twice"):
        read_c3d_markers(p)


def test_unknown_marker_names(tmp_path):
    p = _write(tmp_path / "odd.c3d", ["M1", "M2", "M3"])
    assert read_c3d_markers(p).positions.shape == (10, 3, 3)
    with pytest.raises(UnknownJointError, match="no known marker set"):
        read_c3d(p)


def test_plugin_gait_synthetic_is_detected(tmp_path):
    labels = ["RASI", "LASI", "RPSI", "LPSI", "RKNE", "LKNE", "RANK", "LANK", "RHEE", "LHEE",
              "RTOE", "LTOE"]
    p = _write(tmp_path / "pig.c3d", labels)
    jc = compute_joint_centres(read_c3d_markers(p))
    assert jc.marker_set == "plugin_gait"
    assert "r_hip" in jc.positions and "r_knee" in jc.approximate


def test_bad_threshold():
    with pytest.raises(InvalidValueError, match="fz_threshold"):
        read_c3d_force_plates(QUALISYS, fz_threshold=-1.0)


def test_ezc3d_imported_lazily():
    code = ("import sys; import core.io.c3d, core.io.trc, core.io.markers; "
            "assert 'ezc3d' not in sys.modules, 'ezc3d imported at module level'")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
