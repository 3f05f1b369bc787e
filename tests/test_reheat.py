"""TTD with temperatures raised again where a failure occurs (``boltzmann.reheat``, ours; issue 23 item 3)."""

import pytest
import torch

from torch_garl import ConfigError
from torch_garl.config import BoltzmannConfig, RunConfig, load_config
from torch_garl.learners import TTDLearner
from torch_garl.learners.train import resume, train


def cfg_for(steps, *extra):
    return load_config(RunConfig, "ttd", [f"convergence.max_steps={steps}", "logging.log_every=200",
                                          "logging.checkpoint_every=100000", *extra])


def test_a_failure_heats_the_states_of_the_failing_stretch_again():
    learner = TTDLearner(cfg_for(2000, "boltzmann.reheat=0.5", "boltzmann.reheat_steps=13"))
    learner.explore.temperature.fill_(0.01)  # a run near its end: every state cold
    failures = learner.events["failures"]
    while learner.events["failures"] == failures:
        learner.step()
    recent = torch.tensor(sorted(set(learner.recent)))
    t = learner.explore.temperature
    assert 1 <= len(learner.recent) <= 13
    assert (t[recent] >= 0.5).all() and learner.events["reheated_states"] == len(recent)
    others = torch.ones(len(t), dtype=torch.bool)
    others[recent] = False
    assert (t[others] <= 0.01 + 1e-9).all()  # nowhere else


def test_reheat_is_off_by_default_and_leaves_the_checkpoint_as_it_was():
    cfg = cfg_for(100)
    assert cfg.boltzmann.reheat == 0.0
    learner = TTDLearner(cfg)
    assert "reheated_states" not in learner.events and "recent" not in learner.state_dict()["extra"]


@pytest.mark.slow  # (a longer check, moved to the slow command to keep the fast one within 3 min)
def test_a_reheating_run_resumes_as_an_uninterrupted_one(tmp_path, stopped_run, same_run):
    cfg = cfg_for(900, "boltzmann.reheat=0.3", "boltzmann.t0=0.3", "boltzmann.floor=0.01", "boltzmann.decay=0.9")
    full = train(cfg, tmp_path / "full")
    assert full["reheated_states"] > 0
    part = stopped_run(TTDLearner, cfg, tmp_path / "cut", 450)
    assert part["stopped"]
    same_run(resume(tmp_path / "cut"), full, tmp_path / "cut", tmp_path / "full")


@pytest.mark.parametrize("bad", [dict(reheat=-0.1), dict(reheat=2.0), dict(reheat_steps=0)])
def test_bad_reheat_values_are_config_errors(bad):
    with pytest.raises(ConfigError, match="boltzmann.reheat"):
        BoltzmannConfig(**bad)
