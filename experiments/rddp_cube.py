r"""Cube on a table (contact + Coulomb friction): lift (and slide) from zero controls.

``ddc.envs.make("cube", mode="differentiable")``: a 1 kg, 10 cm cube at rest on the table,
actuated by a world-frame force/torque ``u = [F (3), τ (3)]`` (±20 N, ±2 N·m), control period
:math:`\Delta t = 20` ms (5 Euler steps of 4 ms), :math:`N = 50` (1 s).

Cost :math:`w_p\|p_N - p^*\|^2 + w_v\|v_N\|^2 + w_q(1 - q_{w,N}^2) + \sum_t w_u\|u_t\|^2`,
``lift``: :math:`p^* = (0, 0, 0.2)` m (a vertical force above :math:`mg = 9.81` N is needed);
``slide``: :math:`p^* = (0.3, 0, 0.05)` m (a horizontal force above :math:`\mu m g = 4.9` N).
At :math:`U = 0` the cube rests in contact: a small force changes nothing but the (soft)
contact force, so :math:`\partial x_{t+1}/\partial u` is zero up to MuJoCo's constraint softness
and iLQR's step from :math:`U = 0` cannot leave the contact. RDDP's noise (scaled per control:
``noise_scale`` = 1 on forces, 0.1 on torques) crosses the thresholds.

Success: the open-loop rollout of the returned controls on the unsmoothed MJX dynamics ends
with the cube centre within 2 cm of :math:`p^*`.

Run: ``python -m experiments.rddp_cube [--quick] [--tasks lift,slide]``.
"""
from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from experiments import rddp_common as C

NAME = "rddp_cube"
TARGETS = {"lift": (0.0, 0.0, 0.2), "slide": (0.3, 0.0, 0.05)}


@dataclass(frozen=True)
class Config:
    N: int = 50
    w_p: float = 10.0
    w_v: float = 0.1
    w_q: float = 0.1
    w_u: float = 1e-4
    tol: float = 0.02
    M: int = 4
    eps_init: float = 10.0  # N (torques: x 0.1)
    eps_min: float = 1e-2
    alpha_init: float = 1e-2
    alpha_min: float = 1e-6
    eps_fixed: float = 2.0
    max_iter: int = 80
    max_level_iter: int = 8
    ddp_max_iter: int = 80
    # MJX's Jacobians of this step are NaN in every entry (jacfwd and jacrev, resting in contact
    # and, with opt.iterations = 1, also in the air; cf. MJX issues #1349/#1517), so RDDP here
    # is derivative-free: zero-order estimator in u, central differences of f_ε in x.
    estimator: str = "zero_order"
    x_jacobian: str = "finite_difference"
    tasks: tuple = ("lift", "slide")
    methods: tuple = ("ddp", "rddp_fixed", "rddp_adaptive")


QUICK = Config(tasks=("lift",), methods=("ddp", "rddp_adaptive"))
NOISE_SCALE = (1.0, 1.0, 1.0, 0.1, 0.1, 0.1)


def make_problem(task: str, cfg: Config):
    import jax
    import jax.numpy as jnp

    import ddc.dynamics
    import ddc.envs
    from ddc import ddp

    env = ddc.envs.make("cube", mode="differentiable", target=TARGETS[task])
    f = ddc.dynamics.from_env(env)
    target = jnp.asarray(TARGETS[task])

    def stage(x, u, t, p):
        return cfg.w_u * u @ u

    def terminal(x, p):
        dp = x[:3] - target
        v = x[7:10]
        return cfg.w_p * dp @ dp + cfg.w_v * v @ v + cfg.w_q * (1.0 - x[3] ** 2)

    x0 = env.pack(env.reset(jax.random.PRNGKey(0)).data)
    lo, hi = jnp.asarray(env.action_low), jnp.asarray(env.action_high)
    return env, ddp.Problem(f, stage, terminal, cfg.N), ddp.ProblemData(x0=x0, u_lower=lo, u_upper=hi)


