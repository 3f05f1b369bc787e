"""The wall-following task (protocol §3): reinforcement, failure and the restart pose.

Time convention: p_0 is the pose at a start, p_t the pose after step t; the reward r_t and the
bumper flag of step t are read at p_t. A failure at step t ends a *failing sequence* that began at
step b (b = t - k + 1 for k consecutive negatives; b = t for a bumper contact that is not part of
such a run). The restart pose is p_{b - back}, or the oldest pose kept if the robot has not
travelled that far.

After a restart the robot's path is the path that led to the restart pose: the failed tail is
dropped and the history up to p_{b - back} is kept (:meth:`FailureMonitor.resume`). So a robot that
fails again soon after a restart goes back further along the same path, instead of being put back
at the same hopeless pose for ever. ``history`` bounds how far back that can reach.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import EnvConfig
from ..sim.nomad import FRONT_SONARS, RIGHT_SONARS

__all__ = ["TaskConfig", "wall_distances", "reinforcement", "FailureMonitor"]


@dataclass(frozen=True)
class TaskConfig:
    """Thresholds of protocol §3 (sonar readings in metres, measured from the transducer). The defaults
    are :class:`~torch_garl.config.EnvConfig`'s (their one place); the env passes its config's values."""

    d_right_min: float = EnvConfig.d_right_min  # closer than this to the right wall: r = -1
    d_right_max: float = EnvConfig.d_right_max  # farther than this from the right wall: r = -1
    d_front_min: float = EnvConfig.d_front_min  # closer than this to a wall ahead: r = -1
    k: int = EnvConfig.failure_k  # consecutive negative reinforcements that make a failure
    back: int = EnvConfig.restart_back  # the restart pose is this many steps before the failing sequence began
    history: int = EnvConfig.restart_history  # poses kept per robot (how far back repeated restarts can go)


def wall_distances(sonar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``d_right`` = min(sonar 11, 12, 13) (:data:`~torch_garl.sim.nomad.RIGHT_SONARS`) and ``d_front`` =
    min(sonar 15, 0, 1) (:data:`~torch_garl.sim.nomad.FRONT_SONARS`), each [...]."""
    return sonar[..., RIGHT_SONARS].min(-1), sonar[..., FRONT_SONARS].min(-1)


def reinforcement(d_right: np.ndarray, d_front: np.ndarray, cfg: TaskConfig) -> np.ndarray:
    """r [...] = -1 when too close to / too far from the right wall or too close ahead, else 0."""
    bad = (d_right < cfg.d_right_min) | (d_right > cfg.d_right_max) | (d_front < cfg.d_front_min)
    return -bad.astype(np.float64)


class FailureMonitor:
    """Per-robot run of negative reinforcements and pose history, for B robots.

    ``restart(index, poses)`` starts robots afresh at ``poses``; ``update(r, bumper, poses)``
    records step t and returns (failure [B] bool, restart pose [B, 3]) — the restart pose is only
    meaningful where failure is True; ``resume(index)`` continues robots from the restart pose of
    their last failure, keeping the history that led there.
    """

    def __init__(self, batch: int, cfg: TaskConfig):
        self.cfg = cfg
        self.batch = batch
        self.horizon = max(cfg.history, cfg.back + cfg.k + 2)
        self.history = np.zeros((batch, self.horizon, 3))
        self.t = np.zeros(batch, dtype=np.int64)  # index of the current pose
        self.first = np.zeros(batch, dtype=np.int64)  # index of the oldest pose of this path
        self.negatives = np.zeros(batch, dtype=np.int64)
        self.restart_index = np.zeros(batch, dtype=np.int64)
        self._rows = np.arange(batch)

    def restart(self, index: np.ndarray, poses: np.ndarray) -> None:
        index = np.asarray(index, dtype=np.int64)
        self.t[index] = 0
        self.first[index] = 0
        self.negatives[index] = 0
        self.history[index, 0] = poses

    def resume(self, index: np.ndarray) -> None:
        index = np.asarray(index, dtype=np.int64)
        self.t[index] = self.restart_index[index]
        self.negatives[index] = 0

    def rewind(self, index: np.ndarray, steps: int) -> np.ndarray:
        """Move robots ``index`` back ``steps`` along their path (no further than its oldest pose);
        returns the poses [n, 3] they are back at."""
        index = np.asarray(index, dtype=np.int64)
        oldest = np.maximum(self.first[index], self.t[index] - self.horizon + 1)
        self.t[index] = np.maximum(self.t[index] - steps, oldest)
        self.negatives[index] = 0
        return self.history[index, self.t[index] % self.horizon]

    _STATE = ("history", "t", "first", "negatives", "restart_index")

    def snapshot(self) -> dict[str, np.ndarray]:
        """The monitor's state (pose history [B, H, 3], counters [B])."""
        return {k: getattr(self, k).copy() for k in self._STATE}

    def restore(self, index: np.ndarray, state: dict[str, np.ndarray]) -> None:
        """Load rows of a :meth:`snapshot` (n rows) into robots ``index`` [n]."""
        for k in self._STATE:
            getattr(self, k)[index] = state[k]

    def update(self, r: np.ndarray, bumper: np.ndarray, poses: np.ndarray,
               still: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Record step t of every robot (``still`` [B] bool: robots that take no step, whose state stays as
        it is; their returned flags and poses are meaningless)."""
        cfg, H = self.cfg, self.horizon
        if still is not None:  # (what this update changes of them: the counters and one slot of the history)
            kept = (self.t[still], self.first[still], self.negatives[still], self.restart_index[still])
            slot = (kept[0] + 1) % H
            kept_poses = self.history[still, slot]
        self.t += 1
        self.history[self._rows, self.t % H] = poses
        negatives = np.where(r < 0, self.negatives + 1, 0)
        failure = (negatives >= cfg.k) | bumper
        # the failing sequence began at step t - run + 1 (run >= 1); the restart pose is back before it
        oldest = np.maximum(self.first, self.t - H + 1)
        run = np.minimum(np.maximum(negatives, 1), cfg.k)  # (np.clip's Python wrapper costs three times as much)
        j = np.maximum(self.t - run + 1 - cfg.back, oldest)
        self.restart_index = np.where(failure, j, self.restart_index)
        self.first = oldest
        restart_pose = self.history[self._rows, j % H]
        self.negatives = np.where(failure, 0, negatives)
        if still is not None:
            self.history[still, slot] = kept_poses
            self.t[still], self.first[still], self.negatives[still], self.restart_index[still] = kept
        return failure, restart_pose
