"""One run's learning curve: its failures, reward and greedy runs against robot time (simulated
minutes), with GA + RL's local problems marked, read from the run directory's metric CSVs.

What each panel reads (``RUN/metrics/scalars/NAME.csv``, rows ``step,value``):

| panel | metric | what it shows |
|---|---|---|
| failures | ``train/failures`` | robot failures so far (GA + RL: each local problem's and every chromosome run that failed) |
| reward | ``train/reward_sum`` | the mean reward per step over each log period: the learner's reward (shaped where ``env.reward_shaping`` is on), summed over robot time; runs made before it was logged have none |
| greedy runs | ``train/greedy_run`` | the length of each greedy run (a trial of TTD or DQN, GA + RL's greedy phase) as it ended, beside ``convergence.window`` |

GA + RL's local problems (``problems.csv``, written when the run ends) are vertical lines at the step
each was met, by outcome; a converged run's learning time is a line of its own.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import RunDirError
from ..files.layout import CURVES_FILE
from ..files.runs import RunDir
from ..learners.garl import PROBLEMS_FILE
from ..sim.nomad import steps_to_minutes
from .render import pyplot, save_figure

__all__ = ["LearningCurves", "learning_curves", "plot_run", "PROBLEM_COLOURS"]

PROBLEM_COLOURS = {"given_up": "tab:red", "open": "0.5"}
"""Colours of the local problems' lines by outcome; every solved one (greedy, bred, random, elite) is green."""
SOLVED_COLOUR = "tab:green"


@dataclass
class LearningCurves:
    """The series of one run's learning curve, robot time in simulated minutes.

    Args:
        name: how the figure names the run (learner, seed and the run directory's name).
        failures: (minutes [N], failures so far [N]), from step 0.
        reward: (minutes [N + 1], mean reward per step [N]) over each log period (the bin edges and the
            values between them), or None for a run that did not log ``train/reward_sum``.
        greedy_runs: (minutes [K], steps [K]): each greedy run's length when it ended.
        problems: (minutes, outcome) of each local problem (GA + RL; empty for the others).
        window: ``convergence.window``, the greedy run that converges a run (steps).
        learning_time: the learning time of a converged run (minutes), else None.
        minutes: the robot time the run has spent (its last logged step).
    """

    name: str
    failures: tuple[np.ndarray, np.ndarray]
    reward: tuple[np.ndarray, np.ndarray] | None
    greedy_runs: tuple[np.ndarray, np.ndarray]
    problems: list[tuple[float, str]] = field(default_factory=list)
    window: int = 0
    learning_time: float | None = None
    minutes: float = 0.0


def _rows(rd: RunDir, name: str) -> np.ndarray:
    """A metric's rows [N, 2] (step, value), ordered by step, the last row of each step kept."""
    last = dict(rd.metric(name))
    return np.array(sorted(last.items()), dtype=np.float64).reshape(-1, 2)


def _problems(path: Path, period: float) -> list[tuple[float, str]]:
    if not path.exists():
        return []
    with path.open() as f:
        return [(steps_to_minutes(float(r["step"]), period), r["outcome"]) for r in csv.DictReader(f)]


