"""Recovery of known parameters on clean synthetic data (MuJoCo C), inside the reported CI."""
from types import SimpleNamespace
from typing import NamedTuple

import mujoco
import numpy as np
import pytest

from ddc._paths import asset
from ddc.gap.dataset import build_dataset
from ddc.gap.diagnose import _free_idx, get_plant
from ddc.gap.effects import build_layout
from ddc.gap.fit import (FitConfig, fit_candidate, initial_points, maxt_pvalues, paired_pvalue, signflip_pvalue,
                         simex_step_ok)
from ddc.gap.localize import host_pass
from ddc.gap.logs import load_log, save_npz
from ddc.gap.synth import excitation, simulate_log

PEND = str(asset("gap", "pendulum.xml"))
DT, DUR = 0.01, 12.0
NOISE_Q, NOISE_V = 1e-4, 2e-3


def _setup(tmp_path, fields=None, seed=0):
    m = mujoco.MjModel.from_xml_path(PEND)
    T = int(DUR / DT)
    U = excitation(T, DT, 1, 1.5, seed=seed + 11)
    lg = simulate_log(PEND, U, DT, fields=fields, qpos_noise=NOISE_Q, qvel_noise=NOISE_V, seed=seed)
    p = save_npz(tmp_path / f"l{seed}.npz", lg["time"], lg["qpos"], lg["ctrl"], ["hinge"], ["motor"], qvel=lg["qvel"])
    return (m, *_prepare(m, p))


def _prepare(m, log_path):
    """Dataset, layout, compiled plant, the first 32 windows and the scales of one saved log."""
    ds = build_dataset(m, [load_log(log_path, m)], window_s=0.3)
    host = host_pass(m, ds)
    scales = {"tau": host["tau_scale"], "vel": host["vel_scale"], "Mdiag": host["Mdiag"], "fmax": host["fmax"],
              "dt": DT, "contacts": False, "events": []}
    lay = build_layout(m, scales, ["hinge"])
    plant = get_plant(m, lay, DT, ds.W, ds.out_qpos, ds.out_qvel)
    plant.layout = lay
    w = ds.windows(np.arange(min(ds.n_windows, 32)), plant.Ph, Hb=plant.Hb)
    return ds, lay, plant, w, scales


def _fit(lay, plant, w, ds, eff, scales, gradient="fd"):
    idx = _free_idx(lay, eff)
    x0n = (ds.out_qpos, ds.noise[:1], ds.out_qvel, ds.noise[1:])  # the logs' estimated noise
    return fit_candidate(plant, lay, eff, (eff,), idx, w, ds.sig, FitConfig(gradient=gradient),
                         starts=initial_points(lay, eff, idx, scales), x0_noise=x0n)


@pytest.mark.parametrize("eff,fields,truth", [
    ("joint_viscous_damping", {"dof_damping": [0.02 + 0.3]}, 0.3),
    ("joint_coulomb_friction", {"dof_frictionloss": [0.2]}, 0.2),
    ("actuator_gain", {"actuator_gainprm": [0.7] + [0.0] * 9}, 0.7),
    ("body_mass", {"body_mass": [0.0, 1.3]}, 0.3),
])
def test_recovery_within_ci(tmp_path, eff, fields, truth):
    m, ds, lay, plant, w, scales = _setup(tmp_path, fields)
    fr = _fit(lay, plant, w, ds, eff, scales)
    est = float(fr.theta[fr.idx][0])
    rel = abs(est - truth) / truth
    assert rel < 0.03, (eff, est, truth)
    assert fr.ci_lo[0] <= truth <= fr.ci_hi[0], (eff, est, fr.ci_lo, fr.ci_hi)
    assert fr.ci_hi[0] - fr.ci_lo[0] < 0.2 * truth  # and the interval is informative
    assert fr.cost < 0.05 * fr.cost_start
    assert fr.simex["applied"], fr.warnings  # a smooth cost keeps the errors-in-variables correction


