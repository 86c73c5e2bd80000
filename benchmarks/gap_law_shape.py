"""The law-shape check (``ddc.gap.shape``) on the stored benchmark answers it can change.

For every stored diagnosis whose answer is one of ``SHAPE_CHECKED`` (viscous damping), the case's
log is generated again from its seed (``ddc.gap.cases.plan`` + ``generate_case``; the labels are
compared with the stored ones, ``label_match``), the nominal implied force and its shape regression
are computed as ``diagnose`` computes them (the model at ``timestep / sim_substeps`` of the stored
config, the same dataset, unmeasured-state estimate, one-step pass and ``host_pass``), and
``shape_mismatch`` is applied to the stored answer's fitted parameters. Nothing is refitted: the
check reads the nominal model and the answer's parameters only.

Usage: python -m benchmarks.gap_law_shape --out DIR [--results 'benchmarks/results/gap_benchmark*' |
       --runs '.gapruns/*/seed*'] [--shard K/N]   -> DIR/rows[.K].jsonl; then --collect DIR -> DIR/summary.json, DIR/table.md
"""
from __future__ import annotations

import argparse
import glob
import json
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np


def _row(folder: str, lab: dict, diag: dict) -> dict:
    return {"folder": folder, "case_id": lab["case_id"], "system": lab["system"], "seed": lab["seed"],
            "index": lab["index"], "label": lab, "diagnosis": diag}


def stored_answers(pattern: str, effects) -> list[dict]:
    """``[{folder, case_id, system, seed, index, label, diagnosis}]`` for the stored answers in ``effects``."""
    rows = []
    for folder in sorted(glob.glob(pattern)):
        f = Path(folder)
        if not (f / "labels.json").exists() or not (f / "diagnoses.tgz").exists():
            continue
        labels = json.loads((f / "labels.json").read_text())
        want = {}
        for p in sorted((f / "predictions").glob("*.json")):
            d = json.loads(p.read_text())
            if d.get("best") in effects:
                want[p.stem] = d["best"]
        if not want:
            continue
        with tarfile.open(f / "diagnoses.tgz") as tz:
            for mem in tz.getmembers():
                parts = Path(mem.name).parts
                if mem.name.endswith("diagnosis.json") and len(parts) >= 3 and parts[-3] in want:
                    rows.append(_row(f.name, labels[parts[-3]], json.load(tz.extractfile(mem))))
    return rows


def run_answers(pattern: str, effects) -> list[dict]:
    """As :func:`stored_answers`, from run folders (``labels.json`` and ``cases/<id>/diagnosis/diagnosis.json``,
    what ``scripts/gap_cases.sh`` writes per seed) instead of results folders."""
    rows = []
    for folder in sorted(glob.glob(pattern)):
        f = Path(folder)
        if not (f / "labels.json").exists():
            continue
        labels = json.loads((f / "labels.json").read_text())
        for dj in sorted(f.glob("cases/*/diagnosis/diagnosis.json")):
            diag = json.loads(dj.read_text())
            cid = dj.parts[-3]
            if diag.get("best_effect") in effects and cid in labels:
                rows.append(_row(str(f), labels[cid], diag))
    return rows


def same_label(a: dict, b: dict) -> bool:
    """The same kind and effects: names, and every number both records hold within 1e-9 relative."""
    if a.get("kind") != b.get("kind") or len(a["effects"]) != len(b["effects"]):
        return False
    for ea, eb in zip(a["effects"], b["effects"]):
        if ea["name"] != eb["name"]:
            return False
        for k in set(ea) & set(eb):
            x, y = ea[k], eb[k]
            if isinstance(x, (int, float)) and isinstance(y, (int, float)) and not isinstance(x, bool):
                if abs(x - y) > 1e-9 * max(abs(x), abs(y), 1e-12):
                    return False
            elif isinstance(x, str) and x != y:
                return False
    return True


