#!/usr/bin/env bash
# The main headless job on the bundled sample data: set up the environment, then run
# addon/batch.py on a monocular walk (real CMU 07_01 mocap projected by a moving camera,
# sample_data/tracks/cmu_07_01_moving_cam.csv; its second gait cycle, frames 94-157: the walking
# model's training sequence of 07_01 is the first, frames 28-93) with the bundled walking model:
# NRSfM -> k-NN joint space -> physics simulation -> camera path -> baked Blender scene.
# Writes out/main_job/: scene.blend, render.png (Workbench, through the recovered camera),
# result.csv, result_coordinates.mot, result_forces.sto, result_grf.mot/.xml, result.npz,
# result_summary.json and summary.json (timings per stage, peaks, E_lv, k-NN distance, warnings).
# Extra arguments go to batch.py (e.g. --render png,mp4 --view side --resolution 1280x720).
# Environment: OUT (default out/main_job), MODEL (default walking: sample_data/models/walking).
# Subject: 1.70 m (the stature of CMU subject 07's mocap skeleton); 70 kg assumed (CMU
# publishes no body masses).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
OUT=${OUT:-out/main_job}
MODEL=${MODEL:-walking}
exec .venv/bin/python addon/batch.py \
    --tracks sample_data/tracks/cmu_07_01_moving_cam.csv \
    --frames 94:158 --model "$MODEL" --height 1.70 --mass 70 \
    --out "$OUT" "$@"
