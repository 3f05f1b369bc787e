"""The learners end to end on short budgets: reproducibility, exact resume, configs, GA evaluation."""

import json

import pytest
import torch

from torch_garl import ConfigError, RunDirError
from torch_garl.config import RunConfig, apply_overrides, load_config
from torch_garl.files.runs import RunDir
from torch_garl.learners import GARLLearner, TTDLearner
from torch_garl.learners.garl import evaluate_population
from torch_garl.learners.tabular import read_visits
from torch_garl.learners.train import resume, train
from torch_garl.rules.policy import BoltzmannPolicy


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


@pytest.mark.slow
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


@pytest.mark.slow
@pytest.mark.parametrize("name, steps, stop_at", [("ttd", 1500, 700), ("ga_rl", 2500, 1200)])
def test_a_resumed_run_ends_as_an_uninterrupted_one(tmp_path, name, steps, stop_at, stopped_run, same_run):
    cfg = cfg_for(name, steps)
    full = train(cfg, tmp_path / "full")
    part = stopped_run(TTDLearner if name == "ttd" else GARLLearner, cfg, tmp_path / "cut", stop_at)
    assert part["stopped"] and part["steps"] < steps
    rest = resume(tmp_path / "cut")
    same_run(rest, full, tmp_path / "cut", tmp_path / "full")
    assert metric_rows(tmp_path / "full") == metric_rows(tmp_path / "cut")
    v1, v2 = read_visits(tmp_path / "full"), read_visits(tmp_path / "cut")  # the training visit record too
    assert torch.equal(v1["visits"], v2["visits"]) and int(v2["visits"].sum()) == steps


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
    from torch_garl.perception.build import make_learner_env

    single = make_learner_env(cfg, learner.som, [], batch_size=(1,), seed_offset=5)
    for i in range(6):
        _, f1, e1, _ = evaluate_population(single, pop[i:i + 1], start, 100)
        assert f1.item() == fitness[i].item() and e1.item() == executed[i].item()


@pytest.mark.slow
def test_ga_solves_a_local_problem_in_the_corridor():
    cfg = cfg_for("ga_rl", 30000, "env.world=corridor")
    learner = GARLLearner(cfg)
    while learner.events["local_problems"] < 1 or learner.phase == "ga":
        learner.step()
        assert learner.steps < 30000
    assert learner.events["solved"] == 1 and learner.events["given_up"] == 0
    assert learner.events["generations"] <= cfg.ga.max_generations


@pytest.mark.slow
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


