"""The fits checkpoint: fits round-trip through the .npz, and a file of other inputs is never read
(the end-to-end resume is ``tests/gap/test_diagnose.py::test_interrupted_diagnosis_resumes_to_the_same_answer``)."""
import dataclasses

import numpy as np

from ddc.gap.checkpoint import FitStore
from ddc.gap.fit import FitResult


def _fit_result(**kw):
    base = dict(name="armature", effects=("armature",), idx=np.array([3, 4]), theta=np.array([0.1, 0.2, 0.3, 0.4, 0.5]),
                s=np.array([0.25, 0.75]), cost_start=np.float64(2.5), cost=1.25, n_iter=7, status="converged",
                sd=np.array([0.01, np.inf]), ci_lo=np.array([0.3, -np.inf]), ci_hi=np.array([0.5, np.inf]), cond=1e3,
                warnings=["weakly identifiable"], fd_columns=1, time_s=3.5, n_windows=12,
                simex={"lambda": [0.5, 1.0], "slope": np.array([0.1])}, inert=None)
    return FitResult(**(base | kw))


def test_store_round_trips_fits_and_refuses_another_fingerprint(tmp_path):
    p = tmp_path / "ck.npz"
    fr = _fit_result()
    value = (fr, np.arange(3.0), np.ones((3, 2, 1)), {"p_value": np.float64(0.01), "events": [{"log": "a"}]})
    calls = []
    s1 = FitStore(p, "fp-A")
    assert s1.note is None
    assert s1.memo("armature", lambda: calls.append(1) or value) is value
    s2 = FitStore(p, "fp-A")
    got = s2.memo("armature", lambda: calls.append(1) or value)
    assert calls == [1] and s2.resumed == 1 and "resumed" in s2.note
    g, e, err2, extra = got
    assert isinstance(g, FitResult) and g.effects == ("armature",) and g.inert is None
    for f in ("idx", "theta", "s", "sd", "ci_lo", "ci_hi"):
        np.testing.assert_array_equal(getattr(g, f), getattr(fr, f))
    assert (g.cost_start, g.cost, g.n_iter, g.status, g.warnings) == (2.5, 1.25, 7, "converged", ["weakly identifiable"])
    assert isinstance(g.cost_start, float) and g.simex["lambda"] == [0.5, 1.0]
    np.testing.assert_array_equal(err2, value[2])
    assert extra == {"p_value": 0.01, "events": [{"log": "a"}]}
    s3 = FitStore(p, "fp-B")  # other inputs: the file is not read, and is overwritten on the next fit
    assert s3.items == {} and "another diagnosis" in s3.note
    s3.memo("armature", lambda: calls.append(1) or value)
    assert calls == [1, 1] and FitStore(p, "fp-A").items == {}
    p.write_bytes(b"not an npz")
    assert "could not be read" in FitStore(p, "fp-A").note


