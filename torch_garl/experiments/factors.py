"""``torch-garl experiment factors``: one factor at a time from the defaults, for TTD and GA + RL.

Each *level* of a factor is a set of config overrides applied to the learners it concerns (the GA's
own factors to GA + RL only, the Boltzmann temperature to TTD only, the shared protocol to both).
Every level runs its learners over the same seeds; the default row is shared by every factor.
Runs live in ``OUT/runs/LEVEL/LEARNER-SEED`` and a finished run there is reused when it was made
with the same settings (as in :func:`~torch_garl.experiments.compare.compare`). The report (``factors.md``,
``factors.json``, ``factors.csv``, ``factors.png``) lists every row that ran, the bad ones too, and
``robot_time.md`` / ``problems/`` show where the GA + RL runs' robot time went (local problems by
outcome, steps per problem, greedy steps between problems, the places problems arise).
"""

from __future__ import annotations

import csv
import json
import math
import re
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

from ..config import COMPARE_BATCH
from ..errors import ConfigError
from ..files.runs import RunDir
from ..learners.garl import OUTCOMES, PROBLEMS_FILE
from ..perception.build import build_default_som
from ..reports.render import pyplot, save_figure
from ..sim.nomad import steps_to_minutes
from ..sim.world import load_world
from .compare import check_jobs, run_jobs

__all__ = ["Level", "FACTORS", "LEARNERS", "levels", "run_factors", "read_problems", "robot_time_table",
           "problems_figure"]

LEARNERS = ("ttd", "ga_rl")
GA = ("ga_rl",)
TTD = ("ttd",)
BOTH = LEARNERS


@dataclass(frozen=True)
class Level:
    """One row of the study: ``factor`` at ``value`` (a label), made by ``overrides`` on ``learners``."""

    factor: str
    value: str
    overrides: tuple[str, ...]
    learners: tuple[str, ...]

    @property
    def key(self) -> str:
        """The row's folder name under ``OUT/runs``."""
        return "default" if self.factor == "default" else re.sub(r"[^A-Za-z0-9_.=+-]", "_", f"{self.factor}={self.value}")


# factor -> (learners, [(value label, overrides)]); the defaults are those of configs/ttd.yaml and ga_rl.yaml.
# A value "som:NAME" stands for a SOM the study builds itself (see _SOMS).
FACTORS: dict[str, tuple[tuple[str, ...], list[tuple[str, list[str]]]]] = {
    "ga.replay": (GA, [(str(n), [f"ga.replay={n}"]) for n in (1, 3, 10)]),
    "ga.open_steps": (GA, [("0 (all open)", ["ga.open_steps=0"])] + [(str(k), [f"ga.open_steps={k}"]) for k in (10, 20)]),
    "ga.solve_steps": (GA, [(str(n), [f"ga.solve_steps={n}"]) for n in (50, 200, 400)]),
    "ga.patience": (GA, [(str(n), [f"ga.patience={n}"]) for n in (3, 10)]),
    "ga.population": (GA, [("10 (3 random)", ["ga.population=10", "ga.n_random=3"]),
                           ("40 (12 random)", ["ga.population=40", "ga.n_random=12"])]),
    "ga.n_random": (GA, [(str(n), [f"ga.n_random={n}"]) for n in (2, 10)]),
    "ga.confirm": (GA, [("true", ["ga.confirm=true"])]),
    "ga.passes": (GA, [("2", ["ga.passes=2"])]),
    "ga.rank_bred": (GA, [("true", ["ga.rank_bred=true"])]),
    "ga.elite": (GA, [(str(n), [f"ga.elite={n}"]) for n in (1, 3)]),
    "env.profile": (BOTH, [("ideal", ["env.profile=ideal"])]),
    "env.failure_k": (BOTH, [(str(k), [f"env.failure_k={k}"]) for k in (2, 5)]),
    "env.restart_back": (BOTH, [(str(n), [f"env.restart_back={n}"]) for n in (5, 20)]),
    "reward band": (BOTH, [("0.30-0.75 m", ["env.d_right_min=0.30", "env.d_right_max=0.75"]),
                           ("0.20-1.20 m", ["env.d_right_min=0.20", "env.d_right_max=1.20"])]),
    "env.actions_deg": (BOTH, [("5 (±20, ±40)", ["env.actions_deg=[-40,-20,0,20,40]"]),
                               ("7 (±15, ±30, ±45)", ["env.actions_deg=[-45,-30,-15,0,15,30,45]"])]),
    "Q initial range": (BOTH, [("[-0.1, 0)", ["ttd.q_low=-0.1"]), ("[-2, -1)", ["ttd.q_low=-2.0", "ttd.q_high=-1.0"])]),
    "boltzmann.t0": (TTD, [(str(t), [f"boltzmann.t0={t}"]) for t in (0.3, 3.0)]),
    "som": (BOTH, [("data seed 1", ["som=som:seed1"]), ("50,000 readings", ["som=som:50k"])]),
    "env.world": (BOTH, [("corridor", ["env.world=corridor"])]),
}

