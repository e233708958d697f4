"""Inference (Sec. 5): 2D tracks -> physically simulated 3D motion, torques, GRF and camera path.

Pure numpy (it runs inside Blender, whose Python has numpy only; a test runs it with scipy,
scikit-learn and cvxpy made unimportable)::

    Tracks2D --core.nrsfm.reconstruct--> rough 3D poses, cameras, D (b x k)
      --local k-NN regression in the joint space (core.knn.LocalKNNRegressor)--> Theta
      --BodyModel with the reconstruction's mean bone lengths (Sec. 6.2.1)
      --core.physics.simulate (springs per phase, contact)--> q(t), joints with translation,
        torques (Eq. 7), contact forces (Eq. 8), CoP
      --core.camera.recover_camera_path--> camera per frame
      --core.analysis--> E_lv --> core.result.Result

:func:`run_steps` is a generator of progress steps ``(fraction, message)`` whose last item is the
:class:`~core.result.Result` (the Blender add-on steps it from a modal timer); :func:`run` drains
it with ``progress`` / ``should_cancel`` callbacks.

How Theta meets a new subject (documented choices the paper leaves open)
-----------------------------------------------------------------------
* **Query**: ``vec(D)`` of the reconstruction (Eq. 12) with the joint model's fixed ``b``; the
  DCT basis is scaled so ``D`` describes the coefficient trajectories over the clip's
  *normalised* time, like the training sequences' ``D_k``.
* **Regression**: the k nearest training sequences (plain Euclidean distance in ``vec(D)``,
  inverse-distance weights, the model's ``knn`` settings) give Theta, the normalised phase
  edges, the duration and the floor clearance of the training body.
* **Distance warning**: ``Result.knn_distance`` is the distance to the nearest training
  sequence divided by the model's ``distance_scale`` (the median leave-one-out nearest-neighbour
  distance of the training set): about 1 for a clip like the training sequences.  Above the
  model's ``warn_distance`` the result carries a warning (another category, a long clip of
  several cycles, or very noisy tracks).
* **Body**: :meth:`BodyModel.from_motion` of the reconstruction (mean bone lengths, mean trunk
  and foot shapes), scaled to ``body_height`` (the reconstruction's size is the training set's
  mean: weak perspective cannot see size), ``body_mass`` and the model's anthropometric table.
* **Scaling Theta to that body**: with mass ratio ``r = body_mass / training mass`` and stature
  ratio ``s``: spring stiffness and damping x ``r s`` (gravity torques scale with m g L), contact
  parameters x ``r`` (exact for a pure mass change), root velocity x ``s``; the root height is
  set so the lowest contact point has the training clearance (x ``s``) above the floor z = 0;
  the body starts above the origin facing +y.
* **Phases and timing**: the regressed normalised edges times the clip's frame count, the
  simulation in real time -- unless the clip lasts more than :data:`WARP_RATIO` times longer or
  shorter than the regressed training duration (a clip of several cycles, a much slower
  motion): then the simulation runs over the training duration, where its Theta is known to
  hold, and its states are resampled onto the clip (``timing="warp"``, with a warning).
* **Per-phase choice and rest-angle refinement** (beyond the paper; ``theta_choice="phase"``,
  ``refine``, ``refine_modes``): phase by phase the candidate spring set (regression or a
  neighbour's) closest to the clip's NRSfM is kept, and its rest angles are moved towards the
  NRSfM (:func:`_greedy_phase_simulation`, :func:`_refine_round`): by the mean joint-angle
  offset (``"offset"``), or by damped Gauss-Newton steps on the phase's joint positions with
  a finite-difference Jacobian over all 23 rest angles (``"gauss-newton"``).  The run without
  refinement and one run per mode are compared over the whole clip by their 2D reprojection
  residual against the tracks (per-frame weak-perspective cameras), and the closest is kept.
  The whole-Theta candidates (each simulated over the whole clip) then compete with that
  result by the same NRSfM closeness (:data:`WHOLE_THETA_TOO`): the per-phase choice is
  greedy.  Its greed is tempered by a lookahead (:data:`LOOKAHEAD`): a phase's candidates
  and refinement trials are judged on the next phase too, simulated on with the candidate's
  own springs of that phase, so a choice that leaves the body tipping over loses.
* **Integrator** (``integrator``): a Rosenbrock-W method with the contact and joint damping
  implicit (:mod:`core.physics.rosw`; beyond the paper; the default), which takes longer steps
  on the stiff contact, or Dormand-Prince 5(4) as in the paper and the training.  With
  Rosenbrock-W the per-phase candidates are compared at the coarse :data:`SEARCH_TOLERANCES`
  and each phase kept is integrated again at :data:`ROSW_TOLERANCES` for the output
  (:data:`SECOND_INTEGRATION`); the whole-Theta candidates run at :data:`ROSW_TOLERANCES`
  (:data:`WHOLE_THETA_FINE`).
* **Divergence**: when the simulation of the regressed Theta diverges, each neighbour's own
  Theta is tried in order of distance (a warning says so); when all diverge a
  :class:`~core.errors.SolverError` names the frame where the first attempt failed.
"""
from __future__ import annotations

import time
import warnings
from typing import Callable, Dict, Generator, List, Optional, Tuple, Union

import numpy as np

from . import skeleton as sk
from .analysis import lumbar_effort
from .camera import recover_camera_path
from .errors import (CancelledError, InvalidValueError, ModelFileError, MonoKineticsError,
                     ShapeError, SolverError)
from .jointmodel import JointModel, fractions_to_edges, stature, theta_layout
from .metrics import mpjpe, rigid_align, rigid_fit, sequence_errors
from .nrsfm.solver import Reconstruction, reconstruct
from .physics.fit import UPPER, Theta
from .physics.kinematics import contact_positions
from .physics.model import BodyModel, mean_bone_lengths
from .physics.simulate import BODY_MIN_STEP, SimulationResult, check_integrator, simulate
from .result import Result
from .types import Motion3D, Tracks2D

__all__ = ["run_steps", "run", "load_model", "adapt_theta", "simulate_clip", "warp_simulation",
           "STAGES", "WARP_RATIO"]

Progress = Optional[Callable[[float, str], None]]
Cancel = Optional[Callable[[], bool]]
ModelLike = Union[JointModel, str, "object"]

#: Clips lasting more than this factor longer or shorter than the training sequences they
#: resemble are simulated over the training duration and time-warped (``timing="auto"``).
WARP_RATIO = 1.25
#: Default rounds of rest-angle refinement per phase (``run_steps(refine=...)``; 0: off).
REFINE = 1
#: Line search of one refinement round: fractions of the mean joint-angle offset tried.
REFINE_STEPS = np.array([0.5, 1.0, 1.5])
#: How a refinement round moves the rest angles: ``"offset"`` (the mean joint-angle offset,
#: times :data:`REFINE_STEPS`) or ``"gauss-newton"`` (those steps and damped Gauss-Newton steps
#: on the phase's joint positions, from a finite-difference Jacobian of all rest angles).
REFINE_MODE = "gauss-newton"
#: The refined passes ``run_steps(refine_modes="auto")`` runs next to the unrefined one on
#: clean tracks (modes as :data:`REFINE_MODE`; noisy tracks: the offset step only); the run
#: whose joints reproject closest to the tracks is kept.
REFINE_MODES = ("offset", "gauss-newton")
#: The command lines' ``--refine-mode`` names -> ``run_steps(refine_modes=...)``.
REFINE_MODE_CHOICES = {"auto": "auto", "offset": ("offset",),
                       "gauss-newton": ("gauss-newton",), "both": REFINE_MODES}
