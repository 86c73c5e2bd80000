"""Benchmark planning, case generation (labels kept apart from logs) and the scorer."""
import json

import numpy as np
import pytest

from ddc.gap import benchmark as B
from ddc.gap import plant as P


def _lab(kind, *names, system="pendulum", **mag):
    effs = [dict({"name": n, "in_library": n in P.LIBRARY_EFFECTS}, **mag) for n in names]
    return {"kind": kind, "system": system, "effects": effs}


def test_scorer_on_hand_made_predictions():
    labels = {
        "a": _lab("single", "joint_coulomb_friction", frictionloss=0.5, joint="hinge"),
        "b": _lab("single", "armature", armature=0.2),
        "c": _lab("single", "actuator_delay", delay_s=0.03),
        "d": _lab("single", "body_mass", added_mass=0.4),
        "e": _lab("none"),
        "f": _lab("none"),
        "g": _lab("not_in_library", "joint_spring"),
        "h": _lab("double", "armature", "actuator_gain"),
        "i": _lab("single", "backlash", gap=0.03),
    }
    preds = {
        "a": B.Prediction(["joint_coulomb_friction", "armature"], "explained",
                          fitted={"joint_coulomb_friction": {"joint_coulomb_friction[hinge]": 0.55,
                                                             "joint_coulomb_friction[other]": 3.0}},
                          shrink={"joint_coulomb_friction": 0.9}, wall_s=2.0),
        "b": B.Prediction(["joint_viscous_damping", "armature"], "explained",
                          shrink={"joint_viscous_damping": 0.5, "armature": 0.7}, wall_s=3.0,
                          alternatives=["armature"]),  # top-2 only; the windows could not tell the truth apart
        "c": B.Prediction(["actuator_delay"], "none", wall_s=1.0),  # said "no gap": wrong for top-1 and top-2
        # "d" missing: counted as missing, not scored
        "e": B.Prediction([], "none"),
        "f": B.Prediction(["body_mass"], "explained"),  # false attribution on a none case
        "g": B.Prediction(["com_offset"], "unexplained"),  # correctly refuses to attribute
        "h": B.Prediction(["actuator_gain", "armature"], "explained", best="actuator_gain+armature"),
        "i": B.Prediction(["backlash", "armature"], "explained", best="backlash+armature",
                          shrink={"backlash+armature": 0.95}),  # a pair on a single case: not top-1
    }
    r = B.score(labels, preds)
    assert r["missing"] == ["d"]
    assert r["single"]["n"] == 4
    assert r["single"]["top1"] == pytest.approx(1 / 4)
    assert r["single"]["top2"] == pytest.approx(3 / 4)
    assert r["single"]["top1_or_alternative"] == pytest.approx(2 / 4)  # "b": truth among the alternatives
    assert r["false_attribution"]["none"]["rate"] == pytest.approx(0.5)
    assert r["false_attribution"]["not_in_library"]["rate"] == 0.0
    assert r["double"]["both_in_top2"] == 1.0 and r["double"]["one_top1"] == 1.0
    # chosen explanation's shrink, 0 when the verdict is none: median of 0.9, 0.5, 0.0, 0.95
    assert r["heldout_shrink"]["median_top1_single"] == pytest.approx(0.7)
    assert r["heldout_shrink"]["median_true_effect_single"] == pytest.approx(0.8)  # 0.9 and 0.7
    assert r["param_rel_error"]["n"] == 1
    assert r["param_rel_error"]["median"] == pytest.approx(0.1)
    C = np.array(r["confusion"]["counts"])
    rows, cols = r["confusion"]["rows"], r["confusion"]["cols"]
    assert C.sum() == 4 + 2 + 1  # single + none + not-in-library cases (doubles are not in the matrix)
    assert C[rows.index("backlash"), cols.index("pair")] == 1
    assert C[rows.index("armature"), cols.index("joint_viscous_damping")] == 1
    assert C[rows.index("actuator_delay"), cols.index("none")] == 1
    assert C[rows.index("none"), cols.index("body_mass")] == 1
    assert C[rows.index("not_in_library"), cols.index("unexplained")] == 1
    assert r["not_in_library_attributions"] == {"joint_spring": {"unexplained": 1}}
    assert r["wall_s"]["total"] == pytest.approx(6.0)
    # the integer tallies behind the rates ("d" is missing; the double is in none of them)
    assert r["per_system"]["pendulum"]["counts"] == {"single": 4, "top1": 1, "none": 2, "fa_none": 1,
                                                     "nil": 1, "fa_nil": 0}
    md = B.markdown(r, {"systems": ["pendulum"], "cases": 8, "seed": 0})
    assert "25.0 %" in md and "false attribution on none (n=2) | 50.0 %" in md