def test_simex_step_ok_accepts_a_quadratic_cost_and_rejects_a_rugged_one():
    rng = np.random.default_rng(0)
    J, y = rng.standard_normal((40, 3)), rng.standard_normal(40)
    s0 = np.linalg.lstsq(J, y, rcond=None)[0]  # the optimum of c(s) = |J s - y|^2
    d = np.array([0.3, -0.2, 0.1])

    def c(s, jump=0.0):
        r = J @ s - y
        return float(r @ r) + jump * float(np.any(np.abs(s - s0) > 0.25))  # an impact beyond 0.25 (the rise is 5.9 here)

    g, A = J.T @ (J @ s0 - y), J.T @ J
    ok, rise = simex_step_ok(c(s0), c(s0 + d), g, A, d)
    assert ok and rise == pytest.approx(c(s0 + d) - c(s0), rel=1e-9)  # exact for a quadratic
    # a cost with an impact the Jacobian at s0 does not see: the same step is refused
    assert not simex_step_ok(c(s0, 50.0), c(s0 + d, 50.0), g, A, d)[0]
    # a step of the right size for the quadratic model passes at twice its prediction, not beyond
    assert simex_step_ok(1.0, 1.0 + 1.9 * rise, g, A, d, slack=0.0)[0]
    assert not simex_step_ok(1.0, 1.0 + 2.1 * rise, g, A, d, slack=0.0)[0]


def test_no_effect_gives_neutral_estimate(tmp_path):
    m, ds, lay, plant, w, scales = _setup(tmp_path, None, seed=3)
    fr = _fit(lay, plant, w, ds, "joint_viscous_damping", scales)
    est = float(fr.theta[fr.idx][0])
    assert fr.ci_lo[0] <= 0.0 <= fr.ci_hi[0], (est, fr.ci_lo, fr.ci_hi)
    assert abs(est) < 0.01


def test_unidentifiable_parameter_is_flagged(tmp_path):
    # a planar pendulum: COM offset along the hinge axis (y) has no effect on the motion
    m, ds, lay, plant, w, scales = _setup(tmp_path, {"body_ipos": [[0, 0, 0], [0.0, 0.0, -0.3]]}, seed=4)
    fr = _fit(lay, plant, w, ds, "com_offset", scales)
    names = [lay.names[i] for i in fr.idx]
    iy = names.index("com_offset[link.y]")
    iz = names.index("com_offset[link.z]")
    assert not np.isfinite(fr.sd[iy]) and any("link.y" in x for x in fr.warnings)
    assert abs(fr.theta[fr.idx][iz] - (-0.05)) < 0.005  # z: true offset -0.3 - (-0.25) = -0.05 m


def test_paired_pvalue():
    rng = np.random.default_rng(0)
    e0 = 1 + 0.1 * rng.standard_normal(50)
    assert paired_pvalue(e0, e0 - 0.2) < 1e-6
    assert paired_pvalue(e0, e0 + 0.2) > 0.99
    assert 0.01 < paired_pvalue(e0, e0 + 0.02 * rng.standard_normal(50)) < 0.99
    # heavy-tailed improvements in every window are significant (a t-test would have no power)
    heavy = np.exp(3 * rng.standard_normal(18))
    assert paired_pvalue(heavy, 0.01 * heavy) < 1e-4


def test_maxt_keeps_power_for_an_effect_in_few_windows():
    """One candidate removes 95 % of the error in 8 of 21 windows; 11 others change nothing.

    The family-adjusted p-value stays at the single-test value, below alpha = 0.01, where a
    Bonferroni correction of the exact Wilcoxon p-value over the 12 candidates cannot pass."""
    from scipy import stats

    rng = np.random.default_rng(0)
    e0 = rng.gamma(2.0, 1.0, 21)
    E = np.tile(e0, (12, 1)) * (1 + 1e-4 * rng.standard_normal((12, 21)))
    E[0, :8] *= 0.05
    p_raw, p_adj = maxt_pvalues(e0, E)
    assert p_adj[0] < 0.01 and p_adj[0] <= 1.05 * p_raw[0]
    assert np.all(p_adj[1:] > 0.2)
    w = stats.wilcoxon(e0 - E[0], alternative="greater").pvalue
    assert w * 12 > 0.01  # the old rule: not significant
    # a second, weaker candidate on the same windows keeps its own evidence (step-down)
    E[1, :8] *= 0.5
    p_raw, p_adj = maxt_pvalues(e0, E)
    assert p_adj[1] < 0.01 and np.all(p_adj >= p_raw)


