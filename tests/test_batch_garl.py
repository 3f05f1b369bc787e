"""The seeds of a GA + RL config as one batch (issue 31, items 1-2): each run of a batch is the run it is
alone -- torch.equal Q-tables and populations, the same summary (but wall time), problems.csv, metrics
and checkpoints -- for the paper's GA + RL, both support-module configs, the general config (soft
states, the shaped reward with a wall ahead, back-offs, advice) and the rooms config (a world set);
a run stopped in a batch resumes alone to the same end, and a run that spends its budget first leaves
the others as they are alone."""

from __future__ import annotations

import json
import runpy
from pathlib import Path

import pytest
import torch

from torch_garl.config import RunConfig, load_config
from torch_garl.errors import ConfigError
from torch_garl.learners import garl_batch
from torch_garl.learners.train import resume, train, train_batch

compare_run = runpy.run_path(str(Path(__file__).resolve().parents[1] / "benchmarks" / "same_runs.py"))["compare_run"]

SEEDS = (0, 1, 2)
# short budgets whose local problems end inside them (a chromosome solves at 30 steps, a problem is
# given up or backed off after 2 stalled generations): every run meets several, and goes back to its
# greedy run after them
SHORT = ["ga.solve_steps=30", "ga.patience=2", "logging.log_every=100", "logging.checkpoint_every=250"]
BUDGETS = {"ga_rl": 700, "ga_rl_advice1": 600, "ga_rl_advice2": 600, "ga_rl_general": 800,
           "ga_rl_rooms": 900}  # (general: a back-off in it; rooms: a world set, robots moved between its rooms)


def _configs(name: str, seeds=SEEDS, overrides=SHORT) -> list[RunConfig]:
    budget = [f"convergence.max_steps={BUDGETS[name]}"] if name in BUDGETS else []
    return [load_config(RunConfig, name, [f"seed={s}", *budget, *overrides]) for s in seeds]


def _checkpoint(run: Path) -> dict:
    return torch.load(run / "checkpoint.pt", weights_only=True)


def _summary(run: Path) -> dict:
    return {k: v for k, v in json.loads((run / "summary.json").read_text()).items() if k not in ("wall_s", "steps_per_s")}


def _same_run(alone: Path, batched: Path) -> None:
    a, b = _checkpoint(alone), _checkpoint(batched)
    assert torch.equal(a["ttd"]["q"], b["ttd"]["q"])
    assert torch.equal(a["extra"]["population"], b["extra"]["population"])
    assert _summary(alone) == _summary(batched)
    assert (alone / "problems.csv").read_text() == (batched / "problems.csv").read_text()


class EndTicks(garl_batch.GARLBatch):
    """A GARLBatch that records the tick at which each run ends."""

    max_wait = 10**6  # a run in a GA phase waits until none is greedy: generations go together often

    def __init__(self, members):
        super().__init__(members)
        self.tick, self.ended = 0, {}

    def step(self, t0):
        super().step(t0)
        self.tick += 1
        for i, m in enumerate(self.members):
            if not self.running[i]:
                self.ended.setdefault(m.cfg.seed, self.tick)


@pytest.fixture(scope="module")
def ga_rl_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("garl_batch")
    cfgs = _configs("ga_rl")
    for cfg in cfgs:
        train(cfg, out / f"alone-{cfg.seed}")
    return out, cfgs, _train_batch(cfgs, [out / f"batch-{cfg.seed}" for cfg in cfgs])


def _train_batch(cfgs, outs, batch=EndTicks, **kw):
    """train_batch with ``batch`` for GARLBatch; returns the batch."""
    batches = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("torch_garl.learners.train.GARLBatch", lambda members: batches.append(batch(members)) or batches[-1])
        train_batch(cfgs, outs, **kw)
    return batches[0]


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n == "ga_rl_rooms" else n
                                  for n in BUDGETS])  # (the rooms config's world set: ~30 s, a slow test)
