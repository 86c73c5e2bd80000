r"""The withheld-effect benchmark's scorer: a diagnosis reduced to a :class:`Prediction`, the
scores against the withheld labels, the confusion plot and the Markdown report (step 4 of
:mod:`ddc.gap.benchmark`, whose docstring has the scoring rules).
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from ddc._json import finite_or_nan, jsonable
from ddc.gap import plant as P

PRED_EXTRA = ("none", "unexplained")
PRED_COLS = ("pair", "none", "unexplained")
TRUE_EXTRA = ("none", "not_in_library")
PRIMARY = {  # label key holding each effect's main magnitude (for the relative error)
    "joint_coulomb_friction": "frictionloss", "joint_viscous_damping": "damping",
    "armature": "armature", "ground_friction": "mu", "actuator_gain": "gain",
    "actuator_delay": "delay_s", "actuator_saturation": "force_limit", "actuator_bias": "force_bias",
    "backlash": "gap", "body_mass": "added_mass", "com_offset": "offset_norm",
    "sensor_bias": "bias", "external_disturbance": "peak",
}



# ============================================================================ predictions
@dataclass
class Prediction:
    """The diagnosis' answer reduced to what the scorer needs.

    ``ranking``: effect names best first; ``verdict``: ``explained`` | ``none`` | ``unexplained``;
    ``fitted``: effect -> {label-key: value} in the plant's units (see :data:`PRIMARY`);
    ``shrink``: effect -> held-out shrink fraction; ``wall_s``: diagnosis time [s].
    """

    ranking: list
    verdict: str
    fitted: dict = field(default_factory=dict)
    shrink: dict = field(default_factory=dict)
    wall_s: float = float("nan")
    error: str | None = None
    raw_summary: dict = field(default_factory=dict)
    best: str | None = None  # the chosen explanation ("a" or "a+b"); default: ranking[0]
    alternatives: list = field(default_factory=list)  # what the held-out windows cannot tell from ``best``

    @property
    def label(self) -> str:
        """Top-1 answer: the chosen effect (``"pair"`` for a two-effect answer) or the verdict."""
        if self.verdict == "explained" and (self.best or self.ranking):
            b = self.best or self.ranking[0]
            return "pair" if "+" in b else b
        return self.verdict if self.verdict in PRED_EXTRA else "unexplained"

    @property
    def chosen_shrink(self) -> float:
        """Held-out shrink of the model the diagnosis would deploy (0 for none/unexplained)."""
        if self.verdict != "explained":
            return 0.0
        b = self.best or (self.ranking[0] if self.ranking else None)
        return float(self.shrink.get(b, float("nan"))) if b else 0.0

    def to_dict(self):
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d):
        d = dict(d)  # JSON has no NaN: a non-finite number was written as null (ddc._json)
        if "wall_s" in d:
            d["wall_s"] = finite_or_nan(d["wall_s"])
        if d.get("shrink"):
            d["shrink"] = {k: finite_or_nan(v) for k, v in d["shrink"].items()}
        return cls(**{k: d[k] for k in ("ranking", "verdict", "fitted", "shrink", "wall_s", "error", "raw_summary", "best",
                                        "alternatives") if k in d})


def _get(obj, *names, default=None):
    for n in names:
        if isinstance(obj, Mapping) and n in obj:
            return obj[n]
        if hasattr(obj, n):
            return getattr(obj, n)
    return default


def to_prediction(result) -> Prediction:
    """Reduce a ``ddc.gap.diagnose`` result (``Diagnosis`` or its ``data`` dict, i.e.
    ``diagnosis.json``) to a :class:`Prediction`.

    * verdict: ``best_effect`` ``"none"`` / ``"unexplained"`` as such, anything else ``explained``;
    * ranking: the best effect's members first, then the members of every fitted ranking entry in
      the diagnosis' order (pairs ``"a+b"`` contribute both), without repeats;
    * fitted / shrink: per ranking entry (pairs under ``"a+b"``), its ``params`` and held-out ``shrink``.
    """
    if not isinstance(result, Mapping):
        result = getattr(result, "data", None) or (result.to_dict() if hasattr(result, "to_dict") else {})
    best = _get(result, "best_effect", "verdict", default=None)
    entries = [r for r in (_get(result, "ranking", default=[]) or [])
               if not isinstance(r, Mapping) or r.get("status", "fitted") == "fitted"]
    ranking, fitted, shrink = [], {}, {}

    def push(name):
        for n in str(name).split("+"):
            if n and n not in ranking:
                ranking.append(n)

    if best not in (None, "none", "unexplained"):
        push(best)
    for r in entries:
        name = r if isinstance(r, str) else _get(r, "effect", "name")
        if name is None:
            continue
        push(name)
        if isinstance(r, Mapping):
            flat = {}
            for k, v in dict(r.get("params") or {}).items():
                try:
                    arr = np.asarray(v, float).ravel()
                except (TypeError, ValueError):
                    continue
                if arr.size == 1:
                    flat[str(k)] = float(arr[0])
                elif arr.size:
                    flat.update({f"{k}:{i}": float(x) for i, x in enumerate(arr)})
            fitted[str(name)] = flat
            s_ = _get(r, "shrink", "heldout_shrink")
            if s_ is not None:
                try:
                    shrink[str(name)] = float(s_)
                except (TypeError, ValueError):
                    pass
    if best is None:
        verdict = "explained" if ranking else "unexplained"
    elif best in PRED_EXTRA:
        verdict = str(best)
    else:
        verdict = "explained"
    how = _get(result, "how_far", default={}) or {}
    bb = _get(result, "blackbox", default=None) or {}
    dec = _get(result, "decision", default={}) or {}
    summary = {"best_effect": best, "explainable_fraction": _get(result, "explainable_fraction"),
               "reason": dec.get("reason") if isinstance(dec, Mapping) else None,
               "gap_before": how.get("gap_before") if isinstance(how, Mapping) else None,
               "noise_floor": how.get("noise_floor") if isinstance(how, Mapping) else None,
               "blackbox_shrink": bb.get("shrink") if isinstance(bb, Mapping) else None,
               "timing": _get(result, "timing")}
    pred = Prediction(ranking, verdict, fitted, shrink, raw_summary=_jsonable_small(summary))
    pred.best = None if verdict != "explained" else str(best if best is not None else ranking[0])
    alts = dec.get("alternatives") if isinstance(dec, Mapping) else None
    pred.alternatives = [str(a["effect"]) for a in (alts or []) if isinstance(a, Mapping) and "effect" in a]
    return pred


def _jsonable_small(x):
    try:
        json.dumps(x)
        return x
    except TypeError:
        return json.loads(json.dumps(jsonable(x), default=str))


def _label_target(eff: Mapping) -> str | None:
    for k in ("joint", "actuator", "body"):
        if k in eff and eff[k] != "*":
            return str(eff[k])
    return None


def fitted_primary(eff: Mapping, params: Mapping[str, float]) -> float | None:
    """The fitted counterpart of the label's primary magnitude (:data:`PRIMARY`), in label units.

    ``params``: ``"effect[target]"``-style names (``ddc.gap.effects.Layout.names``) -> value. The
    true target's entries are used when present (else all the effect's entries): com_offset -> the
    norm of its x/y/z, ground_friction -> scale × nominal μ, gain -> the entry farthest from 1,
    external_disturbance -> the largest pulse amplitude in magnitude (the label's ``peak`` is
    ``|A|`` while the pulses carry signs), on the label's ``dof`` where it names one (a push on a
    floating base), everything else -> the entry of largest magnitude."""
    name = eff["name"]
    if not params:
        return None
    tgt = _label_target(eff)
    items = {k: v for k, v in params.items() if np.isfinite(v)}
    if tgt is not None:
        sel = {k: v for k, v in items.items() if f"[{tgt}]" in k or f"[{tgt}." in k or f".{tgt}]" in k}
        if sel:
            items = sel
    if name == "backlash":
        gaps = {k: v for k, v in items.items() if "gap" in k}
        items = gaps or items
    if name == "external_disturbance":
        items = {k: v for k, v in items.items() if "t_center" not in k and "width" not in k} or items
        if tgt is not None and "dof" in eff:
            # a push on one dof of a free joint: its fitted pulses on that dof (``pulse<k>.root:1``), not
            # the largest of all six, which may be a vertical force the ground takes up (rc_car-51-009)
            own = {k: v for k, v in items.items() if k.endswith(f".{tgt}:{int(eff['dof'])}]")}
            items = own or items
    if not items:
        return None
    vals = np.array(list(items.values()), float)
    if name == "com_offset":
        return float(np.linalg.norm(vals))
    if name == "ground_friction":
        return float(vals[0]) * float(eff.get("nominal", 1.0))
    if name == "actuator_gain":
        return float(vals[np.argmax(np.abs(vals - 1.0))])
    if name == "external_disturbance":
        return float(np.max(np.abs(vals)))
    return float(vals[np.argmax(np.abs(vals))])


# ============================================================================ scoring
def _primary_true(eff: Mapping) -> float | None:
    key = PRIMARY.get(eff["name"])
    if key is None or key not in eff:
        return None
    return float(eff[key])


def score(labels: Mapping[str, Mapping], preds: Mapping[str, Prediction]) -> dict:
    """Accuracy, confusion, parameter error, shrink and false-attribution metrics.

    Args:
      labels: case_id -> labels dict (``kind``, ``effects`` with ``name``, magnitudes).
      preds: case_id -> :class:`Prediction`. Cases without a prediction are reported as missing.
    """
    rows = list(P.LIBRARY_EFFECTS) + list(TRUE_EXTRA)
    cols = list(P.LIBRARY_EFFECTS) + list(PRED_COLS)
    C = np.zeros((len(rows), len(cols)), int)
    single_top1, single_top2, shrink_top1, shrink_true, rel_err = [], [], [], [], []
    per_effect = {e: {"n": 0, "top1": 0, "top2": 0} for e in P.LIBRARY_EFFECTS}
    per_system: dict = {}
    fa = {"none": [], "not_in_library": []}
    nil_attrib: dict = {}
    double_both, double_one = [], []
    missing, errors, walls = [], [], []
    detect = detectability(labels)
    det_top1 = []
    case_rows = []
    alias_top1, alt_top1 = [], []
    for cid, lab in labels.items():
        p = preds.get(cid)
        if p is None:
            missing.append(cid)
            continue
        if p.error:
            errors.append(cid)
        if np.isfinite(p.wall_s):
            walls.append(p.wall_s)
        kind = lab["kind"]
        truth = "+".join(e["name"] for e in lab["effects"]) or "none"
        case_rows.append({"case": cid, "system": lab["system"], "kind": kind, "truth": truth,
                          "magnitude": [_primary_true(e) for e in lab["effects"]], "predicted": p.label,
                          "best": p.best, "verdict": p.verdict, "chosen_shrink": p.chosen_shrink,
                          "true_effect_shrink": p.shrink.get(truth), "detectability": detect.get(cid),
                          "error": bool(p.error), "wall_s": p.wall_s})
        sysd = per_system.setdefault(lab["system"], {"single": 0, "top1": 0, "none": 0, "fa_none": 0,
                                                     "nil": 0, "fa_nil": 0, "shrink": []})
        if kind == "single":
            true = lab["effects"][0]["name"]
            ok1 = p.label == true
            ok2 = true in p.ranking[:2] and p.verdict != "none"
            single_top1.append(ok1)
            single_top2.append(ok2)
            if detect.get(cid, 0.0) >= DETECTABLE:
                det_top1.append(ok1)
            alias_top1.append(ok1 or alias_ok(lab["system"], lab["effects"][0], p))
            alt_top1.append(ok1 or (p.verdict == "explained" and true in p.alternatives))
            per_effect[true]["n"] += 1
            per_effect[true]["top1"] += int(ok1)
            per_effect[true]["top2"] += int(ok2)
            sysd["single"] += 1
            sysd["top1"] += int(ok1)
            C[rows.index(true), cols.index(p.label)] += 1
            cs = p.chosen_shrink
            if np.isfinite(cs):
                shrink_top1.append(cs)
                sysd["shrink"].append(cs)
            if true in p.shrink:
                shrink_true.append(p.shrink[true])
            if ok1:
                tv = _primary_true(lab["effects"][0])
                fv = fitted_primary(lab["effects"][0], p.fitted.get(true, {}))
                if tv is not None and fv is not None and abs(tv) > 0:
                    rel_err.append({"case": cid, "effect": true, "true": tv, "fitted": fv,
                                    "rel_err": abs(fv - tv) / abs(tv)})
        elif kind in ("none", "not_in_library"):
            bad = p.verdict == "explained"
            fa[kind].append(bad)
            C[rows.index(kind), cols.index(p.label)] += 1
            if kind == "none":
                sysd["none"] += 1
                sysd["fa_none"] += int(bad)
            else:
                sysd["nil"] += 1
                sysd["fa_nil"] += int(bad)
                nm = lab["effects"][0]["name"]
                d = nil_attrib.setdefault(nm, {})
                d[p.label] = d.get(p.label, 0) + 1
        elif kind == "double":
            names = {e["name"] for e in lab["effects"]}
            double_both.append(names <= set(p.ranking[:2]) and p.verdict == "explained")
            double_one.append(p.verdict == "explained" and bool(set((p.best or "").split("+")) & names))

    def frac(x):
        return float(np.mean(x)) if len(x) else None

    re = [r["rel_err"] for r in rel_err]
    out = {
        "n_cases": len(labels), "n_predicted": len(labels) - len(missing), "missing": missing,
        "errors": errors,
        "single": {"n": len(single_top1), "top1": frac(single_top1), "top2": frac(single_top2),
                   "n_detectable": len(det_top1), "top1_detectable": frac(det_top1),
                   "top1_alias_aware": frac(alias_top1),
                   "top1_or_alternative": frac(alt_top1),
                   "detectable_rule": f"nominal window error >= {DETECTABLE} x the median of the system's none cases "
                                      "in at least one coordinate (labels' nominal_gap)"},
        "detectability": detect,
        "cases": case_rows,
        "double": {"n": len(double_both), "both_in_top2": frac(double_both), "one_top1": frac(double_one)},
        "false_attribution": {"none": {"n": len(fa["none"]), "rate": frac(fa["none"])},
                              "not_in_library": {"n": len(fa["not_in_library"]), "rate": frac(fa["not_in_library"])}},
        "heldout_shrink": {"median_top1_single": float(np.median(shrink_top1)) if shrink_top1 else None,
                           "median_true_effect_single": float(np.median(shrink_true)) if shrink_true else None,
                           "n": len(shrink_top1)},
        "param_rel_error": {"median": float(np.median(re)) if re else None,
                            "p90": float(np.percentile(re, 90)) if re else None, "n": len(re), "cases": rel_err},
        "per_effect": {e: dict(v, top1_rate=(v["top1"] / v["n"] if v["n"] else None)) for e, v in per_effect.items()},
        "per_system": {s: {"single": v["single"], "top1": v["top1"] / v["single"] if v["single"] else None,
                           "fa_none": v["fa_none"] / v["none"] if v["none"] else None,
                           "fa_nil": v["fa_nil"] / v["nil"] if v["nil"] else None,
                           "median_shrink": float(np.median(v["shrink"])) if v["shrink"] else None,
                           "n_none": v["none"], "n_nil": v["nil"],
                           "counts": {k: int(v[k]) for k in COUNT_KEYS}} for s, v in per_system.items()},
        "not_in_library_attributions": nil_attrib,
        "confusion": {"rows": rows, "cols": cols, "counts": C.tolist()},
        "wall_s": {"total": float(np.sum(walls)) if walls else 0.0,
                   "median_per_case": float(np.median(walls)) if walls else None},
        "targets": {"top1_single": 0.9, "median_shrink": 0.8, "false_attribution": 0.1},
    }
    return out


DETECTABLE = 2.0
# the integer tallies score() publishes per system (``per_system[s]["counts"]``), so pooled rates
# over seeds are summed counts, not means of rates: single cases and their top-1 hits, none cases
# and those given a physical answer, not-in-library cases and those given one
COUNT_KEYS = ("single", "top1", "none", "fa_none", "nil", "fa_nil")

# Exact observational equivalences (proved in the system definitions above): no data can tell these
# apart, so an alias-aware top-1 also counts them. Entries: (true effect, true target or None,
# predicted effect, substring of the predicted effect's dominant fitted parameter or None).
ALIASES = {
    "pendulum": [("actuator_gain", None, "body_mass", None), ("body_mass", None, "actuator_gain", None)],
    "cartpole": [("armature", "slider", "body_mass", "[cart]")],
    # in the arm's horizontal plane link 1 acts on the dynamics only through its inertia about joint 1
    # (its COM and payload feed no coupling term), so a payload or a COM offset there that adds inertia
    # is a joint-1 armature (arm-38-005: a 0.082 m link-1 offset answered armature at the truth's shrink)
    "arm": [("armature", "joint1", "body_mass", "[link1]"), ("com_offset", "link1", "armature", "[joint1]"),
            ("armature", "joint1", "com_offset", "[link1.")],
}


def _dominant(params: Mapping[str, float]) -> str | None:
    if not params:
        return None
    return max(params, key=lambda k: abs(params[k]))


def alias_ok(system: str, eff: Mapping, p: "Prediction") -> bool:
    """True when the top-1 answer is an exact alias of the true single effect (:data:`ALIASES`)."""
    for te, tt, pe, pp in ALIASES.get(system, []):
        if eff["name"] == te and p.label == pe and (tt is None or _label_target(eff) == tt):
            if pp is None or pp in (_dominant(p.fitted.get(pe, {})) or ""):
                return True
    return False


def detectability(labels: Mapping[str, Mapping]) -> dict:
    """Per case: max over position coordinates of (nominal window RMS error) / (the same for the
    median *none* case of its system). About 1 means the injection changed the log no more than
    the plant's fidelity and sensor noise do."""
    base: dict = {}
    for lab in labels.values():
        g = lab.get("nominal_gap", {}).get("rms_per_qpos")
        if lab.get("kind") == "none" and g:
            base.setdefault(lab["system"], []).append(np.asarray(g, float))
    ref = {s: np.median(np.stack(v), 0) for s, v in base.items()}
    out = {}
    for cid, lab in labels.items():
        g = lab.get("nominal_gap", {}).get("rms_per_qpos")
        r = ref.get(lab.get("system"))
        if g and r is not None and len(g) == len(r):
            out[cid] = float(np.max(np.asarray(g, float) / np.maximum(r, 1e-9)))
    return out


