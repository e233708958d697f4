"""The numbers of a bake, computed from a :class:`core.result.Result` before any data-block exists.

Pure numpy (no ``bpy``), like :mod:`.convert`: :mod:`.bake` copies what is computed here into
Blender objects and F-curves, so every number of the bake can be read and checked without Blender.

Armature (one bone per body segment, ``core.skeleton.SEGMENTS`` order and names)
--------------------------------------------------------------------------------
Bone ``s`` has its head at the segment's proximal joint and its tail at its first distal joint.
Its frame (Blender bone axes: Y along the bone, X lateral, Z = X x Y) per frame comes from the joint
positions (:func:`segment_rotations`):

* pelvis: X along ``r_hip - l_hip``; trunk: X along ``r_shoulder - l_shoulder``; head: the
  trunk's X (the model's neck has no axial rotation);
* legs: the shank's X is the knee / ankle hinge axis ``(knee -> ankle) x (ankle -> toe)``; thigh
  and foot share it (hinge joints);
* arms: the elbow hinge axis ``(shoulder -> elbow) x (elbow -> wrist)``, blended into the trunk's X
  as the arm straightens (the axis is undefined for a straight arm).

X is made orthogonal to Y, so only Y is fixed by the joints; the choice of X matters for the
children whose heads are not on their parent's tail (hips, shoulders) and for what the rotation
curves look like.  The rest pose is the first frame; bone lengths are the mean segment lengths.
Pose: ``basis = (rest_parent^-1 rest)^-1 pose_parent^-1 pose`` (Blender's pose-bone formula for
unconnected bones that inherit rotation and scale), as a quaternion per bone and frame plus the
root location.  A child bone also gets location keys when its head would otherwise miss its joint
by more than :data:`LOCATION_TOLERANCE` (a non-rigid input), and a leaf bone Y-scale keys when its
length varies by more than that, so heads and tails land on the joints.

Other objects: GRF arrows (unit mesh along +Z at the centre of pressure, rotated onto the force,
Z scale = ``|F| / grf_scale``, scale 0 when the foot is unloaded), torque spheres (unit sphere at
each internal joint, radius = ``|tau| / torque_scale`` with ``|tau|`` the norm of the torques of
that joint's DOF), camera (location, rotation from the world-to-camera matrix with the
OpenCV -> Blender axis flip ``diag(1, -1, -1)``, ortho scale or focal length with the sensor fit
horizontal, the principal point as lens shift), keyed custom properties (torques, GRF, lumbar torque, cumulative E_lv).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

import numpy as np

from ..core.errors import InputFormatError, InvalidValueError, MonoKineticsError
from ..core.skeleton import DOF_NAMES, SEGMENTS

LOCATION_TOLERANCE = 1e-4  # m: below this a child bone's head offset counts as rigid
SENSOR_WIDTH_MM = 36.0  # Blender's default sensor width, sensor fit horizontal

SEGMENT_NAMES: Tuple[str, ...] = tuple(s.name for s in SEGMENTS)
SEGMENT_PARENT: Tuple[int, ...] = tuple(
    -1 if s.parent is None else SEGMENT_NAMES.index(s.parent) for s in SEGMENTS)
#: Joints that carry torque spheres: the proximal joint of every non-root segment.
TORQUE_JOINTS: Tuple[str, ...] = tuple(s.proximal for s in SEGMENTS if s.parent is not None)
#: Columns of ``Result.torques`` per torque joint (the DOF of that segment's joint).
TORQUE_COLUMNS: Tuple[Tuple[int, ...], ...] = tuple(
    tuple(DOF_NAMES.index(f"{s.name}.{d.split(':')[-1]}") for d in s.dof)
    for s in SEGMENTS if s.parent is not None)
INTERNAL_DOF: Tuple[int, ...] = tuple(i for c in TORQUE_COLUMNS for i in c)
FOOT_SIDES: Tuple[str, str] = ("l", "r")


@dataclass
class BakeSettings:
    """What a bake draws and at which scale (the panel's values, as plain data).

    Attributes
    ----------
    grf_scale : float
        Newtons per metre of GRF arrow.
    grf_threshold : float
        Newtons: a foot with ``|F|`` below this (or a NaN centre of pressure) shows no arrow.
    torque_scale : float
        Newton-metres per metre of torque-sphere radius.
    nrsfm : bool
        Also bake the rough NRSfM reconstruction as a grey skeleton.
    camera : bool
        Bake the recovered camera (and make it the scene camera) when the result has one.
    first_frame : int
        Scene frame of sample 0.
    """

    grf_scale: float = 1000.0
    grf_threshold: float = 20.0
    torque_scale: float = 1000.0
    nrsfm: bool = True
    camera: bool = True
    first_frame: int = 1

    def check(self) -> None:
        for name in ("grf_scale", "torque_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidValueError(f"{name} must be positive, got {v}")
        if not (math.isfinite(self.grf_threshold) and self.grf_threshold >= 0):
            raise InvalidValueError(f"grf_threshold must be >= 0, got {self.grf_threshold}")


# --------------------------------------------------------------------------- loading / checks


def load_result(path: "str | Path"):
    """:meth:`core.result.Result.load_npz`, with every malformed file as a typed error.

    Raises
    ------
    InputFormatError
        Not a Result npz, or one with missing / malformed fields (the message names the file).
    ShapeError, InvalidValueError
        Arrays of the wrong shape; non-finite values where the bake needs numbers.
    """
    from ..core.result import Result

    try:
        result = Result.load_npz(path)
    except MonoKineticsError as exc:
        if exc.path is None:  # e.g. ShapeError from the dataclass: say which file
            raise type(exc)(exc.message, path=path, frame=exc.frame, joint=exc.joint) from None
        raise
    except KeyError as exc:
        raise InputFormatError(f"Result file lacks the field {exc}", path=path) from None
    except (ValueError, TypeError, AttributeError) as exc:  # bad JSON metadata, wrong types
        raise InputFormatError(f"malformed Result file ({type(exc).__name__}: {exc})",
                               path=path) from None
    check_result(result, path)
    return result


def _first_bad(mask: np.ndarray) -> Tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(mask)[0])


def check_result(result, path=None) -> None:
    """Raise :class:`InvalidValueError` (naming frame / joint) where the bake needs finite data."""
    src = path or result.source or None
    if result.n_frames < 1:
        raise InvalidValueError("the result has no frames", path=src)
    if not (math.isfinite(result.fps) and result.fps > 0):
        raise InvalidValueError(f"fps must be positive, got {result.fps}", path=src)
    for seg in SEGMENTS:
        for j in (seg.proximal,) + seg.distal:
            if j not in result.joints:
                raise InvalidValueError(f"the result lacks joint '{j}' of segment "
                                        f"'{seg.name}'", path=src)
    bad = ~np.isfinite(result.positions).all(axis=2)
    if bad.any():
        f, j = _first_bad(bad)
        raise InvalidValueError("non-finite joint position", path=src, frame=f,
                                joint=result.joints[j])
    for name in ("torques", "foot_forces", "lumbar_torque"):
        a = np.asarray(getattr(result, name))
        if not np.isfinite(a).all():
            raise InvalidValueError(f"non-finite {name}", path=src,
                                    frame=_first_bad(~np.isfinite(a))[0])
    cam = result.camera
    if cam is not None:
        if cam.model not in ("weak_perspective", "perspective"):
            raise InvalidValueError(f"unknown camera model {cam.model!r}", path=src)
        w, h = (int(v) for v in cam.image_size)
        if w <= 0 or h <= 0:
            raise InvalidValueError(f"camera image size must be positive, got {(w, h)}",
                                    path=src)
        k = np.asarray(cam.scale if cam.model == "weak_perspective" else cam.focal_px, float)
        arrays = dict(position=np.asarray(cam.position, float).reshape(len(k), -1),
                      rotation=np.asarray(cam.rotation, float).reshape(len(k), -1),
                      scale=k[:, None])
        for name, a in arrays.items():
            ok = np.isfinite(a).all(axis=1)
            if name == "scale":
                ok &= k > 0
            if not ok.all():
                label = name if name != "scale" else (
                    "scale" if cam.model == "weak_perspective" else "focal_px")
                raise InvalidValueError(f"camera {label} is not finite and positive", path=src,
                                        frame=int(np.flatnonzero(~ok)[0]))
        pp = getattr(cam, "principal_point", None)
        if pp is not None and not (len(pp) == 2 and np.isfinite(np.asarray(pp, float)).all()):
            raise InvalidValueError(f"camera principal point must be 2 finite numbers, got {pp}",
                                    path=src)
        try:
            nearest_rotations(np.asarray(cam.rotation, float))
        except InvalidValueError as exc:
            raise InvalidValueError(exc.message, path=src, frame=exc.frame) from None


# --------------------------------------------------------------------------- rotations


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of rotation matrices ``R`` (..., 3, 3), batched.

    The largest of the four candidate components is computed first (Shepperd's method), so the
    result is accurate for every rotation; ``w >= 0`` is not enforced (see
    :func:`continuous_quaternions`).
    """
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([tr, m00, m11, m22], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    # w largest
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    qw = np.stack([0.25 * s, (R[..., 2, 1] - R[..., 1, 2]) / s, (R[..., 0, 2] - R[..., 2, 0]) / s,
                   (R[..., 1, 0] - R[..., 0, 1]) / s], axis=-1)
    s = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-300)) * 2.0
    qx = np.stack([(R[..., 2, 1] - R[..., 1, 2]) / s, 0.25 * s, (R[..., 0, 1] + R[..., 1, 0]) / s,
                   (R[..., 0, 2] + R[..., 2, 0]) / s], axis=-1)
    s = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 1e-300)) * 2.0
    qy = np.stack([(R[..., 0, 2] - R[..., 2, 0]) / s, (R[..., 0, 1] + R[..., 1, 0]) / s, 0.25 * s,
                   (R[..., 1, 2] + R[..., 2, 1]) / s], axis=-1)
    s = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 1e-300)) * 2.0
    qz = np.stack([(R[..., 1, 0] - R[..., 0, 1]) / s, (R[..., 0, 2] + R[..., 2, 0]) / s,
                   (R[..., 1, 2] + R[..., 2, 1]) / s, 0.25 * s], axis=-1)
    for i, cand_q in enumerate((qw, qx, qy, qz)):
        sel = k == i
        q[sel] = cand_q[sel]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (w, x, y, z) (..., 4) (normalised first)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 (time) so consecutive quaternions are in the same hemisphere
    (``q`` and ``-q`` are one rotation; interpolating between opposite signs spins the long
    way round)."""
    q = np.array(q, dtype=float, copy=True)
    for f in range(1, q.shape[0]):
        flip = np.sum(q[f] * q[f - 1], axis=-1) < 0
        q[f][flip] *= -1.0
    return q


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def _frame(y: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations with columns (X, Y, Z): Y = ``y``, X = ``x_ref`` made orthogonal."""
    x = x_ref - np.sum(x_ref * y, axis=-1, keepdims=True) * y
    bad = np.linalg.norm(x, axis=-1) < 1e-9
    if bad.any():  # x_ref parallel to the bone: any perpendicular axis
        alt = np.where(np.abs(y[bad, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        x[bad] = alt - np.sum(alt * y[bad], axis=-1, keepdims=True) * y[bad]
    x = _unit(x)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def segment_geometry(positions: np.ndarray, joints: Sequence[str]):
    """Heads, tails and bone frames of the 13 segments per frame.

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
        Finite joint positions, m.
    joints : sequence of str
        Canonical names of the J columns.

    Returns
    -------
    heads, tails : ndarray, shape (F, 13, 3)
    rotations : ndarray, shape (F, 13, 3, 3)
        Bone frames as columns (X, Y, Z), Y along head -> tail (see the module docstring).
    """
    P = np.asarray(positions, dtype=float)
    idx = {j: i for i, j in enumerate(joints)}

    def p(name):
        return P[:, idx[name]]

    heads = np.stack([p(s.proximal) for s in SEGMENTS], axis=1)
    tails = np.stack([p(s.distal[0]) for s in SEGMENTS], axis=1)
    ys = _unit(tails - heads)
    seg = {s.name: i for i, s in enumerate(SEGMENTS)}
    R = np.empty(heads.shape[:2] + (3, 3))

    def put(name, x_ref):
        R[:, seg[name]] = _frame(ys[:, seg[name]], x_ref)

    put("pelvis", p("r_hip") - p("l_hip"))
    put("trunk", p("r_shoulder") - p("l_shoulder"))
    trunk_x = R[:, seg["trunk"], :, 0]
    put("head", trunk_x)
    for side in ("l", "r"):
        hinge = np.cross(p(f"{side}_ankle") - p(f"{side}_knee"),
                         p(f"{side}_toe") - p(f"{side}_ankle"))
        for part in ("shank", "thigh", "foot"):
            put(f"{side}_{part}", hinge)
        elbow = np.cross(_unit(p(f"{side}_elbow") - p(f"{side}_shoulder")),
                         _unit(p(f"{side}_wrist") - p(f"{side}_elbow")))
        size = np.linalg.norm(elbow, axis=-1, keepdims=True)  # sin of the elbow angle
        w = np.clip(size / 0.3, 0.0, 1.0)  # trust the hinge from ~17 degrees of flexion on
        ref = w * _unit(elbow) + (1.0 - w) * trunk_x
        put(f"{side}_upper_arm", ref)
        put(f"{side}_forearm", ref)
    return heads, tails, R


def _matrices(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    M = np.zeros(R.shape[:-2] + (4, 4))
    M[..., :3, :3] = R
    M[..., :3, 3] = t
    M[..., 3, 3] = 1.0
    return M


@dataclass
class ArmaturePlan:
    """Rest geometry and per-frame pose of the segment armature."""

    names: Tuple[str, ...]
    parents: Tuple[int, ...]
    rest: np.ndarray        # (13, 4, 4) rest matrices (armature space), from the first frame
    lengths: np.ndarray     # (13,) mean segment lengths, m
    heads: np.ndarray       # (F, 13, 3) joint positions the bone heads must reach
    tails: np.ndarray       # (F, 13, 3)
    rotations: np.ndarray   # (F, 13, 3, 3) bone frames

    def pose(self, rest: "np.ndarray | None" = None):
        """Pose-bone channels reproducing ``heads`` / ``rotations``.

        Parameters
        ----------
        rest : ndarray (13, 4, 4), optional
            The rest matrices Blender actually stored (``Bone.matrix_local``, float32); default
            :attr:`rest`.

        Returns
        -------
        quaternions : (F, 13, 4) ``rotation_quaternion`` (w, x, y, z), sign-continuous in time.
        locations : (F, 13, 3) ``location`` (the root's always matters; children's only where
            :meth:`keyed_locations` says so).
        y_scale : (F, 13) ``scale[1]`` (1 except leaf bones of varying length).
        """
        rest = self.rest if rest is None else np.asarray(rest, dtype=float)
        posed = _matrices(self.rotations, self.heads)  # (F, 13, 4, 4), armature = world
        F, n = posed.shape[:2]
        basis = np.empty_like(posed)
        for b in range(n):
            p = self.parents[b]
            if p < 0:
                basis[:, b] = np.linalg.solve(rest[b], posed[:, b])
            else:
                offset = np.linalg.solve(rest[p], rest[b])   # rest_p^-1 rest_b
                rel = np.linalg.solve(posed[:, p], posed[:, b])  # pose_p^-1 pose_b
                basis[:, b] = np.linalg.solve(offset, rel)
        quats = continuous_quaternions(matrix_to_quaternion(basis[..., :3, :3]))
        locs = basis[..., :3, 3].copy()
        lengths = np.linalg.norm(self.tails - self.heads, axis=-1)
        rest_len = self.lengths
        y_scale = np.ones((F, n))
        for b in self.leaf_bones():
            if np.abs(lengths[:, b] - rest_len[b]).max() > LOCATION_TOLERANCE:
                y_scale[:, b] = lengths[:, b] / rest_len[b]
        return quats, locs, y_scale

    def leaf_bones(self) -> List[int]:
        return [b for b in range(len(self.names)) if b not in self.parents]

    @staticmethod
    def keyed_locations(locations: np.ndarray) -> List[int]:
        """Bones whose ``location`` is keyed: the root and children that would miss their
        joint by more than :data:`LOCATION_TOLERANCE` without it."""
        off = np.abs(locations).max(axis=(0, 2))
        return [b for b in range(locations.shape[1])
                if SEGMENT_PARENT[b] < 0 or off[b] > LOCATION_TOLERANCE]


def plan_armature(result) -> ArmaturePlan:
    """:class:`ArmaturePlan` of a Result's simulated joint positions (rest = first frame)."""
    heads, tails, R = segment_geometry(result.positions, result.joints)
    lengths = np.linalg.norm(tails - heads, axis=-1).mean(axis=0)
    rest = _matrices(R[0], heads[0])
    return ArmaturePlan(SEGMENT_NAMES, SEGMENT_PARENT, rest, lengths, heads, tails, R)


# --------------------------------------------------------------------------- GRF, torques


def rotation_z_to(v: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) turning +Z onto the directions ``v`` (..., 3) (zero vectors: +Z)."""
    d = _unit(np.asarray(v, dtype=float))
    zero = np.linalg.norm(v, axis=-1) < 1e-12
    d[zero] = (0.0, 0.0, 1.0)
    # q = (1 + z.d, z x d) normalised; z x d = (-d_y, d_x, 0)
    q = np.stack([1.0 + d[..., 2], -d[..., 1], d[..., 0], np.zeros(d.shape[:-1])], axis=-1)
    down = q[..., 0] < 1e-9  # d = -Z: half a turn about X
    q[down] = (0.0, 1.0, 0.0, 0.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


@dataclass
class GRFPlan:
    """Per foot (``core.result.FEET`` order) arrow transforms per frame."""

    location: np.ndarray    # (F, 2, 3) centre of pressure (held where unloaded)
    quaternion: np.ndarray  # (F, 2, 4) +Z onto the force
    scale: np.ndarray       # (F, 2, 3) (1, 1, |F| / grf_scale), 0 where unloaded
    loaded: np.ndarray      # (F, 2) bool
    magnitude: np.ndarray   # (F, 2) |F|, N


def plan_grf(result, settings: BakeSettings) -> GRFPlan:
    """Arrows at the centre of pressure along the force, hidden (scale 0) when unloaded."""
    force = np.asarray(result.foot_forces, dtype=float)
    cop = np.asarray(result.cop, dtype=float)
    mag = np.linalg.norm(force, axis=-1)
    loaded = np.isfinite(cop).all(axis=-1) & (mag >= settings.grf_threshold) & (mag > 0)
    loc = np.empty_like(cop)
    for foot in range(2):
        # where unloaded, hold the last loaded CoP (else the first one; else under the ankle)
        ok = np.flatnonzero(loaded[:, foot])
        if ok.size:
            src = ok[np.clip(np.searchsorted(ok, np.arange(len(cop)), side="right") - 1,
                             0, None)]
            loc[:, foot] = cop[src, foot]
        else:
            ankle = result.positions[:, result.joints.index(("l_ankle", "r_ankle")[foot])]
            loc[:, foot] = ankle * (1.0, 1.0, 0.0)
    quat = continuous_quaternions(rotation_z_to(force))
    length = mag / settings.grf_scale
    scale = np.stack([np.ones_like(length), np.ones_like(length), length], axis=-1)
    scale[~loaded] = 0.0
    return GRFPlan(loc, quat, scale, loaded, mag)


@dataclass
class TorquePlan:
    """Per torque joint (:data:`TORQUE_JOINTS`) sphere location and radius per frame."""

    joints: Tuple[str, ...]
    location: np.ndarray   # (F, 12, 3)
    magnitude: np.ndarray  # (F, 12) N m
    radius: np.ndarray     # (F, 12) m


def torque_magnitudes(torques: np.ndarray) -> np.ndarray:
    """(F, 12) Euclidean norm of each torque joint's DOF torques, N m."""
    t = np.asarray(torques, dtype=float)
    return np.stack([np.linalg.norm(t[:, list(c)], axis=1) for c in TORQUE_COLUMNS], axis=1)


def plan_torques(result, settings: BakeSettings) -> TorquePlan:
    mag = torque_magnitudes(result.torques)
    loc = result.positions[:, [result.joints.index(j) for j in TORQUE_JOINTS]]
    return TorquePlan(TORQUE_JOINTS, loc, mag, mag / settings.torque_scale)


# --------------------------------------------------------------------------- camera

#: OpenCV camera axes (x right, y down, z forward) -> Blender's (x right, y up, looks along -z).
CV_TO_BLENDER = np.diag([1.0, -1.0, -1.0])


@dataclass
class CameraPlan:
    """Blender camera per frame."""

    type: str                 # 'ORTHO' or 'PERSP'
    location: np.ndarray      # (F, 3)
    quaternion: np.ndarray    # (F, 4) object rotation (camera -> world)
    ortho_scale: np.ndarray   # (F,) view width in m (ORTHO)
    lens: np.ndarray          # (F,) focal length in mm (PERSP)
    image_size: Tuple[int, int]
    shift: Tuple[float, float] = (0.0, 0.0)  # Blender's shift_x, shift_y (principal point)
    sensor_width: float = SENSOR_WIDTH_MM


def nearest_rotations(R: np.ndarray) -> np.ndarray:
    """Closest proper rotations (SVD) to (F, 3, 3) matrices; raises where far from one."""
    u, _, vt = np.linalg.svd(R)
    Q = u @ vt
    det = np.linalg.det(Q)
    err = np.abs(Q - R).max(axis=(1, 2))
    bad = (det < 0) | (err > 0.05)
    if bad.any():
        raise InvalidValueError("camera rotation is not a rotation matrix",
                                frame=int(np.flatnonzero(bad)[0]))
    return Q


def plan_camera(camera) -> CameraPlan:
    """Blender camera of a :class:`core.result.CameraPath`.

    The world-to-camera rotation ``R`` (OpenCV rows) gives the camera-to-world rotation of
    Blender's camera object ``R^T diag(1, -1, -1)``.  Weak perspective (``scale`` s px/m):
    an orthographic camera whose view is ``W / s`` metres wide; perspective (``focal_px`` f):
    ``lens = f * 36 mm / W``; both with the sensor fit horizontal.  A principal point
    ``(cx, cy)`` off the image centre becomes the lens shift ``((W/2 - cx) / W, (cy - H/2) / W)``
    (Blender's shift is in units of the fitted sensor side, the width here).
    """
    w, h = (int(v) for v in camera.image_size)
    pp = getattr(camera, "principal_point", None)
    cx, cy = (0.5 * w, 0.5 * h) if pp is None else (float(pp[0]), float(pp[1]))
    shift = ((0.5 * w - cx) / w, (cy - 0.5 * h) / w)
    R = nearest_rotations(np.asarray(camera.rotation, dtype=float))
    cam_to_world = np.swapaxes(R, 1, 2) @ CV_TO_BLENDER
    quat = continuous_quaternions(matrix_to_quaternion(cam_to_world))
    loc = np.asarray(camera.position, dtype=float)
    F = loc.shape[0]
    if camera.model == "weak_perspective":
        return CameraPlan('ORTHO', loc, quat, w / np.asarray(camera.scale, float),
                          np.full(F, np.nan), (w, h), shift)
    return CameraPlan('PERSP', loc, quat, np.full(F, np.nan),
                      np.asarray(camera.focal_px, float) * SENSOR_WIDTH_MM / w, (w, h), shift)


# --------------------------------------------------------------------------- curves, summary


def torque_property(dof: str) -> str:
    return f"tau_{dof} [N m]"


def grf_property(side: str, axis: str) -> str:
    return f"grf_{side}_{axis} [N]"


LUMBAR_PROPERTY = "tau_lumbar [N m]"
ELV_PROPERTY = "E_lv [N^2 m^2]"


def property_curves(result) -> Dict[str, np.ndarray]:
    """Custom properties keyed on the armature: name (with unit) -> (F,) values.

    Torques of the 23 internal DOF (the 6 root entries are zero by the model), the 3 GRF
    components per foot, the lumbar torque and the running lumbar effort
    ``E_lv(t) = sum_{t' <= t} tau_lv(t')^2`` (its last value is the sum of Sec. 6.3).
    """
    out: Dict[str, np.ndarray] = {}
    for i in INTERNAL_DOF:
        out[torque_property(DOF_NAMES[i])] = result.torques[:, i]
    for foot, side in enumerate(FOOT_SIDES):
        for a, axis in enumerate("xyz"):
            out[grf_property(side, axis)] = result.foot_forces[:, foot, a]
    lumbar = np.asarray(result.lumbar_torque, dtype=float)
    out[LUMBAR_PROPERTY] = lumbar
    out[ELV_PROPERTY] = np.cumsum(lumbar ** 2)
    return out


def summarize(result) -> dict:
    """The Result's summary for the panel's results box: :func:`core.analysis.summary`
    (JSON-ready, NaN -> None)."""
    from ..core.analysis import summary

    return summary(result)


def _num(v, fmt: str) -> str:
    return "n/a" if v is None else format(v, fmt)


def summary_lines(summary: dict, n_torques: int = 4) -> List[str]:
    """The results box as text lines (the panel draws these) from :func:`summarize`'s dict:
    frames, reprojection residual, the largest peak joint torques (N m and N m/kg), peak
    vertical GRF (N and body weights, total and per foot), E_lv, distance to the training set."""
    s = summary
    lines = [f"{s['frames']} frames at {s['fps']:g} fps ({s['duration_s']:.2f} s)"
             + (f", {s['category']}" if s.get("category") else "")]
    res = f"Reprojection: {_num(s.get('reprojection_px'), '.2f')} px"
    if s.get("camera_residual_px") is not None:
        res += f" (camera {s['camera_residual_px']:.2f} px)"
    lines.append(res)
    peaks = s.get("peak_joint_torque_Nm", {})
    per_kg = s.get("peak_joint_torque_Nm_per_kg", {})
    ranked = sorted((j for j in peaks if peaks[j] is not None), key=lambda j: -peaks[j])
    for j in ranked[:n_torques]:
        lines.append(f"Peak {j}: {peaks[j]:.1f} N m ({_num(per_kg.get(j), '.2f')} N m/kg)")
    n, bw = s.get("peak_vertical_grf_N", {}), s.get("peak_vertical_grf_bw", {})
    lines.append(f"Peak vertical GRF: {_num(n.get('total'), '.0f')} N "
                 f"({_num(bw.get('total'), '.2f')} BW)")
    lines.append(f"  left {_num(n.get('l_foot'), '.0f')} N ({_num(bw.get('l_foot'), '.2f')} BW), "
                 f"right {_num(n.get('r_foot'), '.0f')} N ({_num(bw.get('r_foot'), '.2f')} BW)")
    elv = f"E_lv: {_num(s.get('e_lv_N2m2'), '.4g')} N^2 m^2"
    if s.get("lifts"):
        elv += f" ({s['lifts']} lifts)"
    lines.append(elv)
    lines.append(f"Distance to training set: {_num(s.get('knn_distance'), '.3g')}")
    return lines


def summary_json(result) -> str:
    return json.dumps(summarize(result))


__all__: Sequence[str] = (
    "BakeSettings", "load_result", "check_result", "matrix_to_quaternion",
    "quaternion_to_matrix", "continuous_quaternions", "segment_geometry", "ArmaturePlan",
    "plan_armature", "rotation_z_to", "GRFPlan", "plan_grf", "TorquePlan", "plan_torques",
    "torque_magnitudes", "CameraPlan", "plan_camera", "property_curves", "summarize",
    "summary_lines", "summary_json", "SEGMENT_NAMES", "SEGMENT_PARENT", "TORQUE_JOINTS",
)
