"""Training of a category's joint model (Sec. 5): 3D mocap -> :class:`core.jointmodel.JointModel`.

Steps (each deterministic given ``seed``)
-----------------------------------------
1. **Clips -> canonical joints**: every file is read by :func:`core.io.read_motion` (BVH, C3D,
   TRC, OpenSim, MonoKinetics ``.npz``): canonical joints, metres, Z up.
2. **Training sequences** (:func:`training_sequences`): walking clips are cut into gait cycles
   (left foot strike to the next, :func:`core.segmentation.gait_cycles`); lifting clips into one
   sequence per lift (:func:`core.analysis.segment_lifts`, the lift's frames ``start..end``);
   ``segment="none"`` keeps every clip whole.  A clip that yields no sequence is reported and
   skipped.  Every sequence is moved into the **canonical frame**: rotated about Z so its mean
   medio-lateral hip axis points along +x, translated so the pelvis starts above the origin.
3. **Base poses** (:func:`core.nrsfm.model.fit_motion_model`): PCA of every frame of the real
   clips (synthetic variants are never in the PCA), with a fixed number of DCT bases ``b`` so
   every ``D_k`` has the same size; ``D_k`` of each sequence by Eq. (11).
4. **Phases**: the category's fixed layout (:data:`core.jointmodel.PHASE_LAYOUTS`): walking, the
   four gait phases from the cycle's own gait events (normative fractions when the events do
   not give four); lifting, descent and rise split at the lowest point of the lift.
5. **Theta_k** (:func:`core.physics.fit.fit_motion`): the body model with the sequence's mean
   bone lengths (:meth:`BodyModel.from_motion`, ``body_mass``, anthropometric ``table``), IK,
   the Eq. (10) fit with the paper's weights of the category (the effort weight per kg of body
   mass by default, ``effort_weight``), the joint-position state distance
   (``tracking="joints"``, :func:`core.physics.fit.tracking_metric`), SQP
   (``phase_iterations``, ``polish_iterations``, ``n_starts``).  The fitted floor height is moved to z = 0 (the root
   height ``q0[2]`` shifts with it: the dynamics are invariant to a vertical translation of
   body and floor together).  A fit whose final simulation diverged is left out of the joint
   space and listed under ``training["excluded"]``.
6. **Synthetic variants** (optional, ``synthetic_variants`` per real sequence): the fitted Theta
   with its spring rest angles perturbed (seeded Gaussian, ``synthetic_scale`` rad), simulated
   with the same body; its ``D`` by Eq. (11) of the simulated joints and its Theta exact (no
   fit).  Labelled ``synthetic: true`` in the provenance; divergent variants are dropped.
7. The :class:`~core.jointmodel.JointModel` with the k-NN settings and the distance scale
   (median leave-one-out nearest-neighbour distance) for the inference's far-from-training
   warning.

``quick=True`` caps the SQP at zero iterations (:data:`QUICK`: Theta is the fit's
inverse-dynamics initialisation) for CI and quick models.
Fits can be cached per sequence (``cache_dir``; keyed by the sequence's data and every fit
setting) so an interrupted training resumes where it stopped.

Command line: ``python -m core train --category walking --clips sample_data/mocap/walking/*.npz
--out sample_data/models/walking [--quick]`` (see :mod:`core.__main__`).

This is training-time code: it needs scipy (the fits); the inference (:mod:`core.pipeline`)
does not.
"""
from __future__ import annotations

import hashlib
import json
import platform
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import skeleton as sk
from .errors import CancelledError, InvalidValueError, MonoKineticsError, SolverError
from .jointmodel import PHASE_LAYOUTS, JointModel, PhaseLayout, fractions_to_edges
from .nrsfm.model import MotionModel, fit_motion_model
from .types import Motion3D

__all__ = [
    "TrainSettings",
    "TrainingSequence",
    "SequenceFit",
    "canonicalise",
    "training_sequences",
    "sequence_phase_edges",
    "fit_sequence",
    "synthetic_variants",
    "assemble",
    "train_joint_model",
    "leave_out",
    "load_clips",
]

PathLike = Union[str, Path]
Progress = Optional[Callable[[float, str], None]]
Cancel = Optional[Callable[[], bool]]


# ----------------------------------------------------------------------------------------------
# settings
# ----------------------------------------------------------------------------------------------
#: Caps of ``quick=True``: no SQP iteration at all, i.e. Theta is the fit's linear
#: inverse-dynamics initialisation (springs by bounded least squares per phase; Eq. 10 is
#: evaluated, not optimised).  It tracks real gait cycles to about 20 cm (02_01, 07_01); two
#: SQP iterations per phase with the joint-position state distance reach about 4 cm
#: (docs/physics.md), which is what the bundled models use.
QUICK = {"phase_iterations": 0, "grow_iterations": 0, "polish_iterations": 0, "n_starts": 1}

