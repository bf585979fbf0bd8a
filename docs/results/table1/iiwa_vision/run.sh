#!/usr/bin/env bash
# Why the iiwa's vision lags (docs/results/table1/iiwa_vision/README.md), in two lanes at once:
#   lane 1: the encoder probe sweep (view half-width x floor, 4 seeds, scripted-reach frames);
#   lane 2: an iiwa GN (`table1`, seed 0, 1M steps, one env process), then that GN driven by the
#           CNN-GN pilots' encoders' estimates of the target (and by the true target), on the
#           same 100 targets.
# Run it from inside a frozen checkout (Python imports `training` from the working directory).
# Usage: cd FROZEN_CHECKOUT && PYTHON=VENV/bin/python run.sh OUT_DIR
set -uo pipefail
out=${1:?usage: run.sh OUT_DIR}
py=${PYTHON:-.venv/bin/python}
results=docs/results/table1
mkdir -p "$out"
probe() {
  for floor in floor_tiles_wide floor_plain; do
    "$py" -m training.encoder_probe --env iiwa --seeds 4 --frames scripted --episodes 40 \
      --fits 6 --vary 'camera.view_half_width=1.0|1.25|1.67' --vary "scene_sdfs=$floor.sdf" \
      --csv "$out/probe_$floor.csv"
  done
}
closed_loop() {
  # the committed results use the GN's checkpoint at 640,000 steps (5 x 128,000, a rollout end)
  "$py" -m training.train --env iiwa --model gn --seed 0 --steps 1000000 --workers 1 \
    --set checkpoint_every=128000 --out "$out/runs" \
    || "$py" -m training.train --resume "$out/runs/iiwa-gn-table1-seed0"
  gn=$out/runs/iiwa-gn-table1-seed0
  "$py" -m training.evaluate "$gn" --model 640000 --episodes 100 --export "$out/gn_truth.parquet"
  for pilot in "table1 runs/iiwa-cnn-gn-table1-seed0" \
    "algorithm1 runs-algorithm1-order/iiwa-cnn-gn-encoder-after-ppo-table1-seed0"; do
    set -- $pilot
    "$py" -m training.evaluate "$gn" --model 640000 --episodes 100 \
      --target-from "$results/$2" --export "$out/gn_$1_encoder.parquet"
  done
}
probe > "$out/probe.log" 2>&1 &
closed_loop > "$out/closed_loop.log" 2>&1 &
wait
echo "iiwa vision: done"
