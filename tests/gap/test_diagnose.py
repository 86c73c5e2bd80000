"""End to end: "none" on gap-free data, the right effect in the library, "unexplained" outside it, a push,
and the ``ddc gap diagnose`` command writing diagnosis.json + report.html."""
import importlib
import json

import mujoco
import numpy as np
import pytest

from ddc._paths import asset
from ddc.gap import DiagnoseConfig, diagnose
from ddc.gap.checkpoint import FitStore
from ddc.gap.logs import save_csv, save_npz
from ddc.gap.synth import excitation, simulate_log

PEND = str(asset("gap", "pendulum.xml"))
DT = 0.01
REQUIRED = ("best_effect", "ranking", "explainable_fraction", "where", "splits", "how_far", "blackbox", "notes",
            "config", "versions")


def _log(tmp_path, name, dur=20.0, seed=0, csv=False, qvel=True, **kw):
    T = int(dur / DT)
    U = excitation(T, DT, 1, 1.5, seed=seed + 20)
    lg = simulate_log(PEND, U, DT, qpos_noise=2e-4, qvel_noise=5e-3, seed=seed, **kw)
    if csv:
        return save_csv(tmp_path / f"{name}.csv", lg["time"], lg["qpos"], lg["ctrl"], ["hinge"], ["motor"],
                        qvel=lg["qvel"] if qvel else None)
    return save_npz(tmp_path / f"{name}.npz", lg["time"], lg["qpos"], lg["ctrl"], ["hinge"], ["motor"], qvel=lg["qvel"])


def _cfg(**kw):
    kw.setdefault("blackbox_steps", 300)
    return DiagnoseConfig(progress=False, gradient="fd", **kw)


FEW = ("joint_coulomb_friction", "joint_viscous_damping", "armature", "actuator_gain", "body_mass", "sensor_bias")


@pytest.mark.parametrize("effects", [FEW, pytest.param(None, marks=pytest.mark.slow, id="full_library")])
def test_none_on_gap_free_data(tmp_path, effects):
    kw = {"effects": effects} if effects else {}
    d = diagnose(PEND, [_log(tmp_path, "clean", dur=15.0, seed=1)], _cfg(**kw))
    assert d.best_effect == "none", d.summary()
    assert d.data["verdict"] == "none"
    assert not any(r.get("significant") for r in d.ranking if r.get("status") == "fitted")
    assert all(k in d.data for k in REQUIRED)
    hf = d.data["how_far"]
    assert hf["gap_before_over_floor"] < 3.0  # the nominal error is at the noise floor


@pytest.mark.parametrize("effect,fields,name,truth", [
    ("joint_coulomb_friction", {"dof_frictionloss": [0.2]}, "hinge", 0.2),
    pytest.param("joint_viscous_damping", {"dof_damping": [0.02 + 0.3]}, "hinge", 0.3, marks=pytest.mark.slow),
])
def test_in_library_effect_named(tmp_path, effect, fields, name, truth):
    effs = ("joint_coulomb_friction", "joint_viscous_damping", "armature", "actuator_gain", "body_mass",
            "actuator_bias")
    d = diagnose(PEND, [_log(tmp_path, "fx", seed=2, fields=fields)], _cfg(effects=effs))
    assert d.best_effect == effect, d.summary()
    top = d.ranking[0]
    assert top["effect"] == effect and top["significant"] and top["shrink"] > 0.8
    est = top["params"][f"{effect}[{name}]"]
    lo, hi = top["params_ci"][f"{effect}[{name}]"]
    assert abs(est - truth) < 0.05 * truth and lo <= truth <= hi, (est, lo, hi)
    assert d.data["how_far"]["best"]["shrink"] == top["shrink"]
    assert 0.0 <= d.explainable_fraction <= 1.0


def test_answer_does_not_depend_on_the_fit_thread_count(tmp_path):
    """fit_workers=1 and 3 (three fits at once on this 2-core box): the same ranking to the bit,
    and the same regime-stability refits (its two halves run in threads too)."""
    log = _log(tmp_path, "vd", dur=8.0, seed=4, fields={"dof_damping": [0.02 + 0.3]})
    effs = ("joint_viscous_damping", "armature", "actuator_gain")
    kw = dict(effects=effs, blackbox=False, numerics_refine=0)
    one, three = (diagnose(PEND, [log], _cfg(fit_workers=n, **kw)) for n in (1, 3))
    assert one.best_effect == three.best_effect == "joint_viscous_damping", one.summary()
    assert one.ranking[0]["stability"]["slow"] != one.ranking[0]["stability"]["fast"]  # two distinct refits
    keys = ("effect", "params", "params_ci", "gap_after", "shrink", "p_value", "stability")
    assert [{k: r.get(k) for k in keys} for r in one.ranking] == [{k: r.get(k) for k in keys} for r in three.ranking]
    with pytest.raises(ValueError, match="fit_workers"):
        DiagnoseConfig(fit_workers=-1)


