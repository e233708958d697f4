"""Local k-NN regression of the joint space, checked against scikit-learn."""
import numpy as np
import pytest
from sklearn.neighbors import KNeighborsRegressor

from core.errors import InvalidValueError, ShapeError
from core.knn import LocalKNNRegressor


@pytest.mark.parametrize("weights", ["uniform", "distance"])
@pytest.mark.parametrize("k", [1, 3, 7])
def test_mean_mode_equals_sklearn(weights, k):
    rng = np.random.default_rng(k)
    X = rng.normal(size=(40, 6)) * rng.uniform(0.1, 10, 6)
    Y = rng.normal(size=(40, 4))
    Q = rng.normal(size=(15, 6)) * 3
    ours = LocalKNNRegressor(k, weights=weights, standardize=False).fit(X, Y).predict(Q)
    ref = KNeighborsRegressor(n_neighbors=k, weights=weights).fit(X, Y).predict(Q)
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-12)  # same arithmetic, round-off only


def test_standardize_equals_sklearn_on_scaled_inputs():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(30, 5)) * np.array([100, 1, 0.01, 5, 2])
    Y = rng.normal(size=(30, 3))
    Q = rng.normal(size=(8, 5)) * np.array([100, 1, 0.01, 5, 2])
    mu, sd = X.mean(0), X.std(0)
    ref = KNeighborsRegressor(n_neighbors=4, weights="distance").fit((X - mu) / sd, Y)
    ours = LocalKNNRegressor(4).fit(X, Y)
    np.testing.assert_allclose(ours.predict(Q), ref.predict((Q - mu) / sd), rtol=1e-10)


def test_exact_match_takes_all_weight():
    X = np.arange(10.0)[:, None]
    Y = X ** 2
    m = LocalKNNRegressor(3, weights="distance").fit(X, Y)
    np.testing.assert_allclose(m.predict([[4.0]]), [[16.0]])
    assert m.distance_to_training([[4.0]])[0] == 0.0


def test_local_linear_recovers_a_linear_map_that_the_mean_cannot():
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, size=(200, 3))
    B = rng.normal(size=(3, 2))
    Y = X @ B + 0.5
    Q = rng.uniform(-0.8, 0.8, size=(20, 3))
    lin = LocalKNNRegressor(8, weights="uniform", local="linear", ridge=1e-8).fit(X, Y)
    mean = LocalKNNRegressor(8, weights="uniform").fit(X, Y)
    err_lin = np.abs(lin.predict(Q) - (Q @ B + 0.5)).max()
    err_mean = np.abs(mean.predict(Q) - (Q @ B + 0.5)).max()
    assert err_lin < 1e-5  # exact up to the tiny ridge on a noise-free affine map
    assert err_mean > 100 * err_lin


def test_bad_inputs():
    with pytest.raises(ShapeError, match="must have shape"):
        LocalKNNRegressor().fit(np.zeros(5), np.zeros(5))
    X = np.zeros((4, 2))
    X[2, 1] = np.nan
    with pytest.raises(InvalidValueError, match="training sample 2"):
        LocalKNNRegressor().fit(X, np.zeros((4, 1)))
    m = LocalKNNRegressor().fit(np.eye(3), np.ones((3, 1)))
    with pytest.raises(ShapeError, match="3 features"):
        m.predict(np.zeros((1, 4)))
    with pytest.raises(InvalidValueError, match="weights"):
        LocalKNNRegressor(weights="gauss").fit(np.eye(3), np.ones((3, 1)))
