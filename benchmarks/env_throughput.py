"""Robot-steps per second of the simulator and of the TorchRL env, against a per-ray reference.

    python benchmarks/env_throughput.py [--world training] [--profile noisy] [--repeats 3]

Rows are batch sizes B. Columns:
- ``reference``: the simulator with its sonar cast one pymunk ``segment_query_first`` per ray (the
  same 16 x 9 rays, the same noise), stepping B robots;
- ``simulator``: the simulator as shipped (all rays of all robots in one NumPy computation);
- ``env``: ``Nomad200Env.rollout`` with a random policy (TorchRL overhead and failure resets included);
and the ratios to the reference. Best of ``--repeats`` runs, on one torch thread.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

import numpy as np
import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from torch_garl import make_env  # noqa: E402
from torch_garl.rules.policy import RandomPolicy  # noqa: E402
from torch_garl.sim import Simulator  # noqa: E402
from torch_garl.sim.sonar import cast_rays_pymunk  # noqa: E402


class PerRayCaster:
    """Drop-in for ``RayCaster`` that asks pymunk for each ray."""

    def __init__(self, sim: Simulator):
        self.sim = sim
        self.model = sim.config.sonar

    def cast(self, poses: np.ndarray, cos_min: float | None = None) -> np.ndarray:
        origins, angles = self.model.geometry(poses)
        dist, cos = cast_rays_pymunk(self.sim.bodies.space, origins, angles, self.model.max_range,
                                     self.sim.bodies.wall_filter, incidence=True)
        if cos_min is not None:
            dist = np.where(cos >= cos_min, dist, np.inf)
        return dist


def time_simulator(sim: Simulator, steps: int, repeats: int) -> float:
    rng = np.random.default_rng(0)
    omega = np.radians(rng.choice(np.arange(-40, 41, 10), size=(steps, sim.batch)))
    best = 0.0
    for _ in range(repeats):
        sim.place(np.arange(sim.batch), np.repeat(sim.world.start_poses[:1], sim.batch, 0))
        t = time.perf_counter()
        for k in range(steps):
            sim.step(omega[k])
        best = max(best, steps * sim.batch / (time.perf_counter() - t))
    return best


def time_env(env, steps: int, repeats: int) -> float:
    policy = RandomPolicy(env.n_actions, seed=0)
    env.rollout(5, policy, break_when_any_done=False)
    best = 0.0
    for _ in range(repeats):
        t = time.perf_counter()
        env.rollout(steps, policy, break_when_any_done=False)
        best = max(best, steps * env.n_robots / (time.perf_counter() - t))
    return best


def measure(worlds: list[str], batches: list[int], profile: str = "noisy", repeats: int = 3) -> list[dict]:
    """Rows {world, B, ref, sim, env} of robot-steps/s."""
    rows = []
    for world in worlds:
        for B in batches:
            env = make_env(world, batch_size=(B,) if B > 1 else (), profile=profile, seed=0, som=None)
            steps = max(20, int(4000 / math.sqrt(B)))
            fast = time_simulator(env.sim, steps, repeats)
            env_rate = time_env(env, steps, repeats)
            ref_sim = Simulator(world, B, env.sim.config, torch.Generator().manual_seed(0))
            ref_sim.caster = PerRayCaster(ref_sim)
            ref = time_simulator(ref_sim, max(10, steps // 10), repeats)  # best of as many runs, fewer steps
            rows.append({"world": world, "B": B, "ref": ref, "sim": fast, "env": env_rate})
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--world", default="training")
    parser.add_argument("--profile", default="noisy", choices=["ideal", "noisy"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 20, 256])
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"# env throughput: world {args.world}, profile {args.profile}, best of {args.repeats}, 1 torch thread")
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"torch {torch.__version__}, numpy {np.__version__}")
    print()
    print("| B | reference (per-ray pymunk) | simulator | env (TorchRL rollout) | simulator / ref | env / ref |")
    print("|---|---|---|---|---|---|")
    for r in measure([args.world], args.batches, args.profile, args.repeats):
        print(f"| {r['B']} | {r['ref']:,.0f} | {r['sim']:,.0f} | {r['env']:,.0f} | {r['sim'] / r['ref']:.1f}x "
              f"| {r['env'] / r['ref']:.1f}x |", flush=True)
    print("\nrobot-steps/s; one robot-step is one 0.3 s control period of one robot.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
