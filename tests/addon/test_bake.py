"""The bake of a pipeline Result (``monokinetics.bake_result``), in background Blender.

One Blender launch (``scenarios/bake_scenario.py``) installs the built extension zip, bakes the
synthetic Results of ``make_result.py`` (real CMU walk positions, known synthetic torques / GRF /
camera), re-bakes, runs the error paths and Blender's BVH / FBX round trips, and reports JSON; the
tests here compare that report with the Result files, with expectations written out again from
the documented rules (not by calling the add-on's planning code).  A few plain-numpy tests of
``addon/bake_plan.py`` run without Blender.

Tolerances: Blender stores matrices, keys and vertex coordinates in float32.  Coordinates here are
below 8 m, so one rounding is < 5e-7 m; a pose-bone chain composes a few matrices: ``ATOL = 2e-5``
m covers it.  Bone heads of children without location keys may miss their joint by up to the
bake's rigidity tolerance (1e-4 m); tails by the segment's length variation (the CMU spine bends:
< 0.1 mm here): the brief's 1 mm bound (``BONE_ATOL``) is asserted, and the measured error printed.
"""
from __future__ import annotations

import importlib.util
import json
import sys
import types
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))

from make_result import SAMPLE, make_result  # noqa: E402

from core.errors import InputFormatError, InvalidValueError, ShapeError  # noqa: E402
from core.result import FEET, Result  # noqa: E402
from core.skeleton import DOF_NAMES, JOINTS, SEGMENTS  # noqa: E402

SCENARIOS = HERE / "scenarios"
ATOL = 2e-5       # m, float32 storage (see the module docstring)
BONE_ATOL = 1e-3  # m, the brief's bound for evaluated bone heads / tails
GRF_THRESHOLD = 20.0   # N, the default contact threshold
GRF_SCALE = 1000.0     # N per metre, default
TORQUE_SCALE = 1000.0  # N m per metre, default
G = 9.80665  # m/s^2, body weights as core.analysis defines them


# --------------------------------------------------------------------------- plain numpy


def _load_bake_plan():
    """``addon/bake_plan.py`` without Blender: ``addon/__init__`` imports bpy, so the module is
    loaded under a stand-in package whose ``core`` is the already imported ``core``."""
    import core.result  # noqa: F401
    import core.skeleton  # noqa: F401

    name = "mk_plain"
    if f"{name}.addon.bake_plan" in sys.modules:
        return sys.modules[f"{name}.addon.bake_plan"]
    pkg = types.ModuleType(name)
    pkg.__path__ = [str(ROOT)]
    sys.modules[name] = pkg
    for mod_name, mod in list(sys.modules.items()):
        if mod_name == "core" or mod_name.startswith("core."):
            sys.modules[f"{name}.{mod_name}"] = mod
    sub = types.ModuleType(f"{name}.addon")
    sub.__path__ = [str(ROOT / "addon")]
    sys.modules[f"{name}.addon"] = sub
    spec = importlib.util.spec_from_file_location(f"{name}.addon.bake_plan",
                                                  ROOT / "addon" / "bake_plan.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def bp():
    return _load_bake_plan()


@pytest.fixture(scope="module")
def walk():
    return make_result()


def _random_rotations(n, seed=0):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(n, 3, 3)))
    return q * np.sign(np.linalg.det(q))[:, None, None]


def test_quaternions_round_trip(bp):
    R = _random_rotations(500)
    R[:4] = [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]
    q = bp.matrix_to_quaternion(R)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(bp.quaternion_to_matrix(q), R, atol=1e-12)  # float64 round-off
    c = bp.continuous_quaternions(np.array([[1.0, 0, 0, 0], [-0.9, -0.1, 0, 0], [0.8, 0.2, 0, 0]]))
    assert (np.sum(c[1:] * c[:-1], axis=1) > 0).all()


def test_arrow_rotation_turns_z_onto_the_force(bp):
    v = np.random.default_rng(1).normal(size=(200, 3))
    v[:3] = [(0, 0, 5.0), (0, 0, -2.0), (1e-3, 0, -1.0)]
    R = bp.quaternion_to_matrix(bp.rotation_z_to(v))
    np.testing.assert_allclose(R[:, :, 2], v / np.linalg.norm(v, axis=1, keepdims=True),
                               atol=1e-9)  # float64 round-off on unit vectors


