"""Backlash gap landscape on one case: cost along each gap at a fixed rotor, jacfwd column vs central differences."""
import json, sys, time, importlib
import numpy as np
from pathlib import Path
from ddc import gap
from ddc.gap.benchmark import resolve_asset_path
F = importlib.import_module("ddc.gap.fit")
D = importlib.import_module("ddc.gap.diagnose")
root, cid = Path(sys.argv[1]), sys.argv[2]
case = json.load(open(root / 'cases' / cid / 'case.json'))
model = resolve_asset_path(case['model'])
logs = [gap.load_log(str(root / 'cases' / cid / p), model=model, mapping=case.get('mapping') or None) for p in case['logs']]
real_fit = F.fit_candidate
out = {}
def patched(plant, layout, name, effects, idx, w, sig, cfg, **kw):
    fr = real_fit(plant, layout, name, effects, idx, w, sig, cfg, **kw)
    if name != 'backlash' or 'done' in out:
        return fr
    out['done'] = 1
    idx = np.asarray(idx, int); base = layout.neutral.copy(); p = len(idx); n = p // 2
    names = [layout.names[i] for i in idx]
    width = layout.hi[idx] - layout.lo[idx]
    print('names', names, 'lo', layout.lo[idx], 'hi', layout.hi[idx], 'fit s', fr.s, 'theta', fr.theta[idx], 'cost', fr.cost, flush=True)
    def cost(s):
        r = F._residuals(plant, F._to_theta(layout, idx, base, s), w, sig); return float(np.sum(r*r))
    neu = np.clip((base[idx]-layout.lo[idx])/width, 0, 1)
    a_vec = base.copy(); a_vec[idx] = layout.lo[idx]
    Cmat = np.zeros((layout.P, p)); Cmat[idx, np.arange(p)] = width
    for rot in (None, 0.5):
        for j in range(n):
            grid = np.linspace(0, 0.6, 31)
            cs = []
            for g in grid:
                s = neu.copy()
                if rot is not None: s[n:] = rot
                s[j] = g
                cs.append(cost(s))
            print('rot', rot, 'gap', names[j], ' '.join(f'{g:.2f}:{c:.3f}' for g, c in zip(grid, cs)), flush=True)
    # derivative at a few points on the joint of lowest cost
    for rot in (None, 0.5):
      for j in range(n):
        for g in (0.1, 0.2, 0.3):
            s = neu.copy()
            if rot is not None: s[n:] = rot
            s[j] = g
            r, J = plant.residual_jac(a_vec, Cmat, s, w, sig)
            r = np.asarray(r).reshape(-1); J = np.asarray(J).reshape(r.size, p)
            gj = 2 * J[:, j] @ r
            fds = []
            for h in (0.002, 0.01, 0.02, 0.05):
                sp, sm = s.copy(), s.copy(); sp[j] += h; sm[j] -= h
                fds.append((cost(sp) - cost(sm)) / (2*h))
            print(f'rot {rot} {names[j]} s={g}: jacfwd dc/ds={gj:.3f}  fd(h=.002,.01,.02,.05)=' + ' '.join(f'{x:.3f}' for x in fds), flush=True)
    return fr
F.fit_candidate = patched
D.fit_candidate = patched
t = time.time()
d = gap.diagnose(model, logs, gap.DiagnoseConfig(progress=False, effects=('backlash',), blackbox=False, fit_workers=1, stability_alpha=0))
print('time', time.time() - t)
