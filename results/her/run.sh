#!/usr/bin/env bash
# DDPG + HER without demonstrations: bit-flipping with no HER, final and future,
# FetchReach, FetchPush. Seed 0 each (one seed: these curves show behaviour, they rank nothing).
set -eu
bits="--env BitFlip --hidden 64 --layers 2 --test-episodes 50"
for n in 10 15; do
  results/run.sh her bitflip$n-future 0 $bits --n-bits $n --epochs 20 --her-strategy future
  results/run.sh her bitflip$n-final 0 $bits --n-bits $n --epochs 20 --her-strategy final
  results/run.sh her bitflip$n-no-her 0 $bits --n-bits $n --epochs 20 --no-her
done
results/run.sh her fetchreach-final 0 --env FetchReach --epochs 10 --cycles 10 --test-episodes 50
results/run.sh her fetchpush-future 0 --env FetchPush --demos none --her-strategy future --epochs 20 --cycles 25 --test-episodes 50
