r"""``spot``: a Spot-like quadruped commanded with body velocities, as the real robot is.

Model: ``assets/spot.xml`` (12 DoF, 32.5 kg, dimensions from the Boston Dynamics Spot SDK spec
sheet; sources in the file).

Action ``u = (v_x, v_y, ω_z)`` [m/s, m/s, rad/s]: the desired forward/lateral velocity in the
heading ("flat body") frame and yaw rate, held for one control period ``dt = 0.05`` s (20 Hz, like
Spot's velocity commands). Bounds: ``|v_x| ≤ vmax``, ``|v_y| ≤ vy_max``, ``|ω_z| ≤ wz_max``.

Inside, at the physics rate (``n_substeps`` steps of ``opt.timestep``), runs the model-based trot
controller of :mod:`ddc.envs._locomotion`: gait clock from ``data.time``, Raibert foot placement,
swing-leg Cartesian impedance, stance force distribution through ``J^T``. The command-to-motion map
is a black box as on the real robot:

* asymmetric saturation ``v_x ∈ [-back_ratio·vmax, vmax]`` (it cannot walk backwards as fast);
* a rate-limited command filter ``ȧ = clip((sat(u) - a)/τ, -a_max, a_max)`` (``τ = 0.25`` s,
  ``a_max = (1.5 m/s², 1.0 m/s², 2.0 rad/s²)``) realised by three MJCF integrator pseudo-actuators,
  plus a clamped velocity-error integral (two more), so the controller's memory lives in
  ``data.act`` and the packed state ``x = [qpos, qvel, act, time]`` (``[19 + 18 + 5 + 1 = 43]``)
  stays Markov;
* the gait clock makes the response depend on the phase at which a command arrives.

Observation ``[6]``: ``[p_x, p_y, ψ, v_x^h, v_y^h, ω_z]`` with ``p`` the trunk position [m], ``ψ``
the heading [rad], ``v^h = R_z(ψ)^T v_{xy}`` the trunk velocity in the heading frame [m/s] and
``ω_z`` the world-frame yaw rate [rad/s] (equal to ``ψ̇`` when roll and pitch are zero).

Reward (velocity tracking of the *raw* command, clipped to the action bounds):
:math:`r = -[(v_x^h - u_x)^2 + (v_y^h - u_y)^2 + \tfrac12 (\omega_z - u_\omega)^2]`, so commands
beyond what the controller delivers (e.g. fast backwards) are penalised.

Termination: trunk height below ``min_height`` or trunk z-axis tilted more than ~60°.

The controller is model-based on the *nominal* model: masses, link CoMs and leg geometry are read
from the MJCF once, at construction. ``params`` overrides (``body_mass``, ``geom_friction``, ...)
change the simulated plant, not the controller, as a payload or a slippery floor would on the
real robot; that mismatch is what gap diagnosis looks for.

Measured on the 2-core CPU box (accurate mode, 5 ms physics): 1 m/s commanded gives ~1.03 m/s
after the ramp, -1 m/s gives ~-0.82 m/s (saturated at -0.8), 0.8 rad/s gives ~0.76 rad/s
(tests/slow/test_spot_walk.py prints the numbers).
"""
from __future__ import annotations

import copy

import jax
import jax.numpy as jnp
import numpy as np

from ddc._mjx import mjx
from ddc._paths import asset
from ddc.envs import _locomotion as loco
from ddc.envs.base import Env, load_model
from ddc.envs.registry import register
from ddc.kinematics import quat_to_mat, yaw_of_quat

CONTROL_DT = 0.05


