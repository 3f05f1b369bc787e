"""A committee of runs (torch_garl.learners.committee, ours, issue 30): the majority vote of K runs'
greedy policies, written as a run directory that evaluate and export take."""

from __future__ import annotations

import json

import pytest
import torch

from torch_garl.cli import main
from torch_garl.config import RunConfig, load_config
from torch_garl.errors import ConfigError, RunDirError
from torch_garl.learners.committee import make_committee, vote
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


# ------------------------------------------------------------------ a committee config (committee: K)


def _q(run):
    return read_policy_file(run / "policy.pt")[0]["q"]


def test_a_committee_config_trains_its_members_as_the_runs_alone_and_writes_their_vote(runs, tmp_path):
    """``committee: 3`` at seed 0: members of seeds 0, 1, 2 (``K * seed + i``) in ``OUT/members/seed-N``,
    each the run its config makes alone, and the run's policy their vote, as ``make_committee`` writes it."""
    from torch_garl.learners.committee import member_seeds

    _, alone = runs
    cfg = load_config(RunConfig, "ga_rl_general", ["seed=0", "committee=3", *SHORT])
    assert member_seeds(cfg) == [0, 1, 2]
    assert member_seeds(load_config(RunConfig, "ga_rl_general", ["seed=4", "committee=3"])) == [12, 13, 14]
    summary = train(cfg, tmp_path / "c")
    members = [tmp_path / "c" / "members" / f"seed-{s}" for s in (0, 1, 2)]
    for m, a in zip(members, alone):
        assert torch.equal(_q(m), _q(a))  # each member is its seed's run alone
        assert json.loads((m / "summary.json").read_text())["steps"] == json.loads((a / "summary.json").read_text())["steps"]
        assert load_config(RunConfig, m / "config.yaml").committee == 1
    voted = make_committee(alone, tmp_path / "by-hand")
    assert torch.equal(read_policy_file(tmp_path / "c" / "policy.pt")[0]["greedy"],
                       read_policy_file(voted / "policy.pt")[0]["greedy"])
    assert summary["seed"] == 0 and summary["seeds"] == [0, 1, 2] and not summary.get("stopped")
    assert summary == json.loads((tmp_path / "c" / "summary.json").read_text())
    assert load_config(RunConfig, tmp_path / "c" / "config.yaml").committee == 3
    metrics, _ = evaluate_run(tmp_path / "c", minutes=0.2, compare_training=False)  # a run like any other
    assert metrics["failures_per_10min"] >= 0 and metrics["training"]["steps"] == summary["steps"]
    path, _ = export_run(tmp_path / "c", tmp_path / "c.pt")
    sonar = torch.rand(5, 16) * 3
    policy = load_policy(path)
    assert torch.equal(policy.action(sonar), read_policy_file(tmp_path / "c" / "policy.pt")[0]["greedy"][policy.state(sonar)])


def test_a_committees_members_as_jobs_of_the_workers_are_the_runs_alone(runs, tmp_path):
    """``train(run_members=compare.run_members)``, the CLI's way with workers (here in this process, in
    batches of 2): each member its seed's run alone, the vote the same, the members' robot steps reported
    as they go; a resume reuses the finished members and trains the missing one so too."""
    import functools
    import shutil

    from torch_garl.experiments.compare import run_members
    from torch_garl.learners.train import resume

    _, alone = runs
    cfg = load_config(RunConfig, "ga_rl_general", ["seed=0", "committee=3", *SHORT])
    seen = []
    members = functools.partial(run_members, workers=1, batch=2)
    summary = train(cfg, tmp_path / "c", progress=lambda steps, figures: seen.append(steps), run_members=members)
    for s, a in zip((0, 1, 2), alone):
        assert torch.equal(_q(tmp_path / "c" / "members" / f"seed-{s}"), _q(a))
    assert summary["seeds"] == [0, 1, 2] and not summary.get("stopped")
    voted = make_committee(alone, tmp_path / "by-hand")
    assert torch.equal(read_policy_file(tmp_path / "c" / "policy.pt")[0]["greedy"],
                       read_policy_file(voted / "policy.pt")[0]["greedy"])
    assert seen == sorted(seen) and seen[-1] == summary["steps"] == 450 and len(seen) >= 3  # (a report a task at least)
    (tmp_path / "c" / "summary.json").unlink()  # as if stopped before the vote, one member never started
    (tmp_path / "c" / "policy.pt").unlink()
    shutil.rmtree(tmp_path / "c" / "members" / "seed-1")
    again = resume(tmp_path / "c", run_members=members)
    assert torch.equal(_q(tmp_path / "c" / "members" / "seed-1"), _q(alone[1]))
    clock = {"wall_s", "steps_per_s"}
    assert {k: v for k, v in again.items() if k not in clock} == {k: v for k, v in summary.items() if k not in clock}


