"""Preparing real recordings for fitting, and comparing fitted kinetics with references.

* :func:`level_floor` -- mocap floors are rarely level with the capture volume's z = 0 (the CMU
  walks rise by about 1.8 % along the walkway and float 1-7 cm): a plane through the still foot
  points, rotated to z = 0.
* :func:`treadmill_to_overground` -- a treadmill walk (the OpenSim subject01 trial: the pelvis
  stays put while the stance feet move backwards at the belt speed) becomes an overground walk
  by the Galilean change to the belt's frame, ``p' = p - v_belt t``.  A belt at constant speed is
  an inertial frame, so the dynamics and the ground reaction forces are unchanged; the
  model's ground (Eq. 8) is at rest, hence the change.
* :func:`plate_forces_at_frames` -- force-plate samples averaged over each frame's interval.
* :func:`plate_wrenches` -- the measured plate forces as external wrenches on the feet (for
  inverse dynamics driven by the plates, the reference check of the validation).

Time base of the plates: :class:`~core.types.ForcePlate` sample 0 is at frame 0 of the *trial*
the plates came with, and :meth:`Motion3D.frames` keeps the plates whole.  So the functions
that pair plate samples with frames take the whole trial and an explicit frame range
``frames=(a, b)``; passing a clip instead pairs the clip's frame 0 with the trial's frame 0.
(That mistake made the validation's plate-driven inverse dynamics of the OpenSim walk look
broken -- knee r = 0.28, a 3.4 N m/kg offset: the plates were 37 frames early, and on the
treadmill-corrected walk their centres of pressure 0.69 m behind the feet.)  Likewise
:func:`treadmill_to_overground` must be given the whole trial.
* :func:`plate_strike_cycles` -- gait cycles between two strikes of one plate.
* :func:`curve_agreement`, :func:`grf_peaks` -- correlation, RMSE and peak errors.
* :data:`OPENSIM_ID_TORQUES`, :data:`PLATE_SIDES` -- how the OpenSim subject01 reference maps
  onto the model (ID columns and signs; plate names).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import InvalidValueError, ShapeError
from ..types import ForcePlate, Motion3D
from .dynamics import point_wrenches

FOOT_POINTS = ("l_heel", "l_toe", "r_heel", "r_toe")
#: model DOF, OpenSim ID column and the sign that maps OpenSim's convention onto the model's
#: (checked by our RNEA with the measured plates against Gait10dof18musc: r = 0.90-1.00)
OPENSIM_ID_TORQUES = {
    "hip": ("thigh.flexion", "hip_flexion_{s}_moment", +1.0),
    "knee": ("shank.flexion", "knee_angle_{s}_moment", -1.0),
    "ankle": ("foot.flexion", "ankle_angle_{s}_moment", +1.0),
}
#: side -> force-plate name of the OpenSim subject01 trial
PLATE_SIDES = {"r": "right", "l": "left"}


def _still_points(motion: Motion3D, max_speed: float) -> np.ndarray:
    pts = []
    for j in FOOT_POINTS:
        if j not in motion.joints:
            continue
        p = motion.joint(j)
        v = np.linalg.norm(np.gradient(p, axis=0)[:, :2], axis=1) * motion.fps
        ok = np.isfinite(p).all(axis=1) & (v < max_speed)
        pts.append(p[ok])
    if not pts or sum(len(p) for p in pts) < 3:
        raise InvalidValueError("too few still foot points to find the floor (needs heels or "
                                "toes that stop moving)", path=motion.source or None)
    return np.concatenate(pts)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation matrix taking unit vector a onto unit vector b."""
    v = np.cross(a, b)
    c = float(a @ b)
    s = np.linalg.norm(v)
    if s < 1e-12:
        return np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K * ((1 - c) / s ** 2)


