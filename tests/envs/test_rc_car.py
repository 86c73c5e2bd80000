"""rc_car: drives straight, turns left for δ > 0, drifts on a low-friction floor, grips on a high one.

One ``jit(env.step)`` serves every scenario (the floor friction is a run-time ``geom_friction``
override); initial states come from the reset hooks without the forward pass (``step`` recomputes it), so
``mjx.forward`` is not compiled (the jitted ``env.reset`` is checked in a slow test).
"""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import _contract as C  # tests/envs is on sys.path (pytest rootdir-relative import)
import ddc.envs
from ddc.envs.base import State
from ddc.envs.rc_car import RCCarEnv, car_state, slip_angle

T = 40  # control steps of 0.05 s = 2 s of simulation
SCENARIOS = {  # name: (floor friction, throttle, steering [rad])
    "straight": (1.0, 1.0, 0.0),
    "drift": (0.3, 1.0, 0.4),  # full throttle, full lock, low grip
    "grip": (1.0, 0.3, 0.2),  # moderate speed (~1.9 m/s), high grip
}


def _host_reset(env, key):
    """``env.reset`` minus its ``mjx.forward`` (``step`` recomputes every derived quantity)."""
    qpos, qvel = env.initial_qpos_qvel(key)
    data = mjx.make_data(env.mjx_model).replace(qpos=qpos, qvel=qvel)
    info = env.init_info()
    z = jnp.zeros((), data.qpos.dtype)
    return State(data, env.observation(data, info), z, jnp.zeros((), bool), info)


@pytest.fixture(scope="module")
def runs():
    env = ddc.envs.make("rc_car")
    step = jax.jit(env.step)
    s0 = _host_reset(env, jax.random.PRNGKey(0))
    nominal = {"geom_friction": env.mjx_model.geom_friction}
    a = jnp.array([0.5, 0.1])
    out = {"contract": (s0, step(s0, a, nominal), step(s0, a, nominal))}  # the smoke contract (test_env_contract)
    for name, (mu, thr, steer) in SCENARIOS.items():
        params = {"geom_friction": env.mjx_model.geom_friction.at[env.floor_geom, 0].set(mu)}
        s, obs, beta = s0, [], []
        for _ in range(T):
            s = step(s, jnp.array([thr, steer]), params)
            obs.append(np.asarray(s.obs))
            beta.append(float(s.info["slip_angle"]))
        out[name] = (np.array(obs), np.degrees(np.array(beta)), s)
    return env, out


def test_env_contract(runs):
    """The every-environment smoke contract (tests/envs/_contract.py), on this module's compiled step."""
    env, out = runs
    C.check_all(env, *out["contract"])


def test_spaces_and_state(runs):
    env, out = runs
    assert env.action_size == 2 and env.obs_size == 6 and env.dt == pytest.approx(0.05)
    np.testing.assert_allclose(env.action_low, [-1, -0.4])
    obs, _, s = out["straight"]
    assert np.all(np.isfinite(obs)) and obs.shape == (T, 6)
    assert int(s.info["step"]) == T and abs(float(s.data.time) - 2.0) < 1e-9
    # the observation is the state from qpos/qvel; body-frame velocity = R^T v (MuJoCo C check)
    m, d = env.mj_model, mujoco.MjData(env.mj_model)
    d.qpos[:], d.qvel[:] = np.asarray(out["drift"][2].data.qpos), np.asarray(out["drift"][2].data.qvel)
    mujoco.mj_forward(m, d)
    v6 = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, m.body("chassis").id, v6, 1)  # local frame
    np.testing.assert_allclose(out["drift"][0][-1, 3:5], v6[3:5], atol=1e-9)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, m.body("chassis").id, v6, 0)  # world frame
    np.testing.assert_allclose(out["drift"][0][-1, 5], v6[2], atol=1e-9)


def test_drives_straight_under_throttle(runs):
    obs, beta, _ = runs[1]["straight"]
    assert obs[-1, 3] > 5.0, f"forward speed {obs[-1, 3]:.2f} m/s"  # 7.5 m/s no-slip top speed
    assert np.all(np.diff(obs[:, 0]) > 0)  # monotone progress along +x
    assert np.max(np.abs(obs[:, 5])) < 1e-3 and np.max(np.abs(obs[:, 1])) < 1e-3  # no yaw, no drift sideways
    assert np.max(np.abs(beta)) < 0.1


def test_positive_steering_turns_left(runs):
    obs, _, _ = runs[1]["grip"]
    assert np.all(obs[T // 2:, 5] > 0.5), "yaw rate should be positive (counter-clockwise) for δ > 0"
    assert obs[-1, 1] > 0.5 and obs[-1, 2] > 1.0  # moved to +y, heading turned CCW
    # near-kinematic turn: ψ̇ ≈ v tan δ / L within 20 % at this low lateral acceleration
    v, L = obs[-1, 3], 0.257
    assert obs[-1, 5] == pytest.approx(v * np.tan(0.2) / L, rel=0.2)


def test_drifts_on_low_friction_but_grips_on_high(runs):
    t = (np.arange(T) + 1) * 0.05
    _, beta_drift, _ = runs[1]["drift"]
    _, beta_grip, _ = runs[1]["grip"]
    late = t >= 1.0
    frac = np.mean(np.abs(beta_drift[late]) > 20.0)
    assert frac >= 0.8, f"|β| > 20° for only {frac:.0%} of the last second (β = {np.round(beta_drift[late])})"
    # grip: β stays near the kinematic value atan(l_r/L tan δ) ≈ 5.7° at the mid-axle reference point
    assert np.max(np.abs(beta_grip[t >= 0.5])) < 8.0, f"grip |β| max {np.max(np.abs(beta_grip)):.1f}°"


def test_slip_angle_is_finite_at_rest():
    g = jax.grad(lambda v: slip_angle(v[0], v[1]))(jnp.zeros(2))
    assert np.all(np.isfinite(g)) and np.all(g == 0)
    np.testing.assert_allclose(slip_angle(3.0, 3.0), np.pi / 4, rtol=2e-3)  # faded only below ~0.1 m/s
    assert float(slip_angle(1e-3, 1e-3)) < 1e-3
    qpos = jnp.array([0, 0, 0.05, 1, 0, 0, 0.0])
    qvel = jnp.zeros(6)
    jac = jax.jit(jax.jacrev(lambda qv: car_state(qpos, qv)))(qvel)
    assert np.all(np.isfinite(jac))


def test_floor_friction_config():
    env = RCCarEnv(floor_friction=0.25)
    assert env.mj_model.geom_friction[env.floor_geom, 0] == pytest.approx(0.25)
    assert float(env.mjx_model.geom_friction[env.floor_geom, 0]) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="floor_friction"):
        RCCarEnv(floor_friction=-1.0)
    assert "rc_car" in ddc.envs.names()


@pytest.mark.slow
def test_jitted_reset_and_gradient_through_steps():
    env = ddc.envs.make("rc_car", mode="differentiable", reset_noise=0.1)
    s0 = jax.jit(env.reset)(jax.random.PRNGKey(1))
    h = _host_reset(env, jax.random.PRNGKey(1))
    np.testing.assert_allclose(s0.obs, h.obs, atol=1e-12)

    def speed_after(thr):
        s = s0
        for _ in range(3):
            s = env.step(s, jnp.array([thr, 0.1]))
        return s.obs[3]

    g = jax.jit(jax.grad(speed_after))(0.5)
    assert np.isfinite(g) and g > 0  # more throttle, more speed
