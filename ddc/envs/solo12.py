r"""``solo12``: the ODRI Solo12 torque-controlled quadruped (``assets/solo12.xml``, 2.50 kg).

Joint order (``qpos[7:]``, actuators): FL, FR, HL, HR × (HAA, HFE, KFE); torque limit 2.7 N·m
(Grimminger et al., RA-L 2020; sources in the MJCF). Physics at 2 ms, control period
``dt = n_substeps · 2 ms`` (default 10 → 0.02 s, 50 Hz).

Control (``control=``):

* ``"torque"`` (default): ``u = τ`` ``[12]`` [N·m], clipped to ±2.7 and held for one period.
* ``"pd"``: ``u = Δq`` ``[12]`` [rad] in ``[-action_scale, action_scale]``, joint targets around
  the standing pose; at every physics step
  :math:`\tau = \operatorname{clip}(k_p(q_{stand} + \Delta q - q) - k_d \dot q, \pm 2.7)`
  (``kp`` N·m/rad, ``kd`` N·m·s/rad).

Reset: the ``stand`` keyframe (front legs ``(0, 0.8, -1.6)``, hind ``(0, -0.8, 1.6)`` rad, base at
0.24 m) plus uniform noise of half-width ``reset_noise`` on joint angles and all velocities.

Observation ``[35]``: :math:`[z, \mathbf{q}_{base}, q, v^b, \omega^b, \dot q]` — base height [m],
base quaternion ``(w, x, y, z)``, 12 joint angles [rad], base linear velocity in the base frame
:math:`R^\top v` [m/s], base angular velocity in the base frame [rad/s], 12 joint velocities
[rad/s]. The horizontal position is left out (the task is translation invariant).

Reward (walk forward, stay upright):
:math:`r = v_x + w_{up}\,(R_{zz}) - c\,\lVert \tau / 2.7 \rVert^2` with :math:`v_x` the world
forward velocity of the base [m/s], :math:`R_{zz}` the z component of the base's up axis (1 when
level), ``upright_weight`` :math:`w_{up}` (default 0.5) and ``ctrl_cost`` :math:`c` (default 0.01);
:math:`\tau` is the torque applied at the last physics step.

Termination: base height below ``min_height`` (0.12 m) or the base tilted by more than 60°.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ddc._checks import check_choice
from ddc._mjx import mjx
from ddc._paths import asset
from ddc.envs.base import Env, load_model
from ddc.envs.registry import register
from ddc.kinematics import quat_to_mat

TAU_MAX = 2.7  # N m
CONTROLS = ("torque", "pd")


class Solo12Env(Env):
    """ODRI Solo12 (see module docstring)."""

    name = "solo12"

    def __init__(self, *, mode: str = "accurate", control: str = "torque", n_substeps: int = 10,
                 kp: float = 5.0, kd: float = 0.2, action_scale: float = 0.5, reset_noise: float = 0.0,
                 upright_weight: float = 0.5, ctrl_cost: float = 0.01, min_height: float = 0.12):
        check_choice("control", control, CONTROLS)
        m = load_model(asset("solo12.xml"))
        if control == "pd":
            low, high = -action_scale * np.ones(m.nu), action_scale * np.ones(m.nu)
        else:
            low, high = None, None
        super().__init__(m, n_substeps=n_substeps, mode=mode, reset_noise=reset_noise,
                         action_low=low, action_high=high)
        self.control = control
        self.kp, self.kd = float(kp), float(kd)
        self.q_stand = np.array(self.mj_model.key("stand").qpos, float)
        self.upright_weight, self.ctrl_cost, self.min_height = float(upright_weight), float(ctrl_cost), float(min_height)

    def initial_qpos_qvel(self, key):
        m, s = self.mj_model, self.reset_noise
        k1, k2 = jax.random.split(key)
        qpos = jnp.asarray(self.q_stand).at[7:].add(s * jax.random.uniform(k1, (m.nu,), minval=-1, maxval=1))
        return qpos, s * jax.random.uniform(k2, (m.nv,), minval=-1, maxval=1)

    def ctrl_from_action(self, model, data, action, info):
        a = jnp.clip(action, self.action_low, self.action_high)
        if self.control == "torque":
            return a
        tau = self.kp * (jnp.asarray(self.q_stand[7:]) + a - data.qpos[7:]) - self.kd * data.qvel[6:]
        return jnp.clip(tau, -TAU_MAX, TAU_MAX)

    def observation(self, data: mjx.Data, info):
        R = quat_to_mat(data.qpos[3:7])
        return jnp.concatenate([data.qpos[2:3], data.qpos[3:7], data.qpos[7:],
                                R.T @ data.qvel[0:3], data.qvel[3:6], data.qvel[6:]])

    def reward(self, data, action, info):
        up = quat_to_mat(data.qpos[3:7])[2, 2]
        u = data.ctrl / TAU_MAX
        return data.qvel[0] + self.upright_weight * up - self.ctrl_cost * jnp.sum(u * u)

    def is_done(self, data, info):
        up = quat_to_mat(data.qpos[3:7])[2, 2]
        return (data.qpos[2] < self.min_height) | (up < 0.5)


@register("solo12")
def make_solo12(**config) -> Solo12Env:
    """``ddc.envs.make("solo12", control="pd")``."""
    return Solo12Env(**config)
