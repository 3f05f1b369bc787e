"""The command line answers at once (issue 24, item 1): ``--version``, every ``--help``, ``config show``
of a run config, argument errors and the refusals of bad inputs (a config key that does not exist, a
world or SOM that names no file, a folder that holds no run or one that holds a run already; issue 32
item 2) import neither torch nor TorchRL, and the simulator imports no TorchRL. Each check runs in a
fresh interpreter, where nothing was imported before it. Their speed is a benchmark
(benchmarks/cli_startup.py), not a test."""

import argparse
import json
import subprocess
import sys

import pytest

import torch_garl
from torch_garl.cli import build_parser

HEAVY = ("torch", "torchrl", "tensordict")

RUN = r"""
import contextlib, io, json, sys
argvs = json.loads(sys.argv[1])
codes, out = [], io.StringIO()
with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
    for argv in argvs:
        import torch_garl.cli
        try:
            codes.append(torch_garl.cli.main(argv))
        except SystemExit as exc:  # --version, --help and argparse errors end in SystemExit
            codes.append(exc.code)
print(json.dumps({"codes": codes, "output": out.getvalue(), "loaded": [m for m in %r if m in sys.modules]}))
""" % (HEAVY,)


def _run(argvs: list[list[str]], cwd=None) -> dict:
    res = subprocess.run([sys.executable, "-c", RUN, json.dumps(argvs)], capture_output=True, text=True, timeout=120,
                         cwd=cwd)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def _subcommands(parser: argparse.ArgumentParser, path=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*path, name)
                yield from _subcommands(sub, (*path, name))


@pytest.mark.parametrize("argvs, codes, shows", [
    ([["--version"]], [0], f"torch-garl {torch_garl.__version__}"),
    ([["config", "show", "ga_rl"]], [0], "learner: ga_rl  # which learning loop"),
    ([["config", "show", "fuzzy"]], [0], "torch_garl.rules.advice.load_fuzzy_config"),
    ([["train", "--no-such-option"]], [2], "unrecognized arguments: --no-such-option"),
    ([["drive", "--steps", "0", "--out", "x.npz"]], [2], "expected an integer >= 1, found 0"),
    ([["no-such-command"]], [2], "invalid choice: 'no-such-command'"),
], ids=["version", "config show", "config show fuzzy", "unknown option", "bad value", "unknown command"])
def test_quick_commands_import_no_torch(argvs, codes, shows):
    got = _run(argvs)
    assert got["codes"] == codes and shows in got["output"]
    assert got["loaded"] == [], f"{argvs[0]} imported {got['loaded']}"


REFUSALS = {  # argv (paths relative to a fresh folder that holds one run, "run"), what the one line says
    "train: a typo in a config key": (["train", "--out", "new", "ttd.mm=5"], "ttd.mm"),
    "train: an unknown config": (["train", "--config", "no_such_config", "--out", "new"], "no_such_config"),
    "train: a run there already": (["train", "--out", "run"], "already holds a run"),
    "train --resume: no run": (["train", "--resume", "no/such/run"], "not a run directory"),
    "train --from: no run": (["train", "--from", "no/such/run", "--out", "new"], "not a run directory"),
    "export: no run": (["export", "--run", "no/such/run", "--out", "p.pt"], "not a run directory"),
    "evaluate: no run": (["evaluate", "--run", "no/such/run"], "not a run directory"),
    "render: no run": (["render", "--run", "no/such/run", "--out", "r.png"], "not a run directory"),
    "plot: no run": (["plot", "--run", "no/such/run"], "not a run directory"),
    "plot: not an image file": (["plot", "--run", "run", "--out", "curve.txt"], "expected an image file"),
    "compare: a typo in a config key": (["compare", "--configs", "ttd", "--out", "c", "ttd.mm=5"], "ttd.mm"),
    "train: an unknown world": (["train", "--out", "new", "env.world=atlantis"], "unknown world 'atlantis'"),
    "train: an unknown test world": (["train", "--out", "new", "test.world=atlantis"], "unknown world 'atlantis'"),
    "compare: an unknown world": (["compare", "--configs", "ttd", "--out", "c", "env.world=[training, atlantis]"],
                                  "unknown world 'atlantis'"),
    "drive: an unknown world": (["drive", "--world", "atlantis", "--out", "d.npz"], "unknown world 'atlantis'"),
    "train: a SOM file that is not there": (["train", "--out", "new", "som=no/such/som.pt"],
                                            "no/such/som.pt: SOM file not found"),
    "som eval: a SOM file that is not there": (["som", "eval", "--som", "no/such/som.pt", "--data", "d.npz"],
                                               "no/such/som.pt: SOM file not found"),
    "som capacity: a SOM file that is not there": (["som", "capacity", "--som", "no/such/som.pt", "--worlds", "training"],
                                                   "no/such/som.pt: SOM file not found"),
    "evaluate: an unknown world": (["evaluate", "--run", "run", "--world", "no/such/world.yaml"],
                                   "no/such/world.yaml: file not found"),
    "experiment: a typo in a config key": (["experiment", "paper", "--quick", "--out", "e", "ttd.mm=5"], "ttd.mm"),
}


