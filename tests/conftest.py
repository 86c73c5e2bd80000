"""Test configuration: float64 everywhere (gradient checks need it) and a persistent compile cache.

Keep compiled functions in module-scoped fixtures: on the 2-core CI box one ``jit(mjx.step)``
costs seconds.
"""
import os
from pathlib import Path

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir",
                  os.environ.get("JAX_COMPILATION_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".jax_cache")))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
os.environ.setdefault("MUJOCO_GL", "disable")


def _module_fixture_group(item) -> str | None:
    """``module::fixture=param,...`` (or ``module::``) for a test that uses a module-scoped fixture, else None.

    A module-scoped fixture holds compiled functions that cost tens of seconds each on the CI box.
    Under ``pytest -n 2`` xdist hands a module's tests to both workers, and each worker then builds
    the fixture again (tests/test_parallel.py's 4-device subprocess ran twice, ~60 s each). With
    ``--dist loadgroup`` (the Makefile's) the tests of one fixture instance stay on one worker.
    """
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    names = sorted(n for n, defs in info.name2fixturedefs.items()
                   if defs and defs[-1].scope == "module" and defs[-1].baseid)  # baseid "": a plugin's
    if not names:
        return None
    # One group per module, split by the values of its parametrized module fixtures only (one
    # group per smoke-tested environment), so no module fixture is built on two workers.
    callspec = getattr(item, "callspec", None)
    params = callspec.params if callspec is not None else {}
    tag = ",".join(f"{n}={params[n]}" for n in names if n in params)
    return f"{item.module.__name__}::{tag}"


@pytest.hookimpl(tryfirst=True)  # before xdist's own hook reads the xdist_group marks
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            group = _module_fixture_group(item)
            if group is not None:
                item.add_marker(pytest.mark.xdist_group(group))
