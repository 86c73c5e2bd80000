"""Each effect changes the model/inputs/outputs exactly as documented, in physical units.

Reference trajectories come from MuJoCo C (``ddc.gap.synth.simulate_log``, no shared code with the
augmented MJX simulator); windows start from the C states and must reproduce the C outputs.
"""
import numpy as np
import pytest

import mujoco
from ddc._paths import asset
from ddc.gap.diagnose import get_plant
from ddc.gap.effects import EFFECT_NAMES, EFFECTS, TINY_FRICTION, actuator_joint, build_layout
from ddc.gap.simulate import make_windows
from ddc.gap.synth import excitation, simulate_log

PEND = str(asset("gap", "pendulum.xml"))
DT, W, T = 0.01, 30, 200


@pytest.fixture(scope="module")
def setup():
    m = mujoco.MjModel.from_xml_path(PEND)
    scales = {"tau": np.array([2.0]), "vel": np.array([2.0]), "Mdiag": np.array([0.1]), "fmax": np.array([2.0]),
              "dt": DT, "contacts": False, "events": [(1.0, 1.2)]}
    lay = build_layout(m, scales, ["hinge"])
    plant = get_plant(m, lay, DT, W, [0], [0])
    plant.layout = lay
    U = excitation(T, DT, 1, 1.5, seed=5)
    return m, lay, plant, U


def _windows(lg, U, plant, starts=(0, 40, 90, 150), W=W):
    y = np.concatenate([lg["qpos"], lg["qvel"]], 1)
    return make_windows(lg["qpos"], lg["qvel"], U, lg["time"], y, np.ones_like(y), np.array(starts), W,
                        plant.Ph, plant.Hb)


def _theta(lay, **vals):
    th = lay.neutral.copy()
    for k, v in vals.items():
        s = lay.slices[k]
        th[s] = v if np.ndim(v) else [v] * (s.stop - s.start) if k != "backlash" else th[s]
    return th


def _pred(plant, th, w):
    ys, aux = plant.predict(th, w)
    return ys, aux


