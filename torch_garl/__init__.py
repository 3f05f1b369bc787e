"""torch_garl: fast robot learning by GA + RL (Rodríguez et al., 2007) on PyTorch and TorchRL.

The public surface: the simulated Nomad 200 as a TorchRL env (:class:`Nomad200Env`,
:func:`make_env`), the world loader, the pieces a TorchRL script trains with (:class:`TTDLoss`, the
policies, the GA operators in :mod:`torch_garl.ga`, :class:`GACollector`, the run config),
:func:`load_policy` (an exported policy as an ``nn.Module``), and the error types.
"""

from . import ga
from .build import make_env
from .collectors import GACollector
from .config import EnvConfig, RunConfig, load_config
from .env import Nomad200Env
from .errors import (CheckpointError, ConfigError, DatasetError, ExportError, PoseError, RunDirError,
                     TorchGarlError, WorldError)
from .export import load_policy
from .policy import BoltzmannPolicy, GreedyPolicy, PopulationPolicy
from .sim.world import World, available_worlds, load_world
from .ttd import TTDLoss
from .version import __version__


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
