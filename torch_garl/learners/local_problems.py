"""The pieces of GA + RL's local problems (paper §4, protocol §5): the record of one local problem
(:class:`LocalProblem`, a row of ``problems.csv``) and the pure steps of a generation that
:class:`~torch_garl.learners.garl.GARLLearner` strings together: evaluate the population from the
common start, find the solver, the runs one robot makes up to it, and which kind of chromosome it was."""

from __future__ import annotations

import dataclasses

import torch
from tensordict import TensorDictBase

from ..config import GAConfig
from ..rules.ga_collector import GACollector, generations_together

__all__ = ["LocalProblem", "Pass", "Evaluation", "end_episode", "evaluate_population", "evaluate_populations",
           "first_solver", "robot_runs", "mark_robot_steps", "solver_outcome", "PROBLEM_FIELDS", "OUTCOMES",
           "PROBLEMS_FILE", "RECURRENT_RADIUS"]


def end_episode(traj, row: int, n: int) -> None:
    """Mark step ``n - 1`` of trajectory ``row`` of ``traj`` [P, T] as the end of an episode
    (``done``, ``truncated``): the robot is moved on from there, so TTD flushes its window there."""
    done = traj.get(("next", "done"))
    if not bool(done[row, n - 1]):  # a failure has ended it already
        done[row, n - 1] = True
        traj.get(("next", "truncated"))[row, n - 1] = True


def evaluate_population(env, population: torch.Tensor, start_snapshot: dict, solve_steps: int):
    """Run chromosomes [P, S] side by side in the batched ``env`` (batch [P]) from one start state,
    each until it fails or reaches ``solve_steps``. Returns (trajectories [P, T] with ``mask`` of the
    steps each chromosome executed, fitness [P] = steps before its failure or ``solve_steps``,
    executed steps [P], which chromosomes reached ``solve_steps`` without failing [P] bool): one
    batch of :class:`~torch_garl.rules.ga_collector.GACollector`."""
    gen = GACollector(env, population, start=start_snapshot, solve_steps=solve_steps).rollout()
    return gen["trajectory"], gen["fitness"], gen["executed"], gen["solved"]


def evaluate_populations(env, populations: list[torch.Tensor], starts: list[dict], solve_steps: int) -> list[tuple]:
    """:func:`evaluate_population` of several runs' populations (each [N, S], one start state each) at
    once, in the batched ``env`` [G·N] made with G ``seeds`` (group g the robots of population g, its
    generator the state of run g's own GA env): the G results, each what that run's GA env alone gives."""
    gens = generations_together(env, populations, starts, solve_steps)
    return [(gen["trajectory"], gen["fitness"], gen["executed"], gen["solved"]) for gen in gens]


@dataclasses.dataclass
class Pass:
    """One run of the whole population from the common start (a generation makes ``ga.passes`` of them)."""

    traj: TensorDictBase  # [P, T] the chromosomes' trajectories; ``mask``: the steps one robot ran (mark_robot_steps)
    executed: torch.Tensor  # [P] steps each chromosome ran (after mark_robot_steps: those one robot ran)


class Evaluation:
    """A generation's evaluation so far: its passes (``ga.passes`` runs of the population from the common
    start; after the first, a chromosome counts only while it keeps getting through), fitness [P] summed
    over the passes it got through, and solved [P] bool (it got through every pass so far)."""

    def __init__(self, traj: TensorDictBase, fitness: torch.Tensor, executed: torch.Tensor, solved: torch.Tensor):
        self.passes = [Pass(traj, executed)]
        self.fitness = fitness
        self.solved = solved

    def wants_pass(self, passes: int) -> bool:
        """Whether another pass runs: fewer than ``passes`` so far, and some chromosome got through them all."""
        return len(self.passes) < passes and bool(self.solved.any())

    def add(self, traj: TensorDictBase, fitness: torch.Tensor, executed: torch.Tensor, solved: torch.Tensor) -> None:
        """Another pass (what :func:`evaluate_population` returns): it counts for the chromosomes still solving."""
        self.passes.append(Pass(traj, torch.where(self.solved, executed, torch.zeros_like(executed))))
        self.fitness = self.fitness + torch.where(self.solved, fitness, torch.zeros_like(fitness))
        self.solved = self.solved & solved


def first_solver(solved: torch.Tensor) -> int | None:
    """The first chromosome, in population order, that solved the problem (``solved`` [P] bool), or None."""
    return int(solved.nonzero()[0]) if solved.any() else None