def _transform_plate(fp: ForcePlate, R: np.ndarray, shift_of_time) -> ForcePlate:
    t = fp.time
    cop = fp.cop @ R.T + shift_of_time(t)
    return replace(fp, force=fp.force @ R.T, cop=cop, moment=fp.moment @ R.T,
                   corners=None if fp.corners is None else fp.corners @ R.T
                   + shift_of_time(np.zeros(4)))


def level_floor(motion: Motion3D, *, max_speed: float = 0.2, quantile: float = 0.5,
                min_extent: float = 1.0) -> Tuple[Motion3D, Dict[str, float]]:
    """Rotate and shift a motion so that its floor is the plane z = 0.

    The floor is fitted through the heel and toe joints in the frames where they are still
    (horizontal speed below ``max_speed`` m/s).  A slope is estimated only along horizontal
    directions in which those points extend over at least ``min_extent`` m (the principal
    axes of their horizontal spread): across a walkway -- or anywhere for a lift on the spot --
    a left/right difference of the heel markers of a few millimetres would otherwise read as a
    tilt of a degree or more.  After the rotation the motion is shifted so that the
    ``quantile`` of the still points' heights is 0.  Force plates, if any, are transformed
    alike.

    Returns the new motion and ``{"slope_x", "slope_y", "tilt_deg", "offset_m"}``.
    """
    P = _still_points(motion, max_speed)
    xy = P[:, :2] - P[:, :2].mean(axis=0)
    _, _, Vt = np.linalg.svd(xy, full_matrices=False)
    cols = []
    for u in Vt:
        s_u = xy @ u
        if np.quantile(s_u, 0.95) - np.quantile(s_u, 0.05) >= min_extent:
            cols.append((u, s_u))
    slope = np.zeros(2)
    if cols:
        A = np.column_stack([c for _, c in cols] + [np.ones(len(P))])
        c, *_ = np.linalg.lstsq(A, P[:, 2], rcond=None)
        for (u, _), g in zip(cols, c[:-1]):
            slope += g * u
    n = np.array([-slope[0], -slope[1], 1.0])
    n /= np.linalg.norm(n)
    R = _rotation_between(n, np.array([0.0, 0.0, 1.0]))
    pos = motion.positions @ R.T
    Pr = P @ R.T
    off = float(np.quantile(Pr[:, 2], quantile))
    pos[..., 2] -= off
    shift = lambda t: np.array([0.0, 0.0, -off]) * np.ones((np.size(t), 1))  # noqa: E731
    plates = tuple(_transform_plate(fp, R, shift) for fp in motion.force_plates)
    out = replace(motion, positions=pos, force_plates=plates)
    info = {"slope_x": float(slope[0]), "slope_y": float(slope[1]),
            "tilt_deg": float(np.degrees(np.arccos(np.clip(n[2], -1, 1)))), "offset_m": off}
    return out, info


def treadmill_to_overground(motion: Motion3D, velocity: Optional[Sequence[float]] = None, *,
                            contact_height: float = 0.02) -> Tuple[Motion3D, np.ndarray]:
    """Express a treadmill walk in the frame of the belt: ``p' = p - v_belt t``.

    ``velocity`` (2,) is the belt's horizontal velocity, m/s; by default the median horizontal
    velocity of the heels and toes while they are within ``contact_height`` of their lowest
    height (on the belt).  Force-plate centres of pressure move alike; forces are unchanged.
    Returns the motion and the velocity used.
    """
    if velocity is None:
        vs = []
        for j in FOOT_POINTS:
            if j not in motion.joints:
                continue
            p = motion.joint(j)
            ok = np.isfinite(p).all(axis=1)
            v = np.gradient(p, axis=0) * motion.fps
            low = ok & (p[:, 2] < np.nanmin(p[:, 2]) + contact_height)
            vs.append(v[low, :2])
        if not vs or sum(len(v) for v in vs) < 3:
            raise InvalidValueError("cannot estimate the belt speed: no foot point on the belt",
                                    path=motion.source or None)
        vel = np.median(np.concatenate(vs), axis=0)
    else:
        vel = np.asarray(velocity, dtype=float).reshape(2)
    v3 = np.array([vel[0], vel[1], 0.0])
    t = np.arange(motion.n_frames) / motion.fps
    pos = motion.positions - t[:, None, None] * v3
    shift = lambda tt: -np.asarray(tt).reshape(-1, 1) * v3  # noqa: E731
    plates = tuple(_transform_plate(fp, np.eye(3), shift) for fp in motion.force_plates)
    return replace(motion, positions=pos, force_plates=plates), vel


