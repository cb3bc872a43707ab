"""Work estimates before work (issue 21): a key that drives the size of a run is checked against an estimate
of the memory it would take before anything is allocated, so a number inside a key's documented range that
would exhaust the machine is refused in one line naming the key and the estimate, within a second.

The limit is :data:`twostage.defaults.MEMORY_LIMIT_GB` (4 GB), or ``$TWOSTAGE_MEMORY_LIMIT_GB``.
"""
from __future__ import annotations

import os

from twostage.defaults import MEMORY_LIMIT_GB
from twostage.errors import ConfigError

__all__ = ["memory_limit_bytes", "check_memory"]


def memory_limit_bytes() -> float:
    """The limit in bytes (``$TWOSTAGE_MEMORY_LIMIT_GB`` or the default)."""
    raw = os.environ.get("TWOSTAGE_MEMORY_LIMIT_GB")
    try:
        gb = float(raw) if raw else MEMORY_LIMIT_GB
    except ValueError:
        raise ConfigError(f"TWOSTAGE_MEMORY_LIMIT_GB: must be a number of GB, got {raw!r}") from None
    return gb * 1e9


def _fmt(nbytes: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if nbytes >= size:
            return f"{nbytes / size:.3g} {unit}"
    return f"{nbytes:.3g} B"


def check_memory(key: str, nbytes: float, what: str) -> None:
    """Refuse ``key`` when the estimate ``nbytes`` (what it is for: ``what``) exceeds the limit."""
    limit = memory_limit_bytes()
    if not nbytes <= limit:
        raise ConfigError(f"{key}: the run would need about {_fmt(nbytes)} of memory ({what}), over the limit of "
                          f"{_fmt(limit)} (TWOSTAGE_MEMORY_LIMIT_GB)")
