import json, sys, glob, collections
from pathlib import Path
import numpy as np
sys.path.insert(0, str(Path(__file__).resolve().parent))
from carstats import stats
from ddc.gap.benchmark import detectability
root = sys.argv[1]; seeds = sys.argv[2].split(",")
res = {}
for exc in ("car", "car_drift"):
    per = collections.defaultdict(list); st = collections.defaultdict(list)
    for s in seeds:
        lab = json.load(open(f"{root}/{exc}_{s}/labels.json"))
        det = detectability(lab)
        for cid, L in lab.items():
            k = L["kind"]; name = L["effects"][0]["name"] if L["effects"] else "none"
            key = name if k == "single" else k
            per[key].append(det.get(cid, np.nan))
            for a, b in stats(f"{root}/{exc}_{s}/cases/{cid}/log.npz").items(): st[a].append(b)
    res[exc] = per
    print(exc, {a: round(float(np.mean(b)), 3) for a, b in st.items()})
print(f"{'effect':26s} n  | med det car / drift | frac>=2 car / drift | frac>=3")
for k in sorted(res["car"]):
    a, b = np.array(res["car"][k]), np.array(res["car_drift"][k])
    print(f"{k:26s} {len(a):2d} | {np.median(a):6.2f} {np.median(b):6.2f} | {np.mean(a>=2):.2f} {np.mean(b>=2):.2f} | {np.mean(a>=3):.2f} {np.mean(b>=3):.2f}")
