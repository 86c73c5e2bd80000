r"""The benchmark's "real" plant: a higher-fidelity MuJoCo C simulation with withheld effects.

This module is deliberately **independent** of the diagnosis code (``ddc.gap.effects``/``fit``):
it shares nothing but the 13 effect *names*. Each effect is injected the way the physical cause
would act, mostly through compiled MuJoCo fields in C, never through the diagnosis' own effect
parametrisation. That independence is what makes the benchmark honest.

Plant vs. nominal model
-----------------------
* physics step :math:`h_p = h / s` (``PlantConfig.substeps``, default 4) and a tight solver
  (``iterations``, ``ls_iterations``, ``tolerance``); same integrator as the nominal model;
* the log is sampled every ``log_dt`` seconds; the command is zero-order held between samples;
* recorded ``qpos`` of hinge/slide joints goes through an encoder model
  :math:`y = \Delta\,\mathrm{round}((q + b + n)/\Delta)` (resolution :math:`\Delta`, mounting
  bias :math:`b` only under ``sensor_bias``, white jitter :math:`n \sim \mathcal N(0, \sigma_q^2)`),
  ``qvel`` gets white noise :math:`\sigma_v` and optional quantization; free joints get position
  noise [m] and a small random rotation [rad] (a state estimator's output, not an encoder).

How each effect is injected (all magnitudes in SI units, listed in the labels)
-----------------------------------------------------------------------------
=========================  =====================================================================
``joint_coulomb_friction``  ``dof_frictionloss[d] += c`` [N·m or N] (MuJoCo's dry-friction
                            constraint, solved to ``tolerance`` with ``iterations`` iterations)
``joint_viscous_damping``   ``dof_damping[d] += b`` [N·m·s/rad]
``armature``                ``dof_armature[d] += a`` [kg·m²]
``ground_friction``         ``geom_friction[g, 0] = mu`` for *both* sides of the contact pairs
                            (MuJoCo takes the max of the two geoms, so feet alone are not enough)
``actuator_gain``           force :math:`\to k\cdot` force: ``gainprm[:, 0]`` and ``biasprm[:, 1:3]``
                            scaled by ``k`` (for a position servo: ``kp``, ``kv`` scaled)
``actuator_delay``          applied control :math:`u_a(t) = u(t - \tau)` at the plant rate, on one
                            actuator or on all (``"actuator": "*"``, a latency of the command path)
                            (baked into the control sequence; before :math:`t=\tau` it is
                            :math:`u_0`). ``delay_s`` is a multiple of ``h_p``.
``actuator_saturation``     torque motors: applied control clipped to ``±ctrl_limit``; other
                            actuators: ``actuator_forcerange = ±force_limit`` (C field)
``actuator_bias``           applied control :math:`u + \beta` [ctrl units]
``backlash``                a motor rotor (hinge/slide with the load joint's axis, inertia
                            ``rotor_inertia``) carries the actuator; a fixed tendon
                            :math:`L = q_m - q_l` limited to :math:`[-\delta, \delta]` is the
                            gear play: free inside the gap, a stiff limit constraint at its ends.
``body_mass``               ``body_mass[b] += dm`` [kg]: a point payload at the body's COM
                            (inertia about the COM unchanged)
``com_offset``              ``body_ipos[b] += r`` [m] (body frame)
``sensor_bias``             recorded ``qpos[j] += b`` [rad or m] (also seen by feedback)
``external_disturbance``    ``qfrc_applied[d]`` raised-cosine pulses :math:`A\sin^2(\pi(t-t_0)/w)`
                            on :math:`[t_0, t_0+w]` [N·m or N]
=========================  =====================================================================

Effects **not** in the library (for false-attribution tests), all acting on one joint:

* ``joint_spring``: ``jnt_stiffness = k``, ``qpos_spring = q_ref`` (C fields);
* ``stribeck_friction``: pure stiction bump :math:`\tau = -F_s e^{-(v/v_s)^2}\tanh(v/\epsilon)`;
* ``quadratic_drag``: :math:`\tau = -c\,v|v|`;
* ``cogging_torque``: :math:`\tau = A \sin(N q + \phi)`.

The last three are state dependent and are applied through ``qfrc_applied`` from the state at the
start of every plant step (explicit in :math:`v`; the ``tanh`` width keeps that stable).

Stepping
--------
If the command is open loop and no state-dependent force is present, the whole log is one
``mujoco.rollout.rollout`` call with ``control_spec = mjSTATE_CTRL | mjSTATE_QFRC_APPLIED`` (C, no
Python per step). Otherwise (feedback excitation, spot's trot controller, state-dependent forces) a
Python loop calls ``mujoco.mj_step`` at the plant rate; both paths give the same physics
(``tests/gap/test_plant.py`` checks it).
"""
from __future__ import annotations

import copy
import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from ddc._checks import check_choice, check_positive_int
from ddc._json import jsonable