def test_numerics_correction_takes_the_models_own_step_out_of_the_gap(tmp_path, monkeypatch):
    """The 'real' system is the nominal pendulum itself at an eighth of a coarse 10 ms step: every
    bit of the gap is the step's. Uncorrected it is many noise floors; with ``numerics_correct``
    the targets carry the step's first-order error and the gap is back at the floor."""
    m = mujoco.MjModel.from_xml_path(PEND)
    m.opt.timestep = DT
    T = int(10.0 / DT)
    lg = simulate_log(m, excitation(T, DT, 1, 1.5, seed=21), DT, substeps=8, qpos_noise=2e-4, qvel_noise=5e-3, seed=1)
    log = save_npz(tmp_path / "fine.npz", lg["time"], lg["qpos"], lg["ctrl"], ["hinge"], ["motor"], qvel=lg["qvel"])
    kw = dict(effects=("armature", "actuator_gain"), blackbox=False)
    D = importlib.import_module("ddc.gap.diagnose")
    real, seen = D.focus_inputs, []

    def spy(*a, **k):  # what the focused floor adds to the noise floor
        got = real(*a, **k)
        seen.append(got["floor_dims"] - np.asarray(a[2], float))
        return got

    monkeypatch.setattr(D, "focus_inputs", spy)
    off, on = (diagnose(m, [log], _cfg(numerics_correct=c, **kw)) for c in (False, True))
    # the focused test's floor adds the step's error only where the targets still carry it
    assert len(seen) == 2 and seen[0].max() > 0 and not np.any(seen[1])
    assert off.data["config"]["numerics_correct"] is False and on.data["config"]["numerics_correct"] is True
    g_off, g_on = (d.data["how_far"]["gap_before_over_floor"] for d in (off, on))
    assert g_off > 5.0 and g_on < 2.0, (g_off, g_on)
    assert on.best_effect == "none", on.summary()
    assert any("taken out of the fitted and scored targets" in n for n in on.data["notes"])
    # the step's error itself is reported the same way either way
    assert on.data["where"]["numerics"]["over_noise_floor"]["qpos:hinge"] > 5.0
    with pytest.raises(ValueError, match="numerics_correct needs numerics_refine"):
        DiagnoseConfig(numerics_correct=True, numerics_refine=0)


def test_sim_substeps_simulates_at_a_finer_step_and_leaves_the_callers_model_alone(tmp_path):
    """The same 'real' pendulum at an eighth of a coarse 10 ms step: simulated at the model's step
    the gap is many noise floors (the previous test); at ``sim_substeps=8`` the diagnosis runs the
    plant's own step, so the gap is back at the floor and nothing is named. The caller's MjModel
    keeps its step."""
    m = mujoco.MjModel.from_xml_path(PEND)
    m.opt.timestep = DT
    T = int(10.0 / DT)
    lg = simulate_log(m, excitation(T, DT, 1, 1.5, seed=21), DT, substeps=8, qpos_noise=2e-4, qvel_noise=5e-3, seed=1)
    log = save_npz(tmp_path / "fine.npz", lg["time"], lg["qpos"], lg["ctrl"], ["hinge"], ["motor"], qvel=lg["qvel"])
    d = diagnose(m, [log], _cfg(effects=("armature", "actuator_gain"), blackbox=False, sim_substeps=8))
    assert m.opt.timestep == DT
    assert d.data["where"]["numerics"]["timestep"] == pytest.approx(DT / 8)
    assert d.data["how_far"]["gap_before_over_floor"] < 2.0, d.summary()
    assert d.best_effect == "none", d.summary()
    assert any("timestep / 8" in n for n in d.data["notes"])
    for bad in (0, 1.5):
        with pytest.raises(ValueError, match="sim_substeps"):
            DiagnoseConfig(sim_substeps=bad)


