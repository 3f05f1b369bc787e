"""A committee of tabular runs (ours, issue 30): the greedy policies of K runs of one config, with
different seeds, as one policy that takes in each state the action most of them take.

Why: the held-out failures of single GA + RL runs are largely the seed's own. Each seed's table
fails at a few sites of its own in a room it never saw, and another seed's table takes the same
sites (docs/evidence.md, "A committee of seeds"). A majority over the K tables keeps what most
seeds learnt and drops what only one learnt. It costs K runs of robot time; batched, the K seeds of
one config run as one env (``train --seeds``).

The committee is written as a run directory (``config.yaml``, ``som.pt``, ``policy.pt``,
``visits.pt``, ``summary.json``), so that ``evaluate``, ``render`` and ``export`` take it as they
take any run. Its ``policy.pt`` holds the vote as ``greedy`` and the members' mean Q as ``q``.
Its summary names the members and counts their robot time as its own: its learning time is the sum
of theirs when every member converged (else none, as for a run that did not)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Sequence

import torch

from ..config import differing_keys
from ..errors import ConfigError, RunDirError
from ..files.policy_file import read_policy_file, write_policy_file
from ..files.runs import RunDir, atomic_torch_save, atomic_write_text
from .tabular import read_visits

__all__ = ["vote", "make_committee", "write_committee", "member_seeds", "member_configs", "member_dirs",
           "COMMITTEE_MIN", "MEMBERS"]

COMMITTEE_MIN = 2
"""A committee has at least this many members."""

MEMBERS = "members"
"""The folder of a committee run's member runs (a run of a config with ``committee`` = K > 1)."""


def vote(greedy: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """The committee's action in each state [S]: the action that most of the K members' greedy
    policies ``greedy`` [K, S] take there; among tied actions, the one with the highest mean Q over
    the members' tables ``q`` [K, S, A] (then the lowest index)."""
    K, S = greedy.shape
    counts = torch.zeros(S, q.shape[-1], dtype=torch.long).scatter_add_(1, greedy.T.contiguous(),
                                                                       torch.ones(S, K, dtype=torch.long))
    top = counts == counts.max(-1, keepdim=True).values
    return torch.where(top, q.mean(0), torch.tensor(float("-inf"))).argmax(-1)


def _member(run: Path) -> tuple[RunDir, object, dict, dict]:
    """(run dir, config, policy tensors, metadata) of a finished tabular run, else a clear error."""
    rd = RunDir(run)
    cfg = rd.read_config()  # not a run directory: a RunDirError naming it
    if cfg.learner not in ("ttd", "ga_rl"):
        raise ConfigError(f"{rd.path}: a committee takes tabular runs (ttd, ga_rl), found learner {cfg.learner}")
    if not rd.policy_file.exists():
        raise RunDirError(f"{rd.path}: no final policy (policy.pt); has the run finished?")
    tensors, meta = read_policy_file(rd.policy_file)
    return rd, cfg, tensors, meta


def make_committee(runs: Sequence[str | Path], out: str | Path, overwrite: bool = False) -> Path:
    """Write the committee of finished tabular runs ``runs`` (at least :data:`COMMITTEE_MIN`, configs
    that differ in their seeds only, so one state mapper and one action set) to run directory
    ``out``; returns its path. An ``out`` that exists is refused unless ``overwrite``."""
    if len(runs) < COMMITTEE_MIN:
        raise ConfigError(f"a committee needs at least {COMMITTEE_MIN} runs, found {len(runs)}")
    if len({Path(r).resolve() for r in runs}) != len(runs):
        raise ConfigError("a committee's runs must be distinct run directories")
    members = [_member(Path(r)) for r in runs]
    first_rd, first_cfg, first_t, first_meta = members[0]
    for rd, cfg, t, _ in members[1:]:
        differ = differing_keys(cfg, first_cfg)
        if differ:
            raise ConfigError(f"{rd.path}: a committee's runs must differ in their seeds only; {', '.join(differ)} "
                              f"differ from {first_rd.path}'s")
        for k, v in first_t.items():
            if k not in ("greedy", "q") and not torch.equal(v, t[k]):
                raise ConfigError(f"{rd.path}: its policy's {k} differs from {first_rd.path}'s (one state mapper and "
                                  f"one action set serve a committee)")
    seeds = [cfg.seed for _, cfg, _, _ in members]
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"a committee's runs need distinct seeds, found {seeds}")
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise RunDirError(f"{out}: exists and is not empty (pass overwrite to replace it)")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(first_rd.config_file, out / "config.yaml")
    _write(out, members)
    return out


