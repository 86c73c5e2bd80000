"""One-step pass (localize.one_step), an open loop (Plant.predict) and a Jacobian (residual_jac) of a case at the nominal θ; saved for comparison across code versions."""
import sys, time
import numpy as np
import jax
jax.config.update("jax_enable_x64", True)
from ddc import gap
from ddc.gap import benchmark as B
from ddc.gap.diagnose import resolve_model, get_plant, DiagnoseConfig
from ddc.gap.dataset import build_dataset
from ddc.gap.effects import build_layout
from ddc.gap.localize import one_step
case = B.load_case(sys.argv[1]); model = B.resolve_asset_path(case["model"]); m, _ = resolve_model(model)
L = [gap.load_log(p, model=model) for p in case["logs"]]
cfg = DiagnoseConfig()
ds = build_dataset(m, L, window_s=cfg.window_s, blocks_per_log=cfg.blocks_per_log)
measured = sorted({j for lg in L for j in lg.joints})
one = {"tau": np.ones(m.nv), "vel": np.ones(m.nv), "Mdiag": np.ones(m.nv), "fmax": np.ones(m.nu), "dt": ds.dt, "contacts": True, "events": []}
lay = build_layout(m, one, measured)
plant = get_plant(m, lay, ds.dt, ds.W, ds.out_qpos, ds.out_qvel)
th = lay.neutral.copy()
t = time.time(); os1 = one_step(plant, ds, th); t1 = time.time() - t
t = time.time(); os1 = one_step(plant, ds, th); t2 = time.time() - t
w = ds.windows(np.arange(min(64, ds.n_windows)), plant.Ph, Hb=plant.Hb)
y0, a0 = plant.predict(th, w)
out = {f"{k}_{i}": v for i, o in enumerate(os1) for k, v in o.items()}
out.update(y0=y0, ncon0=a0["ncon"])
print(sys.argv[1], "one-step first", round(t1, 2), "second", round(t2, 3), "samples", sum(len(o["yhat"]) for o in os1))
np.savez(sys.argv[2], **out)
