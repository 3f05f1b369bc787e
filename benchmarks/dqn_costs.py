"""Where a DQN step goes, and what taking P runs' gradient steps as one saves, each run the same (issue 31,
item 1: "DQN may stay one process per seed if batching its networks does not pay; say which": it pays,
``torch_garl/learners/dqn_batch.py``).

    python benchmarks/dqn_costs.py [--steps 600] [--updates 200] [--sizes 1 8 32] [--repeats 3]

Two tables, one torch thread:

1. **Where a DQN step goes alone** (``configs/dqn.yaml``, B = 1, after the warm-up, so that every step
   is a gradient step): the collector's frame (the ε-greedy actor, ``step_and_maybe_reset`` of the
   env and its ``SonarToState``, the collector's own bookkeeping), the replay buffer's ``extend`` and
   the gradient step (``ReplayBuffer.sample``, ``DQNLoss``, ``backward``, fused Adam, ``SoftUpdate``),
   each timed round the learner's own calls (``DQNLearner.step``'s parts).
2. **P runs' gradient steps, one by one against as one** (P = ``--sizes``): P runs of ``configs/dqn.yaml``
   (seeds 1000 ..), each stepping ``DQNLearner.train_step`` (TorchRL's ``DQNLoss``, fused Adam,
   ``SoftUpdate``) on its own replay batches, against the same P runs as one ``DQNBatch`` taking the
   same steps at once (``DQNBatch.train``: one forward and backward over the stacked weights, one
   fused Adam call). After ``--updates`` updates, ``equal`` says whether every run's networks (online
   and target) and Adam state are ``torch.equal`` to its twin's alone.

µs per network-update (table 2) and per step (table 1), best of ``--repeats``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from dataclasses import replace

import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from tensordict import TensorDict  # noqa: E402

from torch_garl.config import RunConfig, load_config  # noqa: E402
from torch_garl.learners import learner_class  # noqa: E402
from torch_garl.learners.dqn import REPLAY_KEYS, DQNLearner  # noqa: E402
from torch_garl.learners.dqn_batch import DQNBatch, DQNBatchMember  # noqa: E402


def step_parts(steps: int, repeats: int) -> dict[str, float]:
    """µs per step of a DQN run's parts, best of ``repeats`` blocks of ``steps`` steps, after the warm-up."""
    cfg = load_config(RunConfig, "configs/dqn.yaml")
    learner = learner_class(cfg.learner)(cfg, None)
    while learner.in_warmup or len(learner.rb) < cfg.dqn.batch_size:
        learner.step()
    clock = time.perf_counter
    best: dict[str, float] = {}
    for _ in range(repeats):
        spent = {"collector frame": 0.0, "replay extend": 0.0, "gradient step": 0.0, "whole step": 0.0}
        frame, extend, train = learner._frames.__next__, learner.rb.extend, learner.train_step
        for _ in range(steps):  # the parts of DQNLearner.step, each timed
            t0 = clock()
            frames = frame()
            t1 = clock()
            extend(frames.select(*REPLAY_KEYS))
            t2 = clock()
            train()
            t3 = clock()
            spent["collector frame"] += t1 - t0
            spent["replay extend"] += t2 - t1
            spent["gradient step"] += t3 - t2
        t0 = clock()
        for _ in range(steps):
            learner.step()
        spent["whole step"] = clock() - t0
        for k, v in spent.items():
            best[k] = min(best.get(k, float("inf")), v / steps * 1e6)
    return best


def random_batch(n: int, n_actions: int, g: torch.Generator) -> TensorDict:
    """A replay batch of ``n`` random transitions (the keys ``DQNLoss`` reads)."""
    return TensorDict({"sonar": torch.rand(n, 16, generator=g) * 3.0,
                       "action": torch.randint(0, n_actions, (n,), generator=g),
                       "next": {"sonar": torch.rand(n, 16, generator=g) * 3.0,
                                "reward": torch.rand(n, 1, generator=g) * 2 - 1,
                                "done": torch.rand(n, 1, generator=g) < 0.05,
                                "terminated": torch.rand(n, 1, generator=g) < 0.05}}, batch_size=[n])


def _learned(learner) -> list[torch.Tensor]:
    """A DQN run's networks and Adam state, as its checkpoint holds them."""
    optim = learner.optim.state_dict()["state"]
    return [*learner.dqn_loss.state_dict().values(),
            *(t for k in sorted(optim) for t in optim[k].values())]


def networks(P: int, updates: int, repeats: int) -> dict:
    """µs per network-update of P runs' gradient steps one by one (each ``DQNLearner.train_step``) and
    as one (``DQNBatch.train``), on the same replay batches; whether every run ends the same."""
    cfg = load_config(RunConfig, "configs/dqn.yaml")
    configs = [replace(cfg, seed=1000 + p) for p in range(P)]
    g = torch.Generator().manual_seed(P)
    batches = [[random_batch(cfg.dqn.batch_size, 9, g) for _ in range(P)] for _ in range(updates)]
    best_alone = best_stacked = float("inf")
    for _ in range(repeats):
        alone = [DQNLearner(c) for c in configs]
        batch = DQNBatch([DQNBatchMember(c) for c in configs])
        t0 = time.perf_counter()
        for row in batches:
            for learner, b in zip(alone, row):
                learner.rb.sample = lambda b=b: b.clone()
                learner.train_step()
        best_alone = min(best_alone, time.perf_counter() - t0)
        t0 = time.perf_counter()
        for row in batches:
            batch.train(list(range(P)), [b.clone() for b in row])
        best_stacked = min(best_stacked, time.perf_counter() - t0)
    equal = all(len(_learned(a)) == len(_learned(m)) and all(torch.equal(x, y) for x, y in zip(_learned(a), _learned(m)))
                for a, m in zip(alone, batch.members))
    n = updates * P
    return {"alone": best_alone / n * 1e6, "stacked": best_stacked / n * 1e6, "equal": equal}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--updates", type=int, default=200)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 8, 32])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    print(f"# one torch thread; {platform.machine()}, Python {platform.python_version()}, torch {torch.__version__}, "
          f"load average {os.getloadavg()[0]:.1f}")
    parts = step_parts(args.steps, args.repeats)
    whole = parts["whole step"]
    print(f"\n## A DQN step alone (configs/dqn.yaml, B = 1, {args.steps} steps after the warm-up, best of {args.repeats})\n")
    print("| part | µs per step | share of the whole step |")
    print("|---|---|---|")
    for name, us in parts.items():
        print(f"| {name} | {us:,.0f} | {us / whole:.0%} |")
    print(f"\n## P runs' gradient steps ({args.updates} updates each, best of {args.repeats})\n")
    print("| P | one by one: µs per network-update | stacked: µs per network-update | one by one ÷ stacked "
          "| every run's networks and Adam state equal |")
    print("|---|---|---|---|---|")
    for P in args.sizes:
        r = networks(P, args.updates, args.repeats)
        print(f"| {P} | {r['alone']:,.0f} | {r['stacked']:,.0f} | {r['alone'] / r['stacked']:.2f} | "
              f"{'yes' if r['equal'] else 'no'} |")


if __name__ == "__main__":
    main()
