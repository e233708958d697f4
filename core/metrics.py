"""3D error metrics exactly as DESIGN.md defines them (pure numpy, reusable by every stage).

All functions take time-first pose arrays ``(F, J, 3)`` in metres.  Frames where the ground truth
has a NaN are left out of every mean.

* :func:`paper_error`   the paper's 3D error: mean over frames of ``||S_i - S^_i||_F``.
* :func:`mpjpe`         mean per-joint position error (Euclidean, mean over frames and joints).
* :func:`rigid_align`   one rotation + translation for a whole sequence (Kabsch, no scaling).
* :func:`procrustes_align_frames`  a similarity transform per frame (for PA-MPJPE).
* :func:`sequence_errors`  the set every evaluation reports.
* :func:`bone_length_std`  per-bone standard deviation of the length over time.
"""
from __future__ import annotations

from typing import Dict, Sequence, Tuple

import numpy as np

from .errors import InvalidValueError, ShapeError
from .skeleton import bone_index_pairs

__all__ = [
    "paper_error",
    "mpjpe",
    "rigid_align",
    "procrustes_align_frames",
    "sequence_errors",
    "bone_length_std",
]


def _pair(pred: np.ndarray, gt: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=float)
    gt = np.asarray(gt, dtype=float)
    if pred.ndim != 3 or pred.shape[2] != 3:
        raise ShapeError(f"poses must have shape (F, J, 3), got {pred.shape}")
    if pred.shape != gt.shape:
        raise ShapeError(f"prediction {pred.shape} and ground truth {gt.shape} differ in shape")
    ok = np.isfinite(gt).all(axis=(1, 2)) & np.isfinite(pred).all(axis=(1, 2))
    if not ok.any():
        raise InvalidValueError("no frame where both poses are finite")
    return pred, gt, ok


def paper_error(pred: np.ndarray, gt: np.ndarray) -> float:
    """Mean over frames of the Frobenius norm ``||S_i - S^_i||_F`` (metres), no alignment."""
    pred, gt, ok = _pair(pred, gt)
    return float(np.mean(np.linalg.norm((pred[ok] - gt[ok]).reshape(ok.sum(), -1), axis=1)))


def mpjpe(pred: np.ndarray, gt: np.ndarray) -> float:
    """Mean per-joint position error (metres), no alignment."""
    pred, gt, ok = _pair(pred, gt)
    return float(np.mean(np.linalg.norm(pred[ok] - gt[ok], axis=2)))


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation R (3x3, det +1) minimising ||R a - b|| for centred (N, 3) point sets."""
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


def rigid_fit(pred: np.ndarray, gt: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ca, rot, cb)``: the one proper rotation + translation, ``(x - ca) @ rot.T + cb``, that
    best fits ``pred`` onto ``gt`` over all frames (joints missing in either are ignored)."""
    pred, gt, ok = _pair(pred, gt)
    a = pred[ok].reshape(-1, 3)
    b = gt[ok].reshape(-1, 3)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    return ca, _kabsch(a - ca, b - cb), cb


def rigid_align(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """``pred`` moved by the one rotation + translation that best fits ``gt`` over all frames.

    The rotation is proper (a reflection is never used) and there is no scaling.
    """
    ca, rot, cb = rigid_fit(pred, gt)
    return (np.asarray(pred, dtype=float) - ca) @ rot.T + cb


def procrustes_align_frames(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Each frame of ``pred`` moved by its own best similarity transform (rotation, translation,
    scale) onto ``gt`` (the PA-MPJPE convention of the literature); NaN frames stay NaN."""
    pred, gt, ok = _pair(pred, gt)
    out = np.full_like(pred, np.nan)
    for i in np.flatnonzero(ok):
        a = pred[i] - pred[i].mean(axis=0)
        b = gt[i] - gt[i].mean(axis=0)
        rot = _kabsch(a, b)
        ar = a @ rot.T
        den = float((ar ** 2).sum())
        scale = float((ar * b).sum()) / den if den > 0 else 1.0
        out[i] = scale * ar + gt[i].mean(axis=0)
    return out


def sequence_errors(pred: np.ndarray, gt: np.ndarray) -> Dict[str, float]:
    """The 3D errors every evaluation reports, for one sequence (metres).

    Returns
    -------
    dict
        ``paper``: paper metric after one rigid alignment per sequence; ``mpjpe``: MPJPE after
        the same alignment; ``pa_mpjpe``: MPJPE after per-frame Procrustes (with scale);
        ``paper_raw`` / ``mpjpe_raw``: without any alignment.
    """
    aligned = rigid_align(pred, gt)
    pa = procrustes_align_frames(pred, gt)
    return dict(paper=paper_error(aligned, gt), mpjpe=mpjpe(aligned, gt),
                pa_mpjpe=mpjpe(pa, gt), paper_raw=paper_error(pred, gt),
                mpjpe_raw=mpjpe(pred, gt))


def bone_length_std(poses: np.ndarray, joints: Sequence[str]) -> Dict[str, float]:
    """Standard deviation over time of every canonical bone's length (metres).

    Returns
    -------
    dict
        ``"<parent>-<child>"`` -> std (m), plus ``"mean"`` over the bones.
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (len(joints), 3):
        raise ShapeError(f"poses must have shape (F, {len(joints)}, 3), got {poses.shape}")
    pairs = bone_index_pairs(joints)
    out: Dict[str, float] = {}
    for p, c in pairs:
        length = np.linalg.norm(poses[:, c] - poses[:, p], axis=1)
        out[f"{joints[p]}-{joints[c]}"] = float(np.nanstd(length))
    out["mean"] = float(np.mean(list(out.values()))) if out else float("nan")
    return out
