"""The command line: drive, render, worlds; errors are one line with exit code 2."""

import numpy as np
import pytest

from torch_garl.cli import main
from torch_garl.files.trajectory import load_trajectory


def test_drive_records_and_renders(tmp_path, capsys):
    out, png = tmp_path / "drive.npz", tmp_path / "drive.png"
    assert main(["drive", "--world", "corridor", "--steps", "60", "--policy", "wall", "--out", str(out),
                 "--png", str(png)]) == 0
    traj, meta = load_trajectory(out)
    assert traj["pose"].shape == (60, 3) and traj["sonar"].shape == (60, 16)
    assert meta["world"] == "corridor" and meta["policy"] == "wall"
    assert png.stat().st_size > 10_000
    assert "60 steps" in capsys.readouterr().out


def test_drive_nearest_is_the_proofs_controller_and_follows_the_training_world(tmp_path, capsys):
    """`drive --policy nearest` (the README's example) drives the nearest-echo follower of `worlds check`: with the
    default noisy sonar it runs clean in the training world, where the scripted `wall` follower fails."""
    runs = {}
    for policy in ("nearest", "wall"):
        out = tmp_path / f"{policy}.npz"
        assert main(["drive", "--world", "training", "--steps", "300", "--policy", policy, "--out", str(out)]) == 0
        runs[policy] = load_trajectory(out)
    traj, meta = runs["nearest"]
    assert meta["policy"] == "nearest" and meta["profile"] == "noisy"
    assert int(traj["failure"].sum()) == 0 and (traj["reward"] == 0).all()
    assert int(runs["wall"][0]["failure"].sum()) > 0
    assert "policy nearest: 0 failures" in capsys.readouterr().out


