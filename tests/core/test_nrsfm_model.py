"""The motion model of Sec. 3: DCT basis, model frame, PCA base poses, Eq. (11), model files."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from core.errors import InvalidValueError, ModelFileError, ShapeError, UnknownJointError
from core.nrsfm.basis import dct_basis
from core.nrsfm.model import (MODEL_VERSION, MotionModel, canonical_poses, common_joints,
                              fit_motion_model)
from core.types import Motion3D

ROOT = Path(__file__).resolve().parents[2]
WALKING = sorted((ROOT / "sample_data" / "mocap" / "walking").glob("*.npz"))


@pytest.fixture(scope="module")
def walks():
    assert len(WALKING) >= 10, "sample_data/mocap/walking must hold the CMU walking clips"
    return [Motion3D.load_npz(p) for p in WALKING]


@pytest.fixture(scope="module")
def model(walks):
    return fit_motion_model(walks, "walking", n_components=12, n_bases=24, ridge=3e-4)


# -- DCT basis ---------------------------------------------------------------------------------
@pytest.mark.parametrize("f,b", [(10, 10), (100, 24), (57, 1), (3, 2)])
def test_dct_basis_is_orthogonal_with_unit_mean_column(f, b):
    basis = dct_basis(f, b)
    assert basis.shape == (f, b)
    # B^T B = f I exactly up to rounding (cosines at the frame centres are orthogonal).
    np.testing.assert_allclose(basis.T @ basis, f * np.eye(b), atol=1e-9 * f)
    np.testing.assert_allclose(basis[:, 0], 1.0)


def test_dct_basis_more_bases_than_frames_is_rank_deficient():
    basis = dct_basis(4, 6)
    assert np.linalg.matrix_rank(basis) == 4
    with pytest.raises(InvalidValueError):
        dct_basis(0, 3)


# -- model frame -------------------------------------------------------------------------------
def test_canonical_poses_centred_heading_aligned_and_yaw_invariant(walks):
    m = walks[0]
    poses = canonical_poses(m.positions, m.joints)
    np.testing.assert_allclose(poses.mean(axis=1), 0.0, atol=1e-12)  # centred per frame
    lat = poses[:, m.joints.index("r_hip")] - poses[:, m.joints.index("l_hip")]
    # the lateral (left->right hip) vector lies on +x: no y component, positive x
    np.testing.assert_allclose(lat[:, 1], 0.0, atol=1e-12)
    assert (lat[:, 0] > 0).all()
    # a yaw of the input (and a translation) does not change the model-frame poses
    a = 1.1
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    turned = m.positions @ rz.T + np.array([3.0, -2.0, 0.5])
    np.testing.assert_allclose(canonical_poses(turned, m.joints), poses, atol=1e-10)


def test_canonical_poses_keeps_lean():
    joints = ("pelvis", "neck", "l_hip", "r_hip")
    pos = np.array([[[0, 0, 1.0], [0, 0.3, 1.5], [-0.1, 0, 1.0], [0.1, 0, 1.0]]] * 2)
    out = canonical_poses(pos, joints)
    # the forward lean of the neck (+y, z up) survives the alignment
    assert out[0, 1, 1] > 0.2 and out[0, 1, 2] > 0.3


# -- PCA base poses ----------------------------------------------------------------------------
def test_fit_scales_bases_by_std(model, walks):
    assert model.joints == common_joints(walks)
    assert model.n_components == 12
    data = np.concatenate([model.prepare(m) for m in walks])
    alpha = model.coefficients(data)
    # std-scaled base poses: training coefficients have zero mean and unit variance
    np.testing.assert_allclose(alpha.mean(axis=0), 0.0, atol=1e-8)
    np.testing.assert_allclose(alpha.std(axis=0, ddof=1), 1.0, rtol=1e-8)
    comps = model.q_tilde
    np.testing.assert_allclose(np.linalg.norm(comps, axis=1), model.stds, rtol=1e-12)
    assert np.all(np.diff(model.stds) <= 0) and model.explained_variance_ratio.sum() < 1.0
    np.testing.assert_allclose(model.mean.mean(axis=0), 0.0, atol=1e-12)  # Q_0 centred


def test_eq11_reproduces_training_sequences_to_pca_truncation(model, walks):
    for m in walks[:5]:
        poses = model.prepare(m)
        f = len(poses)
        alpha = model.coefficients(poses)
        pca = poses - model.poses(alpha)  # the PCA truncation error of every frame
        # with b = f the DCT is complete: Eq. (11) leaves exactly the PCA truncation error
        full = model.shapes(model.weights(poses, n_bases=f), f)
        np.testing.assert_allclose(full, model.poses(alpha), atol=1e-9)
        # with b < f the two truncations are orthogonal: err^2 = pca^2 + dct^2 (rtol: rounding)
        d = model.weights(poses)
        rec = model.shapes(d, f)
        dct_err = model.poses(alpha) - rec
        np.testing.assert_allclose(((poses - rec) ** 2).sum(),
                                   (pca ** 2).sum() + (dct_err ** 2).sum(), rtol=1e-9)
        assert d.shape == (model.n_bases, model.n_components)


def test_truncated_model(model):
    small = model.truncated(4)
    assert small.n_components == 4
    np.testing.assert_array_equal(small.components, model.components[:4])
    with pytest.raises(InvalidValueError):
        model.truncated(0)


def test_bases_per_second(model):
    m = model.with_settings(bases_per_second=8.0)
    assert m.n_bases_for(120, fps=60.0) == 16
    assert m.n_bases_for(3, fps=60.0) == 2
    assert model.n_bases_for(120, fps=60.0) == model.n_bases


def test_fit_rejects_bad_training_data(walks):
    with pytest.raises(InvalidValueError):
        fit_motion_model([], "walking")
    with pytest.raises(UnknownJointError):
        fit_motion_model([walks[0].select(("pelvis", "neck", "head", "l_hip"))], "walking",
                         joints=("pelvis", "neck", "head", "r_hip"))


def test_model_checks_shapes(model):
    with pytest.raises(ShapeError):
        model.coefficients(np.zeros((5, 3, 3)))
    with pytest.raises(ShapeError):
        MotionModel("x", model.joints, model.mean[:3], model.components, model.stds,
                    model.explained_variance_ratio, n_bases=4)


# -- files -------------------------------------------------------------------------------------
def test_model_file_round_trip(model, tmp_path):
    path = tmp_path / "walking.npz"
    model.save(path)
    back = MotionModel.load(path, category="walking")
    for attr in ("mean", "components", "stds", "explained_variance_ratio"):
        np.testing.assert_array_equal(getattr(back, attr), getattr(model, attr))
    for attr in ("category", "joints", "n_bases", "ridge", "heading", "size_normalised",
                 "ridge_noise",
                 "reference_size", "sources", "bases_per_second"):
        assert getattr(back, attr) == getattr(model, attr)


def _rewrite_meta(src: Path, dst: Path, **changes) -> None:
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    meta.update(changes)
    np.savez(dst, meta=np.array(json.dumps(meta)), **arrays)


def test_model_file_wrong_version_category_kind(model, tmp_path):
    good = tmp_path / "good.npz"
    model.save(good)
    _rewrite_meta(good, tmp_path / "v.npz", version=MODEL_VERSION + 1)
    with pytest.raises(ModelFileError, match="version"):
        MotionModel.load(tmp_path / "v.npz")
    with pytest.raises(ModelFileError, match="category"):
        MotionModel.load(good, category="lifting")
    _rewrite_meta(good, tmp_path / "k.npz", kind="Motion3D")
    with pytest.raises(ModelFileError, match="expected 'NRSfMModel'"):
        MotionModel.load(tmp_path / "k.npz")
    with pytest.raises(ModelFileError, match="not found"):
        MotionModel.load(tmp_path / "missing.npz")


def test_model_file_never_unpickles(tmp_path):
    # an object array needs pickle: the loader must refuse it, not execute anything
    path = tmp_path / "evil.npz"
    np.savez(path, meta=np.array([{"kind": "NRSfMModel"}], dtype=object))
    with pytest.raises(ModelFileError):
        MotionModel.load(path)
    (tmp_path / "junk.npz").write_bytes(b"not a zip file")
    with pytest.raises(ModelFileError):
        MotionModel.load(tmp_path / "junk.npz")


@pytest.mark.parametrize("category", ["walking", "lifting"])
def test_shipped_models_load(category):
    path = ROOT / "sample_data" / "models" / f"nrsfm_{category}.npz"
    model = MotionModel.load(path, category=category)
    assert model.n_components >= 4 and model.n_bases >= 8 and model.ridge > 0
    # the hyper-parameters were validated: the curve is stored with the model
    curve = model.notes["validation_curve"]
    chosen = [r for r in curve if (r["k"], r["b"], r["ridge"]) ==
              (model.n_components, model.n_bases, model.ridge)]
    assert len(chosen) == 1
    assert chosen[0]["paper"] <= 1.02 * min(r["paper"] for r in curve) + 1e-12
