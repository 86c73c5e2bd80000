"""Where: time localization of a brief push, regime signature of dry friction, joint localization."""
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from ddc._paths import asset
from ddc.gap.dataset import build_dataset
from ddc.gap.diagnose import get_plant
from ddc.gap.effects import build_layout
from ddc.gap.fit import window_errors
from ddc.gap.localize import detect_events, host_pass, localize, one_step
from ddc.gap.logs import load_log, save_npz
from ddc.gap.synth import excitation, simulate_log

PEND = str(asset("gap", "pendulum.xml"))
ARM = str(asset("gap", "arm2.xml"))
DT = 0.01


def _where(tmp_path, xml, lg, joints, acts):
    m = mujoco.MjModel.from_xml_path(xml)
    p = save_npz(tmp_path / "l.npz", lg["time"], lg["qpos"], lg["ctrl"], joints, acts, qvel=lg["qvel"])
    ds = build_dataset(m, [load_log(p, m)], window_s=0.3)
    one = {"tau": np.ones(m.nv), "vel": np.ones(m.nv), "Mdiag": np.ones(m.nv), "fmax": np.ones(m.nu), "dt": DT,
           "contacts": False, "events": []}
    lay = build_layout(m, one, list(joints))
    plant = get_plant(m, lay, DT, ds.W, ds.out_qpos, ds.out_qvel)
    plant.layout = lay
    w = ds.windows(np.arange(ds.n_windows), plant.Ph, Hb=plant.Hb)
    _, err2 = window_errors(plant, lay.neutral, w, ds.sig)
    os_ = one_step(plant, ds, lay.neutral)
    host = host_pass(m, ds, os_)
    ev, note = detect_events(ds, host["tau"], host["tau_scale"])
    return localize(m, ds, os_, host, err2, w.mask, ev), ev, note


def test_brief_push_is_localized_in_time(tmp_path):
    T = 1500
    U = excitation(T, DT, 1, 1.5, seed=7)
    push = lambda t, q, v: np.array([3.0 * np.exp(-0.5 * ((t - 9.05) / 0.03) ** 2)])
    lg = simulate_log(PEND, U, DT, qfrc_fn=push, qpos_noise=2e-4, qvel_noise=5e-3, seed=1)
    where, ev, note = _where(tmp_path, PEND, lg, ["hinge"], ["motor"])
    assert len(ev) == 1, note
    assert ev[0]["t_start"] <= 9.05 <= ev[0]["t_end"] and ev[0]["t_end"] - ev[0]["t_start"] < 0.5
    top = where["time"]["top"][0]
    assert top["t_start"] <= 9.05 <= top["t_end"] and top["flagged"]
    assert top["energy_share"] > 0.5  # one 0.3 s window out of 50 carries most of the residual
    # a global statistic misses it: the residual is uncorrelated with the state over the log
    assert abs(where["joints"]["hinge"]["mean_force"][0]) < 0.05 * 3.0


def _pulses(centres, amp, width):
    """Raised-cosine pushes ``±amp·sin²(π(t − t0)/width)`` on [t0, t0 + width], alternating in sign
    (the benchmark plant's shape)."""
    def f(t, q, v):
        out = 0.0
        for i, c in enumerate(centres):
            x = (t - c) / width
            if 0.0 <= x <= 1.0:
                out += (-1) ** i * amp * np.sin(np.pi * x) ** 2
        return np.array([out])
    return f


def test_wide_weak_push_buried_in_sample_noise_is_found(tmp_path):
    # a 0.35 s push whose implied force is, sample by sample, no larger than the noise of
    # differentiated velocities (qvel noise 1e-2 rad/s at 100 Hz); a 20 ms energy average missed it
    U = excitation(2000, DT, 1, 1.5, seed=9)
    lg = simulate_log(PEND, U, DT, qfrc_fn=_pulses([8.0], -0.25, 0.35), qpos_noise=2e-4, qvel_noise=1e-2, seed=3)
    where, ev, note = _where(tmp_path, PEND, lg, ["hinge"], ["motor"])
    assert len(ev) == 1, note
    assert ev[0]["t_start"] <= 8.175 <= ev[0]["t_end"]


