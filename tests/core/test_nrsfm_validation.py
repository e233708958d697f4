"""Choosing k, b and the ridge: the validation curves and the training command."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from core.errors import InvalidValueError
from core.nrsfm.model import MotionModel
from core.nrsfm.train import main as train_main
from core.nrsfm.validation import (representation_curve, select_hyperparameters,
                                   validation_curve)
from core.types import Motion3D

ROOT = Path(__file__).resolve().parents[2]
WALKING = sorted((ROOT / "sample_data" / "mocap" / "walking").glob("*.npz"))


@pytest.fixture(scope="module")
def few():
    return [Motion3D.load_npz(p).frames(0, 60) for p in WALKING[:4]]


def test_representation_curve_improves_with_k_and_b(few):
    rows = {(r["k"], r["b"]): r["paper"] for r in
            representation_curve(few, "walking", ks=(2, 6), bs=(4, 16))}
    # more base poses / more DCT bases can only represent a held-out walk better
    assert rows[(6, 16)] < rows[(2, 16)] and rows[(6, 16)] < rows[(6, 4)]


def test_validation_curve_rows(few):
    rows = validation_curve(few, "walking", ks=(3, 6), bs=(6,), ridges=(1e-3,),
                            noise=(0.0, 0.03), seed=0)
    assert len(rows) == 2
    for r in rows:
        assert set(r["paper_by_noise"]) == {"0", "0.03"}
        assert len(r["per_sequence"]) == len(few) * 2
        np.testing.assert_allclose(r["paper"], np.mean(r["per_sequence"]), rtol=1e-12)
        np.testing.assert_allclose(np.mean(list(r["paper_by_noise"].values())), r["paper"],
                                   rtol=1e-12)  # equal counts per level: mean of the means
        assert r["residual_px"] > 0 and r["seconds"] > 0


def test_select_prefers_the_simplest_near_the_best():
    rows = [dict(k=20, b=24, ridge=1e-3, paper=0.100), dict(k=16, b=24, ridge=1e-3, paper=0.101),
            dict(k=8, b=16, ridge=1e-3, paper=0.150)]
    assert select_hyperparameters(rows)["k"] == 16  # within 2 % of the best, fewer unknowns
    assert select_hyperparameters(rows, tolerance=0.0)["k"] == 20
    with pytest.raises(InvalidValueError):
        select_hyperparameters([])


def test_train_command(tmp_path):
    data = tmp_path / "walks"
    data.mkdir()
    for p in WALKING[:3]:
        Motion3D.load_npz(p).frames(0, 40).save_npz(data / p.name)
    out = tmp_path / "m.npz"
    assert train_main(["--category", "walking", "--data", str(data), "--out", str(out),
                       "--ks", "3,5", "--bs", "6", "--ridges", "1e-3", "--noise", "0"]) == 0
    model = MotionModel.load(out, category="walking")
    assert model.n_components in (3, 5) and model.n_bases == 6
    assert len(model.notes["validation_curve"]) == 2 and model.ridge_noise == 0.2
    json.dumps(model.notes)
    assert train_main(["--category", "walking", "--data", str(tmp_path / "nothing"),
                       "--out", str(out)]) == 1
