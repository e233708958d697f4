"""Bake a pipeline :class:`core.result.Result` into the scene, all or nothing.

:func:`bake_result` is the one entry point (the ``monokinetics.bake_result`` operator calls it
with a Result loaded from an npz, the Run operator with the Result it computed).  Every number is
planned first in :mod:`.bake_plan` (numpy); this module only creates data-blocks and keys them in
bulk through :mod:`.anim`.

What one bake creates, all in ONE collection ``"<name> result"`` linked to the scene (custom
properties ``mk_kind = "result"``, ``mk_key`` (what a re-bake replaces), ``mk_bake`` (an id on
every data-block the bake made), ``mk_source``, ``mk_summary`` (JSON of
:func:`.bake_plan.summarize`)):

* ``<name>.armature``: one bone per body segment (``core.skeleton.SEGMENTS`` names), keyed per
  frame (see :mod:`.bake_plan` for the bone frames), with the keyed custom properties
  ``"tau_<dof> [N m]"``, ``"grf_<l|r>_<x|y|z> [N]"``, ``"tau_lumbar [N m]"``,
  ``"E_lv [N^2 m^2]"`` (Graph Editor curves);
* ``<name>.ground``: a plane at z = 0 under the motion;
* ``<name>.grf.l_foot`` / ``.r_foot``: orange arrows (one shared unit mesh along +Z) at the
  centre of pressure, along the force, ``|F| / grf_scale`` long, scale 0 while unloaded;
* ``<name>.torque.<joint>``: red emissive spheres (one shared unit mesh) of radius
  ``|tau| / torque_scale`` on the 12 internal joints;
* ``<name>.camera`` (made the scene camera; the render resolution becomes the image size) and
  ``<name>.camera_path`` (a poly-spline curve through the camera positions, not rendered), when
  the result has a camera path and the setting is on;
* ``<name>.nrsfm`` (grey skin-modifier skeleton, hooked to) ``<name>.nrsfm.<joint>`` empties:
  the rough NRSfM reconstruction, when the setting is on.

The scene's frame rate and range follow the result.  Re-baking with the same key replaces only
the collection of that key, after the new bake succeeded; a failure removes everything the
failed bake made, so the file is as it was.
"""
from __future__ import annotations

import json
import uuid
from contextlib import contextmanager
from typing import Dict, List, Optional, Sequence, Tuple

import bpy
import numpy as np

from . import anim
from .bake_plan import (BakeSettings, ELV_PROPERTY, LUMBAR_PROPERTY, plan_armature, plan_camera,
                        plan_grf, plan_torques, property_curves, summarize)
from .convert import Channel, marker_channels, scene_fps, short_name

KIND = "result"
TORQUE_COLOR = (0.85, 0.05, 0.03, 1.0)
GRF_COLOR = (1.0, 0.45, 0.05, 1.0)
NRSFM_COLOR = (0.55, 0.55, 0.55, 1.0)
GROUND_COLOR = (0.75, 0.75, 0.72, 1.0)
PATH_COLOR = (0.15, 0.45, 0.9, 1.0)
ARROW_SHAFT_RADIUS = 0.02   # m
ARROW_HEAD_RADIUS = 0.045   # m
NRSFM_RADIUS = 0.012        # m, skin radius of the grey skeleton
PROPERTY_GROUP = "MonoKinetics"

#: Results baked in this session, by bake id (the export operators use them).
_RESULTS: Dict[str, object] = {}


