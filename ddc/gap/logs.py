r"""Load and validate logs of the real system: ``.npz`` and ``.csv`` → :class:`Log`.

Formats
-------
``.npz``  arrays ``time [T]`` (s), ``qpos [T, nq_log]``, optional ``qvel [T, nv_log]``,
          ``ctrl [T, nu_log]``, and the string arrays ``joint_names`` (the joints whose
          coordinates fill ``qpos``'s columns, in order), ``actuator_names`` (``ctrl``'s columns)
          and, when ``qvel`` covers other joints than ``qpos``, ``qvel_joint_names``.
``.csv``  a header row, then one row per sample. Columns ``time``, ``qpos:<joint>``,
          ``qvel:<joint>``, ``ctrl:<actuator>``; joints with several coordinates (ball, free)
          use ``qpos:<joint>:<i>``. Empty cells are NaN (and rejected).

Every array/column must be used or named in ``ignore``: nothing is dropped silently. What the
loader did to the data (unit conversions, estimated velocities, resampling, fixed controls) is
listed in :attr:`Log.notes` and ends up in ``diagnosis.json``.

Mapping file (TOML, read with ``tomllib``)
-------------------------------------------
.. code-block:: toml

    ignore = ["temperature", "qpos:gripper"]   # columns/arrays to leave out, explicitly
    [joints]                                   # log joint name = model joint name
    j1 = "shoulder"
    [actuators]                                # log actuator name = model actuator name
    m1 = "shoulder_motor"
    [units]                                    # "rad" (confirm) | "deg"; "qpos"/"qvel" or per column
    qpos = "deg"
    "qvel:j1" = "rad"
    [fixed_ctrl]                               # model actuators absent from the log: constant ctrl
    elbow_motor = 0.0
    [velocity_filter]                          # for position-only joints (see below)
    window = 9
    polyorder = 3

Validation (each raises :class:`LogError`, a ``ValueError``, naming the file, column, row and time)
-------------------------------------------------------------------------------------------------
* lengths: every array has ``T`` rows; ``T >= 16``;
* ``time`` strictly increasing, uniformly sampled (relative jitter ≤ ``max_jitter``, default 1 %)
  unless ``resample=True`` (then qpos/qvel are linearly interpolated and ctrl zero-order held onto
  a uniform grid, and a note says so);
* no NaN/Inf anywhere (the first bad entry is named);
* names: unknown joints/actuators (with close matches), actuators of the model missing from the
  log (unless given in ``[fixed_ctrl]``), duplicated columns;
* units: a hinge joint whose positions look like degrees — outside its limited range while
  ``q·π/180`` is inside it; or ``max|q| > 2π`` while ``max|q| ≤ 360``; or ``d qpos/dt`` regressed
  on ``qvel`` giving a slope ≈ 57.3 or ≈ 1/57.3 — raises unless ``[units]`` states the unit;
  a slope far from 1 in general (sign flip, wrong scale) also raises. A joint that really turns
  more than a full revolution must be confirmed with ``[units] "qpos:<joint>" = "rad"`` (positions
  and velocities both in degrees are self-consistent, so the slope cannot tell).

Velocity estimation
-------------------
Joints with positions but no velocities get :math:`\hat{\dot q}` from a Savitzky–Golay derivative
filter (``scipy.signal.savgol_filter(q, window, polyorder, deriv=1, delta=dt, mode="interp")``:
a centred, zero-phase local polynomial fit; default ``window=9`` samples, ``polyorder=3``). The
filter and its parameters are recorded in :attr:`Log.velocity_filter`. Joints with neither are
*unmeasured*; the diagnosis estimates their window initial states (see ``ddc.gap.diagnose``).

Noise level
-----------
:func:`noise_std` estimates white measurement noise per column from third differences,
:math:`\hat\sigma = \mathrm{rms}_{99\%}(\Delta^3 s)/(0.962\sqrt{20})` (``Var Δ³n = 20σ²`` for white
``n``; the largest 1 % are trimmed; smooth signals contribute only :math:`O(\dddot s\,dt^3)`).
"""
from __future__ import annotations

import csv
import difflib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import mujoco
import numpy as np

__all__ = ["Log", "LogError", "LogMapping", "load_log", "load_mapping", "noise_std", "savgol_velocity",
           "model_joint_info"]

