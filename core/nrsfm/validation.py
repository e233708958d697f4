"""Choosing ``k`` (base poses), ``b`` (DCT bases) and the ridge by leave-one-sequence-out.

Two curves:

* :func:`representation_curve` — how well Eq. (11) can represent a *held-out* 3D sequence with
  ``k`` base poses learned from the other sequences and ``b`` DCT bases (no cameras involved):
  the floor under any reconstruction.  It always improves with ``k`` and ``b``.
* :func:`validation_curve` — the monocular reconstruction error itself: every held-out sequence
  is projected by random weak-perspective cameras (:mod:`core.nrsfm.synthetic`), reconstructed
  with a model trained on the others, and compared with the truth after one rigid alignment per
  sequence (:func:`core.metrics.sequence_errors`).  Larger ``k``/``b`` make the 2D problem more
  ambiguous, so this curve has a minimum; :func:`select_hyperparameters` picks it.

Both are the paper's protocol (Sec. 6: the test sequence never in the training set).
"""
from __future__ import annotations

import itertools
import time
from typing import Callable, Dict, List, Optional, Sequence, Union

import numpy as np

from ..errors import CancelledError, InvalidValueError
from ..metrics import paper_error, sequence_errors
from ..types import Motion3D
from .model import fit_motion_model
from .solver import reconstruct
from .synthetic import project, random_camera_path

__all__ = ["representation_curve", "validation_curve", "select_hyperparameters"]


def _check(motions: Sequence[Motion3D]) -> List[Motion3D]:
    motions = list(motions)
    if len(motions) < 2:
        raise InvalidValueError("leave-one-sequence-out needs at least 2 sequences")
    return motions


def representation_curve(motions: Sequence[Motion3D], category: str, *,
                         ks: Sequence[int] = (4, 8, 12, 16), bs: Sequence[int] = (8, 16, 24, 32),
                         **fit_kw) -> List[Dict[str, float]]:
    """Leave-one-out error of the Eq. (11) representation of held-out sequences.

    Returns one row per ``(k, b)``: ``{"k", "b", "paper"}`` with the paper's 3D error (mean over
    frames of ``||S_i - S^_i||_F``, m) in the model frame, averaged over the sequences.
    """
    motions = _check(motions)
    kmax = max(ks)
    errs = {(k, b): [] for k in ks for b in bs}
    for i, test in enumerate(motions):
        full = fit_motion_model([m for j, m in enumerate(motions) if j != i], category,
                                n_components=kmax, **fit_kw)
        for k in ks:
            model = full.truncated(min(k, full.n_components))
            poses = model.prepare(test)
            for b in bs:
                shapes = model.shapes(model.weights(poses, n_bases=min(b, len(poses))),
                                      len(poses))
                errs[(k, b)].append(paper_error(shapes, poses))
    return [dict(k=k, b=b, paper=float(np.mean(v))) for (k, b), v in errs.items()]


