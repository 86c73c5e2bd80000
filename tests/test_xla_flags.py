"""ddc sets the XLA CPU flag that avoids the batched-LAPACK deadlock (see ddc/_xla_flags.py)."""
import os
import subprocess
import sys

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
    assert _xla_flags.apply(env) == "" and "XLA_FLAGS" not in env


def test_importing_ddc_sets_the_flag_before_the_backend_starts():
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "DDC_KEEP_XLA_FLAGS")}
    code = "import os, ddc, jax; jax.devices(); print(os.environ['XLA_FLAGS'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert FLAG + "=false" in out.stdout
