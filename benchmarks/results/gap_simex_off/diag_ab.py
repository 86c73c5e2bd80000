"""One cold diagnosis of a benchmark case with the SIMEX step on or off (one fit thread); prints
the answer, the stage times and the per-fit times as one JSON line.
Usage: python diag_ab.py CASE_DIR on|off [OUT_DIR]"""
import json
import sys
import time

t0 = time.time()
from pathlib import Path  # noqa: E402

from ddc import gap  # noqa: E402
from ddc.gap import benchmark as B  # noqa: E402

cdir, mode = Path(sys.argv[1]), sys.argv[2]
case = B.load_case(cdir)
logs = [gap.load_log(p, model=case["model"], mapping=case.get("mapping") or None) for p in case["logs"]]
d = gap.diagnose(case["model"], logs, gap.DiagnoseConfig(progress=False, fit_workers=1, simex=(mode == "on")))
if len(sys.argv) > 3:
    d.write(sys.argv[3], html=False)
out = {"case": cdir.name, "simex": mode, "best": d.best_effect, "verdict": d.data.get("verdict"),
       "wall_s": time.time() - t0, "timing": d.data.get("timing"),
       "fits_s": {r["effect"]: round(r["fit"]["time_s"], 1) for r in d.ranking if r.get("fit")},
       "ranking": [(r["effect"], r["shrink"]) for r in d.ranking[:5]]}
print(json.dumps(out))
