#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the whole test suite: tests/core (plain pytest) and
# tests/addon (background Blender through the bpy wheel; these FAIL, never skip, without bpy).
# Extra arguments go to pytest.  Exit code 5 (no tests collected) counts as failure.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
set +e
MONOKINETICS_REQUIRE_BPY=1 .venv/bin/python -m pytest -q -p no:cacheprovider tests "$@"
rc=$?
set -e
if [ "$rc" = 5 ]; then echo "[test] no tests were collected: failing" >&2; exit 1; fi
exit "$rc"
