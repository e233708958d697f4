"""Headless MonoKinetics job: import, frame, save, render, summarise.

Run it with a Blender executable or with the bpy wheel's Python::

    blender -b --python addon/batch.py -- --tracks T.csv --mocap M.npz --out DIR [--resolution WxH]
    .venv/bin/python addon/batch.py --tracks T.csv --mocap M.npz --out DIR

Arguments after ``--`` are the job's when ``--`` is present (Blender's convention); otherwise,
under the bpy wheel, everything after the script name.  The add-on is used as installed when an
enabled extension provides it (``bl_ext.<repo>.monokinetics``), otherwise it is registered from
the source tree this file belongs to.

The job starts from an empty scene, runs ``monokinetics.import_tracks`` then
``monokinetics.import_mocap`` (the scene keeps the mocap's frame rate and the longer frame
range), moves the tracks' image plane beside the walker, adds render proxies (spheres on the
joints, sticks along the bones: empties do not render), a camera that frames everything over the
whole range, and a sun.

Writes ``DIR/scene.blend``, ``DIR/render.png`` (Workbench) and ``DIR/summary.json``.  Exits 0 on
success; on failure prints one line ``monokinetics batch: error: ...`` to stderr and exits 1
(2 for bad arguments).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import math
import sys
import time
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

import bpy

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
SOURCE_PACKAGE = "monokinetics"


class JobError(Exception):
    """A failure to report in one line."""


def job_argv(argv: Optional[Sequence[str]] = None) -> List[str]:
    """The job's own arguments in a command line like ``sys.argv`` (the default): after ``--``
    if present; else, under the bpy wheel, after the script."""
    argv = list(sys.argv if argv is None else argv)
    if "--" in argv:
        return argv[argv.index("--") + 1:]
    if bpy.app.binary_path:  # a real Blender: its own options are not ours
        return []
    return argv[1:]


def _resolution(text: str) -> Tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH (e.g. 960x540), got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"resolution out of range 16..8192: {text!r}")
    return w, h


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="addon/batch.py",
        description="Import 2D tracks and mocap into Blender, save the scene, render a preview.")
    ap.add_argument("--tracks", type=Path, required=True,
                    help="2D track file or OpenPose folder")
    ap.add_argument("--mocap", type=Path, required=True, help="3D motion capture file")
    ap.add_argument("--out", type=Path, required=True, help="output folder (created)")
    ap.add_argument("--resolution", type=_resolution, default=(960, 540),
                    help="render size WxH (default 960x540)")
    ap.add_argument("--frame", type=int, default=None,
                    help="frame to render (default: the middle of the scene's range)")
    return ap.parse_args(list(argv))


def ensure_addon() -> str:
    """Make the operators available; returns the add-on's module name."""
    for addon in bpy.context.preferences.addons:
        if addon.module.rsplit(".", 1)[-1] == "monokinetics" and addon.module.startswith("bl_ext."):
            return addon.module
    if SOURCE_PACKAGE not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            SOURCE_PACKAGE, PACKAGE_ROOT / "__init__.py",
            submodule_search_locations=[str(PACKAGE_ROOT)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[SOURCE_PACKAGE] = module
        spec.loader.exec_module(module)
        module.register()
    return SOURCE_PACKAGE


def _run_operator(op, **kwargs) -> None:
    try:
        op(**kwargs)
    except RuntimeError as exc:  # bpy.ops turns an operator's error report into RuntimeError
        msg = str(exc).strip().splitlines()
        raise JobError(msg[-1].removeprefix("Error: ") if msg else "operator failed") from None


def _imported(kind: str):
    colls = [c for c in bpy.data.collections if c.get("mk_kind") == kind]
    return colls[-1]


def _bounds(coll) -> Tuple[List[float], List[float]]:
    b = list(coll["mk_bounds"])
    return b[:3], b[3:]


def place_side_by_side(tracks_coll, mocap_coll, gap: float = 0.5) -> None:
    """Move the tracks' image plane beside the mocap, along +X (they share the origin)."""
    tmin, tmax = _bounds(tracks_coll)
    mmin, mmax = _bounds(mocap_coll)
    plane = next(o for o in tracks_coll.objects if o.type == 'MESH')
    shift = (mmax[0] + gap - tmin[0], 0.5 * (mmin[1] + mmax[1]), 0.0)
    plane.location = shift
    lo = [min(m, t + s) for m, t, s in zip(mmin, tmin, shift)]
    hi = [max(m, t + s) for m, t, s in zip(mmax, tmax, shift)]
    bpy.context.scene["mk_job_bounds"] = lo + hi


def add_render_proxies(module: str, colls) -> int:
    """Spheres on the joints and sticks along the bones (empties do not render).

    Each sphere is a child of its joint empty (so an occluded joint, keyed to scale 0, vanishes);
    each stick copies the location of the nearest ancestor joint present and stretches to the
    joint.  They live in their own collection, ``MonoKinetics render proxies``; returns how many
    were made.
    """
    import bmesh
    from mathutils import Matrix

    parents = importlib.import_module(f"{module}.core.skeleton").PARENT
    sphere = bpy.data.meshes.new("mk_proxy_sphere")
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=12, v_segments=8, radius=1.0)
    bm.to_mesh(sphere)
    bm.free()
    stick = bpy.data.meshes.new("mk_proxy_stick")  # radius 1, from the origin to +Y = 1
    bm = bmesh.new()
    bmesh.ops.create_cone(bm, cap_ends=True, segments=8, radius1=1.0, radius2=1.0, depth=1.0,
                          matrix=Matrix.Translation((0.0, 0.5, 0.0)) @ Matrix.Rotation(
                              -0.5 * math.pi, 4, 'X'))
    bm.to_mesh(stick)
    bm.free()
    for mesh in (sphere, stick):
        for poly in mesh.polygons:
            poly.use_smooth = True
    proxies = bpy.data.collections.new("MonoKinetics render proxies")
    bpy.context.scene.collection.children.link(proxies)
    n = 0
    for coll, color in colls:
        empties = {o["mk_joint"]: o for o in coll.objects if o.type == 'EMPTY' and "mk_joint" in o}
        for obj in empties.values():
            proxy = bpy.data.objects.new(f"{obj.name}.proxy", sphere)
            proxy.parent = obj
            r = obj.empty_display_size
            proxy.scale = (r, r, r)
            proxy.color = color
            proxies.objects.link(proxy)
            n += 1
        for child in empties:
            parent = parents[child]
            while parent is not None and parent not in empties:  # skip joints the file lacks
                parent = parents[parent]
            if parent is None:
                continue
            a, b = empties[parent], empties[child]
            proxy = bpy.data.objects.new(f"{b.name}.bone", stick)
            r = 0.4 * a.empty_display_size
            proxy.scale = (r, 1.0, r)
            proxy.color = color
            loc = proxy.constraints.new('COPY_LOCATION')
            loc.target = a
            stretch = proxy.constraints.new('STRETCH_TO')
            stretch.target = b
            stretch.rest_length = 1.0
            stretch.volume = 'NO_VOLUME'
            proxies.objects.link(proxy)
            n += 1
    return n


