"""GA + RL's generation in its named steps, each on crafted values: the solver of a population, the
chromosome runs one robot makes (and where the budget cuts them), the masks they leave, the solver's
kind, and the record of a local problem (its checkpoint row and the recurrence radius)."""

import math

import torch
from tensordict import TensorDict

from torch_garl.config import GAConfig
from torch_garl.learners.garl import (OUTCOMES, PROBLEM_FIELDS, RECURRENT_RADIUS, LocalProblem, Pass, first_solver,
                                      mark_robot_steps, robot_runs, solver_outcome)


def test_the_solver_is_the_first_chromosome_that_got_through():
    assert first_solver(torch.tensor([False, False, True, True])) == 2
    assert first_solver(torch.tensor([True, False, True])) == 0
    assert first_solver(torch.zeros(5, dtype=torch.bool)) is None


def test_one_robot_runs_each_chromosomes_passes_in_turn_up_to_the_solver():
    """Three chromosomes, two passes: chromosome 1 failed in the first pass (so ran no second), 0 and 2
    got through both. One robot runs 0, 0 again, 1, 2, 2 again; with ``ran`` = 2 (chromosome 1 solved)
    it stops after 1."""
    executed = [torch.tensor([4, 2, 5]), torch.tensor([4, 0, 5])]
    assert robot_runs(executed, ran=3, budget=100) == ([(0, 0), (1, 0), (0, 1), (0, 2), (1, 2)], [4, 4, 2, 5, 5], False)
    assert robot_runs(executed, ran=2, budget=100) == ([(0, 0), (1, 0), (0, 1)], [4, 4, 2], False)
    assert robot_runs(executed, ran=3, budget=20) == ([(0, 0), (1, 0), (0, 1), (0, 2), (1, 2)], [4, 4, 2, 5, 5], False)


def test_the_budget_cuts_the_robots_runs_where_it_ends():
    executed = [torch.tensor([4, 2, 5]), torch.tensor([4, 0, 5])]
    assert robot_runs(executed, ran=3, budget=9) == ([(0, 0), (1, 0), (0, 1)], [4, 4, 1], True)
    assert robot_runs(executed, ran=3, budget=8) == ([(0, 0), (1, 0)], [4, 4], True)
    assert robot_runs(executed, ran=3, budget=0) == ([], [], True)


def test_the_masks_keep_only_the_steps_one_robot_ran():
    def a_pass(executed):
        return Pass(TensorDict({"state": torch.zeros(3, 6, dtype=torch.long)}, batch_size=[3, 6]), torch.tensor(executed))

    passes = [a_pass([4, 2, 5]), a_pass([4, 0, 5])]
    before = passes[0].executed
    mark_robot_steps(passes, [(0, 0), (1, 0), (0, 1)], [4, 4, 1])  # the cut of the test above
    assert passes[0].executed is before  # in place: the tensor evaluate_population returned
    assert passes[0].executed.tolist() == [4, 1, 0] and passes[1].executed.tolist() == [4, 0, 0]
    assert passes[0].traj.get("mask").sum(-1).tolist() == [4, 1, 0]
    assert passes[0].traj.get("mask")[0].tolist() == [True] * 4 + [False] * 2
    assert passes[1].traj.get("mask").sum(-1).tolist() == [4, 0, 0]


def test_the_solvers_place_in_the_population_says_which_kind_it_is():
    cfg = GAConfig(population=20, n_greedy=1, elite=2, n_random=6)  # greedy, 2 elite, 11 bred, 6 random
    kinds = [solver_outcome(i, cfg) for i in range(20)]
    assert kinds == ["greedy"] + ["elite"] * 2 + ["bred"] * 11 + ["random"] * 6
    assert set(kinds) <= set(OUTCOMES)


def test_a_local_problem_is_a_checkpoint_row_and_back():
    """The record's row is what checkpoints have always held: floats in PROBLEM_FIELDS order, the
    outcome by its index."""
    row = [103.0, 0.925063, 5.96075, -2.93215, 103.0, 8.0, 2890.0, float(OUTCOMES.index("bred")), 0.0, 13.0]
    p = LocalProblem.from_row(row, solution=[3, 5])
    assert (p.step, p.greedy_run, p.generations, p.ga_steps, p.outcome, p.recurrent, p.learnt) == \
        (103, 103, 8, 2890, "bred", False, 13)
    assert p.solution == [3, 5]
    assert p.row() == row and len(row) == len(PROBLEM_FIELDS)
    fresh = LocalProblem(step=7, x=1.0, y=2.0, heading=0.5, greedy_run=7, recurrent=True, learnt=0)
    assert fresh.outcome == "open" and fresh.generations == fresh.ga_steps == 0 and fresh.solution is None
    assert fresh.row()[PROBLEM_FIELDS.index("recurrent")] == 1.0


def test_a_problem_is_recurrent_within_half_a_metre_of_an_earlier_one():
    assert RECURRENT_RADIUS == 0.5
    p = LocalProblem(step=0, x=1.0, y=1.0, heading=0.0, greedy_run=0, recurrent=False, learnt=0)
    d = 0.49 / math.sqrt(2)
    assert p.near(1.0 + d, 1.0 + d) and p.near(1.3, 0.7)
    assert not p.near(1.5, 1.0) and not p.near(1.0, 0.45)
    assert p.near(1.5, 1.0, radius=0.6)