def test_a_ga_rl_run_in_a_batch_is_the_run_alone(name, ga_rl_runs, tmp_path):
    if name == "ga_rl":
        out, batch = ga_rl_runs[0], ga_rl_runs[2]
    else:
        out = tmp_path
        cfgs = _configs(name)
        for cfg in cfgs:
            train(cfg, out / f"alone-{cfg.seed}")
        batch = _train_batch(cfgs, [out / f"batch-{cfg.seed}" for cfg in cfgs])
    assert max(batch.together) >= 2  # (generations evaluated together: each group its run's GA env alone)
    for seed in SEEDS:
        alone, batched = out / f"alone-{seed}", out / f"batch-{seed}"
        summary = _summary(alone)
        # the short budget covers GA phases that end: the robot went back to the batch's env after them
        assert summary["local_problems"] >= 2 and summary["solved"] + summary["given_up"] >= 1
        _same_run(alone, batched)
        assert compare_run(alone, batched) == []  # every file: checkpoint, policy, visits, metrics
    if name == "ga_rl_general":  # its back-off (a problem searched again from further back) is covered too
        assert sum(_summary(out / f"alone-{s}")["backed_off"] for s in SEEDS) >= 1


def test_generations_of_runs_in_a_ga_phase_at_once_are_evaluated_together(ga_rl_runs):
    """Ticks at which two or three runs were in a GA phase evaluated their generations in one env (the
    runs above are nonetheless the runs alone)."""
    batch = ga_rl_runs[2]
    assert sum(n >= 2 for n in batch.together) >= 3
    assert set(batch.ga_envs) <= {2, 3}  # (one run alone evaluates in its own GA env)


@pytest.mark.parametrize("schedule", ["together", "at once"])
def test_runs_of_two_passes_and_back_to_the_start_are_the_runs_alone(schedule, tmp_path):
    """``ga.passes: 2`` (a second pass only of the runs whose first had a solver: rounds of fewer runs)
    and ``ga.resume_from: start``; generations evaluated together, and (``max_wait`` 0) as they come."""
    cfgs = _configs("ga_rl", overrides=[*SHORT, "ga.passes=2", "ga.resume_from=start", "convergence.max_steps=500"])
    batch = type("Batch", (EndTicks,), {"max_wait": 10**6 if schedule == "together" else 0})
    for cfg in cfgs:
        train(cfg, tmp_path / f"alone-{cfg.seed}")
    b = _train_batch(cfgs, [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs], batch)
    if schedule == "together":
        assert max(b.together) >= 2
    assert sum(_summary(tmp_path / f"alone-{s}")["solved"] for s in SEEDS) >= 1
    for seed in SEEDS:
        _same_run(tmp_path / f"alone-{seed}", tmp_path / f"batch-{seed}")
        assert compare_run(tmp_path / f"alone-{seed}", tmp_path / f"batch-{seed}") == []


def test_a_run_that_spends_its_budget_first_leaves_the_others_as_alone(ga_rl_runs):
    """Every run spends its budget (the same number of robot steps), but the runs that spend more of it
    in GA phases end ticks before the others, which go on (greedy steps and generations) to the same
    end as alone."""
    out, _, batch = ga_rl_runs
    first, last = sorted(batch.ended.values())[0], sorted(batch.ended.values())[-1]
    assert last > first + 10
    for seed in SEEDS:
        assert _summary(out / f"batch-{seed}")["steps"] == BUDGETS["ga_rl"]
        assert compare_run(out / f"alone-{seed}", out / f"batch-{seed}") == []


def _stopping_batch(when, phases: list):
    """A GARLBatch that stops every run once ``when(ticks, {the runs' phases})`` holds, recording their
    phases in ``phases``."""

    class StoppingBatch(garl_batch.GARLBatch):
        ticks = 0

        def step(self, t0):
            super().step(t0)
            self.ticks += 1
            now = {m.phase for m in self.members}
            if when(self.ticks, now):
                phases.extend(m.phase for m in self.members)
                self.stop()

    return StoppingBatch


