"""Backlash fit on one case, restricted library (backlash, armature), no black box: scan on/off."""
import json, sys, time, importlib
import numpy as np
from pathlib import Path
from ddc import gap
from ddc.gap.benchmark import resolve_asset_path
root, cid, scan = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
case = json.load(open(root / 'cases' / cid / 'case.json'))
truth = json.load(open(root / 'labels.json'))[cid]['effects'][0]
model = resolve_asset_path(case['model'])
logs = [gap.load_log(str(root / 'cases' / cid / p), model=model, mapping=case.get('mapping') or None) for p in case['logs']]
t = time.time()
d = gap.diagnose(model, logs, gap.DiagnoseConfig(progress=False, effects=('backlash', 'armature'), blackbox=False, fit_workers=1, backlash_scan=scan))
r = [x for x in d.data['ranking'] if x['effect'] == 'backlash'][0]
print(json.dumps({'case': cid, 'scan': scan, 'truth': truth, 'time_s': round(time.time() - t), 'best': d.data['best_effect'],
                  'params': r['params'], 'shrink': r['shrink'], 'train_cost': r['fit']['train_cost']}))
