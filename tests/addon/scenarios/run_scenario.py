"""Runs INSIDE background Blender (``python run_scenario.py -- CONFIG.json``).

Installs the built extension zip and drives the Run (``monokinetics.run``) on the config's 2D
tracks, writing what it saw into ``config["result"]`` (JSON); ``tests/addon/test_run.py`` checks
the report.  Two modes:

``config["mode"] == "main"``
    enable-time imports, the panels (drawn into a recording layout), the tracks preview of every
    input, the preferences' defaults, the error paths (bad tracks, wrong model files, bad
    settings, a failure midway), the synchronous Run through ``bpy.ops`` (collection, objects,
    keys at chosen frames, the Result saved as .npz for pytest to compare), a re-run, exports
    and a re-bake of the current result, then the **modal** Run: background Blender sends no
    events and ``INVOKE_DEFAULT`` runs ``execute()``, so a twin operator (the add-on's own
    ``_RunOperator`` behaviour under another ``bl_idname``) enters ``invoke()`` from
    ``execute()``; the live operator instance then gets ``modal()`` calls with TIMER / ESC /
    other events, exactly as Blender's event loop would deliver them.
``config["mode"] == "numpy_only"``
    a ``sys.meta_path`` blocker makes scipy, scikit-learn and cvxpy unimportable *before* the
    add-on is enabled; then the whole Run + bake (synchronous and modal) and the exports, and a
    record of every attempt to import a blocked module.
"""
from __future__ import annotations

import json
import sys
import time
import traceback
from pathlib import Path
from types import SimpleNamespace

import bpy

REPO = "user_default"
MODULE = f"bl_ext.{REPO}.monokinetics"
BLOCKED = ("scipy", "sklearn", "cvxpy")

argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
config = json.loads(Path(argv[0]).read_text())
result: dict = {"steps": []}
FRAMES = config.get("frames", [])
OUT = Path(config["out"])


class Blocker:
    """Makes the BLOCKED packages unimportable and records every attempt."""

    def __init__(self) -> None:
        self.attempts = []

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            self.attempts.append(name)
            raise ModuleNotFoundError(f"{name} is blocked (numpy-only inference)")
        return None


def step(name: str) -> None:
    result["steps"].append(name)


def mod(name: str):
    return sys.modules[f"{MODULE}.{name}"]


def vec(v) -> list:
    return [float(x) for x in v]


def loaded_modules() -> list:
    return sorted(m[len(MODULE) + 1:] for m in sys.modules if m.startswith(MODULE + "."))


DATA = ("objects", "collections", "actions", "meshes", "materials", "armatures", "cameras",
        "curves")
PROPS = ("tracks_path", "model", "model_path", "body_height", "body_mass", "result_path",
         "result_summary", "result_bake", "run_bake", "run_info", "run_warnings", "grf_scale",
         "torque_scale")


def snapshot() -> dict:
    """Everything a failed or cancelled Run must leave as it was."""
    sc = bpy.context.scene
    vl = bpy.context.view_layer
    snap = {g: sorted(i.name for i in getattr(bpy.data, g)) for g in DATA}
    snap.update(
        scene_objects=sorted(o.name for o in sc.objects),
        camera=sc.camera.name if sc.camera else None,
        fps=[sc.render.fps, sc.render.fps_base], frame_range=[sc.frame_start, sc.frame_end],
        frame_current=sc.frame_current,
        resolution=[sc.render.resolution_x, sc.render.resolution_y],
        selected=sorted(o.name for o in vl.objects if o.select_get()),
        active=vl.objects.active.name if vl.objects.active else None,
        mode=bpy.context.mode,
        props={k: (getattr(sc.monokinetics, k) if isinstance(getattr(sc.monokinetics, k),
                                                              (str, int, float))
                   else str(getattr(sc.monokinetics, k))) for k in PROPS},
        bakes=sorted((c.name, c.get("mk_bake"), c.get("mk_key")) for c in bpy.data.collections
                     if c.get("mk_kind") == "result"),
        user=user_state(),
    )
    return snap


