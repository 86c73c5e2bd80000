r"""``rc_car``: a 1:10-scale rear-wheel-drive car that can drift (``assets/rc_car.xml``).

Model: 1.82 kg, wheelbase 0.257 m, track 0.20 m, wheel radius 0.05 m, sphere tyres with Coulomb
friction set by the floor (sources in the MJCF). Rear wheels are driven by DC-motor-like velocity
actuators :math:`\tau = k_v(\omega_{cmd} - \omega)`, :math:`|\tau| \le 0.5` N·m; the front
knuckles are position servos.

Action ``u = (throttle, δ)`` ``[2]``, held for ``dt = 0.05`` s (20 Hz; ``n_substeps = 10`` physics
steps of 5 ms):

* ``throttle ∈ [-1, 1]``: commanded rear-wheel speed :math:`\omega_{cmd} = 150\,\text{throttle}`
  rad/s (≈ 7.5 m/s at full throttle without slip);
* ``δ ∈ [-0.4, 0.4]`` rad: steering angle of both front wheels (no Ackermann). **Sign: δ > 0
  turns left** (counter-clockwise seen from above, :math:`\dot\psi > 0` when driving forward).

Observation ``[6]``: :math:`[p_x, p_y, \psi, v_x^b, v_y^b, \dot\psi]` — chassis origin position
[m], heading :math:`\psi \in (-\pi, \pi]` [rad] (z-y-x yaw of the chassis quaternion), chassis
origin velocity in the body frame :math:`v^b = R^\top v` [m/s] and world yaw rate [rad/s]. The
chassis origin is midway between the axles at axle height.

``info["slip_angle"]`` is the body slip angle :math:`\beta = \operatorname{atan2}(v_y^b, v_x^b)`
[rad], faded smoothly to 0 below ``min_speed`` so it and its gradient stay finite at rest (see
:func:`slip_angle`).
Even perfect rolling gives :math:`\beta \approx \arctan(\tfrac{l_r}{L}\tan\delta)` (≈ 0.1 rad at
δ = 0.2) at this reference point; drifting means :math:`|\beta|` well beyond that.

Reward: forward body speed minus an optional control cost,
:math:`r = v_x^b - c\,\lVert u\rVert^2` (``ctrl_cost``, default 0).

Config: ``floor_friction`` (tyre-road Coulomb coefficient; 1.0 rubber on asphalt-like, 0.2–0.3
low-grip drift surface), ``mode``, ``n_substeps``, ``reset_noise`` (uniform noise on the initial
heading [rad] and velocities [m/s, rad/s]), ``min_speed``, ``ctrl_cost``. At run time the floor
friction is also ``params={"geom_friction": ...}`` (row :attr:`RCCarEnv.floor_geom`).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ddc._mjx import mjx
from ddc._paths import asset
from ddc.envs.base import Env, load_model
from ddc.envs.registry import register
from ddc.kinematics import quat_to_mat, safe_atan2, yaw_of_quat

MAX_WHEEL_SPEED = 150.0  # rad/s, = actuator ctrlrange in the MJCF
MAX_STEER = 0.4  # rad


def slip_angle(vx, vy, min_speed: float = 0.1):
    r"""Body slip angle :math:`\beta = \operatorname{atan2}(v_y, v_x)` [rad], smoothly faded to 0
    below ``min_speed`` [m/s].

    :math:`\beta \cdot s^2/(s^2 + v_{min}^2)` with :math:`s = \lVert v\rVert`: at rest the value and
    its gradient are 0 (the atan2 uses :func:`ddc.kinematics.safe_atan2`), above a few
    ``min_speed`` it is the plain atan2.
    """
    s2 = vx * vx + vy * vy
    return safe_atan2(vy, vx) * s2 / (s2 + min_speed * min_speed)


def car_state(qpos, qvel):
    r"""``[p_x, p_y, ψ, v_x^b, v_y^b, ψ̇]`` from the free-joint ``qpos``/``qvel``.

    MuJoCo's free joint stores the linear velocity in the world frame and the angular velocity in
    the body frame, so :math:`v^b = R^\top v` and :math:`\dot\psi \approx (R\,\omega^b)_z`.
    """
    R = quat_to_mat(qpos[3:7])
    vb = R.T @ qvel[0:3]
    wz = (R @ qvel[3:6])[2]
    return jnp.stack([qpos[0], qpos[1], yaw_of_quat(qpos[3:7]), vb[0], vb[1], wz])


class RCCarEnv(Env):
    """Drifting 1:10 RC car (see module docstring)."""

    name = "rc_car"

    def __init__(self, *, mode: str = "accurate", floor_friction: float = 1.0, n_substeps: int = 10,
                 reset_noise: float = 0.0, min_speed: float = 0.1, ctrl_cost: float = 0.0):
        if not np.isfinite(floor_friction) or floor_friction <= 0:
            raise ValueError(f"floor_friction must be a positive number, got {floor_friction!r}")
        if min_speed <= 0:
            raise ValueError(f"min_speed must be > 0 m/s, got {min_speed!r}")
        m = load_model(asset("rc_car.xml"))
        self.floor_geom = int(m.geom("floor").id)
        m.geom_friction[self.floor_geom, 0] = float(floor_friction)
        super().__init__(m, n_substeps=n_substeps, mode=mode, reset_noise=reset_noise,
                         action_low=np.array([-1.0, -MAX_STEER]), action_high=np.array([1.0, MAX_STEER]))
        self.floor_friction = float(floor_friction)
        self.min_speed = float(min_speed)
        self.ctrl_cost = float(ctrl_cost)

    def initial_qpos_qvel(self, key):
        m = self.mj_model
        k1, k2 = jax.random.split(key)
        s = self.reset_noise
        psi = s * jax.random.uniform(k1, (), minval=-1, maxval=1)
        qpos = jnp.asarray(m.qpos0).at[3:7].set(jnp.stack([jnp.cos(psi / 2), 0.0, 0.0, jnp.sin(psi / 2)]))
        qvel = jnp.zeros(m.nv).at[jnp.array([0, 1, 5])].set(
            s * jax.random.uniform(k2, (3,), minval=-1, maxval=1))
        return qpos, qvel

    def ctrl_from_action(self, model, data, action, info):
        a = jnp.clip(action, self.action_low, self.action_high)
        w = a[0] * MAX_WHEEL_SPEED
        return jnp.stack([w, w, a[1], a[1]])

    def init_info(self):
        z = jnp.zeros(())
        return {"step": jnp.zeros((), jnp.int32), "slip_angle": z, "speed": z}

    def update_info(self, data, action, info):
        s = car_state(data.qpos, data.qvel)
        info["slip_angle"] = slip_angle(s[3], s[4], self.min_speed)
        info["speed"] = jnp.sqrt(s[3] ** 2 + s[4] ** 2 + 1e-12)
        return info

    def observation(self, data: mjx.Data, info):
        return car_state(data.qpos, data.qvel)

    def reward(self, data, action, info):
        s = car_state(data.qpos, data.qvel)
        return s[3] - self.ctrl_cost * jnp.sum(jnp.square(action))


@register("rc_car")
def make_rc_car(**config) -> RCCarEnv:
    """``ddc.envs.make("rc_car", floor_friction=0.3, mode="differentiable")``."""
    return RCCarEnv(**config)
