"""The headless main job (``addon/batch.py``) from the source tree, as scripts/main_job.sh runs it.

Three batch launches (success on the bundled samples, a bad input, bad arguments) and one launch
that opens the saved .blend.  Tolerance ``ATOL = 1e-5`` m: float32 storage in Blender (see
test_extension.py).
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
SAMPLE_TRACKS = ROOT / "sample_data" / "tracks" / "pose2sim_balancing_cam01.csv"
SAMPLE_MOCAP = ROOT / "sample_data" / "mocap" / "walking" / "07_01.npz"
ATOL = 1e-5


def run_batch(blender_cmd, args, workdir: Path):
    workdir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(workdir / "blender_user"))
    env.pop("PYTHONPATH", None)
    return subprocess.run(blender_cmd + [str(BATCH)] + args, cwd=workdir, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def job(blender_cmd, tmp_path_factory):
    assert SAMPLE_TRACKS.is_file() and SAMPLE_MOCAP.is_file(), "bundled samples are missing"
    work = tmp_path_factory.mktemp("batch_ok")
    out = work / "out"
    proc = run_batch(blender_cmd, ["--tracks", str(SAMPLE_TRACKS), "--mocap", str(SAMPLE_MOCAP),
                                   "--out", str(out), "--resolution", "320x180"], work)
    assert proc.returncode == 0, f"batch failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return out, proc


def test_batch_writes_scene_render_and_summary(job):
    out, proc = job
    assert "monokinetics batch: wrote" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] is True and summary["addon_module"] == "monokinetics"  # source tree
    assert summary["tracks"]["collection"] == "pose2sim_balancing_cam01"
    assert summary["mocap"]["collection"] == "07_01"
    assert summary["tracks"]["source"] == str(SAMPLE_TRACKS)
    assert summary["resolution"] == [320, 180]
    assert summary["scene"]["render_proxies"] > 0
    assert Path(summary["blend"]) == out / "scene.blend"
    from core.io import read_motion, read_tracks

    t, m = read_tracks(SAMPLE_TRACKS), read_motion(SAMPLE_MOCAP)
    assert summary["tracks"]["info"].startswith(f"{t.n_frames} frames, {t.n_joints} joints")
    assert summary["mocap"]["info"].startswith(f"{m.n_frames} frames, {len(m.joints)} joints")
    assert summary["scene"]["frame_end"] == max(t.n_frames, m.n_frames)


def test_saved_blend_and_render_hold_the_animation(job, run_blender, tmp_path_factory):
    out, _ = job
    frames = [1, 40, 90]
    rep = run_blender(Path(__file__).parent / "scenarios" / "inspect_blend.py",
                      dict(blend=str(out / "scene.blend"), frames=frames,
                           png=str(out / "render.png")),
                      tmp_path_factory.mktemp("inspect_blend"))
    assert rep["png"]["size"] == [320, 180]
    # the 2D track markers are drawn red, the mocap joints blue: both must be in the picture
    assert rep["png"]["red"] > 10, "no red 2D-track markers rendered"
    assert rep["png"]["blue"] > 10, "no blue mocap joints rendered"
    assert rep["camera"] and rep["lights"] and rep["engine"] == "BLENDER_WORKBENCH"
    assert sorted(k for k in rep["collections"].values() if k) == ["motion3d", "tracks2d"]
    from core.io import read_motion, read_tracks

    m = read_motion(SAMPLE_MOCAP)
    knee = m.joint("l_knee")
    np.testing.assert_allclose(rep["world"]["motion3d:l_knee"], knee[[f - 1 for f in frames]],
                               atol=ATOL)
    # the image plane was moved beside the walker: markers move with it
    t = read_tracks(SAMPLE_TRACKS)
    w, h = t.image_size
    j = t.joints.index("l_knee")
    shift = np.array(rep["plane_location"])
    for i, f in enumerate(frames):
        if t.visible[f - 1, j]:
            x, y = t.xy[f - 1, j]
            np.testing.assert_allclose(rep["world"]["tracks2d:l_knee"][i],
                                       shift + [(x - w / 2) / 1000, 0.0, (h - y) / 1000],
                                       atol=ATOL)


def test_batch_bad_input_fails_with_one_line(blender_cmd, tmp_path):
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(b"PK\x03\x04 not a zip" * 20)
    out = tmp_path / "out"
    # Blender's own convention: the job's arguments after "--"
    proc = run_batch(blender_cmd, ["--", "--tracks", str(bad), "--mocap", str(SAMPLE_MOCAP),
                                   "--out", str(out)], tmp_path)
    assert proc.returncode == 1
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("monokinetics batch:")]
    assert len(lines) == 1 and lines[0].startswith("monokinetics batch: error: ")
    assert "corrupt.npz" in lines[0] and "not a readable .npz" in lines[0]
    assert "Traceback" not in proc.stderr + proc.stdout
    assert not (out / "summary.json").exists()


def test_batch_bad_arguments_exit_2(blender_cmd, tmp_path):
    proc = run_batch(blender_cmd, ["--tracks", "x.csv", "--resolution", "big"], tmp_path)
    assert proc.returncode == 2
    assert "usage: addon/batch.py" in proc.stderr
