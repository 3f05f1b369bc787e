"""The learning loops, built from the env, the SOM, the policies, TTD and the GA."""

from __future__ import annotations

from ..config import RunConfig
from .base import Learner
from .garl import GARLLearner
from .ttd import TTDLearner

__all__ = ["Learner", "TTDLearner", "GARLLearner", "learner_class"]


def learner_class(cfg: RunConfig) -> type[Learner]:
    """The learner a config names (``learner: ttd | ga_rl | dqn``)."""
    if cfg.learner == "ttd":
        return TTDLearner
    if cfg.learner == "ga_rl":
        return GARLLearner
    if cfg.learner == "dqn":
        from ..baselines import DQNLearner

        return DQNLearner
    raise ValueError(f"unknown learner {cfg.learner!r}")
