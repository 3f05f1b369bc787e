"""The torch-garl command line: thin subcommands over the library.

Imports no torch at the top (tests/test_cli_startup.py): each command loads its modules when it runs, so
that ``--version``, every ``--help``, ``config show`` of a run config and argument errors answer at once.
"""

from __future__ import annotations

import argparse
import gc
import logging
import math
import os
import sys
from pathlib import Path

from .config import COMPARE_BATCH
from .errors import ConfigError, TorchGarlError
from .sim.nomad import DEFAULT_PROFILE, SONAR_PROFILES, steps_to_minutes

__all__ = ["main", "build_parser"]


def _check_probability(option: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:  # NaN fails too
        raise ConfigError(f"{option}: expected a probability in [0, 1], found {value:g}")


def _policy(name: str, env, seed: int, perturb: float):
    from .rules.controllers import NearestWallFollower, WallFollower
    from .rules.policy import ConstantPolicy, ControllerPolicy, RandomPolicy

    if name == "fuzzy":  # the env was built with one advice block: always take its action
        return ConstantPolicy(env.n_base_actions)
    if name == "random":
        return RandomPolicy(env.n_actions, seed=seed)
    if name == "straight":
        return ConstantPolicy(int(env.action_values.abs().argmin()))
    if name in ("wall", "nearest"):
        follower = WallFollower if name == "wall" else NearestWallFollower
        return ControllerPolicy(follower(limit=env.omega_limit), env.action_values, perturb=perturb, seed=seed)
    raise TorchGarlError(f"--policy: unknown policy {name!r}")


def cmd_worlds(args) -> int:
    """``worlds`` and ``worlds list``: the shipped worlds; ``worlds check`` / ``worlds generate``."""
    if getattr(args, "worlds_command", None) == "check":
        return cmd_worlds_check(args)
    if getattr(args, "worlds_command", None) == "generate":
        return cmd_worlds_generate(args)
    if getattr(args, "worlds_command", None) == "corners":
        return cmd_worlds_corners(args)
    from .sim.world import available_worlds, load_world

    for name in available_worlds():
        world = load_world(name)
        print(f"{name:10s} {len(world.segments):3d} segments, {len(world.start_poses)} start poses. {world.description}")
    return 0


def _check_minutes(option: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{option}: expected simulated minutes per start pose > 0, found {value:g}")


def cmd_worlds_check(args) -> int:
    from .sim.world import available_worlds, load_world
    from .worlds.feasibility import prove_world

    _check_minutes("--minutes", args.minutes)
    names = args.worlds or available_worlds()
    worlds = [load_world(n) for n in names]  # every world valid before any proof runs
    feasible = True
    for name, world in zip(names, worlds):
        proof = prove_world(world, controller=args.controller, minutes=args.minutes, profile=args.profile,
                            alpha=args.alpha, fuzzy=args.fuzzy)
        print(f"{world.name} ({name}): {proof.controller} controller, {proof.profile} sonar, {proof.minutes:g} min "
              f"({proof.steps} steps) per start pose")
        for k, row in enumerate(proof.poses):
            x, y, h = row["start_pose"]
            where = "" if row["first_failure_at"] is None else (
                f", first at step {row['first_failure_step']} at ({row['first_failure_at'][0]:.2f}, "
                f"{row['first_failure_at'][1]:.2f})")
            print(f"  start pose {k} ({x:g}, {y:g}, {h:g} deg): {row['failures']} failures in {row['steps']} steps"
                  f"{where}: {row['verdict']}")
        verdict = "feasible" if proof.feasible else f"NOT proved ({proof.failures_per_10min:.1f} failures per 10 min)"
        print(f"  {world.name}: {verdict}")
        feasible &= proof.feasible
    return 0 if feasible else 1


def _output_folder(path: str) -> Path:
    """``--out`` as a folder to write rooms into: refused when a file stands there."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    return out


def cmd_worlds_generate(args) -> int:
    from .config import check_seed
    from .worlds.worldgen import generate_suite

    check_seed(args.seed, "--seed")
    if args.count < 1:
        raise ConfigError(f"--count: expected an integer >= 1, found {args.count}")
    _check_minutes("--proof-minutes", args.proof_minutes)
    if not (math.isfinite(args.chamfer) and 0 <= args.chamfer <= 0.5):
        raise ConfigError(f"--chamfer: expected metres in [0, 0.5], found {args.chamfer}")
    out = _output_folder(args.out)
    if out.is_dir() and any(out.iterdir()):
        if not args.overwrite:
            raise ConfigError(f"--out {out}: folder is not empty (give --overwrite to replace its rooms)")
        for old in [*out.glob("room-*.yaml"), *out.glob("room-*.png"), out / "suite.json"]:
            if old.exists():
                old.unlink()

    def show(info: dict) -> None:
        proof = info.get("proof", {})
        print(f"{info['file']}: {info['name']}, attempt {info['attempt']}, {proof.get('failures', '?')} failures in "
              f"{proof.get('minutes', 0):g} min per start pose ({proof.get('controller', '')}, {args.proof_profile} sonar); "
              + "; ".join(info["features"]), flush=True)

    rooms = generate_suite(args.seed, out, args.count, render=args.render, minutes=args.proof_minutes, progress=show,
                           proof_seeds=args.proof_seeds,
                           profile=args.proof_profile, chamfer_m=args.chamfer)
    print(f"{len(rooms)} rooms of seed {args.seed} -> {out} (suite.json lists them)")
    return 0


def cmd_worlds_corners(args) -> int:
    from .worlds.corners import corner_suite, parse_angles

    angles = parse_angles(args.angles)
    _check_minutes("--proof-minutes", args.proof_minutes)
    if not (math.isfinite(args.arm) and 3.0 <= args.arm <= 20.0):
        raise ConfigError(f"--arm: expected metres in [3, 20], found {args.arm}")
    out = _output_folder(args.out)
    if out.is_dir() and any(out.glob("corner-*.yaml")) and not args.overwrite:
        raise ConfigError(f"--out {out}: holds corner rooms already (give --overwrite to replace them)")

    def show(info: dict) -> None:
        p = info["proof"]
        print(f"{info['file']}: {info['angle_deg']:g} deg, {p['failures']} failures of the proof's controller in "
              f"{p['minutes']:g} min per start pose x {p['noise_seeds']} noise seeds ({p['profile']} sonar): "
              f"{'proved' if p['feasible'] else 'NOT proved'}", flush=True)

    rooms = corner_suite(angles, out, arm=args.arm, minutes=args.proof_minutes, profile=args.proof_profile,
                         proof_seeds=args.proof_seeds, progress=show)
    proved = sum(r["proof"]["feasible"] for r in rooms)
    print(f"{len(rooms)} corner rooms -> {out} ({proved} proved; corners.json lists them)")
    return 0


def cmd_drive(args) -> int:
    from .sim.worldfiles import check_world_spec

    check_world_spec(args.world)  # an unknown world is refused before torch is loaded
    from .config import check_seed
    from .files.trajectory import check_trajectory_path, record, save_trajectory
    from .perception.build import make_env

    check_seed(args.seed, "--seed")
    _check_probability("--perturb", args.perturb)
    check_trajectory_path(args.out)  # before driving: a name save_trajectory would refuse
    advice = []
    if args.policy == "fuzzy":
        from .rules.advice import load_fuzzy_config, make_advice

        advice = make_advice((args.alpha,), load_fuzzy_config(args.fuzzy))
    env = make_env(args.world, profile=args.profile, seed=args.seed, som=None, advice=advice)
    policy = _policy(args.policy, env, args.seed, args.perturb)
    traj = record(env, policy, args.steps)
    meta = {"world": str(args.world), "profile": args.profile, "seed": args.seed, "policy": args.policy,
            "steps": args.steps}
    out = save_trajectory(args.out, traj, meta)
    n_fail = int(traj["failure"].sum())
    ok = float((traj["reward"] == 0).mean())
    print(f"drove {args.steps} steps ({steps_to_minutes(args.steps, env.config.control_period):.1f} simulated min) in "
          f"{args.world} with policy {args.policy}: {n_fail} failures, r = 0 on {ok:.1%} of steps -> {out}")
    if args.png:
        from .reports.render import render_png

        render_png(args.png, env.world, [traj], title=f"{env.world.name}: {args.policy} policy, {args.steps} steps",
                   sonar=env.sim_config.sonar)
        print(f"rendered -> {args.png}")
    return 0


def cmd_render(args) -> int:
    from .files.layout import read_run_config

    if args.run:
        read_run_config(args.run)  # a folder that holds no run is refused before torch is loaded
    from .files.trajectory import load_trajectory
    from .reports.render import render_png
    from .sim.simulator import SimConfig
    from .sim.world import load_world

    trajectories, title = [], None  # titles name the run or the policy, never a path of this machine
    world_name = args.world
    if args.run:
        from .reports.evaluate import render_run

        out, world = render_run(args.run, args.out, world=world_name)
        print(f"rendered {world.name} -> {out}")
        return 0
    if args.trajectory:
        traj, meta = load_trajectory(args.trajectory)
        world_name = world_name or meta.get("world")
        if traj["pose"].ndim == 3:  # a batched file ([B, T, ...], e.g. eval_testing.npz): one path per robot
            trajectories.extend({k: v[i] for k, v in traj.items()} for i in range(traj["pose"].shape[0]))
        else:
            trajectories.append(traj)
        title = f"{{world}}: {meta.get('policy', 'trajectory')} policy ({traj['pose'].shape[-2]} steps)"
    if not world_name:
        raise TorchGarlError("render: give --world NAME or a --trajectory that names its world")
    world = load_world(world_name)
    out = render_png(args.out, world, trajectories, title=title and title.replace("{world}", world.name),
                     sonar=SimConfig().sonar)
    print(f"rendered {world.name} -> {out}")
    return 0


def _progress(total: int, desc: str, unit: str = "it"):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, unit_scale=True, dynamic_ncols=True, leave=False)


def cmd_collect_sonar(args) -> int:
    from .config import check_seed
    from .perception.datasets import check_dataset_path, collect_sonar, save_sonar_dataset
    from .sim.world import world_label

    check_seed(args.seed, "--seed")
    _check_probability("--perturb", args.perturb)
    check_dataset_path(args.out)
    world = args.world[0] if len(args.world) == 1 else args.world
    sonar, pose = collect_sonar(world, args.steps, robots=args.robots, perturb=args.perturb,
                                burst=tuple(args.burst), profile=args.profile, seed=args.seed)
    out = save_sonar_dataset(args.out, sonar, pose)
    print(f"collected {len(sonar)} sonar readings in {world_label(world)} ({args.robots} robots, bursts of random actions "
          f"with probability {args.perturb}) -> {out}")
    return 0


def _load_data(args):
    from .perception.datasets import load_sonar_dataset

    data = load_sonar_dataset(args.data, ring=args.ring, skip_bad=args.skip_bad)
    if data.skipped:
        print(f"skipped {data.skipped} bad rows of {args.data}")
    return data


def cmd_som_train(args) -> int:
    from .config import load_config
    from .perception.som import SomConfig, TwoLayerSOM, save_som

    cfg = load_config(SomConfig, args.config, args.overrides) if args.config else SomConfig()
    if args.overrides and not args.config:
        from .config import apply_overrides

        cfg = apply_overrides(cfg, args.overrides)
    data = _load_data(args)
    som = TwoLayerSOM(cfg)
    if len(data) < som.min_samples:
        from .errors import DatasetError

        raise DatasetError(f"{args.data}: {len(data)} reading(s); training a SOM needs at least {som.min_samples}, "
                           f"one per unit of its largest map ({som.n_states} layer-2 states)")
    total = 3 * cfg.epochs * len(data)
    with _progress(total, "training SOM", "sample") as bar:
        som.fit(data.sonar, progress=bar.update)
    save_som(som, args.out, meta={"data": str(args.data), "ring": str(args.ring) if args.ring else None,
                                   "samples": len(data)})
    _print_eval(som.evaluate(data.sonar, data.labels))
    print(f"SOM ({som.n_states} states) trained on {len(data)} readings of {args.data} -> {args.out}")
    return 0


def _print_eval(figures: dict) -> None:
    keys = [m for m in ("front", "right", "features", "layer2") if f"{m}_qe" in figures]
    maps = [m.replace("layer2", "layer 2") for m in keys]
    rows = [
        ("samples", f"{figures['samples']:.0f}"),
        (f"quantisation error ({' / '.join(maps)})", " / ".join(f"{figures[f'{m}_qe']:.4f}" for m in keys)),
        (f"topographic error ({' / '.join(maps)})", " / ".join(f"{figures[f'{m}_te']:.4f}" for m in keys)),
        ("states used / dead units", f"{figures['states_used']:.0f} / {figures['dead_units']:.0f}"),
        ("state-occupancy entropy", f"{figures['entropy_bits']:.3f} bits ({figures['entropy_norm']:.3f} of the maximum)"),
    ]
    if "purity" in figures:
        rows.append(("label purity of the states", f"{figures['purity']:.4f}"))
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")


def cmd_som_eval(args) -> int:
    from .assets import som_path

    som_path(args.som)  # a SOM file that is not there is refused before torch is loaded
    from .perception.som import load_som

    som = load_som(args.som)
    data = _load_data(args)
    _print_eval(som.evaluate(data.sonar, data.labels))
    return 0


def cmd_som_plot(args) -> int:
    from .assets import som_path

    som_path(args.som)  # a SOM file that is not there is refused before torch is loaded
    from .perception.som import load_som
    from .reports.render import plot_som

    som = load_som(args.som)
    sonar = _load_data(args).sonar if args.data else None
    out = plot_som(som, args.out, sonar=sonar)
    print(f"plotted U-matrices and hit maps -> {out}")
    return 0


def cmd_som_build_default(args) -> int:
    from .config import check_seed
    from .perception.build import build_default_som
    from .perception.som import default_som_path

    check_seed(args.seed, "--seed")
    config = None
    if args.name != "default":  # a shipped mapper of its own config: configs/mappers/NAME.yaml
        from .config import load_config, mapper_config_path
        from .perception.som import SomConfig

        config = load_config(SomConfig, mapper_config_path(args.name))
    out = args.out or default_som_path(args.name)
    som = build_default_som(out, steps=args.steps, seed=args.seed, config=config)
    print(f"{args.name} SOM ({som.n_states} states) -> {out}")
    if not args.out:  # no --out: the file `som: NAME` loads, inside the installed package
        print(f"(no --out: this replaced the shipped {args.name!r} SOM inside the installed torch_garl package; every "
              f"run with som: {args.name} now uses it. Reinstall torch_garl to get the shipped one back.)")
    return 0


def cmd_som_capacity(args) -> int:
    from .assets import som_path

    som_path(args.som)  # a SOM file that is not there is refused before torch is loaded
    from tqdm import tqdm

    from .config import check_seed
    from .perception.som import load_som
    from .reports.capacity import capacity, capacity_table, expand_worlds, write_capacity

    check_seed(args.seed, "--seed")
    _check_minutes("--minutes", args.minutes)
    import torch

    torch.set_num_threads(1)  # small matrix products, one robot batch: more threads only wait on each other
    som = load_som(args.som)
    data, worlds = expand_worlds(args.data_worlds, "--data-worlds"), expand_worlds(args.worlds, "--worlds")
    with tqdm(total=len(data) + 2, unit="step", desc="capacity", dynamic_ncols=True, file=sys.stderr) as bar:
        def step(message: str) -> None:
            bar.set_postfix_str(message, refresh=False)
            bar.update()

        report = capacity(som, worlds, data, profile=args.profile, minutes=args.minutes, steps=args.steps,
                          seed=args.seed, progress=step)
    print(capacity_table(report, args.som), end="")
    if args.out:
        paths = write_capacity(report, args.out, args.som)
        print(f"-> {paths['table']}, {paths['json']}")
    return 0


class _Bar:
    """A tqdm bar in robot-minutes, fed by a learner's progress callback. The bar is drawn at the first
    report, once the run has started: a run refused before (its directory, a world, a file) prints its
    one error line alone."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.bar = None
        self.last = 0

    def _open(self):
        from tqdm import tqdm

        cfg = self.cfg  # (a committee: its members' budgets together)
        total = round(steps_to_minutes(cfg.convergence.max_steps * cfg.committee, cfg.env.control_period), 1)
        self.bar = tqdm(total=total, unit="robot-min", dynamic_ncols=True,
                        desc=f"{cfg.learner} {'committee ' if cfg.committee > 1 else ''}seed {cfg.seed}", bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} {unit} "
                        "[{elapsed}<{remaining}{postfix}]")

    def __call__(self, steps: int, figures: dict) -> None:
        if self.bar is None:
            self._open()
        if steps - self.last >= 100 or not figures:
            self.bar.n = round(steps_to_minutes(steps, self.cfg.env.control_period), 1)
            self.bar.set_postfix(figures, refresh=False)
            self.bar.refresh()
            self.last = steps

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _print_summary(summary: dict, run: str) -> None:
    rows = [("learner", summary["learner"]), ("seed", summary["seed"]), ("converged", summary["converged"]),
            ("learning time", f"{summary['learning_time_min']:.2f} simulated min" if summary["converged"]
             else f"not converged ({summary['minutes']:.1f} min used)"),
            ("steps", summary["steps"]), ("wall time", f"{summary['wall_s']:.1f} s"),
            ("robot-steps / s", summary["steps_per_s"])]
    rows += [(k.replace("_", " "), v) for k, v in summary.items()
             if k not in {"learner", "seed", "converged", "learning_time_min", "minutes", "steps", "wall_s",
                          "steps_per_s", "stopped", "from"}]
    if summary.get("from"):
        f = summary["from"]
        rows.append(("started from", f"{f['run']} ({f['learner']}, {f['steps']} steps in {f['world']}; copied "
                                     f"{', '.join(f['copied'])})"))
    if summary.get("stopped"):
        rows.append(("stopped", f"yes: resume with torch-garl train --resume {run}"))
    width = max(len(str(k)) for k, _ in rows)
    print("\n".join(f"{k:<{width}}  {v}" for k, v in rows))


def _finished_run(run: str, summary: dict) -> int:
    """``train --resume`` of a finished run: say so, with its summary; a damaged checkpoint is still an error."""
    from .files.runs import RunDir

    _print_summary(summary, run)
    print(f"run directory: {run} (finished already: nothing to resume)")
    rd = RunDir(run)
    if rd.read_config().committee == 1:  # (a committee keeps no checkpoint of its own, only its members')
        rd.load_checkpoint()  # a missing or damaged checkpoint: a CheckpointError naming it
    return 0


def _check_run_inputs(cfg, som: bool = True) -> None:
    """Refuse, before torch is loaded, a run config whose worlds (training, test) or SOM (``som``) name
    no file: the checks of :mod:`torch_garl.sim.worldfiles` and :func:`torch_garl.assets.som_path`."""
    from .assets import som_path
    from .sim.worldfiles import check_world_spec

    for world in (cfg.env.world, cfg.test.world):
        check_world_spec(world)
    if som:
        som_path(cfg.som)


def _one_thread() -> None:
    """One torch thread for a run, as ``compare`` runs each: a learner's tensors are small (one robot, a
    GA population, DQN's 64-wide network), so more threads only wait on each other (DQN steps about ten
    times slower on two busy cores)."""
    import torch

    torch.set_num_threads(1)


def cmd_train(args) -> int:
    # the inputs are checked before torch is loaded (config, assets, files.layout and sim.worldfiles
    # import no torch), so that a refusal answers at once; the learners come after
    from .config import RunConfig, apply_overrides, load_config
    from .files.layout import already_a_run, holds_run, read_run_config

    if args.seeds is not None:
        return _train_seeds(args)
    if args.resume:
        if args.overwrite:
            raise TorchGarlError("train: --overwrite starts a run again from zero; it cannot go with --resume")
        if args.from_run:
            raise TorchGarlError("train: --from starts a new run (--out); it cannot go with --resume")
        cfg = read_run_config(args.resume)
        with _workers(args, cfg.committee):  # a committee's members run on the workers
            from .learners.train import resume, resume_status

            finished = resume_status(args.resume)
            if finished is not None:
                return _finished_run(args.resume, finished)
            _one_thread()
            bar = _Bar(cfg) if not args.no_progress else None
            members = _members_runner(args, cfg)
            if cfg.committee > 1:
                _say_committee(cfg, args.resume, members is not None)
            try:
                summary = resume(args.resume, progress=bar, run_members=members)
            finally:
                if bar:
                    bar.close()
        out = args.resume
    else:
        if not args.out:
            raise TorchGarlError("train: give --out runs/NAME (or --resume runs/NAME)")
        source = read_run_config(args.from_run) if args.from_run else None  # no run there: refused at once
        if args.config:
            cfg = load_config(RunConfig, args.config, args.overrides)
        elif source is not None:
            cfg = apply_overrides(source, args.overrides)  # checked here; the run's config is source_config's, below
        else:
            cfg = apply_overrides(RunConfig(), args.overrides)
        if holds_run(args.out) and not args.overwrite:
            raise already_a_run(args.out)
        _check_run_inputs(cfg, som=source is None or bool(args.config))  # --from alone: the source's som.pt
        with _workers(args, cfg.committee if not args.from_run else 1):  # a committee's members run on the workers
            from .learners.train import source_config, train

            if source is not None and not args.config:
                cfg = source_config(args.from_run, args.overrides)
            _one_thread()
            bar = _Bar(cfg) if not args.no_progress else None
            members = _members_runner(args, cfg)
            if cfg.committee > 1 and not args.from_run:  # (--from: refused, below)
                _say_committee(cfg, args.out, members is not None)
            try:
                summary = train(cfg, args.out, progress=bar, overwrite=args.overwrite, start_from=args.from_run,
                                run_members=members)
            finally:
                if bar:
                    bar.close()
        out = args.out
    _print_summary(summary, out)
    print(f"run directory: {out}")
    return 0 if not summary.get("stopped") else 130


def _members_runner(args, cfg):
    """How ``train`` runs a committee config's members: on the study's workers
    (:func:`~torch_garl.experiments.compare.run_members`: one batch a worker, ``--batch``, ``--sequential``),
    or None, in this process as one batch (one run, ``--workers 1``, one core)."""
    if cfg.committee <= 1 or args.workers == 1 or (args.workers is None and (os.cpu_count() or 1) == 1):
        return None
    import functools

    from .experiments.compare import run_members

    return functools.partial(run_members, workers=args.workers, batch=_batch(args))


def _some_seeds(args, default: int) -> int:
    """``experiment --seeds N`` of an experiment that needs trained seeds: N (``default`` when not given); 0 refused."""
    if args.seeds == 0:
        raise TorchGarlError(f"experiment {args.name}: --seeds 0: expected a number of seeds >= 1")
    return default if args.seeds is None else args.seeds


def _say_committee(cfg, out, on_workers: bool = False) -> None:
    """What ``train`` of a committee config does, before it starts (``on_workers``: its members on the workers)."""
    from .learners.committee import MEMBERS, member_seeds

    seeds = member_seeds(cfg)
    how = "as batched envs, one a worker," if on_workers else "as one batched env"
    print(f"committee {cfg.committee}: {cfg.committee} runs of this config, seeds {seeds[0]}-{seeds[-1]}, {how} "
          f"into {Path(out) / MEMBERS}/seed-N; their vote is the policy of {out} once all have ended",
          flush=True)


def _seed_range(text: str) -> list[int]:
    """``train --seeds``: ``FIRST:END`` (END excluded, as Python's range: ``0:8`` is seeds 0-7) or ``A,B,...``."""
    try:
        if ":" in text:
            first, end = (int(x) for x in text.split(":"))
            seeds = list(range(first, end))
        else:
            seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        seeds = []
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise TorchGarlError(f"train --seeds: expected FIRST:END (END excluded, e.g. 0:8 for seeds 0-7) or a "
                             f"comma-separated list of distinct seeds >= 0, found {text!r}")
    return seeds


def _train_seeds(args) -> int:
    """``train --config X --seeds 0:8 --out DIR``: the config's seeds into DIR/NAME-SEED, as ``compare`` runs
    them (a config's seeds as batches of ``--batch`` robots; a finished run there with the
    same settings reused, a stopped one resumed)."""
    from .config import RunConfig, load_config

    for option, given in (("--resume", args.resume), ("--from", args.from_run), ("--overwrite", args.overwrite)):
        if given:
            raise TorchGarlError(f"train: --seeds runs new runs into --out DIR/NAME-SEED (reusing finished ones, "
                                 f"resuming stopped ones there); it cannot go with {option}")
    if not args.config or not args.out:
        raise TorchGarlError("train --seeds: give --config NAME and --out DIR (the runs go to DIR/NAME-SEED)")
    if any(o.split("=", 1)[0] == "seed" for o in args.overrides):
        raise TorchGarlError("train --seeds: each run's seed comes from --seeds; drop the seed= override")
    seeds = _seed_range(args.seeds)
    cfg = load_config(RunConfig, args.config, args.overrides)
    _check_run_inputs(cfg)
    with _workers(args, len(seeds)):
        from .experiments.compare import check_jobs, markdown_table, run_jobs, stats_table

        name = Path(args.config).stem
        jobs = [(args.config, s, str(Path(args.out) / f"{name}-{s}"), list(args.overrides)) for s in seeds]
        check_jobs(jobs)  # a run there made with other settings: refused before anything runs
        with _RunsBar() as bar:
            results = run_jobs(jobs, workers=args.workers, progress=_report_run if args.no_progress else bar,
                               batch=_batch(args))
    results.sort(key=lambda r: seeds.index(r["seed"]))
    print(markdown_table(stats_table(results)), end="")
    print(f"run directories: {args.out}/{name}-SEED (seeds {', '.join(map(str, seeds))})")
    return 0


def cmd_evaluate(args) -> int:
    from .files.layout import read_run_config
    from .sim.worldfiles import check_world_spec

    if args.run:
        read_run_config(args.run)  # a folder that holds no run is refused before torch is loaded
    if args.world:
        check_world_spec(args.world)
    from .reports.evaluate import evaluate_fuzzy, evaluate_run, verdict

    if args.minutes is not None and not (math.isfinite(args.minutes) and args.minutes > 0):
        raise ConfigError(f"--minutes: expected simulated minutes per start pose > 0, found {args.minutes:g}")
    if args.worlds:
        if not args.run:
            raise TorchGarlError("evaluate: --worlds DIR needs --run RUN")
        if args.world:
            raise TorchGarlError("evaluate: give --world or --worlds, not both")
        from .reports.evaluate import evaluate_worlds

        report, paths = evaluate_worlds(args.run, args.worlds, minutes=args.minutes, profile=args.profile)
        print(paths["table"].read_text(), end="")
        print(f"-> {paths['table']}, {paths['figure']}, {paths['json']}")
        return 0
    if args.run:
        metrics, path = evaluate_run(args.run, world=args.world, minutes=args.minutes, profile=args.profile)
    elif args.policy == "fuzzy":
        minutes = 10.0 if args.minutes is None else args.minutes
        metrics, path = evaluate_fuzzy(alpha=args.alpha, world=args.world or "testing", minutes=minutes,
                                       out=args.out or f"reports/fuzzy-alpha{args.alpha:g}",
                                       profile=args.profile or DEFAULT_PROFILE)
    else:
        raise TorchGarlError("evaluate: give --run RUN, or --policy fuzzy [--alpha A]")
    rows = [("world", metrics["world"]), ("sonar profile", metrics["profile"]), ("start poses", metrics["start_poses"]),
            ("minutes per start pose", metrics["minutes_per_start"]),
            ("failures per 10 min", f"{metrics['failures_per_10min']:.2f}"),
            ("steps with r = 0", f"{metrics['fraction_r0']:.1%}"),
            ("mean |d_right - D*|", f"{metrics['mean_abs_d_right_error']:.3f} m"),
            ("bumper contacts", metrics["bumper_contacts"]),
            ("metres along walls", f"{metrics['metres_along_walls']:.1f}")]
    width = max(len(k) for k, _ in rows)
    print("\n".join(f"{k:<{width}}  {v}" for k, v in rows))
    print()
    _print_train_test(metrics)
    print()
    print(verdict(metrics))
    print(f"-> {path}")
    return 0


def _test_cells(m: dict | None) -> list[str]:
    """The test rows of the train/test table for one world's metrics (blank where not measured)."""
    if m is None:
        return ["–"] * 6
    share = m.get("unvisited_state_share")
    return [f"{m['failures_per_10min']:.1f}", str(m["distinct_failure_sites"]),
            f"{m['longest_clean_run_steps']} steps ({m['longest_clean_run_min']:.1f} min)",
            f"{m['wall_followed']:.0%}", f"{m['laps_per_start']:.1f}", "–" if share is None else f"{share:.1%}"]


def _print_train_test(metrics: dict) -> None:
    """One short table: what training found beside what the test found."""
    t = metrics.get("training")
    test_name = metrics["world"]
    train_name = (metrics.get("training_world") or {}).get("world") or (t or {}).get("world", "training")
    if t is None:  # not a run (e.g. the fuzzy controller alone): the test only
        rows = [("", test_name)]
    else:
        state = (f"yes, {t['learning_time_min']:.1f} min" if t.get("converged")
                 else f"no ({(t.get('minutes') or 0):.1f} min used)")
        greedy = t.get("final_greedy_run_steps")
        rows = [("", f"training: {train_name}", f"test: {test_name}"),
                ("converged / learning time", state, ""),
                ("greedy run that decided it", "–" if greedy is None else f"{greedy} steps"
                 + (", no failure" if t.get("converged") else ""), "")]
    labels = ["failures per 10 min", "distinct failure sites (1 m)", "longest run without a failure",
              "wall followed in band", "laps per start pose", "test steps in unvisited states"]
    test_cells = _test_cells(metrics)
    train_cells = _test_cells(metrics.get("training_world")) if t is not None else None
    for i, label in enumerate(labels):
        rows.append((label, train_cells[i], test_cells[i]) if train_cells else (label, test_cells[i]))
    if t is not None and t.get("states") is not None:
        rows.append(("SOM states visited in training", f"{t['states_visited']} of {t['states']}", ""))
    widths = [max(len(str(r[c])) for r in rows) for c in range(len(rows[0]))]
    for r in rows:
        print("  ".join(f"{str(v):<{w}}" for v, w in zip(r, widths)).rstrip())


def _yaml_value(value) -> str:
    import yaml

    return yaml.safe_dump(value, default_flow_style=True, width=10**6).strip().removesuffix("\n...").strip()


def cmd_config_show(args) -> int:
    from .config import RunConfig, config_path, describe_config, load_config

    path = config_path(args.name)
    if path.stem == "fuzzy" or path.parent.name == "rings":  # rule files and ring descriptions: no typed schema
        print(f"# {args.name}: {path} (read by {'torch_garl.rules.advice.load_fuzzy_config' if path.stem == 'fuzzy' else 'torch_garl.perception.datasets: a ring description'}); its comments document its keys")
        print(path.read_text(), end="")
        return 0
    if path.stem == "som":  # the SOM's own schema (loading it loads torch; every run config's does not)
        from .perception.som import SomConfig

        schema = SomConfig
    else:
        schema = RunConfig
    rows = describe_config(load_config(schema, path))
    sections = {k.rsplit(".", 1)[0] for k, *_ in rows if "." in k}
    print(f"# {args.name}: {path} over {schema.__module__}.{schema.__qualname__}: each key with its value in this "
          f"file, its comment, and the built-in default where the file differs")
    for key, value, default, comment in rows:
        indent, name = "  " * key.count("."), key.rsplit(".", 1)[-1]
        if key in sections:
            print(f"{indent}{name}:  # {comment}")
            continue
        note = comment + (f" (default: {_yaml_value(default)})" if value != default else "")
        print(f"{indent}{name}: {_yaml_value(value)}" + (f"  # {note.strip()}" if note.strip() else ""))
    return 0


def _report_run(r: dict, name: str | None = None) -> None:
    state = f"converged in {r['learning_time_min']:.1f} min" if r["converged"] else "not converged"
    made = "reused" if r.get("reused") else f"{r['wall_s']:.0f} s wall"
    print(f"  {name or r['config'] + ' seed ' + str(r['seed'])}: {state} ({made})", flush=True)


def _report_moved_run(r: dict) -> None:
    """A run of ``experiment adaptation``, named by its directory (its config is the source's config.yaml)."""
    _report_run(r, r["run"])


class _RunsBar:
    """One tqdm bar on stderr over a command's runs (``compare``, ``experiment``): runs done of all, the
    robot-minutes they drove and an ETA, with ``report``'s line of each finished run printed above it. It is
    the ``progress`` of :func:`~torch_garl.experiments.compare.run_jobs`, which calls :meth:`start` with its
    number of jobs (each call adds its jobs to the total), the bar with each run's summary, and
    :meth:`driven` as its batches drive (their runs end together, near the end)."""

    def __init__(self, report=_report_run):
        self.report = report
        self.bar = None
        self.minutes = 0.0  # of the runs that have ended (and of earlier run_jobs calls)
        self.base = 0.0  # ... before this run_jobs call
        self.live = 0.0  # of this run_jobs call's runs, ended or driving, as its batches report them

    def start(self, jobs: int) -> None:
        self.base, self.live = self.minutes, 0.0
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=jobs, unit="run", desc="runs", dynamic_ncols=True, file=sys.stderr)
        else:
            self.bar.total += jobs
            self.bar.refresh()

    def _postfix(self, refresh: bool) -> None:
        self.bar.set_postfix_str(f"{max(self.minutes, self.base + self.live):.1f} robot-min", refresh=refresh)

    def __call__(self, r: dict) -> None:
        if self.bar is None:
            self.start(0)
        with self.bar.external_write_mode(file=sys.stdout):
            self.report(r)
        self.minutes += float(r.get("minutes") or 0.0)
        self._postfix(refresh=False)
        self.bar.update()

    def driven(self, minutes: float) -> None:
        """The simulated minutes this ``run_jobs`` call's runs have driven so far, ended or not."""
        if self.bar is not None and minutes > self.live + 0.05:
            self.live = minutes
            self._postfix(refresh=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _batch(args) -> int | None:
    """The ``batch`` of :func:`~torch_garl.experiments.compare.run_jobs` asked for by ``--batch`` / ``--sequential``."""
    return None if args.sequential else args.batch


def _workers(args, runs: int | None = None):
    """The study's pool of worker processes, started now, before the study's imports, so that the two
    overlap (:func:`torch_garl.experiments.workers.started`); a study's ``run_jobs`` take it. ``runs``:
    how many runs the study makes, where they may be too few for a pool: it starts only where they are
    more than one (a config's seeds go as one batch a worker when fewer, :func:`~torch_garl.experiments.compare.batch_jobs`)."""
    import contextlib

    from .experiments import workers

    if getattr(args, "backend", "process") != "process" or args.workers == 1:
        return contextlib.nullcontext()
    n = args.workers or os.cpu_count() or 1
    return workers.started(n if runs is None else min(n, runs))


def cmd_compare(args) -> int:
    from .config import RunConfig, load_config

    seeds = args.seeds if args.seed_list is None else args.seed_list
    for name in args.configs:  # every config, override, world and SOM checked before torch is loaded
        _check_run_inputs(load_config(RunConfig, name, args.overrides))
    runs = len(args.configs) * (seeds if isinstance(seeds, int) else len(seeds))
    with _workers(args, runs), _RunsBar() as bar:
        from .experiments.compare import compare, markdown_table, stats_table

        results = compare(args.configs, seeds, args.out, workers=args.workers, overrides=args.overrides,
                          evaluate=args.evaluate, backend=args.backend, address=args.address, progress=bar,
                          batch=_batch(args))
    print(markdown_table(stats_table(results)))
    print(f"-> {args.out}/table.md, results.json, results.csv, learning_times.png")
    return 0


def cmd_experiment(args) -> int:
    if args.name != "mappers":  # key=value overrides checked on the schema before torch is loaded
        from .config import RunConfig, apply_overrides

        apply_overrides(RunConfig(), args.overrides)
    if args.name == "factors":
        return cmd_factors(args)
    if args.name == "generality":
        return cmd_generality(args)
    if args.name == "mappers":
        return cmd_mappers(args)
    if args.name == "adaptation":
        return cmd_adaptation(args)
    if args.name == "corners":
        return cmd_corners(args)
    with _workers(args):  # the workers import while this process does (experiments.paper loads torch)
        from .experiments.paper import DEFAULT_SEEDS, run_paper

        seeds = {k: v for k, v in {"ttd": args.ttd_seeds, "ga_rl": args.garl_seeds, "ga_rl_advice1": args.advice_seeds,
                                   "ga_rl_advice2": args.advice_seeds, "dqn": args.dqn_seeds}.items() if v is not None}
        plan = {k: seeds.get(k, 2 if args.quick else DEFAULT_SEEDS[k]) for k in DEFAULT_SEEDS}
        print("runs: " + ", ".join(f"{k} x {v}" for k, v in plan.items()) + (" (--quick)" if args.quick else "")
              + (f", overrides: {' '.join(args.overrides)}" if args.overrides else ""), flush=True)

        with _RunsBar() as bar:
            path = run_paper(args.out or "reports/paper", seeds=seeds, quick=args.quick, workers=args.workers,
                             backend=args.backend, address=args.address, progress=bar, overrides=args.overrides,
                             batch=_batch(args))
    text = path.read_text()
    print(text.split("\n\n## ")[0])
    print(f"-> {path}")
    return 0


def cmd_factors(args) -> int:
    from .experiments.factors import LEARNERS, levels, run_factors

    out = args.out or "reports/factors"
    factors = [f.strip() for f in args.factors.split(",")] if args.factors else None
    learners = _learners(args.learners or ",".join(LEARNERS), LEARNERS)
    rows = levels(factors)
    seeds = _some_seeds(args, 10)
    n = sum(len(set(lv.learners) & set(learners)) for lv in rows) * seeds
    first = 100 if args.first_seed is None else args.first_seed
    print(f"factor study: {len(rows)} rows, {n} runs (seeds {first}-{first + seeds - 1}) -> {out}", flush=True)
    with _workers(args), _RunsBar() as bar:
        path = run_factors(out, factors=factors, seeds=seeds, learners=learners, overrides=args.overrides,
                           first_seed=first,
                           workers=args.workers, backend=args.backend, address=args.address, progress=bar,
                           batch=_batch(args))
    print(path.read_text().split("\n\n![factors]")[0])
    print(f"-> {path}")
    return 0


def _learners(text: str, known: tuple[str, ...]) -> tuple[str, ...]:
    names = tuple(x.strip() for x in text.split(",") if x.strip())
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise TorchGarlError(f"--learners: expected a comma-separated subset of {', '.join(known)}, found {text!r}")
    return names


def cmd_mappers(args) -> int:
    if args.overrides:  # the capacity study trains SOMs, not runs: a run's key=value has nothing to set
        raise ConfigError(f"experiment mappers takes no key=value overrides (it trains no learner), found "
                          f"{' '.join(args.overrides)}")
    import torch

    from .experiments.mappers import CANDIDATES, run_mapper_study

    if args.minutes is not None:
        _check_minutes("--minutes", args.minutes)
    torch.set_num_threads(1)  # as `som capacity`
    candidates = [c.strip() for c in args.mappers.split(",") if c.strip()] if args.mappers else list(CANDIDATES)
    out = args.out or "reports/mappers"
    print(f"mappers: {len(candidates)} candidates -> {out}", flush=True)

    def show(key: str, report: dict) -> None:
        o = report["overall"]
        print(f"  {key}: clone {o['failures_per_10min']:.1f}, controller {o['controller_failures_per_10min']:.1f} "
              f"failures / 10 min ({report['wall_s']:.0f} s)", flush=True)

    kw = {k: v for k, v in (("test_seed", args.test_seed), ("train_seed", args.train_seed)) if v is not None}
    path = run_mapper_study(out, candidates, proof_seeds=args.proof_seeds or 3,
                            minutes=10.0 if args.minutes is None else args.minutes, profile=args.profile, progress=show, **kw)
    print(path.read_text())
    print(f"-> {path}")
    return 0


def _folder(option: str, path: str) -> Path:
    folder = Path(path)
    if not folder.is_dir():
        hint = (": it reads as an override, and overrides go before the options that take several values "
                "(e.g. before --suites)") if "=" in path and not folder.exists() else ""
        raise ConfigError(f"{option} {path}: not a folder{hint}")
    return folder


def cmd_corners(args) -> int:
    from .experiments.corners import DEFAULT_ANGLES, FIRST_SEED, NO_ANGLES, run_corners
    from .worlds.corners import parse_angles

    minutes = 5.0 if args.minutes is None else args.minutes
    _check_minutes("--minutes", minutes)
    parse_angles(args.angles or DEFAULT_ANGLES)  # refused before anything runs
    if args.in_place_angles and args.in_place_angles != NO_ANGLES:
        parse_angles(args.in_place_angles)
    out = args.out or "reports/corners"
    configs = args.configs or ["ga_rl_general"]
    seeds = (1 if args.quick else 5) if args.seeds is None else args.seeds
    if seeds < 0 or (seeds == 0 and not args.in_place_seeds):
        raise TorchGarlError(f"corners: --seeds {seeds}: expected trained seeds >= 0, and 0 only with "
                             f"--in-place-seeds N (learning in place alone)")
    first = FIRST_SEED if args.first_seed is None else args.first_seed
    trained = f"{seeds} seeds ({first}-{first + seeds - 1})" if seeds else "no trained seeds"
    suites = [_folder("--suites", d) for d in args.suites]
    in_place_suite = args.in_place_suite and _folder("--in-place-suite", args.in_place_suite)
    print(f"corners: {', '.join(configs)} x {trained}, {args.in_place_seeds} in place per room -> {out}", flush=True)
    with _workers(args), _RunsBar() as bar:
        path = run_corners(out, configs=configs, seeds=seeds, first_seed=first, angles=args.angles or DEFAULT_ANGLES,
                           in_place_seeds=args.in_place_seeds, in_place_angles=args.in_place_angles, minutes=minutes,
                           profile=args.profile, proof_seeds=args.proof_seeds or 3, overrides=args.overrides,
                           workers=args.workers, progress=bar, suites=suites, in_place_suite=in_place_suite,
                           batch=_batch(args))
    print(path.read_text().split("\n\nPer run:")[0])
    print(f"-> {path}")
    return 0


def cmd_generality(args) -> int:
    from .experiments.generality import FIRST_SEED, LEARNERS, REGIMES, run_generality

    out = args.out or "reports/generality"
    learners = _learners(args.learners or ",".join(LEARNERS), LEARNERS)
    seeds = _some_seeds(args, (1 if args.quick else 3))
    first = FIRST_SEED if args.first_seed is None else args.first_seed
    overrides, train_rooms, test_rooms = list(args.overrides), args.train_rooms, args.test_rooms
    if args.quick:  # a smoke run: small budgets and suites
        overrides = ["convergence.max_steps=3000", "dqn.warmup=200", *overrides]
        train_rooms, test_rooms = min(train_rooms, 2), min(test_rooms, 2)
    mappers = [m.strip() for m in (args.mappers or "paper").split(",") if m.strip()]
    regimes = [r.strip() for r in (args.regimes or ",".join(REGIMES)).split(",") if r.strip()]
    print(f"generality: {len(mappers)} mapper(s) x {len(regimes)} regime(s) x {len(learners)} learners x {seeds} "
          f"seeds (seeds {first}-{first + seeds - 1}), {args.profile} sonar -> {out}", flush=True)
    kw = {k: v for k, v in (("train_seed", args.train_seed), ("test_seed", args.test_seed)) if v is not None}
    with _workers(args), _RunsBar() as bar:
        path = run_generality(out, seeds=seeds, learners=learners, train_rooms=train_rooms, test_rooms=test_rooms,
                              profile=args.profile, overrides=overrides, first_seed=first, workers=args.workers,
                              progress=bar, mappers=mappers, proof_seeds=args.proof_seeds or 1, regimes=regimes,
                              batch=_batch(args), **kw)
    print(path.read_text().split("\n\nPer run:")[0])
    print(f"-> {path}")
    return 0


def cmd_adaptation(args) -> int:
    from .experiments.adaptation import LEARNERS, run_adaptation
    from .experiments.generality import FIRST_SEED

    out = args.out or "reports/adaptation"
    learners = _learners(args.learners or ",".join(LEARNERS), LEARNERS)
    seeds = _some_seeds(args, (1 if args.quick else 5))
    first = FIRST_SEED if args.first_seed is None else args.first_seed
    overrides, adapt, rooms = list(args.overrides), [], args.test_rooms
    if args.quick:  # a smoke run: small budgets, two rooms, short tests
        overrides = ["convergence.max_steps=3000", "dqn.warmup=200", "test.minutes=1", *overrides]
        adapt, rooms = ["convergence.max_steps=1500"], min(rooms, 2)
    mappers = [m.strip() for m in (args.mappers or "paper").split(",") if m.strip()]
    kw = {"test_seed": args.test_seed} if args.test_seed is not None else {}
    if args.rooms:
        try:
            kw["rooms"] = [int(r) for r in args.rooms.split(",") if r.strip()]
        except ValueError:
            raise ConfigError(f"--rooms: expected comma-separated room indices, e.g. 0,1, found {args.rooms!r}") from None
    print(f"adaptation: {len(mappers)} mapper(s) x {len(learners)} learners x {seeds} seeds (seeds {first}-"
          f"{first + seeds - 1}) x {len(kw.get('rooms', range(rooms)))} rooms, {args.profile} sonar -> {out}", flush=True)
    with _workers(args), _RunsBar(_report_moved_run) as bar:
        path = run_adaptation(out, seeds=seeds, learners=learners, mappers=mappers, test_rooms=rooms,
                              profile=args.profile, overrides=overrides, adapt_overrides=adapt, first_seed=first,
                              workers=args.workers, progress=bar, proof_seeds=args.proof_seeds or 1,
                              batch=_batch(args), **kw)
    print(path.read_text())
    print(f"-> {path}, {path.with_suffix('.png')}, {path.with_suffix('.json')}")
    return 0


PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def cmd_plot(args) -> int:
    from .files.layout import CURVES_FILE, read_run_config

    read_run_config(args.run)  # a folder that holds no run is refused before torch is loaded
    if args.out is not None:
        out = Path(args.out)
        if out.is_dir():
            raise ConfigError(f"--out {out}: is a folder; give an image file, e.g. {out / CURVES_FILE}")
        if out.suffix.lower() not in PLOT_SUFFIXES:
            raise ConfigError(f"--out {out}: expected an image file ({', '.join(PLOT_SUFFIXES)}), found "
                              f"{out.suffix or 'no suffix'}")
    from .reports.curves import plot_run

    path = plot_run(args.run, args.out)
    print(f"plotted the learning curve of {args.run} -> {path}")
    return 0


def cmd_export(args) -> int:
    from .files.layout import read_run_config

    read_run_config(args.run)  # a folder that holds no run is refused before torch is loaded
    from .files.export import export_run, policy_file_format

    fmt = policy_file_format(args.out, args.format)  # by the suffix unless --format; a mismatch is refused
    path, meta = export_run(args.run, args.out, fmt=fmt)
    print(f"exported the greedy policy of {args.run} ({meta.get('learner', 'policy')}) as {fmt} -> {path}")
    return 0


def cmd_committee(args) -> int:
    import json

    from .learners.committee import make_committee

    out = make_committee(args.runs, args.out, overwrite=args.overwrite)
    summary = json.loads((out / "summary.json").read_text())
    agree = summary["agreement"]
    print(f"a committee of {len(args.runs)} runs (seeds {', '.join(map(str, summary['seeds']))}) -> {out}; each member "
          f"agrees with the vote in {min(agree):.0%}-{max(agree):.0%} of the states; test it with "
          f"`torch-garl evaluate --run {out}`")
    return 0


PROFILE_HELP = ("sonar realism: noisy (default) = specular loss beyond 40 deg incidence, 1%% noise, 1-inch steps, "
                "2%% max-range outliers; ideal = exact geometry")
BACKEND_HELP = "run the jobs in local processes (default) or on Ray (pip install 'torch_garl[ray]')"


def _int_at_least(low: int):
    """argparse type: an integer >= ``low``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, found {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, found {value}")
        return value
    return parse


_positive_int = _int_at_least(1)
_nonnegative_int = _int_at_least(0)


def _add_worlds(sub) -> None:
    """``worlds`` (and ``worlds list``), with ``check``, ``generate`` and ``corners``."""
    p = sub.add_parser("worlds", help="list the shipped worlds (envs/*.yaml): segments, start poses, description",
                       description="List the worlds shipped with torch_garl: name, wall segments, start poses and "
                                   "description. Any command's --world takes one of these names or a world YAML path.")
    p.set_defaults(func=cmd_worlds)
    wsub = p.add_subparsers(dest="worlds_command")
    q = wsub.add_parser("list", help="list the shipped worlds (the same as `torch-garl worlds`)",
                        description="List the worlds shipped with torch_garl: name, wall segments, start poses and "
                                    "description (the same as `torch-garl worlds`).")
    q.set_defaults(func=cmd_worlds)
    _add_worlds_check(wsub)
    _add_worlds_generate(wsub)
    _add_worlds_corners(wsub)


def _add_worlds_check(wsub) -> None:
    """``worlds check``: the proof that worlds can be done."""
    q = wsub.add_parser("check", help="prove worlds feasible: a shipped controller drives each from every start pose",
                        description="The proof that a world can be done (protocol §1): a controller shipped with "
                                    "torch_garl drives it from every start pose for 10 simulated minutes (2,000 steps) "
                                    "without a failure, ideal sonar. Prints per start pose: failures, steps, verdict. "
                                    "Exit code 0 when every world is proved, 1 when one is not.")
    q.add_argument("worlds", nargs="*", help="world names or YAML paths (default: every shipped world)")
    q.add_argument("--controller", choices=["nearest", "wall", "fuzzy"], default="nearest",
                   help="nearest (default): the nearest-echo right-wall follower, the proof's controller; wall: the "
                        "scripted follower that collects the SOM data; fuzzy: the support module's controller alone")
    q.add_argument("--alpha", type=float, default=1.0, help="fuzzy controller: the advice gain (default 1.0)")
    q.add_argument("--fuzzy", help="fuzzy controller: rule file (default: the shipped configs/fuzzy.yaml)")
    q.add_argument("--minutes", type=float, default=10.0, help="simulated minutes per start pose (default: 10)")
    q.add_argument("--profile", choices=["ideal", "noisy"], default="ideal",
                   help="sonar profile (default: ideal, as the proof asks)")
    q.set_defaults(func=cmd_worlds)


def _add_worlds_generate(wsub) -> None:
    """``worlds generate``: a held-out suite of procedural rooms."""
    q = wsub.add_parser("generate", help="write a held-out suite of procedural rooms, each valid and proved feasible",
                        description="Procedural rooms built from the shapes the task meets (straight walls, convex "
                                    "and concave corners, corners of 45-135 deg, doorways into alcoves, notches, "
                                    "curved walls, pillars), each validated by the world loader and proved feasible "
                                    "(as `worlds check`; a room that fails is drawn again), written as OUT/room-NNN.yaml "
                                    "with start poses, and OUT/suite.json. The same seed gives byte-identical files.")
    q.add_argument("--seed", type=int, required=True, help="the suite's seed (0 .. 2**32 - 1)")
    q.add_argument("--out", required=True, help="folder for the rooms (created; must be empty unless --overwrite)")
    q.add_argument("--count", type=int, default=10, help="rooms to write (default: 10)")
    q.add_argument("--render", action="store_true", help="also draw each room to OUT/room-NNN.png")
    q.add_argument("--proof-minutes", type=float, default=10.0,
                   help="simulated minutes per start pose of each room's proof (default: 10)")
    q.add_argument("--chamfer", type=float, default=0.0, metavar="M",
                   help="cut off every corner that juts towards the robot (doorway jambs, notches, square pillars) "
                        "M m along each wall, as the training world's convex corners are (0.21 there); default 0: sharp")
    q.add_argument("--proof-profile", choices=["ideal", "noisy"], default="ideal",
                   help="the sonar of the proof (default ideal); noisy keeps only rooms the proof's controller also "
                        "drives through the noisy sonar without a failure (fewer shapes get through: more attempts)")
    q.add_argument("--proof-seeds", type=_positive_int, default=1, metavar="N",
                   help="with --proof-profile noisy: prove each room with noise seeds 0 .. N-1, all without a failure "
                        "(default: 1; a room one noise draw lets through can still trap the controller under another)")
    q.add_argument("--overwrite", action="store_true", help="replace the rooms and suite.json already in OUT")
    q.set_defaults(func=cmd_worlds)


def _add_worlds_corners(wsub) -> None:
    """``worlds corners``: rooms of one concave corner each."""
    q = wsub.add_parser("corners", help="write rooms whose only hard feature is one concave corner of a given angle",
                        description="One kite room per angle: a concave corner of that angle at (0, 0) between two "
                                    "walls --arm m long, right angles at their far ends, an obtuse corner closing "
                                    "the room; a start pose mid-wall on each wall. Each room is proved (as `worlds "
                                    "check`) and written whatever its proof, OUT/corner-DDD.yaml, with "
                                    "OUT/corners.json listing the angles and proofs: the diagnosis of failures by "
                                    "corner angle (evaluate --worlds OUT, som capacity --worlds OUT).")
    q.add_argument("--angles", default="45:90:5",
                   help="FIRST:LAST:STEP or a comma-separated list, degrees in [45, 90] (default: 45:90:5)")
    q.add_argument("--out", required=True, help="folder for the rooms (created)")
    q.add_argument("--arm", type=float, default=6.0, help="length of each wall of the corner, m (default: 6)")
    q.add_argument("--proof-minutes", type=float, default=10.0,
                   help="simulated minutes per start pose of each room's proof (default: 10)")
    q.add_argument("--proof-profile", choices=["ideal", "noisy"], default="noisy",
                   help="the sonar of the proof (default: noisy, the sonar learnt and tested with)")
    q.add_argument("--proof-seeds", type=_positive_int, default=3, metavar="N",
                   help="noise seeds 0 .. N-1 of the proof (default: 3)")
    q.add_argument("--overwrite", action="store_true", help="replace the corner rooms already in OUT")
    q.set_defaults(func=cmd_worlds)


def _add_drive(sub) -> None:
    """``drive``: a rollout of a simple policy."""
    p = sub.add_parser("drive", help="record a rollout of a simple policy to an .npz file")
    p.add_argument("--world", default="training", help="world name or YAML path (default: training)")
    p.add_argument("--steps", type=_positive_int, default=1000, help="control steps of 0.3 s (default: 1000)")
    p.add_argument("--policy", choices=["random", "straight", "wall", "nearest", "fuzzy"], default="wall",
                   help="wall: the scripted follower (collects the SOM data); nearest: the nearest-echo follower, the "
                        "proof's controller (as `worlds check`); fuzzy: the support module's fuzzy controller alone")
    p.add_argument("--perturb", type=float, default=0.0,
                   help="wall and nearest policies: probability of a random action")
    p.add_argument("--alpha", type=float, default=1.0, help="fuzzy policy: the advice gain (1.0 advice1, 1.7 advice2)")
    p.add_argument("--fuzzy", help="fuzzy policy: rule file (default: the shipped configs/fuzzy.yaml)")
    p.add_argument("--profile", choices=SONAR_PROFILES, default=DEFAULT_PROFILE, help=PROFILE_HELP)
    p.add_argument("--seed", type=int, default=0, help="seeds the sonar noise and the random actions (default: 0)")
    p.add_argument("--out", required=True, help="trajectory file (.npz)")
    p.add_argument("--png", help="also render the drive to this PNG")
    p.set_defaults(func=cmd_drive)


def _add_render(sub) -> None:
    """``render``: a world with a trajectory, or a run's test trajectories."""
    p = sub.add_parser("render", help="draw a world with a recorded trajectory or a run's test trajectories")
    p.add_argument("--world", help="world name or YAML path (default: the trajectory's / run's test world)")
    p.add_argument("--trajectory", help="a trajectory written by `torch-garl drive`")
    p.add_argument("--run", help="a run directory: draw its final policy's test trajectories (runs the test if needed)")
    p.add_argument("--out", required=True, help="PNG file")
    p.set_defaults(func=cmd_render)


def _add_plot(sub) -> None:
    """``plot``: one run's learning curve."""
    from .files.layout import CURVES_FILE

    p = sub.add_parser("plot", help="draw a run's learning curve: failures, reward and greedy runs against robot time",
                       description="Draw one run's learning curve from its metrics (RUN/metrics/scalars/): failures "
                                   "so far (train/failures), the mean reward per step over each log period "
                                   "(train/reward_sum; runs made before it was logged have none) and the length of "
                                   "each greedy run as it ended (train/greedy_run), against robot time in simulated "
                                   "minutes; GA + RL's local problems (RUN/problems.csv) are marked by outcome, and a "
                                   "converged run's learning time. A run still learning is drawn as far as it has "
                                   "logged.")
    p.add_argument("--run", required=True, help="run directory")
    p.add_argument("--out", help=f"image file, .png, .pdf or .svg (default: RUN/{CURVES_FILE})")
    p.set_defaults(func=cmd_plot)


def _add_train(sub) -> None:
    """``train``: a run from a config (or ``--resume``, ``--from``)."""
    p = sub.add_parser("train", help="run a learner (TTD, GA + RL, ...) from a config into a run directory")
    p.add_argument("--config", help="YAML config (e.g. configs/ttd.yaml or just ttd); default: built-in defaults")
    p.add_argument("--out", help="new run directory, e.g. runs/ttd-0 (with --seeds: the folder of the runs NAME-SEED)")
    p.add_argument("--overwrite", action="store_true",
                   help="if --out already holds a run, delete it and train again (a run still writing there is "
                        "refused); without it such a directory is refused")
    p.add_argument("--resume", metavar="RUN", help="continue a stopped run from its last checkpoint")
    p.add_argument("--from", dest="from_run", metavar="RUN",
                   help="start a new run (--out) from finished run RUN's learned state (Q, TTD's temperatures, "
                        "GA + RL's last population, DQN's networks and epsilon) in the world of the config or an "
                        "override (e.g. env.world=testing seed=5); without --config it takes RUN's config and SOM. "
                        "RUN is only read; one of another learner, SOM or action set is refused")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--seeds", metavar="FIRST:END",
                   help="run the config's seeds FIRST .. END-1 (or a list A,B,...) into OUT/NAME-SEED, as compare "
                        "does: the config's seeds as one batched env (each run the run it is alone); "
                        "a finished run there made with the same settings is reused, a "
                        "stopped one resumed")
    p.add_argument("--batch", type=_positive_int, default=COMPARE_BATCH,
                   help=f"with --seeds or a committee config: at most this many robots a batch (default: "
                        f"{COMPARE_BATCH}; more, smaller batches where a worker would have no task)")
    p.add_argument("--sequential", action="store_true",
                   help="with --seeds or a committee config: every run alone, no batch (one after another with "
                        "--workers 1)")
    p.add_argument("--workers", type=_positive_int, help="with --seeds or a committee config: processes "
                                                           "(default: one per core, at most one a run)")
    p.add_argument("overrides", nargs="*", help="dotted key=value overrides, e.g. seed=3 ttd.lmbda=0.5")
    p.set_defaults(func=cmd_train)


