"""Scene settings (``scene.monokinetics``) and the add-on's preferences.

The preferences hold the *defaults* of the per-scene settings a user usually keeps from one
analysis to the next (body height and mass, the joint model, the GRF / torque display scales).
A scene setting that was never set (``is_property_set`` is False) takes the preference's value:
operators read :meth:`MONOKINETICS_PG_scene.effective` (which writes nothing, so a failed Run
leaves the scene as it was), a successful Run writes the values it used, and
:func:`apply_preference_defaults` writes them from a one-shot timer after registration and from a
timer the panel schedules when it draws a scene with unset settings (``draw()`` itself may not
write).  Once set, a scene keeps its own value; ``monokinetics.reset_settings`` takes the
preferences' values again.
"""
from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, IntProperty,
                       IntVectorProperty,
                       StringProperty)

# the extension's own package name, bl_ext.<repo>.monokinetics (the preferences' bl_idname)
from .. import __package__ as base_package

#: Folder of the joint models shipped with the extension (``core.jointmodel.MODELS_DIR``; not
#: imported from there so that drawing the panel imports no ``core`` module).
BUNDLED_MODELS_DIR = Path(__file__).resolve().parents[1] / "sample_data" / "models"

BUNDLED_MODELS = (
    ('walking', "Walking", "Bundled joint model trained on the CMU walking clips"),
    ('lifting', "Lifting", "Bundled joint model trained on the real lifts (CMU 115, 02_06)"),
)
MODEL_ITEMS = BUNDLED_MODELS + (
    ('FILE', "Model File", "Your own joint model (a folder with jointmodel.json / "
                           "jointmodel.npz, as 'python -m core train' writes it)"),
)
CAMERA_ITEMS = (
    ('auto', "Auto", "Weak perspective or a pinhole camera at the nominal 60 degree field of "
                     "view, whichever explains the tracks better; the focal length is estimated "
                     "only when that halves the residual"),
    ('weak_perspective', "Weak Perspective", "Orthographic camera with a per-frame scale"),
    ('perspective', "Perspective", "Pinhole camera, one focal length for the clip estimated "
                                   "from the tracks"),
)

INTEGRATOR_ITEMS = (
    ('rosw', "Rosenbrock-W (Fast)",
     "Contact and joint damping integrated implicitly: about 2x faster, joints within about "
     "1 mm of Dormand-Prince"),
    ('dp5', "Dormand-Prince 5 (Paper)",
     "The paper's explicit integrator, as in training (slower: the stiff contact holds its "
     "steps below 0.5 ms)"),
)
#: ``core.pipeline.REFINE_MODE_CHOICES``'s names (not imported at enable time).
REFINE_MODE_ITEMS = (
    ('auto', "Auto",
     "Both refinements on clean tracks, the offset one only on noisy tracks (NRSfM residual "
     "above 5 %), where the Gauss-Newton steps fit the noise"),
    ('offset', "Offset (Fast)",
     "Shift the rest angles by the phase's mean joint-angle offset from the NRSfM "
     "(about 2x the simulation time)"),
    ('gauss-newton', "Gauss-Newton",
     "Damped Gauss-Newton steps on the rest angles, from a finite-difference Jacobian "
     "simulated in one batch"),
    ('both', "Both", "The offset and the Gauss-Newton refinements, whatever the tracks' noise "
                     "(about 3x the simulation time)"),
)
THETA_ITEMS = (
    ('phase', "Closest per Phase",
     "Per motion phase, the springs of the k-NN regression or of a neighbour, whichever keeps "
     "the simulation closest to the clip's own NRSfM (most accurate; about 3x slower)"),
    ('best', "Closest Sequence",
     "One whole set of physical parameters (the regression or a neighbour's) chosen that way"),
    ('first', "k-NN Regression (Paper)",
     "The paper's rule: the k-NN regression only (fastest)"),
)

#: (scene setting, preference) pairs: the preference is the scene setting's default.
DEFAULTED = (
    ("body_height", "default_body_height"),
    ("body_mass", "default_body_mass"),
    ("model", "default_model"),
    ("grf_scale", "default_grf_scale"),
    ("torque_scale", "default_torque_scale"),
)
_PREFERENCE_OF = dict(DEFAULTED)


def _tracks_changed(self, context) -> None:
    """Read the 2D tracks when their path or reading settings change: the panel's preview."""
    from .operators import update_tracks_preview

    update_tracks_preview(self)


