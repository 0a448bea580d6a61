# Sourced by the results scripts: the oe.py flags of each method variant, in $flags.
variant_flags() {
  case $1 in
    oe) flags="" ;;
    her) flags="--demos none" ;;
    no-bc) flags="--no-bc --no-qfilter" ;;
    no-qfilter) flags="--no-qfilter" ;;
    no-resets) flags="--no-resets" ;;
    bc-only) flags="--bc-only" ;;
    *) echo "unknown variant $1" >&2; exit 2 ;;
  esac
}