def test_recurrent_bursts_are_not_events(tmp_path):
    # more bursts than disturbance slots is a recurrent residual (saturation, impacts), not pushes
    U = excitation(2000, DT, 1, 1.5, seed=10)
    lg = simulate_log(PEND, U, DT, qfrc_fn=_pulses([2.0, 4.5, 7.0, 9.5, 12.0, 14.5, 17.0], 1.0, 0.2),
                      qpos_noise=2e-4, qvel_noise=5e-3, seed=4)
    where, ev, note = _where(tmp_path, PEND, lg, ["hinge"], ["motor"])
    assert ev == [] and "recurrent" in note and "7 runs" in note


def test_gap_free_log_has_no_event(tmp_path):
    U = excitation(1500, DT, 1, 1.5, seed=8)
    lg = simulate_log(PEND, U, DT, qpos_noise=2e-4, qvel_noise=5e-3, seed=2)
    where, ev, note = _where(tmp_path, PEND, lg, ["hinge"], ["motor"])
    assert ev == [] and "no time-localized event" in note
    assert where["time"]["flagged"] == [] or len(where["time"]["flagged"]) <= 1


def test_dry_friction_regime_signature(tmp_path):
    U = excitation(1500, DT, 1, 1.5, seed=9)
    lg = simulate_log(PEND, U, DT, fields={"dof_frictionloss": [0.2]}, qpos_noise=1e-4, qvel_noise=2e-3, seed=3)
    where, ev, _ = _where(tmp_path, PEND, lg, ["hinge"], ["motor"])
    r = where["regimes"]["joints"]["hinge"]
    fp, fn = r["velocity_sign"]["positive"]["mean_force"], r["velocity_sign"]["negative"]["mean_force"]
    # missing force opposes the velocity with the friction magnitude (N·m)
    assert -0.24 < fp < -0.16 and 0.16 < fn < 0.24, (fp, fn)
    # open-loop error grows with the horizon
    curve = where["dims"]["qpos:hinge"]["openloop_nrmse_by_horizon"]
    assert curve[-1] > 5 * curve[0]


@pytest.mark.slow  # compiles a second model (the 2-dof arm)
def test_missing_force_localized_on_the_right_joint(tmp_path):
    U = excitation(1000, DT, 2, [2.0, 0.8], seed=10)
    lg = simulate_log(ARM, U, DT, fields={"dof_damping": [0.02, 0.02 + 0.15]}, qpos_noise=1e-4, qvel_noise=2e-3,
                      seed=4)
    where, ev, _ = _where(tmp_path, ARM, lg, ["shoulder", "elbow"], ["shoulder_motor", "elbow_motor"])
    assert where["joints"]["elbow"]["share"] > 0.8, where["joints"]
    assert where["bodies"]["fore"]["share"] > 0.8
    assert where["actuators"]["elbow_motor"]["share"] > 0.8


def _fake_ds(n_windows=50, W=30, dt=0.01, nv=3):
    T = n_windows * W + 1
    t = np.arange(T) * dt
    return SimpleNamespace(dt=dt, W=W, n_windows=n_windows, logs=[SimpleNamespace(name="log", time=t)],
                           tglob=[t], win_log=np.zeros(n_windows, int), win_start=np.arange(n_windows) * W), T


def test_open_loop_window_events_need_a_separate_population():
    ds, T = _fake_ds()
    rng = np.random.default_rng(0)
    taus = [rng.normal(size=(T - 1, 3))]  # implied force: pure noise, no event of its own
    err = 0.9 + 0.2 * rng.random(50)  # median ~1: the values below are ratios to the median
    err[[20, 21]] = [133.0, 59.0]  # a push over two windows (rc_car-7-018's window errors)
    err[35] = 4.9
    ev, note = detect_events(ds, taus, np.ones(3), window_err=err)
    assert len(ev) == 1, note
    e = ev[0]
    assert e["source"] == "open_loop_windows" and e["t_start"] == pytest.approx(6.0) and e["t_end"] == pytest.approx(6.6)
    assert len(e["mean_force"]) == 3 and e["window_ratio"] > 50
    # without the window errors, or with a continuum of large windows (saturation), no event
    assert detect_events(ds, taus, np.ones(3))[0] == []
    cont = err.copy()
    cont[[5, 12, 30]] = [40.0, 80.0, 25.0]  # 59 / 40 < 5: not a separate population
    assert detect_events(ds, taus, np.ones(3), window_err=cont)[0] == []
    with pytest.raises(ValueError, match="window_err"):
        detect_events(ds, taus, np.ones(3), window_err=err[:10])


