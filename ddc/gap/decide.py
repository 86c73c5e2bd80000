r"""The decision of :func:`ddc.gap.diagnose.diagnose`: which candidate, if any, explains the
held-out gap.

Pure in the candidates' held-out window errors (no simulator), so that
:func:`ddc.gap.diagnose.redecide` re-derives an answer from a written diagnosis.

Decision rules (all documented in ``diagnosis.json["decision"]``)
-----------------------------------------------------------------
* A candidate is *significant* when its held-out improvement passes a one-sided sign-flip test
  of the summed log window-error ratio, adjusted over the family of physical candidates (all
  fitted singles and pairs) by the step-down max-T procedure (``ddc.gap.fit.maxt_pvalues``) at
  ``alpha``; the black box is tested on its own (it answers whether the gap is explainable at all,
  and its large per-window swings would otherwise dominate the family's null maximum);
  its shrink is at least ``min_shrink`` and its absolute gain ``gap_before − gap_after`` is at
  least ``min_gain_floor`` noise floors. ``external_disturbance`` is tested by its F-test (below),
  Bonferroni-corrected by the family size, and needs a shrink of ``disturbance_min_shrink`` (0.9):
  its pulses are fitted on the very windows they explain, so a push must explain its gap nearly
  whole. A persistent effect that only crosses the event threshold at a few moments (Stribeck
  friction at some reversals) gave pulses 57–63 % shrink; the benchmark's pushes gave ≥ 98 %.
  A shrink of ``disturbance_clean_shrink`` (0.8) is enough when the pulses also leave every
  held-out window below ``localized_ratio`` (10) noise floors: pulses standing in for a persistent
  effect (saturations, Stribeck bursts, a car's ground friction) left 9.5–3200 floors in their
  worst window over seeds 0–4, the benchmark's named pushes at most 5.4; a weak push whose gap is
  only ~14 floors (pendulum-4-007, 87.9 %, worst window 3.3) cannot reach 90 % against the noise.
  Max-T replaced Bonferroni over the family: effects that act in a few windows (saturation,
  pushes) had exact p ≈ 3e-3, which can never pass 0.01/12, although their fits removed
  95–99.7 % of the held-out gap.
* Candidates are ranked by ``shrink − complexity_penalty × k`` (an effect must buy
  ``complexity_penalty`` of held-out shrink per free parameter), with ``k = n_effective``, the
  parameters that change the predictions (``complexity_effective``, default). A parameter whose
  Jacobian column is zero cannot fit anything, so it is no degree of freedom: the COM offset of a
  cart that only translates, or along a hinge axis. Counting them (``n_params``, the rule before)
  charged the cartpole's COM offset six parameters for its two, and named the one-parameter
  look-alikes of a pole COM offset (sensor or actuator bias) although the truth explained more of
  the held-out gap (cartpole-16-000: 99.1 % against 97.5 %).
* Pairs: when the best single shrink is below ``pair_threshold`` and the gap is above
  ``unexplained_floor_ratio`` noise floors, the pairs of the ``pair_top`` best singles with a shrink
  of at least ``min_shrink / 2`` are fitted (from the singles' optima); a pair is kept only if it beats its better
  member significantly (sign-flip test at ``alpha / n_pairs``) by at least ``min_pair_gain`` of shrink.
* ``best_effect = "none"`` when nothing (physical or black box) is significant and the nominal
  held-out gap is below ``unexplained_floor_ratio`` noise floors; ``"unexplained"`` when the black
  box is significant and the best physical shrink is below ``unexplained_ratio`` × the black box
  shrink (or nothing physical is significant), or when nothing is significant although the gap is
  above ``unexplained_floor_ratio`` noise floors.
* Regime stability: see ``ddc.gap.stability``.
* Law shape: see ``ddc.gap.shape``. A viscous-damping answer whose carrying joint's implied force
  grows as :math:`\dot q|\dot q|` (a dissipative quadratic term at ``shape_z`` standard errors) is
  ``"unexplained"``: the look-alike of a quadratic drag. Checked after the stability rule.
* Adequacy: a candidate's ``residual_ratio`` is its median held-out window error over the noise
  floor (1: explained down to the noise). When the best single leaves more than
  ``adequacy_ratio`` (5) noise floors, pairs are tried even above ``pair_threshold``, and a pair
  may also beat its better member by cutting the member's median residual by
  ``min_pair_residual_gain``. An answer still above ``adequacy_ratio`` whose fit lies within
  ``bound_tol`` of a prior-box edge other than neutral is ``"unexplained"``: the library effect
  was stretched to the edge of its physical range to mimic something else (on the benchmark arm,
  joint springs and cogging fitted as armature at twice the joint's own inertia, leaving 13–74
  noise floors; every correctly named single of seeds 0 and 1 left at most 1.6). Above
  ``inadequate_ratio`` (5, the same as ``adequacy_ratio``) an answer is ``"unexplained"``
  wherever its fit lies: the effect removes part of the gap, but what stays is far above the
  noise, so the library lacks the law that leaves it. Over seeds 0–4 (all five systems) every
  correctly named single left at most 1.6 floors, while the not-in-library effects named as
  something inside their range left 9.8–109 (a joint spring as COM offset at 109, cogging as
  armature at 9.8 and 13.8, Stribeck friction as Coulomb at 13.8, a spring as actuator bias at
  17.9). ``decision["partial"]`` keeps the candidate, its shrink and its ratio. Between
  ``adequacy_ratio`` and a larger ``inadequate_ratio`` the answer is named with a "partial"
  caution instead. On hardware logs, whose noise floor counts only the sensor noise, almost every
  answer is then ``"unexplained"``: read ``partial`` and the ranking there. With
  ``adequacy_fallback``, a top-scored candidate above ``adequacy_ratio`` gives way to the best-scored
  significant candidate at or below it, if there is one, before any of these checks: a candidate
  that explains the held-out windows down to the noise is named instead of "unexplained" because
  another one scores higher (spot-39-012: a trunk COM offset at 0.41 floors lost the score to
  Coulomb friction at 11.5 by 0.005, the complexity penalty, and the answer was "unexplained").
  ``decision["adequacy_fallback"]`` records the candidate passed over. On by default: redecided
  over the 1946 stored benchmark diagnoses it changes 11 answers, all toward the truth (that
  single, and ten doubles named by both or one of their effects instead of "unexplained"), and no
  gap-free or not-in-library case (``docs/gap.md``, step 8).
* Alternatives: a named answer lists the candidates of its kind (singles or pairs) with at least
  ``min_shrink`` that it does not beat on the held-out windows (one-sided sign-flip p of its
  window errors against theirs ≥ ``alternative_alpha``, 0.05), in ``decision["alternatives"]`` and
  the reason: exact aliases (a pendulum's motor gain and bob mass, a cart's slider armature and
  mass) and near-aliases on the logs at hand. The answer stays the best-scoring one.
* Localized evidence (only when no candidate passes the family test): a sign-flip test over
  ``n`` held-out windows cannot give :math:`p < 2^{-k}` when the gap lives in ``k`` of them
  (a saturation reached a few times, a car's drift events), whatever happens there. Such a gap
  is still held-out evidence when it is gross: the nominal model leaves at least
  ``localized_min_windows`` (1) held-out windows above ``localized_ratio`` (10) noise floors —
  above every window of the benchmark's gap-free cases (at most 8.3, pendulum-2-013) — and a single
  candidate brings *every* held-out window below ``localized_ratio`` floors (it explains the
  gross windows), with the usual ``min_shrink`` and noise-floor gain, and does not make the other
  (quiet) windows worse: the one-sided sign-flip test of "the quiet windows' errors grew" stays
  at ``p >= localized_alpha`` (0.05). The quiet windows are tested on their own because the
  gross ones carry the evidence: a test over all windows (the rule before ``localized_min_windows``
  became 1) needs ``k >= 5`` gross windows to reach 0.05 at all, and failed a car's one drift event
  explained from 51 to 3.8 floors (rc_car-3-019, p = 0.14) and a cart's two saturation windows
  explained from 75 to 0.8 floors (cartpole-5-007, p = 0.065). It must be the only candidate
  that does: when several explain the gross windows (a failed backlash fit on seed-2 arm left
  armature, COM offset and gain all below 6 floors), those windows do not tell them apart and
  nothing is named by this rule. The answer is marked ``evidence: "localized"`` in the ranking
  and the reason; the adequacy and stability checks then apply as to any answer. Pairs and
  ``external_disturbance`` (its own F-test) do not enter.
* Focused test (only when the verdict would otherwise be ``"none"``): the scalar gap averages
  over every measured coordinate, so an effect that shows in a few of many (a car's one servo
  gain in ``qpos:steer_fl`` among 25 coordinates, rc_car-6-019: 5.2x there, 1.22x the noise floor
  summed) is diluted below the noise. The *training* split picks the coordinates: with
  :math:`g_d` the nominal training error of coordinate ``d`` and :math:`f_d` its noise floor
  (both normalized by the signal std), the weights are
  :math:`u_d = \max(g_d / f_d - \rho, 0) / f_d` (``rho = focus_min_ratio``, 2), and the focused
  held-out window error is :math:`e^F_n = \sum_d u_d c_{nd} ed_{nd} / \sum_d u_d c_{nd}`
  (``ed`` the window's mean error of that coordinate, ``c`` its sample count), with floor
  :math:`F = \sum_d u_d f_d / \sum_d u_d`. The weights never see the held-out windows, so the
  test on them stays exact: the same max-T family test over the fitted singles at
  ``focus_alpha`` (0.005; with ``alpha`` the family-wise error of the two routes is at most
  ``alpha + focus_alpha``), focused shrink ``>= min_shrink``, focused gain ``>= min_gain_floor``
  focused floors, and no worse over all coordinates (scalar shrink ``>= 0``). The best focused
  score names the answer (``evidence: "focused"``); the adequacy checks then use its focused
  residual ratio, and the stability check applies as to any answer. No coordinate above
  ``rho`` floors on the training split: no focused test. ``external_disturbance`` and pairs do
  not enter. **On by default** (``focus_alpha = 0.005``) since ``ba6a910``. It was
  off from rc_car seed 7, where the test as first written named viscous damping in a gap-free case
  (rc_car-7-008: two coordinates 3.6 focused floors above the nominal, explained 61 %, p < 1e-4)
  and actuator gain for a Stribeck friction (rc_car-7-003). The per-coordinate floor counted the
  noise, not the nominal model's own step error, which the steering coordinates carry and an
  effect can absorb; the numerics floor (``numerics_dims``, added to that floor) removed those
  false attributions. Re-derived over the 1710 stored diagnoses of seeds 8–34 (pendulum, cartpole,
  arm) and of the car seeds 7, 15, 22–24 and 34, all written after that floor existed, it
  changes six answers, none of them into a false attribution: three misses become right
  (cartpole-9-000, rc_car-15-007 and rc_car-34-005), one "none" for a cogging torque becomes
  "unexplained", and two missed car payloads stay misses, named armature instead of "none"
  (``benchmarks/results/gap_focus_default/``).
  ``focus_alpha = 0`` turns it off.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ddc.gap.fit import INERT_WARNING, maxt_pvalues, signflip_pvalue
from ddc.gap.shape import SHAPE_CHECKED, shape_mismatch
from ddc.gap.stability import drift_text, drifted, drifts

if TYPE_CHECKING:  # annotations only: diagnose imports this module
    from ddc.gap.diagnose import DiagnoseConfig


def n_effective(r: dict) -> int:
    """Parameters of a ranking entry that change the predictions: ``n_effective`` where the entry
    has it, else ``n_params`` less its "has no effect on the predictions" warnings (diagnoses
    written before ``n_effective`` was stored give the same count)."""
    if r.get("n_effective") is not None:
        return int(r["n_effective"])
    return int(r["n_params"]) - sum(INERT_WARNING in w for w in r.get("warnings") or ())


def score_of(r: dict, cfg: DiagnoseConfig, shrink: float | None = None) -> float:
    """Ranking score ``shrink − complexity_penalty × k`` with ``k = n_effective`` (or ``n_params``
    when ``cfg.complexity_effective`` is off); ``shrink`` overrides the entry's (the focused test)."""
    k = n_effective(r) if cfg.complexity_effective else int(r["n_params"])
    return float((r["shrink"] if shrink is None else shrink) - cfg.complexity_penalty * k)


