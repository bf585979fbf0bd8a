#!/usr/bin/env bash
# Table 1, stage 2: the image cells CNN-GN and CNN-MLP at 5 seeds on both tasks, in two lanes
# that run at once, each one trial at a time on one core (its envs in its own process, one update
# thread: bitwise the same training; 1.33x the steps of one env process a lane on short runs, no
# difference on long image trials; BENCHMARKS.md, "Lanes" and "Image lanes on the faster machine").
#   lane planar: CNN-MLP seed 0, then CNN-GN and CNN-MLP seeds 1-4, seed by seed;
#   lane iiwa:   the same on IIWA_TASK (a task name or file), run only when IIWA_TASK is set,
#                since the iiwa's scene is decided first (iiwa_vision/README.md); until then
#                the planar lane has both cores.
# The CNN-GN pilots (seed 0 of each task) finished earlier: their records are in runs/.
# With the restart rule an image cell whose seed is abandoned runs the next seeds too
# (seeds 5, 6, ...): never give one cell to two commands at once.
# Run it from inside a frozen checkout (Python imports `training` from the working directory;
# Ray's workers run PYTHON's venv). Rerunning skips finished trials and resumes interrupted
# ones from their checkpoints (every 25k steps: at most about 7 minutes of a one-core lane lost,
# at 60 steps/s, BENCHMARKS.md "Lanes"). LANE_CPUS sets a lane's cores (default: 1 with two
# lanes, 2 with one).
# The finished trials committed under docs/results/table1/runs/ are copied into OUT_DIR first,
# so that a new machine (whose OUT_DIR has none of them) skips them too.
# Usage: cd FROZEN_CHECKOUT && PYTHON=VENV/bin/python [IIWA_TASK=iiwa] [LANE_CPUS=1] \
#   run_stage2.sh OUT_DIR
set -uo pipefail
out=${1:?usage: run_stage2.sh OUT_DIR}
py=${PYTHON:-.venv/bin/python}
# An explicit address, not "auto": a test's Ray cluster (or its shutdown) rewrites or removes
# /tmp/ray/ray_current_cluster, which "auto" reads.
address=127.0.0.1:${RAY_PORT:-6390}
ray=$(dirname "$py")/ray
# Ray 2.61 authenticates every cluster by a token in ~/.ray/auth_token (made if missing).
"$ray" get-auth-token --generate > /dev/null
"$ray" start --head --node-ip-address 127.0.0.1 --port "${address#*:}" \
  --num-cpus 2 --include-dashboard false --disable-usage-stats
# One lane alone gets both cores (two env processes, two update threads); a one-core lane steps
# its envs in its own process.
cpus=${LANE_CPUS:-$([ -n "${IIWA_TASK:-}" ] && echo 1 || echo 2)}
workers=$([ "$cpus" = 1 ] && echo 0 || echo "$cpus")
grid() {
  "$py" -m training.experiment --address "$address" --steps 1000000 --cpus-per-trial "$cpus" \
    --set update_threads="$cpus" --set workers="$workers" --set checkpoint_every=25000 \
    --out "$out" --preset table1 --env "$1" --models "$2" --seeds "$3" || echo "FAILED: $*"
}
bash docs/results/copy_finished.sh docs/results/table1/runs "$out" \
  '*-cnn-gn-table1-seed*' '*-cnn-mlp-table1-seed*'
lane() {
  grid "$1" cnn-mlp 1
  grid "$1" cnn-gn,cnn-mlp 1-4
}
lane planar &
if [ -n "${IIWA_TASK:-}" ]; then
  lane "$IIWA_TASK" &
fi
wait
echo "stage 2: done"
