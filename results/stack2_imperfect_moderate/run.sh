#!/usr/bin/env bash
# FetchStack2 from a moderately imperfect stacking demonstrator (claim 3; the FetchStack campaign's stage 4):
# the scripted stacker with Gaussian action noise 0.1, a 5 cm detour first, and giving up in 40%
# of the episodes (failures kept), at the clean stacker's speed otherwise. Its 100 demos (seed 2018)
# succeed in 54%, at a median of 79 of the 100 steps (the clean one: 100%, 67; results/stack2_imperfect's:
# 49%, 92, which left no time to improve on). Noise 0.2 or more makes the grasp fail: 0% success.
# Each run: EPOCHS epochs of 50 cycles (10k env steps each), 50 test episodes per epoch, the target
# (Polyak-averaged) actor tested too (--test-target-policy, as in results/stack2_confirm), --precision auto
# (bf16 only where the CPU has it natively; the seed file's machine line says which).
# Usage: results/stack2_imperfect_moderate/run.sh VARIANT EPOCHS SEED... [-- the variant's oe.py flags]
#   e.g. run.sh oe 50 0 1;  run.sh no-qfilter 50 0 1 -- --no-qfilter;
#        run.sh margin1-lra3e-4-wd0.1 50 0 1 -- --qfilter-margin 1 --lr-actor 3e-4 --actor-weight-decay 0.1
set -eu
variant=$1 epochs=$2; shift 2
. "$(dirname "$0")/../variants.sh"
demos=$(pwd)/demos/FetchStack2-v0-imperfect-moderate.npz
[ -f "$demos" ] || python demos.py --env FetchStack2 --episodes 100 --noise 0.1 --detour 0.05 \
  --success-rate 0.6 --out "$demos"
run_seeds stack2_imperfect_moderate "$variant" "--env FetchStack2 --demos $demos --epochs $epochs --cycles 50 \
  --test-episodes 50 --precision auto --test-target-policy" "$@"
