r"""The withheld-effect benchmark's cases: the systems, the plan, the sampled effects and
magnitudes, the excitation, and the generated logs and labels (steps 1 and 2 of
:mod:`ddc.gap.benchmark`, whose docstring has the method). :func:`nominal_gap` is stored with the
labels so that the scorer can tell an undetectable injection from a missed one.
"""
from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import mujoco
import numpy as np

from ddc._paths import ASSETS
from ddc.gap import plant as P

KINDS = ("single", "none", "not_in_library", "double")
_PATTERN = ("single", "none", "single", "not_in_library", "single", "single", "double", "single",
            "none", "single", "not_in_library", "single", "single", "none", "single",
            "not_in_library", "single", "double", "single", "single")  # 12/3/3/2 of 20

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
