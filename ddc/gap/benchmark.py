r"""Withheld-effect benchmark for ``ddc.gap.diagnose``: plant, labels, scorer, report.

Pipeline (``ddc gap benchmark --systems pendulum,cartpole --cases N --seed S --out DIR``)
-----------------------------------------------------------------------------------------
1. **Plan.** For each system, ``N`` cases cycle through the kinds *single* in-library effect
   (60 %), *none* (15 %), *not in library* (15 %) and *double* (10 %); single effects go round
   robin over the effects that apply to that system (seeded order), so small runs still cover the
   library. Magnitudes are drawn from ``numpy.random.default_rng([seed, case])`` inside ranges that
   scale with the system (actuator force, joint inertia, body mass; see ``_sample_effect``).
2. **Generate.** :class:`ddc.gap.plant.Plant` simulates the case (MuJoCo C, finer step, tight
   solver, encoder quantization and noise) under a random smooth excitation. It writes
   ``DIR/cases/<id>/log.npz`` and ``case.json`` (the nominal model path and the log paths, relative
   to the case folder, :func:`load_case`: the only inputs the diagnosis gets) and the ground truth into ``DIR/labels.json``, which the
   diagnosis never reads.
3. **Diagnose.** ``ddc.gap.diagnose(model, logs)`` per case; its answer is reduced to a
   :class:`~ddc.gap.scoring.Prediction` (``DIR/predictions/<id>.json``). Cases already there are skipped, so an
   interrupted run resumes.
4. **Score** (:func:`~ddc.gap.scoring.score`): top-1 / top-2 accuracy on single effects, a confusion matrix
   (JSON + PNG), relative error of the fitted magnitude when the top-1 effect is right, the median
   held-out shrink :math:`1 - e_{after}/e_{before}`, and the false-attribution rate on *none* and
   *not-in-library* cases (the diagnosis claims an in-library effect explains the gap). Writes
   ``DIR/results.json`` and ``DIR/results.md``.

Scoring rules (also in the Markdown)
------------------------------------
* predicted label = the diagnosis' ``best_effect`` if it names an effect (``"pair"`` when it
  names two), else its verdict (``none``: no significant gap, ``unexplained``: a gap no library
  effect accounts for);
* top-1 correct: predicted label == true effect; top-2 correct: the true effect is among the
  first two ranked effects (the best effect's members first, then the ranking) and the verdict is
  not ``none``;
* held-out shrink: of the explanation the diagnosis chose (0 for none/unexplained), and separately
  of the true effect's own fit;
* double cases: "both in top-2" and "one of them in the chosen explanation";
* false attribution: verdict ``explained`` on a *none* or *not-in-library* case;
* also reported, never instead: top-1 on *detectable* cases (the injection moves the nominal
  model's window error to >= 2x that of the system's *none* cases, :func:`~ddc.gap.scoring.detectability`) and
  top-1 counting exact physical aliases (:data:`~ddc.gap.scoring.ALIASES`, e.g. a payload at a pendulum bob is
  exactly a gain change).

Systems (:data:`~ddc.gap.cases.SYSTEMS`): pendulum, cartpole, arm (``assets/planar_arm_2.xml``, horizontal),
rc_car, spot; the colleagues' robot models are used when present, the benchmark's own
``assets/gap/bench_*.xml`` otherwise (the model path is in every label and result).

Modules: :mod:`ddc.gap.cases` (steps 1 and 2: systems, plan, effects, excitation, generation),
:mod:`ddc.gap.scoring` (step 4: predictions, scores, report); this one runs them (step 3 and the
command line) and re-exports their public names.
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Callable, Mapping, Sequence

import mujoco
import numpy as np

from ddc._json import finite_or_nan, jsonable
from ddc._paths import ROOT
from ddc.gap import plant as P
# the cases and the scorer live in their own modules; their public names are this module's too
# (``from ddc.gap import benchmark as B; B.plan(...)``, ``B.score(...)``)
from ddc.gap.cases import (KINDS, SPOT_FOCUS, SYSTEMS, CaseSpec, GeneratedCase, System, applicable,
                           generate_case, nominal_gap, plan)
from ddc.gap.scoring import (ALIASES, COUNT_KEYS, DETECTABLE, PRED_COLS, PRED_EXTRA, PRIMARY, TRUE_EXTRA,
                             Prediction, alias_ok, detectability, fitted_primary, markdown, plot_confusion,
                             score, to_prediction)

__all__ = ["ALIASES", "COUNT_KEYS", "DETECTABLE", "KINDS", "PRED_COLS", "PRED_EXTRA", "PRIMARY", "SPOT_FOCUS",
           "SYSTEMS", "TRUE_EXTRA", "CaseSpec", "GeneratedCase", "Prediction", "System", "alias_ok", "applicable",
           "build_parser", "default_diagnose", "detectability", "fitted_primary", "generate_case", "load_case",
           "main", "markdown", "nominal_gap", "plan", "plot_confusion", "resolve_asset_path", "run_benchmark",
           "score", "to_prediction"]

# ============================================================================ runner
def _meta() -> dict:
    import jax

    return {"python": sys.version.split()[0], "mujoco": mujoco.__version__, "jax": jax.__version__,
            "numpy": np.__version__, "machine": platform.machine(), "node": platform.node(),
            "cpu_count": os.cpu_count(), "platform": jax.default_backend()}


def resolve_asset_path(path) -> str:
    """A case's model path, also when the case folder moved to another checkout: an absolute path
    that no longer exists is looked up under this checkout's ``assets/`` by its part after
    ``assets/``; anything else is returned unchanged (and fails loudly where it is opened)."""
    p = Path(path)
    if p.exists() or "assets" not in p.parts:
        return str(p)
    i = len(p.parts) - 1 - p.parts[::-1].index("assets")
    alt = ROOT.joinpath("assets", *p.parts[i + 1:])
    return str(alt) if alt.exists() else str(p)


def load_case(case_dir) -> dict:
    """``case_dir/case.json`` with its paths resolved: the model by :func:`resolve_asset_path`, each
    log relative to ``case_dir``. A legacy absolute log path (cases written before logs were stored
    relative) is replaced by the case folder's file of the same name whenever that exists, so a copied
    or moved case never reads a stale log left at the place it was generated."""
    case_dir = Path(case_dir)
    case = json.loads((case_dir / "case.json").read_text())
    logs = []
    for p in case["logs"]:
        p = Path(p)
        here = case_dir / (p.name if p.is_absolute() else p)
        logs.append(str(here if (here.exists() or not p.is_absolute()) else p))
    return {**case, "model": resolve_asset_path(case["model"]), "logs": logs}


def default_diagnose(case: Mapping, out_dir: Path, options: Mapping, *, html: bool = False,
                     resume_any_version: bool = False):
    """Run ``ddc.gap.diagnose`` on one case's model and logs (nothing else is passed) and keep its
    ``diagnosis.json`` and ``heldout_errors.npz`` next to the case (with ``html``, also the PNGs and
    ``report.html``). ``options``: ``DiagnoseConfig`` fields. Finished fits are kept in
    ``out_dir/fits_checkpoint.npz`` as they end, so a case interrupted mid-diagnosis resumes there
    (``resume_any_version``: also from a file of other library versions, e.g. another machine's)."""
    from ddc import gap
    from ddc.gap.checkpoint import CHECKPOINT_NAME

    cfg = gap.DiagnoseConfig(**{"progress": False, **dict(options)})
    model = resolve_asset_path(case["model"])
    logs = [gap.load_log(p, model=model, mapping=case.get("mapping") or None) for p in case["logs"]]
    diag = gap.diagnose(model, logs, cfg, checkpoint=Path(out_dir) / CHECKPOINT_NAME,
                        resume_any_version=resume_any_version)
    diag.write(out_dir, html=html)  # diagnosis.json + heldout_errors.npz (re-scoring without refitting)
    return diag.data


def _enable_compile_cache():
    """Use JAX's persistent compilation cache (``$JAX_COMPILATION_CACHE_DIR`` or ``<repo>/.jax_cache``):
    the diagnosis compiles one simulator per (model, log rate, window), minutes on a small CPU."""
    import jax

    if os.environ.get("DDC_NO_COMPILE_CACHE"):
        return
    if not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", os.environ.get("JAX_COMPILATION_CACHE_DIR", str(ROOT / ".jax_cache")))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def _load_json(p: Path, default):
    return json.loads(p.read_text()) if p.exists() else default


def run_benchmark(systems: Sequence[str], n_cases: int, seed: int, out, *, duration: float | None = None,
                  config: P.PlantConfig = P.PlantConfig(), diagnose: Callable | None = None,
                  diagnose_options: Mapping | None = None, generate_only: bool = False,
                  chunk: int = 4, progress: bool = True, shard: tuple[int, int] | None = None,
                  only: Sequence[str] | None = None, score_only: bool = False, redecide: bool = False,
                  redecide_overrides: Mapping | None = None, resume_any_version: bool = False) -> dict:
    """Plan, generate, diagnose (resumable) and score; returns the results dict.

    ``shard = (k, n)``: diagnose only the cases at plan positions ``k, k+n, ...`` (``0 <= k < n``),
    so that ``n`` independent processes can share one output folder (each case writes its own
    ``predictions/<id>.json``); ``only``: diagnose just these case ids; ``score_only``: diagnose
    nothing (re-score what is there, e.g. while other processes still run); ``redecide``: diagnose
    nothing, but re-derive every existing prediction's decision from its written diagnosis
    (``ddc.gap.redecide``: current decision rules, no refitting; wall times kept;
    ``redecide_overrides``: decision fields of ``DiagnoseConfig`` to change, e.g. an ablation
    ``{"stability_alpha": 0}``); ``resume_any_version``: the default diagnosis also resumes a case's
    fits checkpoint written under other library versions (another machine's). Scoring covers
    whatever predictions exist at the end (the report states ``n`` per system).
    """
    if shard is not None:
        k, n = (int(v) for v in shard)
        if not (n >= 1 and 0 <= k < n):
            raise ValueError(f"shard must be (k, n) with 0 <= k < n, got {shard!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    specs = plan(systems, n_cases, seed)
    labels_path = out / "labels.json"
    labels = _load_json(labels_path, {})
    seeds_there = sorted({v.get("seed") for v in labels.values() if v.get("seed") is not None} - {seed})
    if seeds_there:  # cases of two seeds in one folder would be merged into one score
        raise ValueError(f"{out} holds cases of seed {', '.join(map(str, seeds_there))}, not {seed}: "
                         f"pass that --seed or another --out")
    todo = [s for s in specs if s.case_id not in labels or "generation_error" in labels[s.case_id]
            or not (out / "cases" / s.case_id / "log.npz").exists()]
    if score_only or redecide:  # score what is there; never generate (or diagnose) new cases
        todo = []
    t_gen = time.time()
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None
    it = tqdm(todo, desc="generate", disable=not progress) if tqdm else todo
    for i, s in enumerate(it):
        try:
            g = generate_case(s, out, config, duration)
            labels[s.case_id] = g.labels
        except Exception as e:  # a plant that cannot run is reported, not fatal to the other cases
            import traceback

            labels[s.case_id] = {"case_id": s.case_id, "system": s.system, "kind": s.kind, "seed": s.seed,
                                 "index": s.index, "effects": [], "generation_error":
                                 f"{type(e).__name__}: {e}\n{traceback.format_exc()[-1500:]}"}
        if (i + 1) % chunk == 0 or i + 1 == len(todo):
            P.save_labels(labels_path, labels)
    gen_s = time.time() - t_gen
    meta = {"systems": list(systems), "cases": n_cases, "seed": seed, "duration": duration,
            "generation_errors": {k: v["generation_error"][:300] for k, v in labels.items() if "generation_error" in v},
            "plant": config.to_dict(), "versions": _meta(), "generate_s": gen_s,
            "models": {s: str(SYSTEMS[s].xml()) for s in systems}}
    if generate_only:
        return {"meta": meta, "n_generated": len(todo)}
    if diagnose is None:
        diagnose = functools.partial(default_diagnose, resume_any_version=resume_any_version)
        _enable_compile_cache()
    elif resume_any_version:
        raise ValueError("resume_any_version applies to the default diagnosis; pass it to your own diagnose")
    opts = dict(diagnose_options or {})
    pred_dir = out / "predictions"
    pred_dir.mkdir(exist_ok=True)
    specs = [s for s in specs if s.case_id in labels and "generation_error" not in labels[s.case_id]]
    pending = [s for s in specs if not (pred_dir / f"{s.case_id}.json").exists()]
    if only:
        unknown = sorted(set(only) - {s.case_id for s in specs})
        if unknown:
            raise ValueError(f"unknown case ids {unknown}; planned: {[s.case_id for s in specs][:5]}...")
        wanted = set(only)
        pending = [s for s in pending if s.case_id in wanted]
    if score_only or redecide:
        pending = []
    if redecide:
        from ddc.gap.diagnose import Diagnosis
        from ddc.gap.diagnose import redecide as _redecide

        for s in specs:
            pp, dd = pred_dir / f"{s.case_id}.json", out / "cases" / s.case_id / "diagnosis"
            if not (pp.exists() and (dd / "heldout_errors.npz").exists()):
                continue
            old = json.loads(pp.read_text())
            data = _redecide(dd, **dict(redecide_overrides or {}))
            Diagnosis(data=data).write(dd, html=False)  # the diagnosis' own writer (no arrays: npz kept)
            pred = to_prediction(data)
            pred.wall_s = finite_or_nan(old.get("wall_s"))
            pp.write_text(json.dumps(jsonable(pred.to_dict()), indent=1, default=str))
    if shard is not None:  # by position in the plan, so a shard's share never depends on timing
        mine = {s.case_id for s in specs[shard[0]::shard[1]]}
        pending = [s for s in pending if s.case_id in mine]
    it = tqdm(pending, desc="diagnose", disable=not progress) if tqdm else pending
    for s in it:
        case = load_case(out / "cases" / s.case_id)
        t0 = time.time()
        try:
            raw = diagnose(case, out / "cases" / s.case_id / "diagnosis", opts)
            pred = to_prediction(raw)
        except Exception as e:  # a crash is a wrong answer, not a stopped benchmark
            import traceback

            pred = Prediction([], "unexplained", error=f"{type(e).__name__}: {e}\n{traceback.format_exc()[-2000:]}")
        pred.wall_s = time.time() - t0
        (pred_dir / f"{s.case_id}.json").write_text(json.dumps(jsonable(pred.to_dict()), indent=1, default=str))
    preds = {s.case_id: Prediction.from_dict(json.loads((pred_dir / f"{s.case_id}.json").read_text()))
             for s in specs if (pred_dir / f"{s.case_id}.json").exists()}
    res = score({s.case_id: labels[s.case_id] for s in specs}, preds)
    res["meta"] = meta
    (out / "results.json").write_text(json.dumps(jsonable(res), indent=1))
    (out / "confusion.json").write_text(json.dumps(res["confusion"], indent=1))
    plot_confusion(res["confusion"], out / "confusion.png")
    (out / "results.md").write_text(markdown(res, meta))
    return res


def build_parser(ap: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    ap = ap or argparse.ArgumentParser(prog="ddc gap benchmark", description=__doc__.split("\n")[0])
    ap.add_argument("--systems", default="pendulum,cartpole,arm,rc_car,spot",
                    help=f"comma-separated, from {sorted(SYSTEMS)}")
    ap.add_argument("--cases", type=int, default=20, help="cases per system")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results/gap_benchmark")
    ap.add_argument("--duration", type=float, default=None, help="log length [s] (default per system)")
    ap.add_argument("--generate-only", action="store_true", help="write logs + labels, do not diagnose")
    ap.add_argument("--substeps", type=int, default=PlantConfig_default("substeps"))
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--only", default=None, metavar="ID,ID", help="diagnose only these case ids")
    ap.add_argument("--score-only", action="store_true", help="diagnose nothing; score the predictions there")
    ap.add_argument("--redecide", action="store_true",
                    help="diagnose nothing; re-derive each prediction's decision from its written diagnosis "
                         "(current rules, no refitting), then score")
    ap.add_argument("--redecide-set", action="append", default=[], metavar="FIELD=VALUE",
                    help="with --redecide: change a DiagnoseConfig decision field (e.g. stability_alpha=0); repeatable")
    ap.add_argument("--diagnose-set", action="append", default=[], metavar="FIELD=VALUE",
                    help="diagnose with this DiagnoseConfig field changed (e.g. numerics_correct=true); repeatable. "
                         "Each diagnosis.json records its config")
    ap.add_argument("--resume-any-version", action="store_true",
                    help="resume a case's fits checkpoint also when it was written under other library versions "
                         "(e.g. on another machine); such fits agree closely, not bit for bit")
    ap.add_argument("--shard", default=None, metavar="K/N",
                    help="diagnose only the cases at plan positions K, K+N, ... (N parallel processes, one folder)")
    return ap


def _parse_shard(text):
    if not text:
        return None
    try:
        k, n = (int(v) for v in str(text).split("/"))
    except ValueError:
        raise SystemExit(f"--shard expects K/N (e.g. 0/4), got {text!r}") from None
    if not (n >= 1 and 0 <= k < n):
        raise SystemExit(f"--shard expects 0 <= K < N, got {text!r}")
    return (k, n)


def _parse_sets(items, flag: str = "--redecide-set") -> dict:
    """``["stability_alpha=0", ...]`` → ``{"stability_alpha": 0.0}`` (true/false as bool; numbers as
    the field's default's type: int fields stay int)."""
    from ddc.gap.diagnose import DiagnoseConfig

    defaults = {f.name: getattr(DiagnoseConfig(), f.name) for f in dataclasses.fields(DiagnoseConfig)}
    out = {}
    for it in items:
        k, sep, v = str(it).partition("=")
        if not sep or k not in defaults:
            raise SystemExit(f"{flag} expects FIELD=VALUE with FIELD a DiagnoseConfig field, got {it!r}")
        out[k] = {"true": True, "false": False}.get(v.lower(), None)
        if out[k] is None:
            try:
                out[k] = float(v)
            except ValueError:
                raise SystemExit(f"{flag} {k}: not a number or true/false: {v!r}") from None
            if isinstance(defaults[k], int) and not isinstance(defaults[k], bool):
                if out[k] != int(out[k]):
                    raise SystemExit(f"{flag} {k}: an integer field, got {v!r}")
                out[k] = int(out[k])
    return out


def PlantConfig_default(name):
    return getattr(P.PlantConfig(), name)


def main(args=None) -> int:
    """CLI entry (``ddc gap benchmark ...``). ``args``: an argv list or a parsed namespace."""
    if args is None or isinstance(args, (list, tuple)):
        argv = list(args) if args is not None else None
        if argv and argv[0] == "--":  # `ddc gap benchmark -- --systems ...` (argparse REMAINDER quirk)
            argv = argv[1:]
        args = build_parser().parse_args(argv)
    systems = [s.strip() for s in str(args.systems).split(",") if s.strip()]
    cfg = dataclasses.replace(P.PlantConfig(), substeps=int(getattr(args, "substeps", P.PlantConfig().substeps)))
    res = run_benchmark(systems, int(args.cases), int(args.seed), args.out, duration=getattr(args, "duration", None),
                        config=cfg, generate_only=bool(getattr(args, "generate_only", False)),
                        progress=not getattr(args, "no_progress", False), shard=_parse_shard(getattr(args, "shard", None)),
                        only=[c for c in str(getattr(args, "only", "") or "").split(",") if c],
                        diagnose_options=_parse_sets(getattr(args, "diagnose_set", []) or [], "--diagnose-set"),
                        score_only=bool(getattr(args, "score_only", False)),
                        redecide=bool(getattr(args, "redecide", False)),
                        redecide_overrides=_parse_sets(getattr(args, "redecide_set", []) or []),
                        resume_any_version=bool(getattr(args, "resume_any_version", False)))
    if "single" in res:
        print(markdown(res, res["meta"]))
    else:
        print(json.dumps(jsonable(res["meta"]), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
