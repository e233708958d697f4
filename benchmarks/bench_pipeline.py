"""Held-out numbers of the full pipeline (not a test: it prints and writes JSON).

For each held-out CMU walking clip: the joint model is rebuilt without it
(:func:`core.train.leave_out`: PCA refitted, its sequences dropped, no Theta refitted), its first
gait cycle (canonical frame) is projected by a random static weak-perspective camera and run
through :func:`core.pipeline.run`.  Reported per clip and as means: the paper's 3D error and
MPJPE after one rigid alignment per sequence (:func:`core.metrics.sequence_errors`) of the final
(simulated) motion and of the NRSfM stage; per-bone length std before / after physics; heel /
toe penetration; the k-NN distance.  Then the wall and CPU time per stage for a 100-frame clip
(the Pose2Sim balancing tracks and a projected 100-frame walk).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_pipeline.py \\
        --model walking --clips 07_01,02_01,05_01,08_03 --out out/bench_pipeline.json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core.analysis import bone_length_stats, foot_penetration  # noqa: E402
from core.io import read_tracks  # noqa: E402
from core.jointmodel import JointModel, stature  # noqa: E402
from core.metrics import sequence_errors  # noqa: E402
from core.nrsfm.synthetic import project, random_camera_path  # noqa: E402
from core.physics.model import mean_bone_lengths  # noqa: E402
from core.pipeline import run  # noqa: E402
from core.train import canonicalise, leave_out, load_clips  # noqa: E402


def held_out(jm, clips, clip: str, seed: int, camera: str) -> dict:
    loo = leave_out(jm, clips, [clip])
    seq = next(s for s in jm.sequences if s["clip"] == clip and not s["synthetic"])
    motion = {c: m for c, _, m, _ in clips}[clip]
    a, b = seq["frames"]
    truth = canonicalise(motion.frames(a, b))
    rng = np.random.default_rng(seed)
    cams = random_camera_path(truth.positions.mean(axis=1), rng, distance=(3.0, 10.0))
    tracks, _ = project(truth.positions, truth.joints, cams, fps=truth.fps)
    height = stature(mean_bone_lengths(truth.positions))
    tim, info = {}, {}
    res = run(tracks, loo, body_height=height, camera_model=camera, timings=tim, info=info)
    fin = sequence_errors(res.positions, truth.positions)
    rough = sequence_errors(res.nrsfm_positions, truth.positions)
    return {"clip": clip, "frames": [a, b], "knn_distance": res.knn_distance,
            "neighbours": info["neighbour_clips"], "theta_source": info["theta_source"],
            "final": fin, "nrsfm": rough,
            "bone_std_final_m": bone_length_stats(res.positions, res.joints)["mean_std_m"],
            "bone_std_nrsfm_m": bone_length_stats(res.nrsfm_positions, res.joints)["mean_std_m"],
            "penetration_max_m": foot_penetration(res.positions, res.joints)["max_m"],
            "warnings": list(res.warnings), "timings_s": tim}


def stage_times(jm, tracks, camera: str, repeats: int) -> dict:
    rows = []
    for _ in range(repeats):
        tim = {}
        run(tracks, jm, camera_model=camera, timings=tim, body_height=1.75)
        rows.append(tim)
    keys = rows[0].keys()
    return {k: float(np.median([r[k] for r in rows])) for k in keys}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="walking")
    ap.add_argument("--clips", default="07_01,02_01,05_01,08_03")
    ap.add_argument("--camera", default="auto")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_pipeline.json")
    args = ap.parse_args(argv)
    jm = JointModel.load(args.model)
    clips = load_clips(sorted((ROOT / "sample_data" / "mocap" / jm.category).glob("*.npz")))
    rows = []
    for i, c in enumerate(x for x in args.clips.split(",") if x):
        r = held_out(jm, clips, c, args.seed + i, args.camera)
        rows.append(r)
        print(f"{c}: paper error final {r['final']['paper']:.3f} m / NRSfM "
              f"{r['nrsfm']['paper']:.3f} m; MPJPE {r['final']['mpjpe']:.3f} / "
              f"{r['nrsfm']['mpjpe']:.3f} m; bone std {r['bone_std_final_m']:.2e} / "
              f"{r['bone_std_nrsfm_m']:.4f} m; penetration {r['penetration_max_m']:.3f} m; "
              f"knn {r['knn_distance']:.2f} ({', '.join(r['neighbours'])})", flush=True)
    summary = {k: float(np.mean([r[s][m] for r in rows])) for k, s, m in (
        ("paper_final_m", "final", "paper"), ("paper_nrsfm_m", "nrsfm", "paper"),
        ("mpjpe_final_m", "final", "mpjpe"), ("mpjpe_nrsfm_m", "nrsfm", "mpjpe"))}
    summary["bone_std_final_m"] = float(np.mean([r["bone_std_final_m"] for r in rows]))
    summary["bone_std_nrsfm_m"] = float(np.mean([r["bone_std_nrsfm_m"] for r in rows]))
    # time per stage, 100 frames
    pose2sim = read_tracks(ROOT / "sample_data" / "tracks" / "pose2sim_balancing_cam01.csv")
    walk = {c: m for c, _, m, _ in clips}.get("07_04") or clips[0][2]
    walk100 = canonicalise(walk.frames(0, 100))
    cams = random_camera_path(walk100.positions.mean(axis=1), np.random.default_rng(1))
    wtracks, _ = project(walk100.positions, walk100.joints, cams, fps=walk100.fps)
    times = {"pose2sim_100_frames": stage_times(jm, pose2sim, args.camera, args.repeats),
             "walk_100_frames": stage_times(jm, wtracks, args.camera, args.repeats)}
    out = {"model": args.model, "held_out": rows, "summary": summary, "stage_times_s": times,
           "machine": {"platform": platform.platform(), "processor": platform.processor(),
                       "cpus": os.cpu_count(),
                       "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")},
           "date": time.strftime("%Y-%m-%d %H:%M:%S")}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, default=str))
    print(json.dumps({"summary": summary, "stage_times_s": times}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
