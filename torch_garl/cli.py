"""The ``torch-garl`` command line: thin subcommands over the library."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

from .errors import TorchGarlError

__all__ = ["main", "build_parser"]


def _policy(name: str, env, seed: int, perturb: float):
    from .controllers import WallFollower
    from .policy import ConstantPolicy, ControllerPolicy, RandomPolicy

    if name == "random":
        return RandomPolicy(env.n_actions, seed=seed)
    if name == "straight":
        return ConstantPolicy(int(env.action_values.abs().argmin()))
    if name == "wall":
        return ControllerPolicy(WallFollower(limit=env.omega_limit), env.action_values, perturb=perturb, seed=seed)
    raise TorchGarlError(f"--policy: unknown policy {name!r}")


def cmd_worlds(args) -> int:
    from .sim.world import available_worlds, load_world

    for name in available_worlds():
        world = load_world(name)
        print(f"{name:10s} {len(world.segments):3d} segments, {len(world.start_poses)} start poses. {world.description}")
    return 0


def cmd_drive(args) -> int:
    from .env import make_env
    from .trajectory import record, save_trajectory

    env = make_env(args.world, profile=args.profile, seed=args.seed)
    policy = _policy(args.policy, env, args.seed, args.perturb)
    traj = record(env, policy, args.steps)
    meta = {"world": str(args.world), "profile": args.profile, "seed": args.seed, "policy": args.policy,
            "steps": args.steps}
    out = save_trajectory(args.out, traj, meta)
    n_fail = int(traj["failure"].sum())
    ok = float((traj["reward"] == 0).mean())
    print(f"drove {args.steps} steps ({args.steps * env.config.control_period / 60:.1f} simulated min) in "
          f"{args.world} with policy {args.policy}: {n_fail} failures, r = 0 on {ok:.1%} of steps -> {out}")
    if args.png:
        from .render import render_png

        render_png(args.png, env.world, [traj], title=f"{args.world}: {args.policy} policy, {args.steps} steps",
                   sonar=env.sim_config.sonar)
        print(f"rendered -> {args.png}")
    return 0


def cmd_render(args) -> int:
    from .render import render_png
    from .sim.simulator import SimConfig
    from .sim.world import load_world
    from .trajectory import load_trajectory

    trajectories, title = [], None
    world_name = args.world
    if args.trajectory:
        traj, meta = load_trajectory(args.trajectory)
        world_name = world_name or meta.get("world")
        trajectories.append(traj)
        title = f"{world_name}: {meta.get('policy', 'trajectory')} ({len(traj['reward'])} steps)"
    if not world_name:
        raise TorchGarlError("render: give --world NAME or a --trajectory that names its world")
    world = load_world(world_name)
    out = render_png(args.out, world, trajectories, title=title, sonar=SimConfig().sonar)
    print(f"rendered {world.name} -> {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="torch-garl", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="log INFO messages")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("worlds", help="list the shipped worlds")
    p.set_defaults(func=cmd_worlds)

    p = sub.add_parser("drive", help="record a rollout of a simple policy to an .npz file")
    p.add_argument("--world", default="training", help="world name or YAML path (default: training)")
    p.add_argument("--steps", type=int, default=1000, help="control steps of 0.3 s (default: 1000)")
    p.add_argument("--policy", choices=["random", "straight", "wall"], default="wall")
    p.add_argument("--perturb", type=float, default=0.0, help="wall policy: probability of a random action")
    p.add_argument("--profile", choices=["ideal", "noisy"], default="noisy")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="trajectory file (.npz)")
    p.add_argument("--png", help="also render the drive to this PNG")
    p.set_defaults(func=cmd_drive)

    p = sub.add_parser("render", help="draw a world and a recorded trajectory to a PNG")
    p.add_argument("--world", help="world name or YAML path (default: the trajectory's world)")
    p.add_argument("--trajectory", help="a trajectory written by `torch-garl drive`")
    p.add_argument("--out", required=True, help="PNG file")
    p.set_defaults(func=cmd_render)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
    try:
        return int(args.func(args) or 0)
    except TorchGarlError as exc:
        print(f"torch-garl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"torch-garl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
