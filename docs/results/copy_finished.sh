#!/usr/bin/env bash
# Copy the finished trials committed under RUNS_DIR whose names match the PATTERNs into OUT_DIR,
# where OUT_DIR has none of that name: a campaign script's rerun on a new machine then skips them
# as finished (run_stage2.sh and run_transfer.sh call it before their grids).
# Usage: copy_finished.sh RUNS_DIR OUT_DIR 'PATTERN'...
set -uo pipefail
runs=${1:?usage: copy_finished.sh RUNS_DIR OUT_DIR PATTERN...}
out=${2:?usage: copy_finished.sh RUNS_DIR OUT_DIR PATTERN...}
mkdir -p "$out"
for pattern in "${@:3}"; do
  for run in "$runs"/$pattern; do  # the pattern unquoted: it globs here
    if [ -e "$run/final_model.zip" ] && [ ! -e "$out/${run##*/}" ]; then cp -r "$run" "$out/"; fi
  done
done