def _strip(o):
    """The diagnosis without what legitimately differs between runs: wall times and the notes."""
    if isinstance(o, dict):
        return {k: _strip(v) for k, v in o.items() if k not in ("time_s", "timing", "notes")}
    if isinstance(o, list):
        return [_strip(v) for v in o]
    return o


def test_interrupted_diagnosis_resumes_to_the_same_answer(tmp_path, monkeypatch):
    log = _log(tmp_path, "vd", dur=8.0, seed=4, fields={"dof_damping": [0.02 + 0.3]})
    kw = dict(effects=("joint_viscous_damping", "armature", "actuator_gain"), blackbox=False, numerics_refine=0,
              fit_workers=1)
    ref = diagnose(PEND, [log], _cfg(**kw))
    assert ref.best_effect == "joint_viscous_damping" and "stability" in ref.ranking[0]

    D = importlib.import_module("ddc.gap.diagnose")  # the module; ddc.gap.diagnose is also the function
    S = importlib.import_module("ddc.gap.stability")  # the regime-stability refits call it from there
    real = D.fit_candidate
    calls = []

    def fit_then_stop(*a, **k):  # the second fit is interrupted (Ctrl-C)
        calls.append(a[2])
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    ck = tmp_path / "out" / "fits_checkpoint.npz"
    monkeypatch.setattr(D, "fit_candidate", fit_then_stop)
    monkeypatch.setattr(S, "fit_candidate", fit_then_stop)
    with pytest.raises(KeyboardInterrupt):
        diagnose(PEND, [log], _cfg(**kw), checkpoint=ck)
    assert FitStore(ck, "any").items == {}  # a file with the first fit, whose fingerprint is not "any"

    calls.clear()
    spy = lambda *a, **k: calls.append(a[2]) or real(*a, **k)  # noqa: E731
    monkeypatch.setattr(D, "fit_candidate", spy)
    monkeypatch.setattr(S, "fit_candidate", spy)
    res = diagnose(PEND, [log], _cfg(**kw), checkpoint=ck)
    assert res.data["timing"]["fits_resumed"] == 1 and any("resumed from checkpoint" in n for n in res.data["notes"])
    assert calls[0] == "armature"  # the finished first fit (viscous damping) was read back, not refitted
    assert _strip(res.data) == _strip(ref.data)
    # everything is now stored: a rerun refits nothing and still gives the answer
    calls.clear()
    again = diagnose(PEND, [log], _cfg(**kw), checkpoint=ck)
    assert calls == [] and _strip(again.data) == _strip(ref.data)
    assert again.data["timing"]["fits_resumed"] == 3 + 2 + 2  # three singles, two halves per stability split
    # the same file as another machine's image would write it (other JAX): read only with the opt-in
    from ddc import nn
    from ddc.gap.checkpoint import fingerprint_of

    meta = nn.load_metadata(ck)
    meta["parts"]["versions"]["jax"] = "0.0.1-elsewhere"
    nn.save(ck, dict(nn.load(ck)), metadata=meta | {"fingerprint": fingerprint_of(meta["parts"])})
    calls.clear()
    other = diagnose(PEND, [log], _cfg(**kw), checkpoint=ck, resume_any_version=True)
    assert calls == [] and _strip(other.data) == _strip(ref.data)
    assert other.data["timing"]["fits_resumed_other_versions"] == 7
    assert any("jax 0.0.1-elsewhere in the checkpoint" in n for n in other.data["notes"]), other.data["notes"]


def test_map_threads_returns_every_item_and_raises_a_fits_error():
    from ddc.gap._threads import map_threads

    assert map_threads(lambda x: x * x, [3, 1, 2], 2) == {1: 1, 2: 4, 3: 9}
    assert map_threads(lambda x: x * x, [3, 1, 2], 1) == {1: 1, 2: 4, 3: 9}
    assert map_threads(lambda x: x * x, [3, 1, 2], 2, first_alone=False) == {1: 1, 2: 4, 3: 9}
    with pytest.raises(ZeroDivisionError):
        map_threads(lambda x: 1 / x, [1, 0, 2], 2)


