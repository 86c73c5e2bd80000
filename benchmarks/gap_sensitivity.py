r"""How much the gap diagnosis' answers depend on its decision thresholds: an ablation on stored fits.

Every stored benchmark seed that keeps its diagnoses (``benchmarks/results/gap_benchmark_seed<k>/
diagnoses.tgz``: each case's ``diagnosis.json`` and ``heldout_errors.npz``) is re-decided
(:func:`ddc.gap.redecide`: no refitting) once per setting, one :class:`ddc.gap.DiagnoseConfig`
decision field changed at a time from this commit's defaults (every decision field is set to its
current default first, whatever the diagnosis was written with: :data:`DECISION_FIELDS`), and scored
against the seed's withheld labels (:func:`ddc.gap.benchmark.score`):

* top-1 on single in-library effects, false attribution on *none* cases (any named effect) and on
  *not-in-library* cases (any named effect: ``none`` and ``unexplained`` are right there);
* the cases whose answer changes against the first setting (the current rules).

Caveat: where a setting makes a new effect the answer, that effect's regime-stability refits were
never run (``redecide`` does not fit), so it is judged without the drift check; a full rerun
of those cases is what confirms a rule change (``docs/gap.md``). The seeds were seen while the
rules were made, so this measures how flat the accuracy is around the chosen thresholds, not an
out-of-sample accuracy.

Run: ``python -m benchmarks.gap_sensitivity --out benchmarks/results/gap_sensitivity
[--seeds stored] [--car-seeds 7,15] [--workers 2] [--settings TAG,...]``; ``--quick``: seed 17 and two settings.
Writes ``results.json`` (counts per setting and group, changed cases), ``results.md`` and
``sensitivity.png`` (top-1 and not-in-library false attribution per setting).
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import tarfile
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from ddc._json import jsonable
from ddc._paths import ROOT

RESULTS = ROOT / "benchmarks" / "results"
# the DiagnoseConfig fields the decision reads (ddc.gap.decide.decide and its helpers) that can be
# re-derived without refitting (pair_threshold/pair_top choose which pairs are fitted: not here)
DECISION_FIELDS = ("alpha", "min_shrink", "min_gain_floor", "complexity_penalty", "complexity_effective",
                   "min_pair_gain", "min_pair_residual_gain", "unexplained_ratio", "unexplained_floor_ratio",
                   "disturbance_min_shrink", "disturbance_clean_shrink", "adequacy_ratio", "bound_tol",
                   "inadequate_ratio", "localized_ratio", "localized_min_windows", "localized_alpha",
                   "alternative_alpha", "stability_alpha", "stability_rel", "stability_decides", "stability_edge_sd",
                   "stability_position", "stability_pairs", "focus_alpha", "focus_min_ratio", "blackbox")
# (tag, overrides, what it asks); the current rules first: every other setting is read against it
SETTINGS = (
    ("current rules", {}, "this commit's defaults"),
    ("min_gain_floor=1.0", {"min_gain_floor": 1.0}, "a named effect must gain 1.0 noise floor (0.5; 1.0 before fca555c)"),
    ("min_gain_floor=0.25", {"min_gain_floor": 0.25}, ""),
    ("min_gain_floor=0.75", {"min_gain_floor": 0.75}, ""),
    ("alpha=0.005", {"alpha": 0.005}, "family-wise level of the max-T test (0.01)"),
    ("alpha=0.05", {"alpha": 0.05}, ""),
    ("min_shrink=0.05", {"min_shrink": 0.05}, "least held-out shrink of a named effect (0.1)"),
    ("min_shrink=0.2", {"min_shrink": 0.2}, ""),
    ("complexity_penalty=0", {"complexity_penalty": 0.0}, "shrink charged per acting parameter (0.005)"),
    ("complexity_penalty=0.01", {"complexity_penalty": 0.01}, ""),
    ("unexplained_ratio=0.6", {"unexplained_ratio": 0.6}, "physical vs black-box shrink for 'unexplained' (0.75)"),
    ("unexplained_ratio=0.9", {"unexplained_ratio": 0.9}, ""),
    ("stability_alpha=0.01", {"stability_alpha": 0.01}, "level of the slow/fast drift test (0.05)"),
    ("stability_alpha=0 (off)", {"stability_alpha": 0.0}, "no regime-stability check"),
    ("stability_position=false", {"stability_position": False},
     "speed split alone (the position split of fa555a0 off; seeds fitted before it have no position refits)"),
    ("stability_pairs=false", {"stability_pairs": False},
     "no drift test of a named pair (seeds fitted before the pair refits have none)"),
    ("stability_edge_sd=0", {"stability_edge_sd": 0.0},
     "drift test leaves out every parameter near a box edge, however many sds away (2; 0 before 51c24cb)"),
    ("no black box", {"blackbox": False}, "decide without the GRU residual model"),
)


def _seed_dirs(seeds, car_seeds) -> list[tuple[str, Path]]:
    out = [(f"seed{s}", RESULTS / f"gap_benchmark_seed{s}") for s in seeds]
    out += [(f"rc_car seed{s}", RESULTS / f"gap_benchmark_seed{s}_rc_car") for s in car_seeds]
    missing = [str(d) for _, d in out if not (d / "diagnoses.tgz").exists()]
    if missing:
        raise SystemExit(f"no stored diagnoses (diagnoses.tgz) in {missing}")
    return out


def defaults() -> dict:
    """This commit's value of every :data:`DECISION_FIELDS` entry."""
    from ddc.gap import DiagnoseConfig

    cfg = DiagnoseConfig()
    return {f: getattr(cfg, f) for f in DECISION_FIELDS}


