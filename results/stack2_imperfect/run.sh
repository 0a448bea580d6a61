#!/usr/bin/env bash
# FetchStack2 learning from imperfect demonstrations (the case the Q-filter is for, Section IV-C):
# 100 demos from the scripted stacking demonstrator made worse on purpose: Gaussian action noise 0.1,
# 1.1x slower, a 10 cm detour first, and giving up in 30% of the episodes (failures kept). It succeeds
# in 49% of its episodes, median 92 of the 100 steps to success (the clean one: 100%, 67 steps).
# (1.5x slower, as for results/imperfect, leaves no time to stack two blocks in 100 steps: 0% success.)
# Each run as in results/stack2: 50 epochs of 50 cycles = 500k env steps, 50 test episodes per epoch.
# Usage: results/stack2_imperfect/run.sh VARIANT SEED...     (VARIANT: oe no-qfilter bc-only)
set -eu
demos=$(pwd)/demos/FetchStack2-v0-imperfect.npz
[ -f "$demos" ] || python demos.py --env FetchStack2 --episodes 100 --noise 0.1 --slowdown 1.1 --detour 0.1 \
  --success-rate 0.7 --out "$demos"
. "$(dirname "$0")/../variants.sh"
run_variant stack2_imperfect "--env FetchStack2 --demos $demos --epochs 50 --cycles 50 --test-episodes 50" "$@"
