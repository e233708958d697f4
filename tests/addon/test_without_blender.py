"""Behaviour without a working bpy.

* The extension package imports (with its ``core``) in plain Python; only ``register()`` needs
  Blender.
* The Blender tests skip, or FAIL when MONOKINETICS_REQUIRE_BPY=1: an inner pytest runs one
  Blender test and its outcome is read from the summary line.

A ``bpy.py`` that raises ImportError, first on PYTHONPATH, stands for a missing / broken wheel.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _broken_bpy(tmp_path) -> dict:
    (tmp_path / "bpy.py").write_text("raise ImportError('bpy wheel broken (test stand-in)')\n")
    return dict(os.environ, PYTHONPATH=str(tmp_path))


def test_package_and_core_import_without_blender(tmp_path):
    code = f"""
import importlib.util, sys
spec = importlib.util.spec_from_file_location(
    "monokinetics", {str(ROOT / "__init__.py")!r}, submodule_search_locations=[{str(ROOT)!r}])
pkg = importlib.util.module_from_spec(spec)
sys.modules["monokinetics"] = pkg
spec.loader.exec_module(pkg)
import monokinetics.core.io, monokinetics.core.types, monokinetics.core.skeleton
assert "bpy" not in sys.modules, "importing the package must not import bpy"
assert callable(pkg.register) and callable(pkg.unregister)
try:
    pkg.register()
except ImportError as exc:
    print("REGISTER NEEDS BLENDER:", exc)
"""
    proc = subprocess.run([sys.executable, "-c", code], env=_broken_bpy(tmp_path),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "REGISTER NEEDS BLENDER: bpy wheel broken" in proc.stdout


@pytest.mark.parametrize("require, outcome", [("1", "1 error"), ("0", "1 skipped")])
def test_missing_bpy_fails_only_when_required(tmp_path, require, outcome):
    env = dict(_broken_bpy(tmp_path), MONOKINETICS_REQUIRE_BPY=require)
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs",
         "tests/addon/test_extension.py::test_install_enable_disable_cycle"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    tail = proc.stdout.strip().splitlines()[-1]
    assert outcome in tail, proc.stdout[-3000:]
    assert "bpy does not import" in proc.stdout
    assert (proc.returncode != 0) == (require == "1")


def test_panel_defaults_match_the_pipelines():
    """The panel's defaults are written out in addon/properties.py (drawing the panel imports
    no core module): they must be the pipeline's own."""
    import re
    from core import pipeline
    text = (ROOT / "addon" / "properties.py").read_text()

    def default(prop: str) -> str:
        m = re.search(rf"\n    {prop}: \w+Property\((.*?)\n    \)", text, re.S)
        assert m, prop
        return re.search(r"default=([^,\s]+)", m.group(1)).group(1)
    assert float(default("lookahead")) == pipeline.LOOKAHEAD
    assert int(default("refine")) == pipeline.REFINE
    assert default("integrator").strip("'\"") == pipeline.INTEGRATOR
