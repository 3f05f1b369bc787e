"""Experiments over seeds: ``compare`` runs learners side by side in processes and writes a table
and a box plot; results are read back from the run directories (nothing is typed in by hand).

Run ``SEED`` of config ``NAME`` lives in ``OUT/runs/NAME-SEED``. A later call with the same ``OUT``
reuses a finished run there (and resumes a stopped one) only if its stored resolved config
(``config.yaml``) equals the one now asked for, ignoring :data:`IGNORED_KEYS` (how often metrics and
checkpoints are written). A run made with other settings (say by ``experiment paper --quick``, then
``experiment paper`` with the same ``--out``) is refused with a :class:`~torch_garl.errors.RunDirError`
naming each such run directory and the keys that differ, before anything runs: use another ``--out``,
or delete those run directories to make them again with the new settings.

The seeds of a TTD, GA + RL or DQN config go as one batch: the new runs of each such config (and its
overrides), and its stopped ones (Ctrl-C, SIGTERM: each from its checkpoint), are stepped as one
batched env of at most ``batch`` robots (:func:`run_batch`; GA + RL's
greedy steps batched, and the generations of the runs in a GA phase at once evaluated together, a
group of robots each; DQN's networks' gradient steps taken together), each robot with its own seed's generators, and
each run lands in its own directory as the run it is alone (the same Q-table, networks, population, summary,
problems, metrics and checkpoints), so a run made in a batch is reused, resumed and tested as
any other; with ``evaluate`` a batch's final policies are tested together as well, one group of robots a
run (:func:`~torch_garl.reports.evaluate.evaluate_runs`: the same test files). ``batch=None``
(``--sequential``) runs and tests one seed after another, and
so does the Ray backend. A run started from another (``train --from``: adaptation's moved runs) goes in
its config's batch too, adopting its own source's learned state. Every ``experiment``
(:mod:`~torch_garl.experiments.paper`, ``factors``, ``generality``, ``adaptation``, ``corners``) runs its
jobs through :func:`run_jobs` with the same ``batch`` (default :data:`~torch_garl.config.COMPARE_BATCH`).

Seeds beyond one machine: ``compare(..., backend="ray", address=ADDR)`` runs the same jobs as Ray
tasks (install with ``pip install 'torch_garl[ray]'``), connecting to an existing cluster
(``ray://host:10001`` or ``auto``) or, with no address, starting a local one. Each task runs
:func:`run_one`, so a seed gives the same result on either backend (runs are seeded and
single-threaded; nothing depends on the worker). Run directories are written by the workers: on a
multi-machine cluster give ``--out`` a path on a shared file system.

The pool's workers (:mod:`~torch_garl.experiments.workers`) die with their parent, so that a run
killed with it resumes; the CLI starts them before it imports a study, and one pool serves all of a
study's :func:`run_jobs` calls.
"""

from __future__ import annotations

import json
import math
import os
import statistics
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import replace
from pathlib import Path

import torch

from ..config import COMPARE_BATCH, RunConfig, apply_overrides, flat_dict, learner_info, load_config, to_dict
from ..errors import RunDirError, TorchGarlError
from ..files.runs import RunDir
from ..learners.batch import BATCHED_LEARNERS
from ..learners.train import resume, resume_status, train, train_batch
from ..reports.evaluate import TEST_VERSION, evaluate_run, evaluate_runs
from ..reports.render import pyplot, save_figure
from ..sim.nomad import steps_to_minutes
from ..yamlio import short_repr
from . import workers as workers_module

__all__ = ["IGNORED_KEYS", "check_reusable", "compare", "check_jobs", "run_jobs", "run_batch", "batch_jobs",
           "evaluate_finished", "config_differences", "load_results", "run_one", "run_jobs_ray", "stats_table", "mean_or_none", "cell"]

# Keys of the resolved config that decide only how often a run writes metrics and checkpoints, not what
# it learns or how it is tested: a run made with other values of these is still reused.
IGNORED_KEYS = frozenset({"logging.log_every", "logging.checkpoint_every"})



