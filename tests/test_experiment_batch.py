"""Every ``experiment`` batches its seeds (and its runs' tests) by default (issue 31, item 1) and
``--sequential`` keeps the path of one seed after another: both give the same runs (summary.json but
wall time, Q-tables ``torch.equal``, every other file, the tests' files) and the same report; DQN, runs
started from another run and runs to reuse go alone."""

from __future__ import annotations

import json
import runpy
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_garl.cli import build_parser, main
from torch_garl.config import COMPARE_BATCH, RunConfig
from torch_garl.experiments.compare import batch_jobs
from torch_garl.files.runs import RunDir

compare_run = runpy.run_path(str(Path(__file__).resolve().parents[1] / "benchmarks" / "same_runs.py"))["compare_run"]

TINY = ["convergence.max_steps=150", "test.minutes=0.05", "logging.checkpoint_every=100000"]
EXPERIMENTS = ("paper", "factors", "generality", "mappers", "adaptation", "corners")
WALL = ("wall_s", "steps_per_s", "reused")


def _summary(run: Path) -> dict:
    return {k: v for k, v in json.loads((run / "summary.json").read_text()).items() if k not in WALL}


def _q(run: Path) -> torch.Tensor:
    return torch.load(RunDir(run).policy_file, weights_only=True)["tensors"]["q"]


def _runs(out: Path) -> list[Path]:
    return sorted(p.parent.relative_to(out) for p in out.rglob("summary.json"))


def _same_tests(a: Path, b: Path) -> None:
    """The runs' tests (eval_*.json, eval_*.npz) are the same, but for wall time and where they ran."""
    names = sorted(p.name for p in a.glob("eval_*"))
    assert names == sorted(p.name for p in b.glob("eval_*"))
    for name in names:
        if name.endswith(".json"):
            assert keep(json.loads((a / name).read_text())) == keep(json.loads((b / name).read_text())), name
        elif name.endswith(".md"):  # a suite's table: its first line names the run and the folder
            assert (a / name).read_text().splitlines()[1:] == (b / name).read_text().splitlines()[1:], name
        elif name.endswith(".png"):
            assert (a / name).read_bytes() == (b / name).read_bytes(), name
        else:
            x, y = np.load(a / name), np.load(b / name)
            assert all(np.array_equal(x[k], y[k]) for k in x.files if k != "meta"), name


def _same_runs(a: Path, b: Path) -> None:
    """The run directories under ``a`` and ``b`` are the same runs, file by file."""
    runs = _runs(a)
    assert runs and runs == _runs(b)
    for rel in runs:
        assert _summary(a / rel) == _summary(b / rel), rel
        _same_tests(a / rel, b / rel)
        faults = [f for f in compare_run(a / rel, b / rel) if not f.startswith("eval_")]
        if RunDir(a / rel).read_config().learner == "dqn":  # no Q-table; its replay buffer's unfilled slots
            faults = [f for f in faults if ".replay_buffer." not in f]  # hold whatever the memory held
        else:
            assert torch.equal(_q(a / rel), _q(b / rel)), rel
        assert faults == [], rel


def keep(obj) -> str:
    """``obj`` (a result, a test, a table row) but its wall times and the run directory and world folder it
    names, as JSON (so that NaN equals NaN)."""
    def drop(x):
        if isinstance(x, dict):
            return {k: drop(v) for k, v in x.items() if k not in ("run", "worlds_folder", *WALL) and "wall" not in k}
        return [drop(v) for v in x] if isinstance(x, list) else x
    return json.dumps(drop(obj), sort_keys=True)


def _without_wall(text: str) -> list[str]:
    """A Markdown report's lines but those that give wall time, and its tables but their wall-time columns."""
    lines, drop = [], []
    for line in text.splitlines():
        cells = line.split("|")
        if not line.startswith("|"):
            drop = []
            if "wall" not in line.lower():
                lines.append(line)
            continue
        if not drop:
            drop = [i for i, c in enumerate(cells) if "wall" in c.lower()] or [-1]
        lines.append("|".join(c for i, c in enumerate(cells) if i not in drop))
    return lines


@pytest.fixture(scope="module")
def papers(tmp_path_factory):
    """``experiment paper --quick`` on two TTD and two GA + RL seeds and one DQN seed, tiny budgets:
    batched (the default), then ``--sequential``."""
    from torch_garl.experiments.paper import run_paper

    root = tmp_path_factory.mktemp("paper")
    seeds = {"ttd": 2, "ga_rl": 2, "ga_rl_advice1": 0, "ga_rl_advice2": 0, "dqn": 1}
    for name, batch in (("batched", COMPARE_BATCH), ("sequential", None)):
        run_paper(root / name, seeds=seeds, quick=True, workers=1, overrides=[*TINY, "dqn.warmup=50"], batch=batch)
    return root / "batched", root / "sequential"


