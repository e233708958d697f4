"""Gait-cycle segmentation on real CMU walks; phase boundaries (Fig. 2) on known curves."""
from pathlib import Path

import numpy as np
import pytest

from core.errors import InvalidValueError
from core.segmentation import foot_strikes, gait_cycles, phase_boundaries, phase_labels
from core.types import Motion3D

WALK = Path(__file__).resolve().parents[2] / "sample_data" / "mocap" / "walking"


@pytest.mark.parametrize("clip", ["07_01", "08_01", "02_01", "05_01"])
def test_gait_cycles_on_real_walks(clip):
    m = Motion3D.load_npz(WALK / f"{clip}.npz")
    cycles = gait_cycles(m, "l")
    assert len(cycles) >= 1, clip
    for a, b in cycles:
        dur = (b - 1 - a) / m.fps
        assert 0.8 < dur < 1.6, (clip, dur)  # adult walking stride time is about 1.0-1.3 s
        # at the strike the left heel is low and nearly still
        heel = m.joint("l_heel")
        assert heel[a, 2] < np.nanmin(heel[:, 2]) + 0.05
        # over one cycle the pelvis travels one stride (1.0-1.8 m at these speeds)
        stride = np.linalg.norm(m.joint("pelvis")[b - 1, :2] - m.joint("pelvis")[a, :2])
        assert 0.8 < stride < 1.9, (clip, stride)


def test_left_and_right_strikes_alternate():
    m = Motion3D.load_npz(WALK / "07_01.npz")
    l, r = foot_strikes(m, "l"), foot_strikes(m, "r")
    events = sorted([(f, "l") for f in l] + [(f, "r") for f in r])
    sides = [s for _, s in events]
    assert all(a != b for a, b in zip(sides[:-1], sides[1:])), events


def test_phase_boundaries_at_known_extrema():
    t = np.linspace(0, 1, 101)
    a1 = np.cos(2 * np.pi * t)          # minimum at t = 0.5
    a2 = np.sin(2 * np.pi * t)          # maximum at 0.25, minimum at 0.75
    b, fallback = phase_boundaries(np.stack([a1, a2, 0 * t], axis=1))
    assert not fallback
    np.testing.assert_array_equal(b, [25, 50, 75])  # exact grid points of the extrema
    lab = phase_labels(101, b)
    assert lab[0] == 0 and lab[30] == 1 and lab[60] == 2 and lab[100] == 3


def test_phase_fallback_when_monotone():
    t = np.linspace(0, 1, 40)
    b, fallback = phase_boundaries(np.stack([t, t ** 2], axis=1), n_fallback=2)
    assert fallback and b.tolist() == [20]


def test_jitter_is_not_a_phase():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 100)
    a = t + 0.001 * rng.normal(size=100)
    b, fallback = phase_boundaries(a[:, None])
    assert fallback


def test_bad_phase_table():
    with pytest.raises(InvalidValueError, match="boundaries"):
        phase_labels(10, [5, 3])
    with pytest.raises(InvalidValueError, match="too few"):
        phase_boundaries(np.zeros((6, 2)))