LIBRARY_EFFECTS = (
    "joint_coulomb_friction", "joint_viscous_damping", "armature", "ground_friction",
    "actuator_gain", "actuator_delay", "actuator_saturation", "actuator_bias", "backlash",
    "body_mass", "com_offset", "sensor_bias", "external_disturbance",
)
EXTRA_EFFECTS = ("joint_spring", "stribeck_friction", "quadratic_drag", "cogging_torque")
ALL_EFFECTS = LIBRARY_EFFECTS + EXTRA_EFFECTS

_JOINT_EFFECTS = {"joint_coulomb_friction", "joint_viscous_damping", "armature", "sensor_bias",
                  "external_disturbance", "backlash", *EXTRA_EFFECTS}
_ACTUATOR_EFFECTS = {"actuator_gain", "actuator_delay", "actuator_saturation", "actuator_bias"}
_BODY_EFFECTS = {"body_mass", "com_offset"}
_STATE_FORCE_EFFECTS = {"stribeck_friction", "quadratic_drag", "cogging_torque"}

_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
_FREE, _BALL = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)


@dataclass(frozen=True)
class PlantConfig:
    """Fidelity and sensor settings of the plant (all SI).

    Attributes:
      substeps: plant physics steps per nominal-model step (``h_p = h / substeps``).
      iterations, ls_iterations, tolerance: constraint-solver settings of the plant.
      encoder_counts: hinge encoder counts per revolution (``Δ = 2π / counts`` rad); 0 = none.
      slide_resolution: slide-joint encoder resolution [m]; 0 = none.
      qpos_noise: white jitter on hinge/slide positions before quantization [rad or m].
      qvel_noise: white noise on joint velocities [rad/s or m/s].
      qvel_resolution: velocity quantization step [rad/s]; 0 = none.
      free_pos_noise: free-joint position noise [m]; free_rot_noise: rotation noise [rad].
      rotor_inertia_frac: backlash rotor inertia as a fraction of the joint's diagonal inertia
        ``M_jj(qpos0)`` when the joint has no armature to move onto the rotor.
      backlash_timeconst: ``solref[0]`` of the gear-play limit [s] (clamped to ``>= 2 h_p``).
      tanh_width: smoothing velocity ``ε`` of the Stribeck sign [rad/s].
      friction_timeconst, friction_solimp: ``dof_solref``/``dof_solimp`` of every dof's dry
        friction in the plant: near-rigid stiction (MuJoCo's defaults let a joint creep at a few
        mrad/s under a torque below its friction bound; real dry friction does not).
    """

    substeps: int = 4
    iterations: int = 100
    ls_iterations: int = 50
    tolerance: float = 1e-10
    encoder_counts: int = 4096
    slide_resolution: float = 1e-5
    qpos_noise: float = 2e-4
    qvel_noise: float = 0.01
    qvel_resolution: float = 0.0
    free_pos_noise: float = 1e-3
    free_rot_noise: float = 2e-3
    rotor_inertia_frac: float = 0.1
    backlash_timeconst: float = 0.002
    tanh_width: float = 0.02
    friction_timeconst: float = 0.0  # dof_solref[0] of dry friction [s]; 0: 2 h_p (the stiffest allowed)
    friction_solimp: tuple = (0.99, 0.999, 0.001, 0.5, 2.0)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# ============================================================================ model helpers
def load_spec(xml) -> mujoco.MjSpec:
    """``MjSpec`` from a path or an XML string."""
    s = str(xml)
    if s.lstrip().startswith("<"):
        return mujoco.MjSpec.from_string(s)
    return mujoco.MjSpec.from_file(s)


def _id(m, obj, name: str, what: str) -> int:
    i = mujoco.mj_name2id(m, obj, name)
    if i < 0:
        raise ValueError(f"{what} {name!r} not found in the model")
    return i


def _names(m, obj, n) -> list[str]:
    return [mujoco.mj_id2name(m, obj, i) or f"{obj.name}_{i}" for i in range(n)]


def joint_names(m: mujoco.MjModel) -> list[str]:
    return _names(m, mujoco.mjtObj.mjOBJ_JOINT, m.njnt)


def actuator_names(m: mujoco.MjModel) -> list[str]:
    return _names(m, mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu)


def diag_inertia(m: mujoco.MjModel, qpos=None) -> np.ndarray:
    """Diagonal of the joint-space inertia ``M(q)`` ``[nv]`` at ``qpos`` (default ``qpos0``)."""
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0 if qpos is None else qpos
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return np.diag(M).copy()


def _joint_actuators(m: mujoco.MjModel, jid: int) -> list[int]:
    return [a for a in range(m.nu) if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
            and m.actuator_trnid[a, 0] == jid]


def is_motor(m: mujoco.MjModel, a: int) -> bool:
    """True for a plain torque motor: fixed gain, no bias, no dynamics (``force = gain * ctrl``)."""
    return (m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
            and m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE
            and m.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE)


