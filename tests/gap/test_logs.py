"""Log loading and validation: formats, mapping, precise errors, velocity estimation, nothing dropped."""
import math

import numpy as np
import pytest

from ddc._paths import asset
from ddc.gap.logs import LogError, load_log, load_mapping, noise_std, save_csv, save_npz
from ddc.gap.synth import excitation, simulate_log

PEND = str(asset("gap", "pendulum.xml"))
ARM = str(asset("gap", "arm2.xml"))


@pytest.fixture(scope="module")
def pend_log():
    U = excitation(300, 0.01, 1, 1.5, seed=3)
    return simulate_log(PEND, U, 0.01)


@pytest.fixture(scope="module")
def arm_log():
    U = excitation(300, 0.01, 2, [2.0, 0.8], seed=4)
    return simulate_log(ARM, U, 0.01)


def _npz(tmp_path, lg, joints=("hinge",), acts=("motor",), qvel=True, name="a.npz", **extra):
    return save_npz(tmp_path / name, lg["time"], lg["qpos"], lg["ctrl"], joints, acts,
                    qvel=lg["qvel"] if qvel else None, **extra)


def test_npz_and_csv_roundtrip(tmp_path, pend_log):
    a = load_log(_npz(tmp_path, pend_log), PEND)
    b = load_log(save_csv(tmp_path / "a.csv", pend_log["time"], pend_log["qpos"], pend_log["ctrl"], ["hinge"],
                          ["motor"], qvel=pend_log["qvel"]), PEND)
    for lg in (a, b):
        assert lg.T == 300 and lg.joints == ("hinge",) and lg.actuators == ("motor",)
        assert abs(lg.dt - 0.01) < 1e-12
        assert not any(lg.qvel_estimated) and lg.velocity_filter is None
    np.testing.assert_allclose(a.qpos, b.qpos, rtol=0, atol=1e-15)
    np.testing.assert_allclose(a.ctrl, b.ctrl, rtol=0, atol=1e-15)


def test_non_monotonic_time_names_row(tmp_path, pend_log):
    t = pend_log["time"].copy()
    t[57] = t[55]
    p = save_npz(tmp_path / "t.npz", t, pend_log["qpos"], pend_log["ctrl"], ["hinge"], ["motor"], qvel=pend_log["qvel"])
    with pytest.raises(LogError, match=r"not strictly increasing: row 57"):
        load_log(p, PEND)


def test_nan_location_reported(tmp_path, pend_log):
    q = pend_log["qpos"].copy()
    q[123, 0] = np.nan
    p = save_csv(tmp_path / "n.csv", pend_log["time"], q, pend_log["ctrl"], ["hinge"], ["motor"], qvel=pend_log["qvel"])
    with pytest.raises(LogError, match=r"'qpos:hinge' has 1 NaN/Inf value\(s\); the first at row 123 \(time 1\.23 s\)"):
        load_log(p, PEND)


def test_empty_csv_cell_is_nan(tmp_path, pend_log):
    p = save_csv(tmp_path / "e.csv", pend_log["time"], pend_log["qpos"], pend_log["ctrl"], ["hinge"], ["motor"])
    lines = p.read_text().splitlines()
    parts = lines[11].split(",")
    parts[2] = ""
    lines[11] = ",".join(parts)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"'ctrl:motor'.*row 10"):
        load_log(p, PEND)


def test_unknown_names(tmp_path, pend_log):
    with pytest.raises(LogError, match=r"unknown joint 'hinj'.*did you mean 'hinge'"):
        load_log(_npz(tmp_path, pend_log, joints=("hinj",)), PEND)
    with pytest.raises(LogError, match=r"unknown actuator 'motr'.*did you mean 'motor'"):
        load_log(_npz(tmp_path, pend_log, acts=("motr",)), PEND)


