"""The learner-free ceiling of a state mapper (protocol §2, capacity): the proof's controller cloned
onto the mapper's states, then tested as a learned policy is (§7), beside the controller itself.

A tabular learner can do no better than the best table over its states. The best table we know how
to build is the clone of a controller that does the task: drive the proof's controller
(:class:`~torch_garl.rules.controllers.NearestWallFollower`) with bursts of random actions (as the SOM data
are collected, §2), label every reading with the action the controller chooses there (during a burst
too: what it would have done to recover), and give each state the action it was labelled with most
often (ties: the lowest action index). A state without readings gets the controller's most common
action overall. If two situations that need different actions fall into one state, no table serves
both: the clone's failures beside the controller's (0 in a proved world) measure what the mapper
merges away, with no learner in the way.

| figure | meaning |
|---|---|
| ``failures_per_10min`` | the clone's, protocol §7's test (``controller_failures_per_10min``: the controller's, same env seed) |
| ``majority_share`` | share of the labelled readings whose label is their state's majority action |
| ``agreement`` | share of the clone's test steps on which it took the action the controller would have |
| ``states_used`` | states with readings (data), states met in the test (``test_states``) |
| ``unvisited_state_share`` | share of the clone's test steps in states without readings |
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
from torch import nn
from torchrl.envs import TransformedEnv

from ..config import EnvConfig
from ..files.runs import atomic_write_text
from ..perception.som import SomConfig, SonarToState, check_env_match, mapper_states
from ..rules.controllers import NearestWallFollower, nearest_action
from ..rules.env import Nomad200Env, env_config
from ..rules.policy import ActionTablePolicy, ControllerPolicy
from ..sim.nomad import DEFAULT_PROFILE
from ..sim.world import load_world, world_files, world_label
from . import scoring
from .evaluate import test_policy

__all__ = ["Clone", "controller_readings", "clone_readings", "clone_controller", "capacity", "capacity_table", "expand_worlds", "LABEL_KEY"]

LABEL_KEY = "controller_action"
"""Where the data's driving policy writes the controller's own action (the clone's label)."""
TEST_SEED_OFFSET = 7919  # the test's sonar noise is not the data's (as evaluate's test is not the run's)


@dataclass
class Clone:
    """A controller cloned onto a mapper's states: ``table`` [S] (the action of each state), ``counts``
    [S, A] (how often the controller chose each action in each state), ``fallback`` (the action of
    states without readings)."""

    table: torch.Tensor
    counts: torch.Tensor
    fallback: int

    @property
    def readings(self) -> int:
        return int(self.counts.sum())

    @property
    def visits(self) -> torch.Tensor:
        """[S] readings per state."""
        return self.counts.sum(-1)

    @property
    def states_used(self) -> int:
        return int((self.visits > 0).sum())

    @property
    def majority_share(self) -> float:
        """Share of the readings whose label is their state's majority action (1.0: the mapper merges
        no two situations the controller tells apart)."""
        return float(self.counts.max(-1).values.sum()) / max(self.readings, 1)


def expand_worlds(specs: Sequence[str | Path], what: str = "--worlds") -> list[Path | str]:
    """World specs as single worlds: a folder becomes its world files (sorted), a name or file stays."""
    out: list[Path | str] = []
    for spec in specs:
        out.extend(world_files(spec, what) if Path(spec).is_dir() else [spec])
    for w in out:
        load_world(w)  # every world valid before anything runs
    return out


def _controller(env) -> nn.Module:
    return NearestWallFollower(limit=env.omega_limit)


@torch.no_grad()
def controller_readings(data_worlds: Sequence[str | Path] = ("training",), steps: int = 20000, robots: int = 16,
                        perturb: float = 0.05, burst: tuple[int, int] = (3, 8), profile: str = DEFAULT_PROFILE,
                        seed: int = 0, progress: Callable[[str], None] | None = None, env: EnvConfig | None = None
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(sonar [N, 16] m, label [N], omega [N, 1] rad/s): ``steps`` readings in each world of
    ``data_worlds`` (``robots`` robots side by side per world, driven by the proof's controller with
    bursts of random actions: ``perturb``, ``burst`` as :func:`~torch_garl.perception.datasets.collect_sonar`), each
    labelled with the action the controller chose on it (during a burst too), with the angular velocity
    commanded before it (what a mapper with memory reads, ``SomConfig.memory``). ``env``: the env config the
    robots run under (a run's ``cfg.env``: its actions A, its sonar ring), world and profile replaced; by
    default :class:`~torch_garl.config.EnvConfig`'s."""
    sonars, labels, omegas = [], [], []
    for i, world in enumerate(data_worlds):
        data_env = Nomad200Env(env_config(str(world), profile, env), batch_size=(robots,), seed=seed + i)
        policy = ControllerPolicy(_controller(data_env), data_env.action_values, perturb=perturb, burst=burst, seed=seed + i,
                                  label_key=LABEL_KEY)
        td = data_env.rollout(-(-steps // robots), policy, break_when_any_done=False)
        sonars.append(td.get("sonar").reshape(-1, td.get("sonar").shape[-1])[:steps])
        labels.append(td.get(LABEL_KEY).reshape(-1)[:steps])
        omegas.append(td.get("omega").reshape(-1, 1)[:steps])
        if progress is not None:
            progress(f"{world_label(world)}: {len(labels[-1])} readings")
    return torch.cat(sonars), torch.cat(labels), torch.cat(omegas)


@torch.no_grad()
def clone_readings(mapper: nn.Module, sonar: torch.Tensor, label: torch.Tensor, n_actions: int,
                   omega: torch.Tensor | None = None) -> Clone:
    """The clone of labelled readings (:func:`controller_readings`) on ``mapper``'s states: each state
    takes its majority label (ties: the lowest action), a state without readings the commonest label.
    ``omega``: the readings' last commanded angular velocity, for a mapper with memory."""
    counts = torch.zeros(mapper.n_states, n_actions, dtype=torch.long)
    states = mapper_states(mapper, sonar, omega).reshape(-1)
    counts.index_put_((states, label.reshape(-1)), torch.ones_like(label.reshape(-1)), accumulate=True)
    fallback = int(counts.sum(0).argmax())
    table = torch.where(counts.sum(-1) > 0, counts.argmax(-1), torch.full((mapper.n_states,), fallback))
    return Clone(table=table, counts=counts, fallback=fallback)


def clone_controller(mapper: nn.Module, data_worlds: Sequence[str | Path] = ("training",), steps: int = 20000,
                     robots: int = 16, perturb: float = 0.05, burst: tuple[int, int] = (3, 8),
                     profile: str = DEFAULT_PROFILE, seed: int = 0,
                     progress: Callable[[str], None] | None = None, env: EnvConfig | None = None) -> Clone:
    """Clone the proof's controller onto ``mapper``'s states (sonar [N, 16] -> state [N], with
    ``n_states``): :func:`controller_readings` in ``data_worlds`` (under ``env``), then :func:`clone_readings`
    over the env's actions."""
    sonar, label, omega = controller_readings(data_worlds, steps, robots, perturb, burst, profile, seed, progress, env)
    return clone_readings(mapper, sonar, label, _n_actions(env), omega)


def _n_actions(env: EnvConfig | None) -> int:
    """The clone's actions: those of the env the data ran under (the controller snaps to them)."""
    return len((env if env is not None else EnvConfig()).actions_deg)


def _test_env(worlds: list, mapper: nn.Module, profile: str, seed: int, config: EnvConfig | None) -> TransformedEnv:
    """One robot per start pose of every world, side by side in one env (a world set: the rooms 10 m
    apart, beyond the sonar's reach, so each robot meets only its own room), with the mapper's state."""
    spec = [str(w) for w in worlds] if len(worlds) > 1 else str(worlds[0])
    k = len(load_world(spec).start_poses)
    env = Nomad200Env(env_config(spec, profile, config), batch_size=(k,), seed=seed)
    return TransformedEnv(env, SonarToState(mapper))


def _room_rows(worlds: list, suite, traj: dict, ctrl: dict, visits: torch.Tensor, reach: float, minutes: float,
               wanted: np.ndarray) -> list[dict]:
    """Per world of the suite: the clone's and the controller's figures from one side-by-side test."""
    parts = suite.start_parts if suite.start_parts is not None else np.zeros(len(suite.start_poses), dtype=np.int64)
    rows = []
    for r, world in enumerate(worlds):
        room = load_world(world)
        k = np.flatnonzero(parts == r)
        shift = np.array([*(suite.start_poses[k[0], :2] - room.start_poses[0, :2]), 0.0])
        row = {"world": room.name, "file": str(world), "start_poses": len(k)}
        for who, t in (("", traj), ("controller_", ctrl)):
            failure, in_band = t["failure"][k], t["reward"][k] == 0
            where = t["next_pose"][k] - shift
            row[f"{who}failures_per_10min"] = float(failure.sum() * 10.0 / minutes / len(k))
            row[f"{who}distinct_failure_sites"] = int(len(scoring.failure_sites(where[failure][:, :2])[0]))
            row[f"{who}wall_followed"] = scoring.wall_followed(room, where, in_band, reach)[0]
            row[f"{who}fraction_r0"] = float(in_band.mean())
        row["agreement"] = float((wanted[k] == traj["action"][k]).mean())
        row["test_states"] = int(len(np.unique(traj["state"][k])))
        row["unvisited_state_share"] = scoring.unvisited_share(traj["state"][k], visits.numpy())[0]
        rows.append(row)
    return rows


@torch.no_grad()
def capacity(mapper: nn.Module, worlds: Sequence[str | Path], data_worlds: Sequence[str | Path] = ("training",),
             profile: str = DEFAULT_PROFILE, minutes: float = 10.0, steps: int = 20000, seed: int = 0,
             progress: Callable[[str], None] | None = None,
             readings: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
             env: EnvConfig | None = None) -> dict:
    """The capacity test of ``mapper``: :func:`clone_controller` from ``data_worlds``, then protocol §7's
    test of the clone and of the controller from every start pose of every world of ``worlds``
    (folders expanded; all side by side in one env, the same env seed for both). Returns the report:
    ``clone`` (readings, states used, majority share, the table), ``per_world`` rows and ``overall``
    (failures per 10 min over all start poses of all worlds). ``readings`` (from
    :func:`controller_readings` in ``data_worlds``) spares collecting them again, when several mappers
    are measured on the same data (and under the same ``env``). ``env``: the env config of the data and the
    tests (a run's ``cfg.env``), world and profile replaced; by default :class:`~torch_garl.config.EnvConfig`'s."""
    started = time.perf_counter()
    if env is not None and isinstance(getattr(mapper, "config", None), SomConfig):
        check_env_match(mapper.config, env)
    data_worlds, worlds = expand_worlds(data_worlds, "--data-worlds"), expand_worlds(worlds, "--worlds")
    if readings is None:
        readings = controller_readings(data_worlds, steps, profile=profile, seed=seed, progress=progress, env=env)
    sonar, label, omega = readings
    clone = clone_readings(mapper, sonar, label, _n_actions(env), omega)
    test_seed = seed + TEST_SEED_OFFSET
    clone_env = _test_env(worlds, mapper, profile, test_seed, env)
    _, traj = test_policy(clone_env, ActionTablePolicy(clone.table), minutes=minutes, score=False)
    if progress is not None:
        progress(f"clone tested from {clone_env.batch_size[0]} start poses")
    ctrl_env = _test_env(worlds, mapper, profile, test_seed, env)
    base = ctrl_env.base_env
    _, ctrl = test_policy(ctrl_env, ControllerPolicy(_controller(base), base.action_values), minutes=minutes,
                          score=False)
    if progress is not None:
        progress("controller tested")
    wanted = nearest_action(_controller(base)(torch.as_tensor(traj["sonar"])), base.action_values).numpy()
    reach = base.config.d_right_max + base.config.sonar_mount_radius
    rows = _room_rows(worlds, base.world, traj, ctrl, clone.visits, reach, minutes, wanted)
    poses = sum(r["start_poses"] for r in rows)
    mean = lambda key: sum(r[key] * r["start_poses"] for r in rows) / poses  # noqa: E731
    overall = {
        "worlds": len(rows), "start_poses": poses,
        **{k: mean(k) for k in ("failures_per_10min", "controller_failures_per_10min", "wall_followed",
                                "controller_wall_followed", "fraction_r0", "agreement", "unvisited_state_share")},
        "distinct_failure_sites": sum(r["distinct_failure_sites"] for r in rows),
        "worlds_without_failure": sum(r["failures_per_10min"] == 0 for r in rows),
        "test_states": int(len(np.unique(traj["state"]))),
    }
    return {
        "profile": profile, "minutes_per_start": minutes, "seed": seed,
        "data_worlds": [str(w) for w in data_worlds], "worlds": [str(w) for w in worlds],
        "clone": {"readings": clone.readings, "states": int(mapper.n_states), "states_used": clone.states_used,
                  "majority_share": clone.majority_share, "fallback_action": clone.fallback,
                  "table": clone.table.tolist()},
        "per_world": rows, "overall": overall, "wall_s": time.perf_counter() - started,
    }


_COLUMNS = (("clone: failures / 10 min", "failures_per_10min", "{:.1f}"),
            ("controller: failures / 10 min", "controller_failures_per_10min", "{:.1f}"),
            ("clone: distinct failure sites", "distinct_failure_sites", "{}"),
            ("clone: wall followed", "wall_followed", "{:.0%}"),
            ("controller: wall followed", "controller_wall_followed", "{:.0%}"),
            ("clone = controller's action", "agreement", "{:.0%}"),
            ("test steps in unvisited states", "unvisited_state_share", "{:.1%}"))


def capacity_table(report: dict, name: str = "mapper") -> str:
    """The Markdown report of :func:`capacity`: one row per world, then all worlds."""
    c = report["clone"]
    lines = [f"Capacity of {name}: the proof's controller cloned onto its {c['states']} states from "
             f"{c['readings']:,} readings in {', '.join(world_label(w) for w in report['data_worlds'])} "
             f"({c['states_used']} states used, majority share {c['majority_share']:.2f}; states without readings "
             f"take action {c['fallback_action']}); {report['profile']} sonar, {report['minutes_per_start']:g} min per "
             f"start pose", "",
             "| world | " + " | ".join(col[0] for col in _COLUMNS) + " |", "|" + "---|" * (len(_COLUMNS) + 1)]
    for r in [*report["per_world"], {**report["overall"], "world": "**all worlds**"}]:
        lines.append(f"| {r['world']} | " + " | ".join(fmt.format(r[key]) for _, key, fmt in _COLUMNS) + " |")
    o = report["overall"]
    lines += ["", f"The clone fails {o['failures_per_10min']:.1f} times per 10 min over all {o['start_poses']} start "
              f"poses (the controller {o['controller_failures_per_10min']:.1f}); {o['worlds_without_failure']} of "
              f"{o['worlds']} worlds without a failure. Wall time {report['wall_s']:.0f} s."]
    return "\n".join(lines) + "\n"


def write_capacity(report: dict, out: str | Path, name: str = "mapper") -> dict[str, Path]:
    """``capacity.json`` and ``capacity.md`` in folder ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = atomic_write_text(out / "capacity.md", capacity_table(report, name))
    js = atomic_write_text(out / "capacity.json", json.dumps(report, indent=2))
    return {"table": md, "json": js}
