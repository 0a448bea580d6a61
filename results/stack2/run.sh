#!/usr/bin/env bash
# FetchStack2 (2 blocks, sparse reward, horizon 100): the paper's method against HER alone, 3 seeds,
# and the ablations, 2 seeds. Each run: 50 epochs of 50 cycles (2 episodes of 100 steps and 40
# optimisation steps each) = 500k env steps, 50 test episodes per epoch. About 1.5 h per run with
# demos on one core of this machine; runs resume from their checkpoints when started again.
# Usage: results/stack2/run.sh VARIANT SEED...     (VARIANT: oe her no-bc no-qfilter no-resets)
set -eu
variant=$1; shift
. "$(dirname "$0")/../variants.sh"
variant_flags "$variant"
for seed in "$@"; do
  results/run.sh stack2 "$variant" "$seed" --env FetchStack2 $flags --epochs 50 --cycles 50 --test-episodes 50
done
