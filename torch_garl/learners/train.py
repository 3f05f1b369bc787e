"""Start, resume and summarise learning runs in run directories."""

from __future__ import annotations

import contextlib
import dataclasses
import json
from pathlib import Path
from typing import Sequence

import torch

from ..config import RunConfig, apply_overrides
from ..errors import CheckpointError, ConfigError, RunDirError
from ..files.layout import already_a_run
from ..files.runs import RunDir, atomic_write_text
from ..perception.build import make_advice_blocks
from ..perception.som import SomConfig, check_env_match, load_som, save_som
from ..sim.world import load_world
from . import learner_class
from .batch import BatchMember, TTDBatch, check_batchable
from .committee import member_configs, member_dirs, write_committee
from .dqn_batch import DQNBatch, DQNBatchMember
from .garl_batch import GARLBatch, GARLBatchMember

__all__ = ["train", "train_batch", "resume", "resume_status", "learned_from", "source_config"]

ORIGIN_FILE = "from.json"
"""In a run started from another (``train --from``): which run, at which step, what was copied."""


def _with_run_som(cfg: RunConfig, rd: RunDir) -> RunConfig:
    """The config with its SOM read from the run directory's copy (so a resumed run uses the same map)."""
    return dataclasses.replace(cfg, som=str(rd.path / "som.pt"))


def _check_inputs(cfg: RunConfig) -> None:
    """Read every file the run will read (its SOM, both worlds, the advice blocks) before its directory
    is made, so that a bad one is an error that leaves nothing behind to block the retry; so is an env config
    the SOM would misread."""
    som = load_som(cfg.som)
    if isinstance(getattr(som, "config", None), SomConfig):
        check_env_match(som.config, cfg.env)
    for world in (cfg.env.world, cfg.test.world):
        load_world(world, robot_radius=cfg.env.robot_radius)
    make_advice_blocks(cfg)


def _save_run_som(cfg: RunConfig, rd: RunDir) -> None:
    save_som(load_som(cfg.som), rd.path / "som.pt", meta={"source": cfg.som})


def source_config(source: str | Path, overrides: list[str] = ()) -> RunConfig:
    """The config of a run started from finished run ``source`` without a config of its own: the
    source's, its SOM read from the source's copy, then ``overrides`` (a world, a seed, ...)."""
    src = RunDir(source)
    cfg = dataclasses.replace(src.read_config(), som=str(src.path / "som.pt"))
    return apply_overrides(cfg, list(overrides))


def _same_som(a, b) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return a.config == b.config and sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def _refuse_committee_source(source: str | Path) -> None:
    """``--from`` a committee run: refused (a :class:`ConfigError`), naming the members to start from."""
    src = RunDir(source)
    committee = src.read_config().committee
    if committee > 1:
        raise ConfigError(f"--from {src.path}: a committee (committee: {committee}) has no learned state of its own, "
                          f"only its vote; start from one of its members ({src.path / 'members'}/seed-N)")


def learned_from(source: str | Path, cfg: RunConfig) -> tuple[dict, dict]:
    """(learned state, origin) of finished run ``source`` for a new run of ``cfg`` (``train --from``):
    its final checkpoint's :meth:`~torch_garl.learners.base.Learner.learned_of`. Refused in one line
    (a :class:`~torch_garl.errors.TorchGarlError`) unless the source has finished and fits: the same
    learner, the same SOM (tensors and config), the same actions and advice blocks. The shapes of what
    it learned are checked again when the new run adopts it."""
    src = RunDir(source)
    scfg = src.read_config()  # not a run directory: a RunDirError
    where = f"--from {src.path}"
    summary = src.read_summary()
    if summary is None or summary.get("stopped"):
        raise RunDirError(f"{where}: the run has not finished; finish it first (train --resume {src.path})")
    if scfg.learner != cfg.learner:
        raise ConfigError(f"{where}: a {scfg.learner} run cannot start a {cfg.learner} run (learner: {cfg.learner})")
    if list(scfg.env.actions_deg) != list(cfg.env.actions_deg) or scfg.advice != cfg.advice:
        raise ConfigError(f"{where}: its action set differs (env.actions_deg {scfg.env.actions_deg} or the advice "
                          f"blocks); a new run needs the source's actions")
    if not _same_som(load_som(src.path / "som.pt"), load_som(cfg.som)):
        raise ConfigError(f"{where}: the new run's SOM ({cfg.som}) is not the source's; leave som out to use the "
                          f"source's ({src.path / 'som.pt'})")
    _refuse_committee_source(source)
    if not src.checkpoint_file.exists():
        raise CheckpointError(f"{src.checkpoint_file}: missing: the source's learned state is kept there")
    state = src.load_checkpoint()
    learned = learner_class(cfg).learned_of(state, str(src.checkpoint_file))
    origin = {"run": str(src.path), "learner": scfg.learner, "seed": scfg.seed, "steps": int(state["steps"]),
              "minutes": summary.get("minutes"), "converged": summary.get("converged"),
              "world": scfg.env.world, "copied": sorted(learned)}
    return learned, origin


