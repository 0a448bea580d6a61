#!/usr/bin/env bash
# FetchStack2 from a moderately imperfect stacking demonstrator (issue 18, item 3; for claim 3): the
# scripted stacker with Gaussian action noise 0.1, a 5 cm detour first, and giving up in 40% of the
# episodes (failures kept), at the clean stacker's speed otherwise. Its 100 demos (seed 2018) succeed
# in 54%, at a median of 79 of the 100 steps (the clean one: 100%, 67; results/stack2_imperfect's:
# 49%, 92, which left no time to improve on). Noise 0.2 or more makes the grasp fail: 0% success.
# Each run: 30 epochs of 50 cycles = 300k env steps, 50 test episodes per epoch, --precision bf16.
# Usage: results/stack2_imperfect_moderate/run.sh VARIANT SEED...     (VARIANT: oe no-qfilter bc-only qfilter-margin1)
set -eu
demos=$(pwd)/demos/FetchStack2-v0-imperfect-moderate.npz
[ -f "$demos" ] || python demos.py --env FetchStack2 --episodes 100 --noise 0.1 --detour 0.05 \
  --success-rate 0.6 --out "$demos"
. "$(dirname "$0")/../variants.sh"
run_variant stack2_imperfect_moderate "--env FetchStack2 --demos $demos --epochs 30 --cycles 50 --test-episodes 50 --precision bf16" "$@"
