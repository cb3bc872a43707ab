"""Short reprs of the problems: dimensions, areas with their centres and radii, scalars; no arrays, no
addresses (issue 21). The problem classes' ``__repr__`` methods are one call to :func:`problem_repr`.

>>> import numpy as np
>>> from twostage.sets import Ellipsoid
>>> ellipsoid_text(Ellipsoid(np.eye(2), 4.0))
'r=4 at [0, 0]'
>>> ellipsoid_text(Ellipsoid([1.0, 2.0], 1.5, [1, -2]))
'r=1.5 at [1, -2], shape diag(1, 2)'
>>> problem_repr("P", n=4, area="r=4 at [0, 0]", x0=np.array([10.0, 0.5]), Ts=0.1)
'P(n=4, area=r=4 at [0, 0], x0=[10, 0.5], Ts=0.1)'
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["number_text", "vector_text", "ellipsoid_text", "problem_repr"]


def number_text(x: Any) -> str:
    """A number in ``:g`` form (6 significant digits), ``-0`` as ``0``."""
    x = float(x)
    return f"{x + 0.0:g}"


def vector_text(v: Any) -> str:
    """``[1, -2.5]``: the entries in ``:g`` form, at most 8 (then ``... (n entries)``)."""
    v = np.asarray(v, dtype=float).ravel()
    shown = ", ".join(number_text(x) for x in v[:8])
    return f"[{shown}{f', ... ({v.size} entries)' if v.size > 8 else ''}]"


def ellipsoid_text(E: Any) -> str:
    """``r=4 at [0, 0]`` (identity shape), ``..., shape diag(1, 2)`` or ``..., shape [[2, 1], [1, 2]]``."""
    out = f"r={number_text(E.radius)} at {vector_text(E.center)}"
    S = np.asarray(E.shape, dtype=float)
    if np.array_equal(S, np.eye(S.shape[0])):
        return out
    if np.array_equal(S, np.diag(np.diag(S))):
        return out + f", shape diag({', '.join(number_text(x) for x in np.diag(S))})"
    return out + ", shape [" + ", ".join(vector_text(row) for row in S) + "]"


def _value_text(value: Any) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, np.bool_)) or value is None:
        return str(value)
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return number_text(value)
    if isinstance(value, (list, tuple)) and all(isinstance(x, (int, np.integer)) for x in value):
        return "(" + ", ".join(str(int(x)) for x in value) + ("," if len(value) == 1 else "") + ")"
    return vector_text(value)


def problem_repr(name: str, **fields: Any) -> str:
    """``name(k=v, ...)`` with each value short: strings as given, numbers ``:g``, index tuples, vectors
    ``[...]`` (fields whose value is None are left out)."""
    return f"{name}(" + ", ".join(f"{k}={_value_text(v)}" for k, v in fields.items() if v is not None) + ")"
