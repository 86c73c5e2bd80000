"""The pure decision rules of ``ddc.gap.decide.decide`` (and the drift test of ``ddc.gap.stability``)
on hand-built candidate entries.

Held-out window errors are built so that each rule's statistic sits on a known side of its
threshold; no model is fitted, so every branch is checked in milliseconds.
"""
import dataclasses
import math

import mujoco
import numpy as np
import pytest

from ddc.gap.decide import decide, far_bound, residual_ratio
from ddc.gap.diagnose import DiagnoseConfig
from ddc.gap.stability import drifts, numerics_drift_hint, param_joints, whitened

FLOOR = 1.0
N = 20  # held-out windows: 2^-20 is far below any alpha, so a window-wise improvement is significant
E0 = np.full(N, 400.0) * np.linspace(0.8, 1.2, N)  # nominal errors: 400 noise floors


def entry(effect, e_after, params=None, sd=None, n_params=1, e0=E0):
    e_after = np.asarray(e_after, float)
    gap0, gap1 = float(np.mean(e0)), float(e_after.mean())
    params = params if params is not None else {f"{effect}[j]": 0.5}
    return {"effect": effect, "status": "fitted", "effects": effect.split("+"), "n_params": n_params,
            "params": params, "params_sd": sd if sd is not None else {k: 0.01 for k in params},
            "gap_before": gap0, "gap_after": gap1, "shrink": 1 - gap1 / gap0,
            "score": 1 - gap1 / gap0 - 0.005 * n_params, "_e": e_after}


BOX = {"armature[j]": (0.0, 1.0, 0.0), "joint_viscous_damping[j]": (0.0, 1.0, 0.0)}


def run(singles, pairs=(), cfg=DiagnoseConfig(), box=BOX):
    return decide(list(singles), list(pairs), None, E0, None, FLOOR, float(E0.mean()), cfg, box)


def test_residual_ratio_is_a_median_over_the_floor():
    e = np.array([1.0, 2.0, 3.0, 1000.0])  # one diverging window does not move it
    assert residual_ratio(e, 0.5) == pytest.approx(5.0)
    assert residual_ratio(np.zeros(0), 1.0) == math.inf


def test_far_bound_only_counts_the_edge_away_from_neutral():
    box = {"a[x]": (0.0, 1.0, 0.0), "g[x]": (0.3, 3.0, 1.0), "s[x]": (0.05, 1.0, math.inf)}
    r = {"params": {"a[x]": 0.99, "g[x]": 0.3, "s[x]": 1.0}, "params_sd": {"a[x]": 0.1, "g[x]": 0.1, "s[x]": 0.1}}
    # armature-like at its top (neutral at the bottom): far; gain at 0.3 (0.26 of the box below
    # neutral 1): far; saturation at its top (neutral +inf sits there): not far
    assert far_bound(r, box, 0.02) == ["a[x]", "g[x]"]
    assert far_bound(r, box, 0.005) == ["g[x]"]  # 0.99 is 0.01 of the box from the edge
    r["params"]["a[x]"] = 0.0  # at the neutral edge: that is "no effect", not a stretched one
    r["params"]["s[x]"] = 0.05  # saturation at 5 % of the force range: far
    assert far_bound(r, box, 0.02) == ["g[x]", "s[x]"]
    r["params_sd"]["g[x]"] = math.inf  # a parameter without effect on the predictions says nothing
    assert far_bound(r, box, 0.02) == ["s[x]"]


def test_adequate_answer_is_named_even_at_its_bound():
    good = entry("armature", np.full(N, 1.2), {"armature[j]": 1.0})
    dec = run([good])
    assert dec["best_effect"] == "armature" and "partial" not in dec["reason"]
    assert good["residual_ratio"] == pytest.approx(1.2) and good["at_far_bound"] == ["armature[j]"]


def test_stretched_inadequate_answer_is_unexplained():
    # removes 95 % of the gap but leaves 20 noise floors with its parameter at the top of its box
    look = entry("armature", np.full(N, 20.0), {"armature[j]": 0.995})
    dec = run([look])
    assert dec["best_effect"] == "unexplained" and dec["verdict"] == "unexplained"
    assert "stretched" in dec["reason"] and "armature[j]" in dec["reason"]
    assert dec["partial"] is None  # the stretched rule keeps no partial candidate
    # the same fit well inside its box, between the adequacy (5) and inadequacy (10) ratios, is a
    # partial answer, named with a caution
    part = entry("armature", np.full(N, 8.0), {"armature[j]": 0.5})
    dec = run([part], cfg=DiagnoseConfig(inadequate_ratio=10.0))
    assert dec["best_effect"] == "armature" and "partial" in dec["reason"] and dec["partial"] is None
    # and looser thresholds accept the stretched one
    dec = run([entry("armature", np.full(N, 20.0), {"armature[j]": 0.995})],
              cfg=DiagnoseConfig(adequacy_ratio=25.0, inadequate_ratio=25.0))
    assert dec["best_effect"] == "armature"


