"""Backlash gap landscape on one case, from the training windows of its diagnosis (backlash alone, no black box).
Usage: python probe_landscape.py SEED_ROOT CASE_ID [coarse|fine]
  coarse (default): cost along each gap at the neutral and a mid rotor, and the jacfwd derivative of the cost
    against central differences of several widths (landscape_arm-35-005.txt);
  fine: joint2's gap from 0.22 to 0.355 of its box at rotors 0.4, 0.5 and 0.6, with the three windows that
    carry the most cost (fine_arm-35-005.txt)."""
import json, sys, time, importlib
import numpy as np
from pathlib import Path
from ddc import gap
from ddc.gap.benchmark import resolve_asset_path
F = importlib.import_module("ddc.gap.fit")
D = importlib.import_module("ddc.gap.diagnose")
root, cid = Path(sys.argv[1]), sys.argv[2]
mode = sys.argv[3] if len(sys.argv) > 3 else 'coarse'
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
    neu = np.clip((base[idx]-layout.lo[idx])/width, 0, 1)
    if mode == 'fine':
        print('neutral s', neu, 'n windows', w.n, flush=True)
        def percost(s):
            r = F._residuals(plant, F._to_theta(layout, idx, base, s), w, sig); return (r*r).sum(axis=(1,2))
        t=time.time()
        for rot in (0.4, 0.5, 0.6):
            rows = []
            for g in np.arange(0.22, 0.36, 0.005):
                s = neu.copy(); s[n:] = rot; s[1] = g
                pc = percost(s)
                top = np.argsort(-pc)[:3]
                rows.append(f'{g:.3f}:{pc.sum():.2f}[' + ','.join(f'{i}:{pc[i]:.1f}' for i in top) + ']')
            print('rot', rot, ' '.join(rows), flush=True)
        print('eval time per cost', (time.time()-t)/84, flush=True)
        return fr
    def cost(s):
        r = F._residuals(plant, F._to_theta(layout, idx, base, s), w, sig); return float(np.sum(r*r))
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
