"""spot: spec-sheet mass/dimensions, jit+vmap reset/step, standing still, observation definition,
reward, Markov state, command black box.

One compiled function, called twice (module-scoped fixture, XLA backend optimisations off: these
tests check values, not speed). Walking speeds and the differentiable mode are in
tests/slow/test_spot_walk.py.
"""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import _contract as C  # tests/envs is on sys.path (pytest rootdir-relative import)
import ddc.envs
from ddc._paths import asset
from ddc.envs import _locomotion as loco
from ddc.envs.spot import SpotEnv, spot_observation
from ddc.kinematics import quat_to_mat

FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}
T_STAND = 20  # control steps = 1 s
CMDS = np.array([[0.0, 0.0, 0.0], [0.6, 0.2, 0.4]])


@pytest.fixture(scope="module")
def env():
    return ddc.envs.make("spot")


@pytest.fixture(scope="module")
def sim(env):
    """One compiled ``jit(vmap(run))``, called twice.

    Call 1: batch 2 reset, then 1 s at a zero command / a walking command.
    Call 2 (the Markov check): the walking copy's final ``mjx.Data`` and ``unpack(pack(data))``
    (which drops the contact solver's warm start and every derived field) stepped on.
    """

    def run(key, cmd, data_in, use_data_in):
        s0 = env.reset(key)
        data = jax.tree_util.tree_map(lambda a, b: jnp.where(use_data_in, a, b), data_in, s0.data)
        s0 = s0._replace(data=data)

        def body(s, _):
            s = env.step(s, cmd)
            return s, (s.obs, s.reward, s.done, s.data.qpos, s.data.qvel, s.data.act, env.pack(s.data))

        sT, traj = jax.lax.scan(body, s0, None, length=T_STAND)
        return s0, sT, traj

    fn = jax.jit(jax.vmap(run), compiler_options=FAST_COMPILE)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    blank = jax.vmap(lambda _: mjx.make_data(env.mjx_model))(jnp.arange(2))
    first = jax.block_until_ready(fn(keys, jnp.asarray(CMDS), blank, jnp.zeros(2, bool)))
    d_walk = jax.tree_util.tree_map(lambda a: a[1], first[1].data)
    d_rt = env.unpack(env.pack(d_walk))
    both = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), d_walk, d_rt)
    markov = jax.block_until_ready(fn(keys, jnp.asarray(CMDS[[1, 1]]), both, jnp.ones(2, bool)))
    return first, markov


# ----------------------------------------------------------------------------- model (no compile)
def test_mass_and_dimensions_match_spec_sheet():
    m = mujoco.MjModel.from_xml_path(str(asset("spot.xml")))
    assert m.body_subtreemass[1] == pytest.approx(32.5, abs=0.1)  # Spot SDK: net weight 32.5 kg
    assert m.nq == 19 and m.nv == 18 and m.nu == 17 and m.na == 5
    assert int(np.sum(m.actuator_gainprm[:, 0] != 0)) == 12  # 12 DoF; the rest are pseudo-actuators
    d = mujoco.MjData(m)
    d.qpos[:] = SpotEnv().q_stand
    mujoco.mj_forward(m, d)
    # footprint from geom AABBs (world frame): Spot is 1.1 m long, 0.5 m wide
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in range(m.ngeom):
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            continue
        c, r = d.geom_xpos[g], np.abs(d.geom_xmat[g].reshape(3, 3)) @ m.geom_aabb[g, 3:]
        lo, hi = np.minimum(lo, c - r), np.maximum(hi, c + r)
    length, width, top = hi[0] - lo[0], hi[1] - lo[1], hi[2]
    assert 1.05 <= length <= 1.15, length
    assert 0.38 <= width <= 0.52, width
    assert 0.5 <= top <= 0.7, top  # trunk top in the walking stance
    # only the four feet collide, and only with the floor; at reset they touch it exactly
    feet = {m.geom(f"{leg}_foot").id for leg in loco.LEGS}
    for g in feet:
        assert d.geom_xpos[g, 2] - m.geom_size[g, 0] == pytest.approx(0.0, abs=1e-9)
    floor = m.geom("floor").id
    for g1 in range(m.ngeom):
        for g2 in range(g1 + 1, m.ngeom):
            can = (m.geom_contype[g1] & m.geom_conaffinity[g2]) or (m.geom_contype[g2] & m.geom_conaffinity[g1])
            assert bool(can) == ({g1, g2} & feet != set() and floor in (g1, g2)), (g1, g2)


