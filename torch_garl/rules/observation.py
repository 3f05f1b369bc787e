"""The env's observation of one step as a TensorDict: its tensors are views into two blocks, one of
float32 and one of flags, each made once a step and filled in place from the simulator's arrays."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

__all__ = ["ObservationBlocks", "FLOAT_KEYS", "FLAG_KEYS"]

FLOAT_KEYS = ("sonar", "pose", "d_right", "d_front", "restart_pose", "omega", "reward")
"""The float32 entries, in block order (widths: sonar count, 3, 1, 1, 3, 1, 1)."""
FLAG_KEYS = ("bumper", "failure", "terminated", "truncated", "done")
"""The bool entries [*B, 1], in block order."""
OBSERVATION_ORDER = ("sonar", "pose", "d_right", "d_front", "restart_pose", "omega", "bumper", "failure", "reward",
                     "done", "terminated", "truncated")
"""The order of the TensorDict's keys (``reward`` only after a step)."""


class ObservationBlocks:
    """Writes the observations of B robots (``batch_size`` () or (B,)) into fresh blocks: float32
    [*B, 16 + 10] and bool [*B, 5]; each entry is a view of its columns. A new pair each call, so a
    TensorDict handed out earlier (a rollout keeps them) is never written again."""

    def __init__(self, batch_size: torch.Size, sonars: int, device: torch.device):
        self.batch_size, self.device = batch_size, device
        self.n = int(batch_size.numel()) if len(batch_size) else 1
        self.widths = [sonars, 3, 1, 1, 3, 1, 1]
        self.edges = np.cumsum([0] + self.widths)
        self.width = int(self.edges[-1])
        self.ones = [1] * len(FLAG_KEYS)

    def write(self, sonar: np.ndarray, pose: np.ndarray, d_right: np.ndarray, d_front: np.ndarray,
              restart_pose: np.ndarray, omega: np.ndarray, bumper: np.ndarray, failure: np.ndarray,
              reward: np.ndarray | None = None, truncated: np.ndarray | None = None) -> TensorDict:
        """The step's TensorDict from arrays with B rows (sonar [B, 16], pose [B, 3], d_right, d_front
        [B] in m, restart_pose [B, 3], omega [B] rad/s, bumper, failure [B] bool; reward [B] and
        truncated [B] bool after a step, None after a reset, which gives no reward and all flags but
        the bumper's and the failure's false). ``terminated`` is ``failure``; ``done`` is either flag."""
        floats = torch.empty((*self.batch_size, self.width), dtype=torch.float32)
        flags = torch.zeros((*self.batch_size, len(FLAG_KEYS)), dtype=torch.bool)
        f, b, e = floats.numpy().reshape(self.n, self.width), flags.numpy().reshape(self.n, len(FLAG_KEYS)), self.edges
        for k, column in enumerate((sonar, pose, d_right, d_front, restart_pose, omega)):
            f[:, e[k]:e[k + 1]] = column.reshape(self.n, -1)
        f[:, e[6]] = 0.0 if reward is None else reward
        b[:, 0], b[:, 1] = bumper, failure
        if reward is not None:
            b[:, 2] = failure
            b[:, 3] = truncated
            np.logical_or(failure, truncated, out=b[:, 4])
        value = dict(zip(FLOAT_KEYS, floats.split_with_sizes(self.widths, -1)))
        value.update(zip(FLAG_KEYS, flags.split_with_sizes(self.ones, -1)))
        keys = OBSERVATION_ORDER if reward is not None else OBSERVATION_ORDER[:8] + OBSERVATION_ORDER[9:]
        return TensorDict({k: value[k] for k in keys}, batch_size=self.batch_size, device=self.device)
