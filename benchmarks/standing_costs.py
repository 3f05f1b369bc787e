"""What a GA generation's robots past their first failure cost (issue 31, items 3 and 4): a tick of a
generation's env with k of its robots standing (``Nomad200Env.set_standing``), against every robot going.

    python benchmarks/standing_costs.py [--ticks 400] [--repeats 3]

A generation steps every robot until all have failed or ``ga.solve_steps`` are reached; a robot's steps
after its first failure are padding, which since the fourteenth session it spends standing (out of the
pymunk space, no sonar cast, its sonar noise still drawn). The GA env of ``configs/ga_rl.yaml`` (20
robots, one generator, the training world, noisy sonar) and the env of 8 runs' generations together
(160 robots, a generator for each group of 20, as ``GARLBatch`` makes it), each stepped with random
actions (``env.step`` and ``env.step_mdp``, as ``rollout_groups_until_all_done`` steps a generation, the
SOM transform included) with k = 0, half and all but one of its robots standing. CPU seconds of this
process, best of ``--repeats``, one torch thread; prints µs a tick, µs a going robot's step, and the
tick ÷ the tick with every robot going.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from torch_garl.config import RunConfig, load_config  # noqa: E402
from torch_garl.learners.garl import ga_run_config  # noqa: E402
from torch_garl.perception.build import make_learner_env  # noqa: E402
from torch_garl.perception.som import load_som  # noqa: E402

CONFIG = os.path.join(os.path.dirname(__file__), "..", "configs", "ga_rl.yaml")


def tick_cost(env, standing: np.ndarray, ticks: int, repeats: int) -> float:
    """CPU seconds a tick of ``env`` with robots ``standing`` [B] bool, best of ``repeats``."""
    B = int(env.batch_size[0])
    actions = torch.randint(env.base_env.n_base_actions, (ticks, B), generator=torch.Generator().manual_seed(0))
    best = float("inf")
    for _ in range(repeats):
        td = env.reset()
        env.base_env.set_standing(standing)
        t = time.process_time()
        for k in range(ticks):
            td = env.step_mdp(env.step(td.set("action", actions[k])))
        best = min(best, time.process_time() - t)
        env.base_env.set_standing(np.zeros(B, dtype=bool))
    return best / ticks


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    cfg = load_config(RunConfig, CONFIG)
    ga_cfg = ga_run_config(cfg)
    som = load_som(cfg.som)
    N = cfg.ga.population
    envs = [("the GA env of one run", make_learner_env(ga_cfg, som, [], batch_size=(N,))),
            ("8 runs' generations together", make_learner_env(ga_cfg, som, [], batch_size=(8 * N,),
                                                               seeds=[1000 + g for g in range(8)]))]
    print(f"# configs/ga_rl.yaml's GA env, random actions, {args.ticks} ticks, best of {args.repeats}; "
          f"{platform.machine()}, Python {platform.python_version()}, torch {torch.__version__}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print("| env | robots | standing | µs a tick | µs a going robot's step | tick ÷ every robot going |")
    print("|---|---|---|---|---|---|")
    for name, env in envs:
        B = int(env.batch_size[0])
        base = None
        for k in (0, B // 2, B - 1):
            standing = np.zeros(B, dtype=bool)
            standing[np.random.default_rng(k).choice(B, size=k, replace=False)] = True
            s = tick_cost(env, standing, args.ticks, args.repeats)
            base = s if base is None else base
            print(f"| {name} | {B} | {k} | {s * 1e6:,.0f} | {s * 1e6 / (B - k):,.1f} | {s / base:.2f} |")


if __name__ == "__main__":
    main()