def test_command_black_box_is_asymmetric():
    sat = np.asarray(loco.saturate_command(jnp.array([[1.0, 0, 0], [-1.0, 0, 0], [-2.0, 0.9, -3.0]]), 1.6, 0.5, 0.5, 1.0))
    np.testing.assert_allclose(sat, [[1.0, 0, 0], [-0.8, 0, 0], [-0.8, 0.5, -1.0]])
    # rate-limited lag: a step of 1 m/s is followed at ≤ a_max, and a small one at (c - a)/τ
    rate = np.asarray(loco.command_rate(jnp.array([1.0, 0.05, 0.0]), jnp.zeros(3), 0.25, (1.5, 1.0, 2.0)))
    np.testing.assert_allclose(rate, [1.5, 0.2, 0.0])


def test_bad_config_raises():
    with pytest.raises(ValueError, match="physics timestep"):
        SpotEnv(physics_dt=0.003)
    with pytest.raises(ValueError, match="back_ratio"):
        SpotEnv(back_ratio=0.0)
    with pytest.raises(ValueError, match="acc_max"):
        SpotEnv(acc_max=(1.0, 1.0))
    with pytest.raises(TypeError, match="gains"):
        SpotEnv(gains={"kv": 1.0})


def test_leg_kinematics_match_mujoco(env):
    """The controller's own foot FK/Jacobian (from qpos only, so x stays Markov) equals MuJoCo's."""
    m = env.mj_model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    d.qpos[:] = env.q_stand
    d.qpos[3:7] = np.array([0.96, 0.1, -0.2, 0.15]) / np.linalg.norm([0.96, 0.1, -0.2, 0.15])
    d.qpos[7:] += rng.uniform(-0.3, 0.3, 12)
    mujoco.mj_forward(m, d)
    kin = jax.jit(lambda q: (*loco.leg_kinematics(env.geom, q), loco.robot_com(env.geom, loco.leg_points(env.geom, q)[0])))
    p_b, J, com = map(np.asarray, kin(jnp.asarray(d.qpos)))
    R = d.xmat[1].reshape(3, 3)
    for i, leg in enumerate(loco.LEGS):
        g = m.geom(f"{leg}_foot").id
        np.testing.assert_allclose(d.xpos[1] + R @ p_b[i], d.geom_xpos[g], atol=1e-9)
        jacp = np.zeros((3, m.nv))
        mujoco.mj_jacGeom(m, d, jacp, None, g)
        np.testing.assert_allclose(R @ J[i], jacp[:, env.geom.dadr[i]], atol=1e-9)
    np.testing.assert_allclose(d.xpos[1] + R @ com, d.subtree_com[1], atol=1e-9)


# ----------------------------------------------------------------------------- simulated
def test_jit_vmap_shapes_and_finite(env, sim):
    s0, sT, (obs, rew, done, qpos, qvel, act, x) = sim[0]
    assert s0.obs.shape == (2, 6) and obs.shape == (2, T_STAND, 6)
    assert rew.shape == (2, T_STAND) and done.shape == (2, T_STAND)
    assert env.x_size == 19 + 18 + 5 + 1 and x.shape == (2, T_STAND, env.x_size)
    for name, a in (("obs", obs), ("reward", rew), ("qpos", qpos), ("qvel", qvel), ("x", x)):
        assert np.all(np.isfinite(np.asarray(a))), f"non-finite {name}"
    np.testing.assert_allclose(np.asarray(sT.data.time), T_STAND * env.dt, rtol=1e-9)


def test_env_contract(env, sim):
    """The every-environment smoke contract (tests/envs/_contract.py) on each row of this module's
    jit(vmap) run: reset, then T_STAND steps. No repeat of the same call, so no determinism check
    here (``test_state_is_markov`` steps a copied state and compares)."""
    s0, sT, _ = sim[0]
    for i in range(2):
        C.check_all(env, C.row(s0, i), C.row(sT, i), n_steps=T_STAND)


