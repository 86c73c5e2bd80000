"""XLA flags ddc sets before JAX creates its CPU backend.

Why: with jaxlib 0.10.x on a small CPU (the 2-core CI box), a jitted function that runs two
*batched* LAPACK factorizations concurrently (``vmap`` of MJX's Newton solver or ``M``
factorization: ``lapack_dpotrf_ffi``) can deadlock. Each factorization is started inline on an
intra-op worker by the thunk executor and then blocks in ``ParallelBatchMap`` waiting for tasks
queued on the same pool; with as many concurrent factorizations as workers nobody is left to run
them (seen in gdb: both ``tf_XLAEigen`` threads in ``BlockingCounter::Wait`` under
``CholeskyFactorization``; ``ddc.gap`` on ``rc_car`` and the RDDP cube/quadrotor solves hung
forever in ``block_until_ready``). Turning off XLA CPU's concurrency-optimized scheduler removes
the concurrent factorizations; it changes scheduling only, not numerics.

Set ``DDC_KEEP_XLA_FLAGS=1`` to leave ``XLA_FLAGS`` untouched. Has no effect once the backend
exists (a user who initialised JAX first must add the flag themselves).
"""
from __future__ import annotations

import os

CPU_FLAGS = ("--xla_cpu_enable_concurrency_optimized_scheduler=false",)


def apply(environ=os.environ) -> str:
    """Append :data:`CPU_FLAGS` to ``XLA_FLAGS`` unless the user set that flag; returns the value."""
    cur = environ.get("XLA_FLAGS", "")
    if environ.get("DDC_KEEP_XLA_FLAGS"):
        return cur
    add = [f for f in CPU_FLAGS if f.split("=")[0] not in cur]
    if add:
        environ["XLA_FLAGS"] = " ".join([cur, *add]).strip()
    return environ.get("XLA_FLAGS", "")
