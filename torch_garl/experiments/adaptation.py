"""Learning that goes on after the robot is moved (issue 23): the paper's claim (§5.2) that GA + RL is
not trapped in a new environment where cold Boltzmann TTD is.

Learners trained in the training world (reused as ``experiment generality`` makes them: the same
run directories, SOMs and settings, so a generality study's runs are reused) are each moved to each
room of a held-out generated suite and learn on there until protocol §7's convergence (10 simulated
minutes clean, in that room), with ``train --from``: TTD continuing with its temperatures (as the
paper's argument has it) and, ours, TTD whose temperatures are raised again where it fails
(``boltzmann.reheat``), GA + RL, DQN. The same learners also learn from scratch in the same rooms.

Per run it reports: converged or not, robot time to converge in the room, failures on the way
(GA + RL: its greedy failures, one per local problem, and its chromosomes' failures), GA generations,
the share of Q-values the room changed (moved tabular learners), and the §7 test in the room and, for the
moved runs, back in the training world (does it forget?), beside the source's own test there. A
figure shows the cumulative failures over robot time after the move, variant by variant.

Layout under ``OUT``: the sources as ``experiment generality`` keeps them (``runs/[MAPPER/]training-world/
LEARNER-SEED``), the moved and scratch runs as ``rooms/[MAPPER/]VARIANT/ROOM/LEARNER-SEED``, and
``adaptation.md``, ``adaptation.json``, ``adaptation.png``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from ..config import COMPARE_BATCH, RunConfig, learner_info, learner_names
from ..errors import ConfigError
from ..files.runs import RunDir, atomic_write_text
from ..reports.evaluate import evaluate_run, evaluate_runs
from ..reports.render import pyplot, save_figure
from ..sim.nomad import DEFAULT_PROFILE, steps_to_minutes
from ..sim.world import load_world, world_files
from .compare import cell, check_jobs, mean_or_none, run_jobs
from .generality import FIRST_SEED, PAPER, TEST_SEED, generated_suite, mapper_spec, regime_folder, som_for_rooms

__all__ = ["VARIANTS", "LEARNERS", "ADAPT_STEPS", "REHEAT", "ROOMS_FOLDER", "run_adaptation", "adaptation_table"]

LEARNERS = learner_names()  # every registered learner
VARIANTS = ("moved", "moved-reheat", "scratch")
"""How a run in a room starts: ``moved`` from the source's learned state; ``moved-reheat`` the same
with ``boltzmann.reheat`` (TTD only); ``scratch`` from nothing."""
ADAPT_STEPS = 24000  # steps (120 simulated min) a run in a room may use before it counts as not converged
REHEAT = 0.5  # moved-reheat's boltzmann.reheat (half the initial temperature)
RAW = "raw sonar"  # the "mapper" of a learner without one (DQN)
ROOMS_FOLDER = "rooms"  # OUT/rooms/...: the runs in the rooms (not OUT/adaptation/..., which doubled reports/adaptation)


def _test(run: str | Path, world: str | Path) -> dict:
    """Protocol §7's test of ``run`` in ``world`` (reused when written)."""
    rd = RunDir(run)
    path = rd.eval_file(str(world))
    if path.exists():
        return json.loads(path.read_text())
    metrics, _ = evaluate_run(run, world=str(world), compare_training=False)
    return metrics


def _tests_together(pairs: list[tuple[str, str]], batch: int) -> None:
    """The tests ``(run, world)`` not yet written, the runs of each world in batched envs
    (:func:`~torch_garl.reports.evaluate.evaluate_runs`: the files of each test alone), for :func:`_test`
    to reuse."""
    todo: dict[str, list[str]] = {}
    for run, world in pairs:
        if not RunDir(run).eval_file(str(world)).exists():
            todo.setdefault(str(world), []).append(str(run))
    for world, runs in todo.items():
        evaluate_runs(list(dict.fromkeys(runs)), world=world, compare_training=False, batch=batch)


def _q(run: str | Path) -> torch.Tensor | None:
    tensors = torch.load(RunDir(run).policy_file, weights_only=True).get("tensors", {})
    return tensors.get("q")


def _failures(summary: dict) -> int | None:
    """Robot failures of a run: TTD's and DQN's ``failures``; GA + RL's greedy failures (local problems)
    and its chromosomes' (``ga_failures``; None for a run of a torch_garl that did not count them)."""
    if "failures" in summary:
        return summary["failures"]
    if "ga_failures" not in summary:
        return None
    return summary["local_problems"] + summary["ga_failures"]


def _failure_curve(run: str | Path, period: float) -> list[tuple[float, float]]:
    """(robot minutes, cumulative failures) of the run's ``train/failures`` log (GA + RL: greedy and
    chromosome failures, logged at each generation)."""
    return [(0.0, 0.0)] + [(steps_to_minutes(step, period), value) for step, value in RunDir(run).metric("train/failures")]


