"""Reporting: terminal summary, ``diagnosis.json``, PNG plots and a self-contained ``report.html``.

Plots (each saved as PNG and embedded base64 in the HTML):

* ``horizon.png`` — held-out open-loop NRMSE vs horizon per dimension, nominal vs best effect
  (and black box);
* ``time.png`` — residual energy over time (implied force, normalized) with flagged windows,
  events and the held-out blocks shaded;
* ``joints.png`` — RMS implied generalized force per joint and its share;
* ``ranking.png`` — held-out shrink per candidate with bootstrap 95 % intervals;
* ``signature.png`` — the residual signature of the winning effect against the data: implied
  force of the data and the force the fitted effect adds, vs velocity and vs time.
"""
from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path

import numpy as np

__all__ = ["summary_text", "write_report"]


def _fmt(x, f=".3g"):
    if x is None:
        return "—"
    if isinstance(x, float):
        return format(x, f)
    return str(x)


def summary_text(diag) -> str:
    d = diag.data
    lines = []
    hf = d["how_far"]
    lines.append(f"ddc gap diagnosis — model {d['model']['source']}, {len(d['logs'])} log(s), "
                 f"{d['splits']['heldout_windows']} held-out windows of {d['splits']['window_s']:.3g} s")
    lines.append(f"  best effect: {d['best_effect']}   ({d['decision']['reason']})")
    lines.append(f"  held-out gap (normalized MSE): {hf['gap_before']:.4g}   noise floor {hf['noise_floor']:.3g} "
                 f"({hf['gap_before_over_floor']:.3g}x)   explainable fraction (>=): {d['explainable_fraction']:.1%}")
    if hf["best"]:
        b = hf["best"]
        rr = hf.get("best_residual_over_floor")
        lines.append(f"  after {b['effect']}: {b['gap_after']:.4g}  shrink {b['shrink']:.1%} "
                     f"[{_fmt(b['shrink_ci'][0], '.1%')}, {_fmt(b['shrink_ci'][1], '.1%')}]"
                     + (f"   median window error {rr:.3g}x the noise floor" if rr is not None else ""))
    if d.get("blackbox"):
        bb = d["blackbox"]
        lines.append(f"  black box (GRU): shrink {bb['shrink']:.1%} (adjusted p = {bb['p_adjusted']:.2g})")
    lines.append("  ranking (held-out shrink, family-adjusted p-value, params [95% CI]):")
    for r in d["ranking"][:8]:
        if r.get("status") != "fitted":
            continue
        ps = ", ".join(f"{k.split('[', 1)[-1].rstrip(']')}={_fmt(v)} [{_fmt(r['params_ci'][k][0])}, "
                       f"{_fmt(r['params_ci'][k][1])}]" for k, v in list(r["params"].items())[:4])
        flag = "*" if r.get("significant") else " "
        lines.append(f"   {flag} {r['effect']:<40s} {r['shrink']:8.1%}  p={r['p_adjusted']:.2g}  {ps}")
    na = [r["effect"] for r in d["ranking"] if r.get("status") == "not_applicable"]
    if na:
        lines.append(f"  not applicable: {', '.join(na)}")
    w = d["where"]
    top = w["time"]["top"][:3]
    lines.append("  where (time): " + "; ".join(f"{t['log']} {t['t_start']:.2f}-{t['t_end']:.2f}s "
                                               f"{t['energy_share']:.1%}" for t in top)
                 + f"; top 10% of windows carry {w['time']['top10pct_energy_share']:.1%}")
    if w["time"]["events"]:
        lines.append("  events: " + "; ".join(f"{e['log']} {e['t_start']:.2f}-{e['t_end']:.2f}s"
                                              for e in w["time"]["events"]))
    js = sorted(w["joints"].items(), key=lambda kv: -kv[1]["share"])[:3]
    lines.append("  where (joints): " + ", ".join(f"{k} {v['share']:.0%} (rms {v['rms_force']:.3g})" for k, v in js))
    for n in d["notes"]:
        lines.append(f"  note: {n}")
    return "\n".join(lines)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt
    plt.close(fig)
    return buf.getvalue()


