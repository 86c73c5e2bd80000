"""rc_car seed 34, paired: the counted diagnoses (numerics_correct off, ../gap_benchmark_seed34_rc_car/)
against the same cases rediagnosed with numerics_correct=true; each decided with the focused test off
and on (``ddc.gap.redecide``, no refitting).

Usage: python compare.py OFF_DIAGNOSES_TGZ ON_ROOT/seed34 LABELS_JSON WORKDIR > paired.md
"""
import json
import sys
import tarfile
from pathlib import Path

import numpy as np

from ddc.gap.diagnose import redecide

off_tgz, on_dir, labels, work = Path(sys.argv[1]), Path(sys.argv[2]), json.loads(Path(sys.argv[3]).read_text()), Path(sys.argv[4])
if not (work / "cases").exists():
    tarfile.open(off_tgz).extractall(work, filter="data")


def row(d_dir):
    d = json.loads((d_dir / "diagnosis.json").read_text())
    z = np.load(d_dir / "heldout_errors.npz")
    over = z["numerics_dims"] / np.maximum(z["floor_dims"], 1e-300)
    a0, a1 = (redecide(d_dir, focus_alpha=fa)["best_effect"] for fa in (0.0, 0.005))
    truth_fit = {r["effect"]: r for r in d["ranking"] if r.get("status") == "fitted"}
    return {"a0": a0, "a1": a1, "gap": d["how_far"]["gap_before_over_floor"], "gap_abs": d["how_far"]["gap_before"],
            "numerics_max": float(over.max()), "fits": truth_fit, "wall": d.get("timing", {}).get("total_s")}


rows = []
for cdir in sorted((on_dir / "cases").iterdir()):
    on_d = cdir / "diagnosis"
    if not (on_d / "diagnosis.json").exists():
        continue
    cid = cdir.name
    assert json.loads((on_d / "diagnosis.json").read_text())["config"]["numerics_correct"] is True
    lab = labels[cid]
    names = [e["name"] for e in lab["effects"]]
    truth = "+".join(names) or "none"
    a, b = row(work / "cases" / cid / "diagnosis"), row(on_d)
    own = lambda r: (f"{100 * r['fits'][names[0]]['shrink']:.1f} % (p {r['fits'][names[0]]['p_adjusted']:.2g})"
                     if len(names) == 1 and names[0] in r["fits"] else "–")
    rows.append((cid, truth, a, b, own(a), own(b)))

print("| case | truth | off | off + focused | on | on + focused | gap / floor off → on | true effect's own fit off → on |")
print("| --- | --- | --- | --- | --- | --- | --- | --- |")
for cid, truth, a, b, oa, ob in rows:
    print(f"| {cid} | {truth} | {a['a0']} | {a['a1']} | {b['a0']} | {b['a1']} | {a['gap']:.2f} → {b['gap']:.2f} "
          f"| {oa} → {ob} |")
print(f"\n{len(rows)} cases.")
