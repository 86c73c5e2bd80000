"""Run every RDDP experiment in ``--quick`` mode and check its qualitative claims.

Slow: on the 2-core box one RDDP solver configuration on MJX costs minutes of tracing and XLA
compilation (the persistent compilation cache removes the XLA part on reruns), so each
experiment runs once per module (fixtures) and the claims are separate tests. The numbers
asserted are the experiments' own success criteria, measured on the *unsmoothed* dynamics.
Where a claim of the issue did not hold when measured, the test says so with a strict
``xfail`` (it turns into a failure the day the claim starts to hold, so the docs get updated).
"""
import json
import math

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(7200)]


def _run(module, out, *extra):
    rc = module.main(["--quick", "--no-docs", "--no-render", "--out", str(out), *extra])
    assert rc == 0
    data = json.loads((out / "results.json").read_text())
    assert data["quick"] is True and "versions" in data and "machine" in data
    for fig in data.get("figures", []):
        assert (out / fig.split("/")[-1]).exists(), fig
    return data


@pytest.fixture(scope="module")
def swingup(tmp_path_factory):
    from experiments import rddp_swingup as m

    return _run(m, tmp_path_factory.mktemp("swingup"))


@pytest.fixture(scope="module")
def friction(tmp_path_factory):
    from experiments import rddp_friction as m

    return _run(m, tmp_path_factory.mktemp("friction"))


def test_swingup_ddp_stuck_at_zero(swingup):
    ddp = swingup["runs"]["ddp"]
    # exact saddle: no step at all, the pendulum never leaves (x, u) = 0
    assert ddp["n_iter"] == 0 and ddp["u_max_abs"] == 0.0 and ddp["max_abs_q_qdot"] == 0.0
    assert ddp["value"] == pytest.approx(2.0)  # tip 2 m from upright


def test_swingup_rddp_m4_reaches_upright(swingup):
    rddp, ddp = swingup["runs"]["rddp_adaptive"], swingup["runs"]["ddp"]
    assert rddp["M"] == 4 and rddp["success"] and rddp["value"] < 0.05, rddp["value"]
    assert rddp["true_cost"] < ddp["true_cost"] / 20
    assert rddp["samples_formula"] == rddp["n_iter"] * (4 + 11) * 400


@pytest.mark.parametrize("task", ["pendulum_friction", "double_pendulum", "cartpole_friction"])
def test_friction_plateau(friction, task):
    runs, sl = friction["runs"][task], friction["slices"][task]
    # the stiction plateau: inside |u| < 0.8 τ_f the constant-control cost changes by < 5 % of its range
    assert sl["constant_plateau_span"] < 0.05 * sl["constant_span"], (task, sl["constant_plateau_span"])
    # the smoothed cost is not flat there: its slope over the plateau is a sizeable part of the outer one
    u = sl["u"]
    f = sl["friction"]
    i0, i1 = min(range(len(u)), key=lambda i: abs(u[i] + 0.5 * f)), min(range(len(u)), key=lambda i: abs(u[i] - 0.5 * f))
    sm = sl[f"constant_smoothed_{f:g}"]
    raw = sl["constant"]
    assert abs(sm[i1] - sm[i0]) > 3 * abs(raw[i1] - raw[i0]), task


@pytest.mark.parametrize("task", [
    "pendulum_friction", "double_pendulum",
    pytest.param("cartpole_friction", marks=pytest.mark.xfail(
        strict=True, reason="measured: iLQR converges (87 it, tip 1.3 mm from target): the 0.2 N slider "
                            "stiction leaves it a usable (soft-constraint) gradient")),
])
def test_friction_ddp_fails(friction, task):
    r = friction["runs"][task]["ddp"]
    assert not r["success"], (task, r["value"])


@pytest.mark.parametrize("task", [
    "pendulum_friction",
    pytest.param("double_pendulum", marks=pytest.mark.xfail(
        strict=True, reason="measured: RDDP ends 8 cm from the target (tolerance 5 cm) after 100 iterations")),
    "cartpole_friction",
])
def test_friction_rddp_succeeds(friction, task):
    r = friction["runs"][task]["rddp_adaptive"]
    assert r["success"], (task, r["value"])


def test_friction_double_pendulum_rddp_improves(friction):
    runs = friction["runs"]["double_pendulum"]
    assert runs["rddp_adaptive"]["value"] < runs["ddp"]["value"] / 10


@pytest.fixture(scope="module")
def cube(tmp_path_factory):
    from experiments import rddp_cube as m

    return _run(m, tmp_path_factory.mktemp("cube"))


