"""The package's layers (docs/layers.md, "Package layers"): each module imports only from its own layer or below, the
import graph has no cycle, imports sit at the top of a module (but for the few named below), and no
module imports another's private (``_name``) names.

The graph is read from the source with ``ast`` (module-level and function-level imports alike), so
an import hidden inside a function counts as much as one at the top.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "torch_garl"

LAYERS: list[tuple[str, list[str]]] = [  # lowest first; names relative to torch_garl
    ("foundations", ["errors", "yamlio", "version", "assets"]),
    ("simulator", ["sim.nomad", "sim.worldfiles", "sim.sonar", "sim.world", "sim.robot", "sim.simulator", "sim"]),
    ("the schema", ["config"]),
    ("learning rules", ["rules.task", "rules.ga", "rules.ttd", "rules.controllers", "rules.policy", "rules.advice",
                        "rules"]),
    ("the env", ["rules.observation", "rules.env", "rules.ga_collector"]),
    ("perception", ["perception.nearest", "perception.som", "perception.datasets", "perception.build", "perception"]),
    ("files", ["files.layout", "files.runs", "files.checkpoint", "files.trajectory", "files.policy_file", "files.export", "files"]),
    ("learners", ["learners.base", "learners.tabular", "learners.ttd", "learners.local_problems", "learners.garl",
                  "learners.dqn", "learners.batch", "learners.garl_batch", "learners.dqn_batch", "learners",
                  "learners.committee", "learners.train"]),
    ("reports", ["reports.scoring", "reports.sites", "reports.render", "reports.evaluate", "reports.capacity",
                 "reports.curves", "reports"]),
    ("worlds", ["worlds.feasibility", "worlds.worldgen", "worlds.corners", "worlds"]),
    ("experiments", ["experiments.workers", "experiments.compare", "experiments.factors", "experiments.paper", "experiments.generality",
                     "experiments.mappers", "experiments.adaptation", "experiments.corners", "experiments"]),
    ("surface", ["torch_garl", "cli"]),
]

# The package's top level holds only its foundations, the schema and its surface; every other module
# lives in the folder (subpackage) of its layers, and a folder's layers follow one another in LAYERS.
TOP_LEVEL = {"errors", "yamlio", "version", "assets", "config", "torch_garl", "cli"}

# Imports allowed inside a function: (importing module, imported module prefix, why).
IN_FUNCTION_ALLOWED: list[tuple[str, str, str]] = [
    ("*", "ray", "optional dependency (pip install 'torch_garl[ray]')"),
    ("*", "safetensors", "optional dependency (pip install 'torch_garl[safetensors]')"),
    ("*", "torchrl.record.loggers.tensorboard", "optional dependency (TensorBoard)"),
    ("files.runs", "fcntl", "POSIX only: the run lock's flock is a no-op where it is missing"),
    ("reports.render", "matplotlib", "pyplot on the Agg backend and its drawing classes, loaded on first use"),
    ("cli", "", "lazy loading: `torch-garl --help` imports no learner"),
]


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    name = ".".join(parts)
    return name.removesuffix(".__init__")


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


class _Imports(ast.NodeVisitor):
    """Every import of a module: (imported module, names, line, inside a function)."""

    def __init__(self, module: str, is_package: bool, known: set[str]):
        self.package = module if is_package else module.rpartition(".")[0]
        self.known = known
        self.depth = 0
        self.found: list[tuple[str, list[str], int, bool]] = []

    def _function(self, node):
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def visit_Import(self, node: ast.Import):
        for alias in node.names:
            self.found.append((alias.name, [], node.lineno, self.depth > 0))

    def visit_ImportFrom(self, node: ast.ImportFrom):
        if node.level:
            base = self.package.split(".")
            base = base[: len(base) - (node.level - 1)]
            target = ".".join(base + ([node.module] if node.module else []))
        else:
            target = node.module or ""
        for alias in node.names:  # `from .rules import ga` imports the module torch_garl.rules.ga
            sub = f"{target}.{alias.name}"
            if sub in self.known:
                self.found.append((sub, [], node.lineno, self.depth > 0))
            else:
                self.found.append((target, [alias.name], node.lineno, self.depth > 0))


def import_graph(modules: dict[str, Path]) -> dict[str, list[tuple[str, list[str], int, bool]]]:
    known = set(modules)
    graph = {}
    for name, path in modules.items():
        visitor = _Imports(name, path.name == "__init__.py", known)
        visitor.visit(ast.parse(path.read_text(), str(path)))
        graph[name] = visitor.found
    return graph


def _layer_of() -> dict[str, int]:
    out = {}
    for i, (_, names) in enumerate(LAYERS):
        for n in names:
            out["torch_garl" if n == "torch_garl" else f"torch_garl.{n}"] = i
    return out


def _internal(graph, modules):
    """module -> [(imported torch_garl module, names, line, in function)], stripped to the package's own."""
    return {m: [(t, n, l, f) for t, n, l, f in imps if t in modules] for m, imps in graph.items()}