def physical_actuators(m: mujoco.MjModel) -> list[int]:
    """Actuators that exert force (nonzero gain); excludes e.g. spot's command-filter states."""
    return [a for a in range(m.nu) if abs(m.actuator_gainprm[a, 0]) > 0]


# ============================================================================ injections
def _check_injection(m: mujoco.MjModel, inj: Mapping) -> None:
    if not isinstance(inj, Mapping) or "name" not in inj:
        raise ValueError(f"an injection must be a dict with a 'name' key, got {inj!r}")
    check_choice("injection name", inj["name"], ALL_EFFECTS)
    name = inj["name"]
    need = {
        "joint_coulomb_friction": ("joint", "frictionloss"),
        "joint_viscous_damping": ("joint", "damping"),
        "armature": ("joint", "armature"),
        "ground_friction": ("geoms", "mu"),
        "actuator_gain": ("actuator", "gain"),
        "actuator_delay": ("actuator", "delay_s"),
        "actuator_saturation": ("actuator", "force_limit"),
        "actuator_bias": ("actuator", "bias"),
        "backlash": ("joint", "gap"),
        "body_mass": ("body", "added_mass"),
        "com_offset": ("body", "offset"),
        "sensor_bias": ("joint", "bias"),
        "external_disturbance": ("joint", "pulses"),
        "joint_spring": ("joint", "stiffness", "qref"),
        "stribeck_friction": ("joint", "static", "v_s"),
        "quadratic_drag": ("joint", "coef"),
        "cogging_torque": ("joint", "amplitude", "n", "phase"),
    }[name]
    missing = [k for k in need if k not in inj]
    if missing:
        raise ValueError(f"injection {name!r} needs key(s) {missing}; got {sorted(inj)}")
    if "joint" in need:
        _id(m, mujoco.mjtObj.mjOBJ_JOINT, inj["joint"], f"{name}: joint")
    if "actuator" in need and not (name == "actuator_delay" and inj["actuator"] == "*"):
        _id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, inj["actuator"], f"{name}: actuator")
    if "body" in need:
        _id(m, mujoco.mjtObj.mjOBJ_BODY, inj["body"], f"{name}: body")
    if "geoms" in need:
        for g in inj["geoms"]:
            _id(m, mujoco.mjtObj.mjOBJ_GEOM, g, f"{name}: geom")
    if name == "backlash":
        j = _id(m, mujoco.mjtObj.mjOBJ_JOINT, inj["joint"], "backlash: joint")
        if m.jnt_type[j] not in (_HINGE, _SLIDE) or not _joint_actuators(m, j):
            raise ValueError(f"backlash needs an actuated hinge/slide joint; {inj['joint']!r} is not")
        if not inj["gap"] > 0:
            raise ValueError(f"backlash gap must be > 0, got {inj['gap']!r}")


def _add_backlash(spec: mujoco.MjSpec, m0: mujoco.MjModel, inj: Mapping, cfg: PlantConfig,
                  h_p: float, minv: np.ndarray) -> dict:
    """Insert a rotor dof + gear-play tendon for ``inj['joint']``; returns the rotor description."""
    jname = inj["joint"]
    jid = _id(m0, mujoco.mjtObj.mjOBJ_JOINT, jname, "backlash joint")
    dof = m0.jnt_dofadr[jid]
    js = spec.joint(jname)
    body = js.parent
    parent = body.parent
    # the rotor sits in the parent body at the joint's anchor, with the joint's axis
    bquat = np.array(body.quat, float)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, bquat / np.linalg.norm(bquat))
    R = R.reshape(3, 3)
    anchor = np.array(body.pos, float) + R @ np.array(js.pos, float)
    axis = R @ np.array(js.axis, float)
    arm0 = float(m0.dof_armature[dof])
    J_m = arm0 if arm0 > 0 else cfg.rotor_inertia_frac * float(minv[dof])
    rname = f"__rotor_{jname}"
    rb = parent.add_body(name=rname, pos=anchor.tolist())
    rb.explicitinertial = True
    rb.mass = 1e-6
    rb.inertia = [1e-9, 1e-9, 1e-9]
    rj = rb.add_joint(name=rname, type=mujoco.mjtJoint(m0.jnt_type[jid]), axis=axis.tolist(),
                      armature=J_m)
    if arm0 > 0:  # the reflected rotor inertia now lives on the motor side of the gear
        js.armature = 0.0
    t = spec.add_tendon(name=f"__play_{jname}")
    t.wrap_joint(rname, 1.0)
    t.wrap_joint(jname, -1.0)
    t.limited = True
    t.range = [-float(inj["gap"]), float(inj["gap"])]
    t.solref_limit = [max(cfg.backlash_timeconst, 2 * h_p), 1.0]
    t.margin = 0.0
    acts = _joint_actuators(m0, jid)
    for a in acts:
        spec.actuators[a].target = rname
    del rj
    return {"joint": jname, "rotor": rname, "rotor_inertia": J_m, "actuators": acts}


