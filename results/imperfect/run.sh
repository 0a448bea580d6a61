#!/usr/bin/env bash
# FetchPickAndPlace learning from imperfect demonstrations (the case the Q-filter is for, Section IV-C):
# 100 demos from the scripted demonstrator made worse on purpose: Gaussian action noise 0.1, 1.5x
# slower, a 10 cm detour first, and giving up in 30% of the episodes (failures kept). It succeeds in
# 37% of its episodes, median 42 steps to success (the clean one: 100%, 20 steps).
# Each run as in results/pick_and_place: 100 epochs of 10 cycles = 100k env steps, 50 test episodes.
# Usage: results/imperfect/run.sh VARIANT SEED...     (VARIANT: oe no-qfilter bc-only)
set -eu
demos=$(pwd)/demos/FetchPickAndPlace-v4-imperfect.npz
[ -f "$demos" ] || python demos.py --env FetchPickAndPlace --episodes 100 --noise 0.1 --slowdown 1.5 \
  --detour 0.1 --success-rate 0.7 --out "$demos"
. "$(dirname "$0")/../variants.sh"
run_variant imperfect "--env FetchPickAndPlace --demos $demos --epochs 100 --cycles 10 --test-episodes 50" "$@"
