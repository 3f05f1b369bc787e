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
    ("simulator", ["sim.nomad", "sim.sonar", "sim.world", "sim.robot", "sim.simulator", "sim"]),
    ("pure pieces and the schema", ["task", "ga", "ttd", "controllers", "policy", "config"]),
    ("env", ["env", "collectors"]),
    ("state, data, advice", ["som", "data", "advice", "collect"]),
    ("build", ["build"]),
    ("run files", ["runs", "trajectory", "scoring", "plots", "render", "checkpoint", "policy_file", "feasibility",
                   "worldgen"]),
    ("learners", ["learners.base", "learners.tabular", "learners.ttd", "learners.garl", "learners.dqn",
                  "learners", "baselines"]),
    ("using runs", ["train", "export", "evaluate", "capacity"]),
    ("experiments", ["experiments", "factors", "paper", "generality", "mappers", "adaptation"]),
    ("surface", ["torch_garl", "cli"]),
]

# Imports allowed inside a function: (importing module, imported module prefix, why).
IN_FUNCTION_ALLOWED: list[tuple[str, str, str]] = [
    ("*", "ray", "optional dependency (pip install 'torch_garl[ray]')"),
    ("*", "safetensors", "optional dependency (pip install 'torch_garl[safetensors]')"),
    ("*", "torchrl.record.loggers.tensorboard", "optional dependency (TensorBoard)"),
    ("runs", "fcntl", "POSIX only: the run lock's flock is a no-op where it is missing"),
    ("plots", "matplotlib", "pyplot on the Agg backend, chosen on first use, never at import"),
    ("render", "matplotlib", "drawing classes, loaded with pyplot on first use"),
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
        for alias in node.names:  # `from torch_garl import ga` imports the module torch_garl.ga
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
    for m in modules:
        if m not in layer:
            faults.append(f"{m}: in no layer of tests/test_layers.py (and docs/layers.md): place it")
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


# ---------------------------------------------------------------------------- the checker can fail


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
    ({"errors.py": "", "env.py": "from .learners import base\n", "learners/__init__.py": "",
      "learners/base.py": ""}, "imports torch_garl.learners.base, a higher layer"),
    ({"env.py": "from .som import x\n", "som.py": "from .collect import y\n",
      "collect.py": "def f():\n    from .env import z\n"}, "import cycle: torch_garl.collect -> torch_garl.env"),
    ({"som.py": "def f():\n    import numpy\n"}, "imports numpy inside a function"),
    ({"ttd.py": "", "policy.py": "from .ttd import _private\n"}, "imports private name(s) _private"),
    ({"brand_new.py": ""}, "torch_garl.brand_new: in no layer"),
])
def test_the_checker_finds_each_kind_of_fault(fake, files, fault):
    modules = fake(files)
    faults = find_faults(modules)
    assert any(fault in f for f in faults), faults


def test_the_checker_allows_what_is_documented(fake):
    modules = fake({"runs.py": "def f():\n    from torchrl.record.loggers.tensorboard import T\n",
                    "policy_file.py": "def g():\n    from safetensors import safe_open\n",
                    "cli.py": "def h():\n    from .train import train\n", "train.py": "from .errors import E\n",
                    "errors.py": "", "ttd.py": "from . import version\n", "version.py": "__version__ = '0'\n",
                    "env.py": "from .ttd import __all__\n"})
    assert [f for f in find_faults(modules) if "in no layer" not in f] == []
