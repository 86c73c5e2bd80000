"""Re-derive every stored diagnosis (``diagnoses.tgz`` of the benchmark result folders) with the
focused test off (``focus_alpha=0``) and on (0.005), with the current decision rules and without
refitting (``ddc.gap.redecide``), and list the answers that differ.
Usage: python benchmarks/results/gap_focus_default/sweep.py [WORKDIR]  -> WORKDIR/sweep.json"""
import glob
import json
import os
import sys
import tarfile

from ddc.gap.diagnose import redecide

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.dirname(HERE)
work = sys.argv[1] if len(sys.argv) > 1 else "/tmp/gap_focus_default"
tgzs = sorted(glob.glob(f"{RESULTS}/gap_benchmark_seed*/diagnoses.tgz")) + \
    sorted(glob.glob(f"{RESULTS}/gap_benchmark_rc_car_device_s22_24/seed*/diagnoses.tgz"))
out = []
for tg in tgzs:
    base = os.path.dirname(tg)
    if "pilot" in base:  # a 30 s-log pilot, not a benchmark seed
        continue
    tag = os.path.relpath(base, RESULTS).replace("/", "_")
    dst = f"{work}/{tag}"
    if not os.path.isdir(dst):
        os.makedirs(dst)
        tarfile.open(tg).extractall(dst, filter="data")
    labels = json.load(open(f"{base}/labels.json"))
    for cid in sorted(labels):
        d = f"{dst}/cases/{cid}/diagnosis"
        if not os.path.exists(f"{d}/diagnosis.json"):
            continue
        off = redecide(d, focus_alpha=0.0)["best_effect"]
        on = redecide(d, focus_alpha=0.005)["best_effect"]
        eff = labels[cid]["effects"]
        truth = "+".join(e["name"] for e in eff) or "none"
        inlib = all(e.get("in_library", True) for e in eff)
        out.append(dict(folder=tag, case=cid, truth=truth, in_library=inlib, off=off, on=on))
        if off != on:
            print(tag, cid, truth, "in library" if inlib else "not in library", off, "->", on, flush=True)
os.makedirs(work, exist_ok=True)
json.dump(out, open(f"{work}/sweep.json", "w"), indent=0)
print("diagnoses:", len(out), "changed:", sum(r["off"] != r["on"] for r in out))
