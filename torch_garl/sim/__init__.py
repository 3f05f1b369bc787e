"""The simulated Nomad 200: worlds, pymunk bodies and batched sonar. No TorchRL in here."""

from .world import World, Wall, load_world, available_worlds, world_path
from .sonar import RayCaster, SonarModel, cast_rays_pymunk
from .robot import RobotBodies
from .simulator import Simulator, SimConfig, SimStep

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