MIN_SAMPLES = 16
DEG = math.pi / 180.0
_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
_BALL, _FREE = int(mujoco.mjtJoint.mjJNT_BALL), int(mujoco.mjtJoint.mjJNT_FREE)
_NQ = {_FREE: 7, _BALL: 4, _HINGE: 1, _SLIDE: 1}
_NV = {_FREE: 6, _BALL: 3, _HINGE: 1, _SLIDE: 1}


class LogError(ValueError):
    """A log failed validation; the message names the file, column and row."""


@dataclass(frozen=True)
class LogMapping:
    """Column → model name mapping and loader options (see the module docstring for the TOML)."""

    joints: Mapping[str, str] = field(default_factory=dict)
    actuators: Mapping[str, str] = field(default_factory=dict)
    units: Mapping[str, str] = field(default_factory=dict)
    ignore: tuple = ()
    fixed_ctrl: Mapping[str, float] = field(default_factory=dict)
    velocity_window: int = 9
    velocity_polyorder: int = 3
    source: str | None = None

    def to_dict(self) -> dict:
        return {"joints": dict(self.joints), "actuators": dict(self.actuators), "units": dict(self.units),
                "ignore": list(self.ignore), "fixed_ctrl": {k: float(v) for k, v in self.fixed_ctrl.items()},
                "velocity_filter": {"window": self.velocity_window, "polyorder": self.velocity_polyorder},
                "source": self.source}


def load_mapping(path_or_dict) -> LogMapping:
    """A :class:`LogMapping` from a TOML file path, a dict of the same layout, or ``None``."""
    if path_or_dict is None:
        return LogMapping()
    if isinstance(path_or_dict, LogMapping):
        return path_or_dict
    src = None
    if isinstance(path_or_dict, Mapping):
        d = dict(path_or_dict)
    else:
        src = str(path_or_dict)
        p = Path(src)
        if not p.exists():
            raise FileNotFoundError(f"mapping file {src!r} does not exist")
        try:
            d = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as e:
            raise LogError(f"mapping file {src}: invalid TOML: {e}") from None
    known = {"joints", "actuators", "units", "ignore", "fixed_ctrl", "velocity_filter"}
    bad = sorted(set(d) - known)
    if bad:
        raise LogError(f"mapping {src or 'dict'}: unknown key(s) {bad}; expected some of {sorted(known)}")
    for k in ("joints", "actuators", "units", "fixed_ctrl", "velocity_filter"):
        if k in d and not isinstance(d[k], Mapping):
            raise LogError(f"mapping {src or 'dict'}: [{k}] must be a table, got {type(d[k]).__name__}")
    ign = d.get("ignore", ())
    if isinstance(ign, str) or not all(isinstance(x, str) for x in ign):
        raise LogError(f"mapping {src or 'dict'}: 'ignore' must be a list of column names, got {ign!r}")
    for col, u in dict(d.get("units", {})).items():
        if str(u).lower() not in ("rad", "deg", "rad/s", "deg/s", "m", "m/s"):
            raise LogError(f"mapping {src or 'dict'}: [units] {col!r} = {u!r}; expected 'rad', 'deg', "
                           f"'rad/s', 'deg/s', 'm' or 'm/s'")
    vf = dict(d.get("velocity_filter", {}))
    w, po = int(vf.get("window", 9)), int(vf.get("polyorder", 3))
    if w < 3 or w % 2 == 0 or po < 1 or po >= w:
        raise LogError(f"mapping {src or 'dict'}: [velocity_filter] needs an odd window >= 3 and "
                       f"1 <= polyorder < window, got window={w}, polyorder={po}")
    return LogMapping(joints=dict(d.get("joints", {})), actuators=dict(d.get("actuators", {})),
                      units={k: str(v).lower() for k, v in dict(d.get("units", {})).items()},
                      ignore=tuple(ign), fixed_ctrl={k: float(v) for k, v in dict(d.get("fixed_ctrl", {})).items()},
                      velocity_window=w, velocity_polyorder=po, source=src)


