r"""The augmented simulator: the nominal MJX model plus every library effect, driven by θ [P].

A *window* starts at a logged state :math:`(q_k, \dot q_k)` at log step ``k`` and replays the logged
ctrl for ``W`` log steps; each log step is ``n_substeps`` MJX physics steps of
``h = dt_log / n_substeps``. Its prediction :math:`\hat y_{k+1..k+W}` (measured ``qpos`` + sensor
bias, then measured ``qvel``) is compared with the log. Windows are ``vmap``-ed and processed in
fixed-size chunks, so two compiled functions serve the whole diagnosis:

* :meth:`Plant.predict` — ``θ, windows → ŷ [N, W, ny]`` (+ full states, contacts, actuator force);
  with ``one_step=True`` the same compiled program runs only the first log step of each window
  (teacher-forced one-step, at every log step): the number of steps is an argument of its loop,
  so no second simulator program is compiled (that compile was about 8 % of a short diagnosis on
  a 2-core CPU),
* :meth:`Plant.residual_jac` — normalized residuals ``r [N, W, ny]`` and their Jacobian
  ``∂r/∂s [N, W, ny, k]`` for ``θ = a + C s`` (forward mode, ``jax.jacfwd``; it also runs through
  the solver's ``while_loop`` in MJX's accurate mode). A candidate effect only changes the arrays
  ``a [P]`` and ``C [P, k]``: no recompilation per effect.

Structural tweaks of the compiled model (MJX fixes constraint structure at ``put_model``), all
recorded in :attr:`Plant.notes`:

* every hinge/slide dof gets ``frictionloss = max(nominal, 1e-8)`` so its dry-friction row exists
  (a dry-friction force of at most 1e-8 N·m against forces of order 0.1–10 N·m; MJX then matches MuJoCo C with the same tweak to ~1e-14, and ``tests/gap/test_effects.py`` checks the neutral
  prediction against MuJoCo C on the unmodified model);
* every actuator is force-limited, with its nominal range or ±1e10 (a clip that never binds);
* ctrl clamping to ``ctrlrange`` is done here, before bias/backlash terms, and MJX's own clamp is
  switched off (so a force offset is not clipped away with the command);
* if ``dt_log / timestep`` is not an integer (within 1e-6), ``opt.timestep = dt_log / n`` with
  ``n = max(1, round(dt_log / timestep))``.

Input-side effects (see ``ddc.gap.effects``): the applied ctrl over the physics step
:math:`[a, a+h)` is the average of the delayed zero-order-held command,
:math:`\bar u = (C(a+h-\tau) - C(a-\tau))/h` with :math:`C` the running integral of the logged
ctrl (piecewise linear, hence continuous and a.e. differentiable in τ; a delay of ``k·dt_log``
shifts the ctrl by exactly ``k`` log steps). The log's ctrl before its first sample is taken as
constant (the first sample).
"""
from __future__ import annotations

import copy
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax import lax

from ddc._mjx import mjx
from ddc.gap.effects import BIG_FORCE, K_EVENTS, TINY_FRICTION, Layout

__all__ = ["Windows", "Plant", "substeps_for", "make_windows", "discretization_offsets", "discretization_error",
           "discretization_sums"]


class Windows(NamedTuple):
    """A batch of simulation windows (host or device arrays).

    qpos0 ``[N, nq]``, qvel0 ``[N, nv]``: initial state (logged; unmeasured coordinates estimated).
    uhist ``[N, Ph + W, nu]``: logged ctrl from ``Ph`` steps before the window start.
    t0 ``[N]``: global time of the window start [s].
    y ``[N, W, ny]``: logged outputs at steps 1..W; mask ``[N, W, ny]``: 1 where valid.
    weight ``[N]``: 1 for real windows, 0 for padding.
    qhist ``[N, Hb, nq]``, vhist ``[N, Hb, nv]``, chist ``[N, Hb, nu]``: logged states and ctrl at the
    ``Hb`` steps before the start (the first sample repeated before the log begins); they only replay
    the gear play up to the start (:attr:`Plant.Hb`, 0 for a model without backlash candidates).
    """

    qpos0: np.ndarray
    qvel0: np.ndarray
    uhist: np.ndarray
    t0: np.ndarray
    y: np.ndarray
    mask: np.ndarray
    weight: np.ndarray
    qhist: np.ndarray
    vhist: np.ndarray
    chist: np.ndarray

    @property
    def n(self) -> int:
        return int(self.qpos0.shape[0])

    def take(self, idx) -> "Windows":
        return Windows(*(np.asarray(a)[idx] for a in self))

    @staticmethod
    def concat(ws) -> "Windows":
        return Windows(*(np.concatenate([np.asarray(getattr(w, f)) for w in ws], 0) for f in Windows._fields))


