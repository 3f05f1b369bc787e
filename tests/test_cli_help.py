"""The command line explains itself: --version, help text on every option, `config show`."""

import argparse

import pytest
import yaml

import torch_garl
from torch_garl.cli import build_parser, main
from torch_garl.config import (OTHER_CONFIGS, RunConfig, available_configs, describe_config, field_comments,
                               from_dict, load_config, run_configs)
from torch_garl.perception.som import SomConfig


def test_version_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"torch-garl {torch_garl.__version__}"


def _parsers(parser: argparse.ArgumentParser, path=("torch-garl",)):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*path, name))


def test_every_option_and_subcommand_has_help_text():
    parser = build_parser()
    assert "`" not in (parser.description or ""), "RST backticks in the top-level description"
    missing = []
    for path, p in _parsers(parser):
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                missing += [f"{' '.join(path)} {c.dest}" for c in action._choices_actions if not c.help]
            elif not action.help:
                missing.append(f"{' '.join(path)} {'/'.join(action.option_strings) or action.dest}")
    assert not missing, missing


def test_config_show_prints_every_key_with_its_comment_and_the_default(capsys):
    assert main(["config", "show", "ga_rl"]) == 0
    out = capsys.readouterr().out
    # each key once, with the schema's comment; a value that differs from the built-in default says so
    assert "learner: ga_rl  # which learning loop (default: ttd)" in out
    assert "  patience: 5  # ... or once the best fitness has not improved" in out
    assert "ttd:  # TTD(λ, m)" in out
    # the printout is itself a config: it reads back into the same RunConfig
    assert from_dict(RunConfig, yaml.safe_load(out)) == load_config(RunConfig, "ga_rl")
    rows = describe_config(RunConfig())
    keys = [k for k, *_ in rows]
    assert len(keys) == len(set(keys)) and "ga.solve_steps" in keys and "env.failure_k" in keys


def test_config_show_reads_the_som_config_over_its_own_schema(capsys):
    assert main(["config", "show", "som"]) == 0
    out = capsys.readouterr().out
    assert from_dict(SomConfig, yaml.safe_load(out)) == load_config(SomConfig, "som")
    assert "layer2_rows: 20  # layer 2: rows x cols = the number of RL states (220)" in out


def test_config_show_of_an_unknown_config_is_one_line_and_exit_2(capsys):
    assert main(["config", "show", "no_such_config"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "shipped configs" in err


def test_the_shipped_run_configs_are_listed_apart_from_the_som_and_fuzzy_files(tmp_path, capsys):
    assert run_configs() == ["dqn", "ga_rl", "ga_rl_advice1", "ga_rl_advice2", "ga_rl_committee", "ga_rl_general", "ga_rl_in_place",
                            "ga_rl_rooms",
                            "ttd"]
    assert sorted(OTHER_CONFIGS) == ["fuzzy", "som"] and set(available_configs()) == {*run_configs(), *OTHER_CONFIGS}
    for name in run_configs():
        load_config(RunConfig, name)
    assert main(["train", "--config", "no_such_config", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert f"shipped configs: {', '.join(run_configs())} (run configs); also fuzzy (" in err
    for name in OTHER_CONFIGS:  # named as what they are, not "unknown key 'description'"
        for argv in (["train", "--config", name, "--out", str(tmp_path / name)],
                     ["compare", "--configs", name, "--seeds", "1", "--out", str(tmp_path / name)]):
            assert main(argv) == 2
            err = capsys.readouterr().err
            assert len(err.splitlines()) == 1 and "unknown key" not in err, err
            assert f"{name}.yaml: {OTHER_CONFIGS[name]}, not a run config; shipped run configs: " \
                   f"{', '.join(run_configs())}" in err
        assert not (tmp_path / name).exists()
    assert main(["config", "show", "fuzzy"]) == 0 and "load_fuzzy_config" in capsys.readouterr().out


@pytest.mark.parametrize("schema", [
    RunConfig,
    SomConfig,
])
def test_every_field_of_the_schema_has_a_comment(schema):
    """Every key `config show` prints carries a one-line comment: a section its docstring's first line,
    a field the comment on its line (a field that only continues the one above says so: "... to")."""
    missing = [key for key, value, default, comment in describe_config(schema()) if not comment]
    assert not missing, f"{schema.__name__}: no comment on {', '.join(missing)}"
    assert field_comments(RunConfig)["seed"].startswith("seeds everything")


# ------------------------------------------------------------------ help that matches the code (issue 32 item 7)

def _option_help(path: tuple[str, ...], dest: str) -> str:
    parsers = dict(_parsers(build_parser()))
    return next(a.help for a in parsers[("torch-garl", *path)]._actions if a.dest == dest)


def _command_help(name: str) -> str:
    top = build_parser()
    action = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction))
    return next(c.help for c in action._choices_actions if c.dest == name)


def test_the_help_names_every_shipped_config_and_som_and_every_study():
    from torch_garl.assets import SHIPPED_SOMS

    assert "ga_rl_general" in run_configs()
    assert all(name in _option_help(("config", "show"), "name") for name in available_configs())
    for command in ("eval", "plot", "capacity"):
        text = _option_help(("som", command), "som")
        assert all(name in text for name in SHIPPED_SOMS) and "file" in text, command
    for study in ("paper", "factor", "generality", "mappers", "adaptation"):
        assert study in _command_help("experiment"), study
    quick = _option_help(("experiment",), "quick")
    assert "paper: 2 seeds" in quick and "generality, adaptation: 1 seed" in quick
    for dest in ("seeds", "first_seed", "learners", "profile", "test_rooms", "test_seed", "proof_seeds", "mappers"):
        assert "adaptation" in _option_help(("experiment",), dest), dest  # cmd_adaptation reads each of them


def test_som_capacity_takes_only_a_sonar_profile(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["som", "capacity", "--som", "default", "--worlds", "training", "--profile", "noisey"])
    assert exc.value.code == 2 and "invalid choice: 'noisey'" in capsys.readouterr().err


def test_som_build_default_without_out_says_it_replaces_the_shipped_som(monkeypatch, capsys):
    import torch_garl.perception.build as build
    from torch_garl.perception.som import default_som_path

    written = []

    class Built:
        n_states = 220

    monkeypatch.setattr(build, "build_default_som", lambda out, **kw: written.append(out) or Built())
    assert main(["som", "build-default"]) == 0
    out = capsys.readouterr().out
    assert written == [default_som_path("default")]
    assert "replaced the shipped 'default' SOM inside the installed torch_garl package" in out
    assert main(["som", "build-default", "--out", "x.pt"]) == 0 and written[-1] == "x.pt"
    assert "installed" not in capsys.readouterr().out