def shape_of_case(row: dict, work: Path) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from ddc.gap.cases import generate_case, plan
    from ddc.gap.dataset import build_dataset
    from ddc.gap.diagnose import DiagnoseConfig, _estimate_unmeasured, at_substeps, get_plant, resolve_model
    from ddc.gap.effects import build_layout
    from ddc.gap.localize import host_pass, one_step
    from ddc.gap.logs import load_log, load_mapping
    from ddc.gap.shape import carrying_joints, force_shape, shape_mismatch

    diag = row["diagnosis"]
    spec = next(s for s in plan([row["system"]], row["index"] + 1, row["seed"]) if s.index == row["index"])
    dur = diag["logs"][0]["duration_s"] if diag.get("logs") else None
    g = generate_case(spec, work, duration=None if dur is None else round(dur, 6))
    new_label = json.loads(json.dumps(g.labels, default=float))
    case_dir = work / "cases" / row["case_id"]
    case = json.loads((case_dir / "case.json").read_text())
    known = set(DiagnoseConfig.__dataclass_fields__)
    c = {k: v for k, v in (diag.get("config") or {}).items() if k in known and k not in ("mapping", "effects")}
    cfg = DiagnoseConfig(**c)
    m, _ = resolve_model(case["model"])
    m = at_substeps(m, cfg.sim_substeps)
    mp = load_mapping(case["mapping"]) if case.get("mapping") else None
    L = [load_log(case_dir / Path(p).name, m, mp) for p in case["logs"]]
    ds = build_dataset(m, L, window_s=cfg.window_s, blocks_per_log=cfg.blocks_per_log)
    measured = sorted({j for lg in L for j in lg.joints})
    one = {"tau": np.ones(m.nv), "vel": np.ones(m.nv), "Mdiag": np.ones(m.nv), "fmax": np.ones(m.nu), "dt": ds.dt,
           "contacts": True, "events": []}
    lay0 = build_layout(m, one, measured)
    plant = get_plant(m, lay0, ds.dt, ds.W, ds.out_qpos, ds.out_qvel)
    _estimate_unmeasured(ds, plant, lay0.neutral.copy())
    host = host_pass(m, ds, one_step(plant, ds, lay0.neutral.copy()))
    shape = force_shape(m, ds, host["tau"])
    neutral = diag.get("neutral") or {}
    box = {n: (lo, hi, neutral.get(n, 0.0)) for n, (lo, hi) in (diag.get("priors") or {}).items()}
    entry = next(r for r in diag["ranking"] if r["effect"] == diag["best_effect"])
    mis = shape_mismatch(entry, shape, DiagnoseConfig(), box)
    carrying = carrying_joints(entry, box, 0.0)  # every joint of the answer, with its weight
    return {"folder": row["folder"], "case_id": row["case_id"], "kind": row["label"]["kind"],
            "truth": [e["name"] for e in row["label"]["effects"]], "answer": diag["best_effect"],
            "sim_substeps": cfg.sim_substeps, "label_match": same_label(new_label, row["label"]),
            "carrying": carrying, "shape": {j: shape["joints"].get(j) for j in carrying}, "mismatch": mis}


def collect(out: Path) -> dict:
    rows = [json.loads(x) for f in sorted(out.glob("rows*.jsonl")) for x in f.read_text().splitlines() if x.strip()]
    ok = [r for r in rows if "error" not in r]
    right = [r for r in ok if "joint_viscous_damping" in r["truth"]]
    drag = [r for r in ok if "quadratic_drag" in r["truth"]]
    other = [r for r in ok if r not in right and r not in drag]
    summ = {"n": len(rows), "errors": [r for r in rows if "error" in r],
            "label_match": sum(r["label_match"] for r in ok),
            "true_damping": {"n": len(right), "flipped": sum(r["mismatch"] is not None for r in right)},
            "quadratic_drag": {"n": len(drag), "flipped": sum(r["mismatch"] is not None for r in drag)},
            "other_truth": {"n": len(other), "flipped": sum(r["mismatch"] is not None for r in other)}}
    (out / "summary.json").write_text(json.dumps(summ, indent=1))
    lines = ["| case | truth | K | joint (weight): force z_quadratic (share) / power z_cubic (share), weight >= 0.05 | "
             "flipped |", "|---|---|---|---|---|"]
    for r in sorted(ok, key=lambda r: (r["truth"] != ["quadratic_drag"], r["case_id"])):
        zs = ", ".join(f"{j} ({r['carrying'][j]:.2f}): {s['z']['quadratic']:.2f} ({s['quadratic_share']:.2f}) / "
                       f"{s['power']['z']['cubic']:.2f} ({s['power']['cubic_share']:.2f})"
                       for j, s in sorted(r["shape"].items(), key=lambda t: -r["carrying"][t[0]])
                       if s and r["carrying"][j] >= 0.05)
        lines.append(f"| {r['case_id']} | {'+'.join(r['truth']) or 'none'} | {r['sim_substeps']} | {zs} | "
                     f"{'**yes**' if r['mismatch'] else ''} |")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    return summ


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--results", default="benchmarks/results/gap_benchmark*")
    ap.add_argument("--runs", default=None, metavar="GLOB",
                    help="read run folders (labels.json + cases/*/diagnosis/) instead of --results")
    ap.add_argument("--shard", default="0/1")
    ap.add_argument("--collect", action="store_true")
    ap.add_argument("--limit", type=int, default=None, help="at most this many of the shard's cases")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.collect:
        print(json.dumps(collect(out), indent=1))
        return 0
    from ddc.gap.shape import SHAPE_CHECKED

    k, n = (int(x) for x in a.shard.split("/"))
    rows = run_answers(a.runs, SHAPE_CHECKED) if a.runs else stored_answers(a.results, SHAPE_CHECKED)
    mine = rows[k::n][:a.limit]
    print(f"{len(rows)} stored answers in {SHAPE_CHECKED}; shard {k}/{n}: {len(mine)}", flush=True)
    with open(out / f"rows.{k}.jsonl", "a") as fh, tempfile.TemporaryDirectory() as tmp:
        for i, row in enumerate(mine):
            t0 = time.time()
            try:
                rec = shape_of_case(row, Path(tmp))
            except Exception as e:  # recorded, not hidden: the collector lists them
                rec = {"folder": row["folder"], "case_id": row["case_id"], "error": repr(e)}
            rec["s"] = round(time.time() - t0, 1)
            fh.write(json.dumps(rec) + "\n")
            fh.flush()
            print(f"[{i + 1}/{len(mine)}] {row['case_id']} {rec.get('mismatch') is not None} {rec['s']} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
