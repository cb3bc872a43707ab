"""The one module of value checks. Values as configurations write them: numbers, integers, indices, vectors,
matrices (a list of rows, a number ``s`` for ``s I``, or a flat list for a diagonal), choices and flags, for
the YAML, the schema and the API's constructors alike (``Q=1`` means the same in a file and in Python); at
the end, arrays as the numerical classes receive them (:func:`matrix`, :func:`positive_definite` ...). Every
error is a one-line :class:`twostage.ConfigError` starting with the key path it was given (``weights.R: ...``).
"""
from __future__ import annotations

import difflib
import math
from numbers import Real
from typing import Any, Iterable, Mapping

import numpy as np

from twostage.errors import ConfigError

__all__ = ["kind_of", "is_mapping", "is_number", "parse_number", "parse_int", "parse_indices", "parse_vector",
           "parse_matrix", "section", "check_keys", "did_you_mean", "choice", "flag", "as_list", "finite_array",
           "matrix", "vector", "symmetric", "positive_definite", "positive_semidefinite", "positive_scalar"]


def kind_of(value: Any) -> str:
    """Human name of a YAML value's type, for error messages."""
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, Real):
        return f"the number {value!r}"
    return f"a {type(value).__name__}"


def is_mapping(value: Any) -> bool:
    return isinstance(value, Mapping)


def is_number(value: Any) -> bool:
    return isinstance(value, (Real, np.number)) and not isinstance(value, (bool, np.bool_))


def parse_number(value: Any, key: str) -> float:
    """A finite real number (ints and floats; not bools, strings or null)."""
    if not is_number(value):
        raise ConfigError(f"{key}: must be a number, got {kind_of(value)}")
    try:
        x = float(value)
    except OverflowError:  # a YAML integer beyond the float range
        raise ConfigError(f"{key}: must be finite, got an integer with {len(str(abs(int(value))))} digits") from None
    if not math.isfinite(x):
        raise ConfigError(f"{key}: must be finite, got {x}")
    return x


