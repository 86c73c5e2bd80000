r"""Law shape: how the nominal model's implied missing force on a joint depends on the joint's speed.

A named per-dof velocity law (viscous damping :math:`-b\,\dot q`) can be the look-alike of a law the
library lacks: a quadratic drag :math:`-c\,\dot q|\dot q|` fitted as damping removes most of the
held-out gap, and when every training window holds the same spread of speeds (a gait is periodic)
the regime-stability refits (:mod:`ddc.gap.stability`) see no drift. The one-step implied force of
the joint sees the law itself, sample by sample.

For each measured hinge or slide dof ``j`` the implied force
:math:`\tau_t = [M(q_t)(\dot q^{log}_{t+1} - \dot q^{sim}_{t+1})]_j / \Delta t` (``localize.host_pass``,
nominal model, N·m or N) is regressed by least squares on

.. math:: \tau_t \approx \beta_0 + \beta_1 s_t + \beta_2 s_t|s_t| + \beta_3 \tanh(s_t / 0.05),
   \qquad s_t = \bar v_t / \mathrm{rms}(\bar v),

a constant (a bias), a linear (viscous), a quadratic (drag) and a sign-like (Coulomb) term of a
velocity :math:`\bar v_t` that shares no measurement noise with :math:`\tau_t`. :math:`\tau_t`
differences the logged velocities at ``t`` and ``t + 1``, so binning or regressing it on the logged
velocity at ``t`` itself correlates the regressor with the differencing noise (selecting a fast
sample selects a positive noise draw, whose implied force is negative: an apparent damping of
order :math:`M\sigma_v/\Delta t`). :math:`\bar v_t` is the mean of the three logged velocities just
outside a gap of ``g`` samples on each side (``t - g - 2 .. t - g`` and ``t + 1 + g .. t + 3 + g``):
``g = 2`` for measured (white-noise) velocities, half the Savitzky–Golay window plus 2 for velocities
the loader estimated from positions (their noise is correlated over the window).

Standard errors are heteroskedasticity- and autocorrelation-consistent (Newey–West, Bartlett
weights over ``hac_lag_s`` = 0.25 s of lags): the residual carries the model's other errors, which
are correlated over a stride or a swing. ``z_k = β_k / se_k``; ``quadratic_share`` is
:math:`|\beta_2|\,\mathrm{rms}(s|s|) / (|\beta_1|\,\mathrm{rms}(s) + |\beta_2|\,\mathrm{rms}(s|s|))`,
how much of the speed-dependent force the quadratic term carries (1: all of it).

The decision (:func:`ddc.gap.decide.decide`, ``DiagnoseConfig.shape_z``): an answer of
:data:`SHAPE_CHECKED` is ``"unexplained"`` when a joint that carries at least ``shape_min_weight``
of its fitted parameters' whitened deviation from neutral (their :math:`z^2` share, as the stability
split weighs joints) has a *dissipative* quadratic term, :math:`z_2 \le -` ``shape_z``, that
carries at least ``shape_min_share`` of the speed-dependent force. The sign matters: a Coulomb
friction's step, seen through the regressor's smoothing, gives a positive quadratic term
(spot-39-011, spot-53-014: +4.7 and +13 on the rubbing knee).

Measured (``benchmarks/results/gap_law_shape/``): over the 131 stored viscous-damping answers of the
benchmark (119 true dampings, 11 drags) the check changes none; the true dampings' carrying joints
have :math:`z_2` from −2.46 to +1.81. On the quadruped the hip's quadratic drags give −13 to −21
(seeds 39 and 53, at either step), and at ``sim_substeps=2``, where the three of seed 53 were named
damping, it makes all three "unexplained" (in-sample). Over every dof of the locally stored gap-free,
damping and Coulomb cases of all five systems the most negative :math:`z_2` was −4.27. On the RC
car the wheels' one-step force is dominated by the ground contact and the test has no power (its
dragged wheels gave −0.94 to +0.23): the check changes nothing there.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

__all__ = ["SHAPE_CHECKED", "force_shape", "shape_mismatch", "carrying_joints"]

#: per-dof velocity laws whose answer the shape check can turn into "unexplained"
SHAPE_CHECKED = ("joint_viscous_damping",)

_TERMS = ("offset", "linear", "quadratic", "sign")


def _hac_ols(X: np.ndarray, y: np.ndarray, lag: int) -> tuple[np.ndarray, np.ndarray]:
    """OLS coefficients ``[k]`` and their Newey–West standard errors (Bartlett weights, ``lag`` lags)."""
    XtX = X.T @ X
    iX = np.linalg.pinv(XtX)
    b = iX @ (X.T @ y)
    g = X * (y - X @ b)[:, None]
    S = g.T @ g
    for ell in range(1, min(lag, len(y) - 1) + 1):
        G = g[ell:].T @ g[:-ell]
        S += (1.0 - ell / (lag + 1.0)) * (G + G.T)
    V = iX @ S @ iX
    return b, np.sqrt(np.maximum(np.diag(V), 0.0))


def _gap(lg) -> int:
    """Samples left out on each side of ``t`` so that the regressor shares no noise with ``τ_t``."""
    if any(getattr(lg, "qvel_estimated", ()) or ()):
        vf = getattr(lg, "velocity_filter", None) or {}
        return int(vf.get("window", 9)) // 2 + 2
    return 2


def force_shape(m: mujoco.MjModel, ds, taus, *, hac_lag_s: float = 0.25, k: int = 3, min_samples: int = 200) -> dict:
    """Shape regression of the implied force per measured hinge/slide joint (module docstring).

    Args:
      m: the model; ds: the :class:`~ddc.gap.dataset.Dataset`; taus: per log ``[T-1, nv]`` implied forces
      (``host_pass(...)["tau"]``); hac_lag_s: the Newey–West lag window [s]; k: velocities averaged on each
      side; min_samples: fewer usable samples give no entry.

    Returns ``{"joints": {joint: {"coef": {term: N·m or N}, "z": {term: z}, "quadratic_share", "n",
    "speed_rms"}}, "rule": str, "hac_lag_s"}``; a joint is absent when its velocity is not measured in
    every log or it has fewer than ``min_samples`` samples.
    """
    lag = max(1, int(round(hac_lag_s / ds.dt)))
    out = {}
    for j in range(m.njnt):
        if int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            continue
        dof = int(m.jnt_dofadr[j])
        if not all(bool(mv[dof]) for mv in ds.meas_v):
            continue
        R, VB = [], []
        for li, lg in enumerate(ds.logs):
            V = np.asarray(ds.qvel[li][:, dof], float)
            g = _gap(lg)
            T = V.shape[0]
            t = np.arange(g + k, T - 1 - (g + k + 1))
            if t.size == 0:
                continue
            vb = np.mean([V[t - g - a] for a in range(k)] + [V[t + 1 + g + a] for a in range(k)], axis=0)
            R.append(np.asarray(taus[li], float)[t, dof])
            VB.append(vb)
        if not R:
            continue
        r, v = np.concatenate(R), np.concatenate(VB)
        ok = np.isfinite(r) & np.isfinite(v)
        r, v = r[ok], v[ok]
        vrms = float(np.sqrt(np.mean(v ** 2))) if v.size else 0.0
        if r.size < min_samples or not vrms > 0:
            continue
        s = v / vrms
        q = s * np.abs(s)
        X = np.stack([np.ones_like(s), s, q, np.tanh(s / 0.05)], axis=1)
        b, se = _hac_ols(X, r, lag)
        z = b / np.maximum(se, 1e-300)
        fq = abs(b[2]) * math.sqrt(float(np.mean(q ** 2)))
        fl = abs(b[1]) * math.sqrt(float(np.mean(s ** 2)))
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
        out[name] = {"coef": dict(zip(_TERMS, map(float, b))), "z": dict(zip(_TERMS, map(float, z))),
                     "quadratic_share": float(fq / max(fq + fl, 1e-300)), "n": int(r.size), "speed_rms": vrms}
    return {"joints": out, "hac_lag_s": float(hac_lag_s),
            "rule": "tau_j ~ b0 + b1 s + b2 s|s| + b3 tanh(s/0.05), s the joint's logged velocity averaged outside "
                    "a gap around t (no shared noise with tau_t) over its RMS; Newey-West z per term"}


def carrying_joints(r: dict, box: dict | None, min_weight: float) -> dict:
    """``{joint: weight}`` of a candidate entry's parameters ``effect[joint]``: the share of
    :math:`\\sum z^2`, :math:`z = (\\theta - \\theta_0)/sd` (neutral ``θ0`` from ``box``: name ->
    ``(lo, hi, neutral)``), of those at or above ``min_weight``."""
    params, sds = r.get("params") or {}, r.get("params_sd") or {}
    z2 = {}
    for name, val in params.items():
        if "[" not in name or name not in sds:
            continue
        sd = sds[name]
        neutral = (box or {}).get(name, (None, None, 0.0))[2]
        if sd is None or not (isinstance(sd, (int, float)) and math.isfinite(sd) and sd > 0) or val is None:
            continue
        joint = name[name.index("[") + 1:-1]
        z2[joint] = z2.get(joint, 0.0) + ((float(val) - float(neutral)) / sd) ** 2
    tot = sum(z2.values())
    return {j: w / tot for j, w in z2.items() if tot > 0 and w / tot >= min_weight}


def shape_mismatch(r: dict | None, shape: dict | None, cfg, box: dict | None = None) -> dict | None:
    """The shape check on the answer ``r`` (module docstring): ``{joint, z_quadratic, quadratic_share,
    weight}`` of the first carrying joint whose implied force has a dissipative quadratic term, else None.
    Off when ``cfg.shape_z <= 0``, for effects outside :data:`SHAPE_CHECKED`, and without a shape record."""
    if r is None or not shape or not cfg.shape_z > 0 or r.get("effect") not in SHAPE_CHECKED:
        return None
    joints = shape.get("joints") or {}
    carrying = carrying_joints(r, box, cfg.shape_min_weight)
    for joint, w in sorted(carrying.items(), key=lambda t: -t[1]):
        s = joints.get(joint)
        if s and s["z"]["quadratic"] <= -cfg.shape_z and s["quadratic_share"] >= cfg.shape_min_share:
            return {"joint": joint, "z_quadratic": s["z"]["quadratic"], "quadratic_share": s["quadratic_share"],
                    "weight": w}
    return None
