"""GA exploration as a TorchRL collector (paper §3–4, protocol §5): each batch is one generation, the
chromosomes of a population run side by side in the batched env from one common start state."""

from __future__ import annotations

import warnings
from collections import OrderedDict
from typing import Callable, Iterator

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

with warnings.catch_warnings():  # torchrl 0.15 warns about its own WeightUpdaterBase when the module loads
    warnings.filterwarnings("ignore", message=".*WeightUpdaterBase.*", category=DeprecationWarning)
    from torchrl.collectors import BaseCollector

from .policy import PopulationPolicy

__all__ = ["rollout_until_all_done", "rollout_groups_until_all_done", "GACollector", "generation_fitness",
           "generations_together"]


@torch.no_grad()
def rollout_until_all_done(env: EnvBase, policy, td: TensorDictBase, max_steps: int) -> TensorDictBase:
    """What ``env.rollout(max_steps, policy, auto_reset=False, tensordict=td, break_when_all_done=True)``
    returns for a batched env [P] -- every robot steps until all are done, a row that is done repeats
    its last step -- built by stacking the steps once and padding the done rows at the end instead of
    a ``td.where`` over every row at every step (the same keys, values and random draws)."""
    return rollout_groups_until_all_done(env, policy, td, max_steps, int(env.batch_size[0]))[0]  # one group


@torch.no_grad()
def rollout_groups_until_all_done(env: EnvBase, policy, td: TensorDictBase, max_steps: int,
                                  group: int) -> list[TensorDictBase]:
    """For a batched env [G·N] made with G ``seeds`` (its robots in G groups of N = ``group``, each the
    batch of an N-robot env): what :func:`rollout_until_all_done` returns for each group's env alone,
    G trajectories [N, T_g]. Each group steps until all its robots are done (or ``max_steps``), as its
    env alone steps, and then idles (``set_idle``: it draws nothing more) while the others go on. One
    group (``group`` the batch) is :func:`rollout_until_all_done`, any env.

    In an env that can stand its robots (``set_standing``: a
    :class:`~torch_garl.rules.env.Nomad200Env`, transformed or not) a robot stands from the step
    after its first done step to the end: its later steps are the padding, so its
    body and its sonar cast are not simulated for them, while it draws its sonar noise as before,
    which keeps every other robot's steps those it takes beside it going. Each robot is then left
    as it was at its first done step, and a ``reset()`` after the rollout restarts it from there."""
    td = env.maybe_reset(td)
    B = int(env.batch_size[0])
    G = B // group
    base = getattr(env, "base_env", env)
    stand = hasattr(base, "set_standing")  # (one group: any env, no idling; a robot done stands in a Nomad200Env)
    steps, running = [], torch.ones(B, dtype=torch.bool)
    last = torch.full((B,), max_steps - 1)  # the step each row is padded from: its first done step
    length = torch.full((G,), max_steps)  # the steps each group runs
    going = torch.ones(G, dtype=torch.bool)
    try:
        for t in range(max_steps):
            td = env.step(policy(td))
            steps.append(td)
            done = td.get(("next", "done")).reshape(B)
            first = running & done  # (the rows done for the first time)
            last = torch.where(first, t, last)
            newly = bool(first.any())
            running &= ~done
            ended = going & ~running.reshape(G, group).any(1)
            if t == max_steps - 1:
                break
            if newly and stand:
                base.set_standing((~running).numpy())
            if ended.any():
                length[ended] = t + 1
                going &= ~ended
                if not going.any():
                    break
                base.set_idle((~going).numpy())
            td = env.step_mdp(td)
    finally:
        if stand:
            base.set_standing(np.zeros(B, dtype=bool))
        if G > 1:
            base.set_idle(np.zeros(G, dtype=bool))
    traj = torch.stack(steps, 1)  # [G·N, T]
    out = []
    for g in range(G):
        rows, T = slice(g * group, (g + 1) * group), int(length[g])
        part = traj[rows, :T].apply(lambda x: x.contiguous(), batch_size=[group, T])  # as the group's own stack
        pick = torch.minimum(torch.arange(T)[None, :], last[rows, None])  # [N, T]
        if bool((pick < torch.arange(T)).any()):
            index = torch.arange(group)[:, None]
            part = part.apply(lambda x: x[index, pick], batch_size=[group, T])
        out.append(part.refine_names(..., "time"))
    return out


