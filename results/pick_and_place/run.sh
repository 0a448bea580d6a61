#!/usr/bin/env bash
# FetchPickAndPlace: the paper's method, HER alone and the three ablations, seeds 0 1 2.
# Each run: 100 epochs of 10 cycles (2 episodes, 40 optimisation steps each) = 100k env steps,
# 50 deterministic test episodes after every epoch. Usage: results/pick_and_place/run.sh VARIANT SEED...
# (VARIANT: oe her no-bc no-qfilter no-resets bc-only)
set -eu
. "$(dirname "$0")/../variants.sh"
run_variant pick_and_place "--env FetchPickAndPlace --epochs 100 --cycles 10 --test-episodes 50" "$@"
