"""Metrics on hand-made cases with known answers, and the evaluation harness on a small subset."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from core.errors import InvalidValueError, ShapeError
from core.evaluation import EvalSettings, main, robustness_summary, run_evaluation
from core.metrics import (bone_length_std, mpjpe, paper_error, procrustes_align_frames,
                          rigid_align, sequence_errors)
from core.types import Motion3D

ROOT = Path(__file__).resolve().parents[2]
WALKING = ROOT / "sample_data" / "mocap" / "walking"


def random_poses(seed=0, f=20, j=7):
    return np.random.default_rng(seed).normal(size=(f, j, 3))


def rot_z(a):
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def test_constant_offset_known_values():
    gt = random_poses()
    pred = gt + np.array([0.03, 0.0, 0.04])  # every joint 5 cm off
    j = gt.shape[1]
    np.testing.assert_allclose(mpjpe(pred, gt), 0.05, rtol=1e-12)
    # Frobenius over the J joints of a frame: sqrt(J) * 5 cm
    np.testing.assert_allclose(paper_error(pred, gt), 0.05 * np.sqrt(j), rtol=1e-12)
    # one rigid alignment removes a translation exactly
    e = sequence_errors(pred, gt)
    assert e["paper"] < 1e-12 and e["mpjpe"] < 1e-12
    np.testing.assert_allclose(e["mpjpe_raw"], 0.05, rtol=1e-12)


def test_rigid_alignment_removes_rotation_but_not_scale_or_reflection():
    gt = random_poses(1)
    turned = gt @ rot_z(0.7).T + 1.5
    np.testing.assert_allclose(rigid_align(turned, gt), gt, atol=1e-12)
    scaled = 1.1 * gt
    assert mpjpe(rigid_align(scaled, gt), gt) > 1e-3  # no scaling in the rigid alignment
    np.testing.assert_allclose(procrustes_align_frames(scaled @ rot_z(0.3).T, gt), gt,
                               atol=1e-12)  # per-frame Procrustes removes the scale
    mirrored = gt * np.array([1.0, 1.0, -1.0])
    assert mpjpe(rigid_align(mirrored, gt), gt) > 0.1  # a reflection is never used


def test_per_frame_alignment_differs_from_one_per_sequence():
    gt = random_poses(2)
    pred = np.stack([p @ rot_z(0.1 * i).T for i, p in enumerate(gt)])
    assert sequence_errors(pred, gt)["mpjpe"] > 0.05
    assert sequence_errors(pred, gt)["pa_mpjpe"] < 1e-12


def test_nan_frames_are_left_out_and_shapes_checked():
    gt = random_poses(3)
    pred = gt + 0.01
    gt2 = gt.copy()
    gt2[4] = np.nan
    np.testing.assert_allclose(mpjpe(pred, gt2), 0.01 * np.sqrt(3), rtol=1e-12)
    with pytest.raises(ShapeError):
        mpjpe(pred[:, :3], gt)
    with pytest.raises(InvalidValueError):
        mpjpe(np.full_like(gt, np.nan), gt)


def test_bone_length_std():
    joints = ("pelvis", "lumbar", "thorax")
    f = 30
    t = np.linspace(0, 1, f)
    rigid = np.zeros((f, 3, 3))
    rigid[:, 1, 2] = 0.1
    rigid[:, 2, 2] = 0.3
    rigid = np.stack([p @ rot_z(a).T for p, a in zip(rigid, t)])
    out = bone_length_std(rigid, joints)
    assert out["mean"] < 1e-12  # rotating rigidly: constant bone lengths
    stretch = rigid.copy()
    stretch[:, 2, 2] += 0.02 * np.sin(2 * np.pi * t)
    np.testing.assert_allclose(bone_length_std(stretch, joints)["lumbar-thorax"],
                               np.std(0.2 + 0.02 * np.sin(2 * np.pi * t)), rtol=1e-9)


def test_robustness_summary_on_a_made_up_curve():
    result = {"noise": [{"level": 0.0, "paper_mean": 0.10}, {"level": 0.1, "paper_mean": 0.11},
                        {"level": 0.2, "paper_mean": 0.119}, {"level": 0.3, "paper_mean": 0.2}],
              "occlusion": [{"level": 0.0, "paper_mean": 0.10},
                            {"level": 0.2, "paper_mean": 0.13},
                            {"level": 0.4, "paper_mean": 0.11}]}
    r = robustness_summary(result)
    assert r["noise_stable_up_to"] == 0.2 and r["noise_20pct_ok"]
    np.testing.assert_allclose(r["noise_20pct_ratio"], 1.19)
    assert r["occlusion_stable_up_to"] == 0.0  # 0.13 > 1.2 * 0.10: unstable from 20 %


def test_harness_runs_on_a_small_subset(tmp_path):
    motions = [Motion3D.load_npz(p) for p in sorted(WALKING.glob("*.npz"))[:4]]
    motions = [m.frames(0, 60) for m in motions]
    st = EvalSettings(n_components=6, n_bases=8, ridge=1e-3, seeds=(0,), max_sequences=2,
                      noise_levels=(0.0, 0.2), occlusion_levels=(0.0, 0.3))
    seen = []
    res = run_evaluation(motions, "walking", st, progress=lambda f, m: seen.append(f))
    assert seen[-1] == 1.0
    json.dumps(res)  # serialisable
    assert res["static"]["paper"]["n"] == 2 and len(res["noise"]) == 2
    # sanity bounds: a 6-base-pose model trained on 3 walks still reconstructs a walk within
    # 0.5 m paper error / 0.1 m MPJPE, and noise makes it worse
    assert res["static"]["paper"]["mean"] < 0.5 and res["static"]["mpjpe"]["mean"] < 0.1
    assert res["noise"][1]["paper_mean"] > res["noise"][0]["paper_mean"]


def test_harness_cli_quick(tmp_path):
    data = tmp_path / "walks"
    data.mkdir()
    for p in sorted(WALKING.glob("*.npz"))[:3]:
        Motion3D.load_npz(p).frames(0, 50).save_npz(data / p.name)
    rc = main(["--category", "walking", "--data", str(data), "--k", "5", "--b", "6",
               "--quick", "--name", "ci", "--out", str(tmp_path / "eval")])
    assert rc == 0
    res = json.loads((tmp_path / "eval" / "ci.json").read_text())
    assert res["settings"]["n_components"] == 5 and len(res["occlusion"]) == 3
    assert rc == 0 and main(["--category", "walking", "--data", str(tmp_path / "none"),
                             "--out", str(tmp_path)]) == 1