def _frame_range(motion: Motion3D, frames: Optional[Tuple[int, int]]) -> Tuple[int, int]:
    if frames is None:
        return 0, motion.n_frames
    a, b = (int(v) for v in frames)
    if not 0 <= a < b <= motion.n_frames:
        raise InvalidValueError(f"frame range {a}-{b} is not within the trial's "
                                f"{motion.n_frames} frames", path=motion.source or None,
                                frame=a if not 0 <= a < motion.n_frames else b)
    return a, b


def plate_forces_at_frames(motion: Motion3D, frames: Optional[Tuple[int, int]] = None
                           ) -> Dict[str, np.ndarray]:
    """Force of every plate averaged over each frame's interval ``[t - dt/2, t + dt/2)``,
    (b - a, 3) per plate name, for frames ``a:b`` (default: all) of the whole trial
    ``motion`` (plate sample 0 at its frame 0; see the module docstring)."""
    out = {}
    a0, b0 = _frame_range(motion, frames)
    F = b0 - a0
    for i, fp in enumerate(motion.force_plates):
        t = fp.time
        edges = (a0 + np.arange(F + 1) - 0.5) / motion.fps
        idx = np.searchsorted(t, edges)
        f = np.full((F, 3), np.nan)
        for k in range(F):
            a, b = idx[k], max(idx[k + 1], idx[k] + 1)
            if a < len(t):
                f[k] = fp.force[a:min(b, len(t))].mean(axis=0)
        out[fp.name or f"plate{i}"] = f
    return out


def plate_wrenches(model, motion: Motion3D, frames: Optional[Tuple[int, int]] = None,
                   side_of=None) -> np.ndarray:
    """The measured plate forces as external wrenches (b - a, 13, 6) about the world origin
    (moment, force; the layout of :func:`core.physics.dynamics.point_wrenches`) on the feet,
    for frames ``a:b`` (default: all) of the whole trial ``motion``.

    Each plate's force acts at its centre of pressure (samples linearly interpolated at the
    frame times; NaN centres of an unloaded plate count as zero force), plus its free moment.
    A plate belongs to the foot its name starts with (``"r..."`` right, otherwise left) unless
    ``side_of(plate) -> "r" | "l"`` says otherwise.  Frame ``k`` is at time ``k / fps`` on the
    plates' clock (sample 0 at the trial's frame 0).
    """
    a0, b0 = _frame_range(motion, frames)
    t = (a0 + np.arange(b0 - a0)) / motion.fps
    W = np.zeros((b0 - a0, 13, 6))
    for fp in motion.force_plates:
        side = side_of(fp) if side_of is not None else (
            "r" if fp.name.lower().startswith("r") else "l")
        seg = model.segment_names.index(f"{side}_foot")
        loaded = np.isfinite(fp.cop).all(axis=1) & np.isfinite(fp.force).all(axis=1)

        def interp(x):
            x = np.where(loaded[:, None], x, 0.0)
            return np.stack([np.interp(t, fp.time, x[:, i]) for i in range(3)], axis=1)

        f, c, mo = interp(fp.force), interp(fp.cop), interp(np.nan_to_num(fp.moment))
        w = point_wrenches(c[:, None], f[:, None], np.array([seg]))
        w[:, seg, :3] += mo
        W += w
    return W


