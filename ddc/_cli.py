"""Argument parsing shared by the ``ddc`` commands."""
from __future__ import annotations

import argparse

PASSTHROUGH = "passthrough_args"


def add_passthrough(parser: argparse.ArgumentParser, help: str) -> None:
    """Give a subcommand's ``parser`` every argument after the subcommand's name, options included,
    as ``args.passthrough_args`` (a list for another module's own ``main``). Parse with
    :func:`parse_args`."""
    parser.add_argument(PASSTHROUGH, nargs=argparse.REMAINDER, help=help)


def parse_args(ap: argparse.ArgumentParser, argv=None) -> argparse.Namespace:
    """``ap.parse_args(argv)``, except that a subcommand made with :func:`add_passthrough` receives its
    leading options too. argparse alone hands ``ddc demo --out X`` the error "unrecognized arguments:
    --out": a ``REMAINDER`` positional collects only from the first positional token on, and the
    options before it go back to the parent parser. Every unknown token comes before that first
    positional token, so prepending the unknown tokens to the remainder restores the original order."""
    args, extra = ap.parse_known_args(argv)
    if extra:
        if not hasattr(args, PASSTHROUGH):
            ap.error("unrecognized arguments: " + " ".join(extra))
        setattr(args, PASSTHROUGH, list(extra) + list(getattr(args, PASSTHROUGH) or []))
    return args
