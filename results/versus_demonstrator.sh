#!/usr/bin/env bash
# The final policies of a results group against the demonstrator that made their demonstrations:
# success rate and median steps to first success, each policy on 200 test episodes (`oe.py --play`),
# the demonstrator on its own demo file (`demos.py --describe`; same env, same reset distribution).
# Usage: results/versus_demonstrator.sh GROUP ENV DEMO_FILE [RUN...]   -> results/GROUP/versus_demonstrator.md
# (RUN: run folders to play, e.g. oe-s1; default: every run of the group that has a checkpoint)
# (needs the runs' checkpoints in $OE_RUNS/GROUP/, default runs/GROUP/, which are not committed).
# OE_PLAY_SEED=999 plays env seeds no run trained on (the campaign's plays; the groups made before it
# used the default); OE_PLAY_TARGET=1 plays each run's target (Polyak-averaged) policy instead.
set -eu
group=$1 env=$2 demos=$3; shift 3
runs=${OE_RUNS:-runs}
if [ $# -gt 0 ]; then dirs=(); for r in "$@"; do dirs+=("$runs/$group/$r/"); done
else dirs=("$runs"/$group/*/); fi
play_flags="${OE_PLAY_SEED:+--seed $OE_PLAY_SEED} ${OE_PLAY_TARGET:+--target-policy}"
out=results/$group/versus_demonstrator${OE_PLAY_TARGET:+_target}.md
# From cli.success_text's sentence only: --play on FetchStack prints a second line (blocks in place).
median_steps() { sed -nE 's/.*steps to success ([0-9.]+|none).*/\1/p'; }
# rows of an earlier play whose run's checkpoint is gone now (a machine lost between sessions) are kept
earlier=$(grep '^| ' "$out" 2>/dev/null | tail -n +2 | grep -v '^| demonstrator' || true)
played=()
{
  echo "| policy | success (200 test episodes) | median steps to success |"
  echo "|---|---:|---:|"
  d=$(python demos.py --env "$env" --describe "$demos" 2>/dev/null)
  echo "| demonstrator ($(basename "$demos")) | $(echo "$d" | sed -nE 's/.*success ([0-9.]+) over ([0-9]+) episodes.*/\1 (its \2 episodes)/p') | $(echo "$d" | median_steps) |"
  for dir in "${dirs[@]}"; do
    [ -f "$dir/checkpoint.pt" ] || continue
    p=$(python oe.py --play "$dir" --test-episodes 200 $play_flags 2>/dev/null)
    name="$(basename "$dir")${OE_PLAY_TARGET:+, target policy}"
    played+=("| $name |")
    echo "| $name | $(echo "$p" | sed -nE 's/.*success ([0-9.]+) over.*/\1/p') | $(echo "$p" | median_steps) |"
  done
  while IFS= read -r row; do
    [ -n "$row" ] || continue
    for seen in "${played[@]}"; do [[ "$row" == "$seen"* ]] && continue 2; done
    echo "$row"
  done <<< "$earlier"
} > "$out.tmp"
mv "$out.tmp" "$out"
cat "$out"