def test_maxt_controls_familywise_error_under_the_null():
    rng = np.random.default_rng(1)
    hits = 0
    n_rep = 300
    for k in range(n_rep):
        e0 = rng.gamma(2.0, 1.0, 21)
        # correlated candidates of very different sizes, none better in expectation
        common = rng.standard_normal(21)
        E = e0 * np.exp((0.5 * common + rng.standard_normal((10, 21))) * rng.uniform(0.01, 1.0, (10, 1)))
        hits += maxt_pvalues(e0, E, n_perm=2000, seed=k)[1].min() < 0.1
    assert hits / n_rep < 0.1 + 3 * np.sqrt(0.1 * 0.9 / n_rep)


def test_maxt_exact_enumeration_and_guards():
    rng = np.random.default_rng(2)
    e0 = rng.gamma(2.0, 1.0, 9)
    e1 = e0 * np.exp(-rng.normal(0.3, 1.0, 9))
    lr = np.log(e0 / e1)
    flips = 1.0 - 2.0 * ((np.arange(2 ** 9)[:, None] >> np.arange(9)[None, :]) & 1)
    brute = np.mean(flips @ lr >= lr.sum() - 1e-12)
    assert signflip_pvalue(e0, e1) == pytest.approx(brute, abs=1e-15)
    # a prediction that blew up is the worst window, not a dropped one; no change is no evidence
    bad = e0.copy()
    bad[0] = np.nan
    assert signflip_pvalue(e0, bad) > 0.9
    assert signflip_pvalue(e0, e0) == 1.0


@pytest.mark.slow
def test_jacfwd_matches_finite_differences(tmp_path):
    """MJX forward-mode Jacobian (through the accurate solver's while_loop) equals differences."""
    m, ds, lay, plant, w, scales = _setup(tmp_path, {"dof_frictionloss": [0.2]}, seed=5)
    for eff in ("joint_viscous_damping", "joint_coulomb_friction", "actuator_gain"):
        idx = _free_idx(lay, eff)
        width = lay.hi[idx] - lay.lo[idx]
        a = lay.neutral.copy()
        a[idx] = lay.lo[idx]
        C = np.zeros((lay.P, len(idx)))
        C[idx, np.arange(len(idx))] = width
        s = np.clip((lay.neutral[idx] - lay.lo[idx]) / width, 0, 1) + 0.1
        r, J = plant.residual_jac(a, C, s, w, ds.sig)
        h = 1e-6
        rp, _ = plant.residual_jac(a, C, s + h, w, ds.sig)
        rm, _ = plant.residual_jac(a, C, s - h, w, ds.sig)
        fd = (rp - rm) / (2 * h)
        np.testing.assert_allclose(J[..., 0], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())
    # the jacfwd fit recovers the same friction as the difference fit
    fr = _fit(lay, plant, w, ds, "joint_coulomb_friction", scales, gradient="jacfwd")
    assert abs(fr.theta[fr.idx][0] - 0.2) < 0.006


@pytest.mark.parametrize("law,inj,drift", [
    ("viscous", {"name": "joint_viscous_damping", "joint": "hinge", "damping": 0.3}, False),
    ("quadratic", {"name": "quadratic_drag", "joint": "hinge", "coef": 0.15}, True),
])
def test_regime_stability_separates_a_lookalike_law(tmp_path, law, inj, drift):
    """Viscous damping fitted to viscous data is the same on slow and fast windows; fitted to
    quadratic drag (τ = −c v|v|, not in the library) it needs a larger coefficient at speed."""
    from ddc.gap import plant as P
    from ddc.gap.decide import prior_box
    from ddc.gap.diagnose import DiagnoseConfig
    from ddc.gap.stability import drifts, regime_stability

    m = mujoco.MjModel.from_xml_path(PEND)
    T = int(DUR / DT)
    pl = P.Plant(PEND, [inj], P.PlantConfig(qpos_noise=NOISE_Q, qvel_noise=NOISE_V, encoder_counts=0))
    lg = pl.run(T, [0.0], [0.0], u_ff=excitation(T, DT, 1, 1.5, seed=11)).log
    p = save_npz(tmp_path / "l.npz", lg["time"], lg["qpos"], lg["ctrl"], ["hinge"], ["motor"], qvel=lg["qvel"])
    ds, lay, plant, w, scales = _prepare(m, p)
    fr = _fit(lay, plant, w, ds, "joint_viscous_damping", scales)
    x0n = (ds.out_qpos, ds.noise[:1], ds.out_qvel, ds.noise[1:])
    st = regime_stability(plant, lay, fr, w, ds, FitConfig(gradient="fd"), x0n, 0)
    assert st["n_windows"] == [16, 16]
    assert drifts(st, DiagnoseConfig(), prior_box(lay)) == drift, st
    if drift:
        assert st["fast"][0] > st["slow"][0]  # drag grows faster than linearly with speed
    assert not drifts(st, DiagnoseConfig(stability_alpha=0.0))  # the switch