@dataclass
class TrainSettings:
    """Everything a training run depends on (stored in the model's ``training`` metadata).

    Attributes
    ----------
    category : str
        Name of the model's category.
    physics_category : {"walking", "lifting"}, optional
        Eq. 10 weights and phase layout (default: ``category`` when it is one of the two).
    segment : {"auto", "none"}
        ``"auto"``: gait cycles (walking) / one lift per sequence (lifting); ``"none"``: every
        clip is one sequence.
    seed : int
    quick : bool
        Cap the SQP for CI (:data:`QUICK`).
    body_mass : float
        kg, for every training fit (the CMU subjects' masses are not published).
    table, contact : str
        Anthropometric table and contact layout of the body models.
    n_components, n_bases, ridge, ridge_noise : NRSfM hyper-parameters (``k``, ``b``, ...).
    n_starts, phase_iterations, polish_iterations, grow_iterations, method, cutoff_hz : fit
        settings
        (:func:`core.physics.fit.fit_motion`); None = that function's default.
    tracking : {"joints", "state"}
        State distance of Eq. 10 (:func:`core.physics.fit.fit_motion`).
    effort_weight : {"per-kg", "paper"}
        ``"paper"``: the paper's w1 on torques in N m; ``"per-kg"``: w1 / body_mass^2, i.e. the
        paper's w1 on torques in N m / kg (the paper's subjects and units are not given; in N m
        the effort term outweighs the tracking by two orders of magnitude on real gait).
    rtol, atol, max_step : integrator settings of the fits (inference uses the same).
    n_neighbors, knn_weights, knn_local, knn_ridge : k-NN settings of the inference.
    synthetic_variants, synthetic_scale : synthetic variants per real sequence and the std of
        the rest-angle perturbation (rad).
    min_cycle_s, max_cycle_s : accepted gait-cycle durations.
    max_sequences : keep at most this many sequences (in clip order), for tiny subsets.
    max_fit_seconds : a fit running longer (wall time) is stopped and its sequence left out
        (listed in ``training["excluded"]``).  Slow fits are stiff Thetas, and a stiff Theta
        would make every inference that picks it just as slow.
    max_fit_error : a sequence whose fitted Theta tracks its own mocap worse than this mean
        joint error (m) is left out (listed in ``training["excluded"]``): a Theta that does not
        reproduce its motion gives the k-NN a wrong physical parameter for that motion.
    """

    category: str
    physics_category: Optional[str] = None
    segment: str = "auto"
    seed: int = 0
    quick: bool = False
    body_mass: float = 75.0
    table: str = "de_leva_male"
    contact: str = "sole4"
    n_components: int = 16
    n_bases: int = 24
    ridge: float = 3e-4
    ridge_noise: float = 0.2
    n_starts: Optional[int] = None
    phase_iterations: Optional[int] = None
    polish_iterations: Optional[int] = None
    grow_iterations: Optional[int] = None
    method: Optional[str] = None
    cutoff_hz: Optional[float] = 6.0
    tracking: str = "joints"
    effort_weight: str = "per-kg"
    rtol: float = 1e-4
    atol: float = 1e-6
    max_step: float = 0.01
    n_neighbors: int = 3
    knn_weights: str = "distance"
    knn_local: str = "mean"
    knn_ridge: float = 0.1
    synthetic_variants: int = 0
    synthetic_scale: float = 0.05
    min_cycle_s: float = 0.6
    max_cycle_s: float = 2.0
    max_sequences: Optional[int] = None
    max_fit_seconds: Optional[float] = None
    max_fit_error: Optional[float] = None

    def __post_init__(self) -> None:
        from .physics.phases import CATEGORIES
        if self.physics_category is None:
            if self.category not in CATEGORIES:
                raise InvalidValueError(
                    f"category {self.category!r} is not one of {CATEGORIES}: say which physics "
                    "(Eq. 10 weights, phases) it follows with physics_category / --physics")
            self.physics_category = self.category
        if self.physics_category not in CATEGORIES:
            raise InvalidValueError(f"physics_category must be one of {CATEGORIES}, "
                                    f"got {self.physics_category!r}")
        if self.segment not in ("auto", "none"):
            raise InvalidValueError(f"segment must be 'auto' or 'none', got {self.segment!r}")
        if self.quick:
            for k, v in QUICK.items():
                setattr(self, k, v if getattr(self, k) is None else min(getattr(self, k), v))
        if not (np.isfinite(self.body_mass) and self.body_mass > 0):
            raise InvalidValueError(f"body_mass must be positive, got {self.body_mass}")
        if int(self.synthetic_variants) < 0:
            raise InvalidValueError("synthetic_variants must be >= 0")
        if self.effort_weight not in ("per-kg", "paper"):
            raise InvalidValueError(f"effort_weight must be 'per-kg' or 'paper', got "
                                    f"{self.effort_weight!r}")

    @property
    def layout(self) -> PhaseLayout:
        return PHASE_LAYOUTS[self.physics_category]

    def fit_kwargs(self) -> dict:
        """Keyword arguments of :func:`core.physics.fit.fit_motion` set by these settings
        (only those ``fit_motion`` accepts; ``quick`` also caps its intermediate-horizon
        iterations when it has them)."""
        import inspect
        from .physics.fit import fit_motion
        accepted = inspect.signature(fit_motion).parameters
        kw = {k: getattr(self, k) for k in ("n_starts", "phase_iterations",
                                            "polish_iterations", "grow_iterations", "method")
              if getattr(self, k) is not None}
        from .physics.fit import PAPER_WEIGHTS
        w = PAPER_WEIGHTS[self.physics_category]
        if self.effort_weight == "per-kg":
            w = (w[0], w[1] / float(self.body_mass) ** 2, w[2])
        kw.update(seed=self.seed, cutoff_hz=self.cutoff_hz, rtol=self.rtol, atol=self.atol,
                  max_step=self.max_step, tracking=self.tracking, weights=tuple(w))
        return {k: v for k, v in kw.items() if k in accepted}

    def fit_key(self) -> dict:
        """What a sequence's fit depends on (the cache key): these settings, the fit's own
        defaults for the rest, and a digest of the fitting code (a changed fit refits)."""
        import inspect
        from .physics import fit as fit_mod
        sig = inspect.signature(fit_mod.fit_motion)
        defaults = {k: p.default for k, p in sig.parameters.items()
                    if p.default is not inspect.Parameter.empty
                    and isinstance(p.default, (int, float, str, type(None)))}
        return {"physics_category": self.physics_category, "body_mass": self.body_mass,
                "table": self.table, "contact": self.contact,
                "fit": {**defaults, **self.fit_kwargs()}, "code": _fit_code_digest()}