def test_alias_aware_top1_only_for_exact_aliases():
    gain = {"name": "actuator_gain", "actuator": "torque", "gain": 1.3}
    mass_pred = B.Prediction(["body_mass"], "explained", fitted={"body_mass": {"body_mass[pole]": -0.2}})
    assert B.alias_ok("pendulum", gain, mass_pred)  # q'' = u/((m+dm) l^2) - g/l sin q: same as a gain
    assert not B.alias_ok("arm", gain, mass_pred)  # not an alias on another system
    arm = {"name": "armature", "joint": "slider", "armature": 0.5}
    cart = B.Prediction(["body_mass"], "explained", fitted={"body_mass": {"body_mass[cart]": 0.5, "body_mass[pole]": 0.01}})
    pole = B.Prediction(["body_mass"], "explained", fitted={"body_mass": {"body_mass[cart]": 0.0, "body_mass[pole]": 0.1}})
    assert B.alias_ok("cartpole", arm, cart) and not B.alias_ok("cartpole", arm, pole)
    # the horizontal arm's link 1 acts only through its inertia about joint 1
    com1 = {"name": "com_offset", "body": "link1", "offset": [0.05, -0.05, 0.03]}
    com2 = dict(com1, body="link2")
    a1 = B.Prediction(["armature"], "explained", fitted={"armature": {"armature[joint1]": 0.02, "armature[joint2]": 0.0}})
    a2 = B.Prediction(["armature"], "explained", fitted={"armature": {"armature[joint1]": 0.0, "armature[joint2]": 0.02}})
    assert B.alias_ok("arm", com1, a1) and not B.alias_ok("arm", com1, a2) and not B.alias_ok("arm", com2, a1)
    c1 = B.Prediction(["com_offset"], "explained", fitted={"com_offset": {"com_offset[link1.x]": 0.05,
                                                                          "com_offset[link2.x]": 0.001}})
    assert B.alias_ok("arm", {"name": "armature", "joint": "joint1", "armature": 0.01}, c1)
    assert not B.alias_ok("arm", {"name": "armature", "joint": "joint2", "armature": 0.01}, c1)


def test_plan_is_deterministic_and_covers_kinds():
    a = B.plan(["pendulum", "arm"], 20, 3)
    b = B.plan(["pendulum", "arm"], 20, 3)
    assert a == b and len(a) == 40
    kinds = [s.kind for s in a if s.system == "pendulum"]
    assert kinds.count("single") == 12 and kinds.count("none") == 3
    assert kinds.count("not_in_library") == 3 and kinds.count("double") == 2
    with pytest.raises(ValueError, match="unknown system"):
        B.plan(["warp_drive"], 2, 0)


def test_generated_case_keeps_labels_out_of_the_diagnosis_inputs(tmp_path):
    specs = B.plan(["pendulum"], 6, 0)
    labels = {}
    seen = set()
    for s in specs:
        g = B.generate_case(s, tmp_path, duration=2.0)
        labels[s.case_id] = g.labels
        seen.update(e["name"] for e in g.labels["effects"])
        case = json.loads((g.case_dir / "case.json").read_text())
        assert set(case) == {"case_id", "system", "model", "logs", "log_dt", "mapping"}
        blob = json.dumps(case)
        for e in P.ALL_EFFECTS:
            assert e not in blob
        assert case["logs"] == ["log.npz"]  # relative to the case folder: results folders can move
        z = np.load(B.load_case(g.case_dir)["logs"][0], allow_pickle=False)
        assert set(z.files) == set(P.LOG_KEYS)
        assert z["qpos"].shape[0] == 201 and np.all(np.isfinite(z["qpos"]))
        assert not (g.case_dir / "labels.json").exists()
    assert len(seen) >= 3  # round robin over the applicable effects
    P.save_labels(tmp_path / "labels.json", labels)
    back = json.loads((tmp_path / "labels.json").read_text())
    assert back[specs[0].case_id]["kind"] == specs[0].kind
    # determinism of the generated data
    g2 = B.generate_case(specs[0], tmp_path / "again", duration=2.0)
    np.testing.assert_array_equal(np.load(g2.case_dir / "log.npz")["qpos"],
                                  np.load(tmp_path / "cases" / specs[0].case_id / "log.npz")["qpos"])


