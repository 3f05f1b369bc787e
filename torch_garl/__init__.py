"""torch_garl: fast robot learning by GA + RL (Rodríguez et al., 2007) on PyTorch and TorchRL.

The public surface: the simulated Nomad 200 as a TorchRL env (:class:`Nomad200Env`,
:func:`make_env`), the world loader, the pieces a TorchRL script trains with (:class:`TTDLoss`, the
policies, the GA operators in :mod:`torch_garl.rules.ga`, :class:`GACollector`, the run config),
:func:`load_policy` (an exported policy as an ``nn.Module``), and the error types.

The names load on first use (PEP 562): ``import torch_garl`` (and so any ``torch_garl.*`` import,
the command line's included) imports neither torch nor TorchRL until a name that needs them is
read; ``from torch_garl import make_env`` works as ever. Only the error types and ``__version__``
load at once (they import no torch).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from .errors import (CheckpointError, ConfigError, DatasetError, ExportError, PoseError, RunDirError,
                     TorchGarlError, WorldError)
from .version import __version__

if TYPE_CHECKING:  # what the lazy names below resolve to, for type checkers and tests/test_layers.py
    from .config import EnvConfig, RunConfig, load_config
    from .files.export import load_policy
    from .perception.build import make_env
    from .rules import ga
    from .rules.env import Nomad200Env
    from .rules.ga_collector import GACollector
    from .rules.policy import BoltzmannPolicy, GreedyPolicy, PopulationPolicy
    from .rules.ttd import TTDLoss
    from .sim.world import World, available_worlds, load_world

# public name -> the module (relative to the package) it lives in; "ga" is a module itself
_LAZY = {
    "Nomad200Env": "rules.env",
    "make_env": "perception.build",
    "EnvConfig": "config",
    "RunConfig": "config",
    "load_config": "config",
    "TTDLoss": "rules.ttd",
    "GreedyPolicy": "rules.policy",
    "BoltzmannPolicy": "rules.policy",
    "PopulationPolicy": "rules.policy",
    "GACollector": "rules.ga_collector",
    "ga": "rules.ga",
    "World": "sim.world",
    "load_world": "sim.world",
    "available_worlds": "sim.world",
    "load_policy": "files.export",
}


__all__ = [
    "Nomad200Env",
    "make_env",
    "EnvConfig",
    "RunConfig",
    "load_config",
    "TTDLoss",
    "GreedyPolicy",
    "BoltzmannPolicy",
    "PopulationPolicy",
    "GACollector",
    "ga",
    "World",
    "load_world",
    "available_worlds",
    "load_policy",
    "TorchGarlError",
    "WorldError",
    "ConfigError",
    "DatasetError",
    "CheckpointError",
    "ExportError",
    "RunDirError",
    "PoseError",
    "__version__",
]


def __getattr__(name: str):
    """A public name of :data:`__all__`, imported from its module on first use (then kept here)."""
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = importlib.import_module(f".{_LAZY[name]}", __name__)
    value = module if name == "ga" else getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
