import json, os
from statistics import mean
P = ['suiteA', 'suiteB', 'suiteC', 'suiteD', 'testing']
garl = {140: (1209.2, [0, 0, 0.11, 2.0, 0]), 141: (1695.8, [0, 0, 0, 0, 0]), 150: (1331.3, [0] * 5),
        151: (1569.6, [0] * 5), 152: (1508.4, [0, 0, 0.56, 0.27, 0]), 153: (1567.8, [0, 0.35, 1.56, 0.27, 0]),
        154: (1673.8, [0] * 5), 155: (1405.4, [0] * 5), 156: (1544.5, [0, 0, 0.11, 0, 0]), 157: (1138.0, [0, 0, 0.11, 0, 0])}
ttd = {150: (1808.0, [0.0, 0.12, 3.78, 0.13, 0.5], 2.05), 151: (1876.6, [0.0] * 5, 0.90)}  # ttd750_committees.txt
for f in ('t140', 't152', 't154', 't156'):
    p = f'{f}/corners.json'
    if not os.path.exists(p):
        continue
    for r in json.load(open(p))['runs']:
        ttd[r['seed']] = (r['minutes'], [r['held_out'][k] for k in P], mean(v['failures_per_10min'] for v in r['per_angle'].values()))
print('| committee seed (members) | TTD: robot minutes (members\' sum) | GA + RL: robot minutes | TTD: suite A | B | C | D | testing world | kites (mean of ten) | GA + RL: A / B / C / D / testing |')
print('|---|---|---|---|---|---|---|---|---|---|')
for s in sorted(ttd):
    m, h, k = ttd[s]
    g = garl[s]
    print(f"| {s} ({5*s}–{5*s+4}) | {m:,.1f} | {g[0]:,.1f} | " + " | ".join(f"{x + 1e-9:.2f}" for x in h) + f" | {k:.2f} | " + " / ".join(f"{x:.2f}" for x in g[1]) + " |")
n = len(ttd)
print(f"| **the {n}: mean (worst)** | {mean(v[0] for v in ttd.values()):,.1f} | {mean(garl[s][0] for s in ttd):,.1f} | " +
      " | ".join(f"**{mean(v[1][i] for v in ttd.values()) + 1e-9:.2f} ({max(v[1][i] for v in ttd.values()):.2f})**" for i in range(5)) +
      f" | {mean(v[2] for v in ttd.values()):.2f} | " + " / ".join(f"{mean(garl[s][1][i] for s in ttd) + 1e-9:.2f} ({max(garl[s][1][i] for s in ttd):.2f})" for i in range(5)) + " |")
print('ratio of robot minutes TTD / GA + RL:', round(mean(v[0] for v in ttd.values()) / mean(garl[s][0] for s in ttd), 2))