def _config(name: str | RunConfig, seed: int, overrides: list[str]) -> RunConfig:
    """A job's config: its config file (a name or path) or a config given whole (:func:`run_members`), its overrides, its seed."""
    cfg = load_config(RunConfig, name, overrides) if not isinstance(name, RunConfig) else apply_overrides(name, overrides)
    return replace(cfg, seed=seed)


def config_differences(stored: RunConfig, wanted: RunConfig) -> list[tuple[str, object, object]]:
    """``(key, stored value, wanted value)`` for every dotted key whose values differ, less :data:`IGNORED_KEYS`
    and the sections the wanted learner never reads (:attr:`~torch_garl.config.LearnerInfo.unread`: a TTD
    run is reused after a GA default changed, a GA + RL run after a Boltzmann one)."""
    a, b = flat_dict(to_dict(stored)), flat_dict(to_dict(wanted))
    keys = list(dict.fromkeys([*b, *a]))
    unread = tuple(f"{name}." for name in learner_info(wanted.learner).unread)
    return [(k, a.get(k), b.get(k)) for k in keys
            if k not in IGNORED_KEYS and not k.startswith(unread) and a.get(k) != b.get(k)]


def _describe(path, diffs) -> str:
    shown = "; ".join(f"{k}: {short_repr(old, 40)} there, {short_repr(new, 40)} now" for k, old, new in diffs[:6])
    more = f"; and {len(diffs) - 6} more" if len(diffs) > 6 else ""
    return f"{path} ({shown}{more})"


def _mismatch_error(mismatches: list[tuple[str, list]]) -> RunDirError:
    listed = "\n  ".join(_describe(p, d) for p, d in mismatches[:10])
    more = f"\n  ... and {len(mismatches) - 10} more" if len(mismatches) > 10 else ""
    n = len(mismatches)
    return RunDirError(f"refusing to reuse {n} run{'s' if n > 1 else ''} made with other settings than asked for now "
                       f"(the run directory, then the keys that differ):\n  {listed}{more}\n"
                       "Use another --out, or delete these run directories to run them again with these settings.")


def _differences_at(path, cfg: RunConfig) -> list:
    rd = RunDir(path)
    return config_differences(rd.read_config(), cfg) if rd.exists() else []


def check_reusable(path, cfg: RunConfig) -> None:
    """Raise :class:`RunDirError` if ``path`` holds a run whose resolved config differs from ``cfg``."""
    diffs = _differences_at(path, cfg)
    if diffs:
        raise _mismatch_error([(str(path), diffs)])


def run_one(config_name: str, seed: int, out: str, overrides: list[str] = (), evaluate: bool = False,
            start_from: str | None = None) -> dict:
    """Run one (config, seed) into ``out`` unless it has finished there already; returns its summary,
    with ``reused`` true when the run had finished before this call. A run in ``out`` made with another
    resolved config is refused (:class:`RunDirError`), see the module's docstring. ``start_from``: a
    finished run whose learned state the new run starts from (``train --from``)."""
    torch.set_num_threads(1)
    os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
    cfg = _config(config_name, seed, list(overrides))
    check_reusable(out, cfg)
    rd = RunDir(out)
    summary = rd.read_summary() if rd.exists() else None
    reused = summary is not None and not summary.get("stopped")
    if not reused:
        summary = resume(out) if rd.exists() else train(cfg, out, start_from=start_from)
    return _result(config_name, out, cfg, summary, reused, evaluate)


def _result(config_name: str, out: str, cfg: RunConfig, summary: dict, reused: bool, evaluate: bool) -> dict:
    """A run's result: its summary, tested first if asked (and not tested by this version of the test
    already; a stopped run, which has no final policy yet, is not), with its config's name, its directory
    and whether it was reused."""
    rd = RunDir(out)
    evaluate = evaluate and not summary.get("stopped")
    if evaluate and not _current_test(rd, cfg):
        evaluate_run(out)
    if evaluate:
        summary = {**summary, "test": rd.read_eval("testing")}
    summary = dict(summary)
    summary["config"] = config_name
    summary["run"] = str(out)
    summary["reused"] = reused
    return summary


