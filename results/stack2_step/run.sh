#!/usr/bin/env bash
# FetchStack2 (2 blocks, horizon 100) with the paper's "step" reward (minus the number of blocks not
# in place) instead of results/stack2's sparse one, the same budget: 50 epochs of 50 cycles (2
# episodes of 100 steps and 40 optimisation steps each) = 500k env steps, 50 test episodes per epoch.
# Runs resume from their checkpoints when started again (results/run.sh).
# Usage: results/stack2_step/run.sh VARIANT SEED...     (VARIANT: oe her no-bc no-qfilter no-resets bc-only)
set -eu
. "$(dirname "$0")/../variants.sh"
run_variant stack2_step "--env FetchStack2 --reward step --epochs 50 --cycles 50 --test-episodes 50" "$@"
