"""Preparing recordings for fitting (floor levelling, treadmill -> overground, plates at
frames) and the agreement metrics of the validation."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from core.errors import InvalidValueError, ShapeError
from core.physics.fit_data import (curve_agreement, grf_peaks, level_floor,
                                   plate_forces_at_frames, stance_windows,
                                   complete_stances,
                                   treadmill_to_overground)
from core.types import ForcePlate, Motion3D

ROOT = Path(__file__).resolve().parents[2]
WALK = ROOT / "sample_data" / "mocap" / "walking" / "07_01.npz"
TREADMILL = ROOT / "sample_data" / "opensim" / "subject01_walk.npz"


def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_level_floor_undoes_a_known_tilt_and_offset():
    m, info0 = level_floor(Motion3D.load_npz(WALK))
    assert info0["tilt_deg"] > 0.5        # the CMU walkway does slope (about 1 degree)
    # tilt the levelled walk by 2 degrees and lift it by 5 cm: levelling must undo it
    R = _rot_x(np.radians(2.0))
    tilted = replace(m, positions=m.positions @ R.T + np.array([0, 0, 0.05]))
    back, info = level_floor(tilted)
    np.testing.assert_allclose(info["tilt_deg"], 2.0, atol=0.05)   # plane fit to still feet
    np.testing.assert_allclose(info["offset_m"], 0.05, atol=0.01)
    # heights agree with the levelled original to a few mm (a rotation about another axis
    # point shifts the walk horizontally, heights are what matters)
    z0, z1 = m.positions[..., 2], back.positions[..., 2]
    assert np.abs(np.median(z1 - z0)) < 0.005


def test_level_floor_needs_still_feet():
    m = Motion3D.load_npz(WALK)
    moving = replace(m, positions=m.positions + np.arange(m.n_frames)[:, None, None]
                     * np.array([0, 0.5, 0]))          # everything moves at 30 m/s
    with pytest.raises(InvalidValueError, match="still foot"):
        level_floor(moving)


def test_treadmill_to_overground_recovers_the_belt_speed():
    m = Motion3D.load_npz(WALK)
    t = np.arange(m.n_frames) / m.fps
    belt = np.array([0.05, -1.2])
    # an overground walk "on a treadmill": every point drifts with the belt
    tread = replace(m, positions=m.positions + t[:, None, None] * np.array([*belt, 0.0]))
    back, v = treadmill_to_overground(tread)
    # the median still-foot velocity of the overground walk is ~0, so the estimate is the belt
    np.testing.assert_allclose(v, belt, atol=0.05)
    # explicit velocity: an exact inverse
    exact, _ = treadmill_to_overground(tread, belt)
    np.testing.assert_allclose(exact.positions, m.positions, atol=1e-12)


def test_the_opensim_walk_is_on_a_treadmill():
    m = Motion3D.load_npz(TREADMILL)
    over, v = treadmill_to_overground(m)
    assert -1.3 < v[1] < -0.9 and abs(v[0]) < 0.05     # ~1.1 m/s backwards along y
    pel = over.joint("pelvis")
    speed = (pel[-1, 1] - pel[0, 1]) / (m.n_frames / m.fps)
    np.testing.assert_allclose(speed, -v[1], atol=0.05)  # now the pelvis walks forward
    # centres of pressure moved with the belt, forces did not
    for a, b in zip(m.force_plates, over.force_plates):
        np.testing.assert_array_equal(a.force, b.force)
        ok = np.isfinite(a.cop[:, 1])          # NaN where the plate is unloaded
        np.testing.assert_allclose((b.cop[:, 1] - a.cop[:, 1])[ok], -v[1] * a.time[ok],
                                   atol=1e-12)


def test_plate_forces_at_frames_average_each_frame_interval():
    rate, fps = 600.0, 60.0
    n = 601
    f = np.zeros((n, 3))
    f[:, 2] = np.arange(n)                  # a ramp: the interval mean is the centre value
    fp = ForcePlate(force=f, cop=np.zeros((n, 3)), moment=np.zeros((n, 3)), rate=rate,
                    name="right")
    m = Motion3D(positions=np.zeros((61, 21, 3)), fps=fps,
                 joints=Motion3D.load_npz(WALK).joints, force_plates=(fp,))
    out = plate_forces_at_frames(m)["right"]
    assert out.shape == (61, 3)
    # frame k covers samples [10 k - 5, 10 k + 5): mean 10 k - 0.5 (first frame: samples 0..4)
    np.testing.assert_allclose(out[1:-1, 2], 10 * np.arange(1, 60) - 0.5, atol=1e-12)
    np.testing.assert_allclose(out[0, 2], 2.0, atol=1e-12)


def test_curve_agreement_and_peaks_by_hand():
    x = np.array([1.0, 2.0, 3.0, 4.0, np.nan])
    y = np.array([2.0, 4.0, 6.0, 8.0, 1.0])
    a = curve_agreement(x, y)
    assert a["n"] == 4
    np.testing.assert_allclose(a["r"], 1.0, atol=1e-12)                     # linear
    np.testing.assert_allclose(a["rmse"], np.sqrt((1 + 4 + 9 + 16) / 4), atol=1e-12)
    a = curve_agreement(x, -y, mask=[True, True, True, False, False])
    np.testing.assert_allclose(a["r"], -1.0, atol=1e-12)
    assert a["n"] == 3
    with pytest.raises(ShapeError):
        curve_agreement(x, y[:3])
    ref = np.array([0, 5, 10, 6, 7, 12, 3, 0.0])
    mod = np.array([0, 4, 8, 6, 7, 15, 3, 0.0])
    assert stance_windows(ref, 1.0) == [(1, 7)]
    # whole stances only: one landing at the clip's first frame counts (2 of a 12 peak), one
    # cut mid-way (10 of 12 at the last frame) does not, nor one shorter than min_frames
    land = np.array([2.0, 8, 12, 9, 10, 11, 4, 0, 0, 0, 5, 10, 12, 10.0])
    assert stance_windows(land, 1.0) == [(0, 7), (10, 14)]
    assert complete_stances(land, 1.0, min_frames=3) == [(0, 7)]
    assert complete_stances(land, 1.0, min_frames=8) == []
    assert complete_stances(np.r_[[11.0], land[1:]], 1.0, min_frames=3) == []
    p = grf_peaks(mod, ref, (1, 7))
    np.testing.assert_allclose([p["first_reference"], p["second_reference"]], [10, 12])
    np.testing.assert_allclose([p["first_rel_error"], p["second_rel_error"]],
                               [-0.2, 0.25], atol=1e-12)


def _subject01_cycle():
    from core.physics import BodyModel
    from core.physics.fit import prepare_target
    from core.segmentation import gait_cycles
    motion, _ = treadmill_to_overground(Motion3D.load_npz(TREADMILL))
    a, b = gait_cycles(motion, "r")[0]
    model = BodyModel.from_motion(motion, body_mass=72.6)
    q, qd, qdd, _, _ = prepare_target(model, motion.frames(a, b))
    return motion, model, a, b, q, qd, qdd


def test_inverse_dynamics_driven_by_the_plates_reproduces_the_reference():
    """Our RNEA of the OpenSim walk with the measured plates as external wrenches matches
    OpenSim's own inverse dynamics (Gait10dof18musc) -- checks the plates' frame, sign,
    centre of pressure, time base and the treadmill change together.  (With the plates of the
    clip's frame 0 instead of the trial's -- the old bug -- knee r was 0.28.)"""
    from core.io.opensim import read_opensim_table
    from core.physics.dynamics import inverse_dynamics
    from core.physics.fit_data import plate_wrenches
    motion, model, a, b, q, qd, qdd = _subject01_cycle()
    W = plate_wrenches(model, motion, (a, b))
    assert W.shape == (b - a, 13, 6)
    tau = inverse_dynamics(model, q, qd, qdd, f_ext=W)
    # the plates carry the body: little is left for (non-existent) root forces
    bw = 72.6 * 9.81
    assert np.sqrt(np.mean(tau[:, :3] ** 2)) < 0.05 * bw
    assert np.sqrt(np.mean(tau[:, 3:6] ** 2)) < 30.0                       # N m
    ref = read_opensim_table(TREADMILL.parent / "Gait10dof18musc" / "subject01_walk_ID.sto")
    for dof, col, sign in (("thigh.flexion", "hip_flexion_{s}_moment", 1.0),
                           ("shank.flexion", "knee_angle_{s}_moment", -1.0),
                           ("foot.flexion", "ankle_angle_{s}_moment", 1.0)):
        for s in ("r", "l"):
            mod = tau[:, model.dof_index(f"{s}_{dof}")] / 72.6
            rf = sign * ref.column(col.format(s=s))[a:b] / 72.6
            agr = curve_agreement(mod, rf)
            assert agr["r"] > 0.85 and agr["rmse"] < 0.3, (s, dof, agr)


def test_plate_functions_take_the_trial_and_a_frame_range():
    from core.physics.fit_data import plate_wrenches
    motion, model, a, b, *_ = _subject01_cycle()
    whole = plate_forces_at_frames(motion)
    part = plate_forces_at_frames(motion, (a, b))
    for k in whole:
        np.testing.assert_array_equal(part[k], whole[k][a:b])
    np.testing.assert_allclose(plate_wrenches(model, motion, (a, b)),
                               plate_wrenches(model, motion)[a:b], atol=1e-9)
    # the total vertical plate force is on the feet only, and equals the plates' sum
    W = plate_wrenches(model, motion, (a, b))
    feet = [model.segment_names.index(f) for f in ("l_foot", "r_foot")]
    others = [i for i in range(13) if i not in feet]
    assert np.all(W[:, others] == 0.0)
    np.testing.assert_allclose(W[:, feet, 5].sum(axis=1),
                               sum(p[:, 2] for p in part.values()), rtol=0.05, atol=20.0)
    for bad in ((b, a), (-1, 10), (0, motion.n_frames + 1)):
        with pytest.raises(InvalidValueError, match="frame range"):
            plate_forces_at_frames(motion, bad)
