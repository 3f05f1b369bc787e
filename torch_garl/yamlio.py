"""YAML reading that remembers where each key sits, so errors can name the file and line.

Imports no torch: the config schema reads YAML through it before anything loads torch."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .errors import TorchGarlError

__all__ = ["YamlDoc", "read_yaml", "short_repr", "format_key"]

Key = tuple  # a path of mapping keys and sequence indices, e.g. ("walls", 2, "points")


class YamlDoc:
    """Parsed YAML data plus the line of every node, for error messages.

    ``doc.where(("walls", 2))`` gives ``"envs/x.yaml:14 (walls[2])"``.
    """

    def __init__(self, data: Any, lines: dict[Key, int], source: str):
        self.data = data
        self.lines = lines
        self.source = source

    def where(self, key: Key = ()) -> str:
        """``file:line (dotted key)`` for ``key``, falling back to its nearest parent's line."""
        probe = tuple(key)
        while probe and probe not in self.lines:
            probe = probe[:-1]
        line = self.lines.get(probe)
        loc = self.source if line is None else f"{self.source}:{line}"
        return f"{loc} ({format_key(key)})" if key else loc


def short_repr(value, limit: int = 80) -> str:
    """``repr(value)`` for an error message, cut to ``limit`` characters (and safe for huge integers)."""
    try:
        text = repr(value)
    except Exception:  # e.g. an int of more than 4300 digits
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def format_key(key: Key) -> str:
    """``("walls", 2, "points")`` -> ``walls[2].points``."""
    out = ""
    for part in key:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


MAX_NODES = 1_000_000  # nodes of a document once its aliases are expanded ("billion laughs" guard)


class _AliasError(Exception):
    """A recursive alias, or aliases that expand beyond MAX_NODES (``args``: message, line)."""


def _collect_lines(node: yaml.Node, key: Key, lines: dict[Key, int], active: set | None = None,
                   count: list | None = None) -> None:
    active = set() if active is None else active
    count = [0] if count is None else count
    count[0] += 1
    if count[0] > MAX_NODES:
        raise _AliasError(f"more than {MAX_NODES} nodes once its aliases are expanded", node.start_mark.line + 1)
    if id(node) in active:
        raise _AliasError("a recursive alias (a node that contains itself)", node.start_mark.line + 1)
    lines[key] = node.start_mark.line + 1
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
        active.add(id(node))
    if isinstance(node, yaml.MappingNode):
        for knode, vnode in node.value:
            name = knode.value
            lines[key + (name,)] = knode.start_mark.line + 1
            _collect_lines(vnode, key + (name,), lines, active, count)
            lines[key + (name,)] = knode.start_mark.line + 1
    elif isinstance(node, yaml.SequenceNode):
        for i, child in enumerate(node.value):
            _collect_lines(child, key + (i,), lines, active, count)
    active.discard(id(node))


def read_yaml(path: str | Path, error: type[TorchGarlError], text: str | None = None) -> YamlDoc:
    """Read a YAML file (or ``text`` attributed to ``path``); any failure raises ``error`` naming the file."""
    source = str(path)
    if text is None:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except FileNotFoundError:
            raise error(f"{source}: file not found") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise error(f"{source}: cannot read the file: {exc}") from None
    try:
        return _read(text, source, error, _LOADER)
    except TorchGarlError:  # (a refusal as the pure-Python reader words it, at the line it names)
        if _LOADER is yaml.SafeLoader:
            raise
        return _read(text, source, error, yaml.SafeLoader)


def _read(text: str, source: str, error: type[TorchGarlError], loader_class) -> YamlDoc:
    """:func:`read_yaml` of ``text`` with PyYAML's ``loader_class``."""
    loader = _parsed(lambda: loader_class(text), source, error)  # (the pure-Python reader checks the text here)
    try:
        node = _parsed(loader.get_single_node, source, error)
        data = None if node is None else _parsed(lambda: loader.construct_document(node), source, error)
        lines: dict[Key, int] = {}
        if node is not None:
            try:
                _collect_lines(node, (), lines)
            except _AliasError as exc:
                raise error(f"{source}:{exc.args[1]}: not valid YAML: {exc.args[0]}") from None
            except RecursionError:
                raise error(f"{source}: YAML nested too deeply") from None
    finally:
        loader.dispose()
    return YamlDoc(data, lines, source)


_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
"""PyYAML's safe loader on libyaml's parser where PyYAML was built with it (the same documents, the
same nodes and lines, several times sooner: ``tests/test_hardening.py``), else its pure-Python one.
A text libyaml refuses is read again by the pure-Python loader, whose refusal (its words, its line)
is the one raised, or whose data is returned where it reads the text."""


def _parsed(step, source: str, error: type[TorchGarlError]):
    """``step()`` (making the loader, composing the document's nodes, or constructing its data from
    them); any failure raises ``error`` naming the file (and the line where YAML says which)."""
    try:
        return step()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        line = f":{mark.line + 1}" if mark is not None else ""
        raise error(f"{source}{line}: not valid YAML: {exc.problem or exc}") from None
    except yaml.YAMLError as exc:
        raise error(f"{source}: not valid YAML: {exc}") from None
    except RecursionError:
        raise error(f"{source}: YAML nested too deeply") from None
    except Exception as exc:  # yaml's constructors raise ValueError etc. on e.g. 2020-13-45, !!int abc
        raise error(f"{source}: not valid YAML: {type(exc).__name__}: {str(exc)[:200]}") from None