def _one_seed(name: str, src: str, settings) -> dict:
    """Every setting on one stored seed: ``answers``: ``{tag: {case: (kind, truth, answer)}}``;
    ``counts``: ``{tag: {system: score()'s per-system counts}}``."""
    from ddc.gap import redecide
    from ddc.gap.benchmark import score, to_prediction

    base = defaults()

    labels = json.loads((Path(src) / "labels.json").read_text())
    out, counts = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        with tarfile.open(Path(src) / "diagnoses.tgz") as t:
            t.extractall(tmp, filter="data")
        cases = sorted(p.parent.parent.name for p in Path(tmp, "cases").glob("*/diagnosis/diagnosis.json"))
        for tag, over, _ in settings:
            preds = {c: to_prediction(redecide(Path(tmp, "cases", c, "diagnosis"), **{**base, **over}))
                     for c in cases}
            res = score({c: labels[c] for c in cases}, preds)
            out[tag] = {r["case"]: (r["kind"], r["truth"], r["predicted"]) for r in res["cases"]}
            counts[tag] = {s: v["counts"] for s, v in res["per_system"].items()}
    return {"name": name, "n_cases": len(cases), "answers": out, "counts": counts}


def _pct(a, b):
    return f"{100 * a / b:.1f} % ({a}/{b})" if b else "n/a"


def _group(system: str) -> str:
    return "rc_car" if system == "rc_car" else "pendulum/cartpole/arm"


def summarize(per_seed: list[dict], settings) -> dict:
    """Per setting: the summed counts of each group (``score()``'s per-system ``counts``: rc_car
    apart from the rest) and the answers that differ from the first setting's."""
    base = settings[0][0]
    table = {}
    for tag, over, what in settings:
        row = {"overrides": over, "what": what, "groups": {}, "changed": []}
        for s in per_seed:
            for system, n in s["counts"][tag].items():
                tot = row["groups"].setdefault(_group(system), dict.fromkeys(n, 0))
                for k, v in n.items():
                    tot[k] += v
        for s in per_seed:
            for c, (kind, truth, pred) in s["answers"][tag].items():
                old = s["answers"][base][c][2]
                if pred != old:
                    row["changed"].append({"case": c, "kind": kind, "truth": truth, "stored": old, "now": pred})
        table[tag] = row
    return table


def markdown(table: dict, seeds: list[str], meta: dict) -> str:
    lines = ["# gap diagnosis: sensitivity of the answers to the decision thresholds", "",
             f"Stored fits re-decided (no refitting) on {', '.join(seeds)}; {meta['n_cases']} cases; "
             f"{meta['wall_s']:.0f} s on {meta['machine']}. One field changed at a time from the current rules.", "",
             "| setting | group | top-1 single | FA none | FA not-in-library | answers changed vs current |",
             "| --- | --- | --- | --- | --- | --- |"]
    for tag, row in table.items():
        for g, n in row["groups"].items():
            ch = sum(1 for c in row["changed"] if (c["case"].startswith("rc_car")) == (g == "rc_car"))
            lines.append(f"| {tag} | {g} | {_pct(n['top1'], n['single'])} | {_pct(n['fa_none'], n['none'])} | "
                         f"{_pct(n['fa_nil'], n['nil'])} | {ch} |")
    lines += ["", "## changed answers", ""]
    for tag, row in table.items():
        if row["changed"]:
            lines.append(f"* **{tag}**: " + "; ".join(
                f"{c['case']} ({c['kind']}, truth {c['truth']}): {c['stored']} → {c['now']}" for c in row["changed"]))
    return "\n".join(lines) + "\n"