@pytest.mark.slow
def test_unexplained_out_of_library(tmp_path):
    # cogging torque A sin(4 q): no library effect reproduces it, a black box does
    cog = lambda t, q, v: np.array([0.6 * np.sin(4 * q[0])])
    effs = ("joint_coulomb_friction", "joint_viscous_damping", "body_mass", "com_offset", "sensor_bias",
            "actuator_bias", "actuator_gain")
    d = diagnose(PEND, [_log(tmp_path, "cog", dur=30.0, seed=3, qfrc_fn=cog)], _cfg(effects=effs, blackbox_steps=800))
    assert d.best_effect == "unexplained", d.summary()
    assert d.data["blackbox"]["significant"] and d.data["blackbox"]["shrink"] > 0.5
    assert d.explainable_fraction >= d.data["blackbox"]["shrink"]
    # re-derived, the black box decides again; re-derived without it (an ablation), it takes no part
    from ddc.gap import redecide

    d.write(tmp_path / "d", html=False)
    assert "the black box explains" in redecide(tmp_path / "d")["decision"]["reason"]
    assert "black box" not in redecide(tmp_path / "d", blackbox=False)["decision"]["reason"]


@pytest.mark.parametrize("law", ["spring", "bias"])
def test_position_split_tells_a_spring_from_an_actuator_bias(tmp_path, law):
    # a weak spring about q0 = 2 rad is, over the pendulum's swing, mostly a constant torque: an
    # actuator bias explains 79 % of it, down to the noise (no adequacy flag), and the slow and
    # the fast windows fit the same offset. Only where the joint is tells them apart: the windows
    # of low and of high angle need different offsets. A true bias fits the same on both.
    from ddc.gap import redecide

    f = {"spring": lambda t, q, v: np.array([-0.005 * (q[0] - 2.0)]),
         "bias": lambda t, q, v: np.array([0.01])}[law]
    effs = ("actuator_bias", "joint_viscous_damping", "actuator_gain")
    d = diagnose(PEND, [_log(tmp_path, law, dur=20.0, seed=5, qfrc_fn=f)], _cfg(effects=effs, blackbox=False))
    bias = next(r for r in d.ranking if r["effect"] == "actuator_bias")
    assert bias["significant"] and not bias["stability"]["drift"], d.summary()  # the speed halves agree
    assert bias["stability_position"]["split"] == "position"
    assert bias["stability_position"]["split_weights"] == {"qpos:hinge": 1.0}
    d.write(tmp_path / "d", html=False)
    speed_only = redecide(tmp_path / "d", stability_position=False)
    assert speed_only["best_effect"] == "actuator_bias"
    if law == "spring":
        assert bias["stability_position"]["drift"] and d.best_effect == "unexplained", d.summary()
        assert "low- and the high-position half" in d.data["decision"]["reason"]
        assert redecide(tmp_path / "d")["best_effect"] == "unexplained"
    else:
        assert not bias["stability_position"]["drift"] and d.best_effect == "actuator_bias", d.summary()
        assert abs(bias["params"]["actuator_bias[motor]"] - 0.01) < 0.002


@pytest.mark.slow
def test_push_is_an_external_disturbance(tmp_path):
    push = lambda t, q, v: np.array([3.0 * np.exp(-0.5 * ((t - 7.3) / 0.03) ** 2)])
    effs = ("joint_coulomb_friction", "joint_viscous_damping", "actuator_gain", "external_disturbance")
    d = diagnose(PEND, [_log(tmp_path, "push", dur=30.0, seed=4, qfrc_fn=push)], _cfg(effects=effs))
    assert d.best_effect == "external_disturbance", d.summary()
    p = d.ranking[0]["params"]
    assert abs(p["external_disturbance[pulse0.t_center]"] - 7.3) < 0.02
    assert abs(p["external_disturbance[pulse0.hinge]"] - 3.0) < 0.3


@pytest.mark.slow
def test_saturation_acting_in_few_windows_is_named(tmp_path):
    # the motor clips at 0.6 N·m under a ±1.5 N·m multisine: only the windows with clipped peaks
    # differ (12 of 21 held out); the others carry no evidence either way. A window-level test
    # cannot go below 2^-k for k such windows: at 1.1 N·m only 2 held-out windows clip (p >= 1/4)
    effs = ("actuator_saturation", "actuator_gain", "body_mass", "joint_viscous_damping", "actuator_bias",
            "armature", "sensor_bias", "joint_coulomb_friction", "com_offset", "actuator_delay")
    T = int(20.0 / DT)
    U = excitation(T, DT, 1, 1.5, seed=27)
    lg = simulate_log(PEND, U, DT, qpos_noise=2e-4, qvel_noise=5e-3, seed=7,
                      fields={"actuator_forcerange": [[-0.6, 0.6]], "actuator_forcelimited": [1]})
    p = save_npz(tmp_path / "sat.npz", lg["time"], lg["qpos"], lg["ctrl"], ["hinge"], ["motor"], qvel=lg["qvel"])
    d = diagnose(PEND, [p], _cfg(effects=effs))
    assert d.best_effect == "actuator_saturation", d.summary()
    top = d.ranking[0]
    assert top["shrink"] > 0.8 and top["p_adjusted"] < 0.01
    assert abs(top["params"]["actuator_saturation[motor]"] - 0.6) < 0.03


