"""Harden every input: each parser, fed malformed, truncated, random or mutated input, either returns
normally or raises the project's own error type naming the file -- never a foreign exception.

Every parser gets property-based tests (hypothesis) of three kinds: mutations of a valid document's
*data* (delete a key, replace a value by a random scalar / list / mapping, insert junk keys, nest
deeply), mutations of its *text or bytes* (truncate, flip / insert / delete characters, splice in
YAML specials: aliases, recursive anchors, bad tags, impossible dates, huge numbers) and fully random
text or bytes. A test passes an example when the parser returns, or raises the expected subclass of
:class:`torch_garl.errors.TorchGarlError` whose message names the file; anything else propagates and
fails the test.

A fault found but not yet fixed may be listed in ``KNOWN_OPEN`` (tolerated in the property tests so
they keep exploring) and pinned by a strict xfail; there are none now.
"""

from __future__ import annotations

import copy
import io
import itertools
import json
import math
import os
import traceback
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from torch_garl.config import RunConfig, apply_overrides, load_config, to_dict
from torch_garl.errors import CheckpointError, ConfigError, DatasetError, ExportError, TorchGarlError, WorldError
from torch_garl.files.export import load_policy, read_policy_file, save_policy
from torch_garl.files.runs import RunDir, load_checkpoint
from torch_garl.learners.local_problems import PROBLEM_FIELDS
from torch_garl.perception.datasets import load_ring, load_sonar_dataset
from torch_garl.perception.som import SomConfig, load_som, save_som
from torch_garl.rules.advice import load_fuzzy_config, make_advice
from torch_garl.sim.world import load_world

ROOT = Path(__file__).resolve().parents[1]

# HARDENING_EXAMPLES=5000 pytest tests/test_hardening.py runs a longer fuzzing campaign
# a damaged byte that torch reads as the pickle protocol of a file it then loads: torch warns, rightly
pytestmark = pytest.mark.filterwarnings("ignore:Detected pickle protocol:UserWarning")
FUZZ = settings(max_examples=max(200, int(os.environ.get("HARDENING_EXAMPLES", "200"))), deadline=None, database=None, report_multiple_bugs=False,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                       HealthCheck.data_too_large, HealthCheck.filter_too_much])

# (exception type, file of the innermost torch_garl frame) of faults outside the files these tests
# could fix; each is pinned by a test_known_open_* test below. Delete an entry once it is fixed.
KNOWN_OPEN: set = set()  # (exception type, file) pairs tolerated while a fault is open; none now

_names = itertools.count()


def _innermost_torch_garl_file(exc: BaseException) -> str | None:
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if "/torch_garl/" in f.filename.replace("\\", "/")]
    return Path(frames[-1].filename).name if frames else None


def check(parse, path: Path, error: type[TorchGarlError], *args, **kwargs):
    """``parse(path, ...)``: its result, or None when it raised ``error`` naming ``path``.
    Any other exception propagates (and fails the test) unless it is a ``KNOWN_OPEN`` fault."""
    try:
        out = parse(path, *args, **kwargs)
    except error as exc:
        assert path.name in str(exc), f"{type(exc).__name__} does not name the file {path.name}: {exc}"
        fault = str(exc).replace(str(path), "").split("): ")[-1].lstrip(":0123456789 ")
        event(f"{error.__name__}: {' '.join(fault.split()[:4])[:40]}")
        return None
    except Exception as exc:
        if (type(exc), _innermost_torch_garl_file(exc)) in KNOWN_OPEN:
            event(f"known open: {type(exc).__name__} in {_innermost_torch_garl_file(exc)}")
            return None
        raise
    event("returned normally")
    return out


def new_file(tmp_path: Path, content: str | bytes, suffix: str) -> Path:
    path = tmp_path / f"f{next(_names)}{suffix}"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8", errors="surrogatepass")
    return path


# ------------------------------------------------------------------------------------ strategies

HUGE_INTS = [2**63, -(2**63) - 1, 2**64, 10**309, -(10**309), 10**400]
WORDS = ["ccw", "cw", "m", "cm", "mm", "in", "auto", "none", "nearest", "interpolate", "ideal", "noisy", "ttd",
         "ga_rl", "dqn", "csv", "both", "training", "default", "close", "ok", "far", "near", "free", "left",
         "right", "zero", "points", "closed", "solid", "name", "x", "y", "heading_deg", "if", "then", "", " "]

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 40), st.integers(), st.sampled_from(HUGE_INTS),
    st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e3, 1e3), st.sampled_from(WORDS),
    st.text(max_size=12),
)
keys = st.one_of(st.sampled_from(WORDS), st.text(max_size=8), st.integers(-3, 30), st.none(), st.booleans(),
                 st.floats(allow_nan=False))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(keys, inner, max_size=4)), max_leaves=12)

# Raw YAML text that a data structure cannot express: aliases, recursive anchors, tags, bad
# timestamps, numbers beyond float range or beyond Python's int-string limit, deep nesting.
YAML_SPECIALS = [
    "&a [*a]", "&a {k: *a}", "*undefined", "&x 1", "2020-13-45", "2001-02-30", "2001-12-14 25:61:00",
    "!!int abc", "!!float x", "!!int 0x", "!!binary ===", "!!set {a}", "!!omap [a]", "!!pairs [1]",
    "!!timestamp 2020-99-99", "!!python/object:os.system x", "!!bool maybe", "!!null x", "!!str", "!!map [1]",
    "!!seq {a: 1}", "!custom 1", "1" + "0" * 400, "-1" + "0" * 400, "1" * 5000, "0o9", "0x", "0b2", ".inf",
    "-.inf", ".nan", "~", "'unterminated", '"\\x"', "[1, 2", "{a: 1", "? [a]\n: 1", "<<: 5", "<<: [1]",
    "{<<: *undefined}", "[" * 400 + "]" * 400, "[" * 800 + "]" * 800, "{a: " * 300 + "1" + "}" * 300,
    "- " * 300 + "1", "\t", "\x00", "\x85", "\ufeff", "%YAML 1.1\n---", "--- 1\n--- 2", "...", "@", "`",
    "|\n  block", ">-", "[*a, &a 1]",
    "{a: &a [1,1,1,1,1,1,1,1], b: &b [*a,*a,*a,*a,*a,*a,*a,*a], c: &c [*b,*b,*b,*b,*b,*b,*b,*b], "
    "d: &d [*c,*c,*c,*c,*c,*c,*c,*c], name: [*d,*d,*d,*d,*d,*d,*d,*d]}",  # 8**5 nodes once expanded
]
# 8**7 nodes once expanded ("billion laughs"): yamlio refuses it (MAX_NODES) instead of walking it all
YAML_BOMB = ("{a: &a [1,1,1,1,1,1,1,1], b: &b [*a,*a,*a,*a,*a,*a,*a,*a], c: &c [*b,*b,*b,*b,*b,*b,*b,*b], "
             "d: &d [*c,*c,*c,*c,*c,*c,*c,*c], e: &e [*d,*d,*d,*d,*d,*d,*d,*d], f: &f [*e,*e,*e,*e,*e,*e,*e,*e], "
             "name: [*f,*f,*f,*f,*f,*f,*f,*f]}")
JUNK_CHARS = st.sampled_from(list(":-[]{},&*!|>'\"#%@`?\t\n \\") + ["\x00", "\x85", "\ufeff", "é", "0", "9", "."])


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _get(obj, path):
    for p in path:
        obj = obj[p]
    return obj


@st.composite
def mutated_data(draw, base):
    """``base`` (parsed YAML / a payload dict) with one to three structural mutations."""
    data = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(list(_paths(data))))
        op = draw(st.sampled_from(["delete", "replace", "replace", "insert", "nest", "wrap", "empty"]))
        target = _get(data, path)
        if op == "insert" and isinstance(target, (dict, list)):
            if isinstance(target, dict):
                target[draw(keys)] = draw(values)
            else:
                target.insert(draw(st.integers(0, len(target))), draw(values))
            continue
        if op == "delete" and path:
            parent = _get(data, path[:-1])
            del parent[path[-1]]
            continue
        if op == "nest":
            depth = draw(st.integers(1, 150))
            new = target
            for _ in range(depth):
                new = [new]
        elif op == "wrap":
            new = {draw(keys): target}
        elif op == "empty":
            new = draw(st.sampled_from([[], {}, "", None, 0]))
        else:
            new = draw(values)
        if path:
            _get(data, path[:-1])[path[-1]] = new
        else:
            data = new
    return data


