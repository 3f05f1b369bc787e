"""Experiments over seeds: ``compare`` runs learners side by side in processes and writes a table
and a box plot; results are read back from the run directories (nothing is typed in by hand)."""

from __future__ import annotations

import json
import math
import os
import statistics
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

from .config import RunConfig, load_config
from .runs import RunDir

__all__ = ["compare", "run_one", "stats_table", "load_results"]


def _config(name: str, seed: int, overrides: list[str]) -> RunConfig:
    cfg = load_config(RunConfig, name, overrides)
    return replace(cfg, seed=seed)


def run_one(config_name: str, seed: int, out: str, overrides: list[str] = (), evaluate: bool = False) -> dict:
    """Run one (config, seed) into ``out`` unless it has finished there already; returns its summary."""
    import torch

    torch.set_num_threads(1)
    os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
    from .train import resume, train

    rd = RunDir(out)
    summary = rd.read_summary() if rd.exists() else None
    if summary is None or summary.get("stopped"):
        summary = resume(out) if rd.exists() else train(_config(config_name, seed, list(overrides)), out)
    if evaluate and not (rd.path / "eval_testing.json").exists():
        from .evaluate import evaluate_run

        evaluate_run(out)
    if evaluate:
        summary = {**summary, "test": json.loads((rd.path / "eval_testing.json").read_text())}
    summary = dict(summary)
    summary["config"] = config_name
    summary["run"] = str(out)
    return summary


def _label(name: str) -> str:
    return Path(name).stem


def _seeds(seeds, config: str) -> list[int]:
    s = seeds.get(config, 0) if isinstance(seeds, dict) else seeds
    return list(range(s)) if isinstance(s, int) else list(s)


def _overrides(overrides, config: str) -> list[str]:
    return list(overrides.get(config, ())) if isinstance(overrides, dict) else list(overrides)


def compare(configs: list[str], seeds, out: str | Path, workers: int | None = None, overrides=(),
            evaluate: bool = False, backend: str = "process", address: str | None = None,
            progress=None) -> list[dict]:
    """Run every config for its seeds (reusing finished runs) and write ``results.json``,
    ``results.csv``, ``table.md`` and ``learning_times.png`` under ``out``.

    ``seeds``: a count (seeds 0 .. N-1), a list, or a dict config -> count / list; ``overrides``: a
    list of key=value for every config, or a dict config -> list. ``backend``: ``process`` (a pool
    of processes on this machine) or ``ray`` (a Ray cluster at ``address``, or a local one).
    """
    out = Path(out)
    jobs = [(c, s, str(out / "runs" / f"{_label(c)}-{s}"), _overrides(overrides, c))
            for c in configs for s in _seeds(seeds, c)]
    for c in configs:  # fail fast on a bad config before starting processes
        _config(c, 0, _overrides(overrides, c))
    results = []
    if backend == "ray":
        from .distributed import run_jobs_ray

        results = run_jobs_ray(jobs, evaluate, address=address, progress=progress)
    else:
        workers = workers or max(1, min(len(jobs), os.cpu_count() or 1))
        if workers == 1:
            for c, s, path, ov in jobs:
                results.append(run_one(c, s, path, ov, evaluate))
                if progress:
                    progress(results[-1])
        else:
            import multiprocessing as mp

            with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
                futures = [pool.submit(run_one, c, s, path, ov, evaluate) for c, s, path, ov in jobs]
                for f in as_completed(futures):
                    results.append(f.result())
                    if progress:
                        progress(results[-1])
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
    from .plots import pyplot, save_figure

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
