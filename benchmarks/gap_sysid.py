r"""Side by side: ``mujoco.sysid`` (MuJoCo 3.17, C rollouts + finite differences + least squares)
versus ddc's gap fit, on the same logs and the same single parameter.

Cases
-----
* ``pendulum_coulomb``: ``assets/pendulum.xml`` (1 kg at 1 m), the benchmark plant
  (``ddc.gap.plant``, 4x finer step, encoder quantization, noise) with joint Coulomb friction
  ``c`` = 0.6 N·m; 20 s at 100 Hz. Parameter: the hinge's ``frictionloss``.
* ``arm_payload``: ``assets/planar_arm_2.xml`` (horizontal 2-link arm, tracking excitation),
  payload ``Δm`` = 0.2 kg on ``link2``; 20 s at 100 Hz. Parameter: ``body_mass[link2]``.
* ``bam_xl330_coulomb`` (real data): the XL330 logs at firmware kp = 400 and the nominal model
  ``assets/gap/bam_xl330_pendulum_kp400.xml``. Parameter: the joint Coulomb friction; there is no
  ground truth, the reference is BAM's published ``m1`` ``friction_base`` (0.0128 N·m), fitted with a
  viscous term BAM also has, so the numbers are indicative only.

Both methods get the same windows: the log is cut into ``window_s`` pieces, each starting at the
logged (noisy) state and replaying the logged ctrl (zero-order hold). ``mujoco.sysid`` minimises
the normalised position + velocity residual with its ``mujoco`` least-squares optimiser
(finite-difference Jacobian, C rollouts on ``n_threads`` threads) over the single parameter
from the same initial guess and bounds; ddc fits the same single effect through
``ddc.gap.diagnose`` restricted to that effect (Levenberg-Marquardt through MJX forward-mode
Jacobians, on its 70 % training windows; sysid sees every window). Wall time: sysid's whole
optimisation (model recompilation per evaluation included); ddc's whole call including the one-time
MJX compilation, and its fit alone (``fit_s``).

Run: ``python -m benchmarks.gap_sysid --out benchmarks/results/gap_sysid [--quick]``.
Writes ``results.json`` and ``results.md``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from ddc._json import jsonable
from ddc.gap import plant as P


# ============================================================================ data
def make_case(name: str, duration: float, seed: int = 0) -> dict:
    """Model path, logs (dicts) and the true value for one case."""
    from ddc.gap import benchmark as B
    from ddc.gap import realdata as R
    from ddc.gap.cases import _excite

    rng = np.random.default_rng(seed)
    if name == "pendulum_coulomb":
        sysm = B.SYSTEMS["pendulum"]
        xml = sysm.xml()
        m = mujoco.MjModel.from_xml_path(str(xml))
        joint = P.joint_names(m)[0]
        c = 0.6
        plant = P.Plant(xml, [{"name": "joint_coulomb_friction", "joint": joint, "frictionloss": c}], log_dt=sysm.log_dt)
        N = int(round(duration / sysm.log_dt)) + 1
        u = P.multisine(rng, N, sysm.log_dt, m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1], amplitude=0.9)
        run = plant.run(N, [0.1], [0.0], u_ff=u, rng=rng)
        return {"name": name, "model": str(xml), "logs": [run.log], "param": ("joint_coulomb_friction", joint),
                "true": c, "init": 0.1, "bounds": (0.0, 3.0), "log_dt": sysm.log_dt}
    if name == "arm_payload":
        sysm = B.SYSTEMS["arm"]
        xml = sysm.xml()
        m = mujoco.MjModel.from_xml_path(str(xml))
        body = [n for n in ("link2", "fore") if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) >= 0][0]
        dm = 0.2
        plant = P.Plant(xml, [{"name": "body_mass", "body": body, "added_mass": dm}], log_dt=sysm.log_dt)
        N = int(round(duration / sysm.log_dt)) + 1
        _, ctrl = _excite(sysm, m, rng, N)
        run = plant.run(N, np.zeros(m.nq), np.zeros(m.nv), controller=ctrl, rng=rng)
        return {"name": name, "model": str(xml), "logs": [run.log], "param": ("body_mass", body),
                "true": dm, "init": 0.0, "bounds": (-0.2, 1.0), "log_dt": sysm.log_dt,
                "nominal_mass": float(m.body_mass[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)])}
    if name == "bam_xl330_coulomb":
        logs = []
        for path, mt in R.bam_extract_logs(400, torque=True):
            logs.append({k: v for k, v in np.load(path).items()})
        ref = R.bam_params("m1")
        return {"name": name, "model": str(R.bam_model_path(400)), "logs": logs, "param": ("joint_coulomb_friction", "servo"),
                "true": float(ref["friction_base"]), "init": 0.0, "bounds": (0.0, 0.2), "log_dt": 0.005,
                "reference": "BAM m1 friction_base (published fit, not ground truth)"}
    raise ValueError(f"unknown case {name!r}")


def windows(log: dict, window_s: float) -> list[tuple[int, int]]:
    n = len(log["time"])
    W = max(2, int(round(window_s / float(np.median(np.diff(log["time"]))))))
    return [(s, min(s + W, n - 1)) for s in range(0, n - 1, W) if min(s + W, n - 1) - s >= 2]


# ============================================================================ mujoco.sysid
def fit_sysid(case: dict, window_s: float, max_iters: int = 50, n_threads: int | None = None) -> dict:
    """Fit the case's single parameter with ``mujoco.sysid`` on windows of ``window_s`` seconds."""
    from mujoco import sysid

    effect, target = case["param"]
    spec = mujoco.MjSpec.from_file(case["model"])
    m = spec.compile()
    h = float(m.opt.timestep)
    joints = [n for n in P.joint_names(m)]
    names = [(j, sysid.SignalType.MjStateQPos) for j in joints] + [(j, sysid.SignalType.MjStateQVel) for j in joints]
    if effect == "joint_coulomb_friction":
        nominal = float(spec.joint(target).frictionloss)

        def modifier(s, p):
            s.joint(target).frictionloss = float(nominal + p.value[0])
    elif effect == "body_mass":
        nominal = float(spec.body(target).mass)

        def modifier(s, p):
            s.body(target).mass = float(nominal + p.value[0])
    else:
        raise ValueError(effect)
    params = sysid.ParameterDict()
    params.add(sysid.Parameter(effect, nominal=case["init"], min_value=case["bounds"][0], max_value=case["bounds"][1],
                               modifier=modifier))
    inits, ctrls, sens, seq = [], [], [], []
    skipped = 0
    for li, log in enumerate(case["logs"]):
        t = np.asarray(log["time"], float)
        k = int(round(float(np.median(np.diff(t))) / h))
        for a, b in windows(log, window_s):
            y = np.concatenate([log["qpos"][a + 1:b + 1], log["qvel"][a + 1:b + 1]], axis=1)
            if np.any(np.linalg.norm(y, axis=0) == 0):
                # sysid's default residual divides each signal by its norm over the sequence: a window
                # at rest (a servo's speed register exactly 0) would divide by zero. Left out for sysid.
                skipped += 1
                continue
            inits.append(sysid.create_initial_state(m, np.asarray(log["qpos"][a], float), np.asarray(log["qvel"][a], float)))
            u = np.repeat(np.asarray(log["ctrl"][a:b], float), k, axis=0)  # zero-order hold at the model step
            # every sequence starts at time 0 (sysid's rollouts start from the initial state's time)
            tu = h * np.arange(u.shape[0])
            ctrls.append(sysid.TimeSeries.from_control_names(tu, u, m))
            sens.append(sysid.TimeSeries.from_names(t[a + 1:b + 1] - t[a], y, m, names=names))
            seq.append(f"log{li}_{a}")
    ms = sysid.ModelSequences(case["name"], spec, seq, inits, ctrls, sens, allow_missing_sensors=True)
    kw = {} if n_threads is None else {"n_threads": n_threads}
    residual_fn = sysid.build_residual_fn(models_sequences=[ms], **kw)
    t0 = time.perf_counter()
    opt_params, res = sysid.optimize(initial_params=params, residual_fn=residual_fn, optimizer="mujoco",
                                     verbose=False, max_iters=max_iters)
    wall = time.perf_counter() - t0
    val = float(opt_params[effect].value[0])
    return {"value": val, "wall_s": wall, "n_windows": len(inits), "windows_skipped_at_rest": skipped,
            "window_s": window_s}


