r"""Withheld-effect benchmark of ``ddc.gap.diagnose`` (see ``ddc/gap/benchmark.py`` for the method).

A higher-fidelity MuJoCo C plant (``ddc/gap/plant.py``: 4x finer step, 100 solver iterations,
encoder quantization, sensor noise) injects one or two library effects with random magnitudes,
none, or an effect that is not in the library; the diagnosis sees only the nominal MJCF and the
logs; a scorer compares its answer with the withheld labels (``labels.json``).

Run:
    python -m benchmarks.gap_benchmark --out benchmarks/results/gap_benchmark [--quick]
    python -m benchmarks.gap_benchmark --systems pendulum,cartpole,arm,rc_car,spot --cases 20 --seed 0
It is resumable: re-running with the same ``--out`` skips cases already diagnosed.
``--quick`` = pendulum, 4 cases, 12 s logs (about 5 min on a 2-core CPU, most of it the one-time
MJX compilation; JAX's persistent compile cache makes a rerun faster).
Writes ``results.json`` (metrics + config + versions + machine), ``results.md``, ``confusion.png``,
``confusion.json``, ``labels.json``, ``cases/<id>/{case.json,log.npz}``, ``predictions/<id>.json``.
"""
from __future__ import annotations

import argparse
import sys

from ddc.gap import benchmark as B

QUICK = dict(systems="pendulum", cases=4, duration=12.0)


def main(argv=None) -> int:
    import faulthandler
    import signal

    if hasattr(signal, "SIGUSR1"):  # `kill -USR1 <pid>` prints every thread's stack to stderr (hang diagnosis)
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    ap = B.build_parser(argparse.ArgumentParser(prog="benchmarks.gap_benchmark", description=__doc__.split("\n")[0]))
    ap.set_defaults(out="benchmarks/results/gap_benchmark")
    ap.add_argument("--quick", action="store_true", help="pendulum, 4 cases, 12 s logs")
    args = ap.parse_args(argv)
    if args.quick:
        args.systems, args.cases = QUICK["systems"], min(args.cases, QUICK["cases"])
        args.duration = args.duration or QUICK["duration"]
        if args.out == "benchmarks/results/gap_benchmark":
            args.out = "benchmarks/results/gap_benchmark_quick"
    return B.main(args)


if __name__ == "__main__":
    sys.exit(main())