@pytest.mark.slow
def test_two_runs_in_one_directory_are_refused(tmp_path):
    rd = RunDir(tmp_path / "busy")
    rd.acquire()  # this process holds the run
    import subprocess
    import sys

    code = ("from torch_garl.files.runs import RunDir; from torch_garl.errors import RunDirError\n"
            f"try:\n    RunDir(r'{rd.path}').acquire()\nexcept RunDirError as e:\n    print('refused:', e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout
    assert "refused:" in out and "another run" in out
    rd.release()
    assert not rd.lock_file.exists()


@pytest.mark.slow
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


@pytest.mark.parametrize("batched", [False, True])
def test_a_signal_while_a_stopped_run_saves_leaves_its_checkpoint_and_summary_whole(tmp_path, monkeypatch, batched):
    """A run stopped by Ctrl-C saves its checkpoint and summary under the learner's own handlers: a
    second Ctrl-C then (or the SIGTERM a pool worker gets for each thread of its dying parent) only asks
    for the stop again, where Python's own handler would raise in the middle of the save."""
    import os
    import signal

    from torch_garl.learners import base
    from torch_garl.learners.train import train_batch

    real, sent = base.Learner.checkpoint, []

    def checkpoint(self, t0):
        if t0 is None:  # the run's ending: a second signal comes while it saves
            sent.append(self.cfg.seed)
            os.kill(os.getpid(), signal.SIGINT)
        real(self, t0)

    monkeypatch.setattr(base.Learner, "checkpoint", checkpoint)

    def stop_at(steps, figures=None):  # the first Ctrl-C, once the runs are going
        if steps >= 60 and not sent and not stop_at.done:
            stop_at.done = True
            os.kill(os.getpid(), signal.SIGINT)

    stop_at.done = False
    cfgs = [cfg_for("ttd", 2000, f"seed={s}") for s in ((0, 1) if batched else (0,))]
    outs = [tmp_path / f"r{c.seed}" for c in cfgs]
    try:
        summaries = train_batch(cfgs, outs, progress=stop_at) if batched else [train(cfgs[0], outs[0], progress=stop_at)]
    except KeyboardInterrupt:
        pytest.fail("the second Ctrl-C ended the stopped run half-way through its checkpoint and summary")
    assert sorted(sent) == [c.seed for c in cfgs]
    for out, summary in zip(outs, summaries):
        assert summary["stopped"] and json.loads((out / "summary.json").read_text())["stopped"] is True
        assert (out / "checkpoint.pt").exists() and not list(out.glob(".checkpoint.pt.*.tmp"))


# ------------------------------------------------------------------------------------ faults: kills, checkpoints, locks


@pytest.mark.slow
def test_a_run_killed_as_it_starts_resumes(tmp_path, monkeypatch):
    """train() writes som.pt before config.yaml (which makes a directory a run): killed right after,
    the run resumes; a run directory without its som.pt (an older torch_garl, killed between the two)
    gets it rebuilt from the config."""
    import torch_garl.learners.train as train_mod

    cfg = cfg_for("ttd", 400)
    full = train(cfg, tmp_path / "full")

    class Killed(BaseException):
        pass

    def killed(_cfg):
        raise Killed

    for name, drop_som in (("cut", False), ("old", True)):
        with monkeypatch.context() as m:
            m.setattr(train_mod, "learner_class", killed)
            with pytest.raises(Killed):
                train(cfg, tmp_path / name)
        rd = RunDir(tmp_path / name)
        assert rd.exists() and (rd.path / "som.pt").exists() and not rd.checkpoint_file.exists()
        if drop_som:
            (rd.path / "som.pt").unlink()
        logged = rd.path / "metrics" / "scalars" / "train" / "steps.csv"
        logged.parent.mkdir(parents=True)
        logged.write_text("200,200.0\n")  # logged before the kill, with no checkpoint to resume from
        keep = lambda s: {k: v for k, v in s.items() if k not in ("wall_s", "steps_per_s")}  # noqa: E731
        assert keep(resume(rd.path)) == keep(full)
        assert (rd.path / "som.pt").exists()
        assert metric_rows(rd.path) == metric_rows(tmp_path / "full")


def test_a_damaged_checkpoint_is_refused_by_resume_naming_file_and_key(tmp_path):
    from torch_garl.errors import CheckpointError

    train(cfg_for("ttd", 300), tmp_path / "r")
    rd = RunDir(tmp_path / "r")
    rd.summary_file.unlink()  # as if killed before the end
    good = rd.checkpoint_file.read_bytes()
    faults = {
        "'ttd.q'": lambda p: p["ttd"].__setitem__("q", torch.tensor(0.5)),
        "'ttd._extra_state'": lambda p: p["ttd"].__setitem__("_extra_state", {  # a ragged TTD window
            "s": torch.tensor([1, 2]), "a": torch.tensor([1]), "r": torch.zeros(2, dtype=torch.float64),
            "u": torch.zeros(2, dtype=torch.float64)}),
        "'extra.temperature'": lambda p: p["extra"].__setitem__("temperature", torch.ones(3)),
        "'env.sonar'": lambda p: p["env"].pop("sonar"),
    }
    for key, fault in faults.items():
        p = torch.load(rd.checkpoint_file, weights_only=True)
        fault(p)
        torch.save(p, rd.checkpoint_file)
        with pytest.raises(CheckpointError, match=rf"checkpoint\.pt: checkpoint key {key}"):
            resume(rd.path)
        rd.checkpoint_file.write_bytes(good)
    assert resume(rd.path)["steps"] == 300


def _dead_pid() -> int:
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_the_lock_names_host_and_pid_and_a_stale_one_is_taken_over(tmp_path):
    import os
    import socket

    rd = RunDir(tmp_path / "r")
    with rd:
        held = json.loads(rd.lock_file.read_text())
        assert held == {"host": socket.gethostname(), "pid": os.getpid()}
    assert not rd.lock_file.exists()
    dead = _dead_pid()
    for stale in (json.dumps({"host": socket.gethostname(), "pid": dead}), str(dead), "", "garbage"):
        rd.lock_file.write_text(stale)  # a killed run of this host (a bare pid: an older torch_garl), or damage
        rd.acquire()
        assert json.loads(rd.lock_file.read_text())["pid"] == os.getpid()
        rd.release()
        assert not rd.lock_file.exists()


def test_a_lock_taken_on_another_host_or_by_a_live_process_is_refused(tmp_path):
    import os
    import subprocess
    import sys

    rd = RunDir(tmp_path / "r")
    rd.path.mkdir()
    other = json.dumps({"host": "another-host.example", "pid": _dead_pid()})
    rd.lock_file.write_text(other)  # its pid means nothing here: never stale
    with pytest.raises(RunDirError, match="another run.*another-host.example"):
        rd.acquire()
    rd.release()  # not ours: left alone
    assert rd.lock_file.read_text() == other
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        rd.lock_file.write_text(str(live.pid))  # a bare pid of a live process (an older torch_garl)
        with pytest.raises(RunDirError, match=f"another run \\(process {live.pid}\\)"):
            rd.acquire()
    finally:
        live.kill()
        live.wait()
    rd.acquire()  # now stale
    assert json.loads(rd.lock_file.read_text())["pid"] == os.getpid()
    rd.release()


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="needs os.fork")
def test_processes_racing_for_a_stale_lock_let_exactly_one_win(tmp_path):
    import os
    import socket
    import time

    from torch_garl.errors import RunDirError as Refused

    for round_ in range(3):
        rd = RunDir(tmp_path / f"r{round_}")
        rd.path.mkdir()
        rd.lock_file.write_text(json.dumps({"host": socket.gethostname(), "pid": _dead_pid()}))
        start = time.time() + 0.3
        release_r, release_w = os.pipe()  # the winner holds the lock until every child has tried
        children = []
        for _ in range(5):
            r, w = os.pipe()
            pid = os.fork()
            if pid == 0:  # child: take the lock at the same moment as the others
                os.close(r)
                os.close(release_w)
                code = b"?"
                try:
                    time.sleep(max(0.0, start - time.time()))
                    try:
                        RunDir(rd.path).acquire()
                        code = b"W"
                    except Refused:
                        code = b"R"
                finally:
                    os.write(w, code)
                    if code == b"W":  # hold the lock (a live pid) however late the others come
                        os.read(release_r, 1)
                    os._exit(0)
            os.close(w)
            children.append((pid, r))
        os.close(release_r)
        results = []
        for pid, r in children:
            with os.fdopen(r, "rb") as fh:
                results.append(fh.read(1))
        os.close(release_w)  # every child has answered: the winner may go
        for pid, _ in children:
            os.waitpid(pid, 0)
        assert sorted(results) == [b"R"] * 4 + [b"W"], results


