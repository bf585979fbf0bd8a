#!/usr/bin/env bash
# Table 1, stage 1 (issue 8): the state-based cells (gn, mlp x planar, iiwa x 5 seeds), one
# CNN-GN pilot per task, and the paper-preset GN runs (2 seeds a task), all at 1M steps.
# Two lanes on one Ray head of 2 CPUs, one trial per lane at a time, one CPU each (with one
# update thread apiece, two trials run at about 0.9x of one alone: BENCHMARKS.md, contention):
#   lane A: the paper-preset GN runs (all finished in session 6), then the planar CNN-GN pilot;
#   lane B: the iiwa CNN-GN pilot.
# (From tag -v6 on: `table1` fits the encoder before PPO's epochs, so the pilots of -v5 and
# before, in Algorithm 1's order, are kept apart, outside OUT: see README.md. Every state
# cell's 5 seeds finished under -v5.)
# Each command names exactly one unfinished trial (--seeds N runs seeds 0..N-1 and skips the
# finished ones), so the lanes never share a trial. With the restart rule an image cell whose
# seed is abandoned runs the next seeds too: never give one cell to two lanes. Run it from
# inside the frozen checkout (Python imports `training` from the working directory; the head's
# workers run PYTHON's venv).
# Rerunning skips finished trials and resumes interrupted ones from their checkpoints.
# Usage: cd FROZEN_CHECKOUT && PYTHON=VENV/bin/python run_stage1.sh OUT_DIR
set -uo pipefail
out=${1:?usage: run_stage1.sh OUT_DIR}
py=${PYTHON:-.venv/bin/python}
# An explicit address, not "auto": a test's Ray cluster (or its shutdown) rewrites or removes
# /tmp/ray/ray_current_cluster, which "auto" reads.
address=127.0.0.1:${RAY_PORT:-6390}
"$(dirname "$py")/ray" start --head --node-ip-address 127.0.0.1 --port "${address#*:}" \
  --num-cpus 2 --include-dashboard false --disable-usage-stats
one() {
  "$py" -m training.experiment --address "$address" --steps 1000000 --cpus-per-trial 1 \
    --out "$out" --preset "$1" --env "$2" --models "$3" --seeds "$4" || echo "FAILED: $*"
}
lane_a() {
  for env in planar iiwa; do for n in 1 2; do one paper "$env" gn "$n"; done; done
  one table1 planar cnn-gn 1
}
lane_b() {
  one table1 iiwa cnn-gn 1
}
lane_a &
sleep 60  # lane A's trial takes its CPU first
lane_b &
wait
echo "stage 1: both lanes done"
