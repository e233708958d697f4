"""The canonical skeleton: the one joint set every reader maps onto, defined once.

Joints are named ``<side>_<part>`` for paired joints (``l_`` / ``r_``, the subject's own left and
right) and plainly for midline joints.  Coordinates everywhere are metres, right-handed, Z up.

Joint definitions (what a reader must deliver under each name)
---------------------------------------------------------------
``pelvis``      midpoint of the two hip-joint centres (the model's root).
``lumbar``      lumbar spine joint (L5/S1 .. L3 region): the lower-back joint of Sec. 6.3.
``thorax``      thoracic spine / upper trunk (mid-back, T8 .. T12 region).
``neck``        base of the neck, midpoint of the shoulders' joint centres projected onto the spine
                (C7 / OpenPose ``Neck``).
``head``        centre of the head (BVH ``Head`` end, OpenPose ``Head``; from the ears or nose
                when only those exist).
``*_shoulder``  gleno-humeral joint centre.     ``*_elbow``  elbow joint centre.
``*_wrist``     wrist joint centre.             ``*_hip``    hip joint centre.
``*_knee``      knee joint centre.              ``*_ankle``  ankle joint centre.
``*_heel``      calcaneus, bottom-back of the foot.
``*_toe``       ball of the foot / big-toe base (metatarsal heads).

The 13 body segments of the paper's model (Sec. 4) and the 23 internal DOF that connect them are
listed in :data:`SEGMENTS`: 6 root DOF on the pelvis plus lumbar 3, neck 2, shoulders 3+3,
elbows 1+1, hips 3+3, knees 1+1, ankles 1+1 = 29 DOF.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Iterable, List, Sequence, Tuple

from .errors import UnknownJointError

#: Canonical joint names, in canonical order (index = position in every (F, J, ...) array).
JOINTS: Tuple[str, ...] = (
    "pelvis",
    "lumbar",
    "thorax",
    "neck",
    "head",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "r_shoulder",
    "r_elbow",
    "r_wrist",
    "l_hip",
    "l_knee",
    "l_ankle",
    "l_heel",
    "l_toe",
    "r_hip",
    "r_knee",
    "r_ankle",
    "r_heel",
    "r_toe",
)

JOINT_INDEX: Dict[str, int] = {name: i for i, name in enumerate(JOINTS)}

#: Parent of every joint in the kinematic tree (``None`` for the root).
PARENT: Dict[str, "str | None"] = {
    "pelvis": None,
    "lumbar": "pelvis",
    "thorax": "lumbar",
    "neck": "thorax",
    "head": "neck",
    "l_shoulder": "neck",
    "l_elbow": "l_shoulder",
    "l_wrist": "l_elbow",
    "r_shoulder": "neck",
    "r_elbow": "r_shoulder",
    "r_wrist": "r_elbow",
    "l_hip": "pelvis",
    "l_knee": "l_hip",
    "l_ankle": "l_knee",
    "l_heel": "l_ankle",
    "l_toe": "l_ankle",
    "r_hip": "pelvis",
    "r_knee": "r_hip",
    "r_ankle": "r_knee",
    "r_heel": "r_ankle",
    "r_toe": "r_ankle",
}

#: Bones as (parent, child) joint-name pairs, in canonical order of the child.
BONES: Tuple[Tuple[str, str], ...] = tuple(
    (PARENT[j], j) for j in JOINTS if PARENT[j] is not None  # type: ignore[misc]
)

#: Mirror of every joint (left <-> right; midline joints map to themselves).
MIRROR: Dict[str, str] = {
    j: (("r_" + j[2:]) if j.startswith("l_") else ("l_" + j[2:]) if j.startswith("r_") else j)
    for j in JOINTS
}


@dataclass(frozen=True)
class Segment:
    """A rigid body segment of the paper's 13-segment model.

    Attributes
    ----------
    name : str
        Segment name (also the bone name in Blender).
    parent : str or None
        Parent segment (``None`` for the root, the pelvis).
    proximal : str
        Canonical joint at the proximal end (where the segment's joint to its parent sits).
    distal : tuple of str
        Canonical joints at the distal end(s); the first defines the segment's long axis.
    dof : tuple of str
        The joint's rotational degrees of freedom, in order, as ``"<axis>:<meaning>"``
        (axes of the parent segment's frame: x = lateral/right, y = forward, z = up in the
        reference pose).  An axis may carry a sign (``"-x"``): the DOF is then a rotation about
        the negative axis, chosen so that flexion, abduction and internal rotation are positive
        on both sides (knee, lumbar and neck flexion turn about -x; right abduction about -y;
        left internal rotation about -z).  The rotations compose intrinsically in the listed
        order (``R = R_1 R_2 R_3``, see :mod:`core.physics`).  The root segment's 6 DOF are the
        global translation and rotation (``R_root = Rz Rx Ry``).
    anthro : str
        Name of the segment in the anthropometric tables (de Leva 1996 / Dumas 2007).
    """

    name: str
    parent: "str | None"
    proximal: str
    distal: Tuple[str, ...]
    dof: Tuple[str, ...]
    anthro: str


#: The 13 segments of Sec. 4 with the joints that bound each and the DOF of their parent joint.
SEGMENTS: Tuple[Segment, ...] = (
    Segment("pelvis", None, "pelvis", ("lumbar", "l_hip", "r_hip"),
            ("tx", "ty", "tz", "rz", "rx", "ry"), "pelvis"),
    Segment("trunk", "pelvis", "lumbar", ("neck", "thorax"),
            ("-x:flexion", "y:lateral_bending", "z:axial_rotation"), "trunk"),
    Segment("head", "trunk", "neck", ("head",),
            ("-x:flexion", "y:lateral_bending"), "head"),
    Segment("l_upper_arm", "trunk", "l_shoulder", ("l_elbow",),
            ("x:flexion", "y:abduction", "-z:rotation"), "upper_arm"),
    Segment("l_forearm", "l_upper_arm", "l_elbow", ("l_wrist",),
            ("x:flexion",), "forearm_hand"),
    Segment("r_upper_arm", "trunk", "r_shoulder", ("r_elbow",),
            ("x:flexion", "-y:abduction", "z:rotation"), "upper_arm"),
    Segment("r_forearm", "r_upper_arm", "r_elbow", ("r_wrist",),
            ("x:flexion",), "forearm_hand"),
    Segment("l_thigh", "pelvis", "l_hip", ("l_knee",),
            ("x:flexion", "y:abduction", "-z:rotation"), "thigh"),
    Segment("l_shank", "l_thigh", "l_knee", ("l_ankle",),
            ("-x:flexion",), "shank"),
    Segment("l_foot", "l_shank", "l_ankle", ("l_toe", "l_heel"),
            ("x:flexion",), "foot"),
    Segment("r_thigh", "pelvis", "r_hip", ("r_knee",),
            ("x:flexion", "-y:abduction", "z:rotation"), "thigh"),
    Segment("r_shank", "r_thigh", "r_knee", ("r_ankle",),
            ("-x:flexion",), "shank"),
    Segment("r_foot", "r_shank", "r_ankle", ("r_toe", "r_heel"),
            ("x:flexion",), "foot"),
)

SEGMENT_INDEX: Dict[str, int] = {s.name: i for i, s in enumerate(SEGMENTS)}
N_SEGMENTS = len(SEGMENTS)
N_DOF = sum(len(s.dof) for s in SEGMENTS)
N_INTERNAL_DOF = N_DOF - 6

#: Names of all 29 model coordinates, ``<segment>.<dof>``, in order.
DOF_NAMES: Tuple[str, ...] = tuple(
    f"{s.name}.{d.split(':')[-1]}" for s in SEGMENTS for d in s.dof
)

assert N_SEGMENTS == 13 and N_DOF == 29, "the paper's model has 13 segments and 29 DOF"


def joint_index(name: str) -> int:
    """Index of a canonical joint; raises :class:`UnknownJointError` for unknown names."""
    try:
        return JOINT_INDEX[name]
    except KeyError:
        raise UnknownJointError(
            f"not a canonical joint; expected one of {', '.join(JOINTS)}", joint=name
        ) from None


def joint_indices(names: Iterable[str]) -> List[int]:
    """Indices of several canonical joints (see :func:`joint_index`)."""
    return [joint_index(n) for n in names]


def bone_index_pairs(joints: Sequence[str] = JOINTS) -> List[Tuple[int, int]]:
    """(parent, child) index pairs of the canonical bones whose both ends are in ``joints``."""
    idx = {n: i for i, n in enumerate(joints)}
    return [(idx[p], idx[c]) for p, c in BONES if p in idx and c in idx]


def missing_joints(supplied: Iterable[str]) -> Tuple[str, ...]:
    """Canonical joints (in canonical order) that are not in ``supplied``."""
    have = set(supplied)
    return tuple(j for j in JOINTS if j not in have)
