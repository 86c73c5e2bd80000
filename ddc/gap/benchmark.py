r"""Withheld-effect benchmark for ``ddc.gap.diagnose``: plant, labels, scorer, report.

Pipeline (``ddc gap benchmark --systems pendulum,cartpole --cases N --seed S --out DIR``)
-----------------------------------------------------------------------------------------
1. **Plan.** For each system, ``N`` cases cycle through the kinds *single* in-library effect
   (60 %), *none* (15 %), *not in library* (15 %) and *double* (10 %); single effects go round
   robin over the effects that apply to that system (seeded order), so small runs still cover the
   library. Magnitudes are drawn from ``numpy.random.default_rng([seed, case])`` inside ranges that
   scale with the system (actuator force, joint inertia, body mass; see ``_sample_effect``).
2. **Generate.** :class:`ddc.gap.plant.Plant` simulates the case (MuJoCo C, finer step, tight
   solver, encoder quantization and noise) under a random smooth excitation. It writes
   ``DIR/cases/<id>/log.npz`` and ``case.json`` (the nominal model path and the log paths, relative
   to the case folder, :func:`load_case`: the only inputs the diagnosis gets) and the ground truth into ``DIR/labels.json``, which the
   diagnosis never reads.
3. **Diagnose.** ``ddc.gap.diagnose(model, logs)`` per case; its answer is reduced to a
   :class:`Prediction` (``DIR/predictions/<id>.json``). Cases already there are skipped, so an
   interrupted run resumes.
4. **Score** (:func:`score`): top-1 / top-2 accuracy on single effects, a confusion matrix
   (JSON + PNG), relative error of the fitted magnitude when the top-1 effect is right, the median
   held-out shrink :math:`1 - e_{after}/e_{before}`, and the false-attribution rate on *none* and
   *not-in-library* cases (the diagnosis claims an in-library effect explains the gap). Writes
   ``DIR/results.json`` and ``DIR/results.md``.

Scoring rules (also in the Markdown)
------------------------------------
* predicted label = the diagnosis' ``best_effect`` if it names an effect (``"pair"`` when it
  names two), else its verdict (``none``: no significant gap, ``unexplained``: a gap no library
  effect accounts for);
* top-1 correct: predicted label == true effect; top-2 correct: the true effect is among the
  first two ranked effects (the best effect's members first, then the ranking) and the verdict is
  not ``none``;
* held-out shrink: of the explanation the diagnosis chose (0 for none/unexplained), and separately
  of the true effect's own fit;
* double cases: "both in top-2" and "one of them in the chosen explanation";
* false attribution: verdict ``explained`` on a *none* or *not-in-library* case;
* also reported, never instead: top-1 on *detectable* cases (the injection moves the nominal
  model's window error to >= 2x that of the system's *none* cases, :func:`detectability`) and
  top-1 counting exact physical aliases (:data:`ALIASES`, e.g. a payload at a pendulum bob is
  exactly a gain change).

Systems (:data:`SYSTEMS`): pendulum, cartpole, arm (``assets/planar_arm_2.xml``, horizontal),
rc_car, spot; the colleagues' robot models are used when present, the benchmark's own
``assets/gap/bench_*.xml`` otherwise (the model path is in every label and result).
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import mujoco
import numpy as np

from ddc._json import finite_or_nan, jsonable
from ddc._paths import ASSETS, ROOT
from ddc.gap import plant as P

KINDS = ("single", "none", "not_in_library", "double")
_PATTERN = ("single", "none", "single", "not_in_library", "single", "single", "double", "single",
            "none", "single", "not_in_library", "single", "single", "none", "single",
            "not_in_library", "single", "double", "single", "single")  # 12/3/3/2 of 20
PRED_EXTRA = ("none", "unexplained")
PRED_COLS = ("pair", "none", "unexplained")
TRUE_EXTRA = ("none", "not_in_library")
PRIMARY = {  # label key holding each effect's main magnitude (for the relative error)
    "joint_coulomb_friction": "frictionloss", "joint_viscous_damping": "damping",
    "armature": "armature", "ground_friction": "mu", "actuator_gain": "gain",
    "actuator_delay": "delay_s", "actuator_saturation": "force_limit", "actuator_bias": "force_bias",
    "backlash": "gap", "body_mass": "added_mass", "com_offset": "offset_norm",
    "sensor_bias": "bias", "external_disturbance": "peak",
}


# ============================================================================ systems
@dataclass(frozen=True)
class System:
    """A benchmark system.

    Attributes:
      name: system name (``--systems``).
      assets: candidate MJCF files, first existing one wins (colleagues' robot models first, the
        benchmark's own ``assets/gap/bench_*.xml`` as fallback).
      log_dt: log period [s]; duration: log length [s].
      effects: in-library effect -> targets it may act on (joint/actuator/body names or geom lists).
      extras: not-in-library effect -> joints.
      excitation: ``"multisine"`` (open loop), ``"cart"`` (multisine + centring PD on the cart),
        ``"tracking"`` (joint PD on a random smooth reference), ``"car"`` (throttle/steering),
        ``"spot"`` (velocity commands through spot's own controller, torques logged).
      qpos0: optional initial ``qpos`` (None: the model's ``qpos0``).
      amplitude: excitation amplitude as a fraction of the control half-range.
    """

    name: str
    assets: tuple
    log_dt: float
    duration: float
    effects: Mapping
    extras: Mapping
    excitation: str = "multisine"
    qpos0: tuple | None = None
    amplitude: float = 0.8

    def xml(self) -> Path:
        for a in self.assets:
            p = ASSETS / a
            if p.exists():
                return p
        raise FileNotFoundError(f"system {self.name!r}: none of {self.assets} exists under {ASSETS}")


def _systems() -> dict[str, System]:
    j1 = ("joint_coulomb_friction", "joint_viscous_damping", "armature", "sensor_bias", "external_disturbance", "backlash")
    act = ("actuator_gain", "actuator_delay", "actuator_saturation", "actuator_bias")
    S = {}
    S["pendulum"] = System(
        "pendulum", ("pendulum.xml", "gap/bench_pendulum.xml"), 0.01, 20.0,
        # no body_mass on pendulum.xml: a payload at the bob's COM scales I = m l^2 and m g l alike, so
        # q'' = u / ((m + dm) l^2) - (g / l) sin q is exactly actuator_gain k = m / (m + dm): no data can
        # tell them apart (bench_pendulum's uniform rod is not exactly aliased, but keep the lists equal)
        effects={**{e: ("hinge",) for e in j1}, **{e: ("torque", "motor") for e in act},
                 "com_offset": ("pole", "link")},
        extras={e: ("hinge",) for e in P.EXTRA_EFFECTS}, amplitude=0.9)
    S["cartpole"] = System(
        "cartpole", ("cartpole_friction.xml", "gap/bench_cartpole.xml"), 0.01, 20.0,
        effects={"joint_coulomb_friction": ("slider", "hinge", "pole_hinge"),
                 "joint_viscous_damping": ("slider", "hinge", "pole_hinge"),
                 "armature": ("slider",), "sensor_bias": ("slider", "hinge", "pole_hinge"),
                 "external_disturbance": ("slider", "hinge", "pole_hinge"), "backlash": ("slider",),
                 **{e: ("force", "cart_motor") for e in act},
                 # body_mass on the cart is exactly armature on the (horizontal) slider: only the pole's
                 "body_mass": ("pole",), "com_offset": ("pole",)},
        extras={e: ("slider", "hinge", "pole_hinge") for e in P.EXTRA_EFFECTS},
        excitation="cart", amplitude=0.6)
    arm_j = ("joint1", "joint2", "shoulder", "elbow")
    S["arm"] = System(
        "arm", ("planar_arm_2.xml", "gap/bench_arm2.xml"), 0.01, 20.0,
        # no sensor_bias: a horizontal arm's dynamics do not depend on q1 and only weakly on q2 (through
        # M(q2)); under tracking feedback a 0.1 rad elbow offset moves the nominal window error by < 1 mrad
        effects={**{e: arm_j for e in j1 if e != "sensor_bias"},
                 **{e: ("joint1", "joint2", "shoulder_motor", "elbow_motor") for e in act},
                 # a payload on link1 of a horizontal arm only adds dm r^2 to M11, exactly armature[joint1]
                 "body_mass": ("link2", "fore"), "com_offset": ("link2", "link1", "fore", "upper")},
        extras={e: arm_j for e in P.EXTRA_EFFECTS}, excitation="tracking", amplitude=0.6)
    S["rc_car"] = System(
        "rc_car", ("rc_car.xml", "gap/bench_car.xml"), 0.01, 15.0,
        effects={"ground_friction": ("__wheels_and_floor__",),
                 **{e: ("drive_rl", "drive_rr", "servo_fl", "throttle", "steering") for e in act},
                 "body_mass": ("chassis",), "com_offset": ("chassis",),
                 "joint_viscous_damping": ("spin_rl", "spin_rr", "rl_axle", "rr_axle"),
                 "joint_coulomb_friction": ("spin_rl", "spin_rr", "rl_axle", "rr_axle"),
                 "sensor_bias": ("steer_fl", "fl_steer"),
                 "external_disturbance": ("root",)},
        extras={"quadratic_drag": ("spin_rl", "spin_rr", "rl_axle", "rr_axle"),
                "stribeck_friction": ("spin_rl", "spin_rr", "rl_axle", "rr_axle")},
        excitation="car")
    S["spot"] = System(
        # 16 s: with 0.3 s windows and 30 % held out, 8 s gave 8 held-out windows; the significance
        # test needs >= 7 (diagnose.heldout_power_note) and has little power near that
        "spot", ("spot.xml",), 0.005, 16.0,
        effects={"ground_friction": ("__feet_and_floor__",), "body_mass": ("trunk",),
                 "com_offset": ("trunk",), "external_disturbance": ("root",),
                 "actuator_gain": ("fl_kn", "hr_kn", "fr_hy"), "actuator_delay": ("fl_kn", "hr_hy"),
                 "joint_viscous_damping": ("fl_kn", "hr_kn"), "joint_coulomb_friction": ("fl_kn", "hr_kn"),
                 "sensor_bias": ("fl_hy", "hr_kn")},
        extras={"joint_spring": ("fl_kn", "hr_kn"), "quadratic_drag": ("fl_hy",)},
        excitation="spot")
    return S


SYSTEMS = _systems()
# the issue asks specifically for slippery ground and a heavier payload on spot: weight them up
SPOT_FOCUS = ("ground_friction", "body_mass")


def _resolve(m: mujoco.MjModel, obj, names: Sequence[str]) -> list[str]:
    return [n for n in names if mujoco.mj_name2id(m, obj, n) >= 0]


def applicable(system: System, m: mujoco.MjModel) -> tuple[dict, dict]:
    """Effects (and their targets) that exist in the resolved model ``m``."""
    eff, ext = {}, {}
    for e, targets in system.effects.items():
        if e in ("ground_friction",):
            if _contact_geoms(m):
                eff[e] = targets
            continue
        obj = {"body_mass": mujoco.mjtObj.mjOBJ_BODY, "com_offset": mujoco.mjtObj.mjOBJ_BODY}.get(
            e, mujoco.mjtObj.mjOBJ_ACTUATOR if e.startswith("actuator_") else mujoco.mjtObj.mjOBJ_JOINT)
        t = _resolve(m, obj, targets)
        if e == "backlash":
            t = [j for j in t if P._joint_actuators(m, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j))]
        if e.startswith("actuator_"):
            t = [a for a in t if abs(m.actuator_gainprm[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a), 0]) > 0]
        if t:
            eff[e] = tuple(t)
    for e, targets in system.extras.items():
        t = _resolve(m, mujoco.mjtObj.mjOBJ_JOINT, targets)
        if t:
            ext[e] = tuple(t)
    return eff, ext


def _contact_geoms(m: mujoco.MjModel) -> list[str]:
    """Names of the geoms on both sides of every possible contact (feet/tires and floor)."""
    names = set()
    for a in range(m.ngeom):
        for b in range(a + 1, m.ngeom):
            ca = (m.geom_contype[a] & m.geom_conaffinity[b]) or (m.geom_contype[b] & m.geom_conaffinity[a])
            if ca and m.geom_bodyid[a] != m.geom_bodyid[b]:
                for g in (a, b):
                    n = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
                    if n:
                        names.add(n)
    return sorted(names)


# ============================================================================ scales & sampling
def _scales(m: mujoco.MjModel, system: System) -> dict:
    """Per-joint torque and inertia scales, per-actuator force scale, per-body mass/length."""
    minv = P.diag_inertia(m, _initial_qpos(system, m))
    tau, inertia = {}, {}
    for j in range(m.njnt):
        n = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        dof = m.jnt_dofadr[j]
        inertia[n] = float(minv[dof])
        acts = P._joint_actuators(m, j)
        if acts:
            a = acts[0]
            tau[n] = float(abs(m.actuator_gear[a, 0])) * _actuator_force(m, a)
        else:  # passive joint: its gravity-torque scale, or the inertia at 1 rad/s² otherwise
            b = m.jnt_bodyid[j]
            g = float(np.linalg.norm(m.opt.gravity))
            mass = float(m.body_subtreemass[b])
            d = mujoco.MjData(m)
            mujoco.mj_forward(m, d)
            lever = float(np.linalg.norm(d.subtree_com[b] - d.xanchor[j]))
            tau[n] = max(mass * g * lever, inertia[n] * 10.0) if m.jnt_type[j] == P._HINGE else max(mass * g, 1.0)
    force = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a): _actuator_force(m, a) for a in range(m.nu)}
    speed = {}
    for j in range(m.njnt):
        n = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        # typical speed [rad/s | m/s]: drive wheels spin fast, everything else moves at ~2 rad/s or 0.5 m/s
        speed[n] = 50.0 if any(k in n for k in ("spin", "axle")) else (0.5 if m.jnt_type[j] == P._SLIDE else 2.0)
    body = {}
    for b in range(1, m.nbody):
        n = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b]
        size = max([float(m.geom_rbound[g]) for g in geoms] + [float(np.linalg.norm(m.body_ipos[b])), 0.02])
        body[n] = {"mass": float(m.body_mass[b]), "length": size}
    return {"tau": tau, "inertia": inertia, "force": force, "body": body, "speed": speed}


def _actuator_force(m: mujoco.MjModel, a: int) -> float:
    """Largest force the actuator can exert [N·m | N]: its force range, else gain × ctrl range."""
    if m.actuator_forcelimited[a] and m.actuator_forcerange[a, 1] > m.actuator_forcerange[a, 0]:
        return float(np.max(np.abs(m.actuator_forcerange[a])))
    if m.actuator_ctrllimited[a]:
        return float(abs(m.actuator_gainprm[a, 0]) * np.max(np.abs(m.actuator_ctrlrange[a])))
    return 1.0


def _initial_qpos(system: System, m: mujoco.MjModel) -> np.ndarray:
    q = np.array(m.qpos0, float)
    if system.name == "cartpole" and m.njnt >= 2:
        j = m.jnt_qposadr[1]
        # colleagues' cartpole has theta = 0 upright; start hanging (stable) there
        if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "hinge") >= 0:
            q[j] = np.pi
    if system.name == "spot":
        q = np.array(_spot_env(str(system.xml())).q_stand, float)
    return q


@functools.lru_cache(maxsize=4)
def _spot_env(xml: str):
    """Spot's env (its leg geometry, trot gains, standing pose); built once per process (slow)."""
    from ddc.envs.spot import SpotEnv

    return SpotEnv(model=xml)


def _u(rng, lo, hi, signed=False):
    v = float(rng.uniform(lo, hi))
    return v * (1 if not signed or rng.random() < 0.5 else -1)


def _sample_effect(name: str, target: str, m: mujoco.MjModel, sc: dict, system: System,
                   rng: np.random.Generator, duration: float) -> dict:
    """One injection with a random magnitude. Ranges (fractions of the system's scales) are
    chosen large enough to be visible in a log of ``duration`` s and small enough to be plausible."""
    inj: dict[str, Any] = {"name": name}
    if name in ("joint_coulomb_friction", "joint_viscous_damping", "armature", "sensor_bias", "backlash",
                "external_disturbance") or name in P.EXTRA_EFFECTS:
        inj["joint"] = target
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, target)
    is_slide = j >= 0 and m.jnt_type[j] == P._SLIDE
    tau = sc["tau"].get(target, 1.0)
    I = sc["inertia"].get(target, 1.0)
    if name == "joint_coulomb_friction":
        inj["frictionloss"] = _u(rng, 0.06, 0.2) * tau
        inj["nominal"] = float(m.dof_frictionloss[m.jnt_dofadr[j]])
    elif name == "joint_viscous_damping":
        v = sc["speed"].get(target, 2.0)
        if v > 10:  # a drive wheel: b v = 20..60 % of the drive torque at a typical speed
            inj["damping"] = _u(rng, 0.2, 0.6) * tau / v
        else:
            inj["damping"] = _u(rng, 0.3, 1.5) * I  # decay time constant I/b in [0.7, 3.3] s
        inj["nominal"] = float(m.dof_damping[m.jnt_dofadr[j]])
    elif name == "armature":
        inj["armature"] = _u(rng, 0.25, 0.7) * I
        inj["nominal"] = float(m.dof_armature[m.jnt_dofadr[j]])
    elif name == "sensor_bias":
        inj["bias"] = _u(rng, 0.01, 0.03, True) if is_slide else _u(rng, 0.03, 0.1, True)
    elif name == "backlash":
        inj["gap"] = _u(rng, 0.005, 0.015) if is_slide else _u(rng, 0.02, 0.06)
    elif name == "external_disturbance":
        if m.jnt_type[j] == P._FREE:
            inj["dof"] = int(rng.integers(0, 2))  # a horizontal push on the floating base
            total = float(m.body_subtreemass[m.jnt_bodyid[j]])
            amp = _u(rng, 0.3, 0.6, True) * total * 9.81 * (0.5 if system.name == "spot" else 1.0)
        else:
            amp = _u(rng, 0.5, 1.2, True) * tau
        n_p = int(rng.integers(1, 3))
        pulses = []
        for k in range(n_p):
            w = _u(rng, 0.15, 0.4)
            lo, hi = duration * k / n_p + 0.5, duration * (k + 1) / n_p - w - 0.5
            pulses.append({"amplitude": amp * (1 if k == 0 else float(np.sign(rng.standard_normal()))),
                           "t0": float(rng.uniform(lo, max(hi, lo + 1e-3))), "width": w})
        inj["pulses"] = pulses
        inj["peak"] = abs(amp)
    elif name.startswith("actuator_"):
        inj["actuator"] = target
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, target)
        F = sc["force"].get(target, 1.0)
        if name == "actuator_gain":
            inj["gain"] = _u(rng, 0.6, 0.8) if rng.random() < 0.5 else _u(rng, 1.2, 1.4)
        elif name == "actuator_delay":
            # a latency of the whole command path (bus + firmware), like real robots; whole log
            # samples plus a fraction of one, a multiple of 0.1 ms
            inj["actuator"] = "*"
            k = int(rng.integers(2, 6))
            inj["delay_s"] = round((k + float(rng.uniform(0, 1))) * system.log_dt / 1e-4) * 1e-4
        elif name == "actuator_saturation":
            # placeholder: generate_case sets the limit from the forces of this very experiment
            inj["force_limit"] = _u(rng, 0.35, 0.6) * F * system.amplitude
        elif name == "actuator_bias":
            half = 0.5 * float(np.diff(m.actuator_ctrlrange[a])[0]) if m.actuator_ctrllimited[a] else 1.0
            inj["bias"] = _u(rng, 0.06, 0.15, True) * half
            inj["force_bias"] = inj["bias"] * float(m.actuator_gainprm[a, 0])  # N·m | N at the actuator
    elif name == "ground_friction":
        geoms = _contact_geoms(m)
        inj["geoms"] = geoms
        mu0 = float(np.max(m.geom_friction[[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in geoms], 0]))
        inj["nominal"] = mu0
        inj["mu"] = _u(rng, 0.3, 0.55) * mu0 if system.name == "spot" else _u(rng, 0.25, 0.5) * mu0
    elif name == "body_mass":
        inj["body"] = target
        mb = sc["body"][target]["mass"]
        inj["added_mass"] = _u(rng, 0.15, 0.35) * float(m.body_subtreemass[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, target)]) \
            if system.name == "spot" else _u(rng, 0.2, 0.5) * mb
        inj["nominal"] = mb
    elif name == "com_offset":
        inj["body"] = target
        L = sc["body"][target]["length"]
        r = rng.standard_normal(3)
        if system.name in ("spot", "rc_car"):
            r[2] *= 0.2  # mostly a horizontal shift of the trunk/chassis load
        r /= np.linalg.norm(r)
        k = {"spot": _u(rng, 0.1, 0.25), "rc_car": _u(rng, 0.2, 0.4)}.get(system.name) or _u(rng, 0.15, 0.4)
        inj["offset"] = (k * L * r).tolist()
        inj["offset_norm"] = k * L
    elif name == "joint_spring":
        qa = m.jnt_qposadr[j]
        inj["stiffness"] = _u(rng, 0.5, 2.0) * tau  # N·m/rad: tau at 0.5..2 rad
        inj["qref"] = float(m.qpos0[qa] + _u(rng, 0.1, 0.4, True))
        if system.name == "spot":
            inj["stiffness"] = _u(rng, 0.1, 0.3) * tau
            inj["qref"] = float(_initial_qpos(system, m)[qa] + _u(rng, 0.1, 0.3, True))
    elif name == "stribeck_friction":
        inj["static"] = _u(rng, 0.1, 0.25) * tau
        inj["v_s"] = _u(rng, 0.05, 0.2) * sc["speed"].get(target, 2.0) / 2.0
    elif name == "quadratic_drag":
        # c v|v| equals 0.15..0.5 tau at the joint's typical speed
        v = sc["speed"].get(target, 0.5 if is_slide else 2.0)
        inj["coef"] = _u(rng, 0.15, 0.5) * tau / v ** 2
    elif name == "cogging_torque":
        inj["amplitude"] = _u(rng, 0.05, 0.15) * tau
        inj["n"] = int(rng.integers(4, 13)) if not is_slide else float(rng.uniform(20, 60))
        inj["phase"] = _u(rng, 0, 2 * np.pi)
    return inj