@pytest.mark.parametrize("law,drift", [("viscous", False), ("quadratic", True)])
def test_regime_stability_of_a_pair(tmp_path, law, drift):
    """A named pair gets the same check: viscous damping + actuator bias fitted to data with both
    is the same on slow and fast windows; fitted to quadratic drag + that bias it drifts, and the
    split follows the damped dof (the bias has no speed channel)."""
    from ddc.gap import plant as P
    from ddc.gap.decide import prior_box
    from ddc.gap.diagnose import DiagnoseConfig
    from ddc.gap.stability import drifts, regime_stability, stability_weights

    drag = ({"name": "joint_viscous_damping", "joint": "hinge", "damping": 0.3} if law == "viscous"
            else {"name": "quadratic_drag", "joint": "hinge", "coef": 0.15})
    m = mujoco.MjModel.from_xml_path(PEND)
    T = int(DUR / DT)
    pl = P.Plant(PEND, [drag, {"name": "actuator_bias", "actuator": "motor", "bias": 0.2}],
                 P.PlantConfig(qpos_noise=NOISE_Q, qvel_noise=NOISE_V, encoder_counts=0))
    lg = pl.run(T, [0.0], [0.0], u_ff=excitation(T, DT, 1, 1.5, seed=11)).log
    p = save_npz(tmp_path / "l.npz", lg["time"], lg["qpos"], lg["ctrl"], ["hinge"], ["motor"], qvel=lg["qvel"])
    ds, lay, plant, w, scales = _prepare(m, p)
    effs = ("joint_viscous_damping", "actuator_bias")
    idx = np.concatenate([_free_idx(lay, e) for e in effs])
    x0n = (ds.out_qpos, ds.noise[:1], ds.out_qvel, ds.noise[1:])
    fr = fit_candidate(plant, lay, "+".join(effs), effs, idx, w, ds.sig, FitConfig(gradient="fd"), x0_noise=x0n)
    assert fr.theta[_free_idx(lay, "actuator_bias")][0] == pytest.approx(0.2, abs=0.05)
    assert stability_weights(lay, fr, ds.dims) == {"qvel:hinge": 1.0}
    st = regime_stability(plant, lay, fr, w, ds, FitConfig(gradient="fd"), x0n, 0)
    assert st["names"] == [lay.names[i] for i in idx] and st["split_weights"] == {"qvel:hinge": 1.0}
    assert drifts(st, DiagnoseConfig(), prior_box(lay)) == drift, st
    if drift:
        assert st["fast"][0] > st["slow"][0]


def test_discretization_error_is_the_models_own_and_shrinks_with_the_step(tmp_path):
    from ddc.gap.simulate import discretization_error

    m, ds, lay, plant, w, scales = _setup(tmp_path)
    ss, cnt = discretization_error(plant, w, refine=4)
    assert ss.shape == cnt.shape == (plant.ny,) and np.all(ss > 0) and np.all(cnt == w.mask.sum((0, 1)))
    # it never reads the logged outputs
    ss_nan, _ = discretization_error(plant, w._replace(y=np.full_like(w.y, np.nan)), refine=4)
    np.testing.assert_array_equal(ss, ss_nan)
    # a step five times as coarse errs more (semi-implicit Euler: error ~ h, its square ~ h^2)
    m2 = mujoco.MjModel.from_xml_path(PEND)
    m2.opt.timestep = 5 * plant.h
    p2 = get_plant(m2, lay, DT, ds.W, ds.out_qpos, ds.out_qvel)
    assert p2.n_substeps * 5 == plant.n_substeps
    ss2, _ = discretization_error(p2, w, refine=4)
    assert np.all(ss2 > 4.0 * ss), (ss2, ss)
    with pytest.raises(ValueError, match="refine"):
        discretization_error(plant, w, refine=1)
    # long logs are subsampled to evenly spaced windows: the counts say how many entered
    ss8, cnt8 = discretization_error(plant, w, refine=4, max_windows=8)
    assert np.all(cnt8 == w.take(np.unique(np.linspace(0, w.n - 1, 8).round().astype(int))).mask.sum((0, 1)))


