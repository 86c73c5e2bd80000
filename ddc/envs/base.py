r"""The environment interface: pure ``reset``/``step`` over an MJX model.

An :class:`Env` wraps one ``mujoco.MjModel`` (host) and its ``mjx.Model`` (device). Time is split
into control periods of ``dt = n_substeps * opt.timestep`` seconds; inside one period the env's
:meth:`Env.substep` maps the action to ``data.ctrl`` (a low-level controller may run here, at the
physics rate) and calls ``mjx.step``.

Physics modes
-------------
``accurate``        the model's own solver settings (full ``opt.iterations``).
``differentiable``  ``opt.iterations = 1`` and few line-search iterations, so the solver contains
                    no ``while_loop`` and ``jax.grad`` works through :meth:`Env.step`.

Parameters as arrays
--------------------
``step(state, action, params)`` accepts ``params``: a dict mapping ``mjx.Model`` field names
(``dof_frictionloss``, ``body_mass``, ``geom_friction``, ``actuator_gainprm``, ...) to arrays of
the field's shape. They replace the compiled values for that call, so domain randomization and
system identification are ``vmap``/``grad`` over ``params``. MJX fixes constraint *structure* at
``put_model`` time (e.g. frictionloss rows exist only for dofs compiled with
``frictionloss > 0``); compile with a nonzero value to be able to vary it.

State vector
------------
:meth:`Env.pack` flattens the simulator state to ``x = [qpos, qvel, act, time]`` ``[nx]``
(``time`` last, so time-dependent controllers such as a gait clock are Markov in ``x``);
:meth:`Env.unpack` inverts it. ``ddc.dynamics.from_env`` builds ``x⁺ = f(x, u, params)`` on this.
"""
from __future__ import annotations

from typing import Mapping, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax import lax

from ddc._checks import check_choice, check_positive_int
from ddc._mjx import mjx

MODES = ("accurate", "differentiable")
DIFF_LS_ITERATIONS = 4


class State(NamedTuple):
    """Environment state (a pytree). ``info`` keys are fixed at ``reset`` so nothing retraces."""

    data: mjx.Data
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    info: dict


def load_model(xml) -> mujoco.MjModel:
    """An ``MjModel`` from a path, an XML string or an existing model (used as is)."""
    if isinstance(xml, mujoco.MjModel):
        return xml
    s = str(xml)
    if s.lstrip().startswith("<"):
        return mujoco.MjModel.from_xml_string(s)
    return mujoco.MjModel.from_xml_path(s)


def apply_mode(m: mujoco.MjModel, mode: str) -> mujoco.MjModel:
    """Set solver options for ``mode`` in place and return ``m``."""
    check_choice("mode", mode, MODES)
    if mode == "differentiable":
        m.opt.iterations = 1
        m.opt.ls_iterations = DIFF_LS_ITERATIONS
    return m