def test_adequacy_fallback_names_the_best_adequate_candidate():
    # spot-39-012's shape: the top score leaves 11.5 noise floors, a candidate with more parameters
    # (so a lower score) explains the held-out windows down to 0.4 floors
    def cands():
        top = entry("joint_coulomb_friction", np.full(N, 11.5), {"joint_coulomb_friction[j]": 0.5}, n_params=1)
        good = entry("com_offset", np.full(N, 0.4), {f"com_offset[b.{i}]": 0.01 for i in range(12)}, n_params=12)
        worse = entry("armature", np.full(N, 3.0), {"armature[j]": 0.5}, n_params=13)
        return top, good, worse

    top, good, worse = cands()
    assert top["score"] > good["score"] > worse["score"]
    dec = run([top, good, worse], cfg=DiagnoseConfig(adequacy_fallback=False))  # the rule before
    assert dec["best_effect"] == "unexplained" and dec["partial"]["effect"] == "joint_coulomb_friction"
    assert dec["adequacy_fallback"] is None
    top, good, worse = cands()
    dec = run([top, good, worse])  # on by default
    # the best-scored adequate one, not merely any adequate one; the passed-over candidate is kept
    assert dec["best_effect"] == "com_offset" and dec["best"] is good and dec["partial"] is None
    assert dec["adequacy_fallback"]["effect"] == "joint_coulomb_friction"
    assert dec["adequacy_fallback"]["residual_ratio"] == pytest.approx(11.5)
    assert "adequacy fallback" in dec["reason"] and "11.5x" in dec["reason"]
    assert dec["ranked"][0] is good  # ranking[0] is the named answer
    # the better-scored of two candidates is not adequate either: the next adequate one is named
    top, _, worse = cands()
    good = entry("com_offset", np.full(N, 6.0), {f"com_offset[b.{i}]": 0.01 for i in range(12)}, n_params=12)
    dec = run([top, good, worse])
    assert dec["best_effect"] == "armature" and dec["adequacy_fallback"]["effect"] == "joint_coulomb_friction"
    top, _, _ = cands()
    dec = run([top])
    assert dec["best_effect"] == "unexplained" and dec["adequacy_fallback"] is None
    # an adequate top is never passed over
    top, good, worse = cands()
    top["_e"] = np.full(N, 2.0)
    dec = run([top, good, worse])
    assert dec["best_effect"] == "joint_coulomb_friction" and dec["adequacy_fallback"] is None
    # a fallback answer that drifts is "unexplained" like any other
    top, good, worse = cands()
    good["stability"] = _record([0.1], [0.3], [0.01], [0.01])
    dec = run([top, good, worse])
    assert dec["best"] is good and dec["best_effect"] == "unexplained" and "differs between" in dec["reason"]


def test_gross_residual_is_unexplained_wherever_the_fit_lies():
    # well inside its box, 98.6 % shrink, but 5.5 noise floors left: a part of the gap, not its law
    r = entry("armature", np.full(N, 5.5), {"armature[j]": 0.5})
    dec = run([r])
    assert r["significant"] and not r["at_far_bound"]
    assert dec["best_effect"] == "unexplained" and "not its law" in dec["reason"]
    assert dec["partial"]["effect"] == "armature" and dec["partial"]["residual_ratio"] == pytest.approx(5.5)
    assert dec["partial"]["shrink"] == pytest.approx(r["shrink"]) and dec["alternatives"] == []
    # below the threshold it is named, without a caution
    dec = run([entry("armature", np.full(N, 4.5), {"armature[j]": 0.5})])
    assert dec["best_effect"] == "armature" and "partial" not in dec["reason"] and dec["partial"] is None
    # a larger inadequate_ratio opens a band where it is named with the partial caution
    cfg10 = DiagnoseConfig(inadequate_ratio=10.0)
    dec = run([entry("armature", np.full(N, 9.5), {"armature[j]": 0.5})], cfg=cfg10)
    assert dec["best_effect"] == "armature" and "partial" in dec["reason"] and dec["partial"] is None
    assert run([entry("armature", np.full(N, 10.5), {"armature[j]": 0.5})], cfg=cfg10)["best_effect"] == "unexplained"
    # the switch
    dec = run([entry("armature", np.full(N, 10.5), {"armature[j]": 0.5})], cfg=DiagnoseConfig(inadequate_ratio=0.0))
    assert dec["best_effect"] == "armature" and "partial" in dec["reason"]
    # a pair is judged the same way
    a = entry("armature", np.full(N, 60.0))
    pair = entry("armature+joint_viscous_damping", np.full(N, 30.0), n_params=2)
    pair["p_value_vs_best_member"] = 2.0 ** -N
    pair["_better_shrink"], pair["_better"] = a["shrink"], "armature"
    dec = run([a], [pair])
    assert pair["significant"] and dec["best_effect"] == "unexplained"
    assert dec["partial"]["effect"] == "armature+joint_viscous_damping"


def test_a_clean_push_needs_less_shrink():
    """A push whose gap is only ~14 noise floors cannot reach 90 % shrink against the noise; when its
    pulses leave every held-out window below 10 floors, 80 % is enough. Pulses that stand in for a
    persistent effect leave a gross window and still need 90 %."""
    e0 = np.ones(N)
    e0[[3, 9]] = 130.0  # the push lives in two windows: the mean gap is 14 floors
    gap0 = float(e0.mean())

    def push(e_after):
        r = entry("external_disturbance", e_after, {"external_disturbance[pulse0.hinge]": 1.0}, n_params=3, e0=e0)
        r["p_value"] = 1e-12  # its own F-test
        return r

    def go(r, cfg=DiagnoseConfig()):
        return decide([r], [], None, e0, None, FLOOR, gap0, cfg, {})

    clean = np.full(N, 1.0)
    clean[[3, 9]] = 9.0
    r = push(clean)
    assert 0.8 < r["shrink"] < 0.9
    assert go(r)["best_effect"] == "external_disturbance" and r["significant"]
    assert go(push(clean), DiagnoseConfig(disturbance_clean_shrink=0.95))["best_effect"] != "external_disturbance"
    assert go(push(clean), DiagnoseConfig(localized_ratio=0.0))["best_effect"] != "external_disturbance"
    # the same shrink with one window left gross is not enough
    gross = np.full(N, 1.0)
    gross[3], gross[9] = 12.0, 10.0
    r = push(gross)
    assert 0.8 < r["shrink"] < 0.9 and np.max(gross) > 10
    assert go(r)["best_effect"] != "external_disturbance" and not r["significant"]