def test_actuator_joint_is_the_transmission_joint_or_none():
    xml = """<mujoco><worldbody><site name="anchor"/>
      <body><joint name="a" type="hinge"/><geom size="0.1" mass="1"/><site name="s"/>
        <body pos="0 0 1"><joint name="b" type="slide"/><geom size="0.1" mass="1"/></body></body></worldbody>
      <actuator><motor joint="b"/><motor joint="a"/><motor site="s" gear="0 0 0 1 0 0"/></actuator></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    assert [actuator_joint(m, a) for a in range(m.nu)] == [1, 0, None]


def test_library_names_are_the_issue_names():
    assert EFFECT_NAMES == ("joint_coulomb_friction", "joint_viscous_damping", "armature", "ground_friction",
                            "actuator_gain", "actuator_delay", "actuator_saturation", "actuator_bias", "backlash",
                            "body_mass", "com_offset", "sensor_bias", "external_disturbance")
    assert all(EFFECTS[n].unit for n in EFFECT_NAMES)


def test_neutral_reproduces_nominal(setup):
    m, lay, plant, U = setup
    lg = simulate_log(PEND, U, DT)
    w = _windows(lg, U, plant)
    ys, _ = _pred(plant, lay.neutral, w)
    # against MuJoCo C on the untouched model: only the 1e-8 N·m structural friction differs
    assert np.max(np.abs(ys - w.y)) < 1e-7, np.max(np.abs(ys - w.y))
    # against MuJoCo C with the same structural tweak: identical to rounding
    lg2 = simulate_log(PEND, U, DT, fields={"dof_frictionloss": [TINY_FRICTION]})
    w2 = _windows(lg2, U, plant)
    ys2, _ = _pred(plant, lay.neutral, w2)
    assert np.max(np.abs(ys2 - w2.y)) < 1e-10, np.max(np.abs(ys2 - w2.y))


@pytest.mark.parametrize("effect,value,fields", [
    ("joint_coulomb_friction", 0.2, {"dof_frictionloss": [0.2 + TINY_FRICTION]}),
    ("joint_viscous_damping", 0.3, {"dof_damping": [0.02 + 0.3]}),
    ("armature", 0.05, {"dof_armature": [0.05], "dof_frictionloss": [TINY_FRICTION]}),
    ("body_mass", 0.3, {"body_mass": [0.0, 1.3], "dof_frictionloss": [TINY_FRICTION]}),
    ("actuator_gain", 0.7, {"actuator_gainprm": [0.7] + [0.0] * 9, "dof_frictionloss": [TINY_FRICTION]}),
])
def test_model_effect_equals_mujoco_field(setup, effect, value, fields):
    m, lay, plant, U = setup
    th = _theta(lay, **{effect: value})
    f = plant.model_fields(th)
    key = next(k for k in fields if k != "dof_frictionloss") if effect != "joint_coulomb_friction" else "dof_frictionloss"
    np.testing.assert_allclose(np.asarray(f[key]).reshape(-1)[:len(fields[key])], fields[key], rtol=1e-12, atol=1e-15)
    if effect == "body_mass":  # a point payload at the COM: inertia about the COM unchanged
        assert "body_inertia" not in f
    if "dof_frictionloss" not in fields:
        fields = dict(fields, dof_frictionloss=[TINY_FRICTION])
    lg = simulate_log(PEND, U, DT, fields=fields)
    w = _windows(lg, U, plant)
    ys, _ = _pred(plant, th, w)
    ys0, _ = _pred(plant, lay.neutral, w)
    assert np.max(np.abs(ys0 - w.y)) > 1e-3  # the effect is visible...
    assert np.max(np.abs(ys - w.y)) < 1e-8, np.max(np.abs(ys - w.y))  # ...and reproduced exactly


def test_saturation_clips_force(setup):
    m, lay, plant, U = setup
    th = _theta(lay, actuator_saturation=0.6)
    lg = simulate_log(PEND, U, DT, fields={"dof_frictionloss": [TINY_FRICTION], "actuator_forcelimited": [1],
                                           "actuator_forcerange": [-0.6, 0.6]})
    w = _windows(lg, U, plant)
    ys, aux = _pred(plant, th, w)
    assert np.max(np.abs(aux["afrc"])) <= 0.6 + 1e-12
    assert np.max(np.abs(ys - w.y)) < 1e-8


def test_actuator_bias_is_a_force_offset(setup):
    m, lay, plant, U = setup
    th = _theta(lay, actuator_bias=0.25)
    lg = simulate_log(PEND, U + 0.25, DT, fields={"dof_frictionloss": [TINY_FRICTION]})  # gain 1: ctrl units = N·m
    w = _windows(lg, U, plant)
    ys, aux = _pred(plant, th, w)
    assert np.max(np.abs(ys - w.y)) < 1e-8
    np.testing.assert_allclose(aux["afrc"][0, :, 0], U[0:W, 0] + 0.25, atol=1e-12)  # force during steps 0..W-1


@pytest.mark.parametrize("k", [1, 3])
def test_delay_of_k_steps_shifts_ctrl_by_k(setup, k):
    m, lay, plant, U = setup
    th = _theta(lay, actuator_delay=k * DT)
    lg = simulate_log(PEND, U, DT, delay_steps=k, fields={"dof_frictionloss": [TINY_FRICTION]})
    w = _windows(lg, U, plant)  # uhist holds the *commanded* (undelayed) ctrl, as a log does
    ys, aux = _pred(plant, th, w)
    assert np.max(np.abs(ys - w.y)) < 1e-8, np.max(np.abs(ys - w.y))
    # the applied actuator force at log step j of window start s is the command of step s + j - k
    s = 40
    np.testing.assert_allclose(aux["afrc"][1, :, 0], U[s - k:s - k + W, 0], atol=1e-10)


def test_one_step_is_the_open_loops_first_step_from_the_same_program(setup):
    """``predict(one_step=True)`` runs the open loop's compiled program for one log step: its first
    step equals the open loop's (delay, dry friction and gear play active), from windows of W steps
    or of one (as ``Dataset.steps`` makes them), and it compiles nothing new."""
    m, lay, plant, U = setup
    lg = simulate_log(PEND, U, DT)
    w = _windows(lg, U, plant)
    th = _theta(lay, actuator_delay=1.5 * DT, joint_coulomb_friction=0.1)
    th[lay.slices["backlash"].start] = 0.03
    ys, aux = _pred(plant, th, w)
    compiled = plant._fwd._cache_size()
    y1, a1 = plant.predict(th, w, one_step=True)
    w1 = _windows(lg, U, plant, W=1)
    y1b, a1b = plant.predict(th, w1, one_step=True)
    assert y1.shape == (w.n, 1, ys.shape[2]) and y1b.shape == y1.shape
    assert np.abs(ys[:, 0] - ys[:, -1]).max() > 1e-3  # the open loop moves on after its first step
    np.testing.assert_allclose(y1[:, 0], ys[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(y1b, y1, rtol=0, atol=1e-12)
    for k in aux:
        np.testing.assert_allclose(a1[k][:, 0], aux[k][:, 0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(a1b[k], a1[k], rtol=0, atol=1e-12)
    assert plant._fwd._cache_size() == compiled


def test_delay_is_continuous_in_tau(setup):
    m, lay, plant, U = setup
    lg = simulate_log(PEND, U, DT)
    w = _windows(lg, U, plant)
    taus = np.array([1.0, 1.25, 1.5, 1.75, 2.0]) * DT
    ys = np.stack([_pred(plant, _theta(lay, actuator_delay=t), w)[0] for t in taus])
    # a fractional delay interpolates between the neighbouring whole-step delays (monotone, no jumps)
    d = np.abs(np.diff(ys, axis=0)).max(axis=(1, 2, 3))
    assert np.all(d > 0) and d.max() < 3 * d.min()


def test_sensor_bias_shifts_measured_qpos(setup):
    m, lay, plant, U = setup
    b = 0.05
    lg = simulate_log(PEND, U, DT, fields={"dof_frictionloss": [TINY_FRICTION]})
    lg_meas = dict(lg, qpos=lg["qpos"] + b)  # the encoder reads q + b
    w = _windows(lg_meas, U, plant)
    ys, aux = _pred(plant, _theta(lay, sensor_bias=b), w)
    assert np.max(np.abs(ys - w.y)) < 1e-8  # prediction compared as q + b, started from q_log - b
    np.testing.assert_allclose(aux["qpos"], w.y[..., :1] - b, atol=1e-8)


def test_external_disturbance_pulse(setup):
    m, lay, plant, U = setup
    s = lay.slices["external_disturbance"]
    th = lay.neutral.copy()
    th[s.start:s.start + 3] = [1.5, 1.1, 0.04]  # amplitude N·m, centre s, width s
    fn = lambda t, q, v: np.array([1.5 * np.exp(-0.5 * ((t - 1.1) / 0.04) ** 2)])
    lg = simulate_log(PEND, U, DT, qfrc_fn=fn, fields={"dof_frictionloss": [TINY_FRICTION]})
    w = _windows(lg, U, plant, starts=(0, 90, 100))
    ys, _ = _pred(plant, th, w)
    ys0, _ = _pred(plant, lay.neutral, w)
    assert np.max(np.abs(ys0 - w.y)) > 1e-2
    assert np.max(np.abs(ys - w.y)) < 1e-8


def test_backlash_neutral_and_active(setup):
    m, lay, plant, U = setup
    lg = simulate_log(PEND, U, DT)
    w = _windows(lg, U, plant)
    s = lay.slices["backlash"]
    th = lay.neutral.copy()
    ys0, _ = _pred(plant, th, w)
    th[s.start] = 0.05  # gap [rad]
    ys1, _ = _pred(plant, th, w)
    th[s.start + 1] = lay.lo[s.start + 1]  # a very light rotor crosses the gap almost at once
    ys2, _ = _pred(plant, th, w)
    e1, e2 = np.abs(ys1 - ys0).max(), np.abs(ys2 - ys0).max()
    assert e1 > 1e-3 and e2 < e1
    # with the gap shut the rotor is not simulated at all: any rotor inertia gives the nominal
    # predictions bit for bit (what lets fit.rotor_gap_pairs skip that column's finite difference)
    for J in (lay.lo[s.start + 1], lay.hi[s.start + 1]):
        th = lay.neutral.copy()
        th[s.start + 1] = J
        np.testing.assert_array_equal(_pred(plant, th, w)[0], ys0)


def test_backlash_reproduces_the_plant_rotor(setup):
    """The play model (coupling rule, impacts, replayed start state) against the benchmark plant,
    where the gear play is a real rotor dof behind a stiff tendon limit in MuJoCo C: at the plant's
    own gap and rotor inertia the window error drops well below the nominal one and below the best
    look-alike (the rotor as plain armature), and it is smallest at the true gap."""
    from ddc.gap import plant as P

    m, lay, plant, _ = setup
    gap = 0.05
    quiet = P.PlantConfig(qpos_noise=0.0, qvel_noise=0.0, encoder_counts=0, slide_resolution=0.0,
                          free_pos_noise=0.0, free_rot_noise=0.0)
    pl = P.Plant(PEND, [{"name": "backlash", "joint": "hinge", "gap": gap}], quiet)
    N = 700
    u = P.multisine(np.random.default_rng(0), N, DT, [-1.5], [1.5])
    lg = pl.run(N, [0.0], [0.0], u_ff=u).log
    J = pl.pm.rotors[0]["rotor_inertia"]
    s, sa = lay.slices["backlash"], lay.slices["armature"]
    assert lay.lo[s.start + 1] < J < lay.hi[s.start + 1]
    y = np.concatenate([lg["qpos"], lg["qvel"]], 1)
    w = make_windows(lg["qpos"], lg["qvel"], lg["ctrl"], lg["time"], y, np.ones_like(y),
                     np.arange(110, N - W - 2, 15), W, plant.Ph, plant.Hb)

    def err(**kw):
        th = lay.neutral.copy()
        for k, v in kw.items():
            th[{"gap": s.start, "J": s.start + 1, "arm": sa.start}[k]] = v
        ys, _ = plant.predict(th, w)
        return float(np.sqrt(np.mean((ys - w.y)[..., 1] ** 2)))  # velocity RMS [rad/s]

    e_nom, e_true, e_arm = err(), err(gap=gap, J=J), err(arm=J)
    assert e_true < 0.6 * e_nom and e_true < 0.7 * e_arm, (e_true, e_nom, e_arm)
    assert e_true < min(err(gap=gap / 2, J=J), err(gap=2 * gap, J=J))


def test_layout_priors_contain_neutral(setup):
    m, lay, plant, U = setup
    for e in EFFECT_NAMES:
        s = lay.slices[e]
        if e in ("actuator_saturation", "external_disturbance", "backlash"):
            continue  # neutral is +inf force / unused pulse slots / gap 0 at the box edge
        assert np.all(lay.lo[s] <= lay.neutral[s] + 1e-12) and np.all(lay.neutral[s] <= lay.hi[s] + 1e-12), e


@pytest.mark.parametrize("xml, base", [("spot.xml", "trunk"), ("rc_car.xml", None)])
def test_payload_candidates_include_the_floating_base(xml, base):
    """A payload on a legged robot or a car sits on its floating base: with more than six massive
    bodies the candidates are the free-floating bases first, then the leaves of the chains."""
    m = mujoco.MjModel.from_xml_path(str(asset(xml)))
    nv, nu = m.nv, m.nu
    scales = {"tau": np.ones(nv), "vel": np.ones(nv), "Mdiag": np.ones(nv), "fmax": np.ones(nu), "dt": 0.01}
    lay = build_layout(m, scales, [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)])
    targets = [n.split("[")[1].rstrip("]") for n in lay.names if n.startswith("body_mass[")]
    free_roots = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, m.nbody)
                  if m.body_parentid[b] == 0 and m.body_jntnum[b] > 0
                  and m.jnt_type[m.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_FREE]
    assert free_roots and free_roots[0] == targets[0], (targets, free_roots)
    if base:
        assert targets[0] == base
    assert len(targets) <= 6


def test_coulomb_prior_reaches_the_peak_force_and_starts_at_the_rms():
    """Coulomb friction can exceed the RMS force on a joint (the benchmark draws up to 0.2 of the
    joint's force scale; cartpole-3-009 drew 2.1x the logged RMS): the box ends at the peak
    (never below the RMS), while the start grid stays at fractions of the RMS."""
    from ddc.gap.fit import initial_points

    m = mujoco.MjModel.from_xml_path(PEND)
    base = {"tau": np.array([2.0]), "vel": np.array([2.0]), "Mdiag": np.array([0.1]), "fmax": np.array([2.0]),
            "dt": DT}
    s = slice(None)
    for peak, hi in ((None, 2.0), (5.0, 5.0), (1.0, 2.0)):
        sc = dict(base) if peak is None else dict(base, tau_peak=np.array([peak]))
        lay = build_layout(m, sc, ["hinge"])
        s = lay.slices["joint_coulomb_friction"]
        assert lay.hi[s] == pytest.approx([hi]), peak
        idx = lay.indices("joint_coulomb_friction")
        pts = initial_points(lay, "joint_coulomb_friction", idx, sc)
        vals = sorted(float(lay.lo[idx][0] + p[0] * (lay.hi[idx][0] - lay.lo[idx][0])) for p in pts)
        assert vals == pytest.approx([0.0, 0.1, 0.4, 1.0, 2.0], abs=1e-9), peak


def test_saturation_starts_include_one_motor_at_a_time():
    """A limit on one of several motors: a common start grid saturates every motor alike, and the
    gradient of a limit that is never reached is zero, so each motor also gets its own grid."""
    from ddc.gap.fit import initial_points

    m = mujoco.MjModel.from_xml_path(str(asset("planar_arm_2.xml")))
    nv, nu = m.nv, m.nu
    assert nu == 2
    sc = {"tau": np.ones(nv), "vel": np.ones(nv), "Mdiag": np.ones(nv), "fmax": np.full(nu, 2.0), "dt": 0.01}
    lay = build_layout(m, sc, [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)])
    idx = lay.indices("actuator_saturation")
    pts = np.array(initial_points(lay, "actuator_saturation", idx, sc))
    assert np.allclose(pts[0], 1.0)  # neutral: no limit (the top of the box)
    common = [p for p in pts[1:] if p[0] == p[1]]
    single = [tuple(p) for p in pts[1:] if p[0] != p[1]]
    assert len(common) == 4
    assert sorted(single) == sorted([(f, 1.0) for f in (0.6, 0.35, 0.1)] + [(1.0, f) for f in (0.6, 0.35, 0.1)])


def test_pulse_box_covers_pushes_on_unactuated_floating_base_dofs():
    # a free base's horizontal dofs have no actuator and almost no gravity load: the force scale
    # alone (1e-3 here) boxed a car's 10 N pushes to a fraction of a newton (rc_car-7-018)
    m = mujoco.MjModel.from_xml_path(str(asset("rc_car.xml")))
    nv = m.nv
    tau = np.full(nv, 1e-3)
    Md = np.full(nv, 2.0)
    vel = np.full(nv, 1.0)
    scales = {"tau": tau, "vel": vel, "Mdiag": Md, "fmax": np.ones(m.nu), "dt": 0.01, "contacts": True,
              "events": [(6.0, 6.6)]}
    lay = build_layout(m, scales, [])
    s = lay.slices["external_disturbance"]
    lo, hi = lay.lo[s.start:s.start + nv], lay.hi[s.start:s.start + nv]
    np.testing.assert_allclose(hi, 20 * 2.0 * 1.0 / 0.1)  # 20 x Mdiag·vel / 0.1 s = 400 N
    np.testing.assert_allclose(lo, -hi)
    assert lay.lo[s.start + nv] <= 6.3 <= lay.hi[s.start + nv]  # the centre may sit anywhere in the event
    # where the force scale is larger it still sets the box
    lay2 = build_layout(m, {**scales, "tau": np.full(nv, 50.0)}, [])
    np.testing.assert_allclose(lay2.hi[s.start:s.start + nv], 20 * 50.0)


def test_backlash_scan_opens_one_gap_at_a_time():
    """The backlash cost is piecewise constant in a gap (a window's impact changes branch at a
    jump), so the descent cannot move a gap: ``backlash_scan`` adds one actuator's gap at a time,
    the others closed, on a dense grid at each scan rotor; off (0), the starts are the grid's."""
    from ddc.gap.fit import BACKLASH_SCAN_ROTORS, initial_points

    m = mujoco.MjModel.from_xml_path(str(asset("planar_arm_2.xml")))
    nv, nu = m.nv, m.nu
    sc = {"tau": np.ones(nv), "vel": np.ones(nv), "Mdiag": np.ones(nv), "fmax": np.full(nu, 2.0), "dt": 0.01}
    lay = build_layout(m, sc, [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)])
    idx = lay.indices("backlash")
    assert len(idx) == 2 * nu
    base = np.array(initial_points(lay, "backlash", idx, sc))
    k = 7
    pts = np.array(initial_points(lay, "backlash", idx, sc, backlash_scan=k))
    assert np.array_equal(pts[:len(base)], base)  # the grid comes first, unchanged
    scan = pts[len(base):]
    assert len(scan) == nu * len(BACKLASH_SCAN_ROTORS) * k
    gaps, rotors = scan[:, :nu], scan[:, nu:]
    assert np.all(np.sum(gaps > 0, axis=1) == 1)  # exactly one gap open
    for a in range(nu):
        mine = gaps[gaps[:, a] > 0]
        assert sorted(set(np.round(mine[:, a], 12))) == pytest.approx(np.linspace(0.6 / k, 0.6, k))
    assert np.all(rotors[:, :1] == rotors)  # both rotors alike, at the scan's values
    assert sorted(set(rotors[:, 0])) == pytest.approx(sorted(BACKLASH_SCAN_ROTORS))
    # other effects ignore the argument
    idx_s = lay.indices("actuator_saturation")
    assert np.array_equal(np.array(initial_points(lay, "actuator_saturation", idx_s, sc, backlash_scan=k)),
                          np.array(initial_points(lay, "actuator_saturation", idx_s, sc)))