def test_render_a_recorded_trajectory(tmp_path):
    out = tmp_path / "d.npz"
    main(["drive", "--world", "training", "--steps", "30", "--policy", "random", "--out", str(out)])
    png = tmp_path / "r.png"
    assert main(["render", "--trajectory", str(out), "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert main(["render", "--world", "testing", "--out", str(tmp_path / "w.png")]) == 0


def test_drive_is_reproducible(tmp_path):
    for name in ("a", "b"):
        main(["drive", "--world", "training", "--steps", "40", "--policy", "random", "--seed", "5",
              "--out", str(tmp_path / f"{name}.npz")])
    a, _ = load_trajectory(tmp_path / "a.npz")
    b, _ = load_trajectory(tmp_path / "b.npz")
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_errors_are_one_line_and_exit_2(tmp_path, capsys):
    assert main(["drive", "--world", "atlantis", "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert "unknown world 'atlantis'" in err and "Traceback" not in err
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    assert main(["render", "--trajectory", str(tmp_path / "bad.npz"), "--out", str(tmp_path / "y.png")]) == 2


def test_worlds_lists_the_shipped_worlds(capsys):
    assert main(["worlds"]) == 0
    out = capsys.readouterr().out
    assert "training" in out and "testing" in out and "corridor" in out
    assert main(["worlds", "list"]) == 0  # as a user would guess it: the same list
    assert capsys.readouterr().out == out


@pytest.mark.parametrize("refused", ["run directory", "world"])
def test_a_train_refusal_is_one_line_with_no_progress_bar_before_it(tmp_path, capsys, refused):
    from torch_garl.config import RunConfig
    from torch_garl.files.runs import RunDir

    out = tmp_path / "run"
    if refused == "run directory":  # a directory that holds a run already
        out.mkdir()
        RunDir(out).write_config(RunConfig())
        argv, fault = ["train", "--out", str(out)], "already holds a run"
    else:
        argv, fault = ["train", "--out", str(out), "env.world=atlantis"], "unknown world 'atlantis'"
    assert main(argv) == 2  # with the progress bar on, as a user runs it
    captured = capsys.readouterr()
    assert captured.out == ""
    assert len(captured.err.splitlines()) == 1 and "\r" not in captured.err, repr(captured.err)
    assert captured.err.startswith("torch-garl train: error: ") and fault in captured.err


def test_overrides_may_follow_the_options(tmp_path):
    from torch_garl.cli import build_parser, main

    args, extra = build_parser().parse_known_args(["train", "--config", "configs/ttd.yaml", "seed=3", "--out", "x",
                                                   "ttd.m=5"])
    assert args.overrides == ["seed=3"] and extra == ["ttd.m=5"]
    out = tmp_path / "run"
    assert main(["train", "--config", "configs/ttd.yaml", "seed=3", "--out", str(out), "ttd.m=5",
                 "convergence.max_steps=50"]) == 0
    text = (out / "config.yaml").read_text()
    assert "seed: 3" in text and "m: 5" in text and "max_steps: 50" in text
    with pytest.raises(SystemExit):
        main(["train", "--config", "configs/ttd.yaml", "--out", str(tmp_path / "r2"), "--bogus"])


@pytest.mark.parametrize("command", [["drive", "--world", "corridor", "--out", "t.npz"],
                                     ["collect-sonar", "--out", "s.npz"]])
def test_steps_below_one_are_refused_by_the_parser(command, capsys):
    from torch_garl.cli import main

    with pytest.raises(SystemExit) as e:
        main([*command, "--steps", "0"])
    assert e.value.code == 2 and "expected an integer >= 1" in capsys.readouterr().err


def test_render_a_batched_trajectory_file(tmp_path):
    """A file of B robots ([B, T, ...], as `evaluate` writes) is drawn as one path per robot."""
    from torch_garl.files.trajectory import save_trajectory

    assert main(["drive", "--world", "training", "--steps", "30", "--policy", "wall", "--out", str(tmp_path / "d.npz")]) == 0
    one, _ = load_trajectory(tmp_path / "d.npz")
    both = {k: np.stack([v, v]) for k, v in one.items()}
    save_trajectory(tmp_path / "b.npz", both, {"world": "training", "policy": "wall"})
    png = tmp_path / "b.png"
    assert main(["render", "--trajectory", str(tmp_path / "b.npz"), "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"


# ------------------------------------------------------------------ no silent overrides (issue 32 item 3)

class Stop(Exception):
    """Raised by a stand-in to stop a command once it has shown what it would run."""


def test_experiment_paper_applies_its_overrides_after_the_quick_budgets(tmp_path, monkeypatch, capsys):
    import torch_garl.experiments.paper as paper
    from torch_garl.config import RunConfig, load_config

    asked = {}

    def compare(configs, seeds, out, overrides=(), **kw):
        asked.update(overrides)
        raise Stop

    monkeypatch.setattr(paper, "compare", compare)
    with pytest.raises(Stop):
        main(["experiment", "paper", "--quick", "--out", str(tmp_path / "p"), "convergence.max_steps=100"])
    assert set(asked) == {"ttd", "ga_rl", "ga_rl_advice1", "ga_rl_advice2", "dqn"}
    for name, overrides in asked.items():
        assert overrides[-1] == "convergence.max_steps=100", name
        assert load_config(RunConfig, name, overrides).convergence.max_steps == 100, name
    assert "overrides: convergence.max_steps=100" in capsys.readouterr().out


def test_experiment_mappers_refuses_overrides_it_would_ignore(capsys):
    assert main(["experiment", "mappers", "convergence.max_steps=100"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "takes no key=value overrides" in err and "convergence.max_steps=100" in err


@pytest.mark.parametrize("argv, fault", [
    (["compare", "--configs", "ttd", "--out", "x", "--seeds", "-1"], "expected an integer >= 1, found -1"),
    (["compare", "--configs", "ttd", "--out", "x", "--seeds", "0"], "expected an integer >= 1, found 0"),
    (["compare", "--configs", "ttd", "--out", "x", "--seed-list", "2", "-3"], "expected an integer >= 0"),
    (["compare", "--configs", "ttd", "--out", "x", "--workers", "0"], "expected an integer >= 1, found 0"),
    (["experiment", "paper", "--workers", "0"], "expected an integer >= 1, found 0"),
    (["experiment", "paper", "--ttd-seeds", "-2"], "expected an integer >= 0, found -2"),
])
def test_compare_and_experiment_refuse_counts_they_cannot_run(argv, fault, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # were one accepted, its reports would land here
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and fault in capsys.readouterr().err


@pytest.mark.parametrize("argv, fault", [
    (["experiment", "factors", "--seeds", "0"], "experiment factors: --seeds 0: expected a number of seeds >= 1"),
    (["experiment", "generality", "--seeds", "0"], "experiment generality: --seeds 0"),
    (["experiment", "adaptation", "--seeds", "0"], "experiment adaptation: --seeds 0"),
    (["experiment", "corners", "--seeds", "0"], "0 only with --in-place-seeds N"),
])
def test_experiments_refuse_no_seeds_but_corners_learning_in_place_alone(argv, fault, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and fault in err
    assert list(tmp_path.iterdir()) == []  # refused before anything was written


def test_export_of_a_missing_run_says_it_is_not_a_run_directory(tmp_path, capsys):
    for run in (tmp_path / "nonexistent", tmp_path):  # missing, and a folder with no config.yaml
        assert main(["export", "--run", str(run), "--out", str(tmp_path / "p.pt")]) == 2
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and f"{run}: not a run directory" in err and "finished" not in err, err


def test_compare_draws_one_bar_of_runs_on_stderr_and_keeps_a_line_per_run(tmp_path, capsys):
    argv = ["compare", "--configs", "ttd", "--seeds", "2", "--out", str(tmp_path / "c"), "--workers", "1",
            "convergence.max_steps=300", "logging.checkpoint_every=100000"]
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert "ttd seed 0: " in out and "ttd seed 1: " in out  # the per-run lines, on stdout as before
    assert "runs:" in err and "2/2" in err and "robot-min" in err  # the bar: runs done of all, robot-minutes, on stderr
    assert "ttd seed" not in err
    assert main(argv) == 0  # reused runs tick the bar too
    out, err = capsys.readouterr()
    assert "reused" in out and "2/2" in err
