"""The learners end to end on short budgets: reproducibility, exact resume, configs, GA evaluation."""

import json

import pytest
import torch

from torch_garl import ConfigError, RunDirError
from torch_garl.config import RunConfig, apply_overrides, load_config
from torch_garl.learners import GARLLearner, TTDLearner
from torch_garl.learners.garl import evaluate_population
from torch_garl.policy import BoltzmannPolicy
from torch_garl.runs import RunDir
from torch_garl.train import resume, train


def cfg_for(name, steps, *extra):
    return load_config(RunConfig, name, [f"convergence.max_steps={steps}", "logging.log_every=200",
                                         "logging.checkpoint_every=100000", *extra])


def metric_rows(run, skip=("time/",)):
    root = RunDir(run).path / "metrics" / "scalars"
    out = {}
    for f in sorted(root.rglob("*.csv")):
        name = str(f.relative_to(root))
        if not name.startswith(skip):
            out[name] = f.read_text()
    return out


@pytest.mark.parametrize("name, steps", [("ttd", 1500), ("ga_rl", 2500)])
def test_one_seed_gives_identical_runs(tmp_path, name, steps):
    cfg = cfg_for(name, steps)
    a = train(cfg, tmp_path / "a")
    b = train(cfg, tmp_path / "b")
    keep = lambda s: {k: v for k, v in s.items() if k not in ("wall_s", "steps_per_s")}  # noqa: E731
    assert keep(a) == keep(b)
    assert metric_rows(tmp_path / "a") == metric_rows(tmp_path / "b")
    qa = torch.load(tmp_path / "a" / "policy.pt", weights_only=True)["tensors"]["q"]
    qb = torch.load(tmp_path / "b" / "policy.pt", weights_only=True)["tensors"]["q"]
    assert torch.equal(qa, qb)
    c = train(apply_overrides(cfg, ["seed=1"]), tmp_path / "c")
    assert keep(c) != keep(a)


@pytest.mark.parametrize("name, steps, stop_at", [("ttd", 1500, 700), ("ga_rl", 2500, 1200)])
def test_a_resumed_run_ends_as_an_uninterrupted_one(tmp_path, name, steps, stop_at):
    cfg = cfg_for(name, steps)
    full = train(cfg, tmp_path / "full")

    cls = TTDLearner if name == "ttd" else GARLLearner
    rd = RunDir(tmp_path / "cut")
    with rd:  # what `train` does, with a stop request once stop_at steps are done (as Ctrl-C / SIGTERM)
        from torch_garl.som import load_som, save_som

        rd.write_config(cfg)
        save_som(load_som(cfg.som), rd.path / "som.pt")
        learner = cls(cfg, rd)

        def stop(steps_done, figures):
            if steps_done >= stop_at:
                learner._stop = True

        learner.progress = stop
        part = learner.run()
    assert part["stopped"] and part["steps"] < steps
    rest = resume(tmp_path / "cut")
    keep = lambda s: {k: v for k, v in s.items() if k not in ("wall_s", "steps_per_s")}  # noqa: E731
    assert keep(rest) == keep(full)
    q1 = torch.load(tmp_path / "full" / "policy.pt", weights_only=True)["tensors"]["q"]
    q2 = torch.load(tmp_path / "cut" / "policy.pt", weights_only=True)["tensors"]["q"]
    assert torch.equal(q1, q2)
    assert metric_rows(tmp_path / "full") == metric_rows(tmp_path / "cut")


def test_run_directory_contents_and_refusal(tmp_path):
    summary = train(cfg_for("ttd", 600), tmp_path / "r")
    rd = RunDir(tmp_path / "r")
    for f in ("config.yaml", "checkpoint.pt", "policy.pt", "summary.json", "som.pt"):
        assert (rd.path / f).exists(), f
    saved = json.loads(rd.summary_file.read_text())
    assert saved["steps"] == summary["steps"] == 600 and saved["converged"] is False
    assert {"converged", "learning_time_min", "steps", "wall_s"} <= set(saved)
    assert rd.read_config().convergence.max_steps == 600
    assert rd.metric("train/steps")[-1] == (600, 600.0)
    with pytest.raises(RunDirError, match="already holds a run"):
        train(cfg_for("ttd", 600), tmp_path / "r")


def test_bad_config_key_or_type_names_file_line_and_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("learner: ttd\nttd:\n  beta: 0.35\n  lambda: 0.8\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml:4 \(ttd\.lambda\): unknown key 'lambda'"):
        load_config(RunConfig, bad)
    bad.write_text("learner: ttd\nttd:\n  m: thirty\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml:3 \(ttd\.m\): expected an integer, found 'thirty'"):
        load_config(RunConfig, bad)
    bad.write_text("learner: sarsa\n")
    with pytest.raises(ConfigError, match=r"learner.*one of 'ttd', 'ga_rl', 'dqn'"):
        load_config(RunConfig, bad)
    with pytest.raises(ConfigError, match="unknown key 'convergence.windw'"):
        apply_overrides(RunConfig(), ["convergence.windw=5"])