_CODE_DIGEST: List[str] = []


def _fit_code_digest() -> str:
    """Digest of the fitting code as this process loaded it (read once: a file edited while a
    training runs must not relabel fits made with the old code)."""
    if not _CODE_DIGEST:
        from .physics import fit as fit_mod
        from .physics import fit_sim
        h = hashlib.sha256()
        for mod in (fit_mod, fit_sim):
            h.update(Path(mod.__file__).read_bytes())
        _CODE_DIGEST.append(h.hexdigest()[:16])
    return _CODE_DIGEST[0]


# ----------------------------------------------------------------------------------------------
# training sequences
# ----------------------------------------------------------------------------------------------
@dataclass
class TrainingSequence:
    """One training sequence: frames ``start:stop`` of a clip, in the canonical frame.

    Attributes
    ----------
    motion : Motion3D
        The sequence's canonical joints (canonical frame, see the module doc).
    clip : str
        Clip name (file stem).
    file : str
        The file it came from.
    start, stop : int
        Frame range in the source clip (stop exclusive).
    synthetic : bool
    info : dict
        Further provenance (technique, description, how it was cut, ...).
    """

    motion: Motion3D
    clip: str
    file: str
    start: int
    stop: int
    synthetic: bool = False
    info: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return self.motion.n_frames

    @property
    def fps(self) -> float:
        return self.motion.fps

    def label(self) -> str:
        return f"{self.clip} frames {self.start}-{self.stop - 1}"


