#!/usr/bin/env bash
# FetchStack3 (3 blocks, horizon 150) with the paper's "step" reward (minus the number of blocks not
# in place): the paper's method against HER alone. Each run: 50 epochs of 50 cycles (2 episodes of
# 150 steps and 40 optimisation steps each) = 750k env steps, 50 test episodes per epoch. Long: runs
# resume from their checkpoints when started again (results/run.sh).
# Usage: results/stack3/run.sh VARIANT SEED...     (VARIANT: oe her no-bc no-qfilter no-resets)
set -eu
. "$(dirname "$0")/../variants.sh"
run_variant stack3 "--env FetchStack3 --reward step --epochs 50 --cycles 50 --test-episodes 50" "$@"