# ============================================================================ planning
@dataclass(frozen=True)
class CaseSpec:
    case_id: str
    system: str
    index: int
    kind: str
    seed: int


def plan(systems: Sequence[str], n_cases: int, seed: int) -> list[CaseSpec]:
    """Deterministic case list: ``n_cases`` per system, kinds from :data:`_PATTERN`."""
    out = []
    for s in systems:
        if s not in SYSTEMS:
            raise ValueError(f"unknown system {s!r}; available: {sorted(SYSTEMS)}")
        for i in range(n_cases):
            out.append(CaseSpec(f"{s}-{seed}-{i:03d}", s, i, _PATTERN[i % len(_PATTERN)], seed))
    return out


def _stable_int(s: str) -> int:
    """A process-independent integer of a string (``hash`` of ``str`` is salted per process)."""
    return sum(ord(c) * 31 ** i for i, c in enumerate(s)) % 2**31


def _choose_effects(spec: CaseSpec, eff: dict, ext: dict, rng: np.random.Generator) -> list[tuple[str, str]]:
    names = sorted(eff)
    order = list(np.random.default_rng([spec.seed, 7, _stable_int(spec.system)]).permutation(names))
    if spec.system == "spot":  # weight the two spot scenarios up
        order = [e for e in SPOT_FOCUS if e in eff] + [e for e in order if e not in SPOT_FOCUS] + \
            [e for e in SPOT_FOCUS if e in eff]
    n_single = sum(1 for k in _PATTERN[: spec.index % len(_PATTERN)] if k == "single") + \
        (spec.index // len(_PATTERN)) * sum(1 for k in _PATTERN if k == "single")
    if spec.kind == "none":
        return []
    if spec.kind == "single":
        e = str(order[n_single % len(order)])
        return [(e, str(rng.choice(eff[e])))]
    if spec.kind == "double":
        e1, e2 = rng.choice(names, 2, replace=False)
        return [(str(e1), str(rng.choice(eff[e1]))), (str(e2), str(rng.choice(eff[e2])))]
    e = str(rng.choice(sorted(ext)))
    return [(e, str(rng.choice(ext[e])))]


# ============================================================================ excitation/run
def _excite(system: System, m: mujoco.MjModel, rng: np.random.Generator, N: int):
    """``(u_ff [N, nu] or None, controller or None)`` for the system's excitation type."""
    lo = np.where(m.actuator_ctrllimited, m.actuator_ctrlrange[:, 0], -1.0)
    hi = np.where(m.actuator_ctrllimited, m.actuator_ctrlrange[:, 1], 1.0)
    dt = system.log_dt
    if system.excitation == "multisine":
        return P.multisine(rng, N, dt, lo, hi, amplitude=system.amplitude), None
    if system.excitation == "cart":
        u = P.multisine(rng, N, dt, lo, hi, amplitude=system.amplitude, f_min=0.2, f_max=2.5)
        qa, da = m.jnt_qposadr[0], m.jnt_dofadr[0]
        half = float(np.max(np.abs(hi)))
        kp, kd = 0.4 * half, 0.3 * half  # keeps the cart within ~1 m of the centre

        def ctrl(t, qpos, qvel, act):
            out = np.zeros(m.nu)
            out[0] = -kp * qpos[qa] - kd * qvel[da]
            return out

        return u, ctrl
    if system.excitation == "tracking":
        # a joint-space PD tracking a random smooth reference (how arms are excited in practice:
        # open-loop torques would spin a horizontal arm up without bound)
        hinge = [j for j in range(m.njnt) if m.jnt_type[j] in (P._HINGE, P._SLIDE)]
        qa = np.array([m.jnt_qposadr[j] for j in hinge])
        da = np.array([m.jnt_dofadr[j] for j in hinge])
        act_of = np.array([P._joint_actuators(m, j)[0] for j in hinge])
        ref = P.multisine(rng, N, dt, -np.ones(len(hinge)), np.ones(len(hinge)), amplitude=system.amplitude,
                          f_min=0.1, f_max=0.6, rest_fraction=0.15, noise_fraction=0.2)
        tau_max = hi[act_of]
        I = P.diag_inertia(m)[da]
        wn = 2 * np.pi * 1.5  # 1.5 Hz closed-loop bandwidth, well damped
        kp, kd = I * wn ** 2, 2 * 0.7 * I * wn
        kp = np.minimum(kp, tau_max / 0.3)  # saturate only beyond 0.3 rad of error

        def ctrl(t, qpos, qvel, act):
            k = min(int(round(t / dt)), N - 1)
            out = np.zeros(m.nu)
            out[act_of] = kp * (ref[k] - qpos[qa]) - kd * qvel[da]
            return out

        return None, ctrl
    if system.excitation == "car":
        u = np.zeros((N, m.nu))
        names = P.actuator_names(m)
        drive = [a for a, n in enumerate(names) if any(k in n for k in ("throttle", "drive"))]
        steer = [a for a, n in enumerate(names) if any(k in n for k in ("steer", "servo"))]
        # mostly forward with braking phases: a slow random throttle, a faster random steering
        base = P.multisine(rng, N, dt, [-1.0], [1.0], amplitude=0.9, f_min=0.05, f_max=0.5, rest_fraction=0.1)[:, 0]
        thr = np.clip(0.35 + 0.65 * base, -1.0, 1.0)
        st = P.multisine(rng, N, dt, [-1.0], [1.0], amplitude=0.8, f_min=0.1, f_max=1.0, rest_fraction=0.1)[:, 0]
        for a in drive:
            u[:, a] = 0.5 * (hi[a] + lo[a]) + 0.5 * (hi[a] - lo[a]) * thr * (0.6 if hi[a] > 10 else 1.0)
        for a in steer:
            u[:, a] = 0.5 * (hi[a] + lo[a]) + 0.5 * (hi[a] - lo[a]) * st
        return np.clip(u, lo, hi), None
    if system.excitation == "spot":
        return None, _spot_controller(m, rng, N, dt)
    raise ValueError(f"unknown excitation {system.excitation!r}")


def _spot_controller(m: mujoco.MjModel, rng: np.random.Generator, N: int, dt: float):
    """Spot's own controller (the env's ``ctrl_from_action`` hook, ``ddc/envs/spot.py``) run at the
    log rate on *measured* states, fed with piecewise-constant random velocity commands (new one every
    2 s). The logged ``ctrl`` is what the nominal MJCF consumes: the 12 joint torques held over the
    sample, then the env's pseudo-actuator inputs (command filter / integrator rates, no force)."""
    env = _spot_env(str(SYSTEMS["spot"].xml()))
    T = N * dt
    n_seg = max(1, int(np.ceil(T / 2.0)))
    cmds = np.stack([[rng.uniform(-0.3, 0.8), rng.uniform(-0.2, 0.2), rng.uniform(-0.4, 0.4)] for _ in range(n_seg)])
    cmds[0] = [rng.uniform(0.2, 0.5), 0.0, 0.0]
    f = _spot_ctrl_fn(str(SYSTEMS["spot"].xml()))

    def ctrl(t, qpos, qvel, act):
        c = cmds[min(int(t // 2.0), n_seg - 1)]
        x = np.concatenate([qpos, qvel, act, [t]])
        return np.asarray(f(x, c), float)

    return ctrl


@functools.lru_cache(maxsize=4)
def _spot_ctrl_fn(xml: str):
    import jax

    env = _spot_env(xml)
    info = env.init_info()
    return jax.jit(lambda x, u: env.ctrl_from_action(env.mjx_model, env.unpack(x), u, info))


def _actuator_forces(plant: P.Plant, run: P.PlantRun) -> np.ndarray:
    """Actuator forces ``[N, nu]`` at the log samples of a plant run (true states, commanded ctrl)."""
    m = plant.m
    d = mujoco.MjData(m)
    out = np.zeros((run.trace["plant_qpos"].shape[0], m.nu))
    for k in range(out.shape[0]):
        d.qpos[:] = run.trace["plant_qpos"][k]
        d.qvel[:] = 0.0
        d.qvel[plant.pm.qvel_idx] = run.trace["qvel"][k]
        d.ctrl[:] = run.log["ctrl"][k]
        mujoco.mj_forward(m, d)
        out[k] = d.actuator_force
    return out


def _unit_mapping(m: mujoco.MjModel, log: Mapping) -> dict:
    """A log mapping that states "rad" for hinges that turn more than a revolution (wheels): a
    user would say so too, since the loader's degree heuristic cannot tell them apart."""
    units = {}
    for j in range(m.njnt):
        if m.jnt_type[j] == P._HINGE:
            qa = m.jnt_qposadr[j]
            if np.max(np.abs(log["qpos"][:, qa])) > 2 * np.pi:
                units[f"qpos:{mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)}"] = "rad"
    return {"units": units} if units else {}


@dataclass
class GeneratedCase:
    spec: CaseSpec
    case_dir: Path
    labels: dict
    run: P.PlantRun


def generate_case(spec: CaseSpec, out: Path, config: P.PlantConfig = P.PlantConfig(),
                  duration: float | None = None) -> GeneratedCase:
    """Simulate one case; write ``cases/<id>/log.npz`` + ``case.json``; return the labels."""
    system = SYSTEMS[spec.system]
    xml = system.xml()
    m = mujoco.MjModel.from_xml_path(str(xml))
    rng = np.random.default_rng([spec.seed, spec.index, _stable_int(spec.system)])
    eff, ext = applicable(system, m)
    T = system.duration if duration is None else float(duration)
    N = int(round(T / system.log_dt)) + 1
    chosen = _choose_effects(spec, eff, ext, rng)
    sc = _scales(m, system)
    injections = [_sample_effect(e, t, m, sc, system, rng, T) for e, t in chosen]
    q0 = _initial_qpos(system, m)
    if system.excitation in ("multisine", "cart"):
        scalar = [m.jnt_qposadr[j] for j in range(m.njnt) if m.jnt_type[j] in (P._HINGE, P._SLIDE)]
        q0[scalar] += rng.uniform(-0.1, 0.1, len(scalar))
    u_ff, controller = _excite(system, m, rng, N)
    for inj in injections:
        if inj["name"] == "actuator_saturation":
            # bind during the largest 10..30 % of the forces the actuator exerts in this very
            # experiment without the effect (a fixed fraction of the range may never bind)
            pre = P.Plant(xml, [i for i in injections if i["name"] != "actuator_saturation"], config,
                          log_dt=system.log_dt)
            r0 = pre.run(N, q0, np.zeros(m.nv), u_ff=u_ff, controller=controller, rng=np.random.default_rng(0))
            a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, inj["actuator"])
            F = np.abs(_actuator_forces(pre, r0)[:, a])
            below = F[F < 0.995 * F.max()]  # samples already at the actuator's own limit say nothing
            inj["force_limit"] = float(np.quantile(below if below.size > 10 else F, _u(rng, 0.7, 0.9)))
            inj["peak_force_without"] = float(F.max())
            if P.is_motor(m, a):
                inj["ctrl_limit"] = inj["force_limit"] / abs(float(m.actuator_gainprm[a, 0]))
    plant = P.Plant(xml, injections, config, log_dt=system.log_dt)
    run = plant.run(N, q0, np.zeros(m.nv), u_ff=u_ff, controller=controller, rng=rng)
    cdir = out / "cases" / spec.case_id
    log_path = P.save_log(cdir / "log.npz", run.log)
    # log paths relative to the case folder (load_case resolves them), so a results folder can move
    case = {"case_id": spec.case_id, "system": spec.system, "model": str(xml), "logs": [log_path.name],
            "log_dt": system.log_dt, "mapping": _unit_mapping(m, run.log)}
    (cdir / "case.json").write_text(json.dumps(case, indent=1))
    labels = {"case_id": spec.case_id, "system": spec.system, "kind": spec.kind, "seed": spec.seed,
              "index": spec.index, "effects": [dict(i, in_library=i["name"] in P.LIBRARY_EFFECTS) for i in injections],
              "model": str(xml), "plant": config.to_dict(), "plant_dt": plant.h_p, "log_dt": system.log_dt,
              "n_samples": N, "excitation": system.excitation,
              "max_abs_qvel": float(np.max(np.abs(run.trace["qvel"]))),
              "nominal_gap": nominal_gap(xml, run.log),
              "finite": bool(np.all(np.isfinite(run.log["qpos"])))}
    return GeneratedCase(spec, cdir, labels, run)


# ============================================================================ predictions
@dataclass
class Prediction:
    """The diagnosis' answer reduced to what the scorer needs.

    ``ranking``: effect names best first; ``verdict``: ``explained`` | ``none`` | ``unexplained``;
    ``fitted``: effect -> {label-key: value} in the plant's units (see :data:`PRIMARY`);
    ``shrink``: effect -> held-out shrink fraction; ``wall_s``: diagnosis time [s].
    """

    ranking: list
    verdict: str
    fitted: dict = field(default_factory=dict)
    shrink: dict = field(default_factory=dict)
    wall_s: float = float("nan")
    error: str | None = None
    raw_summary: dict = field(default_factory=dict)
    best: str | None = None  # the chosen explanation ("a" or "a+b"); default: ranking[0]
    alternatives: list = field(default_factory=list)  # what the held-out windows cannot tell from ``best``

    @property
    def label(self) -> str:
        """Top-1 answer: the chosen effect (``"pair"`` for a two-effect answer) or the verdict."""
        if self.verdict == "explained" and (self.best or self.ranking):
            b = self.best or self.ranking[0]
            return "pair" if "+" in b else b
        return self.verdict if self.verdict in PRED_EXTRA else "unexplained"

    @property
    def chosen_shrink(self) -> float:
        """Held-out shrink of the model the diagnosis would deploy (0 for none/unexplained)."""
        if self.verdict != "explained":
            return 0.0
        b = self.best or (self.ranking[0] if self.ranking else None)
        return float(self.shrink.get(b, float("nan"))) if b else 0.0

    def to_dict(self):
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d):
        d = dict(d)  # JSON has no NaN: a non-finite number was written as null (ddc._json)
        if "wall_s" in d:
            d["wall_s"] = finite_or_nan(d["wall_s"])
        if d.get("shrink"):
            d["shrink"] = {k: finite_or_nan(v) for k, v in d["shrink"].items()}
        return cls(**{k: d[k] for k in ("ranking", "verdict", "fitted", "shrink", "wall_s", "error", "raw_summary", "best",
                                        "alternatives") if k in d})


def _get(obj, *names, default=None):
    for n in names:
        if isinstance(obj, Mapping) and n in obj:
            return obj[n]
        if hasattr(obj, n):
            return getattr(obj, n)
    return default


def to_prediction(result) -> Prediction:
    """Reduce a ``ddc.gap.diagnose`` result (``Diagnosis`` or its ``data`` dict, i.e.
    ``diagnosis.json``) to a :class:`Prediction`.

    * verdict: ``best_effect`` ``"none"`` / ``"unexplained"`` as such, anything else ``explained``;
    * ranking: the best effect's members first, then the members of every fitted ranking entry in
      the diagnosis' order (pairs ``"a+b"`` contribute both), without repeats;
    * fitted / shrink: per ranking entry (pairs under ``"a+b"``), its ``params`` and held-out ``shrink``.
    """
    if not isinstance(result, Mapping):
        result = getattr(result, "data", None) or (result.to_dict() if hasattr(result, "to_dict") else {})
    best = _get(result, "best_effect", "verdict", default=None)
    entries = [r for r in (_get(result, "ranking", default=[]) or [])
               if not isinstance(r, Mapping) or r.get("status", "fitted") == "fitted"]
    ranking, fitted, shrink = [], {}, {}

    def push(name):
        for n in str(name).split("+"):
            if n and n not in ranking:
                ranking.append(n)

    if best not in (None, "none", "unexplained"):
        push(best)
    for r in entries:
        name = r if isinstance(r, str) else _get(r, "effect", "name")
        if name is None:
            continue
        push(name)
        if isinstance(r, Mapping):
            flat = {}
            for k, v in dict(r.get("params") or {}).items():
                try:
                    arr = np.asarray(v, float).ravel()
                except (TypeError, ValueError):
                    continue
                if arr.size == 1:
                    flat[str(k)] = float(arr[0])
                elif arr.size:
                    flat.update({f"{k}:{i}": float(x) for i, x in enumerate(arr)})
            fitted[str(name)] = flat
            s_ = _get(r, "shrink", "heldout_shrink")
            if s_ is not None:
                try:
                    shrink[str(name)] = float(s_)
                except (TypeError, ValueError):
                    pass
    if best is None:
        verdict = "explained" if ranking else "unexplained"
    elif best in PRED_EXTRA:
        verdict = str(best)
    else:
        verdict = "explained"
    how = _get(result, "how_far", default={}) or {}
    bb = _get(result, "blackbox", default=None) or {}
    dec = _get(result, "decision", default={}) or {}
    summary = {"best_effect": best, "explainable_fraction": _get(result, "explainable_fraction"),
               "reason": dec.get("reason") if isinstance(dec, Mapping) else None,
               "gap_before": how.get("gap_before") if isinstance(how, Mapping) else None,
               "noise_floor": how.get("noise_floor") if isinstance(how, Mapping) else None,
               "blackbox_shrink": bb.get("shrink") if isinstance(bb, Mapping) else None,
               "timing": _get(result, "timing")}
    pred = Prediction(ranking, verdict, fitted, shrink, raw_summary=_jsonable_small(summary))
    pred.best = None if verdict != "explained" else str(best if best is not None else ranking[0])
    alts = dec.get("alternatives") if isinstance(dec, Mapping) else None
    pred.alternatives = [str(a["effect"]) for a in (alts or []) if isinstance(a, Mapping) and "effect" in a]
    return pred


def _jsonable_small(x):
    try:
        json.dumps(x)
        return x
    except TypeError:
        return json.loads(json.dumps(jsonable(x), default=str))


def _label_target(eff: Mapping) -> str | None:
    for k in ("joint", "actuator", "body"):
        if k in eff and eff[k] != "*":
            return str(eff[k])
    return None


def fitted_primary(eff: Mapping, params: Mapping[str, float]) -> float | None:
    """The fitted counterpart of the label's primary magnitude (:data:`PRIMARY`), in label units.

    ``params``: ``"effect[target]"``-style names (``ddc.gap.effects.Layout.names``) -> value. The
    true target's entries are used when present (else all the effect's entries): com_offset -> the
    norm of its x/y/z, ground_friction -> scale × nominal μ, gain -> the entry farthest from 1,
    external_disturbance -> the largest pulse amplitude in magnitude (the label's ``peak`` is
    ``|A|`` while the pulses carry signs), on the label's ``dof`` where it names one (a push on a
    floating base), everything else -> the entry of largest magnitude."""
    name = eff["name"]
    if not params:
        return None
    tgt = _label_target(eff)
    items = {k: v for k, v in params.items() if np.isfinite(v)}
    if tgt is not None:
        sel = {k: v for k, v in items.items() if f"[{tgt}]" in k or f"[{tgt}." in k or f".{tgt}]" in k}
        if sel:
            items = sel
    if name == "backlash":
        gaps = {k: v for k, v in items.items() if "gap" in k}
        items = gaps or items
    if name == "external_disturbance":
        items = {k: v for k, v in items.items() if "t_center" not in k and "width" not in k} or items
        if tgt is not None and "dof" in eff:
            # a push on one dof of a free joint: its fitted pulses on that dof (``pulse<k>.root:1``), not
            # the largest of all six, which may be a vertical force the ground takes up (rc_car-51-009)
            own = {k: v for k, v in items.items() if k.endswith(f".{tgt}:{int(eff['dof'])}]")}
            items = own or items
    if not items:
        return None
    vals = np.array(list(items.values()), float)
    if name == "com_offset":
        return float(np.linalg.norm(vals))
    if name == "ground_friction":
        return float(vals[0]) * float(eff.get("nominal", 1.0))
    if name == "actuator_gain":
        return float(vals[np.argmax(np.abs(vals - 1.0))])
    if name == "external_disturbance":
        return float(np.max(np.abs(vals)))
    return float(vals[np.argmax(np.abs(vals))])


# ============================================================================ scoring
def _primary_true(eff: Mapping) -> float | None:
    key = PRIMARY.get(eff["name"])
    if key is None or key not in eff:
        return None
    return float(eff[key])


def score(labels: Mapping[str, Mapping], preds: Mapping[str, Prediction]) -> dict:
    """Accuracy, confusion, parameter error, shrink and false-attribution metrics.

    Args:
      labels: case_id -> labels dict (``kind``, ``effects`` with ``name``, magnitudes).
      preds: case_id -> :class:`Prediction`. Cases without a prediction are reported as missing.
    """
    rows = list(P.LIBRARY_EFFECTS) + list(TRUE_EXTRA)
    cols = list(P.LIBRARY_EFFECTS) + list(PRED_COLS)
    C = np.zeros((len(rows), len(cols)), int)
    single_top1, single_top2, shrink_top1, shrink_true, rel_err = [], [], [], [], []
    per_effect = {e: {"n": 0, "top1": 0, "top2": 0} for e in P.LIBRARY_EFFECTS}
    per_system: dict = {}
    fa = {"none": [], "not_in_library": []}
    nil_attrib: dict = {}
    double_both, double_one = [], []
    missing, errors, walls = [], [], []
    detect = detectability(labels)
    det_top1 = []
    case_rows = []
    alias_top1, alt_top1 = [], []
    for cid, lab in labels.items():
        p = preds.get(cid)
        if p is None:
            missing.append(cid)
            continue
        if p.error:
            errors.append(cid)
        if np.isfinite(p.wall_s):
            walls.append(p.wall_s)
        kind = lab["kind"]
        truth = "+".join(e["name"] for e in lab["effects"]) or "none"
        case_rows.append({"case": cid, "system": lab["system"], "kind": kind, "truth": truth,
                          "magnitude": [_primary_true(e) for e in lab["effects"]], "predicted": p.label,
                          "best": p.best, "verdict": p.verdict, "chosen_shrink": p.chosen_shrink,
                          "true_effect_shrink": p.shrink.get(truth), "detectability": detect.get(cid),
                          "error": bool(p.error), "wall_s": p.wall_s})
        sysd = per_system.setdefault(lab["system"], {"single": 0, "top1": 0, "none": 0, "fa_none": 0,
                                                     "nil": 0, "fa_nil": 0, "shrink": []})
        if kind == "single":
            true = lab["effects"][0]["name"]
            ok1 = p.label == true
            ok2 = true in p.ranking[:2] and p.verdict != "none"
            single_top1.append(ok1)
            single_top2.append(ok2)
            if detect.get(cid, 0.0) >= DETECTABLE:
                det_top1.append(ok1)
            alias_top1.append(ok1 or alias_ok(lab["system"], lab["effects"][0], p))
            alt_top1.append(ok1 or (p.verdict == "explained" and true in p.alternatives))
            per_effect[true]["n"] += 1
            per_effect[true]["top1"] += int(ok1)
            per_effect[true]["top2"] += int(ok2)
            sysd["single"] += 1
            sysd["top1"] += int(ok1)
            C[rows.index(true), cols.index(p.label)] += 1
            cs = p.chosen_shrink
            if np.isfinite(cs):
                shrink_top1.append(cs)
                sysd["shrink"].append(cs)
            if true in p.shrink:
                shrink_true.append(p.shrink[true])
            if ok1:
                tv = _primary_true(lab["effects"][0])
                fv = fitted_primary(lab["effects"][0], p.fitted.get(true, {}))
                if tv is not None and fv is not None and abs(tv) > 0:
                    rel_err.append({"case": cid, "effect": true, "true": tv, "fitted": fv,
                                    "rel_err": abs(fv - tv) / abs(tv)})
        elif kind in ("none", "not_in_library"):
            bad = p.verdict == "explained"
            fa[kind].append(bad)
            C[rows.index(kind), cols.index(p.label)] += 1
            if kind == "none":
                sysd["none"] += 1
                sysd["fa_none"] += int(bad)
            else:
                sysd["nil"] += 1
                sysd["fa_nil"] += int(bad)
                nm = lab["effects"][0]["name"]
                d = nil_attrib.setdefault(nm, {})
                d[p.label] = d.get(p.label, 0) + 1
        elif kind == "double":
            names = {e["name"] for e in lab["effects"]}
            double_both.append(names <= set(p.ranking[:2]) and p.verdict == "explained")
            double_one.append(p.verdict == "explained" and bool(set((p.best or "").split("+")) & names))

    def frac(x):
        return float(np.mean(x)) if len(x) else None

    re = [r["rel_err"] for r in rel_err]
    out = {
        "n_cases": len(labels), "n_predicted": len(labels) - len(missing), "missing": missing,
        "errors": errors,
        "single": {"n": len(single_top1), "top1": frac(single_top1), "top2": frac(single_top2),
                   "n_detectable": len(det_top1), "top1_detectable": frac(det_top1),
                   "top1_alias_aware": frac(alias_top1),
                   "top1_or_alternative": frac(alt_top1),
                   "detectable_rule": f"nominal window error >= {DETECTABLE} x the median of the system's none cases "
                                      "in at least one coordinate (labels' nominal_gap)"},
        "detectability": detect,
        "cases": case_rows,
        "double": {"n": len(double_both), "both_in_top2": frac(double_both), "one_top1": frac(double_one)},
        "false_attribution": {"none": {"n": len(fa["none"]), "rate": frac(fa["none"])},
                              "not_in_library": {"n": len(fa["not_in_library"]), "rate": frac(fa["not_in_library"])}},
        "heldout_shrink": {"median_top1_single": float(np.median(shrink_top1)) if shrink_top1 else None,
                           "median_true_effect_single": float(np.median(shrink_true)) if shrink_true else None,
                           "n": len(shrink_top1)},
        "param_rel_error": {"median": float(np.median(re)) if re else None,
                            "p90": float(np.percentile(re, 90)) if re else None, "n": len(re), "cases": rel_err},
        "per_effect": {e: dict(v, top1_rate=(v["top1"] / v["n"] if v["n"] else None)) for e, v in per_effect.items()},
        "per_system": {s: {"single": v["single"], "top1": v["top1"] / v["single"] if v["single"] else None,
                           "fa_none": v["fa_none"] / v["none"] if v["none"] else None,
                           "fa_nil": v["fa_nil"] / v["nil"] if v["nil"] else None,
                           "median_shrink": float(np.median(v["shrink"])) if v["shrink"] else None,
                           "n_none": v["none"], "n_nil": v["nil"],
                           "counts": {k: int(v[k]) for k in COUNT_KEYS}} for s, v in per_system.items()},
        "not_in_library_attributions": nil_attrib,
        "confusion": {"rows": rows, "cols": cols, "counts": C.tolist()},
        "wall_s": {"total": float(np.sum(walls)) if walls else 0.0,
                   "median_per_case": float(np.median(walls)) if walls else None},
        "targets": {"top1_single": 0.9, "median_shrink": 0.8, "false_attribution": 0.1},
    }
    return out


DETECTABLE = 2.0
# the integer tallies score() publishes per system (``per_system[s]["counts"]``), so pooled rates
# over seeds are summed counts, not means of rates: single cases and their top-1 hits, none cases
# and those given a physical answer, not-in-library cases and those given one
COUNT_KEYS = ("single", "top1", "none", "fa_none", "nil", "fa_nil")

# Exact observational equivalences (proved in the system definitions above): no data can tell these
# apart, so an alias-aware top-1 also counts them. Entries: (true effect, true target or None,
# predicted effect, substring of the predicted effect's dominant fitted parameter or None).
ALIASES = {
    "pendulum": [("actuator_gain", None, "body_mass", None), ("body_mass", None, "actuator_gain", None)],
    "cartpole": [("armature", "slider", "body_mass", "[cart]")],
    # in the arm's horizontal plane link 1 acts on the dynamics only through its inertia about joint 1
    # (its COM and payload feed no coupling term), so a payload or a COM offset there that adds inertia
    # is a joint-1 armature (arm-38-005: a 0.082 m link-1 offset answered armature at the truth's shrink)
    "arm": [("armature", "joint1", "body_mass", "[link1]"), ("com_offset", "link1", "armature", "[joint1]"),
            ("armature", "joint1", "com_offset", "[link1.")],
}


def _dominant(params: Mapping[str, float]) -> str | None:
    if not params:
        return None
    return max(params, key=lambda k: abs(params[k]))


def alias_ok(system: str, eff: Mapping, p: "Prediction") -> bool:
    """True when the top-1 answer is an exact alias of the true single effect (:data:`ALIASES`)."""
    for te, tt, pe, pp in ALIASES.get(system, []):
        if eff["name"] == te and p.label == pe and (tt is None or _label_target(eff) == tt):
            if pp is None or pp in (_dominant(p.fitted.get(pe, {})) or ""):
                return True
    return False


def detectability(labels: Mapping[str, Mapping]) -> dict:
    """Per case: max over position coordinates of (nominal window RMS error) / (the same for the
    median *none* case of its system). About 1 means the injection changed the log no more than
    the plant's fidelity and sensor noise do."""
    base: dict = {}
    for lab in labels.values():
        g = lab.get("nominal_gap", {}).get("rms_per_qpos")
        if lab.get("kind") == "none" and g:
            base.setdefault(lab["system"], []).append(np.asarray(g, float))
    ref = {s: np.median(np.stack(v), 0) for s, v in base.items()}
    out = {}
    for cid, lab in labels.items():
        g = lab.get("nominal_gap", {}).get("rms_per_qpos")
        r = ref.get(lab.get("system"))
        if g and r is not None and len(g) == len(r):
            out[cid] = float(np.max(np.asarray(g, float) / np.maximum(r, 1e-9)))
    return out


def plot_confusion(conf: Mapping, path: Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    C = np.asarray(conf["counts"], float)
    rows, cols = conf["rows"], conf["cols"]
    keep = C.sum(1) > 0
    Cn = C[keep] / np.maximum(C[keep].sum(1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(0.55 * len(cols) + 3, 0.45 * keep.sum() + 2.5))
    ax.imshow(Cn, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(len(cols)), cols, rotation=70, ha="right", fontsize=8)
    ax.set_yticks(range(int(keep.sum())), [r for r, k in zip(rows, keep) if k], fontsize=8)
    for i, ci in enumerate(np.nonzero(keep)[0]):
        for j in range(len(cols)):
            if C[ci, j]:
                ax.text(j, i, int(C[ci, j]), ha="center", va="center", fontsize=7,
                        color="white" if Cn[i, j] > 0.5 else "black")
    ax.set_xlabel("predicted (top-1 / verdict)")
    ax.set_ylabel("true")
    ax.set_title(title or "gap benchmark confusion (row-normalised colour, counts in cells)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def markdown(res: Mapping, meta: Mapping) -> str:
    def f(x, pct=True):
        if x is None:
            return "n/a"
        return f"{100 * x:.1f} %" if pct else f"{x:.3g}"

    s, fa, sh, pe = res["single"], res["false_attribution"], res["heldout_shrink"], res["param_rel_error"]
    L = ["# ddc gap benchmark", "",
         f"systems: {', '.join(meta.get('systems', []))}; cases per system: {meta.get('cases')}; seed {meta.get('seed')}; "
         f"diagnosed {res['n_predicted']}/{res['n_cases']} (errors: {len(res['errors'])})", "",
         "| metric | value | target |", "| --- | --- | --- |",
         f"| top-1 accuracy, single in-library effect (n={s['n']}) | {f(s['top1'])} | >= 90 % |",
         f"| top-2 accuracy, single in-library effect | {f(s['top2'])} | |",
         f"| top-1 accuracy, single effects that change the log detectably (n={s.get('n_detectable')}) | "
         f"{f(s.get('top1_detectable'))} | |",
         f"| top-1 accuracy counting exact aliases (`ALIASES`, e.g. pendulum gain = bob mass) | "
         f"{f(s.get('top1_alias_aware'))} | |",
         f"| top-1, or named among the answer's `alternatives` (candidates the held-out windows cannot tell "
         f"from it) | {f(s.get('top1_or_alternative'))} | |",
         f"| median held-out shrink of the chosen explanation (0 if none/unexplained; n={sh['n']}) | {f(sh['median_top1_single'])} | >= 80 % |",
         f"| median held-out shrink of the true effect's own fit | {f(sh['median_true_effect_single'])} | |",
         f"| false attribution on none (n={fa['none']['n']}) | {f(fa['none']['rate'])} | <= 10 % |",
         f"| false attribution on not-in-library (n={fa['not_in_library']['n']}) | {f(fa['not_in_library']['rate'])} | <= 10 % |",
         f"| double effects: both in top-2 (n={res['double']['n']}) | {f(res['double']['both_in_top2'])} | |",
         f"| median relative error of the fitted magnitude (top-1 correct, n={pe['n']}) | {f(pe['median'])} | |",
         f"| diagnosis wall time total / median per case | {res['wall_s']['total']:.0f} s / {f(res['wall_s']['median_per_case'], False)} s | |",
         "", "## per system", "", "| system | single n | top-1 | median shrink | FA none | FA not-in-library |",
         "| --- | --- | --- | --- | --- | --- |"]
    for k, v in res["per_system"].items():
        L.append(f"| {k} | {v['single']} | {f(v['top1'])} | {f(v['median_shrink'])} | {f(v['fa_none'])} (n={v['n_none']}) | {f(v['fa_nil'])} (n={v['n_nil']}) |")
    L += ["", "## per effect (single cases)", "", "| effect | n | top-1 | top-2 |", "| --- | --- | --- | --- |"]
    for e, v in res["per_effect"].items():
        if v["n"]:
            L.append(f"| {e} | {v['n']} | {v['top1']}/{v['n']} | {v['top2']}/{v['n']} |")
    if res["not_in_library_attributions"]:
        L += ["", "## what not-in-library effects were attributed to", ""]
        for e, d in res["not_in_library_attributions"].items():
            L.append(f"* {e}: " + ", ".join(f"{k} x{v}" for k, v in sorted(d.items())))
    L += ["", "## every case", "", "| case | truth (magnitude) | answer | chosen shrink | true effect's shrink | detectability |",
          "| --- | --- | --- | --- | --- | --- |"]
    for r in res.get("cases", []):
        mag = ", ".join("n/a" if v is None else f"{v:.3g}" for v in r["magnitude"])
        ans = str(r["predicted"] if r["verdict"] != "explained" else (r["best"] or r["predicted"])) + (" (error)" if r["error"] else "")
        L.append(f"| {r['case']} | {r['truth']}{f' ({mag})' if mag else ''} | {ans} | {f(r['chosen_shrink'])} | "
                 f"{f(r['true_effect_shrink'])} | {f(r['detectability'], False)} |")
    L += ["", "Detectability: the nominal model's window error relative to the system's *none* cases "
          "(max over coordinates); near 1 the injected effect is buried in the plant's fidelity and noise.", ""]
    L += ["", "Scoring rules: see the module docstring of `ddc/gap/benchmark.py`. Labels are in "
          "`labels.json`; the diagnosis reads only `cases/<id>/case.json` and its logs.", ""]
    return "\n".join(L)


# ============================================================================ runner
def _meta() -> dict:
    import jax

    return {"python": sys.version.split()[0], "mujoco": mujoco.__version__, "jax": jax.__version__,
            "numpy": np.__version__, "machine": platform.machine(), "node": platform.node(),
            "cpu_count": os.cpu_count(), "platform": jax.default_backend()}


def resolve_asset_path(path) -> str:
    """A case's model path, also when the case folder moved to another checkout: an absolute path
    that no longer exists is looked up under this checkout's ``assets/`` by its part after
    ``assets/``; anything else is returned unchanged (and fails loudly where it is opened)."""
    p = Path(path)
    if p.exists() or "assets" not in p.parts:
        return str(p)
    i = len(p.parts) - 1 - p.parts[::-1].index("assets")
    alt = ROOT.joinpath("assets", *p.parts[i + 1:])
    return str(alt) if alt.exists() else str(p)


def load_case(case_dir) -> dict:
    """``case_dir/case.json`` with its paths resolved: the model by :func:`resolve_asset_path`, each
    log relative to ``case_dir``. A legacy absolute log path (cases written before logs were stored
    relative) is replaced by the case folder's file of the same name whenever that exists, so a copied
    or moved case never reads a stale log left at the place it was generated."""
    case_dir = Path(case_dir)
    case = json.loads((case_dir / "case.json").read_text())
    logs = []
    for p in case["logs"]:
        p = Path(p)
        here = case_dir / (p.name if p.is_absolute() else p)
        logs.append(str(here if (here.exists() or not p.is_absolute()) else p))
    return {**case, "model": resolve_asset_path(case["model"]), "logs": logs}


def default_diagnose(case: Mapping, out_dir: Path, options: Mapping, *, html: bool = False,
                     resume_any_version: bool = False):
    """Run ``ddc.gap.diagnose`` on one case's model and logs (nothing else is passed) and keep its
    ``diagnosis.json`` and ``heldout_errors.npz`` next to the case (with ``html``, also the PNGs and
    ``report.html``). ``options``: ``DiagnoseConfig`` fields. Finished fits are kept in
    ``out_dir/fits_checkpoint.npz`` as they end, so a case interrupted mid-diagnosis resumes there
    (``resume_any_version``: also from a file of other library versions, e.g. another machine's)."""
    from ddc import gap
    from ddc.gap.checkpoint import CHECKPOINT_NAME

    cfg = gap.DiagnoseConfig(**{"progress": False, **dict(options)})
    model = resolve_asset_path(case["model"])
    logs = [gap.load_log(p, model=model, mapping=case.get("mapping") or None) for p in case["logs"]]
    diag = gap.diagnose(model, logs, cfg, checkpoint=Path(out_dir) / CHECKPOINT_NAME,
                        resume_any_version=resume_any_version)
    diag.write(out_dir, html=html)  # diagnosis.json + heldout_errors.npz (re-scoring without refitting)
    return diag.data


def _enable_compile_cache():
    """Use JAX's persistent compilation cache (``$JAX_COMPILATION_CACHE_DIR`` or ``<repo>/.jax_cache``):
    the diagnosis compiles one simulator per (model, log rate, window), minutes on a small CPU."""
    import jax

    if os.environ.get("DDC_NO_COMPILE_CACHE"):
        return
    if not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", os.environ.get("JAX_COMPILATION_CACHE_DIR", str(ROOT / ".jax_cache")))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def _load_json(p: Path, default):
    return json.loads(p.read_text()) if p.exists() else default


def run_benchmark(systems: Sequence[str], n_cases: int, seed: int, out, *, duration: float | None = None,
                  config: P.PlantConfig = P.PlantConfig(), diagnose: Callable | None = None,
                  diagnose_options: Mapping | None = None, generate_only: bool = False,
                  chunk: int = 4, progress: bool = True, shard: tuple[int, int] | None = None,
                  only: Sequence[str] | None = None, score_only: bool = False, redecide: bool = False,
                  redecide_overrides: Mapping | None = None, resume_any_version: bool = False) -> dict:
    """Plan, generate, diagnose (resumable) and score; returns the results dict.

    ``shard = (k, n)``: diagnose only the cases at plan positions ``k, k+n, ...`` (``0 <= k < n``),
    so that ``n`` independent processes can share one output folder (each case writes its own
    ``predictions/<id>.json``); ``only``: diagnose just these case ids; ``score_only``: diagnose
    nothing (re-score what is there, e.g. while other processes still run); ``redecide``: diagnose
    nothing, but re-derive every existing prediction's decision from its written diagnosis
    (``ddc.gap.redecide``: current decision rules, no refitting; wall times kept;
    ``redecide_overrides``: decision fields of ``DiagnoseConfig`` to change, e.g. an ablation
    ``{"stability_alpha": 0}``); ``resume_any_version``: the default diagnosis also resumes a case's
    fits checkpoint written under other library versions (another machine's). Scoring covers
    whatever predictions exist at the end (the report states ``n`` per system).
    """
    if shard is not None:
        k, n = (int(v) for v in shard)
        if not (n >= 1 and 0 <= k < n):
            raise ValueError(f"shard must be (k, n) with 0 <= k < n, got {shard!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    specs = plan(systems, n_cases, seed)
    labels_path = out / "labels.json"
    labels = _load_json(labels_path, {})
    seeds_there = sorted({v.get("seed") for v in labels.values() if v.get("seed") is not None} - {seed})
    if seeds_there:  # cases of two seeds in one folder would be merged into one score
        raise ValueError(f"{out} holds cases of seed {', '.join(map(str, seeds_there))}, not {seed}: "
                         f"pass that --seed or another --out")
    todo = [s for s in specs if s.case_id not in labels or "generation_error" in labels[s.case_id]
            or not (out / "cases" / s.case_id / "log.npz").exists()]
    if score_only or redecide:  # score what is there; never generate (or diagnose) new cases
        todo = []
    t_gen = time.time()
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None
    it = tqdm(todo, desc="generate", disable=not progress) if tqdm else todo
    for i, s in enumerate(it):
        try:
            g = generate_case(s, out, config, duration)
            labels[s.case_id] = g.labels
        except Exception as e:  # a plant that cannot run is reported, not fatal to the other cases
            import traceback

            labels[s.case_id] = {"case_id": s.case_id, "system": s.system, "kind": s.kind, "seed": s.seed,
                                 "index": s.index, "effects": [], "generation_error":
                                 f"{type(e).__name__}: {e}\n{traceback.format_exc()[-1500:]}"}
        if (i + 1) % chunk == 0 or i + 1 == len(todo):
            P.save_labels(labels_path, labels)
    gen_s = time.time() - t_gen
    meta = {"systems": list(systems), "cases": n_cases, "seed": seed, "duration": duration,
            "generation_errors": {k: v["generation_error"][:300] for k, v in labels.items() if "generation_error" in v},
            "plant": config.to_dict(), "versions": _meta(), "generate_s": gen_s,
            "models": {s: str(SYSTEMS[s].xml()) for s in systems}}
    if generate_only:
        return {"meta": meta, "n_generated": len(todo)}
    if diagnose is None:
        diagnose = functools.partial(default_diagnose, resume_any_version=resume_any_version)
        _enable_compile_cache()
    elif resume_any_version:
        raise ValueError("resume_any_version applies to the default diagnosis; pass it to your own diagnose")
    opts = dict(diagnose_options or {})
    pred_dir = out / "predictions"
    pred_dir.mkdir(exist_ok=True)
    specs = [s for s in specs if s.case_id in labels and "generation_error" not in labels[s.case_id]]
    pending = [s for s in specs if not (pred_dir / f"{s.case_id}.json").exists()]
    if only:
        unknown = sorted(set(only) - {s.case_id for s in specs})
        if unknown:
            raise ValueError(f"unknown case ids {unknown}; planned: {[s.case_id for s in specs][:5]}...")
        wanted = set(only)
        pending = [s for s in pending if s.case_id in wanted]
    if score_only or redecide:
        pending = []
    if redecide:
        from ddc.gap.diagnose import Diagnosis
        from ddc.gap.diagnose import redecide as _redecide

        for s in specs:
            pp, dd = pred_dir / f"{s.case_id}.json", out / "cases" / s.case_id / "diagnosis"
            if not (pp.exists() and (dd / "heldout_errors.npz").exists()):
                continue
            old = json.loads(pp.read_text())
            data = _redecide(dd, **dict(redecide_overrides or {}))
            Diagnosis(data=data).write(dd, html=False)  # the diagnosis' own writer (no arrays: npz kept)
            pred = to_prediction(data)
            pred.wall_s = finite_or_nan(old.get("wall_s"))
            pp.write_text(json.dumps(jsonable(pred.to_dict()), indent=1, default=str))
    if shard is not None:  # by position in the plan, so a shard's share never depends on timing
        mine = {s.case_id for s in specs[shard[0]::shard[1]]}
        pending = [s for s in pending if s.case_id in mine]
    it = tqdm(pending, desc="diagnose", disable=not progress) if tqdm else pending
    for s in it:
        case = load_case(out / "cases" / s.case_id)
        t0 = time.time()
        try:
            raw = diagnose(case, out / "cases" / s.case_id / "diagnosis", opts)
            pred = to_prediction(raw)
        except Exception as e:  # a crash is a wrong answer, not a stopped benchmark
            import traceback

            pred = Prediction([], "unexplained", error=f"{type(e).__name__}: {e}\n{traceback.format_exc()[-2000:]}")
        pred.wall_s = time.time() - t0
        (pred_dir / f"{s.case_id}.json").write_text(json.dumps(jsonable(pred.to_dict()), indent=1, default=str))
    preds = {s.case_id: Prediction.from_dict(json.loads((pred_dir / f"{s.case_id}.json").read_text()))
             for s in specs if (pred_dir / f"{s.case_id}.json").exists()}
    res = score({s.case_id: labels[s.case_id] for s in specs}, preds)
    res["meta"] = meta
    (out / "results.json").write_text(json.dumps(jsonable(res), indent=1))
    (out / "confusion.json").write_text(json.dumps(res["confusion"], indent=1))
    plot_confusion(res["confusion"], out / "confusion.png")
    (out / "results.md").write_text(markdown(res, meta))
    return res


def build_parser(ap: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    ap = ap or argparse.ArgumentParser(prog="ddc gap benchmark", description=__doc__.split("\n")[0])
    ap.add_argument("--systems", default="pendulum,cartpole,arm,rc_car,spot",
                    help=f"comma-separated, from {sorted(SYSTEMS)}")
    ap.add_argument("--cases", type=int, default=20, help="cases per system")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results/gap_benchmark")
    ap.add_argument("--duration", type=float, default=None, help="log length [s] (default per system)")
    ap.add_argument("--generate-only", action="store_true", help="write logs + labels, do not diagnose")
    ap.add_argument("--substeps", type=int, default=PlantConfig_default("substeps"))
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--only", default=None, metavar="ID,ID", help="diagnose only these case ids")
    ap.add_argument("--score-only", action="store_true", help="diagnose nothing; score the predictions there")
    ap.add_argument("--redecide", action="store_true",
                    help="diagnose nothing; re-derive each prediction's decision from its written diagnosis "
                         "(current rules, no refitting), then score")
    ap.add_argument("--redecide-set", action="append", default=[], metavar="FIELD=VALUE",
                    help="with --redecide: change a DiagnoseConfig decision field (e.g. stability_alpha=0); repeatable")
    ap.add_argument("--diagnose-set", action="append", default=[], metavar="FIELD=VALUE",
                    help="diagnose with this DiagnoseConfig field changed (e.g. numerics_correct=true); repeatable. "
                         "Each diagnosis.json records its config")
    ap.add_argument("--resume-any-version", action="store_true",
                    help="resume a case's fits checkpoint also when it was written under other library versions "
                         "(e.g. on another machine); such fits agree closely, not bit for bit")
    ap.add_argument("--shard", default=None, metavar="K/N",
                    help="diagnose only the cases at plan positions K, K+N, ... (N parallel processes, one folder)")
    return ap


def _parse_shard(text):
    if not text:
        return None
    try:
        k, n = (int(v) for v in str(text).split("/"))
    except ValueError:
        raise SystemExit(f"--shard expects K/N (e.g. 0/4), got {text!r}") from None
    if not (n >= 1 and 0 <= k < n):
        raise SystemExit(f"--shard expects 0 <= K < N, got {text!r}")
    return (k, n)


def _parse_sets(items, flag: str = "--redecide-set") -> dict:
    """``["stability_alpha=0", ...]`` → ``{"stability_alpha": 0.0}`` (true/false as bool; numbers as
    the field's default's type: int fields stay int)."""
    from ddc.gap.diagnose import DiagnoseConfig

    defaults = {f.name: getattr(DiagnoseConfig(), f.name) for f in dataclasses.fields(DiagnoseConfig)}
    out = {}
    for it in items:
        k, sep, v = str(it).partition("=")
        if not sep or k not in defaults:
            raise SystemExit(f"{flag} expects FIELD=VALUE with FIELD a DiagnoseConfig field, got {it!r}")
        out[k] = {"true": True, "false": False}.get(v.lower(), None)
        if out[k] is None:
            try:
                out[k] = float(v)
            except ValueError:
                raise SystemExit(f"{flag} {k}: not a number or true/false: {v!r}") from None
            if isinstance(defaults[k], int) and not isinstance(defaults[k], bool):
                if out[k] != int(out[k]):
                    raise SystemExit(f"{flag} {k}: an integer field, got {v!r}")
                out[k] = int(out[k])
    return out


def PlantConfig_default(name):
    return getattr(P.PlantConfig(), name)


def main(args=None) -> int:
    """CLI entry (``ddc gap benchmark ...``). ``args``: an argv list or a parsed namespace."""
    if args is None or isinstance(args, (list, tuple)):
        argv = list(args) if args is not None else None
        if argv and argv[0] == "--":  # `ddc gap benchmark -- --systems ...` (argparse REMAINDER quirk)
            argv = argv[1:]
        args = build_parser().parse_args(argv)
    systems = [s.strip() for s in str(args.systems).split(",") if s.strip()]
    cfg = dataclasses.replace(P.PlantConfig(), substeps=int(getattr(args, "substeps", P.PlantConfig().substeps)))
    res = run_benchmark(systems, int(args.cases), int(args.seed), args.out, duration=getattr(args, "duration", None),
                        config=cfg, generate_only=bool(getattr(args, "generate_only", False)),
                        progress=not getattr(args, "no_progress", False), shard=_parse_shard(getattr(args, "shard", None)),
                        only=[c for c in str(getattr(args, "only", "") or "").split(",") if c],
                        diagnose_options=_parse_sets(getattr(args, "diagnose_set", []) or [], "--diagnose-set"),
                        score_only=bool(getattr(args, "score_only", False)),
                        redecide=bool(getattr(args, "redecide", False)),
                        redecide_overrides=_parse_sets(getattr(args, "redecide_set", []) or []),
                        resume_any_version=bool(getattr(args, "resume_any_version", False)))
    if "single" in res:
        print(markdown(res, res["meta"]))
    else:
        print(json.dumps(jsonable(res["meta"]), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())


# ============================================================================ detectability
def nominal_gap(model_xml, log: Mapping, window_s: float = 0.3) -> dict:
    """How far the *nominal* model (MuJoCo C) misses the log on short open-loop windows.

    Each window starts at the logged state and replays the logged ctrl; the error is the RMS over
    windows of the position error at the window end, per joint coordinate [rad or m]. Stored with
    the labels (it needs no label) so that the report can tell an undetectable injection (gap as
    small as in the "none" cases) from a missed one.
    """
    m = mujoco.MjModel.from_xml_path(str(model_xml))
    d = mujoco.MjData(m)
    t = np.asarray(log["time"])
    dt = float(np.median(np.diff(t)))
    n_sub = max(1, int(round(dt / m.opt.timestep)))
    W = max(1, int(round(window_s / dt)))
    q, v, u = (np.asarray(log[k], float) for k in ("qpos", "qvel", "ctrl"))
    errs = []
    for s in range(0, len(t) - W - 1, W):
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = q[s], v[s]
        for k in range(W):
            d.ctrl[:] = u[s + k]
            for _ in range(n_sub):
                mujoco.mj_step(m, d)
        errs.append(np.asarray(d.qpos - q[s + W]))
    E = np.array(errs)
    scalar = [m.jnt_qposadr[j] for j in range(m.njnt) if m.jnt_type[j] in (P._HINGE, P._SLIDE)]
    free = [m.jnt_qposadr[j] for j in range(m.njnt) if m.jnt_type[j] == P._FREE]
    out = {"window_s": W * dt, "n_windows": int(E.shape[0]),
           "rms_per_qpos": np.sqrt(np.mean(E ** 2, axis=0)).tolist() if E.size else []}
    if scalar:
        out["rms_joint"] = float(np.sqrt(np.mean(E[:, scalar] ** 2)))
    if free:
        out["rms_base_pos"] = float(np.sqrt(np.mean(np.concatenate([E[:, a:a + 3] for a in free], 1) ** 2)))
    return out