def dump_yaml(data) -> str:
    try:
        return yaml.safe_dump(data, sort_keys=False, allow_unicode=True, default_flow_style=None)
    except RecursionError:  # nested too deeply for yaml's dumper: JSON is YAML too
        return json.dumps(data, allow_nan=True, default=str)


@st.composite
def mutated_text(draw, text: str):
    """``text`` with one to four character-level mutations or YAML specials spliced in."""
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["truncate", "flip", "insert", "delete", "special", "special_value",
                                   "duplicate"]))
        n = len(text)
        i = draw(st.integers(0, n))
        if op == "truncate":
            text = text[:i]
        elif op == "flip" and n:
            i = min(i, n - 1)
            text = text[:i] + draw(JUNK_CHARS | st.characters()) + text[i + 1:]
        elif op == "insert":
            text = text[:i] + draw(st.text(JUNK_CHARS, min_size=1, max_size=4)) + text[i:]
        elif op == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 8)):]
        elif op == "special":
            text = text[:i] + draw(st.sampled_from(YAML_SPECIALS)) + text[i:]
        elif op == "special_value":
            lines = text.split("\n")
            candidates = [k for k, line in enumerate(lines) if ": " in line]
            if candidates:
                k = draw(st.sampled_from(candidates))
                line = lines[k]
                lines[k] = line[: line.index(": ") + 2] + draw(st.sampled_from(YAML_SPECIALS)).replace("\n", " ")
                text = "\n".join(lines)
        elif op == "duplicate":
            j = draw(st.integers(i, n))
            text = text[:j] + text[i:j] + text[j:]
    return text


def yaml_inputs(base_texts: list[str]):
    """Mutated data, mutated text, mutated dumps and fully random text or bytes for a YAML parser."""
    bases = [yaml.safe_load(t) for t in base_texts]
    data = st.sampled_from(bases).flatmap(mutated_data).map(dump_yaml)
    text = st.sampled_from(base_texts).flatmap(mutated_text)
    both = data.flatmap(mutated_text)
    rand = st.one_of(st.text(max_size=200), st.text(JUNK_CHARS, max_size=60), st.binary(max_size=200),
                     st.sampled_from(YAML_SPECIALS),
                     st.lists(st.sampled_from(YAML_SPECIALS), min_size=1, max_size=4).map("\n".join))
    return data, text, both, rand


def _read(rel: str) -> str:
    return (ROOT / rel).read_text()


WORLD_TEXTS = [_read("envs/training.yaml"), _read("envs/corridor.yaml")]
RUN_CONFIG_TEXTS = [_read("configs/ttd.yaml"), _read("configs/ga_rl.yaml")]
SOM_CONFIG_TEXT = _read("configs/som.yaml")
RING_TEXT = _read("configs/rings/scitos-g5-uci.yaml")
FUZZY_TEXT = _read("configs/fuzzy.yaml")


def _yaml_tests(name, base_texts, parse, error, suffix=".yaml"):
    """Three property tests (data / text / random) for one YAML parser."""
    data, text, both, rand = yaml_inputs(base_texts)

    @FUZZ
    @given(doc=data)
    def test_mutated_data(tmp_path, doc):
        check(parse, new_file(tmp_path, doc, suffix), error)

    @FUZZ
    @given(doc=st.one_of(text, both))
    def test_mutated_text(tmp_path, doc):
        check(parse, new_file(tmp_path, doc, suffix), error)

    @FUZZ
    @given(doc=rand)
    def test_random(tmp_path, doc):
        check(parse, new_file(tmp_path, doc, suffix), error)

    for t in (test_mutated_data, test_mutated_text, test_random):
        t.__name__ = t.__name__.replace("test_", f"test_{name}_")
        t.__qualname__ = t.__name__
    return test_mutated_data, test_mutated_text, test_random


# ------------------------------------------------------------------------------------ valid inputs


@pytest.mark.parametrize("rel", ["envs/training.yaml", "envs/corridor.yaml", "envs/testing.yaml"])
def test_valid_worlds_load(rel):
    assert load_world(ROOT / rel).walls


@pytest.mark.parametrize("rel", ["configs/ttd.yaml", "configs/ga_rl.yaml"])
def test_valid_run_configs_load(rel):
    """Every value the file sets is the loaded config's; every other key keeps the schema's default."""
    cfg, doc, default = load_config(RunConfig, ROOT / rel), yaml.safe_load((ROOT / rel).read_text()), to_dict(RunConfig())

    def leaves(tree, path=()):
        for k, v in tree.items():
            yield from leaves(v, (*path, k)) if isinstance(v, dict) else [((*path, k), v)]

    loaded = to_dict(cfg)
    for path, value in leaves(loaded):
        given = doc
        for k in path:
            given = given.get(k, {}) if isinstance(given, dict) else {}
        expected = default
        for k in path:
            expected = expected[k]
        if given != {}:
            expected = given
        assert value == expected or (isinstance(value, float) and value == pytest.approx(expected)), ".".join(path)
    assert cfg.learner == doc["learner"]


def test_every_shipped_yaml_file_reads_as_pyyamls_own_loader_reads_it():
    """``read_yaml`` parses with libyaml where PyYAML has it: every shipped YAML file (configs, worlds,
    mappers, rings, the package's assets) gives the data ``yaml.safe_load`` gives and the line of every
    key that PyYAML's pure-Python composer gives."""
    from torch_garl.yamlio import _collect_lines, read_yaml

    files = sorted(p for d in ("configs", "envs", "torch_garl") for p in (ROOT / d).rglob("*.yaml"))
    assert len(files) > 20
    for path in files:
        text = path.read_text(encoding="utf-8")
        doc, lines = read_yaml(path, ConfigError), {}
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        if node is not None:
            _collect_lines(node, (), lines)
        assert doc.data == yaml.load(text, Loader=yaml.SafeLoader) and doc.lines == lines, path


@pytest.mark.parametrize("text", ["a: [1, 2", "a: {b: 1", "a: 1\n b: 2\n", 'a: "x', "a:\n  - 1\n - 2\n",
                                  "a: &x 1\nb: *y\n", "a: !!int abc\n", "a: 1\na: [\n"])