@pytest.mark.slow
def test_stribeck_bursts_are_not_named_a_push(tmp_path):
    """Benchmark case pendulum-0-003: a stiction bump (not in the library) crosses the event
    threshold at two reversals; pulses fitted there explain 57 % of the held-out gap, not a
    push's whole gap, so external_disturbance must not be named (it was, before
    ``disturbance_min_shrink``)."""
    from ddc.gap import benchmark as B

    spec = [s for s in B.plan(["pendulum"], 20, 0) if s.case_id == "pendulum-0-003"][0]
    g = B.generate_case(spec, tmp_path)
    (tmp_path / "labels.json").write_text(json.dumps({spec.case_id: g.labels}))
    case = B.load_case(tmp_path / "cases" / spec.case_id)
    assert spec.kind == "not_in_library"
    ddir = tmp_path / "cases" / spec.case_id / "diagnosis"
    data = B.default_diagnose(case, ddir, {})
    dist = [r for r in data["ranking"] if r["effect"] == "external_disturbance"][0]
    assert dist.get("status") == "fitted" and 0.3 < dist["shrink"] < 0.9  # the situation the rule is for
    assert not dist["significant"] and data["best_effect"] != "external_disturbance"
    # the benchmark re-derives decisions from the written diagnoses: with the shrink rule off, the
    # bursts are named a push (as before the rule), and the re-scored prediction says so
    from ddc.gap import redecide

    assert redecide(ddir, disturbance_min_shrink=0.1)["best_effect"] == "external_disturbance"
    (tmp_path / "predictions").mkdir()
    (tmp_path / "predictions" / f"{spec.case_id}.json").write_text(json.dumps(B.to_prediction(data).to_dict()))
    r = B.run_benchmark(["pendulum"], 20, 0, tmp_path, duration=2.0, progress=False, redecide=True)
    assert r["n_predicted"] == 1
    pred = json.loads((tmp_path / "predictions" / f"{spec.case_id}.json").read_text())
    assert pred["raw_summary"]["best_effect"] == data["best_effect"] != "external_disturbance"
    assert r["false_attribution"]["not_in_library"] == {"n": 1, "rate": 0.0}


def test_cli_options_reach_the_config(tmp_path, monkeypatch):
    """The CLI's switches become DiagnoseConfig fields (the diagnosis itself is stubbed out)."""
    import importlib

    from ddc.gap.cli import main

    D = importlib.import_module("ddc.gap.diagnose")  # the module (ddc.gap.diagnose the attribute is the function)

    seen = []

    def stub(model, logs, cfg, **kw):
        seen.append(cfg)
        raise ValueError("stub")  # reported as a bad input: exit code 2, nothing written

    monkeypatch.setattr(D, "diagnose", stub)
    a = _log(tmp_path, "a", dur=2.0, seed=5)
    base = ["diagnose", "--model", PEND, "--log", str(a), "--out", str(tmp_path / "o"), "--quiet"]
    assert main(base) == 2
    assert main(base + ["--no-adequacy-fallback", "--numerics-correct", "--simex", "--shape-z", "0"]) == 2
    assert seen[0].adequacy_fallback and not seen[0].numerics_correct and not seen[0].simex
    assert not seen[1].adequacy_fallback and seen[1].numerics_correct and seen[1].simex
    assert seen[0].shape_z == 5.0 and seen[1].shape_z == 0.0