def test_load_case_reads_the_case_folders_own_log_after_a_move(tmp_path):
    import shutil

    spec = B.plan(["pendulum"], 1, 0)[0]
    g = B.generate_case(spec, tmp_path / "a", duration=0.5)
    # a legacy case.json (absolute log path), then the folder is copied and the original log replaced
    case = json.loads((g.case_dir / "case.json").read_text())
    case["logs"] = [str(g.case_dir / "log.npz")]
    (g.case_dir / "case.json").write_text(json.dumps(case))
    moved = tmp_path / "b" / spec.case_id
    shutil.copytree(g.case_dir, moved)
    (g.case_dir / "log.npz").write_bytes(b"stale")
    assert B.load_case(moved)["logs"] == [str(moved / "log.npz")]
    # a relative path resolves under the case folder wherever it is; a missing one fails where it is opened
    case["logs"] = ["other.npz"]
    (moved / "case.json").write_text(json.dumps(case))
    assert B.load_case(moved)["logs"] == [str(moved / "other.npz")]
    # an absolute path outside the case folder with no same-named file in it is kept
    case["logs"] = [str(tmp_path / "elsewhere" / "x.npz")]
    (moved / "case.json").write_text(json.dumps(case))
    assert B.load_case(moved)["logs"] == case["logs"]


def test_run_benchmark_resumes_and_writes_reports(tmp_path):
    calls = []

    def fake_diagnose(case, out_dir, options):  # an "oracle" that must not see labels: it gets case.json only
        calls.append(case["case_id"])
        assert "effects" not in case and "kind" not in case
        return {"best_effect": "joint_coulomb_friction",
                "ranking": [{"effect": "joint_coulomb_friction", "status": "fitted",
                             "params": {"joint_coulomb_friction[torque]": 0.1}, "shrink": 0.5}]}

    r = B.run_benchmark(["pendulum"], 3, 1, tmp_path, duration=1.0, diagnose=fake_diagnose, progress=False)
    assert len(calls) == 3 and r["n_predicted"] == 3
    for f in ("results.json", "results.md", "confusion.png", "confusion.json", "labels.json"):
        assert (tmp_path / f).exists()
    r2 = B.run_benchmark(["pendulum"], 3, 1, tmp_path, duration=1.0, diagnose=fake_diagnose, progress=False)
    assert len(calls) == 3  # nothing re-diagnosed
    assert r2["single"] == r["single"]
    # another seed's cases are never merged into this folder's score, nor generated by a re-score
    with pytest.raises(ValueError, match="holds cases of seed 1, not 0"):
        B.run_benchmark(["pendulum"], 3, 0, tmp_path, duration=1.0, diagnose=fake_diagnose, progress=False)
    r3 = B.run_benchmark(["pendulum"], 5, 1, tmp_path, duration=1.0, diagnose=fake_diagnose, progress=False,
                         score_only=True)
    assert r3["n_cases"] == 3 and not (tmp_path / "cases" / "pendulum-1-004").exists()