def test_pose_channels_rebuild_the_joints_with_blenders_formula(bp, walk):
    """FK with Blender's pose-bone rule, written out here, lands bone heads / tails on joints."""
    plan = bp.plan_armature(walk)
    quats, locs, y_scale = plan.pose()
    keyed = set(plan.keyed_locations(locs))
    J = {j: i for i, j in enumerate(walk.joints)}
    worst_head = worst_tail = 0.0
    for f in range(0, walk.n_frames, 5):
        pose = [None] * len(SEGMENTS)
        for b, seg in enumerate(SEGMENTS):
            basis = np.eye(4)
            basis[:3, :3] = bp.quaternion_to_matrix(quats[f, b])
            basis[:3, 1] *= y_scale[f, b]
            if b in keyed:
                basis[:3, 3] = locs[f, b]
            p = plan.parents[b]
            pose[b] = (plan.rest[b] @ basis if p < 0 else
                       pose[p] @ np.linalg.inv(plan.rest[p]) @ plan.rest[b] @ basis)
            head = pose[b][:3, 3]
            tail = head + pose[b][:3, 1] * plan.lengths[b]
            worst_head = max(worst_head, np.abs(head - walk.positions[f, J[seg.proximal]]).max())
            worst_tail = max(worst_tail,
                             np.abs(tail - walk.positions[f, J[seg.distal[0]]]).max())
    assert worst_head <= 1e-4 and worst_tail <= 2e-4, (worst_head, worst_tail)
    assert [SEGMENTS[b].name for b in keyed][0] == "pelvis"


def test_load_result_turns_every_bad_file_into_a_typed_error(bp, walk, tmp_path):
    good = tmp_path / "good.npz"
    walk.save_npz(good)
    assert bp.load_result(good).n_frames == walk.n_frames
    bad = _bad_result_files(tmp_path, walk)
    expect = dict(corrupt=(InputFormatError, "not a readable .npz"),
                  tracks=(InputFormatError, "not a MonoKinetics Result"),
                  missing=(InputFormatError, "file not found"),
                  truncated=(InputFormatError, "not a readable .npz"),
                  nofield=(InputFormatError, "lacks the field 'torques'"),
                  badmeta=(InputFormatError, "malformed Result file"),
                  badshape=(ShapeError, "torques must have shape"),
                  nanpos=(InvalidValueError, "frame 5: joint 'l_knee': non-finite"),
                  badcamera=(InvalidValueError, "frame 3: camera rotation"))
    assert set(expect) == set(bad)
    for label, (cls, text) in expect.items():
        with pytest.raises(cls, match=None) as info:
            bp.load_result(bad[label])
        assert text in str(info.value), (label, str(info.value))
        assert bad[label].name in str(info.value), label


def test_summary_lines_format_the_results_box(bp, walk):
    s = bp.summarize(walk)  # core.analysis.summary
    lines = bp.summary_lines(s)
    bw = walk.body_mass * G
    total = walk.foot_forces[:, :, 2].sum(axis=1).max()
    assert f"Peak vertical GRF: {total:.0f} N ({total / bw:.2f} BW)" in lines
    joint, peak = _peak_joint(walk)
    assert lines[2] == f"Peak {joint}: {peak:.1f} N m ({peak / walk.body_mass:.2f} N m/kg)"
    assert f"E_lv: {walk.e_lv:.4g} N^2 m^2" in lines
    # missing numbers read "n/a", not a crash
    s["knn_distance"] = s["reprojection_px"] = None
    lines = bp.summary_lines(s)
    assert "Distance to training set: n/a" in lines and lines[1].startswith("Reprojection: n/a")


def _peak_joint(res):
    """The joint with the largest peak |tau| over its DOF, and that peak (N m)."""
    peaks = {}
    for s in SEGMENTS[1:]:
        cols = [DOF_NAMES.index(f"{s.name}.{d.split(':')[-1]}") for d in s.dof]
        peaks[s.proximal] = np.abs(res.torques[:, cols]).max()
    best = max(peaks, key=peaks.get)
    return best, peaks[best]


# --------------------------------------------------------------------------- inputs


