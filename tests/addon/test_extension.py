"""The extension as a user gets it: built zip, installed into Blender, enabled, driven by bpy.ops.

One background Blender launch (``scenarios/extension_scenario.py``) installs the zip into an
isolated ``BLENDER_USER_RESOURCES``, enables / disables / re-enables it, imports every input,
runs the error paths and reports JSON; the tests below check that report against values computed
here from the input files with ``core`` and the documented pixel -> scene mapping.

Tolerances: Blender stores keyframe values and matrices in float32; coordinates here are below
3 m, so one rounding is < 3e-7 m and a parent composition a few of those.  ``ATOL = 1e-5`` m is
safe for that and still 100x finer than one pixel at 1000 px per metre.
"""
from __future__ import annotations

import math
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = Path(__file__).resolve().parent / "scenarios"
SAMPLE_TRACKS = ROOT / "sample_data" / "tracks" / "pose2sim_balancing_cam01.csv"
SAMPLE_MOCAP = ROOT / "sample_data" / "mocap" / "walking" / "07_01.npz"
SAMPLE_OPENPOSE = ROOT / "sample_data" / "tracks" / "pose2sim_balancing_cam01_json"
ATOL = 1e-5


def expected_scene_points(xy, image_wh, ppu):
    """The documented mapping (addon/convert.py), written out again independently."""
    w, h = image_wh
    out = np.zeros(xy.shape[:-1] + (3,))
    out[..., 0] = (xy[..., 0] - w / 2.0) / ppu
    out[..., 2] = (h - xy[..., 1]) / ppu
    return out


# --------------------------------------------------------------------------- the zip


def test_zip_is_validated_and_lean(extension_zip):
    zip_path, stdout = extension_zip
    assert f"{zip_path} {zip_path.stat().st_size} bytes" in stdout
    with zipfile.ZipFile(zip_path) as zf:
        names = zf.namelist()
        manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
    for required in ("blender_manifest.toml", "__init__.py", "addon/__init__.py", "addon/anim.py",
                     "addon/batch.py", "core/__init__.py", "core/io/__init__.py"):
        assert required in names
    forbidden = ("tests/", "tools/", "scripts/", ".venv/", ".ci/", ".git", "build/", "out/",
                 "eval/", "docs/")
    assert not [n for n in names if n.startswith(forbidden)], names
    assert not [n for n in names if "numpy" in n.lower() or n.endswith((".whl", ".pyc"))
                or "__pycache__" in n or n.startswith("requirements")]
    shipped = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "sample_data").rglob("*")
                     if p.is_file() and "__pycache__" not in p.parts)
    assert set(shipped) <= set(names), "sample_data/ must ship with the extension"
    assert zip_path.stat().st_size < 50 * 2**20, "keep the extension small"
    assert manifest["id"] == "monokinetics" and manifest["type"] == "add-on"
    assert manifest["blender_version_min"] == "4.2.0"
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert set(manifest["permissions"]) == {"files"}, "no network permission"
    assert "platforms" not in manifest and "wheels" not in manifest


# --------------------------------------------------------------------------- Blender run


@pytest.fixture(scope="module")
def scenario(run_blender, extension_zip, addon_inputs, tmp_path_factory):
    f = {k: str(v) for k, v in addon_inputs.items()}
    op_file = str(sorted(Path(f["openpose"]).glob("*_keypoints.json"))[1])
    imports = [
        dict(kind="tracks", path=f["tracks"], label="tracks"),
        dict(kind="mocap", path=f["motion"], label="motion"),
        dict(kind="tracks", path=f["tracks_nosize"], label="tracks_nosize",
             prefs={"pixels_per_unit": 500.0}),
        dict(kind="tracks", path=op_file, label="openpose_file"),
        dict(kind="tracks", path=f["openpose"], label="openpose_folder", fps_override=25.0),
    ]
    imports += [dict(kind="tracks", path=str(SAMPLE_TRACKS), label="sample_tracks"),
                dict(kind="mocap", path=str(SAMPLE_MOCAP), label="sample_mocap"),
                dict(kind="tracks", path=str(SAMPLE_OPENPOSE), label="sample_openpose",
                     fps_override=60.0)]
    errors = [dict(kind="tracks", path=f[k], label=k) for k in
              ("bad_corrupt", "bad_unknown", "bad_plain", "bad_broken_op", "missing",
               "bad_broken")]
    errors += [dict(kind="mocap", path=f[k], label=f"mocap:{k}") for k in
               ("bad_corrupt_mocap", "bad_broken", "bad_unknown", "tracks", "missing")]
    inject = [dict(kind="tracks", path=f["tracks"], label="tracks"),
              dict(kind="mocap", path=f["motion"], label="motion")]
    work = tmp_path_factory.mktemp("blender_extension")
    batch = dict(tracks=str(ROOT / "sample_data" / "tracks" / "cmu_115_06_moving_cam.csv"),
                 model="lifting", frames="8:42", out=str(work / "batch_out"))
    config = dict(zip=str(extension_zip[0]), imports=imports, errors=errors, inject=inject,
                  batch=batch)
    result = run_blender(SCENARIOS / "extension_scenario.py", config, work)
    result["_batch_out"] = batch["out"]
    return result