class Env:
    """A pure, batched MJX environment. Subclasses override the hooks marked *hook*.

    Args:
      model: MJCF path, XML string or ``MjModel``.
      n_substeps: physics steps per control step.
      mode: ``"accurate"`` or ``"differentiable"``.
      action_low, action_high: action bounds ``[nu_a]``; default: actuator ``ctrlrange``
        (or ±inf where unlimited).
      reset_noise: half-width of uniform noise added to ``qpos0``/zero velocity at reset.
    """

    name = "generic"

    def __init__(self, model, *, n_substeps: int = 1, mode: str = "accurate",
                 action_low=None, action_high=None, reset_noise: float = 0.0):
        check_positive_int("n_substeps", n_substeps)
        check_choice("mode", mode, MODES)
        self.mode = mode
        self.n_substeps = int(n_substeps)
        m = load_model(model)
        m = _copy_model(m) if isinstance(model, mujoco.MjModel) else m  # never mutate the caller's model
        self._opt0 = (int(m.opt.iterations), int(m.opt.ls_iterations))
        self.mj_model = apply_mode(m, mode)
        self.mjx_model = mjx.put_model(self.mj_model)
        self.reset_noise = float(reset_noise)
        lim = self.mj_model.actuator_ctrllimited.astype(bool)
        cr = self.mj_model.actuator_ctrlrange
        low = np.where(lim, cr[:, 0], -np.inf) if action_low is None else np.asarray(action_low, float)
        high = np.where(lim, cr[:, 1], np.inf) if action_high is None else np.asarray(action_high, float)
        self.action_low, self.action_high = np.asarray(low, float), np.asarray(high, float)
        self._init_kwargs = dict(n_substeps=n_substeps, action_low=action_low,
                                 action_high=action_high, reset_noise=reset_noise)

    # ----------------------------------------------------------------- properties
    @property
    def dt(self) -> float:
        """Control period [s]."""
        return float(self.mj_model.opt.timestep) * self.n_substeps

    @property
    def action_size(self) -> int:
        return int(self.action_low.shape[0])

    @property
    def obs_size(self) -> int:
        d = mjx.make_data(self.mjx_model)
        return int(np.prod(jax.eval_shape(lambda d: self.observation(d, self.init_info()), d).shape))

    @property
    def x_size(self) -> int:
        m = self.mj_model
        return m.nq + m.nv + m.na + 1

    def with_mode(self, mode: str) -> "Env":
        """The same environment compiled for another physics mode."""
        if mode == self.mode:
            return self
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new.mode = mode
        m = _copy_model(self.mj_model)
        m.opt.iterations, m.opt.ls_iterations = self._opt0
        new.mj_model = apply_mode(m, mode)
        new.mjx_model = mjx.put_model(new.mj_model)
        return new

    # ----------------------------------------------------------------- hooks
    def init_info(self) -> dict:
        """*hook* Info dict at reset. Keys must not change afterwards."""
        return {"step": jnp.zeros((), jnp.int32)}

    def initial_qpos_qvel(self, key) -> tuple[jax.Array, jax.Array]:
        """*hook* Initial ``(qpos [nq], qvel [nv])``; default ``qpos0`` plus uniform noise."""
        m = self.mj_model
        k1, k2 = jax.random.split(key)
        s = self.reset_noise
        qpos = jnp.asarray(m.qpos0) + s * jax.random.uniform(k1, (m.nq,), minval=-1, maxval=1)
        qvel = s * jax.random.uniform(k2, (m.nv,), minval=-1, maxval=1)
        return qpos, qvel

    def observation(self, data: mjx.Data, info: dict) -> jax.Array:
        """*hook* Observation; default ``[qpos, qvel]``."""
        return jnp.concatenate([data.qpos, data.qvel])

    def reward(self, data: mjx.Data, action: jax.Array, info: dict) -> jax.Array:
        """*hook* Reward of the transition that ended in ``data``; default 0."""
        return jnp.zeros((), data.qpos.dtype)

    def is_done(self, data: mjx.Data, info: dict) -> jax.Array:
        """*hook* Termination flag; default never."""
        return jnp.zeros((), bool)

    def ctrl_from_action(self, model: mjx.Model, data: mjx.Data, action: jax.Array, info: dict) -> jax.Array:
        """*hook* ``data.ctrl`` for one physics step; default: the action clipped to its bounds.

        Runs at the physics rate, so low-level controllers (e.g. a gait controller) live here.
        """
        return jnp.clip(action, self.action_low, self.action_high)

    # ----------------------------------------------------------------- core
    def model_with(self, params: Mapping[str, jax.Array] | None) -> mjx.Model:
        """``mjx_model`` with fields in ``params`` replaced (arrays; differentiable)."""
        if not params:
            return self.mjx_model
        bad = [k for k in params if not hasattr(self.mjx_model, k)]
        if bad:
            raise KeyError(f"params has unknown mjx.Model field(s) {bad}")
        return self.mjx_model.replace(**dict(params))

    def reset(self, key: jax.Array, params: Mapping[str, jax.Array] | None = None) -> State:
        model = self.model_with(params)
        qpos, qvel = self.initial_qpos_qvel(key)
        data = mjx.make_data(model).replace(qpos=qpos, qvel=qvel)
        data = mjx.forward(model, data)
        info = self.init_info()
        obs = self.observation(data, info)
        z = jnp.zeros((), data.qpos.dtype)
        return State(data, obs, z, jnp.zeros((), bool), info)

    def physics_step(self, model: mjx.Model, data: mjx.Data, action: jax.Array, info: dict) -> mjx.Data:
        """``n_substeps`` physics steps holding ``action`` (a fixed-length scan)."""

        def sub(d, _):
            d = d.replace(ctrl=self.ctrl_from_action(model, d, action, info))
            return mjx.step(model, d), None

        data, _ = lax.scan(sub, data, None, length=self.n_substeps)
        return data

    def step(self, state: State, action: jax.Array, params: Mapping[str, jax.Array] | None = None) -> State:
        model = self.model_with(params)
        data = self.physics_step(model, state.data, action, state.info)
        info = dict(state.info)
        info["step"] = state.info["step"] + 1
        info = self.update_info(data, action, info)
        obs = self.observation(data, info)
        return State(data, obs, self.reward(data, action, info), self.is_done(data, info), info)

    def update_info(self, data: mjx.Data, action: jax.Array, info: dict) -> dict:
        """*hook* Update ``info`` after a step (same keys)."""
        return info

    # ----------------------------------------------------------------- state vector
    def pack(self, data: mjx.Data) -> jax.Array:
        """``x = [qpos, qvel, act, time]`` ``[nq+nv+na+1]``."""
        return jnp.concatenate([data.qpos, data.qvel, data.act, jnp.reshape(data.time, (1,))])

    def unpack(self, x: jax.Array, model: mjx.Model | None = None) -> mjx.Data:
        """Inverse of :meth:`pack` onto fresh data (derived quantities recomputed by ``mjx.step``)."""
        m = self.mj_model
        nq, nv, na = m.nq, m.nv, m.na
        d = mjx.make_data(model if model is not None else self.mjx_model)
        return d.replace(qpos=x[:nq], qvel=x[nq:nq + nv], act=x[nq + nv:nq + nv + na], time=x[nq + nv + na])

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, mode={self.mode!r}, dt={self.dt}, nu={self.action_size})"


def _copy_model(m: mujoco.MjModel) -> mujoco.MjModel:
    import copy
    return copy.deepcopy(m)
