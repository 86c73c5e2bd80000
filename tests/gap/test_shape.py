"""The law-shape check (``ddc.gap.shape``): the regression on a one-dof system with a known force
law, its immunity to the implied force's differencing noise, and the decision it feeds."""
from types import SimpleNamespace

import dataclasses

import mujoco
import numpy as np
import pytest

from ddc.gap.decide import decide
from ddc.gap.diagnose import DiagnoseConfig
from ddc.gap.shape import carrying_joints, force_shape, shape_mismatch

DT = 0.01
M = 0.2  # the dof's inertia [kg·m²]
XML = """<mujoco><worldbody><body><joint name="hinge" type="hinge" axis="0 0 1"/>
<geom type="sphere" size="0.1" mass="1"/></body></worldbody></mujoco>"""


def one_dof(force, *, T=3000, noise=0.01, drive=1.0, seed=0):
    """A dof driven by a random multisine torque with an extra force law ``force(v)`` [N·m] the nominal
    model lacks; logged velocity with white noise. Returns (model, ds, taus) as the diagnosis has them:
    ``tau_t = M (V_{t+1} - V_t - dt u_t / M) / dt`` (the nominal one-step of a free dof)."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) * DT
    u = drive * sum(a * np.sin(2 * np.pi * f * t + p) for a, f, p in zip(rng.uniform(0.2, 0.6, 5), rng.uniform(0.1, 1.5, 5),
                                                                     rng.uniform(0, 6.28, 5)))
    v = np.zeros(T)
    for k in range(T - 1):
        v[k + 1] = v[k] + DT * (u[k] + force(v[k])) / M
    V = v + noise * rng.standard_normal(T)
    tau = M * (V[1:] - V[:-1] - DT * u[:-1] / M) / DT
    m = mujoco.MjModel.from_xml_string(XML)
    ds = SimpleNamespace(dt=DT, qvel=[V[:, None]], meas_v=[np.array([True])],
                         logs=[SimpleNamespace(qvel_estimated=(False,), velocity_filter=None)])
    return m, ds, [tau[:, None]]


@pytest.fixture(scope="module")
def shapes():
    return {"drag": force_shape(*one_dof(lambda v: -1.0 * v * abs(v))),
            "damping": force_shape(*one_dof(lambda v: -1.0 * v)),
            "none": force_shape(*one_dof(lambda v: 0.0))}


def test_a_quadratic_drag_shows_as_a_dissipative_quadratic_term(shapes):
    s = shapes["drag"]["joints"]["hinge"]
    assert s["z"]["quadratic"] < -20 and s["quadratic_share"] > 0.8
    # the coefficient in N·m per unit of (v / rms v)², the drag's c·rms(v)²
    vrms = s["speed_rms"]
    assert s["coef"]["quadratic"] == pytest.approx(-1.0 * vrms ** 2, rel=0.1)
    # the power it dissipates, -c |v|^3 [W], is cubic in the speed, not square
    pw = s["power"]
    assert pw["z"]["cubic"] < -20 and abs(pw["z"]["square"]) < 4 and pw["cubic_share"] > 0.8
    assert pw["coef"]["cubic"] == pytest.approx(-1.0 * vrms ** 3, rel=0.15)


def test_a_viscous_damping_has_no_quadratic_term(shapes):
    s = shapes["damping"]["joints"]["hinge"]
    assert s["z"]["linear"] < -20
    assert abs(s["z"]["quadratic"]) < 4 and s["quadratic_share"] < 0.2
    assert s["coef"]["linear"] == pytest.approx(-1.0 * s["speed_rms"], rel=0.1)
    pw = s["power"]  # -b v^2 [W]
    assert pw["z"]["square"] < -20 and abs(pw["z"]["cubic"]) < 4 and pw["cubic_share"] < 0.2


def test_the_regressor_shares_no_noise_with_the_implied_force(shapes):
    # no force law at all: the implied force is pure differencing noise M (n_{t+1} - n_t) / dt. The
    # logged velocity at t carries -n_t of it, so regressing on V_t itself shows an apparent damping
    # of -M sd_n^2 / (dt var V), strong on a slow joint; the regressor outside the gap shows nothing
    s = shapes["none"]["joints"]["hinge"]
    assert all(abs(z) < 4 for z in [*s["z"].values(), *s["power"]["z"].values()])
    slow = one_dof(lambda v: 0.0, noise=0.03, drive=0.1)
    s = force_shape(*slow)["joints"]["hinge"]
    assert all(abs(z) < 4 for z in [*s["z"].values(), *s["power"]["z"].values()])
    m, ds, taus = slow
    V, tau = ds.qvel[0][:-1, 0], taus[0][:, 0]
    slope = np.polyfit(V, tau, 1)[0]
    se = np.std(tau) / (np.std(V) * np.sqrt(len(V)))
    assert slope / se < -20


def _answer(params, sd):
    return {"effect": "joint_viscous_damping", "params": params, "params_sd": sd}


BOX = {"joint_viscous_damping[hinge]": (0.0, 1.0, 0.0), "joint_viscous_damping[other]": (0.0, 1.0, 0.0)}


def test_shape_check_reads_the_joints_that_carry_the_answer(shapes):
    cfg = DiagnoseConfig()
    on_hinge = _answer({"joint_viscous_damping[hinge]": 0.05, "joint_viscous_damping[other]": 0.0},
                       {"joint_viscous_damping[hinge]": 0.001, "joint_viscous_damping[other]": 0.001})
    assert carrying_joints(on_hinge, BOX, 0.2) == {"hinge": pytest.approx(1.0)}
    mis = shape_mismatch(on_hinge, shapes["drag"], cfg, BOX)
    assert mis["joint"] == "hinge" and mis["statistic"] == "force" and mis["z"] < -cfg.shape_z
    assert shape_mismatch(on_hinge, shapes["damping"], cfg, BOX) is None
    # the fit sits on another joint: the hinge's drag is not this answer's business
    elsewhere = _answer({"joint_viscous_damping[hinge]": 0.0, "joint_viscous_damping[other]": 0.05},
                        {"joint_viscous_damping[hinge]": 0.001, "joint_viscous_damping[other]": 0.001})
    assert shape_mismatch(elsewhere, shapes["drag"], cfg, BOX) is None
    # off, another effect, or no shape record: no check
    assert shape_mismatch(on_hinge, shapes["drag"], dataclasses.replace(cfg, shape_z=0.0), BOX) is None
    assert shape_mismatch(dict(on_hinge, effect="armature"), shapes["drag"], cfg, BOX) is None
    assert shape_mismatch(on_hinge, None, cfg, BOX) is None


def test_an_anti_dissipative_quadratic_term_is_not_a_drag(shapes):
    flipped = {"joints": {"hinge": dict(shapes["drag"]["joints"]["hinge"])}}
    s = flipped["joints"]["hinge"]
    s["z"] = dict(s["z"], quadratic=-s["z"]["quadratic"])
    s["power"] = dict(s["power"], z=dict(s["power"]["z"], cubic=-s["power"]["z"]["cubic"]))
    on_hinge = _answer({"joint_viscous_damping[hinge]": 0.05}, {"joint_viscous_damping[hinge]": 0.001})
    assert shape_mismatch(on_hinge, flipped, DiagnoseConfig(), BOX) is None


def test_a_drag_named_damping_becomes_unexplained(shapes):
    n = 20
    e0 = np.full(n, 400.0) * np.linspace(0.8, 1.2, n)
    e1 = e0 * 0.002  # explained down to the noise: nothing but the shape check can object

    def run(shape, cfg=DiagnoseConfig()):
        r = dict(_answer({"joint_viscous_damping[hinge]": 0.05}, {"joint_viscous_damping[hinge]": 0.001}),
                 status="fitted", effects=["joint_viscous_damping"], n_params=1, gap_before=float(e0.mean()),
                 gap_after=float(e1.mean()), shrink=float(1 - e1.mean() / e0.mean()), _e=e1)
        return decide([r], [], None, e0, None, 1.0, float(e0.mean()), cfg, BOX, None, shape)

    d = run(shapes["drag"])
    assert d["best_effect"] == "unexplained" and "v|v|" in d["reason"] and d["shape"]["joint"] == "hinge"
    assert run(shapes["damping"])["best_effect"] == "joint_viscous_damping"
    assert run(None)["best_effect"] == "joint_viscous_damping"
    assert run(shapes["drag"], DiagnoseConfig(shape_z=0.0))["best_effect"] == "joint_viscous_damping"


def test_shape_settings_are_validated():
    with pytest.raises(ValueError, match="shape_z"):
        DiagnoseConfig(shape_z=-1.0)
    with pytest.raises(ValueError, match="shape_min_share"):
        DiagnoseConfig(shape_min_share=1.5)


def test_the_power_statistic_decides_where_the_force_has_no_power(shapes):
    # a wheel on the ground: its own one-step force is the contact's, but the power the drag takes
    # out of the whole system is cubic in the wheel's speed
    s = dict(shapes["damping"]["joints"]["hinge"])
    s["power"] = shapes["drag"]["joints"]["hinge"]["power"]
    on_hinge = _answer({"joint_viscous_damping[hinge]": 0.05}, {"joint_viscous_damping[hinge]": 0.001})
    mis = shape_mismatch(on_hinge, {"joints": {"hinge": s}}, DiagnoseConfig(), BOX)
    assert mis["statistic"] == "power" and mis["z"] < -20
