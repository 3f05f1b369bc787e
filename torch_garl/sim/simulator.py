"""The batched simulator: a world, B robots, their sonar. Steps take angular velocities [B]."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import torch

from .nomad import CONTROL_PERIOD, LINEAR_VELOCITY, ROBOT_RADIUS
from .robot import RobotBodies
from .sonar import RayCaster, SonarModel
from .world import World, load_world

__all__ = ["SimConfig", "SimStep", "Simulator"]


@dataclass(frozen=True)
class SimConfig:
    """Robot and physics constants (protocol §1)."""

    linear_velocity: float = LINEAR_VELOCITY  # m/s, constant
    control_period: float = CONTROL_PERIOD  # s, one action per period
    substeps: int = 3  # physics sub-steps per control period
    robot_radius: float = ROBOT_RADIUS  # m
    sonar: SonarModel = field(default_factory=SonarModel)


@dataclass
class SimStep:
    """One control period's outcome: poses [B, 3], sonar [B, 16] metres, bumper [B] bool."""

    poses: np.ndarray
    sonar: np.ndarray
    bumper: np.ndarray


class Simulator:
    """B Nomad 200 robots, each alone in its own copy of ``world``.

    Args:
        world: a :class:`World` or a world name / path.
        batch: number of robots B.
        config: robot, physics and sonar constants.
        generator: the torch generator sonar noise is drawn from (pass the env's private one), or a
            sequence of G (G dividing B), one per group of B/G robots: then group g's noise comes from
            ``generator[g]`` as a B/G-robot simulator's would, and the sonar is cast as that simulator
            casts it (float64 below 16 robots a group: one generator per robot casts in float64), so
            each group reads what it would read alone. A group set idle (:meth:`set_idle`) draws nothing.
    """

    def __init__(self, world: World | str, batch: int = 1, config: SimConfig = SimConfig(),
                 generator: torch.Generator | Sequence[torch.Generator] | None = None):
        self.world = load_world(world, robot_radius=config.robot_radius)
        self.batch = batch
        self.config = config
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)
        self.per_robot = not isinstance(self.generator, torch.Generator)  # a generator per group of robots
        if self.per_robot and (not len(self.generator) or batch % len(self.generator)):
            raise ValueError(f"Simulator: {len(self.generator)} generators for {batch} robots")
        self.group = batch // len(self.generator) if self.per_robot else batch  # robots a generator serves
        self.idle = np.zeros(len(self.generator) if self.per_robot else 1, dtype=bool)  # [G] groups that draw nothing
        self.standing = np.zeros(batch, dtype=bool)  # [B] robots that stand and still draw (set_standing)
        small = self.per_robot and self.group < RayCaster.LARGE_BATCH  # a group of that size alone casts in float64
        self.caster = config.sonar.caster(self.world.segments, dtype=np.float64 if small else np.float32,
                                          rooms=self.world.room_segments())  # a world set: each room's walls
        self.bodies = RobotBodies(self.world, batch, config.robot_radius)
        self.sonar = np.full((batch, config.sonar.count), config.sonar.max_range)
        self.place(np.arange(batch), np.repeat(self.world.start_poses[:1], batch, axis=0))

    def set_idle(self, idle: np.ndarray) -> None:
        """Groups that idle (``idle`` [G] bool, a generator per group): their robots leave the space and
        stand still (:meth:`RobotBodies.park`), read no sonar and draw nothing, until set going again
        (back as they were, their contact history gone; ``Nomad200Env``'s reset of a robot sets its
        group going before placing it)."""
        idle = np.asarray(idle, dtype=bool).reshape(-1)
        if not self.per_robot or len(idle) != len(self.generator):
            raise ValueError(f"set_idle: expected [G] flags, one a generator of a simulator with a generator per group "
                             f"of robots, found {len(idle)}")
        self.idle[:] = idle
        self._park()

    def set_standing(self, standing: np.ndarray) -> None:
        """Robots that stand (``standing`` [B] bool; False sets a robot going again): in the steps that
        follow they are out of the space, cost no physics and cast no sonar, yet draw their sonar noise
        as before, so that every other robot draws and reads what it would beside them going (a row's
        readings come from its own cast and its own draws). A standing robot keeps its last reading;
        a robot put anew (:meth:`place`, or a restore) is not standing any more."""
        standing = np.asarray(standing, dtype=bool).reshape(-1)
        if len(standing) != self.batch:
            raise ValueError(f"set_standing: expected [{self.batch}] flags, one a robot, found {len(standing)}")
        self.standing[:] = standing
        self._park()

    def _park(self) -> None:
        """Bodies out of the space exactly for the robots of idle groups and the standing robots."""
        out = self.standing | (np.repeat(self.idle, self.group) if self.per_robot else False)
        self.bodies.park(np.flatnonzero(out & ~self.bodies.parked))
        self.bodies.unpark(np.flatnonzero(~out & self.bodies.parked))

    def poses(self) -> np.ndarray:
        """[B, 3] current poses."""
        return self.bodies.poses()

    def place(self, index: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """Put robots ``index`` [n] at ``poses`` [n, 3]; returns their fresh sonar [n, 16]."""
        index = np.asarray(index, dtype=np.int64)
        self.standing[index] = False  # (each gets a new body in the space)
        self.bodies.place(index, poses, self.config.linear_velocity)
        poses = np.asarray(poses, np.float64).reshape(-1, 3)
        if not len(index):
            return self.sonar[index]
        if not self.per_robot:
            self.sonar[index] = self.config.sonar.read(poses, self.caster, self.generator)
        elif self.group == 1:
            self.sonar[index] = self.config.sonar.read(poses, self.caster, [self.generator[i] for i in index])
        else:  # each group's robots as that group's simulator alone places them
            groups = index // self.group
            for g in np.unique(groups):
                rows = groups == g
                self.sonar[index[rows]] = self.config.sonar.read(poses[rows], self.caster, [self.generator[g]])
        return self.sonar[index]

    def step(self, omega: np.ndarray) -> SimStep:
        """Drive one control period at angular velocities ``omega`` [B] rad/s (CCW positive)."""
        cfg = self.config
        omega = np.asarray(omega, dtype=np.float64).reshape(self.batch)
        bumper = self.bodies.drive(cfg.linear_velocity, omega, cfg.control_period, cfg.substeps)
        poses = self.bodies.poses()
        idle = self.per_robot and self.idle.any()
        if not idle and not self.standing.any():
            self.sonar = cfg.sonar.read(poses, self.caster, self.generator)
            return SimStep(poses=poses, sonar=self.sonar, bumper=bumper)
        # only the going groups draw, each from its own generator; of their robots, the standing ones cast nothing
        going = ~np.repeat(self.idle, self.group) if idle else np.ones(self.batch, dtype=bool)
        generator = [g for g, i in zip(self.generator, self.idle.tolist()) if not i] if idle else self.generator
        cast = ~self.standing[going]
        fresh = cfg.sonar.read(poses[going], self.caster, generator, cast=None if cast.all() else cast)
        sonar = self.sonar.copy()  # (an idle group's robots and the standing ones keep their last reading)
        sonar[np.flatnonzero(going)[cast]] = fresh[cast]
        self.sonar = sonar
        return SimStep(poses=poses, sonar=self.sonar, bumper=bumper)