def test_backlash_scan_is_capped_for_many_actuators():
    """Beyond two actuators the scan thins out per actuator, so that a quadruped's twelve motors
    get no more scan starts than the two-link arm (``3 · 2 · backlash_scan``)."""
    from ddc.gap.fit import BACKLASH_SCAN_ROTORS, initial_points

    class Lay:  # the few layout fields initial_points reads, for n actuators
        def __init__(self, n):
            self.lo, self.hi, self.neutral = np.zeros(2 * n), np.ones(2 * n), np.zeros(2 * n)

    for n, k in ((1, 30), (2, 30), (3, 20), (12, 5), (100, 1)):
        idx = np.arange(2 * n)
        base = initial_points(Lay(n), "backlash", idx, {})
        pts = initial_points(Lay(n), "backlash", idx, {}, backlash_scan=30)
        assert len(pts) - len(base) == n * len(BACKLASH_SCAN_ROTORS) * k, n


def test_force_free_actuators_carry_no_gain_limit_or_offset(tmp_path):
    """Spot's command-filter pseudo-actuators (gain 0, no bias term: they only integrate their input
    into ``act``) produce no force. A gain, a force limit or an offset on one changes no prediction,
    so the fits leave those entries out rather than spend a finite difference on a zero column at
    every Jacobian; the motor's entries stay and do change the predictions."""
    from pathlib import Path

    from ddc.gap.diagnose import _free_idx

    motor = '<motor name="motor" joint="hinge" gear="1"/>'
    xml = Path(PEND).read_text().replace(motor, motor + '\n    <general name="cmd" joint="hinge" dyntype="integrator" '
                                                        'gainprm="0" biastype="none"/>')
    path = tmp_path / "pendulum_cmd.xml"
    path.write_text(xml)
    m = mujoco.MjModel.from_xml_path(str(path))
    assert m.nu == 2 and m.na == 1
    scales = {"tau": np.array([2.0]), "vel": np.array([2.0]), "Mdiag": np.array([0.1]), "fmax": np.array([2.0, 2.0]),
              "dt": DT, "contacts": False, "events": []}
    lay = build_layout(m, scales, ["hinge"])
    assert lay.sizes["act_live"] == [True, False] and lay.sizes["act_fixed"] == [True, False]
    for eff in ("actuator_gain", "actuator_saturation", "actuator_bias"):
        assert list(_free_idx(lay, eff)) == [lay.slices[eff].start], eff  # the motor's entry alone
        assert lay.applicable[eff][0]
    plant = get_plant(m, lay, DT, W, [0], [0])
    U = np.concatenate([excitation(T, DT, 1, 1.5, seed=5), excitation(T, DT, 1, 1.0, seed=6)], 1)
    lg = simulate_log(str(path), U, DT, fields={"dof_frictionloss": [TINY_FRICTION]})
    w = _windows(lg, U, plant)
    ys0, _ = _pred(plant, lay.neutral, w)
    assert np.max(np.abs(ys0 - w.y)) < 1e-8  # the window simulator carries the pseudo-actuator's act
    th = lay.neutral.copy()
    for eff, v in (("actuator_gain", 2.5), ("actuator_saturation", 0.1), ("actuator_bias", 0.9)):
        th[lay.slices[eff].start + 1] = v  # the pseudo-actuator's entries, far from neutral
    np.testing.assert_array_equal(_pred(plant, th, w)[0], ys0)
    for eff, v in (("actuator_gain", 1.5), ("actuator_saturation", 0.1), ("actuator_bias", 0.5)):
        th = lay.neutral.copy()
        th[lay.slices[eff].start] = v  # the motor's
        assert np.max(np.abs(_pred(plant, th, w)[0] - ys0)) > 1e-3, eff
