r"""Quadrotor take-off from the ground to 1 m up, within 10 RDDP iterations.

``ddc.envs.make("quadrotor", mode="differentiable")``: a 27 g Crazyflie-sized quadrotor landed
on the floor (four foot contacts), rotor thrusts ``u ∈ [0, 0.159]⁴`` N (hover 0.0662 N each),
:math:`\Delta t = 20` ms (5 Euler steps of 4 ms), :math:`N = 75` (1.5 s), BoxDDP bounds on ``u``.

Cost :math:`w_p\|p_N - p^*\|^2 + w_v\|v_N\|^2 + w_R(1 - R_{zz,N}) + \sum_t w_u\|u_t\|^2`,
:math:`p^* = p_0 + (0, 0, 1)` m. From :math:`U = 0` the total thrust is below the weight for any
small change of ``u``: the feet stay on the ground, and with a rigid contact the terminal cost
would not see ``u`` (:math:`Q_u = 2w_u u = 0`). MuJoCo's contact is soft, though: the thrust
changes the penetration depth, so iLQR does get a (small, local) gradient and does lift off;
the comparison is how far each method gets in the same 10 iterations. RDDP's noise lifts the
vehicle off the ground in some samples, which gives the smoothed problem a global slope.

Success (the issue's claim): the open-loop rollout of the returned thrusts on the unsmoothed
MJX dynamics ends within 10 cm of :math:`p^*` after at most ``max_iter = 10`` iterations.

Run: ``python -m experiments.rddp_quadrotor [--quick]``.
"""
from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from experiments import rddp_common as C

NAME = "rddp_quadrotor"


@dataclass(frozen=True)
class Config:
    N: int = 75
    rise: float = 1.0
    w_p: float = 10.0
    w_v: float = 1.0
    w_R: float = 1.0
    w_u: float = 1e-2
    tol: float = 0.1
    M: int = 4
    eps_init: float = 0.1  # N per rotor (hover 0.066)
    eps_min: float = 1e-3
    alpha_init: float = 1e-1
    alpha_min: float = 1e-5
    rho: float = 4.0
    gamma: float = 4.0
    eps_fixed: float = 0.02
    max_iter: int = 10  # the budget: take off within 10 optimization steps
    max_level_iter: int = 2
    ddp_max_iter: int = 10
    methods: tuple = ("ddp", "rddp_fixed", "rddp_adaptive")


QUICK = Config(methods=("ddp", "rddp_adaptive"))


def make_problem(cfg: Config):
    import jax
    import jax.numpy as jnp

    import ddc.dynamics
    import ddc.envs
    from ddc import ddp
    from ddc.kinematics import quat_to_mat

    env = ddc.envs.make("quadrotor", mode="differentiable")
    f = ddc.dynamics.from_env(env)
    x0 = env.pack(env.reset(jax.random.PRNGKey(0)).data)
    target = x0[:3] + jnp.array([0.0, 0.0, cfg.rise])

    def stage(x, u, t, p):
        return cfg.w_u * u @ u

    def terminal(x, p):
        dp = x[:3] - target
        v = x[7:10]
        R = quat_to_mat(x[3:7])
        return cfg.w_p * dp @ dp + cfg.w_v * v @ v + cfg.w_R * (1.0 - R[2, 2])

    lo, hi = jnp.asarray(env.action_low), jnp.asarray(env.action_high)
    return env, ddp.Problem(f, stage, terminal, cfg.N), ddp.ProblemData(x0=x0, u_lower=lo, u_upper=hi), np.asarray(target)


def methods(cfg: Config) -> dict:
    from ddc import ddp

    all_ = {
        "ddp": ddp.DDPConfig(method="ilqr", max_iter=cfg.ddp_max_iter),
        "rddp_fixed": C.rddp_config(M=cfg.M, eps_init=cfg.eps_fixed, alpha_min=cfg.alpha_min, max_iter=cfg.max_iter,
                                    fixed=True),
        "rddp_adaptive": C.rddp_config(M=cfg.M, eps_init=cfg.eps_init, eps_min=cfg.eps_min, alpha_init=cfg.alpha_init,
                                       alpha_min=cfg.alpha_min, rho=cfg.rho, gamma=cfg.gamma, max_iter=cfg.max_iter,
                                       max_level_iter=cfg.max_level_iter),
    }
    return {k: all_[k] for k in cfg.methods}


def evaluator(cfg: Config, target):
    def ev(X, U):
        d = float(np.linalg.norm(X[-1, :3] - target))
        return {"success": d < cfg.tol, "metric": "distance to p* (1 m up) at t_N [m]", "value": d,
                "target": f"< {cfg.tol}", "z_N": float(X[-1, 2]), "z_max": float(np.max(X[:, 2]))}

    return ev


def main(argv=None) -> int:
    ap = C.parser(NAME, __doc__)
    ap.add_argument("--methods", default=None, help="comma list of ddp,rddp_fixed,rddp_adaptive (default: config)")
    args = ap.parse_args(argv)
    jax = C.setup_jax(args.platform)
    cfg = QUICK if args.quick else Config()
    if args.methods:
        cfg = replace(cfg, methods=tuple(args.methods.split(",")))
    t0 = time.time()
    env, problem, data, target = make_problem(cfg)
    U0 = jax.numpy.zeros((cfg.N, env.action_size))
    runs, rows = C.run_task("quadrotor_takeoff", env, problem, data, U0, methods(cfg), evaluator(cfg, target),
                            key=jax.random.PRNGKey(args.seed), out=args.out, render=not (args.no_render or args.quick))
    figs = [str(C.plot_convergence(runs, f"{args.out}/convergence.png",
                                   f"quadrotor take-off: N={cfg.N}, dt={env.dt}, M={cfg.M}, max_iter={cfg.max_iter}"))]
    claims = {"ddp_stays_on_ground": runs["ddp"]["z_max"] < float(data.x0[2]) + 0.01,
              "ddp_reaches_target_within_10_iter": runs["ddp"]["success"],
              "rddp_takes_off_within_10_iter": runs["rddp_adaptive"]["success"] and runs["rddp_adaptive"]["n_iter"] <= 10}
    C.write_results(args.out, NAME, {"quick": args.quick, "config": asdict(cfg), "runs": runs, "table": rows,
                                     "claims": claims, "figures": figs, "wall_s": time.time() - t0},
                    docs=not args.no_docs)
    print(f"claims: {claims}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