def _torque_magnitudes(torques):
    """Norm of each internal joint's DOF torques (the joint = the segment's proximal joint)."""
    out = {}
    for s in SEGMENTS[1:]:
        cols = [DOF_NAMES.index(f"{s.name}.{d.split(':')[-1]}") for d in s.dof]
        out[s.proximal] = np.linalg.norm(torques[:, cols], axis=1)
    return out


def _rewrite(src: Path, dst: Path, change) -> Path:
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    change(arrays)
    np.savez(dst, **arrays)
    return dst


def _bad_result_files(d: Path, walk: Result) -> dict:
    d.mkdir(parents=True, exist_ok=True)
    good = d / "good_result.npz"
    walk.save_npz(good)
    from core.types import Tracks2D

    files = {}
    files["corrupt"] = d / "corrupt.npz"
    files["corrupt"].write_bytes(b"PK\x03\x04 this is not a zip archive" * 10)
    files["tracks"] = d / "tracks_not_result.npz"
    xy = np.zeros((5, len(JOINTS), 2)) + 10.0
    Tracks2D(xy=xy, visible=np.ones((5, len(JOINTS)), bool), confidence=np.ones((5, len(JOINTS))),
             fps=30.0, image_size=(100, 100), joints=JOINTS, source="x").save_npz(files["tracks"])
    files["missing"] = d / "does_not_exist.npz"
    files["truncated"] = d / "truncated.npz"
    files["truncated"].write_bytes(good.read_bytes()[:2000])
    files["nofield"] = _rewrite(good, d / "no_torques.npz", lambda a: a.pop("torques"))
    files["badmeta"] = _rewrite(good, d / "bad_meta.npz",
                                lambda a: a.__setitem__("meta", np.array("{not json")))
    files["badshape"] = _rewrite(good, d / "bad_shape.npz",
                                 lambda a: a.__setitem__("torques", a["torques"][:, :28]))

    def nan_knee(a):
        a["positions"][5, JOINTS.index("l_knee"), 1] = np.nan
    files["nanpos"] = _rewrite(good, d / "nan_positions.npz", nan_knee)

    def bad_cam(a):
        a["camera_rotation"][3] = 0.0
    files["badcamera"] = _rewrite(good, d / "bad_camera.npz", bad_cam)
    return files


