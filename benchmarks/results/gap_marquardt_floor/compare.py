"""Seed 32 at 0cb4705 against 4ba725b (the Coulomb box plus the Marquardt floor), all 60 cases.

Usage: python compare.py OLD_ROOT NEW_ROOT LABELS (roots hold cases/<id>/diagnosis/diagnosis.json:
../gap_benchmark_seed32/diagnoses.tgz and seed32_floor_diagnoses.tgz unpacked)."""
import json
import sys

old_root, new_root, labels = sys.argv[1:4]
L = json.load(open(labels))


def get(root, cid):
    d = json.load(open(f"{root}/cases/{cid}/diagnosis/diagnosis.json"))
    return d["best_effect"], {x["effect"]: x.get("shrink") or 0.0 for x in d["ranking"]}


print("| case | truth | answer at 0cb4705 | answer at 4ba725b | largest shrink change (candidate: old → new) |")
print("| --- | --- | --- | --- | --- |")
n = diff = 0
for cid in sorted(L):
    (a, ra), (b, rb) = get(old_root, cid), get(new_root, cid)
    e = max(ra, key=lambda k: abs(ra[k] - rb.get(k, ra[k])))
    truth = "+".join(x["name"] for x in L[cid]["effects"]) or "none"
    n += 1
    diff += a != b
    print(f"| {cid} | {truth} | {a} | {b}{' **differs**' if a != b else ''} | {e}: {100 * ra[e]:.1f} → {100 * rb.get(e, ra[e]):.1f} % |")
print(f"\n{diff} of {n} answers differ.")
