"""Kohonen maps as torch modules: ``KohonenMap``, the paper's ``TwoLayerSOM`` (220 states), and the
TorchRL transform ``SonarToState`` that adds the RL state to an env's observation.

The SOM arithmetic is a set of pure functions on tensors (:func:`winners`, :func:`neighbourhood`,
:func:`som_step`, :func:`quantisation_error`, :func:`topographic_error`) that the modules wrap.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import Categorical, Composite
from torchrl.envs import Transform

from ..assets import SHIPPED_SOMS, shipped_som_path, som_path
from ..config import check_seed, from_dict
from ..errors import CheckpointError, ConfigError, DatasetError, load_fault, warnings_unless_it_fails
from ..rules.controllers import RIGHT_AND_FRONT, echo_constants, echo_core
from ..sim.nomad import ACTIONS_DEG, FRONT_SONARS, SONAR_MOUNT_RADIUS, SONARS
from .nearest import FeatureUnits, NearestUnits

__all__ = [
    "SomConfig",
    "FEATURES",
    "MEMORY",
    "memory_slot",
    "mapper_states",
    "derived_features",
    "feature_core",
    "feature_units",
    "check_env_match",
    "state_neighbourhood",
    "KohonenMap",
    "TwoLayerSOM",
    "SonarToState",
    "winners",
    "neighbourhood",
    "som_step",
    "quantisation_error",
    "topographic_error",
    "save_som",
    "load_som",
    "som_from_state",
    "default_som_path",
    "SHIPPED_SOMS",
]

SOM_FORMAT = "torch_garl.som"
SOM_VERSION = 1


# ----------------------------------------------------------------------------------------- maths


def grid_coordinates(rows: int, cols: int) -> torch.Tensor:
    """[rows·cols, 2] (row, col) of each unit, row-major."""
    r, c = torch.meshgrid(torch.arange(rows), torch.arange(cols), indexing="ij")
    return torch.stack([r.reshape(-1), c.reshape(-1)], -1).float()


def winners(x: torch.Tensor, weight: torch.Tensor, k: int = 1) -> torch.Tensor:
    """Best-matching units of x [N, D] among weight [U, D]: [N] (k = 1) or [N, k], nearest first.

    Ranks |w|² − 2 x·w, which orders the units as the distance |x − w| does (|x|² is the same for
    every unit): one matrix product, fast for one sample and for a million.
    """
    d = torch.addmm((weight * weight).sum(-1)[None, :], x, weight.T, alpha=-2.0)
    if k == 1:
        return d.argmin(-1)
    return d.topk(k, dim=-1, largest=False).indices


def neighbourhood(grid: torch.Tensor, bmu: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian neighbourhood h [N, U] = exp(-|g_u - g_bmu|² / 2σ²) on the grid [U, 2]."""
    d2 = ((grid[bmu][:, None, :] - grid[None, :, :]) ** 2).sum(-1)
    return torch.exp(-d2 / (2.0 * sigma * sigma))


def som_step(weight: torch.Tensor, grid: torch.Tensor, x: torch.Tensor, lr: float, sigma: float) -> torch.Tensor:
    """One mini-batch Kohonen update; returns the new weight [U, D].

    w_u ← w_u + lr · Σ_n h_nu (x_n − w_u) / Σ_n h_nu, with h the neighbourhood of each sample's winner:
    each unit moves a fraction lr towards the neighbourhood-weighted mean of the batch.
    """
    h = neighbourhood(grid, winners(x, weight), sigma)  # [N, U]
    mass = h.sum(0)  # [U]
    target = (h.T @ x) / mass.clamp_min(1e-12)[:, None]
    step = lr * (mass / (mass + 1e-3))[:, None]  # units with ~no neighbourhood mass stay put
    return weight + step * (target - weight)


