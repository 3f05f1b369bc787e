"""The pool of worker processes that runs a study's jobs, and how its workers die with their parent.

A worker is a fresh interpreter (the ``spawn`` start method) that imports torch, TorchRL and the
learners before its first run: about 5 s on the project's 2-core VM, as long as the main process's
own imports. The CLI calls :func:`started` around a study, once its inputs are checked and before it
imports the study: the workers start at once and import (:data:`WARM`) while the main process imports
the same modules, and every :func:`~torch_garl.experiments.compare.run_jobs` of the study takes that
pool (:func:`take`) instead of starting one of its own; a study of two phases (``adaptation``,
``corners``) starts its workers once. The runs are the same whichever process makes them: each is
seeded and single-threaded.

Workers die with their parent: a pool worker whose parent process is gone (``kill -9``, an OOM
killer, a CI timeout, a lost terminal) gets SIGTERM (Linux: ``prctl(PR_SET_PDEATHSIG)``; elsewhere a
thread that checks the parent every second sends it), so its run saves a checkpoint and the worker
exits; the same command resumes the run.

This module imports the standard library only, so that the CLI can start the workers before it loads torch.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import importlib
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor

__all__ = ["WARM", "PARENT_POLL_S", "new_pool", "started", "take", "finish", "discard", "report", "reports"]

WARM = ("torch_garl.experiments.compare",)
"""What a worker imports as it starts, before its first job: every task of the pool is in it."""

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PARENT_POLL_S = 1.0  # where there is no parent-death signal: how often a worker checks its parent

_shared: ProcessPoolExecutor | None = None  # the pool :func:`started` made, while its study runs
_taken = False  # whether a run_jobs has taken it
_reports = None  # in a worker: its pool's queue of reports to the parent (:func:`report`)


def _parent_death_signal(sig: int) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies (Linux ``prctl``); whether it could."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)  # the process's own symbols: libc's prctl among them
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int, sig: int) -> None:
    """Send ``sig`` to this process once its parent is no longer ``parent`` (it died: the worker was
    handed to another process)."""
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os.kill(os.getpid(), sig)


def _die_with_parent(parent: int) -> None:
    """SIGTERM this worker when its parent process ``parent`` dies.

    A run that gets it stops at its next step and saves a checkpoint (:meth:`Learner.run
    <torch_garl.learners.base.Learner.run>` handles SIGTERM as Ctrl-C), and :func:`run_in_worker`
    then ends the worker; an idle worker ends at once (SIGTERM's default). On Linux the kernel sends
    the signal (``prctl(PR_SET_PDEATHSIG)``); elsewhere a daemon thread checks the parent every
    :data:`PARENT_POLL_S` seconds. A parent that died before this ran is caught as well."""
    if not _parent_death_signal(signal.SIGTERM):
        threading.Thread(target=_watch_parent, args=(parent, signal.SIGTERM), daemon=True,
                         name="torch_garl-parent-watch").start()
    if os.getppid() != parent:  # gone already, before the kernel was asked
        os.kill(os.getpid(), signal.SIGTERM)


def _start_worker(parent: int, warm: tuple[str, ...], reports=None, gc_threshold: tuple[int, ...] | None = None) -> None:
    """Pool worker initializer: die with ``parent`` (:func:`_die_with_parent`), keep the pool's queue of
    reports (:func:`report`), collect garbage as the parent does (``gc_threshold``: its
    ``gc.get_threshold()``, the command line's ``GC_THRESHOLD``), then import ``warm``."""
    global _reports
    _die_with_parent(parent)
    _reports = reports
    if gc_threshold is not None:
        gc.set_threshold(*gc_threshold)
    for name in warm:
        importlib.import_module(name)


def run_in_worker(parent: int, task, *args):
    """``task(*args)`` in a pool worker; a worker whose parent has died ends once the run has stopped
    (its checkpoint saved), instead of waiting for work that will never come."""
    try:
        return task(*args)
    finally:
        if os.getppid() != parent:
            os._exit(128 + signal.SIGTERM)


def new_pool(workers: int, warm: tuple[str, ...] = ()) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes that die with this one and import ``warm`` as they start,
    with a queue its jobs report on (:func:`report`, :func:`reports`). Processes start as jobs are
    submitted (see :func:`started` to start them at once)."""
    ctx = mp.get_context("spawn")
    queue = ctx.SimpleQueue()  # (a put is written at once: what a job reported is there when it returns)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_start_worker,
                               initargs=(os.getpid(), tuple(warm), queue, gc.get_threshold()))
    pool.reports = queue
    return pool


def report(item) -> None:
    """In a pool worker: put ``item`` on the pool's queue, for its parent to read (:func:`reports`)."""
    if _reports is not None:
        _reports.put(item)


def reports(pool: ProcessPoolExecutor) -> list:
    """What the pool's jobs have reported (:func:`report`) since the last call, oldest first."""
    queue, out = getattr(pool, "reports", None), []
    while queue is not None and not queue.empty():
        out.append(queue.get())
    return out


@contextlib.contextmanager
def started(workers: int | None):
    """Start a pool of ``workers`` processes (default: one per core) now, for the study this block runs;
    its :func:`~torch_garl.experiments.compare.run_jobs` calls take it (:func:`take`). With one worker
    (the jobs run in this process) nothing starts. When the block ends the workers exit (:func:`finish`);
    when it ends in an error (a refused input, say) they are ended at once, whatever they were importing.
    Jobs that ``run_jobs`` interrupted (Ctrl-C) it ends itself, each run saving its checkpoint first."""
    global _shared, _taken
    n = workers or os.cpu_count() or 1
    if n <= 1 or _shared is not None:
        yield
        return
    _shared, _taken = new_pool(n, WARM), False
    pool = _shared
    for _ in range(n):  # a process starts at each submit while none is idle: all n start importing now
        pool.submit(os.getpid)
    try:
        yield
    except BaseException:
        if _shared is pool:
            _end(pool)
        raise
    finish()


def take(workers: int) -> ProcessPoolExecutor | None:
    """The pool :func:`started` made, if one is running and ``workers`` > 1 are asked for; else None."""
    global _taken
    if _shared is None or workers <= 1:
        return None
    _taken = True
    return _shared


def finish() -> None:
    """The study's jobs are done: let the started pool's workers exit (without waiting for them); a
    pool no job has taken (the study ran its jobs in this process, or none) is ended at once."""
    pool = _shared
    if pool is None:
        return
    if not _taken:
        _end(pool)
        return
    discard()
    pool.shutdown(wait=False)


def _end(pool: ProcessPoolExecutor) -> None:
    """End the pool's workers now, whatever they are doing (importing, or idle), and forget the pool."""
    discard()
    for proc in list(getattr(pool, "_processes", {}).values()):
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def discard() -> None:
    """Forget the started pool (its jobs were interrupted and the caller has ended its workers)."""
    global _shared
    _shared = None
