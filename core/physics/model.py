"""The immutable body model: tree, joint offsets, DOF axes, inertias, sites and contact points.

Kinematic convention (equivalent to a Denavit-Hartenberg chain of one revolute joint per DOF)
--------------------------------------------------------------------------------------------
* Every segment has a frame whose origin is its proximal joint (:attr:`core.skeleton.Segment
  .proximal`).  In the **reference pose** (``q = 0`` apart from the root translation) every
  segment frame is parallel to the world frame: x = subject's right, y = forward, z = up.
* Root (pelvis), DOF 0-5: ``q[0:3]`` is the world position of the pelvis joint; ``q[3:6] =
  (rz, rx, ry)`` are intrinsic Z-X-Y Euler angles, ``R_pelvis = Rz(rz) Rx(rx) Ry(ry)``
  (gimbal lock only at rx = +-90 deg, i.e. the pelvis pitched horizontal).
* Internal joint of segment ``s`` with DOFs ``(k1, k2, k3)`` about signed axes ``u_k`` of the
  parent frame (``"x"``, ``"-x"``, ... in :data:`core.skeleton.SEGMENTS`):
  ``R_s = R_parent Rot(u_k1, q_k1) Rot(u_k2, q_k2) Rot(u_k3, q_k3)`` (intrinsic, listed order)
  and ``p_s = p_parent + R_parent offset_s``.
* Signs: flexion, abduction and internal rotation are positive on both sides; the ankle's
  ``flexion`` is dorsiflexion (toes up); trunk/neck ``lateral_bending`` is positive to the
  right, ``axial_rotation`` positive to the left (counter-clockwise seen from above).

Contact points (per sole, in the foot frame, at the height of the canonical heel/toe joints)
------------------------------------------------------------------------------------------
With ``contact="sole4"`` (default) 4 points per foot: ``heel_medial`` / ``heel_lateral`` at the
heel joint +- ``0.175 l`` medio-laterally and ``ball_medial`` / ``ball_lateral`` at the toe
(ball) joint +- ``0.25 l``, where ``l`` is the heel-to-ball distance (heel width 0.35 l,
ball width 0.5 l: about 6 and 9 cm for l = 0.18 m).  ``contact="heel_toe"`` gives 2 points per
foot, at the heel and toe joints.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Dict, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from .. import skeleton as sk
from ..anthropometry import TABLES, check_reference_pose, segment_inertia
from ..errors import InvalidValueError, ShapeError, UnknownJointError

GRAVITY = np.array([0.0, 0.0, -9.81])

#: Sole geometry of the ``sole4`` layout, fractions of the heel-to-ball distance.
HEEL_WIDTH_FRACTION = 0.35
BALL_WIDTH_FRACTION = 0.5
#: Ankle height above the sole in the template, as a fraction of min(ankle-heel, ankle-toe).
ANKLE_HEIGHT_FRACTION = 0.8

CONTACT_LAYOUTS = ("sole4", "heel_toe")

LengthsLike = Union[np.ndarray, Sequence[float], Mapping[str, float]]


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True, order="C")   # own copy: never freeze the caller's array
    a.setflags(write=False)
    return a


_AXIS = {"x": 0, "y": 1, "z": 2}


def _parse_dofs() -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per DOF: segment index, axis index (0..2), sign (+-1), is_rotation."""
    seg, axis, sign, rot = [], [], [], []
    for si, s in enumerate(sk.SEGMENTS):
        for d in s.dof:
            code = d.split(":")[0]
            seg.append(si)
            if s.parent is None:  # root: tx ty tz rz rx ry
                axis.append(_AXIS[code[1]])
                sign.append(1.0)
                rot.append(code[0] == "r")
            else:
                neg = code.startswith("-")
                axis.append(_AXIS[code.lstrip("+-")])
                sign.append(-1.0 if neg else 1.0)
                rot.append(True)
    return (np.array(seg), np.array(axis), np.array(sign), np.array(rot, bool))


