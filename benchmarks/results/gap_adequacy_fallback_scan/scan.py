"""Stored diagnoses answered "unexplained" by the adequacy rule on the top-scored candidate while another
significant single candidate is adequate (median held-out window error <= 5 noise floors).

    python benchmarks/results/gap_adequacy_fallback_scan/scan.py > scan.txt   (from the repository root)
"""
import glob
import json
import tarfile

hits, n = [], 0
for tg in sorted(glob.glob("benchmarks/results/gap_benchmark*/diagnoses*.tgz")):
    seed_dir = tg.rsplit("/", 1)[0]
    try:
        labels = json.load(open(f"{seed_dir}/labels.json"))
    except OSError:
        labels = {}
    with tarfile.open(tg) as t:
        for m in t:
            if not m.name.endswith("diagnosis.json"):
                continue
            d = json.load(t.extractfile(m))
            n += 1
            if d.get("best_effect") != "unexplained" or "part of the gap" not in d.get("decision", {}).get("reason", ""):
                continue
            top = d["decision"].get("partial") or {}
            alt = [r for r in d["ranking"] if r.get("status") == "fitted" and r.get("significant") and "+" not in r["effect"]
                   and r["effect"] != top.get("effect") and (r.get("residual_ratio") or 99) <= 5]
            if alt:
                case = m.name.split("/")[1]
                lab = labels.get(case, {})
                hits.append((seed_dir.rsplit("/", 1)[-1], case, lab.get("kind"), [e["name"] for e in lab.get("effects", [])],
                             top.get("effect"), round(top.get("residual_ratio", float("nan")), 2),
                             [(a["effect"], round(a["shrink"], 3), round(a["residual_ratio"], 2)) for a in alt[:3]]))
print(f"{n} stored diagnoses read; {len(hits)} answered 'unexplained' by adequacy with an adequate significant single:")
print("(folder, case, kind, truth, inadequate top candidate, its residual ratio, adequate alternatives (effect, shrink, ratio))")
for h in hits:
    print(h)
