"""GA + RL from torch_garl's pieces (paper §2–4): greedy until a local problem, then a GA of whole
policies from the robot's restart pose, every step through TTD.

The greedy policy drives one robot, each step updating Q online (Table 1). At a failure the robot
is at its restart pose: the ``GACollector`` evaluates a population bred from Q side by side in a
batched env from there, one generation per batch, until a chromosome controls the robot
``ga.solve_steps`` steps (the robot carries on from where it left it) or ``ga.max_generations`` pass
(the robot is put back ``env.restart_back`` steps and tries again). The chromosomes that ran before
the solver, and the solver, feed TTD in order. A simplified :class:`torch_garl.learners.GARLLearner`
(no patience or per-problem records); ``torch-garl train --config ga_rl`` runs the full one. The
budget ``convergence.max_steps`` counts every robot-step, the GA's included, and is met exactly: a
generation it ends inside is cut after the last step that fits, as one robot would have stopped.

    python examples/ga_rl.py                                          # configs/ga_rl.yaml
    python examples/ga_rl.py convergence.max_steps=300 --out /tmp/garl   # a tiny budget

Prints one JSON line on stdout, a progress bar on stderr; with ``--out`` writes ``q_table.pt`` ([S, |A*|]).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch
import tqdm

from torch_garl import GACollector, GreedyPolicy, RunConfig, TTDLoss, ga, load_config, make_env


def parse_args(argv=None):
    p = argparse.ArgumentParser(description="GA + RL from torch_garl's pieces")
    p.add_argument("--config", default="ga_rl", help="a shipped config name or a YAML path (default: ga_rl)")
    p.add_argument("--out", help="directory to write q_table.pt into")
    p.add_argument("overrides", nargs="*", help="dotted key=value, e.g. convergence.max_steps=300 seed=1")
    return p.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    cfg = load_config(RunConfig, args.config, args.overrides)
    torch.manual_seed(cfg.seed)
    g, t = cfg.ga, cfg.ttd

    # the components: one robot for the greedy runs, a batch of P for the GA, the Q-table loss
    env = make_env(config=cfg.env, seed=cfg.seed, som=cfg.som)
    ga_env = make_env(config=cfg.env, batch_size=(g.population,), seed=cfg.seed + 1000, som=cfg.som)
    n_states, n_actions = env.observation_spec["state"].n, env.action_spec.n
    loss = TTDLoss(n_states, n_actions, beta=t.beta, lmbda=t.lmbda, gamma=t.gamma, m=t.m, q_low=t.q_low,
                   q_high=t.q_high, end_value=t.end_value, generator=torch.Generator().manual_seed(cfg.seed))
    greedy = GreedyPolicy(loss.q)  # shares Q: follows every update
    collector = GACollector(ga_env, solve_steps=g.solve_steps)
    breeding = torch.Generator().manual_seed(cfg.seed + 1)
    population = fitness = None

    steps = run = problems = solved = generations = 0
    start = time.perf_counter()
    pbar = tqdm.tqdm(total=cfg.convergence.max_steps, unit="step", file=sys.stderr)  # stdout: the JSON line
    td = env.reset()
    while steps < cfg.convergence.max_steps and run < cfg.convergence.window:
        # (a) greedy, one step at a time with the online TTD update
        td, next_td = env.step_and_maybe_reset(greedy(td))
        loss(td)  # one step of Table 1
        steps, run = steps + 1, run + 1
        pbar.update(1)
        if not bool(td.get(("next", "terminated"))):
            td = next_td
            continue
        # (b) a local problem: the GA starts from the restart pose the env has just reset to
        problems += 1
        collector.set_start(env.base_env.snapshot())
        winner = None
        for _ in range(g.max_generations):
            population = ga.new_population(loss.q.detach(), population, fitness, g, breeding,
                                           n_base=env.base_env.n_base_actions)
            collector.set_population(population)
            gen = collector.next()  # one generation: trajectories [P, T] with mask, fitness [P]
            generations += 1
            hit = gen["solved"].nonzero()
            ran = int(hit[0]) + 1 if len(hit) else g.population  # one robot stops at the first solver
            # ... and at the budget: it runs the chromosomes one after another, so keep the steps that fit
            executed = gen["executed"][:ran]
            left = cfg.convergence.max_steps - steps - (executed.cumsum(0) - executed)  # budget left at each
            kept = left.clamp(min=0).minimum(executed)
            traj = gen["trajectory"][:ran]
            traj.set("mask", traj.get("mask") & (torch.arange(traj.shape[1]) < kept[:, None]))
            loss(traj)  # in order; the solver's window stays open (its last step is not done)
            steps += int(kept.sum())
            pbar.update(int(kept.sum()))
            fitness = gen["fitness"]
            if len(hit) and int(kept[-1]) == int(executed[-1]):  # the solver ran in full
                winner = {k: v[ran - 1:ran] for k, v in ga_env.base_env.snapshot().items()}
                break
            if steps >= cfg.convergence.max_steps:
                break
        if winner is not None:  # (c) the robot carries on from where the solver left it
            solved += 1
            td = env.reset(snapshot=winner)
        else:  # given up: back on the path, the greedy policy tries again from there
            env.base_env.rewind(cfg.env.restart_back)
            td = env.reset(snapshot=env.base_env.snapshot())
        run = 0
        pbar.set_postfix(local_problems=problems, solved=solved, generations=generations, refresh=False)
    pbar.close()

    summary = {"script": "ga_rl", "steps": steps, "converged": run >= cfg.convergence.window,
               "local_problems": problems, "solved": solved, "generations": generations,
               "wall_s": round(time.perf_counter() - start, 2)}
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        torch.save(loss.q.detach().clone(), Path(args.out) / "q_table.pt")
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