def test_open_loop_window_event_inside_an_implied_force_event_is_not_duplicated():
    ds, T = _fake_ds()
    rng = np.random.default_rng(1)
    tau = rng.normal(size=(T - 1, 3))
    tau[610:640, 0] += 60.0  # a push the implied force sees (t = 6.1-6.4 s)
    err = 1.0 + rng.random(50)
    err[20] = 500.0
    ev, note = detect_events(ds, [tau], np.ones(3), window_err=err)
    assert len(ev) == 1 and ev[0]["source"] == "implied_force", note


def _net_force_peak(m, ds):
    """99th percentile of |qfrc_actuator - qfrc_bias| over the logged states (the pre-fix peak)."""
    d = mujoco.MjData(m)
    out = []
    for Q, V, U in zip(ds.qpos, ds.qvel, ds.ctrl):
        for t in range(Q.shape[0] - 1):
            d.qpos[:], d.qvel[:], d.ctrl[:] = Q[t], V[t], U[t]
            mujoco.mj_forward(m, d)
            out.append(np.abs(d.qfrc_actuator - d.qfrc_bias))
    return np.percentile(np.stack(out), 99.0, axis=0)


def test_coulomb_box_reaches_a_pole_friction_that_the_cart_drives(tmp_path):
    """The pole of a cart, hanging and shaken by the cart, is driven by the inertial coupling
    -M[hinge, slider] x'' far more than by gravity: a dry friction the pole still slips through can
    exceed every |qfrc_actuator - qfrc_bias| on the hinge (cartpole-24-007, 28-014, 30-014, whose
    fits stopped at that box), but not the force that drives it."""
    xml = str(asset("cartpole_friction.xml"))
    m = mujoco.MjModel.from_xml_path(xml)
    hinge = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "hinge")]
    q0 = m.qpos0.copy()
    q0[m.jnt_qposadr[1]] = np.pi  # hanging
    fl = m.dof_frictionloss.copy()
    fl[hinge] = 0.09
    T = 1500
    lg = simulate_log(xml, excitation(T, DT, 1, 4.0, seed=3), DT, qpos0=q0, fields={"dof_frictionloss": fl},
                      qpos_noise=2e-4, qvel_noise=1e-2, seed=2)
    assert np.max(np.abs(lg["qvel"][:, hinge])) > 0.3  # the pole slips, it is not held still
    p = save_npz(tmp_path / "c.npz", lg["time"], lg["qpos"], lg["ctrl"], ["slider", "hinge"], ["force"],
                 qvel=lg["qvel"])
    ds = build_dataset(m, [load_log(p, m)], window_s=0.3)
    host = host_pass(m, ds)
    old = _net_force_peak(m, ds)
    assert old[hinge] < 0.09  # the case: the net force alone stops below the friction
    assert host["tau_peak"][hinge] > 0.09
    assert np.all(host["tau_peak"] >= old - 1e-12)  # never narrower than the net force's peak
    scales = {"tau": host["tau_scale"], "tau_peak": host["tau_peak"], "vel": host["vel_scale"],
              "Mdiag": host["Mdiag"], "fmax": host["fmax"], "dt": DT, "contacts": False, "events": []}
    lay = build_layout(m, scales, ["slider", "hinge"])
    i = lay.names.index("joint_coulomb_friction[hinge]")
    assert lay.lo[i] < 0.09 - m.dof_frictionloss[hinge] < lay.hi[i]  # the truth is inside the box


def test_coulomb_box_of_a_single_dof_is_its_net_force_peak(tmp_path):
    """With one dof there is no coupling: the peak is the net force's, as before."""
    m = mujoco.MjModel.from_xml_path(PEND)
    lg = simulate_log(PEND, excitation(800, DT, 1, 1.5, seed=4), DT, qpos_noise=2e-4, qvel_noise=5e-3, seed=3)
    p = save_npz(tmp_path / "p.npz", lg["time"], lg["qpos"], lg["ctrl"], ["hinge"], ["motor"], qvel=lg["qvel"])
    ds = build_dataset(m, [load_log(p, m)], window_s=0.3)
    np.testing.assert_allclose(host_pass(m, ds)["tau_peak"], _net_force_peak(m, ds), rtol=1e-9)
