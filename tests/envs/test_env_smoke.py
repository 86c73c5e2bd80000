"""Smoke test of EVERY registered environment (``ddc.envs.names()``, colleagues' robots too):
reset and one step under ``jit``, finite outputs, determinism for a fixed key, declared sizes,
fixed ``info`` keys and the ``pack``/``unpack`` round trip.

One compiled reset and one compiled step per environment (module-scoped fixture; the conftest
keeps each environment's tests on one xdist worker), with XLA's default options: turning the
backend optimizations off halves the compile of small models but made the ``jaco`` step run for
minutes on this CPU. The same checks under ``vmap`` (a batch of 2 whose rows must equal the
unbatched calls) compile each model once more, 20-60 % more per model, and are ``slow``.
"""
import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ddc.envs as envs
from ddc._types import tree_finite

import _contract as C  # tests/envs is on sys.path (pytest rootdir-relative import)

NAMES = envs.names()
CLASSIC = ["pendulum", "pendulum_friction", "double_pendulum", "cartpole_friction", "cube", "quadrotor",
           "hopper", "planar_arm_2", "planar_arm_3", "planar_arm_4", "planar_arm_5"]
# Environments whose own test module compiles their step and runs the contract (tests/envs/_contract.py)
# on its states: here they are `slow` (30-50 s of compile each on the CI box, for checks already made).
DEDICATED = {"jaco": "test_arms", "panda": "test_arms", "ur5": "test_arms", "rc_car": "test_rc_car",
             "solo12": "test_solo12", "spot": "test_spot"}
# planar_arm_3..5 come from the generator that makes planar_arm_2 (ddc.envs.planar_arm; the assets are
# pinned to it by test_planar_arm_assets_match_generator), so the fast suite smoke-tests n = 2 only.
FAMILY = {"planar_arm_3": "planar_arm_2", "planar_arm_4": "planar_arm_2", "planar_arm_5": "planar_arm_2"}
PARAMS = [pytest.param(n, marks=pytest.mark.slow) if n in DEDICATED or n in FAMILY else n for n in NAMES]


def _test_actions(env) -> np.ndarray:
    """Two different in-bounds actions ``[2, nu]`` (a quarter range either side of the middle)."""
    lo, hi = np.asarray(env.action_low, float), np.asarray(env.action_high, float)
    finite = np.isfinite(lo) & np.isfinite(hi)
    mid = np.where(finite, 0.5 * (lo + hi), 0.0)
    quarter = np.where(finite, 0.25 * (hi - lo), 0.1)
    return np.stack([mid + quarter, mid - quarter])


@pytest.fixture(scope="module", params=PARAMS)
def run(request):
    env = envs.make(request.param)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    key = jax.random.PRNGKey(7)
    act = jnp.asarray(_test_actions(env)[0])

    def once():
        s0 = reset(key)
        return jax.block_until_ready((s0, step(s0, act)))

    first = once()
    return env, first, once()


def test_classic_envs_registered():
    missing = sorted(set(CLASSIC) - set(NAMES))
    assert not missing, f"classic environments not registered: {missing}"


def test_every_environment_meets_the_contract_in_the_fast_suite():
    """Each registered environment is smoke-tested here, or its DEDICATED module runs the contract,
    or it is a FAMILY member of a smoke-tested environment built by the same generator."""
    for name, base in FAMILY.items():
        assert name in NAMES and base in NAMES and base not in DEDICATED and base not in FAMILY, (name, base)
    for name, mod in DEDICATED.items():
        assert name in NAMES, f"DEDICATED names {name!r}, which is not registered"
        m = importlib.import_module(mod)
        assert hasattr(m, "test_env_contract"), f"{mod} must define test_env_contract for {name}"


def test_declared_sizes(run):
    env, (s0, s1), _ = run
    C.sizes(env, s0, s1)


def test_finite(run):
    env, (s0, s1), _ = run
    C.finite(env, s0, s1)


def test_deterministic(run):
    _, first, second = run
    C.deterministic(first, second)


def test_step_changes_state(run):
    env, (s0, s1), _ = run
    C.time_advances(env, s0, s1)


def test_info_keys_fixed(run):
    _, (s0, s1), _ = run
    C.info_keys_fixed(s0, s1)


def test_pack_unpack_roundtrip(run):
    env, (_, s1), _ = run
    C.pack_roundtrip(env, s1)


def test_planar_arm_assets_match_generator():
    from ddc._paths import asset
    from ddc.envs.planar_arm import ARM_SIZES, planar_arm_xml

    for n in ARM_SIZES:
        assert asset(f"planar_arm_{n}.xml").read_text() == planar_arm_xml(n), (
            f"assets/planar_arm_{n}.xml is stale: run python -m ddc.envs.planar_arm")


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_jit_vmap_rows_equal_unbatched_calls(name):
    """``vmap`` over a batch of 2 (two keys, two actions): each row equals the unbatched call."""
    env = envs.make(name)

    def f(keys, actions):
        s0 = jax.vmap(env.reset)(keys)
        s1 = jax.vmap(env.step)(s0, actions)
        return s0, s1, jax.vmap(env.pack)(s1.data)

    keys = jax.random.split(jax.random.PRNGKey(7), 2)
    acts = jnp.asarray(_test_actions(env))
    s0, s1, x1 = jax.jit(f)(keys, acts)
    assert x1.shape == (2, env.x_size) and s1.reward.shape == (2,) and bool(tree_finite(x1))
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    for i in range(2):
        r0 = reset(keys[i])
        r1 = step(r0, acts[i])
        for a, b in zip(jax.tree_util.tree_leaves((r0.obs, r1.obs, r1.reward, env.pack(r1.data))),
                        jax.tree_util.tree_leaves((s0.obs[i], s1.obs[i], s1.reward[i], x1[i]))):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-12)
