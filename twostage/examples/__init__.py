"""Embedded example configurations (YAML), shipped as package data.

Each example is a file ``<name>.yaml`` in this package; its first comment line is its
one-line description. Files are located with :mod:`importlib.resources`, so the
examples work from a source checkout and from an installed wheel alike.
"""
from __future__ import annotations

from importlib import resources

try:  # Python >= 3.11
    from importlib.resources.abc import Traversable
except ImportError:  # pragma: no cover - Python 3.10
    from importlib.abc import Traversable

from twostage.errors import ConfigError

_SUFFIX = ".yaml"


def _package_files() -> Traversable:
    return resources.files(__name__)


def list_examples() -> list[str]:
    """Names of the embedded examples, sorted (e.g. ``["thesis-ch4"]``)."""
    return sorted(
        entry.name[: -len(_SUFFIX)]
        for entry in _package_files().iterdir()
        if entry.is_file() and entry.name.endswith(_SUFFIX)
    )


def example_path(name: str) -> Traversable:
    """The resource holding example ``name`` (a :class:`pathlib.Path` for a normal install).

    Raises :class:`twostage.ConfigError` naming the available examples if there is none
    called ``name``.
    """
    names = list_examples()
    if name not in names:
        raise ConfigError(f"example: unknown example {name!r} (available: {', '.join(names) or 'none'})")
    return _package_files() / f"{name}{_SUFFIX}"


def example_description(name: str) -> str:
    """First comment line of example ``name`` without the leading ``#`` ('' if it has none)."""
    for line in example_path(name).read_text(encoding="utf-8").splitlines():
        stripped = line.strip()
        if stripped.startswith("#"):
            return stripped.lstrip("#").strip()
        if stripped:
            break
    return ""
