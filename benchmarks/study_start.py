"""What a study costs before and around its runs: ``experiment paper --quick`` on tiny budgets.

    python benchmarks/study_start.py [--repeats 3] [--reference DIR]

``torch-garl experiment paper --quick --out TMP convergence.max_steps=50 test.minutes=0.1``: the 10
runs of the paper's study (TTD, GA + RL, both advice configs as batches of 2; DQN's 2 seeds alone) at
50 steps each, their tests at 0.1 simulated minutes a start pose, and the report with its figures,
with the default two workers. What is left at these budgets is what every study pays whatever its
budgets: the main process's imports and the workers' (a spawned worker imports torch, TorchRL and the
learners before its first job), handing out the jobs, the report and its figures.

Each repeat is a fresh process run from a temporary folder (``python -m torch_garl.cli`` with
``PYTHONPATH`` on the tree: from the repository's root ``-m`` would import the working tree whatever
``PYTHONPATH`` says). ``--reference DIR`` times another tree too (a clean copy of an earlier commit,
e.g. ``git archive COMMIT | tar -x -C DIR``), the two taking turns, so that both see the same hour of
the VM. Prints wall seconds per repeat and their median.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STUDY = ["experiment", "paper", "--quick", "convergence.max_steps=50", "test.minutes=0.1"]


def run_study(tree: Path, out: Path) -> float:
    """Wall seconds of the tiny study with ``tree`` on ``PYTHONPATH``, run from ``out``'s folder."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    t = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "torch_garl.cli", *STUDY, "--out", str(out)], cwd=out.parent,
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, check=False)
    wall = time.perf_counter() - t
    if res.returncode != 0:
        sys.exit(f"{tree}: the study failed ({res.returncode}):\n{res.stderr[-2000:]}")
    return wall


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--reference", type=Path, help="another tree to time beside this one, taking turns")
    args = p.parse_args()
    trees = [("this tree", ROOT)] + ([("reference", args.reference.resolve())] if args.reference else [])
    walls: dict[str, list[float]] = {name: [] for name, _ in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            for name, tree in (trees if k % 2 == 0 else trees[::-1]):  # taking turns: neither always first
                walls[name].append(run_study(tree, Path(tmp) / f"{name.replace(' ', '_')}-{k}"))
    print(f"`torch-garl {' '.join(STUDY)}` (2 workers), {args.repeats} repeats, load average "
          f"{os.getloadavg()[0]:.1f} at the end\n")
    print("| tree | wall s, each repeat | median |")
    print("|---|---|---|")
    for name, tree in trees:
        w = walls[name]
        print(f"| {name} ({tree}) | {', '.join(f'{x:.2f}' for x in w)} | {statistics.median(w):.2f} |")


if __name__ == "__main__":
    main()
