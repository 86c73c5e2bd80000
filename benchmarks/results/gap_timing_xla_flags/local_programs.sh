#!/usr/bin/env bash
# The three simulator programs (../gap_timing_compile/programs.py: first call = trace + compile + run,
# then a second call) under XLA:CPU flag sets, one fresh process each, one after the other on this box,
# the configurations interleaved per system (and the default repeated last) so the box's drift shows.
# Usage: bash local_programs.sh CASES_ROOT OUTDIR   (CASES_ROOT/cases/<system>-0-000 from benchmarks.gap_timing._case)
set -u
ROOT=${1:?cases root}; O=${2:?out dir}; mkdir -p $O
here=$(cd "$(dirname "$0")" && pwd)
declare -A F=([default]="" [fast]="--xla_cpu_opt_preset=CPU_OPT_PRESET_FAST_COMPILE"
              [o1]="--xla_backend_optimization_level=1" [o2]="--xla_backend_optimization_level=2")
for sys in ${SYSTEMS:-pendulum cartpole arm}; do
  for cfg in ${CONFIGS:-default fast o1 o2 default}; do
    t0=$(date +%s.%N)
    XLA_FLAGS="${F[$cfg]}" python3 "$here/../gap_timing_compile/programs.py" $ROOT/cases/$sys-0-000 $O/${sys}_${cfg}_$(date +%H%M%S).npz \
      > $O/${sys}_${cfg}.last 2>&1
    echo "$(date +%T) $sys $cfg wall $(echo "$(date +%s.%N) - $t0" | bc) $(tail -1 $O/${sys}_${cfg}.last)" | tee -a $O/programs.log
  done
done
