"""The full-pipeline evaluation harness (core.evaluation_pipeline) on hand-made cases and on the
tiny synthetic joint model of jm_synthetic (so that it runs in CI and cannot rot)."""
from __future__ import annotations

import json

import numpy as np
import pytest

import jm_synthetic as S
from core import skeleton as sk
from core.evaluation_pipeline import (PipelineEvalSettings, _jsonable, cycle_curves,
                                      final_errors, main, rigid_transform,
                                      run_pipeline_evaluation, targets_block)
from core.types import Motion3D


def _rot_z(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])


@pytest.fixture(scope="module")
def walk():
    """Twelve frames of real walking joints (world frame, with translation)."""
    m = Motion3D.load_npz(S.ROOT / "sample_data" / "mocap" / "walking" / "07_01.npz")
    return m.positions[20:32, [m.joints.index(j) for j in sk.JOINTS]]


# ---------------------------------------------------------------------------- hand-made cases
def test_final_errors_ignore_a_rigid_move_and_per_frame_translation(walk):
    R = _rot_z(40.0)
    moved = walk @ R.T + np.array([3.0, -2.0, 0.1])
    e = final_errors(moved, walk)
    # a rigid move of the whole sequence is what the one alignment removes: zero to rounding
    for k in ("paper", "mpjpe", "pa_mpjpe", "with_translation_mpjpe", "root_translation_m"):
        assert e[k] == pytest.approx(0.0, abs=1e-9), k
    # a different translation per frame: the centred metrics stay zero, the trajectory one not
    drift = np.zeros((len(walk), 1, 3))
    drift[:, 0, 0] = np.linspace(0.0, 0.5, len(walk))
    e = final_errors(walk + drift, walk)
    assert e["paper"] == pytest.approx(0.0, abs=1e-9)
    assert e["mpjpe"] == pytest.approx(0.0, abs=1e-9)
    assert e["with_translation_mpjpe"] > 0.05


def test_final_errors_of_a_scaled_pose_are_known(walk):
    # 10 % larger about each frame's centroid: the best rotation stays the identity, so the
    # paper metric is 0.1 * mean_f ||S_f - mean||_F and the MPJPE 0.1 * the mean joint radius
    c = walk - walk.mean(axis=1, keepdims=True)
    pred = walk + 0.1 * c
    e = final_errors(pred, walk)
    paper = 0.1 * np.mean(np.linalg.norm(c.reshape(len(c), -1), axis=1))
    mp = 0.1 * np.mean(np.linalg.norm(c, axis=2))
    np.testing.assert_allclose(e["paper"], paper, rtol=1e-9)   # closed form, rounding only
    np.testing.assert_allclose(e["mpjpe"], mp, rtol=1e-9)
    assert e["pa_mpjpe"] == pytest.approx(0.0, abs=1e-9)        # Procrustes removes the scale


def test_rigid_transform_recovers_a_known_motion(walk):
    R = _rot_z(-75.0) @ np.array([[1, 0, 0], [0, np.cos(0.2), -np.sin(0.2)],
                                  [0, np.sin(0.2), np.cos(0.2)]])
    t = np.array([0.5, 4.0, -1.0])
    Rh, th = rigid_transform(walk, walk @ R.T + t)
    np.testing.assert_allclose(Rh, R, atol=1e-9)
    np.testing.assert_allclose(th, t, atol=1e-9)


def test_cycle_curves_mean_and_std():
    a = np.ones(30)
    b = 3.0 * np.ones(57)                      # another length: resampled onto the same grid
    c = cycle_curves([a, b, np.array([np.nan, 1.0])])   # a non-finite curve is skipped
    assert c["n"] == 2 and len(c["mean"]) == len(c["percent"]) == 101
    np.testing.assert_allclose(c["mean"], 2.0)
    np.testing.assert_allclose(c["std"], 1.0)
    s = cycle_curves([np.sin(np.linspace(0, 2 * np.pi, 40)), np.sin(np.linspace(0, 2 * np.pi,
                                                                              90))])
    np.testing.assert_allclose(s["mean"], np.sin(np.linspace(0, 2 * np.pi, 101)), atol=0.01)


