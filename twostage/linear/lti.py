"""Linear time-invariant systems, zero-order-hold discretization (5.2), presets, the position selector.

State convention of the thesis (Definition 4.1): ``x = [x_p; x_v]`` with the position block
first, ``n = 2p`` where ``p`` is the position dimension (2 or 3).  Any other linear vehicle states which
states are positions: :func:`position_selector` gives the ``(p, n)`` selector ``C`` with ``y = C x``, and
infers it only for a model in that kinematic form exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from twostage import values as v
from twostage.errors import ConfigError
from twostage.values import parse_indices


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
        if A.shape[0] == 0:
            raise ConfigError("A: must have at least one state")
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
        """Position dimension of the kinematic form ``n = 2p`` (Definition 4.1); for any other model the
        positions are given explicitly (``position``) and this is only ``n // 2``."""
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


#: Smallest relative singular value of a step of the staircase form of a reachable pair
#: (:func:`reachability_margin`).
REACHABILITY_MARGIN = 1e-8


def reachability_margin(A: np.ndarray, B: np.ndarray, *, tol: float = REACHABILITY_MARGIN) -> tuple[float, int]:
    """The staircase (controllability Hessenberg) form of ``(A, B)`` and its margin.

    Orthogonal steps reduce ``(A, B)`` to blocks ``[A11 A12; B2' A22]``: at each step the singular values of
    the current input block above ``tol * max(1, |[A, B]|_2)`` are kept, the rest of the state is passed on
    with the coupling block as its input (Van Dooren's staircase, as in SLICOT AB01ND).  The pair is
    reachable when the reachable dimension reaches ``n``; the margin is the smallest kept singular value
    relative to ``max(1, |[A, B]|_2)``: a lower estimate of the relative distance to an unreachable pair.
    Unlike the rank of the Krylov matrix ``[B, AB, ..., A^(n-1) B]``, whose singular values spread like
    ``|A|^(n-1)``, every step is an orthogonal, well-conditioned operation at any ``n`` (Jordan blocks
    included: no eigenvalues are computed).

    Parameters
    ----------
    A : (n, n) array; B : (n, m) array.
    tol : the relative threshold of a numerically nonzero singular value.

    Returns
    -------
    (margin, reachable_dim) : the margin (0 when a step finds no direction above the threshold) and the
        dimension of the numerically reachable subspace.

    Raises
    ------
    ConfigError
        ``"A, B: ..."`` when the entries are not finite or too large.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n = A.shape[0]
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ConfigError("A, B: entries must be finite")
    with np.errstate(over="ignore", invalid="ignore"):
        scale = max(1.0, float(np.linalg.norm(np.hstack([A, B]), 2))) if n else 1.0
    if not np.isfinite(scale):
        raise ConfigError("A, B: entries too large: the norm of [A, B] overflows")
    Aw, Bw = A, B
    done, margin = 0, np.inf
    while done < n:
        if Bw.shape[1] == 0:
            return 0.0, done
        U, sv, _ = np.linalg.svd(Bw)
        r = int(np.sum(sv > tol * scale))
        if r == 0:
            return float(sv[0] / scale) if sv.size else 0.0, done
        margin = min(margin, float(sv[r - 1] / scale))
        done += r
        if done >= n:
            break
        At = U.T @ Aw @ U
        Bw, Aw = At[r:, :r], At[r:, r:]
    return margin, done


def is_reachable(A: np.ndarray, B: np.ndarray, *, tol: float = REACHABILITY_MARGIN) -> bool:
    """Assumption 4.1: ``(A, B)`` reachable, by the staircase form of :func:`reachability_margin`.

    Raises :class:`ConfigError` (``"A, B: ..."``) when the entries overflow.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    tol : the smallest relative margin accepted (default :data:`REACHABILITY_MARGIN`).

    Returns
    -------
    bool
    """
    margin, dim = reachability_margin(A, B, tol=tol)
    return bool(dim >= np.asarray(A).shape[0] and margin > tol)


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


def continuous_of_discrete(Ad: np.ndarray, Bd: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The inverse of :func:`discretize_zoh`: ``(A, B)`` whose zero-order hold with ``Ts`` is ``(Ad, Bd)``, from
    the principal logarithm of ``[[Ad, Bd], [0, I]]``; None when there is no real one (or the data are not
    finite)."""
    import warnings

    Ad, Bd = np.asarray(Ad, dtype=float), np.asarray(Bd, dtype=float)
    n, m = Bd.shape
    if not (np.all(np.isfinite(Ad)) and np.all(np.isfinite(Bd))):
        return None
    E = np.block([[Ad, Bd], [np.zeros((m, n)), np.eye(m)]])
    try:
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            L = np.asarray(sla.logm(E), dtype=complex) / float(Ts)
    except (ValueError, np.linalg.LinAlgError):     # pragma: no cover - logm of a singular matrix
        return None
    if not np.all(np.isfinite(L)) or float(np.max(np.abs(L.imag))) > 1e-9 * max(1.0, float(np.max(np.abs(L)))):
        return None
    L = L.real
    return L[:n, :n], L[:n, n:]


