"""The Run (``monokinetics.run``): 2D tracks -> pipeline -> bake, synchronous and modal, in
background Blender with the installed extension zip.

Two Blender launches (``scenarios/run_scenario.py``):

* ``main``: enable-time imports, panels, tracks preview, preference defaults, every error path,
  the synchronous Run through ``bpy.ops`` (and a re-run, the exports, a re-bake), then the modal
  Run driven event by event (TIMER steps, another event, ESC midway, ESC at once, Blender's own
  ``cancel()``, a failure midway);
* ``numpy_only``: scipy, scikit-learn and cvxpy made unimportable before the add-on is enabled,
  then the whole Run + bake (the bundled sample CSV), a modal Run and the exports.

The input is the real lift ``sample_data/mocap/lifting/115_06.npz`` projected by a seeded
weak-perspective camera (1 px noise, 5 % occlusion) and the bundled ``lifting`` model.  The Result
the Run produced inside Blender is saved as .npz; it must equal the pipeline run here on the same
file with the same settings, and the baked keys must equal its arrays.

Tolerances: keys are float32 in Blender: torques / forces up to ~1e4 -> ``rtol=1e-6`` plus a
small ``atol``; evaluated bone heads ``BONE_ATOL = 1e-3`` m as in test_bake.py (the bake's rigidity
tolerance and float32 matrix chains).  Blender and pytest run the same numpy and the same code but
not bit-identically (Blender sets up its own floating-point / threading environment).  Before the
coarse candidate search (``core.pipeline.SEARCH_TOLERANCES``) the measured differences were
4.2e-8 m in the NRSfM and final positions, 5.3e-6 N m in torques, 7.3e-5 N in GRF.  The search
integrates at rtol 1e-2, where a last-bit difference can flip one step's acceptance; the
refinement's rest angles then differ in their last digits, and the output moves by 0.16 mm
(positions), 0.7 mrad (q), 0.08 N m (torques), 1.4 N of 1240 N (GRF) and 1.7 mm (camera), with
the same choices.  ``PIPELINE_ATOL`` allows about 10x that; the k-NN (before any simulation)
keeps ``rel=1e-6``.  A Run with other settings (body size, model, camera, refinement) differs by
centimetres.  The results box and the baked keys are compared with the Run's own saved Result,
exactly (float32 keys); the modal and the synchronous Run in one Blender process must agree
exactly.
"""
from __future__ import annotations

import json
import shutil
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
SCENARIOS = HERE / "scenarios"
LIFT = ROOT / "sample_data" / "mocap" / "lifting" / "115_06.npz"
SAMPLE_CSV = ROOT / "sample_data" / "tracks" / "pose2sim_balancing_cam01.csv"
SAMPLE_OPENPOSE = ROOT / "sample_data" / "tracks" / "pose2sim_balancing_cam01_json"
LIFTING_MODEL = ROOT / "sample_data" / "models" / "lifting"
MODEL = "lifting"
FRAMES = [1, 12, 24, 36, 48]
PREFS = dict(default_body_height=1.82, default_body_mass=81.0, default_model="lifting",
             default_grf_scale=800.0, default_torque_scale=400.0)
BONE_ATOL = 1e-3  # m
PIPELINE_ATOL = dict(positions=2e-3, nrsfm_positions=2e-3, q=7e-3, torques=1.0,
                     foot_forces=15.0)  # m, m, m or rad, N m, N (module docstring)
CAMERA_ATOL = 2e-2  # m
ROLES = dict(armature=1, ground=1, grf=2, torque=12, camera=1, camera_path=1, nrsfm=1,
             nrsfm_joint=21)

sys.path.insert(0, str(ROOT))

from core.io import read_tracks  # noqa: E402
from core.result import Result  # noqa: E402
from core.skeleton import DOF_NAMES, SEGMENTS  # noqa: E402


# --------------------------------------------------------------------------- inputs


def _lift_tracks(path: Path, n_frames: int = 48) -> Path:
    from core.io import read_motion
    from core.nrsfm.synthetic import project, random_camera_path
    from core.train import canonicalise

    motion = canonicalise(read_motion(LIFT).frames(0, n_frames))
    rng = np.random.default_rng(0)
    cams = random_camera_path(motion.positions.mean(axis=1), rng, distance=(4.0, 6.0))
    tracks, _ = project(motion.positions, motion.joints, cams, fps=motion.fps, noise_px=1.0,
                        occlusion=0.05, rng=rng, source=str(path))
    tracks.save_npz(path)
    return path


