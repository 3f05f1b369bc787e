"""The learning loops, built from the env, the SOM, the policies, TTD and the GA: ``base`` (the loop,
logging, signals, checkpoints), ``tabular`` (the Q-table and TTD), ``ttd``, ``garl``, ``dqn``."""

from __future__ import annotations

from ..config import RunConfig
from .base import Learner
from .dqn import DQNLearner
from .garl import GARLLearner
from .ttd import TTDLearner

__all__ = ["Learner", "TTDLearner", "GARLLearner", "DQNLearner", "learner_class"]


def learner_class(cfg: RunConfig) -> type[Learner]:
    """The learner a config names (``learner: ttd | ga_rl | dqn``)."""
    if cfg.learner == "ttd":
        return TTDLearner
    if cfg.learner == "ga_rl":
        return GARLLearner
    if cfg.learner == "dqn":
        return DQNLearner
    raise ValueError(f"unknown learner {cfg.learner!r}")