class MONOKINETICS_PG_scene(bpy.types.PropertyGroup):
    """Inputs of one analysis and what the last imports found (``scene.monokinetics``)."""

    tracks_path: StringProperty(
        name="2D Tracks",
        description="2D keypoint file (MonoKinetics / DeepLabCut CSV, COCO JSON, .npz) "
                    "or a folder of OpenPose per-frame JSON files (pick the folder, or one of "
                    "its files)",
        subtype='FILE_PATH', update=_tracks_changed,
    )
    mocap_path: StringProperty(
        name="Motion Capture",
        description="3D motion capture file (BVH, C3D, TRC, OpenSim .mot/.sto, .npz)",
        subtype='FILE_PATH',
    )
    fps_override: FloatProperty(
        name="Tracks FPS",
        description="Frame rate of the 2D tracks in Hz, overriding the file's (0 = from the file; "
                    "OpenPose folders store none: 30 is assumed)",
        default=0.0, min=0.0, soft_max=240.0, update=_tracks_changed,
    )
    image_size_override: IntVectorProperty(
        name="Image Size",
        description="Width and height of the video in pixels, overriding the file's "
                    "(0 = from the file)",
        size=2, default=(0, 0), min=0, soft_max=8192, subtype='NONE', update=_tracks_changed,
    )
    tracks_format: StringProperty(
        name="Tracks Format", description="Format of the 2D track file, as detected", default="")
    tracks_preview: StringProperty(
        name="Tracks Preview",
        description="What reading the 2D tracks found (frames, joints, occluded points)",
        default="")
    tracks_error: StringProperty(
        name="Tracks Error", description="Why the 2D tracks cannot be read", default="")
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

    # the joint model and the Run (addon/operators.py, MONOKINETICS_OT_run)
    model: EnumProperty(
        name="Joint Model",
        description="Joint statistical model of the motion category (Sec. 5 of the paper)",
        items=MODEL_ITEMS, default='walking',
    )
    model_path: StringProperty(
        name="Model File",
        description="Joint model folder, or its jointmodel.json",
        subtype='FILE_PATH',
    )
    camera_model: EnumProperty(
        name="Camera", description="Camera model of the recovered camera path",
        items=CAMERA_ITEMS, default='auto',
    )
    theta_choice: EnumProperty(
        name="Physical Parameters",
        description="Which physical parameters (springs, contact) the simulation uses",
        items=THETA_ITEMS, default='phase',
    )
    refine: IntProperty(
        name="Refine Rest Angles",
        description=("Rounds of rest-angle refinement per motion phase against the clip's own "
                     "NRSfM reconstruction (Physical Parameters 'per phase' only; 0: off). "
                     "The run with and the run without it are compared against the tracks "
                     "and the closer is kept. "
                     "2-3x the simulation time (see Refinement)"),
        default=1, min=0, max=5,   # core.pipeline.REFINE (not imported at enable time)
    )
    refine_mode: EnumProperty(
        name="Refinement",
        description=("How the rest angles are refined; each refinement is a run of its own, "
                     "and the run closest to the tracks in 2D is kept"),
        items=REFINE_MODE_ITEMS, default='auto',
    )
    lookahead: FloatProperty(
        name="Lookahead",
        description=("Closest per Phase: how far each phase's candidates are simulated on into "
                     "the next phase and judged there too (fraction of that phase). 1: the "
                     "whole next phase (default, a choice that leaves the body tipping over "
                     "loses); 0: greedy, about a third faster, less accurate"),
        default=1.0, min=0.0, max=1.0,   # core.pipeline.LOOKAHEAD (not imported at enable time)
    )
    integrator: EnumProperty(
        name="Integrator",
        description="How the body simulation is integrated",
        items=INTEGRATOR_ITEMS, default='rosw',   # core.pipeline.INTEGRATOR
    )
    run_info: StringProperty(
        name="Run Info", description="What the last Run did (model, neighbours, time)",
        default="")
    run_warnings: StringProperty(
        name="Run Warnings", description="Warnings of the last Run's result (JSON list)",
        default="")
    run_bake: StringProperty(
        name="Run Bake", description="Bake id of the last Run", default="")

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

    def effective(self, name: str):
        """The value an operator uses: the scene's, or the preference's while unset."""
        pref = _PREFERENCE_OF.get(name)
        if pref is None or self.is_property_set(name):
            return getattr(self, name)
        return getattr(preferences(), pref)

    def bake_settings(self, first_frame: int):
        """The bake's settings (:class:`.bake_plan.BakeSettings`) from these properties."""
        from .bake_plan import BakeSettings

        return BakeSettings(grf_scale=self.effective("grf_scale"),
                            grf_threshold=self.grf_threshold,
                            torque_scale=self.effective("torque_scale"), nrsfm=self.bake_nrsfm,
                            camera=self.bake_camera, first_frame=first_frame)

    def model_source(self) -> str:
        """What :func:`core.pipeline.load_model` gets: a bundled name or a path ('' if none)."""
        model = self.effective("model")
        if model == 'FILE':
            from .operators import resolve_path

            return resolve_path(self.model_path)
        return model

    def unset_defaults(self) -> list:
        """Names of the settings that still take their default from the preferences."""
        return [name for name, _ in DEFAULTED if not self.is_property_set(name)]