def test_metric_truncation_is_atomic_and_drops_a_cut_row(tmp_path):
    rd = RunDir(tmp_path / "r")
    root = rd.path / "metrics" / "scalars" / "train"
    root.mkdir(parents=True)
    (root / "steps.csv").write_text("100,1.0\n200,2.0\n300,3.0\n")
    (root / "cut.csv").write_text("100,1.0\n200,2.0\n3")  # killed while writing a row
    (root / "same.csv").write_text("100,1.0\n")
    rd.truncate_metrics(200)
    assert (root / "steps.csv").read_text() == "100,1.0\n200,2.0\n"
    assert (root / "cut.csv").read_text() == "100,1.0\n200,2.0\n"
    assert (root / "same.csv").read_text() == "100,1.0\n"
    assert sorted(f.name for f in root.iterdir()) == ["cut.csv", "same.csv", "steps.csv"]  # no temporary files


def test_damaged_test_results_are_a_run_dir_error(tmp_path):
    rd = RunDir(tmp_path / "r")
    rd.path.mkdir()
    with pytest.raises(RunDirError, match="eval_testing.json: no test results"):
        rd.read_eval()
    for text in ('{"failures_per_10min": 0.', "[1]", "\xff\xfe", ""):
        rd.eval_file().write_bytes(text.encode("latin-1"))
        with pytest.raises(RunDirError, match="eval_testing.json: unreadable test results"):
            rd.read_eval()
    rd.eval_file().write_text('{"world": "testing"}')
    assert rd.read_eval("testing") == {"world": "testing"}


