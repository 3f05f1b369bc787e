import json, sys
from statistics import mean
def load(p, seeds=None):
    d = json.load(open(p))
    rs = [r for r in d['runs'] if seeds is None or r['seed'] in seeds]
    return d, rs
places = ['suiteA', 'suiteB', 'suiteC', 'suiteD', 'testing']
def row(name, rs, base=None):
    conv = [r for r in rs if r['converged']]
    lt = mean(r['learning_time_min'] for r in conv) if conv else None
    cells = []
    for p in places:
        v = [r['held_out'][p] for r in rs]
        cells.append(f"{mean(v):.1f} ({max(v):.1f})")
    lp = [r.get('local_problems') for r in rs if r.get('local_problems') is not None]
    bw = ''
    if base:
        b = {r['seed']: r for r in base}
        parts = []
        for p in places:
            better = sum(r['held_out'][p] < b[r['seed']]['held_out'][p] for r in rs if r['seed'] in b)
            worse = sum(r['held_out'][p] > b[r['seed']]['held_out'][p] for r in rs if r['seed'] in b)
            parts.append(f"{better}/{worse}")
        bw = '; '.join(parts)
    print(f"| {name} | {len(conv)}/{len(rs)} | {lt if lt is None else round(lt,1)} | {round(mean(lp),1) if lp else '-'} | " + " | ".join(cells) + f" | {bw} |")
    for r in rs:
        print("   ", r['seed'], r['converged'], None if r['learning_time_min'] is None else round(r['learning_time_min'],1), r.get('local_problems'), " ".join(f"{r['held_out'][p]:.1f}" for p in places))
base_d, base = load('s750/corners.json', set(range(750, 760)))
row('ga_rl_rooms 750-759', base)
for p in sys.argv[1:]:
    d, rs = load(p)
    row(p, rs, base)
