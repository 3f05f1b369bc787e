"""The project's own error types: every bad input ends in one of these, naming the file and the fault."""

from __future__ import annotations

__all__ = [
    "TorchGarlError",
    "WorldError",
    "ConfigError",
    "DatasetError",
    "CheckpointError",
    "ExportError",
    "RunDirError",
]


class TorchGarlError(Exception):
    """Base class of every error torch_garl raises on purpose."""


class WorldError(TorchGarlError):
    """A world file (``envs/*.yaml`` or a user's) is malformed."""


class ConfigError(TorchGarlError):
    """A config file, a ``key=value`` override or a constructor option is wrong."""


class DatasetError(TorchGarlError):
    """A sonar dataset or a ring description is malformed."""


class CheckpointError(TorchGarlError):
    """A checkpoint or a saved SOM is missing, truncated or of another version."""


class ExportError(TorchGarlError):
    """An exported policy file is malformed, tampered with or of another version."""


class RunDirError(TorchGarlError):
    """A run directory is in use, missing or inconsistent."""
