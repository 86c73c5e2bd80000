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
7. decide (``ddc.gap.decide``, pure in the per-window held-out errors, so :func:`redecide`
   re-derives it from a written diagnosis) and report (``ddc.gap.report``).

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

Decision rules
--------------
``ddc.gap.decide`` (significance, ranking, pairs, "none" and "unexplained", adequacy,
alternatives, localized and focused evidence) and ``ddc.gap.stability`` (the regime-stability
check); both are documented in ``diagnosis.json["decision"]``.
"""
from __future__ import annotations

import copy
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
from ddc.gap._threads import fit_threads, map_threads
from ddc.gap.checkpoint import FitStore, fingerprint_of, fingerprint_parts
from ddc.gap.dataset import Dataset, assign_split, build_dataset
from ddc.gap.decide import decide, decision_rules, focus_inputs, prior_box, residual_ratio, score_of
from ddc.gap.effects import EFFECT_NAMES, EFFECTS, build_layout
from ddc.gap.fit import (FitConfig, FitResult, fit_candidate, initial_points, signflip_pvalue, window_errors,
                         window_errors_per_dim)
from ddc.gap.localize import detect_events, host_pass, localize, one_step
from ddc.gap.logs import Log, load_log
from ddc.gap.shape import force_shape
from ddc.gap.simulate import Plant, discretization_error, discretization_offsets, discretization_sums
from ddc.gap.stability import numerics_drift_hint, param_joints, regime_stability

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
    shape_z, shape_min_weight, shape_min_share, shape_power_share: the law-shape check
      (:mod:`ddc.gap.shape`): a viscous-damping answer is ``"unexplained"`` when a joint carrying at
      least ``shape_min_weight`` of its fit's whitened deviation has a nominal implied force with a
      dissipative quadratic speed term at ``shape_z`` standard errors that carries at least
      ``shape_min_share`` of the speed-dependent force, or an unmodelled power with a dissipative
      cubic term at ``shape_z`` that carries at least ``shape_power_share`` of it (a quadratic drag's
      look-alike); ``where["shape"]`` has every measured joint's regressions whatever the setting.
      ``shape_z = 0`` turns the check off.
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
    sim_substeps: the nominal model and every candidate are simulated at ``opt.timestep /
      sim_substeps`` (1: the model's own step). Where ``where["numerics"]`` shows the model's step
      alone moving its predictions by many noise floors, every effect is otherwise fitted on top of
      that error, and can be bent by it (the quadruped at 5 ms, ``docs/gap.md``); a divisor removes
      the error at the cost of as many more physics steps per fit.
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
    shape_z: float = 5.0
    shape_min_weight: float = 0.05
    shape_min_share: float = 0.5
    shape_power_share: float = 0.75
    focus_alpha: float = 0.005
    focus_min_ratio: float = 2.0
    numerics_refine: int = 4
    numerics_correct: bool = False
    sim_substeps: int = 1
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
        if not (isinstance(self.sim_substeps, int) and self.sim_substeps >= 1):
            raise ValueError(f"config.sim_substeps={self.sim_substeps!r} must be an int >= 1 (1: the model's own step)")
        if not (self.shape_z >= 0 and all(0 <= x <= 1 for x in (self.shape_min_weight, self.shape_min_share,
                                                                  self.shape_power_share))):
            raise ValueError(f"config.shape_z={self.shape_z!r} must be >= 0 (0: off), shape_min_weight="
                             f"{self.shape_min_weight!r}, shape_min_share={self.shape_min_share!r} and "
                             f"shape_power_share={self.shape_power_share!r} in [0, 1]")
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


def at_substeps(m: mujoco.MjModel, k: int) -> mujoco.MjModel:
    """``m`` at ``opt.timestep / k`` (``DiagnoseConfig.sim_substeps``); a copy for ``k > 1``, so the
    caller's MjModel (or a registered env's) keeps its step; ``m`` itself for ``k == 1``."""
    if k <= 1:
        return m
    m = copy.copy(m)
    m.opt.timestep = float(m.opt.timestep) / k
    return m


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
    notes = []
    if cfg.sim_substeps > 1:
        h0 = float(m.opt.timestep)
        m = at_substeps(m, cfg.sim_substeps)
        notes.append(f"simulated at the model's timestep / {cfg.sim_substeps} ({h0:.4g} s -> {m.opt.timestep:.4g} s, "
                     f"sim_substeps)")
    if isinstance(logs, (str, Path, Log)):
        logs = [logs]
    L = [lg if isinstance(lg, Log) else load_log(lg, m, cfg.mapping, resample=cfg.resample) for lg in logs]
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
    where["shape"] = force_shape(m, ds, host["tau"])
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
                      if D_num is not None else "a smaller step removes it (sim_substeps=2 or more, --sim-substeps), "
                                                "or, to first order, numerics_correct=True"))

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
    workers = fit_threads(cfg.fit_workers)
    if 0 < workers < cfg.fit_workers:
        notes.append(f"fit_workers={cfg.fit_workers} capped at {workers}: XLA's CPU thread pool must keep a worker "
                     f"free of the fit threads, or their batched LAPACK calls deadlock (ddc/_xla_flags.py)")
    done = map_threads(fit_one, applicable, workers,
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
    dec = decide(singles, pairs, bb, e0, e_bb if bb else None, floor, gap0, cfg, box, focus, where["shape"])
    t = time.time()
    b0 = dec["best"]
    if (cfg.stability_alpha > 0 and b0 is not None and ("+" not in b0["effect"] or cfg.stability_pairs)
            and b0["effect"] != "external_disturbance"):
        b0["stability"] = regime_stability(plant, lay, fits[b0["effect"]], w_tr, ds, fcfg, x0n, cfg.seed, workers,
                                            store=store)
        if cfg.stability_position:
            st = regime_stability(plant, lay, fits[b0["effect"]], w_tr, ds, fcfg, x0n, cfg.seed, workers,
                                   split="position", store=store)
            if st is not None:
                b0["stability_position"] = st
        dec = decide(singles, pairs, bb, e0, e_bb if bb else None, floor, gap0, cfg, box, focus, where["shape"])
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
                "adequacy_fallback": dec["adequacy_fallback"], "shape": dec["shape"],
                "rules": decision_rules(cfg, n_fam, n_tests, n_pairs)}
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
                 hf["noise_floor"], hf["gap_before"], cfg, box, focus, (data.get("where") or {}).get("shape"))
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
                            shape=dec["shape"],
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
        Q = ds.qpos[li]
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