def run_adaptation(out: str | Path = "reports/adaptation", seeds: int = 5, learners=LEARNERS, mappers=(PAPER,),
                   test_rooms: int = 6, test_seed: int = TEST_SEED, profile: str = DEFAULT_PROFILE,
                   overrides: list[str] = (), adapt_overrides: list[str] = (), first_seed: int = FIRST_SEED,
                   workers: int | None = None, progress=None, proof_seeds: int = 1, rooms: list[int] | None = None,
                   variants=VARIANTS, batch: int | None = COMPARE_BATCH) -> Path:
    """Train (or reuse) the sources, move each to each room of the held-out suite of ``test_seed`` (and
    learn there from scratch), test everything, and write ``OUT/adaptation.md`` / ``.json`` / ``.png``;
    returns the report's path. ``overrides`` apply to every run (sources too, as in ``experiment
    generality``); ``adapt_overrides`` to the runs in the rooms only (after ``convergence.max_steps=``
    :data:`ADAPT_STEPS`); ``rooms``: indices of the suite's rooms to use (default all).

    ``batch``: the new and stopped runs of a TTD, GA + RL or DQN config (and overrides) go as batched envs of at most that many
    robots, each run the run it is alone (:func:`~torch_garl.experiments.compare.run_batch`); None
    (``--sequential``) runs one seed after another. The sources' seeds of one
    learner go together, and so do a room's scratch runs of one learner and its moved runs of one learner
    and variant (``train --from`` their sources, each adopting its own). The tests of the runs in one world
    go together (:func:`~torch_garl.reports.evaluate.evaluate_runs`: the same files as one after another)."""
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown or not variants:
        raise ConfigError(f"experiment adaptation: variants must be among {', '.join(VARIANTS)}, found {list(variants)}")
    named = [mapper_spec(m) for m in mappers]
    out = Path(out)
    t0 = time.perf_counter()
    suite = generated_suite(test_seed, out / "worlds" / f"test-{test_seed}", test_rooms, profile, proof_seeds)
    room_files = world_files(suite)
    if rooms is not None:
        if any(not 0 <= r < len(room_files) for r in rooms):
            raise ConfigError(f"experiment adaptation: --rooms must be among 0..{len(room_files) - 1}, found {rooms}")
        room_files = [room_files[r] for r in rooms]
    base = [f"env.profile={profile}", *overrides]
    sources, where = [], {}
    seed_range = range(first_seed, first_seed + seeds)
    for name, config in named:
        som = [] if config is None else [f"som={som_for_rooms('training', out / 'soms' / f'training-{profile}-{name}.pt', profile, config)}"]
        runs = out / "runs" if config is None else out / "runs" / name
        for seed in seed_range:  # seed by seed, so that a study cut short has every learner on its first seeds
            for learner in (x for x in learners if learner_info(x).mapper):
                path = str(runs / regime_folder("training world") / f"{learner}-{seed}")
                sources.append((learner, seed, path, [*base, *som]))
                where[path] = name
    for learner in (x for x in learners if not learner_info(x).mapper):  # raw sonar: one run per seed, where
        for seed in seed_range:                                            # experiment generality keeps it
            path = str(out / "runs" / regime_folder("training world") / f"{learner}-{seed}")
            sources.append((learner, seed, path, base))
            where[path] = RAW
    check_jobs(sources)
    run_jobs(sources, evaluate=False, workers=workers, batch=batch)
    jobs, meta = [], {}
    adapt = [f"convergence.max_steps={ADAPT_STEPS}", *adapt_overrides]
    for learner, seed, src, _ in sources:
        name = where[src]
        for room in room_files:
            label = load_world(room).name
            for variant in variants:
                if variant == "moved-reheat" and "boltzmann" in learner_info(learner).unread:
                    continue
                extra = [f"boltzmann.reheat={REHEAT}"] if variant == "moved-reheat" else []
                folder = out / ROOMS_FOLDER / (name if name not in (PAPER, RAW) else "") / variant / Path(room).stem
                path = str(folder / f"{learner}-{seed}")
                ov = [f"env.world={room}", f"test.world={room}", *adapt, *extra]
                config = str(Path(src) / "config.yaml")
                jobs.append((config, seed, path, ov, src) if variant.startswith("moved") else (config, seed, path, ov))
                meta[path] = dict(mapper=name, learner=learner, seed=seed, variant=variant, room=label,
                                  room_file=str(room), source=src)
    check_jobs(jobs)
    done = run_jobs(jobs, evaluate=False, workers=workers, progress=progress, batch=batch)
    by_run = {r["run"]: r for r in done}
    if batch is not None and batch > 1:  # --sequential: each run's tests one after another, below
        _tests_together([(path, m["room_file"]) for path, m in meta.items()]
                        + [pair for path, m in meta.items() if m["variant"].startswith("moved")
                           for pair in ((path, "training"), (m["source"], "training"))], batch)
    results = []
    for path, m in meta.items():
        s = by_run[path]
        cfg = RunDir(path).read_config()
        row = {**m, "converged": s["converged"], "learning_time_min": s.get("learning_time_min"),
               "minutes": s["minutes"], "failures": _failures(s),
               "local_problems": s.get("local_problems"), "generations": s.get("generations"),
               "room_failures_per_10min": _test(path, m["room_file"])["failures_per_10min"]}
        if m["variant"].startswith("moved"):
            row["training_failures_per_10min"] = _test(path, "training")["failures_per_10min"]
            row["source_training_failures_per_10min"] = _test(m["source"], "training")["failures_per_10min"]
            q_new, q_old = _q(path), _q(m["source"])
            row["q_changed"] = None if q_new is None or q_old is None else float((q_new != q_old).double().mean())
        row["curve"] = _failure_curve(path, cfg.env.control_period)
        results.append(row)
    wall = time.perf_counter() - t0
    cfg = RunDir(next(iter(meta))).read_config() if meta else RunConfig()
    return _write_report(out, results, dict(profile=profile, test_seed=test_seed, rooms=[load_world(r).name for r in room_files],
                                            seeds=list(seed_range), mappers=[n for n, _ in named], proof_seeds=proof_seeds,
                                            adapt_steps=cfg.convergence.max_steps, window=cfg.convergence.window,
                                            period=cfg.env.control_period, test_minutes=cfg.test.minutes, reheat=REHEAT,
                                            adapt_overrides=list(adapt_overrides), wall_s=wall))




