r"""Gap diagnosis on real hardware logs, next to the published models.

Data and nominal models: ``ddc/gap/realdata.py`` (converted extracts in ``assets/data/``):

* **BAM XL330** (Rhoban ``bam``): a Dynamixel XL330 servo (its own position-P loop, firmware
  kp 100/200/400/800) swinging 0.49 kg at 0.1 m. Nominal model: the rigid pendulum + BAM's motor
  model (``K = e_g kp V kt/R``, torque limit ``V kt/R``, back-EMF damping ``kt²/R``, armature,
  from BAM's ``m1``) **without any friction**. One diagnosis per kp over the torque-on logs
  (sin_sin, up_and_down, sin_time_square, and the lift phase of lift_and_drop); one over the four
  torque-off drops (free swing of the unpowered servo, model ``bam_xl330_pendulum_off.xml``).
  Reference: BAM's six identified models ``m1`` … ``m6`` (``friction_base`` = Coulomb [N·m],
  ``friction_viscous`` [N·m·s/rad], Stribeck and load-dependent terms for m2 … m6, and the angle
  offset ``q_offset``).
* **MultiArm pendulum** (dynamicslab): the free-swinging arm; nominal model = the authors' own
  estimate (viscous damping only). Logs: their 4 identification + 2 validation runs (200 Hz),
  and separately the small-amplitude 10 kHz free swing (angle only).

For each diagnosis the script records the ranking, the verdict, the held-out gap before/after and
its shrink for the best effects, and the fitted Coulomb/viscous values next to the published ones.

Run: ``python -m experiments.gap_real --out experiments/results/gap_real [--quick] [--only a,b]``
(``--quick``: kp 400 only and MultiArm id0 + vad0). Writes ``results.json``, ``results.md`` and
each diagnosis' own report and ``summary.json`` under ``<out>/<name>/``; results are rebuilt from
all summaries present, so ``--only`` runs in separate processes can share ``--out``
(``--report-only`` rebuilds them).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from ddc._paths import git_commit
from ddc.gap import realdata as R
from ddc._json import jsonable  # the package's JSON sanitizer; unknown objects -> str at dump


def _get(o, *ks, default=None):
    for k in ks:
        if isinstance(o, dict) and k in o:
            return o[k]
        if not isinstance(o, dict) and hasattr(o, k):
            return getattr(o, k)
    return default


def _summarize(result, n_top: int = 4) -> dict:
    """The parts of a diagnosis worth tabulating (tolerant of field names)."""
    if hasattr(result, "to_dict") and not isinstance(result, dict):
        result = result.to_dict()
    rows = []
    for r in (_get(result, "ranking", "effects", default=[]) or [])[:n_top]:
        if isinstance(r, str):
            rows.append({"effect": r})
            continue
        if _get(r, "status", default="fitted") != "fitted":
            continue
        rows.append({k: jsonable(_get(r, k)) for k in ("effect", "params", "params_ci", "shrink", "shrink_ci",
                                                         "p_value", "significant", "score", "warnings")
                     if _get(r, k) is not None})
    best = _get(result, "best_effect")
    out = {"verdict": best, "ranking": rows}
    bb = _get(result, "blackbox")
    if isinstance(bb, dict):
        out["blackbox_shrink"] = bb.get("shrink")
    return out


def _fitted(summary: dict, effect: str, target: str) -> float | None:
    for r in summary["ranking"]:
        if r.get("effect") == effect:
            for k, v in (r.get("params") or {}).items():
                if f"[{target}]" in k:
                    return float(np.asarray(v).ravel()[0])
    return None


def _diagnose(name: str, model: Path, log_paths, out: Path, options: dict) -> dict:
    from ddc import gap

    logs = [gap.load_log(p, model=str(model)) for p in log_paths]
    t0 = time.perf_counter()
    try:
        diag = gap.diagnose(str(model), logs, gap.DiagnoseConfig(**{"progress": False, **options}))
        try:
            diag.write(out / name)
        except Exception as e:  # the report is a bonus; the numbers below are what this script keeps
            print(f"[{name}] report not written: {type(e).__name__}: {e}", flush=True)
        s = _summarize(diag.data)
        s["best_effect"] = diag.data.get("best_effect")
        s["explainable_fraction"] = diag.data.get("explainable_fraction")
        hf = diag.data.get("how_far") or {}
        s["gap_before"], s["noise_floor"] = hf.get("gap_before"), hf.get("noise_floor")
        s["decision"] = (diag.data.get("decision") or {}).get("reason")
    except Exception as e:  # report the failure with its message
        import traceback

        s = {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()[-2000:]}
    s["wall_s"] = time.perf_counter() - t0
    s["commit"] = git_commit()
    s["model"] = str(model)
    s["logs"] = [str(p) for p in log_paths]
    print(f"[{name}] {json.dumps({k: s[k] for k in ('verdict', 'wall_s') if k in s})} "
          f"top: {[r.get('effect') for r in s.get('ranking', [])]}", flush=True)
    return s


# the MultiArm free swing is ~6 s long: 0.3 s windows left 6 held-out windows, too few for any
# effect to be significant (diagnose.heldout_power_note); 0.1 s windows give 18
FREESWING_WINDOW_S = 0.1


def _items(quick: bool) -> list:
    """``(name, group, key, model, logs, options, fitted)`` per diagnosis, in run order."""
    items = []
    for kp in ((400,) if quick else R.BAM_KPS):
        items.append((f"bam_kp{kp}", "bam", f"kp{kp}", lambda kp=kp: R.bam_model_path(kp),
                      lambda kp=kp: [p for p, mt in R.bam_extract_logs(kp, torque=True)], {},
                      {"fitted_coulomb": ("joint_coulomb_friction", "servo"),
                       "fitted_viscous": ("joint_viscous_damping", "servo")}))
    if not quick:
        items.append(("bam_torque_off", "bam", "torque_off", lambda: R.bam_model_path(torque=False),
                      lambda: [p for p, mt in R.bam_extract_logs(None, torque=False)], {},
                      {"fitted_coulomb": ("joint_coulomb_friction", "servo"),
                       "fitted_viscous": ("joint_viscous_damping", "servo")}))

    def ma_logs():
        its = R.multiarm_extract_logs(("id", "vad"))
        return [p for p, m in its if not quick or m["index"] == 0]

    items.append(("multiarm", "multiarm", "runs", R.multiarm_model_path, ma_logs, {},
                  {"fitted_coulomb": ("joint_coulomb_friction", "theta"),
                   "fitted_viscous_extra": ("joint_viscous_damping", "theta")}))
    if not quick:
        items.append(("multiarm_freeswing", "multiarm", "freeswing", R.multiarm_model_path,
                      lambda: [p for p, _ in R.multiarm_extract_logs(("freeswing",))],
                      {"window_s": FREESWING_WINDOW_S}, {"fitted_coulomb": ("joint_coulomb_friction", "theta")}))
    return items


def run(out, *, quick: bool = False, options: dict | None = None, only=None) -> dict:
    """Run the diagnoses (``only``: these names) and rebuild ``results.json``/``results.md`` from
    every ``<out>/<name>/summary.json`` present, so separate processes can share ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    options = dict(options or {})
    items = _items(quick)
    names = [it[0] for it in items]
    if only:
        bad = sorted(set(only) - set(names))
        if bad:
            raise ValueError(f"unknown diagnosis name(s) {bad}; known: {names}")
    for name, group, key, model, logs, opts, fitted in items:
        if only and name not in only:
            continue
        s = _diagnose(name, model(), logs(), out, {**options, **opts})
        for field, (eff, tgt) in fitted.items():
            s[field] = _fitted(s, eff, tgt) if "ranking" in s else None
        s["options"] = {**options, **opts}
        (out / name).mkdir(parents=True, exist_ok=True)
        (out / name / "summary.json").write_text(json.dumps(jsonable(s), indent=1, default=str))
    return report(out, quick=quick, options=options)


