"""Keypoint layouts of 2D pose detectors and their mapping onto the canonical joints.

Every 2D reader first turns its file into arrays over *keypoints* (the detector's own points,
named with the vocabulary below), then calls :func:`keypoints_to_tracks`, which applies the one
mapping of this module and builds a :class:`core.types.Tracks2D`.

Keypoint vocabulary
-------------------
The canonical joint names of :data:`core.skeleton.JOINTS`, plus the detector points that have no
canonical joint of their own: ``nose``, ``l_eye``, ``r_eye``, ``l_ear``, ``r_ear``, ``mid_hip``,
``l_big_toe``, ``r_big_toe``, ``l_small_toe``, ``r_small_toe``.

Mapping rules (:data:`CANONICAL_RULES`; the first rule whose keypoints the layout has wins)
-----------------------------------------------------------------------------------------
* ``pelvis``: ``pelvis`` (a DeepLabCut/CSV part of that name); else ``mid_hip`` (OpenPose
  BODY_25 MidHip, HALPE Hip); else the midpoint of ``l_hip`` and ``r_hip``.
* ``lumbar``, ``thorax``: only parts of those names (no detector layout has them, so they are
  listed in ``missing``).
* ``neck``: ``neck`` (OpenPose / HALPE Neck); else the midpoint of the shoulders (COCO-17).
* ``head``: ``head`` (BODY_25B / HALPE Head); else the midpoint of the ears; else ``nose``.
* ``l/r_shoulder``, ``_elbow``, ``_wrist``, ``_hip``, ``_knee``, ``_ankle``, ``_heel``: the
  keypoint of the same name.
* ``l/r_toe``: ``l/r_big_toe`` (OpenPose BigToe); else a part named ``toe``.  The small toe is
  not used: the big toe is the more reliable detection.  Note that OpenPose's BigToe is the tip
  of the big toe, a few centimetres in front of the metatarsal heads of the canonical
  definition.

The rule is chosen **once per layout** and never mixed frame by frame (a head that switched
between the ears' midpoint and the nose would jump by several centimetres), so each canonical
joint keeps one anatomical meaning through a clip; where the chosen keypoints are not visible in a
frame the joint is invisible in that frame.  A midpoint is visible only where both of its
keypoints are, its confidence is the smaller of the two, and its coordinates are the mean of the
two (NaN if either is missing).

Visibility: a keypoint is visible where its coordinates are finite and its confidence is positive
and at least ``min_confidence``.  Below the threshold the detection is kept in ``xy`` but marked
invisible; a missing detection is NaN with confidence 0.
"""
from __future__ import annotations

import re
import warnings
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import InputFormatError, InvalidValueError, ShapeError, UnknownJointError
from ..skeleton import JOINTS
from ..types import Tracks2D

#: Detector points that are not canonical joints but may feed one.
EXTRA_KEYPOINTS: Tuple[str, ...] = (
    "nose", "l_eye", "r_eye", "l_ear", "r_ear", "mid_hip",
    "l_big_toe", "r_big_toe", "l_small_toe", "r_small_toe",
)

#: Every keypoint name a layout may use.
KEYPOINT_NAMES: Tuple[str, ...] = JOINTS + EXTRA_KEYPOINTS

# ---------------------------------------------------------------------------------------------
# Layouts: keypoint name of every index, as the detector writes them.
# ---------------------------------------------------------------------------------------------
_COCO17_BODY = (
    "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist",
    "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle",
)

