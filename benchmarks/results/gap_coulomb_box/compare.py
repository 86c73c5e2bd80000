"""Seed 32's cartpole and arm answers at 0cb4705 (old Coulomb box) against 76ebac3 (the fix).

Usage: python compare.py OLD_ROOT NEW_ROOT LABELS  (each root holds cases/<id>/diagnosis/diagnosis.json,
e.g. ../gap_benchmark_seed32/diagnoses.tgz and seed32_fix_diagnoses.tgz unpacked; LABELS: labels.json)."""
import json
import sys

old_root, new_root, labels = sys.argv[1:4]
L = json.load(open(labels))


def answer(root, cid):
    d = json.load(open(f"{root}/cases/{cid}/diagnosis/diagnosis.json"))
    r = {x["effect"]: x for x in d["ranking"]}
    box = {k.split("[")[1][:-1]: v[1] for k, v in d["priors"].items() if k.startswith("joint_coulomb_friction")}
    return d["best_effect"], r, box


print("| case | truth | answer at 0cb4705 | answer at 76ebac3 | Coulomb box top, old → new | largest shrink change |")
print("| --- | --- | --- | --- | --- | --- |")
n = diff = 0
for cid in sorted(L):
    if cid.startswith("pendulum"):
        continue
    (a, ra, ba), (b, rb, bb) = answer(old_root, cid), answer(new_root, cid)
    truth = "+".join(e["name"] for e in L[cid]["effects"]) or "none"
    ch = max(abs((ra[e].get("shrink") or 0) - (rb.get(e, ra[e]).get("shrink") or 0)) for e in ra)
    boxes = ", ".join(f"{j} {ba[j]:.3g} → {bb[j]:.3g}" for j in ba)
    n += 1
    diff += a != b
    print(f"| {cid} | {truth} | {a} | {b}{' **differs**' if a != b else ''} | {boxes} | {100 * ch:.2f} pt |")
print(f"\n{diff} of {n} answers differ.")