def user_state() -> dict:
    out = {}
    for name in config.get("user_objects", []):
        obj = bpy.data.objects.get(name)
        out[name] = None if obj is None else dict(
            matrix=[vec(r) for r in obj.matrix_world], data=obj.data.name if obj.data else None,
            collections=sorted(c.name for c in obj.users_collection))
    return out


class FakeLayout:
    """Records what a panel's draw() asks for (no UI exists in background mode)."""

    def __init__(self, log):
        self.log = log
        self.use_property_split = self.use_property_decorate = False

    def _child(self, *args, **kwargs):
        return self

    box = column = row = split = _child

    def label(self, text="", **kwargs):
        self.log.append(["label", text])

    def prop(self, data, name, **kwargs):
        self.log.append(["prop", name, name in data.bl_rna.properties])

    def operator(self, idname, **kwargs):
        m, name = idname.split(".")
        exists = hasattr(getattr(bpy.ops, m), name) and \
            hasattr(bpy.types, f"{m.upper()}_OT_{name}")
        self.log.append(["operator", idname, exists])
        return type("OpProps", (), {})()


def draw(panel: str) -> list:
    log = []
    getattr(bpy.types, panel).draw(type("P", (), {"layout": FakeLayout(log)})(), bpy.context)
    return log


def draw_all() -> dict:
    return {p: draw(p) for p in ("MONOKINETICS_PT_main", "MONOKINETICS_PT_run",
                                 "MONOKINETICS_PT_result")}


def set_props(**kw) -> None:
    props = bpy.context.scene.monokinetics
    for k, v in kw.items():
        setattr(props, k, v)


def run_op(**kw):
    return sorted(bpy.ops.monokinetics.run(**kw))


def run_error(label: str, props: dict, op_kw: dict = None) -> dict:
    """Set the panel's settings, then a Run that must fail without changing anything."""
    pg = bpy.context.scene.monokinetics
    saved = {k: getattr(pg, k) for k in props if pg.is_property_set(k)}
    saved = {k: (tuple(v) if not isinstance(v, (str, int, float)) else v)
             for k, v in saved.items()}
    set_props(**props)
    before = snapshot()
    entry = dict(label=label, props={k: str(v) for k, v in props.items()})
    try:
        entry["return"] = run_op(**(op_kw or {}))
        entry["raised"] = None
    except RuntimeError as exc:
        entry["raised"] = str(exc)
    entry["before"], entry["after"] = before, snapshot()
    for k in props:  # back to how it was, unset included
        if k in saved:
            setattr(pg, k, saved[k])
        else:
            pg.property_unset(k)
    return entry


def run_collections() -> list:
    return [c for c in bpy.data.collections if c.get("mk_kind") == "result"
            and str(c.get("mk_key", "")).startswith("run:")]


def describe_run(coll, frames) -> dict:
    """Objects, keys at ``frames`` and evaluated bones of one Run's collection."""
    anim = mod("addon.anim")
    sc = bpy.context.scene
    info = dict(collection=coll.name, key=coll["mk_key"], bake=coll["mk_bake"],
                source=coll["mk_source"], linked=coll.name in sc.collection.children)
    objs, by_role = {}, {}
    for obj in coll.objects:
        objs[obj.name] = dict(type=obj.type, role=obj.get("mk_role"), bake=obj.get("mk_bake"),
                              joint=obj.get("mk_joint"), foot=obj.get("mk_foot"),
                              grf_scale=obj.get("mk_grf_scale [N/m]"),
                              torque_scale=obj.get("mk_torque_scale [N m/m]"))
        by_role.setdefault(obj.get("mk_role"), []).append(obj)
    info["objects"] = objs

    def keys(id_block) -> dict:
        out = {}
        for fc in anim.object_fcurves(id_block):
            k = anim.fcurve_keys(fc)
            out[f"{fc.data_path}[{fc.array_index}]"] = dict(
                n=len(k), frames=[float(x) for x in k[:, 0]],
                at={str(f): float(k[k[:, 0] == f, 1][0]) for f in frames
                    if (k[:, 0] == f).any()})
        return out

    arm = by_role["armature"][0]
    info["armature"] = dict(name=arm.name, bones=[b.name for b in arm.data.bones],
                            keys=keys(arm), head={})
    cams = by_role.get("camera", [])
    if cams:
        cam = cams[0]
        info["camera"] = dict(name=cam.name, type=cam.data.type, keys=keys(cam),
                              data_keys=keys(cam.data), scene_camera=sc.camera == cam)
    info["grf"] = {o["mk_foot"]: dict(keys=keys(o)) for o in by_role.get("grf", [])}
    info["torque"] = {o["mk_joint"]: dict(keys=keys(o)) for o in by_role.get("torque", [])}
    for f in frames:
        sc.frame_set(f)
        info["armature"]["head"][str(f)] = {pb.name: vec(arm.matrix_world @ pb.head)
                                            for pb in arm.pose.bones}
    info["scene"] = dict(fps=sc.render.fps, fps_base=sc.render.fps_base,
                         frame_start=sc.frame_start, frame_end=sc.frame_end,
                         summary=json.loads(sc.monokinetics.result_summary))
    return info


