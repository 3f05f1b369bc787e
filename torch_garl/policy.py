"""Policies as TensorDict modules: each reads observations and writes ``action`` (an index into A*)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from .controllers import nearest_action

__all__ = ["RandomPolicy", "ConstantPolicy", "ControllerPolicy"]


class RandomPolicy(TensorDictModuleBase):
    """Uniform actions over ``n_actions``, drawn from a private generator (reproducible)."""

    in_keys = ["sonar"]
    out_keys = ["action"]

    def __init__(self, n_actions: int, seed: int = 0):
        super().__init__()
        self.n_actions = n_actions
        self.generator = torch.Generator().manual_seed(seed)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set("action", torch.randint(self.n_actions, td.batch_size, generator=self.generator))
        return td


class ConstantPolicy(TensorDictModuleBase):
    """Always the same action (e.g. ``straight``: the index of 0 rad/s)."""

    in_keys = ["sonar"]
    out_keys = ["action"]

    def __init__(self, action: int):
        super().__init__()
        self.action = int(action)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set("action", torch.full(td.batch_size, self.action, dtype=torch.int64))
        return td


class ControllerPolicy(TensorDictModuleBase):
    """A sonar -> angular velocity controller, snapped to the nearest action of A.

    With ``perturb`` > 0, each step takes a uniformly random action with that probability (used to
    spread sonar datasets around the controller's path).
    """

    in_keys = ["sonar"]
    out_keys = ["action"]

    def __init__(self, controller: nn.Module, action_values: torch.Tensor, perturb: float = 0.0, seed: int = 0):
        super().__init__()
        self.controller = controller
        self.register_buffer("action_values", torch.as_tensor(action_values, dtype=torch.float32))
        self.perturb = float(perturb)
        self.generator = torch.Generator().manual_seed(seed)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        action = nearest_action(self.controller(td.get("sonar")), self.action_values)
        if self.perturb > 0:
            shape = action.shape
            flip = torch.rand(shape, generator=self.generator) < self.perturb
            rand = torch.randint(len(self.action_values), shape, generator=self.generator)
            action = torch.where(flip, rand, action)
        td.set("action", action)
        return td
