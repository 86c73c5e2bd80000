"""Restricted diagnoses (the drive-inertia aliases) of one pilot case: which of body_mass, armature,
actuator_gain, com_offset fits best under each excitation. Not a benchmark result."""
import json, sys, time
from pathlib import Path
from ddc import gap
from ddc.gap.benchmark import load_case
root, exc, cid = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
seed = cid.split("-")[1]
cdir = root / f"{exc}_{seed}" / "cases" / cid
case = load_case(cdir)
model = case["model"]
logs = [gap.load_log(p, model=model, mapping=case.get("mapping") or None) for p in case["logs"]]
cfg = gap.DiagnoseConfig(progress=False, fit_workers=1,
                         effects=("body_mass", "armature", "actuator_gain", "com_offset"))
t0 = time.time()
d = gap.diagnose(model, logs, cfg)
out = {"case": cid, "exc": exc, "best": d.best_effect, "wall_s": time.time() - t0,
       "ranking": [{k: r.get(k) for k in ("effect", "shrink", "gap_after", "score")} for r in d.ranking]}
print(json.dumps(out), flush=True)