def save_current(name: str) -> str:
    res = mod("addon.bake").current_result(bpy.context)
    path = OUT / name
    res.save_npz(path)
    return str(path)


def install(enable: bool) -> None:
    ret = bpy.ops.extensions.package_install_files(filepath=config["zip"], repo=REPO,
                                                   enable_on_install=enable)
    result["install_return"] = sorted(ret)


# --------------------------------------------------------------------------- the modal Run


def make_probe():
    """A twin of ``monokinetics.run`` whose ``execute()`` enters the add-on's ``invoke()``
    (the path a click in the panel takes) -- background Blender cannot send it an event."""
    ops = mod("addon.operators")

    class MONOKINETICS_OT_run_modal_probe(ops._RunOperator, bpy.types.Operator):
        bl_idname = "monokinetics.run_modal_probe"
        bl_label = "Run (modal probe)"

        def execute(self, context):
            return self.invoke(context, SimpleNamespace(type='LEFTMOUSE', value='PRESS'))

    bpy.utils.register_class(MONOKINETICS_OT_run_modal_probe)
    return MONOKINETICS_OT_run_modal_probe


def event(kind: str, value: str = 'NOTHING'):
    return SimpleNamespace(type=kind, value=value)


PROGRESS_LOG: list = []


def instrument_progress() -> None:
    """Log every progress display of the modal Run (then do the real one)."""
    ops = mod("addon.operators")
    show, clear = ops.show_progress, ops.clear_progress

    def show_progress(context, workspace, job):
        PROGRESS_LOG.append(["show", job.fraction, job.message, workspace is not None])
        show(context, workspace, job)

    def clear_progress(context, workspace):
        PROGRESS_LOG.append(["clear", None, None, workspace is not None])
        clear(context, workspace)

    ops.show_progress, ops.clear_progress = show_progress, clear_progress


def start_modal() -> dict:
    ops = mod("addon.operators")
    entry = dict(poll_before=bool(bpy.ops.monokinetics.run.poll()))
    entry["start_return"] = sorted(bpy.ops.monokinetics.run_modal_probe())
    entry["active"] = ops.active_run() is not None
    entry["poll_running"] = bool(bpy.ops.monokinetics.run.poll())
    return entry


def modal_op():
    return mod("addon.operators")._ACTIVE_RUN.get("op")


def drive_modal(max_steps: int = 500, stop_after: int = None, stop_event: str = 'ESC') -> dict:
    """Send TIMER events to the live modal Run until it ends (or ESC after ``stop_after``)."""
    ops = mod("addon.operators")
    op = modal_op()
    job = ops.active_run()
    entry = dict(returns=[], fractions=[], during=[])
    # an event that is not ours passes through and does not step the pipeline
    n0 = len(job.step_seconds)
    entry["other_event"] = sorted(op.modal(bpy.context, event('MOUSEMOVE')))
    entry["other_event_stepped"] = len(job.step_seconds) != n0
    for i in range(max_steps):
        if stop_after is not None and i == stop_after:
            ret = sorted(op.modal(bpy.context, event(stop_event, 'PRESS')))
            entry["returns"].append(ret)
            entry["stopped_at"] = [job.fraction, job.message]
            break
        ret = sorted(op.modal(bpy.context, event('TIMER')))
        entry["returns"].append(ret)
        entry["fractions"].append(job.fraction)
        if ret != ["RUNNING_MODAL"]:
            break
        if i < 3:
            entry["during"].append(snapshot())
    entry["step_seconds"] = list(job.step_seconds)
    entry["generator_closed"] = job._gen is None
    entry["active_after"] = ops.active_run() is not None
    entry["poll_after"] = bool(bpy.ops.monokinetics.run.poll())
    entry["timer_after"] = getattr(op, "_timer", "missing") is None
    return entry


