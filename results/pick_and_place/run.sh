#!/usr/bin/env bash
# FetchPickAndPlace: the paper's method, HER alone and the three ablations, seeds 0 1 2.
# Each run: 100 epochs of 10 cycles (2 episodes, 40 optimisation steps each) = 100k env steps,
# 50 deterministic test episodes after every epoch. Usage: results/pick_and_place/run.sh VARIANT SEED...
set -eu
# Runs use a snapshot of the code at commit $OE_COMMIT (default: HEAD), so that edits made while a
# queue of runs is going cannot change the runs still waiting in it.
repo=$(pwd)
commit=${OE_COMMIT:-$(git rev-parse --short HEAD)}
snap=/tmp/oe-snapshot-$commit
[ -d "$snap" ] || { mkdir -p "$snap"; git archive "$commit" | tar -x -C "$snap"; }
variant=$1; shift
. "$(dirname "$0")/../variants.sh"
variant_flags "$variant"
for seed in "$@"; do
  dir=$repo/runs/pick_and_place/$variant-s$seed
  if [ -f "$dir/checkpoint.pt" ]; then resume="--resume $dir"; else resume=""; fi
  echo "commit $commit  machine $(uname -n) $(nproc) cores  started $(date -u +%FT%TZ)"
  if [ -n "$resume" ]; then
    (cd "$snap" && python oe.py $resume --no-progress)
  else
    (cd "$snap" && python oe.py --env FetchPickAndPlace $flags --epochs 100 --cycles 10 --test-episodes 50 \
      --seed "$seed" --run-dir "$dir" --no-progress)
  fi
  mkdir -p "$repo/results/pick_and_place/$variant"
  cp "$dir/progress.csv" "$repo/results/pick_and_place/$variant/seed$seed.csv"
  echo "finished $(date -u +%FT%TZ)"
done