def test_a_stopped_committees_members_go_on_as_one_batch_to_the_runs_alone(runs, tmp_path, monkeypatch):
    """A committee stopped while its members ran (Ctrl-C: each saves its checkpoint) resumes in this
    process with its stopped members as one batch from their checkpoints, beside the one never started:
    each ends as its seed's run alone, and the vote is the same."""
    import shutil

    from torch_garl.learners import garl_batch
    from torch_garl.learners.train import resume

    _, alone = runs

    class StoppingBatch(garl_batch.GARLBatch):
        def step(self, t0):
            super().step(t0)
            if max(m.steps for m in self.members) >= 60:
                self.stop()

    cfg = load_config(RunConfig, "ga_rl_general", ["seed=0", "committee=3", *SHORT])
    with monkeypatch.context() as mp:
        mp.setattr("torch_garl.learners.train.GARLBatch", StoppingBatch)
        assert train(cfg, tmp_path / "c")["stopped"]
    shutil.rmtree(tmp_path / "c" / "members" / "seed-1")
    batches = []
    monkeypatch.setattr("torch_garl.learners.train.GARLBatch",
                        lambda members: batches.append(garl_batch.GARLBatch(members)) or batches[-1])
    summary = resume(tmp_path / "c")
    assert len(batches) == 1 and [m.loaded for m in batches[0].members] == [True, False, True]
    for s, a in zip((0, 1, 2), alone):
        assert torch.equal(_q(tmp_path / "c" / "members" / f"seed-{s}"), _q(a))
    assert summary["seeds"] == [0, 1, 2] and not summary.get("stopped") and summary["steps"] == 450
    voted = make_committee(alone, tmp_path / "by-hand")
    assert torch.equal(read_policy_file(tmp_path / "c" / "policy.pt")[0]["greedy"],
                       read_policy_file(voted / "policy.pt")[0]["greedy"])


@pytest.mark.slow  # (a longer check, moved to the slow command to keep the fast one within 3 min)
def test_a_committee_run_resumes_the_members_it_lacks(runs, tmp_path, capsys):
    import shutil

    _, alone = runs
    out = tmp_path / "c"
    cfg = load_config(RunConfig, "ga_rl_general", ["seed=0", "committee=3", *SHORT])
    train(cfg, out)
    first = read_policy_file(out / "policy.pt")[0]["greedy"]
    # as if stopped before the vote, with one member never started
    (out / "summary.json").unlink()
    (out / "policy.pt").unlink()
    shutil.rmtree(out / "members" / "seed-1")
    assert main(["train", "--resume", str(out), "--no-progress", "--workers", "2"]) == 0  # the members on two workers
    printed = capsys.readouterr().out
    assert "committee 3: 3 runs of this config, seeds 0-2, as batched envs, one a worker" in printed
    assert "run directory:" in printed
    assert torch.equal(_q(out / "members" / "seed-1"), _q(alone[1]))
    assert torch.equal(read_policy_file(out / "policy.pt")[0]["greedy"], first)
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0  # finished: nothing to resume
    assert "finished already" in capsys.readouterr().out


def test_committee_values_that_cannot_be_are_refused_at_once(runs, tmp_path):
    with pytest.raises(ConfigError, match="committee: expected a number of member runs >= 1"):
        load_config(RunConfig, "ga_rl_general", ["committee=0"])
    with pytest.raises(ConfigError, match="committee: a committee votes tabular greedy policies"):
        load_config(RunConfig, "dqn", ["committee=3"])
    with pytest.raises(ConfigError, match="the last member's seed"):
        load_config(RunConfig, "ga_rl_general", ["committee=5", f"seed={2**32 - 1}"])
    cfg = load_config(RunConfig, "ga_rl_general", ["seed=0", "committee=2", *SHORT])
    _, alone = runs
    with pytest.raises(ConfigError, match="starts its members from scratch"):
        train(cfg, tmp_path / "c", start_from=alone[0])
    assert not (tmp_path / "c").exists()
    train(cfg, tmp_path / "c")
    one = load_config(RunConfig, "ga_rl_general", ["seed=9", *SHORT])
    with pytest.raises(ConfigError, match="no learned state of its own"):
        train(one, tmp_path / "d", start_from=tmp_path / "c")
    with pytest.raises(ConfigError, match="no learned state of its own"):  # its own config, committee: 2 too
        train(cfg, tmp_path / "d", start_from=tmp_path / "c")
    from torch_garl.reports.curves import learning_curves

    with pytest.raises(RunDirError, match="plot one of its members"):
        learning_curves(tmp_path / "c")
    learning_curves(tmp_path / "c" / "members" / "seed-1")  # a member is a run like any other


@pytest.mark.slow
def test_compare_runs_a_committee_configs_seeds_as_one_batch_and_reuses_them(tmp_path):
    from torch_garl.experiments.compare import compare

    over = ["committee=2", *SHORT]
    first = compare(["ga_rl_general"], 2, tmp_path / "cmp", workers=1, overrides=over)
    assert [r["seed"] for r in first] == [0, 1] and [r["seeds"] for r in first] == [[0, 1], [2, 3]]
    assert all(not r["reused"] for r in first)
    again = compare(["ga_rl_general"], 2, tmp_path / "cmp", workers=1, overrides=over)
    assert all(r["reused"] for r in again)
    alone = load_config(RunConfig, "ga_rl_general", ["seed=3", *SHORT])
    train(alone, tmp_path / "alone-3")
    assert torch.equal(_q(tmp_path / "cmp" / "runs" / "ga_rl_general-1" / "members" / "seed-3"), _q(tmp_path / "alone-3"))


def test_the_shipped_committee_config_is_five_runs_of_ga_rl_rooms():
    """``configs/ga_rl_committee.yaml`` is ``ga_rl_rooms.yaml`` with ``committee: 5`` and nothing else, so that
    its members are the runs of ``ga_rl_rooms.yaml`` (the ten committees its docs quote)."""
    import dataclasses

    committee = load_config(RunConfig, "ga_rl_committee")
    assert committee.committee == 5
    assert dataclasses.replace(committee, committee=1) == load_config(RunConfig, "ga_rl_rooms")