def _plots(diag) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d, a = diag.data, diag.arrays
    out = {}
    dims = d["dims"]
    dt = a.get("dt", 1.0)
    mask = a["mask"]

    def nrmse(err2):
        return np.sqrt(np.sum(err2 * mask, 0) / np.maximum(np.sum(mask, 0), 1))

    # horizon
    n0 = nrmse(a["err2_before"])
    W = n0.shape[0]
    hs = np.arange(1, W + 1) * dt
    best = d["how_far"]["best"]
    nb = nrmse(a["results"][best["effect"]]["err2"]) if best else None
    nbb = nrmse(a["blackbox_err2"]) if a.get("blackbox_err2") is not None else None
    ncol = min(4, len(dims))
    nrow = int(np.ceil(len(dims) / ncol))
    fig, axs = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.6 * nrow), squeeze=False)
    for i, dn in enumerate(dims):
        ax = axs[i // ncol][i % ncol]
        ax.plot(hs, n0[:, i], "k-", label="nominal")
        if nb is not None:
            ax.plot(hs, nb[:, i], "C1-", label=best["effect"])
        if nbb is not None:
            ax.plot(hs, nbb[:, i], "C2--", label="black box")
        ax.set_title(dn, fontsize=9)
        ax.set_xlabel("horizon [s]", fontsize=8)
        ax.set_ylabel("NRMSE", fontsize=8)
        ax.tick_params(labelsize=7)
    for j in range(len(dims), nrow * ncol):
        axs[j // ncol][j % ncol].axis("off")
    axs[0][0].legend(fontsize=7)
    fig.suptitle("held-out open-loop error vs horizon", fontsize=10)
    out["horizon.png"] = _png(fig)

    # time
    ds, host = a["ds"], a["host"]
    ts = host["tau_scale"]
    fig, axs = plt.subplots(len(ds.logs), 1, figsize=(9, 2.4 * len(ds.logs)), squeeze=False)
    held = set(int(b) for b, blk in enumerate(ds.blocks) if blk.get("split") == "heldout")
    for li in range(len(ds.logs)):
        ax = axs[li][0]
        E = np.sum((host["tau"][li] / ts) ** 2, 1)
        t = ds.logs[li].time[:-1]
        ax.plot(t, E, "k-", lw=0.6)
        for b, blk in enumerate(ds.blocks):
            if blk["log_index"] == li and b in held:
                ax.axvspan(blk["t_start"], blk["t_end"], color="C0", alpha=0.08)
        for wdw in d["where"]["time"]["flagged"]:
            if wdw["log"] == ds.logs[li].name:
                ax.axvspan(wdw["t_start"], wdw["t_end"], color="C3", alpha=0.25)
        for e in d["where"]["time"]["events"]:
            if e["log"] == ds.logs[li].name:
                ax.axvspan(e["t_start"], e["t_end"], color="C1", alpha=0.4)
        ax.set_yscale("symlog", linthresh=max(float(np.median(E)), 1e-12))
        ax.set_title(f"{ds.logs[li].name}: residual energy Σ(τ/τ_scale)² (blue: held-out, red: flagged, "
                     f"orange: events)", fontsize=9)
        ax.set_xlabel("time [s]", fontsize=8)
    out["time.png"] = _png(fig)

    # joints
    js = d["where"]["joints"]
    names = list(js)
    fig, ax = plt.subplots(1, 2, figsize=(9, 2.8))
    ax[0].bar(names, [js[n]["rms_force"] for n in names], color="C0")
    ax[0].set_ylabel("RMS implied force [N·m | N]", fontsize=8)
    ax[1].bar(names, [js[n]["share"] for n in names], color="C1")
    ax[1].set_ylabel("share of normalized energy", fontsize=8)
    for x in ax:
        x.tick_params(axis="x", rotation=45, labelsize=7)
    fig.suptitle("implied missing generalized force M(q)(q̈_log − q̈_sim) per joint", fontsize=10)
    out["joints.png"] = _png(fig)

    # ranking
    rk = [r for r in d["ranking"] if r.get("status") == "fitted"]
    if rk:
        fig, ax = plt.subplots(figsize=(8, 0.35 * len(rk) + 1.2))
        y = np.arange(len(rk))[::-1]
        sh = np.array([r["shrink"] for r in rk])
        lo = np.array([r["shrink_ci"][0] if r["shrink_ci"][0] is not None else r["shrink"] for r in rk])
        hi = np.array([r["shrink_ci"][1] if r["shrink_ci"][1] is not None else r["shrink"] for r in rk])
        cols = ["C2" if r.get("significant") else "0.6" for r in rk]
        ax.barh(y, sh, color=cols, xerr=[np.maximum(sh - lo, 0), np.maximum(hi - sh, 0)], capsize=2)
        ax.set_yticks(y)
        ax.set_yticklabels([r["effect"] for r in rk], fontsize=7)
        if d.get("blackbox"):
            ax.axvline(d["blackbox"]["shrink"], color="C3", ls="--", label="black box")
            ax.legend(fontsize=7)
        ax.set_xlabel("held-out shrink (bootstrap 95% CI); green = significant", fontsize=8)
        ax.set_xlim(min(-0.1, float(lo.min())), 1.05)
        out["ranking.png"] = _png(fig)

    # signature
    if a.get("signature") is not None and best:
        sig = a["signature"]
        Tau = np.concatenate(host["tau"], 0)
        Te = np.concatenate(sig, 0)
        V = np.concatenate([ds.qvel[li][:-1] for li in range(len(ds.logs))], 0)
        j = int(np.argmax(np.sum(Te ** 2, 0)))
        fig, ax = plt.subplots(1, 2, figsize=(10, 3.2))
        ax[0].scatter(V[:, j], Tau[:, j], s=2, c="0.5", label="data (implied force)")
        ax[0].scatter(V[:, j], Te[:, j], s=2, c="C1", label=f"{best['effect']} (fitted)")
        ax[0].set_xlabel(f"qvel dof {j}", fontsize=8)
        ax[0].set_ylabel("force [N·m | N]", fontsize=8)
        ax[0].legend(fontsize=7, markerscale=4)
        t0 = ds.logs[0].time[:-1]
        n = min(len(t0), max(200, int(5.0 / ds.dt)))
        ax[1].plot(t0[:n], host["tau"][0][:n, j], "0.5", lw=0.7, label="data")
        ax[1].plot(t0[:n], sig[0][:n, j], "C1", lw=1.0, label="fitted effect")
        ax[1].set_xlabel("time [s]", fontsize=8)
        ax[1].legend(fontsize=7)
        fig.suptitle(f"residual signature of {best['effect']} against the data (dof {j})", fontsize=10)
        out["signature.png"] = _png(fig)
    return out


def _table(rows, header):
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def _html(diag, pngs) -> str:
    d = diag.data
    e = html.escape
    hf = d["how_far"]
    parts = [f"<h1>Sim-to-real gap diagnosis</h1><p>model <code>{e(str(d['model']['source']))}</code>, logs: "
             + ", ".join(f"<code>{e(lg['name'])}</code> ({lg['samples']} samples, {lg['dt']:.4g} s)" for lg in d["logs"])
             + "</p>"]
    parts.append(f"<div class='box'><b>best effect: {e(d['best_effect'])}</b><br>{e(d['decision']['reason'])}<br>"
                 f"held-out gap {hf['gap_before']:.4g} (noise floor {hf['noise_floor']:.3g}); explainable fraction "
                 f"&ge; {d['explainable_fraction']:.1%}</div>")
    rows = []
    for r in d["ranking"]:
        if r.get("status") != "fitted":
            rows.append([e(r["effect"]), "not applicable", e(r.get("reason", "")), "", "", "", "", ""])
            continue
        ps = "<br>".join(f"{e(k)} = {_fmt(v)} [{_fmt(r['params_ci'][k][0])}, {_fmt(r['params_ci'][k][1])}] "
                         f"{e(r['units'][k])}" for k, v in r["params"].items())
        warn = list(r["warnings"]) + ([f"at a prior-box edge: {', '.join(r['at_far_bound'])}"]
                                      if r.get("at_far_bound") else [])
        rows.append([e(r["effect"]), f"{r['shrink']:.1%} [{_fmt(r['shrink_ci'][0], '.1%')}, "
                     f"{_fmt(r['shrink_ci'][1], '.1%')}]", f"{r['p_adjusted']:.2g} ({r['p_value']:.2g})", "yes" if r.get("significant") else "no",
                     f"{r['gap_after']:.4g}", _fmt(r.get("residual_ratio"), ".3g"), ps, e("; ".join(warn))])
    parts.append("<h2>Which: ranking (held-out)</h2>" + _table(rows, ["effect", "shrink [95% CI]", "p adjusted (raw)", "significant",
                                                                       "gap after", "median residual / noise floor",
                                                                       "parameters [95% CI]", "warnings"]))
    if d.get("blackbox"):
        bb = d["blackbox"]
        parts.append(f"<p>black box ({e(bb['config']['model'])}, {bb['config']['hidden']} hidden): shrink "
                     f"{bb['shrink']:.1%} (adjusted p = {bb['p_adjusted']:.2g})</p>")
    if "ranking.png" in pngs:
        parts.append(_img(pngs, "ranking.png"))
    parts.append("<h2>How far</h2>")
    pd = hf["per_dim_before"]
    best = hf["best"]
    rows = [[e(k), f"{v:.4g}", f"{best['per_dim'][k]['after']:.4g}" if best else "—",
             f"{best['per_dim'][k]['shrink']:.1%}" if best else "—"] for k, v in pd.items()]
    parts.append(_table(rows, ["dimension", "gap before", "after best", "shrink"]))
    parts.append(_img(pngs, "horizon.png"))
    w = d["where"]
    parts.append("<h2>Where</h2><h3>per dimension</h3>")
    num = (w.get("numerics") or {}).get("over_noise_floor") or {}
    rows = [[e(k), f"{v['onestep_nrmse']:.3g}", f"{v['openloop_nrmse']:.3g}", f"{v['share_of_openloop_error']:.1%}",
             f"{v['signal_scale']:.3g}", f"{v['noise_std']:.2g}",
             f"{num[k]:.2g}" if num.get(k) is not None else "—"] for k, v in w["dims"].items()]
    parts.append(_table(rows, ["dimension", "one-step NRMSE", "open-loop NRMSE", "share", "signal std", "noise std",
                               "timestep error / noise floor"]))
    parts.append("<h3>in time</h3>" + _img(pngs, "time.png"))
    rows = [[e(t["log"]), f"{t['t_start']:.3f}–{t['t_end']:.3f}", f"{t['energy_share']:.1%}",
             f"{t['ratio_to_median']:.3g}", "yes" if t["flagged"] else ""] for t in w["time"]["top"]]
    parts.append(_table(rows, ["log", "window [s]", "energy share", "x median", "flagged"]))
    if w["time"]["events"]:
        rows = [[e(ev["log"]), f"{ev['t_start']:.3f}–{ev['t_end']:.3f}", f"{ev['peak_force_rel']:.3g}"]
                for ev in w["time"]["events"]]
        parts.append("<p>events</p>" + _table(rows, ["log", "time [s]", "peak force / scale"]))
    parts.append("<h3>in the model</h3>" + _img(pngs, "joints.png"))
    rows = []
    for jn, r in w["regimes"]["joints"].items():
        for key in ("velocity_sign", "speed"):
            for sub, s in r.get(key, {}).items():
                if isinstance(s, dict) and s.get("n"):
                    rows.append([e(jn), f"{key}:{sub}", f"{s['share']:.1%}", f"{s['energy_ratio']:.3g}",
                                 f"{s['mean_force']:.3g} ± {s['mean_force_se']:.2g}"])
        for key in ("sticking", "sliding"):
            s = r[key]
            if s.get("n"):
                rows.append([e(jn), key, f"{s['share']:.1%}", f"{s['energy_ratio']:.3g}",
                             f"{s['mean_force']:.3g} ± {s['mean_force_se']:.2g}"])
    for key, subs in w["regimes"]["global"].items():
        for sub, s in subs.items():
            if isinstance(s, dict) and s.get("n"):
                rows.append(["(all)", f"{key}:{sub}", f"{s['share']:.1%}", f"{s['energy_ratio']:.3g}", ""])
    parts.append("<h3>in regime</h3>" + _table(rows, ["joint", "regime", "time share", "energy / mean",
                                                       "mean implied force"]))
    shp = (w.get("shape") or {}).get("joints") or {}
    if shp:
        rows = [[e(jn), f"{r['n']}", f"{r['speed_rms']:.3g}"] + [f"{r['z'][k]:+.2f}" for k in ("offset", "linear",
                                                                                                "quadratic", "sign")]
                + [f"{r['quadratic_share']:.2f}"]
                + ([f"{r['power']['z']['square']:+.2f}", f"{r['power']['z']['cubic']:+.2f}",
                    f"{r['power']['cubic_share']:.2f}"] if r.get("power") else ["", "", ""]) for jn, r in shp.items()]
        parts.append("<h3>law shape of the implied force</h3><p>each joint's implied force regressed on a constant, "
                     "its speed s, s|s| and tanh(s/0.05), and the unmodelled power of all measured dofs on a "
                     "constant, s² and |s|³ (z = coefficient / Newey-West standard error; a quadratic drag shows "
                     "as a large negative quadratic force z or cubic power z, a viscous damping as a negative "
                     "linear force z and square power z)</p>"
                     + _table(rows, ["joint", "samples", "speed rms", "z const", "z linear", "z quadratic",
                                     "z sign", "quadratic share", "power z s²", "power z |s|³", "cubic share"]))
    if "signature.png" in pngs:
        parts.append("<h2>Residual signature of the winning effect</h2>" + _img(pngs, "signature.png"))
    parts.append("<h2>Splits</h2>" + _table([[e(b["log"]), f"{b['t_start']:.2f}–{b['t_end']:.2f}", b["split"],
                                               "yes" if b.get("has_event") else "", b["n_windows"]]
                                              for b in d["splits"]["blocks"]],
                                             ["log", "time [s]", "split", "event", "windows"]))
    parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{e(n)}</li>" for n in d["notes"]) + "</ul>")
    parts.append("<h2>Config and versions</h2><pre>" + e(json.dumps({"config": d["config"], "versions": d["versions"],
                                                                     "timing": d["timing"]}, indent=1)) + "</pre>")
    css = ("body{font-family:sans-serif;max-width:1100px;margin:auto;font-size:14px}table{border-collapse:collapse;"
           "margin:6px 0}td,th{border:1px solid #ccc;padding:3px 6px;font-size:12px;vertical-align:top}"
           ".box{background:#f4f7ff;border:1px solid #99a;padding:8px;margin:8px 0}img{max-width:100%}")
    return f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>ddc gap diagnosis</title><style>{css}</style>" \
           f"</head><body>{''.join(parts)}</body></html>"


def _img(pngs, name):
    if name not in pngs:
        return ""
    b64 = base64.b64encode(pngs[name]).decode()
    return f"<p><img alt='{name}' src='data:image/png;base64,{b64}'></p>"


def write_report(diag, out_dir, *, html: bool = True) -> dict:
    """Write ``diagnosis.json``, ``heldout_errors.npz`` (per held-out window: ``e_before`` and
    ``e_after:<candidate>``, the inputs of the significance test) and, with ``html``, the PNGs and
    ``report.html`` into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    p = out / "diagnosis.json"
    p.write_text(json.dumps(diag.data, indent=1, allow_nan=False))
    paths["json"] = p
    a = diag.arrays
    if a.get("e_before") is not None and a.get("results") is not None:
        # per-window held-out errors: the decision can be re-derived (or tested otherwise) without refitting
        cols = {"e_before": np.asarray(a["e_before"], float), "heldout": np.asarray(a["heldout"], int)}
        for k, r in a["results"].items():
            cols[f"e_after:{k}"] = np.asarray(r["e"], float)
        if a.get("blackbox_e") is not None:
            cols["e_after:blackbox"] = np.asarray(a["blackbox_e"], float)
        if a.get("err2_before") is not None and a.get("mask") is not None:
            # the same errors per coordinate, ed[n, d] = mean over the window's samples of that
            # coordinate: e[n] = sum_d ed[n, d] count[n, d] / sum_d count[n, d]. Stored so that a
            # per-coordinate test can be derived later without refitting (the focused test reads them)
            from ddc.gap.fit import window_errors_per_dim

            def per_dim(err2):
                return window_errors_per_dim(err2, a["mask"])[0]

            cols["ed_before"], cols["ed_count"] = window_errors_per_dim(a["err2_before"], a["mask"])
            for k, r in a["results"].items():
                if r.get("err2") is not None:
                    cols[f"ed_after:{k}"] = per_dim(r["err2"])
            if a.get("blackbox_err2") is not None:
                cols["ed_after:blackbox"] = per_dim(a["blackbox_err2"])
            if a.get("floor_dims") is not None:
                cols["floor_dims"] = np.asarray(a["floor_dims"], float)
            if a.get("numerics_dims") is not None:
                cols["numerics_dims"] = np.asarray(a["numerics_dims"], float)
            if a.get("train_gap_dims") is not None:
                # the focused test's coordinate weights come from it (ddc.gap.decide.focus_weights)
                cols["train_gap_dims"] = np.asarray(a["train_gap_dims"], float)
            if a.get("dims") is not None:
                cols["dims"] = np.asarray([str(d) for d in a["dims"]])
        p = out / "heldout_errors.npz"
        np.savez(p, **cols)
        paths["heldout_errors"] = p
    if html:
        pngs = _plots(diag)
        for name, b in pngs.items():
            (out / name).write_bytes(b)
            paths[name] = out / name
        h = out / "report.html"
        h.write_text(_html(diag, pngs))
        paths["html"] = h
    return paths