def test_pair_wins_by_cutting_the_residual_of_its_better_member():
    a = entry("armature", np.full(N, 9.0))  # 98 % shrink, 9 floors left
    b = entry("joint_viscous_damping", np.full(N, 300.0))
    pair = entry("armature+joint_viscous_damping", np.full(N, 1.1), n_params=2)
    pair["p_value_vs_best_member"] = 2.0 ** -N  # better than the member in every window
    pair["_better_shrink"], pair["_better"] = a["shrink"], "armature"
    assert pair["shrink"] - a["shrink"] < DiagnoseConfig().min_pair_gain  # the shrink rule alone rejects it
    dec = run([a, b], [pair])
    assert pair["significant"] and pair["residual_gain_vs_best_member"] == pytest.approx(1 - 1.1 / 9.0)
    assert dec["best_effect"] == "armature+joint_viscous_damping"
    # without the residual rule the pair does not add enough
    for r in (a, b, pair):
        r.pop("significant", None)
    dec = run([a, b], [pair], cfg=DiagnoseConfig(min_pair_residual_gain=2.0, inadequate_ratio=10.0))
    assert not pair["significant"] and dec["best_effect"] == "armature"


def _record(slow, fast, sd_slow, sd_fast):
    slow, fast = np.asarray(slow, float), np.asarray(fast, float)
    z = np.abs(slow - fast) / np.hypot(sd_slow, sd_fast)
    return {"names": [f"p{i}" for i in range(len(slow))], "slow": slow.tolist(), "fast": fast.tolist(),
            "sd_slow": list(sd_slow), "sd_fast": list(sd_fast), "z": z.tolist(), "rel": [0.0] * len(slow)}


def test_drift_is_judged_on_the_whitened_norm():
    cfg = DiagnoseConfig()
    # the carrying parameter agrees (10 ± 0.1 on both halves); a minor one is at neutral on one
    # half and 0.3 (2.1 sd) on the other: the old per-parameter rule fired (rel 2), the norm does not
    minor = _record([10.0, 0.0], [10.05, 0.3], [0.1, 0.1], [0.1, 0.1])
    w = whitened(minor)
    assert w["dof"] == 2 and w["rel"] < 0.05 and not drifts(minor, cfg)
    # the carrying parameter itself moves 10 -> 14 at 0.5 sd per half: chi2 = 32, rel 0.33
    drift = _record([10.0], [14.0], [0.5], [0.5])
    w = whitened(drift)
    assert w["chi2"] == pytest.approx(32.0) and w["rel"] == pytest.approx(4 / 12) and drifts(drift, cfg)
    assert not drifts(drift, DiagnoseConfig(stability_alpha=0.0))  # the switch
    assert not drifts(drift, DiagnoseConfig(stability_rel=0.5))
    # a big relative change that the data cannot resolve is no drift
    assert not drifts(_record([1.0], [2.0], [2.0], [2.0]), cfg)
    # deviations are taken from neutral (a gain of 1 is "no effect")
    g = _record([1.5], [1.6], [0.01], [0.01])
    gbox = {"p0": (0.0, 10.0, 1.0)}
    assert whitened(g, gbox)["rel"] == pytest.approx(0.1 / 0.55) and not drifts(g, cfg, gbox)
    # records written before the sds were stored fall back on z = |slow - fast| / s
    old = {k: v for k, v in drift.items() if k not in ("sd_slow", "sd_fast")}
    assert whitened(old)["chi2"] == pytest.approx(32.0)


def test_a_drift_in_a_parameter_on_a_numerically_blurred_joint_gets_a_hint():
    """rc_car-34-005 at 60 s: the drive gain is fitted right, but the steering servos' gains, which
    absorb the 5 ms step's error, differ between the speed halves. The note points at the step;
    it stays silent when the dominant parameter acts elsewhere, when no coordinate is flagged,
    and when nothing drifts."""
    cfg = DiagnoseConfig()
    names = ["actuator_gain[drive]", "actuator_gain[servo]"]
    joints_of = {"actuator_gain[drive]": ["spin"], "actuator_gain[servo]": ["steer"]}

    def cand(slow, fast):
        st = dict(_record(slow, fast, [0.06, 0.005], [0.07, 0.003]), names=names, drift=True)
        return {"effect": "actuator_gain", "params": dict(zip(names, fast)), "stability": st}

    servo = cand([1.27, 0.971], [1.27, 0.954])  # the servo's gain moves by 2.9 sd, the drive's not at all
    hint = numerics_drift_hint(servo, cfg, None, ["qpos:steer_other", "qpos:steer"], joints_of)
    assert "actuator_gain[servo]" in hint and "qpos:steer" in hint and "qpos:steer_other" not in hint
    assert "numerics_correct=True" in hint
    assert numerics_drift_hint(servo, cfg, None, ["qvel:spin"], joints_of) is None
    assert numerics_drift_hint(servo, cfg, None, [], joints_of) is None
    drive = cand([0.9, 0.96], [1.4, 0.96])  # the drive's gain drifts, the servo's agrees
    assert numerics_drift_hint(drive, cfg, None, ["qpos:steer"], joints_of) is None
    assert "spin" in numerics_drift_hint(drive, cfg, None, ["qvel:spin"], joints_of)
    servo["stability"]["drift"] = False
    assert numerics_drift_hint(servo, cfg, None, ["qpos:steer"], joints_of) is None
    assert numerics_drift_hint(None, cfg, None, ["qpos:steer"], joints_of) is None