def imported(scenario, label):
    entry = next(e for e in scenario["imports"] if e["label"] == label)
    assert entry["ok"], f"{label}: {entry.get('error')}"
    assert entry["return"] == ["FINISHED"] and len(entry["new_collections"]) == 1
    return entry


def test_install_enable_disable_cycle(scenario):
    off = dict(op_tracks=False, op_mocap=False, panel=False, scene_prop=False, enabled=False)
    on = {k: True for k in off}
    assert scenario["steps"][-1] == "done", scenario["steps"]
    assert scenario["before_install"] == off
    assert scenario["install_return"] == ["FINISHED"]
    assert scenario["after_install"] == on
    assert scenario["after_disable"] == off
    assert scenario["after_enable"] == on
    assert scenario["final_disable"] == off


def test_installed_copy_is_what_runs(scenario, extension_zip):
    with zipfile.ZipFile(extension_zip[0]) as zf:
        zipped = sorted(n for n in zf.namelist() if not n.endswith("/"))
    assert scenario["installed_files"] == zipped
    mods = scenario["modules"]
    inst = scenario["installed_dir"]
    assert "bl_ext.user_default.monokinetics.core.io" in mods  # core imported lazily, installed
    outside = {m: p for m, p in mods.items() if not p.startswith(inst)}
    assert not outside, f"modules loaded from outside the installed extension: {outside}"


def test_preferences_panel_and_scene_properties(scenario):
    assert scenario["prefs"] == dict(bl_idname="bl_ext.user_default.monokinetics",
                                     pixels_per_unit=1000.0)
    assert scenario["panel"] == dict(space="VIEW_3D", region="UI", category="MonoKinetics")
    draw = scenario["panel_draw"]
    props = {d[1] for d in draw if d[0] == "prop"}
    assert {"tracks_path", "mocap_path", "fps_override", "body_height", "body_mass"} <= props
    assert all(d[2] for d in draw if d[0] in ("prop", "operator")), draw
    assert {d[1] for d in draw if d[0] == "operator"} == {"monokinetics.import_tracks",
                                                         "monokinetics.import_mocap"}
    assert scenario["scene_defaults"] == pytest.approx(
        dict(body_height=1.75, body_mass=75.0, fps_override=0.0))


def check_markers(entry, xy, visible, image_wh, ppu, joints):
    """Keys and evaluated world positions of every joint empty against the file."""
    pts = expected_scene_points(xy, image_wh, ppu)
    frames = np.array(entry["frames"])
    assert frames[0] == 1 and len(frames) == xy.shape[0]
    assert sorted(entry["joints"]) == sorted(joints)
    for j, name in enumerate(joints):
        d = entry["joints"][name]
        vis = visible[:, j]
        world = np.array(d["world"])
        scale = np.array(d["scale"])
        np.testing.assert_allclose(world[vis], pts[vis, j], atol=ATOL, err_msg=name)
        np.testing.assert_allclose(scale[vis], 1.0, atol=ATOL, err_msg=name)
        np.testing.assert_allclose(scale[~vis], 0.0, atol=ATOL, err_msg=name)
        curves = d["curves"]
        if vis.any():
            for axis in range(3):
                c = curves[f"location[{axis}]"]
                np.testing.assert_array_equal(c["frames"], frames[vis])  # keys on visible frames
                np.testing.assert_allclose(c["values"], pts[vis, j, axis], atol=ATOL)
                assert c["interpolation"] == ["LINEAR"]
        else:
            assert not any(k.startswith("location") for k in curves), name
        assert curves["scale[0]"]["interpolation"] == ["CONSTANT"]


