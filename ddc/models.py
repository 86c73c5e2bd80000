r"""Learned dynamics :math:`x_{t+1} = f_\theta(x_t, u_t)`: datasets, models, losses, training,
adaptation and horizon evaluation.

Models (frozen dataclasses, hashable, usable as static ``jit`` arguments) share one interface:

* ``params = model.init(key, stats=None)`` — ``{"net": <network params>, "norm": <stats>}``; only
  ``params["net"]`` is trained, the normalization stats travel with the params (and checkpoints).
* ``h0 = model.initial_state()`` — hidden state (``[0]`` for the MLP, ``[H]`` for the GRU).
* ``h, x_next = model.step(params, h, x, u)``.
* ``f = model.as_dynamics(params)`` — the solver contract ``f(x, u, p=None) -> x_next`` (``p``
  overrides the bound params, so solvers can differentiate w.r.t. the weights). For the GRU the
  state is augmented, ``z = [x, h]`` (see :meth:`GRUDynamics.as_dynamics`).

Both models are residual in normalized units:
:math:`x_{t+1} = x_t + \mu_{\Delta} + \sigma_{\Delta} \odot g_\theta(\bar x_t, \bar u_t)` with
:math:`\bar x = (x - \mu_x)/\sigma_x`, :math:`\bar u = (u - \mu_u)/\sigma_u` and
:math:`\Delta = x_{t+1} - x_t`, so the network output is the normalized increment.

Training (:func:`train`) minimizes the multi-step loss over windows of ``warmup + horizon``
transitions (``horizon=1``, ``warmup=0`` is the one-step loss): the first ``warmup`` steps are
teacher-forced (true states fed in, only the hidden state evolves), the next ``horizon`` are an
open-loop rollout from the true state:

.. math::
    \mathcal L(\theta) = \frac{1}{B H n_x}\sum_{b,k,d}
        \Big(\frac{\hat x^{(b)}_{W+k,d} - x^{(b)}_{W+k,d}}{\sigma_{\Delta,d}}\Big)^2
        + \lambda_2 \|\theta\|^2 .
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ddc import nn, optim
from ddc._checks import check_choice, check_finite, check_positive_int
from ddc._types import Array, PyTree, Status
from ddc.rollout import rollout, rollout_recurrent

__all__ = [
    "TransitionDataset", "compute_stats", "identity_stats",
    "MLPDynamics", "GRUDynamics",
    "model_rollout", "warmup_state", "predict_windows",
    "one_step_loss", "multi_step_loss", "l2_penalty",
    "TrainConfig", "TrainResult", "train", "horizon_error",
]

_STD_FLOOR = 1e-6  # std below this (constant signals, e.g. a time coordinate's increment) is floored


# =========================================================================== data

def _as_float(name, a):
    try:
        a = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be a numeric array: {e}") from None
    return a


def _split_trajs(name, A):
    """Array ``[N, T, d]`` or a list of ``[T_i, d]`` (or one ``[T, d]``) -> list of 2-D float arrays."""
    if isinstance(A, (list, tuple)):
        out = [_as_float(f"{name}[{i}]", a) for i, a in enumerate(A)]
        for i, a in enumerate(out):
            if a.ndim != 2:
                raise ValueError(f"{name}[{i}] must have 2 dimensions [T, dim], got shape {a.shape}")
        return out
    a = _as_float(name, A)
    if a.ndim == 2:
        return [a]
    if a.ndim != 3:
        raise ValueError(f"{name} must have shape [N, T, dim], a list of [T_i, dim] arrays, or one [T, dim] "
                         f"trajectory; got shape {a.shape}")
    return list(a)


class TransitionDataset:
    r"""Trajectories :math:`(X^{(i)} [T_i+1, n_x], U^{(i)} [T_i, n_u])`, validated on construction.

    Args:
      X: ``[N, T+1, nx]``, a list of ``[T_i+1, nx]`` arrays (ragged), or one ``[T+1, nx]``.
      U: ``[N, T, nu]``, a list of ``[T_i, nu]``, or one ``[T, nu]``.

    Raises ``ValueError`` naming ``X``/``U`` (and the trajectory index) on mismatched counts,
    lengths or widths, and on NaN/Inf values.
    """

    def __init__(self, X, U):
        xs = _split_trajs("X", X)
        us = _split_trajs("U", U)
        if len(xs) != len(us):
            raise ValueError(f"X has {len(xs)} trajectories but U has {len(us)}; they must match")
        if not xs:
            raise ValueError("X must hold at least one trajectory")
        nx, nu = xs[0].shape[1], us[0].shape[1]
        for i, (x, u) in enumerate(zip(xs, us)):
            if x.shape[1] != nx:
                raise ValueError(f"X[{i}] has state width {x.shape[1]}, expected nx={nx} (from X[0])")
            if u.shape[1] != nu:
                raise ValueError(f"U[{i}] has control width {u.shape[1]}, expected nu={nu} (from U[0])")
            if x.shape[0] != u.shape[0] + 1:
                raise ValueError(f"X[{i}] has {x.shape[0]} states but U[{i}] has {u.shape[0]} controls; "
                                 "expected len(X[i]) == len(U[i]) + 1")
            if u.shape[0] < 1:
                raise ValueError(f"U[{i}] must hold at least one control (T_i >= 1)")
            check_finite(f"X[{i}]", x)
            check_finite(f"U[{i}]", u)
        if nx < 1:
            raise ValueError("X must have state width nx >= 1")
        self.X = xs
        self.U = us
        self.nx, self.nu = int(nx), int(nu)

    # ------------------------------------------------------------------ info
    @property
    def n_trajectories(self) -> int:
        return len(self.X)

    @property
    def n_transitions(self) -> int:
        return int(sum(u.shape[0] for u in self.U))

    def __len__(self) -> int:
        return self.n_transitions

    def __repr__(self) -> str:
        return (f"TransitionDataset(n_trajectories={self.n_trajectories}, n_transitions={self.n_transitions}, "
                f"nx={self.nx}, nu={self.nu})")

    # ------------------------------------------------------------------ views
    def transitions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All one-step pairs: ``x [M, nx], u [M, nu], x_next [M, nx]``."""
        x = np.concatenate([a[:-1] for a in self.X])
        xn = np.concatenate([a[1:] for a in self.X])
        u = np.concatenate(self.U)
        return x, u, xn

    def windows(self, length: int, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Every sub-trajectory of ``length`` transitions starting every ``stride`` steps:
        ``Xw [M, length+1, nx]``, ``Uw [M, length, nu]`` (trajectories shorter than ``length`` are
        skipped; ``ValueError`` if none is long enough)."""
        check_positive_int("length", length)
        check_positive_int("stride", stride)
        xw, uw = [], []
        for x, u in zip(self.X, self.U):
            T = u.shape[0]
            if T < length:
                continue
            starts = np.arange(0, T - length + 1, stride)
            idx = starts[:, None] + np.arange(length + 1)[None]
            xw.append(x[idx])
            uw.append(u[idx[:, :-1]])
        if not xw:
            longest = max(u.shape[0] for u in self.U)
            raise ValueError(f"length={length} exceeds every trajectory (longest has {longest} transitions)")
        return np.concatenate(xw), np.concatenate(uw)

    def split(self, val_fraction: float, seed: int = 0) -> tuple["TransitionDataset", "TransitionDataset | None"]:
        """Hold out data for validation without leakage between overlapping windows.

        With at least 2 trajectories, a random ``val_fraction`` of whole trajectories (at least one,
        at most N-1) is held out. With a single trajectory, its last ``val_fraction`` of time steps is.
        ``val_fraction == 0`` returns ``(self, None)``.
        """
        if not (isinstance(val_fraction, (int, float)) and 0.0 <= val_fraction < 1.0):
            raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction!r}")
        if val_fraction == 0:
            return self, None
        N = self.n_trajectories
        if N >= 2:
            n_val = min(max(1, int(round(val_fraction * N))), N - 1)
            perm = np.random.default_rng(seed).permutation(N)
            vi, ti = np.sort(perm[:n_val]), np.sort(perm[n_val:])
            return (TransitionDataset([self.X[i] for i in ti], [self.U[i] for i in ti]),
                    TransitionDataset([self.X[i] for i in vi], [self.U[i] for i in vi]))
        x, u = self.X[0], self.U[0]
        T = u.shape[0]
        n_val = int(round(val_fraction * T))
        if n_val < 1 or n_val >= T:
            raise ValueError(f"val_fraction={val_fraction} leaves no train or no validation steps of the single "
                             f"trajectory with {T} transitions")
        c = T - n_val
        return TransitionDataset(x[:c + 1], u[:c]), TransitionDataset(x[c:], u[c:])

    def stats(self) -> dict:
        """Normalization statistics, see :func:`compute_stats`."""
        return compute_stats(self)


def _floor_std(s):
    return np.maximum(s, _STD_FLOOR)


def compute_stats(dataset: TransitionDataset) -> dict:
    r"""Per-dimension means and stds of states, controls and increments
    :math:`\Delta = x_{t+1}-x_t` over all transitions: ``{"x_mean", "x_std", "u_mean", "u_std",
    "dx_mean", "dx_std"}``; stds are floored at 1e-6 (constant signals)."""
    if not isinstance(dataset, TransitionDataset):
        raise ValueError(f"dataset must be a TransitionDataset, got {type(dataset).__name__}")
    x, u, xn = dataset.transitions()
    dx = xn - x
    f = lambda a: jnp.asarray(a)
    return {"x_mean": f(x.mean(0)), "x_std": f(_floor_std(x.std(0))),
            "u_mean": f(u.mean(0)), "u_std": f(_floor_std(u.std(0))),
            "dx_mean": f(dx.mean(0)), "dx_std": f(_floor_std(dx.std(0)))}


def identity_stats(nx: int, nu: int) -> dict:
    """Zero means, unit stds (no normalization)."""
    z, o = (lambda n: jnp.zeros((n,))), (lambda n: jnp.ones((n,)))
    return {"x_mean": z(nx), "x_std": o(nx), "u_mean": z(nu), "u_std": o(nu), "dx_mean": z(nx), "dx_std": o(nx)}


def _check_stats(stats, nx, nu):
    want = {"x_mean": nx, "x_std": nx, "u_mean": nu, "u_std": nu, "dx_mean": nx, "dx_std": nx}
    if not isinstance(stats, dict) or set(stats) != set(want):
        raise ValueError(f"stats must be a dict with keys {sorted(want)}, got {stats if not isinstance(stats, dict) else sorted(stats)}")
    for k, n in want.items():
        if np.shape(stats[k]) != (n,):
            raise ValueError(f"stats[{k!r}] must have shape ({n},), got {np.shape(stats[k])}")
    return {k: jnp.asarray(stats[k]) for k in want}


# =========================================================================== models

def _normalize_inputs(norm, x, u):
    return jnp.concatenate([(x - norm["x_mean"]) / norm["x_std"], (u - norm["u_mean"]) / norm["u_std"]], axis=-1)


def _denormalize_delta(norm, x, out):
    return x + norm["dx_mean"] + norm["dx_std"] * out


def _check_xu(model, x, u):
    if jnp.shape(x)[-1:] != (model.nx,):
        raise ValueError(f"x must have shape [{model.nx}] (nx), got {tuple(jnp.shape(x))}")
    if jnp.shape(u)[-1:] != (model.nu,):
        raise ValueError(f"u must have shape [{model.nu}] (nu), got {tuple(jnp.shape(u))}")


@dataclass(frozen=True)
class MLPDynamics:
    r"""Feed-forward residual model :math:`x^+ = x + \mu_\Delta + \sigma_\Delta\odot
    \mathrm{MLP}_\theta([\bar x, \bar u])` (no hidden state; ``h`` is an empty ``[0]`` array).

    Args:
      nx, nu: state and control sizes.
      hidden: hidden layer widths.
      activation: one of ``ddc.nn.ACTIVATIONS``.
      out_scale: initial scale of the last layer (small: start near "no change beyond the mean").
    """

    nx: int
    nu: int
    hidden: tuple = (64, 64)
    activation: str = "silu"
    out_scale: float = 0.1

    recurrent = False

    def __post_init__(self):
        check_positive_int("nx", self.nx)
        check_positive_int("nu", self.nu)
        object.__setattr__(self, "hidden", tuple(self.hidden))
        self.net  # validates hidden sizes and activation

    @property
    def net(self) -> nn.MLP:
        return nn.MLP((self.nx + self.nu, *self.hidden, self.nx), activation=self.activation,
                      out_scale=self.out_scale)

    def init(self, key: Array, stats: dict | None = None) -> PyTree:
        norm = identity_stats(self.nx, self.nu) if stats is None else _check_stats(stats, self.nx, self.nu)
        return {"net": self.net.init(key), "norm": norm}

    def initial_state(self) -> Array:
        return jnp.zeros((0,))

    def delta(self, params: PyTree, x: Array, u: Array) -> Array:
        r""":math:`x^+ - x` ``[nx]``."""
        norm = params["norm"]
        out = self.net.apply(params["net"], _normalize_inputs(norm, x, u))
        return norm["dx_mean"] + norm["dx_std"] * out

    def step(self, params: PyTree, h: Array, x: Array, u: Array) -> tuple[Array, Array]:
        _check_xu(self, x, u)
        return h, x + self.delta(params, x, u)

    def as_dynamics(self, params: PyTree | None = None):
        """``f(x [nx], u [nu], p=None) -> x⁺ [nx]``; ``p`` (if given) overrides the bound ``params``."""
        bound = params

        def f(x, u, p=None):
            p = bound if p is None else p
            if p is None:
                raise ValueError("params must be given to as_dynamics(params) or to f(x, u, params)")
            return self.step(p, jnp.zeros((0,)), x, u)[1]

        return f


@dataclass(frozen=True)
class GRUDynamics:
    r"""Recurrent residual model: :math:`(h^+, y) = \mathrm{GRU}_\theta(h, [\bar x, \bar u])`,
    :math:`x^+ = x + \mu_\Delta + \sigma_\Delta \odot y`. The hidden state lets it represent
    unobserved state (delays, actuator dynamics, latent parameters) that ``x`` does not contain.

    Args:
      nx, nu: state and control sizes.
      hidden_size: GRU width ``H``.
      out_scale: initial scale of the readout.
    """

    nx: int
    nu: int
    hidden_size: int = 64
    out_scale: float = 0.1

    recurrent = True

    def __post_init__(self):
        check_positive_int("nx", self.nx)
        check_positive_int("nu", self.nu)
        check_positive_int("hidden_size", self.hidden_size)

    @property
    def net(self) -> nn.GRU:
        return nn.GRU(self.nx + self.nu, self.hidden_size, self.nx, out_scale=self.out_scale)

    def init(self, key: Array, stats: dict | None = None) -> PyTree:
        norm = identity_stats(self.nx, self.nu) if stats is None else _check_stats(stats, self.nx, self.nu)
        return {"net": self.net.init(key), "norm": norm}

    def initial_state(self) -> Array:
        return self.net.initial_state()

    def step(self, params: PyTree, h: Array, x: Array, u: Array) -> tuple[Array, Array]:
        _check_xu(self, x, u)
        norm = params["norm"]
        h, y = self.net.apply(params["net"], h, _normalize_inputs(norm, x, u))
        return h, _denormalize_delta(norm, x, y)

    def as_dynamics(self, params: PyTree | None = None):
        r"""Augmented-state dynamics ``f(z [nx+H], u, p=None) -> z⁺`` with :math:`z = [x, h]`;
        start from ``z0 = concatenate([x0, model.initial_state()])`` and read ``z[..., :nx]``."""
        bound, nx = params, self.nx

        def f(z, u, p=None):
            p = bound if p is None else p
            if p is None:
                raise ValueError("params must be given to as_dynamics(params) or to f(z, u, params)")
            h, xn = self.step(p, z[nx:], z[:nx], u)
            return jnp.concatenate([xn, h])

        return f


_MODEL_TYPES = (MLPDynamics, GRUDynamics)


def _check_model(model):
    if not all(hasattr(model, a) for a in ("init", "step", "initial_state", "nx", "nu")):
        raise ValueError(f"model must provide init/step/initial_state/nx/nu (e.g. MLPDynamics, GRUDynamics), "
                         f"got {type(model).__name__}")


# =========================================================================== rollouts and losses

def _cell(model):
    return lambda h, x, u, p: model.step(p, h, x, u)


def model_rollout(model, params: PyTree, x0: Array, U: Array, h0: Array | None = None) -> Array:
    """Open-loop prediction ``X̂ [T+1, nx]`` from ``x0 [nx]`` under ``U [T, nu]`` (via
    :func:`ddc.rollout.rollout` / :func:`ddc.rollout.rollout_recurrent`)."""
    if not getattr(model, "recurrent", True) and h0 is None:
        return rollout(model.as_dynamics(), x0, U, params)
    h0 = model.initial_state() if h0 is None else h0
    return rollout_recurrent(_cell(model), h0, x0, U, params)[0]


def warmup_state(model, params: PyTree, X: Array, U: Array, h0: Array | None = None) -> Array:
    r"""Teacher-forced hidden state after ``W`` steps: :math:`h_{t+1} = \mathrm{step}(h_t, x_t, u_t)`
    with the *true* ``X [W+1 or more, nx]``, ``U [W, nu]``. For the MLP this is the empty state."""
    h0 = model.initial_state() if h0 is None else h0
    if U.shape[0] == 0:
        return h0

    def body(h, xu):
        h, _ = model.step(params, h, xu[0], xu[1])
        return h, None

    h, _ = lax.scan(body, h0, (X[:U.shape[0]], U))
    return h


def _predict_one(model, params, Xw, Uw, warmup):
    h = warmup_state(model, params, Xw, Uw[:warmup])
    if not getattr(model, "recurrent", True):
        return rollout(model.as_dynamics(), Xw[warmup], Uw[warmup:], params)
    return rollout_recurrent(_cell(model), h, Xw[warmup], Uw[warmup:], params)[0]


def predict_windows(model, params: PyTree, Xw: Array, Uw: Array, warmup: int = 0) -> Array:
    """Batched window prediction: ``Xw [B, W+H+1, nx]``, ``Uw [B, W+H, nu]`` -> ``X̂ [B, H+1, nx]``
    (teacher-forced for ``W = warmup`` steps, then open loop from ``Xw[:, W]``)."""
    return jax.vmap(lambda x, u: _predict_one(model, params, x, u, warmup))(Xw, Uw)


def multi_step_loss(model, params: PyTree, Xw: Array, Uw: Array, warmup: int = 0) -> Array:
    r"""Mean squared open-loop error in increment-std units over ``H = L - warmup`` steps of each
    window (module docstring), ``Xw [B, L+1, nx]``, ``Uw [B, L, nu]``; no regularization."""
    pred = predict_windows(model, params, Xw, Uw, warmup)
    err = (pred[:, 1:] - Xw[:, warmup + 1:]) / params["norm"]["dx_std"]
    return jnp.mean(err * err)


def one_step_loss(model, params: PyTree, x: Array, u: Array, x_next: Array) -> Array:
    r""":math:`\frac{1}{B n_x}\sum ((\hat x^+ - x^+)/\sigma_\Delta)^2` for transitions
    ``x [B, nx], u [B, nu], x_next [B, nx]`` (recurrent models start from ``initial_state()``)."""
    return multi_step_loss(model, params, jnp.stack([x, x_next], axis=1), u[:, None, :], 0)


def l2_penalty(tree: PyTree) -> Array:
    r""":math:`\sum_\ell \|\theta_\ell\|^2` over every leaf."""
    return sum(jnp.sum(jnp.square(l)) for l in jax.tree_util.tree_leaves(tree))


# =========================================================================== training

@dataclass(frozen=True)
class TrainConfig:
    """Training options (frozen, hashable: it is a static argument of the jitted chunk).

    Attributes:
      steps: optimizer steps (rounded up to a multiple of ``chunk_size``).
      batch_size: windows per step (sampled uniformly with replacement).
      learning_rate: peak learning rate.
      schedule: ``"constant"``, ``"cosine"`` (to 0.05·lr) or ``"warmup_cosine"`` (5% warm-up).
      optimizer: ``"adam"`` or ``"adamw"`` (decoupled ``weight_decay``).
      weight_decay: AdamW decay λ (ignored for Adam).
      l2: coefficient of the L2 penalty ``l2 * Σθ²`` added to the loss.
      grad_clip: global-norm clip (``0`` disables).
      horizon: open-loop steps ``H`` per training window (1 = one-step loss).
      warmup: teacher-forced steps ``W`` before the open-loop part (GRU hidden-state warm-up).
      stride: window start spacing.
      val_fraction: share held out for validation (:meth:`TransitionDataset.split`); 0 monitors the
        training windows instead.
      split_seed: seed of the train/validation split.
      chunk_size: steps per jitted ``lax.scan`` chunk ``K``; validation, early stopping, progress
        and checkpoints happen between chunks.
      patience: stop after this many chunks without validation improvement (0: never stop early).
      min_delta: improvement smaller than this does not count.
      max_eval_windows: validation uses at most this many windows (a fixed random subset).
      refit_stats: when ``init_params`` is given, recompute normalization stats on the new data
        (default False: fine-tuning keeps the stats the network was trained with).
      progress: show a tqdm bar.
    """

    steps: int = 2000
    batch_size: int = 128
    learning_rate: float = 1e-3
    schedule: str = "cosine"
    optimizer: str = "adam"
    weight_decay: float = 0.0
    l2: float = 0.0
    grad_clip: float = 1.0
    horizon: int = 1
    warmup: int = 0
    stride: int = 1
    val_fraction: float = 0.2
    split_seed: int = 0
    chunk_size: int = 100
    patience: int = 0
    min_delta: float = 0.0
    max_eval_windows: int = 2048
    refit_stats: bool = False
    progress: bool = True

    def __post_init__(self):
        for n in ("steps", "batch_size", "horizon", "stride", "chunk_size", "max_eval_windows"):
            check_positive_int(n, getattr(self, n))
        for n in ("warmup", "patience", "split_seed"):
            v = getattr(self, n)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"{n} must be a non-negative integer, got {v!r}")
        check_choice("schedule", self.schedule, ("constant", "cosine", "warmup_cosine"))
        check_choice("optimizer", self.optimizer, ("adam", "adamw"))
        for n in ("learning_rate",):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{n} must be a positive finite number, got {v!r}")
        for n in ("weight_decay", "l2", "grad_clip", "min_delta"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{n} must be a non-negative finite number, got {v!r}")
        if not (isinstance(self.val_fraction, (int, float)) and 0 <= self.val_fraction < 1):
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction!r}")

    @property
    def n_chunks(self) -> int:
        return -(-self.steps // self.chunk_size)

    @property
    def total_steps(self) -> int:
        return self.n_chunks * self.chunk_size


class TrainResult(NamedTuple):
    params: PyTree  # best params by the monitored (validation) loss
    last_params: PyTree  # params after the last step run
    history: dict  # "step", "train_loss" (chunk mean of batch losses), "val_loss", "lr": np arrays [chunks]
    best_val: float
    best_step: int
    status: int  # Status.CONVERGED (early stop) | MAX_ITER (budget used) | NONFINITE
    steps_done: int
    finished: bool  # False when stopped by max_chunks (resume from the checkpoint)


def _make_optimizer(cfg: TrainConfig) -> optim.Optimizer:
    T = cfg.total_steps
    if cfg.schedule == "constant":
        lr = optim.constant(cfg.learning_rate)
    elif cfg.schedule == "cosine":
        lr = optim.cosine_decay(cfg.learning_rate, T, alpha=0.05)
    else:
        w = max(1, T // 20)
        lr = optim.warmup_cosine(cfg.learning_rate, w, max(T, w + 1), end_value=0.05 * cfg.learning_rate)
    base = optim.adam(lr) if cfg.optimizer == "adam" else optim.adamw(lr, cfg.weight_decay)
    opt = optim.chain(optim.clip_by_global_norm(cfg.grad_clip), base) if cfg.grad_clip > 0 else base
    return opt, lr


# Incremented each time the training chunk is traced (a Python side effect runs only at trace time);
# tests use it to check that later chunks reuse the compiled function.
TRACE_COUNT = {"train_chunk": 0, "eval_loss": 0}


@partial(jax.jit, static_argnames=("model", "cfg"))
def _train_chunk(model, cfg, l2, net, norm, opt_state, key, Xw, Uw):
    TRACE_COUNT["train_chunk"] += 1
    opt, _ = _make_optimizer(cfg)
    M = Xw.shape[0]

    def loss_fn(net, xb, ub):
        data = multi_step_loss(model, {"net": net, "norm": norm}, xb, ub, cfg.warmup)
        return data + l2 * l2_penalty(net), data

    def step(carry, _):
        net, st, key = carry
        key, k = jax.random.split(key)
        idx = jax.random.randint(k, (cfg.batch_size,), 0, M)
        (_, data), g = jax.value_and_grad(loss_fn, has_aux=True)(net, Xw[idx], Uw[idx])
        upd, st = opt.update(g, st, net)
        return (optim.apply_updates(net, upd), st, key), data

    (net, opt_state, key), losses = lax.scan(step, (net, opt_state, key), None, length=cfg.chunk_size)
    return net, opt_state, key, losses


@partial(jax.jit, static_argnames=("model", "warmup"))
def _eval_loss(model, warmup, params, Xw, Uw):
    TRACE_COUNT["eval_loss"] += 1
    return multi_step_loss(model, params, Xw, Uw, warmup)


def _raw_key(key):
    key = jnp.asarray(key) if not isinstance(key, jax.Array) else key
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    if key.dtype != jnp.uint32 or key.ndim != 1:
        raise ValueError(f"key must be a jax PRNG key (jax.random.PRNGKey / jax.random.key), got "
                         f"dtype {key.dtype} shape {key.shape}")
    return key


def _ckpt_meta(model, cfg, n_train):
    c = dataclasses.replace(cfg, progress=True)
    return {"format": "ddc.models.train/1", "model": repr(model), "config": repr(c), "n_train_windows": int(n_train)}


def _history_arrays(h):
    return {k: np.asarray(v, dtype=float if k != "step" else np.int64) for k, v in h.items()}


class _TrainSetup(NamedTuple):
    """What :func:`train` and ``ddc.parallel.train_data_parallel`` share before their first step."""
    params: PyTree  # {"net", "norm"}
    key: Array  # batch-sampling key (the init key already split off)
    Xw: np.ndarray  # training windows [M, L+1, nx]
    Uw: np.ndarray  # [M, L, nu]
    Xv: np.ndarray  # validation windows (at most max_eval_windows)
    Uv: np.ndarray


def _train_setup(model, dataset, cfg, key, init_params) -> _TrainSetup:
    """Validate the arguments of a training call; split the dataset, cut the windows, pick the
    validation subset and build the initial params (``init_params`` checked against the model)."""
    _check_model(model)
    if not isinstance(dataset, TransitionDataset):
        raise ValueError(f"dataset must be a TransitionDataset, got {type(dataset).__name__}")
    if not isinstance(cfg, TrainConfig):
        raise ValueError(f"config must be a TrainConfig, got {type(cfg).__name__}")
    if dataset.nx != model.nx or dataset.nu != model.nu:
        raise ValueError(f"dataset has nx={dataset.nx}, nu={dataset.nu} but model has nx={model.nx}, nu={model.nu}")
    key = _raw_key(jax.random.PRNGKey(0) if key is None else key)
    k_init, key = jax.random.split(key)

    train_ds, val_ds = dataset.split(cfg.val_fraction, cfg.split_seed)
    L = cfg.warmup + cfg.horizon
    try:
        Xw, Uw = train_ds.windows(L, cfg.stride)
        Xv, Uv = val_ds.windows(L, cfg.stride) if val_ds is not None else (Xw, Uw)
    except ValueError as e:
        raise ValueError(f"config.warmup + config.horizon = {L} transitions per window: {e}") from None
    if Xv.shape[0] > cfg.max_eval_windows:
        sel = np.sort(np.random.default_rng(cfg.split_seed + 1).choice(Xv.shape[0], cfg.max_eval_windows, replace=False))
        Xv, Uv = Xv[sel], Uv[sel]

    if init_params is None:
        params = model.init(k_init, train_ds.stats())
    else:
        if not (isinstance(init_params, dict) and "net" in init_params and "norm" in init_params):
            raise ValueError("init_params must be model params {'net': ..., 'norm': ...} (e.g. a TrainResult.params)")
        norm = train_ds.stats() if cfg.refit_stats else _check_stats(init_params["norm"], model.nx, model.nu)
        ref = model.init(k_init)["net"]
        if jax.tree_util.tree_structure(ref) != jax.tree_util.tree_structure(init_params["net"]) or any(
                np.shape(a) != np.shape(b) for a, b in zip(jax.tree_util.tree_leaves(ref),
                                                          jax.tree_util.tree_leaves(init_params["net"]))):
            raise ValueError("init_params['net'] does not match the model's parameter structure/shapes")
        params = {"net": jax.tree_util.tree_map(jnp.asarray, init_params["net"]), "norm": norm}
    return _TrainSetup(params, key, Xw, Uw, Xv, Uv)


@dataclass
class _Tracker:
    """Host-side state between training chunks: history, best params, early stopping, status.
    Shared by :func:`train` (which checkpoints these fields) and ``train_data_parallel``."""
    best_net: PyTree
    best_val: float = math.inf
    best_step: int = 0
    bad: int = 0
    status: int = int(Status.MAX_ITER)
    done: bool = False
    hist: dict = dataclasses.field(default_factory=lambda: {"step": [], "train_loss": [], "val_loss": [], "lr": []})

    def record(self, cfg: TrainConfig, step: int, net, train_loss: float, val: float, lr: float) -> None:
        """One finished chunk: append the history; keep the best params; stop on a non-finite
        validation loss, ``patience`` chunks without a ``min_delta`` improvement, or the step budget."""
        for k, v in (("step", step), ("train_loss", train_loss), ("val_loss", val), ("lr", lr)):
            self.hist[k].append(v)
        if val < self.best_val - cfg.min_delta:
            self.best_net, self.best_val, self.best_step, self.bad = net, val, step, 0
        else:
            self.bad += 1
        if not math.isfinite(val):
            self.status, self.done = int(Status.NONFINITE), True
        elif cfg.patience and self.bad >= cfg.patience:
            self.status, self.done = int(Status.CONVERGED), True
        elif step >= cfg.total_steps:
            self.status, self.done = int(Status.MAX_ITER), True

    def result(self, cfg: TrainConfig, net, norm, step: int) -> TrainResult:
        return TrainResult(params={"net": self.best_net, "norm": norm}, last_params={"net": net, "norm": norm},
                           history=_history_arrays(self.hist), best_val=float(self.best_val),
                           best_step=int(self.best_step), status=int(self.status), steps_done=int(step),
                           finished=bool(self.done or step >= cfg.total_steps))


def train(model, dataset: TransitionDataset, config: TrainConfig = TrainConfig(), key: Array | None = None, *,
          init_params: PyTree | None = None, checkpoint_path: str | os.PathLike | None = None,
          max_chunks: int | None = None) -> TrainResult:
    """Fit ``model`` to ``dataset`` with the multi-step loss (module docstring), Adam/AdamW.

    The loop runs ``config.n_chunks`` chunks of ``config.chunk_size`` steps, each one jitted
    ``lax.scan`` (compiled once, reused by later chunks and later calls with the same model, config
    and data shapes). Between chunks: validation loss on held-out windows, early stopping with
    ``patience``, tqdm progress, and, if ``checkpoint_path`` is set, an atomic ``.npz`` checkpoint of
    params, optimizer state, step, PRNG key, best params and history. If ``checkpoint_path`` exists
    when called, training resumes from it (it must have been written with the same model, config and
    dataset size) and gives the same result as an uninterrupted run.

    Fine-tuning / adaptation: pass ``init_params`` (e.g. a previous result's ``params``); its
    normalization stats are kept unless ``config.refit_stats``.

    Args:
      model: :class:`MLPDynamics`, :class:`GRUDynamics` or any object with the same interface.
      dataset: training trajectories (split into train/validation per ``config``).
      config: :class:`TrainConfig`.
      key: PRNG key (init and batch sampling); default ``PRNGKey(0)``.
      init_params: start from these params instead of ``model.init``.
      checkpoint_path: ``.npz`` file to write each chunk and to resume from.
      max_chunks: run at most this many chunks in this call (time-sliced jobs); the result then has
        ``finished=False`` and the next call with the same ``checkpoint_path`` continues.
    """
    if max_chunks is not None:
        check_positive_int("max_chunks", max_chunks)
    cfg = config
    params, key, Xw, Uw, Xv, Uv = _train_setup(model, dataset, cfg, key, init_params)
    Xw, Uw, Xv, Uv = (jnp.asarray(a) for a in (Xw, Uw, Xv, Uv))

    opt, lr_fn = _make_optimizer(cfg)
    net, norm = params["net"], params["norm"]
    opt_state = opt.init(net)
    step = 0
    tr = _Tracker(best_net=net)
    meta = _ckpt_meta(model, cfg, Xw.shape[0])

    if checkpoint_path is not None and os.path.exists(checkpoint_path):
        saved_meta = nn.load_metadata(checkpoint_path)
        if saved_meta != meta:
            raise ValueError(f"checkpoint_path={os.fspath(checkpoint_path)!r} was written for a different "
                             f"model/config/dataset:\n  saved: {saved_meta}\n  now:   {meta}")
        ck = nn.load(checkpoint_path)

        def restore(template, saved):
            leaves, treedef = jax.tree_util.tree_flatten(template)
            got = jax.tree_util.tree_leaves(saved)
            if len(got) != len(leaves):
                raise ValueError(f"checkpoint_path={os.fspath(checkpoint_path)!r} has an incompatible state tree")
            return jax.tree_util.tree_unflatten(treedef, [jnp.asarray(g) for g in got])

        net = restore(net, ck["net"])
        norm = restore(norm, ck["norm"])
        opt_state = restore(opt_state, ck["opt_state"])
        key = jnp.asarray(ck["key"])
        step = int(ck["step"])
        tr = _Tracker(best_net=restore(net, ck["best_net"]), best_val=float(ck["best_val"]),
                      best_step=int(ck["best_step"]), bad=int(ck["bad"]), status=int(ck["status"]),
                      done=bool(ck["done"]), hist={k: list(np.asarray(v)) for k, v in ck["history"].items()})

    def save_ckpt():
        if checkpoint_path is None:
            return
        nn.save(checkpoint_path, {
            "net": net, "best_net": tr.best_net, "norm": norm, "opt_state": opt_state, "key": key,
            "step": np.int64(step), "best_val": np.float64(tr.best_val), "best_step": np.int64(tr.best_step),
            "bad": np.int64(tr.bad), "status": np.int64(tr.status), "done": np.bool_(tr.done),
            "history": _history_arrays(tr.hist)}, metadata=meta)

    from tqdm.auto import tqdm
    # Host-only options must not be part of the jit cache key (changing them must not recompile).
    # l2 is passed traced for the same reason.
    jit_cfg = dataclasses.replace(cfg, progress=True, patience=0, min_delta=0.0, val_fraction=0.2, split_seed=0,
                                  max_eval_windows=2048, refit_stats=False, l2=0.0)
    l2 = jnp.asarray(cfg.l2, dtype=jnp.result_type(float))
    chunk0 = step // cfg.chunk_size
    n_run = 0
    with tqdm(total=cfg.n_chunks, initial=chunk0, disable=not cfg.progress or tr.done, desc="train",
              leave=False) as bar:
        while not tr.done and step < cfg.total_steps:
            if max_chunks is not None and n_run >= max_chunks:
                break
            lr_now = float(lr_fn(step))
            net_new, st_new, key_new, losses = _train_chunk(model, jit_cfg, l2, net, norm, opt_state, key, Xw, Uw)
            losses = np.asarray(losses)
            n_run += 1
            if not np.all(np.isfinite(losses)):
                tr.status, tr.done = int(Status.NONFINITE), True  # keep the last finite params
                save_ckpt()
                break
            net, opt_state, key = net_new, st_new, key_new
            step += cfg.chunk_size
            val = float(_eval_loss(model, cfg.warmup, {"net": net, "norm": norm}, Xv, Uv))
            tr.record(cfg, step, net, float(losses.mean()), val, lr_now)
            save_ckpt()
            bar.update(1)
            bar.set_postfix(train=f"{tr.hist['train_loss'][-1]:.3g}", val=f"{val:.3g}")
    return tr.result(cfg, net, norm, step)


# =========================================================================== evaluation

@partial(jax.jit, static_argnames=("model", "warmup"))
def _window_sq_err(model, warmup, params, Xw, Uw, inv_std, weight):
    pred = predict_windows(model, params, Xw, Uw, warmup)
    e = (pred[:, 1:] - Xw[:, warmup + 1:]) * inv_std
    return jnp.einsum("b,bhd->h", weight, e * e)  # [H]


def horizon_error(model, params: PyTree, X, U, H: int, *, warmup: int = 0, stride: int = 1,
                  batch_size: int = 4096) -> np.ndarray:
    r"""Normalized open-loop prediction error for horizons ``k = 1..H``, shape ``[H]``.

    Over every window of ``warmup + H`` transitions in the trajectories ``X, U`` (any form accepted
    by :class:`TransitionDataset`), the model is teacher-forced for ``warmup`` steps, then rolled out
    open loop from the true state :math:`x_W`:

    .. math::
        e_k = \sqrt{\frac{1}{M n_x} \sum_{m,d}
              \Big(\frac{\hat x^{(m)}_{W+k,d} - x^{(m)}_{W+k,d}}{\sigma_d}\Big)^2}

    with :math:`\sigma_d` the std of state dimension ``d`` over all states in ``X`` (dimensions with
    std < 1e-12 use :math:`\sigma_d = 1`). :math:`e_k = 1` is the error of predicting the mean
    state; :math:`e_k = 0` is perfect.
    """
    if isinstance(H, bool) or not isinstance(H, (int, np.integer)) or H <= 0:
        raise ValueError(f"H must be a positive integer horizon, got {H!r}")
    if isinstance(warmup, bool) or not isinstance(warmup, (int, np.integer)) or warmup < 0:
        raise ValueError(f"warmup must be a non-negative integer, got {warmup!r}")
    check_positive_int("batch_size", batch_size)
    _check_model(model)
    ds = X if isinstance(X, TransitionDataset) and U is None else TransitionDataset(X, U)
    if ds.nx != model.nx or ds.nu != model.nu:
        raise ValueError(f"X/U have nx={ds.nx}, nu={ds.nu} but model has nx={model.nx}, nu={model.nu}")
    Xw, Uw = ds.windows(warmup + H, stride)
    sd = np.concatenate(ds.X).std(0)
    inv = jnp.asarray(1.0 / np.where(sd < 1e-12, 1.0, sd))
    M = Xw.shape[0]
    B = min(batch_size, M)
    tot = np.zeros(H)
    for i in range(0, M, B):
        xb, ub = Xw[i:i + B], Uw[i:i + B]
        n = xb.shape[0]
        if n < B:  # pad the last batch to the compiled size; padded windows get zero weight
            xb = np.concatenate([xb, np.repeat(xb[:1], B - n, 0)])
            ub = np.concatenate([ub, np.repeat(ub[:1], B - n, 0)])
        w = jnp.asarray((np.arange(B) < n).astype(float))
        tot += np.asarray(_window_sq_err(model, warmup, params, jnp.asarray(xb), jnp.asarray(ub), inv, w))
    return np.sqrt(tot / (M * ds.nx))