#: Keypoint names of each supported layout, in the detector's index order.
LAYOUTS: Dict[str, Tuple[str, ...]] = {
    # OpenPose BODY_25 (the default OpenPose model).
    "BODY_25": (
        "nose", "neck", "r_shoulder", "r_elbow", "r_wrist", "l_shoulder", "l_elbow", "l_wrist",
        "mid_hip", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle",
        "r_eye", "l_eye", "r_ear", "l_ear",
        "l_big_toe", "l_small_toe", "l_heel", "r_big_toe", "r_small_toe", "r_heel",
    ),
    # OpenPose experimental BODY_25B (used by Pose2Sim's demo data).
    "BODY_25B": (
        "nose", "l_eye", "r_eye", "l_ear", "r_ear") + _COCO17_BODY + (
        "neck", "head",
        "l_big_toe", "l_small_toe", "l_heel", "r_big_toe", "r_small_toe", "r_heel",
    ),
    # OpenPose COCO model (18 points: COCO-17 reordered plus Neck).
    "COCO_18": (
        "nose", "neck", "r_shoulder", "r_elbow", "r_wrist", "l_shoulder", "l_elbow", "l_wrist",
        "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle",
        "r_eye", "l_eye", "r_ear", "l_ear",
    ),
    # MS-COCO keypoints (17), also what RTMPose/MMPose COCO models write in OpenPose-style JSON.
    "COCO_17": ("nose", "l_eye", "r_eye", "l_ear", "r_ear") + _COCO17_BODY,
    # AlphaPose / MMPose HALPE-26 (Pose2Sim's current default).
    "HALPE_26": (
        "nose", "l_eye", "r_eye", "l_ear", "r_ear") + _COCO17_BODY + (
        "head", "neck", "mid_hip",
        "l_big_toe", "r_big_toe", "l_small_toe", "r_small_toe", "l_heel", "r_heel",
    ),
}

#: Layouts that have a given number of keypoints (25 is ambiguous).
LAYOUTS_BY_COUNT: Dict[int, Tuple[str, ...]] = {}
for _name, _kps in LAYOUTS.items():
    LAYOUTS_BY_COUNT.setdefault(len(_kps), ())
    LAYOUTS_BY_COUNT[len(_kps)] += (_name,)
    assert len(set(_kps)) == len(_kps) and set(_kps) <= set(KEYPOINT_NAMES), _name