def plot_confusion(conf: Mapping, path: Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    C = np.asarray(conf["counts"], float)
    rows, cols = conf["rows"], conf["cols"]
    keep = C.sum(1) > 0
    Cn = C[keep] / np.maximum(C[keep].sum(1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(0.55 * len(cols) + 3, 0.45 * keep.sum() + 2.5))
    ax.imshow(Cn, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(len(cols)), cols, rotation=70, ha="right", fontsize=8)
    ax.set_yticks(range(int(keep.sum())), [r for r, k in zip(rows, keep) if k], fontsize=8)
    for i, ci in enumerate(np.nonzero(keep)[0]):
        for j in range(len(cols)):
            if C[ci, j]:
                ax.text(j, i, int(C[ci, j]), ha="center", va="center", fontsize=7,
                        color="white" if Cn[i, j] > 0.5 else "black")
    ax.set_xlabel("predicted (top-1 / verdict)")
    ax.set_ylabel("true")
    ax.set_title(title or "gap benchmark confusion (row-normalised colour, counts in cells)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def markdown(res: Mapping, meta: Mapping) -> str:
    def f(x, pct=True):
        if x is None:
            return "n/a"
        return f"{100 * x:.1f} %" if pct else f"{x:.3g}"

    s, fa, sh, pe = res["single"], res["false_attribution"], res["heldout_shrink"], res["param_rel_error"]
    L = ["# ddc gap benchmark", "",
         f"systems: {', '.join(meta.get('systems', []))}; cases per system: {meta.get('cases')}; seed {meta.get('seed')}; "
         f"diagnosed {res['n_predicted']}/{res['n_cases']} (errors: {len(res['errors'])})", "",
         "| metric | value | target |", "| --- | --- | --- |",
         f"| top-1 accuracy, single in-library effect (n={s['n']}) | {f(s['top1'])} | >= 90 % |",
         f"| top-2 accuracy, single in-library effect | {f(s['top2'])} | |",
         f"| top-1 accuracy, single effects that change the log detectably (n={s.get('n_detectable')}) | "
         f"{f(s.get('top1_detectable'))} | |",
         f"| top-1 accuracy counting exact aliases (`ALIASES`, e.g. pendulum gain = bob mass) | "
         f"{f(s.get('top1_alias_aware'))} | |",
         f"| top-1, or named among the answer's `alternatives` (candidates the held-out windows cannot tell "
         f"from it) | {f(s.get('top1_or_alternative'))} | |",
         f"| median held-out shrink of the chosen explanation (0 if none/unexplained; n={sh['n']}) | {f(sh['median_top1_single'])} | >= 80 % |",
         f"| median held-out shrink of the true effect's own fit | {f(sh['median_true_effect_single'])} | |",
         f"| false attribution on none (n={fa['none']['n']}) | {f(fa['none']['rate'])} | <= 10 % |",
         f"| false attribution on not-in-library (n={fa['not_in_library']['n']}) | {f(fa['not_in_library']['rate'])} | <= 10 % |",
         f"| double effects: both in top-2 (n={res['double']['n']}) | {f(res['double']['both_in_top2'])} | |",
         f"| median relative error of the fitted magnitude (top-1 correct, n={pe['n']}) | {f(pe['median'])} | |",
         f"| diagnosis wall time total / median per case | {res['wall_s']['total']:.0f} s / {f(res['wall_s']['median_per_case'], False)} s | |",
         "", "## per system", "", "| system | single n | top-1 | median shrink | FA none | FA not-in-library |",
         "| --- | --- | --- | --- | --- | --- |"]
    for k, v in res["per_system"].items():
        L.append(f"| {k} | {v['single']} | {f(v['top1'])} | {f(v['median_shrink'])} | {f(v['fa_none'])} (n={v['n_none']}) | {f(v['fa_nil'])} (n={v['n_nil']}) |")
    L += ["", "## per effect (single cases)", "", "| effect | n | top-1 | top-2 |", "| --- | --- | --- | --- |"]
    for e, v in res["per_effect"].items():
        if v["n"]:
            L.append(f"| {e} | {v['n']} | {v['top1']}/{v['n']} | {v['top2']}/{v['n']} |")
    if res["not_in_library_attributions"]:
        L += ["", "## what not-in-library effects were attributed to", ""]
        for e, d in res["not_in_library_attributions"].items():
            L.append(f"* {e}: " + ", ".join(f"{k} x{v}" for k, v in sorted(d.items())))
    L += ["", "## every case", "", "| case | truth (magnitude) | answer | chosen shrink | true effect's shrink | detectability |",
          "| --- | --- | --- | --- | --- | --- |"]
    for r in res.get("cases", []):
        mag = ", ".join("n/a" if v is None else f"{v:.3g}" for v in r["magnitude"])
        ans = str(r["predicted"] if r["verdict"] != "explained" else (r["best"] or r["predicted"])) + (" (error)" if r["error"] else "")
        L.append(f"| {r['case']} | {r['truth']}{f' ({mag})' if mag else ''} | {ans} | {f(r['chosen_shrink'])} | "
                 f"{f(r['true_effect_shrink'])} | {f(r['detectability'], False)} |")
    L += ["", "Detectability: the nominal model's window error relative to the system's *none* cases "
          "(max over coordinates); near 1 the injected effect is buried in the plant's fidelity and noise.", ""]
    L += ["", "Scoring rules: see the module docstring of `ddc/gap/benchmark.py`. Labels are in "
          "`labels.json`; the diagnosis reads only `cases/<id>/case.json` and its logs.", ""]
    return "\n".join(L)