def _add_compare(sub) -> None:
    """``compare``: configs over seeds."""
    p = sub.add_parser("compare", help="run learners over seeds (a config's seeds as one batched env, its batches "
                                       "in parallel processes); a table and a box plot")
    p.add_argument("--configs", nargs="+", required=True, help="config names or paths, e.g. ttd ga_rl")
    p.add_argument("--seeds", type=_positive_int, default=6, help="seeds 0 .. N-1 (default: 6)")
    p.add_argument("--seed-list", type=_nonnegative_int, nargs="+", help="explicit seeds instead of --seeds")
    p.add_argument("--out", required=True,
                   help="report directory, e.g. reports/NAME; runs go to OUT/runs/NAME-SEED, and a finished run "
                        "there is reused if it was made with the same settings (a run made with other overrides is "
                        "refused, naming the keys that differ: use another --out or delete it)")
    p.add_argument("--workers", type=_positive_int, help="processes (default: one per core)")
    p.add_argument("--batch", type=_positive_int, default=COMPARE_BATCH,
                   help=f"the new and stopped runs of a config go as batched envs of at most this many robots, each "
                        f"run the run it is alone (default: {COMPARE_BATCH}; more, smaller batches where a worker would have "
                        f"no task)")
    p.add_argument("--sequential", action="store_true",
                   help="run and test every seed alone, no batch, one after another on each worker (the path "
                        "before batches; the same runs)")
    p.add_argument("--evaluate", action="store_true", help="also test every final policy in the testing world")
    p.add_argument("--backend", choices=["process", "ray"], default="process",
                   help=BACKEND_HELP + " (Ray runs every seed alone)")
    p.add_argument("--address", help="Ray cluster address (default: start a local Ray)")
    p.add_argument("overrides", nargs="*", help="key=value overrides applied to every config")
    p.set_defaults(func=cmd_compare)


