"""Operators: ``monokinetics.run`` (2D tracks -> pipeline -> bake, the main job),
``monokinetics.import_tracks`` (2D tracks), ``monokinetics.import_mocap``,
``monokinetics.bake_result`` (a pipeline Result file), ``monokinetics.rebake`` (the current Result
with the panel's bake settings), ``monokinetics.reset_settings`` (the preferences' defaults),
``monokinetics.export_csv`` / ``monokinetics.export_opensim`` (the current Result through
``core.export``).

The imports, the Run and the bake follow one pattern: read the file with the core (pure numpy),
compute and plan every key (:mod:`.convert`, :mod:`.bake_plan`) *before* creating any data-block,
then create the data (:mod:`.build`, :mod:`.bake`: both remove what they made if anything fails),
and only then touch scene settings.  A :class:`core.errors.MonoKineticsError` becomes
``self.report({'ERROR'}, message)`` and ``{'CANCELLED'}``, with the file's objects, collections
and actions unchanged.

The Run (:class:`MONOKINETICS_OT_run`)
--------------------------------------
``execute()`` (scripts, background mode, ``INVOKE_DEFAULT`` without a window) drains the
pipeline's generator :func:`core.pipeline.run_steps` synchronously; ``invoke()`` steps it from a
modal timer, one step per ``TIMER`` event, with the window manager's progress indicator and the
status bar's text, passing every other event through so the UI stays usable; ESC stops the
generator and leaves the scene as it was.  Nothing runs in a thread.  The UI is responsive
*between* steps: a step is one pipeline stage (the NRSfM, one motion phase's simulation, the
camera path), so its length bounds the lag.  The pipeline (``core.pipeline``, which imports the
NRSfM and physics modules) is imported only when a Run starts, never at enable time.  The
finished Result is baked by :func:`.bake.bake_result` into one collection (key ``run:<tracks>``:
re-running the same tracks replaces only that collection) of the scene current when the Run ends,
and kept, like every bake's, for the export operators (:func:`.bake.current_result`).  Inputs
(tracks, model, settings) are read when the Run starts; editing the panel meanwhile does not
change a Run in progress.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import bpy
from bpy.props import StringProperty

from .properties import apply_preference_defaults, preferences

TRACK_GLOB = "*.csv;*.json;*.npz"
RESULT_GLOB = "*.npz"
MOCAP_GLOB = "*.bvh;*.c3d;*.trc;*.mot;*.sto;*.npz"
OPENPOSE_DEFAULT_FPS = 30.0  # used when an OpenPose folder is imported with Tracks FPS = 0
TIMER_STEP = 0.02            # s between the modal Run's steps (one pipeline step per TIMER)
RUN_KEY_PREFIX = "run:"      # bake key of a Run: re-running the same tracks replaces its bake

#: Names of :data:`core.io.TRACK_FORMATS` for the panel.
FORMAT_LABELS = {
    "monokinetics-csv": "MonoKinetics CSV",
    "deeplabcut-csv": "DeepLabCut CSV",
    "openpose-json": "OpenPose JSON folder",
    "coco-json": "COCO keypoints JSON",
    "npz": "MonoKinetics tracks .npz",
}


def resolve_path(path: str) -> str:
    """Absolute, normalised path ('//' is relative to the .blend file); '' stays ''."""
    if not path:
        return ""
    return os.path.normpath(bpy.path.abspath(path))


def _is_openpose_frame(p: Path) -> bool:
    """A per-frame OpenPose file: ``*_keypoints.json``, or any JSON whose start holds the
    ``"people"`` list OpenPose writes (Pose2Sim names them ``cam01.0000.json``)."""
    if p.name.endswith("_keypoints.json"):
        return True
    if p.suffix.lower() != ".json":
        return False
    try:
        with open(p, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    return b'"people"' in head


def tracks_source(path: str) -> str:
    """The file or folder to read as 2D tracks.

    Picking one per-frame OpenPose file in the file browser means its folder when that folder
    holds more than one JSON file.
    """
    p = Path(path)
    if p.is_file() and _is_openpose_frame(p):
        if sum(1 for _ in p.parent.glob("*.json")) > 1:
            return str(p.parent)
    return str(p)


def _read_source(source: str):
    """``(tracks, format)`` of a track file or folder (OpenPose at the default frame rate)."""
    from ..core.io import detect_track_format, read_tracks

    fmt = detect_track_format(source)
    if fmt == "openpose-json":  # the frame rate is metadata: the panel's replaces it below
        return read_tracks(source, fps=OPENPOSE_DEFAULT_FPS), fmt
    return read_tracks(source), fmt


#: The preview's last read, ``(source, mtime_ns) -> (tracks, format)``: dragging the frame rate
#: or image size does not re-read the file.  The Run always reads afresh.
_PREVIEW_CACHE: dict = {}


def read_run_tracks(path: str, props, *, cached: bool = False):
    """2D tracks as the Run reads them: ``(tracks, format, notes)``.

    ``path`` is resolved (:func:`resolve_path`); an OpenPose frame means its folder; the panel's
    frame rate and image size override the file's when set.  ``notes`` are warnings for the user
    (an assumed frame rate).  Raises :class:`core.errors.MonoKineticsError` or ``OSError``.
    """
    from dataclasses import replace

    from ..core.errors import InvalidValueError

    notes = []
    source = tracks_source(path)
    if cached:
        key = (source, os.stat(source).st_mtime_ns) if os.path.exists(source) else None
        if key is None or key not in _PREVIEW_CACHE:
            read = _read_source(source)
            _PREVIEW_CACHE.clear()
            if key is not None:
                _PREVIEW_CACHE[key] = read
        else:
            read = _PREVIEW_CACHE[key]
        tracks, fmt = read
    else:
        tracks, fmt = _read_source(source)
    fps = float(props.fps_override)
    if fmt == "openpose-json" and fps <= 0:
        notes.append(f"OpenPose files store no frame rate: assumed {OPENPOSE_DEFAULT_FPS:g} "
                     "fps (set Tracks FPS to change it)")
    if fps > 0 and tracks.fps != fps:
        tracks = replace(tracks, fps=fps)
    w, h = (int(v) for v in props.image_size_override)
    if (w > 0) != (h > 0):
        raise InvalidValueError(f"image size override {w} x {h}: set both width and height "
                                "(or both 0 to use the file's)", path=source)
    if w > 0:
        tracks = replace(tracks, image_size=(w, h))
    return tracks, fmt, notes


def tracks_preview_lines(tracks) -> List[str]:
    """The panel's preview of what was read: frames / joints / fps / size, occluded points."""
    F, J = tracks.xy.shape[:2]
    fps = float(tracks.fps)
    fps_s = f"{fps:.0f}" if abs(fps - round(fps)) < 1e-6 else f"{fps:.3g}"
    w, h = tracks.image_size
    size = f"{w} x {h} px" if w > 0 and h > 0 else "image size unknown"
    occluded = int(F * J - int(tracks.visible.sum()))
    pct = 100.0 * occluded / max(F * J, 1)
    lines = [f"{F} frames ({F / fps:.2f} s), {J} joints, {fps_s} fps, {size}",
             f"{occluded} of {F * J} points occluded ({pct:.1f} %)"]
    if tracks.missing:
        lines.append("not in the file: " + ", ".join(tracks.missing))
    return lines