def run_batch(jobs: list[tuple[str, int, str, list[str]]], evaluate: bool = False, report=None) -> list[dict]:
    """Run new or stopped runs ``(config name, seed, run directory, overrides[, start from])`` of one TTD,
    GA + RL or DQN config, differing in their seeds only, as one batch (:func:`~torch_garl.learners.train.train_batch`:
    one batched env, each run the run it is alone, a stopped one from its checkpoint, one started from
    another with that run's learned state), and with ``evaluate`` test them together
    (:func:`~torch_garl.reports.evaluate.evaluate_runs`: the files of each run's test alone); returns their
    results as :func:`run_one` gives them, in job order. ``report``: (where to, this task's number): the batch
    puts ``(number, its robot steps so far, their simulated minutes)`` there about every 100 steps a robot
    (:func:`run_jobs`' ``steps``), or on its pool's queue where ``where to`` is None
    (:func:`~torch_garl.experiments.workers.report`)."""
    torch.set_num_threads(1)
    os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
    cfgs = [_config(c, s, list(ov)) for c, s, _, ov, *_ in jobs]
    put = None if report is None else (report[0].put if report[0] is not None else workers_module.report)
    period = cfgs[0].env.control_period
    progress = None if put is None else (lambda steps, figures: put((report[1], steps, steps_to_minutes(steps, period))))
    summaries = train_batch(cfgs, [job[2] for job in jobs], progress=progress, resume=True,
                            start_from=[job[4] if len(job) > 4 else None for job in jobs])
    if evaluate:  # the batch's tests together too (evaluate_runs: each run's files those of its test alone)
        evaluate_runs([job[2] for job, cfg, summary in zip(jobs, cfgs, summaries)
                       if not summary.get("stopped") and not _current_test(RunDir(job[2]), cfg)], batch=len(jobs))
    return [_result(job[0], job[2], cfg, summary, False, evaluate) for job, cfg, summary in zip(jobs, cfgs, summaries)]


def _batch_key(cfg: RunConfig) -> str:
    """What runs of one batch share: the resolved config but its seed."""
    return json.dumps(to_dict(replace(cfg, seed=0)), sort_keys=True, default=str)


