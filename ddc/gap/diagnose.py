r"""``diagnose(model, logs, config) -> Diagnosis``: the sim-to-real gap pipeline.

1. load and validate the logs (``ddc.gap.logs``); align them with the model (``ddc.gap.dataset``);
2. build the augmented simulator (``ddc.gap.simulate.Plant``, one compile for the library);
   joints the logs do not measure get their window initial states from a nominal-model fit
   (Gauss–Newton on the measured outputs of each window) and their later states from the
   nominal window prediction — recorded in the notes;
3. localize (``ddc.gap.localize``): one-step residuals, implied forces, events, regimes, joints;
4. split by time blocks (events alternate held-out/train, see ``ddc.gap.dataset``);
5. fit every applicable effect on ≤ ``max_fit_windows`` train windows (``ddc.gap.fit``), and
   ``external_disturbance`` on the windows around its events (below);
6. score on held-out windows; try pairs; fit the black box (``ddc.gap.blackbox``);
7. decide (:func:`decide`, pure in the per-window held-out errors, so :func:`redecide` re-derives
   it from a written diagnosis) and report (``ddc.gap.report``).

Noise floor
-----------
``floor = target + propagated``: the target part is :math:`\mathrm{mean}_d(\hat\sigma_{n,d}/
\sigma_d)^2` (measurement noise on the compared samples, which no model removes); the propagated
part is the mean normalized squared change of the nominal held-out predictions when the window
initial states are perturbed by that noise (Monte Carlo, one draw per window).

external_disturbance (episodic)
-------------------------------
A push has no parameters that transfer across time. Its pulses (amplitude per dof, centre, width)
are nuisance parameters fitted on the windows that overlap each event, wherever they fall; its
held-out errors are those of the fitted pulses, plus the Mallows-:math:`C_p` optimism
:math:`2 p \hat\sigma^2 / N` per residual element of the fitted windows (``p`` pulse parameters,
``N`` residual elements, :math:`\hat\sigma^2` their mean squared residual after the fit), so it
competes with the persistent effects on the same held-out windows.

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
* Regime stability: the named effect (a single or, with ``stability_pairs``, a pair) is refitted
  on the slower and the faster half of the training windows (their RMS normalized measured
  velocity; for a per-dof effect that of the dofs carrying it, for a pair that of its per-dof
  members' dofs, :func:`stability_weights`). A constant of physics fits the same
  on both halves; a look-alike of an out-of-library law does not (quadratic drag fitted as viscous
  damping needs a larger coefficient at speed). In coordinates whitened by the halves' combined
  Gauss–Newton standard deviations :math:`s_j = (sd_{slow,j}^2 + sd_{fast,j}^2)^{1/2}`, with
  deviations from neutral :math:`a = \Delta_{slow}/s`, :math:`b = \Delta_{fast}/s`: the answer
  *drifts* when :math:`\chi^2 = \lVert a - b\rVert^2` exceeds its :math:`\chi^2_p` quantile at
  ``stability_alpha`` *and* :math:`\lVert a - b\rVert > ` ``stability_rel`` ×
  :math:`(\lVert a\rVert + \lVert b\rVert)/2`. The norms let the well-determined parameters
  that carry the effect decide; a per-parameter rule (the previous one) fired on minor parameters
  whose one half sat at neutral (relative difference 2). Parameters that either half fitted
  at a box edge are left out (an sd at an active bound is one-sided and can be arbitrarily
  small): within ``bound_tol`` of the box *and* within ``stability_edge_sd`` of that half's own
  sds of the edge. The sd condition keeps a well-determined value that is near an edge only
  because its box is wide (arm-20-015: a viscous damping of 0.0117 N·m·s/rad on the slow half,
  1.3 % of its box from the lower edge but 4.7 sd from it, 0.033 on the fast half; the box rule
  alone dropped it and let a quadratic drag through). A drift makes the answer
  ``"unexplained"`` (``stability_decides``; else a caution). ``stability_alpha = 0`` turns the
  check off. Not applied to ``external_disturbance``. A pair is refitted from its joint fit, and
  its whitened norm runs over both members' parameters: two true effects fit the same on both
  halves, while a pair that stands in for a law the library lacks need not. (Pairs used to pass
  unchecked. The check does not catch pendulum-25-010 either, a joint spring named COM offset +
  body mass: a spring fits body effects alike at every speed, and body effects have no position
  split. On the 14 stored pair answers of seeds 21–27 no answer changed.)
  With ``stability_position`` an effect on joints or actuators (:data:`POSITION_SPLIT_EFFECTS`)
  is also refitted on the windows of lower and of higher mean position of the joints that carry
  it (weighted as for the speed split; :func:`window_positions`), under the same rule. A
  constant force offset fits the same wherever the joint is; a position law the library lacks
  does not: a cogging torque :math:`A \sin(N q + \phi)` or a spring fitted as an actuator bias
  needs a different offset on each side (three of the arm's cogging torques, arm-14-010, 16-003
  and 21-010, were named actuator bias with the speed split alone).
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

import hashlib
import math
import os
import platform
import sys
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import mujoco
import numpy as np

from ddc._json import jsonable
from ddc._paths import git_commit
from ddc.gap.checkpoint import FitStore, fingerprint_of, fingerprint_parts
from ddc.gap.dataset import Dataset, assign_split, build_dataset
from ddc.gap.effects import EFFECT_NAMES, EFFECTS, K_EVENTS, PER_DOF_EFFECTS, _name, actuator_joint, build_layout
from ddc.gap.fit import (INERT_WARNING, FitConfig, FitResult, fit_candidate, initial_points, maxt_pvalues,
                         signflip_pvalue, window_errors, window_errors_per_dim)
from ddc.gap.localize import detect_events, host_pass, localize, one_step
from ddc.gap.logs import Log, load_log
from ddc.gap.simulate import Plant, discretization_error, discretization_offsets, discretization_sums

__all__ = ["DiagnoseConfig", "Diagnosis", "diagnose", "resolve_model"]


@dataclass(frozen=True)
class DiagnoseConfig:
    """Settings of :func:`diagnose` (frozen; every field is recorded in ``diagnosis.json``).

    effects: library effects to try (names from ``ddc.gap.EFFECTS``).
    window_s: window length [s] (``W = round(window_s / dt)`` log steps, clipped to [4, 64]).
    heldout_fraction, blocks_per_log: time-block split.
    max_fit_windows: training windows used per fit (evenly subsampled; held-out uses all).
    max_iter, gradient: Levenberg–Marquardt iterations and Jacobian mode ("jacfwd" | "fd").
    refine_starts: descend from this many of a candidate's starts (those of lowest initial cost;
      ``initial_points`` gives backlash, saturation and a few others several) and keep the lowest
      final cost; 1 descends from the best start alone (the rule before). The default 3 was adopted
      by the rule of ``benchmarks/results/gap_benchmark_seed30/PROTOCOL.md``, fixed before that seed
      ran: on it, 3 changed no answer at 1.16x the median wall time per case. The in-sample trial
      (arm backlash cases, 9/18 right at 1 and 11/18 at 3) is in
      ``benchmarks/results/gap_refine_starts_trial/``.
    backlash_scan: extra backlash starts, one actuator's gap at a time on this many values in
      (0, 0.6] of its box at three rotors (``ddc.gap.fit.initial_points``); 0 leaves them out (the
      rule before). The default 30 was set after an in-sample rerun of the 20 single arm backlash
      cases of seeds 20–36 (9/20 right before, 18/20 with it; ``benchmarks/results/gap_backlash_scan/``),
      and was tested on fresh seeds 37 and 38 by ``benchmarks/results/gap_benchmark_seed37/PROTOCOL.md``
      (33/36 and 35/36 right; with the scan off, 32/36 and 35/36). On one 60 s car log the backlash
      fit took 0.90x as long with it (its best start then needed one descent step instead of seven;
      ``benchmarks/results/gap_timing_backlash_scan/``); on the quadruped (also 180 starts) it is not
      measured. ``backlash_scan=0`` leaves it out.
    simex: correct the errors-in-variables bias from noisy window initial states (``ddc.gap.fit``,
      three noise draws: about a third more Jacobians per fit). Off by default since the benchmark
      of ``benchmarks/results/gap_simex_off/``: on 1166 stored pendulum/cartpole/arm fits of the true
      effect the correction moved the estimate towards the truth in 43 % (in fewer than half at
      every size of the correction), the uncorrected estimates' 95 % intervals covered the truth in
      94.2 % of 634 fits, and on fresh seeds 48–50 turning it off changed no answer, lowered the
      median parameter error and took 13 % off the median time per case. On the car it moved the
      estimate towards the truth in 23 of 35 stored fits; on seven car logs run both ways, turning
      it off changed one answer (a drive gain became its look-alike, a payload) and took 0.79–0.88x
      the time; the first whole car seed with it off (seed 51) named 7 of 12 singles, within the
      5–7 of 12 of the car seeds before it, with it on.
    alpha, min_shrink, min_gain_floor, complexity_penalty, pair_threshold, pair_top,
    min_pair_gain, unexplained_ratio, unexplained_floor_ratio: decision rules (module docstring).
    complexity_effective: the penalty counts only the parameters that change the predictions
      (``n_effective``: a zero Jacobian column is no degree of freedom); False counts all
      (``n_params``, the rule before).
    blackbox, blackbox_steps, blackbox_hidden: the GRU residual model.
    disturbance_min_shrink, disturbance_clean_shrink: the held-out shrink ``external_disturbance``
      needs to be significant, or the lower one when it also leaves every held-out window below
      ``localized_ratio`` noise floors (its pulses are fitted on the windows they explain; see the
      module docstring).
    scale_noise_ratio: each dimension's scale is at least this many times its noise level
      (measurement + propagated over a window by the nominal model); 0 turns the floor off.
    adequacy_ratio, bound_tol, min_pair_residual_gain: the adequacy check (module docstring): an
      answer whose median held-out window error stays above ``adequacy_ratio`` noise floors has
      not explained the gap down to the noise; pairs are then tried, and if the answer's fit also
      sits within ``bound_tol`` (fraction of the prior box) of a box edge other than neutral it is
      a stretched look-alike and the answer is ``"unexplained"``. Above ``inadequate_ratio`` noise
      floors the answer is ``"unexplained"`` wherever its fit lies (``decision["partial"]`` keeps
      the candidate; between the two ratios it is named with a "partial" caution); 0 turns that off.
    adequacy_fallback: when the top-scored significant candidate leaves more than
      ``adequacy_ratio`` noise floors, name the best-scored significant candidate that leaves at
      most that many instead (module docstring); its stability refits then decide as for any
      answer. False: adequacy is checked on the top-scored candidate alone (the rule before
      ``adequacy_fallback`` existed).
    localized_ratio, localized_min_windows, localized_alpha: the localized-evidence rule (module
      docstring), applied only when no candidate passes the family test; ``localized_ratio = 0``
      turns it off.
    alternative_alpha: a named answer lists the other candidates (of its kind: singles or pairs)
      it does not beat on the held-out windows at this level (one-sided sign-flip test of the
      answer's window errors against theirs): ``decision["alternatives"]``, and a note in the reason.
    stability_alpha, stability_rel, stability_decides: the regime-stability check (module
      docstring): the refits run when ``stability_alpha > 0``; a drift turns the answer into
      ``"unexplained"`` with ``stability_decides=True`` (default) and is only a caution otherwise.
    stability_edge_sd: a half's parameter within ``bound_tol`` of a box edge is left out of the
      drift test only if it is also within this many of its own sds of that edge; 0 leaves out
      every parameter within ``bound_tol`` (the rule before).
    stability_pairs: apply the check (and its position split) to a named pair too.
    stability_position: also refit a joint or actuator effect on the windows of low and of high
      position of the joints that carry it (module docstring); a drift there counts as one
      between the speed halves. False: the speed split alone (the rule before).
    focus_alpha, focus_min_ratio: the focused test (module docstring): coordinates whose
      training-split nominal error exceeds ``focus_min_ratio`` of their noise floor are weighted by
      the excess; the test runs at ``focus_alpha`` only when the verdict would otherwise be
      ``"none"``; 0.005 (the default) is the level it was designed for; ``focus_alpha = 0``
      turns it off.
    numerics_refine: the nominal model's own discretization error per coordinate
      (:func:`ddc.gap.simulate.discretization_error`, the step divided by this factor; 0 skips it)
      is reported in ``where["numerics"]`` and added to the focused test's per-coordinate floor.
    numerics_correct: take that error out of the multi-step targets to first order: each window's
      targets become ``y + D``, ``D = ŷ_h(θ0) − ŷ_{h/r}(θ0)``
      (:func:`ddc.gap.simulate.discretization_offsets`), so the model at its own step ``h`` is
      fitted and scored against what it would have to match at a converged step, and no effect
      is fitted to stand in for the step (the rc_car's 5 ms steering servo, ``docs/gap.md``).
      Localization's one-step pass and the black box keep the logged targets (the black box
      learns the step's error along with the rest). Needs ``numerics_refine >= 2`` (a ValueError otherwise).
    mapping, resample: passed to ``load_log`` for logs given as paths.
    progress: tqdm progress bars. seed: RNG seed (noise Monte Carlo, GRU init).
    fit_workers: candidate fits run in this many threads at once (0: one per CPU core the
      process may use, at most 4; on the CPU backend at most one less than XLA's thread pool,
      which ddc makes one larger than the cores: ``ddc/_xla_flags.py``). One fit's compiled MJX calls keep about one core busy, and
      the fits are independent, so on the 2-core CPU two at a time nearly halve the fitting
      stage; the answer is the same for any value (each fit is deterministic; the entries are
      built in the library's order afterwards).
    """

    effects: tuple = EFFECT_NAMES
    window_s: float = 0.3
    heldout_fraction: float = 0.3
    blocks_per_log: int = 10
    max_fit_windows: int = 64
    max_iter: int = 10
    gradient: str = "jacfwd"
    alpha: float = 0.01
    min_shrink: float = 0.10
    # 0.5 since the nineteenth seed (1.0 before): the sign-flip test already controls the noise, and at 1.0
    # arm payloads whose fits shrink 62-76 % of a ~1-floor gap were answered "none" (benchmarks/gap_sensitivity)
    min_gain_floor: float = 0.5
    complexity_penalty: float = 0.005
    complexity_effective: bool = True
    pair_threshold: float = 0.7
    pair_top: int = 4
    min_pair_gain: float = 0.10
    unexplained_ratio: float = 0.75
    unexplained_floor_ratio: float = 20.0
    scale_noise_ratio: float = 30.0
    disturbance_min_shrink: float = 0.9
    disturbance_clean_shrink: float = 0.8
    adequacy_ratio: float = 5.0
    bound_tol: float = 0.02
    min_pair_residual_gain: float = 0.5
    inadequate_ratio: float = 5.0
    adequacy_fallback: bool = True
    localized_ratio: float = 10.0
    localized_min_windows: int = 1
    localized_alpha: float = 0.05
    alternative_alpha: float = 0.05
    stability_alpha: float = 0.05
    stability_rel: float = 0.3
    stability_decides: bool = True
    stability_edge_sd: float = 2.0
    stability_position: bool = True
    stability_pairs: bool = True
    focus_alpha: float = 0.005
    focus_min_ratio: float = 2.0
    numerics_refine: int = 4
    numerics_correct: bool = False
    simex: bool = False
    blackbox: bool = True
    blackbox_steps: int = 800
    blackbox_hidden: int = 32
    mapping: str | None = None
    resample: bool = False
    progress: bool = True
    fit_workers: int = 0
    refine_starts: int = 3
    backlash_scan: int = 30
    seed: int = 0

    def __post_init__(self):
        bad = [e for e in self.effects if e not in EFFECTS]
        if bad:
            raise ValueError(f"config.effects has unknown effect(s) {bad}; known: {list(EFFECT_NAMES)}")
        if self.gradient not in ("jacfwd", "fd"):
            raise ValueError(f"config.gradient={self.gradient!r}; expected 'jacfwd' or 'fd'")
        if not (isinstance(self.refine_starts, int) and self.refine_starts >= 1):
            raise ValueError(f"config.refine_starts={self.refine_starts!r} must be an int >= 1")
        if not (isinstance(self.backlash_scan, int) and self.backlash_scan >= 0):
            raise ValueError(f"config.backlash_scan={self.backlash_scan!r} must be an int >= 0 (0: no scan)")
        if not (isinstance(self.fit_workers, int) and self.fit_workers >= 0):
            raise ValueError(f"config.fit_workers={self.fit_workers!r} must be an int >= 0 (0: one per core)")
        if self.numerics_correct and not (isinstance(self.numerics_refine, int) and self.numerics_refine >= 2):
            raise ValueError(f"config.numerics_correct needs numerics_refine >= 2 (the finer step is the model's "
                             f"divided by it), got {self.numerics_refine!r}")
        if not 0.05 <= self.heldout_fraction <= 0.7:
            raise ValueError(f"config.heldout_fraction={self.heldout_fraction} must be in [0.05, 0.7]")


@dataclass
class Diagnosis:
    """Result of :func:`diagnose`. ``data`` is exactly what ``diagnosis.json`` holds; ``arrays``
    keeps the numbers behind the plots (not serialized)."""

    data: dict
    arrays: dict = field(default_factory=dict, repr=False)

    @property
    def best_effect(self) -> str:
        return self.data["best_effect"]

    @property
    def ranking(self) -> list:
        return self.data["ranking"]

    @property
    def explainable_fraction(self) -> float:
        return self.data["explainable_fraction"]

    def to_dict(self) -> dict:
        """The JSON-ready result (same as ``data``)."""
        return self.data

    def summary(self) -> str:
        from ddc.gap.report import summary_text
        return summary_text(self)

    def write(self, out_dir, *, html: bool = True) -> dict:
        """Write ``diagnosis.json``, PNG plots and ``report.html`` into ``out_dir``; returns paths."""
        from ddc.gap.report import write_report
        return write_report(self, out_dir, html=html)


# ----------------------------------------------------------------------------- helpers
def resolve_model(model) -> tuple[mujoco.MjModel, str]:
    """``(MjModel, description)`` from a path, an XML string, an ``MjModel``, an ``Env`` or a
    registered ddc environment name."""
    from ddc.envs.base import Env, load_model

    if isinstance(model, mujoco.MjModel):
        return model, "MjModel"
    if isinstance(model, Env):
        return model.mj_model, f"env {model.name}"
    s = str(model)
    if s.lstrip().startswith("<"):
        return load_model(s), "xml string"
    if os.path.exists(s):
        return load_model(s), str(Path(s).resolve())
    try:
        import ddc.envs as envs
        if s in envs.names():
            env = envs.make(s)
            return env.mj_model, f"env {s}"
    except Exception:  # pragma: no cover - registry problems surface as the error below
        pass
    raise FileNotFoundError(f"model {s!r} is neither an MJCF file, an XML string nor a registered ddc environment")


_PLANTS: dict = {}


def _model_key(m: mujoco.MjModel) -> str:
    h = hashlib.sha1()
    for f in ("body_mass", "body_inertia", "body_ipos", "body_pos", "dof_damping", "dof_armature", "dof_frictionloss",
              "actuator_gainprm", "actuator_biasprm", "actuator_gear", "geom_size", "geom_friction", "jnt_type",
              "jnt_axis", "qpos0", "actuator_ctrlrange", "actuator_forcerange"):
        h.update(np.ascontiguousarray(getattr(m, f)).tobytes())
    h.update(str((m.nq, m.nv, m.nu, m.nbody, m.ngeom, m.opt.timestep, m.opt.integrator, m.opt.iterations,
                  tuple(m.opt.gravity))).encode())
    return h.hexdigest()


def get_plant(m, layout, dt, W, out_qpos, out_qvel) -> Plant:
    """A compiled :class:`Plant`, reused when the model, rate, window and outputs are the same."""
    key = (_model_key(m), round(dt, 12), W, tuple(out_qpos), tuple(out_qvel),
           tuple((k, s.start, s.stop) for k, s in layout.slices.items()),
           tuple(layout.sizes["sb_joints"]), float(layout.hi[layout.slices["actuator_delay"]][0]) if m.nu else 0.0)
    pl = _PLANTS.get(key)
    if pl is None:
        pl = Plant(m, layout, dt, W, out_qpos, out_qvel)
        if len(_PLANTS) >= 4:
            _PLANTS.pop(next(iter(_PLANTS)))
        _PLANTS[key] = pl
    else:
        pl.layout = layout
    return pl


def _fit_threads(n: int = 0) -> int:
    """Threads for the candidate fits: ``n``, or for ``n = 0`` the CPU cores this process may use
    (``os.sched_getaffinity``), at most 4. On the CPU backend never more than
    ``ddc._xla_flags.max_threads()``: as many threads in batched LAPACK calls as the XLA pool has
    workers deadlock (see that module)."""
    import jax

    from ddc import _xla_flags

    want = int(n) if n > 0 else max(1, min(_xla_flags.cpu_cores(), 4))
    return min(want, _xla_flags.max_threads()) if jax.default_backend() == "cpu" else want


def _map_threads(fn, items, workers: int, bar=None, first_alone: bool = True) -> dict:
    """``{item: fn(item)}``: the first item alone (``first_alone``), then ``workers`` calls at a time
    in threads (jitted calls release the GIL); the first exception is raised once the running calls
    end. ``bar``: a tqdm bar to advance."""
    out = {}

    def done(it, value):
        out[it] = value
        if bar is not None:
            bar.update(1)

    # the first call alone: the candidates share most compiled simulators, and two threads
    # compiling the same function at once would each pay for it
    if workers <= 1:
        head, rest = items, []
    elif first_alone:
        head, rest = items[:1], items[1:]
    else:
        head, rest = [], items
    for it in head:
        done(it, fn(it))
    if rest:
        from concurrent.futures import ThreadPoolExecutor, as_completed

        with ThreadPoolExecutor(max_workers=workers) as ex:
            futs = {ex.submit(fn, it): it for it in rest}
            try:
                for f in as_completed(futs):
                    done(futs[f], f.result())
            except BaseException:
                for f in futs:
                    f.cancel()  # the queued fits; the running ones end before the error propagates
                raise
    if bar is not None:
        bar.close()
    return out


def _progress(enabled):
    if not enabled:
        return None
    try:
        from tqdm.auto import tqdm
        return tqdm
    except ImportError:  # pragma: no cover
        return None


def _estimate_unmeasured(ds: Dataset, plant: Plant, theta, iters: int = 5) -> list:
    """Nominal-model estimate of unmeasured coordinates (see module docstring); fills ``ds`` in place."""
    notes = []
    for li in range(len(ds.logs)):
        uq = np.flatnonzero(~ds.meas_q[li])
        uv = np.flatnonzero(~ds.meas_v[li])
        if not len(uq) and not len(uv):
            continue
        g = np.flatnonzero(ds.win_log == li)
        w = ds.windows(g, plant.Ph, Hb=plant.Hb)
        z = np.concatenate([w.qpos0[:, uq], w.qvel0[:, uv]], 1)
        nz = z.shape[1]

        def resid(z):
            ww = w._replace(qpos0=_set(w.qpos0, uq, z[:, :len(uq)]), qvel0=_set(w.qvel0, uv, z[:, len(uq):]))
            ys, aux = plant.predict(theta, ww)
            return ((ys - ww.y) / ds.sig * ww.mask).reshape(ww.n, -1), aux

        r, _ = resid(z)
        lam = np.full(w.n, 1e-3)
        for _ in range(iters):
            J = np.zeros((w.n, r.shape[1], nz))
            for j in range(nz):
                dz = np.zeros_like(z)
                dz[:, j] = 1e-5
                rp, _ = resid(z + dz)
                J[:, :, j] = (rp - r) / 1e-5
            A = np.einsum("nki,nkj->nij", J, J)
            gvec = np.einsum("nki,nk->ni", J, r)
            step = -np.linalg.solve(A + lam[:, None, None] * (np.eye(nz)[None] * (np.einsum("nii->ni", A)[:, :, None]
                                                                                      + 1e-9)), gvec[..., None])[..., 0]
            rn, _ = resid(z + step)
            ok = np.sum(rn ** 2, 1) < np.sum(r ** 2, 1)
            z = np.where(ok[:, None], z + step, z)
            r = np.where(ok[:, None], rn, r)
            lam = np.where(ok, lam / 4, lam * 8)
        ww = w._replace(qpos0=_set(w.qpos0, uq, z[:, :len(uq)]), qvel0=_set(w.qvel0, uv, z[:, len(uq):]))
        _, aux = plant.predict(theta, ww)
        for i, gi in enumerate(g):
            s = int(ds.win_start[gi])
            ds.qpos[li][s, uq] = ww.qpos0[i, uq]
            ds.qvel[li][s, uv] = ww.qvel0[i, uv]
            ds.qpos[li][s + 1:s + 1 + ds.W, uq] = aux["qpos"][i][:, uq]
            ds.qvel[li][s + 1:s + 1 + ds.W, uv] = aux["qvel"][i][:, uv]
        notes.append(f"log {ds.logs[li].name!r}: {len(uq)} unmeasured qpos and {len(uv)} unmeasured qvel coordinate(s) "
                     f"estimated per window by a nominal-model Gauss-Newton fit of the window start to the measured "
                     f"outputs (then propagated by the nominal model); effects that change them are partly absorbed")
    return notes


def _noise_propagation(ds, plant, theta, w, rng) -> tuple[np.ndarray, np.ndarray]:
    """Per output dimension ``(Σ Δ², Σ mask)`` of the change ``Δ`` of the window predictions when
    the window initial states are perturbed by the measurement noise (one draw per window)."""
    nq = len(ds.out_qpos)
    ys_ref, _ = plant.predict(theta, w)
    pert = w._replace(qpos0=w.qpos0.copy(), qvel0=w.qvel0.copy())
    pert.qpos0[:, ds.out_qpos] += rng.standard_normal((w.n, nq)) * ds.noise[:nq]
    pert.qvel0[:, ds.out_qvel] += rng.standard_normal((w.n, len(ds.out_qvel))) * ds.noise[nq:]
    ys_p, _ = plant.predict(theta, pert)
    return np.sum((ys_p - ys_ref) ** 2 * w.mask, (0, 1)), np.sum(w.mask, (0, 1))


def _raise_noise_dominated_scales(ds, plant, theta, w, ratio: float, seed: int) -> list:
    r"""Floor each dimension's scale at ``ratio`` × its noise level, measurement and propagated:
    :math:`\sigma_d \leftarrow \max(\sigma_d, r\sqrt{n_d^2 + p_d})`, with :math:`p_d` the mean
    squared change of the nominal window predictions when the window initial states are perturbed
    by the measurement noise (one draw per window; its own RNG, so the later noise-floor draws do
    not change). The dataset already floors :math:`\sigma_d` at 10 × the measurement noise; a
    floating base on contacts (a car's roll and pitch rates) amplifies initial-state noise several
    times over a window, and those dimensions, at the noise level, then outweighed the ones an
    effect changes (rc_car: a payload's fit removed 80–93 % of the error in the speeds and wheel
    spins, 11 % of the total). Returns notes (nothing when no scale changes)."""
    if not ratio or ratio <= 0 or w.n == 0:
        return []
    d2, cnt = _noise_propagation(ds, plant, theta, w, np.random.default_rng(seed + 7919))
    prop = d2 / np.maximum(cnt, 1)
    level = ratio * np.sqrt(ds.noise ** 2 + np.where(np.isfinite(prop), prop, 0.0))
    up = level > ds.sig
    if not up.any():
        return []
    ds.sig = np.maximum(ds.sig, level)
    return [f"noise-dominated dimensions: the scale of {[d for d, u in zip(ds.dims, up) if u]} is raised to "
            f"{ratio:g}x their noise level (measurement plus initial-state noise propagated through the nominal "
            f"model), so errors at the noise level do not outweigh the dimensions an effect changes"]


def _set(a, idx, vals):
    a = np.array(a, float)
    if len(idx):
        a[:, idx] = vals
    return a


def _bootstrap_shrink(e0, e1, rng, n=400) -> list:
    N = len(e0)
    if N < 3:
        return [float("nan"), float("nan")]
    idx = rng.integers(0, N, (n, N))
    b = 1 - e1[idx].mean(1) / np.maximum(e0[idx].mean(1), 1e-300)
    return [float(np.quantile(b, 0.025)), float(np.quantile(b, 0.975))]


def _per_dim(err2, mask, dims):
    num = np.sum(err2 * mask, (0, 1))
    den = np.maximum(np.sum(mask, (0, 1)), 1)
    return {d: float(num[i] / den[i]) for i, d in enumerate(dims)}


def _versions() -> dict:
    import jax
    import ddc
    v = {"ddc": ddc.__version__, "jax": jax.__version__, "mujoco": mujoco.__version__, "numpy": np.__version__,
         "python": sys.version.split()[0], "platform": platform.platform(), "machine": platform.machine(),
         "jax_backend": jax.default_backend(), "ddc_commit": git_commit()}
    return v


# ----------------------------------------------------------------------------- main
def heldout_power_note(n_heldout: int, alpha: float) -> str | None:
    """A warning when no candidate can ever be significant: the one-sided sign-flip test over
    ``n`` held-out windows cannot give a p-value below :math:`2^{-n}` (every window improved), so
    with :math:`2^{-n} \\ge \\alpha` the verdict can only be "none" or "unexplained"."""
    p_min = 2.0 ** -max(int(n_heldout), 0)
    if p_min < alpha:
        return None
    need = int(math.floor(math.log2(1.0 / alpha))) + 1  # smallest n with 2^-n < alpha
    return (f"only {n_heldout} held-out windows: the smallest attainable p-value (2^-{n_heldout} = {p_min:.2g}) is "
            f"not below alpha = {alpha:.2g}, so no effect can be declared significant; "
            f"give longer logs or a shorter window_s (>= {need} held-out windows are needed)")


def diagnose(model, logs: Sequence, config: DiagnoseConfig | None = None, *, out=None, checkpoint=None,
             resume_any_version: bool = False, **overrides) -> Diagnosis:
    """Diagnose the gap between ``model`` and ``logs`` (see the module docstring).

    Args:
      model: MJCF path, XML string, ``MjModel``, ``ddc.envs.Env`` or registered environment name.
      logs: paths (``.npz``/``.csv``) and/or :class:`ddc.gap.Log` objects.
      config: :class:`DiagnoseConfig` (default: all defaults).
      out: if given, also write the report there (``Diagnosis.write``).
      checkpoint: path of an ``.npz`` that keeps every finished fit as it ends (:mod:`ddc.gap.checkpoint`);
        a diagnosis interrupted and started again with the same model, logs and options skips the
        fits already there and gives the same answer. ``None``: no checkpoint.
      resume_any_version: also resume a checkpoint that differs only in the library versions (Python,
        NumPy, JAX, MuJoCo: another machine's image); its fits are named in the notes and in
        ``timing.fits_resumed_other_versions``. They agree with a local fit closely, not bit for bit
        (:mod:`ddc.gap.checkpoint`). Off by default.
      **overrides: :class:`DiagnoseConfig` fields replacing those of ``config``.

    Returns:
      :class:`Diagnosis` (``.data`` == ``diagnosis.json``; ``.to_dict()``). Enables float64 in
      JAX (``jax_enable_x64``): the fits need it.
    """
    import dataclasses

    import jax

    cfg = config or DiagnoseConfig()
    if overrides:
        bad = [k for k in overrides if k not in {f.name for f in dataclasses.fields(DiagnoseConfig)}]
        if bad:
            raise TypeError(f"diagnose() got unknown option(s) {bad}; DiagnoseConfig fields are "
                            f"{[f.name for f in dataclasses.fields(DiagnoseConfig)]}")
        if "effects" in overrides:
            overrides["effects"] = tuple(overrides["effects"])
        cfg = dataclasses.replace(cfg, **overrides)
    if not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)
    t_start = time.time()
    timing = {}
    prog = _progress(cfg.progress)
    rng = np.random.default_rng(cfg.seed)
    m, model_desc = resolve_model(model)
    if isinstance(logs, (str, Path, Log)):
        logs = [logs]
    L = [lg if isinstance(lg, Log) else load_log(lg, m, cfg.mapping, resample=cfg.resample) for lg in logs]
    notes = []
    fp, parts = "", None
    if checkpoint is not None:  # hashing the logs and the ddc source is only needed to match a file
        # the host's name and the commit do not change a fit (the ddc source is hashed), the libraries may
        versions = {k: v for k, v in _versions().items() if k not in ("platform", "ddc_commit")}
        parts = fingerprint_parts(_model_key(m), L, {k: v for k, v in asdict(cfg).items()
                                                     if k not in ("progress", "fit_workers")}, versions)
        fp = fingerprint_of(parts)
    store = FitStore(checkpoint, fp, parts=parts, any_versions=resume_any_version)
    if store.note:
        notes.append(store.note)
    ds = build_dataset(m, L, window_s=cfg.window_s, blocks_per_log=cfg.blocks_per_log)
    measured = sorted({j for lg in L for j in lg.joints})
    one = {"tau": np.ones(m.nv), "vel": np.ones(m.nv), "Mdiag": np.ones(m.nv), "fmax": np.ones(m.nu), "dt": ds.dt,
           "contacts": True, "events": []}
    lay0 = build_layout(m, one, measured)
    t = time.time()
    plant = get_plant(m, lay0, ds.dt, ds.W, ds.out_qpos, ds.out_qvel)
    timing["build_s"] = time.time() - t
    notes += plant.notes
    theta0 = lay0.neutral.copy()
    t = time.time()
    notes += _estimate_unmeasured(ds, plant, theta0)
    all_w = np.arange(ds.n_windows)
    w_all = ds.windows(all_w, plant.Ph, Hb=plant.Hb)
    notes += _raise_noise_dominated_scales(ds, plant, theta0, w_all, cfg.scale_noise_ratio, cfg.seed)
    D_num = None
    if cfg.numerics_correct:
        # first order: y_fine(θ) ≈ y_h(θ) - D(θ0), so y_h(θ) is fitted to y + D (DiagnoseConfig.numerics_correct)
        t_num = time.time()
        D_num, ok_num = discretization_offsets(plant, w_all, refine=cfg.numerics_refine)
        ds.set_window_offsets(D_num)
        w_all = ds.windows(all_w, plant.Ph, Hb=plant.Hb)
        timing["numerics_s"] = time.time() - t_num
    e0_all, err2_all = window_errors(plant, theta0, w_all, ds.sig)
    onestep = one_step(plant, ds, theta0)
    host = host_pass(m, ds, onestep)
    events, ev_note = detect_events(ds, host["tau"], host["tau_scale"], window_err=e0_all)
    notes.append(ev_note)
    contacts = any(bool(np.any(o["ncon"] > 0)) for o in onestep)
    scales = {"tau": host["tau_scale"], "tau_peak": host["tau_peak"], "vel": host["vel_scale"], "Mdiag": host["Mdiag"],
              "fmax": host["fmax"], "dt": ds.dt, "contacts": contacts,
              "events": [(e["g_start"], e["g_end"]) for e in events]}
    lay = build_layout(m, scales, measured)
    assert {k: (s.start, s.stop) for k, s in lay.slices.items()} == {k: (s.start, s.stop) for k, s in lay0.slices.items()}
    plant.layout = lay
    theta0 = lay.neutral.copy()
    # per event (time order), the blocks it overlaps: one event's blocks share a side of the split
    ev_blocks = [[b for b, blk in enumerate(ds.blocks) if blk["log_index"] == e["log_index"]
                  and blk["t_start"] <= e["t_end"] and e["t_start"] <= blk["t_end"]] for e in events]
    tr, ho = assign_split(ds, cfg.heldout_fraction, ev_blocks)
    power_note = heldout_power_note(len(ho), cfg.alpha)
    if power_note:
        notes.append(power_note)
        warnings.warn(power_note, stacklevel=2)
    where = localize(m, ds, onestep, host, err2_all, w_all.mask, events)
    timing["localize_s"] = time.time() - t

    # ---- windows for fitting and scoring
    # fill whole compiled chunks (padding windows cost as much as real ones)
    n_fit = min(len(tr), cfg.max_fit_windows)
    if n_fit > plant.chunk:
        n_fit = (n_fit // plant.chunk) * plant.chunk
    tr_fit = tr[np.unique(np.linspace(0, len(tr) - 1, n_fit).round().astype(int))] if n_fit < len(tr) else tr
    w_tr = ds.windows(tr_fit, plant.Ph, Hb=plant.Hb)
    w_ho = ds.windows(ho, plant.Ph, Hb=plant.Hb)
    e0 = e0_all[ho]
    err2_0 = err2_all[ho]
    gap0 = float(e0.mean())
    # noise floor
    nq_out = len(ds.out_qpos)
    tgt = float(np.mean((ds.noise / ds.sig) ** 2))
    d2, cnt = _noise_propagation(ds, plant, theta0, w_ho, rng)
    prop = float(np.sum(d2 / ds.sig ** 2) / max(cnt.sum(), 1))
    floor = tgt + prop
    # per coordinate: (noise_d / sig_d)^2 + propagated_d, whose mean over d is the scalar floor's
    # target part plus (for equal sample counts) its propagated part
    floor_dims = (ds.noise / ds.sig) ** 2 + d2 / ds.sig ** 2 / np.maximum(cnt, 1)
    # the focused test's coordinates come from the training windows only (module docstring)
    m_tr = w_all.mask[tr]
    train_gap_dims = err2_all[tr].sum((0, 1)) / np.maximum(m_tr.sum((0, 1)), 1)
    # the nominal model's own discretization error (never reads the logged outputs, so all windows)
    if cfg.numerics_refine:
        t_num = time.time()
        nd2, ncnt = (discretization_sums(D_num, ok_num, w_all) if D_num is not None  # every window, simulated above
                     else discretization_error(plant, w_all, refine=cfg.numerics_refine))
        numerics_dims = nd2 / ds.sig ** 2 / np.maximum(ncnt, 1)
        timing["numerics_s"] = timing.get("numerics_s", 0.0) + time.time() - t_num
    else:
        numerics_dims = np.zeros(len(ds.dims))
    over = numerics_dims / np.maximum(floor_dims, 1e-300)
    where["numerics"] = {"refine": int(cfg.numerics_refine), "timestep": float(plant.h),
                         "per_dim": {d: float(v) for d, v in zip(ds.dims, numerics_dims)},
                         "over_noise_floor": {d: float(v) for d, v in zip(ds.dims, over)},
                         "metric": "mean squared difference of the nominal open-loop predictions at the model "
                                   "timestep and at timestep / refine (converged solver), normalized by the "
                                   "signal variance like the gap"}
    big = [d for d, v in sorted(zip(ds.dims, over), key=lambda t: -t[1]) if v > 1.0]
    if cfg.numerics_refine and big:
        notes.append(f"the nominal model's timestep ({plant.h:.3g} s) alone moves its predictions by more than the "
                     f"noise floor in {', '.join(big[:4])}{', ...' if len(big) > 4 else ''} (up to "
                     f"{over.max():.3g}x): part of the gap there is numerical; " +
                     ("it is taken out of the fitted and scored targets to first order (numerics_correct)"
                      if D_num is not None else "a smaller timestep removes it, or numerics_correct=True"))

    # ---- fit candidates
    fcfg = FitConfig(max_iter=cfg.max_iter, gradient=cfg.gradient, refine_starts=cfg.refine_starts)
    x0n = (ds.out_qpos, ds.noise[:nq_out], ds.out_qvel, ds.noise[nq_out:]) if cfg.simex else None
    results: dict[str, dict] = {}
    fits: dict[str, FitResult] = {}
    todo = [e for e in cfg.effects]
    t = time.time()

    def fit_one(eff):
        if eff == "external_disturbance":
            return store.memo(eff, lambda: _fit_disturbance(plant, lay, ds, events, w_ho, ho, e0, err2_0, fcfg))

        def run():
            idx = _free_idx(lay, eff)
            fr = fit_candidate(plant, lay, eff, (eff,), idx, w_tr, ds.sig, fcfg,
                               starts=initial_points(lay, eff, idx, scales, backlash_scan=cfg.backlash_scan),
                               x0_noise=x0n, seed=cfg.seed)
            return (fr, *window_errors(plant, fr.theta, w_ho, ds.sig), {})
        return store.memo(eff, run)

    applicable = [e for e in todo if lay.applicable[e][0]]
    workers = _fit_threads(cfg.fit_workers)
    if 0 < workers < cfg.fit_workers:
        notes.append(f"fit_workers={cfg.fit_workers} capped at {workers}: XLA's CPU thread pool must keep a worker "
                     f"free of the fit threads, or their batched LAPACK calls deadlock (ddc/_xla_flags.py)")
    done = _map_threads(fit_one, applicable, workers,
                        bar=prog(total=len(applicable), desc="fitting effects") if prog else None)
    # the entries (their bootstrap draws use the shared rng) in the library's order, whatever
    # order the fits finished in: the answer does not depend on the thread count
    for eff in todo:
        ok, why = lay.applicable[eff]
        if not ok:
            results[eff] = {"effect": eff, "status": "not_applicable", "reason": why}
            continue
        fr, e_after, err2_after, extra = done[eff]
        fits[eff] = fr
        results[eff] = _entry(fr, lay, e0, e_after, err2_after, err2_0, w_ho.mask, ds, rng, extra)
        results[eff]["_e"] = e_after
        results[eff]["_err2"] = err2_after
        results[eff]["_ed"] = window_errors_per_dim(err2_after, w_ho.mask)[0]
    timing["fit_singles_s"] = time.time() - t

    singles = [r for r in results.values() if r.get("status") == "fitted"]
    for r in singles:
        r["score"] = score_of(r, cfg)

    # ---- pairs
    t = time.time()
    pairs = []
    best_single = max(singles, key=lambda r: r["score"], default=None)
    # pairs only where there is a gap to explain and singles that each explain part of it: the best
    # single explains too little of the gap, or leaves more than the noise can account for
    if (best_single is not None and gap0 > cfg.unexplained_floor_ratio * floor
            and (best_single["shrink"] < cfg.pair_threshold
                 or residual_ratio(best_single["_e"], floor) > cfg.adequacy_ratio)):
        top = [r for r in sorted(singles, key=lambda r: -r["score"]) if r["shrink"] >= 0.5 * cfg.min_shrink
               and r["effect"] != "external_disturbance"][:cfg.pair_top]
        combos = [(a, b) for i, a in enumerate(top) for b in top[i + 1:]]
        bar = prog(combos, desc="fitting pairs") if (prog and combos) else combos
        for a, b in bar:
            name = f"{a['effect']}+{b['effect']}"
            idx = np.concatenate([_free_idx(lay, a["effect"]), _free_idx(lay, b["effect"])])
            base = lay.neutral.copy()
            base[fits[a["effect"]].idx] = fits[a["effect"]].theta[fits[a["effect"]].idx]
            base[fits[b["effect"]].idx] = fits[b["effect"]].theta[fits[b["effect"]].idx]
            s0 = np.clip((base[idx] - lay.lo[idx]) / np.maximum(lay.hi[idx] - lay.lo[idx], 1e-300), 0, 1)

            def run():
                fr = fit_candidate(plant, lay, name, (a["effect"], b["effect"]), idx, w_tr, ds.sig, fcfg,
                                   theta_base=base, starts=[s0], x0_noise=x0n, seed=cfg.seed)
                return (fr, *window_errors(plant, fr.theta, w_ho, ds.sig))
            fr, e_after, err2_after = store.memo(name, run)
            r = _entry(fr, lay, e0, e_after, err2_after, err2_0, w_ho.mask, ds, rng, {})
            r["_e"], r["_err2"] = e_after, err2_after
            better = a if a["shrink"] >= b["shrink"] else b
            r["p_value_vs_best_member"] = signflip_pvalue(better["_e"], e_after, seed=cfg.seed)
            r["_better_shrink"] = better["shrink"]
            r["_better"] = better["effect"]
            r["score"] = score_of(r, cfg)
            fits[name] = fr
            pairs.append(r)
    timing["fit_pairs_s"] = time.time() - t

    # ---- black box
    t = time.time()
    bb = None
    if cfg.blackbox:
        from ddc.gap.blackbox import BlackBoxConfig, fit_blackbox
        bcfg = BlackBoxConfig(hidden=cfg.blackbox_hidden, steps=cfg.blackbox_steps, seed=cfg.seed)
        bbr = fit_blackbox(ds, plant, onestep, tr, ho, theta0, bcfg, progress=prog)
        e_bb = bbr["e_heldout"]
        gap_bb = float(e_bb.mean())
        bb = {"gap_before": gap0, "gap_after": gap_bb, "shrink": 1 - gap_bb / max(gap0, 1e-300),
              "per_dim_after": _per_dim(bbr["err2"], w_ho.mask, ds.dims),
              "shrink_ci": _bootstrap_shrink(e0, e_bb, rng), **{k: v for k, v in bbr.items()
                                                                   if k not in ("e_heldout", "err2")}}
    timing["blackbox_s"] = time.time() - t

    # ---- significance and verdict (pure in the per-window held-out errors: re-derivable from files)
    box = prior_box(lay)
    focus = focus_inputs(*window_errors_per_dim(err2_0, w_ho.mask), floor_dims, numerics_dims, train_gap_dims,
                         ds.dims, cfg.focus_min_ratio, numerics_corrected=cfg.numerics_correct)
    dec = decide(singles, pairs, bb, e0, e_bb if bb else None, floor, gap0, cfg, box, focus)
    t = time.time()
    b0 = dec["best"]
    if (cfg.stability_alpha > 0 and b0 is not None and ("+" not in b0["effect"] or cfg.stability_pairs)
            and b0["effect"] != "external_disturbance"):
        b0["stability"] = _regime_stability(plant, lay, fits[b0["effect"]], w_tr, ds, fcfg, x0n, cfg.seed, workers,
                                            store=store)
        if cfg.stability_position:
            st = _regime_stability(plant, lay, fits[b0["effect"]], w_tr, ds, fcfg, x0n, cfg.seed, workers,
                                   split="position", store=store)
            if st is not None:
                b0["stability_position"] = st
        dec = decide(singles, pairs, bb, e0, e_bb if bb else None, floor, gap0, cfg, box, focus)
    timing["stability_s"] = time.time() - t
    if D_num is None:  # with numerics_correct the note's advice is already taken (the step's error, to first order)
        b_st = dec["best"]
        hint = numerics_drift_hint(b_st, cfg, box, big, param_joints(m, (b_st or {}).get("params", {})))
        if hint:
            notes.append(hint)
    best_effect, reason, best, n_tests, n_pairs, n_fam = (dec[k] for k in ("best_effect", "reason", "best", "n_tests",
                                                                       "n_pairs", "n_family"))
    bb_shrink = bb["shrink"] if bb else float("nan")
    best_phys = max([r for r in singles + pairs], key=lambda r: r["score"], default=None)
    expl = max([0.0, bb_shrink if bb else 0.0] + ([best["shrink"]] if best else []))
    best_pair = max([p for p in pairs if p["significant"]], key=lambda r: r["score"], default=None)

    # ---- ranking: decide()'s order, then the not applicable
    ranking = [{k: v for k, v in r.items() if not k.startswith("_")} for r in dec["ranked"]]
    ranking += [r for r in results.values() if r.get("status") == "not_applicable"]

    # ---- how far
    def how(r):
        if r is None:
            return None
        pd0 = _per_dim(err2_0, w_ho.mask, ds.dims)
        pd1 = _per_dim(r["_err2"], w_ho.mask, ds.dims)
        return {"effect": r["effect"], "gap_before": gap0, "gap_after": r["gap_after"], "shrink": r["shrink"],
                "shrink_ci": r["shrink_ci"], "per_dim": {d: {"before": pd0[d], "after": pd1[d],
                                                             "shrink": 1 - pd1[d] / max(pd0[d], 1e-300)}
                                                         for d in ds.dims}}

    win_rec = best if best is not None else None
    how_far = {"gap_before": gap0, "noise_floor": floor, "noise_floor_target": tgt, "noise_floor_propagated": prop,
               "gap_before_over_floor": gap0 / max(floor, 1e-300),
               "best_residual_over_floor": win_rec["residual_ratio"] if win_rec is not None else None,
               "best": how(win_rec), "best_pair": how(best_pair),
               "best_physical_candidate": how(best_phys),
               "per_dim_before": _per_dim(err2_0, w_ho.mask, ds.dims),
               "metric": "mean over held-out windows of the mean squared error normalized per dimension by the "
                         "signal std (open loop from the logged window start)"}

    decision = {"best_effect": best_effect, "reason": reason, "alpha": cfg.alpha, "n_tests": n_tests,
                "alternatives": dec["alternatives"], "partial": dec["partial"], "focus": dec["focus"],
                "adequacy_fallback": dec["adequacy_fallback"], "rules": decision_rules(cfg, n_fam, n_tests, n_pairs)}
    splits = {"rule": "consecutive windows form time blocks; whole blocks are held out (evenly spread); blocks "
                      "with events alternate held-out/train", "window_steps": ds.W, "window_s": ds.W * ds.dt,
              "stride_steps": ds.W, "heldout_fraction_requested": cfg.heldout_fraction,
              "blocks": [{k: v for k, v in b.items() if k != "windows"} | {"n_windows": len(b["windows"])}
                         for b in ds.blocks],
              "train_windows": int(len(tr)), "fit_windows": int(len(tr_fit)), "heldout_windows": int(len(ho))}
    all_notes = [n for lg in L for n in (f"log {lg.name!r}: {x}" for x in lg.notes)] + notes
    timing["total_s"] = time.time() - t_start
    timing["fits_resumed"] = store.resumed
    if store.resumed_foreign:
        timing["fits_resumed_other_versions"] = store.resumed_foreign
    verdict = dec["verdict"]
    data = {
        "best_effect": best_effect,
        "verdict": verdict,
        "decision": decision,
        "ranking": ranking,
        "explainable_fraction": float(expl),
        "blackbox": bb,
        "where": where,
        "how_far": how_far,
        "splits": splits,
        "model": {"source": model_desc, "nq": m.nq, "nv": m.nv, "nu": m.nu, "timestep": plant.h,
                  "n_substeps": plant.n_substeps, "log_dt": ds.dt},
        "logs": [lg.summary() for lg in L],
        "dims": ds.dims,
        "notes": all_notes,
        "config": asdict(cfg) | {"effects": list(cfg.effects)},
        "effects_library": {k: asdict(v) for k, v in EFFECTS.items()},
        "priors": {n: [float(lo), float(hi)] for n, lo, hi in zip(lay.names, lay.lo, lay.hi)
                   if not n.startswith("external_disturbance[pulse") or any(
                       n.startswith(f"external_disturbance[pulse{k}.") for k in range(len(events)))},
        "neutral": {n: float(v) for n, v in zip(lay.names, lay.neutral) if not n.startswith("external_disturbance")},
        "timing": timing,
        "versions": _versions(),
    }
    arrays = {"err2_before": err2_0, "mask": w_ho.mask, "e_before": e0, "dims": ds.dims, "dt": ds.dt,
              "floor_dims": floor_dims, "train_gap_dims": train_gap_dims, "numerics_dims": numerics_dims,
              "results": {r["effect"]: {"err2": r["_err2"], "e": r["_e"]} for r in singles + pairs},
              "blackbox_err2": None, "host": host, "ds": ds, "onestep": onestep, "plant": plant, "layout": lay,
              "fits": fits, "model": m, "heldout": ho, "train": tr}
    if bb is not None:
        arrays["blackbox_err2"] = bbr["err2"]
        arrays["blackbox_e"] = e_bb
    if best is not None:
        th = fits[best["effect"]].theta
        ob = one_step(plant, ds, th)
        arrays["signature"] = _signature(m, ds, onestep, ob)
    diag = Diagnosis(data=jsonable(data), arrays=arrays)
    if out is not None:
        diag.write(out)
    return diag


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
                      if cfg.stability_alpha > 0 else "off")}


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
           box: dict | None = None, focus: dict | None = None) -> dict:
    """Significance of every candidate and the verdict (rules in the module docstring).

    Pure in its inputs: candidate entries (``effect, shrink, gap_before, gap_after, score`` and
    ``"_e"``, the ``[n]`` held-out window errors; ``external_disturbance`` with its F-test
    ``p_value``; pairs with ``p_value_vs_best_member`` and ``"_better_shrink"``), the black box
    entry and its window errors ``e_bb``, the nominal window errors ``e0``, the noise floor and the
    nominal gap. Sets ``p_value``, ``p_adjusted`` and ``significant`` on the entries and returns
    ``{best_effect, verdict, reason, best, ranked, n_tests, n_pairs, n_family, alternatives, partial}`` (``ranked``: the
    fitted entries in ranking order). :func:`redecide` feeds it from a written diagnosis, so the
    decision can be re-derived (another ``alpha``, say) without refitting. ``box``: parameter name
    -> ``(lo, hi, neutral)`` of the prior (for :func:`far_bound`; without it nothing is at a bound).
    Sets ``residual_ratio`` and ``at_far_bound`` on every fitted entry. ``focus``: the inputs of
    the focused test (:func:`focused_evidence`; entries then carry ``_ed``), or ``None`` (no
    focused test); the returned ``focus`` summarizes it (``None`` when it did not run).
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
    elif _drifted(best) and cfg.stability_decides:
        best_effect = "unexplained"
        reason = (f"{best['effect']} reduces the held-out gap by {best['shrink']:.1%}, but {_drift_text(best, cfg, box)}: "
                  f"the gap follows a law the library lacks")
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
        if _drifted(best):
            reason += f"; caution: {_drift_text(best, cfg, box)} (possibly a look-alike of a law the library lacks)"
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
            "partial": partial, "focus": focus_info, "adequacy_fallback": fallback}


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


def _drifted(r: dict) -> str | None:
    """The first stability record of ``r`` (speed, then position) that drifts, else None."""
    return next((k for k in ("stability", "stability_position") if r.get(k) and r[k].get("drift")), None)


def numerics_drift_hint(r: dict | None, cfg: DiagnoseConfig, box: dict | None, flagged: Sequence[str],
                        joints_of: dict) -> str | None:
    """A note for a drift that may be the model's own timestep rather than a missing law.

    ``r``: the answer's candidate entry (with its stability records); ``flagged``: the coordinates
    (``"qpos:<joint>"``, ``"qvel:<joint>"``) where ``where["numerics"]`` exceeds the noise floor;
    ``joints_of``: parameter name -> the joints it acts on directly. When the parameter that
    dominates the drift (the largest whitened difference, as in the reason) acts on a flagged
    joint, the step's error, which grows with speed, can make the halves differ (rc_car-34-005 at
    60 s: a drive gain fitted to 1.272 of 1.283, "unexplained" by the steering servos' gains,
    which absorb the 5 ms step's error). The decision is not changed; the note says what to try.
    """
    key = _drifted(r) if r else None
    if key is None:
        return None
    st = r[key]
    name = st["names"][int(_whitened(st, box, cfg.bound_tol, cfg.stability_edge_sd)["dominant"])]
    joints = list(joints_of.get(name, ()))
    hit = [d for d in flagged if d.split(":", 1)[-1] in joints]
    if not hit:
        return None
    return (f"the drift of {r['effect']} is largest in {name}, which acts on {', '.join(joints)}, where the nominal "
            f"model's own timestep moves the predictions by more than the noise floor ({', '.join(hit)}): the "
            f"drift may be the step's error, not a missing law; diagnose again with numerics_correct=True "
            f"(--numerics-correct) or a smaller timestep")


def param_joints(m: mujoco.MjModel, names) -> dict:
    """``{name: [joint]}``: the named joint each parameter ``"effect[target]"`` acts on directly, the
    target joint or the joint an actuator target drives (``"backlash[elbow_motor.gap]"`` -> the
    elbow's, by :func:`actuator_joint_names`, as the position split maps them); ``[]`` for bodies and
    global parameters."""
    act_joint = actuator_joint_names(m)
    out = {}
    for name in names:
        out[name] = []
        if "[" not in name:
            continue
        target = name[name.index("[") + 1:name.rindex("]")]
        for cand in (target, target.rsplit(".", 1)[0]):
            if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, cand) >= 0:
                out[name] = [cand]
                break
            if cand in act_joint:
                out[name] = [act_joint[cand]]
                break
    return out


def _drift_text(r: dict, cfg: DiagnoseConfig, box: dict | None = None) -> str:
    key = _drifted(r) or "stability"
    st = r[key]
    w = _whitened(st, box, cfg.bound_tol, cfg.stability_edge_sd)
    j = int(w["dominant"])
    halves = "the low- and the high-position" if key == "stability_position" else "the slow and the fast"
    return (f"its fit differs between {halves} half of the data (chi2 p = {w['p']:.2g}, "
            f"difference {w['rel']:.2f} of its size; most in {st['names'][j]}: {st['slow'][j]:.4g} vs "
            f"{st['fast'][j]:.4g}, {st['z'][j]:.1f} sd)")


def _whitened(st: dict, box: dict | None = None, tol: float = 0.02, edge_sd: float = 0.0) -> dict:
    """Chi-square and relative norm of a :func:`_regime_stability` record (module docstring).

    ``box``: parameter name -> ``(lo, hi, neutral)`` (as for :func:`decide`); deviations are taken
    from the neutral value clipped into its box (a saturation's +inf is the top of its box). Without
    a box for every parameter, neutral is 0 and no edge is known.
    Parameters that either half fitted within ``tol`` of a prior-box edge are left out: a
    Gauss–Newton sd at an active bound is one-sided and can be arbitrarily small (seed-2 cartpole:
    a slider sensor bias without effect went from −0.05 to +0.05, both edges, at "10⁴ sd").
    With ``edge_sd > 0`` only those also within ``edge_sd`` of that half's sds of the edge (the
    record's ``sd_slow``/``sd_fast``; records without them keep the box rule alone).
    """
    from scipy import stats

    slow, fast = np.asarray(st["slow"], float), np.asarray(st["fast"], float)
    neu = np.zeros_like(slow)
    if "sd_slow" in st:
        sc = _halves_sd(st["sd_slow"], st["sd_fast"])
    else:  # records written before the sds were stored: z = |slow - fast| / s
        sc = np.abs(slow - fast) / np.maximum(np.asarray(st["z"], float), 1e-300)
    ok = np.isfinite(sc) & (sc > 0)
    if box and all(n in box for n in st["names"]):
        lo, hi, neu = (np.array([box[n][i] for n in st["names"]], float) for i in range(3))
        neu = np.clip(neu, lo, hi)
        w = np.maximum(hi - lo, 1e-300)
        sds = ((np.asarray(st["sd_slow"], float), np.asarray(st["sd_fast"], float))
               if edge_sd > 0 and "sd_slow" in st else (None, None))
        for v, sd in zip((slow, fast), sds):
            pos = (v - lo) / w
            near = (pos <= tol) | (pos >= 1 - tol)
            if sd is not None:  # an sd of inf/nan (no effect) cannot place the value away from the edge
                dist = np.minimum(v - lo, hi - v)
                with np.errstate(over="ignore"):
                    near &= ~(dist >= edge_sd * np.nan_to_num(sd, nan=np.inf, posinf=np.inf))
            ok &= ~near
    if not ok.any():
        return {"chi2": 0.0, "dof": 0, "p": 1.0, "rel": 0.0, "dominant": 0}
    a, b = (slow - neu)[ok] / sc[ok], (fast - neu)[ok] / sc[ok]
    d = a - b
    chi2 = float(d @ d)
    rel = float(np.linalg.norm(d) / max((np.linalg.norm(a) + np.linalg.norm(b)) / 2, 1e-300))
    return {"chi2": chi2, "dof": int(ok.sum()), "p": float(stats.chi2.sf(chi2, int(ok.sum()))), "rel": rel,
            "dominant": int(np.flatnonzero(ok)[np.argmax(np.abs(d))])}


def drifts(st: dict, cfg: DiagnoseConfig, box: dict | None = None) -> bool:
    """The regime-stability rule on a :func:`_regime_stability` record (module docstring;
    ``box`` as for :func:`decide`)."""
    if not cfg.stability_alpha > 0:
        return False
    w = _whitened(st, box, cfg.bound_tol, cfg.stability_edge_sd)
    return bool(w["dof"] > 0 and w["p"] < cfg.stability_alpha and w["rel"] > cfg.stability_rel)


def stability_weights(lay, fr: FitResult, dims) -> dict:
    r"""Weights of the measured velocity channels in the stability split of ``fr``'s effect.

    A per-dof effect (:data:`ddc.gap.effects.PER_DOF_EFFECTS`) is split by the speed of the dofs that carry it:
    the weight of dof ``j`` is :math:`z_j^2 = ((\theta_j - \theta_{0,j}) / sd_j)^2`, the squared
    whitened deviation of its fitted parameter from neutral (normalized to sum 1). A look-alike
    law shows in that dof's own speed (quadratic drag on a cart's slider, fitted as viscous
    damping, differed by 1–18 % between halves split by the speed of all joints, which the
    pole's swing dominates). A pair (``fr.effects`` of two) is split by its per-dof members' dofs.
    Returns ``{"qvel:<joint>": weight}``; empty (all measured velocities alike) when no member is
    per-dof, or when no carrying dof's velocity is measured.
    """
    return _z2_weights(lay, fr, dims, dict.fromkeys(PER_DOF_EFFECTS, lambda joint: f"qvel:{joint}"))


def _z2_weights(lay, fr: FitResult, dims, channels: dict) -> dict:
    """``{channel(target): Σ z²}`` over the parameters of ``fr``'s member effects (a single effect
    is its own one member) that ``channels`` maps (effect name -> ``channel(target)``, ``target``
    the model object of ``lay.index`` the parameter acts on; None for no channel), restricted to
    measured ``dims``, normalized to sum 1."""
    sd = np.nan_to_num(np.asarray(fr.sd, float), nan=np.inf)
    z2 = ((fr.theta[fr.idx] - lay.neutral[fr.idx]) / np.maximum(sd, 1e-300)) ** 2
    w = {}
    for eff in fr.effects:
        if eff not in channels:
            continue
        sl, targets = lay.slices[eff], lay.index[eff]
        for k, i in enumerate(fr.idx):
            if sl.start <= int(i) < sl.stop:
                ch = channels[eff](targets[int(i) - sl.start])
                if ch in dims and np.isfinite(z2[k]) and z2[k] > 0:
                    w[ch] = w.get(ch, 0.0) + float(z2[k])
    tot = sum(w.values())
    return {c: v / tot for c, v in w.items()} if tot > 0 else {}


def window_speeds(y, mask, dims, sig, weights: dict | None = None) -> np.ndarray:
    r"""Speed of each window for the stability split: ``[n]`` from outputs ``y [n, T, ny]``.

    :math:`\sqrt{\sum_c w_c \overline{(v_c/\sigma_c)^2}}` over the measured velocity channels
    ``c`` (``dims`` ``"qvel:..."``), means over each window's valid steps (``mask``), with the
    ``weights`` of :func:`stability_weights`; without weights, the RMS over all velocity channels
    and steps (every channel alike).
    """
    y, mask = np.asarray(y, float), np.asarray(mask, float)
    vc = np.array([d.startswith("qvel:") for d in dims])
    v = y[:, :, vc] / np.asarray(sig, float)[vc]
    mk = mask[:, :, vc]
    if not weights:
        return np.sqrt(np.sum(v * v * mk, axis=(1, 2)) / np.maximum(mk.sum(axis=(1, 2)), 1))
    wv = np.array([weights.get(d, 0.0) for d, is_v in zip(dims, vc) if is_v])
    per = np.sum(v * v * mk, axis=1) / np.maximum(mk.sum(axis=1), 1)  # [n, nyv]
    return np.sqrt(per @ wv)


#: effects whose parameters each sit on one joint (its dof, its actuator's joint, its sensor), so
#: that the windows can be split by where that joint is (``stability_position``)
POSITION_SPLIT_EFFECTS = PER_DOF_EFFECTS + ("actuator_gain", "actuator_bias", "sensor_bias")


def actuator_joint_names(mj) -> dict:
    """``{actuator: joint}`` for the actuators that drive a named joint, the actuators by the names
    the layout gives them (``effects._name``: ``"actuator<i>"`` when unnamed); a log can only
    measure a named joint."""
    out = {}
    for a in range(mj.nu):
        j = actuator_joint(mj, a)
        jn = None if j is None else mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, j)
        if jn is not None:
            out[_name(mj, mujoco.mjtObj.mjOBJ_ACTUATOR, a, "actuator")] = jn
    return out


def position_weights(lay, fr: FitResult, dims, mj) -> dict:
    r"""Weights of the measured position channels in the position split of ``fr``'s effect.

    Each parameter of a :data:`POSITION_SPLIT_EFFECTS` effect acts on one joint (a dof's joint,
    an actuator's transmission joint, a sensor's joint); the weight of joint ``j`` is the summed
    :math:`z^2` of its parameters (as in :func:`stability_weights`), normalized to sum 1; a pair
    counts the parameters of its members that are such effects. Returns ``{"qpos:<joint>": weight}``;
    empty when no member is such an effect, for actuators without a joint transmission, or when no
    carrying joint's position is measured.
    """
    act_joint = actuator_joint_names(mj)

    def by_actuator(act):
        return f"qpos:{act_joint[act]}" if act in act_joint else None

    def by_joint(joint):  # dof and sensor targets are joint names
        return f"qpos:{joint}"

    return _z2_weights(lay, fr, dims, {e: by_actuator if e.startswith("actuator_") else by_joint
                                       for e in POSITION_SPLIT_EFFECTS})


def window_positions(y, mask, dims, sig, weights: dict) -> np.ndarray:
    r"""Position of each window for the position split: ``[n]``, :math:`\sum_c w_c \bar q_c / \sigma_c`
    over the measured position channels ``c`` of ``weights`` (:func:`position_weights`), the means
    over each window's valid steps (signed: a spring or a cogging torque acts by where the joint is)."""
    y, mask = np.asarray(y, float), np.asarray(mask, float)
    cols = [i for i, d in enumerate(dims) if d in weights]
    wv = np.array([weights[dims[i]] for i in cols])
    q = y[:, :, cols] / np.asarray(sig, float)[cols]
    mk = mask[:, :, cols]
    mean = np.sum(q * mk, axis=1) / np.maximum(mk.sum(axis=1), 1)  # [n, c]
    return mean @ wv


def _halves_sd(sd_slow, sd_fast) -> np.ndarray:
    """``sqrt(sd_slow² + sd_fast²)`` per parameter, the sd of the halves' difference; inf (no
    overflow warning) where a parameter without effect has its sd stored as float max."""
    with np.errstate(over="ignore"):
        return np.hypot(np.asarray(sd_slow, float), np.asarray(sd_fast, float))


def _regime_stability(plant, lay, fr: FitResult, w, ds, fcfg, x0n, seed, workers: int = 1,
                      split: str = "speed", store=None) -> dict | None:
    """Refit ``fr``'s effect on the slower and the faster half of the training windows ``w`` (the
    two refits in ``workers`` threads: the full fit has compiled what they call).
    ``split="position"``: on the windows of lower and of higher position of the joints that carry
    it (:func:`position_weights`, :func:`window_positions`; the record's ``slow``/``fast`` are then
    the low and the high half); None when the effect has no such joint. ``store``: a
    :class:`~ddc.gap.checkpoint.FitStore` that keeps the two refits.

    Speed of a window: :func:`window_speeds` with :func:`stability_weights` (the speed of the dofs
    that carry a per-dof effect; else all measured velocities normalized by their scales).
    Both refits start at the full fit. Records the halves' values and Gauss–Newton sds, and per
    parameter ``j`` (deviation from neutral ``Δ``) ``z_j = |Δ_slow − Δ_fast| / sqrt(sd_slow² +
    sd_fast²)`` and ``rel_j = |Δ_slow − Δ_fast| / ((|Δ_slow| + |Δ_fast|) / 2)`` for the report;
    :func:`drifts` decides on their whitened norms.
    """
    if split == "position":
        wts = position_weights(lay, fr, ds.dims, plant.mj)
        if not wts:
            return None
        stat = window_positions(w.y, w.mask, ds.dims, ds.sig, wts)
    else:
        wts = stability_weights(lay, fr, ds.dims)
        stat = window_speeds(w.y, w.mask, ds.dims, ds.sig, wts)
    order = np.argsort(stat, kind="stable")
    half = w.n // 2
    idx = fr.idx
    out = {"split": split, "split_weights": wts, "names": [lay.names[i] for i in idx],
           "n_windows": [int(half), int(w.n - half)], f"{split}_median": float(np.median(stat))}
    subs = (order[:half], order[half:])

    def half_fit(k):
        def run():
            return fit_candidate(plant, lay, fr.name, fr.effects, idx, w.take(np.sort(subs[k])), ds.sig,
                                 fcfg, starts=[fr.s], x0_noise=x0n, seed=seed)
        return run() if store is None else store.memo(f"stability/{split}/{fr.name}/{k}", run)
    refit = _map_threads(half_fit, [0, 1], workers, first_alone=False)
    th = [refit[k].theta[idx] - lay.neutral[idx] for k in (0, 1)]
    sd = [np.nan_to_num(np.asarray(refit[k].sd, float), nan=np.inf) for k in (0, 1)]
    diff = np.abs(th[0] - th[1])
    out["slow"] = (th[0] + lay.neutral[idx]).tolist()
    out["fast"] = (th[1] + lay.neutral[idx]).tolist()
    out["sd_slow"], out["sd_fast"] = sd[0].tolist(), sd[1].tolist()
    out["z"] = (diff / np.maximum(_halves_sd(*sd), 1e-300)).tolist()
    out["rel"] = (diff / np.maximum((np.abs(th[0]) + np.abs(th[1])) / 2, 1e-300)).tolist()
    return out


def redecide(diag_dir, config: DiagnoseConfig | None = None, **overrides) -> dict:
    """Re-derive the decision of a written diagnosis (``diagnosis.json`` + ``heldout_errors.npz``
    in ``diag_dir``) under ``config`` / ``overrides`` (decision fields only: ``alpha``,
    ``min_shrink``, ...; fits are not redone). Returns the updated ``diagnosis.json`` data: the
    candidates' p-values and significance, ``best_effect``, ``verdict``, the decision's reason and
    the ranking order; ``how_far`` keeps the written numbers."""
    import dataclasses
    import json

    d = Path(diag_dir)
    data = json.loads((d / "diagnosis.json").read_text())
    z = np.load(d / "heldout_errors.npz")
    base = dict(data.get("config") or {})
    base["effects"] = tuple(base.get("effects") or EFFECT_NAMES)
    known = {f.name for f in dataclasses.fields(DiagnoseConfig)}
    cfg = config or DiagnoseConfig(**{k: v for k, v in base.items() if k in known})
    if overrides:
        cfg = dataclasses.replace(cfg, **overrides)
    fitted = [r for r in data["ranking"] if r.get("status") == "fitted"]
    by = {r["effect"]: r for r in fitted}
    neutral = data.get("neutral") or {}
    box = {n: (lo, hi, neutral[n] if n in neutral else _neutral_of(n, lo, hi))
           for n, (lo, hi) in (data.get("priors") or {}).items()}
    for r in fitted:
        r["_e"] = np.asarray(z[f"e_after:{r['effect']}"], float)
        if f"ed_after:{r['effect']}" in z.files:
            r["_ed"] = np.asarray(z[f"ed_after:{r['effect']}"], float)
    # the focused test needs the per-coordinate errors and the training gap (diagnoses written
    # before they were stored cannot run it)
    focus = None
    if all(k in z.files for k in ("ed_before", "ed_count", "floor_dims", "train_gap_dims")):
        focus = focus_inputs(z["ed_before"], z["ed_count"], z["floor_dims"],
                             z["numerics_dims"] if "numerics_dims" in z.files else 0.0, z["train_gap_dims"],
                             [str(d) for d in z["dims"]] if "dims" in z.files else None, cfg.focus_min_ratio,
                             numerics_corrected=cfg.numerics_correct)
    singles = [r for r in fitted if "+" not in r["effect"]]
    pairs = [r for r in fitted if "+" in r["effect"]]
    for r in pairs:
        r["_better_shrink"] = max(by[m]["shrink"] for m in r["effects"])
        r["_better"] = max(r["effects"], key=lambda m: by[m]["shrink"])
    # blackbox=False: decide as if the black box had not been fitted (its entry stays in the data)
    bb = data.get("blackbox") if cfg.blackbox else None
    e_bb = np.asarray(z["e_after:blackbox"], float) if (bb and "e_after:blackbox" in z.files) else None
    hf = data["how_far"]
    dec = decide(singles, pairs, bb if e_bb is not None else None, np.asarray(z["e_before"], float), e_bb,
                 hf["noise_floor"], hf["gap_before"], cfg, box, focus)
    for r in fitted:
        r.pop("_e", None)
        r.pop("_ed", None)
        r.pop("_eF", None)
        r.pop("_better_shrink", None)
        r.pop("_better", None)
    data["ranking"] = dec["ranked"] + [r for r in data["ranking"] if r.get("status") != "fitted"]
    data["best_effect"] = dec["best_effect"]
    data["verdict"] = dec["verdict"]
    data["decision"] = dict(data.get("decision") or {}, best_effect=dec["best_effect"], reason=dec["reason"],
                            alpha=cfg.alpha, n_tests=dec["n_tests"], redecided=True, alternatives=dec["alternatives"],
                            partial=dec["partial"], focus=dec["focus"], adequacy_fallback=dec["adequacy_fallback"],
                            rules=decision_rules(cfg, dec["n_family"], dec["n_tests"], dec["n_pairs"]))
    if isinstance(data.get("how_far"), dict):
        data["how_far"]["best_residual_over_floor"] = dec["best"]["residual_ratio"] if dec["best"] else None
    return jsonable(data)


def _neutral_of(name: str, lo: float, hi: float) -> float:
    """Neutral value of a parameter of a diagnosis written before ``neutral`` was recorded (the
    conventions of ``ddc.gap.effects.build_layout``)."""
    eff = name.split("[", 1)[0]
    if eff in ("actuator_gain", "ground_friction"):
        return 1.0
    if eff == "actuator_saturation":
        return math.inf
    if eff == "backlash" and name.endswith(".rotor_inertia]"):
        return lo + 0.019 / 0.199 * (hi - lo)  # 0.02 of the dof inertia in a [0.001, 0.2] box
    return 0.0


def _signature(m, ds, onestep_nom, onestep_eff):
    """Implied force of the data vs the fitted effect's predicted extra force (one step, nominal states)."""
    d = mujoco.MjData(m)
    out = []
    res = np.zeros(m.nv)
    for li in range(len(ds.logs)):
        Q, V, U = ds.qpos[li], ds.qvel[li], ds.ctrl[li]
        T = Q.shape[0]
        te = np.zeros((T - 1, m.nv))
        for t in range(T - 1):
            d.qpos[:] = Q[t]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_crb(m, d)
            dv = (onestep_eff[li]["qvel"][t] - onestep_nom[li]["qvel"][t]) * ds.meas_v[li]
            mujoco.mj_mulM(m, d, res, dv)
            te[t] = res / ds.dt
        out.append(te)
    return out


def _free_idx(lay, eff) -> np.ndarray:
    """The entries of θ an effect's fit moves: all of its own, except those the model's structure makes
    inert (a gain, limit or offset on an actuator that produces no force, an offset on one whose
    gain is not fixed: the simulator ignores it; backlash, gap and rotor, where there is no geared
    joint; the pulse slots beyond the events found)."""
    idx = lay.indices(eff)
    sz = lay.sizes
    if eff in ("actuator_gain", "actuator_saturation"):
        keep = sz.get("act_live")  # layouts of diagnoses written before the masks were stored keep all
    elif eff == "actuator_bias":
        keep = sz.get("act_fixed")
    elif eff == "backlash":  # θ holds the nu gaps, then the nu rotor inertias
        keep = np.concatenate([sz["bl_ok"], sz["bl_ok"]])
    elif eff == "external_disturbance":  # K_EVENTS slots of (a force per dof, centre, width)
        keep = np.arange(len(idx)) < sz["n_events"] * (sz["nv"] + 2)
    else:
        keep = None
    return idx if keep is None else idx[np.asarray(keep, bool)]


def _fit_disturbance(plant, lay, ds, events, w_ho, ho, e0, err2_0, fcfg):
    """Fit pulses on the windows overlapping events (nuisance); held-out errors with C_p optimism."""
    nv = lay.sizes["nv"]
    s0 = lay.slices["external_disturbance"].start
    near = []
    for g in range(ds.n_windows):
        li, st = int(ds.win_log[g]), int(ds.win_start[g])
        tg0, tg1 = ds.tglob[li][st], ds.tglob[li][min(st + ds.W, len(ds.tglob[li]) - 1)]
        for e in events:
            if e["log_index"] == li and e["g_start"] - 0.1 <= tg1 and tg0 <= e["g_end"] + 0.1:
                near.append(g)
                break
    near = np.asarray(sorted(set(near)), int)
    w_ev = ds.windows(near, plant.Ph, Hb=plant.Hb)
    idx = _free_idx(lay, "external_disturbance")
    base = lay.neutral.copy()
    for k, e in enumerate(events[:lay.sizes["n_events"]]):
        base[s0 + k * (nv + 2): s0 + k * (nv + 2) + nv] = np.clip(e["mean_force"], lay.lo[s0 + k * (nv + 2):
                                                                  s0 + k * (nv + 2) + nv],
                                                                 lay.hi[s0 + k * (nv + 2): s0 + k * (nv + 2) + nv])
    s_init = np.clip((base[idx] - lay.lo[idx]) / np.maximum(lay.hi[idx] - lay.lo[idx], 1e-300), 0, 1)
    s_zero = s_init.copy()
    for k in range(lay.sizes["n_events"]):
        for j in range(nv):
            i = list(idx).index(s0 + k * (nv + 2) + j)
            s_zero[i] = (0 - lay.lo[idx[i]]) / (lay.hi[idx[i]] - lay.lo[idx[i]])
    fr = fit_candidate(plant, lay, "external_disturbance", ("external_disturbance",), idx, w_ev, ds.sig, fcfg,
                       theta_base=base, starts=[s_init, s_zero])
    e_after, err2_after = window_errors(plant, fr.theta, w_ho, ds.sig)
    # significance: a paired test over held-out windows has no power for one or two affected
    # windows, so the pulses are tested where they were fitted (F-test of the nested fit, samples
    # treated as independent) on top of the robust event detection
    from scipy import stats
    _, err2_ev0 = window_errors(plant, lay.neutral, w_ev, ds.sig)
    sse0, sse1 = float(np.sum(err2_ev0)), float(fr.cost)
    n_res, p_par = float(np.sum(w_ev.mask)), len(idx)
    F = ((sse0 - sse1) / p_par) / max(sse1 / max(n_res - p_par, 1.0), 1e-300)
    p_f = float(stats.f.sf(F, p_par, max(n_res - p_par, 1.0))) if sse0 > sse1 else 1.0
    # C_p optimism on the held-out windows that took part in the fit
    n_elem = float(np.sum(w_ev.mask))
    sig2 = fr.cost / max(n_elem, 1.0)
    opt = 2.0 * len(idx) * sig2 / max(n_elem, 1.0)
    in_fit = np.isin(ho, near)
    e_after = e_after + opt * in_fit
    err2_after = err2_after + opt * in_fit[:, None, None] * w_ho.mask
    extra = {"fit_windows": int(len(near)), "cp_optimism_per_element": float(opt),
             "heldout_windows_in_fit": int(in_fit.sum()), "p_value_rule": "F-test of the pulse fit on its windows",
             "p_value": p_f, "sse_fit_windows_before": sse0, "sse_fit_windows_after": sse1,
             "events": [{"log": e["log"], "t_start": e["t_start"], "t_end": e["t_end"]} for e in events]}
    return fr, e_after, err2_after, extra


def _entry(fr: FitResult, lay, e0, e1, err2_1, err2_0, mask, ds, rng, extra) -> dict:
    gap0 = float(np.mean(e0))
    gap1 = float(np.mean(e1))
    shrink = 1 - gap1 / max(gap0, 1e-300)
    idx = fr.idx
    names = [lay.names[i] for i in idx]
    pd0 = _per_dim(err2_0, mask, ds.dims)
    pd1 = _per_dim(err2_1, mask, ds.dims)
    r = {"effect": fr.name, "status": "fitted", "effects": list(fr.effects), "n_params": int(len(idx)),
         "n_effective": int(len(idx) - (int(np.sum(fr.inert)) if fr.inert is not None else 0)),
         "params": {n: float(fr.theta[i]) for n, i in zip(names, idx)},
         "params_ci": {n: [float(a), float(b)] for n, a, b in zip(names, fr.ci_lo, fr.ci_hi)},
         "params_sd": {n: float(s) for n, s in zip(names, fr.sd)},
         "units": {n: lay.unit[i] for n, i in zip(names, idx)},
         "gap_before": gap0, "gap_after": gap1, "shrink": float(shrink),
         "shrink_ci": _bootstrap_shrink(np.asarray(e0), np.asarray(e1), rng),
         "p_value": extra.get("p_value"),  # set with the family's max-T test in diagnose()
         "shrink_per_dim": {d: 1 - pd1[d] / max(pd0[d], 1e-300) for d in ds.dims},
         "identifiable": not any("identif" in w for w in fr.warnings), "warnings": list(fr.warnings),
         "fit": {"train_cost_start": fr.cost_start, "train_cost": fr.cost, "iterations": fr.n_iter,
                 "status": fr.status, "zero_order_columns": fr.fd_columns, "cond": fr.cond,
                 "time_s": fr.time_s, "windows": fr.n_windows, "simex": fr.simex}}
    r.update(extra)
    return r