def canonicalise(motion: Motion3D) -> Motion3D:
    """The motion rotated about Z so its mean medio-lateral hip axis (``r_hip - l_hip``) points
    along +x, and translated horizontally so the pelvis of frame 0 is above the origin."""
    pos = np.asarray(motion.positions, dtype=float)
    J = {j: i for i, j in enumerate(motion.joints)}
    for need in ("pelvis", "l_hip", "r_hip"):
        if need not in J:
            from .errors import UnknownJointError
            raise UnknownJointError("training needs this joint", path=motion.source or None,
                                    joint=need)
    lat = pos[:, J["r_hip"]] - pos[:, J["l_hip"]]
    lat = lat[np.isfinite(lat).all(axis=1)]
    if len(lat) == 0:
        raise InvalidValueError("the hips are never both present", path=motion.source or None)
    lat = lat[:, :2] / np.maximum(np.linalg.norm(lat[:, :2], axis=1, keepdims=True), 1e-12)
    m = lat.mean(axis=0)
    yaw = float(np.arctan2(m[1], m[0]))
    c, s = np.cos(-yaw), np.sin(-yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out = pos @ R.T
    p0 = out[:, J["pelvis"]]
    ok = np.flatnonzero(np.isfinite(p0).all(axis=1))
    if len(ok) == 0:
        raise InvalidValueError("the pelvis is never present", path=motion.source or None)
    shift = np.array([p0[ok[0], 0], p0[ok[0], 1], 0.0])
    return replace(motion, positions=out - shift, force_plates=(), events=())


def _clip_info(path: Optional[Path]) -> dict:
    """Description / technique of a bundled clip from ``sample_data/mocap/index.json``."""
    if path is None:
        return {}
    for folder in (path.parent, path.parent.parent):
        idx = folder / "index.json"
        if idx.is_file():
            try:
                rows = json.loads(idx.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                return {}
            for r in rows if isinstance(rows, list) else []:
                if isinstance(r, dict) and r.get("clip") == path.stem:
                    return {k: r[k] for k in ("description", "technique", "source_file",
                                              "source_fps", "decimation") if k in r}
    return {}


def load_clips(paths: Sequence[PathLike]) -> List[Tuple[str, str, Motion3D, dict]]:
    """Read motion files: ``(clip, file, motion, info)`` per file, sorted by file name."""
    from .errors import EmptyInputError
    from .io import read_motion
    files = sorted(Path(p) for p in paths)
    if not files:
        raise EmptyInputError("no training clips given")
    out = []
    for p in files:
        m = read_motion(p)
        out.append((p.stem, str(p), m, _clip_info(p)))
    return out


def training_sequences(clips: Sequence[Tuple[str, str, Motion3D, dict]],
                       settings: TrainSettings) -> Tuple[List[TrainingSequence], List[dict]]:
    """Cut clips into canonical training sequences (see the module doc).

    Returns
    -------
    sequences : list of TrainingSequence
    skipped : list of dict
        ``{"clip", "file", "reason"}`` for every clip that gave no sequence.
    """
    from .analysis import segment_lifts
    from .segmentation import gait_cycles
    seqs: List[TrainingSequence] = []
    skipped: List[dict] = []
    for clip, file, motion, info in clips:
        missing = [j for j in sk.JOINTS if j not in motion.joints]
        if missing:
            skipped.append({"clip": clip, "file": file,
                            "reason": f"lacks canonical joint {missing[0]!r}"})
            continue
        ranges: List[Tuple[int, int]] = []
        how = "whole clip"
        try:
            if settings.segment == "none":
                ranges = [(0, motion.n_frames)]
            elif settings.physics_category == "walking":
                ranges = gait_cycles(motion, "l", min_s=settings.min_cycle_s,
                                     max_s=settings.max_cycle_s)
                how = "gait cycle (left strike to left strike, core.segmentation.gait_cycles)"
            else:
                ranges = [(lf.start, lf.end + 1) for lf in segment_lifts(motion)]
                how = "one lift (core.analysis.segment_lifts, start..end)"
        except MonoKineticsError as exc:
            skipped.append({"clip": clip, "file": file, "reason": str(exc)})
            continue
        if not ranges:
            skipped.append({"clip": clip, "file": file,
                            "reason": "no " + ("gait cycle" if settings.physics_category ==
                                               "walking" else "lift") + " found"})
            continue
        for a, b in ranges:
            part = motion.frames(a, b)
            if not np.isfinite(part.positions).all():
                skipped.append({"clip": clip, "file": file, "frames": [a, b],
                                "reason": "NaN joints inside the sequence"})
                continue
            seqs.append(TrainingSequence(
                motion=canonicalise(part), clip=clip, file=file, start=int(a), stop=int(b),
                info={**info, "segmented_as": how, "source": motion.source}))
    if settings.max_sequences is not None:
        seqs = seqs[:int(settings.max_sequences)]
    return seqs, skipped


def sequence_phase_edges(seq: TrainingSequence, layout: PhaseLayout,
                         physics_category: str) -> Tuple[np.ndarray, str]:
    """Frame edges ``[0, ..., F]`` of the sequence's phases (fixed count) and how they were
    found (see :data:`core.jointmodel.PHASE_LAYOUTS`)."""
    from .physics.phases import phase_table
    F, P = seq.n_frames, layout.n_phases
    if F < 2 * P + 1:
        raise InvalidValueError(f"sequence has {F} frames; its {P} phases need at least "
                                f"{2 * P + 1}", path=seq.file, frame=seq.start)
    edges = None
    how = "default fractions"
    if physics_category == "walking":
        try:
            t = phase_table(F, seq.fps, motion=seq.motion, category="walking")
            if t.n_phases == P and t.method == "gait-events":
                edges, how = t.edges.astype(int), "gait-events"
        except MonoKineticsError:
            edges = None
    else:
        from .analysis import segment_lifts
        try:
            lifts = segment_lifts(seq.motion)
        except MonoKineticsError:
            lifts = []
        if lifts and P == 2 and 2 <= lifts[0].bottom <= F - 3:
            edges, how = np.array([0, lifts[0].bottom, F]), "lift bottom"
    if edges is None:
        edges = fractions_to_edges(np.asarray(layout.default_edges), F)
    return np.asarray(edges, dtype=int), how


# ----------------------------------------------------------------------------------------------
# fitting one sequence
# ----------------------------------------------------------------------------------------------
@dataclass
class SequenceFit:
    """Theta of one sequence and what came with it.

    Attributes
    ----------
    theta : ndarray (n_theta,)
        Canonical frame, floor at z = 0.
    edges : ndarray of int (P + 1,)
        Frame edges of the phases.
    reference_pose : ndarray (21, 3)
        Reference pose of the body model used.
    clearance : float
        Lowest contact point height at ``q0`` above the floor, m.
    diagnostics : dict
        Objective, errors, timing, divergence, phase method.
    """

    theta: np.ndarray
    edges: np.ndarray
    reference_pose: np.ndarray
    clearance: float
    diagnostics: dict


def _cache_key(seq: TrainingSequence, settings: TrainSettings) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(seq.motion.positions).tobytes())
    h.update(json.dumps({"fps": seq.fps, **settings.fit_key()}, sort_keys=True,
                        default=str).encode())
    return h.hexdigest()[:16]


def fit_sequence(seq: TrainingSequence, settings: TrainSettings, *,
                 cache_dir: Optional[PathLike] = None, progress: Progress = None,
                 should_cancel: Cancel = None, cache_only: bool = False) -> SequenceFit:
    """Body model, phases and Theta of one training sequence by Eq. 10 (see the module doc).

    ``cache_only``: never fit; a sequence without a cached fit raises :class:`SolverError`
    (the training then lists it as excluded, "not fitted")."""
    from .physics import BodyModel, contact_positions
    from .physics.fit import fit_motion
    from .physics.phases import PhaseTable
    layout = settings.layout
    cache_file = None
    if cache_dir is not None:
        cache_file = Path(cache_dir) / f"{seq.clip}_{seq.start}_{seq.stop}_" \
                                       f"{_cache_key(seq, settings)}.json"
        if cache_file.is_file():
            try:
                d = json.loads(cache_file.read_text(encoding="utf-8"))
                return SequenceFit(theta=np.array(d["theta"], dtype=float),
                                   edges=np.array(d["edges"], dtype=int),
                                   reference_pose=np.array(d["reference_pose"], dtype=float),
                                   clearance=float(d["clearance"]),
                                   diagnostics={**d["diagnostics"], "cached": True})
            except (OSError, ValueError, KeyError):
                pass  # unreadable cache entry: fit again (and overwrite it)
    if cache_only:
        raise SolverError(f"not fitted: no cached fit of these settings in {cache_dir} "
                          "(cache_only)", path=seq.file, frame=seq.start)
    edges, how = sequence_phase_edges(seq, layout, settings.physics_category)
    deadline = (None if settings.max_fit_seconds is None
                else time.perf_counter() + float(settings.max_fit_seconds))

    def stop() -> bool:
        if should_cancel is not None and should_cancel():
            return True
        return deadline is not None and time.perf_counter() > deadline
    body = BodyModel.from_motion(seq.motion, settings.body_mass, table=settings.table,
                                 contact=settings.contact)
    table = PhaseTable(edges, seq.fps, how)
    try:
        fr = fit_motion(body, seq.motion, category=settings.physics_category, phases=table,
                        progress=progress, should_cancel=stop, **settings.fit_kwargs())
    except CancelledError:
        if should_cancel is not None and should_cancel():
            raise
        raise SolverError(f"fit stopped after {settings.max_fit_seconds:g} s "
                          "(max_fit_seconds): too stiff / slow to simulate", path=seq.file,
                          frame=seq.start) from None
    theta = fr.theta.to_vector().copy()
    theta[2] -= fr.floor_height                      # floor -> z = 0 (canonical frame)
    q0 = theta[:sk.N_DOF]
    clearance = float(contact_positions(body, q0)[:, 2].min())
    diag = {"objective": fr.objective, "initial_objective": fr.initial_objective,
            "terms": fr.terms, "mean_joint_error_m": fr.mean_joint_error,
            "foot_sliding_m_s": fr.foot_sliding, "diverged": bool(fr.diverged),
            "message": fr.message, "wall_time_s": fr.wall_time,
            "n_simulations": fr.n_simulations, "floor_height_m": fr.floor_height,
            "phase_method": how, "phase_edges_frames": [int(x) for x in edges]}
    out = SequenceFit(theta=theta, edges=edges, reference_pose=np.array(body.reference_pose),
                      clearance=clearance, diagnostics=diag)
    if cache_file is not None:
        cache_file.parent.mkdir(parents=True, exist_ok=True)
        from .jointmodel import _jsonable
        cache_file.write_text(json.dumps(_jsonable({
            "theta": theta.tolist(), "edges": edges.tolist(),
            "reference_pose": out.reference_pose.tolist(), "clearance": clearance,
            "diagnostics": diag}), allow_nan=False), encoding="utf-8")
    return out


def simulate_theta(theta: np.ndarray, reference_pose: np.ndarray, edges: np.ndarray, fps: float,
                   n_frames: int, physics_category: str, settings: TrainSettings):
    """Simulate a canonical Theta with the body of ``reference_pose`` (floor z = 0)."""
    from .physics import BodyModel, simulate
    from .physics.fit import Theta
    P = len(edges) - 1
    th = Theta.from_vector(theta, P, physics_category)
    body = BodyModel.from_reference_pose(np.asarray(reference_pose), settings.body_mass,
                                         table=settings.table, contact=settings.contact)
    t = np.arange(n_frames) / fps
    return simulate(body, th.q0, th.qd0, t, th.springs(), th.contact(0.0),
                    phase_times=np.asarray(edges[1:-1]) / fps, rtol=settings.rtol,
                    atol=settings.atol, max_step=settings.max_step)


def synthetic_variants(seq: TrainingSequence, fit: SequenceFit, settings: TrainSettings,
                       index: int) -> List[Tuple[TrainingSequence, SequenceFit]]:
    """Synthetic sequences made with the physical model from a fitted one (see the module
    doc, step 6).  Seeded by ``(settings.seed, index, variant)``."""
    out = []
    from .jointmodel import theta_layout
    L = theta_layout(settings.layout.n_phases)
    for v in range(int(settings.synthetic_variants)):
        rng = np.random.default_rng([int(settings.seed), int(index), v])
        theta = fit.theta.copy()
        for rest in L["q_rest"]:
            theta[rest] += rng.normal(0.0, settings.synthetic_scale, rest.stop - rest.start)
        try:
            sim = simulate_theta(theta, fit.reference_pose, fit.edges, seq.fps, seq.n_frames,
                                 settings.physics_category, settings)
        except SolverError:
            continue
        pos = sim.joint_positions()
        motion = Motion3D(positions=pos, fps=seq.fps, joints=sk.JOINTS,
                          source=f"synthetic variant {v} of {seq.label()}")
        dev = float(np.mean(np.linalg.norm(pos - seq.motion.positions, axis=-1)))
        syn = TrainingSequence(motion=motion, clip=f"{seq.clip}~syn{v}", file=seq.file,
                               start=seq.start, stop=seq.stop, synthetic=True,
                               info={**seq.info, "derived_from": seq.clip,
                                     "perturbation": f"spring rest angles + N(0, "
                                                     f"{settings.synthetic_scale} rad), seed "
                                                     f"({settings.seed}, {index}, {v})",
                                     "mean_distance_to_original_m": dev})
        out.append((syn, SequenceFit(theta=theta, edges=fit.edges.copy(),
                                     reference_pose=fit.reference_pose.copy(),
                                     clearance=fit.clearance,
                                     diagnostics={"synthetic": True, "diverged": False,
                                                  "phase_method": "inherited"})))
    return out


# ----------------------------------------------------------------------------------------------
# assembling the joint model
# ----------------------------------------------------------------------------------------------
def _motion_model(motions: Sequence[Motion3D], settings: TrainSettings,
                  template: Optional[MotionModel] = None) -> MotionModel:
    kw = dict(n_components=settings.n_components, n_bases=settings.n_bases,
              ridge=settings.ridge, ridge_noise=settings.ridge_noise)
    heading, normalise = "frame", True
    notes = {"trained_by": "core.train", "frames": int(sum(m.n_frames for m in motions))}
    if template is not None:
        kw = dict(n_components=template.n_components, n_bases=template.n_bases,
                  ridge=template.ridge, ridge_noise=template.ridge_noise)
        heading, normalise = template.heading, template.size_normalised
        notes["hyperparameters_from"] = "template NRSfM model " + template.category
        for key in ("validation", "validation_curve"):
            if key in template.notes:
                notes["template_" + key] = template.notes[key]
    return fit_motion_model(motions, settings.category, joints=sk.JOINTS, heading=heading,
                            normalise_size=normalise, bases_per_second=0.0, notes=notes, **kw)


def sequence_weights(motion_model: MotionModel, motion: Motion3D) -> np.ndarray:
    """``D`` (b, k) of a sequence by Eq. (11) with the model's fixed ``b``."""
    return motion_model.weights(motion_model.prepare(motion), n_bases=motion_model.n_bases)


def assemble(sequences: Sequence[TrainingSequence], fits: Sequence[SequenceFit],
             motion_model: MotionModel, settings: TrainSettings, *,
             training: Optional[dict] = None) -> JointModel:
    """The :class:`JointModel` of fitted sequences (D by Eq. 11 with ``motion_model``)."""
    from .physics import BodyModel
    if len(sequences) != len(fits) or not sequences:
        raise InvalidValueError(f"need one fit per sequence and at least one sequence, got "
                                f"{len(sequences)} sequences and {len(fits)} fits")
    W, TH, E, DUR, FPS, CL, REF, prov = [], [], [], [], [], [], [], []
    for seq, fit in zip(sequences, fits):
        W.append(sequence_weights(motion_model, seq.motion))
        TH.append(fit.theta)
        E.append(np.asarray(fit.edges, dtype=float) / seq.n_frames)
        DUR.append(seq.n_frames / seq.fps)
        FPS.append(seq.fps)
        CL.append(fit.clearance)
        REF.append(fit.reference_pose)
        prov.append({"clip": seq.clip, "file": seq.file, "frames": [seq.start, seq.stop],
                     "n_frames": seq.n_frames, "fps": seq.fps, "synthetic": seq.synthetic,
                     **{k: v for k, v in seq.info.items()}, "fit": fit.diagnostics})
    ref_body = BodyModel.from_reference_pose(REF[0], settings.body_mass, table=settings.table,
                                             contact=settings.contact)
    anthropometry = {"table": settings.table, "contact": settings.contact,
                     "contact_points": list(ref_body.contact_names),
                     "segments": [s.name for s in sk.SEGMENTS],
                     "segment_mass_fractions": (np.asarray(ref_body.mass)
                                                / settings.body_mass).tolist()}
    jm = JointModel(
        category=settings.category, physics_category=settings.physics_category,
        motion_model=motion_model, weights=np.array(W), theta=np.array(TH),
        phase_edges=np.array(E), durations=np.array(DUR), fps=np.array(FPS),
        clearance=np.array(CL), reference_poses=np.array(REF), phases=settings.layout,
        sequences=tuple(prov), body_mass=settings.body_mass, anthropometry=anthropometry,
        knn={"n_neighbors": settings.n_neighbors, "weights": settings.knn_weights,
             "local": settings.knn_local, "ridge": settings.knn_ridge},
        simulation={"rtol": settings.rtol, "atol": settings.atol, "max_step": settings.max_step},
        training=dict(training or {}))
    return jm.with_distance_scale()


def _versions() -> dict:
    out = {"python": platform.python_version(), "numpy": np.__version__,
           "machine": platform.machine(), "processor": platform.processor() or None}
    try:
        import scipy
        out["scipy"] = scipy.__version__
    except ImportError:  # pragma: no cover - scipy is pinned for training
        pass
    return out


def train_joint_model(clips: Sequence[Union[PathLike, Tuple[str, str, Motion3D, dict]]],
                      settings: TrainSettings, *,
                      nrsfm_template: Optional[Union[PathLike, MotionModel]] = None,
                      cache_dir: Optional[PathLike] = None, progress: Progress = None,
                      should_cancel: Cancel = None, cache_only: bool = False) -> JointModel:
    """Train a category's joint model (the module doc lists the steps).

    Parameters
    ----------
    clips : sequence of paths, or of ``(clip, file, Motion3D, info)`` tuples (:func:`load_clips`)
    settings : TrainSettings
    nrsfm_template : path or MotionModel, optional
        An NRSfM model whose validated hyper-parameters (k, b, ridge, ...) are used instead of
        the settings' (the PCA itself is refitted on ``clips``).
    cache_dir : path, optional
        Per-sequence fit cache (resumable training).
    cache_only : bool
        Assemble from ``cache_dir`` only: sequences without a cached fit are excluded
        ("not fitted"), e.g. to build a model from an interrupted or split training (the
        base poses still use every clip).
    progress : callable(fraction, message), optional
    should_cancel : callable() -> bool, optional

    Returns
    -------
    JointModel
        ``training`` metadata: settings, skipped clips, excluded sequences, per-sequence and
        total times, versions.
    """
    t_start = time.perf_counter()

    def report(frac: float, msg: str) -> None:
        if should_cancel is not None and should_cancel():
            raise CancelledError("training cancelled")
        if progress is not None:
            progress(float(min(max(frac, 0.0), 1.0)), msg)

    items = [c if isinstance(c, tuple) else None for c in clips]
    if any(i is None for i in items):
        items = load_clips([c for c in clips if not isinstance(c, tuple)]) + \
            [c for c in clips if isinstance(c, tuple)]
    report(0.0, f"{len(items)} clip(s) read")
    template = None
    if nrsfm_template is not None:
        template = (nrsfm_template if isinstance(nrsfm_template, MotionModel)
                    else MotionModel.load(nrsfm_template))
    seqs, skipped = training_sequences(items, settings)
    if not seqs:
        raise InvalidValueError(
            f"no training sequence in {len(items)} clip(s): "
            + "; ".join(f"{s['clip']}: {s['reason']}" for s in skipped[:5]))
    real = [m for c, f, m, i in items if c in {s.clip for s in seqs}]
    motion_model = _motion_model(real, settings, template)
    report(0.02, f"{len(seqs)} training sequence(s); base poses: k = "
                 f"{motion_model.n_components}, b = {motion_model.n_bases}")
    fits: List[SequenceFit] = []
    kept: List[TrainingSequence] = []
    excluded: List[dict] = []
    times: List[float] = []
    n = len(seqs)
    for i, seq in enumerate(seqs):
        lo, hi = 0.03 + 0.9 * i / n, 0.03 + 0.9 * (i + 1) / n
        report(lo, f"fitting Theta {i + 1}/{n}: {seq.label()} ({seq.n_frames} frames)")
        t0 = time.perf_counter()
        sub = (lambda f, m, lo=lo, hi=hi, i=i: report(lo + (hi - lo) * f,
                                                      f"fit {i + 1}/{n}: {m}"))
        try:
            fit = fit_sequence(seq, settings, cache_dir=cache_dir, progress=sub,
                               should_cancel=should_cancel, cache_only=cache_only)
        except CancelledError:
            raise
        except MonoKineticsError as exc:
            excluded.append({"clip": seq.clip, "frames": [seq.start, seq.stop],
                             "reason": f"fit failed: {exc}"})
            continue
        dt = time.perf_counter() - t0
        if fit.diagnostics.get("cached"):
            # the fit's own wall time (when it was made), not the time to read the cache
            dt = float(fit.diagnostics.get("sequence_time_s",
                                           fit.diagnostics.get("wall_time_s", dt)))
        times.append(dt)
        fit.diagnostics["sequence_time_s"] = dt
        err = fit.diagnostics.get("mean_joint_error_m")
        if settings.max_fit_error is not None and not (
                err is not None and err <= settings.max_fit_error):
            why = (f"fit error {err:.3f} m > max_fit_error {settings.max_fit_error:g} m"
                   if err is not None else "fit reports no mean joint error (max_fit_error)")
            excluded.append({"clip": seq.clip, "frames": [seq.start, seq.stop],
                             "reason": why, "fit": fit.diagnostics})
            report(hi, f"{seq.label()}: {why}; left out")
            continue
        if fit.diagnostics.get("diverged"):
            excluded.append({"clip": seq.clip, "frames": [seq.start, seq.stop],
                             "reason": fit.diagnostics.get("message", "diverged"),
                             "fit": fit.diagnostics})
            report(hi, f"{seq.label()}: final simulation diverged; left out")
            continue
        kept.append(seq)
        fits.append(fit)
        report(hi, f"{seq.label()}: done in {dt:.1f} s, mean joint error "
                   f"{fit.diagnostics['mean_joint_error_m']:.3f} m")
    if not kept:
        raise SolverError(f"every fit of the {n} training sequence(s) failed or diverged: "
                          + "; ".join(f"{e['clip']}: {e['reason']}" for e in excluded[:5]))
    if settings.synthetic_variants:
        report(0.93, "synthetic variants")
        extra = []
        for i, (seq, fit) in enumerate(zip(list(kept), list(fits))):
            extra.extend(synthetic_variants(seq, fit, settings, i))
        for s, f in extra:
            kept.append(s)
            fits.append(f)
    report(0.97, "assembling the joint space")
    total = time.perf_counter() - t_start
    settings_d = asdict(settings)
    training = {"settings": settings_d, "clips": [{"clip": c, "file": f} for c, f, _, _ in items],
                "skipped_clips": skipped, "excluded": excluded,
                "n_real": int(sum(not s.synthetic for s in kept)),
                "n_synthetic": int(sum(s.synthetic for s in kept)),
                "fit_time_per_sequence_s": {"mean": float(np.mean(times)) if times else None,
                                            "max": float(np.max(times)) if times else None,
                                            "n": len(times)},
                "total_time_s": total, "cache_only": bool(cache_only),
                "versions": _versions()}
    jm = assemble(kept, fits, motion_model, settings, training=training)
    report(1.0, f"joint model: {jm.n_sequences} sequence(s) in {total:.1f} s")
    return jm


# ----------------------------------------------------------------------------------------------
# leave-one-out
# ----------------------------------------------------------------------------------------------
def leave_out(jm: JointModel, clips: Sequence[Tuple[str, str, Motion3D, dict]],
              held_out: Sequence[str]) -> JointModel:
    """The joint model retrained without the held-out clips, *without refitting any Theta*.

    The PCA is refitted on the remaining real clips (same hyper-parameters), every remaining
    sequence's ``D`` is recomputed by Eq. (11) with it (synthetic ones from their re-simulated
    motion), and their sequences and Thetas are kept: a Theta depends only on its own sequence.
    ``clips`` must hold every real clip of the model (:func:`load_clips`).
    """
    drop = set(held_out)
    by_name = {c: (f, m, i) for c, f, m, i in clips}
    keep = [i for i, c in enumerate(jm.clips) if c not in drop]
    if not keep:
        raise InvalidValueError(f"leaving out {sorted(drop)} leaves no training sequence")
    sub = jm.select(keep)
    names = sorted({c for c in sub.clips})
    for c in names:
        if c not in by_name:
            raise InvalidValueError(f"clip {c!r} of the model is not among the given clips")
    settings = TrainSettings(category=jm.category, physics_category=jm.physics_category,
                             body_mass=jm.body_mass,
                             table=jm.anthropometry.get("table", "de_leva_male"),
                             contact=jm.anthropometry.get("contact", "sole4"),
                             n_components=jm.n_components, n_bases=jm.n_bases,
                             ridge=jm.motion_model.ridge,
                             ridge_noise=jm.motion_model.ridge_noise,
                             rtol=jm.simulation["rtol"], atol=jm.simulation["atol"],
                             max_step=jm.simulation["max_step"])
    mm = fit_motion_model([by_name[c][1] for c in names], jm.category, joints=sk.JOINTS,
                          n_components=jm.n_components, n_bases=jm.n_bases,
                          ridge=jm.motion_model.ridge, ridge_noise=jm.motion_model.ridge_noise,
                          heading=jm.motion_model.heading,
                          normalise_size=jm.motion_model.size_normalised,
                          notes={"leave_out": sorted(drop)})
    W = []
    for i, s in enumerate(sub.sequences):
        a, b = s["frames"]
        clip = s.get("derived_from") or s["clip"]
        motion = canonicalise(by_name[clip][1].frames(a, b))
        if s.get("synthetic"):
            F = motion.n_frames
            edges = np.round(sub.phase_edges[i] * F).astype(int)
            sim = simulate_theta(sub.theta[i], sub.reference_poses[i], edges, motion.fps, F,
                                 jm.physics_category, settings)
            motion = Motion3D(positions=sim.joint_positions(), fps=motion.fps, joints=sk.JOINTS)
        W.append(sequence_weights(mm, motion))
    training = dict(sub.training)
    training["left_out"] = sorted(drop)
    return replace(sub, motion_model=mm, weights=np.array(W),
                   training=training).with_distance_scale()