def batch_jobs(jobs: list[tuple], batch: int, workers: int = 1) -> tuple[list[list[tuple]], list[tuple]]:
    """(batches, the other jobs): the jobs of new TTD, GA + RL and DQN runs (no run in their directory yet; each
    may start from another run, a job's fifth entry: ``train --from``) and of stopped ones
    (:func:`_stopped`: grouped by their stored config) grouped by resolved config (config, overrides) but
    seed, in batches of at most ``batch`` runs (:func:`run_batch`), in job order; every other job (a
    run to reuse, a stopped one whose checkpoint is gone, a batch of one) runs alone. Jobs of two config
    files that resolve to the same settings (an ``experiment adaptation`` room's runs of one learner, each
    from its source's ``config.yaml``) go together, a seed once a group: a seed met again (a room's moved
    run beside its scratch run) goes in another group of those settings.

    A group goes as the fewest batches of at most ``batch`` runs, of sizes that differ by one at most;
    where those and the jobs alone that run (not a finished run to reuse) make fewer tasks than
    ``workers``, the group of the largest batches is cut into one batch more, until every worker has a
    task: one config's seeds on two workers go as two batches, not one batch and an idle core. A run is
    the same in a batch of any size."""
    groups: dict[tuple[str, int], list[tuple]] = {}
    alone = []
    for job in jobs:
        c, s, path, ov, *_ = job
        cfg = _stopped(path) if RunDir(path).exists() else _config(c, s, list(ov))
        if cfg is not None and cfg.learner in BATCHED_LEARNERS:
            key, k = _batch_key(cfg), 0
            while any(j[1] == s for j in groups.get((key, k), ())):  # a seed again (a moved run beside its
                k += 1                                                 # scratch run): the next group
            groups.setdefault((key, k), []).append(job)
        else:
            alone.append(job)
    group_list = list(groups.values())
    cuts = [-(-len(g) // batch) for g in group_list]  # batches a group
    tasks = sum(cuts) + sum(not _finished(job[2]) for job in alone)
    while tasks < workers:
        i = max(range(len(group_list)), key=lambda j: len(group_list[j]) / cuts[j], default=None)
        if i is None or cuts[i] >= len(group_list[i]):
            break
        cuts[i] += 1
        tasks += 1
    batches = []
    for group, n in zip(group_list, cuts):
        size, extra = divmod(len(group), n)
        k = 0
        for j in range(n):
            chunk = group[k:k + size + (j < extra)]
            k += len(chunk)
            if len(chunk) > 1:
                batches.append(chunk)
            else:
                alone += chunk
    return batches, alone


def _stopped(path: str) -> RunConfig | None:
    """The stored config of the run in ``path`` if it is a stopped run a batch can go on with (not
    finished, not a committee, its checkpoint there if it saved one), else None: its job runs alone (a
    finished run is reused; a run whose checkpoint is gone is refused)."""
    rd = RunDir(path)
    try:
        if resume_status(path) is not None:
            return None
        cfg = rd.read_config()
    except TorchGarlError:
        return None
    return cfg if cfg.committee == 1 else None


def _finished(path: str) -> bool:
    """Whether a run that ended (converged or spent its budget) is in ``path``: its job reuses it."""
    rd = RunDir(path)
    summary = rd.read_summary() if rd.exists() else None
    return summary is not None and not summary.get("stopped")


def evaluate_finished(jobs: list[tuple], batch: int) -> list[str]:
    """Test together (:func:`~torch_garl.reports.evaluate.evaluate_runs`, at most ``batch`` runs an env) the
    finished runs of ``jobs`` that a job will reuse but that this version of the test has not tested yet
    (the runs of an earlier study, say, before a new test version): the same files as the test of each
    in its job, which then reuses them. Returns the run directories tested."""
    todo = []
    for c, s, path, ov, *_ in jobs:
        if not _finished(path):
            continue
        rd = RunDir(path)
        cfg = _config(c, s, list(ov))
        if not _differences_at(path, cfg) and not _current_test(rd, cfg):  # (another run there: its job refuses it)
            todo.append(path)
    evaluate_runs(todo, batch=batch)
    return todo


def _current_test(rd: RunDir, cfg) -> bool:
    """Whether the run's testing-world results can be reused: written by this version of the test
    (an older one did not start the robots at the start poses), with the run's own sonar profile
    (``evaluate --profile`` may have replaced them)."""
    if not rd.eval_file("testing").exists():
        return False
    try:
        test = rd.read_eval("testing")
    except RunDirError:
        return False
    return test.get("test_version") == TEST_VERSION and test.get("profile") == cfg.env.profile


def _label(name: str) -> str:
    return Path(name).stem


def _seeds(seeds, config: str) -> list[int]:
    s = seeds.get(config, 0) if isinstance(seeds, dict) else seeds
    return list(range(s)) if isinstance(s, int) else list(s)


def _overrides(overrides, config: str) -> list[str]:
    return list(overrides.get(config, ())) if isinstance(overrides, dict) else list(overrides)


def mean_or_none(xs) -> float | None:
    """The mean of the values of ``xs`` that are not None (None when there are none): a study's table cell."""
    xs = [x for x in xs if x is not None]
    return statistics.fmean(xs) if xs else None


def cell(x, fmt: str = "{:.1f}") -> str:
    """A table cell: ``x`` formatted, or a dash for a value that is missing (None)."""
    return "–" if x is None else fmt.format(x)


def check_jobs(jobs: list[tuple]) -> None:
    """Before anything runs: every job's config loads (a :class:`~torch_garl.errors.ConfigError`
    otherwise), and no job's run directory holds a run made with other settings (a
    :class:`RunDirError` naming each such directory and the keys that differ). A job is ``(config
    name, seed, run directory, overrides)``, and may add the run it starts from (:func:`run_one`)."""
    for c, ov in dict.fromkeys((j[0], tuple(j[3])) for j in jobs):  # fail fast on a bad config
        _config(c, 0, list(ov))
    # ... and on runs made with other settings (Ray workers check again where they write)
    mismatches = [(j[2], d) for j in jobs if (d := _differences_at(j[2], _config(j[0], j[1], j[3])))]
    if mismatches:
        raise _mismatch_error(mismatches)


def run_jobs(jobs: list[tuple[str, int, str, list[str]]], evaluate: bool = False, workers: int | None = None,
             backend: str = "process", address: str | None = None, progress=None,
             batch: int | None = None, steps=None) -> list[dict]:
    """Run (or reuse) each job ``(config name, seed, run directory, overrides[, start from])`` with :func:`run_one`,
    in a pool of ``workers`` processes (default: one per core) or on Ray; returns the summaries in
    the order they finished. ``progress(summary)`` is called as each run finishes; a ``progress`` with a
    ``start`` method is first told how many jobs there are (``progress.start(len(jobs))``), so that it can
    draw a bar of runs done of all.

    ``batch``: the new and stopped runs of a TTD, GA + RL or DQN config go as batches of at most that many robots, each batch one
    task of the pool (:func:`batch_jobs`, :func:`run_batch`; the same runs as alone), and with ``evaluate``
    the finished runs to reuse that lack this version's test are tested together first
    (:func:`evaluate_finished`); None runs and tests every job alone, one seed after another. The Ray backend
    runs every job alone.

    ``steps(n, figures)``: called as the runs go with ``n``, the robot steps of the runs that have ended and
    of the batches running (each batch's report, through a queue from the pool's workers), as a batch's own
    progress callback is (``train``'s bar of a committee); a ``progress`` with a ``driven`` method is
    told their simulated minutes so (``progress.driven(minutes)``: the CLI's bar of runs, whose batches
    would else show nothing until their runs end)."""
    if progress is not None and hasattr(progress, "start"):
        progress.start(len(jobs))
    if backend == "ray":
        return run_jobs_ray(jobs, evaluate, address=address, progress=progress)
    planned = workers or os.cpu_count() or 1
    batches, alone = batch_jobs(jobs, batch, planned) if batch and batch > 1 else ([], list(jobs))
    if evaluate and batch and batch > 1:
        evaluate_finished(alone, batch)
    tasks = [(run_batch, (group, evaluate)) for group in batches]
    tasks += [(run_one, (c, s, path, ov, evaluate, *start)) for c, s, path, ov, *start in alone]
    results = []
    running: dict[int, tuple[int, float]] = {}  # a running batch's robot steps and minutes so far, by task
    ended = [0, 0.0]  # the robot steps and minutes of the runs that have ended
    driven = getattr(progress, "driven", None)
    asked = steps is not None or driven is not None

    def tell() -> None:
        if steps is not None:
            steps(ended[0] + sum(n for n, _ in running.values()), {"runs": f"{len(results)} of {len(jobs)} ended"})
        if driven is not None:
            driven(ended[1] + sum(m for _, m in running.values()))

    def reported(task: int, n: int, minutes: float) -> None:
        running[task] = (n, minutes)
        tell()

    def finished(out, task: int) -> None:
        for summary in out if isinstance(out, list) else [out]:
            results.append(summary)
            ended[0] += int(summary.get("steps") or 0)
            ended[1] += float(summary.get("minutes") or 0.0)
            if progress:
                progress(summary)
        running.pop(task, None)
        if asked:
            tell()
        for summary in out if isinstance(out, list) else [out]:
            _stop_if_stopped(summary)

    def reporting(task, i: int, where) -> tuple:  # a batch's report argument, where steps are asked for
        return ((where, i),) if asked and task is run_batch else ()

    workers = workers or max(1, min(len(tasks), os.cpu_count() or 1))
    if workers == 1:
        here = _Reports(reported)
        for i, (task, args) in enumerate(tasks):
            finished(task(*args, *reporting(task, i, here)), i)
        return results
    me = os.getpid()
    shared = workers_module.take(workers)  # the study's pool, started before its imports (workers.started)
    pool = shared or workers_module.new_pool(workers)
    workers_module.reports(pool)  # (nothing an earlier study's jobs left)
    try:
        futures = {pool.submit(workers_module.run_in_worker, me, task, *args, *reporting(task, i, None)): i
                   for i, (task, args) in enumerate(tasks)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.5 if asked else None, return_when=FIRST_COMPLETED)
            for item in workers_module.reports(pool) if asked else ():
                reported(*item)  # (before the tasks that ended: their reports were put before they returned)
            for f in done:
                finished(f.result(), futures[f])
    except BaseException:  # Ctrl-C, SIGTERM or a failed run: no job that has not started yet starts
        workers_now = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        if shared is not None:
            workers_module.discard()
        for proc in workers_now:  # a run that got the signal saves its checkpoint and ends within seconds;
            proc.join(timeout=10)  # one the pool had queued before it (no signal) is ended here, and resumes
            if proc.is_alive():    # from its last checkpoint when the command runs again
                proc.terminate()
        raise
    if shared is None:
        pool.shutdown(wait=True)
    return results


class _Reports:
    """A batch's reports of its robot steps, in this process: ``put((task, steps, minutes))`` calls ``reported``."""

    def __init__(self, reported):
        self.reported = reported

    def put(self, item: tuple[int, int, float]) -> None:
        self.reported(*item)


def run_members(configs: list[RunConfig], dirs: list, progress=None, workers: int | None = None,
                batch: int | None = COMPARE_BATCH) -> list[dict]:
    """Run the runs ``configs`` [K] (a committee's members) into ``dirs`` on the pool's workers, as
    :func:`run_jobs` runs jobs (new ones as batches, one a worker where they are fewer; a stopped one
    resumed, a finished one reused); returns their summaries in that order, each the run it is alone.
    ``progress(steps, figures)``: the runs' robot steps so far, as a batch reports them. The runner
    of :func:`~torch_garl.learners.train.train`'s ``run_members``. A stop (Ctrl-C, SIGTERM) returns
    what the directories then hold: a stopped run's summary, or ``stopped`` for one not started."""
    jobs = [(cfg, cfg.seed, str(d), []) for cfg, d in zip(configs, dirs)]
    try:
        run_jobs(jobs, workers=workers, batch=batch, steps=progress)
    except KeyboardInterrupt:
        pass
    return [RunDir(d).read_summary() or {"stopped": True, "steps": 0} for d in dirs]


def _stop_if_stopped(summary: dict) -> None:
    """A run stopped by Ctrl-C or SIGTERM (its checkpoint saved) stops the whole set of runs; running the
    same command again resumes it and goes on."""
    if summary.get("stopped"):
        raise KeyboardInterrupt(f"{summary.get('run')} stopped at step {summary.get('steps')}")


def compare(configs: list[str], seeds, out: str | Path, workers: int | None = None, overrides=(),
            evaluate: bool = False, backend: str = "process", address: str | None = None,
            progress=None, batch: int | None = COMPARE_BATCH) -> list[dict]:
    """Run every config for its seeds into ``out/runs/NAME-SEED`` (reusing finished runs made with
    the same settings) and write ``results.json``, ``results.csv``, ``table.md`` and
    ``learning_times.png`` under ``out``. Each result has ``reused``: whether its run had finished before.

    ``seeds``: a count (seeds 0 .. N-1), a list, or a dict config -> count / list; ``overrides``: a
    list of key=value for every config, or a dict config -> list. ``backend``: ``process`` (a pool
    of processes on this machine) or ``ray`` (a Ray cluster at ``address``, or a local one).
    A run directory holding a run made with another resolved config is a :class:`RunDirError`
    (naming it and the differing keys), raised before anything runs.

    ``batch``: the new and stopped runs of each TTD, GA + RL or DQN config go as batched envs of at most that many robots
    (each run the run it is alone: :func:`run_batch`); None (``--sequential``) runs one seed after
    another, as the Ray backend does.
    """
    out = Path(out)
    jobs = [(c, s, str(out / "runs" / f"{_label(c)}-{s}"), _overrides(overrides, c))
            for c in configs for s in _seeds(seeds, c)]
    check_jobs(jobs)
    results = run_jobs(jobs, evaluate=evaluate, workers=workers, backend=backend, address=address, progress=progress,
                       batch=batch)
    workers_module.finish()  # no job is left: a started pool's workers exit while the report is drawn
    order = {(c, s): i for i, (c, s, _, _) in enumerate(jobs)}
    results.sort(key=lambda r: order[(r["config"], r["seed"])])
    write_report(results, out)
    return results


def load_results(out: str | Path) -> list[dict]:
    return json.loads((Path(out) / "results.json").read_text())


def _budget_minutes(r: dict) -> float:
    return r["minutes"]


def stats_table(results: list[dict]) -> list[dict]:
    """Per config: runs, converged, mean / median / std / min / max learning time (converged runs;
    ``mean_all`` counts a non-converged run at the minutes it used, a lower bound), wall time."""
    rows = []
    for cfg in dict.fromkeys(r["config"] for r in results):
        rs = [r for r in results if r["config"] == cfg]
        times = [r["learning_time_min"] for r in rs if r["converged"]]
        all_times = [r["learning_time_min"] if r["converged"] else _budget_minutes(r) for r in rs]
        walls = [r["wall_s"] for r in rs]
        rows.append({
            "config": _label(cfg),
            "runs": len(rs),
            "converged": len(times),
            "mean": statistics.fmean(times) if times else math.nan,
            "median": statistics.median(times) if times else math.nan,
            "std": statistics.stdev(times) if len(times) > 1 else math.nan,
            "min": min(times) if times else math.nan,
            "max": max(times) if times else math.nan,
            "mean_all": statistics.fmean(all_times) if all_times else math.nan,
            "wall_mean_s": statistics.fmean(walls) if walls else math.nan,
            "wall_median_s": statistics.median(walls) if walls else math.nan,
        })
    return rows


def markdown_table(rows: list[dict]) -> str:
    head = ("| learner | runs | converged | mean (min) | median | std | min | max | mean, unconverged at budget "
            "| wall s (mean / median) |\n|---|---|---|---|---|---|---|---|---|---|\n")
    f = lambda x: "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f}"  # noqa: E731
    body = "".join(f"| {r['config']} | {r['runs']} | {r['converged']} | {f(r['mean'])} | {f(r['median'])} | {f(r['std'])} "
                   f"| {f(r['min'])} | {f(r['max'])} | {f(r['mean_all'])} | {f(r['wall_mean_s'])} / {f(r['wall_median_s'])} |\n"
                   for r in rows)
    return head + body


def write_report(results: list[dict], out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2))
    keys = ["config", "seed", "converged", "learning_time_min", "minutes", "steps", "wall_s", "steps_per_s", "run"]
    lines = [",".join(keys)] + [",".join(str(r.get(k, "")) for k in keys) for r in results]
    (out / "results.csv").write_text("\n".join(lines) + "\n")
    rows = stats_table(results)
    (out / "table.md").write_text(markdown_table(rows))
    box_plot(results, out / "learning_times.png")


def box_plot(results: list[dict], path: Path) -> Path:
    plt = pyplot()
    cfgs = list(dict.fromkeys(r["config"] for r in results))
    data = [[r["learning_time_min"] for r in results if r["config"] == c and r["converged"]] for c in cfgs]
    fig, ax = plt.subplots(figsize=(1.8 + 1.6 * len(cfgs), 4.5))
    ax.boxplot([d if d else [math.nan] for d in data], showmeans=True)
    ax.set_xticks(range(1, len(cfgs) + 1), [_label(c) for c in cfgs])
    for i, c in enumerate(cfgs, start=1):
        rs = [r for r in results if r["config"] == c]
        ax.scatter([i] * len(data[i - 1]), data[i - 1], s=12, alpha=0.6, zorder=3)
        nc = sum(1 for r in rs if not r["converged"])
        if nc:
            ax.annotate(f"{nc} not converged", (i, 0), xytext=(0, 4), textcoords="offset points", ha="center", fontsize=8)
    ax.set_ylabel("learning time (simulated minutes)")
    ax.set_title("Learning time to convergence (converged runs)")
    ax.set_ylim(bottom=0)
    return save_figure(fig, path)


def run_jobs_ray(jobs: list[tuple], evaluate: bool, address: str | None = None, progress=None) -> list[dict]:
    """Run (config, seed, run_dir, overrides) jobs as Ray tasks (one CPU each); returns their summaries."""
    try:
        import ray
    except ImportError:
        raise TorchGarlError("--backend ray needs Ray: pip install 'torch_garl[ray]'") from None
    started = False
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
        started = True
    try:
        task = ray.remote(num_cpus=1)(run_one)
        pending = {task.remote(c, s, path, list(ov), evaluate, *start): (c, s) for c, s, path, ov, *start in jobs}
        results = []
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                pending.pop(ref)
                results.append(ray.get(ref))
                if progress:
                    progress(results[-1])
        return results
    finally:
        if started:
            ray.shutdown()
