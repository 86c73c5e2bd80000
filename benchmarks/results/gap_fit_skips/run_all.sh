#!/usr/bin/env bash
# the code before (d3d9382) and after each change, one process pinned to core 1 (so fit_workers = 1), one after the other
export JAX_PLATFORMS=cpu JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache_cpu PYTHONUNBUFFERED=1 PATH=/work/main/.venv/bin:$PATH
LOG=/tmp/s39local/seed39/cases/spot-39-000/log.npz
run() {  # name src effects...
  local name=$1 src=$2; shift 2
  cd $src && /usr/bin/time -f "%e s wall, %U s user" taskset -c 1 python -m ddc.gap.cli diagnose --model assets/spot.xml \
    --log $LOG --effects "$@" --no-blackbox --no-html --quiet --out /tmp/inert/$name > /tmp/inert/$name.log 2>&1
  echo "$name rc=$? $(tail -1 /tmp/inert/$name.log)" >> /tmp/inert/done
}
run act_before /tmp/wt_s39 actuator_gain actuator_bias actuator_saturation
run act_after /tmp/wt_inert actuator_gain actuator_bias actuator_saturation
run bl_before /tmp/wt_s39 backlash
run bl_after /tmp/wt_rotor backlash