class SpotEnv(Env):
    """Spot-like quadruped with a velocity-command interface (see module docstring).

    Args:
      mode: ``"accurate"`` or ``"differentiable"``.
      control_dt: control period [s]; a multiple of the physics timestep.
      physics_dt: physics timestep [s]; ``None`` keeps the MJCF's 0.005 s (10 substeps). 0.01 s
        (5 substeps, 2x faster) also walks stably in our tests but is outside the usual 2-5 ms.
      vmax: forward speed limit [m/s] (spec sheet: 1.6 m/s).
      back_ratio: backward limit as a fraction of ``vmax``.
      vy_max, wz_max: lateral [m/s] and yaw-rate [rad/s] limits.
      cmd_tau: time constant of the command filter [s].
      acc_max: acceleration limits of the command filter ``(v_x, v_y, ω_z)`` [m/s², m/s², rad/s²].
      gains: :class:`ddc.envs._locomotion.TrotGains` (controller constants).
      reset_noise: half-width of uniform noise on the 12 leg joint angles [rad] and all
        velocities at reset.
      min_height: termination height of the trunk origin [m].
      model: optional MJCF path / XML string / ``MjModel`` replacing ``assets/spot.xml`` (copied).
    """

    name = "spot"

    def __init__(self, *, mode: str = "accurate", control_dt: float = CONTROL_DT, physics_dt: float | None = None,
                 vmax: float = 1.6, back_ratio: float = 0.5, vy_max: float = 0.5, wz_max: float = 1.0,
                 cmd_tau: float = 0.25, acc_max=(1.5, 1.0, 2.0), gains: loco.TrotGains = loco.TrotGains(),
                 reset_noise: float = 0.0, min_height: float = 0.25, model=None):
        m = copy.deepcopy(load_model(model)) if model is not None else load_model(asset("spot.xml"))
        if physics_dt is not None:
            if not physics_dt > 0:
                raise ValueError(f"physics_dt must be > 0 seconds, got {physics_dt!r}")
            m.opt.timestep = float(physics_dt)
        n = control_dt / m.opt.timestep
        if not control_dt > 0 or abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ValueError(f"control_dt={control_dt!r} must be a positive multiple of the physics timestep {m.opt.timestep}")
        for name, val in (("vmax", vmax), ("vy_max", vy_max), ("wz_max", wz_max), ("cmd_tau", cmd_tau)):
            if not val > 0:
                raise ValueError(f"{name} must be > 0, got {val!r}")
        if not 0 < back_ratio <= 1:
            raise ValueError(f"back_ratio must be in (0, 1], got {back_ratio!r}")
        acc = np.asarray(acc_max, float)
        if acc.shape != (3,) or not np.all(acc > 0):
            raise ValueError(f"acc_max must be 3 positive numbers (m/s², m/s², rad/s²), got {acc_max!r}")
        if not isinstance(gains, loco.TrotGains):
            raise TypeError(f"gains must be a ddc.envs._locomotion.TrotGains, got {type(gains).__name__}")
        if m.nu != 17 or m.na != 5:
            raise ValueError(f"spot model needs 12 motors, 3 command-filter and 2 integrator actuators "
                             f"(nu=17, na=5), got nu={m.nu}, na={m.na}")
        hi = np.array([vmax, vy_max, wz_max], float)
        super().__init__(m, n_substeps=int(round(n)), mode=mode, action_low=-hi, action_high=hi,
                         reset_noise=reset_noise)
        self.vmax, self.back_ratio, self.vy_max, self.wz_max = float(vmax), float(back_ratio), float(vy_max), float(wz_max)
        self.cmd_tau, self.acc_max = float(cmd_tau), tuple(float(a) for a in acc)
        self.gains = gains
        self.min_height = float(min_height)
        self.geom = loco.leg_geometry(self.mj_model)
        q_stand = loco.solve_ik(self.geom, loco.nominal_feet(self.geom, gains.height))
        qpos = np.array(self.mj_model.qpos0, float)
        qpos[2] = gains.height  # feet exactly touching the floor
        for i in range(4):
            qpos[self.geom.qadr[i]] = q_stand[i]
        self.q_stand = qpos

    # ----------------------------------------------------------------- hooks
    def initial_qpos_qvel(self, key):
        m = self.mj_model
        k1, k2 = jax.random.split(key)
        s = self.reset_noise
        leg = jnp.asarray(self.geom.qadr.reshape(-1))
        qpos = jnp.asarray(self.q_stand).at[leg].add(s * jax.random.uniform(k1, (12,), minval=-1, maxval=1))
        qvel = s * jax.random.uniform(k2, (m.nv,), minval=-1, maxval=1)
        return qpos, qvel

    def saturate(self, action):
        """The controller's internal command limits (asymmetric in ``v_x``)."""
        return loco.saturate_command(action, self.vmax, self.back_ratio, self.vy_max, self.wz_max)

    def ctrl_from_action(self, model: mjx.Model, data: mjx.Data, action, info):
        u = jnp.clip(action, self.action_low, self.action_high)
        tau, int_rate = loco.trot_control(self.geom, self.gains, data.qpos, data.qvel, data.act, data.time)
        cmd_rate = loco.command_rate(self.saturate(u), data.act[:3], self.cmd_tau, self.acc_max)
        return jnp.concatenate([tau, cmd_rate, int_rate])

    def observation(self, data: mjx.Data, info):
        return spot_observation(data.qpos, data.qvel)

    def reward(self, data: mjx.Data, action, info):
        u = jnp.clip(action, self.action_low, self.action_high)
        o = spot_observation(data.qpos, data.qvel)
        e = o[3:] - u
        return -(e[0] ** 2 + e[1] ** 2 + 0.5 * e[2] ** 2)

    def is_done(self, data: mjx.Data, info):
        R = quat_to_mat(data.qpos[3:7])
        return (data.qpos[2] < self.min_height) | (R[2, 2] < 0.5)


def spot_observation(qpos, qvel):
    """``[p_x, p_y, ψ, v_x^h, v_y^h, ω_z]`` ``[6]`` from free-joint ``qpos``/``qvel`` (see module doc)."""
    q = qpos[3:7]
    psi = yaw_of_quat(q)
    c, s = jnp.cos(psi), jnp.sin(psi)
    v = qvel[0:3]
    vh = jnp.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])
    wz = (quat_to_mat(q) @ qvel[3:6])[2]
    return jnp.concatenate([qpos[0:2], psi[None], vh, wz[None]])


@register("spot")
def make_spot(**config) -> SpotEnv:
    """Factory for ``ddc.envs.make("spot", **config)``; see :class:`SpotEnv` for the options."""
    return SpotEnv(**config)
