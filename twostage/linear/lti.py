"""Linear time-invariant systems, zero-order-hold discretization (5.2), presets.

State convention (Definition 4.1): ``x = [x_p; x_v]`` with the position block
first, ``n = 2p`` where ``p`` is the position dimension (2 or 3).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from twostage import _validate as v
from twostage.errors import ConfigError


@dataclass(frozen=True)
class LTISystem:
    """Continuous-time ``x' = A x + B u`` (4.1).

    Attributes
    ----------
    A : (n, n) array
    B : (n, m) array
    """

    A: np.ndarray
    B: np.ndarray

    def __post_init__(self) -> None:
        A = v.matrix(self.A, "A")
        if A.shape[0] != A.shape[1]:
            raise ConfigError(f"A: must be square, got shape {A.shape}")
        if A.shape[0] % 2:
            raise ConfigError(f"A: state dimension must be even (n = 2p, position block first), got {A.shape[0]}")
        B = v.matrix(self.B, "B")
        if B.shape[0] != A.shape[0]:
            raise ConfigError(f"B: expected {A.shape[0]} rows to match A, got {B.shape[0]}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Input dimension."""
        return self.B.shape[1]

    @property
    def p(self) -> int:
        """Position dimension (Definition 4.1)."""
        return self.n // 2


def double_integrator(dim: int = 2) -> LTISystem:
    """Point mass in ``dim`` dimensions: ``A = [[0, I], [0, 0]]``, ``B = [[0], [I]]`` (Section 4.4).

    Parameters
    ----------
    dim : 1, 2 or 3, the position dimension ``p``.

    Returns
    -------
    LTISystem with ``n = 2 dim`` states and ``m = dim`` inputs.
    """
    if dim not in (1, 2, 3):
        raise ConfigError(f"dim: must be 1, 2 or 3, got {dim!r}")
    Z, I = np.zeros((dim, dim)), np.eye(dim)
    return LTISystem(np.block([[Z, I], [Z, Z]]), np.vstack([Z, I]))


def controllability_matrix(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``[B, AB, ..., A^{n-1} B]`` of shape (n, n m).

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array

    Returns
    -------
    (n, n m) array
    """
    blocks = [B]
    for _ in range(A.shape[0] - 1):
        blocks.append(A @ blocks[-1])
    return np.hstack(blocks)


def is_reachable(A: np.ndarray, B: np.ndarray, *, rtol: float = 1e-9) -> bool:
    """Assumption 4.1: ``(A, B)`` reachable (numerical rank of the controllability matrix).

    Raises :class:`ConfigError` (``"A, B: ..."``) when the controllability matrix overflows.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    rtol : relative tolerance of the smallest singular value.

    Returns
    -------
    bool
    """
    with np.errstate(over="ignore", invalid="ignore"):
        Cm = controllability_matrix(A, B)
    if not np.all(np.isfinite(Cm)):
        raise ConfigError("A, B: entries too large: the controllability matrix [B, AB, ..] overflows")
    s = np.linalg.svd(Cm, compute_uv=False)
    return bool(s[-1] > rtol * max(1.0, s[0])) if s.size >= A.shape[0] else False


def discretize_zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization (5.2): ``expm([[A, B], [0, 0]] Ts) = [[A^D, B^D], [*, I]]``.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    Ts : float > 0, the sampling period.

    Returns
    -------
    (A^D, B^D) : (n, n) and (n, m) arrays.
    """
    n, m = B.shape
    E = sla.expm(np.block([[A, B], [np.zeros((m, n)), np.zeros((m, m))]]) * Ts)
    return E[:n, :n], E[:n, n:]
