"""The MonoKinetics tab of the 3D Viewport's sidebar (N panel), in the order of the work:

1. ``MONOKINETICS_PT_main``: the 2D tracks (file or OpenPose folder, the detected format, frame
   rate and image size, a preview of what was read), the subject (height, mass), and an optional
   reference motion capture import;
2. ``MONOKINETICS_PT_run`` (sub-panel): the joint model (bundled walking / lifting, or a model
   file), the camera model and the Run button (progress while a Run is going);
3. ``MONOKINETICS_PT_result`` (sub-panel): the results box (frames, reprojection residual, peak
   torques, peak vertical GRF, E_lv, distance to the training set, the warnings), the exports,
   the bake settings (re-bake the current result with them) and the bake of a result file.

Drawing imports no ``core`` module and reads no file: the tracks preview is computed when the
path changes (``properties._tracks_changed``), the results box from stored JSON.
"""
from __future__ import annotations

import json
import sys
import textwrap

import bpy

WRAP = 52  # characters per line of wrapped warning text


def _wrapped(layout, text: str, icon: str = 'NONE', alert: bool = False) -> None:
    col = layout.column(align=True)
    col.alert = alert
    for i, line in enumerate(textwrap.wrap(text, WRAP) or [""]):
        col.label(text=line, icon=icon if i == 0 else 'BLANK1')


def _operators():
    return sys.modules.get(__package__ + ".operators")


class MONOKINETICS_PT_main(bpy.types.Panel):
    """Inputs: the 2D tracks and what reading them found, the subject."""

    bl_label = "MonoKinetics"
    bl_idname = "MONOKINETICS_PT_main"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "MonoKinetics"

    def draw(self, context):
        props = context.scene.monokinetics
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False

        box = layout.box()
        box.label(text="2D Tracks", icon='TRACKER')
        box.prop(props, "tracks_path", text="File or Folder")
        if props.tracks_error:
            _wrapped(box, props.tracks_error, icon='ERROR', alert=True)
        elif props.tracks_format:
            col = box.column(align=True)
            col.label(text=f"Format: {props.tracks_format}", icon='FILE')
            for line in props.tracks_preview.splitlines():
                col.label(text=line, icon='BLANK1')
        box.prop(props, "fps_override")
        box.prop(props, "image_size_override")
        op = box.operator("monokinetics.import_tracks", text="Import 2D Tracks", icon='IMPORT')
        op.filepath = props.tracks_path
        if props.tracks_info:
            box.label(text=props.tracks_info, icon='INFO')

        box = layout.box()
        box.label(text="Subject", icon='USER')
        box.prop(props, "body_height")
        box.prop(props, "body_mass")

        box = layout.box()
        box.label(text="Reference Motion Capture (optional)", icon='ARMATURE_DATA')
        box.prop(props, "mocap_path", text="File")
        op = box.operator("monokinetics.import_mocap", text="Import Mocap", icon='IMPORT')
        op.filepath = props.mocap_path
        if props.mocap_info:
            box.label(text=props.mocap_info, icon='INFO')


class MONOKINETICS_PT_run(bpy.types.Panel):
    """The joint model and the Run."""

    bl_label = "Model and Run"
    bl_idname = "MONOKINETICS_PT_run"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "MonoKinetics"
    bl_parent_id = "MONOKINETICS_PT_main"

    def draw(self, context):
        from .properties import BUNDLED_MODELS_DIR, schedule_preference_defaults

        props = context.scene.monokinetics
        if props.unset_defaults():
            schedule_preference_defaults()  # draw() may not write: a timer does
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False

        box = layout.box()
        box.label(text="Joint Model", icon='OUTLINER_DATA_ARMATURE')
        box.prop(props, "model")
        if props.model == 'FILE':
            box.prop(props, "model_path")
        elif not (BUNDLED_MODELS_DIR / props.model / "jointmodel.json").is_file():
            _wrapped(box, f"The bundled {props.model} model is not installed", icon='ERROR',
                     alert=True)
        box.prop(props, "camera_model")
        box.prop(props, "theta_choice")
        row = box.row()
        row.enabled = props.theta_choice == 'phase'
        row.prop(props, "refine")
        row = box.row()
        row.enabled = props.theta_choice == 'phase' and props.refine > 0
        row.prop(props, "refine_mode")
        row = box.row()
        row.enabled = props.theta_choice == 'phase'
        row.prop(props, "lookahead")
        box.prop(props, "integrator")
        box.operator("monokinetics.reset_settings", icon='LOOP_BACK')

        ops = _operators()
        job = ops.active_run() if ops is not None else None
        col = layout.column(align=True)
        if job is not None:
            col.label(text=f"Running: {100.0 * job.fraction:.0f} %", icon='SORTTIME')
            _wrapped(col, job.message)
            col.label(text="Esc cancels; the scene stays as it was", icon='CANCEL')
        else:
            row = col.row()
            row.scale_y = 1.5
            row.operator("monokinetics.run", text="Run", icon='PLAY')


def _warnings(props) -> list:
    """The current result's warnings: its own (this session) or the last Run's (stored)."""
    bake = sys.modules.get(__package__ + ".bake")
    results = getattr(bake, "_RESULTS", {}) if bake is not None else {}
    notes = []
    if props.run_bake and props.run_bake == props.result_bake and props.run_warnings:
        try:
            return [str(w) for w in json.loads(props.run_warnings)]
        except ValueError:
            notes = ["(unreadable warnings: run again)"]
    res = results.get(props.result_bake)
    return notes + [str(w) for w in getattr(res, "warnings", ())]


class MONOKINETICS_PT_result(bpy.types.Panel):
    """What the current result found; the bake settings; baking a result file."""

    bl_label = "Result"
    bl_idname = "MONOKINETICS_PT_result"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "MonoKinetics"
    bl_parent_id = "MONOKINETICS_PT_main"

    def draw(self, context):
        props = context.scene.monokinetics
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False

        if props.result_summary:
            from .bake_plan import summary_lines

            box = layout.box()
            box.label(text="Results", icon='INFO')
            try:
                lines = summary_lines(json.loads(props.result_summary))
            except (ValueError, KeyError, TypeError):
                lines = ["(unreadable summary: bake again)"]
            col = box.column(align=True)
            for line in lines:
                col.label(text=line)
            if props.run_bake and props.run_bake == props.result_bake and props.run_info:
                _wrapped(box, props.run_info, icon='MODIFIER')
            for w in _warnings(props):
                _wrapped(box, w, icon='ERROR', alert=True)
            exports = [(idname, text) for idname, cls, text in (
                ("monokinetics.export_csv", "MONOKINETICS_OT_export_csv", "CSV"),
                ("monokinetics.export_opensim", "MONOKINETICS_OT_export_opensim", "OpenSim"))
                if hasattr(bpy.types, cls)]
            if exports:
                row = box.row(align=True)
                for idname, text in exports:
                    row.operator(idname, text=text, icon='EXPORT')

        box = layout.box()
        box.label(text="Bake Settings", icon='ARMATURE_DATA')
        box.prop(props, "grf_scale")
        box.prop(props, "grf_threshold")
        box.prop(props, "torque_scale")
        box.prop(props, "bake_nrsfm")
        box.prop(props, "bake_camera")
        box.operator("monokinetics.rebake", icon='FILE_REFRESH')

        box = layout.box()
        box.label(text="Result File", icon='FILE')
        box.prop(props, "result_path", text="File")
        op = box.operator("monokinetics.bake_result", text="Bake Result", icon='REC')
        op.filepath = props.result_path
