r"""iLQR / DDP / BoxDDP / RDDP, with the value-function expansion along the solution.

Problem (one, unbatched):

.. math::
   \min_{U}\ J = \sum_{t=0}^{T-1} \ell(x_t, u_t, t, \theta) + \ell_T(x_T, \theta)
   \quad\text{s.t.}\quad x_{t+1} = f(x_t, u_t, \theta),\ x_0 \text{ given},\ \underline u_t \le u_t \le \overline u_t .

Backward pass (reversed ``lax.scan``), with :math:`V'` the next value expansion:

.. math::
   Q_x = \ell_x + f_x^\top V'_x,\quad Q_u = \ell_u + f_u^\top V'_x,\quad
   Q_{xx} = \ell_{xx} + f_x^\top V'_{xx} f_x\ [+\,V'_x\cdot f_{xx}],\\
   Q_{uu} = \ell_{uu} + f_u^\top V'_{xx} f_u\ [+\,V'_x\cdot f_{uu}],\quad
   Q_{ux} = \ell_{ux} + f_u^\top V'_{xx} f_x\ [+\,V'_x\cdot f_{ux}],

(bracketed terms for ``method="ddp"`` only; ``"ilqr"`` is Gauss-Newton), then
:math:`k = -\tilde Q_{uu}^{-1}Q_u`, :math:`K = -\tilde Q_{uu}^{-1}Q_{ux}` with
:math:`\tilde Q_{uu} = Q_{uu} + \mu I` (Levenberg-Marquardt, schedule of Tassa, Erez & Todorov
2012), and :math:`V_x = Q_x + K^\top Q_{uu}k + K^\top Q_u + Q_{ux}^\top k`,
:math:`V_{xx} = Q_{xx} + K^\top Q_{uu}K + K^\top Q_{ux} + Q_{ux}^\top K`.

BoxDDP (Tassa, Mansard & Todorov 2014): with control bounds, :math:`k` solves the box QP
:math:`\min \tfrac12\delta u^\top\tilde Q_{uu}\delta u + Q_u^\top\delta u` s.t.
:math:`\underline u - u \le \delta u \le \overline u - u` (``ddc.qp.box_qp``) and :math:`K` is
zero on the clamped rows, :math:`K_f = -\tilde Q_{uu,ff}^{-1} Q_{ux,f}`; the forward pass clips.

Forward pass: :math:`u_t = \bar u_t + a\,k_t + K_t(x_t - \bar x_t)` for a fixed set of step sizes
:math:`a` evaluated at once (``vmap``); the lowest cost that passes the expected-decrease test
:math:`J - J(a) \ge c\,\Delta(a)`, :math:`\Delta(a) = -a\sum k^\top Q_u - \tfrac{a^2}2\sum k^\top Q_{uu}k`,
is taken; if none passes, :math:`\mu` grows and the step is retried.

RDDP (Le Lidec, Montaut, Schmid, Laptev, Carpentier 2022): the dynamics are replaced by the
randomized smoothing in the control :math:`f_\varepsilon(x,u) = \mathbb E[f(x,u+\varepsilon Z)]`
(``ddc.smoothing``), estimated with M samples per time step, in both passes; the samples are
drawn from one key per iteration (the same in the linearization and every line-search rollout);
at the start of each iteration the nominal is re-rolled under the new samples (:math:`a = 0`),
with the current feedback and open loop, keeping the cheaper of the two. :math:`\varepsilon` and
the tolerance :math:`\alpha` follow the adaptive schedule ``ddc.smoothing.AdaptiveSchedule``: a
sub-problem runs until :math:`\|Q_u\|_\infty<\alpha` (after at least ``min_level_iter`` step
attempts), or stalls (no decrease, μ exhausted, ``max_level_iter`` attempts); then
:math:`\varepsilon\leftarrow\varepsilon/\rho`, :math:`\alpha\leftarrow\alpha/\gamma` (the next
iteration only re-linearizes). The solve ends when the sub-problem at
:math:`(\varepsilon_{min},\alpha_{min})` ends: CONVERGED if it met :math:`\alpha_{min}`, MAX_ITER if
it ran out of attempts.

Usage::

    prob = ddp.Problem(dynamics=f, cost=l, terminal=lT, horizon=T)      # static, build once
    data = ddp.ProblemData(x0=x0, params=theta)                          # arrays
    res  = ddp.solve(prob, data, U0, ddp.DDPConfig(method="ilqr"))
    res  = ddp.solve(prob, data._replace(u_lower=-1., u_upper=1.), U0, cfg)           # BoxDDP
    res  = ddp.solve(prob, data, U0, ddp.DDPConfig(smoothing=ddp.SmoothingConfig()))  # RDDP
    many = ddp.solve_many(prob, ddp.ProblemData(x0=X0s, params=thetas), U0, cfg)     # vmap
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ddc import smoothing as sm
from ddc._checks import check_choice, check_finite, check_ndim, check_positive_int
from ddc._types import Array, PyTree, Status
from ddc.qp import box_qp, clamped_mask, masked_solve

METHODS = ("ilqr", "ddp")
DEFAULT_STEPS = tuple(float(a) for a in 10.0 ** np.linspace(0.0, -3.0, 11))


# ----------------------------------------------------------------------------- problem / config


@dataclass(frozen=True)
class Problem:
    """Static part of an optimal-control problem (functions and horizon).

    ``dynamics(x [nx], u [nu], params) -> [nx]``, ``cost(x, u, t, params) -> scalar`` (``t`` an
    int array), ``terminal(x, params) -> scalar``. Frozen and compared field by field (the
    functions by identity), so it is a valid static argument: build it once, with named
    functions, not fresh lambdas on every call.
    """

    dynamics: Callable
    cost: Callable
    terminal: Callable
    horizon: int

    def __post_init__(self):
        for name in ("dynamics", "cost", "terminal"):
            if not callable(getattr(self, name)):
                raise TypeError(f"Problem.{name} must be callable, got {getattr(self, name)!r}")
        check_positive_int("horizon", self.horizon)


class ProblemData(NamedTuple):
    """Array part of a problem (a pytree; batch it for :func:`solve_many`).

    ``x0 [nx]``; ``params`` any pytree of arrays (or None); ``u_lower``/``u_upper``: None
    (unbounded), or scalar / ``[nu]`` / ``[T, nu]`` bounds, ``±inf`` for an open side. Giving
    bounds switches the solver to BoxDDP.
    """

    x0: Array
    params: PyTree = None
    u_lower: Array | None = None
    u_upper: Array | None = None


@dataclass(frozen=True)
class SmoothingConfig:
    """RDDP options (static).

    ``num_samples`` M per time step; ``estimator``/``noise``/``x_jacobian`` as in
    ``ddc.smoothing.SmoothedDynamics``; ``schedule`` the adaptive (ε, α) schedule;
    ``noise_scale``: optional per-control scale ``[nu]`` (the noise is ``ε·noise_scale∘Z``).
    ``max_level_iter``: a sub-problem also ends after this many iterations (the samples are
    redrawn every iteration, so where the optimum sits on a kink of ``f`` the estimated
    ``‖Q_u‖`` keeps a noise floor and ``α`` may never be met); at the last level that ends the
    solve with status MAX_ITER. ``min_level_iter``: step attempts required at a level before
    ``‖Q_u‖ < α`` may end it (at a symmetric saddle the first gradient is tiny but not a minimum;
    one attempted step lets the noise-broken symmetry grow).
    """

    num_samples: int = 4
    estimator: str = "first_order"
    noise: str = "gaussian"
    x_jacobian: str = "sampled_mean"
    schedule: sm.AdaptiveSchedule = sm.AdaptiveSchedule()
    noise_scale: tuple | None = None
    max_level_iter: int = 50
    min_level_iter: int = 1

    def __post_init__(self):
        check_positive_int("SmoothingConfig.num_samples", self.num_samples)
        check_positive_int("SmoothingConfig.max_level_iter", self.max_level_iter)
        if not (isinstance(self.min_level_iter, int) and 0 <= self.min_level_iter <= self.max_level_iter):
            raise ValueError(f"SmoothingConfig.min_level_iter must be an int in [0, max_level_iter], got {self.min_level_iter!r}")
        check_choice("SmoothingConfig.estimator", self.estimator, sm.ESTIMATORS)
        check_choice("SmoothingConfig.noise", self.noise, sm.NOISES)
        check_choice("SmoothingConfig.x_jacobian", self.x_jacobian, sm.X_JACOBIANS)
        if not isinstance(self.schedule, sm.AdaptiveSchedule):
            raise TypeError(f"SmoothingConfig.schedule must be a ddc.smoothing.AdaptiveSchedule, got {self.schedule!r}")
        sm.check_schedule(self.schedule)
        if self.noise_scale is not None:
            if not isinstance(self.noise_scale, tuple) or not all(np.isfinite(s) and s > 0 for s in self.noise_scale):
                raise ValueError(f"SmoothingConfig.noise_scale must be a tuple of positive floats, got {self.noise_scale!r}")


@dataclass(frozen=True)
class DDPConfig:
    """Solver options (static, hashable).

    method: ``"ilqr"`` (Gauss-Newton) or ``"ddp"`` (with the dynamics' second derivatives).
    max_iter: iteration cap; one iteration = line search + relinearization + backward pass.
    tol_qu: stop when ``‖Q_u‖_∞ ≤ tol_qu`` (projected on the box for BoxDDP). Not used by RDDP,
      whose last threshold is ``schedule.alpha_min``.
    tol_rel: stop when an accepted step lowers the cost by less than ``tol_rel·|J|``.
    mu_init, mu_min, mu_max, mu_factor: Levenberg-Marquardt on ``Q_uu`` (Tassa 2012): on success
      ``dμ ← min(dμ/f, 1/f)``, ``μ ← μ·dμ`` (0 below ``mu_min``); on failure
      ``dμ ← max(dμ·f, f)``, ``μ ← max(μ·dμ, mu_min)``; giving up above ``mu_max``.
    line_search: candidate step sizes, all rolled out at once.
    armijo: expected-decrease ratio ``c`` to accept a step.
    boxqp_max_iter: projected-Newton iterations per time step in BoxDDP.
    smoothing: ``SmoothingConfig`` turns the solver into RDDP (``method="ilqr"`` only).
    """

    method: str = "ilqr"
    max_iter: int = 100
    tol_qu: float = 1e-6
    tol_rel: float = 1e-10
    mu_init: float = 0.0
    mu_min: float = 1e-6
    mu_max: float = 1e10
    mu_factor: float = 1.6
    line_search: tuple = DEFAULT_STEPS
    armijo: float = 1e-4
    boxqp_max_iter: int = 50
    smoothing: SmoothingConfig | None = None

    def __post_init__(self):
        check_choice("DDPConfig.method", self.method, METHODS)
        check_positive_int("DDPConfig.max_iter", self.max_iter)
        check_positive_int("DDPConfig.boxqp_max_iter", self.boxqp_max_iter)
        if not isinstance(self.line_search, tuple) or len(self.line_search) == 0 or not all(
                0 < a <= 1 for a in self.line_search):
            raise ValueError(f"DDPConfig.line_search must be a non-empty tuple of step sizes in (0, 1], got {self.line_search!r}")
        for name in ("tol_qu", "tol_rel", "mu_min", "mu_max"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"DDPConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if not self.mu_init >= 0 or not self.mu_factor > 1:
            raise ValueError(f"DDPConfig needs mu_init >= 0 and mu_factor > 1, got {self.mu_init}, {self.mu_factor}")
        if self.smoothing is not None:
            if not isinstance(self.smoothing, SmoothingConfig):
                raise TypeError(f"DDPConfig.smoothing must be a SmoothingConfig or None, got {self.smoothing!r}")
            if self.method != "ilqr":
                raise ValueError("DDPConfig.smoothing (RDDP) needs method='ilqr': second derivatives of the "
                                 "smoothed dynamics are not estimated")


class DDPResult(NamedTuple):
    """Solution and diagnostics. Histories have length ``max_iter + 1``: entry 0 is the initial
    iterate, entry ``i`` the iterate after iteration ``i``; entries past ``n_iter`` are NaN.

    X ``[T+1,nx]``, U ``[T,nu]``: the final nominal (for RDDP, rolled out with the smoothed
      dynamics ``f_ε``; where ``f_ε`` turned non-finite, status ``NONFINITE``, U is the last
      finite iterate and X its rollout under the unsmoothed ``f``).
      K ``[T,nu,nx]``, k ``[T,nu]``: gains of the last backward pass, at (X, U).
    cost: ``J(X, U)`` of the solved problem (RDDP: under the last noise samples).
    true_cost: ``J`` of ``U`` rolled out open-loop with the unsmoothed ``f`` (== cost otherwise).
    qu_norm: final ``‖Q_u‖_∞`` (projected on the box). V_x ``[T+1,nx]``, V_xx ``[T+1,nx,nx]``:
      value-function expansion at X (``V[T]`` from the terminal cost).
    cost_history, true_cost_history, qu_norm_history, eps_history (NaN without smoothing),
      mu_history, step_history (accepted step size, 0 when rejected or skipped).
    n_iter: iterations run. status: ``ddc.Status`` code.
    """

    X: Array
    U: Array
    K: Array
    k: Array
    cost: Array
    true_cost: Array
    qu_norm: Array
    V_x: Array
    V_xx: Array
    cost_history: Array
    true_cost_history: Array
    qu_norm_history: Array
    eps_history: Array
    mu_history: Array
    step_history: Array
    n_iter: Array
    status: Array


# ----------------------------------------------------------------------------- internals


class _Derivs(NamedTuple):
    fx: Array
    fu: Array
    lx: Array
    lu: Array
    lxx: Array
    luu: Array
    lux: Array
    lTx: Array
    lTxx: Array
    fxx: Array | None
    fux: Array | None
    fuu: Array | None


class _Backward(NamedTuple):
    k: Array
    K: Array
    Qu: Array
    Vx: Array  # [T+1, nx]
    Vxx: Array  # [T+1, nx, nx]
    dV1: Array
    dV2: Array
    fail: Array


class _State(NamedTuple):
    it: Array
    X: Array
    U: Array
    J: Array
    derivs: _Derivs
    bw: _Backward
    mu: Array
    dmu: Array
    sched: sm.ScheduleState
    stale: Array  # the schedule just advanced: re-linearize before the next step
    level_it: Array  # step attempts at the current (ε, α) level
    fresh: Array  # nothing linearized yet: the next pass only linearizes
    status: Array
    hist: tuple


def _sym(A):
    return 0.5 * (A + jnp.swapaxes(A, -1, -2))


def _bounds(data: ProblemData):
    return data.u_lower is not None


class _Solver:
    """Builds the jittable pieces for one (problem, config, box) combination at trace time."""

    def __init__(self, problem: Problem, config: DDPConfig, box: bool):
        self.p, self.c, self.box = problem, config, box
        self.T = problem.horizon
        self.second = config.method == "ddp"
        self.sc = config.smoothing
        if self.sc is not None:
            self.sd = sm.SmoothedDynamics(problem.dynamics, None, self.sc.num_samples, self.sc.estimator,
                                          self.sc.noise, self.sc.x_jacobian)

    # -- dynamics
    def sigma(self, eps, nu, dtype):
        scale = jnp.ones((nu,), dtype) if self.sc.noise_scale is None else jnp.asarray(self.sc.noise_scale, dtype)
        return eps * scale

    def step_fn(self, params, smoothed: bool):
        f = self.p.dynamics
        if smoothed and self.sc is not None:
            return lambda x, u, key, sig: self.sd.value(x, u, params, key, sig)
        return lambda x, u, key, sig: f(x, u, params)

    def keys(self, key, it):
        return jax.random.split(jax.random.fold_in(key, it), self.T)

    # -- rollouts
    def rollout(self, data, X, U, k, K, a, keys, sig, smoothed=True, feedback=True):
        """Closed-loop rollout of ``u = U + a k + K (x - X)``, clipped to the box. Returns (X, U, J)."""
        f = self.step_fn(data.params, smoothed)
        cost, term = self.p.cost, self.p.terminal
        lo, hi = data.u_lower, data.u_upper

        def body(x, inp):
            xb, ub, kt, Kt, key, t, l_, h_ = inp
            u = ub + a * kt
            if feedback:
                u = u + Kt @ (x - xb)
            if self.box:
                u = jnp.clip(u, l_, h_)
            xn = f(x, u, key, sig)
            return xn, (xn, u, cost(x, u, t, data.params))

        T = self.T
        lo_ = lo if self.box else jnp.zeros((T, 0))
        hi_ = hi if self.box else jnp.zeros((T, 0))
        xT, (Xs, Us, cs) = lax.scan(body, data.x0, (X[:-1], U, k, K, keys, jnp.arange(T), lo_, hi_))
        Xn = jnp.concatenate([data.x0[None], Xs], 0)
        J = jnp.sum(cs) + term(xT, data.params)
        return Xn, Us, J

    # -- derivatives (vmap over time, once per iteration)
    def derivatives(self, data, X, U, keys, sig) -> _Derivs:
        p, params = self.p, data.params
        ts = jnp.arange(self.T)
        Xt = X[:-1]
        if self.sc is not None:
            _, fx, fu = jax.vmap(lambda x, u, key: self.sd(x, u, params, key, sig))(Xt, U, keys)
        else:
            fx, fu = jax.vmap(jax.jacfwd(p.dynamics, argnums=(0, 1)), in_axes=(0, 0, None))(Xt, U, params)
        lx, lu = jax.vmap(jax.grad(p.cost, argnums=(0, 1)), in_axes=(0, 0, 0, None))(Xt, U, ts, params)
        (lxx, _), (lux, luu) = jax.vmap(jax.hessian(p.cost, argnums=(0, 1)), in_axes=(0, 0, 0, None))(Xt, U, ts, params)
        lTx = jax.grad(p.terminal)(X[-1], params)
        lTxx = jax.hessian(p.terminal)(X[-1], params)
        fxx = fux = fuu = None
        if self.second:
            (fxx, _), (fux, fuu) = jax.vmap(jax.hessian(p.dynamics, argnums=(0, 1)), in_axes=(0, 0, None))(Xt, U, params)
        return _Derivs(fx, fu, lx, lu, _sym(lxx), _sym(luu), lux, lTx, _sym(lTxx), fxx, fux, fuu)

    # -- backward pass (reversed scan)
    def backward(self, d: _Derivs, data, U, k_ws, mu) -> _Backward:
        box = self.box
        nu = U.shape[1]
        eye = jnp.eye(nu, dtype=U.dtype)
        lo = data.u_lower - U if box else jnp.zeros((self.T, 0), U.dtype)
        hi = data.u_upper - U if box else jnp.zeros((self.T, 0), U.dtype)
        second = self.second
        qp_iter = self.c.boxqp_max_iter

        def body(carry, inp):
            Vx, Vxx, fail = carry
            fx, fu, lx, lu, lxx, luu, lux, fxx, fux, fuu, l_, h_, kw = inp
            Qx = lx + fx.T @ Vx
            Qu = lu + fu.T @ Vx
            Qxx = lxx + fx.T @ Vxx @ fx
            Quu = luu + fu.T @ Vxx @ fu
            Qux = lux + fu.T @ Vxx @ fx
            if second:
                Qxx = Qxx + jnp.einsum("i,ijk->jk", Vx, fxx)
                Quu = Quu + jnp.einsum("i,ijk->jk", Vx, fuu)
                Qux = Qux + jnp.einsum("i,ijk->jk", Vx, fux)
            Qxx, Quu = _sym(Qxx), _sym(Quu)
            Qr = Quu + mu * eye
            L = jnp.linalg.cholesky(Qr)
            ok = jnp.all(jnp.isfinite(L))
            if box:
                # Box QP on δu; a non-PD Q̃uu was already flagged by the Cholesky test.
                Qs = jnp.where(ok, Qr, eye)
                res = box_qp(Qs, Qu, l_, h_, kw, max_iter=qp_iter)
                kt = res.x
                Kt = -masked_solve(Qs, Qux, res.free)
            else:
                Ls = jnp.where(ok, L, eye)
                kt = -jax.scipy.linalg.cho_solve((Ls, True), Qu)
                Kt = -jax.scipy.linalg.cho_solve((Ls, True), Qux)
            Vx_n = Qx + Kt.T @ Quu @ kt + Kt.T @ Qu + Qux.T @ kt
            Vxx_n = _sym(Qxx + Kt.T @ Quu @ Kt + Kt.T @ Qux + Qux.T @ Kt)
            ok = ok & jnp.all(jnp.isfinite(Vxx_n)) & jnp.all(jnp.isfinite(Vx_n))
            Vx_n = jnp.where(ok, Vx_n, 0.0)
            Vxx_n = jnp.where(ok, Vxx_n, 0.0)
            dv1 = kt @ Qu
            dv2 = 0.5 * kt @ Quu @ kt
            return (Vx_n, Vxx_n, fail | ~ok), (kt, Kt, Qu, Vx_n, Vxx_n, dv1, dv2)

        T = self.T
        z = jnp.zeros((T, 0))
        xs = (d.fx, d.fu, d.lx, d.lu, d.lxx, d.luu, d.lux,
              d.fxx if second else z, d.fux if second else z, d.fuu if second else z, lo, hi, k_ws)
        (_, _, fail), (k, K, Qu, Vx, Vxx, dv1, dv2) = lax.scan(
            body, (d.lTx, d.lTxx, jnp.array(False)), xs, reverse=True)
        Vx = jnp.concatenate([Vx, d.lTx[None]], 0)
        Vxx = jnp.concatenate([Vxx, d.lTxx[None]], 0)
        return _Backward(k, K, Qu, Vx, Vxx, jnp.sum(dv1), jnp.sum(dv2), fail)

    def qu_norm(self, bw: _Backward, data, U):
        g = bw.Qu
        if self.box:
            g = jnp.where(clamped_mask(U, g, data.u_lower, data.u_upper), 0.0, g)
        return jnp.max(jnp.abs(g))

    # -- regularization schedule (Tassa 2012)
    def mu_up(self, mu, dmu):
        f = self.c.mu_factor
        dmu = jnp.maximum(dmu * f, f)
        return jnp.maximum(mu * dmu, self.c.mu_min), dmu

    def mu_down(self, mu, dmu):
        f = self.c.mu_factor
        dmu = jnp.minimum(dmu / f, 1.0 / f)
        m = mu * dmu
        return jnp.where(m > self.c.mu_min, m, 0.0), dmu

    def empty_backward(self, nx, nu, dtype) -> _Backward:
        T = self.T
        return _Backward(jnp.zeros((T, nu), dtype), jnp.zeros((T, nu, nx), dtype), jnp.zeros((T, nu), dtype),
                         jnp.zeros((T + 1, nx), dtype), jnp.zeros((T + 1, nx, nx), dtype),
                         jnp.zeros((), dtype), jnp.zeros((), dtype), jnp.array(True))

    def backward_reg(self, d, data, U, k_ws, mu, dmu):
        """Backward pass, raising μ until Q̃uu is positive definite everywhere (or μ > mu_max).

        One ``while_loop`` whose first pass uses ``mu`` as given (so the backward pass is traced once).
        """
        nx, nu = d.fx.shape[1], d.fu.shape[2]

        def cond(c):
            bw, mu_, _, first = c
            return first | (bw.fail & (mu_ <= self.c.mu_max))

        def body(c):
            _, mu_, dmu_, first = c
            mu_up, dmu_up = self.mu_up(mu_, dmu_)
            mu_ = jnp.where(first, mu_, mu_up)
            dmu_ = jnp.where(first, dmu_, dmu_up)
            return self.backward(d, data, U, k_ws, mu_), mu_, dmu_, jnp.array(False)

        bw, mu, dmu, _ = lax.while_loop(cond, body, (self.empty_backward(nx, nu, U.dtype), mu, dmu, jnp.array(True)))
        return bw, mu, dmu

    # -- the whole solve
    def solve(self, data: ProblemData, U0: Array, key: Array) -> DDPResult:
        """Iterations in one ``while_loop``. The state always holds the backward pass at the
        current iterate; the first pass through the body only linearizes (no step)."""
        c, T = self.c, self.T
        dtype = data.x0.dtype
        nx, nu = data.x0.shape[0], U0.shape[1]
        n_hist = c.max_iter + 1
        smooth = self.sc is not None
        if self.box:
            U0 = jnp.clip(U0, data.u_lower, data.u_upper)
        steps = jnp.asarray(c.line_search, dtype)
        zeros_k = jnp.zeros((T, nu), dtype)
        zeros_K = jnp.zeros((T, nu, nx), dtype)
        X_dummy = jnp.zeros((T + 1, nx), dtype)
        running = jnp.asarray(Status.NOT_STARTED, jnp.int32)
        if smooth:
            sched0 = sm.schedule_init(self.sc.schedule, dtype)
        else:
            sched0 = sm.ScheduleState(jnp.asarray(jnp.nan, dtype), jnp.asarray(jnp.nan, dtype))

        def sigma(sched):
            return self.sigma(sched.eps, nu, dtype) if smooth else None

        def true_rollout(U):
            """(X, J) of U open loop on the unsmoothed f."""
            X, _, J = self.rollout(data, X_dummy, U, zeros_k, zeros_K, 0.0, self.keys(key, 0), None,
                                   smoothed=False, feedback=False)
            return X, J

        def check(level_it, J, bw, U, derivs, mu, sched, rel_small):
            """(status, ‖Q_u‖, schedule, advanced) after a re-linearization."""
            qu = self.qu_norm(bw, data, U)
            finite = (jnp.isfinite(J) & jnp.isfinite(qu) & jnp.all(jnp.isfinite(derivs.fu))
                      & jnp.all(jnp.isfinite(derivs.fx)))
            exhausted = bw.fail | (mu > c.mu_max)
            if not smooth:
                status = jnp.where(~finite, Status.NONFINITE,
                                   jnp.where((qu <= c.tol_qu) | rel_small, Status.CONVERGED,
                                             jnp.where(exhausted, Status.LINESEARCH_FAILED, running)))
                return status.astype(jnp.int32), qu, sched, jnp.array(False)
            s = self.sc.schedule
            met = (qu < sched.alpha) & (level_it >= self.sc.min_level_iter)
            capped = level_it >= self.sc.max_level_iter
            sub_done = met | rel_small | exhausted | capped
            final = sm.schedule_at_target(s, sched)
            end = jnp.where(met | rel_small, Status.CONVERGED,
                            jnp.where(exhausted, Status.LINESEARCH_FAILED, Status.MAX_ITER))
            status = jnp.where(~finite, Status.NONFINITE, jnp.where(sub_done & final, end, running))
            advance = finite & sub_done & ~final
            new = sm.schedule_advance(s, sched)
            sched = jax.tree_util.tree_map(lambda a, b: jnp.where(advance, a, b), new, sched)
            return status.astype(jnp.int32), qu, sched, advance

        # ---- initial rollout; linearization happens in the first (step-free) pass of the body
        X0, U0, J0 = self.rollout(data, X_dummy, U0, zeros_k, zeros_K, 0.0, self.keys(key, 0), sigma(sched0),
                                  feedback=False)
        derivs_shape = jax.eval_shape(lambda: self.derivatives(data, X0, U0, self.keys(key, 0), sigma(sched0)))
        derivs0 = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), derivs_shape)
        nan = jnp.full((n_hist,), jnp.nan, dtype)
        st0 = _State(jnp.zeros((), jnp.int32), X0, U0, J0, derivs0, self.empty_backward(nx, nu, dtype),
                     jnp.asarray(c.mu_init, dtype), jnp.asarray(1.0, dtype), sched0, jnp.array(True),
                     jnp.zeros((), jnp.int32), jnp.array(True), running, (nan,) * 6)

        def cond(st):
            return st.fresh | ((st.status == Status.NOT_STARTED) & (st.it < c.max_iter))

        def body(st: _State) -> _State:
            first = st.fresh
            it = st.it + jnp.where(first, 0, 1).astype(st.it.dtype)
            bw = st.bw
            # ---- line search with the samples the current linearization used (key index st.it)
            keys = self.keys(key, st.it)
            sig = sigma(st.sched)
            roll = jax.vmap(lambda a: self.rollout(data, st.X, st.U, bw.k, bw.K, a, keys, sig))
            Xc, Uc, Jc = roll(steps)
            expected = -(steps * bw.dV1 + steps ** 2 * bw.dV2)
            dec = st.J - Jc
            okc = jnp.isfinite(Jc) & (dec > 0) & (dec >= c.armijo * expected) & ~st.stale
            accepted = jnp.any(okc)
            j = jnp.argmin(jnp.where(okc, Jc, jnp.inf))
            X = jnp.where(accepted, Xc[j], st.X)
            U = jnp.where(accepted, Uc[j], st.U)
            J = jnp.where(accepted, Jc[j], st.J)
            step = jnp.where(accepted, steps[j], 0.0)
            rel_small = accepted & (dec[j] < c.tol_rel * jnp.maximum(jnp.abs(st.J), jnp.finfo(dtype).tiny))
            mu_dn, dmu_dn = self.mu_down(st.mu, st.dmu)
            mu_u, dmu_u = self.mu_up(st.mu, st.dmu)
            mu = jnp.where(st.stale, st.mu, jnp.where(accepted, mu_dn, mu_u))
            dmu = jnp.where(st.stale, st.dmu, jnp.where(accepted, dmu_dn, dmu_u))
            # ---- re-linearize at the (possibly new) iterate; RDDP: fresh samples (key index it),
            # nominal re-rolled with the current feedback so it is a trajectory of the new f_ε.
            keys = self.keys(key, it)
            sig = sigma(st.sched)
            if smooth:
                # Re-roll under the new samples both with the current feedback and open loop; keep
                # the cheaper. (Feedback alone can blow up: near a maximum of the cost, e.g. the
                # pendulum hanging down, the regularized K amplifies any deviation.)
                Xr, Ur, Jr = jax.vmap(lambda KK: self.rollout(data, X, U, zeros_k, KK, 0.0, keys, sig))(
                    jnp.stack([bw.K, zeros_K]))
                i = jnp.argmin(jnp.where(jnp.isfinite(Jr), Jr, jnp.inf))
                # Both re-rolls non-finite (f_ε NaN under the new samples, e.g. MJX through a
                # contact): keep the accepted iterate. Its rolled-out U would be NaN, since
                # U + K (x - X) is NaN once x is, even for K = 0. derivs are then taken at it.
                keep = jnp.isfinite(Jr[i])
                X, U, J = (jnp.where(keep, a, b) for a, b in ((Xr[i], X), (Ur[i], U), (Jr[i], J)))
                derivs = self.derivatives(data, X, U, keys, sig)
            else:
                derivs = lax.cond(accepted | first, lambda: self.derivatives(data, X, U, keys, sig),
                                  lambda: st.derivs)
            bw_new, mu, dmu = self.backward_reg(derivs, data, U, bw.k, mu, dmu)
            level_it = jnp.where(first | st.stale, 0, st.level_it + 1)  # step attempts at this level
            status, qu, sched, adv = check(level_it, J, bw_new, U, derivs, mu, st.sched, rel_small)
            level_it = jnp.where(adv, 0, level_it)
            if smooth:
                mu = jnp.where(adv, jnp.asarray(c.mu_init, dtype), mu)
                dmu = jnp.where(adv, jnp.asarray(1.0, dtype), dmu)
            tc = true_rollout(U)[1] if smooth else J
            h = st.hist
            hist = (h[0].at[it].set(J), h[1].at[it].set(tc), h[2].at[it].set(qu), h[3].at[it].set(st.sched.eps),
                    h[4].at[it].set(mu), h[5].at[it].set(step))
            return _State(it, X, U, J, derivs, bw_new, mu, dmu, sched, adv, level_it, jnp.array(False), status, hist)

        st = lax.while_loop(cond, body, st0)
        status = jnp.where(st.status == Status.NOT_STARTED, Status.MAX_ITER, st.status).astype(jnp.int32)
        qu = self.qu_norm(st.bw, data, st.U)
        X_out = st.X
        if smooth:
            Xt, tc = true_rollout(st.U)
            X_out = jnp.where(jnp.all(jnp.isfinite(st.X)), st.X, Xt)  # f_ε went NaN: give f's rollout of U
        else:
            tc = st.J
        h = st.hist
        return DDPResult(X_out, st.U, st.bw.K, st.bw.k, st.J, tc, qu, st.bw.Vx, st.bw.Vxx,
                         h[0], h[1], h[2], h[3], h[4], h[5], st.it, status)


def _solve_impl(problem: Problem, config: DDPConfig, box: bool, data: ProblemData, U0: Array, key: Array):
    return _Solver(problem, config, box).solve(data, U0, key)


_solve_jit = jax.jit(_solve_impl, static_argnums=(0, 1, 2))


# ----------------------------------------------------------------------------- host-side checks

_VERIFIED: set = set()


def _signature(tree) -> tuple:
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return (treedef,) + tuple((np.shape(l), str(jnp.result_type(l))) for l in leaves)


def _is_tracer(a) -> bool:
    return isinstance(a, jax.core.Tracer)


def _prepare(problem: Problem, data: ProblemData, U0, config: DDPConfig, key, batched: bool, batch_params: bool = False):
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a ddc.ddp.Problem, got {type(problem).__name__}")
    if not isinstance(config, DDPConfig):
        raise TypeError(f"config must be a ddc.ddp.DDPConfig, got {type(config).__name__}")
    if not isinstance(data, ProblemData):
        raise TypeError(f"data must be a ddc.ddp.ProblemData, got {type(data).__name__}")
    T = problem.horizon
    lead = 1 if batched else 0
    x0 = jnp.asarray(data.x0)
    if not jnp.issubdtype(x0.dtype, jnp.floating):
        x0 = x0.astype(jnp.result_type(float))
    check_ndim("data.x0", x0, 1 + lead, "[B, nx] for solve_many" if batched else "a single state [nx]; use solve_many for batches")
    U0 = jnp.asarray(U0, x0.dtype)
    if U0.ndim not in (2, 2 + lead):
        raise ValueError(f"U0 must have shape [T, nu]{' or [B, T, nu]' if batched else ''} with T = "
                         f"horizon = {T}, got shape {U0.shape}")
    if U0.shape[-2] != T:
        raise ValueError(f"U0 must have T = problem.horizon = {T} rows, got shape {U0.shape}")
    if batched and U0.ndim == 3 and U0.shape[0] != x0.shape[0]:
        raise ValueError(f"U0 batch {U0.shape[0]} does not match data.x0 batch {x0.shape[0]}")
    if not _is_tracer(x0):
        check_finite("data.x0", x0)
    if not _is_tracer(U0):
        check_finite("U0", U0)
    nu = U0.shape[-1]
    if (data.u_lower is None) != (data.u_upper is None):
        raise ValueError("data.u_lower and data.u_upper must be given together (use ±inf for an open side)")
    lo = hi = None
    if data.u_lower is not None:
        def bound(name, b):
            b = jnp.asarray(b, x0.dtype)
            try:
                if batched and b.ndim == 3:
                    return jnp.broadcast_to(b, (x0.shape[0], T, nu))
                return jnp.broadcast_to(b, (T, nu))
            except ValueError:
                raise ValueError(f"data.{name} must be a scalar, [nu], or [T, nu] = ({T}, {nu})"
                                 f"{' or [B, T, nu]' if batched else ''}, got shape {b.shape}") from None
        lo, hi = bound("u_lower", data.u_lower), bound("u_upper", data.u_upper)
        if not (_is_tracer(lo) or _is_tracer(hi)) and (np.any(np.isnan(np.asarray(lo))) or np.any(np.isnan(np.asarray(hi)))):
            raise ValueError("control bounds must not be NaN")
        if not (_is_tracer(lo) or _is_tracer(hi)) and np.any(np.asarray(lo) > np.asarray(hi)):
            raise ValueError("data.u_lower must be <= data.u_upper everywhere")
    data = ProblemData(x0, data.params, lo, hi)
    if key is None:
        key = jax.random.PRNGKey(0)
    sig = (problem, batched, batch_params, _signature((data, U0)))
    if sig not in _VERIFIED:
        xs = jax.ShapeDtypeStruct(x0.shape[lead:], x0.dtype)
        us = jax.ShapeDtypeStruct((nu,), x0.dtype)
        try:
            p1 = jax.tree_util.tree_map(lambda l: jax.ShapeDtypeStruct(np.shape(l)[lead:], jnp.result_type(l)),
                                        data.params) if (batched and batch_params) else data.params
        except Exception:
            p1 = data.params
        out = jax.eval_shape(problem.dynamics, xs, us, p1)
        if getattr(out, "shape", None) != xs.shape:
            raise ValueError(f"problem.dynamics(x, u, params) must return the state shape {xs.shape}, got "
                             f"{getattr(out, 'shape', out)}")
        c = jax.eval_shape(problem.cost, xs, us, jax.ShapeDtypeStruct((), jnp.int32), p1)
        if getattr(c, "shape", None) != ():
            raise ValueError(f"problem.cost(x, u, t, params) must return a scalar, got shape {getattr(c, 'shape', c)}")
        ct = jax.eval_shape(problem.terminal, xs, p1)
        if getattr(ct, "shape", None) != ():
            raise ValueError(f"problem.terminal(x, params) must return a scalar, got shape {getattr(ct, 'shape', ct)}")
        if config.smoothing is not None and config.smoothing.noise_scale is not None and len(config.smoothing.noise_scale) != nu:
            raise ValueError(f"SmoothingConfig.noise_scale must have nu = {nu} entries, got {len(config.smoothing.noise_scale)}")
        _VERIFIED.add(sig)
    return data, U0, key


# ----------------------------------------------------------------------------- public API


def solve(problem: Problem, data: ProblemData, U0: Array, config: DDPConfig = DDPConfig(), key: Array | None = None) -> DDPResult:
    """Solve one problem from the initial controls ``U0 [T, nu]`` (one jitted call).

    iLQR / DDP by ``config.method``; BoxDDP when ``data`` carries bounds; RDDP when
    ``config.smoothing`` is set (``key`` seeds the noise; default ``PRNGKey(0)``).
    Compiles once per (problem, config, shapes); new ``x0``/``params``/bounds/``U0`` arrays of
    the same shapes reuse the compiled solve.
    """
    data, U0, key = _prepare(problem, data, U0, config, key, batched=False)
    if U0.ndim != 2:
        raise ValueError(f"U0 must have shape [T, nu], got {U0.shape}")
    return _solve_jit(problem, config, _bounds(data), data, U0, key)


def _solve_many_impl(problem, config, box, batch_params, batch_u0, batch_bounds, data, U0, keys):
    axes = ProblemData(0, 0 if batch_params else None, 0 if batch_bounds else None, 0 if batch_bounds else None)
    fn = jax.vmap(lambda d, u, k: _solve_impl(problem, config, box, d, u, k), in_axes=(axes, 0 if batch_u0 else None, 0))
    return fn(data, U0, keys)


_solve_many_jit = jax.jit(_solve_many_impl, static_argnums=(0, 1, 2, 3, 4, 5))


def solve_many(problem: Problem, data: ProblemData, U0: Array, config: DDPConfig = DDPConfig(),
               key: Array | None = None, *, batch_params: bool = True) -> DDPResult:
    """``vmap`` of :func:`solve` over problems: every field of the result gets a leading ``B``.

    ``data.x0 [B, nx]``; ``data.params`` batched on axis 0 of every leaf if ``batch_params``
    (else shared); bounds ``[B, T, nu]`` are batched, lower-rank bounds shared; ``U0`` ``[B, T, nu]``
    batched or ``[T, nu]`` shared. ``key`` is split into B keys (RDDP).
    """
    if isinstance(data, ProblemData) and batch_params and np.ndim(data.x0) == 2:
        B = np.shape(data.x0)[0]
        for leaf in jax.tree_util.tree_leaves(data.params):
            if np.ndim(leaf) < 1 or np.shape(leaf)[0] != B:
                raise ValueError(f"with batch_params=True every data.params leaf needs a leading batch axis of "
                                 f"size {B}, got shape {np.shape(leaf)}; pass batch_params=False to share params")
    data, U0, key = _prepare(problem, data, U0, config, key, batched=True, batch_params=batch_params)
    B = data.x0.shape[0]
    batch_bounds = data.u_lower is not None and data.u_lower.ndim == 3
    keys = jax.random.split(key, B)
    return _solve_many_jit(problem, config, _bounds(data), bool(batch_params), U0.ndim == 3, batch_bounds,
                           data, U0, keys)


def value_expansion(result: DDPResult, t: int, x: Array, X: Array | None = None) -> Array:
    r"""Second-order value expansion :math:`V_t(x) \approx V_x^\top\delta x + \tfrac12\delta x^\top V_{xx}\delta x`
    (relative to the nominal, without the constant), :math:`\delta x = x - X_t`."""
    X = result.X if X is None else X
    dx = x - X[t]
    return result.V_x[t] @ dx + 0.5 * dx @ result.V_xx[t] @ dx
