"""A warning when ``position`` contradicts the model (issue 21).

On a model in kinematic form the structure of ``A`` shows which states are positions: a state whose
derivative is exactly one other state (``x_i' = a x_j``, ``B[i] = 0``) and that is itself no other state's
derivative is an *integrated coordinate* (the top of an integrator chain: the positions of
``[px, py, vx, vy]`` are states 0 and 1; of a triple integrator ``[p, v, a]``, state 0). Given ``position``
indices that are another state's derivative (velocities treated as positions) solve without error but are
rarely meant, so the problem constructors warn (:class:`PositionWarning`, recorded in ``result.json``'s
``warnings``). A model without such structure gives no warning (which states are positions is then the
user's to say).

>>> import numpy as np
>>> A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]]); B = np.vstack([np.zeros((2, 2)), np.eye(2)])
>>> integrated_coordinates(A, B)
(0, 1)
>>> position_warning(A, B, (0, 1)) is None
True
>>> position_warning(np.diag([1.0, 0.0, 0.0], 1)[:3, :3], np.eye(3)[:, 1:], (0, 2)) is None   # x2' = u2: a position
True
>>> print(position_warning(A, B, (2, 3)))
position: states 2, 3 are not integrated coordinates of the model: A shows x0' = x2, x1' = x3, so the positions are states 0, 1 (the areas are sets of the states given; give position: [0, 1] if that was meant)
"""
from __future__ import annotations

import warnings
from typing import Any, Sequence

import numpy as np

from twostage.linear.lti import continuous_of_discrete

__all__ = ["PositionWarning", "integrated_coordinates", "position_warning", "warn_position"]


class PositionWarning(UserWarning):
    """The given ``position`` indices are not the integrated coordinates of a kinematic-form model."""


def _derivative_of(A: np.ndarray, B: np.ndarray, tol: float) -> dict[int, int]:
    """``{i: j}`` for the states with ``x_i' = a x_j`` (one nonzero entry in row i of A, at j != i; B[i] = 0)."""
    scale = max(float(np.max(np.abs(A))) if A.size else 0.0, float(np.max(np.abs(B))) if B.size else 0.0, 1e-300)
    nz_A, nz_B = np.abs(A) > tol * scale, np.abs(B) > tol * scale
    out = {}
    for i in range(A.shape[0]):
        cols = np.flatnonzero(nz_A[i])
        if len(cols) == 1 and cols[0] != i and not nz_B[i].any():
            out[i] = int(cols[0])
    return out


def integrated_coordinates(A: Any, B: Any, *, tol: float = 0.0) -> tuple[int, ...]:
    """The tops of the integrator chains of ``x' = A x + B u`` (see the module docstring); ``()`` when none.

    ``tol`` (relative to the largest entry) treats smaller entries as zeros (for a model recovered from a
    discretisation); 0 reads the structure exactly.
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    if A.ndim != 2 or B.ndim != 2 or not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        return ()
    deriv = _derivative_of(A, B, tol)
    derivatives = set(deriv.values())
    return tuple(i for i in sorted(deriv) if i not in derivatives)


def _states(idx: Sequence[int]) -> str:
    return ", ".join(str(int(i)) for i in idx)


def position_warning(A: Any, B: Any, position: Sequence[int], *, tol: float = 0.0,
                     key: str = "position") -> str | None:
    """The one-line warning when ``position`` names a state that is another state's derivative (a velocity) in
    a model with integrator chains (None otherwise)."""
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    tops = integrated_coordinates(A, B, tol=tol)
    if not tops:
        return None
    deriv = _derivative_of(A, B, tol)
    # only a state that is another state's derivative (a velocity) contradicts the model: a state nothing
    # integrates (e.g. x2' = u2 next to a double integrator) may well be a position
    velocities = set(deriv.values())
    wrong = [int(i) for i in position if int(i) in velocities]
    if not wrong:
        return None
    chain = ", ".join(f"x{i}' = x{deriv[i]}" for i in tops)
    plural = len(wrong) > 1
    return (f"{key}: state{'s' if plural else ''} {_states(wrong)} {'are' if plural else 'is'} not "
            f"{'integrated coordinates' if plural else 'an integrated coordinate'} of the model: A shows {chain}, "
            f"so the positions are states {_states(tops)} (the areas are sets of the states given; give "
            f"{key}: [{_states(tops[:len(position)])}] if that was meant)")


def warn_position(A: Any, B: Any, position: Sequence[int] | None, *, Ts: float | None = None,
                  discrete: bool = False, key: str = "position", stacklevel: int = 3) -> str | None:
    """Warn (:class:`PositionWarning`) when the given ``position`` contradicts the model's structure.

    ``discrete=True``: ``(A, B)`` is the discrete model, read through its zero-order-hold logarithm with ``Ts``
    (entries below 1e-8 relative treated as zeros). Returns the message (None: no warning).
    """
    if position is None:
        return None
    tol = 0.0
    if discrete:
        if Ts is None:
            return None
        model = continuous_of_discrete(A, B, Ts)
        if model is None:
            return None
        (A, B), tol = model, 1e-8
    msg = position_warning(A, B, position, tol=tol, key=key)
    if msg is not None:
        warnings.warn(msg, PositionWarning, stacklevel=stacklevel)
    return msg
