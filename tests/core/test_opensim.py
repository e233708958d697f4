"""OpenSim .mot/.sto tables (read, write, round trip), GRF force plates, read_motion dispatch."""
import shutil
from pathlib import Path

import numpy as np
import pytest

from core.errors import EmptyInputError, InputFormatError, InvalidValueError, ShapeError
from core.io import read_motion
from core.io.opensim import (OpenSimTable, read_grf_mot, read_opensim_motion, read_opensim_table,
                             write_opensim_table)

ROOT = Path(__file__).resolve().parents[2]
OS = ROOT / "sample_data" / "opensim"
GRF = OS / "Gait2354" / "subject01_walk1_grf.mot"
TABLES = [OS / "Gait2354" / "subject01_walk1_grf.mot", OS / "Gait2354" / "subject01_walk1_ik.mot",
          OS / "Gait2354" / "inverse_dynamics.sto",
          OS / "Gait10dof18musc" / "subject01_walk_ID.sto",
          OS / "Gait10dof18musc" / "subject01_walk_IK.mot",
          OS / "Rajagopal" / "grf_walk_200Hz.mot"]


def test_gait2354_grf_peaks_sides_and_axes():
    plates = read_grf_mot(GRF)  # names from subject01_walk1_grf.xml beside it
    assert [p.name for p in plates] == ["right", "left"]
    right, left = plates
    for p in plates:
        assert p.rate == 600.0 and p.force.shape == (1501, 3)
    # INDEX.md: peak vertical about 805 N (right) / 811 N (left); the file's maxima
    np.testing.assert_allclose(right.force[:, 2].max(), 804.859797, rtol=1e-9)  # exact file value
    np.testing.assert_allclose(left.force[:, 2].max(), 810.8403781, rtol=1e-9)
    assert right.force[:, 2].min() >= 0.0  # Z up: the ground pushes up
    # OpenSim (x, y, z) -> (z, x, y): the file's CoP height y = -0.0075 m becomes Z
    np.testing.assert_allclose(np.nanmax(np.abs(right.cop[:, 2] + 0.0075)), 0.0, atol=1e-12)
    # OpenSim x (walking direction) becomes +Y; its z (subject's right) becomes +X
    table = read_opensim_table(GRF)
    np.testing.assert_allclose(right.cop[:, 1], np.where(np.isnan(right.cop[:, 1]), np.nan,
                                                         table.column("ground_force_px")),
                               atol=0)  # a pure relabelling of columns
    assert np.nanmin(right.cop[:, 0]) > 0.05 and np.nanmax(left.cop[:, 0]) < -0.02
    assert np.linalg.det(np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]])) == 1  # proper rotation
    # CoP is NaN exactly where the plate carries less than 10 N
    unloaded = np.linalg.norm(left.force, axis=1) < 10.0
    assert unloaded.any() and np.all(np.isnan(left.cop[unloaded, 0]))
    assert np.all(np.isfinite(left.cop[~unloaded]))
    # the file's ground_torque_y (vertical free moment) is the Z component now
    np.testing.assert_allclose(right.moment[:, 2], table.column("ground_torque_y"), atol=0)
    np.testing.assert_allclose(right.moment[:, 0], table.column("ground_torque_z"), atol=0)


def test_grf_names_without_xml_and_rajagopal_style(tmp_path):
    shutil.copyfile(GRF, tmp_path / "walk_grf.mot")
    assert [p.name for p in read_grf_mot(tmp_path / "walk_grf.mot")] == \
        ["ground_force", "1_ground_force"]
    raj = read_grf_mot(OS / "Rajagopal" / "grf_walk_200Hz.mot")
    assert [p.name for p in raj] == ["right", "left"]
    np.testing.assert_allclose(raj[0].rate, 200.0, rtol=1e-9)  # every 10th row of 2000 Hz
    # full-rate peaks 943 N / 931 N; the decimated rows reach within 2 %
    np.testing.assert_allclose(raj[0].force[:, 2].max(), 943.4, rtol=0.02)
    np.testing.assert_allclose(raj[1].force[:, 2].max(), 931.1, rtol=0.02)


def test_read_motion_on_grf_gives_zero_joint_motion_with_plates():
    m = read_motion(GRF)
    assert m.positions.shape == (1501, 0, 3) and m.joints == ()
    assert m.fps == 600.0 and m.time0 == 0.0 and len(m.missing) == 21
    assert [p.name for p in m.force_plates] == ["right", "left"]
    m2 = read_opensim_motion(GRF, cop_threshold=0.0)
    assert np.isfinite(m2.force_plates[1].cop).all()


def test_read_motion_refuses_coordinate_tables():
    with pytest.raises(InputFormatError, match="read_opensim_table"):
        read_motion(OS / "Gait2354" / "subject01_walk1_ik.mot")