@dataclass
class PlantModel:
    """A compiled plant and how it maps onto the nominal model."""

    model: mujoco.MjModel
    nominal: mujoco.MjModel
    qpos_idx: np.ndarray  # plant qpos indices of the nominal qpos [nq]
    qvel_idx: np.ndarray  # plant qvel indices of the nominal qvel [nv]
    injections: list
    rotors: list = field(default_factory=list)


def build_plant_model(nominal_xml, injections: Sequence[Mapping] = (), config: PlantConfig = PlantConfig()) -> PlantModel:
    """Compile the plant: the nominal MJCF plus the injections, at the plant's fidelity.

    Args:
      nominal_xml: path or XML string of the nominal model (what the diagnosis sees).
      injections: list of dicts ``{"name": effect, <target>: ..., <magnitudes>: ...}`` (see the
        module docstring for the keys of each effect).
      config: :class:`PlantConfig`.
    """
    check_positive_int("config.substeps", config.substeps)
    m0 = mujoco.MjModel.from_xml_path(str(nominal_xml)) if not str(nominal_xml).lstrip().startswith("<") \
        else mujoco.MjModel.from_xml_string(str(nominal_xml))
    injections = [dict(i) for i in injections]
    for inj in injections:
        _check_injection(m0, inj)
    h_p = float(m0.opt.timestep) / config.substeps
    spec = load_spec(nominal_xml)
    minv = diag_inertia(m0)
    rotors = [_add_backlash(spec, m0, inj, config, h_p, minv) for inj in injections if inj["name"] == "backlash"]
    m = spec.compile()
    m.opt.timestep = h_p
    m.opt.iterations = config.iterations
    m.opt.ls_iterations = config.ls_iterations
    m.opt.tolerance = config.tolerance
    m.dof_solref[:] = [max(config.friction_timeconst, 2 * h_p), 1.0]
    m.dof_solimp[:] = config.friction_solimp

    def jid(name):
        return _id(m, mujoco.mjtObj.mjOBJ_JOINT, name, "joint")

    for inj in injections:
        n = inj["name"]
        if n in ("joint_coulomb_friction", "joint_viscous_damping", "armature"):
            d = m.jnt_dofadr[jid(inj["joint"])]
            fld = {"joint_coulomb_friction": ("dof_frictionloss", "frictionloss"),
                   "joint_viscous_damping": ("dof_damping", "damping"),
                   "armature": ("dof_armature", "armature")}[n]
            getattr(m, fld[0])[d] += float(inj[fld[1]])
        elif n == "ground_friction":
            for g in inj["geoms"]:
                m.geom_friction[_id(m, mujoco.mjtObj.mjOBJ_GEOM, g, "geom"), 0] = float(inj["mu"])
        elif n == "actuator_gain":
            a = _id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, inj["actuator"], "actuator")
            k = float(inj["gain"])
            m.actuator_gainprm[a, 0] *= k
            if m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE:
                m.actuator_biasprm[a, 1:3] *= k
                m.actuator_biasprm[a, 0] *= k
        elif n == "actuator_saturation":
            a = _id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, inj["actuator"], "actuator")
            if not is_motor(m, a):
                lim = float(inj["force_limit"])
                m.actuator_forcelimited[a] = 1
                lo, hi = m.actuator_forcerange[a]
                if lo < hi:  # an existing range: the tighter one wins
                    m.actuator_forcerange[a] = [max(lo, -lim), min(hi, lim)]
                else:
                    m.actuator_forcerange[a] = [-lim, lim]
        elif n == "body_mass":
            m.body_mass[_id(m, mujoco.mjtObj.mjOBJ_BODY, inj["body"], "body")] += float(inj["added_mass"])
        elif n == "com_offset":
            m.body_ipos[_id(m, mujoco.mjtObj.mjOBJ_BODY, inj["body"], "body")] += np.asarray(inj["offset"], float)
        elif n == "joint_spring":
            j = jid(inj["joint"])
            m.jnt_stiffness[j] = float(inj["stiffness"])
            m.qpos_spring[m.jnt_qposadr[j]] = float(inj["qref"])
    d = mujoco.MjData(m)
    mujoco.mj_setConst(m, d)

    # nominal joints inside the plant (rotor joints are extra)
    qpos_idx, qvel_idx = [], []
    for j in range(m0.njnt):
        name = mujoco.mj_id2name(m0, mujoco.mjtObj.mjOBJ_JOINT, j)
        pj = jid(name) if name else j
        nq = {_FREE: 7, _BALL: 4}.get(int(m0.jnt_type[j]), 1)
        nv = {_FREE: 6, _BALL: 3}.get(int(m0.jnt_type[j]), 1)
        qpos_idx += list(range(m.jnt_qposadr[pj], m.jnt_qposadr[pj] + nq))
        qvel_idx += list(range(m.jnt_dofadr[pj], m.jnt_dofadr[pj] + nv))
    return PlantModel(m, m0, np.array(qpos_idx, int), np.array(qvel_idx, int), injections, rotors)