def _bad_models(d: Path) -> dict:
    d.mkdir()
    empty = d / "empty_folder"
    empty.mkdir()

    def copy_with(name, change_meta=None, arrays=None) -> Path:
        dst = d / name
        shutil.copytree(LIFTING_MODEL, dst)
        if change_meta:
            meta = json.loads((dst / "jointmodel.json").read_text())
            change_meta(meta)
            (dst / "jointmodel.json").write_text(json.dumps(meta))
        if arrays is not None:
            (dst / "jointmodel.npz").write_bytes(arrays)
        return dst

    return dict(
        nrsfm_file=ROOT / "sample_data" / "models" / "nrsfm_lifting.npz",  # not a joint model
        empty_folder=empty,
        missing=d / "no_such_model",
        wrong_kind=copy_with("wrong_kind", lambda m: m.update(kind="SomethingElse")) /
        "jointmodel.json",
        newer=copy_with("newer", lambda m: m.update(version=999)),
        corrupt_arrays=copy_with("corrupt_arrays", arrays=b"PK\x03\x04 garbage" * 40),
    )


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, addon_inputs):
    assert LIFT.is_file() and (LIFTING_MODEL / "jointmodel.json").is_file(), \
        "bundled lift clip or lifting model missing"
    d = tmp_path_factory.mktemp("run_inputs")
    lift = _lift_tracks(d / "lift_115_06.npz")
    short = _lift_tracks(d / "short.npz", n_frames=3)
    bad_tracks = dict(corrupt=addon_inputs["bad_corrupt"], unknown=addon_inputs["bad_unknown"],
                      plain_csv=addon_inputs["bad_plain"],
                      broken_openpose=addon_inputs["bad_broken_op"],
                      missing=addon_inputs["missing"])
    preview = dict(npz=lift, csv=SAMPLE_CSV, openpose_folder=SAMPLE_OPENPOSE,
                   openpose_file=sorted(SAMPLE_OPENPOSE.glob("*.json"))[3],
                   synthetic_openpose=addon_inputs["openpose"],
                   corrupt=addon_inputs["bad_corrupt"])
    return dict(lift=lift, short=short, bad_tracks=bad_tracks, bad_models=_bad_models(d / "bad"),
                preview=preview)


@pytest.fixture(scope="module")
def expected(inputs):
    """The pipeline run here on the same file with the settings the Run must use."""
    from core.pipeline import run

    tracks = read_tracks(inputs["lift"])
    return run(tracks, MODEL, body_height=PREFS["default_body_height"],
               body_mass=PREFS["default_body_mass"], camera_model="auto", theta_choice="phase")


def _config(mode, zip_path, out, **kw):
    return dict(mode=mode, zip=str(zip_path), out=str(out), **kw)


@pytest.fixture(scope="module")
def scenario(run_blender, extension_zip, inputs, tmp_path_factory):
    work = tmp_path_factory.mktemp("blender_run")
    cfg = _config("main", extension_zip[0], work / "out", frames=FRAMES, prefs=PREFS,
                  tracks=str(inputs["lift"]), short_tracks=str(inputs["short"]),
                  bad_tracks={k: str(v) for k, v in inputs["bad_tracks"].items()},
                  bad_models={k: str(v) for k, v in inputs["bad_models"].items()},
                  preview={k: str(v) for k, v in inputs["preview"].items()})
    rep = run_blender(SCENARIOS / "run_scenario.py", cfg, work)
    rep["_out"] = work / "out"
    return rep


@pytest.fixture(scope="module")
def numpy_only(run_blender, extension_zip, inputs, tmp_path_factory):
    work = tmp_path_factory.mktemp("blender_run_numpy_only")
    cfg = _config("numpy_only", extension_zip[0], work / "out", tracks=str(SAMPLE_CSV),
                  modal_tracks=str(inputs["lift"]))
    return run_blender(SCENARIOS / "run_scenario.py", cfg, work)