def substeps_for(dt_log: float, timestep: float) -> tuple[int, float, str]:
    """``(n, h, note)``: physics steps per log step and the (possibly adjusted) timestep."""
    n = max(1, int(round(dt_log / timestep)))
    h = dt_log / n
    note = ""
    if abs(h - timestep) > 1e-6 * timestep:
        note = (f"model timestep {timestep:.6g} s does not divide the log period {dt_log:.6g} s: "
                f"opt.timestep set to {h:.6g} s ({n} physics steps per log sample)")
    return n, h, note


def make_windows(qpos, qvel, ctrl, tglob, y, mask, starts, W: int, Ph: int, Hb: int = 0) -> Windows:
    """Windows starting at log indices ``starts`` of one log (host arrays, see :class:`Windows`).

    ``qpos [T, nq]``, ``qvel [T, nv]`` are full model states (measured or estimated), ``ctrl
    [T, nu]``, ``tglob [T]`` global times, ``y [T, ny]``/``mask [T, ny]`` logged outputs.
    """
    starts = np.asarray(starts, int)
    T = qpos.shape[0]
    if np.any(starts + W > T - 1) or np.any(starts < 0):
        raise ValueError(f"window starts must satisfy 0 <= k and k + W <= T - 1 (W={W}, T={T})")
    hist_idx = starts[:, None] + np.arange(-Ph, W)[None, :]
    uh = ctrl[np.clip(hist_idx, 0, T - 1)]
    pre = np.clip(starts[:, None] + np.arange(-Hb, 0)[None, :], 0, T - 1)
    yi = starts[:, None] + np.arange(1, W + 1)[None, :]
    return Windows(qpos0=qpos[starts], qvel0=qvel[starts], uhist=uh, t0=tglob[starts], y=y[yi], mask=mask[yi],
                   weight=np.ones(len(starts)), qhist=qpos[pre], vhist=qvel[pre], chist=ctrl[pre])


def _pad(w: Windows, n: int) -> Windows:
    k = w.n
    if k == n:
        return w
    idx = np.concatenate([np.arange(k), np.zeros(n - k, int)])
    p = w.take(idx)
    wt = np.asarray(p.weight).copy()
    wt[k:] = 0.0
    return p._replace(weight=wt)


