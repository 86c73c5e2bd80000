import json, os, sys, tarfile
G = '/work/main/.gapruns'
L = json.load(open(f'{G}/spot53/seed53/labels.json'))
runs = {'nc': ['spot53nc'], 'ss2': ['spot53ss2', 'spot53ss2b', 'spot53ss2c', 'spot53ss2d', 'spot53ss2e']}
def info(root, cid):
    p = f'{G}/{root}/seed53/cases/{cid}/diagnosis/diagnosis.json'
    if not os.path.exists(p) or not os.path.exists(f'{G}/{root}/seed53/predictions/{cid}.json'): return None
    d = json.load(open(p)); hf = d['how_far']; o = d['where']['numerics']['over_noise_floor']
    best = d['ranking'][0] if d['ranking'] else {}
    dl = [r for r in d['ranking'] if r['effect'] == 'actuator_delay' and 'params' in r]
    return {'answer': d['best_effect'], 'gap': hf['gap_before'] / hf['noise_floor'], 'num_mean': sum(o.values()) / len(o),
            'num_max': max(o.values()), 'time': d['timing']['total_s'], 'shrink': best.get('shrink'),
            'rr': best.get('residual_ratio'), 'delay_ms': dl[0]['params']['actuator_delay[all]'] * 1e3 if dl else None,
            'reason': d['decision']['reason']}
rows = []
for cid in sorted(L):
    lab = L[cid]; truth = ' + '.join(e['name'] for e in lab['effects']) or 'none'
    base = info('spot53', cid)
    alt = {}
    for k, roots in runs.items():
        for r in roots:
            x = info(r, cid)
            if x: alt[k] = (r, x)
    if alt: rows.append((cid, lab, truth, base, alt))
out = []
out.append('| case | kind | truth | default: answer (gap, step error mean/max, time) | numerics_correct | sim_substeps=2 |')
out.append('| --- | --- | --- | --- | --- | --- |')
def cell(x, delay=False):
    if x is None: return 'not run'
    s = f"{x['answer']} ({x['gap']:.1f} floors; {x['num_mean']:.2f}/{x['num_max']:.1f}; {x['time']:.0f} s)"
    if delay and x['delay_ms'] is not None: s += f"; delay fit {x['delay_ms']:.2f} ms"
    return s
for cid, lab, truth, base, alt in rows:
    t = truth
    for e in lab['effects']:
        if e['name'] == 'actuator_delay': t = t.replace('actuator_delay', f"actuator_delay ({e['delay_s']*1e3:.1f} ms)")
    dl = 'actuator_delay' in truth
    out.append(f"| {cid} | {lab['kind']} | {t} | {cell(base, dl)} | {cell(alt['nc'][1], dl) if 'nc' in alt else 'not run'} | {cell(alt['ss2'][1], dl) if 'ss2' in alt else 'not run'} |")
print('\n'.join(out))
if len(sys.argv) > 1:
    dst = sys.argv[1]
    with tarfile.open(dst, 'w:gz') as tf:
        for cid, lab, truth, base, alt in rows:
            for k, (r, x) in alt.items():
                for f in ('diagnosis.json', 'heldout_errors.npz'):
                    p = f'{G}/{r}/seed53/cases/{cid}/diagnosis/{f}'
                    if os.path.exists(p): tf.add(p, arcname=f'{k}/{cid}/{f}')
                tf.add(f'{G}/{r}/seed53/predictions/{cid}.json', arcname=f'{k}/{cid}/prediction.json')
