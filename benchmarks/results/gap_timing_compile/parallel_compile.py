"""Lower and compile the open-loop and the Jacobian programs one after the other (seq) or in two
threads (par), no compilation cache. Usage: python parallel_compile.py CASE_DIR seq|par"""
import sys, time, threading
import numpy as np
import jax
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_enable_compilation_cache", False)
from ddc import gap
from ddc.gap import benchmark as B
from ddc.gap.diagnose import resolve_model, DiagnoseConfig
from ddc.gap.simulate import Plant, _pad
from ddc.gap.dataset import build_dataset
from ddc.gap.effects import build_layout
case = B.load_case(sys.argv[1]); mode = sys.argv[2]
model = B.resolve_asset_path(case["model"]); m, _ = resolve_model(model)
L = [gap.load_log(p, model=model) for p in case["logs"]]
cfg = DiagnoseConfig()
ds = build_dataset(m, L, window_s=cfg.window_s, blocks_per_log=cfg.blocks_per_log)
one = {"tau": np.ones(m.nv), "vel": np.ones(m.nv), "Mdiag": np.ones(m.nv), "fmax": np.ones(m.nu), "dt": ds.dt, "contacts": True, "events": []}
lay = build_layout(m, one, sorted({j for lg in L for j in lg.joints}))
pl = Plant(m, lay, ds.dt, ds.W, ds.out_qpos, ds.out_qvel)
w = ds.windows(np.arange(1), pl.Ph, Hb=pl.Hb); one_w = w.take(np.zeros(1, int)); P = len(lay.neutral)
import jax.numpy as jnp
c = _pad(one_w, pl.chunk)  # the argument shapes of Plant.predict and Plant.residual_jac
fa = (jnp.asarray(np.zeros(P)), *(jnp.asarray(x) for x in (c.qpos0, c.qvel0, c.uhist, c.t0, c.qhist, c.vhist, c.chist)))
ra = (jnp.asarray(np.zeros(P)), jnp.asarray(np.zeros((P, pl.k))), jnp.asarray(np.zeros(pl.k)),
      *(jnp.asarray(x) for x in (c.qpos0, c.qvel0, c.uhist, c.t0, c.qhist, c.vhist, c.chist, c.y, c.mask)),
      jnp.sqrt(jnp.asarray(c.weight)), jnp.asarray(ds.sig))
tl = {}
def lo(name, f, a):
    t = time.time(); l = f.lower(*a); tl[name + "_lower"] = time.time() - t
    t = time.time(); l.compile(); tl[name + "_compile"] = time.time() - t
t = time.time()
if mode == "seq":
    lo("fwd", pl._fwd, fa); lo("rj", pl._rj, ra)
else:
    th = threading.Thread(target=lo, args=("rj", pl._rj, ra)); th.start(); lo("fwd", pl._fwd, fa); th.join()
print(mode, round(time.time() - t, 1), {k: round(v, 1) for k, v in tl.items()})