def find_faults(modules: dict[str, Path]) -> list[str]:
    """Every breach of the layering rules, one line each."""
    graph = import_graph(modules)
    internal = _internal(graph, modules)
    layer = _layer_of()
    faults = []
    for m, path in modules.items():
        if m not in layer:
            faults.append(f"{m}: in no layer of tests/test_layers.py (and docs/layers.md): place it")
        top = m.count(".") == 1 and path.name != "__init__.py"  # torch_garl/NAME.py
        if top and m.removeprefix("torch_garl.") not in TOP_LEVEL:
            faults.append(f"{m}: a module at the top level of the package: put it in the folder of its layer")
    for m, imps in internal.items():
        for t, names, line, _ in imps:
            if m in layer and t in layer and layer[t] > layer[m]:
                faults.append(f"{m}:{line} imports {t}, a higher layer ({LAYERS[layer[t]][0]!r} above "
                              f"{LAYERS[layer[m]][0]!r})")
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private and t != m:
                faults.append(f"{m}:{line} imports private name(s) {', '.join(private)} of {t}")
    short = {m: m.removeprefix("torch_garl.") for m in modules}
    for m, imps in graph.items():
        for t, _, line, in_function in imps:
            if not in_function:
                continue
            if not any((who == "*" or who == short[m]) and (t == what or t.startswith(what + ".") or what == "")
                       for who, what, _ in IN_FUNCTION_ALLOWED):
                faults.append(f"{m}:{line} imports {t} inside a function (not in IN_FUNCTION_ALLOWED)")
    faults += [f"import cycle: {' -> '.join(c)}" for c in find_cycles(internal)]
    return faults


