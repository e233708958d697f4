"""The joint model (Sec. 5, Eq. 12): contents, files, tamper checks, k-NN settings."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import jm_synthetic as S
from core import skeleton as sk
from core.errors import InvalidValueError, ModelFileError, ShapeError
from core.jointmodel import (ARRAYS_FILE, JOINT_MODEL_VERSION, META_FILE, PHASE_LAYOUTS,
                             JointModel, fractions_to_edges, resolve_model_path, stature, unvec,
                             vec)
from core.physics.fit import theta_size

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "sample_data" / "models"


@pytest.fixture(scope="module")
def synthetic():
    return S.build()


@pytest.fixture()
def saved(synthetic, tmp_path):
    jm = synthetic[0]
    return jm, jm.save(tmp_path / "model")


def _edit_meta(folder: Path, fn) -> None:
    meta = json.loads((folder / META_FILE).read_text())
    fn(meta)
    (folder / META_FILE).write_text(json.dumps(meta))


def _rewrite_arrays(folder: Path, fn) -> None:
    with np.load(folder / ARRAYS_FILE, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    fn(arrays)
    np.savez(folder / ARRAYS_FILE, **arrays)


def test_vec_stacks_columns():
    D = np.arange(6.0).reshape(3, 2)              # b = 3, k = 2
    np.testing.assert_array_equal(vec(D), [0, 2, 4, 1, 3, 5])
    np.testing.assert_array_equal(unvec(vec(D), 3, 2), D)
    with pytest.raises(ShapeError):
        unvec(np.zeros(5), 3, 2)


def test_contents_and_joint_vectors(synthetic):
    jm, motions, thetas = synthetic
    N = len(motions)
    assert jm.n_sequences == N and jm.n_phases == 2
    assert jm.weights.shape == (N, jm.n_bases, jm.n_components)
    assert jm.theta.shape == (N, theta_size(2))
    v = jm.joint_vectors()
    assert v.shape == (N, jm.n_bases * jm.n_components + theta_size(2))
    # v_k = [vec(D_k); Theta_k] exactly (Eq. 12)
    np.testing.assert_array_equal(v[1, :jm.n_bases * jm.n_components], vec(jm.weights[1]))
    np.testing.assert_array_equal(v[1, jm.n_bases * jm.n_components:], thetas[1].to_vector())
    np.testing.assert_array_equal(jm.theta_of(2).to_vector(), thetas[2].to_vector())
    # phase edges normalised; provenance per sequence
    np.testing.assert_allclose(jm.phase_edges[:, [0, -1]], [[0, 1]] * N)
    assert all(s["synthetic"] for s in jm.sequences) and jm.synthetic.all()
    assert jm.clips == tuple(f"posture{i}" for i in range(N))
    # targets round-trip through split_targets
    parts = jm.split_targets(jm.targets()[3])
    np.testing.assert_array_equal(parts["theta"], jm.theta[3])
    np.testing.assert_allclose(parts["phase_edges"], jm.phase_edges[3])
    assert parts["stature"] == pytest.approx(stature(jm.reference_poses[3]))


def test_distance_scale_is_median_loo(synthetic):
    jm = synthetic[0]
    X = jm.features()
    d = np.sqrt(((X[:, None] - X[None]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    # exact arithmetic of the same expression: tight tolerance
    np.testing.assert_allclose(jm.knn["distance_scale"], np.median(d.min(axis=1)), rtol=1e-12)
    assert jm.knn["warn_distance"] >= 2.0


def test_regressor_matches_sklearn(synthetic):
    """The inference k-NN (plain Euclidean in vec(D), inverse-distance weights) equals
    scikit-learn's KNeighborsRegressor on the same data."""
    from sklearn.neighbors import KNeighborsRegressor
    jm = synthetic[0]
    reg = jm.regressor(n_neighbors=2)
    ref = KNeighborsRegressor(n_neighbors=2, weights="distance").fit(jm.features(),
                                                                     jm.targets())
    rng = np.random.default_rng(3)
    Q = jm.features() + rng.normal(0, 0.3, jm.features().shape)
    # same arithmetic up to summation order: 1e-9 relative
    np.testing.assert_allclose(reg.predict(Q), ref.predict(Q), rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(reg.kneighbors(Q)[1], ref.kneighbors(Q)[1])


def test_knn_features_on_the_first_dct_rows(synthetic, tmp_path):
    """knn["dct_rows"] = m: the k-NN features are the first m rows of D (the slowest DCT
    components), in vec order; the regressor, distance scale and a saved model use them."""
    jm = synthetic[0]
    b, k = jm.n_bases, jm.n_components
    full = jm.features()
    for m in (1, 2):
        jm_m = replace(jm, knn=dict(jm.knn, dct_rows=m)).with_distance_scale()
        f = jm_m.features()
        assert f.shape == (jm.n_sequences, m * k)
        np.testing.assert_array_equal(f, vec(unvec(full, b, k)[:, :m]))
        D = jm.weights[0]
        np.testing.assert_array_equal(jm_m.features(D), f[:1])
        assert jm_m.regressor(n_neighbors=1).kneighbors(f[:1])[1][0, 0] == 0
        X = f
        d = np.sqrt(((X[:, None] - X[None]) ** 2).sum(-1))
        np.fill_diagonal(d, np.inf)
        np.testing.assert_allclose(jm_m.knn["distance_scale"], np.median(d.min(axis=1)),
                                   rtol=1e-12)
        back = JointModel.load(jm_m.save(tmp_path / f"m{m}"))
        assert back.knn["dct_rows"] == m
        np.testing.assert_array_equal(back.features(), f)
    for bad in (0, b + 1, 1.5, "1"):
        with pytest.raises(InvalidValueError, match="dct_rows"):
            replace(jm, knn=dict(jm.knn, dct_rows=bad))


def test_save_load_round_trip(saved):
    jm, folder = saved
    assert (folder / META_FILE).is_file() and (folder / ARRAYS_FILE).is_file()
    back = JointModel.load(folder)
    for name in ("weights", "theta", "phase_edges", "durations", "fps", "clearance",
                 "reference_poses"):
        np.testing.assert_array_equal(getattr(back, name), getattr(jm, name))
    np.testing.assert_array_equal(back.motion_model.components, jm.motion_model.components)
    assert back.motion_model.joints == jm.motion_model.joints
    assert back.sequences == jm.sequences and back.phases == jm.phases
    assert back.knn["distance_scale"] == jm.knn["distance_scale"]
    assert JointModel.load(folder / META_FILE).n_sequences == jm.n_sequences
    meta = json.loads((folder / META_FILE).read_text())
    assert meta["version"] == JOINT_MODEL_VERSION and meta["kind"] == "MonoKineticsJointModel"
    assert set(meta["arrays"]) >= {"weights", "theta"}
    with pytest.raises(ModelFileError, match="category"):
        JointModel.load(folder, category="walking")


def test_newer_version_refused(saved):
    _, folder = saved
    _edit_meta(folder, lambda m: m.update(version=JOINT_MODEL_VERSION + 1))
    with pytest.raises(ModelFileError, match="newer MonoKinetics") as exc:
        JointModel.load(folder)
    assert exc.value.path.endswith(META_FILE)


def test_tampered_array_named(saved):
    _, folder = saved

    def poke(a):
        a["theta"][0, 40] += 1e-3
    _rewrite_arrays(folder, poke)
    with pytest.raises(ModelFileError, match="array 'theta'.*checksum"):
        JointModel.load(folder)


def test_wrong_shape_named(saved):
    _, folder = saved
    _rewrite_arrays(folder, lambda a: a.update(weights=a["weights"][:, :3]))
    with pytest.raises(ModelFileError, match="array 'weights' has shape"):
        JointModel.load(folder)


def test_pickled_array_refused(saved):
    _, folder = saved
    with np.load(folder / ARRAYS_FILE, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["clearance"] = np.array([{"evil": 1}], dtype=object)
    np.savez(folder / ARRAYS_FILE, **arrays)
    with pytest.raises(ModelFileError, match="array 'clearance'.*pickles"):
        JointModel.load(folder)


def test_extra_and_missing_arrays(saved):
    _, folder = saved
    _rewrite_arrays(folder, lambda a: a.update(extra=np.zeros(2)))
    with pytest.raises(ModelFileError, match="unexpected array.*extra"):
        JointModel.load(folder)
    _rewrite_arrays(folder, lambda a: (a.pop("extra"), a.pop("fps")))
    with pytest.raises(ModelFileError, match="missing array.*fps"):
        JointModel.load(folder)


def test_other_bad_files(saved, tmp_path):
    _, folder = saved
    with pytest.raises(ModelFileError, match="not found"):
        JointModel.load(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ModelFileError, match="no jointmodel.json"):
        JointModel.load(tmp_path / "empty")
    _edit_meta(folder, lambda m: m["skeleton"]["joints"].reverse())
    with pytest.raises(ModelFileError, match="skeleton"):
        JointModel.load(folder)
    _edit_meta(folder, lambda m: m.update(kind="NRSfMModel"))
    with pytest.raises(ModelFileError, match="expected 'MonoKineticsJointModel'"):
        JointModel.load(folder)
    (folder / META_FILE).write_text("{not json")
    with pytest.raises(ModelFileError, match="not valid JSON"):
        JointModel.load(folder)


def test_inconsistent_contents_rejected(saved):
    jm, folder = saved
    with pytest.raises(InvalidValueError, match="Theta of training sequence 1"):
        th = jm.theta.copy()
        th[1, 2 * sk.N_DOF + 3] = -5.0          # a negative stiffness
        replace(jm, theta=th)
    with pytest.raises(InvalidValueError, match="phase_edges"):
        e = jm.phase_edges.copy()
        e[0, 1] = 1.5
        replace(jm, phase_edges=e)
    with pytest.raises(ShapeError):
        replace(jm, clearance=jm.clearance[:2])

    # a consistent edit of the arrays and their checksums still fails on content
    def negative_kappa(a):
        a["theta"][0, 2 * sk.N_DOF] = -1.0
    _rewrite_arrays(folder, negative_kappa)
    from core.jointmodel import _sha256  # the file format's checksum
    meta = json.loads((folder / META_FILE).read_text())
    with np.load(folder / ARRAYS_FILE) as z:
        a = z["theta"]
    meta["arrays"]["theta"]["sha256"] = _sha256(a)
    (folder / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match="inconsistent model file.*Theta"):
        JointModel.load(folder)


def test_select_and_without_clips(synthetic):
    jm = synthetic[0]
    sub = jm.without_clips(["posture1"])
    assert sub.n_sequences == 3 and "posture1" not in sub.clips
    np.testing.assert_array_equal(sub.theta, jm.theta[[0, 2, 3]])
    with pytest.raises(InvalidValueError):
        jm.without_clips(list(jm.clips))


def test_theta_layout_matches_theta_vector(synthetic):
    from core.jointmodel import theta_layout
    from core.physics.fit import Theta
    th = synthetic[2][3]
    v = th.to_vector()
    L = theta_layout(th.n_phases)
    assert L["n"] == v.size
    np.testing.assert_array_equal(v[L["q0"]], th.q0)
    np.testing.assert_array_equal(v[L["qd0"]], th.qd0)
    for p in range(th.n_phases):
        np.testing.assert_array_equal(v[L["kappa"][p]], th.kappa[p])
        np.testing.assert_array_equal(v[L["q_rest"][p]], th.q_rest[p])
        np.testing.assert_array_equal(v[L["damping"][p]], th.damping[p])
    np.testing.assert_array_equal(v[L["contact"]], [th.kappa_v, th.d_v, th.d_h])
    assert isinstance(Theta.from_vector(v, th.n_phases, "lifting"), Theta)


def test_fractions_to_edges():
    np.testing.assert_array_equal(fractions_to_edges(np.array([0, 0.12, 0.5, 0.62, 1]), 66),
                                  [0, 8, 33, 41, 66])
    # every phase at least 2 frames even when the fractions squeeze one
    e = fractions_to_edges(np.array([0, 0.01, 0.02, 1]), 10)
    assert np.all(np.diff(e) >= 2) and e[0] == 0 and e[-1] == 10
    with pytest.raises(InvalidValueError):
        fractions_to_edges(np.array([0, 0.5, 1]), 3)


def test_stature_of_template():
    from core.physics.model import template_pose
    lengths = np.full(len(sk.BONES), 0.2)
    h = stature(lengths)
    np.testing.assert_allclose(h, stature(template_pose(lengths)), rtol=1e-12)
    assert 1.0 < h < 2.5


def test_phase_layouts():
    assert PHASE_LAYOUTS["walking"].n_phases == 4
    assert PHASE_LAYOUTS["lifting"].n_phases == 2


@pytest.mark.parametrize("name", ["walking", "lifting"])
def test_bundled_models(name):
    """The committed models load, are of their category and name every training clip."""
    jm = JointModel.load(name, category=name)
    assert resolve_model_path(name) == MODELS / name
    assert jm.physics_category == name and jm.n_sequences >= 2
    for s in jm.sequences:
        assert isinstance(s["synthetic"], bool)
        assert (ROOT / s["file"]).is_file(), s["file"]
        a, b = s["frames"]
        assert 0 <= a < b and s["n_frames"] == b - a
    real = {s["clip"] for s in jm.sequences if not s["synthetic"]}
    # every training clip is in the joint space or listed as left out, with the reason
    trained = {c["clip"] for c in jm.training["clips"]}
    left_out = {e["clip"] for e in jm.training["excluded"] + jm.training["skipped_clips"]
                if e.get("reason")}
    assert real <= trained and trained <= real | left_out
    if name == "lifting":
        assert trained == {"02_06", "115_02", "115_06", "115_09", "115_10"}
        assert {"115_02", "115_06", "115_09", "115_10"} <= real     # both techniques
    else:
        assert len(real) >= 10
