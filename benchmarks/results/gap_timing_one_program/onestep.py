"""One-step pass (localize.one_step) and an open loop (Plant.predict) of a case at the
neutral θ; saved for comparison across code versions. Usage: python onestep.py CASE_DIR OUT.npz
(the ddc on PYTHONPATH is the version measured)."""
import sys, time
from pathlib import Path
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "gap_timing_compile"))
from programs import setup  # noqa: E402  (the same case setup; it also turns on x64)

if __name__ == "__main__":
    from ddc.gap.localize import one_step
    ds, plant, th = setup(sys.argv[1])
    t = time.time(); os1 = one_step(plant, ds, th); t1 = time.time() - t
    t = time.time(); os1 = one_step(plant, ds, th); t2 = time.time() - t
    w = ds.windows(np.arange(min(64, ds.n_windows)), plant.Ph, Hb=plant.Hb)
    y0, a0 = plant.predict(th, w)
    out = {f"{k}_{i}": v for i, o in enumerate(os1) for k, v in o.items()}
    out.update(y0=y0, ncon0=a0["ncon"])
    print(sys.argv[1], "one-step first", round(t1, 2), "second", round(t2, 3), "samples", sum(len(o["yhat"]) for o in os1))
    np.savez(sys.argv[2], **out)
