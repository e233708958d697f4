"""Create Blender data from an :class:`~.convert.AnimationPlan`, all or nothing.

Every data-block made here is recorded in a :class:`Created` ledger the moment it exists; if
anything fails midway, :meth:`Created.remove` deletes them again, newest first, so a failed import
leaves the file's objects, meshes, collections and actions exactly as they were.

What an import creates (custom properties ``mk_*`` let later stages and tests find things):

* a collection named after the file, linked to the scene's master collection
  (``mk_kind`` = "tracks2d" / "motion3d", ``mk_source``, ``mk_first_frame``, ``mk_fps``,
  ``mk_bounds``);
* 2D tracks: an image-sized plane ``<name>.image`` (mesh in the XZ plane, see
  :mod:`.convert` for the pixel -> scene mapping; ``mk_image_size``, ``mk_pixels_per_unit``) and
  one sphere empty per joint ``<name>.<joint>`` parented to it;
* 3D motion: a plain-axes root empty ``<name>.root`` and one sphere empty per joint parented to it;
* joint empties carry ``mk_joint`` (the canonical joint name) and are keyed through
  :func:`.anim.animate_objects` (one action per import on Blender 4.4+).
"""
from __future__ import annotations

from typing import List

import bpy

from . import anim
from .convert import AnimationPlan

TRACK_MARKER_SIZE = 0.012  # fraction of the image height
MOCAP_MARKER_SIZE = 0.03   # metres


class Created:
    """Ledger of the data-blocks an import has made so far."""

    def __init__(self) -> None:
        self.objects: List[bpy.types.Object] = []
        self.meshes: List[bpy.types.Mesh] = []
        self.collections: List[bpy.types.Collection] = []
        self.actions: List[bpy.types.Action] = []

    def remove(self) -> None:
        """Delete everything recorded, newest first (objects before their data)."""
        for obj in reversed(self.objects):
            bpy.data.objects.remove(obj, do_unlink=True)
        for action in reversed(self.actions):
            bpy.data.actions.remove(action)
        for mesh in reversed(self.meshes):
            bpy.data.meshes.remove(mesh)
        for coll in reversed(self.collections):
            bpy.data.collections.remove(coll)
        self.objects.clear()
        self.actions.clear()
        self.meshes.clear()
        self.collections.clear()


def _new_collection(scene, plan: AnimationPlan, created: Created):
    coll = bpy.data.collections.new(plan.name)
    created.collections.append(coll)
    coll["mk_kind"] = plan.kind
    coll["mk_source"] = plan.source
    coll["mk_first_frame"] = plan.first_frame
    coll["mk_fps"] = plan.fps
    coll["mk_bounds"] = list(plan.bounds)
    scene.collection.children.link(coll)
    return coll


def _new_object(name: str, data, coll, created: Created):
    obj = bpy.data.objects.new(name, data)
    created.objects.append(obj)
    coll.objects.link(obj)
    return obj


def _image_plane(plan: AnimationPlan, coll, created: Created):
    name = f"{plan.name}.image"
    mesh = bpy.data.meshes.new(name)
    created.meshes.append(mesh)
    # corners: top-left, top-right, bottom-right, bottom-left; the face's normal points to -Y
    mesh.from_pydata([tuple(map(float, c)) for c in plan.image_corners], [], [(3, 2, 1, 0)])
    uv = mesh.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", [0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0])
    mesh.update()
    plane = _new_object(name, mesh, coll, created)
    plane["mk_image_size"] = list(plan.image_wh)
    plane["mk_pixels_per_unit"] = plan.pixels_per_unit
    plane.display_type = 'WIRE'
    plane.hide_render = False
    return plane


def _markers(plan: AnimationPlan, parent, coll, size: float, created: Created) -> None:
    objects = []
    for m in plan.markers:
        obj = _new_object(f"{plan.name}.{m.joint}", None, coll, created)
        obj.empty_display_type = 'SPHERE'
        obj.empty_display_size = size
        obj["mk_joint"] = m.joint
        obj.parent = parent  # the parent sits at the origin, unrotated: no parent inverse needed
        obj.location = m.rest_location
        objects.append(obj)
    anim.animate_objects(f"{plan.name}", [(o, m.channels) for o, m in zip(objects, plan.markers)],
                         created.actions)


def build_tracks(context, plan: AnimationPlan) -> "bpy.types.Collection":
    """Image plane + one keyed empty per joint, in a new collection (see the module docstring)."""
    created = Created()
    try:
        coll = _new_collection(context.scene, plan, created)
        coll["mk_image_size"] = list(plan.image_wh)
        coll["mk_pixels_per_unit"] = plan.pixels_per_unit
        plane = _image_plane(plan, coll, created)
        height = plan.image_wh[1] / plan.pixels_per_unit
        _markers(plan, plane, coll, TRACK_MARKER_SIZE * height, created)
    except BaseException:
        created.remove()
        raise
    return coll


def build_motion(context, plan: AnimationPlan) -> "bpy.types.Collection":
    """Root empty + one keyed empty per joint, in a new collection (see the module docstring)."""
    created = Created()
    try:
        coll = _new_collection(context.scene, plan, created)
        root = _new_object(f"{plan.name}.root", None, coll, created)
        root.empty_display_type = 'PLAIN_AXES'
        root.empty_display_size = 0.25
        _markers(plan, root, coll, MOCAP_MARKER_SIZE, created)
    except BaseException:
        created.remove()
        raise
    return coll


def set_scene_timing(scene, plan: AnimationPlan) -> None:
    """Scene frame rate and frame range to match the plan (29.97 Hz -> fps 30, fps_base 1.001)."""
    from .convert import scene_fps

    fps, base = scene_fps(plan.fps)
    scene.render.fps = fps
    scene.render.fps_base = base
    scene.frame_start = plan.first_frame
    scene.frame_end = plan.last_frame