# --------------------------------------------------------------------------- main mode


def main_mode() -> None:
    step("install")
    install(enable=True)
    result["registered"] = {n: hasattr(bpy.types, n) for n in (
        "MONOKINETICS_OT_run", "MONOKINETICS_OT_rebake", "MONOKINETICS_OT_reset_settings",
        "MONOKINETICS_PT_main", "MONOKINETICS_PT_run", "MONOKINETICS_PT_result")}
    op_cls = bpy.types.MONOKINETICS_OT_run
    result["bl_options"] = sorted(op_cls.bl_options)
    result["panels"] = {p: dict(parent=getattr(getattr(bpy.types, p), "bl_parent_id", ""),
                                category=getattr(bpy.types, p).bl_category)
                        for p in ("MONOKINETICS_PT_main", "MONOKINETICS_PT_run",
                                  "MONOKINETICS_PT_result")}
    result["modules_after_enable"] = loaded_modules()
    result["draw_empty"] = draw_all()
    result["modules_after_draw"] = loaded_modules()
    sc = bpy.context.scene
    props = sc.monokinetics
    result["unset_after_enable"] = props.unset_defaults()

    step("preferences")
    prefs = bpy.context.preferences.addons[MODULE].preferences
    for k, v in config["prefs"].items():
        setattr(prefs, k, v)
    result["prefs"] = {k: getattr(prefs, k) for k in config["prefs"]}

    step("preview")
    result["preview"] = {}
    for label, path in config["preview"].items():
        props.tracks_path = path
        result["preview"][label] = dict(format=props.tracks_format,
                                        lines=props.tracks_preview.splitlines(),
                                        error=props.tracks_error)
    props.tracks_path = config["preview"]["openpose_folder"]
    props.fps_override = 50.0
    props.image_size_override = (1088, 1920)
    result["preview_overridden"] = dict(format=props.tracks_format,
                                        lines=props.tracks_preview.splitlines())
    result["draw_preview"] = draw("MONOKINETICS_PT_main")
    props.fps_override = 0.0
    props.image_size_override = (0, 0)
    props.tracks_path = ""
    result["modules_after_preview"] = loaded_modules()

    step("user")
    user_coll = bpy.data.collections.new("User stuff")
    sc.collection.children.link(user_coll)
    me = bpy.data.meshes.new("user_mesh")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    uo = bpy.data.objects.new("user_tri", me)
    user_coll.objects.link(uo)
    uo.location = (3.0, -2.0, 0.5)
    bpy.context.view_layer.update()
    sc.camera = bpy.data.objects.get("Camera")
    sc.frame_start, sc.frame_end = 1, 250
    config["user_objects"] = sorted(o.name for o in bpy.data.objects)
    result["user_before"] = user_state()

    step("errors")
    tracks = config["tracks"]
    errors = []
    for label, path in config["bad_tracks"].items():
        errors.append(run_error(f"tracks:{label}", dict(tracks_path=path)))
    errors.append(run_error("tracks:none", dict(tracks_path="")))
    errors.append(run_error("tracks:operator_path", dict(tracks_path=tracks),
                            dict(filepath=config["bad_tracks"]["corrupt"])))
    for label, path in config["bad_models"].items():
        errors.append(run_error(f"model:{label}", dict(tracks_path=tracks, model='FILE',
                                                       model_path=path)))
    errors.append(run_error("model:none", dict(tracks_path=tracks, model='FILE',
                                               model_path="")))
    errors.append(run_error("settings:image_size", dict(tracks_path=tracks,
                                                        image_size_override=(640, 0))))
    errors.append(run_error("tracks:too_short", dict(tracks_path=config["short_tracks"])))
    result["errors"] = errors
    result["unset_after_errors"] = props.unset_defaults()

    step("run")
    props.tracks_path = tracks
    before = snapshot()
    t = time.perf_counter()
    result["run_return"] = run_op()
    result["seconds_run"] = time.perf_counter() - t
    result["after_run"] = snapshot()
    result["before_run"] = before
    result["props_after_run"] = {k: getattr(props, k) for k in (
        "body_height", "body_mass", "model", "grf_scale", "torque_scale")}
    result["unset_after_run"] = props.unset_defaults()
    result["run_info_after_run"] = props.run_info
    result["theta_choice_after_run"] = props.theta_choice
    colls = run_collections()
    result["run_collections"] = [c.name for c in colls]
    result["run"] = describe_run(colls[0], FRAMES)
    result["run_result_npz"] = save_current("run_execute.npz")
    result["draw_after_run"] = draw_all()
    result["modules_after_run"] = loaded_modules()
    result["user_after_run"] = user_state()

    step("rerun")
    ids = snapshot()["bakes"]
    result["rerun_return"] = run_op()
    result["rerun"] = dict(before=ids, after=snapshot()["bakes"], user=user_state())

    step("exports")
    OUT.mkdir(parents=True, exist_ok=True)
    rep = {}
    for op, name in (("export_csv", "run.csv"), ("export_opensim", "run.mot")):
        try:
            rep[op] = sorted(getattr(bpy.ops.monokinetics, op)(filepath=str(OUT / name)))
        except RuntimeError as exc:
            rep[op] = str(exc)
    rep["files"] = sorted(p.name for p in OUT.iterdir())
    result["exports"] = rep

    step("rebake")
    props.torque_scale = 250.0
    before = snapshot()
    result["rebake_return"] = sorted(bpy.ops.monokinetics.rebake())
    after = snapshot()
    coll = run_collections()[0]
    result["rebake"] = dict(
        before=before["bakes"], after=after["bakes"], run_bake=props.run_bake,
        result_bake=props.result_bake,
        torque_scales=sorted({o.get("mk_torque_scale [N m/m]") for o in coll.objects
                              if o.get("mk_role") == "torque"}),
        warnings_drawn=[d[1] for d in draw("MONOKINETICS_PT_result") if d[0] == "label"])

    step("reset_settings")
    props.body_mass = 55.0
    result["reset_return"] = sorted(bpy.ops.monokinetics.reset_settings())
    result["after_reset"] = {k: getattr(props, k) for k in ("body_mass", "torque_scale")}

    step("modal")
    make_probe()
    instrument_progress()
    # a full modal Run
    before = snapshot()
    entry = start_modal()
    entry["draw_running"] = draw("MONOKINETICS_PT_run")
    entry.update(drive_modal())
    entry["progress_log"] = list(PROGRESS_LOG)
    entry["before"], entry["after"] = before, snapshot()
    entry["result_npz"] = save_current("run_modal.npz")
    entry["collections"] = [c.name for c in run_collections()]
    result["modal_full"] = entry

    # ESC midway (after two pipeline steps), at once, and Blender's own cancel()
    for label, stop_after in (("esc_midway", 2), ("esc_at_once", 0)):
        PROGRESS_LOG.clear()
        before = snapshot()
        entry = start_modal()
        entry.update(drive_modal(stop_after=stop_after))
        entry["progress_log"] = list(PROGRESS_LOG)
        entry["before"], entry["after"] = before, snapshot()
        result[f"modal_{label}"] = entry
    before = snapshot()
    entry = start_modal()
    op = modal_op()
    op.modal(bpy.context, event('TIMER'))
    op.cancel(bpy.context)
    entry.update(active_after=mod("addon.operators").active_run() is not None,
                 poll_after=bool(bpy.ops.monokinetics.run.poll()),
                 before=before, after=snapshot())
    result["modal_cancel_method"] = entry

    step("failure_midway")
    pipeline = mod("core.pipeline")
    errors_mod = mod("core.errors")
    original = pipeline.simulate_clip

    def diverging(*args, **kwargs):
        raise errors_mod.SolverError("injected divergence", frame=3)
        yield  # a generator, like the real one

    original_greedy = pipeline._greedy_phase_passes
    pipeline.simulate_clip = diverging
    pipeline._greedy_phase_passes = diverging          # the default per-phase choice too
    try:
        result["failure_execute"] = run_error("failure:execute", dict(tracks_path=tracks))
        before = snapshot()
        entry = start_modal()
        entry.update(drive_modal())
        entry["before"], entry["after"] = before, snapshot()
        result["failure_modal"] = entry
    finally:
        pipeline.simulate_clip = original
        pipeline._greedy_phase_passes = original_greedy

    step("theta_choice")
    pg = bpy.context.scene.monokinetics
    pg.tracks_path = tracks
    pg.theta_choice = 'first'
    result["first_rule_return"] = run_op()
    result["first_rule_run_info"] = pg.run_info
    pg.theta_choice = 'phase'

    step("refine_mode")
    modes = {}
    for name in ('offset', 'gauss-newton', 'both', 'auto'):
        pg.refine_mode = name
        modes[name] = mod("addon.operators").prepare_run(bpy.context).options["refine_modes"]
    result["refine_mode_options"] = {k: list(v) if not isinstance(v, str) else v
                                     for k, v in modes.items()}
    pg.lookahead = 0.25
    result["lookahead_option"] = mod("addon.operators").prepare_run(bpy.context).options[
        "lookahead"]
    pg.lookahead = 1.0

    step("disable")
    bpy.ops.preferences.addon_disable(module=MODULE)
    result["after_disable"] = {n: hasattr(bpy.types, n) for n in (
        "MONOKINETICS_OT_run", "MONOKINETICS_PT_run", "MONOKINETICS_OT_rebake")}
    step("done")


