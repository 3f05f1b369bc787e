"""The seeds of one GA + RL config as one batch (issue 31, items 1-2): the greedy steps of P runs as one
batched env of P robots, each run's GA phase as alone, each run landing in its own run directory as
the run it is alone."""

from __future__ import annotations

import numpy as np
import torch

from .batch import BatchRobot, RunBatch
from .garl import GARLLearner

__all__ = ["GARLBatchMember", "GARLBatch"]


class GARLBatchMember(BatchRobot, GARLLearner):
    """A GA + RL run whose robot is robot :attr:`index` of a :class:`GARLBatch`'s env while it runs
    greedy: the batch steps it there and the run learns from each step as
    :meth:`~torch_garl.learners.garl.GARLLearner.step` would
    (:meth:`~torch_garl.learners.tabular.TabularLearner.learn_step`,
    :meth:`~torch_garl.learners.garl.GARLLearner.after_greedy_step`). At a local problem the robot,
    with its generator, is taken into the run's own one-robot env (:meth:`take_robot`), where the GA
    phase runs exactly as alone (its own GA env and generators); when the problem ends it goes back to
    its row of the batch's env (:meth:`GARLBatch.give_back`) where the run alone would have it."""

    @property
    def in_batch_env(self) -> bool:
        return self.batch_env is not None and self.phase == "greedy"

    def take_robot(self) -> None:
        """Put robot :attr:`index` of the batch's env (its state and its generator) into the run's own env."""
        base, i = self.batch_env.base_env, self.index
        row = {k: v[i:i + 1].copy() for k, v in base.snapshot().items()}
        self.env.base_env.set_rng_state(base.rng_state(robot=i))
        self.td = self.env.reset(snapshot=row)

    def _start_problem(self) -> None:
        if self.batch_env is not None:
            self.take_robot()  # the GA phase runs in the run's own env, as alone
        super()._start_problem()


class GARLBatch(RunBatch):
    """P GA + RL runs (:class:`GARLBatchMember`, configs that differ in their seeds only) in one batched
    env of P robots. Each tick, every run in its greedy phase takes one greedy step (one batched env
    step for them all; Q [P, S, A] one tensor, the members' tables views of its rows) and every run in
    its GA phase runs one generation as alone (its own GA env, population and generators, torch's
    generator its own), its robot idling in the batch's env meanwhile; when its local problem ends the
    robot is put back in its row of the batch's env as the run alone has it (:meth:`give_back`). Each
    run keeps its own seed's random streams and step budget; a run that converges or spends its budget
    ends there (its files written, as alone) and its robot idles, changing nothing of the others.

    Args:
        members: the runs, in robot order (``GARLBatchMember`` instances, not yet stepped).
    """

    def give_back(self, i: int) -> None:
        """Put run ``i``'s robot, from its own env (state, generator, observation), into row ``i`` of the
        batch's env and of the batch's tensordict."""
        m = self.members[i]
        own, base = m.env.base_env, self.env.base_env
        mask = torch.zeros(len(self.members), 1, dtype=torch.bool)
        mask[i] = True
        base.reset(self.td.empty().set("_reset", mask), snapshot=own.snapshot())
        base.set_rng_state(own.rng_state(), robot=i)
        for key in m.td.keys(include_nested=True, leaves_only=True):
            if key in self.td.keys(include_nested=True, leaves_only=True):
                self.td.get(key)[i] = m.td.get(key)

    def step(self, t0: float) -> None:
        """One tick: a greedy step of every run in its greedy phase, then a generation of every run in its GA phase."""
        greedy = [i for i in np.flatnonzero(self.running) if self.members[i].phase == "greedy"]
        ga = [i for i in np.flatnonzero(self.running) if self.members[i].phase == "ga"]
        if greedy:
            self._greedy_step(greedy, t0)
        for i in ga:
            self._generation(i, t0)

    def _greedy_step(self, rows: list[int], t0: float) -> None:
        """One step of the batch's env, greedy for every robot (an idle one's too); runs ``rows`` learn from theirs."""
        td = self.td
        states = td.get("state").numpy().copy()
        action = torch.from_numpy(self.q.numpy()[np.arange(len(states)), states]).argmax(-1)  # as GreedyPolicy
        td.set("action", action)
        td, self.td = self.env.step_and_maybe_reset(td)
        nxt = td.get("next")
        action = action.numpy()
        reward = nxt.get("reward").numpy().reshape(-1)
        terminated = nxt.get("terminated").numpy().reshape(-1)
        done = nxt.get("done").numpy().reshape(-1)
        next_state = nxt.get("state").numpy().reshape(-1)
        for i in rows:
            m = self.members[i]
            failed = bool(terminated[i])
            m.run_states.append(int(states[i]))
            m.learn_step(int(states[i]), int(action[i]), float(reward[i]), int(next_state[i]), failed, bool(done[i]))
            m.after_greedy_step(failed)  # (a local problem takes the robot into the run's own env)
            m.periodic(t0)
            if m.done:
                self._end(i, t0)

    def _generation(self, i: int, t0: float) -> None:
        """One generation of run ``i``, as alone (torch's generator its own meanwhile); its robot comes
        back to the batch's env when the local problem ends."""
        m = self.members[i]
        batch_rng = torch.get_rng_state()
        torch.set_rng_state(m.torch_rng)
        try:
            m.step()
        finally:
            m.torch_rng = torch.get_rng_state()
            torch.set_rng_state(batch_rng)
        if m.phase == "greedy":
            self.give_back(i)
        m.periodic(t0)
        if m.done:
            self._end(i, t0)
