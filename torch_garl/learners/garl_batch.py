"""The seeds of one GA + RL config as one batch (issue 31, items 1-2): the greedy steps of P runs as one
batched env of P robots, the generations of the runs in a GA phase together as one batched env of
their populations, each run landing in its own run directory as the run it is alone."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Sequence

import numpy as np
import torch

from ..perception.build import make_learner_env
from .batch import BatchRobot, RunBatch, boltzmann_actions, set_robot_idle
from .garl import GA_SEED_OFFSET, GARLLearner, ga_run_config
from .local_problems import Evaluation, evaluate_populations

__all__ = ["GARLBatchMember", "GARLBatch"]


class GARLBatchMember(BatchRobot, GARLLearner):
    """A GA + RL run whose robot is robot :attr:`index` of a :class:`GARLBatch`'s env while it runs
    greedy: the batch steps it there and the run learns from each step as
    :meth:`~torch_garl.learners.garl.GARLLearner.step` would
    (:meth:`~torch_garl.learners.tabular.TabularLearner.learn_step`,
    :meth:`~torch_garl.learners.garl.GARLLearner.after_greedy_step`). At a local problem the robot,
    with its generator, is taken into the run's own one-robot env (:meth:`take_robot`), where the GA
    phase runs exactly as alone (its own generators; its generations evaluated together with other
    runs' by the batch, or in its own GA env); when the problem ends it goes back to its row of the
    batch's env (:meth:`GARLBatch.give_back`) where the run alone would have it."""

    @property
    def in_batch_env(self) -> bool:
        return self.batch_env is not None and self.phase != "ga"

    def take_robot(self) -> None:
        """Put robot :attr:`index` of the batch's env (its state and its generator) into the run's own env."""
        base, i = self.batch_env.base_env, self.index
        row = {k: v[i:i + 1].copy() for k, v in base.snapshot().items()}
        self.env.base_env.set_rng_state(base.rng_state(robot=i))
        self.td = self.env.reset(snapshot=row)
        set_robot_idle(base, i, True)  # (its row of the batch's env idles until the robot comes back)

    def _start_problem(self) -> None:
        if self.batch_env is not None:
            self.take_robot()  # the GA phase runs in the run's own env, as alone
        super()._start_problem()

    solver_end: dict | None = None  # the run's generation evaluated in a batch: its robots' state after its last pass

    def _solver_end(self, first: int) -> dict:
        if self.solver_end is None:
            return super()._solver_end(first)
        return {k: v[first:first + 1] for k, v in self.solver_end.items()}

    @contextmanager
    def own_torch_rng(self):
        """Torch's global generator the run's own (as alone) inside the block, the batch's again after it."""
        batch_rng = torch.get_rng_state()
        torch.set_rng_state(self.torch_rng)
        try:
            yield
        finally:
            self.torch_rng = torch.get_rng_state()
            torch.set_rng_state(batch_rng)


class GARLBatch(RunBatch):
    """P GA + RL runs (:class:`GARLBatchMember`, configs that differ in their seeds only) in one batched
    env of P robots. Each tick, every run in its greedy phase takes one greedy step (one batched env
    step for them all; Q [P, S, A] one tensor, the members' tables views of its rows), then, once no
    run is greedy or one has waited :attr:`max_wait` ticks, every run in its GA phase runs one
    generation, their populations evaluated together (:meth:`_generations`) in one env of G groups of
    ``ga.population`` robots, group g the GA env of the g-th of them (its generator's state, its draws,
    its start state, its robots' stops; a group whose robots have all stopped idles), each pass of a
    run as its GA env alone runs it; the runs learn from their own generations as alone (torch's
    generator their own). A run's robot idles in the batch's env meanwhile; when its local problem
    ends the robot is put back in its row of the batch's env as the run alone has it
    (:meth:`give_back`). Each run keeps its own seed's random streams and step budget; a run that
    converges or spends its budget ends there (its files written, as alone) and its robot idles,
    changing nothing of the others.

    Args:
        members: the runs, in robot order (``GARLBatchMember`` instances, not yet stepped).
    """

    max_wait = 50
    """Ticks a run in its GA phase may wait for others to enter theirs before its next generation runs:
    generations evaluated together cost less than one after another, while a run that waits ends
    later. A run waits only while it would still end before the run projected to end last (each
    run's ticks so far per robot step, :meth:`_may_wait`), and never when no run is greedy. Which runs
    go together changes no run: each is the run alone whatever the schedule."""

    def __init__(self, members: Sequence[GARLBatchMember]):
        super().__init__(members)
        self.ga_envs: dict[int, object] = {}  # G -> the env of G runs' generations together, made when first needed
        self.together: list[int] = []  # the runs whose generations each round evaluated together (their number)
        self.waited = np.zeros(len(self.members), dtype=np.int64)  # ticks each run in a GA phase has waited
        self.worked = np.zeros(len(self.members), dtype=np.int64)  # ticks each run took a step or a generation in
        self.tick = 0
        self.confirming = {i for i, m in enumerate(self.members) if m.cfg.convergence.confirm_steps}  # (hold tables)

    def step(self, t0: float) -> None:
        """One tick: a greedy step of every run in its greedy phase, then a generation of every run in its
        GA phase (a run that met a local problem in this tick's greedy step among them)."""
        self.tick += 1
        greedy = [i for i in np.flatnonzero(self.running) if self.members[i].phase != "ga"]  # (exploring ones too)
        self.worked[greedy] += 1
        if greedy:
            self._greedy_step(greedy, t0)
        ga = [i for i in np.flatnonzero(self.running) if self.members[i].phase == "ga"]
        if ga and (len(ga) == int(self.running.sum()) or not self._may_wait(ga)):
            self.waited[ga] = 0
            self.worked[ga] += 1
            self._generations(ga, t0)
        elif ga:
            self.waited[ga] += 1

    def _may_wait(self, ga: list[int]) -> bool:
        """Whether the runs ``ga`` (in a GA phase, none yet for :attr:`max_wait` ticks) may wait another
        tick: each would still end before the run projected to end last, a run's end projected from
        its ticks of work so far per robot step."""
        if self.waited[ga].max() >= self.max_wait:
            return False
        running = np.flatnonzero(self.running)
        steps = np.array([self.members[i].steps for i in running], dtype=np.float64)
        left = np.array([self.members[i].cfg.convergence.max_steps for i in running]) - steps
        end = dict(zip(running.tolist(), self.tick + left * self.worked[running] / np.maximum(steps, 1.0)))
        last = max(end.values())
        return all(end[i] + 1 < last for i in ga)

    def _greedy_step(self, rows: list[int], t0: float) -> None:
        """One step of the batch's env, greedy for every robot (an idle one's too) but those of runs
        ``rows`` exploring between greedy trials (``ga.explore``: each its own Boltzmann draw, as
        alone); runs ``rows`` learn from theirs."""
        states = self.td.get("state").numpy().copy()
        rows_q = self.q.numpy()[np.arange(len(states)), states]  # [P, A]
        for i in self.confirming.intersection(rows):  # convergence.confirm_steps: a greedy run past its window
            m = self.members[i]  # ... acts by the table it held there
            if m.phase == "greedy":
                m.hold_greedy_table()
                if m.held is not None:
                    rows_q[i] = m.held.numpy()[states[i]]
        action = torch.from_numpy(rows_q).argmax(-1).numpy()  # as GreedyPolicy
        exploring = [i for i in rows if self.members[i].phase == "explore"]
        if exploring:
            action[exploring] = boltzmann_actions([self.members[i].explore for i in exploring], states[exploring])
        reward, terminated, done, next_state = self.env_step(action)
        for i in rows:
            m = self.members[i]
            failed = bool(terminated[i])
            m.learn_step(int(states[i]), int(action[i]), float(reward[i]), int(next_state[i]), failed, bool(done[i]))
            if m.phase == "explore":
                m.after_explore_step(failed)
            else:
                m.run_states.append(int(states[i]))
                m.after_greedy_step(failed)  # (a local problem takes the robot into the run's own env)
            m.periodic(t0)
            if m.done:
                self._end(i, t0)

    def _generations(self, rows: list[int], t0: float) -> None:
        """One generation of each run ``rows``: their passes evaluated together (:meth:`_evaluate`), then
        each run learns from its own as alone (torch's generator its own); a robot comes back to the
        batch's env when its local problem ends."""
        self.together.append(len(rows))
        members = [self.members[i] for i in rows]
        if len(members) == 1:  # its own GA env, as alone
            with members[0].own_torch_rng():
                members[0].step()
        else:
            evaluations = self._evaluate(members)
            for m, e in zip(members, evaluations):
                with m.own_torch_rng():
                    m._after_evaluation(e.passes, e.fitness, e.solved)
                m.solver_end = None
        for i, m in zip(rows, members):
            if m.phase != "ga":
                self.give_back(i)
            m.periodic(t0)
            if m.done:
                self._end(i, t0)

    def _evaluate(self, members: list[GARLBatchMember]) -> list[Evaluation]:
        """What :meth:`~torch_garl.learners.garl.GARLLearner._evaluate` gives each of ``members``, their
        passes run together: a round evaluates the population of every run that wants another pass in
        one env of that many groups, each group's generator the state of its run's GA env (and back)."""
        evaluations: list[Evaluation | None] = [None] * len(members)
        todo = list(range(len(members)))
        while todo:
            runs = [members[k] for k in todo]
            env = self._ga_env(len(runs))
            base = env.base_env
            N = base.group_size
            for j, m in enumerate(runs):
                base.set_rng_state(m.ga_env.base_env.rng_state(), robot=j * N)
            results = evaluate_populations(env, [m.population for m in runs], [m.start for m in runs],
                                           runs[0].gcfg.solve_steps)
            for j, m in enumerate(runs):
                m.ga_env.base_env.set_rng_state(base.rng_state(robot=j * N))
            ends = None
            for j, (k, result) in enumerate(zip(todo, results)):
                if evaluations[k] is None:
                    evaluations[k] = Evaluation(*result)
                else:
                    evaluations[k].add(*result)
                if evaluations[k].solved.any():  # a solver's robot may carry on from where this pass left it
                    ends = base.snapshot() if ends is None else ends
                    members[k].solver_end = {key: v[j * N:(j + 1) * N].copy() for key, v in ends.items()}
            todo = [k for k in todo if evaluations[k].wants_pass(members[k].gcfg.passes)]
        return evaluations

    def _ga_env(self, G: int):
        """The env of G runs' generations together: G groups of ``ga.population`` robots, each group the
        batch of a run's GA env (made once for each G met)."""
        if G not in self.ga_envs:
            first = self.members[0]
            seeds = [m.cfg.seed for m in self.members[:G]]  # (each round sets the groups' generators)
            self.ga_envs[G] = make_learner_env(ga_run_config(first.cfg), first.som, first.advice,
                                               batch_size=(G * first.gcfg.population,), seed_offset=GA_SEED_OFFSET,
                                               seeds=seeds)
        return self.ga_envs[G]
