"""One conversion of results to strict JSON, shared by every writer of ``result.json`` and row files."""
from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["to_jsonable", "dumps", "strip_volatile", "VOLATILE_KEYS"]


def to_jsonable(obj: Any) -> Any:
    """numpy arrays/scalars -> Python, tuples -> lists, keys -> str, non-finite floats -> None.

    The output is strict JSON (``json.dumps(..., allow_nan=False)`` accepts it); objects of other
    types are converted with ``str``.
    """
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    return str(obj)


_NUMBER_LIST = re.compile(r"\[\n\s*((?:-?[0-9][0-9.eE+-]*|null|true|false)(?:,\n\s*(?:-?[0-9][0-9.eE+-]*|null|true|false))*)\n\s*\]")


def dumps(record: Any) -> str:
    """Strict JSON (no NaN), indented, with every list of plain numbers on one line (a matrix: one row
    per line)."""
    text = json.dumps(record, indent=1, allow_nan=False)
    return _NUMBER_LIST.sub(lambda m: "[" + re.sub(r",\n\s*", ", ", m.group(1)) + "]", text)


#: Keys of ``result.json`` whose values depend on the machine, its load or the worker count, never on
#: the configuration and seed (wall/step times, worker counts). :func:`strip_volatile` removes them,
#: at any depth, for reproducibility checks: two runs of one configuration and seed then give
#: byte-identical JSON, whatever ``--workers``.
VOLATILE_KEYS = frozenset({"timing", "wall_s", "total_wall_s", "step_ms", "step_ms_median", "step_ms_max",
                           "trial_s_median", "workers",
                           # the software environment (package versions, Python, platform)
                           "environment",
                           # quadrotor flights: per-flight times, the (P9) build (compiled now or cached)
                           "flight_s", "us", "ms", "seconds", "compile_s", "cached", "build_s",
                           # the compiled (P9) library file (its name hashes the compiler, flags, paths)
                           "library",
                           # campaign rows
                           "pid", "solve_ms_median", "solve_ms_mean", "solve_ms_max", "solve_ms_total"})


def strip_volatile(record: Any) -> Any:
    """``record`` without the :data:`VOLATILE_KEYS`, recursively.

    Parameters
    ----------
    record : object
        A parsed ``result.json`` (or any JSON-like value).

    Returns
    -------
    object
        The same structure without the machine-dependent keys: byte-identical for the same
        configuration and seed, whatever the machine or the worker count.
    """
    if isinstance(record, Mapping):
        return {k: strip_volatile(v) for k, v in record.items() if k not in VOLATILE_KEYS}
    if isinstance(record, list):
        return [strip_volatile(v) for v in record]
    return record
