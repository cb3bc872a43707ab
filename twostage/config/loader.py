"""Reading a configuration: a YAML file (or resource) or a mapping, guarded against hostile input.

* A file larger than :data:`twostage.defaults.CONFIG_MAX_BYTES` is refused from its size, before it is
  read (and a file that grows while it is read is cut off at that size and refused too).
* Mappings and lists nested deeper than :data:`twostage.defaults.CONFIG_MAX_DEPTH` are refused while
  the YAML is composed (the composer never recurses deeper than that), and in a mapping given from
  Python; so is a structure that contains itself (a YAML alias of an enclosing node).
* YAML aliases may not expand a configuration beyond :data:`MAX_VALUES` values (what a file of the size
  limit could hold written out): a "billion laughs" file is refused, not expanded.
* Duplicate keys are an error (the YAML spec says so; PyYAML keeps the last one); ``1e-4`` is a
  number (YAML 1.2), not a string; only plain data (SafeLoader), no Python objects.

Every error is one line (:class:`twostage.ConfigError`) that starts with the file name, or with
``config`` for a mapping.
"""
from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import Composer, ComposerError
from yaml.constructor import ConstructorError, SafeConstructor
from yaml.events import MappingStartEvent, SequenceStartEvent
from yaml.nodes import MappingNode, ScalarNode, SequenceNode
from yaml.resolver import BaseResolver, Resolver

from twostage.defaults import CONFIG_MAX_BYTES, CONFIG_MAX_DEPTH
from twostage.errors import ConfigError
from twostage.values import kind_of

__all__ = ["load_config", "check_nesting", "MAX_VALUES"]

#: Most values (scalars and collections) a configuration may have once its YAML aliases are expanded:
#: about what a file of ``CONFIG_MAX_BYTES`` can hold written out (two bytes per value, ``0,``).
MAX_VALUES = CONFIG_MAX_BYTES // 2

_DEPTH_PROBLEM = f"nested deeper than {CONFIG_MAX_DEPTH} levels of mappings and lists"


# ----------------------------------------------------------------------------- the YAML loader
class _GuardedComposer(Composer):
    """PyYAML's composer with a depth limit: it recurses once per level, so a file nested 5000 deep would
    end in RecursionError (and libyaml's composer in a C stack overflow)."""

    def compose_document(self):
        self._path: list[str] = []
        return super().compose_document()

    def compose_node(self, parent, index):
        if self.check_event(MappingStartEvent, SequenceStartEvent) and len(self._path) >= CONFIG_MAX_DEPTH:
            mark = self.peek_event().start_mark
            where = _short_path(self._path)
            raise ComposerError(None, None, f"{where + ': ' if where else ''}{_DEPTH_PROBLEM}", mark)
        if isinstance(parent, MappingNode):
            part = index.value if isinstance(index, ScalarNode) else "?"
            self._path.append(f".{part}" if self._path else str(part))
        elif isinstance(parent, SequenceNode):
            self._path.append(f"[{index}]")
        else:
            self._path.append("")
        try:
            return super().compose_node(parent, index)
        finally:
            self._path.pop()


def _short_path(parts: list[str]) -> str:
    text = "".join(p if len(p) <= 40 else p[:37] + "..." for p in parts)
    return text.lstrip(".")


def _construct_mapping(loader: Any, node: MappingNode, deep: bool = False) -> dict:
    """Mappings with hashable, unique keys ('duplicate key' names the line of the first one)."""
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:
            raise ConstructorError(None, None, "found an unhashable key", key_node.start_mark) from None
        if key in seen:
            raise ConstructorError(None, None, f"duplicate key {key!r} (first on line {seen[key] + 1})",
                                   key_node.start_mark)
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


if getattr(yaml, "__with_libyaml__", False):  # libyaml scans and parses (fast); composing stays guarded
    from yaml._yaml import CParser
    _PARSING: tuple = (CParser,)
else:  # pragma: no cover - PyYAML without libyaml
    from yaml.parser import Parser
    from yaml.reader import Reader
    from yaml.scanner import Scanner
    _PARSING = (Reader, Scanner, Parser)


class _Loader(_GuardedComposer, *_PARSING, SafeConstructor, Resolver):  # type: ignore[misc]
    """libyaml's parser (else PyYAML's), the guarded composer, SafeConstructor; rejects duplicate keys, reads
    ``1e-4`` as a float (YAML 1.2)."""

    def __init__(self, stream: Any):
        _PARSING[0].__init__(self, stream)
        for base in (*_PARSING[1:], Composer, SafeConstructor, Resolver):
            base.__init__(self)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)
