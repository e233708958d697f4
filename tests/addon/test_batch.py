"""The headless job (``addon/batch.py``) from the source tree, as scripts/main_job.sh runs it.

Every launch is a subprocess with the bpy wheel's Python, in both invocation styles: the job's
arguments straight after the script (``python addon/batch.py ARGS``) and after ``--``
(Blender's convention, ``blender -b --python addon/batch.py -- ARGS``).  Input: the bundled
lifting track (``sample_data/tracks/cmu_115_06_moving_cam.csv``, real CMU 115_06 projected by a
moving camera) and the bundled lifting joint model, frames 8..41 (the lift) to keep it quick.

Tolerances: ``ATOL = 1e-4`` m between the render body's armature-deformed vertices and the
result's joints (float32 storage and matrices in Blender; a wrong bone binding is off by
centimetres); pixel thresholds are stated where they are used.
"""
from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
BATCH = ROOT / "addon" / "batch.py"
SAMPLE_TRACKS = ROOT / "sample_data" / "tracks" / "cmu_115_06_moving_cam.csv"
MODEL = "lifting"
FRAMES = "8:42"
N_FRAMES = 34
ATOL = 1e-4


def run_batch(blender_cmd, args, workdir: Path):
    workdir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(workdir / "blender_user"))
    env.pop("PYTHONPATH", None)
    return subprocess.run(blender_cmd + [str(BATCH)] + args, cwd=workdir, env=env,
                          capture_output=True, text=True, timeout=900)


def job_args(out: Path, *extra: str):
    return ["--tracks", str(SAMPLE_TRACKS), "--model", MODEL, "--height", "1.75",
            "--mass", "75", "--frames", FRAMES, "--out", str(out), *extra]


def error_lines(proc):
    return [ln for ln in proc.stderr.splitlines() if ln.startswith("monokinetics batch:")]


@pytest.fixture(scope="module")
def job(blender_cmd, tmp_path_factory):
    """Wheel style: png still through the recovered camera, Workbench, 320x180."""
    assert SAMPLE_TRACKS.is_file(), "bundled sample track is missing"
    work = tmp_path_factory.mktemp("batch_ok")
    out = work / "out"
    proc = run_batch(blender_cmd, job_args(out, "--resolution", "320x180"), work)
    assert proc.returncode == 0, f"batch failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return out, proc, json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def inspected(job, run_blender, tmp_path_factory):
    out, _, summary = job
    return run_blender(Path(__file__).parent / "scenarios" / "inspect_batch.py",
                       dict(blend=str(out / "scene.blend"), frames=[1, 12, N_FRAMES],
                            still_frame=summary["scene"]["still_frame"],
                            png=str(out / "render.png")),
                       tmp_path_factory.mktemp("inspect_batch"))


def test_batch_writes_everything(job):
    out, proc, s = job
    assert "monokinetics batch: wrote" in proc.stdout
    assert s["ok"] is True and s["addon_module"] == "monokinetics"  # from the source tree
    assert s["inputs"]["tracks"] == str(SAMPLE_TRACKS)
    assert s["inputs"]["frames_used"] == [8, 42] and s["inputs"]["frames_in_file"] == 90
    assert s["model"]["category"] == "lifting"
    assert s["subject"] == {"height_m": 1.75, "mass_kg": 75.0}
    assert s["result"]["frames"] == N_FRAMES and s["resolution"] == [320, 180]
    assert s["scene"]["frame_start"] == 1 and s["scene"]["frame_end"] == N_FRAMES
    assert s["scene"]["view"] == "recovered" and s["scene"]["engine"] == "BLENDER_WORKBENCH"
    for key in ("blend", "png", "export_csv", "export_mot", "export_sto", "export_grf",
                "export_npz", "export_summary"):
        assert Path(s["files"][key]).is_file() and Path(s["files"][key]).stat().st_size > 0, key
    assert not (out / "scene.blend1").exists()
    for stage in ("read_tracks", "pipeline", "pipeline.nrsfm", "pipeline.simulation",
                  "pipeline.camera", "bake", "save", "render_png", "export", "total"):
        assert s["seconds"][stage] is not None and s["seconds"][stage] >= 0, stage
    assert isinstance(s["warnings"], list)


