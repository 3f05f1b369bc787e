"""``torch-garl experiment corners``: failures by concave corner angle (issue 30's diagnosis).

One kite room per angle (:mod:`torch_garl.worlds.corners`: its only hard feature one concave corner
of that angle at (0, 0)), and per angle:

| row | what |
|---|---|
| the proof's controller | the nearest-echo follower, no learning (the rooms' proofs, noise seeds 0 .. N-1) |
| the clone | the proof's controller cloned onto the config's mapper (:func:`~torch_garl.reports.capacity.capacity`) |
| trained | each config's runs over seeds in its own world (the training world for the shipped configs), tested in every corner room |
| in place | the config learning from scratch in the corner room itself (``convergence.max_steps`` = ``IN_PLACE_STEPS``) |

Failures per 10 min, and the share of them at the corner (within ``CORNER_RADIUS`` of it). The
in-place runs' local problems (GA + RL's ``problems.csv``) say where learning stops: how many lie at
the corner, how many were given up, how many generations each took.

Everything lives under ``OUT``: ``worlds/corners`` (the rooms), ``capacity.json``, ``runs/trained/
LABEL-SEED``, ``runs/in-place/ROOM/LABEL-SEED`` (each reused when made with the same settings, as
:func:`~torch_garl.experiments.compare.compare` does), and the report ``corners.md`` / ``.json`` /
``.png`` (failures against corner angle, a line per policy).
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

from ..config import COMPARE_BATCH, RunConfig, load_config
from ..errors import ConfigError
from ..files.runs import RunDir, atomic_write_text
from ..perception.som import load_som
from ..reports import render
from ..reports.capacity import capacity
from ..reports.evaluate import TEST_VERSION, evaluate_run, evaluate_runs, evaluate_worlds, evaluate_worlds_runs
from ..reports.sites import KINDS, failures_by_kind
from ..sim.nomad import steps_to_minutes
from ..sim.world import load_world, world_files
from ..worlds.corners import ARM, corner_suite, parse_angles
from .compare import cell, check_jobs, mean_or_none, run_jobs

__all__ = ["run_corners", "CORNER_RADIUS", "IN_PLACE_STEPS", "corner_table"]

CORNER_RADIUS = 2.5
"""m: a failure or local problem this near the corner's vertex is "at the corner" (the robot turns
0.73 m / sin(angle / 2) from the vertex: 1.9 m at 45 deg, 1.0 m at 90)."""
IN_PLACE_STEPS = 24000  # 120 simulated minutes: the adaptation experiment's budget
FIRST_SEED = 300  # off the paper's 0-18, the factor study's 100-119 and generality's 200-219
DEFAULT_ANGLES = "45:90:5"
NO_ANGLES = "none"  # --in-place-angles none: learn in place only in --in-place-suite's rooms


def _rooms(out: Path, angles: list[float], profile: str, proof_seeds: int, proof_minutes: float) -> list[dict]:
    """The corner rooms in ``out``/worlds/corners, made once (a folder made otherwise is refused)."""
    folder = out / "worlds" / "corners"
    index = folder / "corners.json"
    if index.exists():
        rooms = json.loads(index.read_text())["rooms"]
        made = ([r["angle_deg"] for r in rooms], {r["proof"]["profile"] for r in rooms},
                {r["proof"]["noise_seeds"] for r in rooms})
        if made != (angles, {profile}, {proof_seeds if profile != "ideal" else 1}):
            raise ConfigError(f"{folder}: holds corner rooms of {made[0]} deg proved with {made[1]} sonar, "
                              f"{made[2]} noise seeds; this experiment wants {angles}, {profile}, {proof_seeds}: "
                              f"use another --out")
        return rooms
    return corner_suite(angles, folder, arm=ARM, minutes=proof_minutes, profile=profile, proof_seeds=proof_seeds)


def _at_corner(sites: list[dict]) -> int:
    return sum(s["failures"] for s in sites if (s["x"] ** 2 + s["y"] ** 2) ** 0.5 <= CORNER_RADIUS)


def _suite_done(run: str, folder: Path, minutes: float) -> dict | None:
    """The run's test in every room of ``folder`` if this test version wrote it for ``minutes``, else None."""
    done = RunDir(run).path / f"eval_worlds_{folder.resolve().name}.json"
    if done.exists():
        report = json.loads(done.read_text())
        if report.get("test_version") == TEST_VERSION and report.get("minutes_per_start") == minutes \
                and all("failure_sites" in r for r in report["per_world"]):
            return report
    return None