# SOMs the study builds into OUT/soms/NAME.pt: NAME -> build_default_som keywords
_SOMS = {"seed1": {"steps": 20000, "seed": 1}, "50k": {"steps": 50000, "seed": 0}}


def levels(factors: list[str] | None = None) -> list[Level]:
    """The default row, then every level of ``factors`` (default: all of :data:`FACTORS`, in order)."""
    names = list(FACTORS) if not factors else factors
    unknown = [f for f in names if f not in FACTORS]
    if unknown:
        raise ConfigError(f"experiment factors: unknown factor(s) {', '.join(map(repr, unknown))}; "
                          f"known: {', '.join(FACTORS)}")
    rows = [Level("default", "", (), LEARNERS)]
    for name in names:
        learners, values = FACTORS[name]
        rows += [Level(name, value, tuple(ov), learners) for value, ov in values]
    return rows


def _resolve_soms(overrides: tuple[str, ...], out: Path) -> list[str]:
    """``som=som:NAME`` -> ``som=OUT/soms/NAME.pt``, building that SOM once."""
    resolved = []
    for o in overrides:
        if o.startswith("som=som:"):
            name = o.split(":", 1)[1]
            path = out / "soms" / f"{name}.pt"
            if not path.exists():
                path.parent.mkdir(parents=True, exist_ok=True)
                build_default_som(path, **_SOMS[name])
            o = f"som={path}"
        resolved.append(o)
    return resolved


FIRST_SEED = 100  # the study's seeds are disjoint from the paper experiment's (0-18): defaults are not tuned on them


def run_factors(out: str | Path = "reports/factors", factors: list[str] | None = None, seeds: int = 10,
                learners: tuple[str, ...] = LEARNERS, overrides: list[str] = (), workers: int | None = None,
                backend: str = "process", address: str | None = None, progress=None,
                first_seed: int = FIRST_SEED, batch: int | None = COMPARE_BATCH) -> Path:
    """Run (or reuse) every level's learners over seeds ``first_seed`` .. ``first_seed + seeds`` − 1
    and write the report; returns the path of ``factors.md``. ``overrides`` apply to every run (e.g. a
    smaller budget). The default first seed, 100, keeps the study off the paper experiment's seeds
    0-18, so that a default chosen by the study is judged there on seeds it was not chosen on.

    ``batch``: the new and stopped runs of a TTD, GA + RL or DQN config (and overrides) go as batched envs of at most that many
    robots, each run the run it is alone (:func:`~torch_garl.experiments.compare.run_batch`); None
    (``--sequential``) runs one seed after another.
    A level's seeds of one learner go together."""
    out = Path(out)
    rows = [lv for lv in levels(factors) if set(lv.learners) & set(learners)]
    jobs, where = [], {}
    for lv in rows:
        extra = _resolve_soms(lv.overrides, out)
        for learner in lv.learners:
            if learner not in learners:
                continue
            for seed in range(first_seed, first_seed + seeds):
                path = str(out / "runs" / lv.key / f"{learner}-{seed}")
                jobs.append((learner, seed, path, [*overrides, *extra]))
                where[path] = lv
    check_jobs(jobs)
    t0 = time.perf_counter()
    results = run_jobs(jobs, workers=workers, backend=backend, address=address, progress=progress, batch=batch)
    wall = time.perf_counter() - t0
    for r in results:
        lv = where[r["run"]]
        r["factor"], r["value"] = lv.factor, lv.value
    order = {j[2]: i for i, j in enumerate(jobs)}
    results.sort(key=lambda r: order[r["run"]])
    return write_report(results, rows, out, wall, range(first_seed, first_seed + seeds))


def _stats(rs: list[dict]) -> dict:
    times = [r["learning_time_min"] for r in rs if r["converged"]]
    at_budget = [r["learning_time_min"] if r["converged"] else r["minutes"] for r in rs]
    return {"runs": len(rs), "converged": len(times),
            "mean": statistics.fmean(times) if times else math.nan,
            "median": statistics.median(times) if times else math.nan,
            "std": statistics.stdev(times) if len(times) > 1 else math.nan,
            "mean_all": statistics.fmean(at_budget) if at_budget else math.nan,
            "wall_s": statistics.fmean(r["wall_s"] for r in rs) if rs else math.nan}


