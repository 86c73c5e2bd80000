"""XLA settings ddc makes before JAX creates its CPU backend.

Why: with jaxlib 0.10.x on a small CPU (the 2-core CI box), batched LAPACK calls can deadlock.
A batched factorization or triangular solve (``vmap`` of MJX's Newton solver or ``M``
factorization: ``lapack_dpotrf_ffi``, ``lapack_dtrsm_ffi``) is started inline on a worker of the
CPU client's intra-op pool and then blocks in ``ParallelBatchMap``, waiting for tasks queued on
that same pool. With as many such calls in flight as the pool has workers, nobody is left to run
the tasks. Two ways to get there, two settings:

1. **Inside one executable**: XLA CPU's concurrency-optimized scheduler runs two factorizations
   at once (seen in gdb: both ``tf_XLAEigen`` threads in ``BlockingCounter::Wait`` under
   ``CholeskyFactorization``; ``ddc.gap`` on ``rc_car`` and the RDDP cube/quadrotor solves hung
   in ``block_until_ready``). ``CPU_FLAGS`` turns that scheduler off; it changes scheduling only,
   not numerics.
2. **Across Python threads**: ``ddc.gap.diagnose`` fits candidates in threads (``fit_workers``,
   one per core). On 2 cores, two threads each in a batched solve hold both workers of a 2-worker
   pool (seen in gdb on spot, 2026-12-24: one ``tf_XLAEigen`` thread in ``lapack_dtrsm_ffi`` ->
   ``ParallelBatchMap`` -> ``BlockingCounter::Wait``, both fit threads in ``BlockUntilReady``,
   every other worker idle; ``tests/test_xla_flags.py`` reproduces it in a few seconds with two
   threads and a vmapped ``solve_triangular``/``cholesky``). The pool's size is the CPU client's
   thread count, which ``PJRT_NPROC`` sets (default: the cores this process may use). ddc sets it
   to cores + 1 where there are at least two cores, and caps its own threads at pool − 1
   (:func:`max_threads`), so one worker is always free. A process pinned to one core (the
   benchmark's) is left as it is: it runs no concurrent fits.

Set ``DDC_KEEP_XLA_FLAGS=1`` to leave ``XLA_FLAGS`` and ``PJRT_NPROC`` untouched. Neither has an
effect once the backend exists (a user who initialised JAX first must set them themselves;
:func:`max_threads` then assumes the default pool).
"""
from __future__ import annotations

import os
import sys

CPU_FLAGS = ("--xla_cpu_enable_concurrency_optimized_scheduler=false",)

_state = {"pool": None}  # the intra-op pool size the CPU backend was (or will be) created with, if known


def cpu_cores() -> int:
    """The CPU cores this process may use (its affinity)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (macOS, Windows)
        return os.cpu_count() or 1


def _backend_started() -> bool:
    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge
        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # pragma: no cover (a jax without it: assume the worst)
        return True


def apply(environ=os.environ, cores: int | None = None) -> str:
    """Append :data:`CPU_FLAGS` to ``XLA_FLAGS`` unless the user set that flag, and set ``PJRT_NPROC``
    to ``cores + 1`` (``cores``: this process' CPU affinity) unless it is set or ``cores < 2``;
    returns ``XLA_FLAGS``."""
    cur = environ.get("XLA_FLAGS", "")
    if environ.get("DDC_KEEP_XLA_FLAGS"):
        return cur
    add = [f for f in CPU_FLAGS if f.split("=")[0] not in cur]
    if add:
        environ["XLA_FLAGS"] = " ".join([cur, *add]).strip()
    cores = cpu_cores() if cores is None else int(cores)
    if "PJRT_NPROC" not in environ and cores >= 2:
        environ["PJRT_NPROC"] = str(cores + 1)
    if environ is os.environ and not _backend_started():
        nproc = environ.get("PJRT_NPROC", "")
        _state["pool"] = int(nproc) if nproc.isdigit() and int(nproc) > 0 else cores
    return environ.get("XLA_FLAGS", "")


def max_threads() -> int:
    """How many Python threads may run CPU computations at once without the deadlock of 2. above:
    one less than the intra-op pool (its size as set before the backend started, else the cores),
    at least 1."""
    pool = _state["pool"] if _state["pool"] is not None else cpu_cores()
    return max(1, pool - 1)
