"""Train a category's NRSfM motion model from 3D mocap, with the hyper-parameters validated.

Usage::

    python -m core.nrsfm.train --category walking --data sample_data/mocap/walking \\
        --out sample_data/models/nrsfm_walking.npz --ks 8,12,16,20 --bs 16,24,32 \\
        --ridges 3e-4,1e-3 --noise 0,0.03 --ridge-noise 0.2

Every ``.npz`` / ``.bvh`` / ``.c3d`` / ``.trc`` in ``--data`` is one training sequence (read with
:func:`core.io.read_motion`).  Without ``--k``/``--b``/``--ridge`` the leave-one-sequence-out
:func:`~core.nrsfm.validation.validation_curve` over the grid picks them; the curve and the
representation curve are stored in the model's ``notes`` and printed as JSON.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import List, Optional, Sequence

from ..errors import MonoKineticsError
from .model import fit_motion_model
from .validation import representation_curve, select_hyperparameters, validation_curve

MOTION_SUFFIXES = (".npz", ".bvh", ".c3d", ".trc")


def _floats(text: str) -> List[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def _ints(text: str) -> List[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def load_sequences(folder: Path):
    """Every motion file in ``folder`` (sorted by name) as Motion3D."""
    from ..errors import EmptyInputError, InputFormatError
    from ..io import read_motion
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFormatError("folder not found", path=folder)
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in MOTION_SUFFIXES)
    if not files:
        raise EmptyInputError(f"no motion files ({', '.join(MOTION_SUFFIXES)})", path=folder)
    return [read_motion(p) for p in files]


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m core.nrsfm.train", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--category", required=True)
    ap.add_argument("--data", required=True, type=Path, help="folder of 3D motion files")
    ap.add_argument("--out", required=True, type=Path, help="model file (.npz) to write")
    ap.add_argument("--k", type=int, help="base poses (skip validation of k)")
    ap.add_argument("--b", type=int, help="DCT bases (skip validation of b)")
    ap.add_argument("--ridge", type=float, help="ridge (skip validation of the ridge)")
    ap.add_argument("--ks", default="8,12,16")
    ap.add_argument("--bs", default="16,24,32")
    ap.add_argument("--ridges", default="3e-4,1e-3")
    ap.add_argument("--noise", default="0,0.03",
                    help="2D noise levels of the validation (fractions of body height)")
    ap.add_argument("--ridge-noise", type=float, default=0.2,
                    help="c of the adaptive ridge lambda + c r^2 (0: fixed ridge)")
    ap.add_argument("--cameras", type=int, default=1, help="random cameras per sequence")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        motions = load_sequences(args.data)
        ks = [args.k] if args.k else _ints(args.ks)
        bs = [args.b] if args.b else _ints(args.bs)
        ridges = [args.ridge] if args.ridge is not None else _floats(args.ridges)
        notes = {}
        if len(ks) * len(bs) * len(ridges) > 1:
            curve = validation_curve(motions, args.category, ks=ks, bs=bs, ridges=ridges,
                                     noise=_floats(args.noise), n_cameras=args.cameras,
                                     seed=args.seed, fit_kw=dict(ridge_noise=args.ridge_noise))
            best = select_hyperparameters(curve)
            notes["validation_curve"] = [{k: v for k, v in r.items() if k != "per_sequence"}
                                         for r in curve]
            notes["validation"] = ("leave-one-sequence-out, random static weak-perspective "
                                   f"cameras ({args.cameras} per sequence, seed {args.seed}), "
                                   f"2D noise {args.noise} x body height; metric: paper 3D "
                                   "error after one rigid alignment per sequence, mean over "
                                   "the noise levels")
            k, b, ridge = int(best["k"]), int(best["b"]), float(best["ridge"])
        else:
            k, b, ridge = ks[0], bs[0], ridges[0]
        notes["representation_curve"] = representation_curve(
            motions, args.category, ks=sorted(set(ks + [k])), bs=sorted(set(bs + [b])))
        model = fit_motion_model(motions, args.category, n_components=k, n_bases=b,
                                 ridge=ridge, ridge_noise=args.ridge_noise, notes=notes)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        model.save(args.out)
    except MonoKineticsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(dict(model=str(args.out), k=k, b=b, ridge=ridge, joints=model.joints,
                          n_sequences=len(motions), notes=notes), indent=1))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
