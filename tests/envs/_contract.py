"""The smoke contract that every registered environment meets, as checks on states it produced.

``s0`` is a reset state, ``s1`` the state ``n_steps`` control steps later, ``s1_again`` the same
call repeated (determinism; ``None`` where the caller has no repeat). ``tests/envs/test_env_smoke.py``
compiles reset and step for each environment and runs these checks; a test module that already
compiles an environment's step for its own physics checks runs them on its own states instead
(``DEDICATED`` in the smoke module lists those environments and modules), so that no model is
compiled twice for the same contract.
"""
import jax
import numpy as np

from ddc._types import tree_finite


def sizes(env, s0, s1):
    assert s0.obs.shape == (env.obs_size,) and s1.obs.shape == (env.obs_size,)
    assert np.shape(s1.reward) == () and np.shape(s1.done) == ()
    assert env.pack(s1.data).shape == (env.x_size,)
    assert env.action_low.shape == env.action_high.shape == (env.action_size,)
    assert np.all(env.action_low <= env.action_high)
    assert env.dt > 0 and isinstance(env.n_substeps, int)


def finite(env, s0, s1):
    for what, tree in (("reset obs", s0.obs), ("step obs", s1.obs), ("reward", s1.reward),
                       ("qpos", s1.data.qpos), ("qvel", s1.data.qvel), ("x", env.pack(s1.data))):
        assert bool(tree_finite(tree)), f"non-finite {what}"


def deterministic(s1, s1_again):
    for a, b in zip(jax.tree_util.tree_leaves(s1), jax.tree_util.tree_leaves(s1_again)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def time_advances(env, s0, s1, n_steps=1):
    np.testing.assert_allclose(np.asarray(s1.data.time) - np.asarray(s0.data.time), n_steps * env.dt, rtol=1e-6)


def info_keys_fixed(s0, s1):
    assert set(s0.info) == set(s1.info)
    assert jax.tree_util.tree_structure(s0) == jax.tree_util.tree_structure(s1)
    for k in s0.info:
        a, b = jax.tree_util.tree_leaves(s0.info[k]), jax.tree_util.tree_leaves(s1.info[k])
        assert [(x.shape, x.dtype) for x in a] == [(y.shape, y.dtype) for y in b], k


def pack_roundtrip(env, s1):
    x1 = env.pack(s1.data)
    np.testing.assert_array_equal(np.asarray(x1), np.asarray(env.pack(env.unpack(x1))))


def check_all(env, s0, s1, s1_again=None, n_steps=1):
    sizes(env, s0, s1)
    finite(env, s0, s1)
    if s1_again is not None:
        deterministic(s1, s1_again)
    time_advances(env, s0, s1, n_steps)
    info_keys_fixed(s0, s1)
    pack_roundtrip(env, s1)


def row(tree, i):
    """Row ``i`` of a batched pytree."""
    return jax.tree_util.tree_map(lambda a: a[i], tree)
