"""Pair the car pilot's 60 s answers with the stored 15 s ones (see PROTOCOL.md).

usage: python compare.py ROOT   (ROOT: the pilot's seed folder, with labels.json and cases/)
Writes paired.md here. The 15 s answers are those of ../gap_focus_default/sweep.json ("on": the
stored fits of ../gap_benchmark_seed34_rc_car/ re-derived with the focused test, the default since
ba6a910). The last column re-derives each 60 s diagnosis with the stability check as a caution
(stability_decides=False): for reading only, not the pilot's answer.
"""
import glob
import json
import sys
from pathlib import Path

from ddc import gap

HERE = Path(__file__).resolve().parent
root = Path(sys.argv[1])
labels = json.loads((root / "labels.json").read_text())
s15 = {r["case"]: r for r in json.loads((HERE.parent / "gap_focus_default" / "sweep.json").read_text())
       if r["folder"] == "gap_benchmark_seed34_rc_car"}


def truth(cid):
    eff = labels[cid]["effects"]
    return "+".join(e["name"] for e in eff) if eff else "none"


def kind(cid):
    eff = labels[cid]["effects"]
    if not eff:
        return "none"
    if not all(e["in_library"] for e in eff):
        return "not-in-library"
    return "single" if len(eff) == 1 else "double"


def right(cid, ans):
    k, t = kind(cid), truth(cid)
    if k == "not-in-library":
        return ans in ("none", "unexplained")  # no false attribution
    if k == "double":
        return set(ans.split("+")) == set(t.split("+"))
    return ans == t


rows, tally = [], {}
for f in sorted(glob.glob(str(root / "cases" / "*" / "diagnosis" / "diagnosis.json"))):
    d = Path(f).parent
    cid = d.parent.name
    data = json.loads(Path(f).read_text())
    a60 = data["best_effect"]
    a15 = s15[cid]["on"]
    caution = gap.redecide(d, stability_decides=False)["best_effect"]
    own = next((r for r in data["ranking"] if r["effect"] == truth(cid)), None)
    own_s = f"{own['shrink']:.1%}" if own and own.get("shrink") is not None else "–"
    gap_floor = data["how_far"]["gap_before_over_floor"]
    rows.append(f"| {cid} | {truth(cid)} | {kind(cid)} | {a15} | **{a60}** | {'yes' if right(cid, a15) else 'no'} | "
                f"{'yes' if right(cid, a60) else 'no'} | {gap_floor:.2f} | {own_s} | {caution} | "
                f"{data['timing']['total_s']:.0f} |")
    t = tally.setdefault(kind(cid), [0, 0, 0])
    t[0] += 1
    t[1] += right(cid, a15)
    t[2] += right(cid, a60)
out = ["| case | truth | kind | 15 s answer | 60 s answer | right at 15 s | right at 60 s | 60 s gap / floor | "
       "true effect's own shrink, 60 s | 60 s, drift as caution (not counted) | 60 s wall [s] |",
       "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"] + rows
out += ["", "| kind | cases run | right at 15 s | right at 60 s |", "| --- | --- | --- | --- |"]
out += [f"| {k} | {v[0]} | {v[1]} | {v[2]} |" for k, v in sorted(tally.items())]
(HERE / "paired.md").write_text("\n".join(out) + "\n")
print("\n".join(out))
