"""Prototype (beside): law shape of the NOMINAL implied force per measured hinge/slide dof:
tau_j ~ [1, v, v|v|, sign v] (v: mean of the logged velocity over samples t-4..t-2 and t+3..t+5,
independent of the white noise in tau's t, t+1), HAC (Bartlett, 0.25 s) z per term and
rho = |b_q| rms(v|v|) / (|b_v| rms(v) + |b_q| rms(v|v|))."""
import copy, json, sys, time, os
from pathlib import Path
import numpy as np
import jax
jax.config.update("jax_enable_x64", True)
import mujoco
from ddc.gap.diagnose import DiagnoseConfig, resolve_model, get_plant, _estimate_unmeasured
from ddc.gap.logs import load_log, load_mapping
from ddc.gap.dataset import build_dataset
from ddc.gap.effects import build_layout
from ddc.gap.localize import one_step, host_pass

def hac_ols(X, y, L):
    XtX = X.T @ X
    b = np.linalg.solve(XtX, X.T @ y)
    g = X * (y - X @ b)[:, None]
    S = g.T @ g
    for l in range(1, L + 1):
        G = g[l:].T @ g[:-l]
        S += (1 - l / (L + 1)) * (G + G.T)
    iX = np.linalg.inv(XtX)
    return b, np.sqrt(np.diag(iX @ S @ iX))

_plants = {}
def run(case_dir, K):
    case_dir = Path(case_dir)
    case = json.load(open(case_dir / "case.json"))
    m, _ = resolve_model(case["model"])
    if K > 1:
        m = copy.copy(m); m.opt.timestep = m.opt.timestep / K
    mp = load_mapping(case["mapping"]) if case.get("mapping") else None
    L = [load_log(case_dir / p, m, mp) for p in case["logs"]]
    ds = build_dataset(m, L, window_s=0.3)
    measured = sorted({j for lg in L for j in lg.joints})
    one = {"tau": np.ones(m.nv), "vel": np.ones(m.nv), "Mdiag": np.ones(m.nv), "fmax": np.ones(m.nu), "dt": ds.dt,
           "contacts": True, "events": []}
    lay0 = build_layout(m, one, measured)
    plant = get_plant(m, lay0, ds.dt, ds.W, ds.out_qpos, ds.out_qvel)
    th0 = lay0.neutral.copy()
    _estimate_unmeasured(ds, plant, th0)
    onestep = one_step(plant, ds, th0)
    host = host_pass(m, ds, onestep)
    Lag = max(1, int(round(0.25 / ds.dt)))
    out = {}
    for j in range(m.njnt):
        if int(m.jnt_type[j]) not in (2, 3):
            continue
        dof = int(m.jnt_dofadr[j])
        if not all(ds.meas_v[li][dof] for li in range(len(ds.logs))):
            continue
        R, VB = [], []
        for li in range(len(ds.logs)):
            V = ds.qvel[li][:, dof]; T = len(V)
            t = np.arange(4, T - 1 - 5)
            vb = np.mean([V[t - 2 - a] for a in range(3)] + [V[t + 3 + a] for a in range(3)], 0)
            R.append(host["tau"][li][t, dof]); VB.append(vb)
        r = np.concatenate(R); v = np.concatenate(VB)
        vs = v / max(np.sqrt(np.mean(v ** 2)), 1e-12)
        q = vs * np.abs(vs)
        X = np.stack([np.ones_like(vs), vs, q, np.tanh(vs / 0.05)], 1)
        b, se = hac_ols(X, r, Lag)
        rq, rv = abs(b[2]) * np.sqrt(np.mean(q ** 2)), abs(b[1]) * np.sqrt(np.mean(vs ** 2))
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        out[name] = {"z": (b / se).round(2).tolist(), "rho": round(float(rq / max(rq + rv, 1e-300)), 3)}
    return out

if __name__ == "__main__":
    for arg in sys.argv[1:]:
        cd, _, k = arg.partition(":")
        t0 = time.time()
        try:
            res = run(cd, int(k or 1))
            print(json.dumps({"case": cd, "K": int(k or 1), "dofs": res, "s": round(time.time() - t0, 1)}), flush=True)
        except Exception as e:
            print(json.dumps({"case": cd, "error": repr(e)}), flush=True)
