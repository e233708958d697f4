"""Runs INSIDE background Blender (``python bake_scenario.py -- CONFIG.json``).

Installs the built extension zip, enables it, and drives ``monokinetics.bake_result`` (and the
result exports when they are registered) on the result files of the config: bakes, re-bakes, a
second source, the error paths (bad files, failures injected midway), Blender's own BVH / FBX
export and re-import of the baked armature, the panel, a 300-frame timing.  It writes what it
saw into ``config["result"]`` (JSON) and checks nothing itself: ``tests/addon/test_bake.py``
compares the report with the Result files.
"""
from __future__ import annotations

import json
import sys
import time
import traceback
from pathlib import Path

import bpy

REPO = "user_default"
MODULE = f"bl_ext.{REPO}.monokinetics"

argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
config = json.loads(Path(argv[0]).read_text())
result: dict = {"steps": []}
FRAMES = config["frames"]


def step(name: str) -> None:
    result["steps"].append(name)


def mod(name: str):
    return sys.modules[f"{MODULE}.{name}"]


def vec(v) -> list:
    return [float(x) for x in v]


def mat(m) -> list:
    return [vec(row) for row in m]


DATA = ("objects", "collections", "actions", "meshes", "materials", "armatures", "cameras",
        "curves")


def snapshot() -> dict:
    """Everything a failed bake must leave as it was."""
    sc = bpy.context.scene
    snap = {g: sorted(i.name for i in getattr(bpy.data, g)) for g in DATA}
    snap.update(
        scene_objects=sorted(o.name for o in sc.objects),
        camera=sc.camera.name if sc.camera else None,
        fps=[sc.render.fps, sc.render.fps_base], frame_range=[sc.frame_start, sc.frame_end],
        resolution=[sc.render.resolution_x, sc.render.resolution_y],
        selected=sorted(o.name for o in bpy.context.view_layer.objects if o.select_get()),
        active=(bpy.context.view_layer.objects.active.name
                if bpy.context.view_layer.objects.active else None),
        mode=bpy.context.mode,
        props=dict(result_path=sc.monokinetics.result_path,
                   result_summary=sc.monokinetics.result_summary),
        user=user_state(),
    )
    return snap


def user_state() -> dict:
    """The user's own objects: names, transforms, data, collections."""
    out = {}
    for name in config["user_objects"]:
        obj = bpy.data.objects.get(name)
        out[name] = None if obj is None else dict(
            matrix=mat(obj.matrix_world), data=obj.data.name if obj.data else None,
            collections=sorted(c.name for c in obj.users_collection))
    return out


def bake(path: str):
    return sorted(bpy.ops.monokinetics.bake_result(filepath=path))


def fcurve_info(id_block) -> dict:
    anim = mod("addon.anim")
    out = {}
    for fc in anim.object_fcurves(id_block):
        keys = anim.fcurve_keys(fc)
        out[f"{fc.data_path}[{fc.array_index}]"] = dict(
            n=len(keys), first=float(keys[0, 0]) if len(keys) else None,
            last=float(keys[-1, 0]) if len(keys) else None,
            group=fc.group.name if fc.group else None,
            interpolation=sorted({k.interpolation for k in fc.keyframe_points}))
    return out