def _labels(log):
    return [d[1] for d in log if d[0] == "label"]


# --------------------------------------------------------------------------- registration, UI


def test_operators_panels_and_lazy_imports(scenario):
    assert scenario["steps"][-1] == "done", scenario["steps"]
    assert scenario["install_return"] == ["FINISHED"]
    assert all(scenario["registered"].values()), scenario["registered"]
    assert scenario["bl_options"] == ["REGISTER", "UNDO"]
    panels = scenario["panels"]
    assert {p["category"] for p in panels.values()} == {"MonoKinetics"}
    assert panels["MONOKINETICS_PT_run"]["parent"] == "MONOKINETICS_PT_main"
    assert panels["MONOKINETICS_PT_result"]["parent"] == "MONOKINETICS_PT_main"
    assert not any(scenario["after_disable"].values())
    # enabling and drawing import no core module at all; reading tracks imports core.io, not
    # the pipeline; the pipeline arrives with the first Run
    for when in ("modules_after_enable", "modules_after_draw"):
        assert not [m for m in scenario[when] if m.startswith("core")], scenario[when]
    heavy = ("core.pipeline", "core.jointmodel", "core.nrsfm", "core.physics", "core.camera")
    assert "core.io" in scenario["modules_after_preview"]
    assert not [m for m in scenario["modules_after_preview"] if m.startswith(heavy)]
    assert "core.pipeline" in scenario["modules_after_run"]
    assert scenario["unset_after_enable"] == ["body_height", "body_mass", "model", "grf_scale",
                                              "torque_scale"]


def test_panels_follow_the_workflow(scenario):
    draw = scenario["draw_empty"]
    for log in draw.values():
        assert all(d[2] for d in log if d[0] in ("prop", "operator")), log
    main = [d[1] for d in draw["MONOKINETICS_PT_main"] if d[0] == "prop"]
    order = ["tracks_path", "fps_override", "image_size_override", "body_height", "body_mass"]
    assert [p for p in main if p in order] == order
    run = draw["MONOKINETICS_PT_run"]
    assert [d[1] for d in run if d[0] == "prop"][:2] == ["model", "camera_model"]
    assert [d[1] for d in run if d[0] == "operator"] == ["monokinetics.reset_settings",
                                                        "monokinetics.run"]
    # the default scene's model ("walking") may not be bundled yet: the panel then says so
    walking = (ROOT / "sample_data" / "models" / "walking" / "jointmodel.json").is_file()
    assert any("not installed" in t for t in _labels(run)) != walking
    result = draw["MONOKINETICS_PT_result"]
    assert not any("BW" in t for t in _labels(result))  # no results box before a result
    assert {"grf_scale", "torque_scale", "result_path"} <= {d[1] for d in result
                                                            if d[0] == "prop"}


def test_results_box_after_the_run(scenario):
    labels = _labels(scenario["draw_after_run"]["MONOKINETICS_PT_result"])
    res = Result.load_npz(scenario["run_result_npz"])     # the Run's own Result
    G = 9.80665
    total = res.foot_forces[:, :, 2].sum(axis=1).max()
    assert f"{res.n_frames} frames at 30 fps ({res.n_frames / 30:.2f} s), lifting" in labels
    assert any(t.startswith(f"Reprojection: {res.reprojection_px:.2f} px") for t in labels)
    assert f"Peak vertical GRF: {total:.0f} N ({total / (res.body_mass * G):.2f} BW)" in labels
    assert f"E_lv: {res.e_lv:.4g} N^2 m^2" in labels or \
        any(t.startswith(f"E_lv: {res.e_lv:.4g} N^2 m^2 (") for t in labels)
    assert f"Distance to training set: {res.knn_distance:.3g}" in labels
    assert any(t.startswith("Peak ") and "N m/kg" in t for t in labels)
    assert any(t.startswith("bundled lifting model; nearest training") for t in labels)
    assert res.warnings, "this clip is expected to carry a warning (time warp)"
    for w in res.warnings:
        assert textwrap.wrap(w, 52)[0] in labels, w
    ops = {d[1] for d in scenario["draw_after_run"]["MONOKINETICS_PT_result"]
           if d[0] == "operator"}
    assert {"monokinetics.export_csv", "monokinetics.export_opensim",
            "monokinetics.rebake", "monokinetics.bake_result"} <= ops


