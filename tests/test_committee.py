"""A committee of runs (torch_garl.reports.committee, ours, issue 30): the majority vote of K runs'
greedy policies, written as a run directory that evaluate and export take."""

from __future__ import annotations

import json

import pytest
import torch

from torch_garl.cli import main
from torch_garl.config import RunConfig, load_config
from torch_garl.errors import ConfigError, RunDirError
from torch_garl.reports.committee import make_committee, vote
from torch_garl.files.export import export_run, load_policy
from torch_garl.files.policy_file import read_policy_file
from torch_garl.learners.train import train
from torch_garl.reports.evaluate import evaluate_run

SHORT = ["convergence.max_steps=150", "logging.log_every=50", "logging.checkpoint_every=100"]


def test_the_vote_is_the_action_most_members_take_ties_by_mean_q():
    greedy = torch.tensor([[0, 1, 2, 1], [0, 2, 1, 1], [1, 2, 0, 0]])  # [K=3, S=4]
    q = torch.zeros(3, 4, 3)
    q[:, 2] = torch.tensor([[-0.6, -0.1, -0.9], [-0.3, -0.1, -0.9], [-0.4, -0.4, -0.9]])  # state 2: a three-way tie
    assert vote(greedy, q).tolist() == [0, 2, 1, 1]  # state 2: action 1 has the highest mean Q of the tied
    q[:, 2, 0] = 0.5
    assert vote(greedy, q)[2] == 0
    # an even split between two actions goes to the higher mean Q, whatever their order
    g2 = torch.tensor([[3], [1]])
    q2 = torch.zeros(2, 1, 4)
    q2[:, 0, 3] = -0.2
    q2[:, 0, 1] = -0.1
    assert int(vote(g2, q2)) == 1 and int(vote(g2.flip(0), q2.flip(0))) == 1


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("committee")
    paths = []
    for seed in (0, 1, 2):
        cfg = load_config(RunConfig, "ga_rl_general", [f"seed={seed}", *SHORT])
        train(cfg, out / f"general-{seed}")
        paths.append(out / f"general-{seed}")
    return out, paths


def test_a_committee_is_a_run_directory_that_evaluate_and_export_take(runs, tmp_path):
    _, paths = runs
    committee = make_committee(paths, tmp_path / "committee")
    tables = [read_policy_file(p / "policy.pt")[0] for p in paths]
    tensors, meta = read_policy_file(committee / "policy.pt")
    assert torch.equal(tensors["greedy"], vote(torch.stack([t["greedy"] for t in tables]),
                                               torch.stack([t["q"] for t in tables])))
    assert torch.equal(tensors["q"], torch.stack([t["q"] for t in tables]).mean(0))
    assert meta["committee"] == [str(p) for p in paths]
    summary = json.loads((committee / "summary.json").read_text())
    members = [json.loads((p / "summary.json").read_text()) for p in paths]
    assert summary["seeds"] == [0, 1, 2] and summary["steps"] == sum(m["steps"] for m in members)
    assert summary["minutes"] == pytest.approx(sum(m["minutes"] for m in members))
    assert summary["converged"] == all(m["converged"] for m in members)  # (150 steps: none has)
    assert summary["learning_time_min"] is None
    metrics, _ = evaluate_run(committee, minutes=0.2, compare_training=False)
    assert metrics["training"]["steps"] == summary["steps"]
    path, _ = export_run(committee, tmp_path / "committee.pt")
    policy = load_policy(path)
    sonar = torch.rand(7, 16) * 3
    states = policy.state(sonar)
    assert torch.equal(policy.action(sonar), tensors["greedy"][states])  # the exported policy acts by the vote


def test_a_committee_of_different_configs_or_unfinished_runs_is_refused(runs, tmp_path):
    out, paths = runs
    other = load_config(RunConfig, "ga_rl_general", ["seed=3", *SHORT, "ga.population=10"])
    train(other, out / "other-3")
    with pytest.raises(ConfigError, match="seeds only; ga.population differ"):
        make_committee([paths[0], out / "other-3"], tmp_path / "c")
    with pytest.raises(ConfigError, match="at least 2 runs"):
        make_committee(paths[:1], tmp_path / "c")
    with pytest.raises(ConfigError, match="distinct run directories"):
        make_committee([paths[0], paths[0]], tmp_path / "c")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RunDirError):
        make_committee([paths[0], tmp_path / "empty"], tmp_path / "c")
    make_committee(paths[:2], tmp_path / "c")
    with pytest.raises(RunDirError, match="not empty"):
        make_committee(paths[:2], tmp_path / "c")
    make_committee(paths, tmp_path / "c", overwrite=True)
    assert len(json.loads((tmp_path / "c" / "summary.json").read_text())["seeds"]) == 3


def test_the_committee_command(runs, tmp_path, capsys):
    _, paths = runs
    assert main(["committee", "--runs", *map(str, paths), "--out", str(tmp_path / "c")]) == 0
    assert "a committee of 3 runs (seeds 0, 1, 2)" in capsys.readouterr().out
    assert (tmp_path / "c" / "policy.pt").exists()


def test_a_committee_of_converged_runs_learns_in_their_summed_time(runs, tmp_path):
    import shutil

    _, paths = runs
    copies = []
    for p, minutes in zip(paths[:2], (80.5, 101.25)):
        shutil.copytree(p, tmp_path / p.name)
        s = json.loads((tmp_path / p.name / "summary.json").read_text())
        s.update(converged=True, learning_time_min=minutes)
        (tmp_path / p.name / "summary.json").write_text(json.dumps(s))
        copies.append(tmp_path / p.name)
    summary = json.loads((make_committee(copies, tmp_path / "c") / "summary.json").read_text())
    assert summary["converged"] and summary["learning_time_min"] == pytest.approx(181.75)
