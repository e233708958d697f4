"""Skin markers -> canonical joint centres: marker data, marker sets and joint-centre rules.

Marker-based motion capture (TRC, C3D) records points on the skin, not joint centres.  This module
turns marker trajectories into the canonical joints of :mod:`core.skeleton` with published or
documented geometric rules; ``docs/marker_rules.md`` lists every rule with its reference.

Pipeline
--------
1. A reader builds a :class:`MarkerData`: marker names and ``(F, M, 3)`` positions in metres,
   right-handed, Z up, NaN where a marker is not visible (a gap).
2. :func:`detect_marker_set` recognises the marker set from the names (:data:`MARKER_SETS`), which
   maps the file's names onto anatomical *roles* (``r_asis``, ``l_knee_lat``, ``c7``...).
3. :func:`compute_joint_centres` applies one rule per canonical joint, chosen **once per file**
   from the roles present (never mixed frame by frame, so a joint keeps one anatomical meaning
   through a clip).  A role counts as present when its marker has at least one finite sample.
   Where a marker has a gap, the joints that use it are NaN in those frames.
4. With a static (standing) trial, joints the dynamic trial cannot locate anatomically (no
   epicondyle / malleolus markers, or only a lateral one) are reconstructed from the static trial
   by the calibrated anatomical system technique (CAST, Cappozzo et al. 1995): the joint centre
   is expressed in the frame of a rigid cluster of segment markers and carried into every dynamic
   frame by a least-squares rigid fit (Söderkvist & Wedin 1993).
5. :func:`markers_to_motion` packs the result in a :class:`core.types.Motion3D`; joints that no
   rule can give are listed in ``missing``.

All geometry here is numpy only.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from ..errors import InvalidValueError, ShapeError, UnknownJointError
from ..skeleton import JOINTS
from ..types import Event, ForcePlate, Motion3D

__all__ = [
    "MarkerData", "MarkerSet", "MARKER_SETS", "DEFAULT_WIDTHS", "JointCentres",
    "detect_marker_set", "get_marker_set", "compute_joint_centres", "markers_to_motion",
    "hip_centres_harrington", "pelvis_frame", "lumbar_centre_reed", "neck_centre_reed",
    "shoulder_centre_rab", "rigid_fit", "static_mean",
]

#: Default medial-lateral marker-centre distances (m) used when only the lateral marker of a joint
#: exists and no static trial or explicit ``widths`` give the subject's own.  Typical adult values
#: measured between the lateral and medial marker centres in the static trials shipped in
#: ``sample_data/markers`` (knee 0.122 / 0.133 m, ankle 0.091 / 0.089 m, elbow 0.092 m).
DEFAULT_WIDTHS: Dict[str, float] = {"knee": 0.12, "ankle": 0.09, "elbow": 0.09}


# ---------------------------------------------------------------------------------------------
# Marker data
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MarkerData:
    """Marker trajectories of one trial.

    Attributes
    ----------
    names : tuple of str
        Marker names as the file writes them (unique).
    positions : ndarray, shape (F, M, 3)
        Positions in metres, right-handed, Z up; NaN where the marker is not visible.
    fps : float
        Frame rate in Hz.
    source : str
        The file the markers came from.
    time0 : float
        Time of frame 0 in seconds.
    """

    names: Tuple[str, ...]
    positions: np.ndarray
    fps: float
    source: str = ""
    time0: float = 0.0

    def __post_init__(self) -> None:
        src = self.source or None
        pos = np.asarray(self.positions, dtype=float)
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise ShapeError(f"marker positions must have shape (F, M, 3), got {pos.shape}",
                             path=src)
        names = tuple(str(n) for n in self.names)
        if len(names) != pos.shape[1]:
            raise ShapeError(f"{len(names)} marker names for {pos.shape[1]} markers", path=src)
        seen = set()
        for n in names:
            if n in seen:
                raise UnknownJointError("duplicate marker name", path=src, joint=n)
            seen.add(n)
        if np.isinf(pos).any():
            f, m = np.argwhere(np.isinf(pos).any(axis=2))[0]
            raise InvalidValueError("infinite marker coordinate", path=src, frame=int(f),
                                    joint=names[m])
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise InvalidValueError(f"fps must be positive, got {self.fps}", path=src)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "time0", float(self.time0))

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_markers(self) -> int:
        return self.positions.shape[1]

    @property
    def time(self) -> np.ndarray:
        return self.time0 + np.arange(self.n_frames) / self.fps

    def marker(self, name: str) -> np.ndarray:
        """(F, 3) trajectory of one marker (exact name)."""
        try:
            return self.positions[:, self.names.index(name)]
        except ValueError:
            raise UnknownJointError("marker not in this file", path=self.source or None,
                                    joint=name) from None

    def frames(self, start: int, stop: int) -> "MarkerData":
        """Frames ``start:stop`` (``time0`` shifts accordingly)."""
        start = range(self.n_frames)[start] if start < 0 else start
        return MarkerData(self.names, self.positions[start:stop], self.fps, self.source,
                          self.time0 + start / self.fps)


def _canon(name: str) -> str:
    """Name used for matching: subject prefix (``Subject:``) stripped, case folded."""
    return name.split(":")[-1].strip().casefold()


def static_mean(markers: MarkerData) -> MarkerData:
    """One-frame :class:`MarkerData` of the per-marker mean over the finite samples."""
    pos = markers.positions
    ok = np.isfinite(pos)
    n = ok.sum(axis=0)
    s = np.where(ok, pos, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, s / np.maximum(n, 1), np.nan)
    return MarkerData(markers.names, mean[None], markers.fps, markers.source, markers.time0)


# ---------------------------------------------------------------------------------------------
# Marker sets
# ---------------------------------------------------------------------------------------------
#: Anatomical roles a marker set may fill (``r_`` / ``l_`` versions of the paired ones).
PAIRED_ROLES = (
    "asis", "psis", "knee_lat", "knee_med", "ank_lat", "ank_med", "heel", "mt1", "mt5",
    "toe_mt", "toe_tip", "acromion", "elb_lat", "elb_med", "wrist_rad", "wrist_uln", "wrist",
    "clav", "temple", "ear",
)
MIDLINE_ROLES = ("sacrum", "c7", "ij", "px", "t8", "head_top")
HEAD_ROLES = ("head_lf", "head_rf", "head_lb", "head_rb")
ROLES: Tuple[str, ...] = tuple(f"{s}_{r}" for r in PAIRED_ROLES for s in "rl") + \
    MIDLINE_ROLES + HEAD_ROLES + tuple(f"kp:{j}" for j in JOINTS) + \
    ("kp:mid_hip", "kp:r_big_toe", "kp:l_big_toe", "kp:r_ear", "kp:l_ear", "kp:nose")


@dataclass(frozen=True)
class MarkerSet:
    """How one marker-set convention names the anatomical landmarks.

    Attributes
    ----------
    name : str
        Key in :data:`MARKER_SETS` (what ``marker_set=`` accepts).
    description : str
        Where the set is used (one line).
    roles : mapping of str to tuple of str
        Role (see :data:`ROLES`) -> candidate marker names, first present wins.  Matching ignores
        case and a ``Subject:`` prefix.  Roles ``kp:<joint>`` are keypoints taken as the joint
        itself (keypoint "marker" sets such as OpenPose names triangulated by Pose2Sim).
    clusters : mapping of str to tuple of str
        Segment (``pelvis``, ``r_thigh``, ``r_shank``, ``r_foot``, ``r_upper_arm``,
        ``r_forearm``...) -> markers rigidly attached to it, used by the static-trial (CAST)
        reconstruction.
    """

    name: str
    description: str
    roles: Mapping[str, Tuple[str, ...]]
    clusters: Mapping[str, Tuple[str, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        bad = [r for r in self.roles if r not in ROLES]
        if bad:
            raise UnknownJointError(f"marker set {self.name!r}: unknown roles {bad}")

    def all_names(self) -> Tuple[str, ...]:
        names: List[str] = []
        for cands in list(self.roles.values()) + list(self.clusters.values()):
            for n in cands:
                if _canon(n) not in {_canon(x) for x in names}:
                    names.append(n)
        return tuple(names)


def _pairs(table: Mapping[str, Tuple[str, str]]) -> Dict[str, Tuple[str, ...]]:
    """{role: (right_name, left_name)} -> {"r_role": (right,), "l_role": (left,)}."""
    out: Dict[str, Tuple[str, ...]] = {}
    for role, (rname, lname) in table.items():
        out[f"r_{role}"] = (rname,) if isinstance(rname, str) else tuple(rname)
        out[f"l_{role}"] = (lname,) if isinstance(lname, str) else tuple(lname)
    return out


def _sided(template: Sequence[str], r: str, l: str) -> Dict[str, Tuple[str, ...]]:
    return {"r": tuple(t.format(S=r) for t in template),
            "l": tuple(t.format(S=l) for t in template)}


def _clusters(table: Mapping[str, Sequence[str]], r: str = "R", l: str = "L",
              midline: Optional[Mapping[str, Sequence[str]]] = None) -> Dict[str, Tuple[str, ...]]:
    out: Dict[str, Tuple[str, ...]] = {k: tuple(v) for k, v in (midline or {}).items()}
    for seg, template in table.items():
        sides = _sided(template, r, l)
        out[f"r_{seg}"] = sides["r"]
        out[f"l_{seg}"] = sides["l"]
    return out


_GAIT2354 = MarkerSet(
    name="opensim_gait2354",
    description="OpenSim Gait2354 / Gait2392 example gait marker set (subject01 trials)",
    roles={
        **_pairs({
            "asis": ("R.ASIS", "L.ASIS"),
            "knee_lat": ("R.Knee.Lat", "L.Knee.Lat"), "knee_med": ("R.Knee.Med", "L.Knee.Med"),
            "ank_lat": ("R.Ankle.Lat", "L.Ankle.Lat"), "ank_med": ("R.Ankle.Med", "L.Ankle.Med"),
            "heel": ("R.Heel", "L.Heel"),
            "mt1": ("R.Toe.Med", "L.Toe.Med"), "mt5": ("R.Toe.Lat", "L.Toe.Lat"),
            "toe_tip": ("R.Toe.Tip", "L.Toe.Tip"),
            "acromion": ("R.Acromium", "L.Acromium"),
            "elb_lat": ("R.Elbow", "L.Elbow"),
            "wrist_rad": ("R.Wrist.Lat", "L.Wrist.Lat"),
            "wrist_uln": ("R.Wrist.Med", "L.Wrist.Med"),
            "temple": ("R.Temple", "L.Temple"),
        }),
        "sacrum": ("V.Sacral",),
        "head_top": ("Top.Head",),
    },
    clusters=_clusters({
        "thigh": ("{S}.Thigh.Upper", "{S}.Thigh.Front", "{S}.Thigh.Rear"),
        "shank": ("{S}.Shank.Upper", "{S}.Shank.Front", "{S}.Shank.Rear"),
        "foot": ("{S}.Heel", "{S}.Midfoot.Sup", "{S}.Midfoot.Lat", "{S}.Toe.Tip", "{S}.Toe.Lat",
                 "{S}.Toe.Med"),
        "upper_arm": ("{S}.Bicep", "{S}.Elbow"),
        "forearm": ("{S}.Wrist.Med", "{S}.Wrist.Lat"),
    }, midline={"pelvis": ("R.ASIS", "L.ASIS", "V.Sacral")}),
)

_RAJAGOPAL = MarkerSet(
    name="opensim_rajagopal",
    description="OpenSim Rajagopal 2015 full-body model experimental marker set",
    roles={
        **_pairs({
            "asis": ("R.ASIS", "L.ASIS"), "psis": ("R.PSIS", "L.PSIS"),
            "knee_lat": ("R.Knee", "L.Knee"), "knee_med": ("R.MKnee", "L.MKnee"),
            "ank_lat": ("R.Ankle", "L.Ankle"), "ank_med": ("R.MAnkle", "L.MAnkle"),
            "heel": ("R.Heel", "L.Heel"), "mt5": ("R.MT5", "L.MT5"),
            "toe_tip": ("R.Toe", "L.Toe"),
            "acromion": ("R.Shoulder", "L.Shoulder"),
            "elb_lat": ("R.Elbow", "L.Elbow"), "elb_med": ("R.MElbow", "L.MElbow"),
            "wrist": ("R.Wrist", "L.Wrist"),
            "clav": ("R.Clavicle", "L.Clavicle"),
        }),
        "sacrum": ("S2",),
    },
    clusters={
        "pelvis": ("R.ASIS", "L.ASIS", "R.PSIS", "L.PSIS", "S2"),
        "r_thigh": ("R.TH1", "R.TH2", "R.TH3"), "l_thigh": ("L.TH1", "L.TH2", "L.TH3", "L.TH4"),
        "r_shank": ("R.SH1", "R.SH2", "R.SH3", "R.SH4"), "l_shank": ("L.SH1", "L.SH2", "L.SH3"),
        "r_foot": ("R.Heel", "R.MT5", "R.Toe"), "l_foot": ("L.Heel", "L.MT5", "L.Toe"),
        "r_upper_arm": ("R.Biceps", "R.Elbow"), "l_upper_arm": ("L.Biceps", "L.Elbow"),
        "r_forearm": ("R.Forearm", "R.Wrist"), "l_forearm": ("L.Forearm", "L.Wrist"),
    },
)

_QUALISYS = MarkerSet(
    name="qualisys_isb",
    description="Qualisys full-body set with ISB landmark names (ezc3d-testFiles Qualisys.c3d)",
    roles={
        **_pairs({
            "asis": ("R_IAS", "L_IAS"), "psis": ("R_IPS", "L_IPS"),
            "knee_lat": ("R_FLE", "L_FLE"), "knee_med": ("R_FME", "L_FME"),
            "ank_lat": ("R_FAL", "L_FAL"), "ank_med": ("R_TAM", "L_TAM"),
            "heel": ("R_FCC", "L_FCC"), "mt1": ("R_FM1", "L_FM1"), "mt5": ("R_FM5", "L_FM5"),
            "acromion": ("R_SAJ", "L_SAJ"),
            "elb_lat": ("R_HLE", "L_HLE"), "elb_med": ("R_HME", "L_HME"),
            "wrist_rad": ("R_RSP", "L_RSP"), "wrist_uln": ("R_UHE", "L_UHE"),
        }),
        "c7": ("CV7",), "ij": ("SNJ",), "px": ("SXS",), "t8": ("TV8",),
        "head_lf": ("L_HDF",), "head_rf": ("R_HDF",), "head_lb": ("L_HDB",), "head_rb": ("R_HDB",),
    },
    clusters=_clusters({
        "thigh": ("{S}_FTC", "{S}_WAND1", "{S}_FLE", "{S}_FME"),
        "shank": ("{S}_FAX", "{S}_TTC", "{S}_WAND2", "{S}_FAL", "{S}_TAM"),
        "foot": ("{S}_FCC", "{S}_FM1", "{S}_FM5"),
        "upper_arm": ("{S}_WAND3", "{S}_HLE", "{S}_HME"),
        "forearm": ("{S}_WAND4", "{S}_RSP", "{S}_UHE"),
    }, midline={"pelvis": ("L_IAS", "L_IPS", "R_IPS", "R_IAS")}),
)

_BMC = MarkerSet(
    name="bmc_gait",
    description="BMClab BMC_Gait.c3d (Plug-in-Gait-like; names from POINT:DESCRIPTIONS)",
    roles={
        **_pairs({
            "asis": ("R.ASIS", "L.ASIS"),
            "knee_lat": ("R.Knee", "L.Knee"), "knee_med": ("R.Knee.Medial", "L.Knee.Medial"),
            "ank_lat": ("R.Ankle", "L.Ankle"), "ank_med": ("R.Ankle.Medial", "L.Ankle.Medial"),
            "heel": ("R.Heel", "L.Heel"), "toe_mt": ("R.Toe", "L.Toe"),
            "mt1": ("R.Foot.Medial", "L.Foot.Medial"), "mt5": ("R.Foot.Lateral", "L.Foot.Lateral"),
            "acromion": ("R.Shoulder", "L.Shoulder"),
            "elb_lat": ("R.Elbow", "L.Elbow"), "wrist": ("R.Wrist", "L.Wrist"),
        }),
        "sacrum": ("V.Sacral",), "c7": ("C7",), "ij": ("IJ",), "px": ("PX",),
    },
    clusters=_clusters({
        "thigh": ("{S}.Thigh", "{S}.Knee", "{S}.Knee.Medial"),
        "shank": ("{S}.Shank", "{S}.Ankle", "{S}.Ankle.Medial"),
        "foot": ("{S}.Heel", "{S}.Toe", "{S}.Foot.Medial", "{S}.Foot.Lateral"),
    }, midline={"pelvis": ("R.ASIS", "L.ASIS", "V.Sacral")}),
)

_PLUGIN_GAIT = MarkerSet(
    name="plugin_gait",
    description="Vicon Plug-in Gait labels (RASI, LKNE, RHEE, C7, CLAV, LFHD...)",
    roles={
        **_pairs({
            "asis": ("RASI", "LASI"), "psis": ("RPSI", "LPSI"),
            "knee_lat": ("RKNE", "LKNE"),
            "ank_lat": ("RANK", "LANK"), "ank_med": ("RMED", "LMED"),
            "heel": ("RHEE", "LHEE"), "toe_mt": ("RTOE", "LTOE"),
            "acromion": ("RSHO", "LSHO"), "elb_lat": ("RELB", "LELB"),
            "wrist_rad": ("RWRA", "LWRA"), "wrist_uln": ("RWRB", "LWRB"),
        }),
        "sacrum": ("SACR",), "c7": ("C7",), "ij": ("CLAV",), "px": ("STRN",), "t8": ("T10",),
        "head_lf": ("LFHD",), "head_rf": ("RFHD",), "head_lb": ("LBHD",), "head_rb": ("RBHD",),
    },
    clusters={"pelvis": ("RASI", "LASI", "RPSI", "LPSI", "SACR"),
              "r_thigh": ("RTHI", "RKNE"), "l_thigh": ("LTHI", "LKNE"),
              "r_shank": ("RTIB", "RANK"), "l_shank": ("LTIB", "LANK")},
)

_S2M_UPPER = MarkerSet(
    name="pyomeca_upper",
    description="pyomeca / S2M upper-body set (markers_analogs.c3d: trunk and right arm)",
    roles={
        **_pairs({"asis": ("ASISr", "ASISl"), "psis": ("PSISr", "PSISl")}),
        # the set instruments the right arm only
        "r_acromion": ("ACRO_tip",), "r_elb_lat": ("EPICl",), "r_elb_med": ("EPICm",),
        "r_wrist_rad": ("STYLr",), "r_wrist_uln": ("STYLu",),
        "c7": ("T1",), "ij": ("STER",), "px": ("XIPH",), "t8": ("T10",),
    },
)

_OPENPOSE = MarkerSet(
    name="openpose",
    description="OpenPose / HALPE keypoint names as 3D 'markers' (Pose2Sim pose-3d TRC files)",
    roles={
        "kp:mid_hip": ("MidHip", "Hip"),
        "kp:neck": ("Neck",), "kp:head": ("Head",), "kp:nose": ("Nose",),
        "kp:r_ear": ("REar",), "kp:l_ear": ("LEar",),
        **{f"kp:{s}_{p}": (f"{S}{P}",) for s, S in (("r", "R"), ("l", "L"))
           for p, P in (("shoulder", "Shoulder"), ("elbow", "Elbow"), ("wrist", "Wrist"),
                        ("hip", "Hip"), ("knee", "Knee"), ("ankle", "Ankle"),
                        ("heel", "Heel"))},
        "kp:r_big_toe": ("RBigToe",), "kp:l_big_toe": ("LBigToe",),
    },
)

#: Known marker sets, in the order auto-detection breaks ties.
MARKER_SETS: Dict[str, MarkerSet] = {
    s.name: s for s in (_GAIT2354, _RAJAGOPAL, _QUALISYS, _BMC, _PLUGIN_GAIT, _S2M_UPPER,
                        _OPENPOSE)
}


def get_marker_set(marker_set: Union[str, MarkerSet]) -> MarkerSet:
    """The :class:`MarkerSet` named ``marker_set`` (or ``marker_set`` itself)."""
    if isinstance(marker_set, MarkerSet):
        return marker_set
    try:
        return MARKER_SETS[str(marker_set)]
    except KeyError:
        raise UnknownJointError(
            f"unknown marker set {marker_set!r}; known: 'auto', {', '.join(MARKER_SETS)}"
        ) from None


def detect_marker_set(names: Iterable[str], *, source: Optional[str] = None) -> MarkerSet:
    """Recognise the marker set from marker names.

    Each known set scores ``hits * hits / n_names``: the number of its marker names (roles and
    clusters, case and ``Subject:`` prefix ignored) found in ``names``, weighted by the fraction
    of the set they cover, so a file matching many names of a set and most of a small set both
    score well.  The best set wins if at least 4 of its names match.

    Raises
    ------
    UnknownJointError
        When no known set matches.
    """
    names = list(names)
    have = {_canon(n) for n in names}
    best, best_score, best_hits = None, 0.0, 0
    for mset in MARKER_SETS.values():
        all_names = {_canon(n) for n in mset.all_names()}
        hits = len(all_names & have)
        score = hits * hits / len(all_names)
        if score > best_score + 1e-12:
            best, best_score, best_hits = mset, score, hits
    if best is None or best_hits < 4:
        sample = ", ".join(sorted(names)[:12]) if names else "(none)"
        raise UnknownJointError(
            f"no known marker set matches these marker names ({sample}...); pass "
            f"marker_set= one of {', '.join(MARKER_SETS)} or a core.io.markers.MarkerSet",
            path=source)
    return best


# ---------------------------------------------------------------------------------------------
# Geometry helpers (all (F, 3) arrays; NaN propagates)
# ---------------------------------------------------------------------------------------------
def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 1e-12, v / n, np.nan)


def _orth(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Unit component of ``v`` orthogonal to the unit vector ``axis``."""
    return _unit(v - np.sum(v * axis, axis=-1, keepdims=True) * axis)


