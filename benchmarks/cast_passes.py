"""The sonar cast of a large batch in passes of ``RayCaster.passes`` robots against all at once (issue 31,
item 4: the cast is the largest part of a batched step at P >= 8).

    python benchmarks/cast_passes.py [--sizes 1 20 64 160 380] [--repeats 3]

A cast's temporaries are [B, S, K·R] arrays (S wall segments, K·R = 16 × 9 rays): at B = 160 in the
testing world that is 3.7 MB each in float32, past the CPU's cache, so the cast goes at the speed of
memory. ``RayCaster.cast`` takes ``passes(dtype)`` robots a pass (a pass's temporaries within
``RayCaster.PASS_BYTES``); this script times one pass over the whole batch
(``RayCaster._cast_rows``) against the passes (``RayCaster._cast``) on random poses in the training and
the testing world, for the batch sizes that studies meet (1: a run alone; 20: a GA generation; 64: a
batch of tests; 160 and 380: 8 and 19 runs' generations together), in float32 (the cast of a GA
generation's env from ``RayCaster.LARGE_BATCH`` robots on) and float64 (a batch of runs or of tests,
each robot or group cast as alone), and checks that both give the same distances to the bit. µs a
robot, best of ``--repeats``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from torch_garl.sim import SimConfig, load_world
from torch_garl.sim.sonar import RayCaster


def per_robot(fn, poses: np.ndarray, repeats: int) -> float:
    """Best µs a robot of ``fn(poses)`` over ``repeats`` rounds of enough calls for ~4,000 robots."""
    calls = max(5, 4000 // len(poses))
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(calls):
            fn(poses)
        best = min(best, (time.perf_counter() - t) / calls / len(poses))
    return best * 1e6


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 20, 64, 160, 380])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    sonar = SimConfig().sonar
    print(f"# RayCaster.PASS_BYTES = {RayCaster.PASS_BYTES:,}, best of {args.repeats}; {platform.machine()}, Python "
          f"{platform.python_version()}, numpy {np.__version__}, load average {os.getloadavg()[0]:.1f}")
    print("| world (segments) | robots | dtype | robots a pass | one pass: µs a robot | in passes: µs a robot | ratio | the same |")
    print("|---|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for name in ("training", "testing"):
        world = load_world(name)
        caster = sonar.caster(world.segments, dtype=np.float32)
        xmin, ymin, xmax, ymax = world.bounds
        for B in args.sizes:
            poses = np.column_stack([rng.uniform(xmin, xmax, B), rng.uniform(ymin, ymax, B), rng.uniform(-np.pi, np.pi, B)])
            # float32 from RayCaster.LARGE_BATCH robots on (a GA generation's env); float64 at every size
            # where each robot (a batch of runs) or group of robots (a batch of tests) casts as alone
            for dt in (np.float32, np.float64) if B >= caster.large_batch else (np.float64,):
                whole = per_robot(lambda p: caster._cast_rows(p, None, dt), poses, args.repeats)
                passes = per_robot(lambda p: caster._cast(p, None, dt), poses, args.repeats)
                same = np.array_equal(caster._cast_rows(poses, None, dt), caster._cast(poses, None, dt))
                print(f"| {name} ({len(world.segments)}) | {B} | {np.dtype(dt).name} | {caster.passes(dt)} | {whole:.1f} | {passes:.1f} | "
                      f"{whole / passes:.2f} | {'yes' if same else 'NO'} |", flush=True)


if __name__ == "__main__":
    main()