def quantisation_error(x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Mean distance from each sample [N, D] to its best-matching unit."""
    return torch.cdist(x, weight).min(-1).values.mean()


def topographic_error(x: torch.Tensor, weight: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """Fraction of samples whose two best-matching units are not grid neighbours (8-neighbourhood)."""
    top2 = winners(x, weight, k=2)
    gap = (grid[top2[:, 0]] - grid[top2[:, 1]]).abs().amax(-1)
    return (gap > 1.0).float().mean()


# ----------------------------------------------------------------------------------------- modules


class KohonenMap(nn.Module):
    """A rows × cols self-organising map over D-dimensional inputs.

    Holds ``weight`` [U, D] (a parameter), the unit grid [U, 2] and, after :meth:`fit`, the training
    hit counts [U]. ``forward(x [..., D]) -> winner [...]`` (long).

    Random draws (the initial weights, the shuffling in :meth:`fit`) come from ``generator`` where
    one is passed, else from the map's own private generator seeded with ``seed``, never from torch's
    global RNG: ``KohonenMap(r, c, d, seed=s).fit(x)`` repeats exactly.
    """

    def __init__(self, rows: int, cols: int, dim: int, generator: torch.Generator | None = None, seed: int = 0):
        super().__init__()
        if rows < 1 or cols < 1 or dim < 1:
            raise ConfigError(f"KohonenMap: rows, cols and dim must be >= 1, found {rows}, {cols}, {dim}")
        self.rows, self.cols, self.dim = rows, cols, dim
        self.seed = int(seed)
        self._rng = torch.Generator().manual_seed(self.seed)
        g = generator if generator is not None else self._rng
        self.weight = nn.Parameter(torch.rand(rows * cols, dim, generator=g), requires_grad=False)
        self.register_buffer("grid", grid_coordinates(rows, cols))
        self.register_buffer("hits", torch.zeros(rows * cols, dtype=torch.long))

    @property
    def units(self) -> int:
        return self.rows * self.cols

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-1]
        return winners(x.reshape(-1, self.dim), self.weight).reshape(lead)

    def fit(self, x: torch.Tensor, epochs: int = 10, batch_size: int = 256, lr: tuple[float, float] = (0.5, 0.01),
            sigma: tuple[float, float] | None = None, generator: torch.Generator | None = None,
            progress: Callable[[int], None] | None = None) -> "KohonenMap":
        """Train on x [N, D]: ``epochs`` passes in shuffled mini-batches, the learning rate and the
        neighbourhood radius decaying exponentially from their first to their second value.
        ``progress(n)`` is called after each batch with the number of samples it held. The shuffling
        draws from ``generator``, or from the map's private generator when none is passed."""
        if generator is None:
            generator = self._rng
        x = x.reshape(-1, self.dim).float()
        n = x.shape[0]
        if n == 0:
            raise ConfigError("KohonenMap.fit: no training samples")
        if sigma is None:
            sigma = (max(self.rows, self.cols) / 2.0, 0.3)
        batches = math.ceil(n / batch_size)
        total = max(1, epochs * batches - 1)
        w = self.weight.data
        k = 0
        for _ in range(epochs):
            order = torch.randperm(n, generator=generator)
            for b in range(batches):
                frac = k / total
                lr_k = lr[0] * (lr[1] / lr[0]) ** frac
                sigma_k = sigma[0] * (sigma[1] / sigma[0]) ** frac
                batch = x[order[b * batch_size:(b + 1) * batch_size]]
                w = som_step(w, self.grid, batch, lr_k, sigma_k)
                k += 1
                if progress is not None:
                    progress(len(batch))
        self.weight.data.copy_(w)
        self.hits.copy_(torch.bincount(self(x), minlength=self.units))
        return self

    def quantisation_error(self, x: torch.Tensor) -> float:
        return float(quantisation_error(x.reshape(-1, self.dim).float(), self.weight))

    def topographic_error(self, x: torch.Tensor) -> float:
        return float(topographic_error(x.reshape(-1, self.dim).float(), self.weight, self.grid))

    def normalised_coordinates(self, unit: torch.Tensor) -> torch.Tensor:
        """Grid position of units [...] scaled to [0, 1]² : [..., 2]."""
        scale = torch.tensor([max(self.rows - 1, 1), max(self.cols - 1, 1)], dtype=torch.float32)
        return self.grid[unit] / scale

    def u_matrix(self) -> torch.Tensor:
        """[rows, cols] mean weight distance from each unit to its 4-neighbours."""
        w = self.weight.detach().reshape(self.rows, self.cols, self.dim)
        total = torch.zeros(self.rows, self.cols)
        count = torch.zeros(self.rows, self.cols)
        for dr, dc in ((0, 1), (1, 0)):
            d = (w[dr:, dc:] - w[: self.rows - dr, : self.cols - dc]).norm(dim=-1)
            total[dr:, dc:] += d
            count[dr:, dc:] += 1
            total[: self.rows - dr, : self.cols - dc] += d
            count[: self.rows - dr, : self.cols - dc] += 1
        return total / count.clamp_min(1)


FEATURES = ("right_distance", "right_direction", "front_distance")
"""Derived inputs a state mapper may take beside the raw readings (``SomConfig.features``; ours), each
scaled to [0, 1]: what a right-wall follower steers by (:func:`~torch_garl.rules.controllers.nearest_echo`,
the proof's controller's own perception).

| name | what | scaled from |
|---|---|---|
| ``right_distance`` | reading of the nearest echo of sonars 9 .. 15, 0 (the wall to follow) | [clip_min, clip_max] m |
| ``right_direction`` | its direction in the robot frame (walls ahead counted 0.3 m nearer, as the controller does) | [-180, +22.5] deg |
| ``front_distance`` | min(sonar 15, 0, 1): the wall ahead | [clip_min, clip_max] m |
"""
DIRECTION_RANGE = (-math.pi, math.radians(22.5))  # rad: where the nearest right-hand echo can lie
MEMORY = {"none": 1, "turn": 3, "action": len(ACTIONS_DEG)}
"""The memory a state mapper may keep in its state (``SomConfig.memory``; ours), by its number of
slots: the state is ``slot * units + unit``, ``unit`` the state map's winner and ``slot`` the last
commanded angular velocity ω (the env's ``omega`` observation, 0 after a reset), which the sonar alone
cannot tell: ``turn``, its sign (right, straight, left: three slots); ``action``, the nearest of the
default actions (:data:`~torch_garl.sim.nomad.ACTIONS_DEG`, nine slots). With ``none`` the state is the
winner, as in the paper."""
TABLE_LIMIT = 1 << 21  # entries: above this many layer-1 winner combinations layer 2 is searched, not tabulated


@dataclass
class SomConfig:
    """The Kohonen state mapper (protocol §2) and its training: the paper's two layers by default."""

    front_sonars: list[int] = field(default_factory=lambda: [14, 15, 0, 1, 2])  # -45 ... +45 deg ([]: no front map)
    right_sonars: list[int] = field(default_factory=lambda: [10, 11, 12, 13])  # -135 ... -67.5 deg ([]: no right map)
    features: list[str] = field(default_factory=list)  # derived inputs, a map of their own (ours): right_distance, right_direction, front_distance
    layers: int = 2  # 2: a layer-1 map per input group, layer 2 over their winners (paper); 1: one map over all inputs (ours)
    clip_min: float = 0.15  # m, readings are clipped to [clip_min, clip_max] and scaled to [0, 1]
    clip_max: float = 2.0  # m, the top of the clip range
    layer1_rows: int = 8  # each layer-1 map (front, right, features) is rows x cols
    layer1_cols: int = 8  # ... by cols
    layer2_rows: int = 20  # layer 2: rows x cols = the number of RL states (220); with layers: 1 the only map
    layer2_cols: int = 11  # ... by cols
    epochs: int = 10  # passes over the data, per map
    batch_size: int = 256  # readings per Kohonen update
    lr_start: float = 0.5  # learning rate at the start, decaying exponentially to lr_end
    lr_end: float = 0.01  # learning rate at the end
    sigma_start: float = 0.0  # neighbourhood radius at the start, in grid units (0: half the grid's longer side)
    sigma_end: float = 0.3  # neighbourhood radius at the end, in grid units
    seed: int = 0  # seeds the initial weights and the shuffling
    memory: str = "none"  # the last commanded turn in the state (ours): none, turn (3 slots) or action (9 slots)

    def __post_init__(self) -> None:
        for name in ("front_sonars", "right_sonars"):
            idx = getattr(self, name)
            if any(isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < SONARS for i in idx):
                raise ConfigError(f"som.{name}: expected sonar indices in 0..{SONARS - 1}, found {idx}")
            if len(set(idx)) != len(idx):
                raise ConfigError(f"som.{name}: a sonar is listed twice in {idx}")
        unknown = [f for f in self.features if f not in FEATURES]
        if unknown or len(set(self.features)) != len(self.features):
            raise ConfigError(f"som.features: expected distinct names among {', '.join(FEATURES)}, found {self.features}")
        if not (self.front_sonars or self.right_sonars or self.features):
            raise ConfigError("som: no inputs (front_sonars, right_sonars and features are all empty)")
        if self.memory not in MEMORY:
            raise ConfigError(f"som.memory: expected one of {', '.join(MEMORY)}, found {self.memory!r}")
        if self.layers not in (1, 2):
            raise ConfigError(f"som.layers: expected 1 or 2, found {self.layers}")
        if not 0 <= self.clip_min < self.clip_max:
            raise ConfigError(f"som.clip_min/clip_max: expected 0 <= min < max, found {self.clip_min}, {self.clip_max}")
        for name in ("layer1_rows", "layer1_cols", "layer2_rows", "layer2_cols", "epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"som.{name}: expected an integer >= 1, found {getattr(self, name)}")
        if not (self.lr_start > 0 and self.lr_end > 0 and self.sigma_end > 0 and self.sigma_start >= 0):
            raise ConfigError("som: learning rates and sigma_end must be > 0, sigma_start >= 0")
        check_seed(self.seed, "som.seed")

    @property
    def groups(self) -> list[str]:
        """The input groups in use, in map order: ``front``, ``right``, ``features``."""
        return [g for g, inputs in (("front", self.front_sonars), ("right", self.right_sonars),
                                    ("features", self.features)) if inputs]


_ACTION_OMEGA = torch.tensor([math.radians(a) for a in ACTIONS_DEG])
_TURN_EPS = math.radians(min(abs(a) for a in ACTIONS_DEG if a) / 2)  # rad/s: below it, straight on


def memory_slot(omega: torch.Tensor, memory: str) -> torch.Tensor:
    """The memory slot [...] (long) of the last commanded angular velocity ``omega`` [...] or [..., 1]
    (rad/s, CCW positive) under ``memory`` (:data:`MEMORY`): ``turn`` 0 right, 1 straight, 2 left;
    ``action`` the index of the nearest default action; ``none`` 0."""
    if omega.dim() and omega.shape[-1] == 1:
        omega = omega[..., 0]
    omega = omega.float()
    if memory == "turn":
        return (omega > -_TURN_EPS).long() + (omega > _TURN_EPS).long()
    if memory == "action":
        return (omega[..., None] - _ACTION_OMEGA).abs().argmin(-1)
    return torch.zeros(omega.shape, dtype=torch.long)


_FRONT_INDEX = torch.tensor(FRONT_SONARS)
_SCRIPTED: dict = {}  # function -> its TorchScript copy, made on first use


def derived_features(sonar: torch.Tensor, names, clip: tuple[float, float]) -> torch.Tensor:
    """The derived inputs ``names`` (see :data:`FEATURES`) of sonar [..., 16] (m), each in [0, 1]: [..., len(names)].
    ``clip`` is (low, high) in m, as floats or 0-d tensors (a mapper passes its ``clip`` buffer's, so that
    ``torch.export`` traces them as tensors rather than reading their values). Only the features asked
    for are computed. With tensors on the CPU, outside torch.export or torch.compile (a mapper's per-step
    path), :func:`feature_core` runs as a TorchScript copy: the same kernels on the same tensors, so the
    same values, at less cost a call (``benchmarks/feature_cost.py``)."""
    args = _feature_args(sonar, names, clip)
    return _maybe_scripted(feature_core, args)(*args)


def _feature_args(sonar: torch.Tensor, names, clip) -> tuple:
    """:func:`feature_core`'s arguments for :func:`derived_features`'s."""
    lo, hi = clip
    which = [_feature_code(n) for n in names]
    sonar = sonar.float()
    angle, ahead, index, neighbours = echo_constants(sonar.shape[-1], sonar.dtype, sonar.device, RIGHT_AND_FRONT,
                                                      0.3, 22.5)  # nearest_echo's defaults
    return (sonar, lo, hi, which, angle, ahead, index, neighbours, _FRONT_INDEX.to(sonar.device),
            SONAR_MOUNT_RADIUS, 2 * math.pi / sonar.shape[-1], DIRECTION_RANGE[0], DIRECTION_RANGE[1])


def _maybe_scripted(fn, args: tuple):
    """``fn``'s TorchScript copy for ``args`` (:func:`_feature_args`' and more) where it gives ``fn``'s
    values: 0-d tensor clip, on the CPU, outside torch.export and torch.compile; else (or where
    TorchScript cannot compile it) ``fn`` itself."""
    sonar, lo, hi = args[:3]
    if not (isinstance(lo, torch.Tensor) and isinstance(hi, torch.Tensor) and sonar.device.type == "cpu"
            and not torch.compiler.is_compiling() and not torch.compiler.is_exporting()):
        return fn
    scripted = _SCRIPTED.get(fn)
    if scripted is None:
        try:
            with warnings.catch_warnings():  # torch 2.13 deprecates torch.jit.script (it still runs)
                warnings.simplefilter("ignore")
                scripted = torch.jit.script(fn)
        except Exception:  # no TorchScript here (e.g. no source to compile): eager mode, the same values
            scripted = fn
        _SCRIPTED[fn] = scripted
    return scripted


def _feature_code(name: str) -> int:
    if name not in FEATURES:
        raise ValueError(f"derived feature {name!r}: expected one of {', '.join(FEATURES)}")
    return FEATURES.index(name)


def feature_core(sonar: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, which: list[int], angle: torch.Tensor,
                 ahead: torch.Tensor, index: torch.Tensor, neighbours: torch.Tensor, front: torch.Tensor,
                 mount_radius: float, step: float, direction_lo: float, direction_hi: float) -> torch.Tensor:
    """:func:`derived_features` on float32 sonar and its constants, ``which`` the features' indices in
    :data:`FEATURES`; TorchScript compiles it."""
    direction, rho = sonar, sonar  # replaced below where a right_* feature is asked for
    if 0 in which or 1 in which:
        direction, rho = echo_core(sonar, angle, ahead, index, neighbours, mount_radius, step)
    values: list[torch.Tensor] = []
    for k in which:
        if k == 0:  # right_distance
            values.append(((rho - mount_radius).clamp(lo, hi) - lo) / (hi - lo))
        elif k == 1:  # right_direction
            values.append(((direction - direction_lo) / (direction_hi - direction_lo)).clamp(0.0, 1.0))
        else:  # front_distance
            values.append((sonar.index_select(-1, front).amin(-1).clamp(lo, hi) - lo) / (hi - lo))
    return torch.stack(values, -1)


def feature_units(sonar: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, which: list[int], angle: torch.Tensor,
                  ahead: torch.Tensor, index: torch.Tensor, neighbours: torch.Tensor, front: torch.Tensor,
                  mount_radius: float, step: float, direction_lo: float, direction_hi: float,
                  weight: torch.Tensor) -> torch.Tensor:
    """The winners [...] among ``weight`` [U, D] of :func:`feature_core`'s features: what a one-layer mapper
    over features alone computes (``TwoLayerSOM.state_direct``: its one group's inputs, the map's
    winners), as one function TorchScript compiles."""
    x = feature_core(sonar, lo, hi, which, angle, ahead, index, neighbours, front, mount_radius, step,
                     direction_lo, direction_hi)
    lead = x.shape[:-1]
    return winners(x.reshape(-1, x.shape[-1]), weight).reshape(lead)


_RING_FEATURES = ("right_distance", "right_direction")  # computed from echo points: they assume SONAR_MOUNT_RADIUS


def check_env_match(config: SomConfig, env) -> None:
    """Refuse an env config ``env`` (an :class:`~torch_garl.config.EnvConfig`) that a mapper of ``config``
    would misread: the derived features ``right_distance`` and ``right_direction`` place the echoes on the
    default sonar ring (:data:`~torch_garl.sim.nomad.SONAR_MOUNT_RADIUS`), and ``memory: action`` keeps the
    slots of the default actions (:data:`~torch_garl.sim.nomad.ACTIONS_DEG`), ``memory: turn`` tells
    straight on from a turn by half the smallest of them. Raises :class:`~torch_garl.errors.ConfigError`."""
    ring = [f for f in config.features if f in _RING_FEATURES]
    if ring and env.sonar_mount_radius != SONAR_MOUNT_RADIUS:
        raise ConfigError(f"env.sonar_mount_radius: the mapper's features ({', '.join(ring)}, som.features) expect "
                          f"the default sonar ring, {SONAR_MOUNT_RADIUS} m; found {env.sonar_mount_radius}")
    actions = tuple(float(a) for a in env.actions_deg)
    if config.memory == "action" and actions != ACTIONS_DEG:
        raise ConfigError(f"env.actions_deg: a mapper with som.memory: action keeps one slot per default action, "
                          f"expected {list(ACTIONS_DEG)}; found {list(env.actions_deg)}")
    if config.memory == "turn" and any(0 < abs(math.radians(a)) <= _TURN_EPS for a in actions):
        raise ConfigError(f"env.actions_deg: a mapper with som.memory: turn counts |omega| <= "
                          f"{math.degrees(_TURN_EPS):g} deg/s as straight on, expected no smaller non-zero action; "
                          f"found {list(env.actions_deg)}")


class TwoLayerSOM(nn.Module):
    """The state mapper: input groups → one layer-1 Kohonen map each → a layer-2 map whose winner is
    the RL state (the paper's mapper with the default config: front and right sonar groups, 220 states).

    ``forward(sonar [..., 16] metres) -> state [...] (long, 0 .. n_states - 1)``. Layer 2 sees the
    concatenated normalised grid coordinates of the layer-1 winners (protocol §2). The groups are the
    front sonars, the right sonars and the derived ``features`` (:data:`FEATURES`), each present when
    its config list is not empty. With ``layers: 1`` there is no layer 1: the state map ``layer2``
    takes every group's inputs side by side. A lookup table of layer 2 over every combination of
    layer-1 winners (derived from the weights, rebuilt by :meth:`refresh`) makes the mapping small
    nearest-unit searches and a gather, while the combinations number at most :data:`TABLE_LIMIT`.

    With ``memory`` (:data:`MEMORY`) the state also holds the last commanded turn:
    ``forward(sonar, omega)`` with the env's ``omega`` [..., 1] gives ``slot * units + unit`` of
    ``n_states = units * slots`` states; :meth:`unit` is the state map's winner alone. :meth:`fit`
    trains the maps on readings [N, 16]; :func:`save_som` and :func:`load_som` write and read it.

    Args:
        config (SomConfig, optional): the groups, map sizes, clip range, memory and training schedule;
            its ``seed`` draws the initial weights. Defaults to ``SomConfig()`` (the paper's mapper).

    Examples:
        >>> import torch
        >>> from torch_garl.perception.som import SomConfig, TwoLayerSOM
        >>> sonar = 0.15 + 2.0 * torch.rand(500, 16, generator=torch.Generator().manual_seed(0))  # metres
        >>> som = TwoLayerSOM(SomConfig(epochs=1, seed=0)).fit(sonar)
        >>> states = som(sonar[:4])
        >>> states.shape, states.dtype, som.n_states
        (torch.Size([4]), torch.int64, 220)
        >>> bool(((states >= 0) & (states < som.n_states)).all())
        True
    """

    def __init__(self, config: SomConfig | None = None):
        super().__init__()
        self.config = cfg = config if config is not None else SomConfig()
        g = torch.Generator().manual_seed(cfg.seed)
        dims = {"front": len(cfg.front_sonars), "right": len(cfg.right_sonars), "features": len(cfg.features)}
        self.groups = cfg.groups
        maps = {}
        if cfg.layers == 2:  # drawn in group order, then layer 2: the paper's mapper draws front, right, layer 2
            maps = {name: KohonenMap(cfg.layer1_rows, cfg.layer1_cols, dims[name], generator=g) for name in self.groups}
        self.front = maps.get("front")
        self.right = maps.get("right")
        self.feature_map = maps.get("features")
        state_dim = 2 * len(self.groups) if cfg.layers == 2 else sum(dims[n] for n in self.groups)
        self.layer2 = KohonenMap(cfg.layer2_rows, cfg.layer2_cols, state_dim, generator=g)
        self.register_buffer("front_index", torch.tensor(cfg.front_sonars, dtype=torch.long))
        self.register_buffer("right_index", torch.tensor(cfg.right_sonars, dtype=torch.long))
        self.register_buffer("clip", torch.tensor([cfg.clip_min, cfg.clip_max], dtype=torch.float32))
        combos = math.prod(m.units for m in self.layer1_maps) if cfg.layers == 2 else 0
        self.tabulated = 0 < combos <= TABLE_LIMIT
        self.register_buffer("table", torch.zeros(combos if self.tabulated else 0, dtype=torch.long))
        self._nearest: NearestUnits | FeatureUnits | None = None  # the per-step path (fast_unit), made on first use
        self.refresh()

    def _load_from_state_dict(self, *args, **kwargs) -> None:
        super()._load_from_state_dict(*args, **kwargs)
        self._nearest = None  # new weights: the per-step path is made again from them

    @property
    def units(self) -> int:
        """Units of the state map (layer 2): the states without memory."""
        return self.layer2.units

    @property
    def memory_slots(self) -> int:
        """Slots of the memory (:data:`MEMORY`): 1 without memory."""
        return MEMORY[self.config.memory]

    @property
    def n_states(self) -> int:
        """RL states: ``units * memory_slots``."""
        return self.layer2.units * self.memory_slots

    @property
    def layer1_maps(self) -> list[KohonenMap]:
        """The layer-1 maps, in group order (none with ``layers: 1``)."""
        return [m for m in (self.front, self.right, self.feature_map) if m is not None]

    @property
    def maps(self) -> list[tuple[str, KohonenMap]]:
        """(name, map) of every map, layer 1 first, the state map last (for plots and reports)."""
        named = [(f"{n} (layer 1)", m) for n, m in zip(self.groups, self.layer1_maps)]
        return named + [("states (layer 2)" if named else "states (one layer)", self.layer2)]

    @property
    def is_paper_layout(self) -> bool:
        """Two layers over a front and a right sonar map and nothing else (no memory): the mapper the policy file's
        fixed tensors (``front_weight``, ``state_table``, ...) describe."""
        return (self.config.layers == 2 and self.groups == ["front", "right"] and self.tabulated
                and self.config.memory == "none")

    @property
    def min_samples(self) -> int:
        """The fewest readings :meth:`fit` trains on: one per unit of the largest map (layer 2: one per state)."""
        return max(m.units for _, m in self.maps)

    def preprocess(self, sonar: torch.Tensor) -> list[torch.Tensor]:
        """Each group's inputs in [0, 1], in group order: readings clipped to [clip_min, clip_max] and
        scaled (front [..., F], right [..., R]), the derived features [..., len(features)]."""
        lo, hi = self.clip[0], self.clip[1]
        if "front" in self.groups or "right" in self.groups:  # the readings themselves: not for features alone
            x = (sonar.float().clamp(lo, hi) - lo) / (hi - lo)
        out = []
        for name in self.groups:  # the per-step path of every learner: nothing built beyond the inputs
            if name == "front":
                out.append(x[..., self.front_index])
            elif name == "right":
                out.append(x[..., self.right_index])
            else:
                out.append(derived_features(sonar, self.config.features, (lo, hi)))  # tensors: torch.export traces them
        return out

    def layer1(self, sonar: torch.Tensor) -> list[torch.Tensor]:
        """Winners of the layer-1 maps, each [...], in group order (front, right, features as present)."""
        return [m(x) for m, x in zip(self.layer1_maps, self.preprocess(sonar))]

    def layer2_input(self, *units: torch.Tensor) -> torch.Tensor:
        """[..., 2G] normalised grid coordinates of the G layer-1 winners (in group order)."""
        return torch.cat([m.normalised_coordinates(u) for m, u in zip(self.layer1_maps, units)], -1)

    def _table_index(self, units: list[torch.Tensor]) -> torch.Tensor:
        index = units[0]
        for m, u in zip(self.layer1_maps[1:], units[1:]):
            index = index * m.units + u
        return index

    @torch.no_grad()
    def refresh(self) -> None:
        """Rebuild the layer-2 lookup table (and the per-step path, :meth:`fast_unit`) from the current weights."""
        self._nearest = None
        if not self.tabulated:
            return
        grids = torch.meshgrid(*[torch.arange(m.units) for m in self.layer1_maps], indexing="ij")
        self.table.copy_(self.layer2(self.layer2_input(*[u.reshape(-1) for u in grids])))

    def unit(self, sonar: torch.Tensor) -> torch.Tensor:
        """The state map's winner [...] for sonar [..., 16] (the state, without memory)."""
        if self.tabulated:
            return self.table[self._table_index(self.layer1(sonar))]
        if self.groups == ["features"] and self.config.layers == 1:  # one map over the features (``general``)
            args = (*_feature_args(sonar, self.config.features, (self.clip[0], self.clip[1])), self.layer2.weight)
            return _maybe_scripted(feature_units, args)(*args)  # state_direct's ops, in one call
        return self.state_direct(sonar)

    def fast_unit(self, sonar: torch.Tensor, alone: bool = False, group: int | None = None) -> torch.Tensor:
        """:meth:`unit`, the same winners, through float64 NumPy searches
        (:class:`~torch_garl.perception.nearest.NearestUnits`; a mapper with derived features goes
        through :meth:`unit`): the transform's per-step path. It
        follows the weights as of the last :meth:`refresh` (which :meth:`fit` and ``load_state_dict``
        call): after changing a map's weights by hand, call :meth:`refresh`.

        With ``alone``, each row [16] gets the winner that :meth:`unit` gives it alone, whatever rows
        are beside it (robots of different runs in one batch): a near tie is searched row by row, and
        a one-layer mapper over derived features is searched as :class:`~torch_garl.perception.nearest.FeatureUnits`
        (any other mapper with features goes through :meth:`unit` a row at a time). With ``group``, each
        block of ``group`` rows [group, 16] gets the winners that :meth:`fast_unit` gives that block alone
        (the robot groups of several runs in one batch)."""
        if not NearestUnits.applies(self):
            if not alone:
                return by_group(self.unit, sonar, group)
            if FeatureUnits.applies(self):
                if not isinstance(self._nearest, FeatureUnits):
                    self._nearest = FeatureUnits(self)
                return self._nearest(sonar)
            flat = sonar.reshape(-1, sonar.shape[-1])
            return torch.cat([self.unit(flat[r:r + 1]) for r in range(len(flat))]).reshape(sonar.shape[:-1])
        if self._nearest is None:
            self._nearest = NearestUnits(self)
        return self._nearest(sonar, alone, group)

    def forward(self, sonar: torch.Tensor, omega: torch.Tensor | None = None) -> torch.Tensor:
        # no torch.no_grad here: the weights take no gradient and the states are integers, and a grad
        # mode switch inside would stop torch.export.save of a policy over this mapper
        return self.with_memory(self.unit(sonar), omega)

    def with_memory(self, unit: torch.Tensor, omega: torch.Tensor | None) -> torch.Tensor:
        """The state of the state map's winner ``unit`` [...] and the last commanded angular velocity
        ``omega`` [..., 1]: ``unit`` itself without memory, else ``slot * units + unit``."""
        if self.memory_slots == 1:
            return unit
        if omega is None:
            raise ValueError(f"this state mapper keeps the last turn in its state (som.memory: "
                             f"{self.config.memory}): call it with the last commanded angular velocity omega")
        return memory_slot(omega, self.config.memory) * self.units + unit

    def state_direct(self, sonar: torch.Tensor) -> torch.Tensor:
        """The state computed through the state map itself (no table); equals :meth:`forward`."""
        return self.layer2(self.state_input(sonar))

    def state_input(self, sonar: torch.Tensor) -> torch.Tensor:
        """What the state map sees for sonar [N, 16]: [N, D] (layer-1 coordinates, or the inputs themselves)."""
        if self.config.layers == 1:
            return torch.cat(self.preprocess(sonar), -1)
        return self.layer2_input(*self.layer1(sonar))

    @torch.no_grad()
    def fit(self, sonar: torch.Tensor, progress: Callable[[int], None] | None = None) -> "TwoLayerSOM":
        """Train every map on sonar readings [N, 16] (metres), layer 1 first, reproducibly from ``config.seed``."""
        cfg = self.config
        sonar = sonar.reshape(-1, sonar.shape[-1])
        n = sonar.shape[0]
        if n < self.min_samples:
            raise DatasetError(f"{n} sonar reading(s): training the SOM needs at least {self.min_samples}, one per unit "
                               f"of its largest map ({self.n_states} layer-2 states)")
        g = torch.Generator().manual_seed(cfg.seed + 1)
        sigma = lambda m: (cfg.sigma_start or max(m.rows, m.cols) / 2.0, cfg.sigma_end)  # noqa: E731
        kw = dict(epochs=cfg.epochs, batch_size=cfg.batch_size, lr=(cfg.lr_start, cfg.lr_end), generator=g,
                  progress=progress)
        for m, x in zip(self.layer1_maps, self.preprocess(sonar)):
            m.fit(x, sigma=sigma(m), **kw)
        self.layer2.fit(self.state_input(sonar), sigma=sigma(self.layer2), **kw)
        self.refresh()
        return self

    def evaluate(self, sonar: torch.Tensor, labels: list | None = None) -> dict[str, float]:
        """Quality figures on readings [N, 16]: per-map quantisation / topographic error (``front_qe``,
        ``right_qe``, ``features_qe``, ``layer2_qe``, ...), dead state units, state-occupancy entropy
        (bits, and normalised by log2 of the state count) and, with ``labels``, the label purity of the
        states (count-weighted majority fraction)."""
        sonar = sonar.reshape(-1, sonar.shape[-1])
        out = {"samples": float(len(sonar))}
        for name, m, x in zip(self.groups, self.layer1_maps, self.preprocess(sonar)):
            out[f"{name}_qe"] = m.quantisation_error(x)
            out[f"{name}_te"] = m.topographic_error(x)
        z = self.state_input(sonar)
        out["layer2_qe"] = self.layer2.quantisation_error(z)
        out["layer2_te"] = self.layer2.topographic_error(z)
        states = self.unit(sonar)  # the state map's figures: the memory is not learned
        counts = torch.bincount(states, minlength=self.units).double()
        p = counts[counts > 0] / counts.sum()
        entropy = max(0.0, float(-(p * p.log2()).sum()))  # one state used: 0 bits, never -0.0
        out.update({
            "states_used": float((counts > 0).sum()),
            "dead_units": float((counts == 0).sum()),
            "entropy_bits": entropy,
            "entropy_norm": entropy / math.log2(self.units) if self.units > 1 else 0.0,
        })
        if labels is not None:
            out["purity"] = label_purity(states, labels)
        return out


def state_neighbourhood(som: "TwoLayerSOM", sigma: float, floor: float = 0.05) -> torch.Tensor:
    """[S, S] Kohonen neighbourhood of the state map: h(s, v) = exp(−|g_s − g_v|² / 2σ²) on its grid
    (σ in grid units), 0 below ``floor``; h(s, s) = 1. The soft states of TTD (``ttd.soft_sigma``)."""
    if not sigma > 0:
        raise ConfigError(f"state neighbourhood: sigma must be > 0 grid units, found {sigma}")
    grid = som.layer2.grid
    h = neighbourhood(grid, torch.arange(len(grid)), sigma)
    h = torch.where(h >= floor, h, torch.zeros_like(h))
    return torch.block_diag(*[h] * som.memory_slots)  # with memory: neighbours in the same slot only


def label_purity(states: torch.Tensor, labels: list) -> float:
    """Count-weighted fraction of the majority label within each state."""
    names = sorted(set(labels))
    codes = torch.tensor([names.index(x) for x in labels])
    table = torch.zeros(int(states.max()) + 1, len(names), dtype=torch.long)
    table.index_put_((states, codes), torch.ones_like(codes), accumulate=True)
    return float(table.max(-1).values.sum() / table.sum())


# ----------------------------------------------------------------------------------------- files


def save_som(som: TwoLayerSOM, path: str | Path, meta: dict | None = None) -> Path:
    """Write the SOM (tensors and its config, no pickled objects) atomically to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": SOM_FORMAT, "version": SOM_VERSION, "config": asdict(som.config),
               "state_dict": {k: v.detach().clone() for k, v in som.state_dict().items()}, "meta": meta or {}}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def som_from_state(config, state) -> TwoLayerSOM:
    """A :class:`TwoLayerSOM` rebuilt from its config (a mapping, as :func:`save_som` writes it) and
    its ``state_dict``, checked: map sizes in range, dense tensors of the map's own dtypes, finite weights, a state table
    inside 0 .. S - 1. Any fault is a ``ValueError`` that says what is wrong (the callers name the file)."""
    try:
        cfg = from_dict(SomConfig, config)
        if cfg.layer1_rows * cfg.layer1_cols > 10_000 or cfg.layer2_rows * cfg.layer2_cols > 100_000:
            raise ValueError(f"map sizes {cfg.layer1_rows}x{cfg.layer1_cols} / {cfg.layer2_rows}x{cfg.layer2_cols} "
                             f"are out of range")
        if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor) and v.layout ==
                                                  torch.strided for k, v in state.items()):
            raise ValueError("state_dict must map names to dense tensors")
        som = TwoLayerSOM(cfg)
        for key, ref in som.state_dict().items():  # (load_state_dict would cast: a complex weight's imaginary
            if key in state and state[key].dtype != ref.dtype:  # part, a float table's fractions, dropped)
                raise ValueError(f"{key} must be a {str(ref.dtype).removeprefix('torch.')} tensor, found "
                                 f"{str(state[key].dtype).removeprefix('torch.')}")
        som.load_state_dict(state)
    except Exception as exc:  # a damaged config or state dict fails in many ways
        raise ValueError(f"{type(exc).__name__}: {str(exc)[:200]}") from None
    if not all(torch.isfinite(m.weight).all() for _, m in som.maps):
        raise ValueError("non-finite weights")
    if som.table.numel() and (int(som.table.min()) < 0 or int(som.table.max()) >= som.n_states):
        raise ValueError(f"its state table holds states outside 0..{som.n_states - 1}")
    return som


@warnings_unless_it_fails()
def load_som(source) -> TwoLayerSOM:
    """A :class:`TwoLayerSOM` from a path, a shipped name (:data:`SHIPPED_SOMS`: ``"default"``,
    ``"general"``) or a module (returned)."""
    if isinstance(source, TwoLayerSOM):
        return source
    path = som_path(source)  # none there: "SOM file not found"
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:  # removed since
        raise CheckpointError(f"{path}: SOM file not found") from None
    except Exception as exc:  # torch.load fails in many ways on a damaged file; all mean the same to a user
        raise CheckpointError(f"{path}: not a readable SOM file ({load_fault(exc)})") from None
    if not isinstance(payload, dict) or not isinstance(payload.get("format"), str) or payload["format"] != SOM_FORMAT:
        raise CheckpointError(f"{path}: not a torch_garl SOM file")
    version = payload.get("version")
    if type(version) is not int or version != SOM_VERSION:
        raise CheckpointError(f"{path}: SOM file version {version!r}, this torch_garl reads {SOM_VERSION}")
    try:
        som = som_from_state(payload.get("config"), payload.get("state_dict"))
    except ValueError as exc:
        raise CheckpointError(f"{path}: SOM file is damaged: {exc}") from None
    som.meta = payload.get("meta", {})
    return som


def default_som_path(name: str = "default") -> Path:
    """The file of a SOM shipped with torch_garl (:data:`SHIPPED_SOMS`), trained on the training world
    (``torch-garl som build-default``)."""
    return shipped_som_path(name)


# ----------------------------------------------------------------------------------------- TorchRL


def by_group(states: Callable[[torch.Tensor], torch.Tensor], sonar: torch.Tensor, group: int | None) -> torch.Tensor:
    """``states(sonar)`` for sonar [B, 16], or, with ``group``, one call a block of ``group`` rows
    (each block's states as that block alone gets them)."""
    if group is None or len(sonar) <= group:
        return states(sonar)
    return torch.cat([states(sonar[r:r + group]) for r in range(0, len(sonar), group)])


def mapper_states(mapper: nn.Module, sonar: torch.Tensor, omega: torch.Tensor | None = None) -> torch.Tensor:
    """``mapper``'s states of readings: ``mapper(sonar, omega)`` for a mapper with memory
    (``memory_slots`` > 1; ``omega`` the last commanded angular velocity), else ``mapper(sonar)``."""
    if getattr(mapper, "memory_slots", 1) > 1:
        return mapper(sonar, omega)
    return mapper(sonar)


class SonarToState(Transform):
    """Adds ``state`` (``Categorical(n_states)``): the SOM winner of each observation's ``sonar`` (and,
    for a mapper with memory, of the last commanded turn ``omega``). ``alone``: each robot's state as
    it would be alone; ``group``: each block of ``group`` robots' states as that block alone gets them."""

    def __init__(self, som: TwoLayerSOM, in_key: str = "sonar", out_key: str = "state", omega_key: str = "omega",
                 alone: bool = False, group: int | None = None):
        memory = getattr(som, "memory_slots", 1) > 1
        super().__init__(in_keys=[in_key, omega_key] if memory else [in_key], out_keys=[out_key])
        self.som = som
        self.alone = alone  # each robot's state as it would be alone (TwoLayerSOM.fast_unit's ``alone``)
        self.group = group  # ... each block of ``group`` robots' as that block alone (fast_unit's ``group``)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        omega = next_tensordict.get(self.in_keys[1]) if len(self.in_keys) > 1 else None
        sonar = next_tensordict.get(self.in_keys[0])
        if isinstance(self.som, TwoLayerSOM):  # the same states, through the float64 NumPy search
            state = self.som.with_memory(self.som.fast_unit(sonar, self.alone, self.group), omega)
        elif not (self.alone or self.group):
            state = mapper_states(self.som, sonar, omega)
        else:  # another mapper, a row (a block of rows) at a time
            n = 1 if self.alone else self.group
            flat, lead = sonar.reshape(-1, sonar.shape[-1]), sonar.shape[:-1]
            om = None if omega is None else omega.reshape(-1, omega.shape[-1])
            state = torch.cat([mapper_states(self.som, flat[r:r + n], None if om is None else om[r:r + n]).reshape(-1)
                               for r in range(0, len(flat), n)]).reshape(lead)
        next_tensordict.set(self.out_keys[0], state)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        sonar_spec = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Categorical(self.som.n_states, shape=sonar_spec.shape[:-1],
                                                         dtype=torch.int64, device=sonar_spec.device)
        return observation_spec
