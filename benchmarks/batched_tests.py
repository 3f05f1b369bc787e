"""Protocol §7 tests of several runs' final policies in one batched env against one run after another
(issue 31), side by side.

    python benchmarks/batched_tests.py [--runs 8] [--config ga_rl] [--steps 3000] [--minutes 10] [--kites]
                                       [--out DIR]

Trains ``--runs`` runs of ``--config`` (seeds 0 .. N-1, ``convergence.max_steps=STEPS``, as one batch;
reused from ``--out`` when there), then times, in this process, each test of all of them one after
another (``evaluate_run`` / ``evaluate_worlds``: the ``--sequential`` path) and then batched
(``evaluate_runs`` / ``evaluate_worlds_runs``, ``batch`` = N):

| row | test |
|---|---|
| testing world | ``evaluate_run``'s default: the testing world (4 start poses), then the training world (6) beside it |
| two rooms | a folder of the testing world and the corridor, side by side (8 start poses) |
| kites (``--kites``) | ten corner rooms (45-90 deg, 40 start poses): alone under ``TEST_ROBOTS``, and batched 2 and 4 runs an env with the cap raised |

``--minutes`` per start pose (10: the protocol's). Prints a table: wall and CPU seconds of each, their
ratio, the robots per env, and whether every run's files are the same both ways (JSON bytes, trajectory
arrays, the tables and figures of a folder); the machine's load average before and after. Exits 1 if
any file differs.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from torch_garl.config import RunConfig, load_config  # noqa: E402
from torch_garl.files.runs import RunDir  # noqa: E402
from torch_garl.learners.train import train_batch  # noqa: E402
from torch_garl.reports import evaluate  # noqa: E402
from torch_garl.worlds.corners import corner_name, corner_room  # noqa: E402
from torch_garl.worlds.worldgen import room_yaml  # noqa: E402

ENVS = Path(__file__).resolve().parents[1] / "envs"


def _files(runs: list[Path], pattern: str) -> dict:
    """Every run's test files matching ``pattern``, then removed: bytes, or a trajectory's arrays."""
    out = {}
    for run in runs:
        for path in sorted(run.glob(pattern)):
            if path.suffix == ".npz":
                with np.load(path) as data:
                    out[path] = {k: data[k] for k in data.files}
            else:
                out[path] = path.read_bytes()
            path.unlink()
    return out


def _same(a: dict, b: dict) -> bool:
    if not a or sorted(a) != sorted(b):
        return False
    for path, x in a.items():
        y = b[path]
        if isinstance(x, dict):
            if sorted(x) != sorted(y) or not all(np.array_equal(x[k], y[k]) for k in x):
                return False
        elif x != y:
            return False
    return True


def _timed(fn) -> tuple[float, float]:
    t, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t, time.process_time() - c


def _kites(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for angle in range(45, 95, 5):
        name = corner_name(angle)
        (folder / f"{name}.yaml").write_text(room_yaml(corner_room(angle), name, "a kite room (benchmark)"))
    return folder


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--config", default="ga_rl")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--kites", action="store_true")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    load = os.getloadavg()
    out = args.out or Path(tempfile.mkdtemp(prefix="batched_tests-"))
    runs = [out / "runs" / f"{Path(args.config).stem}-{s}" for s in range(args.runs)]
    if not all(RunDir(r).policy_file.exists() for r in runs):
        for r in runs:
            shutil.rmtree(r, ignore_errors=True)
        cfgs = [load_config(RunConfig, args.config, [f"convergence.max_steps={args.steps}", f"seed={s}",
                                                      "logging.checkpoint_every=100000"]) for s in range(args.runs)]
        train_batch(cfgs, runs)
    n, m = args.runs, args.minutes
    rooms = out / "two-rooms"
    rooms.mkdir(exist_ok=True)
    for name in ("testing", "corridor"):
        shutil.copy(ENVS / f"{name}.yaml", rooms / f"{name}.yaml")
    cases = [("testing world, training world beside it", "eval_testing*", None,
              lambda: [evaluate.evaluate_run(r, minutes=m) for r in runs],
              lambda: evaluate.evaluate_runs(runs, minutes=m, batch=n), "4 + 6"),
             ("two rooms (testing, corridor), 8 start poses", "eval_worlds_*", None,
              lambda: [evaluate.evaluate_worlds(r, rooms, minutes=m) for r in runs],
              lambda: evaluate.evaluate_worlds_runs(runs, rooms, minutes=m, batch=n), "8")]
    if args.kites:
        kites = _kites(out / "kites")
        for per in (1, 2, 4):
            cases.append((f"ten kite rooms, 40 start poses, {per} run(s) an env", "eval_worlds_*", 40 * per,
                          lambda: [evaluate.evaluate_worlds(r, kites, minutes=m) for r in runs],
                          lambda: evaluate.evaluate_worlds_runs(runs, kites, minutes=m, batch=n), "40"))
    rows, same = [], True
    for label, pattern, cap, sequential, batched, poses in cases:
        _files(runs, pattern)
        seq = _timed(sequential)
        alone = _files(runs, pattern)
        saved = evaluate.TEST_ROBOTS
        evaluate.TEST_ROBOTS = cap or saved
        try:
            bat = _timed(batched)
        finally:
            evaluate.TEST_ROBOTS = saved
        ok = _same(alone, _files(runs, pattern))
        same &= ok
        robots = cap or evaluate.TEST_ROBOTS
        rows.append((label, poses, robots, seq, bat, ok))
        print(f"{label}: sequential {seq[0]:.1f} s, batched {bat[0]:.1f} s", file=sys.stderr, flush=True)
    print(f"\n{n} runs of {args.config} ({args.steps} steps each), {m:g} simulated min per start pose; "
          f"load average {load[0]:.2f} before, {os.getloadavg()[0]:.2f} after\n")
    print("| test | start poses | robots an env, at most | sequential wall s (CPU s) | batched wall s (CPU s) "
          "| wall ratio | CPU ratio | files the same |")
    print("|---|---|---|---|---|---|---|---|")
    for label, poses, robots, seq, bat, ok in rows:
        print(f"| {label} | {poses} | {robots} | {seq[0]:.1f} ({seq[1]:.1f}) | {bat[0]:.1f} ({bat[1]:.1f}) "
              f"| {seq[0] / bat[0]:.2f}x | {seq[1] / bat[1]:.2f}x | {'yes' if ok else 'NO'} |")
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