def _add_experiment(sub) -> None:
    """``experiment NAME``: the studies with a report."""
    p = sub.add_parser("experiment", help="run a study with a report: the paper's table (paper), the factor study, "
                       "generality, the mappers' capacity, adaptation after a move, failures by corner angle (a TTD or "
                       "GA + RL config's seeds as one batched env, --sequential one after another)")
    p.add_argument("name", choices=["paper", "factors", "generality", "mappers", "adaptation", "corners"],
                   help="the experiment: paper (Table of §5 and the DQN baseline), factors (one factor at a time "
                        "from the defaults, TTD and GA + RL, with a table, a plot and where GA + RL's robot time goes) "
                        "or generality (each learner trained in the training world and in a generated set of rooms, "
                        "tested in a held-out generated suite and the testing world) or mappers (the capacity "
                        "of every candidate state mapper of configs/mappers/ on one held-out suite) or adaptation "
                        "(learners trained in the training world moved to each held-out room, learning on there "
                        "with train --from, beside the same learners from scratch) or corners (failures by "
                        "concave corner angle: one kite room per angle, the proof's controller, its clone, configs "
                        "trained in their world and learning in the room)")
    p.add_argument("--out",
                   help="report directory (default: reports/NAME); runs go to OUT/runs/..., and a finished "
                        "run there is reused if it was made with the same settings; one made with others (e.g. by an "
                        "earlier --quick) is refused, naming the keys that differ: use separate --out directories "
                        "for --quick and full runs, or delete the old runs")
    p.add_argument("--quick", action="store_true",
                   help="a smoke run of a few minutes: paper: 2 seeds of each learner and smaller budgets; generality, "
                        "adaptation: 1 seed, 2 rooms and smaller budgets")
    p.add_argument("--ttd-seeds", type=_nonnegative_int, help="TTD seeds (default 6)")
    p.add_argument("--garl-seeds", type=_nonnegative_int, help="GA + RL seeds (default 19)")
    p.add_argument("--advice-seeds", type=_nonnegative_int, help="seeds of each advice variant (default 10)")
    p.add_argument("--dqn-seeds", type=_nonnegative_int, help="DQN baseline seeds (default 3)")
    p.add_argument("--factors", help="factors: a comma-separated subset of the factors (default: all; "
                                     "see torch_garl.experiments.factors.FACTORS)")
    p.add_argument("--seeds", type=_nonnegative_int,
                   help="factors, generality, adaptation, corners: how many seeds each row runs (default 10, 3, 5 "
                        "and 5; corners: 0 with --in-place-seeds learns in place alone)")
    p.add_argument("--first-seed", type=_nonnegative_int,
                   help="factors, generality, adaptation: the first seed (default 100, 200 and 200: off the paper "
                        "experiment's 0-18)")
    p.add_argument("--learners", help="factors, generality, adaptation: which learners (default ttd,ga_rl; "
                                      "ttd,ga_rl,dqn; ttd,ga_rl,dqn)")
    p.add_argument("--profile", choices=["ideal", "noisy"], default="noisy",
                   help="generality, adaptation: the sonar of every run and test (default noisy)")
    p.add_argument("--train-rooms", type=_positive_int, default=6, help="generality: rooms in the training set (default 6)")
    p.add_argument("--test-rooms", type=_positive_int, default=6,
                   help="generality, adaptation: rooms in the held-out suite (default 6)")
    p.add_argument("--train-seed", type=_nonnegative_int, help="generality: seed of the generated training set (default 1001)")
    p.add_argument("--test-seed", type=_nonnegative_int,
                   help="generality, adaptation, mappers: seed of the held-out suite (default 7; mappers: 4242)")
    p.add_argument("--proof-seeds", type=_positive_int,
                   help="generality, adaptation, mappers: noise seeds each generated room is proved with (default 1; "
                        "mappers: 3)")
    p.add_argument("--minutes", type=float,
                   help="mappers, corners: simulated minutes per start pose of each test (default 10 and 5)")
    p.add_argument("--configs", nargs="+", help="corners: config names or paths (default: ga_rl_general)")
    p.add_argument("--angles", help="corners: corner angles, FIRST:LAST:STEP or a list, degrees (default 45:90:5)")
    p.add_argument("--in-place-seeds", type=_nonnegative_int, default=0,
                   help="corners: seeds of each config learning from scratch in each corner room (default 0)")
    p.add_argument("--in-place-angles", help="corners: the corner rooms to learn in (default: every angle; none: "
                                                 "only --in-place-suite's rooms)")
    p.add_argument("--in-place-suite", metavar="DIR",
                   help="corners: a folder of rooms (e.g. from `worlds generate`) each config also learns in from "
                        "scratch, --in-place-seeds seeds a room")
    p.add_argument("--suites", nargs="+", default=[], metavar="DIR",
                   help="corners: held-out folders of rooms (e.g. from `worlds generate`) to test every trained run in "
                        "too, beside the testing world")
    p.add_argument("--regimes", help="generality: comma-separated, 'training world' and/or 'generated set' (default both)")
    p.add_argument("--rooms", help="adaptation: comma-separated indices of the held-out suite's rooms to move the "
                                   "learners to (default: all --test-rooms)")
    p.add_argument("--mappers", help="generality, adaptation: comma-separated state mappers, 'paper' (the shipped SOM's recipe), "
                                     "shipped names of configs/mappers/ (general, ...) and/or SOM config YAML files "
                                     "(default: paper); mappers: the candidates NAME@DATA, DATA training or set "
                                     "(default: torch_garl.experiments.mappers.CANDIDATES)")
    p.add_argument("overrides", nargs="*", help="paper, factors, generality, adaptation: key=value overrides for "
                                               "every run (e.g. a smaller convergence.max_steps; after --quick's, so "
                                               "they win); mappers takes none")
    p.add_argument("--workers", type=_positive_int, help="processes (default: one per core)")
    p.add_argument("--batch", type=_positive_int, default=COMPARE_BATCH,
                   help=f"the new and stopped runs of a config (and its overrides; adaptation's moved "
                        f"runs too, train --from, each from its own source) go as batched envs of at most "
                        f"this many robots, each run the run it is alone (default: {COMPARE_BATCH}; more, smaller batches "
                        f"where a worker would have no task), and the runs' tests "
                        f"go so too; mappers trains no runs")
    p.add_argument("--sequential", action="store_true",
                   help="run and test every seed alone, no batch, one after another on each worker (the path "
                        "before batches; the same runs and report)")
    p.add_argument("--backend", choices=["process", "ray"], default="process",
                   help=BACKEND_HELP + " (Ray runs every seed alone)")
    p.add_argument("--address", help="Ray cluster address (default: start a local Ray)")
    p.set_defaults(func=cmd_experiment)


