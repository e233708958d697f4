"""Headless MonoKinetics job: 2D tracks -> pipeline -> baked scene -> renders, exports, summary.

Run it with a Blender executable or with the bpy wheel's Python::

    blender -b --python addon/batch.py -- --tracks T.csv --model walking --height 1.75 \\
        --mass 70 --out DIR [options]
    .venv/bin/python addon/batch.py --tracks T.csv --model walking --height 1.75 --mass 70 \\
        --out DIR [options]

Arguments after ``--`` are the job's when ``--`` is present (Blender's convention); otherwise,
under the bpy wheel, everything after the script name.  The add-on is used as installed when an
enabled extension provides it (``bl_ext.<repo>.monokinetics``), otherwise it is registered from
the source tree this file belongs to; the pipeline and the bake are that package's.

What the job does, in order (nothing is written before the pipeline has succeeded):

1. reads the tracks (``core.io.read_tracks``; ``--fps`` for formats without a frame rate),
   keeps ``--frames A:B``;
2. runs the inference (``core.pipeline.run``: NRSfM, k-NN in the joint space, simulation,
   camera path, E_lv) with ``--model``, ``--height``, ``--mass``;
3. bakes the result into an empty scene (``addon.bake.bake_result``: 13-bone armature, ground,
   GRF arrows, torque spheres, recovered camera + path, NRSfM skeleton, Graph Editor curves);
4. adds what only a render needs, in the collection ``MonoKinetics render``: a skin-modifier
   body (``<name>.body``: tubes along the bones, deformed by the armature; armatures themselves
   never render), a sun and a fill light, a world colour, and for ``--view side`` a camera
   looking along the subject's mean hip axis that frames the whole motion (``--view
   recovered``, the default, renders through the recovered camera);
5. saves ``DIR/scene.blend``, renders (``--render``: ``png`` a still of ``--frame``, default the
   middle frame, ``DIR/render.png``; ``frames`` every frame, ``DIR/frames/frame_####.png``;
   ``mp4`` ``DIR/render.mp4`` through Blender's FFMPEG output (H.264); ``gif``
   ``DIR/render.gif`` from the frame sequence, with Pillow; ``none``; several separated by
   commas);
6. writes the exports (``core.export.export_all``: ``DIR/result.csv``,
   ``result_coordinates.mot``, ``result_forces.sto``, ``result_grf.mot`` + ``.xml``,
   ``result.npz``, ``result_summary.json``) and ``DIR/summary.json`` (inputs, timings per
   stage, peaks, E_lv, k-NN distance, camera, warnings, files).

Exit status: 0 on success; 2 for bad arguments (argparse's usage message); 1 for any other
failure, with one line ``monokinetics batch: error: ...`` on stderr naming the file / frame at
fault.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import bpy

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
SOURCE_PACKAGE = "monokinetics"
RENDER_KINDS = ("png", "frames", "mp4", "gif", "none")
ENGINES = {"workbench": "BLENDER_WORKBENCH", "cycles": "CYCLES"}
BODY_COLOR = (0.62, 0.78, 0.95, 1.0)
BODY_RADIUS = 0.022            # m, skin radius of the rendered body (thin: torque spheres
                               # of a few N m must show)
HEAD_RADIUS = 0.1              # m, the head sphere
BACKGROUND = (0.045, 0.05, 0.06)
RENDER_COLLECTION = "MonoKinetics render"
DEFAULT_MAX_SIDE = 960         # px: default render size = the image size scaled to this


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


# ----------------------------------------------------------------------------- arguments
def _resolution(text: str) -> Tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH (e.g. 960x540), got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"resolution out of range 16..8192: {text!r}")
    return w, h


def _frames(text: str) -> Tuple[Optional[int], Optional[int]]:
    """``A:B`` (track frames A to B-1, 0-based as in the track file), ``A:`` or ``:B``."""
    parts = text.split(":")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected A:B (e.g. 10:40), got {text!r}")
    try:
        a, b = (int(p) if p.strip() else None for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected integers A:B, got {text!r}") from None
    if (a is not None and a < 0) or (b is not None and b < 0):
        raise argparse.ArgumentTypeError(f"frames must be >= 0, got {text!r}")
    if a is not None and b is not None and b <= a:
        raise argparse.ArgumentTypeError(f"empty frame range {text!r} (B must be > A)")
    return a, b


def _bounded(lo: float, hi: float, unit: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not (math.isfinite(v) and lo <= v <= hi):
            raise argparse.ArgumentTypeError(f"must be {lo:g}..{hi:g} {unit}, got {text}")
        return v
    return parse


def _render_kinds(text: str) -> Tuple[str, ...]:
    kinds = tuple(k.strip().lower() for k in text.split(",") if k.strip())
    bad = [k for k in kinds if k not in RENDER_KINDS]
    if bad or not kinds:
        raise argparse.ArgumentTypeError(
            f"unknown render output {', '.join(bad) or repr(text)}; choose from "
            f"{', '.join(RENDER_KINDS)} (several separated by commas)")
    if "none" in kinds and len(kinds) > 1:
        raise argparse.ArgumentTypeError("'none' cannot be combined with other outputs")
    return () if kinds == ("none",) else kinds


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="addon/batch.py",
        description="MonoKinetics headless job: 2D tracks -> 3D motion, torques, GRF, camera "
                    "path -> Blender scene, renders, exports, summary.json.")
    ap.add_argument("--tracks", type=Path, required=True,
                    help="2D track file (MonoKinetics CSV, DeepLabCut CSV, COCO JSON, .npz) or "
                         "OpenPose JSON folder")
    ap.add_argument("--model", required=True,
                    help="joint model: 'walking', 'lifting' (bundled) or a model folder")
    ap.add_argument("--height", type=_bounded(0.5, 2.6, "m"), required=True,
                    help="subject's body height, m")
    ap.add_argument("--mass", type=_bounded(10.0, 400.0, "kg"), required=True,
                    help="subject's body mass, kg")
    ap.add_argument("--out", type=Path, required=True, help="output folder (created)")
    ap.add_argument("--render", type=_render_kinds, default=("png",),
                    help="png (still), frames (PNG sequence), mp4, gif, none; comma-separated "
                         "(default png)")
    ap.add_argument("--frames", type=_frames, default=(None, None), metavar="A:B",
                    help="use track frames A..B-1 only (0-based, as in the track file)")
    ap.add_argument("--frame", type=int, default=None,
                    help="scene frame of the png still (default: the middle one; the scene "
                         "starts at frame 1)")
    ap.add_argument("--resolution", type=_resolution, default=None, metavar="WxH",
                    help=f"render size (default: the tracks' image size scaled to "
                         f"{DEFAULT_MAX_SIDE} px on its long side; 960x540 without one)")
    ap.add_argument("--engine", choices=sorted(ENGINES), default="workbench",
                    help="render engine (default workbench)")
    ap.add_argument("--samples", type=int, default=32, help="Cycles samples (default 32)")
    ap.add_argument("--view", choices=("recovered", "side", "overview"), default="recovered",
                    help="render through the recovered camera (default), a fixed side view, or "
                         "an overview that also shows the recovered camera and its path")
    ap.add_argument("--labels", action="store_true",
                    help="label the body, torque spheres, GRF arrows and camera in the render, "
                         "and overlay the panel's results box")
    ap.add_argument("--fps", type=_bounded(1.0, 1000.0, "Hz"), default=None,
                    help="frame rate for formats without one (OpenPose, COCO, DeepLabCut); "
                         "overrides the file's otherwise")
    ap.add_argument("--refine", type=int, metavar="N",
                    help="rounds of rest-angle refinement per phase against the clip's NRSfM "
                         "(theta-choice phase; 0: off; default: "
                         "core.pipeline.REFINE)")
    ap.add_argument("--refine-mode", choices=("auto", "offset", "gauss-newton", "both"),
                    help="the refinement tried next to the unrefined run: offset (mean "
                         "joint-angle offset; fastest), gauss-newton (Jacobian of the joints "
                         "over the rest angles), both (the run closest in 2D is kept) or auto "
                         "(default: both, offset only for noisy tracks)")
    ap.add_argument("--integrator", choices=("rosw", "dp5"),
                    help="integrator of the simulation: rosw (default: Rosenbrock-W, damping "
                         "implicit, about 2x faster) or dp5 (Dormand-Prince 5, the paper's)")
    ap.add_argument("--lookahead", type=float, metavar="FRACTION",
                    help="how far each phase's candidates are simulated on into the next phase "
                         "and judged there too, 0 to 1 (default 1: the whole next phase; 0: "
                         "the paper-like greedy choice, about a third faster, less accurate)")
    ap.add_argument("--knn-rows", default="auto", metavar="auto|all|N",
                    help="rows of D (slowest DCT components) in the k-NN: auto (default: all, or "
                         "the first only when the tracks are noisy), all, or a number")
    ap.add_argument("--theta-choice", choices=("phase", "best", "first"), default="phase",
                    help="phase (default): per motion phase, the k-NN regression's or a neighbour's springs, "
                         "whichever keeps the motion closest to the clip's NRSfM; best: one whole "
                         "Theta chosen that way; first: the paper's regression only")
    ap.add_argument("--show-nrsfm", action="store_true",
                    help="also render the grey NRSfM skeleton (always in the .blend)")
    ap.add_argument("--stem", default="result", help="file stem of the exports (default result)")
    return ap


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    ap = build_parser()
    args = ap.parse_args(list(argv))
    if args.samples < 1:
        ap.error("--samples must be >= 1")
    if args.frame is not None and args.frame < 1:
        ap.error("--frame must be >= 1 (scene frames start at 1)")
    return args


# ----------------------------------------------------------------------------- add-on
def ensure_addon() -> str:
    """Make the add-on importable and registered; returns its package name."""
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


def _mod(package: str, name: str):
    return importlib.import_module(f"{package}.{name}")


# ----------------------------------------------------------------------------- stages
def read_input(pkg: str, args: argparse.Namespace):
    io = _mod(pkg, "core.io")
    path = args.tracks.expanduser().resolve()
    fmt = io.detect_track_format(path)
    if fmt == "npz":
        tracks = io.read_tracks(path)
        if args.fps is not None:
            tracks = replace(tracks, fps=float(args.fps))
    else:
        tracks = io.read_tracks(path, **({"fps": args.fps} if args.fps is not None else {}))
    total = tracks.n_frames
    a, b = args.frames
    a = 0 if a is None else a
    b = total if b is None else b
    if a >= total or b > total:
        raise JobError(f"{path}: --frames {args.frames[0] or ''}:{args.frames[1] or ''} is "
                       f"outside the file's {total} frames (0..{total - 1})")
    if (a, b) != (0, total):
        tracks = tracks.frames(a, b)
    return tracks, fmt, (a, b), total


def _skin_body(pkg: str, result, armature, coll):
    """A renderable body: one vertex per joint (at frame 0), edges along the bones, skinned,
    each vertex bound rigidly to the bone of the segment it belongs to (the armature moves it
    onto its joint in every frame: the result's segments are rigid)."""
    sk = _mod(pkg, "core.skeleton")
    joints = list(result.joints)
    rest = result.positions[0]
    owner: Dict[str, str] = {}
    for seg in sk.SEGMENTS:                       # proximal joint: its own segment's bone
        owner.setdefault(seg.proximal, seg.name)
    for seg in sk.SEGMENTS:                       # distal-only joints (ends, heels, thorax)
        for d in seg.distal:
            owner.setdefault(d, seg.name)
    mesh = bpy.data.meshes.new(f"{armature.name.rsplit('.', 1)[0]}.body")
    mesh.from_pydata(rest.tolist(), sk.bone_index_pairs(joints), [])
    mat = bpy.data.materials.new("MonoKinetics body")
    mat.diffuse_color = BODY_COLOR
    if mat.node_tree is None:
        mat.use_nodes = True
    bsdf = next((n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled"),
                None)
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = BODY_COLOR
        bsdf.inputs["Roughness"].default_value = 0.45
    mesh.materials.append(mat)
    obj = bpy.data.objects.new(mesh.name, mesh)
    coll.objects.link(obj)
    groups = {}
    for j, joint in enumerate(joints):
        bone = owner[joint]
        if bone not in groups:
            groups[bone] = obj.vertex_groups.new(name=bone)
        groups[bone].add([j], 1.0, 'REPLACE')
    mod = obj.modifiers.new("armature", 'ARMATURE')
    mod.object = armature
    mod.use_vertex_groups = True
    mod.use_bone_envelopes = False
    skin = obj.modifiers.new("skin", 'SKIN')
    skin.use_smooth_shade = True
    layer = mesh.skin_vertices[0].data
    layer.foreach_set("radius", [BODY_RADIUS] * (2 * len(joints)))
    root = layer[joints.index("pelvis")]
    root.use_root = True
    sub = obj.modifiers.new("smooth", 'SUBSURF')
    sub.levels = sub.render_levels = 1
    obj["mk_role"] = "render_body"
    _head_sphere(armature, rest[joints.index("head")], mat, coll, obj.name)
    return obj


def _head_sphere(armature, head, material, coll, name: str):
    """A sphere on the head joint, parented to the head bone (it turns with the head)."""
    import bmesh
    from mathutils import Matrix

    mesh = bpy.data.meshes.new(f"{name}.head")
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=24, v_segments=12, radius=HEAD_RADIUS)
    bm.to_mesh(mesh)
    bm.free()
    mesh.polygons.foreach_set("use_smooth", [True] * len(mesh.polygons))
    mesh.materials.append(material)
    obj = bpy.data.objects.new(mesh.name, mesh)
    coll.objects.link(obj)
    bone = armature.data.bones["head"]
    obj.parent = armature
    obj.parent_type = 'BONE'
    obj.parent_bone = "head"
    # a bone parent places its child at the bone's tail: undo that at the rest pose (= the
    # result's frame 0), so the sphere sits on the head joint there and follows the bone
    obj.matrix_parent_inverse = (armature.matrix_world @ bone.matrix_local
                                 @ Matrix.Translation((0.0, bone.length, 0.0))).inverted()
    obj.location = tuple(float(v) for v in head)
    obj["mk_role"] = "render_head"
    return obj


def _side_camera(result, resolution: Tuple[int, int], coll):
    """A perspective camera looking along the subject's mean hip axis (from its right side,
    10 degrees down), far enough to see every joint of every frame."""
    import numpy as np
    from mathutils import Vector

    lat = _hip_axis(result)
    pts = np.asarray(result.positions, dtype=float).reshape(-1, 3)
    pts = np.vstack([pts[np.isfinite(pts).all(axis=1)], [[*pts[0, :2], 0.0]]])
    el = math.radians(10.0)
    forward = Vector((-lat * math.cos(el)).tolist()) + Vector((0.0, 0.0, -math.sin(el)))
    forward.normalize()
    data = bpy.data.cameras.new("MonoKinetics side camera")
    data.lens = 50.0
    data.sensor_fit = 'AUTO'
    cam = bpy.data.objects.new("MonoKinetics side camera", data)
    coll.objects.link(cam)
    centre, distance = _frame_box(pts, forward, resolution, data, margin=1.12)
    cam.location = centre - distance * forward
    cam.rotation_euler = forward.to_track_quat('-Z', 'Y').to_euler()
    data.clip_end = max(100.0, 4.0 * distance)
    cam["mk_role"] = "side_camera"
    return cam


def _frame_box(points, forward, resolution: Tuple[int, int], data, margin: float = 1.08):
    """Camera centre distance so every point is in view along ``forward`` (perspective)."""
    from mathutils import Vector

    w, h = resolution
    tan_big = math.tan(0.5 * data.angle)
    tan_x, tan_y = (tan_big, tan_big * h / w) if w >= h else (tan_big * w / h, tan_big)
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = Vector(((lo + hi) / 2).tolist())
    right = forward.cross(Vector((0.0, 0.0, 1.0))).normalized()
    up = right.cross(forward)
    distance = 0.0
    for i in range(8):  # nearest distance at which every corner of the box is in view
        corner = Vector([(hi if (i >> k) & 1 else lo)[k] for k in range(3)]) - centre
        depth = corner.dot(forward)
        distance = max(distance, abs(corner.dot(right)) / tan_x - depth,
                       abs(corner.dot(up)) / tan_y - depth)
    return centre, margin * max(distance, 1.0)


def _hip_axis(result):
    import numpy as np

    J = {j: i for i, j in enumerate(result.joints)}
    pos = np.asarray(result.positions, dtype=float)
    lat = np.nanmean(pos[:, J["r_hip"]] - pos[:, J["l_hip"]], axis=0)
    lat[2] = 0.0
    return lat / (np.linalg.norm(lat) or 1.0)


def _overview_camera(result, resolution: Tuple[int, int], coll, index: int):
    """A perspective camera 35 degrees round from the side view and 25 degrees above, seeing
    the whole motion and the recovered camera at frame ``index`` (its path may leave the
    picture)."""
    import numpy as np
    from mathutils import Vector

    lat = _hip_axis(result)
    facing = np.cross([0.0, 0.0, 1.0], lat)
    az, el = math.radians(35.0), math.radians(25.0)
    horiz = -(math.cos(az) * lat + math.sin(az) * facing)
    forward = Vector((horiz * math.cos(el)).tolist()) + Vector((0.0, 0.0, -math.sin(el)))
    forward.normalize()
    pts = [np.asarray(result.positions, dtype=float).reshape(-1, 3)]
    if result.camera is not None:
        pts.append(np.asarray(result.camera.position, dtype=float)[index:index + 1])
    pts = np.concatenate(pts)
    pts = pts[np.isfinite(pts).all(axis=1)]
    data = bpy.data.cameras.new("MonoKinetics overview camera")
    data.lens = 35.0
    data.sensor_fit = 'AUTO'
    cam = bpy.data.objects.new("MonoKinetics overview camera", data)
    coll.objects.link(cam)
    centre, distance = _frame_box(pts, forward, resolution, data, margin=1.3)
    cam.location = centre - distance * forward
    cam.rotation_euler = forward.to_track_quat('-Z', 'Y').to_euler()
    data.clip_end = max(200.0, 4.0 * distance)
    cam["mk_role"] = "overview_camera"
    return cam


def _camera_gizmo(camera, coll, size: float = 0.12):
    """A renderable pyramid on the (animated) recovered camera: apex at its centre, base along
    its view direction (-Z), so renders show where it is and where it looks."""
    s = size
    verts = [(0.0, 0.0, 0.0), (-s, -0.6 * s, -1.6 * s), (s, -0.6 * s, -1.6 * s),
             (s, 0.6 * s, -1.6 * s), (-s, 0.6 * s, -1.6 * s), (0.0, 0.95 * s, -1.6 * s)]
    faces = [(0, 1, 2), (0, 2, 3), (0, 3, 4), (0, 4, 1), (1, 4, 3, 2), (4, 5, 3)]
    mesh = bpy.data.meshes.new("MonoKinetics camera gizmo")
    mesh.from_pydata(verts, [], faces)
    mat = bpy.data.materials.new("MonoKinetics camera gizmo")
    mat.diffuse_color = (0.15, 0.45, 0.9, 1.0)
    mesh.materials.append(mat)
    obj = bpy.data.objects.new("MonoKinetics camera gizmo", mesh)
    coll.objects.link(obj)
    obj.parent = camera
    obj["mk_role"] = "camera_gizmo"
    return obj


def _text(name: str, body: str, size: float, color, coll, *, align: str = 'LEFT'):
    curve = bpy.data.curves.new(name, 'FONT')
    curve.body = body
    curve.size = size
    curve.align_x = align
    curve.space_line = 1.05
    mat = bpy.data.materials.new(name)
    mat.diffuse_color = color
    curve.materials.append(mat)
    obj = bpy.data.objects.new(name, curve)
    coll.objects.link(obj)
    obj["mk_role"] = "label"
    return obj


def _overlay_xy(cam, point):
    """Where a world point appears on the camera's plane at depth 1 (camera-local x, y), or
    None behind the camera."""
    from mathutils import Vector

    v = cam.matrix_world.inverted() @ Vector(tuple(float(c) for c in point))
    return None if v.z >= -1e-6 else (v.x / -v.z, v.y / -v.z)


def _leader(name: str, a, b, width: float, color, coll, cam):
    """A thin line on the overlay plane (camera-local, depth 1) from ``a`` to ``b``."""
    curve = bpy.data.curves.new(name, 'CURVE')
    curve.dimensions = '3D'
    curve.bevel_depth = width
    spline = curve.splines.new('POLY')
    spline.points.add(1)
    spline.points[0].co = (a[0], a[1], -1.0, 1.0)
    spline.points[1].co = (b[0], b[1], -1.0, 1.0)
    mat = bpy.data.materials.new(name)
    mat.diffuse_color = color
    curve.materials.append(mat)
    obj = bpy.data.objects.new(name, curve)
    coll.objects.link(obj)
    obj.parent = cam
    obj["mk_role"] = "label"
    return obj


def add_labels(pkg: str, result, scene, frame: int, coll, settings, *, panel: bool = True):
    """Labels drawn as an overlay of the render camera (text on its plane at depth 1, so
    nothing in the scene hides them), each with a leader line to what it names at ``frame``:
    the body, the largest torque sphere, the most loaded foot's GRF arrow, the recovered camera
    (overview only); and the panel's results box (``addon.bake_plan.summary_lines``) in
    the image's top-left corner.  Workbench shadows are switched off (text casts them)."""
    import numpy as np

    from mathutils import Vector

    plan = _mod(pkg, "addon.bake_plan")
    cam = scene.camera
    i = max(0, min(result.n_frames - 1, frame - scene.frame_start))
    J = {j: k for k, j in enumerate(result.joints)}
    pos = np.asarray(result.positions[i], dtype=float)
    tan_x = math.tan(0.5 * cam.data.angle_x)
    tan_y = tan_x * scene.render.resolution_y / scene.render.resolution_x
    size = 0.042 * tan_x
    white, orange, red, blue = ((0.95, 0.95, 0.95, 1.0), (1.0, 0.62, 0.25, 1.0),
                                (1.0, 0.42, 0.36, 1.0), (0.5, 0.75, 1.0, 1.0))
    labels = []

    def label(key: str, text: str, anchor, offset, color) -> None:
        xy = _overlay_xy(cam, anchor)
        if xy is None or abs(xy[0]) > tan_x or abs(xy[1]) > tan_y:
            return
        at = (xy[0] + offset[0] * tan_x, xy[1] + offset[1] * tan_x)
        txt = _text(f"label {key}", text, size, color, coll,
                    align='LEFT' if offset[0] >= 0 else 'RIGHT')
        txt.parent = cam
        txt.data.align_y = 'CENTER'
        gap = (0.01 if offset[0] >= 0 else -0.01) * tan_x
        txt.location = (at[0] + gap, at[1], -1.0)
        bpy.context.view_layer.update()
        xs = [(txt.matrix_local @ Vector(c)).x for c in txt.bound_box]
        ys = [(txt.matrix_local @ Vector(c)).y for c in txt.bound_box]
        dx = max(0.0, -0.98 * tan_x - min(xs)) - max(0.0, max(xs) - 0.98 * tan_x)
        dy = max(0.0, -0.96 * tan_y - min(ys)) - max(0.0, max(ys) - 0.96 * tan_y)
        at = (at[0] + dx, at[1] + dy)           # keep the whole label in the picture
        txt.location = (at[0] + gap, at[1], -1.0)
        labels.append(txt)
        labels.append(_leader(f"label {key} line", xy, at, 0.0022 * tan_x, color, coll, cam))

    label("body", "simulated body (13 segments)", pos[J["head"]], (0.22, 0.12), white)
    tp = plan.plan_torques(result, settings)
    j = int(np.nanargmax(tp.magnitude[i]))
    label("torque", f"torque sphere, {tp.joints[j]}: {tp.magnitude[i, j]:.0f} N m\n"
          f"radius = |tau| / {settings.torque_scale:g} N m per m", tp.location[i, j],
          (-0.25, -0.12), red)
    gp = plan.plan_grf(result, settings)
    if gp.loaded[i].any():
        k = int(np.argmax(np.where(gp.loaded[i], gp.magnitude[i], -1.0)))
        tip = gp.location[i, k] + np.asarray(result.foot_forces[i, k]) / settings.grf_scale
        label("grf", f"ground reaction force, {gp.magnitude[i, k]:.0f} N\n"
              f"length = |F| / {settings.grf_scale:g} N per m",
              0.5 * (tip + gp.location[i, k]), (0.2, -0.08), orange)
    if result.camera is not None and cam.get("mk_role") == "overview_camera":
        label("camera", "recovered camera + path", result.camera.position[i], (0.14, -0.12),
              blue)
    if panel:
        s = json.loads(next(c for c in bpy.data.collections
                            if c.get("mk_kind") == "result")["mk_summary"])
        lines = ["MonoKinetics result (the panel's results box)"] + plan.summary_lines(s)
        box = _text("label panel", "\n".join(lines), 0.032 * tan_x, white, coll)
        box.parent = cam
        box.location = (-0.96 * tan_x, 0.92 * tan_y - 0.032 * tan_x, -1.0)
        labels.append(box)
    bpy.context.view_layer.update()
    for txt in [o for o in labels if o.type == 'FONT']:
        labels.append(_backdrop(txt, 0.012 * tan_x, coll, cam))
    scene.display.shading.show_shadows = False
    return labels


def _backdrop(txt, pad: float, coll, cam):
    """A dark rectangle just behind an overlay text (its bounding box plus ``pad``)."""
    bb = [txt.matrix_local @ __import__("mathutils").Vector(c) for c in txt.bound_box]
    x0, x1 = min(v.x for v in bb) - pad, max(v.x for v in bb) + pad
    y0, y1 = min(v.y for v in bb) - pad, max(v.y for v in bb) + pad
    z = -1.002
    mesh = bpy.data.meshes.new(f"{txt.name} backdrop")
    mesh.from_pydata([(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)], [], [(0, 1, 2, 3)])
    mat = bpy.data.materials.new(f"{txt.name} backdrop")
    mat.diffuse_color = (0.02, 0.022, 0.026, 1.0)
    mesh.materials.append(mat)
    obj = bpy.data.objects.new(mesh.name, mesh)
    coll.objects.link(obj)
    obj.parent = cam
    obj["mk_role"] = "label"
    return obj


def _lights(scene, coll) -> List:
    sun_data = bpy.data.lights.new("MonoKinetics sun", type='SUN')
    sun_data.energy = 3.5
    sun_data.angle = math.radians(3.0)
    sun = bpy.data.objects.new("MonoKinetics sun", sun_data)
    sun.rotation_euler = (math.radians(40.0), math.radians(10.0), math.radians(35.0))
    coll.objects.link(sun)
    fill_data = bpy.data.lights.new("MonoKinetics fill", type='SUN')
    fill_data.energy = 1.0
    fill = bpy.data.objects.new("MonoKinetics fill", fill_data)
    fill.rotation_euler = (math.radians(65.0), 0.0, math.radians(-150.0))
    coll.objects.link(fill)
    if scene.world is None:
        scene.world = bpy.data.worlds.new("MonoKinetics world")
    scene.world.color = BACKGROUND
    if scene.world.node_tree is None:
        scene.world.use_nodes = True
    bg = next((n for n in scene.world.node_tree.nodes if n.bl_idname == "ShaderNodeBackground"),
              None)
    if bg is not None:
        bg.inputs["Color"].default_value = (*BACKGROUND, 1.0)
        bg.inputs["Strength"].default_value = 1.0
    return [sun, fill]


def setup_render(scene, args: argparse.Namespace, resolution: Tuple[int, int]) -> None:
    r = scene.render
    r.engine = ENGINES[args.engine]
    r.resolution_x, r.resolution_y = resolution
    r.resolution_percentage = 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.film_transparent = False
    shading = scene.display.shading
    shading.light = 'STUDIO'
    shading.color_type = 'MATERIAL'
    shading.show_shadows = True
    shading.show_cavity = False
    scene.display.render_aa = '8'
    if args.engine == "cycles":
        scene.cycles.samples = int(args.samples)
        scene.cycles.device = 'CPU'
        try:
            scene.cycles.use_denoising = True
        except (AttributeError, TypeError):
            pass
    # the view transform "Standard" keeps the materials' colours as picked
    scene.view_settings.view_transform = 'Standard'


def _set_image_output(scene, path: Path) -> None:
    im = scene.render.image_settings
    if hasattr(im, "media_type"):  # Blender 5.0+
        im.media_type = 'IMAGE'
    im.file_format = 'PNG'
    im.color_mode = 'RGB'
    scene.render.use_file_extension = True
    scene.render.filepath = str(path)


def _set_movie_output(scene, path: Path) -> None:
    im = scene.render.image_settings
    try:
        if hasattr(im, "media_type"):  # Blender 5.0+: movies are a media type
            im.media_type = 'VIDEO'
        im.file_format = 'FFMPEG'
    except (TypeError, ValueError) as exc:
        raise JobError(f"mp4 needs Blender's FFMPEG output, which this Blender / bpy build "
                       f"does not offer ({exc}); use --render frames or png") from None
    ff = scene.render.ffmpeg
    ff.format = 'MPEG4'
    ff.codec = 'H264'
    ff.constant_rate_factor = 'MEDIUM'
    ff.ffmpeg_preset = 'GOOD'
    ff.gopsize = 12
    ff.audio_codec = 'NONE'
    scene.render.use_file_extension = False
    scene.render.filepath = str(path)


def render_outputs(scene, kinds: Sequence[str], out: Path, frame: int) -> Dict[str, object]:
    """Render what ``kinds`` asks for; returns {"png": path, "frames": [..], ...} and timings."""
    files: Dict[str, object] = {}
    seconds: Dict[str, float] = {}
    if "png" in kinds:
        t = time.perf_counter()
        path = out / "render.png"
        _set_image_output(scene, path)
        scene.frame_set(frame)
        bpy.ops.render.render(write_still=True)
        if not path.is_file():
            raise JobError(f"render did not write {path}")
        files["png"] = str(path)
        seconds["render_png"] = time.perf_counter() - t
    if "frames" in kinds or "gif" in kinds:
        t = time.perf_counter()
        folder = out / "frames"
        folder.mkdir(exist_ok=True)
        for old in folder.glob("frame_*.png"):
            old.unlink()
        _set_image_output(scene, folder / "frame_####")
        bpy.ops.render.render(animation=True)
        made = sorted(folder.glob("frame_*.png"))
        if len(made) != scene.frame_end - scene.frame_start + 1:
            raise JobError(f"the animation render wrote {len(made)} frames into {folder}, "
                           f"expected {scene.frame_end - scene.frame_start + 1}")
        files["frames"] = str(folder)
        files["n_frames_rendered"] = len(made)
        seconds["render_frames"] = time.perf_counter() - t
        if "gif" in kinds:
            t = time.perf_counter()
            files["gif"] = str(write_gif(made, out / "render.gif", scene))
            seconds["gif"] = time.perf_counter() - t
    if "mp4" in kinds:
        t = time.perf_counter()
        path = out / "render.mp4"
        if path.exists():
            path.unlink()
        _set_movie_output(scene, path)
        bpy.ops.render.render(animation=True)
        if not path.is_file() or path.stat().st_size == 0:
            raise JobError(f"the FFMPEG render did not write {path}")
        files["mp4"] = str(path)
        seconds["render_mp4"] = time.perf_counter() - t
        _set_image_output(scene, out / "render.png")  # leave the .blend's output a still
    return dict(files=files, seconds=seconds)


def write_gif(frames: Sequence[Path], path: Path, scene, max_side: int = 480) -> Path:
    """An animated GIF of the rendered frames (Pillow; palette per frame, looped)."""
    try:
        from PIL import Image
    except ImportError:
        raise JobError("gif needs Pillow (pip install pillow), which this Python lacks; use "
                       "--render mp4 or frames") from None
    fps = scene.render.fps / scene.render.fps_base
    step = max(1, int(round(fps / 20.0)))   # at most ~20 fps: GIF delays are in 1/100 s
    imgs = []
    for f in frames[::step]:
        with Image.open(f) as im:
            im = im.convert("RGB")
            scale = min(1.0, max_side / max(im.size))
            if scale < 1.0:
                im = im.resize((round(im.size[0] * scale), round(im.size[1] * scale)),
                               Image.LANCZOS)
            imgs.append(im.quantize(colors=96, method=Image.Quantize.MEDIANCUT))
    if not imgs:
        raise JobError("no frames to make a GIF from")
    imgs[0].save(path, save_all=True, append_images=imgs[1:], loop=0, optimize=True,
                 duration=int(round(1000.0 * step / fps)), disposal=1)
    return path


def _save(path: Path, as_new: bool = False) -> None:
    """Save the .blend without a ``.blend1`` backup (the preference is restored after)."""
    fp = bpy.context.preferences.filepaths
    versions = fp.save_version
    fp.save_version = 0
    try:
        if as_new:
            bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
        else:
            bpy.ops.wm.save_mainfile(filepath=str(path))
    finally:
        fp.save_version = versions


def default_resolution(image_size: Tuple[int, int]) -> Tuple[int, int]:
    w, h = image_size
    if not (w and h):
        return 960, 540
    s = DEFAULT_MAX_SIDE / max(w, h)
    return max(16, int(round(w * s / 2) * 2)), max(16, int(round(h * s / 2) * 2))


def _round(d):
    return {k: round(float(v), 3) if math.isfinite(v) else None for k, v in d.items()}


# ----------------------------------------------------------------------------- the job
def run(args: argparse.Namespace) -> dict:
    t_all = time.perf_counter()
    seconds: Dict[str, float] = {}
    bpy.ops.wm.read_homefile(use_empty=True)
    pkg = ensure_addon()
    pipeline = _mod(pkg, "core.pipeline")
    bake = _mod(pkg, "addon.bake")
    analysis = _mod(pkg, "core.analysis")
    export = _mod(pkg, "core.export")

    t = time.perf_counter()
    tracks, fmt, (f0, f1), total = read_input(pkg, args)
    seconds["read_tracks"] = time.perf_counter() - t
    print(f"monokinetics batch: {tracks.n_frames} frames ({f0}..{f1 - 1} of {total}), "
          f"{tracks.n_joints} joints, {tracks.fps:g} fps, {fmt}", flush=True)

    last = [-1.0]

    def progress(frac: float, msg: str) -> None:
        if frac - last[0] >= 0.1 or frac >= 1.0:
            print(f"  [{100 * frac:5.1f} %] {msg}", flush=True)
            last[0] = frac

    timings: Dict[str, float] = {}
    info: Dict[str, object] = {}
    t = time.perf_counter()
    model = args.model
    jm = pipeline.load_model(model)
    extra = {} if args.refine is None else {"refine": args.refine}
    if args.refine_mode is not None:
        extra["refine_modes"] = pipeline.REFINE_MODE_CHOICES[args.refine_mode]
    if args.integrator is not None:
        extra["integrator"] = args.integrator
    if args.lookahead is not None:
        extra["lookahead"] = args.lookahead
    extra["knn_rows"] = pipeline.parse_knn_rows(args.knn_rows)
    result = pipeline.run(tracks, jm, body_height=args.height, body_mass=args.mass,
                          theta_choice=args.theta_choice, progress=progress, timings=timings,
                          info=info, **extra)
    seconds["pipeline"] = time.perf_counter() - t
    for stage in pipeline.STAGES:
        seconds[f"pipeline.{stage}"] = timings.get(stage, float("nan"))

    frame = (1 + result.n_frames) // 2 if args.frame is None else args.frame
    if not (1 <= frame <= result.n_frames):
        raise JobError(f"--frame {frame} is outside the scene's frames 1..{result.n_frames}")
    out = args.out.expanduser().resolve()
    out.mkdir(parents=True, exist_ok=True)

    t = time.perf_counter()
    scene = bpy.context.scene
    name = args.tracks.stem if args.tracks.suffix else args.tracks.name
    settings = _mod(pkg, "addon.bake_plan").BakeSettings()
    coll = bake.bake_result(bpy.context, result, name=name, settings=settings)
    seconds["bake"] = time.perf_counter() - t

    t = time.perf_counter()
    objs = {o.get("mk_role"): o for o in coll.objects if o.get("mk_role")}
    armature = objs["armature"]
    render_coll = bpy.data.collections.new(RENDER_COLLECTION)
    scene.collection.children.link(render_coll)
    body = _skin_body(pkg, result, armature, render_coll)
    lights = _lights(scene, render_coll)
    nrsfm = [o for o in coll.objects if o.get("mk_role") == "nrsfm"]
    for o in nrsfm:
        o.hide_render = not args.show_nrsfm
    image_size = tuple(int(v) for v in tracks.image_size)
    resolution = args.resolution or default_resolution(image_size)
    view = args.view
    warnings = list(result.warnings)
    if view == "recovered" and scene.camera is None:
        warnings.append("no camera path was recovered: rendered from the side view")
        view = "side"
    recovered = scene.camera
    if recovered is not None and view == "overview":
        import numpy as np

        reach = np.nanmedian(np.linalg.norm(np.asarray(result.camera.position)
                                            - np.asarray(result.positions)[:, 0], axis=1))
        _camera_gizmo(recovered, render_coll, size=float(np.clip(0.05 * reach, 0.08, 0.6)))
        for o in coll.objects:
            if o.get("mk_role") == "camera_path":
                o.hide_render = False
    if view == "side":
        scene.camera = _side_camera(result, resolution, render_coll)
    elif view == "overview":
        scene.camera = _overview_camera(result, resolution, render_coll, frame - 1)
    elif image_size[0] and image_size[1] and \
            abs(resolution[0] / resolution[1] - image_size[0] / image_size[1]) > 0.01:
        warnings.append(f"render {resolution[0]}x{resolution[1]} has another aspect ratio than "
                        f"the tracks' image {image_size[0]}x{image_size[1]}: the recovered "
                        "camera keeps its horizontal field of view")
    setup_render(scene, args, resolution)
    scene.frame_set(frame)
    labels = add_labels(pkg, result, scene, frame, render_coll, settings) if args.labels else []
    _set_image_output(scene, out / "render.png")
    seconds["scene"] = time.perf_counter() - t

    t = time.perf_counter()
    blend = out / "scene.blend"
    _save(blend, as_new=True)
    seconds["save"] = time.perf_counter() - t

    rendered = render_outputs(scene, args.render, out, frame)
    seconds.update(rendered["seconds"])
    if args.render:
        _save(blend)  # with the output settings the renders left

    t = time.perf_counter()
    exports = export.export_all(result, out, stem=args.stem)
    seconds["export"] = time.perf_counter() - t
    seconds["total"] = time.perf_counter() - t_all

    s = analysis.summary(result)
    cam = result.camera
    return dict(
        ok=True,
        blender=bpy.app.version_string,
        addon_module=pkg,
        inputs=dict(tracks=str(args.tracks.expanduser().resolve()), format=fmt,
                    frames_in_file=total, frames_used=[f0, f1], fps=float(tracks.fps),
                    image_size=list(image_size), joints=list(tracks.joints),
                    missing=list(tracks.missing),
                    occlusion_fraction=round(float(tracks.occlusion_fraction), 4)),
        model=dict(argument=str(model), category=jm.category, sequences=jm.n_sequences,
                   phases=jm.n_phases),
        subject=dict(height_m=args.height, mass_kg=args.mass),
        result=dict(
            frames=result.n_frames, fps=float(result.fps),
            reprojection_px=s.get("reprojection_px"), knn_distance=s.get("knn_distance"),
            e_lv_N2m2=s.get("e_lv_N2m2"), lifts=s.get("lifts"),
            peak_joint_torque_Nm=s.get("peak_joint_torque_Nm"),
            peak_joint_torque_Nm_per_kg=s.get("peak_joint_torque_Nm_per_kg"),
            peak_lumbar_torque_Nm=s.get("peak_lumbar_torque_Nm"),
            peak_vertical_grf_N=s.get("peak_vertical_grf_N"),
            peak_vertical_grf_bw=s.get("peak_vertical_grf_bw"),
            bone_length_std_m=s.get("bone_length_std_m"),
            foot_penetration_max_m=s.get("foot_penetration_max_m"),
            camera_model=None if cam is None else cam.model,
            camera_residual_px=s.get("camera_residual_px"),
            neighbours=info.get("neighbour_clips"),
            neighbour_distances=info.get("neighbour_distances"),
            theta_source=info.get("theta_source"), timing=info.get("timing"),
            refine_modes=info.get("refine_modes"), refine_mode=info.get("refine_mode"),
            pass_choice=info.get("pass_choice")),
        warnings=warnings,
        scene=dict(collection=coll.name, render_collection=render_coll.name,
                   body=body.name, lights=[o.name for o in lights],
                   camera=scene.camera.name, view=view, engine=scene.render.engine,
                   fps=scene.render.fps / scene.render.fps_base,
                   frame_start=scene.frame_start, frame_end=scene.frame_end,
                   still_frame=frame, objects=len(scene.objects),
                   labels=sorted(o.name for o in labels if o.type == 'FONT')),
        resolution=list(resolution),
        files=dict(blend=str(blend), **rendered["files"],
                   **{f"export_{k}": str(v) for k, v in exports.items()}),
        seconds=_round(seconds),
        pipeline_cpu_seconds=_round({k[:-4]: v for k, v in timings.items()
                                     if k.endswith("_cpu")}),
    )


def _loaded_package() -> Optional[str]:
    for addon in bpy.context.preferences.addons:
        if addon.module.rsplit(".", 1)[-1] == "monokinetics" and addon.module.startswith("bl_ext."):
            return addon.module
    return SOURCE_PACKAGE if SOURCE_PACKAGE in sys.modules else None


def _expected_errors() -> tuple:
    """What ends the job with a one-line error (no traceback): JobError, OSError and the
    add-on's MonoKineticsError family."""
    types = [JobError, OSError]
    pkg = _loaded_package()
    for name in ([f"{pkg}.core.errors"] if pkg else []) + ["core.errors"]:
        mod = sys.modules.get(name)
        if mod is not None:
            types.append(mod.MonoKineticsError)
    return tuple(types)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the job; ``argv`` are the job's own arguments (default: from ``sys.argv``)."""
    try:
        args = parse_args(job_argv() if argv is None else argv)
    except SystemExit as exc:  # argparse: usage already printed; 0 for --help, 2 for errors
        return int(exc.code or 0)
    try:
        summary = run(args)
    except Exception as exc:
        if not isinstance(exc, _expected_errors()):  # a bug: keep the traceback
            import traceback

            traceback.print_exc()
            print(f"monokinetics batch: error: internal error: {type(exc).__name__}: "
                  f"{' '.join(str(exc).split())}", file=sys.stderr)
            return 1
        msg = " ".join(str(exc).split()) or type(exc).__name__
        print(f"monokinetics batch: error: {msg}", file=sys.stderr)
        return 1
    path = Path(summary["files"]["blend"]).parent / "summary.json"
    path.write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    sec = summary["seconds"]
    made = ["scene.blend"] + [Path(str(summary["files"][k])).name + ("/" if k == "frames" else "")
                              for k in ("png", "frames", "mp4", "gif") if k in summary["files"]]
    print(f"monokinetics batch: wrote {path.parent}: {', '.join(made)}, {summary_stem(summary)}"
          f".csv/.mot/.sto/.npz, summary.json in {sec['total']:.1f} s "
          f"(pipeline {sec['pipeline']:.1f} s)")
    return 0


def summary_stem(summary: dict) -> str:
    return Path(summary["files"]["export_csv"]).stem


if __name__ == "__main__":
    sys.exit(main())