def _groups(results: list[dict]) -> dict[tuple, list[dict]]:
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        groups.setdefault((r["mapper"], r["learner"], r["variant"]), []).append(r)
    return groups


def _tag(mapper: str) -> str:
    return "" if mapper in (PAPER, RAW) else f" ({mapper})"


def _label(mapper: str, learner: str, variant: str) -> str:
    what = {"moved": "moved", "moved-reheat": "moved, reheating", "scratch": "from scratch"}[variant]
    return f"{learner_info(learner).display} {what}" + ("" if mapper in (PAPER, RAW) else f" ({mapper})")


def adaptation_table(results: list[dict], info: dict) -> str:
    """The Markdown report: overall rows per mapper x learner x variant, then the time to converge room by room."""
    n_rooms = len(info["rooms"])
    lines = ["# Adaptation: learning on after the robot is moved to a room it never saw\n",
             f"{len(results)} runs in {n_rooms} rooms of the held-out suite of seed {info['test_seed']} (proved with "
             f"{info['proof_seeds']} noise seed(s)); sources trained in the training world, seeds "
             f"{info['seeds'][0]}-{info['seeds'][-1]}; {info['profile']} sonar; each run in a room converges after "
             f"{steps_to_minutes(info['window'], info['period']):g} simulated minutes clean there or stops at "
             f"{steps_to_minutes(info['adapt_steps'], info['period']):g} min ({info['adapt_steps']} steps); reheating: "
             f"boltzmann.reheat={info['reheat']:g}; wall {info['wall_s'] / 60:.1f} min. Learning time: robot minutes in "
             f"the room, mean over converged runs; failures: on the way (GA + RL: its greedy failures and its chromosomes'); tests: protocol "
             f"§7, {info['test_minutes']:g} min from every start pose.\n",
             "| learner | start | converged | learning time (min) | minutes used | failures on the way | GA generations "
             "| Q-values changed | room test: failures / 10 min | training world after: failures / 10 min (before) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    groups = _groups(results)
    for (mapper, learner, variant), rows in groups.items():
        conv = [r for r in rows if r["converged"]]
        moved = variant.startswith("moved")
        after = cell(mean_or_none(r.get("training_failures_per_10min") for r in rows)) + \
            f" ({cell(mean_or_none(r.get('source_training_failures_per_10min') for r in rows))})" if moved else "–"
        lines.append(f"| {learner_info(learner).display}{_tag(mapper)} | {variant} | {len(conv)}/{len(rows)} "
                     f"| {cell(mean_or_none(r['learning_time_min'] for r in conv))} | {cell(mean_or_none(r['minutes'] for r in rows))} "
                     f"| {cell(mean_or_none(r['failures'] for r in rows))} | {cell(mean_or_none(r['generations'] for r in rows))} "
                     f"| {cell(mean_or_none(r.get('q_changed') for r in rows), '{:.1%}')} "
                     f"| {cell(mean_or_none(r['room_failures_per_10min'] for r in rows))} | {after} |")
    lines += ["", "Robot minutes to converge, room by room (converged runs / runs in brackets):", "",
              "| learner | start | " + " | ".join(info["rooms"]) + " |", "|---|---|" + "---|" * n_rooms]
    for (mapper, learner, variant), rows in groups.items():
        cells = []
        for room in info["rooms"]:
            here = [r for r in rows if r["room"] == room]
            conv = [r["learning_time_min"] for r in here if r["converged"]]
            cells.append(f"{cell(mean_or_none(conv))} ({len(conv)}/{len(here)})")
        lines.append(f"| {learner_info(learner).display}{_tag(mapper)} | {variant} | " + " | ".join(cells) + " |")
    lines += ["", _claim(groups)]
    return "\n".join(lines) + "\n"


def _budget_time(rows: list[dict]) -> float | None:
    """Mean robot minutes of ``rows``, a run that did not converge counting its whole budget (a lower
    bound of its time, so that a trapped learner counts)."""
    return mean_or_none(r["learning_time_min"] if r["converged"] else r["minutes"] for r in rows)


def _claim(groups: dict) -> str:
    """The paper's claim against what was measured: GA + RL moved vs TTD moved (and vs GA + RL from scratch)."""
    def time_of(key):
        rows = groups.get(key, [])
        return _budget_time(rows), rows

    parts = []
    for mapper in dict.fromkeys(k[0] for k in groups if k[0] != RAW):
        garl, g_rows = time_of((mapper, "ga_rl", "moved"))
        ttd, t_rows = time_of((mapper, "ttd", "moved"))
        scratch, _ = time_of((mapper, "ga_rl", "scratch"))
        if garl is None or ttd is None:
            continue
        prefix = "" if mapper == PAPER else mapper + ": "
        g_conv, t_conv = (sum(1 for r in rows if r["converged"]) for rows in (g_rows, t_rows))
        if not g_conv and not t_conv:  # no time to adapt was measured: the budgets alone would compare equal
            parts.append(f"{prefix}none converged (GA + RL moved 0/{len(g_rows)}, TTD moved 0/{len(t_rows)} runs, "
                         f"each within its budget of {mean_or_none(r['minutes'] for r in g_rows + t_rows):.1f} robot min): "
                         f"no adaptation time to compare.")
            continue
        rooms = list(dict.fromkeys(r["room"] for r in g_rows))
        in_room = lambda rows, room: [r for r in rows if r["room"] == room]  # noqa: E731
        faster_rooms = sum(1 for room in rooms
                           if 3 * (_budget_time(in_room(g_rows, room)) or 0) <= (_budget_time(in_room(t_rows, room)) or 0))
        parts.append(f"{prefix}GA + RL moved adapts in {garl:.1f} robot min ({g_conv}/{len(g_rows)} converged) against "
                     f"TTD moved {ttd:.1f} ({t_conv}/{len(t_rows)}; TTD / GA + RL {ttd / garl:.2f}; a run that did not "
                     f"converge counts its whole budget), at least 3x faster in {faster_rooms} of {len(rooms)} rooms"
                     + (f"; GA + RL from scratch there {scratch:.1f}." if scratch is not None else "."))
    claim = ("The paper (§5.2): once Boltzmann TTD has cooled it acts almost greedily and is trapped where its "
             "policy fails; GA + RL's random chromosomes start the search again. Measured: ")
    return claim + (" ".join(parts) if parts else "no pair of moved GA + RL and TTD runs.")


def _figure(results: list[dict], path: Path) -> Path:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.8))
    for (mapper, learner, variant), rows in _groups(results).items():
        horizon = max(max(m for m, _ in r["curve"]) for r in rows)
        grid = np.linspace(0.0, horizon, 200)
        ys = []
        for r in rows:
            xs, vs = np.array([c[0] for c in r["curve"]]), np.array([c[1] for c in r["curve"]])
            idx = np.searchsorted(xs, grid, side="right") - 1
            ys.append(vs[np.clip(idx, 0, len(vs) - 1)])
        ax.plot(grid, np.mean(ys, axis=0), label=_label(mapper, learner, variant),
                linestyle="--" if variant == "scratch" else "-")
    ax.set_xlabel("robot minutes after the move (in the new room)")
    ax.set_ylabel("failures so far (mean over runs)")
    ax.set_title("Learning on in rooms never seen: failures after the move")
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def _write_report(out: Path, results: list[dict], info: dict) -> Path:
    path = out / "adaptation.md"
    atomic_write_text(out / "adaptation.json", json.dumps({**info, "runs": results}, indent=2))
    _figure(results, out / "adaptation.png")
    atomic_write_text(path, adaptation_table(results, info))
    return path