@pytest.mark.slow  # about 10 s; the factors pair below keeps an experiment batched-against-sequential in the fast suite
def test_experiment_paper_batched_is_the_paper_sequential(papers):
    batched, sequential = papers
    _same_runs(batched / "runs", sequential / "runs")
    results = [json.loads((out / "results.json").read_text()) for out in papers]
    assert [keep(r) for r in results[0]] == [keep(r) for r in results[1]]
    assert [(r["config"], r["seed"]) for r in results[0]] == [("ttd", 0), ("ttd", 1), ("ga_rl", 0), ("ga_rl", 1),
                                                              ("dqn", 0)]
    reports = [_without_wall((out / "report.md").read_text()) for out in papers]
    assert reports[0] == reports[1]


@pytest.mark.slow  # (kept out of the README's test command's three minutes)
def test_experiment_factors_batched_is_factors_sequential(tmp_path):
    from torch_garl.experiments.factors import run_factors

    outs = {name: tmp_path / name for name in ("batched", "sequential")}
    for name, batch in (("batched", 3), ("sequential", None)):  # 3: a level's 2 seeds, and the rows apart
        run_factors(outs[name], factors=["boltzmann.t0"], seeds=2, learners=("ttd",), overrides=TINY, workers=1,
                    batch=batch)
    _same_runs(outs["batched"] / "runs", outs["sequential"] / "runs")
    assert len(_runs(outs["batched"] / "runs")) == 6  # default, t0=0.3, t0=3.0 x 2 seeds
    data = [json.loads((out / "factors.json").read_text()) for out in outs.values()]
    assert [keep(r) for r in data[0]["runs"]] == [keep(r) for r in data[1]["runs"]]
    assert [keep(r) for r in data[0]["rows"]] == [keep(r) for r in data[1]["rows"]]
    reports = [_without_wall((out / "factors.md").read_text()) for out in outs.values()]
    assert reports[0] == reports[1]


def _job(tmp_path, config, seed, name, overrides=(), start=None):
    job = (config, seed, str(tmp_path / name), list(overrides))
    return (*job, start) if start else job


def test_batches_group_the_experiments_jobs_by_their_settings_but_seed(tmp_path):
    """Corners' in-place jobs and generality's regimes batch per room / regime; adaptation's scratch and
    moved runs (--from; each from its source's config.yaml) batch per room and settings, DQN's seeds per settings;
    a config alone in its settings, and a run already in its directory made with other settings, go alone."""
    rooms = [f"env.world={w}" for w in ("training", "corridor")]
    jobs = [_job(tmp_path, "ga_rl", s, f"trained-{s}") for s in (0, 1)]
    jobs += [_job(tmp_path, "ga_rl", s, f"{w}-{s}", [w, "convergence.max_steps=9"]) for w in rooms for s in (0, 1)]
    jobs += [_job(tmp_path, "dqn", s, f"dqn-{s}") for s in (0, 1)]
    jobs += [_job(tmp_path, "dqn", 2, "dqn-2", ["dqn.lr=0.01"])]
    batches, alone = batch_jobs(jobs, COMPARE_BATCH)
    assert [[Path(j[2]).name for j in b] for b in batches] == [["trained-0", "trained-1"],
                                                               ["env.world=training-0", "env.world=training-1"],
                                                               ["env.world=corridor-0", "env.world=corridor-1"],
                                                               ["dqn-0", "dqn-1"]]
    assert [Path(j[2]).name for j in alone] == ["dqn-2"]

    sources = []  # adaptation: a room's jobs name the sources' config.yaml
    for s in (0, 1):
        rd = RunDir(tmp_path / "src" / f"ttd-{s}")
        rd.path.mkdir(parents=True)
        rd.write_config(RunConfig(learner="ttd", seed=s))
        sources.append(str(rd.path))
    room = ["env.world=corridor", "test.world=corridor"]
    scratch = [_job(tmp_path, f"{src}/config.yaml", s, f"scratch-{s}", room) for s, src in enumerate(sources)]
    moved = [_job(tmp_path, f"{src}/config.yaml", s, f"moved-{s}", room, start=src) for s, src in enumerate(sources)]
    RunDir(tmp_path / "scratch-2").path.mkdir()
    RunDir(tmp_path / "scratch-2").write_config(RunConfig(learner="ttd", seed=2))  # a run to reuse or resume
    done = _job(tmp_path, f"{sources[0]}/config.yaml", 2, "scratch-2", room)
    batches, alone = batch_jobs([*moved, *scratch, done], COMPARE_BATCH)
    assert [[Path(j[2]).name for j in b] for b in batches] == [["moved-0", "moved-1"], ["scratch-0", "scratch-1"]]
    assert [Path(j[2]).name for j in alone] == ["scratch-2"]  # (its stored settings not the room's: alone)
    assert [len(j) for j in batches[0]] == [5, 5]  # (the moved runs' jobs keep their sources)
    assert batch_jobs(scratch, 1) == ([], scratch)  # batches of one: alone


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_takes_batch_and_sequential(name):
    parser = build_parser()
    assert parser.parse_args(["experiment", name]).batch == COMPARE_BATCH
    args = parser.parse_args(["experiment", name, "--batch", "4"])
    assert (args.batch, args.sequential) == (4, False)
    assert parser.parse_args(["experiment", name, "--sequential"]).sequential


