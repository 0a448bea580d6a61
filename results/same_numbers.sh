#!/usr/bin/env bash
# Does a change keep every number? Seeded short runs of both commits, their progress.csv compared
# (timing columns aside):  results/same_numbers.sh OLD_COMMIT NEW_COMMIT
# The runs: the paper's method on FetchPickAndPlace (fp32, and bf16 with --qfilter-margin 1), HER alone
# on FetchPush, DQN + HER on BitFlip, an epoch of FetchStack2, BC alone, and two torchrun workers.
set -eu
repo=$(pwd)
for commit in "$1" "$2"; do
  snap=/tmp/same-numbers-$commit out=/tmp/same-numbers-$commit/runs
  [ -d "$snap" ] || { mkdir -p "$snap"; git archive "$commit" | tar -x -C "$snap"; }
  [ -f "$out/done" ] && continue
  rm -rf "$out"; mkdir -p "$out"
  common="--no-progress --test-episodes 2 --seed 3"
  (cd "$snap"
   python oe.py --env FetchPickAndPlace --epochs 2 --cycles 3 $common --run-dir $out/pick
   python oe.py --env FetchPickAndPlace --epochs 1 --cycles 2 --precision bf16 --qfilter-margin 1 $common --run-dir $out/pick-bf16
   python oe.py --env FetchPush --demos none --epochs 2 --cycles 3 $common --run-dir $out/her
   python oe.py --env BitFlip --n-bits 8 --epochs 3 --cycles 5 --no-progress --test-episodes 4 --seed 3 --run-dir $out/bitflip
   python oe.py --env FetchStack2 --epochs 1 --cycles 3 $common --run-dir $out/stack2
   python oe.py --env FetchPickAndPlace --bc-only --epochs 1 --cycles 3 $common --run-dir $out/bc
   python -m torch.distributed.run --standalone --nproc_per_node=2 oe.py --env FetchPickAndPlace --epochs 1 --cycles 2 \
     $common --run-dir $out/pick-2workers) > "$out.log" 2>&1
  touch "$out/done"
done
python - "/tmp/same-numbers-$1/runs" "/tmp/same-numbers-$2/runs" <<'PY'
import csv, os, sys
def rows(p):
    with open(p) as f:
        return [{k: v for k, v in r.items() if k not in ("wall_s", "env_steps_per_s")} for r in csv.DictReader(f)]
old, new = sys.argv[1:]
same = True
for name in sorted(d for d in os.listdir(old) if os.path.isdir(os.path.join(old, d))):
    a, b = rows(os.path.join(old, name, "progress.csv")), rows(os.path.join(new, name, "progress.csv"))
    # a column that only one side logs (one added or retired) is named, and the others compared
    only = sorted(set(a[0]) ^ set(b[0])) if a and b else []
    common = set(a[0]) & set(b[0]) if a and b else set()
    a, b = ([{k: r[k] for k in common} for r in rows_] for rows_ in (a, b))
    print(f"{name}: {len(a)} epochs, {'identical' if a == b else 'DIFFERENT'}"
          + (f" (columns on one side only: {', '.join(only)})" if only else ""))
    same &= a == b
sys.exit(0 if same else 1)
PY