def test_a_generation_counts_robot_time_and_feeds_ttd_only_up_to_the_solver():
    """Three chromosomes, all the greedy one, in the corridor with ideal sonar and solve_steps 5: the
    first solves, so one robot would have run it alone: 5 steps of robot time, 5 steps into TTD and
    the visit count, none of the two after it (which would have solved too)."""
    cfg = cfg_for("ga_rl", 30000, "env.world=corridor", "env.profile=ideal", "ga.population=3", "ga.n_random=1",
                  "ga.solve_steps=5")
    learner = GARLLearner(cfg)
    learner._start_problem()  # a local problem at the start pose
    learner.population = learner.loss.q.detach().argmax(-1)[None].repeat(3, 1)
    fed = []
    learner.loss.register_forward_pre_hook(lambda module, args: fed.append(int(args[0].get("mask").sum())))
    steps, visits = learner.steps, int(learner.visits.sum())
    learner.step()  # one generation
    assert learner.events["solved"] == 1 and learner.problems[-1].outcome == "greedy"
    assert learner.steps - steps == 5 and learner.events["ga_steps"] == 5 and learner.events["ga_failures"] == 0
    assert fed == [5] and int(learner.visits.sum()) - visits == 5


def _to_first_generation(cfg):
    learner = GARLLearner(cfg)
    while learner.phase != "ga":
        learner.step()
    return learner


@pytest.mark.slow
def test_replay_costs_no_robot_time_and_moves_q_as_extra_ttd_passes_over_the_best_chromosome(monkeypatch):
    from torch_garl.learners import garl
    from torch_garl.rules.ttd import TTDLoss

    plain = _to_first_generation(cfg_for("ga_rl", 30000))
    replayed = _to_first_generation(cfg_for("ga_rl", 30000, "ga.replay=3"))
    assert torch.equal(plain.loss.q, replayed.loss.q) and plain.steps == replayed.steps
    seen = []
    real = garl.evaluate_population
    monkeypatch.setattr(garl, "evaluate_population", lambda *a: seen.append(real(*a)) or seen[-1])
    plain.step()
    replayed.step()
    assert replayed.steps == plain.steps  # replays are computation, not robot time
    traj, fitness, executed, _ = seen[0]
    best = int(torch.where(executed > 0, fitness, torch.full_like(fitness, -1.0)).argmax())
    passes = TTDLoss(*plain.loss.q.shape, m=plain.loss.m)  # 3 more passes over the best chromosome's steps
    passes.q = plain.loss.q
    for _ in range(3):
        passes.update(traj[best:best + 1])
    assert torch.equal(plain.loss.q, replayed.loss.q)
    assert replayed.events["replay_updates"] == 3 * int(traj.get("mask")[best].sum())


@pytest.mark.slow
@pytest.mark.parametrize("resume_from", ["solution", "start"])
def test_the_solvers_ttd_window_stays_open_only_when_the_robot_carries_on_from_it(resume_from):
    learner = _to_first_generation(cfg_for("ga_rl", 30000, f"ga.resume_from={resume_from}"))
    while learner.events["solved"] == 0:
        assert learner.events["given_up"] == 0, "this seed's first local problem is solved in the GA"
        learner.step()
    solver = learner.problems[-1].outcome  # whichever chromosome solved it, its steps went through TTD last
    assert solver in ("greedy", "bred", "random")
    # carried on: the last m - 1 steps of the solution wait for the greedy steps that follow them;
    # back to the start: the robot was moved, so the window was flushed at the solution's end
    assert learner.loss.window == (learner.loss.m - 1 if resume_from == "solution" else 0)


@pytest.mark.slow
def test_open_steps_hold_the_greedy_action_at_the_learnt_states_of_every_chromosome():
    learner = _to_first_generation(cfg_for("ga_rl", 30000, "ga.open_steps=10"))
    assert learner.learnt.any()  # the greedy run before the first local problem was longer than 10 steps
    greedy = learner.loss.q.detach().argmax(-1)
    assert (learner.population[:, learner.learnt] == greedy[learner.learnt]).all()
    assert learner.problems[-1].learnt == int(learner.learnt.sum())


