"""Ready-made denied-area problems: the thesis example of Section 5.5 and a 3-D analogue."""
from __future__ import annotations

import numpy as np

from twostage.defaults import DENIED_CONTROLLER
from twostage.denied.problem import DeniedAreaProblem
from twostage.sets import Polytope

__all__ = ["thesis_example", "example_3d"]


def thesis_example(*, Ts: float = 0.1, Ns_max: int = DENIED_CONTROLLER["Ns_max"],
                   inner_steps: int = DENIED_CONTROLLER["inner_steps"], **kwargs) -> DeniedAreaProblem:
    """The thesis example, Section 5.5, (5.61)-(5.63).

    Double integrator, Q = I, R = I, d1 = 4, d2 = 2, x0 = [10, 0, 2, -5], W = [-0.1, 0.1]^4 (the
    embedded configuration ``thesis-ch5``).

    Parameters
    ----------
    Ts, Ns_max, inner_steps : optional
        Sampling time and horizons (defaults: 0.1 and the ``DENIED_CONTROLLER`` defaults 30, 5).
    **kwargs
        Further keywords of :class:`DeniedAreaProblem` (e.g. ``feas_tol``).

    Returns
    -------
    DeniedAreaProblem
    """
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    G = np.vstack([np.eye(4), -np.eye(4)])[[0, 4, 1, 5, 2, 6, 3, 7]]          # (5.63) row order
    g = np.full(8, 0.1)
    return DeniedAreaProblem(A=A, B=B, Ts=Ts, Q=np.eye(4), R=np.eye(2), D_p=np.eye(2), d1=4.0, d2=2.0,
                             x0=[10.0, 0.0, 2.0, -5.0], W=(G, g), Ns_max=Ns_max, inner_steps=inner_steps, **kwargs)


def example_3d(*, Ts: float = 0.1, Ns_max: int = 20, inner_steps: int = DENIED_CONTROLLER["inner_steps"],
               **kwargs) -> DeniedAreaProblem:
    """A 3-D analogue (p = 3) of the thesis example: 3-D double integrator, W = [-0.05, 0.05]^6.

    Parameters
    ----------
    Ts, Ns_max, inner_steps : optional
        Sampling time and horizons (defaults 0.1, 20, 5).
    **kwargs
        Further keywords of :class:`DeniedAreaProblem`.

    Returns
    -------
    DeniedAreaProblem
    """
    Z, I = np.zeros((3, 3)), np.eye(3)
    A = np.block([[Z, I], [Z, Z]])
    B = np.vstack([Z, I])
    return DeniedAreaProblem(A=A, B=B, Ts=Ts, Q=np.eye(6), R=np.eye(3), D_p=np.eye(3), d1=4.0, d2=2.0,
                             x0=[8.0, 0.0, 1.0, 1.0, -3.0, 0.0], W=Polytope.box([0.05] * 6),
                             Ns_max=Ns_max, inner_steps=inner_steps, **kwargs)
