#!/bin/bash
# the backlash scan's cost on the car and spot: the same log, backlash alone, scan 0 then 30
export PATH=/work/main/.venv/bin:$PATH JAX_PLATFORMS=cpu JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache_cpu
cd /work/main
sys=$1; log=$2; model=$3
for k in 0 30; do
  out=/tmp/s28/scan_${sys}_$k
  /usr/bin/time -v ddc gap diagnose --model $model --log $log --effects backlash --no-blackbox --no-html --quiet --fresh --backlash-scan $k --out $out > $out.log 2>&1
done