# --------------------------------------------------------------------------- tracks preview


def _preview_lines(t, notes=()):
    F, J = t.xy.shape[:2]
    w, h = t.image_size
    size = f"{w} x {h} px" if w > 0 and h > 0 else "image size unknown"
    occ = int(F * J - t.visible.sum())
    fps = f"{t.fps:.0f}" if float(t.fps).is_integer() else f"{t.fps:.3g}"
    lines = [f"{F} frames ({F / t.fps:.2f} s), {J} joints, {fps} fps, {size}",
             f"{occ} of {F * J} points occluded ({100.0 * occ / (F * J):.1f} %)"]
    if t.missing:
        lines.append("not in the file: " + ", ".join(t.missing))
    return lines + list(notes)


def test_tracks_preview_of_every_format(scenario, inputs):
    pv = scenario["preview"]
    assumed = "OpenPose files store no frame rate: assumed 30 fps (set Tracks FPS to change it)"
    want = dict(npz=("MonoKinetics tracks .npz", read_tracks(inputs["lift"]), ()),
                csv=("MonoKinetics CSV", read_tracks(SAMPLE_CSV), ()),
                openpose_folder=("OpenPose JSON folder", read_tracks(SAMPLE_OPENPOSE, fps=30.0),
                                 (assumed,)),
                synthetic_openpose=("OpenPose JSON folder",
                                    read_tracks(inputs["preview"]["synthetic_openpose"],
                                                fps=30.0), (assumed,)))
    want["openpose_file"] = want["openpose_folder"]  # one frame file means its folder
    for label, (fmt, t, notes) in want.items():
        assert pv[label]["error"] == "", (label, pv[label])
        assert pv[label]["format"] == fmt, label
        assert pv[label]["lines"] == _preview_lines(t, notes), label
    occluded = read_tracks(inputs["lift"])
    assert (~occluded.visible).sum() > 0  # the preview's count is not trivially zero
    assert pv["corrupt"]["format"] == "" and pv["corrupt"]["lines"] == []
    assert "corrupt.npz" in pv["corrupt"]["error"]
    # the panel's frame rate and image size override the file's
    op = read_tracks(SAMPLE_OPENPOSE, fps=50.0)
    from dataclasses import replace
    over = replace(op, image_size=(1088, 1920))
    assert scenario["preview_overridden"]["lines"] == _preview_lines(over)
    labels = _labels(scenario["draw_preview"])
    assert "Format: OpenPose JSON folder" in labels
    assert _preview_lines(over)[0] in labels


# --------------------------------------------------------------------------- error paths


def test_every_error_leaves_the_scene_unchanged(scenario, inputs):
    errors = {e["label"]: e for e in scenario["errors"]}
    assert len(errors) == len(inputs["bad_tracks"]) + len(inputs["bad_models"]) + 5
    for label, e in errors.items():
        assert e["raised"] is not None, f"{label}: no error"
        assert "Traceback" not in e["raised"], f"{label}: not a clean report:\n{e['raised']}"
        assert e["after"] == e["before"], label
    for k, path in inputs["bad_tracks"].items():
        assert Path(path).name in errors[f"tracks:{k}"]["raised"], errors[f"tracks:{k}"]
    assert "corrupt.npz" in errors["tracks:operator_path"]["raised"]
    assert "no 2D track file given" in errors["tracks:none"]["raised"]
    for k, path in inputs["bad_models"].items():
        msg = errors[f"model:{k}"]["raised"]
        assert Path(path).name in msg, msg
    assert "not a MonoKinetics joint model" in errors["model:nrsfm_file"]["raised"]
    assert "newer MonoKinetics" in errors["model:newer"]["raised"]
    assert "expected 'MonoKineticsJointModel'" in errors["model:wrong_kind"]["raised"]
    assert "no joint model file given" in errors["model:none"]["raised"]
    assert "set both width and height" in errors["settings:image_size"]["raised"]
    assert "need at least" in errors["tracks:too_short"]["raised"]
    # a failed Run writes nothing, not even the preference defaults
    assert scenario["unset_after_errors"] == scenario["unset_after_enable"]
    assert scenario["user_after_run"] == scenario["user_before"]