def test_numerics_offsets_make_the_nominal_match_a_log_of_its_own_converged_step(tmp_path):
    """A noise-free log of the nominal model itself at a quarter of its step: the nominal's window
    error against it is all numerics, and the offsets (y + D) take it out to the MJX-vs-C level."""
    from ddc.gap.fit import window_errors
    from ddc.gap.simulate import discretization_error, discretization_offsets

    m = mujoco.MjModel.from_xml_path(PEND)
    m.opt.timestep = DT / 2  # a coarse step: two substeps per sample
    T = int(6.0 / DT)
    lg = simulate_log(m, excitation(T, DT, 1, 1.5, seed=5), DT, substeps=8)
    p = save_npz(tmp_path / "fine.npz", lg["time"], lg["qpos"], lg["ctrl"], ["hinge"], ["motor"], qvel=lg["qvel"])
    ds, lay, plant, _, _ = _prepare(m, p)
    assert plant.n_substeps == 2
    idx = np.arange(ds.n_windows)
    w = ds.windows(idx, plant.Ph, Hb=plant.Hb)
    D, ok = discretization_offsets(plant, w, refine=4)
    assert D.shape == w.y.shape and ok.all()
    e_raw, _ = window_errors(plant, lay.neutral, w, ds.sig)
    ds.set_window_offsets(D)
    wc = ds.windows(idx, plant.Ph, Hb=plant.Hb)
    # each window's own offsets, on its own targets (to the rounding of y + D)
    np.testing.assert_allclose(wc.y - w.y, D, rtol=0, atol=1e-14 * max(np.abs(w.y).max(), 1))
    e_c, _ = window_errors(plant, lay.neutral, wc, ds.sig)
    assert e_raw.mean() > 0 and e_c.mean() < 1e-6 * e_raw.mean(), (e_c.mean(), e_raw.mean())
    # the logged targets stay available (the black box is scored on them); other window lengths refuse
    np.testing.assert_array_equal(ds.windows(idx, plant.Ph, Hb=plant.Hb, offset=False).y, w.y)
    with pytest.raises(ValueError, match="offsets"):
        ds.windows(idx[:3], plant.Ph, W=ds.W - 1)
    with pytest.raises(ValueError, match="n_windows"):
        ds.set_window_offsets(D[:-1])
    # discretization_error is the same simulations summed
    ss, cnt = discretization_error(plant, w, refine=4)
    np.testing.assert_allclose(ss, np.sum(D ** 2 * w.mask, (0, 1)), rtol=1e-12)


class _Windows(NamedTuple):
    """The fields of ``ddc.gap.dataset`` windows that ``fit_candidate`` reads, plus a design ``X``."""
    y: np.ndarray  # [N, W, ny]
    mask: np.ndarray  # [N, W, ny]
    weight: np.ndarray  # [N]
    qpos0: np.ndarray  # [N, 1]
    qvel0: np.ndarray  # [N, 1]
    X: np.ndarray  # [N, W, ny, P]

    @property
    def n(self):
        return self.y.shape[0]


class _LinearPlant:
    r"""A plant whose prediction is linear in θ, :math:`\hat y = X θ + c\,θ_0 q_0`: the fit is a
    linear least-squares problem with a known optimum (for c = 0). Records every Jacobian request."""

    def __init__(self, c=0.0):
        self.c, self.calls = c, []

    def _dy(self, w):
        dy = np.array(w.X, float)
        dy[..., 0] += self.c * w.qpos0[:, :1, None]
        return dy

    def predict(self, theta, w):
        return np.einsum("nhdp,p->nhd", self._dy(w), theta), None

    def residual_jac(self, a, C, s, w, sig):
        self.calls.append((np.array(s, float), w.qpos0))
        sc = w.mask * np.sqrt(w.weight)[:, None, None] / sig
        r = (self.predict(a + C @ s, w)[0] - w.y) * sc
        return r, np.einsum("nhdp,pk->nhdk", self._dy(w), C) * sc[..., None]


