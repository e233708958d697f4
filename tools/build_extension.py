"""Build the MonoKinetics extension zip with Blender's own tool, then validate the zip.

Usage::

    .venv/bin/python tools/build_extension.py [--output-dir build] [--blender /path/to/blender]

By default this runs ``blender_ext.py`` (the script behind ``blender --command extension``) from
the bpy wheel in the current interpreter's environment::

    python .../bpy/<ver>/scripts/addons_core/bl_pkg/cli/blender_ext.py build \\
        --source-dir . --output-dir build/ --valid-tags .../_bpy_internal/extensions/tags.py
    python .../blender_ext.py validate build/monokinetics-<version>.zip --valid-tags ...

With ``--blender`` it runs ``<blender> --command extension build|validate`` instead.  What goes
into the zip is decided by ``[build] paths_exclude_pattern`` in ``blender_manifest.toml``.
Prints the zip's path and size; exits non-zero when the build or the validation fails.
"""
from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import List, Optional

ROOT = Path(__file__).resolve().parents[1]


def find_blender_ext() -> Path:
    """``blender_ext.py`` and Blender's tag list inside the installed bpy wheel (no bpy import)."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("build_extension: the bpy wheel is not installed in this Python "
                         f"({sys.executable}); run scripts/setup.sh or pass --blender")
    base = Path(next(iter(spec.submodule_search_locations)))
    hits = sorted(base.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not hits:
        raise SystemExit(f"build_extension: no bl_pkg/cli/blender_ext.py under {base}")
    return hits[-1]


def _tags_file(blender_ext: Path) -> Optional[Path]:
    tags = blender_ext.parents[3] / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    return tags if tags.is_file() else None


def build(output_dir: Path, blender: Optional[str] = None) -> Path:
    """Build and validate the zip; return its path."""
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text(encoding="utf-8"))
    zip_path = output_dir / f"{manifest['id']}-{manifest['version']}.zip"
    output_dir.mkdir(parents=True, exist_ok=True)
    if zip_path.exists():
        zip_path.unlink()
    if blender:
        cmd: List[str] = [blender, "--factory-startup", "--command", "extension"]
        tags: List[str] = []
    else:
        ext = find_blender_ext()
        cmd = [sys.executable, str(ext)]
        tf = _tags_file(ext)
        tags = [f"--valid-tags={tf}"] if tf else []
    subprocess.run(cmd + ["build", "--source-dir", str(ROOT), "--output-dir", str(output_dir)]
                   + tags, check=True)
    if not zip_path.is_file():
        raise SystemExit(f"build_extension: the build reported success but {zip_path} is missing")
    subprocess.run(cmd + ["validate", str(zip_path)] + tags, check=True)
    return zip_path


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--output-dir", type=Path, default=ROOT / "build",
                    help="where the zip goes (default: build/)")
    ap.add_argument("--blender", help="a Blender executable to use instead of the bpy wheel")
    args = ap.parse_args(argv)
    try:
        zip_path = build(args.output_dir.resolve(), args.blender)
    except subprocess.CalledProcessError as exc:
        print(f"build_extension: failed: {' '.join(map(str, exc.cmd[:4]))} ... exited "
              f"{exc.returncode}", file=sys.stderr)
        return 1
    print(f"{zip_path} {zip_path.stat().st_size} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