def _kinematic_form(A: np.ndarray, B: np.ndarray) -> bool:
    """``n = 2p`` and ``x_p' = x_v`` exactly: ``A[:p, :p] = 0``, ``A[:p, p:] = I``, ``B[:p] = 0``."""
    n = A.shape[0]
    if n % 2 or n == 0:
        return False
    p = n // 2
    return bool(np.all(A[:p, :p] == 0) and np.array_equal(A[:p, p:], np.eye(p)) and np.all(B[:p] == 0))


def position_indices(A, B, position=None) -> tuple[int, ...]:
    """The indices of the position coordinates in the state ``x`` (the rows of :func:`position_selector`).

    Parameters
    ----------
    A : (n, n) array; B : (n, m) array.
    position : sequence of distinct integers in ``[0, n)``, or None to infer ``(0, .., p - 1)`` for a model
        in the thesis's kinematic form (Definition 4.1): ``n = 2p``, ``A[:p, :p] = 0``, ``A[:p, p:] = I``,
        ``B[:p] = 0`` exactly.

    Returns
    -------
    tuple of int

    Raises
    ------
    ConfigError
        One line starting with ``position``: not a list of integers, an index out of range or repeated, or
        omitted for a model that is not in the kinematic form (then which states are positions is unknown).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n = A.shape[0]
    if position is None:
        if not _kinematic_form(A, B):
            raise ConfigError(
                f"position: missing: the model (n = {n} states) is not in the kinematic form x = [positions; "
                "velocities] (n = 2p, A[:p, :p] = 0, A[:p, p:] = I, B[:p] = 0), so which states are positions "
                "is unknown; give their indices in x, e.g. position: [0, 1]")
        return tuple(range(n // 2))
    return parse_indices(position, "position", n, what="state indices", minimum=None,
                         empty=" (the indices of the position coordinates in x)",
                         out_of_range=" for n = {n} states (indices 0..{last})",
                         repeated="; each position coordinate is a different state")


def position_selector(A, B, position=None) -> np.ndarray:
    """The selector ``C`` (p, n) of the position coordinates ``y = C x`` (``C[i, position[i]] = 1``).

    The thesis's ``D = blkdiag(D_p, 0)`` of (4.5) is ``C^T D_p C`` and ``x[:p]`` is ``C x``.

    Parameters
    ----------
    A : (n, n) array; B : (n, m) array.
    position : indices of the positions in ``x``, or None to infer them for a model in the kinematic form
        only (:func:`position_indices`).

    Returns
    -------
    (p, n) array of zeros and ones.

    Raises
    ------
    ConfigError
        One line starting with ``position`` (:func:`position_indices`).
    """
    idx = position_indices(A, B, position)
    C = np.zeros((len(idx), np.asarray(A).shape[0]))
    C[np.arange(len(idx)), idx] = 1.0
    return C
