"""Command line of the gap diagnosis.

    ddc gap diagnose --model M.xml --log a.npz [--log b.csv ...] [--map map.toml] [--effects E ...] --out DIR
    ddc gap benchmark ...        (forwarded to ``ddc.gap.benchmark.main(args)``)
    python -m ddc.gap.cli diagnose ...   (standalone, same options)

:func:`add_subcommands` adds ``diagnose`` and ``benchmark`` to an argparse sub-parser group (the
``ddc`` command's ``gap`` group). Each sets ``func``: ``diagnose`` runs :func:`run_diagnose`;
``benchmark`` imports ``ddc.gap.benchmark`` lazily and calls its ``main`` with every argument after
``benchmark``, unparsed (``args.passthrough_args``), so the benchmark defines its own options. Parse
with ``ddc._cli.parse_args``, which passes leading options through (argparse alone rejects them).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ddc._cli import add_passthrough, parse_args

__all__ = ["add_subcommands", "run_diagnose", "main"]


def _add_diagnose(sub):
    from ddc.gap.checkpoint import CHECKPOINT_NAME
    from ddc.gap.effects import EFFECT_NAMES

    p = sub.add_parser("diagnose", help="diagnose the sim-to-real gap of a model against logs",
                       description="Diagnose where, which and how far a nominal MuJoCo model disagrees with logs "
                                   "of the real system. Writes DIR/diagnosis.json, DIR/report.html and PNG plots.")
    p.add_argument("--model", required=True, help="MJCF file or registered ddc environment name")
    p.add_argument("--log", action="append", required=True, help="log file (.npz or .csv); repeat for several")
    p.add_argument("--map", default=None, help="TOML mapping of log names/units (see ddc.gap.logs)")
    p.add_argument("--effects", nargs="+", default=None, choices=list(EFFECT_NAMES), metavar="EFFECT",
                   help=f"effects to try (default: all): {', '.join(EFFECT_NAMES)}")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--window", type=float, default=0.3, help="window length [s] (default 0.3)")
    p.add_argument("--heldout", type=float, default=0.3, help="held-out fraction of time blocks (default 0.3)")
    p.add_argument("--gradient", choices=("jacfwd", "fd"), default=None,
                   help="Jacobian: MJX forward mode (jacfwd) or finite differences (fd)")
    p.add_argument("--refine-starts", type=int, default=None, metavar="K",
                   help="descend from the K best starts of each multi-start candidate (default 3; 1 took "
                        "1/1.5 of the time on an RC-car log)")
    p.add_argument("--backlash-scan", type=int, default=None, metavar="K",
                   help="backlash starts: each actuator's gap alone at K values, at three rotors (default 30; "
                        "0 leaves them out)")
    p.add_argument("--numerics-correct", action="store_true",
                   help="take the model timestep's own error (the model at its step against the model at a "
                        "quarter of it, from the logged starts and controls) out of the fitted targets")
    p.add_argument("--sim-substeps", type=int, default=None, metavar="K",
                   help="simulate the model at its timestep / K (default 1); for a model whose own step "
                        "moves its predictions by many noise floors (the report's numerics note)")
    p.add_argument("--shape-z", type=float, default=None, metavar="Z",
                   help="a viscous-damping answer whose joint's implied force grows as v|v| at Z standard "
                        "errors is 'unexplained' (a quadratic drag's look-alike; default 5, 0 turns it off)")
    p.add_argument("--simex", action="store_true",
                   help="correct each fit for the noise of its windows' measured initial states (SIMEX, three "
                        "noise draws; about a third more fitting time; off by default)")
    p.add_argument("--no-adequacy-fallback", action="store_true",
                   help="when the top-scored candidate leaves more than 5 noise floors, answer 'unexplained' "
                        "even if a lower-scored significant candidate explains the held-out windows down to "
                        "the noise (the rule before the fallback)")
    p.add_argument("--no-blackbox", action="store_true", help="skip the GRU black-box model")
    p.add_argument("--resample", action="store_true", help="resample jittery time axes onto a uniform grid")
    p.add_argument("--no-html", action="store_true", help="write diagnosis.json only")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--fresh", action="store_true",
                   help=f"refit everything: ignore DIR/{CHECKPOINT_NAME}, where each finished fit is kept so "
                        "that an interrupted run started again with the same inputs resumes")
    p.add_argument("--resume-any-version", action="store_true",
                   help=f"also resume DIR/{CHECKPOINT_NAME} when it differs from this run only in the library "
                        "versions (another machine's Python/JAX/MuJoCo); such fits agree closely, not bit for bit")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run_diagnose)
    return p


def run_diagnose(args) -> int:
    """Run ``diagnose`` from parsed arguments; prints the summary; returns an exit code."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from ddc.gap.checkpoint import CHECKPOINT_NAME
    from ddc.gap.diagnose import DiagnoseConfig, diagnose
    from ddc.gap.logs import LogError

    kw = {}
    if args.effects:
        kw["effects"] = tuple(args.effects)
    if args.gradient:
        kw["gradient"] = args.gradient
    if args.refine_starts is not None:
        kw["refine_starts"] = args.refine_starts
    if args.backlash_scan is not None:
        kw["backlash_scan"] = args.backlash_scan
    if args.numerics_correct:
        kw["numerics_correct"] = True
    if args.sim_substeps is not None:
        kw["sim_substeps"] = args.sim_substeps
    if args.shape_z is not None:
        kw["shape_z"] = args.shape_z
    if getattr(args, "simex", False):
        kw["simex"] = True
    if getattr(args, "no_adequacy_fallback", False):
        kw["adequacy_fallback"] = False
    try:  # a bad option value (DiagnoseConfig's ValueError) is reported like a bad log
        cfg = DiagnoseConfig(window_s=args.window, heldout_fraction=args.heldout, blackbox=not args.no_blackbox,
                             mapping=args.map, resample=args.resample, progress=not args.quiet, seed=args.seed, **kw)
        ckpt = Path(args.out) / CHECKPOINT_NAME
        if args.fresh and ckpt.exists():
            ckpt.unlink()
        diag = diagnose(args.model, args.log, cfg, checkpoint=ckpt,
                        resume_any_version=bool(getattr(args, "resume_any_version", False)))
    except (LogError, FileNotFoundError, ValueError) as e:
        print(f"ddc gap diagnose: error: {e}", file=sys.stderr)
        return 2
    paths = diag.write(args.out, html=not args.no_html)
    print(diag.summary())
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return 0


def _run_benchmark(args) -> int:
    from ddc.gap import benchmark  # written separately; imported only when asked for

    return int(benchmark.main(list(args.passthrough_args)) or 0)


def add_subcommands(subparsers) -> None:
    """Add ``diagnose`` and ``benchmark`` to ``subparsers`` (from ``parser.add_subparsers()``)."""
    _add_diagnose(subparsers)
    b = subparsers.add_parser("benchmark", help="withheld-effect benchmark of the diagnosis (ddc.gap.benchmark)",
                              add_help=False)
    add_passthrough(b, "arguments for ddc.gap.benchmark")
    b.set_defaults(func=_run_benchmark)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ddc.gap.cli", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="gap_command", required=True)
    add_subcommands(sub)
    args = parse_args(ap, argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
