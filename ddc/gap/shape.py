r"""Law shape: how the nominal model's implied missing force (and power) depends on a joint's speed.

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

A wheel on the ground (the RC car's) has no such power: its own one-step force is the contact's,
and a drag on its axle shows in the chassis instead. So the *unmodelled power* of all measured dofs,
:math:`P_t = \sum_d \tau_{t,d}\,\bar v_{t,d}` [W], in which contact forces that do no work drop
out, is also regressed on the joint's speed,

.. math:: P_t \approx \gamma_0 + \gamma_1 s_t^2 + \gamma_2 |s_t|^3

(a viscous damping dissipates :math:`b\dot q^2`, a quadratic drag :math:`c|\dot q|^3`), with
``cubic_share`` :math:`|\gamma_2|\,\mathrm{rms}(|s|^3) / (|\gamma_1|\,\mathrm{rms}(s^2) +
|\gamma_2|\,\mathrm{rms}(|s|^3))`.

The decision (:func:`ddc.gap.decide.decide`, ``DiagnoseConfig.shape_z``): an answer of
:data:`SHAPE_CHECKED` is ``"unexplained"`` when a joint that carries at least ``shape_min_weight``
of its fitted parameters' whitened deviation from neutral (their :math:`z^2` share, as the stability
split weighs joints) has a *dissipative* quadratic force term, :math:`z_2 \le -` ``shape_z``, that
carries at least ``shape_min_share`` of the speed-dependent force, or a dissipative cubic power
term at :math:`-` ``shape_z`` that carries at least ``shape_power_share`` of the speed-dependent
power. The sign matters: a Coulomb friction's step, seen through the regressor's smoothing, gives a
positive quadratic force term (spot-39-011, spot-53-014: +5.8 and +7.4 on the rubbing knee). The
higher power share matters too: a Coulomb friction on one of spot's knees dissipates :math:`f|\dot q|`
in step with the gait, so the power correlates with every leg's speed (cubic terms down to −13.9 on
other joints, with shares of at most 0.44).

Measured (``benchmarks/results/gap_law_shape/``, in-sample: the thresholds were set there): over
the 131 stored viscous-damping answers of the benchmark, none of the 119 true dampings changes (the
lowest force and power :math:`z` of their joints: −2.46 and −2.73), and 5 of the 7 car drags named
damping become "unexplained" through the power on the dragged wheel (−5.7 to −14.1). The
quadruped's hip drags give a force :math:`z` of −13 to −21 at either step, and the three named
damping at ``sim_substeps=2`` become "unexplained".
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

__all__ = ["SHAPE_CHECKED", "force_shape", "shape_mismatch", "carrying_joints"]

#: per-dof velocity laws whose answer the shape check can turn into "unexplained"
SHAPE_CHECKED = ("joint_viscous_damping",)

_TERMS = ("offset", "linear", "quadratic", "sign")
_POWER_TERMS = ("offset", "square", "cubic")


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


def _samples(ds, taus, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per usable sample (all logs stacked): the implied force ``[n, nv]`` and the gap-averaged velocity
    ``[n, nv]`` (module docstring); unmeasured velocities are NaN."""
    F, VB = [], []
    for li, lg in enumerate(ds.logs):
        V = np.asarray(ds.qvel[li], float)
        g = _gap(lg)
        t = np.arange(g + k, V.shape[0] - 1 - (g + k + 1))
        if t.size == 0:
            continue
        vb = np.mean([V[t - g - a] for a in range(k)] + [V[t + 1 + g + a] for a in range(k)], axis=0)
        vb[:, ~np.asarray(ds.meas_v[li], bool)] = np.nan
        F.append(np.asarray(taus[li], float)[t])
        VB.append(vb)
    if not F:
        return np.zeros((0, 0)), np.zeros((0, 0))
    return np.concatenate(F), np.concatenate(VB)


def _share(b_own: float, f_own: np.ndarray, b_other: float, f_other: np.ndarray) -> float:
    a, c = abs(b_own) * math.sqrt(float(np.mean(f_own ** 2))), abs(b_other) * math.sqrt(float(np.mean(f_other ** 2)))
    return float(a / max(a + c, 1e-300))


