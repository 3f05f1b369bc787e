"""``torch-garl experiment paper``: every learner of the paper's table (and today's DQN baseline)
over seeds, every final policy tested, and a report with tables and figures made from the runs.

A TTD or GA + RL learner's seeds run as one batched env (``--batch``; ``--sequential``: one after
another), and a batch's final policies are tested together in the testing and training worlds
(:func:`~torch_garl.reports.evaluate.evaluate_runs`); DQN's run and are tested one after another;
either way the same runs, the same tests and the same report but for wall times."""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

import numpy as np

from ..config import COMPARE_BATCH
from ..files.runs import RunDir
from ..reports.evaluate import render_run
from ..reports.render import pyplot, save_figure
from ..sim.nomad import steps_to_minutes
from .compare import compare, stats_table

__all__ = ["PAPER", "DEFAULT_SEEDS", "run_paper"]

# protocol §9: the paper's results (learner -> (label, runs, mean learning time in minutes))
PAPER = {
    "ttd": ("TTD(λ, m), Boltzmann", 6, 97.5),
    "ga_rl": ("GA + RL", 19, 25.15),
    "ga_rl_advice1": ("GA + RL + advice1 (α = 1.0)", None, 35.68),
    "ga_rl_advice2": ("GA + RL + advice2 (α = 1.7)", None, 24.12),
    "dqn": ("TorchRL DQN, raw sonar (not in the paper)", None, None),
}
DEFAULT_SEEDS = {"ttd": 6, "ga_rl": 19, "ga_rl_advice1": 10, "ga_rl_advice2": 10, "dqn": 3}
# --quick, a smoke run of the whole pipeline in about two minutes on a 2-core machine (issue 31): budgets of
# 100 simulated minutes (20 for DQN) and tests of 5 minutes per start pose, not the protocol's 10
QUICK_TEST = ["test.minutes=5"]
QUICK_OVERRIDES = ["convergence.max_steps=20000", *QUICK_TEST]
QUICK_DQN_OVERRIDES = ["convergence.max_steps=4000", "dqn.warmup=200", *QUICK_TEST]


def _fmt(x, digits=1) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def run_paper(out: str | Path = "reports/paper", seeds: dict[str, int] | None = None, quick: bool = False,
              workers: int | None = None, backend: str = "process", address: str | None = None,
              progress=None, overrides=(), batch: int | None = COMPARE_BATCH) -> Path:
    """Run (or reuse) every learner's seeds, test every final policy, write ``report.md``.

    ``overrides`` (key=value) apply to every learner's config, after the ``quick`` budgets (so
    ``convergence.max_steps=100`` wins over ``--quick``'s); the report lists them.

    Runs go to ``out/runs/NAME-SEED``; a finished run there is reused only if it was made with the
    settings asked for now (``quick`` included). One made with others, e.g. by an earlier ``--quick``
    into the same ``out``, is refused with a :class:`~torch_garl.errors.RunDirError` naming it and the
    differing keys (see :mod:`torch_garl.experiments.compare`): use another ``out`` or delete those runs.
    The report says how many runs this invocation made and how many it reused.

    ``batch``: the new and stopped runs of a TTD, GA + RL or DQN config (and overrides) go as batched envs of at most that many
    robots, each run the run it is alone (:func:`~torch_garl.experiments.compare.run_batch`); None
    (``--sequential``) runs one seed after another."""
    out = Path(out)
    seeds = dict(DEFAULT_SEEDS if not quick else {k: 2 for k in DEFAULT_SEEDS}, **(seeds or {}))
    configs = [c for c in PAPER if seeds.get(c, 0) > 0]
    extra = list(overrides)
    per_config = {c: (list(QUICK_OVERRIDES) if quick else []) + extra for c in configs}
    if "dqn" in per_config and quick:
        per_config["dqn"] = list(QUICK_DQN_OVERRIDES) + extra
    t0 = time.perf_counter()
    results = compare(configs, {c: seeds[c] for c in configs}, out, workers=workers, overrides=per_config,
                      evaluate=True, backend=backend, address=address, progress=progress,
                      batch=batch)
    wall = time.perf_counter() - t0
    figures = _figures(results, out)
    report = _report(results, out, figures, wall, quick, extra)
    path = out / "report.md"
    path.write_text(report)
    return path