def report(out, *, quick: bool = False, options: dict | None = None) -> dict:
    """``results.json`` and ``results.md`` from the summaries found under ``out``."""
    import jax
    import mujoco

    out = Path(out)
    published = {m: R.bam_params(m) for m in ("m1", "m2", "m3", "m4", "m5", "m6")}
    res = {"bam": {}, "multiarm": {}, "published": {"bam": published, "multiarm": R.multiarm_params()}}
    for name, group, key, *_ in _items(quick):
        p = out / name / "summary.json"
        if p.exists():
            res[group][key] = json.loads(p.read_text())
    res["config"] = {"quick": quick, "options": dict(options or {})}
    res["versions"] = {"python": sys.version.split()[0], "jax": jax.__version__, "mujoco": mujoco.__version__,
                       "numpy": np.__version__}
    res["machine"] = {"node": platform.node(), "cpu_count": os.cpu_count(), "backend": jax.default_backend()}
    (out / "results.json").write_text(json.dumps(jsonable(res), indent=1, default=str))
    (out / "results.md").write_text(markdown(res))
    return res


def markdown(res: dict) -> str:
    pub = res["published"]["bam"]
    L = ["# Gap diagnosis on real logs", "",
         "## BAM XL330 servo pendulum (nominal model without friction)", "",
         "| run | verdict | top effects (held-out shrink) | fitted Coulomb [N·m] | fitted viscous [N·m·s/rad] | wall [s] |",
         "| --- | --- | --- | --- | --- | --- |"]

    def top(s):
        if "error" in s:
            return f"failed: {s['error'][:80]}"
        parts = []
        for r in s.get("ranking", [])[:3]:
            sh = r.get("shrink")
            parts.append(f"{r.get('effect')} ({sh:.0%})" if isinstance(sh, (int, float)) else str(r.get("effect")))
        return ", ".join(parts)

    def num(x):
        return "n/a" if x is None else f"{x:.4g}"

    for k, s in res["bam"].items():
        L.append(f"| {k} | {s.get('verdict')} | {top(s)} | {num(s.get('fitted_coulomb'))} | "
                 f"{num(s.get('fitted_viscous'))} | {s.get('wall_s', 0):.0f} |")
    L += ["", "Published BAM models (`params/m*.json`):", "",
          "| model | friction_base [N·m] | friction_viscous [N·m·s/rad] | Stribeck extra [N·m] | q_offset [rad] |",
          "| --- | --- | --- | --- | --- |"]
    for m, p in pub.items():
        L.append(f"| {m} | {p.get('friction_base', 0):.4g} | {p.get('friction_viscous', 0):.4g} | "
                 f"{p.get('friction_stribeck', 0):.4g} | {p.get('q_offset', 0):.4g} |")
    ma = res["published"]["multiarm"]
    L += ["", "## MultiArm pendulum (nominal = the authors' viscous-only model)", "",
          f"Authors' estimate: a = {ma['a']:.4g} m, m = {ma['m']:.4g} kg, I = {ma['I']:.4g} kg·m², "
          f"k = {ma['k']:.4g} N·m·s/rad.", "",
          "| logs | verdict | top effects (held-out shrink) | fitted Coulomb [N·m] | wall [s] |", "| --- | --- | --- | --- | --- |"]
    for k, s in res["multiarm"].items():
        L.append(f"| {k} | {s.get('verdict')} | {top(s)} | {num(s.get('fitted_coulomb'))} | {s.get('wall_s', 0):.0f} |")
    commits = {f"{g}/{k}": s.get("commit") or "unknown" for g in ("bam", "multiarm") for k, s in res[g].items()}
    if len(set(commits.values())) > 1:
        L += ["", "Rows come from different commits: " + ", ".join(f"{k}: `{c}`" for k, c in commits.items()) + "."]
    L.append("")
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="experiments.gap_real", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="experiments/results/gap_real")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default=None, help="comma-separated diagnosis names (bam_kp100, ..., bam_torque_off, "
                                                 "multiarm, multiarm_freeswing); results are rebuilt from all present")
    ap.add_argument("--report-only", action="store_true", help="rebuild results.json/.md from the summaries in --out")
    args = ap.parse_args(argv)
    if args.report_only:
        report(args.out, quick=args.quick)
    else:
        run(args.out, quick=args.quick, only=args.only.split(",") if args.only else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
