"""Policies as TensorDict modules: each reads observations and writes ``action`` (an index into A*)."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from ..errors import ConfigError
from .controllers import nearest_action

__all__ = ["RandomPolicy", "ConstantPolicy", "ControllerPolicy", "ActionTablePolicy", "GreedyPolicy", "BoltzmannPolicy",
           "PopulationPolicy", "boltzmann_probabilities", "boltzmann_draw", "boltzmann_inverse_cdf", "CDF_BOUND"]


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

    With ``perturb`` > 0, each robot starts, with that probability at each step, a burst of
    ``burst`` = (shortest, longest) steps of one random action (used to spread sonar datasets around
    the controller's path: the robot leaves its line and comes back). ``burst=(1, 1)`` gives single
    random steps. With ``label_key``, the controller's own action is written there too, at every
    step, bursts included (what the controller would have done: the label a clone learns from).
    """

    in_keys = ["sonar"]
    out_keys = ["action"]

    def __init__(self, controller: nn.Module, action_values: torch.Tensor, perturb: float = 0.0,
                 burst: tuple[int, int] = (1, 1), seed: int = 0, label_key: str | None = None):
        super().__init__()
        self.controller = controller
        self.label_key = label_key
        if label_key is not None:
            self.out_keys = ["action", label_key]
        self.register_buffer("action_values", torch.as_tensor(action_values, dtype=torch.float32))
        if not 0.0 <= perturb <= 1.0:  # NaN fails too
            raise ConfigError(f"perturb: expected a probability in [0, 1], found {perturb}")
        self.perturb = float(perturb)
        self.burst = (int(burst[0]), int(burst[1]))
        self.generator = torch.Generator().manual_seed(seed)
        self._left: torch.Tensor | None = None
        self._random: torch.Tensor | None = None

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        action = nearest_action(self.controller(td.get("sonar")), self.action_values)
        if self.label_key is not None:
            td.set(self.label_key, action)
        if self.perturb > 0:
            shape, g = action.shape, self.generator
            if self._left is None or self._left.shape != shape:
                self._left = torch.zeros(shape, dtype=torch.long)
                self._random = torch.zeros(shape, dtype=torch.long)
            start = (self._left == 0) & (torch.rand(shape, generator=g) < self.perturb)
            length = torch.randint(self.burst[0], self.burst[1] + 1, shape, generator=g)
            self._left = torch.where(start, length, self._left)
            self._random = torch.where(start, torch.randint(len(self.action_values), shape, generator=g), self._random)
            action = torch.where(self._left > 0, self._random, action)
            self._left = (self._left - 1).clamp(min=0)
        td.set("action", action)
        return td


class ActionTablePolicy(TensorDictModuleBase):
    """A fixed policy: action = table[state] (e.g. the greedy table of a finished run)."""

    in_keys = ["state"]
    out_keys = ["action"]

    def __init__(self, table: torch.Tensor):
        super().__init__()
        self.register_buffer("table", torch.as_tensor(table, dtype=torch.long))

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set("action", self.table[td.get("state")])
        return td


class GreedyPolicy(TensorDictModuleBase):
    """π*(s) = argmax_a Q(s, a) (paper Eq. 1), reading ``state`` [*B] and a Q-table [S, |A*|]."""

    in_keys = ["state"]
    out_keys = ["action"]

    def __init__(self, q: torch.Tensor):
        super().__init__()
        self.q = q  # shared with the loss: the policy follows every update

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set("action", self.q.detach()[td.get("state")].argmax(-1))
        return td


def boltzmann_probabilities(q_row: torch.Tensor, temperature: torch.Tensor) -> torch.Tensor:
    """Prob(s, a) = exp(Q(s, a)/T(s)) / Σ_b exp(Q(s, b)/T(s)) (paper Eq. 4); q_row [..., A], T [...]."""
    return torch.softmax(q_row / temperature[..., None], dim=-1)