def _start(cfg: RunConfig, rd: RunDir, progress, learned: dict | None, origin: dict | None, cls=None):
    learner = (cls or learner_class(cfg))(_with_run_som(cfg, rd), rd, progress)
    if learned is not None:
        learner.adopt(learned, f"--from {origin['run']}")
        learner.origin = origin
    learner.cfg = cfg
    return learner


def train(cfg: RunConfig, out: str | Path, progress=None, overwrite: bool = False,
          start_from: str | Path | None = None, run_members=None) -> dict:
    """Run ``cfg`` into the new run directory ``out``; returns the summary (also in summary.json).

    ``start_from``: a finished run whose learned state the new run starts from (:func:`learned_from`:
    Q, TTD's temperatures, GA + RL's last population, DQN's networks and ε), in the world of ``cfg``,
    with its own seed, counters and directory; the source is only read, and named in the summary
    (``from``) and in ``from.json``. A source that does not fit is refused before anything is written.

    A directory that already holds a run is refused, unless ``overwrite``: then, once its lock is
    taken (a run still writing there is refused), everything in it is deleted first. A directory
    that holds no run (no config.yaml) is never emptied.

    The run's SOM copy (som.pt) is written before its config.yaml: a directory counts as a run once
    config.yaml exists (:meth:`RunDir.exists`), so a run killed at any moment is either no run yet
    (train it again) or one that :func:`resume` can continue.

    ``run_members``: how a committee config's members run, ``run_members(configs, dirs, progress)`` returning
    their summaries (default: in this process, as one batch; the CLI's is
    :func:`~torch_garl.experiments.compare.run_members`, on its workers); each member the run it is alone."""
    rd = RunDir(out)
    if rd.exists() and not overwrite:
        raise already_a_run(rd.path)
    if cfg.committee > 1:
        return train_batch([cfg], [out], overwrite=overwrite, progress=progress, run_members=run_members,
                           start_from=[start_from])[0]  # (--from a committee config: refused there)
    _check_inputs(cfg)
    learned, origin = (None, None) if start_from is None else _learned_for(cfg, rd, start_from)
    with contextlib.ExitStack() as locks:  # (another process may make it a run while this one waits for the lock)
        _make_run_dirs([cfg], [rd], overwrite, locks, origins=[origin])
        return _start(cfg, rd, progress, learned, origin).run()


def train_batch(configs: Sequence[RunConfig], outs: Sequence[str | Path], overwrite: bool = False,
                progress=None, run_members=None, resume: bool = False,
                start_from: Sequence[str | Path | None] | None = None) -> list[dict]:
    """Run the TTD, GA + RL or DQN configs ``configs`` [P] (differing in their seeds only) as one batch
    (:class:`~torch_garl.learners.batch.TTDBatch`, :class:`~torch_garl.learners.garl_batch.GARLBatch`,
    :class:`~torch_garl.learners.dqn_batch.DQNBatch`),
    config i into the new run directory ``outs[i]``; returns the summaries, in that order. Each directory ends as :func:`train` of its config leaves it,
    the same run (its Q-table, summary, metrics and checkpoint), so :func:`resume` continues a stopped one
    alone. Every directory is checked (and its inputs read) before any is written, as :func:`train` does.
    ``progress``: called with the batch's robot steps so far (:meth:`~torch_garl.learners.batch.RunBatch.run`).

    ``resume``: a directory that holds a stopped run (a run that has not finished, of the same config
    but its seed, as stored there) goes on in the batch from its checkpoint, to the end :func:`resume`
    gives it alone; the others are made new. A finished run there is refused (a :class:`RunDirError`):
    reuse it instead.

    ``start_from``: for each new run, a finished run whose learned state it starts from (``train --from``:
    :func:`learned_from`, refused before anything is written as :func:`train` refuses it), or None; a
    stopped run started so goes on from its checkpoint (or from its source again, where it saved none)."""
    dirs = [RunDir(out) for out in outs]
    if len({d.path.resolve() for d in dirs}) != len(dirs):
        raise RunDirError("train_batch: two runs of a batch cannot share a run directory")
    stopped = [resume and rd.exists() for rd in dirs]
    check_batchable([rd.read_config() if old else cfg for cfg, rd, old in zip(configs, dirs, stopped)])
    for rd, old in zip(dirs, stopped):
        if rd.exists() and not (overwrite or old):
            raise already_a_run(rd.path)
    _check_inputs(configs[0])
    sources = [None if old else src for src, old in zip(start_from or [None] * len(dirs), stopped)]
    starts = [_learned_for(cfg, rd, src) if src is not None else (None, None)
              for cfg, rd, src in zip(configs, dirs, sources)]
    with contextlib.ExitStack() as locks:
        configs = [_stopped_config(rd, locks) if old else cfg for cfg, rd, old in zip(configs, dirs, stopped)]
        check_batchable(configs)  # (a stopped run goes on with its stored config, read again under its lock)
        new = [i for i, old in enumerate(stopped) if not old]
        _make_run_dirs([configs[i] for i in new], [dirs[i] for i in new], overwrite, locks,
                       origins=[starts[i][1] for i in new])
        if configs[0].committee > 1:
            return _train_committees(configs, dirs, progress, run_members)
        member, batch = {"ttd": (BatchMember, TTDBatch), "ga_rl": (GARLBatchMember, GARLBatch),
                         "dqn": (DQNBatchMember, DQNBatch)}[configs[0].learner]
        members = [_continue(cfg, rd, None, member) if old else _start(cfg, rd, None, *start, cls=member)
                   for cfg, rd, old, start in zip(configs, dirs, stopped, starts)]
        return batch(members).run(progress)


