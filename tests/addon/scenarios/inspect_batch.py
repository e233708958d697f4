"""Runs INSIDE background Blender: open the .blend a batch job saved and report what is in it.

``python inspect_batch.py -- CONFIG.json`` with ``config = {"blend", "frames": [...],
"still_frame", "png", "result"}``; writes JSON (no checks here: ``tests/addon/test_batch.py``
checks).

Reported:

* the scene: collections (name -> ``mk_kind``), camera (name, ``mk_role``), lights, engine,
  frame range, fps, resolution;
* ``body``: the render body's vertices at ``frames`` with its skin and subdivision modifiers
  switched off (so the evaluated mesh is the armature-deformed joints, canonical order), and
  the armature's bone heads (world) at the same frames;
* ``bbox_px``: the armature's bounding box in pixels (x right, y up from the bottom row, as
  Blender stores images) at ``still_frame``, from its bone heads and tails projected through the
  scene camera;
* ``png``: pixel statistics of the rendered still read with Blender's image loader: the
  background colour (median of the top 4 % of rows), and inside / outside the box the fraction of
  pixels that differ from it by more than 0.06 and the number of pixels of the body's
  light-blue colour (``b - r > 0.08``, ``b > 0.25``; outside = beyond the box padded by 15 % +
  3 px, which the tubes' radius and the head sphere reach), of the torque spheres' red and of
  the GRF arrows' orange.
"""
from __future__ import annotations

import json
import sys
import traceback
from pathlib import Path

import bpy
import numpy as np

argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
config = json.loads(Path(argv[0]).read_text())
result: dict = {}
try:
    from bpy_extras.object_utils import world_to_camera_view

    bpy.ops.wm.open_mainfile(filepath=config["blend"])
    sc = bpy.context.scene
    result.update(
        collections={c.name: c.get("mk_kind") for c in bpy.data.collections},
        camera=sc.camera.name if sc.camera else None,
        camera_role=sc.camera.get("mk_role") if sc.camera else None,
        lights=[o.name for o in sc.objects if o.type == 'LIGHT'],
        engine=sc.render.engine,
        frame_range=[sc.frame_start, sc.frame_end],
        fps=sc.render.fps / sc.render.fps_base,
        resolution=[sc.render.resolution_x, sc.render.resolution_y],
        roles=sorted({str(o.get("mk_role")) for o in sc.objects if o.get("mk_role")}),
    )
    arm = next(o for o in sc.objects if o.get("mk_role") == "armature")
    body = next(o for o in sc.objects if o.get("mk_role") == "render_body")
    for m in body.modifiers:
        if m.type in ('SKIN', 'SUBSURF'):
            m.show_viewport = False
    verts, heads = [], {}
    for f in config["frames"]:
        sc.frame_set(f)
        dg = bpy.context.evaluated_depsgraph_get()
        ev = body.evaluated_get(dg)
        mesh = ev.to_mesh()
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float64)
        mesh.vertices.foreach_get("co", co)
        mw = np.array(ev.matrix_world)
        co = co.reshape(-1, 3) @ mw[:3, :3].T + mw[:3, 3]
        ev.to_mesh_clear()
        verts.append(co.tolist())
        for pb in arm.pose.bones:
            heads.setdefault(pb.name, []).append(list(arm.matrix_world @ pb.head))
    result["body"] = dict(vertices=verts, bone_heads=heads)

    sc.frame_set(config["still_frame"])
    w, h = sc.render.resolution_x, sc.render.resolution_y
    pts = []
    for pb in arm.pose.bones:
        for p in (pb.head, pb.tail):
            v = world_to_camera_view(sc, sc.camera, arm.matrix_world @ p)
            pts.append((v.x * w, v.y * h, v.z))
    pts = np.array(pts)
    result["bbox_px"] = [float(pts[:, 0].min()), float(pts[:, 1].min()),
                         float(pts[:, 0].max()), float(pts[:, 1].max())]
    result["bbox_depth_min"] = float(pts[:, 2].min())

    img = bpy.data.images.load(config["png"])
    iw, ih = img.size
    px = np.empty(iw * ih * img.channels, dtype=np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(ih, iw, img.channels)[..., :3]    # row 0 = bottom
    top = px[int(0.96 * ih):].reshape(-1, 3)
    bg = np.median(top, axis=0)
    x0, y0, x1, y1 = result["bbox_px"]
    xs, ys = np.meshgrid(np.arange(iw) + 0.5, np.arange(ih) + 0.5)
    inside = (xs >= x0) & (xs <= x1) & (ys >= y0) & (ys <= y1)
    differs = np.abs(px - bg).max(axis=2) > 0.06
    r, g, b = px[..., 0], px[..., 1], px[..., 2]
    bodyc = (b - r > 0.08) & (b > 0.25)
    # the box of the bones misses the tubes' radius and the head sphere: pad it for counting
    pad_x, pad_y = 0.15 * (x1 - x0) + 3, 0.15 * (y1 - y0) + 3
    padded = (xs >= x0 - pad_x) & (xs <= x1 + pad_x) & (ys >= y0 - pad_y) & (ys <= y1 + pad_y)
    red = (r > 0.35) & (g < 0.2) & (b < 0.2) & (r > 2 * g)
    orange = (r > 0.5) & (g > 0.2) & (g < 0.75 * r) & (b < 0.35 * r)
    result["png"] = dict(
        size=[iw, ih], background=bg.tolist(), inside_pixels=int(inside.sum()),
        inside_differs=float(differs[inside].mean()) if inside.any() else 0.0,
        outside_top_differs=float(differs[int(0.9 * ih):][~inside[int(0.9 * ih):]].mean()),
        body_inside=int((bodyc & inside).sum()), body_outside=int((bodyc & ~padded).sum()),
        red=int(red.sum()), orange=int(orange.sum()),
        std_inside=float(px[inside].std()) if inside.any() else 0.0,
        std_outside_top=float(top.std()))
except Exception:
    result["crash"] = traceback.format_exc()
Path(config["result"]).write_text(json.dumps(result))
sys.exit(1 if "crash" in result else 0)
