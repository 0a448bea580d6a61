#!/usr/bin/env bash
# Learning equivalence of --precision bf16: the paper's method on FetchPickAndPlace exactly as
# results/pick_and_place/run.sh runs it (100 epochs of 10 cycles = 100k env steps, 50 test episodes
# per epoch), with the optimisation step's hidden layers in bfloat16. Usage: results/pick_and_place_bf16/run.sh SEED...
set -eu
. "$(dirname "$0")/../variants.sh"
run_variant pick_and_place_bf16 "--env FetchPickAndPlace --epochs 100 --cycles 10 --test-episodes 50 --precision bf16" oe "$@"