#: Gauss-Newton refinement: rest-angle difference of the Jacobian columns (rad), the
#: Levenberg-Marquardt dampings tried (times the mean diagonal of J^T J), the largest step (rad).
REFINE_FD_STEP = 0.03
REFINE_DAMPING = np.array([1e-3, 1e-2, 1e-1])
REFINE_MAX_STEP = 0.5
#: Per-phase choice: when every candidate of a phase (from the third on) diverges, at most this
#: many of the previous phase's other candidates are tried in its place (a backtrack).
BACKTRACK_TRIES = 2
#: ``theta_choice="phase"`` also simulates the whole-Theta candidates (the regression and
#: every neighbour, as ``"best"``) and keeps the closest of all to the clip's NRSfM (beyond
#: the paper; before, only after a backtrack).
WHOLE_THETA_TOO = True
#: A candidate run of the per-phase choice with a joint more than this far below the floor
#: (m) has fallen through it -- the contact acts on the soles only, so a body that tips over
#: sinks -- and counts as diverged (beyond the paper; the simulations' own check watches the
#: contact points only).  A chosen simulation that does it anyway (other Theta choices) gets a
#: warning.
JOINT_FLOOR_DEPTH = 0.1
#: After a coarse search (:data:`SEARCH_TOLERANCES`) the whole-Theta candidates are
#: integrated at the output tolerance :data:`ROSW_TOLERANCES` in the search itself, so a whole
#: Theta that wins is the output exactly as it was compared (before, the winner was integrated
#: again and could move by decimetres at the far end of the clip, as the per-phase result did
#: before :data:`SECOND_INTEGRATION`).  Walking dev set 0.212 -> 0.208 m, test cycles and lifts
#: unchanged (0.272 / 0.185 m), 20 % noise 0.439 -> 0.440 m; the 100-frame walk about 8 %
#: slower (beyond the paper; docs/evaluation.md, eighth session).  False: the search's
#: tolerance and a second integration of the winner.
WHOLE_THETA_FINE = True
#: Per-phase choice with a lookahead (beyond the paper): each phase's candidates (and its
#: refinement trials) are simulated on into the next phase for this fraction of its frames,
#: with the candidate's own springs of that phase, and judged on those frames too; the state
#: kept is the one at the phase's end.  A choice that leaves the body falling (its trunk
#: tipping over within the next phase) then loses to one that keeps it upright.  0: off.
#: Chosen on the walking dev set (0: 0.208, 0.5: 0.150, 1.0: 0.145, 2.0 phases: 0.163 m);
#: held out, walking test cycles 0.272 -> 0.189 m, lifts 0.185 -> 0.179 m, at 1.5-2.1x the
#: simulation time (docs/evaluation.md, ninth session).
LOOKAHEAD = 1.0
#: Stages timed in ``timings`` (seconds).
STAGES = ("nrsfm", "knn", "body", "simulation", "camera", "analysis")
#: Smallest integrator step of the inference simulations, s (the batched simulations' floor,
#: :data:`core.physics.simulate.BODY_MIN_STEP`): a candidate of a per-phase batch stepping
#: below it is dropped, a single simulation fails with the frame.
MIN_STEP = BODY_MIN_STEP
#: Tolerances (rtol, atol) of the inference simulations with ``integrator="rosw"`` (the
#: model's own, fitted with DP5, apply to ``"dp5"``).  On 1 s of the walk of
#: ``benchmarks/bench_physics.py`` with the bundled models' contact, against a DP5 1e-8
#: reference, they keep the joints within 0.8 mm and the GRF within 7 N (of 5 kN peaks) in a
#: third of DP5's steps.
ROSW_TOLERANCES = (1e-3, 1e-5)
#: Tolerances (rtol, atol) of the candidate search with ``integrator="rosw"`` (``"phase"`` and
#: ``"best"``): the per-phase choice, its refinements and the whole-Theta candidates are
#: integrated at these, and only the motion kept is integrated again, from the same initial
#: state with the same springs and contact, at :data:`ROSW_TOLERANCES` for the output (beyond
#: the paper; None: the search runs at :data:`ROSW_TOLERANCES` too).  The search compares
#: candidates by joint positions, which these keep within a few mm of a tight reference, while
#: the contact forces the output reports need the finer tolerance (at 1e-2 the GRF of a
#: 25-frame phase was up to 700 N off, at 1e-3 up to 120 N).  The 100-frame timing walk
#: 77.5 -> 36.5 s CPU; walking test cycles 0.290 -> 0.285 m, dev set 0.210 -> 0.218 m, lifts
#: 0.188 -> 0.184 m with the whole-clip second integration; with :data:`SECOND_INTEGRATION`
#: per phase 0.272 / 0.212 / 0.185 m (docs/evaluation.md, seventh session).
SEARCH_TOLERANCES = (1e-2, 1e-4)
#: Tolerances (rtol, atol) of the Gauss-Newton refinement's finite-difference batch (the base
#: point, one difference per rest angle and the offset trials, :func:`_refine_round`) after a
#: coarse search; None (the default): :data:`SEARCH_TOLERANCES`.  The differences share one
#: step sequence, so much of the integration error is common to the base point; the trials the
#: batch holds are compared at that tolerance, and the one kept is integrated again at the
#: output tolerance like every other (beyond the paper).  (3e-2, 3e-4): walking dev set 0.212
#: -> 0.207 m with 12 % less simulation time, but the held-out test cycles 0.272 -> 0.282 m
#: and the lifts 0.185 -> 0.188 m, so it is an option, not the default (docs/evaluation.md,
#: eighth session; at (1e-1, 1e-3) the dev set went to 0.221 m).
JACOBIAN_TOLERANCES: Optional[Tuple[float, float]] = None
#: How the per-phase result reaches the output tolerance after a coarse search: ``"per
#: phase"`` (each phase kept is integrated again at the output tolerance from the run's state
#: before the next phase's candidates start from it, so the choice is made on the motion the
#: output holds) or ``"whole"`` (integrated again over the whole clip, like a whole-Theta
#: winner, which can move a walk by decimetres at the far end).  "per phase" against "whole":
#: walking test cycles 0.281 -> 0.272 m, dev set 0.218 -> 0.212 m, lifts 0.184 -> 0.185 m,
#: the same simulation time (docs/evaluation.md, seventh session).
SECOND_INTEGRATION = "per phase"
#: ``knn_rows="auto"``: tracks whose NRSfM reprojection residual exceeds this fraction of
#: their 2D body height count as noisy, and the k-NN uses only the first DCT row of ``D``
#: (the mean pose; :meth:`core.jointmodel.JointModel.features`).  Noise-free projections
#: leave 0.3-0.7 % and 10 % track noise 12-16 % (docs/evaluation.md).
NOISY_RESIDUAL = 0.05
#: ``run_steps(pass_choice=...)``: how the per-phase choice's runs with and without refined
#: rest angles are compared: ``"reprojection"`` (the default) by the 2D reprojection residual
#: against the tracks; ``"nrsfm"`` by the whole-clip NRSfM score; ``"auto"`` by the
#: reprojection on clean tracks and the NRSfM score on noisy ones (above
#: :data:`NOISY_RESIDUAL`).  At 20 % track noise the passes' residuals differ by 0.1-3 % of
#: 70-150 px, and ``"auto"`` took the walking dev set from 0.540 to 0.439 m (10 %: 0.461 ->
#: 0.465 m), but the held-out lifts from 0.375 to 0.472 m (10 %: 0.297 -> 0.303, 30 %: 0.412
#: -> 0.572 m), whose NRSfM is worse than the final motion at that noise; so it is an option,
#: not the default (docs/evaluation.md).  On clean tracks all three pick the same.
PASS_CHOICES = ("reprojection", "auto", "nrsfm")
PASS_CHOICE = "reprojection"
#: Default integrator of the inference simulations (``run_steps(integrator=...)``).
INTEGRATOR = "rosw"

_NINT = sk.N_INTERNAL_DOF


def load_model(model: ModelLike, category: Optional[str] = None) -> JointModel:
    """A :class:`JointModel` from itself, a bundled name (``"walking"``) or a path."""
    if isinstance(model, JointModel):
        if category is not None and model.category != category:
            raise ModelFileError(f"model is for category {model.category!r}, expected "
                                 f"{category!r}")
        return model
    return JointModel.load(model, category=category)


# ----------------------------------------------------------------------------------------------
# Theta for a new body
# ----------------------------------------------------------------------------------------------
def adapt_theta(theta_vector: np.ndarray, body: BodyModel, jm: JointModel, *,
                clearance: float, training_stature: float, body_mass: float) -> Theta:
    """A regressed (or a neighbour's) Theta vector made valid and scaled to ``body``.

    Clips the spring and contact parameters into their bounds (a local regression can step
    outside them), scales them to the body (see the module doc), and places the body on the
    floor above the origin.
    """
    P = jm.n_phases
    v = np.array(theta_vector, dtype=float)
    L = theta_layout(P)
    s = stature(body.reference_pose) / float(training_stature)
    r = float(body_mass) / jm.body_mass
    for kap, damp in zip(L["kappa"], L["damping"]):
        v[kap] = np.clip(v[kap], 0.0, UPPER["kappa"]) * (r * s)
        v[damp] = np.clip(v[damp], 0.0, UPPER["damping"]) * (r * s)
    v[-3] = np.clip(v[-3], 0.0, UPPER["kappa_v"]) * r
    v[-2] = np.clip(v[-2], 0.0, UPPER["d_v"]) * r
    v[-1] = np.clip(v[-1], 0.0, UPPER["d_h"]) * r
    q0 = v[:sk.N_DOF]
    qd0 = v[sk.N_DOF:2 * sk.N_DOF]
    qd0[:3] *= s
    q0[:3] = 0.0
    lowest = float(contact_positions(body, q0)[:, 2].min())
    q0[2] = float(clearance) * s - lowest
    return Theta.from_vector(v, P, jm.physics_category)


def _greedy_phase_simulation(body: BodyModel, thetas: List[Theta], edges: np.ndarray,
                             fps: float, rough_c: np.ndarray, clip_frames: int, *, rtol: float,
                             atol: float, max_step: float, min_step: float = MIN_STEP,
                             refine: int = 0, integrator: str = "dp5",
                             should_cancel: Cancel = None
                             ) -> Generator[int, None,
                                            Tuple[SimulationResult, List[int], List[float]]]:
    """One pass of :func:`_greedy_phase_passes` (``refine`` rounds per phase); a generator
    yielding every phase done and returning ``(simulation, chosen, scores)``; a failure is a
    :class:`SolverError`."""
    out = yield from _greedy_phase_passes(
        body, thetas, edges, fps, rough_c, clip_frames, rtol=rtol, atol=atol,
        max_step=max_step, min_step=min_step, passes=(refine,), integrator=integrator,
        should_cancel=should_cancel)
    return out[0]