def test_a_run_stopped_in_a_batch_resumes_alone_to_the_same_end(ga_rl_runs, tmp_path, monkeypatch):
    """Stopped while one run searches a local problem (its robot in its own env) and another runs greedy
    (its robot in the batch's env): both checkpoints resume alone."""
    out, cfgs, _ = ga_rl_runs
    phases = []
    monkeypatch.setattr("torch_garl.learners.train.GARLBatch",
                        _stopping_batch(lambda ticks, now: ticks >= 5 and now == {"greedy", "ga"}, phases))
    summaries = train_batch(cfgs, [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs])
    assert all(s["stopped"] for s in summaries) and set(phases) == {"greedy", "ga"}
    for cfg in cfgs:
        resume(tmp_path / f"batch-{cfg.seed}")
        _same_run(out / f"alone-{cfg.seed}", tmp_path / f"batch-{cfg.seed}")


def test_runs_stopped_in_a_batch_go_on_as_a_batch_to_the_same_end(ga_rl_runs, tmp_path, monkeypatch):
    """Stopped while one run searches a local problem (its robot in its own env) and another runs greedy,
    the runs go on as one batch from their checkpoints (``resume=True``): each ends as alone."""
    out, cfgs, _ = ga_rl_runs
    phases = []
    with monkeypatch.context() as mp:
        mp.setattr("torch_garl.learners.train.GARLBatch",
                   _stopping_batch(lambda ticks, now: ticks >= 5 and now == {"greedy", "ga"}, phases))
        train_batch(cfgs, [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs])
    assert set(phases) == {"greedy", "ga"}
    batch = _train_batch(cfgs, [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs], resume=True)
    assert all(m.loaded for m in batch.members)
    for cfg in cfgs:
        _same_run(out / f"alone-{cfg.seed}", tmp_path / f"batch-{cfg.seed}")
        assert compare_run(out / f"alone-{cfg.seed}", tmp_path / f"batch-{cfg.seed}") == []


def test_runs_stopped_alone_go_on_as_a_batch_to_the_same_end(ga_rl_runs, tmp_path, stopped_run):
    """Runs stopped alone (``--sequential``, or an older study) at different steps, in a GA phase or not,
    go on as one batch from their checkpoints: each ends as alone."""
    from torch_garl.learners.garl import GARLLearner

    out, cfgs, _ = ga_rl_runs
    phases = {}
    for cfg, stop_at in zip(cfgs, (200, 300, 400)):
        stopped_run(GARLLearner, cfg, tmp_path / f"cut-{cfg.seed}", stop_at,
                    watch=lambda learner: phases.__setitem__(learner.cfg.seed, learner.phase))
    assert set(phases.values()) >= {"ga", "greedy"}  # (the phase each was in at its last report)
    batch = _train_batch(cfgs, [tmp_path / f"cut-{cfg.seed}" for cfg in cfgs], resume=True)
    assert all(m.loaded for m in batch.members)
    for cfg in cfgs:
        _same_run(out / f"alone-{cfg.seed}", tmp_path / f"cut-{cfg.seed}")


def test_runs_started_from_others_go_as_a_batch_each_the_run_alone(ga_rl_runs, tmp_path):
    """GA + RL runs started from finished runs (``train --from``: Q and the last population), in another
    world, as one batch: each is the run it is alone."""
    out, _, _ = ga_rl_runs
    moved = _configs("ga_rl", overrides=[*SHORT, "env.world=testing", "test.world=testing"])
    sources = [out / f"alone-{cfg.seed}" for cfg in moved]
    for cfg, src in zip(moved, sources):
        train(cfg, tmp_path / f"alone-{cfg.seed}", start_from=src)
    _train_batch(moved, [tmp_path / f"batch-{cfg.seed}" for cfg in moved], start_from=sources)
    for cfg in moved:
        _same_run(tmp_path / f"alone-{cfg.seed}", tmp_path / f"batch-{cfg.seed}")
        assert compare_run(tmp_path / f"alone-{cfg.seed}", tmp_path / f"batch-{cfg.seed}") == []


