#!/usr/bin/env bash
# Does a CPU process pinned to one core slow down when XLA's intra-op pool is sized for the host?
# Two copies of one rc_car case side by side on this 2-core box, each pinned to its own core:
# A with the pool ddc leaves a one-core process (PJRT_NPROC unset: one XLA worker),
# B with PJRT_NPROC=16 (a pool the size of the device host's 16 cores). Each runs LIMIT_S seconds
# from the same empty diagnosis; the finished fits are counted in each fits_checkpoint.npz.
# Usage: bash run.sh SRC_SEED_ROOT CASE OUT [LIMIT_S]
set -u
SRC=${1:?seed root with labels.json and cases/}; CASE=${2:?case id}; OUT=${3:?out}; LIMIT=${4:-300}
for v in A B; do
  rm -rf "$OUT/$v"; mkdir -p "$OUT/$v/cases/$CASE"
  cp "$SRC/labels.json" "$OUT/$v/"; cp "$SRC/cases/$CASE/case.json" "$SRC/cases/$CASE/log.npz" "$OUT/$v/cases/$CASE/"
done
export JAX_PLATFORMS=cpu JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache_cpu} PYTHONUNBUFFERED=1
run() {  # variant core [env...]
  local v=$1 c=$2; shift 2
  env "$@" timeout "$LIMIT" taskset -c "$c" python -m benchmarks.gap_benchmark --systems rc_car \
    --seed "$(echo "$CASE" | cut -d- -f2)" --out "$OUT/$v" --only "$CASE" --no-progress > "$OUT/$v.log" 2>&1
  echo "$v rc=$?"
}
run A 0 -u PJRT_NPROC & run B 1 PJRT_NPROC=16 & wait
python - "$OUT" "$CASE" <<'PY'
import json, sys
from ddc import nn
out, case = sys.argv[1:]
res = {}
for v in "AB":
    try:  # the metadata lists the finished fits' keys
        keys = (nn.load_metadata(f"{out}/{v}/cases/{case}/diagnosis/fits_checkpoint.npz") or {}).get("keys", [])
    except OSError:  # no fit finished: no file
        keys = []
    res[v] = {"fits": len(keys), "keys": keys}
print(json.dumps(res))
PY
