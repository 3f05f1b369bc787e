"""The learning loops, built from the env, the SOM, the policies, TTD and the GA: ``base`` (the loop,
logging, signals, checkpoints), ``tabular`` (the Q-table and TTD), ``ttd``, ``garl``, ``dqn``.

Each loop registers here (:data:`LEARNER_CLASSES`) under the name of its row in
:data:`torch_garl.config.LEARNERS`, which holds what the schema knows of it (the name a config gives,
the name tables give, the sections it never reads)."""

from __future__ import annotations

from ..config import RunConfig, learner_info
from .base import Learner
from .dqn import DQNLearner
from .garl import GARLLearner
from .ttd import TTDLearner

__all__ = ["Learner", "TTDLearner", "GARLLearner", "DQNLearner", "LEARNER_CLASSES", "learner_class"]

LEARNER_CLASSES: dict[str, type[Learner]] = {cls.name: cls for cls in (TTDLearner, GARLLearner, DQNLearner)}
"""The loop of each registered learner (:data:`torch_garl.config.LEARNERS`), by its ``name``: the two
tables hold the same names (``tests/test_registry.py``)."""


def learner_class(cfg: RunConfig | str) -> type[Learner]:
    """The loop of the learner a config (or a name) names: ``learner_class(cfg)(cfg)`` builds it."""
    name = cfg if isinstance(cfg, str) else cfg.learner
    return LEARNER_CLASSES[learner_info(name).name]
