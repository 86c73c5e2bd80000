r"""Regime stability: does the named effect fit the same on the slow and the fast (and the low- and
the high-position) halves of the training windows? A constant of physics does; a look-alike of a
law the library lacks need not. Used by :func:`ddc.gap.decide.decide`.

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
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import mujoco
import numpy as np

from ddc.gap._threads import map_threads
from ddc.gap.effects import PER_DOF_EFFECTS, _name, actuator_joint
from ddc.gap.fit import FitResult, fit_candidate

if TYPE_CHECKING:  # annotations only: diagnose imports this module
    from ddc.gap.diagnose import DiagnoseConfig


def drifted(r: dict) -> str | None:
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
    key = drifted(r) if r else None
    if key is None:
        return None
    st = r[key]
    name = st["names"][int(whitened(st, box, cfg.bound_tol, cfg.stability_edge_sd)["dominant"])]
    joints = list(joints_of.get(name, ()))
    hit = [d for d in flagged if d.split(":", 1)[-1] in joints]
    if not hit:
        return None
    return (f"the drift of {r['effect']} is largest in {name}, which acts on {', '.join(joints)}, where the nominal "
            f"model's own timestep moves the predictions by more than the noise floor ({', '.join(hit)}): the "
            f"drift may be the step's error, not a missing law; diagnose again at a smaller step (sim_substeps=2 "
            f"or more, --sim-substeps) or with numerics_correct=True (--numerics-correct)")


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


def drift_text(r: dict, cfg: DiagnoseConfig, box: dict | None = None) -> str:
    key = drifted(r) or "stability"
    st = r[key]
    w = whitened(st, box, cfg.bound_tol, cfg.stability_edge_sd)
    j = int(w["dominant"])
    halves = "the low- and the high-position" if key == "stability_position" else "the slow and the fast"
    return (f"its fit differs between {halves} half of the data (chi2 p = {w['p']:.2g}, "
            f"difference {w['rel']:.2f} of its size; most in {st['names'][j]}: {st['slow'][j]:.4g} vs "
            f"{st['fast'][j]:.4g}, {st['z'][j]:.1f} sd)")


def whitened(st: dict, box: dict | None = None, tol: float = 0.02, edge_sd: float = 0.0) -> dict:
    """Chi-square and relative norm of a :func:`regime_stability` record (module docstring).

    ``box``: parameter name -> ``(lo, hi, neutral)`` (as for :func:`ddc.gap.decide.decide`);
    deviations are taken from the neutral value clipped into its box (a saturation's +inf is the top of its box). Without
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
    """The regime-stability rule on a :func:`regime_stability` record (module docstring;
    ``box`` as for :func:`ddc.gap.decide.decide`)."""
    if not cfg.stability_alpha > 0:
        return False
    w = whitened(st, box, cfg.bound_tol, cfg.stability_edge_sd)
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


def regime_stability(plant, lay, fr: FitResult, w, ds, fcfg, x0n, seed, workers: int = 1,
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
    refit = map_threads(half_fit, [0, 1], workers, first_alone=False)
    th = [refit[k].theta[idx] - lay.neutral[idx] for k in (0, 1)]
    sd = [np.nan_to_num(np.asarray(refit[k].sd, float), nan=np.inf) for k in (0, 1)]
    diff = np.abs(th[0] - th[1])
    out["slow"] = (th[0] + lay.neutral[idx]).tolist()
    out["fast"] = (th[1] + lay.neutral[idx]).tolist()
    out["sd_slow"], out["sd_fast"] = sd[0].tolist(), sd[1].tolist()
    out["z"] = (diff / np.maximum(_halves_sd(*sd), 1e-300)).tolist()
    out["rel"] = (diff / np.maximum((np.abs(th[0]) + np.abs(th[1])) / 2, 1e-300)).tolist()
    return out