def test_cli_writes_json_and_html(tmp_path):
    from ddc.gap.cli import main

    a = _log(tmp_path, "a", dur=12.0, seed=5, fields={"dof_damping": [0.32]})
    b = _log(tmp_path, "b", dur=12.0, seed=6, csv=True, qvel=False, fields={"dof_damping": [0.32]})  # positions only
    out = tmp_path / "out"
    rc = main(["diagnose", "--model", PEND, "--log", str(a), "--log", str(b), "--effects", "joint_viscous_damping",
               "armature", "--out", str(out), "--no-blackbox", "--quiet", "--gradient", "fd"])
    assert rc == 0
    data = json.loads((out / "diagnosis.json").read_text())
    for k in ("best_effect", "ranking", "explainable_fraction", "where", "splits"):
        assert k in data
    for r in data["ranking"]:
        for k in ("effect", "params", "params_ci", "gap_before", "gap_after", "shrink"):
            assert k in r
    assert {"dims", "horizon_steps", "time", "regimes", "joints", "shape"} <= set(data["where"])
    # a true viscous damping: the hinge's implied force is linear in its speed, not quadratic, so the
    # shape check leaves the answer alone
    sh = data["where"]["shape"]["joints"]["hinge"]
    assert sh["z"]["linear"] < -5 and sh["z"]["quadratic"] > -3 and data["decision"]["shape"] is None
    assert len(data["logs"]) == 2 and {b["split"] for b in data["splits"]["blocks"]} == {"train", "heldout"}
    assert data["best_effect"] == "joint_viscous_damping"
    assert data["logs"][0]["velocity_filter"] is None
    vf = data["logs"][1]["velocity_filter"]  # the position-only log: the filter is recorded
    assert vf["method"] == "savitzky_golay" and vf["window"] == 9 and data["logs"][1]["qvel_estimated"]["hinge:0"]
    assert any("Savitzky-Golay" in n for n in data["notes"])
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "joint_viscous_damping" in html
    assert "timestep error / noise floor" in html and "law shape of the implied force" in html
    assert (out / "horizon.png").stat().st_size > 1000 and (out / "ranking.png").exists()
    # the per-window held-out errors reproduce the family-adjusted p-values of the decision
    from ddc.gap.fit import maxt_pvalues

    z = np.load(out / "heldout_errors.npz")
    fam = [r for r in data["ranking"] if r.get("status") == "fitted"]
    assert len(z["e_before"]) == data["splits"]["heldout_windows"]
    p_raw, p_adj = maxt_pvalues(z["e_before"], np.stack([z[f"e_after:{r['effect']}"] for r in fam]),
                                seed=data["config"]["seed"])
    np.testing.assert_allclose(p_adj, [r["p_adjusted"] for r in fam], rtol=1e-12)
    np.testing.assert_allclose(p_raw, [r["p_value"] for r in fam], rtol=1e-12)
    # per-coordinate errors: they weigh back to the per-window errors, and the per-coordinate floor
    # to the scalar one (equal sample counts per coordinate here)
    cnt = z["ed_count"]
    assert z["ed_before"].shape == cnt.shape == (len(z["e_before"]), len(data["where"]["dims"]))
    assert list(z["dims"]) == list(data["where"]["dims"])
    for k in ["before"] + [f"after:{r['effect']}" for r in fam]:
        e = z[f"e_{k}"]
        np.testing.assert_allclose((z[f"ed_{k}"] * cnt).sum(1) / cnt.sum(1), e, rtol=1e-10)
    np.testing.assert_allclose(z["floor_dims"].mean(), data["how_far"]["noise_floor"], rtol=1e-10)
    # the focused test's training-split gap per coordinate is stored with them, and the decision
    # records whether that test ran (here the family test names the effect, so it did not)
    assert z["train_gap_dims"].shape == z["floor_dims"].shape and np.all(z["train_gap_dims"] > 0)
    # the nominal model's own discretization error per coordinate, reported and stored
    assert z["numerics_dims"].shape == z["floor_dims"].shape and np.all(z["numerics_dims"] >= 0)
    num = data["where"]["numerics"]
    assert num["refine"] == 4 and list(num["per_dim"]) == list(z["dims"])
    np.testing.assert_allclose(list(num["per_dim"].values()), z["numerics_dims"], rtol=1e-12)
    # the command keeps its fits in DIR: run again it resumes them all; --fresh refits
    argv = ["diagnose", "--model", PEND, "--log", str(a), "--log", str(b), "--effects", "joint_viscous_damping",
            "armature", "--out", str(out), "--no-blackbox", "--quiet", "--gradient", "fd", "--no-html"]
    assert main(argv) == 0
    again = json.loads((out / "diagnosis.json").read_text())
    assert again["timing"]["fits_resumed"] >= 2 and again["ranking"][0]["params"] == data["ranking"][0]["params"]
    assert main(argv + ["--fresh"]) == 0
    assert json.loads((out / "diagnosis.json").read_text())["timing"]["fits_resumed"] == 0
    # --refine-starts reaches the config (3 by default); another value is another fingerprint: no resume
    assert data["config"]["refine_starts"] == 3 and data["config"]["backlash_scan"] == 30
    assert main(argv + ["--refine-starts", "1"]) == 0
    one = json.loads((out / "diagnosis.json").read_text())
    assert one["config"]["refine_starts"] == 1 and one["timing"]["fits_resumed"] == 0
    assert any("option refine_starts (3 in the checkpoint, 1 here)" in n for n in one["notes"]), one["notes"]
    # --resume-any-version reaches the store: that file, as another machine's image would write it, is read
    from ddc import nn
    from ddc.gap.checkpoint import CHECKPOINT_NAME, fingerprint_of

    ck = out / CHECKPOINT_NAME
    meta = nn.load_metadata(ck)
    meta["parts"]["versions"]["numpy"] = "0.0.1-elsewhere"
    nn.save(ck, dict(nn.load(ck)), metadata=meta | {"fingerprint": fingerprint_of(meta["parts"])})
    assert main(argv + ["--refine-starts", "1", "--resume-any-version"]) == 0
    other = json.loads((out / "diagnosis.json").read_text())
    assert other["timing"]["fits_resumed_other_versions"] >= 2 and other["ranking"] == one["ranking"]
    # --numerics-correct too (off by default; its own folder, as DIR is re-read below)
    assert data["config"]["numerics_correct"] is False
    nc_out = tmp_path / "nc"
    assert main([str(nc_out) if v == str(out) else v for v in argv] + ["--numerics-correct"]) == 0
    assert json.loads((nc_out / "diagnosis.json").read_text())["config"]["numerics_correct"] is True
    # --simex too (off by default): only with it does a fit take its noise draws and record them
    fitted = [r for r in data["ranking"] if r.get("fit")]
    assert data["config"]["simex"] is False and fitted and all(r["fit"]["simex"] is None for r in fitted)
    sx_out = tmp_path / "sx"
    assert main([str(sx_out) if v == str(out) else v for v in argv] + ["--simex"]) == 0
    sx = json.loads((sx_out / "diagnosis.json").read_text())
    sx_fitted = [r for r in sx["ranking"] if r.get("fit")]
    assert sx["config"]["simex"] is True and sx_fitted
    assert all(len(r["fit"]["simex"]["mc_sd"]) == len(r["params"]) for r in sx_fitted)
    # the focused test is on by default, and runs only where the answer would otherwise be "none"
    assert data["decision"]["focus"] is None and "0.005" in data["decision"]["rules"]["focused"]
    # and the decision itself is re-derived from those files without refitting
    from ddc.gap import redecide

    again = redecide(out)
    assert again["best_effect"] == data["best_effect"]
    assert [r["effect"] for r in again["ranking"]] == [r["effect"] for r in data["ranking"]]
    assert [r.get("p_adjusted") for r in again["ranking"]] == [r.get("p_adjusted") for r in data["ranking"]]
    # re-derived with the focused test off, the family test still names the effect first
    off = redecide(out, focus_alpha=0.0)
    assert off["best_effect"] == data["best_effect"] and off["decision"]["focus"] is None
    assert off["decision"]["rules"]["focused"] == "off"
    # alpha below 2^-n for any held-out count here: nothing can pass the family test
    strict = redecide(out, alpha=1e-9, localized_ratio=0.0)
    assert strict["best_effect"] in ("none", "unexplained") and not any(r.get("significant") for r in strict["ranking"])
    # the localized-evidence fallback then names the effect that brings every held-out window
    # within 10 noise floors (the nominal leaves thousands), and says so
    loc = redecide(out, alpha=1e-9)
    assert loc["best_effect"] == "joint_viscous_damping" and loc["ranking"][0]["evidence"] == "localized"
    assert "localized evidence" in loc["decision"]["reason"] and "localized" in loc["decision"]["rules"]
    # the named effect carries its regime-stability refits (stable here), and the rule reads them back
    st = data["ranking"][0]["stability"]
    assert st["split"] == "speed" and len(st["slow"]) == len(st["fast"]) == data["ranking"][0]["n_params"]
    flagged = redecide(out, stability_alpha=1.0, stability_rel=0.0)  # any difference drifts; drifts decide
    assert flagged["best_effect"] == "unexplained" and "slow and the fast half" in flagged["decision"]["reason"]
    warned = redecide(out, stability_alpha=1.0, stability_rel=0.0, stability_decides=False)  # only a caution
    assert warned["best_effect"] == data["best_effect"] and "caution" in warned["decision"]["reason"]
    assert warned["ranking"][0]["stability"]["drift"] and not data["ranking"][0]["stability"]["drift"]


