"""The seeds of one config as one batch: P runs, robot i of one batched env the robot of run i,
each run landing in its own run directory as the run it is alone (issue 31, items 1-2). This file
holds what every batch shares (:class:`BatchRobot`, :class:`RunBatch`) and the TTD batch; GA + RL's
is :mod:`~torch_garl.learners.garl_batch`, DQN's :mod:`~torch_garl.learners.dqn_batch`."""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np
import torch

from ..config import LEARNERS, RunConfig, differing_keys
from ..errors import ConfigError
from ..perception.build import make_learner_env
from ..rules.policy import boltzmann_draw, boltzmann_inverse_cdf, boltzmann_probabilities
from .base import stop_signals
from .ttd import TTDLearner

__all__ = ["BATCHED_LEARNERS", "BatchRobot", "BatchMember", "RunBatch", "TTDBatch", "boltzmann_actions",
           "check_batchable", "set_robot_idle"]

BATCHED_LEARNERS = tuple(name for name, info in LEARNERS.items() if info.batched)  # ttd, ga_rl, dqn
"""The learners whose seeds go as one batch (every registered learner: TTD, GA + RL, DQN)."""


def check_batchable(configs: Sequence[RunConfig]) -> None:
    """Refuse (a :class:`ConfigError`) configs that cannot run as one batch: of more than one learner, of
    a learner that does not batch, or differing in anything but their seeds (one env, one SOM and
    one set of rules serve the batch)."""
    if not configs:
        raise ConfigError("a batch of runs needs at least one config")
    learners = sorted({c.learner for c in configs})
    if len(learners) > 1:
        raise ConfigError(f"learner: a batch's runs must share one learner, found {', '.join(learners)} "
                          f"(batch each learner's seeds apart)")
    if learners[0] not in BATCHED_LEARNERS:
        raise ConfigError(f"learner: only {', '.join(BATCHED_LEARNERS)} runs go as a batch, found {learners[0]} "
                          f"(run its seeds alone)")
    for cfg in configs[1:]:
        differ = differing_keys(cfg, configs[0])
        if differ:
            raise ConfigError(f"seed {cfg.seed}: a batch's configs must differ in their seeds only, found "
                              f"{', '.join(differ)} differing from seed {configs[0].seed}'s")
    seeds = [c.seed for c in configs]
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds: a batch's runs need distinct seeds, found {seeds}")


def boltzmann_actions(policies: Sequence, states: np.ndarray, tables: tuple | None = None) -> np.ndarray:
    """Actions [N]: the draw of Boltzmann policy ``policies[j]`` (a
    :class:`~torch_garl.rules.policy.BoltzmannPolicy`, one a robot) in state ``states[j]``, each as the
    policy draws it alone (its own generator; torch's softmax for a row the float64 draw could get
    otherwise), and that state's temperature cooled as there. ``tables``: (Q [P, S, A], temperatures
    [P, S], rows [N]) as NumPy arrays whose row ``rows[j]`` policy ``j``'s tables are views of (a
    batch's), read and cooled there at once instead of policy by policy."""
    u = torch.cat([torch.rand(1, generator=p.generator) for p in policies]).numpy()
    if tables is None:
        q = np.stack([p.q.detach().numpy()[s] for p, s in zip(policies, states)])
        t = np.array([p.temperature.numpy()[s] for p, s in zip(policies, states)], dtype=np.float32)
    else:
        q_all, t_all, rows = tables
        q, t = q_all[rows, states], t_all[rows, states]  # (copies)
    drawn, sure = boltzmann_draw(q, t, u)
    for j in np.flatnonzero(~sure):
        p, st = policies[j], torch.tensor(states[j])
        probabilities = boltzmann_probabilities(p.q.detach()[st], p.temperature[st])
        drawn[j] = int(boltzmann_inverse_cdf(probabilities, torch.from_numpy(u[j:j + 1])))
    if tables is None:
        for p, s, tj in zip(policies, states, t):
            p.temperature.numpy()[s] = np.maximum(tj * np.float32(p.decay), np.float32(p.floor))
    else:  # (the policies of a batch share their config: one decay and floor)
        t_all[rows, states] = np.maximum(t * np.float32(policies[0].decay), np.float32(policies[0].floor))
    return drawn


def set_robot_idle(env, i: int, idle: bool) -> None:
    """Robot ``i`` of a batch's ``Nomad200Env`` (made with a seed a robot) idles (``idle``: out of the
    pymunk space, no sonar, no draws, its steps no failures) or goes on, the others as they are."""
    flags = env.sim.idle.copy()
    flags[i] = idle
    env.set_idle(flags)


