"""The joint statistical model of Sec. 5: motion coefficients and physical parameters together.

One :class:`JointModel` per motion category holds

* the category's NRSfM :class:`~core.nrsfm.model.MotionModel` (PCA base poses ``Q``, DCT settings);
* one joint-space vector per training sequence (Eq. 12)::

      v_k = [vec(D_k); Theta_k]

  with ``D_k`` (b x k) the weights of the sequence by Eq. (11) and ``Theta_k`` the physical
  parameters fitted to it by Eq. (10) (:class:`core.physics.fit.Theta`: initial state, one spring
  set per phase, contact).  ``vec`` stacks the columns of ``D`` (column-major, as the paper says);
* the **phase layout**: a fixed number of phases per category, so every ``Theta_k`` has the same
  size and can be regressed; each sequence's phase boundaries are stored *normalised in time*
  (fractions of the sequence's duration, ``[0, ..., 1]``);
* the **body-model reference geometry** of every training sequence (the standing reference pose
  of the :class:`~core.physics.model.BodyModel` its Theta was fitted with), the training body
  mass and the anthropometric table (name, contact layout, segment mass fractions);
* the **provenance** of every training sequence: file, clip, frame range in the source clip,
  whether it is synthetic (made with the physical model) and how well its fit went;
* the k-NN settings of the inference (:class:`core.knn.LocalKNNRegressor`) and the distance
  scale that turns a query's distance to the training set into the normalised
  ``Result.knn_distance`` (1 = as far as a typical training sequence is from its nearest other
  training sequence).

Canonical frame of the Theta.  Every training sequence is rotated about Z so that its mean
medio-lateral hip axis points along +x (the subject walks / faces +y), translated so that the
pelvis starts above the origin, and shifted vertically so that the floor is at z = 0.  So the
``q0`` of every Theta starts at the origin facing +y and the contact floor is ``z0 = 0``.

Files
-----
A model is a **folder** with two files, plain data, never pickles:

``jointmodel.json``
    ``kind`` (``"MonoKineticsJointModel"``), ``version``, ``category`` and every scalar and
    string (settings, provenance, the motion model's metadata), plus an ``arrays`` table with the
    shape, dtype and SHA-256 of every array.
``jointmodel.npz``
    The arrays, read with ``allow_pickle=False``.

:meth:`JointModel.load` refuses another kind, a newer version, another category, a skeleton other
than :mod:`core.skeleton`'s, missing / extra / object arrays, arrays whose shape or checksum does
not match the JSON (tampered files) -- each with a :class:`~core.errors.ModelFileError` naming the
file and the array.  A model file from someone else is data: it cannot run code.
"""
from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import skeleton as sk
from .errors import (InvalidValueError, ModelFileError, MonoKineticsError, ShapeError,
                     UnknownJointError)
from .knn import LocalKNNRegressor
from .nrsfm.model import MODEL_KIND as NRSFM_KIND
from .nrsfm.model import MODEL_VERSION as NRSFM_VERSION
from .nrsfm.model import MotionModel
from .physics.fit import Theta, theta_size
from .physics.phases import CATEGORIES as PHYSICS_CATEGORIES

__all__ = [
    "JOINT_MODEL_KIND",
    "JOINT_MODEL_VERSION",
    "META_FILE",
    "ARRAYS_FILE",
    "PhaseLayout",
    "PHASE_LAYOUTS",
    "JointModel",
    "resolve_model_path",
    "vec",
    "unvec",
    "stature",
    "fractions_to_edges",
    "theta_layout",
]

PathLike = Union[str, Path]

JOINT_MODEL_KIND = "MonoKineticsJointModel"
JOINT_MODEL_VERSION = 1
META_FILE = "jointmodel.json"
ARRAYS_FILE = "jointmodel.npz"

#: Folder of the bundled models (``sample_data/models/<category>``).
MODELS_DIR = Path(__file__).resolve().parents[1] / "sample_data" / "models"

#: The arrays of a model file, in file order, with their dtype kind.
_ARRAY_NAMES = ("weights", "theta", "phase_edges", "durations", "fps", "clearance",
                "reference_poses", "nrsfm_mean", "nrsfm_components", "nrsfm_stds",
                "nrsfm_explained_variance_ratio")


# ----------------------------------------------------------------------------------------------
# small helpers
# ----------------------------------------------------------------------------------------------
def vec(weights: np.ndarray) -> np.ndarray:
    """``vec(D)``: the columns of ``D`` (..., b, k) stacked (column-major), shape (..., b k)."""
    w = np.asarray(weights, dtype=float)
    if w.ndim < 2:
        raise ShapeError(f"D must have shape (..., b, k), got {w.shape}")
    return np.swapaxes(w, -1, -2).reshape(w.shape[:-2] + (-1,))


