"""Cold diagnosis of one benchmark case with the ddc on PYTHONPATH; prints the answer and stage times."""
import json, sys, time
t0 = time.time()
from pathlib import Path
from ddc import gap
from ddc.gap import benchmark as B
cdir = Path(sys.argv[1])
case = B.load_case(cdir)
logs = [gap.load_log(p, model=case["model"], mapping=case.get("mapping") or None) for p in case["logs"]]
d = gap.diagnose(case["model"], logs, gap.DiagnoseConfig(progress=False, fit_workers=1))
out = {"case": cdir.name, "ddc": gap.__file__, "best": d.best_effect, "wall_s": time.time() - t0,
       "timing": d.data.get("timing"), "ranking": [(r["effect"], r["shrink"]) for r in d.ranking[:5]]}
print(json.dumps(out))
