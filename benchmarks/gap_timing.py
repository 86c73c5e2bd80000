r"""Wall time of one sim-to-real diagnosis of a 1-minute log against the full effect library.

The gap issue asks that "a 1-minute log against the full library should take no more than
2 minutes on the 2-core CPU". For each system this script generates one withheld-effect case
(``ddc.gap.benchmark``: the plan's first *single* case of ``--seed``, its log ``--duration`` s
long), then diagnoses it in a fresh Python process, as a user's first call would run:
import, MJX compilation, localization, every library fit, pairs, the black box, the stability
refit and the written report (``diagnosis.json`` + ``report.html``). The wall time is that
process's, from start to exit.

``--cache cold`` gives each system an empty JAX compilation cache (a first run on a new
machine), ``warm`` reuses the cache the cold run filled (a second log of the same model, rate
and window length), ``both`` (default) measures the two one after the other.

Run:
    python -m benchmarks.gap_timing --out benchmarks/results/gap_timing            # pendulum, cartpole, arm
    python -m benchmarks.gap_timing --systems rc_car --cache cold --out ...        # minutes more
``--quick``: pendulum only, a 12 s log, warm cache only (a smoke test of the script).
Writes ``results.json`` (times, the diagnosis' own stage times, answers, config, versions,
machine), ``results.md`` and ``timing.png`` (stage times per system against the 120 s target).
Compare times only between runs on the same machine with the same load (``load_avg_1min``).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from ddc._json import jsonable
from ddc._paths import ROOT

TARGET_S = 120.0
STAGES = ("build_s", "localize_s", "fit_singles_s", "fit_pairs_s", "blackbox_s", "stability_s")


def child_env(cache: Path, environ=None) -> dict:
    """The timed child's environment: its own compilation cache, CPU unless told otherwise, and
    ROOT first on ``PYTHONPATH`` with the caller's entries kept after it (the device machine's
    wheels are installed with ``pip --target`` and found only through them)."""
    environ = dict(os.environ if environ is None else environ)
    path = [str(ROOT)] + [p for p in environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    return {**environ, "JAX_COMPILATION_CACHE_DIR": str(cache), "PYTHONPATH": os.pathsep.join(path),
            "JAX_PLATFORMS": environ.get("JAX_PLATFORMS", "cpu")}


def _child(case_dir: str, out_dir: str, fit_workers: int = 0) -> int:
    """The timed process: load the case, diagnose with the default config, write the report."""
    from ddc.gap import benchmark as B

    # progress bars on: they go to the case's diagnose log (see main), and show the stage reached.
    B.default_diagnose(B.load_case(case_dir), Path(out_dir), {"progress": True, "fit_workers": fit_workers},
                       html=True)
    return 0


def _case(system: str, seed: int, duration: float, root: Path):
    from ddc.gap import benchmark as B

    spec = next(s for s in B.plan([system], 20, seed) if s.kind == "single")
    g = B.generate_case(spec, root, duration=duration)
    return spec, g


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks.gap_timing", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="benchmarks/results/gap_timing")
    ap.add_argument("--systems", default="pendulum,cartpole,arm")
    ap.add_argument("--duration", type=float, default=60.0, help="log length [s] (default 60)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", choices=("cold", "warm", "both"), default="both")
    ap.add_argument("--quick", action="store_true", help="pendulum, 12 s log, warm cache only")
    ap.add_argument("--fit-workers", default="0",
                    help="DiagnoseConfig.fit_workers, comma-separated to time several side by side (default 0: one per core)")
    ap.add_argument("--child", nargs=3, metavar=("CASE_DIR", "OUT_DIR", "FIT_WORKERS"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return _child(args.child[0], args.child[1], int(args.child[2]))
    if args.quick:
        args.systems, args.duration, args.cache = "pendulum", 12.0, "warm"
    from ddc.gap import benchmark as B

    systems = [s for s in args.systems.split(",") if s]
    unknown = sorted(set(systems) - set(B.SYSTEMS))
    if unknown:
        ap.error(f"unknown systems {unknown}; available: {sorted(B.SYSTEMS)}")
    if not args.duration > 0:
        ap.error(f"--duration must be > 0, got {args.duration}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    modes = ("cold", "warm") if args.cache == "both" else (args.cache,)
    workers = [int(w) for w in str(args.fit_workers).split(",") if w != ""]
    if not workers or min(workers) < 0:
        ap.error(f"--fit-workers must be integers >= 0, got {args.fit_workers!r}")
    rows = []
    for system in systems:
        spec, g = _case(system, args.seed, args.duration, out)
        truth = "+".join(e["name"] for e in g.labels["effects"])
        cache = out / "jax_cache" / system
        for nw, mode in [(w, m) for w in workers for m in modes]:  # side by side: same case, same machine
            if mode == "cold" and cache.exists():
                shutil.rmtree(cache)
            cache.mkdir(parents=True, exist_ok=True)
            cached = sum(1 for _ in cache.iterdir())  # 0: this run compiles everything, whatever --cache says
            ddir = g.case_dir / f"diagnosis_{mode}_w{nw}"
            env = child_env(cache)
            load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
            print(f"[gap_timing] {system} ({args.duration:g} s log, {mode} cache, fit_workers={nw}) ...", flush=True)
            t0 = time.time()
            # The child's output goes to a file, not a pipe, so a run killed from outside (a device
            # deadline) still leaves its progress lines: which stage it reached and when.
            log = g.case_dir / f"diagnose_{mode}_w{nw}.log"
            with open(log, "w") as fh:
                r = subprocess.run([sys.executable, "-m", "benchmarks.gap_timing", "--child", str(g.case_dir), str(ddir), str(nw)],
                                   cwd=ROOT, env=env, stdout=fh, stderr=subprocess.STDOUT, text=True)
            wall = time.time() - t0
            row = {"system": system, "case": spec.case_id, "truth": truth, "cache": mode, "fit_workers": nw, "log_s": args.duration,
                   "samples": int(g.labels["n_samples"]), "cache_entries_before": cached, "wall_s": wall, "load_avg_1min": load,
                   "rc": r.returncode, "within_target": bool(r.returncode == 0 and wall <= TARGET_S)}
            if r.returncode == 0:
                d = json.loads((ddir / "diagnosis.json").read_text())
                row.update(best_effect=d["best_effect"], timing=d.get("timing", {}),
                           heldout_blocks=len([b for b in d["splits"]["blocks"] if b["split"] == "heldout"]))
            else:
                row["stderr_tail"] = log.read_text()[-2000:]
            rows.append(row)
            print(f"[gap_timing] {system} {mode} fit_workers={nw}: {wall:.1f} s (rc={r.returncode}, answer "
                  f"{row.get('best_effect', '-')}, truth {truth})", flush=True)
    res = {"target_s": TARGET_S, "duration_s": args.duration, "seed": args.seed, "rows": rows,
           "all_within_target": all(r["within_target"] for r in rows), "meta": B._meta(),
           "date": time.strftime("%Y-%m-%d %H:%M:%S")}
    (out / "results.json").write_text(json.dumps(jsonable(res), indent=1, allow_nan=False))
    lines = ["# gap diagnosis wall time, full library", "",
             f"{args.duration:g} s logs; target <= {TARGET_S:g} s on the 2-core CPU; machine: "
             f"{res['meta']['cpu_count']} CPUs ({res['meta']['machine']}, {res['meta']['node']}).", "",
             "| system | case (truth) | cache (entries before) | fit workers | samples | wall [s] | within target | answer | "
             + " | ".join(s[:-2] for s in STAGES) + " | load avg |",
             "| --- " * (9 + len(STAGES)) + "|"]
    for r in rows:
        t = r.get("timing", {})
        load = "-" if r["load_avg_1min"] is None else f"{r['load_avg_1min']:.2f}"
        stages = " | ".join(f"{t[s]:.1f}" if isinstance(t.get(s), (int, float)) else "-" for s in STAGES)
        lines.append(f"| {r['system']} | {r['case']} ({r['truth']}) | {r['cache']} ({r['cache_entries_before']}) | "
                     f"{r['fit_workers'] or 'auto'} | {r['samples']} | "
                     f"{r['wall_s']:.1f} | {'yes' if r['within_target'] else 'NO'} | {r.get('best_effect', 'error')} | "
                     f"{stages} | {load} |")
    lines += ["", "Stage times are the diagnosis' own (`diagnosis.json[\"timing\"]`); the wall time adds "
              "the Python start, imports and writing the report."]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    _plot(rows, out / "timing.png")
    print((out / "results.md").read_text())
    return 0 if all(r["rc"] == 0 for r in rows) else 1


def _plot(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["rc"] == 0]
    if not ok:
        return
    fig, ax = plt.subplots(figsize=(4.5 + 1.0 * len(ok), 4.0))
    labels = [f"{r['system']}\n{r['cache']}, w={r['fit_workers'] or 'auto'}" for r in ok]
    bottom = [0.0] * len(ok)
    for s in STAGES:
        v = [float(r["timing"].get(s) or 0.0) for r in ok]
        ax.bar(labels, v, bottom=bottom, label=s[:-2])
        bottom = [b + x for b, x in zip(bottom, v)]
    rest = [max(r["wall_s"] - b, 0.0) for r, b in zip(ok, bottom)]
    ax.bar(labels, rest, bottom=bottom, label="start, imports, report", color="0.8")
    ax.axhline(TARGET_S, color="k", ls="--", lw=1, label=f"target {TARGET_S:g} s")
    ax.set_ylabel("wall time [s]")
    ax.set_title(f"diagnosis of a {ok[0]['log_s']:g} s log, full library")
    ax.set_ylim(0, 1.1 * max(TARGET_S, max(r["wall_s"] for r in ok)))
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.subplots_adjust(left=0.12, right=0.68, bottom=0.15, top=0.9)
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