def robot_runs(executed: list[torch.Tensor], ran: int, budget: int) -> tuple[list[tuple[int, int]], list[int], bool]:
    """The chromosome runs one robot makes in a generation, in order: chromosomes 0 .. ``ran`` - 1, each
    one's passes one after another; a run is ``(pass, chromosome)``, of ``executed[pass][chromosome]``
    steps (runs of no steps left out). When the runs take more than ``budget`` steps the robot stops
    inside them: the runs that fit are kept, the last one cut short.

    Returns (runs, their lengths, whether the budget cut them)."""
    runs = [(p, i) for i in range(ran) for p in range(len(executed)) if int(executed[p][i])]
    lengths = [int(executed[p][i]) for p, i in runs]
    if sum(lengths) <= budget:
        return runs, lengths, False
    kept, left = [], budget
    for run, n in zip(runs, lengths):
        if left > 0:
            kept.append((run, min(n, left)))
        left -= n
    return [run for run, _ in kept], [n for _, n in kept], True


def mark_robot_steps(passes: list[Pass], runs: list[tuple[int, int]], lengths: list[int]) -> None:
    """Set each pass's ``mask`` [P, T] and ``executed`` [P] (in place) to the steps of ``runs`` (of
    :func:`robot_runs`): what one robot ran, and what feeds TTD and counts as robot time."""
    for p, ps in enumerate(passes):
        steps = torch.zeros_like(ps.executed)
        for (q, i), n in zip(runs, lengths):
            if q == p:
                steps[i] = n
        ps.traj.set("mask", torch.arange(ps.traj.shape[1])[None, :] < steps[:, None])
        ps.executed.copy_(steps)


def solver_outcome(index: int, cfg: GAConfig) -> str:
    """Which kind of chromosome solved a problem (an :data:`OUTCOMES` name), from its place ``index`` in
    the population (:func:`~torch_garl.rules.ga.new_population`): greedy first, then elite, bred, random."""
    if index < cfg.n_greedy:
        return "greedy"
    if index < cfg.n_greedy + cfg.elite:
        return "elite"
    if index >= cfg.population - cfg.n_random:
        return "random"
    return "bred"


# Columns of the per-problem record (one row per local problem, in the order met): where the robot
# time of a run goes. ``outcome``: see OUTCOMES. A checkpoint holds the rows as floats in this order.
PROBLEM_FIELDS = ("step", "x", "y", "heading", "greedy_run", "generations", "ga_steps", "outcome", "recurrent",
                  "learnt")
OUTCOMES = ("open", "greedy", "bred", "random", "given_up", "elite")
PROBLEMS_FILE = "problems.csv"  # in the run directory, written when the run ends
RECURRENT_RADIUS = 0.5
"""m: a local problem whose restart pose lies this near an earlier one's is *recurrent* (the robot met
the same problem again)."""


@dataclasses.dataclass
class LocalProblem:
    """One local problem of a GA + RL run, a row of ``problems.csv`` (:data:`PROBLEM_FIELDS`).

    The pose is the restart pose where the robot stood when the problem was met (the GA's first
    common start; ``ga.back_off`` moves the start, not this record)."""

    step: int  # robot steps of the run before it
    x: float  # m: the restart pose
    y: float  # m
    heading: float  # rad
    greedy_run: int  # greedy steps since the local problem before (or the run's start)
    recurrent: bool  # within RECURRENT_RADIUS of an earlier local problem
    learnt: int  # learnt states (``ga.open_steps``) that keep their greedy action in every chromosome
    generations: int = 0  # GA generations spent on it (back-offs included)
    ga_steps: int = 0  # robot steps those generations took
    outcome: str = "open"  # one of OUTCOMES: which chromosome solved it, or given up; open while searched
    solution: list[int] | None = None  # the states its solver went through (None: not solved)

    def near(self, x: float, y: float, radius: float = RECURRENT_RADIUS) -> bool:
        """Whether the point (``x``, ``y``) lies within ``radius`` of this problem's pose."""
        return (x - self.x) ** 2 + (y - self.y) ** 2 < radius ** 2

    def row(self) -> list[float]:
        """The record as the checkpoint holds it: floats in :data:`PROBLEM_FIELDS` order, the outcome
        by its index in :data:`OUTCOMES`."""
        return [float(OUTCOMES.index(self.outcome) if k == "outcome" else getattr(self, k)) for k in PROBLEM_FIELDS]

    @classmethod
    def from_row(cls, row, solution: list[int] | None = None) -> "LocalProblem":
        """The record of a checkpoint's row (see :meth:`row`)."""
        v = dict(zip(PROBLEM_FIELDS, row))
        return cls(step=int(v["step"]), x=float(v["x"]), y=float(v["y"]), heading=float(v["heading"]),
                   greedy_run=int(v["greedy_run"]), recurrent=bool(v["recurrent"]), learnt=int(v["learnt"]),
                   generations=int(v["generations"]), ga_steps=int(v["ga_steps"]),
                   outcome=OUTCOMES[int(v["outcome"])], solution=solution)
