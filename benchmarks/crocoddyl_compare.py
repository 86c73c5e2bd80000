r"""Crocoddyl side-by-side: ddc's iLQR / BoxDDP against crocoddyl's DDP / BoxDDP on the same
analytic problems (same dynamics, integrator, costs, horizon, dt and initial guess).

Problems (SI units; :math:`N = 400`, :math:`\Delta t = 5` ms, semi-implicit Euler
:math:`v^+ = v + \Delta t\,a(q, v, u)`, :math:`q^+ = q + \Delta t\,v^+`, which is crocoddyl's
``IntegratedActionModelEuler``):

* pendulum swing-up: :math:`I\ddot\theta = u - mgl\sin\theta`, :math:`m = 1`, :math:`l = 1`,
  :math:`I = ml^2 + 10^{-3}` (the MJX ``pendulum``); cost
  :math:`w_p\|p(\theta_N) - p^*\|^2 + \sum_t w_u u_t^2`, :math:`p = l(-\sin\theta, -\cos\theta)`,
  :math:`p^* = (0, l)`, :math:`w_p = 2`, :math:`w_u = 2\cdot10^{-5}` (the RDDP swing-up cost).
* cart-pole swing-up (the MJX ``cartpole_friction`` masses without friction): cart 1 kg, pole
  0.1 kg with its centre 0.5 m from the pivot and :math:`I_c = 0.0083333` kg m²;
  :math:`\theta = 0` upright, start hanging (:math:`\theta = \pi`); cost
  :math:`w_p\|p_{tip}(q_N) - p^*\|^2 + \sum_t w_u u_t^2`, :math:`p_{tip} = (x + \sin\theta, \cos\theta)`,
  :math:`p^* = (0, 1)`, :math:`w_p = 2`, :math:`w_u = 10^{-4}`.

Both start from :math:`U_0 = u_{init}\mathbf 1` (:math:`U_0 = 0` is the exact saddle of both
problems, where every DDP is stuck: that case is reported too). Box variants bound the control
(pendulum ±5 N·m, cart-pole ±10 N) and run BoxDDP on both sides.

Crocoddyl models:

* ``croc_py``: Python ``crocoddyl.ActionModelAbstract`` nodes with the same discrete dynamics
  and exact cost derivatives (pendulum: analytical dynamics Jacobians; cart-pole: central
  differences of the analytical dynamics, i.e. numdiff); crocoddyl pays one Python call per
  node and pass, so its time per iteration is mostly that overhead.
* ``croc_pin``: crocoddyl's C++ ``DifferentialActionModelFreeFwdDynamics`` of a Pinocchio model
  in ``IntegratedActionModelEuler`` (running-cost weights divided by :math:`\Delta t`, since
  crocoddyl integrates the running cost) with the same Python terminal node. Run only if a
  fixed control sequence gives the same rollout and cost as ddc (``checks``); with the PyPI
  wheels here it does not (see ``PIN_NOTE``), and the rows are dropped with the reason.

ddc: ``ddc.ddp.solve`` on the pure-JAX dynamics (``jax.jacfwd`` derivatives), jitted;
timings exclude compilation (one warm-up call first) and are per iteration (wall / n_iter,
median of ``--repeats``). These are benchmark figures, not test assertions; the machine is stated.

Run: ``python -m benchmarks.crocoddyl_compare [--quick] [--out DIR]`` (JSON + ``table.md``).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ddc._paths import ROOT

NAME = "crocoddyl_compare"
G = 9.81
_KEEP: list = []  # crocoddyl/Pinocchio objects that must outlive the problems built from them
PIN_NOTE = ("with crocoddyl 3.2.1 + pin/libpinocchio 4.1.0 from PyPI, DifferentialActionModelFreeFwdDynamics.calc "
            "returns uninitialised accelerations (~1e-309; also for example_robot_data's double pendulum) while "
            "pinocchio.aba alone is right: a binary mismatch of the wheels, so the Pinocchio-based rows are dropped")


# ----------------------------------------------------------------------------- problem specs

PEND = dict(name="pendulum_swingup", nx=2, nu=1, N=400, dt=5e-3, m=1.0, l=1.0, Ic=1e-3, w_p=2.0, w_u=2e-5,
            u_init=1.0, box=5.0)
CART = dict(name="cartpole_swingup", nx=4, nu=1, N=400, dt=5e-3, mc=1.0, mp=0.1, lc=0.5, Ic=0.0083333, L=1.0,
            w_p=2.0, w_u=1e-4, u_init=1.0, box=10.0)


def pend_accel_np(q, v, u, s=PEND):
    return (u - s["m"] * G * s["l"] * np.sin(q)) / (s["m"] * s["l"] ** 2 + s["Ic"])


def cart_accel(q, v, u, s=CART, xp=np):
    r"""Cart-pole :math:`M(q)\ddot q = b`: :math:`M = [[m_c+m_p, m_p l_c\cos\theta], [m_p l_c\cos\theta, I_c + m_p l_c^2]]`,
    :math:`b = [F + m_p l_c\sin\theta\,\dot\theta^2,\ m_p g l_c\sin\theta]`."""
    th, thd = q[1], v[1]
    mc, mp, lc, Ic = s["mc"], s["mp"], s["lc"], s["Ic"]
    a11, a12, a22 = mc + mp, mp * lc * xp.cos(th), Ic + mp * lc ** 2
    b1 = u + mp * lc * xp.sin(th) * thd ** 2
    b2 = mp * G * lc * xp.sin(th)
    det = a11 * a22 - a12 ** 2
    return xp.stack([(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det])


# ----------------------------------------------------------------------------- ddc side


def ddc_problem(spec):
    """``(problem, x0)`` for ddc.ddp on the pure-JAX dynamics."""
    import jax.numpy as jnp

    from ddc import ddp

    dt, N = spec["dt"], spec["N"]
    if spec["name"].startswith("pendulum"):
        I = spec["m"] * spec["l"] ** 2 + spec["Ic"]
        mgl = spec["m"] * G * spec["l"]
        l = spec["l"]

        def f(x, u, p):
            w = x[1] + dt * (u[0] - mgl * jnp.sin(x[0])) / I
            return jnp.stack([x[0] + dt * w, w])

        def terminal(x, p):
            d = l * jnp.stack([-jnp.sin(x[0]), -jnp.cos(x[0])]) - jnp.array([0.0, l])
            return spec["w_p"] * d @ d

        x0 = jnp.zeros(2)
    else:
        def f(x, u, p):
            a = cart_accel(x[:2], x[2:], u[0], spec, jnp)
            v = x[2:] + dt * a
            return jnp.concatenate([x[:2] + dt * v, v])

        def terminal(x, p):
            d = jnp.stack([x[0] + spec["L"] * jnp.sin(x[1]), spec["L"] * jnp.cos(x[1])]) - jnp.array([0.0, spec["L"]])
            return spec["w_p"] * d @ d

        x0 = jnp.array([0.0, jnp.pi, 0.0, 0.0])

    def stage(x, u, t, p):
        return spec["w_u"] * u @ u

    f.__name__ = f"{spec['name']}_dynamics"
    return ddp.Problem(f, stage, terminal, N), x0


def run_ddc(spec, box: bool, U0, repeats: int, max_iter: int, tol: float):
    import jax

    from ddc import ddp
    from ddc._types import Status

    prob, x0 = ddc_problem(spec)
    data = ddp.ProblemData(x0=x0)
    if box:
        data = data._replace(u_lower=-spec["box"], u_upper=spec["box"])
    cfg = ddp.DDPConfig(method="ilqr", max_iter=max_iter, tol_qu=tol, tol_rel=1e-12)
    t = time.perf_counter()
    r = ddp.solve(prob, data, U0, cfg)
    jax.block_until_ready(r.cost)
    compile_s = time.perf_counter() - t
    walls = []
    for _ in range(repeats):
        t = time.perf_counter()
        r = ddp.solve(prob, data, U0, cfg)
        jax.block_until_ready(r.cost)
        walls.append(time.perf_counter() - t)
    n = int(r.n_iter)
    wall = float(np.median(walls))
    return {"solver": "ddc BoxDDP" if box else "ddc iLQR", "final_cost": float(r.cost), "iterations": n,
            "wall_s": wall, "ms_per_iter": 1e3 * wall / n if n else None, "first_call_s_incl_compile": compile_s,
            "status": Status.name(r.status), "qu_norm": float(r.qu_norm), "x_N": np.asarray(r.X[-1]).tolist(),
            "U": np.asarray(r.U)}


# ----------------------------------------------------------------------------- crocoddyl side


def _pin_models(spec):
    """Pinocchio model + tip frame id of the pendulum / cart-pole (same inertias as ddc)."""
    import pinocchio as pin

    model = pin.Model()
    model.gravity.linear = np.array([0.0, 0.0, -G])
    if spec["name"].startswith("pendulum"):
        j = model.addJoint(0, pin.JointModelRY(), pin.SE3.Identity(), "hinge")
        inertia = pin.Inertia(spec["m"], np.array([0.0, 0.0, -spec["l"]]), np.eye(3) * spec["Ic"])
        model.appendBodyToJoint(j, inertia, pin.SE3.Identity())
        tip = pin.SE3(np.eye(3), np.array([0.0, 0.0, -spec["l"]]))
        target = np.array([0.0, 0.0, spec["l"]])
    else:
        jc = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), "slider")
        model.appendBodyToJoint(jc, pin.Inertia(spec["mc"], np.zeros(3), np.eye(3) * 0.01), pin.SE3.Identity())
        j = model.addJoint(jc, pin.JointModelRY(), pin.SE3.Identity(), "hinge")
        inertia = pin.Inertia(spec["mp"], np.array([0.0, 0.0, spec["lc"]]),
                              np.diag([spec["Ic"], spec["Ic"], 1e-5]))
        model.appendBodyToJoint(j, inertia, pin.SE3.Identity())
        tip = pin.SE3(np.eye(3), np.array([0.0, 0.0, spec["L"]]))
        target = np.array([0.0, 0.0, spec["L"]])
    fid = model.addFrame(pin.Frame("tip", j, model.getFrameId("universe"), tip, pin.FrameType.OP_FRAME))
    return model, fid, target


def croc_pin_problem(spec, box: bool):
    import crocoddyl

    model, fid, target = _pin_models(spec)
    state = crocoddyl.StateMultibody(model)
    dt, nu = spec["dt"], spec["nu"]
    if spec["name"].startswith("pendulum"):
        actuation = crocoddyl.ActuationModelFull(state)
    else:
        actuation = _CartActuation(state)
    run_costs = crocoddyl.CostModelSum(state, nu)
    # crocoddyl: cost = weight * 0.5 * |r|^2, and the running cost is multiplied by dt
    run_costs.addCost("u", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, nu)),
                      2.0 * spec["w_u"] / dt)
    run = crocoddyl.IntegratedActionModelEuler(
        crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, run_costs), dt)
    # Terminal tip cost as a Python action model with exact derivatives: crocoddyl 3.2.1's
    # terminal DifferentialActionModelFreeFwdDynamics.calc(data, x) leaves the frame placements
    # (oMf) unset, so ResidualModelFrameTranslation reads uninitialised memory there.
    term = tip_terminal(spec)
    if box:
        run.u_lb = -spec["box"] * np.ones(nu)
        run.u_ub = spec["box"] * np.ones(nu)
    x0 = np.zeros(2) if spec["name"].startswith("pendulum") else np.array([0.0, np.pi, 0.0, 0.0])
    # The bindings hold plain references to the Pinocchio model and the Python-side models:
    # keep them alive for the life of the process, or the C++ side reads freed memory.
    _KEEP.append((model, state, actuation, run_costs, run, term))
    return crocoddyl.ShootingProblem(x0, [run] * spec["N"], term), x0


def tip_terminal(spec):
    r"""Terminal node :math:`w_p\|p_{tip}(q) - p^*\|^2` (Python ``ActionModelAbstract``, exact
    gradient and Hessian) for the pendulum and the cart-pole."""
    import crocoddyl

    w_p, nx = spec["w_p"], spec["nx"]
    pend = spec["name"].startswith("pendulum")

    class Tip(crocoddyl.ActionModelAbstract):
        def __init__(self):
            crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(nx), spec["nu"], 1)

        def _terms(self, x):
            if pend:
                l = spec["l"]  # |l(-sin, -cos) - (0, l)|^2 = 2 l^2 (1 + cos θ)
                th = x[0]
                J = w_p * 2.0 * l ** 2 * (1.0 + np.cos(th))
                g = np.zeros(nx)
                H = np.zeros((nx, nx))
                g[0] = -w_p * 2.0 * l ** 2 * np.sin(th)
                H[0, 0] = -w_p * 2.0 * l ** 2 * np.cos(th)
                return J, g, H
            L, xc, th = spec["L"], x[0], x[1]
            a, b = xc + L * np.sin(th), L * np.cos(th) - L
            J = w_p * (a * a + b * b)
            g = np.zeros(nx)
            H = np.zeros((nx, nx))
            g[0] = 2 * w_p * a
            g[1] = 2 * w_p * (a * L * np.cos(th) - b * L * np.sin(th))
            H[0, 0] = 2 * w_p
            H[0, 1] = H[1, 0] = 2 * w_p * L * np.cos(th)
            H[1, 1] = 2 * w_p * (L * L - a * L * np.sin(th) - b * L * np.cos(th))
            return J, g, H

        def calc(self, data, x, u=None):
            data.cost = self._terms(x)[0]
            data.xnext[:] = x

        def calcDiff(self, data, x, u=None):
            _, g, H = self._terms(x)
            _set(data.Lx, g)
            _set(data.Lxx, H)

    return Tip()


def _set(view, value) -> None:
    """Write ``value`` into a crocoddyl/eigenpy array view in place (eigenpy exposes ``[n, 1]``
    and ``[1, 1]`` Eigen matrices as 1-D or 2-D arrays, so reshape to whatever it gave)."""
    view[...] = np.asarray(value, float).reshape(np.shape(view))


def _CartActuation(state):
    import crocoddyl

    class CartActuation(crocoddyl.ActuationModelAbstract):
        """Force on the cart only: ``τ = [u, 0]``."""

        def __init__(self, state):
            crocoddyl.ActuationModelAbstract.__init__(self, state, 1)

        def calc(self, data, x, u):
            data.tau[:] = np.array([u[0], 0.0])

        def calcDiff(self, data, x, u):
            _set(data.dtau_du, [[1.0], [0.0]])

        def commands(self, data, x, tau):
            data.u[:] = tau[:1]

        def torqueTransform(self, data, x, tau):
            _set(data.Mtau, [[1.0, 0.0]])

    return CartActuation(state)


def croc_py_problem(spec, box: bool):
    """The problem as Python ``crocoddyl.ActionModelAbstract`` nodes: the same discrete dynamics
    (semi-implicit Euler) and costs as ddc. Pendulum: analytical derivatives; cart-pole:
    analytical cost derivatives and central-difference dynamics Jacobians (numdiff, h = 1e-6)."""
    import crocoddyl

    dt, nx, nu, w_u = spec["dt"], spec["nx"], spec["nu"], spec["w_u"]
    pend = spec["name"].startswith("pendulum")
    if pend:
        I = spec["m"] * spec["l"] ** 2 + spec["Ic"]
        mgl = spec["m"] * G * spec["l"]

    def step(x, u):
        if pend:
            w = x[1] + dt * (u[0] - mgl * np.sin(x[0])) / I
            return np.array([x[0] + dt * w, w])
        v = x[2:] + dt * cart_accel(x[:2], x[2:], u[0], spec)
        return np.concatenate([x[:2] + dt * v, v])

    class Running(crocoddyl.ActionModelAbstract):
        def __init__(self):
            crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(nx), nu, 1)

        def calc(self, data, x, u=None):
            if u is None:
                u = np.zeros(nu)
            data.xnext[:] = step(x, u)
            data.cost = w_u * float(u @ u)

        def calcDiff(self, data, x, u=None):
            if u is None:
                u = np.zeros(nu)
            if pend:
                dw_dth = -dt * mgl * np.cos(x[0]) / I
                _set(data.Fx, [[1.0 + dt * dw_dth, dt], [dw_dth, 1.0]])
                _set(data.Fu, [[dt * dt / I], [dt / I]])
            else:
                h = 1e-6
                Fx = np.stack([(step(x + h * e, u) - step(x - h * e, u)) / (2 * h) for e in np.eye(nx)], 1)
                Fu = np.stack([(step(x, u + h * e) - step(x, u - h * e)) / (2 * h) for e in np.eye(nu)], 1)
                _set(data.Fx, Fx)
                _set(data.Fu, Fu)
            _set(data.Lu, 2.0 * w_u * u)
            _set(data.Luu, 2.0 * w_u * np.eye(nu))

    run, term = Running(), tip_terminal(spec)
    if box:
        run.u_lb = -spec["box"] * np.ones(nu)
        run.u_ub = spec["box"] * np.ones(nu)
    _KEEP.append((run, term))
    x0 = np.zeros(2) if pend else np.array([0.0, np.pi, 0.0, 0.0])
    return crocoddyl.ShootingProblem(x0, [run] * spec["N"], term), x0


def run_croc(kind: str, spec, box: bool, U0, repeats: int, max_iter: int, th_stop: float):
    import crocoddyl

    make = croc_pin_problem if kind == "croc_pin" else croc_py_problem
    walls, solver = [], None
    for _ in range(max(1, repeats)):
        problem, x0 = make(spec, box)
        solver = crocoddyl.SolverBoxDDP(problem) if box else crocoddyl.SolverDDP(problem)
        solver.th_stop = th_stop
        us = [np.asarray(u, float) for u in np.asarray(U0)]
        xs = problem.rollout(us)
        t = time.perf_counter()
        solver.solve(xs, us, max_iter, False)
        walls.append(time.perf_counter() - t)
    n = int(solver.iter)
    wall = float(np.median(walls))
    label = {"croc_pin": "crocoddyl {} (Pinocchio, C++)", "croc_py": "crocoddyl {} (Python action model)"}[kind]
    return {"solver": label.format("BoxDDP" if box else "DDP"), "final_cost": float(solver.cost), "iterations": n,
            "wall_s": wall, "ms_per_iter": 1e3 * wall / n if n else None, "status": "stop<th_stop" if solver.stop < th_stop
            else "max_iter/other", "stop": float(solver.stop), "x_N": np.asarray(solver.xs[-1]).tolist(),
            "U": np.stack([np.asarray(u) for u in solver.us])}


def cost_check(spec, kind: str, U) -> float:
    """|J_croc(U) - J_ddc(U)| / J_ddc(U) for the same controls (the problems really are the same)."""
    import jax.numpy as jnp

    from ddc.rollout import rollout

    prob, x0 = ddc_problem(spec)
    X = rollout(prob.dynamics, x0, jnp.asarray(U))
    J = float(sum(prob.cost(X[t], jnp.asarray(U[t]), t, None) for t in range(0, len(U))) + prob.terminal(X[-1], None))
    make = croc_pin_problem if kind == "croc_pin" else croc_py_problem
    problem, _ = make(spec, False)
    us = [np.asarray(u, float) for u in U]
    xs = problem.rollout(us)
    Jc = float(problem.calc(xs, us))
    dx = float(np.max(np.abs(np.stack([np.asarray(x) for x in xs]) - np.asarray(X))))
    return {"rel_cost_diff": abs(Jc - J) / max(abs(J), 1e-300), "max_state_diff": dx, "J_ddc": J, "J_croc": Jc}


# ----------------------------------------------------------------------------- main


def meta():
    from experiments.rddp_common import metadata

    return metadata()


def _g(v) -> str:
    return "–" if v is None or not np.isfinite(v) else f"{v:.3g}"


def markdown(results, m) -> str:
    mach = m["machine"]
    L = [f"Machine: {mach['cpu_model']} ({mach['cpu_count']} cores, load {mach['load_avg_1min']}), "
         f"jax {m['versions']['jax']} on {mach['jax_backend']} ({', '.join(mach['jax_devices'])}), crocoddyl "
         f"{m['versions'].get('crocoddyl', '?')}. Time per iteration = wall / iterations, median of repeats, "
         "compilation excluded (ddc). Same dynamics/integrator/costs/horizon/dt/initial guess on both sides "
         "(checked: `cost check` = relative difference of the total cost of one control sequence).", "",
         "| problem | box | start | solver | final cost | iterations | ms / iter | wall [s] | status |",
         "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for case in results["cases"]:
        for r in case["solvers"]:
            L.append(f"| {case['problem']} | {case['box']} | {case['start']} | {r['solver']} | {r['final_cost']:.6g} | "
                     f"{r['iterations']} | {_g(r['ms_per_iter'])} | {_g(r['wall_s'])} | {r['status']} |")
    for k, why in results.get("excluded", {}).items():
        L.append(f"\nExcluded {k}: {why}")
    L += ["", "Cost checks: " + "; ".join(f"{k}: rel. cost diff {v['rel_cost_diff']:.1e}, max state diff "
                                          f"{v['max_state_diff']:.1e}" for k, v in results["checks"].items())]
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=f"benchmarks.{NAME}", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / NAME))
    ap.add_argument("--quick", action="store_true", help="fewer repeats, no box / zero-start cases")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--max-iter", type=int, default=300)
    ap.add_argument("--platform", default=None)
    args = ap.parse_args(argv)
    from experiments.rddp_common import regenerate_docs, setup_jax

    jax = setup_jax(args.platform)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        import crocoddyl  # noqa: F401
        have_croc = True
    except Exception as e:  # noqa: BLE001
        have_croc, croc_err = False, f"{type(e).__name__}: {e}"
    repeats = args.repeats or (1 if args.quick else 3)
    tol = 1e-6
    results = {"benchmark": NAME, "quick": args.quick, "specs": {"pendulum": PEND, "cartpole": CART},
               "tol_qu_ddc": tol, "th_stop_croc": tol ** 2, "max_iter": args.max_iter, "cases": [], "checks": {}}
    if not have_croc:
        results["error"] = f"crocoddyl not importable ({croc_err}); pip install crocoddyl"
    cases = [(PEND, False, "u_init"), (CART, False, "u_init")]
    if not args.quick:
        cases += [(PEND, True, "u_init"), (CART, True, "u_init"), (PEND, False, "zero")]
    for spec, box, start in cases:
        U0 = np.full((spec["N"], spec["nu"]), spec["u_init"] if start == "u_init" else 0.0)
        case = {"problem": spec["name"], "box": f"±{spec['box']:g}" if box else "none",
                "start": f"U0 = {spec['u_init']:g}" if start == "u_init" else "U0 = 0", "solvers": []}
        r = run_ddc(spec, box, jax.numpy.asarray(U0), repeats, args.max_iter, tol)
        case["solvers"].append(r)
        print(f"{spec['name']} box={box} {start}: {r['solver']}: J={r['final_cost']:.6g} it={r['iterations']} "
              f"{_g(r['ms_per_iter'])} ms/it", flush=True)
        if have_croc:
            for kind in ("croc_py", "croc_pin"):
                key = f"{spec['name']}/{kind}"
                if key not in results["checks"]:
                    try:
                        results["checks"][key] = cost_check(spec, kind, np.full((spec["N"], spec["nu"]), spec["u_init"]))
                    except Exception as e:  # noqa: BLE001
                        results["checks"][key] = {"error": f"{type(e).__name__}: {e}", "rel_cost_diff": float("nan"),
                                                  "max_state_diff": float("nan")}
                chk = results["checks"][key]
                if not (chk.get("rel_cost_diff", np.nan) < 1e-6 and chk.get("max_state_diff", np.nan) < 1e-6):
                    # not the same problem: a timing of it would be meaningless
                    results.setdefault("excluded", {})[key] = (
                        "the crocoddyl rollout/cost of a fixed control sequence differs from ddc's "
                        f"(rel. cost diff {chk.get('rel_cost_diff')}, max state diff {chk.get('max_state_diff')}); "
                        + (PIN_NOTE if kind == "croc_pin" else ""))
                    continue
                try:
                    rc = run_croc(kind, spec, box, U0, repeats, args.max_iter, tol ** 2)
                except Exception as e:  # noqa: BLE001 - report, keep the other rows
                    rc = {"solver": kind, "error": f"{type(e).__name__}: {e}", "final_cost": float("nan"),
                          "iterations": 0, "wall_s": float("nan"), "ms_per_iter": float("nan"), "status": "error"}
                case["solvers"].append(rc)
                print(f"   {rc['solver']}: J={rc['final_cost']:.6g} it={rc['iterations']} {_g(rc['ms_per_iter'])} ms/it",
                      flush=True)
        results["cases"].append(case)
    for case in results["cases"]:
        for r in case["solvers"]:
            r.pop("U", None)
    m = meta()
    md = markdown(results, m) if have_croc else f"crocoddyl unavailable: {results.get('error')}"
    results.update(m)
    from ddc._json import jsonable

    (out / "results.json").write_text(json.dumps(jsonable(results), indent=1))
    (out / "table.md").write_text(md + "\n")
    print(md)
    if Path(args.out).resolve() == (ROOT / "benchmarks" / "results" / NAME).resolve():
        regenerate_docs()
    return 0


if __name__ == "__main__":
    sys.exit(main())