# ============================================================================ sensors
class Sensors:
    """Encoder/estimator model applied to the true ``qpos``/``qvel`` (see module docstring)."""

    def __init__(self, m0: mujoco.MjModel, config: PlantConfig, injections, rng: np.random.Generator):
        self.m0, self.cfg, self.rng = m0, config, rng
        self.bias = np.zeros(m0.nq)
        for inj in injections:
            if inj["name"] == "sensor_bias":
                j = _id(m0, mujoco.mjtObj.mjOBJ_JOINT, inj["joint"], "sensor_bias joint")
                if m0.jnt_type[j] not in (_HINGE, _SLIDE):
                    raise ValueError("sensor_bias applies to hinge/slide joints only")
                self.bias[m0.jnt_qposadr[j]] += float(inj["bias"])
        self.res = np.zeros(m0.nq)
        self.scalar = np.zeros(m0.nq, bool)
        self.free = []
        for j in range(m0.njnt):
            a = m0.jnt_qposadr[j]
            t = int(m0.jnt_type[j])
            if t == _HINGE:
                self.scalar[a] = True
                self.res[a] = 2 * np.pi / config.encoder_counts if config.encoder_counts else 0.0
            elif t == _SLIDE:
                self.scalar[a] = True
                self.res[a] = config.slide_resolution
            elif t == _FREE:
                self.free.append((a, a + 3, a + 7))
            elif t == _BALL:
                self.free.append((None, a, a + 4))

    def qpos(self, q: np.ndarray) -> np.ndarray:
        """Measured positions ``[..., nq]`` from true ones (new noise each call)."""
        q = np.array(q, float, copy=True)
        y = q + self.bias
        s = self.scalar
        y[..., s] += self.cfg.qpos_noise * self.rng.standard_normal(y[..., s].shape)
        r = self.res
        quant = s & (r > 0)
        y[..., quant] = np.round(y[..., quant] / r[quant]) * r[quant]
        for p, qa, qb in self.free:
            if p is not None:
                y[..., p:qa] += self.cfg.free_pos_noise * self.rng.standard_normal(y[..., p:qa].shape)
            quats = y[..., qa:qb].reshape(-1, 4)
            for i in range(quats.shape[0]):
                dq = np.zeros(4)
                mujoco.mju_axisAngle2Quat(dq, self.rng.standard_normal(3) + 1e-12,
                                          self.cfg.free_rot_noise * abs(self.rng.standard_normal()))
                out = np.zeros(4)
                mujoco.mju_mulQuat(out, quats[i], dq)
                quats[i] = out / np.linalg.norm(out)
            y[..., qa:qb] = quats.reshape(y[..., qa:qb].shape)
        return y

    def qvel(self, v: np.ndarray) -> np.ndarray:
        v = np.array(v, float, copy=True)
        v = v + self.cfg.qvel_noise * self.rng.standard_normal(v.shape)
        if self.cfg.qvel_resolution > 0:
            v = np.round(v / self.cfg.qvel_resolution) * self.cfg.qvel_resolution
        return v


# ============================================================================ excitation
def multisine(rng: np.random.Generator, n: int, dt: float, low, high, *, n_freq: int = 5,
              f_min: float = 0.1, f_max: float = 2.0, amplitude: float = 0.8,
              rest_fraction: float = 0.2, noise_fraction: float = 0.25, noise_cutoff: float = 3.0,
              center=None) -> np.ndarray:
    r"""A random smooth excitation ``[n, nu]`` inside ``[low, high]``.

    Per channel :math:`u(t) = c + a\,w(t)\,\frac{s(t)}{\max|s|}` with a random multisine plus
    low-pass filtered noise :math:`s = \sum_k A_k \sin(2\pi f_k t + \phi_k) + \eta(t)`,
    :math:`f_k \sim U(f_{min}, f_{max})` [Hz], a smooth envelope :math:`w \in [0, 1]` that rests
    (:math:`w = 0`) about ``rest_fraction`` of the time (stick phases identify dry friction) and
    :math:`a = ` ``amplitude`` × half the range.
    """
    low, high = np.broadcast_arrays(np.asarray(low, float), np.asarray(high, float))
    nu = low.shape[0]
    t = np.arange(n) * dt
    c = 0.5 * (low + high) if center is None else np.broadcast_to(np.asarray(center, float), (nu,))
    half = np.minimum(high - c, c - low)
    out = np.zeros((n, nu))
    for i in range(nu):
        f = rng.uniform(f_min, f_max, n_freq)
        A = rng.uniform(0.3, 1.0, n_freq) / np.sqrt(np.arange(1, n_freq + 1))
        ph = rng.uniform(0, 2 * np.pi, n_freq)
        s = (A[None] * np.sin(2 * np.pi * f[None] * t[:, None] + ph[None])).sum(1)
        s /= max(np.abs(s).max(), 1e-12)
        if noise_fraction > 0:
            e = rng.standard_normal(n)
            alpha = 1 - np.exp(-2 * np.pi * noise_cutoff * dt)
            for k in range(1, n):  # first-order low-pass, then a second pass for smoothness
                e[k] = e[k - 1] + alpha * (e[k] - e[k - 1])
            for k in range(1, n):
                e[k] = e[k - 1] + alpha * (e[k] - e[k - 1])
            e /= max(np.abs(e).max(), 1e-12)
            s = (1 - noise_fraction) * s + noise_fraction * e
            s /= max(np.abs(s).max(), 1e-12)
        w = np.ones(n)
        if rest_fraction > 0:
            T = n * dt
            n_rest = max(1, int(round(rest_fraction * T / 1.0)))
            for _ in range(n_rest):
                t0, width = rng.uniform(0.5, max(T - 1.5, 0.6)), rng.uniform(0.6, 1.2)
                x = (t - t0) / width
                w *= 1 - np.exp(-(np.clip(x, -50, 50) * 3.0) ** 8)  # flat-bottomed notch
        out[:, i] = c[i] + amplitude * half[i] * w * s
    return np.clip(out, low, high)