@dataclass(frozen=True, eq=False)
class Topology:
    """Constant index arrays and masks derived from :data:`core.skeleton.SEGMENTS` (shared)."""

    parent: np.ndarray            # (13,) parent segment, -1 for the root
    depth: np.ndarray             # (13,) 0 for the root
    levels: Tuple[np.ndarray, ...]  # segments per depth
    anc_seg: np.ndarray           # (13, 13) [s, a] a is s or an ancestor of s
    dof_segment: np.ndarray       # (29,)
    dof_axis: np.ndarray          # (29,)
    dof_sign: np.ndarray          # (29,)
    dof_is_rot: np.ndarray        # (29,)
    seg_dofs: Tuple[np.ndarray, ...]  # DOF indices of each segment's joint
    anc_dof: np.ndarray           # (13, 29) [s, k] DOF k moves segment s
    strict_anc_dof: np.ndarray    # (29, 29) [k, l] DOF l comes before DOF k in k's chain
    own_dof: np.ndarray           # (13, 29) [s, k] DOF k belongs to s's joint
    # rotation slots: every segment has 3 slots (root: rz, rx, ry), padded with angle 0
    slot_dof: np.ndarray          # (13, 3) DOF index (0 for padding)
    slot_sign: np.ndarray         # (13, 3) +-1, 0 for padding
    slot_axis: np.ndarray         # (13, 3) axis index
    rot_dofs: np.ndarray          # (26,) the rotational DOFs
    rot_slot: np.ndarray          # (26, 2) (segment, slot) of every rotational DOF
    internal: np.ndarray          # (23,) internal DOF indices (6..28)


def _topology() -> Topology:
    n = sk.N_SEGMENTS
    parent = np.array([-1 if s.parent is None else sk.SEGMENT_INDEX[s.parent]
                       for s in sk.SEGMENTS])
    depth = np.zeros(n, int)
    for i in range(1, n):
        depth[i] = depth[parent[i]] + 1
    levels = tuple(np.flatnonzero(depth == d) for d in range(depth.max() + 1))
    anc = np.zeros((n, n), bool)
    for i in range(n):
        j = i
        while j >= 0:
            anc[i, j] = True
            j = parent[j]
    dseg, dax, dsign, drot = _parse_dofs()
    nd = len(dseg)
    seg_dofs = tuple(np.flatnonzero(dseg == i) for i in range(n))
    anc_dof = anc[:, dseg]                                     # (13, 29)
    own = dseg[None, :] == np.arange(n)[:, None]
    strict = np.zeros((nd, nd), bool)
    for k in range(nd):
        s = dseg[k]
        for l in range(nd):
            if anc[s, dseg[l]] and (dseg[l] != s or l < k):
                strict[k, l] = True
    slot_dof = np.zeros((n, 3), int)
    slot_sign = np.zeros((n, 3))
    slot_axis = np.zeros((n, 3), int)
    rot_slot = []
    for i in range(n):
        ks = [k for k in seg_dofs[i] if drot[k]]
        for j, k in enumerate(ks):
            slot_dof[i, j], slot_sign[i, j], slot_axis[i, j] = k, dsign[k], dax[k]
            rot_slot.append((i, j))
    rot_dofs = np.flatnonzero(drot)
    return Topology(parent=parent, depth=depth, levels=levels, anc_seg=anc, dof_segment=dseg,
                    dof_axis=dax, dof_sign=dsign, dof_is_rot=drot, seg_dofs=seg_dofs,
                    anc_dof=anc_dof, strict_anc_dof=strict, own_dof=own, slot_dof=slot_dof,
                    slot_sign=slot_sign, slot_axis=slot_axis, rot_dofs=rot_dofs,
                    rot_slot=np.array(rot_slot), internal=np.arange(6, nd))


TOPOLOGY = _topology()
for _name in TOPOLOGY.__dataclass_fields__:
    _v = getattr(TOPOLOGY, _name)
    if isinstance(_v, np.ndarray):
        _v.setflags(write=False)