def _figures(results: list[dict], out: Path) -> dict[str, str]:
    figs = {"box": "learning_times.png"}  # drawn by compare's write_report from the same results
    figs["curves"] = _learning_curves(results, out / "learning_curves.png")
    figs.update(_trajectories(results, out))
    return figs


def _learning_curves(results: list[dict], path: Path) -> str:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    grid = np.linspace(0, max((r["minutes"] for r in results), default=1.0), 200)
    for k, cfg in enumerate(dict.fromkeys(r["config"] for r in results)):
        curves = []
        for r in (x for x in results if x["config"] == cfg):
            run = RunDir(r["run"])
            rows = run.metric("train/greedy_run")
            if not rows:
                continue
            t = steps_to_minutes(np.array([s for s, _ in rows]), run.read_config().env.control_period)
            best = np.maximum.accumulate(np.array([v for _, v in rows]))
            curves.append(np.interp(grid, t, best, left=0.0, right=best[-1]))
        if not curves:
            continue
        c = np.stack(curves)
        colour = f"C{k}"
        ax.plot(grid, np.median(c, 0), color=colour, lw=2, label=f"{Path(cfg).stem} (median of {len(c)})")
        ax.fill_between(grid, np.percentile(c, 25, 0), np.percentile(c, 75, 0), color=colour, alpha=0.15)
    ax.axhline(2000, color="0.4", ls="--", lw=1)
    ax.text(grid[-1], 2000, "convergence (10 min)", ha="right", va="bottom", fontsize=8, color="0.3")
    ax.set_xlabel("learning time (simulated minutes)")
    ax.set_ylabel("longest greedy run so far (steps)")
    ax.set_title("Learning curves: the greedy policy's longest failure-free run")
    ax.legend(fontsize=8)
    return save_figure(fig, path).name


