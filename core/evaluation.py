"""Evaluation harness of the monocular reconstruction (issue 3, item 5; DESIGN.md "How results
are judged").

Protocol: leave-one-sequence-out over a category's 3D sequences (the paper's): for every held-out
sequence a motion model is trained on the *other* sequences, the held-out one is projected by
random weak-perspective cameras (static, and moving along random paths up to 10 m from the
subject, Sec. 6.2.4) and reconstructed; the reconstruction is compared with the truth in the
camera frame.  Metrics (:mod:`core.metrics`): the paper's 3D error (mean over frames of
``||S_i - S^_i||_F``) and MPJPE after one rigid alignment per sequence, PA-MPJPE (per-frame
Procrustes), the per-bone length standard deviation; the noise sweep (Gaussian 2D noise in % of
the projected body height, 0-30 %, Fig. 7 left) and the occlusion sweep (0-50 % of the points
hidden at random, Fig. 7 right), each as mean and std over sequences and seeds.

Command line (writes ``<out>/<name>.json`` and, with matplotlib, ``<name>_noise.png`` and
``<name>_occlusion.png``)::

    python -m core.evaluation --category walking --data sample_data/mocap/walking \\
        --model sample_data/models/nrsfm_walking.npz --name walking --out eval
    python -m core.evaluation ... --quick        # 3 sequences, 1 seed, 3 levels (CI)

``--model`` only supplies the hyper-parameters (k, b, ridge, frame conventions); the models are
re-trained per fold so that the test sequence is never in the training set.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .errors import CancelledError, InvalidValueError, MonoKineticsError
from .metrics import bone_length_std, sequence_errors
from .nrsfm.model import MotionModel, fit_motion_model
from .nrsfm.solver import reconstruct
from .nrsfm.synthetic import project, random_camera_path
from .types import Motion3D

__all__ = ["EvalSettings", "run_evaluation", "robustness_summary", "main"]

NOISE_LEVELS = (0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.30)
OCCLUSION_LEVELS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)


@dataclass
class EvalSettings:
    """What :func:`run_evaluation` does.

    Attributes
    ----------
    n_components, n_bases, ridge, ridge_noise : the model's hyper-parameters (defaults: the
        validated walking model's).
    heading, normalise_size : the model frame (see :mod:`core.nrsfm.model`).
    seeds : seeds of cameras, noise and occlusions (one camera per sequence and seed).
    noise_levels : Gaussian 2D noise std as fractions of the projected body height.
    occlusion_levels : fractions of points hidden at random.
    max_sequences : evaluate only the first ones (all are still used for training).
    solver : extra keyword arguments of :func:`core.nrsfm.reconstruct`.
    """

    n_components: int = 16
    n_bases: int = 24
    ridge: float = 3e-4
    ridge_noise: float = 0.2
    heading: str = "frame"
    normalise_size: bool = True
    seeds: Tuple[int, ...] = (0, 1, 2)
    noise_levels: Tuple[float, ...] = NOISE_LEVELS
    occlusion_levels: Tuple[float, ...] = OCCLUSION_LEVELS
    max_sequences: Optional[int] = None
    solver: Dict[str, object] = field(default_factory=dict)

    @classmethod
    def from_model(cls, model: MotionModel, **changes) -> "EvalSettings":
        """The hyper-parameters of a trained model."""
        base = dict(n_components=model.n_components, n_bases=model.n_bases, ridge=model.ridge,
                    ridge_noise=model.ridge_noise, heading=model.heading,
                    normalise_size=model.size_normalised)
        base.update(changes)
        return cls(**base)


def _stats(values: Sequence[float]) -> Dict[str, float]:
    v = np.asarray(values, dtype=float)
    return dict(mean=float(v.mean()), std=float(v.std()), n=int(v.size))


def _one(tracks, truth, model, solver: dict) -> Dict[str, float]:
    t0 = time.perf_counter()
    rec = reconstruct(tracks, model, **solver)
    sec = time.perf_counter() - t0
    err = sequence_errors(rec.poses, truth)
    err["bone_length_std"] = bone_length_std(rec.poses, rec.joints)["mean"]
    err["residual_px"] = rec.residual_px
    err["seconds"] = sec
    return err


def run_evaluation(
    motions: Sequence[Motion3D],
    category: str,
    settings: Optional[EvalSettings] = None,
    *,
    progress: Optional[Callable[[float, str], None]] = None,
    should_cancel: Optional[Callable[[], bool]] = None,
) -> Dict[str, object]:
    """Leave-one-sequence-out evaluation of the reconstruction (see the module doc).

    Returns
    -------
    dict
        JSON-serialisable: ``static`` and ``moving`` (metric -> mean/std/n and per-sequence paper
        error), ``noise`` and ``occlusion`` (one row per level: metric means and stds),
        ``robustness`` (:func:`robustness_summary`), ``settings``, ``sequences``, ``machine``.
    """
    st = settings or EvalSettings()
    motions = list(motions)
    if len(motions) < 2:
        raise InvalidValueError("leave-one-sequence-out needs at least 2 sequences")
    n_eval = len(motions) if st.max_sequences is None else min(st.max_sequences, len(motions))
    keys = ("paper", "mpjpe", "pa_mpjpe", "bone_length_std", "residual_px", "seconds")
    cams: Dict[str, Dict[str, List[float]]] = {m: {k: [] for k in keys} for m in
                                               ("static", "moving")}
    per_seq: Dict[str, List[float]] = {"static": [], "moving": []}
    sweeps = {"noise": {lv: {k: [] for k in keys} for lv in st.noise_levels},
              "occlusion": {lv: {k: [] for k in keys} for lv in st.occlusion_levels}}
    per_task = 2 + len(st.noise_levels) + len(st.occlusion_levels)
    total = n_eval * len(st.seeds) * per_task
    done = 0
    frames = []

    def tick(msg: str) -> None:
        nonlocal done
        done += 1
        if should_cancel is not None and should_cancel():
            raise CancelledError("evaluation cancelled")
        if progress is not None:
            progress(done / total, msg)

    for i in range(n_eval):
        test = motions[i]
        model = fit_motion_model([m for j, m in enumerate(motions) if j != i], category,
                                 n_components=st.n_components, n_bases=st.n_bases,
                                 ridge=st.ridge, ridge_noise=st.ridge_noise,
                                 heading=st.heading,
                                 normalise_size=st.normalise_size)
        missing = [j for j in model.joints if j not in test.joints]
        if missing:
            raise InvalidValueError("held-out sequence lacks a model joint",
                                    path=test.source or None, joint=missing[0])
        pos = test.positions[:, [test.joints.index(j) for j in model.joints]]
        centres = np.nanmean(pos, axis=1)
        height = float(np.nanmax(pos[..., 2]) - np.nanmin(pos[..., 2]))
        frames.append(len(pos))
        name = test.source or f"sequence {i}"
        for seed in st.seeds:
            for moving in (False, True):
                rng = np.random.default_rng([seed, i, int(moving)])
                path = random_camera_path(centres, rng, moving=moving)
                tracks, truth = project(pos, model.joints, path, fps=test.fps, source=name)
                err = _one(tracks, truth, model, st.solver)
                label = "moving" if moving else "static"
                for k in keys:
                    cams[label][k].append(err[k])
                per_seq[label].append(err["paper"])
                tick(f"{name}: {label} camera, seed {seed}")
            rng = np.random.default_rng([seed, i, 7])
            path = random_camera_path(centres, rng)
            px_per_m = float(np.mean(path.scales))
            for kind, levels in (("noise", st.noise_levels), ("occlusion", st.occlusion_levels)):
                for lv in levels:
                    r = np.random.default_rng([seed, i, 11, int(round(lv * 1000)),
                                               int(kind == "noise")])
                    kw = (dict(noise_px=lv * height * px_per_m) if kind == "noise"
                          else dict(occlusion=lv))
                    tracks, truth = project(pos, model.joints, path, fps=test.fps, rng=r,
                                            source=name, **kw)
                    err = _one(tracks, truth, model, st.solver)
                    for k in keys:
                        sweeps[kind][lv][k].append(err[k])
                    tick(f"{name}: {kind} {100 * lv:.0f} %, seed {seed}")
    out: Dict[str, object] = dict(
        category=category,
        protocol=("leave-one-sequence-out; random weak-perspective cameras (static; moving on "
                  "random paths 3-10 m from the subject); errors after one rigid alignment per "
                  "sequence (pa_mpjpe: per-frame Procrustes); metres"),
        settings=asdict(st),
        sequences=[m.source for m in motions[:n_eval]],
        n_training_sequences=len(motions) - 1,
        frames_mean=float(np.mean(frames)),
    )
    for label in ("static", "moving"):
        out[label] = {k: _stats(v) for k, v in cams[label].items()}
        out[label]["per_sequence_paper"] = per_seq[label]
    for kind in ("noise", "occlusion"):
        rows = []
        for lv, vals in sweeps[kind].items():
            row = {"level": float(lv)}
            for k, v in vals.items():
                s = _stats(v)
                row[f"{k}_mean"], row[f"{k}_std"] = s["mean"], s["std"]
            rows.append(row)
        out[kind] = rows
    out["robustness"] = robustness_summary(out)
    out["machine"] = dict(platform=platform.platform(), processor=platform.processor(),
                          python=platform.python_version(), numpy=np.__version__,
                          load_average=os.getloadavg()[0] if hasattr(os, "getloadavg") else None)
    return out


def robustness_summary(result: Dict[str, object], *, tolerance: float = 0.2
                       ) -> Dict[str, object]:
    """The issue's robustness criteria from the sweeps of :func:`run_evaluation`.

    A level is *stable* when its mean paper error is within ``tolerance`` (20 %) of the
    level-0 error.  Returns the ratio at 20 % noise, whether it passes, and the largest noise and
    occlusion levels up to which every level is stable.
    """
    def stable_up_to(rows) -> Optional[float]:
        rows = sorted(rows, key=lambda r: r["level"])
        if not rows:
            return None
        base = rows[0]["paper_mean"]
        last = rows[0]["level"]
        for r in rows[1:]:
            if r["paper_mean"] > (1 + tolerance) * base:
                break
            last = r["level"]
        return float(last)

    noise = result.get("noise", [])
    occ = result.get("occlusion", [])
    out: Dict[str, object] = dict(tolerance=tolerance, noise_stable_up_to=stable_up_to(noise),
                                  occlusion_stable_up_to=stable_up_to(occ))
    base = [r for r in noise if r["level"] == 0.0]
    at20 = [r for r in noise if abs(r["level"] - 0.2) < 1e-9]
    if base and at20:
        ratio = at20[0]["paper_mean"] / base[0]["paper_mean"]
        out["noise_20pct_ratio"] = float(ratio)
        out["noise_20pct_ok"] = bool(ratio <= 1 + tolerance)
    return out


def _plots(result: Dict[str, object], out_dir: Path, name: str) -> List[str]:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # matplotlib is optional
        return []
    written = []
    for kind, xlabel in (("noise", "2D noise (% of body height)"),
                         ("occlusion", "occluded points (%)")):
        rows = result[kind]
        if not rows:
            continue
        x = 100 * np.array([r["level"] for r in rows])
        m = np.array([r["paper_mean"] for r in rows])
        s = np.array([r["paper_std"] for r in rows])
        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.plot(x, m, "o-", color="tab:blue", label="mean")
        ax.fill_between(x, m - s, m + s, color="tab:green", alpha=0.3, label="std")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("3D error ||S - S^||_F (m)")
        ax.set_title(f"{result['category']}: {kind}")
        ax.set_ylim(bottom=0)
        ax.legend()
        fig.tight_layout()
        path = out_dir / f"{name}_{kind}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(str(path))
    return written


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m core.evaluation`` (see the module doc)."""
    ap = argparse.ArgumentParser(prog="python -m core.evaluation", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--category", required=True)
    ap.add_argument("--data", required=True, type=Path, help="folder of 3D motion files")
    ap.add_argument("--model", type=Path, help="take k, b, ridge from this model file")
    ap.add_argument("--k", type=int)
    ap.add_argument("--b", type=int)
    ap.add_argument("--ridge", type=float)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--max-sequences", type=int)
    ap.add_argument("--quick", action="store_true",
                    help="3 sequences, seed 0, noise 0/10/20 %%, occlusion 0/20/40 %%")
    ap.add_argument("--name")
    ap.add_argument("--out", type=Path, default=Path("eval"))
    args = ap.parse_args(argv)
    try:
        from .nrsfm.train import load_sequences
        motions = load_sequences(args.data)
        if args.model is not None:
            settings = EvalSettings.from_model(MotionModel.load(args.model,
                                                                category=args.category))
        else:
            settings = EvalSettings()
        if args.k:
            settings.n_components = args.k
        if args.b:
            settings.n_bases = args.b
        if args.ridge is not None:
            settings.ridge = args.ridge
        settings.seeds = tuple(int(s) for s in args.seeds.split(",") if s.strip())
        settings.max_sequences = args.max_sequences
        if args.quick:
            settings.max_sequences = min(3, args.max_sequences or 3)
            settings.seeds = settings.seeds[:1]
            settings.noise_levels = (0.0, 0.1, 0.2)
            settings.occlusion_levels = (0.0, 0.2, 0.4)
        t0 = time.perf_counter()
        result = run_evaluation(motions, args.category, settings)
        result["wall_seconds"] = time.perf_counter() - t0
    except MonoKineticsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    name = args.name or args.category
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{name}.json"
    result["plots"] = _plots(result, args.out, name)
    path.write_text(json.dumps(result, indent=1))
    s, r = result["static"], result["robustness"]
    print(f"{name}: paper {s['paper']['mean']:.3f} +- {s['paper']['std']:.3f} m, MPJPE "
          f"{s['mpjpe']['mean']:.3f} m (static); moving: paper "
          f"{result['moving']['paper']['mean']:.3f} m; noise stable up to "
          f"{100 * (r['noise_stable_up_to'] or 0):.0f} %, occlusion stable up to "
          f"{100 * (r['occlusion_stable_up_to'] or 0):.0f} %  -> {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
