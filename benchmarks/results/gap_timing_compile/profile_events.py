"""Cold diagnosis of one case with JAX's compile events summed (jax.monitoring).
Usage: JAX_COMPILATION_CACHE_DIR=<empty dir> python profile_events.py CASE_DIR OUT_DIR
(CASE_DIR from benchmarks.gap_timing._case; OUT_DIR must be new, or its fits checkpoint is resumed)."""
import os, sys, time, json, collections
t0 = time.time()
import jax, jax.monitoring as mon
dur = collections.defaultdict(float); cnt = collections.Counter()
def lis(name, secs, **kw):
    dur[name] += secs; cnt[name] += 1
mon.register_event_duration_secs_listener(lis)
from pathlib import Path
from ddc.gap import benchmark as B
case = sys.argv[1]; out = sys.argv[2]
t1 = time.time()
d = B.default_diagnose(B.load_case(case), Path(out), {"progress": False, "fit_workers": 0}, html=True)
t2 = time.time()
print("import", t1 - t0, "diagnose", t2 - t1)
for k in sorted(dur, key=lambda k: -dur[k])[:15]:
    print(f"{dur[k]:8.2f} s  {cnt[k]:5d}  {k}")