def test_targets_block_on_a_hand_made_result():
    st = lambda v: {"mean": v, "max": v}  # noqa: E731
    res = {
        "category": "walking", "physics_category": "walking",
        "static": {"final": {"paper": st(0.149)}, "bone_std": {"final_max_m": st(2e-3)},
                   "feet": {"heel_penetration_max_m": st(0.004)}},
        "moving": {"camera": {"position_m": st(0.31), "angle_deg": st(4.0), "n_paths": 50}},
        "robustness": {"final": {"noise_stable_up_to": 0.3, "occlusion_stable_up_to": 0.2}},
        "subject01": {"agreement": {"knee_l": {"r": st(0.8)}, "knee_r": {"r": st(0.65)},
                                    "vgrf_l": {"rmse": st(10.0)}, "vgrf_r": {"rmse": st(12.0)}}},
        "timing": {"frames": 100, "cpu_s": {"total": 1.5}, "knn_plus_simulation_cpu_s": 0.7},
    }
    t = targets_block(res)
    expect = {"final_3d_error_paper_m": True, "bone_length_std_after_physics_m": False,
              "heel_penetration_m": True, "camera_position_m": False, "camera_angle_deg": True,
              "noise_stable_20pct": True, "occlusion_stable_40pct": False,
              "subject01_knee_moment_r": False, "subject01_vgrf_rmse_percent_bw": True,
              "inference_100_frames_s": True, "knn_plus_simulation_s": False}
    assert {k: v["met"] for k, v in t.items()} == expect
    assert t["subject01_knee_moment_r"]["value"] == pytest.approx(0.65)   # the worse knee
    assert t["subject01_vgrf_rmse_percent_bw"]["value"] == pytest.approx(12.0)
    # lifting has its own 3D target and no subject01 rows; unmeasured targets are not met
    t = targets_block({"category": "lifting", "physics_category": "lifting",
                       "static": {"final": {"paper": st(0.17)}}})
    assert t["final_3d_error_paper_m"]["met"] and "subject01_knee_moment_r" not in t
    assert t["camera_position_m"]["met"] is False and t["camera_position_m"]["value"] is None


# ---------------------------------------------------------------------------- a tiny run
@pytest.fixture(scope="module")
def tiny():
    jm, motions, _ = S.build()
    clips = [(f"posture{i}", "<synthetic>", m, {}) for i, m in enumerate(motions)]
    st = PipelineEvalSettings(
        include_synthetic=True, max_sequences=2, noise_levels=(0.0, 0.2),
        occlusion_levels=(0.0, 0.4), camera_paths=3, camera_model="weak_perspective",
        effort_groups={"bent_back": ["posture1"], "bent_knees": ["posture3"]},
        effort_cameras=1, effort_mocap_fit=False, timing_frames=10, timing_repeats=1)
    return jm, clips, run_pipeline_evaluation(jm, clips, st)


def test_worker_processes_give_the_same_numbers(tiny):
    """--jobs 2 runs the same runs in forked workers: every figure but the times is equal."""
    from dataclasses import replace
    jm, clips, r1 = tiny
    st = replace(PipelineEvalSettings(**{k: (tuple(v) if isinstance(v, list) else v)
                                         for k, v in r1["settings"].items()}), jobs=2)
    assert st.jobs == 2 and st.max_sequences == 2
    seen = []
    r2 = run_pipeline_evaluation(jm, clips, st, progress=lambda f, msg: seen.append(msg))

    def strip(d):
        if isinstance(d, dict):
            return {k: strip(v) for k, v in d.items()
                    if not k.startswith("seconds") and k not in ("timing", "wall_seconds",
                                                                 "machine", "settings",
                                                                 "_examples", "targets")}
        if isinstance(d, list):
            return [strip(v) for v in d]
        return d
    assert strip(r2) == strip(r1)
    # progress still comes run by run, in the plan's order, up to 100 %
    assert seen[0] == "posture0 frames 0-9: static camera, seed 0" and len(seen) > 10
    assert r2["static"]["n_runs"] == 2 and r2["effort"]["lifts"][0]["mocap"]["id"]["e_lv"] > 0


