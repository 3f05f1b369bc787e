"""Exported policies: tensors only, loadable without torch_garl, equal to the live policy, refused
when tampered with."""

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import torch_garl
from torch_garl import ExportError
from torch_garl.cli import main
from torch_garl.config import RunConfig, load_config
from torch_garl.files.export import (
    ExportedDQNPolicy,
    export_run,
    load_policy,
    read_policy_file,
    save_policy,
    write_policy_file,
)
from torch_garl.perception.som import load_som
from torch_garl.learners.train import train

README = Path(__file__).resolve().parents[1] / "README.md"
HAS_SAFETENSORS = importlib.util.find_spec("safetensors") is not None
needs_safetensors = pytest.mark.skipif(not HAS_SAFETENSORS, reason="safetensors is not installed")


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


def readme_loader() -> str:
    return re.search(r"<!-- plain-torch-loader -->\s*```python\n(.*?)```", README.read_text(), re.S).group(1)


def run_without_torch_garl(script: str) -> str:
    """Run ``script`` in a fresh Python where importing torch_garl fails; returns its stdout."""
    res = subprocess.run([sys.executable, "-c", "import sys\nsys.modules['torch_garl'] = None\n" + script],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return res.stdout


def live_omega(run_dir, sonar):
    """The live greedy policy of the run: its SOM, argmax of its final Q, the action velocities."""
    som = load_som(run_dir / "som.pt")
    q = torch.load(run_dir / "policy.pt", weights_only=True)["tensors"]["q"]
    values = torch.tensor([-40, -30, -20, -10, 0, 10, 20, 30, 40], dtype=torch.float32).deg2rad()
    return values[q.argmax(-1)[som(sonar)]]


@pytest.mark.slow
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
    from torch_garl.rules.advice import make_advice

    advice = make_advice((1.7,))
    q = torch.full((220, 10), -1.0)
    q[:, 9] = -0.1  # the advice action is greedy everywhere
    path = save_policy(tmp_path / "a.pt", som=load_som("default"), q=q,
                       action_values=torch.linspace(-0.698, 0.698, 9), advice=advice)
    policy = load_policy(path)
    sonar = 0.15 + 2.0 * torch.rand(50, 16, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(policy(sonar), advice[0](sonar))


def test_load_policy_is_at_the_top_level():
    assert torch_garl.load_policy is load_policy and "load_policy" in torch_garl.__all__


def test_export_refuses_a_suffix_that_names_no_policy_format(run, tmp_path, capsys):
    for name, extra in (("p.txt", []), ("p", []), ("p.bin", ["--format", "pt"])):
        out = tmp_path / name
        assert main(["export", "--run", str(run), "--out", str(out), *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and str(out) in err and "unknown suffix" in err and "*.pt" in err, err
        assert not out.exists()
    with pytest.raises(ExportError, match=r"p\.txt: unknown suffix '\.txt'"):
        export_run(run, tmp_path / "p.txt")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix", [".pt", ".safetensors"])
def test_a_truncated_policy_file_is_called_truncated(tmp_path, suffix):
    if suffix == ".safetensors" and not HAS_SAFETENSORS:
        pytest.skip("safetensors is not installed")
    som = load_som("default")
    whole = save_policy(tmp_path / f"whole{suffix}", som=som, q=torch.zeros(som.n_states, 9),
                        action_values=torch.zeros(9)).read_bytes()
    for keep in (len(whole) // 2, len(whole) - 1):  # cut in the middle, or by its last byte only
        cut = tmp_path / f"cut{suffix}"
        cut.write_bytes(whole[:keep])
        with pytest.raises(ExportError) as exc:
            load_policy(cut)
        text = str(exc.value)
        assert str(cut) in text and "truncated" in text and "Errno" not in text and "OSError" not in text, text


@needs_safetensors
def test_the_format_follows_the_suffix_and_a_contradicting_format_is_refused(run, recorded_sonar, tmp_path, capsys):
    from safetensors.torch import load_file

    live = live_omega(run, recorded_sonar)
    out = tmp_path / "p.safetensors"
    assert main(["export", "--run", str(run), "--out", str(out)]) == 0  # no --format: by the suffix
    assert "as safetensors" in capsys.readouterr().out
    assert "greedy" in load_file(str(out))
    assert torch.equal(load_policy(out)(recorded_sonar), live)
    for name, fmt in (("q.safetensors", "pt"), ("q.pt", "safetensors"), ("q.pth", "safetensors")):
        bad = tmp_path / name
        assert main(["export", "--run", str(run), "--out", str(bad), "--format", fmt]) == 2
        err = capsys.readouterr().err
        assert str(bad) in err and f"format {fmt!r} does not match" in err, err
        assert not bad.exists()
    tensors, meta = read_policy_file(run / "policy.pt")
    with pytest.raises(ExportError, match=re.escape(str(tmp_path / "w.safetensors"))):
        write_policy_file(tmp_path / "w.safetensors", tensors, meta, "pt")
    with pytest.raises(ExportError, match="does not match"):
        save_policy(tmp_path / "w.pt", som=load_som("default"), q=tensors["q"], action_values=tensors["action_values"],
                    fmt="safetensors")
    # other suffixes take either format; readers go by the content, not the name
    for name, fmt in (("a.bin", "safetensors"), ("b.bin", "pt"), ("c", None)):
        path = write_policy_file(tmp_path / name, tensors, meta, fmt)
        assert torch.equal(load_policy(path)(recorded_sonar), live)
    (tmp_path / "pt-content.safetensors").write_bytes((run / "policy.pt").read_bytes())
    (tmp_path / "st-content.pt").write_bytes(out.read_bytes())
    for path in (tmp_path / "pt-content.safetensors", tmp_path / "st-content.pt"):
        assert torch.equal(load_policy(path)(recorded_sonar), live)
        assert read_policy_file(path)[0].keys() == tensors.keys()


@pytest.fixture(scope="module")
def advice_policy(tmp_path_factory):
    """A policy whose greedy action is advice2 in some states, advice1 in others, base actions elsewhere."""
    from torch_garl.rules.advice import make_advice

    advice = make_advice((1.0, 1.7))
    q = -torch.rand(220, 11, generator=torch.Generator().manual_seed(0))
    q[:60, 9] = 1.0
    q[60:120, 10] = 1.0
    path = save_policy(tmp_path_factory.mktemp("advice") / "a.pt", som=load_som("default"), q=q,
                       action_values=torch.linspace(-0.698, 0.698, 9), advice=advice)
    return path, advice


@pytest.mark.slow
def test_an_advice_policy_scripts_and_its_exported_copy_runs_with_plain_torch(advice_policy, recorded_sonar, tmp_path):
    path, advice = advice_policy
    policy = load_policy(path)
    omega = policy(recorded_sonar)
    a = policy.action(recorded_sonar)
    assert (a == 9).any() and (a == 10).any() and (a < 9).any()  # every kind of action is exercised
    values = torch.linspace(-0.698, 0.698, 9)
    expected = torch.where(a == 9, advice[0](recorded_sonar),
                           torch.where(a == 10, advice[1](recorded_sonar), values[a.clamp(max=8)]))
    assert torch.equal(omega, expected)
    scripted = torch.jit.script(policy)
    assert torch.equal(scripted(recorded_sonar), omega)
    assert torch.equal(scripted(recorded_sonar.reshape(10, 100, 16)), omega.reshape(10, 100))
    exported = torch.export.export(policy, (recorded_sonar[:8],))
    assert torch.equal(exported.module()(recorded_sonar[:8]), omega[:8])
    # what the README says: a torch.export copy runs without torch_garl; the ten-line loader refuses advice policies
    batch = torch.export.Dim("batch")
    torch.export.save(torch.export.export(policy, (recorded_sonar[:8],), dynamic_shapes=({0: batch},)),
                      tmp_path / "policy.pt2")
    torch.save(recorded_sonar, tmp_path / "sonar.pt")
    out = run_without_torch_garl(
        "import torch\n"
        f"m = torch.export.load({str(tmp_path / 'policy.pt2')!r}).module()\n"
        f"torch.save(m(torch.load({str(tmp_path / 'sonar.pt')!r})), {str(tmp_path / 'omega.pt')!r})\n"
        "try:\n"
        + "".join("    " + line + "\n" for line in readme_loader().replace('"policy.pt"', repr(str(path))).splitlines())
        + "except AssertionError as exc:\n    print('refused:', exc)\n")
    assert torch.equal(torch.load(tmp_path / "omega.pt"), omega)
    assert "refused:" in out and "advice" in out


# ------------------------------------------------------------------------------------ DQN runs


def dqn_run(out, *extra):
    """A tiny DQN run (a few hundred steps: an untrained but non-constant network)."""
    cfg = load_config(RunConfig, "ttd", ["learner=dqn", "convergence.max_steps=400", "dqn.warmup=100",
                                         "logging.log_every=200", "logging.checkpoint_every=100000", *extra])
    train(cfg, out)
    return out


@pytest.fixture(scope="module")
def dqn(tmp_path_factory):
    return dqn_run(tmp_path_factory.mktemp("dqn") / "run")


@pytest.mark.slow
def test_a_dqn_run_exports_and_loads_as_its_network(dqn, recorded_sonar, tmp_path, capsys):
    from torch_garl.learners.dqn import load_dqn_policy

    net = load_dqn_policy(dqn / "policy.pt")
    live = net.action_values[net.act(recorded_sonar)]
    assert live.unique().numel() > 1
    paths = [tmp_path / "d.pt"] + ([tmp_path / "d.safetensors"] if HAS_SAFETENSORS else [])
    for out in paths:
        assert main(["export", "--run", str(dqn), "--out", str(out)]) == 0
        assert "(dqn)" in capsys.readouterr().out
        policy = load_policy(out)
        assert isinstance(policy, ExportedDQNPolicy)
        meta = policy.metadata
        assert meta["format"] == "torch_garl.dqn_policy" and meta["version"] == 1 and meta["learner"] == "dqn"
        assert meta["source_run"] == str(dqn) and meta["config"]["learner"] == "dqn" and meta["hidden"] == [64, 64]
        assert torch.equal(policy(recorded_sonar), live)
        assert torch.equal(policy.action(recorded_sonar), net.act(recorded_sonar))
        assert torch.equal(torch.jit.script(policy)(recorded_sonar), live)
        assert torch.equal(torch.export.export(policy, (recorded_sonar[:8],)).module()(recorded_sonar[:8]), live[:8])
        assert policy(recorded_sonar.reshape(10, 100, 16)).shape == (10, 100)
    assert torch.equal(load_policy(dqn / "policy.pt")(recorded_sonar), live)  # the run's own file loads too
    # tampered networks are refused, naming the file
    payload = torch.load(paths[0], weights_only=True)
    cases = {"layer": (lambda t: t.update({"mlp.2.weight": t["mlp.2.weight"][:, :10]}), "mlp.2.weight must be"),
             "missing": (lambda t: t.pop("mlp.4.bias"), "missing tensor(s) mlp.4.bias"),
             "actions": (lambda t: t.update(action_values=t["action_values"][:5]), "action_values has 5 actions"),
             "nan": (lambda t: t["mlp.0.weight"].fill_(float("nan")), "non-finite")}
    for name, (change, message) in cases.items():
        bad = tamper(paths[0], tmp_path / f"{name}.pt", lambda p, change=change: change(p["tensors"]))
        with pytest.raises(ExportError) as err:
            load_policy(bad)
        assert message in str(err.value) and str(bad) in str(err.value), name
    torch.save(payload, tmp_path / "intact.pt")
    assert torch.equal(load_policy(tmp_path / "intact.pt")(recorded_sonar), live)


@pytest.mark.slow
def test_a_dqn_run_with_advice_exports_its_advice_blocks(tmp_path, recorded_sonar):
    from torch_garl.rules.advice import make_advice

    run = dqn_run(tmp_path / "run", "advice.alphas=[1.7]", "convergence.max_steps=300")
    path, meta = export_run(run, tmp_path / "d.pt")
    assert meta["fuzzy"]["rules"] and meta["advice_limit"] > 0
    with pytest.raises(ExportError, match="torch-garl export"):  # the run's own file lacks the advice rules
        load_policy(run / "policy.pt")
    tensors = torch.load(path, weights_only=True)["tensors"]
    assert tensors["advice_alpha"].tolist() == [pytest.approx(1.7)]
    tensors["mlp.4.bias"][9] = 1e6  # make the advice action greedy everywhere
    forced = load_policy(write_policy_file(tmp_path / "forced.pt", tensors, meta))
    expected = make_advice((1.7,))[0](recorded_sonar)
    assert torch.equal(forced(recorded_sonar), expected)
    assert torch.equal(torch.jit.script(forced)(recorded_sonar), expected)


@pytest.mark.slow  # (a longer check, moved to the slow command to keep the fast one within 3 min)
def test_the_readme_loader_refuses_a_dqn_file_in_words(tmp_path):
    torch.save({"format": "torch_garl.dqn_policy", "version": 1, "metadata": "{}", "tensors": {}}, tmp_path / "policy.pt")
    script = "import os\nos.chdir(%r)\n" % str(tmp_path) + readme_loader()
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert res.returncode != 0 and "AssertionError: a torch_garl.dqn_policy file (DQN?)" in res.stderr
    assert "KeyError" not in res.stderr


# ------------------------------------------------------------------ every shipped mapper (issue 32 item 1)

MAPPERS = {  # a shipped SOM by name, or a mapper config of configs/mappers/ (trained here on the drive's readings)
    "default": "default",  # the paper's layout: the fixed tensors
    "general": "general",  # one map over the derived features (configs/ga_rl_general.yaml)
    "one layer, raw sonar": "raw1",
    "three maps": "paper_features",
    "memory of the turn": "general_turn",
    "memory of the action": "general_action",
    "two layers with memory": "paper_turn",
}
CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "mappers"
ACTIONS = torch.deg2rad(torch.arange(-40.0, 41.0, 10.0))


def mapper_policy(name, sonar, path):
    """A policy file over mapper ``name`` with a random Q (every state's greedy action drawn)."""
    from torch_garl.config import load_config
    from torch_garl.perception.som import SomConfig, TwoLayerSOM

    if name in ("default", "general"):
        som = load_som(name)
    else:
        cfg = load_config(SomConfig, str(CONFIGS / f"{name}.yaml"), ["epochs=1"])
        som = TwoLayerSOM(cfg).fit(sonar)
    q = -torch.rand(som.n_states, 9, generator=torch.Generator().manual_seed(1))
    return som, save_policy(path, som=som, q=q, action_values=ACTIONS)


def policy_inputs(som, sonar):
    """The policy's inputs for readings [N, 16]: (sonar,), or (sonar, omega [N, 1]) for a mapper with memory."""
    if som.memory_slots == 1:
        return (sonar,)
    return sonar, ACTIONS[torch.randint(9, (len(sonar),), generator=torch.Generator().manual_seed(2))][:, None]


def run_readme_loader(path, sonar):
    """The README's plain-torch loader on ``path``: omega [N], or the AssertionError it refuses with."""
    scope = {}
    try:
        exec(readme_loader().replace('"policy.pt"', repr(str(path))), scope)
    except AssertionError as exc:
        return exc
    return scope["angular_velocity"](sonar)


SLOW_EXPORTS = {"three maps", "memory of the action", "two layers with memory"}  # the same paths as the fast ones, longer


@pytest.mark.parametrize("name", [pytest.param(v, id=k, marks=[pytest.mark.slow] if k in SLOW_EXPORTS else [])
                                  for k, v in MAPPERS.items()])
def test_every_shipped_mapper_exports_loads_and_runs_as_a_torch_export_program(name, recorded_sonar, tmp_path):
    """A policy over each shipped mapper: written in both formats, loaded, and torch.export-ed with a
    dynamic batch; the exported program (saved and loaded back) gives load_policy's outputs on random
    readings and on readings of a drive in the training world. The README's loader reads the paper's
    layout and refuses any other in words."""
    random = 0.15 + 3.0 * torch.rand(1500, 16, generator=torch.Generator().manual_seed(0))
    som, path = mapper_policy(name, torch.cat([recorded_sonar, random]), tmp_path / "p.pt")
    tensors, meta = read_policy_file(path)
    copies = [write_policy_file(tmp_path / "e.pt", tensors, meta)]
    if HAS_SAFETENSORS:
        copies.append(write_policy_file(tmp_path / "e.safetensors", tensors, meta))
    policy = load_policy(path)
    batch = torch.export.Dim("batch")
    args = policy_inputs(som, random[:8])
    program = torch.export.export(policy, args, dynamic_shapes=tuple({0: batch} for _ in args))
    torch.export.save(program, tmp_path / "p.pt2")
    loaded = torch.export.load(tmp_path / "p.pt2").module()
    for sonar in (random, recorded_sonar):
        inputs = policy_inputs(som, sonar)
        omega = policy(*inputs)
        assert omega.shape == (len(sonar),) and torch.equal(omega, ACTIONS[policy.action(*inputs)])
        assert torch.equal(omega, ACTIONS[load_policy(path).q.argmax(-1)[som(*inputs)]])  # the table drives
        assert torch.equal(loaded(*inputs), omega)
        for copy in copies:
            assert torch.equal(load_policy(copy)(*inputs), omega)
        plain = run_readme_loader(path, sonar)
        if som.is_paper_layout:
            assert torch.equal(plain, omega)
        else:
            assert isinstance(plain, AssertionError) and "som." in str(plain) and "torch.export" in str(plain), plain


@pytest.mark.slow  # (a longer check, moved to the slow command to keep the fast one within 3 min)
def test_the_readme_loader_refuses_a_policy_over_a_mapper_stored_whole_without_a_key_error(tmp_path):
    """What a ga_rl_general run exports (tensors som.clip, som.layer2.*, ...): refused in words."""
    _, path = mapper_policy("general", None, tmp_path / "policy.pt")
    script = "import os\nos.chdir(%r)\n" % str(tmp_path) + readme_loader() + "angular_velocity(torch.rand(4, 16))\n"
    res = subprocess.run([sys.executable, "-c", "import sys\nsys.modules['torch_garl'] = None\n" + script],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode != 0 and "AssertionError" in res.stderr and "KeyError" not in res.stderr, res.stderr
