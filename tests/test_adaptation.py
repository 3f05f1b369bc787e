"""Learning on after a move (issue 23): ``experiment adaptation`` end to end, and the robot failures
GA + RL counts on the way (its chromosomes' beside its greedy ones)."""

import json

import pytest
import torch

from torch_garl.config import RunConfig, load_config
from torch_garl.files.runs import RunDir
from torch_garl.learners.train import resume, train


def cfg_for(name, steps, *extra):
    return load_config(RunConfig, name, [f"convergence.max_steps={steps}", "logging.log_every=200",
                                         "logging.checkpoint_every=100000", "ga.population=8", *extra])


def test_ga_rl_counts_its_chromosomes_failures_as_robot_failures(tmp_path):
    summary = train(cfg_for("ga_rl", 600), tmp_path / "r")
    assert summary["generations"] > 0 and summary["ga_failures"] > 0
    logged = RunDir(tmp_path / "r").metric("train/failures")
    assert logged and logged[-1][1] <= summary["local_problems"] + summary["ga_failures"]


def test_a_checkpoint_from_before_chromosome_failures_were_counted_still_resumes(tmp_path, stopped_run):
    from torch_garl.learners import GARLLearner

    cfg = cfg_for("ga_rl", 900)
    full = train(cfg, tmp_path / "full")
    part = stopped_run(GARLLearner, cfg, tmp_path / "old", 400)
    assert part["stopped"]
    rd = RunDir(tmp_path / "old")
    state = rd.load_checkpoint()
    before = state["events"].pop("ga_failures")  # as an older torch_garl wrote it
    rd.save_checkpoint(state)
    summary = resume(tmp_path / "old")
    # the run goes on as the uninterrupted one; the count starts at 0 and holds the failures after the checkpoint
    same = lambda s: {k: v for k, v in s.items() if k not in ("wall_s", "steps_per_s", "ga_failures")}  # noqa: E731
    assert same(summary) == same(full) and summary["steps"] == 900
    assert full["ga_failures"] > before and summary["ga_failures"] == full["ga_failures"] - before


@pytest.mark.slow
def test_adaptation_end_to_end_on_a_tiny_case(tmp_path):
    from torch_garl.experiments.adaptation import run_adaptation

    out = tmp_path / "adapt"
    path = run_adaptation(out, seeds=1, learners=("ttd", "ga_rl"), test_rooms=1, test_seed=31, workers=1,
                          overrides=["convergence.max_steps=600", "test.minutes=0.5", "ga.population=8"],
                          adapt_overrides=["convergence.max_steps=300"])
    text = path.read_text()
    for row in ("| TTD | moved |", "| TTD | moved-reheat |", "| TTD | scratch |", "| GA + RL | moved |",
                "| GA + RL | scratch |"):
        assert row in text, row
    assert "The paper (§5.2)" in text and (out / "adaptation.png").stat().st_size > 0
    report = json.loads((out / "adaptation.json").read_text())
    assert len(report["runs"]) == 5 and report["adapt_steps"] == 300
    moved = [r for r in report["runs"] if r["variant"] == "moved"]
    for r in moved:
        summary = json.loads((RunDir(r["source"]).path / "summary.json").read_text())
        assert summary["steps"] == 600  # the source, untouched
        run = next((out / "adaptation").glob(f"moved/*/{r['learner']}-200"))
        assert json.loads((run / "summary.json").read_text())["from"]["run"] == r["source"]
        assert r["training_failures_per_10min"] >= 0 and 0 <= r["q_changed"] <= 1
    again = run_adaptation(out, seeds=1, learners=("ttd", "ga_rl"), test_rooms=1, test_seed=31, workers=1,
                           overrides=["convergence.max_steps=600", "test.minutes=0.5", "ga.population=8"],
                           adapt_overrides=["convergence.max_steps=300"])
    assert json.loads((out / "adaptation.json").read_text())["runs"] == report["runs"]  # every run reused
    assert again == path
