"""The test of protocol §7: a final greedy policy runs in the testing world for 10 simulated minutes
from each of its start poses, without learning, and is scored."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import torch

from ..config import RunConfig
from ..errors import ConfigError, RunDirError
from ..files.policy_file import read_policy_file
from ..files.runs import RunDir, atomic_write_text
from ..files.trajectory import load_trajectory, save_trajectory
from ..learners.dqn import DQNGreedyPolicy, load_dqn_policy
from ..learners.tabular import read_visits
from ..perception.build import make_advice_blocks, make_env, make_learner_env
from ..perception.som import load_som
from ..rules.advice import load_fuzzy_config, make_advice
from ..rules.policy import ActionTablePolicy, ConstantPolicy
from ..sim.nomad import DEFAULT_PROFILE, SONAR_PROFILES, TARGET_DISTANCE, minutes_to_steps, steps_to_minutes
from ..sim.simulator import SimConfig
from ..sim.world import World, load_world, world_files, world_label
from . import render, scoring

__all__ = ["test_policy", "evaluate_run", "evaluate_worlds", "evaluate_fuzzy", "render_run",
           "verdict", "world_files", "TEST_VERSION"]


TEST_VERSION = 2
"""Version of the test that wrote an ``eval_<world>.json`` (its ``test_version``). 1 (no field): the
robots did not start at the world's start poses (a reset to random start poses followed the one to
the start poses), so its figures are not the protocol §7 test. 2: start poses honoured; diagnostics."""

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
def rollout_test(env, policy, minutes: float) -> dict:
    """The rollout of :func:`test_policy`: robot k from start pose k of the env's world, ``minutes``
    without learning; returns the trajectories [K, T, ...] as NumPy arrays (``pose``, ``next_pose``,
    ``sonar``, ``action``, ``reward``, ``failure``, ``bumper``, ``d_right`` and, with a mapper, ``state``)."""
    base = env.base_env if hasattr(env, "base_env") else env
    starts = torch.as_tensor(base.world.start_poses, dtype=torch.float32)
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


def _run_test(cfg: RunConfig, policy, som, visits, world, minutes: float) -> tuple[dict, dict]:
    """The protocol §7 test of ``policy`` in ``world`` (a world or a world set): one robot per start
    pose, the run's env settings with the paper's reward (no ``env.reward_shaping``)."""
    k = len(load_world(world).start_poses)
    world = world if isinstance(world, list) else str(world)
    env = make_learner_env(cfg, som, make_advice_blocks(cfg), batch_size=(k,), seed_offset=7919, world=world,
                           shaped=False)
    return test_policy(env, policy, minutes=minutes, visits=visits)


def _rooms_side_by_side(cfg: RunConfig, policy, som, files: list, minutes: float) -> list[dict]:
    """The test in every world of ``files`` at once: the rooms side by side in one world set (10 m
    apart, beyond the sonar's reach: each robot meets only its own room), one robot per start pose of
    each; returns each room's trajectories [K_room, T, ...] in the room's own coordinates."""
    if len(files) == 1:
        return [_run_test(cfg, policy, som, None, files[0], minutes)[1]]
    k = len(load_world([str(f) for f in files]).start_poses)
    env = make_learner_env(cfg, som, make_advice_blocks(cfg), batch_size=(k,), seed_offset=7919,
                           world=[str(f) for f in files], shaped=False)
    suite = env.base_env.world
    traj = rollout_test(env, policy, minutes)
    out = []
    for r, f in enumerate(files):
        room = load_world(f)
        idx = np.flatnonzero(suite.start_parts == r)
        shift = np.array([*(suite.start_poses[idx[0], :2] - room.start_poses[0, :2]), 0.0], dtype=np.float32)
        part = {key: v[idx] for key, v in traj.items()}
        part["pose"], part["next_pose"] = part["pose"] - shift, part["next_pose"] - shift
        out.append(part)
    return out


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
    rd, cfg, policy, som, record, visits = _load_run(run, profile)
    own_profile = rd.read_config().env.profile
    other_profile = None if profile is None or profile == own_profile else profile  # not the standard test
    world = world or cfg.test.world
    if minutes is not None and not (math.isfinite(minutes) and minutes > 0):
        raise ConfigError(f"minutes: expected simulated minutes per start pose > 0, found {minutes}")
    minutes = cfg.test.minutes if minutes is None else minutes
    other = None if minutes == cfg.test.minutes else minutes  # not the standard test: another file name

    def run_test(world_name: str) -> tuple[dict, dict]:
        return _run_test(cfg, policy, som, visits, world_name, minutes)

    metrics, traj = run_test(world)
    metrics["run"] = str(rd.path)
    metrics["training"] = _training_result(rd, record)
    if compare_training and world_label(world) != world_label(cfg.env.world):
        train_metrics, _ = run_test(cfg.env.world)
        metrics["training_world"] = {k: train_metrics[k] for k in ("world", "failures_per_10min", *_DIAGNOSTICS)
                                     if k in train_metrics}
    # the trajectories first: eval_<world>.json, written last and atomically, means the test is complete
    save_trajectory(rd.eval_file(world, other, ".npz", other_profile), traj,
                    {"world": world, "run": str(rd.path), "policy": "greedy", "profile": cfg.env.profile})
    out = atomic_write_text(rd.eval_file(world, other, profile=other_profile), json.dumps(metrics, indent=2))
    return metrics, out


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
    rd, cfg, policy, som, record, visits = _load_run(run, profile)
    if minutes is not None and not (math.isfinite(minutes) and minutes > 0):
        raise ConfigError(f"minutes: expected simulated minutes per start pose > 0, found {minutes}")
    minutes = cfg.test.minutes if minutes is None else minutes
    rows, panels = [], []
    for f, world, traj in zip(files, loaded, _rooms_side_by_side(cfg, policy, som, files, minutes)):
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
              "minutes_per_start": minutes, "training": _training_result(rd, record), "overall": overall,
              "per_world": rows}
    stem = f"eval_worlds_{Path(worlds).resolve().name}"
    paths = {"table": rd.path / f"{stem}.md", "figure": rd.path / f"{stem}.png", "json": rd.path / f"{stem}.json"}
    atomic_write_text(paths["table"], worlds_table(report))
    render.render_worlds_png(paths["figure"], panels, f"run {rd.path.name} ({cfg.learner}, seed {cfg.seed}): greedy "
                             f"policy, {minutes:g} min per start pose, {cfg.env.profile} sonar")
    atomic_write_text(paths["json"], json.dumps(report, indent=2))
    return report, paths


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