# ============================================================================ ddc
def fit_ddc(case: dict, window_s: float) -> dict:
    """Fit the same single effect with ddc: ``ddc.gap.diagnose`` restricted to that one effect
    (``DiagnoseConfig(effects=(effect,), blackbox=False)``), i.e. its Levenberg-Marquardt fit through
    MJX forward-mode Jacobians on the training windows (70 % of the windows; held-out scoring on the
    rest). ``wall_s`` is the whole call including the one-time MJX compilation; ``fit_s`` is the fit
    alone (``timing.fit_singles_s``)."""
    import tempfile

    from ddc import gap

    effect, target = case["param"]
    with tempfile.TemporaryDirectory() as td:
        paths = [P.save_log(Path(td) / f"log{i}.npz", lg) for i, lg in enumerate(case["logs"])]
        logs = [gap.load_log(p, model=case["model"]) for p in paths]
        cfg = gap.DiagnoseConfig(effects=(effect,), blackbox=False, window_s=window_s, progress=False)
        t0 = time.perf_counter()
        diag = gap.diagnose(case["model"], logs, cfg)
        wall = time.perf_counter() - t0
    entry = next((r for r in diag.data["ranking"] if r.get("effect") == effect), {})
    params = entry.get("params") or {}
    val = None
    for k, v in params.items():
        if f"[{target}]" in k:
            val = float(v)
    if val is None and params:
        val = float(list(params.values())[0])
    tm = diag.data.get("timing", {})
    return {"value": val, "wall_s": wall, "fit_s": tm.get("fit_singles_s"), "localize_s": tm.get("localize_s"),
            "heldout_shrink": entry.get("shrink"), "ci": list((entry.get("params_ci") or {}).values())[:1],
            "iterations": (entry.get("fit") or {}).get("iterations"), "n_windows": (entry.get("fit") or {}).get("windows"),
            "best_effect": diag.data.get("best_effect"), "raw": params}