class Ledger:
    """Every data-block a bake has made so far (removed again, all at once, on failure), each
    tagged ``mk_bake`` with the bake's id, with the name it was asked to have."""

    def __init__(self, bake_id: str) -> None:
        self.bake_id = bake_id
        self.ids: List[bpy.types.ID] = []
        self.actions: List[bpy.types.Action] = []  # filled by anim.animate_objects
        self.intended: Dict[bpy.types.ID, str] = {}

    def new(self, group: str, name: str, *args):
        """``bpy.data.<group>.new(name, *args)``, recorded."""
        return self.add(getattr(bpy.data, group).new(name, *args), name)

    def add(self, id_block, name: Optional[str] = None):
        self.ids.append(id_block)
        id_block["mk_bake"] = self.bake_id
        self.intended[id_block] = name or id_block.name
        return id_block

    def remove(self) -> None:
        ids = [i for i in self.ids + self.actions if i is not None]
        self.ids.clear()
        self.actions.clear()
        self.intended.clear()
        if ids:
            bpy.data.batch_remove(ids=ids)

    def restore_names(self) -> None:
        """Give every data-block the name it asked for (once a replaced bake freed it)."""
        for id_block, wanted in self.intended.items():
            if id_block.name != wanted:
                id_block.name = wanted
        for id_block in self.intended:  # Blender 4.4+: slots are named after their ID
            adt = getattr(id_block, "animation_data", None)
            slot = getattr(adt, "action_slot", None) if adt is not None else None
            if slot is not None and slot.name_display != id_block.name:
                slot.name_display = id_block.name


# --------------------------------------------------------------------------- small builders