_Loader.add_constructor(BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _yaml_error_text(err: yaml.YAMLError) -> str:
    """One line from a PyYAML error: the problem and where it is."""
    problem = getattr(err, "problem", None) or (str(err).splitlines() or [type(err).__name__])[0]
    mark = getattr(err, "problem_mark", None)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    return f"{problem}{where}"


def _parse_yaml(text: str) -> Any:
    loader = _Loader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


# ----------------------------------------------------------------------------- nesting and size
_SCALARS = frozenset((int, float, str, bool, type(None)))


def _is_scalar(x: Any) -> bool:
    """Not a mapping, list or tuple (those are what nest)."""
    return type(x) in _SCALARS or not isinstance(x, (Mapping, list, tuple))


def check_nesting(data: Any, label: str = "config", *, max_values: int | None = None) -> None:
    """Refuse ``data`` nested deeper than ``CONFIG_MAX_DEPTH`` or containing itself, and (``max_values``,
    for YAML: through aliases) larger than that many values once shared sub-structures are expanded (each
    measured once: linear in the distinct objects). The error: ``"<label>: <key path>: nested deeper ..."``.
    """
    heights: dict[int, tuple[int, int]] = {}   # id -> (height, expanded count) of finished sub-structures
    path: list[Any] = []                         # keys and indices down to the node being visited

    def fail() -> None:
        where = _short_path([f"[{p}]" if isinstance(p, int) else f".{p}" for p in path])
        raise ConfigError(f"{label}: {where + ': ' if where else ''}{_DEPTH_PROBLEM}")

    def visit(obj: Any, depth: int) -> tuple[int, int]:
        done = heights.get(id(obj))
        if done is not None:
            if depth + done[0] - 1 > CONFIG_MAX_DEPTH:
                fail()
            return done
        if depth > CONFIG_MAX_DEPTH:
            fail()
        if isinstance(obj, Mapping):
            items: Any = obj.items()
        elif set(map(type, obj)) <= _SCALARS:            # a row of numbers: the common large case, fast
            heights[id(obj)] = (1, len(obj) + 1)
            return 1, len(obj) + 1
        else:
            items = enumerate(obj)
        height, count = 0, 1
        for k, v in items:
            if _is_scalar(v):
                count += 1
                continue
            path.append(k)
            h, c = visit(v, depth + 1)
            path.pop()
            height, count = max(height, h), count + c
            if max_values is not None and count > max_values:
                raise ConfigError(f"{label}: more than {max_values} values once YAML aliases are expanded "
                                  f"(a configuration that large is refused)")
        heights[id(obj)] = (height + 1, count)
        return height + 1, count

    if not _is_scalar(data):
        visit(data, 1)


def _read_limited(resource: Any, label: str) -> str:
    """The text of a file or resource, refused from its size when over ``CONFIG_MAX_BYTES``."""
    limit = CONFIG_MAX_BYTES
    too_big = (f"{label}: the file is larger than the {limit} bytes ({limit / 2 ** 20:g} MiB) a configuration "
               "may have; refused without reading it")
    try:
        if isinstance(resource, Path):
            size = resource.stat().st_size
            if size > limit:
                raise ConfigError(too_big.replace("is larger than", f"has {size} bytes, more than"))
        with resource.open("rb") as fh:
            data = fh.read(limit + 1)
    except FileNotFoundError:
        raise ConfigError(f"{label}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{label}: is a directory, not a YAML file") from None
    except OSError as err:
        if isinstance(resource, Path) and resource.is_dir():
            raise ConfigError(f"{label}: is a directory, not a YAML file") from None
        raise ConfigError(f"{label}: cannot read file: {err.strerror or err}") from None
    if len(data) > limit:   # a file that is not a regular file, or grew meanwhile
        raise ConfigError(too_big.replace("; refused without reading it", "; refused"))
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{label}: cannot read file: {err}") from None


def load_config(source: str | os.PathLike | Mapping | Any) -> dict:
    """The top-level mapping of a configuration: a YAML file path, a ``Traversable`` resource, or a mapping
    (returned as a shallow ``dict`` copy after the nesting check).

    A :class:`ConfigError` is one line naming the file: missing, unreadable, not UTF-8, larger than
    ``CONFIG_MAX_BYTES`` (refused before reading), invalid YAML (with line and column), duplicate keys,
    nesting deeper than ``CONFIG_MAX_DEPTH``, empty, or a top level that is not a mapping.
    """
    if isinstance(source, Mapping):
        check_nesting(source)
        return dict(source)
    if isinstance(source, (str, os.PathLike)):
        resource: Any = Path(source)
    elif hasattr(source, "read_text") and hasattr(source, "open"):
        resource = source
    else:
        raise ConfigError(f"config: expected a file path or a mapping, got {type(source).__name__}")
    label = str(resource)
    text = _read_limited(resource, label)
    try:
        data = _parse_yaml(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{label}: invalid YAML: {_yaml_error_text(err)}") from None
    except RecursionError:  # pragma: no cover - the composer is depth-guarded; belt and braces
        raise ConfigError(f"{label}: {_DEPTH_PROBLEM}") from None
    if data is None:
        raise ConfigError(f"{label}: the file is empty (expected a mapping of keys such as 'problem: ...')")
    if not isinstance(data, dict):
        raise ConfigError(f"{label}: the top level must be a mapping of keys, got {kind_of(data)}")
    check_nesting(data, label, max_values=MAX_VALUES)
    return data
