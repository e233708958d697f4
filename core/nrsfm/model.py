"""Per-category motion model of Sec. 3: PCA base poses ``Q_0..Q_k`` (Eq. 2-3) and Eq. (11).

Training poses and the model frame
----------------------------------
Every training frame is brought into the *model frame* before the PCA (:func:`canonical_poses`):

1. **Centred per frame** on the mean of the model's joints (the paper centres every 2D pose on
   its mean, Sec. 3; centring the 3D pose the same way keeps ``W = K S`` consistent and makes the
   per-frame translation drop out).  So every pose and every base pose has zero joint mean.
2. **Heading-aligned**: rotated about the vertical (Z) so that the pelvis' lateral vector
   ``r_hip - l_hip`` (or ``r_shoulder - l_shoulder`` when the hips are missing) points along +x.
   The model frame is then x = subject's right, y = forward, z = up (as ``core.skeleton``).
   ``heading="frame"`` aligns each frame (pelvis yaw is absorbed by the per-frame camera),
   ``heading="sequence"`` rotates a whole sequence by its mean heading (pelvis yaw stays in the
   shapes).  Lean, bending and tilt stay in the shapes: only the vertical axis is used.
3. **Size normalised** (optional, ``normalise_size=True`` by default): each training sequence is
   scaled so that its skeleton size (sum of the mean bone lengths over the model's bones) equals
   the training set's mean.  Weak perspective cannot observe absolute size, so reconstructions
   come out at the training set's mean body size; normalising stops the PCA from spending a base
   pose on body size.  ``reference_size`` (m) is stored in the model.

Base poses
----------
``Q_0`` is the mean pose; ``Q_1..Q_k`` are the first ``k`` principal directions **scaled by their
standard deviations** (``Q_l = sigma_l u_l``), so that the coefficients ``alpha`` of training
poses have unit variance and a ridge on ``D`` is a standard-normal prior on them.  A pose is
``S_i = Q_0 + sum_l alpha_il Q_l`` (Eq. 2) with the coefficient of ``Q_0`` fixed to 1, and the
coefficients follow ``alpha = B D`` (Eq. 5), so ``D`` is ``b x k`` (Q_0 is not weighted).

Eq. (11): for a known 3D sequence ``D = B^+ (S~ - 1 vec(Q_0)^T) Q~^+``
(:meth:`MotionModel.weights`).

Model files
-----------
``.npz`` holding arrays and one JSON ``meta`` string, read with ``allow_pickle=False``: a model file
from someone else cannot run code.  ``meta`` has ``kind="NRSfMModel"``, ``version`` and the
``category``; :meth:`MotionModel.load` refuses other kinds, versions or categories with
:class:`~core.errors.ModelFileError`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Iterable, Optional, Sequence, Tuple, Union

import numpy as np

from ..errors import InvalidValueError, ModelFileError, ShapeError, UnknownJointError
from ..skeleton import JOINT_INDEX, bone_index_pairs
from ..types import Motion3D
from .basis import dct_basis

__all__ = [
    "MODEL_KIND",
    "MODEL_VERSION",
    "MotionModel",
    "canonical_poses",
    "fit_motion_model",
    "common_joints",
]

MODEL_KIND = "NRSfMModel"
MODEL_VERSION = 1

PathLike = Union[str, Path]


# ----------------------------------------------------------------------------------------------
# Training poses -> model frame
# ----------------------------------------------------------------------------------------------
def _lateral_pair(joints: Sequence[str]) -> Tuple[int, int]:
    for left, right in (("l_hip", "r_hip"), ("l_shoulder", "r_shoulder")):
        if left in joints and right in joints:
            return joints.index(left), joints.index(right)
    raise UnknownJointError(
        "heading alignment needs l_hip and r_hip (or l_shoulder and r_shoulder)")


def _yaw_rotations(lateral: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations about Z that turn each (N, 3) lateral vector onto +x."""
    yaw = np.arctan2(lateral[:, 1], lateral[:, 0])
    c, s = np.cos(-yaw), np.sin(-yaw)
    rot = np.zeros((len(yaw), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1] = c, -s
    rot[:, 1, 0], rot[:, 1, 1] = s, c
    rot[:, 2, 2] = 1.0
    return rot


def skeleton_size(poses: np.ndarray, joints: Sequence[str]) -> float:
    """Sum of the mean bone lengths (m) of ``poses`` (F, J, 3) over the bones within ``joints``.

    NaN frames are ignored; raises :class:`InvalidValueError` when no bone can be measured.
    """
    pairs = bone_index_pairs(joints)
    if not pairs:
        raise InvalidValueError("no canonical bone joins two of the model's joints")
    p, c = np.array(pairs).T
    lengths = np.linalg.norm(poses[:, c] - poses[:, p], axis=2)  # (F, n_bones)
    mean = np.nanmean(lengths, axis=0) if np.isfinite(lengths).any() else np.full(len(p), np.nan)
    total = float(np.sum(mean))
    if not np.isfinite(total) or total <= 0:
        raise InvalidValueError("cannot measure the skeleton size (all frames NaN or zero)")
    return total


def canonical_poses(positions: np.ndarray, joints: Sequence[str], *,
                    heading: str = "frame") -> np.ndarray:
    """Bring (F, J, 3) joint positions (metres, Z up) into the model frame (see module doc).

    Centres every frame on the mean of its joints and rotates it about Z so the lateral
    (left -> right hip) vector points along +x.  Frames with NaN stay NaN.

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
    joints : sequence of str
        Canonical names of the J columns.
    heading : {"frame", "sequence", "none"}
        Align each frame, the whole sequence by its mean heading, or not at all.

    Returns
    -------
    ndarray, shape (F, J, 3)
    """
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 3 or pos.shape[2] != 3 or pos.shape[1] != len(joints):
        raise ShapeError(f"positions must have shape (F, {len(joints)}, 3), got {pos.shape}")
    centred = pos - pos.mean(axis=1, keepdims=True)
    if heading == "none":
        return centred
    li, ri = _lateral_pair(list(joints))
    lateral = centred[:, ri] - centred[:, li]
    lateral[:, 2] = 0.0
    if heading == "sequence":
        unit = lateral / np.linalg.norm(lateral, axis=1, keepdims=True)
        mean = np.nanmean(unit, axis=0)
        lateral = np.broadcast_to(mean, lateral.shape).copy()
    elif heading != "frame":
        raise InvalidValueError(f"heading must be 'frame', 'sequence' or 'none', got {heading!r}")
    bad = ~np.isfinite(lateral).all(axis=1)
    lateral[bad] = (1.0, 0.0, 0.0)
    rot = _yaw_rotations(lateral)
    out = np.einsum("fab,fjb->fja", rot, centred)
    out[bad] = np.nan
    return out


def common_joints(motions: Iterable[Motion3D]) -> Tuple[str, ...]:
    """Canonical joints present (not all-NaN) in every motion, in canonical order."""
    sets = []
    for m in motions:
        have = [j for i, j in enumerate(m.joints) if np.isfinite(m.positions[:, i]).any()]
        sets.append(set(have))
    if not sets:
        raise InvalidValueError("no training motions given")
    both = set.intersection(*sets)
    return tuple(sorted(both, key=JOINT_INDEX.__getitem__))


# ----------------------------------------------------------------------------------------------
# The model
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MotionModel:
    """PCA base poses of one motion category plus the settings of the DCT trajectory model.

    Attributes
    ----------
    category : str
        Motion category (e.g. ``"walking"``, ``"lifting"``).
    joints : tuple of str
        Canonical joints of the model, in canonical order (J of them).
    mean : ndarray, shape (J, 3)
        ``Q_0``, the mean pose in the model frame (metres, zero joint mean).
    components : ndarray, shape (k, J, 3)
        ``Q_1..Q_k``, principal directions scaled by their standard deviations (metres).
    stds : ndarray, shape (k,)
        Standard deviation of the training coefficients along each direction (metres).
    explained_variance_ratio : ndarray, shape (k,)
        Fraction of the training pose variance each base pose explains.
    n_bases : int
        Default number ``b`` of DCT trajectory bases (when ``bases_per_second`` is 0).
    bases_per_second : float
        When > 0, ``b`` grows with the clip: ``b = round(bases_per_second * duration)`` (at
        least 2, at most the number of frames; :meth:`n_bases_for`), so long clips with many motion
        cycles keep the temporal resolution of the training validation.  ``D`` then has a
        clip-dependent number of rows.  0 (default) keeps ``b = n_bases`` for every clip (the
        paper's fixed-size ``D``).
    ridge : float
        Default ridge weight ``lambda`` of the solver (see :mod:`core.nrsfm.solver`).
    ridge_noise : float
        ``c`` of the adaptive ridge ``lambda + c r^2`` (``r^2`` the mean squared normalised
        reprojection residual, which grows with the 2D noise): the more the tracks disagree
        with the model, the stronger the prior.  An empirical-Bayes rule (the Bayesian value for
        i.i.d. noise would be ``c = 1/2``); the default 0 keeps ``lambda`` fixed.
    heading : str
        Heading alignment used in training (see :func:`canonical_poses`).
    size_normalised : bool
        Whether training sequences were scaled to ``reference_size``.
    reference_size : float
        Mean skeleton size of the training set (sum of mean bone lengths, metres).
    fps : float
        Frame rate of the training motions (Hz), for information.
    sources : tuple of str
        The training files (provenance).
    notes : dict
        JSON-serialisable extra metadata (validation curve, licences, ...).
    """

    category: str
    joints: Tuple[str, ...]
    mean: np.ndarray
    components: np.ndarray
    stds: np.ndarray
    explained_variance_ratio: np.ndarray
    n_bases: int
    ridge: float = 0.1
    ridge_noise: float = 0.0
    bases_per_second: float = 0.0
    heading: str = "frame"
    size_normalised: bool = True
    reference_size: float = float("nan")
    fps: float = float("nan")
    sources: Tuple[str, ...] = ()
    notes: Dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean, dtype=float)
        comps = np.asarray(self.components, dtype=float)
        J = len(self.joints)
        if mean.shape != (J, 3):
            raise ShapeError(f"mean pose must have shape ({J}, 3), got {mean.shape}")
        if comps.ndim != 3 or comps.shape[1:] != (J, 3):
            raise ShapeError(f"components must have shape (k, {J}, 3), got {comps.shape}")
        if comps.shape[0] < 1:
            raise InvalidValueError("a motion model needs at least one base pose besides Q_0")
        k = comps.shape[0]
        stds = np.asarray(self.stds, dtype=float).reshape(-1)
        evr = np.asarray(self.explained_variance_ratio, dtype=float).reshape(-1)
        if stds.shape != (k,) or evr.shape != (k,):
            raise ShapeError(f"stds and explained_variance_ratio must have shape ({k},)")
        for name in self.joints:
            if name not in JOINT_INDEX:
                raise UnknownJointError("not a canonical joint", joint=name)
        if int(self.n_bases) < 1:
            raise InvalidValueError(f"n_bases must be >= 1, got {self.n_bases}")
        if not (np.isfinite(self.ridge) and self.ridge >= 0):
            raise InvalidValueError(f"ridge must be >= 0, got {self.ridge}")
        if not (np.isfinite(self.ridge_noise) and self.ridge_noise >= 0):
            raise InvalidValueError(f"ridge_noise must be >= 0, got {self.ridge_noise}")
        if not (np.isfinite(self.bases_per_second) and self.bases_per_second >= 0):
            raise InvalidValueError(
                f"bases_per_second must be >= 0, got {self.bases_per_second}")
        if not (np.isfinite(mean).all() and np.isfinite(comps).all()):
            raise InvalidValueError("model arrays contain NaN/inf")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "components", comps)
        object.__setattr__(self, "stds", stds)
        object.__setattr__(self, "explained_variance_ratio", evr)
        object.__setattr__(self, "joints", tuple(self.joints))
        object.__setattr__(self, "n_bases", int(self.n_bases))
        object.__setattr__(self, "ridge", float(self.ridge))
        object.__setattr__(self, "ridge_noise", float(self.ridge_noise))
        object.__setattr__(self, "bases_per_second", float(self.bases_per_second))
        object.__setattr__(self, "sources", tuple(self.sources))

    # -- sizes ---------------------------------------------------------------------------------
    @property
    def n_components(self) -> int:
        """``k``, the number of weighted base poses (``Q_0`` not counted)."""
        return self.components.shape[0]

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def q_tilde(self) -> np.ndarray:
        """``Q~``: the base poses Q_1..Q_k as rows, shape (k, 3J) (pose flattened joint-major)."""
        return self.components.reshape(self.n_components, -1)

    def n_bases_for(self, n_frames: int, fps: Optional[float] = None) -> int:
        """``b`` for a clip of ``n_frames`` at ``fps`` (default: the model's fps).

        ``n_bases`` when ``bases_per_second`` is 0; else ``round(bases_per_second * duration)``
        but at least 2 and at most ``n_frames``.
        """
        if self.bases_per_second <= 0:
            return self.n_bases
        rate = self.fps if fps is None else float(fps)
        if not (np.isfinite(rate) and rate > 0):
            raise InvalidValueError("bases_per_second needs the clip's fps")
        b = int(round(self.bases_per_second * n_frames / rate))
        return max(2, min(b, int(n_frames)))

    def basis(self, n_frames: int, n_bases: Optional[int] = None,
              fps: Optional[float] = None) -> np.ndarray:
        """DCT basis ``B`` (n_frames, b) (see :func:`core.nrsfm.basis.dct_basis`)."""
        b = self.n_bases_for(n_frames, fps) if n_bases is None else n_bases
        return dct_basis(n_frames, b)

    def truncated(self, n_components: int) -> "MotionModel":
        """The same model keeping only the first ``n_components`` base poses."""
        k = int(n_components)
        if not 1 <= k <= self.n_components:
            raise InvalidValueError(f"n_components must be in 1..{self.n_components}, got {k}")
        return _replace(self, components=self.components[:k], stds=self.stds[:k],
                        explained_variance_ratio=self.explained_variance_ratio[:k])

    def with_settings(self, **changes: Any) -> "MotionModel":
        """A copy with other defaults (``n_bases``, ``ridge``, ``notes``...)."""
        return _replace(self, **changes)

    # -- poses <-> coefficients (Eq. 2-3, 11) ------------------------------------------------
    def _check_poses(self, poses: np.ndarray) -> np.ndarray:
        poses = np.asarray(poses, dtype=float)
        if poses.ndim != 3 or poses.shape[1:] != (self.n_joints, 3):
            raise ShapeError(
                f"poses must have shape (F, {self.n_joints}, 3) in the model's joint order, "
                f"got {poses.shape}")
        return poses

    def coefficients(self, poses: np.ndarray) -> np.ndarray:
        """Per-frame coefficients ``alpha`` (F, k) of model-frame poses (F, J, 3) (Eq. 2).

        The least-squares solution ``(S~ - Q_0) Q~^+``.  NaN frames give NaN rows.
        """
        poses = self._check_poses(poses)
        resid = (poses - self.mean).reshape(len(poses), -1)
        return resid @ np.linalg.pinv(self.q_tilde)

    def poses(self, alpha: np.ndarray) -> np.ndarray:
        """Model-frame poses (F, J, 3) from coefficients ``alpha`` (F, k) (Eq. 2)."""
        alpha = np.asarray(alpha, dtype=float)
        if alpha.ndim != 2 or alpha.shape[1] != self.n_components:
            raise ShapeError(f"alpha must have shape (F, {self.n_components}), got {alpha.shape}")
        return self.mean + np.einsum("fl,ljd->fjd", alpha, self.components)

    def weights(self, poses: np.ndarray, n_bases: Optional[int] = None,
                fps: Optional[float] = None) -> np.ndarray:
        """``D = B^+ (S~ - Q_0) Q~^+`` (Eq. 11) of a known model-frame sequence (F, J, 3).

        Frames with NaN are left out of the least squares (their rows of ``B`` are dropped).
        ``b`` is ``n_bases`` or :meth:`n_bases_for` (with ``fps``, default the model's).

        Returns
        -------
        ndarray, shape (b, k)
        """
        poses = self._check_poses(poses)
        alpha = self.coefficients(poses)
        ok = np.isfinite(alpha).all(axis=1)
        b = self.n_bases_for(len(poses), fps) if n_bases is None else int(n_bases)
        if ok.sum() < 1:
            raise InvalidValueError("no complete frame to compute D from")
        basis = dct_basis(len(poses), b)
        return np.linalg.pinv(basis[ok]) @ alpha[ok]

    def shapes(self, weights: np.ndarray, n_frames: int) -> np.ndarray:
        """Model-frame poses (n_frames, J, 3) of the weights ``D`` (b, k): ``Q_0 + (B D) Q~``."""
        weights = np.asarray(weights, dtype=float)
        if weights.ndim != 2 or weights.shape[1] != self.n_components:
            raise ShapeError(f"D must have shape (b, {self.n_components}), got {weights.shape}")
        return self.poses(dct_basis(n_frames, weights.shape[0]) @ weights)

    def prepare(self, motion: Motion3D) -> np.ndarray:
        """A training/test motion in this model's frame: (F, J, 3), joints as the model's.

        Selects the model's joints (raises :class:`UnknownJointError` if one is missing), centres
        and heading-aligns like training, and applies the size normalisation when the model used it.
        """
        missing = [j for j in self.joints if j not in motion.joints]
        if missing:
            raise UnknownJointError("motion lacks a joint of the model",
                                    path=motion.source or None, joint=missing[0])
        idx = [motion.joints.index(j) for j in self.joints]
        poses = canonical_poses(motion.positions[:, idx], self.joints, heading=self.heading)
        if self.size_normalised:
            poses = poses * (self.reference_size / skeleton_size(poses, self.joints))
        return poses

    # -- files -----------------------------------------------------------------------------------
    def save(self, path: PathLike) -> None:
        """Write the model as ``.npz`` (arrays + JSON ``meta``; no pickles)."""
        meta = dict(kind=MODEL_KIND, version=MODEL_VERSION, category=self.category,
                    joints=list(self.joints), n_bases=self.n_bases, ridge=self.ridge,
                    ridge_noise=self.ridge_noise, bases_per_second=self.bases_per_second,
                    heading=self.heading, size_normalised=self.size_normalised,
                    reference_size=self.reference_size, fps=self.fps,
                    sources=list(self.sources), notes=self.notes)
        np.savez_compressed(path, meta=np.array(json.dumps(meta)), mean=self.mean,
                            components=self.components, stds=self.stds,
                            explained_variance_ratio=self.explained_variance_ratio)

    @classmethod
    def load(cls, path: PathLike, category: Optional[str] = None) -> "MotionModel":
        """Read a model file written by :meth:`save`.

        Parameters
        ----------
        path : str or Path
        category : str, optional
            When given, the file's category must match.

        Raises
        ------
        ModelFileError
            Missing or unreadable file, not a MonoKinetics NRSfM model, wrong version or category,
            missing or malformed entries.
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise ModelFileError("model file not found", path=path) from None
        except (ValueError, OSError) as exc:
            raise ModelFileError(f"not a readable .npz model file ({exc})", path=path) from None
        if "meta" not in arrays:
            raise ModelFileError("no 'meta' entry; not a MonoKinetics model file", path=path)
        try:
            meta = json.loads(str(arrays["meta"]))
        except ValueError as exc:
            raise ModelFileError(f"'meta' is not valid JSON ({exc})", path=path) from None
        if not isinstance(meta, dict) or meta.get("kind") != MODEL_KIND:
            kind = meta.get("kind") if isinstance(meta, dict) else None
            raise ModelFileError(f"holds a {kind!r}, expected {MODEL_KIND!r}", path=path)
        if meta.get("version") != MODEL_VERSION:
            raise ModelFileError(
                f"model file version {meta.get('version')!r} not supported "
                f"(this MonoKinetics reads version {MODEL_VERSION}); retrain or convert it",
                path=path)
        if category is not None and meta.get("category") != category:
            raise ModelFileError(
                f"model is for category {meta.get('category')!r}, expected {category!r}",
                path=path)
        try:
            return cls(category=str(meta["category"]), joints=tuple(meta["joints"]),
                       mean=arrays["mean"], components=arrays["components"],
                       stds=arrays["stds"],
                       explained_variance_ratio=arrays["explained_variance_ratio"],
                       n_bases=int(meta["n_bases"]), ridge=float(meta["ridge"]),
                       ridge_noise=float(meta.get("ridge_noise", 0.0)),
                       bases_per_second=float(meta.get("bases_per_second", 0.0)),
                       heading=str(meta["heading"]),
                       size_normalised=bool(meta["size_normalised"]),
                       reference_size=float(meta["reference_size"]), fps=float(meta["fps"]),
                       sources=tuple(meta.get("sources", ())), notes=dict(meta.get("notes", {})))
        except KeyError as exc:
            raise ModelFileError(f"model file lacks entry {exc}", path=path) from None
        except (ShapeError, InvalidValueError, UnknownJointError, TypeError, ValueError) as exc:
            raise ModelFileError(f"malformed model file ({exc})", path=path) from None


def _replace(model: MotionModel, **changes: Any) -> MotionModel:
    from dataclasses import replace
    return replace(model, **changes)


# ----------------------------------------------------------------------------------------------
# Training
# ----------------------------------------------------------------------------------------------
def fit_motion_model(
    motions: Sequence[Motion3D],
    category: str,
    *,
    n_components: int = 8,
    n_bases: int = 12,
    ridge: float = 0.1,
    ridge_noise: float = 0.0,
    bases_per_second: float = 0.0,
    joints: Optional[Sequence[str]] = None,
    heading: str = "frame",
    normalise_size: bool = True,
    notes: Optional[Dict[str, Any]] = None,
) -> MotionModel:
    """Learn the PCA base poses of one motion category from 3D training sequences (Eq. 2-3).

    Parameters
    ----------
    motions : sequence of Motion3D
        Training sequences of one category (metres, Z up).  Frames with NaN in one of the model's
        joints are left out of the PCA.
    category : str
        Name stored in the model and checked when loading.
    n_components : int
        ``k``: number of weighted base poses (capped at the rank of the data).
    n_bases : int
        Default ``b`` for reconstructions (see :func:`core.nrsfm.validation.validation_curve`).
    ridge : float
        Default ridge weight of the solver.
    ridge_noise : float
        ``c`` of the adaptive ridge (see :class:`MotionModel`).
    bases_per_second : float
        When > 0, ``b`` grows with the clip's duration (see :class:`MotionModel`).
    joints : sequence of str, optional
        The model's joints; default: every joint present in all motions (:func:`common_joints`).
    heading : {"frame", "sequence", "none"}
        Heading alignment (see :func:`canonical_poses`).
    normalise_size : bool
        Scale every sequence to the training set's mean skeleton size (see module doc).
    notes : dict, optional
        JSON-serialisable metadata stored with the model.

    Returns
    -------
    MotionModel
    """
    motions = list(motions)
    if not motions:
        raise InvalidValueError("no training motions given")
    if joints is None:
        joints = common_joints(motions)
    joints = tuple(sorted(joints, key=lambda j: JOINT_INDEX.get(j, 10 ** 6)))
    for j in joints:
        if j not in JOINT_INDEX:
            raise UnknownJointError("not a canonical joint", joint=j)
    if len(joints) < 4:
        raise InvalidValueError(f"a motion model needs at least 4 joints, got {len(joints)}")
    seqs = []
    for m in motions:
        missing = [j for j in joints if j not in m.joints]
        if missing:
            raise UnknownJointError("training motion lacks a model joint",
                                    path=m.source or None, joint=missing[0])
        idx = [m.joints.index(j) for j in joints]
        seqs.append(canonical_poses(m.positions[:, idx], joints, heading=heading))
    sizes = np.array([skeleton_size(s, joints) for s in seqs])
    reference_size = float(sizes.mean())
    if normalise_size:
        seqs = [s * (reference_size / z) for s, z in zip(seqs, sizes)]
    data = np.concatenate([s.reshape(len(s), -1) for s in seqs])
    data = data[np.isfinite(data).all(axis=1)]
    if len(data) < 2:
        raise InvalidValueError("fewer than 2 complete training frames")
    mean = data.mean(axis=0)
    _, sing, vt = np.linalg.svd(data - mean, full_matrices=False)
    var = sing ** 2 / (len(data) - 1)
    rank = int(np.sum(var > var[0] * 1e-12)) if var[0] > 0 else 0
    if rank < 1:
        raise InvalidValueError("training poses do not vary; cannot learn base poses")
    k = min(int(n_components), rank)
    stds = np.sqrt(var[:k])
    comps = (vt[:k] * stds[:, None]).reshape(k, len(joints), 3)
    evr = var[:k] / var.sum()
    fps = float(np.mean([m.fps for m in motions]))
    return MotionModel(category=category, joints=joints, mean=mean.reshape(len(joints), 3),
                       components=comps, stds=stds, explained_variance_ratio=evr,
                       n_bases=n_bases, ridge=ridge, ridge_noise=ridge_noise,
                       bases_per_second=bases_per_second,
                       heading=heading,
                       size_normalised=normalise_size, reference_size=reference_size, fps=fps,
                       sources=tuple(m.source for m in motions), notes=dict(notes or {}))