def decision_rules(cfg: DiagnoseConfig, n_family: int, n_tests: int, n_pairs: int) -> dict:
    """The decision rules in words, as ``diagnosis.json["decision"]["rules"]`` records them."""
    return {
        "significant": f"one-sided sign-flip test of the summed log held-out window-error ratio, "
                       f"step-down max-T adjusted over the {n_family} physical candidates (singles, pairs); "
                       f"the black box by its own sign-flip test; "
                       f"p_adjusted < {cfg.alpha}; external_disturbance: F-test x {n_tests} (Bonferroni) "
                       f"and shrink >= {cfg.disturbance_min_shrink} (>= {cfg.disturbance_clean_shrink} if every "
                       f"held-out window ends below {cfg.localized_ratio:g} noise floors); "
                       f"shrink >= {cfg.min_shrink}, gain >= {cfg.min_gain_floor} x noise floor",
        "score": f"shrink - {cfg.complexity_penalty} x " + ("n_effective (parameters that change the predictions)"
                                                          if cfg.complexity_effective else "n_params"),
        "pairs": f"tried when best single shrink < {cfg.pair_threshold} or its residual_ratio > "
                 f"{cfg.adequacy_ratio:g}; kept if significant, better "
                 f"than the better member (sign-flip p < {cfg.alpha}/{n_pairs}) and by >= "
                 f"{cfg.min_pair_gain} of shrink or {cfg.min_pair_residual_gain} of median residual",
        "unexplained": f"black box significant and best physical shrink < {cfg.unexplained_ratio} x "
                       f"black-box shrink; or nothing significant with gap > "
                       f"{cfg.unexplained_floor_ratio} x noise floor",
        "none": "nothing significant and gap below that",
        "focused": (f"only where the answer would be 'none': coordinates whose training-split nominal error "
                    f"exceeds {cfg.focus_min_ratio:g} x their noise floor, weighted by the excess; max-T "
                    f"family test of the singles on those coordinates' held-out errors at "
                    f"{cfg.focus_alpha}, focused shrink >= {cfg.min_shrink}, gain >= {cfg.min_gain_floor} x "
                    f"focused floor, scalar shrink >= 0" if cfg.focus_alpha > 0 else "off"),
        "alternatives": (f"a named answer lists the candidates of its kind with shrink >= {cfg.min_shrink} that it "
                         f"does not beat on the held-out windows (sign-flip p >= {cfg.alternative_alpha})"),
        "localized": (f"only when nothing passes the family test: >= {cfg.localized_min_windows} "
                      f"held-out windows above {cfg.localized_ratio:g} noise floors before, every "
                      f"held-out window below it after, the quiet windows not worse (sign-flip p >= {cfg.localized_alpha}), "
                      f"shrink and gain as above, the only single that passes" if cfg.localized_ratio > 0 else "off"),
        "adequacy": (f"residual_ratio = median held-out window error / noise floor; above "
                     f"{cfg.adequacy_ratio:g} the best single does not explain the gap down to the noise "
                     f"(pairs are tried; a pair may also win by cutting the median residual of its better "
                     f"member by >= {cfg.min_pair_residual_gain}); an answer above it whose fit lies within "
                     f"{cfg.bound_tol} of a prior-box edge other than neutral is 'unexplained' "
                     f"(a stretched look-alike), otherwise a 'partial' caution"
                     + (f"; an answer above {cfg.inadequate_ratio:g} is 'unexplained' wherever its fit lies "
                        f"(decision['partial'] keeps it)" if cfg.inadequate_ratio > 0 else "")
                     + (f"; a top candidate above {cfg.adequacy_ratio:g} gives way to the best-scored significant "
                        f"candidate at or below it (adequacy fallback)" if cfg.adequacy_fallback else "")),
        "stability": (f"the named single effect{' or pair' if cfg.stability_pairs else ''} refitted on the slow and "
                      f"the fast half of the training windows" + (" (and a joint or actuator effect on the low- and "
                                                                   "the high-position half)"
                                    if cfg.stability_position else "") +
                      f"; in sd-whitened coordinates a difference with chi2 p < "
                      f"{cfg.stability_alpha} and norm > {cfg.stability_rel} x the halves' mean "
                      f"deviation from neutral is a drift (parameters within {cfg.bound_tol} of a box edge and "
                      f"{cfg.stability_edge_sd:g} of their sds of it left out): "
                      f"{'answer unexplained' if cfg.stability_decides else 'a caution in the reason'}"
                      if cfg.stability_alpha > 0 else "off"),
        "shape": (f"a {' or '.join(SHAPE_CHECKED)} answer is 'unexplained' when a joint carrying >= "
                  f"{cfg.shape_min_weight:g} of its parameters' z^2 has, in its nominal implied force regressed on "
                  f"[1, s, s|s|, tanh(s/0.05)] of its speed, a quadratic term z <= -{cfg.shape_z:g} carrying >= "
                  f"{cfg.shape_min_share:g} of the speed-dependent force, or the unmodelled power regressed on "
                  f"[1, s^2, |s|^3] a cubic term z <= -{cfg.shape_z:g} carrying >= {cfg.shape_power_share:g} of it"
                  if cfg.shape_z > 0 else "off")}