def test_ga_rl_configs_that_differ_in_seed_go_as_a_batch_and_no_others(tmp_path):
    mixed = _configs("ga_rl", (0,)) + _configs("ttd", (1,), [])
    with pytest.raises(ConfigError, match="one learner.*ga_rl, ttd"):
        train_batch(mixed, [tmp_path / "a", tmp_path / "b"])
    other = _configs("ga_rl", (0,)) + _configs("ga_rl", (1,), [*SHORT, "ga.population=10"])
    with pytest.raises(ConfigError, match="ga.population"):
        train_batch(other, [tmp_path / "a", tmp_path / "b"])
    assert not (tmp_path / "a").exists()


def test_compare_runs_a_ga_rl_configs_new_seeds_as_one_batch(tmp_path, monkeypatch):
    from torch_garl.experiments import compare as compare_module

    batches = []
    real = compare_module.train_batch
    monkeypatch.setattr(compare_module, "train_batch", lambda cfgs, outs, **kw: batches.append([c.seed for c in cfgs]) or real(cfgs, outs, **kw))
    overrides = ["convergence.max_steps=200", *SHORT]
    results = compare_module.compare(["ga_rl"], 3, tmp_path / "cmp", workers=1, overrides=overrides, batch=2)
    assert batches == [[0, 1]]  # seed 2, a batch of one, runs alone
    assert [r["steps"] for r in results] == [200, 200, 200] and not any(r["reused"] for r in results)
    again = compare_module.compare(["ga_rl"], 3, tmp_path / "cmp", workers=1, overrides=overrides, batch=2)
    assert all(r["reused"] for r in again) and batches == [[0, 1]]


@pytest.mark.slow  # (~11 s)
def test_runs_that_explore_between_greedy_trials_are_the_runs_alone(tmp_path):
    """``ga.explore`` (Boltzmann steps between greedy trials, a trial's failure a local problem, exploring
    again after it) on the general config: every phase (explore, greedy, GA) met, each run of the batch
    the run alone; and its checkpoint, stopped while one run explores, resumes alone to the same end."""
    overrides = [*SHORT, "ga.explore=true", "convergence.test_every=3"]
    cfgs = _configs("ga_rl_general", overrides=overrides)
    for cfg in cfgs:
        train(cfg, tmp_path / f"alone-{cfg.seed}")
    batch = _train_batch(cfgs, [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs])
    assert max(batch.together) >= 2
    for seed in SEEDS:
        summary = _summary(tmp_path / f"alone-{seed}")
        assert summary["explore_failures"] >= 6 and summary["greedy_trials"] >= 2
        assert summary["local_problems"] >= 2 and summary["local_problems"] <= summary["greedy_trials"]
        _same_run(tmp_path / f"alone-{seed}", tmp_path / f"batch-{seed}")
        assert compare_run(tmp_path / f"alone-{seed}", tmp_path / f"batch-{seed}") == []

    phases = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("torch_garl.learners.train.GARLBatch",
                   _stopping_batch(lambda ticks, now: ticks >= 200 and "explore" in now, phases))
        summaries = train_batch(cfgs, [tmp_path / f"stop-{cfg.seed}" for cfg in cfgs])
    assert all(s["stopped"] for s in summaries) and "explore" in phases
    for cfg in cfgs:
        resume(tmp_path / f"stop-{cfg.seed}")
        _same_run(tmp_path / f"alone-{cfg.seed}", tmp_path / f"stop-{cfg.seed}")


def test_a_checkpoint_that_explores_without_ga_explore_is_refused(tmp_path):
    from torch_garl.errors import CheckpointError
    from torch_garl.learners.garl import GARLLearner


    cfg = _configs("ga_rl_general", (0,), [*SHORT, "ga.explore=true", "convergence.max_steps=50"])[0]
    train(cfg, tmp_path / "run")
    state = _checkpoint(tmp_path / "run")
    assert state["extra"]["phase"] == "explore" and state["extra"]["temperature"].shape == (220,)
    plain = _configs("ga_rl_general", (0,), [*SHORT, "convergence.max_steps=50"])[0]
    learner = GARLLearner(plain)
    with pytest.raises(CheckpointError, match="extra.phase.*'greedy' or 'ga'.*ga.explore is off"):
        learner.load_state_dict(state)


CONFIRM = [*SHORT, "convergence.confirm_steps=60", "convergence.window=60", "convergence.max_steps=3000"]


