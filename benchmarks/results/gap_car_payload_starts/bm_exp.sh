#!/bin/bash
export PATH=/work/main/.venv/bin:$PATH JAX_PLATFORMS=cpu JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache_cpu
case=$1
cd /tmp/wt_bm
/usr/bin/time -f "%e s" python -c "import sys; from ddc.cli import main; sys.exit(main(sys.argv[1:]))" gap diagnose --model assets/rc_car.xml --log /tmp/s28/car34/cases/$case/log.npz --map /tmp/s28/carmap.toml --effects body_mass armature actuator_gain --no-blackbox --no-html --quiet --fresh --out /tmp/s28/bm_$case > /tmp/s28/bm_$case.log 2>&1