def _greedy_phase_passes(body: BodyModel, thetas: List[Theta], edges: np.ndarray, fps: float,
                         rough_c: np.ndarray, clip_frames: int, *, rtol: float, atol: float,
                         max_step: float, min_step: float = MIN_STEP,
                         passes: Tuple = (0,), integrator: str = "dp5",
                         should_cancel: Cancel = None,
                         backtracked: Optional[dict] = None,
                         fine_tol: Optional[Tuple[float, float]] = None,
                         jac_tol: Optional[Tuple[float, float]] = None,
                         lookahead: Optional[float] = None
                         ) -> Generator[int, None, list]:
    """Phase by phase, the spring set (of ``thetas``) that keeps the motion closest to the
    clip's NRSfM ``rough_c`` (F, 21, 3), centred per frame -- for several passes at once.

    Phase 0 simulates every candidate from its own initial state with its own contact
    parameters; the closest member's state, contact and springs are kept.  Every later phase
    simulates all candidates' spring sets for that phase from the kept state (one batch of
    shared integrator steps, :func:`core.physics.fit_sim.simulate_batch`; diverging members are
    frozen and dropped) and keeps the closest.  Closeness: MPJPE of the centred joints over all
    frames so far after one rigid alignment (:func:`core.metrics.sequence_errors`), the
    simulation's frames mapped linearly onto the clip's ``clip_frames`` frames.

    With ``lookahead`` (default :data:`LOOKAHEAD`) > 0 every phase but the last is simulated
    on into the next phase for that fraction of its frames (each candidate, and each
    refinement trial, with the springs of the next phase of the candidate it came from) and
    judged on those frames too; the state kept is the one at the phase's end.

    A pass ``passes[k] = (r, mode)`` (or ``r``, with :data:`REFINE_MODE`) with ``r`` > 0 refines:
    after the choice, up to ``r`` rounds of :func:`_refine_round` move the kept spring set's rest
    angles towards the rough reconstruction (its joint angles by inverse kinematics on
    ``body``, its joint positions); the closest trial is kept when it is closer than the set
    before.  Stiffness, damping and contact stay the candidate's.

    The passes run in lockstep: phase 0 is one batch for all (its candidates do not depend on
    the pass), and every later phase simulates all passes' candidates in one batch (at small
    batch sizes a right-hand side costs about the same for 6 states as for 12); passes that
    have kept the same state so far (no refinement accepted yet) share their candidates' runs,
    and a candidate that alone holds a batch's step size down is finished on its own
    (``park_stragglers``).  A generator: yields the index of every phase done and returns one
    entry per pass, ``(simulation, chosen candidate per phase, score after each phase)`` or the
    :class:`SolverError` that stopped that pass.  When pass 0 fails the error is raised.

    When every candidate of a phase from the third on diverges, the pass backtracks: the
    previous phase takes its next closest candidate (at most :data:`BACKTRACK_TRIES`) and the
    phase is simulated again from there (beyond the paper); ``backtracked`` (a dict, optional)
    receives ``{pass index: [phases re-chosen]}``.
    """
    from .physics.fit_sim import simulate_batch
    from .physics.forces import ContactParams, SpringParams
    lookahead = LOOKAHEAD if lookahead is None else float(lookahead)
    edges = np.asarray(edges, dtype=int)
    F, P, C = int(edges[-1]), len(edges) - 1, len(thetas)
    t_all = np.arange(F) / fps
    # the rough reconstruction at the simulation's frames (mapped linearly onto the clip's)
    clip_of = np.arange(F) * (clip_frames - 1) / max(F - 1, 1)
    flat = rough_c.reshape(len(rough_c), -1)
    ref_all = np.stack([np.interp(clip_of, np.arange(len(rough_c)), flat[:, j])
                        for j in range(flat.shape[1])], axis=1).reshape(F, *rough_c.shape[1:])

    sets = [th.springs() for th in thetas]
    passes = [(int(e), REFINE_MODE) if np.isscalar(e) else (int(e[0]), str(e[1]))
              for e in passes]
    bad = [m for r, m in passes if r > 0 and m not in REFINE_MODES]
    if bad:
        raise InvalidValueError(f"unknown refinement mode {bad[0]!r}")
    q_tgt = None
    if any(r > 0 for r, _ in passes):
        # the rough reconstruction's joint angles (only the internal ones are used)
        from .physics.ik import inverse_kinematics
        q_tgt = inverse_kinematics(body, ref_all, sk.JOINTS, missing="skip").q

    class _Pass:
        def __init__(self, rounds: int, mode: str) -> None:
            self.rounds, self.mode = rounds, mode
            self.q = np.empty((F, sk.N_DOF))
            self.qd = np.empty((F, sk.N_DOF))
            self.chosen: List[int] = []
            self.scores: List[float] = []
            self.springs: List[SpringParams] = []
            self.kept: List[np.ndarray] = []          # joint positions of the chosen phases
            self.y: Optional[np.ndarray] = None
            self.failed: Optional[SolverError] = None
            self.alts: list = []          # the last phase's other candidates (for a backtrack)
            self.backtracked: List[int] = []          # phases re-chosen by a backtrack

    runs = [_Pass(r, m) for r, m in passes]
    contact = None
    cts = [th.contact(0.0) for th in thetas]

    def simulate(y0, sp, ct, frames, tols=(rtol, atol), nxt=None, t_switch=None):
        # ``nxt``: the springs from ``t_switch`` on (the lookahead into the next phase)
        sets_, times = ([sp], ()) if nxt is None else ([sp, nxt], (t_switch,))
        return simulate_batch(body, y0, t_all[frames], sets_, ct, phase_times=times,
                              rtol=tols[0], atol=tols[1], max_step=max_step,
                              min_step=min_step, should_cancel=should_cancel,
                              integrator=integrator, park_stragglers=True)

    def positions(bs, sp, ct, frames):
        return SimulationResult(t=t_all[frames], q=bs.q, qd=bs.qd, model=body, springs=[sp],
                                phase_times=np.zeros(0), contact=ct,
                                batched=True).joint_positions()          # (n, B, 21, 3)

    for p in range(P):
        if should_cancel is not None and should_cancel():
            raise CancelledError("cancelled")
        a, b = int(edges[p]), int(edges[p + 1])
        last = p == P - 1
        # the lookahead's frames after the phase's end (frame b, the next phase's first)
        look = 0 if last else min(int(round(lookahead * (int(edges[p + 2]) - b))), F - 1 - b)
        frames = np.arange(a, b if last else b + 1 + look)
        live = [k for k, r in enumerate(runs) if r.failed is None]
        if p == 0:
            groups = [live]               # one batch: the candidates do not depend on the pass
            y0 = np.stack([np.concatenate([th.q0, th.qd0]) for th in thetas])
            ct = ContactParams(kappa_v=np.array([c.kappa_v for c in cts], float),
                               d_v=np.array([c.d_v for c in cts], float),
                               d_h=np.array([c.d_h for c in cts], float))
        else:
            # passes that have kept the same state so far share one set of candidate runs
            groups = []
            for k in live:
                for g_ in groups:
                    if np.array_equal(runs[g_[0]].y, runs[k].y):
                        g_.append(k)
                        break
                else:
                    groups.append([k])
            y0 = np.concatenate([np.repeat(runs[g_[0]].y[None], C, axis=0) for g_ in groups])
            ct = contact
        def stacked(ph, reps=len(groups)):
            return SpringParams(kappa=np.stack([s_[ph].kappa for s_ in sets] * reps),
                                q_rest=np.stack([s_[ph].q_rest for s_ in sets] * reps),
                                damping=np.stack([s_[ph].damping for s_ in sets] * reps))

        sp = stacked(p)
        t_b = t_all[b] if look else None
        nxt_all = stacked(p + 1) if look else None
        try:
            bs = simulate(y0, sp, ct, frames, nxt=nxt_all, t_switch=t_b)
        except SolverError as exc:
            raise SolverError(f"phase {p}: {exc.message}", frame=a) from None
        pos = positions(bs, sp, ct, frames)
        floor = float(ct.floor_height) if ct is not None else 0.0
        # a member that fell through the floor is dropped like a diverged one
        alive = bs.alive & ~_through_floor(pos, floor)
        n = b - a
        ref = ref_all[:a + len(frames)]
        for g, members in enumerate(groups):
            for k in members:
                run_ = runs[k]
                # this run's candidate runs: the group's slice of the batch
                mq, mqd, mpos, my0, moff = bs.q, bs.qd, pos, y0, g * C
                malive = alive[g * C:(g + 1) * C]
                tries = 0
                while not malive.any() and p >= 2 and run_.alts and tries < BACKTRACK_TRIES:
                    # every candidate diverged: re-choose the previous phase (its next closest
                    # candidate) and simulate this phase again from there (beyond the paper)
                    tries += 1
                    _backtrack(run_, run_.alts.pop(0))
                    my0 = np.repeat(run_.y[None], C, axis=0)
                    one = stacked(p, 1)
                    try:
                        rb = simulate(my0, one, ct, frames, nxt=stacked(p + 1, 1) if look
                                      else None, t_switch=t_b)
                    except SolverError:
                        continue
                    mq, mqd, moff = rb.q, rb.qd, 0
                    mpos = positions(rb, one, ct, frames)
                    malive = rb.alive & ~_through_floor(mpos, floor)
                    run_.backtracked.append(p - 1)
                before_p = (np.concatenate(run_.kept) if run_.kept
                            else np.zeros((0,) + ref.shape[1:]))

                def score(phase_pos: np.ndarray, before_p=before_p) -> float:
                    # MPJPE (one rigid alignment) of frames 0 .. end of phase p, centred;
                    # a refinement trial that falls through the floor is never closer
                    if _through_floor(phase_pos[:, None], floor)[0]:
                        return float("inf")
                    done = np.concatenate([before_p, phase_pos])
                    done = done - done.mean(axis=1, keepdims=True)
                    return mpjpe(rigid_align(done, ref), ref)

                if not malive.any():
                    run_.failed = SolverError(f"phase {p}: every candidate diverged", frame=a)
                    continue
                err = np.full(C, np.inf)
                for c in np.flatnonzero(malive):
                    err[c] = score(mpos[:, moff + c])
                c = int(np.argmin(err))
                if p == 0:
                    contact = cts[c]
                m0 = moff + c
                best = (float(err[c]), sets[c][p], mq[:, m0], mqd[:, m0], mpos[:, m0])
                start = my0[m0]
                if look:
                    # refinement trials look ahead with the chosen candidate's next springs
                    # (fitted to the phase alone, the walking dev set went 0.145 -> 0.234 m)
                    def sim_run(y0, sp_, ct_, fr, tols=(rtol, atol), nxt_=sets[c][p + 1]):
                        return simulate(y0, sp_, ct_, fr, tols, nxt=nxt_, t_switch=t_b)
                else:
                    sim_run = simulate
                # the phase's other candidates, closest first, for a backtrack from phase p + 1
                run_.alts = [(float(err[c2]), c2, sets[c2][p], mq[:, moff + c2],
                              mqd[:, moff + c2], mpos[:, moff + c2], a, b)
                             for c2 in np.argsort(err) if c2 != c and np.isfinite(err[c2])]
                for _ in range(run_.rounds):
                    before = best[0]
                    try:
                        best = _refine_round(best, start, contact, frames, q_tgt, ref,
                                             before_p, score, sim_run, positions,
                                             mode=run_.mode, jac_tol=jac_tol)
                    except SolverError:
                        break
                    if best[0] >= before:
                        break
                if fine_tol is not None:
                    # the phase kept, integrated again at the output tolerance from the run's
                    # state, so the next phase starts where the output will be
                    sp_b = best[1]
                    one = SpringParams(kappa=sp_b.kappa[None], q_rest=sp_b.q_rest[None],
                                       damping=sp_b.damping[None])
                    # (to the phase's end only: the lookahead served the choice, whose score
                    # is kept)
                    fr_fine = frames[:len(frames) - look]
                    try:
                        fb = simulate(start[None], one, contact, fr_fine, tols=fine_tol)
                    except SolverError:
                        fb = None
                    if fb is not None and fb.alive[0]:
                        fpos = positions(fb, one, contact, fr_fine)[:, 0]
                        if not _through_floor(fpos[:, None], floor)[0]:
                            best = (score(fpos) if not look else best[0], sp_b, fb.q[:, 0],
                                    fb.qd[:, 0], fpos)
                run_.chosen.append(c)
                run_.scores.append(best[0])
                run_.springs.append(best[1])
                _keep_states(run_, best[2], best[3], a, b)
                run_.kept.append(best[4][:n])
        if runs[0].failed is not None:
            raise runs[0].failed
        yield p
    out: list = []
    if backtracked is not None:
        backtracked.update({k: list(r.backtracked) for k, r in enumerate(runs) if r.backtracked})
    for run_ in runs:
        if run_.failed is not None:
            out.append(run_.failed)
            continue
        bad = _first_non_finite(run_.q, run_.qd)
        if bad is not None:
            err_ = SolverError("simulation produced NaN/inf states", frame=bad)
            if run_ is runs[0]:
                raise err_
            out.append(err_)
            continue
        out.append((SimulationResult(t=t_all, q=run_.q, qd=run_.qd, model=body,
                                     springs=run_.springs, phase_times=edges[1:-1] / fps,
                                     contact=contact), run_.chosen, run_.scores))
    return out


