#!/usr/bin/env bash
# Table 1, stage 1: its last trials, the two CNN-GN pilots in Table 1's setting (`table1`, the
# encoder fitted before PPO's epochs), seed 0, 1M steps; the state cells' records are in runs/.
# One trial at a time, with both CPUs and two update threads (22 % faster for cnn-gn than one
# thread, BENCHMARKS.md): the planar pilot first, then the iiwa pilot, the cheaper one first
# in case the machine and its checkpoints are lost before both end.
# Each command names exactly one trial (--seeds 1: seed 0). With the restart rule an image cell
# whose seed is abandoned runs the next seeds too: never give one cell to two commands at once.
# Run it from inside the frozen checkout (Python imports `training` from the working
# directory; the head's workers run PYTHON's venv).
# Rerunning skips finished trials and resumes interrupted ones from their checkpoints.
# Usage: cd FROZEN_CHECKOUT && PYTHON=VENV/bin/python run_stage1.sh OUT_DIR
set -uo pipefail
out=${1:?usage: run_stage1.sh OUT_DIR}
py=${PYTHON:-.venv/bin/python}
# An explicit address, not "auto": a test's Ray cluster (or its shutdown) rewrites or removes
# /tmp/ray/ray_current_cluster, which "auto" reads.
address=127.0.0.1:${RAY_PORT:-6390}
ray=$(dirname "$py")/ray
# Ray 2.61 authenticates every cluster by a token: one in ~/.ray/auth_token (made if missing),
# which the clients on this machine read too.
"$ray" get-auth-token --generate > /dev/null
"$ray" start --head --node-ip-address 127.0.0.1 --port "${address#*:}" \
  --num-cpus 2 --include-dashboard false --disable-usage-stats
one() {
  "$py" -m training.experiment --address "$address" --steps 1000000 --cpus-per-trial 2 \
    --set update_threads=2 --out "$out" --preset "$1" --env "$2" --models "$3" --seeds "$4" \
    || echo "FAILED: $*"
}
one table1 planar cnn-gn 1
one table1 iiwa cnn-gn 1
echo "stage 1: done"