def _add_evaluate(sub) -> None:
    """``evaluate``: the test of protocol §7."""
    p = sub.add_parser("evaluate", help="test a run's final policy (protocol §7), or the fuzzy controller alone")
    p.add_argument("--run", help="run directory")
    p.add_argument("--policy", choices=["fuzzy"], help="instead of a run: the fuzzy controller alone")
    p.add_argument("--alpha", type=float, default=1.0, help="with --policy fuzzy: the advice gain")
    p.add_argument("--out", help="with --policy fuzzy: where to write the metrics (default: reports/fuzzy-alphaA)")
    p.add_argument("--world", help="world to test in (default: the config's test.world, testing)")
    p.add_argument("--worlds", metavar="DIR",
                   help="with --run: test in every world (*.yaml) of folder DIR (e.g. from `worlds generate`); "
                        "writes RUN/eval_worlds_DIR.md (table per world and overall), .png (all trajectories) "
                        "and .json")
    p.add_argument("--minutes", type=float, help="simulated minutes per start pose (default: 10)")
    p.add_argument("--profile", choices=SONAR_PROFILES,
                   help="sonar profile of the test (default: the run's env.profile; for --policy fuzzy: noisy)")
    p.set_defaults(func=cmd_evaluate)


def _add_export(sub) -> None:
    """``export``: a run's final policy as tensors only."""
    p = sub.add_parser("export", help="write a run's final policy as tensors only (.pt or safetensors)")
    p.add_argument("--run", required=True, help="run directory")
    p.add_argument("--out", required=True, help="output file, e.g. policy.pt or policy.safetensors")
    p.add_argument("--format", choices=["pt", "safetensors"],
                   help="file format (default: by the suffix of --out: .safetensors or .pt; pt otherwise); "
                        "a format the suffix contradicts is refused")
    p.set_defaults(func=cmd_export)


