"""`torch-garl plot --run RUN`: one run's learning curve (failures, reward and greedy runs against robot
time, GA + RL's local problems marked) drawn from its metric CSVs; refusals in one line, exit 2."""

import numpy as np
import pytest

from torch_garl.cli import main
from torch_garl.files.layout import CURVES_FILE
from torch_garl.reports.curves import learning_curves

STEPS = 700


@pytest.fixture(scope="module")
def garl_run(tmp_path_factory):
    """A tiny GA + RL run made as a user makes one (it meets a local problem within a few hundred steps)."""
    run = tmp_path_factory.mktemp("plot") / "ga_rl-0"
    assert main(["train", "--config", "ga_rl", "--out", str(run), "--no-progress", f"convergence.max_steps={STEPS}",
                 "logging.log_every=100"]) == 0
    return run


def test_a_run_is_plotted_to_an_image_file(garl_run, tmp_path, capsys):
    png = tmp_path / "figures" / "curve.png"
    assert main(["plot", "--run", str(garl_run), "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 20_000
    assert f"-> {png}" in capsys.readouterr().out
    assert main(["plot", "--run", str(garl_run)]) == 0  # by default into the run directory
    assert (garl_run / CURVES_FILE).read_bytes()[:4] == b"\x89PNG"


def test_the_curves_are_the_runs_metrics_against_robot_minutes(garl_run):
    c = learning_curves(garl_run)
    assert c.minutes == pytest.approx(STEPS * 0.3 / 60) and c.window == 2000 and c.learning_time is None
    minutes, failures = c.failures
    assert minutes[0] == 0 and failures[0] == 0 and failures[-1] > 0 and (np.diff(failures) >= 0).all()
    assert minutes[-1] == pytest.approx(c.minutes)
    edges, mean = c.reward  # the mean reward per step of each log period, from train/reward_sum
    assert edges[0] == 0 and edges[-1] == pytest.approx(c.minutes) and len(mean) == len(edges) - 1
    assert ((mean >= -1) & (mean <= 0)).all() and (mean < 0).any()
    assert c.problems and all(0 < at <= c.minutes for at, _ in c.problems)  # GA + RL's local problems
    assert c.greedy_runs[1].size >= 1


def test_a_run_without_a_reward_record_is_plotted_without_one(garl_run, tmp_path):
    import shutil

    old = tmp_path / "old"
    shutil.copytree(garl_run, old)
    (old / "metrics" / "scalars" / "train" / "reward_sum.csv").unlink()  # as a run made before it was logged
    assert learning_curves(old).reward is None
    assert main(["plot", "--run", str(old), "--out", str(tmp_path / "old.png")]) == 0


def test_what_is_not_a_run_is_refused_in_one_line(tmp_path, capsys, garl_run):
    from torch_garl.config import RunConfig
    from torch_garl.files.runs import RunDir

    cases = [(["plot", "--run", str(tmp_path / "nope")], "not a run directory (no config.yaml)"),
             (["plot", "--run", str(garl_run), "--out", str(tmp_path)], "is a folder; give an image file"),
             (["plot", "--run", str(garl_run), "--out", str(tmp_path / "c.csv")], "expected an image file")]
    RunDir(tmp_path / "empty").write_config(RunConfig())  # a run that has logged nothing yet
    cases.append((["plot", "--run", str(tmp_path / "empty")], "no metrics logged yet"))
    for argv, says in cases:
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("torch-garl plot: error: ") and says in err and len(err.strip().splitlines()) == 1, err
