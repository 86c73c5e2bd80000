"""Paired: seed 34's stored diagnoses (numerics_correct off, ../gap_benchmark_seed34/) against the
same cases rediagnosed with numerics_correct=true (the logs regenerated, array-equal by construction).

Usage: python compare.py OFF_DIAGNOSES_TGZ ON_ROOT/seed34 LABELS_JSON > paired.md
"""
import io
import json
import sys
import tarfile
from pathlib import Path

import numpy as np

off_tgz, on_dir, labels = Path(sys.argv[1]), Path(sys.argv[2]), json.loads(Path(sys.argv[3]).read_text())
t = tarfile.open(off_tgz)
mem = {m.name: m for m in t.getmembers()}


def summary(d, z):
    over = z["numerics_dims"] / np.maximum(z["floor_dims"], 1e-300)
    top = next((r for r in d["ranking"] if r.get("effect") == d["best_effect"]), None)
    return {"answer": d["best_effect"], "shrink": None if top is None else top["shrink"],
            "gap_floors": d["how_far"]["gap_before_over_floor"], "numerics_max": float(over.max())}


rows = []
for cdir in sorted((on_dir / "cases").iterdir()):
    f_on = cdir / "diagnosis" / "diagnosis.json"
    if not f_on.exists():
        continue
    cid = cdir.name
    d_on = json.loads(f_on.read_text())
    z_on = np.load(cdir / "diagnosis" / "heldout_errors.npz")
    n_off = f"cases/{cid}/diagnosis/diagnosis.json"
    d_off = json.load(t.extractfile(mem[n_off]))
    z_off = np.load(io.BytesIO(t.extractfile(mem[n_off.replace("diagnosis.json", "heldout_errors.npz")]).read()))
    assert not d_off["config"].get("numerics_correct", False)  # the field is newer than the stored seed
    assert d_on["config"]["numerics_correct"] is True
    lab = labels[cid]
    truth = "+".join(e["name"] for e in lab["effects"]) or "none"
    rows.append((cid, lab["kind"], truth, summary(d_off, z_off), summary(d_on, z_on)))

f = lambda v: "–" if v is None else f"{100 * v:.1f} %"
print("| case | kind | truth | numerics / floor (max) | answer, off | answer, on | shrink off → on | gap / floor off → on |")
print("| --- | --- | --- | --- | --- | --- | --- | --- |")
for cid, kind, truth, a, b in rows:
    same = "" if a["answer"] == b["answer"] else " **(changed)**"
    print(f"| {cid} | {kind} | {truth} | {a['numerics_max']:.2f} | {a['answer']} | {b['answer']}{same} | "
          f"{f(a['shrink'])} → {f(b['shrink'])} | {a['gap_floors']:.2f} → {b['gap_floors']:.2f} |")
print(f"\n{len(rows)} cases; answers changed: {sum(a['answer'] != b['answer'] for *_, a, b in rows)}")
