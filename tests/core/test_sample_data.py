"""The committed mocap / OpenSim sample data: every file loads, shapes, rates, metres, Z up."""
import json
import re
from pathlib import Path

import numpy as np
import pytest

from core.io.opensim import read_grf_mot, read_opensim_table
from core.skeleton import JOINTS, bone_index_pairs
from core.types import Motion3D

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_data"
MOCAP = SAMPLE / "mocap"
INDEX = json.loads((MOCAP / "index.json").read_text(encoding="utf-8"))
WALKING = (["02_01", "02_02", "05_01", "06_01"] + [f"07_{i:02d}" for i in range(1, 13)]
           + [f"08_{i:02d}" for i in range(1, 12)])
TECHNIQUE = {"115_02": "bent_back", "115_10": "bent_back", "115_06": "bent_knees",
             "115_09": "bent_knees", "02_06": "mixed"}


def test_index_lists_every_clip_once():
    clips = [e["clip"] for e in INDEX]
    assert len(clips) == len(set(clips)) == 32
    assert sorted(e["clip"] for e in INDEX if e["category"] == "walking") == WALKING
    lifting = {e["clip"]: e["technique"] for e in INDEX if e["category"] == "lifting"}
    assert lifting == TECHNIQUE
    assert all(e["technique"] is None for e in INDEX if e["category"] == "walking")
    assert all(e["description"] for e in INDEX)
    assert {e["fps"] for e in INDEX if e["category"] == "walking"} == {60.0}
    assert {e["fps"] for e in INDEX if e["category"] == "lifting"} == {30.0}
    on_disk = {p.relative_to(MOCAP).as_posix() for p in MOCAP.glob("*/*.npz")}
    assert on_disk == {e["file"] for e in INDEX}


@pytest.mark.parametrize("entry", INDEX, ids=lambda e: e["clip"])
def test_clip_loads_with_sane_metres_and_z_up(entry):
    m = Motion3D.load_npz(MOCAP / entry["file"])
    assert m.positions.shape == (entry["frames"], len(JOINTS), 3)
    assert m.joints == JOINTS and m.missing == () and m.fps == entry["fps"]
    # captured frames only: source rows minus T-pose, then decimated
    expected = -(-(entry["source_frames"] - entry["dropped_tpose_frames"]) // entry["decimation"])
    assert m.n_frames == expected
    assert np.isfinite(m.positions).all()
    pelvis, head = m.joint("pelvis"), m.joint("head")
    assert 0.7 <= pelvis[:, 2].mean() <= 0.95  # metres: hip-centre height of a standing adult
    assert np.all(head[:, 2] > pelvis[:, 2] + 0.1)  # Z up (a lift bends the trunk to 67 deg)
    feet = np.stack([m.joint(j)[:, 2] for j in ("l_heel", "l_toe", "r_heel", "r_toe")], axis=1)
    lowest = feet.min(axis=1)
    # measured: lowest foot point per frame in [-0.056, 0.088] m over all 32 clips
    assert lowest.min() > -0.07 and lowest.max() < 0.1
    for p, c in bone_index_pairs(m.joints):
        length = np.linalg.norm(m.positions[:, c] - m.positions[:, p], axis=1)
        assert length.std() < 0.006, (m.joints[p], m.joints[c])  # worst (neck-head) 4.1 mm
    travel = np.linalg.norm(pelvis[-1, :2] - pelvis[0, :2])
    if entry["category"] == "walking":
        assert 3.2 <= travel <= 4.6  # measured 3.37-4.47 m (INDEX.md: 3.2-4.3 m)
    else:
        assert travel < 0.2  # lifting in place


def test_lifting_techniques_differ_as_labelled():
    def knee_min(m):
        u = m.joint("l_hip") - m.joint("l_knee")
        v = m.joint("l_ankle") - m.joint("l_knee")
        c = np.einsum("fi,fi->f", u, v) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
        return np.degrees(np.arccos(c)).min()

    for clip, tech in TECHNIQUE.items():
        m = Motion3D.load_npz(MOCAP / "lifting" / f"{clip}.npz")
        low = m.joint("pelvis")[:, 2].min()
        if tech == "bent_back":
            assert low > 0.8 and knee_min(m) > 120
        else:
            assert low < 0.6 and knee_min(m) < 70


def test_opensim_files_parse():
    os_dir = SAMPLE / "opensim"
    for p in sorted(os_dir.rglob("*.mot")) + sorted(os_dir.rglob("*.sto")):
        t = read_opensim_table(p)
        assert t.n_rows >= 73 and np.isfinite(t.data).all(), p
    plates = read_grf_mot(os_dir / "Gait2354" / "subject01_walk1_grf.mot")
    assert [p.name for p in plates] == ["right", "left"]


def test_subject01_walk_npz():
    m = Motion3D.load_npz(SAMPLE / "opensim" / "subject01_walk.npz")
    assert m.fps == 60.0 and m.n_frames == 151
    assert [p.name for p in m.force_plates] == ["right", "left"]
    assert all(p.rate == 600.0 and p.force.shape == (1501, 3) for p in m.force_plates)
    pelvis = m.joint("pelvis")
    assert 0.8 < np.nanmean(pelvis[:, 2]) < 1.1  # metres, Z up (measured 0.97 m)
    assert m.missing == ()  # knees/ankles from the static trial
    # markers and plates share the lab frame: each plate's CoP lies under its own foot
    # (measured median CoP-ankle distance 0.10 m right / 0.08 m left, 0.51 m to the other foot)
    t_idx = np.arange(0, 1501, 10)  # 600 Hz -> 60 Hz samples
    for plate in m.force_plates:
        own, other = ("r", "l") if plate.name == "right" else ("l", "r")
        cop = plate.cop[t_idx]
        loaded = np.isfinite(cop[:, 0])
        assert loaded.sum() > 30
        d_own = np.linalg.norm(cop[loaded, :2] - m.joint(f"{own}_ankle")[loaded, :2], axis=1)
        d_other = np.linalg.norm(cop[loaded, :2] - m.joint(f"{other}_ankle")[loaded, :2], axis=1)
        assert np.median(d_own) < 0.15 and np.median(d_other) > 0.3


def test_sources_md_lists_every_mocap_and_opensim_file():
    text = (SAMPLE / "SOURCES.md").read_text(encoding="utf-8")
    assert ("The data used in this project was obtained from mocap.cs.cmu.edu. "
            "The database was created with funding from NSF EIA-0196217.") in text
    assert "CC BY 3.0" in text and "Apache-2.0" in text
    listed = set(re.findall(r"`((?:mocap|opensim)/[^`]+)`", text))
    files = {p.relative_to(SAMPLE).as_posix() for d in ("mocap", "opensim")
             for p in (SAMPLE / d).rglob("*") if p.is_file()}
    assert files <= listed, sorted(files - listed)