def test_failure_midway_leaves_the_scene_unchanged(scenario):
    e = scenario["failure_execute"]
    assert e["raised"] and "injected divergence" in e["raised"]
    assert "diverged for every Theta candidate" in e["raised"]
    assert e["after"] == e["before"]
    m = scenario["failure_modal"]
    assert m["start_return"] == ["RUNNING_MODAL"]
    assert m["returns"][-1] == ["CANCELLED"] and m["after"] == m["before"]
    assert not m["active_after"] and m["poll_after"] and m["generator_closed"]


# --------------------------------------------------------------------------- the Run


def test_run_bakes_one_collection(scenario, inputs):
    assert scenario["run_return"] == ["FINISHED"]
    r = scenario["run"]
    stem = inputs["lift"].stem
    assert r["collection"] == f"{stem} result" and r["linked"]
    assert r["key"] == "run:" + str(inputs["lift"])
    assert scenario["run_collections"] == [r["collection"]]
    roles = {}
    for name, o in r["objects"].items():
        roles.setdefault(o["role"], []).append(name)
        assert o["bake"] == r["bake"], name
    assert {k: len(v) for k, v in roles.items()} == ROLES
    assert roles["armature"] == [f"{stem}.armature"]
    assert sorted(roles["grf"]) == [f"{stem}.grf.l_foot", f"{stem}.grf.r_foot"]
    assert sorted(roles["torque"]) == sorted(f"{stem}.torque.{o['joint']}"
                                             for o in r["objects"].values()
                                             if o["role"] == "torque")
    assert f"{stem}.torque.l_knee" in roles["torque"]
    assert roles["camera"] == [f"{stem}.camera"] and r["camera"]["scene_camera"]
    assert r["armature"]["bones"] == [s.name for s in SEGMENTS]
    # unset settings took the preferences' values, which the bake used and the scene now shows
    assert {o["grf_scale"] for o in r["objects"].values() if o["role"] == "grf"} == {800.0}
    assert {o["torque_scale"] for o in r["objects"].values()
            if o["role"] == "torque"} == {400.0}
    # the Physical Parameters setting (default: closest per phase) reached the pipeline
    assert scenario["theta_choice_after_run"] == "phase"
    assert "physics: per phase: " in scenario["run_info_after_run"]
    # ... and "k-NN Regression (Paper)" runs the paper's rule
    assert scenario["first_rule_return"] == ["FINISHED"]
    assert "physics: k-NN regression" in scenario["first_rule_run_info"]
    assert "refinement kept: " not in scenario["first_rule_run_info"]
    # the Refinement setting reaches the pipeline (default 'auto', as `expected` ran it)
    assert "refinement kept: " in scenario["run_info_after_run"]
    assert scenario["refine_mode_options"] == {
        "offset": ["offset"], "gauss-newton": ["gauss-newton"],
        "both": ["offset", "gauss-newton"], "auto": "auto"}
    # ... and so does the Lookahead
    assert scenario["lookahead_option"] == pytest.approx(0.25)
    assert scenario["props_after_run"] == pytest.approx(dict(
        body_height=1.82, body_mass=81.0, model="lifting", grf_scale=800.0,
        torque_scale=400.0))
    assert scenario["unset_after_run"] == []
    assert (r["scene"]["frame_start"], r["scene"]["frame_end"]) == (1, 48)
    assert r["scene"]["fps"] == 30
    assert scenario["after_run"]["user"] == scenario["before_run"]["user"]
    print(f"\nRun (execute) of 48 frames inside Blender: "
          f"{scenario['seconds_run']:.2f} s wall")


def test_run_result_is_the_pipelines(scenario, expected):
    got = Result.load_npz(scenario["run_result_npz"])
    assert got.n_frames == expected.n_frames == 48
    assert got.body_mass == 81.0 and got.body_height == pytest.approx(1.82)
    assert got.category == "lifting" and got.warnings == expected.warnings
    worst = {}
    for name, atol in PIPELINE_ATOL.items():
        a, b = getattr(got, name), getattr(expected, name)
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=atol, err_msg=name)
        worst[name] = float(np.nanmax(np.abs(a - b)))
    np.testing.assert_allclose(got.camera.position, expected.camera.position, rtol=1e-6,
                               atol=CAMERA_ATOL)
    assert got.knn_distance == pytest.approx(expected.knn_distance, rel=1e-6)
    print("\nRun inside Blender vs the pipeline here, max |difference|: "
          + ", ".join(f"{k} {v:.2g}" for k, v in worst.items()))