def _add_committee(sub) -> None:
    """``committee``: the majority vote of several runs' greedy policies, as a run directory."""
    p = sub.add_parser("committee", help="write the majority vote of finished tabular runs of one config (seeds) "
                                         "as a run directory that evaluate, render and export take")
    p.add_argument("--runs", nargs="+", required=True, metavar="RUN",
                   help="run directories of one config that differ in their seeds only (at least 2)")
    p.add_argument("--out", required=True, help="the committee's run directory")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it holds anything")
    p.set_defaults(func=cmd_committee)


def _add_collect_sonar(sub) -> None:
    """``collect-sonar``: a sonar dataset from the simulator."""
    p = sub.add_parser("collect-sonar", help="record sonar readings near walls (scripted follower + perturbations)")
    p.add_argument("--world", nargs="+", default=["training"],
                   help="world name or YAML path (default: training); several, or a folder of world files, make a "
                        "world set: each robot starts in a room drawn at random")
    p.add_argument("--steps", type=_positive_int, default=20000, help="readings to record (default: 20000)")
    p.add_argument("--robots", type=int, default=16, help="robots driven side by side (default: 16)")
    p.add_argument("--perturb", type=float, default=0.05,
                   help="probability per step of starting a burst of random actions (default: 0.05)")
    p.add_argument("--burst", type=int, nargs=2, default=[3, 8], metavar=("MIN", "MAX"),
                   help="burst length in steps (default: 3 8)")
    p.add_argument("--profile", choices=SONAR_PROFILES, default=DEFAULT_PROFILE, help=PROFILE_HELP)
    p.add_argument("--seed", type=int, default=0, help="seeds the sonar noise and the perturbations (default: 0)")
    p.add_argument("--out", required=True, help="dataset file: .npz, or .csv with a header")
    p.set_defaults(func=cmd_collect_sonar)