def test_mismatched_lengths(tmp_path, pend_log):
    p = save_npz(tmp_path / "m.npz", pend_log["time"], pend_log["qpos"][:-3], pend_log["ctrl"], ["hinge"], ["motor"])
    with pytest.raises(LogError, match=r"mismatched lengths: 'qpos' has 297 rows but 'time' has 300"):
        load_log(p, PEND)
    p = save_csv(tmp_path / "m.csv", pend_log["time"], pend_log["qpos"], pend_log["ctrl"], ["hinge"], ["motor"])
    lines = p.read_text().splitlines()
    lines[5] = lines[5] + ",1.0"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"mismatched lengths: data row 4 \(line 6\) has 4 fields"):
        load_log(p, PEND)


def test_missing_actuator_needs_fixed_ctrl(tmp_path, arm_log):
    p = save_npz(tmp_path / "a.npz", arm_log["time"], arm_log["qpos"], arm_log["ctrl"][:, :1], ["shoulder", "elbow"],
                 ["shoulder_motor"], qvel=arm_log["qvel"])
    with pytest.raises(LogError, match=r"no ctrl for model actuator\(s\) \['elbow_motor'\]"):
        load_log(p, ARM)
    lg = load_log(p, ARM, {"fixed_ctrl": {"elbow_motor": 0.0}})
    assert np.all(lg.ctrl[:, 1] == 0.0) and any("fixed_ctrl" in n for n in lg.notes)


def test_degrees_detected_and_converted(tmp_path, pend_log):
    qdeg = pend_log["qpos"] * 180 / math.pi * 3.0  # large swings so |q| > 2*pi when read as radians
    vdeg = pend_log["qvel"] * 180 / math.pi * 3.0
    p = save_csv(tmp_path / "d.csv", pend_log["time"], qdeg, pend_log["ctrl"], ["hinge"], ["motor"], qvel=vdeg)
    assert np.max(np.abs(qdeg)) > 2 * math.pi
    with pytest.raises(LogError, match=r"looks like degrees"):
        load_log(p, PEND)
    lg = load_log(p, PEND, {"units": {"qpos": "deg", "qvel": "deg/s"}})
    np.testing.assert_allclose(lg.qpos[:, 0], pend_log["qpos"][:, 0] * 3.0, atol=1e-12)
    assert any("degrees" in n for n in lg.notes)


def test_degrees_detected_from_velocity_ratio(tmp_path, pend_log):
    # small motion (|q| < 2*pi even in degrees) but qpos in degrees while qvel is rad/s
    q = pend_log["qpos"] * 0.05 * 180 / math.pi
    p = save_csv(tmp_path / "r.csv", pend_log["time"], q, pend_log["ctrl"], ["hinge"], ["motor"],
                 qvel=pend_log["qvel"] * 0.05)
    assert np.max(np.abs(q)) < 2 * math.pi
    with pytest.raises(LogError, match=r"positions look like degrees while velocities are rad/s"):
        load_log(p, PEND)


def test_velocity_sign_flip_detected(tmp_path, pend_log):
    p = save_csv(tmp_path / "s.csv", pend_log["time"], pend_log["qpos"], pend_log["ctrl"], ["hinge"], ["motor"],
                 qvel=-pend_log["qvel"])
    with pytest.raises(LogError, match=r"inconsistent with d\(qpos:hinge\)/dt"):
        load_log(p, PEND)


def test_toml_mapping_renames_and_ignores(tmp_path, arm_log):
    p = tmp_path / "x.csv"
    hdr = ["time", "qpos:j1", "qpos:j2", "qvel:j1", "qvel:j2", "ctrl:m1", "ctrl:m2", "temperature"]
    data = np.column_stack([arm_log["time"], arm_log["qpos"], arm_log["qvel"], arm_log["ctrl"],
                            np.full(300, 25.0)])
    p.write_text(",".join(hdr) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in data) + "\n")
    with pytest.raises(LogError, match=r"unrecognised column 'temperature'"):
        load_log(p, ARM)
    toml = tmp_path / "map.toml"
    toml.write_text('ignore = ["temperature"]\n[joints]\nj1 = "shoulder"\nj2 = "elbow"\n'
                    '[actuators]\nm1 = "shoulder_motor"\nm2 = "elbow_motor"\n')
    lg = load_log(p, ARM, toml)
    assert lg.joints == ("shoulder", "elbow") and lg.actuators == ("shoulder_motor", "elbow_motor")
    assert any("temperature" in n and "ignored" in n for n in lg.notes)
    np.testing.assert_allclose(lg.qvel, arm_log["qvel"])
    m = load_mapping(toml)
    assert m.joints["j1"] == "shoulder"


