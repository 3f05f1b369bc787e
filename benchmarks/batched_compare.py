"""A config's seeds as one batch against one seed after another (issue 31, items 1-2), side by side:
TTD, GA + RL and DQN.

    python benchmarks/batched_compare.py [--configs ttd ga_rl] [--seeds 8] [--steps 4000] [--out DIR] [override ...]

For each config, runs ``torch-garl compare --configs CONFIG --seeds N --workers 1 convergence.max_steps=STEPS``
twice in this process, ``--sequential`` first and then batched (``--batch`` N), each into its own folder
under ``--out`` (a temporary one by default), then checks every seed's two runs file by file with
``same_runs.py`` (tensors ``torch.equal``, summaries equal but for wall time). Prints a table: the wall
time of each and their ratio, the same in CPU seconds of this process (steadier than wall time on a
loaded machine: both run in this process, one worker), how many runs are identical, and (GA + RL) the
share of the runs' steps taken greedy, the steps a batch steps in its env of P robots (the rest are
chromosome steps, of the generations that runs in a GA phase evaluate together or, with no other run
to join, alone). Beside the wall-time ratio, its bound: the sequential runs' own wall seconds summed
over the longest one's (``batch_bound.py``; no batch lasts less than its longest run alone). Exits 1
if any run differs.
"""

from __future__ import annotations

import argparse
import json
import os
import runpy
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from torch_garl.experiments.compare import compare  # noqa: E402

compare_run = runpy.run_path(str(Path(__file__).with_name("same_runs.py")))["compare_run"]
_batch_bound = runpy.run_path(str(Path(__file__).with_name("batch_bound.py")))
run_times, bound_of = _batch_bound["run_times"], _batch_bound["bound"]


def greedy_share(runs: list[Path]) -> float | None:
    """The share of the runs' steps taken greedy (GA + RL: steps less GA steps), None for another learner."""
    summaries = [json.loads((run / "summary.json").read_text()) for run in runs]
    if any("ga_steps" not in s for s in summaries):
        return None
    steps = sum(s["steps"] for s in summaries)
    return sum(s["steps"] - s["ga_steps"] for s in summaries) / max(steps, 1)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", "--config", nargs="+", default=["ttd"])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--out", type=Path)
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="batched_compare-"))
    overrides = [f"convergence.max_steps={args.steps}", *args.overrides]
    rows, same = [], True
    for config in args.configs:
        wall, cpu = {}, {}
        for name, batch in (("sequential", None), ("batched", args.seeds)):
            t, c = time.perf_counter(), time.process_time()
            compare([config], args.seeds, out / config / name, workers=1, overrides=overrides, batch=batch)
            wall[name], cpu[name] = time.perf_counter() - t, time.process_time() - c
            print(f"{config}, {name}: {wall[name]:.1f} s wall, {cpu[name]:.1f} s CPU", flush=True)
        identical = 0
        runs = [f"runs/{Path(config).stem}-{seed}" for seed in range(args.seeds)]
        for seed, run in enumerate(runs):
            faults = compare_run(out / config / "sequential" / run, out / config / "batched" / run)
            print(f"{config} seed {seed}: {'identical' if not faults else 'DIFFERS: ' + ', '.join(faults[:8])}")
            identical += not faults
        same &= identical == args.seeds
        share = greedy_share([out / config / "batched" / run for run in runs])
        bound = bound_of([t for times in run_times(out / config / "sequential").values() for t in times])
        rows.append(f"| `{config}`, {args.seeds} seeds, {args.steps:,} steps each | {wall['sequential']:.1f} | "
                    f"{wall['batched']:.1f} | {wall['sequential'] / wall['batched']:.2f} | {bound:.2f} | {cpu['sequential']:.1f} | "
                    f"{cpu['batched']:.1f} | {cpu['sequential'] / cpu['batched']:.2f} | "
                    f"{'-' if share is None else f'{100 * share:.0f} %'} | {identical} of {args.seeds} |")
    print("\n| runs | sequential: wall s | batched: wall s | sequential ÷ batched | its bound | sequential: CPU s "
          "| batched: CPU s | CPU ratio | steps greedy | runs identical |\n|---|---|---|---|---|---|---|---|---|---|\n"
          + "\n".join(rows))
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
