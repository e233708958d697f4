#!/usr/bin/env bash
# Re-render the README pictures headless with addon/batch.py from the bundled samples
# (sample_data/tracks/*_moving_cam.csv, sample_data/models/{walking,lifting}).
# Usage: bash docs/images/make_images.sh   (env: MODEL_WALKING, MODEL_LIFTING, WORK)
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=.venv/bin/python
WORK=${WORK:-out/readme_images}
MW=${MODEL_WALKING:-walking}
ML=${MODEL_LIFTING:-lifting}
IMG=docs/images
WALK=(--tracks sample_data/tracks/cmu_07_01_moving_cam.csv --frames 94:158 --model "$MW"
      --height 1.70 --mass 70)
LIFT=(--tracks sample_data/tracks/cmu_115_06_moving_cam.csv --model "$ML" --height 1.90
      --mass 80 --frames 8:42)
# walking through the recovered camera: GRF arrows and torque spheres
$PY addon/batch.py "${WALK[@]}" --out "$WORK/walk" --render png --resolution 960x540 --frame 20
cp "$WORK/walk/render.png" "$IMG/walking_recovered.png"
# labelled overview: body, torque sphere, GRF arrow, recovered camera + path, results box
$PY addon/batch.py "${WALK[@]}" --out "$WORK/walk_overview" --view overview --labels \
    --render png --resolution 960x540 --frame 20
cp "$WORK/walk_overview/render.png" "$IMG/walking_overview.png"
# lifting from the side (sagittal plane), the deepest point of the lift
$PY addon/batch.py "${LIFT[@]}" --out "$WORK/lift" --view side --labels --render png \
    --resolution 960x540 --frame 14
cp "$WORK/lift/render.png" "$IMG/lifting_side.png"
# a short animation (GIF, 480 px wide) from the side
$PY addon/batch.py "${WALK[@]}" --out "$WORK/walk_gif" --view side --render gif \
    --resolution 480x270
cp "$WORK/walk_gif/render.gif" "$IMG/walking_side.gif"
ls -l "$IMG"
