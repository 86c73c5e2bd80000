"""The ``ddc`` command.

    ddc gap diagnose --model M.xml --log a.npz [--log b.csv ...] [--map map.toml] --out DIR
    ddc gap benchmark [--systems ...] --out DIR
    ddc demo [--out DIR] [--quick] ...   the main end-to-end job (options: ddc demo --help)
    ddc reproduce [--only NAME]     experiment scripts under experiments/
    ddc bench [--only NAME]         benchmark scripts under benchmarks/
"""
from __future__ import annotations

import argparse
import importlib
import sys

from ddc._cli import add_passthrough, parse_args


def _gap(sub):
    p = sub.add_parser("gap", help="sim-to-real gap diagnosis")
    gsub = p.add_subparsers(dest="gap_command", required=True)
    try:
        from ddc.gap.cli import add_subcommands
    except ImportError as e:  # pragma: no cover - only while the gap package is incomplete
        raise SystemExit(f"ddc.gap is unavailable: {e}")
    add_subcommands(gsub)


def _runner(name):
    def run(args):
        mod = importlib.import_module(f"{name}.run_all")
        return mod.main(["--only", args.only] if args.only else [])

    return run


def _demo(args):
    from ddc import demo

    return demo.main(args.passthrough_args)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="ddc", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    _gap(sub)
    d = sub.add_parser("demo", help="the main end-to-end job", add_help=False)
    add_passthrough(d, "arguments for ddc.demo (--out DIR, --quick, --effects, --excite-s, --seed, --no-progress)")
    d.set_defaults(func=_demo)
    for name, help_ in (("reproduce", "run experiment scripts"), ("bench", "run benchmark scripts")):
        p = sub.add_parser(name, help=help_)
        p.add_argument("--only", default=None, help="substring of the script names to run")
        p.set_defaults(func=_runner("experiments" if name == "reproduce" else "benchmarks"))
    return ap


def main(argv=None) -> int:
    args = parse_args(build_parser(), argv)
    rc = args.func(args)
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