def test_summary_numbers_are_the_results(job):
    """summary.json reports the exported Result's own numbers (no second computation)."""
    from core.analysis import summary
    from core.result import Result

    out, _, s = job
    res = Result.load_npz(out / "result.npz")
    ref = summary(res)
    assert res.n_frames == N_FRAMES and res.category == "lifting"
    assert s["result"]["e_lv_N2m2"] == pytest.approx(res.e_lv, rel=1e-12)
    assert s["result"]["knn_distance"] == pytest.approx(res.knn_distance, rel=1e-12)
    assert s["result"]["reprojection_px"] == pytest.approx(res.reprojection_px, rel=1e-12)
    assert s["result"]["peak_vertical_grf_N"] == pytest.approx(ref["peak_vertical_grf_N"])
    assert s["result"]["peak_joint_torque_Nm"] == pytest.approx(ref["peak_joint_torque_Nm"])
    assert s["result"]["camera_model"] == res.camera.model
    assert list(s["warnings"][:len(res.warnings)]) == list(res.warnings)


def test_saved_scene_holds_the_bake_and_render_setup(inspected, job):
    _, _, s = job
    rep = inspected
    kinds = sorted(k for k in rep["collections"].values() if k)
    assert kinds == ["result"]
    assert "MonoKinetics render" in rep["collections"]
    assert rep["camera"] == s["scene"]["camera"] and rep["camera_role"] == "camera"
    assert len(rep["lights"]) == 2 and rep["engine"] == "BLENDER_WORKBENCH"
    assert rep["frame_range"] == [1, N_FRAMES] and rep["resolution"] == [320, 180]
    assert {"armature", "ground", "grf", "torque", "camera", "render_body"} <= set(rep["roles"])


def test_render_body_sits_on_the_result_joints(inspected, job):
    from core.result import Result

    out, _, _ = job
    res = Result.load_npz(out / "result.npz")
    verts = np.array(inspected["body"]["vertices"])
    for i, f in enumerate([1, 12, N_FRAMES]):
        np.testing.assert_allclose(verts[i], res.positions[f - 1], atol=ATOL,
                                   err_msg=f"frame {f}")


def test_workbench_render_shows_the_skeleton(inspected):
    """Inside the armature's projected bounding box the render differs from the background;
    the sky above it is plain background."""
    rep = inspected
    png = rep["png"]
    assert png["size"] == [320, 180]
    x0, y0, x1, y1 = rep["bbox_px"]
    assert rep["bbox_depth_min"] > 0, "skeleton behind the camera"
    assert 0 <= x0 < x1 <= 320 and 0 <= y0 < y1 <= 180, f"skeleton not in view: {rep['bbox_px']}"
    assert png["inside_pixels"] > 300
    # a body of tubes fills a sizeable part of its box; the plain sky differs nowhere
    assert png["inside_differs"] > 0.15, png
    assert png["outside_top_differs"] < 0.01, png
    assert png["std_inside"] > 3 * png["std_outside_top"], png
    # the light-blue body is in the box, not elsewhere; torque spheres are red
    assert png["body_inside"] > 80 and png["body_inside"] > 10 * png["body_outside"], png
    assert png["red"] > 10, png


def test_blender_style_arguments_side_view_and_mp4(blender_cmd, tmp_path):
    """``-- ARGS`` (as ``blender -b --python addon/batch.py -- ARGS``): side view, mp4 only,
    the offset refinement only."""
    out = tmp_path / "out"
    proc = run_batch(blender_cmd, ["--"] + job_args(out, "--view", "side", "--render", "mp4",
                                                    "--resolution", "160x96",
                                                    "--refine-mode", "offset"), tmp_path)
    assert proc.returncode == 0, f"batch failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    s = json.loads((out / "summary.json").read_text())
    assert s["scene"]["view"] == "side" and s["scene"]["camera"] == "MonoKinetics side camera"
    assert s["result"]["refine_modes"] == ["offset"]
    assert s["result"]["refine_mode"] in (None, "offset")
    assert s["result"]["pass_choice"] in ("reprojection", "nrsfm")   # how that was decided
    assert "png" not in s["files"] and not (out / "render.png").exists()
    mp4 = out / "render.mp4"
    data = mp4.read_bytes()
    assert len(data) > 1000 and data[4:8] == b"ftyp", "not an MP4 file"


def test_overview_with_labels(blender_cmd, tmp_path):
    """The overview camera sees the recovered camera (a pyramid on it, its path rendered); the
    labels and the panel's results box are text objects on the render camera."""
    out = tmp_path / "out"
    proc = run_batch(blender_cmd, job_args(out, "--view", "overview", "--labels",
                                           "--resolution", "192x108"), tmp_path)
    assert proc.returncode == 0, f"batch failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    s = json.loads((out / "summary.json").read_text())
    assert s["scene"]["view"] == "overview"
    assert s["scene"]["camera"] == "MonoKinetics overview camera"
    assert {"label body", "label torque", "label panel", "label camera"} <= set(
        s["scene"]["labels"]), s["scene"]["labels"]
    assert (out / "render.png").stat().st_size > 0


