#!/usr/bin/env bash
# Cold full diagnoses (benchmarks.gap_timing --cache cold, 60 s logs) of the code before and after,
# one at a time on this box, alternating per system (ABBA on the pendulum at the end) so the box's
# drift falls on both. Usage: bash local_ab.sh OLD_TREE NEW_TREE OUT
set -u
OLD=${1:?}; NEW=${2:?}; O=${3:?}; mkdir -p $O
run() {  # tree label system
  (cd $1 && JAX_PLATFORMS=cpu python3 -m benchmarks.gap_timing --systems $3 --cache cold --out $O/$2_$3_$(date +%H%M%S) 2>&1 \
     | grep "s (rc" | sed "s/^/$(date +%T) $2 /") | tee -a $O/ab.log
}
for s in ${SYSTEMS:-pendulum cartpole arm}; do run $OLD old $s; run $NEW new $s; done
run $NEW new pendulum; run $OLD old pendulum
