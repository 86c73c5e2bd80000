"""First call (trace + compile + run) and second call of the diagnosis' simulator programs
(Plant.predict, its one-step form, Plant.residual_jac) on 64 windows of a case, no compilation cache.
Usage: [XLA_FLAGS=...] python programs.py CASE_DIR OUT.npz
(Since `b60abba` the one-step form runs the open loop's program, so "fwd1" no longer compiles.)"""
import sys, time, os
import numpy as np
import jax
jax.config.update("jax_enable_x64", True)


def setup(case_dir):
    """The dataset, compiled plant and neutral θ of a benchmark case, as the diagnosis builds them."""
    from ddc import gap
    from ddc.gap import benchmark as B
    from ddc.gap.diagnose import resolve_model, get_plant, DiagnoseConfig
    from ddc.gap.dataset import build_dataset
    from ddc.gap.effects import build_layout
    case = B.load_case(case_dir)
    model = B.resolve_asset_path(case["model"])
    m, _ = resolve_model(model)
    L = [gap.load_log(p, model=model) for p in case["logs"]]
    cfg = DiagnoseConfig()
    ds = build_dataset(m, L, window_s=cfg.window_s, blocks_per_log=cfg.blocks_per_log)
    measured = sorted({j for lg in L for j in lg.joints})
    one = {"tau": np.ones(m.nv), "vel": np.ones(m.nv), "Mdiag": np.ones(m.nv), "fmax": np.ones(m.nu), "dt": ds.dt,
           "contacts": True, "events": []}
    lay = build_layout(m, one, measured)
    return ds, get_plant(m, lay, ds.dt, ds.W, ds.out_qpos, ds.out_qvel), lay.neutral.copy()


if __name__ == "__main__":
    jax.config.update("jax_enable_compilation_cache", False)
    ds, plant, th = setup(sys.argv[1])
    w = ds.windows(np.arange(min(64, ds.n_windows)), plant.Ph, Hb=plant.Hb)
    res = {}

    def tm(name, f):
        t = time.time(); f(); a = time.time() - t
        t = time.time(); out = f(); b = time.time() - t
        res[name] = (a, b); return out

    y0, _ = tm("fwd", lambda: plant.predict(th, w))
    y1, _ = tm("fwd1", lambda: plant.predict(th, w, one_step=True))
    P = len(th); C = np.eye(P)[:, :2]
    r, J = tm("rj", lambda: plant.residual_jac(th, C, np.zeros(2), w, ds.sig))
    print(os.environ.get("XLA_FLAGS"), {k: (round(a, 2), round(b, 3)) for k, (a, b) in res.items()})
    np.savez(sys.argv[2], y0=y0, y1=y1, r=r, J=J)
