"""Exports of a Result (core.export) and the Result npz round trip (core.result)."""
import csv
import json
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from core.errors import InputFormatError, InvalidValueError
from core.export import (csv_columns, export_all, opensim_coordinate_names,
                         write_external_loads_xml, write_opensim_mot, write_opensim_sto,
                         write_result_csv)
from core.io.opensim import read_grf_mot, read_opensim_table
from core.result import FEET, CameraPath, Result
from core.skeleton import DOF_NAMES, JOINTS, bone_index_pairs

ROOT = Path(__file__).resolve().parents[2]
OS = ROOT / "sample_data" / "opensim"
TRANS = [DOF_NAMES.index(f"pelvis.{a}") for a in ("tx", "ty", "tz")]


def make_result(F=45, fps=30.0, seed=0, camera=True, principal_point=None):
    """A synthetic Result with known, varied numbers (not physically consistent)."""
    rng = np.random.default_rng(seed)
    t = np.arange(F) / fps
    pos = rng.normal(0, 0.3, (F, len(JOINTS), 3)) + [0.0, 0.0, 1.0]
    q = rng.uniform(-1.2, 1.2, (F, len(DOF_NAMES)))
    q[:, TRANS] = rng.normal(0, 2.0, (F, 3))
    tau = 50.0 * rng.normal(size=(F, len(DOF_NAMES)))
    tau[:, :6] = 0.0
    pts = ("l_heel", "l_ball", "r_heel", "r_ball")
    cf = rng.normal(0, 50, (F, 4, 3))
    cf[..., 2] = np.abs(cf[..., 2]) * 5
    ff = np.stack([cf[:, :2].sum(1), cf[:, 2:].sum(1)], axis=1)
    ff[F // 3: F // 2, 0] = 0.0                  # left foot in swing
    cop = rng.normal(0, 0.2, (F, 2, 3))
    cop[..., 2] = 0.0
    cop[F // 3: F // 2, 0] = np.nan              # no CoP without load
    lumbar = 80.0 * np.sin(2 * np.pi * t)
    cam = None
    if camera:
        cam = CameraPath(position=rng.normal(0, 3, (F, 3)),
                         rotation=np.broadcast_to(np.eye(3), (F, 3, 3)).copy(),
                         model="perspective", scale=np.full(F, 120.0),
                         focal_px=np.full(F, 1500.0), image_size=(1920, 1080),
                         residual_px=np.where(np.arange(F) == 3, np.nan, 1.5),
                         principal_point=principal_point)
    nb = len(bone_index_pairs(JOINTS))
    return Result(fps=fps, joints=JOINTS, positions=pos, q=q, qdot=np.gradient(q, axis=0) * fps,
                  torques=tau, contact_points=pts, contact_forces=cf, foot_forces=ff, cop=cop,
                  phases=(np.arange(F) * 4 // F), lumbar_torque=lumbar,
                  e_lv=float(np.sum(lumbar ** 2)), body_mass=72.5, body_height=1.78,
                  nrsfm_positions=pos + rng.normal(0, 0.05, pos.shape),
                  bone_lengths_nrsfm=rng.uniform(0.1, 0.5, (F, nb)), reprojection_px=3.25,
                  knn_distance=0.8, camera=cam, category="walking", source="synthetic.csv")


# ------------------------------------------------------------------------------------ CSV
def test_csv_round_trip_and_names(tmp_path):
    res = make_result()
    path = write_result_csv(res, tmp_path / "r.csv")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    assert header == csv_columns(res) and len(body) == res.n_frames
    for name in ("time_s", "l_knee_x_m", "r_shank.flexion_Nm", "pelvis.tx_N", "l_grf_z_N",
                 "r_cop_y_m", "lumbar_torque_Nm", "phase"):
        assert name in header
    assert len(header) == 1 + 21 * 3 + 29 + 6 + 6 + 2
    col = {n: i for i, n in enumerate(header)}

    def column(name):
        return np.array([float(r[col[name]]) if r[col[name]] != "" else np.nan for r in body])

    # repr() is the shortest exact round trip: equality, not closeness
    np.testing.assert_array_equal(column("time_s"), res.time)
    np.testing.assert_array_equal(column("l_knee_z_m"), res.positions[:, JOINTS.index("l_knee"), 2])
    k = DOF_NAMES.index("r_shank.flexion")
    np.testing.assert_array_equal(column("r_shank.flexion_Nm"), res.torques[:, k])
    np.testing.assert_array_equal(column("l_grf_z_N"), res.foot_forces[:, FEET.index("l_foot"), 2])
    np.testing.assert_array_equal(column("r_grf_x_N"), res.foot_forces[:, 1, 0])
    np.testing.assert_array_equal(column("l_cop_x_m"), res.cop[:, 0, 0])  # NaN <-> empty field
    assert body[res.n_frames // 3][col["l_cop_x_m"]] == ""
    np.testing.assert_array_equal(column("lumbar_torque_Nm"), res.lumbar_torque)
    assert [int(r[col["phase"]]) for r in body] == res.phases.tolist()


def test_csv_with_a_joint_subset(tmp_path):
    res = make_result()
    keep = [i for i, j in enumerate(JOINTS) if not j.endswith(("heel", "toe"))]
    sub = replace(res, joints=tuple(JOINTS[i] for i in keep), positions=res.positions[:, keep],
                  nrsfm_positions=res.nrsfm_positions[:, keep])
    header = open(write_result_csv(sub, tmp_path / "s.csv")).readline().strip().split(",")
    assert "l_heel_x_m" not in header and "l_ankle_x_m" in header


# --------------------------------------------------------------------------------- OpenSim
def _header_lines(path):
    lines = Path(path).read_text().splitlines()
    end = [l.strip() for l in lines].index("endheader")
    return [l.rstrip("\t") for l in lines[:end + 2]]


def test_mot_round_trip_and_header_like_opensim(tmp_path):
    res = make_result()
    path = write_opensim_mot(res, tmp_path / "q.mot")
    tab = read_opensim_table(path)
    assert tab.name == "Coordinates" and tab.in_degrees
    assert tab.columns == opensim_coordinate_names()
    assert tab.columns[:3] == ("pelvis_tx", "pelvis_ty", "pelvis_tz")
    assert "l_shank_flexion" in tab.columns
    rot = [i for i in range(29) if i not in TRANS]
    # %16.8f: 5e-9 absolute rounding (degrees and metres)
    np.testing.assert_allclose(tab.data[:, rot], np.degrees(res.q[:, rot]), atol=5.1e-9)
    np.testing.assert_allclose(tab.data[:, TRANS], res.q[:, TRANS], atol=5.1e-9)
    np.testing.assert_allclose(tab.time, res.time, atol=5.1e-9)
    # the header has the layout of OpenSim's own IK output
    ours = _header_lines(path)
    real = _header_lines(OS / "Gait2354" / "subject01_walk1_ik.mot")
    assert [l.split("=")[0] for l in ours[1:5]] == [l.split("=")[0] for l in real[1:5]] \
        == ["version", "nRows", "nColumns", "inDegrees"]
    assert ours[4] == real[4] == "inDegrees=yes"
    assert ours[-2] == real[-2] == "endheader"
    assert ours[-1].split("\t")[0] == real[-1].split("\t")[0] == "time"
    assert "Units are S.I. units (second, meters, Newtons, ...)" in ours
    assert tab.header["nRows"] == str(res.n_frames) and tab.header["nColumns"] == "30"


def test_sto_forces_and_grf_round_trip(tmp_path):
    res = make_result()
    path = write_opensim_sto(res, tmp_path / "f.sto")
    tab = read_opensim_table(path)
    assert tab.name == "Inverse Dynamics Generalized Forces" and not tab.in_degrees
    names = [f"{c}_{'force' if i in TRANS else 'moment'}"
             for i, c in enumerate(opensim_coordinate_names())]
    assert list(tab.columns[:29]) == names
    assert "pelvis_tx_force" in tab.columns and "l_shank_flexion_moment" in tab.columns
    np.testing.assert_allclose(tab.data[:, :29], res.torques, atol=5.1e-9)  # %16.8f rounding
    # GRF through the foundation reader: OpenSim Y up back to Z up gives the same numbers
    plates = read_grf_mot(path)
    assert [p.name for p in plates] == ["ground_force", "1_ground_force"]  # gait2354 naming
    right, left = plates
    np.testing.assert_allclose(right.force, res.foot_forces[:, FEET.index("r_foot")], atol=5.1e-9)
    np.testing.assert_allclose(left.force, res.foot_forces[:, FEET.index("l_foot")], atol=5.1e-9)
    loaded = np.linalg.norm(res.foot_forces[:, 0], axis=1) >= 10.0  # reader's CoP threshold
    np.testing.assert_allclose(left.cop[loaded], res.cop[loaded, 0], atol=5.1e-9)
    assert np.isnan(left.cop[~loaded]).all()
    np.testing.assert_allclose(right.moment, 0.0)
    # the vertical force is OpenSim's y column: the Y-up mapping is applied, not just a relabel
    np.testing.assert_allclose(tab.column("ground_force_vy"), res.foot_forces[:, 1, 2],
                               atol=5.1e-9)
    np.testing.assert_allclose(tab.column("1_ground_force_pz"), np.nan_to_num(res.cop[:, 0, 0]),
                               atol=5.1e-9)  # ours x (right) = OpenSim z; unloaded CoP = 0
    np.testing.assert_allclose(tab.column("ground_force_vx"), res.foot_forces[:, 1, 1],
                               atol=5.1e-9)  # ours y (forward) = OpenSim x


def test_grf_only_with_external_loads_matches_gait2354(tmp_path):
    res = make_result()
    path = write_opensim_sto(res, tmp_path / "walk_grf.mot", forces=False)
    write_external_loads_xml(tmp_path / "walk_grf.xml", path.name)
    plates = read_grf_mot(path)  # picks up walk_grf.xml beside it
    assert [p.name for p in plates] == ["right", "left"]
    np.testing.assert_allclose(plates[0].force, res.foot_forces[:, 1], atol=5.1e-9)
    real = read_opensim_table(OS / "Gait2354" / "subject01_walk1_grf.mot")
    ours = read_opensim_table(path)
    assert ours.columns == real.columns  # the exact column set and order of gait2354
    assert ours.name == "Ground Reaction Forces" and not ours.in_degrees
    # the reference's names come from its own XML with the same structure
    assert [p.name for p in read_grf_mot(OS / "Gait2354" / "subject01_walk1_grf.mot")] == \
        ["right", "left"]


def test_export_all_writes_everything(tmp_path):
    res = replace(make_result(), category="lifting")
    paths = export_all(res, tmp_path / "out", stem="clip")
    for key in ("csv", "mot", "sto", "grf", "grf_xml", "npz", "summary"):
        assert paths[key].is_file(), key
    info = json.loads(paths["summary"].read_text())  # strict JSON (allow_nan=False wrote it)
    assert info["frames"] == res.n_frames and "lift_reports" in info
    back = Result.load_npz(paths["npz"])
    np.testing.assert_array_equal(back.torques, res.torques)
    assert [p.name for p in read_grf_mot(paths["grf"])] == ["right", "left"]


def test_bad_inputs(tmp_path):
    with pytest.raises(InvalidValueError, match="Result"):
        write_result_csv({"positions": 1}, tmp_path / "x.csv")
    with pytest.raises(InvalidValueError, match="nothing to write"):
        write_opensim_sto(make_result(), tmp_path / "x.sto", forces=False, grf=False)


# ------------------------------------------------------------------------ Result npz
def _assert_same(a: Result, b: Result):
    for f in fields(Result):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if f.name == "camera":
            if va is None:
                assert vb is None
                continue
            for g in fields(CameraPath):
                x, y = getattr(va, g.name), getattr(vb, g.name)
                if isinstance(x, np.ndarray):
                    np.testing.assert_array_equal(x, y)  # npz is lossless
                else:
                    assert x == y and type(x) is type(y), g.name
        elif isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, vb)
            assert va.dtype == vb.dtype
        else:
            assert va == vb and type(va) is type(vb), f.name


@pytest.mark.parametrize("camera,pp", [(True, None), (True, (950.5, 530.0)), (False, None)])
def test_result_npz_round_trip(tmp_path, camera, pp):
    res = make_result(camera=camera, principal_point=pp)
    res.save_npz(tmp_path / "r.npz")
    _assert_same(res, Result.load_npz(tmp_path / "r.npz"))


def test_result_npz_without_principal_point_key_loads(tmp_path):
    """A file written before CameraPath.principal_point existed still loads (default None)."""
    res = make_result()
    res.save_npz(tmp_path / "r.npz")
    with np.load(tmp_path / "r.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    del meta["camera_principal_point"]
    np.savez(tmp_path / "old.npz", meta=np.array(json.dumps(meta)), **arrays)
    assert Result.load_npz(tmp_path / "old.npz").camera.principal_point is None


def test_result_npz_bad_files(tmp_path):
    (tmp_path / "x.npz").write_text("not a zip")
    with pytest.raises(InputFormatError, match="npz"):
        Result.load_npz(tmp_path / "x.npz")
    with pytest.raises(InputFormatError, match="not found"):
        Result.load_npz(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", meta=np.array(json.dumps({"kind": "Tracks2D", "version": 1})))
    with pytest.raises(InputFormatError, match="Result"):
        Result.load_npz(tmp_path / "other.npz")
