"""The numpy solver against the cvxpy formulations of both sub-problems (core.nrsfm.reference)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core.nrsfm.model import fit_motion_model
from core.nrsfm.solver import (_camera_cost, _shapes, build_problem, camera_step, objective,
                               reconstruct, weights_step)
from core.nrsfm.synthetic import project, random_camera_path
from core.types import Motion3D

pytest.importorskip("cvxpy")
from core.nrsfm.reference import (alternate_cvxpy, camera_step_cvxpy,  # noqa: E402
                                  weights_step_cvxpy)

ROOT = Path(__file__).resolve().parents[2]
WALKING = sorted((ROOT / "sample_data" / "mocap" / "walking").glob("*.npz"))


@pytest.fixture(scope="module")
def walks():
    return [Motion3D.load_npz(p) for p in WALKING]


@pytest.fixture(scope="module")
def model(walks):
    return fit_motion_model(walks[1:], "walking", n_components=5, n_bases=8, ridge=1e-3)


def random_problem(model, walks, seed, frames=24, occlusion=0.25, noise_px=3.0):
    """Real held-out walking poses, a random camera, noise and random occlusions."""
    rng = np.random.default_rng(seed)
    test = walks[seed % len(walks)]
    idx = [test.joints.index(j) for j in model.joints]
    pos = test.positions[: 2 * frames : 2, idx]
    tracks, _ = project(pos, model.joints, random_camera_path(pos.mean(axis=1), rng),
                        noise_px=noise_px, occlusion=occlusion, rng=rng)
    prob, *_ = build_problem(tracks, model)
    return prob, rng


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_weight_step_equals_cvxpy(model, walks, seed):
    prob, rng = random_problem(model, walks, seed)
    w_any = rng.normal(0, 0.5, (prob.n_bases, model.n_components))
    rot, s = camera_step(prob, w_any)  # some cameras, not the optimum's
    w_np = weights_step(prob, rot, s)
    w_cx, value = weights_step_cvxpy(prob, model, rot, s)
    o_np = objective(prob, rot, s, w_np)[0]
    o_cx = objective(prob, rot, s, w_cx)[0]
    # the same convex QP (cvxpy keeps the translations as variables, numpy eliminates them):
    # equal optimal values to 1e-6 relative (observed ~1e-15), cvxpy's own value included
    np.testing.assert_allclose(o_np, o_cx, rtol=1e-6)
    np.testing.assert_allclose(value, o_np, rtol=1e-6)
    assert o_np <= o_cx * (1 + 1e-9)
    np.testing.assert_allclose(w_np, w_cx, atol=1e-5 * (1 + np.abs(w_np).max()))


@pytest.mark.parametrize("seed", [3, 4, 6])
def test_camera_step_reaches_the_sdp_bound(model, walks, seed):
    prob, rng = random_problem(model, walks, seed)
    w = rng.normal(0, 0.5, (prob.n_bases, model.n_components))
    rot, s = camera_step(prob, w)  # closed form + Gauss-Newton, cold start
    _, _, bound, tight = camera_step_cvxpy(prob, model, w)
    shp = _shapes(prob, w)
    cost = _camera_cost(prob.w @ shp.transpose(0, 2, 1), shp @ shp.transpose(0, 2, 1),
                        prob.w2, rot, s)
    ok = prob.valid
    assert tight[ok].mean() > 0.6  # the relaxation is tight for most frames (75-96 % here)
    # never below the lower bound (1e-6: the SDP solver's accuracy) ...
    assert np.all(cost[ok] >= bound[ok] * (1 - 1e-6) - 1e-10)
    # ... and equal to it where the bound is certified to be the global optimum
    np.testing.assert_allclose(cost[ok & tight], bound[ok & tight], rtol=1e-6, atol=1e-10)


def test_full_pipeline_objective_comparable(model, walks):
    prob, _ = random_problem(model, walks, 0, frames=20)
    w0 = np.zeros((prob.n_bases, model.n_components))
    ref = alternate_cvxpy(prob, model, w0, n_iter=40, tol=1e-9)
    tracks_rec = reconstruct_from_problem(model, walks, 0, frames=20)
    # the paper's alternation with exact cvxpy sub-problems and the numpy solver end at the same
    # minimum: objectives within 1e-4 relative (the reference converges linearly; 40 iterations)
    np.testing.assert_allclose(tracks_rec.objective, ref["objective"], rtol=1e-4)
    assert tracks_rec.objective <= ref["objective"] * (1 + 1e-7)


def reconstruct_from_problem(model, walks, seed, frames):
    rng = np.random.default_rng(seed)
    test = walks[seed % len(walks)]
    idx = [test.joints.index(j) for j in model.joints]
    pos = test.positions[: 2 * frames : 2, idx]
    tracks, _ = project(pos, model.joints, random_camera_path(pos.mean(axis=1), rng),
                        noise_px=3.0, occlusion=0.25, rng=rng)
    return reconstruct(tracks, model, final_camera_prior=0.0, tol=1e-12, n_iter=500)
