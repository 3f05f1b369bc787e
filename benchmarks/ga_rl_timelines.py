"""How many env steps a GA + RL batch takes against the fewest any schedule of its runs could take (issue 31).

    python benchmarks/ga_rl_timelines.py [--config ga_rl] [--seeds 8] [--steps 100000]

A GA + RL run alone is a timeline of env steps: one for each greedy step (B = 1) and, for each
generation, the steps of its rollout (``ga.population`` robots, until all have failed or
``ga.solve_steps``). A batch of its seeds (``GARLBatch``) steps the greedy robots of every greedy run
together in one env, and the generations of the runs in a GA phase together in another, one round
after another while the greedy runs wait. So it takes its greedy ticks plus each round's longest
rollout. No schedule of these runs, not even one env that steps every run's greedy robot and
generation in the same tick with rounds never waited for, can take fewer env steps than the longest
run's timeline.

Runs every seed alone (``train``), counting each run's greedy steps and each generation's rollout
steps, then the same seeds as one batch (``train_batch``), counting its greedy ticks and its rounds'
rollout steps, and checks that each seed's batched run took the steps it took alone. Prints a table
of the runs and the three totals: the runs' env steps one after another (the sequential path), the
batch's, and the longest timeline (the floor of any schedule). Wall seconds of both halves too.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import torch  # noqa: E402

import torch_garl.rules.ga_collector as ga_collector  # noqa: E402
from torch_garl.config import RunConfig, load_config  # noqa: E402
from torch_garl.learners import garl_batch  # noqa: E402
from torch_garl.learners.train import train, train_batch  # noqa: E402

ROLLOUTS: list[list[int]] = []  # the steps of each group of each rollout since the last clear


def _counting(rollout):
    def counted(env, policy, td, max_steps, group):
        out = rollout(env, policy, td, max_steps, group)
        ROLLOUTS.append([int(t.shape[-1]) for t in out])
        return out
    return counted


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="ga_rl")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--steps", type=int, default=None, help="convergence.max_steps (default: the config's)")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    out = args.out or Path(tempfile.mkdtemp(prefix="ga_rl_timelines-"))
    overrides = [] if args.steps is None else [f"convergence.max_steps={args.steps}"]
    cfgs = [load_config(RunConfig, args.config, [f"seed={s}", *overrides]) for s in range(args.seeds)]
    ga_collector.rollout_groups_until_all_done = _counting(ga_collector.rollout_groups_until_all_done)

    rows, alone = [], {}
    t = time.perf_counter()
    for cfg in cfgs:
        ROLLOUTS.clear()
        s = train(cfg, out / "alone" / f"{args.config}-{cfg.seed}")
        greedy, generation = s["steps"] - s["ga_steps"], sum(r[0] for r in ROLLOUTS)
        alone[cfg.seed] = s["steps"]
        rows.append((cfg.seed, s["steps"], greedy, s["ga_steps"], len(ROLLOUTS), generation, greedy + generation))
    wall_alone = time.perf_counter() - t

    greedy_ticks = [0]
    step = garl_batch.GARLBatch._greedy_step

    def counted_greedy(self, *a):
        greedy_ticks[0] += 1
        return step(self, *a)

    garl_batch.GARLBatch._greedy_step = counted_greedy
    ROLLOUTS.clear()
    t = time.perf_counter()
    summaries = train_batch(cfgs, [out / "batch" / f"{args.config}-{cfg.seed}" for cfg in cfgs])
    wall_batch = time.perf_counter() - t
    rounds = sum(max(r) for r in ROLLOUTS)  # a round steps until its longest group is done
    same = all(s["steps"] == alone[cfg.seed] for s, cfg in zip(summaries, cfgs))

    print(f"# {args.config}, seeds 0-{args.seeds - 1}, {'the config' if args.steps is None else f'{args.steps:,}'}"
          f" steps; {platform.machine()}, Python {platform.python_version()}, torch {torch.__version__}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print("| seed | steps | greedy steps | chromosome steps | generations (rollouts) | generation env steps "
          "| timeline (env steps alone) |")
    print("|---|---|---|---|---|---|---|")
    for seed, steps, greedy, ga_steps, n, generation, timeline in rows:
        print(f"| {seed} | {steps:,} | {greedy:,} | {ga_steps:,} | {n} | {generation:,} | {timeline:,} |")
    total, longest = sum(r[-1] for r in rows), max(r[-1] for r in rows)
    batch = greedy_ticks[0] + rounds
    print(f"\n| env steps | count | ÷ the longest timeline | wall s |\n|---|---|---|---|\n"
          f"| the runs one after another (the sequential path) | {total:,} | {total / longest:.2f} | {wall_alone:.1f} |\n"
          f"| the batch: {greedy_ticks[0]:,} greedy ticks + {rounds:,} steps of {len(ROLLOUTS)} rounds | {batch:,} "
          f"| {batch / longest:.2f} | {wall_batch:.1f} |\n"
          f"| the longest run's timeline (the floor of any schedule) | {longest:,} | 1.00 | |")
    print(f"\nevery batched run took its steps alone: {'yes' if same else 'NO'}")
    (out / "timelines.json").write_text(json.dumps({"rows": rows, "greedy_ticks": greedy_ticks[0], "rounds": ROLLOUTS}))
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
