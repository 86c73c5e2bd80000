"""Physical sanity of the classic environments, against closed-form expectations:

* frictionless pendulum (RK4, h = 10 ms): mechanical energy conserved (relative drift bound),
  and ``Pendulum.energy`` agrees with MuJoCo's own energy up to its constant offset;
* dry friction: the pendulum at rest holds under a torque below its frictionloss and moves
  above it; the cube holds under a horizontal force below μ m g and slides above it with
  the Coulomb acceleration (F − μ m g)/m, and lifts under F_z > m g;
* quadrotor: total thrust m g holds it in place in the air and on the ground; 1.3 m g lifts
  it off with acceleration 0.3 g;
* gradients through 10 differentiable steps are finite and nonzero for the smooth systems,
  and match central finite differences where there is no friction.

Every rollout of one system is a single ``vmap`` over its cases, so one compile per system.
"""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import ddc.envs as envs
from ddc._paths import asset
from ddc.dynamics import from_env
from ddc.rollout import rollout

FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def x_of(env, qpos, qvel=None):
    """Packed state ``[qpos, qvel, act, time=0]`` on the host."""
    m = env.mj_model
    qvel = np.zeros(m.nv) if qvel is None else np.asarray(qvel, float)
    return np.concatenate([np.asarray(qpos, float), qvel, np.zeros(m.na), [0.0]])


def batched_rollout(env, X0, U):
    """``X [B, T+1, nx]`` of ``env`` from ``X0 [B, nx]`` under ``U [B, T, nu]`` (one compile)."""
    f = from_env(env)
    fn = jax.jit(jax.vmap(lambda x0, u: rollout(f, x0, u)), compiler_options=FAST_COMPILE)
    return np.asarray(fn(jnp.asarray(X0), jnp.asarray(U)))


# ------------------------------------------------------------------------------- energy
def test_pendulum_energy_conserved():
    env = envs.make("pendulum")  # RK4, h = 10 ms, frictionless, undamped
    T = 100  # 5 s, about 2.5 periods of a 2 rad swing
    X = batched_rollout(env, x_of(env, [2.0])[None], np.zeros((1, T, 1)))[0]
    E = np.asarray(jax.vmap(lambda x: env.energy(env.unpack(jnp.asarray(x))))(jnp.asarray(X)))
    E0 = E[0]
    assert E0 > 10.0  # m g l (1 - cos 2) = 13.9 J: a large swing, not a trivial one
    drift = np.max(np.abs(E - E0)) / E0
    assert drift < 1e-6, f"relative energy drift {drift:.2e} over 5 s"
    assert np.ptp(X[:, 0]) > 3.0  # it actually swung (θ from +2 to -2 rad)

    # Pendulum.energy against MuJoCo's energy (potential zero at the pivot: offset m g l).
    m = mujoco.MjModel.from_xml_path(str(asset("pendulum.xml")))
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = mujoco.MjData(m)
    for x, e in zip(X[::25], E[::25]):
        d.qpos[:], d.qvel[:] = x[:1], x[1:2]
        mujoco.mj_forward(m, d)
        offset = env.mass * env.gravity * env.length
        np.testing.assert_allclose(e, d.energy.sum() + offset, rtol=1e-9, atol=1e-9)


# ------------------------------------------------------------------------------- dry friction
def test_pendulum_dry_friction_holds_below_and_moves_above():
    env = envs.make("pendulum_friction")  # |τ_f| <= 0.5 N·m
    fl = float(env.mj_model.dof_frictionloss[0])
    assert fl == 0.5
    T = 40  # 2 s
    torques = np.array([0.6 * fl, 2.0 * fl])
    U = np.broadcast_to(torques[:, None, None], (2, T, 1))
    X = batched_rollout(env, np.stack([x_of(env, [0.0])] * 2), U)
    below, above = X[0, :, 0], X[1, :, 0]
    # A frictionless pendulum under 0.3 N·m would swing to 2 asin(0.3 / 9.81) = 0.061 rad.
    assert np.max(np.abs(below)) < 2e-3, f"held pendulum moved {np.max(np.abs(below)):.2e} rad"
    # Above the bound it moves and sticks where |u - m g l sin θ| <= τ_f: sin θ in [0.051, 0.153].
    mgl = env.mass * env.gravity * env.length
    assert np.max(above) > np.arcsin((2.0 * fl - fl) / mgl)
    assert np.max(above) < 2 * np.arcsin((2.0 * fl + fl) / mgl) + 0.01


def test_cube_friction_and_lift():
    env = envs.make("cube")  # μ = 0.5, m = 1 kg -> sliding threshold 4.905 N
    m = env.mj_model
    mass, g, mu = float(m.body_subtreemass[1]), 9.81, float(m.geom_friction[:, 0].max())
    T = 50
    t_end = T * env.dt  # 1 s
    forces = np.zeros((3, 6))
    forces[0, 0] = 0.6 * mu * mass * g   # 2.94 N: below the friction limit
    forces[1, 0] = 8.0                   # above it
    forces[2, 2] = 12.0                  # vertical force > m g
    U = np.broadcast_to(forces[:, None, :], (3, T, 6))
    x0 = x_of(env, m.qpos0)
    X = batched_rollout(env, np.stack([x0] * 3), U)
    held, slid, lifted = X[0], X[1], X[2]
    # Soft contacts creep a little (MuJoCo's friction is a stiff, not an exact, constraint).
    creep = np.max(np.abs(held[:, :2] - x0[:2]))
    assert creep < 1e-3, f"cube slid {creep:.2e} m under a sub-threshold force"
    assert np.max(np.abs(held[:, 2] - x0[2])) < 2e-3  # settles by the contact penetration only
    dx = slid[-1, 0] - x0[0]
    dx_coulomb = 0.5 * (8.0 - mu * mass * g) / mass * t_end ** 2  # 1.55 m
    assert abs(dx - dx_coulomb) < 0.15 * dx_coulomb, f"slid {dx:.3f} m, Coulomb predicts {dx_coulomb:.3f} m"
    dz = lifted[-1, 2] - x0[2]
    dz_free = 0.5 * (12.0 - mass * g) / mass * t_end ** 2  # 1.10 m
    assert abs(dz - dz_free) < 0.15 * dz_free, f"lifted {dz:.3f} m, free flight predicts {dz_free:.3f} m"
    assert np.all(np.isfinite(X))


