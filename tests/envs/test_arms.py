"""UR5 / Panda / Jaco environments: reset/step, observation = DH kinematics, torques drive the right joint.

On this CPU one ``jit(mjx.step)`` of an arm costs ~10 s of compile and ``env.reset`` (``mjx.forward``)
as much again, so the fast tests start from the reset hooks evaluated on the host (MuJoCo C
``mj_forward`` + ``mjx.put_data``) and compile only ``step``; the jitted ``env.reset`` is in a slow test.
"""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import _contract as C  # tests/envs is on sys.path (pytest rootdir-relative import)
import ddc.envs
from ddc.envs.arms import ArmEnv
from ddc.envs.base import State

ROBOTS = ("ur5", "panda", "jaco")


def _host_reset(env, key):
    """``env.reset(key)`` without compiling ``mjx.forward``: same hooks, forward pass in MuJoCo C."""
    qpos, qvel = env.initial_qpos_qvel(key)
    d = mujoco.MjData(env.mj_model)
    d.qpos[:], d.qvel[:] = np.asarray(qpos), np.asarray(qvel)
    mujoco.mj_forward(env.mj_model, d)
    data = mjx.put_data(env.mj_model, d)
    info = env.init_info()
    z = jnp.zeros((), data.qpos.dtype)
    return State(data, env.observation(data, info), z, jnp.zeros((), bool), info)


@pytest.fixture(scope="module", params=ROBOTS)
def arm(request):
    """env, initial state, and the states after one step under each torque probe (one jit per arm).

    Probes: row 0 zero torque, row 1 + j: +20 % of joint j's torque limit.
    """
    env = ddc.envs.make(request.param)
    n = env.action_size
    acts = np.vstack([np.zeros(n), 0.2 * np.diag(env.action_high)])
    s0 = _host_reset(env, jax.random.PRNGKey(0))
    step = jax.jit(env.step)  # a Python loop over probes: vmap would add ~60 % compile time
    s1 = [step(s0, jnp.asarray(a)) for a in acts]
    again = step(s0, jnp.asarray(acts[0]))  # the smoke contract's determinism check
    return request.param, env, s0, acts, jax.tree_util.tree_map(lambda *x: jnp.stack(x), *s1), (s1[0], again)


def test_reset_and_step(arm):
    robot, env, s0, acts, s1, _ = arm
    n = env.mj_model.nq
    assert isinstance(env, ArmEnv) and env.action_size == n == env.chain.n
    assert s0.obs.shape == (2 * n + 6,) == (env.obs_size,)
    np.testing.assert_allclose(s0.obs[:n], env.q_home)
    assert s1.obs.shape == (n + 1, 2 * n + 6)
    assert np.all(np.isfinite(s1.obs)) and np.all(np.isfinite(s1.reward))
    assert np.all(s1.info["step"] == 1) and not np.any(s1.done)
    assert abs(float(s1.data.time[0]) - env.dt) < 1e-12 and env.dt == pytest.approx(0.02)
    # The observed end effector (DH fk) is MuJoCo's site "ee" at the new joint angles.
    m, d = env.mj_model, mujoco.MjData(env.mj_model)
    for k in range(n + 1):
        d.qpos[:] = np.asarray(s1.data.qpos[k])
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(s1.obs[k, 2 * n:2 * n + 3], d.site_xpos[m.site("ee").id], atol=1e-9)
        np.testing.assert_allclose(s1.obs[k, 2 * n + 3:], env.target - d.site_xpos[m.site("ee").id], atol=1e-9)
    # reward = -distance - ctrl cost; zero torque: pure distance
    np.testing.assert_allclose(s1.reward[0], -np.linalg.norm(s1.obs[0, 2 * n + 3:]), atol=1e-5)


def test_env_contract(arm):
    """The every-environment smoke contract (tests/envs/_contract.py), on this module's compiled step."""
    _, env, s0, _, _, (s1, again) = arm
    C.check_all(env, s0, s1, again)


def test_torque_moves_expected_joint(arm):
    r"""Torque on actuator j changes q along column j of M^{-1}: from rest, semi-implicit Euler gives
    Δq ≈ h² N(N+1)/2 · M^{-1} e_j τ_j after N substeps (gravity cancels against the zero-torque run)."""
    robot, env, s0, acts, s1, _ = arm
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = env.q_home
    mujoco.mj_forward(m, d)
    h, N = m.opt.timestep, env.n_substeps
    dq_all = np.asarray(s1.data.qpos[1:] - s1.data.qpos[0])
    for j in range(env.action_size):
        e = np.zeros(m.nv)
        e[j] = acts[1 + j, j]
        pred = np.zeros(m.nv)
        mujoco.mj_solveM(m, d, pred.reshape(1, -1), e.reshape(1, -1))
        pred *= h * h * N * (N + 1) / 2
        dq = dq_all[j]
        assert dq[j] > 0, f"{robot}: +torque on joint {j} moved it by {dq[j]}"
        cos = dq @ pred / (np.linalg.norm(dq) * np.linalg.norm(pred))
        assert cos > 0.99, f"{robot}: joint {j} response direction off (cos {cos:.4f})"
        assert dq[j] == pytest.approx(pred[j], rel=0.1)


def test_gravity_compensation_and_config_errors():
    env = ArmEnv("panda", gravity_compensation=True)
    m, d = env.mj_model, mujoco.MjData(env.mj_model)
    d.qpos[:] = env.q_home
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qacc, 0, atol=1e-8)  # at rest and torque-free: gravity is cancelled
    with pytest.raises(ValueError, match="robot"):
        ArmEnv("kuka")
    with pytest.raises(ValueError, match="target"):
        ddc.envs.make("ur5", target=[0.1, 0.2])
    assert {"ur5", "panda", "jaco"} <= set(ddc.envs.names())


@pytest.mark.slow
@pytest.mark.parametrize("robot", ROBOTS)
def test_jitted_reset_matches_host_reset(robot):
    env = ddc.envs.make(robot, reset_noise=0.05)
    key = jax.random.PRNGKey(3)
    s = jax.jit(env.reset)(key)
    h = _host_reset(env, key)
    np.testing.assert_allclose(s.obs, h.obs, atol=1e-9)
    np.testing.assert_allclose(s.data.qacc, h.data.qacc, rtol=1e-6, atol=1e-6)
    lo, hi = env.q_low, env.q_high
    assert np.all(s.data.qpos >= lo) and np.all(s.data.qpos <= hi)
