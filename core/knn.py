"""Local k-nearest-neighbour regression in the joint space (Sec. 5, following [39]).

The joint space holds one vector ``v_k = [vec(D_k); Theta_k]`` per training sequence (Eq. 12).  At
inference the motion coefficients ``vec(D)`` of a new clip are the query; the physical parameters
``Theta`` are regressed from its k nearest training sequences.  Pure numpy: this runs inside Blender.

The estimator follows scikit-learn's contract (hyper-parameters in ``__init__``, ``fit`` returns
``self``, learned state ends in ``_``) and, with ``local="mean"``, reproduces
``sklearn.neighbors.KNeighborsRegressor`` exactly (the tests check it), which is the reference.
"""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from .errors import InvalidValueError, ShapeError


class LocalKNNRegressor:
    """k-NN regression from motion coefficients to physical parameters.

    Parameters
    ----------
    n_neighbors : int
        k, the number of training sequences a prediction is made from (capped at the number of
        training samples).
    weights : {"uniform", "distance"}
        Neighbour weights: equal, or inverse distance (an exact match takes all the weight), as in
        scikit-learn.
    local : {"mean", "linear"}
        ``"mean"``: the weighted mean of the neighbours' targets (classic k-NN).
        ``"linear"``: a weighted local linear (affine) model fitted on the neighbours with ridge
        ``ridge`` on the slope, evaluated at the query — the local regression of [39], which
        follows the data manifold instead of averaging across it.  Falls back to the mean when
        there are fewer than two neighbours.
    standardize : bool
        Scale every input feature to unit variance over the training set before measuring
        distances (the coefficients of different base poses have different spreads).
    ridge : float
        Ridge penalty of the local linear model, relative to the neighbours' scatter.
    """

    def __init__(self, n_neighbors: int = 3, *, weights: str = "distance", local: str = "mean",
                 standardize: bool = True, ridge: float = 1e-1) -> None:
        self.n_neighbors = n_neighbors
        self.weights = weights
        self.local = local
        self.standardize = standardize
        self.ridge = ridge

    # -- fitting -------------------------------------------------------------------------------
    def fit(self, X: np.ndarray, Y: np.ndarray) -> "LocalKNNRegressor":
        """Store the training set (X: (N, p) coefficients, Y: (N, m) parameters)."""
        X = np.asarray(X, dtype=float)
        Y = np.asarray(Y, dtype=float)
        if X.ndim != 2:
            raise ShapeError(f"X must have shape (N, p), got {X.shape}")
        if Y.ndim == 1:
            Y = Y[:, None]
        if Y.ndim != 2 or Y.shape[0] != X.shape[0]:
            raise ShapeError(f"Y must have shape ({X.shape[0]}, m), got {Y.shape}")
        if X.shape[0] < 1:
            raise ShapeError("need at least one training sample")
        for name, A in (("X", X), ("Y", Y)):
            if not np.isfinite(A).all():
                row = int(np.argwhere(~np.isfinite(A))[0][0])
                raise InvalidValueError(f"{name} has a NaN/inf value in training sample {row}")
        if self.weights not in ("uniform", "distance"):
            raise InvalidValueError(f"weights must be 'uniform' or 'distance', got {self.weights!r}")
        if self.local not in ("mean", "linear"):
            raise InvalidValueError(f"local must be 'mean' or 'linear', got {self.local!r}")
        if int(self.n_neighbors) < 1:
            raise InvalidValueError(f"n_neighbors must be >= 1, got {self.n_neighbors}")
        self.mean_ = X.mean(axis=0) if self.standardize else np.zeros(X.shape[1])
        std = X.std(axis=0) if self.standardize else np.ones(X.shape[1])
        self.scale_ = np.where(std > 1e-12 * max(1.0, float(np.abs(X).max())), std, 1.0)
        self.X_ = X
        self.Z_ = (X - self.mean_) / self.scale_
        self.Y_ = Y
        self.n_features_in_ = X.shape[1]
        return self

    # -- queries -------------------------------------------------------------------------------
    def _z(self, X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[1] != self.n_features_in_:
            raise ShapeError(f"query must have {self.n_features_in_} features, got {X.shape[1]}")
        if not np.isfinite(X).all():
            raise InvalidValueError("query has a NaN/inf value")
        return (X - self.mean_) / self.scale_

    def kneighbors(self, X: np.ndarray, n_neighbors: Optional[int] = None
                   ) -> Tuple[np.ndarray, np.ndarray]:
        """Distances (in standardised units) and indices of the nearest training samples."""
        k = min(int(n_neighbors or self.n_neighbors), self.Z_.shape[0])
        Zq = self._z(X)
        # squared distances via the expansion, clipped at 0 against round-off
        d2 = ((Zq[:, None, :] - self.Z_[None, :, :]) ** 2).sum(axis=2)
        idx = np.argsort(d2, axis=1, kind="stable")[:, :k]
        dist = np.sqrt(np.take_along_axis(d2, idx, axis=1))
        return dist, idx

    def _neighbour_weights(self, dist: np.ndarray) -> np.ndarray:
        if self.weights == "uniform":
            return np.ones_like(dist)
        with np.errstate(divide="ignore"):
            w = 1.0 / dist
        exact = ~np.isfinite(w)
        if exact.any():  # an exact match takes all the weight (scikit-learn's rule)
            rows = exact.any(axis=1)
            w[rows] = exact[rows].astype(float)
        return w

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Regressed targets, shape (n_queries, m)."""
        dist, idx = self.kneighbors(X)
        w = self._neighbour_weights(dist)
        Yn = self.Y_[idx]  # (n, k, m)
        wn = w / w.sum(axis=1, keepdims=True)
        mean = np.einsum("nk,nkm->nm", wn, Yn)
        if self.local == "mean" or idx.shape[1] < 2:
            return mean
        Zq = self._z(X)
        out = np.empty_like(mean)
        for i in range(Zq.shape[0]):
            Zn = self.Z_[idx[i]]
            zc = (wn[i] @ Zn)
            A = Zn - zc  # centred neighbour inputs (k, p)
            Yc = Yn[i] - mean[i]
            W = wn[i][:, None]
            # weighted ridge in the k-dim dual form: slope = A^T (A A^T W + lam I)^-1 W Yc
            G = (A * W) @ A.T
            lam = self.ridge * (np.trace(G) / len(G) + 1e-12)
            alpha = np.linalg.solve(G + lam * np.eye(len(G)), W * Yc)
            out[i] = mean[i] + (Zq[i] - zc) @ (A.T @ alpha)
        return out

    def distance_to_training(self, X: np.ndarray) -> np.ndarray:
        """Distance of each query from its nearest training sample (standardised units)."""
        return self.kneighbors(X, 1)[0][:, 0]
