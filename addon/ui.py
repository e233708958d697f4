"""The MonoKinetics tab of the 3D Viewport's sidebar (N panel)."""
from __future__ import annotations

import json

import bpy


class MONOKINETICS_PT_main(bpy.types.Panel):
    """Inputs, imports and what they found."""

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
        box.prop(props, "tracks_path", text="File")
        box.prop(props, "fps_override")
        op = box.operator("monokinetics.import_tracks", text="Import 2D Tracks", icon='IMPORT')
        op.filepath = props.tracks_path
        if props.tracks_info:
            box.label(text=props.tracks_info, icon='INFO')

        box = layout.box()
        box.label(text="Motion Capture", icon='ARMATURE_DATA')
        box.prop(props, "mocap_path", text="File")
        op = box.operator("monokinetics.import_mocap", text="Import Mocap", icon='IMPORT')
        op.filepath = props.mocap_path
        if props.mocap_info:
            box.label(text=props.mocap_info, icon='INFO')

        box = layout.box()
        box.label(text="Subject", icon='USER')
        box.prop(props, "body_height")
        box.prop(props, "body_mass")


class MONOKINETICS_PT_result(bpy.types.Panel):
    """Bake a pipeline result; what it found (frames, residuals, peak torques and forces)."""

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

        box = layout.box()
        box.label(text="Bake", icon='ARMATURE_DATA')
        box.prop(props, "result_path", text="File")
        box.prop(props, "grf_scale")
        box.prop(props, "grf_threshold")
        box.prop(props, "torque_scale")
        box.prop(props, "bake_nrsfm")
        box.prop(props, "bake_camera")
        op = box.operator("monokinetics.bake_result", text="Bake Result", icon='REC')
        op.filepath = props.result_path
        exports = [(idname, text) for idname, cls, text in (
            ("monokinetics.export_csv", "MONOKINETICS_OT_export_csv", "CSV"),
            ("monokinetics.export_opensim", "MONOKINETICS_OT_export_opensim", "OpenSim"))
            if hasattr(bpy.types, cls)]
        if exports:
            row = box.row(align=True)
            for idname, text in exports:
                row.operator(idname, text=text, icon='EXPORT')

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