@dataclass
class Log:
    """A validated log, aligned with a model's names.

    Attributes:
      name: identifier (the file stem).
      time: ``[T]`` seconds, strictly increasing, uniform (``dt``).
      qpos: ``[T, len(qpos_cols)]`` positions of the measured joints (model units: rad, m).
      qvel: ``[T, len(qvel_cols)]`` velocities (measured or estimated, see ``qvel_estimated``).
      ctrl: ``[T, nu]`` the commanded ``data.ctrl`` of every model actuator, in model order.
      joints: measured joint names (model names), in the order of their ``qpos`` columns.
      qpos_cols / qvel_cols: per column ``(joint, k)``: the joint and its coordinate index.
      qvel_estimated: per qvel column, True when it came from the velocity filter.
      actuators: model actuator names (ctrl columns).
      notes: everything the loader did to the data (human readable).
      velocity_filter: description of the velocity filter, or None when none was used.
      source: file path.
    """

    name: str
    time: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    joints: tuple
    qpos_cols: tuple
    qvel_cols: tuple
    qvel_estimated: tuple
    actuators: tuple
    notes: list = field(default_factory=list)
    velocity_filter: dict | None = None
    source: str = ""

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.time)))

    @property
    def T(self) -> int:
        return int(self.time.shape[0])

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])

    def summary(self) -> dict:
        return {"name": self.name, "source": self.source, "samples": self.T, "dt": self.dt,
                "duration_s": self.duration, "joints": list(self.joints), "actuators": list(self.actuators),
                "qvel_estimated": {f"{j}:{k}": bool(e) for (j, k), e in zip(self.qvel_cols, self.qvel_estimated)},
                "velocity_filter": self.velocity_filter, "notes": list(self.notes)}


# ----------------------------------------------------------------------------- model info
def _names(m, obj, n):
    return [mujoco.mj_id2name(m, obj, i) or "" for i in range(n)]


def model_joint_info(m: mujoco.MjModel) -> dict:
    """``{joint: (type, qposadr, dofadr, nq, nv, limited, range)}`` for every named joint."""
    out = {}
    for j, name in enumerate(_names(m, mujoco.mjtObj.mjOBJ_JOINT, m.njnt)):
        t = int(m.jnt_type[j])
        out[name] = (t, int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]), _NQ[t], _NV[t],
                     bool(m.jnt_limited[j]), tuple(float(x) for x in m.jnt_range[j]))
    return out


# ----------------------------------------------------------------------------- readers
def _read_npz(path: Path) -> tuple[dict, list]:
    """Return (columns dict name -> [T] array, time) in the CSV column naming."""
    try:
        z = np.load(path, allow_pickle=False)
    except ValueError as e:
        raise LogError(f"{path}: cannot read npz without pickle (object arrays are not allowed): {e}") from None
    files = set(z.files)
    cols: dict[str, np.ndarray] = {}
    for k in ("time", "qpos", "ctrl", "joint_names", "actuator_names"):
        if k not in files:
            raise LogError(f"{path}: missing array {k!r}; npz logs need time, qpos, ctrl, joint_names, "
                           f"actuator_names (qvel optional); found {sorted(files)}")
    time = np.asarray(z["time"], float)
    if time.ndim != 1:
        raise LogError(f"{path}: 'time' must be 1-D [T], got shape {time.shape}")
    T = time.shape[0]
    jn = [str(x) for x in np.atleast_1d(z["joint_names"])]
    an = [str(x) for x in np.atleast_1d(z["actuator_names"])]
    qvn = [str(x) for x in np.atleast_1d(z["qvel_joint_names"])] if "qvel_joint_names" in files else None
    used = {"time", "qpos", "qvel", "ctrl", "joint_names", "actuator_names", "qvel_joint_names"}

    def split(arr_name, names, kind):
        a = np.asarray(z[arr_name], float)
        if a.ndim == 1:
            a = a[:, None]
        if a.ndim != 2:
            raise LogError(f"{path}: {arr_name!r} must be [T, n], got shape {a.shape}")
        if a.shape[0] != T:
            raise LogError(f"{path}: mismatched lengths: {arr_name!r} has {a.shape[0]} rows but 'time' has {T}")
        return a, names

    extra = sorted(files - used)
    out_extra = {k: np.asarray(z[k]) for k in extra}
    q, _ = split("qpos", jn, "qpos")
    c, _ = split("ctrl", an, "ctrl")
    if c.shape[1] != len(an):
        raise LogError(f"{path}: 'ctrl' has {c.shape[1]} columns but 'actuator_names' lists {len(an)} names")
    for i, a in enumerate(an):
        cols[f"ctrl:{a}"] = c[:, i]
    v = None
    if "qvel" in files:
        v, _ = split("qvel", qvn or jn, "qvel")
    return {"time": time, "qpos": q, "qvel": v, "ctrl_cols": cols, "joint_names": jn,
            "qvel_joint_names": qvn if qvn is not None else (jn if v is not None else []),
            "extra": out_extra}, []


