"""The full-pipeline evaluation's static-camera runs alone: final 3D error per held-out sequence.

    .venv/bin/python tools/eval_static.py --category walking --sequences 0-7 [--refine-mode auto]
    .venv/bin/python tools/eval_static.py --category walking --sequences 10,13,16 --noise 0.2

The same fold (the sequence's whole clip left out of the joint model and its NRSfM base poses),
static camera (seed 0), body height and metric as ``core.evaluation_pipeline``'s static runs,
through its own helpers, without the sweeps, moving cameras, subject01, E_lv and timing, so
that a change of the inference can be measured in minutes.  ``--noise`` adds the harness's
Gaussian 2D noise (a fraction of the projected body height, its random draw).  The sequence
indices are those of the harness's test list (``_test_sequences``): with ``--max-sequences 8``
the harness evaluates 0-7; the walking dev set used to choose inference variants is
10,13,16,19,22,25,28 (docs/evaluation.md).  The test list (and the cameras, seeded by the
index) is the model's own sequence list; ``--tests-from MODEL`` takes another model's, so that
a retrained model is compared with the bundled one on the same runs.  Prints one line per
sequence and the mean; with ``--json`` writes them too.  ``--jobs N`` runs the sequences in N
forked processes (the harness's ``_execute``; the lines then come as runs finish).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core import evaluation_pipeline as ep  # noqa: E402
from core.jointmodel import JointModel  # noqa: E402
from core.pipeline import REFINE_MODE_CHOICES as MODES  # noqa: E402
from core.pipeline import run  # noqa: E402
from core.train import leave_out, load_clips  # noqa: E402


def _indices(text: str) -> list:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b) + 1) if b else [int(a)])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--category", required=True)
    ap.add_argument("--model", help="joint model folder (default sample_data/models/<category>)")
    ap.add_argument("--tests-from", metavar="MODEL",
                    help="joint model whose sequence list (and so camera seeds) defines the test "
                         "sequences (default: --model); compares two models on the same runs")
    ap.add_argument("--data", type=Path, help="mocap folder (default sample_data/mocap/<category>)")
    ap.add_argument("--sequences", default="0-7", help="test-list indices, e.g. 0-7 or 10,13")
    ap.add_argument("--refine-mode", choices=tuple(MODES), default="auto")
    ap.add_argument("--refine", type=int, default=1)
    ap.add_argument("--noise", type=float, default=0.0, help="2D noise, fraction of body height")
    ap.add_argument("--lookahead", type=float,
                    help="the per-phase choice's lookahead (default core.pipeline.LOOKAHEAD)")
    ap.add_argument("--json", type=Path, help="write the rows and the mean here")
    ap.add_argument("--moving", type=int, metavar="PATHS", default=0,
                    help="instead of the static cameras: the harness's first PATHS random moving "
                         "camera paths, spread over the selected sequences as the harness does "
                         "(path j goes to sequence j mod n; the same seeds), with the camera "
                         "path errors (the chosen model and weak perspective forced)")
    ap.add_argument("--save", type=Path, metavar="DIR",
                    help="write each run's simulated joints, the truth and the run's settings "
                         "as DIR/<index>.npz (for studies of the later stages, e.g. the camera)")
    ap.add_argument("--jobs", type=int, default=1,
                    help="worker processes (default 1; the same numbers for any number)")
    args = ap.parse_args(argv)
    model = args.model or str(ROOT / "sample_data" / "models" / args.category)
    data = args.data or ROOT / "sample_data" / "mocap" / args.category
    jm = JointModel.load(model, category=args.category)
    clips = load_clips(sorted(p for p in data.iterdir() if p.suffix.lower() in ep.MOTION_SUFFIXES))
    tests = ep._test_sequences(JointModel.load(args.tests_from, category=args.category)
                               if args.tests_from else jm, clips, False)

    def one(k: int, j: int = -1) -> dict:
        seq = tests[k]
        fold = leave_out(jm, clips, [seq.clip])
        pos = seq.positions
        if j < 0:
            tracks, _, _ = ep._static_tracks(seq, 0, "noise" if args.noise else None,
                                             args.noise)
        else:           # the harness's moving_run
            tracks, _, path = ep._moving_tracks(seq, j)
        info, tim = {}, {}
        c0 = time.process_time()
        res = run(tracks, fold, body_height=ep._height_of(pos), body_mass=jm.body_mass,
                  refine=args.refine, refine_modes=MODES[args.refine_mode], info=info,
                  timings=tim, lookahead=args.lookahead)
        e = ep.final_errors(res.positions, pos)
        if args.save:
            args.save.mkdir(parents=True, exist_ok=True)
            np.savez(args.save / f"{k}.npz", positions=res.positions, truth=pos,
                     nrsfm=res.nrsfm_positions, joints=np.array(res.joints),
                     fps=seq.fps, label=seq.label, index=k, noise=args.noise)
        row = {"sequence": seq.label, "index": k, "paper": e["paper"], "mpjpe": e["mpjpe"],
               "refine_mode": info.get("refine_mode"), "pass": info.get("pass_used"),
               "cpu_s": time.process_time() - c0,
               "simulation_cpu_s": tim.get("simulation_cpu"),
               "search_to_output_joint_change_m": info.get("search_to_output_joint_change_m"),
               "warnings": list(res.warnings)}
        cam_txt = ""
        if j >= 0:
            row["path"] = j
            row.update(ep._camera_metrics(res, tracks, pos, path))
            cam_txt = (f"  path {j}: camera {row['camera']['position_m']:.2f} m "
                       f"{row['camera']['angle_deg']:.1f} deg ({res.camera.model}), weak "
                       f"{row['camera_weak']['position_m']:.2f} m")
        print(f"{seq.label:24s} final {e['paper']:.3f} m  MPJPE {e['mpjpe']:.3f} m  "
              f"kept: {row['pass'] or row['refine_mode'] or 'unrefined'}  simulation {tim['simulation_cpu']:.1f} s"
              f" CPU{cam_txt}", flush=True)       # from the worker, as it finishes
        return row

    # the harness's runner: with --jobs N the sequences run in N forked processes
    ks = _indices(args.sequences)
    if args.moving:
        plan = [(ks[j % len(ks)], j) for j in range(args.moving)]
    else:
        plan = [(k, -1) for k in ks]
    rows = ep._execute([(lambda k=k, j=j: one(k, j), f"{k}/{j}") for k, j in plan],
                       args.jobs, lambda _msg: None)
    mean = {k: float(np.mean([r[k] for r in rows])) for k in ("paper", "mpjpe")}
    print(f"MEAN ({len(rows)}) final {mean['paper']:.3f} m  MPJPE {mean['mpjpe']:.3f} m")
    if args.moving:
        for key in ("camera", "camera_weak"):
            mean[key] = {m: float(np.mean([r[key][m] for r in rows]))
                         for m in ("position_m", "angle_deg")}
        mean["perspective_chosen"] = sum(r["camera"]["model"] == "perspective" for r in rows)
        print(f"camera path: {mean['camera']['position_m']:.3f} m "
              f"{mean['camera']['angle_deg']:.2f} deg (perspective chosen on "
              f"{mean['perspective_chosen']} of {len(rows)}); weak perspective forced "
              f"{mean['camera_weak']['position_m']:.3f} m {mean['camera_weak']['angle_deg']:.2f} deg")
    if args.json:
        args.json.write_text(json.dumps({"settings": vars(args) | {"json": str(args.json),
                                                                   "data": str(data)},
                                         "rows": rows, "mean": mean}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
