"""Leave-one-sequence-out sanity check on the real CMU clips of sample_data (Sec. 6.2 protocol).

A subset (CI time): held-out clips projected by random static weak-perspective cameras,
reconstructed with a model trained on the *other* clips, errors after one rigid alignment per
sequence.  The full evaluation is ``python -m core.evaluation`` (see core/evaluation.py).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from core.metrics import sequence_errors
from core.nrsfm.model import fit_motion_model
from core.nrsfm.solver import reconstruct
from core.nrsfm.synthetic import project, random_camera_path
from core.types import Motion3D

ROOT = Path(__file__).resolve().parents[2]
MOCAP = ROOT / "sample_data" / "mocap"


def loo(category, held_out, k, b, ridge, seed=0):
    files = sorted((MOCAP / category).glob("*.npz"))
    names = [p.stem for p in files]
    motions = [Motion3D.load_npz(p) for p in files]
    errs = []
    for name in held_out:
        i = names.index(name)
        model = fit_motion_model(motions[:i] + motions[i + 1:], category, n_components=k,
                                 n_bases=b, ridge=ridge)
        test = motions[i]
        pos = test.positions[:, [test.joints.index(j) for j in model.joints]]
        rng = np.random.default_rng([seed, i])
        tracks, truth = project(pos, model.joints, random_camera_path(pos.mean(axis=1), rng),
                                fps=test.fps)
        rec = reconstruct(tracks, model)
        errs.append(sequence_errors(rec.poses, truth))
    return {k_: float(np.mean([e[k_] for e in errs])) for k_ in errs[0]}


def test_walking_leave_one_out():
    e = loo("walking", ["02_01", "07_03", "08_02", "08_09"], k=12, b=16, ridge=1e-3)
    # targets of issue 3 (NRSfM stage): paper metric <= 0.15 m, MPJPE <= 0.06 m
    assert e["paper"] <= 0.15, e
    assert e["mpjpe"] <= 0.06, e
    assert e["pa_mpjpe"] <= e["mpjpe"] + 1e-12  # per-frame Procrustes can only lower it


def test_lifting_leave_one_out():
    e = loo("lifting", ["115_02", "115_06"], k=12, b=16, ridge=1e-3)
    # target of issue 3 for lifting: paper metric <= 0.18 m (4 training clips per fold)
    assert e["paper"] <= 0.18, e