def test_tracks_import_keys_follow_the_pixel_mapping(scenario, addon_inputs):
    from core.io import read_tracks

    t = read_tracks(addon_inputs["tracks"])
    e = imported(scenario, "tracks")
    assert e["collection"] == "walk_tracks" and e["linked_to_scene"]
    assert e["props"]["mk_kind"] == "tracks2d"
    assert e["props"]["mk_image_size"] == [1280, 720]
    assert e["props"]["mk_source"] == str(addon_inputs["tracks"])
    check_markers(e, t.xy, t.visible, (1280, 720), 1000.0, t.joints)
    # the image plane: 1.28 x 0.72 units in the XZ plane, bottom edge on Z = 0, facing -Y
    plane = e["objects"]["walk_tracks.image"]
    assert plane["type"] == "MESH" and plane["mk_image_size"] == [1280, 720]
    np.testing.assert_allclose(sorted(map(tuple, plane["world_verts"])),
                               sorted([(-0.64, 0, 0.72), (0.64, 0, 0.72), (0.64, 0, 0),
                                       (-0.64, 0, 0)]), atol=ATOL)
    np.testing.assert_allclose(plane["normal"], [0, -1, 0], atol=ATOL)
    for name, obj in e["objects"].items():
        if obj["mk_joint"]:
            assert obj["type"] == "EMPTY" and obj["parent"] == "walk_tracks.image"
            assert name == f"walk_tracks.{obj['mk_joint']}"
    # l_knee at frame k, spelled out once: pixel (x, y) -> (x/1000 - 0.64, 0, 0.72 - y/1000)
    k = int(np.flatnonzero(t.visible[:, t.joints.index("l_knee")])[3])
    x, y = t.xy[k, t.joints.index("l_knee")]
    np.testing.assert_allclose(e["joints"]["l_knee"]["world"][k],
                               [x / 1000 - 0.64, 0.0, 0.72 - y / 1000], atol=ATOL)
    assert e["scene"]["fps"] == 30 and e["scene"]["fps_base"] == pytest.approx(1.0)
    assert (e["scene"]["frame_start"], e["scene"]["frame_end"]) == (1, t.n_frames)
    occl = 100 * (1 - t.visible.mean())
    assert e["scene"]["tracks_info"] == (f"{t.n_frames} frames, {t.n_joints} joints, 30 fps, "
                                         f"{occl:.1f} % occluded")


def test_tracks_without_image_size_use_point_extent_and_preferences(scenario, addon_inputs):
    from core.io import read_tracks

    t = read_tracks(addon_inputs["tracks_nosize"])
    e = imported(scenario, "tracks_nosize")
    pts = t.xy[t.visible]
    wh = (math.ceil(pts[:, 0].max()), math.ceil(pts[:, 1].max()))
    assert e["props"]["mk_image_size"] == list(wh)
    assert e["props"]["mk_pixels_per_unit"] == 500.0
    check_markers(e, t.xy, t.visible, wh, 500.0, t.joints)


def test_motion_import_keys_positions(scenario, addon_inputs):
    from core.io import read_motion

    m = read_motion(addon_inputs["motion"])
    e = imported(scenario, "motion")
    assert e["collection"] == "walk_motion" and e["props"]["mk_kind"] == "motion3d"
    valid = np.isfinite(m.positions).all(axis=2)
    assert not valid[10:14, m.joints.index("l_wrist")].any()
    for j, name in enumerate(m.joints):
        d = e["joints"][name]
        np.testing.assert_allclose(np.array(d["world"])[valid[:, j]], m.positions[valid[:, j], j],
                                   atol=ATOL, err_msg=name)
        np.testing.assert_allclose(np.array(d["scale"])[~valid[:, j]], 0.0, atol=ATOL)
        assert e["objects"][d["object"]]["parent"] == "walk_motion.root"
    # inside the gap the marker glides linearly between the neighbouring valid samples
    w = m.joints.index("l_wrist")
    mid = np.array(e["joints"]["l_wrist"]["world"][11])
    np.testing.assert_allclose(mid, m.positions[9, w] + (m.positions[14, w] - m.positions[9, w])
                               * 2 / 5, atol=ATOL)
    assert e["scene"]["fps"] == 100 and (e["scene"]["frame_start"], e["scene"]["frame_end"]) \
        == (1, m.n_frames)
    assert e["scene"]["mocap_info"].startswith(f"{m.n_frames} frames, 21 joints, 100 fps")