def _get(o, k, default=None):
    if isinstance(o, dict):
        return o.get(k, default)
    return getattr(o, k, default)


# ============================================================================ main
def run(out, *, quick: bool = False, cases=None, window_s: float = 0.3, long_window_s: float = 2.0, seed: int = 0,
        skip_ddc: bool = False) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases = cases or ["pendulum_coulomb", "arm_payload", "bam_xl330_coulomb"]
    duration = 8.0 if quick else 20.0
    rows = []
    for name in cases:
        case = make_case(name, duration, seed)
        row = {"case": name, "param": list(case["param"]), "true": case["true"], "init": case["init"],
               "bounds": list(case["bounds"]), "model": case["model"], "n_logs": len(case["logs"]),
               "samples": int(sum(len(lg["time"]) for lg in case["logs"])), "window_s": window_s,
               "reference": case.get("reference", "plant label (ground truth)")}
        for meth, fn in (("mujoco_sysid", lambda c: fit_sysid(c, window_s, max_iters=20 if quick else 50)),
                         ("mujoco_sysid_long", lambda c: fit_sysid(c, long_window_s, max_iters=20 if quick else 50)),
                         ("ddc", lambda c: fit_ddc(c, window_s))):
            if (meth == "ddc" and skip_ddc) or (meth == "mujoco_sysid_long" and not long_window_s):
                continue
            try:
                r = fn(case)
                v = r["value"]
                r["rel_error"] = abs(v - case["true"]) / abs(case["true"]) if v is not None and case["true"] else None
            except Exception as e:  # report the failure, do not hide it
                import traceback

                r = {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()[-1500:]}
            row[meth] = r
            print(f"[{name}] {meth}: {json.dumps({k: v for k, v in r.items() if k not in ('raw', 'traceback')})}", flush=True)
        rows.append(row)
    res = {"rows": rows, "config": {"quick": quick, "window_s": window_s, "long_window_s": long_window_s, "seed": seed,
                                    "duration_s": duration, "load_average": list(os.getloadavg())},
           "versions": {"mujoco": mujoco.__version__, "python": sys.version.split()[0], "numpy": np.__version__},
           "machine": {"node": platform.node(), "cpu_count": os.cpu_count(), "machine": platform.machine()}}
    try:
        import jax

        res["versions"]["jax"] = jax.__version__
        res["machine"]["jax_backend"] = jax.default_backend()
    except Exception:  # pragma: no cover
        pass
    (out / "results.json").write_text(json.dumps(jsonable(res), indent=1))
    (out / "results.md").write_text(markdown(res))
    return res


