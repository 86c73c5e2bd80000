r"""Direct single shooting, random restarts, batched solves and receding-horizon MPC.

Single shooting optimizes the controls only; states follow from the rollout:

.. math::
    \min_{U \in \mathbb{R}^{T \times n_u}} J(U) = \ell\big(X(U), U\big), \qquad
    X(U)_0 = x_0,\; X(U)_{t+1} = f(X(U)_t, u_t, \theta),

with :math:`\nabla_U J` by reverse-mode autodiff through :func:`ddc.rollout.rollout` (a
fixed-length ``lax.scan``). The iteration loop is a fixed-length ``lax.scan`` too, so a whole
solve is one jitted function; once a convergence test passes the iterate is frozen for the
remaining iterations.

Problem = static structure + arrays
-----------------------------------
:class:`Problem` is a pytree dataclass: ``dynamics``, ``cost`` (a :class:`ddc.costs.Term` or a
function ``(X, U, cost_params) -> scalar``) and ``residual`` are *static* (part of the tree
structure, compared by identity/value), while ``x0``, ``params``, ``cost_params``, ``u_low`` and
``u_high`` are array leaves. Build the problem once and change its arrays with
:meth:`Problem.replace`: new ``x0``/weights/targets of the same shapes reuse the compiled solver.
Never pass fresh lambdas as ``dynamics``/``cost`` in a loop (each is a new static value and
retraces).

Control bounds :math:`u_{lo} \le u_t \le u_{hi}`
--------------------------------------------------
* ``"project"``: projected gradient methods, :math:`U \leftarrow \Pi_{[lo,hi]}(U + \Delta U)`;
  stationarity is measured by the projected gradient :math:`\|U - \Pi(U - \nabla J)\|`.
* ``"squash"``: :math:`U = m + r \tanh Z` with :math:`m = (hi+lo)/2`, :math:`r = (hi-lo)/2`;
  the unconstrained latent :math:`Z` is optimized (bounds are then never exactly reached).

Status (:class:`ddc._types.Status`): ``CONVERGED`` when the (projected) gradient norm falls to
``tolerance`` (or the relative cost change to ``cost_rtol``); ``MAX_ITER`` when the budget ran out;
``NONFINITE`` when the cost or gradient became NaN/Inf (the best finite iterate is returned);
``LINESEARCH_FAILED`` (``gd_linesearch``) when no trial step decreased the cost, which near an
optimum usually means the decrease fell below floating-point resolution of :math:`J`.

Entry points: :func:`solve`, :func:`solve_restarts`, :func:`solve_many` (``vmap`` over problem
arrays), and MPC: :func:`mpc_init` / :func:`mpc_step` and the one-scan :func:`mpc`. Shrinking-
horizon MPC (fixed final time) fits the fixed shapes by masking: pass per-tick weight arrays in
``cost_params_seq`` (e.g. :class:`ddc.costs.Tracking` weights and
:class:`ddc.costs.ControlMagnitude` per-step weights that are zero past the remaining horizon).

References: Barzilai & Borwein, "Two-point step size gradient methods", IMA J. Numer. Anal. 1988
(the ``gd_linesearch`` trial step); Nocedal & Wright, *Numerical Optimization*, Alg. 3.1 (Armijo
backtracking); Bertsekas, *Nonlinear Programming*, §2.3 (projected gradient).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import partial
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ddc import optim
from ddc._checks import check_choice, check_finite, check_ndim, check_positive_int
from ddc._types import Array, PyTree, Status, tree_finite
from ddc.costs import Jerk, Term, Total
from ddc.rollout import rollout

__all__ = [
    "Problem", "ShootingConfig", "ShootingResult", "solve", "solve_restarts", "solve_many",
    "objective", "trajectory", "shift_controls",
    "MPCConfig", "MPCState", "MPCTick", "MPCResult", "mpc_init", "mpc_step", "mpc",
    "trace_counts",
]

OPTIMIZERS = ("adam", "gd_linesearch")
BOUNDS = ("none", "project", "squash")
SCHEDULES = ("constant", "cosine")
_SQUASH_MARGIN = 1e-3  # |tanh z| <= 1 - margin at initialisation, so the latent gradient is not ~0

_TRACES = {"solve": 0, "solve_many": 0, "mpc": 0, "mpc_step": 0}


def trace_counts() -> dict:
    """How many times each jitted entry point has been traced in this process (for retrace tests)."""
    return dict(_TRACES)


# --------------------------------------------------------------------------- problem

@dataclass(frozen=True, eq=False)
class Problem:
    r"""A shooting problem :math:`\min_U \ell(X(U), U; p)` with :math:`X_{t+1} = f(X_t, u_t, \theta)`.

    Static (tree structure): ``dynamics`` ``f(x [nx], u [nu], params) -> [nx]`` (the increment if
    ``residual``), ``cost`` (a :class:`ddc.costs.Term`, e.g. a :class:`ddc.costs.Total`, or a pure
    ``(X [T+1,nx], U [T,nu], cost_params) -> scalar``), ``residual``.

    Arrays (leaves): ``x0 [nx]``, ``params`` (dynamics pytree), ``cost_params`` (cost weights
    and targets), ``u_low``/``u_high`` ``[nu]`` (used when the config's ``bounds != "none"``).
    """

    dynamics: Callable
    cost: Any
    x0: Array
    params: PyTree = None
    cost_params: PyTree = None
    u_low: Array | None = None
    u_high: Array | None = None
    residual: bool = False

    def replace(self, **changes) -> "Problem":
        """A copy with some fields changed (e.g. ``problem.replace(x0=x, cost_params=p)``)."""
        return dataclasses.replace(self, **changes)


_DATA_FIELDS = ("x0", "params", "cost_params", "u_low", "u_high")
jax.tree_util.register_dataclass(Problem, data_fields=list(_DATA_FIELDS),
                                 meta_fields=["dynamics", "cost", "residual"])


def _num(name, v, lo=None, lo_open=False, allow_none=False):
    if v is None and allow_none:
        return
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
        raise ValueError(f"{name} must be a finite real number, got {v!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ValueError(f"{name} must be {'>' if lo_open else '>='} {lo}, got {v!r}")


@dataclass(frozen=True)
class ShootingConfig:
    """Static solver options (hashable).

    Attributes:
      optimizer: ``"adam"`` or ``"gd_linesearch"`` (gradient descent with a backtracking Armijo
        search along the (projected) gradient path :math:`\\Pi(U - s\\nabla J) - U`; the trial scale
        :math:`s` is the Barzilai-Borwein step :math:`\\langle\\Delta U,\\Delta U\\rangle /
        \\langle\\Delta U, \\Delta\\nabla J\\rangle` when that is positive, else the last accepted
        scale times ``ls_grow``).
      iterations: fixed number of iterations (one ``lax.scan``).
      learning_rate: Adam step size, or the initial trial scale of ``gd_linesearch``.
      lr_schedule: ``"constant"`` or ``"cosine"`` (decay to ``lr_final * learning_rate`` at the
        last iteration; Adam only).
      lr_final: final fraction for the cosine schedule, in [0, 1].
      tolerance: converged when the (projected) gradient norm is ``<= tolerance``.
      cost_rtol: also converged when :math:`|J_k - J_{k-1}| \\le` ``cost_rtol`` :math:`|J_k|`
        (0 disables).
      bounds: ``"none"``, ``"project"`` or ``"squash"`` (see module docstring).
      restarts: number of starts (1 = just ``U0``); the others are ``U0 + init_noise * N(0, I)``.
      init_noise: standard deviation of the restart perturbations (control units).
      clip_norm: clip the gradient's global norm before Adam (``None`` = off).
      max_step: ``gd_linesearch`` only: cap :math:`\\max_i |\\Delta V_i|` of a trial step in the
        optimized variable (the latent :math:`Z` with ``"squash"``, where an unbounded BB step can
        jump deep into :math:`\\tanh` saturation and stall on a vanishing gradient). ``None`` = off.
      ls_max_evals, ls_shrink, ls_grow: line-search trials per iteration, backtracking factor,
        and growth of the trial scale after an accepted step.
    """

    optimizer: str = "adam"
    iterations: int = 200
    learning_rate: float = 1e-2
    lr_schedule: str = "constant"
    lr_final: float = 0.0
    tolerance: float = 1e-8
    cost_rtol: float = 0.0
    bounds: str = "none"
    restarts: int = 1
    init_noise: float = 0.1
    clip_norm: float | None = None
    max_step: float | None = None
    ls_max_evals: int = 30
    ls_shrink: float = 0.5
    ls_grow: float = 2.0

    def __post_init__(self):
        check_choice("optimizer", self.optimizer, OPTIMIZERS)
        check_choice("bounds", self.bounds, BOUNDS)
        check_choice("lr_schedule", self.lr_schedule, SCHEDULES)
        check_positive_int("iterations", self.iterations)
        check_positive_int("restarts", self.restarts)
        check_positive_int("ls_max_evals", self.ls_max_evals)
        _num("learning_rate", self.learning_rate, lo=0.0, lo_open=True)
        _num("lr_final", self.lr_final, lo=0.0)
        if self.lr_final > 1:
            raise ValueError(f"lr_final must be in [0, 1], got {self.lr_final!r}")
        _num("tolerance", self.tolerance, lo=0.0)
        _num("cost_rtol", self.cost_rtol, lo=0.0)
        _num("init_noise", self.init_noise, lo=0.0)
        _num("clip_norm", self.clip_norm, lo=0.0, lo_open=True, allow_none=True)
        _num("max_step", self.max_step, lo=0.0, lo_open=True, allow_none=True)
        _num("ls_shrink", self.ls_shrink, lo=0.0, lo_open=True)
        if self.ls_shrink >= 1:
            raise ValueError(f"ls_shrink must be in (0, 1), got {self.ls_shrink!r}")
        _num("ls_grow", self.ls_grow, lo=1.0)


class ShootingResult(NamedTuple):
    """Result of :func:`solve`. ``U`` is the lowest-cost finite iterate visited.

    Fields: ``U [T, nu]``, ``X [T+1, nx]`` (rollout of ``U``), ``cost`` (:math:`J(U)`, NaN if no
    finite iterate), ``cost_history [iterations]`` (:math:`J` of iterate k; constant after the
    iterate froze), ``grad_norm`` ((projected) gradient norm at ``U``), ``status``
    (:class:`ddc._types.Status`), ``n_iter`` (updates applied), ``restart_costs [restarts]``
    (final cost of every start; the best is returned).
    """

    U: Array
    X: Array
    cost: Array
    cost_history: Array
    grad_norm: Array
    status: Array
    n_iter: Array
    restart_costs: Array


# --------------------------------------------------------------------------- core

def _cost(problem: Problem, X, U):
    return problem.cost(X, U, problem.cost_params)


def trajectory(problem: Problem, U: Array) -> Array:
    """``X [T+1, nx]``: the rollout of ``U [T, nu]`` from ``problem.x0`` (traceable)."""
    return rollout(problem.dynamics, problem.x0, U, problem.params, residual=problem.residual)


def objective(problem: Problem, U: Array) -> Array:
    r""":math:`J(U) = \ell(X(U), U)` (traceable, differentiable)."""
    return _cost(problem, trajectory(problem, U), U)


def _bounds(problem, U, mode):
    if mode == "none":
        return None, None
    lo = jnp.broadcast_to(jnp.asarray(problem.u_low, U.dtype), U.shape[-1:])
    hi = jnp.broadcast_to(jnp.asarray(problem.u_high, U.dtype), U.shape[-1:])
    return lo, hi


def _to_controls(V, lo, hi, mode):
    if mode == "squash":
        return 0.5 * (hi + lo) + 0.5 * (hi - lo) * jnp.tanh(V)
    return V


def _to_latent(U, lo, hi, mode):
    if mode == "project":
        return jnp.clip(U, lo, hi)
    if mode == "squash":
        r = 0.5 * (hi - lo)
        s = jnp.clip((U - 0.5 * (hi + lo)) / r, -1.0 + _SQUASH_MARGIN, 1.0 - _SQUASH_MARGIN)
        return jnp.arctanh(s)
    return U


def _make_adam(config: ShootingConfig):
    lr = config.learning_rate
    if config.lr_schedule == "cosine":
        lr = optim.cosine_decay(config.learning_rate, config.iterations, alpha=config.lr_final)
    opt = optim.adam(lr)
    if config.clip_norm is not None:
        opt = optim.chain(optim.clip_by_global_norm(config.clip_norm), opt)
    return opt


def _tree_where(c, a, b):
    return jax.tree_util.tree_map(lambda x, y: jnp.where(c, x, y), a, b)


def _single(problem: Problem, U0: Array, config: ShootingConfig) -> ShootingResult:
    """One start, no validation (traceable, vmappable)."""
    mode = config.bounds
    lo, hi = _bounds(problem, U0, mode)
    dtype = jnp.result_type(U0, float)
    U0 = jnp.asarray(U0, dtype)
    V0 = _to_latent(U0, lo, hi, mode)

    def J(V):
        U = _to_controls(V, lo, hi, mode)
        return _cost(problem, trajectory(problem, U), U)

    vg = jax.value_and_grad(J)

    def project(V):
        return jnp.clip(V, lo, hi) if mode == "project" else V

    def stationarity(V, g):
        if mode == "project":
            return optim.global_norm(V - jnp.clip(V - g, lo, hi))
        return optim.global_norm(g)

    adam = _make_adam(config) if config.optimizer == "adam" else None
    opt_state = adam.init(V0) if adam is not None else ()
    inf = jnp.asarray(jnp.inf, dtype)

    class Carry(NamedTuple):
        V: Array
        opt_state: Any
        scale: Array  # gd_linesearch trial scale
        prev_V: Array  # previous iterate and gradient, for the Barzilai-Borwein scale
        prev_g: Array
        best_V: Array
        best_J: Array
        best_gn: Array
        prev_J: Array
        done: Array
        status: Array
        n_iter: Array

    def body(c: Carry, k):
        Jv, g = vg(c.V)
        gn = stationarity(c.V, g)
        finite = jnp.isfinite(Jv) & tree_finite(g)
        better = finite & (Jv < c.best_J)
        best_V = jnp.where(better, c.V, c.best_V)
        best_J = jnp.where(better, Jv, c.best_J)
        best_gn = jnp.where(better, gn, c.best_gn)
        rel = jnp.abs(Jv - c.prev_J) <= config.cost_rtol * jnp.abs(Jv)
        conv = finite & ((gn <= config.tolerance) | ((k > 0) & (config.cost_rtol > 0) & rel))
        if adam is not None:
            upd, os_new = adam.update(g, c.opt_state, c.V)
            V_new = project(optim.apply_updates(c.V, upd))
            scale, ls_fail = c.scale, jnp.array(False)
        else:
            os_new = c.opt_state
            # Barzilai-Borwein (BB1) trial scale <s,s>/<s,y>; on a quadratic it adapts to the
            # local curvature, where a fixed growth factor would crawl at rate 1 - 1/cond.
            sv, yv = c.V - c.prev_V, g - c.prev_g
            sy, ss = jnp.sum(sv * yv), jnp.sum(sv * sv)
            bb_ok = (k > 0) & (sy > 0) & (ss > 0) & jnp.isfinite(sy)
            trial = jnp.where(bb_ok, ss / jnp.where(bb_ok, sy, 1.0), c.scale)
            trial = jnp.clip(trial, 1e-30, 1e30)
            d = project(c.V - trial * g) - c.V
            if config.max_step is not None:
                dmax = jnp.max(jnp.abs(d))
                d = d * (config.max_step / jnp.maximum(dmax, config.max_step))
            ls = optim.backtracking_line_search(project_J, c.V, d, g, value=Jv, step_size=1.0,
                                                shrink=config.ls_shrink, max_evals=config.ls_max_evals)
            V_new = project(ls.x)
            ls_fail = ~ls.success
            scale = jnp.where(ls.success, jnp.clip(trial * ls.step_size * config.ls_grow, 1e-30, 1e30),
                              c.scale)
        stop = c.done | conv | ~finite | ls_fail
        status = jnp.where(
            c.done, c.status,
            jnp.where(~finite, Status.NONFINITE,
                      jnp.where(conv, Status.CONVERGED,
                                jnp.where(ls_fail, Status.LINESEARCH_FAILED, c.status)))).astype(jnp.int32)
        nc = Carry(V=jnp.where(stop, c.V, V_new), opt_state=_tree_where(stop, c.opt_state, os_new),
                   scale=jnp.where(stop, c.scale, scale), prev_V=jnp.where(stop, c.prev_V, c.V),
                   prev_g=jnp.where(stop, c.prev_g, g), best_V=best_V, best_J=best_J, best_gn=best_gn,
                   prev_J=Jv, done=stop, status=status, n_iter=c.n_iter + (~stop).astype(jnp.int32))
        return nc, Jv

    def project_J(V):
        return J(project(V))

    c0 = Carry(V=V0, opt_state=opt_state, scale=jnp.asarray(config.learning_rate, dtype), prev_V=V0,
               prev_g=jnp.zeros_like(V0), best_V=V0,
               best_J=inf, best_gn=inf, prev_J=inf, done=jnp.array(False),
               status=jnp.asarray(Status.MAX_ITER, jnp.int32), n_iter=jnp.zeros((), jnp.int32))
    c, hist = lax.scan(body, c0, jnp.arange(config.iterations))

    # The last update's result has not been evaluated yet.
    Jv, g = vg(c.V)
    gn = stationarity(c.V, g)
    finite = jnp.isfinite(Jv) & tree_finite(g)
    better = finite & (Jv < c.best_J)
    best_V = jnp.where(better, c.V, c.best_V)
    best_J = jnp.where(better, Jv, c.best_J)
    best_gn = jnp.where(better, gn, c.best_gn)
    status = jnp.where(c.done, c.status,
                       jnp.where(~finite, Status.NONFINITE,
                                 jnp.where(gn <= config.tolerance, Status.CONVERGED, c.status))).astype(jnp.int32)
    U = _to_controls(best_V, lo, hi, mode)
    X = trajectory(problem, U)
    cost = jnp.where(jnp.isfinite(best_J), best_J, jnp.nan)
    return ShootingResult(U=U, X=X, cost=cost, cost_history=hist, grad_norm=best_gn, status=status,
                          n_iter=c.n_iter, restart_costs=cost[None])


def _restart_inits(problem, U0, config, key):
    R = config.restarts
    noise = config.init_noise * jax.random.normal(key, (R - 1,) + U0.shape, jnp.result_type(U0, float))
    inits = jnp.concatenate([U0[None], U0[None] + noise], axis=0)
    if config.bounds != "none":
        lo, hi = _bounds(problem, U0, config.bounds)
        inits = jnp.clip(inits, lo, hi)
    return inits


def _core(problem: Problem, U0: Array, config: ShootingConfig, key) -> ShootingResult:
    if config.restarts == 1:
        return _single(problem, U0, config)
    inits = _restart_inits(problem, U0, config, key)
    res = jax.vmap(lambda u: _single(problem, u, config))(inits)
    score = jnp.where(jnp.isfinite(res.cost), res.cost, jnp.inf)
    i = jnp.argmin(score)
    best = jax.tree_util.tree_map(lambda a: a[i], res)
    return best._replace(restart_costs=res.cost)


@partial(jax.jit, static_argnames=("config",))
def _solve_jit(problem, U0, config, key):
    _TRACES["solve"] += 1
    return _core(problem, U0, config, key)


# --------------------------------------------------------------------------- validation

def _concrete(a) -> bool:
    return not isinstance(a, jax.core.Tracer)


_SHAPE_CACHE: dict = {}


def _check_dynamics(problem: Problem, nx: int, nu: int):
    x = jax.ShapeDtypeStruct((nx,), jnp.result_type(problem.x0, float))
    u = jax.ShapeDtypeStruct((nu,), jnp.result_type(float))
    p_spec = jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(np.shape(a), jnp.result_type(a)), problem.params)
    leaves, tdef = jax.tree_util.tree_flatten(p_spec)
    key = (problem.dynamics, nx, nu, tdef, tuple((l.shape, str(l.dtype)) for l in leaves))
    try:
        hash(key)
    except TypeError:
        key = None
    out = _SHAPE_CACHE.get(key) if key is not None else None
    if out is None:
        try:
            out = jax.eval_shape(problem.dynamics, x, u, p_spec)
        except Exception as e:  # shape errors inside the user's dynamics
            raise ValueError(f"dynamics(x0 [{nx}], u [{nu}], params) failed: {type(e).__name__}: {e}") from e
        if key is not None:
            _SHAPE_CACHE[key] = out
    if not hasattr(out, "shape") or tuple(out.shape) != (nx,):
        raise ValueError(f"dynamics must map x0 [{nx}] and u [{nu}] to a state [{nx}], got "
                         f"{getattr(out, 'shape', type(out).__name__)}; check x0 and U0 shapes")


def _validate(problem: Problem, U0, config: ShootingConfig, key, *, check_dyn: bool = True):
    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be a ddc.shooting.Problem, got {type(problem).__name__}")
    if not isinstance(config, ShootingConfig):
        raise ValueError(f"config must be a ShootingConfig, got {type(config).__name__}")
    if not callable(problem.dynamics):
        raise ValueError("problem.dynamics must be callable f(x, u, params)")
    if not callable(problem.cost):
        raise ValueError("problem.cost must be a ddc.costs.Term or a function (X, U, cost_params)")
    check_ndim("x0", problem.x0, 1, "a single state [nx]; use solve_many for batches")
    check_ndim("U0", U0, 2, "controls [T, nu]")
    T, nu = np.shape(U0)
    nx = np.shape(problem.x0)[0]
    if T <= 0:
        raise ValueError(f"U0 must have a positive horizon T (U0.shape[0]), got U0 shape {np.shape(U0)}")
    if nu <= 0 or nx <= 0:
        raise ValueError(f"x0 and U0 need nonzero state/control sizes, got x0 {np.shape(problem.x0)}, "
                         f"U0 {np.shape(U0)}")
    if _concrete(problem.x0):
        check_finite("x0", problem.x0)
    if _concrete(U0):
        check_finite("U0", U0)
    if config.bounds != "none":
        for nm in ("u_low", "u_high"):
            b = getattr(problem, nm)
            if b is None:
                raise ValueError(f"problem.{nm} is required with bounds={config.bounds!r}")
            if np.shape(b) not in ((), (nu,)):
                raise ValueError(f"problem.{nm} must have shape ({nu},) (or be a scalar), got {np.shape(b)}")
        if _concrete(problem.u_low) and _concrete(problem.u_high):
            lo, hi = np.broadcast_to(np.asarray(problem.u_low, float), (nu,)), \
                np.broadcast_to(np.asarray(problem.u_high, float), (nu,))
            if np.isnan(lo).any() or np.isnan(hi).any():
                raise ValueError("problem.u_low/u_high contain NaN")
            if config.bounds == "squash" and not (np.isfinite(lo).all() and np.isfinite(hi).all()):
                raise ValueError("bounds='squash' needs finite problem.u_low and problem.u_high")
            if np.any(lo >= hi) if config.bounds == "squash" else np.any(lo > hi):
                raise ValueError(f"problem.u_low must be below problem.u_high, got {lo} and {hi}")
    if check_dyn:
        _check_dynamics(problem, nx, nu)
    if isinstance(problem.cost, Term):
        problem.cost.check_params(problem.cost_params, nx, nu, T, "problem.cost_params")
    if config.restarts > 1 and key is None:
        raise ValueError(f"key (a jax.random key) is required when config.restarts={config.restarts} > 1")


# --------------------------------------------------------------------------- public solvers

def solve(problem: Problem, U0: Array, config: ShootingConfig = ShootingConfig(), key=None) -> ShootingResult:
    r"""Single shooting :math:`\min_U \ell(X(U), U)` from ``U0 [T, nu]``.

    Validates on the host (shapes, finiteness, option names), then runs one jitted solve (the
    jit cache is keyed on the problem's static part, the config and the array shapes). With
    ``config.restarts > 1`` this is :func:`solve_restarts` and needs ``key``.
    """
    _validate(problem, U0, config, key)
    return _solve_jit(problem, jnp.asarray(U0, jnp.result_type(U0, float)), config, key)


def solve_restarts(problem: Problem, U0: Array, config: ShootingConfig, key) -> ShootingResult:
    r"""Best of ``config.restarts`` starts :math:`U_0, U_0 + \sigma\epsilon_1, \dots` (``vmap``-ed),
    :math:`\epsilon_r \sim N(0, I)`, :math:`\sigma` = ``config.init_noise``; the lowest finite
    final cost wins and ``restart_costs`` lists all of them."""
    if not isinstance(config, ShootingConfig):
        raise ValueError(f"config must be a ShootingConfig, got {type(config).__name__}")
    if config.restarts < 2:
        raise ValueError(f"solve_restarts needs config.restarts >= 2, got {config.restarts}")
    return solve(problem, U0, config, key)


def _axes_spec(in_axes) -> tuple:
    if in_axes is None:
        in_axes = ("x0",)
    if isinstance(in_axes, str):
        in_axes = (in_axes,)
    if isinstance(in_axes, dict):
        items = dict(in_axes)
    else:
        items = {n: 0 for n in in_axes}
    bad = [n for n in items if n not in _DATA_FIELDS]
    if bad:
        raise ValueError(f"in_axes names unknown problem fields {bad}; expected some of {_DATA_FIELDS}")
    for n, a in items.items():
        if a is not None and (isinstance(a, bool) or not isinstance(a, (int, np.integer))):
            raise ValueError(f"in_axes[{n!r}] must be an int axis or None, got {a!r}")
    return tuple((n, None if items.get(n) is None else int(items[n])) for n in _DATA_FIELDS)


@partial(jax.jit, static_argnames=("config", "axes", "u_axis"))
def _solve_many_jit(problem, U0, config, keys, axes, u_axis):
    _TRACES["solve_many"] += 1
    ax = dict(axes)
    p_axes = Problem(problem.dynamics, problem.cost, ax["x0"], ax["params"], ax["cost_params"],
                     ax["u_low"], ax["u_high"], problem.residual)
    k_axis = None if keys is None else 0
    return jax.vmap(lambda p, u, k: _core(p, u, config, k), in_axes=(p_axes, u_axis, k_axis))(problem, U0, keys)


def solve_many(problem: Problem, U0: Array, config: ShootingConfig = ShootingConfig(), key=None,
               in_axes=("x0",)) -> ShootingResult:
    r"""Solve ``B`` problems at once: ``vmap(solve)`` over the problem arrays named in ``in_axes``.

    Args:
      problem: a :class:`Problem` whose batched fields carry a leading axis ``B`` on every leaf
        (e.g. ``x0 [B, nx]``, ``cost_params`` with ``ref [B, K, d]``); the other fields are shared.
      U0: ``[T, nu]`` (shared) or ``[B, T, nu]``.
      in_axes: names of the batched fields (axis 0), or a dict ``{field: axis | None}``.
        Fields: ``x0``, ``params``, ``cost_params``, ``u_low``, ``u_high``. To batch part of a
        pytree field, broadcast its other leaves to ``[B, ...]``.
      key: needed with ``config.restarts > 1`` (split into one key per problem).

    Returns:
      :class:`ShootingResult` with a leading axis ``B`` on every field.
    """
    axes = _axes_spec(in_axes)
    leaves_b = []
    for n, a in axes:
        if a is None:
            continue
        for leaf in jax.tree_util.tree_leaves(getattr(problem, n)):
            if np.ndim(leaf) <= a:
                raise ValueError(f"problem.{n} is batched on axis {a} but has a leaf of shape {np.shape(leaf)}")
            leaves_b.append((n, np.shape(leaf)[a]))
    u_axis = 0 if np.ndim(U0) == 3 else None
    if u_axis is not None:
        leaves_b.append(("U0", np.shape(U0)[0]))
    if not leaves_b:
        raise ValueError("solve_many: nothing is batched; name batched fields in in_axes or pass U0 [B, T, nu]")
    sizes = {b for _, b in leaves_b}
    if len(sizes) != 1:
        raise ValueError(f"solve_many: batched leading sizes disagree: {leaves_b}")
    B = sizes.pop()
    if B == 0:
        raise ValueError("solve_many: the batch is empty")
    # Validate one representative problem on the host.
    take0 = lambda tree, a: tree if a is None else jax.tree_util.tree_map(lambda l: jnp.take(l, 0, axis=a), tree)
    one = problem.replace(**{n: take0(getattr(problem, n), a) for n, a in axes})
    U_one = U0[0] if u_axis == 0 else U0
    _validate(one, U_one, config, key)
    for n, a in axes:  # finiteness of all batched x0s, not just the first
        if n == "x0" and a is not None and _concrete(problem.x0):
            check_finite("x0", problem.x0)
    if u_axis is not None and _concrete(U0):
        check_finite("U0", U0)
    keys = None if config.restarts == 1 else jax.random.split(key, B)
    return _solve_many_jit(problem, jnp.asarray(U0, jnp.result_type(U0, float)), config, keys, axes, u_axis)


# --------------------------------------------------------------------------- MPC

def shift_controls(U: Array, fill: str = "last") -> Array:
    r"""Warm start for the next tick: :math:`(u_1, \dots, u_{T-1}, u_{fill})` with
    :math:`u_{fill} = u_{T-1}` (``"last"``) or 0 (``"zero"``). ``U [T, nu] -> [T, nu]``."""
    check_choice("fill", fill, ("last", "zero"))
    tail = U[-1:] if fill == "last" else jnp.zeros_like(U[-1:])
    return jnp.concatenate([U[1:], tail], axis=0)


@dataclass(frozen=True)
class MPCConfig:
    """Receding-horizon options (static).

    Attributes:
      shooting: the solver run at each tick (``iterations`` = fixed iterations per tick).
      ticks: number of closed-loop steps for :func:`mpc`.
      shift_fill: ``"last"`` or ``"zero"``: how the warm start's last control is filled.
      set_u_prev: write the last applied control into every :class:`ddc.costs.Jerk` term with
        ``use_prev=True`` before each solve.
    """

    shooting: ShootingConfig = ShootingConfig(iterations=20)
    ticks: int = 50
    shift_fill: str = "last"
    set_u_prev: bool = True

    def __post_init__(self):
        if not isinstance(self.shooting, ShootingConfig):
            raise ValueError(f"shooting must be a ShootingConfig, got {type(self.shooting).__name__}")
        check_positive_int("ticks", self.ticks)
        check_choice("shift_fill", self.shift_fill, ("last", "zero"))


class MPCState(NamedTuple):
    """Closed-loop state: plant state ``x [nx]``, warm-start plan ``U [H, nu]``, tick ``t``,
    last applied control ``u_prev [nu]``, PRNG ``key`` (restarts)."""

    x: Array
    U: Array
    t: Array
    u_prev: Array
    key: Array


class MPCTick(NamedTuple):
    """What one tick did: state before ``x``, applied ``u`` (the plan's first control), the
    plan's cost on the model ``plan_cost``, the per-step cost of ``(x, u)`` at ``t=0`` of the
    window ``stage_cost`` (NaN if the cost has no per-step form), solver ``status``,
    ``grad_norm``, and the optimized ``plan [H, nu]``."""

    x: Array
    u: Array
    plan_cost: Array
    stage_cost: Array
    status: Array
    grad_norm: Array
    plan: Array


class MPCResult(NamedTuple):
    """Closed loop over ``K`` ticks: ``X [K+1, nx]`` (plant states), ``U [K, nu]`` (applied),
    ``plan_cost [K]``, ``stage_cost [K]``, ``status [K]``, ``grad_norm [K]``,
    ``plans [K, H, nu]``, and the final :class:`MPCState`."""

    X: Array
    U: Array
    plan_cost: Array
    stage_cost: Array
    status: Array
    grad_norm: Array
    plans: Array
    state: MPCState


def mpc_init(problem: Problem, U0: Array, key=None, u_prev: Array | None = None) -> MPCState:
    """Initial MPC state: plant at ``problem.x0``, warm start ``U0 [H, nu]``."""
    check_ndim("x0", problem.x0, 1, "a single state [nx]")
    check_ndim("U0", U0, 2, "controls [H, nu]")
    if np.shape(U0)[0] <= 0:
        raise ValueError(f"U0 must have a positive horizon H, got shape {np.shape(U0)}")
    dtype = jnp.result_type(U0, float)
    nu = np.shape(U0)[1]
    up = jnp.zeros(nu, dtype) if u_prev is None else jnp.asarray(u_prev, dtype)
    if up.shape != (nu,):
        raise ValueError(f"u_prev must have shape ({nu},), got {up.shape}")
    k = jax.random.PRNGKey(0) if key is None else key
    return MPCState(jnp.asarray(problem.x0, jnp.result_type(problem.x0, float)), jnp.asarray(U0, dtype),
                    jnp.zeros((), jnp.int32), up, k)


def _with_u_prev(cost, cp, u_prev):
    """Cost params with ``u_prev`` written into every ``Jerk(use_prev=True)`` term."""
    if isinstance(cost, Jerk):
        return {**cp, "u_prev": u_prev} if cost.use_prev else cp
    if isinstance(cost, Total):
        names = [t.name for t in cost.terms if isinstance(t, Jerk) and t.use_prev]
        if names:
            cp = dict(cp)
            for n in names:
                cp[n] = {**cp[n], "u_prev": u_prev}
    return cp


def _stage_value(cost, x, u, cp):
    if isinstance(cost, Term) and cost.per_step:
        return cost.stage(x, u, jnp.zeros((), jnp.int32), cp)
    return jnp.asarray(jnp.nan, jnp.result_type(x, float))


def _mpc_step_core(problem, state: MPCState, config: MPCConfig, plant, plant_params, cost_params):
    cp = problem.cost_params if cost_params is None else cost_params
    if config.set_u_prev:
        cp = _with_u_prev(problem.cost, cp, state.u_prev)
    prob = problem.replace(x0=state.x, cost_params=cp)
    key, sub = jax.random.split(state.key)
    res = _core(prob, state.U, config.shooting, sub if config.shooting.restarts > 1 else None)
    u = res.U[0]
    if plant is None:
        pp = problem.params if plant_params is None else plant_params
        dx = problem.dynamics(state.x, u, pp)
        x_next = state.x + dx if problem.residual else dx
    else:
        x_next = plant(state.x, u, plant_params)
    new = MPCState(x=x_next, U=shift_controls(res.U, config.shift_fill), t=state.t + 1, u_prev=u, key=key)
    info = MPCTick(x=state.x, u=u, plan_cost=res.cost, stage_cost=_stage_value(problem.cost, state.x, u, cp),
                   status=res.status, grad_norm=res.grad_norm, plan=res.U)
    return new, info


@partial(jax.jit, static_argnames=("config", "plant"))
def _mpc_step_jit(problem, state, config, plant, plant_params, cost_params):
    _TRACES["mpc_step"] += 1
    return _mpc_step_core(problem, state, config, plant, plant_params, cost_params)


def _validate_mpc(problem, U, config, plant, state_key_needed):
    if not isinstance(config, MPCConfig):
        raise ValueError(f"config must be an MPCConfig, got {type(config).__name__}")
    if plant is not None and not callable(plant):
        raise ValueError("plant must be a callable plant(x, u, plant_params) -> x_next, or None")
    _validate(problem, U, config.shooting, jax.random.PRNGKey(0) if state_key_needed else None)


def mpc_step(problem: Problem, state: MPCState, config: MPCConfig = MPCConfig(), plant: Callable | None = None,
             plant_params: PyTree = None, cost_params: PyTree = None) -> tuple[MPCState, MPCTick]:
    r"""One receding-horizon tick.

    1. Solve the shooting problem from ``state.x`` and warm start ``state.U`` for
       ``config.shooting.iterations`` iterations (``cost_params`` overrides the problem's).
    2. Apply the first control to the plant: :math:`x^+ = \text{plant}(x, u_0, \text{plant\_params})`
       (``plant=None``: the problem's own dynamics, with ``plant_params`` or ``problem.params``).
    3. Shift the plan (:func:`shift_controls`) as the next warm start.

    ``plant`` is static: pass the same function object every call (not a fresh lambda).
    """
    _validate_mpc(problem.replace(x0=state.x), state.U, config, plant, True)
    return _mpc_step_jit(problem, state, config, plant, plant_params, cost_params)


@partial(jax.jit, static_argnames=("config", "plant"))
def _mpc_jit(problem, state, config, plant, plant_params, cost_params_seq):
    _TRACES["mpc"] += 1

    def tick(s, cp):
        return _mpc_step_core(problem, s, config, plant, plant_params, cp)

    if cost_params_seq is None:
        final, infos = lax.scan(lambda s, _: tick(s, None), state, None, length=config.ticks)
    else:
        final, infos = lax.scan(tick, state, cost_params_seq)
    X = jnp.concatenate([infos.x, final.x[None]], axis=0)
    return MPCResult(X=X, U=infos.u, plan_cost=infos.plan_cost, stage_cost=infos.stage_cost,
                     status=infos.status, grad_norm=infos.grad_norm, plans=infos.plan, state=final)


def mpc(problem: Problem, U0: Array | MPCState, config: MPCConfig = MPCConfig(), plant: Callable | None = None,
        plant_params: PyTree = None, key=None, cost_params_seq: PyTree = None) -> MPCResult:
    r"""Closed-loop receding-horizon control for ``config.ticks`` ticks as one jitted ``lax.scan``
    of :func:`mpc_step`, starting at ``problem.x0`` with warm start ``U0 [H, nu]``.

    ``U0`` may instead be an :class:`MPCState` (e.g. ``previous_result.state``) to continue a run
    in chunks (for progress reporting); ``problem.x0`` and ``key`` are then ignored.
    ``cost_params_seq``: optional cost params with a leading axis ``[ticks, ...]`` (time-varying
    references: tick ``k`` solves with ``cost_params_seq[k]``); default ``problem.cost_params``.
    """
    init_state = U0 if isinstance(U0, MPCState) else None
    if init_state is not None:
        U0 = init_state.U
        problem = problem.replace(x0=init_state.x)
        key = init_state.key
    if not isinstance(config, MPCConfig):
        raise ValueError(f"config must be an MPCConfig, got {type(config).__name__}")
    if cost_params_seq is not None:
        lead = {np.shape(l)[0] if np.ndim(l) else None for l in jax.tree_util.tree_leaves(cost_params_seq)}
        if lead != {config.ticks}:
            raise ValueError(f"cost_params_seq leaves must have leading size ticks={config.ticks}, got {lead}")
        first = jax.tree_util.tree_map(lambda l: l[0], cost_params_seq)
        _validate_mpc(problem.replace(cost_params=first), U0, config, plant, key is not None)
    else:
        _validate_mpc(problem, U0, config, plant, key is not None)
    if config.shooting.restarts > 1 and key is None:
        raise ValueError(f"key is required when config.shooting.restarts={config.shooting.restarts} > 1")
    state = mpc_init(problem, U0, key) if init_state is None else init_state
    return _mpc_jit(problem, state, config, plant, plant_params, cost_params_seq)
