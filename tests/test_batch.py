"""The seeds of a TTD config as one batch (issue 31, items 1-2): each run of a batch is the run it is
alone -- torch.equal Q-tables, the same summary (but wall time), metrics and checkpoints -- and a run
stopped in a batch resumes alone, or in a batch again, to the same end."""

from __future__ import annotations

import json
import runpy
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_garl.config import RunConfig, load_config
from torch_garl.errors import ConfigError, RunDirError
from torch_garl.experiments.compare import batch_jobs, compare, run_jobs
from torch_garl.learners import batch as batch_module
from torch_garl.learners.train import resume, train, train_batch
from torch_garl.perception.datasets import collect_sonar
from torch_garl.perception.som import load_som
from torch_garl.rules.advice import make_advice
from torch_garl.rules.env import Nomad200Env

compare_run = runpy.run_path(str(Path(__file__).resolve().parents[1] / "benchmarks" / "same_runs.py"))["compare_run"]

# seeds 5, 6, 7 of this TTD: 7 converges first (about 490 steps), 6 later, 5 spends its budget
TTD = ["convergence.window=60", "convergence.test_every=3", "convergence.max_steps=800",
       "logging.log_every=100", "logging.checkpoint_every=300"]
GENERAL = ["learner=ttd", "convergence.max_steps=200", "logging.log_every=50", "logging.checkpoint_every=100"]


def _configs(name: str, seeds, overrides) -> list[RunConfig]:
    return [load_config(RunConfig, name, [f"seed={s}", *overrides]) for s in seeds]


def _q(run: Path) -> torch.Tensor:
    return torch.load(run / "checkpoint.pt", weights_only=True)["ttd"]["q"]


def _summary(run: Path) -> dict:
    return {k: v for k, v in json.loads((run / "summary.json").read_text()).items() if k not in ("wall_s", "steps_per_s")}


@pytest.fixture(scope="module")
def ttd_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("ttd_batch")
    cfgs = _configs("ttd", (5, 6, 7), TTD)
    for cfg in cfgs:
        train(cfg, out / f"alone-{cfg.seed}")
    train_batch(cfgs, [out / f"batch-{cfg.seed}" for cfg in cfgs])
    return out, cfgs


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_a_ttd_run_in_a_batch_is_the_run_alone(ttd_runs, seed):
    out, _ = ttd_runs
    alone, batched = out / f"alone-{seed}", out / f"batch-{seed}"
    assert torch.equal(_q(alone), _q(batched))
    assert _summary(alone) == _summary(batched)
    assert compare_run(alone, batched) == []  # every file: checkpoint, policy, visits, metrics


def test_the_batch_holds_runs_that_end_at_different_steps(ttd_runs):
    out, _ = ttd_runs
    summaries = {s: _summary(out / f"batch-{s}") for s in (5, 6, 7)}
    assert [summaries[s]["converged"] for s in (5, 6, 7)] == [False, True, True]
    assert summaries[7]["steps"] < summaries[6]["steps"] < summaries[5]["steps"] == 800


def test_ttd_over_the_general_settings_in_a_batch_is_the_run_alone(tmp_path):
    """Soft states, the shaped reward and the general mapper (derived features, searched as alone)."""
    cfgs = _configs("ga_rl_general", (0, 1, 2), GENERAL)
    for cfg in cfgs:
        train(cfg, tmp_path / f"alone-{cfg.seed}")
    train_batch(cfgs, [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs])
    for cfg in cfgs:
        alone, batched = tmp_path / f"alone-{cfg.seed}", tmp_path / f"batch-{cfg.seed}"
        assert torch.equal(_q(alone), _q(batched))
        assert _summary(alone) == _summary(batched)
        assert compare_run(alone, batched) == []


def _watched_batches(monkeypatch) -> list:
    """The TTDBatches ``train_batch`` makes from now on, in the order made."""
    batches = []
    monkeypatch.setattr("torch_garl.learners.train.TTDBatch",
                        lambda members: batches.append(batch_module.TTDBatch(members)) or batches[-1])
    return batches


def test_a_run_stopped_in_a_batch_resumes_alone_to_the_same_end(ttd_runs, tmp_path,
        monkeypatch, stopping_batch):
    out, cfgs = ttd_runs
    monkeypatch.setattr("torch_garl.learners.train.TTDBatch", stopping_batch(batch_module.TTDBatch, 250))
    summaries = train_batch(cfgs[:2], [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs[:2]])
    assert all(s["stopped"] and s["steps"] == 250 for s in summaries)
    for cfg in cfgs[:2]:
        resume(tmp_path / f"batch-{cfg.seed}")
        assert torch.equal(_q(out / f"alone-{cfg.seed}"), _q(tmp_path / f"batch-{cfg.seed}"))
        assert _summary(out / f"alone-{cfg.seed}") == _summary(tmp_path / f"batch-{cfg.seed}")