def test_param_joints_follows_joint_and_actuator_targets():
    m = mujoco.MjModel.from_xml_string("""<mujoco><worldbody><body name="pole"><joint name="hinge"/>
      <geom size="0.1" mass="1"/></body></worldbody>
      <actuator><motor name="motor" joint="hinge"/><motor joint="hinge"/></actuator></mujoco>""")
    assert param_joints(m, ["joint_viscous_damping[hinge]", "actuator_gain[motor]", "backlash[motor.gap]",
                            "body_mass[pole]", "com_offset[pole.x]", "ground_friction[scale]", "actuator_delay",
                            "actuator_bias[actuator1]"]) == {
        "joint_viscous_damping[hinge]": ["hinge"], "actuator_gain[motor]": ["hinge"],
        "backlash[motor.gap]": ["hinge"], "body_mass[pole]": [], "com_offset[pole.x]": [],
        "ground_friction[scale]": [], "actuator_delay": [],
        # an unnamed actuator by the layout's name for it, as the position split maps it
        "actuator_bias[actuator1]": ["hinge"]}


def test_drift_decides_by_default_and_cautions_on_request():
    r = entry("joint_viscous_damping", np.full(N, 1.0), {"joint_viscous_damping[j]": 0.2})
    r["stability"] = _record([0.1], [0.3], [0.01], [0.01])
    assert run([r])["best_effect"] == "unexplained"
    dec = run([r], cfg=DiagnoseConfig(stability_decides=False))
    assert dec["best_effect"] == "joint_viscous_damping" and "caution" in dec["reason"]


def test_a_drifting_pair_is_unexplained_unless_pairs_are_exempt():
    a = entry("actuator_bias", E0 * 0.6)
    b = entry("joint_viscous_damping", E0 * 0.7)
    pair = entry("actuator_bias+joint_viscous_damping", np.full(N, 1.0), {"actuator_bias[j]": 0.5,
                                                                          "joint_viscous_damping[j]": 0.2}, n_params=2)
    pair["p_value_vs_best_member"], pair["_better_shrink"], pair["_better"] = 1e-6, a["shrink"], "actuator_bias"
    assert run([a, b], [pair])["best_effect"] == "actuator_bias+joint_viscous_damping"
    pair["stability"] = _record([0.5, 0.1], [0.5, 0.3], [0.01, 0.01], [0.01, 0.01])
    dec = run([a, b], [pair])
    assert dec["best_effect"] == "unexplained" and "differs between the slow and the fast" in dec["reason"]
    assert pair["stability"]["drift"]
    dec = run([a, b], [pair], cfg=DiagnoseConfig(stability_pairs=False))
    assert dec["best_effect"] == "actuator_bias+joint_viscous_damping" and not pair["stability"]["drift"]


def test_drift_ignores_parameters_at_a_box_edge():
    # a parameter without effect slams from one edge of its box to the other between the halves,
    # with the tiny one-sided sd a Gauss-Newton fit reports at an active bound; the carrying
    # parameter agrees. Without the edge rule this is a 10^4-sd "drift".
    st = _record([-0.05, -0.0752], [0.05, -0.0753], [1e-5, 0.0013], [2e-6, 0.0019])
    assert drifts(st, DiagnoseConfig())  # no box known: the edge parameter decides
    box = {"p0": (-0.05, 0.05, 0.0), "p1": (-0.2, 0.2, 0.0)}
    w = whitened(st, box)
    assert w["dof"] == 1 and w["chi2"] < 1 and not drifts(st, DiagnoseConfig(), box)
    # the carrying parameter moving is still seen
    st2 = dict(st, slow=[-0.05, -0.10], fast=[0.05, -0.05])
    assert drifts(st2, DiagnoseConfig(), box)


def test_a_well_determined_value_near_the_edge_of_a_wide_box_still_counts():
    # arm-20-015 (benchmark seed 20): quadratic drag fitted as viscous damping on two joints. The
    # carrying joint's damping is 0.0117 on the slow half and 0.0330 on the fast one (3.4 sd apart);
    # its box [-0.01, 1.60] is so wide that 0.0117 lies 1.3 % of it from the lower edge, yet 4.7 of
    # its own sds away. The box rule alone left it out and judged the drift on the minor joint.
    st = _record([0.011747, -0.000747], [0.032953, 0.0000591], [0.004573, 0.000775], [0.004286, 0.000521])
    box = {"p0": (-0.01, 1.6046, 0.0), "p1": (-0.01, 0.2160, 0.0)}
    before = DiagnoseConfig(stability_edge_sd=0.0)
    assert whitened(st, box, 0.02)["dof"] == 1 and not drifts(st, before, box)
    w = whitened(st, box, 0.02, 2.0)
    assert w["dof"] == 2 and w["dominant"] == 0 and w["p"] < 0.05 and drifts(st, DiagnoseConfig(), box)
    # the same values 1.5 of their sds from the edge are still at it (the sd is one-sided there)
    st_edge = _record([-0.01 + 1.5 * 0.004573, -0.000747], [0.032953, 0.0000591],
                      [0.004573, 0.000775], [0.004286, 0.000521])
    assert whitened(st_edge, box, 0.02, 2.0)["dof"] == 1


def test_saturation_drift_is_measured_from_the_top_of_its_box():
    # a saturation's neutral is +inf (stored as a huge finite force): deviations are taken from the
    # box's top, else any two limits would look alike next to 1e10
    st = _record([4.0], [7.0], [0.1], [0.1])
    box = {"p0": (1.0, 10.0, 1e10)}
    w = whitened(st, box)
    assert w["rel"] == pytest.approx(3.0 / 4.5) and drifts(st, DiagnoseConfig(), box)


def test_a_diverged_candidate_ranks_last_and_is_not_significant():
    good = entry("armature", np.full(N, 1.0))
    bad = entry("joint_viscous_damping", np.full(N, np.nan))
    bad["shrink"] = bad["score"] = None  # how a NaN gap comes back from diagnosis.json
    dec = run([bad, good])
    assert dec["best_effect"] == "armature" and dec["ranked"][-1] is bad and not bad["significant"]


def _few_window_case(k=5, gross=200.0):
    """Nominal errors at the noise floor except ``k`` gross windows (a saturation reached k times)."""
    e0 = np.ones(N)
    e0[[2, 7, 11, 15, 18][:k]] = gross
    return e0