def _trajectories(results: list[dict], out: Path) -> dict[str, str]:
    """A final GA + RL policy (the run of median learning time) in the training and testing worlds."""
    runs = sorted((r for r in results if Path(r["config"]).stem == "ga_rl" and r["converged"]),
                  key=lambda r: r["learning_time_min"])
    if not runs:
        runs = [r for r in results if r["converged"]]
    if not runs:
        return {}
    r = runs[len(runs) // 2]
    figs = {}
    for world in ("training", "testing"):
        name = f"trajectory_{world}.png"
        render_run(r["run"], out / name, world=world)
        figs[f"traj_{world}"] = name
    figs["traj_run"] = r["run"]
    return figs


def _made_reused(results: list[dict]) -> str:
    reused = sum(1 for r in results if r.get("reused"))
    if not reused:
        return f"it made all {len(results)} runs"
    return (f"it made {len(results) - reused} of the {len(results)} runs and reused {reused} finished with the same "
            "settings by an earlier invocation (their learning is not in this wall time)")


def _report(results: list[dict], out: Path, figs: dict, wall: float, quick: bool, overrides=()) -> str:
    rows = {Path(r["config"]).stem: r for r in stats_table(results)}
    ttd_mean = rows.get("ttd", {}).get("mean", math.nan)
    lines = ["# torch_garl: the paper's experiment", ""]
    lines += ["| learner | runs | converged | mean learning time (min) | median | std | paper: runs | paper: mean (min) "
              "| TTD / learner (ours) | TTD / learner (paper) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for key, (label, p_runs, p_mean) in PAPER.items():
        if key not in rows:
            continue
        s = rows[key]
        ours = ttd_mean / s["mean"] if s["converged"] and not math.isnan(ttd_mean) else math.nan
        theirs = 97.5 / p_mean if p_mean else math.nan
        lines.append(f"| {label} | {s['runs']} | {s['converged']} | {_fmt(s['mean'])} | {_fmt(s['median'])} | "
                     f"{_fmt(s['std'])} | {p_runs or '–'} | {_fmt(p_mean, 2) if p_mean else '–'} | {_fmt(ours, 2)} | "
                     f"{_fmt(theirs, 2)} |")
    lines += ["", f"Learning time: all steps in the training world until the greedy policy ran 10 simulated minutes "
              "without a failure (those 10 minutes included), × 0.3 s; means are over converged runs "
              "(runs that did not converge within the budget are counted in the `converged` column and listed below). "
              f"Wall time of this invocation: {wall / 60:.1f} min; {_made_reused(results)}; the runs' own wall time "
              f"(as each was made) adds up to {sum(r['wall_s'] for r in results) / 60:.1f} min of one core"
              f"{' (--quick: 2 seeds each, smaller budgets and shorter tests)' if quick else ''}"
              f"{'; overrides of every run: ' + ' '.join(f'`{o}`' for o in overrides) if overrides else ''}.", ""]
    nc = [r for r in results if not r["converged"]]
    if nc:
        lines += ["Not converged: " + ", ".join(f"{Path(r['config']).stem} seed {r['seed']} ({r['minutes']:.0f} min used)"
                                                  for r in nc), ""]
    minutes = sorted({r["test"]["minutes_per_start"] for r in results if "minutes_per_start" in r.get("test", {})})
    per_start = " or ".join(f"{m:g}" for m in minutes) or "10"
    lines += [f"## Testing world (protocol §7: the final greedy policy, {per_start} simulated minutes from each start "
              "pose, no learning)",
              "", "| learner | runs tested | failures / 10 min | distinct failure sites | longest clean run (min) "
              "| wall followed | laps per start pose | steps in unvisited states | steps with r = 0 "
              "| mean abs(d_right − D*) (m) | bumper contacts | metres along walls |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, (label, _, _) in PAPER.items():
        tests = [r["test"] for r in results if Path(r["config"]).stem == key and "test" in r]
        if not tests:
            continue
        m = lambda k: statistics.fmean(t[k] for t in tests)  # noqa: E731
        opt = lambda k, f: f.format(statistics.fmean(t[k] for t in tests)) if all(k in t for t in tests) else "–"  # noqa: E731
        lines.append(f"| {label} | {len(tests)} | {m('failures_per_10min'):.2f} | {opt('distinct_failure_sites', '{:.1f}')} | "
                     f"{opt('longest_clean_run_min', '{:.2f}')} | {opt('wall_followed', '{:.0%}')} | "
                     f"{opt('laps_per_start', '{:.2f}')} | {opt('unvisited_state_share', '{:.1%}')} | "
                     f"{m('fraction_r0'):.1%} | {m('mean_abs_d_right_error'):.3f} | {m('bumper_contacts'):.1f} | "
                     f"{m('metres_along_walls'):.0f} |")
    lines += ["", "Means over runs. Failure sites: failure positions clustered with a 1 m radius; wall followed: "
              "the share of the world's wall length on the robot's right within the reward band at some step with "
              "r = 0; laps: turns round the room's most open point; unvisited states: SOM states no training step "
              "visited (`torch_garl.reports.scoring`)."]
    lines += ["", "## Figures", "", f"![learning times]({figs['box']})", "", f"![learning curves]({figs['curves']})", ""]
    if "traj_training" in figs:
        lines += [f"A final GA + RL policy ({figs['traj_run']}) in the training and the testing world:", "",
                  f"![training world]({figs['traj_training']})", "", f"![testing world]({figs['traj_testing']})", ""]
    lines += ["## Raw data", "", "`results.json` and `results.csv` (one row per run), `table.md`, and every run directory "
              "under `runs/` (config, metrics, checkpoint, final policy, test results).", "",
              "## Per run", "", "| learner | seed | converged | learning time (min) | steps | wall s | test failures / 10 min |",
              "|---|---|---|---|---|---|---|"]
    for r in results:
        t = r.get("test", {})
        lines.append(f"| {Path(r['config']).stem} | {r['seed']} | {r['converged']} | {_fmt(r['learning_time_min'])} | "
                     f"{r['steps']} | {r['wall_s']:.1f} | {_fmt(t.get('failures_per_10min'), 2)} |")
    return "\n".join(lines) + "\n"