def test_runs_stopped_in_a_batch_go_on_as_a_batch_to_the_same_end(ttd_runs, tmp_path,
        monkeypatch, stopping_batch):
    """Two runs stopped at step 250, gone on as a batch and stopped again at 400, go on as one batch
    (``resume=True``) beside a run not yet made there: each ends as alone, file by file."""
    out, cfgs = ttd_runs
    for at in (250, 400):
        with monkeypatch.context() as mp:
            mp.setattr("torch_garl.learners.train.TTDBatch", stopping_batch(batch_module.TTDBatch, at))
            stopped = train_batch(cfgs[:2], [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs[:2]], resume=True)
        assert [s["steps"] for s in stopped] == [at, at] and all(s["stopped"] for s in stopped)
    batches = _watched_batches(monkeypatch)
    summaries = train_batch(cfgs, [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs], resume=True)
    assert [m.loaded for m in batches[0].members] == [True, True, False]
    assert [s["steps"] for s in summaries] == [_summary(out / f"alone-{cfg.seed}")["steps"] for cfg in cfgs]
    for cfg in cfgs:
        alone, batched = out / f"alone-{cfg.seed}", tmp_path / f"batch-{cfg.seed}"
        assert torch.equal(_q(alone), _q(batched))
        assert _summary(alone) == _summary(batched)
        assert compare_run(alone, batched) == []
    with pytest.raises(RunDirError, match="has finished"):  # a finished run is reused, not gone on with
        train_batch(cfgs[:2], [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs[:2]], resume=True)


def test_compare_goes_on_with_its_stopped_runs_as_a_batch(ttd_runs, tmp_path,
        monkeypatch, stopping_batch):
    """A compare stopped mid-batch (Ctrl-C: each run saves its checkpoint), run again, goes on with its
    stopped runs as one batch: each ends as alone."""
    out, cfgs = ttd_runs
    with monkeypatch.context() as mp, pytest.raises(KeyboardInterrupt):
        mp.setattr("torch_garl.learners.train.TTDBatch", stopping_batch(batch_module.TTDBatch, 250))
        compare(["ttd"], [5, 6, 7], tmp_path, workers=1, overrides=TTD)
    batches = _watched_batches(monkeypatch)
    results = compare(["ttd"], [5, 6, 7], tmp_path, workers=1, overrides=TTD)
    assert len(batches) == 1 and all(m.loaded for m in batches[0].members)
    assert not any(r["reused"] for r in results)
    for cfg in cfgs:
        assert compare_run(out / f"alone-{cfg.seed}", tmp_path / "runs" / f"ttd-{cfg.seed}") == []


def test_runs_started_from_others_go_as_a_batch_each_the_run_alone(ttd_runs, tmp_path):
    """``train --from`` runs (adaptation's moved runs) as one batch, each from its own source, in another
    world, beside a run from scratch: each is the run its ``train(..., start_from=...)`` makes alone,
    ``from.json`` included; a job started from another goes in its config's batch, a seed once a batch."""
    out, _ = ttd_runs
    room = [*TTD, "env.world=testing", "test.world=testing"]
    moved = _configs("ttd", (5, 6, 7), room)
    sources = [out / "alone-5", out / "alone-6", None]
    for cfg, src in zip(moved, sources):
        train(cfg, tmp_path / f"alone-{cfg.seed}", start_from=src)
    train_batch(moved, [tmp_path / f"batch-{cfg.seed}" for cfg in moved], start_from=sources)
    for cfg, src in zip(moved, sources):
        alone, batched = tmp_path / f"alone-{cfg.seed}", tmp_path / f"batch-{cfg.seed}"
        if src is not None:
            assert json.loads((batched / "from.json").read_text())["run"] == str(src)
            assert not torch.equal(_q(alone), _q(src))
        assert torch.equal(_q(alone), _q(batched))
        assert _summary(alone) == _summary(batched)
        assert compare_run(alone, batched) == []
    jobs = [("ttd", s, str(tmp_path / f"{kind}-{s}"), room, *([str(out / f"alone-{s}")] if kind == "moved" else []))
            for s in (5, 6) for kind in ("moved", "scratch")]
    batches, alone = batch_jobs(jobs, 32)
    assert [[Path(j[2]).name for j in b] for b in batches] == [["moved-5", "moved-6"], ["scratch-5", "scratch-6"]]
    assert alone == []
    with pytest.raises(RunDirError, match="cannot start from itself"):
        train_batch(moved[:1], [sources[0]], start_from=sources[:1], overwrite=True)
    assert (sources[0] / "summary.json").exists()  # (refused before anything was written)