@pytest.mark.parametrize("name", EXPERIMENTS)
@pytest.mark.parametrize("value", ["0", "-3", "x"])
def test_a_batch_below_one_is_refused_in_one_line(name, value, capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["experiment", name, "--quick", "--out", str(tmp_path / "p"), "--batch", value])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2
    assert err[-1] == f"torch-garl experiment: error: argument --batch: expected an integer >= 1, found " \
                      f"{value if value != 'x' else repr(value)}"
    assert not (tmp_path / "p").exists()


def test_the_experiments_pass_batch_and_sequential_on(monkeypatch, tmp_path):
    """Each experiment's function gets ``batch``: the --batch given, COMPARE_BATCH by default, None with
    --sequential (the function's own default batches too)."""
    import inspect

    from torch_garl.experiments import adaptation, corners, factors, generality, paper

    functions = {"paper": (paper, "run_paper"), "factors": (factors, "run_factors"),
                 "generality": (generality, "run_generality"), "adaptation": (adaptation, "run_adaptation"),
                 "corners": (corners, "run_corners")}
    seen = {}
    for name, (module, attr) in functions.items():
        assert inspect.signature(getattr(module, attr)).parameters["batch"].default == COMPARE_BATCH

        def fake(*args, _name=name, **kw):
            seen[_name] = kw["batch"]
            report = tmp_path / f"{_name}.md"
            report.write_text("# report\n")
            return report

        monkeypatch.setattr(module, attr, fake)
    for flags, want in (([], COMPARE_BATCH), (["--batch", "5"], 5), (["--sequential"], None)):
        for name in functions:
            seen.clear()
            assert main(["experiment", name, "--out", str(tmp_path / name), *flags]) == 0
            assert seen == {name: want}, (name, flags)


def test_runs_over_a_world_set_batch_as_they_run_alone(tmp_path):
    """Generality's generated-set regime (and adaptation's sources in it): robots moved between the rooms
    of a world set, converging in every room, batched, are the runs made one seed after another."""
    from torch_garl.experiments.compare import run_jobs

    world_set = ["env.world=[training,corridor]", "env.room_steps=60", "convergence.every_world=20",
                 "convergence.max_steps=200", "logging.checkpoint_every=100000"]
    for name, batch in (("batched", COMPARE_BATCH), ("sequential", None)):
        jobs = [(c, s, str(tmp_path / name / f"{c}-{s}"), world_set) for c in ("ttd", "ga_rl") for s in (0, 1)]
        assert len(batch_jobs(jobs, batch or 1)[0]) == (2 if batch else 0)
        run_jobs(jobs, workers=1, batch=batch)
    _same_runs(tmp_path / "batched", tmp_path / "sequential")