def test_a_refusal_reads_as_pyyamls_pure_python_loader_words_it(text):
    """libyaml's parser words some refusals otherwise and may name another line (an unclosed ``[`` at
    the end of a one-line text: line 2); ``read_yaml`` raises the pure-Python loader's refusal, its
    words and its line."""
    from torch_garl.yamlio import read_yaml

    try:
        yaml.load(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        expected = f"x.yaml:{exc.problem_mark.line + 1}: not valid YAML: {exc.problem or exc}"
    except Exception as exc:
        expected = f"x.yaml: not valid YAML: {type(exc).__name__}: {str(exc)[:200]}"
    else:
        pytest.fail(f"PyYAML reads {text!r}")
    with pytest.raises(ConfigError) as caught:
        read_yaml("x.yaml", ConfigError, text=text)
    assert str(caught.value) == expected


def test_valid_som_config_ring_and_fuzzy_load():
    assert isinstance(load_config(SomConfig, ROOT / "configs/som.yaml"), SomConfig)
    assert load_ring(ROOT / "configs/rings/scitos-g5-uci.yaml").count == 24
    assert len(load_fuzzy_config(ROOT / "configs/fuzzy.yaml").rules) == 10


def test_valid_files_load(tmp_path):
    assert load_som(new_file(tmp_path, som_bytes(), ".pt")).n_states == 220
    assert load_checkpoint(new_file(tmp_path, checkpoint_bytes(), ".pt"))["step"] == 7
    for raw in (policy_bytes(False), policy_bytes(True)):
        path = new_file(tmp_path, raw, ".pt")
        tensors, meta = read_policy_file(path)
        assert tensors["q"].shape[0] == 220 and meta["version"] == 1
        assert load_policy(path)(torch.rand(5, 16) * 3).shape == (5,)
    for text in (CSV_PLAIN, CSV_HEADER, CSV_RING):
        ring = ROOT / "configs/rings/scitos-g5-uci.yaml" if text is CSV_RING else None
        assert len(load_sonar_dataset(new_file(tmp_path, text, ".csv"), ring=ring)) == 3


def test_valid_override_strings_apply():
    cfg = apply_overrides(RunConfig(), ["ttd.lmbda=0.5", "env.actions_deg=[-10, 0, 10]", "seed=3", "som=default",
                                        "advice.alphas=[1.0, 1.7]", "env.world=corridor"])
    assert cfg.ttd.lmbda == 0.5 and cfg.env.actions_deg == [-10.0, 0.0, 10.0] and cfg.seed == 3


# ------------------------------------------------------------------------------------ 1. worlds

test_world_mutated_data, test_world_mutated_text, test_world_random = _yaml_tests(
    "world", WORLD_TEXTS, load_world, WorldError)
test_world_mutated_data = pytest.mark.slow(test_world_mutated_data)  # the longest world run; its text twin stays fast


# ------------------------------------------------------------------------------------ 2. configs

test_run_config_mutated_data, test_run_config_mutated_text, test_run_config_random = _yaml_tests(
    "run_config", RUN_CONFIG_TEXTS, lambda p: load_config(RunConfig, p), ConfigError)
test_run_config_random = pytest.mark.slow(test_run_config_random)  # the longest of these property runs
test_som_config_mutated_data, test_som_config_mutated_text, test_som_config_random = _yaml_tests(
    "som_config", [SOM_CONFIG_TEXT], lambda p: load_config(SomConfig, p), ConfigError)
# the longest of the rest (2-4 s each on the 2-core VM): the slow command, keeping the fast one within three minutes
test_som_config_random, test_som_config_mutated_data, test_run_config_mutated_data = (
    pytest.mark.slow(t) for t in (test_som_config_random, test_som_config_mutated_data, test_run_config_mutated_data))


def _dotted(d, prefix=""):
    for k, v in d.items():
        yield prefix + k
        if isinstance(v, dict):
            yield from _dotted(v, prefix + k + ".")


DOTTED_KEYS = sorted(_dotted(to_dict(RunConfig())))
override_values = st.one_of(
    st.sampled_from(YAML_SPECIALS), st.text(max_size=20), st.text(JUNK_CHARS, max_size=10),
    values.map(lambda v: json.dumps(v, allow_nan=True) if not isinstance(v, dict) or
               all(isinstance(k, str) for k in v) else str(v)),
    st.sampled_from(["0.5", "1", "-1", "0", "true", "null", "[]", "{}", "[1, 2]", "noisy", "ttd", "1e400", "nan"]),
)
override_keys = st.one_of(st.sampled_from(DOTTED_KEYS), st.text(max_size=12),
                          st.lists(st.sampled_from(DOTTED_KEYS + ["", " ", "x"]), min_size=1, max_size=4).map(".".join))
overrides = st.one_of(
    st.tuples(override_keys, override_values).map(lambda kv: f"{kv[0]}={kv[1]}"),
    st.text(max_size=40), st.lists(JUNK_CHARS | st.sampled_from(["=", ".", "ttd", "env"]), max_size=20).map("".join),
)


@FUZZ
@given(items=st.lists(overrides, min_size=1, max_size=3))
def test_random_overrides(items):
    try:
        cfg = apply_overrides(RunConfig(), items)
    except ConfigError as exc:
        assert str(exc)
        return
    except Exception as exc:
        if (type(exc), _innermost_torch_garl_file(exc)) in KNOWN_OPEN:
            return
        raise
    assert isinstance(cfg, RunConfig)


# ------------------------------------------------------------------------------------ 3. rings

test_ring_mutated_data, test_ring_mutated_text, test_ring_random = _yaml_tests(
    "ring", [RING_TEXT], load_ring, DatasetError)
test_ring_random = pytest.mark.slow(test_ring_random)  # the longest ring run; the mutated ones stay fast


# ------------------------------------------------------------------------------------ 4. sonar datasets

_ROW = [f"{0.2 + 0.1 * k:.2f}" for k in range(16)]
CSV_PLAIN = "\n".join(",".join(_ROW) for _ in range(3)) + "\n"
CSV_HEADER = (",".join([f"s{k}" for k in range(16)] + ["x", "y", "heading", "label"]) + "\n"
              + "\n".join(",".join(_ROW + ["1.0", "2.0", "0.5", "wall"]) for _ in range(3)) + "\n")
CSV_RING = "\n".join(",".join([f"{0.5 + 0.01 * k:.3f}" for k in range(24)] + ["Move-Forward"]) for _ in range(3)) + "\n"

csv_cells = st.one_of(st.sampled_from(["", " ", "nan", "inf", "-inf", "-1", "1e400", "0x1", "1_0", "abc", "label",
                                        "x", "y", "heading", '"', '"a,b"', "\x00", "é"]),
                      st.floats(allow_nan=True).map(repr), st.integers().map(str), st.text(max_size=6))


@st.composite
def mutated_csv(draw):
    text = draw(st.sampled_from([CSV_PLAIN, CSV_HEADER]))
    rows = [r.split(",") for r in text.splitlines()]
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["cell", "cell", "drop_cell", "add_cell", "drop_row", "dup_row", "add_row"]))
        r = draw(st.integers(0, len(rows) - 1)) if rows else 0
        if not rows:
            rows.append([])
        row = rows[r]
        c = draw(st.integers(0, max(len(row) - 1, 0)))
        if op == "cell" and row:
            row[c] = draw(csv_cells)
        elif op == "drop_cell" and row:
            del row[c]
        elif op == "add_cell":
            row.insert(c, draw(csv_cells))
        elif op == "drop_row":
            del rows[r]
        elif op == "dup_row":
            rows.insert(r, list(row))
        else:
            rows.insert(r, draw(st.lists(csv_cells, max_size=20)))
    out = "\n".join(",".join(r) for r in rows)
    return draw(mutated_text(out)) if draw(st.booleans()) else out


def _check_dataset(ds, path):
    if ds is None:
        return
    assert len(ds) >= 1, f"{path.name}: an empty dataset instead of a DatasetError"
    assert ds.sonar.ndim == 2 and ds.sonar.shape[1] == 16 and ds.sonar.dtype == torch.float32
    assert ds.labels is None or len(ds.labels) == len(ds)
    assert ds.pose is None or tuple(ds.pose.shape) == (len(ds), 3)


@FUZZ
@given(text=st.one_of(mutated_csv(), st.text(max_size=300), st.binary(max_size=200),
                      st.lists(st.lists(csv_cells, max_size=18).map(",".join), max_size=5).map("\n".join)),
       skip_bad=st.booleans())
def test_csv_dataset_mutated_and_random(tmp_path, text, skip_bad):
    path = new_file(tmp_path, text, ".csv")
    _check_dataset(check(load_sonar_dataset, path, DatasetError, skip_bad=skip_bad), path)


@FUZZ
@given(text=st.one_of(mutated_text(CSV_RING), st.text(max_size=200)), skip_bad=st.booleans(),
       ring=st.one_of(st.just(RING_TEXT), mutated_text(RING_TEXT), st.sampled_from(
           ["label_column: 30", "label_column: 0", "label_column: 24", "count: 1" + "0" * 30, "count: 25",
            "first_angle_deg: 1e308", "units: mm\nmapping: interpolate", "label_column: none"])))
def test_csv_dataset_with_a_ring(tmp_path, text, skip_bad, ring):
    path = new_file(tmp_path, text, ".csv")
    ring_path = new_file(tmp_path, ring, ".yaml")
    try:
        ds = load_sonar_dataset(path, ring=ring_path, skip_bad=skip_bad)
    except DatasetError as exc:
        assert path.name in str(exc) or ring_path.name in str(exc), str(exc)
        return
    _check_dataset(ds, path)


NP_DTYPES = ["float32", "float64", "float16", "int64", "int8", "uint8", "bool", "complex64", "<U3", "datetime64[s]",
             "timedelta64[s]"]


@st.composite
def random_array(draw, rows=None):
    shape = draw(st.one_of(
        st.tuples(st.just(rows) if rows is not None else st.integers(0, 5), st.sampled_from([16, 3, 1, 0, 15, 17])),
        st.lists(st.integers(0, 4), max_size=3).map(tuple)))
    dtype = draw(st.sampled_from(NP_DTYPES))
    base = np.abs(np.random.default_rng(draw(st.integers(0, 2**16))).normal(size=shape)) + 0.2
    fill = draw(st.sampled_from(["ok", "ok", "nan", "inf", "neg", "huge"]))
    if fill != "ok" and base.size:
        idx = draw(st.integers(0, base.size - 1))
        base.reshape(-1)[idx] = {"nan": np.nan, "inf": np.inf, "neg": -1.0, "huge": 1e300}[fill]
    if dtype == "<U3":
        return base.astype(str).astype(dtype)
    with np.errstate(all="ignore"):
        if dtype.startswith(("datetime", "timedelta")):
            return np.nan_to_num(base, posinf=1e9).clip(-1e9, 1e9).astype(np.int64).astype(dtype)
        return base.astype(dtype)