def test_cube_ilqr_cannot_move(cube):
    runs = cube["runs"]["lift"]
    # measured: the MJX Jacobian at rest in contact is NaN (not zero): iLQR stops at iteration 0
    assert cube["claims"]["lift"]["ddp_does_not_move"], runs["ddp"]
    assert runs["ddp"]["n_iter"] == 0


@pytest.mark.xfail(strict=True, reason="measured (quick, CPU): derivative-free RDDP (zero-order in u, finite "
                   "differences in x) runs 80 iterations with ||Q_u|| 1e0..4e7 and ends 1.89 m from p* "
                   "(M=16, eps0=5 N: 1.69 m)")
def test_cube_lift_rddp_reaches_target(cube):
    r = cube["runs"]["lift"]["rddp_adaptive"]
    assert r["success"], r["value"]


@pytest.fixture(scope="module")
def quadrotor(tmp_path_factory):
    from experiments import rddp_quadrotor as m

    return _run(m, tmp_path_factory.mktemp("quadrotor"))


def test_quadrotor_ilqr_lifts_off_but_misses_in_10_iterations(quadrotor):
    base = quadrotor["runs"]["ddp"]
    # iLQR gets a (soft-contact) gradient and lifts off, but does not reach 1 m in the same budget
    assert base["n_iter"] <= 10 and not base["success"], base["value"]


@pytest.mark.xfail(strict=True, reason="measured: after 10 iterations RDDP adaptive ends 1.36 m (quick, CPU) / "
                   "2.49 m (full, H200) from p*; its true cost rises while the smoothed one falls")
def test_quadrotor_takeoff_within_10_iterations(quadrotor):
    r = quadrotor["runs"]["rddp_adaptive"]
    assert r["n_iter"] <= 10 and r["success"], (r["n_iter"], r["value"])


@pytest.fixture(scope="module")
def hopper(tmp_path_factory):
    from experiments import rddp_hopper as m

    return _run(m, tmp_path_factory.mktemp("hopper"))


@pytest.mark.xfail(strict=True, reason="measured: RDDP (adaptive, M=4) reaches only z_max = 0.36 m, "
                                       "|z_N - z*| = 0.18 m after 100 iterations (z* = 0.539 m)")
def test_hopper_rddp_jumps(hopper):
    r = hopper["runs"]["rddp_adaptive"]
    assert r["success"], f"RDDP base height error {r['value']} m (z_max {r['z_max']})"


def test_hopper_ilqr_jumps_without_contact_schedule(hopper):
    # measured: from U = 0 iLQR itself finds a jump here (the leg's contact gradient is informative)
    r = hopper["runs"]["ddp"]
    assert r["success"] and r["foot_clearance_max"] > 0.1, (r["value"], r["foot_clearance_max"])


def test_samples_sweep(tmp_path):
    from experiments import rddp_samples as m

    d = _run(m, tmp_path)
    per = d["per_M"]
    assert set(per) == {"2", "4"}
    assert per["4"]["success_rate"] == 1.0
    for v in per.values():
        assert all(math.isfinite(r["true_cost"]) for r in v["runs"])
        assert v["median_env_steps"] > v["median_samples_formula"] > 0


def test_ppo_quick_pipeline(tmp_path):
    pytest.importorskip("brax")
    from experiments import rddp_ppo as m

    d = _run(m, tmp_path, "--tasks", "pendulum_swingup")
    t = d["tasks"]["pendulum_swingup"]
    assert len(t["ppo_curve"]) >= 2 and all(math.isfinite(c["cost"]) for c in t["ppo_curve"])
    assert t["rddp"]["true_cost"] > 0 and t["rddp"]["env_steps"] > 0
    # the accounting is consistent: a step count is reported only where the cost really matched
    for tol in m.TOLS:
        hit = t["ppo_env_steps_to_match"][f"within_{tol:g}"]
        if hit is not None:
            c = [c["cost"] for c in t["ppo_curve"] if c["env_steps"] == hit][0]
            assert c <= (1 + tol) * t["rddp"]["true_cost"]


def test_crocoddyl_compare_quick(tmp_path):
    pytest.importorskip("crocoddyl")
    from benchmarks import crocoddyl_compare as m

    out = tmp_path / "croc"
    assert m.main(["--quick", "--out", str(out)]) == 0
    d = json.loads((out / "results.json").read_text())
    # the Python crocoddyl models are the same problems as ddc's (same rollout and cost)
    for k in ("pendulum_swingup/croc_py", "cartpole_swingup/croc_py"):
        assert d["checks"][k]["rel_cost_diff"] < 1e-9 and d["checks"][k]["max_state_diff"] < 1e-9
    assert (out / "table.md").read_text().count("| ddc iLQR |") == 2