def plate_strike_cycles(fz: np.ndarray, fps: float, threshold: float = 20.0,
                        min_s: float = 0.6, max_s: float = 2.0) -> List[Tuple[int, int]]:
    """Gait cycles (strike to the next strike, stop exclusive = next strike + 1) from the
    upward crossings of ``threshold`` N of one plate's vertical force ``fz`` (F,)."""
    on = np.nan_to_num(np.asarray(fz, dtype=float)) > threshold
    strikes = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    return [(int(a), int(b) + 1) for a, b in zip(strikes[:-1], strikes[1:])
            if min_s <= (b - a) / fps <= max_s]


def curve_agreement(model: np.ndarray, reference: np.ndarray,
                    mask: Optional[np.ndarray] = None) -> Dict[str, float]:
    """Pearson correlation, RMSE and mean of two curves over ``mask`` (NaNs skipped)."""
    a = np.asarray(model, dtype=float).reshape(-1)
    b = np.asarray(reference, dtype=float).reshape(-1)
    if a.shape != b.shape:
        raise ShapeError(f"curves must have the same length, got {a.shape} and {b.shape}")
    ok = np.isfinite(a) & np.isfinite(b)
    if mask is not None:
        ok &= np.asarray(mask, bool).reshape(-1)
    n = int(ok.sum())
    if n < 3:
        return {"n": n, "r": float("nan"), "rmse": float("nan"), "mean_model": float("nan"),
                "mean_reference": float("nan")}
    x, y = a[ok], b[ok]
    sx, sy = x.std(), y.std()
    r = float(np.mean((x - x.mean()) * (y - y.mean())) / (sx * sy)) if sx > 0 and sy > 0 \
        else float("nan")
    return {"n": n, "r": r, "rmse": float(np.sqrt(np.mean((x - y) ** 2))),
            "mean_model": float(x.mean()), "mean_reference": float(y.mean())}


def stance_windows(force_z: np.ndarray, threshold: float) -> list:
    """Frame ranges (start, stop) where a vertical force exceeds ``threshold``."""
    on = np.asarray(force_z) > threshold
    out, f = [], 0
    while f < len(on):
        if on[f]:
            g = f
            while g < len(on) and on[g]:
                g += 1
            out.append((f, g))
            f = g
        else:
            f += 1
    return out


def complete_stances(force_z: np.ndarray, threshold: float, min_frames: int = 10,
                     edge_fraction: float = 0.25) -> list:
    """The stance windows of :func:`stance_windows` that lie whole inside the clip.

    A window touching the clip's first (last) frame is complete only when the force there is
    below ``edge_fraction`` of the window's peak: the foot is just landing (leaving), as on a
    cycle cut at that foot's strike; a stance cut mid-way carries most of the body weight at
    the cut.  Windows shorter than ``min_frames`` are dropped."""
    fz = np.asarray(force_z, dtype=float)
    out = []
    for a, b in stance_windows(fz, threshold):
        if b - a < min_frames:
            continue
        peak = float(np.nanmax(fz[a:b]))
        if a == 0 and not fz[0] < edge_fraction * peak:
            continue
        if b == len(fz) and not fz[-1] < edge_fraction * peak:
            continue
        out.append((a, b))
    return out


def grf_peaks(model_fz: np.ndarray, ref_fz: np.ndarray, window: Tuple[int, int]
              ) -> Dict[str, float]:
    """The two vertical-GRF peaks of one stance ``window``: the reference's maxima in the first
    and second halves, the model's maxima in the same halves, and their relative errors."""
    a, b = window
    mid = (a + b) // 2
    out = {}
    for name, (u, v) in (("first", (a, mid)), ("second", (mid, b))):
        r = float(np.nanmax(ref_fz[u:v]))
        m = float(np.nanmax(model_fz[u:v]))
        out[f"{name}_reference"] = r
        out[f"{name}_model"] = m
        out[f"{name}_rel_error"] = (m - r) / r if r > 0 else float("nan")
    return out