def _material(name: str, color, ledger: Ledger, *, emission: float = 0.0):
    mat = ledger.new("materials", name)
    mat.diffuse_color = color  # Workbench / viewport
    if mat.node_tree is None:  # Blender < 5.0
        mat.use_nodes = True
    bsdf = next((n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled"),
                None)
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = color
        if emission > 0:
            bsdf.inputs["Emission Color"].default_value = color
            bsdf.inputs["Emission Strength"].default_value = emission
    return mat


def _mesh_from_bmesh(name: str, fill, ledger: Ledger, material=None, smooth: bool = True):
    import bmesh

    mesh = ledger.new("meshes", name)
    bm = bmesh.new()
    try:
        fill(bm)
        bm.to_mesh(mesh)
    finally:
        bm.free()
    if smooth:
        mesh.polygons.foreach_set("use_smooth", [True] * len(mesh.polygons))
    if material is not None:
        mesh.materials.append(material)
    mesh.update()
    return mesh


def _unit_sphere(bm) -> None:
    import bmesh

    bmesh.ops.create_uvsphere(bm, u_segments=24, v_segments=12, radius=1.0)


def _unit_arrow(bm) -> None:
    """Arrow from the origin to (0, 0, 1): shaft to z = 0.8, cone head to z = 1."""
    import bmesh
    from mathutils import Matrix

    bmesh.ops.create_cone(bm, cap_ends=True, segments=12, radius1=ARROW_SHAFT_RADIUS,
                          radius2=ARROW_SHAFT_RADIUS, depth=0.8,
                          matrix=Matrix.Translation((0.0, 0.0, 0.4)))
    bmesh.ops.create_cone(bm, cap_ends=True, segments=12, radius1=ARROW_HEAD_RADIUS,
                          radius2=0.0, depth=0.2, matrix=Matrix.Translation((0.0, 0.0, 0.9)))


def _frames(n: int, first: int) -> np.ndarray:
    return first + np.arange(n, dtype=float)


def _vector_channels(path: str, values: np.ndarray, frames: np.ndarray, group: str,
                     indices: Sequence[int] = None) -> List[Channel]:
    values = np.asarray(values, dtype=float)
    idx = range(values.shape[1]) if indices is None else indices
    return [Channel(path, i, frames, values[:, i], "LINEAR", group) for i in idx]


@contextmanager
def _edit_mode(context, obj):
    """Edit mode on ``obj`` alone; selection and active object restored afterwards."""
    vl = context.view_layer
    if context.mode != 'OBJECT' and context.object is not None:
        bpy.ops.object.mode_set(mode='OBJECT')
    prev_active = vl.objects.active
    prev_selected = [o for o in vl.objects if o.select_get()]
    for o in prev_selected:
        o.select_set(False)
    obj.select_set(True)
    vl.objects.active = obj
    try:
        bpy.ops.object.mode_set(mode='EDIT')
        yield
    finally:
        if obj.mode != 'OBJECT':
            bpy.ops.object.mode_set(mode='OBJECT')
        obj.select_set(False)
        for o in prev_selected:
            o.select_set(True)
        vl.objects.active = prev_active


# --------------------------------------------------------------------------- the parts


class _Bake:
    """One bake in progress: names, the collection, the ledger, the channels to key."""

    def __init__(self, context, result, name: str, key: str, settings: BakeSettings) -> None:
        self.context = context
        self.result = result
        self.name = name
        self.key = key
        self.settings = settings
        self.ledger = Ledger(uuid.uuid4().hex[:12])
        self.frames = _frames(result.n_frames, settings.first_frame)
        self.items: List[Tuple[bpy.types.ID, List[Channel]]] = []
        self.coll = None
        self.armature = None
        self.camera = None

    def obj(self, suffix: str, data=None):
        obj = self.ledger.new("objects", f"{self.name}.{suffix}", data)
        self.coll.objects.link(obj)
        return obj

    def collection(self):
        coll = self.ledger.new("collections", f"{self.name} result")
        coll["mk_kind"] = KIND
        coll["mk_key"] = self.key
        coll["mk_source"] = str(self.result.source)
        coll["mk_first_frame"] = int(self.settings.first_frame)
        coll["mk_fps"] = float(self.result.fps)
        self.context.scene.collection.children.link(coll)
        self.coll = coll

    # armature ---------------------------------------------------------------------------
    def armature_object(self):
        from mathutils import Matrix

        plan = plan_armature(self.result)
        data = self.ledger.new("armatures", f"{self.name}.armature")
        data.display_type = 'OCTAHEDRAL'
        arm = self.obj("armature", data)
        arm.show_in_front = True
        arm["mk_role"] = "armature"
        with _edit_mode(self.context, arm):
            bones = []
            for b, bname in enumerate(plan.names):
                eb = data.edit_bones.new(bname)
                eb.head, eb.tail = (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)
                eb.matrix = Matrix(plan.rest[b].tolist())
                eb.length = float(plan.lengths[b])
                eb.use_connect = False
                bones.append(eb)
            for b, p in enumerate(plan.parents):
                if p >= 0:
                    bones[b].parent = bones[p]
        rest = np.array([np.array(data.bones[n].matrix_local) for n in plan.names])
        quats, locs, y_scale = plan.pose(rest)
        channels: List[Channel] = []
        keyed_loc = set(plan.keyed_locations(locs))
        for b, bname in enumerate(plan.names):
            path = f'pose.bones["{bname}"]'
            arm.pose.bones[bname].rotation_mode = 'QUATERNION'
            if b in keyed_loc:
                channels += _vector_channels(f"{path}.location", locs[:, b], self.frames, bname)
            channels += _vector_channels(f"{path}.rotation_quaternion", quats[:, b],
                                         self.frames, bname)
            if np.any(y_scale[:, b] != 1.0):
                channels.append(Channel(f"{path}.scale", 1, self.frames, y_scale[:, b],
                                        "LINEAR", bname))
        for prop, values in property_curves(self.result).items():
            arm[prop] = float(values[0])
            unit = prop[prop.rindex("[") + 1:-1]
            arm.id_properties_ui(prop).update(description=f"MonoKinetics result, {unit}")
            channels.append(Channel(f'["{prop}"]', 0, self.frames, values, "LINEAR",
                                    PROPERTY_GROUP))
        arm["mk_e_lv"] = float(self.result.e_lv)
        self.items.append((arm, channels))
        self.armature = arm

    # ground, arrows, spheres ------------------------------------------------------------------
    def ground(self):
        p = self.result.positions.reshape(-1, 3)
        lo, hi = p[:, :2].min(axis=0) - 1.0, p[:, :2].max(axis=0) + 1.0
        mesh = self.ledger.new("meshes", f"{self.name}.ground")
        mesh.from_pydata([(lo[0], lo[1], 0.0), (hi[0], lo[1], 0.0), (hi[0], hi[1], 0.0),
                          (lo[0], hi[1], 0.0)], [], [(0, 1, 2, 3)])
        mesh.materials.append(_material(f"{self.name} ground", GROUND_COLOR, self.ledger))
        mesh.update()
        obj = self.obj("ground", mesh)
        obj["mk_role"] = "ground"

    def grf_arrows(self):
        from ..core.result import FEET

        plan = plan_grf(self.result, self.settings)
        mat = _material(f"{self.name} GRF", GRF_COLOR, self.ledger, emission=1.0)
        mesh = _mesh_from_bmesh(f"{self.name}.grf_arrow", _unit_arrow, self.ledger, mat)
        for foot, fname in enumerate(FEET):
            obj = self.obj(f"grf.{fname}", mesh)
            obj["mk_role"] = "grf"
            obj["mk_foot"] = fname
            obj["mk_grf_scale [N/m]"] = float(self.settings.grf_scale)
            obj.rotation_mode = 'QUATERNION'
            group = f"GRF {fname}"
            self.items.append((obj, _vector_channels("location", plan.location[:, foot],
                                                     self.frames, group)
                               + _vector_channels("rotation_quaternion",
                                                  plan.quaternion[:, foot], self.frames, group)
                               + _vector_channels("scale", plan.scale[:, foot], self.frames,
                                                  group)))

    def torque_spheres(self):
        plan = plan_torques(self.result, self.settings)
        mat = _material(f"{self.name} torque", TORQUE_COLOR, self.ledger, emission=2.0)
        mesh = _mesh_from_bmesh(f"{self.name}.torque_sphere", _unit_sphere, self.ledger, mat)
        for j, joint in enumerate(plan.joints):
            obj = self.obj(f"torque.{joint}", mesh)
            obj["mk_role"] = "torque"
            obj["mk_joint"] = joint
            obj["mk_torque_scale [N m/m]"] = float(self.settings.torque_scale)
            r = np.repeat(plan.radius[:, j:j + 1], 3, axis=1)
            group = f"Torque {joint}"
            self.items.append((obj, _vector_channels("location", plan.location[:, j],
                                                     self.frames, group)
                               + _vector_channels("scale", r, self.frames, group)))

    # camera -------------------------------------------------------------------------------
    def camera_objects(self):
        cam_path = self.result.camera
        plan = plan_camera(cam_path)
        data = self.ledger.new("cameras", f"{self.name}.camera")
        data.type = plan.type
        data.sensor_fit = 'HORIZONTAL'
        data.sensor_width = plan.sensor_width
        data.shift_x, data.shift_y = plan.shift
        reach = np.linalg.norm(plan.location[:, None] - self.result.positions, axis=-1).max()
        data.clip_start = 0.01
        data.clip_end = float(max(100.0, 3.0 * reach))
        cam = self.obj("camera", data)
        cam["mk_role"] = "camera"
        cam["mk_camera_model"] = cam_path.model
        cam["mk_image_size"] = list(plan.image_size)
        cam.rotation_mode = 'QUATERNION'
        self.items.append((cam, _vector_channels("location", plan.location, self.frames,
                                                 "Camera")
                           + _vector_channels("rotation_quaternion", plan.quaternion,
                                              self.frames, "Camera")))
        if plan.type == 'ORTHO':
            data.ortho_scale = float(plan.ortho_scale[0])
            lens = Channel("ortho_scale", 0, self.frames, plan.ortho_scale, "LINEAR", "Camera")
        else:
            data.lens = float(plan.lens[0])
            lens = Channel("lens", 0, self.frames, plan.lens, "LINEAR", "Camera")
        self.items.append((data, [lens]))
        self.camera = cam

        curve = self.ledger.new("curves", f"{self.name}.camera_path", 'CURVE')
        curve.dimensions = '3D'
        curve.bevel_depth = 0.01
        spline = curve.splines.new('POLY')
        n = plan.location.shape[0]
        spline.points.add(n - 1)
        co = np.column_stack([plan.location, np.ones(n)])
        spline.points.foreach_set("co", co.astype(np.float32).ravel())
        curve.materials.append(_material(f"{self.name} camera path", PATH_COLOR, self.ledger))
        path = self.obj("camera_path", curve)
        path["mk_role"] = "camera_path"
        path.hide_render = True  # a viewport guide: through the camera's own eyes it is a line

    # NRSfM ----------------------------------------------------------------------------------
    def nrsfm_skeleton(self):
        from mathutils import Matrix

        from ..core.skeleton import bone_index_pairs

        res = self.result
        pos = np.asarray(res.nrsfm_positions, dtype=float)
        valid = np.isfinite(pos).all(axis=2)
        rest = np.zeros((len(res.joints), 3))
        empties = []
        for j, joint in enumerate(res.joints):
            chans = marker_channels(pos[:, j], valid[:, j], self.settings.first_frame)
            for c in chans:
                c.group = f"NRSfM {joint}"
            ok = np.flatnonzero(valid[:, j])
            rest[j] = pos[ok[0], j] if ok.size else 0.0
            e = self.obj(f"nrsfm.{joint}")
            e.empty_display_type = 'SPHERE'
            e.empty_display_size = 0.02
            e["mk_role"] = "nrsfm_joint"
            e["mk_joint"] = joint
            e.location = rest[j]
            self.items.append((e, chans))
            empties.append(e)
        mesh = self.ledger.new("meshes", f"{self.name}.nrsfm")
        mesh.from_pydata(rest.tolist(), bone_index_pairs(res.joints), [])
        mesh.materials.append(_material(f"{self.name} NRSfM", NRSFM_COLOR, self.ledger))
        mesh.update()
        obj = self.obj("nrsfm", mesh)
        obj["mk_role"] = "nrsfm"
        obj.color = NRSFM_COLOR
        for j, e in enumerate(empties):
            hook = obj.modifiers.new(f"hook {res.joints[j]}", 'HOOK')
            hook.object = e
            hook.vertex_indices_set([j])
            hook.center = rest[j]
            # the hook moves its vertex by the empty's motion relative to its rest location
            hook.matrix_inverse = Matrix.Translation(-rest[j])
        skin = obj.modifiers.new("skin", 'SKIN')
        skin.use_smooth_shade = True
        if len(mesh.skin_vertices):
            layer = mesh.skin_vertices[0].data
            layer.foreach_set("radius", [NRSFM_RADIUS] * (2 * len(layer)))

    # scene ----------------------------------------------------------------------------------
    def key_everything(self):
        action_name = f"{self.name} result"
        anim.animate_objects(action_name, self.items, self.ledger.actions)
        for action in self.ledger.actions:
            action["mk_bake"] = self.ledger.bake_id
        if len(self.ledger.actions) == 1:  # Blender 4.4+: one slotted action
            self.ledger.intended[self.ledger.actions[0]] = action_name


# --------------------------------------------------------------------------- public API


def find_bakes(key: Optional[str] = None) -> list:
    """Collections made by :func:`bake_result` (only those of ``key`` when given)."""
    return [c for c in bpy.data.collections if c.get("mk_kind") == KIND
            and (key is None or c.get("mk_key") == key)]


def remove_bake(coll, scene=None) -> None:
    """Delete a bake's collection and the data-blocks it made (objects a user put into the
    collection are unlinked from it, not deleted)."""
    bake_id = coll.get("mk_bake")
    scene = scene or bpy.context.scene
    for obj in list(coll.objects):
        if obj.get("mk_bake") != bake_id:
            if len(obj.users_collection) == 1:
                scene.collection.objects.link(obj)
            coll.objects.unlink(obj)
    objects = [o for o in bpy.data.objects if o.get("mk_bake") == bake_id]
    if objects:
        bpy.data.batch_remove(ids=objects)
    for group in ("cameras", "curves", "armatures", "meshes", "materials", "actions"):
        ids = [i for i in getattr(bpy.data, group) if i.get("mk_bake") == bake_id
               and i.users == 0]
        if ids:
            bpy.data.batch_remove(ids=ids)
    _RESULTS.pop(bake_id, None)
    bpy.data.collections.remove(coll)


def set_scene_timing(scene, fps: float, first_frame: int, n_frames: int) -> None:
    whole, base = scene_fps(fps)
    scene.render.fps = whole
    scene.render.fps_base = base
    scene.frame_start = first_frame
    scene.frame_end = first_frame + n_frames - 1


def bake_result(context, result, *, name: Optional[str] = None, key: Optional[str] = None,
                settings: Optional[BakeSettings] = None):
    """Bake ``result`` into the scene (see the module docstring); returns the new collection.

    Parameters
    ----------
    context : bpy.types.Context
    result : core.result.Result
    name : str, optional
        Name prefix of the collection and objects; default the stem of ``result.source``.
    key : str, optional
        What a re-bake replaces: the previous bake collection with the same key (default
        ``result.source``, else ``name``).
    settings : BakeSettings, optional

    Raises
    ------
    core.errors.MonoKineticsError
        On data the bake cannot draw; nothing is left behind.
    """
    from pathlib import Path

    from .bake_plan import check_result

    settings = settings or BakeSettings()
    settings.check()
    check_result(result)
    summary = json.dumps(summarize(result))  # before any data-block: it may refuse the result
    if name is None:
        name = Path(str(result.source)).stem if result.source else "result"
    name = short_name(name, limit=36)
    key = key or str(result.source) or name
    bake = _Bake(context, result, name, key, settings)
    try:
        bake.collection()
        bake.armature_object()
        bake.ground()
        bake.grf_arrows()
        bake.torque_spheres()
        if settings.camera and result.camera is not None:
            bake.camera_objects()
        if settings.nrsfm:
            bake.nrsfm_skeleton()
        bake.key_everything()
    except BaseException:
        bake.ledger.remove()
        raise
    coll = bake.coll
    coll["mk_bake"] = bake.ledger.bake_id
    coll["mk_summary"] = summary
    # the new bake exists: now replace the previous one of the same key, and take its names
    scene = context.scene
    for old in find_bakes(key):
        if old != coll:
            remove_bake(old, scene)
    bake.ledger.restore_names()
    set_scene_timing(scene, result.fps, settings.first_frame, result.n_frames)
    if bake.camera is not None:
        scene.camera = bake.camera
        scene.render.resolution_x, scene.render.resolution_y = bake.camera["mk_image_size"]
        scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
    if not (scene.frame_start <= scene.frame_current <= scene.frame_end):
        scene.frame_current = scene.frame_start
    _RESULTS[bake.ledger.bake_id] = result
    props = getattr(scene, "monokinetics", None)
    if props is not None:
        props.result_summary = coll["mk_summary"]
        props.result_bake = bake.ledger.bake_id
    vl = context.view_layer
    if bake.armature.name in vl.objects:
        bake.armature.select_set(True)
        vl.objects.active = bake.armature
    return coll


def current_result(context):
    """The Result of the scene's last bake (this session's, else reloaded from the panel's
    result file); raises :class:`core.errors.InputFormatError` when there is none."""
    from ..core.errors import InputFormatError
    from .bake_plan import load_result
    from .operators import resolve_path

    props = context.scene.monokinetics
    if props.result_bake in _RESULTS:
        return _RESULTS[props.result_bake]
    path = resolve_path(props.result_path)
    if not path:
        raise InputFormatError("no result to export: bake one first")
    return load_result(path)


__all__ = ("bake_result", "remove_bake", "find_bakes", "current_result", "set_scene_timing",
           "BakeSettings", "LUMBAR_PROPERTY", "ELV_PROPERTY")