def methods(cfg: Config) -> dict:
    from ddc import ddp

    all_ = {
        "ddp": ddp.DDPConfig(method="ilqr", max_iter=cfg.ddp_max_iter),
        "rddp_fixed": C.rddp_config(M=cfg.M, eps_init=cfg.eps_fixed, alpha_min=cfg.alpha_min, max_iter=cfg.max_iter,
                                    fixed=True, noise_scale=NOISE_SCALE, estimator=cfg.estimator,
                                    x_jacobian=cfg.x_jacobian),
        "rddp_adaptive": C.rddp_config(M=cfg.M, eps_init=cfg.eps_init, eps_min=cfg.eps_min, alpha_init=cfg.alpha_init,
                                       alpha_min=cfg.alpha_min, max_iter=cfg.max_iter,
                                       max_level_iter=cfg.max_level_iter, noise_scale=NOISE_SCALE,
                                       estimator=cfg.estimator, x_jacobian=cfg.x_jacobian),
    }
    return {k: all_[k] for k in cfg.methods}


def evaluator(task: str, cfg: Config):
    target = np.asarray(TARGETS[task])

    def ev(X, U):
        d = float(np.linalg.norm(X[-1, :3] - target))
        return {"success": d < cfg.tol, "metric": "cube centre distance to p* at t_N [m]", "value": d,
                "target": f"< {cfg.tol}", "p_N": X[-1, :3].tolist(), "max_height": float(np.max(X[:, 2])),
                "max_disp_xy": float(np.max(np.linalg.norm(X[:, :2] - X[0, :2], axis=1)))}

    return ev


def main(argv=None) -> int:
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--tasks", default=None, help="comma list of lift,slide (default: config)")
    ap.add_argument("--methods", default=None, help="comma list of ddp,rddp_fixed,rddp_adaptive (default: config)")
    ap.add_argument("--M", type=int, default=None, help="samples per step (default: config)")
    ap.add_argument("--eps-init", type=float, default=None, help="initial noise [N] (default: config)")
    args = ap.parse_args(argv)
    jax = C.setup_jax(args.platform)
    cfg = QUICK if args.quick else Config()
    if args.methods:
        cfg = replace(cfg, methods=tuple(args.methods.split(",")))
    if args.M is not None:
        cfg = replace(cfg, M=args.M)
    if args.eps_init is not None:
        cfg = replace(cfg, eps_init=args.eps_init)
    tasks = tuple(args.tasks.split(",")) if args.tasks else cfg.tasks
    t0 = time.time()
    all_runs, rows, figs, claims = {}, [], [], {}
    for task in tasks:
        if task not in TARGETS:
            raise SystemExit(f"--tasks: unknown task {task!r}; expected some of {tuple(TARGETS)}")
        env, problem, data = make_problem(task, cfg)
        U0 = jax.numpy.zeros((cfg.N, env.action_size))
        runs, r = C.run_task(f"cube_{task}", env, problem, data, U0, methods(cfg), evaluator(task, cfg),
                             key=jax.random.PRNGKey(args.seed), out=args.out,
                             render=not (args.no_render or args.quick))
        all_runs[task], rows = runs, rows + r
        figs.append(str(C.plot_convergence(runs, f"{args.out}/convergence_{task}.png",
                                           f"cube {task}: N={cfg.N}, dt={env.dt}, M={cfg.M}")))
        claims[task] = {}
        if "ddp" in runs:
            claims[task]["ddp_does_not_move"] = runs["ddp"]["max_disp_xy"] < 1e-3 and runs["ddp"]["max_height"] < 0.051
            claims[task]["ddp_qu0"] = runs["ddp"]["history"]["qu_norm"][0]
        if "rddp_adaptive" in runs:
            claims[task]["rddp_reaches_target"] = runs["rddp_adaptive"]["success"]
        print(f"[cube_{task}] claims: {claims[task]}", flush=True)
        # written after every task, so a crash later keeps the finished ones
        C.write_results(args.out, NAME, {"quick": args.quick, "config": asdict(cfg), "runs": all_runs, "table": rows,
                                         "claims": claims, "figures": figs, "wall_s": time.time() - t0, "tasks_done": list(all_runs)},
                        docs=not args.no_docs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
