#!/usr/bin/env bash
# The HER paper's Figure 1 from our runs: bit-flipping, success rate against n, DQN with HER
# (`final`, the default, and `future`) and without HER. Each run: DQN with one hidden layer of 256,
# n epochs of 50 cycles (2 episodes of n steps, 40 optimisation steps each), at least 5: 100 n env
# steps and 2,000 optimisation steps per epoch, 100 n^2 env steps in all (n = 5: 2.5k, 15: 22.5k,
# 50: 250k); 20 deterministic test episodes per epoch.
# Usage: results/bitflip_fig1/run.sh N VARIANT SEED...   (VARIANT: final future no-her)
#        then: python results/bitflip_fig1/figure.py
set -eu
n=$1 variant=$2; shift 2
case $variant in
  final) flags="--her-strategy final" ;;
  future) flags="--her-strategy future" ;;
  no-her) flags="--no-her" ;;
  *) echo "unknown variant $variant" >&2; exit 2 ;;
esac
epochs=$(( n > 5 ? n : 5 ))
for seed in "$@"; do
  results/run.sh bitflip_fig1 "n$n-$variant" "$seed" --env BitFlip --n-bits "$n" --hidden 256 --layers 1 \
    --epochs "$epochs" --cycles 50 --test-episodes 20 $flags
done
