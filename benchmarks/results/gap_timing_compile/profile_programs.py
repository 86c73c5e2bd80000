"""Cold diagnosis of one case with the XLA compile time of each jitted program (jax_log_compiles).
Usage: JAX_COMPILATION_CACHE_DIR=<empty dir> python profile_programs.py CASE_DIR OUT_DIR (OUT_DIR new)."""
import os, sys, time, re, logging, collections
t0 = time.time()
import jax
jax.config.update("jax_log_compiles", True)
recs = []
class H(logging.Handler):
    def emit(self, r):
        m = r.getMessage()
        mm = re.search(r"Finished XLA compilation of (.*?) in ([0-9.e-]+) sec", m)
        if mm: recs.append(("xla", mm.group(1), float(mm.group(2))))
        mm = re.search(r"Finished tracing \+ transforming (.*?) for pjit in ([0-9.e-]+) sec", m)
        if mm: recs.append(("trace", mm.group(1), float(mm.group(2))))
h = H(); logging.getLogger("jax").addHandler(h); logging.getLogger("jax").setLevel(logging.DEBUG)
for n in ("jax._src.interpreters.pxla", "jax._src.dispatch", "jax._src.stages", "jax._src.pjit"):
    logging.getLogger(n).propagate = True
from pathlib import Path
from ddc.gap import benchmark as B
t1 = time.time()
d = B.default_diagnose(B.load_case(sys.argv[1]), Path(sys.argv[2]), {"progress": False, "fit_workers": 0}, html=True)
print("import", t1 - t0, "diagnose", time.time() - t1, "best", d.data["best_effect"] if hasattr(d, "data") else d)
agg = collections.defaultdict(lambda: [0, 0.0])
for kind, f, s in recs:
    agg[(kind, f)][0] += 1; agg[(kind, f)][1] += s
for k, (n, s) in sorted(agg.items(), key=lambda kv: -kv[1][1])[:25]:
    print(f"{s:7.2f} s {n:3d}  {k[0]:5s} {k[1]}")
print("total xla", sum(s for k, f, s in recs if k == "xla"), "trace", sum(s for k, f, s in recs if k == "trace"))