def _linear_problem(c, truth, seed=0):
    rng = np.random.default_rng(seed)
    N, W, ny, P = 24, 6, 2, 3
    X = rng.standard_normal((N, W, ny, P))
    q0 = rng.standard_normal((N, 1))
    w = _Windows(y=np.zeros((N, W, ny)), mask=np.ones((N, W, ny)), weight=np.ones(N), qpos0=q0,
                 qvel0=np.zeros((N, 1)), X=X)
    plant = _LinearPlant(c)
    y = plant.predict(np.asarray(truth, float), w)[0] + 0.05 * rng.standard_normal((N, W, ny))
    lay = SimpleNamespace(lo=-np.ones(P), hi=np.ones(P), neutral=np.zeros(P), P=P,
                          names=[f"th{i}" for i in range(P)])
    return plant, lay, w._replace(y=y), np.full(ny, 1.0)


@pytest.mark.parametrize("simex", [False, True])
@pytest.mark.parametrize("start", ["neutral", "bound"])
def test_fit_reaches_the_least_squares_optimum_and_evaluates_each_jacobian_once(simex, start):
    from scipy.optimize import lsq_linear

    # "bound": the optimum lies outside the box [-1, 1]^3; started at the corner it projects to, every
    # step is clipped back to it and rejected, so the loop ends at the point of its last Jacobian
    truth = [0.4, -0.2, 0.7] if start == "neutral" else [4.0, -4.0, 4.0]
    plant, lay, w, sig = _linear_problem(0.3 if simex else 0.0, truth)
    idx = np.arange(lay.P)
    opt = lsq_linear(w.X.reshape(-1, lay.P), w.y.reshape(-1), bounds=(lay.lo, lay.hi), tol=1e-12).x
    starts = [np.array([1.0, 0.0, 1.0])] if start == "bound" else None
    fr = fit_candidate(plant, lay, "lin", ("lin",), idx, w, sig, FitConfig(gradient="jacfwd"), starts=starts,
                       x0_noise=([0], np.array([0.1]), [], np.zeros(0)) if simex else None)
    train = [s for s, q0 in plant.calls if q0 is w.qpos0]
    assert len(train) == len({s.tobytes() for s in train}), "a Jacobian was evaluated twice at one point"
    assert len(plant.calls) - len(train) == (3 if simex else 0)  # the SIMEX draws, on perturbed windows
    if not simex:  # the (box-constrained) least-squares optimum
        np.testing.assert_allclose(fr.theta, opt, atol=1e-7)
        assert fr.status == "converged"
    if start == "bound":
        assert fr.n_iter == 1
        np.testing.assert_allclose(opt, [1.0, -1.0, 1.0])  # the corner is the constrained optimum


def test_a_parameter_without_effect_is_marked_inert():
    plant, lay, w, sig = _linear_problem(0.0, [0.4, -0.2, 0.7])
    w = w._replace(X=w.X * np.array([1.0, 1.0, 0.0]))  # th2 never reaches the predictions
    fr = fit_candidate(plant, lay, "lin", ("lin",), np.arange(lay.P), w, sig, FitConfig(gradient="jacfwd"))
    np.testing.assert_array_equal(fr.inert, [False, False, True])
    assert any("th2 has no effect" in m for m in fr.warnings) and np.isinf(fr.sd[2])
    assert np.all(np.isfinite(fr.sd[:2]))