class BatchRobot:
    """What makes a learner a run of a batch (mixed in before the learner's class): its robot is robot
    :attr:`index` of the batch's env, and its checkpoint holds that robot's row of the env and its
    generator (while :attr:`in_batch_env`), and torch's generator as the run alone would hold it, so
    that a solo ``train --resume`` goes on from it."""

    def __init__(self, cfg, run_dir=None, progress=None):
        super().__init__(cfg, run_dir, progress)
        self.torch_rng = torch.get_rng_state()  # torch's global generator, as the run alone holds it
        self.batch_env = None
        self.index = 0

    def attach(self, env, index: int) -> None:
        """Take robot ``index`` of the batched env ``env`` (a TransformedEnv over a ``Nomad200Env`` made with ``seeds``)."""
        self.batch_env, self.index = env, index

    @property
    def in_batch_env(self) -> bool:
        """Whether the run's robot is now the batch env's (else its own one-robot env's)."""
        return self.batch_env is not None

    loaded = False
    """Whether a state was loaded into the run (:meth:`load_state_dict`: its checkpoint, or another run's
    learned state it adopted, ``train --from``): its robot is then its own env's, which the batch puts in
    its row."""

    def _load_state(self, state: dict) -> None:
        super()._load_state(state)
        self.torch_rng = torch.get_rng_state()  # (the checkpoint's: the run alone's)
        self.loaded = True

    def state_dict(self) -> dict:
        state = super().state_dict()
        if self.batch_env is not None:
            state["torch_rng"] = self.torch_rng
        if self.in_batch_env:
            base, i = self.batch_env.base_env, self.index
            state["env"] = {k: torch.as_tensor(v[i:i + 1].copy()) for k, v in base.snapshot().items()}
            state["env_rng"] = base.rng_state(robot=i)
        return state

    def clean_step(self) -> None:
        if self.cfg.convergence.every_world:
            self.clean_room_steps[self.batch_env.base_env.step_room[self.index]] += 1


class BatchMember(BatchRobot, TTDLearner):
    """A TTD run whose robot is robot :attr:`index` of a :class:`TTDBatch`'s env: the batch steps it, and
    the run learns from each step as :meth:`~torch_garl.learners.ttd.TTDLearner.step` would
    (:meth:`~torch_garl.learners.tabular.TabularLearner.learn_step`, ``before_step``, ``after_step``).
    Its own one-robot env is never stepped."""