@st.composite
def tensor_tables(draw):
    """A dict of arrays as a sonar .npz / .pt would hold, valid or not."""
    rows = draw(st.integers(1, 5))
    out = {}
    key = draw(st.sampled_from(["sonar", "readings", "other"]))
    out[key] = draw(random_array(rows))
    if draw(st.booleans()):
        out[draw(st.sampled_from(["labels", "label"]))] = draw(st.one_of(
            random_array(rows), st.just(np.array(["a"] * rows)), st.just(np.array("a")), st.just(np.array(["a"])),
            st.lists(st.text(max_size=3), max_size=6).map(np.array)))
    if draw(st.booleans()):
        out["pose"] = draw(st.one_of(random_array(rows), st.just(np.ones((rows, 3))), st.just(np.array(1.0))))
    return out


def _valid_npz() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, sonar=np.ones((3, 16)), pose=np.zeros((3, 3)), labels=np.array(["a", "b", "c"]))
    return buf.getvalue()


@st.composite
def damaged_bytes(draw, raw: bytes):
    """``raw`` truncated, with bytes flipped / inserted / deleted, or random bytes."""
    op = draw(st.sampled_from(["truncate", "truncate", "flip", "insert", "delete", "random", "empty"]))
    if op == "random":
        return draw(st.binary(max_size=400))
    if op == "empty":
        return b""
    i = draw(st.integers(0, len(raw)))
    if op == "truncate":
        return raw[:i]
    if op == "flip":
        out = bytearray(raw)
        for _ in range(draw(st.integers(1, 8))):
            j = draw(st.integers(0, len(out) - 1))
            out[j] = draw(st.integers(0, 255))
        return bytes(out)
    if op == "insert":
        return raw[:i] + draw(st.binary(min_size=1, max_size=16)) + raw[i:]
    return raw[:i] + raw[i + draw(st.integers(1, 64)):]


@FUZZ
@given(table=tensor_tables(), skip_bad=st.booleans())
def test_npz_dataset_random_arrays(tmp_path, table, skip_bad):
    path = tmp_path / f"f{next(_names)}.npz"
    np.savez(path, **table)
    _check_dataset(check(load_sonar_dataset, path, DatasetError, skip_bad=skip_bad), path)


@FUZZ
@given(raw=damaged_bytes(_valid_npz()), suffix=st.sampled_from([".npz", ".pt", ".pth"]), skip_bad=st.booleans())
def test_tensor_dataset_damaged_bytes(tmp_path, raw, suffix, skip_bad):
    path = new_file(tmp_path, raw, suffix)
    _check_dataset(check(load_sonar_dataset, path, DatasetError, skip_bad=skip_bad), path)


TORCH_DTYPES = [torch.float32, torch.float64, torch.float16, torch.bfloat16, torch.int64, torch.int32, torch.uint8,
                torch.bool, torch.complex64]


@st.composite
def random_tensor(draw, like: torch.Tensor | None = None):
    if like is not None and draw(st.booleans()):
        shape = tuple(like.shape)
    else:
        shape = draw(st.one_of(st.lists(st.integers(0, 6), max_size=3).map(tuple),
                               st.tuples(st.integers(0, 5), st.sampled_from([16, 4, 5, 9]))))
    dtype = draw(st.sampled_from(TORCH_DTYPES)) if like is None or draw(st.booleans()) else like.dtype
    g = torch.Generator().manual_seed(draw(st.integers(0, 2**16)))
    x = torch.rand(shape, generator=g, dtype=torch.float64) * draw(st.sampled_from([1.0, 3.0, 300.0, -1.0]))
    fill = draw(st.sampled_from(["ok", "ok", "nan", "inf", "big", "neg", "zero"]))
    if fill != "ok" and x.numel():
        idx = draw(st.integers(0, x.numel() - 1))
        x.view(-1)[idx] = {"nan": math.nan, "inf": math.inf, "big": 1e12, "neg": -5.0, "zero": 0.0}[fill]
    x = x.to(dtype)
    if draw(st.integers(0, 9)) == 0 and x.dim() > 0:
        x = x.to_sparse()
    return x


torch_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-5, 40), st.sampled_from([2**40, 10**12, 10**400]),
              st.floats(allow_nan=True), st.text(max_size=8), random_tensor()),
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(keys, inner, max_size=3),
                            st.lists(inner, max_size=3).map(tuple)),
    max_leaves=6)


@FUZZ
@given(obj=st.one_of(tensor_tables().map(lambda d: {k: torch.as_tensor(v) if v.dtype.kind in "biufc" else v.tolist()
                                                     for k, v in d.items()}),
                     st.dictionaries(st.sampled_from(["sonar", "readings", "labels", "label", "pose", "x"]),
                                     torch_values, max_size=4),
                     torch_values),
       skip_bad=st.booleans())
def test_pt_dataset_random_objects(tmp_path, obj, skip_bad):
    path = tmp_path / f"f{next(_names)}.pt"
    torch.save(obj, path)
    _check_dataset(check(load_sonar_dataset, path, DatasetError, skip_bad=skip_bad), path)


# ------------------------------------------------------------------------------------ 5. fuzzy configs

test_fuzzy_mutated_data, test_fuzzy_mutated_text, test_fuzzy_random = _yaml_tests(
    "fuzzy", [FUZZY_TEXT], load_fuzzy_config, ConfigError)
# the longest property runs (fuzzy rules are parsed and built into a controller per example): slow command
test_fuzzy_mutated_data, test_fuzzy_mutated_text, test_fuzzy_random = (
    pytest.mark.slow(t) for t in (test_fuzzy_mutated_data, test_fuzzy_mutated_text, test_fuzzy_random))


# ------------------------------------------------------------------------------------ 6. SOM files


def _saved(obj) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


@lru_cache(maxsize=None)
def som_bytes() -> bytes:
    buf = io.BytesIO()
    som = load_som("default")
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = save_som(som, Path(d) / "som.pt")
        buf.write(path.read_bytes())
    return buf.getvalue()


def som_payload() -> dict:
    return torch.load(io.BytesIO(som_bytes()), weights_only=True)


# config values stay small so that no mutated SOM asks for gigabytes (a KNOWN size limit is not checked)
som_values = st.one_of(st.none(), st.booleans(), st.integers(-3, 12), st.sampled_from([10**15, 2**64, 10**400]),
                       st.floats(allow_nan=True), st.text(max_size=6), st.lists(st.integers(-3, 20), max_size=6),
                       random_tensor(), st.dictionaries(keys, st.integers(-3, 12), max_size=3))


@st.composite
def mutated_som_payload(draw):
    p = som_payload()
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from(["top", "config", "state_dict", "state_dict"]))
        target = p if where == "top" or not isinstance(p.get(where), dict) else p[where]
        op = draw(st.sampled_from(["delete", "replace", "insert"]))
        if op == "insert" or not target:
            target[draw(keys)] = draw(som_values)
            continue
        k = draw(st.sampled_from(sorted(target, key=repr)))
        if op == "delete":
            del target[k]
        elif where == "state_dict" and isinstance(target[k], torch.Tensor) and draw(st.booleans()):
            target[k] = draw(random_tensor(like=target[k]))
        else:
            target[k] = draw(som_values)
    return p


@FUZZ
@given(raw=st.one_of(st.builds(som_bytes).flatmap(damaged_bytes), mutated_som_payload().map(_saved),
                     torch_values.map(_saved)))
def test_som_files(tmp_path, raw):
    check(load_som, new_file(tmp_path, raw, ".pt"), CheckpointError)


# ------------------------------------------------------------------------------------ 7. checkpoints


@lru_cache(maxsize=None)
def checkpoint_bytes() -> bytes:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        run = RunDir(Path(d) / "run")
        path = run.save_checkpoint({"step": 7, "q": torch.zeros(220, 9), "rng": torch.zeros(5, dtype=torch.uint8),
                                    "stats": {"failures": 3, "minutes": 1.5}})
        return path.read_bytes()


