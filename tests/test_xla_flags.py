"""ddc sets the XLA CPU settings that avoid the batched-LAPACK deadlocks (see ddc/_xla_flags.py)."""
import os
import subprocess
import sys
import textwrap

import pytest

from ddc import _xla_flags

FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"


def test_apply_appends_once_and_respects_the_user():
    env = {}
    assert _xla_flags.apply(env) == FLAG + "=false"
    assert _xla_flags.apply(env) == FLAG + "=false"  # idempotent
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    assert _xla_flags.apply(env) == "--xla_force_host_platform_device_count=4 " + FLAG + "=false"
    env = {"XLA_FLAGS": FLAG + "=true"}  # the user's own choice wins
    assert _xla_flags.apply(env) == FLAG + "=true"
    env = {"DDC_KEEP_XLA_FLAGS": "1"}
    assert _xla_flags.apply(env, cores=2) == "" and "XLA_FLAGS" not in env and "PJRT_NPROC" not in env


def test_apply_gives_the_cpu_pool_one_worker_more_than_the_cores():
    env = {}
    _xla_flags.apply(env, cores=2)
    assert env["PJRT_NPROC"] == "3"
    env = {}
    _xla_flags.apply(env, cores=1)  # one core: no concurrent fits, the pool stays as it was
    assert "PJRT_NPROC" not in env
    env = {"PJRT_NPROC": "8"}  # the user's own choice wins
    _xla_flags.apply(env, cores=2)
    assert env["PJRT_NPROC"] == "8"


@pytest.mark.skipif(_xla_flags.cpu_cores() < 2, reason="the deadlock needs a pool of >= 2 workers")
def test_threads_in_batched_lapack_calls_do_not_deadlock_after_import_ddc():
    """Two Python threads, each running a jitted vmapped triangular solve or Cholesky (what two
    concurrent candidate fits do inside MJX's solver). With XLA's default pool (one worker per core)
    this hangs within seconds on 2 cores (5 of 5 runs here, 2026-12-24); after ``import ddc`` the pool
    has a worker to spare."""
    code = textwrap.dedent("""
        import os, threading, ddc, jax, jax.numpy as jnp
        A = jax.random.normal(jax.random.PRNGKey(0), (1024, 48, 48))
        A = A @ jnp.swapaxes(A, 1, 2) + 48 * jnp.eye(48)
        L, b = jnp.tril(A), jnp.ones((1024, 48))
        solve = jax.jit(jax.vmap(lambda A, b: jax.scipy.linalg.solve_triangular(A, b, lower=True)))
        chol = jax.jit(jax.vmap(jnp.linalg.cholesky))
        solve(L, b).block_until_ready(); chol(A).block_until_ready()
        done = [0, 0]
        def work(k):
            for i in range(40):
                (solve(L, b + i) if k == 0 else chol(A + 1e-3 * i)).block_until_ready()
                done[k] += 1
        ts = [threading.Thread(target=work, args=(k,), daemon=True) for k in range(2)]
        [t.start() for t in ts]
        [t.join(timeout=60) for t in ts]
        from ddc import _xla_flags
        print(done, os.environ.get("PJRT_NPROC"), _xla_flags.max_threads(), flush=True)
        os._exit(0)
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("PJRT_NPROC", "DDC_KEEP_XLA_FLAGS")}
    env["JAX_PLATFORMS"] = "cpu"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    cores = _xla_flags.cpu_cores()
    assert out.stdout.split("\n")[-2] == f"[40, 40] {cores + 1} {cores}", (out.stdout, out.stderr[-2000:])


def test_importing_ddc_sets_the_flag_before_the_backend_starts():
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "DDC_KEEP_XLA_FLAGS")}
    code = "import os, ddc, jax; jax.devices(); print(os.environ['XLA_FLAGS'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert FLAG + "=false" in out.stdout