def test_a_ridge_gets_a_box_wide_sd_not_a_tight_one():
    """th0 and th1 enter only through their sum: the data fix th0 + th1 and say nothing about
    th0 - th1. The pseudo-inverse sandwich alone reports zero variance along that direction (so
    a tight sd for both); the box's variance is put there instead."""
    from ddc.gap.fit import unidentified_covariance

    plant, lay, w, sig = _linear_problem(0.0, [0.3, 0.1, 0.7])
    X = np.array(w.X)
    X[..., 1] = X[..., 0]
    w = w._replace(X=X)
    rng = np.random.default_rng(1)
    w = w._replace(y=plant.predict(np.array([0.3, 0.1, 0.7]), w)[0] + 0.05 * rng.standard_normal(w.y.shape))
    fr = fit_candidate(plant, lay, "lin", ("lin",), np.arange(lay.P), w, sig, FitConfig(gradient="jacfwd"))
    assert not fr.inert.any()  # no zero column: a ridge, not an inert parameter
    width = lay.hi - lay.lo
    # loading 1/2 on the unidentified direction, box variance 1/12: sd = sqrt(1/24) of the box width
    assert fr.sd[0] == pytest.approx(np.sqrt(1 / 24) * width[0], rel=1e-3)
    assert fr.sd[1] == pytest.approx(fr.sd[0], rel=1e-6)
    assert fr.sd[2] < 0.02 * width[2]  # the identified parameter keeps its tight sd
    assert any("trade off" in m for m in fr.warnings), fr.warnings
    # the sum is still well determined by the fit
    assert fr.theta[0] + fr.theta[1] == pytest.approx(0.4, abs=0.02)
    # the added covariance spans the null space exactly
    A = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 2.0]])
    np.testing.assert_allclose(unidentified_covariance(A), np.array([[1, -1, 0], [-1, 1, 0], [0, 0, 0]]) / 24,
                               atol=1e-12)
    assert not unidentified_covariance(np.diag([1.0, 1e-6])).any()  # ill-conditioned is not unidentified


def test_refine_starts_keeps_the_lowest_of_the_descents(tmp_path):
    """refine_starts = k descends from the k starts of lowest initial cost and keeps the lowest
    final cost: with one iteration per descent (so the starts end apart) the result is the best of
    the single-start fits, and never worse than descending from the best start alone."""
    m, ds, lay, plant, w, scales = _setup(tmp_path, {"dof_damping": [0.02 + 0.3]})
    idx = _free_idx(lay, "joint_viscous_damping")
    starts = [np.array([0.0]), np.array([0.02]), np.array([0.9])]
    one = FitConfig(gradient="fd", max_iter=1)

    def fit(sts, k):
        return fit_candidate(plant, lay, "joint_viscous_damping", ("joint_viscous_damping",), idx, w, ds.sig,
                             FitConfig(gradient="fd", max_iter=1, refine_starts=k), starts=sts)
    singles = [fit_candidate(plant, lay, "joint_viscous_damping", ("joint_viscous_damping",), idx, w, ds.sig, one,
                             starts=[s0]) for s0 in starts]
    best_start = fit(starts, 1)
    all3 = fit(starts, 3)
    assert len({round(f.cost, 12) for f in singles}) == 3  # the descents really end apart
    assert all3.cost == min(f.cost for f in singles) <= best_start.cost
    first = int(np.argmin([f.cost_start for f in singles]))
    assert best_start.cost == singles[first].cost  # refine_starts=1: the lowest start's descent alone
    # here the start of lowest initial cost (0.9 of the box) is not the one that descends lowest
    assert first == 2 and all3.cost < best_start.cost
    with pytest.raises(ValueError, match="refine_starts"):
        from ddc.gap.diagnose import DiagnoseConfig
        DiagnoseConfig(refine_starts=0)
    for bad in (-1, 2.5, None):
        with pytest.raises(ValueError, match="backlash_scan"):
            DiagnoseConfig(backlash_scan=bad)


def test_a_singular_fit_reports_its_condition_without_a_numpy_warning():
    import warnings

    plant, lay, w, sig = _linear_problem(0.0, [0.4, -0.2, 0.7])
    w = w._replace(X=w.X * np.array([1e5, 1e5, 0.0]))  # a large, singular JᵀJ (the demo's arm fit had one)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "overflow encountered in scalar divide" fails the test
        fr = fit_candidate(plant, lay, "lin", ("lin",), np.arange(lay.P), w, sig, FitConfig(gradient="jacfwd"))
    assert fr.cond > 1e8 and fr.inert[2] and any("ill-conditioned" in m for m in fr.warnings)