def learning_curves(run: str | Path) -> LearningCurves:
    """The learning curve of the run in directory ``run`` (see the module docstring for what it reads).
    A folder that holds no run, or a run that has logged no metric yet, is a :class:`RunDirError`."""
    rd = RunDir(run)
    cfg = rd.read_config()  # not a run directory: a RunDirError
    period = cfg.env.control_period
    failures = _rows(rd, "train/failures")
    steps = _rows(rd, "train/steps")
    if not len(failures) and not len(steps) and cfg.committee > 1:
        raise RunDirError(f"{rd.path}: a committee (committee: {cfg.committee}) learns nothing itself; plot one of "
                          f"its members ({rd.path / 'members'}/seed-N)")
    if not len(failures) and not len(steps):
        raise RunDirError(f"{rd.path}: no metrics logged yet (no {rd.path / 'metrics' / 'scalars' / 'train'}/*.csv)")
    last = max(float(failures[-1, 0]) if len(failures) else 0.0, float(steps[-1, 0]) if len(steps) else 0.0)
    fail = np.vstack([[0.0, 0.0], failures])
    reward = None
    sums = _rows(rd, "train/reward_sum")
    if len(sums):
        sums = np.vstack([[0.0, 0.0], sums])
        sums = sums[np.r_[True, np.diff(sums[:, 0]) > 0]]  # a row per step
        edges = steps_to_minutes(sums[:, 0], period)
        reward = (edges, np.diff(sums[:, 1]) / np.diff(sums[:, 0]))
    greedy = _rows(rd, "train/greedy_run")
    summary = rd.read_summary() or {}
    name = f"{cfg.learner} seed {cfg.seed} ({rd.path.name})"
    return LearningCurves(
        name=name, failures=(steps_to_minutes(fail[:, 0], period), fail[:, 1]), reward=reward,
        greedy_runs=(steps_to_minutes(greedy[:, 0], period), greedy[:, 1]),
        problems=_problems(rd.path / PROBLEMS_FILE, period), window=cfg.convergence.window,
        learning_time=summary.get("learning_time_min") if summary.get("converged") else None,
        minutes=steps_to_minutes(last, period))


def _state(c: LearningCurves) -> str:
    if c.learning_time is not None:
        return f"converged in {c.learning_time:.1f} robot-min"
    return f"not converged ({c.minutes:.1f} robot-min)"


def plot_run(run: str | Path, out: str | Path | None = None) -> Path:
    """Draw the learning curve of the run in ``run`` (:func:`learning_curves`) into ``out`` (default:
    ``RUN/learning_curve.png``; the suffix picks the format) and return its path."""
    c = learning_curves(run)
    out = Path(out) if out is not None else Path(run) / CURVES_FILE
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax_f, ax_r, ax_g = axes
    ax_f.step(*c.failures, where="post", color="tab:blue")
    ax_f.set_ylabel("failures so far")
    if c.reward is not None:
        edges, mean = c.reward
        ax_r.stairs(mean, edges, color="tab:purple")
        ax_r.set_ylabel("mean reward per step")
    else:
        ax_r.set_ylabel("reward")
        ax_r.set_yticks([])
        ax_r.text(0.5, 0.5, "this run did not log train/reward_sum (made before it was logged)",
                  ha="center", va="center", transform=ax_r.transAxes, color="0.4")
    minutes, lengths = c.greedy_runs
    ax_g.plot(minutes, lengths, "o", ms=3, color="tab:orange", label="greedy run, steps when it ended")
    if c.window:
        ax_g.axhline(c.window, color="0.4", ls="--", lw=1, label=f"convergence window ({c.window} steps)")
    ax_g.set_ylabel("greedy run (steps)")
    ax_g.set_xlabel("robot time (simulated minutes)")
    marks = []
    for at, outcome in c.problems:
        colour = PROBLEM_COLOURS.get(outcome, SOLVED_COLOUR)
        for ax in axes:
            ax.axvline(at, color=colour, lw=0.6, alpha=0.6, zorder=0)
        marks.append(outcome)
    if c.problems:
        solved = sum(o not in PROBLEM_COLOURS for o in marks)
        ax_f.plot([], [], color=SOLVED_COLOUR, lw=1, label=f"local problem, solved ({solved})")
        if "given_up" in marks:
            ax_f.plot([], [], color=PROBLEM_COLOURS["given_up"], lw=1, label=f"local problem, given up "
                                                                             f"({marks.count('given_up')})")
        if "open" in marks:
            ax_f.plot([], [], color=PROBLEM_COLOURS["open"], lw=1, label="local problem, open at the end")
    if c.learning_time is not None:
        for ax in axes:
            ax.axvline(c.learning_time, color="black", lw=1.2)
        ax_f.plot([], [], color="black", lw=1.2, label="converged")
    for ax in (ax_f, ax_g):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=8, framealpha=0.8)
    ax_g.set_xlim(0, max(c.minutes, 1e-3))
    fig.suptitle(f"{c.name}: {_state(c)}")
    return save_figure(fig, out)
