#!/usr/bin/env bash
# Stage 2 of the FetchStack campaign: the candidate configuration and its references, 3 (or 2)
# seeds each to 1M env steps, at the settings of results/stack_search (FetchStack2, sparse reward, 100
# scripted demos, 50 test episodes per epoch, 10k env steps per epoch) in fp32 (the default precision, and
# what a CPU without native bf16 runs), every run with --test-target-policy: the target (Polyak-averaged)
# actor is tested after every epoch as well, on the same initial states (column test_success_target); the
# flag leaves training and the actor's own curve as they are without it (tests/test_cli.py).
# Usage: results/stack2_confirm/run.sh VARIANT EPOCHS SEED... [-- the variant's oe.py flags]
set -eu
variant=$1 epochs=$2; shift 2
. "$(dirname "$0")/../variants.sh"
run_seeds stack2_confirm "$variant" "--env FetchStack2 --epochs $epochs --cycles 50 --test-episodes 50 \
  --precision fp32 --test-target-policy" "$@"