@pytest.mark.parametrize("name", list(REFUSALS))
def test_refusals_of_bad_inputs_import_no_torch(name, tmp_path):
    from torch_garl.config import RunConfig
    from torch_garl.files.runs import RunDir

    RunDir(tmp_path / "run").write_config(RunConfig())
    argv, says = REFUSALS[name]
    got = _run([argv], cwd=tmp_path)
    assert got["codes"] == [2] and says in got["output"], got
    assert len(got["output"].strip().splitlines()) == 1, got["output"]
    assert got["loaded"] == [], f"{name} imported {got['loaded']}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # nothing written


def test_every_help_imports_no_torch():
    argvs = [["--help"]] + [[*path, "--help"] for path in _subcommands(build_parser())]
    assert ["worlds", "list", "--help"] in argvs and ["som", "capacity", "--help"] in argvs
    got = _run(argvs)
    assert got["codes"] == [0] * len(argvs)
    assert got["output"].count("usage: torch-garl") == len(argvs)
    assert got["loaded"] == [], f"--help imported {got['loaded']}"


@pytest.mark.parametrize("module, free_of", [
    ("torch_garl", HEAVY),
    ("torch_garl.errors", HEAVY),
    ("torch_garl.assets", HEAVY),
    ("torch_garl.version", HEAVY),
    ("torch_garl.sim.nomad", HEAVY),
    ("torch_garl.config", HEAVY),
    ("torch_garl.files.layout", HEAVY),
    ("torch_garl.sim.worldfiles", HEAVY),
    ("torch_garl.cli", HEAVY),
    ("torch_garl.experiments.workers", HEAVY),  # the CLI starts a study's workers before it loads torch
    ("torch_garl.sim", ("torchrl", "tensordict")),  # the simulator: torch, never TorchRL
    ("torch_garl.sim.simulator", ("torchrl", "tensordict")),
])
def test_light_modules_stay_light(module, free_of):
    code = f"import sys, {module}; print([m for m in {free_of!r} if m in sys.modules])"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]", f"import {module} loads {res.stdout.strip()}"


def test_the_lazy_package_keeps_its_public_names():
    from torch_garl import make_env  # noqa: F401  (a from-import of a lazy name)
    from torch_garl.perception.build import make_env as built
    from torch_garl.sim import World

    assert torch_garl.make_env is built and torch_garl.World is World
    assert set(torch_garl.__all__) <= set(dir(torch_garl))
    for name in torch_garl.__all__:
        assert getattr(torch_garl, name) is not None, name
    assert torch_garl.ga.__name__ == "torch_garl.rules.ga"
    with pytest.raises(AttributeError, match="has no attribute 'no_such_name'"):
        torch_garl.no_such_name  # noqa: B018
