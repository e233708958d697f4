"""Analysis of a reconstruction: the lifting health score, lift segmentation, summaries and the
physical-plausibility metrics of DESIGN.md (pure numpy).

* :func:`lumbar_effort`     the dynamic effort ``E_lv = sum_t tau_lv,t^2`` of Sec. 6.3.
* :func:`segment_lifts`     lifts (a descent and rise of the hands or pelvis) in a motion.
* :func:`lift_report`       per lift: frames, E_lv, peak lumbar torque, the torque curve.
* :func:`summary`           the numbers of the add-on's results box and the batch JSON.
* :func:`bone_length_stats` per-bone length mean and standard deviation (m).
* :func:`foot_penetration`  how far heel / toe points go below the ground (m).
* :func:`foot_sliding`      horizontal speed and path length of foot points in contact (m/s, m).

Units of the lifting effort
---------------------------
The paper sums squared torques over *frames*: ``E_lv = sum_t tau_t^2`` in N^2 m^2.  That number
grows with the frame rate (twice the fps, twice the sum), so it only compares clips of the same
rate.  :func:`lumbar_effort` therefore offers, besides the paper's sum (``kind="sum"``), the
rate-independent time integral ``int tau^2 dt ~ sum_t tau_t^2 / fps`` (``kind="integral"``,
N^2 m^2 s) and its time average, the mean squared torque (``kind="mean"``, N^2 m^2, i.e. the
integral per second of motion).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .errors import InvalidValueError, ShapeError, UnknownJointError
from .result import FEET, Result
from .skeleton import DOF_NAMES, SEGMENTS, bone_index_pairs

__all__ = [
    "G",
    "lumbar_effort",
    "Lift",
    "segment_lifts",
    "LiftReport",
    "lift_report",
    "summary",
    "bone_length_stats",
    "foot_penetration",
    "foot_sliding",
    "FOOT_POINTS",
]

#: Standard gravity, m/s^2 (body weight = mass * G).
G = 9.80665
#: Canonical joints checked for ground penetration and sliding.
FOOT_POINTS: Tuple[str, ...] = ("l_heel", "l_toe", "r_heel", "r_toe")
EFFORT_KINDS = ("sum", "integral", "mean")


def _finite(x: float) -> Optional[float]:
    """JSON-friendly float: None for NaN / inf."""
    x = float(x)
    return x if np.isfinite(x) else None


def _check_fps(fps: float) -> float:
    if not (np.isfinite(fps) and fps > 0):
        raise InvalidValueError(f"fps must be positive, got {fps}")
    return float(fps)


# ------------------------------------------------------------------------ lifting effort
def lumbar_effort(torque: np.ndarray, fps: float, *, kind: str = "sum") -> float:
    """Dynamic effort of the lumbar flexion/extension torque (Sec. 6.3).

    Parameters
    ----------
    torque : ndarray, shape (F,)
        Lumbar flexion/extension torque per frame, N m (e.g. ``Result.lumbar_torque``).
    fps : float
        Frame rate, Hz.
    kind : {"sum", "integral", "mean"}
        ``"sum"``: the paper's ``E_lv = sum_t tau_t^2`` (N^2 m^2; depends on the frame rate);
        ``"integral"``: ``sum_t tau_t^2 / fps`` ~ ``int tau^2 dt`` (N^2 m^2 s);
        ``"mean"``: ``mean_t tau_t^2`` = the integral per second (N^2 m^2).

    Raises
    ------
    ShapeError
        ``torque`` is not one-dimensional.
    InvalidValueError
        Empty, NaN / inf (names the frame), non-positive fps or an unknown ``kind``.
    """
    tau = np.asarray(torque, dtype=float)
    if tau.ndim != 1:
        raise ShapeError(f"torque must have shape (F,), got {tau.shape}")
    if tau.size == 0:
        raise InvalidValueError("torque is empty")
    bad = ~np.isfinite(tau)
    if bad.any():
        raise InvalidValueError("lumbar torque is NaN/inf", frame=int(np.flatnonzero(bad)[0]))
    fps = _check_fps(fps)
    if kind not in EFFORT_KINDS:
        raise InvalidValueError(f"kind must be one of {EFFORT_KINDS}, got {kind!r}")
    e = float(np.sum(tau ** 2))
    if kind == "integral":
        return e / fps
    if kind == "mean":
        return e / tau.size
    return e


# ------------------------------------------------------------------------ lift segments
@dataclass(frozen=True)
class Lift:
    """One lift: frames ``start`` .. ``end`` (inclusive) with the lowest point at ``bottom``.

    ``depth_m`` is how far the (smoothed) signal, hands or pelvis height, went down from the
    highest level before the dip; ``signal`` names it.
    """

    start: int
    end: int
    bottom: int
    depth_m: float
    signal: str


def _positions_of(motion) -> Tuple[np.ndarray, Tuple[str, ...], float]:
    try:
        pos, joints, fps = motion.positions, tuple(motion.joints), motion.fps
    except AttributeError:
        raise InvalidValueError("expected a Motion3D or a Result (positions, joints, fps), got "
                                f"{type(motion).__name__}") from None
    pos = np.asarray(pos, dtype=float)
    if pos.ndim != 3 or pos.shape[1:] != (len(joints), 3):
        raise ShapeError(f"positions must have shape (F, {len(joints)}, 3), got {pos.shape}")
    return pos, joints, _check_fps(fps)


def _fill_nan(h: np.ndarray) -> np.ndarray:
    ok = np.isfinite(h)
    if ok.all():
        return h
    if not ok.any():
        raise InvalidValueError("the lift signal is NaN in every frame")
    idx = np.arange(len(h))
    return np.interp(idx, idx[ok], h[ok])


def _gauss_smooth(h: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return h
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    pad = np.pad(h, r, mode="edge")
    return np.convolve(pad, k / k.sum(), mode="valid")


def lift_signal(motion, signal: str = "auto") -> Tuple[np.ndarray, str]:
    """(F,) height (m) used to find lifts, and its name (``"hands"`` or ``"pelvis"``).

    ``"hands"`` is the mean height of the two wrists, ``"pelvis"`` the pelvis height;
    ``"auto"`` takes the hands when both wrists are there in at least half the frames (a
    bent-back lift hardly lowers the pelvis, the hands always go down to the load).
    """
    pos, joints, _ = _positions_of(motion)
    idx = {j: i for i, j in enumerate(joints)}
    if signal not in ("auto", "hands", "pelvis"):
        raise InvalidValueError(f"signal must be 'auto', 'hands' or 'pelvis', got {signal!r}")
    has_hands = "l_wrist" in idx and "r_wrist" in idx
    if signal == "auto":
        ok = has_hands and np.isfinite(pos[:, [idx["l_wrist"], idx["r_wrist"]], 2]).all(1).mean() \
            >= 0.5
        signal = "hands" if ok else "pelvis"
    if signal == "hands":
        if not has_hands:
            raise UnknownJointError("the motion has no l_wrist / r_wrist for the hands signal",
                                    joint="l_wrist" if "l_wrist" not in idx else "r_wrist")
        h = np.nanmean(pos[:, [idx["l_wrist"], idx["r_wrist"]], 2], axis=1) \
            if np.isfinite(pos[:, [idx["l_wrist"], idx["r_wrist"]], 2]).any() else \
            np.full(len(pos), np.nan)
    else:
        if "pelvis" not in idx:
            raise UnknownJointError("the motion has no pelvis", joint="pelvis")
        h = pos[:, idx["pelvis"], 2]
    return _fill_nan(h), signal


def segment_lifts(motion, *, signal: str = "auto", min_depth: float = 0.25,
                  smooth_s: float = 0.1, rest_fraction: float = 0.1) -> List[Lift]:
    """Find the lifts in a motion: each a descent of the hands (or pelvis) and the rise after.

    Parameters
    ----------
    motion : Motion3D or Result
        Anything with ``positions`` (F, J, 3), ``joints`` and ``fps``.
    signal : {"auto", "hands", "pelvis"}
        See :func:`lift_signal`.
    min_depth : float
        A dip must go at least this far (m) below the level it started from to count.  The
        default 0.25 m ignores arm swing (an exaggerated walking stride swings the wrists by
        about 0.15 m) and catches lifts from the floor (the CMU lifts: 0.34 - 0.83 m).
    smooth_s : float
        Gaussian smoothing of the signal (standard deviation, s) before the search.
    rest_fraction : float
        Start and end tolerance as a fraction of the dip's depth.

    Returns
    -------
    list of Lift
        In time order.  Algorithm: the smoothed signal ``h``; candidate dips are the runs of
        frames below ``max h - (max h - min h) / 2``; a dip's ``bottom`` is its lowest frame;
        ``start`` is the last frame before it within ``rest_fraction`` of the dip's depth of the
        highest level between the previous dip and this one (the onset of the descent);
        ``end`` is the first frame after the bottom that is back within the same tolerance of
        the start level (or the highest frame before the next dip when it never gets there).
        Dips shallower than ``min_depth`` are dropped; a motion that never moves by
        ``min_depth`` has no lift.
    """
    _, _, fps = _positions_of(motion)
    if not (min_depth > 0 and smooth_s >= 0 and 0 < rest_fraction < 1):
        raise InvalidValueError("need min_depth > 0, smooth_s >= 0 and 0 < rest_fraction < 1")
    raw, name = lift_signal(motion, signal)
    h = _gauss_smooth(raw, smooth_s * fps)
    F = len(h)
    top, low = float(h.max()), float(h.min())
    if top - low < min_depth:
        return []
    below = h < top - 0.5 * (top - low)
    edges = np.diff(np.concatenate([[0], below.astype(int), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)  # [s, e)
    lifts: List[Lift] = []
    prev_end = 0
    for k, (a, b) in enumerate(zip(starts, stops)):
        nxt = starts[k + 1] if k + 1 < len(starts) else F
        bottom = a + int(np.argmin(h[a:b]))
        before = h[prev_end:a + 1]
        ref = float(before.max())
        depth = ref - h[bottom]
        tol = rest_fraction * depth
        cand = np.flatnonzero(before >= ref - tol)
        start = prev_end + int(cand[-1])
        level = h[start]
        after = h[bottom:nxt]
        back = np.flatnonzero(after >= level - tol)
        end = bottom + int(back[0]) if len(back) else bottom + int(np.argmax(after))
        if depth >= min_depth and end > start:
            lifts.append(Lift(start=int(start), end=int(end), bottom=int(bottom),
                              depth_m=float(depth), signal=name))
            prev_end = end
        else:
            prev_end = max(prev_end, b - 1)
    return lifts


@dataclass(frozen=True)
class LiftReport:
    """The health numbers of one lift (Sec. 6.3).

    Attributes
    ----------
    start, end, bottom : int
        Frames (``end`` inclusive).
    e_lv : float
        ``sum tau^2`` over the lift's frames, N^2 m^2 (the paper's E_lv).
    e_lv_integral : float
        ``sum tau^2 / fps``, N^2 m^2 s (frame-rate independent).
    peak_torque_Nm : float
        Largest lumbar extension moment (max of tau; positive = extension), N m.
    peak_abs_torque_Nm : float
        Largest magnitude, N m.
    peak_frame : int
        Frame of ``peak_abs_torque_Nm``.
    peak_torque_Nm_per_kg : float
        ``peak_abs_torque_Nm`` / body mass.
    time_s : ndarray
        Times of the lift's frames, s.
    torque_Nm : ndarray
        The lumbar torque curve over the lift, N m.
    depth_m : float
    """

    start: int
    end: int
    bottom: int
    e_lv: float
    e_lv_integral: float
    peak_torque_Nm: float
    peak_abs_torque_Nm: float
    peak_frame: int
    peak_torque_Nm_per_kg: float
    time_s: np.ndarray = field(repr=False)
    torque_Nm: np.ndarray = field(repr=False)
    depth_m: float = float("nan")

    def as_dict(self) -> dict:
        """JSON-friendly dict (arrays as lists)."""
        d = {k: getattr(self, k) for k in ("start", "end", "bottom", "peak_frame")}
        for k in ("e_lv", "e_lv_integral", "peak_torque_Nm", "peak_abs_torque_Nm",
                  "peak_torque_Nm_per_kg", "depth_m"):
            d[k] = _finite(getattr(self, k))
        d["time_s"] = [float(t) for t in self.time_s]
        d["torque_Nm"] = [float(t) for t in self.torque_Nm]
        return d


def lift_report(result: Result, lifts: Optional[Sequence[Lift]] = None,
                **segment_kwargs) -> List[LiftReport]:
    """E_lv, peak lumbar torque and the torque curve of every lift of a :class:`Result`.

    ``lifts`` default: :func:`segment_lifts` of the result (``segment_kwargs`` go there).
    A clip without a detected lift gives an empty list.
    """
    if not isinstance(result, Result):
        raise InvalidValueError(f"expected a Result, got {type(result).__name__}")
    if lifts is None:
        lifts = segment_lifts(result, **segment_kwargs)
    tau = result.lumbar_torque
    out = []
    for lift in lifts:
        if not (0 <= lift.start <= lift.end < result.n_frames):
            raise InvalidValueError(f"lift frames {lift.start}..{lift.end} outside the clip's "
                                    f"{result.n_frames} frames")
        seg = tau[lift.start:lift.end + 1]
        i = int(np.argmax(np.abs(seg)))
        out.append(LiftReport(
            start=lift.start, end=lift.end, bottom=lift.bottom,
            e_lv=lumbar_effort(seg, result.fps),
            e_lv_integral=lumbar_effort(seg, result.fps, kind="integral"),
            peak_torque_Nm=float(seg.max()), peak_abs_torque_Nm=float(abs(seg[i])),
            peak_frame=lift.start + i,
            peak_torque_Nm_per_kg=float(abs(seg[i]) / result.body_mass),
            time_s=result.time[lift.start:lift.end + 1].copy(), torque_Nm=seg.copy(),
            depth_m=lift.depth_m))
    return out


# ------------------------------------------------------------------ plausibility metrics
def _check_positions(positions: np.ndarray, joints: Sequence[str]) -> np.ndarray:
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 3 or pos.shape[1:] != (len(joints), 3):
        raise ShapeError(f"positions must have shape (F, {len(joints)}, 3), got {pos.shape}")
    return pos


def bone_length_stats(positions: np.ndarray, joints: Sequence[str]) -> dict:
    """Per-bone length mean and standard deviation over time (the plausibility metric of
    Fig. 3: a rigid skeleton has std 0).

    Returns
    -------
    dict
        ``"bones"``: ``{"<parent>-<child>": {"mean_m": ..., "std_m": ...}}`` for every canonical
        bone whose two joints are in ``joints`` (NaN frames skipped); ``"mean_std_m"`` and
        ``"max_std_m"`` over the bones.
    """
    joints = tuple(joints)
    pos = _check_positions(positions, joints)
    bones = {}
    for p, c in bone_index_pairs(joints):
        length = np.linalg.norm(pos[:, c] - pos[:, p], axis=1)
        ok = np.isfinite(length)
        bones[f"{joints[p]}-{joints[c]}"] = {
            "mean_m": float(length[ok].mean()) if ok.any() else float("nan"),
            "std_m": float(length[ok].std()) if ok.any() else float("nan")}
    stds = np.array([b["std_m"] for b in bones.values()])
    return {"bones": bones,
            "mean_std_m": float(np.nanmean(stds)) if np.isfinite(stds).any() else float("nan"),
            "max_std_m": float(np.nanmax(stds)) if np.isfinite(stds).any() else float("nan")}


def _foot_columns(joints: Sequence[str], points: Sequence[str]) -> List[int]:
    idx = {j: i for i, j in enumerate(joints)}
    for p in points:
        if p not in idx:
            raise UnknownJointError("foot point not in the motion's joints", joint=p)
    return [idx[p] for p in points]


def foot_penetration(positions: np.ndarray, joints: Sequence[str], *,
                     points: Sequence[str] = FOOT_POINTS, ground: float = 0.0) -> dict:
    """How far foot points go below the ground plane ``z = ground`` (m, Fig. 6).

    Returns
    -------
    dict
        ``max_m``: deepest penetration of any point in any frame (0 when none);
        ``mean_m``: mean over frames of the deepest point's penetration;
        ``frames_fraction``: fraction of frames with any point more than 1 mm below;
        ``per_point_max_m``: ``{point: max}``.
    """
    pos = _check_positions(positions, tuple(joints))
    cols = _foot_columns(joints, points)
    z = pos[:, cols, 2]
    pen = np.where(np.isfinite(z), np.maximum(ground - z, 0.0), 0.0)  # (F, P)
    deepest = pen.max(axis=1)
    return {"max_m": float(deepest.max()), "mean_m": float(deepest.mean()),
            "frames_fraction": float((deepest > 1e-3).mean()),
            "per_point_max_m": {p: float(pen[:, i].max()) for i, p in enumerate(points)}}


def foot_sliding(positions: np.ndarray, joints: Sequence[str], fps: float, *,
                 contact: Optional[np.ndarray] = None, height_threshold: float = 0.03,
                 points: Sequence[str] = FOOT_POINTS, ground: Optional[float] = 0.0) -> dict:
    """Horizontal motion of foot points while they touch the ground (m/s and m, Fig. 6).

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
    joints : sequence of str
    fps : float
    contact : ndarray of bool, shape (F, len(points)), optional
        Where each point is in contact.  Default: its height is below
        ``ground + height_threshold`` (m).
    points : sequence of str
        Foot joints (default heels and toes).
    ground : float or None
        Ground height (m).  ``None``: each point's own lowest height in the clip (its 1st
        percentile), for mocap whose joint centres sit a few cm above the floor.

    Returns
    -------
    dict
        ``mean_speed_m_s`` / ``max_speed_m_s``: horizontal speed (central differences) over
        every (frame, point) in contact; ``distance_m``: horizontal path length summed over
        points over consecutive frames both in contact; ``contact_fraction``;
        ``per_point``: ``{point: {"mean_speed_m_s", "distance_m"}}``.  Speeds are NaN when
        no point is ever in contact.
    """
    joints = tuple(joints)
    pos = _check_positions(positions, joints)
    fps = _check_fps(fps)
    cols = _foot_columns(joints, points)
    p = pos[:, cols, :]  # (F, P, 3)
    F, P, _ = p.shape
    if contact is None:
        if ground is None:
            base = np.array([np.nanpercentile(p[:, i, 2], 1.0) if np.isfinite(p[:, i, 2]).any()
                             else np.nan for i in range(P)])
        else:
            base = np.full(P, float(ground))
        with np.errstate(invalid="ignore"):
            contact = np.isfinite(p[..., 2]) & (p[..., 2] < base + height_threshold)
    else:
        contact = np.asarray(contact, dtype=bool)
        if contact.shape != (F, P):
            raise ShapeError(f"contact must have shape ({F}, {P}), got {contact.shape}")
    xy = p[..., :2]
    vel = np.gradient(xy, 1.0 / fps, axis=0) if F > 1 else np.zeros_like(xy)
    speed = np.linalg.norm(vel, axis=2)  # (F, P)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=2) if F > 1 else np.zeros((0, P))
    both = contact[1:] & contact[:-1]
    dist = np.where(both & np.isfinite(step), step, 0.0).sum(axis=0)  # (P,)
    sel = contact & np.isfinite(speed)
    per = {}
    for i, name in enumerate(points):
        s = speed[sel[:, i], i]
        per[name] = {"mean_speed_m_s": float(s.mean()) if s.size else float("nan"),
                     "distance_m": float(dist[i])}
    s_all = speed[sel]
    return {"mean_speed_m_s": float(s_all.mean()) if s_all.size else float("nan"),
            "max_speed_m_s": float(s_all.max()) if s_all.size else float("nan"),
            "distance_m": float(dist.sum()), "contact_fraction": float(contact.mean()),
            "per_point": per}


# ---------------------------------------------------------------------------- summary
#: (joint, its DOF indices in DOF_NAMES) for every internal joint, e.g. ("l_knee", [..]).
def _joint_dofs() -> List[Tuple[str, List[int]]]:
    out, k = [], 0
    for s in SEGMENTS:
        n = len(s.dof)
        if s.parent is not None:
            out.append((s.proximal, list(range(k, k + n))))
        k += n
    return out


JOINT_DOFS: Tuple[Tuple[str, Tuple[int, ...]], ...] = tuple(
    (j, tuple(d)) for j, d in _joint_dofs())


def summary(result: Result) -> dict:
    """The headline numbers of a :class:`Result` (results box, batch JSON).

    Returns
    -------
    dict
        JSON-ready (NaN -> None): ``frames``, ``fps``, ``duration_s``, ``category``, ``source``,
        ``body_mass_kg``, ``body_height_m``;
        ``peak_torque_Nm`` / ``peak_torque_Nm_per_kg``: ``{dof: max |tau|}`` of the 23 internal
        DOF; ``peak_joint_torque_Nm`` / ``peak_joint_torque_Nm_per_kg``: ``{joint: max over its
        DOF}`` (``lumbar``, ``neck``, ``l_shoulder``, ``l_elbow``, ``l_hip``, ``l_knee``,
        ``l_ankle``, ...); ``peak_lumbar_torque_Nm``: max |lumbar torque|;
        ``peak_vertical_grf_N`` / ``peak_vertical_grf_bw``: ``{"l_foot", "r_foot", "total"}``
        in N and in body weights (``mass * 9.80665``);
        ``e_lv_N2m2`` (the result's E_lv, the paper's sum), ``e_lv_integral_N2m2s`` (of the
        lumbar torque, see :func:`lumbar_effort`); ``lifts`` (number found by
        :func:`segment_lifts`); ``knn_distance``; ``reprojection_px`` (NRSfM stage);
        ``camera_model`` and ``camera_residual_px`` (median over the fitted frames) when a
        camera was recovered; ``bone_length_std_m``: ``{"final", "nrsfm"}`` mean per-bone
        std; ``foot_penetration_max_m``.
    """
    if not isinstance(result, Result):
        raise InvalidValueError(f"expected a Result, got {type(result).__name__}")
    mass = float(result.body_mass)
    if not (np.isfinite(mass) and mass > 0):
        raise InvalidValueError(f"body mass must be positive, got {mass}")
    tau = np.abs(result.torques)
    peak = np.nanmax(tau, axis=0) if result.n_frames else np.zeros(len(DOF_NAMES))
    internal = range(6, len(DOF_NAMES))
    out: dict = {
        "frames": int(result.n_frames), "fps": float(result.fps),
        "duration_s": float(result.n_frames / result.fps),
        "category": result.category, "source": result.source,
        "body_mass_kg": mass, "body_height_m": _finite(result.body_height),
        "peak_torque_Nm": {DOF_NAMES[i]: _finite(peak[i]) for i in internal},
        "peak_torque_Nm_per_kg": {DOF_NAMES[i]: _finite(peak[i] / mass) for i in internal},
        "peak_joint_torque_Nm": {j: _finite(peak[list(d)].max()) for j, d in JOINT_DOFS},
        "peak_joint_torque_Nm_per_kg": {j: _finite(peak[list(d)].max() / mass)
                                        for j, d in JOINT_DOFS},
        "peak_lumbar_torque_Nm": _finite(np.nanmax(np.abs(result.lumbar_torque))),
    }
    fz = result.foot_forces[..., 2]
    grf = {FEET[0]: np.nanmax(fz[:, 0]), FEET[1]: np.nanmax(fz[:, 1]),
           "total": np.nanmax(fz.sum(axis=1))}
    out["peak_vertical_grf_N"] = {k: _finite(v) for k, v in grf.items()}
    out["peak_vertical_grf_bw"] = {k: _finite(v / (mass * G)) for k, v in grf.items()}
    out["e_lv_N2m2"] = _finite(result.e_lv)
    tl = result.lumbar_torque
    out["e_lv_integral_N2m2s"] = _finite(lumbar_effort(tl, result.fps, kind="integral")) \
        if np.isfinite(tl).all() else None
    try:
        out["lifts"] = len(segment_lifts(result))
    except (InvalidValueError, UnknownJointError):
        out["lifts"] = 0
    out["knn_distance"] = _finite(result.knn_distance)
    out["reprojection_px"] = _finite(result.reprojection_px)
    if result.camera is not None:
        r = np.asarray(result.camera.residual_px, dtype=float)
        out["camera_model"] = result.camera.model
        out["camera_residual_px"] = _finite(np.nanmedian(r)) if np.isfinite(r).any() else None
    out["bone_length_std_m"] = {
        "final": _finite(bone_length_stats(result.positions, result.joints)["mean_std_m"]),
        "nrsfm": _finite(bone_length_stats(result.nrsfm_positions,
                                           result.joints)["mean_std_m"])}
    if all(p in result.joints for p in FOOT_POINTS):
        out["foot_penetration_max_m"] = foot_penetration(result.positions,
                                                         result.joints)["max_m"]
    return out