def table_rows(results: list[dict], rows: list[Level]) -> list[dict]:
    """Per level: each learner's statistics, and TTD / GA + RL (mean over converged runs, and
    counting runs that did not converge at their budget). A level of one learner is set against
    the other learner's default row."""
    by = {}
    for r in results:
        by.setdefault((r["factor"], r["value"], r["config"]), []).append(r)
    default = {c: _stats(by.get(("default", "", c), [])) for c in LEARNERS}
    out = []
    for lv in rows:
        stats = {c: _stats(by[(lv.factor, lv.value, c)]) for c in LEARNERS if (lv.factor, lv.value, c) in by}
        if not stats:
            continue
        t, g = stats.get("ttd", default["ttd"]), stats.get("ga_rl", default["ga_rl"])
        ratio = lambda a, b: a / b if b and not math.isnan(a) and not math.isnan(b) else math.nan  # noqa: E731
        out.append({"factor": lv.factor, "value": lv.value, "learners": list(stats), **{
            f"{c}_{k}": v for c, s in stats.items() for k, v in s.items()},
            "ratio": ratio(t["mean"], g["mean"]), "ratio_all": ratio(t["mean_all"], g["mean_all"])})
    return out


def _f(x, d=1) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{d}f}"


def markdown(table: list[dict]) -> str:
    head = ("| factor | value | TTD runs (conv.) | TTD mean | median | std | GA + RL runs (conv.) | GA + RL mean "
            "| median | std | TTD / GA + RL | ... at budget |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in table:
        cells = [r["factor"], r["value"] or "(defaults)"]
        for c in LEARNERS:
            if f"{c}_runs" in r:
                cells += [f"{r[f'{c}_runs']} ({r[f'{c}_converged']})", _f(r[f"{c}_mean"]), _f(r[f"{c}_median"]),
                          _f(r[f"{c}_std"])]
            else:
                cells += ["default row", "", "", ""]
        cells += [_f(r["ratio"], 2), _f(r["ratio_all"], 2)]
        lines.append("| " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n"


def read_problems(run: str | Path) -> list[dict]:
    """The local problems of a GA + RL run (``problems.csv``), numbers as floats, outcome by name."""
    path = Path(run) / PROBLEMS_FILE
    if not path.exists():
        return []
    with path.open() as f:
        return [{k: (v if k == "outcome" else float(v)) for k, v in row.items()} for row in csv.DictReader(f)]


def robot_time_table(results: list[dict]) -> list[dict]:
    """Per level, over its GA + RL runs: local problems per run, the share of robot time spent in
    GA generations, steps per problem by outcome, greedy steps between problems, recurrences."""
    rows = {}
    for r in results:
        if r["config"] != "ga_rl":
            continue
        probs = read_problems(r["run"])
        row = rows.setdefault((r["factor"], r["value"]), {"runs": 0, "problems": 0, "ga_steps": 0, "steps": 0,
                                                            "greedy_run": 0.0, "recurrent": 0,
                                                            **{f"n_{o}": 0 for o in OUTCOMES},
                                                            **{f"steps_{o}": 0.0 for o in OUTCOMES}})
        row["runs"] += 1
        row["steps"] += r["steps"]
        row["ga_steps"] += r.get("ga_steps", 0)
        for p in probs:
            row["problems"] += 1
            row["greedy_run"] += p["greedy_run"]
            row["recurrent"] += int(p["recurrent"])
            row[f"n_{p['outcome']}"] += 1
            row[f"steps_{p['outcome']}"] += p["ga_steps"]
    out = []
    for (factor, value), row in rows.items():
        n = max(row["problems"], 1)
        out.append({"factor": factor, "value": value, "runs": row["runs"],
                    "problems_per_run": row["problems"] / max(row["runs"], 1),
                    "ga_share": row["ga_steps"] / max(row["steps"], 1),
                    "greedy_between": row["greedy_run"] / n, "recurrent_share": row["recurrent"] / n,
                    **{f"share_{o}": row[f"n_{o}"] / n for o in OUTCOMES[1:]},
                    **{f"steps_per_{o}": (row[f"steps_{o}"] / row[f"n_{o}"]) if row[f"n_{o}"] else math.nan
                       for o in OUTCOMES[1:]}})
    return out


def robot_time_markdown(table: list[dict]) -> str:
    solved = OUTCOMES[1:]
    head = ("| factor | value | runs | local problems / run | robot time in GA | greedy steps before a problem "
            "| recurrent (< 0.5 m) | " + " | ".join(f"{o}: share, steps" for o in solved) + " |\n|"
            + "---|" * (7 + len(solved)) + "\n")
    lines = [f"| {r['factor']} | {r['value'] or '(defaults)'} | {r['runs']} | {_f(r['problems_per_run'])} "
             f"| {r['ga_share']:.0%} | {_f(r['greedy_between'])} | {r['recurrent_share']:.0%} | "
             + " | ".join(f"{r[f'share_{o}']:.0%}, {_f(r[f'steps_per_{o}'], 0)}" for o in solved) + " |"
             for r in table]
    return head + "\n".join(lines) + "\n"


def problems_figure(run: str | Path, out: str | Path) -> Path | None:
    """Where one GA + RL run's robot time went: local problems over robot time (GA steps each,
    coloured by outcome) and the places they arose in the world."""
    probs = read_problems(run)
    if not probs:
        return None
    plt = pyplot()
    colours = {"greedy": "tab:green", "bred": "tab:blue", "random": "tab:orange", "given_up": "tab:red",
               "open": "tab:gray"}
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 4.8), gridspec_kw={"width_ratios": [1.2, 1]})
    env = RunDir(run).read_config().env
    for o, c in colours.items():
        ps = [p for p in probs if p["outcome"] == o]
        if ps:
            ax.bar([steps_to_minutes(p["step"], env.control_period) for p in ps], [p["ga_steps"] for p in ps], width=0.6, color=c,
                   label=f"solved by {o}" if o in ("greedy", "bred", "random") else o.replace("_", " "))
            bx.scatter([p["x"] for p in ps], [p["y"] for p in ps], color=c, s=18, zorder=3)
    ax.set_xlabel("robot time at the local problem (simulated minutes)")
    ax.set_ylabel("GA robot-steps spent on it")
    ax.legend(fontsize=8)
    ax.set_title(f"{Path(run).parent.name}/{Path(run).name}: {len(probs)} local problems")
    for seg in load_world(env.world).segments:
        bx.plot(seg[[0, 2]], seg[[1, 3]], color="black", lw=1.5)
    bx.set_aspect("equal")
    bx.set_title("where they arose (restart poses)")
    return save_figure(fig, out)


