"""Scene settings (``scene.monokinetics``) and the add-on's preferences."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, FloatProperty, StringProperty

# the extension's own package name, bl_ext.<repo>.monokinetics (the preferences' bl_idname)
from .. import __package__ as base_package


class MONOKINETICS_PG_scene(bpy.types.PropertyGroup):
    """Inputs of one analysis and what the last imports found (``scene.monokinetics``)."""

    tracks_path: StringProperty(
        name="2D Tracks",
        description="2D keypoint file (MonoKinetics / DeepLabCut CSV, COCO JSON, .npz) "
                    "or a folder of OpenPose *_keypoints.json files",
        subtype='FILE_PATH',
    )
    mocap_path: StringProperty(
        name="Motion Capture",
        description="3D motion capture file (BVH, C3D, TRC, OpenSim .mot/.sto, .npz)",
        subtype='FILE_PATH',
    )
    fps_override: FloatProperty(
        name="Tracks FPS",
        description="Frame rate of the 2D tracks in Hz, overriding the file's (0 = from the file)",
        default=0.0, min=0.0, soft_max=240.0,
    )
    body_height: FloatProperty(
        name="Body Height",
        description="Height of the person, metres",
        default=1.75, min=0.5, max=2.5, subtype='DISTANCE', unit='LENGTH',
    )
    body_mass: FloatProperty(
        name="Body Mass",
        description="Mass of the person, kilograms",
        default=75.0, min=10.0, max=300.0, subtype='UNSIGNED', unit='MASS',
    )
    tracks_info: StringProperty(
        name="Tracks Info", description="Summary of the last 2D track import", default="")
    mocap_info: StringProperty(
        name="Mocap Info", description="Summary of the last motion capture import", default="")

    # bake of a pipeline result (addon/bake.py)
    result_path: StringProperty(
        name="Result",
        description="MonoKinetics result file (.npz) to bake into the scene",
        subtype='FILE_PATH',
    )
    grf_scale: FloatProperty(
        name="GRF Scale",
        description="Newtons per metre of ground-reaction-force arrow",
        default=1000.0, min=1.0, soft_max=10000.0,
    )
    grf_threshold: FloatProperty(
        name="Contact Threshold",
        description="A foot carrying less than this force (newtons) shows no GRF arrow",
        default=20.0, min=0.0, soft_max=200.0,
    )
    torque_scale: FloatProperty(
        name="Torque Scale",
        description="Newton-metres of joint torque per metre of torque-sphere radius",
        default=1000.0, min=1.0, soft_max=10000.0,
    )
    bake_nrsfm: BoolProperty(
        name="NRSfM Skeleton",
        description="Also bake the rough NRSfM reconstruction as a grey skeleton",
        default=True,
    )
    bake_camera: BoolProperty(
        name="Recovered Camera",
        description="Bake the recovered camera and its path, and make it the scene camera",
        default=True,
    )
    result_summary: StringProperty(
        name="Result Summary", description="Summary of the last bake (JSON)", default="")
    result_bake: StringProperty(
        name="Result Bake", description="Id of the last bake", default="")

    def bake_settings(self, first_frame: int):
        """The bake's settings (:class:`.bake_plan.BakeSettings`) from these properties."""
        from .bake_plan import BakeSettings

        return BakeSettings(grf_scale=self.grf_scale, grf_threshold=self.grf_threshold,
                            torque_scale=self.torque_scale, nrsfm=self.bake_nrsfm,
                            camera=self.bake_camera, first_frame=first_frame)


class MONOKINETICS_preferences(bpy.types.AddonPreferences):
    """User preferences of the extension."""

    bl_idname = base_package

    pixels_per_unit: FloatProperty(
        name="Pixels per Unit",
        description="Image pixels per scene unit (metre) when placing 2D tracks on the image plane",
        default=1000.0, min=1.0, soft_max=10000.0,
    )
    def draw(self, context):
        col = self.layout.column()
        col.prop(self, "pixels_per_unit")


class _DefaultPreferences:
    """Stand-in when the add-on classes are registered without being an enabled add-on
    (``addon/batch.py`` running from the source tree): the preferences' defaults."""

    pixels_per_unit = 1000.0


def preferences(context):
    """The add-on's preferences (their defaults when the add-on is not enabled in Blender)."""
    addon = context.preferences.addons.get(base_package)
    return addon.preferences if addon is not None else _DefaultPreferences()


def register_scene_property() -> None:
    bpy.types.Scene.monokinetics = bpy.props.PointerProperty(type=MONOKINETICS_PG_scene)


def unregister_scene_property() -> None:
    del bpy.types.Scene.monokinetics
