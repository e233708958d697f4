"""The MonoKinetics tab of the 3D Viewport's sidebar (N panel)."""
from __future__ import annotations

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