def test_tables_header_and_shape():
    ik = read_opensim_table(OS / "Gait2354" / "subject01_walk1_ik.mot")
    assert ik.name == "Coordinates" and ik.in_degrees
    assert ik.data.shape == (73, 23) and ik.columns[0] == "pelvis_tilt"
    assert ik.columns[-1] == "lumbar_rotation"
    np.testing.assert_allclose(ik.time[[0, -1]], [0.4, 1.6], atol=1e-8)
    np.testing.assert_allclose(ik.rate, 60.0, rtol=1e-6)
    assert "Angles are in degrees." in ik.comments
    idr = read_opensim_table(OS / "Gait2354" / "inverse_dynamics.sto")
    assert not idr.in_degrees and idr.header["nColumns"] == "24"
    np.testing.assert_allclose(idr.column("knee_angle_r_moment")[0], -4.71714549, atol=0)
    id10 = read_opensim_table(OS / "Gait10dof18musc" / "subject01_walk_ID.sto")
    assert id10.data.shape == (151, 10) and id10.columns[-1] == "lumbar_extension_moment"


@pytest.mark.parametrize("path", TABLES, ids=lambda p: p.name)
def test_round_trip(tmp_path, path):
    t = read_opensim_table(path)
    out = tmp_path / path.name
    write_opensim_table(t, out)
    u = read_opensim_table(out)
    assert (u.name, u.columns, u.in_degrees, u.comments) == (t.name, t.columns, t.in_degrees,
                                                             t.comments)
    assert u.header == t.header
    # written with 8 decimals: half a unit in the 8th place
    np.testing.assert_allclose(u.data, t.data, rtol=0, atol=5.0000001e-9)
    np.testing.assert_allclose(u.time, t.time, rtol=0, atol=5.0000001e-9)
    out2 = tmp_path / ("again_" + path.name)
    write_opensim_table(u, out2)
    assert out2.read_bytes() == out.read_bytes()  # a second round is exact


def test_written_header_is_opensim_format(tmp_path):
    t = OpenSimTable(name="Inverse Dynamics", columns=("knee_moment", "hip_moment"),
                     data=np.array([[1.0, -2.5], [3.25, 4.0]]), time=np.array([0.0, 0.01]))
    p = tmp_path / "id.sto"
    write_opensim_table(t, p)
    lines = p.read_text().splitlines()
    assert lines[:7] == ["Inverse Dynamics", "version=1", "nRows=2", "nColumns=3",
                         "inDegrees=no", "endheader", "time\tknee_moment\thip_moment"]
    assert lines[7] == "      0.00000000\t      1.00000000\t     -2.50000000"
    assert len(lines) == 9


def _mot(tmp_path, text, name="t.mot"):
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD = ("walk\nversion=1\nnRows=2\nnColumns=3\ninDegrees=yes\nendheader\n"
        "time\ta\tb\n0.0\t1\t2\n0.1\t3\t4\n")


@pytest.mark.parametrize("mutate, err, match, line", [
    (lambda t: t.replace("endheader\n", ""), InputFormatError, "no 'endheader'", 1),
    (lambda t: t.replace("nRows=2", "nRows=3"), InputFormatError,
     "header says nRows=3, the file has 2 rows", 3),
    (lambda t: t.replace("nColumns=3", "nColumns=4"), InputFormatError,
     "nColumns=4, the file has 3 columns", 4),
    (lambda t: t.replace("0.1\t3\t4", "0.1\t3\tfour"), InvalidValueError,
     "non-numeric value 'four'", 9),
    (lambda t: t.replace("0.1\t3\t4", "0.1\t3"), InputFormatError, "row has 2 values", 9),
    (lambda t: t.replace("time\ta", "t\ta"), InputFormatError, "first column must be 'time'", 7),
    (lambda t: t.replace("nRows=2", "nRows=x"), InvalidValueError, "not an integer", 3),
])
def test_bad_tables_raise_typed_errors(tmp_path, mutate, err, match, line):
    p = _mot(tmp_path, mutate(GOOD))
    with pytest.raises(err, match=match) as info:
        read_opensim_table(p)
    assert info.value.path == str(p) and info.value.line == line


def test_empty_and_non_grf(tmp_path):
    with pytest.raises(EmptyInputError):
        read_opensim_table(_mot(tmp_path, "", "empty.mot"))
    with pytest.raises(EmptyInputError, match="no rows"):
        read_opensim_table(_mot(tmp_path, GOOD.split("0.0\t")[0].replace("nRows=2", "nRows=0"),
                                "norows.mot"))
    with pytest.raises(InputFormatError, match="no ground reaction force columns"):
        read_grf_mot(_mot(tmp_path, GOOD))
    with pytest.raises(ShapeError):
        OpenSimTable(name="x", columns=("a",), data=np.zeros((2, 2)), time=np.zeros(2))


def test_grf_non_uniform_time(tmp_path):
    text = ("grf\nversion=1\nnRows=3\nnColumns=4\ninDegrees=no\nendheader\n"
            "time\tplate_force_vx\tplate_force_vy\tplate_force_vz\n"
            "0\t0\t100\t0\n0.01\t0\t100\t0\n0.05\t0\t100\t0\n")
    with pytest.raises(InputFormatError, match="not uniformly sampled"):
        read_grf_mot(_mot(tmp_path, text))
    ok = read_grf_mot(_mot(tmp_path, text.replace("0.05", "0.02"), "ok.mot"))
    # no CoP / torque columns: CoP NaN, moment zero; the force turns from +Y up to +Z up
    np.testing.assert_allclose(ok[0].force[0], [0.0, 0.0, 100.0], atol=0)
    assert np.isnan(ok[0].cop).all() and not ok[0].moment.any()