# --------------------------------------------------------------------------------------------
# bone lengths and the standing template
# --------------------------------------------------------------------------------------------

def bone_lengths_array(lengths: LengthsLike) -> np.ndarray:
    """Bone lengths as an array over :data:`core.skeleton.BONES` (validated).

    ``lengths`` is either an array of shape (20,) in BONES order or a mapping from the child
    joint name of each bone (``"l_knee"`` = hip-knee bone) or ``"parent-child"`` to metres.
    """
    nb = len(sk.BONES)
    if isinstance(lengths, Mapping):
        out = np.full(nb, np.nan)
        index = {}
        for i, (p, c) in enumerate(sk.BONES):
            index[c] = i
            index[f"{p}-{c}"] = i
        for key, val in lengths.items():
            if key not in index:
                raise UnknownJointError("not a bone (use the child joint name or 'parent-child')",
                                        joint=str(key))
            out[index[key]] = float(val)
        missing = [sk.BONES[i][1] for i in range(nb) if np.isnan(out[i])]
        if missing:
            raise InvalidValueError(f"bone length missing for {len(missing)} bone(s)",
                                    joint=missing[0])
    else:
        out = np.asarray(lengths, dtype=float)
        if out.shape != (nb,):
            raise ShapeError(f"bone lengths must have shape ({nb},) in core.skeleton.BONES "
                             f"order, got {out.shape}")
    for i, (p, c) in enumerate(sk.BONES):
        if not np.isfinite(out[i]) or out[i] <= 0:
            raise InvalidValueError(f"bone {p}-{c} must have a positive length, got {out[i]}",
                                    joint=c)
    return out


def _nanmean_rows(a: np.ndarray) -> np.ndarray:
    ok = np.isfinite(a).all(axis=-1)
    if not ok.any():
        return np.full(a.shape[-1], np.nan)
    return a[ok].mean(axis=0)


def segment_shapes(positions: np.ndarray, joints: Sequence[str] = sk.JOINTS) -> dict:
    """Mean rigid shape of the trunk and the feet of a motion (F, J, 3), for
    :func:`template_pose`.

    * ``"trunk"``: thorax and shoulders in the lumbar frame (z = lumbar->neck, x = left->right
      shoulder made orthogonal to z), plus the lumbar-neck distance, averaged over frames.
    * ``"l_foot"`` / ``"r_foot"``: the ankle relative to the heel in the foot's plane,
      (along heel->toe, perpendicular to it), and the heel-toe distance.
    """
    pos = np.asarray(positions, dtype=float)
    idx = {j: i for i, j in enumerate(joints)}
    need = ("lumbar", "thorax", "neck", "l_shoulder", "r_shoulder", "l_ankle", "l_heel",
            "l_toe", "r_ankle", "r_heel", "r_toe")
    for j in need:
        if j not in idx:
            raise UnknownJointError("joint needed for the segment shapes is missing", joint=j)
    P = {j: pos[:, idx[j]] for j in need}

    def unit(v):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    with np.errstate(invalid="ignore", divide="ignore"):
        z = unit(P["neck"] - P["lumbar"])
        x = P["r_shoulder"] - P["l_shoulder"]
        x = unit(x - z * np.sum(x * z, axis=-1, keepdims=True))
        y = np.cross(z, x)
        R = np.stack([x, y, z], axis=-1)                              # (F, 3, 3)
        local = {j: np.einsum("fij,fi->fj", R, P[j] - P["lumbar"])
                 for j in ("thorax", "l_shoulder", "r_shoulder")}
        out = {"trunk": dict(length=float(np.nanmean(np.linalg.norm(P["neck"] - P["lumbar"],
                                                                        axis=-1))),
                             **{j: _nanmean_rows(v) for j, v in local.items()})}
        for side in ("l", "r"):
            heel, toe, ank = P[f"{side}_heel"], P[f"{side}_toe"], P[f"{side}_ankle"]
            fwd = unit(toe - heel)
            a = ank - heel
            along = np.sum(a * fwd, axis=-1)
            perp = np.linalg.norm(a - along[:, None] * fwd, axis=-1)
            out[f"{side}_foot"] = dict(
                along=float(np.nanmean(along)), height=float(np.nanmean(perp)),
                length=float(np.nanmean(np.linalg.norm(toe - heel, axis=-1))))
    for key, val in out.items():
        vals = np.concatenate([np.atleast_1d(v) for v in val.values()])
        if not np.all(np.isfinite(vals)):
            raise InvalidValueError(f"no frame defines the {key} shape (joints missing)")
    return out


