"""The README works as written: every ```python block runs, and CI runs exactly its test commands."""

import re
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PYTHON_BLOCKS = re.findall(r"^```python\n(.*?)^```", README, re.S | re.M)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """What the blocks read: a `policy.pt` (the default SOM and a random Q-table, no advice) in the
    working directory, as `torch-garl export` writes it."""
    from torch_garl.files.export import save_policy
    from torch_garl.perception.som import load_som

    d = tmp_path_factory.mktemp("readme")
    som = load_som("default")
    q = -torch.rand(som.n_states, 9, generator=torch.Generator().manual_seed(0))
    save_policy(d / "policy.pt", som=som, q=q, action_values=torch.linspace(-40, 40, 9).deg2rad())
    return d


def test_the_readme_has_its_python_blocks():
    assert len(PYTHON_BLOCKS) >= 3


@pytest.mark.parametrize("block", PYTHON_BLOCKS, ids=[f"block{i}" for i in range(len(PYTHON_BLOCKS))])
def test_every_python_block_runs_as_written(block, workdir, monkeypatch):
    """Each block alone, in a fresh namespace (its own imports only), in a directory holding what it reads."""
    monkeypatch.chdir(workdir)
    exec(compile(block, "README.md python block", "exec"), {"__name__": "__readme__"})


def _readme_commands() -> list[str]:
    """The test commands the README documents: command 2, and the slow checks of its Tests section."""
    command2 = re.search(r"^# 2\. .*\n(.*)$", README, re.M).group(1).strip()
    tests = re.search(r"^## Tests\n+```bash\n(.*?)```", README, re.S | re.M).group(1)
    slow = [line.split("#")[0].strip() for line in tests.splitlines() if "-m slow" in line]
    return [command2, *slow]


def test_ci_runs_the_readme_test_commands_exactly():
    ci = (ROOT / ".ci" / "run").read_text()
    command2, slow = _readme_commands()
    assert command2.endswith('.venv/bin/pytest -m "not slow" -n auto')
    assert slow == ".venv/bin/pytest -m slow -n auto"
    lines = [line.strip() for line in ci.splitlines()]
    assert command2 in lines and slow in lines, "the README's commands, verbatim, one a line"
    assert lines.index(command2) < lines.index(slow)


def test_the_markers_split_the_suite_and_neither_half_is_empty():
    """pytest exits 5 when a selection is empty: both README selections must hold tests."""
    marked = unmarked = 0
    for f in sorted((ROOT / "tests").glob("test_*.py")):
        for chunk in re.split(r"\n(?=(?:@pytest\.mark\.\w+.*\n)*def test_)", f.read_text()):
            if re.search(r"^def test_", chunk, re.M) or chunk.lstrip().startswith("@"):
                head = chunk.split("def test_", 1)[0]
                marked += "@pytest.mark.slow" in head
                unmarked += "@pytest.mark.slow" not in head and "def test_" in chunk
    assert marked >= 2 and unmarked >= 100, (marked, unmarked)


# ------------------------------------------------------------------------------ docs/protocol.md

PROTOCOL = (ROOT / "docs" / "protocol.md").read_text()


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_protocol_keeps_the_section_numbers_the_code_cites():
    titles = re.findall(r"^## §(\d) ", PROTOCOL, re.M)
    assert titles == [str(i) for i in range(1, 10)]


def test_protocol_links_reach_existing_files_and_headings():
    for target, anchor in re.findall(r"\]\(([^)#\s]+\.md)(?:#([^)]+))?\)", PROTOCOL):
        path = (ROOT / "docs" / target).resolve()
        assert path.exists(), target
        if anchor:
            slugs = {_slug(h) for h in re.findall(r"^#+ (.*)$", path.read_text(), re.M)}
            assert anchor in slugs, (target, anchor)


def test_protocol_states_the_values_the_code_uses():
    from torch_garl.config import RunConfig
    from torch_garl.perception.som import SomConfig

    cfg, som = RunConfig(), SomConfig()
    e, t, b, g, c = cfg.env, cfg.ttd, cfg.boltzmann, cfg.ga, cfg.convergence
    stated = [
        f"radius {e.robot_radius} m", f"{e.linear_velocity} m/s", f"{e.control_period} s", f"{e.substeps} pymunk steps",
        f"mounted {e.sonar_mount_radius} m", f"[{e.sonar_min_range}, {e.sonar_max_range}] m", f"{e.sonar_cone_deg:g}° cone",
        f"{e.sonar_rays} rays", f"more than {e.specular_deg:g}° from the normal", f"σ = {e.noise_sigma:.0%}".replace("%", " %"),
        f"{e.outlier_prob:.0%} of readings".replace("%", " %"), f"`d_right` < {e.d_right_min} m", f"`d_right` > {e.d_right_max:.2f} m",
        f"`d_front` < {e.d_front_min:.2f} m", f"k = {e.failure_k} consecutive", f"`back` = {e.restart_back} steps",
        f"up to {e.restart_history} poses", f"[{t.q_low:g}, {t.q_high:g})".replace("-", "−"),
        f"{t.beta}, {t.lmbda}, {t.gamma}, {t.m}", f"T(s) ← {b.decay} · T(s)", f"{b.t0}, {b.floor}",
        f"{g.population} chromosomes: {g.n_greedy} greedy, {g.n_random} random, {g.n_bred} bred",
        f"{g.solve_steps} steps (30 s)", f"| `max_generations` | {g.max_generations},", f"for {g.patience} generations",
        f"10 simulated minutes ({c.window} steps)", f"within {c.max_steps:,} steps", f"every {c.test_every}th failure",
        f"{som.layer1_rows} × {som.layer1_cols} map", f"{som.layer2_rows} × {som.layer2_cols} = **220-unit**",
        f"[{som.clip_min}, {som.clip_max}] m",
    ]
    missing = [s for s in stated if s not in PROTOCOL]
    assert not missing, missing