def member_seeds(cfg) -> list[int]:
    """The seeds of the members of committee config ``cfg`` (``committee`` = K): K * seed .. K * seed + K - 1,
    so that the committees of two seeds share no member."""
    k = cfg.committee
    return [k * cfg.seed + i for i in range(k)]


def member_configs(cfg) -> list:
    """The members' run configs of committee config ``cfg``: ``cfg`` with each member's seed, one run each."""
    return [dataclasses.replace(cfg, seed=s, committee=1) for s in member_seeds(cfg)]


def member_dirs(out: str | Path, cfg) -> list[Path]:
    """Where the members of the committee run ``out`` of config ``cfg`` live: ``out/members/seed-N``."""
    return [Path(out) / MEMBERS / f"seed-{s}" for s in member_seeds(cfg)]


def write_committee(out: str | Path, cfg) -> dict:
    """Write the vote of the finished members of the committee run ``out`` (config ``cfg``, written there
    already) into it: ``policy.pt``, ``som.pt``, ``visits.pt``, ``summary.json``; returns the summary."""
    members = [_member(d) for d in member_dirs(out, cfg)]
    return _write(Path(out), members, seed=cfg.seed)


def _write(out: Path, members: list, seed: int | None = None) -> dict:
    """The committee of ``members`` (:func:`_member` of each) into run directory ``out``, but its config."""
    first_rd, first_cfg, first_t, first_meta = members[0]
    q = torch.stack([t["q"] for _, _, t, _ in members])
    greedy = vote(torch.stack([t["greedy"] for _, _, t, _ in members]), q)
    tensors = {**first_t, "greedy": greedy, "q": q.mean(0)}
    paths = [str(rd.path) for rd, _, _, _ in members]
    write_policy_file(out / "policy.pt", tensors, {**first_meta, "source_run": None, "committee": paths})
    if (first_rd.path / "som.pt").exists():
        shutil.copyfile(first_rd.path / "som.pt", out / "som.pt")
    visits = _summed_visits([rd for rd, _, _, _ in members])
    if visits is not None:
        atomic_torch_save(visits, out / "visits.pt")
    summaries = [rd.read_summary() or {} for rd, _, _, _ in members]
    converged = all(bool(s.get("converged")) and s.get("learning_time_min") is not None for s in summaries)
    steps = sum(int(s.get("steps") or 0) for s in summaries)
    wall = sum(float(s.get("wall_s") or 0.0) for s in summaries)
    summary = {
        "learner": first_cfg.learner,
        **({"seed": seed} if seed is not None else {}),
        "committee": paths,
        "seeds": [cfg.seed for _, cfg, _, _ in members],
        "converged": converged,
        "learning_time_min": sum(float(s["learning_time_min"]) for s in summaries) if converged else None,
        "minutes": sum(float(s.get("minutes") or 0.0) for s in summaries),
        "steps": steps,
        "wall_s": wall,
        "member_learning_time_min": [s.get("learning_time_min") for s in summaries],
        "agreement": [round(float((t["greedy"] == greedy).float().mean()), 4) for _, _, t, _ in members],
    }
    if seed is not None:  # a committee run of its own config (``committee`` = K): what a run's summary holds
        summary["steps_per_s"] = round(steps / wall, 1) if wall > 0 else None
        for key in ("local_problems", "recurrent", "given_up", "backed_off", "failures"):
            if all(key in s for s in summaries):  # the members' sum, as its robot time is
                summary[key] = sum(s[key] for s in summaries)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    return summary


def _summed_visits(rds: list[RunDir]) -> dict | None:
    """The members' visit records summed (``visits.pt``), or None if one has none."""
    records = [read_visits(rd.path) for rd in rds]
    if any(r is None for r in records) or len({len(r["visits"]) for r in records}) != 1:
        return None
    return {"visits": sum(r["visits"] for r in records), "steps": sum(int(r["steps"]) for r in records),
            "counted_from": 0}
