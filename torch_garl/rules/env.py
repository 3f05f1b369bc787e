"""``Nomad200Env``: the simulated Nomad 200 following a wall on its right, as a TorchRL ``EnvBase``."""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, Transform

from ..config import EnvConfig
from ..errors import ConfigError, PoseError
from ..sim.simulator import SimConfig, Simulator
from ..sim.sonar import SonarModel
from ..sim.world import WORLD_GAP
from .advice import scripted_advice
from .observation import ObservationBlocks
from .task import FailureMonitor, TaskConfig, reinforcement, wall_distances

__all__ = ["Nomad200Env", "ShapedReward", "env_config", "AdviceFn", "OBSERVATION_KEYS"]

AdviceFn = Callable[[torch.Tensor], torch.Tensor]
"""What the env takes as advice: any callable from sonar [B, 16] (metres, float32) to an angular velocity
[B] in rad/s (:class:`torch_garl.rules.advice.AdviceBlock`, the support module's block, is one)."""

OBSERVATION_KEYS = ("sonar", "pose", "d_right", "d_front", "bumper", "failure", "restart_pose", "omega")


def _sonar_model(cfg: EnvConfig) -> SonarModel:
    noisy = cfg.profile == "noisy"
    return SonarModel(
        mount_radius=cfg.sonar_mount_radius,
        cone_deg=cfg.sonar_cone_deg,
        rays=cfg.sonar_rays,
        min_range=cfg.sonar_min_range,
        max_range=cfg.sonar_max_range,
        specular_deg=cfg.specular_deg if noisy else 0.0,
        noise_sigma=cfg.noise_sigma if noisy else 0.0,
        quantum=cfg.quantum if noisy else 0.0,
        outlier_prob=cfg.outlier_prob if noisy else 0.0,
    )