def test_shards_and_only_partition_the_pending_cases(tmp_path):
    seen = {}

    def fake(case, out_dir, options):
        seen.setdefault(tag, []).append(case["case_id"])
        return {"best_effect": "none", "verdict": "none", "ranking": []}

    B.run_benchmark(["pendulum"], 5, 2, tmp_path, duration=1.0, generate_only=True, progress=False)
    ids = [s.case_id for s in B.plan(["pendulum"], 5, 2)]
    tag = "only"
    B.run_benchmark(["pendulum"], 5, 2, tmp_path, duration=1.0, diagnose=fake, progress=False, only=[ids[3]])
    assert seen["only"] == [ids[3]]
    for k in range(2):  # two "processes" on one folder: disjoint, and together all the rest
        tag = f"shard{k}"
        r = B.run_benchmark(["pendulum"], 5, 2, tmp_path, duration=1.0, diagnose=fake, progress=False, shard=(k, 2))
    assert sorted(seen["shard0"] + seen["shard1"]) == sorted(set(ids) - {ids[3]})
    assert not set(seen["shard0"]) & set(seen["shard1"])
    assert r["n_predicted"] == 5
    (tmp_path / "predictions" / f"{ids[0]}.json").unlink()

    def boom(*a):
        raise AssertionError("score_only must not diagnose")

    r = B.run_benchmark(["pendulum"], 5, 2, tmp_path, duration=1.0, diagnose=boom, progress=False, score_only=True)
    assert r["n_predicted"] == 4 and r["missing"] == [ids[0]]
    with pytest.raises(ValueError, match="unknown case ids"):
        B.run_benchmark(["pendulum"], 5, 2, tmp_path, diagnose=fake, progress=False, only=["cartpole-0-000"])
    with pytest.raises(ValueError, match="shard"):
        B.run_benchmark(["pendulum"], 5, 2, tmp_path, diagnose=fake, progress=False, shard=(2, 2))
    with pytest.raises(SystemExit, match="K/N"):
        B._parse_shard("1of2")


def test_moved_case_finds_its_model_under_this_checkout(tmp_path):
    moved = "/elsewhere/old-checkout/assets/pendulum.xml"
    assert B.resolve_asset_path(moved) == str(B.ROOT / "assets" / "pendulum.xml")
    missing = str(tmp_path / "nowhere.xml")
    assert B.resolve_asset_path(missing) == missing  # not an asset: unchanged, fails where opened


def test_to_prediction_reads_the_diagnosis_json():
    # the layout of ddc.gap.diagnose's Diagnosis.data (diagnosis.json)
    raw = {"best_effect": "joint_coulomb_friction", "explainable_fraction": 0.9,
           "ranking": [{"effect": "joint_coulomb_friction", "status": "fitted", "shrink": 0.87,
                        "params": {"joint_coulomb_friction[hinge]": 0.31}},
                       {"effect": "armature+joint_viscous_damping", "status": "fitted", "shrink": 0.5,
                        "params": {"armature[hinge]": 0.1, "joint_viscous_damping[hinge]": 0.2}},
                       {"effect": "ground_friction", "status": "not_applicable", "reason": "no contact"}],
           "how_far": {"gap_before": 0.1, "noise_floor": 0.001}}
    p = B.to_prediction(raw)
    assert p.ranking == ["joint_coulomb_friction", "armature", "joint_viscous_damping"]
    assert p.verdict == "explained" and p.label == "joint_coulomb_friction"
    assert p.chosen_shrink == pytest.approx(0.87)
    assert p.fitted["joint_coulomb_friction"]["joint_coulomb_friction[hinge]"] == pytest.approx(0.31)
    pair = B.to_prediction(dict(raw, best_effect="armature+joint_viscous_damping"))
    assert pair.label == "pair" and pair.ranking[:2] == ["armature", "joint_viscous_damping"]
    assert B.to_prediction(dict(raw, best_effect="none")).label == "none"
    alt = B.to_prediction(dict(raw, decision={"reason": "r", "alternatives": [
        {"effect": "armature", "shrink": 0.8, "p_best_better": 0.4}]}))
    assert alt.alternatives == ["armature"] and p.alternatives == []
    assert B.Prediction.from_dict(json.loads(json.dumps(alt.to_dict()))).alternatives == ["armature"]  # as written
    assert B.to_prediction(dict(raw, best_effect="unexplained")).chosen_shrink == 0.0
    eff = {"name": "com_offset", "body": "pole", "offset_norm": 0.05}
    assert B.fitted_primary(eff, {"com_offset[pole.x]": 0.03, "com_offset[pole.y]": 0.0, "com_offset[pole.z]": 0.04,
                                  "com_offset[cart.x]": 1.0}) == pytest.approx(0.05)
    assert B.fitted_primary({"name": "ground_friction", "nominal": 0.8, "mu": 0.4},
                            {"ground_friction[scale]": 0.5}) == pytest.approx(0.4)
    assert B.fitted_primary({"name": "backlash", "joint": "hinge", "gap": 0.03},
                            {"backlash[torque.gap]": 0.028, "backlash[torque.rotor_inertia]": 0.1}) == pytest.approx(0.028)
    # a push's label is its peak |A|; the fitted pulses carry their signs (pendulum-36-004: -5.86 and
    # +5.81 for pulses of -5.47 and +5.47 were scored as a 207 % error)
    push = {"name": "external_disturbance", "joint": "hinge", "peak": 5.47,
            "pulses": [{"amplitude": -5.47, "t0": 2.6, "width": 0.39}, {"amplitude": 5.47, "t0": 16.8, "width": 0.22}]}
    fit = {"external_disturbance[pulse0.hinge]": -5.86, "external_disturbance[pulse0.t_center]": 2.8,
           "external_disturbance[pulse0.width]": 0.07, "external_disturbance[pulse1.hinge]": 5.81}
    assert B.fitted_primary(push, fit) == pytest.approx(5.86)
    # a push on a floating base is scored on its own dof: rc_car-51-009's fit put -78 N on the vertical
    # root:2 (the ground takes it up) and +10.0 N on the pushed root:0; the error is that of the 10.0
    base = {"name": "external_disturbance", "joint": "root", "dof": 0, "peak": 7.98,
            "pulses": [{"amplitude": -7.98, "t0": 1.45, "width": 0.37}]}
    fit = {"external_disturbance[pulse0.root:0]": 10.0, "external_disturbance[pulse0.root:1]": 7.44,
           "external_disturbance[pulse0.root:2]": -78.4, "external_disturbance[pulse0.spin_rl]": -0.31,
           "external_disturbance[pulse1.root:0]": -2.0, "external_disturbance[pulse0.t_center]": 1.63}
    assert B.fitted_primary(base, fit) == pytest.approx(10.0)
    assert B.fitted_primary(dict(base, dof=1), fit) == pytest.approx(7.44)
    assert B.fitted_primary({k: v for k, v in base.items() if k != "dof"}, fit) == pytest.approx(78.4)


