"""Training of joint models (core.train and ``python -m core train``)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import jm_synthetic as S
from core import skeleton as sk
from core.__main__ import main
from core.errors import InvalidValueError
from core.jointmodel import JointModel
from core.train import (TrainSettings, canonicalise, leave_out, load_clips,
                        sequence_phase_edges, sequence_weights, simulate_theta,
                        train_joint_model, training_sequences)
from core.types import Motion3D

ROOT = Path(__file__).resolve().parents[2]
MOCAP = ROOT / "sample_data" / "mocap"


@pytest.fixture(scope="module")
def synthetic():
    return S.build()


@pytest.fixture(scope="module")
def synthetic_files(synthetic, tmp_path_factory):
    """The physically simulated sequences as Motion3D files (the 'mocap' of a tiny subset)."""
    folder = tmp_path_factory.mktemp("synthetic_mocap")
    paths = []
    for i, m in enumerate(synthetic[1][:2]):
        p = folder / f"posture{i}.npz"
        m.save_npz(p)
        paths.append(p)
    return paths


@pytest.fixture(scope="module")
def trained(synthetic_files, tmp_path_factory):
    """The CLI trains a model on the two synthetic clips (whole clips, quick SQP)."""
    out = tmp_path_factory.mktemp("trained") / "model"
    cache = out.parent / "cache"
    argv = ["train", "--category", "synthetic", "--physics", "lifting", "--segment", "none",
            "--quick", "--cutoff-hz", "none", "--k", "4", "--b", "6",
            "--clips", *map(str, synthetic_files), "--out", str(out), "--cache", str(cache)]
    assert main(argv) == 0
    return JointModel.load(out), out, cache, argv


def test_walking_sequences_are_canonical_gait_cycles():
    clips = load_clips([MOCAP / "walking" / f"{c}.npz" for c in ("02_02", "07_01", "08_07")])
    seqs, skipped = training_sequences(clips, TrainSettings(category="walking"))
    assert [(s.clip, s.start, s.stop) for s in seqs][:1] == [("02_02", 4, 66)]
    assert sorted({s.clip for s in seqs}) == ["02_02", "07_01"]
    assert [k["clip"] for k in skipped] == ["08_07"]            # exaggerated stride: no cycle
    from core.segmentation import gait_cycles
    assert [(s.start, s.stop) for s in seqs if s.clip == "02_02"] == gait_cycles(clips[0][2])
    for s in seqs:
        pos = s.motion.positions
        lat = pos[:, sk.JOINT_INDEX["r_hip"]] - pos[:, sk.JOINT_INDEX["l_hip"]]
        heading = np.arctan2(lat[:, 1], lat[:, 0])
        # the mean heading is zero by construction; sway stays below ~15 deg
        assert abs(np.mean(np.arctan2(np.sin(heading).mean(), np.cos(heading).mean()))) < 1e-9
        np.testing.assert_allclose(pos[0, sk.JOINT_INDEX["pelvis"], :2], 0.0, atol=1e-12)
        # walks forward (+y) in the canonical frame
        assert pos[-1, 0, 1] - pos[0, 0, 1] > 0.8
        edges, how = sequence_phase_edges(s, TrainSettings(category="walking").layout,
                                          "walking")
        assert len(edges) == 5 and how == "gait-events" and edges[-1] == s.n_frames
        assert s.info["source"].startswith("mocap.cs.cmu.edu")


def test_lifting_sequences_one_lift_each():
    clips = load_clips(sorted((MOCAP / "lifting").glob("*.npz")))
    st = TrainSettings(category="lifting")
    seqs, skipped = training_sequences(clips, st)
    assert not skipped
    assert {s.clip for s in seqs} == {"02_06", "115_02", "115_06", "115_09", "115_10"}
    # the four 115 clips hold one lift each; 02_06 (18.6 s) several
    counts = {c: sum(s.clip == c for s in seqs) for c in {s.clip for s in seqs}}
    assert all(counts[c] == 1 for c in ("115_02", "115_06", "115_09", "115_10"))
    assert counts["02_06"] >= 2
    for s in seqs:
        edges, how = sequence_phase_edges(s, st.layout, "lifting")
        assert how == "lift bottom" and len(edges) == 3
        # the boundary is the lowest wrist height of the lift
        h = s.motion.positions[:, [sk.JOINT_INDEX["l_wrist"], sk.JOINT_INDEX["r_wrist"]], 2]
        assert abs(int(np.argmin(h.mean(axis=1))) - edges[1]) <= 3
    tech = {s.clip: s.info.get("technique") for s in seqs}
    assert tech["115_02"] == "bent_back" and tech["115_06"] == "bent_knees"


def test_sequence_shorter_than_its_phases(synthetic):
    m = synthetic[1][0].frames(0, 4)
    clips = [("short", "<memory>", m, {})]
    st = TrainSettings(category="lifting", segment="none")
    seqs, _ = training_sequences(clips, st)
    with pytest.raises(InvalidValueError, match="4 frames.*need at least 5") as exc:
        sequence_phase_edges(seqs[0], st.layout, "lifting")
    assert exc.value.frame == 0


def test_settings_checks():
    with pytest.raises(InvalidValueError, match="physics_category"):
        TrainSettings(category="jumping")
    st = TrainSettings(category="jumping", physics_category="walking", quick=True)
    assert st.phase_iterations == 0 and st.polish_iterations == 0 and st.n_starts == 1
    assert st.fit_kwargs()["phase_iterations"] == 0
    with pytest.raises(InvalidValueError, match="no training sequence"):
        train_joint_model([("x", "<memory>", Motion3D(np.zeros((5, 3, 3)), 30.0,
                                                      ("pelvis", "l_hip", "r_hip")), {})],
                          TrainSettings(category="walking"))


def test_training_reproduces_its_own_sequences(trained, synthetic):
    """Tiny subset: every trained Theta_k, simulated, reproduces its own sequence, and every
    D_k is Eq. 11 of it."""
    jm, _, _, _ = trained
    motions = synthetic[1][:2]
    assert jm.n_sequences == 2 and not jm.synthetic.any()
    assert [s["clip"] for s in jm.sequences] == ["posture0", "posture1"]
    st = TrainSettings(category="synthetic", physics_category="lifting")
    for i, m in enumerate(motions):
        canon = canonicalise(m)
        # Eq. 11 with the model's own base poses: identical arithmetic, 1e-12
        np.testing.assert_allclose(jm.weights[i], sequence_weights(jm.motion_model, canon),
                                   rtol=1e-12, atol=1e-12)
        F = m.n_frames
        edges = np.round(jm.phase_edges[i] * F).astype(int)
        sim = simulate_theta(jm.theta[i], jm.reference_poses[i], edges, m.fps, F, "lifting", st)
        floor = jm.sequences[i]["fit"]["floor_height_m"]
        err = np.linalg.norm(sim.joint_positions() + [0, 0, floor] - canon.positions, axis=-1)
        # the clips were made by the model itself: the fit's inverse-dynamics initialisation
        # (--quick) retraces them within about 5 mm; 1.5 cm leaves room for the contact
        # forces, which the initialisation estimates by least squares, not by Eq. 8
        assert err.mean() < 0.015, (i, err.mean())
        assert jm.sequences[i]["fit"]["mean_joint_error_m"] < 0.015


def test_training_is_deterministic_and_cached(trained, synthetic_files):
    jm, out, cache, argv = trained
    assert len(list(Path(cache).glob("*.json"))) == 2
    # the same settings without the cache, on the first clip only: the same Theta exactly
    st = TrainSettings(category="synthetic", physics_category="lifting", segment="none",
                       quick=True, cutoff_hz=None, n_components=4, n_bases=6)
    alone = train_joint_model(synthetic_files[:1], st)
    np.testing.assert_array_equal(alone.theta[0], jm.theta[0])
    assert main(argv) == 0                                      # everything from the cache
    jm3 = JointModel.load(out)
    assert all(s["fit"].get("cached") for s in jm3.sequences)
    np.testing.assert_array_equal(jm3.theta, jm.theta)
    np.testing.assert_array_equal(jm3.weights, jm.weights)
    meta = json.loads((out / "jointmodel.json").read_text())
    tr = meta["training"]
    assert tr["settings"]["quick"] is True and tr["total_time_s"] > 0
    assert tr["fit_time_per_sequence_s"]["n"] == 2
    assert [c["clip"] for c in tr["clips"]] == ["posture0", "posture1"]


def test_cache_only_assembles_what_is_cached(trained, synthetic_files, tmp_path):
    jm, out, cache, argv = trained
    # a cache holding only the first clip's fit: the second sequence is left out, not fitted
    part = tmp_path / "part"
    part.mkdir()
    first = sorted(Path(cache).glob("posture0_*.json"))
    assert len(first) == 1
    (part / first[0].name).write_text(first[0].read_text())
    out2 = tmp_path / "model2"
    argv2 = [a for a in argv]
    argv2[argv2.index("--cache") + 1] = str(part)
    argv2[argv2.index("--out") + 1] = str(out2)
    assert main(argv2 + ["--cache-only"]) == 0
    jm2 = JointModel.load(out2)
    assert [s["clip"] for s in jm2.sequences] == ["posture0"]
    np.testing.assert_array_equal(jm2.theta[0], jm.theta[0])
    tr = json.loads((out2 / "jointmodel.json").read_text())["training"]
    assert tr["cache_only"] is True
    assert [e["clip"] for e in tr["excluded"]] == ["posture1"]
    assert "not fitted" in tr["excluded"][0]["reason"]
    # max_fit_error between the two fits' errors leaves the worse one out, with its reason
    errs = [s["fit"]["mean_joint_error_m"] for s in jm.sequences]
    assert errs[0] != errs[1]
    out4 = tmp_path / "model4"
    argv4 = [a for a in argv]
    argv4[argv4.index("--out") + 1] = str(out4)
    assert main(argv4 + ["--cache-only", "--max-fit-error", str(float(np.mean(errs)))]) == 0
    worse = int(np.argmax(errs))
    jm4 = JointModel.load(out4)
    assert [s["clip"] for s in jm4.sequences] == [jm.sequences[1 - worse]["clip"]]
    tr4 = json.loads((out4 / "jointmodel.json").read_text())["training"]
    assert [e["clip"] for e in tr4["excluded"]] == [jm.sequences[worse]["clip"]]
    assert "max_fit_error" in tr4["excluded"][0]["reason"]
    assert tr4["fit_time_per_sequence_s"]["mean"] > 0.05      # the fits' own time, not the read
    # nothing cached at all: a clear failure, no model written
    empty = tmp_path / "empty"
    empty.mkdir()
    argv2[argv2.index("--cache") + 1] = str(empty)
    argv2[argv2.index("--out") + 1] = str(tmp_path / "model3")
    assert main(argv2 + ["--cache-only"]) != 0
    assert not (tmp_path / "model3").exists()


def test_leave_out_refits_pca_not_theta(synthetic):
    jm, motions, _ = synthetic
    clips = [(f"posture{i}", "<synthetic>", m, {}) for i, m in enumerate(motions)]
    loo = leave_out(jm, clips, ["posture1"])
    assert loo.clips == ("posture0", "posture2", "posture3")
    np.testing.assert_array_equal(loo.theta, jm.theta[[0, 2, 3]])
    assert "synthetic posture 1" not in loo.motion_model.sources
    # D of a kept sequence is Eq. 11 with the refitted base poses (re-simulated: 1e-9)
    np.testing.assert_allclose(loo.weights[1], sequence_weights(loo.motion_model, motions[2]),
                               rtol=1e-9, atol=1e-9)
    assert loo.training["left_out"] == ["posture1"]
