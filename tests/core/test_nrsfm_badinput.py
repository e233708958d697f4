"""Bad input to the NRSfM solver: typed errors, or documented fallbacks that are reported."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from core.errors import InvalidValueError, ShapeError, SolverError
from core.nrsfm.model import fit_motion_model
from core.nrsfm.solver import reconstruct
from core.nrsfm.synthetic import model_sequence, random_camera_path
from core.types import Motion3D, Tracks2D

ROOT = Path(__file__).resolve().parents[2]
WALKING = sorted((ROOT / "sample_data" / "mocap" / "walking").glob("*.npz"))


@pytest.fixture(scope="module")
def model():
    walks = [Motion3D.load_npz(p) for p in WALKING[:8]]
    return fit_motion_model(walks, "walking", n_components=6, n_bases=10, ridge=1e-3)


@pytest.fixture(scope="module")
def clip(model):
    walk = Motion3D.load_npz(WALKING[9])
    poses = model.prepare(walk)[:60]
    cams = random_camera_path(np.zeros((60, 3)), np.random.default_rng(0), moving=True)
    tracks, truth = model_sequence(model, model.weights(poses), 60, cams.rotations,
                                   cams.scales, cams.offsets)
    return tracks, truth


def hide(tracks, where):
    vis = tracks.visible.copy()
    vis[where] = False
    return replace(tracks, visible=vis, xy=np.where(vis[..., None], tracks.xy, np.nan))


def test_frame_with_too_few_points(model, clip):
    tracks, truth = clip
    mask = np.zeros(tracks.visible.shape, dtype=bool)
    mask[17, 2:] = True  # frame 17 keeps 2 points
    mask[30, :] = True  # frame 30 keeps none
    bad = hide(tracks, mask)
    with pytest.raises(SolverError, match="frame 17"):
        reconstruct(bad, model, strict=True)
    rec = reconstruct(bad, model)
    assert rec.fallback_frames == (17, 30)
    assert any("nearest usable frame" in w for w in rec.warnings)
    assert np.isfinite(rec.poses).all() and np.isfinite(rec.cameras).all()
    # the camera of a dropped frame is its nearest usable neighbour's
    np.testing.assert_array_equal(rec.rotations[17], rec.rotations[16])
    # the DCT ties the dropped frames to their neighbours: their poses stay close to the truth
    # (noise-free model data, 2 of 60 frames dropped; the error is the ridge's bias only)
    assert np.abs(rec.poses[[17, 30]] - truth[[17, 30]]).max() < 0.05


def test_joint_never_visible(model, clip):
    tracks, truth = clip
    j = tracks.joints.index("l_wrist")
    mask = np.zeros(tracks.visible.shape, dtype=bool)
    mask[:, j] = True
    bad = hide(tracks, mask)
    with pytest.raises(SolverError, match="l_wrist"):
        reconstruct(bad, model, strict=True)
    rec = reconstruct(bad, model)
    assert rec.unobserved_joints == ("l_wrist",)
    assert "l_wrist" not in rec.observed_joints
    assert any("l_wrist" in w and "model alone" in w for w in rec.warnings)
    assert np.isfinite(rec.poses[:, model.joints.index("l_wrist")]).all()


def test_fewer_frames_than_bases(model, clip):
    tracks, _ = clip
    short = tracks.frames(0, 6)  # 6 frames, the model has 10 DCT bases
    with pytest.raises(SolverError, match="fewer than the 10 DCT bases"):
        reconstruct(short, model, strict=True)
    rec = reconstruct(short, model)
    assert rec.weights.shape == (model.n_bases, model.n_components)
    np.testing.assert_array_equal(rec.weights[6:], 0.0)  # zero-padded to the model's b
    assert any("using 6 bases" in w for w in rec.warnings)
    assert np.isfinite(rec.poses).all()


def test_tracks_without_scale(model, clip):
    tracks, _ = clip
    flat = replace(tracks, xy=np.full_like(tracks.xy, 321.0))
    with pytest.raises(InvalidValueError, match="no spatial extent"):
        reconstruct(flat, model)


def test_one_frame_without_scale_is_a_fallback(model, clip):
    tracks, _ = clip
    xy = tracks.xy.copy()
    xy[5] = xy[5, 0]  # every point of frame 5 at the same place
    rec = reconstruct(replace(tracks, xy=xy), model)
    assert rec.fallback_frames == (5,)
    with pytest.raises(SolverError, match="frame 5"):
        reconstruct(replace(tracks, xy=xy), model, strict=True)


def test_too_few_shared_joints(model, clip):
    tracks, _ = clip
    with pytest.raises(SolverError, match="share 2 joint"):
        reconstruct(tracks.select(("pelvis", "neck")), model)
    other = Tracks2D(xy=np.random.default_rng(0).random((20, 3, 2)),
                     visible=np.ones((20, 3), bool), confidence=np.ones((20, 3)), fps=30.0,
                     image_size=(0, 0), joints=("l_heel", "l_toe", "r_toe"))
    walks = [Motion3D.load_npz(p) for p in WALKING[:3]]
    no_feet = fit_motion_model(walks, "walking", n_components=3, n_bases=4,
                               joints=[j for j in model.joints if j[2:] not in ("heel", "toe")])
    with pytest.raises(SolverError, match="share 0 joint"):
        reconstruct(other, no_feet)
    # no frame usable at all
    mask = np.ones(tracks.visible.shape, dtype=bool)
    for i in range(len(mask)):  # every joint seen sometimes, but 2 points per frame only
        mask[i, [i % mask.shape[1], (i + 1) % mask.shape[1]]] = False
    with pytest.raises(SolverError, match="no frame"):
        reconstruct(hide(tracks, mask), model)


def test_bad_arguments(model, clip):
    tracks, _ = clip
    with pytest.raises(ShapeError):
        reconstruct(tracks, "walking")
    with pytest.raises(InvalidValueError):
        reconstruct(tracks, model, ridge=-1.0)
    with pytest.raises(InvalidValueError):
        reconstruct(tracks, model, method="newton")
    with pytest.raises(InvalidValueError):
        reconstruct(tracks, model, n_iter=0)