def test_temperatures_decay_by_0999_per_visit():
    q = torch.zeros(5, 3)
    pol = BoltzmannPolicy(q, t0=1.0, decay=0.999, floor=0.01, seed=0)
    from tensordict import TensorDict

    for _ in range(10):
        pol(TensorDict({"state": torch.tensor(2)}, []))
    assert pol.temperature[2].item() == pytest.approx(0.999 ** 10)
    assert torch.equal(pol.temperature[[0, 1, 3, 4]], torch.ones(4))
    pol.temperature[1] = 0.0100001
    pol(TensorDict({"state": torch.tensor(1)}, []))
    assert pol.temperature[1].item() == pytest.approx(0.01)


def test_batched_chromosome_evaluation_equals_one_at_a_time():
    cfg = cfg_for("ga_rl", 1000, "env.profile=ideal", "ga.population=6", "ga.n_random=2")
    learner = GARLLearner(cfg)
    g = torch.Generator().manual_seed(3)
    pop = torch.randint(learner.n_actions, (6, 220), generator=g)
    pop[0] = learner.loss.q.detach().argmax(-1)
    start = learner.env.base_env.snapshot()
    _, fitness, executed, _ = evaluate_population(learner.ga_env, pop, start, 100)
    from torch_garl.learners.base import make_learner_env

    single = make_learner_env(cfg, learner.som, [], batch_size=(1,), seed_offset=5)
    for i in range(6):
        _, f1, e1, _ = evaluate_population(single, pop[i:i + 1], start, 100)
        assert f1.item() == fitness[i].item() and e1.item() == executed[i].item()


def test_ga_solves_a_local_problem_in_the_corridor():
    cfg = cfg_for("ga_rl", 30000, "env.world=corridor")
    learner = GARLLearner(cfg)
    while learner.events["local_problems"] < 1 or learner.phase == "ga":
        learner._iterate()
        assert learner.steps < 30000
    assert learner.events["solved"] == 1 and learner.events["given_up"] == 0
    assert learner.events["generations"] <= cfg.ga.max_generations


@pytest.mark.parametrize("name", ["ttd", "ga_rl"])
def test_a_run_killed_with_sigkill_resumes_and_ends_as_the_uninterrupted_one(tmp_path, name):
    import os
    import signal
    import subprocess
    import sys
    import time

    overrides = ["convergence.max_steps=4000", "logging.checkpoint_every=400", "logging.log_every=200"]
    full = train(load_config(RunConfig, name, overrides), tmp_path / "full")
    run = tmp_path / "killed"
    code = ("import sys; from torch_garl.cli import main; "
            f"sys.exit(main(['train', '--config', '{name}', '--out', r'{run}', '--no-progress', *{overrides!r}]))")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    try:
        while time.time() < deadline:  # wait for a checkpoint past the first, then kill without warning
            ckpt = run / "checkpoint.pt"
            if ckpt.exists():
                steps = torch.load(ckpt, weights_only=True)["steps"]
                if steps >= 800:
                    break
            if proc.poll() is not None:
                pytest.fail("the run ended before it could be killed")
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not (run / "summary.json").exists()
    rest = resume(run)  # the stale lock of the killed process is taken over
    keep = lambda s: {k: v for k, v in s.items() if k not in ("wall_s", "steps_per_s")}  # noqa: E731
    assert keep(rest) == keep(full)
    assert metric_rows(tmp_path / "full") == metric_rows(run)


def test_two_runs_in_one_directory_are_refused(tmp_path):
    rd = RunDir(tmp_path / "busy")
    rd.acquire()  # this process holds the run
    import subprocess
    import sys

    code = ("from torch_garl.runs import RunDir; from torch_garl.errors import RunDirError\n"
            f"try:\n    RunDir(r'{rd.path}').acquire()\nexcept RunDirError as e:\n    print('refused:', e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout
    assert "refused:" in out and "another run" in out
    rd.release()
    assert not rd.lock_file.exists()


def test_sigterm_saves_a_checkpoint_and_the_run_resumes(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    overrides = ["convergence.max_steps=3000", "logging.checkpoint_every=100000"]
    full = train(load_config(RunConfig, "ttd", overrides), tmp_path / "full")
    run = tmp_path / "term"
    code = ("import sys; from torch_garl.cli import main; "
            f"sys.exit(main(['train', '--config', 'ttd', '--out', r'{run}', '--no-progress', *{overrides!r}]))")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    deadline = time.time() + 120
    while not (run / "metrics" / "scalars" / "ttd" / "greedy_trial_steps.csv").exists():
        assert time.time() < deadline and proc.poll() is None, "the run did not get going"
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "resume with torch-garl train --resume" in out
    summary = json.loads((run / "summary.json").read_text())
    assert summary["stopped"] and summary["steps"] < 3000 and (run / "checkpoint.pt").exists()
    rest = resume(run)
    keep = lambda s: {k: v for k, v in s.items() if k not in ("wall_s", "steps_per_s")}  # noqa: E731
    assert keep(rest) == keep(full)