def test_bad_file_fails_with_one_line(blender_cmd, tmp_path):
    bad = tmp_path / "corrupt.csv"
    bad.write_text("# monokinetics-tracks v1\n# fps: 30\nframe,pelvis_x,pelvis_y\n0,1,abc\n")
    out = tmp_path / "out"
    proc = run_batch(blender_cmd, ["--", "--tracks", str(bad), "--model", MODEL, "--height",
                                   "1.7", "--mass", "70", "--out", str(out)], tmp_path)
    assert proc.returncode == 1, proc.stderr[-2000:]
    lines = error_lines(proc)
    assert len(lines) == 1 and lines[0].startswith("monokinetics batch: error: "), proc.stderr
    assert "corrupt.csv" in lines[0]
    assert "Traceback" not in proc.stderr + proc.stdout
    assert not out.exists(), "a failed input must not leave an output folder"


@pytest.mark.parametrize("case", ["missing_file", "wrong_model", "frames_outside"])
def test_bad_inputs_exit_1(blender_cmd, tmp_path, case):
    out = tmp_path / "out"
    args = job_args(out)
    if case == "missing_file":
        args[1] = str(tmp_path / "nope.csv")
        expect = "nope.csv"
    elif case == "wrong_model":
        args[3] = str(tmp_path / "no_model")
        expect = "no_model"
    else:
        args[args.index("--frames") + 1] = "80:120"
        expect = "outside"
    proc = run_batch(blender_cmd, args, tmp_path)
    assert proc.returncode == 1, proc.stderr[-2000:]
    lines = error_lines(proc)
    assert len(lines) == 1 and expect in lines[0], proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert not out.exists()


@pytest.mark.parametrize("args", [
    ["--tracks", "x.csv", "--model", "walking", "--mass", "70", "--out", "o"],   # no --height
    ["--tracks", "x.csv", "--model", "walking", "--height", "1.7", "--mass", "70",
     "--out", "o", "--frames", "9:3"],
    ["--tracks", "x.csv", "--model", "walking", "--height", "1.7", "--mass", "5",
     "--out", "o"],
    ["--tracks", "x.csv", "--model", "walking", "--height", "1.7", "--mass", "70",
     "--out", "o", "--render", "avi"],
], ids=["missing_height", "empty_frames", "mass_range", "render_kind"])
def test_bad_arguments_exit_2(blender_cmd, tmp_path, args):
    proc = run_batch(blender_cmd, args, tmp_path)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "usage: addon/batch.py" in proc.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("name,clip", [("cmu_07_01_moving_cam", "walking/07_01.npz"),
                                       ("cmu_115_06_moving_cam", "lifting/115_06.npz")])
def test_bundled_tracks_are_the_mocap_through_their_camera(name, clip):
    """The main job's inputs: each CSV is its real mocap clip through the stored moving camera
    (``<name>.camera.npz``) plus the documented 1 px noise (no Blender needed)."""
    from core.io import read_motion, read_tracks

    tracks = read_tracks(ROOT / "sample_data" / "tracks" / f"{name}.csv")
    cam = np.load(ROOT / "sample_data" / "tracks" / f"{name}.camera.npz")
    motion = read_motion(ROOT / "sample_data" / "mocap" / clip)
    assert tracks.n_frames == motion.n_frames and tracks.fps == motion.fps
    assert tracks.image_size == (1280, 720) and tracks.missing == ("lumbar", "thorax")
    header = (ROOT / "sample_data" / "tracks" / f"{name}.csv").read_text().splitlines()[4]
    assert header.startswith("# source: synthetic projection of real CMU mocap")
    idx = [motion.joints.index(j) for j in tracks.joints]
    X = motion.positions[:, idx]
    Y = np.einsum("fij,fkj->fki", cam["rotation"], X - cam["position"][:, None])
    xy = cam["focal_px"][:, None, None] * Y[..., :2] / Y[..., 2:3] + cam["principal_point"]
    err = tracks.xy - xy
    assert tracks.visible.all()
    assert 0.8 < err.std() < 1.2 and np.abs(err).max() < 6.0   # N(0, 1 px), rounded to 0.01
    # the camera really moves and keeps looking at the subject
    assert np.linalg.norm(cam["position"][-1] - cam["position"][0]) > 1.5
    assert np.all(Y[..., 2] > 3.0)