def describe_bake(coll) -> dict:
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    sc = bpy.context.scene
    info = dict(collection=coll.name, linked=coll.name in sc.collection.children,
                props={k: coll[k] for k in ("mk_kind", "mk_key", "mk_source", "mk_bake",
                                            "mk_first_frame", "mk_fps")},
                summary=json.loads(coll["mk_summary"]))
    objs = {}
    for obj in coll.objects:
        objs[obj.name] = dict(
            type=obj.type, role=obj.get("mk_role"), data=obj.data.name if obj.data else None,
            materials=[m.name for m in getattr(obj.data, "materials", []) if m],
            bake=obj.get("mk_bake"), parent=obj.parent.name if obj.parent else None,
            joint=obj.get("mk_joint"), foot=obj.get("mk_foot"))
    info["objects"] = objs
    by_role = {}
    for obj in coll.objects:
        by_role.setdefault(obj.get("mk_role"), []).append(obj)
    arm = by_role["armature"][0]
    info["armature"] = dict(
        name=arm.name, bones=[b.name for b in arm.data.bones],
        parents={b.name: b.parent.name if b.parent else None for b in arm.data.bones},
        connected=[b.name for b in arm.data.bones if b.use_connect],
        rest_head={b.name: vec(b.head_local) for b in arm.data.bones},
        rest_tail={b.name: vec(b.tail_local) for b in arm.data.bones},
        rotation_modes=sorted({pb.rotation_mode for pb in arm.pose.bones}),
        matrix_world=mat(arm.matrix_world),
        custom_props=sorted(k for k in arm.keys() if not k.startswith("mk_")
                            and not k.startswith("_")),
        e_lv=arm.get("mk_e_lv"),
        fcurves=fcurve_info(arm),
        head={}, tail={}, props={})
    info["action"] = dict(name=arm.animation_data.action.name,
                          slot=(arm.animation_data.action_slot.identifier
                                if getattr(arm.animation_data, "action_slot", None) else None))
    grf = {o["mk_foot"]: o for o in by_role.get("grf", [])}
    torque = {o["mk_joint"]: o for o in by_role.get("torque", [])}
    nrsfm_joints = {o["mk_joint"]: o for o in by_role.get("nrsfm_joint", [])}
    cams = by_role.get("camera", [])
    info["grf"] = {k: dict(base=[], tip=[], scale=[], fcurves=fcurve_info(o),
                           rotation_mode=o.rotation_mode) for k, o in grf.items()}
    info["torque"] = {k: dict(location=[], scale=[]) for k in torque}
    info["nrsfm"] = {k: [] for k in nrsfm_joints}
    info["nrsfm_mesh"] = []
    joints = config["joints"]
    if cams:
        cam = cams[0]
        info["camera"] = dict(
            name=cam.name, type=cam.data.type, sensor_fit=cam.data.sensor_fit,
            sensor_width=cam.data.sensor_width, scene_camera=sc.camera == cam,
            resolution=[sc.render.resolution_x, sc.render.resolution_y],
            fcurves=fcurve_info(cam), data_fcurves=fcurve_info(cam.data),
            matrix=[], lens=[], ortho_scale=[], view=[])
        path = by_role["camera_path"][0]
        n = len(path.data.splines[0].points)
        info["camera_path"] = dict(
            type=path.type, splines=len(path.data.splines),
            spline_type=path.data.splines[0].type,
            points=[vec(p.co) for p in path.data.splines[0].points], n=n,
            matrix_world=mat(path.matrix_world))
    if by_role.get("nrsfm"):
        nm = by_role["nrsfm"][0]
        info["nrsfm_object"] = dict(modifiers=[(m.type, getattr(getattr(m, "object", None),
                                                                "name", None))
                                               for m in nm.modifiers],
                                    vertices=len(nm.data.vertices), edges=len(nm.data.edges))
    ground = by_role["ground"][0]
    info["ground"] = dict(z=[float((ground.matrix_world @ v.co).z) for v in ground.data.vertices],
                          verts=[vec(ground.matrix_world @ v.co) for v in ground.data.vertices])
    mats = {}
    for m in bpy.data.materials:
        if m.get("mk_bake") == coll["mk_bake"]:
            bsdf = next((n for n in m.node_tree.nodes
                         if n.bl_idname == "ShaderNodeBsdfPrincipled"), None)
            mats[m.name] = dict(diffuse=vec(m.diffuse_color),
                                emission=(vec(bsdf.inputs["Emission Color"].default_value),
                                          float(bsdf.inputs["Emission Strength"].default_value))
                                if bsdf else None)
    info["materials"] = mats

    skin = None
    if by_role.get("nrsfm"):
        skin = next(m for m in by_role["nrsfm"][0].modifiers if m.type == 'SKIN')
    for f in FRAMES:
        sc.frame_set(f)
        a = info["armature"]
        a["head"][f] = {pb.name: vec(arm.matrix_world @ pb.head) for pb in arm.pose.bones}
        a["tail"][f] = {pb.name: vec(arm.matrix_world @ pb.tail) for pb in arm.pose.bones}
        a["props"][f] = {k: float(arm[k]) for k in a["custom_props"]}
        for k, o in grf.items():
            g = info["grf"][k]
            g["base"].append(vec(o.matrix_world @ Vector((0.0, 0.0, 0.0))))
            g["tip"].append(vec(o.matrix_world @ Vector((0.0, 0.0, 1.0))))
            g["scale"].append(vec(o.matrix_world.to_scale()))
        for k, o in torque.items():
            info["torque"][k]["location"].append(vec(o.matrix_world.translation))
            info["torque"][k]["scale"].append(vec(o.matrix_world.to_scale()))
        for k, o in nrsfm_joints.items():
            info["nrsfm"][k].append(vec(o.matrix_world.translation))
        if skin is not None:  # the hooked vertices, without the skin on top
            nm = by_role["nrsfm"][0]
            skin.show_viewport = False
            dg = bpy.context.evaluated_depsgraph_get()
            ev = nm.evaluated_get(dg)
            me = ev.to_mesh()
            info["nrsfm_mesh"].append([vec(nm.matrix_world @ v.co) for v in me.vertices])
            ev.to_mesh_clear()
            skin.show_viewport = True
        if cams:
            cam = cams[0]
            c = info["camera"]
            c["matrix"].append(mat(cam.matrix_world))
            c["lens"].append(float(cam.data.lens))
            c["ortho_scale"].append(float(cam.data.ortho_scale))
            c["view"].append([vec(world_to_camera_view(sc, cam, Vector(p)))
                              for p in config["positions"][str(f)]])
    if skin is not None:
        dg = bpy.context.evaluated_depsgraph_get()
        ev = by_role["nrsfm"][0].evaluated_get(dg)
        info["nrsfm_object"]["skin_vertices"] = len(ev.to_mesh().vertices)
        ev.to_mesh_clear()
    info["frames"] = FRAMES
    info["joints"] = joints
    info["scene"] = dict(fps=sc.render.fps, fps_base=sc.render.fps_base,
                         frame_start=sc.frame_start, frame_end=sc.frame_end,
                         summary=sc.monokinetics.result_summary)
    return info