# ------------------------------------------------------------------------------ torch-garl command lines

PLACEHOLDERS = {"RUN": "runs/x", "DIR": "suites/x", "WORLD": "training", "A": "1.0", "P": "0.1", "N": "1", "M": "1"}
"""Dummy values for the README's placeholders (``--run RUN``, ``[WORLD ...]``, ``--alpha A``)."""


def _torch_garl_lines(text: str) -> list[str]:
    """Every `torch-garl ...` command of ``text``: the lines of its ```bash blocks (continuations joined, `&&`
    chains split, `.venv/bin/torch-garl` too) and its inline code spans that start with `torch-garl `."""
    found = []
    for block in re.findall(r"^```bash\n(.*?)^```", text, re.S | re.M):
        for line in block.replace("\\\n", " ").splitlines():
            for part in line.split("&&"):
                words = part.split()
                if words and words[0].rpartition("/")[2] == "torch-garl":
                    found.append(part.strip())
    prose = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    found += re.findall(r"`((?:\.venv/bin/)?torch-garl [^`]*)`", prose)
    return found


def _argvs(line: str) -> list[list[str]]:
    """The argument lists a README line stands for: comments dropped, [optional] parts kept, each choice of
    an `a|b|c` taken in turn, placeholders given dummy values, `...` dropped."""
    import itertools
    import shlex

    words = []
    for w in shlex.split(line, comments=True)[1:]:
        if "=" not in w:  # `'env.world=[training, corridor]'` is one override, brackets and all
            w = w.strip("[]")
        if w and w != "...":
            words.append([PLACEHOLDERS.get(v, v) for v in w.split("|")])
    return [list(argv) for argv in itertools.product(*words)]


def _subparsers(parser):
    import argparse

    return next((a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction)), {})


def _check_command(line: str) -> None:
    """`line` parses with the real parser: `--help` of each (sub-)subcommand it names exits 0, and every option it
    uses is one of that subcommand's (by its full name); anything else left over is a key=value override."""
    import contextlib
    import io

    from torch_garl.cli import build_parser, main

    def exits(argv) -> object:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            try:
                main(argv)
            except SystemExit as exc:  # argparse's --help and --version: SystemExit(0)
                return exc.code
        return "no exit"

    for argv in _argvs(line):
        parser = build_parser()
        if argv == ["--version"]:
            assert exits(argv) == 0, line
            continue
        path, parsers = [], [parser]
        while len(path) < len(argv) and argv[len(path)] in _subparsers(parsers[-1]):
            parsers.append(_subparsers(parsers[-1])[argv[len(path)]])
            path.append(argv[len(path)])
            assert exits([*path, "--help"]) == 0, f"{line}: `torch-garl {' '.join(path)} --help` does not exit 0"
        assert path, f"{line}: names no subcommand of torch-garl"
        try:
            with contextlib.redirect_stderr(io.StringIO()) as err:
                args, extra = parser.parse_known_args(argv)
        except SystemExit:
            raise AssertionError(f"{line}: {err.getvalue().strip().splitlines()[-1]}") from None
        stray = [w for w in extra if "=" not in w or w.startswith("-")]
        assert not stray and (not extra or hasattr(args, "overrides")), f"{line}: unknown arguments {stray or extra}"
        known = {s for p in parsers for a in p._actions for s in a.option_strings}
        unknown = [w for w in argv if w.startswith("-") and w.split("=")[0] not in known]
        assert not unknown, f"{line}: {' '.join(path)} has no option {unknown} (abbreviations are not allowed)"


README_COMMANDS = _torch_garl_lines(README)


def test_the_readme_has_its_torch_garl_lines():
    named = {_argvs(line)[0][0] for line in README_COMMANDS}
    assert len(README_COMMANDS) >= 25 and {"train", "evaluate", "drive", "worlds", "som", "experiment", "export",
                                           "render", "compare", "collect-sonar", "config", "--version"} <= named


@pytest.mark.parametrize("line", README_COMMANDS, ids=[f"cmd{i}" for i in range(len(README_COMMANDS))])
def test_every_torch_garl_line_of_the_readme_parses(line):
    _check_command(line)


@pytest.mark.parametrize("line, fault", [
    ("torch-garl drive --world training --no-such-option 3 --out d.npz", "no-such-option"),
    ("torch-garl drive --world training --policy nowhere --out d.npz", "invalid choice"),
    ("torch-garl no-such-command --out x", "names no subcommand"),
    ("torch-garl som no-such-sub --out x", "invalid choice"),
    ("torch-garl train --conf configs/ttd.yaml", "abbreviations"),
    ("torch-garl render --out d.png stray", "unknown arguments"),
])
def test_the_command_check_fails_on_a_name_that_does_not_exist(line, fault):
    with pytest.raises(AssertionError, match=fault):
        _check_command(line)