def prior_box(lay) -> dict:
    """``{parameter name: (lo, hi, neutral)}`` of a layout, the form :func:`decide` reads."""
    return {n: (float(a), float(b), float(c)) for n, a, b, c in zip(lay.names, lay.lo, lay.hi, lay.neutral)}


def residual_ratio(e_after, floor: float) -> float:
    """Adequacy statistic: median held-out window error after a candidate over the noise floor.

    1 means the candidate explains the held-out windows down to the noise; the median keeps one
    diverging window (a saturation onset missed by a step) from condemning an answer that fits
    every other window.
    """
    e = np.asarray(e_after, float)
    return float(np.median(e) / max(floor, 1e-300)) if e.size else math.inf


def far_bound(r: dict, box: dict, tol: float) -> list:
    """Parameters of entry ``r`` fitted within ``tol`` (fraction of the prior box) of a box edge
    that is not the neutral value (more than 0.1 of the box from it: the edge at neutral means
    "no effect", e.g. zero armature; a clipped neutral such as a saturation at +inf sits on its edge).

    ``box``: name -> ``(lo, hi, neutral)``. Parameters without a finite standard deviation (no
    effect on the predictions) are skipped: their value says nothing about the data.
    """
    out = []
    for n, v in (r.get("params") or {}).items():
        sd = (r.get("params_sd") or {}).get(n)
        if n not in box or v is None or sd is None or not math.isfinite(sd):
            continue
        lo, hi, neu = box[n]
        w = hi - lo
        if not w > 0:
            continue
        pos = (v - lo) / w
        pos_n = min(max((neu - lo) / w, 0.0), 1.0)  # a neutral at ±inf (saturation) clips to its edge
        for b in (0.0, 1.0):
            if abs(b - pos_n) > 0.1 and abs(pos - b) <= tol:
                out.append(n)
    return out