def test_redecide_set_parses_decision_fields():
    assert B._parse_sets(["stability_alpha=0", "alpha=0.05", "blackbox=false"]) == {
        "stability_alpha": 0.0, "alpha": 0.05, "blackbox": False}
    for bad in (["nope=1"], ["alpha"], ["alpha=x"], ["numerics_refine=2.5"]):
        with pytest.raises(SystemExit):
            B._parse_sets(bad)
    # an int field stays an int (a diagnosis option such as the refinement factor is used as one)
    got = B._parse_sets(["numerics_refine=8", "numerics_correct=true"], "--diagnose-set")
    assert got == {"numerics_refine": 8, "numerics_correct": True} and type(got["numerics_refine"]) is int
    args = B.build_parser().parse_args(["--diagnose-set", "numerics_correct=true", "--diagnose-set", "seed=3"])
    assert B._parse_sets(args.diagnose_set, "--diagnose-set") == {"numerics_correct": True, "seed": 3}


def test_sensitivity_sums_each_groups_counts_and_lists_the_answers_a_setting_changes():
    import dataclasses

    from benchmarks.gap_sensitivity import DECISION_FIELDS, SETTINGS, summarize
    from ddc.gap import DiagnoseConfig

    fields = {f.name for f in dataclasses.fields(DiagnoseConfig)}
    assert set(DECISION_FIELDS) <= fields and all(set(o) <= set(DECISION_FIELDS) for _, o, _ in SETTINGS)

    def n(single, top1, none, fa_none, nil, fa_nil):
        return dict(zip(B.COUNT_KEYS, (single, top1, none, fa_none, nil, fa_nil)))

    settings = (("current", {}, ""), ("loose", {"alpha": 0.05}, ""))
    s9 = {"name": "seed9", "n_cases": 3, "answers": {
        "current": {"a": ("single", "armature", "armature"), "b": ("single", "backlash", "none"),
                    "c": ("none", "none", "none")},
        "loose": {"a": ("single", "armature", "armature"), "b": ("single", "backlash", "backlash"),
                  "c": ("none", "none", "sensor_bias")}},
        "counts": {"current": {"pendulum": n(2, 1, 1, 0, 0, 0)}, "loose": {"pendulum": n(2, 2, 1, 1, 0, 0)}}}
    s10 = {"name": "seed10", "n_cases": 1, "answers": {
        "current": {"d": ("not_in_library", "quadratic_drag", "unexplained")},
        "loose": {"d": ("not_in_library", "quadratic_drag", "joint_viscous_damping")}},
        "counts": {"current": {"arm": n(0, 0, 0, 0, 1, 0)}, "loose": {"arm": n(0, 0, 0, 0, 1, 1)}}}
    car = {"name": "rc_car seed7", "n_cases": 1, "answers": {
        "current": {"rc_car-7-000": ("single", "ground_friction", "ground_friction")},
        "loose": {"rc_car-7-000": ("single", "ground_friction", "ground_friction")}},
        "counts": {t: {"rc_car": n(1, 1, 0, 0, 0, 0)} for t in ("current", "loose")}}
    t = summarize([s9, s10, car], settings)
    # pendulum and arm pooled by summing, the car apart
    assert t["current"]["groups"]["pendulum/cartpole/arm"] == n(2, 1, 1, 0, 1, 0)
    assert t["loose"]["groups"]["pendulum/cartpole/arm"] == n(2, 2, 1, 1, 1, 1)
    assert t["loose"]["groups"]["rc_car"] == n(1, 1, 0, 0, 0, 0) and t["current"]["changed"] == []
    assert [(c["case"], c["stored"], c["now"]) for c in t["loose"]["changed"]] == [
        ("b", "none", "backlash"), ("c", "none", "sensor_bias"), ("d", "unexplained", "joint_viscous_damping")]


