"""DQN's seeds as one batch (torch_garl.learners.dqn_batch): each run the run it is alone, file by file
(networks, Adam's moments, the replay buffer, generators, metrics, summary), stopped and gone on, and
started from another run."""

from __future__ import annotations

import json
import runpy
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from torch_garl.config import RunConfig, load_config
from torch_garl.learners import dqn_batch
from torch_garl.learners.train import resume, train, train_batch

compare_run = runpy.run_path(str(Path(__file__).resolve().parents[1] / "benchmarks" / "same_runs.py"))["compare_run"]

# seeds 900-902: their runs end at different steps (one converges early), gradient steps from step 200
DQN = ["dqn.warmup=200", "dqn.test_every=2", "convergence.window=60", "convergence.max_steps=700",
       "logging.log_every=100", "logging.checkpoint_every=300"]
SEEDS = (900, 901, 902)


def _configs(seeds, overrides=DQN) -> list[RunConfig]:
    return [load_config(RunConfig, "dqn", [f"seed={s}", *overrides]) for s in seeds]


def _summary(run: Path) -> dict:
    return {k: v for k, v in json.loads((run / "summary.json").read_text()).items() if k not in ("wall_s", "steps_per_s")}


@pytest.fixture(scope="module")
def dqn_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("dqn_batch")
    cfgs = _configs(SEEDS)
    for cfg in cfgs:
        train(cfg, out / f"alone-{cfg.seed}")
    train_batch(cfgs, [out / f"batch-{cfg.seed}" for cfg in cfgs])
    return out, cfgs


def test_a_dqn_run_in_a_batch_is_the_run_alone(dqn_runs):
    out, cfgs = dqn_runs
    summaries = [_summary(out / f"alone-{cfg.seed}") for cfg in cfgs]
    assert len({s["steps"] for s in summaries}) > 1  # the batch held runs that ended apart
    assert any(s["converged"] for s in summaries) and all(s["updates"] > 0 for s in summaries)
    for cfg, alone in zip(cfgs, summaries):
        batched = out / f"batch-{cfg.seed}"
        assert _summary(batched) == alone
        assert compare_run(out / f"alone-{cfg.seed}", batched) == []  # networks, Adam, buffer, generators, metrics


def test_dqn_runs_stopped_in_a_batch_go_on_alone_and_as_a_batch_to_the_same_end(dqn_runs, tmp_path,
        monkeypatch, stopping_batch):
    """Stopped at step 150 (its warm-up) and at 350 (learning): one run goes on alone, two as one batch
    beside a run not made yet; each ends as the run alone, file by file."""
    out, cfgs = dqn_runs
    for at in (150, 350):
        with monkeypatch.context() as mp:
            mp.setattr("torch_garl.learners.train.DQNBatch", stopping_batch(dqn_batch.DQNBatch, at))
            stopped = train_batch(cfgs, [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs[:2]] + [tmp_path / "solo"],
                                  resume=True)
        assert [s["steps"] for s in stopped] == [at] * 3 and all(s["stopped"] for s in stopped)
    resume(tmp_path / "solo")
    train_batch(cfgs, [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs], resume=True)
    for cfg in cfgs:
        assert compare_run(out / f"alone-{cfg.seed}", tmp_path / f"batch-{cfg.seed}") == []
    assert compare_run(out / f"alone-{cfgs[2].seed}", tmp_path / "solo") == []


def test_dqn_runs_started_from_others_go_as_a_batch_each_the_run_alone(dqn_runs, tmp_path):
    out, _ = dqn_runs
    moved = _configs(SEEDS[:2], [*DQN, "env.world=testing", "test.world=testing", "convergence.max_steps=300"])
    sources = [out / f"alone-{SEEDS[1]}", out / f"alone-{SEEDS[2]}"]
    for cfg, src in zip(moved, sources):
        train(cfg, tmp_path / f"alone-{cfg.seed}", start_from=src)
    train_batch(moved, [tmp_path / f"batch-{cfg.seed}" for cfg in moved], start_from=sources)
    for cfg, src in zip(moved, sources):
        batched = tmp_path / f"batch-{cfg.seed}"
        assert json.loads((batched / "from.json").read_text())["run"] == str(src)
        assert compare_run(tmp_path / f"alone-{cfg.seed}", batched) == []


@pytest.mark.parametrize("P", [1, 2, 3, 5, 8, 17, 32])
def test_stacked_linear_is_each_networks_linear_alone_forward_and_backward(P):
    """Each row of StackedLinear (the batch's layers) rounds as F.linear of that network alone does: its
    output, and the gradients of its input, weight and bias, for the actor's one row, a replay batch and a
    test's robots (one a start pose)."""
    g = torch.Generator().manual_seed(P)
    for n, i, o in ((1, 16, 64), (64, 16, 64), (64, 64, 64), (64, 64, 9), (1, 64, 9),  # the actor, a replay batch
                    (4, 16, 64), (6, 64, 9), (8, 64, 64)):  # a test's robots
        x = torch.randn(P, n, i, generator=g).requires_grad_(True)
        w = torch.randn(P, o, i, generator=g).requires_grad_(True)
        b = torch.randn(P, o, generator=g).requires_grad_(True)
        up = torch.randn(P, n, o, generator=g)
        y = dqn_batch.StackedLinear.apply(x, w, b)
        y.backward(up)
        for p in range(P):
            xp, wp, bp = (t.detach()[p].clone().requires_grad_(True) for t in (x, w, b))
            yp = F.linear(xp, wp, bp)
            yp.backward(up[p])
            assert torch.equal(y[p], yp)
            assert torch.equal(x.grad[p], xp.grad) and torch.equal(w.grad[p], wp.grad) and torch.equal(b.grad[p], bp.grad)