def below_gross(e, floor: float, cfg: DiagnoseConfig) -> bool:
    """Every held-out window error in ``e`` ``[n]`` is finite and below ``cfg.localized_ratio``
    noise floors (no window left gross); False when the rule is off or ``e`` is empty."""
    e = np.asarray(e, float)
    return bool(cfg.localized_ratio > 0 and e.size > 0 and np.all(np.isfinite(e))
                and np.max(e) < cfg.localized_ratio * max(floor, 1e-300))


def localized_evidence(e0, singles, floor: float, cfg: DiagnoseConfig) -> tuple[dict | None, list]:
    """The localized-evidence rule (module docstring): the one single that brings every held-out
    window below ``cfg.localized_ratio`` noise floors where the nominal model leaves at least
    ``cfg.localized_min_windows`` above it, without making the quiet windows worse.

    Reads ``_e`` (``[n]`` held-out window errors), ``shrink``, ``gap_before``, ``gap_after`` of the
    entries. Returns ``(entry, passing)``: ``entry`` is ``None`` unless exactly one candidate
    passes (several passing means the gross windows do not tell the effects apart); ``passing``
    names those that pass. Sets ``localized = {k, max_before, max_after, p_quiet_worse}`` (in
    noise floors) on the entry returned.
    """
    if not cfg.localized_ratio > 0:
        return None, []
    e0 = np.asarray(e0, float)
    thr = cfg.localized_ratio * max(floor, 1e-300)
    gross = e0 > thr
    if int(gross.sum()) < max(cfg.localized_min_windows, 1):
        return None, []
    quiet = ~gross
    ok = []
    for r in singles:
        if (r["effect"] == "external_disturbance" or r.get("diverged")
                or np.shape(r["_e"]) != e0.shape):
            continue
        e = np.asarray(r["_e"], float)
        if not (below_gross(e, floor, cfg) and r["shrink"] >= cfg.min_shrink
                and (r["gap_before"] - r["gap_after"]) >= cfg.min_gain_floor * floor):
            continue
        # "the quiet windows got worse" as the one-sided alternative: log(e / e0) summed > 0
        p_worse = signflip_pvalue(e[quiet], e0[quiet], seed=cfg.seed) if quiet.any() else 1.0
        if p_worse >= cfg.localized_alpha:
            ok.append((r, p_worse))
    if len(ok) != 1:  # none, or several effects explain the gross windows: the windows do not single one out
        return None, [r["effect"] for r, _ in ok]
    best, p_worse = ok[0]
    f = max(floor, 1e-300)
    best["localized"] = {"k": int(gross.sum()), "max_before": float(e0.max() / f),
                         "max_after": float(np.max(best["_e"]) / f),
                         "p_quiet_worse": float(p_worse)}
    return best, [best["effect"]]


