"""Runs INSIDE background Blender (``python extension_scenario.py -- CONFIG.json``).

Installs the built extension zip into the (temporary) user repository the way a user would,
enables / disables / re-enables it, drives both import operators on every input of the config,
runs the error paths, and writes everything pytest needs to check into ``config["result"]``
(JSON).  It checks nothing itself: the assertions live in ``tests/addon/test_extension.py``.
"""
from __future__ import annotations

import json
import sys
import traceback
from pathlib import Path

import bpy

REPO = "user_default"
MODULE = f"bl_ext.{REPO}.monokinetics"

argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
config = json.loads(Path(argv[0]).read_text())
result: dict = {"steps": []}


def step(name: str) -> None:
    result["steps"].append(name)


def registered() -> dict:
    return dict(
        op_tracks=hasattr(bpy.types, "MONOKINETICS_OT_import_tracks"),
        op_mocap=hasattr(bpy.types, "MONOKINETICS_OT_import_mocap"),
        panel=hasattr(bpy.types, "MONOKINETICS_PT_main"),
        scene_prop=hasattr(bpy.types.Scene, "monokinetics"),
        enabled=MODULE in bpy.context.preferences.addons,
    )


def snapshot() -> dict:
    """What a failed operator must leave unchanged."""
    sc = bpy.context.scene
    snap = dict(
        objects=sorted(o.name for o in bpy.data.objects),
        collections=sorted(c.name for c in bpy.data.collections),
        actions=sorted(a.name for a in bpy.data.actions),
        meshes=sorted(m.name for m in bpy.data.meshes),
        scene_objects=sorted(o.name for o in sc.objects),
        fps=[sc.render.fps, sc.render.fps_base], frame_range=[sc.frame_start, sc.frame_end],
    )
    props = getattr(sc, "monokinetics", None)
    if props is not None:
        snap["props"] = dict(tracks_path=props.tracks_path, mocap_path=props.mocap_path,
                             tracks_info=props.tracks_info, mocap_info=props.mocap_info)
    return snap


def module_files() -> dict:
    """Where the loaded MonoKinetics modules come from."""
    out = {}
    for name, mod in list(sys.modules.items()):
        f = getattr(mod, "__file__", None)
        if name == "__main__" or not f:
            continue
        in_source = f.startswith(config["source_root"] + "/") and \
            not f.startswith(config["source_root"] + "/.venv/")
        if "monokinetics" in name or in_source:
            out[name] = f
    return out


def describe_import(coll) -> dict:
    """Objects, keys and evaluated transforms of one imported collection."""
    anim = sys.modules[MODULE + ".addon.anim"]
    sc = bpy.context.scene
    info = dict(collection=coll.name, props={k: (list(v) if hasattr(v, "__len__")
                                                 and not isinstance(v, str) else v)
                                             for k, v in coll.items()},
                linked_to_scene=coll.name in sc.collection.children)
    objs = {}
    joints = {}
    for obj in coll.objects:
        d = dict(type=obj.type, parent=obj.parent.name if obj.parent else None,
                 mk_joint=obj.get("mk_joint"))
        if obj.type == 'MESH':
            d["world_verts"] = [list(obj.matrix_world @ v.co) for v in obj.data.vertices]
            d["mk_image_size"] = list(obj.get("mk_image_size", []))
            d["mk_pixels_per_unit"] = obj.get("mk_pixels_per_unit")
            d["normal"] = list(obj.data.polygons[0].normal) if obj.data.polygons else None
        objs[obj.name] = d
        if obj.get("mk_joint"):
            curves = {}
            for fc in anim.object_fcurves(obj):
                keys = anim.fcurve_keys(fc)
                curves[f"{fc.data_path}[{fc.array_index}]"] = dict(
                    frames=keys[:, 0].tolist(), values=keys[:, 1].tolist(),
                    interpolation=sorted({k.interpolation for k in fc.keyframe_points}))
            joints[obj["mk_joint"]] = dict(object=obj.name, curves=curves, world=[], scale=[])
    frames = list(range(sc.frame_start, sc.frame_end + 1))
    by_name = {j: bpy.data.objects[d["object"]] for j, d in joints.items()}
    for f in frames:
        sc.frame_set(f)
        for j, obj in by_name.items():
            joints[j]["world"].append(list(obj.matrix_world.translation))
            joints[j]["scale"].append(list(obj.matrix_world.to_scale()))
    info.update(objects=objs, joints=joints, frames=frames)
    adts = [o.animation_data for o in coll.objects if o.animation_data]
    info["actions"] = sorted({a.action.name for a in adts if a.action})
    if anim.uses_slotted_actions():
        info["slots"] = sorted(a.action_slot.identifier for a in adts if a.action_slot)
    info["scene"] = dict(fps=sc.render.fps, fps_base=sc.render.fps_base,
                         frame_start=sc.frame_start, frame_end=sc.frame_end,
                         tracks_info=sc.monokinetics.tracks_info,
                         mocap_info=sc.monokinetics.mocap_info)
    return info


OPS = dict(tracks=lambda: bpy.ops.monokinetics.import_tracks,
           mocap=lambda: bpy.ops.monokinetics.import_mocap)