def generation_fitness(terminated: torch.Tensor, solve_steps: int):
    """The outcome of a generation from its failure flags ``terminated`` [P, T] (T ≤ ``solve_steps``).

    Returns (fitness [P] float = the steps a chromosome controlled the robot before its first failure,
    or ``solve_steps`` if it never failed; executed [P] long = the steps it ran, its failing step
    included; solved [P] bool = it ran ``solve_steps`` steps without a failure)."""
    P, T = terminated.shape
    failed = terminated.any(1)
    first = torch.where(failed, terminated.float().argmax(1), torch.full((P,), T - 1))
    executed = first + 1
    solved = ~failed & (executed >= solve_steps)
    fitness = torch.where(failed, first, executed).float()
    return fitness, executed, solved


@torch.no_grad()
def generations_together(env: EnvBase, populations: list[torch.Tensor], starts: list[dict],
                         solve_steps: int) -> list[TensorDict]:
    """What :meth:`GACollector.rollout` returns for each of G populations [N, S] (one start state each,
    a ``Nomad200Env.snapshot``) in its own N-robot env, all evaluated in one batched ``env`` [G·N] made
    with G ``seeds``: group g runs population g from ``starts[g]``, drawing from its generator (set it
    to the state of that population's own env) what that env would draw. One generation TensorDict each."""
    G, N = len(populations), int(populations[0].shape[0])
    if int(env.batch_size[0]) != G * N or env.base_env.group_size != N or any(p.shape[0] != N for p in populations):
        raise ValueError(f"generations_together: {G} populations of {N} need an env of {G} groups of {N} robots, "
                         f"found {tuple(env.batch_size)} in groups of {env.base_env.group_size}")
    snapshot = {k: np.concatenate([np.repeat(np.asarray(s[k]), N, axis=0) if len(s[k]) == 1 else np.asarray(s[k])
                                   for s in starts]) for k in starts[0]}
    td0 = env.reset(snapshot=snapshot)
    policy = PopulationPolicy(torch.cat(populations))
    return [_generation(traj, solve_steps) for traj in rollout_groups_until_all_done(env, policy, td0, solve_steps, N)]


def _generation(traj: TensorDictBase, solve_steps: int) -> TensorDict:
    """The generation TensorDict of a population's trajectory [N, T] (see :class:`GACollector`): its
    fitness, executed steps and solvers (:func:`generation_fitness`), the steps each ran as ``mask``."""
    fitness, executed, solved = generation_fitness(traj.get(("next", "terminated")).squeeze(-1), solve_steps)
    traj.set("mask", torch.arange(traj.shape[1])[None, :] < executed[:, None])
    return TensorDict({"trajectory": traj, "fitness": fitness, "executed": executed, "solved": solved},
                      batch_size=traj.shape[:1], device=traj.device)


