"""Operators: ``monokinetics.import_tracks`` (2D tracks), ``monokinetics.import_mocap``,
``monokinetics.bake_result`` (a pipeline Result), ``monokinetics.export_csv`` /
``monokinetics.export_opensim`` (the current Result through ``core.export``).

The imports and the bake follow one pattern: read the file with the core (pure numpy) and plan
every key (:mod:`.convert`, :mod:`.bake_plan`) *before* creating any data-block, then create the
data (:mod:`.build`, :mod:`.bake`: both remove what they made if anything fails), and only then
touch scene settings.  A
:class:`core.errors.MonoKineticsError` becomes ``self.report({'ERROR'}, message)`` and
``{'CANCELLED'}``, with the file's objects, collections and actions unchanged.
"""
from __future__ import annotations

import os
from pathlib import Path

import bpy
from bpy.props import StringProperty

from .properties import preferences

TRACK_GLOB = "*.csv;*.json;*.npz"
RESULT_GLOB = "*.npz"
MOCAP_GLOB = "*.bvh;*.c3d;*.trc;*.mot;*.sto;*.npz"
OPENPOSE_DEFAULT_FPS = 30.0  # used when an OpenPose folder is imported with Tracks FPS = 0


def resolve_path(path: str) -> str:
    """Absolute, normalised path ('//' is relative to the .blend file); '' stays ''."""
    if not path:
        return ""
    return os.path.normpath(bpy.path.abspath(path))


def tracks_source(path: str) -> str:
    """The file or folder to read as 2D tracks.

    Picking one per-frame OpenPose file (``*_keypoints.json``) in the file browser means its
    folder when that folder holds more than one such file.
    """
    p = Path(path)
    if p.is_file() and p.name.endswith("_keypoints.json"):
        if sum(1 for _ in p.parent.glob("*_keypoints.json")) > 1:
            return str(p.parent)
    return str(p)


class _ImportOperator:
    """Shared behaviour: run directly when a path is given, else open the file browser."""

    bl_options = {'REGISTER', 'UNDO'}

    filepath: StringProperty(
        name="File Path", description="File (or folder) to import", subtype='FILE_PATH',
        options={'SKIP_SAVE'})

    def invoke(self, context, event):
        if self.filepath:
            return self.execute(context)
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}


class MONOKINETICS_OT_import_tracks(_ImportOperator, bpy.types.Operator):
    """Import 2D joint tracks (CSV / JSON / OpenPose folder / .npz) onto an image plane"""

    bl_idname = "monokinetics.import_tracks"
    bl_label = "Import 2D Tracks"

    filter_glob: StringProperty(default=TRACK_GLOB, options={'HIDDEN'})

    def execute(self, context):
        from dataclasses import replace

        from ..core.errors import MonoKineticsError
        from ..core.io import detect_track_format, read_tracks
        from . import build, convert

        props = context.scene.monokinetics
        given = self.filepath or props.tracks_path
        path = resolve_path(given)
        if not path:
            self.report({'ERROR'}, "No 2D track file given: set one in the MonoKinetics panel")
            return {'CANCELLED'}
        assumed_fps = False
        try:
            source = tracks_source(path)
            if detect_track_format(source) == "openpose-json":
                # OpenPose folders store no frame rate: the reader needs one
                assumed_fps = props.fps_override <= 0
                fps = OPENPOSE_DEFAULT_FPS if assumed_fps else props.fps_override
                tracks = read_tracks(source, fps=fps)
            else:
                tracks = read_tracks(source)
            if props.fps_override > 0:
                tracks = replace(tracks, fps=props.fps_override)
            name = convert.short_name(Path(source).stem if Path(source).is_file()
                                      else Path(source).name)
            plan = convert.plan_tracks(tracks, name, first_frame=context.scene.frame_start,
                                       pixels_per_unit=preferences(context).pixels_per_unit)
            plan.source = source
            coll = build.build_tracks(context, plan)
        except MonoKineticsError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        except OSError as exc:
            self.report({'ERROR'}, f"{path}: {exc.strerror or exc}")
            return {'CANCELLED'}
        build.set_scene_timing(context.scene, plan)
        props.tracks_path = given
        props.tracks_info = convert.info_text(plan.info)
        if assumed_fps:
            self.report({'WARNING'}, f"OpenPose files store no frame rate: assumed "
                                     f"{OPENPOSE_DEFAULT_FPS:g} fps (set Tracks FPS to change it)")
        self.report({'INFO'}, f"MonoKinetics: imported '{coll.name}': {props.tracks_info}")
        return {'FINISHED'}