def test_cli_reports_bad_option_values(tmp_path, capsys):
    from ddc.gap.cli import main

    a = _log(tmp_path, "a", dur=2.0, seed=5)
    rc = main(["diagnose", "--model", PEND, "--log", str(a), "--out", str(tmp_path / "o"), "--quiet",
               "--refine-starts", "0"])
    assert rc == 2 and "refine_starts=0" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    rc = main(["diagnose", "--model", PEND, "--log", str(a), "--out", str(tmp_path / "o"), "--quiet",
               "--backlash-scan", "-1"])
    assert rc == 2 and "backlash_scan=-1" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cli_reports_bad_log(tmp_path, capsys):
    from ddc.gap.cli import main

    p = tmp_path / "bad.csv"
    p.write_text("time,qpos:nope,ctrl:motor\n" + "".join(f"{0.01 * i},0,0\n" for i in range(20)))
    rc = main(["diagnose", "--model", PEND, "--log", str(p), "--out", str(tmp_path / "o"), "--quiet"])
    assert rc == 2 and "unknown joint 'nope'" in capsys.readouterr().err


def test_heldout_power_note_flags_splits_too_small_for_significance():
    from ddc.gap.diagnose import heldout_power_note
    from ddc.gap.fit import maxt_pvalues

    # 6 held-out windows: the one-sided sign-flip p-value is at least 2^-6 = 0.016 > 0.01, so the
    # diagnosis could never be anything but "none"/"unexplained"
    note = heldout_power_note(6, 0.01)
    assert note and "6 held-out windows" in note and ">= 7 held-out windows" in note
    assert heldout_power_note(7, 0.01) is None  # 2^-7 = 0.0078 < 0.01
    e0 = np.arange(1.0, 7.0)
    p_raw, p_adj = maxt_pvalues(e0, (0.01 * e0)[None])  # every window improved 100x
    assert p_raw[0] == p_adj[0] == 2.0 ** -6


