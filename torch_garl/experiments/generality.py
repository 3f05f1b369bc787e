"""``torch-garl experiment generality``: does a learnt controller follow walls where it never learnt?

Each learner (TTD, GA + RL, DQN) is trained over seeds in two *regimes*:

| regime | trains in | SOM |
|---|---|---|
| ``training world`` | the training world (the paper's protocol, §5.1) | the shipped one |
| ``generated set`` | a world set of generated rooms (``worlds generate --seed TRAIN_SEED``, see below): a room drawn per episode, a robot moved on after ``env.room_steps`` steps in one room, convergence only with ``convergence.every_world`` clean steps in every room | trained on readings from those rooms |

and every final policy is tested (protocol §7, no learning) in a **held-out suite** of generated
rooms made with another seed (so the train and test rooms are disjoint) and in the testing world.
Both sets of rooms are made so that the task can be done with the experiment's sonar: their corners
that jut towards the robot are chamfered (``CHAMFER``, as the training world's) and each room is proved
with that sonar (``worlds generate --chamfer 0.21 --proof-profile PROFILE``): with sharp jambs and the
noisy sonar's specular loss even the proof's controller fails in most generated rooms.
Beside the learners, the suite is driven by the proof's controller (the nearest-echo wall follower)
with the same sonar: what a hand-made sonar controller achieves there bounds what the task allows.

**Mappers** (a row factor, ours): the tabular learners see the world through a state mapper. By
default it is the paper's (``paper``: the shipped SOM in the training world, the same recipe trained
on the set's readings in the generated set); each further mapper is a SOM config YAML
(:class:`~torch_garl.perception.som.SomConfig`, e.g. ``configs/mappers/*.yaml``), trained on the same readings as
the paper's in each regime (20,000 readings of the scripted follower with bursts, seed 0). DQN reads
the raw sonar, so its runs do not depend on the mapper and are made once, under ``paper``.

Everything lives under ``OUT``: ``worlds/train-SEED`` and ``worlds/test-SEED`` (the rooms),
``soms/...``, ``runs/REGIME/LEARNER-SEED`` (the paper's mapper) and ``runs/MAPPER/REGIME/LEARNER-SEED``
(another), each reused when made with the same settings, as in
:func:`~torch_garl.experiments.compare.compare`, and the report ``generality.md`` / ``.json``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch

from ..config import COMPARE_BATCH, learner_info, learner_names, load_config, mapper_config_path
from ..errors import ConfigError
from ..files.runs import RunDir, atomic_write_text
from ..perception.datasets import collect_sonar
from ..perception.som import SomConfig, TwoLayerSOM, save_som
from ..reports.evaluate import TEST_VERSION, evaluate_worlds, evaluate_worlds_runs
from ..sim.nomad import DEFAULT_PROFILE
from ..sim.world import world_files
from ..worlds.feasibility import prove_world
from ..worlds.worldgen import generate_suite
from .compare import cell, check_jobs, mean_or_none, run_jobs

__all__ = ["REGIMES", "LEARNERS", "run_generality", "SET_OVERRIDES", "generated_suite", "mapper_spec", "regime_folder",
           "som_for_rooms"]

LEARNERS = learner_names()  # every registered learner
REGIMES = ("training world", "generated set")
SET_OVERRIDES = ["env.room_steps=500", "convergence.every_world=300"]
"""The generated-set regime's own settings (beside its world and SOM): a robot moves to a room drawn
at random after 500 steps (2.5 min) in one, and a run converges when its greedy policy has run the
2,000-step window clean and at least 300 clean steps in every room."""
CHAMFER = 0.21  # m: the rooms' jutting corners are cut as the training world's are (worlds generate --chamfer)
TRAIN_SEED, TEST_SEED = 1001, 7  # the suites' seeds: different seeds, different rooms
FIRST_SEED = 200  # the runs' seeds: off the paper experiment's (0-18) and the factor study's (100-109)


def regime_folder(regime: str) -> str:
    """The folder of a regime's runs under ``OUT/runs/[MAPPER/]``: ``training-world``, ``generated-set``."""
    return regime.replace(" ", "-")


