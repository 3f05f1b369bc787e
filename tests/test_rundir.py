"""Run directories: `train --overwrite` re-runs into the same directory; a closed run leaves no empty
logger folders and no lock files behind."""

import json
import os
import socket

from torch_garl.cli import main
from torch_garl.files.runs import RunDir

TINY = ["convergence.max_steps=60", "logging.log_every=20"]


def _train(out, *extra):
    return main(["train", "--config", "ttd", "--out", str(out), "--no-progress", *extra, *TINY])


def test_a_closed_run_leaves_no_empty_logger_folders_and_no_lock(tmp_path):
    out = tmp_path / "run"
    assert _train(out) == 0
    names = {p.relative_to(out).as_posix() for p in out.rglob("*")}
    assert "metrics/scalars" in names and "summary.json" in names
    assert not {"metrics/videos", "metrics/texts", "run.lock", ".run.lock.guard"} & names, sorted(names)
    assert not [p for p in out.rglob("*") if p.is_dir() and not any(p.iterdir())], "empty folders left"


def test_release_removes_only_empty_logger_folders(tmp_path):
    rd = RunDir(tmp_path / "r")
    with rd:
        (rd.path / "metrics" / "videos").mkdir(parents=True)
        (rd.path / "metrics" / "texts").mkdir()
        (rd.path / "metrics" / "texts" / "note0.txt").write_text("kept")
        assert rd.lock_file.exists()
    assert not (rd.path / "metrics" / "videos").exists()
    assert (rd.path / "metrics" / "texts" / "note0.txt").read_text() == "kept"
    assert sorted(p.name for p in rd.path.iterdir()) == ["metrics"]


def test_train_refuses_a_run_directory_without_overwrite_and_replaces_it_with_it(tmp_path, capsys):
    out = tmp_path / "run"
    assert _train(out) == 0
    (out / "eval_testing.json").write_text("{}")  # what evaluate wrote for the old run
    capsys.readouterr()
    assert _train(out) == 2
    err = capsys.readouterr().err
    assert "already holds a run" in err and "--overwrite" in err
    assert _train(out, "--overwrite", "seed=4") == 0
    assert RunDir(out).read_config().seed == 4
    assert not (out / "eval_testing.json").exists(), "the old run's files must go"
    assert RunDir(out).read_summary()["seed"] == 4


def test_overwrite_refuses_a_run_that_is_still_writing(tmp_path, capsys):
    out = tmp_path / "run"
    assert _train(out) == 0
    # the lock of a live process of this host (our parent), as a run still training there would hold
    (out / "run.lock").write_text(json.dumps({"host": socket.gethostname(), "pid": os.getppid()}) + "\n")
    capsys.readouterr()
    assert _train(out, "--overwrite") == 2
    assert "another run" in capsys.readouterr().err
    assert (out / "summary.json").exists() and (out / "run.lock").exists(), "a refused overwrite deletes nothing"


def test_overwrite_does_not_go_with_resume(tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path), "--overwrite"]) == 2
    assert "--overwrite" in capsys.readouterr().err


def test_the_guard_is_removed_and_retaken_safely(tmp_path):
    """Two lock takers in turn: the guard file does not outlive either, and the lock works each time."""
    rd = RunDir(tmp_path / "r")
    for _ in range(3):
        rd.acquire()
        assert rd.lock_file.exists() and not rd._guard_file.exists()
        rd.release()
        assert not rd.lock_file.exists() and not rd._guard_file.exists()
    assert os.listdir(rd.path) == []


def test_metric_files_have_a_header_row_that_truncation_keeps(tmp_path):
    """Each metric CSV starts with ``step,value`` (issue 32 item 5); a resume's truncation keeps it, the
    readers skip it, and a file of an older run (no header) is read and truncated as before."""
    from torch_garl.config import RunConfig, load_config
    from torch_garl.files.runs import METRIC_HEADER
    from torch_garl.learners.train import train

    train(load_config(RunConfig, "ttd", ["convergence.max_steps=400", "logging.log_every=100"]), tmp_path / "r")
    rd = RunDir(tmp_path / "r")
    files = sorted((rd.path / "metrics" / "scalars").rglob("*.csv"))
    assert files and all(f.read_text().split("\n", 1)[0] == METRIC_HEADER for f in files)
    steps = rd.path / "metrics" / "scalars" / "train" / "steps.csv"
    assert steps.read_text().splitlines()[:3] == [METRIC_HEADER, "100,100.0", "200,200.0"]
    assert rd.metric("train/steps")[:2] == [(100, 100.0), (200, 200.0)]
    rd.truncate_metrics(100)
    assert steps.read_text() == f"{METRIC_HEADER}\n100,100.0\n"
    steps.write_text("100,100.0\n200,200.0\n")  # as an older run wrote it
    rd.truncate_metrics(100)
    assert steps.read_text() == "100,100.0\n" and rd.metric("train/steps") == [(100, 100.0)]
