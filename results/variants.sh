# Sourced by the results scripts. variant_flags VARIANT: the oe.py flags of a method variant, in $flags.
variant_flags() {
  case $1 in
    oe) flags="" ;;
    her) flags="--demos none" ;;
    no-bc) flags="--no-bc --no-qfilter" ;;
    no-qfilter) flags="--no-qfilter" ;;
    no-resets) flags="--no-resets" ;;
    bc-only) flags="--bc-only" ;;
    qfilter-margin1) flags="--qfilter-margin 1" ;;     # beyond the paper: the noise-aware Q-filter
    *) echo "unknown variant $1" >&2; exit 2 ;;
  esac
}

# run_seeds GROUP VARIANT "COMMON FLAGS" SEED... [-- the variant's flags]: one results/run.sh run per seed,
# the common flags (the task: env, demos, budget) followed by the variant's.
run_seeds() {
  local group=$1 variant=$2 common=$3 seed seeds=()
  shift 3
  while [ $# -gt 0 ] && [ "$1" != "--" ]; do seeds+=("$1"); shift; done
  [ $# -gt 0 ] && shift
  for seed in "${seeds[@]}"; do
    results/run.sh "$group" "$variant" "$seed" $common "$@"
  done
}

# run_variant GROUP "TASK FLAGS" VARIANT SEED...: run_seeds with the flags of a named method variant.
run_variant() {
  [ $# -ge 4 ] || { echo "usage: $0 VARIANT SEED..." >&2; exit 2; }
  local group=$1 task=$2 variant=$3
  shift 3
  variant_flags "$variant"
  run_seeds "$group" "$variant" "$task" "$@" -- $flags
}
