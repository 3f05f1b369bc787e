"""compare, the paper experiment (--quick) and the Ray backend: results come from the runs."""

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from torch_garl.experiments.compare import compare, stats_table

SMALL = ["convergence.max_steps=2500", "logging.checkpoint_every=100000"]


def keep(r):
    return {k: v for k, v in r.items() if k not in ("wall_s", "steps_per_s", "run")}


@pytest.mark.slow
def test_compare_writes_table_plot_and_reuses_finished_runs(tmp_path):
    out = tmp_path / "cmp"
    res = compare(["ttd", "ga_rl"], 2, out, workers=2, overrides=SMALL)
    assert [(r["config"], r["seed"]) for r in res] == [("ttd", 0), ("ttd", 1), ("ga_rl", 0), ("ga_rl", 1)]
    for f in ("results.json", "results.csv", "table.md", "learning_times.png"):
        assert (out / f).exists(), f
    rows = {r["config"]: r for r in stats_table(res)}
    assert rows["ttd"]["runs"] == 2 and rows["ga_rl"]["runs"] == 2
    assert "| ga_rl | 2 |" in (out / "table.md").read_text()
    again = compare(["ttd", "ga_rl"], 2, out, workers=1, overrides=SMALL)  # reuses the finished runs
    assert [r["wall_s"] for r in again] == [r["wall_s"] for r in res]


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed (pip install 'torch_garl[ray]')")
def test_ray_backend_gives_the_same_per_seed_results(tmp_path):
    local = compare(["ga_rl"], 2, tmp_path / "proc", workers=2, overrides=SMALL)
    ray_res = compare(["ga_rl"], 2, tmp_path / "ray", backend="ray", overrides=SMALL)
    assert [keep(r) for r in ray_res] == [keep(r) for r in local]


@pytest.mark.slow
def test_quick_paper_experiment(tmp_path):
    from torch_garl.experiments.paper import run_paper

    path = run_paper(tmp_path / "paper", quick=True)
    text = path.read_text()
    assert text.startswith("# torch_garl: the paper's experiment")
    first_table = text.split("\n\n")[1]
    for label in ("TTD(λ, m), Boltzmann", "GA + RL", "advice1", "advice2", "DQN"):
        assert label in first_table
    results = json.loads((tmp_path / "paper" / "results.json").read_text())
    assert len(results) == 10 and all("test" in r for r in results)
    for f in ("learning_times.png", "learning_curves.png"):
        assert (tmp_path / "paper" / f).stat().st_size > 10_000


TINY = ["convergence.max_steps=300", "logging.checkpoint_every=100000"]


def test_compare_refuses_runs_made_with_other_settings(tmp_path):
    from torch_garl.errors import RunDirError
    from torch_garl.experiments.compare import run_one

    out = tmp_path / "cmp"
    first = compare(["ttd"], 1, out, workers=1, overrides=TINY)
    assert [r["reused"] for r in first] == [False]
    # how often checkpoints are written does not change a result: the run is reused
    again = compare(["ttd"], 1, out, workers=1, overrides=["convergence.max_steps=300", "logging.checkpoint_every=50"])
    assert [r["reused"] for r in again] == [True] and again[0]["wall_s"] == first[0]["wall_s"]
    # a section TTD never reads (the GA's) does not change a TTD run either
    again = compare(["ttd"], 1, out, workers=1, overrides=[*TINY, "ga.open_steps=7", "dqn.lr=0.5"])
    assert [r["reused"] for r in again] == [True]
    with pytest.raises(RunDirError) as exc:  # another budget: refused, naming the run directory and the key
        compare(["ttd"], 1, out, workers=1, overrides=["convergence.max_steps=400"])
    msg = str(exc.value)
    assert str(out / "runs" / "ttd-0") in msg and "convergence.max_steps: 300 there, 400 now" in msg
    assert "--out" in msg
    with pytest.raises(RunDirError, match="ttd.lmbda"):  # run_one (a Ray task) checks too
        run_one("ttd", 0, str(out / "runs" / "ttd-0"), ["convergence.max_steps=300", "ttd.lmbda=0.5"])
    assert json.loads((out / "results.json").read_text())[0]["wall_s"] == first[0]["wall_s"]