def _suite_test(run: str, folder: Path, minutes: float) -> dict:
    """The run's test in every room of ``folder`` (the corner rooms, a held-out suite), reused when this
    test version wrote it for ``minutes``."""
    return _suite_done(run, folder, minutes) or evaluate_worlds(run, folder, minutes=minutes)[0]


def _sites_by_kind(report: dict, folder: Path) -> dict[str, int]:
    """A suite test's failures per kind of wall feature (:mod:`torch_garl.reports.sites`), over its rooms."""
    counts = dict.fromkeys(KINDS, 0)
    for row in report["per_world"]:
        for kind, n in failures_by_kind(load_world(folder / row["file"]), row["failure_sites"]).items():
            counts[kind] += n
    return counts


def _world_done(run: str, world: str, minutes: float) -> dict | None:
    """The run's test in ``world`` for ``minutes`` per start pose if this test version wrote it, else None."""
    rd = RunDir(run)
    cfg = rd.read_config()
    done = rd.eval_file(world, None if minutes == cfg.test.minutes else minutes)
    if done.exists():
        report = json.loads(done.read_text())
        if report.get("test_version") == TEST_VERSION:
            return report
    return None


def _world_test(run: str, world: str, minutes: float) -> dict:
    """The run's test in ``world`` for ``minutes`` per start pose, reused when this test version wrote it."""
    return _world_done(run, world, minutes) or evaluate_run(run, world=world, minutes=minutes, compare_training=False)[0]


def _tests_together(runs: list[str], folders: list[Path], worlds, minutes: float, batch: int) -> None:
    """The trained runs' tests not yet written (every room of each of ``folders``, each of ``worlds``),
    the runs of each in batched envs (:func:`~torch_garl.reports.evaluate.evaluate_worlds_runs`,
    :func:`~torch_garl.reports.evaluate.evaluate_runs`: the files of each test alone), so that the report
    then reuses them."""
    for folder in folders:
        evaluate_worlds_runs([r for r in runs if _suite_done(r, folder, minutes) is None], folder, minutes=minutes,
                             batch=batch)
    for world in worlds:
        evaluate_runs([r for r in runs if _world_done(r, world, minutes) is None], world=world, minutes=minutes,
                      compare_training=False, batch=batch)


def _problems(run: str) -> list[dict]:
    path = RunDir(run).path / "problems.csv"
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def _label(config: str) -> str:
    return Path(config).stem