@pytest.mark.slow
def test_confirm_gives_the_greedy_policy_a_second_try_before_a_ga():
    learner = GARLLearner(cfg_for("ga_rl", 30000, "ga.confirm=true"))
    while not learner.pending:
        learner.step()
    assert learner.phase == "greedy" and learner.events["local_problems"] == 0
    while learner.pending and learner.phase == "greedy":
        learner.step()
    # either the second try failed within solve_steps (a GA starts) or it got through (noise dismissed)
    assert (learner.phase == "ga") == (learner.events["local_problems"] == 1)
    assert learner.events["dismissed"] == (0 if learner.phase == "ga" else 1)


@pytest.mark.slow
def test_passes_make_a_solution_get_through_twice_and_chromosomes_never_run_have_no_fitness(monkeypatch):
    from torch_garl.learners import garl

    learner = _to_first_generation(cfg_for("ga_rl", 30000, "ga.passes=2", "ga.solve_steps=30"))
    calls = []
    real = garl.evaluate_population
    monkeypatch.setattr(garl, "evaluate_population", lambda *a: calls.append(1) or real(*a))
    while not learner.events["solved"]:
        calls.clear()
        before = learner.steps
        learner.step()
    assert len(calls) == 2  # the solving generation ran a second pass from the common start
    solvers = (learner.fitness == 60).nonzero().flatten()  # 30 steps, twice
    assert len(solvers) == 1
    first = int(solvers[0])
    assert (learner.fitness[:first] < 60).all() and (learner.fitness[first + 1:] == 0).all()  # the rest never ran
    assert learner.steps - before >= 60 and learner.problems[-1].outcome != "open"


@pytest.mark.parametrize("name, steps", [("ttd", 300), ("ga_rl", 700)])
def test_the_reward_of_every_step_of_robot_time_is_summed(name, steps):
    """``reward_sum`` (logged as train/reward_sum) adds the reward of the steps the TTD loss takes in:
    every step of robot time goes through it once (greedy steps, and a GA generation's up to the
    solver), and nothing else does."""
    learner = (TTDLearner if name == "ttd" else GARLLearner)(cfg_for(name, steps))
    taken, rewards = [], []

    def count(loss, args, out):
        td = args[0]
        mask = td.get("mask", None)
        taken.append(td.numel() if mask is None else int(mask.sum()))
        r = td.get(("next", "reward"))
        rewards.append(float(r.sum() if mask is None else r.reshape(mask.shape)[mask].sum()))

    learner.loss.register_forward_hook(count)
    learner.run()
    assert sum(taken) == learner.steps == steps
    assert learner.reward_sum == sum(rewards) and -steps <= learner.reward_sum < 0
    if name == "ga_rl":
        assert learner.events["generations"] > 0 and learner.events["ga_steps"] > 0


def test_dqn_has_no_q_table_and_its_checkpoint_none():
    from torch_garl.learners import DQNLearner

    learner = DQNLearner(cfg_for("ttd", 100, "learner=dqn"))
    assert not hasattr(learner, "loss") and not hasattr(learner, "visits")
    assert not {"ttd", "q", "window", "visits"} & set(learner.state_dict())


