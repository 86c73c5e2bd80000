r"""``quadrotor``: a Crazyflie-2-sized quadrotor (``assets/quadrotor.xml``): 27 g, four rotor
thrusts ``T_i ∈ [0, 0.159] N`` along body z with rotor-drag yaw torques ``±κ T_i``
(``κ = 0.005964552 m``), starting landed on the floor (four foot contacts).

Rigid-body model: :math:`m\dot v = R e_3 \textstyle\sum_i T_i - m g e_3 + f_c`,
:math:`J\dot\omega = \tau(T) - \omega\times J\omega + \tau_c` (contacts ``f_c, τ_c``).

* ``qpos = [p (3), quat (4, w first)]``, ``qvel = [v (3, world), ω (3, body)]``.
* action ``[T_1, T_2, T_3, T_4]`` [N]; hover is ``T_i = m g / 4 = 0.0662 N``
  (:attr:`Quadrotor.hover_thrust`).
* observation ``[p - p*, vec(R) (9, row-major), v, ω]`` ``[18]``; the target ``p*`` is
  ``info["target"]`` (default 1 m above the start).
* reward :math:`-\big[|p-p^*|^2 + 0.1(1 - R_{zz}) + 0.01|v|^2 + 0.001|\omega|^2
  + 10\,|T - T_{hover}|^2\big]`.
* ``dt = 0.02 s`` (5 Euler steps of 4 ms).
* ``start_height=None`` starts landed; a number [m] starts at rest in the air at that height.

Kinematic outputs are computed from ``qpos`` itself: after ``mjx.step`` the ``data.x*``
fields still describe the state *before* the last integration.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ddc.envs._classic import body_id, load_asset, substeps, vector
from ddc.envs.base import Env
from ddc.envs.registry import register
from ddc.kinematics import quat_to_mat


class Quadrotor(Env):
    """Four-rotor quadrotor with ground contact; see the module docstring."""

    name = "quadrotor"

    def __init__(self, model, *, n_substeps: int, target, mode: str = "accurate",
                 reset_noise: float = 0.0, start_height: float | None = None):
        super().__init__(model, n_substeps=n_substeps, mode=mode, reset_noise=reset_noise)
        m = self.mj_model
        self.mass = float(m.body_subtreemass[body_id(m, "quad")])
        self.hover_thrust = self.mass * float(-m.opt.gravity[2]) / 4.0
        self.target = vector("target", target, 3)
        self.start_height = None if start_height is None else float(start_height)

    def initial_qpos_qvel(self, key):
        qpos = jnp.asarray(self.mj_model.qpos0)
        if self.start_height is not None:
            qpos = qpos.at[2].set(self.start_height)
        dxy = self.reset_noise * jax.random.uniform(key, (2,), minval=-1, maxval=1)
        return qpos.at[:2].add(dxy), jnp.zeros(self.mj_model.nv)

    def init_info(self):
        return {"step": jnp.zeros((), jnp.int32), "target": jnp.asarray(self.target)}

    def observation(self, data, info):
        R = quat_to_mat(data.qpos[3:7])
        return jnp.concatenate([data.qpos[:3] - info["target"], R.reshape(9), data.qvel])

    def reward(self, data, action, info):
        p, R = data.qpos[:3], quat_to_mat(data.qpos[3:7])
        v, w = data.qvel[:3], data.qvel[3:]
        u = jnp.clip(action, self.action_low, self.action_high)
        return -(jnp.sum((p - info["target"]) ** 2) + 0.1 * (1.0 - R[2, 2]) + 0.01 * jnp.sum(v ** 2)
                 + 0.001 * jnp.sum(w ** 2) + 10.0 * jnp.sum((u - self.hover_thrust) ** 2))


@register("quadrotor")
def make_quadrotor(*, mode: str = "accurate", n_substeps: int | None = None, dt: float | None = None,
                   timestep: float | None = None, target=None, start_height: float | None = None,
                   reset_noise: float = 0.0) -> Quadrotor:
    """Crazyflie-like quadrotor. ``target`` [m] defaults to 1 m above the start position."""
    m = load_asset("quadrotor.xml", timestep=timestep)
    if target is None:
        z0 = float(m.qpos0[2]) if start_height is None else float(start_height)
        target = np.array([0.0, 0.0, z0 + 1.0])
    return Quadrotor(m, n_substeps=substeps(m, n_substeps, dt, 5), mode=mode, target=target,
                     reset_noise=reset_noise, start_height=start_height)
