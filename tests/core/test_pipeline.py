"""The inference pipeline (Sec. 5): tracks -> NRSfM -> k-NN -> simulation -> camera -> Result."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import jm_synthetic as S
from core import skeleton as sk
from core.errors import (CancelledError, InvalidValueError, ModelFileError, ShapeError,
                         SolverError)
from core.jointmodel import JointModel, stature
from core.metrics import sequence_errors
from core.nrsfm.synthetic import project, random_camera_path
from core.pipeline import run, run_steps
from core.result import Result

ROOT = Path(__file__).resolve().parents[2]
TRACKS = ROOT / "sample_data" / "tracks" / "pose2sim_balancing_cam01.csv"


@pytest.fixture(scope="module")
def synthetic():
    return S.build()


def _tracks(motion, seed=0, **kw):
    rng = np.random.default_rng(seed)
    cams = random_camera_path(motion.positions.mean(axis=1), rng, distance=(4.0, 8.0))
    tracks, cam_frame = project(motion.positions, motion.joints, cams, fps=motion.fps, **kw)
    return tracks, cam_frame, cams


@pytest.fixture(scope="module")
def own_runs(synthetic):
    """Every synthetic training sequence projected by a random camera and run through the
    pipeline (weak-perspective camera model, to keep the test short)."""
    jm, motions, _ = synthetic
    out = []
    for k, m in enumerate(motions):
        tracks, cam_frame, cams = _tracks(m, seed=k)
        info, timings = {}, {}
        res = run(tracks, jm, camera_model="weak_perspective", info=info, timings=timings,
                  theta_choice="first")
        out.append((tracks, res, info, timings, cams))
    return out


def test_own_projection_finds_own_theta(synthetic, own_runs):
    jm, motions, _ = synthetic
    for k, (_, res, info, _, _) in enumerate(own_runs):
        assert info["neighbours"][0] == k, (k, info)
        assert info["theta_source"] == "k-NN regression"
        # the query is far closer to its own sequence than to any other (normalised units)
        assert info["neighbour_distances"][0] < 0.8 * info["neighbour_distances"][1]
        assert res.knn_distance == pytest.approx(info["neighbour_distances"][0])
        assert not res.warnings


def test_own_projection_reproduces_motion(synthetic, own_runs):
    """With its own Theta the simulation retraces the sequence: the final 3D error (one rigid
    alignment per sequence) is a few centimetres."""
    _, motions, _ = synthetic
    for k, (_, res, _, _, _) in enumerate(own_runs):
        truth = motions[k].positions
        err = sequence_errors(res.positions, truth)
        # Theta is a 2-neighbour weighted mean and the body is rebuilt from the NRSfM bone
        # lengths (a little off the training body): 5 cm MPJPE bounds it with room
        assert err["mpjpe"] < 0.05, (k, err)


def test_result_is_complete(synthetic, own_runs):
    jm = synthetic[0]
    tracks, res, info, timings, _ = own_runs[2]
    F = tracks.n_frames
    assert isinstance(res, Result) and res.n_frames == F and res.joints == sk.JOINTS
    for name in ("positions", "q", "qdot", "torques", "contact_forces", "foot_forces",
                 "lumbar_torque", "nrsfm_positions", "bone_lengths_nrsfm"):
        assert np.isfinite(getattr(res, name)).all(), name
    np.testing.assert_array_equal(res.torques[:, :6], 0.0)          # no root forces
    assert set(np.unique(res.phases)) <= {0, 1} and res.phases[0] == 0 and res.phases[-1] == 1
    assert res.contact_points == tuple(jm.anthropometry["contact_points"])
    # per-foot GRF is the sum over that foot's contact points (same numbers summed)
    left = [i for i, n in enumerate(res.contact_points) if n.startswith("l_")]
    np.testing.assert_allclose(res.foot_forces[:, 0], res.contact_forces[:, left].sum(axis=1),
                               rtol=1e-12, atol=1e-9)
    # standing still: the feet carry the body weight on average (contact springs oscillate)
    fz = res.foot_forces[..., 2].sum(axis=1)
    assert 0.5 < fz.mean() / (res.body_mass * 9.81) < 1.5
    np.testing.assert_allclose(res.e_lv, np.sum(res.lumbar_torque ** 2), rtol=1e-12)
    # rigid bones after physics (the simulation's skeleton is rigid: round-off only)
    pairs = np.array(sk.bone_index_pairs(sk.JOINTS))
    L = np.linalg.norm(res.positions[:, pairs[:, 1]] - res.positions[:, pairs[:, 0]], axis=-1)
    assert L.std(axis=0).max() < 1e-9
    # the rough NRSfM motion is aligned frame by frame to the simulated one's joint mean
    np.testing.assert_allclose(res.nrsfm_positions.mean(axis=1), res.positions.mean(axis=1),
                               atol=1e-12)
    assert res.bone_lengths_nrsfm.shape == (F, len(sk.BONES))
    assert res.camera is not None and res.camera.model == "weak_perspective"
    assert np.nanmedian(res.camera.residual_px) < 15.0
    assert res.reprojection_px < 5.0          # noise-free projection of a model motion
    assert res.body_height == pytest.approx(stature(np.median(res.bone_lengths_nrsfm, 0)),
                                            rel=0.05)
    for stage in ("nrsfm", "knn", "body", "simulation", "camera", "analysis", "total"):
        assert timings[stage] >= 0 and timings[stage + "_cpu"] >= 0


def test_result_round_trip(own_runs, tmp_path):
    res = own_runs[0][1]
    res = replace(res, warnings=("a warning",))
    res.save_npz(tmp_path / "r.npz")
    back = Result.load_npz(tmp_path / "r.npz")
    assert back.warnings == ("a warning",)
    np.testing.assert_array_equal(back.positions, res.positions)


def test_run_steps_protocol(synthetic, own_runs):
    jm, motions, _ = synthetic
    tracks = own_runs[1][0]
    items = list(run_steps(tracks, jm, camera_model="weak_perspective"))
    assert isinstance(items[-1], Result)
    steps = items[:-1]
    assert all(isinstance(f, float) and isinstance(m, str) for f, m in steps)
    fr = [f for f, _ in steps]
    assert fr[0] >= 0 and fr[-1] == 1.0 and all(b >= a for a, b in zip(fr, fr[1:]))
    seen = []
    run(tracks, jm, progress=lambda f, m: seen.append(m), camera_model="weak_perspective")
    assert seen[:-1] == [m for _, m in steps][:-1]        # the last one states the time
    assert seen[-1].startswith("done in")
    polls = [0]

    def cancel():              # cancel at the third poll (inside the pipeline)
        polls[0] += 1
        return polls[0] >= 3
    with pytest.raises(CancelledError):
        run(tracks, jm, should_cancel=cancel, camera_model="weak_perspective")
    assert polls[0] == 3


def test_body_height_and_mass_scale_the_body(synthetic, own_runs):
    jm = synthetic[0]
    tracks = own_runs[0][0]
    a = run(tracks, jm, body_height=1.6, body_mass=60.0, camera_model="weak_perspective")
    b = run(tracks, jm, body_height=1.9, body_mass=90.0, camera_model="weak_perspective")
    assert a.body_height == 1.6 and b.body_mass == 90.0
    pairs = np.array(sk.bone_index_pairs(sk.JOINTS))

    def lengths(r):
        return np.linalg.norm(r.positions[0, pairs[:, 1]] - r.positions[0, pairs[:, 0]], axis=1)
    # the reconstruction is scaled as a whole: bone-length ratio = height ratio (round-off)
    np.testing.assert_allclose(lengths(b) / lengths(a), 1.9 / 1.6, rtol=1e-9)
    # standing on the floor either way: heels and toes within 2 cm of z = 0 at the start
    for r in (a, b):
        feet = [sk.JOINT_INDEX[j] for j in ("l_heel", "l_toe", "r_heel", "r_toe")]
        assert np.abs(r.positions[0, feet, 2]).max() < 0.05


def test_clip_shorter_than_the_phases(synthetic, own_runs):
    jm = synthetic[0]
    short = own_runs[0][0].frames(0, 4)
    with pytest.raises(InvalidValueError, match="4 frame.*need at least 5") as exc:
        list(run_steps(short, jm))
    assert exc.value.frame == 3


def test_diverging_simulation_is_a_typed_error(synthetic, own_runs):
    jm = synthetic[0]
    # every training body starts 0.8 m inside the floor: every candidate falls through it
    sunk = replace(jm, clearance=np.full(jm.n_sequences, -0.8))
    with pytest.raises(SolverError, match="every Theta candidate") as exc:
        run(own_runs[1][0], sunk, camera_model="weak_perspective")
    assert exc.value.frame is not None and exc.value.frame >= 0
    assert exc.value.path == own_runs[1][0].source


def test_fallback_to_a_neighbour_is_reported(synthetic, own_runs):
    jm = synthetic[0]
    cl = jm.clearance.copy()
    cl[0] = -3.0            # sequence 0's Theta is broken; the regression mixes it in
    bad = replace(jm, clearance=cl)
    info = {}
    res = run(own_runs[1][0], bad, camera_model="weak_perspective", info=info,
              theta_choice="first")
    assert info["neighbours"][:2] == [1, 0]
    assert info["theta_source"].startswith("nearest neighbour 1")
    assert any("diverged" in w and "nearest neighbour 1" in w for w in res.warnings)
    assert np.isfinite(res.positions).all()


def test_best_candidate_is_the_closest_to_the_nrsfm(synthetic, own_runs):
    """theta_choice="best" simulates the regression and every neighbour and keeps the one
    whose motion is closest to the clip's own NRSfM; on a training sequence's own projection
    that is its own Theta (neighbour 1) or the regression, and it is no worse than "first"."""
    jm, motions, _ = synthetic
    tracks, first, info_first, _, _ = own_runs[2]
    info = {}
    res = run(tracks, jm, camera_model="weak_perspective", info=info, theta_choice="best")
    scores = info["candidate_nrsfm_mpjpe"]
    assert len(scores) == 1 + len(info["neighbours"])
    assert info["theta_source"] == min(scores, key=scores.get)
    assert info["theta_source"] in ("k-NN regression", "nearest neighbour 1 (%s)"
                                    % info["neighbour_clips"][0])
    truth = motions[2].positions
    assert sequence_errors(res.positions, truth)["mpjpe"] <= \
        sequence_errors(first.positions, truth)["mpjpe"] + 1e-3
    # a broken candidate (falls through the floor) is skipped without a warning
    cl = jm.clearance.copy()
    cl[info["neighbours"][-1]] = -3.0
    info2 = {}
    res2 = run(tracks, replace(jm, clearance=cl), camera_model="weak_perspective", info=info2,
               theta_choice="best")
    # (the regression mixes the broken Theta in, so it may fail too)
    fails = info2["failures"]
    assert any(f"({info['neighbour_clips'][-1]})" in f for f in fails), fails
    assert len(info2["candidate_nrsfm_mpjpe"]) + len(fails) == len(scores)
    assert info2["theta_source"] in info2["candidate_nrsfm_mpjpe"]
    assert np.isfinite(res2.positions).all()
    if info2["theta_source"].startswith("k-NN regression"):
        assert not any("diverged" in w for w in res2.warnings)
    with pytest.raises(InvalidValueError, match="theta_choice"):
        run(tracks, jm, theta_choice="closest")


def test_greedy_phase_simulation_picks_the_closest_springs_and_is_continuous(synthetic):
    """The per-phase choice (theta_choice="phase") on known Thetas: with the NRSfM target being
    sequence 1's own motion, sequence 1's springs win every phase; the stitched simulation is
    one continuous trajectory (re-simulated in one go with the chosen springs it agrees); a
    candidate that falls through the floor is dropped, not fatal."""
    from core.physics import BodyModel, simulate
    from core.pipeline import _greedy_phase_simulation
    jm, motions, thetas = synthetic
    body = BodyModel.from_motion(motions[0], 75.0)
    edges = np.array([0, S.N_FRAMES // 2, S.N_FRAMES])
    first = simulate(body, thetas[1].q0, thetas[1].qd0, np.arange(S.N_FRAMES) / S.FPS,
                     thetas[1].springs(), thetas[1].contact(0.0),
                     phase_times=[edges[1] / S.FPS])
    target = first.joint_positions()
    target = target - target.mean(axis=1, keepdims=True)
    sunk = replace(thetas[2], q0=thetas[2].q0 - np.r_[0.0, 0.0, 3.0, np.zeros(26)])
    cands = [thetas[0], thetas[1], sunk]
    def greedy(target):
        gen = _greedy_phase_simulation(body, cands, edges, S.FPS, target, S.N_FRAMES,
                                       rtol=1e-6, atol=1e-8, max_step=0.01)
        done = []
        while True:
            try:
                done.append(next(gen))
            except StopIteration as stop:
                assert done == [0, 1]
                return stop.value

    sim, chosen, scores = greedy(target)
    assert chosen == [1, 1]
    assert scores[-1] < 1e-3
    np.testing.assert_allclose(sim.q, first.q, atol=1e-3)
    # continuity: one simulation from the stitched start with the chosen springs
    again = simulate(body, sim.q[0], sim.qd[0], sim.t, sim.springs, sim.contact,
                     phase_times=sim.phase_times, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(again.q, sim.q, atol=1e-3)
    # a target that is another sequence's motion picks that one
    other = motions[0].positions - motions[0].positions.mean(axis=1, keepdims=True)
    _, chosen0, _ = greedy(other)
    assert chosen0 == [0, 0]


def test_passes_that_kept_the_same_state_share_their_candidates_runs(synthetic, monkeypatch):
    """Two unrefined passes keep the same state every phase: the later phases simulate the
    candidates once (a batch of C, not 2C), and both passes return the same motion."""
    import core.physics.fit_sim as fs
    from core.physics import BodyModel
    from core.pipeline import _greedy_phase_passes
    jm, motions, thetas = synthetic
    body = BodyModel.from_motion(motions[0], 75.0)
    edges = np.array([0, S.N_FRAMES // 2, S.N_FRAMES])
    target = motions[1].positions - motions[1].positions.mean(axis=1, keepdims=True)
    sizes = []
    orig = fs.simulate_batch

    def spy(model, y0, *a, **k):
        sizes.append(len(y0))
        return orig(model, y0, *a, **k)
    monkeypatch.setattr(fs, "simulate_batch", spy)
    gen = _greedy_phase_passes(body, thetas[:3], edges, S.FPS, target, S.N_FRAMES, rtol=1e-4,
                               atol=1e-6, max_step=0.01, passes=(0, 0))
    while True:
        try:
            next(gen)
        except StopIteration as stop:
            out = stop.value
            break
    # without the sharing phase 1 is a batch of 6 (with the lookahead, members holding a
    # batch's steps down may be finished on their own: batches of 1)
    assert sizes[0] == 3 and max(sizes) == 3, sizes
    (a, ca, sa), (b, cb, sb) = out
    assert ca == cb and sa == sb
    np.testing.assert_array_equal(a.q, b.q)


def _drain(gen):
    """Run a generator to its end; its return value."""
    while True:
        try:
            next(gen)
        except StopIteration as stop:
            return stop.value


def _own_motion(synthetic, body_of: int = 1):
    """A body (from sequence ``body_of``'s motion), two phase edges, sequence 1's Theta and
    its own simulated motion on that body, centred per frame."""
    from core.physics import BodyModel, simulate
    jm, motions, thetas = synthetic
    body = BodyModel.from_motion(motions[body_of], 75.0)
    edges = np.array([0, S.N_FRAMES // 2, S.N_FRAMES])
    th = thetas[1]
    truth = simulate(body, th.q0, th.qd0, np.arange(S.N_FRAMES) / S.FPS, th.springs(),
                     th.contact(0.0), phase_times=[edges[1] / S.FPS]).joint_positions()
    return body, edges, th, truth - truth.mean(axis=1, keepdims=True)


def _shifted_rest_angles(synthetic):
    """Sequence 1's body, two phase edges, its Theta, its own centred simulated motion, the
    knee and hip flexion DOFs, and its Theta with those rest angles shifted by 0.15 rad."""
    body, edges, th, truth = _own_motion(synthetic)
    dofs = [sk.DOF_NAMES.index(n) - 6 for n in ("l_shank.flexion", "r_shank.flexion",
                                                "l_thigh.flexion", "r_thigh.flexion")]
    shift = np.zeros_like(th.q_rest)
    shift[:, dofs] = 0.15
    shifted = replace(th, q_rest=th.q_rest + shift)
    return body, edges, th, truth, dofs, shifted


def test_rest_angle_refinement_undoes_a_shifted_rest_angle(synthetic):
    """refine > 0: with the target being sequence 1's own motion and its Theta given with every
    knee and hip rest angle shifted by 0.15 rad, the per-phase refinement moves the rest angles
    back (most of the shift) and brings the motion much closer; stiffness and damping stay the
    candidate's; without refinement the shifted springs are used as they are."""
    from core.pipeline import _greedy_phase_simulation
    body, edges, th, truth, dofs, shifted = _shifted_rest_angles(synthetic)

    def greedy(refine):
        return _drain(_greedy_phase_simulation(body, [shifted], edges, S.FPS, truth,
                                               S.N_FRAMES, rtol=1e-6, atol=1e-8, max_step=0.01,
                                               refine=refine))

    sim0, _, s0 = greedy(0)
    sim3, _, s3 = greedy(3)
    np.testing.assert_array_equal(sim0.springs[0].q_rest, shifted.q_rest[0])
    assert s3[-1] < 0.5 * s0[-1], (s0, s3)
    for p, sp in enumerate(sim3.springs):
        np.testing.assert_array_equal(sp.kappa, shifted.kappa[p])
        np.testing.assert_array_equal(sp.damping, shifted.damping[p])
        left = np.abs(sp.q_rest[dofs] - th.q_rest[p, dofs])
        assert left.mean() < 0.5 * 0.15, (p, left)


def test_a_refinement_trial_that_falls_through_the_floor_is_not_kept(synthetic, monkeypatch):
    """The shifted-rest-angle case, with every refinement trial's joints lowered by 1 m (the
    trials are the batches of more than one member; the score, centred per frame, cannot see
    the drop): no trial is kept, so the refined run ends where the unrefined one does."""
    from core import pipeline
    from core.physics.simulate import SimulationResult
    body, edges, th, truth, dofs, shifted = _shifted_rest_angles(synthetic)

    def greedy(refine):
        return _drain(pipeline._greedy_phase_simulation(
            body, [shifted], edges, S.FPS, truth, S.N_FRAMES, rtol=1e-6, atol=1e-8,
            max_step=0.01, refine=refine))

    _, _, s0 = greedy(0)
    orig = SimulationResult.joint_positions

    def sinking(self, *a, **k):
        pos = orig(self, *a, **k)
        if pos.ndim == 4 and pos.shape[1] > 1:          # a batch of refinement trials
            pos = pos.copy()
            pos[..., 2] -= 1.0
        return pos
    monkeypatch.setattr(SimulationResult, "joint_positions", sinking)
    sim3, _, s3 = greedy(3)
    assert s3 == pytest.approx(s0, rel=1e-9)
    for p, sp in enumerate(sim3.springs):
        np.testing.assert_array_equal(sp.q_rest, shifted.q_rest[p])
    # the check off: the same lowered trials are kept (they are closer)
    monkeypatch.setattr(pipeline, "JOINT_FLOOR_DEPTH", np.inf)
    _, _, s3_off = greedy(3)
    assert s3_off[-1] < 0.5 * s0[-1]


def test_one_gauss_newton_round_undoes_more_of_a_shifted_rest_angle_than_the_offset_step(
        synthetic, monkeypatch):
    """The same shifted Theta, one refinement round per phase, both modes in lockstep: the
    Gauss-Newton round (finite-difference Jacobian of the joints over every rest angle)
    brings the motion closer than the mean-offset round, and moves the shifted rest angles
    back by most of the shift; an unknown mode is a typed error.  Without the lookahead: with
    it, phase 0's rest angles are also fitted to phase 1's frames, which phase 1's shifted
    springs spoil until phase 1 is refined."""
    from core import pipeline
    from core.pipeline import _greedy_phase_passes
    monkeypatch.setattr(pipeline, "LOOKAHEAD", 0.0)
    body, edges, th, truth, dofs, shifted = _shifted_rest_angles(synthetic)

    def passes(ps):
        return _drain(_greedy_phase_passes(body, [shifted], edges, S.FPS, truth, S.N_FRAMES,
                                           rtol=1e-6, atol=1e-8, max_step=0.01, passes=ps))

    (s0, _, sc0), (s_off, _, sc_off), (s_gn, _, sc_gn) = passes(
        (0, (1, "offset"), (1, "gauss-newton")))
    assert sc_gn[-1] < 0.7 * sc_off[-1] and sc_off[-1] < 0.5 * sc0[-1], (sc0, sc_off, sc_gn)
    for p, sp in enumerate(s_gn.springs):
        left = np.abs(sp.q_rest[dofs] - th.q_rest[p, dofs])
        assert left.mean() < 0.3 * 0.15, (p, left)
        np.testing.assert_array_equal(sp.kappa, shifted.kappa[p])
    with pytest.raises(InvalidValueError, match="refinement mode"):
        passes(((1, "newton"),))


def test_refined_and_unrefined_runs_the_closer_in_2d_is_kept(synthetic, own_runs, monkeypatch):
    jm, motions, _ = synthetic
    tracks = own_runs[2][0]
    info = {}
    run(tracks, jm, camera_model="weak_perspective", info=info, theta_choice="phase", refine=1)
    scores, px = info["pass_nrsfm_mpjpe"], info["pass_reprojection_px"]
    names = {"candidates", "refined (offset)", "refined (gauss-newton)"}
    assert set(scores) == set(px) == names
    assert all(np.isfinite(v) and v >= 0 for v in px.values())
    kept = min(px, key=px.get)                       # the run closest in 2D
    assert info["refined"] == (kept != "candidates")
    assert info["refine_mode"] == (kept[9:-1] if info["refined"] else None)
    assert info["phase_nrsfm_mpjpe"][-1] == scores[kept]
    assert ("rest angles refined" in info["theta_source"]) == info["refined"]
    # one mode: one refined pass, named "refined"
    info1 = {}
    run(tracks, jm, camera_model="weak_perspective", info=info1, theta_choice="phase", refine=1,
        refine_modes=("offset",))
    assert set(info1["pass_reprojection_px"]) == {"candidates", "refined"}
    assert info1["pass_nrsfm_mpjpe"]["refined"] == pytest.approx(scores["refined (offset)"],
                                                                 rel=1e-3)
    with pytest.raises(InvalidValueError, match="refine_modes"):
        run(tracks, jm, refine_modes=("newton",))
    assert info["refine_modes"] == ["offset", "gauss-newton"]     # "auto", clean tracks
    # "auto" on tracks counted as noisy: the offset step only
    import core.pipeline as pl
    monkeypatch.setattr(pl, "NOISY_RESIDUAL", -1.0)
    info_n, info_d = {}, {}
    run(tracks, jm, camera_model="weak_perspective", info=info_n, theta_choice="phase",
        refine=1, pass_choice="auto")
    run(tracks, jm, camera_model="weak_perspective", info=info_d, theta_choice="phase",
        refine=1)
    assert info_d["pass_choice"] == "reprojection"                # the default, noisy or not
    assert info_n["refine_modes"] == ["offset"]
    assert set(info_n["pass_reprojection_px"]) == {"candidates", "refined"}
    # ... and the whole-clip NRSfM score picks the pass: the 2D residuals differ by noise.
    # With made-up residuals favouring one pass, then the other, the NRSfM rule keeps its
    # choice and the reprojection rule follows the residuals.
    assert info["pass_choice"] == "reprojection" and info_n["pass_choice"] == "nrsfm"
    picks = {}
    for rule in ("auto", "reprojection"):
        for order in ((1.0, 9.0), (9.0, 1.0)):
            calls = iter(order)
            monkeypatch.setattr(pl, "_reprojection_px", lambda sim, tr, c=calls: next(c))
            inf = {}
            run(tracks, jm, camera_model="weak_perspective", info=inf, theta_choice="phase",
                refine=1, pass_choice=rule)
            sc = inf["pass_nrsfm_mpjpe"]
            picks[rule, order] = "refined" if inf["refined"] else "candidates"
            if rule == "auto":
                assert picks[rule, order] == min(sc, key=sc.get)
    assert picks["auto", (1.0, 9.0)] == picks["auto", (9.0, 1.0)]
    assert picks["reprojection", (1.0, 9.0)] == "candidates"
    assert picks["reprojection", (9.0, 1.0)] == "refined"
    monkeypatch.undo()
    with pytest.raises(InvalidValueError, match="pass_choice"):
        run(tracks, jm, pass_choice="closest")
    info0 = {}
    run(tracks, jm, camera_model="weak_perspective", info=info0, theta_choice="phase", refine=0)
    assert set(info0["pass_nrsfm_mpjpe"]) == {"candidates"} and not info0["refined"]
    # lockstep passes share integrator steps, so pass 0 alone differs within the tolerance
    assert info0["pass_nrsfm_mpjpe"]["candidates"] == pytest.approx(scores["candidates"],
                                                                    rel=1e-3)
    # no camera fits: the whole-clip NRSfM score decides
    monkeypatch.setattr(pl, "_reprojection_px", lambda sim, tr: float("nan"))
    info2 = {}
    run(tracks, jm, camera_model="weak_perspective", info=info2, theta_choice="phase", refine=1)
    s2 = info2["pass_nrsfm_mpjpe"]
    assert info2["refined"] == (min(s2, key=s2.get) != "candidates")
    assert info2["phase_nrsfm_mpjpe"][-1] == min(s2.values())


def test_reprojection_residual_is_zero_for_the_simulations_own_projection(own_runs):
    from core.pipeline import _reprojection_px
    tracks, res = own_runs[2][0], own_runs[2][1]
    sim = type("Sim", (), {"joint_positions": lambda self: res.positions})()
    assert _reprojection_px(sim, tracks) > 0.5             # the simulation is not the truth
    motion = type("M", (), {"positions": res.positions, "joints": list(res.joints),
                            "fps": tracks.fps})()
    own = _tracks(motion, seed=7)[0]
    assert _reprojection_px(sim, own) < 1e-6


def test_phase_choice_in_the_pipeline(synthetic, own_runs):
    jm, motions, _ = synthetic
    tracks, first, _, _, _ = own_runs[1]
    info = {}
    res = run(tracks, jm, camera_model="weak_perspective", info=info, theta_choice="phase")
    assert info["theta_source"].startswith("per phase: ")
    assert len(info["phase_choices"]) == jm.n_phases == len(info["phase_nrsfm_mpjpe"])
    assert np.isfinite(res.positions).all() and np.isfinite(res.torques).all()
    truth = motions[1].positions
    assert sequence_errors(res.positions, truth)["mpjpe"] <= \
        sequence_errors(first.positions, truth)["mpjpe"] + 0.01


def test_bad_arguments(synthetic, own_runs):
    jm = synthetic[0]
    tracks = own_runs[0][0]
    with pytest.raises(ShapeError):
        list(run_steps(np.zeros((10, 21, 2)), jm))
    with pytest.raises(InvalidValueError, match="body mass"):
        list(run_steps(tracks, jm, body_mass=0.0))
    with pytest.raises(InvalidValueError, match="body height"):
        list(run_steps(tracks, jm, body_height=7.0))
    with pytest.raises(ModelFileError, match="category"):
        list(run_steps(tracks, jm, category="walking"))
    with pytest.raises(ModelFileError, match="not found"):
        list(run_steps(tracks, "no_such_model_anywhere"))
    for bad in (-0.1, 1.5, float("nan"), "1"):
        with pytest.raises(InvalidValueError, match="lookahead"):
            list(run_steps(tracks, jm, lookahead=bad))


# ------------------------------------------------------------------ the bundled walking model
@pytest.fixture(scope="module")
def walking():
    return JointModel.load("walking", category="walking")


def test_pose2sim_balancing_warns_far_from_walking(walking, tmp_path):
    """Real OpenPose tracks of single-leg balancing (not walking): a complete Result, and a
    warning that the clip is far from the walking training set; the CLI writes its files."""
    from core.__main__ import main
    from core.io import read_tracks
    tracks = read_tracks(TRACKS)
    res = run(tracks, walking, body_height=1.75, body_mass=70.0)
    assert res.n_frames == 100 and np.isfinite(res.positions).all()
    assert res.knn_distance > walking.knn["warn_distance"]
    assert any("far from the walking training set" in w for w in res.warnings)
    assert res.camera is not None
    out = tmp_path / "cli"
    assert main(["run", str(TRACKS), "--model", "walking", "--height", "1.75", "--mass", "70",
                 "--camera", "weak_perspective", "--out", str(out), "--quiet"]) == 0
    stem = TRACKS.stem
    for suffix in (".csv", "_coordinates.mot", "_forces.sto", "_grf.mot", ".npz",
                   "_summary.json", "_run.json", "_torques.png", "_grf.png", "_camera.png",
                   "_bone_lengths.png"):
        assert (out / f"{stem}{suffix}").is_file(), suffix
    bad = tmp_path / "bad"
    assert main(["run", str(TRACKS), "--model", "walking", "--out", str(bad), "--quiet",
                 "--knn-rows", "some"]) == 1
    assert not bad.exists()


def test_heldout_cmu_walk(walking):
    """A CMU gait cycle held out of the model (PCA refitted, its sequences dropped),
    projected by a random weak-perspective camera: the physically simulated result is rigid
    and on the ground, and its 3D error is reported next to the NRSfM stage's."""
    from core.train import canonicalise, leave_out, load_clips
    clips = load_clips(sorted((ROOT / "sample_data" / "mocap" / "walking").glob("*.npz")))
    held = "06_01"
    assert any(s["clip"] == held for s in walking.sequences)
    jm = leave_out(walking, clips, [held])
    assert held not in jm.clips
    seq = next(s for s in walking.sequences if s["clip"] == held)
    motion = dict((c, m) for c, _, m, _ in clips)[held]
    a, b = seq["frames"]
    truth = canonicalise(motion.frames(a, b))
    tracks, cam_frame, cams = _tracks(truth, seed=5)
    res = run(tracks, jm, body_height=stature(np.median(_lengths(truth.positions), 0)),
              camera_model="weak_perspective")
    assert np.isfinite(res.positions).all()
    final = sequence_errors(res.positions, truth.positions)
    rough = sequence_errors(res.nrsfm_positions, truth.positions)
    print(f"held-out {held}: paper error final {final['paper']:.3f} m, NRSfM "
          f"{rough['paper']:.3f} m; MPJPE {final['mpjpe']:.3f} / {rough['mpjpe']:.3f} m")
    pairs = np.array(sk.bone_index_pairs(sk.JOINTS))
    L = np.linalg.norm(res.positions[:, pairs[:, 1]] - res.positions[:, pairs[:, 0]], axis=-1)
    assert L.std(axis=0).max() < 1e-9
    # the NRSfM stage is the paper's method before physics: well under half a metre MPJPE
    assert rough["mpjpe"] < 0.25
    # the final motion comes from other sequences' physics; bounded, not yet good (report)
    assert final["mpjpe"] < 1.0


def _lengths(pos):
    pairs = np.array(sk.bone_index_pairs(sk.JOINTS))
    return np.linalg.norm(pos[:, pairs[:, 1]] - pos[:, pairs[:, 0]], axis=-1)


def test_inference_needs_numpy_only(tmp_path):
    """The whole inference runs with scipy, scikit-learn and cvxpy unimportable."""
    script = textwrap.dedent(f"""
        import sys
        BLOCKED = ("scipy", "sklearn", "cvxpy", "ezc3d")
        class Blocker:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in BLOCKED:
                    raise ImportError(f"{{name}} is blocked (numpy-only inference)")
                return None
        sys.meta_path.insert(0, Blocker())
        sys.path.insert(0, {str(ROOT)!r})
        from core.io import read_tracks
        from core.pipeline import run
        tracks = read_tracks({str(TRACKS)!r}).frames(0, 30)
        res = run(tracks, "walking", camera_model="auto")
        assert res.n_frames == 30
        bad = [m for m in sys.modules if m.split(".")[0] in BLOCKED]
        assert not bad, bad
        print("OK", res.knn_distance)
    """)
    p = tmp_path / "numpy_only.py"
    p.write_text(script)
    proc = subprocess.run([sys.executable, str(p)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.startswith("OK")


def test_long_clip_is_time_warped(synthetic):
    """A clip twice as long as the training sequences (the same motion, slowed down) is
    simulated over the training duration and warped onto the clip, with a warning."""
    jm, motions, _ = synthetic
    slow = motions[1].resample(2 * motions[1].fps)          # 19 frames ...
    slow = replace(slow, fps=motions[1].fps)                # ... played at the same rate
    tracks, _, _ = _tracks(slow, seed=1)
    info = {}
    res = run(tracks, jm, camera_model="weak_perspective", info=info)
    assert info["timing"] == "warp" and res.n_frames == slow.n_frames
    assert any("time-warped" in w for w in res.warnings)
    assert np.isfinite(res.positions).all() and np.isfinite(res.foot_forces).all()
    # real time is still available on request
    res_rt = run(tracks, jm, camera_model="weak_perspective", timing="real", info=info)
    assert info["timing"] == "real" and res_rt.n_frames == slow.n_frames


def test_warp_simulation_scales_time():
    """Warping a uniform motion onto twice the frames halves its velocities exactly and keeps
    its start, end and phase switch at the same fraction of the clip."""
    from core.physics import BodyModel
    from core.physics.forces import SpringParams
    from core.physics.simulate import SimulationResult
    from core.pipeline import warp_simulation
    jm = S.build()[0]
    t = np.arange(11) / 10.0
    rate = np.linspace(-1, 1, sk.N_DOF)
    q = t[:, None] * rate
    qd = np.broadcast_to(rate, q.shape).copy()
    model = BodyModel.from_reference_pose(jm.reference_poses[0], 75.0)
    sim = SimulationResult(t=t, q=q, qd=qd, model=model,
                           springs=[SpringParams.zero(), SpringParams.zero()],
                           phase_times=np.array([0.4]), contact=None)
    w = warp_simulation(sim, 21, 10.0)
    # linear interpolation of a linear function: exact up to round-off
    np.testing.assert_allclose(w.q[[0, -1]], q[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(w.qd, np.broadcast_to(rate / 2.0, w.qd.shape), atol=1e-12)
    np.testing.assert_allclose(np.gradient(w.q, 0.1, axis=0), w.qd, atol=1e-9)
    np.testing.assert_allclose(w.phase_times, [0.8], atol=1e-12)
    assert w.joint_positions().shape == (21, 21, 3)


def test_stiffening_simulation_stops_at_the_step_floor(synthetic):
    """A Theta whose springs need steps below the inference floor (MIN_STEP) is a typed
    error naming the frame (not a minute-long crawl at 1e-9 s steps); in the per-phase choice
    such a candidate is dropped and the others go on."""
    from core.physics import BodyModel
    from core.pipeline import MIN_STEP, _greedy_phase_simulation, simulate_clip
    jm, motions, thetas = synthetic
    body = BodyModel.from_motion(motions[0], 75.0)
    edges = np.array([0, S.N_FRAMES // 2, S.N_FRAMES])
    kappa = thetas[1].kappa.copy()
    kappa[1] *= 1e10                    # phase 1's springs: a stability limit far below 1e-6 s
    stiff = replace(thetas[1], kappa=kappa)
    with pytest.raises(SolverError, match=f"phase 1: step size fell below {MIN_STEP:g}") as exc:
        list(simulate_clip(body, stiff, edges, S.FPS))
    assert exc.value.frame == edges[1]
    target = motions[1].positions - motions[1].positions.mean(axis=1, keepdims=True)
    gen = _greedy_phase_simulation(body, [thetas[0], stiff, thetas[2]], edges, S.FPS, target,
                                   S.N_FRAMES, rtol=1e-4, atol=1e-6, max_step=0.01)
    while True:
        try:
            next(gen)
        except StopIteration as stop:
            sim, chosen, _ = stop.value
            break
    assert chosen[1] != 1
    assert np.isfinite(sim.q).all()


def test_noisy_tracks_switch_the_knn_to_the_mean_pose(synthetic, own_runs):
    """knn_rows="auto": a reprojection residual above NOISY_RESIDUAL of the 2D body height
    restricts the k-NN to the first DCT row of D (with a warning); clean tracks keep every
    row; an explicit value forces it."""
    from core.pipeline import NOISY_RESIDUAL
    jm, motions, _ = synthetic
    m = motions[1]
    clean_info = own_runs[1][2]
    assert clean_info["knn_dct_rows"] is None
    assert clean_info["relative_residual"] < NOISY_RESIDUAL
    height_px = np.nanmedian(np.ptp(own_runs[1][0].xy[..., 1], axis=1))
    noisy = _tracks(m, seed=1, noise_px=0.2 * height_px, rng=np.random.default_rng(9))[0]
    info = {}
    res = run(noisy, jm, camera_model="weak_perspective", info=info, theta_choice="first")
    assert info["relative_residual"] > NOISY_RESIDUAL
    assert info["knn_dct_rows"] == 1
    assert any("mean pose only" in w for w in res.warnings)
    # the neighbours are those of the first-row features
    q = jm.with_knn_rows(1)
    from core.nrsfm.solver import reconstruct
    rec = reconstruct(noisy, jm.motion_model, n_bases=jm.n_bases)
    _, idx = q.regressor().kneighbors(q.features(rec.weights))
    assert info["neighbours"] == [int(i) for i in idx[0]]
    forced = {}
    run(noisy, jm, camera_model="weak_perspective", info=forced, theta_choice="first",
        knn_rows=None)
    assert forced["knn_dct_rows"] is None
    with pytest.raises(InvalidValueError, match="knn_rows"):
        run(noisy, jm, camera_model="weak_perspective", theta_choice="first", knn_rows="all")


def _greedy_to_the_end(body, thetas, edges, target, **kw):
    """core.pipeline._greedy_phase_passes on the synthetic clip's frames, run to its result."""
    from core import pipeline
    return _drain(pipeline._greedy_phase_passes(body, thetas, edges, S.FPS, target,
                                                S.N_FRAMES, rtol=1e-4, atol=1e-6,
                                                max_step=0.01, **kw))


def test_a_phase_where_every_candidate_diverges_backtracks_one_phase(synthetic, monkeypatch):
    """Three phases; the third 'diverges' for every candidate (all members marked dead) when it
    starts from the state the second phase's winner leaves.  The pass re-chooses the second
    phase with its next closest candidate and finishes from there, and says so; without the
    backtrack (BACKTRACK_TRIES = 0) the per-phase choice fails."""
    import core.physics.fit_sim as fs
    from core import pipeline
    from core.errors import SolverError
    from core.physics import BodyModel
    jm, motions, thetas = synthetic
    body = BodyModel.from_motion(motions[0], 75.0)
    three = [replace(th, kappa=np.vstack([th.kappa, th.kappa[-1:]]),
                     q_rest=np.vstack([th.q_rest, th.q_rest[-1:]]),
                     damping=np.vstack([th.damping, th.damping[-1:]])) for th in thetas[:3]]
    edges = np.array([0, S.N_FRAMES // 3, 2 * S.N_FRAMES // 3, S.N_FRAMES])
    target = motions[1].positions - motions[1].positions.mean(axis=1, keepdims=True)

    def greedy(**kw):
        return _greedy_to_the_end(body, three, edges, target, **kw)

    (sim, chosen, _), = greedy()
    bad = np.concatenate([sim.q[edges[2]], sim.qd[edges[2]]])     # phase 2's winner's end
    orig = fs.simulate_batch

    def diverging(model, y0, t, *a, **k):
        out = orig(model, y0, t, *a, **k)
        if np.isclose(t[0], edges[2] / S.FPS) and np.allclose(y0[0], bad):
            out.alive[:] = False
        return out
    monkeypatch.setattr(fs, "simulate_batch", diverging)
    back: dict = {}
    (sim2, chosen2, scores2), = greedy(backtracked=back)
    assert back == {0: [1]}
    assert chosen2[0] == chosen[0] and chosen2[1] != chosen[1]
    assert np.isfinite(sim2.q).all() and len(scores2) == 3
    assert not np.allclose(sim2.q[edges[2]], sim.q[edges[2]])
    monkeypatch.setattr(pipeline, "BACKTRACK_TRIES", 0)
    with pytest.raises(SolverError, match="every candidate diverged"):
        greedy()


def test_a_candidate_that_falls_through_the_floor_counts_as_diverged(synthetic, monkeypatch):
    """The per-phase choice drops a candidate whose joints sink more than JOINT_FLOOR_DEPTH
    below the floor.  The candidate that wins phase 0 is lowered by 1 m in every batch: the
    score (centred per frame) cannot see it, so only the floor check makes the choice move,
    and with the check off (an infinite depth) the choice is the unpatched one again."""
    from core import pipeline
    from core.physics import BodyModel
    from core.physics.simulate import SimulationResult
    jm, motions, thetas = synthetic
    body = BodyModel.from_motion(motions[0], 75.0)
    cands = list(thetas[:3])
    edges = np.array([0, S.N_FRAMES // 2, S.N_FRAMES])
    target = motions[1].positions - motions[1].positions.mean(axis=1, keepdims=True)

    def greedy():
        return _greedy_to_the_end(body, cands, edges, target)

    (sim, chosen, _), = greedy()
    c0 = chosen[0]
    assert sim.joint_positions()[..., 2].min() > -pipeline.JOINT_FLOOR_DEPTH
    orig = SimulationResult.joint_positions

    def sinking(self, *a, **k):
        pos = orig(self, *a, **k)
        if pos.ndim == 4:                                 # (n, B, 21, 3): a candidate batch
            pos = pos.copy()
            pos[:, c0::len(cands), :, 2] -= 1.0
        return pos
    monkeypatch.setattr(SimulationResult, "joint_positions", sinking)
    (_, chosen2, _), = greedy()
    assert c0 not in chosen2
    # every candidate sinks: the phase has none left, as if all had diverged
    from core.errors import SolverError

    def all_sinking(self, *a, **k):
        pos = orig(self, *a, **k)
        if pos.ndim == 4:
            pos = pos.copy()
            pos[..., 2] -= 1.0
        return pos
    monkeypatch.setattr(SimulationResult, "joint_positions", all_sinking)
    with pytest.raises(SolverError, match="every candidate diverged"):
        greedy()
    monkeypatch.setattr(SimulationResult, "joint_positions", sinking)
    monkeypatch.setattr(pipeline, "JOINT_FLOOR_DEPTH", np.inf)
    (_, chosen3, _), = greedy()
    assert chosen3 == chosen
    mask = pipeline._through_floor(np.array([[[[0, 0, -0.05]], [[0, 0, -0.2]]]]), 0.0)
    assert mask.tolist() == [False, False]                # depth inf: nothing counts
    monkeypatch.undo()
    mask = pipeline._through_floor(np.array([[[[0, 0, -0.05]], [[0, 0, -0.2]]]]), 0.0)
    assert mask.tolist() == [False, True]


def test_a_result_that_falls_through_the_floor_is_flagged(synthetic, own_runs, monkeypatch):
    """A chosen simulation whose joints sink below the floor (here: its positions lowered by
    0.5 m once it is chosen) gets a warning naming the frame and the joint."""
    from core.physics.simulate import SimulationResult
    jm, _, _ = synthetic
    tracks = own_runs[2][0]
    res = run(tracks, jm, camera_model="weak_perspective", theta_choice="first")
    assert not any("fell through the floor" in w for w in res.warnings)
    orig = SimulationResult.joint_positions

    def sunk(self, *a, **k):
        pos = orig(self, *a, **k)
        return pos - np.array([0.0, 0.0, 0.5]) if pos.ndim == 3 else pos
    monkeypatch.setattr(SimulationResult, "joint_positions", sunk)
    res = run(tracks, jm, camera_model="weak_perspective", theta_choice="first")
    msg = [w for w in res.warnings if "fell through the floor" in w]
    assert len(msg) == 1 and "at frame" in msg[0] and " m below it" in msg[0]


def test_after_a_backtrack_the_whole_theta_candidates_are_compared_too(synthetic, monkeypatch):
    """When a pass of the per-phase choice had to backtrack, run_steps also simulates the
    whole-Theta candidates and keeps the closest to the NRSfM of all of them, with a warning;
    without a backtrack it does not (the per-phase result stands alone)."""
    from core import pipeline
    monkeypatch.setattr(pipeline, "WHOLE_THETA_TOO", False)
    jm, motions, _ = synthetic
    tracks, _, _ = _tracks(motions[1], seed=1)
    orig = pipeline._greedy_phase_passes

    def reporting(*a, backtracked=None, **k):
        out = yield from orig(*a, backtracked=backtracked, **k)
        if backtracked is not None:
            backtracked[0] = [1]
        return out

    plain: dict = {}
    run(tracks, jm, camera_model="weak_perspective", info=plain, refine=0)
    assert "candidate_nrsfm_mpjpe" not in plain and plain["phase_backtracked"] == []
    monkeypatch.setattr(pipeline, "_greedy_phase_passes", reporting)
    info: dict = {}
    res = run(tracks, jm, camera_model="weak_perspective", info=info, refine=0)
    scores = info["candidate_nrsfm_mpjpe"]
    assert len(scores) >= 2 and sum(k.startswith("per phase") for k in scores) == 1
    assert info["theta_source"] == min(scores, key=scores.get)
    assert info["phase_backtracked"] == [1]
    assert any("were re-chosen" in w for w in res.warnings)


def test_the_whole_theta_candidates_compete_with_the_per_phase_choice(synthetic, monkeypatch):
    """WHOLE_THETA_TOO: the per-phase choice is compared with every whole-Theta candidate by
    the NRSfM score, without a warning; a per-phase result spoilt on purpose (every joint angle
    off by 0.4 rad) loses to a whole Theta, which run_steps then reports."""
    import dataclasses

    from core import pipeline
    jm, motions, _ = synthetic
    tracks, _, _ = _tracks(motions[1], seed=1)
    info: dict = {}
    res = run(tracks, jm, camera_model="weak_perspective", info=info, refine=0)
    scores = info["candidate_nrsfm_mpjpe"]
    assert len(scores) >= 2 and sum(k.startswith("per phase") for k in scores) == 1
    assert info["theta_source"] == min(scores, key=scores.get)
    assert not any("re-chosen" in w for w in res.warnings)
    orig = pipeline._greedy_phase_passes

    def spoilt(*a, **k):
        out = yield from orig(*a, **k)
        bad = []
        for o in out:
            q = o[0].q.copy()
            q[:, 6:] += 0.4
            bad.append((dataclasses.replace(o[0], q=q),) + tuple(o[1:]))
        return bad

    monkeypatch.setattr(pipeline, "_greedy_phase_passes", spoilt)
    info2: dict = {}
    run(tracks, jm, camera_model="weak_perspective", info=info2, refine=0)
    s2 = info2["candidate_nrsfm_mpjpe"]
    per_phase = next(v for k, v in s2.items() if k.startswith("per phase"))
    assert per_phase > min(s2.values())
    assert not info2["theta_source"].startswith("per phase")
    assert info2["pass_used"] == "whole Theta"
    monkeypatch.setattr(pipeline, "WHOLE_THETA_TOO", False)
    info3: dict = {}
    run(tracks, jm, camera_model="weak_perspective", info=info3, refine=0)
    assert "candidate_nrsfm_mpjpe" not in info3
    assert info3["theta_source"].startswith("per phase")     # the spoilt one stands alone


def test_a_known_focal_reaches_the_camera_and_a_bad_one_is_refused_up_front(synthetic):
    jm, motions, _ = synthetic
    tracks, _, _ = _tracks(motions[1], seed=1)
    res = run(tracks, jm, camera_model="perspective", camera_focal_px=1234.0, refine=0)
    assert res.camera.model == "perspective"
    np.testing.assert_allclose(res.camera.focal_px, 1234.0)
    for bad in (0.0, -5.0, float("nan")):
        with pytest.raises(InvalidValueError, match="focal length"):
            next(run_steps(tracks, jm, camera_focal_px=bad))


def test_a_diverged_regression_is_reported_only_when_a_whole_theta_replaces_it(synthetic,
                                                                              monkeypatch):
    """With the whole-Theta candidates on every clip, the regression's own whole-clip run can
    diverge while the per-phase result is kept: no warning then; when a neighbour's whole
    Theta is kept instead, the warning says so."""
    import dataclasses

    from core import pipeline
    jm, motions, _ = synthetic
    tracks, _, _ = _tracks(motions[1], seed=1)
    orig_clip = pipeline.simulate_clip
    orig_pp = pipeline._greedy_phase_passes

    def regression_diverges(body, theta, *a, **k):
        if getattr(regression_diverges, "first", True):
            regression_diverges.first = False
            raise SolverError("diverged on purpose", frame=3)
        return (yield from orig_clip(body, theta, *a, **k))

    def spoilt(*a, **k):
        out = yield from orig_pp(*a, **k)
        return [(dataclasses.replace(o[0], q=o[0].q + np.r_[np.zeros(6), np.full(23, 0.4)]),)
                + tuple(o[1:]) for o in out]

    for spoil in (False, True):
        regression_diverges.first = True
        monkeypatch.setattr(pipeline, "simulate_clip", regression_diverges)
        if spoil:
            monkeypatch.setattr(pipeline, "_greedy_phase_passes", spoilt)
        info: dict = {}
        res = run(tracks, jm, camera_model="weak_perspective", info=info, refine=0)
        assert not any(k.startswith("k-NN regression") for k in info["candidate_nrsfm_mpjpe"])
        warned = any("regressed Theta diverged" in w for w in res.warnings)
        per_phase = info["theta_source"].startswith("per phase")
        assert warned == (not per_phase)
        if spoil:
            assert warned and any(info["theta_source"] in w for w in res.warnings)


def test_the_kept_motion_is_integrated_again_at_the_output_tolerance(synthetic, monkeypatch):
    """SEARCH_TOLERANCES: the candidates are compared at the coarse search tolerance, and the
    motion kept is integrated again -- same first state, springs, phase times and contact --
    at ROSW_TOLERANCES; the Result holds that run.  A re-integration that fails keeps the
    search's motion with a warning; SEARCH_TOLERANCES = None and theta_choice="first" do not
    integrate twice."""
    from core import pipeline
    from core.physics.simulate import simulate
    jm, motions, _ = synthetic
    tracks, _, _ = _tracks(motions[1], seed=1)
    monkeypatch.setattr(pipeline, "SECOND_INTEGRATION", "whole")
    seen = []
    orig = pipeline._resimulate

    def spy(body, sim, tol, should_cancel=None):
        out = orig(body, sim, tol, should_cancel)
        seen.append((body, sim, tol, out))
        return out

    monkeypatch.setattr(pipeline, "_resimulate", spy)
    info: dict = {}
    res = run(tracks, jm, camera_model="weak_perspective", info=info, refine=0)
    assert len(seen) == 1
    body, raw, tol, out = seen[0]
    assert (tol["rtol"], tol["atol"]) == pipeline.ROSW_TOLERANCES
    assert raw.t.size == res.q.shape[0]          # no time warp on this clip
    # an independent integration of the kept springs at the output tolerance
    ref = simulate(body, raw.q[0], raw.qd[0], raw.t, list(raw.springs), raw.contact,
                   phase_times=raw.phase_times, rtol=pipeline.ROSW_TOLERANCES[0],
                   atol=pipeline.ROSW_TOLERANCES[1], max_step=jm.simulation["max_step"],
                   min_step=pipeline.MIN_STEP, integrator="rosw")
    np.testing.assert_allclose(res.q, ref.q, atol=1e-9)
    np.testing.assert_allclose(res.foot_forces, np.stack([ref.grf("l"), ref.grf("r")], 1),
                               atol=1e-6)
    # the search's own run (rtol 1e-2) is a different integration of the same motion
    change = np.abs(raw.q - res.q).max()
    assert 1e-7 < change < 0.2, change
    assert 0.0 < info["search_to_output_joint_change_m"] < 0.05

    def fails(body, sim, tol, should_cancel=None):
        seen.append(sim)
        raise SolverError("diverged on purpose", frame=7)

    seen.clear()
    monkeypatch.setattr(pipeline, "_resimulate", fails)
    res2 = run(tracks, jm, camera_model="weak_perspective", refine=0)
    np.testing.assert_allclose(res2.q, seen[0].q)
    assert any("diverged at frame 7 when integrated again" in w for w in res2.warnings)

    seen.clear()
    monkeypatch.setattr(pipeline, "_resimulate", spy)
    run(tracks, jm, camera_model="weak_perspective", refine=0, theta_choice="first")
    monkeypatch.setattr(pipeline, "SEARCH_TOLERANCES", None)
    info3: dict = {}
    run(tracks, jm, camera_model="weak_perspective", refine=0, info=info3)
    assert not seen and "search_to_output_joint_change_m" not in info3


def test_gauss_newton_differences_are_integrated_at_the_jacobian_tolerance(synthetic,
                                                                           monkeypatch):
    """JACOBIAN_TOLERANCES (an option, None by default): after a coarse search the
    Gauss-Newton refinement's difference batch (base point, one difference per rest angle, the
    offset trials) is integrated at those tolerances, every other batch at SEARCH_TOLERANCES or
    the output's; None: none."""
    from core import pipeline
    from core.physics import fit_sim
    jm, motions, _ = synthetic
    tracks, _, _ = _tracks(motions[1], seed=1)
    orig = fit_sim.simulate_batch
    seen = []

    def spy(model, y0, t_eval, springs, contact, **kw):
        seen.append((len(y0), kw["rtol"], kw["atol"]))
        return orig(model, y0, t_eval, springs, contact, **kw)

    monkeypatch.setattr(fit_sim, "simulate_batch", spy)
    monkeypatch.setattr(pipeline, "JACOBIAN_TOLERANCES", (3e-2, 3e-4))   # the option
    n_fd = 1 + 23 + len(pipeline.REFINE_STEPS)            # base + 23 rest angles + offsets
    jt = tuple(pipeline.JACOBIAN_TOLERANCES)
    others = {tuple(pipeline.SEARCH_TOLERANCES), tuple(pipeline.ROSW_TOLERANCES)}
    assert jt not in others
    run(tracks, jm, camera_model="weak_perspective", refine=1, refine_modes=("gauss-newton",))
    at_jt = [b for b, rt, at in seen if (rt, at) == jt]
    assert at_jt and set(at_jt) == {n_fd}
    assert all((rt, at) in others for b, rt, at in seen if (rt, at) != jt)
    seen.clear()
    monkeypatch.setattr(pipeline, "JACOBIAN_TOLERANCES", None)
    run(tracks, jm, camera_model="weak_perspective", refine=1, refine_modes=("gauss-newton",))
    assert seen and all((rt, at) in others for b, rt, at in seen)
    assert any(b == n_fd for b, _, _ in seen)             # the batch is there, at the search's


def test_whole_theta_candidates_are_searched_at_the_output_tolerance(synthetic, monkeypatch):
    """WHOLE_THETA_FINE: the whole-Theta candidates are integrated at ROSW_TOLERANCES in the
    search itself, so a whole Theta that wins is the output as it was compared (no second
    integration); the per-phase choice still searches at SEARCH_TOLERANCES.  False: the
    candidates at SEARCH_TOLERANCES and the winner integrated again."""
    import dataclasses

    from core import pipeline
    jm, motions, _ = synthetic
    tracks, _, _ = _tracks(motions[1], seed=1)
    orig_clip, orig_greedy, orig_re = (pipeline.simulate_clip, pipeline._greedy_phase_passes,
                                       pipeline._resimulate)
    clips, again = [], []

    def clip(*a, **k):
        out = yield from orig_clip(*a, **k)
        clips.append((k["rtol"], k["atol"], out))
        return out

    def spoilt(*a, **k):                    # the per-phase result loses to a whole Theta
        out = yield from orig_greedy(*a, **k)
        return [(dataclasses.replace(o[0], q=o[0].q + np.r_[np.zeros(6), np.full(23, 0.4)]),)
                + tuple(o[1:]) for o in out]

    def re(*a, **k):
        again.append(a)
        return orig_re(*a, **k)

    monkeypatch.setattr(pipeline, "simulate_clip", clip)
    monkeypatch.setattr(pipeline, "_greedy_phase_passes", spoilt)
    monkeypatch.setattr(pipeline, "_resimulate", re)
    monkeypatch.setattr(pipeline, "WHOLE_THETA_FINE", True)
    info: dict = {}
    res = run(tracks, jm, camera_model="weak_perspective", info=info, refine=0)
    assert info["pass_used"] == "whole Theta" and clips and not again
    assert {(rt, at) for rt, at, _ in clips} == {tuple(pipeline.ROSW_TOLERANCES)}
    won = [s for _, _, s in clips if np.allclose(s.q, res.q, atol=0)]
    assert won                                           # the output is a searched run itself
    clips.clear()
    monkeypatch.setattr(pipeline, "WHOLE_THETA_FINE", False)
    info2: dict = {}
    res2 = run(tracks, jm, camera_model="weak_perspective", info=info2, refine=0)
    assert info2["pass_used"] == "whole Theta" and len(again) == 1
    assert {(rt, at) for rt, at, _ in clips} == {tuple(pipeline.SEARCH_TOLERANCES)}
    assert not any(np.allclose(s.q, res2.q, atol=1e-9) for _, _, s in clips)


def test_per_phase_second_integration_keeps_the_output_on_the_searched_path(synthetic,
                                                                           monkeypatch):
    """SECOND_INTEGRATION = "per phase": every phase the per-phase choice keeps is integrated
    again at ROSW_TOLERANCES from the run's own state, so the per-phase result is one
    continuous integration of its springs at the output tolerance (an independent simulate
    reproduces it) and is not integrated a second time over the whole clip."""
    import dataclasses

    from core import pipeline
    from core.physics.simulate import simulate
    jm, motions, _ = synthetic
    tracks, _, _ = _tracks(motions[1], seed=1)
    assert pipeline.SECOND_INTEGRATION == "per phase"
    got = []
    orig_pp = pipeline._greedy_phase_passes

    def spy(body, *a, **k):
        assert k["fine_tol"] == pipeline.ROSW_TOLERANCES
        out = yield from orig_pp(body, *a, **k)
        got.append((body, out))
        return out

    monkeypatch.setattr(pipeline, "_greedy_phase_passes", spy)
    whole = []
    orig_rs = pipeline._resimulate

    def rs(body, sim, tol, should_cancel=None):
        whole.append(sim)
        out = orig_rs(body, sim, tol, should_cancel)
        # a whole-Theta winner would be kept: make the per-phase result win
        return dataclasses.replace(out, q=out.q + np.r_[np.zeros(6), np.full(23, 0.4)])

    monkeypatch.setattr(pipeline, "_resimulate", rs)
    info: dict = {}
    res = run(tracks, jm, camera_model="weak_perspective", info=info, refine=0)
    assert info["theta_source"].startswith("per phase")
    body, out = got[0]
    sim = out[0][0]
    np.testing.assert_allclose(res.q, sim.q)            # no second whole-clip integration
    assert not any(w is sim for w in whole)
    ref = simulate(body, sim.q[0], sim.qd[0], sim.t, list(sim.springs), sim.contact,
                   phase_times=sim.phase_times, rtol=pipeline.ROSW_TOLERANCES[0],
                   atol=pipeline.ROSW_TOLERANCES[1], max_step=jm.simulation["max_step"],
                   min_step=pipeline.MIN_STEP, integrator="rosw")
    np.testing.assert_allclose(sim.q, ref.q, atol=1e-6)
    # the search's own tolerance alone would not reproduce the fine run
    monkeypatch.setattr(pipeline, "SECOND_INTEGRATION", "whole")
    coarse = []

    def keep(body, *a, **k):
        assert k["fine_tol"] is None
        out = yield from orig_pp(body, *a, **k)
        coarse.append(out[0][0])
        return out

    monkeypatch.setattr(pipeline, "_greedy_phase_passes", keep)
    run(tracks, jm, camera_model="weak_perspective", refine=0)
    assert np.abs(coarse[0].q - ref.q).max() > 1e-5


def test_the_lookahead_judges_a_phase_by_where_its_candidate_leads(synthetic, monkeypatch):
    """With a lookahead (core.pipeline.LOOKAHEAD) a phase's candidates are simulated on into
    the next phase with their own springs of that phase and judged there too.  Candidate A
    matches phase 0 exactly but its next springs lead away; B is slightly off in phase 0 and
    leads on along the target: without the lookahead A wins phase 0, with it B does.  The
    kept state is the one at the phase's end (not at the lookahead's): the stitched motion is
    one continuous trajectory."""
    from core import pipeline
    from core.physics import simulate
    body, edges, th, target = _own_motion(synthetic, body_of=0)
    away = th.q_rest.copy()
    away[1] += 0.8 * np.sign(th.q_rest[1] + 0.1)          # A: its phase-1 springs lead away
    near = th.q_rest.copy()
    near[0] += 0.02                                          # B: a little off in phase 0
    cands = [replace(th, q_rest=away), replace(th, q_rest=near)]

    def greedy():
        return _drain(pipeline._greedy_phase_simulation(body, cands, edges, S.FPS, target,
                                                        S.N_FRAMES, rtol=1e-6, atol=1e-8,
                                                        max_step=0.01))
    monkeypatch.setattr(pipeline, "LOOKAHEAD", 0.0)
    _, chosen_off, _ = greedy()
    monkeypatch.setattr(pipeline, "LOOKAHEAD", 1.0)
    sim, chosen_on, _ = greedy()
    assert chosen_off == [0, 1]
    assert chosen_on == [1, 1]
    again = simulate(body, sim.q[0], sim.qd[0], sim.t, sim.springs, sim.contact,
                     phase_times=sim.phase_times, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(again.q, sim.q, atol=1e-3)


def test_the_lookahead_argument_reaches_the_per_phase_choice(synthetic, own_runs, monkeypatch):
    """run(lookahead=x) is the per-phase choice's lookahead (default: core.pipeline.LOOKAHEAD)."""
    from core import pipeline
    seen = []
    original = pipeline._greedy_phase_passes

    def spy(*a, **k):
        seen.append(k.get("lookahead"))
        return original(*a, **k)
    monkeypatch.setattr(pipeline, "_greedy_phase_passes", spy)
    jm, tracks = synthetic[0], own_runs[1][0]
    run(tracks, jm, camera_model="weak_perspective", refine=0, lookahead=0.25)
    monkeypatch.setattr(pipeline, "LOOKAHEAD", 0.5)
    run(tracks, jm, camera_model="weak_perspective", refine=0)
    assert seen == [0.25, 0.5]
