r"""How much of the gap is explainable at all: a black-box residual model on the same split.

Model (``ddc.nn.GRU``): at log step ``t`` the input is
:math:`z_t = [y_t/\sigma,\; u_t/\sigma_u,\; (\hat y^{nom}_{t+1} - y_t)/\sigma]` (measured outputs,
controls, and the nominal one-step increment) and the output is the normalized one-step
correction :math:`\hat\rho_{t+1}`, so the corrected prediction is
:math:`\hat y_{t+1} = \hat y^{nom}_{t+1}(x_t, u_t) + \sigma_\rho \odot \hat\rho_{t+1}`, with
:math:`\sigma_\rho` the per-dimension std of the training one-step residual. The hidden state
starts at zero ``burn_in`` log steps before each window and is driven by the logged data there
(inputs only), then the window is predicted *open loop* exactly like the physical candidates:
the nominal MJX step from the corrected state, plus the GRU correction, for ``W`` steps.

Training: teacher forcing on the train windows (Adam from ``ddc.optim``, cosine decay), with
early stopping on every fifth train window. No time input, so it can only learn state/control
dependent (persistent) effects, like the library. Its held-out shrink lower-bounds the
explainable share of the gap (``explainable_fraction`` in the diagnosis).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["BlackBoxConfig", "fit_blackbox"]


@dataclass(frozen=True)
class BlackBoxConfig:
    hidden: int = 32
    steps: int = 1500
    learning_rate: float = 3e-3
    burn_in: int = 10
    seed: int = 0
    eval_every: int = 50


def _features(y, u, ynom, sig, sig_u):
    return np.concatenate([y / sig, u / sig_u, (ynom - y) / sig], -1)


def fit_blackbox(ds, plant, onestep, train_idx, heldout_idx, theta0, cfg: BlackBoxConfig = BlackBoxConfig(),
                 progress=None) -> dict:
    """Train the GRU residual model and score it open loop on the held-out windows.

    Returns ``{"e_heldout": [Nh] per-window errors, "err2": [Nh, W, ny], "time_s", "config", ...}``.
    """
    import ddc.nn as nn
    import ddc.optim as optim

    t_start = time.time()
    W, B, sig = ds.W, cfg.burn_in, ds.sig
    ny, nu = ds.ny, plant.nu
    U_all = np.concatenate(ds.ctrl, 0)
    sig_u = np.maximum(U_all.std(0), 1e-6) if nu else np.ones(0)

    # per-log feature/target sequences
    feats, targs, msks = [], [], []
    for li in range(len(ds.logs)):
        y, u, m_ = ds.y[li], ds.ctrl[li], ds.mask[li]
        ynom = onestep[li]["yhat"]  # [T-1, ny]: prediction of y[t+1] from x[t]
        feats.append(_features(y[:-1], u[:-1], ynom, sig, sig_u) * np.concatenate(
            [m_[:-1], np.ones((len(u) - 1, nu)), m_[:-1]], -1))
        targs.append((y[1:] - ynom))
        msks.append(m_[1:])
    tr_res = np.concatenate([targs[int(ds.win_log[g])][ds.win_start[g]:ds.win_start[g] + W] for g in train_idx], 0)
    tr_m = np.concatenate([msks[int(ds.win_log[g])][ds.win_start[g]:ds.win_start[g] + W] for g in train_idx], 0)
    sig_r = np.sqrt(np.sum(tr_res ** 2 * tr_m, 0) / np.maximum(tr_m.sum(0), 1))
    sig_r = np.maximum(sig_r, 1e-9 * sig)

    def seq(g):
        li, s = int(ds.win_log[g]), int(ds.win_start[g])
        a = s - B
        idx = np.clip(np.arange(a, s + W), 0, None)
        valid = (np.arange(a, s + W) >= 0).astype(float)
        x = feats[li][idx] * valid[:, None]
        t = targs[li][idx] / sig_r
        mk = msks[li][idx] * valid[:, None]
        mk[:B] = 0.0  # burn-in: inputs only
        return x, t, mk

    tr = list(train_idx)
    val = tr[2::5] if len(tr) >= 10 else []
    fit_ids = [g for g in tr if g not in set(val)]
    X, Y, Mk = (np.stack(a) for a in zip(*[seq(g) for g in fit_ids]))
    if val:
        Xv, Yv, Mv = (np.stack(a) for a in zip(*[seq(g) for g in val]))
    gru = nn.GRU(input_size=X.shape[-1], hidden_size=cfg.hidden, output_size=ny, out_scale=0.1)
    params = gru.init(jax.random.PRNGKey(cfg.seed))
    opt = optim.chain(optim.clip_by_global_norm(1.0),
                      optim.adam(optim.cosine_decay(cfg.learning_rate, cfg.steps, 0.05)))
    state = opt.init(params)

    def loss_fn(p, X, Y, Mk):
        h0 = gru.initial_state()
        _, out = jax.vmap(lambda xs: gru.unroll(p, h0, xs))(X)
        return jnp.sum(Mk * (out - Y) ** 2) / jnp.maximum(jnp.sum(Mk), 1.0)

    @jax.jit
    def train_step(p, st, X, Y, Mk):
        l, g = jax.value_and_grad(loss_fn)(p, X, Y, Mk)
        upd, st = opt.update(g, st, p)
        return optim.apply_updates(p, upd), st, l

    vloss = jax.jit(loss_fn)
    Xj, Yj, Mj = jnp.asarray(X), jnp.asarray(Y), jnp.asarray(Mk)
    best = (math.inf, params, 0)
    base_val = float(np.sum(Mv * Yv ** 2) / max(Mv.sum(), 1)) if val else math.inf
    it = range(cfg.steps)
    if progress is not None:
        it = progress(it, desc="black box (GRU)", leave=False)
    for k in it:
        params, state, l = train_step(params, state, Xj, Yj, Mj)
        if val and (k % cfg.eval_every == 0 or k == cfg.steps - 1):
            v = float(vloss(params, jnp.asarray(Xv), jnp.asarray(Yv), jnp.asarray(Mv)))
            if v < best[0]:
                best = (v, params, k)
    if val:
        params = best[1]
    train_time = time.time() - t_start

    # open-loop evaluation on held-out windows
    step_fn = jax.jit(jax.vmap(lambda h, x: gru.apply(params, h, x)))
    # the logged targets: the GRU learns the one-step residual of the logs, the model step's own error
    # included, so it is scored against them too (the physical candidates' targets carry the step's
    # first-order correction instead, DiagnoseConfig.numerics_correct)
    w = ds.windows(heldout_idx, plant.Ph, Hb=plant.Hb, offset=False)
    N = w.n
    h = jnp.zeros((N, cfg.hidden))
    for b in range(B, 0, -1):  # burn-in on logged history
        xs = []
        for g in heldout_idx:
            li, s = int(ds.win_log[g]), int(ds.win_start[g])
            t = s - b
            xs.append(feats[li][t] if t >= 0 else np.zeros(X.shape[-1]))
        h, _ = step_fn(h, jnp.asarray(np.stack(xs)))
    qpos, qvel = w.qpos0.copy(), w.qvel0.copy()
    ycur = np.concatenate([qpos[:, plant.out_qpos], qvel[:, plant.out_qvel]], 1)
    ycur = np.where(w.mask[:, 0] > 0, w.y[:, 0] * 0 + ycur, ycur)
    # the logged outputs at the window start (measured coordinates equal the logged state)
    preds = np.zeros((N, W, ny))
    for k in range(W):
        uh = w.uhist[:, k:k + plant.Ph + 1]
        w1 = w._replace(qpos0=qpos, qvel0=qvel, uhist=uh, t0=w.t0 + k * ds.dt, y=w.y[:, k:k + 1],
                        mask=w.mask[:, k:k + 1])
        ynom, aux = plant.predict(theta0, w1, one_step=True)
        ynom = ynom[:, 0]
        u = w.uhist[:, plant.Ph + k]
        z = _features(ycur, u, ynom, sig, sig_u)
        h, rho = step_fn(h, jnp.asarray(z))
        ynext = ynom + np.asarray(rho) * sig_r
        preds[:, k] = ynext
        qpos = aux["qpos"][:, 0].copy()
        qvel = aux["qvel"][:, 0].copy()
        nq_ = len(plant.out_qpos)
        qpos[:, plant.out_qpos] = ynext[:, :nq_]
        qvel[:, plant.out_qvel] = ynext[:, nq_:]
        ycur = ynext
    err2 = ((preds - w.y) / sig) ** 2 * w.mask
    err2 = np.where(np.isfinite(err2), err2, 1e6)
    e = err2.sum((1, 2)) / np.maximum(w.mask.sum((1, 2)), 1)
    return {"e_heldout": e, "err2": err2, "time_s": time.time() - t_start, "train_time_s": train_time,
            "best_step": int(best[2]), "val_loss": float(best[0]) if val else None, "val_loss_zero_model": base_val,
            "config": {"model": "GRU", "hidden": cfg.hidden, "steps": cfg.steps, "learning_rate": cfg.learning_rate,
                       "burn_in": B, "train_windows": len(fit_ids), "val_windows": len(val)}}
