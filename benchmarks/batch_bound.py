"""The most a study's seeds batched by config can gain over its runs one after another (issue 31).

    python benchmarks/batch_bound.py DIR [DIR ...]

Each DIR is the output of a ``--sequential`` study (``compare`` or ``experiment ...``, one worker) or
a folder of run directories: every ``summary.json`` under it is one run alone, its ``wall_s`` the
wall seconds it took. A batch of a config's runs lasts at least as long as its longest run alone
(each of that run's steps costs at least what it costs alone), so with one worker and the configs'
batches one after another no batched study takes less than the sum over configs of their longest
run, and its gain over the runs one after another is at most

    bound = (sum of every run's wall_s) / (sum over configs of the longest run's wall_s).

Even one batch of every config's runs (which would need them to share one env: the same world,
SOM and actions) lasts at least as long as the longest run of all: its bound is the sum over that.

Prints a table: per config, its runs, their wall seconds summed, the longest run, and the bound of
that config alone (its runs' sum over its longest); then the study's, a batch a config, and that of
one batch of every run. The runs' own wall seconds leave out what a study spends besides (its tests,
its report), which batching shares too.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path


def run_times(root: Path) -> dict[str, list[tuple[float, str]]]:
    """{config: [(wall_s, run name), ...]} of every run under ``root`` (a run: a folder with a
    ``summary.json``; its config: the folder's name less its ``-SEED``, under the folders that hold
    it but ``runs``, so that a factor study's levels, ``runs/LEVEL/LEARNER-SEED``, stay apart). A
    committee's members are left out (their committee's own summary counts them)."""
    runs: dict[str, list[tuple[float, str]]] = defaultdict(list)
    for summary in sorted(root.rglob("summary.json")):
        if "members" in summary.parts:
            continue
        name = summary.parent.name
        config, _, seed = name.rpartition("-")
        if not config or not seed.isdigit():
            raise SystemExit(f"{summary}: the run's folder {name!r} is not CONFIG-SEED")
        wall = json.loads(summary.read_text()).get("wall_s")
        if not isinstance(wall, (int, float)):
            raise SystemExit(f"{summary}: no wall_s (a run of an earlier torch_garl?)")
        folders = [part for part in summary.parent.parent.relative_to(root).parts if part != "runs"]
        runs["/".join([*folders, config])].append((float(wall), name))
    return runs


def bound(times: list[tuple[float, str]]) -> float:
    """The most one batch of runs ``times`` ([(wall_s, name), ...] alone) can gain: their sum over the longest."""
    return sum(t for t, _ in times) / max(t for t, _ in times)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", type=Path, help="sequential studies' outputs, or folders of runs")
    args = ap.parse_args(argv)
    runs: dict[str, list[tuple[float, str]]] = defaultdict(list)
    for root in args.dirs:
        if not root.is_dir():
            raise SystemExit(f"{root}: not a folder")
        for config, times in run_times(root).items():
            runs[config].extend(times)
    if not runs:
        raise SystemExit(f"no summary.json under {', '.join(map(str, args.dirs))}")
    print("| config | runs | runs' wall s, summed | the longest run (s) | bound of its batch |")
    print("|---|---|---|---|---|")
    total = longest = 0.0
    for config, times in sorted(runs.items()):
        wall, name = max(times)
        summed = sum(t for t, _ in times)
        total, longest = total + summed, longest + wall
        print(f"| {config} | {len(times)} | {summed:.1f} | {wall:.1f} ({name}) | {bound(times):.2f} × |")
    n = sum(map(len, runs.values()))
    wall, name = max(max(times) for times in runs.values())
    print(f"| every config, a batch each | {n} | {total:.1f} | {longest:.1f} (summed) | **{total / longest:.2f} ×** |")
    every = [t for times in runs.values() for t in times]
    print(f"| every run in one batch | {n} | {total:.1f} | {wall:.1f} ({name}) | {bound(every):.2f} × |")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