def _read_csv(path: Path) -> dict:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    rows = [r for r in rows if r and not (len(r) == 1 and not r[0].strip())]
    if not rows:
        raise LogError(f"{path}: empty CSV")
    header = [h.strip() for h in rows[0]]
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise LogError(f"{path}: duplicated column(s) {dup}")
    data = np.full((len(rows) - 1, len(header)), np.nan)
    for i, r in enumerate(rows[1:]):
        if len(r) != len(header):
            raise LogError(f"{path}: mismatched lengths: data row {i} (line {i + 2}) has {len(r)} fields, "
                           f"the header has {len(header)}")
        for j, cell in enumerate(r):
            s = cell.strip()
            if s == "":
                continue  # NaN, rejected by validation with its location
            try:
                data[i, j] = float(s)
            except ValueError:
                raise LogError(f"{path}: column {header[j]!r}, data row {i} (line {i + 2}): "
                               f"{cell!r} is not a number") from None
    return {h: data[:, j] for j, h in enumerate(header)}


# ----------------------------------------------------------------------------- helpers
def savgol_velocity(q: np.ndarray, dt: float, window: int = 9, polyorder: int = 3) -> np.ndarray:
    """Savitzky–Golay derivative ``[T, n]`` of positions ``q [T, n]`` sampled every ``dt`` s."""
    from scipy.signal import savgol_filter

    w = min(window, q.shape[0] - (1 - q.shape[0] % 2))
    return savgol_filter(q, w, polyorder, deriv=1, delta=dt, axis=0, mode="interp")


def noise_std(s: np.ndarray) -> np.ndarray:
    r"""White-noise std per column of ``s [T, n]`` from third differences (trimmed RMS)."""
    s = np.asarray(s, float)
    if s.ndim == 1:
        s = s[:, None]
    if s.shape[0] < 8:
        return np.zeros(s.shape[1])
    d3 = np.diff(s, n=3, axis=0)
    # trimmed RMS (drop the largest 1 % of |Δ³s|: spikes, kinks): unlike the MAD it does not collapse
    # to 0 on quantized encoder data; /0.962 undoes the trimming bias for Gaussian noise
    a = np.sort(np.abs(d3), axis=0)[: max(1, int(0.99 * d3.shape[0]))]
    return np.sqrt(np.mean(a ** 2, axis=0)) / 0.962 / math.sqrt(20.0)


def _closest(name, options):
    c = difflib.get_close_matches(name, options, n=3)
    return f" (did you mean {', '.join(repr(x) for x in c)}?)" if c else ""


def _check_finite(path, col, a, time):
    bad = ~np.isfinite(a)
    if bad.any():
        i = int(np.argmax(bad))
        t = f" (time {time[i]:.6g} s)" if time is not None and np.isfinite(time[i]) else ""
        raise LogError(f"{path}: column {col!r} has {int(bad.sum())} NaN/Inf value(s); the first at row {i}{t}")


def _resample(time, arrays_lin, arrays_zoh):
    t0, t1 = time[0], time[-1]
    dt = float(np.median(np.diff(time)))
    n = int(math.floor((t1 - t0) / dt + 1e-9)) + 1
    tu = t0 + dt * np.arange(n)
    lin = [np.stack([np.interp(tu, time, a[:, k]) for k in range(a.shape[1])], 1) if a is not None and a.size else a
           for a in arrays_lin]
    idx = np.clip(np.searchsorted(time, tu, side="right") - 1, 0, len(time) - 1)
    zoh = [a[idx] if a is not None else None for a in arrays_zoh]
    return tu, lin, zoh


