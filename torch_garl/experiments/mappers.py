"""``torch-garl experiment mappers``: the capacity of every candidate state mapper on one held-out suite.

Each candidate is a SOM config (``configs/mappers/NAME.yaml``; ``paper`` is the paper's) trained on one
of two datasets of the default SOM's recipe (the scripted follower with bursts of random actions,
seed 0): ``training`` (20,000 readings in the training world, the shipped SOMs' data) or ``set``
(40,000 readings in the training world and the generated rooms of ``train_seed``). Every candidate is
measured by :func:`~torch_garl.reports.capacity.capacity` against the same readings of the proof's controller
(20,000 in the training world and in each of those rooms) in the held-out suite of ``test_seed``
(chamfered, proved with the noisy sonar and ``proof_seeds`` noise seeds).

Everything lives under ``OUT``: ``worlds/`` (the rooms), ``data/`` (the SOM datasets and the
controller's readings), ``soms/NAME@DATA.pt``, ``capacity/NAME@DATA.json`` (each reused when present)
and the report ``mappers.md``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from ..config import load_config, mapper_config_path
from ..errors import ConfigError
from ..files.runs import atomic_write_text
from ..perception.datasets import collect_sonar
from ..perception.som import SomConfig, TwoLayerSOM, load_som, save_som
from ..reports.capacity import capacity, controller_readings
from ..sim.nomad import DEFAULT_PROFILE
from ..sim.world import world_files
from .generality import TEST_SEED, TRAIN_SEED, generated_suite

__all__ = ["CANDIDATES", "DATASETS", "run_mapper_study", "mapper_table"]

CANDIDATES = ("paper@training", "general@training", "paper880@training", "general880@training",
              "paper_features@training", "raw1@training", "raw_features1@training", "paper440@training",
              "paper1760@training", "right9_880@training", "clip3_880@training", "general@set", "paper@set",
              "general110@training", "general55@training", "general_2features@training", "paper_turn@training",
              "general_turn@training", "general_action@training")
"""The rows of the study, NAME@DATA: a mapper config of ``configs/mappers/`` and a dataset of :data:`DATASETS`."""
DATASETS = ("training", "set")


def _dataset(name: str, data_dir: Path, train_set: Path, profile: str) -> torch.Tensor:
    path = data_dir / f"{name}.npz"
    if not path.exists():
        world = "training" if name == "training" else ["training", str(train_set)]
        steps = 20000 if name == "training" else 40000
        sonar, pose = collect_sonar(world, steps, robots=16, profile=profile, seed=0)
        data_dir.mkdir(parents=True, exist_ok=True)
        np.savez(path, sonar=sonar, pose=pose)
    return torch.as_tensor(np.load(path)["sonar"])


def run_mapper_study(out: str | Path = "reports/mappers", candidates=CANDIDATES, test_seed: int = 4242,
                     train_seed: int = TRAIN_SEED, proof_seeds: int = 3, minutes: float = 10.0,
                     profile: str = DEFAULT_PROFILE, progress=None, rooms: int = 6, steps: int = 20000) -> Path:
    """Measure (or reuse) every candidate NAME@DATA and write ``OUT/mappers.md``; returns its path.
    ``rooms``: rooms in the data set and in the held-out suite; ``steps``: the controller's readings per
    data world."""
    if test_seed in (train_seed, TEST_SEED):
        raise ConfigError(f"experiment mappers: the held-out suite needs a seed of its own (not {train_seed}, the "
                          f"data rooms', nor {TEST_SEED}, the generality experiment's), found {test_seed}")
    specs = []
    for c in candidates:  # every candidate valid before anything runs
        name, _, data = c.partition("@")
        if data not in DATASETS:
            raise ConfigError(f"experiment mappers: {c!r}: expected NAME@DATA with DATA one of {', '.join(DATASETS)}")
        specs.append((c, name, data, load_config(SomConfig, mapper_config_path(name))))
    out = Path(out)
    started = time.perf_counter()
    train_set = generated_suite(train_seed, out / "worlds" / f"train-{train_seed}", rooms, profile)
    suite = generated_suite(test_seed, out / "worlds" / f"test-{test_seed}", rooms, profile, proof_seeds)
    readings_file = out / "data" / "controller-readings.pt"
    readings = None
    rows = []
    for key, name, data, config in specs:
        done = out / "capacity" / f"{key}.json"
        if done.exists():
            rows.append({**json.loads(done.read_text()), "reused": True})
            continue
        t = time.perf_counter()
        som_path = out / "soms" / f"{key}.pt"
        if som_path.exists():
            som = load_som(som_path)
        else:
            som = TwoLayerSOM(config).fit(_dataset(data, out / "data", train_set, profile))
            save_som(som, som_path, meta={"data": f"{data} (experiment mappers)"})
        if readings is None:
            if readings_file.exists():
                readings = torch.load(readings_file, weights_only=True)
            if readings is None or len(readings) != 3:  # (sonar, label, omega); older studies kept two
                readings = controller_readings(["training", *world_files(train_set)], steps, profile=profile)
                torch.save(readings, readings_file)
        report = capacity(som, [suite], ["training", train_set], profile=profile, minutes=minutes, readings=readings)
        report.update(name=name, som_data=data, train_s=time.perf_counter() - t - report["wall_s"])
        done.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(done, json.dumps(report))
        rows.append({**report, "reused": False})
        if progress is not None:
            progress(key, report)
    text = mapper_table(rows, dict(test_seed=test_seed, train_seed=train_seed, proof_seeds=proof_seeds, rooms=rooms,
                                   steps=steps, minutes=minutes, profile=profile, wall_s=time.perf_counter() - started))
    path = out / "mappers.md"
    atomic_write_text(path, text)
    return path


def mapper_table(rows: list[dict], info: dict) -> str:
    """The Markdown report: one row per candidate, in the study's order."""
    lines = [f"# State mappers: the proof's controller cloned onto each, tested in held-out rooms\n",
             f"{len(rows)} candidates ({sum(not r['reused'] for r in rows)} measured now); held-out suite: {info['rooms']} "
             f"rooms of seed {info['test_seed']} (chamfered, proved with {info['proof_seeds']} noise seeds); the clone "
             f"from {info['steps']:,} readings in the training world and in each of the {info['rooms']} rooms of seed "
             f"{info['train_seed']}; "
             f"{info['profile']} sonar, {info['minutes']:g} simulated min per start pose; wall "
             f"{info['wall_s'] / 60:.1f} min. Failures per 10 min over all start poses (per room in brackets).\n",
             "| mapper | SOM data | states (used) | majority share | clone = controller's action | clone: failures "
             "/ 10 min | per room | rooms without a failure | controller: failures / 10 min | wall s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        o, c = r["overall"], r["clone"]
        rooms = ", ".join(f"{w['failures_per_10min']:.1f}" for w in r["per_world"])
        lines.append(f"| {r['name']} | {r['som_data']} | {c['states']} ({c['states_used']}) | {c['majority_share']:.2f} "
                     f"| {o['agreement']:.0%} | {o['failures_per_10min']:.1f} | {rooms} | {o['worlds_without_failure']} of "
                     f"{o['worlds']} | {o['controller_failures_per_10min']:.1f} | {r['wall_s']:.0f} |")
    return "\n".join(lines) + "\n"
