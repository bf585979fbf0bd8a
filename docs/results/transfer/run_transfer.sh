#!/usr/bin/env bash
# Transfer across arms (README.md here), in one lane: one trial at a time on one core (its envs in
# its own process, one update thread), 1M steps each, in the order that informs most.
# PART planar (the default):
#   1. gn-any-arm on planar+planar3, seeds 0-2: one policy trained on two arms;
#   2. gn-any-arm on planar3 alone, seeds 1-2 (seed 0 is the pilot of runs/, copied in: the
#      same trial, so the grid skips it as finished);
#   3. gn-any-arm on planar4 from scratch, seeds 0-2;
#   4. each planar+planar3 seed fine-tuned on planar4, from its best model;
#   5. the MLP on planar3, seeds 0-2: what one arm's training gives a model that cannot transfer;
#   6. `training.transfer` over them all: OUT_DIR/transfer.csv and .md, the verdicts.
# PART 3d (grid transfer-3d), into its own OUT_DIR:
#   1. gn-any-arm on iiwa and on panda, seeds 0-2, seed by seed;
#   2. each seed fine-tuned on the other arm, from its best model;
#   3. `training.transfer` over them all, on iiwa and panda.
# PART 3d-jacobian: the same on iiwa-jacobian and panda-jacobian (the joints' Jacobian columns
#   as features; the probe's second rule in README.md picks it), into its own OUT_DIR.
# PART cnn: cnn-gn-any-arm on planar3, seed 0 (the camera sees the arm), on planar, planar3 and
#   planar4, into its own OUT_DIR.
# Run it from inside a frozen checkout (Python imports `training` from the working directory).
# Rerunning skips finished trials and resumes interrupted ones from their checkpoints (every
# 25k steps). The finished trials committed under docs/results/transfer/runs/ are copied into
# OUT_DIR first, so that a new machine (whose OUT_DIR has none of them) skips them too.
# Usage: cd FROZEN_CHECKOUT && PYTHON=VENV/bin/python docs/results/transfer/run_transfer.sh \
#   OUT_DIR [planar|3d|3d-jacobian|cnn]
set -uo pipefail
out=${1:?usage: run_transfer.sh OUT_DIR [planar|3d|3d-jacobian|cnn]}
part=${2:-planar}
py=${PYTHON:-.venv/bin/python}
trial() {  # ENV MODEL SEED [more training.experiment flags]
  "$py" -m training.experiment --steps 1000000 --cpus-per-trial 1 --set update_threads=1 \
    --set workers=0 --set checkpoint_every=25000 --out "$out" --preset table1 --env "$1" \
    --models "$2" --seeds "$3-$3" "${@:4}" || echo "FAILED: $*"
}
done_runs() {  # 'PATTERN'...: the committed finished runs of these names, into OUT_DIR
  bash docs/results/copy_finished.sh docs/results/transfer/runs "$out" "$@"
}
case "$part" in
  planar) ;;
  3d) iiwa=iiwa panda=panda;;
  3d-jacobian) iiwa=iiwa-jacobian panda=panda-jacobian;;
  cnn) ;;
  *) echo "unknown part $part: planar, 3d, 3d-jacobian or cnn" >&2; exit 2;;
esac
mkdir -p "$out"
case "$part" in
  planar)
    done_runs 'planar*-gn-any-arm-*' 'planar3-mlp-table1-*'  # fine-tunes too
    for seed in 0 1 2; do trial planar,planar3 gn-any-arm "$seed"; done
    for seed in 1 2; do trial planar3 gn-any-arm "$seed"; done
    for seed in 0 1 2; do trial planar4 gn-any-arm "$seed"; done
    for seed in 0 1 2; do
      two_arms="$out/planar+planar3-gn-any-arm-table1-seed$seed"
      trial planar4 gn-any-arm "$seed" --set init_from="$two_arms"
    done
    for seed in 0 1 2; do trial planar3 mlp "$seed"; done
    arms=planar,planar3,planar4;;
  3d*)
    done_runs "$iiwa-gn-any-arm-*" "$panda-gn-any-arm-*"  # fine-tunes too
    for seed in 0 1 2; do trial "$iiwa" gn-any-arm "$seed"; trial "$panda" gn-any-arm "$seed"; done
    for seed in 0 1 2; do
      trial "$panda" gn-any-arm "$seed" --set init_from="$out/$iiwa-gn-any-arm-table1-seed$seed"
      trial "$iiwa" gn-any-arm "$seed" --set init_from="$out/$panda-gn-any-arm-table1-seed$seed"
    done
    arms=$iiwa,$panda;;
  cnn)
    done_runs 'planar3-cnn-gn-any-arm-*'
    trial planar3 cnn-gn-any-arm 0
    arms=planar,planar3,planar4;;
esac
"$py" -m training.transfer "$out"/*/ --arms "$arms" --episodes 100 --out "$out/transfer.csv" \
  || echo "FAILED: training.transfer"
echo "transfer, $part: done"
