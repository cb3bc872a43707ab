"""Work estimates before work (issue 21): a key that drives the size of a run is checked against an estimate
of the memory it would take before anything is allocated, so a number inside a key's documented range that
would exhaust the machine is refused in one line naming the key and the estimate, within a second.

The limit is :data:`twostage.defaults.MEMORY_LIMIT_GB` (4 GB), or ``$TWOSTAGE_MEMORY_LIMIT_GB``.
"""
from __future__ import annotations

import os
from typing import Any, Mapping

from twostage.defaults import MEMORY_LIMIT_GB
from twostage.errors import ConfigError

__all__ = ["memory_limit_bytes", "check_memory", "check_quadrotor"]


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


def check_quadrotor(st: Mapping[str, Any], *, trials: int | None = None, keys: Mapping[str, str] | None = None) -> None:
    """The quadrotor experiment's estimates, before anything is built: the dense (P9) of ``2 (N - Ns)`` unknowns
    and ``facets`` rows with its generated code (~40 bytes per stored number), the flight logs (~64 numbers
    per sample and flight, with ``trials``), the five identification flights (~200 numbers per 0.02 s sample).

    ``st`` has the :class:`~twostage.quadrotor.settings.ExperimentSettings` fields; ``keys`` maps a field name
    (``facets``, ``Ts``, ``ident_duration``, ``trials``) to the name the error gives (the YAML's key path; default:
    the Python keyword).
    """
    name = lambda k: (keys or {}).get(k, k)  # noqa: E731
    Ts = float(st["Ts"])
    Ns, N = round(float(st["switch_time"]) / Ts), round(float(st["terminal_time"]) / Ts)
    unknowns = 2 * max(N - Ns, 1)
    hessian, rows = float(unknowns) ** 2, float(st["facets"]) * unknowns
    check_memory(name("facets") if rows > hessian else name("Ts"), 40.0 * (hessian + rows),
                 f"(P9) with {unknowns} unknowns and {st['facets']} facet rows")
    samples = (float(st["terminal_time"]) + float(st["hold_time"])) / Ts
    if trials is not None:
        check_memory(name("Ts") if samples > trials else name("trials"), 8.0 * 64 * samples * trials,
                     f"{samples:.3g} samples per flight x {trials} flights")
    if st["model_source"] == "identified":
        check_memory(name("ident_duration"), 8.0 * 200 * 5 * float(st["ident_duration"]) / 0.02,
                     f"five identification flights of {float(st['ident_duration']):g} s")
