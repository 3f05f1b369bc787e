"""Every speed and memory figure of torch_garl in one table.

    python benchmarks/all.py [--quick]

Rows: env throughput at B = 1, 20, 256 (and the per-ray pymunk reference), state mapping, policy
inference, the command line's quick answers (``cli_startup.py``: --version, --help, config show, an
argument error; target <= 1 s each), and for each learner one full run from its default config (seed 0): robot-steps/s, wall
seconds, real-time factor (simulated seconds per wall second) and the peak memory of the process
that ran it. Learners run one at a time, each in its own process, on one torch thread.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
HERE = os.path.dirname(os.path.abspath(__file__))

LEARNER_SNIPPET = r"""
import json, resource, sys, time, torch
torch.set_num_threads(1)
from torch_garl.config import RunConfig, load_config
from torch_garl.learners.train import train
cfg = load_config(RunConfig, sys.argv[1], sys.argv[3:])
t = time.perf_counter()
s = train(cfg, sys.argv[2])
s["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(s))
"""


def learner_row(config: str, overrides: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, "-c", LEARNER_SNIPPET, config, os.path.join(tmp, "run"), *overrides],
                             capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="shorter learner budgets (20,000 steps)")
    parser.add_argument("--learners", nargs="+", default=["ttd", "ga_rl", "ga_rl_advice1", "ga_rl_advice2", "dqn"])
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    sys.path.insert(0, HERE)
    import cli_startup
    import env_throughput
    import policy_inference
    import som_speed  # noqa: F401  (its figures are printed by its own script)

    rows = []
    print(f"# torch_garl benchmarks: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"torch {torch.__version__}", flush=True)
    env_rows = env_throughput.measure(["training"], [1, 20, 256], profile="noisy", repeats=3)
    for r in env_rows:
        rows.append((f"env rollout, B = {r['B']} (robot-steps/s)", f"{r['env']:,.0f}",
                     f"{r['env'] / r['ref']:.1f}x the per-ray reference ({r['ref']:,.0f})"))
    inf = policy_inference.measure()
    rows.append(("policy inference, one sonar vector", f"{inf['single_us']:.0f} us", "target <= 100 us"))
    rows.append(("policy inference, batches of 1024", f"{inf['batched']:,.0f} vectors/s", "target >= 100,000"))
    for r in cli_startup.measure(repeats=3):
        if r["target_s"] is not None:
            rows.append((r["name"], f"{r['median_s']:.2f} s wall (median of 3)", f"target <= {r['target_s']:g} s"))
    budget = ["convergence.max_steps=20000"] if args.quick else []
    for name in args.learners:
        t = time.perf_counter()
        s = learner_row(name, budget)
        wall = s["wall_s"]
        state = f"converged at {s['learning_time_min']:.1f} min" if s["converged"] else "not converged"
        rows.append((f"{name}: full run, seed 0", f"{wall:.1f} s wall, {s['steps']} steps ({state})",
                     f"{s['steps_per_s']:,.0f} robot-steps/s, real-time factor {s['steps'] * 0.3 / wall:,.0f}x, "
                     f"peak RSS {s['peak_rss_mb']:.0f} MB"))
        print(f"  {name}: {time.perf_counter() - t:.0f} s", file=sys.stderr, flush=True)
    width = max(len(r[0]) for r in rows)
    print("\n| measure | value | notes |\n|---|---|---|")
    for a, b, c in rows:
        print(f"| {a:<{width}} | {b} | {c} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
