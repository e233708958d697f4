"""Speed of the Blender side (not a test: it prints figures and writes JSON).

1. **Batch run + 300-frame Workbench render at 640x360**: ``addon/batch.py`` on a 300-frame
   monocular input (default: real CMU 02_06 mocap, frames 0-299 at 30 fps, projected by the
   moving camera of ``tools/build_projected_tracks.py``, with the bundled lifting model) with
   ``--render frames``: wall time of the whole subprocess (Blender start included) and the
   job's own time per stage.
2. **Bake of 300 frames** with GRF arrows, torque spheres and the recovered camera (+ path), the
   Result of run 1 (``result.npz``) baked by ``addon.bake.bake_result`` into an empty scene,
   ``--repeat`` times; with and without the NRSfM skeleton.  Goal <= 2 s.
3. **Enabling the add-on**: the extension zip built by ``tools/build_extension.py``, installed
   (not enabled) into an isolated ``BLENDER_USER_RESOURCES``, then
   ``bpy.ops.preferences.addon_enable`` timed in a fresh Blender; also which heavy modules
   (scipy, sklearn, cvxpy, matplotlib, the pipeline) the enable imported.  Goal <= 0.2 s.

Usage::

    .venv/bin/python benchmarks/bench_addon.py [--frames 300] [--resolution 640x360] \\
        [--clip sample_data/mocap/lifting/02_06.npz --model lifting] [--out out/bench_addon]

Times are wall clock on whatever else the machine runs; each figure says how it was measured.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("scipy", "sklearn", "cvxpy", "matplotlib", "ezc3d")
MODULE = "bl_ext.user_default.monokinetics"


# ----------------------------------------------------------------------------- inside Blender
def _inside_bake(cfg: dict) -> dict:
    import bpy

    sys.path.insert(0, str(ROOT / "addon"))
    import batch  # the source tree's add-on, registered as "monokinetics"

    bpy.ops.wm.read_homefile(use_empty=True)
    pkg = batch.ensure_addon()
    bake = batch._mod(pkg, "addon.bake")
    plan = batch._mod(pkg, "addon.bake_plan")
    result = plan.load_result(cfg["result_npz"])
    out = {"frames": result.n_frames}
    for label, nrsfm in (("with_nrsfm", True), ("without_nrsfm", False)):
        times = []
        for _ in range(int(cfg["repeat"])):
            bpy.ops.wm.read_homefile(use_empty=True)
            t = time.perf_counter()
            coll = bake.bake_result(bpy.context, result,
                                    settings=plan.BakeSettings(nrsfm=nrsfm, camera=True))
            times.append(time.perf_counter() - t)
        out[label] = dict(seconds=times, objects=len(coll.objects),
                          roles=sorted({str(o.get("mk_role")) for o in coll.objects}))
    return out


def _inside_enable(cfg: dict) -> dict:
    import bpy

    t = time.perf_counter()
    bpy.ops.preferences.addon_enable(module=MODULE)
    first = time.perf_counter() - t
    enabled = MODULE in bpy.context.preferences.addons
    heavy = sorted(m for m in HEAVY if m in sys.modules)
    pipeline = f"{MODULE}.core.pipeline" in sys.modules
    again = []
    for _ in range(int(cfg["repeat"])):
        bpy.ops.preferences.addon_disable(module=MODULE)
        t = time.perf_counter()
        bpy.ops.preferences.addon_enable(module=MODULE)
        again.append(time.perf_counter() - t)
    return dict(first_enable_s=first, re_enable_s=again, enabled=enabled,
                heavy_modules_imported=heavy, pipeline_imported=pipeline)


def _inside_install(cfg: dict) -> dict:
    import bpy

    bpy.ops.extensions.package_install_files(filepath=cfg["zip"], repo="user_default",
                                             enable_on_install=False)
    return dict(installed=True)


def inside(kind: str, cfg_path: Path) -> int:
    cfg = json.loads(cfg_path.read_text())
    fn = {"bake": _inside_bake, "enable": _inside_enable, "install": _inside_install}[kind]
    rep = fn(cfg)
    Path(cfg["result"]).write_text(json.dumps(rep))
    return 0


# ----------------------------------------------------------------------------- outside
def _blender(kind: str, cfg: dict, work: Path, env_extra: dict) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    cfg = dict(cfg, result=str(work / f"{kind}.json"))
    path = work / f"{kind}_config.json"
    path.write_text(json.dumps(cfg))
    env = dict(os.environ, **env_extra)
    env.pop("PYTHONPATH", None)
    proc = subprocess.run([sys.executable, __file__, "--inside", kind, str(path)],
                          capture_output=True, text=True, env=env, timeout=3600)
    if proc.returncode != 0 or not Path(cfg["result"]).is_file():
        raise SystemExit(f"{kind} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return json.loads(Path(cfg["result"]).read_text())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--inside", nargs=2, metavar=("KIND", "CONFIG"), help=argparse.SUPPRESS)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--resolution", default="640x360")
    ap.add_argument("--clip", type=Path, default=ROOT / "sample_data/mocap/lifting/02_06.npz")
    ap.add_argument("--model", default="lifting")
    ap.add_argument("--height", default="1.75")
    ap.add_argument("--mass", default="75")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_addon")
    ap.add_argument("--skip-render", action="store_true",
                    help="batch run with --render none (the bake and enable figures only)")
    args = ap.parse_args(argv)
    if args.inside:
        return inside(args.inside[0], Path(args.inside[1]))

    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "tools"))
    from build_projected_tracks import build

    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    report: dict = {"resolution": args.resolution, "clip": str(args.clip), "model": args.model}

    # 1. batch run + render -------------------------------------------------------------------
    category = "walking" if "walking" in str(args.clip) else "lifting"
    info = build(args.clip, category, out / "input", "bench_input")
    n = min(args.frames, info["frames"])
    tracks = out / "input" / "bench_input.csv"
    job = out / "batch"
    cmd = [sys.executable, str(ROOT / "addon" / "batch.py"), "--tracks", str(tracks),
           "--model", args.model, "--height", args.height, "--mass", args.mass,
           "--frames", f"0:{n}", "--out", str(job), "--resolution", args.resolution,
           "--engine", "workbench", "--render", "none" if args.skip_render else "frames"]
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(out / "blender_user_batch"))
    env.pop("PYTHONPATH", None)
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=7200)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"batch failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    summary = json.loads((job / "summary.json").read_text())
    sec = summary["seconds"]
    report["batch"] = dict(frames=n, wall_s=wall, seconds=sec,
                           warnings=summary["warnings"])
    what = "no render" if args.skip_render else \
        f"{n}-frame Workbench render at {args.resolution}"
    print(f"1. batch run on {n} frames ({args.clip.name}, model {args.model}) + {what}: "
          f"{wall:.1f} s wall (subprocess, Blender start included)")
    print(f"   pipeline {sec['pipeline']:.2f} s (nrsfm {sec['pipeline.nrsfm']:.2f}, simulation "
          f"{sec['pipeline.simulation']:.2f}, camera {sec['pipeline.camera']:.2f}), bake "
          f"{sec['bake']:.2f} s, save {sec['save']:.2f} s, export {sec['export']:.2f} s"
          + ("" if args.skip_render else
             f", render {sec['render_frames']:.1f} s = "
             f"{sec['render_frames'] / n * 1000:.0f} ms/frame"))

    # 2. bake ---------------------------------------------------------------------------------
    bake = _blender("bake", dict(result_npz=str(job / "result.npz"), repeat=args.repeat),
                    out / "bake", dict(BLENDER_USER_RESOURCES=str(out / "blender_user_bake")))
    report["bake"] = bake
    for label in ("with_nrsfm", "without_nrsfm"):
        s = bake[label]["seconds"]
        print(f"2. bake of {bake['frames']} frames (arrows, spheres, camera + path"
              f"{', NRSfM skeleton' if label == 'with_nrsfm' else ''}; "
              f"{bake[label]['objects']} objects): min {min(s):.2f} s, median "
              f"{statistics.median(s):.2f} s of {len(s)} (goal <= 2 s: "
              f"{'met' if min(s) <= 2.0 else 'MISSED'})")

    # 3. enable -------------------------------------------------------------------------------
    build_dir = out / "zip"
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"),
                           "--output-dir", str(build_dir)], capture_output=True, text=True,
                          timeout=600)
    if proc.returncode != 0:
        raise SystemExit(f"extension build failed:\n{proc.stdout}\n{proc.stderr}")
    zips = sorted(build_dir.glob("*.zip"))
    user = out / "blender_user_enable"
    if user.exists():
        import shutil
        shutil.rmtree(user)
    envu = dict(BLENDER_USER_RESOURCES=str(user))
    _blender("install", dict(zip=str(zips[-1])), out / "enable", envu)
    en = _blender("enable", dict(repeat=args.repeat), out / "enable", envu)
    report["enable"] = en
    print(f"3. enabling the installed add-on: first {1000 * en['first_enable_s']:.0f} ms "
          f"(fresh Blender), re-enable median {1000 * statistics.median(en['re_enable_s']):.0f} "
          f"ms (goal <= 200 ms: {'met' if en['first_enable_s'] <= 0.2 else 'MISSED'}); heavy "
          f"modules imported: {en['heavy_modules_imported'] or 'none'}, pipeline imported: "
          f"{en['pipeline_imported']}")
    path = out / "bench_addon.json"
    path.write_text(json.dumps(report, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