def validation_curve(
    motions: Sequence[Motion3D],
    category: str,
    *,
    ks: Sequence[int] = (8, 12, 16),
    bs: Sequence[int] = (16, 24, 32),
    ridges: Sequence[float] = (3e-4, 1e-3),
    noise: Union[float, Sequence[float]] = (0.0, 0.03),
    n_cameras: int = 1,
    seed: int = 0,
    moving: bool = False,
    fit_kw: Optional[dict] = None,
    solver_kw: Optional[dict] = None,
    progress: Optional[Callable[[float, str], None]] = None,
    should_cancel: Optional[Callable[[], bool]] = None,
) -> List[Dict[str, object]]:
    """Leave-one-sequence-out monocular reconstruction error over a grid of ``k``, ``b``, ridge.

    Parameters
    ----------
    motions : sequence of Motion3D
        The category's 3D sequences.
    category : str
    ks, bs, ridges : sequences
        The grid.
    noise : float or sequence of float
        Gaussian 2D noise levels, as fractions of the projected body height; every grid point
        is evaluated at each level and ``paper`` is the mean over the levels (noise-free data
        alone favours ever larger models; some noise makes the curve turn).
    n_cameras : int
        Random cameras per held-out sequence (the same cameras for every grid point).
    seed : int
        Seed of the cameras (and noise).
    moving : bool
        Moving cameras along random paths instead of static ones.
    fit_kw, solver_kw : dict, optional
        Extra arguments of :func:`fit_motion_model` (e.g. ``ridge_noise``) and
        :func:`reconstruct`.
    progress, should_cancel : callables, optional

    Returns
    -------
    list of dict
        One row per grid point: ``k``, ``b``, ``ridge``, ``paper``, ``mpjpe``, ``pa_mpjpe``
        (means over sequences, cameras and noise levels, m), ``paper_by_noise`` (level -> mean),
        ``paper_std``, ``residual_px``, ``seconds`` (mean solve time) and ``per_sequence``
        (paper metric per sequence, camera and level, in that order).
    """
    motions = _check(motions)
    levels = [float(noise)] if np.isscalar(noise) else [float(x) for x in noise]
    fit_kw = dict(fit_kw or {})
    solver_kw = dict(solver_kw or {})
    kmax = max(ks)
    grid = list(itertools.product(ks, bs, ridges))
    acc: Dict[tuple, Dict[str, list]] = {g: dict(paper=[], mpjpe=[], pa_mpjpe=[], res=[],
                                                 sec=[], lev=[]) for g in grid}
    total = len(motions) * n_cameras * len(grid) * len(levels)
    done = 0
    for i, test in enumerate(motions):
        full = fit_motion_model([m for j, m in enumerate(motions) if j != i], category,
                                n_components=kmax, **fit_kw)
        idx = [test.joints.index(j) for j in full.joints]
        pos = test.positions[:, idx]
        height = float(np.nanmax(pos[..., 2]) - np.nanmin(pos[..., 2]))
        for c in range(n_cameras):
            rng = np.random.default_rng([seed, i, c])
            cams = random_camera_path(np.nanmean(pos, axis=1), rng, moving=moving)
            for lv in levels:
                noise_rng = np.random.default_rng([seed, i, c, int(round(lv * 1e4))])
                tracks, truth = project(pos, full.joints, cams, fps=test.fps,
                                        noise_px=lv * height * float(np.mean(cams.scales)),
                                        rng=noise_rng, source=test.source or f"sequence {i}")
                for (k, b, lam) in grid:
                    if should_cancel is not None and should_cancel():
                        raise CancelledError("validation cancelled")
                    model = full.truncated(min(k, full.n_components)).with_settings(
                        n_bases=b, ridge=lam, bases_per_second=0.0)
                    t0 = time.perf_counter()
                    rec = reconstruct(tracks, model, **solver_kw)
                    a = acc[(k, b, lam)]
                    a["sec"].append(time.perf_counter() - t0)
                    e = sequence_errors(rec.poses, truth)
                    a["paper"].append(e["paper"])
                    a["mpjpe"].append(e["mpjpe"])
                    a["pa_mpjpe"].append(e["pa_mpjpe"])
                    a["res"].append(rec.residual_px)
                    a["lev"].append(lv)
                    done += 1
                    if progress is not None:
                        progress(done / total, f"validation: sequence {i + 1}/{len(motions)}, "
                                               f"noise {100 * lv:.0f} %, k={k} b={b} "
                                               f"ridge={lam:g}")
    rows = []
    for (k, b, lam), a in acc.items():
        lev = np.array(a["lev"])
        paper = np.array(a["paper"])
        rows.append(dict(k=int(k), b=int(b), ridge=float(lam),
                         paper=float(paper.mean()), paper_std=float(paper.std()),
                         paper_by_noise={f"{lv:g}": float(paper[lev == lv].mean())
                                         for lv in levels},
                         mpjpe=float(np.mean(a["mpjpe"])), pa_mpjpe=float(np.mean(a["pa_mpjpe"])),
                         residual_px=float(np.mean(a["res"])), seconds=float(np.mean(a["sec"])),
                         per_sequence=[float(x) for x in paper]))
    return rows


def select_hyperparameters(rows: Sequence[Dict[str, object]], metric: str = "paper", *,
                           tolerance: float = 0.02) -> Dict[str, object]:
    """The row of :func:`validation_curve` to use: the simplest near the best.

    Among the rows whose ``metric`` is within ``tolerance`` (relative, default 2 %) of the
    lowest, the one with the fewest unknowns ``b k`` (then the lowest ``metric``).  The curve is
    flat near its minimum and one camera per sequence makes differences of a few per cent
    noise; the smaller model is faster and generalises no worse.
    """
    rows = list(rows)
    if not rows:
        raise InvalidValueError("empty validation curve")
    best = min(float(r[metric]) for r in rows)
    near = [r for r in rows if float(r[metric]) <= best * (1.0 + tolerance)]
    return min(near, key=lambda r: (int(r["k"]) * int(r["b"]), float(r[metric])))