def test_localized_evidence_names_an_effect_the_family_test_cannot_reach():
    e0 = _few_window_case()
    fix = e0.copy()
    fix[e0 > 1] = 1.5  # explains every gross window down to the noise, leaves the rest alone
    half = e0.copy()
    half[e0 > 1] = 100.0  # removes half of each: 50 % shrink, but still gross
    cands = lambda: [entry("actuator_saturation", fix, e0=e0), entry("armature", half, e0=e0)]  # noqa: E731

    def go(cfg=DiagnoseConfig(), c=None):
        c = c or cands()
        return decide(c, [], None, e0, None, FLOOR, float(e0.mean()), cfg, BOX), c

    dec, c = go()
    # 5 informative windows: the sign-flip p cannot go below 2^-5, so nothing passes alpha = 0.01
    assert c[0]["p_adjusted"] >= 2.0 ** -5 > DiagnoseConfig().alpha
    assert dec["best_effect"] == "actuator_saturation" and c[0]["evidence"] == "localized"
    assert "localized evidence" in dec["reason"] and c[0]["localized"]["k"] == 5
    assert dec["ranked"][0] is c[0] and not c[1]["significant"]
    # the switch: the gap (50 floors) is then unexplained
    assert go(DiagnoseConfig(localized_ratio=0.0))[0]["best_effect"] == "unexplained"
    # a candidate that fixes the gross windows but breaks a quiet one is not accepted
    broken = fix.copy()
    broken[0] = 15.0
    dec, c = go(c=[entry("actuator_saturation", broken, e0=e0), entry("armature", half, e0=e0)])
    assert dec["best_effect"] == "unexplained" and "evidence" not in c[0]
    # two effects that both explain the gross windows: those windows do not single one out
    fix2 = np.where(e0 > 1, 2.5, 1.0)
    dec, c = go(c=[entry("actuator_saturation", fix, e0=e0), entry("armature", fix2, e0=e0)])
    assert dec["best_effect"] == "unexplained" and "do not single one out" in dec["reason"]
    assert not any("evidence" in r for r in c)
    # one that fixes them but triples the error of every quiet window (still below 10 floors)
    # makes the quiet windows worse: not accepted, though it improves the sum of log ratios
    worse = np.where(e0 > 1, 1.5, 3.0)
    dec, c = go(c=[entry("actuator_saturation", worse, e0=e0), entry("armature", half, e0=e0)])
    assert c[0]["shrink"] > 0.9  # the gross windows dominate the gap
    assert dec["best_effect"] == "unexplained" and "evidence" not in c[0]
    # quiet windows that move by noise only (some up, some down) do not count against it
    jitter = np.where(e0 > 1, 1.5, np.exp(0.2 * (-1.0) ** np.arange(N)))
    dec, c = go(c=[entry("actuator_saturation", jitter, e0=e0), entry("armature", half, e0=e0)])
    assert dec["best_effect"] == "actuator_saturation" and c[0]["localized"]["p_quiet_worse"] >= 0.05
    # one gross window (one drift event of a car, rc_car-3-019) is evidence too: the sign-flip p
    # over all windows stays near 1/2 whatever happens there, so the gross window and the quiet
    # ones are judged apart; a wild competitor (+-5 in log ratio per window) does not pass
    e1 = _few_window_case(k=1)
    f1 = e1 * np.exp(0.1 * (-1.0) ** np.arange(N))  # quiet windows: noise, no net change
    f1[e1 > 1] = 1.5
    wild = e1 * np.exp(5.0 * (-1.0) ** np.arange(N))

    def one(cfg):
        c = [entry("actuator_saturation", f1, e0=e1), entry("armature", wild, e0=e1)]
        return decide(c, [], None, e1, None, FLOOR, float(e1.mean()), cfg, BOX), c

    dec, c = one(DiagnoseConfig())
    assert c[0]["p_adjusted"] > DiagnoseConfig().alpha
    assert dec["best_effect"] == "actuator_saturation" and c[0]["evidence"] == "localized"
    assert c[0]["localized"]["k"] == 1
    dec, c = one(DiagnoseConfig(localized_min_windows=2))  # the previous rule's count
    assert dec["best_effect"] == "none" and "evidence" not in c[0]


def test_localized_evidence_never_overrides_the_family_test():
    # a significant candidate (every window improved) wins by the family test as before
    good = entry("armature", np.full(N, 1.0))
    dec = run([good])
    assert dec["best_effect"] == "armature" and good["evidence"] == "family" and "localized" not in good


def test_alternatives_list_what_the_heldout_windows_cannot_separate():
    rng = np.random.default_rng(0)
    e_a = np.full(N, 1.0) * np.exp(0.05 * rng.standard_normal(N))
    alias = entry("body_mass", e_a * np.exp(0.05 * rng.standard_normal(N)))  # the same fit, other noise
    worse = entry("armature", np.full(N, 3.0))  # 99 % shrink too, but the answer beats it in every window
    a = entry("actuator_gain", e_a)
    a["score"] = max(alias["score"], worse["score"]) + 0.01  # the answer: the best score
    dec = run([a, alias, worse])
    assert dec["best_effect"] == "actuator_gain"
    assert [x["effect"] for x in dec["alternatives"]] == ["body_mass"]
    assert dec["alternatives"][0]["p_best_better"] >= 0.05 and "tell it apart from body_mass" in dec["reason"]
    # nothing named, nothing listed
    assert run([entry("armature", E0 * 0.999)])["alternatives"] == []