def test_one_action_per_import_with_a_slot_per_object(scenario):
    e = imported(scenario, "motion")
    n_joints = len(e["joints"])
    if "slots" in e:  # Blender 4.4+: slotted actions
        assert e["actions"] == ["walk_motion"]
        assert len(e["slots"]) == n_joints and len(set(e["slots"])) == n_joints
    else:
        assert len(e["actions"]) == n_joints


def test_openpose_file_imports_its_folder(scenario, addon_inputs):
    from core.io import read_tracks

    t = read_tracks(addon_inputs["openpose"], fps=30.0)
    by_file = imported(scenario, "openpose_file")
    assert by_file["collection"] == "openpose_clip"
    assert by_file["props"]["mk_source"] == str(addon_inputs["openpose"])
    assert by_file["props"]["mk_fps"] == 30.0  # OpenPose stores no fps: the documented default
    wh = tuple(by_file["props"]["mk_image_size"])
    check_markers(by_file, t.xy, t.visible, wh, 1000.0, t.joints)
    assert not t.visible[2, t.joints.index("l_knee")]
    assert by_file["joints"]["l_knee"]["scale"][2] == pytest.approx([0.0, 0.0, 0.0])

    folder = imported(scenario, "openpose_folder")
    assert folder["props"]["mk_fps"] == 25.0 and folder["scene"]["fps"] == 25
    assert folder["collection"].startswith("openpose_clip")  # ".001": Blender's unique name


def test_bundled_samples_import(scenario):
    from core.io import read_motion, read_tracks

    assert SAMPLE_TRACKS.is_file() and SAMPLE_MOCAP.is_file(), "bundled samples are missing"
    t = read_tracks(SAMPLE_TRACKS)
    e = imported(scenario, "sample_tracks")
    assert e["props"]["mk_image_size"] == list(t.image_size)
    check_markers(e, t.xy, t.visible, t.image_size, 1000.0, t.joints)
    m = read_motion(SAMPLE_MOCAP)
    e = imported(scenario, "sample_mocap")
    for j in m.joints:
        ok = np.isfinite(m.joint(j)).all(axis=1)
        np.testing.assert_allclose(np.array(e["joints"][j]["world"])[ok], m.joint(j)[ok],
                                   atol=ATOL, err_msg=j)
    assert e["scene"]["fps"] == round(m.fps) and e["scene"]["frame_end"] == m.n_frames
    # a real OpenPose folder (Pose2Sim, BODY_25B) with the frame rate set in the panel
    op = read_tracks(SAMPLE_OPENPOSE, fps=60.0)
    e = imported(scenario, "sample_openpose")
    assert e["props"]["mk_fps"] == 60.0 and e["collection"] == SAMPLE_OPENPOSE.name
    check_markers(e, op.xy, op.visible, tuple(e["props"]["mk_image_size"]), 1000.0, op.joints)


def test_bad_files_raise_and_leave_the_scene_unchanged(scenario):
    assert len(scenario["errors"]) == 11
    for e in scenario["errors"]:
        assert e["raised"] is not None, f"{e['label']}: no error for {e['path']}"
        assert "Traceback" not in e["raised"], f"{e['label']}: not a clean report:\n{e['raised']}"
        assert Path(e["path"]).name in e["raised"], e["raised"]  # the message names the file
        assert e["after"] == e["before"], e["label"]
        assert e["before"]["frame_range"] == [7, 77]


def test_failures_midway_roll_back_everything(scenario):
    assert len(scenario["injected"]) == 4
    for e in scenario["injected"]:
        assert e["raised"] is not None, e["label"]
        assert e["after"] == e["before"], e["label"]
        if e["label"].endswith(":typed"):
            assert "injected failure while keying" in e["raised"]
            assert "Traceback" not in e["raised"]
        else:
            assert "ZeroDivisionError" in e["raised"]  # a bug stays visible as a traceback


def test_installed_batch_job_uses_the_installed_add_on(scenario):
    import json

    rep = scenario["batch_installed"]
    assert rep["rc"] == 0 and rep["after"]["enabled"]
    summary = json.loads((Path(scenario["_batch_out"]) / "summary.json").read_text())
    assert summary["addon_module"] == "bl_ext.user_default.monokinetics"
    assert summary["model"]["category"] == "lifting" and summary["result"]["frames"] == 34
    assert (Path(scenario["_batch_out"]) / "render.png").stat().st_size > 0