def _plot(table: list[dict], path: Path) -> Path:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(13, 0.9 + 0.32 * len(table)), sharey=True)
    labels = [f"{r['factor']} = {r['value']}" if r["value"] else "defaults" for r in table]
    ys = list(range(len(table)))[::-1]
    for ax, c, name in zip(axes, LEARNERS, ("TTD(λ, m), Boltzmann", "GA + RL")):
        for y, r in zip(ys, table):
            if f"{c}_mean" in r and not math.isnan(r[f"{c}_mean"]):
                err = 0 if math.isnan(r[f"{c}_std"]) else r[f"{c}_std"]
                ax.errorbar(r[f"{c}_mean"], y, xerr=err, fmt="o", color="tab:blue" if r["value"] else "black",
                            capsize=3)
                ax.annotate(f"{r[f'{c}_converged']}/{r[f'{c}_runs']}", (r[f"{c}_mean"], y), xytext=(6, 4),
                            textcoords="offset points", fontsize=7)
        ax.set_title(f"{name}: mean learning time ± std (converged / runs)")
        ax.set_xlabel("simulated minutes")
        ax.set_xlim(left=0)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(ys, labels, fontsize=8)
    return save_figure(fig, path)


def write_report(results: list[dict], rows: list[Level], out: Path, wall: float, seeds: range) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    table = table_rows(results, rows)
    (out / "factors.json").write_text(json.dumps({"rows": table, "runs": results}, indent=2, default=str))
    keys = ["factor", "value", "config", "seed", "converged", "learning_time_min", "minutes", "steps", "wall_s", "run"]
    lines = [",".join(keys)] + [",".join(f'"{r.get(k, "")}"' if k in ("factor", "value") else str(r.get(k, ""))
                                         for k in keys) for r in results]
    (out / "factors.csv").write_text("\n".join(lines) + "\n")
    _plot(table, out / "factors.png")
    robot = robot_time_table(results)
    (out / "robot_time.md").write_text(robot_time_markdown(robot))
    for r in results:  # one figure per GA + RL run of the default row
        if r["config"] == "ga_rl" and r["factor"] == "default":
            problems_figure(r["run"], out / "problems" / f"ga_rl-{r['seed']}.png")
    made = sum(1 for r in results if not r.get("reused"))
    text = ("# Factor study: one factor at a time from the defaults\n\n"
            f"{len(results)} runs ({made} made now, {len(results) - made} reused), seeds {seeds[0]}-{seeds[-1]}, "
            f"wall {wall / 60:.1f} min. Learning time in simulated minutes, means over converged runs; "
            "'at budget' counts a run that did not converge at the minutes it used. A row of one learner is "
            "set against the other's default row. Every row that ran is listed.\n\n"
            + markdown(table) + "\n![factors](factors.png)\n\n## Where GA + RL's robot time goes\n\n"
            + robot_time_markdown(robot) + "\nPer-run figures of the default row: `problems/`.\n")
    path = out / "factors.md"
    path.write_text(text)
    return path