def test_position_split_weights_the_joints_that_carry_the_effect_and_splits_by_signed_mean():
    from types import SimpleNamespace

    import mujoco

    from ddc.gap.stability import position_weights, window_positions

    mj = mujoco.MjModel.from_xml_string("""<mujoco><worldbody><body><joint name="j0"/><geom size=".1"/>
      <body><joint name="j1"/><geom size=".1"/></body></body></worldbody>
      <actuator><motor name="m1" joint="j1"/><motor name="m0" joint="j0"/></actuator></mujoco>""")
    dims = ["qpos:j0", "qpos:j1", "qvel:j0", "qvel:j1"]
    lay = SimpleNamespace(slices={"actuator_bias": slice(0, 2), "joint_viscous_damping": slice(2, 4)},
                          index={"actuator_bias": ["m1", "m0"], "joint_viscous_damping": ["j0", "j1"]},
                          neutral=np.zeros(4))
    theta = np.array([0.5, 0.01, 0.0, 0.2])
    bias = SimpleNamespace(name="actuator_bias", effects=("actuator_bias",), idx=np.array([0, 1]), theta=theta,
                           sd=np.array([0.1, 0.1]))
    # actuators map to their transmission joints: m1 (z = 5) acts on j1, m0 (z = 0.1) on j0
    w = position_weights(lay, bias, dims, mj)
    assert w["qpos:j1"] == pytest.approx(25.0 / 25.01) and w["qpos:j0"] == pytest.approx(0.01 / 25.01)
    damp = SimpleNamespace(name="joint_viscous_damping", effects=("joint_viscous_damping",), idx=np.array([2, 3]),
                           theta=theta, sd=np.array([0.1, 0.1]))
    assert position_weights(lay, damp, dims, mj) == {"qpos:j1": 1.0}  # j0's damping sits at neutral
    assert position_weights(lay, SimpleNamespace(**{**vars(bias), "name": "body_mass", "effects": ("body_mass",)}),
                            dims, mj) == {}
    # a pair: its members' parameters together (z^2 25 + 0.01 on the bias, 4 on j1's damping)
    pair = SimpleNamespace(name="actuator_bias+joint_viscous_damping", effects=("actuator_bias", "joint_viscous_damping"),
                           idx=np.array([0, 1, 2, 3]), theta=theta, sd=np.array([0.1, 0.1, 0.1, 0.1]))
    wp = position_weights(lay, pair, dims, mj)
    assert wp["qpos:j1"] == pytest.approx(29.0 / 29.01) and wp["qpos:j0"] == pytest.approx(0.01 / 29.01)
    # an unnamed actuator goes by the layout's name for it, "actuator<i>"
    mj2 = mujoco.MjModel.from_xml_string("""<mujoco><worldbody><body><joint name="j0"/><geom size=".1"/>
      </body></worldbody><actuator><motor joint="j0"/></actuator></mujoco>""")
    lay2 = SimpleNamespace(slices={"actuator_bias": slice(0, 1)}, index={"actuator_bias": ["actuator0"]},
                           neutral=np.zeros(1))
    one = SimpleNamespace(name="actuator_bias", effects=("actuator_bias",), idx=np.array([0]), theta=np.array([0.3]),
                          sd=np.array([0.1]))
    assert position_weights(lay2, one, dims, mj2) == {"qpos:j0": 1.0}
    # signed window means, so that a joint held at -1 and one held at +1 fall on opposite sides
    y = np.zeros((4, 5, 4))
    y[:, :, 1] = np.array([-1.0, -0.5, 0.5, 1.0])[:, None]
    mask = np.ones_like(y)
    mask[3, 2:, 1] = 0.0
    y[3, 2:, 1] = 99.0  # masked steps do not count
    pos = window_positions(y, mask, dims, np.array([1.0, 2.0, 1.0, 1.0]), {"qpos:j1": 1.0})
    np.testing.assert_allclose(pos, [-0.5, -0.25, 0.25, 0.5])


def test_stability_split_follows_the_dofs_that_carry_a_per_dof_effect():
    """A per-dof effect splits the windows by the speed of its own dofs (weights: squared whitened
    deviations from neutral), not by the speed of whatever joint moves most."""
    from types import SimpleNamespace

    from ddc.gap.stability import stability_weights, window_speeds

    dims = ["qpos:hinge", "qpos:slider", "qvel:hinge", "qvel:slider"]
    lay = SimpleNamespace(slices={"joint_viscous_damping": slice(3, 5), "body_mass": slice(0, 1)},
                          index={"joint_viscous_damping": ["hinge", "slider"], "body_mass": ["pole"]},
                          neutral=np.zeros(5))
    theta = np.array([0.0, 0.0, 0.0, 0.01, 3.0])
    fr = SimpleNamespace(name="joint_viscous_damping", effects=("joint_viscous_damping",), idx=np.array([3, 4]),
                         theta=theta, sd=np.array([0.1, 0.3]))
    w = stability_weights(lay, fr, dims)
    assert w["qvel:slider"] == pytest.approx(100.0 / (100.0 + 0.01))  # z^2: 100 vs 0.01
    assert sum(w.values()) == pytest.approx(1.0)
    # an sd that could not be estimated leaves its dof out; an effect of another kind has no weights
    assert set(stability_weights(lay, SimpleNamespace(**{**vars(fr), "sd": np.array([0.1, np.nan])}), dims)) == {
        "qvel:hinge"}
    assert stability_weights(lay, SimpleNamespace(**{**vars(fr), "name": "body_mass", "effects": ("body_mass",),
                                                     "idx": np.array([0])}), dims) == {}
    # a pair splits by its per-dof member's dofs; the body mass (z = 20) has no speed channel
    theta_p = theta.copy()
    theta_p[0] = 2.0
    pair = SimpleNamespace(name="body_mass+joint_viscous_damping", effects=("body_mass", "joint_viscous_damping"),
                           idx=np.array([0, 3, 4]), theta=theta_p, sd=np.array([0.1, 0.1, 0.3]))
    assert stability_weights(lay, pair, dims) == pytest.approx(w)
    assert stability_weights(lay, SimpleNamespace(**{**vars(pair), "effects": ("body_mass", "com_offset")}), dims) == {}
    # windows where the hinge swings fast and the slider crawls, and the other way round
    rng = np.random.default_rng(0)
    n, T = 6, 10
    y = np.zeros((n, T, 4))
    hinge = np.array([5.0, 4.0, 3.0, 0.5, 0.4, 0.3])
    slider = np.array([0.1, 0.2, 0.3, 1.0, 2.0, 2.5])
    y[:, :, 2] = hinge[:, None] * rng.choice([-1.0, 1.0], (n, T))
    y[:, :, 3] = slider[:, None] * rng.choice([-1.0, 1.0], (n, T))
    mask = np.ones_like(y)
    sig = np.ones(4)
    plain = window_speeds(y, mask, dims, sig)
    np.testing.assert_allclose(plain, np.sqrt((hinge ** 2 + slider ** 2) / 2))
    np.testing.assert_allclose(window_speeds(y, mask, dims, sig, {"qvel:slider": 1.0}), slider)
    assert list(np.argsort(plain)[:3]) == [3, 4, 5]  # the hinge decides the plain split ...
    assert list(np.argsort(window_speeds(y, mask, dims, sig, w))[:3]) == [0, 1, 2]  # ... the slider this one