@st.composite
def mutated_checkpoint(draw):
    p = torch.load(io.BytesIO(checkpoint_bytes()), weights_only=True)
    k = draw(st.sampled_from(sorted(p)))
    op = draw(st.sampled_from(["delete", "replace", "insert"]))
    if op == "delete":
        del p[k]
    elif op == "replace":
        p[k] = draw(torch_values)
    else:
        p[draw(keys)] = draw(torch_values)
    return p


@FUZZ
@given(raw=st.one_of(st.builds(checkpoint_bytes).flatmap(damaged_bytes), mutated_checkpoint().map(_saved),
                     torch_values.map(_saved)))
def test_checkpoint_files(tmp_path, raw):
    check(load_checkpoint, new_file(tmp_path, raw, ".pt"), CheckpointError)


# ------------------------------------------------------------------------------------ 8. exported policies


@lru_cache(maxsize=None)
def policy_bytes(with_advice: bool) -> bytes:
    import tempfile

    som = load_som("default")
    torch.manual_seed(0)
    advice = make_advice((1.0, 1.7)) if with_advice else ()
    q = -torch.rand(220, 9 + len(advice))
    with tempfile.TemporaryDirectory() as d:
        path = save_policy(Path(d) / "policy.pt", som=som, q=q, action_values=torch.linspace(-0.7, 0.7, 9),
                           advice=advice)
        return path.read_bytes()


@st.composite
def tampered_policy(draw):
    p = torch.load(io.BytesIO(policy_bytes(draw(st.booleans()))), weights_only=True)
    meta = json.loads(p["metadata"])
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["tensor_drop", "tensor_replace", "tensor_replace", "tensor_dtype", "tensor_nan",
                                   "tensor_value", "tensor_junk", "top", "meta", "meta_text"]))
        tensors = p.get("tensors")
        if op.startswith("tensor") and isinstance(tensors, dict) and tensors:
            k = draw(st.sampled_from(sorted(tensors, key=repr)))
            t = tensors[k]
            if op in ("tensor_dtype", "tensor_nan", "tensor_value") and not (
                    isinstance(t, torch.Tensor) and t.layout == torch.strided and t.dtype in (torch.float32, torch.int64)):
                op = "tensor_replace"
            if op == "tensor_drop":
                del tensors[k]
            elif op == "tensor_replace" or not isinstance(t, torch.Tensor):
                tensors[k] = draw(random_tensor(like=t if isinstance(t, torch.Tensor) else None))
            elif op == "tensor_dtype":
                tensors[k] = t.to(draw(st.sampled_from(TORCH_DTYPES)))
            elif op == "tensor_nan" and t.numel():
                t = t.double().clone()
                t.view(-1)[draw(st.integers(0, t.numel() - 1))] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
                tensors[k] = t.to(tensors[k].dtype) if tensors[k].is_floating_point() else t.float()
            elif op == "tensor_value" and t.numel():
                t = t.clone()
                t.view(-1)[draw(st.integers(0, t.numel() - 1))] = draw(st.sampled_from([-1, 16, 220, 10**6, 9, 11]))
                tensors[k] = t
            elif op == "tensor_junk":
                tensors[k] = draw(torch_values)
        elif op == "top":
            k = draw(st.sampled_from(["format", "version", "metadata", "tensors", "extra"]))
            if draw(st.booleans()):
                p.pop(k, None)
            else:
                p[k] = draw(st.one_of(torch_values, st.sampled_from([2, 0, "1", 1.0, "torch_garl.policy"])))
        elif op == "meta":
            meta = draw(mutated_data(meta)) if draw(st.booleans()) else copy.deepcopy(meta)
            if isinstance(meta, dict) and draw(st.booleans()):
                meta[draw(st.sampled_from(["version", "format", "advice_limit", "fuzzy"]))] = draw(
                    st.one_of(values, st.sampled_from([2, "1", True, 0, -1.0, 1e400, "torch_garl.policy"])))
            p["metadata"] = json.dumps(meta, allow_nan=True, default=str) if _json_ok(meta) else str(meta)
        else:
            p["metadata"] = draw(st.one_of(st.text(max_size=30), st.sampled_from(["", "[]", "{", "null", '"x"', "1",
                                                                                 "[" * 3000, "1" * 5000]),
                                           mutated_text(str(p.get("metadata", "")))))
    return p


def _json_ok(obj) -> bool:
    try:
        json.dumps(obj, allow_nan=True, default=str)
    except (TypeError, ValueError):
        return False
    return True


def _check_policy(path: Path):
    read = check(read_policy_file, path, ExportError)
    policy = check(load_policy, path, ExportError)
    if policy is not None:
        assert read is not None
        out = policy(torch.rand(6, 16, generator=torch.Generator().manual_seed(0)) * 3)  # a loaded policy runs
        assert out.shape == (6,) and torch.isfinite(out).all()


@FUZZ
@given(payload=tampered_policy())
def test_policy_tampered(tmp_path, payload):
    _check_policy(new_file(tmp_path, _saved(payload), ".pt"))


@FUZZ
@given(raw=st.one_of(st.booleans().map(policy_bytes).flatmap(damaged_bytes), torch_values.map(_saved)),
       suffix=st.sampled_from([".pt", ".pt", ".safetensors"]))
def test_policy_damaged_bytes(tmp_path, raw, suffix):
    _check_policy(new_file(tmp_path, raw, suffix))


# ------------------------------------------------------------------------------------ targeted regressions
# The smallest inputs the property tests found; each is a foreign exception before the fixes.

REGRESSIONS = [
    (load_world, WorldError, "name: &a [*a]\n"),                      # RecursionError in yamlio._collect_lines
    (load_world, WorldError, "name: 2020-13-45\n"),                   # ValueError from yaml's timestamp constructor
    (load_world, WorldError, "name: !!int abc\n"),                    # ValueError from yaml's int constructor
    (load_world, WorldError, "name: !!bool maybe\n"),                 # KeyError from yaml's bool constructor
    (load_world, WorldError, "name: x\nwalls: [{points: [[0, 0], [1" + "0" * 400 + ", 0]]}]\nstart_poses: [[1, 1, 0]]\n"),
    (load_world, WorldError, YAML_BOMB),                              # billion laughs: exponential line collection
    (load_ring, DatasetError, "first_angle_deg: 1" + "0" * 400 + "\n"),  # OverflowError in math.isfinite
    (load_ring, DatasetError, "direction: &a [*a]\n"),
    (load_fuzzy_config, ConfigError, "target: 1" + "0" * 400 + "\ninputs: {}\noutput: {}\nrules: []\n"),
    (lambda p: load_config(RunConfig, p), ConfigError, "seed: 2020-02-30\n"),
    (lambda p: load_config(RunConfig, p), ConfigError, "env:\n  actions_deg: &a [*a]\n"),
]


@pytest.mark.parametrize("parse, error, text", REGRESSIONS)
def test_regressions_yaml(tmp_path, parse, error, text):
    path = new_file(tmp_path, text, ".yaml")
    with pytest.raises(error, match=path.name):
        parse(path)


def test_regressions_datasets(tmp_path):
    cases = [
        ("label_column: 30\n", "\n".join([",".join(["1"] * 16)] * 2)),  # IndexError: label column beyond the row
    ]
    for ring, text in cases:
        path, ring_path = new_file(tmp_path, text, ".csv"), new_file(tmp_path, ring, ".yaml")
        with pytest.raises(DatasetError, match=path.name):
            load_sonar_dataset(path, ring=ring_path)
    with pytest.raises(DatasetError, match=tmp_path.name):
        load_sonar_dataset(tmp_path)  # a directory: IsADirectoryError
    bad = [
        {"sonar": np.ones((3, 16)), "labels": np.array(["a"])},      # IndexError: labels of another length
        {"sonar": np.ones((3, 16)), "pose": np.array(1.0)},          # TypeError: 0-d pose
        {"sonar": np.ones((3, 16)), "pose": np.array(["a"] * 3)},    # TypeError: text pose
        {"sonar": np.full((2, 16), np.nan)},                         # skip_bad: every row bad, yet no error
        {"sonar": np.ones((0, 16))},                                 # no rows at all
        {"sonar": np.ones((3, 16), dtype=complex)},                  # complex readings silently made real
    ]
    for arrays in bad:
        path = tmp_path / f"f{next(_names)}.npz"
        np.savez(path, **arrays)
        with pytest.raises(DatasetError, match=path.name):
            load_sonar_dataset(path, skip_bad=True)
    path = tmp_path / "ragged.pt"
    torch.save({"sonar": [[1.0] * 16, [1.0]]}, path)  # ValueError: a ragged list
    with pytest.raises(DatasetError, match=path.name):
        load_sonar_dataset(path)


