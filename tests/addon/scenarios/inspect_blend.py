"""Runs INSIDE background Blender: open the .blend a batch job saved and report what is in it.

``python inspect_blend.py -- CONFIG.json`` with ``config = {"blend": ..., "frames": [...],
"png": ..., "result": ...}``; writes JSON (no checks here: ``tests/addon/test_batch.py`` checks).
The PNG's pixel colours are counted with Blender's own image loader.
"""
from __future__ import annotations

import json
import sys
import traceback
from pathlib import Path

import bpy

argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
config = json.loads(Path(argv[0]).read_text())
result: dict = {}
try:
    bpy.ops.wm.open_mainfile(filepath=config["blend"])
    sc = bpy.context.scene
    colls = {c.name: c.get("mk_kind") for c in bpy.data.collections}
    result.update(
        collections=colls,
        camera=sc.camera.name if sc.camera else None,
        lights=[o.name for o in sc.objects if o.type == 'LIGHT'],
        engine=sc.render.engine,
        frame_range=[sc.frame_start, sc.frame_end],
        fps=sc.render.fps / sc.render.fps_base,
        resolution=[sc.render.resolution_x, sc.render.resolution_y],
    )
    joints = {}
    for coll in bpy.data.collections:
        kind = coll.get("mk_kind")
        if not kind:
            continue
        for obj in coll.objects:
            if "mk_joint" in obj:
                joints[f"{kind}:{obj['mk_joint']}"] = obj
    track = {k: [] for k in joints}
    for f in config["frames"]:
        sc.frame_set(f)
        for k, obj in joints.items():
            track[k].append(list(obj.matrix_world.translation))
    result["world"] = track
    plane = next(o for c in bpy.data.collections if c.get("mk_kind") == "tracks2d"
                 for o in c.objects if o.type == 'MESH')
    result["plane_location"] = list(plane.location)
    if config.get("png"):
        import numpy as np

        img = bpy.data.images.load(config["png"])
        w, h = img.size
        px = np.empty(w * h * img.channels, dtype=np.float32)
        img.pixels.foreach_get(px)
        px = px.reshape(h, w, img.channels)
        r, g, b = px[..., 0], px[..., 1], px[..., 2]
        result["png"] = dict(size=[w, h],
                             red=int(((r > 0.5) & (g < 0.45) & (b < 0.4)).sum()),
                             blue=int(((b > 0.5) & (r < 0.35)).sum()))
except Exception:
    result["crash"] = traceback.format_exc()
Path(config["result"]).write_text(json.dumps(result))
sys.exit(1 if "crash" in result else 0)
