"""Runtime (after compile) of the open loop on 64 windows (median of 10) and of the one-step pass (median of 3)."""
import sys, time
import numpy as np
import jax
jax.config.update("jax_enable_x64", True)
import ddc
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
w = ds.windows(np.arange(min(64, ds.n_windows)), plant.Ph, Hb=plant.Hb)
def med(f, n):
    ts = []
    for _ in range(n):
        t = time.perf_counter(); f(); ts.append(time.perf_counter() - t)
    return float(np.median(ts))
t0 = time.perf_counter(); plant.predict(th, w); c_fwd = time.perf_counter() - t0
r_fwd = med(lambda: plant.predict(th, w), 10)
t0 = time.perf_counter(); one_step(plant, ds, th); c_os = time.perf_counter() - t0
r_os = med(lambda: one_step(plant, ds, th), 3)
print(f"{sys.argv[2]} {sys.argv[1].split('/')[-1]} fwd first {c_fwd:.1f} s run {r_fwd*1e3:.1f} ms | one-step first {c_os:.1f} s run {r_os:.2f} s | {ddc.__file__}")
