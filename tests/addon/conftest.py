"""Fixtures of the Blender tests: the built extension zip, input files, one Blender run.

Each Blender run is a subprocess (bpy state is global) with ``BLENDER_USER_RESOURCES`` in a
temporary folder, so the extension is installed there as a user would install it and never
imported from the source tree.  A scenario script does many things in one launch and reports
JSON; the test functions check parts of that report.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run_blender(blender_cmd, script: Path, config: dict, workdir: Path, timeout: float = 600):
    """Run ``script`` in background Blender with an isolated user folder; return its JSON."""
    workdir.mkdir(parents=True, exist_ok=True)
    config = dict(config, result=str(workdir / "result.json"), source_root=str(ROOT))
    cfg = workdir / "config.json"
    cfg.write_text(json.dumps(config))
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(workdir / "blender_user"),
               PYTHONDONTWRITEBYTECODE="1")
    env.pop("PYTHONPATH", None)
    proc = subprocess.run(blender_cmd + [str(script), "--", str(cfg)], cwd=workdir, env=env,
                          capture_output=True, text=True, timeout=timeout)
    res_path = Path(config["result"])
    result = json.loads(res_path.read_text()) if res_path.is_file() else {}
    log = f"--- stdout ---\n{proc.stdout[-4000:]}\n--- stderr ---\n{proc.stderr[-4000:]}"
    assert proc.returncode == 0 and result, (
        f"Blender scenario {script.name} exited {proc.returncode}; "
        f"crash: {result.get('crash', '')}\n{log}")
    result["_log"] = log
    return result


@pytest.fixture(scope="session")
def run_blender(blender_cmd):
    """``run_blender(script, config, workdir) -> dict``: one background Blender launch."""
    def run(script: Path, config: dict, workdir: Path, timeout: float = 600) -> dict:
        return _run_blender(blender_cmd, script, config, workdir, timeout)
    return run


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory):
    """(zip path, build tool's stdout): built with Blender's tool and validated."""
    out = tmp_path_factory.mktemp("build")
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"),
                           "--output-dir", str(out)], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert proc.returncode == 0, f"build failed:\n{proc.stdout}\n{proc.stderr}"
    zips = sorted(out.glob("*.zip"))
    assert len(zips) == 1, f"expected one zip in {out}, found {zips}"
    return zips[0], proc.stdout


def _synthetic_tracks(path: Path, *, image_size, joints, seed: int, n_frames: int = 40):
    from core.types import Tracks2D

    rng = np.random.default_rng(seed)
    w, h = image_size if image_size != (0, 0) else (900, 700)
    xy = np.stack([rng.uniform(40, w - 40, (n_frames, len(joints))),
                   rng.uniform(40, h - 40, (n_frames, len(joints)))], axis=-1)
    visible = rng.random((n_frames, len(joints))) > 0.2
    visible[:, 0] = True                        # one joint always visible
    visible[:, -1] = False                      # one joint never visible
    visible[5:9, 1] = False                     # a gap
    xy[~visible & (rng.random(visible.shape) < 0.5)] = np.nan  # half the hidden ones NaN
    Tracks2D(xy=xy, visible=visible, confidence=np.where(visible, 0.9, 0.1), fps=30.0,
             image_size=image_size, joints=joints, source="synthetic").save_npz(path)
    return path


def _synthetic_motion(path: Path, seed: int = 3, n_frames: int = 30):
    from core.skeleton import JOINTS
    from core.types import Motion3D

    rng = np.random.default_rng(seed)
    pos = np.cumsum(rng.normal(0, 0.01, (n_frames, len(JOINTS), 3)), axis=0)
    pos += rng.uniform(-0.3, 0.3, (1, len(JOINTS), 3)) + np.array([0.5, 1.0, 1.0])
    pos[10:14, JOINTS.index("l_wrist")] = np.nan   # a marker gap
    Motion3D(positions=pos, fps=100.0, joints=JOINTS, source="synthetic").save_npz(path)
    return path


def _openpose_folder(folder: Path, n_frames: int = 4) -> Path:
    """COCO-17 keypoints of one person in OpenPose's per-frame JSON files."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(7)
    base = np.array([[500, 100], [510, 90], [490, 90], [520, 95], [480, 95], [560, 200],
                     [440, 200], [590, 300], [410, 300], [600, 390], [400, 390], [540, 420],
                     [460, 420], [545, 560], [455, 560], [550, 700], [450, 700]], float)
    for f in range(n_frames):
        kp = base + rng.normal(0, 2, base.shape) + [3 * f, 0]
        conf = np.full(17, 0.9)
        flat = np.column_stack([kp, conf])
        if f == 2:
            flat[13] = 0.0  # l_knee undetected in frame 2: OpenPose writes 0, 0, 0
        doc = {"version": 1.3, "people": [{"person_id": [-1],
                                          "pose_keypoints_2d": flat.ravel().tolist()}]}
        (folder / f"clip_{f:012d}_keypoints.json").write_text(json.dumps(doc))
    return folder


@pytest.fixture(scope="session")
def addon_inputs(tmp_path_factory):
    """Input files: synthetic (made here) and the bundled samples when they exist."""
    from core.skeleton import JOINTS

    d = tmp_path_factory.mktemp("inputs")
    files = dict(
        tracks=_synthetic_tracks(d / "walk_tracks.npz", image_size=(1280, 720), joints=JOINTS,
                                 seed=1),
        tracks_nosize=_synthetic_tracks(d / "nosize.npz", image_size=(0, 0),
                                        joints=JOINTS[5:], seed=2),
        motion=_synthetic_motion(d / "walk_motion.npz"),
        openpose=_openpose_folder(d / "openpose_clip"),
    )
    bad = d / "bad"
    bad.mkdir()
    (bad / "corrupt.npz").write_bytes(b"PK\x03\x04 this is not a zip archive" * 10)
    (bad / "corrupt_mocap.npz").write_bytes(b"\x00\x01garbage" * 50)
    (bad / "unknown.xyz").write_text("1 2 3\n")
    (bad / "plain.csv").write_text("a,b,c\n1,2,3\n")
    (bad / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    (bad / "broken_op").mkdir()
    (bad / "broken_op" / "x_000000000000_keypoints.json").write_text("{not json")
    (bad / "broken_op" / "x_000000000001_keypoints.json").write_text("{not json")
    files.update({f"bad_{p.stem}": p for p in bad.iterdir()})
    files["missing"] = d / "does_not_exist.csv"
    return files