def generated_suite(seed: int, folder: Path, count: int, profile: str, proof_seeds: int = 1) -> Path:
    """The generated rooms of ``seed`` in ``folder``: chamfered (``CHAMFER``) and proved with ``profile``
    sonar (``proof_seeds`` noise seeds); made once, and a folder made otherwise is refused."""
    index = folder / "suite.json"
    proof_seeds = proof_seeds if profile != "ideal" else 1
    if index.exists():
        suite = json.loads(index.read_text())
        made = (len(suite["rooms"]), suite.get("proof_profile", "ideal"), suite.get("chamfer_m", 0.0),
                suite.get("proof_seeds", 1))
        if made != (count, profile, CHAMFER, proof_seeds):
            raise ConfigError(f"{folder}: holds {made[0]} rooms of seed {seed} proved with {made[1]} sonar ({made[3]} "
                              f"noise seeds), chamfer {made[2]:g} m; this experiment wants {count}, {profile} "
                              f"({proof_seeds}), {CHAMFER:g} m: use another --out")
        return folder
    generate_suite(seed, folder, count, profile=profile, chamfer_m=CHAMFER, proof_seeds=proof_seeds)
    return folder


def som_for_rooms(rooms: Path | str, path: Path, profile: str, config: SomConfig | None = None) -> Path:
    """A SOM of ``config`` (default: the paper's) trained on 20,000 readings from the rooms of ``rooms``
    (the shipped SOM's recipe, in them)."""
    if not path.exists():
        sonar, _ = collect_sonar(rooms, 20000, robots=16, profile=profile, seed=0)
        som = TwoLayerSOM(config or SomConfig(seed=0)).fit(torch.as_tensor(sonar))
        name = rooms.name if isinstance(rooms, Path) else rooms
        save_som(som, path, meta={"data": f"collect_sonar({name}, 20000, robots=16, profile={profile!r}, seed=0)"})
    return path


PAPER = "paper"
"""The name of the paper's mapper in ``mappers`` (the shipped SOM in the training world)."""


def mapper_spec(spec: str) -> tuple[str, SomConfig | None]:
    """(name, config) of a mapper spec: ``paper`` (None: the paper's), a shipped mapper (``general``:
    ``configs/mappers/general.yaml``) or a SOM config YAML (name: its stem)."""
    if spec == PAPER:
        return PAPER, None
    path = mapper_config_path(spec)
    return path.stem, load_config(SomConfig, path)


def _suite_done(run: str, suite: Path, profile: str) -> dict | None:
    """The run's test over ``suite`` if this test version wrote it with ``profile`` sonar, else None."""
    done = RunDir(run).path / f"eval_worlds_{suite.resolve().name}.json"
    if done.exists():
        report = json.loads(done.read_text())
        if report.get("test_version") == TEST_VERSION and report.get("profile") == profile:
            return report
    return None


def _suite_test(run: str, suite: Path, profile: str) -> dict:
    """The run's test over ``suite`` (``evaluate --worlds``), reused when this test version wrote it."""
    done = _suite_done(run, suite, profile)
    if done is not None:
        return done
    report, _ = evaluate_worlds(run, suite)
    return report


def _reference(suite: Path, profile: str, minutes: float) -> dict:
    """The proof's controller (nearest-echo follower) over ``suite`` and in the testing world, same sonar."""
    proofs = [prove_world(f, "nearest", minutes=minutes, profile=profile) for f in world_files(suite)]
    poses = sum(len(p.poses) for p in proofs)
    testing = prove_world("testing", "nearest", minutes=minutes, profile=profile)
    return {"suite_failures_per_10min": sum(p.failures_per_10min * len(p.poses) for p in proofs) / poses,
            "suite_worlds_without_failure": sum(p.feasible for p in proofs), "suite_worlds": len(proofs),
            "testing_failures_per_10min": testing.failures_per_10min}