def setup_camera_and_light(scene, resolution: Tuple[int, int]) -> None:
    """A perspective camera that sees the whole job's bounding box from the front-left, a sun."""
    from mathutils import Vector

    lo, hi = Vector(scene["mk_job_bounds"][:3]), Vector(scene["mk_job_bounds"][3:])
    centre = 0.5 * (lo + hi)
    cam_data = bpy.data.cameras.new("MonoKinetics camera")
    cam_data.lens = 35.0
    cam = bpy.data.objects.new("MonoKinetics camera", cam_data)
    scene.collection.objects.link(cam)
    w, h = resolution
    # sensor fit AUTO: ``angle`` spans the larger image side
    tan_big = math.tan(0.5 * cam_data.angle)
    tan_x, tan_y = (tan_big, tan_big * h / w) if w >= h else (tan_big * w / h, tan_big)
    forward = Vector((0.35, 1.0, -0.3)).normalized()  # looking along +Y, a little down
    right = forward.cross(Vector((0.0, 0.0, 1.0))).normalized()
    up = right.cross(forward)
    distance = 0.0
    for i in range(8):  # nearest distance at which every corner of the box is in view
        corner = Vector([(hi if (i >> k) & 1 else lo)[k] for k in range(3)]) - centre
        depth = corner.dot(forward)
        distance = max(distance, abs(corner.dot(right)) / tan_x - depth,
                       abs(corner.dot(up)) / tan_y - depth)
    distance = 1.1 * max(distance, 0.5)
    cam.location = centre - distance * forward
    cam.rotation_euler = forward.to_track_quat('-Z', 'Y').to_euler()
    cam_data.clip_end = max(100.0, 4.0 * distance)
    scene.camera = cam

    sun_data = bpy.data.lights.new("MonoKinetics sun", type='SUN')
    sun_data.energy = 3.0
    sun = bpy.data.objects.new("MonoKinetics sun", sun_data)
    sun.rotation_euler = (math.radians(50.0), 0.0, math.radians(30.0))
    scene.collection.objects.link(sun)


