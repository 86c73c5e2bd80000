"""Device-speed probe: one car Jacobian (armature, 6 columns, 32 windows) and one prediction, timed
after their compile, in one process. Prints one JSON line per stage (flushes, so partial output
survives a timeout). Usage: python probe.py LOG TAG"""
import json, os, sys, time, glob, ctypes, platform
t00 = time.time()
tag = sys.argv[2]
def say(**k):
    print(json.dumps({"tag": tag, "t": round(time.time() - t00, 2), **k}), flush=True)
import numpy as np, scipy
info = {"affinity": len(os.sched_getaffinity(0)), "cpu_count": os.cpu_count(), "py": platform.python_version(),
        "numpy": np.__version__, "XLA_FLAGS": os.environ.get("XLA_FLAGS"), "PJRT_NPROC": os.environ.get("PJRT_NPROC")}
for mod in (np, scipy):
    for lib in glob.glob(os.path.dirname(mod.__file__) + "*.libs/*blas*.so*") + glob.glob(os.path.dirname(mod.__file__) + ".libs/*blas*.so*"):
        L = ctypes.CDLL(lib)
        for name in ("scipy_openblas_get_num_threads64_", "openblas_get_num_threads64_", "openblas_get_num_threads", "scipy_openblas_get_num_threads"):
            if hasattr(L, name):
                info["blas:" + os.path.basename(lib)] = getattr(L, name)(); break
import jax, mujoco
jax.config.update("jax_enable_x64", True)
from ddc.gap.logs import load_log
from ddc.gap.dataset import build_dataset
from ddc.gap.effects import build_layout
from ddc.gap.simulate import Plant
from ddc.gap.diagnose import _free_idx
info.update(jax=jax.__version__, jaxlib=__import__("jaxlib").__version__, backend=jax.default_backend(),
            XLA_FLAGS_after=os.environ.get("XLA_FLAGS"), PJRT_NPROC_after=os.environ.get("PJRT_NPROC"))
say(stage="info", **info)
m = mujoco.MjModel.from_xml_path("assets/rc_car.xml")
L = [load_log(sys.argv[1], m, mapping=json.load(open(sys.argv[1].replace("log.npz", "case.json"))).get("mapping") or None)]
ds = build_dataset(m, L, window_s=0.3)
one = {"tau": np.ones(m.nv), "vel": np.ones(m.nv), "Mdiag": np.ones(m.nv), "fmax": np.ones(m.nu), "dt": ds.dt,
       "contacts": True, "events": []}
lay = build_layout(m, one, sorted({j for lg in L for j in lg.joints}))
pl = Plant(m, lay, ds.dt, ds.W, ds.out_qpos, ds.out_qvel, jac_cols=2)
w = ds.windows(np.linspace(0, ds.n_windows - 1, 32).round().astype(int), pl.Ph, Hb=pl.Hb)
idx = _free_idx(lay, "armature")[:8]
p = len(idx)
width = lay.hi[idx] - lay.lo[idx]
a = lay.neutral.copy(); a[idx] = lay.lo[idx]
C = np.zeros((lay.P, p)); C[idx, np.arange(p)] = width
s = np.clip((lay.neutral[idx] - lay.lo[idx]) / width, 0, 1)
th = a + C @ s
t = time.time(); pl.predict(th, w); say(stage="predict_first", s=round(time.time() - t, 3))
for i in range(3):
    t = time.time(); pl.predict(th, w); say(stage="predict", s=round(time.time() - t, 3))
t = time.time(); pl.residual_jac(a, C, s, w, ds.sig); say(stage="jac_first", s=round(time.time() - t, 3), p=p)
for i in range(2):
    t = time.time(); pl.residual_jac(a, C, s, w, ds.sig); say(stage="jac", s=round(time.time() - t, 3))
say(stage="done")