def _learned_for(cfg: RunConfig, rd: RunDir, source: str | Path) -> tuple[dict, dict]:
    """(learned state, origin) of ``source`` for a new run of ``cfg`` into ``rd`` (``train --from``), every
    refusal of :func:`train` made here, before anything is written."""
    if cfg.committee > 1:
        _refuse_committee_source(source)
        raise ConfigError(f"--from {source}: a committee (committee: {cfg.committee}) starts its members "
                          f"from scratch; train one run (committee: 1) from another run")
    if Path(source).resolve() == rd.path.resolve():
        raise RunDirError(f"--from {source}: a run cannot start from itself; choose another --out")
    learned, origin = learned_from(source, cfg)
    learner_class(cfg)(cfg).adopt(learned, f"--from {origin['run']}")  # every shape fits, before anything is written
    return learned, origin


def _stopped_config(rd: RunDir, locks) -> RunConfig:
    """The stored config of the stopped run in ``rd``, its lock taken (held by ``locks``); a finished
    run (or a committee's) is refused there, in a :class:`RunDirError`."""
    locks.enter_context(rd)
    cfg = rd.read_config()
    if resume_status(rd.path) is not None:
        raise RunDirError(f"{rd.path}: the run there has finished; a batch goes on only with stopped runs "
                          f"(reuse it, or train it again into a new --out)")
    if cfg.committee > 1:
        raise RunDirError(f"{rd.path}: a committee (committee: {cfg.committee}) goes on with train --resume "
                          f"{rd.path}, its members as a batch")
    return cfg


def _continue(cfg: RunConfig, rd: RunDir, progress, cls):
    """A learner of class ``cls`` for the stopped run of ``cfg`` in ``rd``, where its last checkpoint
    left it (a run killed before its first checkpoint: from its start again, its metrics dropped)."""
    if not (rd.path / "som.pt").exists():  # a run directory of an older torch_garl, killed before its SOM copy
        _save_run_som(cfg, rd)
    learner = cls(_with_run_som(cfg, rd), rd, progress)
    if (rd.path / ORIGIN_FILE).exists():  # started from another run: its learned state is in the checkpoint
        learner.origin = json.loads((rd.path / ORIGIN_FILE).read_text())
    if rd.checkpoint_file.exists():
        learner.load_state_dict(rd.load_checkpoint(), source=rd.checkpoint_file)
        rd.truncate_metrics(learner.steps)
    else:  # killed before its first checkpoint: it starts again, so drop what it had logged
        rd.truncate_metrics(-1)
        if getattr(learner, "origin", None) is not None:  # ... from the source's learned state again
            learner.adopt(learned_from(learner.origin["run"], cfg)[0], f"--from {learner.origin['run']}")
    learner.cfg = cfg
    return learner


def _make_run_dirs(configs: Sequence[RunConfig], dirs: list[RunDir], overwrite: bool, locks,
                   origins: Sequence[dict | None]) -> None:
    """Lock each run directory (held by ``locks``), empty it if ``overwrite`` (else refuse a run there),
    and write its SOM copy (and ``origins``' entry, a run started from another: from.json) and then its
    config.yaml: a run from then on, which :func:`resume` continues."""
    for cfg, rd, origin in zip(configs, dirs, origins):
        locks.enter_context(rd)
        if rd.exists():
            if not overwrite:
                raise already_a_run(rd.path)
            rd.clear()
        _save_run_som(cfg, rd)
        if origin is not None:
            atomic_write_text(rd.path / ORIGIN_FILE, json.dumps(origin, indent=2))
        rd.write_config(cfg)