#: For every canonical joint, the candidate sources in order of preference: a keypoint name, or a
#: pair of keypoint names whose midpoint is taken.  See the module docstring.
CANONICAL_RULES: Dict[str, Tuple[object, ...]] = {
    "pelvis": ("pelvis", "mid_hip", ("l_hip", "r_hip")),
    "lumbar": ("lumbar",),
    "thorax": ("thorax",),
    "neck": ("neck", ("l_shoulder", "r_shoulder")),
    "head": ("head", ("l_ear", "r_ear"), "nose"),
    **{f"{s}_{p}": (f"{s}_{p}",) for s in "lr"
       for p in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle", "heel")},
    "l_toe": ("l_big_toe", "l_toe"),
    "r_toe": ("r_big_toe", "r_toe"),
}
assert set(CANONICAL_RULES) == set(JOINTS)


def canonical_sources(keypoints: Sequence[str]) -> Dict[str, object]:
    """Which rule supplies each canonical joint for a layout with ``keypoints``.

    Parameters
    ----------
    keypoints : sequence of str
        Keypoint names of the layout (from :data:`KEYPOINT_NAMES`).

    Returns
    -------
    dict
        Canonical joint -> a keypoint name or a (left, right) pair for a midpoint, in canonical
        order, for the joints the layout can supply (the others are the ``missing`` joints).
    """
    have = set(keypoints)
    out: Dict[str, object] = {}
    for joint in JOINTS:
        for rule in CANONICAL_RULES[joint]:
            if (isinstance(rule, tuple) and set(rule) <= have) or rule in have:
                out[joint] = rule
                break
    return out


def keypoints_to_tracks(
    xy: np.ndarray,
    confidence: np.ndarray,
    keypoints: Sequence[str],
    *,
    fps: float,
    image_size: Tuple[int, int] = (0, 0),
    source: str = "",
    min_confidence: float = 0.3,
) -> Tracks2D:
    """Map detector keypoints onto the canonical joints and build a :class:`Tracks2D`.

    Parameters
    ----------
    xy : ndarray, shape (F, K, 2)
        Pixel coordinates of the K keypoints; NaN where a detection is missing.
    confidence : ndarray, shape (F, K)
        Detection confidence (0 where missing).  Values above 1 are clipped to 1.
    keypoints : sequence of str, length K
        Keypoint names (see :data:`KEYPOINT_NAMES`); unknown names are an error.
    fps : float
        Frame rate in Hz.
    image_size : (int, int)
        (width, height) in pixels, (0, 0) when unknown.
    source : str
        File or folder the keypoints came from (used in messages and kept in the result).
    min_confidence : float
        Points with a smaller confidence are kept but marked invisible.

    Returns
    -------
    Tracks2D
        The canonical joints the layout can supply, in canonical order; the others in
        ``missing``.
    """
    src = source or None
    xy = np.asarray(xy, dtype=float)
    conf = np.asarray(confidence, dtype=float)
    keypoints = tuple(keypoints)
    if xy.ndim != 3 or xy.shape[2] != 2:
        raise ShapeError(f"keypoints must have shape (F, K, 2), got {xy.shape}", path=src)
    if conf.shape != xy.shape[:2]:
        raise ShapeError(f"confidence must have shape {xy.shape[:2]}, got {conf.shape}",
                         path=src)
    if len(keypoints) != xy.shape[1]:
        raise ShapeError(f"{len(keypoints)} keypoint names for {xy.shape[1]} keypoints",
                         path=src)
    seen = set()
    for k in keypoints:
        if k not in KEYPOINT_NAMES:
            raise UnknownJointError("not a known keypoint name", path=src, joint=k)
        if k in seen:
            raise UnknownJointError("duplicate keypoint", path=src, joint=k)
        seen.add(k)
    if not (np.isfinite(min_confidence) and 0.0 <= min_confidence <= 1.0):
        raise InvalidValueError(f"min_confidence must be in [0, 1], got {min_confidence}",
                                path=src)
    if xy.shape[0] < 2:
        raise InvalidValueError(f"need at least 2 frames, got {xy.shape[0]}", path=src)
    bad = np.isnan(conf) | (conf < 0)
    if bad.any():
        f, k = (int(v) for v in np.argwhere(bad)[0])
        raise InvalidValueError(f"confidence {conf[f, k]} is not a number in [0, 1]",
                                path=src, frame=f, joint=keypoints[k])
    conf = np.minimum(conf, 1.0)
    finite = np.isfinite(xy).all(axis=2)
    visible = finite & (conf > 0) & (conf >= min_confidence)
    bad = np.isinf(xy).any(axis=2)
    if bad.any():
        f, k = (int(v) for v in np.argwhere(bad)[0])
        raise InvalidValueError("infinite coordinate", path=src, frame=f, joint=keypoints[k])

    index = {k: i for i, k in enumerate(keypoints)}
    sources = canonical_sources(keypoints)
    F = xy.shape[0]
    J = len(sources)
    out_xy = np.empty((F, J, 2))
    out_vis = np.empty((F, J), dtype=bool)
    out_conf = np.empty((F, J))
    for j, (joint, rule) in enumerate(sources.items()):
        if isinstance(rule, tuple):
            a, b = index[rule[0]], index[rule[1]]
            out_xy[:, j] = 0.5 * (xy[:, a] + xy[:, b])
            out_vis[:, j] = visible[:, a] & visible[:, b]
            out_conf[:, j] = np.minimum(conf[:, a], conf[:, b])
        else:
            a = index[rule]
            out_xy[:, j] = xy[:, a]
            out_vis[:, j] = visible[:, a]
            out_conf[:, j] = conf[:, a]
    missing_pt = ~np.isfinite(out_xy).all(axis=2)
    out_xy[missing_pt] = np.nan
    out_conf[missing_pt] = 0.0
    w, h = (0, 0) if image_size is None else image_size
    return Tracks2D(xy=out_xy, visible=out_vis, confidence=out_conf, fps=fps,
                    image_size=(int(w), int(h)), joints=tuple(sources), source=source)


# ---------------------------------------------------------------------------------------------
# BODY_25 versus BODY_25B
# ---------------------------------------------------------------------------------------------
def _body25_scores(xy: np.ndarray, conf: np.ndarray, layout: str,
                   min_confidence: float) -> np.ndarray:
    """Per-person geometric misfit of ``layout`` (smaller = more plausible), NaN if untestable.

    Two tests, each normalised by the person's size (diagonal of the bounding box of its visible
    points): the mean distance of the eyes and ears to the nose, and the distance of the neck to
    the shoulders' midpoint.  Under the wrong 25-point layout the "eyes and ears" are shoulders,
    elbows, wrists or ankles and the "neck" is an ear, so both misfits are several times larger.
    """
    kps = LAYOUTS[layout]
    i = {k: n for n, k in enumerate(kps)}
    vis = np.isfinite(xy).all(axis=2) & (conf > 0) & (conf >= min_confidence)
    pts = np.where(vis[..., None], xy, np.nan)
    with warnings.catch_warnings():  # all-NaN rows give NaN, which is what we want
        warnings.simplefilter("ignore", RuntimeWarning)
        size = np.hypot(np.nanmax(pts[..., 0], 1) - np.nanmin(pts[..., 0], 1),
                        np.nanmax(pts[..., 1], 1) - np.nanmin(pts[..., 1], 1))
        size = np.where(size > 0, size, np.nan)
        face = [i[k] for k in ("l_eye", "r_eye", "l_ear", "r_ear")]
        d_face = np.linalg.norm(pts[:, face] - pts[:, [i["nose"]]], axis=2)
        face_fit = np.nanmean(d_face, axis=1) / size
        mid_sh = 0.5 * (pts[:, i["l_shoulder"]] + pts[:, i["r_shoulder"]])
        neck_fit = np.linalg.norm(pts[:, i["neck"]] - mid_sh, axis=1) / size
        return np.nanmean(np.stack([face_fit, neck_fit], axis=1), axis=1)


def detect_body25_layout(xy: np.ndarray, confidence: np.ndarray, *, min_confidence: float = 0.3,
                         source: Optional[str] = None, margin: float = 0.05) -> str:
    """Tell OpenPose BODY_25 from BODY_25B by the geometry of the detections.

    Both layouts have 25 keypoints and nothing in the JSON names the model, so the layout is
    inferred: for every detected person, :func:`_body25_scores` measures how far the points that
    would be the eyes/ears lie from the nose and the neck from the shoulders' midpoint under each
    layout; the median over people of (misfit BODY_25 - misfit BODY_25B) decides.  On the
    Pose2Sim demo (BODY_25B) the median misfits are 0.03 versus 0.21-0.23 of the body size.

    Parameters
    ----------
    xy : ndarray, shape (N, 25, 2)
        Keypoints of N detected people (any frames); NaN where missing.
    confidence : ndarray, shape (N, 25)
    min_confidence : float
        Points below it are not used.
    source : str, optional
        For error messages.
    margin : float
        The median difference must exceed this (fraction of body size), else the data cannot
        tell and :class:`InputFormatError` asks for ``layout=``.

    Returns
    -------
    str
        ``"BODY_25"`` or ``"BODY_25B"``.
    """
    xy = np.asarray(xy, dtype=float)
    confidence = np.asarray(confidence, dtype=float)
    if xy.ndim != 3 or xy.shape[1:] != (25, 2):
        raise ShapeError(f"keypoints must have shape (N, 25, 2), got {xy.shape}", path=source)
    if confidence.shape != xy.shape[:2]:
        raise ShapeError(f"confidence must have shape {xy.shape[:2]}, got {confidence.shape}",
                         path=source)
    s25 = _body25_scores(xy, confidence, "BODY_25", min_confidence)
    s25b = _body25_scores(xy, confidence, "BODY_25B", min_confidence)
    diff = s25 - s25b
    diff = diff[np.isfinite(diff)]
    if diff.size:
        med = float(np.median(diff))
        if med > margin:
            return "BODY_25B"
        if med < -margin:
            return "BODY_25"
    raise InputFormatError(
        "25 keypoints per person, but the detections cannot tell OpenPose BODY_25 from "
        "BODY_25B (no person with a visible nose, eyes/ears or neck and shoulders); "
        "pass layout='BODY_25' or layout='BODY_25B'", path=source)


def resolve_layout(n_keypoints: int, layout: str = "auto", *, xy: Optional[np.ndarray] = None,
                   confidence: Optional[np.ndarray] = None, min_confidence: float = 0.3,
                   source: Optional[str] = None) -> str:
    """The layout name for detections with ``n_keypoints`` points per person.

    ``layout="auto"`` picks the only layout with that many points; for 25 points it calls
    :func:`detect_body25_layout` on ``xy`` / ``confidence`` (all people, shape (N, 25, 2) /
    (N, 25)).  An explicit layout must have ``n_keypoints`` points.
    """
    if layout != "auto":
        key = layout.upper().replace("-", "_")
        if key not in LAYOUTS:
            raise InputFormatError(
                f"unknown layout {layout!r}; expected 'auto' or one of {', '.join(LAYOUTS)}",
                path=source)
        if len(LAYOUTS[key]) != n_keypoints:
            raise InputFormatError(
                f"layout {key} has {len(LAYOUTS[key])} keypoints, the file has {n_keypoints}",
                path=source)
        return key
    names = LAYOUTS_BY_COUNT.get(n_keypoints, ())
    if not names:
        counts = ", ".join(f"{len(v)} ({k})" for k, v in LAYOUTS.items())
        raise InputFormatError(
            f"{n_keypoints} keypoints per person matches no supported layout; supported: "
            f"{counts}", path=source)
    if len(names) == 1:
        return names[0]
    if xy is None or confidence is None:
        raise InputFormatError(f"{n_keypoints} keypoints is ambiguous between "
                               f"{' and '.join(names)}; pass layout=", path=source)
    return detect_body25_layout(xy, confidence, min_confidence=min_confidence, source=source)


# ---------------------------------------------------------------------------------------------
# Body-part names (DeepLabCut and other hand-labelled sets)
# ---------------------------------------------------------------------------------------------
#: Part aliases (lower case, separators removed) of the paired keypoints.
PAIRED_PART_ALIASES: Dict[str, Tuple[str, ...]] = {
    "shoulder": ("shoulder", "shoulderjoint", "sho"),
    "elbow": ("elbow", "elb"),
    "wrist": ("wrist", "wri"),
    "hip": ("hip", "hipjoint"),
    "knee": ("knee", "kne"),
    "ankle": ("ankle", "ank"),
    "heel": ("heel", "calcaneus"),
    "toe": ("toe", "toes", "foottip"),
    "big_toe": ("bigtoe", "halux", "hallux"),
    "small_toe": ("smalltoe", "littletoe", "pinkytoe", "fifthtoe"),
    "eye": ("eye",),
    "ear": ("ear",),
}

#: Aliases (lower case, separators removed) of the midline keypoints.
MIDLINE_ALIASES: Dict[str, Tuple[str, ...]] = {
    "pelvis": ("pelvis",),
    "mid_hip": ("midhip", "hipcenter", "hipcentre", "hipmid", "centerhip", "centrehip",
                "midhips"),
    "lumbar": ("lumbar",),
    "thorax": ("thorax",),
    "neck": ("neck",),
    "head": ("head",),
    "nose": ("nose",),
}

_SIDE_WORDS = (("left", "l"), ("right", "r"), ("l", "l"), ("r", "r"))
_SEPARATORS = re.compile(r"[\s_\-\.]+")


def _normalise(name: str) -> str:
    return _SEPARATORS.sub("", name.strip().lower())


_PAIRED = {alias: part for part, aliases in PAIRED_PART_ALIASES.items() for alias in aliases}
_MIDLINE = {alias: kp for kp, aliases in MIDLINE_ALIASES.items() for alias in aliases}


def keypoint_from_name(name: str) -> Optional[str]:
    """The keypoint a body-part name denotes, or ``None`` when it denotes none.

    Matching is case-insensitive and ignores spaces, ``_``, ``-`` and ``.``.  A paired part takes
    a side word before or after it: ``left``/``l``/``right``/``r`` (``LeftKnee``, ``left_knee``,
    ``knee_l``, ``LKnee``, ``l_knee``, ``KneeRight``, ``R.Knee`` ...).  Part aliases are listed in
    :data:`PAIRED_PART_ALIASES` and :data:`MIDLINE_ALIASES`.  A paired part without a side
    (``knee``) denotes nothing.

    Examples
    --------
    >>> keypoint_from_name("LeftKnee"), keypoint_from_name("knee_l"), keypoint_from_name("RBigToe")
    ('l_knee', 'l_knee', 'r_big_toe')
    """
    s = _normalise(name)
    if not s:
        return None
    if s in _MIDLINE:
        return _MIDLINE[s]
    for word, side in _SIDE_WORDS:
        if s.startswith(word) and s[len(word):] in _PAIRED:
            return f"{side}_{_PAIRED[s[len(word):]]}"
        if s.endswith(word) and s[:-len(word)] in _PAIRED:
            return f"{side}_{_PAIRED[s[:-len(word)]]}"
    return None


def keypoints_from_names(names: Sequence[str], *, source: Optional[str] = None,
                         line: Optional[int] = None, ignore_unknown: bool = False
                         ) -> Tuple[List[Optional[str]], List[str]]:
    """Map several body-part names with :func:`keypoint_from_name`.

    Parameters
    ----------
    names : sequence of str
        Body-part names as written in the file.
    source, line : optional
        For error messages (the file and the line of the names).
    ignore_unknown : bool
        If False (default) an unknown name raises :class:`UnknownJointError` naming it; if True
        it maps to ``None`` and is listed in the second return value.

    Returns
    -------
    keypoints : list of (str or None)
        Keypoint of each name (``None`` for ignored names).
    ignored : list of str
        The names that were ignored.

    Raises
    ------
    UnknownJointError
        For an unknown name (unless ``ignore_unknown``) and for two names that denote the same
        keypoint (always).
    """
    out: List[Optional[str]] = []
    ignored: List[str] = []
    first: Dict[str, str] = {}
    for name in names:
        kp = keypoint_from_name(name)
        if kp is None:
            if not ignore_unknown:
                raise UnknownJointError(
                    "body part maps to no canonical joint (accepted: e.g. LeftKnee, knee_l, "
                    "LKnee, nose, neck, head, pelvis, MidHip, LBigToe, LHeel; rename it or pass "
                    "ignore_unknown=True)", path=source, line=line, joint=name)
            ignored.append(name)
        elif kp in first:
            raise UnknownJointError(
                f"duplicate body part: '{first[kp]}' and '{name}' both denote {kp}",
                path=source, line=line, joint=name)
        else:
            first[kp] = name
        out.append(kp)
    return out, ignored


__all__ = [
    "EXTRA_KEYPOINTS", "KEYPOINT_NAMES", "LAYOUTS", "LAYOUTS_BY_COUNT", "CANONICAL_RULES",
    "PAIRED_PART_ALIASES", "MIDLINE_ALIASES", "canonical_sources", "keypoints_to_tracks",
    "detect_body25_layout", "resolve_layout", "keypoint_from_name", "keypoints_from_names",
]