def boltzmann_inverse_cdf(p: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Actions [...] drawn from probabilities ``p`` [..., A] by uniform draws ``u`` [..., 1]: the first
    action whose cumulative probability reaches u (torch's float32 path, the reference)."""
    return (p.cumsum(-1) < u).sum(-1).clamp(max=p.shape[-1] - 1)


CDF_BOUND = 1e-5
"""How far torch's float32 cumulative Boltzmann probabilities may lie from the exact ones, at most:
Q/T is the same float32 quotient in both, and softmax and cumsum over A ≤ 30 actions round by a few
dozen float32 units (2⁻²⁴ ≈ 6·10⁻⁸) each; this leaves a margin of several times that."""


def boltzmann_draw(q_rows: np.ndarray, temperature: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The inverse-CDF draw of :func:`boltzmann_probabilities` in float64 NumPy: actions [N] for Q rows
    [N, A] and temperatures [N] (float32, as the tensors hold them) and uniform draws u [N]; and [N]
    bool, whether each is sure to be torch's: u lies farther than :data:`CDF_BOUND` from every
    cumulative probability, so float32 rounding cannot put it on the other side of one."""
    z = q_rows / temperature[:, None]  # float32, the quotient torch takes
    e = np.exp(z.astype(np.float64) - z.max(1, keepdims=True))
    cdf = np.cumsum(e, 1) / e.sum(1, keepdims=True)
    action = np.minimum((cdf < u[:, None]).sum(1), q_rows.shape[1] - 1)
    return action, (np.abs(cdf - u[:, None]) > CDF_BOUND).all(1)


class BoltzmannPolicy(TensorDictModuleBase):
    """Boltzmann exploration with a temperature per state (paper Eq. 4, protocol §5).

    Each call samples an action from :func:`boltzmann_probabilities` and then cools every visited
    state: T(s) ← max(decay · T(s), floor). Temperatures [S] are a buffer (saved in checkpoints);
    sampling uses a private generator. The draw is taken in float64 NumPy (:func:`boltzmann_draw`),
    and again through torch's softmax wherever the two could differ, so the actions are torch's.
    """

    in_keys = ["state"]
    out_keys = ["action"]

    def __init__(self, q: torch.Tensor, t0: float = 1.0, decay: float = 0.999, floor: float = 0.01, seed: int = 0):
        super().__init__()
        self.q = q
        self.decay, self.floor = float(decay), float(floor)
        self.register_buffer("temperature", torch.full((q.shape[0],), float(t0)))
        self.generator = torch.Generator().manual_seed(seed)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        s = td.get("state")
        u = torch.rand((*s.shape, 1), generator=self.generator)  # inverse-CDF sampling
        rows, temperature = s.numpy().reshape(-1), self.temperature.numpy()
        t = temperature[rows]  # [N] float32, a copy
        action, sure = boltzmann_draw(self.q.detach().numpy()[rows], t, u.numpy().reshape(-1))
        if sure.all():
            action = torch.from_numpy(action).reshape(s.shape)
        else:  # u at a float32 rounding's distance from a cumulative probability: torch's softmax decides
            action = boltzmann_inverse_cdf(boltzmann_probabilities(self.q.detach()[s], self.temperature[s]), u)
        temperature[rows] = np.maximum(t * np.float32(self.decay), np.float32(self.floor))  # as torch.clamp(t * decay, min=floor)
        td.set("action", action)
        return td


class PopulationPolicy(TensorDictModuleBase):
    """Robot i of a batched env follows chromosome i: action = population[i, state_i].

    ``population`` is a long tensor [P, S] (one action of A* per state); the env's batch is [P].
    """

    in_keys = ["state"]
    out_keys = ["action"]

    def __init__(self, population: torch.Tensor):
        super().__init__()
        self.population = population

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        s = td.get("state")
        td.set("action", self.population[torch.arange(len(self.population)), s])
        return td