def _train_committees(configs: Sequence[RunConfig], dirs: list[RunDir], progress=None, run_members=None) -> list[dict]:
    """:func:`train_batch` of committee configs (``committee`` = K > 1), their directories made: all their
    members as one batch, or by ``run_members`` (``OUT/members/seed-N``: each member the run :func:`train` makes of its config),
    then each committee's vote (:func:`~torch_garl.learners.committee.write_committee`). A stop (Ctrl-C)
    leaves the members to resume and no committee summary; the summaries returned then say ``stopped``."""
    members = [(m, d) for cfg, rd in zip(configs, dirs)
               for m, d in zip(member_configs(cfg), member_dirs(rd.path, cfg))]
    summaries = (run_members or train_batch)([m for m, _ in members], [d for _, d in members], progress=progress)
    return _committee_summaries(configs, dirs, summaries)


def _committee_summaries(configs, dirs, member_summaries: list[dict]) -> list[dict]:
    """Each committee's summary once its members (``member_summaries``, committee by committee) have run:
    its vote written, or, if a member stopped, ``stopped`` with the members' steps so far."""
    out, k = [], 0
    for cfg, rd in zip(configs, dirs):
        mine, k = member_summaries[k:k + cfg.committee], k + cfg.committee
        if any(m.get("stopped") for m in mine):
            out.append({"learner": cfg.learner, "seed": cfg.seed, "stopped": True, "converged": False,
                        "learning_time_min": None, "minutes": sum(float(m.get("minutes") or 0.0) for m in mine),
                        "steps": sum(int(m.get("steps") or 0) for m in mine),
                        "wall_s": sum(float(m.get("wall_s") or 0.0) for m in mine), "steps_per_s": None})
        else:
            out.append(write_committee(rd.path, cfg))
    return out


def _resume_committee(cfg: RunConfig, rd: RunDir, progress=None, run_members=None) -> dict:
    """:func:`resume` of a committee run: its members that have not finished as one batch (the stopped
    ones from their checkpoints, the ones not yet made from their start), the finished ones reused, then
    the vote; or all of them by ``run_members``, which does the same on its workers."""
    pairs = list(zip(member_configs(cfg), member_dirs(rd.path, cfg)))
    if run_members is not None:
        summaries = run_members([m for m, _ in pairs], [d for _, d in pairs], progress=progress)
        return _committee_summaries([cfg], [rd], summaries)[0]
    todo = [(m, d) for m, d in pairs if not RunDir(d).exists() or resume_status(d) is None]
    ran = train_batch([m for m, _ in todo], [d for _, d in todo], progress=progress, resume=True) if todo else []
    ran_in = dict(zip([str(d) for _, d in todo], ran))
    summaries = [ran_in.get(str(d)) or resume_status(d) for _, d in pairs]
    return _committee_summaries([cfg], [rd], summaries)[0]


def resume_status(out: str | Path) -> dict | None:
    """The summary of run ``out`` if it has finished (there is nothing to resume), else None (it can be
    resumed). A run that stopped (Ctrl-C, SIGTERM) wrote its checkpoint before its summary: if that
    checkpoint is gone the run cannot go on where it stopped, a :class:`CheckpointError` naming it."""
    rd = RunDir(out)
    rd.read_config()  # not a run directory: a RunDirError
    summary = rd.read_summary()
    if summary is not None and not summary.get("stopped"):
        return summary
    if summary is not None and not rd.checkpoint_file.exists():  # (a committee writes no summary until it has voted)
        raise CheckpointError(f"{rd.checkpoint_file}: missing: the run stopped at step {summary.get('steps')} and "
                              f"saved its checkpoint there, which is gone, so it cannot be resumed; train it again "
                              f"into a new --out")
    return None


def resume(out: str | Path, progress=None, run_members=None) -> dict:
    """Continue the run in ``out`` from its last checkpoint; ends where an uninterrupted run would.
    A finished run returns its summary (see :func:`resume_status`). ``run_members``: as :func:`train`'s."""
    rd = RunDir(out)
    rd.read_config()  # before taking the lock, which would create a missing directory
    with rd:
        cfg = rd.read_config()
        summary = resume_status(out)
        if summary is not None:
            return summary  # finished already
        if cfg.committee > 1:
            return _resume_committee(cfg, rd, progress, run_members)
        learner = _continue(cfg, rd, progress, learner_class(cfg))
        return learner.run()
