"""Run directories: the resolved config, TorchRL loggers, checkpoints, the summary, a lock.

Layout of ``runs/NAME``::

    config.yaml        the resolved config the run used
    metrics/scalars/   TorchRL CSVLogger output: one CSV per metric, e.g. train/minutes.csv, a header row
                       ``step,value`` then one row per log (files of older runs have no header)
    tensorboard/       TensorboardLogger output (logging.logger: tensorboard | both)
    checkpoint.pt      tensors and numbers only (torch.load(weights_only=True)), written atomically
    policy.pt          the final greedy policy (see torch_garl.files.export)
    summary.json       converged, learning time (simulated minutes), steps, wall seconds, ...
    learning_curve.png the learning curve, once `torch-garl plot --run RUN` has drawn it
    run.lock           host and process id of the run writing here (a second run is refused)

While a process takes or releases run.lock it holds the flock of an empty ``.run.lock.guard`` beside
it, and removes that file before letting go, so a finished run leaves no guard behind.

Every file is written atomically (a temporary file in the same directory, fsync, then ``os.replace``),
so a run killed at any moment leaves either the old or the new version of each file, never half of one.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import socket
from pathlib import Path

import torch
import yaml
from torchrl.record.loggers.csv import CSVExperiment, CSVLogger

from ..config import RunConfig, to_dict
from ..errors import RunDirError
from .checkpoint import CHECKPOINT_FORMAT, CHECKPOINT_VERSION, load_checkpoint
from .layout import CHECKPOINT_FILE, CONFIG_FILE, LOCK_FILE, POLICY_FILE, SUMMARY_FILE, holds_run, read_run_config

__all__ = ["RunDir", "MetricsLogger", "METRIC_HEADER", "atomic_write", "atomic_torch_save", "atomic_write_text",
           "load_checkpoint", "CHECKPOINT_FORMAT"]

METRIC_HEADER = "step,value"
"""The first row of every metric CSV a run writes (``metrics/scalars/NAME.csv``)."""

def atomic_write(path: Path, write) -> Path:
    """``write(fh)`` into a temporary file beside ``path`` (binary mode), fsync, then ``os.replace`` it
    over ``path``: readers, and a run killed half-way, only ever see the old or the new whole file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_torch_save(obj, path: Path) -> Path:
    """``torch.save`` to a temporary file, fsync, then rename over ``path``: readers never see half a file."""
    return atomic_write(path, lambda fh: torch.save(obj, fh))


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically, as :func:`atomic_torch_save` does."""
    data = text.encode("utf-8")
    return atomic_write(path, lambda fh: fh.write(data))


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` of this host still runs (a zombie, killed but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:  # e.g. a pid beyond the platform's range
        return False
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].split()[0] != b"Z"
    except (OSError, IndexError):
        return True  # no /proc (not Linux): os.kill said it exists


def _this_host() -> str:
    return socket.gethostname()


def _lock_text() -> str:
    return json.dumps({"host": _this_host(), "pid": os.getpid()}) + "\n"


def _parse_lock(text: str) -> tuple[str, int] | None:
    """(host, pid) of a lock file's text; a bare pid (older torch_garl) counts as this host's; None
    when the text says neither (empty or damaged)."""
    text = text.strip()
    try:
        if text.isdigit():
            host, pid = _this_host(), int(text)
        else:
            doc = json.loads(text)
            host, pid = doc["host"], doc["pid"]
    except (ValueError, KeyError, TypeError, RecursionError):
        return None
    if not isinstance(host, str) or type(pid) is not int or not 0 < pid < 2**31:
        return None
    return host, pid


class _MetricsExperiment(CSVExperiment):
    """TorchRL's CSV experiment, each metric file started with the header row :data:`METRIC_HEADER`
    (a file that already holds rows, e.g. of a resumed run, is appended to as it is)."""

    def add_scalar(self, name: str, value: float, global_step: int | None = None):
        path = os.path.join(self.log_dir, "scalars", f"{name}.csv")
        if path not in self.files and (not os.path.isfile(path) or os.path.getsize(path) == 0):
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "a") as fh:
                fh.write(METRIC_HEADER + "\n")
        super().add_scalar(name, value, global_step)


class MetricsLogger(CSVLogger):
    """TorchRL's ``CSVLogger`` whose metric files have a header row (``step,value``)."""

    def _create_experiment(self) -> CSVExperiment:
        return _MetricsExperiment(os.path.join(self.log_dir, self.exp_name), video_format=self.video_format,
                                  video_fps=self.video_fps)