def unvec(v: np.ndarray, n_bases: int, n_components: int) -> np.ndarray:
    """Inverse of :func:`vec`: (..., b k) -> (..., b, k)."""
    v = np.asarray(v, dtype=float)
    if v.shape[-1] != n_bases * n_components:
        raise ShapeError(f"vec(D) must have {n_bases * n_components} entries, got {v.shape[-1]}")
    return np.swapaxes(v.reshape(v.shape[:-1] + (n_components, n_bases)), -1, -2)


def stature(reference_pose: np.ndarray) -> float:
    """Standing height (m) of a canonical reference pose (21, 3) or of bone lengths (20,).

    From the lowest sole point (heel / toe joints) to the vertex, the vertex taken at
    ``neck + 2 (head - neck)`` as in :mod:`core.anthropometry` (the canonical head joint is the
    midpoint of C7 and the vertex).  Bone lengths are first laid out in the standing template
    (:func:`core.physics.model.template_pose`).
    """
    a = np.asarray(reference_pose, dtype=float)
    if a.shape == (len(sk.BONES),):
        from .physics.model import template_pose
        a = template_pose(a)
    if a.shape != (len(sk.JOINTS), 3):
        raise ShapeError(f"reference pose must have shape ({len(sk.JOINTS)}, 3) or bone lengths "
                         f"({len(sk.BONES)},), got {a.shape}")
    J = sk.JOINT_INDEX
    neck, head = a[J["neck"]], a[J["head"]]
    vertex = neck + 2.0 * (head - neck)
    sole = min(a[J[j], 2] for j in ("l_heel", "l_toe", "r_heel", "r_toe"))
    h = float(vertex[2] - sole)
    if not (np.isfinite(h) and h > 0):
        raise InvalidValueError(f"cannot measure the stature of this pose (got {h})")
    return h


def theta_layout(n_phases: int) -> Dict[str, Any]:
    """Index slices of a Theta vector (:meth:`core.physics.fit.Theta.to_vector` order: q0,
    qd0, per phase kappa / q_rest / damping over the 23 internal DOFs, kappa_v, d_v, d_h).

    Returns ``{"q0", "qd0", "kappa": [per phase], "q_rest": [...], "damping": [...],
    "contact": slice of the last three, "n"}``.
    """
    nd, ni, P = sk.N_DOF, sk.N_INTERNAL_DOF, int(n_phases)
    base = 2 * nd
    n = theta_size(P)
    return {"q0": slice(0, nd), "qd0": slice(nd, base),
            "kappa": [slice(base + 3 * ni * p, base + 3 * ni * p + ni) for p in range(P)],
            "q_rest": [slice(base + 3 * ni * p + ni, base + 3 * ni * p + 2 * ni)
                       for p in range(P)],
            "damping": [slice(base + 3 * ni * p + 2 * ni, base + 3 * ni * (p + 1))
                        for p in range(P)],
            "contact": slice(n - 3, n), "n": n}


def fractions_to_edges(fractions: np.ndarray, n_frames: int, min_frames: int = 2) -> np.ndarray:
    """Normalised edges ``[0, ..., 1]`` -> frame edges ``[0, ..., F]`` with every phase at least
    ``min_frames`` long."""
    fr = np.asarray(fractions, dtype=float)
    P = fr.size - 1
    if n_frames < P * min_frames:
        raise InvalidValueError(f"{n_frames} frames are too few for {P} phases of at least "
                                f"{min_frames} frames")
    e = np.round(fr * n_frames).astype(int)
    e[0], e[-1] = 0, n_frames
    for i in range(1, P):
        e[i] = max(e[i], e[i - 1] + min_frames)
    for i in range(P - 1, 0, -1):
        e[i] = min(e[i], e[i + 1] - min_frames)
    return e


def resolve_model_path(model: PathLike) -> Path:
    """The folder of a joint model given a bundled name (``"walking"``), a folder or a file.

    A bare name without a path separator that is not an existing path is looked up in
    ``sample_data/models``.  ``jointmodel.json`` / ``jointmodel.npz`` resolve to their folder.
    """
    p = Path(model)
    if not p.exists() and len(p.parts) == 1 and (MODELS_DIR / p).exists():
        p = MODELS_DIR / p
    if p.is_file() and p.name in (META_FILE, ARRAYS_FILE):
        p = p.parent
    return p