def test_standing_still_with_zero_command(sim):
    _, _, (obs, rew, done, qpos, qvel, act, _) = sim[0]
    z = np.asarray(qpos[0, :, 2])
    assert not np.asarray(done[0]).any()
    assert z.min() > 0.45 and z.max() < 0.55, (z.min(), z.max())
    R = np.stack([np.asarray(quat_to_mat(q)) for q in np.asarray(qpos[0, :, 3:7])])
    assert R[:, 2, 2].min() > np.cos(0.1)  # tilt < 0.1 rad
    drift = np.linalg.norm(np.asarray(obs[0, -1, :2]))
    assert drift < 0.05, drift  # trotting in place stays put
    assert abs(float(obs[0, -1, 2])) < 0.05  # and keeps its heading


def test_walking_command_moves_the_right_way(sim):
    """1 s at (0.6, 0.2, 0.4): the robot accelerates along the rate-limited command."""
    _, _, (obs, rew, done, qpos, qvel, act, _) = sim[0]
    assert not np.asarray(done[1]).any()
    o = np.asarray(obs[1])
    assert o[-1, 0] > 0.15 and o[-1, 1] > 0.02 and o[-1, 2] > 0.1, o[-1]
    a = np.asarray(act[1])  # filter state follows the command, never faster than a_max
    assert np.all(np.diff(a[:, 0]) <= 1.5 * 0.05 + 1e-9)
    np.testing.assert_allclose(a[-1, :3], CMDS[1], atol=0.02)


def test_observation_definition(env, sim):
    """obs = [p_x, p_y, ψ, v^h = R_z(ψ)ᵀ v_xy, ω_z (world)], checked against MuJoCo's own frames."""
    m = env.mj_model
    _, sT, (obs, *_) = sim[0]
    for b in range(2):
        qpos, qvel = np.asarray(sT.data.qpos[b]), np.asarray(sT.data.qvel[b])
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        R = d.xmat[1].reshape(3, 3)
        psi = np.arctan2(R[1, 0], R[0, 0])
        vel6 = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, 1, vel6, 0)  # world frame [ω, v]
        Rz = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
        expect = np.concatenate([d.xpos[1, :2], [psi], Rz.T @ vel6[3:5], [vel6[2]]])
        o = np.asarray(obs[b, -1])
        np.testing.assert_allclose(o, expect, atol=1e-8)
        np.testing.assert_allclose(o, np.asarray(spot_observation(jnp.asarray(qpos), jnp.asarray(qvel))), atol=1e-12)
        assert np.linalg.norm(vel6[3:5]) > 0.1 or b == 0  # the walking copy actually moves


def test_reward_is_velocity_tracking(env, sim):
    _, _, (obs, rew, *_) = sim[0]
    o, r = np.asarray(obs[1]), np.asarray(rew[1])
    c = CMDS[1]
    expect = -((o[:, 3] - c[0]) ** 2 + (o[:, 4] - c[1]) ** 2 + 0.5 * (o[:, 5] - c[2]) ** 2)
    np.testing.assert_allclose(r, expect, atol=1e-10)
    assert r[-1] > r[0]  # tracking improves as the robot speeds up


def test_state_is_markov(env, sim):
    """x = [qpos, qvel, act, time] carries all controller memory (gait clock = time, command filter
    and velocity integral = act): stepping from unpack(x) reproduces stepping the env's own data.
    (This needs the contact solver to converge from a cold start: opt.iterations = 10.)"""
    first, (_, _, (*_, x)) = sim
    x = np.asarray(x)
    np.testing.assert_allclose(x[0, 0], x[1, 0], atol=1e-9)  # one control step
    np.testing.assert_allclose(x[0], x[1], atol=1e-6)  # and 1 s on
    x_first = np.asarray(first[2][-1][1])
    assert np.abs(x[0, 0] - x_first[-1]).max() > 1e-3  # it did move on from the start state
