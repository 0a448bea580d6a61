#!/usr/bin/env bash
# The HER paper's Figure 1 from our runs: bit-flipping, success rate against n, DQN with HER
# (`final`, the default, and `future`) and without HER. Each run: DQN with one hidden layer of 256,
# epochs of 50 cycles (2 episodes of n steps, 40 optimisation steps each: 100 n env steps and 2,000
# optimisation steps per epoch), n epochs up to n = 20 (at least 5) and 2n from n = 30: 100 n^2 env
# steps in all up to n = 20 (n = 5: 2.5k, 15: 22.5k, 20: 40k), 200 n^2 from n = 30 (30: 180k, 40:
# 320k, 50: 500k; n epochs were not enough at n = 40: 0.3 after 160k steps); 20 deterministic test
# episodes per epoch. A run already there is extended to this budget (results/run.sh resumes it).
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
epochs=$(( n >= 30 ? 2 * n : (n > 5 ? n : 5) ))
for seed in "$@"; do
  results/run.sh bitflip_fig1 "n$n-$variant" "$seed" --env BitFlip --n-bits "$n" --hidden 256 --layers 1 \
    --epochs "$epochs" --cycles 50 --test-episodes 20 $flags
done