@pytest.mark.parametrize("version", [torch.tensor([1, 1]), torch.zeros(2, 0).to_sparse(), True, 1.0, "1"])
def test_regressions_checkpoint_version(tmp_path, version):
    p = torch.load(io.BytesIO(checkpoint_bytes()), weights_only=True)
    p["version"] = version  # a tensor: RuntimeError / NotImplementedError from `!=`
    path = new_file(tmp_path, _saved(p), ".pt")
    with pytest.raises(CheckpointError, match=path.name):
        load_checkpoint(path)


def _policy_payload(with_advice=False) -> dict:
    return torch.load(io.BytesIO(policy_bytes(with_advice)), weights_only=True)


def _tamper(fn, with_advice=False):
    p = _policy_payload(with_advice)
    fn(p)
    return p


def _set_meta(p, **kw):
    m = json.loads(p["metadata"])
    m.update(kw)
    p["metadata"] = json.dumps(m)


POLICY_REGRESSIONS = {
    "metadata not a mapping": lambda p: p.__setitem__("metadata", "[1]"),            # AttributeError
    "tensor not a tensor": lambda p: p["tensors"].__setitem__("front_weight", "x"),  # AttributeError
    "clip not a tensor": lambda p: p["tensors"].__setitem__("clip", "ab"),           # AttributeError
    "0-d layer2_weight": lambda p: p["tensors"].__setitem__("layer2_weight", torch.tensor(1.0)),  # IndexError
    "0-d action_values": lambda p: p["tensors"].__setitem__("action_values", torch.tensor(1.0)),  # IndexError
    "0-d advice_alpha": lambda p: p["tensors"].__setitem__("advice_alpha", torch.tensor(1.0)),    # IndexError
    "meta-device tensor": lambda p: p["tensors"].__setitem__("q", torch.zeros(220, 9, device="meta")),
    "float front_index": lambda p: p["tensors"].__setitem__("front_index", p["tensors"]["front_index"].float()),
    "front_index beyond 15": lambda p: p["tensors"]["front_index"].__setitem__(0, 16),
    "int q": lambda p: p["tensors"].__setitem__("q", p["tensors"]["q"].long()),
    "infinite clip": lambda p: p["tensors"].__setitem__("clip", torch.tensor([0.0, math.inf])),
    "empty weights": lambda p: (p["tensors"].__setitem__("front_weight", torch.zeros(0, 5)),
                                p["tensors"].__setitem__("state_table", torch.zeros(0, dtype=torch.long))),
}
POLICY_ADVICE_REGRESSIONS = {
    "advice_limit a string": lambda p: _set_meta(p, advice_limit="x"),   # ValueError in load_policy
    "negative advice_limit": lambda p: _set_meta(p, advice_limit=-1.0),  # ConfigError in load_policy
    "fuzzy rules not a mapping": lambda p: _set_meta(p, fuzzy=[1]),      # ConfigError in load_policy
}


@pytest.mark.parametrize("name", sorted(POLICY_REGRESSIONS) + sorted(POLICY_ADVICE_REGRESSIONS))
def test_regressions_policy(tmp_path, name):
    advice = name in POLICY_ADVICE_REGRESSIONS
    fn = POLICY_ADVICE_REGRESSIONS[name] if advice else POLICY_REGRESSIONS[name]
    path = new_file(tmp_path, _saved(_tamper(fn, advice)), ".pt")
    with pytest.raises(ExportError, match=path.name):
        read_policy_file(path)
    with pytest.raises(ExportError, match=path.name):
        load_policy(path)


# ------------------------------------------------------------------------------------ once open faults
# Faults found in config.py and som.py, now fixed: each input must give the project's own error.


def test_config_file_huge_integer(tmp_path):
    path = new_file(tmp_path, "ttd:\n  beta: 1" + "0" * 400 + "\n", ".yaml")
    with pytest.raises(ConfigError, match=path.name):
        load_config(RunConfig, path)


@pytest.mark.parametrize("item", ["ttd.beta=1" + "0" * 400, "seed=2020-13-45", "seed=!!int x",
                                  "seed=1" + "0" * 5000, "ttd.m=" + "[" * 3000, "seed=!!bool maybe"])
def test_bad_override_values(item):
    with pytest.raises(ConfigError):
        apply_overrides(RunConfig(), [item])


@pytest.mark.parametrize("fault", ["config clip_max 10**400", "state_dict key 1", "config seed 2**64",
                                   "version tensor", "sparse version"])
def test_damaged_som_files(tmp_path, fault):
    p = som_payload()
    if fault == "config clip_max 10**400":
        p["config"]["clip_max"] = 10**400
    elif fault == "state_dict key 1":
        p["state_dict"][1] = torch.zeros(1)
    elif fault == "config seed 2**64":
        p["config"]["seed"] = 2**64
    elif fault == "version tensor":
        p["version"] = torch.tensor([1, 1])
    else:
        p["version"] = torch.zeros(2, 0).to_sparse()
    path = new_file(tmp_path, _saved(p), ".pt")
    with pytest.raises(CheckpointError, match=path.name):
        load_som(path)


# ------------------------------------------------------------------------------------ 9. checkpoints of real runs
# A real checkpoint (TTD mid-exploration, GA + RL inside a GA phase), mutated tensor by tensor and key by
# key, resumed through the public path (Learner.resume: the run directory's checkpoint.pt into a learner
# of the run's config): it resumes and keeps learning, or it is a CheckpointError naming checkpoint.pt.

RUN_CKPT_CONFIGS = {
    "ttd": ["convergence.max_steps=100000"],
    "ga_rl": ["convergence.max_steps=100000", "ga.population=6", "ga.n_random=2"],
}


@lru_cache(maxsize=None)
def _run_cfg(name: str) -> RunConfig:
    return load_config(RunConfig, name, RUN_CKPT_CONFIGS[name])


@lru_cache(maxsize=None)
def run_checkpoint_bytes(name: str) -> bytes:
    import tempfile

    from torch_garl.learners import learner_class

    learner = learner_class(_run_cfg(name))(_run_cfg(name))
    if name == "ttd":
        for _ in range(150):
            learner.step()
        assert 0 < learner.loss.window < learner.loss.m
    else:
        while not (learner.phase == "ga" and learner.generation >= 1):
            learner.step()
        assert learner.population is not None and learner.fitness is not None
    with tempfile.TemporaryDirectory() as d:
        return RunDir(Path(d)).save_checkpoint(learner.state_dict()).read_bytes()


def _run_checkpoint(name: str) -> dict:
    return torch.load(io.BytesIO(run_checkpoint_bytes(name)), weights_only=True)


def _tensor_paths(obj, prefix=()):
    """Paths of every value in nested dicts (lists and tensors are leaves)."""
    if prefix:
        yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _tensor_paths(v, prefix + (k,))


ODD_SCALARS = [-1, 0, 1, 2**63, 10**400, 1.5, -0.5, math.nan, math.inf, True, False, None, "x", "ttd", "ga",
               [], {}, torch.tensor(1), torch.tensor([1, 2]), torch.tensor(0.5)]


@st.composite
def reshaped(draw, t: torch.Tensor):
    """``t`` with another shape: 0-d, flattened, one row fewer or more, an extra or a dropped dim."""
    if t.layout != torch.strided:  # an earlier mutation's sparse tensor (which has no reshape): its dense form
        t = t.to_dense()
    op = draw(st.sampled_from(["scalar", "flat", "fewer", "more", "unsqueeze", "first", "transpose", "empty"]))
    if op == "scalar":
        return torch.tensor(0.5).to(t.dtype)
    if op == "flat":
        return t.reshape(-1) if t.dim() != 1 else t.reshape(1, -1)
    if op == "fewer" and t.dim() and t.shape[0]:
        return t[:-1].clone()
    if op == "more" and t.dim():
        return torch.cat([t, t[:1]]) if t.shape[0] else torch.zeros((1, *t.shape[1:]), dtype=t.dtype)
    if op == "first" and t.dim() and t.shape[0]:
        return t[0].clone()
    if op == "transpose" and t.dim() >= 2:
        return t.transpose(0, 1).contiguous()
    if op == "empty":
        return t.new_zeros((0, *t.shape[1:]))
    return t.unsqueeze(0).clone()


