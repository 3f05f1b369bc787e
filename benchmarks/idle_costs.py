"""What a batch's ended runs cost the runs still going: a tick of a TTD batch of P robots with k of them
going, against a step of one run alone (issue 31, items 1 and 4).

    python benchmarks/idle_costs.py [--steps 2000] [--sizes 8 32] [--repeats 3]

A batch lasts as long as its longest run, and most of a study's batch is its last runs going on beside
the robots of the runs that have ended (idle: out of the pymunk space, no sonar, no draws). So the most a
batch can gain over the runs one after another is (Σ steps ÷ the longest run's steps) × (a step alone ÷
a tick with one robot going): the second factor is what this script measures.

``configs/ttd.yaml``, seeds 1000 ..: one ``TTDLearner`` stepping alone (``TTDLearner.step``), and a
``TTDBatch`` of P members (``batch.step``) in which all but k runs have ended (their robots idle, as
``RunBatch._end`` leaves them) for k = 1, P/2 and P. Each after 200 steps to warm up; CPU seconds of this
process (steadier than wall time on a loaded machine), best of ``--repeats``, one torch thread. Prints
µs a tick, µs per going robot's step, and the tick ÷ a step alone.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from dataclasses import replace

import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from torch_garl.config import RunConfig, load_config  # noqa: E402
from torch_garl.learners.batch import BatchMember, TTDBatch, set_robot_idle  # noqa: E402
from torch_garl.learners.ttd import TTDLearner  # noqa: E402

WARM_UP = 200
FIRST_SEED = 1000


def alone(cfg: RunConfig, steps: int) -> float:
    """CPU seconds a step of one TTD run alone."""
    run = TTDLearner(replace(cfg, seed=FIRST_SEED))
    for _ in range(WARM_UP):
        run.step()
    t = time.process_time()
    for _ in range(steps):
        run.step()
    return (time.process_time() - t) / steps


def batch(cfg: RunConfig, steps: int, size: int, going: int) -> float:
    """CPU seconds a tick of a TTD batch of ``size`` runs of which ``going`` go on (the others ended, their
    robots idle, as a run that ends leaves its robot)."""
    b = TTDBatch([BatchMember(replace(cfg, seed=FIRST_SEED + i)) for i in range(size)])
    for i in range(going, size):
        b.running[i] = False
        set_robot_idle(b.env.base_env, i, True)
    t0 = time.perf_counter()
    for _ in range(WARM_UP):
        b.step(t0)
    t = time.process_time()
    for _ in range(steps):
        b.step(t0)
    return (time.process_time() - t) / steps


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 32])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    cfg = load_config(RunConfig, "ttd")
    one = min(alone(cfg, args.steps) for _ in range(args.repeats))
    print(f"# configs/ttd.yaml, {args.steps} steps, best of {args.repeats}, CPU time; {platform.machine()}, "
          f"Python {platform.python_version()}, torch {torch.__version__}, load average {os.getloadavg()[0]:.1f}")
    print("| run(s) | robots going | µs a tick | µs per going robot's step | ÷ a step alone |")
    print("|---|---|---|---|---|")
    print(f"| one run alone | 1 | {one * 1e6:,.0f} | {one * 1e6:,.0f} | 1.00 |")
    for size in args.sizes:
        for going in sorted({1, max(1, size // 2), size}):
            s = min(batch(cfg, args.steps, size, going) for _ in range(args.repeats))
            print(f"| a batch of {size} | {going} | {s * 1e6:,.0f} | {s / going * 1e6:,.0f} | {s / one:.2f} |",
                  flush=True)


if __name__ == "__main__":
    main()