def markdown(res: dict) -> str:
    L = ["# mujoco.sysid vs ddc gap fit (same logs, same single parameter)", "",
         f"sysid A: the same {res['config']['window_s']} s windows as ddc; sysid B: {res['config'].get('long_window_s')} s "
         "windows (its more natural long sequences).", "",
         "| case | parameter | true / reference | sysid A value | A rel. err | A wall [s] | sysid B value | B rel. err | B wall [s] | ddc value | ddc rel. err | ddc wall [s] |",
         "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]

    def f(r, k, fmt="{:.4g}"):
        if r is None:
            return "skipped"
        if "error" in r:
            return "failed"
        v = r.get(k)
        return "n/a" if v is None else fmt.format(v)

    for row in res["rows"]:
        s, s2, d = row.get("mujoco_sysid"), row.get("mujoco_sysid_long"), row.get("ddc")
        L.append(f"| {row['case']} | {row['param'][0]}[{row['param'][1]}] | {row['true']:.4g} | {f(s, 'value')} | "
                 f"{f(s, 'rel_error', '{:.1%}')} | {f(s, 'wall_s', '{:.1f}')} | {f(s2, 'value')} | {f(s2, 'rel_error', '{:.1%}')} | "
                 f"{f(s2, 'wall_s', '{:.1f}')} | {f(d, 'value')} | {f(d, 'rel_error', '{:.1%}')} | {f(d, 'wall_s', '{:.1f}')} |")
    L += ["", f"windows of {res['config']['window_s']} s; logs of {res['config']['duration_s']} s (synthetic cases). "
          "ddc wall = whole diagnose call incl. one-time MJX compilation; ddc fit-only times: "
          + ", ".join(f"{r['case']} {r['ddc'].get('fit_s', float('nan')):.1f} s" for r in res["rows"]
                      if isinstance(r.get("ddc"), dict) and r["ddc"].get("fit_s") is not None)
          + ". Errors of failed runs are in results.json.", ""]
    for row in res["rows"]:
        for meth in ("mujoco_sysid", "mujoco_sysid_long", "ddc"):
            r = row.get(meth) or {}
            if "error" in r:
                L.append(f"* {row['case']} / {meth} failed: `{r['error']}`")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks.gap_sysid", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="benchmarks/results/gap_sysid")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--cases", default=None, help="comma-separated subset")
    ap.add_argument("--window", type=float, default=0.3, help="window length [s] (both methods)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--long-window", type=float, default=2.0, help="window of the second sysid run [s] (0: skip)")
    ap.add_argument("--skip-ddc", action="store_true")
    args = ap.parse_args(argv)
    run(args.out, quick=args.quick, cases=args.cases.split(",") if args.cases else None, window_s=args.window,
        long_window_s=args.long_window, seed=args.seed, skip_ddc=args.skip_ddc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
