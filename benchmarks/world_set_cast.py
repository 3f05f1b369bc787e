"""A world set's sonar cast against its own room's walls, against every room's walls (issue 31).

    python benchmarks/world_set_cast.py [--steps 300] [--repeats 3] [--world NAME ...]

The world set is ``configs/ga_rl_rooms.yaml``'s (the training world and six generated rooms, 230
wall segments) unless ``--world`` names others. For B robots spread over its rooms' start poses, it
steps the simulator as shipped (each robot casts against the segments within the sonar's reach of
its room, ``RayCaster`` with ``rooms``) and the same simulator with the caster of every segment (the
cast before), the same random turns, both from the same start, and prints the robot-steps per second
of each, their ratio and whether every reading of every step was the same (``np.array_equal``). Best
of ``--repeats``, one torch thread.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from torch_garl.config import RunConfig, load_config  # noqa: E402
from torch_garl.rules.env import Nomad200Env  # noqa: E402
from torch_garl.sim import Simulator  # noqa: E402


def run(sim: Simulator, omega: np.ndarray, poses: np.ndarray, seed: int) -> tuple[float, np.ndarray]:
    """Seconds for the steps of ``omega`` [T, B] from ``poses``, and the readings [T, B, 16]."""
    sim.generator.manual_seed(seed)
    sim.place(np.arange(sim.batch), poses)
    out = np.empty((len(omega), sim.batch, sim.config.sonar.count))
    t = time.perf_counter()
    for k in range(len(omega)):
        out[k] = sim.step(omega[k]).sonar
    return time.perf_counter() - t, out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--world", nargs="+")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    cfg = load_config(RunConfig, "ga_rl_rooms")
    world = args.world or cfg.env.world
    config = Nomad200Env(cfg.env).sim_config  # the noisy profile's sonar, the config's robot
    rows = []
    for B in (1, 20, 160):
        sims = {"own room": Simulator(world, batch=B, config=config)}
        whole = Simulator(world, batch=B, config=config)
        whole.caster = config.sonar.caster(whole.world.segments, dtype=whole.caster.dtype)  # every room's walls
        sims["every room"] = whole
        w = sims["own room"].world
        rng = np.random.default_rng(B)
        poses = w.start_poses[np.arange(B) % len(w.start_poses)]
        omega = np.radians(rng.choice(np.arange(-40, 41, 10), size=(args.steps, B)))
        best, readings = {}, {}
        for name, sim in sims.items():
            for _ in range(args.repeats):
                s, readings[name] = run(sim, omega, poses, seed=B)
                best[name] = min(best.get(name, np.inf), s)
        same = np.array_equal(readings["own room"], readings["every room"])
        segs = [len(n) for n in sims["own room"].caster.near]
        rows.append((B, args.steps * B / best["every room"], args.steps * B / best["own room"],
                     best["every room"] / best["own room"], same, segs, len(w.segments)))
    print(f"world set: {', '.join(world) if isinstance(world, list) else world} ({rows[0][6]} segments; "
          f"each room's robots cast against {rows[0][5]})")
    print("| robots B | every room's walls: robot-steps/s | own room's: robot-steps/s | speed-up | readings the same |")
    print("|---|---|---|---|---|")
    for B, before, after, ratio, same, _, _ in rows:
        print(f"| {B} | {before:,.0f} | {after:,.0f} | {ratio:.2f}x | {'yes' if same else 'NO'} |")
    if not all(r[4] for r in rows):
        raise SystemExit(1)


if __name__ == "__main__":
    main()