def test_robots_with_their_own_seeds_read_what_they_would_alone():
    """17 robots (past the batch size where the shared generator's env casts in float32), random actions."""
    seeds = list(range(40, 57))
    batch = Nomad200Env(batch_size=(len(seeds),), seeds=seeds)
    alone = [Nomad200Env(seed=s) for s in seeds]
    td = batch.reset()
    tds = [env.reset() for env in alone]
    g = torch.Generator().manual_seed(0)
    for _ in range(30):
        action = torch.randint(batch.n_actions, (len(seeds),), generator=g)
        td = batch.step_and_maybe_reset(td.set("action", action))[1]
        tds = [env.step_and_maybe_reset(t.set("action", action[i]))[1] for i, (env, t) in enumerate(zip(alone, tds))]
        for i, t in enumerate(tds):
            assert torch.equal(td["sonar"][i], t["sonar"]) and torch.equal(td["pose"][i], t["pose"])
    assert torch.equal(batch.rng_state(robot=3), alone[3].rng_state())


def test_groups_of_robots_with_their_own_seeds_read_what_their_env_would_alone():
    """3 groups of 20 robots (each group cast in float32, as a 20-robot env casts): each group's start
    poses, sonar and generator are a 20-robot env's; a group that idles draws nothing in its steps."""
    seeds, N = [7, 8, 9], 20
    batch = Nomad200Env(batch_size=(len(seeds) * N,), seeds=seeds)
    alone = [Nomad200Env(batch_size=(N,), seed=s) for s in seeds]
    assert batch.group_size == N
    td, tds = batch.reset(), [env.reset() for env in alone]
    g = torch.Generator().manual_seed(0)
    for t in range(30):
        idle = t >= 20  # group 2 stops at step 20; its env alone stops there too
        batch.set_idle([False, False, idle])
        action = torch.randint(batch.n_actions, (len(seeds) * N,), generator=g)
        td = batch.step_mdp(batch.step(td.set("action", action)))  # (a GA rollout's steps: no resets)
        for k, env in enumerate(alone):
            if k == 2 and idle:
                continue
            tds[k] = env.step_mdp(env.step(tds[k].set("action", action[k * N:(k + 1) * N])))
            assert torch.equal(td["sonar"][k * N:(k + 1) * N], tds[k]["sonar"])
            assert torch.equal(td["pose"][k * N:(k + 1) * N], tds[k]["pose"])
    for k, env in enumerate(alone):
        assert torch.equal(batch.rng_state(robot=k * N + 5), env.rng_state())
    with pytest.raises(ConfigError, match="one seed per robot"):
        Nomad200Env(batch_size=(6,), seeds=[1, 2, 3, 4])


def test_an_idle_robot_neither_fails_nor_comes_back_while_the_others_go_on_as_alone():
    """A batch of runs leaves an ended run's robot idle (``set_robot_idle``). Idled where its reading is
    out of the band (r = -1, which k steps in a row would make a failure), it stays parked there, never
    done (so never auto-reset), while the robots beside it read and move as they would alone."""
    from torch_garl.learners.batch import set_robot_idle

    seeds = [3, 4, 5]
    batch = Nomad200Env(batch_size=(3,), seeds=seeds)
    alone = [Nomad200Env(seed=s) for s in seeds[1:]]
    td, tds = batch.reset(), [env.reset() for env in alone]
    g = torch.Generator().manual_seed(1)
    straight = int(np.flatnonzero(np.isclose(batch.action_values, 0.0))[0])
    parked, failures = None, 0
    for _ in range(400):
        action = torch.randint(batch.n_actions, (3,), generator=g)
        action[0] = straight
        nxt, td = batch.step_and_maybe_reset(td.set("action", action))
        if parked is not None:
            assert not bool(nxt["next", "done"][0]) and torch.equal(td["pose"][0], parked)
        elif float(nxt["next", "reward"][0]) < 0 and not bool(nxt["next", "done"][0]):
            set_robot_idle(batch, 0, True)  # out of the band: a failure within k steps, were it going
            parked = td["pose"][0].clone()
        for k, env in enumerate(alone):
            step, tds[k] = env.step_and_maybe_reset(tds[k].set("action", action[k + 1]))
            failures += int(step["next", "terminated"])
            assert torch.equal(td["sonar"][k + 1], tds[k]["sonar"]) and torch.equal(td["pose"][k + 1], tds[k]["pose"])
    assert parked is not None and failures > 0  # (the others failed and were reset meanwhile)
    assert batch.sim.bodies.parked.tolist() == [True, False, False]
    set_robot_idle(batch, 0, False)
    assert not batch.sim.bodies.parked.any()
    set_robot_idle(batch, 0, True)
    batch.reset(td.empty().set("_reset", torch.tensor([[True], [False], [False]])))  # put anew: it goes again
    assert not batch.sim.idle.any() and not batch.sim.bodies.parked.any()


