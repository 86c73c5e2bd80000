"""Runtime (after compile) of the open loop on 64 windows (median of 10) and of the one-step pass (median of 3).
Usage: python rt.py CASE_DIR LABEL (the ddc on PYTHONPATH is the version measured)."""
import sys, time
import numpy as np
from onestep import setup  # this folder (from ../gap_timing_compile/programs.py); also sets x64
import ddc
from ddc.gap.localize import one_step

ds, plant, th = setup(sys.argv[1])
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
print(f"{sys.argv[2]} {sys.argv[1].split('/')[-1]} fwd first {c_fwd:.1f} s run {r_fwd*1e3:.1f} ms | one-step first {c_os:.1f} s "
      f"run {r_os:.2f} s | {ddc.__file__}")
