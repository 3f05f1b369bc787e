"""TTD(λ, m) with Boltzmann exploration through a stock TorchRL ``Collector`` (paper §5.1).

The Boltzmann policy over the Q-table drives one robot; the collector hands over batches of frames
(failures and restarts inside them); ``loss(data)`` (``TTDLoss.forward``) applies Table 1 to each
batch in order, its window carried from one batch to the next (a batch whose last step ends no
episode leaves it open), so the learning stream is the online one, with the policy at most one batch
behind the Q-table. A greedy test run then reports how long the greedy policy
controls the robot before its first failure (no learning).

    python examples/ttd_boltzmann.py                                  # configs/ttd.yaml: 100k steps
    python examples/ttd_boltzmann.py convergence.max_steps=300 --out /tmp/ttd   # a tiny budget

Prints one JSON line (the figures below), a progress bar (frames, failures) on stderr; with ``--out``
writes ``q_table.pt`` ([S, |A*|]) there.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch
import tqdm
from torchrl.collectors import Collector

from torch_garl import BoltzmannPolicy, GreedyPolicy, RunConfig, TTDLoss, load_config, make_env


def parse_args(argv=None):
    p = argparse.ArgumentParser(description="TTD + Boltzmann exploration with a TorchRL Collector")
    p.add_argument("--config", default="ttd", help="a shipped config name or a YAML path (default: ttd)")
    p.add_argument("--frames-per-batch", type=int, default=100, help="robot-steps per collector batch")
    p.add_argument("--test-steps", type=int, default=2000, help="greedy test run: steps at most")
    p.add_argument("--out", help="directory to write q_table.pt into")
    p.add_argument("overrides", nargs="*", help="dotted key=value, e.g. convergence.max_steps=300 seed=1")
    return p.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    cfg = load_config(RunConfig, args.config, args.overrides)
    torch.manual_seed(cfg.seed)

    # the components: env (sonar -> SOM state), Q-table loss, exploration policy, collector
    env = make_env(config=cfg.env, seed=cfg.seed, som=cfg.som)
    n_states, n_actions = env.observation_spec["state"].n, env.action_spec.n
    t, b = cfg.ttd, cfg.boltzmann
    loss = TTDLoss(n_states, n_actions, beta=t.beta, lmbda=t.lmbda, gamma=t.gamma, m=t.m, q_low=t.q_low,
                   q_high=t.q_high, end_value=t.end_value, generator=torch.Generator().manual_seed(cfg.seed))
    explore = BoltzmannPolicy(loss.q, t0=b.t0, decay=b.decay, floor=b.floor, seed=cfg.seed)  # shares Q
    fpb = args.frames_per_batch
    total = -(-cfg.convergence.max_steps // fpb) * fpb  # whole batches
    collector = Collector(env, explore, frames_per_batch=fpb, total_frames=total,
                          auto_register_policy_transforms=False)

    # the main loop: each batch of frames through TTD, in order
    frames = failures = 0
    start = time.perf_counter()
    pbar = tqdm.tqdm(total=total, unit="frame", file=sys.stderr)  # progress on stderr: stdout is the JSON line
    for data in collector:
        loss(data)  # Table 1 on [T], time last; a failure flushes the window, a batch end that is not done does not
        frames += data.numel()
        failures += int(data.get(("next", "terminated")).sum())
        pbar.set_postfix(failures=failures, refresh=False)
        pbar.update(data.numel())
    pbar.close()
    collector.shutdown(close_env=False)
    train_s = time.perf_counter() - start

    # greedy test: steps controlled before the first failure
    with torch.no_grad():
        test = env.rollout(args.test_steps, GreedyPolicy(loss.q), break_when_any_done=True)
    failed = bool(test.get(("next", "terminated")).any())
    summary = {"script": "ttd_boltzmann", "frames": frames, "failures": failures,
               "states_visited": int((explore.temperature < b.t0).sum()),
               "greedy_test_steps": test.numel() - int(failed), "greedy_test_failed": failed,
               "train_s": round(train_s, 2), "steps_per_s": round(frames / max(train_s, 1e-9), 1)}
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        torch.save(loss.q.detach().clone(), Path(args.out) / "q_table.pt")
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
