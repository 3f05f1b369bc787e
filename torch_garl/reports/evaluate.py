"""The test of protocol §7: a final greedy policy runs in the testing world for 10 simulated minutes
from each of its start poses, without learning, and is scored.

:func:`evaluate_run` and :func:`evaluate_worlds` test one run; :func:`evaluate_runs` and
:func:`evaluate_worlds_runs` test several runs' policies in one batched env of groups of
robots, one group a run, each group the robots of that run's test alone (its seed's generator, its
own table or DQN network): the same files as the tests one after another."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import Iterator

import numpy as np
import torch

from ..config import RunConfig
from ..errors import ConfigError, RunDirError
from ..files.policy_file import read_policy_file
from ..files.runs import RunDir, atomic_write_text
from ..files.trajectory import load_trajectory, save_trajectory
from ..learners.dqn import DQNGreedyPolicy, load_dqn_policy
from ..learners.dqn_batch import StackedGreedyPolicy
from ..learners.tabular import read_visits
from ..perception.build import make_advice_blocks, make_env, make_learner_env
from ..perception.som import load_som
from ..rules.advice import load_fuzzy_config, make_advice
from ..rules.policy import ActionTablePolicy, ConstantPolicy, PopulationPolicy
from ..sim.nomad import DEFAULT_PROFILE, SONAR_PROFILES, TARGET_DISTANCE, minutes_to_steps, steps_to_minutes
from ..sim.simulator import SimConfig
from ..sim.world import World, load_world, world_files, world_label
from . import render, scoring

__all__ = ["test_policy", "evaluate_run", "evaluate_worlds", "evaluate_runs", "evaluate_worlds_runs", "evaluate_fuzzy",
           "render_run", "verdict", "world_files", "TEST_VERSION", "TEST_BATCH", "TEST_ROBOTS", "TEST_ROBOT_STEPS"]


TEST_VERSION = 2
"""Version of the test that wrote an ``eval_<world>.json`` (its ``test_version``). 1 (no field): the
robots did not start at the world's start poses (a reset to random start poses followed the one to
the start poses), so its figures are not the protocol §7 test. 2: start poses honoured; diagnostics."""

TEST_SEED_OFFSET = 7919
"""A test env is seeded with the run's seed plus this (its own stream, off the learner's)."""
TEST_BATCH = 32
"""Runs whose tests :func:`evaluate_runs` and :func:`evaluate_worlds_runs` step in one env, at most."""
TEST_ROBOTS = 64
"""Robots of one batched test, at most (a run's test is never split: a run of more start poses is
tested alone). Beyond a few dozen robots the sonar cast's temporaries (robots x wall segments x 144
rays) leave the cache and a robot-step costs more batched than alone (benchmarks/README.md)."""
TEST_ROBOT_STEPS = 500_000
"""Robot-steps of one batched test, at most: its trajectories are held in memory (a peak of about
0.8 kB a robot-step while TorchRL's rollout stacks them, measured: 400 MB at most), so long tests batch
fewer runs (10 min per start pose: 2,000 steps, 64 robots, 128,000 robot-steps)."""

_DIAGNOSTICS = ("distinct_failure_sites", "longest_clean_run_steps", "longest_clean_run_min", "wall_followed",
                "laps_per_start", "unvisited_state_share")


@torch.no_grad()
def test_policy(env, policy, minutes: float = 10.0, target: float = TARGET_DISTANCE,
                visits: torch.Tensor | None = None, score: bool = True) -> tuple[dict, dict]:
    """Run ``policy`` in ``env`` (batched, one robot per start pose of its world: robot k starts at
    start pose k) for ``minutes``, without learning; a failure restarts the robot by the env's own rule
    (its restart pose, back along its path). Returns (metrics, trajectories [K, T, ...]).

    Metrics, over all start poses and per pose (``per_start_pose[k]`` is the robot that started at
    ``start_poses[k]``): failures per 10 min, fraction of steps with r = 0, mean |d_right − D*|, bumper
    contacts, metres travelled while r = 0 ("along walls"), and the diagnostics of
    :mod:`torch_garl.reports.scoring`:

    | key | meaning |
    |---|---|
    | ``distinct_failure_sites`` | failure positions clustered greedily with a 1 m radius (``failure_sites``, the sites with their counts) |
    | ``longest_clean_run_steps`` / ``_min`` | the longest stretch without a failure of any robot (per pose: of that robot) |
    | ``wall_followed`` | share of the world's wall length followed within the reward band (``scoring.wall_followed``) |
    | ``laps_per_start`` | mean over robots of the times it went round the room (``scoring.laps``) |
    | ``unvisited_state_share`` | share of test steps in SOM states training never visited (with ``visits`` [S]) |

    With ``score=False`` only the trajectories are returned (metrics ``{}``), for a caller that scores
    them itself (the capacity test, whose world set of rooms is scored room by room).
    """
    base = env.base_env if hasattr(env, "base_env") else env
    trajectories = rollout_test(env, policy, minutes)
    if not score:
        return {}, trajectories
    return score_test(base.world, base.config, trajectories, minutes, target, visits), trajectories


@torch.no_grad()
def rollout_test(env, policy, minutes: float, groups: int = 1) -> dict:
    """The rollout of :func:`test_policy`: robot k from start pose k of the env's world, ``minutes``
    without learning; returns the trajectories [K, T, ...] as NumPy arrays (``pose``, ``next_pose``,
    ``sonar``, ``action``, ``reward``, ``failure``, ``bumper``, ``d_right`` and, with a mapper, ``state``).
    With ``groups`` G, the env holds G groups of K robots (robot g·K + k from start pose k) and the
    trajectories are [G·K, T, ...]."""
    base = env.base_env if hasattr(env, "base_env") else env
    starts = torch.as_tensor(base.world.start_poses, dtype=torch.float32).repeat(groups, 1)
    if groups != 1 and len(starts) != base.n_robots:
        raise ValueError(f"rollout_test: {groups} group(s) of the world's {len(base.world.start_poses)} start poses "
                         f"for an env of {base.n_robots} robots")
    steps = minutes_to_steps(minutes, base.config.control_period)
    td0 = env.reset(pose=starts)
    # auto_reset=False: rollout(auto_reset=True) would reset again, to random start poses (TorchRL note)
    traj = env.rollout(steps, policy, auto_reset=False, tensordict=td0, break_when_any_done=False)
    nxt = traj.get("next")
    out = {
        "pose": traj.get("pose").numpy(), "next_pose": nxt.get("pose").numpy(), "sonar": traj.get("sonar").numpy(),
        "action": traj.get("action").numpy(), "reward": nxt.get("reward").squeeze(-1).numpy(),
        "failure": nxt.get("failure").squeeze(-1).numpy(), "bumper": nxt.get("bumper").squeeze(-1).numpy(),
        "d_right": nxt.get("d_right").squeeze(-1).numpy(),
    }
    if "state" in traj.keys():
        out["state"] = traj.get("state").numpy()
    return out


def score_test(world: World, cfg, trajectories: dict, minutes: float, target: float = TARGET_DISTANCE,
               visits: torch.Tensor | None = None, starts=None) -> dict:
    """The metrics of :func:`test_policy` from its trajectories [K, T, ...] in ``world`` (robot k from
    ``starts[k]``, default the world's start poses); ``cfg`` the env's config (control period, speed,
    reward band, mount radius)."""
    starts = torch.as_tensor(world.start_poses if starts is None else starts, dtype=torch.float32)
    pose, next_pose = trajectories["pose"].astype(np.float64), trajectories["next_pose"].astype(np.float64)
    reward, failure, bumper = trajectories["reward"], trajectories["failure"], trajectories["bumper"]
    d_right = trajectories["d_right"]
    state = trajectories.get("state")
    step_len = cfg.linear_velocity * cfg.control_period
    per10 = 10.0 / minutes
    reach = cfg.d_right_max + cfg.sonar_mount_radius
    centre = scoring.room_centre(world)
    laps = scoring.laps(pose, next_pose, centre)
    clean = scoring.longest_clean_run(failure)
    in_band = reward == 0
    to_min = steps_to_minutes(1, cfg.control_period)  # minutes per step
    per_pose = []
    for k in range(len(starts)):
        sites, site_counts = scoring.failure_sites(next_pose[k][failure[k]][:, :2])
        row = {
            "start_pose": [round(float(v), 4) for v in starts[k].tolist()],
            "first_pose": [round(float(v), 4) for v in pose[k, 0].tolist()],
            "failures_per_10min": float(failure[k].sum() * per10),
            "fraction_r0": float(in_band[k].mean()),
            "mean_abs_d_right_error": float(np.abs(d_right[k] - target).mean()),
            "bumper_contacts": int(bumper[k].sum()),
            "metres_along_walls": float(in_band[k].sum() * step_len),
            "distinct_failure_sites": int(len(sites)),
            "failure_sites": _sites(sites, site_counts),
            "longest_clean_run_steps": int(clean[k]),
            "longest_clean_run_min": float(clean[k] * to_min),
            "wall_followed": scoring.wall_followed(world, next_pose[k], in_band[k], reach)[0],
            "laps": float(laps[k]),
        }
        if state is not None and visits is not None:
            row["unvisited_state_share"] = scoring.unvisited_share(state[k], visits.numpy())[0]
        per_pose.append(row)
    centres, counts = scoring.failure_sites(next_pose[failure][:, :2])
    metrics = {
        "test_version": TEST_VERSION,
        "world": world.name,
        "profile": cfg.profile,
        "minutes_per_start": minutes,
        "start_poses": len(starts),
        "failures_per_10min": float(failure.sum() * per10 / len(starts)),
        "fraction_r0": float(in_band.mean()),
        "mean_abs_d_right_error": float(np.abs(d_right - target).mean()),
        "bumper_contacts": int(bumper.sum()),
        "metres_along_walls": float(in_band.sum() * step_len),
        "distinct_failure_sites": int(len(centres)),
        "failure_sites": _sites(centres, counts),
        "longest_clean_run_steps": int(clean.max()),
        "longest_clean_run_min": float(clean.max() * to_min),
        "wall_followed": scoring.wall_followed(world, next_pose, in_band, reach)[0],
        "laps_per_start": float(laps.mean()),
        "room_centre": [round(float(v), 3) for v in centre],
        "per_start_pose": per_pose,
    }
    if state is not None and visits is not None:
        share, met, unseen = scoring.unvisited_share(state, visits.numpy())
        metrics.update(unvisited_state_share=share, test_states=met, unvisited_test_states=unseen)
    return metrics




def _sites(centres: np.ndarray, counts: np.ndarray) -> list[dict]:
    """Failure sites [C, 2] with their counts [C], busiest first, as JSON rows."""
    return [{"x": round(float(centres[j, 0]), 3), "y": round(float(centres[j, 1]), 3), "failures": int(counts[j])}
            for j in np.argsort(-counts, kind="stable")]


def _trapped(sites: list[dict]) -> bool:
    """Whether the busiest of these failure sites holds at least 80 % of their failures."""
    total = sum(s["failures"] for s in sites)
    return total > 0 and sites[0]["failures"] >= 0.8 * total


def _training_result(rd: RunDir, visits: dict | None) -> dict:
    """What the run's own summary says about training: converged, learning time, steps, and the
    greedy run that decided it (the convergence window when converged)."""
    summary = rd.read_summary() or {}
    cfg = rd.read_config()
    out = {k: summary.get(k) for k in ("converged", "learning_time_min", "minutes", "steps", "wall_s")}
    out["world"] = cfg.env.world
    out["convergence_window_steps"] = cfg.convergence.window
    if summary.get("converged"):
        out["final_greedy_run_steps"] = cfg.convergence.window  # the greedy trial that converged ran clean
    elif "best_trial" in summary:
        out["final_greedy_run_steps"] = summary["best_trial"]
    if visits is not None:
        v = visits["visits"]
        out["states_visited"] = int((v > 0).sum())
        out["states"] = int(len(v))
    return out


def _load_run(run: str | Path, profile: str | None):
    """(run dir, config with ``profile`` if given, greedy policy, SOM, visit record, visits [S] or None)."""
    rd = RunDir(run)
    cfg: RunConfig = rd.read_config()
    if not rd.policy_file.exists():
        raise RunDirError(f"{rd.path}: no final policy (policy.pt); has the run finished?")
    if profile is not None:
        if profile not in SONAR_PROFILES:
            raise ConfigError(f"evaluate: profile must be 'ideal' or 'noisy', found {profile!r}")
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, profile=profile))
    if cfg.learner == "dqn":
        policy = DQNGreedyPolicy(load_dqn_policy(rd.policy_file))
    else:
        tensors, _ = read_policy_file(rd.policy_file)
        policy = ActionTablePolicy(tensors["greedy"])
    som = load_som(rd.path / "som.pt") if (rd.path / "som.pt").exists() else load_som(cfg.som)
    record = read_visits(rd.path)
    visits = record["visits"] if record is not None and len(record["visits"]) == som.n_states else None
    return rd, cfg, policy, som, record, visits


def _test_world(world) -> tuple[str | list[str], int]:
    """(``world`` as the test env takes it: a name or path, or a list of them for a world set; its start poses K)."""
    return (world if isinstance(world, list) else str(world)), len(load_world(world).start_poses)


def _test_env(cfg: RunConfig, som, world, robots: int, seeds: list[int] | None = None):
    """The env of the protocol §7 test in ``world``: ``robots`` robots, the run's env settings with the
    paper's reward (no ``env.reward_shaping``), seeded off the learner (:data:`TEST_SEED_OFFSET`); with
    ``seeds``, one group of robots a seed, each the robots of that seed's test env alone."""
    return make_learner_env(cfg, som, make_advice_blocks(cfg), batch_size=(robots,), seed_offset=TEST_SEED_OFFSET,
                            world=world, shaped=False, seeds=seeds)


def _run_test(cfg: RunConfig, policy, som, visits, world, minutes: float) -> tuple[dict, dict]:
    """The protocol §7 test of ``policy`` in ``world`` (a world or a world set): one robot per start
    pose, the run's env settings with the paper's reward (no ``env.reward_shaping``)."""
    world, k = _test_world(world)
    return test_policy(_test_env(cfg, som, world, k), policy, minutes=minutes, visits=visits)


def _room_parts(suite: World, files: list, traj: dict) -> list[dict]:
    """Trajectories [K, T, ...] of a test in the world set ``suite`` of the rooms ``files``, split into
    each room's [K_room, T, ...], in the room's own coordinates."""
    out = []
    for r, f in enumerate(files):
        room = load_world(f)
        idx = np.flatnonzero(suite.start_parts == r)
        shift = np.array([*(suite.start_poses[idx[0], :2] - room.start_poses[0, :2]), 0.0], dtype=np.float32)
        part = {key: v[idx] for key, v in traj.items()}
        part["pose"], part["next_pose"] = part["pose"] - shift, part["next_pose"] - shift
        out.append(part)
    return out


def _rooms_side_by_side(cfg: RunConfig, policy, som, files: list, minutes: float) -> list[dict]:
    """The test in every world of ``files`` at once: the rooms side by side in one world set (10 m
    apart, beyond the sonar's reach: each robot meets only its own room), one robot per start pose of
    each; returns each room's trajectories [K_room, T, ...] in the room's own coordinates."""
    if len(files) == 1:
        return [_run_test(cfg, policy, som, None, files[0], minutes)[1]]
    world, k = _test_world([str(f) for f in files])
    env = _test_env(cfg, som, world, k)
    return _room_parts(env.base_env.world, files, rollout_test(env, policy, minutes))


@dataclasses.dataclass
class _Loaded:
    """A run loaded for its test (:func:`_load_run`): its directory, config (with the test's profile),
    greedy policy, mapper, visit record and visits [S] (or None)."""

    rd: RunDir
    cfg: RunConfig
    policy: object
    som: object
    record: dict | None
    visits: torch.Tensor | None


@dataclasses.dataclass
class _Test:
    """One test to run: a loaded run's policy in ``world`` (a name or path, or a list: a world set) for
    ``minutes`` per start pose. :func:`_run_tests` fills ``world_used`` (the world as the env loaded it),
    ``env_config`` and ``trajectories`` [K, T, ...]."""

    run: _Loaded
    world: str | list[str]
    minutes: float
    world_used: World | None = None
    env_config: object = None
    trajectories: dict | None = None

    @property
    def starts(self) -> int:
        """K: the start poses of the test's world (one robot each)."""
        return len(load_world(self.world).start_poses)


def _som_digest(som) -> str:
    """A digest of a mapper's class, config and tensors: two runs whose digests agree map alike."""
    h = hashlib.sha256(f"{type(som).__qualname__}|{getattr(som, 'config', None)!r}".encode())
    for name, t in sorted(som.state_dict().items()):
        h.update(f"|{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def _shared_key(test: _Test, starts: int) -> str | None:
    """What the tests of one batched env share: the env's settings in the test's world, the advice,
    the mapper, the minutes and the table's shape (all but the seed and the table); None for a test that
    runs alone (a world of a single start pose, ``starts``). A table's shape, or a DQN network's
    parameters' shapes and clip, are part of it: the tests of one env act by one kind of policy."""
    run = test.run
    if isinstance(run.policy, ActionTablePolicy):
        policy = ["table", list(run.policy.table.shape)]
    elif isinstance(run.policy, DQNGreedyPolicy):
        policy = ["dqn", [list(t.shape) for t in run.policy.net.parameters()], run.policy.net.clip.tolist()]
    else:
        return None
    if starts < 2:
        return None
    env_cfg = dataclasses.replace(run.cfg.env, world=test.world)
    return json.dumps([dataclasses.asdict(env_cfg), dataclasses.asdict(run.cfg.advice), _som_digest(run.som),
                       test.minutes, policy], sort_keys=True, default=str)


def _schedule(tests: list[_Test], batch: int) -> list[list[int]]:
    """The tests' indices in the envs that run them: tests of one :func:`_shared_key` in chunks of at most
    ``batch`` runs, :data:`TEST_ROBOTS` robots and :data:`TEST_ROBOT_STEPS` robot-steps, in order; every
    other test alone (first)."""
    chunks, shared = [], {}
    for i, test in enumerate(tests):
        k = test.starts
        key = _shared_key(test, k)
        if key is None:
            chunks.append([i])
        else:
            shared.setdefault(key, (k, []))[1].append(i)
    for k, members in shared.values():
        first = tests[members[0]]
        steps = minutes_to_steps(first.minutes, first.run.cfg.env.control_period)
        size = max(1, min(batch, TEST_ROBOTS // k, TEST_ROBOT_STEPS // max(1, k * steps)))
        chunks += [members[j:j + size] for j in range(0, len(members), size)]
    return chunks


@torch.no_grad()
def _run_tests(tests: list[_Test], batch: int) -> Iterator[list[int]]:
    """Run every test (:func:`_schedule`), filling its ``world_used``, ``env_config`` and ``trajectories``,
    and yield the indices of the tests of each env once it has run: a test alone as :func:`_run_test`
    runs it; tests together in one env of G groups of K robots, group g the K robots of test g's env
    alone (its run's seed's generator) acting from its run's table or network (a DQN run's:
    :class:`~torch_garl.learners.dqn_batch.StackedGreedyPolicy`)."""
    for chunk in _schedule(tests, batch):
        group = [tests[i] for i in chunk]
        first = group[0]
        world, k = _test_world(first.world)
        if len(group) == 1:
            env = _test_env(first.run.cfg, first.run.som, world, k)
            policy = first.run.policy
        else:
            env = _test_env(first.run.cfg, first.run.som, world, len(group) * k, seeds=[t.run.cfg.seed for t in group])
            policy = StackedGreedyPolicy([t.run.policy.net for t in group]) \
                if isinstance(first.run.policy, DQNGreedyPolicy) else \
                PopulationPolicy(torch.stack([t.run.policy.table for t in group]).repeat_interleave(k, 0))
        traj = rollout_test(env, policy, first.minutes, groups=len(group))
        for g, test in enumerate(group):
            test.world_used, test.env_config = env.base_env.world, env.base_env.config
            test.trajectories = {key: v[g * k:(g + 1) * k] for key, v in traj.items()}
        del env, traj
        yield chunk


def _test_minutes(cfg: RunConfig, minutes: float | None) -> float:
    """The minutes per start pose of a run's test: ``minutes``, checked, or the config's ``test.minutes``."""
    if minutes is not None and not (math.isfinite(minutes) and minutes > 0):
        raise ConfigError(f"minutes: expected simulated minutes per start pose > 0, found {minutes}")
    return cfg.test.minutes if minutes is None else minutes


def _other_profile(rd: RunDir, profile: str | None) -> str | None:
    """``profile`` when it is not the run's own sonar profile (a test beside the standard one), else None."""
    return None if profile is None or profile == rd.read_config().env.profile else profile


def _check_batch(batch: int | None, runs) -> list:
    """The runs as a list, checked: distinct run directories, and ``batch`` None or a whole number >= 1."""
    runs = list(runs)
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int) or batch < 1):
        raise ConfigError(f"batch: expected a whole number of runs >= 1 or None (one after another), found {batch!r}")
    paths = [str(Path(r).resolve()) for r in runs]
    twice = sorted({p for p in paths if paths.count(p) > 1})
    if twice:
        raise ConfigError(f"runs: each run directory once, found {', '.join(twice)} more than once")
    return runs


def _save_run_test(run: _Loaded, world, minutes: float, other_profile: str | None, metrics: dict, traj: dict,
                   train_metrics: dict | None) -> tuple[dict, Path]:
    """Write a run's test as :func:`evaluate_run` does (``eval_<world>.npz``, then ``.json``); returns
    (metrics with ``run``, ``training`` and, given ``train_metrics``, ``training_world``; the json path)."""
    rd, cfg = run.rd, run.cfg
    other = None if minutes == cfg.test.minutes else minutes  # not the standard test: another file name
    metrics["run"] = str(rd.path)
    metrics["training"] = _training_result(rd, run.record)
    if train_metrics is not None:
        metrics["training_world"] = {k: train_metrics[k] for k in ("world", "failures_per_10min", *_DIAGNOSTICS)
                                     if k in train_metrics}
    # the trajectories first: eval_<world>.json, written last and atomically, means the test is complete
    save_trajectory(rd.eval_file(world, other, ".npz", other_profile), traj,
                    {"world": world, "run": str(rd.path), "policy": "greedy", "profile": cfg.env.profile})
    out = atomic_write_text(rd.eval_file(world, other, profile=other_profile), json.dumps(metrics, indent=2))
    return metrics, out


def evaluate_run(run: str | Path, world: str | None = None, minutes: float | None = None,
                 profile: str | None = None, compare_training: bool = True) -> tuple[dict, Path]:
    """Test the final policy of run directory ``run`` (protocol §7); writes ``eval_<world>.json`` and the
    trajectories ``eval_<world>.npz`` there (``eval_<world>_<minutes>min.*`` for ``minutes`` other than
    the config's ``test.minutes``). Returns (metrics, json path).

    ``profile`` (``"ideal"`` or ``"noisy"``) replaces the run's sonar profile for the test; a profile
    other than the run's own writes ``eval_<world>_<profile>.*``, beside the standard test's files. The metrics
    carry ``training``: the run's own result (converged, learning time, states visited in training)
    and, unless ``world`` is the training world or ``compare_training`` is false, ``training_world``:
    the same test (same minutes, same profile) in the run's training world, so that the two can be
    read side by side. The share of test steps in states training never visited needs the run's
    visit record (``visits.pt``, written with the final policy since test version 2)."""
    loaded = _Loaded(*_load_run(run, profile))
    cfg = loaded.cfg
    world = world or cfg.test.world
    minutes = _test_minutes(cfg, minutes)
    metrics, traj = _run_test(cfg, loaded.policy, loaded.som, loaded.visits, world, minutes)
    train_metrics = None
    if compare_training and world_label(world) != world_label(cfg.env.world):
        train_metrics, _ = _run_test(cfg, loaded.policy, loaded.som, loaded.visits, cfg.env.world, minutes)
    return _save_run_test(loaded, world, minutes, _other_profile(loaded.rd, profile), metrics, traj, train_metrics)


def evaluate_runs(runs, world: str | None = None, minutes: float | None = None, profile: str | None = None,
                  compare_training: bool = True, batch: int | None = TEST_BATCH) -> list[tuple[dict, Path]]:
    """:func:`evaluate_run` of every run of ``runs`` (run directories), their tests together: returns, in ``runs``' order, what :func:`evaluate_run` returns for each, and writes the
    same files (the same bytes of ``eval_<world>.json``, the same trajectories in ``.npz``).

    Tests whose envs differ only in their seed (the same env settings in the same world, advice, mapper
    and minutes) run as one batched env of groups of robots, one group a run: group g holds the K
    robots (one a start pose) of run g's test alone, draws from the generator its env alone would
    (seeded as :func:`evaluate_run` seeds it) and acts from run g's greedy table (a DQN run's: its
    network; tables and networks in envs apart). At most ``batch`` runs, :data:`TEST_ROBOTS` robots and
    :data:`TEST_ROBOT_STEPS` robot-steps go in one env; a world of one start pose runs alone.
    ``batch=None`` tests the runs one after another
    (:func:`evaluate_run`). ``world`` None: each run's own ``test.world``. Batched, every run is loaded
    (a missing policy refused) before any test runs; a run given twice, or a ``batch`` that is not a whole
    number >= 1 or None, is a :class:`ConfigError`."""
    runs = _check_batch(batch, runs)
    if batch is None or batch == 1:
        return [evaluate_run(r, world=world, minutes=minutes, profile=profile, compare_training=compare_training)
                for r in runs]
    loaded = [_Loaded(*_load_run(r, profile)) for r in runs]
    tests, plans, owner = [], [], []
    for j, run in enumerate(loaded):
        own = world or run.cfg.test.world
        m = _test_minutes(run.cfg, minutes)
        tests.append(_Test(run, own, m))
        train = compare_training and world_label(own) != world_label(run.cfg.env.world)
        if train:
            tests.append(_Test(run, run.cfg.env.world, m))
        plans.append((run, own, m, len(tests) - 1 - train, len(tests) - 1 if train else None))
        owner += [j] * (1 + train)
    left = [1 + (p[4] is not None) for p in plans]
    out: list = [None] * len(plans)
    for done in _run_tests(tests, batch):
        for i in done:
            j = owner[i]
            left[j] -= 1
            if left[j]:
                continue
            run, own, m, at, train_at = plans[j]  # both of the run's tests have run: write it, keep no trajectory
            mine = [None if x is None else tests[x] for x in (at, train_at)]
            scored = [None if t is None else score_test(t.world_used, t.env_config, t.trajectories, m, visits=run.visits)
                      for t in mine]
            out[j] = _save_run_test(run, own, m, _other_profile(run.rd, profile), scored[0], mine[0].trajectories,
                                    scored[1])
            for t in mine:
                if t is not None:
                    t.trajectories = None
    return out


def _save_worlds_test(run: _Loaded, worlds, files: list, loaded: list[World], minutes: float,
                      parts: list[dict]) -> tuple[dict, dict[str, Path]]:
    """Score a run's test over the worlds ``files`` (``parts``: each world's trajectories [K_room, T, ...])
    and write it as :func:`evaluate_worlds` does; returns (report, paths)."""
    rd, cfg, visits = run.rd, run.cfg, run.visits
    rows, panels = [], []
    for f, world, traj in zip(files, loaded, parts):
        metrics = score_test(world, cfg.env, traj, minutes, visits=visits)
        row = {k: v for k, v in metrics.items() if k not in ("per_start_pose", "room_centre")}
        row["file"] = f.name
        rows.append(row)
        panels.append((world, [{k: v[i] for k, v in traj.items()} for i in range(traj["pose"].shape[0])], row))
    poses = sum(r["start_poses"] for r in rows)
    overall = {
        "worlds": len(rows),
        "start_poses": poses,
        "failures_per_10min": sum(r["failures_per_10min"] * r["start_poses"] for r in rows) / poses,
        "worlds_without_failure": sum(r["failures_per_10min"] == 0 for r in rows),
        "fraction_r0": sum(r["fraction_r0"] * r["start_poses"] for r in rows) / poses,
        "bumper_contacts": sum(r["bumper_contacts"] for r in rows),
        "distinct_failure_sites": sum(r["distinct_failure_sites"] for r in rows),
        "longest_clean_run_steps": max(r["longest_clean_run_steps"] for r in rows),
        "wall_followed": sum(r["wall_followed"] for r in rows) / len(rows),
        "laps_per_start": sum(r["laps_per_start"] * r["start_poses"] for r in rows) / poses,
    }
    if all("unvisited_state_share" in r for r in rows):
        overall["unvisited_state_share"] = sum(r["unvisited_state_share"] * r["start_poses"] for r in rows) / poses
    report = {"test_version": TEST_VERSION, "run": str(rd.path), "worlds_folder": str(worlds), "profile": cfg.env.profile,
              "minutes_per_start": minutes, "training": _training_result(rd, run.record), "overall": overall,
              "per_world": rows}
    stem = f"eval_worlds_{Path(worlds).resolve().name}"
    paths = {"table": rd.path / f"{stem}.md", "figure": rd.path / f"{stem}.png", "json": rd.path / f"{stem}.json"}
    atomic_write_text(paths["table"], worlds_table(report))
    render.render_worlds_png(paths["figure"], panels, f"run {rd.path.name} ({cfg.learner}, seed {cfg.seed}): greedy "
                             f"policy, {minutes:g} min per start pose, {cfg.env.profile} sonar")
    atomic_write_text(paths["json"], json.dumps(report, indent=2))
    return report, paths


def evaluate_worlds(run: str | Path, worlds: str | Path, minutes: float | None = None,
                    profile: str | None = None) -> tuple[dict, dict[str, Path]]:
    """The protocol §7 test of run ``run``'s final policy in every world of folder ``worlds`` (each world
    loaded and validated first: a bad file is an error before any test runs). Writes, in the run
    directory, ``eval_worlds_<folder>.json`` (per world: the metrics of :func:`test_policy` without the
    per-pose rows; overall: failures per 10 min over all start poses of all worlds, and the
    diagnostics summed or taken over the worlds), ``eval_worlds_<folder>.md`` (the table) and
    ``eval_worlds_<folder>.png`` (every world's trajectories, a grid of small panels). Returns
    (report, {"json": ..., "table": ..., "figure": ...}). The worlds are tested side by side in one
    env (a world set, each robot in its own room; one rollout for the whole folder), each scored in
    its own coordinates as :func:`test_policy` scores one world."""
    files = world_files(worlds, "--worlds")
    loaded = [load_world(f) for f in files]  # every file valid before any test
    run = _Loaded(*_load_run(run, profile))
    minutes = _test_minutes(run.cfg, minutes)
    return _save_worlds_test(run, worlds, files, loaded, minutes,
                             _rooms_side_by_side(run.cfg, run.policy, run.som, files, minutes))


def evaluate_worlds_runs(runs, worlds: str | Path, minutes: float | None = None, profile: str | None = None,
                         batch: int | None = TEST_BATCH) -> list[tuple[dict, dict[str, Path]]]:
    """:func:`evaluate_worlds` of every run of ``runs`` over folder ``worlds``, their tests
    together (as :func:`evaluate_runs` batches them: one group of robots a run, at most ``batch`` runs,
    :data:`TEST_ROBOTS` robots and :data:`TEST_ROBOT_STEPS` robot-steps an env): returns, in ``runs``'
    order, what :func:`evaluate_worlds` returns for each, and writes the same files
    (``eval_worlds_<folder>.json``, ``.md``, ``.png``). ``batch=None`` tests the runs one after another
    (:func:`evaluate_worlds`). Batched, every world and every run is loaded before any test runs."""
    runs = _check_batch(batch, runs)
    if batch is None or batch == 1:
        return [evaluate_worlds(r, worlds, minutes=minutes, profile=profile) for r in runs]
    files = world_files(worlds, "--worlds")
    loaded = [load_world(f) for f in files]  # every file valid before any test
    runs = [_Loaded(*_load_run(r, profile)) for r in runs]
    world = str(files[0]) if len(files) == 1 else [str(f) for f in files]
    tests = [_Test(run, world, _test_minutes(run.cfg, minutes)) for run in runs]
    out: list = [None] * len(tests)
    for done in _run_tests(tests, batch):
        for i in done:  # each run's files as its env has run, keeping no trajectory
            t = tests[i]
            parts = [t.trajectories] if len(files) == 1 else _room_parts(t.world_used, files, t.trajectories)
            out[i] = _save_worlds_test(t.run, worlds, files, loaded, t.minutes, parts)
            t.trajectories = None
    return out


_WORLD_COLUMNS = (("failures per 10 min", "failures_per_10min", "{:.1f}"), ("start poses", "start_poses", "{}"),
                  ("distinct failure sites", "distinct_failure_sites", "{}"),
                  ("longest run without a failure (steps)", "longest_clean_run_steps", "{}"),
                  ("wall followed in band", "wall_followed", "{:.0%}"), ("laps per start", "laps_per_start", "{:.1f}"),
                  ("steps with r = 0", "fraction_r0", "{:.1%}"), ("bumper contacts", "bumper_contacts", "{}"),
                  ("test steps in unvisited states", "unvisited_state_share", "{:.1%}"))


def worlds_table(report: dict) -> str:
    """The Markdown table of :func:`evaluate_worlds`: one row per world, then the overall row."""
    head = "| world | " + " | ".join(c[0] for c in _WORLD_COLUMNS) + " |"
    lines = [f"Test of {report['run']} over {report['worlds_folder']} ({report['profile']} sonar, "
             f"{report['minutes_per_start']:g} simulated min per start pose)", "", head,
             "|" + "---|" * (len(_WORLD_COLUMNS) + 1)]
    for r in [*report["per_world"], {**report["overall"], "world": "**all worlds**"}]:
        cells = ["–" if r.get(key) is None else fmt.format(r[key]) for _, key, fmt in _WORLD_COLUMNS]
        lines.append(f"| {r['world']} | " + " | ".join(cells) + " |")
    o = report["overall"]
    lines += ["", f"{o['worlds_without_failure']} of {o['worlds']} worlds without a failure; "
              f"{o['failures_per_10min']:.1f} failures per 10 min over all {o['start_poses']} start poses."]
    return "\n".join(lines) + "\n"


def verdict(metrics: dict) -> str:
    """One sentence that says what the training result and the test result mean together: converged
    or not in training; then, in the tested world, no failure, or a *trap* (the busiest failure site,
    1 m clusters, holds at least 80 % of the failures: one place the controller cannot pass), or every
    failing robot trapped at a place of its own (each robot's busiest site holds 80 % of its
    failures), or failures spread over many sites (the controller does not do the task there)."""
    t = metrics.get("training", {})
    f, sites = metrics["failures_per_10min"], metrics.get("failure_sites", [])
    if t.get("converged"):
        head = f"converged in training ({t.get('final_greedy_run_steps')} greedy steps without a failure)"
    elif t:
        head = "did not converge in training"
    else:
        head = "tested"
    if f == 0:
        return f"{head}; no failure in {metrics['world']}"
    total = sum(s["failures"] for s in sites)
    failing = [r for r in metrics.get("per_start_pose", []) if r.get("failure_sites")]
    if _trapped(sites):
        where = f"most of them ({sites[0]['failures']} of {total}) at one place, ({sites[0]['x']:.1f}, {sites[0]['y']:.1f}): a trap"
    elif failing and all(_trapped(r["failure_sites"]) for r in failing):
        where = f"each failing robot caught at one place ({len(sites)} places in all): traps"
    else:
        where = f"at {len(sites)} distinct places: the controller does not do the task there"
    sep = ", yet" if t.get("converged") else ";"
    return f"{head}{sep} fails in {metrics['world']}: {f:.1f} failures per 10 min, {where}"


def evaluate_fuzzy(alpha: float = 1.0, world: str = "testing", minutes: float = 10.0, out: str | Path | None = None,
                   profile: str = DEFAULT_PROFILE, seed: int = 0, fuzzy: str | None = None) -> tuple[dict, Path | None]:
    """The protocol §7 test of the support module's fuzzy controller alone (alpha x theta_fuzzy every step)."""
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
    save_trajectory(out / f"eval_{Path(world).stem}.npz", traj, {"world": world, "policy": metrics["policy"]})
    atomic_write_text(path, json.dumps(metrics, indent=2))
    return metrics, path


def render_run(run: str | Path, out: str | Path, world: str | None = None) -> tuple[Path, World]:
    """Draw run ``run``'s final greedy policy from each start pose of ``world`` (default: the run's
    ``test.world``) into the PNG ``out``, testing it there first if no trajectories are saved
    (``eval_WORLD.npz``); returns (the PNG's path, the world)."""
    rd = RunDir(run)
    cfg = rd.read_config()
    world_name = world or cfg.test.world
    npz = rd.path / f"eval_{Path(world_name).stem}.npz"
    if not npz.exists():
        evaluate_run(run, world=world_name)
    traj, _ = load_trajectory(npz)
    trajectories = [{k: v[i] for k, v in traj.items()} for i in range(traj["pose"].shape[0])]
    title = (f"run {Path(run).resolve().name} ({cfg.learner}, seed {cfg.seed}): greedy policy in "
             f"{{world}}, {traj['pose'].shape[1]} steps per start pose")  # names the run, never a path
    w = load_world(world_name)
    return render.render_png(out, w, trajectories, title=title.replace("{world}", w.name), sonar=SimConfig().sonar), w

