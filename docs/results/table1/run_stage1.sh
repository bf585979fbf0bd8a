#!/usr/bin/env bash
# Table 1, stage 1 (issue 8): the state-based cells (gn, mlp x planar, iiwa x 5 seeds), one
# CNN-GN pilot per task, and the paper-preset GN runs (2 seeds a task), all at 1M steps.
# Two trials at a time, one Ray CPU each: with one update thread apiece, two trials run at about
# 0.9x of one alone (BENCHMARKS.md, contention), so the pair gets nearly twice the work done.
# Run from a frozen checkout with its own venv; rerunning skips finished trials and resumes
# interrupted ones from their checkpoints. Usage: run_stage1.sh OUT_DIR
set -euo pipefail
out=${1:?usage: run_stage1.sh OUT_DIR}
py=${PYTHON:-.venv/bin/python}
grid() {
  "$py" -m training.experiment --steps 1000000 --cpus-per-trial 1 --out "$out" "$@" \
    || echo "FAILED: $*"
}
grid --grid table1-state --seeds 5    # the state cells' seeds (seed 0 of each first)
grid --grid cnn-gn-pilots --seeds 1   # iiwa and planar, side by side
grid --grid ppo-presets --seeds 2
