"""The layout of a denied-area problem (issue 12): which states are positions, for a discrete model too.

:func:`discrete_position_indices` infers the positions of a discrete model ``(Ad, Bd)`` only when it is the
exact zero-order hold of the thesis's kinematic form (else asks for ``position``); ``_selected`` gives
``C^T S C`` for the selector ``C``.  No I/O.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from twostage.errors import ConfigError
from twostage.linear import position_indices
from twostage.linear.lti import continuous_of_discrete

__all__ = ["discrete_position_indices"]


def _selected(S: np.ndarray, position: tuple[int, ...], n: int) -> np.ndarray:
    """``C^T S C`` for the position selector ``C`` (``blkdiag(S, 0)`` for the positions first)."""
    D = np.zeros((n, n))
    D[np.ix_(list(position), list(position))] = S
    return D


def _fmt(y: Any) -> str:
    return "[" + ", ".join(f"{float(t):.4g}" for t in np.asarray(y).ravel()) + "]"


def discrete_position_indices(Ad, Bd, Ts: float, position=None) -> tuple[int, ...]:
    """The position indices of a discrete model ``x_{k+1} = Ad x_k + Bd u_k`` (given or inferred).

    Given, they are checked as for a continuous model (:func:`twostage.linear.position_indices`).  Omitted,
    they are inferred (``0, .., p - 1``) only when ``(Ad, Bd)`` is the zero-order hold (5.2) with ``Ts`` of a
    model in the thesis's kinematic form: the principal matrix logarithm of ``[[Ad, Bd], [0, I]]`` divided
    by ``Ts`` is ``[[A, B], [0, 0]]`` with ``A[:p, :p] = 0``, ``A[:p, p:] = I``, ``B[:p] = 0`` (to 1e-8
    relative; the exact ZOH of the double integrator passes).

    Parameters
    ----------
    Ad : (n, n) array; Bd : (n, m) array; Ts : float, the sampling time.
    position : sequence of distinct integers in ``[0, n)``, or None to infer.

    Returns
    -------
    tuple of int

    Raises
    ------
    ConfigError
        One line starting with ``position`` (as :func:`twostage.linear.position_indices`), or asking for
        ``position`` when the model is not the ZOH of the kinematic form.
    """
    Ad, Bd = np.asarray(Ad, float), np.asarray(Bd, float)
    if position is not None:
        return position_indices(Ad, Bd, position)
    n, m = Bd.shape
    ok = False
    model = continuous_of_discrete(Ad, Bd, Ts) if n % 2 == 0 else None
    if model is not None:
        L = np.hstack(model)
        p = n // 2
        tol = 1e-8 * max(1.0, float(np.max(np.abs(L))))
        ok = bool(np.max(np.abs(L[:p, :p]), initial=0.0) <= tol
                  and np.max(np.abs(L[:p, p:n] - np.eye(p)), initial=0.0) <= tol
                  and np.max(np.abs(L[:p, n:]), initial=0.0) <= tol)
    if not ok:
        raise ConfigError(
            f"position: missing: the discrete model (n = {n} states) is not the zero-order hold of the kinematic "
            "form x = [positions; velocities] (n = 2p, x_p' = x_v), so which states are positions is unknown; "
            "give their indices in x, e.g. position: [0, 1]")
    return tuple(range(n // 2))