def _add_config(sub) -> None:
    """``config show``: a config's keys, values, defaults and comments."""
    from .config import available_configs

    config = sub.add_parser("config", help="show a config's keys, values, defaults and comments")
    config_sub = config.add_subparsers(dest="config_command", required=True)
    p = config_sub.add_parser("show", help="print a config's keys with their values, defaults and comments",
                              description="Print every key of a config (a shipped name such as ga_rl, ttd, som, or "
                                          "a YAML path) as YAML: its value there, its comment from the typed schema "
                                          "(torch_garl/config.py), and the built-in default where the file differs. "
                                          "Any key can be overridden on the command line: key=value.")
    p.add_argument("name", help=f"config name ({', '.join(available_configs())}) or YAML path")
    p.set_defaults(func=cmd_config_show)


def _add_som(sub) -> None:
    """``som``: train, evaluate, plot, test and rebuild a state mapper."""
    som = sub.add_parser("som", help="train, evaluate and plot the two-layer Kohonen state mapper")
    som_sub = som.add_subparsers(dest="som_command", required=True)
    for add in (_add_som_train, _add_som_eval, _add_som_plot, _add_som_capacity, _add_som_build_default):
        add(som_sub)


def _data_args(p, required: bool = True) -> None:
    """The options of a sonar dataset (``som train``, ``eval``, ``plot``)."""
    p.add_argument("--data", required=required, help="sonar dataset: CSV (with or without header), .npz or .pt")
    p.add_argument("--ring", help="ring description YAML (default: the Nomad's 16 sonars, metres)")
    p.add_argument("--skip-bad", action="store_true", help="skip malformed rows and report how many")