def focus_weights(train_gap_dims, floor_dims, min_ratio: float) -> np.ndarray:
    r"""Focused-test weights :math:`u_d = \max(g_d / f_d - \rho, 0) / f_d` ``[D]`` from the
    training-split nominal error per coordinate ``g`` ``[D]`` and the noise floor per coordinate
    ``f`` ``[D]`` (both normalized by the signal variance; module docstring). Zero where a
    coordinate's training gap is within ``rho`` of its floor, or where either is not finite."""
    g = np.asarray(train_gap_dims, float)
    f = np.maximum(np.asarray(floor_dims, float), 1e-300)
    with np.errstate(invalid="ignore", over="ignore"):
        u = np.maximum(g / f - min_ratio, 0.0) / f
    return np.where(np.isfinite(u), u, 0.0)


def focus_inputs(ed0, count, floor_dims, numerics_dims, train_gap_dims, dims, min_ratio: float, *,
                 numerics_corrected: bool = False) -> dict:
    """The ``focus`` argument of :func:`decide`, from the nominal per-coordinate held-out errors
    ``ed0 [N, D]`` and counts ``[N, D]``: the per-coordinate floor is the noise floor plus the
    nominal model's own discretization error (``numerics_dims``, 0 where not computed), and the
    weights come from the training gap (:func:`focus_weights`). With ``numerics_corrected``
    (``DiagnoseConfig.numerics_correct``) the targets no longer carry that error, so the floor is
    the noise's alone."""
    f = np.asarray(floor_dims, float) + (0.0 if numerics_corrected else np.asarray(numerics_dims, float))
    return {"ed0": np.asarray(ed0, float), "count": np.asarray(count, float), "dims": dims, "floor_dims": f,
            "u": focus_weights(train_gap_dims, f, min_ratio)}


def focused_errors(ed, u, count=None) -> np.ndarray:
    r"""Focused window errors :math:`e^F_n = \sum_d u_d c_{nd} ed_{nd} / \sum_d u_d c_{nd}` ``[N]``
    from per-coordinate window errors ``ed`` ``[N, D]``, weights ``u`` ``[D]`` and sample counts
    ``count`` ``[N, D]`` (all ones if omitted). Coordinates of zero weight do not enter (a NaN there
    does not propagate); a window with no weighted sample gets 0."""
    ed = np.asarray(ed, float)
    c = np.ones_like(ed) if count is None else np.asarray(count, float)
    w = np.asarray(u, float)[None, :] * c
    on = w > 0
    num = np.where(on, ed, 0.0) * w
    return num.sum(1) / np.maximum(w.sum(1), 1e-300)


def focused_evidence(singles, focus: dict, cfg: DiagnoseConfig) -> tuple[dict | None, dict]:
    """The focused test (module docstring) over the fitted singles' per-coordinate held-out errors.

    ``focus``: ``{ed0 [N, D], count [N, D], u [D], floor_dims [D], dims}``; entries carry ``_ed``
    ``[N, D]``. Sets ``focus = {shrink, gap_before, gap_after, floor, p_value, p_adjusted,
    residual_ratio, score, significant}`` and ``_eF`` on every entry tested, ``significant`` and
    ``evidence = "focused"`` on those that pass. Returns ``(best entry or None, summary)``.
    """
    u = np.asarray(focus["u"], float)
    dims = list(focus.get("dims") or range(len(u)))
    on = np.flatnonzero(u > 0)
    info = {"dims": [str(dims[i]) for i in on[np.argsort(-u[on])]],
            "weights": {str(dims[i]): float(u[i] / u.sum()) for i in on} if on.size else {},
            "alpha": cfg.focus_alpha, "min_ratio": cfg.focus_min_ratio, "n_family": 0}
    if not on.size:
        return None, info
    fl = np.asarray(focus["floor_dims"], float)
    F = float(np.sum(u * fl) / u.sum())
    e0F = focused_errors(focus["ed0"], u, focus.get("count"))
    g0 = float(e0F.mean()) if e0F.size else math.nan
    info.update(floor=F, gap_before=g0, gap_before_over_floor=g0 / max(F, 1e-300))
    views = []
    for r in singles:
        if r["effect"] == "external_disturbance" or r.get("diverged") or r.get("_ed") is None:
            continue
        eF = focused_errors(r["_ed"], u, focus.get("count"))
        if eF.shape == e0F.shape and np.all(np.isfinite(eF)):
            views.append((r, eF))
    info["n_family"] = len(views)
    if not views:
        return None, info
    p_raw, p_adj = maxt_pvalues(e0F, np.stack([v for _, v in views]), seed=cfg.seed)
    ok = []
    for (r, eF), pr, pa in zip(views, p_raw, p_adj):
        g1 = float(eF.mean())
        sh = 1 - g1 / max(g0, 1e-300)
        rec = {"shrink": float(sh), "gap_before": g0, "gap_after": g1, "floor": F, "p_value": float(pr),
               "p_adjusted": float(pa), "residual_ratio": residual_ratio(eF, F),
               "score": float(score_of(r, cfg, sh))}
        rec["significant"] = bool(pa < cfg.focus_alpha and sh >= cfg.min_shrink
                                  and (g0 - g1) >= cfg.min_gain_floor * F and r["shrink"] >= 0)
        r["focus"], r["_eF"] = rec, eF
        if rec["significant"]:
            r["significant"], r["evidence"] = True, "focused"
            ok.append(r)
    return max(ok, key=lambda r: r["focus"]["score"], default=None), info


