"""Start, resume and summarise learning runs in run directories."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ..config import RunConfig
from ..errors import CheckpointError, RunDirError
from ..files.runs import RunDir
from ..perception.build import make_advice_blocks
from ..perception.som import load_som, save_som
from ..sim.world import load_world
from . import learner_class

__all__ = ["train", "resume", "resume_status"]


def _with_run_som(cfg: RunConfig, rd: RunDir) -> RunConfig:
    """The config with its SOM read from the run directory's copy (so a resumed run uses the same map)."""
    return dataclasses.replace(cfg, som=str(rd.path / "som.pt"))


def _check_inputs(cfg: RunConfig) -> None:
    """Read every file the run will read (its SOM, both worlds, the advice blocks) before its directory
    is made, so that a bad one is an error that leaves nothing behind to block the retry."""
    load_som(cfg.som)
    for world in (cfg.env.world, cfg.test.world):
        load_world(world, robot_radius=cfg.env.robot_radius)
    make_advice_blocks(cfg)


def _save_run_som(cfg: RunConfig, rd: RunDir) -> None:
    save_som(load_som(cfg.som), rd.path / "som.pt", meta={"source": cfg.som})


def _already_a_run(rd: RunDir) -> RunDirError:
    return RunDirError(f"{rd.path}: already holds a run; resume it with --resume {rd.path}, replace it with "
                       f"--overwrite, or choose another --out")


def train(cfg: RunConfig, out: str | Path, progress=None, overwrite: bool = False) -> dict:
    """Run ``cfg`` into the new run directory ``out``; returns the summary (also in summary.json).

    A directory that already holds a run is refused, unless ``overwrite``: then, once its lock is
    taken (a run still writing there is refused), everything in it is deleted first. A directory
    that holds no run (no config.yaml) is never emptied.

    The run's SOM copy (som.pt) is written before its config.yaml: a directory counts as a run once
    config.yaml exists (:meth:`RunDir.exists`), so a run killed at any moment is either no run yet
    (train it again) or one that :func:`resume` can continue."""
    rd = RunDir(out)
    if rd.exists() and not overwrite:
        raise _already_a_run(rd)
    _check_inputs(cfg)
    with rd:
        if rd.exists():  # (another process may have made it a run while this one waited for the lock)
            if not overwrite:
                raise _already_a_run(rd)
            rd.clear()
        _save_run_som(cfg, rd)
        rd.write_config(cfg)
        learner = learner_class(cfg)(_with_run_som(cfg, rd), rd, progress)
        learner.cfg = cfg
        return learner.run()


def resume_status(out: str | Path) -> dict | None:
    """The summary of run ``out`` if it has finished (there is nothing to resume), else None (it can be
    resumed). A run that stopped (Ctrl-C, SIGTERM) wrote its checkpoint before its summary: if that
    checkpoint is gone the run cannot go on where it stopped, a :class:`CheckpointError` naming it."""
    rd = RunDir(out)
    rd.read_config()  # not a run directory: a RunDirError
    summary = rd.read_summary()
    if summary is not None and not summary.get("stopped"):
        return summary
    if summary is not None and not rd.checkpoint_file.exists():
        raise CheckpointError(f"{rd.checkpoint_file}: missing: the run stopped at step {summary.get('steps')} and "
                              f"saved its checkpoint there, which is gone, so it cannot be resumed; train it again "
                              f"into a new --out")
    return None


def resume(out: str | Path, progress=None) -> dict:
    """Continue the run in ``out`` from its last checkpoint; ends where an uninterrupted run would.
    A finished run returns its summary (see :func:`resume_status`)."""
    rd = RunDir(out)
    rd.read_config()  # before taking the lock, which would create a missing directory
    with rd:
        cfg = rd.read_config()
        summary = resume_status(out)
        if summary is not None:
            return summary  # finished already
        if not (rd.path / "som.pt").exists():  # a run directory of an older torch_garl, killed before its SOM copy
            _save_run_som(cfg, rd)
        learner = learner_class(cfg)(_with_run_som(cfg, rd), rd, progress)
        if rd.checkpoint_file.exists():
            learner.load_state_dict(rd.load_checkpoint(), source=rd.checkpoint_file)
            rd.truncate_metrics(learner.steps)
        else:  # killed before its first checkpoint: it starts again, so drop what it had logged
            rd.truncate_metrics(-1)
        learner.cfg = cfg
        return learner.run()