def parse_int(value: Any, key: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer (an integral float such as ``200.0`` is accepted; integers are kept exact)."""
    if is_number(value) and isinstance(value, (int, np.integer)):
        x = int(value)
    else:
        f = parse_number(value, key)
        if not f.is_integer():
            raise ConfigError(f"{key}: must be an integer, got {value!r}")
        x = int(f)
    if minimum is not None and x < minimum:
        raise ConfigError(f"{key}: must be at least {minimum}, got {x}")
    if maximum is not None and x > maximum:
        shown = x if len(str(x)) <= 20 else f"an integer with {len(str(x))} digits"
        raise ConfigError(f"{key}: must be at most {maximum}, got {shown}")
    return x


def as_list(value: Any) -> Any:
    """numpy arrays (API callers) are read like YAML lists."""
    return value.tolist() if isinstance(value, np.ndarray) else value


def parse_vector(value: Any, key: str, size: int | None = None, *, what: str = "") -> np.ndarray:
    """A flat list of finite numbers, optionally of a given length (``what`` explains it); a column (a list of
    one-entry rows, an (n, 1) array) is read as the same vector."""
    value = as_list(value)
    if isinstance(value, (list, tuple)) and value and all(
            isinstance(as_list(x), (list, tuple)) and len(as_list(x)) == 1 for x in value):
        value = [as_list(x)[0] for x in value]
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{key}: must be a list of numbers, got {kind_of(value)}")
    if len(value) == 0:
        raise ConfigError(f"{key}: must not be empty")
    out = np.array([parse_number(x, f"{key}[{i}]") for i, x in enumerate(value)], dtype=float)
    if size is not None and out.size != size:
        raise ConfigError(f"{key}: expected {size} entries{what}, got {out.size}")
    return out


def _rows(value: list, key: str) -> np.ndarray:
    """A list of rows -> 2-D array; rejects ragged, empty and non-numeric rows."""
    rows = []
    for i, row in enumerate(value):
        row = as_list(row)
        if not isinstance(row, (list, tuple)):
            raise ConfigError(
                f"{key}: mixes numbers and lists (row {i} is {kind_of(row)}); "
                "write a list of rows, a flat list (diagonal) or a number (multiple of I)"
            )
        if len(row) == 0:
            raise ConfigError(f"{key}[{i}]: row must not be empty")
        rows.append([parse_number(x, f"{key}[{i}][{j}]") for j, x in enumerate(row)])
    widths = {len(r) for r in rows}
    if len(widths) > 1:
        raise ConfigError(
            f"{key}: ragged rows (row lengths {[len(r) for r in rows]}); all rows need the same length"
        )
    return np.array(rows, dtype=float)


def parse_matrix(value: Any, key: str, shape: tuple[int, int] | None = None, *, what: str = "") -> np.ndarray:
    """Parse a matrix written as a list of rows, a number ``s`` (``s I``) or a flat list (diagonal).

    ``shape`` is the shape the context requires (``None``: any shape; then a plain
    number is rejected because its size is unknown). A number or flat list can only
    stand for a square matrix. ``what`` is appended to shape errors to explain where
    the required shape comes from (e.g. ``" (n = 4)"``).

    >>> parse_matrix(2, "R", (2, 2)).tolist()
    [[2.0, 0.0], [0.0, 2.0]]
    >>> parse_matrix([1, 3], "D_p", (2, 2)).tolist()
    [[1.0, 0.0], [0.0, 3.0]]
    """
    value = as_list(value)
    square = shape is None or shape[0] == shape[1]
    if is_number(value):
        if shape is None:
            raise ConfigError(f"{key}: a single number needs a known size here; write a list of rows")
        if not square:
            raise ConfigError(f"{key}: a single number means a multiple of I, but {key} must be {shape[0]}x{shape[1]}; "
                              "write a list of rows")
        return parse_number(value, key) * np.eye(shape[0])
    if not isinstance(value, (list, tuple)):
        raise ConfigError(
            f"{key}: must be a number (multiple of I), a flat list (diagonal) or a list of rows, got {kind_of(value)}"
        )
    if len(value) == 0:
        raise ConfigError(f"{key}: must not be empty")
    if all(is_number(as_list(x)) for x in value):
        if not square:
            raise ConfigError(f"{key}: a flat list means a diagonal matrix, but {key} must be "
                              f"{shape[0]}x{shape[1]}; write a list of rows")
        diag = parse_vector(value, key)
        if shape is not None and diag.size != shape[0]:
            raise ConfigError(f"{key}: diagonal has {diag.size} entries, expected {shape[0]}{what}")
        return np.diag(diag)
    if not any(isinstance(as_list(x), (list, tuple)) for x in value):
        # neither numbers nor rows: name the first offending entry
        bad = next(i for i, x in enumerate(value) if not is_number(x))
        parse_number(value[bad], f"{key}[{bad}]")
    M = _rows(list(value), key)
    if shape is not None and M.shape != tuple(shape):
        raise ConfigError(f"{key}: expected shape {tuple(shape)}{what}, got {M.shape}")
    return M


# ----------------------------------------------------------------------------- key checks
def section(cfg: Any, key: str) -> dict:
    if not isinstance(cfg, Mapping):
        raise ConfigError(f"{key}: must be a mapping of keys, got {kind_of(cfg)}")
    return dict(cfg)


def _join(prefix: str, key: Any) -> str:
    return f"{prefix}.{key}" if prefix else str(key)


def did_you_mean(name: Any, known: Iterable[Any]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``known`` to a misspelt ``name`` (``""`` when none is close)."""
    close = difflib.get_close_matches(str(name), [str(k) for k in known], n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def check_keys(cfg: Mapping, prefix: str, required: Iterable[str], optional: Iterable[str] = (), *,
               hint: Mapping[str, str] | None = None) -> None:
    """Reject unknown keys (with a 'did you mean') and missing required keys of one section (a single missing
    key ``k`` with ``hint[k]`` gets it appended in parentheses)."""
    required, optional = list(required), list(optional)
    allowed = required + optional
    unknown = [k for k in cfg if k not in allowed]
    if unknown:
        names = ", ".join(_join(prefix, k) for k in unknown)
        hint = did_you_mean(unknown[0], allowed) if len(unknown) == 1 else ""
        noun = "unknown key" if len(unknown) == 1 else "unknown keys"
        raise ConfigError(f"{names}: {noun} (allowed: {', '.join(allowed)}){hint}")
    missing = [k for k in required if k not in cfg]
    if missing:
        names = ", ".join(_join(prefix, k) for k in missing)
        noun = "missing required key" if len(missing) == 1 else "missing required keys"
        extra = (hint or {}).get(missing[0], "") if len(missing) == 1 else ""
        raise ConfigError(f"{names}: {noun}{f' ({extra})' if extra else ''}")


def parse_indices(value: Any, key: str, n: int | None = None, *, what: str = "indices", minimum: int | None = 0,
                  empty: str = "", out_of_range: str = " (n = {n})", repeated: str = "") -> tuple[int, ...]:
    """A non-empty list of distinct integers in ``[0, n)`` (``n`` None: any); ``empty``, ``out_of_range``
    (formatted with ``n`` and ``last = n - 1``) and ``repeated`` end the messages."""
    value = as_list(value)
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{key}: must be a list of {what} (e.g. [0, 1]), got {kind_of(value)}")
    if not value:
        raise ConfigError(f"{key}: must not be empty{empty}")
    out = tuple(parse_int(x, f"{key}[{i}]", minimum=minimum) for i, x in enumerate(value))
    for i, k in enumerate(out):
        if n is not None and not 0 <= k < n:
            raise ConfigError(f"{key}: index {k} (entry {i}) is out of range{out_of_range.format(n=n, last=n - 1)}")
    seen: set = set()
    for k in out:
        if k in seen:
            raise ConfigError(f"{key}: index {k} appears more than once{repeated}")
        seen.add(k)
    return out


def choice(value: Any, key: str, choices: Iterable[str]) -> str:
    choices = list(choices)
    if not isinstance(value, str) or value not in choices:
        shown = repr(value) if isinstance(value, str) else kind_of(value)
        hint = did_you_mean(value, choices) if isinstance(value, str) else ""
        raise ConfigError(f"{key}: must be one of {', '.join(choices)}, got {shown}{hint}")
    return value


def flag(value: Any, key: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{key}: must be true or false, got {kind_of(value)}")
    return bool(value)



# ----------------------------------------------------------------------------- arrays as given
def _is_complex(value) -> bool:
    if isinstance(value, (list, tuple)):
        return any(_is_complex(v) for v in value)
    return np.iscomplexobj(value) or isinstance(value, complex)


def finite_array(value, name: str, *, ndim: int | None = None) -> np.ndarray:
    """Return ``value`` as a float array, rejecting complex, NaN/inf and ragged input."""
    if _is_complex(value):
        raise ConfigError(f"{name}: must be real (complex entries given)")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: must be numeric") from None
    if ndim is not None and arr.ndim != ndim:
        raise ConfigError(f"{name}: expected a {ndim}-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name}: contains NaN or inf")
    return arr


def matrix(value, name: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A finite 2-D float matrix, optionally of a given shape."""
    arr = finite_array(value, name, ndim=2)
    if shape is not None and arr.shape != tuple(shape):
        raise ConfigError(f"{name}: expected shape {tuple(shape)}, got {arr.shape}")
    return arr


def vector(value, name: str, size: int | None = None) -> np.ndarray:
    """A finite 1-D float vector, optionally of a given length; an (n, 1) column is read as the vector."""
    arr = finite_array(value, name)
    if arr.ndim == 2 and arr.shape[1] == 1 and arr.shape[0] > 1:
        arr = arr[:, 0]
    if arr.ndim != 1:
        raise ConfigError(f"{name}: expected a 1-D array, got shape {arr.shape}")
    if size is not None and arr.shape != (size,):
        raise ConfigError(f"{name}: expected length {size}, got {arr.shape[0]}")
    return arr


def symmetric(M: np.ndarray, name: str, *, rtol: float = 1e-9) -> np.ndarray:
    if M.shape[0] != M.shape[1]:
        raise ConfigError(f"{name}: must be square, got shape {M.shape}")
    if M.size == 0:
        raise ConfigError(f"{name}: must be at least 1x1, got shape {M.shape}")
    scale = float(np.max(np.abs(M)))  # relative: the data's own size, no absolute 1 (scale-free checks)
    if np.max(np.abs(M - M.T)) > rtol * scale:
        raise ConfigError(f"{name}: must be symmetric")
    return 0.5 * M + 0.5 * M.T  # no overflow for entries near the largest float


def _eigvalsh(M: np.ndarray, name: str) -> np.ndarray:
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            eig = np.linalg.eigvalsh(M)
    except np.linalg.LinAlgError:   # pragma: no cover - LAPACK's failure: reported as too large
        eig = np.array([np.nan])
    if not np.all(np.isfinite(eig)):
        raise ConfigError(f"{name}: entries too large for an eigenvalue test (max |entry| {np.max(np.abs(M)):.3g})")
    return eig


def positive_definite(M: np.ndarray, name: str, *, semi: bool = False) -> np.ndarray:
    """The symmetric part of ``M``, checked positive definite (``semi``: semidefinite), scale-free."""
    M = symmetric(M, name)
    eig = _eigvalsh(M, name)
    if (eig[0] < -1e-10 * abs(eig[-1])) if semi else (eig[0] <= 1e-12 * abs(eig[-1])):
        raise ConfigError(f"{name}: must be positive {'semi' if semi else ''}definite (smallest eigenvalue "
                          f"{eig[0]:.3g})")
    return M


def positive_semidefinite(M: np.ndarray, name: str) -> np.ndarray:
    return positive_definite(M, name, semi=True)


def positive_scalar(value, name: str) -> float:
    """A positive finite number; a string (``"3"``) or a boolean is refused, as in the YAML."""
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise ConfigError(f"{name}: must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: must be a number") from None
    if not np.isfinite(v) or v <= 0:
        raise ConfigError(f"{name}: must be a positive finite number, got {value!r}")
    return v
