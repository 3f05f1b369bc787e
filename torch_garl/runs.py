"""Run directories: the resolved config, TorchRL loggers, checkpoints, the summary, a lock.

Layout of ``runs/NAME``::

    config.yaml        the resolved config the run used
    metrics/scalars/   TorchRL CSVLogger output: one CSV (step, value) per metric, e.g. train/minutes.csv
    tensorboard/       TensorboardLogger output (logging.logger: tensorboard | both)
    checkpoint.pt      tensors and numbers only (torch.load(weights_only=True)), written atomically
    policy.pt          the final greedy policy (see torch_garl.export)
    summary.json       converged, learning time (simulated minutes), steps, wall seconds, ...
    run.lock           the process id of the run writing here (a second run is refused)
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
import yaml

from .config import RunConfig, from_dict, to_dict
from .errors import CheckpointError, ConfigError, RunDirError
from .yamlio import read_yaml

__all__ = ["RunDir", "atomic_torch_save", "load_checkpoint", "CHECKPOINT_FORMAT"]

CHECKPOINT_FORMAT = "torch_garl.checkpoint"
CHECKPOINT_VERSION = 1


def atomic_torch_save(obj, path: Path) -> Path:
    """``torch.save`` to a temporary file, fsync, then rename over ``path``: readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        torch.save(obj, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def load_checkpoint(path: Path) -> dict:
    """Read a checkpoint written by :meth:`RunDir.save_checkpoint`; faults are :class:`CheckpointError`."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no checkpoint") from None
    except Exception as exc:  # a truncated or foreign file fails in many ways inside torch.load
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {str(exc)[:200]})") from None
    if not isinstance(payload, dict) or not isinstance(payload.get("format"), str) \
            or payload["format"] != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a torch_garl checkpoint")
    version = payload.get("version")  # an int: a tensor here would make `!=` ambiguous or fail
    if type(version) is not int or version != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: checkpoint version {payload.get('version')!r}, "
                              f"this torch_garl reads version {CHECKPOINT_VERSION}")
    return payload


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunDir:
    """One run's directory. ``RunDir(path).open(config)`` starts a run there (refusing a directory
    that already holds a run unless ``resume``); use as a context manager to hold the lock."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    # ------------------------------------------------------------------ files
    @property
    def config_file(self) -> Path:
        return self.path / "config.yaml"

    @property
    def checkpoint_file(self) -> Path:
        return self.path / "checkpoint.pt"

    @property
    def summary_file(self) -> Path:
        return self.path / "summary.json"

    @property
    def policy_file(self) -> Path:
        return self.path / "policy.pt"

    @property
    def lock_file(self) -> Path:
        return self.path / "run.lock"

    def exists(self) -> bool:
        return self.config_file.exists()

    # ------------------------------------------------------------------ lock
    def acquire(self) -> None:
        """Take the run's lock; a live process holding it makes this a :class:`RunDirError`."""
        self.path.mkdir(parents=True, exist_ok=True)
        while True:
            try:
                fd = os.open(self.lock_file, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    pid = int(self.lock_file.read_text().strip() or "0")
                except (OSError, ValueError):
                    pid = 0
                if pid and pid != os.getpid() and _pid_alive(pid):
                    raise RunDirError(f"{self.path}: another run (process {pid}) is writing to this run directory; "
                                      f"wait for it or choose another --out") from None
                self.lock_file.unlink(missing_ok=True)  # stale: its process is gone
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(str(os.getpid()))
            return

    def release(self) -> None:
        try:
            if self.lock_file.read_text().strip() == str(os.getpid()):
                self.lock_file.unlink()
        except OSError:
            pass

    def __enter__(self) -> "RunDir":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    # ------------------------------------------------------------------ config, summary
    def write_config(self, cfg: RunConfig) -> None:
        text = yaml.safe_dump(to_dict(cfg), sort_keys=False)
        tmp = self.config_file.with_name(".config.yaml.tmp")
        tmp.write_text(text)
        os.replace(tmp, self.config_file)

    def read_config(self) -> RunConfig:
        if not self.config_file.exists():
            raise RunDirError(f"{self.path}: not a run directory (no config.yaml)")
        doc = read_yaml(self.config_file, ConfigError)
        return from_dict(RunConfig, doc.data, doc)

    def write_summary(self, summary: dict) -> None:
        tmp = self.summary_file.with_name(".summary.json.tmp")
        tmp.write_text(json.dumps(summary, indent=2, sort_keys=True))
        os.replace(tmp, self.summary_file)

    def read_summary(self) -> dict | None:
        if not self.summary_file.exists():
            return None
        try:
            return json.loads(self.summary_file.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise RunDirError(f"{self.summary_file}: unreadable summary ({exc})") from None

    # ------------------------------------------------------------------ checkpoints
    def save_checkpoint(self, state: dict) -> Path:
        return atomic_torch_save({"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **state},
                                 self.checkpoint_file)

    def load_checkpoint(self) -> dict:
        return load_checkpoint(self.checkpoint_file)

    # ------------------------------------------------------------------ loggers
    def loggers(self, kind: str) -> list:
        """TorchRL loggers for this run: a CSVLogger (metrics/), and a TensorboardLogger if asked and installed."""
        from torchrl.record.loggers.csv import CSVLogger

        out = []
        if kind in ("csv", "both"):
            out.append(CSVLogger(exp_name="metrics", log_dir=str(self.path)))
        if kind in ("tensorboard", "both"):
            try:
                from torchrl.record.loggers.tensorboard import TensorboardLogger

                out.append(TensorboardLogger(exp_name="tensorboard", log_dir=str(self.path)))
            except (ImportError, ModuleNotFoundError):
                import logging

                logging.getLogger(__name__).warning("tensorboard is not installed: logging to CSV only")
                if not out:
                    out.append(CSVLogger(exp_name="metrics", log_dir=str(self.path)))
        return out

    def truncate_metrics(self, step: int) -> None:
        """Drop CSV metric rows logged after ``step`` (a resumed run logs them again)."""
        root = self.path / "metrics" / "scalars"
        if not root.exists():
            return
        for f in root.rglob("*.csv"):
            keep = []
            for line in f.read_text().splitlines():
                try:
                    if int(float(line.split(",", 1)[0])) <= step:
                        keep.append(line)
                except ValueError:
                    continue
            f.write_text("".join(x + "\n" for x in keep))

    def metric(self, name: str) -> list[tuple[int, float]]:
        """Rows (step, value) of one CSV metric, e.g. ``metric("train/minutes")``."""
        f = self.path / "metrics" / "scalars" / f"{name}.csv"
        if not f.exists():
            return []
        rows = []
        for line in f.read_text().splitlines():
            try:
                a, b = line.split(",", 1)
                rows.append((int(float(a)), float(b)))
            except ValueError:
                continue
        return rows
