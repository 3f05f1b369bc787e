"""Sonar data collection (protocol §2, §8): the scripted wall follower, with bursts of random actions,
drives robots close to the walls of a world and every reading is kept with its pose."""

from __future__ import annotations

import numpy as np
import torch

from ..rules.controllers import WallFollower
from ..rules.env import Nomad200Env, env_config
from ..rules.policy import ControllerPolicy
from ..sim.nomad import DEFAULT_PROFILE, SONARS

__all__ = ["collect_sonar"]


def collect_sonar(world: str | list[str] = "training", steps: int = 20000, robots: int = 16, perturb: float = 0.05,
                  burst: tuple[int, int] = (3, 8), profile: str = DEFAULT_PROFILE,
                  seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Return (sonar [N, 16] metres, pose [N, 3]) with N = ``steps`` readings from ``robots`` robots
    run side by side (each robot contributes ``ceil(steps / robots)`` consecutive readings). ``world``
    is a world, or a world set (a list, or a folder of world files): each robot starts in a room drawn
    at random and stays there.

    Each robot follows the wall with :class:`~torch_garl.rules.controllers.WallFollower`; with probability
    ``perturb`` per step it starts a burst of ``burst`` = (shortest, longest) steps of one random
    action, so the data also hold the situations just off the follower's line (heading away from or
    into the wall, corners taken badly) that a learner meets."""
    robots = max(1, min(robots, steps))
    env = Nomad200Env(env_config(world, profile), batch_size=(robots,) if robots > 1 else (), seed=seed)
    policy = ControllerPolicy(WallFollower(limit=env.omega_limit), env.action_values, perturb=perturb, burst=burst,
                              seed=seed)
    per_robot = -(-steps // robots)
    with torch.no_grad():
        td = env.rollout(per_robot, policy, break_when_any_done=False)
    sonar = td.get(("next", "sonar")).reshape(-1, SONARS)[:steps].numpy()
    pose = td.get(("next", "pose")).reshape(-1, 3)[:steps].numpy()
    return sonar, pose
