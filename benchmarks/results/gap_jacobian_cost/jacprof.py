"""Time one training-window Jacobian of the car at jac_cols 2, 4, 8 against one prediction (same process)."""
import sys, time, json
import numpy as np, jax, mujoco
jax.config.update("jax_enable_x64", True)
from ddc.gap.logs import load_log
from ddc.gap.dataset import build_dataset
from ddc.gap.effects import build_layout
from ddc.gap.simulate import Plant
from ddc.gap.diagnose import _free_idx

log = sys.argv[1]
m = mujoco.MjModel.from_xml_path("assets/rc_car.xml")
L = [load_log(log, m)]
ds = build_dataset(m, L, window_s=0.3)
one = {"tau": np.ones(m.nv), "vel": np.ones(m.nv), "Mdiag": np.ones(m.nv), "fmax": np.ones(m.nu), "dt": ds.dt,
       "contacts": True, "events": []}
lay = build_layout(m, one, sorted({j for lg in L for j in lg.joints}))
w = ds.windows(np.arange(32), 0, Hb=0)
res = {}
plants = {}
for k in (2, 4, 8):
    t = time.time()
    pl = Plant(m, lay, ds.dt, ds.W, ds.out_qpos, ds.out_qvel, jac_cols=k)
    w = ds.windows(np.linspace(0, ds.n_windows - 1, 32).round().astype(int), pl.Ph, Hb=pl.Hb)
    plants[k] = pl
    print("plant", k, round(time.time() - t, 1), flush=True)
for eff in ("armature", "com_offset"):
    idx = _free_idx(lay, eff)[:8]
    p = len(idx)
    width = lay.hi[idx] - lay.lo[idx]
    a = lay.neutral.copy(); a[idx] = lay.lo[idx]
    C = np.zeros((lay.P, p)); C[idx, np.arange(p)] = width
    s = np.clip((lay.neutral[idx] - lay.lo[idx]) / width, 0, 1)
    for k, pl in plants.items():
        t = time.time(); r, J = pl.residual_jac(a, C, s, w, ds.sig); tc = time.time() - t
        ts = []
        for _ in range(2):
            t = time.time(); r2, J2 = pl.residual_jac(a, C, s, w, ds.sig); ts.append(time.time() - t)
        res.setdefault(eff, {})[k] = {"first_s": tc, "jac_s": min(ts), "p": p, "J_absmax": float(np.abs(J2).max())}
        print(eff, k, res[eff][k], flush=True)
    pl = plants[2]
    th = a + C @ s
    pl.predict(th, w)
    ts = []
    for _ in range(3):
        t = time.time(); pl.predict(th, w); ts.append(time.time() - t)
    res[eff]["predict_s"] = min(ts)
    print(eff, "predict", min(ts), flush=True)
    Js = {k: plants[k].residual_jac(a, C, s, w, ds.sig)[1] for k in plants}
    res[eff]["max_diff_vs_k2"] = {k: float(np.abs(Js[k] - Js[2]).max()) for k in Js}
json.dump(res, open("/tmp/jacprof/res.json", "w"), indent=1)
print(json.dumps(res, indent=1))
