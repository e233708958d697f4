"""Evaluation of the full pipeline (issue 5, "Evaluation"; DESIGN.md "How results are judged").

Extends the NRSfM harness (:mod:`core.evaluation`) to the whole inference of
:func:`core.pipeline.run` (NRSfM -> k-NN in the joint space -> physics -> camera path), and
reports the final (after physics) and the NRSfM-stage numbers side by side.

Protocol
--------
* **Leave one sequence out**: the test unit is a training sequence of the joint model (a gait
  cycle for walking, one lift for lifting: the frames the model itself was trained on, cut from
  the raw mocap clip, world frame).  Its whole *clip* is left out of the model
  (:func:`core.train.leave_out`: the NRSfM base poses are refitted without it, its Thetas are
  dropped, no Theta is refitted), so no frame of the test clip is in the model.  Synthetic
  sequences (made with the physical model) are never test sequences unless asked for.
* **Monocular input**: the sequence projected by random weak-perspective cameras
  (:func:`core.nrsfm.synthetic.random_camera_path`, 3-10 m from the subject, elevation -10..30
  deg; static, or moving along a random path), focal length = the pipeline's nominal focal
  (:func:`core.camera.nominal_focal_px` of the 1920 x 1080 image) so that the recovered
  weak-perspective camera depth is comparable with the truth.
* **The user's inputs**: body height = the test subject's stature measured on the mocap (mean
  bone lengths, :func:`core.jointmodel.stature`; a user types their height) and body mass = the
  model's training mass (75 kg; 72.6 kg for the OpenSim subject01).  ``body_height="model"``
  leaves the height to the pipeline (the training set's mean size).

How the 3D is compared (metres)
-------------------------------
* **NRSfM stage** (as :mod:`core.evaluation`): the reconstruction's camera-frame poses, centred
  per frame, against the truth in the same camera frame, centred per frame, after one rigid
  alignment per sequence (:func:`core.metrics.sequence_errors`), after scaling the
  reconstruction by the same body-height factor the pipeline applies before the physics
  (``nrsfm_unscaled_paper``: without it, the number :mod:`core.evaluation` reports).
* **Final**: the simulated joints have a global translation in the simulation's world frame
  (floor z = 0, start above the origin facing +y).  They are centred per frame (translation
  removed) and compared with the mocap joints centred per frame in the mocap's world frame after
  one rigid alignment (rotation + translation, no scale) per sequence -- the same metric as the
  NRSfM stage: with a static camera the camera frame is the world frame turned by a constant
  rotation, which the alignment absorbs.  ``with_translation_mpjpe`` also keeps the translation
  (one rigid alignment of the uncentred trajectories): the error of where the body goes.
* Paper metric: mean over frames of ``||S_i - S^_i||_F``; MPJPE: mean joint distance;
  PA-MPJPE: per-frame Procrustes with scale.

Other numbers
-------------
* bone-length std over time per bone, mean and max over bones (Fig. 3): final joints vs the
  NRSfM body poses (body-height scaled);
* foot penetration below z = 0 (Fig. 6): final heel / toe joints and the simulated contact
  points (``contact_*``, the heel points are the target's "heel penetration"); NRSfM stage: the
  rough 3D as the pipeline places it on the simulated trajectory (``Result.nrsfm_positions``:
  per-frame centroid of the simulated joints) -- weak perspective has no floor of its own;
* foot sliding: mean horizontal speed of heel / toe joints within 3 cm of their own lowest
  height (:func:`core.analysis.foot_sliding` with ``ground=None``) for final, NRSfM and the
  mocap truth; ``contact_sliding_m_s``: mean horizontal speed of simulated contact points
  carrying more than 10 N;
* noise sweep (Gaussian 2D noise in % of the projected body height) and occlusion sweep
  (random points hidden), final and NRSfM, level 0 = the static run;
* camera path (Sec. 6.2.4): the recovered camera (:attr:`Result.camera`, simulation world) is
  mapped into the mocap world by the rigid alignment of the simulated joints (with
  translation) onto the truth, then :func:`core.camera.camera_path_errors` against the true
  path: mean camera-centre distance (m) and viewing-axis angle (deg), over ``camera_paths``
  random moving paths spread over the test sequences;
* walking: left knee flexion torque (N m/kg) and left vertical contact force (% BW) over the
  gait cycle (0-100 %) of every static noise-free run, mean and std (Fig. 4 and 5), with the
  OpenSim subject01 inverse dynamics and force plate as reference curves;
* walking: OpenSim subject01 (treadmill walk moved to the belt frame, one left gait cycle
  between two left-plate strikes) projected by random static cameras and run through the full
  model (it is not a training clip): hip / knee / ankle flexion torques against its inverse
  dynamics (``Gait10dof18musc/subject01_walk_ID.sto``; knee sign flipped to the model's
  convention, see tools/validate_physics.py), vertical GRF per foot against the plates:
  correlation, RMSE (N m/kg, % BW), mean and std over cameras;
* lifting: E_lv (Sec. 6.3, the paper's sum over frames) of the bent-back lifts vs the bent-knee
  lifts, each from its monocular projection (static cameras) with its clip left out, next to
  E_lv from the mocap itself: Theta fitted to the lift's mocap by the model's training settings
  (:func:`core.train.fit_sequence`, Eq. 10) and simulated, and the inverse dynamics of the mocap
  (estimated contact, no fit);
* time per stage (wall and CPU of this process) for a 100-frame clip, median of repeats.

Command line (writes ``<out>/pipeline_<category>.json`` and PNG plots)::

    python -m core.evaluation_pipeline --category walking --model sample_data/models/walking \\
        --data sample_data/mocap/walking --out eval [--quick]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import skeleton as sk
from .analysis import (G, bone_length_stats, foot_penetration, foot_sliding, lumbar_effort)
from .camera import camera_path_errors, nominal_focal_px
from .errors import CancelledError, InvalidValueError, MonoKineticsError
from .evaluation import robustness_summary
from .jointmodel import JointModel, _jsonable, stature
from .metrics import _kabsch, mpjpe, rigid_align, sequence_errors
from .nrsfm.solver import reconstruct
from .nrsfm.synthetic import CameraPath as SynthCameraPath
from .nrsfm.synthetic import project, random_camera_path
from .pipeline import INTEGRATOR, REFINE, REFINE_MODE_CHOICES
from .physics.model import BodyModel, mean_bone_lengths
from .types import Motion3D

__all__ = ["PipelineEvalSettings", "run_pipeline_evaluation", "final_errors",
           "rigid_transform", "cycle_curves", "targets_block", "TARGETS", "main"]

IMAGE_SIZE = (1920, 1080)
#: Targets of issue 5 (final stage, held-out sequences).
TARGETS = {
    "final_3d_error_paper_m": {"walking": 0.15, "lifting": 0.18},
    "paper_reported_3d_error_m": {"walking": 0.219, "lifting": 0.257},
    "bone_length_std_m": 0.001,
    "heel_penetration_m": 0.01,
    "camera_position_m": 0.3,
    "camera_angle_deg": 5.0,
    "noise_stable_level": 0.2,
    "occlusion_stable_level": 0.4,
    "subject01_knee_r": 0.7,
    "subject01_vgrf_rmse_percent_bw": 15.0,
    "inference_100_frames_s": 2.0,
    "knn_plus_simulation_s": 0.5,
}
SUBJECT01 = Path(__file__).resolve().parents[1] / "sample_data" / "opensim" / "subject01_walk.npz"
SUBJECT01_ID = SUBJECT01.parent / "Gait10dof18musc" / "subject01_walk_ID.sto"
SUBJECT01_MASS = 72.6
CURVE_POINTS = 101


@dataclass
class PipelineEvalSettings:
    """What :func:`run_pipeline_evaluation` does.

    Attributes
    ----------
    seeds : seeds of the static cameras and of the noise / occlusion draws.
    noise_levels, occlusion_levels : sweep levels (fractions; 0 is the static run).
    camera_paths : number of random moving camera paths (at least one per test sequence).
    max_sequences : evaluate only the first test sequences (every clip still trains the others).
    include_synthetic : also test the model's synthetic sequences.
    body_height : ``"truth"`` (the test subject's measured stature) or ``"model"``.
    body_mass : kg (default: the model's training mass).
    camera_model : the pipeline's ``camera_model``.
    nrsfm_options : extra keyword arguments of :func:`core.nrsfm.reconstruct`.
    subject01 : run the OpenSim subject01 comparison (walking models only).
    subject01_cameras : random static cameras of that comparison.
    effort_groups : ``{"bent_back": [clips], "bent_knees": [clips]}``; default from the
        ``technique`` of the model's sequences (lifting models).
    effort_cameras : random static cameras per lift for E_lv.
    effort_mocap_fit : fit Theta to the mocap of every E_lv lift (:func:`core.train.fit_sequence`).
    timing_frames, timing_repeats : the speed measurement (clip length, repeats).
    theta_choice : the pipeline's ``theta_choice`` (``"phase"``: per phase the candidate
        springs closest to the clip's NRSfM; ``"best"``: one whole Theta chosen so;
        ``"first"``: the paper's k-NN regression).
    refine : the pipeline's ``refine`` (rounds of rest-angle refinement per phase; 0: off).
    refine_modes : the pipeline's ``refine_modes`` (``"auto"``, or ``"offset"`` and/or
        ``"gauss-newton"``).
    integrator : the pipeline's ``integrator`` (``"rosw"`` or ``"dp5"``).
    run_timeout_s : CPU seconds after which one pipeline run is stopped and counted as failed
        (``timeout``): a stiff regressed Theta can make the simulation crawl for minutes before
        it fails (None: no limit).  300 s: a 100-frame walk takes about 40 s with the refined
        passes of ``refine`` (15 s without), about twice that under the evaluation's load.
    jobs : worker processes for the pipeline runs (1: all in this process).  The runs are
        independent (each draws its cameras and noise from its own seed), so any number of
        jobs gives the same numbers; only the timing block always runs in this process, after
        the others.  Needs the ``fork`` start method (Linux, macOS).
    """

    seeds: Tuple[int, ...] = (0,)
    noise_levels: Tuple[float, ...] = (0.0, 0.1, 0.2, 0.3)
    occlusion_levels: Tuple[float, ...] = (0.0, 0.2, 0.4, 0.5)
    camera_paths: int = 50
    max_sequences: Optional[int] = None
    include_synthetic: bool = False
    body_height: str = "truth"
    body_mass: Optional[float] = None
    camera_model: str = "auto"
    nrsfm_options: Dict[str, object] = field(default_factory=dict)
    subject01: bool = True
    subject01_cameras: int = 10
    effort_groups: Optional[Dict[str, List[str]]] = None
    effort_cameras: int = 5
    effort_mocap_fit: bool = True
    timing_frames: int = 100
    timing_repeats: int = 3
    theta_choice: str = "phase"
    refine: int = REFINE
    refine_modes: Union[str, Tuple[str, ...]] = "auto"
    integrator: str = INTEGRATOR
    run_timeout_s: Optional[float] = 300.0
    jobs: int = 1

    @classmethod
    def quick(cls, **changes) -> "PipelineEvalSettings":
        """3 test sequences, one seed, 2 sweep levels each, few cameras (CI / smoke runs)."""
        base = dict(max_sequences=3, noise_levels=(0.0, 0.2), occlusion_levels=(0.0, 0.4),
                    camera_paths=3, subject01_cameras=2, effort_cameras=1,
                    effort_mocap_fit=False, timing_repeats=1)
        base.update(changes)
        return cls(**base)


# ----------------------------------------------------------------------------------------------
# metrics (hand-checkable helpers)
# ----------------------------------------------------------------------------------------------
def _centred(pos: np.ndarray) -> np.ndarray:
    pos = np.asarray(pos, dtype=float)
    return pos - np.nanmean(pos, axis=1, keepdims=True)


def final_errors(final_world: np.ndarray, truth_world: np.ndarray) -> Dict[str, float]:
    """3D errors of the simulated joints (with translation) against the mocap (with
    translation), both (F, J, 3) in their own world frames (see the module doc).

    Returns :func:`core.metrics.sequence_errors` of the per-frame centred poses (``paper``,
    ``mpjpe``, ``pa_mpjpe`` after one rigid alignment) plus ``with_translation_mpjpe`` and
    ``root_translation_m`` (pelvis = joint 0 distance) after one rigid alignment of the
    uncentred trajectories.
    """
    final_world = np.asarray(final_world, dtype=float)
    truth_world = np.asarray(truth_world, dtype=float)
    out = sequence_errors(_centred(final_world), _centred(truth_world))
    aligned = rigid_align(final_world, truth_world)
    out["with_translation_mpjpe"] = mpjpe(aligned, truth_world)
    root = sk.JOINT_INDEX["pelvis"] if final_world.shape[1] == len(sk.JOINTS) else 0
    d = np.linalg.norm(aligned[:, root] - truth_world[:, root], axis=1)
    out["root_translation_m"] = float(np.nanmean(d))
    return out


def rigid_transform(src: np.ndarray, dst: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """The rotation R (det +1) and translation t minimising ``sum ||R x + t - y||^2`` over the
    finite point pairs of ``src`` and ``dst`` (any shape (..., 3)); Kabsch, no scale."""
    a = np.asarray(src, dtype=float).reshape(-1, 3)
    b = np.asarray(dst, dtype=float).reshape(-1, 3)
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    if ok.sum() < 3:
        raise InvalidValueError("rigid_transform needs at least 3 finite point pairs")
    a, b = a[ok], b[ok]
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    R = _kabsch(a - ca, b - cb)
    return R, cb - R @ ca


def cycle_curves(curves: Sequence[np.ndarray], n_points: int = CURVE_POINTS
                 ) -> Dict[str, List[float]]:
    """Curves of any lengths resampled onto ``n_points`` of normalised time (0-100 %), with
    their mean and (population) std per point."""
    x = np.linspace(0.0, 1.0, n_points)
    rows = []
    for c in curves:
        c = np.asarray(c, dtype=float).reshape(-1)
        if c.size < 2 or not np.isfinite(c).all():
            continue
        rows.append(np.interp(x, np.linspace(0.0, 1.0, c.size), c))
    if not rows:
        return {"percent": (100 * x).tolist(), "mean": [], "std": [], "n": 0}
    a = np.array(rows)
    return {"percent": (100 * x).tolist(), "mean": a.mean(axis=0).tolist(),
            "std": a.std(axis=0).tolist(), "n": int(len(rows))}


def _stats(values) -> Dict[str, Optional[float]]:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "std": None, "median": None, "max": None, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std()), "median": float(np.median(v)),
            "max": float(v.max()), "n": int(v.size)}


# ----------------------------------------------------------------------------------------------
# test sequences
# ----------------------------------------------------------------------------------------------
@dataclass
class _TestSeq:
    index: int            # in the joint model
    clip: str
    start: int
    stop: int
    positions: np.ndarray  # (F, 21, 3) raw mocap world frame, canonical joint order
    fps: float
    synthetic: bool
    technique: Optional[str]

    @property
    def label(self) -> str:
        return f"{self.clip} frames {self.start}-{self.stop - 1}"


def _canonical_positions(motion: Motion3D) -> np.ndarray:
    missing = [j for j in sk.JOINTS if j not in motion.joints]
    if missing:
        raise InvalidValueError("test clip lacks a canonical joint", path=motion.source or None,
                                joint=missing[0])
    return np.asarray(motion.positions, dtype=float)[:, [motion.joints.index(j)
                                                         for j in sk.JOINTS]]


def _test_sequences(jm: JointModel, clips, include_synthetic: bool) -> List[_TestSeq]:
    by_name = {c: m for c, _, m, _ in clips}
    out = []
    for i, s in enumerate(jm.sequences):
        if s.get("synthetic") and (not include_synthetic or s.get("derived_from")):
            continue  # variants derived from a real clip are never test sequences
        clip = s.get("derived_from") or s["clip"]
        if clip not in by_name:
            raise InvalidValueError(f"clip {clip!r} of the model is not among the given clips")
        a, b = (int(v) for v in s["frames"])
        m = by_name[clip]
        pos = _canonical_positions(m)[a:b]
        out.append(_TestSeq(index=i, clip=clip, start=a, stop=b, positions=pos, fps=float(m.fps),
                            synthetic=bool(s.get("synthetic")), technique=s.get("technique")))
    return out


def _height_of(pos: np.ndarray) -> float:
    return float(stature(mean_bone_lengths(pos, sk.JOINTS)))


# ----------------------------------------------------------------------------------------------
# one pipeline run
# ----------------------------------------------------------------------------------------------
def _static_tracks(seq: "_TestSeq", seed: int, kind: Optional[str] = None, level: float = 0.0):
    """``(tracks, truth_cam, path)``: the sequence seen by its static camera of ``seed``, with
    the sweep's 2D noise (``kind="noise"``: ``level`` times the projected body height) or
    occlusion (``kind="occlusion"``) and its own random draw, or clean (``kind=None``)."""
    pos = seq.positions
    path = _camera(pos.mean(axis=1), np.random.default_rng([seed, seq.index, 0]), moving=False)
    kw = {}
    if kind is not None:
        kw["rng"] = np.random.default_rng([seed, seq.index, 11, int(round(level * 1000)),
                                           int(kind == "noise")])
        if kind == "noise":
            z_extent = float(np.nanmax(pos[..., 2]) - np.nanmin(pos[..., 2]))
            kw["noise_px"] = level * z_extent * float(np.mean(path.scales))
        else:
            kw["occlusion"] = level
    tracks, truth_cam = project(pos, sk.JOINTS, path, fps=seq.fps, image_size=IMAGE_SIZE,
                                source=seq.label, **kw)
    return tracks, truth_cam, path


def _moving_tracks(seq: "_TestSeq", j: int):
    """``(tracks, truth_cam, path)``: the sequence seen along the harness's moving camera
    path ``j`` (noise-free)."""
    path = _camera(seq.positions.mean(axis=1), np.random.default_rng([j, seq.index, 1]),
                   moving=True)
    tracks, truth_cam = project(seq.positions, sk.JOINTS, path, fps=seq.fps,
                                image_size=IMAGE_SIZE, source=seq.label)
    return tracks, truth_cam, path


def _camera(centres: np.ndarray, rng: np.random.Generator, moving: bool) -> SynthCameraPath:
    return random_camera_path(centres, rng, moving=moving,
                              focal_px=nominal_focal_px(IMAGE_SIZE), image_size=IMAGE_SIZE)


def _contact_metrics(res, rec, scale: float, jm: JointModel, body_mass: float) -> dict:
    """Penetration of the simulated contact points below z = 0 and their sliding under load."""
    from .physics import contact_positions
    rough = np.asarray(rec.body_poses, dtype=float) * scale
    body = BodyModel.from_motion(Motion3D(positions=rough, fps=res.fps, joints=rec.joints),
                                 body_mass=float(body_mass),
                                 table=jm.anthropometry.get("table", "de_leva_male"),
                                 contact=jm.anthropometry.get("contact", "sole4"))
    cp = contact_positions(body, res.q)                       # (F, P, 3)
    names = list(body.contact_names)
    pen = np.maximum(-cp[..., 2], 0.0)
    heel = [i for i, n in enumerate(names) if "heel" in n]
    fz = np.asarray(res.contact_forces)[..., 2]
    vel = np.gradient(cp[..., :2], 1.0 / res.fps, axis=0) if len(cp) > 1 else \
        np.zeros_like(cp[..., :2])
    speed = np.linalg.norm(vel, axis=-1)
    loaded = fz > 10.0
    return {"contact_penetration_max_m": float(pen.max()),
            "heel_penetration_max_m": float(pen[:, heel].max()) if heel else None,
            "heel_penetration_mean_m": float(pen[:, heel].max(axis=1).mean()) if heel else None,
            "contact_sliding_m_s": float(speed[loaded].mean()) if loaded.any() else None}


def _run_one(tracks, truth_world: np.ndarray, truth_cam: np.ndarray, jm: JointModel, *,
             body_height: Optional[float], body_mass: float, st: PipelineEvalSettings,
             cam_path: Optional[SynthCameraPath] = None, keep: bool = False,
             outer_cancel: Optional[Callable[[], bool]] = None):
    """One pipeline run and every per-run metric; ``(metrics, result or None)``."""
    from .pipeline import run
    opts = dict(st.nrsfm_options)
    opts.setdefault("n_bases", jm.n_bases)
    info: dict = {}
    tim: dict = {}
    c0 = time.process_time()
    timed_out = [False]

    def over_budget() -> bool:
        if outer_cancel is not None and outer_cancel():
            return True
        if st.run_timeout_s and time.process_time() - c0 > st.run_timeout_s:
            timed_out[0] = True
            return True
        return False

    try:
        # the pipeline's own NRSfM (deterministic: the same call as inside core.pipeline.run)
        rec = reconstruct(tracks, jm.motion_model, **opts)
        res = run(tracks, jm, body_height=body_height, body_mass=body_mass,
                  camera_model=st.camera_model, nrsfm_options=st.nrsfm_options, info=info,
                  theta_choice=st.theta_choice, refine=st.refine,
                  refine_modes=st.refine_modes, integrator=st.integrator, timings=tim,
                  should_cancel=over_budget)
    except CancelledError:
        if not timed_out[0]:
            raise
        return {"failed": f"timeout: the run exceeded {st.run_timeout_s:g} s of CPU time "
                          "(a stiff simulation; see run_timeout_s)", "timeout": True}, None
    except MonoKineticsError as exc:
        return {"failed": f"{type(exc).__name__}: {exc}"}, None
    scale = float(info.get("scale", 1.0))
    joints = list(res.joints)
    order = [rec.joints.index(j) for j in joints]
    nrsfm_cam = np.asarray(rec.poses, dtype=float)[:, order] * scale
    e_n = sequence_errors(nrsfm_cam, truth_cam)
    e_n["unscaled_paper"] = sequence_errors(np.asarray(rec.poses)[:, order], truth_cam)["paper"]
    e_f = final_errors(res.positions, truth_world)
    bones_f = bone_length_stats(res.positions, joints)
    bones_n = bone_length_stats(np.asarray(rec.body_poses)[:, order] * scale, joints)
    pen_f = foot_penetration(res.positions, joints)
    pen_n = foot_penetration(res.nrsfm_positions, joints)
    sl_f = foot_sliding(res.positions, joints, res.fps, ground=None)
    sl_n = foot_sliding(res.nrsfm_positions, joints, res.fps, ground=None)
    sl_t = foot_sliding(truth_world, joints, res.fps, ground=None)
    m = {
        "final": {k: e_f[k] for k in ("paper", "mpjpe", "pa_mpjpe", "with_translation_mpjpe",
                                      "root_translation_m")},
        "nrsfm": {k: e_n[k] for k in ("paper", "mpjpe", "pa_mpjpe", "unscaled_paper")},
        "bone_std": {"final_mean_m": bones_f["mean_std_m"], "final_max_m": bones_f["max_std_m"],
                     "nrsfm_mean_m": bones_n["mean_std_m"], "nrsfm_max_m": bones_n["max_std_m"]},
        "feet": {"final_joint_penetration_max_m": pen_f["max_m"],
                 "nrsfm_joint_penetration_max_m": pen_n["max_m"],
                 "final_sliding_m_s": sl_f["mean_speed_m_s"],
                 "nrsfm_sliding_m_s": sl_n["mean_speed_m_s"],
                 "truth_sliding_m_s": sl_t["mean_speed_m_s"]},
        "knn_distance": float(res.knn_distance),
        "theta_source": info.get("theta_source"),
        "timing_mode": info.get("timing"),
        "neighbours": info.get("neighbour_clips"),
        "scale": scale,
        "reprojection_px": float(res.reprojection_px),
        "warnings": len(res.warnings),
        "search_to_output_joint_change_m": info.get("search_to_output_joint_change_m"),
        "seconds": tim.get("total"),
        "seconds_cpu": tim.get("total_cpu"),
    }
    try:
        m["feet"].update(_contact_metrics(res, rec, scale, jm, body_mass))
    except MonoKineticsError as exc:  # pragma: no cover - the pipeline built the same body
        m["feet"]["contact_error"] = str(exc)
    if cam_path is not None:
        m.update(_camera_metrics(res, tracks, truth_world, cam_path))
    return m, (res if keep else None)


def _camera_metrics(res, tracks, truth_world: np.ndarray, cam_path: SynthCameraPath) -> dict:
    """``camera`` (the recovered path against the truth, after the body's rigid alignment)
    and ``camera_weak`` (weak perspective forced, the model the input was made with; the same
    smoothing) of one run."""
    if res.camera is None:
        return {"camera": {"failed": "camera path not recovered"}}
    R, t = rigid_transform(res.positions, truth_world)
    out = {"camera": camera_path_errors(res.camera, cam_path, transform=(R, t))}
    out["camera"]["model"] = res.camera.model
    if res.camera.model == "weak_perspective":
        out["camera_weak"] = dict(out["camera"])
        return out
    from .camera import recover_camera_path
    try:
        weak = recover_camera_path(res.positions, tracks, joints=res.joints,
                                   model="weak_perspective", smooth=0.1)
        out["camera_weak"] = camera_path_errors(weak, cam_path, transform=(R, t))
    except MonoKineticsError as exc:
        out["camera_weak"] = {"failed": str(exc)}
    return out


# ----------------------------------------------------------------------------------------------
# running the runs: in this process, or in forked worker processes
# ----------------------------------------------------------------------------------------------
_TASKS: List[Callable[[], object]] = []     # the plan a forked worker inherits


def _call_task(i: int):
    return _TASKS[i]()


def _execute(tasks: Sequence[Tuple[Callable[[], object], str]], jobs: int,
             tick: Callable[[str], None]) -> list:
    """Run ``tasks`` (``(callable, progress message)`` pairs) and return their results in
    order, calling ``tick(message)`` as each one is collected.  With ``jobs`` > 1 they run in
    that many forked processes, which inherit the callables (closures need not pickle; their
    results must).  A ``tick`` that raises (cancel) stops the workers.  The workers keep the
    BLAS threading of this process: limiting them to one thread changes the rounding of some
    products (about 1e-13), and the runs are meant to give bit for bit the numbers of ``jobs=1``."""
    global _TASKS
    if int(jobs) <= 1 or len(tasks) <= 1:
        out = []
        for fn, msg in tasks:
            out.append(fn())
            tick(msg)
        return out
    import multiprocessing as mp
    try:
        ctx = mp.get_context("fork")
    except ValueError as exc:  # pragma: no cover - Windows
        raise InvalidValueError(f"jobs={jobs} needs the 'fork' start method: {exc}") from exc
    _TASKS = [fn for fn, _ in tasks]
    out = []
    try:
        with ctx.Pool(min(int(jobs), len(tasks))) as pool:
            for (_, msg), r in zip(tasks, pool.imap(_call_task, range(len(tasks)))):
                out.append(r)
                tick(msg)
    finally:
        _TASKS = []
    return out


# ----------------------------------------------------------------------------------------------
# the blocks
# ----------------------------------------------------------------------------------------------
def _bucket_summary(runs: List[dict]) -> dict:
    ok = [r for r in runs if "failed" not in r]
    out: Dict[str, object] = {"n_runs": len(runs), "n_failed": len(runs) - len(ok),
                              "failures": [r["failed"] for r in runs if "failed" in r][:10]}
    for stage in ("final", "nrsfm"):
        keys = ok[0][stage].keys() if ok else []
        out[stage] = {k: _stats([r[stage][k] for r in ok]) for k in keys}
    for grp in ("bone_std", "feet"):
        keys = sorted({k for r in ok for k in r[grp] if not k.endswith("error")})
        out[grp] = {k: _stats([r[grp].get(k) for r in ok]) for k in keys}
    out["knn_distance"] = _stats([r["knn_distance"] for r in ok])
    out["seconds"] = _stats([r["seconds"] for r in ok])
    out["seconds_cpu"] = _stats([r["seconds_cpu"] for r in ok])
    out["theta_sources"] = {s: sum(r["theta_source"] == s for r in ok)
                            for s in sorted({str(r["theta_source"]) for r in ok})}
    out["warp_runs"] = int(sum(r.get("timing_mode") == "warp" for r in ok))
    for key in ("camera", "camera_weak"):
        cams = [r[key] for r in ok if isinstance(r.get(key), dict) and "failed" not in r[key]]
        if not cams:
            continue
        out[key] = {k: _stats([c[k] for c in cams])
                    for k in ("position_m", "position_median_m", "angle_deg", "rotation_deg")}
        out[key]["n_paths"] = len(cams)
        if key == "camera":
            out[key]["models"] = {m: sum(c["model"] == m for c in cams)
                                  for m in sorted({c["model"] for c in cams})}
    out["n_timeouts"] = int(sum(bool(r.get("timeout")) for r in runs))
    return out


def _sweep_rows(per_level: Dict[float, List[dict]], stage: str) -> List[dict]:
    rows = []
    for lv in sorted(per_level):
        ok = [r for r in per_level[lv] if "failed" not in r]
        row: Dict[str, object] = {"level": float(lv), "n": len(ok),
                                  "n_failed": len(per_level[lv]) - len(ok),
                                  "failures": [r["failed"] for r in per_level[lv]
                                               if "failed" in r][:5]}
        for k in ("paper", "mpjpe"):
            s = _stats([r[stage][k] for r in ok])
            row[f"{k}_mean"], row[f"{k}_std"] = s["mean"], s["std"]
        rows.append(row)
    return rows


def _subject01(jm: JointModel, st: PipelineEvalSettings, tick, cancel=None) -> dict:
    """OpenSim subject01 from monocular projections (see the module doc)."""
    from .io.opensim import read_opensim_table
    from .physics.fit_data import (OPENSIM_ID_TORQUES, PLATE_SIDES, curve_agreement,
                                   plate_forces_at_frames, plate_strike_cycles,
                                   treadmill_to_overground)
    from .segmentation import gait_cycles
    raw = Motion3D.load_npz(SUBJECT01)
    motion, belt = treadmill_to_overground(raw)
    plates = plate_forces_at_frames(motion)
    cycles = plate_strike_cycles(plates["left"][:, 2], motion.fps)
    how = "left plate strikes (vertical force crossing 20 N)"
    if not cycles:
        cycles, how = gait_cycles(motion, "l"), "core.segmentation.gait_cycles (left)"
    if not cycles:
        return {"skipped": "no left gait cycle in the subject01 trial"}
    a, b = cycles[0]
    allpos = _canonical_positions(motion)
    pos = allpos[a:b]
    height = _height_of(allpos)
    mass = SUBJECT01_MASS
    bw = mass * G
    ref = read_opensim_table(SUBJECT01_ID)
    centres = pos.mean(axis=1)
    per_cam = []
    curves = {"knee_l": [], "vgrf_l": []}

    def camera_run(c: int):
        rng = np.random.default_rng([c, 1001])
        path = _camera(centres, rng, moving=False)
        tracks, truth_cam = project(pos, sk.JOINTS, path, fps=motion.fps,
                                    image_size=IMAGE_SIZE, source=f"subject01 camera {c}")
        return _run_one(tracks, pos, truth_cam, jm, body_height=height, body_mass=mass,
                        st=st, keep=True, outer_cancel=cancel)
    tasks = [(lambda c=c: camera_run(c), f"subject01: camera {c}")
             for c in range(int(st.subject01_cameras))]
    for m, res in _execute(tasks, st.jobs, tick):
        if res is None:
            per_cam.append(m)
            continue
        for joint, (dof, col, sign) in OPENSIM_ID_TORQUES.items():
            for s in ("l", "r"):
                mod = res.torques[:, sk.DOF_NAMES.index(f"{s}_{dof}")] / mass
                rf = sign * ref.column(col.format(s=s))[a:b] / mass
                m[f"{joint}_{s}"] = curve_agreement(mod, rf)
        for i, s in enumerate(("l", "r")):
            fz = res.foot_forces[:, i, 2] / bw * 100.0
            m[f"vgrf_{s}"] = curve_agreement(fz, plates[PLATE_SIDES[s]][a:b, 2] / bw * 100.0)
        curves["knee_l"].append(res.torques[:, sk.DOF_NAMES.index("l_shank.flexion")] / mass)
        curves["vgrf_l"].append(res.foot_forces[:, 0, 2] / bw * 100.0)
        per_cam.append(m)
    ok = [m for m in per_cam if "failed" not in m]
    out: Dict[str, object] = {
        "cycle_frames": [a, b], "cycle_detection": how, "fps": motion.fps,
        "belt_velocity_m_s": [float(v) for v in belt], "body_mass_kg": mass,
        "body_height_m": height, "n_cameras": len(per_cam), "n_failed": len(per_cam) - len(ok),
        "failures": [m["failed"] for m in per_cam if "failed" in m],
        "final_paper_m": _stats([m["final"]["paper"] for m in ok]),
        "nrsfm_paper_m": _stats([m["nrsfm"]["paper"] for m in ok]),
        "knn_distance": _stats([m["knn_distance"] for m in ok]),
        "theta_sources": [m["theta_source"] for m in ok],
    }
    agree = {}
    keys = [f"{j}_{s}" for j in OPENSIM_ID_TORQUES for s in ("l", "r")] + ["vgrf_l", "vgrf_r"]
    for key in keys:
        agree[key] = {"r": _stats([m[key]["r"] for m in ok]),
                      "rmse": _stats([m[key]["rmse"] for m in ok]),
                      "unit": "% BW" if key.startswith("vgrf") else "N m/kg"}
    out["agreement"] = agree
    ref_knee = -ref.column("knee_angle_l_moment")[a:b] / mass     # model convention (flexion +)
    out["curves"] = {"knee_l_model_mean": cycle_curves(curves["knee_l"]),
                     "knee_l_reference_id": cycle_curves([ref_knee]),
                     "vgrf_l_model_mean": cycle_curves(curves["vgrf_l"]),
                     "vgrf_l_plate": cycle_curves([plates["left"][a:b, 2] / bw * 100.0])}
    return out


def _effort_groups(jm: JointModel, st: PipelineEvalSettings) -> Dict[str, List[str]]:
    if st.effort_groups is not None:
        return {k: list(v) for k, v in st.effort_groups.items()}
    groups: Dict[str, List[str]] = {}
    for s in jm.sequences:
        t = s.get("technique")
        if t in ("bent_back", "bent_knees") and not s.get("synthetic"):
            groups.setdefault(t, [])
            if s["clip"] not in groups[t]:
                groups[t].append(s["clip"])
    return groups if len(groups) == 2 else {}


def _train_settings(jm: JointModel):
    from dataclasses import fields
    from .train import TrainSettings
    saved = dict(jm.training.get("settings") or {})
    names = {f.name for f in fields(TrainSettings)}
    kw = {k: v for k, v in saved.items() if k in names}
    if not kw:
        kw = dict(category=jm.category, physics_category=jm.physics_category, quick=True,
                  body_mass=jm.body_mass, table=jm.anthropometry.get("table", "de_leva_male"),
                  contact=jm.anthropometry.get("contact", "sole4"),
                  n_components=jm.n_components, n_bases=jm.n_bases,
                  rtol=jm.simulation["rtol"], atol=jm.simulation["atol"],
                  max_step=jm.simulation["max_step"])
    kw["category"], kw["physics_category"] = jm.category, jm.physics_category
    return TrainSettings(**kw)


def _mocap_effort(seq: _TestSeq, jm: JointModel, do_fit: bool) -> dict:
    """E_lv of a lift from its mocap: ID with estimated contact, and the Eq. 10 fit."""
    from .physics.fit import estimate_floor, inverse_dynamics_torques, prepare_target
    from .train import TrainingSequence, canonicalise, fit_sequence, simulate_theta
    motion = canonicalise(Motion3D(positions=seq.positions, fps=seq.fps, joints=sk.JOINTS,
                                   source=seq.label))
    tset = _train_settings(jm)
    body = BodyModel.from_motion(motion, tset.body_mass, table=tset.table, contact=tset.contact)
    out: dict = {}
    q, qd, qdd, fps, _ = prepare_target(body, motion, cutoff_hz=tset.cutoff_hz)
    floor = estimate_floor(body, q, fps)
    tau, _, _ = inverse_dynamics_torques(body, q, qd, qdd, floor)
    lum = tau[:, body.dof_index("trunk.flexion") - 6]
    out["id"] = {"e_lv": lumbar_effort(lum, fps), "e_lv_mean": lumbar_effort(lum, fps,
                                                                            kind="mean"),
                 "lumbar_torque": lum.tolist()}
    if do_fit:
        t0 = time.perf_counter()
        ts = TrainingSequence(motion=motion, clip=seq.clip, file=seq.label, start=seq.start,
                              stop=seq.stop)
        try:
            fit = fit_sequence(ts, tset)
            sim = simulate_theta(fit.theta, fit.reference_pose, fit.edges, seq.fps,
                                 motion.n_frames, jm.physics_category, tset)
            lum = -sim.lumbar_flexion_torque()
            out["fit"] = {"e_lv": lumbar_effort(lum, seq.fps),
                          "e_lv_mean": lumbar_effort(lum, seq.fps, kind="mean"),
                          "mean_joint_error_m": fit.diagnostics.get("mean_joint_error_m"),
                          "seconds": time.perf_counter() - t0,
                          "settings": "the model's training settings (quick=%s)" % tset.quick,
                          "lumbar_torque": lum.tolist()}
        except MonoKineticsError as exc:
            out["fit"] = {"failed": str(exc)}
    return out


def _efforts(jm: JointModel, clips, tests: List[_TestSeq], st: PipelineEvalSettings,
             tick, folds: Dict[str, JointModel], cancel=None) -> dict:
    from .train import leave_out
    groups = _effort_groups(jm, st)
    if not groups:
        return {"skipped": "no bent_back / bent_knees groups in the model"}
    by_clip: Dict[str, List[_TestSeq]] = {}
    for t in tests:
        by_clip.setdefault(t.clip, []).append(t)
    mass = float(st.body_mass or jm.body_mass)

    def camera_run(seq: _TestSeq, fold: JointModel, c: int):
        height = _height_of(seq.positions) if st.body_height == "truth" else None
        rng = np.random.default_rng([c, seq.index, 2002])
        path = _camera(seq.positions.mean(axis=1), rng, moving=False)
        tracks, truth_cam = project(seq.positions, sk.JOINTS, path, fps=seq.fps,
                                    image_size=IMAGE_SIZE, source=seq.label)
        m, res = _run_one(tracks, seq.positions, truth_cam, fold, body_height=height,
                          body_mass=mass, st=st, keep=True, outer_cancel=cancel)
        if res is None:
            return m, None
        return m, {"e_lv": res.e_lv, "fps": res.fps,
                   "lumbar_torque": np.asarray(res.lumbar_torque, dtype=float)}
    plan = []           # (group, clip, seq)
    tasks = []          # per lift: its cameras, then its mocap
    for group, names in groups.items():
        for clip in names:
            if clip not in folds:
                folds[clip] = leave_out(jm, clips, [clip])
            for seq in by_clip.get(clip, []):
                plan.append((group, clip, seq))
                for c in range(int(st.effort_cameras)):
                    tasks.append((lambda seq=seq, fold=folds[clip], c=c: camera_run(seq, fold, c),
                                  f"E_lv {seq.label}: camera {c}"))
                tasks.append((lambda seq=seq: _mocap_effort(seq, jm, st.effort_mocap_fit),
                              f"E_lv {seq.label}: mocap"))
    results = iter(_execute(tasks, st.jobs, tick))
    lifts = []
    for group, clip, seq in plan:
        mono, curves = [], []
        for c in range(int(st.effort_cameras)):
            m, res = next(results)
            if res is None:
                mono.append({"failed": m["failed"]})
                continue
            mono.append({"e_lv": res["e_lv"],
                         "e_lv_mean": lumbar_effort(res["lumbar_torque"], res["fps"],
                                                    kind="mean"),
                         "final_paper": m["final"]["paper"],
                         "theta_source": m["theta_source"],
                         "neighbours": m["neighbours"]})
            curves.append(res["lumbar_torque"])
        mocap = next(results)
        ok = [r for r in mono if "failed" not in r]
        lifts.append({
            "clip": clip, "group": group, "frames": [seq.start, seq.stop],
            "fps": seq.fps, "monocular": {
                "e_lv": _stats([r["e_lv"] for r in ok]),
                "e_lv_mean": _stats([r["e_lv_mean"] for r in ok]),
                "final_paper_m": _stats([r["final_paper"] for r in ok]),
                "runs": mono,
                "lumbar_torque_mean": (np.mean([np.interp(
                    np.linspace(0, 1, seq.stop - seq.start),
                    np.linspace(0, 1, len(c)), c) for c in curves], axis=0).tolist()
                    if curves else [])},
            "mocap": mocap})
    ratio = {}
    g = list(groups)
    if "bent_back" in groups and "bent_knees" in groups:
        g = ["bent_back", "bent_knees"]

    def group_mean(group, getter):
        vals = [getter(l) for l in lifts if l["group"] == group]
        vals = [v for v in vals if v is not None]
        return float(np.mean(vals)) if vals else None

    getters = {
        "monocular": lambda l: l["monocular"]["e_lv"]["mean"],
        "mocap_fit": lambda l: (l["mocap"].get("fit") or {}).get("e_lv"),
        "mocap_id": lambda l: l["mocap"]["id"]["e_lv"],
        "monocular_mean_squared": lambda l: l["monocular"]["e_lv_mean"]["mean"],
        "mocap_fit_mean_squared": lambda l: (l["mocap"].get("fit") or {}).get("e_lv_mean"),
        "mocap_id_mean_squared": lambda l: l["mocap"]["id"]["e_lv_mean"],
    }
    for name, get in getters.items():
        a, b = group_mean(g[0], get), group_mean(g[1], get)
        ratio[name] = {f"{g[0]}_mean": a, f"{g[1]}_mean": b,
                       "ratio": (a / b) if (a is not None and b) else None}
    return {"groups": groups, "ratio_order": f"{g[0]} / {g[1]}", "paper_ratio": 1.5,
            "units": "e_lv: N^2 m^2 (sum over frames, the paper's); e_lv_mean: N^2 m^2 "
                     "(mean squared torque per frame)",
            "n_synthetic_sequences_in_model": int(np.sum(jm.synthetic)),
            "lifts": lifts, "group_means": ratio}


def _machine() -> dict:
    """The machine a figure was measured on (load average: of the last minute)."""
    return dict(platform=platform.platform(), processor=platform.processor(),
                python=platform.python_version(), numpy=np.__version__,
                cpu_count=os.cpu_count(),
                load_average=os.getloadavg()[0] if hasattr(os, "getloadavg") else None)


def _timing(jm: JointModel, clips, tests: List[_TestSeq], st: PipelineEvalSettings,
            tick) -> dict:
    """Time per stage of the full model on a ``timing_frames`` clip (median of repeats)."""
    from .pipeline import STAGES, run
    by_name = {c: m for c, _, m, _ in clips}
    order = [t.clip for t in tests] + list(by_name)
    pick = None
    for c in order:
        m = by_name.get(c)
        if m is not None and m.n_frames >= st.timing_frames:
            pos = _canonical_positions(m)
            start = 0
            if not np.isfinite(pos[:st.timing_frames]).all():
                continue
            pick = (c, start, pos[start:start + st.timing_frames], float(m.fps))
            break
    if pick is None:
        longest = max(tests, key=lambda t: t.stop - t.start)
        pick = (longest.clip, longest.start, longest.positions, longest.fps)
    clip, start, pos, fps = pick
    rng = np.random.default_rng([0, 3003])
    path = _camera(pos.mean(axis=1), rng, moving=False)
    tracks, _ = project(pos, sk.JOINTS, path, fps=fps, image_size=IMAGE_SIZE, source=clip)
    rows = []
    for r in range(max(1, int(st.timing_repeats))):
        tim: dict = {}
        info: dict = {}
        c0 = time.process_time()

        def over() -> bool:
            return bool(st.run_timeout_s) and time.process_time() - c0 > st.run_timeout_s
        try:
            run(tracks, jm, body_height=_height_of(pos), body_mass=float(st.body_mass or
                                                                         jm.body_mass),
                camera_model=st.camera_model, nrsfm_options=st.nrsfm_options, timings=tim,
                theta_choice=st.theta_choice, refine=st.refine,
                refine_modes=st.refine_modes, integrator=st.integrator, info=info,
                should_cancel=over)
        except (MonoKineticsError, CancelledError) as exc:
            rows.append({"failed": f"{type(exc).__name__}: {exc}"})
            tick(f"timing run {r + 1} failed")
            continue
        tim["timing_mode"] = info.get("timing")
        rows.append(tim)
        tick(f"timing run {r + 1}")
    ok = [r for r in rows if "failed" not in r]
    out: Dict[str, object] = {"clip": clip, "frames": int(len(pos)), "fps": fps,
                              "start_frame": start, "repeats": len(rows),
                              "failures": [r["failed"] for r in rows if "failed" in r],
                              "model": "the full model (timing only)"}
    if ok:
        med = {k: float(np.median([r[k] for r in ok])) for k in ok[0]
               if isinstance(ok[0][k], float)}
        out["wall_s"] = {s: med.get(s) for s in STAGES + ("total",)}
        out["cpu_s"] = {s: med.get(s + "_cpu") for s in STAGES + ("total",)}
        out["knn_plus_simulation_wall_s"] = med.get("knn", 0.0) + med.get("simulation", 0.0)
        out["knn_plus_simulation_cpu_s"] = med.get("knn_cpu", 0.0) + med.get("simulation_cpu",
                                                                             0.0)
        out["timing_mode"] = ok[0].get("timing_mode")
    out["refine"] = int(st.refine)
    out["refine_modes"] = (st.refine_modes if isinstance(st.refine_modes, str)
                           else list(st.refine_modes))
    return out


# ----------------------------------------------------------------------------------------------
# targets
# ----------------------------------------------------------------------------------------------
def _target(value, limit, op: str, note: str = "") -> dict:
    if value is None:
        return {"value": None, "target": f"{op} {limit}", "met": False,
                "note": (note + "; " if note else "") + "not measured"}
    met = value <= limit if op == "<=" else value < limit if op == "<" else value >= limit
    d = {"value": float(value), "target": f"{op} {limit}", "met": bool(met)}
    if note:
        d["note"] = note
    return d


def targets_block(result: dict) -> dict:
    """The issue-5 targets against a result of :func:`run_pipeline_evaluation`, each with its
    measured value and ``met`` (True / False; False when not measured)."""
    cat = result.get("category")                      # the 3D targets are per category
    phys = result.get("physics_category") or cat
    st = result.get("static", {})
    out: Dict[str, dict] = {}
    lim = TARGETS["final_3d_error_paper_m"].get(cat)
    val = ((st.get("final") or {}).get("paper") or {}).get("mean")
    if lim is not None:
        out["final_3d_error_paper_m"] = _target(
            val, lim, "<=", f"static cameras, held-out; paper "
                            f"{TARGETS['paper_reported_3d_error_m'][cat]} m")
    b = ((st.get("bone_std") or {}).get("final_max_m") or {}).get("max")
    out["bone_length_std_after_physics_m"] = _target(
        b, TARGETS["bone_length_std_m"], "<", "largest per-bone std of any run")
    h = ((st.get("feet") or {}).get("heel_penetration_max_m") or {}).get("mean")
    hmax = ((st.get("feet") or {}).get("heel_penetration_max_m") or {}).get("max")
    out["heel_penetration_m"] = _target(
        h, TARGETS["heel_penetration_m"], "<=",
        f"mean over runs of the deepest simulated heel contact point; worst run "
        f"{hmax if hmax is None else round(hmax, 4)} m")
    cam = (result.get("moving") or {}).get("camera") or {}
    out["camera_position_m"] = _target((cam.get("position_m") or {}).get("mean"),
                                       TARGETS["camera_position_m"], "<=",
                                       f"{cam.get('n_paths', 0)} moving paths; paper 0.6 m")
    out["camera_angle_deg"] = _target((cam.get("angle_deg") or {}).get("mean"),
                                      TARGETS["camera_angle_deg"], "<=", "paper 9.4 deg")
    rob = result.get("robustness", {}).get("final", {})
    noise_up = rob.get("noise_stable_up_to")
    occ_up = rob.get("occlusion_stable_up_to")
    out["noise_stable_20pct"] = _target(noise_up, TARGETS["noise_stable_level"], ">=",
                                        "final paper error within 20 % of the noise-free one "
                                        "at every level up to this one")
    out["occlusion_stable_40pct"] = _target(occ_up, TARGETS["occlusion_stable_level"], ">=",
                                            "same criterion for occluded points")
    s01 = result.get("subject01") or {}
    if phys == "walking":
        ag = s01.get("agreement") or {}
        knee = [((ag.get(f"knee_{s}") or {}).get("r") or {}).get("mean") for s in ("l", "r")]
        knee = [k for k in knee if k is not None]
        out["subject01_knee_moment_r"] = _target(min(knee) if knee else None,
                                                 TARGETS["subject01_knee_r"], ">=",
                                                 "lower of the two knees, mean over cameras")
        rm = [((ag.get(f"vgrf_{s}") or {}).get("rmse") or {}).get("mean") for s in ("l", "r")]
        rm = [r for r in rm if r is not None]
        out["subject01_vgrf_rmse_percent_bw"] = _target(
            max(rm) if rm else None, TARGETS["subject01_vgrf_rmse_percent_bw"], "<=",
            "worse foot, mean over cameras")
    tm = result.get("timing") or {}
    frames = tm.get("frames")
    note = f"CPU time of this process, {frames} frames (wall time in timing.wall_s)"
    out["inference_100_frames_s"] = _target((tm.get("cpu_s") or {}).get("total"),
                                            TARGETS["inference_100_frames_s"], "<=", note)
    out["knn_plus_simulation_s"] = _target(tm.get("knn_plus_simulation_cpu_s"),
                                           TARGETS["knn_plus_simulation_s"], "<=", note)
    return out


# ----------------------------------------------------------------------------------------------
# the evaluation
# ----------------------------------------------------------------------------------------------
def run_pipeline_evaluation(jm: JointModel, clips, settings: Optional[PipelineEvalSettings]
                            = None, *, progress: Optional[Callable[[float, str], None]] = None,
                            should_cancel: Optional[Callable[[], bool]] = None,
                            keep_examples: bool = True) -> dict:
    """Leave-one-sequence-out evaluation of the full pipeline (see the module doc).

    Parameters
    ----------
    jm : JointModel
        The trained model (every real clip of it must be in ``clips``).
    clips : list of ``(clip, file, Motion3D, info)`` (:func:`core.train.load_clips`)
    settings : PipelineEvalSettings

    Returns
    -------
    dict
        JSON-ready: ``static``, ``moving`` (bucket summaries: ``final`` / ``nrsfm`` errors,
        ``bone_std``, ``feet``, ``camera``, ...), ``noise`` / ``occlusion`` (``final`` and
        ``nrsfm`` rows), ``robustness``, ``per_sequence``, ``gait_curves`` (walking),
        ``subject01`` (walking), ``effort`` (lifting), ``timing``, ``targets``, ``settings``,
        ``model``, ``machine``; plus ``_examples`` (arrays for the plots, dropped from the JSON).
    """
    from .train import leave_out
    st = settings or PipelineEvalSettings()
    if st.body_height not in ("truth", "model"):
        raise InvalidValueError(f"body_height must be 'truth' or 'model', got {st.body_height!r}")
    t_start = time.perf_counter()
    all_tests = _test_sequences(jm, clips, st.include_synthetic)
    tests = list(all_tests)
    if not tests:
        raise InvalidValueError("the model has no sequence to test (all synthetic?)")
    if len(set(jm.clips)) < 2:
        raise InvalidValueError("leave-one-sequence-out needs a model of at least 2 clips")
    if st.max_sequences is not None:
        tests = tests[:int(st.max_sequences)]
    n = len(tests)
    n_paths = max(int(st.camera_paths), n)
    paths_of = {i: [j for j in range(n_paths) if j % n == i] for i in range(n)}
    levels_n = [lv for lv in st.noise_levels if lv > 0]
    levels_o = [lv for lv in st.occlusion_levels if lv > 0]
    walking = jm.physics_category == "walking"
    groups = _effort_groups(jm, st) if jm.physics_category == "lifting" else {}
    n_effort = sum(len([t for t in all_tests if t.clip in g]) for g in groups.values()) \
        * (int(st.effort_cameras) + 1)
    total = (n * len(st.seeds) * (1 + len(levels_n) + len(levels_o)) + n_paths
             + (int(st.subject01_cameras) if walking and st.subject01 and SUBJECT01.is_file()
                else 0) + n_effort + max(1, int(st.timing_repeats)))
    done = [0]

    def tick(msg: str) -> None:
        done[0] += 1
        if should_cancel is not None and should_cancel():
            raise CancelledError("evaluation cancelled")
        if progress is not None:
            progress(min(done[0] / total, 1.0), msg)

    mass = float(st.body_mass or jm.body_mass)
    folds: Dict[str, JointModel] = {}
    static: List[dict] = []
    moving: List[dict] = []
    sweeps = {"noise": {0.0: []}, "occlusion": {0.0: []}}
    for lv in levels_n:
        sweeps["noise"][lv] = []
    for lv in levels_o:
        sweeps["occlusion"][lv] = []
    per_seq = []
    knee_curves, vgrf_curves = [], []
    examples: Dict[str, object] = {}
    # the plan: every run of the tests, with what to do with its result (in this order)
    tasks: List[Tuple[Callable[[], object], str]] = []
    posts: List[Callable[[tuple], None]] = []

    def static_post(out, row: dict, first: bool, seq: _TestSeq) -> None:
        m, res = out
        static.append(m)
        sweeps["noise"][0.0].append(m)
        sweeps["occlusion"][0.0].append(m)
        row["static"].append({k: m[k] for k in ("final", "nrsfm", "knn_distance",
                                                "theta_source", "neighbours")}
                             if "failed" not in m else m)
        if res is not None and first:
            knee_curves.append(res.torques[:, sk.DOF_NAMES.index("l_shank.flexion")] / mass)
            vgrf_curves.append(res.foot_forces[:, 0, 2] / (mass * G) * 100.0)
            if keep_examples and "sequence" not in examples:
                examples["sequence"] = dict(label=seq.label, result=res, truth=seq.positions)

    def static_run(seq: _TestSeq, fold: JointModel, seed: int, kw: dict, keep: bool):
        tracks, truth_cam, path = _static_tracks(seq, seed)
        return _run_one(tracks, seq.positions, truth_cam, fold, cam_path=path, keep=keep, **kw)

    def sweep_run(seq: _TestSeq, fold: JointModel, seed: int, kind: str, lv: float, kw: dict):
        tracks, truth_cam, _ = _static_tracks(seq, seed, kind, lv)
        return _run_one(tracks, seq.positions, truth_cam, fold, **kw)

    def moving_run(seq: _TestSeq, fold: JointModel, j: int, kw: dict):
        tracks, truth_cam, path = _moving_tracks(seq, j)
        return _run_one(tracks, seq.positions, truth_cam, fold, cam_path=path, **kw)

    for i, seq in enumerate(tests):
        if seq.clip not in folds:
            folds[seq.clip] = leave_out(jm, clips, [seq.clip])
        fold = folds[seq.clip]
        height = _height_of(seq.positions) if st.body_height == "truth" else None
        fit_err = (jm.sequences[seq.index].get("fit") or {}).get("mean_joint_error_m")
        row = {"clip": seq.clip, "frames": [seq.start, seq.stop], "fps": seq.fps,
               "technique": seq.technique, "body_height_m": height,
               "training_fit_mean_joint_error_m": fit_err, "static": []}
        per_seq.append(row)
        kw = dict(body_height=height, body_mass=mass, st=st, outer_cancel=should_cancel)
        for seed in st.seeds:
            first = seed == st.seeds[0]
            tasks.append((lambda seq=seq, fold=fold, seed=seed, kw=kw, first=first:
                          static_run(seq, fold, seed, kw, first),
                          f"{seq.label}: static camera, seed {seed}"))
            posts.append(lambda out, row=row, first=first, seq=seq:
                         static_post(out, row, first, seq))
            for kind, levels in (("noise", levels_n), ("occlusion", levels_o)):
                for lv in levels:
                    tasks.append((lambda seq=seq, fold=fold, seed=seed, kind=kind, lv=lv, kw=kw:
                                  sweep_run(seq, fold, seed, kind, lv, kw),
                                  f"{seq.label}: {kind} {100 * lv:.0f} %, seed {seed}"))
                    posts.append(lambda out, kind=kind, lv=lv:
                                 sweeps[kind][lv].append(out[0]))
        for j in paths_of[i]:
            tasks.append((lambda seq=seq, fold=fold, j=j, kw=kw: moving_run(seq, fold, j, kw),
                          f"{seq.label}: moving camera path {j}"))
            posts.append(lambda out: moving.append(out[0]))
    for post, out in zip(posts, _execute(tasks, st.jobs, tick)):
        post(out)

    out: Dict[str, object] = {
        "category": jm.category, "physics_category": jm.physics_category,
        "protocol": ("leave-one-sequence-out (the held-out sequence's whole clip is left out of "
                     "the joint model and of its NRSfM base poses, core.train.leave_out); "
                     "random weak-perspective cameras 3-10 m; final: simulated joints centred "
                     "per frame vs mocap centred per frame (world frames), NRSfM: camera frame "
                     "centred per frame, both after one rigid alignment per sequence; metres"),
        "model": {"n_sequences": jm.n_sequences, "n_synthetic": int(np.sum(jm.synthetic)),
                  "clips": sorted(set(jm.clips)), "k": jm.n_components, "b": jm.n_bases,
                  "quick": bool((jm.training.get("settings") or {}).get("quick", False)),
                  "n_neighbors": jm.knn.get("n_neighbors")},
        "settings": asdict(st),
        "test_sequences": [t.label for t in tests],
        "body_mass_kg": mass,
        "static": _bucket_summary(static),
        "moving": _bucket_summary(moving),
    }
    out["noise"] = {stage: _sweep_rows(sweeps["noise"], stage) for stage in ("final", "nrsfm")}
    out["occlusion"] = {stage: _sweep_rows(sweeps["occlusion"], stage)
                        for stage in ("final", "nrsfm")}
    out["robustness"] = {stage: robustness_summary({"noise": [r for r in out["noise"][stage]
                                                              if r["paper_mean"] is not None],
                                                    "occlusion": [
                                                        r for r in out["occlusion"][stage]
                                                        if r["paper_mean"] is not None]})
                         for stage in ("final", "nrsfm")}
    out["per_sequence"] = per_seq
    # what the physics stage can reach at best on this model: the training fits' own tracking
    # error (simulated Theta_k against its mocap sequence, mean joint distance, no alignment)
    out["training_fit_mean_joint_error_m"] = {
        "all_model_sequences": _stats([(s.get("fit") or {}).get("mean_joint_error_m")
                                       for s in jm.sequences]),
        "test_sequences": _stats([r["training_fit_mean_joint_error_m"] for r in per_seq]),
        "note": "from the model's provenance: Theta_k simulated against its own mocap; the "
                "final error of a held-out sequence cannot be expected below this"}
    if walking:
        out["gait_curves"] = {
            "cycle": "left foot strike to the next left strike (the test sequences)",
            "knee_torque_l_N_m_per_kg": cycle_curves(knee_curves),
            "knee_sign": "model convention: positive = flexion moment (OpenSim knee_angle "
                         "moment with the sign flipped)",
            "vertical_force_l_percent_bw": cycle_curves(vgrf_curves)}
        if st.subject01 and SUBJECT01.is_file():
            out["subject01"] = _subject01(jm, st, tick, should_cancel)
            if "curves" in out["subject01"]:
                c = out["subject01"]["curves"]
                out["gait_curves"]["reference_subject01_knee_id"] = c["knee_l_reference_id"]
                out["gait_curves"]["reference_subject01_vgrf_plate"] = c["vgrf_l_plate"]
    if groups:
        out["effort"] = _efforts(jm, clips, all_tests, st, tick, folds, should_cancel)
    out["timing"] = _timing(jm, clips, tests, st, tick)
    out["targets"] = targets_block(out)
    out["machine"] = _machine()
    out["wall_seconds"] = time.perf_counter() - t_start
    out = _jsonable(out)
    out["_examples"] = examples
    return out


# ----------------------------------------------------------------------------------------------
# plots
# ----------------------------------------------------------------------------------------------
def _plots(result: dict, out_dir: Path, name: str) -> List[str]:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # matplotlib is optional
        return []
    written: List[str] = []

    def save(fig, suffix: str) -> None:
        fig.tight_layout()
        p = out_dir / f"{name}_{suffix}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(str(p))

    # Fig. 7: sweeps, final vs NRSfM
    for kind, xlabel in (("noise", "2D noise (% of body height)"),
                         ("occlusion", "occluded points (%)")):
        fig, ax = plt.subplots(figsize=(5.2, 3.4))
        for stage, col in (("final", "tab:blue"), ("nrsfm", "tab:orange")):
            rows = [r for r in result[kind][stage] if r["paper_mean"] is not None]
            if not rows:
                continue
            x = 100 * np.array([r["level"] for r in rows])
            m = np.array([r["paper_mean"] for r in rows])
            s = np.array([r["paper_std"] for r in rows])
            ax.plot(x, m, "o-", color=col, label=f"{stage} mean")
            ax.fill_between(x, m - s, m + s, color=col, alpha=0.2)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("3D error ||S - S^||_F (m)")
        ax.set_title(f"{result['category']}: {kind} (final vs NRSfM)")
        ax.set_ylim(bottom=0)
        ax.legend()
        save(fig, kind)
    ex = result.get("_examples", {}).get("sequence")
    if ex is not None:
        res, truth = ex["result"], ex["truth"]
        t = np.arange(res.n_frames) / res.fps
        # Fig. 3: bone lengths before / after physics
        from .skeleton import bone_index_pairs
        pairs = bone_index_pairs(res.joints)
        fin = np.stack([np.linalg.norm(res.positions[:, c] - res.positions[:, p], axis=1)
                        for p, c in pairs], axis=1)
        fig, axs = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
        axs[0].plot(t, res.bone_lengths_nrsfm, lw=0.8)
        axs[0].set_title("NRSfM (before physics)")
        axs[1].plot(t, fin, lw=0.8)
        axs[1].set_title("final (after physics)")
        for a in axs:
            a.set_xlabel("time (s)")
        axs[0].set_ylabel("bone length (m)")
        fig.suptitle(f"Fig. 3: {ex['label']}", fontsize=9)
        save(fig, "bone_lengths")
        # Fig. 6: heel to root vertical distance / leg length
        J = sk.JOINT_INDEX
        leg = float(np.mean(np.linalg.norm(truth[:, J["l_hip"]] - truth[:, J["l_knee"]], axis=1)
                            + np.linalg.norm(truth[:, J["l_knee"]] - truth[:, J["l_ankle"]],
                                             axis=1)))
        fig, ax = plt.subplots(figsize=(5.2, 3.4))
        for lab, p in (("mocap", truth), ("NRSfM", res.nrsfm_positions),
                       ("final", res.positions)):
            ax.plot(t, (p[:, J["pelvis"], 2] - p[:, J["l_heel"], 2]) / leg, label=lab)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("(root - heel height) / leg length")
        ax.set_title(f"Fig. 6: {ex['label']}", fontsize=9)
        ax.legend()
        save(fig, "heel")
    gc = result.get("gait_curves")
    if gc and gc["knee_torque_l_N_m_per_kg"]["n"]:
        for key, ref_key, ylabel, suffix in (
                ("knee_torque_l_N_m_per_kg", "reference_subject01_knee_id",
                 "left knee torque (N m/kg, flexion +)", "knee_torque"),
                ("vertical_force_l_percent_bw", "reference_subject01_vgrf_plate",
                 "left vertical contact force (% BW)", "vertical_force")):
            c = gc[key]
            x, m, s = np.array(c["percent"]), np.array(c["mean"]), np.array(c["std"])
            fig, ax = plt.subplots(figsize=(5.2, 3.4))
            ax.plot(x, m, color="tab:blue", label=f"monocular, mean of {c['n']}")
            ax.fill_between(x, m - s, m + s, color="tab:green", alpha=0.3, label="std")
            ref = gc.get(ref_key)
            if ref and ref["n"]:
                ax.plot(ref["percent"], ref["mean"], "k--", lw=1,
                        label="subject01 " + ("ID" if "knee" in key else "force plate"))
            ax.set_xlabel("gait cycle (%)")
            ax.set_ylabel(ylabel)
            ax.legend(fontsize=8)
            save(fig, suffix)
    s01 = result.get("subject01")
    if s01 and "curves" in s01:
        c = s01["curves"]
        fig, axs = plt.subplots(1, 2, figsize=(9, 3.4))
        for ax, (mk, rk, lab) in zip(axs, (("knee_l_model_mean", "knee_l_reference_id",
                                            "left knee torque (N m/kg)"),
                                           ("vgrf_l_model_mean", "vgrf_l_plate",
                                            "left vertical GRF (% BW)"))):
            ax.plot(c[mk]["percent"], c[mk]["mean"], label="monocular (mean over cameras)")
            ax.plot(c[rk]["percent"], c[rk]["mean"], "k--", label="reference")
            ax.set_xlabel("gait cycle (%)")
            ax.set_ylabel(lab)
            ax.legend(fontsize=8)
        fig.suptitle("OpenSim subject01", fontsize=9)
        save(fig, "subject01")
    eff = result.get("effort")
    if eff and eff.get("lifts"):
        lifts = eff["lifts"]
        labels = [f"{l['clip']}\n{l['group']}" for l in lifts]
        x = np.arange(len(lifts))
        mono = [l["monocular"]["e_lv"]["mean"] or 0.0 for l in lifts]
        err = [l["monocular"]["e_lv"]["std"] or 0.0 for l in lifts]
        fit = [(l["mocap"].get("fit") or {}).get("e_lv") or 0.0 for l in lifts]
        idv = [l["mocap"]["id"]["e_lv"] or 0.0 for l in lifts]
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        ax.bar(x - 0.27, mono, 0.27, yerr=err, label="monocular (held out)")
        ax.bar(x, fit, 0.27, label="mocap fit (Eq. 10)")
        ax.bar(x + 0.27, idv, 0.27, label="mocap ID")
        ax.set_xticks(x)
        ax.set_xticklabels(labels, fontsize=8)
        ax.set_ylabel("E_lv = sum tau_lv^2 (N^2 m^2)")
        ax.legend(fontsize=8)
        save(fig, "effort")
    return written


# ----------------------------------------------------------------------------------------------
# command line
# ----------------------------------------------------------------------------------------------
MOTION_SUFFIXES = (".npz", ".bvh", ".c3d", ".trc")


def _summary_lines(r: dict) -> List[str]:
    s, mv = r["static"], r["moving"]

    def g(d, *keys):
        for k in keys:
            d = (d or {}).get(k)
        return d

    def f(x, nd=3):
        return "n/a" if x is None else f"{x:.{nd}f}"
    lines = [
        f"{r['category']}: {len(r['test_sequences'])} held-out sequences, "
        f"{s['n_failed']} failed static runs",
        f"  3D error (paper metric), static: final {f(g(s, 'final', 'paper', 'mean'))} +- "
        f"{f(g(s, 'final', 'paper', 'std'))} m | NRSfM {f(g(s, 'nrsfm', 'paper', 'mean'))} m",
        f"  MPJPE static: final {f(g(s, 'final', 'mpjpe', 'mean'))} m | NRSfM "
        f"{f(g(s, 'nrsfm', 'mpjpe', 'mean'))} m",
        f"  bone std: final {f(g(s, 'bone_std', 'final_mean_m', 'mean'), 5)} m | NRSfM "
        f"{f(g(s, 'bone_std', 'nrsfm_mean_m', 'mean'), 4)} m",
        f"  heel penetration (contact) {f(g(s, 'feet', 'heel_penetration_max_m', 'mean'), 4)} m"
        f"; camera path {f(g(mv, 'camera', 'position_m', 'mean'))} m, "
        f"{f(g(mv, 'camera', 'angle_deg', 'mean'), 1)} deg",
    ]
    for k, v in r["targets"].items():
        lines.append(f"  target {k}: {v['value'] if v['value'] is None else round(v['value'], 4)}"
                     f" ({v['target']}) -> {'met' if v['met'] else 'MISSED'}")
    return lines


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m core.evaluation_pipeline`` (see the module doc)."""
    ap = argparse.ArgumentParser(prog="python -m core.evaluation_pipeline", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--category", required=True)
    ap.add_argument("--model", required=True, help="joint model folder (or bundled name)")
    ap.add_argument("--data", required=True, type=Path,
                    help="folder of the model's 3D clips (every real training clip)")
    ap.add_argument("--out", type=Path, default=Path("eval"))
    ap.add_argument("--name", help="output name (default pipeline_<category>)")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--camera-paths", type=int, default=50)
    ap.add_argument("--max-sequences", type=int)
    ap.add_argument("--subject01-cameras", type=int, default=10)
    ap.add_argument("--effort-cameras", type=int, default=5)
    ap.add_argument("--no-mocap-fit", action="store_true",
                    help="skip the Eq. 10 fit of the E_lv lifts' mocap")
    ap.add_argument("--body-height", choices=("truth", "model"), default="truth")
    ap.add_argument("--include-synthetic", action="store_true")
    ap.add_argument("--theta-choice", choices=("phase", "best", "first"), default="phase",
                    help="phase (default): per motion phase, the k-NN regression's or a neighbour's springs, "
                         "whichever keeps the motion closest to the clip's NRSfM; best: one whole "
                         "Theta chosen that way; first: the paper's regression only")
    ap.add_argument("--refine", type=int, default=PipelineEvalSettings.refine, metavar="N",
                    help="rounds of rest-angle refinement per phase (0: off; default "
                         "%(default)s)")
    ap.add_argument("--refine-mode", choices=tuple(REFINE_MODE_CHOICES),
                    default="auto", help="refinement(s) tried next to the unrefined run "
                                         "(default %(default)s: both, offset only for noisy "
                                         "tracks)")
    ap.add_argument("--integrator", choices=("rosw", "dp5"),
                    default=PipelineEvalSettings.integrator,
                    help="integrator of the simulations (default %(default)s)")
    ap.add_argument("--run-timeout", type=float, default=PipelineEvalSettings.run_timeout_s,
                    metavar="S", help="CPU seconds after which one run counts as failed "
                                      "(default %(default)s; 0: no limit)")
    ap.add_argument("--jobs", type=int, default=1, metavar="N",
                    help="worker processes for the runs (default 1; the same numbers for any "
                         "N; the timing block runs alone afterwards)")
    ap.add_argument("--timing-only", action="store_true",
                    help="only the time per stage of a 100-frame clip (the full model, 3 "
                         "repeats): writes <name>_timing.json")
    ap.add_argument("--quick", action="store_true",
                    help="3 sequences, one seed, noise 0/20 %%, occlusion 0/40 %%, 3 camera "
                         "paths, 2 subject01 cameras, 1 E_lv camera, no mocap fit")
    args = ap.parse_args(argv)
    try:
        from .train import load_clips
        jm = JointModel.load(args.model, category=args.category)
        if not args.data.is_dir():
            raise InvalidValueError(f"--data {args.data} is not a folder")
        files = sorted(p for p in args.data.iterdir() if p.suffix.lower() in MOTION_SUFFIXES)
        clips = load_clips(files)
        kw = dict(seeds=tuple(int(s) for s in args.seeds.split(",") if s.strip()),
                  theta_choice=args.theta_choice, refine=args.refine,
                  refine_modes=REFINE_MODE_CHOICES[args.refine_mode],
                  integrator=args.integrator, body_height=args.body_height, include_synthetic=args.include_synthetic)
        if args.quick:
            st = PipelineEvalSettings.quick(**kw)
        else:
            st = PipelineEvalSettings(camera_paths=args.camera_paths,
                                      subject01_cameras=args.subject01_cameras,
                                      effort_cameras=args.effort_cameras,
                                      effort_mocap_fit=not args.no_mocap_fit, **kw)
        if args.max_sequences is not None:
            st.max_sequences = args.max_sequences
        st.run_timeout_s = args.run_timeout or None
        if args.jobs < 1:
            raise InvalidValueError(f"--jobs must be at least 1, got {args.jobs}")
        st.jobs = args.jobs
        t0 = time.perf_counter()
        last = [-1.0]
        if args.timing_only:
            tests = _test_sequences(jm, clips, st.include_synthetic)
            timing = _timing(jm, clips, tests, st, lambda msg: print(
                f"[{time.perf_counter() - t0:7.1f} s] {msg}", flush=True))
            timing["machine"] = _machine()
            timing["model"] = str(args.model)
            name = args.name or f"pipeline_{args.category}"
            args.out.mkdir(parents=True, exist_ok=True)
            path = args.out / f"{name}_timing.json"
            path.write_text(json.dumps(_jsonable(timing), indent=1, allow_nan=False))
            print(json.dumps(_jsonable(timing), indent=1))
            print(f"-> {path}")
            return 0

        def progress(frac: float, msg: str) -> None:
            print(f"[{time.perf_counter() - t0:7.1f} s] {100 * frac:5.1f} %  {msg}", flush=True)
            last[0] = frac

        result = run_pipeline_evaluation(jm, clips, st, progress=progress)
    except MonoKineticsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    name = args.name or f"pipeline_{args.category}"
    args.out.mkdir(parents=True, exist_ok=True)
    result["model"]["path"] = str(args.model)
    result["plots"] = _plots(result, args.out, name)
    result.pop("_examples", None)
    path = args.out / f"{name}.json"
    path.write_text(json.dumps(result, indent=1, allow_nan=False))
    for line in _summary_lines(result):
        print(line)
    print(f"-> {path} ({result['wall_seconds']:.0f} s)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
