#!/usr/bin/env bash
# Withheld-effect benchmark cases of several seeds on one many-core CPU host (the device machine's
# host CPUs, or a workstation): generate every seed's logs, then diagnose the cases one process per
# core (xargs slots pinned with taskset, so XLA does not oversubscribe the cores). Resumable: a case
# with a prediction is skipped by benchmarks.gap_benchmark itself.
# Usage: GAP_SYSTEMS=pendulum,cartpole,arm GAP_SEEDS="0 1 2" GAP_PROCS=15 bash scripts/gap_cases.sh ROOT
#   GAP_ONLY=id,id,... restricts the cases and gives their priority order (all of the seeds' cases, sorted,
#   otherwise; an id no seed has is an error); GAP_CPP cores per process (1); GAP_CORE0 first core (0), so
#   that two runs side by side use disjoint cores; GAP_DURATION log length [s] (default: the system's);
#   GAP_DIAG_SET="field=value ..." DiagnoseConfig fields for the diagnoses (--diagnose-set);
#   GAP_RESUME_ANY_VERSION=1 resumes a case's fits checkpoint written under other library versions (another
#   machine's, e.g. the device image's JAX; --resume-any-version).
#   -> ROOT/seed<k>/ (labels.json, cases/, predictions/), ROOT/jobs.log
set -u
ROOT=${1:?output root}
SYS=${GAP_SYSTEMS:-pendulum,cartpole,arm}
SEEDS=${GAP_SEEDS:-0}
CPP=${GAP_CPP:-1}
CORE0=${GAP_CORE0:-0}
DUR=${GAP_DURATION:-}
DSET=""
for kv in ${GAP_DIAG_SET:-}; do DSET="$DSET --diagnose-set $kv"; done
[ -n "${GAP_RESUME_ANY_VERSION:-}" ] && DSET="$DSET --resume-any-version"
PROCS=${GAP_PROCS:-$(( ($(nproc) - CORE0) / CPP ))}
mkdir -p "$ROOT"
export JAX_PLATFORMS=cpu JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache_cpu} PYTHONUNBUFFERED=1
# the seeds' logs are generated side by side, one process per slot (a seed of arm cases takes ~14 s here)
export SYS DUR ROOT
printf '%s\n' $SEEDS | xargs -P "$PROCS" -I{} bash -c 'python3 -m benchmarks.gap_benchmark --systems "$SYS" --seed {} \
    --generate-only --out "$ROOT/seed{}" --no-progress ${DUR:+--duration "$DUR"} > "$ROOT/gen{}.log" 2>&1 \
    || { echo "generation of seed {} failed"; tail -n 5 "$ROOT/gen{}.log"; exit 255; }' || exit 1
# one job per (seed, case), round-robin over seeds so that every seed advances together
GAP_ONLY=${GAP_ONLY:-} python3 - "$ROOT" $SEEDS > "$ROOT/jobs.txt" <<'EOF' || exit 1
import json, os, sys
root, seeds = sys.argv[1], sys.argv[2:]
only = list(filter(None, os.environ["GAP_ONLY"].split(",")))
labels = {s: set(json.load(open(f"{root}/seed{s}/labels.json"))) for s in seeds}
unknown = [i for i in only if not any(i in v for v in labels.values())]
if unknown:
    sys.exit(f"GAP_ONLY names cases no seed has: {unknown}")
ids = {s: [i for i in only if i in v] if only else sorted(v) for s, v in labels.items()}
for i in range(max(len(v) for v in ids.values())):
    for s in seeds:
        if i < len(ids[s]):
            print(s, ids[s][i])
EOF
[ -s "$ROOT/jobs.txt" ] || { echo "no jobs"; exit 1; }
echo "$(wc -l < "$ROOT/jobs.txt") jobs on $PROCS processes"
xargs -P "$PROCS" -L 1 --process-slot-var=SLOT bash -c \
  'a=$(( ('"$CORE0"' + SLOT * '"$CPP"') % $(nproc) )); taskset -c $a-$(( a + '"$CPP"' - 1 )) python3 -m benchmarks.gap_benchmark --systems '"$SYS"' --seed "$0" \
     --out '"$ROOT"'/seed"$0" --only "$1" --no-progress '"$DSET"' > '"$ROOT"'/seed"$0"/"$1".log 2>&1; rc=$?; echo "$(date +%T) $0 $1 rc=$rc"' \
  < "$ROOT/jobs.txt" >> "$ROOT/jobs.log" 2>&1
echo "done: $(wc -l < "$ROOT/jobs.log") jobs"
