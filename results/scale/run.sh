#!/usr/bin/env bash
# FetchPickAndPlace, the paper's method with 2 data-parallel torchrun workers on this 2-core machine,
# beside the single-process runs of results/pick_and_place at the same number of env steps: 50 epochs
# of 10 cycles per worker (each cycle: 2 episodes and 40 optimisation steps per worker, gradients
# averaged over both workers' minibatches) = 100k env steps in all; 50 test episodes per worker.
# Usage: results/scale/run.sh SEED...
set -eu
for seed in "$@"; do
  LAUNCH="python -m torch.distributed.run --standalone --nproc_per_node=2" \
    results/run.sh scale oe-2workers "$seed" --env FetchPickAndPlace --epochs 50 --cycles 10 --test-episodes 50
done
