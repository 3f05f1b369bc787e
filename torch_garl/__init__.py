"""torch_garl: fast robot learning by GA + RL (Rodríguez et al., 2007) on PyTorch and TorchRL.

The public surface: the simulated Nomad 200 as a TorchRL env (:class:`Nomad200Env`,
:func:`make_env`), the world loader, :func:`load_policy` (an exported policy as an ``nn.Module``),
and the error types.
"""

from .config import EnvConfig
from .build import make_env
from .env import Nomad200Env
from .errors import (CheckpointError, ConfigError, DatasetError, ExportError, PoseError, RunDirError,
                     TorchGarlError, WorldError)
from .export import load_policy
from .sim.world import World, available_worlds, load_world
from .version import __version__


__all__ = [
    "Nomad200Env",
    "make_env",
    "EnvConfig",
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