def test_sensitivity_refuses_an_unknown_setting(capsys):
    from benchmarks.gap_sensitivity import main

    with pytest.raises(SystemExit) as e:
        main(["--settings", "stability_edge_sd=3", "--seeds", "17", "--car-seeds", ""])
    assert e.value.code == 2 and "unknown settings ['stability_edge_sd=3']" in capsys.readouterr().err


def test_timing_child_keeps_the_callers_python_path(tmp_path):
    import os

    from benchmarks.gap_timing import child_env
    from ddc._paths import ROOT

    env = child_env(tmp_path, {"PYTHONPATH": os.pathsep.join(["/opt/site", "", "/x"]), "JAX_PLATFORMS": "cuda"})
    assert env["PYTHONPATH"].split(os.pathsep) == [str(ROOT), "/opt/site", "/x"]
    assert env["JAX_PLATFORMS"] == "cuda" and env["JAX_COMPILATION_CACHE_DIR"] == str(tmp_path)
    assert child_env(tmp_path, {})["PYTHONPATH"] == str(ROOT) and child_env(tmp_path, {})["JAX_PLATFORMS"] == "cpu"


def test_sensitivity_default_seeds_are_every_stored_seed_from_9(tmp_path, monkeypatch):
    import benchmarks.gap_sensitivity as S

    for n, tgz in [(8, True), (9, True), (10, False), (12, True), (30, True)]:
        d = tmp_path / f"gap_benchmark_seed{n}"
        d.mkdir()
        if tgz:
            (d / "diagnoses.tgz").write_bytes(b"")
    (tmp_path / "gap_benchmark_seed12_rc_car").mkdir()
    monkeypatch.setattr(S, "RESULTS", tmp_path)
    assert S._ints("stored") == [9, 12, 30] and S._ints("9-10,12") == [9, 10, 12]


def test_resume_any_version_reaches_the_default_diagnosis(tmp_path, monkeypatch):
    got = []

    def recorder(case, out_dir, options, *, html=False, resume_any_version=False):
        got.append(resume_any_version)
        return {"best_effect": "none", "verdict": "none", "ranking": []}

    monkeypatch.setattr(B, "default_diagnose", recorder)
    monkeypatch.setattr(B, "_enable_compile_cache", lambda: None)
    B.run_benchmark(["pendulum"], 2, 3, tmp_path, duration=1.0, progress=False, resume_any_version=True)
    B.run_benchmark(["pendulum"], 3, 3, tmp_path, duration=1.0, progress=False)
    assert got == [True, True, False]
    with pytest.raises(ValueError, match="resume_any_version"):  # a custom diagnose gets its own options
        B.run_benchmark(["pendulum"], 4, 3, tmp_path, duration=1.0, progress=False, diagnose=recorder,
                        resume_any_version=True)
    assert B.build_parser().parse_args(["--resume-any-version"]).resume_any_version
