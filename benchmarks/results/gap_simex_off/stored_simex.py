"""The SIMEX step on the stored diagnoses: the true effect's fit with and without its correction.

Reads only the stored ``diagnoses.tgz`` and ``labels.json`` of the benchmark seeds under
benchmarks/results (unpacked into a temporary folder). For each single in-library case, the true
effect's ranking entry gives the reported (corrected) parameters and ``fit.simex.bias_removed``;
the uncorrected ones are their sum. Prints (1) how often the correction moved the primary
parameter towards the truth, by system and effect; (2) the same by the correction's size against
its Monte-Carlo sd and against the fit's sd; (3) coverage of 95 % intervals for fits with one
parameter on the true target. Run: python benchmarks/results/gap_simex_off/stored_simex.py
"""
import collections
import glob
import json
import os
import sys
import tarfile
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, "../../.."))
sys.path.insert(0, REPO)
from ddc.gap import benchmark as B  # noqa: E402

R = os.path.join(REPO, "benchmarks/results")


def cases(tmp):
    srcs = sorted(glob.glob(f"{R}/gap_benchmark_seed*/diagnoses.tgz") + glob.glob(f"{R}/gap_benchmark_seeds44_47/*/diagnoses.tgz"))
    for tgz in srcs:
        src = os.path.dirname(tgz)
        dst = os.path.join(tmp, os.path.relpath(src, R).replace("/", "_"))
        os.makedirs(dst, exist_ok=True)
        with tarfile.open(tgz) as t:
            t.extractall(dst, filter="data")
        lab = json.load(open(f"{src}/labels.json"))
        for f in sorted(glob.glob(f"{dst}/cases/*/diagnosis/diagnosis.json")):
            cid = f.split("/")[-3]
            L = lab.get(cid)
            if not L or L["kind"] != "single" or not L["effects"][0].get("in_library", True):
                continue
            eff = L["effects"][0]
            D = json.load(open(f))
            ent = [r for r in D["ranking"] if r["effect"] == eff["name"] and r.get("status") == "fitted"]
            if not ent:
                continue
            sm = (ent[0].get("fit") or {}).get("simex")
            if sm:
                yield L, eff, ent[0], sm


def neutral(eff):
    return {"actuator_gain": 1.0, "ground_friction": float(eff.get("nominal", 1.0))}.get(eff["name"], 0.0)


def main():
    rows, cov = [], collections.defaultdict(collections.Counter)
    with tempfile.TemporaryDirectory() as tmp:
        for L, eff, r, sm in cases(tmp):
            b = np.asarray(sm["bias_removed"], float)
            applied = bool(sm.get("applied", np.any(b != 0)))
            if not applied:
                continue
            names = list(r["params"])
            corr = {k: float(v) for k, v in r["params"].items()}
            raw = {k: corr[k] + float(x) for k, x in zip(names, b)}
            tru, fc, fr = B._primary_true(eff), B.fitted_primary(eff, corr), B.fitted_primary(eff, raw)
            if tru is None or fc is None or fr is None:
                continue
            den = abs(tru - neutral(eff)) or 1.0
            sd = np.array([np.nan if r["params_sd"][k] is None else r["params_sd"][k] for k in names], float)
            mc = np.asarray(sm.get("mc_sd", np.full(len(b), np.nan)), float)
            rows.append(dict(sys=L["system"], eff=eff["name"], ec=abs(fc - tru) / den, er=abs(fr - tru) / den,
                             mc_ratio=float(np.max(np.abs(b) / np.maximum(mc, 1e-300))) if np.all(np.isfinite(mc)) else np.nan,
                             sd_ratio=float(np.nanmax(np.abs(b) / np.maximum(sd, 1e-300)))))
            # coverage: one parameter on the true target, effects whose primary is that parameter
            tgt = B._label_target(eff)
            keys = [k for k in names if f"[{tgt}]" in k]
            if (eff["name"] in ("com_offset", "external_disturbance", "backlash", "ground_friction", "actuator_gain")
                    or len(keys) != 1 or "bias_estimated" not in sm):
                continue
            k = keys[0]
            i = names.index(k)
            th, s = corr[k], r["params_sd"][k]
            ci = r["params_ci"][k]
            if s is None or not np.isfinite(s) or s <= 0 or not isinstance(ci, list):
                continue
            zq = (ci[1] - th) / s
            s0 = np.sqrt(max(s ** 2 - sm["mc_sd"][i] ** 2 - (0.5 * sm["bias_estimated"][i]) ** 2, 0.0))
            g = "pendulum/cartpole/arm" if L["system"] in ("pendulum", "cartpole", "arm") else L["system"]
            c = cov[g]
            c["n"] += 1
            c["reported interval (corrected, widened sd)"] += ci[0] <= tru <= ci[1]
            c["uncorrected, sandwich sd"] += abs(th + sm["bias_estimated"][i] - tru) <= zq * s0
            c["corrected, sandwich sd"] += abs(th - tru) <= zq * s0
    small = ("pendulum", "cartpole", "arm")
    print("(1) correction applied: the corrected primary parameter closer to the truth than the uncorrected one")
    for grp, sel in (("pendulum/cartpole/arm", lambda x: x["sys"] in small), ("rc_car", lambda x: x["sys"] == "rc_car"),
                     ("spot", lambda x: x["sys"] == "spot")):
        xs = [x for x in rows if sel(x)]
        if not xs:
            continue
        ec, er = np.array([x["ec"] for x in xs]), np.array([x["er"] for x in xs])
        k = int(np.sum(ec < er))
        z = (k - 0.5 * len(xs)) / np.sqrt(0.25 * len(xs))
        print(f"  {grp:22s} n={len(xs):4d} closer {k / len(xs):.3f} (sign test z = {z:+.1f}); median relative error "
              f"corrected {np.median(ec):.4f}, uncorrected {np.median(er):.4f}")
    print("  by effect (pendulum/cartpole/arm):")
    by = collections.defaultdict(list)
    for x in rows:
        if x["sys"] in small:
            by[x["eff"]].append(x)
    for e in sorted(by):
        xs = by[e]
        ec, er = np.array([x["ec"] for x in xs]), np.array([x["er"] for x in xs])
        print(f"    {e:24s} n={len(xs):3d} closer {np.mean(ec < er):.2f}  median error corrected {np.median(ec):.4f} "
              f"uncorrected {np.median(er):.4f}")
    print("(2) pendulum/cartpole/arm by the correction's size (largest over the fit's parameters)")
    xs = [x for x in rows if x["sys"] in small]
    for key, edges in (("mc_ratio", (0, 1, 2, 3, 5, np.inf)), ("sd_ratio", (0, 0.1, 0.3, 1, np.inf))):
        label = "|correction| / its Monte-Carlo sd" if key == "mc_ratio" else "|correction| / reported sd"
        for lo, hi in zip(edges[:-1], edges[1:]):
            s = [x for x in xs if lo <= x[key] < hi]
            if s:
                print(f"  {label} in [{lo}, {hi}): n={len(s):4d} closer {np.mean([x['ec'] < x['er'] for x in s]):.2f}")
    print("(3) coverage of the truth by 95 % intervals (one parameter on the true target)")
    for g, c in cov.items():
        n = c.pop("n")
        print(f"  {g:22s} n={n:4d} " + ", ".join(f"{k}: {v / n:.3f}" for k, v in c.items()))


if __name__ == "__main__":
    main()