# ----------------------------------------------------------------------------- main entry
def load_log(path, model=None, mapping=None, *, ignore: Sequence[str] = (), resample: bool = False,
             max_jitter: float = 0.01, name: str | None = None) -> Log:
    """Load, map and validate one log.

    Args:
      path: ``.npz`` or ``.csv`` file (``.parquet`` is not supported).
      model: MJCF path / XML string / ``MjModel`` to check names and units against (required).
      mapping: :class:`LogMapping`, TOML path or dict (see module docstring), or None.
      ignore: extra column names to leave out explicitly (added to the mapping's ``ignore``).
      resample: put a jittery time axis onto a uniform grid instead of raising.
      max_jitter: allowed ``max|Δt − median Δt| / median Δt``.
      name: log name (default: the file stem).

    Returns:
      A :class:`Log` in model names and units. Raises :class:`LogError` on any problem.
    """
    from ddc.envs.base import load_model

    if model is None:
        raise ValueError("load_log needs the model (MJCF path, XML string or MjModel) to validate names and units")
    m = load_model(model)
    mp = load_mapping(mapping)
    ignore_set = set(mp.ignore) | set(ignore)
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"log file {str(p)!r} does not exist")
    suffix = p.suffix.lower()
    notes: list[str] = []
    jinfo = model_joint_info(m)
    act_names = _names(m, mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu)

    # ---- read into a uniform column dict {"time", "qpos:<j>[:k]", "qvel:<j>[:k]", "ctrl:<a>"}
    if suffix == ".npz":
        raw, _ = _read_npz(p)
        time = raw["time"]
        for k, arr in raw["extra"].items():
            if k not in ignore_set:
                raise LogError(f"{p}: unrecognised array {k!r} (shape {arr.shape}); map it, or list it in "
                               f"'ignore' to leave it out explicitly")
            notes.append(f"array {k!r} ignored as requested")
        cols: dict[str, np.ndarray] = {"time": time}

        def expand(arr, names, kind):
            # each named joint takes nq (qpos) or nv (qvel) consecutive columns
            out, c = {}, 0
            for jn in names:
                mj = mp.joints.get(jn, jn)
                if mj not in jinfo:
                    raise LogError(f"{p}: unknown joint {jn!r} in joint_names{_closest(mj, list(jinfo))}; "
                                   f"model joints: {list(jinfo)}")
                n = jinfo[mj][3] if kind == "qpos" else jinfo[mj][4]
                if c + n > arr.shape[1]:
                    raise LogError(f"{p}: mismatched lengths: {kind!r} has {arr.shape[1]} columns but "
                                   f"joint_names needs more (joint {jn!r} takes {n})")
                for k in range(n):
                    out[f"{kind}:{jn}" + (f":{k}" if n > 1 else "")] = arr[:, c + k]
                c += n
            if c != arr.shape[1]:
                raise LogError(f"{p}: mismatched lengths: {kind!r} has {arr.shape[1]} columns but its joint "
                               f"names account for {c}")
            return out

        cols.update(expand(raw["qpos"], raw["joint_names"], "qpos"))
        if raw["qvel"] is not None:
            cols.update(expand(raw["qvel"], raw["qvel_joint_names"], "qvel"))
        cols.update(raw["ctrl_cols"])
    elif suffix == ".csv":
        cols = _read_csv(p)
        if "time" not in cols:
            raise LogError(f"{p}: no 'time' column; columns are {list(cols)}")
    elif suffix == ".parquet":
        raise LogError(f"{p}: parquet logs are not supported; convert to .npz or .csv")
    else:
        raise LogError(f"{p}: unknown log format {suffix!r}; expected .npz or .csv")

    # ---- drop explicitly ignored columns, reject unknown kinds
    for c in list(cols):
        if c == "time":
            continue
        if c in ignore_set or c.split(":")[0] in ignore_set:
            notes.append(f"column {c!r} ignored as requested")
            del cols[c]
            continue
        kind = c.split(":")[0]
        if kind not in ("qpos", "qvel", "ctrl") or ":" not in c:
            raise LogError(f"{p}: unrecognised column {c!r}; expected time, qpos:<joint>, qvel:<joint>, "
                           f"ctrl:<actuator>, or list it in 'ignore' to leave it out explicitly")
    time = np.asarray(cols.pop("time"), float)
    T = time.shape[0]
    for c, a in cols.items():
        if a.shape[0] != T:
            raise LogError(f"{p}: mismatched lengths: column {c!r} has {a.shape[0]} rows, 'time' has {T}")
    if T < MIN_SAMPLES:
        raise LogError(f"{p}: only {T} samples; need at least {MIN_SAMPLES}")

    # ---- finite and monotonic time
    _check_finite(p, "time", time, None)
    dts = np.diff(time)
    if np.any(dts <= 0):
        i = int(np.argmax(dts <= 0))
        raise LogError(f"{p}: time is not strictly increasing: row {i + 1} has time {time[i + 1]:.9g} s "
                       f"after {time[i]:.9g} s at row {i}")
    for c, a in cols.items():
        _check_finite(p, c, a, time)

    # ---- names → model
    qpos_cols, qvel_cols, ctrl_map = [], [], {}
    seen = {}
    for c in cols:
        parts = c.split(":")
        kind, lname = parts[0], parts[1]
        k = int(parts[2]) if len(parts) > 2 else 0
        if kind == "ctrl":
            mname = mp.actuators.get(lname, lname)
            if mname not in act_names:
                raise LogError(f"{p}: unknown actuator {lname!r} in column {c!r}{_closest(mname, act_names)}; "
                               f"model actuators: {act_names}")
            if mname in ctrl_map:
                raise LogError(f"{p}: actuator {mname!r} appears twice ({ctrl_map[mname]!r} and {c!r})")
            ctrl_map[mname] = c
            continue
        mname = mp.joints.get(lname, lname)
        if mname not in jinfo:
            raise LogError(f"{p}: unknown joint {lname!r} in column {c!r}{_closest(mname, list(jinfo))}; "
                           f"model joints: {list(jinfo)}")
        n = jinfo[mname][3] if kind == "qpos" else jinfo[mname][4]
        if k >= n or (n > 1 and len(parts) < 3):
            raise LogError(f"{p}: column {c!r}: joint {mname!r} has {n} {kind} coordinate(s); "
                           f"use {kind}:{lname}" + (":<0..%d>" % (n - 1) if n > 1 else ""))
        key = (kind, mname, k)
        if key in seen:
            raise LogError(f"{p}: {kind} of joint {mname!r} (coordinate {k}) appears twice ({seen[key]!r}, {c!r})")
        seen[key] = c
        (qpos_cols if kind == "qpos" else qvel_cols).append((mname, k, c))
    missing = [a for a in act_names if a not in ctrl_map and a not in mp.fixed_ctrl]
    if missing:
        raise LogError(f"{p}: no ctrl for model actuator(s) {missing}; log them, map a column to them in "
                       f"[actuators], or give a constant in [fixed_ctrl]")
    bad_fixed = [a for a in mp.fixed_ctrl if a not in act_names]
    if bad_fixed:
        raise LogError(f"mapping: [fixed_ctrl] names unknown actuator(s) {bad_fixed}; model actuators: {act_names}")
    for jn, (_, kk, c) in [(x[0], x) for x in qvel_cols]:
        if not any(q[0] == jn for q in qpos_cols):
            raise LogError(f"{p}: column {c!r} gives velocities of joint {jn!r} without its positions; "
                           f"log qpos:{jn} too, or ignore the column")
    # every coordinate of a multi-coordinate joint must be present
    for kind, lst in (("qpos", qpos_cols), ("qvel", qvel_cols)):
        for jn in {x[0] for x in lst}:
            n = jinfo[jn][3] if kind == "qpos" else jinfo[jn][4]
            have = sorted(x[1] for x in lst if x[0] == jn)
            if have != list(range(n)):
                raise LogError(f"{p}: joint {jn!r} needs {n} {kind} columns, found coordinates {have}")
    # model order
    order = {n: i for i, n in enumerate(jinfo)}
    qpos_cols.sort(key=lambda x: (order[x[0]], x[1]))
    qvel_cols.sort(key=lambda x: (order[x[0]], x[1]))
    joints = tuple(dict.fromkeys(x[0] for x in qpos_cols))
    if not joints:
        raise LogError(f"{p}: no qpos columns; a log must measure the position of at least one joint")
    Q = np.stack([cols[c] for _, _, c in qpos_cols], 1).astype(float)
    V = np.stack([cols[c] for _, _, c in qvel_cols], 1).astype(float) if qvel_cols else np.zeros((T, 0))
    U = np.zeros((T, m.nu))
    for i, a in enumerate(act_names):
        if a in ctrl_map:
            U[:, i] = cols[ctrl_map[a]]
        else:
            U[:, i] = mp.fixed_ctrl[a]
            notes.append(f"actuator {a!r} absent from the log: ctrl held at {mp.fixed_ctrl[a]} ([fixed_ctrl])")
    unmeasured = [j for j in jinfo if j not in joints]
    if unmeasured:
        notes.append(f"joints not measured by the log: {unmeasured} (their window initial states are estimated)")

    # ---- units
    def unit_for(kind, jn):
        return mp.units.get(f"{kind}:{jn}", mp.units.get(kind))

    for i, (jn, k, c) in enumerate(qpos_cols):
        u = unit_for("qpos", jn)
        if u == "deg":
            if jinfo[jn][0] != _HINGE:
                raise LogError(f"mapping: [units] says degrees for {c!r} but joint {jn!r} is not a hinge")
            Q[:, i] *= DEG
            notes.append(f"{c}: converted from degrees to radians ([units])")
    for i, (jn, k, c) in enumerate(qvel_cols):
        u = unit_for("qvel", jn)
        if u in ("deg", "deg/s"):
            if jinfo[jn][0] != _HINGE:
                raise LogError(f"mapping: [units] says deg/s for {c!r} but joint {jn!r} is not a hinge")
            V[:, i] *= DEG
            notes.append(f"{c}: converted from deg/s to rad/s ([units])")

    # ---- time grid
    dt = float(np.median(dts))
    jitter = float(np.max(np.abs(dts - dt)) / dt)
    if jitter > max_jitter:
        if not resample:
            i = int(np.argmax(np.abs(dts - dt)))
            raise LogError(f"{p}: non-uniform sampling: step {i}->{i + 1} is {dts[i]:.6g} s against a median of "
                           f"{dt:.6g} s (relative jitter {jitter:.3g} > {max_jitter}); pass resample=True "
                           f"(--resample) to interpolate onto a uniform grid, or split the log at the gap")
        tu, (Q, V), (U,) = _resample(time, [Q, V], [U])
        notes.append(f"resampled onto a uniform {dt:.6g} s grid (max relative jitter was {jitter:.3g}): "
                     f"qpos/qvel linear interpolation, ctrl zero-order hold; {len(time)} -> {len(tu)} samples")
        time = tu
        T = len(time)

    # ---- velocity consistency where both are logged (hinge/slide)
    confirmed = set()  # (kept empty: a slope of 1 cannot tell radians from degrees-and-deg/s)
    vel_consistent = set()  # slope ~ 1: rad with rad/s, or deg with deg/s (then far outside any range)
    for i, (jn, k, c) in enumerate(qvel_cols):
        t = jinfo[jn][0]
        if t not in (_HINGE, _SLIDE):
            continue
        qi = next(ii for ii, x in enumerate(qpos_cols) if x[0] == jn)
        dq = np.gradient(Q[:, qi], dt)
        v = V[:, i]
        vv = float(np.dot(v, v))
        if vv <= 0 or np.std(dq) < 1e-9:
            continue
        slope = float(np.dot(v, dq) / vv)
        corr = float(np.corrcoef(v, dq)[0, 1]) if np.std(v) > 0 else 0.0
        if abs(corr) < 0.5:
            notes.append(f"{c}: velocity/position consistency not checked (weak correlation {corr:.2f} between "
                         f"qvel and d(qpos)/dt)")
            continue
        stated = unit_for("qvel", jn) is not None and unit_for("qpos", jn) is not None
        if stated:
            continue
        if t == _HINGE and abs(math.log(abs(slope) / (1 / DEG))) < math.log(1.3):
            raise LogError(f"{p}: d(qpos:{jn})/dt is {slope:.3g} x qvel:{jn}: positions look like degrees while "
                           f"velocities are rad/s; set [units] \"qpos:{jn}\" = \"deg\"")
        if t == _HINGE and abs(math.log(abs(slope) / DEG)) < math.log(1.3):
            raise LogError(f"{p}: d(qpos:{jn})/dt is {slope:.3g} x qvel:{jn}: velocities look like deg/s while "
                           f"positions are rad; set [units] \"qvel:{jn}\" = \"deg/s\"")
        if not (0.5 < slope < 2.0):
            raise LogError(f"{p}: qvel:{jn} is inconsistent with d(qpos:{jn})/dt (least-squares ratio {slope:.3g}, "
                           f"expected ~1): wrong units, scale or sign? State both in [units] to skip this check")
        vel_consistent.add(jn)

    # ---- degrees-looking positions (hinges), unless the unit was stated
    for i, (jn, k, c) in enumerate(qpos_cols):
        t, _, _, _, _, limited, rng = jinfo[jn]
        if t != _HINGE or unit_for("qpos", jn) is not None or jn in confirmed:
            continue
        q = Q[:, i]
        qmax = float(np.max(np.abs(q)))
        if limited:
            lo, hi = rng
            # A real robot can pass a soft joint limit a little (a slipping quadruped's hip did by
            # 0.18 rad): where qvel agrees with d(qpos)/dt, only a full range width beyond the limit
            # counts; degrees sit far beyond that (x 57).
            marg = (hi - lo) if jn in vel_consistent else max(0.1, 0.1 * (hi - lo))
            outside = (q < lo - marg) | (q > hi + marg)
            if outside.any() and np.all((q * DEG >= lo - marg) & (q * DEG <= hi + marg)):
                r = int(np.argmax(outside))
                raise LogError(f"{p}: column {c!r} looks like degrees: {q[r]:.4g} at row {r} is outside the joint "
                               f"range [{lo:.4g}, {hi:.4g}] rad while every value times pi/180 is inside; set "
                               f"[units] \"qpos:{jn}\" = \"deg\" (or \"rad\" if it really is radians)")
        if 2 * math.pi < qmax <= 360.0:
            raise LogError(f"{p}: column {c!r} looks like degrees: max |qpos| = {qmax:.4g} > 2*pi rad but <= 360; "
                           f"set [units] \"qpos:{jn}\" = \"deg\", or \"rad\" if the joint really turns more than "
                           f"a full revolution")

    # ---- velocities for position-only joints
    full_qvel_cols, est = [], []
    Vfull = []
    vf = None
    for jn in joints:
        nvj = jinfo[jn][4]
        have = [ii for ii, x in enumerate(qvel_cols) if x[0] == jn]
        if have:
            for ii in have:
                full_qvel_cols.append((jn, qvel_cols[ii][1]))
                Vfull.append(V[:, ii])
                est.append(False)
            continue
        if jinfo[jn][0] not in (_HINGE, _SLIDE):
            raise LogError(f"{p}: joint {jn!r} ({'free' if jinfo[jn][0] == _FREE else 'ball'}) has positions but no "
                           f"velocities; log qvel:{jn}:<0..{nvj - 1}> (quaternion differentiation is not estimated)")
        qi = next(ii for ii, x in enumerate(qpos_cols) if x[0] == jn)
        Vfull.append(savgol_velocity(Q[:, qi:qi + 1], dt, mp.velocity_window, mp.velocity_polyorder)[:, 0])
        full_qvel_cols.append((jn, 0))
        est.append(True)
        vf = {"method": "savitzky_golay", "window": mp.velocity_window, "polyorder": mp.velocity_polyorder,
              "deriv": 1, "mode": "interp", "phase": "zero (centred, non-causal)", "dt": dt}
    if any(est):
        notes.append(f"velocities estimated for {[c[0] for c, e in zip(full_qvel_cols, est) if e]} by a "
                     f"Savitzky-Golay derivative (window {mp.velocity_window}, polyorder {mp.velocity_polyorder})")
    Vout = np.stack(Vfull, 1) if Vfull else np.zeros((T, 0))
    return Log(name=name or p.stem, time=time, qpos=Q, qvel=Vout, ctrl=U, joints=joints,
               qpos_cols=tuple((j, k) for j, k, _ in qpos_cols), qvel_cols=tuple(full_qvel_cols),
               qvel_estimated=tuple(est), actuators=tuple(act_names), notes=notes, velocity_filter=vf,
               source=str(p))