def template_pose(lengths: LengthsLike, shapes: Optional[dict] = None) -> np.ndarray:
    """A neutral standing pose (21, 3) with the given bone lengths (pelvis at the origin).

    Trunk, neck and head vertical; hips on the medio-lateral axis; arms and legs hanging
    straight down; the sole flat (heel and toe at one height).  Without ``shapes``: the thorax
    on the lumbar-neck line, the shoulders level with the neck, the ankle ``h = 0.8
    min(ankle-heel, ankle-toe)`` above the sole.  With ``shapes`` (:func:`segment_shapes` of a
    motion) the trunk (thorax, shoulders) and the feet (ankle over the sole) take the motion's
    mean rigid shape, with the trunk upright.
    """
    L = bone_lengths_array(lengths)
    bl = {c: L[i] for i, (_, c) in enumerate(sk.BONES)}
    up, down = np.array([0, 0, 1.0]), np.array([0, 0, -1.0])
    right = np.array([1.0, 0, 0])
    P: Dict[str, np.ndarray] = {"pelvis": np.zeros(3)}
    P["lumbar"] = P["pelvis"] + bl["lumbar"] * up
    P["thorax"] = P["lumbar"] + bl["thorax"] * up
    P["neck"] = P["thorax"] + bl["neck"] * up
    P["head"] = P["neck"] + bl["head"] * up
    for side, sgn in (("l", -1.0), ("r", 1.0)):
        P[f"{side}_shoulder"] = P["neck"] + sgn * bl[f"{side}_shoulder"] * right
        P[f"{side}_elbow"] = P[f"{side}_shoulder"] + bl[f"{side}_elbow"] * down
        P[f"{side}_wrist"] = P[f"{side}_elbow"] + bl[f"{side}_wrist"] * down
        P[f"{side}_hip"] = P["pelvis"] + sgn * bl[f"{side}_hip"] * right
        P[f"{side}_knee"] = P[f"{side}_hip"] + bl[f"{side}_knee"] * down
        P[f"{side}_ankle"] = P[f"{side}_knee"] + bl[f"{side}_ankle"] * down
        if shapes is None:
            lh, lt = bl[f"{side}_heel"], bl[f"{side}_toe"]
            h = ANKLE_HEIGHT_FRACTION * min(lh, lt)
            P[f"{side}_heel"] = P[f"{side}_ankle"] + np.array([0, -np.sqrt(lh ** 2 - h ** 2),
                                                               -h])
            P[f"{side}_toe"] = P[f"{side}_ankle"] + np.array([0, np.sqrt(lt ** 2 - h ** 2),
                                                              -h])
        else:
            ft = shapes[f"{side}_foot"]
            P[f"{side}_heel"] = P[f"{side}_ankle"] - np.array([0, ft["along"], ft["height"]])
            P[f"{side}_toe"] = P[f"{side}_heel"] + np.array([0, ft["length"], 0])
    if shapes is not None:
        tr = shapes["trunk"]
        P["neck"] = P["lumbar"] + tr["length"] * up
        for j in ("thorax", "l_shoulder", "r_shoulder"):
            P[j] = P["lumbar"] + tr[j]
        P["head"] = P["neck"] + bl["head"] * up
        for side, sgn in (("l", -1.0), ("r", 1.0)):
            P[f"{side}_elbow"] = P[f"{side}_shoulder"] + bl[f"{side}_elbow"] * down
            P[f"{side}_wrist"] = P[f"{side}_elbow"] + bl[f"{side}_wrist"] * down
    return np.array([P[j] for j in sk.JOINTS])