def run_error(path: str, label: str) -> dict:
    before = snapshot()
    entry = dict(label=label, path=path)
    try:
        entry["return"] = bake(path)
        entry["raised"] = None
    except RuntimeError as exc:
        entry["raised"] = str(exc)
    entry["before"], entry["after"] = before, snapshot()
    return entry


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


def draw_panel() -> list:
    log = []
    bpy.types.MONOKINETICS_PT_result.draw(type("P", (), {"layout": FakeLayout(log)})(),
                                          bpy.context)
    return log


def bake_ids() -> dict:
    return {c.name: c["mk_bake"] for c in bpy.data.collections if c.get("mk_kind") == "result"}


def export_roundtrip(arm_name: str, out: Path) -> dict:
    """Blender's own BVH and FBX exporters on the baked armature, then their importers."""
    import addon_utils
    from mathutils import Vector  # noqa: F401

    for m in ("io_anim_bvh", "io_scene_fbx"):
        addon_utils.enable(m, default_set=True)
    sc = bpy.context.scene
    arm = bpy.data.objects[arm_name]
    vl = bpy.context.view_layer
    for o in vl.objects:
        o.select_set(False)
    arm.select_set(True)
    vl.objects.active = arm
    rep = {}
    bvh = out / "baked.bvh"
    fbx = out / "baked.fbx"
    rep["bvh_return"] = sorted(bpy.ops.export_anim.bvh(
        filepath=str(bvh), frame_start=sc.frame_start, frame_end=sc.frame_end,
        root_transform_only=False))
    rep["fbx_return"] = sorted(bpy.ops.export_scene.fbx(
        filepath=str(fbx), use_selection=True, object_types={'ARMATURE'}, bake_anim=True,
        add_leaf_bones=False, bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
        bake_anim_simplify_factor=0.0))
    rep["bvh_text_head"] = bvh.read_text()[:4000]
    rep["bvh_frames_line"] = next(ln for ln in bvh.read_text().splitlines()
                                  if ln.startswith("Frames:"))
    rep["fbx_size"] = fbx.stat().st_size
    rep["fbx_magic"] = fbx.read_bytes()[:18].decode("latin-1")
    imported = {}
    before = set(bpy.data.objects)
    bpy.ops.import_anim.bvh(filepath=str(bvh), axis_forward='Y', axis_up='Z',
                            update_scene_fps=False, update_scene_duration=False)
    imported["bvh"] = [o for o in bpy.data.objects if o not in before and o.type == 'ARMATURE']
    before = set(bpy.data.objects)
    bpy.ops.import_scene.fbx(filepath=str(fbx), anim_offset=0.0)
    imported["fbx"] = [o for o in bpy.data.objects if o not in before and o.type == 'ARMATURE']
    for kind, objs in imported.items():
        ob = objs[0]
        heads = {}
        for f in FRAMES:
            sc.frame_set(f)
            heads[f] = {pb.name: vec(ob.matrix_world @ pb.head) for pb in ob.pose.bones}
        rep[kind] = dict(bones=sorted(b.name for b in ob.data.bones), head=heads)
    # remove what the importers made
    made = [o for objs in imported.values() for o in objs]
    made += [c for objs in imported.values() for o in objs for c in o.children_recursive]
    datas = [o.data for o in made if o.data is not None]
    acts = [o.animation_data.action for o in made
            if o.animation_data and o.animation_data.action]
    bpy.data.batch_remove(ids=list(set(made)) + list(set(datas)) + list(set(acts)))
    return rep


