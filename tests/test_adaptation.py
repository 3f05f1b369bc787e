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
        run = next((out / "rooms").glob(f"moved/*/{r['learner']}-200"))
        assert json.loads((run / "summary.json").read_text())["from"]["run"] == r["source"]
        assert r["training_failures_per_10min"] >= 0 and 0 <= r["q_changed"] <= 1
    again = run_adaptation(out, seeds=1, learners=("ttd", "ga_rl"), test_rooms=1, test_seed=31, workers=1,
                           overrides=["convergence.max_steps=600", "test.minutes=0.5", "ga.population=8"],
                           adapt_overrides=["convergence.max_steps=300"])
    assert json.loads((out / "adaptation.json").read_text())["runs"] == report["runs"]  # every run reused
    assert again == path
    assert not (out / "adaptation").exists()  # the runs in the rooms: OUT/rooms/..., never OUT/adaptation/...


def _room_run(learner, variant, converged, minutes, room="room-000"):
    return dict(mapper="paper", learner=learner, seed=200, variant=variant, room=room, converged=converged,
                learning_time_min=minutes if converged else None, minutes=minutes, failures=3, local_problems=None,
                generations=None, room_failures_per_10min=1.0, training_failures_per_10min=0.5,
                source_training_failures_per_10min=0.5, q_changed=0.1)


INFO = dict(rooms=["room-000"], test_seed=7, proof_seeds=1, seeds=[200], profile="noisy", window=2000, period=0.3,
            adapt_steps=1500, reheat=0.5, wall_s=60.0, test_minutes=1.0)


def test_the_adaptation_claim_says_none_converged_when_no_moved_run_did():
    """The quick study: GA + RL moved and TTD moved, 0 of 1 converged each (7.5 robot min used): no
    'adapts in 7.5 against 7.5', which would read as a measured tie."""
    from torch_garl.experiments.adaptation import adaptation_table

    text = adaptation_table([_room_run("ga_rl", "moved", False, 7.5), _room_run("ttd", "moved", False, 7.5)], INFO)
    assert "adapts in" not in text
    assert "none converged (GA + RL moved 0/1, TTD moved 0/1 runs, each within its budget of 7.5 robot min)" in text
    text = adaptation_table([_room_run("ga_rl", "moved", True, 2.0), _room_run("ttd", "moved", False, 7.5)], INFO)
    assert "GA + RL moved adapts in 2.0 robot min (1/1 converged) against TTD moved 7.5 (0/1;" in text
