import json, sys, glob, os
from pathlib import Path
d = Path(sys.argv[1])
places = ["suiteA", "suiteB", "suiteC", "suiteD", "corners", "testing"]
rows = {}
for c in sorted(d.glob("c*")):
    r = {}
    for p in places:
        f = c / ("eval_testing_5min.json" if p == "testing" else f"eval_worlds_{p}.json")
        if f.exists():
            j = json.loads(f.read_text())
            r[p] = j["failures_per_10min"] if p == "testing" else j["overall"]["failures_per_10min"]
    rows[c.name] = r
    print(c.name, " ".join(f"{p}={r[p]:.2f}" for p in places if p in r))
for p in places:
    v = [r[p] for r in rows.values() if p in r]
    if v:
        print(f"{p} mean {sum(v)/len(v):.2f} worst {max(v):.2f} n={len(v)}")
