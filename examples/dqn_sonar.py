"""DQN on the raw sonar: TorchRL's stock pieces on torch_garl's env, no SOM (the baseline a TorchRL
user would write first; ``torch-garl train --config dqn`` runs it under the paper's protocol).

A ``QValueActor`` over an MLP reads the 16 sonar readings; an ``EGreedyModule`` explores; a stock
``Collector`` fills a replay buffer; ``DQNLoss`` (one-step TD target, delayed target network,
``SoftUpdate``) trains it with Adam. A greedy test run then reports how long the network controls
the robot before its first failure.

    python examples/dqn_sonar.py                                      # configs/dqn.yaml
    python examples/dqn_sonar.py convergence.max_steps=300 dqn.warmup=100 --out /tmp/dqn   # tiny

Prints one JSON line on stdout (TorchRL's log lines and a progress bar go to stderr); with ``--out`` writes ``qnet.pt``
(the actor's state dict) there.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import torch
import tqdm
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

from torch_garl import RunConfig, load_config, make_env


def parse_args(argv=None):
    p = argparse.ArgumentParser(description="DQN on the raw sonar with TorchRL's stock pieces")
    p.add_argument("--config", default="dqn", help="a shipped config name or a YAML path (default: dqn)")
    p.add_argument("--frames-per-batch", type=int, default=50, help="robot-steps per collector batch")
    p.add_argument("--test-steps", type=int, default=2000, help="greedy test run: steps at most")
    p.add_argument("--out", help="directory to write qnet.pt into")
    p.add_argument("overrides", nargs="*", help="dotted key=value, e.g. convergence.max_steps=300 seed=1")
    return p.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    for handler in logging.getLogger("torchrl").handlers:  # TorchRL logs to stdout: to stderr, stdout is the JSON
        handler.setStream(sys.stderr)
    cfg = load_config(RunConfig, args.config, args.overrides)
    torch.manual_seed(cfg.seed)
    d = cfg.dqn

    # the components: env (raw sonar, no SOM), Q-network actor, ε-greedy exploration, collector
    env = make_env(config=cfg.env, seed=cfg.seed, som=None)
    n_sonars = env.observation_spec["sonar"].shape[-1]
    net = MLP(in_features=n_sonars, out_features=env.action_spec.n, num_cells=list(d.hidden),
              activation_class=nn.ReLU)
    actor = QValueActor(net, in_keys=["sonar"], spec=env.action_spec)
    egreedy = EGreedyModule(env.action_spec, eps_init=d.eps_start, eps_end=d.eps_end,
                            annealing_num_steps=d.eps_steps)
    fpb = args.frames_per_batch
    total = -(-cfg.convergence.max_steps // fpb) * fpb  # whole batches
    collector = Collector(env, TensorDictSequential(actor, egreedy), frames_per_batch=fpb, total_frames=total,
                          init_random_frames=d.warmup, auto_register_policy_transforms=False)
    buffer = ReplayBuffer(storage=LazyTensorStorage(d.buffer_size), batch_size=d.batch_size)

    # the loss, its target network and the optimiser
    loss = DQNLoss(actor, loss_function="l2", delay_value=True)
    loss.make_value_estimator(gamma=d.gamma)
    target = SoftUpdate(loss, tau=d.target_update)
    optim = torch.optim.Adam(loss.parameters(), lr=d.lr)

    # the main loop: collect, store, then one gradient step per `train_every` new frames
    frames = failures = updates = 0
    last_loss = float("nan")
    start = time.perf_counter()
    pbar = tqdm.tqdm(total=total, unit="frame", file=sys.stderr)  # progress on stderr: stdout is the JSON line
    for data in collector:
        data = data.reshape(-1)
        buffer.extend(data)
        frames += data.numel()
        failures += int(data.get(("next", "terminated")).sum())
        egreedy.step(data.numel())
        pbar.set_postfix(failures=failures, updates=updates, loss=f"{last_loss:.4g}", refresh=False)
        pbar.update(data.numel())
        if frames <= d.warmup or len(buffer) < d.batch_size:
            continue
        for _ in range(max(1, data.numel() // d.train_every)):
            value = loss(buffer.sample())["loss"]
            optim.zero_grad()
            value.backward()
            optim.step()
            target.step()
            updates, last_loss = updates + 1, float(value.detach())
        collector.update_policy_weights_()
    pbar.close()
    collector.shutdown(close_env=False)
    train_s = time.perf_counter() - start

    # greedy test: steps controlled before the first failure
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        test = env.rollout(args.test_steps, actor, break_when_any_done=True)
    failed = bool(test.get(("next", "terminated")).any())
    summary = {"script": "dqn_sonar", "frames": frames, "failures": failures, "updates": updates,
               "last_loss": round(last_loss, 6), "greedy_test_steps": test.numel() - int(failed),
               "greedy_test_failed": failed, "train_s": round(train_s, 2)}
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        torch.save(actor.state_dict(), Path(args.out) / "qnet.pt")
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