def _diluted_case(seed=0, n=40, D=25, gap_dim=5.0):
    """Held-out per-coordinate errors ``[n, D]``: chi2-like noise at a floor of 1 per coordinate,
    coordinate 0 at ``gap_dim`` floors (the effect), summed: (D - 1 + gap_dim) / D floors."""
    rng = np.random.default_rng(seed)
    noise = lambda: rng.chisquare(8, size=(n, D)) / 8  # noqa: E731  (mean 1, a window's mean of samples)
    ed0 = noise()
    ed0[:, 0] *= gap_dim
    return ed0, noise


def _focus_entry(effect, ed, ed0, n_params=1):
    r = entry(effect, ed.mean(1), n_params=n_params, e0=ed0.mean(1))
    r["_ed"] = ed
    return r


# the level the focused test was designed for (the default), at the family gain floor it was designed
# with (1.0; 0.5 since the nineteenth seed would let the family route name the diluted cases itself)
FOCUS = DiagnoseConfig(focus_alpha=0.005, min_gain_floor=1.0)


def _focus(ed0, train_gap):
    from ddc.gap.decide import focus_weights

    D = ed0.shape[1]
    fl = np.ones(D)
    return {"ed0": ed0, "count": np.ones_like(ed0), "floor_dims": fl, "dims": [f"d{i}" for i in range(D)],
            "u": focus_weights(train_gap, fl, FOCUS.focus_min_ratio)}


def test_focus_weights_and_errors():
    from ddc.gap.decide import focus_weights, focused_errors

    u = focus_weights([5.0, 2.0, 1.0, np.nan], [1.0, 1.0, 0.5, 1.0], 2.0)
    # (5 - 2) / 1, (2 - 2) / 1 = 0, (2 - 2) / 0.5 = 0, NaN -> 0
    np.testing.assert_allclose(u, [3.0, 0.0, 0.0, 0.0])
    ed = np.array([[4.0, np.nan, 1.0, 1.0], [2.0, 1.0, 1.0, 1.0]])
    # a NaN in an unweighted coordinate does not propagate; counts weigh the coordinates
    np.testing.assert_allclose(focused_errors(ed, u), [4.0, 2.0])
    e = focused_errors(np.array([[4.0, 2.0, 0, 0]]), [1.0, 1.0, 0, 0], count=np.array([[3.0, 1.0, 1, 1]]))
    np.testing.assert_allclose(e, [(4 * 3 + 2 * 1) / 4.0])


def test_focused_test_names_an_effect_diluted_over_many_coordinates():
    ed0, noise = _diluted_case()
    fix = noise()  # coordinate 0 back to the noise, the others a fresh draw of it
    null = noise()
    null[:, 0] = ed0[:, 0] * np.exp(0.05 * (-1.0) ** np.arange(len(ed0)))  # changes nothing
    train_gap = np.r_[5.0, np.ones(24)]

    def go(train=train_gap, cfg=FOCUS):
        c = [_focus_entry("actuator_gain", fix, ed0), _focus_entry("armature", null, ed0)]
        e0 = ed0.mean(1)
        return decide(c, [], None, e0, None, FLOOR, float(e0.mean()), cfg, BOX, _focus(ed0, train)), c

    dec, c = go()
    # summed over 25 coordinates the gain is ~0.16 floors: the family route cannot name it
    assert c[0]["gap_before"] - c[0]["gap_after"] < DiagnoseConfig().min_gain_floor * FLOOR
    assert dec["best_effect"] == "actuator_gain" and c[0]["evidence"] == "focused"
    assert c[0]["focus"]["p_adjusted"] < FOCUS.focus_alpha and c[0]["focus"]["shrink"] > 0.7
    assert dec["focus"]["dims"] == ["d0"] and "focused test" in dec["reason"] and "d0" in dec["reason"]
    assert not c[1]["significant"] and dec["ranked"][0] is c[0]
    # the coordinates come from the training split: no training gap, no focused test
    dec, c = go(train=np.ones(25))
    assert dec["best_effect"] == "none" and dec["focus"]["dims"] == [] and "evidence" not in c[0]
    # on by default at the level it was designed for; focus_alpha = 0 switches it off
    assert DiagnoseConfig().focus_alpha == FOCUS.focus_alpha
    dec, c = go(cfg=dataclasses.replace(DiagnoseConfig(), min_gain_floor=FOCUS.min_gain_floor))
    assert dec["best_effect"] == "actuator_gain" and c[0]["evidence"] == "focused"
    dec, c = go(cfg=dataclasses.replace(FOCUS, focus_alpha=0.0))
    assert dec["best_effect"] == "none" and dec["focus"] is None
    # without focus inputs (a diagnosis written before they were stored) nothing changes either
    c = [_focus_entry("actuator_gain", fix, ed0)]
    e0 = ed0.mean(1)
    assert decide(c, [], None, e0, None, FLOOR, float(e0.mean()), FOCUS, BOX)["best_effect"] == "none"


