"""The proof that a world can be done (protocol §1, worlds): a controller shipped with the project drives
it from every start pose for 10 simulated minutes (2,000 steps) without a failure, ideal sonar.

``prove_world`` runs one robot per start pose, side by side, under the task's own failure and restart
rules (protocol §3) and returns one row per start pose: failures, steps, the first failure's step and
place, and the verdict. The controllers (``CONTROLLERS``):

| name | controller |
|---|---|
| ``nearest`` | :class:`~torch_garl.rules.controllers.NearestWallFollower`: the proof's controller (default) |
| ``wall`` | :class:`~torch_garl.rules.controllers.WallFollower`: the scripted follower that collects the SOM data |
| ``fuzzy`` | the support module's fuzzy controller alone, alpha · theta_fuzzy (``configs/fuzzy.yaml``) |
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..errors import ConfigError
from ..perception.build import make_env
from ..rules.advice import load_fuzzy_config, make_advice
from ..rules.controllers import NearestWallFollower, WallFollower
from ..rules.policy import ConstantPolicy, ControllerPolicy
from ..sim.nomad import minutes_to_steps
from ..sim.world import World, load_world

__all__ = ["CONTROLLERS", "PROOF_MINUTES", "Proof", "make_controller_env", "prove_world"]

CONTROLLERS = ("nearest", "wall", "fuzzy")
PROOF_MINUTES = 10.0  # simulated minutes per start pose (protocol §7's 2,000 steps)


@dataclass
class Proof:
    """The outcome of :func:`prove_world` for one world: one row per start pose."""

    world: str
    controller: str
    profile: str
    minutes: float
    steps: int
    poses: list[dict] = field(default_factory=list)

    @property
    def failures(self) -> int:
        return sum(p["failures"] for p in self.poses)

    @property
    def feasible(self) -> bool:
        """No failure from any start pose (the proof holds)."""
        return self.failures == 0

    @property
    def failures_per_10min(self) -> float:
        return 10.0 * self.failures / (self.minutes * max(len(self.poses), 1))

    def as_dict(self) -> dict:
        return {"world": self.world, "controller": self.controller, "profile": self.profile, "minutes": self.minutes,
                "steps": self.steps, "failures": self.failures, "failures_per_10min": self.failures_per_10min,
                "feasible": self.feasible, "per_start_pose": self.poses}


def make_controller_env(world: str | Path, controller: str = "nearest", alpha: float = 1.0,
                        profile: str = "ideal", seed: int = 0, fuzzy: str | None = None):
    """(env, policy): a bare env with one robot per start pose of ``world`` and a shipped controller."""
    if controller not in CONTROLLERS:
        raise ConfigError(f"controller: expected one of {', '.join(CONTROLLERS)}, found {controller!r}")
    k = len(load_world(world).start_poses)
    advice = make_advice((alpha,), load_fuzzy_config(fuzzy)) if controller == "fuzzy" else ()
    env = make_env(world, batch_size=(k,), profile=profile, seed=seed, som=None, advice=advice)
    if controller == "fuzzy":  # the env's one advice action: alpha · theta_fuzzy every step
        return env, ConstantPolicy(env.n_base_actions)
    follower = NearestWallFollower if controller == "nearest" else WallFollower
    return env, ControllerPolicy(follower(limit=env.omega_limit), env.action_values)


@torch.no_grad()
def prove_world(world: str | Path | World, controller: str = "nearest", minutes: float = PROOF_MINUTES,
                profile: str = "ideal", alpha: float = 1.0, seed: int = 0, fuzzy: str | None = None) -> Proof:
    """Drive ``world`` with ``controller`` from each start pose for ``minutes`` (robot k starts at start
    pose k; a failure restarts it by the task's rule and it carries on). Each row of ``poses``:
    ``start_pose`` (x, y m, heading deg), ``failures``, ``steps``, ``first_failure_step`` and
    ``first_failure_at`` (x, y; None without a failure), ``verdict`` ("ok" or "fails")."""
    w = load_world(world)
    source = w.source if isinstance(world, World) else world  # the env loads its world by name or path
    env, policy = make_controller_env(source, controller, alpha=alpha, profile=profile, seed=seed, fuzzy=fuzzy)
    steps = minutes_to_steps(minutes, env.config.control_period)
    starts = torch.as_tensor(w.start_poses, dtype=torch.float32)
    td0 = env.reset(pose=starts)
    traj = env.rollout(steps, policy, auto_reset=False, tensordict=td0, break_when_any_done=False)
    failure = traj.get(("next", "failure")).squeeze(-1).numpy()  # [K, T]
    where = traj.get(("next", "pose")).numpy()[..., :2]  # [K, T, 2]
    name = controller if controller != "fuzzy" else f"fuzzy (alpha {alpha:g})"
    proof = Proof(world=w.name, controller=name, profile=profile, minutes=minutes, steps=steps)
    for k, start in enumerate(w.start_poses):
        hits = np.flatnonzero(failure[k])
        first = int(hits[0]) + 1 if len(hits) else None
        proof.poses.append({
            "start_pose": [round(float(start[0]), 3), round(float(start[1]), 3), round(float(np.degrees(start[2])), 1)],
            "failures": int(len(hits)),
            "steps": int(failure.shape[1]),
            "first_failure_step": first,
            "first_failure_at": None if first is None else [round(float(v), 3) for v in where[k, first - 1]],
            "verdict": "ok" if len(hits) == 0 else "fails",
        })
    return proof