def save_npz(path, time, qpos, ctrl, joint_names, actuator_names, qvel=None, **extra) -> Path:
    """Write a log in the ``.npz`` format above (helper for tests and tools)."""
    arrays = {"time": np.asarray(time, float), "qpos": np.asarray(qpos, float), "ctrl": np.asarray(ctrl, float),
              "joint_names": np.asarray(list(joint_names), dtype=str),
              "actuator_names": np.asarray(list(actuator_names), dtype=str)}
    if qvel is not None:
        arrays["qvel"] = np.asarray(qvel, float)
    arrays.update({k: np.asarray(v) for k, v in extra.items()})
    p = Path(path)
    np.savez(p, **arrays)
    return p


def save_csv(path, time, qpos, ctrl, joint_names, actuator_names, qvel=None) -> Path:
    """Write a log in the ``.csv`` format above (hinge/slide joints)."""
    header = ["time"] + [f"qpos:{j}" for j in joint_names]
    cols = [np.asarray(time, float)] + [np.asarray(qpos, float)[:, i] for i in range(len(joint_names))]
    if qvel is not None:
        header += [f"qvel:{j}" for j in joint_names]
        cols += [np.asarray(qvel, float)[:, i] for i in range(len(joint_names))]
    header += [f"ctrl:{a}" for a in actuator_names]
    cols += [np.asarray(ctrl, float)[:, i] for i in range(len(actuator_names))]
    p = Path(path)
    with open(p, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in np.stack(cols, 1):
            w.writerow([repr(float(x)) for x in row])
    return p