def setup_render(scene, resolution: Tuple[int, int], path: Path) -> None:
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'PNG'
    scene.render.filepath = str(path)
    scene.render.film_transparent = False
    if scene.world is None:
        scene.world = bpy.data.worlds.new("MonoKinetics world")
    scene.world.color = (0.02, 0.022, 0.026)
    shading = scene.display.shading
    shading.light = 'STUDIO'
    shading.color_type = 'OBJECT'


def run(args: argparse.Namespace) -> dict:
    t0 = time.perf_counter()
    seconds = {}
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.read_homefile(use_empty=True)
    module = ensure_addon()
    scene = bpy.context.scene

    t = time.perf_counter()
    _run_operator(bpy.ops.monokinetics.import_tracks, filepath=str(args.tracks.resolve()))
    tracks_coll = _imported("tracks2d")
    tracks_info = scene.monokinetics.tracks_info
    tracks_end = scene.frame_end
    seconds["import_tracks"] = time.perf_counter() - t

    t = time.perf_counter()
    _run_operator(bpy.ops.monokinetics.import_mocap, filepath=str(args.mocap.resolve()))
    mocap_coll = _imported("motion3d")
    seconds["import_mocap"] = time.perf_counter() - t
    # both imports start at frame_start; the scene keeps the mocap's frame rate and the longer
    # of the two ranges
    scene.frame_end = max(scene.frame_end, tracks_end)

    place_side_by_side(tracks_coll, mocap_coll)
    for obj in tracks_coll.objects:
        if obj.type == 'MESH':
            obj.color = (0.85, 0.85, 0.85, 1.0)
            obj.display_type = 'TEXTURED'
    n_proxies = add_render_proxies(module, [(tracks_coll, (0.9, 0.2, 0.1, 1.0)),
                                    (mocap_coll, (0.1, 0.4, 0.9, 1.0))])
    setup_camera_and_light(scene, args.resolution)
    frame = args.frame if args.frame is not None else (scene.frame_start + scene.frame_end) // 2
    scene.frame_set(frame)
    render_path = out / "render.png"
    setup_render(scene, args.resolution, render_path)

    blend_path = out / "scene.blend"
    t = time.perf_counter()
    bpy.ops.wm.save_as_mainfile(filepath=str(blend_path), check_existing=False)
    seconds["save"] = time.perf_counter() - t
    t = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    seconds["render"] = time.perf_counter() - t
    if not render_path.is_file():
        raise JobError(f"render did not write {render_path}")
    seconds["total"] = time.perf_counter() - t0

    def coll_summary(coll, info_text):
        return dict(collection=coll.name, source=coll["mk_source"], info=info_text,
                    objects=len(coll.objects), fps=coll["mk_fps"],
                    first_frame=coll["mk_first_frame"], bounds=list(coll["mk_bounds"]))

    return dict(
        ok=True,
        blender=bpy.app.version_string,
        addon_module=module,
        tracks=coll_summary(tracks_coll, tracks_info),
        mocap=coll_summary(mocap_coll, scene.monokinetics.mocap_info),
        scene=dict(fps=scene.render.fps / scene.render.fps_base, frame_start=scene.frame_start,
                   frame_end=scene.frame_end, rendered_frame=frame, objects=len(scene.objects),
                   render_proxies=n_proxies),
        blend=str(blend_path), render=str(render_path), resolution=list(args.resolution),
        seconds={k: round(v, 3) for k, v in seconds.items()},
    )


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the job; ``argv`` are the job's own arguments (default: from ``sys.argv``)."""
    args = parse_args(job_argv() if argv is None else argv)
    try:
        summary = run(args)
    except (JobError, OSError) as exc:
        print(f"monokinetics batch: error: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # a bug: keep the traceback, still end on the one-line error
        import traceback

        traceback.print_exc()
        print(f"monokinetics batch: error: internal error: {type(exc).__name__}: {exc}",
              file=sys.stderr)
        return 1
    path = args.out.resolve() / "summary.json"
    path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    print(f"monokinetics batch: wrote {path.parent}/{{scene.blend,render.png,summary.json}} "
          f"in {summary['seconds']['total']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