def plot(table: dict, path: Path, group: str = "pendulum/cartpole/arm") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tags = [t for t in table if group in table[t]["groups"]]
    top1 = [100 * table[t]["groups"][group]["top1"] / max(table[t]["groups"][group]["single"], 1) for t in tags]
    nil = [100 * table[t]["groups"][group]["fa_nil"] / max(table[t]["groups"][group]["nil"], 1) for t in tags]
    fig, ax = plt.subplots(1, 2, figsize=(11, 0.38 * len(tags) + 1.5), sharey=True)
    y = range(len(tags))
    ax[0].barh(y, top1, color=["#444" if i == 0 else "#4a7ab0" for i in y])
    ax[0].axvline(90, color="k", ls="--", lw=1, label="target 90 %")
    ax[0].set_xlim(min(top1) - 5, 100)
    ax[0].set_xlabel("top-1, single in-library effects [%]")
    ax[0].legend(loc="lower left", fontsize=8)
    ax[1].barh(y, nil, color=["#444" if i == 0 else "#c0504d" for i in y])
    ax[1].axvline(10, color="k", ls="--", lw=1, label="target ≤ 10 %")
    ax[1].set_xlabel("false attribution, not-in-library [%]")
    ax[1].legend(loc="lower right", fontsize=8)
    ax[0].set_yticks(list(y), tags, fontsize=8)
    ax[0].invert_yaxis()
    fig.suptitle(f"{group}: one decision threshold changed at a time (stored fits, no refitting)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def stored_seeds(first: int = 9) -> list[int]:
    """The pendulum/cartpole/arm seeds from ``first`` on whose diagnoses are stored (``diagnoses.tgz``)."""
    found = (f.parent.name.removeprefix("gap_benchmark_seed") for f in RESULTS.glob("gap_benchmark_seed*/diagnoses.tgz"))
    return sorted(int(n) for n in found if n.isdigit() and int(n) >= first)


def _ints(spec: str) -> list[int]:
    if spec == "stored":
        return stored_seeds()
    out = []
    for part in filter(None, spec.split(",")):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks.gap_sensitivity", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=RESULTS / "gap_sensitivity")
    ap.add_argument("--seeds", default="stored", help="pendulum/cartpole/arm seeds, e.g. 9-18 or 9,12; "
                    "'stored' (default): every seed from 9 on with stored diagnoses")
    ap.add_argument("--car-seeds", default="7,15", help="rc_car seeds ('' for none)")
    ap.add_argument("--workers", type=int, default=2, help="processes, one seed each at a time")
    ap.add_argument("--settings", default="", help="only these setting tags (comma-separated, the current "
                    "rules always first), e.g. 'stability_edge_sd=0'")
    ap.add_argument("--quick", action="store_true", help="seed 17, two settings (a smoke test)")
    args = ap.parse_args(argv)
    seeds, cars, settings = _ints(args.seeds), _ints(args.car_seeds), SETTINGS
    if args.settings:
        want = [t.strip() for t in args.settings.split(",") if t.strip()]
        unknown = sorted(set(want) - {t for t, _, _ in SETTINGS})
        if unknown:
            ap.error(f"unknown settings {unknown}; known: {[t for t, _, _ in SETTINGS]}")
        settings = (SETTINGS[0],) + tuple(r for r in SETTINGS[1:] if r[0] in want)
    if args.quick:
        seeds, cars, settings = [17], [], SETTINGS[:2]
    dirs = _seed_dirs(seeds, cars)
    t0 = time.time()
    per_seed = []
    with ProcessPoolExecutor(max_workers=max(1, args.workers)) as ex:
        futs = [ex.submit(_one_seed, n, str(d), settings) for n, d in dirs]
        for i, f in enumerate(futs):
            per_seed.append(f.result())
            print(f"[{i + 1}/{len(futs)}] {per_seed[-1]['name']}: {per_seed[-1]['n_cases']} cases, "
                  f"{time.time() - t0:.0f} s", flush=True)
    table = summarize(per_seed, settings)
    meta = {"seeds": [n for n, _ in dirs], "n_cases": sum(s["n_cases"] for s in per_seed), "defaults": defaults(),
            "wall_s": time.time() - t0, "machine": f"{platform.machine()}, {platform.node()}",
            "python": sys.version.split()[0]}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(jsonable({"meta": meta, "settings": table}), indent=1))
    (args.out / "results.md").write_text(markdown(table, meta["seeds"], meta))
    plot(table, args.out / "sensitivity.png")
    print((args.out / "results.md").read_text().split("## changed")[0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
