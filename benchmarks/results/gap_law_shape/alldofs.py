"""Every joint's force_shape (the library's) on stored run folders' cases: for the all-dof false-alarm check."""
import copy, json, sys, os, time
from pathlib import Path
import numpy as np
import jax
jax.config.update("jax_enable_x64", True)
from ddc.gap.diagnose import resolve_model, get_plant, _estimate_unmeasured
from ddc.gap.logs import load_log, load_mapping
from ddc.gap.dataset import build_dataset
from ddc.gap.effects import build_layout
from ddc.gap.localize import one_step, host_pass
from ddc.gap.shape import force_shape
from ddc.gap.benchmark import load_case

for arg in sys.argv[1:]:
    cd, _, K = arg.partition(":"); K = int(K or 1)
    try:
        case = load_case(cd)
        m, _ = resolve_model(case["model"])
        if K > 1:
            m = copy.copy(m); m.opt.timestep /= K
        mp = load_mapping(case["mapping"]) if case.get("mapping") else None
        L = [load_log(p, m, mp) for p in case["logs"]]
        ds = build_dataset(m, L, window_s=0.3)
        measured = sorted({j for lg in L for j in lg.joints})
        one = {"tau": np.ones(m.nv), "vel": np.ones(m.nv), "Mdiag": np.ones(m.nv), "fmax": np.ones(m.nu), "dt": ds.dt, "contacts": True, "events": []}
        lay0 = build_layout(m, one, measured)
        plant = get_plant(m, lay0, ds.dt, ds.W, ds.out_qpos, ds.out_qvel)
        _estimate_unmeasured(ds, plant, lay0.neutral.copy())
        host = host_pass(m, ds, one_step(plant, ds, lay0.neutral.copy()))
        sh = force_shape(m, ds, host["tau"])
        print(json.dumps({"case": cd, "K": K, "joints": {j: {"zq": v["z"]["quadratic"], "qs": v["quadratic_share"], "zc": v["power"]["z"]["cubic"], "cs": v["power"]["cubic_share"], "zs": v["power"]["z"]["square"]} for j, v in sh["joints"].items()}}), flush=True)
    except Exception as e:
        print(json.dumps({"case": cd, "error": repr(e)}), flush=True)