@st.composite
def mutated_run_checkpoint(draw):
    name = draw(st.sampled_from(["ttd", "ga_rl"]))
    p = _run_checkpoint(name)
    for _ in range(draw(st.integers(1, 2))):
        paths = [x for x in _tensor_paths(p) if x[0] not in ("format", "version")]  # those: test_checkpoint_files
        op = draw(st.sampled_from(["delete", "replace", "dtype", "shape", "shape", "like", "window", "window",
                                   "scalar", "insert"]))
        w = p.get("ttd", {}).get("_extra_state") if isinstance(p.get("ttd"), dict) else None
        if op == "window" and isinstance(w, dict) and w:  # the TTD window: s, a [n] int64, r, u [n] float64
            k = draw(st.sampled_from(sorted(w, key=repr)))
            t = w[k] if isinstance(w[k], torch.Tensor) and w[k].dim() == 1 else None
            wop = draw(st.sampled_from(["drop", "append", "set", "long"]))
            if t is None:
                w[k] = draw(st.sampled_from(ODD_SCALARS))
            elif wop == "drop" and len(t):
                i = draw(st.integers(0, len(t) - 1))
                w[k] = torch.cat([t[:i], t[i + 1:]])
            elif wop == "append":
                w[k] = torch.cat([t, torch.tensor([draw(st.sampled_from([0, 1, -1, 219, 220, 8, 9]))]).to(t.dtype)])
            elif wop == "set" and len(t):
                value = draw(st.sampled_from([219, 220, 8, 9, -1, 2**62, math.nan, math.inf]))
                if t.is_floating_point() or isinstance(value, int):
                    t[draw(st.integers(0, len(t) - 1))] = value
            elif wop == "long":  # every entry as long as m or longer: the window never updates again
                n = draw(st.integers(30, 40))
                for key in w:
                    if isinstance(w[key], torch.Tensor) and w[key].dim() == 1:
                        w[key] = torch.cat([w[key].repeat(n), w[key].new_zeros(n)])[:n]
            continue
        path = draw(st.sampled_from(paths))
        parent, key = _get(p, path[:-1]), path[-1]
        target = parent[key]
        if op == "delete":
            del parent[key]
        elif op == "insert" and isinstance(target, dict):
            target[draw(keys)] = draw(torch_values)
        elif op == "dtype" and isinstance(target, torch.Tensor):
            parent[key] = target.to(draw(st.sampled_from(TORCH_DTYPES)))
        elif op == "shape" and isinstance(target, torch.Tensor):
            parent[key] = draw(reshaped(target))
        elif op == "like" and isinstance(target, torch.Tensor):
            parent[key] = draw(random_tensor(like=target))
        elif op == "scalar" or not isinstance(target, torch.Tensor):
            parent[key] = draw(st.sampled_from(ODD_SCALARS))
        else:
            parent[key] = draw(torch_values)
    return name, p


def _resume_and_step(name: str):
    """Resume the run directory of ``path`` (its checkpoint.pt) through Learner.resume and keep learning."""
    from torch_garl.learners import learner_class

    def resume_it(path: Path):
        learner = learner_class(_run_cfg(name)).resume(_run_cfg(name), RunDir(path.parent))
        for _ in range(3):  # what it accepted, it can learn from (as Learner.run would: until done)
            if learner.done:
                break
            learner.step()
        return learner

    return resume_it


def _write_run_checkpoint(tmp_path: Path, payload) -> Path:
    path = tmp_path / f"run{next(_names)}" / "checkpoint.pt"
    path.parent.mkdir()
    path.write_bytes(_saved(payload))
    return path


@pytest.mark.slow
@FUZZ
@given(case=mutated_run_checkpoint())
def test_run_checkpoints_mutated(tmp_path, case):
    name, payload = case
    check(_resume_and_step(name), _write_run_checkpoint(tmp_path, payload), CheckpointError)


@pytest.mark.parametrize("name", ["ttd", "ga_rl"])
def test_run_checkpoint_unmutated_resumes(tmp_path, name):
    learner = _resume_and_step(name)(_write_run_checkpoint(tmp_path, _run_checkpoint(name)))
    assert learner.steps > 0


def _q_scalar(p):
    p["ttd"]["q"] = torch.tensor(0.5)  # broadcast by q.data.copy_ before the fix: silently accepted


def _window(s, a, r, u):
    return {"s": torch.tensor(s, dtype=torch.int64), "a": torch.tensor(a, dtype=torch.int64),
            "r": torch.tensor(r, dtype=torch.float64), "u": torch.tensor(u, dtype=torch.float64)}


def _window_ragged(p):
    p["ttd"]["_extra_state"] = _window([1, 2], [1], [0.0, 0.0], [0.0, 0.0])  # silently accepted before the fix


def _window_too_long(p):
    p["ttd"]["_extra_state"] = _window([0] * 40, [0] * 40, [0.0] * 40, [0.0] * 40)  # never updated again


RUN_CHECKPOINT_REGRESSIONS = {
    "0-d q": (_q_scalar, r"'ttd\.q'"),
    "float64 q": (lambda p: p["ttd"].__setitem__("q", p["ttd"]["q"].double()), r"'ttd\.q'"),
    "q one action short": (lambda p: p["ttd"].__setitem__("q", p["ttd"]["q"][:, :-1].clone()), r"'ttd\.q'"),
    "ragged window": (_window_ragged, r"'ttd\._extra_state'"),
    "window longer than m": (_window_too_long, r"'ttd\._extra_state'"),
    "window as lists": (lambda p: p["ttd"].__setitem__("_extra_state", {"s": [1], "a": [1], "r": [0.0], "u": [0.0]}),
                        r"'ttd\._extra_state\.s'"),
    "state beyond the SOM": (lambda p: p["ttd"]["_extra_state"]["s"].__setitem__(0, 220),
                             r"'ttd\._extra_state\.s\[0\]'"),
    "no TTD state": (lambda p: p.pop("ttd"), "'ttd'"),
    "0-d temperatures": (lambda p: p["extra"].__setitem__("temperature", torch.tensor(0.5)), "'extra.temperature'"),
    "no env snapshot": (lambda p: p.pop("env"), "'env'"),
    "env sonar of 8": (lambda p: p["env"].__setitem__("sonar", p["env"]["sonar"][:, :8].clone()), r"'env\.sonar'"),
    "torch rng cut": (lambda p: p.__setitem__("torch_rng", p["torch_rng"][:100].clone()), "'torch_rng'"),
    "steps a string": (lambda p: p.__setitem__("steps", "7"), "'steps'"),
    "another learner": (lambda p: p.__setitem__("learner", "ga_rl"), "'ga_rl' run"),
}


@pytest.mark.parametrize("fault", sorted(RUN_CHECKPOINT_REGRESSIONS))
def test_regressions_run_checkpoint(tmp_path, fault):
    fn, key = RUN_CHECKPOINT_REGRESSIONS[fault]
    p = _run_checkpoint("ttd")
    fn(p)
    path = _write_run_checkpoint(tmp_path, p)
    with pytest.raises(CheckpointError, match=rf"checkpoint\.pt.*{key}"):
        _resume_and_step("ttd")(path)


GA_CHECKPOINT_REGRESSIONS = {
    "population of another size": lambda p: p["extra"].__setitem__("population", p["extra"]["population"][:2]),
    "population of floats": lambda p: p["extra"].__setitem__("population", p["extra"]["population"].float()),
    "action beyond the table": lambda p: p["extra"]["population"].__setitem__((0, 0), 99),
    "fitness 0-d": lambda p: p["extra"].__setitem__("fitness", torch.tensor(1.0)),
    "GA phase without a start": lambda p: p["extra"].__setitem__("start", None),
    "problem rows [N, 3]": lambda p: p["extra"].__setitem__("problems", torch.zeros(2, 3, dtype=torch.float64)),
    "an outcome beyond OUTCOMES": lambda p: p["extra"]["problems"].__setitem__((0, 7), 9.0),
    "a solution of a problem never met": lambda p: p["extra"]["solutions"].__setitem__("99", torch.tensor([1])),
    "a solution of float states": lambda p: p["extra"]["solutions"].__setitem__("0", torch.tensor([1.5])),
    "GA phase without a local problem": lambda p: (p["extra"].__setitem__("problems", torch.zeros(0, len(PROBLEM_FIELDS),
                                                                                                dtype=torch.float64)),
                                                   p["extra"].__setitem__("solutions", {})),
}