class Plant:
    """The augmented simulator of one nominal model for logs sampled every ``dt_log`` seconds.

    Args:
      model: nominal ``MjModel`` (not modified).
      layout: θ layout (``ddc.gap.effects.build_layout``).
      dt_log: log period [s].
      W: window length in log steps.
      out_qpos: model qpos addresses of the measured position columns ``[nyq]``.
      out_qvel: model dof addresses of the velocity columns ``[nyv]``.
      chunk: windows per compiled call (open loop, one-step pass and Jacobian alike).
      backlash_history_s: logged history [s] replayed before each window to set its gear-play state
        (``Hb = ceil(backlash_history_s / dt_log)`` steps; pass ``Hb`` to ``make_windows``).
    """

    def __init__(self, model: mujoco.MjModel, layout: Layout, dt_log: float, W: int, out_qpos, out_qvel,
                 *, chunk: int = 32, jac_cols: int = 2, jac_mode: str = "accurate",
                 backlash_history_s: float = 1.0):
        self.layout = layout
        self.notes: list[str] = []
        m = copy.deepcopy(model)
        self.n_substeps, self.h, note = substeps_for(dt_log, float(m.opt.timestep))
        if note:
            self.notes.append(note)
        m.opt.timestep = self.h
        self.dt = float(dt_log)
        sz = layout.sizes
        self.dof_sel = np.asarray(sz["dof_sel"], int)
        raised = [int(d) for d in self.dof_sel if m.dof_frictionloss[d] < TINY_FRICTION]
        for d in raised:
            m.dof_frictionloss[d] = TINY_FRICTION
        if raised:
            self.notes.append(f"frictionloss {TINY_FRICTION:g} added to {len(raised)} dof(s) so the dry-friction "
                              f"constraint rows exist in MJX (a negligible change of the nominal model)")
        lim = m.actuator_forcelimited.astype(bool)
        fr = np.where(lim[:, None], m.actuator_forcerange, np.array([-BIG_FORCE, BIG_FORCE]))
        self.fr_nom = np.clip(fr, -BIG_FORCE, BIG_FORCE)
        m.actuator_forcelimited[:] = 1
        m.actuator_forcerange[:] = self.fr_nom
        cl = m.actuator_ctrllimited.astype(bool)
        self.cr_lo = np.where(cl, m.actuator_ctrlrange[:, 0], -np.inf)
        self.cr_hi = np.where(cl, m.actuator_ctrlrange[:, 1], np.inf)
        m.actuator_ctrllimited[:] = 0
        self.mj = m
        self.mx = mjx.put_model(m)
        self.jac_mode = jac_mode
        if jac_mode == "differentiable":
            mj2 = copy.deepcopy(m)
            mj2.opt.iterations, mj2.opt.ls_iterations = 1, 4
            self.mx_jac = mjx.put_model(mj2)
        else:
            self.mx_jac = self.mx
        self.nq, self.nv, self.nu = m.nq, m.nv, m.nu
        self.W = int(W)
        self.out_qpos = np.asarray(out_qpos, int)
        self.out_qvel = np.asarray(out_qvel, int)
        self.ny = len(self.out_qpos) + len(self.out_qvel)
        tau_max = float(layout.hi[layout.slices["actuator_delay"]][0]) if self.nu else 0.0
        self.Ph = int(math.ceil(tau_max / self.dt)) + 2
        # logged history that replays the gear play before each window (see _sim), 1 s
        self.Hb = int(math.ceil(backlash_history_s / self.dt)) if any(layout.sizes["bl_ok"]) else 0
        self.chunk, self.k = int(chunk), int(jac_cols)
        # static effect data
        self.gain0 = np.asarray(m.actuator_gainprm[:, 0], float)
        self.fixed_gain = np.asarray(sz["act_fixed"], bool)  # where a force offset maps to a ctrl offset
        self.affine_bias = np.array([int(m.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_AFFINE)
                                     for a in range(self.nu)], bool)
        self.bl_act = np.array([a for a in range(self.nu) if sz["bl_ok"][a]], int)
        self.bl_dof = np.array([sz["bl_dof"][a] for a in self.bl_act], int)
        self.bl_gear = np.array([float(m.actuator_gear[a, 0]) for a in self.bl_act], float)
        # the nominal armature of a dof with play is reflected rotor inertia: it moves onto the rotor
        self.bl_arm0 = np.array([float(m.dof_armature[d]) for d in self.bl_dof], float)
        self.bodies = np.asarray(sz["bodies"], int)
        self.sb_qpos = np.array([int(m.jnt_qposadr[j]) for j in sz["sb_joints"]], int)
        self._jit()

    # ------------------------------------------------------------------ model from θ
    def model_fields(self, theta, mx=None) -> dict:
        """The ``mjx.Model`` field overrides implied by θ (model-side effects)."""
        L, mx = self.layout.slices, (self.mx if mx is None else mx)
        th = lambda e: theta[L[e]]
        f = {}
        ds = self.dof_sel
        if len(ds):
            f["dof_frictionloss"] = jnp.asarray(mx.dof_frictionloss).at[ds].add(th("joint_coulomb_friction"))
            f["dof_damping"] = jnp.asarray(mx.dof_damping).at[ds].add(th("joint_viscous_damping"))
            f["dof_armature"] = jnp.asarray(mx.dof_armature).at[ds].add(th("armature"))
        if mx.ngeom:
            f["geom_friction"] = jnp.asarray(mx.geom_friction).at[:, 0].multiply(th("ground_friction")[0])
        if self.nu:
            k = th("actuator_gain")
            f["actuator_gainprm"] = jnp.asarray(mx.actuator_gainprm).at[:, :3].multiply(k[:, None])
            f["actuator_biasprm"] = jnp.asarray(mx.actuator_biasprm).at[:, :3].multiply(k[:, None])
            F = th("actuator_saturation")
            lo = jnp.maximum(jnp.asarray(self.fr_nom[:, 0]), -F)
            hi = jnp.minimum(jnp.asarray(self.fr_nom[:, 1]), F)
            f["actuator_forcerange"] = jnp.stack([lo, hi], 1)
        if len(self.bodies):
            f["body_mass"] = jnp.asarray(mx.body_mass).at[self.bodies].add(th("body_mass"))
            f["body_ipos"] = jnp.asarray(mx.body_ipos).at[self.bodies].add(th("com_offset").reshape(-1, 3))
        return f

    # ------------------------------------------------------------------ one window
    def _sim(self, theta, qpos0, qvel0, uhist, t0, qhist, vhist, chist, W: int, mx=None, nsteps=None):
        """One window: ``W`` log steps from its logged start; with ``nsteps`` (a traced scalar) only
        the first ``nsteps`` are simulated, and the output rows after them are zero (callers slice
        them off)."""
        L = self.layout.slices
        th = lambda e: theta[L[e]]
        mx = self.mx if mx is None else mx
        model = mx.replace(**self.model_fields(theta, mx))
        nq, nv, nu, n, h, dt, Ph = self.nq, self.nv, self.nu, self.n_substeps, self.h, self.dt, self.Ph
        sb = jnp.zeros(nq).at[self.sb_qpos].set(th("sensor_bias")) if len(self.sb_qpos) else jnp.zeros(nq)
        d = mjx.make_data(model)
        d = d.replace(qpos=qpos0 - sb, qvel=qvel0)
        # ---- input side
        if nu:
            tau = th("actuator_delay")[0]
            k = th("actuator_gain")
            g_eff = jnp.asarray(self.gain0) * k
            safe_g = jnp.where(jnp.abs(g_eff) > 0, g_eff, 1.0)
            ub = jnp.where(jnp.asarray(self.fixed_gain), th("actuator_bias") / safe_g, 0.0)
            Cint = jnp.concatenate([jnp.zeros((1, nu)), jnp.cumsum(uhist * dt, axis=0)], 0)  # [Ph+W+1, nu]
            nk = Cint.shape[0]
            cr_lo, cr_hi = jnp.asarray(self.cr_lo), jnp.asarray(self.cr_hi)
            gap = th("backlash")[:nu][self.bl_act] if len(self.bl_act) else None
            # rotor inertia (> 0 inside the prior; floored so a hand-set 0 cannot divide by zero)
            Jr = (jnp.maximum(th("backlash")[nu:][self.bl_act] + jnp.asarray(self.bl_arm0), 1e-12)
                  if len(self.bl_act) else None)

            def cint(x):
                xi = x / dt + Ph
                i = jnp.clip(jnp.floor(xi), 0, nk - 2)
                fr = xi - i
                i = i.astype(jnp.int32)
                return Cint[i] * (1.0 - fr) + Cint[i + 1] * fr

            def u_applied(a):
                return (cint(a + h - tau) - cint(a - tau)) / h
        nbl = len(self.bl_act)
        if nbl:
            ia, idf, gear = self.bl_act, self.bl_dof, jnp.asarray(self.bl_gear)
            gp, bp = model.actuator_gainprm[ia], model.actuator_biasprm[ia]
            safe_gp = jnp.where(jnp.abs(gp[:, 0]) > 0, gp[:, 0], 1.0)
            aff = jnp.asarray(self.affine_bias[ia])
            bias_at = lambda l, ld: jnp.where(aff, bp[:, 0] + bp[:, 1] * l + bp[:, 2] * ld, 0.0)
            qadr = jnp.asarray(self.mj.jnt_qposadr[self.mj.dof_jntid[idf]])

            def rotor_torque(d, u, p, wm):
                """Load position/velocity and the motor torque on the rotor (servo terms at the rotor)."""
                qd, vd = d.qpos[qadr], d.qvel[idf]
                f_r = gp[:, 0] * u[ia] + bias_at(gear * (qd + p), gear * wm)
                f_r = jnp.clip(f_r, model.actuator_forcerange[ia, 0], model.actuator_forcerange[ia, 1])
                return qd, vd, gear * f_r

            # the play's contact rule, shared by the physics substeps and the pre-window replay:
            # free play predicted over ``tau`` with the load's last acceleration; coupled if it
            # reaches an end; then the rotor either rides with the load (new velocity v1) or flies
            def play_predict(p, wm, vl, tq, acc, tau):
                p_pred = p + tau * (wm - vl) + tau * tau * (tq / Jr - acc)
                return p_pred, jnp.abs(p_pred) >= gap

            def play_settle(p, wm, p_pred, coupled, v1, tq, tau):
                wm1 = jnp.where(coupled, v1, wm + tau * tq / Jr)
                p1 = jnp.where(coupled, jnp.sign(p_pred) * gap, jnp.clip(p + tau * (wm1 - v1), -gap, gap))
                return p1, wm1
        amp = th("external_disturbance").reshape(K_EVENTS, nv + 2)
        A, tc, wd = amp[:, :nv], amp[:, nv], jnp.maximum(amp[:, nv + 1], 1e-6)

        def substep(carry, a):
            d, p, wm, acc = carry
            qfrc = jnp.zeros(nv)
            t = t0 + a
            z = (t - tc) / wd
            qfrc = qfrc + jnp.sum(A * jnp.exp(-0.5 * z * z)[:, None], axis=0)
            if nu:
                u = jnp.clip(u_applied(a), cr_lo, cr_hi) + ub
                if len(self.bl_act):
                    qd, vd, tq = rotor_torque(d, u, p, wm)
                    # play at the end of this substep if the rotor ran free, with the load's last
                    # acceleration as its prediction (a lagged estimate only decides the contact state)
                    p_pred, reach = play_predict(p, wm, vd, tq, acc, h)
                    active = gap > 0
                    coupled = active & reach
                    # coupled: the rotor rides with the load (its inertia becomes armature on the dof,
                    # solved implicitly by MJX) and its momentum excess is delivered as a plastic
                    # impact, J (wm − q̇) / h over one substep (zero once already engaged)
                    qfrc = qfrc.at[idf].add(jnp.where(coupled, tq + Jr * (wm - vd) / h, 0.0))
                    arm_add = jnp.where(active, jnp.where(coupled, Jr, 0.0) - jnp.asarray(self.bl_arm0), 0.0)
                    # cancel the actuator's own force on the joint (MJX force := 0) where play is active
                    u_cancel = -bias_at(gear * qd, gear * vd) / safe_gp
                    u = u.at[ia].set(jnp.where(active, u_cancel, u[ia]))
                d = d.replace(ctrl=u)
            d = d.replace(qfrc_applied=qfrc)
            if nu and len(self.bl_act):
                mstep = model.replace(dof_armature=model.dof_armature.at[idf].add(arm_add))
                d = mjx.step(mstep, d)
                v1 = d.qvel[idf]
                p1, wm1 = play_settle(p, wm, p_pred, coupled, v1, tq, h)
                acc1 = (v1 - vd) / h
                return (d, jnp.where(active, p1, 0.0), jnp.where(active, wm1, v1), acc1), None
            d = mjx.step(model, d)
            return (d, p, wm, acc), None

        def outputs(d):
            con = d._impl.contact.dist if hasattr(d, "_impl") else d.contact.dist
            ncon = jnp.sum(con < 1e-4) if con.shape[0] else jnp.zeros((), jnp.int32)
            return d.qpos, d.qvel, ncon, d.actuator_force if nu else jnp.zeros(0)

        def logstep(carry, kk):
            a = (kk * n + jnp.arange(n)) * h
            carry, _ = lax.scan(substep, carry, a)
            return carry, outputs(carry[0])

        if nbl:
            # The play at the window start is not logged: replay it over the Hb logged steps before
            # the start (same contact rule at the log rate, the load moving as logged, the command
            # delay ignored), starting engaged on the side the motor pushes then, the rotor moving
            # with the load. A crossing under a small torque can take longer than any delay window.
            qh = jnp.concatenate([qhist - sb[None, :], (qpos0 - sb)[None, :]], 0)  # [Hb + 1, nq]
            vh = jnp.concatenate([vhist, qvel0[None, :]], 0)
            ch = jnp.concatenate([chist, uhist[Ph:Ph + 1]], 0)

            def pre(c, j):
                p, wm, _ = c
                dj = d.replace(qpos=qh[j], qvel=vh[j])
                uj = jnp.clip(ch[j], cr_lo, cr_hi) + ub
                _, vl, tq = rotor_torque(dj, uj, p, wm)
                vl1 = vh[j + 1][idf]
                al = (vl1 - vl) / dt
                p_pred, cpl = play_predict(p, wm, vl, tq, al, dt)
                p1, wm1 = play_settle(p, wm, p_pred, cpl, vl1, tq, dt)
                return (p1, wm1, al), None

            d_first = d.replace(qpos=qh[0], qvel=vh[0])
            _, _, tq_first = rotor_torque(d_first, jnp.clip(ch[0], cr_lo, cr_hi) + ub, jnp.zeros(nbl), vh[0][idf])
            (p0, wm0, acc0), _ = lax.scan(pre, (jnp.sign(tq_first) * gap, vh[0][idf], jnp.zeros(nbl)),
                                          jnp.arange(qhist.shape[0]))
            active = gap > 0
            carry0 = (d, jnp.where(active, p0, 0.0), jnp.where(active, wm0, qvel0[idf]), acc0)
        else:
            carry0 = (d, jnp.zeros(0), jnp.zeros(0), jnp.zeros(0))
        if nsteps is None:
            _, (qs, vs, ncon, af) = lax.scan(logstep, carry0, jnp.arange(W))
        else:
            # a loop of nsteps (not batched over windows, so under vmap it stays a loop of that
            # length) into [W, ...] buffers
            proto = jax.eval_shape(lambda c: outputs(c[0]), carry0)
            bufs0 = tuple(jnp.zeros((W,) + o.shape, o.dtype) for o in proto)

            def body(c):
                k, carry, bufs = c
                carry, out = logstep(carry, k)
                return k + 1, carry, tuple(lax.dynamic_update_index_in_dim(b, o, k, 0) for b, o in zip(bufs, out))

            _, _, (qs, vs, ncon, af) = lax.while_loop(lambda c: c[0] < nsteps, body,
                                                      (jnp.zeros((), jnp.int32), carry0, bufs0))
        yq = qs[:, self.out_qpos] + sb[self.out_qpos][None, :]
        yv = vs[:, self.out_qvel]
        return jnp.concatenate([yq, yv], 1), {"qpos": qs, "qvel": vs, "ncon": ncon, "afrc": af}

    # ------------------------------------------------------------------ compiled entry points
    def _jit(self):
        W = self.W

        def batch(theta, qpos0, qvel0, uhist, t0, qh, vh, ch, Wn, mx=None, nsteps=None):
            return jax.vmap(lambda q, v, u, t, a, b, c: self._sim(theta, q, v, u, t, a, b, c, Wn, mx, nsteps))(
                qpos0, qvel0, uhist, t0, qh, vh, ch)

        def fwd(theta, qpos0, qvel0, uhist, t0, qh, vh, ch, nsteps):
            return batch(theta, qpos0, qvel0, uhist, t0, qh, vh, ch, W, nsteps=nsteps)

        def rj(a, C, s, qpos0, qvel0, uhist, t0, qh, vh, ch, y, mask, wsq, sig):
            def r(s):
                ys, _ = batch(a + C @ s, qpos0, qvel0, uhist, t0, qh, vh, ch, W, self.mx_jac)
                out = (ys - y) / sig * mask * wsq[:, None, None]
                return out, out
            return jax.jacfwd(r, has_aux=True)(s)

        self._fwd = jax.jit(fwd)
        self._rj = jax.jit(rj)

    def _chunks(self, w: Windows, size: int):
        for s in range(0, w.n, size):
            c = w.take(np.arange(s, min(s + size, w.n)))
            yield s, c.n, _pad(c, size)

    def predict(self, theta, w: Windows, *, one_step: bool = False):
        """``(ŷ [N, W, ny], aux)`` for windows ``w`` at parameters ``theta`` (numpy, chunked).

        ``one_step=True``: ``ŷ [N, 1, ny]``, the first log step of each window only (``w`` may hold
        windows of any length ``≥ 1``; controls past the first step are not used)."""
        theta = jnp.asarray(theta, float)
        Wn = 1 if one_step else self.W
        nsteps = jnp.asarray(Wn, jnp.int32)
        ys, aux = [], {"qpos": [], "qvel": [], "ncon": [], "afrc": []}
        for _, k, c in self._chunks(w, self.chunk):
            uh = c.uhist
            if one_step:  # the one program takes W steps of controls; the steps past the first are skipped
                uh = uh[:, : self.Ph + 1]
                uh = np.concatenate([uh, np.repeat(uh[:, -1:], self.W - 1, axis=1)], axis=1)  # [n, Ph + W, nu]
            y, a = self._fwd(theta, jnp.asarray(c.qpos0), jnp.asarray(c.qvel0), jnp.asarray(uh), jnp.asarray(c.t0),
                             jnp.asarray(c.qhist), jnp.asarray(c.vhist), jnp.asarray(c.chist), nsteps)
            ys.append(np.asarray(y)[:k, :Wn])
            for key in aux:
                aux[key].append(np.asarray(a[key])[:k, :Wn])
        if not ys:
            return np.zeros((0, Wn, self.ny)), {k: np.zeros((0,)) for k in aux}
        return np.concatenate(ys, 0), {k: np.concatenate(v, 0) for k, v in aux.items()}

    def residual_jac(self, a, C, s, w: Windows, sig):
        """Normalized residuals ``r [N, W, ny]`` and ``J = ∂r/∂s [N, W, ny, p]`` at ``θ = a + C s``.

        ``C [P, p]`` is split into column blocks of ``jac_cols`` (padded with zeros) so one compile
        serves every candidate; rows of padding windows are zero.
        """
        p = C.shape[1]
        k = self.k
        ncol = int(math.ceil(p / k)) if p else 0
        Cp = np.zeros((C.shape[0], ncol * k))
        Cp[:, :p] = C
        sp = np.zeros(ncol * k)
        sp[:p] = s
        base = jnp.asarray(a + C @ s - Cp @ sp, float)  # = a (kept explicit for clarity)
        rs, Js = [], []
        for _, n, c in self._chunks(w, self.chunk):
            cols, r_c = [], None
            for j in range(ncol):
                Cj = np.zeros_like(Cp)
                Cj[:, j * k:(j + 1) * k] = Cp[:, j * k:(j + 1) * k]
                other = Cp @ sp - Cj @ sp
                Jc, r_c = self._rj(base + jnp.asarray(other), jnp.asarray(Cp[:, j * k:(j + 1) * k]),
                                   jnp.asarray(sp[j * k:(j + 1) * k]), jnp.asarray(c.qpos0), jnp.asarray(c.qvel0),
                                   jnp.asarray(c.uhist), jnp.asarray(c.t0), jnp.asarray(c.qhist),
                                   jnp.asarray(c.vhist), jnp.asarray(c.chist), jnp.asarray(c.y), jnp.asarray(c.mask),
                                   jnp.sqrt(jnp.asarray(c.weight)), jnp.asarray(sig))
                cols.append(np.asarray(Jc)[:n])
            if r_c is None:
                ys, _ = self.predict(a + C @ s, c.take(np.arange(n)))
                r_c = (ys - c.y[:n]) / sig * c.mask[:n]
            rs.append(np.asarray(r_c)[:n])
            Js.append(np.concatenate(cols, -1)[..., :p] if cols else np.zeros(np.asarray(r_c)[:n].shape + (0,)))
        return np.concatenate(rs, 0), np.concatenate(Js, 0)


