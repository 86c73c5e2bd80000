r"""Torque-controlled fixed-base arms: ``ur5``, ``panda``, ``jaco`` (``assets/{name}.xml``).

The MJCF kinematics follow the manufacturers' published DH tables exactly (see
:mod:`ddc.kinematics`), so the end-effector pose used here, ``kinematics.fk_chain(chain, q)``,
equals MuJoCo's site ``ee`` for every ``q``. Masses, limits and torque bounds are cited in each
MJCF file.

Action ``u = τ`` ``[n]`` [N·m]: joint torques, clipped to the actuator ``ctrlrange`` (UR5:
150/150/150/28/28/28; Panda: 87×4, 12×3; Jaco: 30.5×4, 6.8×3), held for ``dt = n_substeps ·
2 ms`` (default 10 → 0.02 s, 50 Hz).

Observation ``[2n + 6]``: :math:`[q, \dot q, p_{ee}, p^* - p_{ee}]` with joint angles [rad], joint
velocities [rad/s], flange / hand-centre position [m] from the DH forward kinematics, and the error
to the reaching target :math:`p^*` [m].

Reward (reaching): :math:`r = -\lVert p_{ee} - p^*\rVert - c\,\lVert \tau/\tau_{max}\rVert^2`
(``ctrl_cost`` ``c``, default 1e-3).

Config: ``mode``, ``n_substeps``, ``target`` (``[3]`` m; default: the home end-effector position
shifted by ``(+0.1, -0.1, -0.1)`` m), ``ctrl_cost``, ``reset_noise`` (uniform half-width on
``q`` [rad] and ``q̇`` [rad/s] around the ``home`` keyframe, clipped to the joint limits),
``gravity_compensation`` (``True`` sets ``body_gravcomp = 1``: MuJoCo cancels gravity as a
passive force, like the arms' own controllers; default ``False``).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ddc._checks import check_shape
from ddc._mjx import mjx
from ddc._paths import asset
from ddc.envs.base import Env, load_model
from ddc.envs.registry import register
from ddc.kinematics import CHAINS, DHChain, fk_chain

TARGET_OFFSET = np.array([0.1, -0.1, -0.1])


class ArmEnv(Env):
    """A torque-controlled arm whose MJCF matches the DH table ``chain`` (see module docstring)."""

    def __init__(self, robot: str, *, mode: str = "accurate", n_substeps: int = 10, target=None,
                 ctrl_cost: float = 1e-3, reset_noise: float = 0.0, gravity_compensation: bool = False):
        if robot not in CHAINS:
            raise ValueError(f"robot={robot!r} is not a known arm; expected one of {tuple(CHAINS)}")
        if gravity_compensation:
            # gravcomp must be set before compiling: MuJoCo counts gravcomp bodies at compile time.
            spec = mujoco.MjSpec.from_file(str(asset(f"{robot}.xml")))
            for body in spec.bodies:
                body.gravcomp = 1.0
            m = spec.compile()
        else:
            m = load_model(asset(f"{robot}.xml"))
        super().__init__(m, n_substeps=n_substeps, mode=mode, reset_noise=reset_noise)
        self.name = robot
        self.chain: DHChain = CHAINS[robot]
        if self.chain.n != self.mj_model.nq:
            raise ValueError(f"{robot}: DH table has {self.chain.n} joints, MJCF has nq={self.mj_model.nq}")
        self.q_home = np.array(self.mj_model.key("home").qpos, float)
        lim = self.mj_model.jnt_limited.astype(bool)
        self.q_low = np.where(lim, self.mj_model.jnt_range[:, 0], -np.inf)
        self.q_high = np.where(lim, self.mj_model.jnt_range[:, 1], np.inf)
        if target is None:
            target = np.asarray(fk_chain(self.chain, self.q_home).ee[:3, 3]) + TARGET_OFFSET
        check_shape("target", target, (3,))
        self.target = np.asarray(target, float)
        self.ctrl_cost = float(ctrl_cost)
        self._tau_max = np.where(np.isfinite(self.action_high), self.action_high, 1.0)

    def ee_pose(self, qpos):
        """End-effector pose ``[4, 4]`` from the DH chain (equals MuJoCo's site ``ee``)."""
        return fk_chain(self.chain, qpos).ee

    def initial_qpos_qvel(self, key):
        k1, k2 = jax.random.split(key)
        n, s = self.mj_model.nq, self.reset_noise
        q = jnp.asarray(self.q_home) + s * jax.random.uniform(k1, (n,), minval=-1, maxval=1)
        q = jnp.clip(q, self.q_low, self.q_high)
        return q, s * jax.random.uniform(k2, (n,), minval=-1, maxval=1)

    def init_info(self):
        return {"step": jnp.zeros((), jnp.int32), "target": jnp.asarray(self.target)}

    def observation(self, data: mjx.Data, info):
        p = self.ee_pose(data.qpos)[:3, 3]
        return jnp.concatenate([data.qpos, data.qvel, p, info["target"] - p])

    def reward(self, data, action, info):
        p = self.ee_pose(data.qpos)[:3, 3]
        e = p - info["target"]
        dist = jnp.sqrt(jnp.sum(e * e) + 1e-12)  # eps: finite gradient at the target
        u = jnp.clip(action, self.action_low, self.action_high) / self._tau_max
        return -dist - self.ctrl_cost * jnp.sum(u * u)


def _factory(robot):
    def make(**config) -> ArmEnv:
        return ArmEnv(robot, **config)

    make.__name__ = f"make_{robot}"
    make.__doc__ = f'``ddc.envs.make("{robot}", **config)``: :class:`ArmEnv` for the {robot} (see module docstring).'
    return make


make_ur5 = register("ur5")(_factory("ur5"))
make_panda = register("panda")(_factory("panda"))
make_jaco = register("jaco")(_factory("jaco"))