def force_shape(m: mujoco.MjModel, ds, taus, *, hac_lag_s: float = 0.25, k: int = 3, min_samples: int = 200) -> dict:
    """Shape regressions of the implied force and of the unmodelled power per measured hinge/slide
    joint (module docstring).

    Args:
      m: the model; ds: the :class:`~ddc.gap.dataset.Dataset`; taus: per log ``[T-1, nv]`` implied forces
      (``host_pass(...)["tau"]``); hac_lag_s: the Newey–West lag window [s]; k: velocities averaged on each
      side; min_samples: fewer usable samples give no entry.

    Returns ``{"joints": {joint: {"coef": {term: N·m or N}, "z": {term: z}, "quadratic_share", "power":
    {"coef": {"offset", "square", "cubic"} (W), "z", "cubic_share"}, "n", "speed_rms"}}, "rule", "hac_lag_s"}``;
    a joint's regressions use the samples of the logs that measure its velocity (the power sums the
    measured dofs of each sample); a joint is absent with fewer than ``min_samples`` such samples.
    """
    lag = max(1, int(round(hac_lag_s / ds.dt)))
    F, VB = _samples(ds, taus, k)
    out = {}
    if F.size == 0:
        return {"joints": out, "hac_lag_s": float(hac_lag_s), "rule": ""}
    # the unmodelled power over the measured dofs: contact forces that do no work drop out of it
    P = np.nansum(F * VB, axis=1)
    for j in range(m.njnt):
        if int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            continue
        dof = int(m.jnt_dofadr[j])
        r, v, p = F[:, dof], VB[:, dof], P
        ok = np.isfinite(r) & np.isfinite(v) & np.isfinite(p)
        r, v, p = r[ok], v[ok], p[ok]
        vrms = float(np.sqrt(np.mean(v ** 2))) if v.size else 0.0
        if r.size < min_samples or not vrms > 0:
            continue
        s = v / vrms
        q = s * np.abs(s)
        X = np.stack([np.ones_like(s), s, q, np.tanh(s / 0.05)], axis=1)
        b, se = _hac_ols(X, r, lag)
        z = b / np.maximum(se, 1e-300)
        s2, s3 = s * s, np.abs(s) ** 3
        bp, sep = _hac_ols(np.stack([np.ones_like(s), s2, s3], axis=1), p, lag)
        zp = bp / np.maximum(sep, 1e-300)
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
        out[name] = {"coef": dict(zip(_TERMS, map(float, b))), "z": dict(zip(_TERMS, map(float, z))),
                     "quadratic_share": _share(b[2], q, b[1], s),
                     "power": {"coef": dict(zip(_POWER_TERMS, map(float, bp))), "z": dict(zip(_POWER_TERMS, map(float, zp))),
                               "cubic_share": _share(bp[2], s3, bp[1], s2)},
                     "n": int(r.size), "speed_rms": vrms}
    return {"joints": out, "hac_lag_s": float(hac_lag_s),
            "rule": "force: tau_j ~ b0 + b1 s + b2 s|s| + b3 tanh(s/0.05); power: sum_d tau_d vbar_d ~ c0 + c1 s^2 + "
                    "c2 |s|^3; s the joint's logged velocity averaged outside a gap around t (no shared noise with "
                    "tau_t) over its RMS; Newey-West z per term"}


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
    """The shape check on the answer ``r`` (module docstring): ``{joint, statistic ("force" | "power"), z,
    share, weight}`` of the first carrying joint whose implied force has a dissipative quadratic term, or
    whose unmodelled power a dissipative cubic one, else None.
    Off when ``cfg.shape_z <= 0``, for effects outside :data:`SHAPE_CHECKED`, and without a shape record."""
    if r is None or not shape or not cfg.shape_z > 0 or r.get("effect") not in SHAPE_CHECKED:
        return None
    joints = shape.get("joints") or {}
    carrying = carrying_joints(r, box, cfg.shape_min_weight)
    for joint, w in sorted(carrying.items(), key=lambda t: -t[1]):
        s = joints.get(joint)
        if not s:
            continue
        if s["z"]["quadratic"] <= -cfg.shape_z and s["quadratic_share"] >= cfg.shape_min_share:
            return {"joint": joint, "statistic": "force", "z": s["z"]["quadratic"], "share": s["quadratic_share"],
                    "weight": w}
        pw = s.get("power")
        if pw and pw["z"]["cubic"] <= -cfg.shape_z and pw["cubic_share"] >= cfg.shape_power_share:
            return {"joint": joint, "statistic": "power", "z": pw["z"]["cubic"], "share": pw["cubic_share"],
                    "weight": w}
    return None
