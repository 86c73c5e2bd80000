#!/usr/bin/env bash
# Cold full-library diagnoses (benchmarks.gap_timing, 60 s logs, seed 0's first single case) under
# several XLA:CPU flag sets, side by side on the device machine's host CPUs, two pinned cores per run
# (the target machine has two). Every run of one wave starts at once, so they share the host's
# load. Usage on the device machine (carry .whl):
#   DEADLINE_S=300 SYSTEMS="pendulum cartpole" CONFIGS="default=default fast=--xla_cpu_opt_preset=CPU_OPT_PRESET_FAST_COMPILE" \
#     bash benchmarks/results/gap_timing_xla_flags/device_flags.sh WAVE
# CONFIGS: name=flags, flags joined by '+' ("default" for none). -> $OUT/WAVE.tgz, $OUT/WAVE_<name>_<system>.log
set -u
WAVE=${1:?wave name}
[ -d /tmp/site ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl || exit 1
export PYTHONPATH=$PWD:/tmp/site PYTHONUNBUFFERED=1 JAX_PLATFORMS=cpu
{ nproc; lscpu | grep -E "Model name|Thread|Core|Socket"; } > $OUT/machine.txt
end=$(( SECONDS + ${DEADLINE_S:-300} ))
R=/tmp/flags/$WAVE; mkdir -p $R
core=${CORE0:-0}
for sys in $SYSTEMS; do for cfg in $CONFIGS; do
  name=${cfg%%=*}; fl=${cfg#*=}; [ "$fl" = default ] && fl=""
  XLA_FLAGS="${fl//+/ }" setsid taskset -c $core,$(( core + 1 )) timeout $(( end - SECONDS - 15 )) \
    python3 -m benchmarks.gap_timing --systems $sys --cache cold --out $R/${name}_$sys > $OUT/${WAVE}_${name}_$sys.log 2>&1 &
  core=$(( (core + 2) % $(nproc) ))
done; done
wait
cd $R && find . -name 'results.*' -o -name diagnosis.json -o -name 'diagnose_*.log' | tar czf $OUT/$WAVE.tgz -T -
grep -H "\[gap_timing\].*s (rc" $OUT/${WAVE}_*.log
