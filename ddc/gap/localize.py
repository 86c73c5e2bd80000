r"""Where is the gap: per dimension and horizon, in time, in regime, and in the model.

Quantities (all from the nominal model, before any fit)
-------------------------------------------------------
* teacher-forced one-step residual at every log step ``t``:
  :math:`r_t = y_{t+1} - \hat y_{t+1}(x_t, u_t)` (log minus simulation from the logged state);
* implied missing generalized force
  :math:`\tau_t = M(q_t)\,(\dot q^{log}_{t+1} - \dot q^{sim}_{t+1}) / \Delta t` ``[nv]`` (N·m or N)
  — :math:`M` from MuJoCo C at the logged configuration; dofs without logged velocity get 0;
* open-loop error vs horizon ``h = 1..W``: normalized RMS :math:`\sqrt{\mathrm{mean}_w ((\hat y -
  y)/\sigma_d)^2}` per dimension (the error-accumulation curve).

Time localization
-----------------
Per window: the share of the total residual energy :math:`E_t = \sum_j (\tau_{t,j}/s_j)^2` it carries
(:math:`s_j` = the dof's force scale) and its ratio to the median window. A window is *flagged* when
its energy exceeds ``median + 10·1.4826·MAD`` of the window energies. *Events* (candidate brief
pushes) come from the implied force averaged over ``≈ 0.1 s`` (signed, per dof): a push is
coherent over its width while the implied-force noise of differentiated velocities is not (it
telescopes, so the average shrinks it by the window length). Each dof's average is standardized
by its median and 1.4826·MAD; the energy :math:`E_t = \sum_j z_{t,j}^2` is thresholded at
``median + 25·1.4826·MAD`` of :math:`E`; runs closer than 0.1 s are merged and padded by 0.05 s,
and a run is kept when its peak is at least twice the threshold and its peak force at least 2 %
of the dof's force scale. Events are reported only while they are *rare*: at most ``K_EVENTS``
runs, none longer than 2 s, together at most 10 % of the data; otherwise the residual is
persistent or recurrent (saturation, friction at each reversal, impacts at each footfall) and
none are reported (the diagnosis says so). A 20 ms energy average, used before, missed pushes of
4.6 N·m on a pendulum whose implied-force noise peaks were as large.

The implied force differentiates noisy velocities; on a floating base in contact the wheels or
feet take up most of a push and the noise of all dofs enters the energy, so a push can stay below
the threshold there (rc_car-7-018: two 10 N pushes peaked at 0.39 and 0.93 of the acceptance level).
The nominal *open-loop* window errors (``window_err``, each window simulated from its logged
start) integrate the push instead: its windows stand out as a separate population. A run of
consecutive windows is also an event when each of its windows has at least ``ol_ratio`` (50)
times the median window error and the smallest such window at least ``ol_separation`` (5) times
the largest other window: persistent effects that exceed the ratio in some windows (saturation,
a car's ground friction) give a continuum of window errors, not a gap (benchmark seed 8 and rc_car
seed 7: the four pushes' windows were 12 to 243 times the largest other window; saturation and
ground friction at most 2.5 times; no gap-free case had a window at 50 times its median). Such an
event spans its windows, and the same rarity rules apply to all events together.

Regimes (per measured hinge/slide joint)
----------------------------------------
velocity sign (``|q̇| > v_stick``), sticking (``|q̇| ≤ v_stick = max(0.02·rms(q̇), 3·noise)``) vs
sliding, speed terciles of the moving samples, contact vs no contact (any active contact in the
nominal one-step simulation), and high command (``|ctrl|`` at ≥ 98 % of ``ctrlrange``, or in the
top 5 % of ``|ctrl|`` for unlimited actuators). For each: sample share, mean residual energy and
its ratio to the overall mean, and the mean signed implied force on the joint with its standard
error — e.g. Coulomb friction shows as a force of opposite sign for the two velocity signs.

Model localization
------------------
RMS of :math:`\tau` per joint (units), its share of the normalized energy, aggregated per body (the
joint's child body) and per actuator (the energy of the actuator's joint for joint transmissions).
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from ddc.gap.effects import K_EVENTS, _name, actuator_joint

__all__ = ["one_step", "host_pass", "detect_events", "localize", "horizon_curves"]


def one_step(plant, ds, theta) -> list:
    """Per log: ``{"yhat": [T-1, ny], "qvel": [T-1, nv], "qpos": [T-1, nq], "ncon": [T-1], "afrc": [T-1, nu]}``."""
    out = []
    for li in range(len(ds.logs)):
        w = ds.steps(li, plant.Ph, Hb=plant.Hb)
        ys, aux = plant.predict(theta, w, one_step=True)
        out.append({"yhat": ys[:, 0], "qvel": aux["qvel"][:, 0], "qpos": aux["qpos"][:, 0],
                    "ncon": aux["ncon"][:, 0], "afrc": aux["afrc"][:, 0] if plant.nu else np.zeros((ys.shape[0], 0))})
    return out

def host_pass(m: mujoco.MjModel, ds, onestep=None) -> dict:
    r"""MuJoCo C pass over every logged state: force scales and (with ``onestep``) implied forces.

    Returns ``{"tau_scale" [nv] (RMS of the actuator and bias forces), "tau_peak" [nv] (the force
    that drives each dof, see below), "vel_scale" [nv], "Mdiag" [nv], "fmax" [nu], "frms" [nu],
    "tau": per log [T-1, nv] or None}``.

    ``tau_peak`` is the larger of the 99th percentiles of :math:`|f_j|` and :math:`|D_j|`, with
    :math:`f = \tau_{act} - c(q, \dot q)` (``qfrc_actuator − qfrc_bias``) and
    :math:`D_j = f_j - \sum_{k \ne j} M_{jk}(q)\,\ddot q_k`: what acts on dof ``j`` besides its own
    inertia, the inertial coupling of the other dofs included. A dry friction above it would hold the
    dof still, which makes it the Coulomb prior's upper end. On an unactuated joint carried by a driven
    one (a cart's pole) the coupling is the main term, and :math:`|f_j|` alone (gravity near the
    hanging position) stopped the box below the frictions drawn (cartpole-24-007, 28-014, 30-014: the
    box at 0.030–0.064 N·m, the truth at 0.083–0.093). :math:`\ddot q` [T, nv] is the central
    difference of the logged velocities over ±``k`` samples, ``k·dt ≈ 20 ms``, so that velocity noise
    does not set the peak; a dof with no other dof coupled to it (``M`` diagonal) keeps ``f``'s peak.
    """
    d = mujoco.MjData(m)
    nv, nu = m.nv, m.nu
    s_act = np.zeros(nv)
    s_bias = np.zeros(nv)
    mdiag = np.zeros(nv)
    fmax = np.zeros(nu)
    f2 = np.zeros(nu)
    cnt = 0
    taus = []
    # diagonal of M in MuJoCo's sparse row storage (the last entry of each row); checked once below
    madr = (np.asarray(m.M_rowadr) + np.asarray(m.M_rownnz) - 1) if hasattr(m, "M_rowadr") else None
    res = np.zeros(nv)
    net = []  # |applied − bias| generalized force per sampled state: the peak scale below
    drive = []  # |D|: net minus the other dofs' inertial coupling (from the log's accelerations)
    Ma = np.zeros(nv)
    k = max(1, int(round(0.02 / ds.dt)))
    for li in range(len(ds.logs)):
        Q, V, U = ds.qpos[li], ds.qvel[li], ds.ctrl[li]
        T = Q.shape[0]
        acc = np.full(V.shape, np.nan)
        if T > 2 * k:
            acc[k:T - k] = (V[2 * k:] - V[:T - 2 * k]) / (2 * k * ds.dt)
        tau = np.zeros((T - 1, nv)) if onestep is not None else None
        stride = max(1, (T - 1) // 4000) if onestep is None else 1
        for t in range(0, T - 1, stride):
            d.qpos[:] = Q[t]
            d.qvel[:] = V[t]
            d.ctrl[:] = U[t]
            mujoco.mj_forward(m, d)
            s_act += d.qfrc_actuator ** 2
            s_bias += d.qfrc_bias ** 2
            f = d.qfrc_actuator - d.qfrc_bias
            net.append(np.abs(f))
            if madr is not None:
                Msp = d.M if hasattr(d, "M") else d.qM
                if cnt == 0:
                    full = np.zeros((nv, nv))
                    mujoco.mj_fullM(m, d, full)
                    if not np.allclose(np.diag(full), Msp[madr]):
                        madr = None
                if madr is not None:
                    dM = Msp[madr]
            if madr is None:
                full = np.zeros((nv, nv))
                mujoco.mj_fullM(m, d, full)
                dM = np.diag(full)
            mdiag += dM
            if np.all(np.isfinite(acc[t])):
                mujoco.mj_mulM(m, d, Ma, acc[t])
                drive.append(np.abs(f - (Ma - dM * acc[t])))
            else:  # the first and last k samples: no acceleration, no coupling term (same population)
                drive.append(np.abs(f))
            if nu:
                af = np.abs(d.actuator_force)
                fmax = np.maximum(fmax, af)
                f2 += af ** 2
            cnt += 1
            if onestep is not None:
                dv = (V[t + 1] - onestep[li]["qvel"][t]) * ds.meas_v[li]
                mujoco.mj_mulM(m, d, res, dv)
                tau[t] = res / ds.dt
        taus.append(tau)
    cnt = max(cnt, 1)
    tau_scale = np.sqrt((s_act + s_bias) / cnt)
    vel = np.sqrt(np.mean(np.concatenate([v ** 2 for v in ds.qvel], 0), 0)) if ds.qvel else np.ones(nv)
    # 99th percentile, not the max: one noisy velocity sample (Coriolis terms) must not set it
    tau_peak = np.percentile(np.stack(net), 99.0, axis=0) if net else np.zeros(nv)
    if drive:
        tau_peak = np.maximum(tau_peak, np.percentile(np.stack(drive), 99.0, axis=0))
    return {"tau_scale": np.maximum(tau_scale, 1e-3), "tau_peak": np.maximum(tau_peak, 1e-3),
            "vel_scale": np.maximum(vel, 1e-2),
            "Mdiag": np.maximum(mdiag / cnt, 1e-9), "fmax": fmax, "frms": np.sqrt(f2 / cnt),
            "tau": taus if onestep is not None else None}


def _movavg(x, k):
    if k <= 1:
        return x
    c = np.convolve(x, np.ones(k) / k, mode="same")
    return c


def _movavg_cols(x, k):
    """:func:`_movavg` of every column of ``x`` ``[T, n]``."""
    return np.stack([_movavg(x[:, j], k) for j in range(x.shape[1])], 1) if len(x) else x


def _runs(idx, max_step: int, group=None) -> list:
    """``[[first, last], ...]`` of sorted indices ``idx``: a run goes on while the next index is at
    most ``max_step`` past its last one (and, given ``group``, has the same ``group[i]``)."""
    runs = [[idx[0], idx[0]]]
    for i in idx[1:]:
        if i - runs[-1][1] <= max_step and (group is None or group[i] == group[runs[-1][1]]):
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return runs


def _robust(x):
    med = float(np.median(x))
    mad = float(np.median(np.abs(x - med))) * 1.4826
    return med, mad


def detect_events(ds, taus, tau_scale, *, window_err=None, kappa: float = 25.0, avg_s: float = 0.1,
                  accept: float = 2.0, max_event_s: float = 2.0, max_fraction: float = 0.10,
                  min_peak: float = 0.02, ol_ratio: float = 50.0, ol_separation: float = 5.0) -> tuple[list, str]:
    """Brief pushes: ``(events, note)``; each event ``{log, t_start, t_end, g_start, g_end,
    peak_force_rel, mean_force, source}`` (rules in the module docstring). ``window_err``: the
    nominal open-loop error of every window of ``ds`` ``[n_windows]`` (optional)."""
    dt = ds.dt
    k = max(3, int(round(avg_s / dt)))
    gap = int(round(0.1 / dt))
    pad = int(round(0.05 / dt))
    cands = []
    total_T = 0
    for li, tau in enumerate(taus):
        total_T += len(tau)
        ta = _movavg_cols(tau, k)
        z = np.zeros_like(ta)
        for j in range(ta.shape[1]):
            med, mad = _robust(ta[:, j])
            z[:, j] = (ta[:, j] - med) / max(mad, 1e-12 * max(abs(med), 1e-30), 1e-300)
        E = np.sum(z ** 2, 1)
        med, mad = _robust(E)
        thr = med + kappa * max(mad, 1e-12 * max(med, 1e-30))
        above = E > thr
        if not above.any():
            continue
        t = ds.logs[li].time
        for a, b in _runs(np.flatnonzero(above), gap):
            if E[a:b + 1].max() < accept * thr:
                continue
            a2, b2 = max(0, a - pad), min(len(E) - 1, b + pad)
            peak = float(np.max(np.abs(ta[a2:b2 + 1]) / tau_scale))
            if peak < min_peak:
                continue
            cands.append({"log": ds.logs[li].name, "log_index": li, "i_start": int(a2), "i_end": int(b2),
                          "t_start": float(t[a2]), "t_end": float(t[b2 + 1]),
                          "g_start": float(ds.tglob[li][a2]), "g_end": float(ds.tglob[li][b2 + 1]),
                          "peak_force_rel": peak, "energy": float(np.sum(E[a2:b2 + 1])),
                          "mean_force": (tau[a2:b2 + 1].mean(0)).tolist(), "source": "implied_force"})
    cands += _window_events(ds, taus, tau_scale, window_err, cands, k, ol_ratio, ol_separation)
    if not cands:
        return [], "no time-localized event in the residual"
    dur = sum(c["t_end"] - c["t_start"] for c in cands)
    longest = max(c["t_end"] - c["t_start"] for c in cands)
    if len(cands) > K_EVENTS or longest > max_event_s or dur > max_fraction * total_T * dt:
        return [], (f"high-residual episodes cover {dur:.3g} s ({len(cands)} runs; longest {longest:.3g} s): "
                    f"the residual is persistent or recurrent, not a few brief events")
    ev = sorted(cands, key=lambda c: c["g_start"])
    return ev, f"{len(ev)} time-localized event(s)"


def _window_events(ds, taus, tau_scale, window_err, found, k_avg: int, ratio: float, separation: float) -> list:
    """Events from the nominal open-loop window errors (module docstring): runs of consecutive
    windows each at least ``ratio`` x the median, the smallest at least ``separation`` x the
    largest other window; runs that overlap an event in ``found`` are left to it."""
    if window_err is None:
        return []
    e = np.asarray(window_err, float)
    if e.shape != (ds.n_windows,):
        raise ValueError(f"window_err has shape {e.shape}; the dataset has {ds.n_windows} windows")
    ok = np.isfinite(e)
    if ok.sum() < 3:
        return []
    med = float(np.median(e[ok]))
    hot = ok & (e >= ratio * max(med, 1e-300))
    if not hot.any() or hot.all() or e[hot].min() < separation * e[ok & ~hot].max():
        return []
    out = []
    for a, b in _runs(np.flatnonzero(hot), 1, group=ds.win_log):
        li = int(ds.win_log[a])
        tau, t = taus[li], ds.logs[li].time
        i0, i1 = int(ds.win_start[a]), min(int(ds.win_start[b]) + ds.W, len(t) - 1)
        g0, g1 = float(ds.tglob[li][i0]), float(ds.tglob[li][i1])
        if any(c["log_index"] == li and c["g_start"] <= g1 and g0 <= c["g_end"] for c in found):
            continue
        seg = tau[i0:min(i1, len(tau))]  # never empty: a window starts at least W samples before the end
        out.append({"log": ds.logs[li].name, "log_index": li, "i_start": i0, "i_end": i1 - 1,
                    "t_start": float(t[i0]), "t_end": float(t[i1]), "g_start": g0, "g_end": g1,
                    "peak_force_rel": float(np.max(np.abs(_movavg_cols(seg, k_avg)) / tau_scale)),
                    "energy": float(np.sum(e[a:b + 1])), "mean_force": seg.mean(0).tolist(),
                    "source": "open_loop_windows",
                    "window_ratio": float(e[a:b + 1].min() / max(med, 1e-300))})
    return out


def horizon_curves(err2, mask, dims) -> dict:
    """NRMSE per dimension and horizon from squared normalized errors ``[N, W, ny]``."""
    num = np.sum(err2 * mask, 0)
    den = np.maximum(np.sum(mask, 0), 1)
    nrmse = np.sqrt(num / den)  # [W, ny]
    return {d: nrmse[:, i].tolist() for i, d in enumerate(dims)}


def localize(m: mujoco.MjModel, ds, onestep, host, win_err2, win_mask, events, *, flag_kappa: float = 10.0) -> dict:
    """The ``where`` section of the diagnosis (see module docstring).

    Args:
      m: nominal model; ds: dataset; onestep: :func:`one_step` output; host: :func:`host_pass`
      with implied forces; win_err2/win_mask: nominal open-loop squared normalized errors of ALL
      windows ``[Nw, W, ny]``; events: :func:`detect_events` output.
    """
    dims, sig = ds.dims, ds.sig
    tau_scale = host["tau_scale"]
    taus = host["tau"]
    # ---- per dimension, one-step and open loop
    r1 = [(ds.y[li][1:] - onestep[li]["yhat"]) / sig * ds.mask[li][1:] for li in range(len(ds.logs))]
    R1 = np.concatenate(r1, 0)
    M1 = np.concatenate([ds.mask[li][1:] for li in range(len(ds.logs))], 0)
    one_nrmse = np.sqrt(np.sum(R1 ** 2, 0) / np.maximum(M1.sum(0), 1))
    ol = horizon_curves(win_err2, win_mask, dims)
    e_dim = np.sum(win_err2 * win_mask, (0, 1))
    share_dim = e_dim / max(e_dim.sum(), 1e-300)
    per_dim = {d: {"onestep_nrmse": float(one_nrmse[i]), "openloop_nrmse_by_horizon": ol[d],
                   "openloop_nrmse": float(np.sqrt(np.sum(win_err2[..., i] * win_mask[..., i]) /
                                                   max(win_mask[..., i].sum(), 1))),
                   "share_of_openloop_error": float(share_dim[i]), "signal_scale": float(sig[i]),
                   "noise_std": float(ds.noise[i])} for i, d in enumerate(dims)}
    # ---- time windows
    E_t = [np.sum((tau / tau_scale) ** 2, 1) for tau in taus]
    Etot = float(sum(e.sum() for e in E_t)) or 1e-300
    wins = []
    for g in range(ds.n_windows):
        li, s = int(ds.win_log[g]), int(ds.win_start[g])
        e = float(E_t[li][s:s + ds.W].sum())
        ol_e = float(np.sum(win_err2[g] * win_mask[g]) / max(win_mask[g].sum(), 1))
        wins.append({"window": g, "log": ds.logs[li].name, "t_start": float(ds.logs[li].time[s]),
                     "t_end": float(ds.logs[li].time[s + ds.W]), "energy_share": e / Etot, "openloop_mse": ol_e,
                     "block": int(ds.win_block[g])})
    ew = np.array([w["energy_share"] for w in wins])
    med, mad = _robust(ew)
    thr = med + flag_kappa * max(mad, 1e-12)
    for w in wins:
        w["ratio_to_median"] = float(w["energy_share"] / max(med, 1e-300))
        w["flagged"] = bool(w["energy_share"] > thr)
    top = sorted(wins, key=lambda w: -w["energy_share"])[:10]
    conc = float(np.sort(ew)[::-1][:max(1, len(ew) // 10)].sum())
    time_loc = {"windows": wins, "top": top, "flagged": [w for w in wins if w["flagged"]],
                "top10pct_energy_share": conc, "events": events,
                "flag_rule": f"energy_share > median + {flag_kappa} * 1.4826 * MAD of window energies"}
    # ---- regimes and joints
    jnames = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}" for j in range(m.njnt)]
    Tau = np.concatenate(taus, 0)
    E = np.concatenate(E_t, 0)
    Emean = float(E.mean()) if E.size else 0.0
    Vv = np.concatenate([ds.qvel[li][:-1] for li in range(len(ds.logs))], 0)
    MV = np.concatenate([np.tile(ds.meas_v[li], (ds.qvel[li].shape[0] - 1, 1)) for li in range(len(ds.logs))], 0)
    ncon = np.concatenate([onestep[li]["ncon"] for li in range(len(ds.logs))], 0)
    U = np.concatenate([ds.ctrl[li][:-1] for li in range(len(ds.logs))], 0)
    vnoise = {}
    for i, dname in enumerate(dims):
        if dname.startswith("qvel:"):
            vnoise[dname[5:]] = ds.noise[i]

    def stats(mask, dof):
        n = int(mask.sum())
        if n == 0:
            return {"share": 0.0, "n": 0}
        f = Tau[mask, dof]
        return {"share": float(n / len(mask)), "n": n, "mean_energy": float(E[mask].mean()),
                "energy_ratio": float(E[mask].mean() / max(Emean, 1e-300)),
                "mean_force": float(f.mean()), "mean_force_se": float(f.std() / math.sqrt(max(n, 1)))}

    regimes = {}
    for j in range(m.njnt):
        if int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            continue
        dof = int(m.jnt_dofadr[j])
        ok = MV[:, dof]
        if not ok.any():
            continue
        v = Vv[:, dof]
        vrms = float(np.sqrt(np.mean(v[ok] ** 2)))
        vst = max(0.02 * vrms, 3 * vnoise.get(jnames[j], 0.0))
        mov = ok & (np.abs(v) > vst)
        r = {"v_stick": vst,
             "velocity_sign": {"positive": stats(ok & (v > vst), dof), "negative": stats(ok & (v < -vst), dof)},
             "sticking": stats(ok & (np.abs(v) <= vst), dof), "sliding": stats(mov, dof)}
        if mov.sum() >= 3:
            q1, q2 = np.quantile(np.abs(v[mov]), [1 / 3, 2 / 3])
            r["speed"] = {"low": stats(mov & (np.abs(v) <= q1), dof),
                          "mid": stats(mov & (np.abs(v) > q1) & (np.abs(v) <= q2), dof),
                          "high": stats(mov & (np.abs(v) > q2), dof), "edges": [float(q1), float(q2)]}
        regimes[jnames[j]] = r
    glob = {"contact": {"in_contact": stats(ncon > 0, 0) if m.nv else {}, "no_contact": stats(ncon == 0, 0) if m.nv else {}}}
    if m.nu:
        hi = np.zeros(len(U), bool)
        for a in range(m.nu):
            if m.actuator_ctrllimited[a]:
                lo_, hi_ = m.actuator_ctrlrange[a]
                hi |= (U[:, a] >= lo_ + 0.99 * (hi_ - lo_)) | (U[:, a] <= lo_ + 0.01 * (hi_ - lo_))
            else:
                hi |= np.abs(U[:, a]) >= np.quantile(np.abs(U[:, a]), 0.95)
        glob["command"] = {"high": stats(hi, 0) if m.nv else {}, "normal": stats(~hi, 0) if m.nv else {}}
    for key in glob:
        for sub in glob[key].values():
            sub.pop("mean_force", None)
            sub.pop("mean_force_se", None)
    # joints / bodies / actuators
    en_dof = np.sum((Tau / tau_scale) ** 2, 0)
    share = en_dof / max(en_dof.sum(), 1e-300)
    joints = {}
    for j in range(m.njnt):
        da, nvj = int(m.jnt_dofadr[j]), {0: 6, 1: 3}.get(int(m.jnt_type[j]), 1)
        sl = slice(da, da + nvj)
        joints[jnames[j]] = {"rms_force": float(np.sqrt(np.mean(np.sum(Tau[:, sl] ** 2, 1)))),
                             "mean_force": Tau[:, sl].mean(0).tolist(), "share": float(share[sl].sum()),
                             "force_scale": float(np.sqrt(np.sum(tau_scale[sl] ** 2))),
                             "body": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.jnt_bodyid[j])) or "",
                             "measured_velocity": bool(any(ds.meas_v[li][sl].all() for li in range(len(ds.logs))))}
    bodies = {}
    for jn, jd in joints.items():
        bodies.setdefault(jd["body"], 0.0)
        bodies[jd["body"]] += jd["share"]
    acts = {}
    for a in range(m.nu):
        an = _name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a, "actuator")
        j = actuator_joint(m, a)
        if j is not None:
            jn = jnames[j]
            acts[an] = {"joint": jn, "share": joints[jn]["share"]}
        else:
            acts[an] = {"joint": None, "share": None}
    return {"dims": per_dim, "horizon_steps": list(range(1, ds.W + 1)),
            "horizon_s": [float(h * ds.dt) for h in range(1, ds.W + 1)], "time": time_loc,
            "regimes": {"joints": regimes, "global": glob},
            "joints": joints, "bodies": {k: {"share": v} for k, v in bodies.items()}, "actuators": acts,
            "implied_force_rule": "tau_t = M(q_t) (qvel_log[t+1] - qvel_sim[t+1]) / dt, nominal one-step from the logged state"}