def _som_help() -> str:
    """The help of a ``--som`` option: a file, or the name of a shipped SOM."""
    from .assets import SHIPPED_SOMS

    return (f"a SOM file (.pt: `som train`, `som build-default --out`) or the name of a shipped one: "
            f"{', '.join(SHIPPED_SOMS)}")


def _add_som_train(som_sub) -> None:
    """``som train``."""
    p = som_sub.add_parser("train", help="train a SOM on a sonar dataset")
    _data_args(p)
    p.add_argument("--config", help="SOM config YAML (default: built-in defaults, as configs/som.yaml)")
    p.add_argument("--out", required=True, help="output .pt file")
    p.add_argument("overrides", nargs="*", help="key=value overrides of the SOM config, e.g. epochs=5")
    p.set_defaults(func=cmd_som_train)


def _add_som_eval(som_sub) -> None:
    """``som eval``."""
    p = som_sub.add_parser("eval", help="quality figures of a SOM on a dataset")
    p.add_argument("--som", required=True, help=_som_help())
    _data_args(p)
    p.set_defaults(func=cmd_som_eval)


def _add_som_plot(som_sub) -> None:
    """``som plot``."""
    p = som_sub.add_parser("plot", help="draw each layer's U-matrix and hit map")
    p.add_argument("--som", required=True, help=_som_help())
    _data_args(p, required=False)
    p.add_argument("--out", required=True, help="PNG file")
    p.set_defaults(func=cmd_som_plot)


