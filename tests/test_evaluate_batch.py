"""The protocol §7 tests of several runs in one batched env (issue 31): every run's files are the files
its test alone writes (the same bytes of ``eval_<world>.json`` and ``eval_worlds_<folder>.json/.md/.png``,
``np.array_equal`` trajectories), whatever the batch limit; DQN runs' tests go together apart from the
tabular runs'; a world of one start pose runs alone; bad input is refused before any test runs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_garl.config import RunConfig, load_config
from torch_garl.errors import ConfigError, RunDirError
from torch_garl.files.runs import RunDir
from torch_garl.learners.train import train, train_batch
from torch_garl.reports import evaluate
from torch_garl.reports.evaluate import (evaluate_run, evaluate_runs, evaluate_worlds, evaluate_worlds_runs)

TINY = ["convergence.max_steps=150", "test.minutes=0.2", "logging.checkpoint_every=100000"]
ENVS = Path(__file__).resolve().parents[1] / "envs"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Three TTD runs and one GA + RL run on tiny budgets (their greedy tables differ), and two DQN runs."""
    root = tmp_path_factory.mktemp("evalbatch")
    ttd = [load_config(RunConfig, "ttd", [*TINY, f"seed={s}"]) for s in (0, 1, 2)]
    train_batch(ttd, [root / f"ttd-{s}" for s in (0, 1, 2)])
    train(load_config(RunConfig, "ga_rl", [*TINY, "seed=5"]), root / "ga_rl-5")
    dqn = [load_config(RunConfig, "dqn", [*TINY, f"seed={s}", "dqn.warmup=50"]) for s in (0, 1)]
    train_batch(dqn, [root / f"dqn-{s}" for s in (0, 1)])
    return [root / name for name in ("ttd-0", "ttd-1", "dqn-0", "ga_rl-5", "ttd-2", "dqn-1")]


def _greedy(run: Path) -> torch.Tensor:
    return torch.load(RunDir(run).policy_file, weights_only=True)["tensors"]["greedy"]


def _written(run: Path, pattern: str) -> dict[str, object]:
    """The test files in ``run`` matching ``pattern``, then removed: bytes, or a trajectory's arrays and meta."""
    out = {}
    for path in sorted(run.glob(pattern)):
        if path.suffix == ".npz":
            with np.load(path) as data:
                out[path.name] = {k: data[k] for k in data.files}
        else:
            out[path.name] = path.read_bytes()
        path.unlink()
    return out


def _same(a: dict, b: dict) -> None:
    assert a and sorted(a) == sorted(b)
    for name, x in a.items():
        if isinstance(x, dict):
            assert sorted(x) == sorted(b[name]), name
            assert all(np.array_equal(x[k], b[name][k]) for k in x), name
        else:
            assert x == b[name], name


@pytest.fixture
def spy(monkeypatch):
    """The robot counts of the test envs made."""
    made = []
    real = evaluate._test_env

    def test_env(cfg, som, world, robots, seeds=None):
        made.append((robots, None if seeds is None else len(seeds)))
        return real(cfg, som, world, robots, seeds)

    monkeypatch.setattr(evaluate, "_test_env", test_env)
    return made


def test_the_runs_tables_differ(runs):
    tables = [_greedy(r) for r in runs if "dqn" not in r.name]
    assert all(not torch.equal(tables[0], t) for t in tables[1:])


def test_evaluate_runs_writes_the_files_of_each_run_tested_alone(runs, spy):
    alone = {}
    for run in runs:
        evaluate_run(run)  # the testing world, then the training world beside it
        alone[run] = _written(run, "eval_testing*")
    spy.clear()
    results = evaluate_runs(runs, batch=3)
    # the four tabular runs' tests: two envs of 3 and 1 groups (testing: 4 start poses) and again in the
    # training world (6); the two DQN runs' in one env of 2 groups, in both
    assert sorted(spy) == sorted([(12, 3), (4, None), (18, 3), (6, None), (8, 2), (12, 2)])
    for run, (metrics, path) in zip(runs, results):
        assert path == RunDir(run).eval_file("testing")
        assert json.loads(path.read_text()) == metrics
        _same(alone[run], _written(run, "eval_testing*"))


