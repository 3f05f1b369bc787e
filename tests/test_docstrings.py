"""The docstrings of the public classes and functions a user meets first read as TorchRL's do: a line,
Args (and Keyword Args where there are keyword-only options), and an Examples block that runs (each
is a doctest, run here); provenance (issue numbers, "ours", dates) lives in docs/protocol.md and
docs/evidence.md, not in them."""

import doctest
import inspect
import re

import pytest

from torch_garl.files.export import load_policy
from torch_garl.perception.build import make_env
from torch_garl.perception.som import TwoLayerSOM
from torch_garl.rules.env import Nomad200Env
from torch_garl.rules.ga_collector import GACollector
from torch_garl.rules.ttd import TTDLoss

PUBLIC = {"TTDLoss": TTDLoss, "GACollector": GACollector, "Nomad200Env": Nomad200Env, "TwoLayerSOM": TwoLayerSOM,
          "make_env": make_env, "load_policy": load_policy}
KEYWORD_ONLY = {"TTDLoss", "GACollector", "Nomad200Env", "make_env"}  # these take keyword-only options (or **kw)
PROVENANCE = re.compile(r"\bours\b|\bissue \d+|\b20\d\d-\d\d-\d\d\b", re.IGNORECASE)


@pytest.mark.parametrize("name", list(PUBLIC))
def test_the_examples_run(name):
    tests = doctest.DocTestFinder(recurse=False).find(PUBLIC[name], name, globs={})
    assert tests and tests[0].examples, f"{name}: no Examples block"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report = []
    for test in tests:
        runner.run(test, out=report.append)
    assert runner.failures == 0, "".join(report)


@pytest.mark.parametrize("name", list(PUBLIC))
def test_the_docstring_has_torchrls_sections_and_no_provenance(name):
    doc = inspect.getdoc(PUBLIC[name])
    first, *_ = doc.split("\n\n")
    assert first.endswith("."), f"{name}: the first paragraph is one sentence"
    sections = [line for line in doc.splitlines() if re.fullmatch(r"[A-Z][a-z]+( [A-Z][a-z]+)?:", line)]
    expected = ["Args:", *(["Keyword Args:"] if name in KEYWORD_ONLY else []), "Examples:"]
    assert [s for s in sections if s in ("Args:", "Keyword Args:", "Examples:")] == expected, sections
    assert not PROVENANCE.search(doc), f"{name}: {PROVENANCE.search(doc).group(0)!r} belongs in the docs"


@pytest.mark.parametrize("name", ["TTDLoss", "GACollector", "Nomad200Env"])
def test_every_argument_is_documented(name):
    obj = PUBLIC[name]
    doc = inspect.getdoc(obj)
    params = [p for p in inspect.signature(obj.__init__).parameters if p not in ("self", "kwargs")]
    missing = [p for p in params if not re.search(rf"^\s+{p} \(", doc, re.MULTILINE)]
    assert not missing, f"{name}: {missing} not under Args / Keyword Args"