@pytest.mark.parametrize("fault", sorted(GA_CHECKPOINT_REGRESSIONS))
def test_regressions_ga_checkpoint(tmp_path, fault):
    p = _run_checkpoint("ga_rl")
    GA_CHECKPOINT_REGRESSIONS[fault](p)
    path = _write_run_checkpoint(tmp_path, p)
    with pytest.raises(CheckpointError, match=r"checkpoint\.pt.*'extra"):
        _resume_and_step("ga_rl")(path)


# ------------------------------------------------------------------------------------ 10. trajectory files
# `torch-garl render --trajectory F` (and --run) read .npz trajectories: a file loads and then draws, or
# it is a DatasetError naming it.


@lru_cache(maxsize=None)
def trajectory_bytes(batched: bool) -> bytes:
    import tempfile

    from torch_garl.files.trajectory import save_trajectory

    rng = np.random.default_rng(0)
    lead = (2, 12) if batched else (12,)
    traj = {"pose": rng.uniform(0, 5, (*lead, 3)).astype(np.float32),
            "next_pose": rng.uniform(0, 5, (*lead, 3)).astype(np.float32),
            "sonar": rng.uniform(0.2, 6.5, (*lead, 16)).astype(np.float32),
            "action": rng.integers(0, 9, lead), "omega": rng.uniform(-0.7, 0.7, lead).astype(np.float32),
            "reward": -(rng.uniform(size=lead) < 0.3).astype(np.float32),
            "failure": rng.uniform(size=lead) < 0.1, "bumper": rng.uniform(size=lead) < 0.05}
    if batched:
        del traj["omega"]  # as evaluate_run writes them
    meta = {"world": "training", "policy": "random", "seed": 0} if not batched else \
        {"world": "testing", "run": "runs/x", "policy": "greedy"}
    with tempfile.TemporaryDirectory() as d:
        return save_trajectory(Path(d) / "t.npz", traj, meta).read_bytes()


def _trajectory_arrays(batched: bool) -> dict:
    with np.load(io.BytesIO(trajectory_bytes(batched)), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


META_TEXTS = ["[1]", "1", '"x"', "null", "{", "", "[" * 3000, "1" * 5000, '{"world": 5}', '{"world": null}',
              '{"policy": [1]}', '{"world": "training", "extra": {"a": [1, 2]}}', "NaN", '{"a": 1e999}']


@st.composite
def mutated_trajectory(draw):
    arrays = _trajectory_arrays(draw(st.booleans()))
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["delete", "replace", "reshape", "reshape", "dtype", "junk", "meta", "meta",
                                   "nan", "single"]))
        k = draw(st.sampled_from(sorted(arrays)))
        a = arrays[k]
        if op == "delete":
            del arrays[k]
        elif op == "replace":
            arrays[k] = draw(random_array(rows=a.shape[0] if a.ndim else None))
        elif op == "reshape" and a.ndim:
            shapes = [a.reshape(-1), a[..., :1], a[None], a[:0], a[..., 0:0]] + ([a[0]] if len(a) else [])
            arrays[k] = draw(st.sampled_from(shapes))
        elif op == "dtype":
            kind = draw(st.sampled_from(NP_DTYPES))
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", np.exceptions.ComplexWarning)  # complex to real: the file's, not a fault
                try:
                    arrays[k] = a.astype(kind)
                except (ValueError, TypeError):  # e.g. text to numbers
                    arrays[k] = np.zeros(a.shape, dtype=kind)
        elif op == "junk":
            arrays[draw(st.sampled_from(["extra", "labels", "x"]))] = draw(random_array())
        elif op == "meta":
            arrays["meta"] = draw(st.one_of(
                st.sampled_from(META_TEXTS).map(np.array),
                values.filter(_json_ok).map(lambda v: np.array(json.dumps(v, allow_nan=True, default=str))),
                st.just(np.array(["{}"])), st.just(np.array(1.0)), st.just(np.zeros((2, 2)))))
        elif op == "nan" and a.dtype.kind == "f" and a.size:
            a = a.copy()
            a.reshape(-1)[draw(st.integers(0, a.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
            arrays[k] = a
        elif op == "single":  # one .npy array, not an archive
            return a
    return arrays


def _npz_bytes(obj) -> bytes:
    buf = io.BytesIO()
    if isinstance(obj, dict):
        np.savez(buf, **obj)
    else:
        np.save(buf, obj)
    return buf.getvalue()


@lru_cache(maxsize=1)
def _axes():
    from torch_garl.reports.render import pyplot

    return pyplot().subplots()[1]


def _load_and_draw(path: Path):
    """What `torch-garl render` does with a trajectory file: load it, split a batch into one path per
    robot (as --run does), draw each with sonar rays; the world is the metadata's."""
    from torch_garl.files.trajectory import load_trajectory
    from torch_garl.reports.render import draw_trajectory
    from torch_garl.sim.simulator import SimConfig

    traj, meta = load_trajectory(path)
    assert isinstance(meta, dict) and isinstance(meta.get("world", ""), str)
    robots = [traj] if traj["pose"].ndim == 2 else [{k: v[i] for k, v in traj.items()}
                                                    for i in range(traj["pose"].shape[0])]
    ax = _axes()
    ax.cla()
    for one in robots:
        draw_trajectory(ax, one, sonar=SimConfig().sonar, n_rays=1)
    return traj, meta


@FUZZ
@given(raw=st.one_of(mutated_trajectory().map(_npz_bytes), mutated_trajectory().map(_npz_bytes),
                     st.booleans().map(trajectory_bytes).flatmap(damaged_bytes)))
def test_trajectory_files(tmp_path, raw):
    check(_load_and_draw, new_file(tmp_path, raw, ".npz"), DatasetError)


def test_valid_trajectories_load_and_draw(tmp_path):
    for batched in (False, True):
        traj, meta = _load_and_draw(new_file(tmp_path, trajectory_bytes(batched), ".npz"))
        assert traj["pose"].shape[-1] == 3 and meta["policy"] in ("random", "greedy")


TRAJECTORY_REGRESSIONS = {
    "pose of shape [3]": lambda a: a.__setitem__("pose", a["pose"][0]),  # ValueError deep in matplotlib
    "metadata a list": lambda a: a.__setitem__("meta", np.array("[1]")),  # AttributeError: list.get
    "metadata a number array": lambda a: a.__setitem__("meta", np.zeros(3)),
    "world not a string": lambda a: a.__setitem__("meta", np.array('{"world": 5}')),
    "reward one step short": lambda a: a.__setitem__("reward", a["reward"][:-1]),
    "next_pose [T, 2]": lambda a: a.__setitem__("next_pose", a["next_pose"][:, :2]),
    "sonar of 8": lambda a: a.__setitem__("sonar", a["sonar"][:, :8]),
    "text poses": lambda a: a.__setitem__("pose", a["pose"].astype(str)),
    "no steps": lambda a: a.update({k: v[:0] for k, v in a.items() if k != "meta"}),
    "NaN pose": lambda a: a["pose"].__setitem__((0, 0), np.nan),
    "huge number in metadata": lambda a: a.__setitem__("meta", np.array("1" * 5000)),
}


@pytest.mark.parametrize("fault", sorted(TRAJECTORY_REGRESSIONS))
def test_regressions_trajectory(tmp_path, fault):
    from torch_garl.files.trajectory import load_trajectory

    arrays = _trajectory_arrays(False)
    TRAJECTORY_REGRESSIONS[fault](arrays)
    path = new_file(tmp_path, _npz_bytes(arrays), ".npz")
    with pytest.raises(DatasetError, match=path.name):
        load_trajectory(path)
    single = new_file(tmp_path, _npz_bytes(np.zeros((4, 3))), ".npz")  # an .npy: AttributeError on `with`
    with pytest.raises(DatasetError, match=single.name):
        load_trajectory(single)
