"""The learner registry: the schema's table of learners (``config.LEARNERS``: names, display names, the
sections each never reads) and the loops that register under the same names (``learners.LEARNER_CLASSES``);
a config that names no registered learner is refused with the key and the registered names."""

import dataclasses
from typing import get_type_hints

import pytest

from torch_garl import ConfigError
from torch_garl.config import LEARNERS, LearnerInfo, RunConfig, apply_overrides, learner_info, learner_names, load_config
from torch_garl.experiments import adaptation, compare, generality
from torch_garl.learners import LEARNER_CLASSES, DQNLearner, GARLLearner, TTDLearner, learner_class


def test_the_registry_lists_the_three_learners_with_their_loops_and_names():
    assert learner_names() == ("ttd", "ga_rl", "dqn")
    assert {n: LEARNERS[n].display for n in LEARNERS} == {"ttd": "TTD", "ga_rl": "GA + RL", "dqn": "DQN"}
    assert LEARNER_CLASSES == {"ttd": TTDLearner, "ga_rl": GARLLearner, "dqn": DQNLearner}
    assert all(cls.name == name for name, cls in LEARNER_CLASSES.items())
    assert [n for n in LEARNERS if not LEARNERS[n].mapper] == ["dqn"]  # raw sonar, no state mapper
    assert adaptation.LEARNERS == generality.LEARNERS == learner_names()


def test_each_learners_unread_sections_are_sections_it_does_not_own():
    sections = {k for k, tp in get_type_hints(RunConfig).items() if dataclasses.is_dataclass(tp)}
    assert {"ttd", "boltzmann", "ga", "dqn"} <= sections
    own = {"ttd": "boltzmann", "ga_rl": "ga", "dqn": "dqn"}
    for name, info in LEARNERS.items():
        assert set(info.unread) <= sections and own[name] not in info.unread
    assert LEARNERS["ttd"].unread == ("ga", "dqn") and LEARNERS["ga_rl"].unread == ("boltzmann", "dqn")
    assert LEARNERS["dqn"].unread == ("ga", "boltzmann")


def test_a_config_naming_an_unregistered_learner_is_refused_with_the_key_and_the_names(tmp_path):
    names = r"one of 'ttd', 'ga_rl', 'dqn' \(the registered learners\), found 'sarsa'"
    bad = tmp_path / "bad.yaml"
    bad.write_text("seed: 1\nlearner: sarsa\n")
    with pytest.raises(ConfigError, match=rf"bad\.yaml:2 \(learner\): expected {names}"):
        load_config(RunConfig, bad)
    with pytest.raises(ConfigError, match=rf"^learner: expected {names}"):
        apply_overrides(RunConfig(), ["learner=sarsa"])
    with pytest.raises(ConfigError, match=rf"^learner: expected {names}"):
        RunConfig(learner="sarsa")
    with pytest.raises(ConfigError, match=r"learner: expected one of .*found \['ttd'\]"):
        RunConfig(learner=["ttd"])
    with pytest.raises(ConfigError, match=names):
        learner_class("sarsa")
    with pytest.raises(ConfigError, match=names):
        learner_info("sarsa")


def test_a_learner_is_a_row_and_a_loop(monkeypatch):
    """A new learner: its row in the schema's table and its class under the same name; the config
    takes it, ``learner_class`` finds it, ``compare`` ignores the sections it never reads."""

    class SarsaLearner(TTDLearner):
        name = "sarsa"

    monkeypatch.setitem(LEARNERS, "sarsa", LearnerInfo("sarsa", "SARSA", unread=("ga", "dqn")))
    monkeypatch.setitem(LEARNER_CLASSES, "sarsa", SarsaLearner)
    cfg = apply_overrides(RunConfig(), ["learner=sarsa"])
    assert learner_class(cfg) is SarsaLearner and "sarsa" in learner_names()
    other = apply_overrides(cfg, ["ga.population=7", "ttd.lmbda=0.5"])
    assert compare.config_differences(cfg, other) == [("ttd.lmbda", cfg.ttd.lmbda, 0.5)]
