#!/usr/bin/env bash
# The main headless job on the bundled sample data: set up the environment, then run
# addon/batch.py (import 2D tracks + mocap, camera + light, save, Workbench render, summary).
# Writes out/main_job/{scene.blend,render.png,summary.json}.  Extra arguments go to batch.py
# (e.g. --resolution 1280x720).  Environment: OUT (default out/main_job).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
OUT=${OUT:-out/main_job}
exec .venv/bin/python addon/batch.py \
    --tracks sample_data/tracks/pose2sim_balancing_cam01.csv \
    --mocap sample_data/mocap/walking/07_01.npz \
    --out "$OUT" "$@"