def main() -> None:
    step("install")
    ret = bpy.ops.extensions.package_install_files(
        filepath=config["zip"], repo=REPO, enable_on_install=True)
    result["install_return"] = sorted(ret)
    result["registered"] = dict(
        bake=hasattr(bpy.types, "MONOKINETICS_OT_bake_result"),
        panel=hasattr(bpy.types, "MONOKINETICS_PT_result"),
        export_csv=hasattr(bpy.types, "MONOKINETICS_OT_export_csv"),
        export_opensim=hasattr(bpy.types, "MONOKINETICS_OT_export_opensim"))
    op_cls = bpy.types.MONOKINETICS_OT_bake_result
    result["bl_options"] = sorted(op_cls.bl_options)
    result["panel"] = dict(parent=bpy.types.MONOKINETICS_PT_result.bl_parent_id,
                           category=bpy.types.MONOKINETICS_PT_result.bl_category)
    result["panel_draw_empty"] = draw_panel()
    sc = bpy.context.scene
    result["defaults"] = {k: getattr(sc.monokinetics, k) for k in (
        "grf_scale", "grf_threshold", "torque_scale", "bake_nrsfm", "bake_camera")}

    # the user's own things: the startup objects plus a collection with an object of theirs
    step("user")
    user_coll = bpy.data.collections.new("User stuff")
    sc.collection.children.link(user_coll)
    me = bpy.data.meshes.new("user_mesh")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    uo = bpy.data.objects.new("user_tri", me)
    user_coll.objects.link(uo)
    uo.location = (3.0, -2.0, 0.5)
    bpy.context.view_layer.update()  # matrix_world follows location on evaluation
    sc.camera = bpy.data.objects.get("Camera")
    config["user_objects"] = sorted(o.name for o in bpy.data.objects)
    result["user_objects"] = config["user_objects"]
    result["user_before"] = user_state()

    step("errors_empty_scene")
    result["errors"] = [run_error(p, label) for label, p in config["errors"].items()]

    step("bake")
    files = config["results"]
    t = time.perf_counter()
    result["bake_return"] = bake(files["walk"])
    result["seconds_bake_walk"] = time.perf_counter() - t
    result["after_first"] = snapshot()
    result["bake_ids_first"] = bake_ids()
    coll = next(c for c in bpy.data.collections if c.get("mk_kind") == "result")
    result["walk"] = describe_bake(coll)
    result["panel_draw"] = draw_panel()
    result["user_after_bake"] = user_state()

    step("rebake")
    result["rebake_return"] = bake(files["walk"])
    result["after_rebake"] = snapshot()
    result["bake_ids_rebake"] = bake_ids()

    step("second_source")
    result["persp_return"] = bake(files["walk_persp"])
    persp = next(c for c in bpy.data.collections if c.get("mk_kind") == "result"
                 and c["mk_key"] == files["walk_persp"])
    result["walk_persp"] = describe_bake(persp)
    ids = bake_ids()
    bake(files["walk"])  # re-bake the first: the second stays as it is
    result["bake_ids_two"] = dict(before=ids, after=bake_ids())

    step("options")
    sc.monokinetics.bake_nrsfm = False
    sc.monokinetics.bake_camera = False
    sc.monokinetics.grf_scale = 500.0
    sc.monokinetics.torque_scale = 250.0
    bake(files["walk"])
    coll = next(c for c in bpy.data.collections if c.get("mk_kind") == "result"
                and c["mk_key"] == files["walk"])
    result["options"] = describe_bake(coll)
    for k, v in result["defaults"].items():
        setattr(sc.monokinetics, k, v)
    bake(files["walk"])

    step("errors_with_bake")
    sc.camera = bpy.data.objects.get("Camera")
    result["errors_with_bake"] = [run_error(p, label) for label, p in config["errors"].items()]

    step("injected")
    bake_mod = mod("addon.bake")
    errors_mod = mod("core.errors")
    original = bake_mod._Bake.nrsfm_skeleton
    original_key = bake_mod._Bake.key_everything

    def failing(kind, where):
        def fn(self):
            (original if where == "nrsfm" else original_key)(self)
            if kind == "typed":
                raise errors_mod.SolverError("injected failure while baking")
            raise ZeroDivisionError("injected bug while baking")
        return fn

    result["injected"] = []
    for kind in ("typed", "bug"):
        for where in ("nrsfm", "keys"):
            attr = "nrsfm_skeleton" if where == "nrsfm" else "key_everything"
            setattr(bake_mod._Bake, attr, failing(kind, where))
            try:
                entry = run_error(files["walk"], f"{kind}:{where}")
            finally:
                bake_mod._Bake.nrsfm_skeleton = original
                bake_mod._Bake.key_everything = original_key
            result["injected"].append(entry)
    # a failure while in edit mode (creating bones)
    orig_plan = bake_mod.plan_armature

    def bad_plan(res):  # a parent index out of range: IndexError while bones are being made
        plan = orig_plan(res)
        plan.parents = plan.parents[:-1] + (99,)
        return plan
    bake_mod.plan_armature = bad_plan
    try:
        result["injected"].append(run_error(files["walk"], "bug:armature"))
    finally:
        bake_mod.plan_armature = orig_plan

    step("exports")
    out = Path(config["out"])
    out.mkdir(parents=True, exist_ok=True)
    walk_coll = next(c for c in bpy.data.collections if c.get("mk_kind") == "result"
                     and c["mk_key"] == files["walk"])
    arm_name = next(o.name for o in walk_coll.objects if o.get("mk_role") == "armature")
    sc.frame_start, sc.frame_end = walk_coll["mk_first_frame"], \
        walk_coll["mk_first_frame"] + config["n_frames"] - 1
    result["blender_exports"] = export_roundtrip(arm_name, out)
    bake(files["walk"])  # the panel's "current result" is the walk again
    if result["registered"]["export_csv"]:
        rep = {}
        for op, name in (("export_csv", "walk.csv"), ("export_opensim", "walk.mot")):
            try:
                rep[op] = dict(ret=sorted(getattr(bpy.ops.monokinetics, op)(
                    filepath=str(out / name))))
            except RuntimeError as exc:
                rep[op] = dict(error=str(exc))
        rep["files"] = sorted(p.name for p in out.iterdir())
        result["result_exports"] = rep

    step("timing")
    t = time.perf_counter()
    bake(files["bench"])
    result["seconds_bake_bench"] = time.perf_counter() - t
    result["bench_frames"] = sc.frame_end - sc.frame_start + 1

    step("disable")
    bpy.ops.preferences.addon_disable(module=MODULE)
    result["after_disable"] = dict(
        bake=hasattr(bpy.types, "MONOKINETICS_OT_bake_result"),
        panel=hasattr(bpy.types, "MONOKINETICS_PT_result"),
        scene_prop=hasattr(bpy.types.Scene, "monokinetics"))
    step("done")


try:
    main()
except Exception:
    result["crash"] = traceback.format_exc()
Path(config["result"]).write_text(json.dumps(result))
sys.exit(1 if "crash" in result else 0)