# ------------------------------------------------------------------------------- quadrotor
def test_quadrotor_hover_in_air_on_ground_and_liftoff():
    env = envs.make("quadrotor")
    m = env.mj_model
    T = 100  # 2 s
    hover = env.hover_thrust
    np.testing.assert_allclose(4 * hover, 0.027 * 9.81, rtol=1e-12)
    q_air = m.qpos0.copy()
    q_air[2] = 1.0
    X0 = np.stack([x_of(env, q_air), x_of(env, m.qpos0), x_of(env, m.qpos0)])
    U = np.stack([np.full((T, 4), hover), np.full((T, 4), hover), np.full((T, 4), 1.3 * hover)])
    X = batched_rollout(env, X0, U)
    air, ground, lift = X
    assert np.max(np.abs(air[:, :7] - air[0, :7])) < 1e-6, "hover thrust m g did not hold the quad in place"
    assert np.max(np.abs(ground[:, 2] - ground[0, 2])) < 2e-3, "landed quad at hover thrust sank or flew"
    assert np.max(np.abs(ground[:, :2])) < 1e-3
    # After lift-off: vertical acceleration 0.3 g. The feet leave the ground at once (the
    # contact is only preloaded by the weight), so compare with free flight over 2 s.
    dz = lift[-1, 2] - lift[0, 2]
    dz_free = 0.5 * 0.3 * 9.81 * (T * env.dt) ** 2  # 5.9 m
    assert abs(dz - dz_free) < 0.05 * dz_free, f"rose {dz:.3f} m, expected {dz_free:.3f} m"


def test_hopper_jumps_under_extension_torque():
    env = envs.make("hopper")
    T = 40  # 0.4 s
    U = np.zeros((2, T, 2))
    U[0, :10] = [-2.7, 2.7]  # case 0: extend hip (0.8 -> 0) and knee (-1.6 -> 0) for 0.1 s, then fly
    x0 = x_of(env, env.qpos_stand)  # case 1: zero torque
    X = batched_rollout(env, np.stack([x0, x0]), U)
    assert np.all(np.isfinite(X))
    z = X[0, :, 0]
    assert z.max() > 0.336 + 0.01, f"base reached {z.max():.3f} m: no flight phase"  # stretched-leg height
    # Zero torque: the leg buckles, but the foot never sinks more than 5 mm into the floor.
    Xz = X[1]
    foot_z = Xz[:, 0] - 0.16 * (np.cos(Xz[:, 1]) + np.cos(Xz[:, 1] + Xz[:, 2])) - 0.016
    assert foot_z.min() > -5e-3
    assert Xz[-1, 0] < x0[0] - 0.05  # and it did buckle (no hidden support)


# ------------------------------------------------------------------------------- gradients
# Tracing one differentiated 10-step rollout costs ~10 s of CPU even with a warm compile cache,
# so the default run keeps one case per family (~50 s each on the CI box); the rest are `slow`.
GRAD_CASES = [
    ("double_pendulum", {}, False),  # with dry friction: finite and nonzero only
    ("planar_arm_2", {}, True),  # two hinges: covers the pendulum's one, which is slow
    pytest.param("pendulum", {}, True, marks=pytest.mark.slow),
    pytest.param("double_pendulum", {"frictionloss": 0.0}, True, marks=pytest.mark.slow),
    pytest.param("planar_arm_3", {}, True, marks=pytest.mark.slow),
    pytest.param("planar_arm_4", {}, True, marks=pytest.mark.slow),
    pytest.param("planar_arm_5", {}, True, marks=pytest.mark.slow),
]


@pytest.mark.parametrize("name,config,check_fd", GRAD_CASES)
def test_gradients_through_10_steps(name, config, check_fd):
    env = envs.make(name, mode="differentiable", **config)
    f = from_env(env)
    m = env.mj_model
    x0 = jnp.asarray(x_of(env, 0.3 * np.ones(m.nq), 0.1 * np.ones(m.nv)))
    T = 10
    rng = np.random.default_rng(0)
    scale = np.where(np.isfinite(env.action_high), env.action_high, 1.0)
    U0 = jnp.asarray(0.3 * scale * rng.standard_normal((T, env.action_size)))

    def loss(U):
        X = rollout(f, x0, U)
        return jnp.sum(X[1:, :m.nq + m.nv] ** 2)

    vg = jax.jit(jax.value_and_grad(loss), compiler_options=FAST_COMPILE)
    val, g = vg(U0)
    g = np.asarray(g)
    assert np.isfinite(val) and np.all(np.isfinite(g)), f"{name}: non-finite gradient"
    assert np.linalg.norm(g) > 1e-6, f"{name}: zero gradient"
    if check_fd:
        v = rng.standard_normal(U0.shape)
        v /= np.linalg.norm(v)
        eps = 1e-5
        fd = (float(vg(U0 + eps * v)[0]) - float(vg(U0 - eps * v)[0])) / (2 * eps)
        ad = float(np.sum(g * v))
        assert abs(fd - ad) <= 1e-4 * max(1.0, abs(ad)), f"{name}: AD {ad:.8g} vs FD {fd:.8g}"
