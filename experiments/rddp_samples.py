r"""RDDP solution quality against the number of samples per step :math:`M \in \{1, 2, 4, 8, 16, 32\}`.

Problem: the MJX pendulum swing-up of ``experiments/rddp_swingup.py`` (:math:`N = 400`,
:math:`\Delta t = 5` ms, :math:`U_0 = 0`, the saddle where iLQR is stuck), solved by RDDP with
the adaptive schedule of that script for several seeds per :math:`M`. Reported per :math:`M`:
success rate (tip within 5 cm of upright on the unsmoothed rollout), median / best true
cost, median iterations, median sample counts (see ``experiments/rddp_common.py``), and the
median wall time per solve (compilation excluded: seed 0 pays it and is not timed).

Run: ``python -m experiments.rddp_samples [--quick] [--Ms 1,2,4,8,16,32] [--seeds 8]
[--batched]`` (``--batched`` solves all seeds of one :math:`M` at once with
``ddp.solve_many``: use it on a GPU).
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from experiments import rddp_common as C
from experiments import rddp_swingup as S

NAME = "rddp_samples"
FULL_MS = (1, 2, 4, 8, 16, 32)
QUICK_MS = (2, 4)


def main(argv=None) -> int:
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--Ms", default=None, help="comma list of M (default 1,2,4,8,16,32; quick: 2,4)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per M (default 8; quick: 2)")
    ap.add_argument("--batched", action="store_true", help="ddp.solve_many over the seeds (GPU)")
    ap.add_argument("--resume", action="store_true", help="keep the other M of an earlier results.json (same setup)")
    args = ap.parse_args(argv)
    jax = C.setup_jax(args.platform)
    import jax.numpy as jnp

    from ddc import ddp
    from ddc._types import Status

    Ms = tuple(int(m) for m in args.Ms.split(",")) if args.Ms else (QUICK_MS if args.quick else FULL_MS)
    n_seeds = args.seeds or (2 if args.quick else 8)
    base = S.Config()
    t0 = time.time()
    Path(args.out).mkdir(parents=True, exist_ok=True)
    env, problem, data, tip = S.make_problem(base)
    ev = S.evaluator(base, tip, env.mj_model.nq)
    U0 = jnp.zeros((base.N, 1))
    per_M, rows = {}, []
    prev = Path(args.out) / "results.json"
    if args.resume and prev.exists():  # keep the other M of an earlier run with the same setup
        old = json.loads(prev.read_text())
        if old.get("quick") == args.quick and old.get("seeds") == n_seeds and old.get("config") == json.loads(json.dumps(asdict(base))):
            per_M = {k: v for k, v in old["per_M"].items() if int(k) not in Ms}
            rows = [r for r in old.get("table", []) if int(r["method"].split("M=")[1]) not in Ms]
            print(f"resumed M = {sorted(int(k) for k in per_M)} from {prev}", flush=True)
        else:
            print(f"not resuming: {prev} has another setup", flush=True)
    for M in Ms:
        cfg = replace(base, M=M)
        rcfg = S.methods(cfg)["rddp_adaptive"]
        keys = [jax.random.PRNGKey(1000 * args.seed + s) for s in range(n_seeds)]
        runs, walls = [], []
        if args.batched:
            X0 = jnp.broadcast_to(data.x0, (n_seeds,) + data.x0.shape)
            for rep in range(2):  # the first call compiles
                t = time.perf_counter()
                res = ddp.solve_many(problem, ddp.ProblemData(x0=X0), U0, rcfg, key=jax.random.PRNGKey(args.seed),
                                     batch_params=False)
                jax.block_until_ready(res.cost)
                w = time.perf_counter() - t
            walls = [w / n_seeds]
            results = [jax.tree_util.tree_map(lambda a, i=i: a[i], res) for i in range(n_seeds)]
        else:
            results = []
            for i, k in enumerate(keys):
                r, w = C.solve_timed(problem, data, U0, rcfg, k)
                results.append(r)
                if i > 0:
                    walls.append(w)
        for r in results:
            Xt = np.asarray(C.true_rollout(problem.dynamics, data.x0, r.U))
            e = ev(Xt, np.asarray(r.U))
            runs.append({"n_iter": int(r.n_iter), "status": Status.name(r.status), "true_cost": float(r.true_cost),
                         "tip_distance": float(e["value"]), "success": bool(e["success"]),
                         **C.sample_counts(int(r.n_iter), rcfg, base.N)})
        succ = np.array([r["success"] for r in runs])
        cost = np.array([r["true_cost"] for r in runs])
        agg = {"M": M, "seeds": n_seeds, "success_rate": float(succ.mean()), "median_true_cost": float(np.median(cost)),
               "best_true_cost": float(cost.min()), "worst_true_cost": float(cost.max()),
               "median_true_cost_successful": float(np.median(cost[succ])) if succ.any() else None,
               "median_iters": float(np.median([r["n_iter"] for r in runs])),
               "median_samples_formula": float(np.median([r["samples_formula"] for r in runs])),
               "median_env_steps": float(np.median([r["env_steps"] for r in runs])),
               "median_wall_s_per_solve": float(np.median(walls)) if walls else None, "runs": runs}
        per_M[str(M)] = agg
        per_M = dict(sorted(per_M.items(), key=lambda kv: int(kv[0])))
        print(f"M={M}: success {agg['success_rate']:.2f}, median true cost {agg['median_true_cost']:.4g}, "
              f"median iters {agg['median_iters']:.0f}, median env steps {agg['median_env_steps']:.3g}", flush=True)
        rows.append({"task": "pendulum_swingup (M sweep)", "method": f"rddp_adaptive M={M}",
                     "success": bool(agg["success_rate"] == 1.0), "metric": f"success rate over {n_seeds} seeds",
                     "value": agg["success_rate"], "target": "1", "n_iter": agg["median_iters"],
                     "status": "median over seeds", "true_cost": agg["median_true_cost"],
                     "samples_formula": agg["median_samples_formula"], "env_steps": agg["median_env_steps"],
                     "wall_s": agg["median_wall_s_per_solve"]})
        rows.sort(key=lambda r: int(r["method"].split("M=")[1]))
        # written after every M, so an interrupted sweep keeps the finished values
        figs = [plot(per_M, f"{args.out}/quality_vs_M.png")]
        C.write_results(args.out, NAME, {"quick": args.quick, "config": asdict(base), "Ms": list(Ms), "seeds": n_seeds,
                                         "Ms_done": sorted(int(k) for k in per_M), "batched": args.batched, "per_M": per_M,
                                         "table": rows, "figures": figs, "wall_s": time.time() - t0},
                        docs=not args.no_docs)
    return 0


def plot(per_M: dict, path) -> str:
    plt = C._plt()
    Ms = np.array([v["M"] for v in per_M.values()])
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.6))
    ax[0].plot(Ms, [v["success_rate"] for v in per_M.values()], "o-")
    ax[0].set_ylabel("success rate (tip < 5 cm)")
    ax[0].set_ylim(-0.05, 1.05)
    for v in per_M.values():
        c = [r["true_cost"] for r in v["runs"]]
        ax[1].scatter([v["M"]] * len(c), c, s=12, alpha=0.6, color="tab:blue")
    ax[1].plot(Ms, [v["median_true_cost"] for v in per_M.values()], "k-", label="median")
    ax[1].set_yscale("log")
    ax[1].set_ylabel("true cost (each seed)")
    ax[1].legend(fontsize=7)
    ax[2].plot(Ms, [v["median_env_steps"] for v in per_M.values()], "o-", label="env steps (all evaluated)")
    ax[2].plot(Ms, [v["median_samples_formula"] for v in per_M.values()], "s--", label="iters × (M + L) × N")
    ax[2].set_yscale("log")
    ax[2].set_ylabel("samples (median)")
    ax[2].legend(fontsize=7)
    for a in ax:
        a.set_xscale("log", base=2)
        a.set_xlabel("M (samples per step)")
        a.grid(alpha=0.3)
    fig.suptitle("RDDP (adaptive) on the MJX pendulum swing-up: quality vs M", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


if __name__ == "__main__":
    sys.exit(main())
