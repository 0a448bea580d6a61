#!/usr/bin/env bash
# One learning run for a results folder:  results/run.sh GROUP VARIANT SEED [oe.py flags...]
# Trains in $OE_RUNS/GROUP/VARIANT-sSEED (default OE_RUNS: ./runs; resuming its checkpoint if there is
# one; point OE_RUNS at a folder that outlives the checkout, e.g. ~/oe-runs), then copies the
# curve to results/GROUP/VARIANT/seedSEED.csv and writes beside it seedSEED.txt: the command, the
# commit, the machine and the wall time (and a lost: line for each earlier try whose checkpoint went
# missing in flight). The code runs from a snapshot of commit $OE_COMMIT
# (default: HEAD), so that edits made while a queue of runs is going cannot change waiting runs.
# $LAUNCH starts oe.py (default: python); for data-parallel workers, for example
#   LAUNCH="python -m torch.distributed.run --standalone --nproc_per_node=2"
set -eu
launch=${LAUNCH:-python}
group=$1 variant=$2 seed=$3; shift 3
repo=$(pwd)
commit=${OE_COMMIT:-$(git rev-parse --short HEAD)}
snap=/tmp/oe-snapshot-$commit
# made in a folder of its own and renamed into place, so that runs started at once never see it half written
if [ ! -d "$snap" ]; then
  part=$(mktemp -d "$snap.XXXXXX")
  git archive "$commit" | tar -x -C "$part"
  mv -T "$part" "$snap" 2>/dev/null || rm -rf "$part"    # another run's rename came first: use that one
fi
dir=${OE_RUNS:-$repo/runs}/$group/$variant-s$seed
out=$repo/results/$group/$variant
mkdir -p "$out"
cmd="$launch oe.py $* --seed $seed --no-progress"
start=$(date -u +%FT%TZ); t0=$(date +%s)
# a resume runs to the --epochs the command asks for (so a finished run can be extended)
epochs=$(printf '%s\n' "$@" | grep -A1 -x -- --epochs | tail -n +2 | head -1)
# a run already trained that far is left alone: its seed file keeps the start and wall time of the
# invocations that trained it (progress.csv is never ahead of the checkpoint: oe.py writes it second)
if [ -n "$epochs" ] && [ -f "$dir/checkpoint.pt" ] && [ -f "$dir/progress.csv" ]; then
  trained=$(tail -n 1 "$dir/progress.csv" | cut -d, -f1)
  if [ "$trained" -ge "$epochs" ] 2>/dev/null; then
    echo "$dir is trained to epoch $trained of $epochs: nothing to do"; exit 0
  fi
fi
cpuinfo() { sed -n "s/^$1[[:space:]]*: //p" /proc/cpuinfo | head -1; }
machine="$(uname -n), $(nproc) cores, $(cpuinfo 'model name') (cpu family $(cpuinfo 'cpu family'), model $(cpuinfo model)), python $(python -c 'import platform; print(platform.python_version())'), torch threads 1, native bf16 matmuls: $(cd "$snap" && python -c 'import hardware; print(hardware.native_bf16_matmuls())')"
# a resumed run's seed file keeps its first start and lists every resume (the machine line is this one's)
history="started: $start"
recorded() { sed -n "s/^$1: *//p" "$out/seed$seed.txt" | head -1; }   # a field of the existing seed file
if [ -f "$dir/checkpoint.pt" ] && [ -f "$out/seed$seed.txt" ]; then
  first=$(recorded started)
  history="started: ${first:-$start}"
  earlier=$(sed -n '/^\(lost\|resumed\): /p' "$out/seed$seed.txt")
  [ -z "$earlier" ] || history="$history"$'\n'"$earlier"
  history="$history"$'\n'"resumed: $start"
elif [ -f "$out/seed$seed.txt" ] && grep -q '^wall: *IN FLIGHT' "$out/seed$seed.txt"; then
  # a run that was in flight and whose checkpoint is gone (a machine lost between sessions) trains again
  # from the start; its seed file says so, with how far the lost one had come
  lost_steps=$(tail -n 1 "$out/seed$seed.csv" 2>/dev/null | cut -d, -f2)
  earlier=$(sed -n '/^lost: /p' "$out/seed$seed.txt")
  [ -z "$earlier" ] || history="$history"$'\n'"$earlier"
  history="$history"$'\n'"lost:    the run started $(recorded started) (commit $(recorded commit)) lost its checkpoint at ${lost_steps:-?} env steps; trained again from the start"
fi
seed_file() {  # the curve so far and how it was made; $1: the wall line
  [ -f "$dir/progress.csv" ] || return 0
  cp "$dir/progress.csv" "$out/seed$seed.csv.tmp" && mv "$out/seed$seed.csv.tmp" "$out/seed$seed.csv"
  cat > "$out/seed$seed.txt.tmp" <<INFO
command: $cmd
commit:  $commit
machine: $machine
$history
wall:    $1
INFO
  mv "$out/seed$seed.txt.tmp" "$out/seed$seed.txt"
}
# while it trains, the curve is copied every minute ($OE_COPY_EVERY seconds), so that a session that
# ends mid-run still leaves the curve so far in results/ (marked IN FLIGHT) to commit
( while sleep "${OE_COPY_EVERY:-60}"; do
    seed_file "IN FLIGHT since $start, $(( $(date +%s) - t0 )) s so far; resume with the same command"
  done ) &
copier=$!
# the exit status is oe.py's, so that a queue of seeds goes on after a finished run and stops after a
# failed one: the trap's kill of a copier already stopped fails, and under set -e would exit 1
trap 'status=$?; kill $copier 2>/dev/null || true; exit $status' EXIT
if [ -f "$dir/checkpoint.pt" ]; then
  (cd "$snap" && $launch oe.py --resume "$dir" ${epochs:+--epochs "$epochs"} --no-progress)
else
  (cd "$snap" && $launch oe.py "$@" --seed "$seed" --run-dir "$dir" --no-progress)
fi
kill $copier 2>/dev/null || true
seed_file "$(( $(date +%s) - t0 )) s (this invocation; see wall_s in the CSV for the run's training time)"