def mean_bone_lengths(positions: np.ndarray, joints: Sequence[str] = sk.JOINTS,
                      source: Optional[str] = None) -> np.ndarray:
    """Mean length of every canonical bone over the frames of ``positions`` (F, J, 3).

    Frames where either end is NaN are skipped; a bone with no valid frame raises
    :class:`InvalidValueError` naming its child joint.
    """
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 3 or pos.shape[2] != 3 or pos.shape[1] != len(joints):
        raise ShapeError(f"positions must have shape (F, {len(joints)}, 3), got {pos.shape}",
                         path=source)
    idx = {j: i for i, j in enumerate(joints)}
    out = np.empty(len(sk.BONES))
    for b, (p, c) in enumerate(sk.BONES):
        for j in (p, c):
            if j not in idx:
                raise UnknownJointError("joint needed for the bone lengths is missing",
                                        path=source, joint=j)
        d = np.linalg.norm(pos[:, idx[c]] - pos[:, idx[p]], axis=1)
        d = d[np.isfinite(d)]
        if d.size == 0:
            raise InvalidValueError("no frame has both ends of this bone", path=source, joint=c)
        out[b] = d.mean()
    return out


# --------------------------------------------------------------------------------------------
# the model
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class BodyModel:
    """The 13-segment, 29-DOF mass-spring body (immutable; arrays are read-only).

    Build it with :meth:`from_segment_lengths`, :meth:`from_motion` or
    :meth:`from_reference_pose`.  All per-segment arrays follow :data:`core.skeleton.SEGMENTS`,
    per-DOF arrays :data:`core.skeleton.DOF_NAMES`.

    Attributes
    ----------
    joint_offset : ndarray, shape (13, 3)
        Origin (proximal joint) of every segment relative to its parent's origin, in the parent
        frame (= world axes in the reference pose); zeros for the root.
    mass : ndarray, shape (13,)
        Segment masses, kg.
    com : ndarray, shape (13, 3)
        Segment COM in the segment frame, m.
    inertia : ndarray, shape (13, 3, 3)
        Inertia about the COM in the segment frame, kg m^2.
    site_segment, site_local : ndarray, shape (21,), (21, 3)
        Segment and local position of every canonical joint (FK of canonical joints).
    contact_names : tuple of str
        Names of the contact points (``"l_heel_medial"``, ...).
    contact_segment, contact_local : ndarray, shape (P,), (P, 3)
        Foot segment and local position of every contact point.
    reference_pose : ndarray, shape (21, 3)
        Canonical joints in the reference pose (pelvis at the origin).
    bone_lengths : ndarray, shape (20,)
        Bone lengths over :data:`core.skeleton.BONES`, m.
    body_mass : float
        kg.
    gravity : ndarray, shape (3,)
        m/s^2 (default (0, 0, -9.81)).
    table : str
        Anthropometric table used.
    """

    joint_offset: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    site_segment: np.ndarray
    site_local: np.ndarray
    contact_names: Tuple[str, ...]
    contact_segment: np.ndarray
    contact_local: np.ndarray
    reference_pose: np.ndarray
    bone_lengths: np.ndarray
    body_mass: float
    gravity: np.ndarray = field(default_factory=lambda: GRAVITY.copy())
    table: str = "de_leva_male"
    topology: Topology = field(default=TOPOLOGY, repr=False)

    def __post_init__(self) -> None:
        for name in ("joint_offset", "mass", "com", "inertia", "site_segment", "site_local",
                     "contact_segment", "contact_local", "reference_pose", "bone_lengths",
                     "gravity"):
            object.__setattr__(self, name, _readonly(np.asarray(getattr(self, name))))

    # ---- sizes and names ------------------------------------------------------------------
    n_segments: ClassVar[int] = sk.N_SEGMENTS
    n_dof: ClassVar[int] = sk.N_DOF
    segment_names: ClassVar[Tuple[str, ...]] = tuple(s.name for s in sk.SEGMENTS)
    dof_names: ClassVar[Tuple[str, ...]] = sk.DOF_NAMES
    internal_dof_names: ClassVar[Tuple[str, ...]] = sk.DOF_NAMES[6:]

    @property
    def n_contacts(self) -> int:
        return len(self.contact_names)

    @property
    def total_mass(self) -> float:
        return float(self.mass.sum())

    def dof_index(self, name: str) -> int:
        """Index of a DOF by its name in :data:`core.skeleton.DOF_NAMES`."""
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise UnknownJointError("not a model DOF; see core.skeleton.DOF_NAMES",
                                    joint=name) from None

    def foot_contacts(self, side: str) -> np.ndarray:
        """Indices of the contact points of the ``"l"`` or ``"r"`` foot."""
        if side not in ("l", "r"):
            raise InvalidValueError(f"side must be 'l' or 'r', got {side!r}")
        return np.array([i for i, n in enumerate(self.contact_names) if n.startswith(side + "_")])

    def neutral_q(self, floor_height: float = 0.0) -> np.ndarray:
        """Generalised coordinates (29,) of the reference pose standing with the lowest
        contact point on the floor."""
        q = np.zeros(sk.N_DOF)
        lowest = min(float(self.joint_offset[self._chain(s)].sum(axis=0)[2]
                           + self.contact_local[i, 2])
                     for i, s in enumerate(self.contact_segment))
        q[2] = floor_height - lowest
        return q

    def _chain(self, s: int) -> list:
        out = []
        while s >= 0:
            out.append(s)
            s = int(self.topology.parent[s])
        return out

    # ---- constructors ---------------------------------------------------------------------
    @classmethod
    def from_reference_pose(cls, pose: np.ndarray, body_mass: float,
                            table: str = "de_leva_male", contact: str = "sole4",
                            gravity: Optional[Sequence[float]] = None,
                            data_dir=None) -> "BodyModel":
        """Model of a subject standing in ``pose`` (21, 3): metres, facing +y, Z up.

        The pose defines the joint offsets (``q = 0``), the canonical joint sites, the sole
        (contact points) and, with ``table``, the segment inertias.
        """
        pose = check_reference_pose(pose)
        if contact not in CONTACT_LAYOUTS:
            raise InvalidValueError(f"contact layout must be one of {CONTACT_LAYOUTS}, "
                                    f"got {contact!r}")
        if table not in TABLES:
            raise InvalidValueError(f"unknown anthropometric table {table!r}; use one of {TABLES}")
        pose = pose - pose[sk.JOINT_INDEX["pelvis"]]
        lengths = np.array([np.linalg.norm(pose[sk.JOINT_INDEX[c]] - pose[sk.JOINT_INDEX[p]])
                            for p, c in sk.BONES])
        for (p, c), length in zip(sk.BONES, lengths):
            if not length > 1e-6:
                raise InvalidValueError(f"bone {p}-{c} has zero length in the reference pose",
                                        joint=c)
        inertia = segment_inertia(pose, body_mass, table, data_dir)
        origin = np.array([pose[sk.JOINT_INDEX[s.proximal]] for s in sk.SEGMENTS])
        parent = TOPOLOGY.parent
        offset = np.zeros((sk.N_SEGMENTS, 3))
        for i in range(1, sk.N_SEGMENTS):
            offset[i] = origin[i] - origin[parent[i]]
        com_local = inertia.com - origin
        # canonical joint sites: the segment a joint is fixed in
        site_seg = np.zeros(len(sk.JOINTS), int)
        for j, name in enumerate(sk.JOINTS):
            owner = None
            for i, s in enumerate(sk.SEGMENTS):
                if s.proximal == name:
                    owner = i
                    break
            if owner is None:
                for i, s in enumerate(sk.SEGMENTS):
                    if name in s.distal:
                        owner = i
                        break
            assert owner is not None, name
            site_seg[j] = owner
        site_local = pose - origin[site_seg]
        names, cseg, clocal = [], [], []
        for side, lat in (("l", -1.0), ("r", 1.0)):
            foot = sk.SEGMENT_INDEX[f"{side}_foot"]
            heel = pose[sk.JOINT_INDEX[f"{side}_heel"]] - origin[foot]
            toe = pose[sk.JOINT_INDEX[f"{side}_toe"]] - origin[foot]
            if contact == "heel_toe":
                pts = {"heel": heel, "toe": toe}
            else:
                ell = float(np.linalg.norm((toe - heel)[:2]))
                if ell <= 1e-6:
                    raise InvalidValueError("heel and toe coincide in the reference pose",
                                            joint=f"{side}_toe")
                wh, wb = 0.5 * HEEL_WIDTH_FRACTION * ell, 0.5 * BALL_WIDTH_FRACTION * ell
                ex = np.array([1.0, 0, 0])
                pts = {"heel_medial": heel - lat * wh * ex, "heel_lateral": heel + lat * wh * ex,
                       "ball_medial": toe - lat * wb * ex, "ball_lateral": toe + lat * wb * ex}
            for nm, pt in pts.items():
                names.append(f"{side}_{nm}")
                cseg.append(foot)
                clocal.append(pt)
        g = GRAVITY.copy() if gravity is None else np.asarray(gravity, dtype=float).reshape(3)
        return cls(joint_offset=offset, mass=inertia.mass, com=com_local, inertia=inertia.inertia,
                   site_segment=site_seg, site_local=site_local, contact_names=tuple(names),
                   contact_segment=np.array(cseg), contact_local=np.array(clocal),
                   reference_pose=pose, bone_lengths=lengths, body_mass=float(body_mass),
                   gravity=g, table=table)

    @classmethod
    def from_segment_lengths(cls, lengths: LengthsLike, body_mass: float,
                             table: str = "de_leva_male", contact: str = "sole4",
                             gravity: Optional[Sequence[float]] = None) -> "BodyModel":
        """Model with the given bone lengths in the neutral standing template
        (:func:`template_pose`).

        Parameters
        ----------
        lengths : array (20,) in :data:`core.skeleton.BONES` order, or mapping
            Bone lengths, m; a mapping is keyed by the bone's child joint (``"l_knee"`` is the
            thigh) or by ``"parent-child"``.
        body_mass : float
            kg.
        table : str
            Anthropometric table (:data:`core.anthropometry.TABLES`).
        contact : str
            Contact-point layout, ``"sole4"`` or ``"heel_toe"``.
        """
        return cls.from_reference_pose(template_pose(lengths), body_mass, table, contact,
                                       gravity)

    @classmethod
    def from_motion(cls, motion, body_mass: float = 75.0, table: str = "de_leva_male",
                    contact: str = "sole4", gravity: Optional[Sequence[float]] = None,
                    shapes: str = "motion") -> "BodyModel":
        """Model whose bone lengths are the mean bone lengths of ``motion`` (Sec. 6.2.1).

        Parameters
        ----------
        motion : core.types.Motion3D
            Needs every canonical joint (NaN frames are skipped per bone).
        body_mass : float
            kg; the paper does not state it per subject, 75 kg is only a default.
        shapes : {"motion", "template"}
            ``"motion"``: the rigid trunk (thorax, shoulders) and feet take the motion's mean
            shape (:func:`segment_shapes`); ``"template"``: the generic template.
        """
        if shapes not in ("motion", "template"):
            raise InvalidValueError(f"shapes must be 'motion' or 'template', got {shapes!r}")
        src = motion.source or None
        lengths = mean_bone_lengths(motion.positions, motion.joints, src)
        shp = segment_shapes(motion.positions, motion.joints) if shapes == "motion" else None
        return cls.from_reference_pose(template_pose(lengths, shp), body_mass, table, contact,
                                       gravity)