def decide(singles, pairs, bb, e0, e_bb, floor: float, gap0: float, cfg: DiagnoseConfig,
           box: dict | None = None, focus: dict | None = None, shape: dict | None = None) -> dict:
    """Significance of every candidate and the verdict (rules in the module docstring).

    Pure in its inputs: candidate entries (``effect, shrink, gap_before, gap_after, score`` and
    ``"_e"``, the ``[n]`` held-out window errors; ``external_disturbance`` with its F-test
    ``p_value``; pairs with ``p_value_vs_best_member`` and ``"_better_shrink"``), the black box
    entry and its window errors ``e_bb``, the nominal window errors ``e0``, the noise floor and the
    nominal gap. Sets ``p_value``, ``p_adjusted`` and ``significant`` on the entries and returns
    ``{best_effect, verdict, reason, best, ranked, n_tests, n_pairs, n_family, alternatives, partial}`` (``ranked``: the
    fitted entries in ranking order). :func:`ddc.gap.diagnose.redecide` feeds it from a written
    diagnosis, so the decision can be re-derived (another ``alpha``, say) without refitting. ``box``: parameter name
    -> ``(lo, hi, neutral)`` of the prior (for :func:`far_bound`; without it nothing is at a bound).
    Sets ``residual_ratio`` and ``at_far_bound`` on every fitted entry. ``focus``: the inputs of
    the focused test (:func:`focused_evidence`; entries then carry ``_ed``), or ``None`` (no
    focused test); the returned ``focus`` summarizes it (``None`` when it did not run). ``shape``:
    ``where["shape"]`` (:func:`ddc.gap.shape.force_shape`), or ``None`` (no shape check); the
    returned ``shape`` is the mismatch that made the answer "unexplained", else ``None``.
    """
    box = box or {}
    for r in singles + pairs:
        if r.get("shrink") is not None and math.isfinite(r["shrink"]):
            r["score"] = score_of(r, cfg)  # under this decision's complexity rule (redecide may change it)
        # a candidate whose held-out simulation diverged has a NaN gap (written as null): it ranks last
        for k in ("shrink", "score"):
            if r.get(k) is None or not math.isfinite(r[k]):
                r[k] = -math.inf
        r["residual_ratio"] = residual_ratio(r["_e"], floor)
        r["at_far_bound"] = far_bound(r, box, cfg.bound_tol)
        r.pop("evidence", None)  # set below for this decision only (a re-derived record may carry an old one)
        r.pop("localized", None)
        r.pop("focus", None)
        r.pop("_eF", None)
    by_name = {r["effect"]: r for r in singles}
    # physical candidates form one family (step-down max-T); the black box answers another question
    # (is the gap explainable at all) and is tested on its own: its large per-window swings would
    # otherwise dominate the family's null maximum (spot-0-019: ground friction improved all 16
    # held-out windows, raw p = 2^-16, adjusted 0.023 with the black box in the family)
    # a candidate whose held-out simulation diverged (non-finite window errors) leaves the family:
    # its guarded log ratios (-log 1e6 per window) would dominate the max-T null and inflate every
    # other candidate's adjusted p (spot-0-010: raw 2^-15, adjusted 0.18 with one diverged pair)
    diverged = [r for r in singles + pairs if r["effect"] != "external_disturbance"
                and not np.all(np.isfinite(np.asarray(r["_e"], float)))]
    for r in diverged:
        r["p_value"], r["p_adjusted"], r["diverged"] = 1.0, 1.0, True
    fam = [r for r in singles + pairs if r["effect"] != "external_disturbance" and not r.get("diverged")]
    if fam:
        p_raw, p_adj = maxt_pvalues(e0, np.stack([r["_e"] for r in fam]), seed=cfg.seed)
    else:
        p_raw, p_adj = np.ones(0), np.ones(0)
    for r, pr, pa in zip(fam, p_raw, p_adj):
        r["p_value"], r["p_adjusted"] = float(pr), float(pa)
    n_tests = max(1, len(fam) + (1 if "external_disturbance" in {r["effect"] for r in singles} else 0))
    for r in singles:
        if r["effect"] == "external_disturbance":
            r["p_adjusted"] = float(min(1.0, r["p_value"] * n_tests))
    n_pairs = max(1, len(pairs))

    def significant(r):
        ok = r["shrink"] >= cfg.min_shrink
        if r.get("effect") == "external_disturbance":
            # pulses are fitted on the windows they explain, so a push must explain its gap nearly
            # whole, or leave no window gross (pulses standing in for a persistent effect left a
            # worst window of 9.5 floors or more on the benchmark)
            clean = below_gross(r.get("_e", []), floor, cfg)
            ok = r["shrink"] >= cfg.disturbance_min_shrink or (clean and r["shrink"] >= cfg.disturbance_clean_shrink)
        return bool(r["p_adjusted"] < cfg.alpha and ok and
                    (r["gap_before"] - r["gap_after"]) >= cfg.min_gain_floor * floor)

    for r in singles:
        r["significant"] = significant(r)
    for r in pairs:
        # a pair must add to its better member: more shrink, or (where that member already removes
        # most of the gap but not down to the noise) a much smaller typical residual
        mb = by_name.get(r.get("_better"))
        res_gain = (1 - r["residual_ratio"] / max(mb["residual_ratio"], 1e-300)) if mb is not None else 0.0
        r["residual_gain_vs_best_member"] = float(res_gain)
        r["significant"] = bool(significant(r) and r["p_value_vs_best_member"] < cfg.alpha / n_pairs and
                                (r["shrink"] - r["_better_shrink"] >= cfg.min_pair_gain
                                 or res_gain >= cfg.min_pair_residual_gain))
    if bb:
        pb = signflip_pvalue(e0, e_bb, seed=cfg.seed)
        bb["p_value"], bb["p_adjusted"] = pb, pb
        bb["significant"] = significant(bb)

    cands = [r for r in singles + pairs if r["significant"]]
    for r in cands:
        r["evidence"] = "family"
    loc, loc_all = None, []
    if not cands:
        loc, loc_all = localized_evidence(e0, singles, floor, cfg)
        if loc is not None:
            loc["significant"], loc["evidence"] = True, "localized"
            cands = [loc]
    best = max(cands, key=lambda r: r["score"], default=None)
    fallback = None
    if cfg.adequacy_fallback and best is not None and _rr(best) > cfg.adequacy_ratio:
        adequate = [r for r in cands if _rr(r) <= cfg.adequacy_ratio]
        if adequate:
            fallback = {"effect": best["effect"], "score": best["score"], "residual_ratio": _rr(best)}
            best = max(adequate, key=lambda r: r["score"])
    focus_info = None
    if (best is None and not (bb and bb["significant"]) and gap0 <= cfg.unexplained_floor_ratio * floor
            and cfg.focus_alpha > 0 and focus is not None):
        best, focus_info = focused_evidence(singles, focus, cfg)
    focused = best is not None and best.get("evidence") == "focused"
    for r in singles + pairs:
        for k in ("stability", "stability_position"):
            if r.get(k):
                r[k]["drift"] = (drifts(r[k], cfg, box) and (k == "stability" or cfg.stability_position)
                                 and ("+" not in r["effect"] or cfg.stability_pairs))
    bb_shrink = bb["shrink"] if bb else float("nan")
    loc_note = (f"; {', '.join(loc_all)} each explain the held-out windows above {cfg.localized_ratio:g}x the noise "
                f"floor, so those windows do not single one out" if len(loc_all) > 1 else "")
    partial = None
    mismatch = None
    if best is None and not (bb and bb["significant"]):
        if gap0 > cfg.unexplained_floor_ratio * floor:
            best_effect = "unexplained"
            reason = (f"no candidate reduces the held-out gap significantly, yet the gap ({gap0:.3g}) is "
                      f"{gap0 / max(floor, 1e-300):.3g}x the noise floor ({floor:.3g})" + loc_note)
        else:
            best_effect = "none"
            reason = (f"no candidate (nor the black box) reduces the held-out gap significantly; the gap "
                      f"({gap0:.3g}) is {gap0 / max(floor, 1e-300):.3g}x the noise floor ({floor:.3g})" + loc_note)
    elif bb and bb["significant"] and (best is None or best["shrink"] < cfg.unexplained_ratio * bb_shrink):
        best_effect = "unexplained"
        reason = (f"the black box explains {bb_shrink:.1%} of the held-out gap, the best physical candidate "
                  f"{(best['effect'] + ' ' + format(best['shrink'], '.1%')) if best else 'nothing significant'} "
                  f"(< {cfg.unexplained_ratio:.0%} of the black box)")
    elif _rr(best) > cfg.adequacy_ratio and best["at_far_bound"]:
        best_effect = "unexplained"
        reason = (f"{best['effect']} reduces the held-out gap by {best['shrink']:.1%}, but its typical held-out "
                  f"window error stays {_rr(best):.3g}x the noise floor (> {cfg.adequacy_ratio:g}) and "
                  f"its fit is stretched to the edge of its prior range ({', '.join(best['at_far_bound'])}): "
                  f"a look-alike of a law the library lacks")
    elif cfg.inadequate_ratio > 0 and _rr(best) > cfg.inadequate_ratio:
        best_effect = "unexplained"
        partial = {"effect": best["effect"], "shrink": best["shrink"], "residual_ratio": _rr(best)}
        reason = (f"{best['effect']} reduces the held-out gap by {best['shrink']:.1%}, but its typical held-out "
                  f"window error stays {_rr(best):.3g}x the noise floor (> {cfg.inadequate_ratio:g}): "
                  f"it is a part of the gap, not its law (the library lacks what leaves the rest)")
    elif drifted(best) and cfg.stability_decides:
        best_effect = "unexplained"
        reason = (f"{best['effect']} reduces the held-out gap by {best['shrink']:.1%}, but {drift_text(best, cfg, box)}: "
                  f"the gap follows a law the library lacks")
    elif (mismatch := shape_mismatch(best, shape, cfg, box)) is not None:
        best_effect = "unexplained"
        what = ("the implied force on {j} grows as v|v| (quadratic term" if mismatch["statistic"] == "force" else
                "the unmodelled power grows as |v|^3 of {j} (cubic term").format(j=mismatch["joint"])
        reason = (f"{best['effect']} reduces the held-out gap by {best['shrink']:.1%}, but {what} z = "
                  f"{mismatch['z']:.3g}, {mismatch['share']:.0%} of the speed-dependent part): a velocity law the "
                  f"library lacks (a quadratic drag?), not a viscous damping")
    else:
        best_effect = best["effect"]
        if best is loc:
            reason = (f"{best['effect']} reduces the held-out gap by {best['shrink']:.1%} on localized evidence: "
                      f"the nominal model leaves {loc['localized']['k']} held-out windows above "
                      f"{cfg.localized_ratio:g}x the noise floor (up to {loc['localized']['max_before']:.3g}x), "
                      f"{best['effect']} leaves every held-out window below it (at most "
                      f"{loc['localized']['max_after']:.3g}x; the quiet windows not worse, p = "
                      f"{loc['localized']['p_quiet_worse']:.2g}; score "
                      f"{best['score']:.3f}); the family test cannot reach significance on so few windows "
                      f"(adjusted p = {best['p_adjusted']:.2g})")
        elif focused:
            fo = best["focus"]
            reason = (f"{best['effect']} reduces the held-out gap of the coordinates that carry it "
                      f"({', '.join(focus_info['dims'][:3])}{', ...' if len(focus_info['dims']) > 3 else ''}) by "
                      f"{fo['shrink']:.1%} (focused test, adjusted p = {fo['p_adjusted']:.2g}; there the nominal "
                      f"model leaves {fo['gap_before'] / max(fo['floor'], 1e-300):.3g}x their noise floor); over all "
                      f"coordinates the gap is {gap0 / max(floor, 1e-300):.3g}x the noise floor and shrinks "
                      f"{best['shrink']:.1%} (adjusted p = {best['p_adjusted']:.2g})")
        else:
            reason = (f"{best['effect']} reduces the held-out gap by {best['shrink']:.1%} (adjusted p = "
                      f"{best['p_adjusted']:.2g}, score {best['score']:.3f})")
        if fallback:
            reason += (f"; {fallback['effect']} scores higher ({fallback['score']:.3f}) but its typical held-out "
                       f"window error stays {fallback['residual_ratio']:.3g}x the noise floor (> "
                       f"{cfg.adequacy_ratio:g}), {best['effect']}'s {_rr(best):.3g}x (adequacy fallback)")
        if _rr(best) > cfg.adequacy_ratio:
            reason += (f"; partial: its typical held-out window error stays {_rr(best):.3g}x the noise "
                       f"floor (> {cfg.adequacy_ratio:g}), so more than this effect is missing")
        if drifted(best):
            reason += f"; caution: {drift_text(best, cfg, box)} (possibly a look-alike of a law the library lacks)"
    alternatives = []
    if best is not None and best_effect == best["effect"]:
        if focused:
            views = {r["effect"]: {"effect": r["effect"], "_e": r["_eF"], "shrink": r["focus"]["shrink"]}
                     for r in singles if r.get("_eF") is not None}
            alternatives = indistinguishable(views[best["effect"]], list(views.values()), cfg)
        else:
            alternatives = indistinguishable(best, singles if "+" not in best["effect"] else pairs, cfg)
        if alternatives:
            reason += ("; the held-out windows do not tell it apart from " +
                       ", ".join(f"{a['effect']} ({a['shrink']:.1%}, p = {a['p_best_better']:.2g})" for a in alternatives))
    # ranking: significant candidates by score, then the others by score (so ranking[0] is
    # best_effect whenever an effect is named)
    ranked = sorted(singles + pairs, key=lambda r: (not r["significant"], -(
        r["focus"]["score"] if r.get("evidence") == "focused" else r["score"])))
    if fallback and best_effect == best["effect"]:
        ranked.remove(best)
        ranked.insert(0, best)
    verdict = best_effect if best_effect in ("none", "unexplained") else "explained"
    return {"best_effect": best_effect, "verdict": verdict, "reason": reason, "best": best, "ranked": ranked,
            "n_tests": n_tests, "n_pairs": n_pairs, "n_family": len(fam), "alternatives": alternatives,
            "partial": partial, "focus": focus_info, "adequacy_fallback": fallback, "shape": mismatch}


