"""The TorchRL scripts of examples/ run as a user runs them (a subprocess each, a tiny budget): each
exits 0, prints its one JSON summary line and writes the file it promises."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
STEPS = 200

# script -> (arguments for a tiny budget, what its summary must say, the file it writes)
SCRIPTS = {
    "ttd_boltzmann.py": ([f"convergence.max_steps={STEPS}", "--frames-per-batch", "50", "--test-steps", "100"],
                         {"frames": STEPS}, "q_table.pt"),
    "ga_rl.py": ([f"convergence.max_steps={STEPS}", "ga.population=6", "ga.n_random=2", "ga.solve_steps=30",
                  "ga.max_generations=2"], {}, "q_table.pt"),
    "dqn_sonar.py": ([f"convergence.max_steps={STEPS}", "dqn.warmup=100", "dqn.batch_size=16", "dqn.hidden=[16]",
                      "--frames-per-batch", "50", "--test-steps", "100"], {"frames": STEPS}, "qnet.pt"),
}


def _run(script: str, args: list[str], out: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("RL_LOGGING_LEVEL", "TORCHRL_CONSOLE_STREAM")}
    env.update(PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), OMP_NUM_THREADS="1")
    res = subprocess.run([sys.executable, str(ROOT / "examples" / script), *args, "--out", str(out)],
                         capture_output=True, text=True, env=env, cwd=out.parent, timeout=600)
    assert res.returncode == 0, f"{script} exited {res.returncode}:\n{res.stderr[-3000:]}"
    lines = res.stdout.splitlines()  # TorchRL's INFO lines (on by default) belong on stderr
    assert len(lines) == 1 and lines[0].startswith("{"), f"{script}: stdout is not one JSON line:\n{res.stdout[-2000:]}"
    return json.loads(lines[0])


def _example(script: str):
    """The module of ``examples/<script>``, imported (its ``main`` not run)."""
    spec = importlib.util.spec_from_file_location(f"example_{Path(script).stem}", ROOT / "examples" / script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_each_script_is_short_and_in_the_readme():
    readme = (ROOT / "README.md").read_text()
    for script in SCRIPTS:
        text = (ROOT / "examples" / script).read_text()
        assert len(text.splitlines()) <= 120, f"examples/{script} has grown past 120 lines"
        assert f"python examples/{script}" in readme, f"the README's TorchRL scripts section lacks {script}"


@pytest.mark.slow  # a fresh interpreter each (torch + torchrl imports): ~10 s CPU per script
@pytest.mark.parametrize("script", list(SCRIPTS))
def test_the_script_runs_on_a_tiny_budget(script, tmp_path):
    args, expected, written = SCRIPTS[script]
    out = tmp_path / "out"
    summary = _run(script, args, out)
    assert summary["script"] == Path(script).stem
    for key, value in expected.items():
        assert summary[key] == value, (key, summary)
    assert 0 <= summary.get("greedy_test_steps", 0) <= 100
    saved = torch.load(out / written, weights_only=True)
    if written == "q_table.pt":  # the Q-table [S, |A*|] learnt: it is no longer its initial draw (seed 0)
        initial = -1.0 + torch.rand(220, 9, generator=torch.Generator().manual_seed(0))
        assert saved.shape == (220, 9) and bool(torch.isfinite(saved).all()) and not torch.equal(saved, initial)
    else:
        assert any(k.endswith("weight") for k in saved)
    if script == "ga_rl.py":  # the greedy policy failed at least once: a GA ran, and its steps count
        assert summary["local_problems"] >= 1 and summary["generations"] >= 1 and summary["steps"] == STEPS


@pytest.mark.parametrize("budget", [300, 1000])
def test_ga_rl_meets_its_step_budget_exactly(budget, capsys):
    """convergence.max_steps counts every robot-step, the GA's included: a generation the budget ends
    inside is cut there (at 300 the first generation used to run on to 349 steps)."""
    summary = _example("ga_rl.py").main([f"convergence.max_steps={budget}"])
    assert summary["steps"] == budget and summary["generations"] >= 1 and not summary["converged"]
    assert capsys.readouterr().out.strip() == json.dumps(summary)