def _mid(*points: np.ndarray) -> np.ndarray:
    return np.mean(np.stack(points), axis=0)


def _median_norm(v: np.ndarray) -> float:
    n = np.linalg.norm(v, axis=-1)
    n = n[np.isfinite(n)]
    return float(np.median(n)) if n.size else float("nan")


def pelvis_frame(r_asis: np.ndarray, l_asis: np.ndarray,
                 mid_psis: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """ISB pelvis frame (Wu et al. 2002) from the ASIS and the PSIS midpoint (or sacrum).

    Returns
    -------
    origin : ndarray, shape (F, 3)
        Midpoint of the two ASIS.
    axes : ndarray, shape (F, 3, 3)
        Columns x (anterior, in the ASIS-PSIS plane), y (superior), z (right, L -> R ASIS).
    """
    origin = _mid(r_asis, l_asis)
    z = _unit(r_asis - l_asis)
    x = _orth(origin - mid_psis, z)
    y = np.cross(z, x)
    return origin, np.stack([x, y, z], axis=-1)


def hip_centres_harrington(r_asis: np.ndarray, l_asis: np.ndarray, mid_psis: np.ndarray,
                           *, pelvic_width: Optional[float] = None,
                           pelvic_depth: Optional[float] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Hip joint centres by Harrington et al. (2007), pelvic width and depth version.

    In the ISB pelvis frame (:func:`pelvis_frame`, origin at the ASIS midpoint), in millimetres::

        x = -0.24 PD - 9.9        (anterior)
        y = -0.30 PW - 10.9       (superior)
        z = +-(0.33 PW + 7.3)     (right +, left -)

    with PW the inter-ASIS distance and PD the distance between the ASIS and PSIS midpoints.

    Parameters
    ----------
    r_asis, l_asis, mid_psis : ndarray, shape (F, 3)
        Right / left ASIS and the PSIS midpoint (or a sacral marker), metres.
    pelvic_width, pelvic_depth : float, optional
        PW and PD in metres; by default the medians over the frames (the pelvis is rigid).

    Returns
    -------
    r_hip, l_hip : ndarray, shape (F, 3)

    References
    ----------
    Harrington, Zavatsky, Lawson, Yuan, Theologis (2007). Prediction of the hip joint centre in
    adults, children, and patients with cerebral palsy based on magnetic resonance imaging.
    J Biomech 40(3):595-602, doi:10.1016/j.jbiomech.2006.02.003.
    """
    origin, axes = pelvis_frame(r_asis, l_asis, mid_psis)
    pw = _median_norm(r_asis - l_asis) if pelvic_width is None else float(pelvic_width)
    pd = _median_norm(origin - mid_psis) if pelvic_depth is None else float(pelvic_depth)
    pw_mm, pd_mm = pw * 1e3, pd * 1e3
    x = (-0.24 * pd_mm - 9.9) * 1e-3
    y = (-0.30 * pw_mm - 10.9) * 1e-3
    z = (0.33 * pw_mm + 7.3) * 1e-3
    r = origin + axes @ np.array([x, y, z])
    l = origin + axes @ np.array([x, y, -z])
    return r, l


def lumbar_centre_reed(r_asis: np.ndarray, l_asis: np.ndarray, mid_psis: np.ndarray,
                       *, pelvic_width: Optional[float] = None) -> np.ndarray:
    """L5/S1 joint centre: Reed, Manary & Schneider (1999) male coefficients.

    ``LJC = ASIS midpoint + PW (-0.264 x + 0.126 y)`` with x anterior, y superior.  Reed et al.
    define x normal to the anterior pelvic plane (ASIS + pubic symphysis); marker sets rarely
    carry the symphysis, so the coefficients are applied in the ISB frame (see
    ``docs/marker_rules.md`` for the approximation this makes).
    """
    origin, axes = pelvis_frame(r_asis, l_asis, mid_psis)
    pw = _median_norm(r_asis - l_asis) if pelvic_width is None else float(pelvic_width)
    return origin + axes @ np.array([-0.264 * pw, 0.126 * pw, 0.0])


def neck_centre_reed(c7: np.ndarray, ij: np.ndarray, up: np.ndarray) -> np.ndarray:
    """C7/T1 joint centre: Reed et al. (1999) male rule as tabulated by Dumas et al. (2007).

    From C7, at 8 deg above the C7 -> jugular-notch line, at 55 % of the C7-IJ distance (thorax
    depth, median over frames).  ``up`` is the trunk's superior direction (F, 3) that fixes
    which way "above" is.
    """
    tw = _median_norm(ij - c7)
    x = _unit(ij - c7)
    y = _orth(up, x)
    a = np.deg2rad(8.0)
    return c7 + 0.55 * tw * (np.cos(a) * x + np.sin(a) * y)


def shoulder_centre_rab(acromion: np.ndarray, up: np.ndarray, shoulder_width: float) -> np.ndarray:
    """Gleno-humeral centre: Rab, Petuskey & Bagley (2002) constant offset.

    17 % of the inter-acromion distance directly below the acromion marker along the trunk's
    vertical axis ``up`` (F, 3).
    """
    return acromion - 0.17 * shoulder_width * _unit(up)


def _medial_shift(lateral: np.ndarray, proximal: np.ndarray, right_axis: np.ndarray,
                  side: str, width: float) -> np.ndarray:
    """Lateral marker moved medially by half the joint width, perpendicular to the segment."""
    seg = _unit(proximal - lateral)
    medial = -right_axis if side == "r" else right_axis
    return lateral + 0.5 * width * _orth(medial, seg)


def rigid_fit(reference: np.ndarray, current: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid transform of a marker cluster, frame by frame.

    Söderkvist & Wedin (1993) / Kabsch: ``current_k ~ R @ reference_k + t`` over the markers
    visible in each frame (NaN rows are ignored; fewer than 3 visible -> NaN transform).

    Parameters
    ----------
    reference : ndarray, shape (K, 3)
    current : ndarray, shape (F, K, 3)

    Returns
    -------
    R : ndarray, shape (F, 3, 3)
    t : ndarray, shape (F, 3)
    """
    ref = np.asarray(reference, dtype=float)
    cur = np.asarray(current, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 3 or cur.ndim != 3 or cur.shape[1:] != ref.shape:
        raise ShapeError(f"rigid_fit needs (K, 3) and (F, K, 3), got {ref.shape}, {cur.shape}")
    w = (np.isfinite(cur).all(axis=2) & np.isfinite(ref).all(axis=1)[None]).astype(float)
    n = w.sum(axis=1)
    ref0 = np.where(np.isfinite(ref), ref, 0.0)
    cur0 = np.where(np.isfinite(cur), cur, 0.0)
    ns = np.maximum(n, 1.0)[:, None]
    cr = (w[:, :, None] * ref0[None]).sum(axis=1) / ns
    cc = (w[:, :, None] * cur0).sum(axis=1) / ns
    a = (ref0[None] - cr[:, None]) * w[:, :, None]
    b = (cur0 - cc[:, None]) * w[:, :, None]
    h = np.einsum("fki,fkj->fij", a, b)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("fji,fkj->fik", vt, u)))
    d = np.where(d == 0, 1.0, d)
    dm = np.zeros_like(h)
    dm[:, 0, 0] = 1.0
    dm[:, 1, 1] = 1.0
    dm[:, 2, 2] = d
    rot = np.einsum("fji,fjk,flk->fil", vt, dm, u)
    t = cc - np.einsum("fij,fj->fi", rot, cr)
    bad = n < 3
    rot[bad] = np.nan
    t[bad] = np.nan
    return rot, t


# ---------------------------------------------------------------------------------------------
# Joint-centre rules
# ---------------------------------------------------------------------------------------------
@dataclass
class JointCentres:
    """Result of :func:`compute_joint_centres`.

    Attributes
    ----------
    positions : dict of str to ndarray (F, 3)
        Canonical joint -> trajectory (metres, Z up), for the joints some rule could give.
    rules : dict of str to str
        Canonical joint -> the rule that produced it (for reports and tests).
    marker_set : str
        Name of the marker set used.
    approximate : tuple of str
        Joints given by a fallback rule (lateral marker shifted by a default width, midpoint of
        neighbours...), see ``docs/marker_rules.md``.
    """

    positions: Dict[str, np.ndarray]
    rules: Dict[str, str]
    marker_set: str
    approximate: Tuple[str, ...] = ()

    @property
    def missing(self) -> Tuple[str, ...]:
        return tuple(j for j in JOINTS if j not in self.positions)


def _resolve_roles(markers: MarkerData, mset: MarkerSet) -> Dict[str, np.ndarray]:
    """Role -> (F, 3) for the roles whose marker exists and has at least one finite sample."""
    index: Dict[str, int] = {}
    for i, n in enumerate(markers.names):
        key = _canon(n)
        if key in index:
            raise UnknownJointError(
                f"two markers match '{key}' once subject prefixes and case are ignored "
                f"('{markers.names[index[key]]}' and '{n}'); multi-subject files are not "
                "supported", path=markers.source or None, joint=n)
        index[key] = i
    out: Dict[str, np.ndarray] = {}
    for role, cands in mset.roles.items():
        for c in cands:
            i = index.get(_canon(c))
            if i is not None and np.isfinite(markers.positions[:, i]).all(axis=1).any():
                out[role] = markers.positions[:, i]
                break
    return out


def _cluster_indices(markers: MarkerData, names: Sequence[str]) -> Dict[str, int]:
    index = {_canon(n): i for i, n in enumerate(markers.names)}
    return {_canon(n): index[_canon(n)] for n in names if _canon(n) in index}


def _apply_rules(R: Dict[str, np.ndarray], widths: Mapping[str, float],
                 n_frames: int) -> Tuple[Dict[str, np.ndarray], Dict[str, str], List[str]]:
    """The rule engine: roles -> joints (see docs/marker_rules.md)."""
    J: Dict[str, np.ndarray] = {}
    how: Dict[str, str] = {}
    approx: List[str] = []

    def have(*roles: str) -> bool:
        return all(r in R for r in roles)

    def put(joint: str, value: np.ndarray, rule: str, approximate: bool = False) -> None:
        J[joint] = value
        how[joint] = rule
        if approximate:
            approx.append(joint)

    # --- pelvis: hip centres, pelvis, lumbar ---------------------------------------------
    posterior = None
    if have("r_psis", "l_psis"):
        posterior, post_rule = _mid(R["r_psis"], R["l_psis"]), "PSIS midpoint"
    elif have("sacrum"):
        posterior, post_rule = R["sacrum"], "sacral marker as PSIS midpoint"
    right_axis = None
    if have("r_asis", "l_asis"):
        right_axis = _unit(R["r_asis"] - R["l_asis"])
        if posterior is not None:
            r_hip, l_hip = hip_centres_harrington(R["r_asis"], R["l_asis"], posterior)
            put("r_hip", r_hip, f"Harrington 2007 (ASIS, {post_rule})")
            put("l_hip", l_hip, f"Harrington 2007 (ASIS, {post_rule})")
            put("lumbar", lumbar_centre_reed(R["r_asis"], R["l_asis"], posterior),
                f"Reed 1999 L5/S1 in ISB pelvis frame ({post_rule})")
    for s in "rl":
        if f"{s}_hip" not in J and have(f"kp:{s}_hip"):
            put(f"{s}_hip", R[f"kp:{s}_hip"], "keypoint")
    if have("kp:pelvis"):
        put("pelvis", R["kp:pelvis"], "keypoint")
    elif have("kp:mid_hip"):
        put("pelvis", R["kp:mid_hip"], "keypoint (mid-hip)")
    elif "r_hip" in J and "l_hip" in J:
        put("pelvis", _mid(J["r_hip"], J["l_hip"]), "midpoint of hip centres")
    if "lumbar" not in J and have("kp:lumbar"):
        put("lumbar", R["kp:lumbar"], "keypoint")
    low_ref = J.get("pelvis")
    if low_ref is None and have("r_asis", "l_asis"):
        low_ref = _mid(R["r_asis"], R["l_asis"])

    # --- trunk: reference up axis, neck, thorax, head -----------------------------------------
    ij = R.get("ij")
    ij_rule = "jugular notch"
    if ij is None and have("r_clav", "l_clav"):
        ij, ij_rule = _mid(R["r_clav"], R["l_clav"]), "clavicle-marker midpoint as jugular notch"
    top_ref = None
    if have("r_acromion", "l_acromion"):
        top_ref = _mid(R["r_acromion"], R["l_acromion"])
    elif "c7" in R and ij is not None:
        top_ref = _mid(R["c7"], ij)
    elif "c7" in R:
        top_ref = R["c7"]
    if top_ref is not None and low_ref is not None:
        up = _unit(top_ref - low_ref)
        up_rule = "trunk axis"
    else:
        up = np.tile([0.0, 0.0, 1.0], (n_frames, 1))
        up_rule = "global Z"

    if have("kp:neck"):
        put("neck", R["kp:neck"], "keypoint")
    elif "c7" in R and ij is not None:
        put("neck", neck_centre_reed(R["c7"], ij, up),
            f"Reed 1999 / Dumas 2007 C7/T1 (C7, {ij_rule}, {up_rule})")
    elif have("r_acromion", "l_acromion"):
        put("neck", _mid(R["r_acromion"], R["l_acromion"]), "midpoint of acromion markers",
            approximate=True)
    elif have("kp:r_shoulder", "kp:l_shoulder"):
        put("neck", _mid(R["kp:r_shoulder"], R["kp:l_shoulder"]), "midpoint of shoulders",
            approximate=True)

    if have("kp:thorax"):
        put("thorax", R["kp:thorax"], "keypoint")
    elif have("t8", "px"):
        put("thorax", _mid(R["t8"], R["px"]), "midpoint of T8 (T10) and xiphoid")
    elif "lumbar" in J and "neck" in J:
        put("thorax", _mid(J["lumbar"], J["neck"]), "midpoint of lumbar and neck",
            approximate=True)

    head_markers = [R[r] for r in HEAD_ROLES if r in R]
    if have("kp:head"):
        put("head", R["kp:head"], "keypoint")
    elif len(head_markers) >= 3:
        put("head", np.mean(np.stack(head_markers), axis=0),
            f"centroid of {len(head_markers)} head markers")
    elif have("r_temple", "l_temple"):
        put("head", _mid(R["r_temple"], R["l_temple"]), "midpoint of temple markers",
            approximate=True)
    elif have("kp:r_ear", "kp:l_ear"):
        put("head", _mid(R["kp:r_ear"], R["kp:l_ear"]), "midpoint of ears")
    elif have("kp:nose"):
        put("head", R["kp:nose"], "keypoint (nose)", approximate=True)

    # --- arms ------------------------------------------------------------------------------
    if have("r_acromion", "l_acromion"):
        shoulder_width = _median_norm(R["r_acromion"] - R["l_acromion"])
        arm_right_axis = _unit(R["r_acromion"] - R["l_acromion"])
        sw_rule = "inter-acromion distance"
    else:
        shoulder_width, arm_right_axis, sw_rule = float("nan"), right_axis, ""
    for s in "rl":
        acr = R.get(f"{s}_acromion")
        if have(f"kp:{s}_shoulder"):
            put(f"{s}_shoulder", R[f"kp:{s}_shoulder"], "keypoint")
        elif acr is not None:
            sw, rule = shoulder_width, sw_rule
            if not np.isfinite(sw) and "neck" in J:
                sw, rule = 2.0 * _median_norm(acr - J["neck"]), "2 x acromion-neck distance"
            if np.isfinite(sw):
                put(f"{s}_shoulder", shoulder_centre_rab(acr, up, sw),
                    f"Rab 2002 (17 % of {rule} below acromion, {up_rule})",
                    approximate=rule != sw_rule or up_rule != "trunk axis")
        if have(f"kp:{s}_elbow"):
            put(f"{s}_elbow", R[f"kp:{s}_elbow"], "keypoint")
        elif have(f"{s}_elb_lat", f"{s}_elb_med"):
            put(f"{s}_elbow", _mid(R[f"{s}_elb_lat"], R[f"{s}_elb_med"]),
                "midpoint of humeral epicondyles")
        elif have(f"{s}_elb_lat") and f"{s}_shoulder" in J and arm_right_axis is not None:
            put(f"{s}_elbow", _medial_shift(R[f"{s}_elb_lat"], J[f"{s}_shoulder"],
                                            arm_right_axis, s, widths["elbow"]),
                f"lateral epicondyle shifted medially by {widths['elbow'] / 2:.3f} m",
                approximate=True)
        if have(f"kp:{s}_wrist"):
            put(f"{s}_wrist", R[f"kp:{s}_wrist"], "keypoint")
        elif have(f"{s}_wrist_rad", f"{s}_wrist_uln"):
            put(f"{s}_wrist", _mid(R[f"{s}_wrist_rad"], R[f"{s}_wrist_uln"]),
                "midpoint of radial and ulnar styloids")
        elif have(f"{s}_wrist"):
            put(f"{s}_wrist", R[f"{s}_wrist"], "single wrist marker", approximate=True)

    # --- legs ------------------------------------------------------------------------------
    for s in "rl":
        if have(f"kp:{s}_knee"):
            put(f"{s}_knee", R[f"kp:{s}_knee"], "keypoint")
        elif have(f"{s}_knee_lat", f"{s}_knee_med"):
            put(f"{s}_knee", _mid(R[f"{s}_knee_lat"], R[f"{s}_knee_med"]),
                "midpoint of femoral epicondyles")
        elif have(f"{s}_knee_lat") and f"{s}_hip" in J and right_axis is not None:
            put(f"{s}_knee", _medial_shift(R[f"{s}_knee_lat"], J[f"{s}_hip"], right_axis, s,
                                           widths["knee"]),
                f"lateral epicondyle shifted medially by {widths['knee'] / 2:.3f} m",
                approximate=True)
        if have(f"kp:{s}_ankle"):
            put(f"{s}_ankle", R[f"kp:{s}_ankle"], "keypoint")
        elif have(f"{s}_ank_lat", f"{s}_ank_med"):
            put(f"{s}_ankle", _mid(R[f"{s}_ank_lat"], R[f"{s}_ank_med"]), "midpoint of malleoli")
        elif have(f"{s}_ank_lat") and f"{s}_knee" in J and right_axis is not None:
            put(f"{s}_ankle", _medial_shift(R[f"{s}_ank_lat"], J[f"{s}_knee"], right_axis, s,
                                            widths["ankle"]),
                f"lateral malleolus shifted medially by {widths['ankle'] / 2:.3f} m",
                approximate=True)
        if have(f"kp:{s}_heel"):
            put(f"{s}_heel", R[f"kp:{s}_heel"], "keypoint")
        elif have(f"{s}_heel"):
            put(f"{s}_heel", R[f"{s}_heel"], "heel (calcaneus) marker")
        if have(f"kp:{s}_toe"):
            put(f"{s}_toe", R[f"kp:{s}_toe"], "keypoint")
        elif have(f"kp:{s}_big_toe"):
            put(f"{s}_toe", R[f"kp:{s}_big_toe"], "keypoint (big toe)")
        elif have(f"{s}_mt1", f"{s}_mt5"):
            put(f"{s}_toe", _mid(R[f"{s}_mt1"], R[f"{s}_mt5"]),
                "midpoint of 1st and 5th metatarsal heads")
        elif have(f"{s}_toe_mt"):
            put(f"{s}_toe", R[f"{s}_toe_mt"], "toe marker (2nd metatarsal head)")
        elif have(f"{s}_toe_tip", f"{s}_mt5"):
            put(f"{s}_toe", _mid(R[f"{s}_toe_tip"], R[f"{s}_mt5"]),
                "midpoint of toe-tip and 5th metatarsal markers", approximate=True)
    return J, how, approx


#: Joints the static trial may supply (CAST) and the segments whose clusters carry them, in
#: order of preference: the first cluster with 3 markers common to both trials is used, and the
#: next ones only fill the frames where it has fewer than 3 visible markers.  The knee rides on
#: the shank cluster (the thigh suffers the largest soft-tissue artefact): on the OpenSim walks
#: this keeps the shank length exactly constant and the thigh length within 3-5 mm (std), where
#: averaging the thigh and shank predictions gives 4-7 mm on both.
CAST_SEGMENTS: Dict[str, Tuple[str, ...]] = {
    **{f"{s}_knee": (f"{s}_shank", f"{s}_thigh") for s in "rl"},
    **{f"{s}_ankle": (f"{s}_shank", f"{s}_foot") for s in "rl"},
    **{f"{s}_elbow": (f"{s}_forearm", f"{s}_upper_arm") for s in "rl"},
    **{f"{s}_wrist": (f"{s}_forearm",) for s in "rl"},
    **{f"{s}_hip": ("pelvis",) for s in "rl"},
    **{f"{s}_heel": (f"{s}_foot",) for s in "rl"},
    **{f"{s}_toe": (f"{s}_foot",) for s in "rl"},
}


def _widths_from(static_roles: Dict[str, np.ndarray], widths: Dict[str, float]) -> Dict[str, float]:
    out = dict(widths)
    for key, lat, med in (("knee", "knee_lat", "knee_med"), ("ankle", "ank_lat", "ank_med"),
                          ("elbow", "elb_lat", "elb_med")):
        vals = [_median_norm(static_roles[f"{s}_{lat}"] - static_roles[f"{s}_{med}"])
                for s in "rl" if f"{s}_{lat}" in static_roles and f"{s}_{med}" in static_roles]
        vals = [v for v in vals if np.isfinite(v)]
        if vals:
            out[key] = float(np.mean(vals))
    return out


def compute_joint_centres(markers: MarkerData, marker_set: Union[str, MarkerSet] = "auto",
                          *, static: Optional[MarkerData] = None,
                          widths: Optional[Mapping[str, float]] = None) -> JointCentres:
    """Canonical joint centres from marker trajectories.

    Parameters
    ----------
    markers : MarkerData
        The (dynamic) trial.
    marker_set : str or MarkerSet
        ``"auto"`` (detect from the names), a key of :data:`MARKER_SETS`, or a custom set.
    static : MarkerData, optional
        A static standing trial of the same subject and marker set.  Joints the dynamic trial
        cannot locate anatomically are then reconstructed from it (CAST), and the subject's
        knee / ankle / elbow widths are measured from it.
    widths : mapping, optional
        ``{"knee": m, "ankle": m, "elbow": m}`` lateral-medial marker-centre distances used when
        only a lateral marker exists (defaults :data:`DEFAULT_WIDTHS`, or the static trial's).

    Returns
    -------
    JointCentres
    """
    if not isinstance(markers, MarkerData):
        raise ShapeError(f"markers must be a MarkerData, got {type(markers).__name__}")
    src = markers.source or None
    mset = detect_marker_set(markers.names, source=src) if marker_set == "auto" \
        else get_marker_set(marker_set)
    w = dict(DEFAULT_WIDTHS)
    static_roles: Dict[str, np.ndarray] = {}
    static_mean_md = None
    if static is not None:
        if not isinstance(static, MarkerData):
            raise ShapeError(f"static must be a MarkerData, got {type(static).__name__}")
        static_mean_md = static_mean(static)
        static_roles = _resolve_roles(static_mean_md, mset)
        w = _widths_from(static_roles, w)
    if widths is not None:
        for k, v in widths.items():
            if k not in DEFAULT_WIDTHS:
                raise InvalidValueError(f"unknown width {k!r}; expected one of "
                                        f"{', '.join(DEFAULT_WIDTHS)}", path=src)
            if not (np.isfinite(v) and 0 < v < 0.5):
                raise InvalidValueError(f"width {k!r} must be in (0, 0.5) m, got {v}", path=src)
            w[k] = float(v)

    roles = _resolve_roles(markers, mset)
    J, how, approx = _apply_rules(roles, w, markers.n_frames)

    if static_mean_md is not None:
        SJ, s_how, s_approx = _apply_rules(static_roles, w, 1)
        for joint, segs in CAST_SEGMENTS.items():
            if joint in J and joint not in approx:
                continue  # the dynamic trial locates it anatomically
            if joint not in SJ or joint in s_approx:
                continue  # the static trial cannot do better
            estimates, used = [], []
            for seg in segs:
                names = mset.clusters.get(seg, ())
                di = _cluster_indices(markers, names)
                si = _cluster_indices(static_mean_md, names)
                common = [k for k in di if k in si
                          and np.isfinite(static_mean_md.positions[0, si[k]]).all()]
                if len(common) < 3:
                    continue
                ref = static_mean_md.positions[0, [si[k] for k in common]]
                cur = markers.positions[:, [di[k] for k in common]]
                rot, t = rigid_fit(ref, cur)
                estimates.append(np.einsum("fij,j->fi", rot, SJ[joint][0]) + t)
                used.append(seg)
            if estimates:
                est = estimates[0].copy()
                for other in estimates[1:]:
                    gap = ~np.isfinite(est).all(axis=1)
                    est[gap] = other[gap]
                J[joint] = est
                how[joint] = f"CAST from static trial ({s_how[joint]}; clusters {', '.join(used)})"
                if joint in approx:
                    approx.remove(joint)

    # a joint that is NaN in every frame was not supplied
    for j in list(J):
        if not np.isfinite(J[j]).all(axis=1).any():
            del J[j]
            how.pop(j, None)
            if j in approx:
                approx.remove(j)
    ordered = {j: J[j] for j in JOINTS if j in J}
    return JointCentres(positions=ordered, rules={j: how[j] for j in ordered},
                        marker_set=mset.name, approximate=tuple(j for j in JOINTS if j in approx))


def markers_to_motion(markers: MarkerData, marker_set: Union[str, MarkerSet] = "auto", *,
                      static: Optional[MarkerData] = None,
                      widths: Optional[Mapping[str, float]] = None,
                      force_plates: Sequence[ForcePlate] = (),
                      events: Sequence[Event] = ()) -> Motion3D:
    """:func:`compute_joint_centres` packed into a :class:`core.types.Motion3D`.

    Raises
    ------
    UnknownJointError
        When no canonical joint can be computed from the markers.
    """
    jc = compute_joint_centres(markers, marker_set, static=static, widths=widths)
    if not jc.positions:
        raise UnknownJointError(
            f"no canonical joint can be computed from these markers (marker set "
            f"{jc.marker_set!r})", path=markers.source or None)
    joints = tuple(jc.positions)
    pos = np.stack([jc.positions[j] for j in joints], axis=1)
    return Motion3D(positions=pos, fps=markers.fps, joints=joints, source=markers.source,
                    force_plates=tuple(force_plates), events=tuple(events), time0=markers.time0)