def test_extra_npz_array_rejected_unless_ignored(tmp_path, pend_log):
    p = _npz(tmp_path, pend_log, current=np.zeros(300))
    with pytest.raises(LogError, match=r"unrecognised array 'current'"):
        load_log(p, PEND)
    lg = load_log(p, PEND, ignore=["current"])
    assert any("'current' ignored" in n for n in lg.notes)


def test_bad_mapping_reported():
    with pytest.raises(LogError, match=r"unknown key\(s\) \['jonts'\]"):
        load_mapping({"jonts": {}})
    with pytest.raises(LogError, match=r"\[units\]"):
        load_mapping({"units": {"qpos": "gradians"}})


def test_position_only_gets_filtered_velocity(tmp_path, pend_log):
    rng = np.random.default_rng(0)
    q = pend_log["qpos"] + 1e-5 * rng.standard_normal(pend_log["qpos"].shape)
    p = save_npz(tmp_path / "p.npz", pend_log["time"], q, pend_log["ctrl"], ["hinge"], ["motor"])
    lg = load_log(p, PEND)
    assert lg.qvel_estimated == (True,)
    assert lg.velocity_filter["method"] == "savitzky_golay" and lg.velocity_filter["window"] == 9
    err = np.abs(lg.qvel[5:-5, 0] - pend_log["qvel"][5:-5, 0])
    # the filtered derivative of a smooth signal must track the true velocity
    assert np.max(err) < 0.03 * np.max(np.abs(pend_log["qvel"])), np.max(err)
    assert any("Savitzky-Golay" in n for n in lg.notes)


def test_jitter_requires_resample(tmp_path, pend_log):
    t = pend_log["time"].copy()
    t[100:] += 0.004  # a 40 % longer step at row 99 -> 100
    p = save_npz(tmp_path / "j.npz", t, pend_log["qpos"], pend_log["ctrl"], ["hinge"], ["motor"], qvel=pend_log["qvel"])
    with pytest.raises(LogError, match=r"non-uniform sampling: step 99->100"):
        load_log(p, PEND)
    lg = load_log(p, PEND, resample=True)
    assert np.allclose(np.diff(lg.time), 0.01) and any("resampled" in n for n in lg.notes)


def test_noise_std_estimator():
    rng = np.random.default_rng(1)
    t = np.arange(5000) * 0.002
    s = np.sin(2 * np.pi * 0.7 * t)[:, None] + 0.01 * rng.standard_normal((5000, 1))
    est = noise_std(s)[0]
    assert abs(est - 0.01) < 0.1 * 0.01, est


def test_small_excursion_past_a_soft_limit_is_not_taken_for_degrees(tmp_path):
    """A slipping quadruped's hip passed its ±0.785 rad soft limit (0.97 rad): with a qvel column
    that agrees with d(qpos)/dt that is radians; without velocities the range check still fires."""
    spot = str(asset("spot.xml"))
    t = np.arange(0, 4.0, 0.005)
    q = 0.97 * np.sin(2 * np.pi * 0.5 * t)[:, None]
    v = (0.97 * np.pi * np.cos(2 * np.pi * 0.5 * t))[:, None]
    import mujoco

    m = mujoco.MjModel.from_xml_path(spot)
    acts = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in range(m.nu)]
    u = np.zeros((len(t), m.nu))
    p = save_npz(tmp_path / "hip.npz", t, q, u, ["fl_hx"], acts, qvel=v)
    lg = load_log(p, spot)
    np.testing.assert_allclose(lg.qpos[:, 0], q[:, 0])
    p2 = save_npz(tmp_path / "hip_q.npz", t, q, u, ["fl_hx"], acts)
    with pytest.raises(LogError, match="looks like degrees"):
        load_log(p2, spot)
