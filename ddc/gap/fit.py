r"""Which effect: fit every candidate on multiple-shooting windows and score it on held-out data.

Fit
---
A candidate frees the entries ``idx`` of θ inside their prior box; the rest stay at ``theta_base``
(neutral for single effects). Work in box-normalized coordinates
:math:`s \in [0,1]^p`, :math:`\theta_i = lo_i + (hi_i - lo_i) s_i`, and minimize

.. math::  c(s) = \sum_{w \in train} \sum_{h=1}^{W} \sum_d m_{w,h,d}\,
           \Big(\frac{\hat y_{w,h,d}(\theta(s)) - y_{w,h,d}}{\sigma_d}\Big)^2

over windows that each start from the logged state (multiple shooting with measured initial
states). Levenberg–Marquardt with Marquardt scaling (the damping of each parameter floored at 1e-9 of
the largest, so a parameter acting only at second order cannot take box-wide steps), steps projected
onto the box, accepted only when ``c`` decreases. The Jacobian ``∂r/∂s`` comes from MJX forward mode (``jax.jacfwd``,
``gradient="jacfwd"``). Where a column is NaN/Inf or identically zero — dry friction at stick,
a saturation limit above every force, a delay/gap at an exact kink — it is replaced by a central
difference with a *wide* step (``fd_step`` = 2 % of the prior box): a zero-order, smoothed
derivative (the secant over the kink). ``gradient="fd"`` uses differences for every column.
Nonsmooth effects also start from the best point of a small grid (:func:`initial_points`).

Errors in variables
-------------------
Window initial states are *measured* (noisy), which biases the estimates towards parameters that
make the prediction less sensitive to the initial state (attenuation). With ``x0_noise`` (the
noise std of the measured initial coordinates) the fit applies a one-step SIMEX correction (Cook &
Stefanski 1994): add fresh noise of the same size to the initial states (``simex_draws`` draws),
take one Gauss–Newton step from the optimum on each — the change of the optimum when the noise
variance doubles, i.e. the bias to first order in σ² — and subtract the mean step. Its Monte-Carlo
error and half its size are added to the standard deviation. The step is a local, first-order
correction: when it raises the training cost by more than twice what the Gauss–Newton model
:math:`2 g^\top d + d^\top J^\top J d` predicts (+ 0.1 %), the cost is not quadratic there
(backlash impacts, a saturation edge) and the uncorrected optimum is kept, with a warning.
The diagnosis leaves it off by default (``DiagnoseConfig.simex``): on the withheld-effect
benchmark the uncorrected estimates are not measurably biased (their sandwich intervals cover the
truth at the nominal rate), and three draws only add Monte-Carlo noise to them
(``benchmarks/results/gap_simex_off/``).

Uncertainty
-----------
With ``A = JᵀJ`` and per-window score ``g_w = J_wᵀ r_w`` at the optimum, the covariance in ``s`` is
the window-clustered sandwich :math:`A^{+} (\sum_w g_w g_w^\top) A^{+}` (robust to the strong
correlation of open-loop errors inside a window and to heteroscedasticity; the plain
:math:`\hat\sigma^2 A^{-1}` would be far too narrow), with the CR1 factor ``N/(N−p)`` for ``N``
windows. Directions that the pseudo-inverse drops (eigenvalues of ``A`` at most ``PINV_RCOND`` =
1e-12 of the largest: a ridge, where parameters act only through a combination) get the variance
of a uniform over the box instead of zero (:func:`unidentified_covariance`). 95 % intervals are
``θ ± t_{0.975, N−p} sd``. They cover sampling noise only, not a model that is wrong in other ways. An
identifiability warning is raised when ``cond(A) > 1e8``, when an interval is wider than half the
prior box, or when a parameter has no effect on the prediction.

Score
-----
Per held-out window, the mean normalized squared error :math:`e_w`; the gap is
:math:`\bar e = \mathrm{mean}_w e_w`; ``shrink = 1 − ē_after / ē_before``. A one-sided
sign-flip test on the window log ratios :math:`\log(e_w^{before} / e_w^{after})` gives the
p-value of "this effect reduces the held-out gap" (:func:`signflip_pvalue`).
(:func:`paired_pvalue`, the Wilcoxon signed-rank test the decision used before, stays available.)

Several candidates are scored on the same held-out windows, so the decision uses
:func:`maxt_pvalues`: the Westfall–Young max-T adjustment of the summed log error ratio under
joint sign flips of the windows. It controls the family-wise error rate like Bonferroni, but it
is not conservative when the candidates are correlated or most of them change nothing (the usual
case). Bonferroni over 12 candidates hid effects that act in only a few windows, such as
saturation or pushes: their exact p ≈ 3e-3 could never pass 0.01/12.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["FitConfig", "FitResult", "fit_candidate", "window_errors", "window_errors_per_dim", "paired_pvalue",
           "maxt_pvalues", "signflip_pvalue", "initial_points", "unidentified_covariance"]


# the pseudo-inverse cutoff of the covariance (relative to the largest eigenvalue of JᵀJ): the directions it
# drops are the ones unidentified_covariance gives the box's variance, so the two must use the same value
PINV_RCOND = 1e-12

# the warning of a parameter whose Jacobian column is zero; diagnose() counts these out of the
# complexity penalty, also in diagnoses written before FitResult.inert was stored
INERT_WARNING = "has no effect on the predictions"


@dataclass(frozen=True)
class FitConfig:
    max_iter: int = 12
    gradient: str = "jacfwd"  # "jacfwd" (MJX forward mode) | "fd" (differences only)
    fd_step: float = 0.02  # zero-order fallback step, fraction of the prior box
    fd_step_smooth: float = 1e-4  # difference step for smooth columns in gradient="fd"
    rtol: float = 1e-5  # stop when the relative cost decrease is below this
    max_windows: int = 96  # training windows used by the fit (evenly subsampled)
    refine_starts: int = 1  # descend from this many of the starts (lowest initial cost first); keep the best;
    # diagnose() passes DiagnoseConfig.refine_starts (3)


@dataclass
class FitResult:
    name: str
    effects: tuple
    idx: np.ndarray
    theta: np.ndarray
    s: np.ndarray
    cost_start: float
    cost: float
    n_iter: int
    status: str
    sd: np.ndarray
    ci_lo: np.ndarray
    ci_hi: np.ndarray
    cond: float
    warnings: list = field(default_factory=list)
    fd_columns: int = 0
    time_s: float = 0.0
    n_windows: int = 0
    simex: dict | None = None
    inert: np.ndarray | None = None  # [p] bool: the parameter has no effect on the predictions (zero column)


def _to_theta(layout, idx, base, s):
    th = np.array(base, float)
    th[idx] = layout.lo[idx] + (layout.hi[idx] - layout.lo[idx]) * np.asarray(s)
    return th


def _residuals(plant, theta, w, sig):
    ys, _ = plant.predict(theta, w)
    return (ys - w.y) / sig * w.mask * np.sqrt(w.weight)[:, None, None]


def window_errors(plant, theta, w, sig) -> tuple[np.ndarray, np.ndarray]:
    """``(e [N], err2 [N, W, ny])``: mean normalized squared error per window and the raw squares."""
    ys, _ = plant.predict(theta, w)
    err2 = ((ys - w.y) / sig) ** 2 * w.mask
    e = err2.sum((1, 2)) / np.maximum(w.mask.sum((1, 2)), 1)
    return e, err2


def window_errors_per_dim(err2, mask) -> tuple[np.ndarray, np.ndarray]:
    """``(ed [N, ny], count [N, ny])``: each window's mean normalized squared error per coordinate
    and its sample count, from ``err2 [N, W, ny]`` (:func:`window_errors`) and ``mask [N, W, ny]``;
    ``e[n] = sum_d ed[n, d] count[n, d] / sum_d count[n, d]``."""
    count = np.asarray(mask, float).sum(1)
    return np.asarray(err2, float).sum(1) / np.maximum(count, 1), count


def paired_pvalue(e_before, e_after) -> float:
    """One-sided Wilcoxon signed-rank p-value of "``e_after`` < ``e_before``" (paired, per window).

    Rank based: window errors are heavy tailed (a few fast windows dominate the mean), which
    leaves a paired t-test without power even when every window improves.
    """
    from scipy import stats

    d = np.asarray(e_before, float) - np.asarray(e_after, float)
    d = d[np.isfinite(d)]
    if d.size < 2 or not np.any(d != 0):
        return 1.0
    try:
        return float(stats.wilcoxon(d, alternative="greater", zero_method="wilcox").pvalue)
    except ValueError:  # pragma: no cover - all-zero differences
        return 1.0


def _log_ratios(e_before, E_after) -> np.ndarray:
    """``log(e_before / e_after)`` per window ``[K, n]``, guarded: errors are floored at 1e-12 of
    the mean nominal error, and a non-finite ``e_after`` (a prediction that blew up) counts as
    ``e_after = 1e6 × e_before``."""
    e0 = np.asarray(e_before, float)
    E = np.atleast_2d(np.asarray(E_after, float))
    tiny = 1e-12 * max(float(np.nanmean(np.abs(e0))) if e0.size else 1.0, 1e-300)
    E = np.where(np.isfinite(E), E, 1e6 * np.maximum(e0, tiny)[None, :])
    return np.log(np.maximum(e0, tiny))[None, :] - np.log(np.maximum(E, tiny))


def maxt_pvalues(e_before, E_after, *, n_perm: int = 20000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    r"""Raw and family-wise adjusted one-sided p-values of "candidate ``k`` reduces the gap".

    Per held-out window ``w`` the log error ratio :math:`l_{kw} = \log(e^{before}_w /
    e^{after}_{kw})`; the statistic is :math:`T_k = \sum_w l_{kw}`. Logs tame the heavy tail of
    window errors (a few fast windows dominate raw differences) and keep magnitudes: a candidate
    that changes nothing has :math:`l \approx 0` and cannot produce a large :math:`T` under any
    flip (a rank statistic would, and would then compete in the maximum like an independent
    test). Under the null of no improvement by any candidate the windows' ratios are symmetric
    about 0 and independent across windows, so flipping the sign of whole windows (the same flip
    for every candidate, which keeps their correlation) gives the null distribution.
    Raw :math:`p_k = P(T_k^* \ge T_k)`; adjusted by the step-down max-T procedure (Westfall &
    Young 1993, Algorithm 2.8): with candidates ordered by decreasing :math:`T`,
    :math:`\tilde p_{(j)} = \max_{i \le j} P(\max_{l \ge i} T_{(l)}^* \ge T_{(i)})`, which
    controls the family-wise error rate.
    The flips are all :math:`2^n` sign vectors when ``n <= 16``, else ``n_perm`` random ones plus
    the identity (so ``p >= 1/(n_perm+1)``); either way ``p >= 2^{-n}``.

    Args:
      e_before: ``[n]`` nominal held-out window errors.
      E_after: ``[K, n]`` each candidate's held-out window errors.

    Returns:
      ``(p_raw [K], p_adjusted [K])``.
    """
    Lr = _log_ratios(e_before, E_after)
    K, n = Lr.shape
    if n == 0 or K == 0:
        return np.ones(K), np.ones(K)
    t_obs = Lr.sum(1)
    if n <= 16:
        S = 1.0 - 2.0 * ((np.arange(2 ** n)[:, None] >> np.arange(n)[None, :]) & 1)
        total, extra = S.shape[0], 0
    else:
        rng = np.random.default_rng(seed)
        S = rng.choice([-1.0, 1.0], size=(n_perm, n))
        total, extra = n_perm + 1, 1  # the identity flip, counted once
    order = np.argsort(-t_obs, kind="stable")  # step-down: the j-th largest competes with those below it
    ge_raw = np.zeros(K)
    ge_max = np.zeros(K)
    tol = 1e-9 * np.maximum(np.abs(Lr).sum(1), 1e-300)  # ties with the observed value count
    thr = (t_obs - tol)[order]
    for a in range(0, S.shape[0], 4096):
        T = S[a:a + 4096] @ Lr.T  # [B, K]
        ge_raw += np.sum(T >= (t_obs - tol)[None, :], 0)
        # suffix maxima over the ordered candidates: max_{i >= j} T*_{order[i]}
        smax = np.maximum.accumulate(T[:, order][:, ::-1], axis=1)[:, ::-1]
        ge_max[order] += np.sum(smax >= thr[None, :], 0)
    p_raw = (ge_raw + extra) / total
    p_step = (ge_max + extra) / total
    # monotone in the step-down order, and never below the raw p-value
    p_step[order] = np.maximum.accumulate(p_step[order])
    return p_raw, np.maximum(p_step, p_raw)


def signflip_pvalue(e_before, e_after, **kw) -> float:
    """One-sided sign-flip p-value of ``sum log(e_before / e_after) > 0`` (:func:`maxt_pvalues`, K = 1)."""
    return float(maxt_pvalues(e_before, np.asarray(e_after, float)[None, :], **kw)[0][0])


#: rotor inertias of the backlash scan, fractions of its box (0.25, 0.5, 0.75: about 0.05, 0.1 and 0.15
#: of the dof's inertia on the prior [0.001, 0.2])
BACKLASH_SCAN_ROTORS = (0.25, 0.5, 0.75)


def initial_points(layout, effect: str, idx, scales: dict, *, backlash_scan: int = 0) -> list:
    """Grid of starting points in ``s`` for one effect (the neutral point is always tried).

    ``backlash_scan`` (backlash only): also one actuator's gap at a time, the others closed, at
    ``k`` evenly spaced values in (0, 0.6] of its box, at each rotor of
    :data:`BACKLASH_SCAN_ROTORS`: ``3 n k`` more starts for ``n`` actuators, with ``k =
    backlash_scan`` for up to two actuators and ``max(1, 2 backlash_scan // n)`` beyond. The
    training cost is piecewise constant in a gap, with jumps where a window's impact changes
    branch (arm-35-005: one window carries 9 of a cost of 11 and drops to 0.2 inside a funnel
    about 0.008 rad wide, whose place moves with the rotor inertia), so its derivative is zero and
    the descent cannot move the gap; the starts must land in the funnel
    (``benchmarks/results/gap_backlash_scan/``). A start costs one prediction of the training
    windows (0.024 s on the benchmark arm).
    """
    lo, hi = layout.lo[idx], layout.hi[idx]
    neu = np.clip((layout.neutral[idx] - lo) / np.maximum(hi - lo, 1e-300), 0, 1)
    pts = [neu]

    def at(frac):
        return np.clip((frac - lo) / np.maximum(hi - lo, 1e-300), 0, 1)

    if effect == "joint_coulomb_friction":
        # fractions of the RMS force scale: the box reaches the peak force, which noise and single
        # large excursions inflate, so starts at its fractions would sit far above typical friction
        s0 = layout.slices[effect].start
        rms = np.maximum(np.asarray(scales["tau"], float), 1e-3)[np.asarray(layout.sizes["dof_sel"], int)]
        ref = rms[np.asarray(idx, int) - s0]
        pts += [at(f * ref) for f in (0.05, 0.2, 0.5, 1.0)]  # at() clips to the box
    elif effect == "actuator_delay":
        pts += [np.array([f]) for f in (0.15, 0.4, 0.8)]
    elif effect == "actuator_saturation":
        pts += [np.full(len(idx), f) for f in (0.85, 0.6, 0.35, 0.1)]
        # one motor saturating while the others do not (arm-3-009: a common limit stayed at "none",
        # the gradient of an unsaturated limit being zero); up to 6 actuators, to bound the cost
        if 1 < len(idx) <= 6:
            for a in range(len(idx)):
                for f in (0.6, 0.35, 0.1):
                    s = neu.copy()
                    s[a] = f
                    pts.append(s)
    elif effect == "backlash":
        # the cost is multimodal in the gap (an impact a step early or late): a grid over the gap,
        # at a light and a heavy rotor (0.02 and 0.1 of the dof's inertia; the prior is [0.001, 0.2])
        n = len(idx) // 2
        for fj in (None, 0.5):
            for f in (0.05, 0.15, 0.3, 0.5):
                s = neu.copy()
                s[:n] = f
                if fj is not None:
                    s[n:] = fj
                pts.append(s)
        if backlash_scan > 0:
            closed = neu.copy()
            closed[:n] = 0.0
            # at most what two actuators get: a quadruped's 12 would otherwise add 36 backlash_scan starts
            k = max(1, int(backlash_scan) * 2 // max(n, 2))
            for a in range(n):
                for fj in BACKLASH_SCAN_ROTORS:
                    for f in np.linspace(0.6, 0.0, k, endpoint=False)[::-1]:
                        s = closed.copy()
                        s[a] = f
                        s[n:] = fj
                        pts.append(s)
    elif effect == "ground_friction":
        pts += [at(np.array([0.5])), at(np.array([2.0]))]
    return pts


def unidentified_covariance(A, rcond: float = PINV_RCOND) -> np.ndarray:
    r"""Covariance ``[p, p]`` (box-normalized coordinates) of the directions the data do not determine.

    The pseudo-inverse in the sandwich :math:`A^{+} G A^{+}` drops every eigendirection
    :math:`v_k` of :math:`A = J^\top J` with :math:`\lambda_k \le` ``rcond`` :math:`\lambda_{max}`
    and so reports *zero* variance along it, though nothing is known there. Each such direction
    gets the variance of a uniform over the box instead, :math:`\sum_k v_k v_k^\top / 12`. A
    parameter that lies mostly along such a direction then gets a box-wide sd (and the "weakly
    identifiable" warning), not a falsely tight one. The arm's ``com_offset[link1.y]`` is such a
    ridge: in the arm's horizontal plane link 1's COM acts only through its inertia about joint 1,
    :math:`m (x^2 + y^2)`, so :math:`x` and :math:`y` trade along a circle; the sandwich gave it sd 2.7e-5 m, and its value
    moved by 57 of those sds between the halves of the stability test (arm-36-018).
    Zero columns (inert parameters) are null directions too; their sd is set to inf anyway.
    """
    A = np.asarray(A, float)
    if A.size == 0:
        return np.zeros_like(A)
    ev, V = np.linalg.eigh(A)
    null = ev <= rcond * max(float(ev.max()), 0.0)
    Vn = V[:, null]
    return Vn @ Vn.T / 12.0


def simex_step_ok(cost: float, cost_new: float, g, A, d, *, factor: float = 2.0, slack: float = 1e-3):
    r"""Whether a correction step ``d`` [p] from a least-squares optimum is inside the region where the
    cost :math:`c = r^\top r` is locally quadratic: the rise :math:`c(s + d) - c(s)` is at most
    ``factor`` × the Gauss–Newton prediction :math:`2 g^\top d + d^\top A d` (``g = Jᵀr``,
    ``A = JᵀJ`` at ``s``) plus ``slack`` × ``cost``. Returns ``(ok, predicted_rise)``."""
    d = np.asarray(d, float)
    rise = max(float(2.0 * np.asarray(g, float) @ d + d @ np.asarray(A, float) @ d), 0.0)
    return bool(cost_new <= cost + factor * rise + slack * cost), rise


def rotor_gap_pairs(layout, idx) -> list[tuple[int, int]]:
    """``(j, k)`` positions in ``idx`` of each backlash rotor inertia ``j`` and its own gap ``k``.

    The simulator takes the nominal path where a gap is 0 (``simulate.py``: ``active = gap > 0``), so
    there the rotor's Jacobian column is exactly zero: a finite difference of it is two evaluations
    that return the same residuals."""
    pos = {layout.names[i]: j for j, i in enumerate(np.asarray(idx, int))}
    return [(j, pos[n.replace(".rotor_inertia]", ".gap]")]) for n, j in pos.items()
            if n.startswith("backlash[") and n.endswith(".rotor_inertia]") and n.replace(".rotor_inertia]", ".gap]") in pos]


def fit_candidate(plant, layout, name, effects, idx, w, sig, cfg: FitConfig, *, theta_base=None,
                  starts=None, x0_noise=None, simex_draws: int = 3, seed: int = 0) -> FitResult:
    """Fit the entries ``idx`` of θ on windows ``w`` (see module docstring)."""
    t_start = time.time()
    idx = np.asarray(idx, int)
    base = layout.neutral.copy() if theta_base is None else np.array(theta_base, float)
    width = layout.hi[idx] - layout.lo[idx]
    p = len(idx)
    warnings = []

    def cost_of(s):
        r = _residuals(plant, _to_theta(layout, idx, base, s), w, sig)
        c = float(np.sum(r * r))
        return c if math.isfinite(c) else math.inf

    if starts is None:
        starts = [np.clip((base[idx] - layout.lo[idx]) / np.maximum(width, 1e-300), 0, 1)]
    costs = [cost_of(s0) for s0 in starts]
    c0 = costs[0]
    fd_cols_total = 0
    a_vec = base.copy()
    a_vec[idx] = layout.lo[idx]
    Cmat = np.zeros((layout.P, p))
    Cmat[idx, np.arange(p)] = width
    J = r = None
    shut = rotor_gap_pairs(layout, idx)

    def jacobian(s, w=w):
        nonlocal fd_cols_total
        if cfg.gradient == "jacfwd":
            r, J = plant.residual_jac(a_vec, Cmat, s, w, sig)
            r = r.reshape(-1)
            J = J.reshape(r.size, p)
            bad = ~np.all(np.isfinite(J), 0) | (np.max(np.abs(J), 0) <= 1e-12 * max(1.0, float(np.max(np.abs(r)))))
            step = cfg.fd_step
        else:
            r = _residuals(plant, _to_theta(layout, idx, base, s), w, sig).reshape(-1)
            J = np.zeros((r.size, p))
            bad = np.ones(p, bool)
            step = cfg.fd_step_smooth
        tiny = 1e-12 * max(1.0, float(np.max(np.abs(r))))
        for j, k in shut:  # a rotor behind a shut gap: its column is exactly zero, no difference needed
            if layout.lo[idx[k]] + width[k] * s[k] <= 0.0 and bad[j]:
                J[:, j] = 0.0
                bad[j] = False
        for j in np.flatnonzero(bad):
            # small step first in "fd" mode; a wide (smoothing) step where that sees nothing
            for hs in ((step, cfg.fd_step) if cfg.gradient == "fd" else (cfg.fd_step,)):
                sp, sm = s.copy(), s.copy()
                sp[j] = min(1.0, s[j] + hs)
                sm[j] = max(0.0, s[j] - hs)
                if sp[j] - sm[j] <= 0:
                    J[:, j] = 0.0
                    break
                rp = _residuals(plant, _to_theta(layout, idx, base, sp), w, sig).reshape(-1)
                rm = _residuals(plant, _to_theta(layout, idx, base, sm), w, sig).reshape(-1)
                J[:, j] = np.nan_to_num((rp - rm) / (sp[j] - sm[j]))
                if hs == cfg.fd_step:
                    fd_cols_total += 1
                if np.max(np.abs(J[:, j])) > tiny:
                    break
        return r, J

    # The Jacobian at the optimum is needed up to three times (the LM loop's last, rejected step;
    # the SIMEX base point; the covariance): evaluate it once per point. On rc_car one evaluation
    # costs 2-10 s. The memo holds the training windows' Jacobian only, never a SIMEX draw's.
    memo = {"s": None}

    def jacobian_at(s):
        if memo["s"] is None or not np.array_equal(memo["s"], s):
            memo["r"], memo["J"] = jacobian(s)
            memo["s"] = np.array(s, float)
        return memo["r"], memo["J"]

    def descend(s, cost):
        """Levenberg–Marquardt from ``s`` (cost ``cost``) -> ``(s, cost, iterations, status)``."""
        lam, it = 1e-3, 0
        if p == 0:
            return s, cost, 1, "no_parameters"
        for it in range(1, cfg.max_iter + 1):
            r, J = jacobian_at(s)
            g = J.T @ r
            A = J.T @ J
            dA = np.diag(A).copy()
            # Marquardt scaling with a floor: a parameter whose column is (nearly) zero at s, such as a COM
            # offset across a link whose effect is second order there (arm-31-009: link1.y, A_jj ~ 5e-21),
            # would otherwise be damped by its own A_jj and take a box-wide step at every λ, so that
            # no step is ever accepted and the fit stops at its start
            dA = np.maximum(dA, max(float(dA.max()), 1.0) * 1e-9)
            accepted = False
            for _ in range(8):
                try:
                    step = -np.linalg.solve(A + lam * np.diag(dA), g)
                except np.linalg.LinAlgError:
                    step = -np.linalg.lstsq(A + lam * np.diag(dA), g, rcond=None)[0]
                s_new = np.clip(s + step, 0.0, 1.0)
                c_new = cost_of(s_new)
                if c_new < cost:
                    accepted = True
                    break
                lam *= 8.0
            if not accepted:
                return s, cost, it, "converged"
            dec = (cost - c_new) / max(cost, 1e-300)
            s, cost = s_new, c_new
            lam = max(lam / 4.0, 1e-9)
            if dec < cfg.rtol:
                return s, cost, it, "converged"
        return s, cost, it, "max_iter"

    # a nonsmooth cost (backlash impacts) can hold the descent near the start of lowest cost while
    # another start descends lower (arm-29-016): with refine_starts > 1 several starts are descended
    order = np.argsort(costs, kind="stable")[:max(1, int(cfg.refine_starts))]
    runs = [descend(np.array(starts[k], float), float(costs[k])) for k in order]
    s, cost, it, status = min(runs, key=lambda run: run[1])  # the first of equal costs: the lowest start
    # errors-in-variables correction (SIMEX, one Gauss-Newton step per draw; see module docstring)
    simex = None
    if x0_noise is not None and p and simex_draws > 0:
        oq, nq_, ov, nv_ = x0_noise
        rng = np.random.default_rng(seed)
        r0, J0 = jacobian_at(s)
        A0 = J0.T @ J0
        reg = 1e-12 * np.eye(p) * max(np.trace(A0), 1e-300)
        step0 = -np.linalg.lstsq(A0 + reg, J0.T @ r0, rcond=None)[0]  # what is left of the convergence
        steps = []
        for _ in range(simex_draws):
            q0 = np.array(w.qpos0, float)
            v0 = np.array(w.qvel0, float)
            q0[:, oq] += rng.standard_normal((w.n, len(oq))) * nq_
            v0[:, ov] += rng.standard_normal((w.n, len(ov))) * nv_
            rp, Jp = jacobian(s, w._replace(qpos0=q0, qvel0=v0))
            A = Jp.T @ Jp
            steps.append(-np.linalg.lstsq(A + reg, Jp.T @ rp, rcond=None)[0] - step0)
        steps = np.array(steps)
        bias = steps.mean(0)
        s_corr = np.clip(s - bias, 0.0, 1.0)
        simex = {"bias": bias * width, "sd": steps.std(0, ddof=1) / math.sqrt(simex_draws) * width
                 if simex_draws > 1 else np.zeros(p), "applied": True}
        # The correction is a first-order step, valid where the cost is locally quadratic. Where it
        # is not (backlash impacts, a saturation edge), a small step can wreck the fit: arm-12-014's
        # backlash went from 10.4 to 34.1, above the neutral 33.9. Keep the uncorrected optimum when
        # the cost rises by more than twice the Gauss-Newton model's prediction (+ 0.1 % slack).
        c_corr = cost_of(s_corr)
        ok, rise_pred = simex_step_ok(cost, c_corr, J0.T @ r0, A0, s_corr - s)
        if ok:
            s, cost = s_corr, c_corr
        else:
            simex["applied"] = False
            warnings.append(f"errors-in-variables correction not applied: the cost rose {c_corr - cost:.3g} where its "
                            f"local quadratic model predicts {rise_pred:.3g} (a nonsmooth cost)")
    # uncertainty at the optimum
    theta = _to_theta(layout, idx, base, s)
    sd = np.full(p, np.inf)
    cond = math.inf
    inert = np.zeros(p, bool)
    if p:
        r, J = jacobian_at(s)
        A = J.T @ J
        N, Wn, ny = w.y.shape
        Jw = J.reshape(N, Wn * ny, p)
        rw = r.reshape(N, Wn * ny)
        gw = np.einsum("nkp,nk->np", Jw, rw)
        ev = np.linalg.eigvalsh(A) if p else np.zeros(0)
        # Python floats: a singular JᵀJ (eigenvalue <= 0) divides by 1e-300 and gives inf, where a
        # NumPy scalar would warn "overflow encountered in scalar divide"
        cond = float(ev.max()) / max(float(ev.min()), 1e-300) if ev.size and ev.max() > 0 else math.inf
        Ainv = np.linalg.pinv(A, rcond=PINV_RCOND)
        nw = int(np.sum(w.weight > 0))
        # CR1 small-sample factor N/(N-p) for the window-clustered sandwich
        cov = Ainv @ (gw.T @ gw) @ Ainv * (nw / max(nw - p, 1))
        if nw < 2 * p + 2:  # too few clusters for the sandwich: classical GN covariance
            dof = max(r.size - p, 1)
            cov = float(r @ r) / dof * Ainv
        cov = cov + unidentified_covariance(A, PINV_RCOND)
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0)) * width
        if simex is not None:  # the correction's own Monte-Carlo error and half its size as model doubt
            sd = np.sqrt(sd ** 2 + simex["sd"] ** 2 + (0.5 * simex["bias"]) ** 2)
        # no effect: an all-zero column, or one so small next to the others (in prior-scaled
        # coordinates) that the pseudo-inverse truncates it and would report a zero variance
        cn = np.linalg.norm(J, axis=0)
        zero = (cn == 0) | (cn <= 1e-6 * cn.max())
        inert = zero
        sd[zero] = np.inf
        for j in np.flatnonzero(zero):
            warnings.append(f"{layout.names[idx[j]]} {INERT_WARNING} (not identifiable)")
        if cond > 1e8:
            warnings.append(f"ill-conditioned fit (cond(JᵀJ) = {cond:.2g}): parameters trade off against each other")
        wide = [layout.names[idx[j]] for j in range(p) if np.isfinite(sd[j]) and 1.96 * sd[j] > 0.5 * width[j]]
        if wide:
            warnings.append(f"95% interval wider than half the prior range for {wide}: weakly identifiable")
        at_b = [layout.names[idx[j]] for j in range(p) if s[j] <= 1e-9 or s[j] >= 1 - 1e-9]
        if at_b:
            warnings.append(f"at a prior bound: {at_b} (interval is one-sided / approximate)")
    tv = theta[idx]
    from scipy import stats
    zq = float(stats.t.ppf(0.975, max(int(np.sum(w.weight > 0)) - p, 1)))  # t quantile, clusters - p dof
    if simex is not None:
        warnings_simex = {"bias_removed": (simex["bias"] if simex["applied"] else 0 * simex["bias"]).tolist(),
                          "bias_estimated": simex["bias"].tolist(), "mc_sd": simex["sd"].tolist(),
                          "applied": simex["applied"]}
    else:
        warnings_simex = None
    return FitResult(name=name, effects=tuple(effects), idx=idx, theta=theta, s=s, cost_start=float(c0),
                     cost=float(cost), n_iter=it, status=status, sd=sd, ci_lo=tv - zq * sd, ci_hi=tv + zq * sd,
                     cond=cond, warnings=warnings, fd_columns=fd_cols_total, time_s=time.time() - t_start,
                     n_windows=int(np.sum(w.weight > 0)), simex=warnings_simex, inert=inert)
