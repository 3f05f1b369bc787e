"""Exported policies: tensors only, loadable without torch_garl, equal to the live policy, refused
when tampered with."""

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from torch_garl import ExportError
from torch_garl.cli import main
from torch_garl.config import RunConfig, load_config
from torch_garl.export import export_run, load_policy, read_policy_file, save_policy
from torch_garl.som import load_som
from torch_garl.train import train

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "ga"
    train(load_config(RunConfig, "ga_rl", ["convergence.max_steps=2500"]), out)
    return out


@pytest.fixture(scope="module")
def recorded_sonar(tmp_path_factory):
    """1,000 sonar vectors recorded along a drive of the scripted follower (noisy profile)."""
    path = tmp_path_factory.mktemp("data") / "drive.npz"
    main(["drive", "--world", "training", "--steps", "1000", "--policy", "wall", "--perturb", "0.2", "--out", str(path)])
    import numpy as np

    return torch.as_tensor(np.load(path)["sonar"])


def live_omega(run_dir, sonar):
    """The live greedy policy of the run: its SOM, argmax of its final Q, the action velocities."""
    som = load_som(run_dir / "som.pt")
    q = torch.load(run_dir / "policy.pt", weights_only=True)["tensors"]["q"]
    values = torch.tensor([-40, -30, -20, -10, 0, 10, 20, 30, 40], dtype=torch.float32).deg2rad()
    return values[q.argmax(-1)[som(sonar)]]


def test_export_command_and_plain_torch_loader_in_a_process_without_torch_garl(run, recorded_sonar, tmp_path):
    out = tmp_path / "policy.pt"
    assert main(["export", "--run", str(run), "--out", str(out)]) == 0
    torch.save(recorded_sonar, tmp_path / "sonar.pt")
    loader = re.search(r"<!-- plain-torch-loader -->\s*```python\n(.*?)```", README.read_text(), re.S).group(1)
    script = ("import sys\nsys.modules['torch_garl'] = None  # importing torch_garl now fails\n"
              + loader.replace('"policy.pt"', repr(str(out))) +
              f"\nomega = angular_velocity(torch.load({str(tmp_path / 'sonar.pt')!r}))\n"
              f"torch.save(omega, {str(tmp_path / 'omega.pt')!r})\n"
              "try:\n    import torch_garl\n    print('torch_garl importable')\nexcept ImportError:\n    print('ok')\n")
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().endswith("ok")
    omega = torch.load(tmp_path / "omega.pt")
    assert omega.shape == (1000,)
    assert torch.equal(omega, live_omega(run, recorded_sonar))


def test_load_policy_equals_the_live_policy_and_scripts(run, recorded_sonar, tmp_path):
    path, meta = export_run(run, tmp_path / "p.pt")
    assert meta["source_run"] == str(run) and meta["config"]["learner"] == "ga_rl" and meta["version"] == 1
    policy = load_policy(path)
    live = live_omega(run, recorded_sonar)
    assert torch.equal(policy(recorded_sonar), live)
    assert torch.equal(torch.jit.script(policy)(recorded_sonar), live)
    exported = torch.export.export(policy, (recorded_sonar[:8],))
    assert torch.equal(exported.module()(recorded_sonar[:8]), live[:8])
    assert policy(recorded_sonar.reshape(10, 100, 16)).shape == (10, 100)


@pytest.mark.skipif(importlib.util.find_spec("safetensors") is None, reason="safetensors is not installed")
def test_safetensors_export(run, recorded_sonar, tmp_path):
    out = tmp_path / "p.safetensors"
    assert main(["export", "--run", str(run), "--out", str(out), "--format", "safetensors"]) == 0
    from safetensors.torch import load_file

    tensors = load_file(str(out))
    assert {"front_weight", "greedy", "q", "state_table"} <= set(tensors)
    assert torch.equal(load_policy(out)(recorded_sonar), live_omega(run, recorded_sonar))


def tamper(src, dst, change):
    payload = torch.load(src, weights_only=True)
    change(payload)
    torch.save(payload, dst)
    return dst


def test_tampered_files_are_refused(run, tmp_path):
    src = run / "policy.pt"
    cases = {
        "version": (lambda p: p.update(version=2), "version 2"),
        "missing": (lambda p: p["tensors"].pop("state_table"), "missing tensor(s) state_table"),
        "shape": (lambda p: p["tensors"].update(q=p["tensors"]["q"][:, :5]), "q has 5 actions"),
        "table": (lambda p: p["tensors"].update(state_table=p["tensors"]["state_table"] + 500), "states outside"),
        "nan": (lambda p: p["tensors"]["front_weight"].fill_(float("nan")), "non-finite"),
        "format": (lambda p: p.update(format="something else"), "not a torch_garl policy file"),
    }
    for name, (change, message) in cases.items():
        path = tamper(src, tmp_path / f"{name}.pt", change)
        with pytest.raises(ExportError) as err:
            load_policy(path)
        assert message in str(err.value) and str(path) in str(err.value), name
    (tmp_path / "cut.pt").write_bytes(src.read_bytes()[:500])
    with pytest.raises(ExportError, match="not a readable policy file"):
        read_policy_file(tmp_path / "cut.pt")


def test_an_advice_policy_runs_its_fuzzy_blocks(tmp_path):
    from torch_garl.advice import make_advice

    advice = make_advice((1.7,))
    q = torch.full((220, 10), -1.0)
    q[:, 9] = -0.1  # the advice action is greedy everywhere
    path = save_policy(tmp_path / "a.pt", som=load_som("default"), q=q,
                       action_values=torch.linspace(-0.698, 0.698, 9), advice=advice)
    policy = load_policy(path)
    sonar = 0.15 + 2.0 * torch.rand(50, 16, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(policy(sonar), advice[0](sonar))
