"""The DQN baseline's old import path: it lives in :mod:`torch_garl.learners.dqn`."""

from .learners.dqn import (DQN_POLICY_FORMAT, DQN_POLICY_VERSION, DQNGreedyPolicy, DQNLearner, SonarQNet,
                           load_dqn_policy, read_dqn_policy_file)

__all__ = ["DQNLearner", "SonarQNet", "DQNGreedyPolicy", "load_dqn_policy", "read_dqn_policy_file",
           "DQN_POLICY_FORMAT", "DQN_POLICY_VERSION"]
