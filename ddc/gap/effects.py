r"""The effect library: each candidate cause of a sim-to-real gap as a parametric augmentation of
the nominal model, with physical units, a prior range and a known signature.

All effects live in ONE parameter vector :math:`\theta \in \mathbb R^P` (:class:`Layout`), the union
of every effect's parameters. At :attr:`Layout.neutral` every effect is switched off and the
augmented simulator (``ddc.gap.simulate.Plant``) reproduces the nominal model (to rounding). A
*candidate* is a subset of :math:`\theta` that is free while the rest stays neutral, so the whole
library is fitted with the same compiled functions.

=========================  ==========  ===========  =====================================================
effect                     per         unit         augmentation (site)
=========================  ==========  ===========  =====================================================
joint_coulomb_friction     dof         N·m | N      ``dof_frictionloss += c`` (model; MuJoCo's dry-friction
                                                    constraint, solved by MJX's solver)
joint_viscous_damping      dof         N·m·s/rad    ``dof_damping += b`` (model)
armature                   dof         kg·m² | kg   ``dof_armature += a`` (model)
ground_friction            global      1            ``geom_friction[:, 0] *= s`` for every geom (model;
                                                    contact μ = s·max(μ₁, μ₂))
actuator_gain              actuator    1            actuator force ``× k``: ``gainprm[:, :3]`` and
                                                    ``biasprm[:, :3]`` scaled (model)
actuator_delay             global      s            applied ctrl :math:`u(t-\tau)` of the zero-order-held
                                                    logged ctrl, averaged over each physics step (input)
actuator_saturation        actuator    N·m | N      force clipped to ``[-F, F]`` via ``actuator_forcerange``
                                                    (model; neutral F = +inf)
actuator_bias              actuator    N·m | N      actuator force ``+ β`` (input: ``ctrl += β / gain``)
backlash                   actuator    rad | m,     gear play: a rotor of inertia ``J`` [kg·m²] carries the
                                       kg·m²        actuator and drives the joint only at the ends of a gap
                                                    ``[-δ, δ]`` (input/force, see below)
body_mass                  body        kg           ``body_mass += Δm``: a point payload at the body's COM
                                                    (inertia about the COM unchanged) (model)
com_offset                 body×xyz    m            ``body_ipos += r`` (body frame) (model)
sensor_bias                joint       rad | m      logged ``qpos = q + b``: the true initial state is
                                                    ``q_log − b``, the prediction is compared as ``q + b``
                                                    (output)
external_disturbance       event×dof   N·m | N, s   ``qfrc_applied += A exp(-(t−t_c)²/(2w²))``, one
                                                    Gaussian pulse per detected event (force)
=========================  ==========  ===========  =====================================================

Backlash model. For an actuator on a hinge/slide joint (joint transmission, gear ``g``) the motor
force ``τ = g f`` acts on a rotor of inertia :math:`J_r = J + a_0` (``a_0``: the dof's nominal
armature, which is reflected rotor inertia and so moves onto the rotor) with absolute velocity
:math:`w` and play :math:`p = q_m - q \in [-\delta, \delta]`. Each physics step of length ``h``
predicts the free play :math:`\hat p = p + h(w - \dot q) + h^2(τ/J_r - \ddot q_{prev})`, with the
load's acceleration of the previous step. If :math:`|\hat p| \ge \delta` the rotor is *coupled*:
the joint gets ``τ`` plus the plastic impact :math:`J_r (w - \dot q)/h` (zero once engaged) and
:math:`J_r` as extra armature for that step (so MJX solves the coupled inertia implicitly); after
the step :math:`w = \dot q`, :math:`p = \pm\delta`. This is exactly the contact-force sign rule
:math:`τ - J_r \ddot q \gtrless 0` of a rigid stop. Otherwise the joint gets nothing from the
actuator, :math:`w \mathrel{+}= hτ/J_r` and :math:`p \mathrel{+}= h(w - \dot q)`. The play at a
window start is not logged: it is replayed at the log rate over the ``Hb`` logged steps before the
start (``Plant.backlash_history_s``, 1 s), from engaged on the side the motor pushed. For a
position/velocity servo the force is evaluated at the rotor (``q + p``, ``w``). ``δ = 0`` is
exactly the nominal path. Signature: torque drop-outs and impacts at every reversal of the
actuator force, growing with ``δ J``, and ``J`` as armature while engaged.

Priors (:func:`build_layout`) are set from the model and the logs' scales: ``τ_d`` = RMS of the
nominal actuator+bias generalized force on dof ``d``, ``v_d`` = RMS velocity, ``M_dd`` = mean
diagonal inertia, ``f_a`` = max |nominal actuator force|; see the table in the code. The disturbance
pulses are initialized from the events found by ``ddc.gap.localize``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

__all__ = ["Effect", "EFFECTS", "EFFECT_NAMES", "Layout", "build_layout", "K_EVENTS", "BIG_FORCE"]

K_EVENTS = 4  # slots for external-disturbance pulses (fixed so the compiled simulator never changes)
BIG_FORCE = 1e10  # "no saturation" force limit (a clip that never binds)
TINY_FRICTION = 1e-8  # compiled frictionloss so the dry-friction rows exist (N·m or N); see simulate.py


@dataclass(frozen=True)
class Effect:
    """Documentation of one library effect (see the module table)."""

    name: str
    per: str
    unit: str
    site: str
    augmentation: str
    signature: str
    smooth: bool  # gradients informative everywhere (else grid/zero-order initialization is used)


EFFECTS: dict[str, Effect] = {e.name: e for e in [
    Effect("joint_coulomb_friction", "dof", "N·m (hinge) / N (slide)", "model",
           "dof_frictionloss += c", "constant force opposing velocity; sticking at low speed; residual "
           "sign follows -sign(qvel)", False),
    Effect("joint_viscous_damping", "dof", "N·m·s/rad / N·s/m", "model", "dof_damping += b",
           "force proportional to -qvel; residual grows with speed", True),
    Effect("armature", "dof", "kg·m² / kg", "model", "dof_armature += a",
           "force proportional to -qacc; shows in fast accelerations, slows the response", True),
    Effect("ground_friction", "global", "1 (scale of μ)", "model", "geom_friction[:, 0] *= s",
           "only in contact; tangential residual while sliding", False),
    Effect("actuator_gain", "actuator", "1", "model", "actuator force × k",
           "residual proportional to the actuator force", True),
    Effect("actuator_delay", "global", "s", "input", "ctrl(t − τ), step-averaged",
           "residual proportional to d ctrl/dt; phase lag of the response to control changes", False),
    Effect("actuator_saturation", "actuator", "N·m / N", "model", "force clipped to ±F",
           "residual only when |force| > F, with sign of the force", False),
    Effect("actuator_bias", "actuator", "N·m / N", "input", "actuator force + β",
           "constant force offset on the actuated joint", True),
    Effect("backlash", "actuator", "rad / m (gap δ), kg·m² (rotor J)", "input+force",
           "gear play with a rotor", "drop-outs and impacts at reversals of the actuator force", False),
    Effect("body_mass", "body", "kg", "model", "body_mass += Δm (point payload at the COM)",
           "gravity and inertia forces scaled on the body's subtree", True),
    Effect("com_offset", "body xyz", "m", "model", "body_ipos += r",
           "configuration-dependent gravity torque (phase of sin q), inertia coupling", True),
    Effect("sensor_bias", "measured joint", "rad / m", "output", "qpos_log = q + b",
           "constant position offset; through gravity a configuration-dependent force", True),
    Effect("external_disturbance", "event × dof", "N·m / N; s", "force",
           "qfrc_applied += A exp(-(t − t_c)² / (2 w²))", "large residual force in a short time window "
           "unrelated to state and control", False),
]}
EFFECT_NAMES = tuple(EFFECTS)
#: effects with one parameter per hinge/slide dof (Coulomb, viscous, armature)
PER_DOF_EFFECTS = tuple(n for n, e in EFFECTS.items() if e.per == "dof")

_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)


@dataclass
class Layout:
    """The union parameter vector θ [P] of the whole library for one model and data set.

    Attributes:
      names: ``[P]`` parameter names, e.g. ``"joint_viscous_damping[hinge]"``.
      effect: ``[P]`` effect name of each entry.
      unit: ``[P]`` unit strings.
      neutral, lo, hi: ``[P]`` neutral value and prior box (the fit stays inside ``[lo, hi]``).
      slices: effect name → slice of θ.
      applicable: effect name → (bool, reason) — an effect with no possible signature on this model
        (e.g. ground friction without contacts) is not fitted and says why.
      index: effect name → the model objects its entries act on (dof/actuator/body/joint names).
      sizes: the integer sizes the simulator is compiled for.
    """

    names: list
    effect: list
    unit: list
    neutral: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    slices: dict
    applicable: dict
    index: dict
    sizes: dict
    scales: dict = field(default_factory=dict)

    @property
    def P(self) -> int:
        return len(self.names)

    def indices(self, effects) -> np.ndarray:
        """θ indices of the free parameters of a candidate (one effect name, or several)."""
        if isinstance(effects, str):
            effects = [effects]
        out = []
        for e in effects:
            s = self.slices[e]
            out.extend(range(s.start, s.stop))
        return np.asarray(out, int)

    def split(self, theta) -> dict:
        """θ → {effect: values} (numpy)."""
        theta = np.asarray(theta)
        return {e: theta[s] for e, s in self.slices.items()}

    def describe(self, theta, idx=None) -> dict:
        """``{param name: value}`` for entries ``idx`` (default: all)."""
        idx = range(self.P) if idx is None else idx
        return {self.names[i]: float(theta[i]) for i in idx}


def _name(m, obj, i, prefix):
    return mujoco.mj_id2name(m, obj, i) or f"{prefix}{i}"


def actuator_joint(m: mujoco.MjModel, a: int) -> int | None:
    """The joint id that actuator ``a`` drives through a joint transmission; None for any other
    transmission (tendon, site, body), which has no single joint to charge the effect to."""
    if int(m.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
        return None
    return int(m.actuator_trnid[a, 0])


def build_layout(m: mujoco.MjModel, scales: dict, measured_joints, *, event_windows=()) -> Layout:
    """Build θ's layout and priors.

    Args:
      m: the nominal model (before the simulator's structural tweaks).
      scales: data scales (``tau [nv]`` N·m (RMS), optional ``tau_peak [nv]`` N·m (a peak; the
        Coulomb prior's upper end, since a friction above every force that acts on the joint
        would hold it still; default ``tau``), ``vel [nv]``, ``Mdiag [nv]``, ``fmax [nu]`` actuator
        force, ``dt`` s, ``contacts`` bool — any contact in the nominal one-step simulation,
        ``events``: list of ``(t_start, t_end)`` global seconds).
      measured_joints: model joint names whose ``qpos`` the logs measure.
    """
    names, eff, unit, neu, lo, hi = [], [], [], [], [], []
    slices, applicable, index = {}, {}, {}
    nv, nu = m.nv, m.nu
    tau = np.maximum(np.asarray(scales["tau"], float), 1e-3)
    tau_pk = np.maximum(np.asarray(scales.get("tau_peak", tau), float), tau)
    vel = np.maximum(np.asarray(scales["vel"], float), 1e-2)
    Md = np.maximum(np.asarray(scales["Mdiag"], float), 1e-6)
    fmax = np.maximum(np.asarray(scales["fmax"], float), 1e-3) if nu else np.zeros(0)
    dt = float(scales["dt"])

    dof_sel = [d for d in range(nv) if int(m.jnt_type[m.dof_jntid[d]]) in (_HINGE, _SLIDE)]
    dof_names = [_name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.dof_jntid[d]), "dof") for d in dof_sel]
    slide = [int(m.jnt_type[m.dof_jntid[d]]) == _SLIDE for d in dof_sel]
    act_names = [_name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a, "actuator") for a in range(nu)]
    movable = [b for b in range(1, m.nbody) if m.body_weldid[b] != 0 and m.body_mocapid[b] < 0]
    bodies = [b for b in movable if m.body_mass[b] > 0]
    if len(bodies) > 6:  # payloads sit on a floating base or at the end of a chain
        children = {int(m.body_parentid[b]) for b in range(1, m.nbody)}
        bases = [b for b in bodies if int(m.body_parentid[b]) == 0 and m.body_jntnum[b] > 0
                 and int(m.jnt_type[m.body_jntadr[b]]) == int(mujoco.mjtJoint.mjJNT_FREE)]
        bodies = (bases + [b for b in bodies if b not in children and b not in bases])[:6]
    body_names = [_name(m, mujoco.mjtObj.mjOBJ_BODY, b, "body") for b in bodies]
    mtot = float(np.sum(m.body_mass[movable])) if movable else 1.0

    def add(effect, pnames, units, n0, l, h):
        s = len(names)
        names.extend(f"{effect}[{p}]" for p in pnames)
        eff.extend([effect] * len(pnames))
        unit.extend(units)
        neu.extend(n0)
        lo.extend(l)
        hi.extend(h)
        slices[effect] = slice(s, len(names))

    # joint-level
    fl0 = m.dof_frictionloss[dof_sel]
    add("joint_coulomb_friction", dof_names, ["N" if s else "N·m" for s in slide], [0.0] * len(dof_sel),
        [-max(f - TINY_FRICTION, 0.0) for f in fl0], [float(tau_pk[d]) for d in dof_sel])
    add("joint_viscous_damping", dof_names, ["N·s/m" if s else "N·m·s/rad" for s in slide], [0.0] * len(dof_sel),
        [-float(m.dof_damping[d]) for d in dof_sel], [float(tau[d] / vel[d]) for d in dof_sel])
    add("armature", dof_names, ["kg" if s else "kg·m²" for s in slide], [0.0] * len(dof_sel),
        [-float(m.dof_armature[d]) for d in dof_sel], [float(2.0 * Md[d]) for d in dof_sel])
    add("ground_friction", ["scale"], ["1"], [1.0], [0.1], [4.0])
    index.update({**{e: dof_names for e in PER_DOF_EFFECTS}, "ground_friction": ["all geoms"]})
    for e in PER_DOF_EFFECTS:
        applicable[e] = (bool(dof_sel), "" if dof_sel else "no hinge/slide dofs")
    applicable["ground_friction"] = (bool(scales.get("contacts", False)),
                                     "" if scales.get("contacts", False) else "no contact in the nominal "
                                     "simulation of the logs")

    # actuator-level
    gain0 = m.actuator_gainprm[:, 0] if nu else np.zeros(0)
    fixed = [int(m.actuator_gaintype[a]) == int(mujoco.mjtGain.mjGAIN_FIXED) and abs(gain0[a]) > 0 for a in range(nu)]
    # an actuator whose force is identically zero (gain and bias terms all 0: spot's five command-filter
    # pseudo-actuators, which only integrate their input into act) carries no gain, limit or offset a
    # fit could see; its columns would be zero at every step and each cost a finite difference
    live = [bool(np.any(m.actuator_gainprm[a, :3] != 0)
                 or (int(m.actuator_biastype[a]) != int(mujoco.mjtBias.mjBIAS_NONE)
                     and np.any(m.actuator_biasprm[a, :3] != 0))) for a in range(nu)]
    add("actuator_gain", act_names, ["1"] * nu, [1.0] * nu, [0.3] * nu, [3.0] * nu)
    tau_max = float(min(max(0.05, 6 * dt), 0.25))
    add("actuator_delay", ["all"], ["s"], [0.0], [0.0], [tau_max])
    add("actuator_saturation", act_names, ["N" if False else "N·m|N"] * nu, [BIG_FORCE] * nu,
        [float(0.05 * fmax[a]) for a in range(nu)], [float(fmax[a]) for a in range(nu)])
    add("actuator_bias", act_names, ["N·m|N"] * nu, [0.0] * nu, [float(-0.5 * fmax[a]) for a in range(nu)],
        [float(0.5 * fmax[a]) for a in range(nu)])
    # backlash: actuators with a joint transmission on a hinge/slide joint and a fixed gain
    bl_ok = []
    bl_dof = []
    for a in range(nu):
        j = actuator_joint(m, a)
        ok = j is not None and fixed[a]
        d = -1
        if ok:
            ok = int(m.jnt_type[j]) in (_HINGE, _SLIDE)
            d = int(m.jnt_dofadr[j])
        bl_ok.append(ok)
        bl_dof.append(d)
    gap_hi = [0.2 if (bl_ok[a] and int(m.jnt_type[m.dof_jntid[bl_dof[a]]]) == _HINGE) else 0.02 for a in range(nu)]
    add("backlash", [f"{n}.gap" for n in act_names] + [f"{n}.rotor_inertia" for n in act_names],
        ["rad|m"] * nu + ["kg·m²|kg"] * nu, [0.0] * (2 * nu),
        [0.0] * nu + [float(1e-3 * Md[bl_dof[a]]) if bl_ok[a] else 1e-9 for a in range(nu)],
        gap_hi + [float(0.2 * Md[bl_dof[a]]) if bl_ok[a] else 1e-6 for a in range(nu)])
    # neutral rotor inertia is irrelevant (gap 0 ⇒ nominal path); keep it inside the box
    s = slices["backlash"]
    for a in range(nu):
        neu[s.start + nu + a] = 0.02 * Md[bl_dof[a]] if bl_ok[a] else 1e-7
    index.update({"actuator_gain": act_names, "actuator_delay": ["all actuators"], "actuator_saturation": act_names,
                  "actuator_bias": act_names, "backlash": act_names})
    applicable["actuator_gain"] = (any(live), "" if any(live) else "no actuator that produces force")
    applicable["actuator_delay"] = (nu > 0, "" if nu else "no actuators")
    applicable["actuator_saturation"] = (any(live), "" if any(live) else "no actuator that produces force")
    applicable["actuator_bias"] = (any(fixed), "" if any(fixed) else "no fixed-gain actuator")
    applicable["backlash"] = (any(bl_ok), "" if any(bl_ok) else "no fixed-gain actuator on a hinge/slide joint")

    # body-level
    add("body_mass", body_names, ["kg"] * len(bodies), [0.0] * len(bodies),
        [float(-0.5 * m.body_mass[b]) for b in bodies], [float(2.0 * m.body_mass[b] + 0.05 * mtot) for b in bodies])
    rb = []
    for b in bodies:
        gs = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b]
        r = max([float(m.geom_rbound[g]) for g in gs] + [float(np.linalg.norm(m.body_ipos[b])), 0.05])
        rb.append(r)
    add("com_offset", [f"{n}.{ax}" for n in body_names for ax in "xyz"], ["m"] * (3 * len(bodies)),
        [0.0] * (3 * len(bodies)), [-r for r in rb for _ in range(3)], [r for r in rb for _ in range(3)])
    index.update({"body_mass": body_names, "com_offset": body_names})
    applicable["body_mass"] = (bool(bodies), "" if bodies else "no movable body with mass")
    applicable["com_offset"] = (bool(bodies), "" if bodies else "no movable body with mass")

    # sensor bias on measured hinge/slide joints
    jn_all = [_name(m, mujoco.mjtObj.mjOBJ_JOINT, j, "joint") for j in range(m.njnt)]
    sb_j = [j for j in range(m.njnt) if jn_all[j] in measured_joints and int(m.jnt_type[j]) in (_HINGE, _SLIDE)]
    add("sensor_bias", [jn_all[j] for j in sb_j], ["m" if int(m.jnt_type[j]) == _SLIDE else "rad" for j in sb_j],
        [0.0] * len(sb_j), [-0.05 if int(m.jnt_type[j]) == _SLIDE else -0.2 for j in sb_j],
        [0.05 if int(m.jnt_type[j]) == _SLIDE else 0.2 for j in sb_j])
    index["sensor_bias"] = [jn_all[j] for j in sb_j]
    applicable["sensor_bias"] = (bool(sb_j), "" if sb_j else "no measured hinge/slide joint")

    # external disturbance: K_EVENTS pulses × (amplitude per dof, centre, width). The amplitude box
    # is ±20 x the larger of the dof's force scale and its inertial scale Mdiag·vel / 0.1 s (the
    # force that changes its velocity by its RMS in 0.1 s): a floating base's horizontal dofs carry
    # no actuator and almost no gravity, so the force scale alone boxed a car's 10 N pushes to ±0.12 N
    ev = list(scales.get("events", []))
    tau_push = np.maximum(tau, Md * vel / 0.1)
    pn, pu, p0, pl, ph = [], [], [], [], []
    dn_all = [_name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.dof_jntid[d]), "dof") + (
        f":{d - int(m.jnt_dofadr[m.dof_jntid[d]])}" if int(m.jnt_type[m.dof_jntid[d]]) not in (_HINGE, _SLIDE) else "")
        for d in range(nv)]
    for k in range(K_EVENTS):
        if k < len(ev):
            t0, t1 = ev[k]
        else:
            t0, t1 = -1e3, -1e3 + 1.0  # unused slot: far in the past, amplitude 0
        for d in range(nv):
            pn.append(f"pulse{k}.{dn_all[d]}")
            pu.append("N·m|N")
            p0.append(0.0)
            pl.append(float(-20 * tau_push[d]))
            ph.append(float(20 * tau_push[d]))
        pn += [f"pulse{k}.t_center", f"pulse{k}.width"]
        pu += ["s", "s"]
        c = 0.5 * (t0 + t1)
        p0 += [c, max(0.25 * (t1 - t0), dt)]
        pl += [t0 - 0.1, 0.5 * dt]
        ph += [t1 + 0.1, max(1.0, t1 - t0)]
    s0 = len(names)
    names.extend(f"external_disturbance[{p}]" for p in pn)
    eff.extend(["external_disturbance"] * len(pn))
    unit.extend(pu)
    neu.extend(p0)
    lo.extend(pl)
    hi.extend(ph)
    slices["external_disturbance"] = slice(s0, len(names))
    index["external_disturbance"] = [f"event{k}" for k in range(len(ev))]
    applicable["external_disturbance"] = (bool(ev), "" if ev else "no time-localized event in the residual")

    sizes = {"nv": nv, "nu": nu, "dof_sel": dof_sel, "bodies": bodies, "sb_joints": sb_j,
             "bl_ok": bl_ok, "bl_dof": bl_dof, "act_live": live, "act_fixed": fixed,
             "n_events": min(len(ev), K_EVENTS)}
    neutral = np.asarray(neu, float)
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    # boxes must be non-degenerate and contain the neutral value where it is finite and meaningful
    hi_a = np.maximum(hi_a, lo_a + 1e-12)
    return Layout(names=names, effect=eff, unit=unit, neutral=neutral, lo=lo_a, hi=hi_a, slices=slices,
                  applicable=applicable, index=index, sizes=sizes, scales={k: (np.asarray(v).tolist() if
                  isinstance(v, np.ndarray) else v) for k, v in scales.items()})
