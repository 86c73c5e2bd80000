r"""Shared helpers of the RDDP experiments (``experiments/rddp_*.py``) and the docs table.

Each experiment compares, on one MJX environment (``ddc.envs.make(name, mode="differentiable")``,
dynamics ``ddc.dynamics.from_env``, state ``x = [qpos, qvel, act, time]``; the costs ignore
``time``), three solvers of ``ddc.ddp``:

* ``ddp``            iLQR (Gauss-Newton DDP) on the unsmoothed dynamics (``method="ilqr"``);
* ``rddp_fixed``     RDDP with a fixed noise level :math:`\varepsilon` (one schedule level);
* ``rddp_adaptive``  RDDP with the adaptive schedule :math:`\varepsilon\leftarrow\varepsilon/\rho`,
  :math:`\alpha\leftarrow\alpha/\gamma` (Le Lidec et al. 2022, Alg. 1).

Sample accounting (environment steps, :math:`N` the horizon, :math:`M` samples per step,
:math:`L` line-search step sizes, :math:`n` iterations):

* ``samples_formula`` :math:`= n\,(M + L)\,N` — the count the project issue asks for
  ("iterations × (M + line-search rollouts) × N");
* ``env_steps`` :math:`= n\,(M(L+2) + 1)\,N + (M+1)N` — what ``ddc.ddp``'s RDDP actually
  evaluates: each line-search rollout is itself smoothed with the same :math:`M` samples
  (:math:`LMN`), the nominal is re-rolled under the new samples (:math:`MN`), linearized at
  :math:`M` points (:math:`MN`, forward-mode Jacobians), and the true cost is rolled out once
  (:math:`N`); plus the initial smoothed rollout and linearization. For iLQR (:math:`M = 1`,
  unsmoothed, no re-roll): :math:`n(L+1)N + 2N`.

``python -m experiments.rddp_common`` regenerates ``docs/rddp.md`` from the results JSON files
(every experiment script also does so after writing its results to the default location).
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

from ddc._json import jsonable
from ddc._paths import ROOT

RESULTS = ROOT / "experiments" / "results"
BENCH_RESULTS = ROOT / "benchmarks" / "results"
DOCS = ROOT / "docs" / "rddp.md"
CACHE = Path(os.environ.get("JAX_COMPILATION_CACHE_DIR", str(ROOT / ".jax_cache")))
RDDP_SCRIPTS = ("rddp_swingup", "rddp_friction", "rddp_cube", "rddp_quadrotor", "rddp_hopper",
                "rddp_samples", "rddp_ppo", "rddp_ppo_gpu", "rddp_pendulum")


# ----------------------------------------------------------------------------- process setup


def setup_jax(platform_name: str | None = None, x64: bool = True):
    """float64 + the persistent compilation cache (``$JAX_COMPILATION_CACHE_DIR`` or ``.jax_cache``).

    Must run before the first jitted call. ``platform_name`` (``"cpu"``/``"gpu"``) pins JAX's
    backend. Returns the ``jax`` module.
    """
    os.environ.setdefault("MUJOCO_GL", "osmesa" if platform_name in (None, "cpu") else "egl")
    import jax

    if platform_name:
        jax.config.update("jax_platforms", platform_name)
    jax.config.update("jax_enable_x64", bool(x64))
    jax.config.update("jax_compilation_cache_dir", str(CACHE))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    return jax


def parser(name: str, doc: str | None = None) -> argparse.ArgumentParser:
    """The common CLI: ``--out DIR --quick --platform --seed --no-render --no-docs``."""
    ap = argparse.ArgumentParser(prog=f"experiments.{name}", description=doc,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(RESULTS / name), help="results folder (default experiments/results/<name>)")
    ap.add_argument("--quick", action="store_true", help="small CPU version (tests use this)")
    ap.add_argument("--platform", default=None, help="JAX platform: cpu or gpu (default: JAX's choice)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-render", action="store_true", help="skip the rendered clips")
    ap.add_argument("--no-docs", action="store_true", help="do not regenerate docs/rddp.md")
    return ap


def cpu_model() -> str:
    """CPU model name from ``/proc/cpuinfo`` (``platform.processor()`` elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def metadata() -> dict:
    """Versions and machine (for every results.json)."""
    import jax
    import jaxlib
    import mujoco

    import ddc

    vers = {"python": sys.version.split()[0], "jax": jax.__version__, "jaxlib": jaxlib.__version__,
            "mujoco": mujoco.__version__, "numpy": np.__version__, "ddc": ddc.__version__}
    for mod in ("mujoco.mjx", "brax", "crocoddyl", "scipy", "matplotlib"):
        try:
            m = __import__(mod, fromlist=["_"])
            vers[mod.replace("mujoco.mjx", "mujoco_mjx")] = getattr(m, "__version__", "?")
        except Exception:  # noqa: BLE001 - optional
            pass
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = None
    machine = {"node": platform.node(), "system": platform.system(), "machine": platform.machine(),
               "cpu_model": cpu_model(), "cpu_count": os.cpu_count(), "load_avg_1min": load,
               "jax_backend": jax.default_backend(), "jax_devices": [str(d) for d in jax.devices()],
               "x64": bool(jax.config.jax_enable_x64)}
    return {"versions": vers, "machine": machine, "date": time.strftime("%Y-%m-%d %H:%M:%S")}


def write_results(out, name: str, payload: dict, *, docs: bool = True) -> Path:
    """Write ``out/results.json`` (payload + metadata); regenerate docs/rddp.md if ``docs``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = {"experiment": name, **jsonable(payload), **metadata()}
    path = out / "results.json"
    path.write_text(json.dumps(data, indent=1))
    if docs:
        regenerate_docs()
    return path


# ----------------------------------------------------------------------------- solver helpers


def rddp_config(*, M: int = 4, eps_init: float = 1.0, eps_min: float = 1e-2, alpha_init: float = 1e-2,
                alpha_min: float = 1e-4, rho: float = 2.0, gamma: float = 2.0, max_iter: int = 60,
                max_level_iter: int = 15, fixed: bool = False, noise_scale=None, estimator="first_order",
                x_jacobian: str = "sampled_mean"):
    """A ``ddp.DDPConfig`` for RDDP. ``fixed``: one level at ``eps_init`` with tolerance
    ``alpha_min`` (the fixed-noise baseline); else the adaptive schedule."""
    from ddc import ddp
    from ddc import smoothing as sm

    if fixed:
        sched = sm.AdaptiveSchedule(eps_init=eps_init, eps_min=eps_init, alpha_init=alpha_min, alpha_min=alpha_min,
                                    rho=rho, gamma=gamma)
        level = max_iter
    else:
        sched = sm.AdaptiveSchedule(eps_init=eps_init, eps_min=eps_min, alpha_init=alpha_init, alpha_min=alpha_min,
                                    rho=rho, gamma=gamma)
        level = max_level_iter
    sc = ddp.SmoothingConfig(num_samples=int(M), estimator=estimator, x_jacobian=x_jacobian, schedule=sched,
                             max_level_iter=int(level),
                             noise_scale=None if noise_scale is None else tuple(float(s) for s in noise_scale))
    return ddp.DDPConfig(method="ilqr", max_iter=int(max_iter), smoothing=sc)


def sample_counts(n_iter: int, config, N: int) -> dict:
    """Environment-step counts of a solve (see the module docstring)."""
    L = len(config.line_search)
    n = int(n_iter)
    if config.smoothing is None:
        return {"samples_formula": n * (1 + L) * N, "env_steps": n * (L + 1) * N + 2 * N}
    M = config.smoothing.num_samples
    return {"samples_formula": n * (M + L) * N, "env_steps": n * (M * (L + 2) + 1) * N + (M + 1) * N}


def history(res) -> dict:
    """Per-iteration histories of a ``DDPResult``, cut at ``n_iter`` (lists, NaN -> None)."""
    n = int(res.n_iter) + 1
    get = lambda a: [None if not np.isfinite(v) else float(v) for v in np.asarray(a)[:n]]  # noqa: E731
    return {"cost": get(res.cost_history), "true_cost": get(res.true_cost_history), "qu_norm": get(res.qu_norm_history),
            "eps": get(res.eps_history), "mu": get(res.mu_history), "step": get(res.step_history)}


def solve_timed(problem, data, U0, config, key):
    """``(result, wall seconds)`` of one ``ddp.solve`` (compile included on a first call)."""
    import jax

    from ddc import ddp

    t = time.perf_counter()
    res = ddp.solve(problem, data, U0, config, key=key)
    jax.block_until_ready(res.cost)
    return res, time.perf_counter() - t


def true_rollout(f, x0, U, params=None):
    """``X [T+1, nx]`` of ``U`` on the unsmoothed dynamics (open loop)."""
    from ddc.rollout import rollout

    return rollout(f, x0, U, params)


def summary(name: str, res, config, N: int, wall: float, extra: dict | None = None) -> dict:
    """Scalars of one solve for results.json."""
    from ddc._types import Status

    d = {"method": name, "n_iter": int(res.n_iter), "status": Status.name(res.status),
         "cost": float(res.cost), "true_cost": float(res.true_cost), "qu_norm": float(res.qu_norm),
         "wall_s_incl_compile": float(wall), "M": None if config.smoothing is None else config.smoothing.num_samples,
         **sample_counts(int(res.n_iter), config, N), "history": history(res)}
    d.update(extra or {})
    return d


def run_task(task: str, env, problem, data, U0, methods: dict, evaluate, *, key, out, render: bool = True,
             log=print) -> tuple[dict, list[dict]]:
    """Solve one task with every method and evaluate the controls on the unsmoothed dynamics.

    Args:
      methods: name -> ``ddp.DDPConfig``.
      evaluate: ``(X_true [T+1, nx], U [T, nu]) -> dict`` with at least ``success`` (bool),
        ``metric`` (str), ``value`` (float), ``target`` (str).
    Returns ``(runs, rows)``: per-method summaries (with ``history``) and docs-table rows.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs, rows = {}, []
    for name, cfg in methods.items():
        res, wall = solve_timed(problem, data, U0, cfg, key)
        Xt = np.asarray(true_rollout(problem.dynamics, data.x0, res.U, data.params))
        ev = {k: (float(v) if hasattr(v, "dtype") and np.ndim(v) == 0 else v)
              for k, v in evaluate(Xt, np.asarray(res.U)).items()}
        ev["success"] = bool(ev["success"])
        ev["u_max_abs"] = float(np.max(np.abs(np.asarray(res.U))))
        s = summary(name, res, cfg, problem.horizon, wall, ev)
        if render:
            s["clip"] = render_clip(env, Xt, out / f"{task}_{name}")
        np.savez(out / f"{task}_{name}.npz", U=np.asarray(res.U), X_true=Xt, X_nominal=np.asarray(res.X))
        runs[name] = s
        log(f"[{task}] {name}: {s['status']} after {s['n_iter']} it, true cost {s['true_cost']:.5g}, "
            f"{ev['metric']} = {ev['value']:.4g} (target {ev['target']}) -> {'OK' if ev['success'] else 'FAIL'}; "
            f"{wall:.1f} s incl. compile")
        rows.append({"task": task, "method": name, "success": ev["success"], "metric": ev["metric"],
                     "value": ev["value"], "target": ev["target"], "n_iter": s["n_iter"], "status": s["status"],
                     "true_cost": s["true_cost"], "samples_formula": s["samples_formula"],
                     "env_steps": s["env_steps"], "wall_s": round(wall, 1)})
    return runs, rows


# ----------------------------------------------------------------------------- plots and clips


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


COLORS = {"ddp": "tab:red", "rddp_fixed": "tab:orange", "rddp_adaptive": "tab:blue"}


def plot_convergence(runs: dict, path, title: str = "") -> Path:
    """Two panels: true (unsmoothed) cost and ``‖Q_u‖_∞`` vs iteration, one line per method.

    ``runs``: method -> summary dict (with ``history``)."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    for name, r in runs.items():
        h = r["history"]
        it = np.arange(len(h["true_cost"]))
        c = np.array([np.nan if v is None else v for v in h["true_cost"]])
        q = np.array([np.nan if v is None else v for v in h["qu_norm"]])
        kw = dict(color=COLORS.get(name), label=f"{name} ({r['status']}, {r['n_iter']} it)", marker=".", ms=3)
        ax[0].plot(it, c, **kw)
        ax[1].plot(it, np.maximum(q, 1e-16), **kw)
    ax[0].set_yscale("log")
    ax[0].set_ylabel("true cost J(U) (unsmoothed rollout)")
    ax[1].set_yscale("log")
    ax[1].set_ylabel(r"$\|Q_u\|_\infty$ (RDDP: of the smoothed problem)")
    for a in ax:
        a.set_xlabel("iteration")
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def render_clip(env, X, path, *, fps: float = 25.0, dt: float | None = None, width: int = 320, height: int = 240,
                camera: str | None = "main", max_frames: int = 80) -> dict:
    """Render the packed states ``X [T+1, nx]`` to a GIF at ``path`` (plus a contact-sheet PNG).

    Uses ``ddc.viz`` (OSMesa on CPU, ``MUJOCO_GL=egl`` on GPU). Returns ``{"ok", "path"|"error"}``
    instead of raising: a missing GL backend must not lose the numbers.
    """
    try:
        from ddc import viz

        X = np.asarray(X)
        stride = max(1, int(np.ceil(len(X) / max_frames)))
        frames = viz.render(env, X, width=width, height=height, camera=camera, stride=stride)
        step_dt = (dt if dt is not None else env.dt) * stride
        gif = viz.save_gif(frames, Path(path).with_suffix(".gif"), fps=min(fps, 1.0 / step_dt))
        idx = np.linspace(0, len(frames) - 1, min(6, len(frames))).astype(int)
        png = viz.contact_sheet([frames[i] for i in idx], [f"t={i * step_dt:.2f}s" for i in idx],
                                Path(path).with_suffix(".png"), ncols=len(idx))
        return {"ok": True, "path": str(gif), "sheet": str(png), "frames": int(len(frames))}
    except Exception as e:  # noqa: BLE001 - report, do not crash the experiment
        return {"ok": False, "error": f"{type(e).__name__}: {e}"[:400],
                "hint": "run on the GPU with MUJOCO_GL=egl, or install libosmesa6"}


# ----------------------------------------------------------------------------- docs table


def _fmt(v, nd=3):
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, float):
        return f"{v:.{nd}g}"
    return str(v).replace("|", "\\|")  # a literal | would split the Markdown cell


def _rows_of(data: dict) -> list[dict]:
    return list(data.get("table", []))


def regenerate_docs(path: Path = DOCS) -> Path:
    """Write ``docs/rddp.md``: the hand-written intro plus one table row per (task, method),
    taken from ``experiments/results/rddp_*/results.json`` and
    ``benchmarks/results/crocoddyl_compare/results.json``."""
    rows, sources, extras = [], [], []
    for name in RDDP_SCRIPTS:
        js = RESULTS / name / "results.json"
        if not js.exists():
            continue
        d = json.loads(js.read_text())
        sources.append(f"`{js.relative_to(ROOT)}` ({'quick' if d.get('quick') else 'full'}, {d.get('date', '?')}, "
                       f"{d.get('machine', {}).get('cpu_model', '?')}, jax {d.get('versions', {}).get('jax', '?')} "
                       f"on {d.get('machine', {}).get('jax_backend', '?')})")
        tag = " [quick]" if d.get("quick") else ""
        tag += f" [{d['machine']['jax_backend']}]" if d.get("machine", {}).get("jax_backend") not in (None, "cpu") else ""
        rows += [{**r, "task": f"{r.get('task')}{tag}"} for r in _rows_of(d)]
        if d.get("claims"):
            extras.append(f"### {name}: claims (measured)\n\n" + "\n".join(
                f"- `{k}`: {json.dumps(v)}" for k, v in d["claims"].items()) + "\n")
        if d.get("markdown"):
            extras.append(f"### {name}\n\n{d['markdown']}\n")
        for fig in d.get("figures", []):
            extras.append(f"![{name}: {Path(fig).stem}]({os.path.relpath(Path(fig).resolve(), path.parent.resolve())})\n")
    croc = BENCH_RESULTS / "crocoddyl_compare" / "results.json"
    croc_md = BENCH_RESULTS / "crocoddyl_compare" / "table.md"
    L = ["# RDDP on nonsmooth MJX problems", "",
         "Randomized DDP (Le Lidec, Montaut, Schmid, Laptev, Carpentier 2022, *Leveraging randomized "
         "smoothing for optimal control of nonsmooth dynamical systems*) against iLQR on problems where the "
         "gradient of the MJX dynamics is zero or uninformative at the initial guess (zero controls): a "
         "symmetric swing-up (exact saddle), dry joint friction (stiction plateau), contact (cube on a table, "
         "quadrotor on the ground, a hopping leg).",
         "",
         "This file is regenerated from the JSON results by `python -m experiments.rddp_common` "
         "(each `experiments/rddp_*.py` script does it after writing its results); do not edit the tables "
         "by hand. `make reproduce-rddp` runs all the scripts.",
         "",
         "Methods: `ddp` = iLQR (Gauss-Newton DDP, `ddc.ddp`, `method=\"ilqr\"`) on the unsmoothed "
         "dynamics; `rddp_fixed` = RDDP with a fixed noise level; `rddp_adaptive` = RDDP with the adaptive "
         "(ε, α) schedule. `true cost` is the cost of the returned controls rolled out open loop on the "
         "*unsmoothed* dynamics. `samples (issue formula)` = iterations × (M + line-search rollouts) × N; "
         "`env steps` counts every MJX step the solver evaluated (line-search rollouts are smoothed too, "
         "see `experiments/rddp_common.py`). `wall` includes JIT compilation.",
         "", "Task choices (see each script's docstring):", "",
         "- swing-up: the issue's cost (w_p = 2, w_u = 2e-5, N = 400, dt = 5 ms) on the MJX `pendulum`, "
         "torque limit raised from 5 to 20 N·m (the solution needs about 7.2 N·m).",
         "- dry friction: asymmetric tip targets (pendulum horizontal, double pendulum at 135°, cart-pole tip 0.5 m "
         "to the side), so that without friction ∇J ≠ 0 at U = 0 and what stops iLQR is the friction alone; "
         "double-pendulum friction 0.5 N·m (env default 0.05).",
         "- hopper: \"30 cm above the ground\" is read as the base rising 30 cm above its standing height "
         "(z* = 0.539 m), since a stretched leg already puts the base at 0.336 m without leaving the ground.",
         "- quadrotor: RDDP and iLQR both get `max_iter = 10`.",
         "",
         "GPU: every script takes `--platform gpu`; the PPO comparison is GPU work: "
         "`MUJOCO_GL=egl python -m experiments.rddp_ppo --platform gpu` (on a CPU it runs its `--quick` version).",
         "", "## Results", "",
         "| task | method | success | metric | value | target | iters | status | true cost | samples (issue formula) | env steps | wall [s] |",
         "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        L.append("| " + " | ".join(_fmt(r.get(k)) for k in (
            "task", "method", "success", "metric", "value", "target", "n_iter", "status", "true_cost",
            "samples_formula", "env_steps", "wall_s")) + " |")
    if not rows:
        L.append("| (no results yet) | | | | | | | | | | | |")
    missing = [n for n in RDDP_SCRIPTS if not (RESULTS / n / "results.json").exists() and n != "rddp_ppo_gpu"]
    L += ["", "Sources: " + ("; ".join(sources) if sources else "none yet"), ""]
    if missing:
        L += ["No results yet for: " + ", ".join(f"`{n}`" for n in missing)
              + f" (run `python -m experiments.<name>`).", ""]
    if extras:
        L += ["## Details", ""] + extras
    L += ["## Crocoddyl side-by-side", ""]
    if croc_md.exists():
        L += [croc_md.read_text(), ""]
    elif croc.exists():
        L += [f"See `{croc.relative_to(ROOT)}`.", ""]
    else:
        L += ["Not run yet: `python -m benchmarks.crocoddyl_compare`.", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(L))
    return path


def main(argv=None) -> int:
    """``python -m experiments.rddp_common [--out DIR]``: regenerate docs/rddp.md (and index it)."""
    ap = argparse.ArgumentParser(prog="experiments.rddp_common", description=regenerate_docs.__doc__)
    ap.add_argument("--out", default=None, help="also write DIR/results.json listing the indexed files")
    ap.add_argument("--quick", action="store_true", help="accepted for run_all; no effect")
    args = ap.parse_args(argv)
    p = regenerate_docs()
    print(f"wrote {p}")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        found = [str((RESULTS / n / "results.json").relative_to(ROOT)) for n in RDDP_SCRIPTS
                 if (RESULTS / n / "results.json").exists()]
        (out / "results.json").write_text(json.dumps({"experiment": "rddp_common", "docs": str(p.relative_to(ROOT)),
                                                      "indexed": found}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