def _rr(r: dict) -> float:
    """The residual ratio the adequacy checks read: the focused one for a focused answer."""
    return r["focus"]["residual_ratio"] if r.get("evidence") == "focused" else r["residual_ratio"]


def indistinguishable(best: dict, others, cfg: DiagnoseConfig) -> list:
    """Candidates among ``others`` that the named ``best`` does not beat on the held-out windows:
    shrink >= ``cfg.min_shrink`` and one-sided sign-flip p of "``best``'s window errors are
    smaller than theirs" >= ``cfg.alternative_alpha``. Exact aliases (a pendulum's motor gain and
    its bob mass) and near-aliases on the logs at hand (a pendulum's sensor bias and COM offset at
    small angles) show up here; more varied logs may separate them.
    Returns ``[{effect, shrink, p_best_better}]``, best shrink first.
    """
    out = []
    for r in others:
        e = np.asarray(r["_e"], float)
        if (r is best or r.get("diverged") or e.shape != np.shape(best["_e"]) or not np.all(np.isfinite(e))
                or not r["shrink"] >= cfg.min_shrink):
            continue
        p = signflip_pvalue(e, best["_e"], seed=cfg.seed)
        if p >= cfg.alternative_alpha:
            out.append({"effect": r["effect"], "shrink": float(r["shrink"]), "p_best_better": float(p)})
    return sorted(out, key=lambda a: -a["shrink"])
