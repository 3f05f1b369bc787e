"""The test of SPEC §7: a final greedy policy runs in the testing world for 10 simulated minutes
from each of its start poses, without learning, and is scored."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .config import RunConfig
from .errors import ConfigError
from .runs import RunDir, atomic_write_text

__all__ = ["ActionTablePolicy", "test_policy", "evaluate_run", "evaluate_fuzzy"]


class ActionTablePolicy(TensorDictModuleBase):
    """A fixed policy: action = table[state] (e.g. the greedy table of a finished run)."""

    in_keys = ["state"]
    out_keys = ["action"]

    def __init__(self, table: torch.Tensor):
        super().__init__()
        self.register_buffer("table", torch.as_tensor(table, dtype=torch.long))

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set("action", self.table[td.get("state")])
        return td


@torch.no_grad()
def test_policy(env, policy, minutes: float = 10.0, target: float = 0.5) -> tuple[dict, dict]:
    """Run ``policy`` in ``env`` (batched, one robot per start pose of its world) for ``minutes``
    from each start pose; failures restart the robot as in training. Returns (metrics, trajectories).

    Metrics, over all start poses and per pose: failures per 10 min, fraction of steps with r = 0,
    mean |d_right − D*|, bumper contacts, metres travelled while r = 0 ("along walls").
    """
    base = env.base_env if hasattr(env, "base_env") else env
    starts = torch.as_tensor(base.world.start_poses, dtype=torch.float32)
    steps = int(round(minutes * 60.0 / base.config.control_period))
    td0 = env.reset(pose=starts)
    traj = env.rollout(steps, policy, auto_reset=True, tensordict=td0, break_when_any_done=False)
    nxt = traj.get("next")
    reward = nxt.get("reward").squeeze(-1).numpy()  # [K, T]
    failure = nxt.get("failure").squeeze(-1).numpy()
    bumper = nxt.get("bumper").squeeze(-1).numpy()
    d_right = nxt.get("d_right").squeeze(-1).numpy()
    step_len = base.config.linear_velocity * base.config.control_period
    per10 = 10.0 / minutes
    per_pose = []
    for k in range(len(starts)):
        per_pose.append({
            "start_pose": [round(float(v), 4) for v in starts[k].tolist()],
            "failures_per_10min": float(failure[k].sum() * per10),
            "fraction_r0": float((reward[k] == 0).mean()),
            "mean_abs_d_right_error": float(np.abs(d_right[k] - target).mean()),
            "bumper_contacts": int(bumper[k].sum()),
            "metres_along_walls": float((reward[k] == 0).sum() * step_len),
        })
    metrics = {
        "world": base.world.name,
        "minutes_per_start": minutes,
        "start_poses": len(starts),
        "failures_per_10min": float(failure.sum() * per10 / len(starts)),
        "fraction_r0": float((reward == 0).mean()),
        "mean_abs_d_right_error": float(np.abs(d_right - target).mean()),
        "bumper_contacts": int(bumper.sum()),
        "metres_along_walls": float((reward == 0).sum() * step_len),
        "per_start_pose": per_pose,
    }
    trajectories = {
        "pose": traj.get("pose").numpy(), "next_pose": nxt.get("pose").numpy(), "sonar": traj.get("sonar").numpy(),
        "action": traj.get("action").numpy(), "reward": reward, "failure": failure, "bumper": bumper,
    }
    return metrics, trajectories


def evaluate_run(run: str | Path, world: str | None = None, minutes: float | None = None) -> tuple[dict, Path]:
    """Test the final policy of run directory ``run`` (SPEC §7); writes ``eval_<world>.json`` and the
    trajectories ``eval_<world>.npz`` there (``eval_<world>_<minutes>min.*`` for ``minutes`` other than
    the config's ``test.minutes``). Returns (metrics, json path)."""
    from .export import read_policy_file
    from .learners.base import make_advice_blocks, make_learner_env
    from .som import load_som
    from .errors import RunDirError

    rd = RunDir(run)
    cfg: RunConfig = rd.read_config()
    if not rd.policy_file.exists():
        raise RunDirError(f"{rd.path}: no final policy (policy.pt); has the run finished?")
    if cfg.learner == "dqn":
        from .baselines import DQNGreedyPolicy, load_dqn_policy

        policy = DQNGreedyPolicy(load_dqn_policy(rd.policy_file))
    else:
        tensors, _ = read_policy_file(rd.policy_file)
        policy = ActionTablePolicy(tensors["greedy"])
    som = load_som(rd.path / "som.pt") if (rd.path / "som.pt").exists() else load_som(cfg.som)
    world = world or cfg.test.world
    if minutes is not None and not (math.isfinite(minutes) and minutes > 0):
        raise ConfigError(f"minutes: expected simulated minutes per start pose > 0, found {minutes}")
    minutes = cfg.test.minutes if minutes is None else minutes
    other = None if minutes == cfg.test.minutes else minutes  # not the standard test: another file name
    env_probe = make_learner_env(cfg, som, make_advice_blocks(cfg), world=world)
    k = len(env_probe.base_env.world.start_poses)
    env = make_learner_env(cfg, som, make_advice_blocks(cfg), batch_size=(k,), seed_offset=7919, world=world)
    metrics, traj = test_policy(env, policy, minutes=minutes)
    metrics["run"] = str(rd.path)
    from .trajectory import save_trajectory

    # the trajectories first: eval_<world>.json, written last and atomically, means the test is complete
    save_trajectory(rd.eval_file(world, other, ".npz"), traj, {"world": world, "run": str(rd.path), "policy": "greedy"})
    out = atomic_write_text(rd.eval_file(world, other), json.dumps(metrics, indent=2))
    return metrics, out


def evaluate_fuzzy(alpha: float = 1.0, world: str = "testing", minutes: float = 10.0, out: str | Path | None = None,
                   profile: str = "noisy", seed: int = 0, fuzzy: str | None = None) -> tuple[dict, Path | None]:
    """The SPEC §7 test of the support module's fuzzy controller alone (alpha x theta_fuzzy every step)."""
    from .advice import load_fuzzy_config, make_advice
    from .env import make_env
    from .policy import ConstantPolicy
    from .sim.world import load_world

    k = len(load_world(world).start_poses)
    env = make_env(world, batch_size=(k,), profile=profile, seed=seed, som=None,
                   advice=make_advice((alpha,), load_fuzzy_config(fuzzy)))
    metrics, traj = test_policy(env, ConstantPolicy(env.n_base_actions), minutes=minutes)
    metrics["policy"] = f"fuzzy controller alone, alpha {alpha:g}"
    if out is None:
        return metrics, None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"eval_{Path(world).stem}.json"
    from .trajectory import save_trajectory

    save_trajectory(out / f"eval_{Path(world).stem}.npz", traj, {"world": world, "policy": metrics["policy"]})
    atomic_write_text(path, json.dumps(metrics, indent=2))
    return metrics, path