def update_tracks_preview(props) -> None:
    """Fill the panel's format / preview / error fields from ``props.tracks_path``."""
    from ..core.errors import MonoKineticsError

    fmt, lines, error = "", [], ""
    path = resolve_path(props.tracks_path)
    if path:
        try:
            tracks, fmt, notes = read_run_tracks(path, props, cached=True)
            lines = tracks_preview_lines(tracks) + notes
        except MonoKineticsError as exc:
            error = str(exc)
        except OSError as exc:
            error = f"{path}: {exc.strerror or exc}"
    props.tracks_format = FORMAT_LABELS.get(fmt, fmt)
    props.tracks_preview = "\n".join(lines)
    props.tracks_error = error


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


# --------------------------------------------------------------------------- the Run


@dataclass
class RunJob:
    """One Run: its inputs, read and checked before the pipeline starts, and its progress.

    :meth:`step` advances :func:`core.pipeline.run_steps` by one item and returns the Result
    when it arrives (else None); :meth:`close` stops the generator.
    """

    tracks: object
    model: object                 # core.jointmodel.JointModel
    model_label: str
    options: dict                 # keyword arguments of run_steps
    settings: object              # bake_plan.BakeSettings
    name: str
    key: str
    given: str                    # the tracks path as the user gave it ('' = the panel's)
    notes: List[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    fraction: float = 0.0
    message: str = "starting"
    step_seconds: List[float] = field(default_factory=list)
    result: object = None
    _gen: object = None

    def start(self) -> None:
        from ..core.pipeline import run_steps

        self._gen = run_steps(self.tracks, self.model, info=self.info, timings=self.timings,
                              **self.options)

    def step(self):
        """Advance by one pipeline step; the Result when it is done, else None."""
        from ..core.errors import SolverError
        from ..core.result import Result

        if self._gen is None:
            self.start()
        t0 = time.perf_counter()
        try:
            item = next(self._gen)
        except StopIteration:
            raise SolverError("the pipeline ended without a result",
                              path=self.tracks.source or None) from None
        finally:
            self.step_seconds.append(time.perf_counter() - t0)
        if isinstance(item, Result):
            self.result = item
            self.close()
            return item
        self.fraction, self.message = float(item[0]), str(item[1])
        return None

    def close(self) -> None:
        if self._gen is not None:
            self._gen.close()
            self._gen = None


def prepare_run(context, filepath: str = "") -> RunJob:
    """Read the tracks and the joint model and gather the settings (unset ones from the
    preferences); touches nothing in the scene.  Raises :class:`core.errors.MonoKineticsError`
    or ``OSError`` (the operators report them)."""
    from ..core.errors import InputFormatError, ModelFileError
    from ..core.pipeline import REFINE_MODE_CHOICES, load_model
    from .convert import short_name

    scene = context.scene
    props = scene.monokinetics
    given = filepath or props.tracks_path
    path = resolve_path(given)
    if not path:
        raise InputFormatError("no 2D track file given: choose one in the MonoKinetics panel")
    tracks, _, notes = read_run_tracks(path, props)
    model_source = props.model_source()
    if not model_source:
        raise ModelFileError("no joint model file given: choose one in the MonoKinetics panel "
                             "or pick a bundled model")
    model = load_model(model_source)
    label = (f"bundled {model.category} model" if props.effective("model") != 'FILE'
             else f"{model.category} model {model_source}")
    settings = props.bake_settings(scene.frame_start)
    settings.check()
    source = tracks_source(path)  # the file or folder chosen (tracks.source may differ: .npz)
    src = Path(source)
    name = short_name(src.name if src.is_dir() else src.stem, limit=36)
    options = dict(body_height=float(props.effective("body_height")),
                   body_mass=float(props.effective("body_mass")),
                   camera_model=props.camera_model, theta_choice=props.theta_choice,
                   refine=int(props.refine), refine_modes=REFINE_MODE_CHOICES[props.refine_mode],
                   integrator=props.integrator, lookahead=float(props.lookahead))
    return RunJob(tracks=tracks, model=model, model_label=label, options=options,
                  settings=settings, name=name, key=RUN_KEY_PREFIX + source,
                  given=filepath, notes=notes)


def finish_run(context, job: RunJob):
    """Bake the job's Result (all or nothing) and record the Run in the panel's settings;
    returns the new collection."""
    from . import bake

    result = job.result
    coll = bake.bake_result(context, result, name=job.name, key=job.key, settings=job.settings)
    props = context.scene.monokinetics
    apply_preference_defaults(context.scene, preferences(context))  # the values it used
    if job.given and props.tracks_path != job.given:
        props.tracks_path = job.given
    props.run_bake = props.result_bake
    props.run_warnings = json.dumps(list(job.notes) + list(result.warnings))
    clips = job.info.get("neighbour_clips") or []
    physics = job.info.get("theta_source")
    props.run_info = (f"{job.model_label}; nearest training clips: {', '.join(clips) or 'n/a'}; "
                      + (f"physics: {physics}; " if physics else "")
                      + (f"refinement kept: {job.info.get('refine_mode') or 'none'}; "
                         if "refined" in job.info and job.options.get("refine") else "")
                      + f"{job.timings.get('total', float('nan')):.1f} s")
    return coll


#: The modal Run in progress (at most one): ``{"op": operator, "job": RunJob}``.
_ACTIVE_RUN: dict = {}


def active_run() -> Optional[RunJob]:
    """The RunJob of the modal Run in progress, or None."""
    return _ACTIVE_RUN.get("job")


def _redraw(context) -> None:
    wm = context.window_manager
    for window in wm.windows:
        screen = window.screen
        for area in (screen.areas if screen is not None else ()):
            if area.type in ('VIEW_3D', 'STATUSBAR'):
                area.tag_redraw()


def show_progress(context, workspace, job: RunJob) -> None:
    """Progress of a modal Run: the window manager's indicator and the status bar's text."""
    context.window_manager.progress_update(100.0 * job.fraction)
    if workspace is not None:
        workspace.status_text_set(f"MonoKinetics: {100.0 * job.fraction:.0f} %  {job.message}"
                                  "   (Esc to cancel)")
    _redraw(context)


def clear_progress(context, workspace) -> None:
    context.window_manager.progress_end()
    if workspace is not None:
        workspace.status_text_set(None)
    _redraw(context)


class _RunOperator:
    """The Run's behaviour (see the module docstring); :class:`MONOKINETICS_OT_run` adds the
    Blender identity.  A separate class so a test can register a twin operator that enters the
    modal path from ``execute()`` (background Blender sends no events)."""

    bl_options = {'REGISTER', 'UNDO'}

    filepath: StringProperty(
        name="2D Tracks", description="2D track file or OpenPose folder (default: the panel's)",
        subtype='FILE_PATH', options={'SKIP_SAVE'})

    @classmethod
    def poll(cls, context):
        if _ACTIVE_RUN:
            cls.poll_message_set("A MonoKinetics run is in progress (Esc cancels it)")
            return False
        return getattr(context.scene, "monokinetics", None) is not None

    # shared ------------------------------------------------------------------------------
    def _fail(self, exc) -> set:
        if isinstance(exc, OSError):
            name = getattr(exc, "filename", None)
            msg = f"{name}: {exc.strerror or exc}" if name else str(exc)
        else:
            msg = str(exc)
        self.report({'ERROR'}, msg)
        return {'CANCELLED'}

    def _finish(self, context, job: RunJob) -> set:
        from ..core.errors import MonoKineticsError

        try:
            coll = finish_run(context, job)
        except MonoKineticsError as exc:
            return self._fail(exc)
        res = job.result
        warnings = list(job.notes) + list(res.warnings)
        if warnings:
            self.report({'WARNING'}, f"MonoKinetics: {len(warnings)} warning(s): "
                                     + " | ".join(warnings))
        self.report({'INFO'}, f"MonoKinetics: ran {job.model_label} on {res.n_frames} frames in "
                              f"{job.timings.get('total', 0.0):.1f} s; baked '{coll.name}' "
                              f"({len(coll.objects)} objects)")
        return {'FINISHED'}

    # synchronous ---------------------------------------------------------------------------
    def execute(self, context):
        from ..core.errors import MonoKineticsError

        try:
            job = prepare_run(context, self.filepath)
        except (MonoKineticsError, OSError) as exc:
            return self._fail(exc)
        wm = context.window_manager
        wm.progress_begin(0.0, 100.0)
        try:
            while job.step() is None:
                wm.progress_update(100.0 * job.fraction)
        except (MonoKineticsError, OSError) as exc:
            return self._fail(exc)
        finally:
            job.close()
            wm.progress_end()
        return self._finish(context, job)

    # modal ----------------------------------------------------------------------------------
    def invoke(self, context, event):
        from ..core.errors import MonoKineticsError

        if context.window is None:
            return self.execute(context)
        try:
            job = prepare_run(context, self.filepath)
            job.start()
        except (MonoKineticsError, OSError) as exc:
            return self._fail(exc)
        wm = context.window_manager
        self._job = job
        self._workspace = context.workspace
        self._timer = wm.event_timer_add(TIMER_STEP, window=context.window)
        wm.modal_handler_add(self)
        _ACTIVE_RUN.update(op=self, job=job)
        wm.progress_begin(0.0, 100.0)
        show_progress(context, self._workspace, job)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        from ..core.errors import MonoKineticsError

        if event.type == 'ESC' and event.value == 'PRESS':
            self._stop(context)
            self.report({'WARNING'}, "MonoKinetics: run cancelled; the scene is unchanged")
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        job = self._job
        try:
            result = job.step()
        except (MonoKineticsError, OSError) as exc:
            self._stop(context)
            return self._fail(exc)
        except BaseException:
            self._stop(context)  # a bug: the scene is untouched, the traceback shows it
            raise
        if result is None:
            show_progress(context, self._workspace, job)
            return {'RUNNING_MODAL'}
        self._stop(context)
        return self._finish(context, job)

    def cancel(self, context):
        """Blender ends the modal Run (window closed, file loaded): stop, change nothing."""
        self._stop(context)

    def _stop(self, context) -> None:
        job = getattr(self, "_job", None)
        if job is not None:
            job.close()
        timer = getattr(self, "_timer", None)
        if timer is not None:
            context.window_manager.event_timer_remove(timer)
            self._timer = None
        if _ACTIVE_RUN.get("op") is self or _ACTIVE_RUN.get("job") is job:
            _ACTIVE_RUN.clear()
            clear_progress(context, getattr(self, "_workspace", None))


class MONOKINETICS_OT_run(_RunOperator, bpy.types.Operator):
    """Reconstruct 3D motion, joint torques and ground forces from the 2D tracks (NRSfM, joint
    model, physics simulation, camera path) and bake the result into the scene"""

    bl_idname = "monokinetics.run"
    bl_label = "Run MonoKinetics"


class MONOKINETICS_OT_rebake(bpy.types.Operator):
    """Bake the current result again with the panel's bake settings (scales, NRSfM, camera)"""

    bl_idname = "monokinetics.rebake"
    bl_label = "Re-bake Current Result"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        props = getattr(context.scene, "monokinetics", None)
        return props is not None and bool(props.result_bake or props.result_path)

    def execute(self, context):
        from ..core.errors import MonoKineticsError
        from . import bake

        props = context.scene.monokinetics
        try:
            result = bake.current_result(context)
            old = next((c for c in bake.find_bakes() if c.get("mk_bake") == props.result_bake),
                       None)
            key = old["mk_key"] if old is not None else resolve_path(props.result_path)
            src = Path(str(result.source)) if result.source else Path(key)
            name = src.name if src.is_dir() else src.stem
            was_run = bool(props.run_bake) and props.run_bake == props.result_bake
            coll = bake.bake_result(context, result, name=name, key=key,
                                    settings=props.bake_settings(context.scene.frame_start))
        except MonoKineticsError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        except OSError as exc:
            self.report({'ERROR'}, f"{exc.filename}: {exc.strerror or exc}")
            return {'CANCELLED'}
        if was_run:  # the re-baked result is the last Run's: its warnings stay on show
            props.run_bake = props.result_bake
        self.report({'INFO'}, f"MonoKinetics: re-baked '{coll.name}'")
        return {'FINISHED'}


class MONOKINETICS_OT_reset_settings(bpy.types.Operator):
    """Set body height and mass, joint model and display scales to the add-on preferences'
    defaults"""

    bl_idname = "monokinetics.reset_settings"
    bl_label = "Reset to Preferences"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        names = apply_preference_defaults(context.scene, preferences(context), force=True)
        self.report({'INFO'}, "MonoKinetics: " + ", ".join(names) + " from the preferences")
        return {'FINISHED'}


def menu_import(self, context):
    """Entries in File > Import."""
    self.layout.operator(MONOKINETICS_OT_import_tracks.bl_idname,
                         text="MonoKinetics 2D Tracks (.csv/.json/.npz)")
    self.layout.operator(MONOKINETICS_OT_import_mocap.bl_idname,
                         text="MonoKinetics Motion Capture (.bvh/.c3d/.trc/.mot/.npz)")
    self.layout.operator(MONOKINETICS_OT_bake_result.bl_idname,
                         text="MonoKinetics Result (.npz)")