class Nomad200Env(EnvBase):
    """A Nomad 200 robot (or a batch of B of them) learning to follow the wall on its right.

    ## Description
    A 53 cm synchro-drive robot moves at a constant 0.1524 m/s through a world of walls
    (``envs/*.yaml``). Every 0.3 s it receives an angular velocity. It senses the walls with a ring
    of 16 sonars and a bumper. Physics (motion and contacts) is pymunk; the sonar rays of all
    robots are cast in one NumPy computation. With ``batch_size=(B,)`` the env holds B robots, each
    alone in its own copy of the world (they never see or touch each other).

    ## Action Space
    ``action`` is a ``Categorical`` index [*B] into A* = A + advice:

    | index | meaning |
    |---|---|
    | 0 … n-1 | angular velocity ``action_values[i]`` rad/s from ``actions_deg`` (default −40…40 °/s, step 10, CCW positive) |
    | n + j | do what advice block j advises now (its angular velocity on the current sonar, clamped to the drive limit) |

    ## Observation Space
    | key | shape | unit | range | meaning |
    |---|---|---|---|---|
    | ``sonar`` | [*B, 16] | m | [0.15, 6.5] | reading of sonar i (0 front, CCW, 12 right), from the transducer |
    | ``pose`` | [*B, 3] | m, m, rad | world, (−π, π] | x, y, heading |
    | ``d_right`` | [*B, 1] | m | [0.15, 6.5] | min(sonar 11, 12, 13) |
    | ``d_front`` | [*B, 1] | m | [0.15, 6.5] | min(sonar 15, 0, 1) |
    | ``bumper`` | [*B, 1] | bool | | the body touched a wall during the last step |
    | ``failure`` | [*B, 1] | bool | | k consecutive negative reinforcements, or a bumper contact |
    | ``restart_pose`` | [*B, 3] | m, m, rad | | where the robot restarts after this failure (valid where ``failure``) |
    | ``omega`` | [*B, 1] | rad/s | | angular velocity executed in the last step |

    ## Rewards
    ``reward`` [*B, 1], float32, after each step (thresholds from the config: ``d_right_min``,
    ``d_right_max``, ``d_front_min``):

    | condition after the step | r |
    |---|---|
    | ``d_right`` < 0.25 m (too close to the wall) | −1 |
    | ``d_right`` > 0.90 m (too far from the wall) | −1 |
    | ``d_front`` < 0.30 m (a wall ahead) | −1 |
    | otherwise | 0 |

    ## Starting State
    | reset | pose of each reset robot |
    |---|---|
    | ``reset()`` | one of the world's start poses, drawn with the env's private generator; in a world set (``env.world`` a list or a folder) a room is drawn first, then one of its start poses |
    | ``reset()`` right after a failure (``restart_on_failure``) | its restart pose: the pose ``restart_back`` steps before the failing sequence began |
    | ``reset(pose=P)`` | P [*B, 3] (or [3] for all robots): x, y in metres, heading in **radians** (world files give ``heading_deg``); a pose outside the room, inside a solid wall or within the robot's radius of a wall, or not finite, is a ``PoseError`` |
    | ``reset(snapshot=S)`` | the state taken by :meth:`snapshot` (one row fills all) |

    After a restart the robot's path is the path that led to the restart pose, so failing again soon
    after goes back further (see :mod:`torch_garl.rules.task`). A ``_reset`` mask in the tensordict picks
    which robots are reset.

    ## Episode End
    | flag | when |
    |---|---|
    | ``terminated`` | ``failure``: ``failure_k`` consecutive negative reinforcements or a bumper contact |
    | ``truncated`` | ``max_episode_steps`` steps since the reset (when > 0); in a world set, also ``room_steps`` steps in one room since the robot was put there (when > 0), failures and restarts included: the next reset draws a room |
    | ``done`` | either |

    Args:
        config (EnvConfig, optional): the world, sonar profile, robot and task constants. Defaults to
            ``EnvConfig()`` (the training world, noisy sonar).

    Keyword Args:
        batch_size (torch.Size or sequence of int, optional): ``()`` for one robot or ``(B,)`` for B
            robots side by side. Defaults to ``()``.
        seed (int, optional): seeds the env's private generator (start poses and sonar noise).
            Defaults to ``0``.
        advice (sequence of AdviceFn, optional): advice blocks (sonar [B, 16] -> rad/s [B]); each adds
            one action to A*. Defaults to none.
        seeds (sequence of int, optional): B seeds, one private generator per robot: robot i's start
            poses and sonar noise are then drawn from its own generator as a one-robot env seeded
            ``seeds[i]`` draws them, and the sonar is cast in float64 at every batch size, so that each
            robot reads what it would read alone (the seeds of a study as one batch). Or G seeds, G
            dividing B, one generator per group of B/G robots (robots g·B/G .. (g + 1)·B/G - 1): each
            group is then the batch of a B/G-robot env seeded ``seeds[g]``, its draws, its sonar cast
            and its advice that env's (the GA generations of several runs as one batch; a group can
            idle, :meth:`set_idle`). Defaults to none: one generator, seeded ``seed``, for the batch.

    Examples:
        >>> from torch_garl.rules.env import Nomad200Env
        >>> env = Nomad200Env(batch_size=(2,), seed=0)
        >>> td = env.reset()
        >>> td["sonar"].shape, env.n_actions
        (torch.Size([2, 16]), 9)
        >>> td = env.rand_step(td)
        >>> td["next", "reward"].shape, td["next", "terminated"].dtype
        (torch.Size([2, 1]), torch.bool)
    """

    def __init__(self, config: EnvConfig | None = None, *, batch_size: Sequence[int] | torch.Size = (),
                 seed: int = 0, advice: Sequence[AdviceFn] = (), seeds: Sequence[int] | None = None):
        batch_size = torch.Size(batch_size)
        if len(batch_size) > 1:
            raise ConfigError(f"batch_size: expected () or (B,), found {tuple(batch_size)}")
        super().__init__(device="cpu", batch_size=batch_size)
        self.config = cfg = config if config is not None else EnvConfig()
        self.n_robots = int(batch_size.numel()) if len(batch_size) else 1
        self.sim_config = SimConfig(linear_velocity=cfg.linear_velocity, control_period=cfg.control_period,
                                    substeps=cfg.substeps, robot_radius=cfg.robot_radius, sonar=_sonar_model(cfg))
        self.task_config = TaskConfig(d_right_min=cfg.d_right_min, d_right_max=cfg.d_right_max,
                                      d_front_min=cfg.d_front_min, k=cfg.failure_k, back=cfg.restart_back,
                                      history=cfg.restart_history)
        self._rng = torch.Generator()
        if seeds is not None and (not len(seeds) or self.n_robots % len(seeds)):
            raise ConfigError(f"seeds: expected one seed per robot ({self.n_robots}) or per equal group of robots, "
                              f"found {len(seeds)}")
        self._robot_rngs = None if seeds is None else [torch.Generator() for _ in seeds]
        self.sim = Simulator(cfg.world, self.n_robots, self.sim_config,
                             self._rng if self._robot_rngs is None else self._robot_rngs)
        self.world = self.sim.world
        self.monitor = FailureMonitor(self.n_robots, self.task_config)
        self.advice = list(advice)
        self._omega = np.radians(np.asarray(cfg.actions_deg, dtype=np.float64))
        self.omega_limit = float(np.abs(self._omega).max())
        self.register_buffer("action_values", torch.tensor(self._omega, dtype=torch.float32))
        self._pending_restart = np.zeros(self.n_robots, dtype=bool)
        self._restart_pose = np.zeros((self.n_robots, 3))
        self._last_omega = np.zeros(self.n_robots)
        self._episode_steps = np.zeros(self.n_robots, dtype=np.int64)
        self._step_room = np.zeros(self.n_robots, dtype=np.int64)
        self._room_steps = np.zeros(self.n_robots, dtype=np.int64)  # steps since put in this room (world sets)
        if self.world.n_parts > 1:
            self._check_world_set()
        self._blocks = ObservationBlocks(batch_size, self.sim_config.sonar.count, self.device)
        self._no_flags = np.zeros(self.n_robots, dtype=bool)
        self._make_specs()
        self.set_seed(seed)
        for g, robot_seed in zip(self._robot_rngs or (), seeds or ()):  # seeded after the first placement, as ``seed`` is
            g.manual_seed(int(robot_seed))

    def _check_world_set(self) -> None:
        """A world set's rooms must stand farther apart than the sonar reaches."""
        if self.config.sonar_max_range >= WORLD_GAP:
            raise ConfigError(f"env.sonar_max_range: {self.config.sonar_max_range:g} m reaches across the "
                              f"{WORLD_GAP:g} m between the rooms of the world set {self.world.name!r}; keep it "
                              f"below {WORLD_GAP:g} m")

    # ------------------------------------------------------------------------------------ specs

    @property
    def n_base_actions(self) -> int:
        """|A|: the configured angular velocities."""
        return len(self._omega)

    @property
    def n_actions(self) -> int:
        """|A*| = |A| + number of advice blocks."""
        return len(self._omega) + len(self.advice)

    def _make_specs(self) -> None:
        B = self.batch_size
        s = self.sim_config.sonar
        dist = lambda: Bounded(low=s.min_range, high=s.max_range, shape=(*B, 1), dtype=torch.float32)  # noqa: E731
        flag = lambda: Categorical(2, shape=(*B, 1), dtype=torch.bool)  # noqa: E731
        self.observation_spec = Composite(
            sonar=Bounded(low=s.min_range, high=s.max_range, shape=(*B, s.count), dtype=torch.float32),
            pose=Unbounded(shape=(*B, 3), dtype=torch.float32),
            d_right=dist(),
            d_front=dist(),
            bumper=flag(),
            failure=flag(),
            restart_pose=Unbounded(shape=(*B, 3), dtype=torch.float32),
            omega=Unbounded(shape=(*B, 1), dtype=torch.float32),
            shape=B,
        )
        self.action_spec = Categorical(self.n_actions, shape=B, dtype=torch.int64)
        self.reward_spec = Unbounded(shape=(*B, 1), dtype=torch.float32)
        self.done_spec = Composite(done=flag(), terminated=flag(), truncated=flag(), shape=B)

    def add_advice(self, block: AdviceFn) -> int:
        """Append an advice block to A*; returns its action index. Rebuilds the specs."""
        self.advice.append(block)
        self._make_specs()
        return self.n_actions - 1

    # ------------------------------------------------------------------------------------ core

    def _set_seed(self, seed: int | None) -> None:
        self._rng.manual_seed(int(seed) if seed is not None else int(torch.empty((), dtype=torch.int64).random_()))

    def _omega_for(self, action: np.ndarray, sonar: np.ndarray) -> np.ndarray:
        """Angular velocity [B] rad/s of A* actions [B] given the sonar [B, 16] they were chosen on."""
        n = len(self._omega)
        if action.min() < 0 or action.max() >= self.n_actions:
            bad = int(action[(action < 0) | (action >= self.n_actions)][0])
            raise ValueError(f"action {bad} is outside A* = 0..{self.n_actions - 1}")
        if not self.advice:
            return self._omega[action]
        omega = self._omega[np.minimum(action, n - 1)]
        for j, block in enumerate(self.advice):
            rows = action == n + j
            if rows.any():
                advised = self._advise(block, sonar, rows)
                omega = np.where(rows, np.clip(advised, -self.omega_limit, self.omega_limit), omega)
        return omega

    def _advise(self, block: AdviceFn, sonar: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Advice [B] rad/s of ``block`` on sonar [B, 16] for the robots ``rows`` [B] bool that take it: in
        one call, or, in an env made with ``seeds``, one call a group of robots with such a robot (one a
        robot: each advised as it would be alone; 0 for the groups without one), unless the block is
        ``rowwise`` (each row's advice what that row gets alone: one call)."""
        n = len(sonar) if getattr(block, "rowwise", False) else self.sim.group
        call = scripted_advice(block)  # the shipped blocks in TorchScript: the same values, sooner
        advised = np.zeros(len(sonar))
        for r in range(0, len(sonar), n):
            if rows[r:r + n].any():
                advised[r:r + n] = call(torch.as_tensor(sonar[r:r + n], dtype=torch.float32)).detach().reshape(-1).double().numpy()
        return advised

    # ------------------------------------------------------------------------------------ state

    def snapshot(self) -> dict[str, np.ndarray]:
        """The full state of every robot, as NumPy arrays with B rows: bodies (pose, velocity, drive
        command), sonar, the failure monitor's history and counters, pending restarts. With
        :meth:`reset` (``snapshot=...``) it moves a robot, with its history, between envs of the same
        world (GA + RL), and it makes checkpoints exact. The private generator is separate
        (``env.rng_state()``)."""
        snap = {f"body.{k}": v for k, v in self.sim.bodies.snapshot().items()}
        snap.update({f"monitor.{k}": v for k, v in self.monitor.snapshot().items()})
        snap.update({"sonar": self.sim.sonar.copy(), "pending_restart": self._pending_restart.copy(),
                     "restart_pose": self._restart_pose.copy(), "last_omega": self._last_omega.copy(),
                     "episode_steps": self._episode_steps.copy()})
        if self.world.n_parts > 1:
            snap["room_steps"] = self._room_steps.copy()
        return snap

    def _restore(self, index: np.ndarray, snap: dict[str, np.ndarray]) -> None:
        rows = np.arange(len(index)) if len(snap["sonar"]) == len(index) else np.zeros(len(index), dtype=np.int64)
        if len(snap["sonar"]) not in (1, len(index)):
            raise ValueError(f"reset(snapshot=...): a snapshot of {len(snap['sonar'])} robots cannot fill {len(index)}")
        pick = {k: np.asarray(v)[rows] for k, v in snap.items()}
        self.sim.bodies.restore(index, {k[5:]: v for k, v in pick.items() if k.startswith("body.")})
        self.monitor.restore(index, {k[8:]: v for k, v in pick.items() if k.startswith("monitor.")})
        self.sim.sonar[index] = pick["sonar"]
        self._pending_restart[index] = pick["pending_restart"]
        self._restart_pose[index] = pick["restart_pose"]
        self._last_omega[index] = pick["last_omega"]
        self._episode_steps[index] = pick["episode_steps"]
        if "room_steps" in pick:
            self._room_steps[index] = pick["room_steps"]

    def rewind(self, steps: int, index=None) -> None:
        """Put robots (default: all) back where they were ``steps`` steps earlier on their path (as far
        as the kept history reaches), the later path dropped. The next ``reset()`` observation, or
        :meth:`snapshot`, shows them there."""
        index = np.arange(self.n_robots) if index is None else np.atleast_1d(np.asarray(index, dtype=np.int64))
        poses = self.monitor.rewind(index, steps)
        self.sim.place(index, poses)
        self._pending_restart[index] = False
        self._last_omega[index] = 0.0

    def rng_state(self, robot: int | None = None) -> torch.Tensor:
        """State of the private generator (start poses, sonar noise); with ``robot``, of that robot's own
        (an env made with ``seeds``: its group's)."""
        return self._generator(robot).get_state()

    def set_rng_state(self, state: torch.Tensor, robot: int | None = None) -> None:
        self._generator(robot).set_state(state)

    def _generator(self, robot: int | None) -> torch.Generator:
        if robot is None:
            return self._rng
        if self._robot_rngs is None:
            raise ValueError("rng_state(robot=...): this env has one generator for the batch (made without seeds)")
        return self._robot_rngs[robot // self.sim.group]

    @property
    def group_size(self) -> int:
        """Robots a private generator serves: B, or B / len(seeds) in an env made with ``seeds``."""
        return self.sim.group

    def set_idle(self, idle) -> None:
        """Groups of an env made with ``seeds`` that idle (``idle`` [G] bool): in the steps that follow,
        their robots stand still, cost no physics and no sonar, and draw nothing from their generators,
        so that a group stopped here draws what its env alone would draw once it goes on, and the
        other groups' steps cost what theirs do. Their steps neither fail nor end an episode (no
        auto-reset brings them back); a reset of any of their robots sets the group going again.
        Reset them (``snapshot``) before reading them again (their observations meanwhile are their
        last ones, their rewards stale)."""
        if self._robot_rngs is None:
            raise ValueError("set_idle: this env has one generator for the batch (made without seeds)")
        self.sim.set_idle(idle)

    def set_standing(self, standing) -> None:
        """Robots whose next steps nothing will read (``standing`` [B] bool; False sets a robot going
        again), such as a GA generation's robots after their first failure: in the steps that follow
        they stand still, cost no physics and cast no sonar, and neither fail nor end an episode, yet
        they draw their sonar noise as before, so that every other robot's steps are those it takes
        beside them going. Their observations meanwhile are their last ones, their rewards stale; a
        reset of a robot sets it going again; until then its state (failure monitor, restart pose, step
        counts) is the one it stood with, so that a reset after it restarts it as it would have
        restarted then."""
        self.sim.set_standing(np.asarray(standing, dtype=bool).reshape(-1))

    def _current_observation(self) -> TensorDictBase:
        no = self._no_flags
        return self._blocks.write(self.sim.sonar, self.sim.poses(), *wall_distances(self.sim.sonar),
                                  self._restart_pose, self._last_omega, no, no)

    def _reset(self, tensordict: TensorDictBase | None = None, pose: torch.Tensor | None = None,
               snapshot: dict | None = None, **kwargs):
        if kwargs:
            raise TypeError(f"Nomad200Env.reset() got unexpected keyword(s): {', '.join(kwargs)}")
        n = self.n_robots
        mask = np.ones(n, dtype=bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(n).numpy().copy()
        index = np.flatnonzero(mask)
        self.sim.standing[index] = False  # (a robot put anew goes again: placed or restored, it gets a new body)
        if self.sim.idle.any():  # a robot put anew goes again (its group; only an env made with seeds idles)
            idle = self.sim.idle.copy()
            idle[index // self.sim.group] = False
            self.sim.set_idle(idle)
        if snapshot is not None:
            self._restore(index, snapshot)
            return self._current_observation()
        if pose is not None:
            targets = self._check_poses(pose)[index]
        elif self._robot_rngs is None:
            targets = self.world.start_poses[self._draw_starts(len(index), self._rng)]
        else:  # each group's (robot's) from its own generator, as alone
            groups = index // self.sim.group
            starts = [self._draw_starts(int((groups == g).sum()), self._robot_rngs[g]) for g in np.unique(groups)]
            targets = self.world.start_poses[np.concatenate(starts) if starts else np.zeros(0, dtype=np.int64)]
        resume = self._pending_restart[index] & (pose is None) & self.config.restart_on_failure
        targets = np.where(resume[:, None], self._restart_pose[index], targets)
        self.sim.place(index, targets)
        self.monitor.restart(index[~resume], targets[~resume])
        self.monitor.resume(index[resume])
        self._pending_restart[index] = False
        self._last_omega[index] = 0.0
        self._episode_steps[index] = 0
        self._room_steps[index[~resume]] = 0  # a restart after a failure stays in the room
        self._restart_pose[index] = targets
        return self._current_observation()

    def _draw_starts(self, n: int, rng: torch.Generator) -> np.ndarray:
        """Indices [n] of start poses drawn with ``rng``: uniform over the world's start poses, or, in a
        world set, a room drawn uniformly first and then one of its start poses."""
        world = self.world
        if world.n_parts == 1:
            return torch.randint(len(world.start_poses), (n,), generator=rng).numpy()
        rooms = torch.randint(world.n_parts, (n,), generator=rng).numpy()
        counts = np.bincount(world.start_parts, minlength=world.n_parts)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])  # start poses are grouped by room, in room order
        pick = (torch.rand(n, generator=rng, dtype=torch.float64).numpy() * counts[rooms]).astype(np.int64)
        return first[rooms] + np.minimum(pick, counts[rooms] - 1)

    def room(self) -> np.ndarray:
        """[B] int64: the room of a world set each robot is in now (all 0 in a plain world)."""
        return self.world.part_of(self.sim.poses()[:, :2])

    @property
    def room_steps(self) -> np.ndarray:
        """[B] int64, read-only: each robot's steps in its room since it was put there, failures and
        restarts included (world sets; ``env.room_steps`` truncates an episode when it is reached). A
        learner that spends robot time in another env (GA + RL's chromosomes) adds it with
        :meth:`add_room_time`."""
        view = self._room_steps.view()
        view.flags.writeable = False
        return view

    def add_room_time(self, steps: int, index=None) -> None:
        """Count ``steps`` more robot steps in the room of robots ``index`` (default: all): time the robot
        spent in another env, as GA + RL's chromosomes run in theirs. It counts towards ``env.room_steps``
        as the env's own steps do."""
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
            raise ValueError(f"add_room_time: expected a whole number of steps >= 0, found {steps!r}")
        index = slice(None) if index is None else np.atleast_1d(np.asarray(index, dtype=np.int64))
        self._room_steps[index] += steps

    @property
    def step_room(self) -> np.ndarray:
        """[B] int64, read-only: the room each robot took its last step in (before any reset that followed it)."""
        view = self._step_room.view()
        view.flags.writeable = False
        return view

    def _check_poses(self, pose) -> np.ndarray:
        """Poses [n, 3] from ``reset(pose=P)``, P [3] or [n, 3] (x, y in metres, heading in radians),
        each checked against the world (:meth:`World.pose_fault`): else a :class:`PoseError`."""
        n = self.n_robots
        units = "x, y in metres, heading in radians"
        try:
            given = torch.as_tensor(pose, dtype=torch.float64)
        except (TypeError, ValueError, RuntimeError) as exc:
            raise PoseError(f"reset(pose=...): expected numbers [3] or [{n}, 3] ({units}), found "
                            f"{type(pose).__name__} ({exc})") from None
        if given.shape[-1:] != (3,) or given.dim() > 2 or given.reshape(-1, 3).shape[0] not in (1, n):
            raise PoseError(f"reset(pose=...): expected [3] or [{n}, 3] poses ({units}), found {list(given.shape)}")
        given = given.reshape(-1, 3).numpy()
        fault = self.world.pose_fault(given, self.sim_config.robot_radius)
        if fault is not None:
            row, what = fault
            which = f"row {row}: " if len(given) > 1 else ""
            raise PoseError(f"reset(pose=...): {which}{what} in world {self.world.name!r} ({units})")
        return np.broadcast_to(given, (n, 3))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").reshape(self.n_robots).numpy()
        omega = self._omega_for(action, self.sim.sonar)
        out = self.sim.step(omega)
        # a standing robot takes no step: its state stays the one it stood with (``where``: the rows going)
        standing = self.sim.standing if self.sim.standing.any() else None
        going = True if standing is None else ~standing
        # the env's own arrays change in place: an attribute assignment on an EnvBase is a slow path
        np.copyto(self._last_omega, omega, where=going)
        d_right, d_front = wall_distances(out.sonar)
        r = reinforcement(d_right, d_front, self.task_config)
        failure, restart = self.monitor.update(r, out.bumper, out.poses, still=standing)
        idle = np.repeat(self.sim.idle, self.sim.group) if self.sim.per_robot and self.sim.idle.any() else None
        if standing is not None:
            idle = standing if idle is None else idle | standing
        if idle is not None:  # an idle or standing robot takes no step: it neither fails nor ends an episode
            failure = failure & ~idle
        np.logical_or(self._pending_restart, failure, out=self._pending_restart)
        self._restart_pose[failure] = restart[failure]
        np.add(self._episode_steps, 1, out=self._episode_steps, where=going)
        limit = self.config.max_episode_steps
        truncated = (self._episode_steps >= limit) & ~failure if limit > 0 else np.zeros(self.n_robots, bool)
        if self.world.n_parts > 1:
            np.copyto(self._step_room, self.world.part_of(out.poses[:, :2]), where=going)
            np.add(self._room_steps, 1, out=self._room_steps, where=going)
            if self.config.room_steps > 0:
                truncated |= (self._room_steps >= self.config.room_steps) & ~failure
        if idle is not None:
            truncated &= ~idle
        # on the env's device: a TensorDict without one is copied by TorchRL (``.to``) when set as "next"
        return self._blocks.write(out.sonar, out.poses, d_right, d_front, restart, self._last_omega, out.bumper,
                                  failure, reward=r, truncated=truncated)


def env_config(world: str | None = None, profile: str | None = None, config: EnvConfig | None = None,
               **overrides) -> EnvConfig:
    """The :class:`EnvConfig` that :func:`~torch_garl.perception.build.make_env` builds its env from.

    Without a ``config``: :class:`EnvConfig`'s defaults (world ``"training"``, profile
    :data:`~torch_garl.sim.nomad.DEFAULT_PROFILE`). With one, its world and profile are kept unless
    ``world`` / ``profile`` are given, which replace them. ``overrides`` are further
    :class:`EnvConfig` fields (e.g. ``failure_k=5``), each replacing the config's; an unknown one
    is a :class:`ConfigError`.
    """
    names = {f.name for f in dataclasses.fields(EnvConfig)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ConfigError(f"make_env: unknown option {unknown[0]!r}; EnvConfig fields: {', '.join(sorted(names))}")
    base = EnvConfig() if config is None else config
    given = dict(overrides)
    if world is not None:
        given["world"] = [str(w) for w in world] if isinstance(world, (list, tuple)) else str(world)
    if profile is not None:
        given["profile"] = profile
    return dataclasses.replace(base, **given)


class ShapedReward(Transform):
    """Ours (``env.reward_shaping``, issue 22; ``env.front_shaping``, issue 30): the learners' reward
    graded inside the band. Where the paper's r is 0, the reward becomes

        -scale · |d_right - target| / (d_max - d_min) - front · max(0, clearance - d_front) / (clearance - d_front_min),

    so that of the many tables that keep the robot in the band, the one that keeps it near ``target``
    and turns away from a wall ahead before it is near (``clearance``) learns the highest values. Out
    of the band r stays -1. Only the learners' env carries it
    (:func:`~torch_garl.perception.build.make_learner_env`): failures come from the env's own r, and
    tests are scored with the paper's r."""

    def __init__(self, scale: float, target: float, d_min: float, d_max: float, front: float = 0.0,
                 clearance: float = 1.0, d_front_min: float = 0.30):
        super().__init__(in_keys=["reward", "d_right", "d_front"], out_keys=["reward"])
        self.scale, self.target, self.width = float(scale), float(target), float(d_max - d_min)
        self.front, self.clearance, self.front_width = float(front), float(clearance), float(clearance - d_front_min)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        r, d = next_tensordict.get("reward"), next_tensordict.get("d_right")
        graded = -self.scale * (d - self.target).abs() / self.width
        if self.front > 0:  # a wall ahead nearer than the clearance
            near = (self.clearance - next_tensordict.get("d_front")).clamp(min=0)
            graded = graded - self.front * near / self.front_width
        next_tensordict.set("reward", torch.where(r == 0, graded.to(r.dtype), r))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset  # a reset has no reward