def discretization_offsets(plant: Plant, w: Windows, refine: int = 4, iterations: int = 100,
                           tolerance: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    r"""The nominal model's own numerical error on every window of ``w``: ``(D [n, W, ny], ok [n])``.

    :math:`D = \hat y_h - \hat y_{h/r}`, the open-loop predictions (MuJoCo C, the nominal model at
    neutral parameters, the window's logged initial state and controls) at the plant's timestep
    ``h`` and at ``h / refine`` with a converged solver (``iterations``, ``tolerance``), in the
    units of the outputs. It never reads the logged outputs, so it is the part of any gap that
    comes from the timestep and solver settings, not from missing physics: a stiff position servo
    at a coarse step is damped numerically, and an effect fitted on it would only stand in for the
    step (rc_car steering, ``docs/gap.md``). ``ok[i]`` is False (and ``D[i]`` zero) where either
    simulation diverges: such a window says nothing about the step size.
    """
    refine = int(refine)
    if refine < 2:
        raise ValueError(f"refine must be >= 2, got {refine}")
    m0 = plant.mj
    m1 = copy.deepcopy(m0)
    m1.opt.timestep = m0.opt.timestep / refine
    m1.opt.iterations = max(int(m0.opt.iterations), int(iterations))
    m1.opt.ls_iterations = max(int(m0.opt.ls_iterations), 50)
    m1.opt.tolerance = min(float(m0.opt.tolerance), float(tolerance))
    d0, d1 = mujoco.MjData(m0), mujoco.MjData(m1)
    n, W, Ph = plant.n_substeps, w.y.shape[1], plant.Ph
    oq, ov = plant.out_qpos, plant.out_qvel
    D = np.zeros((w.n, W, plant.ny))
    ok = np.zeros(w.n, bool)
    for i in range(w.n):
        Y = []
        for m, d, k_sub in ((m0, d0, n), (m1, d1, n * refine)):
            mujoco.mj_resetData(m, d)
            d.qpos[:] = w.qpos0[i]
            d.qvel[:] = w.qvel0[i]
            ys = np.zeros((W, plant.ny))
            fine = True
            for k in range(W):
                if plant.nu:
                    d.ctrl[:] = np.clip(w.uhist[i, Ph + k], plant.cr_lo, plant.cr_hi)
                for _ in range(k_sub):
                    mujoco.mj_step(m, d)
                ys[k, :len(oq)] = d.qpos[oq]
                ys[k, len(oq):] = d.qvel[ov]
                if not np.all(np.isfinite(ys[k])):
                    fine = False
                    break
            Y.append(ys if fine else None)
        if Y[0] is not None and Y[1] is not None:
            D[i], ok[i] = Y[0] - Y[1], True
    return D, ok


def discretization_error(plant: Plant, w: Windows, refine: int = 4, iterations: int = 100,
                         tolerance: float = 1e-10, max_windows: int = 256) -> tuple[np.ndarray, np.ndarray]:
    r"""Per output coordinate ``(Σ D², Σ mask)`` ``([ny], [ny])`` of the nominal model's own
    numerical error :math:`D` (:func:`discretization_offsets`) on windows ``w``, weighted by the
    windows' masks and weights; diverged windows are left out. Units: those of the outputs, squared.
    At most ``max_windows`` evenly spaced windows are simulated (a mean per coordinate; long logs
    would otherwise cost minutes of Python-driven stepping).
    """
    if w.n > max_windows:
        w = w.take(np.unique(np.linspace(0, w.n - 1, max_windows).round().astype(int)))
    return discretization_sums(*discretization_offsets(plant, w, refine, iterations, tolerance), w)


def discretization_sums(D: np.ndarray, ok: np.ndarray, w: Windows) -> tuple[np.ndarray, np.ndarray]:
    """``(Σ D², Σ mask)`` ``([ny], [ny])`` of :func:`discretization_offsets`' ``(D, ok)`` on the same
    windows ``w``, weighted by their masks and weights; diverged windows (``~ok``) left out."""
    mk = np.asarray(w.mask, float) * np.asarray(w.weight, float)[:, None, None] * np.asarray(ok, float)[:, None, None]
    return np.sum(np.asarray(D) ** 2 * mk, (0, 1)), mk.sum((0, 1))