class RunDir:
    """One run's directory. ``RunDir(path).open(config)`` starts a run there (refusing a directory
    that already holds a run unless ``resume``); use as a context manager to hold the lock."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    # ------------------------------------------------------------------ files
    @property
    def config_file(self) -> Path:
        return self.path / CONFIG_FILE

    @property
    def checkpoint_file(self) -> Path:
        return self.path / CHECKPOINT_FILE

    @property
    def summary_file(self) -> Path:
        return self.path / SUMMARY_FILE

    @property
    def policy_file(self) -> Path:
        return self.path / POLICY_FILE

    @property
    def lock_file(self) -> Path:
        return self.path / LOCK_FILE

    def exists(self) -> bool:
        return holds_run(self.path)

    @property
    def _guard_file(self) -> Path:
        return self.path / ".run.lock.guard"

    # ------------------------------------------------------------------ lock
    @contextlib.contextmanager
    def _guarded(self):
        """Hold an exclusive ``flock`` on the guard file while the lock is looked at and changed, so
        that two processes finding the same stale lock cannot both take it over. The kernel drops the
        flock of a killed process; where flock is missing or unsupported this is a no-op (creating
        the lock is atomic regardless)."""
        try:
            import fcntl
        except ImportError:  # not POSIX
            yield
            return
        for _ in range(100):
            try:
                fd = os.open(self._guard_file, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError:
                yield
                return
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
            except OSError:  # a filesystem without flock
                break
            try:  # the holder before us may have removed the file: then our flock guards nothing
                if os.stat(self._guard_file).st_ino == os.fstat(fd).st_ino:
                    break
            except FileNotFoundError:
                pass
            os.close(fd)
        else:
            fd = None  # the guard keeps vanishing: go on unguarded (taking the lock is atomic anyway)
        try:
            yield
        finally:
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.unlink(self._guard_file)  # still holding the flock: a waiter sees it gone and retries
                os.close(fd)  # releases the flock

    def _read_lock(self) -> tuple[str, int] | None:
        try:
            return _parse_lock(self.lock_file.read_text(errors="replace"))
        except OSError:
            return None

    def acquire(self) -> None:
        """Take the run's lock (run.lock: this host and process id). A lock held by a live process of
        this host, or taken on another host, makes this a :class:`RunDirError`; a lock whose process
        on this host is gone (a killed run) is taken over, atomically."""
        self.path.mkdir(parents=True, exist_ok=True)
        text = _lock_text()
        tmp = self.lock_file.with_name(f".{self.lock_file.name}.{os.getpid()}.tmp")
        with self._guarded():
            try:
                atomic_write_text(tmp, text)  # the lock appears with its content whole, never empty
                for _ in range(3):
                    try:
                        os.link(tmp, self.lock_file)  # atomic; fails if a lock exists
                        return
                    except FileExistsError:
                        pass
                    except OSError:  # no hard links here: exclusive create, then write
                        try:
                            fd = os.open(self.lock_file, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
                        except FileExistsError:
                            pass
                        else:
                            with os.fdopen(fd, "w") as fh:
                                fh.write(text)
                            return
                    holder = self._read_lock()
                    if holder is None and not self.lock_file.exists():
                        continue  # released meanwhile (by a process without the guard): try again
                    if holder is not None:
                        host, pid = holder
                        if host != _this_host():
                            raise RunDirError(
                                f"{self.path}: another run (process {pid} on host {host}) holds this run directory "
                                f"({self.lock_file.name}); wait for it, choose another --out, or delete "
                                f"{self.lock_file} if that run is gone") from None
                        if pid != os.getpid() and _pid_alive(pid):
                            raise RunDirError(f"{self.path}: another run (process {pid}) is writing to this run "
                                              f"directory; wait for it or choose another --out") from None
                    # stale (its process on this host is gone) or damaged: replace it in one step
                    os.replace(tmp, self.lock_file)
                    return
                raise RunDirError(f"{self.path}: could not take {self.lock_file.name} (it keeps changing)")
            finally:
                tmp.unlink(missing_ok=True)

    def release(self) -> None:
        """Drop the lock if this process holds it, and the empty folders the loggers made."""
        try:
            with self._guarded():
                if self._read_lock() == (_this_host(), os.getpid()):
                    self._remove_empty_logger_dirs()
                    self.lock_file.unlink()
        except OSError:
            pass

    def _remove_empty_logger_dirs(self) -> None:
        """TorchRL's CSVLogger creates metrics/videos and metrics/texts whether or not anything is logged
        there: remove them (and metrics/ itself) where they stayed empty."""
        metrics = self.path / "metrics"
        for d in (metrics / "videos", metrics / "texts", metrics):
            with contextlib.suppress(OSError):  # not there, or not empty
                d.rmdir()

    def clear(self) -> None:
        """Delete everything in the run directory but its lock (for ``train --overwrite``); call it
        only while holding the lock (:meth:`acquire`)."""
        keep = {self.lock_file.name, self._guard_file.name}
        for entry in self.path.iterdir():
            if entry.name in keep:
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()

    def __enter__(self) -> "RunDir":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    # ------------------------------------------------------------------ config, summary
    def write_config(self, cfg: RunConfig) -> None:
        atomic_write_text(self.config_file, yaml.safe_dump(to_dict(cfg), sort_keys=False))

    def read_config(self) -> RunConfig:
        return read_run_config(self.path)

    def write_summary(self, summary: dict) -> None:
        atomic_write_text(self.summary_file, json.dumps(summary, indent=2, sort_keys=True))

    def read_summary(self) -> dict | None:
        if not self.summary_file.exists():
            return None
        try:
            summary = json.loads(self.summary_file.read_text())
        except (OSError, ValueError, RecursionError) as exc:  # ValueError: bad JSON or UTF-8
            raise RunDirError(f"{self.summary_file}: unreadable summary ({type(exc).__name__}: "
                              f"{str(exc)[:200]})") from None
        if not isinstance(summary, dict):
            raise RunDirError(f"{self.summary_file}: unreadable summary (a JSON {type(summary).__name__}, "
                              f"not an object)")
        return summary

    def eval_file(self, world: str = "testing", minutes: float | None = None, suffix: str = ".json",
                  profile: str | None = None) -> Path:
        """``eval_<world>.json``: the metrics :func:`torch_garl.reports.evaluate.evaluate_run` wrote for ``world``
        (``.npz``: its trajectories). A test of other than the config's ``test.minutes`` (``minutes``
        given) goes to ``eval_<world>_<minutes>min.json``, and one with another sonar profile than the
        run's own (``profile`` given) to ``eval_<world>_<profile>.json``: beside the standard one, not
        over it."""
        tag = ("" if minutes is None else f"_{minutes:g}min") + ("" if profile is None else f"_{profile}")
        return self.path / f"eval_{Path(world).stem}{tag}{suffix}"

    def read_eval(self, world: str = "testing") -> dict:
        """The test metrics of ``world`` (see :meth:`eval_file`); a missing, damaged or foreign file is
        a :class:`RunDirError` naming it."""
        path = self.eval_file(world)
        try:
            metrics = json.loads(path.read_text())
        except FileNotFoundError:
            raise RunDirError(f"{path}: no test results (run `torch-garl evaluate --run {self.path}`)") from None
        except (OSError, ValueError, RecursionError) as exc:  # ValueError: bad JSON or UTF-8
            raise RunDirError(f"{path}: unreadable test results ({type(exc).__name__}: {str(exc)[:200]}); "
                              f"delete it and evaluate the run again") from None
        if not isinstance(metrics, dict):
            raise RunDirError(f"{path}: unreadable test results (a JSON {type(metrics).__name__}, not an object); "
                              f"delete it and evaluate the run again")
        return metrics

    # ------------------------------------------------------------------ checkpoints
    def save_checkpoint(self, state: dict) -> Path:
        return atomic_torch_save({"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **state},
                                 self.checkpoint_file)

    def load_checkpoint(self) -> dict:
        return load_checkpoint(self.checkpoint_file)

    # ------------------------------------------------------------------ loggers
    def loggers(self, kind: str) -> list:
        """TorchRL loggers for this run: always a CSV logger (:class:`MetricsLogger`; metrics/: curves,
        reports and resumes read it), and a TensorboardLogger beside it for ``kind`` tensorboard or both,
        when installed (``pip install 'torch_garl[tensorboard]'``)."""
        out = [MetricsLogger(exp_name="metrics", log_dir=str(self.path))]
        if kind in ("tensorboard", "both"):
            try:
                from torchrl.record.loggers.tensorboard import TensorboardLogger

                out.append(TensorboardLogger(exp_name="tensorboard", log_dir=str(self.path)))
            except (ImportError, ModuleNotFoundError):
                logging.getLogger(__name__).warning("tensorboard is not installed (pip install 'torch_garl[tensorboard]'): "
                                                    "logging to CSV only")
        return out

    def truncate_metrics(self, step: int) -> None:
        """Drop CSV metric rows logged after ``step`` (a resumed run logs them again). Each file is
        replaced atomically (a kill half-way leaves whole files; resuming again finishes the job), so
        call this before the run's loggers open their files."""
        root = self.path / "metrics" / "scalars"
        if not root.exists():
            return
        for f in sorted(root.rglob("*.csv")):
            keep, dropped = [], False
            text = f.read_text(errors="replace")
            lines = text.split("\n")
            if lines[-1]:  # a last row without its newline was cut short by a kill: drop it
                dropped = True
            for line in lines[:-1]:
                if line == METRIC_HEADER:  # the header row stays
                    keep.append(line)
                    continue
                try:
                    if int(float(line.split(",", 1)[0])) <= step:
                        keep.append(line)
                        continue
                except (ValueError, OverflowError):
                    pass
                dropped = True
            if dropped:
                atomic_write_text(f, "".join(x + "\n" for x in keep))

    def metric(self, name: str) -> list[tuple[int, float]]:
        """Rows (step, value) of one CSV metric, e.g. ``metric("train/minutes")`` (the header row skipped)."""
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
