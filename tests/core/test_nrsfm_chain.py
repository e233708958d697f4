"""Whole-chain camera steps under the temporal camera prior and the noise-adaptive prior."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core.nrsfm.model import fit_motion_model
from core.nrsfm.solver import (_block_tridiag_solve, _camera_cost, _shapes, build_problem,
                               camera_step, chain_cameras, objective, reconstruct)
from core.nrsfm.synthetic import project, random_camera_path
from core.types import Motion3D

ROOT = Path(__file__).resolve().parents[2]
WALKING = sorted((ROOT / "sample_data" / "mocap" / "walking").glob("*.npz"))


@pytest.mark.parametrize("n_frames", [1, 2, 3, 4, 7, 16, 33])
def test_block_tridiagonal_solve_matches_dense(n_frames):
    rng = np.random.default_rng(n_frames)
    n = 4
    diag = np.empty((n_frames, n, n))
    upper = rng.normal(size=(max(n_frames - 1, 0), n, n))
    full = np.zeros((n_frames * n, n_frames * n))
    for i in range(n_frames):
        m = rng.normal(size=(n, n))
        diag[i] = m @ m.T + 10.0 * np.eye(n)
        full[i * n:(i + 1) * n, i * n:(i + 1) * n] = diag[i]
    for i in range(n_frames - 1):
        full[i * n:(i + 1) * n, (i + 1) * n:(i + 2) * n] = upper[i]
        full[(i + 1) * n:(i + 2) * n, i * n:(i + 1) * n] = upper[i].T
    rhs = rng.normal(size=(n_frames, n))
    # well-conditioned (diagonally dominant) systems: agreement to rounding
    np.testing.assert_allclose(_block_tridiag_solve(diag, upper, rhs).ravel(),
                               np.linalg.solve(full, rhs.ravel()), atol=1e-12)


@pytest.fixture(scope="module")
def setup():
    walks = [Motion3D.load_npz(p) for p in WALKING[:6]]
    model = fit_motion_model(walks[1:], "walking", n_components=12, n_bases=24, ridge=3e-4,
                             ridge_noise=0.2)
    test = walks[0]
    pos = test.positions[:120, [test.joints.index(j) for j in model.joints]]
    height = float(pos[..., 2].max() - pos[..., 2].min())
    path = random_camera_path(pos.mean(axis=1), np.random.default_rng(3))
    noise = 0.2 * height * float(np.mean(path.scales))
    tracks, truth = project(pos, model.joints, path, fps=test.fps, noise_px=noise,
                            rng=np.random.default_rng(4))
    return model, tracks, truth


def _prior_cost(prob, shp, rot, s, mu):
    e = prob.w @ shp.transpose(0, 2, 1)
    c = shp @ shp.transpose(0, 2, 1)
    data = _camera_cost(e, c, prob.w2, rot, s)[prob.valid].sum()
    return data + mu * ((rot[1:] - rot[:-1]) ** 2).sum()


def test_chain_cameras_beat_red_black_updates(setup):
    """A stiff chain (mu = 3000): from the same start, the whole-chain LM steps reach a lower
    coupled cost than the same number of red-black Gauss-Newton sweeps, and the cost never
    increases; every camera stays exactly scaled-orthonormal."""
    model, tracks, _ = setup
    prob, *_ = build_problem(tracks, model)
    w = np.zeros((prob.n_bases, model.n_components))
    rot0, s0 = camera_step(prob, w)  # per-frame optimum: no prior
    shp = _shapes(prob, w)
    e, c = prob.w @ shp.transpose(0, 2, 1), shp @ shp.transpose(0, 2, 1)
    mu = 3000.0
    start = _prior_cost(prob, shp, rot0, s0, mu)
    r_c, s_c = chain_cameras(e, c, prob.w2, rot0.copy(), s0.copy(), mu, prob.valid, n_steps=5)
    r_rb, s_rb = camera_step(prob, w, rot0.copy(), s0.copy(), n_steps=5, smooth=mu)
    cost_chain = _prior_cost(prob, shp, r_c, s_c, mu)
    cost_rb = _prior_cost(prob, shp, r_rb, s_rb, mu)
    assert cost_chain <= start
    assert cost_chain < cost_rb
    eye = np.broadcast_to(np.eye(3), r_c.shape)
    np.testing.assert_allclose(r_c @ r_c.transpose(0, 2, 1), eye, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r_c), 1.0, atol=1e-12)


def test_noise_adaptive_camera_prior(setup):
    """With 20 % noise the adaptive ridge rises far above the model's, the camera prior follows
    it (mu = final_camera_prior * ridge / model ridge), the reported objective is the one of that
    mu, and the 3D error is lower than with the fixed prior on this clip."""
    from core.metrics import sequence_errors
    model, tracks, truth = setup
    rec = reconstruct(tracks, model)
    fixed = reconstruct(tracks, model, adaptive_camera_prior=False)
    assert rec.ridge > 10 * model.ridge
    np.testing.assert_allclose(rec.camera_prior, 10.0 * rec.ridge / model.ridge, rtol=1e-12)
    assert fixed.camera_prior == 10.0
    prob, *_ = build_problem(tracks, model)
    prob.ridge = rec.ridge
    s = rec.scales / prob.scale
    np.testing.assert_allclose(rec.objective, objective(prob, rec.rotations, s, rec.weights,
                                                        rec.camera_prior)[0], rtol=1e-10)
    assert sequence_errors(rec.poses, truth)["paper"] < sequence_errors(fixed.poses,
                                                                         truth)["paper"]
