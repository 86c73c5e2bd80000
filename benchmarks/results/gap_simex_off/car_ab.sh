#!/usr/bin/env bash
# Each case of the list both ways side by side, SIMEX on on core 0 and off on core 1, each with an
# empty JAX compilation cache (a cold run); the cases one after another.
# Usage: bash car_ab.sh OUT CASE_DIR [CASE_DIR ...]   -> OUT/<case>_<on|off>.json, OUT/<case>_<on|off>/diagnosis.json
set -u
OUT=${1:?out}; shift
HERE=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$OUT"
export JAX_PLATFORMS=cpu PYTHONUNBUFFERED=1
for c in "$@"; do
  n=$(basename "$c")
  caches=()
  for m in on off; do
    core=$([ $m = on ] && echo 0 || echo 1)
    cache=$(mktemp -d)
    caches+=("$cache")
    JAX_COMPILATION_CACHE_DIR=$cache taskset -c $core python "$HERE/diag_ab.py" "$c" $m "$OUT/${n}_$m" \
      > "$OUT/${n}_$m.json" 2> "$OUT/${n}_$m.err" &
  done
  wait
  rm -rf "${caches[@]}"
  echo "$(date -u +%T) $n done"
done