def test_keys_equal_the_result(scenario):
    res = Result.load_npz(scenario["run_result_npz"])     # the Run's own Result
    r = scenario["run"]
    keys = r["armature"]["keys"]
    F = res.n_frames
    idx = [f - 1 for f in FRAMES]
    for i in range(6, len(DOF_NAMES)):
        k = keys[f'["tau_{DOF_NAMES[i]} [N m]"][0]']
        assert k["n"] == F
        got = [k["at"][str(f)] for f in FRAMES]
        # float32 keys (module docstring)
        np.testing.assert_allclose(got, res.torques[idx, i], rtol=1e-6, atol=1e-4,
                                   err_msg=DOF_NAMES[i])
    for foot, side in enumerate("lr"):
        for a, axis in enumerate("xyz"):
            k = keys[f'["grf_{side}_{axis} [N]"][0]']
            got = [k["at"][str(f)] for f in FRAMES]
            np.testing.assert_allclose(got, res.foot_forces[idx, foot, a], rtol=1e-6,
                                       atol=1e-3, err_msg=f"grf {side} {axis}")
    assert np.abs(res.foot_forces[idx, :, 2]).max() > 50.0  # the checked forces are not zero
    J = {j: n for n, j in enumerate(res.joints)}
    worst = 0.0
    for f in FRAMES:
        for s in SEGMENTS:
            head = np.array(r["armature"]["head"][str(f)][s.name])
            want = res.positions[f - 1, J[s.proximal]]
            np.testing.assert_allclose(head, want, atol=BONE_ATOL,
                                       err_msg=f"{s.name} head, frame {f}")
            worst = max(worst, np.abs(head - want).max())
    print(f"\nworst evaluated bone head error of the Run's bake: {worst * 1e3:.4f} mm")
    # the camera is keyed on every frame
    frames = [float(f) for f in range(1, F + 1)]
    cam = r["camera"]
    for path in ("location", "rotation_quaternion"):
        for i in range(3 if path == "location" else 4):
            c = cam["keys"][f"{path}[{i}]"]
            assert c["n"] == F and c["frames"] == frames, (path, i)
    lens = cam["data_keys"].get("lens[0]") or cam["data_keys"].get("ortho_scale[0]")
    assert lens["n"] == F and lens["frames"] == frames
    assert cam["type"] == ("ORTHO" if res.camera.model == "weak_perspective" else "PERSP")


def test_rerun_replaces_only_its_collection(scenario):
    assert scenario["rerun_return"] == ["FINISHED"]
    before, after = scenario["rerun"]["before"], scenario["rerun"]["after"]
    assert len(before) == len(after) == 1
    assert before[0][0] == after[0][0] and before[0][2] == after[0][2]  # same name, same key
    assert before[0][1] != after[0][1]                                  # a new bake
    assert scenario["rerun"]["user"] == scenario["user_before"]


def test_exports_rebake_and_reset(scenario):
    ex = scenario["exports"]
    assert ex["export_csv"] == ["FINISHED"] and ex["export_opensim"] == ["FINISHED"], ex
    assert {"run.csv", "run.mot", "run.sto"} <= set(ex["files"])
    rb = scenario["rebake"]
    assert scenario["rebake_return"] == ["FINISHED"]
    assert len(rb["before"]) == len(rb["after"]) == 1 and rb["before"][0][1] != rb["after"][0][1]
    assert rb["before"][0][2] == rb["after"][0][2]        # the Run's key: replaced in place
    assert rb["torque_scales"] == [250.0]
    assert rb["run_bake"] == rb["result_bake"]          # still the Run's result: warnings stay
    assert any(t.startswith("the clip lasts") for t in rb["warnings_drawn"])
    assert scenario["reset_return"] == ["FINISHED"]
    assert scenario["after_reset"] == dict(body_mass=81.0, torque_scale=400.0)