def _sha256(a: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(str(a.dtype.str).encode())
    h.update(str(tuple(a.shape)).encode())
    h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _skeleton_signature() -> Dict[str, Any]:
    return {"joints": list(sk.JOINTS), "bones": [list(b) for b in sk.BONES],
            "dof_names": list(sk.DOF_NAMES)}


def _jsonable(x: Any) -> Any:
    """NaN / inf -> None, numpy scalars -> Python (strict JSON)."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    return x


# ----------------------------------------------------------------------------------------------
# phase layouts
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PhaseLayout:
    """The fixed phase structure of a category (so Theta has a fixed size).

    Attributes
    ----------
    n_phases : int
    names : tuple of str
        One name per phase.
    default_edges : tuple of float
        Normalised phase edges ``[0, ..., 1]`` used when a sequence's own events cannot give
        exactly ``n_phases`` phases.
    rule : str
        How the boundaries of a training sequence are found (see :mod:`core.train`).
    """

    n_phases: int
    names: Tuple[str, ...]
    default_edges: Tuple[float, ...]
    rule: str

    def __post_init__(self) -> None:
        e = np.asarray(self.default_edges, dtype=float)
        if int(self.n_phases) < 1 or len(self.names) != self.n_phases or \
                e.shape != (self.n_phases + 1,):
            raise InvalidValueError(
                f"phase layout needs n_phases >= 1, one name per phase and n_phases + 1 edges; "
                f"got {self.n_phases}, {len(self.names)} names, {e.size} edges")
        if e[0] != 0.0 or e[-1] != 1.0 or np.any(np.diff(e) <= 0):
            raise InvalidValueError(f"default phase edges must rise strictly from 0 to 1, "
                                    f"got {e.tolist()}")
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "default_edges", tuple(float(x) for x in e))

    def to_dict(self) -> dict:
        return {"n_phases": self.n_phases, "names": list(self.names),
                "default_edges": list(self.default_edges), "rule": self.rule}

    @classmethod
    def from_dict(cls, d: dict) -> "PhaseLayout":
        return cls(int(d["n_phases"]), tuple(d["names"]), tuple(d["default_edges"]),
                   str(d.get("rule", "")))


#: Phase layouts of the two physics categories.  Walking: one gait cycle from a left foot
#: strike, the four classical phases (normative fractions of Perry's gait cycle as the default);
#: lifting: the descent to the lowest point and the rise.
PHASE_LAYOUTS: Dict[str, PhaseLayout] = {
    "walking": PhaseLayout(
        4, ("loading", "single_stance", "pre_swing", "swing"), (0.0, 0.12, 0.5, 0.62, 1.0),
        "gait events of the cycle (left strike, right off, right strike, left off; "
        "core.physics.phases.gait_events); normative fractions when they do not give 4 phases"),
    "lifting": PhaseLayout(
        2, ("descent", "rise"), (0.0, 0.5, 1.0),
        "boundary at the lowest point of the lift (core.analysis.segment_lifts bottom); "
        "the middle when no lift is found"),
}


# ----------------------------------------------------------------------------------------------
# the model
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class JointModel:
    """The joint space of one motion category (Eq. 12) plus everything inference needs.

    Attributes
    ----------
    category : str
        Motion category (``"walking"``, ``"lifting"``, or a user's own).
    physics_category : {"walking", "lifting"}
        Which Eq. 10 weights and Theta category the fits used (= ``category`` for the two
        paper categories).
    motion_model : MotionModel
        The category's NRSfM base poses; its ``n_bases`` is the fixed ``b`` of every ``D_k``.
    weights : ndarray, shape (N, b, k)
        ``D_k`` of every training sequence (Eq. 11).
    theta : ndarray, shape (N, n_theta)
        ``Theta_k`` as :meth:`core.physics.fit.Theta.to_vector` (``n_theta = theta_size(P)``),
        in the canonical frame (see the module doc: floor at z = 0, start at the origin).
    phase_edges : ndarray, shape (N, P + 1)
        Normalised phase edges of every sequence, ``[0, ..., 1]``.
    durations : ndarray, shape (N,)
        Sequence durations, s (``frames / fps``).
    fps : ndarray, shape (N,)
        Frame rates of the sequences, Hz.
    clearance : ndarray, shape (N,)
        Height of the lowest contact point above the floor at ``q0`` (m; negative = pressed
        into the floor), used to place a new body on the floor.
    reference_poses : ndarray, shape (N, 21, 3)
        Reference (standing) pose of the body model of every sequence (canonical joints, m).
    phases : PhaseLayout
    sequences : tuple of dict
        Provenance per sequence: ``clip``, ``file``, ``source``, ``frames`` ([start, stop) in the
        source clip), ``synthetic`` (bool), ``technique``, ``fit`` (diagnostics), ...
    body_mass : float
        Body mass of the training fits, kg.
    anthropometry : dict
        ``table``, ``contact`` layout, ``segment_mass_fractions`` (13, SEGMENTS order).
    knn : dict
        ``n_neighbors``, ``weights``, ``local``, ``ridge`` of the regressor, ``dct_rows``
        (rows of ``D`` in the k-NN features, :meth:`features`; None: all), ``distance_scale``
        (median leave-one-out nearest-neighbour distance of the training set, raw units) and
        ``warn_distance`` (normalised distance above which inference warns).
    simulation : dict
        Integrator settings of the fits (``rtol``, ``atol``, ``max_step``); inference uses them.
    training : dict
        Settings, per-sequence times, total time, excluded sequences, software versions.
    """

    category: str
    physics_category: str
    motion_model: MotionModel
    weights: np.ndarray
    theta: np.ndarray
    phase_edges: np.ndarray
    durations: np.ndarray
    fps: np.ndarray
    clearance: np.ndarray
    reference_poses: np.ndarray
    phases: PhaseLayout
    sequences: Tuple[dict, ...]
    body_mass: float = 75.0
    anthropometry: Dict[str, Any] = field(default_factory=dict)
    knn: Dict[str, Any] = field(default_factory=dict)
    simulation: Dict[str, Any] = field(default_factory=dict)
    training: Dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.motion_model, MotionModel):
            raise InvalidValueError("motion_model must be a core.nrsfm.MotionModel")
        if not self.category or not isinstance(self.category, str):
            raise InvalidValueError("a joint model needs a category name")
        if self.physics_category not in PHYSICS_CATEGORIES:
            raise InvalidValueError(f"physics_category must be one of {PHYSICS_CATEGORIES}, "
                                    f"got {self.physics_category!r}")
        missing = [j for j in sk.JOINTS if j not in self.motion_model.joints]
        if missing:
            raise UnknownJointError("the joint model's motion model must have every canonical "
                                    "joint (the simulation needs all bone lengths)",
                                    joint=missing[0])
        P = int(self.phases.n_phases)
        b, k = self.motion_model.n_bases, self.motion_model.n_components
        arrays = {name: np.array(getattr(self, name), dtype=float) for name in
                  ("weights", "theta", "phase_edges", "durations", "fps", "clearance",
                   "reference_poses")}
        N = arrays["theta"].shape[0] if arrays["theta"].ndim == 2 else -1
        want = {"weights": (N, b, k), "theta": (N, theta_size(P)), "phase_edges": (N, P + 1),
                "durations": (N,), "fps": (N,), "clearance": (N,),
                "reference_poses": (N, len(sk.JOINTS), 3)}
        if N < 1:
            raise ShapeError(f"theta must have shape (N >= 1, {theta_size(P)}), "
                             f"got {arrays['theta'].shape}")
        for name, shape in want.items():
            a = arrays[name]
            if a.shape != shape:
                raise ShapeError(f"JointModel.{name} must have shape {shape}, got {a.shape}",
                                 joint=None)
            if not np.isfinite(a).all():
                row = int(np.argwhere(~np.isfinite(a))[0][0])
                raise InvalidValueError(f"JointModel.{name} has NaN/inf (training sequence "
                                        f"{row})")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        e = self.phase_edges
        bad = (np.abs(e[:, 0]) > 1e-12) | (np.abs(e[:, -1] - 1) > 1e-12) | \
            np.any(np.diff(e, axis=1) <= 0, axis=1)
        if bad.any():
            raise InvalidValueError(f"phase_edges of training sequence {int(np.argmax(bad))} "
                                    "must rise strictly from 0 to 1")
        for name in ("durations", "fps"):
            if np.any(getattr(self, name) <= 0):
                raise InvalidValueError(f"JointModel.{name} must be positive")
        for i, row in enumerate(self.theta):
            try:
                Theta.from_vector(row, P, self.physics_category)
            except MonoKineticsError as exc:
                raise InvalidValueError(f"Theta of training sequence {i} is invalid: "
                                        f"{exc.message}", joint=exc.joint) from None
        if len(self.sequences) != N:
            raise ShapeError(f"{len(self.sequences)} provenance entries for {N} sequences")
        if not (np.isfinite(self.body_mass) and self.body_mass > 0):
            raise InvalidValueError(f"body_mass must be positive, got {self.body_mass}")
        object.__setattr__(self, "sequences", tuple(dict(s) for s in self.sequences))
        object.__setattr__(self, "body_mass", float(self.body_mass))
        knn = {"n_neighbors": 3, "weights": "distance", "local": "mean", "ridge": 0.1,
               "distance_scale": 1.0, "warn_distance": 3.0, "dct_rows": None}
        knn.update(self.knn)
        rows = knn["dct_rows"]
        if rows is not None and not (isinstance(rows, (int, np.integer)) and
                                     1 <= int(rows) <= self.motion_model.n_bases):
            raise InvalidValueError(f"knn dct_rows must be None or an integer in 1 .. "
                                    f"{self.motion_model.n_bases}, got {rows!r}")
        object.__setattr__(self, "knn", knn)
        sim = {"rtol": 1e-4, "atol": 1e-6, "max_step": 0.01}
        sim.update(self.simulation)
        object.__setattr__(self, "simulation", sim)

    # -- sizes -----------------------------------------------------------------------------------
    @property
    def n_sequences(self) -> int:
        return int(self.theta.shape[0])

    @property
    def n_phases(self) -> int:
        return int(self.phases.n_phases)

    @property
    def n_bases(self) -> int:
        return self.motion_model.n_bases

    @property
    def n_components(self) -> int:
        return self.motion_model.n_components

    @property
    def theta_size(self) -> int:
        return theta_size(self.n_phases)

    @property
    def synthetic(self) -> np.ndarray:
        """(N,) bool: which training sequences are synthetic."""
        return np.array([bool(s.get("synthetic", False)) for s in self.sequences])

    @property
    def clips(self) -> Tuple[str, ...]:
        """The source clip of every sequence (the real clip a synthetic one derives from)."""
        return tuple(str(s.get("derived_from") or s.get("clip", "")) for s in self.sequences)

    @property
    def statures(self) -> np.ndarray:
        """(N,) standing height of every training body model, m (:func:`stature`)."""
        return np.array([stature(p) for p in self.reference_poses])

    # -- joint space -----------------------------------------------------------------------------
    def features(self, weights: Optional[np.ndarray] = None) -> np.ndarray:
        """The k-NN features ``vec(D)`` of the training set (N, b k), or of given weights (b, k)
        -> (1, b k), with ``D`` in the paper's convention.

        The paper's base poses are orthonormal PCA directions, so its ``D`` is in metres; this
        project's ``Q_l`` are scaled by their standard deviations ``sigma_l`` (the NRSfM ridge
        needs that), so ``D`` is converted back: ``D diag(sigma)``.  Then the Euclidean distance
        of two feature vectors is the RMS difference of the two pose trajectories (over the
        normalised clip time, up to the constant ``sqrt(f)`` of the DCT scaling) -- a badly
        determined low-variance coefficient cannot dominate it.

        ``knn["dct_rows"]`` = m (beyond the paper): only the first m rows of ``D``, the m
        slowest trajectory (DCT) components -- m = 1 is the clip's mean pose in the base-pose
        coefficients.  Track noise corrupts the NRSfM's faster components most, so the
        neighbours stay put under noise (docs/evaluation.md); None: all b rows (the paper's
        ``vec(D)``).
        """
        sig = self.motion_model.stds
        rows = self.knn.get("dct_rows")
        rows = self.n_bases if rows is None else int(rows)
        if weights is None:
            return vec((self.weights * sig)[:, :rows])
        w = np.asarray(weights, dtype=float)
        if w.shape != (self.n_bases, self.n_components):
            raise ShapeError(f"D must have shape ({self.n_bases}, {self.n_components}), "
                             f"got {w.shape}")
        return vec((w * sig)[:rows])[None]

    def joint_vectors(self) -> np.ndarray:
        """The joint-space vectors ``v_k = [vec(D_k); Theta_k]`` (N, b k + n_theta), Eq. 12
        (``D`` as stored, in this project's standard-deviation units)."""
        return np.concatenate([vec(self.weights), self.theta], axis=1)

    def thetas(self) -> List[Theta]:
        """Every ``Theta_k`` as a :class:`~core.physics.fit.Theta`."""
        return [self.theta_of(i) for i in range(self.n_sequences)]

    def theta_of(self, i: int) -> Theta:
        return Theta.from_vector(self.theta[int(i)], self.n_phases, self.physics_category)

    def regressor(self, n_neighbors: Optional[int] = None, **kw) -> LocalKNNRegressor:
        """The k-NN regressor from ``vec(D)`` to the rows of :meth:`targets`, fitted.

        Distances are plain Euclidean in :meth:`features` (no per-feature standardisation, which
        would blow the high, nearly empty DCT frequencies up to the weight of the motion
        itself).
        """
        k = int(n_neighbors if n_neighbors is not None else self.knn["n_neighbors"])
        opts = dict(weights=self.knn["weights"], local=self.knn["local"],
                    ridge=float(self.knn["ridge"]), standardize=False)
        opts.update(kw)
        return LocalKNNRegressor(n_neighbors=k, **opts).fit(self.features(), self.targets())

    def targets(self) -> np.ndarray:
        """Regression targets per sequence (N, n_theta + P + 3): Theta, the inner normalised
        phase edges (P - 1), duration, clearance, stature."""
        return np.concatenate([self.theta, self.phase_edges[:, 1:-1],
                               self.durations[:, None], self.clearance[:, None],
                               self.statures[:, None]], axis=1)

    def split_targets(self, y: np.ndarray) -> Dict[str, np.ndarray]:
        """Inverse of :meth:`targets` for one row."""
        y = np.asarray(y, dtype=float).reshape(-1)
        n, P = self.theta_size, self.n_phases
        return {"theta": y[:n], "phase_edges": np.concatenate([[0.0], y[n:n + P - 1], [1.0]]),
                "duration": float(y[n + P - 1]), "clearance": float(y[n + P]),
                "stature": float(y[n + P + 1])}

    def loo_distances(self) -> np.ndarray:
        """Leave-one-out nearest-neighbour distance of every training sequence (raw units);
        synthetic variants of the same real clip are not counted as neighbours."""
        X = self.features()
        d = np.sqrt(((X[:, None] - X[None]) ** 2).sum(-1))
        clips = np.array(self.clips)
        same = clips[:, None] == clips[None, :]
        d[same] = np.inf
        out = d.min(axis=1)
        if not np.isfinite(out).any():
            return np.full(len(X), np.nan)
        return out

    def with_distance_scale(self) -> "JointModel":
        """This model with ``knn["distance_scale"]`` (median leave-one-out nearest-neighbour
        distance of the training set, in :meth:`features`) and ``knn["warn_distance"]`` (1.5 x
        the largest normalised leave-one-out distance, at least 2) set."""
        loo = self.loo_distances()
        fin = loo[np.isfinite(loo)]
        if fin.size:
            scale = float(np.median(fin))
        else:
            norms = np.linalg.norm(self.features(), axis=1)
            scale = float(np.median(norms)) if np.any(norms > 0) else 1.0
        scale = scale if scale > 0 else 1.0
        warn = max(2.0, 1.5 * float(fin.max() / scale)) if fin.size else 3.0
        knn = dict(self.knn)
        knn.update(distance_scale=scale, warn_distance=warn,
                   loo_normalised_distances=[None if not np.isfinite(x) else float(x / scale)
                                             for x in loo])
        return replace(self, knn=knn)

    def with_knn_rows(self, rows: Optional[int]) -> "JointModel":
        """This model with ``knn["dct_rows"] = rows`` (:meth:`features`) and its distance scale
        recomputed for those features."""
        if rows == self.knn.get("dct_rows"):
            return self
        return replace(self, knn=dict(self.knn, dct_rows=rows)).with_distance_scale()

    def select(self, indices: Sequence[int]) -> "JointModel":
        """A model with only the given training sequences (same motion model)."""
        idx = np.asarray(list(indices), dtype=int)
        if idx.size < 1:
            raise InvalidValueError("a joint model needs at least one training sequence")
        return replace(self, weights=self.weights[idx], theta=self.theta[idx],
                       phase_edges=self.phase_edges[idx], durations=self.durations[idx],
                       fps=self.fps[idx], clearance=self.clearance[idx],
                       reference_poses=self.reference_poses[idx],
                       sequences=tuple(self.sequences[i] for i in idx))

    def without_clips(self, clips: Sequence[str]) -> "JointModel":
        """The joint space without every sequence of (or derived from) the given clips.

        The motion model (PCA) is kept; :func:`core.train.leave_out` also refits it.
        """
        drop = set(clips)
        keep = [i for i, c in enumerate(self.clips) if c not in drop]
        if not keep:
            raise InvalidValueError(f"leaving out {sorted(drop)} leaves no training sequence")
        return self.select(keep)

    # -- files -----------------------------------------------------------------------------------
    def _arrays(self) -> Dict[str, np.ndarray]:
        m = self.motion_model
        return {"weights": self.weights, "theta": self.theta, "phase_edges": self.phase_edges,
                "durations": self.durations, "fps": self.fps, "clearance": self.clearance,
                "reference_poses": self.reference_poses, "nrsfm_mean": m.mean,
                "nrsfm_components": m.components, "nrsfm_stds": m.stds,
                "nrsfm_explained_variance_ratio": m.explained_variance_ratio}

    def save(self, path: PathLike) -> Path:
        """Write the model folder ``path`` (``jointmodel.json`` + ``jointmodel.npz``)."""
        folder = Path(path)
        if folder.suffix in (".json", ".npz"):
            folder = folder.parent
        folder.mkdir(parents=True, exist_ok=True)
        arrays = {k: np.ascontiguousarray(v, dtype=float) for k, v in self._arrays().items()}
        m = self.motion_model
        meta = {
            "kind": JOINT_MODEL_KIND, "version": JOINT_MODEL_VERSION,
            "category": self.category, "physics_category": self.physics_category,
            "n_sequences": self.n_sequences, "theta_size": self.theta_size,
            "vec": "column-major (columns of D stacked), Eq. 12",
            "skeleton": _skeleton_signature(),
            "phases": self.phases.to_dict(),
            "body_mass_kg": self.body_mass,
            "anthropometry": self.anthropometry,
            "knn": self.knn, "simulation": self.simulation,
            "motion_model": {"kind": NRSFM_KIND, "version": NRSFM_VERSION,
                             "category": m.category, "joints": list(m.joints),
                             "n_bases": m.n_bases, "ridge": m.ridge,
                             "ridge_noise": m.ridge_noise,
                             "bases_per_second": m.bases_per_second, "heading": m.heading,
                             "size_normalised": m.size_normalised,
                             "reference_size": m.reference_size, "fps": m.fps,
                             "sources": list(m.sources), "notes": m.notes},
            "sequences": list(self.sequences),
            "training": self.training,
            "arrays": {k: {"shape": list(v.shape), "dtype": v.dtype.str, "sha256": _sha256(v)}
                       for k, v in arrays.items()},
        }
        text = json.dumps(_jsonable(meta), indent=1, allow_nan=False)
        np.savez_compressed(folder / ARRAYS_FILE, **arrays)
        (folder / META_FILE).write_text(text + "\n", encoding="utf-8")
        return folder

    @classmethod
    def load(cls, path: PathLike, category: Optional[str] = None) -> "JointModel":
        """Read a model folder (or its ``jointmodel.json``), or a bundled model by name.

        Parameters
        ----------
        path : str or Path
            The folder, one of its two files, or a bundled name (``"walking"``, ``"lifting"``).
        category : str, optional
            When given, the model must be of this category.

        Raises
        ------
        ModelFileError
            Missing or unreadable files, not a joint model, a newer version, wrong category or
            skeleton, missing / extra / object arrays, shape or checksum mismatch (the array is
            named), inconsistent contents.
        """
        folder = resolve_model_path(path)
        meta_path, arr_path = folder / META_FILE, folder / ARRAYS_FILE
        if not folder.exists():
            raise ModelFileError("joint model not found (expected a folder with "
                                 f"{META_FILE} and {ARRAYS_FILE}, or a bundled name such as "
                                 "'walking')", path=folder)
        if not meta_path.is_file():
            raise ModelFileError(f"no {META_FILE}; not a MonoKinetics joint model", path=folder)
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ModelFileError(f"not valid JSON ({exc})", path=meta_path) from None
        if not isinstance(meta, dict) or meta.get("kind") != JOINT_MODEL_KIND:
            kind = meta.get("kind") if isinstance(meta, dict) else type(meta).__name__
            raise ModelFileError(f"holds a {kind!r}, expected {JOINT_MODEL_KIND!r}",
                                 path=meta_path)
        version = meta.get("version")
        if not isinstance(version, int) or isinstance(version, bool):
            raise ModelFileError(f"version {version!r} is not an integer", path=meta_path)
        if version > JOINT_MODEL_VERSION:
            raise ModelFileError(
                f"joint model version {version} was written by a newer MonoKinetics; this one "
                f"reads versions up to {JOINT_MODEL_VERSION}: update MonoKinetics or retrain "
                "the model", path=meta_path)
        if version < 1:
            raise ModelFileError(f"joint model version {version} is not supported",
                                 path=meta_path)
        if category is not None and meta.get("category") != category:
            raise ModelFileError(f"model is for category {meta.get('category')!r}, expected "
                                 f"{category!r}", path=meta_path)
        if meta.get("skeleton") != _skeleton_signature():
            raise ModelFileError("the model's skeleton (joints, bones, DOFs) differs from "
                                 "core.skeleton; retrain it with this MonoKinetics",
                                 path=meta_path)
        table = meta.get("arrays")
        if not isinstance(table, dict):
            raise ModelFileError("no 'arrays' table", path=meta_path)
        arrays = _read_arrays(arr_path, table)
        try:
            mm = meta["motion_model"]
            motion = MotionModel(
                category=str(mm["category"]), joints=tuple(mm["joints"]),
                mean=arrays["nrsfm_mean"], components=arrays["nrsfm_components"],
                stds=arrays["nrsfm_stds"],
                explained_variance_ratio=arrays["nrsfm_explained_variance_ratio"],
                n_bases=int(mm["n_bases"]), ridge=float(mm["ridge"]),
                ridge_noise=float(mm.get("ridge_noise", 0.0)),
                bases_per_second=float(mm.get("bases_per_second", 0.0)),
                heading=str(mm["heading"]), size_normalised=bool(mm["size_normalised"]),
                reference_size=float(mm["reference_size"]), fps=float(mm["fps"]),
                sources=tuple(mm.get("sources", ())), notes=dict(mm.get("notes") or {}))
            return cls(
                category=str(meta["category"]), physics_category=str(meta["physics_category"]),
                motion_model=motion, weights=arrays["weights"], theta=arrays["theta"],
                phase_edges=arrays["phase_edges"], durations=arrays["durations"],
                fps=arrays["fps"], clearance=arrays["clearance"],
                reference_poses=arrays["reference_poses"],
                phases=PhaseLayout.from_dict(meta["phases"]),
                sequences=tuple(meta["sequences"]), body_mass=float(meta["body_mass_kg"]),
                anthropometry=dict(meta.get("anthropometry") or {}),
                knn=dict(meta.get("knn") or {}), simulation=dict(meta.get("simulation") or {}),
                training=dict(meta.get("training") or {}))
        except KeyError as exc:
            raise ModelFileError(f"model file lacks entry {exc}", path=meta_path) from None
        except MonoKineticsError as exc:
            raise ModelFileError(f"inconsistent model file: {exc}", path=folder,
                                 joint=exc.joint) from None
        except (TypeError, ValueError) as exc:
            raise ModelFileError(f"malformed model file ({exc})", path=meta_path) from None


def _read_arrays(path: Path, table: Dict[str, Any]) -> Dict[str, np.ndarray]:
    if not path.is_file():
        raise ModelFileError("array file missing", path=path)
    expected = set(_ARRAY_NAMES)
    listed = set(table)
    if listed != expected:
        extra = sorted(listed - expected)
        lack = sorted(expected - listed)
        raise ModelFileError(f"the arrays table lists {extra or lack} "
                             f"({'unexpected' if extra else 'missing'})", path=path.parent /
                             META_FILE)
    out: Dict[str, np.ndarray] = {}
    try:
        with np.load(path, allow_pickle=False) as z:
            files = set(z.files)
            if files != expected:
                extra, lack = sorted(files - expected), sorted(expected - files)
                what = (f"unexpected array(s) {extra}" if extra else f"missing array(s) {lack}")
                raise ModelFileError(what, path=path)
            for name in _ARRAY_NAMES:
                try:
                    a = z[name]
                except ValueError as exc:  # object arrays need pickles: refused
                    raise ModelFileError(f"array '{name}' cannot be read without pickles "
                                         f"({exc}); refused", path=path) from None
                info = table[name]
                if not isinstance(info, dict):
                    raise ModelFileError(f"array '{name}': malformed entry in the arrays table",
                                         path=path)
                if a.dtype.kind != "f":
                    raise ModelFileError(f"array '{name}' has dtype {a.dtype}, expected float",
                                         path=path)
                if list(a.shape) != list(info.get("shape", [])):
                    raise ModelFileError(f"array '{name}' has shape {tuple(a.shape)}, the model "
                                         f"says {tuple(info.get('shape', []))}", path=path)
                if _sha256(a) != info.get("sha256"):
                    raise ModelFileError(f"array '{name}' does not match its SHA-256 checksum in "
                                         f"{META_FILE}: the file was modified after training",
                                         path=path)
                out[name] = a
    except ModelFileError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ModelFileError(f"not a readable .npz file ({exc})", path=path) from None
    return out
