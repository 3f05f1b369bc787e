"""Where a batch's time goes, per robot-step, at P = 1, 8, 32 robots (issue 31, item 4).

    python benchmarks/batch_costs.py [--steps 1000] [--sizes 1 8 32]

P robots in one batched env (``make_env(..., batch_size=(P,))``, the default SOM), stepped as GA + RL's
chromosome evaluation steps them (``env.step`` + ``step_mdp``, a ``PopulationPolicy``, a restart of
the robots that failed), each robot's step fed to its own TTD window (``TTDLoss.observe``, the
per-robot bookkeeping a batch of learners does). Timers wrapped round the parts split each step:

- ``physics (pymunk)``: ``RobotBodies.drive``, the drive callback and the contact solver;
- ``sonar cast``: ``SonarModel.read``, 16 sonars x 9 rays for every robot, noise;
- ``env bookkeeping``: the rest of ``Nomad200Env._step`` and ``_reset`` (reinforcement, failure
  monitor, restarts, the observation TensorDict);
- ``SOM``: the ``SonarToState`` transform's states;
- ``policy + TTD windows``: the population policy and the P ``TTDLoss.observe`` calls;
- ``TorchRL``: what is left of the loop (``EnvBase.step``, ``TransformedEnv``, ``step_mdp``, resets).

A second table sets the one-space layout (every robot in one pymunk ``Space``, walls shared, robots
filtered from each other) beside one ``Space`` per robot, physics alone. Best of ``--repeats``, one
torch thread; µs per robot-step.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections import defaultdict

import numpy as np
import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from torch_garl import make_env  # noqa: E402
from torch_garl.perception.som import SonarToState  # noqa: E402
from torch_garl.rules.env import Nomad200Env  # noqa: E402
from torch_garl.rules.policy import PopulationPolicy  # noqa: E402
from torch_garl.rules.ttd import TTDLoss  # noqa: E402
from torch_garl.sim import Simulator  # noqa: E402
from torch_garl.sim.robot import RobotBodies  # noqa: E402
from torch_garl.sim.sonar import SonarModel  # noqa: E402

PARTS = ("physics (pymunk)", "sonar cast", "env bookkeeping", "SOM", "policy + TTD windows", "TorchRL")


class Timers:
    """Wraps methods of classes so that each call adds its seconds to a named total."""

    def __init__(self):
        self.total = defaultdict(float)
        self._undo = []

    def wrap(self, cls, name: str, part: str, minus: tuple[str, ...] = ()) -> None:
        """Time ``cls.name`` as ``part``, less the time the parts ``minus`` took inside it."""
        original = getattr(cls, name)
        total = self.total

        def timed(*args, **kwargs):
            inner = sum(total[p] for p in minus)
            t = time.perf_counter()
            out = original(*args, **kwargs)
            total[part] += time.perf_counter() - t - (sum(total[p] for p in minus) - inner)
            return out

        setattr(cls, name, timed)
        self._undo.append((cls, name, original))

    def restore(self) -> None:
        for cls, name, original in reversed(self._undo):
            setattr(cls, name, original)


def batch_loop(P: int, steps: int, timers: Timers) -> float:
    """Seconds of ``steps`` steps of P robots; ``timers`` collects the parts."""
    env = make_env("training", batch_size=(P,), profile="noisy", seed=0)
    n_states, n_actions = env.transform.som.n_states, env.action_spec.n
    g = torch.Generator().manual_seed(0)
    policy = PopulationPolicy(torch.randint(n_actions, (P, n_states), generator=g))
    losses = [TTDLoss(n_states, n_actions, beta=0.35, lmbda=0.8, gamma=0.95, m=30) for _ in range(P)]
    total = timers.total

    def learn(td):
        t = time.perf_counter()
        td = policy(td)
        total["policy + TTD windows"] += time.perf_counter() - t
        return td

    def feed(data):
        t = time.perf_counter()
        s, a = data["state"].tolist(), data["action"].tolist()
        nxt = data["next"]
        r, s2 = nxt["reward"].reshape(-1).tolist(), nxt["state"].tolist()
        term, done = nxt["terminated"].reshape(-1).tolist(), nxt["done"].reshape(-1).tolist()
        for i, loss in enumerate(losses):
            loss.observe(s[i], a[i], r[i], s2[i], term[i], done[i])
        total["policy + TTD windows"] += time.perf_counter() - t

    td = env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        data, td = env.step_and_maybe_reset(learn(td))
        feed(data)
    return time.perf_counter() - t0


def measure(P: int, steps: int, repeats: int) -> dict[str, float]:
    best = None
    for _ in range(repeats):
        timers = Timers()
        timers.wrap(RobotBodies, "drive", "physics (pymunk)")
        timers.wrap(SonarModel, "read", "sonar cast")
        timers.wrap(Nomad200Env, "_step", "env bookkeeping", minus=("physics (pymunk)", "sonar cast"))
        timers.wrap(Nomad200Env, "_reset", "env bookkeeping", minus=("physics (pymunk)", "sonar cast"))
        timers.wrap(SonarToState, "_call", "SOM")
        try:
            seconds = batch_loop(P, steps, timers)
        finally:
            timers.restore()
        parts = dict(timers.total)
        parts["TorchRL"] = seconds - sum(parts.get(p, 0.0) for p in PARTS[:-1])
        parts["whole step"] = seconds
        per = {k: v / (steps * P) for k, v in parts.items()}
        if best is None or per["whole step"] < best["whole step"]:
            best = per
    return best


def layouts(P: int, steps: int, repeats: int) -> tuple[float, float]:
    """µs per robot-step of the physics alone: P robots in one Space, and P Spaces of one robot."""
    rng = np.random.default_rng(0)
    omega = np.radians(rng.choice(np.arange(-40, 41, 10), size=(steps, P)))

    def run(sims):
        t = time.perf_counter()
        for k in range(steps):
            for j, sim in enumerate(sims):
                sim.bodies.drive(0.1524, omega[k, j * sim.batch:(j + 1) * sim.batch], 0.3, 3)
        return (time.perf_counter() - t) / (steps * P)

    one = min(run([Simulator("training", P)]) for _ in range(repeats))
    many = min(run([Simulator("training", 1) for _ in range(P)]) for _ in range(repeats))
    return one, many


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 8, 32])
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    rows = {P: measure(P, max(args.steps // P, 50) if P > 1 else args.steps, args.repeats) for P in args.sizes}
    print(f"# {args.steps} robot-steps per size at most, best of {args.repeats}; {platform.machine()}, Python "
          f"{platform.python_version()}, torch {torch.__version__}, load average {os.getloadavg()[0]:.1f}")
    print("| part (µs per robot-step) | " + " | ".join(f"P = {P}" for P in args.sizes) + " |")
    print("|---|" + "---|" * len(args.sizes))
    for part in (*PARTS, "whole step"):
        cells = [f"{rows[P].get(part, 0.0) * 1e6:,.0f} ({rows[P].get(part, 0.0) / rows[P]['whole step']:.0%})"
                 for P in args.sizes]
        print(f"| {part} | " + " | ".join(cells) + " |")
    print()
    print("| physics alone (µs per robot-step) | " + " | ".join(f"P = {P}" for P in args.sizes) + " |")
    print("|---|" + "---|" * len(args.sizes))
    found = {P: layouts(P, 300, args.repeats) for P in args.sizes}
    print("| one Space, every robot (the simulator's layout) | " + " | ".join(f"{found[P][0] * 1e6:,.0f}" for P in args.sizes) + " |")
    print("| one Space per robot | " + " | ".join(f"{found[P][1] * 1e6:,.0f}" for P in args.sizes) + " |")


if __name__ == "__main__":
    main()