# --------------------------------------------------------------------------- modal


def test_modal_run_steps_and_bakes(scenario, expected):
    m = scenario["modal_full"]
    assert m["poll_before"] and m["start_return"] == ["RUNNING_MODAL"] and m["active"]
    assert not m["poll_running"]  # one Run at a time
    labels = _labels(m["draw_running"])
    assert any(t.startswith("Running: ") for t in labels)
    assert "monokinetics.run" not in {d[1] for d in m["draw_running"] if d[0] == "operator"}
    assert m["other_event"] == ["PASS_THROUGH"] and not m["other_event_stepped"]
    rets = m["returns"]
    assert rets[-1] == ["FINISHED"] and all(r == ["RUNNING_MODAL"] for r in rets[:-1])
    assert len(rets) >= 6  # NRSfM, k-NN, body, simulation phases, camera, analysis, Result
    fr = m["fractions"]
    assert all(b >= a for a, b in zip(fr, fr[1:])) and fr[-1] == 1.0
    # nothing in the scene changes while the Run is going
    assert m["during"] and all(s == m["before"] for s in m["during"])
    log = m["progress_log"]
    shows = [e for e in log if e[0] == "show"]
    assert len(shows) == len(rets) and all(e[3] for e in log)  # status text on the workspace
    assert log[-1][0] == "clear"
    assert not m["active_after"] and m["poll_after"] and m["timer_after"]
    assert m["generator_closed"]
    assert m["collections"] == scenario["run_collections"]  # replaced its own collection
    # the same code in the same process as the synchronous Run: the very same numbers
    got = Result.load_npz(m["result_npz"])
    sync = Result.load_npz(scenario["run_result_npz"])
    for name in ("positions", "torques", "foot_forces", "q"):
        np.testing.assert_array_equal(getattr(got, name), getattr(sync, name), err_msg=name)
    steps = m["step_seconds"]
    print(f"\nmodal Run: {len(steps)} steps, longest {max(steps):.3f} s, "
          f"total {sum(steps):.2f} s (the UI waits at most one step)")


@pytest.mark.parametrize("label", ["esc_midway", "esc_at_once"])
def test_esc_cancels_and_changes_nothing(scenario, label):
    m = scenario[f"modal_{label}"]
    assert m["start_return"] == ["RUNNING_MODAL"]
    assert m["returns"][-1] == ["CANCELLED"]
    assert len(m["returns"]) == (3 if label == "esc_midway" else 1)
    if label == "esc_midway":
        assert 0.0 < m["stopped_at"][0] < 1.0, m["stopped_at"]
    assert m["after"] == m["before"]
    assert not m["active_after"] and m["poll_after"] and m["timer_after"]
    assert m["generator_closed"]
    assert m["progress_log"][-1][0] == "clear"


def test_blender_cancel_changes_nothing(scenario):
    m = scenario["modal_cancel_method"]
    assert m["start_return"] == ["RUNNING_MODAL"]
    assert m["after"] == m["before"] and not m["active_after"] and m["poll_after"]


# --------------------------------------------------------------------------- numpy only


def test_run_and_bake_need_numpy_only(numpy_only):
    r = numpy_only
    assert r["steps"][-1] == "done", r["steps"]
    assert r["preloaded"] == []                  # the blocker is not a formality
    assert not r["enabled_after_install"] and r["enabled"]
    assert r["preview"]["format"] == "MonoKinetics CSV" and r["preview"]["error"] == ""
    assert r["run_return"] == ["FINISHED"]
    assert r["collections"] == [f"{SAMPLE_CSV.stem} result"]
    assert r["objects"] == sum(ROLES.values())
    assert r["summary"]["frames"] == read_tracks(SAMPLE_CSV).n_frames
    assert r["modal"]["returns"][-1] == ["FINISHED"]
    assert r["exports"] == dict(export_csv=["FINISHED"], export_opensim=["FINISHED"])
    assert r["pipeline_loaded"]
    assert r["attempts"] == [], f"blocked modules were asked for: {r['attempts']}"
    assert r["blocked_loaded"] == []
    print(f"\nnumpy-only Run + bake of the bundled sample CSV "
          f"({r['summary']['frames']} frames): {r['seconds_run']:.2f} s wall")