def test_tiny_run_structure(tiny):
    jm, clips, r = tiny
    assert r["category"] == "synthetic" and r["test_sequences"] == [
        "posture0 frames 0-9", "posture1 frames 0-9"]
    s = r["static"]
    assert s["n_runs"] == 2 and s["n_failed"] == 0
    for stage in ("final", "nrsfm"):
        for k in ("paper", "mpjpe", "pa_mpjpe"):
            v = s[stage][k]
            assert v["n"] == 2 and 0.0 <= v["mean"] < 1.0, (stage, k, v)
    # the simulated body is rigid; the NRSfM one is not
    assert s["bone_std"]["final_max_m"]["max"] < 1e-9
    assert s["bone_std"]["nrsfm_mean_m"]["mean"] > s["bone_std"]["final_mean_m"]["mean"]
    # 3 moving paths over 2 sequences (1 + 2), each with a camera error
    assert r["moving"]["n_runs"] == 3 and r["moving"]["camera"]["n_paths"] == 3
    assert set(r["moving"]["camera"]) >= {"position_m", "angle_deg", "models"}
    for kind in ("noise", "occlusion"):
        for stage in ("final", "nrsfm"):
            assert [row["level"] for row in r[kind][stage]] == [0.0, 0.2 if kind == "noise"
                                                                else 0.4]
    assert set(r["robustness"]["final"]) >= {"noise_stable_up_to", "occlusion_stable_up_to"}
    assert len(r["per_sequence"]) == 2
    # lifting-physics model: the E_lv block, no gait curves and no subject01
    assert "gait_curves" not in r and "subject01" not in r
    e = r["effort"]
    assert [l["clip"] for l in e["lifts"]] == ["posture1", "posture3"]
    assert e["lifts"][0]["mocap"]["id"]["e_lv"] > 0
    assert e["group_means"]["monocular"]["ratio"] > 0
    assert r["timing"]["frames"] == 10 and r["timing"]["cpu_s"]["total"] > 0
    assert {"final_3d_error_paper_m", "camera_position_m"} & set(r["targets"]) == {
        "camera_position_m"}    # no 3D target for a category without one
    assert all(isinstance(v["met"], bool) for v in r["targets"].values())
    # JSON-ready once the plot arrays are dropped (NaN became None)
    r2 = {k: v for k, v in r.items() if k != "_examples"}
    json.dumps(r2, allow_nan=False)


def test_tiny_run_matches_a_direct_computation(tiny):
    """The NRSfM-stage numbers of a static run equal core.metrics on the same reconstruction."""
    from core.metrics import sequence_errors
    from core.nrsfm.solver import reconstruct
    from core.nrsfm.synthetic import project
    from core.evaluation_pipeline import IMAGE_SIZE, _camera, _test_sequences
    from core.train import leave_out
    jm, clips, r = tiny
    seq = _test_sequences(jm, clips, True)[0]
    fold = leave_out(jm, clips, [seq.clip])
    path = _camera(seq.positions.mean(axis=1), np.random.default_rng([0, seq.index, 0]), False)
    tracks, truth_cam = project(seq.positions, sk.JOINTS, path, fps=seq.fps,
                                image_size=IMAGE_SIZE)
    rec = reconstruct(tracks, fold.motion_model, n_bases=fold.n_bases)
    scale = r["per_sequence"][0]["static"][0]
    e = sequence_errors(rec.poses, truth_cam)
    assert scale["nrsfm"]["unscaled_paper"] == pytest.approx(e["paper"], rel=1e-9)


def test_cli_writes_json_and_plots(tmp_path):
    jm, motions, _ = S.build()
    data = tmp_path / "clips"
    data.mkdir()
    for i, m in enumerate(motions):
        m.save_npz(data / f"posture{i}.npz")
    jm.save(tmp_path / "model")
    rc = main(["--category", "synthetic", "--model", str(tmp_path / "model"), "--data",
               str(data), "--out", str(tmp_path / "eval"), "--quick", "--include-synthetic",
               "--max-sequences", "1"])
    assert rc == 0
    out = json.loads((tmp_path / "eval" / "pipeline_synthetic.json").read_text())
    assert out["static"]["n_runs"] == 1 and "targets" in out and "_examples" not in out
    for p in out["plots"]:
        assert (tmp_path / "eval" / p.split("/")[-1]).is_file()


def test_bad_settings(tiny):
    jm, clips, _ = tiny
    from core.errors import InvalidValueError
    with pytest.raises(InvalidValueError, match="body_height"):
        run_pipeline_evaluation(jm, clips, PipelineEvalSettings(body_height="tall"))
    assert _jsonable({"a": np.float64("nan"), "b": (np.int64(2),)}) == {"a": None, "b": [2]}