def _add_som_capacity(som_sub) -> None:
    """``som capacity``: the mapper's ceiling without a learner."""
    p = som_sub.add_parser("capacity", help="the mapper's ceiling without a learner: the proof's controller cloned "
                           "onto its states, tested beside the controller",
                           description="Clone the proof's controller (nearest-echo wall follower) onto the SOM's "
                           "states from readings in --data-worlds (majority action per state; states without readings "
                           "take the controller's most common action), then run protocol 7's test of that table and "
                           "of the controller in every world of --worlds (same sonar, same noise seed). The shipped "
                           "`general` mapper's inputs are the proof's controller's own perception (the nearest echo on "
                           "the right, its direction, the distance ahead), so its clone is near the controller by "
                           "construction; the paper's `default` maps the raw readings.")
    p.add_argument("--som", required=True, help=_som_help())
    p.add_argument("--worlds", nargs="+", required=True, help="worlds to test in: names, files or folders of world files")
    p.add_argument("--data-worlds", nargs="+", default=["training"],
                   help="worlds whose readings build the clone (names, files or folders; default: training)")
    p.add_argument("--profile", choices=SONAR_PROFILES, default=DEFAULT_PROFILE, help=f"sonar profile (default: {DEFAULT_PROFILE})")
    p.add_argument("--steps", type=_positive_int, default=20000, help="readings per data world (default: 20000)")
    p.add_argument("--minutes", type=float, default=10.0, help="simulated minutes per start pose (default: 10)")
    p.add_argument("--seed", type=int, default=0, help="seeds the data and the test's sonar noise (default: 0)")
    p.add_argument("--out", help="folder for capacity.md and capacity.json")
    p.set_defaults(func=cmd_som_capacity)


def _add_som_build_default(som_sub) -> None:
    """``som build-default``: rebuild a shipped SOM."""
    from .assets import SHIPPED_SOMS

    p = som_sub.add_parser("build-default", help="rebuild the shipped default SOM from simulator data")
    p.add_argument("--steps", type=_positive_int, default=20000,
                   help="sonar readings collected in the training world to train it on (default: 20000, as shipped)")
    p.add_argument("--seed", type=int, default=0,
                   help="seeds the data collection and the SOM training (default: 0, as shipped)")
    p.add_argument("--name", choices=list(SHIPPED_SOMS), default="default",
                   help="which shipped SOM: default (the paper's two layers, 220 states) or general "
                        "(configs/mappers/general.yaml, one map over the nearest echo on the right and the distance ahead)")
    p.add_argument("--out", help="output .pt file (default: the installed package's assets/default_som.pt or "
                                  "general_som.pt, which replaces the shipped SOM that som: default / general loads; "
                                  "it says so)")
    p.set_defaults(func=cmd_som_build_default)


def build_parser() -> argparse.ArgumentParser:
    """The parser of the command line: the top-level options, then one ``_add_NAME`` per subcommand, in
    the order ``--help`` lists them. Each command loads what it needs when it runs (see the module
    docstring)."""
    from .version import __version__

    parser = argparse.ArgumentParser(
        prog="torch-garl", description="Fast robot learning by GA + RL (Rodriguez et al. 2007) on PyTorch and "
        "TorchRL: a simulated Nomad 200 learns to follow the wall on its right. Each subcommand has its own --help.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log INFO messages")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_worlds, _add_drive, _add_render, _add_plot, _add_train, _add_compare, _add_experiment,
                _add_evaluate, _add_export, _add_committee, _add_collect_sonar, _add_config, _add_som):
        add(sub)
    return parser


GC_THRESHOLD = (50_000, 20, 10)
"""Python's garbage collector as a command runs it (``gc.set_threshold``; a study's workers take the
same): a young collection every 50,000 allocations instead of 700, so that importing torch, TorchRL
and the learners (about 400,000 objects) is not walked again and again by full collections (about half
a second less a process) and a run's own many short-lived objects are collected as seldom (benchmarks/README.md).
Objects are freed as soon as nothing refers to them, whatever this says; only cycles wait for it."""


def main(argv: list[str] | None = None) -> int:
    gc.set_threshold(*GC_THRESHOLD)
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # key=value overrides may also stand after the options (``--out DIR seed=3``)
        stray = [a for a in extra if "=" not in a or a.startswith("-")]
        if stray or not hasattr(args, "overrides"):
            parser.error(f"unrecognized arguments: {' '.join(stray or extra)}")
        args.overrides = [*args.overrides, *extra]
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # here, not at exit: a closed pipe must raise inside this try
        return code
    except BrokenPipeError:  # stdout closed early (`... | head`): stop quietly, as other command-line tools do
        try:  # Python's own flush of stdout at exit must not fail again
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):  # no real file descriptor (e.g. captured in tests)
            pass
        return 141  # 128 + SIGPIPE, as a tool killed by the closed pipe
    except TorchGarlError as exc:
        print(f"torch-garl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        why = f" ({exc}; the same command resumes it)" if str(exc) else ""
        print(f"torch-garl {args.command}: interrupted{why}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
