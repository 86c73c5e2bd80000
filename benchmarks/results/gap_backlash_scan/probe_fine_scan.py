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
    if name != 'backlash' or 'done' in out:
        return real_fit(plant, layout, name, effects, idx, w, sig, cfg, **kw)
    out['done'] = 1
    idx = np.asarray(idx, int); base = layout.neutral.copy(); p = len(idx); n = p // 2
    width = layout.hi[idx] - layout.lo[idx]
    neu = np.clip((base[idx]-layout.lo[idx])/width, 0, 1)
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
    raise SystemExit
F.fit_candidate = patched
D.fit_candidate = patched
gap.diagnose(model, logs, gap.DiagnoseConfig(progress=False, effects=('backlash',), blackbox=False, fit_workers=1, stability_alpha=0))