def test_focused_test_keeps_its_error_rate_on_noise():
    # the training split points at coordinate 0, but the held-out windows hold noise only and the
    # candidates are fresh noise: the focused route may name something at most ~focus_alpha of the time
    named = 0
    for s in range(200):
        rng = np.random.default_rng(100 + s)
        ed0 = rng.chisquare(8, size=(30, 25)) / 8
        c = [_focus_entry(f"e{k}", rng.chisquare(8, size=(30, 25)) / 8, ed0) for k in range(4)]
        e0 = ed0.mean(1)
        dec = decide(c, [], None, e0, None, FLOOR, float(e0.mean()), FOCUS, {},
                     _focus(ed0, np.r_[4.0, 3.5, np.ones(23)]))
        named += dec["best_effect"] != "none"
    assert named <= 3  # expected ~0.005 * 200 = 1 (exact sign-flip test, family-wise)


def test_focused_answer_is_judged_on_its_focused_residual():
    # the effect removes part of the focused gap only: 30 floors -> 12 there, so the answer is a
    # part of the gap, not its law (the scalar residual ratio, ~1.5, would have let it pass)
    ed0, noise = _diluted_case(gap_dim=30.0)
    part = noise()
    part[:, 0] *= 12.0
    c = [_focus_entry("actuator_gain", part, ed0)]
    e0 = ed0.mean(1)
    dec = decide(c, [], None, e0, None, FLOOR, float(e0.mean()), FOCUS, BOX,
                 _focus(ed0, np.r_[30.0, np.ones(24)]))
    assert c[0]["evidence"] == "focused" and c[0]["residual_ratio"] < 5 < c[0]["focus"]["residual_ratio"]
    assert dec["best_effect"] == "unexplained" and dec["partial"]["effect"] == "actuator_gain"


def test_complexity_penalty_counts_only_the_parameters_that_change_the_predictions():
    # a pole COM offset (6 parameters over cart and pole, 4 with a zero Jacobian column: the cart
    # only translates, the pole's offset along its hinge axis does nothing) against a 2-parameter
    # sensor bias that explains less of the held-out gap (cartpole-16-000: 99.1 % against 97.5 %)
    e0 = E0 / 4  # 100 noise floors: both answers end within the adequacy ratio (0.9 and 2.5 floors)
    inert = [f"com_offset[{a}] has no effect on the predictions (not identifiable)"
             for a in ("cart.x", "cart.y", "cart.z", "pole.y")]

    def com(**kw):
        r = entry("com_offset", e0 * (1 - 0.991), n_params=6, e0=e0)
        r.update(kw)
        return r

    def go(c, cfg=DiagnoseConfig()):
        bias = entry("sensor_bias", e0 * (1 - 0.975), n_params=2, e0=e0)
        return decide([c, bias], [], None, e0, None, FLOOR, float(e0.mean()), cfg, BOX)

    for c in (com(n_effective=2), com(warnings=inert)):  # stored count, or read from the fit's warnings
        assert go(c)["best_effect"] == "com_offset"
        assert c["score"] == pytest.approx(0.991 - 0.005 * 2)
    # the rule before: 0.991 - 6 x 0.005 < 0.975 - 2 x 0.005
    assert go(com(n_effective=2), DiagnoseConfig(complexity_effective=False))["best_effect"] == "sensor_bias"
    # an all-effective COM offset is charged its six parameters either way
    assert go(com(n_effective=6))["best_effect"] == "sensor_bias"


def test_stability_record_of_a_parameter_without_effect_has_z_zero_and_no_warning(monkeypatch):
    """A parameter with no effect on the halves' windows gets an sd of float max from the fit;
    its drift z is 0 (no evidence either way), computed without an overflow warning (rc_car-40-004
    printed one per such record), and the parameters with an effect keep
    z = |Δ_slow − Δ_fast| / sqrt(sd_slow² + sd_fast²)."""
    import warnings
    from types import SimpleNamespace

    from ddc.gap import stability as S

    big = np.finfo(float).max
    halves = {0: ([0.20, 0.0], [0.03, big]), 1: ([0.26, 0.0], [0.04, big])}  # slow, fast: theta, sd

    def fake_fit(plant, lay, name, effects, idx, windows, *a, **k):
        # the windows' speeds rise with their index (y below), so the slow half holds window 0
        th, sd = halves[0 if 0 in windows else 1]
        return SimpleNamespace(theta=np.array(th), sd=np.array(sd))

    monkeypatch.setattr(S, "fit_candidate", fake_fit)
    lay = SimpleNamespace(names=["a", "b"], neutral=np.zeros(2), slices={}, index={})
    fr = SimpleNamespace(name="actuator_gain", effects=("actuator_gain",), idx=np.array([0, 1]),
                         theta=np.array([0.23, 0.0]), sd=np.array([0.02, big]), s=0)
    n = 6
    w = SimpleNamespace(y=np.arange(n * 3 * 2, dtype=float).reshape(n, 3, 2), mask=np.ones((n, 3, 2)), n=n,
                        take=lambda sel: sel)
    ds = SimpleNamespace(dims=["qpos:j", "qvel:j"], sig=np.ones(2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = S.regime_stability(None, lay, fr, w, ds, None, 0.0, 0)
    assert rec["z"][1] == 0.0
    assert rec["z"][0] == pytest.approx(0.06 / 0.05)
    assert rec["slow"] == [0.20, 0.0] and rec["fast"] == [0.26, 0.0]