def test_a_refused_checkpoint_says_which_input_differs(tmp_path):
    from ddc.gap.checkpoint import fingerprint_of, fingerprint_parts, mismatch
    from ddc.gap.logs import Log

    t = np.arange(5) * 0.01
    lg = Log(name="a", time=t, qpos=np.zeros((5, 1)), qvel=np.zeros((5, 1)), ctrl=np.zeros((5, 1)), joints=("hinge",),
             qpos_cols=(("hinge", 0),), qvel_cols=(("hinge", 0),), qvel_estimated=(False,), actuators=("motor",))
    q = lg.qpos.copy()
    q[3, 0] = 1e-9  # one sample 1e-9 rad off is another log
    lg2 = dataclasses.replace(lg, qpos=q)
    here = fingerprint_parts("m", [lg, lg], {"refine_starts": 3, "window_s": 0.3},
                             {"jax": "0.10.2", "python": "3.11.7"})
    assert fingerprint_of(here) == fingerprint_of(fingerprint_parts("m", [lg, lg], {"window_s": 0.3, "refine_starts": 3},
                                                                    {"python": "3.11.7", "jax": "0.10.2"}))
    there = fingerprint_parts("m", [lg, lg2], {"refine_starts": 1, "window_s": 0.3}, {"jax": "0.11.2", "python": "3.11.7"})
    assert fingerprint_of(there) != fingerprint_of(here) and mismatch(here, here) == ""
    why = mismatch(there, here)
    assert why == ("the data of log 2; option refine_starts (1 in the checkpoint, 3 here); "
                   "jax 0.11.2 in the checkpoint, 0.10.2 here"), why
    assert mismatch({**here, "source": "x"}, here).endswith("the ddc source (another ddc version, or an edited checkout)")
    # through the store: the file keeps the parts; a run with other parts is refused and told why
    p = tmp_path / "ck.npz"
    FitStore(p, fingerprint_of(there), parts=there).memo("armature", lambda: np.ones(2))
    s = FitStore(p, fingerprint_of(here), parts=here)
    assert s.items == {} and "jax 0.11.2 in the checkpoint, 0.10.2 here" in s.note and "refine_starts" in s.note
    assert FitStore(p, fingerprint_of(there), parts=there).items.keys() == {"armature"}


def test_resume_any_version_reads_only_a_file_of_other_library_versions(tmp_path):
    """Opt-in: a file whose parts differ in the versions alone is read, its fits marked as foreign (in the
    note and the file); any other difference is still refused, and a run without the opt-in refits them."""
    from ddc.gap.checkpoint import fingerprint_of
    from ddc import nn

    def parts(jax="0.10.2", refine=3, source="s1"):
        return {"model": "m", "logs": ["L"], "config": {"refine_starts": refine}, "versions": {"jax": jax},
                "source": source}

    there, here = parts(jax="0.11.2"), parts()
    p = tmp_path / "ck.npz"
    FitStore(p, fingerprint_of(there), parts=there).memo("armature", lambda: np.full(2, 7.0))
    s = FitStore(p, fingerprint_of(here), parts=here)  # default: refused, and told how to read it
    assert s.items == {} and "resume_any_version=True" in s.note and "jax 0.11.2 in the checkpoint, 0.10.2 here" in s.note
    for other in (parts(jax="0.11.2", refine=1), parts(jax="0.11.2", source="s2")):  # more than versions: never
        q = tmp_path / f"o{len(list(tmp_path.iterdir()))}.npz"
        FitStore(q, fingerprint_of(other), parts=other).memo("armature", lambda: np.ones(2))
        r = FitStore(q, fingerprint_of(here), parts=here, any_versions=True)
        assert r.items == {} and "resume_any_version=True" not in r.note
    s = FitStore(p, fingerprint_of(here), parts=here, any_versions=True)
    assert s.foreign == {"armature": {"jax": "0.11.2"}} and "1 of them made under other library versions" in s.note
    assert "jax 0.11.2 in the checkpoint, 0.10.2 here" in s.note
    calls = []
    np.testing.assert_array_equal(s.memo("armature", lambda: calls.append(1) or np.zeros(2)), np.full(2, 7.0))
    s.memo("com_offset", lambda: calls.append(1) or np.ones(3))  # the file is rewritten under this run's fingerprint
    assert calls == [1] and (s.resumed, s.resumed_foreign) == (1, 1)
    meta = nn.load_metadata(p)
    assert meta["fingerprint"] == fingerprint_of(here) and meta["foreign"] == {"armature": {"jax": "0.11.2"}}
    again = FitStore(p, fingerprint_of(here), parts=here, any_versions=True)  # the marks survive the rewrite
    assert again.foreign == {"armature": {"jax": "0.11.2"}} and set(again.items) == {"armature", "com_offset"}
    plain = FitStore(p, fingerprint_of(here), parts=here)  # opt-in off: the foreign fit is refitted, said so
    assert set(plain.items) == {"com_offset"} and plain.foreign == {} and "were not read" in plain.note