def test_the_shipped_advice_blocks_advise_each_row_as_alone():
    """The fuzzy advice blocks are ``rowwise``: a batch of robots (of several runs) is advised in one call,
    each row as it is alone and as in a group of 20 (a GA env's population)."""
    g = torch.Generator().manual_seed(0)
    sonar = torch.cat([torch.as_tensor(collect_sonar("training", 200, robots=4, profile="noisy", seed=9)[0],
                                       dtype=torch.float32).reshape(-1, 16),
                       0.15 + 6.35 * torch.rand(2000, 16, generator=g), 0.15 + 1.5 * torch.rand(2000, 16, generator=g)])
    sonar = sonar[:len(sonar) // 20 * 20]
    for block in make_advice((1.0, 1.7)):
        assert block.rowwise
        together = block(sonar)
        assert torch.equal(together, torch.cat([block(sonar[r:r + 20]) for r in range(0, len(sonar), 20)]))
        assert torch.equal(together[:300], torch.cat([block(sonar[r:r + 1]) for r in range(300)]))


@pytest.mark.parametrize("som_name", ["default", "general"])
def test_states_by_group_are_each_group_alone(som_name):
    som = load_som(som_name)
    sonar = torch.as_tensor(collect_sonar("training", 200, robots=4, profile="noisy", seed=9)[0],
                            dtype=torch.float32).reshape(-1, 16)[:180]
    blocks = torch.cat([som.fast_unit(sonar[r:r + 20]) for r in range(0, len(sonar), 20)])
    assert torch.equal(som.fast_unit(sonar, group=20), blocks)


@pytest.mark.parametrize("som_name", ["default", "general"])
def test_states_as_alone_are_each_row_alone(som_name):
    som = load_som(som_name)
    sonar = torch.as_tensor(collect_sonar("training", 200, robots=4, profile="noisy", seed=9)[0],
                            dtype=torch.float32).reshape(-1, 16)
    rows = torch.stack([som.unit(sonar[i:i + 1])[0] for i in range(len(sonar))])
    assert torch.equal(som.fast_unit(sonar, alone=True), rows)
    if som_name == "general":  # its features in one torch call: each row as computed alone (FeatureUnits)
        alone = torch.cat([som.state_input(sonar[i:i + 1]) for i in range(len(sonar))])
        assert torch.equal(som.state_input(sonar), alone)


def test_only_ttd_configs_that_differ_in_seed_go_as_a_batch(tmp_path):
    with pytest.raises(ConfigError, match="one learner.*dqn, ttd"):
        train_batch(_configs("dqn", (0,), []) + _configs("ttd", (1,), []), [tmp_path / "a", tmp_path / "b"])
    mixed = _configs("ttd", (0,), []) + _configs("ttd", (1,), ["ttd.lmbda=0.5"])
    with pytest.raises(ConfigError, match="seeds only, found ttd.lmbda"):
        train_batch(mixed, [tmp_path / "a", tmp_path / "b"])
    assert not (tmp_path / "a").exists()


def test_compare_batches_new_ttd_ga_rl_and_dqn_runs(tmp_path):
    jobs = [("ttd", s, str(tmp_path / f"ttd-{s}"), []) for s in range(5)] + \
        [("ga_rl", s, str(tmp_path / f"ga-{s}"), []) for s in range(3)] + \
        [("dqn", s, str(tmp_path / f"dqn-{s}"), []) for s in range(3)]
    batches, alone = batch_jobs(jobs, 2)
    assert [[(j[0], j[1]) for j in b] for b in batches] == [[("ttd", 0), ("ttd", 1)], [("ttd", 2), ("ttd", 3)],
                                                            [("ga_rl", 0), ("ga_rl", 1)], [("dqn", 0), ("dqn", 1)]]
    assert [(j[0], j[1]) for j in alone] == [("ttd", 4), ("ga_rl", 2), ("dqn", 2)]
    results = compare(["ttd"], 2, tmp_path / "cmp", workers=1, overrides=["convergence.max_steps=100"])
    assert [r["steps"] for r in results] == [100, 100] and not any(r["reused"] for r in results)
    again = compare(["ttd"], 2, tmp_path / "cmp", workers=1, overrides=["convergence.max_steps=100"])
    assert all(r["reused"] for r in again)
    assert np.isfinite([r["wall_s"] for r in again]).all()


def test_a_bar_of_runs_is_told_the_minutes_a_batch_drives_before_its_runs_end(tmp_path):
    """run_jobs' ``progress.driven``: the simulated minutes of the runs, ended or still in their batch
    (the CLI's bar of runs shows them; a batch's runs end together, near its end)."""

    class Bar:
        def __init__(self):
            self.minutes, self.ended = [], []

        def __call__(self, summary):
            self.ended.append(summary)

        def driven(self, minutes):
            self.minutes.append((minutes, len(self.ended)))

    bar = Bar()
    tiny = ["convergence.max_steps=300", "logging.checkpoint_every=100000"]
    results = run_jobs([("ttd", s, str(tmp_path / f"ttd-{s}"), tiny) for s in (0, 1)], workers=1, batch=32,
                       progress=bar)
    minutes = [m for m, _ in bar.minutes]
    assert minutes == sorted(minutes) and minutes[-1] == pytest.approx(sum(r["minutes"] for r in results))
    assert any(m > 0 and ended == 0 for m, ended in bar.minutes)  # told before any run had ended


def test_a_configs_seeds_go_as_one_batch_a_worker_where_its_batches_are_fewer(tmp_path):
    """One config's seeds on two workers go as two batches, not one batch and an idle core; a group's
    batches differ in size by one at most; a lone run is a task, a finished run to reuse is not; a stopped
    run goes in its config's batch (one started from another run too), but alone where its checkpoint is gone."""
    from torch_garl.files.runs import RunDir

    def sizes(jobs, workers, batch=32):
        return [len(b) for b in batch_jobs(jobs, batch, workers)[0]]

    ttd = [("ttd", s, str(tmp_path / f"ttd-{s}"), []) for s in range(8)]
    assert sizes(ttd, 1) == [8] and sizes(ttd, 2) == [4, 4] and sizes(ttd, 3) == [3, 3, 2]
    assert sizes(ttd, 1, batch=5) == [4, 4] and sizes(ttd, 8) == [] and sizes(ttd, 20) == []  # (8 alone)
    batches, alone = batch_jobs(ttd[:3], 32, 2)
    assert [[j[1] for j in b] for b in batches] == [[0, 1]] and [j[1] for j in alone] == [2]
    two = ttd[:4] + [("ga_rl", s, str(tmp_path / f"ga-{s}"), []) for s in range(4)]
    assert sizes(two, 2) == [4, 4] and sizes(two, 3) == [2, 2, 4]
    assert sizes(ttd + [("dqn", 0, str(tmp_path / "dqn"), [])], 2) == [8]  # a lone DQN run: the other worker's task
    for name, summary in (("finished", {"steps": 9}), ("lost", {"steps": 9, "stopped": True}), ("killed", None),
                          ("from", None)):
        rd = RunDir(tmp_path / name)
        rd.path.mkdir()
        rd.write_config(_configs("ttd", (9,), [])[0])
        if summary is not None:
            rd.write_summary(summary)
    (tmp_path / "from" / "from.json").write_text("{}")
    assert sizes(ttd + [("ttd", 9, str(tmp_path / "finished"), [])], 2) == [4, 4]  # reused at once: no task
    assert sizes(ttd + [("ttd", 9, str(tmp_path / "lost"), [])], 2) == [8]  # its checkpoint gone: refused alone
    assert sizes(ttd + [("ttd", 9, str(tmp_path / "from"), [])], 2) == [5, 4]  # stopped, started from another: batched
    batches, alone = batch_jobs(ttd + [("ttd", 9, str(tmp_path / "killed"), [])], 32, 2)  # stopped: in its batch
    assert [[j[1] for j in b] for b in batches] == [[0, 1, 2, 3, 4], [5, 6, 7, 9]] and alone == []