def find_cycles(internal) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (or a self-import)."""
    edges = {m: sorted({t for t, _, _, _ in imps}) for m, imps in internal.items()}
    index, low, stack, on, sccs, counter = {}, {}, [], set(), [], [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, []):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in edges.get(v, []):
                sccs.append(comp)

    for v in sorted(edges):
        if v not in index:
            strong(v)
    cycles = []
    for comp in sccs:  # a path around the component, for the message
        members, start = set(comp), min(comp)
        path, seen, v = [start], {start}, start
        while True:
            nxt = next(w for w in edges[v] if w in members)
            if nxt in seen:
                cycles.append(path[path.index(nxt):] + [nxt])
                break
            path.append(nxt)
            seen.add(nxt)
            v = nxt
    return cycles


def test_the_package_keeps_its_layers():
    faults = find_faults(_modules())
    assert not faults, "layering faults:\n" + "\n".join(faults)


def test_every_layer_names_existing_modules():
    modules = _modules()
    missing = [n for _, names in LAYERS for n in names
               if ("torch_garl" if n == "torch_garl" else f"torch_garl.{n}") not in modules]
    assert not missing, f"LAYERS names modules that do not exist: {missing}"


def folder_faults(layers: list[tuple[str, list[str]]]) -> list[str]:
    """Where a folder (subpackage) is not one run of consecutive layers of its own: a folder that shares
    a layer with another folder, or whose layers have another folder's layer between them. The
    top-level modules (:data:`TOP_LEVEL`) belong to no folder."""
    def folder(name: str) -> str:
        return "" if name in TOP_LEVEL else name.split(".")[0]

    faults, seen, last = [], [], None
    for title, names in layers:
        here = sorted({folder(n) for n in names} - {""})
        if len(here) > 1:
            faults.append(f"layer {title!r} mixes the folders {', '.join(here)}: one folder per layer")
        for f in here:
            if f != last and f in seen:
                faults.append(f"folder {f}/ comes back at layer {title!r}, after other folders: "
                              "keep its layers together")
            if f not in seen:
                seen.append(f)
            last = f
    return faults


def test_each_folder_is_one_run_of_layers():
    faults = folder_faults(LAYERS)
    assert not faults, "\n".join(faults)


def _top_level_names(path: Path) -> set[str]:
    """The names a module defines at its top level (classes, functions, assignments)."""
    names = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {t.id for t in targets if isinstance(t, ast.Name)}
    return names


def test_the_confusing_arrangements_are_gone():
    """Issue 24, item 15: each file says what it holds."""
    gone = ["evaluate", "collect", "collectors", "baselines", "plots", "data", "env", "policy"]
    assert [n for n in gone if (PACKAGE / f"{n}.py").exists()] == []
    modules = _modules()
    assert not any(m.endswith((".collect", ".plots")) for m in modules), "fold: datasets, render"
    assert "class ActionTablePolicy" in (PACKAGE / "rules" / "policy.py").read_text()  # a policy, with the policies
    evaluate = (PACKAGE / "reports" / "evaluate.py").read_text()
    assert "ActionTablePolicy(TensorDictModuleBase)" not in evaluate
    assert "pyplot" not in evaluate and "subplots" not in evaluate  # the figures are render's
    defined = {m: _top_level_names(path) for m, path in modules.items()}
    assert [m for m, names in defined.items() if "AdviceBlock" in names] == ["torch_garl.rules.advice"]  # one name


# ---------------------------------------------------------------------------- the checker can fail


@pytest.mark.parametrize("layers, fault", [
    ([("a", ["rules.task", "perception.som"])], "mixes the folders perception, rules"),
    ([("a", ["rules.task"]), ("b", ["perception.som"]), ("c", ["rules.env"])], "folder rules/ comes back"),
])
def test_the_folder_check_finds_each_kind_of_fault(layers, fault):
    assert any(fault in f for f in folder_faults(layers)), folder_faults(layers)


def _package(tmp_path: Path, files: dict[str, str]) -> dict[str, Path]:
    """The modules of a throw-away torch_garl tree under tmp_path."""
    root = tmp_path / "torch_garl"
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return {".".join(p.relative_to(tmp_path).with_suffix("").parts).removesuffix(".__init__"): p
            for p in sorted(root.rglob("*.py"))}


@pytest.fixture
def fake(tmp_path):
    return lambda files: _package(tmp_path, {"__init__.py": "", **files})


@pytest.mark.parametrize("files, fault", [
    ({"errors.py": "", "rules/__init__.py": "", "rules/env.py": "from ..learners import base\n",
      "learners/__init__.py": "", "learners/base.py": ""}, "imports torch_garl.learners.base, a higher layer"),
    ({"rules/__init__.py": "", "rules/env.py": "from ..perception.som import x\n", "perception/__init__.py": "",
      "perception/som.py": "from .datasets import y\n",
      "perception/datasets.py": "def f():\n    from ..rules.env import z\n"},
     "import cycle: torch_garl.perception.datasets -> torch_garl.rules.env"),
    ({"perception/__init__.py": "", "perception/som.py": "def f():\n    import numpy\n"},
     "imports numpy inside a function"),
    ({"rules/__init__.py": "", "rules/ttd.py": "", "rules/policy.py": "from .ttd import _private\n"},
     "imports private name(s) _private"),
    ({"brand_new.py": ""}, "torch_garl.brand_new: in no layer"),
    ({"brand_new.py": ""}, "torch_garl.brand_new: a module at the top level"),
    ({"rules/__init__.py": "", "rules/brand_new.py": ""}, "torch_garl.rules.brand_new: in no layer"),
])
def test_the_checker_finds_each_kind_of_fault(fake, files, fault):
    modules = fake(files)
    faults = find_faults(modules)
    assert any(fault in f for f in faults), faults


def test_the_checker_allows_what_is_documented(fake):
    modules = fake({"files/__init__.py": "",
                    "files/runs.py": ("def f():\n    from torchrl.record.loggers.tensorboard import T\n"
                                      "    import fcntl\n"),
                    "files/policy_file.py": "def g():\n    from safetensors import safe_open\n",
                    "cli.py": "def h():\n    from .learners.train import train\n", "learners/__init__.py": "",
                    "learners/train.py": "from ..errors import E\n", "errors.py": "", "rules/__init__.py": "",
                    "rules/ttd.py": "from .. import version\n", "version.py": "__version__ = '0'\n",
                    "rules/env.py": "from .ttd import __all__\n",
                    "reports/__init__.py": "", "reports/render.py": "def p():\n    import matplotlib\n"})
    assert [f for f in find_faults(modules) if "in no layer" not in f] == []


def test_the_wheel_ships_every_folder():
    """pyproject's ``packages`` names every subpackage of torch_garl (a folder left out would be missing
    from an installed wheel, yet found in a source checkout)."""
    import tomllib

    listed = set(tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    folders = {".".join(p.parent.relative_to(PACKAGE.parent).parts) for p in PACKAGE.rglob("__init__.py")}
    assert folders - listed == set(), f"pyproject.toml's packages lacks {sorted(folders - listed)}"