def test_train_seeds_runs_a_batch_of_the_runs_train_makes_alone(tmp_path, capsys):
    tiny = ["convergence.max_steps=150", "logging.checkpoint_every=100000"]
    assert main(["train", "--config", "ttd", "--seeds", "3:5", "--out", str(tmp_path / "batch"), *tiny]) == 0
    assert "run directories: " in capsys.readouterr().out
    for s in (3, 4):
        assert main(["train", "--config", "ttd", "--out", str(tmp_path / "alone" / f"ttd-{s}"), "--no-progress",
                     f"seed={s}", *tiny]) == 0
    _same_runs(tmp_path / "batch", tmp_path / "alone")
    again = ["train", "--config", "ttd", "--seeds", "3,4", "--out", str(tmp_path / "batch"), "--workers", "1", *tiny]
    assert main(again) == 0
    assert capsys.readouterr().out.count("(reused)") == 2
    for argv, fault in ((["--seeds", "5:2"], "expected FIRST:END"), (["--seeds", "1,1"], "distinct seeds"),
                        (["--seeds", "0:2", "seed=3"], "drop the seed= override"),
                        (["--seeds", "0:2", "--resume", "x"], "cannot go with --resume"),
                        (["--seeds", "0:2", "--batch", "0"], None)):
        if fault is None:
            with pytest.raises(SystemExit):
                main(["train", "--config", "ttd", "--out", str(tmp_path / "bad"), *argv])
            fault = "argument --batch: expected an integer >= 1, found 0"
        else:
            assert main(["train", "--config", "ttd", "--out", str(tmp_path / "bad"), *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert fault in err[-1] and (len(err) == 1 or argv[-1] == "0"), err
    assert not (tmp_path / "bad").exists()


@pytest.fixture
def test_envs(monkeypatch):
    """The groups (seeds) of every protocol §7 test env made: None for a test alone."""
    from torch_garl.reports import evaluate

    made = []
    real = evaluate._test_env

    def test_env(cfg, som, world, robots, seeds=None):
        made.append(None if seeds is None else len(seeds))
        return real(cfg, som, world, robots, seeds)

    monkeypatch.setattr(evaluate, "_test_env", test_env)
    return made


@pytest.mark.slow  # (~16 s)
def test_experiment_corners_tests_batched_are_its_tests_sequential(tmp_path, test_envs):
    """Corners' trained runs tested together (the corner rooms, a held-out suite, the testing world) give
    the tests, runs and report that testing them one after another gives; a second call reuses them all.
    (Noisy sonar: with the ideal one a TTD batch's checkpoint may hold a last sonar reading one ulp off its
    run's alone, a matter of the learners' batch, not of the tests.)"""
    from torch_garl.experiments.corners import run_corners
    from torch_garl.worlds.corners import corner_suite

    held = tmp_path / "held"
    corner_suite([75.0, 85.0], held, minutes=0.2, profile="noisy")
    outs = {name: tmp_path / name for name in ("batched", "sequential")}
    groups = {}
    for name, batch in (("batched", COMPARE_BATCH), ("sequential", None)):
        test_envs.clear()
        run_corners(outs[name], configs=["ttd", "ga_rl"], seeds=3, first_seed=7, angles="60,90", minutes=0.2,
                    profile="noisy", proof_seeds=1, workers=1, overrides=TINY, clone=False, proof_minutes=0.2,
                    suites=[held], worlds=["testing"], batch=batch)
        groups[name] = list(test_envs)
    # batched: the six runs' tests in the corner rooms, the suite and the testing world, one env each
    assert groups["batched"] == [6, 6, 6] and groups["sequential"] == [None] * 18
    _same_runs(outs["batched"] / "runs", outs["sequential"] / "runs")
    data = [json.loads((out / "corners.json").read_text()) for out in outs.values()]
    assert keep(data[0]) == keep(data[1])
    reports = [_without_wall((out / "corners.md").read_text()) for out in outs.values()]
    assert reports[0] == reports[1]
    test_envs.clear()
    run_corners(outs["batched"], configs=["ttd", "ga_rl"], seeds=3, first_seed=7, angles="60,90", minutes=0.2,
                profile="noisy", proof_seeds=1, workers=1, overrides=TINY, clone=False, proof_minutes=0.2,
                suites=[held], worlds=["testing"])
    assert test_envs == []  # every test reused


@pytest.mark.slow  # about 30 s; the corners pair above keeps the batched tests of an experiment in the fast suite
def test_experiment_generality_tests_batched_are_its_tests_sequential(tmp_path, test_envs):
    """Generality's runs tested together (the testing world within each batch of runs, then the held-out
    suite) give the tests and report of one after another; DQN's tests go together apart from the tabular runs'."""
    from torch_garl.experiments.generality import run_generality

    outs = {name: tmp_path / name for name in ("batched", "sequential")}
    groups = {}
    for name, batch in (("batched", COMPARE_BATCH), ("sequential", None)):
        test_envs.clear()
        run_generality(outs[name], seeds=2, learners=("ttd", "ga_rl", "dqn"), test_rooms=1, regimes=("training world",),
                       overrides=[*TINY, "dqn.warmup=50"], workers=1, batch=batch)
        groups[name] = list(test_envs)
    # batched: each learner's batch in the testing world and its training world (2 seeds each);
    # then the suite: the four tabular runs in one env, DQN's two in another
    assert sorted(groups["batched"]) == [2, 2, 2, 2, 2, 2, 2, 4]
    assert groups["sequential"] == [None] * 18
    _same_runs(outs["batched"] / "runs", outs["sequential"] / "runs")
    data = [json.loads((out / "generality.json").read_text()) for out in outs.values()]
    assert keep(data[0]["runs"]) == keep(data[1]["runs"]) and keep(data[0]["rows"]) == keep(data[1]["rows"])
    reports = [_without_wall((out / "generality.md").read_text()) for out in outs.values()]
    assert reports[0] == reports[1]


def test_a_stopped_run_is_not_tested(tmp_path):
    """A run stopped by a signal has no final policy yet: its result says it stopped (so that the set of
    runs stops, and the same command resumes it) instead of failing on its test."""
    from torch_garl.experiments.compare import _result

    rd = RunDir(tmp_path / "ttd-0")
    rd.path.mkdir()
    rd.write_config(RunConfig(learner="ttd"))
    summary = _result("ttd", str(rd.path), RunConfig(learner="ttd"), {"stopped": True, "steps": 5}, False, True)
    assert summary["stopped"] and "test" not in summary and not list(rd.path.glob("eval_*"))


@pytest.mark.slow  # (kept out of the README's test command's three minutes)
def test_finished_runs_to_reuse_are_tested_together(tmp_path, test_envs):
    """Runs made without their tests (an earlier study's), reused by a study that tests them: batched, their
    tests go together, the files of the tests one after another (``--sequential``)."""
    import shutil

    from torch_garl.experiments.compare import run_jobs

    def jobs(root):
        made = [("ttd", s, str(root / f"ttd-{s}"), TINY) for s in (0, 1, 2)]
        return made + [("dqn", 0, str(root / "dqn-0"), [*TINY, "dqn.warmup=50"])]

    run_jobs(jobs(tmp_path / "batched"), workers=1, batch=COMPARE_BATCH)
    shutil.copytree(tmp_path / "batched", tmp_path / "sequential")
    results = {}
    for name, batch in (("batched", COMPARE_BATCH), ("sequential", None)):
        test_envs.clear()
        results[name] = run_jobs(jobs(tmp_path / name), evaluate=True, workers=1, batch=batch)
        assert all(r["reused"] for r in results[name])
        groups = sorted(test_envs, key=str)
        assert groups == ([3, 3, None, None] if batch else [None] * 8)  # testing and training worlds; DQN alone
    assert sorted(keep(r) for r in results["batched"]) == sorted(keep(r) for r in results["sequential"])
    _same_runs(tmp_path / "batched", tmp_path / "sequential")


def _eval_files(out: Path) -> dict:
    """Every run's test files under ``out`` (bytes; a trajectory's arrays), then removed."""
    files = {}
    for path in sorted(out.rglob("eval_*")):
        if path.suffix == ".npz":
            with np.load(path) as data:
                files[path] = {k: data[k] for k in data.files}
        else:
            files[path] = path.read_bytes()
        path.unlink()
    return files


@pytest.mark.slow  # about 22 s
def test_experiment_adaptation_tests_batched_are_its_tests_sequential(tmp_path, test_envs):
    """Adaptation's runs tested together (each room's runs; the moved runs and their sources in the training
    world) write the files, and give the report, of the same runs tested one after another (``--sequential``
    on the same study, its runs reused)."""
    from torch_garl.experiments.adaptation import run_adaptation

    out, tests, reports = tmp_path / "adaptation", {}, {}
    for name, batch in (("batched", COMPARE_BATCH), ("sequential", None)):
        test_envs.clear()
        run_adaptation(out, seeds=2, learners=("ttd",), test_rooms=1, test_seed=31, workers=1, overrides=TINY,
                       adapt_overrides=["convergence.max_steps=150"], batch=batch)
        reports[name] = (json.loads((out / "adaptation.json").read_text())["runs"],
                         _without_wall((out / "adaptation.md").read_text()))
        tests[name] = (sorted(test_envs, key=str), _eval_files(out))
    # batched: the six runs in the room (moved, moved-reheat, scratch; 2 seeds) in one env, the four moved
    # runs and the two sources in the training world in another
    assert tests["batched"][0] == [6, 6] and tests["sequential"][0] == [None] * 12
    a, b = tests["batched"][1], tests["sequential"][1]
    assert len(a) == 24 and sorted(a) == sorted(b)  # 12 tests: .json and .npz
    for path, x in a.items():
        if isinstance(x, dict):
            assert sorted(x) == sorted(b[path]) and all(np.array_equal(x[k], b[path][k]) for k in x), path
        else:
            assert x == b[path], path
    assert keep(reports["batched"][0]) == keep(reports["sequential"][0])
    assert reports["batched"][1] == reports["sequential"][1]
