"""The simulated Nomad 200: worlds, pymunk bodies and batched sonar. No TorchRL in here.

The names load on first use (PEP 562), so that ``torch_garl.sim.nomad`` (the robot's measures, read
by the command line and the config schema) imports no torch; ``from torch_garl.sim import World``
works as ever.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # what the lazy names below resolve to, for type checkers and tests/test_layers.py
    from .robot import RobotBodies
    from .simulator import SimConfig, Simulator, SimStep
    from .sonar import RayCaster, SonarModel, cast_rays_pymunk
    from .world import Wall, World, available_worlds, load_world, world_path

# public name -> the module of this package it lives in
_LAZY = {
    "World": "world",
    "Wall": "world",
    "load_world": "world",
    "available_worlds": "world",
    "world_path": "world",
    "SonarModel": "sonar",
    "RayCaster": "sonar",
    "cast_rays_pymunk": "sonar",
    "RobotBodies": "robot",
    "Simulator": "simulator",
    "SimConfig": "simulator",
    "SimStep": "simulator",
}

__all__ = [
    "World",
    "Wall",
    "load_world",
    "available_worlds",
    "world_path",
    "SonarModel",
    "RayCaster",
    "cast_rays_pymunk",
    "RobotBodies",
    "Simulator",
    "SimConfig",
    "SimStep",
]


def __getattr__(name: str):
    """A public name of :data:`__all__`, imported from its module on first use (then kept here)."""
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
