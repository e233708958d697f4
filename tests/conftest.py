"""Shared pytest setup: the repository root on ``sys.path`` (``import core``), and the
``blender_cmd`` fixture for tests that need background Blender.

Blender is the bpy wheel of the running interpreter: ``python script.py`` there behaves like
``blender -b --python script.py``.  Without a working bpy the Blender tests skip, except when
``MONOKINETICS_REQUIRE_BPY=1`` (``scripts/test.sh`` and CI set it): then they FAIL.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture(scope="session")
def blender_cmd():
    """Command prefix (a list) that runs a Python script inside background Blender."""
    cmd = [sys.executable]
    try:
        probe = subprocess.run(cmd + ["-c", "import bpy; print(bpy.app.version_string)"],
                               capture_output=True, text=True, timeout=300)
        ok, detail = probe.returncode == 0, (probe.stderr.strip().splitlines() or [""])[-1]
    except (OSError, subprocess.TimeoutExpired) as exc:
        ok, detail = False, str(exc)
    if not ok:
        msg = f"bpy does not import in {sys.executable}: {detail}"
        if os.environ.get("MONOKINETICS_REQUIRE_BPY") == "1":
            pytest.fail(msg + " (MONOKINETICS_REQUIRE_BPY=1)", pytrace=False)
        pytest.skip(msg)
    return cmd
