#!/usr/bin/env bash
# Set up everything MonoKinetics needs on a fresh Debian machine (idempotent, safe to re-run):
#   * a virtual environment in .venv with the pinned versions of requirements-dev.txt
#     (Python 3.11, bpy==5.0.1, numpy<2, scipy, scikit-learn, cvxpy, ezc3d, matplotlib, pytest),
#   * the Debian libraries the bpy wheel links against, installed only when `import bpy` fails.
# Environment: PYTHON (default python3.11, then python3), VENV (default .venv).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PY=${PYTHON:-$(command -v python3.11 || command -v python3)}
"$PY" -c 'import sys; assert sys.version_info[:2] == (3, 11), "Python 3.11 is required (bpy 5.0.1 wheel), got %s" % sys.version.split()[0]'

stamp="$VENV/.requirements.sha256"
want=$(sha256sum requirements-dev.txt | cut -d' ' -f1)
if [ ! -x "$VENV/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    echo "[setup] creating $VENV and installing pinned requirements" >&2
    "$PY" -m venv "$VENV"
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r requirements-dev.txt
    echo "$want" > "$stamp"
fi

# Debian libraries the bpy wheel needs (X11/GL client libraries; no display is used).
if ! "$VENV/bin/python" -c 'import bpy' >/dev/null 2>&1; then
    echo "[setup] 'import bpy' failed; installing the Debian libraries it links against" >&2
    SUDO=""; [ "$(id -u)" = 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
        libgl1 libegl1 libglx0 libsm6 libice6 libx11-6 libxext6 libxfixes3 libxi6 \
        libxkbcommon0 libxrender1 libxxf86vm1 >/dev/null
    "$VENV/bin/python" -c 'import bpy' || { echo "[setup] bpy still does not import" >&2; exit 1; }
fi
echo "[setup] ready: $VENV ($("$VENV/bin/python" -c 'import bpy, numpy; print("bpy", bpy.app.version_string, "numpy", numpy.__version__)' 2>/dev/null))" >&2
