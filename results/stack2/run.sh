#!/usr/bin/env bash
# FetchStack2 (2 blocks, sparse reward, horizon 100): the paper's method against HER alone, 3 seeds,
# and the ablations, 2 seeds. Each run: 50 epochs of 50 cycles (2 episodes of 100 steps and 40
# optimisation steps each) = 500k env steps, 50 test episodes per epoch. About 80 min per run with
# demos, two runs sharing the 2 cores; runs resume from their checkpoints when started again.
# Usage: results/stack2/run.sh VARIANT SEED...     (VARIANT: oe her no-bc no-qfilter no-resets bc-only)
set -eu
. "$(dirname "$0")/../variants.sh"
run_variant stack2 "--env FetchStack2 --epochs 50 --cycles 50 --test-episodes 50" "$@"