def run_import(kind: str, path: str, label: str) -> dict:
    op = OPS[kind]()
    before = {c.name for c in bpy.data.collections}
    entry = dict(label=label, kind=kind, path=path)
    try:
        entry["return"] = sorted(op(filepath=path))
    except RuntimeError as exc:
        entry.update(ok=False, error=str(exc))
        return entry
    new = [c for c in bpy.data.collections if c.name not in before]
    entry.update(ok=True, new_collections=[c.name for c in new])
    if len(new) == 1:
        entry.update(describe_import(new[0]))
    return entry


def run_error(kind: str, path: str, label: str) -> dict:
    op = OPS[kind]()
    before = snapshot()
    entry = dict(label=label, kind=kind, path=path)
    try:
        entry["return"] = sorted(op(filepath=path))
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
        mod, name = idname.split(".")
        exists = hasattr(getattr(bpy.ops, mod), name) and \
            hasattr(bpy.types, f"{mod.upper()}_OT_{name}")
        self.log.append(["operator", idname, exists])
        return type("OpProps", (), {})()


def main() -> None:
    # 1. install the zip into the user repository and enable it
    step("install")
    result["before_install"] = registered()
    ret = bpy.ops.extensions.package_install_files(
        filepath=config["zip"], repo=REPO, enable_on_install=True)
    result["install_return"] = sorted(ret)
    result["after_install"] = registered()
    inst = Path(bpy.utils.user_resource('EXTENSIONS')) / REPO / "monokinetics"
    result["installed_dir"] = str(inst)
    result["installed_files"] = sorted(str(p.relative_to(inst)) for p in inst.rglob("*")
                                       if p.is_file() and "__pycache__" not in p.parts)

    # 2. disable, enable again
    step("disable")
    bpy.ops.preferences.addon_disable(module=MODULE)
    result["after_disable"] = registered()
    step("enable")
    bpy.ops.preferences.addon_enable(module=MODULE)
    result["after_enable"] = registered()
    prefs = bpy.context.preferences.addons[MODULE].preferences
    result["prefs"] = dict(bl_idname=type(prefs).bl_idname, pixels_per_unit=prefs.pixels_per_unit)
    panel = bpy.types.MONOKINETICS_PT_main
    result["panel"] = dict(space=panel.bl_space_type, region=panel.bl_region_type,
                           category=panel.bl_category)
    log = []
    panel.draw(type("P", (), {"layout": FakeLayout(log)})(), bpy.context)
    result["panel_draw"] = log
    sc = bpy.context.scene
    result["scene_defaults"] = dict(body_height=sc.monokinetics.body_height,
                                    body_mass=sc.monokinetics.body_mass,
                                    fps_override=sc.monokinetics.fps_override)

    # 3. imports
    step("imports")
    result["initial"] = snapshot()
    result["imports"] = []
    for item in config["imports"]:
        for key, value in item.get("prefs", {}).items():
            setattr(prefs, key, value)
        sc.monokinetics.fps_override = item.get("fps_override", 0.0)
        result["imports"].append(run_import(item["kind"], item["path"], item["label"]))
        prefs.pixels_per_unit = 1000.0
        sc.monokinetics.fps_override = 0.0
    result["modules"] = module_files()

    # 4. error paths: bad files, then failures injected midway through creating data
    step("errors")
    sc.frame_start, sc.frame_end = 7, 77
    result["errors"] = [run_error(e["kind"], e["path"], e["label"]) for e in config["errors"]]
    anim = sys.modules[MODULE + ".addon.anim"]
    errors_mod = sys.modules[MODULE + ".core.errors"]
    original = anim.animate_objects

    def failing(kind):
        def animate_objects(action_name, items, created):
            items = list(items)
            original(action_name, items[:2], created)  # some actions / keys exist already
            if kind == "typed":
                raise errors_mod.SolverError("injected failure while keying")
            raise ZeroDivisionError("injected bug while keying")
        return animate_objects

    result["injected"] = []
    for kind in ("typed", "bug"):
        for item in config["inject"]:
            anim.animate_objects = failing(kind)
            try:
                entry = run_error(item["kind"], item["path"], f"{item['label']}:{kind}")
            finally:
                anim.animate_objects = original
            result["injected"].append(entry)

    # 5. the batch job of the installed extension uses the installed add-on
    step("batch_installed")
    if config.get("batch"):
        batch = __import__(MODULE + ".addon.batch", fromlist=["batch"])
        b = config["batch"]
        rc = batch.main(["--tracks", b["tracks"], "--model", b["model"], "--height", "1.75",
                         "--mass", "75", "--frames", b["frames"], "--out", b["out"],
                         "--resolution", "64x36"])
        result["batch_installed"] = dict(rc=rc, after=registered())

    # 6. disabling removes everything registration added
    step("final_disable")
    bpy.ops.preferences.addon_disable(module=MODULE)
    result["final_disable"] = registered()
    step("done")


try:
    main()
except Exception:  # report any crash to pytest through the JSON, then fail the process
    result["crash"] = traceback.format_exc()
Path(config["result"]).write_text(json.dumps(result))
sys.exit(1 if "crash" in result else 0)