def run_corners(out: str | Path = "reports/corners", configs=("ga_rl_general",), seeds: int = 5,
                first_seed: int = FIRST_SEED, angles: str = DEFAULT_ANGLES, in_place_seeds: int = 0,
                in_place_angles: str | None = None, minutes: float = 5.0, profile: str = "noisy",
                proof_seeds: int = 3, overrides: list[str] = (), workers: int | None = None,
                progress=None, clone: bool = True, clone_readings: int = 20000, proof_minutes: float = 10.0,
                suites=(), worlds=("testing",), in_place_suite: str | Path | None = None,
                batch: int | None = COMPARE_BATCH) -> Path:
    """Run (or reuse) every part of the corner diagnosis and write ``OUT/corners.md``, ``.json`` and
    ``.png``; returns the report's path. ``configs``: config names or paths, each trained over
    ``seeds`` seeds from ``first_seed`` and tested ``minutes`` per start pose in every corner room;
    ``in_place_seeds`` of each learning from scratch in each room of ``in_place_angles`` (default: every
    angle); ``overrides`` apply to every run; ``clone``: the capacity row (the first config's mapper, cloned
    from ``clone_readings`` readings in the training world); ``proof_minutes``: per start pose of each proof;
    ``suites`` (folders of rooms, e.g. held-out ``worlds generate`` suites) and ``worlds`` (world names):
    every trained run is also tested there, ``minutes`` per start pose (the held-out table); ``in_place_suite``:
    a folder of rooms each config also learns in from scratch (``in_place_seeds`` seeds a room). Every
    in-place run is then tested in the room it learnt in, ``minutes`` per start pose (the table's last
    column: what a user who lets the robot learn in its own room gets).

    ``batch``: the new and stopped runs of a TTD, GA + RL or DQN config (and overrides) go as batched envs of at most that many
    robots, each run the run it is alone (:func:`~torch_garl.experiments.compare.run_batch`); None
    (``--sequential``) runs one seed after another.
    A config's trained seeds go together, and so do its in-place seeds of one room; the
    trained runs' tests (the corner rooms, ``suites``, ``worlds``) go together too, at most ``batch`` runs
    an env (:func:`~torch_garl.reports.evaluate.evaluate_runs`: the same files as one after another)."""
    wanted = parse_angles(angles)
    in_place = [] if in_place_angles == NO_ANGLES else parse_angles(in_place_angles) if in_place_angles else wanted
    if not set(in_place) <= set(wanted):
        raise ConfigError(f"--in-place-angles: {sorted(set(in_place) - set(wanted))} not among --angles {wanted}")
    out = Path(out)
    t0 = time.perf_counter()
    rooms = _rooms(out, wanted, profile, proof_seeds, proof_minutes)
    folder = out / "worlds" / "corners"
    files = {r["angle_deg"]: folder / r["file"] for r in rooms}
    labels = [_label(c) for c in configs]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"experiment corners: two configs of one name in {list(configs)}")
    common = [f"env.profile={profile}", *overrides]
    jobs = [(c, s, str(out / "runs" / "trained" / f"{lab}-{s}"), common)
            for c, lab in zip(configs, labels) for s in range(first_seed, first_seed + seeds)]
    # the rooms to learn in: (label, file, folder under runs/in-place, corner angle or None)
    places = [(f"{a:g}°", files[a], files[a].stem, a) for a in in_place]
    if in_place_suite is not None:
        places += [(f"{Path(in_place_suite).name}/{f.stem}", f, f"{Path(in_place_suite).name}/{f.stem}", None)
                   for f in world_files(in_place_suite)]
    place_jobs = [(c, s, str(out / "runs" / "in-place" / where / f"{lab}-{s}"),
                   [f"env.profile={profile}", f"env.world={f}", f"test.world={f}",
                    f"convergence.max_steps={IN_PLACE_STEPS}", *overrides])  # the caller's overrides win
                  for _, f, where, _ in places for c, lab in zip(configs, labels)
                  for s in range(first_seed, first_seed + in_place_seeds)]
    check_jobs(jobs + place_jobs)
    trained = run_jobs(jobs, evaluate=False, workers=workers, progress=progress, batch=batch)
    placed = (run_jobs(place_jobs, evaluate=False, workers=workers, progress=progress, batch=batch)
              if place_jobs else [])
    by_run = {r["run"]: r for r in trained + placed}

    policies = {"the proof's controller": {r["angle_deg"]: (r["proof"]["failures_per_10min"], None) for r in rooms}}
    info = {"profile": profile, "minutes_per_start": minutes, "arm_m": ARM, "angles": wanted,
            "proof_seeds": proof_seeds, "seeds": list(range(first_seed, first_seed + seeds)), "configs": list(configs),
            "overrides": list(overrides), "corner_radius_m": CORNER_RADIUS,
            "held_out": [Path(f).name for f in suites] + list(worlds),
            "in_place_minutes": None}
    if clone:
        cfg = load_config(RunConfig, configs[0], list(overrides))
        report = capacity(load_som(cfg.som), list(files.values()), profile=profile, minutes=minutes,
                          steps=clone_readings, env=cfg.env)
        atomic_write_text(out / "capacity.json", json.dumps(report, indent=2))
        policies[f"the clone over {cfg.som}"] = {
            a: (row["failures_per_10min"], None) for a, row in zip(files, report["per_world"])}
    if batch is not None and batch > 1:  # --sequential: each run's tests one after another, below
        _tests_together([j[2] for j in jobs], [folder, *map(Path, suites)], worlds, minutes, batch)
    per_run = []
    for (c, s, path, _), lab in zip(jobs, [lab for lab in labels for _ in range(seeds)]):
        test = _suite_test(path, folder, minutes)
        summary = by_run[path]
        suite_tests = {Path(f).name: (_suite_test(path, Path(f), minutes), Path(f)) for f in suites}
        held_out = {name: t["overall"]["failures_per_10min"] for name, (t, _) in suite_tests.items()}
        sites = {name: _sites_by_kind(t, f) for name, (t, f) in suite_tests.items()}
        held_out.update({w: _world_test(path, w, minutes)["failures_per_10min"] for w in worlds})
        per_run.append({"config": lab, "seed": s, "run": path, "converged": summary["converged"],
                        "learning_time_min": summary.get("learning_time_min"), "minutes": summary.get("minutes"),
                        "held_out": held_out, "held_out_sites": sites,
                        **{k: summary.get(k) for k in ("local_problems", "recurrent", "given_up", "backed_off")},
                        "per_angle": {a: {"failures_per_10min": w["failures_per_10min"],
                                          "at_corner_per_10min": _at_corner(w["failure_sites"]) * 10.0 / minutes
                                          / w["start_poses"]}
                                      for a, w in zip(files, test["per_world"])}})
    for lab in labels if seeds else ():  # (seeds 0: only learning in place)
        rs = [r for r in per_run if r["config"] == lab]
        policies[f"{lab}, trained"] = {a: (mean_or_none(r["per_angle"][a]["failures_per_10min"] for r in rs),
                                           max(r["per_angle"][a]["failures_per_10min"] for r in rs)) for a in wanted}
    room_of = {path: f for (_, f, where, _) in places for c, s, path, _ in place_jobs
               if Path(path).parent == out / "runs" / "in-place" / where}
    if batch is not None and batch > 1:  # each room's in-place runs tested there together
        for f in dict.fromkeys(room_of.values()):
            evaluate_runs([p for p, g in room_of.items() if g == f and _world_done(p, str(f), minutes) is None],
                          world=str(f), minutes=minutes, compare_training=False, batch=batch)
    in_place_rows = []
    for c, s, path, _ in place_jobs:
        summary = by_run[path]
        probs = _problems(path)
        room, _, _, angle = next(p for p in places if str(out / "runs" / "in-place" / p[2]) == str(Path(path).parent))
        near = [p for p in probs if (float(p["x"]) ** 2 + float(p["y"]) ** 2) ** 0.5 <= CORNER_RADIUS] \
            if angle is not None else []
        in_place_rows.append({
            "room": room, "angle_deg": angle, "config": _label(c), "seed": s, "run": path,
            "converged": summary["converged"],
            "learning_time_min": summary.get("learning_time_min"), "minutes": summary["minutes"],
            "local_problems": len(probs), "at_corner": len(near),
            "given_up": sum(p["outcome"] == "given_up" for p in probs),
            "given_up_at_corner": sum(p["outcome"] == "given_up" for p in near),
            "generations_at_corner": mean_or_none(float(p["generations"]) for p in near),
            "outcomes_at_corner": {o: sum(p["outcome"] == o for p in near) for o in {p["outcome"] for p in near}},
            # the room it learnt in, driven by its greedy policy afterwards (what a user learning in place gets)
            "in_room_per_10min": _world_test(path, str(room_of[path]), minutes)["failures_per_10min"],
        })
    if place_jobs:
        placed_cfg = RunDir(place_jobs[0][2]).read_config()
        info["in_place_minutes"] = steps_to_minutes(placed_cfg.convergence.max_steps, placed_cfg.env.control_period)
    info["wall_s"] = time.perf_counter() - t0
    result = {**info, "rooms": rooms, "policies": {k: {str(a): v for a, v in p.items()} for k, p in policies.items()},
              "runs": per_run, "in_place": in_place_rows}
    atomic_write_text(out / "corners.json", json.dumps(result, indent=2, default=str))
    _figure(policies, out / "corners.png", minutes)
    path = out / "corners.md"
    atomic_write_text(path, corner_table(result))
    return path