def test_evaluate_runs_in_another_world_for_other_minutes_and_profile(runs):
    tabular = [r for r in runs if "dqn" not in r.name]
    alone = {}
    for run in tabular:
        evaluate_run(run, world="corridor", minutes=0.1, profile="ideal", compare_training=False)
        alone[run] = _written(run, "eval_corridor*")
    for run, (_, path) in zip(tabular, evaluate_runs(tabular, world="corridor", minutes=0.1, profile="ideal",
                                                      compare_training=False)):
        assert path.name == "eval_corridor_0.1min_ideal.json"
        _same(alone[run], _written(run, "eval_corridor*"))


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A folder of two worlds (8 start poses side by side)."""
    out = tmp_path_factory.mktemp("rooms") / "pair"
    out.mkdir()
    for name in ("testing", "corridor"):
        shutil.copy(ENVS / f"{name}.yaml", out / f"{name}.yaml")
    return out


@pytest.mark.slow  # (kept out of the README's test command's three minutes)
def test_evaluate_worlds_runs_writes_the_files_of_each_run_tested_alone(runs, folder, spy):
    alone = {}
    for run in runs:
        evaluate_worlds(run, folder)
        alone[run] = _written(run, "eval_worlds_*")
    spy.clear()
    results = evaluate_worlds_runs(runs, folder, batch=4)
    assert sorted(spy) == sorted([(32, 4), (16, 2)])  # the four tabular runs, the two DQN runs
    for run, (report, paths) in zip(runs, results):
        assert json.loads(paths["json"].read_text()) == report
        _same(alone[run], _written(run, "eval_worlds_*"))
    one = folder.parent / "one"  # a folder of one world: the world's own test env
    one.mkdir()
    shutil.copy(ENVS / "corridor.yaml", one / "corridor.yaml")
    for run in runs[:3]:
        evaluate_worlds(run, one, minutes=0.1)
        alone[run] = _written(run, "eval_worlds_*")
    for run, _ in zip(runs[:3], evaluate_worlds_runs(runs[:3], one, minutes=0.1)):
        _same(alone[run], _written(run, "eval_worlds_*"))


@pytest.mark.slow  # (kept out of the README's test command's three minutes)
def test_the_batch_limit_robots_and_robot_steps_cap_a_batched_test(runs, spy, monkeypatch):
    tabular = [r for r in runs if "dqn" not in r.name]
    evaluate_runs(tabular, compare_training=False, batch=2)
    assert spy == [(8, 2), (8, 2)]
    spy.clear()
    monkeypatch.setattr(evaluate, "TEST_ROBOTS", 12)  # 3 runs of 4 start poses
    evaluate_runs(tabular, compare_training=False)
    assert spy == [(12, 3), (4, None)]
    spy.clear()
    monkeypatch.setattr(evaluate, "TEST_ROBOT_STEPS", 8 * 40)  # 0.2 min: 40 steps, so 2 runs
    evaluate_runs(tabular, compare_training=False)
    assert spy == [(8, 2), (8, 2)]
    spy.clear()
    evaluate_runs(tabular, compare_training=False, batch=None)  # one after another: evaluate_run's path
    assert spy == [(4, None)] * 4
    for run in tabular:
        _written(run, "eval_testing*")


def test_bad_input_is_refused_before_any_test_runs(runs, tmp_path):
    with pytest.raises(ConfigError, match="more than once"):
        evaluate_runs([runs[0], runs[1], runs[0]])
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ConfigError, match="batch: expected a whole number of runs >= 1"):
            evaluate_worlds_runs(runs[:2], ENVS, batch=bad)
    with pytest.raises(ConfigError, match="minutes: expected simulated minutes"):
        evaluate_runs(runs[:2], minutes=0.0)
    unfinished = tmp_path / "unfinished"
    shutil.copytree(runs[0], unfinished)
    RunDir(unfinished).policy_file.unlink()
    with pytest.raises(RunDirError, match="no final policy"):
        evaluate_runs([runs[1], unfinished])
    assert not list(runs[1].glob("eval_testing*"))
    assert evaluate_runs([]) == [] and evaluate_worlds_runs([], ENVS) == []
