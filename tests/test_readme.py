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
    from torch_garl.export import save_policy
    from torch_garl.som import load_som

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
    assert command2.endswith('.venv/bin/pytest -m "not slow"')
    assert slow == ".venv/bin/pytest -m slow"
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
    assert marked >= 3 and unmarked >= 100, (marked, unmarked)