def corner_table(result: dict) -> str:
    """The Markdown report of :func:`run_corners`."""
    angles = result["angles"]
    lines = ["# Failures by concave corner angle\n",
             f"One kite room per angle (its only hard feature one concave corner; walls {result['arm_m']:g} m), "
             f"{result['profile']} sonar, {result['minutes_per_start']:g} simulated min per start pose (4 start "
             f"poses); failures per 10 min (worst seed in brackets). "
             + (f"Seeds {result['seeds'][0]}-{result['seeds'][-1]}" if result["seeds"] else "No trained seeds")
             + f"{'; overrides ' + ' '.join(result['overrides']) if result['overrides'] else ''}. "
             f"Wall {result['wall_s'] / 60:.1f} min.\n",
             "| policy | " + " | ".join(f"{a:g}°" for a in angles) + " |", "|---|" + "---|" * len(angles)]
    for name, per in result["policies"].items():
        cells = [f"{cell(v[0])}" + ("" if v[1] is None else f" ({v[1]:.1f})") for v in (per[str(a)] for a in angles)]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    runs = result["runs"]
    if runs:
        lines += ["", "Share of the trained policies' failures at the corner (within "
                  f"{result['corner_radius_m']:g} m of its vertex):", "",
                  "| config | " + " | ".join(f"{a:g}°" for a in angles) + " |", "|---|" + "---|" * len(angles)]
        for lab in dict.fromkeys(r["config"] for r in runs):
            rs = [r for r in runs if r["config"] == lab]
            cells = []
            for a in angles:
                tot = sum(r["per_angle"][a]["failures_per_10min"] for r in rs)
                at = sum(r["per_angle"][a]["at_corner_per_10min"] for r in rs)
                cells.append("–" if tot == 0 else f"{at / tot:.0%}")
            lines.append(f"| {lab} | " + " | ".join(cells) + " |")
    if runs and result.get("held_out"):
        places = result["held_out"]
        lines += ["", f"The same trained policies in held-out rooms ({result['minutes_per_start']:g} min per start "
                  "pose; failures per 10 min, mean over seeds and the worst seed in brackets), and how they learnt:",
                  "", "| config | converged | learning time (min) | " + " | ".join(places) +
                  " | local problems | recurrent | given up | backed off |", "|---|---|---|" + "---|" * (len(places) + 4)]
        for lab in dict.fromkeys(r["config"] for r in runs):
            rs = [r for r in runs if r["config"] == lab]
            conv = [r for r in rs if r["converged"]]
            cells = [f"{mean_or_none(r['held_out'][w] for r in rs):.1f} ({max(r['held_out'][w] for r in rs):.1f})" for w in places]
            extra = [cell(mean_or_none(r.get(k) for r in rs)) for k in ("local_problems", "recurrent", "given_up", "backed_off")]
            lines.append(f"| {lab} | {len(conv)}/{len(rs)} | {cell(mean_or_none(r['learning_time_min'] for r in conv))} | "
                         + " | ".join(cells + extra) + " |")
    if any(r.get("held_out_sites") for r in runs):
        lines += ["", "Where the held-out suites' failures sit (`torch_garl.reports.sites`: an acute corner is a "
                  "concave corner under 75°, a site within 2.5 m of one is at it): failures over every seed and "
                  "suite, their share, and the seeds that fail there:", "",
                  "| config | " + " | ".join(KINDS) + " |", "|---|" + "---|" * len(KINDS)]
        for lab in dict.fromkeys(r["config"] for r in runs):
            rs = [r for r in runs if r["config"] == lab and r.get("held_out_sites")]
            per = {k: [sum(c[k] for c in r["held_out_sites"].values()) for r in rs] for k in KINDS}
            total = sum(map(sum, per.values()))
            cells = [f"{sum(v)} ({sum(v) / total:.0%}; {sum(x > 0 for x in v)} seeds)" if total else "0"
                     for v in per.values()]
            lines.append(f"| {lab} | " + " | ".join(cells) + " |")
    rows = result["in_place"]
    if rows:
        lines += ["", "Learning in place, from scratch in the room (corner rooms by angle; at most "
                  f"{result['in_place_minutes']:g} simulated min; \"at the corner\": local problems within "
                  f"{result['corner_radius_m']:g} m of a corner room's vertex):", "",
                  "| room | config | converged | learning time (min) | local problems | at the corner | given up "
                  "(at the corner) | generations per corner problem | outcomes at the corner | failures per 10 min "
                  f"in the room afterwards ({result['minutes_per_start']:g} min per start pose; converged runs, "
                  "worst in brackets) |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for a in dict.fromkeys(r["room"] for r in rows):
            for lab in dict.fromkeys(r["config"] for r in rows):
                rs = [r for r in rows if r["room"] == a and r["config"] == lab]
                corner = rs[0]["angle_deg"] is not None
                conv = [r for r in rs if r["converged"]]
                outcomes: dict[str, int] = {}
                for r in rs:
                    for k, v in r["outcomes_at_corner"].items():
                        outcomes[k] = outcomes.get(k, 0) + v
                lines.append(
                    f"| {a} | {lab} | {len(conv)}/{len(rs)} | {cell(mean_or_none(r['learning_time_min'] for r in conv))} | "
                    f"{cell(mean_or_none(r['local_problems'] for r in rs))} | "
                    f"{cell(mean_or_none(r['at_corner'] for r in rs)) if corner else '–'} | "
                    f"{cell(mean_or_none(r['given_up'] for r in rs))} "
                    f"({cell(mean_or_none(r['given_up_at_corner'] for r in rs)) if corner else '–'}) | "
                    f"{cell(mean_or_none(r['generations_at_corner'] for r in rs))} | "
                    + ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())) + " | "
                    + _in_room(conv) + " |")
    lines += ["", "Per run: `corners.json`; each trained run's per-room table: `runs/trained/LABEL-SEED/eval_worlds_corners.md`."]
    return "\n".join(lines) + "\n"


def _in_room(rows: list[dict]) -> str:
    """The in-place runs' tests in their own room: the mean over ``rows`` and the worst (– if none, or
    for a report written before these tests)."""
    tests = [r["in_room_per_10min"] for r in rows if r.get("in_room_per_10min") is not None]
    return f"{mean_or_none(tests):.1f} ({max(tests):.1f})" if tests else "–"


def _figure(policies: dict, path: Path, minutes: float) -> Path:
    plt = render.pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, per in policies.items():
        xs = sorted(per)
        ax.plot(xs, [per[a][0] for a in xs], marker="o", label=name)
    ax.set_xlabel("concave corner angle (deg)")
    ax.set_ylabel(f"failures per 10 min ({minutes:g} min per start pose)")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Failures by corner angle (one kite room per angle)")
    return render.save_figure(fig, path)
