"""Small argument checks shared by the problem classes.

Every check raises :class:`twostage.ConfigError` with a one-line message that
starts with the argument name, so the config layer can re-prefix it with the
YAML key path.
"""
from __future__ import annotations

import numpy as np

from twostage.errors import ConfigError


def _is_complex(value) -> bool:
    if np.iscomplexobj(value):
        return True
    if isinstance(value, (list, tuple)):
        return any(_is_complex(v) for v in value)
    return isinstance(value, complex)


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
    except np.linalg.LinAlgError:
        eig = np.array([np.nan])
    if not np.all(np.isfinite(eig)):
        raise ConfigError(f"{name}: entries too large for an eigenvalue test (max |entry| {np.max(np.abs(M)):.3g})")
    return eig


def positive_definite(M: np.ndarray, name: str) -> np.ndarray:
    M = symmetric(M, name)
    eig = _eigvalsh(M, name)
    if eig[0] <= 1e-12 * abs(eig[-1]):
        raise ConfigError(f"{name}: must be positive definite (smallest eigenvalue {eig[0]:.3g})")
    return M


def positive_semidefinite(M: np.ndarray, name: str) -> np.ndarray:
    M = symmetric(M, name)
    eig = _eigvalsh(M, name)
    if eig[0] < -1e-10 * abs(eig[-1]):
        raise ConfigError(f"{name}: must be positive semidefinite (smallest eigenvalue {eig[0]:.3g})")
    return M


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