def test_a_confirmed_run_exports_the_table_that_ran_its_confirming_steps(tmp_path, monkeypatch):
    """``convergence.confirm_steps``: past its window a greedy run acts by the table as it was there while Q
    learns on, and converges only when that table has run the confirming steps clean too: the policy
    file holds exactly that table (without it, the exported table is Q after the window's updates, a
    table the window never ran)."""
    from torch_garl.files.policy_file import read_policy_file
    from torch_garl.rules.policy import GreedyPolicy

    acted = []
    forward = GreedyPolicy.forward

    def recording(self, td):
        out = forward(self, td)
        acted.append((int(td.get("state")), int(out.get("action"))))
        return out

    monkeypatch.setattr(GreedyPolicy, "forward", recording)
    cfg = _configs("ga_rl", (1,), CONFIRM)[0]
    summary = train(cfg, tmp_path / "run")
    assert summary["converged"] and summary["local_problems"] >= 1
    tensors, _ = read_policy_file(tmp_path / "run" / "policy.pt")
    confirming = acted[-cfg.convergence.confirm_steps:]
    assert all(int(tensors["greedy"][s]) == a for s, a in confirming)  # the exported table ran them
    assert torch.equal(tensors["greedy"], tensors["q"].argmax(-1))
    learnt = _checkpoint(tmp_path / "run")["ttd"]["q"]  # Q learnt on during them ...
    assert not torch.equal(learnt, tensors["q"])  # ... and is not what the policy file holds


@pytest.mark.slow  # (~15 s)
def test_confirming_runs_in_a_batch_are_the_runs_alone_and_resume_exactly(tmp_path):
    """``convergence.confirm_steps`` batched: each run of the batch the run alone (converged ones too,
    their held tables exported), and a checkpoint stopped in a greedy run resumes alone to the same end."""
    cfgs = _configs("ga_rl", overrides=CONFIRM)
    for cfg in cfgs:
        train(cfg, tmp_path / f"alone-{cfg.seed}")
    _train_batch(cfgs, [tmp_path / f"batch-{cfg.seed}" for cfg in cfgs])
    assert any(_summary(tmp_path / f"alone-{s}")["converged"] for s in SEEDS)
    for seed in SEEDS:
        _same_run(tmp_path / f"alone-{seed}", tmp_path / f"batch-{seed}")
        assert compare_run(tmp_path / f"alone-{seed}", tmp_path / f"batch-{seed}") == []
    held = []

    class StopWhileHeld(garl_batch.GARLBatch):  # stops every run once one acts by its held table
        def step(self, t0):
            super().step(t0)
            if any(m.held is not None for m in self.members) and not held:
                held.extend(m.cfg.seed for m in self.members if m.held is not None)
                self.stop()

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("torch_garl.learners.train.GARLBatch", StopWhileHeld)
        summaries = train_batch(cfgs, [tmp_path / f"stop-{cfg.seed}" for cfg in cfgs])
    assert held and all(s["stopped"] for s, cfg in zip(summaries, cfgs) if cfg.seed in held)
    assert _checkpoint(tmp_path / f"stop-{held[0]}")["extra"]["held"].shape == (220, 9)
    for cfg, s in zip(cfgs, summaries):
        if s["stopped"]:
            resume(tmp_path / f"stop-{cfg.seed}")
        _same_run(tmp_path / f"alone-{cfg.seed}", tmp_path / f"stop-{cfg.seed}")
        assert compare_run(tmp_path / f"alone-{cfg.seed}", tmp_path / f"stop-{cfg.seed}") == []


def test_confirm_steps_are_refused_for_a_learner_without_greedy_runs():
    with pytest.raises(ConfigError, match="convergence.confirm_steps: GA \\+ RL's greedy runs only.*ttd"):
        load_config(RunConfig, "ttd", ["convergence.confirm_steps=100"])
    with pytest.raises(ConfigError, match="convergence.confirm_steps: expected a number of steps >= 0, found -1"):
        load_config(RunConfig, "ga_rl", ["convergence.confirm_steps=-1"])
