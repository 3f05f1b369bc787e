"""compare, the paper experiment (--quick) and the Ray backend: results come from the runs."""

import importlib.util
import json

import pytest

from torch_garl.experiments import compare, stats_table

SMALL = ["convergence.max_steps=2500", "logging.checkpoint_every=100000"]


def keep(r):
    return {k: v for k, v in r.items() if k not in ("wall_s", "steps_per_s", "run")}


def test_compare_writes_table_plot_and_reuses_finished_runs(tmp_path):
    out = tmp_path / "cmp"
    res = compare(["ttd", "ga_rl"], 2, out, workers=2, overrides=SMALL)
    assert [(r["config"], r["seed"]) for r in res] == [("ttd", 0), ("ttd", 1), ("ga_rl", 0), ("ga_rl", 1)]
    for f in ("results.json", "results.csv", "table.md", "learning_times.png"):
        assert (out / f).exists(), f
    rows = {r["config"]: r for r in stats_table(res)}
    assert rows["ttd"]["runs"] == 2 and rows["ga_rl"]["runs"] == 2
    assert "| ga_rl | 2 |" in (out / "table.md").read_text()
    again = compare(["ttd", "ga_rl"], 2, out, workers=1, overrides=SMALL)  # reuses the finished runs
    assert [r["wall_s"] for r in again] == [r["wall_s"] for r in res]


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed (pip install 'torch_garl[ray]')")
def test_ray_backend_gives_the_same_per_seed_results(tmp_path):
    local = compare(["ga_rl"], 2, tmp_path / "proc", workers=2, overrides=SMALL)
    ray_res = compare(["ga_rl"], 2, tmp_path / "ray", backend="ray", overrides=SMALL)
    assert [keep(r) for r in ray_res] == [keep(r) for r in local]


@pytest.mark.slow
@pytest.mark.ci
def test_quick_paper_experiment(tmp_path):
    from torch_garl.paper import run_paper

    path = run_paper(tmp_path / "paper", quick=True)
    text = path.read_text()
    assert text.startswith("# torch_garl: the paper's experiment")
    first_table = text.split("\n\n")[1]
    for label in ("TTD(λ, m), Boltzmann", "GA + RL", "advice1", "advice2", "DQN"):
        assert label in first_table
    results = json.loads((tmp_path / "paper" / "results.json").read_text())
    assert len(results) == 10 and all("test" in r for r in results)
    for f in ("learning_times.png", "learning_curves.png"):
        assert (tmp_path / "paper" / f).stat().st_size > 10_000
