import json, os, sys, tarfile
G = '/work/main/.gapruns'
cases = [('rc_car-52-018', 'car52', 'car52ssA', 52), ('rc_car-52-003', 'car52', 'car52ssA', 52),
         ('rc_car-51-014', 'car51', 'car51ssB', 51), ('rc_car-52-001', 'car52', 'car52ssC', 52)]
def info(root, seed, cid):
    p = f'{G}/{root}/seed{seed}/cases/{cid}/diagnosis/diagnosis.json'
    if not os.path.exists(p) or not os.path.exists(f'{G}/{root}/seed{seed}/predictions/{cid}.json'): return None
    d = json.load(open(p)); hf = d['how_far']; o = d['where']['numerics']['over_noise_floor']
    return d['best_effect'], hf['gap_before'] / hf['noise_floor'], sum(o.values()) / len(o), max(o.values()), d['ranking'][0].get('shrink')
out = ['| case | kind | truth | default: answer (gap; step error mean/max, floors) | sim_substeps=2 |', '| --- | --- | --- | --- | --- |']
tf = tarfile.open(sys.argv[1], 'w:gz') if len(sys.argv) > 1 else None
for cid, base, alt, seed in cases:
    L = json.load(open(f'{G}/{base}/seed{seed}/labels.json'))[cid]
    truth = ' + '.join(e['name'] for e in L['effects']) or 'none'
    c = []
    for r in (base, alt):
        x = info(r, seed, cid)
        c.append('not finished' if x is None else f"{x[0]} ({x[1]:.1f} floors; {x[2]:.2f}/{x[3]:.1f})")
    out.append(f"| {cid} | {L['kind']} | {truth} | {c[0]} | {c[1]} |")
    if tf and info(alt, seed, cid):
        for f in ('diagnosis.json', 'heldout_errors.npz'):
            tf.add(f'{G}/{alt}/seed{seed}/cases/{cid}/diagnosis/{f}', arcname=f'ss2/{cid}/{f}')
        tf.add(f'{G}/{alt}/seed{seed}/predictions/{cid}.json', arcname=f'ss2/{cid}/prediction.json')
if tf: tf.close()
print('\n'.join(out))