def test_noise_dominated_scales_are_raised():
    """A dimension whose window prediction amplifies initial-state noise gets a scale of at least
    ``ratio`` × its noise level; the others keep theirs."""
    from types import SimpleNamespace

    from ddc.gap.diagnose import _raise_noise_dominated_scales
    from ddc.gap.simulate import Windows

    N, W = 40, 10
    rng = np.random.default_rng(0)
    w = Windows(qpos0=rng.standard_normal((N, 1)), qvel0=rng.standard_normal((N, 1)), uhist=np.zeros((N, W, 1)),
                t0=np.zeros(N), y=np.zeros((N, W, 2)), mask=np.ones((N, W, 2)), weight=np.ones(N),
                qhist=np.zeros((N, 0, 1)), vhist=np.zeros((N, 0, 1)), chist=np.zeros((N, 0, 1)))

    class Plant:  # y = (q0, 20·v0) over the window: velocity noise is amplified 20x in dim 1
        def predict(self, theta, win):
            ys = np.stack([np.repeat(win.qpos0, W, 1), 20 * np.repeat(win.qvel0, W, 1)], -1)
            return ys, None

    ds = SimpleNamespace(out_qpos=[0], out_qvel=[0], noise=np.array([1e-3, 1e-2]), sig=np.array([1.0, 1.0]),
                         dims=["qpos:a", "qvel:a"])
    notes = _raise_noise_dominated_scales(ds, Plant(), None, w, 30.0, 0)
    assert ds.sig[0] == 1.0  # 30 x 1e-3 < 1: unchanged
    # dim 1: sqrt(noise^2 + prop) with prop ~ (20 * 1e-2)^2 -> 30 * 0.2 = 6
    assert 5.0 < ds.sig[1] < 7.0
    assert notes and "qvel:a" in notes[0] and "qpos:a" not in notes[0]
    ds.sig = np.array([1.0, 10.0])
    assert _raise_noise_dominated_scales(ds, Plant(), None, w, 30.0, 0) == [] and ds.sig[1] == 10.0