def run_generality(out: str | Path = "reports/generality", seeds: int = 3, learners=LEARNERS, train_rooms: int = 6,
                   test_rooms: int = 6, train_seed: int = TRAIN_SEED, test_seed: int = TEST_SEED,
                   profile: str = DEFAULT_PROFILE, overrides: list[str] = (), first_seed: int = FIRST_SEED,
                   workers: int | None = None, progress=None, mappers: list[str] = (PAPER,),
                   proof_seeds: int = 1, regimes=REGIMES, batch: int | None = COMPARE_BATCH) -> Path:
    """Run (or reuse) every mapper x regime x learner x seed, test each final policy in the held-out suite
    and the testing world, and write ``OUT/generality.md`` and ``.json``; returns the path of the report.
    ``profile`` is the sonar of every run, SOM dataset and test; ``overrides`` apply to every run;
    ``mappers``: ``paper`` and/or SOM config YAML paths (see the module docstring); ``proof_seeds``: the
    noise seeds each generated room is proved with (:func:`~torch_garl.worlds.worldgen.generate_suite`);
    ``regimes``: a subset of :data:`REGIMES` (default both).

    ``batch``: the new and stopped runs of a TTD, GA + RL or DQN config (and overrides) go as batched envs of at most that many
    robots, each run the run it is alone (:func:`~torch_garl.experiments.compare.run_batch`); None
    (``--sequential``) runs one seed after another.
    A mapper's regime's seeds of one learner go together; the runs' tests (in the
    testing world, and over the held-out suite) go together where their test envs differ only in the seed
    (:func:`~torch_garl.reports.evaluate.evaluate_worlds_runs`: the same files as one after another)."""
    unknown = [r for r in regimes if r not in REGIMES]
    if unknown or not regimes:
        raise ConfigError(f"experiment generality: regimes must be among {', '.join(REGIMES)}, found {list(regimes)}")
    if train_seed == test_seed:
        raise ConfigError(f"experiment generality: the training and the test rooms need different seeds, "
                          f"found {train_seed} for both")
    named = [mapper_spec(m) for m in mappers]  # every config valid before anything runs
    if len({n for n, _ in named}) != len(named):
        raise ConfigError(f"experiment generality: two mappers of one name in {list(mappers)}")
    out = Path(out)
    t0 = time.perf_counter()
    with_set = "generated set" in regimes
    train_set = generated_suite(train_seed, out / "worlds" / f"train-{train_seed}", train_rooms, profile, proof_seeds) \
        if with_set else None
    suite = generated_suite(test_seed, out / "worlds" / f"test-{test_seed}", test_rooms, profile, proof_seeds)
    jobs, where = [], {}
    for name, config in named:
        own = [] if config is None else [f"som={som_for_rooms('training', out / 'soms' / f'training-{profile}-{name}.pt', profile, config)}"]
        regime_overrides = {"training world": own}
        if with_set:
            som = som_for_rooms(train_set, out / "soms" / f"train-{train_seed}-{profile}{'' if config is None else '-' + name}.pt",
                           profile, config)
            regime_overrides["generated set"] = [f"env.world={train_set}", f"som={som}", *SET_OVERRIDES]
        for regime in (r for r in REGIMES if r in regimes):
            for learner in learners:
                if not learner_info(learner).mapper and config is not None:  # raw sonar: no mapper
                    continue
                for seed in range(first_seed, first_seed + seeds):
                    runs = out / "runs" if config is None else out / "runs" / name
                    path = str(runs / regime_folder(regime) / f"{learner}-{seed}")
                    jobs.append((learner, seed, path, [f"env.profile={profile}", *overrides, *regime_overrides[regime]]))
                    where[path] = (name, regime)
    check_jobs(jobs)
    results = run_jobs(jobs, evaluate=True, workers=workers, progress=progress, batch=batch)
    order = {j[2]: i for i, j in enumerate(jobs)}
    results.sort(key=lambda r: order[r["run"]])
    if batch is not None and batch > 1:  # the suite's tests not yet written, together where only seed and table differ
        evaluate_worlds_runs([r["run"] for r in results if _suite_done(r["run"], suite, profile) is None], suite,
                             batch=batch)
    for r in results:
        r["mapper"], r["regime"] = where[r["run"]]
        r["suite"] = _suite_test(r["run"], suite, profile)["overall"]
    minutes = RunDir(results[0]["run"]).read_config().test.minutes if results else 10.0
    reference = _reference(suite, profile, minutes)
    wall = time.perf_counter() - t0
    return _write_report(out, results, reference, dict(profile=profile, train_seed=train_seed, test_seed=test_seed,
                                                       train_rooms=train_rooms, test_rooms=test_rooms,
                                                       mappers=[n for n, _ in named], proof_seeds=proof_seeds,
                                                       seeds=list(range(first_seed, first_seed + seeds)), wall_s=wall))




