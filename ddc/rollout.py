r"""Open-loop rollouts with ``lax.scan`` (fixed length, so they are reverse-differentiable).

Two dynamics forms are supported:

* direct:   :math:`x_{t+1} = f(x_t, u_t, \theta)`
* residual: :math:`x_{t+1} = x_t + f(x_t, u_t, \theta)` (learned models usually predict a delta)

Recurrent models carry a hidden state :math:`h`:
:math:`(h_{t+1}, x_{t+1}) = g(h_t, x_t, u_t, \theta)`.
"""
from __future__ import annotations

from typing import Callable

import jax.numpy as jnp
from jax import lax

from ddc._checks import check_ndim
from ddc._types import Array, Dynamics, PyTree


def _check(x0, U):
    check_ndim("x0", x0, 1, "a single state [nx]; vmap for batches")
    check_ndim("U", U, 2, "controls [T, nu]")


def rollout(dynamics: Dynamics, x0: Array, U: Array, params: PyTree = None, *, residual: bool = False) -> Array:
    """Simulate ``x_{t+1} = f(x_t, u_t, params)`` (or ``x_t + f(...)`` if ``residual``).

    Args:
      dynamics: ``f(x [nx], u [nu], params) -> [nx]``.
      x0: initial state ``[nx]``.
      U: controls ``[T, nu]``.
      params: pytree passed unchanged to ``f`` at every step.
      residual: if True, ``f`` returns the increment ``x_{t+1} - x_t``.

    Returns:
      ``X`` of shape ``[T+1, nx]`` with ``X[0] == x0``.
    """
    _check(x0, U)

    def step(x, u):
        dx = dynamics(x, u, params)
        xn = x + dx if residual else dx
        return xn, xn

    _, xs = lax.scan(step, x0, U)
    return jnp.concatenate([x0[None], xs], axis=0)


def rollout_recurrent(
    cell: Callable[[PyTree, Array, Array, PyTree], tuple[PyTree, Array]],
    h0: PyTree,
    x0: Array,
    U: Array,
    params: PyTree = None,
    *,
    residual: bool = False,
) -> tuple[Array, PyTree]:
    """Roll a recurrent model ``(h, x, u, params) -> (h', f)`` forward.

    The next state is ``f`` (or ``x + f`` if ``residual``). Returns ``(X [T+1, nx], h_T)``.
    """
    _check(x0, U)

    def step(carry, u):
        h, x = carry
        h, dx = cell(h, x, u, params)
        xn = x + dx if residual else dx
        return (h, xn), xn

    (hT, _), xs = lax.scan(step, (h0, x0), U)
    return jnp.concatenate([x0[None], xs], axis=0), hT


def rollout_policy(
    dynamics: Dynamics, policy: Callable[[Array, Array, PyTree], Array], x0: Array, T: int,
    params: PyTree = None, policy_params: PyTree = None,
) -> tuple[Array, Array]:
    """Closed-loop rollout ``u_t = pi(x_t, t, policy_params)``. Returns ``(X [T+1,nx], U [T,nu])``."""
    check_ndim("x0", x0, 1, "a single state [nx]")

    def step(x, t):
        u = policy(x, t, policy_params)
        xn = dynamics(x, u, params)
        return xn, (xn, u)

    _, (xs, us) = lax.scan(step, x0, jnp.arange(T))
    return jnp.concatenate([x0[None], xs], axis=0), us
