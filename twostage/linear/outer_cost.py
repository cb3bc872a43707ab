"""The outer-stage cost-to-go of (EP2) as a quadratic form, shared by the closed-form route
(:mod:`twostage.linear.lq`), the Riccati route (:mod:`twostage.linear.riccati`) and the discrete-time
analogue (:mod:`twostage.linear.discrete`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["OuterCost"]


@dataclass(frozen=True)
class OuterCost:
    """Minimum outer-stage cost ``|x0|^2_Xi1 + 2 x0^T Xi2 r + |r|^2_Xi3`` of (EP2).

    Attributes
    ----------
    Xi1, Xi2, Xi3 : (n, n) arrays, (4.31a)-(4.31c).
    horizon : float, the outer-stage duration ``t0``.
    """

    Xi1: np.ndarray
    Xi2: np.ndarray
    Xi3: np.ndarray
    horizon: float

    def cost(self, x0: np.ndarray, r: np.ndarray) -> float:
        """The quadratic cost for initial state ``x0`` and switching state ``r``.

        Parameters
        ----------
        x0 : (n,) array, the initial state.
        r : (n,) array, the switching state.

        Returns
        -------
        float
            ``|x0|^2_Xi1 + 2 x0^T Xi2 r + |r|^2_Xi3``.
        """
        return float(x0 @ self.Xi1 @ x0 + 2 * x0 @ self.Xi2 @ r + r @ self.Xi3 @ r)


@dataclass(frozen=True)
class FreeEndCost:
    """The outer stage of (EP2) with its switching state free: the data of the reduced (EP2).

    The outer cost is ``Omin + (r - m0)^T Xi3 (r - m0)`` with ``Omin = x0^T Fm x0`` (the free-end optimum),
    ``m0 = N x0`` (the free-end optimal switching state) and ``(2 Xi3)^-1 = F F^T`` (the covariance of the
    switching state in the Gaussian reading of the quadratic form), each computed without inverting ``Xi3``.

    Attributes
    ----------
    F : (n, n) array, a factor of ``(2 Xi3)^-1``.
    N : (n, n) array, ``m0 = N x0``.
    Fm : (n, n) symmetric array, ``Omin = x0^T Fm x0``.
    route : ``"are"`` (the algebraic Riccati equation) or ``"inverse"`` (``Xi3`` inverted, equilibrated).
    """

    F: np.ndarray
    N: np.ndarray
    Fm: np.ndarray
    route: str
