"""Backlash fits from other starts, on one benchmark case, with a restricted library (backlash, armature), no
black box, one fit worker. Modes: grid (the default starts: a control), truth (the neutral point and the
true gap on the true joint only: reads the labels, a diagnostic, never a method), oneact (the default starts
plus each actuator's gap alone on the grid 0.05/0.15/0.3/0.5 of its box, the others closed, at both rotor
settings: reads no labels).
Usage: python probe_true_and_one_actuator_starts.py SEED_ROOT CASE_ID MODE [REFINE_STARTS]  (one JSON line)"""
import json, sys, time
import numpy as np
from pathlib import Path
from ddc import gap
import importlib
D = importlib.import_module("ddc.gap.diagnose")
from ddc.gap.benchmark import resolve_asset_path
root, cid, mode = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
case = json.load(open(root / 'cases' / cid / 'case.json'))
truth = json.load(open(root / 'labels.json'))[cid]['effects'][0]
model = resolve_asset_path(case['model'])
logs = [gap.load_log(str(root / 'cases' / cid / p), model=model, mapping=case.get('mapping') or None) for p in case['logs']]
real = D.initial_points
seen = {}
def patched(lay, eff, idx, scales):
    pts = real(lay, eff, idx, scales)
    if eff != 'backlash' or mode == 'grid':
        return pts
    if mode.startswith('oneact'):
        n = len(idx) // 2
        extra = []
        for a in range(n):  # one actuator's gap on a grid, the others closed (the truth is never read)
            for f in (0.05, 0.15, 0.3, 0.5):
                for fj in (None, 0.5):
                    s = pts[0].copy()
                    s[:n] = 0.0
                    s[a] = f
                    if fj is not None:
                        s[n:] = fj
                    extra.append(s)
        seen['n_starts'] = len(pts) + len(extra)
        return pts + extra
    lo, hi = lay.lo[idx], lay.hi[idx]
    names = [lay.names[i] for i in idx]
    th = np.array([lay.neutral[i] for i in idx], float)
    for k, n in enumerate(names):
        if n == f"backlash[{truth['joint']}.gap]":
            th[k] = truth['gap']
    s = np.clip((th - lo) / np.maximum(hi - lo, 1e-300), 0, 1)
    n = len(idx) // 2
    out = []
    for fj in (None, 0.5):  # the grid's two rotor settings, the gap at its true value on the true joint only
        s2 = s.copy()
        if fj is not None:
            s2[n:] = fj
        out.append(s2)
    seen['names'], seen['starts'] = names, [list(x) for x in out]
    return [pts[0]] + out
D.initial_points = patched
t = time.time()
d = gap.diagnose(model, logs, gap.DiagnoseConfig(progress=False, effects=('backlash', 'armature'), blackbox=False, fit_workers=1, refine_starts=int(sys.argv[4]) if len(sys.argv) > 4 else 3))
r = [x for x in d.data['ranking'] if x['effect'] == 'backlash'][0]
a = [x for x in d.data['ranking'] if x['effect'] == 'armature'][0]
print(json.dumps({'mode': mode, 'time_s': round(time.time() - t), 'best': d.data['best_effect'], 'starts': seen,
                  'params': r['params'], 'shrink': r['shrink'], 'train_cost': r['fit']['train_cost'],
                  'train_cost_start': r['fit']['train_cost_start'], 'armature_shrink': a['shrink'],
                  'armature_train_cost': a['fit']['train_cost']}))