class _Quadratic:
    """y = a X₀ + (b² + ε b) X₁ (``_Windows.X`` [N, W, 1, 2]): ``b`` acts at second order at b = 0
    (a COM offset across a link), its Jacobian column there is ε X₁, nonzero but ~1e-9 of ``a``'s."""

    eps = 1e-9

    def predict(self, theta, w):
        a, b = theta
        return a * w.X[..., 0] + (b * b + self.eps * b) * w.X[..., 1], None


def test_a_second_order_parameter_does_not_hold_the_fit_at_its_start():
    """Marquardt scaling damps each parameter by its own A_jj; a nearly zero column then takes a
    box-wide step at every λ, every step is rejected and the fit stopped at the start (arm-31-009's
    COM offset: 19.5 → 15.5 while the truth has 7.0). With the floor the strong parameter is found."""
    rng = np.random.default_rng(0)
    N, W = 8, 10
    w = _Windows(y=np.zeros((N, W, 1)), mask=np.ones((N, W, 1)), weight=np.ones(N), qpos0=np.zeros((N, 1)),
                 qvel0=np.zeros((N, 1)), X=rng.standard_normal((N, W, 1, 2)))
    plant = _Quadratic()
    w = w._replace(y=plant.predict(np.array([0.5, 0.0]), w)[0] + 1e-3 * rng.standard_normal((N, W, 1)))
    lay = SimpleNamespace(lo=-np.ones(2), hi=np.ones(2), neutral=np.zeros(2), P=2, names=["a", "b"])
    fr = fit_candidate(plant, lay, "e", ("e",), np.arange(2), w, np.ones(1), FitConfig(gradient="fd"))
    assert fr.theta[0] == pytest.approx(0.5, abs=1e-3), (fr.theta, fr.status, fr.n_iter)
    assert abs(fr.theta[1]) < 0.05
    assert fr.cost < 1e-3 * fr.cost_start


@pytest.mark.parametrize("gap", [-0.5, 0.5])
def test_a_rotor_behind_a_shut_gap_costs_no_finite_difference(gap):
    """The simulator takes the nominal path where a backlash gap is 0, so the rotor inertia's column
    is exactly zero there; ``fit_candidate`` skips its finite difference (two evaluations that return
    the same residuals) and lands on the same optimum. gap -0.5: the optimum lies below the gap's box,
    which stays shut; 0.5: the gap opens after the first step, and the rotor is differenced from then on."""
    from ddc.gap.fit import rotor_gap_pairs

    plant, lay, w, sig = _linear_problem(0.0, [gap, 0.0, 0.7])
    w = w._replace(X=w.X * np.array([1.0, 0.0, 1.0]))  # the rotor column is zero
    w = w._replace(y=np.einsum("nhdp,p->nhd", w.X, [gap, 0.0, 0.7]))
    fits = {}
    for named in (True, False):
        names = ["backlash[m.gap]", "backlash[m.rotor_inertia]", "th2"] if named else ["th0", "th1", "th2"]
        lay2 = SimpleNamespace(lo=np.array([0.0, 0.0, -1.0]), hi=np.ones(3), neutral=np.array([0.0, 0.5, 0.0]),
                               P=3, names=names)
        assert rotor_gap_pairs(lay2, np.arange(3)) == ([(1, 0)] if named else [])
        fits[named] = fit_candidate(_LinearPlant(), lay2, "bl", ("backlash",), np.arange(3), w, sig,
                                    FitConfig(gradient="jacfwd"))
    on, off = fits[True], fits[False]
    assert on.n_iter == off.n_iter >= 2 and off.fd_columns >= off.n_iter  # one per Jacobian (each point once)
    np.testing.assert_array_equal(on.theta, off.theta)
    np.testing.assert_array_equal(on.inert, [False, True, False])  # still reported as no effect
    if gap < 0:
        assert on.s[0] == 0.0 and on.fd_columns == 0
    else:
        assert on.s[0] > 0 and on.fd_columns == off.fd_columns - 1  # only the start's, with the gap shut
    # a gap whose rotor is not fitted pairs with nothing
    assert rotor_gap_pairs(SimpleNamespace(names=["backlash[m.gap]", "x"]), [0, 1]) == []