class GACollector(BaseCollector):
    """A TorchRL collector that yields one GA generation per batch.

    Chromosome i of the population [P, S] drives robot i of the batched ``env`` (batch [P], one copy
    of the world each), all from the common start state, each until it fails or reaches
    ``solve_steps``. A batch is a TensorDict of batch [P] with

    | key | shape | meaning |
    |---|---|---|
    | ``trajectory`` | [P, T] | the steps of each chromosome (``env.rollout`` layout, ``next`` nested); ``mask`` marks the steps it executed (a prefix; T ≤ ``solve_steps``) |
    | ``fitness`` | [P] float | steps before the first failure, or ``solve_steps`` (:func:`generation_fitness`) |
    | ``executed`` | [P] long | steps run, the failing step included |
    | ``solved`` | [P] bool | ran ``solve_steps`` steps without a failure |

    The GA sets the next population with :meth:`set_population` between batches (the population is
    the policy's "weights"), and the start state with :meth:`set_start`. Robots stop counting at their
    first failure; until all have failed or ``solve_steps`` are reached the batch goes on as
    ``env.rollout(..., break_when_all_done=True)`` steps it, exactly (in a ``Nomad200Env`` a robot past
    its first failure stands meanwhile, its noise drawn: :func:`rollout_groups_until_all_done`).

    Args:
        env (EnvBase): a batched env [P] whose observations carry the RL ``state`` (e.g.
            ``make_env(batch_size=(P,))``).
        population (torch.Tensor, optional): [P, S] long, one action of A* per state for each
            chromosome. Defaults to ``None``: set one with :meth:`set_population` before collecting.

    Keyword Args:
        solve_steps (int): the steps a chromosome must run without a failure to solve the problem.
        start (dict, optional): the common start state, a ``Nomad200Env.snapshot`` (one row fills every
            robot). Defaults to ``None``: ``env.reset()``'s start poses.
        max_generations (int, optional): the batches the iterator yields; ``-1`` for no end.
            Defaults to ``-1``.
        pre_collect_hook (callable, optional): called before each batch. Defaults to ``None``.
        post_collect_hook (callable, optional): called with each batch. Defaults to ``None``.

    Examples:
        >>> import torch
        >>> from torch_garl import make_env
        >>> from torch_garl.rules.ga_collector import GACollector
        >>> env = make_env("training", batch_size=(4,), seed=0)
        >>> straight = torch.full((4, 220), 4)  # action 4 of A: 0 deg/s in every state
        >>> collector = GACollector(env, straight, solve_steps=20, max_generations=2)
        >>> for gen in collector:
        ...     print(gen["trajectory"].shape, gen["executed"].tolist(), bool(gen["solved"].all()))
        ...     collector.set_population(torch.randint(9, (4, 220), generator=torch.Generator().manual_seed(0)))
        torch.Size([4, 20]) [20, 20, 20, 20] True
        ...
        >>> collector.generations
        2
    """

    def __init__(self, env: EnvBase, population: torch.Tensor | None = None, *, solve_steps: int,
                 start: dict | None = None, max_generations: int = -1,
                 pre_collect_hook: Callable[[], None] | None = None,
                 post_collect_hook: Callable[[TensorDictBase], None] | None = None):
        super().__init__(pre_collect_hook=pre_collect_hook, post_collect_hook=post_collect_hook)
        if len(env.batch_size) != 1:
            raise ValueError(f"GACollector: the env must be batched [P] (one robot per chromosome), "
                             f"found batch size {tuple(env.batch_size)}")
        if int(solve_steps) < 1:
            raise ValueError(f"GACollector: solve_steps must be >= 1, found {solve_steps}")
        self.env = env
        self.solve_steps = int(solve_steps)
        self.max_generations = int(max_generations)
        self.policy = PopulationPolicy(torch.zeros(0, dtype=torch.long) if population is None else population)
        if population is not None:
            self.set_population(population)
        self.start = start
        self.generations = 0
        self.n_robots = int(env.batch_size[0])
        self.frames_per_batch = self.requested_frames_per_batch = self.n_robots * self.solve_steps
        self.total_frames = -1 if self.max_generations < 0 else self.max_generations * self.frames_per_batch

    @property
    def population(self) -> torch.Tensor:
        """The population [P, S] the next batch evaluates."""
        return self.policy.population

    def set_population(self, population: torch.Tensor) -> None:
        """Evaluate ``population`` [P, S] (long, one action of A* per state) in the next batch."""
        P = int(self.env.batch_size[0])
        if population.dim() != 2 or population.shape[0] != P:
            raise ValueError(f"GACollector: the population must be [P={P}, S] (one chromosome per robot of "
                             f"the env), found {list(population.shape)}")
        self.policy.population = population

    def set_start(self, start: dict | None) -> None:
        """The common start state of the next batches: an env snapshot (one row fills all robots), or
        None for ``env.reset()``."""
        self.start = start

    @torch.no_grad()
    def rollout(self) -> TensorDict:
        """Evaluate the current population once; returns the generation TensorDict (see the class)."""
        if self.policy.population.numel() == 0:
            raise RuntimeError("GACollector: no population to evaluate; call set_population first")
        td0 = self.env.reset() if self.start is None else self.env.reset(snapshot=self.start)
        traj = rollout_until_all_done(self.env, self.policy, td0, self.solve_steps)
        self.generations += 1
        return _generation(traj, self.solve_steps)

    def iterator(self) -> Iterator[TensorDictBase]:
        while self.max_generations < 0 or self.generations < self.max_generations:
            if self.pre_collect_hook is not None:
                self.pre_collect_hook()
            gen = self.rollout()
            if self.post_collect_hook is not None:
                self.post_collect_hook(gen)
            yield gen

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        return self.env.set_seed(seed, static_seed=static_seed)

    def state_dict(self) -> OrderedDict:
        """The population and the generation count (the env's generator is the env's own state)."""
        return OrderedDict(population=self.policy.population.clone(), generations=self.generations)

    def load_state_dict(self, state_dict: OrderedDict) -> None:
        population = state_dict["population"]
        if population.numel():
            self.set_population(population.clone())
        self.generations = int(state_dict["generations"])

    def shutdown(self, timeout: float | None = None, close_env: bool = False, raise_on_error: bool = True) -> None:
        """Nothing runs in the background; the env is closed only with ``close_env=True`` (a learner
        keeps its GA env for the next local problem)."""
        if close_env and not self.env.is_closed:
            self.env.close(raise_if_closed=raise_on_error)

    def __repr__(self) -> str:
        return f"GACollector(robots={self.n_robots}, solve_steps={self.solve_steps}, generations={self.generations})"