# ============================================================================ the plant
@dataclass
class PlantRun:
    """What one simulation produced. ``log`` is what the diagnosis reads; ``trace`` is ground
    truth for tests (true states, applied controls at the plant rate) and never written to a log."""

    log: dict
    trace: dict


Controller = Callable[[float, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


class Plant:
    """The high-fidelity plant of one benchmark case.

    Args:
      nominal_xml: path (or XML string) of the nominal MJCF.
      injections: effect injections (see module docstring).
      config: :class:`PlantConfig`.
      log_dt: log sample period [s]; must be a multiple of the nominal timestep.
    """

    def __init__(self, nominal_xml, injections: Sequence[Mapping] = (), config: PlantConfig = PlantConfig(),
                 *, log_dt: float = 0.01):
        self.config = config
        self.pm = build_plant_model(nominal_xml, injections, config)
        self.m, self.m0 = self.pm.model, self.pm.nominal
        h = float(self.m0.opt.timestep)
        k = log_dt / h
        if abs(k - round(k)) > 1e-6 or round(k) < 1:
            raise ValueError(f"log_dt={log_dt} must be a positive multiple of the nominal timestep {h}")
        self.log_dt = float(log_dt)
        self.n_sub = int(round(k)) * config.substeps  # plant steps per log sample
        self.h_p = float(self.m.opt.timestep)
        self.injections = self.pm.injections
        self._prepare_command_path()

    # --------------------------------------------------------------- command path
    def _prepare_command_path(self):
        m, m0 = self.m, self.m0
        nu = m0.nu
        self.delay_steps = np.zeros(nu, int)
        self.bias = np.zeros(nu)
        self.ctrl_clip = np.full((nu, 2), [-np.inf, np.inf])
        self.pulses = []  # (dof_plant, A, t0, width)
        self.state_forces = []  # (name, dof_plant, qposadr_plant, params)
        for inj in self.injections:
            n = inj["name"]
            if n == "actuator_delay" and inj["actuator"] == "*":  # the whole command path
                self.delay_steps[:] = int(round(float(inj["delay_s"]) / self.h_p))
            elif n in _ACTUATOR_EFFECTS:
                a = _id(m0, mujoco.mjtObj.mjOBJ_ACTUATOR, inj["actuator"], "actuator")
                if n == "actuator_delay":
                    self.delay_steps[a] = int(round(float(inj["delay_s"]) / self.h_p))
                elif n == "actuator_bias":
                    self.bias[a] += float(inj["bias"])
                elif n == "actuator_saturation" and is_motor(m0, a):
                    lim = float(inj["force_limit"]) / abs(float(m0.actuator_gainprm[a, 0]))
                    self.ctrl_clip[a] = [-lim, lim]
            elif n == "external_disturbance":
                j = _id(m, mujoco.mjtObj.mjOBJ_JOINT, inj["joint"], "joint")
                dof = m.jnt_dofadr[j] + int(inj.get("dof", 0))
                for p in inj["pulses"]:
                    self.pulses.append((dof, float(p["amplitude"]), float(p["t0"]), float(p["width"])))
            elif n in _STATE_FORCE_EFFECTS:
                j = _id(m, mujoco.mjtObj.mjOBJ_JOINT, inj["joint"], "joint")
                self.state_forces.append((n, m.jnt_dofadr[j], m.jnt_qposadr[j], inj))
        self.ctrllimited = m.actuator_ctrllimited.astype(bool)

    def applied_controls(self, u_cmd: np.ndarray) -> np.ndarray:
        """Plant-rate applied controls ``[(N-1)·n_sub, nu]`` from log-rate commands ``u_cmd [N, nu]``
        (zero-order hold, then delay, bias, saturation)."""
        N = u_cmd.shape[0]
        S = (N - 1) * self.n_sub
        hold = np.repeat(u_cmd[:-1], self.n_sub, axis=0) if N > 1 else np.zeros((0, u_cmd.shape[1]))
        idx = np.arange(S)[:, None] - self.delay_steps[None, :]
        idx = np.clip(idx, 0, None)
        ua = np.take_along_axis(hold, idx, axis=0) if S else hold
        ua = ua + self.bias[None]
        return np.clip(ua, self.ctrl_clip[:, 0], self.ctrl_clip[:, 1])

    def disturbance(self, S: int) -> np.ndarray:
        """Plant-rate ``qfrc_applied [S, nv_plant]`` of the disturbance pulses."""
        q = np.zeros((S, self.m.nv))
        if not self.pulses:
            return q
        t = np.arange(S) * self.h_p
        for dof, A, t0, w in self.pulses:
            x = (t - t0) / w
            inside = (x >= 0) & (x <= 1)
            q[:, dof] += np.where(inside, A * np.sin(np.pi * np.clip(x, 0, 1)) ** 2, 0.0)
        return q

    def _state_force(self, d: mujoco.MjData) -> np.ndarray:
        f = np.zeros(self.m.nv)
        eps = self.config.tanh_width
        for n, dof, qa, p in self.state_forces:
            v, q = d.qvel[dof], d.qpos[qa]
            if n == "stribeck_friction":
                f[dof] -= float(p["static"]) * np.exp(-(v / float(p["v_s"])) ** 2) * np.tanh(v / eps)
            elif n == "quadratic_drag":
                f[dof] -= float(p["coef"]) * v * abs(v)
            elif n == "cogging_torque":
                f[dof] += float(p["amplitude"]) * np.sin(float(p["n"]) * q + float(p["phase"]))
        return f

    # --------------------------------------------------------------- state handling
    def initial_data(self, qpos0, qvel0) -> mujoco.MjData:
        d = mujoco.MjData(self.m)
        d.qpos[self.pm.qpos_idx] = qpos0
        d.qvel[self.pm.qvel_idx] = qvel0
        for r in self.pm.rotors:  # rotor starts at its load's position (centred in the gap)
            jr = _id(self.m, mujoco.mjtObj.mjOBJ_JOINT, r["rotor"], "rotor")
            jl = _id(self.m, mujoco.mjtObj.mjOBJ_JOINT, r["joint"], "joint")
            d.qpos[self.m.jnt_qposadr[jr]] = d.qpos[self.m.jnt_qposadr[jl]]
            d.qvel[self.m.jnt_dofadr[jr]] = d.qvel[self.m.jnt_dofadr[jl]]
        mujoco.mj_forward(self.m, d)
        return d

    # --------------------------------------------------------------- run
    def run(self, n_samples: int, qpos0, qvel0, *, u_ff: np.ndarray | None = None,
            controller: Controller | None = None, rng: np.random.Generator | None = None,
            force_loop: bool = False) -> PlantRun:
        """Simulate ``n_samples`` log samples (``(n_samples - 1) · log_dt`` seconds).

        Args:
          n_samples: number of log rows ``N``.
          qpos0, qvel0: initial nominal-model state ``[nq]``, ``[nv]``.
          u_ff: open-loop commands ``[N, nu]`` (zero-order hold at the log rate).
          controller: optional feedback ``(t, qpos_meas, qvel_meas, act) -> u [nu]`` evaluated
            at each log sample on *measured* states; its output is added to ``u_ff`` (if any),
            then clipped to the control range; that command is what the log records.
          rng: noise generator (sensor noise).
          force_loop: use the Python ``mj_step`` loop even when ``mujoco.rollout`` would do.

        Returns:
          :class:`PlantRun` with ``log = {time [N], qpos [N,nq], qvel [N,nv], ctrl [N,nu],
          joint_names, actuator_names}`` and the ground-truth ``trace``.
        """
        check_positive_int("n_samples", n_samples)
        rng = np.random.default_rng() if rng is None else rng
        m, m0 = self.m, self.m0
        N, nu = int(n_samples), m0.nu
        if u_ff is None and controller is None:
            raise ValueError("run needs u_ff [N, nu] and/or a controller")
        if u_ff is not None:
            u_ff = np.asarray(u_ff, float)
            if u_ff.shape != (N, nu):
                raise ValueError(f"u_ff must have shape ({N}, {nu}), got {u_ff.shape}")
        sensors = Sensors(m0, self.config, self.injections, rng)
        lo = np.where(self.ctrllimited, m.actuator_ctrlrange[:, 0], -np.inf)
        hi = np.where(self.ctrllimited, m.actuator_ctrlrange[:, 1], np.inf)
        S = (N - 1) * self.n_sub
        qfrc = self.disturbance(S)
        d = self.initial_data(qpos0, qvel0)
        use_rollout = controller is None and not self.state_forces and not force_loop
        qpos_true = np.zeros((N, m0.nq))
        qvel_true = np.zeros((N, m0.nv))
        plant_qpos = np.zeros((N, m.nq))
        qpos_true[0], qvel_true[0] = d.qpos[self.pm.qpos_idx], d.qvel[self.pm.qvel_idx]
        plant_qpos[0] = d.qpos
        if use_rollout:
            u_cmd = np.clip(u_ff, lo, hi)
            ua = self.applied_controls(u_cmd)
            spec = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
            x0 = np.zeros(mujoco.mj_stateSize(m, spec))
            mujoco.mj_getState(m, d, x0, spec)
            ctrl_spec = int(mujoco.mjtState.mjSTATE_CTRL) | int(mujoco.mjtState.mjSTATE_QFRC_APPLIED)
            control = np.concatenate([ua, qfrc], axis=1)[None]
            states, _ = mj_rollout.rollout(m, mujoco.MjData(m), x0[None], control, control_spec=ctrl_spec,
                                           nstep=S)
            states = states[0]
            rec = states[self.n_sub - 1::self.n_sub]  # state after each log period
            plant_qpos[1:] = rec[:, 1:1 + m.nq]
            qpos_true[1:] = rec[:, 1:1 + m.nq][:, self.pm.qpos_idx]
            qvel_true[1:] = rec[:, 1 + m.nq:1 + m.nq + m.nv][:, self.pm.qvel_idx]
            qpos_meas, qvel_meas = sensors.qpos(qpos_true), sensors.qvel(qvel_true)
            applied = ua
        else:
            u_cmd = np.zeros((N, nu))
            applied = np.zeros((S, nu))
            qpos_meas = np.zeros((N, m0.nq))
            qvel_meas = np.zeros((N, m0.nv))
            hold = np.zeros((S + 1, nu))
            for k in range(N):
                qpos_true[k], qvel_true[k] = d.qpos[self.pm.qpos_idx], d.qvel[self.pm.qvel_idx]
                plant_qpos[k] = d.qpos
                qpos_meas[k] = sensors.qpos(qpos_true[k][None])[0]
                qvel_meas[k] = sensors.qvel(qvel_true[k])
                u = np.zeros(nu) if u_ff is None else u_ff[k].copy()
                if controller is not None:
                    u = u + np.asarray(controller(k * self.log_dt, qpos_meas[k], qvel_meas[k], d.act.copy()), float)
                u_cmd[k] = np.clip(u, lo, hi)
                if k == N - 1:
                    break
                i0 = k * self.n_sub
                hold[i0:i0 + self.n_sub] = u_cmd[k]
                for s in range(self.n_sub):
                    i = i0 + s
                    ua = hold[np.maximum(i - self.delay_steps, 0), np.arange(nu)] + self.bias
                    ua = np.clip(ua, self.ctrl_clip[:, 0], self.ctrl_clip[:, 1])
                    applied[i] = ua
                    d.ctrl[:] = ua
                    d.qfrc_applied[:] = qfrc[i] + (self._state_force(d) if self.state_forces else 0.0)
                    mujoco.mj_step(m, d)
        log = {
            "time": np.arange(N) * self.log_dt,
            "qpos": qpos_meas,
            "qvel": qvel_meas,
            "ctrl": u_cmd,
            "joint_names": np.array(joint_names(m0)),
            "actuator_names": np.array(actuator_names(m0)),
        }
        trace = {"qpos": qpos_true, "qvel": qvel_true, "plant_qpos": plant_qpos, "applied_ctrl": applied, "qfrc_applied": qfrc,
                 "plant_dt": self.h_p, "n_sub": self.n_sub, "used_rollout": use_rollout}
        return PlantRun(log, trace)


# ============================================================================ files
LOG_KEYS = ("time", "qpos", "qvel", "ctrl", "joint_names", "actuator_names")


def save_log(path, log: Mapping) -> Path:
    """Write a log ``.npz`` with exactly :data:`LOG_KEYS` (nothing about the injected effects)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    missing = [k for k in LOG_KEYS if k not in log]
    if missing:
        raise ValueError(f"log lacks key(s) {missing}")
    np.savez_compressed(path, **{k: np.asarray(log[k]) for k in LOG_KEYS})
    return path


def save_labels(path, labels: Mapping) -> Path:
    """Write the ground-truth labels JSON (a file the diagnosis never reads)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(jsonable(labels), indent=1))
    return path


def copy_model(m: mujoco.MjModel) -> mujoco.MjModel:
    return copy.deepcopy(m)
