"""solo12: mass and dimensions from the ODRI URDF, stands under a PD hold, collapses without it."""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import _contract as C  # tests/envs is on sys.path (pytest rootdir-relative import)
import ddc._paths
import ddc.envs
from ddc.envs.base import State
from ddc.envs.solo12 import TAU_MAX, Solo12Env
from ddc.kinematics import quat_to_mat

KP, KD = 5.0, 0.2  # N m/rad, N m s/rad


class _PDHold(Solo12Env):
    """Test-local controller at the physics rate: τ = g (kp (q_stand - q) - kd q̇), clipped to 2.7 N m.

    The action is the per-joint gain multiplier ``g [12]`` (1 = hold, 0 = limp), so both runs share one jit.
    """

    def ctrl_from_action(self, model, data, action, info):
        tau = KP * (jnp.asarray(self.q_stand[7:]) - data.qpos[7:]) - KD * data.qvel[6:]
        return jnp.clip(action * tau, -TAU_MAX, TAU_MAX)


def _host_reset(env, key):
    """``env.reset`` minus its ``mjx.forward`` (``step`` recomputes every derived quantity)."""
    qpos, qvel = env.initial_qpos_qvel(key)
    data = mjx.make_data(env.mjx_model).replace(qpos=qpos, qvel=qvel)
    info = env.init_info()
    z = jnp.zeros((), data.qpos.dtype)
    return State(data, env.observation(data, info), z, jnp.zeros((), bool), info)


@pytest.fixture(scope="module")
def runs():
    env = _PDHold()
    step = jax.jit(env.step)
    s0 = _host_reset(env, jax.random.PRNGKey(0))
    hold = jnp.ones(12)
    out = {"contract": (s0, step(s0, hold), step(s0, hold))}  # the smoke contract (test_env_contract)
    for name, g in (("hold", 1.0), ("limp", 0.0)):
        s = _host_reset(env, jax.random.PRNGKey(0))
        traj = []
        for _ in range(50):  # 50 x 0.02 s = 1 s
            s = step(s, jnp.full(12, g))
            traj.append((np.asarray(s.data.qpos), float(s.reward), bool(s.done)))
        out[name] = traj
    return env, out


def test_mass_and_dimensions():
    m = mujoco.MjModel.from_xml_path(str(ddc._paths.asset("solo12.xml")))
    assert m.body_mass.sum() == pytest.approx(2.5, abs=0.01)  # ODRI Solo12: 2.5 kg
    assert m.nu == 12 and m.nq == 19
    np.testing.assert_allclose(m.actuator_ctrlrange, np.tile([-2.7, 2.7], (12, 1)))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
    mujoco.mj_kinematics(m, d)
    hfe = d.xpos[m.body("FL_UPPER_LEG").id] - d.xpos[m.body("HL_UPPER_LEG").id]
    assert hfe[0] == pytest.approx(2 * 0.1946)  # HAA/HFE spacing along the body
    thigh = d.xpos[m.body("FL_LOWER_LEG").id] - d.xpos[m.body("FL_UPPER_LEG").id]
    assert np.linalg.norm(thigh[[0, 2]]) == pytest.approx(0.16)  # upper-leg length
    feet = [d.geom_xpos[m.geom(f"{leg}_foot").id][2] - m.geom(f"{leg}_foot").size[0] for leg in ("FL", "FR", "HL", "HR")]
    np.testing.assert_allclose(feet, 0.001, atol=2e-4)  # standing pose: feet 1 mm above the floor


def test_env_contract(runs):
    """The every-environment smoke contract (tests/envs/_contract.py), on this module's compiled step
    (of a subclass whose only change is the action-to-torque map)."""
    env, out = runs
    C.check_all(env, *out["contract"])


def test_stands_with_pd_hold_and_falls_without(runs):
    env, out = runs
    z = np.array([q[2] for q, _, _ in out["hold"]])
    up = np.array([float(quat_to_mat(q[3:7])[2, 2]) for q, _, _ in out["hold"]])
    assert z.min() > 0.18 and up.min() > 0.99, f"base height min {z.min():.3f} m, up_z min {up.min():.4f}"
    assert not any(d for _, _, d in out["hold"])
    q_end = out["hold"][-1][0]
    assert np.linalg.norm(q_end[:2]) < 0.02  # no walking away
    assert np.max(np.abs(q_end[7:] - env.q_stand[7:])) < 0.3  # joints stay near the pose (PD sag)
    # without torques it collapses: the test can fail
    z_limp = np.array([q[2] for q, _, _ in out["limp"]])
    assert z_limp[-1] < 0.1, f"limp robot still at {z_limp[-1]:.3f} m"
    assert out["limp"][-1][2], "collapse should trigger termination"


def test_observation_layout():
    env = ddc.envs.make("solo12", control="pd", reset_noise=0.01)
    assert env.obs_size == 35 and env.action_size == 12
    s = _host_reset(env, jax.random.PRNGKey(1))
    o = np.asarray(s.obs)
    np.testing.assert_allclose(o[0], s.data.qpos[2])
    np.testing.assert_allclose(o[1:5], s.data.qpos[3:7])
    np.testing.assert_allclose(o[5:17], s.data.qpos[7:])
    np.testing.assert_allclose(o[23:35], s.data.qvel[6:])
    np.testing.assert_allclose(env.action_high, 0.5)
    with pytest.raises(ValueError, match="control"):
        ddc.envs.make("solo12", control="position")