class MONOKINETICS_preferences(bpy.types.AddonPreferences):
    """User preferences of the extension: the defaults of every new scene's settings."""

    bl_idname = base_package

    pixels_per_unit: FloatProperty(
        name="Pixels per Unit",
        description="Image pixels per scene unit (metre) when placing 2D tracks on the image plane",
        default=1000.0, min=1.0, soft_max=10000.0,
    )
    default_body_height: FloatProperty(
        name="Body Height", description="Default height of the person, metres",
        default=1.75, min=0.5, max=2.5, subtype='DISTANCE', unit='LENGTH',
    )
    default_body_mass: FloatProperty(
        name="Body Mass", description="Default mass of the person, kilograms",
        default=75.0, min=10.0, max=300.0, subtype='UNSIGNED', unit='MASS',
    )
    default_model: EnumProperty(
        name="Joint Model", description="Default joint model of a new scene",
        items=BUNDLED_MODELS, default='walking',
    )
    default_grf_scale: FloatProperty(
        name="GRF Scale", description="Default newtons per metre of GRF arrow",
        default=1000.0, min=1.0, soft_max=10000.0,
    )
    default_torque_scale: FloatProperty(
        name="Torque Scale", description="Default newton-metres per metre of torque-sphere radius",
        default=1000.0, min=1.0, soft_max=10000.0,
    )

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        col = layout.column(heading="Scene Defaults")
        col.prop(self, "default_body_height")
        col.prop(self, "default_body_mass")
        col.prop(self, "default_model")
        col.prop(self, "default_grf_scale")
        col.prop(self, "default_torque_scale")
        col = layout.column(heading="2D Track Import")
        col.prop(self, "pixels_per_unit")


class _DefaultPreferences:
    """Stand-in when the add-on classes are registered without being an enabled add-on
    (``addon/batch.py`` running from the source tree): the preferences' defaults."""

    pixels_per_unit = 1000.0
    default_body_height = 1.75
    default_body_mass = 75.0
    default_model = 'walking'
    default_grf_scale = 1000.0
    default_torque_scale = 1000.0


def preferences(context=None):
    """The add-on's preferences (their defaults when the add-on is not enabled in Blender)."""
    prefs = (context or bpy.context).preferences
    addon = prefs.addons.get(base_package) if prefs is not None else None
    return addon.preferences if addon is not None else _DefaultPreferences()


def apply_preference_defaults(scene, prefs=None, *, force: bool = False) -> list:
    """Give ``scene.monokinetics``'s unset settings (all with ``force``) the preferences' values.

    Returns the names of the settings written.
    """
    props = getattr(scene, "monokinetics", None)
    if props is None:
        return []
    prefs = prefs or preferences()
    written = []
    for name, pref in DEFAULTED:
        if force or not props.is_property_set(name):
            setattr(props, name, getattr(prefs, pref))
            written.append(name)
    return written


def _apply_to_all_scenes():
    """Timer callback: preference defaults into every scene that lacks them; runs once."""
    data = bpy.data
    if isinstance(data, bpy.types.BlendData):
        for scene in data.scenes:
            apply_preference_defaults(scene)
    return None


def schedule_preference_defaults() -> None:
    """Apply the preference defaults soon (from ``draw()``, which may not write)."""
    if not bpy.app.timers.is_registered(_apply_to_all_scenes):
        bpy.app.timers.register(_apply_to_all_scenes, first_interval=0.0)


def register_scene_property() -> None:
    bpy.types.Scene.monokinetics = bpy.props.PointerProperty(type=MONOKINETICS_PG_scene)
    schedule_preference_defaults()


def unregister_scene_property() -> None:
    if bpy.app.timers.is_registered(_apply_to_all_scenes):
        bpy.app.timers.unregister(_apply_to_all_scenes)
    del bpy.types.Scene.monokinetics
