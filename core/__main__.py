"""Command line of MonoKinetics for people without Blender.

Train a category's joint model from 3D mocap (BVH / C3D / TRC / OpenSim / MonoKinetics npz)::

    python -m core train --category walking --clips sample_data/mocap/walking/*.npz \\
        --out sample_data/models/walking [--quick] [--seed 0] [--cache DIR]
    python -m core train --category jumping --physics walking --clips my/*.bvh --out models/jump

Run the whole pipeline on 2D tracks (CSV / OpenPose / COCO / DeepLabCut / npz)::

    python -m core run sample_data/tracks/pose2sim_balancing_cam01.csv --model walking \\
        --height 1.75 --mass 70 --out out/balancing

``run`` writes :func:`core.export.export_all` (CSV, OpenSim .mot / .sto, GRF, npz, summary JSON),
``<stem>_run.json`` (timings per stage, neighbours, warnings) and, when matplotlib is installed,
PNG plots: joint torques, ground reaction forces, the camera path, bone lengths before / after
physics.  Errors print one ``error: ...`` line and exit with status 1.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import List, Optional, Sequence

from .errors import MonoKineticsError

__all__ = ["main", "write_plots"]


def _train(args: argparse.Namespace) -> int:
    from .train import TrainSettings, train_joint_model
    kw = dict(category=args.category, physics_category=args.physics, segment=args.segment,
              seed=args.seed, quick=args.quick, body_mass=args.body_mass, table=args.table,
              synthetic_variants=args.synthetic, synthetic_scale=args.synthetic_scale,
              max_sequences=args.max_sequences, max_fit_seconds=args.max_fit_seconds,
              max_fit_error=args.max_fit_error,
              tracking=args.tracking, effort_weight=args.effort_weight)
    if args.cutoff_hz is not None:
        kw["cutoff_hz"] = None if args.cutoff_hz.lower() == "none" else float(args.cutoff_hz)
    for name in ("n_components", "n_bases", "ridge", "n_starts", "phase_iterations",
                 "grow_iterations", "polish_iterations", "n_neighbors"):
        v = getattr(args, name)
        if v is not None:
            kw[name] = v
    settings = TrainSettings(**kw)
    if args.cache_only and args.cache is None:
        raise SystemExit("--cache-only needs --cache DIR")
    t0 = time.perf_counter()
    last = [-1.0]

    def progress(frac: float, msg: str) -> None:
        if frac - last[0] >= 0.002 or frac >= 1.0 or "done" in msg or "Theta" in msg:
            print(f"[{time.perf_counter() - t0:8.1f} s] {100 * frac:5.1f} %  {msg}", flush=True)
            last[0] = frac

    jm = train_joint_model([Path(p) for p in args.clips], settings,
                           nrsfm_template=args.nrsfm, cache_dir=args.cache, progress=progress,
                           cache_only=args.cache_only)
    out = jm.save(args.out)
    tr = jm.training
    print(json.dumps({
        "model": str(out), "category": jm.category, "physics_category": jm.physics_category,
        "sequences": jm.n_sequences, "real": tr.get("n_real"),
        "synthetic": tr.get("n_synthetic"), "k": jm.n_components, "b": jm.n_bases,
        "phases": jm.n_phases, "skipped_clips": tr.get("skipped_clips"),
        "excluded_sequences": [{k: v for k, v in e.items() if k != "fit"}
                               for e in tr.get("excluded", [])],
        "fit_time_per_sequence_s": tr.get("fit_time_per_sequence_s"),
        "total_time_s": round(time.perf_counter() - t0, 2)}, indent=1))
    print(f"total training time: {time.perf_counter() - t0:.1f} s")
    return 0


def _run(args: argparse.Namespace) -> int:
    from .export import export_all
    from .io import read_tracks
    from .pipeline import parse_knn_rows, run
    tracks = read_tracks(args.tracks)
    if args.fps is not None:
        tracks = replace(tracks, fps=float(args.fps))
    timings: dict = {}
    info: dict = {}
    t0 = time.perf_counter()

    def progress(frac: float, msg: str) -> None:
        if not args.quiet:
            print(f"[{time.perf_counter() - t0:6.1f} s] {100 * frac:5.1f} %  {msg}",
                  flush=True)

    extra = {} if args.refine is None else {"refine": args.refine}
    if args.refine_mode is not None:
        from .pipeline import REFINE_MODE_CHOICES
        extra["refine_modes"] = REFINE_MODE_CHOICES[args.refine_mode]
    if args.integrator is not None:
        extra["integrator"] = args.integrator
    if args.lookahead is not None:
        extra["lookahead"] = args.lookahead
    extra["knn_rows"] = parse_knn_rows(args.knn_rows)
    result = run(tracks, args.model, progress=progress, body_height=args.height,
                 body_mass=args.mass, n_neighbors=args.neighbors, camera_model=args.camera,
                 camera_focal_px=args.focal_px,
                 theta_choice=args.theta_choice, timings=timings, info=info, **extra)
    out = Path(args.out)
    stem = args.stem or Path(args.tracks).stem
    paths = {k: str(v) for k, v in export_all(result, out, stem=stem).items()}
    plots: List[str] = []
    if not args.no_plots:
        plots = write_plots(result, out, stem)
    run_info = {"tracks": str(args.tracks), "model": str(args.model),
                "timings_s": timings, "warnings": list(result.warnings),
                "knn_distance": result.knn_distance, **info, "files": paths, "plots": plots}
    (out / f"{stem}_run.json").write_text(json.dumps(run_info, indent=1, default=str),
                                          encoding="utf-8")
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(json.dumps({"out": str(out), "frames": result.n_frames,
                      "knn_distance": round(result.knn_distance, 3),
                      "e_lv_N2m2": result.e_lv, "timings_s": {k: round(v, 3)
                                                              for k, v in timings.items()},
                      "plots": plots}, indent=1))
    return 0


def write_plots(result, out_dir, stem: str) -> List[str]:
    """PNG plots of a Result (torques, GRF, camera path, bone lengths); [] without matplotlib."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    import numpy as np
    from . import skeleton as sk
    from .result import FEET
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = result.time
    files: List[str] = []

    def save(fig, name):
        p = out / f"{stem}_{name}.png"
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(str(p))

    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    groups = [("hip flexion", ["l_thigh.flexion", "r_thigh.flexion"]),
              ("knee flexion", ["l_shank.flexion", "r_shank.flexion"]),
              ("ankle flexion", ["l_foot.flexion", "r_foot.flexion"]),
              ("lumbar flexion", ["trunk.flexion"])]
    for ax, (title, dofs) in zip(axes.ravel(), groups):
        for d in dofs:
            ax.plot(t, result.torques[:, sk.DOF_NAMES.index(d)] / result.body_mass, label=d)
        ax.set_title(title)
        ax.set_ylabel("N m / kg")
        ax.legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    save(fig, "torques")

    fig, ax = plt.subplots(figsize=(8, 4))
    bw = result.body_mass * 9.80665
    for i, foot in enumerate(FEET):
        ax.plot(t, result.foot_forces[:, i, 2] / bw, label=foot)
    ax.plot(t, result.foot_forces[:, :, 2].sum(axis=1) / bw, "k--", label="total")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("vertical GRF (body weights)")
    ax.legend()
    save(fig, "grf")

    if result.camera is not None:
        fig, ax = plt.subplots(figsize=(6, 6))
        c = result.camera.position
        pel = result.positions[:, sk.JOINT_INDEX["pelvis"]]
        ax.plot(c[:, 0], c[:, 1], "b-", label="camera")
        ax.plot(c[0, 0], c[0, 1], "bo")
        ax.plot(pel[:, 0], pel[:, 1], "r-", label="pelvis")
        fwd = result.camera.rotation[:, 2]
        step = max(1, len(c) // 10)
        ax.quiver(c[::step, 0], c[::step, 1], fwd[::step, 0], fwd[::step, 1], color="b",
                  scale=15)
        ax.set_aspect("equal", "datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"camera path ({result.camera.model}), top view")
        ax.legend()
        save(fig, "camera")

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    pairs = np.array(sk.bone_index_pairs(result.joints))
    final = np.linalg.norm(result.positions[:, pairs[:, 1]] - result.positions[:, pairs[:, 0]],
                           axis=-1)
    for ax, data, title in ((axes[0], result.bone_lengths_nrsfm, "NRSfM (before physics)"),
                            (axes[1], final, "simulation (after physics)")):
        ax.plot(t, data, lw=0.8)
        ax.set_title(f"bone lengths, {title}")
        ax.set_xlabel("time (s)")
    axes[0].set_ylabel("m")
    save(fig, "bone_lengths")
    return files


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m core", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)

    tr = sub.add_parser("train", help="train a category's joint model from 3D mocap")
    tr.add_argument("--category", required=True)
    tr.add_argument("--clips", required=True, nargs="+", help="3D motion files")
    tr.add_argument("--out", required=True, type=Path, help="model folder to write")
    tr.add_argument("--physics", choices=("walking", "lifting"),
                    help="Eq. 10 weights and phases of a category of your own")
    tr.add_argument("--segment", choices=("auto", "none"), default="auto",
                    help="auto: gait cycles / lifts; none: every clip is one sequence")
    tr.add_argument("--quick", action="store_true", help="cap the SQP iterations (CI)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--tracking", choices=("joints", "state"), default="joints",
                    help="Eq. 10 state distance (joint-position metric or identity)")
    tr.add_argument("--effort-weight", choices=("per-kg", "paper"), default="per-kg",
                    help="Eq. 10 effort weight on torques in N m/kg (default) or N m")
    tr.add_argument("--nrsfm", type=Path, help="NRSfM model whose hyper-parameters to use")
    tr.add_argument("--k", dest="n_components", type=int, help="base poses")
    tr.add_argument("--b", dest="n_bases", type=int, help="DCT bases")
    tr.add_argument("--ridge", type=float)
    tr.add_argument("--body-mass", type=float, default=75.0, help="kg, for every fit")
    tr.add_argument("--table", default="de_leva_male", help="anthropometric table")
    tr.add_argument("--n-starts", type=int)
    tr.add_argument("--phase-iterations", type=int)
    tr.add_argument("--grow-iterations", type=int)
    tr.add_argument("--polish-iterations", type=int)
    tr.add_argument("--cutoff-hz", help="low-pass cut-off of the fit target, Hz, or 'none'")
    tr.add_argument("--neighbors", dest="n_neighbors", type=int, help="k of the k-NN")
    tr.add_argument("--synthetic", type=int, default=0,
                    help="synthetic variants per real sequence (labelled synthetic)")
    tr.add_argument("--synthetic-scale", type=float, default=0.05,
                    help="std of the rest-angle perturbation of the variants, rad")
    tr.add_argument("--max-sequences", type=int, help="use only the first N sequences")
    tr.add_argument("--max-fit-seconds", type=float,
                    help="stop a sequence's fit after this wall time and leave it out")
    tr.add_argument("--max-fit-error", type=float,
                    help="leave out sequences whose fitted Theta tracks its mocap worse than "
                         "this mean joint error (m)")
    tr.add_argument("--cache", type=Path, help="per-sequence fit cache folder (resumable)")
    tr.add_argument("--cache-only", action="store_true",
                    help="never fit: assemble from --cache, sequences without a cached fit are "
                         "left out (an interrupted or split training)")

    rn = sub.add_parser("run", help="2D tracks -> 3D motion, torques, GRF, camera path")
    rn.add_argument("tracks", help="2D track file (CSV / JSON folder / npz)")
    rn.add_argument("--model", default="walking",
                    help="bundled model name (walking, lifting) or a model folder")
    rn.add_argument("--height", type=float, help="body height, m")
    rn.add_argument("--mass", type=float, default=75.0, help="body mass, kg")
    rn.add_argument("--fps", type=float, help="override the tracks' frame rate")
    rn.add_argument("--out", required=True, help="output folder")
    rn.add_argument("--stem", help="output file stem (default: the tracks file's)")
    rn.add_argument("--camera", default="auto",
                    choices=("auto", "weak_perspective", "perspective"))
    rn.add_argument("--focal-px", type=float, metavar="F",
                    help="the camera's focal length in pixels, when known (kept fixed; default: "
                         "a nominal 60 degree field of view)")
    rn.add_argument("--neighbors", type=int, help="k of the k-NN (default: the model's)")
    rn.add_argument("--refine", type=int, metavar="N",
                    help="rounds of rest-angle refinement per phase against the clip's NRSfM "
                         "(theta-choice phase; 0: off; default: "
                         "core.pipeline.REFINE)")
    rn.add_argument("--refine-mode", choices=("auto", "offset", "gauss-newton", "both"),
                    help="the refinement tried next to the unrefined run: offset (mean "
                         "joint-angle offset), gauss-newton (Jacobian of the joints over the "
                         "rest angles), both (the run closest in 2D is kept) or auto "
                         "(default: both, offset only for noisy tracks)")
    rn.add_argument("--integrator", choices=("rosw", "dp5"),
                    help="integrator of the simulation: rosw (default: Rosenbrock-W, damping "
                         "implicit, about 2x faster) or dp5 (Dormand-Prince 5, the paper's)")
    rn.add_argument("--lookahead", type=float, metavar="FRACTION",
                    help="how far each phase's candidates are simulated on into the next phase "
                         "and judged there too, 0 to 1 (default 1: the whole next phase; 0: "
                         "the paper-like greedy choice, about a third faster, less accurate)")
    rn.add_argument("--knn-rows", default="auto", metavar="auto|all|N",
                    help="rows of D (slowest DCT components) in the k-NN: auto (default: all, or "
                         "the first only when the tracks are noisy), all, or a number")
    rn.add_argument("--theta-choice", choices=("phase", "best", "first"), default="phase",
                    help="phase (default): per motion phase, the k-NN regression's or a neighbour's springs, "
                         "whichever keeps the motion closest to the clip's NRSfM; best: one whole "
                         "Theta chosen that way; first: the paper's regression only")
    rn.add_argument("--no-plots", action="store_true")
    rn.add_argument("--quiet", action="store_true", help="no progress lines")
    args = ap.parse_args(argv)
    try:
        return _train(args) if args.command == "train" else _run(args)
    except MonoKineticsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