def table_rows(results: list[dict]) -> list[dict]:
    """One row per mapper x regime x learner: converged runs, learning time, failures in the held-out
    suite and in the testing world (means over the runs)."""
    rows = []
    mappers = list(dict.fromkeys(r.get("mapper", PAPER) for r in results))
    for mapper, regime, learner in ((m, g, n) for m in mappers for g in REGIMES for n in LEARNERS):
        rs = [r for r in results if r.get("mapper", PAPER) == mapper and r["regime"] == regime and r["config"] == learner]
        if not rs:
            continue
        conv = [r for r in rs if r["converged"]]
        rows.append({
            "mapper": mapper, "regime": regime, "learner": learner, "runs": len(rs), "converged": len(conv),
            "learning_time_min": mean_or_none(r["learning_time_min"] for r in conv),
            "minutes_used": mean_or_none(r["minutes"] for r in rs),
            "suite_failures_per_10min": mean_or_none(r["suite"]["failures_per_10min"] for r in rs),
            "suite_worlds_without_failure": mean_or_none(r["suite"]["worlds_without_failure"] for r in rs),
            "suite_wall_followed": mean_or_none(r["suite"]["wall_followed"] for r in rs),
            "testing_failures_per_10min": mean_or_none(r["test"]["failures_per_10min"] for r in rs),
        })
    return rows



def markdown(rows: list[dict], reference: dict) -> str:
    lines = ["| mapper | trained on | learner | converged | learning time (min) | minutes used | held-out suite: failures "
             "/ 10 min | suite rooms without a failure | suite wall followed | testing world: failures / 10 min |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        info = learner_info(r["learner"])
        mapper = r.get("mapper", PAPER) if info.mapper else "– (raw sonar)"
        lines.append(f"| {mapper} | {r['regime']} | {info.display} | {r['converged']}/{r['runs']} | "
                     f"{cell(r['learning_time_min'])} | {cell(r['minutes_used'])} | {cell(r['suite_failures_per_10min'])} | "
                     f"{cell(r['suite_worlds_without_failure'])} | {cell(r['suite_wall_followed'], '{:.0%}')} | "
                     f"{cell(r['testing_failures_per_10min'])} |")
    lines.append(f"| – | – | the proof's controller (nearest echo, no learning) | – | – | – | "
                 f"{reference['suite_failures_per_10min']:.1f} | {reference['suite_worlds_without_failure']} "
                 f"| – | {reference['testing_failures_per_10min']:.1f} |")
    return "\n".join(lines) + "\n"


def _write_report(out: Path, results: list[dict], reference: dict, info: dict) -> Path:
    rows = table_rows(results)
    atomic_write_text(out / "generality.json", json.dumps({**info, "reference": reference, "rows": rows,
                                                           "runs": results}, indent=2, default=str))
    made = sum(1 for r in results if not r.get("reused"))
    seeds = info["seeds"]
    text = ("# Generality: learning time against failures in rooms never met in training\n\n"
            f"{len(results)} runs ({made} made now), seeds {seeds[0]}-{seeds[-1]}, {info['profile']} sonar in "
            f"training and tests; wall {info['wall_s'] / 60:.1f} min (rooms, SOM, runs and tests). Generated set: "
            f"{info['train_rooms']} rooms of seed {info['train_seed']}, with {', '.join(SET_OVERRIDES)} and a SOM trained in them; held-out suite: "
            f"{info['test_rooms']} rooms of seed {info['test_seed']} (rooms proved with {info.get('proof_seeds', 1)} "
            f"noise seed(s)); mappers: {', '.join(info.get('mappers', [PAPER]))}. Learning time: simulated minutes, mean over "
            "converged runs; failures: the final greedy policy, 10 simulated minutes from every start pose "
            "(protocol §7), means over runs.\n\n" + markdown(rows, reference) +
            "\nPer run: `generality.json`; each run's per-room table: `runs/REGIME/LEARNER-SEED/eval_worlds_*.md`.\n")
    path = out / "generality.md"
    atomic_write_text(path, text)
    return path
