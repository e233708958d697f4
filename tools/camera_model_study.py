"""Camera-model choice on reconstructed (inexact) 3D: the study behind ``camera_model="auto"``.

    .venv/bin/python tools/eval_static.py --category walking --tests-from MODEL \\
        --sequences 10,13,16,19,22,25,28 --save out/runs
    .venv/bin/python tools/camera_model_study.py out/runs --paths 6 [--json out/study.json]

For every saved run (``tools/eval_static.py --save``: the simulated joints and the mocap truth
of one held-out sequence) and each of ``--paths`` random moving camera paths (the harness's
generator, 3-10 m): the TRUE motion is projected once by weak perspective (the harness's
input) and once by full perspective along the same path (the nominal focal), and the camera is
recovered from the SIMULATED joints by weak perspective, perspective with an estimated focal,
perspective at the nominal focal, and ``auto``.  Prints the mean camera position and viewing
angle errors per projection and model (docs/evaluation.md, sixth session).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core import camera as cm  # noqa: E402
from core import evaluation_pipeline as ep  # noqa: E402
from core.nrsfm.synthetic import project  # noqa: E402
from core.result import CameraPath  # noqa: E402
from core.types import Tracks2D  # noqa: E402

MODELS = ("weak_perspective", "perspective", "fixed_focal", "auto")


def _perspective_tracks(truth, joints, path, fps, f):
    F = len(truth)
    cam = CameraPath(position=path.positions, rotation=path.rotations, model="perspective",
                     scale=path.scales, focal_px=np.full(F, f), image_size=ep.IMAGE_SIZE,
                     residual_px=np.zeros(F))
    xy = cm.project_points(cam, truth)
    vis = np.ones(xy.shape[:2], bool)
    return Tracks2D(xy=xy, visible=vis, confidence=vis.astype(float), fps=fps,
                    image_size=ep.IMAGE_SIZE, joints=joints, source="perspective")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", type=Path, help="folder of eval_static --save files")
    ap.add_argument("--paths", type=int, default=6, help="moving camera paths per run")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    f_nom = cm.nominal_focal_px(ep.IMAGE_SIZE)
    rows = []
    for fn in sorted(args.runs.glob("*.npz")):
        z = np.load(fn)
        sim, truth, fps = z["positions"], z["truth"], float(z["fps"])
        joints = tuple(str(j) for j in z["joints"])
        R, t = ep.rigid_transform(sim, truth)
        for j in range(args.paths):
            path = ep._camera(truth.mean(axis=1), np.random.default_rng([77, int(z["index"]), j]),
                              moving=True)
            weak_tracks, _ = project(truth, joints, path, fps=fps, image_size=ep.IMAGE_SIZE)
            for kind, tracks in (("weak", weak_tracks),
                                 ("perspective", _perspective_tracks(truth, joints, path, fps,
                                                                     f_nom))):
                row = {"run": fn.name, "label": str(z["label"]), "path": j, "projection": kind}
                for m in MODELS:
                    kw = ({"model": "perspective", "focal_px": f_nom} if m == "fixed_focal"
                          else {"model": m})
                    cam = cm.recover_camera_path(sim, tracks, joints=joints, **kw)
                    e = cm.camera_path_errors(cam, path, transform=(R, t))
                    row[m] = {"position_m": e["position_m"], "angle_deg": e["angle_deg"],
                              "model": cam.model,
                              "focal_px": float(np.nanmedian(cam.focal_px))
                              if cam.model == "perspective" else None}
                rows.append(row)
            print(f"{fn.name} path {j}: " + " | ".join(
                f"{r['projection']}: " + ", ".join(f"{m} {r[m]['position_m']:.2f} m"
                                                    for m in MODELS) for r in rows[-2:]),
                  flush=True)
    summary = {}
    for kind in ("weak", "perspective"):
        rr = [r for r in rows if r["projection"] == kind]
        summary[kind] = {m: {"position_m": float(np.mean([r[m]["position_m"] for r in rr])),
                             "angle_deg": float(np.mean([r[m]["angle_deg"] for r in rr])),
                             "perspective_chosen": sum(r[m]["model"] == "perspective"
                                                       for r in rr), "n": len(rr)}
                         for m in MODELS}
        for m, v in summary[kind].items():
            print(f"{kind} tracks, {m:16s}: {v['position_m']:.3f} m {v['angle_deg']:.2f} deg "
                  f"(perspective {v['perspective_chosen']}/{v['n']})")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "summary": summary}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