def test_dqn_steps_a_torchrl_collector_whose_random_frames_are_the_warm_up():
    """DQN as TorchRL's DQN scripts: a Collector with init_random_frames (the warm-up; failures in it
    are counted and start no trial), frames into the replay buffer, one gradient step a frame after
    it, the greedy trial's frames deterministic; the learner leaves the thread count alone."""
    from torchrl.collectors import Collector
    from torchrl.envs.utils import ExplorationType

    from torch_garl.learners import DQNLearner

    cfg = cfg_for("ttd", 400, "learner=dqn", "dqn.warmup=100", "dqn.batch_size=16", "dqn.test_every=1")
    threads = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        learner = DQNLearner(cfg)
        assert torch.get_num_threads() == 3  # the caller's, not the learner's
    finally:
        torch.set_num_threads(threads)
    half = DQNLearner(cfg)
    while learner.steps < 100:
        learner.step()
        if learner.steps == 40:
            half.load_state_dict(learner.state_dict())  # as a resume in the warm-up
    assert isinstance(learner.collector, Collector) and learner.collector.init_random_frames == 100
    assert len(learner.rb) == 100 and learner.events["updates"] == 0 and learner.explore_steps == 0
    assert learner.events["failures"] > 0 and learner.events["greedy_trials"] == 0 and not learner.in_trial
    half.step()
    assert half.collector.init_random_frames == 60  # what was left of the warm-up
    while not learner.in_trial:  # test_every=1: the first failure after the warm-up starts a trial
        learner.step()
    assert learner.events["updates"] == learner.steps - 100 and learner.explore_steps == learner.steps - 100
    learner.step()
    assert learner.collector.exploration_type == ExplorationType.DETERMINISTIC and learner.trial_steps == 1
    last = learner.rb[len(learner.rb) - 1]
    assert int(last["action"]) == int(learner.net(last["sonar"]).argmax())  # greedy, not epsilon-greedy
    moved = DQNLearner(cfg)
    moved.adopt(learner.learned_state())  # train --from: no warm-up
    moved.step()
    assert moved.collector.init_random_frames == 0 and moved.events["updates"] == 0  # 1 frame < batch_size


def test_a_version_1_checkpoint_is_refused_in_words(tmp_path):
    from torch_garl.errors import CheckpointError
    from torch_garl.files.runs import atomic_torch_save, load_checkpoint

    path = atomic_torch_save({"format": "torch_garl.checkpoint", "version": 1, "learner": "ttd"},
                             tmp_path / "checkpoint.pt")
    with pytest.raises(CheckpointError, match=r"checkpoint\.pt: a version 1 checkpoint.*reads version 2.*--overwrite"):
        load_checkpoint(path)



def test_a_learner_steps_by_hand_and_stops_when_asked():
    learner = TTDLearner(cfg_for("ttd", 1000))
    for _ in range(5):
        learner.step()
    assert learner.steps == 5 and not learner.stopping
    learner.stop()
    assert learner.stopping
    summary = learner.run()  # asked to stop before it started: no step more, a stopped summary
    assert summary["stopped"] and summary["steps"] == 5


def test_a_ga_rl_step_is_one_greedy_step_or_one_whole_generation():
    learner = GARLLearner(cfg_for("ga_rl", 30000, "env.profile=ideal", "ga.population=6", "ga.n_random=2"))
    while learner.phase == "greedy":
        before = learner.steps
        learner.step()
        assert learner.steps == before + 1
    assert learner.events["local_problems"] == 1 and learner.events["generations"] == 0
    before = learner.steps
    learner.step()
    assert learner.events["generations"] == 1 and learner.steps - before == learner.events["ga_steps"] > 0


def test_back_off_tries_a_given_up_problem_again_from_further_back_on_the_path():
    """``ga.back_off``: a problem the GA gives up (here after one generation) is searched again from the
    pose ``back_off`` steps earlier on the robot's path, ``back_offs`` times; then it is given up."""
    learner = GARLLearner(cfg_for("ga_rl", 30000, "env.profile=ideal", "ga.population=6", "ga.n_random=2",
                                  "ga.max_generations=1", "ga.solve_steps=300", "ga.back_off=5", "ga.back_offs=2"))
    while learner.phase == "greedy":
        learner.step()
    mon = learner.env.base_env.monitor
    t = int(mon.t[0])
    path = [mon.history[0, (t - k) % mon.horizon, :2] for k in (0, 5, 10)]
    assert learner.start["body.xy"][0] == pytest.approx(path[0])
    for backed in (1, 2):
        learner.step()
        assert learner.events["solved"] == 0, "no chromosome of this seed drives 300 steps from the problem"
        assert learner.phase == "ga" and learner.events["backed_off"] == backed and learner.events["given_up"] == 0
        assert learner.start["body.xy"][0] == pytest.approx(path[backed], abs=1e-9)
        assert learner.generation == 0 and learner.problems[-1].generations == backed  # generations of the one problem
    learner.step()
    assert learner.events["given_up"] == 1 and learner.phase == "greedy" and learner.backed_off == 0
    assert learner.events["local_problems"] == 1
