"""``train --from``: a new run that starts from a finished run's learned state (issue 23, item 1)."""

import hashlib
import json
import math

import numpy as np
import pytest
import torch

from torch_garl.cli import main
from torch_garl.config import RunConfig, load_config
from torch_garl.learners import learner_class
from torch_garl.files.runs import RunDir
from torch_garl.learners.train import learned_from, source_config, train

SHORT = {"ttd": ["convergence.max_steps=300"], "ga_rl": ["convergence.max_steps=400", "ga.population=8"],
         "dqn": ["convergence.max_steps=300", "dqn.warmup=100", "dqn.batch_size=16"]}
QUIET = ["logging.log_every=1000", "logging.checkpoint_every=100000"]


def _source(tmp_path, learner):
    cfg = load_config(RunConfig, learner, [*SHORT[learner], *QUIET])
    train(cfg, tmp_path / "source")
    return tmp_path / "source"


def _exit_code(argv) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own refusals
        return exc.code


def _equal(a, b, key=""):
    """Whether two state_dicts hold the same values; the keys that differ."""
    if isinstance(a, dict):
        return [k for kk in a.keys() | b.keys() for k in (_equal(a.get(kk), b.get(kk), f"{key}.{kk}".lstrip(".")))]
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        same = isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and a.shape == b.shape and torch.equal(a, b)
        return [] if same else [key]
    if isinstance(a, np.ndarray):
        return [] if np.array_equal(a, b) else [key]
    if isinstance(a, (list, tuple)):
        if not isinstance(b, (list, tuple)) or len(a) != len(b):
            return [key]
        return [k for i, (x, y) in enumerate(zip(a, b)) for k in _equal(x, y, f"{key}[{i}]")]
    nan = isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)
    return [] if a == b or nan else [key]


@pytest.mark.parametrize("learner", ["ttd", "ga_rl", "dqn"])
def test_from_copies_exactly_the_learned_state_and_nothing_of_the_sources_counters(tmp_path, learner):
    source = _source(tmp_path, learner)
    cfg = source_config(source, ["env.world=corridor", "seed=7"])
    learned, origin = learned_from(source, cfg)
    cls = learner_class(cfg)
    kept = {".".join(p) for p in cls.LEARNED}
    assert set(learned) == kept == set(origin["copied"]) and origin["steps"] > 0
    if learner == "ga_rl":
        assert learned["extra.population"] is not None, "the source met a local problem: it has a population"
    moved = cls(cfg)
    moved.adopt(learned, "test")
    after = moved.state_dict()
    fresh = cls(cfg).state_dict()  # the same new run without --from
    differ = set(_equal(after, fresh))
    assert differ and all(any(k == p or k.startswith(p + ".") for p in kept) for k in differ), differ
    assert after["steps"] == 0 and after["events"] == fresh["events"] and after["converged"] is False
    got = cls.learned_of(after)
    assert all(not _equal(got[k], learned[k]) for k in kept)  # exactly the source's


def test_train_from_on_the_command_line_names_its_source_and_leaves_it_untouched(tmp_path, capsys):
    source = _source(tmp_path, "ttd")
    digest = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in source.rglob("*") if p.is_file()}
    out = tmp_path / "moved"
    assert main(["train", "--from", str(source), "--out", str(out), "--no-progress", "env.world=corridor", "seed=3",
                 "convergence.max_steps=200"]) == 0
    assert "started from" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["from"]["run"] == str(source) and summary["from"]["learner"] == "ttd"
    assert summary["steps"] <= 200 and summary["seed"] == 3
    cfg = RunDir(out).read_config()
    assert cfg.env.world == "corridor" and cfg.seed == 3
    assert json.loads((out / "from.json").read_text())["run"] == str(source)
    assert digest == {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in source.rglob("*") if p.is_file()}


@pytest.mark.parametrize("argv, message", [
    (["--config", "ga_rl"], "cannot start a ga_rl run"),
    (["som=general"], "SOM"),
    (["env.actions_deg=[-40,0,40]"], "action set"),
])
def test_a_source_that_does_not_fit_is_refused_in_one_line_and_nothing_is_written(tmp_path, capsys, argv, message):
    source = _source(tmp_path, "ttd")
    out = tmp_path / "new"
    code = _exit_code(["train", "--from", str(source), "--out", str(out), "--no-progress", *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and len(err.splitlines()) == 1, err
    assert not out.exists()


def test_an_unfinished_source_is_refused(tmp_path, capsys):
    cfg = load_config(RunConfig, "ttd", ["convergence.max_steps=300", *QUIET])
    source = tmp_path / "source"
    train(cfg, source)
    summary = json.loads((source / "summary.json").read_text())
    (source / "summary.json").write_text(json.dumps({**summary, "stopped": True}))
    code = _exit_code(["train", "--from", str(source), "--out", str(tmp_path / "new"), "--no-progress"])
    assert code == 2 and "not finished" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()