def _pick_frames(res: Result) -> list:
    """Scene frames (first frame 1) to check: ends, and frames where each foot is loaded, has
    NaN CoP, and carries a force below the threshold."""
    F = res.n_frames
    mag = np.linalg.norm(res.foot_forces, axis=-1)
    finite = np.isfinite(res.cop).all(axis=-1)
    picks = {0, F - 1, F // 3}
    for foot in range(2):
        m, fin = mag[:, foot], finite[:, foot]
        for mask in (fin & (m >= GRF_THRESHOLD), ~fin, fin & (m < GRF_THRESHOLD)):
            hits = np.flatnonzero(mask)
            assert hits.size, "the synthetic result must exercise every arrow state"
            picks.add(int(hits[len(hits) // 2]))
    picks.update({10, 11})  # l_wrist is NaN in the NRSfM reconstruction there
    return sorted(f + 1 for f in picks)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("bake_inputs")
    walk = make_result()
    files = dict(walk=d / "07_01_weak.npz", walk_persp=d / "07_01_persp.npz",
                 bench=d / "bench_300.npz")
    walk.save_npz(files["walk"])
    make_result(camera_model="perspective").save_npz(files["walk_persp"])
    make_result(n_frames=300).save_npz(files["bench"])
    bad = _bad_result_files(d / "bad", walk)
    return dict(files=files, bad=bad, walk=Result.load_npz(files["walk"]),
                persp=Result.load_npz(files["walk_persp"]))


@pytest.fixture(scope="module")
def scenario(run_blender, extension_zip, inputs, tmp_path_factory):
    walk = inputs["walk"]
    frames = _pick_frames(walk)
    work = tmp_path_factory.mktemp("blender_bake")
    config = dict(zip=str(extension_zip[0]),
                  results={k: str(v) for k, v in inputs["files"].items()},
                  errors={k: str(v) for k, v in inputs["bad"].items()},
                  frames=frames, joints=list(walk.joints), n_frames=walk.n_frames,
                  positions={str(f): walk.positions[f - 1].tolist() for f in frames},
                  out=str(work / "exports"))
    rep = run_blender(SCENARIOS / "bake_scenario.py", config, work)
    rep["_frames"] = frames
    rep["_out"] = work / "exports"
    return rep


def _idx(frames):
    return [f - 1 for f in frames]


# --------------------------------------------------------------------------- registration, UI


def test_operator_panel_and_settings_are_registered(scenario):
    assert scenario["steps"][-1] == "done", scenario["steps"]
    assert scenario["install_return"] == ["FINISHED"]
    reg = scenario["registered"]
    assert reg["bake"] and reg["panel"]
    assert scenario["bl_options"] == ["REGISTER", "UNDO"]  # undoable (undo itself needs a UI)
    assert scenario["panel"] == dict(parent="MONOKINETICS_PT_main", category="MonoKinetics")
    assert scenario["defaults"] == dict(grf_scale=GRF_SCALE, grf_threshold=GRF_THRESHOLD,
                                        torque_scale=TORQUE_SCALE, bake_nrsfm=True,
                                        bake_camera=True)
    assert scenario["after_disable"] == dict(bake=False, panel=False, scene_prop=False)
    assert reg["export_csv"] and reg["export_opensim"]


def test_panel_shows_settings_then_the_results_box(scenario, inputs):
    empty = scenario["panel_draw_empty"]
    props = {d[1] for d in empty if d[0] == "prop"}
    assert {"result_path", "grf_scale", "grf_threshold", "torque_scale", "bake_nrsfm",
            "bake_camera"} <= props
    assert all(d[2] for d in empty if d[0] in ("prop", "operator")), empty
    assert "monokinetics.bake_result" in {d[1] for d in empty if d[0] == "operator"}
    assert not any("BW" in d[1] for d in empty if d[0] == "label")
    labels = [d[1] for d in scenario["panel_draw"] if d[0] == "label"]
    walk = inputs["walk"]
    bw = walk.body_mass * G
    total = walk.foot_forces[:, :, 2].sum(axis=1).max()
    assert f"{walk.n_frames} frames at 60 fps ({walk.n_frames / 60:.2f} s), walking" in labels
    assert any(ln.startswith("Reprojection: 3.25 px") for ln in labels)
    assert f"Peak vertical GRF: {total:.0f} N ({total / bw:.2f} BW)" in labels
    best, peak = _peak_joint(walk)
    assert f"Peak {best}: {peak:.1f} N m ({peak / walk.body_mass:.2f} N m/kg)" in labels
    assert f"E_lv: {walk.e_lv:.4g} N^2 m^2" in labels
    assert "Distance to training set: 0.42" in labels


# --------------------------------------------------------------------------- the bake


def test_one_collection_with_the_expected_objects(scenario, inputs):
    assert scenario["bake_return"] == ["FINISHED"]
    b = scenario["walk"]
    assert b["collection"] == "07_01 result" and b["linked"]
    assert b["props"]["mk_kind"] == "result"
    assert b["props"]["mk_key"] == str(inputs["files"]["walk"])
    assert b["props"]["mk_source"] == str(SAMPLE)
    roles = {}
    for name, o in b["objects"].items():
        roles.setdefault(o["role"], []).append(name)
        assert o["bake"] == b["props"]["mk_bake"], name
    assert {k: len(v) for k, v in roles.items()} == dict(
        armature=1, ground=1, grf=2, torque=12, camera=1, camera_path=1, nrsfm=1,
        nrsfm_joint=21)
    assert roles["armature"] == ["07_01.armature"]
    assert sorted(roles["grf"]) == ["07_01.grf.l_foot", "07_01.grf.r_foot"]
    assert "07_01.torque.l_knee" in roles["torque"] and "07_01.camera" in roles["camera"]
    # one shared mesh for the spheres, one for the arrows
    assert len({b["objects"][n]["data"] for n in roles["torque"]}) == 1
    assert len({b["objects"][n]["data"] for n in roles["grf"]}) == 1
    assert b["scene"]["fps"] == 60 and b["scene"]["fps_base"] == pytest.approx(1.0)
    assert (b["scene"]["frame_start"], b["scene"]["frame_end"]) == (1, inputs["walk"].n_frames)
    summary = json.loads(b["scene"]["summary"])
    assert summary == b["summary"]  # the scene's results box = the collection's
    assert summary["frames"] == inputs["walk"].n_frames
    assert summary["peak_vertical_grf_N"]["total"] == pytest.approx(
        inputs["walk"].foot_forces[:, :, 2].sum(axis=1).max())
    print(f"\nbake of {inputs['walk'].n_frames} frames: {scenario['seconds_bake_walk']:.3f} s; "
          f"of {scenario['bench_frames']} frames: {scenario['seconds_bake_bench']:.3f} s")


def test_armature_bones_and_keys(scenario, inputs):
    a = scenario["walk"]["armature"]
    assert a["bones"] == [s.name for s in SEGMENTS]
    assert a["parents"] == {s.name: s.parent for s in SEGMENTS}
    assert a["connected"] == [] and a["rotation_modes"] == ["QUATERNION"]
    np.testing.assert_allclose(a["matrix_world"], np.eye(4), atol=0)
    F = inputs["walk"].n_frames
    curves = a["fcurves"]
    for s in SEGMENTS:
        for i in range(4):
            c = curves[f'pose.bones["{s.name}"].rotation_quaternion[{i}]']
            assert (c["n"], c["first"], c["last"], c["group"]) == (F, 1.0, F, s.name)
    for i in range(3):
        assert curves[f'pose.bones["pelvis"].location[{i}]']["n"] == F  # root translation
    action = scenario["walk"]["action"]
    assert action["name"] == "07_01 result"


def test_evaluated_bones_land_on_the_joint_positions(scenario, inputs):
    """The real proof of the bake: Blender's evaluated pose = the Result's joint positions."""
    res = inputs["walk"]
    a = scenario["walk"]["armature"]
    J = {j: i for i, j in enumerate(res.joints)}
    worst = dict(head=0.0, tail=0.0)
    for f in scenario["_frames"]:
        for s in SEGMENTS:
            head = np.array(a["head"][str(f)][s.name])
            tail = np.array(a["tail"][str(f)][s.name])
            np.testing.assert_allclose(head, res.positions[f - 1, J[s.proximal]],
                                       atol=BONE_ATOL, err_msg=f"{s.name} head, frame {f}")
            np.testing.assert_allclose(tail, res.positions[f - 1, J[s.distal[0]]],
                                       atol=BONE_ATOL, err_msg=f"{s.name} tail, frame {f}")
            worst["head"] = max(worst["head"],
                                np.abs(head - res.positions[f - 1, J[s.proximal]]).max())
            worst["tail"] = max(worst["tail"],
                                np.abs(tail - res.positions[f - 1, J[s.distal[0]]]).max())
    # far tighter in fact: rigid segments are exact up to float32, the bending CMU spine < 0.2 mm
    assert worst["head"] < 2e-4 and worst["tail"] < 2e-4, worst
    print(f"\nworst evaluated bone error: head {worst['head'] * 1e3:.4f} mm, "
          f"tail {worst['tail'] * 1e3:.4f} mm")
    # rest pose = first frame
    for s in SEGMENTS:
        np.testing.assert_allclose(a["rest_head"][s.name], res.positions[0, J[s.proximal]],
                                   atol=ATOL)


def test_custom_property_curves(scenario, inputs):
    res = inputs["walk"]
    a = scenario["walk"]["armature"]
    want = {f"tau_{DOF_NAMES[i]} [N m]": res.torques[:, i] for i in range(6, len(DOF_NAMES))}
    for foot, side in enumerate("lr"):
        for k, axis in enumerate("xyz"):
            want[f"grf_{side}_{axis} [N]"] = res.foot_forces[:, foot, k]
    want["tau_lumbar [N m]"] = res.lumbar_torque
    want["E_lv [N^2 m^2]"] = np.cumsum(res.lumbar_torque ** 2)
    assert sorted(a["custom_props"]) == sorted(want)
    assert "tau_trunk.flexion [N m]" in want and "grf_l_z [N]" in want
    F = res.n_frames
    for name, values in want.items():
        c = a["fcurves"][f'["{name}"][0]']
        assert (c["n"], c["first"], c["last"], c["group"]) == (F, 1.0, F, "MonoKinetics")
        got = [a["props"][str(f)][name] for f in scenario["_frames"]]
        # float32 keys: relative 1e-6 of values up to 4e4
        np.testing.assert_allclose(got, values[_idx(scenario["_frames"])], rtol=1e-6, atol=1e-4,
                                   err_msg=name)
    assert want["E_lv [N^2 m^2]"][-1] == pytest.approx(res.e_lv)  # synthetic e_lv = the sum
    assert a["e_lv"] == pytest.approx(res.e_lv)


def test_grf_arrows(scenario, inputs):
    res = inputs["walk"]
    frames = scenario["_frames"]
    g = scenario["walk"]["grf"]
    states = set()
    for foot, name in enumerate(FEET):
        d = g[name]
        assert d["rotation_mode"] == "QUATERNION"
        for i, f in enumerate(frames):
            F = res.foot_forces[f - 1, foot]
            cop = res.cop[f - 1, foot]
            loaded = bool(np.isfinite(cop).all() and np.linalg.norm(F) >= GRF_THRESHOLD)
            states.add((loaded, bool(np.isfinite(cop).all())))
            base, tip = np.array(d["base"][i]), np.array(d["tip"][i])
            if loaded:
                np.testing.assert_allclose(base, cop, atol=ATOL)
                np.testing.assert_allclose(tip, cop + F / GRF_SCALE, atol=ATOL)
                np.testing.assert_allclose(d["scale"][i], [1, 1, np.linalg.norm(F) / GRF_SCALE],
                                           atol=ATOL)
            else:
                np.testing.assert_allclose(d["scale"][i], 0.0, atol=0)  # hidden
                np.testing.assert_allclose(tip, base, atol=0)
    # loaded, unloaded with NaN CoP, and below the threshold with a finite CoP
    assert states == {(True, True), (False, False), (False, True)}


def test_torque_spheres(scenario, inputs):
    res = inputs["walk"]
    frames = scenario["_frames"]
    t = scenario["walk"]["torque"]
    mags = _torque_magnitudes(res.torques)
    assert sorted(t) == sorted(mags)
    for joint, d in t.items():
        r = mags[joint][_idx(frames)] / TORQUE_SCALE
        np.testing.assert_allclose(d["scale"], np.repeat(r[:, None], 3, axis=1), atol=1e-6)
        np.testing.assert_allclose(d["location"],
                                   res.positions[_idx(frames), res.joints.index(joint)],
                                   atol=ATOL)
    mats = scenario["walk"]["materials"]
    red = mats["07_01 torque"]
    assert red["diffuse"][0] > 0.6 and max(red["diffuse"][1:3]) < 0.2
    assert red["emission"][1] > 0 and red["emission"][0][0] > 0.6  # emissive red
    assert scenario["walk"]["ground"]["z"] == [0.0, 0.0, 0.0, 0.0]


def _expected_view(res: Result, frames) -> np.ndarray:
    """Normalised camera coordinates (x right, y up from the bottom) of every joint, from the
    CameraPath by the OpenCV model, pixels ``u = k d_xy + principal point``."""
    cam = res.camera
    w, h = cam.image_size
    cx, cy = (w / 2, h / 2) if cam.principal_point is None else cam.principal_point
    out = []
    for f in frames:
        R, C = cam.rotation[f - 1], cam.position[f - 1]
        d = (res.positions[f - 1] - C) @ R.T  # camera coordinates, OpenCV axes
        if cam.model == "weak_perspective":
            uv = cam.scale[f - 1] * d[:, :2]
        else:
            uv = cam.focal_px[f - 1] * d[:, :2] / d[:, 2:3]
        out.append(np.column_stack([(uv[:, 0] + cx) / w, 1.0 - (uv[:, 1] + cy) / h]))
    return np.array(out)


@pytest.mark.parametrize("label, key", [("walk", "walk"), ("walk_persp", "persp")])
def test_recovered_camera(scenario, inputs, label, key):
    res = inputs[key]
    frames = scenario["_frames"]
    c = scenario[label]["camera"]
    F = res.n_frames
    assert c["scene_camera"] and c["resolution"] == list(res.camera.image_size)
    assert c["sensor_fit"] == "HORIZONTAL"
    for path in ("location", "rotation_quaternion"):
        for i in range(3 if path == "location" else 4):
            k = c["fcurves"][f"{path}[{i}]"]
            assert (k["n"], k["first"], k["last"]) == (F, 1.0, F)  # keyed on every frame
    M = np.array(c["matrix"])
    np.testing.assert_allclose(M[:, :3, 3], res.camera.position[_idx(frames)], atol=ATOL)
    # Blender's camera looks along its -Z with +Y up: OpenCV z forward, y down
    np.testing.assert_allclose(-M[:, :3, 2], res.camera.rotation[_idx(frames), 2], atol=1e-6)
    np.testing.assert_allclose(-M[:, :3, 1], res.camera.rotation[_idx(frames), 1], atol=1e-6)
    w = res.camera.image_size[0]
    assert (res.camera.principal_point is None) == (label == "walk")  # both cases covered
    if res.camera.model == "weak_perspective":
        assert c["type"] == "ORTHO" and "ortho_scale[0]" in c["data_fcurves"]
        np.testing.assert_allclose(c["ortho_scale"], w / res.camera.scale[_idx(frames)],
                                   rtol=1e-6)
    else:
        assert c["type"] == "PERSP" and "lens[0]" in c["data_fcurves"]
        np.testing.assert_allclose(c["lens"], res.camera.focal_px[_idx(frames)] * 36.0 / w,
                                   rtol=1e-6)
    # the strongest check: Blender's projection of every joint = the camera model's, to 0.13 px
    view = np.array(c["view"])[:, :, :2]
    np.testing.assert_allclose(view, _expected_view(res, frames), atol=1e-4)
    p = scenario[label]["camera_path"]
    assert (p["type"], p["splines"], p["spline_type"], p["n"]) == ("CURVE", 1, "POLY", F)
    np.testing.assert_allclose(np.array(p["points"])[:, :3], res.camera.position, atol=ATOL)


def test_nrsfm_skeleton(scenario, inputs):
    res = inputs["walk"]
    frames = scenario["_frames"]
    b = scenario["walk"]
    pos = res.nrsfm_positions[_idx(frames)]
    assert sorted(b["nrsfm"]) == sorted(res.joints)
    mesh = np.array(b["nrsfm_mesh"])
    for j, joint in enumerate(res.joints):
        got = np.array(b["nrsfm"][joint])
        ok = np.isfinite(pos[:, j]).all(axis=1)
        np.testing.assert_allclose(got[ok], pos[ok, j], atol=ATOL, err_msg=joint)
        np.testing.assert_allclose(mesh[ok, j], pos[ok, j], atol=ATOL, err_msg=joint)
    wrist = res.joints.index("l_wrist")
    assert not np.isfinite(pos[:, wrist]).all(), "the NaN gap must be among the frames"
    nm = b["nrsfm_object"]
    hooks = [m for m in nm["modifiers"] if m[0] == "HOOK"]
    assert len(hooks) == len(res.joints) and nm["modifiers"][-1][0] == "SKIN"
    assert nm["vertices"] == len(res.joints) and nm["edges"] == len(res.joints) - 1
    assert nm["skin_vertices"] > nm["vertices"]  # the skin made tubes of it
    grey = b["materials"]["07_01 NRSfM"]["diffuse"]
    assert max(grey[:3]) - min(grey[:3]) < 0.05


def test_settings_change_the_bake(scenario, inputs):
    b = scenario["options"]
    res = inputs["walk"]
    roles = {o["role"] for o in b["objects"].values()}
    assert roles == {"armature", "ground", "grf", "torque"}  # no camera, no NRSfM skeleton
    # a re-bake: names (and, on 4.4+, action slots) are the first bake's again
    assert b["collection"] == "07_01 result" and "07_01.armature" in b["objects"]
    assert b["action"]["name"] == "07_01 result"
    assert b["action"]["slot"] in (None, "OB07_01.armature")
    mags = _torque_magnitudes(res.torques)
    frames = scenario["_frames"]
    np.testing.assert_allclose(np.array(b["torque"]["l_knee"]["scale"])[:, 0],
                               mags["l_knee"][_idx(frames)] / 250.0, atol=1e-6)
    for foot, name in enumerate(FEET):
        F = np.linalg.norm(res.foot_forces[_idx(frames), foot], axis=1)
        got = np.array(b["grf"][name]["scale"])[:, 2]
        on = got > 0
        assert on.any()
        np.testing.assert_allclose(got[on], F[on] / 500.0, atol=1e-6)


# --------------------------------------------------------------------------- re-runs, errors


def _bake_data(snap):
    return {k: v for k, v in snap.items() if k not in ("props", "selected", "active")}


def test_rebake_replaces_only_its_own_collection(scenario):
    assert scenario["rebake_return"] == ["FINISHED"]
    first, again = scenario["after_first"], scenario["after_rebake"]
    # same names of everything (no leaked meshes, materials, actions, cameras...)
    assert _bake_data(again) == _bake_data(first)
    ids1, ids2 = scenario["bake_ids_first"], scenario["bake_ids_rebake"]
    assert list(ids1) == list(ids2) == ["07_01 result"] and ids1 != ids2  # a new bake
    two = scenario["bake_ids_two"]
    assert len(two["before"]) == 2 and set(two["before"]) == set(two["after"])
    persp = scenario["walk_persp"]["collection"]
    assert two["after"][persp] == two["before"][persp]  # the other source's bake untouched
    walk = next(n for n in two["before"] if n != persp)
    assert two["after"][walk] != two["before"][walk]


def test_user_objects_are_never_touched(scenario):
    before = scenario["user_before"]
    assert "user_tri" in before and "Cube" in before
    assert scenario["user_after_bake"] == before
    assert scenario["after_rebake"]["user"] == before
    for e in scenario["errors_with_bake"] + scenario["injected"]:
        assert e["after"]["user"] == before


def test_bad_result_files_leave_the_scene_unchanged(scenario, inputs):
    assert len(scenario["errors"]) == len(inputs["bad"]) == 9
    for e in scenario["errors"] + scenario["errors_with_bake"]:
        assert e["raised"] is not None, f"{e['label']}: no error for {e['path']}"
        assert "Traceback" not in e["raised"], f"{e['label']}:\n{e['raised']}"
        assert Path(e["path"]).name in e["raised"], e["raised"]
        assert e["after"] == e["before"], e["label"]
    with_bake = scenario["errors_with_bake"][0]["before"]
    assert any(n.endswith(" result") for n in with_bake["collections"])


def test_failures_midway_roll_back_everything(scenario):
    labels = [e["label"] for e in scenario["injected"]]
    assert labels == ["typed:nrsfm", "typed:keys", "bug:nrsfm", "bug:keys", "bug:armature"]
    for e in scenario["injected"]:
        assert e["raised"] is not None, e["label"]
        assert e["after"] == e["before"], e["label"]
        assert e["after"]["mode"] == "OBJECT"
        if e["label"].startswith("typed"):
            assert "injected failure while baking" in e["raised"]
            assert "Traceback" not in e["raised"]
        elif e["label"] == "bug:armature":
            assert "IndexError" in e["raised"]  # a bug stays visible as a traceback
        else:
            assert "ZeroDivisionError" in e["raised"]


# --------------------------------------------------------------------------- exports


def test_blender_bvh_and_fbx_exports_of_the_baked_armature(scenario, inputs):
    res = inputs["walk"]
    rep = scenario["blender_exports"]
    assert rep["bvh_return"] == ["FINISHED"] and rep["fbx_return"] == ["FINISHED"]
    assert rep["bvh_frames_line"] == f"Frames: {res.n_frames}"
    assert rep["bvh_text_head"].startswith("HIERARCHY\nROOT pelvis")
    assert rep["fbx_magic"].startswith("Kaydara FBX Binary") and rep["fbx_size"] > 10_000
    J = {j: i for i, j in enumerate(res.joints)}
    for kind in ("bvh", "fbx"):
        r = rep[kind]
        assert r["bones"] == sorted(s.name for s in SEGMENTS), kind
        for f in scenario["_frames"]:
            for s in SEGMENTS:
                # BVH text has 6 decimals, FBX doubles: re-imported heads within 1 mm
                np.testing.assert_allclose(r["head"][str(f)][s.name],
                                           res.positions[f - 1, J[s.proximal]], atol=BONE_ATOL,
                                           err_msg=f"{kind} {s.name} frame {f}")


def test_result_exports(scenario):
    rep = scenario["result_exports"]
    assert rep["export_csv"] == dict(ret=["FINISHED"]), rep
    assert rep["export_opensim"] == dict(ret=["FINISHED"]), rep
    assert {"walk.csv", "walk.mot", "walk.sto"} <= set(rep["files"])
    assert (scenario["_out"] / "walk.csv").stat().st_size > 0