def _first_non_finite(q: np.ndarray, qd: np.ndarray) -> Optional[int]:
    """The first frame of states (F, 29) with a NaN/inf, or None."""
    bad = ~(np.isfinite(q).all(axis=1) & np.isfinite(qd).all(axis=1))
    return int(np.argmax(bad)) if bad.any() else None


def _through_floor(pos: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """Per batch member of joint positions ``pos`` (n, B, J, 3): does any joint go more than
    :data:`JOINT_FLOOR_DEPTH` below the floor at ``floor``?  (NaN positions do not count.)"""
    with np.errstate(invalid="ignore"):
        return (pos[..., 2] < floor - JOINT_FLOOR_DEPTH).any(axis=(0, 2))


def _backtrack(run_, alt: tuple) -> None:
    """Replace the pass's last phase by the alternative candidate ``alt`` = (score, candidate,
    springs, q, qd, joint positions, first frame, end frame) of that phase
    (:func:`_greedy_phase_passes`)."""
    err, c, sp, q, qd, pos, a, b = alt
    run_.chosen[-1], run_.scores[-1], run_.springs[-1] = c, err, sp
    _keep_states(run_, q, qd, a, b)
    run_.kept[-1] = pos[:b - a]


def _keep_states(run_, q, qd, a: int, b: int) -> None:
    """Write a phase's simulated states (frames a, a + 1, ..., then the next phase's frame b
    and any lookahead frames) into the pass: frames a .. b - 1, and the state at frame b, where
    the next phase starts (:func:`_greedy_phase_passes`)."""
    n = b - a
    run_.q[a:b], run_.qd[a:b] = q[:n], qd[:n]
    e = min(n, len(q) - 1)               # the phase's end (the last phase has no frame b)
    run_.y = np.concatenate([q[e], qd[e]])


def _refine_round(best: tuple, start: np.ndarray, contact, frames: np.ndarray,
                  q_tgt: np.ndarray, ref: np.ndarray, before_p: np.ndarray,
                  score: Callable, simulate: Callable, positions: Callable, *,
                  mode: str = REFINE_MODE,
                  jac_tol: Optional[Tuple[float, float]] = None) -> tuple:
    """One refinement round of a phase's rest angles (:func:`_greedy_phase_passes`).

    ``best`` = (score, springs, q, qd, joint positions) of the phase simulated from ``start``;
    returns the closest of it and the trial rest angles (beyond the paper).

    * Offset steps: a spring holds its joint near ``q_rest + (other torques) / kappa``, so
      shifting ``q_rest`` by the phase's mean offset between the rough reconstruction's joint
      angles ``q_tgt`` and the simulated ones shifts the mean angle by about as much; tried
      times :data:`REFINE_STEPS`.
    * ``mode="gauss-newton"`` (else ``"offset"``): Eq. 10's tracking term on this phase alone (joint
      positions, the rest angles as the only unknowns).  The Jacobian of the phase's centred,
      aligned joint positions by forward differences of every internal rest angle, simulated in
      the same batch as the offset steps and the base point (one shared step sequence, so the
      differences are not integration noise); then damped Gauss-Newton (Levenberg-Marquardt)
      steps for :data:`REFINE_DAMPING`, one more batch.  Stiffness, damping and contact stay
      the candidate's.  ``jac_tol`` (rtol, atol): the tolerances of the difference batch
      (:data:`JACOBIAN_TOLERANCES`; None: ``simulate``'s own).
    """
    sp0 = best[1]
    nq = sp0.q_rest.shape[-1]
    delta = np.mean(q_tgt[frames, 6:] - best[2][:, 6:], axis=0)
    trials = [sp0.q_rest[None] + REFINE_STEPS[:, None] * delta[None]]
    gn = mode == "gauss-newton"
    sim_trials = simulate
    if gn:
        trials = [sp0.q_rest[None], sp0.q_rest[None] + REFINE_FD_STEP * np.eye(nq)] + trials
        if jac_tol is not None:
            def sim_trials(y0, sp, ct, fr):
                return simulate(y0, sp, ct, fr, tols=jac_tol)
    best, base = _refine_trials(best, np.concatenate(trials), start, contact, frames, score,
                                sim_trials, positions, keep=(nq + 1) if gn else 0)
    if base is None:
        return best
    # residuals of the phase's joints after the base point's alignment (done = frames so far)
    a = len(before_p)
    refp = ref[a:]

    def centred(p):
        return p - p.mean(axis=-2, keepdims=True)

    ca, rot, cb = rigid_fit(centred(np.concatenate([before_p, base[0]])), ref)
    okp = np.isfinite(refp).all(axis=-1)

    def resid(p):
        return (((centred(p) - ca) @ rot.T + cb - refp)[okp]).ravel()

    r0 = resid(base[0])
    J = np.stack([(resid(p) - r0) / REFINE_FD_STEP for p in base[1:]], axis=1)
    JtJ, g = J.T @ J, J.T @ r0
    scale = float(np.mean(np.diag(JtJ))) or 1.0
    steps = []
    for lam in REFINE_DAMPING:
        d = -np.linalg.solve(JtJ + lam * scale * np.eye(nq), g)
        big = np.abs(d).max()
        if big > REFINE_MAX_STEP:
            d *= REFINE_MAX_STEP / big
        steps.append(sp0.q_rest + d)
    return _refine_trials(best, np.stack(steps), start, contact, frames, score, simulate,
                          positions)[0]


def _refine_trials(best, q_rest, start, contact, frames, score, simulate, positions, *,
                   keep: int = 0):
    """Simulate the phase from ``start`` with the rest angles ``q_rest`` (A, 23) (stiffness and
    damping: ``best``'s, the same for every trial) and keep the closest of ``best`` and the
    trials; returns ``(best, base)``, ``base`` the joint positions of the first ``keep`` trials
    (None when ``keep`` is 0 or one of them diverged)."""
    from .physics.forces import SpringParams
    sp0 = best[1]
    A = len(q_rest)
    spr = SpringParams(kappa=np.repeat(sp0.kappa[None], A, 0), q_rest=q_rest,
                       damping=np.repeat(sp0.damping[None], A, 0))
    br = simulate(np.repeat(start[None], A, 0), spr, contact, frames)
    pr = positions(br, spr, contact, frames)
    for m in np.flatnonzero(br.alive):
        e = score(pr[:, m])
        if e < best[0]:
            best = (float(e), SpringParams(kappa=sp0.kappa, q_rest=spr.q_rest[m],
                                           damping=sp0.damping),
                    br.q[:, m], br.qd[:, m], pr[:, m])
    base = ([pr[:, m] for m in range(keep)] if keep and br.alive[:keep].all() else None)
    return best, base


def simulate_clip(body: BodyModel, theta: Theta, edges: np.ndarray, fps: float, *,
                  rtol: float = 1e-4, atol: float = 1e-6, max_step: float = 0.01,
                  min_step: float = MIN_STEP, integrator: str = "dp5",
                  should_cancel: Cancel = None
                  ) -> Generator[Tuple[int, SimulationResult], None, SimulationResult]:
    """Simulate ``theta`` over the frames ``0 .. edges[-1] - 1`` phase by phase.

    A generator: yields ``(phase, partial)`` after every phase and returns the whole
    :class:`SimulationResult` (floor at z = 0).  Phase ``p`` integrates from its first frame to
    the first frame of the next one with spring set ``p`` (as :func:`core.physics.simulate`
    restarts at every phase boundary); a divergence raises :class:`SolverError` with the
    clip's frame.
    """
    edges = np.asarray(edges, dtype=int)
    F = int(edges[-1])
    springs = theta.springs()
    contact = theta.contact(0.0)
    q = np.empty((F, sk.N_DOF))
    qd = np.empty((F, sk.N_DOF))
    y_q, y_qd = theta.q0, theta.qd0
    for p in range(len(edges) - 1):
        a, b = int(edges[p]), int(edges[p + 1])
        last = p == len(edges) - 2
        frames = np.arange(a, b if last else b + 1)
        try:
            part = simulate(body, y_q, y_qd, frames / fps, springs[p], contact, rtol=rtol,
                            atol=atol, max_step=max_step, min_step=min_step,
                            should_cancel=should_cancel, integrator=integrator)
        except SolverError as exc:
            frame = a + int(exc.frame) if exc.frame is not None else a
            raise SolverError(f"phase {p}: {exc.message}", frame=frame) from None
        n = b - a
        q[a:b], qd[a:b] = part.q[:n], part.qd[:n]
        if not last:
            y_q, y_qd = part.q[-1], part.qd[-1]
        yield p, part
    bad = _first_non_finite(q, qd)
    if bad is not None:
        raise SolverError("simulation produced NaN/inf states", frame=bad)
    return SimulationResult(t=np.arange(F) / fps, q=q, qd=qd, model=body, springs=springs,
                            phase_times=edges[1:-1] / fps, contact=contact)


def _resimulate(body: BodyModel, sim: SimulationResult, tol: dict,
                should_cancel: Cancel = None) -> SimulationResult:
    """``sim`` integrated again from its first state with its springs, phase times and
    contact at the tolerances ``tol`` (the output's, :data:`ROSW_TOLERANCES`, after a search
    at :data:`SEARCH_TOLERANCES`); a failure is a :class:`SolverError` with the frame."""
    out = simulate(body, sim.q[0], sim.qd[0], sim.t, list(sim.springs), sim.contact,
                   phase_times=np.asarray(sim.phase_times, dtype=float), rtol=tol["rtol"],
                   atol=tol["atol"], max_step=tol["max_step"], min_step=MIN_STEP,
                   integrator=tol["integrator"], should_cancel=should_cancel)
    bad = _first_non_finite(out.q, out.qd)
    if bad is not None:
        raise SolverError("simulation produced NaN/inf states", frame=bad)
    return out


def warp_simulation(sim: SimulationResult, n_frames: int, fps: float) -> SimulationResult:
    """The states of ``sim`` resampled onto ``n_frames`` frames at ``fps`` (same start and end).

    ``q`` is interpolated linearly in normalised time, ``qd`` too and scaled by the time
    factor (so it stays the derivative of the warped ``q``); the phase switch times scale
    alike.  Everything a :class:`SimulationResult` derives (joint positions, spring torques,
    contact forces) is then computed from the warped states.
    """
    F0 = sim.t.size
    src = np.linspace(0.0, 1.0, F0)
    dst = np.linspace(0.0, 1.0, int(n_frames))
    k = (F0 - 1) / max(int(n_frames) - 1, 1)          # source frames per clip frame
    q = np.stack([np.interp(dst, src, sim.q[:, j]) for j in range(sim.q.shape[1])], axis=1)
    qd = np.stack([np.interp(dst, src, sim.qd[:, j]) for j in range(sim.qd.shape[1])],
                  axis=1) * k
    span0 = max(sim.t[-1] - sim.t[0], 1e-12)
    t = np.arange(int(n_frames)) / fps
    pt = (np.asarray(sim.phase_times) - sim.t[0]) / span0 * (t[-1] - t[0]) + t[0]
    return SimulationResult(t=t, q=q, qd=qd, model=sim.model, springs=sim.springs,
                            phase_times=pt, contact=sim.contact, stats=sim.stats)


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------
def parse_knn_rows(text: str) -> Union[str, int, None]:
    """``run_steps(knn_rows=...)`` from a command-line word: ``auto``, ``all`` (None) or a
    positive integer; anything else is an :class:`InvalidValueError`."""
    if text == "auto":
        return "auto"
    if text == "all":
        return None
    if text.isdigit() and int(text) > 0:
        return int(text)
    raise InvalidValueError(f"--knn-rows: expected auto, all or a positive integer, got "
                            f"{text!r}")


def _relative_residual(rec: Reconstruction, tracks: Tracks2D) -> float:
    """The NRSfM's RMS reprojection residual over the median 2D height (pixels) of the
    visible joints per frame (0 when the tracks have no height)."""
    xy = np.where(tracks.visible[..., None], tracks.xy, np.nan)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        h = float(np.nanmedian(np.nanmax(xy[..., 1], axis=1) - np.nanmin(xy[..., 1], axis=1)))
    return float(rec.residual_px) / h if np.isfinite(h) and h > 0 else 0.0


def _reprojection_px(sim: SimulationResult, tracks: Tracks2D) -> float:
    """RMS distance (pixels) of the tracks from the simulated joints under the best
    weak-perspective camera of every frame (no smoothing; NaN when no camera fits).

    Judges the refined and unrefined per-phase runs against the input itself: unlike the NRSfM
    reconstruction, whose errors grow with the tracks' noise and bias the comparison, zero-mean
    track noise adds the same expected amount to both runs' residuals.
    """
    try:
        cam = recover_camera_path(sim.joint_positions(), tracks, joints=sk.JOINTS,
                                  model="weak_perspective", smooth=0.0)
    except MonoKineticsError:
        return float("nan")
    r = cam.residual_px[np.isfinite(cam.residual_px)]
    return float(np.sqrt(np.mean(r ** 2))) if r.size else float("nan")


def _yaw_about_z(lateral: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations about Z turning +x onto each (F, 3) lateral vector's heading."""
    yaw = np.arctan2(lateral[:, 1], lateral[:, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((len(yaw), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


def _bone_lengths(pos: np.ndarray) -> np.ndarray:
    pairs = np.array(sk.bone_index_pairs(sk.JOINTS))
    return np.linalg.norm(pos[:, pairs[:, 1]] - pos[:, pairs[:, 0]], axis=-1)


class _Stopwatch:
    """Wall time (``timings[stage]``) and CPU time of this process (``timings[stage + "_cpu"]``)
    per stage, plus ``total`` / ``total_cpu``; CPU time is what a loaded machine cannot
    inflate."""

    def __init__(self, out: dict) -> None:
        self.out = out
        self.t_all, self.c_all = time.perf_counter(), time.process_time()
        self.t0, self.c0 = self.t_all, self.c_all

    def start(self) -> None:
        self.t0, self.c0 = time.perf_counter(), time.process_time()

    def stop(self, stage: str) -> None:
        self.out[stage] = time.perf_counter() - self.t0
        self.out[stage + "_cpu"] = time.process_time() - self.c0

    def total(self) -> None:
        self.out["total"] = time.perf_counter() - self.t_all
        self.out["total_cpu"] = time.process_time() - self.c_all


def _check_inputs(tracks, body_height, body_mass) -> None:
    if not isinstance(tracks, Tracks2D):
        raise ShapeError(f"tracks must be a Tracks2D, got {type(tracks).__name__}")
    if not (np.isfinite(body_mass) and 10.0 <= float(body_mass) <= 400.0):
        raise InvalidValueError(f"body mass must be 10..400 kg, got {body_mass}",
                                path=tracks.source or None)
    if body_height is not None and not (np.isfinite(body_height)
                                        and 0.5 <= float(body_height) <= 2.6):
        raise InvalidValueError(f"body height must be 0.5..2.6 m, got {body_height}",
                                path=tracks.source or None)


# ----------------------------------------------------------------------------------------------
# the pipeline
# ----------------------------------------------------------------------------------------------
def run_steps(tracks: Tracks2D, model: ModelLike, *, body_height: Optional[float] = None,
              body_mass: float = 75.0, category: Optional[str] = None,
              n_neighbors: Optional[int] = None, warn_distance: Optional[float] = None,
              camera_model: str = "auto", camera_smooth: float = 0.1,
              camera_focal_px: Optional[float] = None,
              timing: str = "auto", nrsfm_options: Optional[dict] = None,
              theta_choice: str = "phase", refine: int = REFINE,
              refine_modes: Union[str, Tuple[str, ...]] = "auto",
              integrator: str = INTEGRATOR, knn_rows: Union[str, int, None] = "auto",
              pass_choice: str = PASS_CHOICE, lookahead: Optional[float] = None,
              timings: Optional[Dict[str, float]] = None, info: Optional[dict] = None,
              should_cancel: Cancel = None
              ) -> Generator[Union[Tuple[float, str], Result], None, Result]:
    """The whole inference as a generator of progress steps; the last item is the Result.

    Parameters
    ----------
    tracks : Tracks2D
        2D tracks of one person (any canonical joint subset; occluded points are dropped).
    model : JointModel, bundled name (``"walking"``, ``"lifting"``) or path
    body_height : float, optional
        Subject's standing height, m.  Default: the training set's mean size (the stature of the
        reconstruction as it comes out of the NRSfM), reported in ``Result.body_height``.
    body_mass : float
        kg.
    category : str, optional
        When given, the model must be of this category.
    n_neighbors : int, optional
        k of the k-NN (default: the model's).
    warn_distance : float, optional
        Normalised k-NN distance above which the result warns (default: the model's).
    camera_model : {"auto", "weak_perspective", "perspective"}
    camera_smooth : float
        Temporal smoothing of the camera path, s (:func:`core.camera.recover_camera_path`).
    camera_focal_px : float, optional
        The camera's focal length in pixels when it is known (it then stays fixed; default:
        the nominal 60 degree field of view of the image, :func:`core.camera.recover_camera_path`).
    timing : {"auto", "real", "warp"}
        ``"real"``: simulate in real time over the clip, phase boundaries at the regressed
        normalised edges; ``"warp"``: simulate over the regressed training duration and
        resample the states onto the clip (:func:`warp_simulation`); ``"auto"``: real time when
        the clip lasts within a factor :data:`WARP_RATIO` of that duration, else warp, and the
        other mode when every candidate diverges in the first.
    nrsfm_options : dict, optional
        Extra keyword arguments of :func:`core.nrsfm.reconstruct`.
    theta_choice : {"phase", "best", "first"}
        Which physical parameters to simulate.  ``"first"`` (the paper): the k-NN regression,
        the neighbours' own Thetas in order only when a simulation diverges.  ``"best"``:
        simulate the regression and every neighbour's Theta and keep the simulation closest to
        the clip's own NRSfM reconstruction (MPJPE of the centred joints after one rigid
        alignment; the input alone decides, no ground truth) -- k + 1 simulations.
        ``"phase"`` (default): the same candidates, chosen phase by phase -- each phase
        simulates every candidate's spring set from the state the chosen ones reached, in one
        batch, and keeps the closest (:func:`_greedy_phase_simulation`), on the regression's
        phase timing; falls back to ``"best"`` if it cannot run.  A phase (from the third on)
        where every candidate diverges re-chooses the phase before (a backtrack,
        ``info["phase_backtracked"]``).  The whole-Theta candidates of ``"best"`` are then
        simulated too (always, with :data:`WHOLE_THETA_TOO`) and the closest to the NRSfM of
        all is kept (beyond the paper; ``info["pass_used"]`` says which won): the per-phase
        choice is greedy, and a phase's closest springs can leave a state the later phases do
        not recover from.
    refine : int
        ``theta_choice="phase"`` only: rounds of rest-angle refinement per phase (see
        :func:`_greedy_phase_simulation`; beyond the paper).  With ``refine`` > 0 the per-phase
        choice runs once without and once with each of ``refine_modes`` (in lockstep), and the
        run whose joints reproject closest to the tracks (RMS pixels under the best
        weak-perspective camera of every frame; ``info["pass_reprojection_px"]``; the
        whole-clip NRSfM score ``info["pass_nrsfm_mpjpe"]`` when no camera fits) is kept
        (``info["refined"]``, ``info["refine_mode"]``); 0: once, without
        (docs/evaluation.md).
    refine_modes : "auto" or tuple of {"offset", "gauss-newton"}
        The refinements tried (:func:`_refine_round`).  ``"auto"`` (default): both
        (:data:`REFINE_MODES`), or only ``"offset"`` for noisy tracks (the NRSfM reprojection
        residual above :data:`NOISY_RESIDUAL`, as for ``knn_rows="auto"``): the Gauss-Newton
        steps fit the NRSfM closely, noise included (``info["refine_modes"]``).
    integrator : {"dp5", "rosw"}
        ``"rosw"`` (default, :data:`INTEGRATOR`): the Rosenbrock-W method of
        :mod:`core.physics.rosw` (contact and joint damping implicit; beyond the paper) at
        :data:`ROSW_TOLERANCES`: longer steps on the stiff contact, about 2x faster.
        ``"dp5"``: Dormand-Prince 5(4), the paper's and the training's, at the model's
        tolerances.
    pass_choice : {"auto", "reprojection", "nrsfm"}
        How the run with or without refinement is chosen (``refine`` > 0; beyond the paper).
        ``"reprojection"`` (default, :data:`PASS_CHOICE`): the 2D reprojection residual
        against the tracks; ``"nrsfm"``: the whole-clip NRSfM score (the last phase's,
        ``info["pass_nrsfm_mpjpe"]``); ``"auto"``: the reprojection on clean tracks, the NRSfM
        score on noisy ones (residual above :data:`NOISY_RESIDUAL`), where the tracks' noise
        swamps the passes' reprojection differences (``info["pass_choice"]``; better for the
        walking dev set at 20 % noise, worse for the lifts).
    lookahead : float, optional
        ``theta_choice="phase"`` only: how far each phase's candidates and refinement trials
        are simulated on into the next phase and judged there too, as a fraction of its frames
        (0 to 1; default :data:`LOOKAHEAD`, 1.0; beyond the paper).  0 is about a third
        faster and, on the walking dev set, 0.208 against 0.145 m (docs/evaluation.md).
    knn_rows : "auto", int or None
        Rows of ``D`` (the slowest DCT components) in the k-NN features (beyond the paper).
        ``"auto"`` (default): the model's setting (``knn["dct_rows"]``, all rows in the bundled
        models, the paper's ``vec(D)``), or only the first row when the NRSfM's reprojection
        residual exceeds :data:`NOISY_RESIDUAL` of the tracks' 2D body height (noisy tracks:
        their fast components are mostly noise; ``info["knn_dct_rows"]``, and a warning).
        An int or None (all rows) forces it.
    timings : dict, optional
        Filled with the wall time (``timings[stage]``) and this process's CPU time
        (``timings[stage + "_cpu"]``) of every stage (:data:`STAGES`) and ``"total"``, s.
    info : dict, optional
        Filled with ``neighbours`` (training-sequence indices), ``neighbour_clips``,
        ``neighbour_distances`` (normalised), ``theta_source`` (which candidate was simulated),
        ``phase_edges`` (frames) and ``scale`` (body size factor applied to the reconstruction);
        after a coarse search (:data:`SEARCH_TOLERANCES`) also
        ``search_to_output_joint_change_m``, the largest joint displacement between the
        search's run of the motion kept and its output integration.
    should_cancel : callable() -> bool, optional
        Polled between and inside stages; True raises :class:`CancelledError`.

    Yields
    ------
    (fraction, message) tuples, then the :class:`Result`.

    Raises
    ------
    ShapeError, InvalidValueError
        Bad tracks or settings; a clip too short for the model's phases.
    ModelFileError
        The model cannot be loaded or is of another category.
    SolverError
        The reconstruction failed, or every Theta candidate's simulation diverged (the frame
        is named).
    CancelledError
    """
    tim = timings if timings is not None else {}
    clock = _Stopwatch(tim)
    src = tracks.source or None if isinstance(tracks, Tracks2D) else None

    def cancel_check() -> None:
        if should_cancel is not None and should_cancel():
            raise CancelledError("cancelled", path=src)

    _check_inputs(tracks, body_height, body_mass)
    if camera_focal_px is not None and not (np.isfinite(camera_focal_px)
                                            and float(camera_focal_px) > 0):
        raise InvalidValueError(f"camera focal length must be > 0 pixels, got "
                                f"{camera_focal_px}", path=tracks.source or None)
    if not (isinstance(refine_modes, str) and refine_modes == "auto"):
        refine_modes = tuple(refine_modes)
    bad = [m for m in refine_modes if m not in REFINE_MODES]
    if refine_modes != "auto" and (bad or not refine_modes):
        raise InvalidValueError(f"refine_modes: expected 'offset' and/or 'gauss-newton', got "
                                f"{refine_modes!r}")
    check_integrator(integrator)
    lookahead = LOOKAHEAD if lookahead is None else lookahead
    if not (isinstance(lookahead, (int, float, np.floating, np.integer))
            and 0.0 <= float(lookahead) <= 1.0):
        raise InvalidValueError(f"lookahead must be a fraction of a phase from 0 to 1, got "
                                f"{lookahead!r}", path=tracks.source or None)
    if pass_choice not in PASS_CHOICES:
        raise InvalidValueError(f"pass_choice must be one of {', '.join(PASS_CHOICES)}, got "
                                f"{pass_choice!r}")
    jm = load_model(model, category)
    rtol, atol = ((jm.simulation["rtol"], jm.simulation["atol"]) if integrator == "dp5"
                  else ROSW_TOLERANCES)
    tol = dict(rtol=rtol, atol=atol, max_step=jm.simulation["max_step"],
               integrator=integrator)
    coarse = integrator == "rosw" and theta_choice != "first" and SEARCH_TOLERANCES is not None
    tol_search = (dict(tol, rtol=float(SEARCH_TOLERANCES[0]), atol=float(SEARCH_TOLERANCES[1]))
                  if coarse else tol)
    raw_of: Dict[int, Tuple[SimulationResult, int]] = {}   # id(sim) -> (unwarped, its frames)
    F, P = tracks.n_frames, jm.n_phases
    min_frames = 2 * P + 1
    if F < min_frames:
        raise InvalidValueError(
            f"the clip has {F} frame(s); the {jm.category} model's {P} motion phases need at "
            f"least {min_frames} (2 per phase and one to start)", path=src, frame=F - 1)
    warn: List[str] = []
    yield 0.01, f"NRSfM reconstruction of {F} frames ({jm.category} base poses)"

    # -- 1. NRSfM --------------------------------------------------------------------------------
    clock.start()
    opts = dict(nrsfm_options or {})
    opts.setdefault("n_bases", jm.n_bases)
    rec: Reconstruction = reconstruct(tracks, jm.motion_model, should_cancel=should_cancel,
                                      **opts)
    clock.stop("nrsfm")
    warn.extend(f"NRSfM: {w}" for w in rec.warnings)
    cancel_check()
    yield 0.45, f"NRSfM done ({rec.residual_px:.1f} px RMS); k-NN in the joint space"

    # -- 2. k-NN ---------------------------------------------------------------------------------
    clock.start()
    D = rec.weights
    if D.shape[0] != jm.n_bases:  # defensive: a solver that returns another b
        D2 = np.zeros((jm.n_bases, jm.n_components))
        n = min(jm.n_bases, D.shape[0])
        D2[:n] = D[:n]
        D = D2
    rows = jm.knn.get("dct_rows")
    rel = _relative_residual(rec, tracks)
    if knn_rows == "auto":
        if rel > NOISY_RESIDUAL:
            rows = 1
            warn.append(f"noisy tracks (or a motion the {jm.category} model does not cover): "
                        f"the NRSfM reprojection residual is {100 * rel:.1f} % of the body's 2D "
                        f"height (> {100 * NOISY_RESIDUAL:.0f} %); the k-NN matches the clip's "
                        "mean pose only (the first DCT row of D)")
    elif knn_rows is None or isinstance(knn_rows, (int, np.integer)):
        rows = knn_rows
    else:
        raise InvalidValueError(f"knn_rows must be 'auto', an integer or None, got {knn_rows!r}")
    if refine_modes == "auto":
        refine_modes = REFINE_MODES if rel <= NOISY_RESIDUAL else ("offset",)
    if info is not None:
        info["refine_modes"] = list(refine_modes)
    jm_knn = jm.with_knn_rows(rows)
    if info is not None:
        info["knn_dct_rows"] = rows
        info["relative_residual"] = rel
    query = jm_knn.features(D)
    reg = jm_knn.regressor(n_neighbors)
    dist, idx = reg.kneighbors(query)
    dist, idx = dist[0], idx[0]
    y = reg.predict(query)[0]
    # how far the clip lies from the training set: always in the model's own features (a
    # residual that switched the k-NN to the mean pose may also be a motion it does not cover)
    d_own = (dist[0] if jm_knn is jm else
             float(np.linalg.norm(jm.features() - jm.features(D), axis=1).min()))
    scale = float(jm.knn.get("distance_scale", 1.0)) or 1.0
    scale_knn = float(jm_knn.knn.get("distance_scale", 1.0)) or 1.0
    knn_distance = float(d_own / scale)
    limit = float(jm.knn.get("warn_distance", 3.0) if warn_distance is None else warn_distance)
    if knn_distance > limit:
        warn.append(
            f"the clip is far from the {jm.category} training set: normalised k-NN distance "
            f"{knn_distance:.2f} > {limit:.2f} (training sequences lie at about 1 from each "
            f"other); it may be another kind of motion, several motion cycles or very noisy "
            f"tracks, and its physical parameters are extrapolated")
    targets = jm.targets()
    clock.stop("knn")
    cancel_check()
    names = [jm.sequences[i].get("clip", str(i)) for i in idx]
    yield 0.5, (f"nearest training sequences: {', '.join(names)} (distance "
                f"{knn_distance:.2f}); building the body model")

    # -- 3. body ---------------------------------------------------------------------------------
    clock.start()
    rough = np.asarray(rec.body_poses, dtype=float)            # (F, 21, 3), model frame, centred
    lengths = mean_bone_lengths(rough, rec.joints, src)
    rec_stature = stature(lengths)
    s_body = float(body_height) / rec_stature if body_height is not None else 1.0
    height = float(body_height) if body_height is not None else rec_stature
    rough = rough * s_body
    shape_motion = Motion3D(positions=rough, fps=tracks.fps, joints=rec.joints,
                            source=tracks.source)
    body = BodyModel.from_motion(shape_motion, body_mass=float(body_mass),
                                 table=jm.anthropometry.get("table", "de_leva_male"),
                                 contact=jm.anthropometry.get("contact", "sole4"))
    clock.stop("body")
    cancel_check()

    # -- 4. simulation -------------------------------------------------------------------------
    clock.start()
    candidates = [("k-NN regression", y)]
    if len(idx) > 1 or not np.allclose(targets[idx[0]], y):
        candidates += [(f"nearest neighbour {k + 1} ({names[k]})", targets[i])
                       for k, i in enumerate(idx)]
    clip_s = F / tracks.fps
    ratio = clip_s / max(float(jm.split_targets(y)["duration"]), 1e-9)
    if timing == "auto":
        modes = ["real", "warp"] if abs(np.log(ratio)) <= np.log(WARP_RATIO) else \
            ["warp", "real"]
    elif timing in ("real", "warp"):
        modes = [timing]
    else:
        raise InvalidValueError(f"timing must be 'auto', 'real' or 'warp', got {timing!r}")
    def candidate_theta(parts: dict) -> Theta:
        return adapt_theta(parts["theta"], body, jm, clearance=parts["clearance"],
                           training_stature=parts["stature"], body_mass=float(body_mass))

    if theta_choice not in ("first", "best", "phase"):
        raise InvalidValueError(f"theta_choice must be 'first', 'best' or 'phase', got "
                                f"{theta_choice!r}")
    attempts = [(m, c) for m in modes for c in candidates]
    sim = None
    failures: List[SolverError] = []
    used = None
    # "best": the rough reconstruction the candidates are scored against (centred per frame)
    rough_c = rough[:, [rec.joints.index(j) for j in sk.JOINTS]]
    rough_c = rough_c - rough_c.mean(axis=1, keepdims=True)
    scored: List[tuple] = []
    frac = [0.5]

    def step(f: float) -> float:
        frac[0] = max(frac[0], min(f, 0.85))
        return frac[0]

    if theta_choice == "phase":
        # phase by phase the closest of the candidates' spring sets (one batch per phase), on
        # the regression's phase timing; falls back to "best" when it cannot run
        parts0 = jm.split_targets(candidates[0][1])
        fr0 = np.maximum.accumulate(np.clip(parts0["phase_edges"], 0.0, 1.0))
        mode = modes[0]
        F_sim = F if mode == "real" else max(min_frames,
                                             int(round(parts0["duration"] * tracks.fps)))
        edges = fractions_to_edges(fr0, F_sim)
        thetas, labels = [], []
        for label, yy in candidates:
            try:
                thetas.append(candidate_theta(jm.split_targets(yy)))
                labels.append(label)
            except MonoKineticsError:
                continue
        yield step(0.55), (f"simulation: phase by phase the closest of {len(thetas)} "
                           "candidates' springs")
        if info is not None:
            info["refined"], info["refine_mode"] = False, None
        try:
            if not thetas:
                raise SolverError("no valid Theta candidate", frame=0)
            passes = (0,) + (tuple((int(refine), m) for m in refine_modes)
                             if refine > 0 else ())
            refined = [e for e in passes if not np.isscalar(e)]

            def name_of(e) -> str:
                if np.isscalar(e):
                    return "candidates"
                return "refined" if len(refined) == 1 else f"refined ({e[1]})"

            # pass 0: the candidates' own springs; pass 1: with refined rest angles, in
            # lockstep.  The whole clip decides (a refinement that helps one phase can spoil
            # the phases after it)
            back: dict = {}
            per_phase_fine = coarse and SECOND_INTEGRATION == "per phase"
            gen = _greedy_phase_passes(body, thetas, edges, tracks.fps, rough_c, F,
                                       **tol_search,
                                       passes=passes, should_cancel=should_cancel,
                                       backtracked=back, lookahead=float(lookahead),
                                       fine_tol=((tol["rtol"], tol["atol"]) if per_phase_fine
                                                 else None),
                                       jac_tol=(tuple(map(float, JACOBIAN_TOLERANCES))
                                                if coarse and JACOBIAN_TOLERANCES is not None
                                                else None))
            name = ("closest springs per phase" + (", with and without refined rest angles"
                                                   if len(passes) > 1 else ""))
            while True:
                try:
                    p = next(gen)
                except StopIteration as stop:
                    results = stop.value
                    break
                yield (step(0.55 + 0.30 * (p + 1) / P),
                       f"simulation ({name}): phase {p + 1}/{P} done")
            outcomes = []                     # (rounds, (sim, chosen, scores)) per pass
            for rounds, res_ in zip(passes, results):
                if isinstance(res_, SolverError):
                    failures.append(SolverError(
                        f"per-phase choice with refined rest angles: {res_.message}; kept the "
                        "unrefined one", frame=res_.frame))
                else:
                    outcomes.append((rounds, res_))
            # which pass: the 2D reprojection residual against the tracks (noise-free in
            # expectation) on clean tracks, else the whole-clip NRSfM score (each pass's last
            # phase score): on noisy tracks the residuals differ by the noise only
            sims = [(r, warp_simulation(v[0], F, tracks.fps) if F_sim != F else v[0], v)
                    for r, v in outcomes]
            px = [_reprojection_px(sm, tracks) if len(sims) > 1 else np.nan
                  for _, sm, _ in sims]
            by_px = pass_choice == "reprojection" or (pass_choice == "auto"
                                                      and rel <= NOISY_RESIDUAL)
            by_px = by_px and bool(np.all(np.isfinite(px)))
            key = px if by_px else [v[2][-1] for _, _, v in sims]
            used_pass, sim, (_, chosen, ph_scores) = sims[int(np.argmin(key))]
            if not per_phase_fine:
                raw_of[id(sim)] = (sims[int(np.argmin(key))][2][0], F_sim)
            redone = sorted({q_ for v_ in back.values() for q_ in v_})   # in any pass
            rounds_used = not np.isscalar(used_pass)
            if info is not None:
                info["refined"] = rounds_used
                info["refine_mode"] = used_pass[1] if rounds_used else None
                info["pass_used"] = name_of(used_pass)
                info["pass_nrsfm_mpjpe"] = {name_of(r): v[2][-1] for r, _, v in sims}
                info["pass_reprojection_px"] = {name_of(r): float(e)
                                                for (r, _, _), e in zip(sims, px)}
                info["pass_choice"] = "reprojection" if by_px else "nrsfm"
            what = "per phase: " + ", ".join(labels[c] for c in chosen)
            if rounds_used:
                what += f" (rest angles refined: {used_pass[1]})"
            if mode != "real":
                what += f" (time-warped from {F_sim} frames)"
            used = (what, fractions_to_edges(fr0, F), mode)
            if info is not None:
                info["phase_choices"] = [labels[c] for c in chosen]
                info["phase_nrsfm_mpjpe"] = ph_scores
                info["phase_backtracked"] = redone
            if redone or WHOLE_THETA_TOO:
                # the whole-Theta candidates ("best") run too, and the closest to the NRSfM
                # is kept: the per-phase choice is greedy, a phase's closest springs can leave
                # a state the later phases cannot recover from (and after a backtrack the
                # phases' springs barely fit together)
                if redone:
                    warn.append("every candidate's springs diverged in a later phase: "
                                f"phase(s) {', '.join(str(i + 1) for i in redone)} of {P} "
                                "were re-chosen (in a refinement pass or the unrefined one), "
                                "and the whole-Theta candidates were compared too")
                sp_ = sim.joint_positions()
                scored.append((float(sequence_errors(sp_ - sp_.mean(axis=1, keepdims=True),
                                                     rough_c)["mpjpe"]), sim, used))
            else:
                attempts = []
        except SolverError as exc:
            failures.append(SolverError(f"per-phase choice: {exc.message}", frame=exc.frame))
            theta_choice = "best"
    for a_i, (mode, (label, yy)) in enumerate(attempts):
        if scored and mode != scored[-1][2][2]:
            break           # "best": a timing mode had successes; the other is not needed
        parts = jm.split_targets(yy)
        fr = np.maximum.accumulate(np.clip(parts["phase_edges"], 0.0, 1.0))
        F_sim = F if mode == "real" else max(
            min_frames, int(round(parts["duration"] * tracks.fps)))
        edges = fractions_to_edges(fr, F_sim)
        what = label if mode == "real" else f"{label}, time-warped from {F_sim} frames"
        try:
            theta = candidate_theta(parts)
        except MonoKineticsError as exc:
            failures.append(SolverError(f"{what}: invalid Theta ({exc})", frame=0))
            continue
        gen = simulate_clip(body, theta, edges, tracks.fps,
                            **(tol if WHOLE_THETA_FINE else tol_search),
                            should_cancel=should_cancel)
        try:
            while True:
                p, _ = next(gen)
                done = (p + 1) / P if theta_choice == "first" else \
                    (a_i % len(candidates) + (p + 1) / P) / len(candidates)
                yield (step(0.5 + 0.35 * done),
                       f"simulation ({what}): phase {p + 1}/{P} done")
        except StopIteration as stop:
            sim = stop.value
        except SolverError as exc:
            fail = 0 if exc.frame is None else int(exc.frame)
            if F_sim != F:
                fail = int(round(fail * (F - 1) / max(F_sim - 1, 1)))
            failures.append(SolverError(f"{what}: {exc.message}", frame=fail))
            yield step(0.5 + 0.005 * (a_i + 1)), (
                f"simulation ({what}) diverged at frame {fail}; trying the next candidate")
            continue
        raw = sim
        if F_sim != F:
            sim = warp_simulation(sim, F, tracks.fps)
        if not WHOLE_THETA_FINE:
            raw_of[id(sim)] = (raw, F_sim)
        used = (what, fractions_to_edges(fr, F), mode)
        if theta_choice == "first":
            break
        sp = sim.joint_positions()
        err = sequence_errors(sp - sp.mean(axis=1, keepdims=True), rough_c)["mpjpe"]
        scored.append((float(err), sim, used))
        nxt = attempts[a_i + 1][0] if a_i + 1 < len(attempts) else None
        if nxt != mode:     # all candidates of this timing mode done: keep the closest
            break
    if scored:
        err, sim, used = min(scored, key=lambda x: x[0])
        if info is not None:
            info["candidate_nrsfm_mpjpe"] = {u[0]: e for e, _, u in scored}
            if not used[0].startswith("per phase"):
                info["refined"], info["refine_mode"] = False, None   # a whole Theta won
                info["pass_used"] = "whole Theta"
    if sim is None:
        first = failures[0]
        raise SolverError("the simulation diverged for every Theta candidate: "
                          + "; ".join(f"{f.message} (frame {f.frame})" for f in failures),
                          path=src, frame=first.frame)
    reg_failed = any(f.message.startswith("k-NN regression") for f in failures)
    # (the per-phase result replaces the regression anyway: no warning when it is kept)
    if failures and (theta_choice == "first"
                     or (reg_failed and not used[0].startswith("per phase"))):
        warn.append(f"the simulation of the k-NN regressed Theta diverged at frame "
                    f"{failures[0].frame}; used the {used[0]} instead")
    if coarse and id(sim) in raw_of:
        # the motion kept, integrated again at the output tolerances (after a search at
        # SEARCH_TOLERANCES; only with SECOND_INTEGRATION = "whole" or WHOLE_THETA_FINE off)
        raw, F_raw = raw_of[id(sim)]
        yield step(0.85), "simulation: the motion kept, at the output tolerance"
        try:
            fine = _resimulate(body, raw, tol, should_cancel)
        except SolverError as exc:
            warn.append(f"the motion kept diverged at frame {exc.frame} when integrated again "
                        f"at the output tolerance (rtol {tol['rtol']:g}); its forces and "
                        f"torques are those of the search (rtol {tol_search['rtol']:g})")
        else:
            if info is not None:
                moved = np.linalg.norm(fine.joint_positions() - raw.joint_positions(), axis=-1)
                info["search_to_output_joint_change_m"] = float(np.nanmax(moved))
            sim = warp_simulation(fine, F, tracks.fps) if F_raw != F else fine
    if used[2] == "warp" and abs(np.log(ratio)) > np.log(WARP_RATIO):
        warn.append(f"the clip lasts {clip_s:.2f} s, {ratio:.2f} x the {jm.category} training "
                    f"sequences it resembles: their simulated motion was time-warped onto it "
                    "(torques and forces are those of the warped states)")
    clock.stop("simulation")
    cancel_check()
    yield 0.86, "recovering the camera path"

    # -- 5. results ------------------------------------------------------------------------------
    positions = sim.joint_positions()
    floor = float(sim.contact.floor_height) if sim.contact is not None else 0.0
    depth = floor - positions[..., 2]
    if np.nanmax(depth) > JOINT_FLOOR_DEPTH:
        f_, j_ = np.unravel_index(int(np.nanargmax(depth)), depth.shape)
        warn.append(f"the simulated body fell through the floor: at frame {f_} the "
                    f"{sk.JOINTS[j_]} is {depth[f_, j_]:.2f} m below it (only the soles have "
                    f"contact); the {used[0]} gave no better motion, treat this result with "
                    "care")
    tau_int = sim.joint_torques()
    torques = np.zeros((F, sk.N_DOF))
    torques[:, 6:] = tau_int
    cf = sim.contact_forces()
    foot_forces = np.stack([sim.grf("l"), sim.grf("r")], axis=1)
    cop = np.stack([sim.cop("l"), sim.cop("r")], axis=1)
    # the rough reconstruction aligned to the simulation: per-frame heading + joint mean
    J = sk.JOINT_INDEX
    lat = positions[:, J["r_hip"]] - positions[:, J["l_hip"]]
    lat[:, 2] = 0.0
    R = _yaw_about_z(lat)
    nrsfm_positions = np.einsum("fab,fjb->fja", R, rough - rough.mean(axis=1, keepdims=True)) \
        + positions.mean(axis=1, keepdims=True)

    clock.start()
    camera = None
    try:
        camera = recover_camera_path(positions, tracks, joints=sk.JOINTS, model=camera_model,
                                     smooth=camera_smooth, focal_px=camera_focal_px,
                                     should_cancel=should_cancel)
    except SolverError as exc:
        warn.append(f"camera path not recovered: {exc.message}")
    clock.stop("camera")
    cancel_check()
    yield 0.96, "analysis"

    clock.start()
    lumbar = -sim.lumbar_flexion_torque()              # positive = extension moment
    e_lv = lumbar_effort(lumbar, tracks.fps)
    result = Result(
        fps=tracks.fps, joints=sk.JOINTS, positions=positions, q=sim.q, qdot=sim.qd,
        torques=torques, contact_points=tuple(body.contact_names), contact_forces=cf,
        foot_forces=foot_forces, cop=cop, phases=sim.phase_index(), lumbar_torque=lumbar,
        e_lv=e_lv, body_mass=float(body_mass), body_height=height,
        nrsfm_positions=nrsfm_positions, bone_lengths_nrsfm=_bone_lengths(rough),
        reprojection_px=float(rec.residual_px), knn_distance=knn_distance, camera=camera,
        category=jm.category, source=tracks.source, warnings=tuple(warn))
    clock.stop("analysis")
    clock.total()
    if info is not None:
        info.update(neighbours=[int(i) for i in idx], neighbour_clips=names,
                    neighbour_distances=[float(d / scale_knn) for d in dist],
                    theta_source=used[0],
                    phase_edges=[int(e) for e in used[1]], timing=used[2], scale=s_body,
                    failures=[f"{f.message} (frame {f.frame})" for f in failures])
    yield 1.0, (f"done in {tim['total']:.1f} s" + (f" ({len(warn)} warning(s))" if warn else ""))
    yield result
    return result


def run(tracks: Tracks2D, model: ModelLike, progress: Progress = None,
        should_cancel: Cancel = None, **kwargs) -> Result:
    """Run :func:`run_steps` to the end; ``progress(fraction, message)`` sees every step.

    Keyword arguments go to :func:`run_steps`.
    """
    result = None
    for item in run_steps(tracks, model, should_cancel=should_cancel, **kwargs):
        if isinstance(item, Result):
            result = item
        elif progress is not None:
            progress(*item)
    assert result is not None
    return result
