import json, glob, sys
from statistics import mean
# TTD members: t750 (750-759 single runs), tNNN committees' members; GA + RL: s750 (750-779) and gc700 (700-709)
ttd = {r['seed']: r for r in json.load(open('t750/corners.json'))['runs']}
for f in glob.glob('t1[0-9][0-9]/runs/trained/*/members/seed-*/summary.json'):
    s = json.load(open(f))
    if not s.get('stopped'):
        ttd[s['seed']] = s
garl = {r['seed']: r for r in json.load(open('s750/corners.json'))['runs']}
garl.update({r['seed']: r for r in json.load(open('/work/main/docs/studies/issue-30-2026-12-24/trainset_val.json'))['runs']})  # 700-709
for f in glob.glob('c156/runs/trained/*/members/seed-*/summary.json'):  # 780-789
    s = json.load(open(f))
    garl[s['seed']] = s
seeds = sorted(s for s in ttd if s in garl)
print('seeds', seeds[0], '..', seeds[-1], len(seeds))
ct = [ttd[s]['minutes'] for s in seeds if ttd[s]['converged']]
cg = [garl[s]['minutes'] for s in seeds if garl[s]['converged']]
print(f"TTD {len(ct)}/{len(seeds)} {mean(ct):.1f}; GA+RL {len(cg)}/{len(seeds)} {mean(cg):.1f}; TTD/GA+RL {mean(ct)/mean(cg):.2f}")
at = mean(ttd[s]['minutes'] for s in seeds); ag = mean(garl[s]['minutes'] for s in seeds)
print(f"budget counted: TTD {at:.1f} GA+RL {ag:.1f} ratio {at/ag:.2f}")
faster = sum(ttd[s]['minutes'] < garl[s]['minutes'] for s in seeds)
print('TTD less robot time on', faster, 'of', len(seeds))
for s in seeds:
    print(s, ttd[s]['converged'], round(ttd[s]['minutes'], 1), garl[s]['converged'], round(garl[s]['minutes'], 1))