# --------------------------------------------------------------------------- numpy only


def numpy_only_mode() -> None:
    step("install")
    result["preloaded"] = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
    install(enable=False)
    result["enabled_after_install"] = MODULE in bpy.context.preferences.addons
    blocker = Blocker()
    sys.meta_path.insert(0, blocker)
    step("enable")
    bpy.ops.preferences.addon_enable(module=MODULE)
    result["enabled"] = MODULE in bpy.context.preferences.addons
    step("run")
    props = bpy.context.scene.monokinetics
    props.model = 'lifting'
    props.tracks_path = config["tracks"]
    result["preview"] = dict(format=props.tracks_format, error=props.tracks_error)
    t = time.perf_counter()
    result["run_return"] = run_op()
    result["seconds_run"] = time.perf_counter() - t
    colls = run_collections()
    result["collections"] = [c.name for c in colls]
    result["objects"] = len(colls[0].objects) if colls else 0
    result["summary"] = json.loads(props.result_summary) if props.result_summary else None
    result["run_result_npz"] = save_current("numpy_only.npz")
    step("modal")
    props.tracks_path = config["modal_tracks"]
    make_probe()
    entry = start_modal()
    entry.update(drive_modal())
    result["modal"] = entry
    step("exports")
    OUT.mkdir(parents=True, exist_ok=True)
    rep = {}
    for op, name in (("export_csv", "np.csv"), ("export_opensim", "np.mot")):
        try:
            rep[op] = sorted(getattr(bpy.ops.monokinetics, op)(filepath=str(OUT / name)))
        except RuntimeError as exc:
            rep[op] = str(exc)
    result["exports"] = rep
    result["attempts"] = sorted(set(blocker.attempts))
    result["blocked_loaded"] = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
    result["pipeline_loaded"] = f"{MODULE}.core.pipeline" in sys.modules
    step("done")


try:
    OUT.mkdir(parents=True, exist_ok=True)
    {"main": main_mode, "numpy_only": numpy_only_mode}[config["mode"]]()
except Exception:
    result["crash"] = traceback.format_exc()
Path(config["result"]).write_text(json.dumps(result))
sys.exit(1 if "crash" in result else 0)