@pytest.mark.slow
def test_cli_experiment_paper_quick_wiring(tmp_path, monkeypatch, capsys):
    """`torch-garl experiment paper --quick` end to end through the CLI, with tiny budgets (the real
    --quick run is test_quick_paper_experiment): seed counts, --out, --backend / --address, reuse."""
    from torch_garl.experiments import compare as compare_module, paper
    from torch_garl.cli import main
    from torch_garl.experiments.compare import run_one
    from torch_garl.files.runs import RunDir

    tiny = ["convergence.max_steps=300", "test.minutes=0.1", "logging.checkpoint_every=100000"]
    monkeypatch.setattr(paper, "QUICK_OVERRIDES", tiny)
    monkeypatch.setattr(paper, "QUICK_DQN_OVERRIDES", [*tiny, "dqn.warmup=50"])
    out = tmp_path / "paper"
    args = ["experiment", "paper", "--quick", "--out", str(out), "--ttd-seeds", "1", "--garl-seeds", "2",
            "--advice-seeds", "0", "--dqn-seeds", "1", "--workers", "1"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "ttd x 1, ga_rl x 2, ga_rl_advice1 x 0, ga_rl_advice2 x 0, dqn x 1 (--quick)" in printed
    results = json.loads((out / "results.json").read_text())
    assert [(r["config"], r["seed"]) for r in results] == [("ttd", 0), ("ga_rl", 0), ("ga_rl", 1), ("dqn", 0)]
    assert all("test" in r and not r["reused"] for r in results)
    assert RunDir(out / "runs" / "dqn-0").read_config().dqn.warmup == 50
    assert RunDir(out / "runs" / "ga_rl-1").read_config().convergence.max_steps == 300
    report = (out / "report.md").read_text()
    assert report.startswith("# torch_garl: the paper's experiment") and "it made all 4 runs" in report

    calls = []

    def fake_ray(jobs, evaluate, address=None, progress=None):
        calls.append((address, evaluate, [j[2] for j in jobs]))
        results = [run_one(c, s, path, ov, evaluate) for c, s, path, ov in jobs]
        for r in results:
            progress(r)
        return results

    monkeypatch.setattr(compare_module, "run_jobs_ray", fake_ray)
    assert main([*args, "--backend", "ray", "--address", "auto"]) == 0  # every run reused
    assert calls == [("auto", True, [str(out / "runs" / n) for n in ("ttd-0", "ga_rl-0", "ga_rl-1", "dqn-0")])]
    assert "(reused)" in capsys.readouterr().out
    assert "it made 0 of the 4 runs and reused 4" in (out / "report.md").read_text()

    assert main(args[:2] + args[3:]) == 2  # the full budgets into the same --out: refused, runs kept
    err = capsys.readouterr().err
    assert "torch-garl experiment: error: refusing to reuse 4 runs" in err
    assert "convergence.max_steps: 300 there, 100000 now" in err and str(out / "runs" / "ttd-0") in err
    assert "it made 0 of the 4 runs" in (out / "report.md").read_text()


@pytest.mark.slow
def test_factor_study_runs_end_to_end_on_a_tiny_grid_and_reuses_its_runs(tmp_path, capsys):
    from torch_garl.cli import main
    from torch_garl.experiments.factors import read_problems

    out = tmp_path / "factors"
    args = ["experiment", "factors", "--out", str(out), "--factors", "ga.replay,env.failure_k", "--seeds", "2",
            "--workers", "2", "convergence.max_steps=600", "logging.checkpoint_every=100000"]
    assert main(args) == 0
    text = (out / "factors.md").read_text()
    assert "18 runs (18 made now, 0 reused)" in text and "seeds 100-101" in text  # off the paper's seeds 0-18
    assert (out / "runs" / "default" / "ga_rl-100").is_dir() and (out / "runs" / "default" / "ttd-101").is_dir()
    for row in ("| default | (defaults) | 2 (", "| ga.replay | 10 | default row |", "| env.failure_k | 5 | 2 ("):
        assert row in text, row
    assert (out / "factors.png").stat().st_size > 0 and (out / "robot_time.md").exists()
    data = json.loads((out / "factors.json").read_text())
    replayed = [r for r in data["runs"] if r["factor"] == "ga.replay" and r["value"] == "10"]
    assert len(replayed) == 2 and all(r["replay_updates"] > 0 for r in replayed)
    assert all(r["replay_updates"] == 0 for r in data["runs"] if r["factor"] == "default" and r["config"] == "ga_rl")
    assert read_problems(replayed[0]["run"]) or replayed[0]["local_problems"] == 0
    assert main(args) == 0  # every run reused
    assert "18 runs (0 made now, 18 reused)" in (out / "factors.md").read_text()
    assert main(["experiment", "factors", "--out", str(out), "--factors", "no.such"]) == 2
    assert "unknown factor" in capsys.readouterr().err


def test_config_differences_skip_only_the_sections_a_learner_never_reads():
    from torch_garl.config import RunConfig, load_config
    from torch_garl.experiments.compare import config_differences

    ttd, garl = load_config(RunConfig, "ttd", []), load_config(RunConfig, "ga_rl", [])
    assert config_differences(ttd, load_config(RunConfig, "ttd", ["ga.elite=1", "dqn.lr=0.1"])) == []
    assert [k for k, _, _ in config_differences(ttd, load_config(RunConfig, "ttd", ["boltzmann.t0=3.0"]))] == ["boltzmann.t0"]
    assert [k for k, _, _ in config_differences(garl, load_config(RunConfig, "ga_rl", ["ga.elite=1"]))] == ["ga.elite"]
    assert config_differences(garl, load_config(RunConfig, "ga_rl", ["boltzmann.t0=3.0"])) == []
    assert "learner" in [k for k, _, _ in config_differences(ttd, garl)]  # another learner is always another run


@pytest.mark.slow
def test_generality_experiment_runs_end_to_end_and_reuses_its_runs(tmp_path, capsys):
    from torch_garl.cli import main
    from torch_garl.files.runs import RunDir
    from torch_garl.sim.world import load_world

    out = tmp_path / "generality"
    args = ["experiment", "generality", "--out", str(out), "--learners", "ttd", "--seeds", "1", "--train-rooms", "2",
            "--test-rooms", "1", "--workers", "1", "convergence.max_steps=800", "test.minutes=0.5"]
    assert main(args) == 0
    text = (out / "generality.md").read_text()
    assert "2 runs (2 made now)" in text and "seeds 200-200" in text  # off the paper's and the factor study's seeds
    assert "| training world | TTD | 0/1 |" in text and "| generated set | TTD | 0/1 |" in text
    assert "the proof's controller" in text
    trained = RunDir(out / "runs" / "generated-set" / "ttd-200").read_config()
    rooms = load_world(trained.env.world)  # the world set of the two training rooms, a SOM trained in them
    assert rooms.n_parts == 2 and trained.som.endswith("train-1001-noisy.pt") and trained.env.room_steps == 500
    test_rooms = json.loads((out / "worlds" / "test-7" / "suite.json").read_text())
    assert test_rooms["proof_profile"] == "noisy" and test_rooms["chamfer_m"] == 0.21
    assert not {r["name"] for r in test_rooms["rooms"]} & set(rooms.parts)  # train and test rooms are disjoint
    data = json.loads((out / "generality.json").read_text())
    assert {r["regime"] for r in data["runs"]} == {"training world", "generated set"}
    assert all("failures_per_10min" in r["suite"] and "failures_per_10min" in r["test"] for r in data["runs"])
    assert main(args) == 0  # every run and test reused
    assert "2 runs (0 made now)" in (out / "generality.md").read_text()
    assert main(["experiment", "generality", "--out", str(out), "--learners", "sarsa"]) == 2
    assert "--learners" in capsys.readouterr().err


def test_a_run_stopped_by_a_signal_stops_the_set_of_runs(monkeypatch, tmp_path, capsys):
    """Ctrl-C or SIGTERM stops the running learner (its checkpoint saved); then no further run starts, and
    the command says so with exit code 130 (running it again resumes the stopped run)."""
    from torch_garl.experiments import compare as compare_module
    from torch_garl.cli import main

    started = []

    def fake_run_one(config, seed, out, overrides=(), evaluate=False):
        started.append(seed)
        return {"config": config, "seed": seed, "run": out, "stopped": seed == 0, "steps": 123, "converged": False,
                "learning_time_min": None, "minutes": 0.6, "wall_s": 1.0, "reused": False}

    monkeypatch.setattr(compare_module, "run_one", fake_run_one)
    jobs = [("ttd", s, str(tmp_path / f"ttd-{s}"), []) for s in range(3)]
    with pytest.raises(KeyboardInterrupt, match="stopped at step 123"):
        compare_module.run_jobs(jobs, workers=1)
    assert started == [0]
    started.clear()
    assert main(["compare", "--configs", "ttd", "--seeds", "3", "--out", str(tmp_path / "c"), "--workers", "1",
                 "--sequential"]) == 130
    assert started == [0] and "interrupted" in capsys.readouterr().err

    def fake_run_batch(jobs, evaluate=False, report=None):  # a batch stopped: every run in it saved its checkpoint
        started.append([seed for _, seed, _, _ in jobs])
        return [{"config": c, "seed": s, "run": out, "stopped": True, "steps": 123, "converged": False,
                 "learning_time_min": None, "minutes": 0.6, "wall_s": 1.0, "reused": False} for c, s, out, _ in jobs]

    monkeypatch.setattr(compare_module, "run_batch", fake_run_batch)
    started.clear()
    assert main(["compare", "--configs", "ttd", "--seeds", "3", "--out", str(tmp_path / "d"), "--workers", "1"]) == 130
    assert started == [[0, 1, 2]] and "interrupted" in capsys.readouterr().err


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (Linux /proc)."""
    from pathlib import Path

    kids = []
    for p in Path("/proc").iterdir():
        try:
            if p.name.isdigit() and int((p / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(p.name))
        except (OSError, IndexError, ValueError):
            continue
    return kids


def _alive(pid: int) -> bool:
    from pathlib import Path

    try:  # a zombie (ended, not yet reaped by its new parent) has ended
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="finds the workers through /proc")
def test_pool_workers_die_with_their_parent_and_leave_their_runs_resumable(tmp_path):
    """kill -9 of `compare --workers 2` (an OOM killer, a CI timeout): no worker outlives it by more
    than a few seconds, and each run stopped as on Ctrl-C (a checkpoint, a summary that says so)."""
    from torch_garl.learners.train import resume_status

    out = tmp_path / "cmp"
    runs = [out / "runs" / f"ttd-{s}" for s in (0, 1)]
    err = (tmp_path / "stderr.txt").open("w")
    parent = subprocess.Popen([sys.executable, "-m", "torch_garl.cli", "compare", "--configs", "ttd", "--seeds", "2",
                               "--workers", "2", "--out", str(out), "convergence.max_steps=100000",
                               "logging.checkpoint_every=200"],
                              stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
    workers = []
    try:
        t0 = time.monotonic()
        while not all((r / "checkpoint.pt").exists() for r in runs):  # both workers are training
            assert parent.poll() is None, (tmp_path / "stderr.txt").read_text()
            assert time.monotonic() - t0 < 240, "the workers did not start training"
            time.sleep(0.2)
        workers = _children(parent.pid)
        assert len(workers) >= 2  # the two pool workers (and multiprocessing's resource tracker)
        parent.kill()
        parent.wait()
        t1 = time.monotonic()
        while any(_alive(w) for w in workers) and time.monotonic() - t1 < 10:
            time.sleep(0.1)
        survivors = [w for w in workers if _alive(w)]
        assert not survivors, f"workers {survivors} outlived their parent by 10 s"
    finally:  # never leave one behind, whatever failed
        workers = workers or _children(parent.pid)
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
        try:  # and anything else of its process group (start_new_session: the parent's pid)
            os.killpg(parent.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        err.close()
    for r in runs:
        assert resume_status(r) is None  # not finished, and resumable: its checkpoint is there
        assert json.loads((r / "summary.json").read_text())["stopped"] is True


def _ended(procs, timeout: float) -> bool:
    """Whether every process has ended within ``timeout`` s (the pool's own thread may be the one that
    reaps it: its exit code shows once that thread has)."""
    t0 = time.monotonic()
    while any(p.exitcode is None for p in procs) and time.monotonic() - t0 < timeout:
        time.sleep(0.05)
    return all(p.exitcode is not None for p in procs)


def test_a_started_pool_is_running_before_its_first_job_and_ends_with_its_study(monkeypatch):
    """workers.started: every worker is running (and importing) before a job is submitted; run_jobs
    takes the pool while the block runs, nothing after it; an error in the block ends the workers at once."""
    from torch_garl.experiments import workers

    monkeypatch.setattr(workers, "WARM", ())  # what the workers import does not matter here
    with workers.started(2):
        pool = workers.take(2)
        assert pool is not None and workers.take(2) is pool and workers.take(1) is None
        procs = list(pool._processes.values())
        assert len(procs) == 2 and all(p.is_alive() for p in procs)
        assert pool.submit(os.getpid).result(timeout=60) in {p.pid for p in procs}
        with workers.started(2):  # a study inside a study keeps the outer pool
            assert workers.take(2) is pool
    assert workers.take(2) is None
    assert _ended(procs, 30)

    with pytest.raises(RuntimeError, match="refused"), workers.started(2):
        procs = list(workers.take(2)._processes.values())
        raise RuntimeError("refused")
    assert workers.take(2) is None
    assert _ended(procs, 10)  # terminated, not left to finish what they were importing
    with workers.started(2):  # a study that ran no job in the pool (a fake, a refusal): its workers ended at once
        procs = list(workers._shared._processes.values())
    assert workers.take(2) is None and _ended(procs, 10)
    with workers.started(1):  # one worker: the jobs run in this process, no pool
        assert workers.take(2) is None


def test_the_command_line_collects_garbage_seldom_and_its_workers_as_it_does(monkeypatch, capsys):
    """``cli.main`` sets Python's collector to ``GC_THRESHOLD`` (importing torch is not walked again and
    again), and a pool's workers collect as the process that made the pool does."""
    import gc

    from torch_garl import cli
    from torch_garl.experiments import workers

    before = gc.get_threshold()
    monkeypatch.setattr(workers, "WARM", ())
    gc.set_threshold(700, 10, 10)  # (Python's default)
    try:
        assert cli.main(["worlds"]) == 0 and "training" in capsys.readouterr().out
        assert gc.get_threshold() == cli.GC_THRESHOLD != (700, 10, 10)
        gc.set_threshold(12_345, 7, 3)
        pool = workers.new_pool(1)
        try:
            assert pool.submit(gc.get_threshold).result(timeout=60) == (12_345, 7, 3)
        finally:
            pool.shutdown()
    finally:
        gc.set_threshold(*before)


@pytest.mark.slow
def test_a_study_runs_its_jobs_in_the_pool_the_cli_started_first(tmp_path, monkeypatch, capsys, same_run):
    """`compare` of two configs starts its two workers before it imports the study, and its run_jobs
    uses them: one pool, the runs the runs made in this process."""
    from torch_garl.cli import main
    from torch_garl.experiments import workers

    made = []
    real = workers.new_pool
    monkeypatch.setattr(workers, "new_pool", lambda *a, **k: made.append(a) or real(*a, **k))
    args = ["--seeds", "1", "convergence.max_steps=60"]
    assert main(["compare", "--configs", "ttd", "ga_rl", "--out", str(tmp_path / "pool"), *args]) == 0
    assert [a[0] for a in made] == [2] and workers.take(2) is None
    assert main(["compare", "--configs", "ttd", "ga_rl", "--out", str(tmp_path / "alone"), "--workers", "1", *args]) == 0
    capsys.readouterr()
    for name in ("ttd-0", "ga_rl-0"):
        a, b = (tmp_path / d / "runs" / name for d in ("pool", "alone"))
        same_run(*(json.loads((d / "summary.json").read_text()) for d in (a, b)), a, b)