class MONOKINETICS_OT_import_mocap(_ImportOperator, bpy.types.Operator):
    """Import 3D motion capture (BVH / C3D / TRC / OpenSim / .npz) as one keyed empty per joint"""

    bl_idname = "monokinetics.import_mocap"
    bl_label = "Import Motion Capture"

    filter_glob: StringProperty(default=MOCAP_GLOB, options={'HIDDEN'})

    def execute(self, context):
        from ..core.errors import MonoKineticsError
        from ..core.io import read_motion
        from . import build, convert

        props = context.scene.monokinetics
        given = self.filepath or props.mocap_path
        path = resolve_path(given)
        if not path:
            self.report({'ERROR'}, "No motion capture file given: set one in the MonoKinetics "
                                   "panel")
            return {'CANCELLED'}
        try:
            motion = read_motion(path)
            plan = convert.plan_motion(motion, convert.short_name(Path(path).stem),
                                       first_frame=context.scene.frame_start)
            plan.source = path
            coll = build.build_motion(context, plan)
        except MonoKineticsError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        except OSError as exc:
            self.report({'ERROR'}, f"{path}: {exc.strerror or exc}")
            return {'CANCELLED'}
        build.set_scene_timing(context.scene, plan)
        props.mocap_path = given
        props.mocap_info = convert.info_text(plan.info)
        self.report({'INFO'}, f"MonoKinetics: imported '{coll.name}': {props.mocap_info}")
        return {'FINISHED'}


class MONOKINETICS_OT_bake_result(_ImportOperator, bpy.types.Operator):
    """Bake a MonoKinetics result (.npz): armature, GRF arrows, torque spheres, camera, curves"""

    bl_idname = "monokinetics.bake_result"
    bl_label = "Bake Result"

    filter_glob: StringProperty(default=RESULT_GLOB, options={'HIDDEN'})

    def invoke(self, context, event):
        if not self.filepath and context.scene.monokinetics.result_path:
            return self.execute(context)
        return super().invoke(context, event)

    def execute(self, context):
        from ..core.errors import MonoKineticsError
        from . import bake
        from .bake_plan import load_result

        props = context.scene.monokinetics
        given = self.filepath or props.result_path
        path = resolve_path(given)
        if not path:
            self.report({'ERROR'}, "No result file given: set one in the MonoKinetics panel")
            return {'CANCELLED'}
        try:
            result = load_result(path)
            settings = props.bake_settings(context.scene.frame_start)
            stem = Path(result.source).stem if result.source else Path(path).stem
            coll = bake.bake_result(context, result, name=stem, key=path, settings=settings)
        except MonoKineticsError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        except OSError as exc:
            self.report({'ERROR'}, f"{path}: {exc.strerror or exc}")
            return {'CANCELLED'}
        props.result_path = given
        self.report({'INFO'}, f"MonoKinetics: baked '{coll.name}': {result.n_frames} frames, "
                              f"{len(coll.objects)} objects")
        return {'FINISHED'}


class _ExportOperator:
    """Write the current result (the last bake's) to ``filepath`` through ``core.export``."""

    bl_options = {'REGISTER'}
    filename_ext = ""

    filepath: StringProperty(name="File Path", description="File to write", subtype='FILE_PATH',
                             options={'SKIP_SAVE'})

    def invoke(self, context, event):
        if self.filepath:
            return self.execute(context)
        stem = Path(bpy.data.filepath).stem if bpy.data.filepath else "monokinetics_result"
        self.filepath = stem + self.filename_ext
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def write(self, result, path: Path) -> list:
        raise NotImplementedError

    def execute(self, context):
        from ..core.errors import MonoKineticsError
        from . import bake

        path = resolve_path(self.filepath)
        if not path:
            self.report({'ERROR'}, "No output file given")
            return {'CANCELLED'}
        path = Path(path)
        if path.suffix.lower() != self.filename_ext:
            path = path.with_suffix(self.filename_ext)
        try:
            result = bake.current_result(context)
            written = self.write(result, path)
        except MonoKineticsError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        except OSError as exc:
            self.report({'ERROR'}, f"{path}: {exc.strerror or exc}")
            return {'CANCELLED'}
        self.report({'INFO'}, "MonoKinetics: wrote " + ", ".join(str(p) for p in written))
        return {'FINISHED'}


class MONOKINETICS_OT_export_csv(_ExportOperator, bpy.types.Operator):
    """Export the current result's curves (torques, GRF, positions, ...) as CSV"""

    bl_idname = "monokinetics.export_csv"
    bl_label = "Export Result CSV"
    filename_ext = ".csv"

    filter_glob: StringProperty(default="*.csv", options={'HIDDEN'})

    def write(self, result, path: Path) -> list:
        from ..core.export import write_result_csv

        write_result_csv(result, path)
        return [path]


class MONOKINETICS_OT_export_opensim(_ExportOperator, bpy.types.Operator):
    """Export the current result for OpenSim: coordinates (.mot) and forces / torques (.sto)"""

    bl_idname = "monokinetics.export_opensim"
    bl_label = "Export Result OpenSim"
    filename_ext = ".mot"

    filter_glob: StringProperty(default="*.mot;*.sto", options={'HIDDEN'})

    def write(self, result, path: Path) -> list:
        from ..core.export import write_opensim_mot, write_opensim_sto

        sto = path.with_suffix(".sto")
        write_opensim_mot(result, path)
        write_opensim_sto(result, sto)
        return [path, sto]


def menu_import(self, context):
    """Entries in File > Import."""
    self.layout.operator(MONOKINETICS_OT_import_tracks.bl_idname,
                         text="MonoKinetics 2D Tracks (.csv/.json/.npz)")
    self.layout.operator(MONOKINETICS_OT_import_mocap.bl_idname,
                         text="MonoKinetics Motion Capture (.bvh/.c3d/.trc/.mot/.npz)")
    self.layout.operator(MONOKINETICS_OT_bake_result.bl_idname,
                         text="MonoKinetics Result (.npz)")