class RunBatch:
    """What every batch shares: P runs (configs that differ in their seeds only) as one batched env of P
    robots, Q [P, S, A] one tensor with the members' own tables views of its rows, the run loop, and
    Ctrl-C / SIGTERM. Subclasses step it (:meth:`step`). A run that converges or spends its budget ends
    there (its files written, as alone) and its robot idles in the batch, changing nothing of the others.

    Args:
        members: the runs, in robot order (:class:`BatchRobot` learners, not yet stepped).
    """

    def __init__(self, members: Sequence[BatchRobot]):
        check_batchable([m.cfg for m in members])
        self.members = list(members)
        first = self.members[0]
        P = len(self.members)
        self.env = make_learner_env(first.cfg, first.som, first.advice, batch_size=(P,),
                                    seeds=[m.cfg.seed for m in self.members])
        self._share()
        for i, m in enumerate(self.members):
            m.attach(self.env, i)
        self.td = self.env.reset()
        for i, m in enumerate(self.members):  # a run gone on from its checkpoint: its robot where it left it
            if m.loaded:
                if m.in_batch_env:
                    self.give_back(i)
                else:  # (a GA + RL run in a GA phase: its robot in its own env until the phase ends)
                    set_robot_idle(self.env.base_env, i, True)
        self.running = np.array([not m.done for m in self.members])
        self.summaries: list[dict | None] = [None] * P
        self._stop = False

    def stop(self) -> None:
        """Stop every running run after this step (Ctrl-C, SIGTERM): each saves a checkpoint and says ``stopped``."""
        self._stop = True

    def _on_signal(self, signum, frame) -> None:
        self.stop()

    def run(self, progress=None) -> list[dict]:
        """Step the batch until every run has ended (or :meth:`stop`); returns the summaries in robot order.
        ``progress``: called as ``progress(steps, figures)`` with the runs' robot steps so far, about every
        100 steps a robot, as a run's progress callback is (``train``'s bar)."""
        t0 = time.perf_counter()
        every, last = 100 * len(self.members), 0
        with stop_signals(self._on_signal):  # (the stopped runs' ending too: see stop_signals)
            while self.running.any() and not self._stop:
                self.step(t0)
                if progress is not None:
                    steps = sum(m.steps for m in self.members)
                    if steps - last >= every:
                        progress(steps, {"runs": f"{int(self.running.sum())} running of {len(self.members)}"})
                        last = steps
            for i in np.flatnonzero(self.running):  # stopped
                self.members[i].stop()
                self._end(i, t0)
        return self.summaries

    def give_back(self, i: int) -> None:
        """Put run ``i``'s robot, from its own env (state, generator, observation: a GA + RL run whose
        local problem has ended, a run gone on from its checkpoint), into row ``i`` of the
        batch's env and of the batch's tensordict."""
        m = self.members[i]
        own, base = m.env.base_env, self.env.base_env
        mask = torch.zeros(len(self.members), 1, dtype=torch.bool)
        mask[i] = True
        base.reset(self.td.empty().set("_reset", mask), snapshot=own.snapshot())  # (its row goes again)
        base.set_rng_state(own.rng_state(), robot=i)
        for key in m.td.keys(include_nested=True, leaves_only=True):
            if key in self.td.keys(include_nested=True, leaves_only=True):
                self.td.get(key)[i] = m.td.get(key)

    def _end(self, i: int, t0: float) -> None:
        m = self.members[i]
        m.wall_s += time.perf_counter() - t0
        self._own_tensors(m)  # its own tensors again: the batch's rows are left to the idle robot
        self.summaries[i] = m.finish()
        self.running[i] = False
        set_robot_idle(self.env.base_env, i, True)  # its robot costs no physics and no sonar from here on

    def _share(self) -> None:
        """Make what the runs learn one tensor, each run's own a view of its row: Q [P, S, A] of the
        tabular learners (:attr:`q`)."""
        self.q = torch.stack([m.loss.q.detach() for m in self.members])  # [P, S, A]
        for i, m in enumerate(self.members):
            m.loss.q.data = self.q[i]

    def _own_tensors(self, m) -> None:
        """Give an ended run its own copies of what it shares with the batch (:meth:`_share`)."""
        m.loss.q.data = m.loss.q.data.clone()

    def env_step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One step of the batch's env with ``action`` [P]; returns its reward, terminated, done and next
        state, each [P] (the tensordict of the next step kept in :attr:`td`)."""
        td = self.td
        td.set("action", torch.from_numpy(np.asarray(action)))
        td, self.td = self.env.step_and_maybe_reset(td)
        nxt = td.get("next")
        return tuple(nxt.get(k).numpy().reshape(-1) for k in ("reward", "terminated", "done", "state"))

    def step(self, t0: float) -> None:  # pragma: no cover - abstract
        """One tick of the batch: every running run takes its next step (and ends if it is done)."""
        raise NotImplementedError


class TTDBatch(RunBatch):
    """P TTD runs (:class:`BatchMember`, configs that differ in their seeds only) as one batched env of
    P robots. Q [P, S, A] and the temperatures [P, S] are one tensor each, the members' own tables views
    of their rows; each robot has its own TTD window, Boltzmann generator and env generator (start
    poses, sonar noise), and its own step budget. A run that converges or spends its budget ends there
    (its files written, as alone) and its robot idles in the batch, changing nothing of the others.

    Args:
        members: the runs, in robot order (``BatchMember`` instances, not yet stepped).
    """

    def __init__(self, members: Sequence[BatchMember]):
        super().__init__(members)
        self.temperature = torch.stack([m.explore.temperature for m in self.members])  # [P, S]
        for i, m in enumerate(self.members):
            m.explore.temperature = self.temperature[i]

    def _own_tensors(self, m) -> None:
        super()._own_tensors(m)
        m.explore.temperature = m.explore.temperature.clone()

    def actions(self, states: np.ndarray) -> np.ndarray:
        """Actions [P] for states [P]: greedy for a run in a greedy trial (and an idle robot), else its
        Boltzmann draw, each as its policy draws it alone (its own generator; torch's softmax for a row
        the float64 draw could get otherwise)."""
        q = self.q.numpy()
        action = torch.from_numpy(q[np.arange(len(states)), states]).argmax(-1).numpy()  # as GreedyPolicy
        e = np.flatnonzero([self.running[i] and not m.in_trial for i, m in enumerate(self.members)])
        if len(e):
            action[e] = boltzmann_actions([self.members[i].explore for i in e], states[e],
                                          tables=(q, self.temperature.numpy(), e))
        return action

    def step(self, t0: float) -> None:
        """One step of every robot; each running run learns from its own (and ends if it is done)."""
        td = self.td
        states = td.get("state").numpy().copy()
        for i in np.flatnonzero(self.running):
            self.members[i].before_step(int(states[i]))
        action = self.actions(states)
        reward, terminated, done, next_state = self.env_step(action)
        for i in np.flatnonzero(self.running):
            m = self.members[i]
            failed = bool(terminated[i])
            m.learn_step(int(states[i]), int(action[i]), float(reward[i]), int(next_state[i]), failed, bool(done[i]))
            m.after_step(failed)
            m.periodic(t0)
            if m.done:
                self._end(i, t0)
