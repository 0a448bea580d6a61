#!/usr/bin/env bash
# FetchStack2 from a demonstrator whose imperfection is in its choices, not its motion (claim 3; the FetchStack
# campaign's stage 4): the clean scripted stacker that gives up (stops moving and opens its gripper, at
# a random step of the episode's first half) in 40% of the episodes, failures kept. No action noise and no
# detour: on results/stack2_imperfect_moderate those alone made cloning fail (BC alone 0.02 on 100 noisy
# detouring demos that all succeed), so there was nothing for the filter to improve on. Here the bad actions are
# the give-ups, and what the Q-filter exists to do is drop them.
# Each run: EPOCHS epochs of 50 cycles (10k env steps each), 50 test episodes per epoch, the target
# (Polyak-averaged) actor tested too, --precision auto (bf16 only where the CPU has it natively).
# Usage: results/stack2_giveups/run.sh VARIANT EPOCHS SEED... [-- the variant's oe.py flags]
#   e.g. run.sh bc-only-lra3e-4-wd0.1 20 0 -- --bc-only --lr-actor 3e-4 --actor-weight-decay 0.1
#   the successful demos alone: run.sh bc-only-lra3e-4-wd0.1-successes 20 0 -- --bc-only --lr-actor 3e-4 \
#     --actor-weight-decay 0.1 --demos demos/FetchStack2-v0-giveups-successes.npz --n-demos 61
set -eu
variant=$1 epochs=$2; shift 2
. "$(dirname "$0")/../variants.sh"
demos=$(pwd)/demos/FetchStack2-v0-giveups.npz
[ -f "$demos" ] || python demos.py --env FetchStack2 --episodes 100 --success-rate 0.6 --out "$demos"
# its 61 successful demos alone (a variant passes --demos $successes --n-demos 61): BC on them is the reference
successes=$(pwd)/demos/FetchStack2-v0-giveups-successes.npz
[ -f "$successes" ] || python results/stack2_giveups/successes.py "$demos" "$successes"
run_seeds stack2_giveups "$variant" "--env FetchStack2 --demos $demos --epochs $epochs --cycles 50 \
  --test-episodes 50 --precision auto --test-target-policy" "$@"
