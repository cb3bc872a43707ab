"""The affine outer stage of a reference state ``x_ref`` (issue 22): the cheapest steady state and the exact
outer value ``V0(x0 - x_s, r - x_s) - mu^T (r - x0) + t0 c_s`` of the fixed-endpoint LQ with the state cost
``|x - x_ref|_Q^2``, continuous (:mod:`twostage.timecostly.reference`) and discrete (the denied area,
:class:`twostage.denied.problem.DeniedAreaProblem`).

With the steady state ``(x_s, u_s)`` (``A x_s + B u_s = 0``, or ``x_s = A x_s + B u_s`` in discrete time) nearest
``x_ref`` and its multiplier ``mu``, the running cost in ``e = x - x_s``, ``v = u - u_s`` is ``|v|_R^2 + |e|_Q^2
- 2 mu^T e' + 2 c_s`` (``e_(k+1) - e_k`` in discrete time): the linear terms integrate (telescope) to the boundary
term ``-mu^T (r - x0)``, so the value is the thesis's quadratic ``V0`` of the deviations plus that term and
``t0 c_s`` (``h c_s`` for ``h`` steps), and the optimal controls are the thesis's about the steady state.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from twostage.errors import SolverError

__all__ = ["SteadyState", "steady_state", "AffineOuter", "cost_to_go_gradient", "KKT_RTOL"]

#: Relative residual of the steady-state KKT system (:func:`steady_state`) above which it is refused.
KKT_RTOL = 1e-9


@dataclass(frozen=True)
class SteadyState:
    """The cheapest steady state of the outer stage (:func:`steady_state`).

    Attributes
    ----------
    x, u : (n,), (m,) ``x_s``, ``u_s`` with ``A x_s + B u_s = 0``.
    mu : (n,) the multiplier of ``A x + B u = 0``.
    cost_rate : ``c_s = 1/2 (|u_s|_R^2 + |x_s - x_ref|_Q^2)``, the running cost at the steady state.
    """

    x: np.ndarray
    u: np.ndarray
    mu: np.ndarray
    cost_rate: float


def steady_state(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, x_ref: np.ndarray, *,
                 discrete: bool = False) -> SteadyState:
    """``min 1/2 (|u|_R^2 + |x - x_ref|_Q^2)`` subject to ``A x + B u = 0`` by its KKT system
    ``[[R, 0, B^T], [0, Q, A^T], [B, A, 0]] (u, x, mu) = (0, Q x_ref, 0)`` (least squares: ``x, u`` may be
    non-unique where ``Q`` does not weight them, any solution serves; the system is always consistent).

    ``discrete=True``: the steady state of ``x+ = A x + B u`` (``(A - I) x + B u = 0``).  Then, for the stage
    cost ``1/2 (|u_k|_R^2 + |x_k - x_ref|_Q^2)`` summed over ``h`` steps from ``x`` to ``x_h = r``, the linear terms
    telescope (``-mu^T (e_(k+1) - e_k)``) and :class:`AffineOuter` with ``t0 = h`` and the ``Xi`` of the discrete
    outer stage is its exact value (tests/test_denied_x_ref.py checks it against the direct QP).

    Raises
    ------
    SolverError
        The KKT system is not solved to :data:`KKT_RTOL` in double precision (one line).
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    Q, R = np.asarray(Q, dtype=float), np.asarray(R, dtype=float)
    n, m = B.shape
    if discrete:
        A = A - np.eye(n)
    K = np.block([[R, np.zeros((m, n)), B.T], [np.zeros((n, m)), Q, A.T], [B, A, np.zeros((n, n))]])
    rhs = np.concatenate([np.zeros(m), Q @ x_ref, np.zeros(n)])
    sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
    res = float(np.linalg.norm(K @ sol - rhs))
    scale = float(np.linalg.norm(K, 2) * max(np.linalg.norm(sol), 1e-300) + np.linalg.norm(rhs))
    if not (np.all(np.isfinite(sol)) and res <= KKT_RTOL * scale):
        raise SolverError(f"weights.x_ref: the steady state of the outer stage (A x + B u = 0 nearest x_ref) is "
                          f"beyond double precision (KKT residual {res:.3g}): check the scale of Q, R and x_ref")
    u, x, mu = sol[:m], sol[m:m + n], sol[m + n:]
    d = x - x_ref
    return SteadyState(x, u, mu, 0.5 * float(u @ R @ u + d @ Q @ d))


class AffineOuter:
    """The outer-stage value ``V(x0, r0) = V0(x0 - x_s, r0 - x_s) - mu^T (r0 - x0) + t0 c_s`` of a reference state
    (module docstring), as ``r0^T Xi3 r0 + 2 h^T r0 + kappa`` for (EP2).

    Parameters
    ----------
    outer : :class:`~twostage.linear.lq.OuterCost` (``Xi1, Xi2, Xi3`` over ``t0``).
    steady : :class:`SteadyState`.
    x0 : (n,) the initial state.
    t0 : the outer-stage duration.

    Attributes
    ----------
    lin : (n,) ``h = Xi2^T e0 - Xi3 x_s - mu / 2`` (``e0 = x0 - x_s``), the linear term in ``r0``.
    const : ``kappa``, the value at ``r0 = 0``.
    """

    def __init__(self, outer: Any, steady: SteadyState, x0: np.ndarray, t0: float):
        self.outer, self.steady, self.t0 = outer, steady, float(t0)
        self.x0 = np.asarray(x0, dtype=float)
        xs, mu = steady.x, steady.mu
        e0 = self.x0 - xs
        self.e0 = e0
        self.offset = float(mu @ self.x0) + self.t0 * steady.cost_rate
        self.lin = outer.Xi2.T @ e0 - outer.Xi3 @ xs - 0.5 * mu
        self.const = float(e0 @ outer.Xi1 @ e0 - 2.0 * e0 @ outer.Xi2 @ xs + xs @ outer.Xi3 @ xs) + self.offset

    def cost(self, r0: np.ndarray) -> float:
        """``V(x0, r0)``, evaluated in the deviation from the steady state (no cancellation of ``kappa``)."""
        r0 = np.asarray(r0, dtype=float)
        oc, a, b = self.outer, self.e0, r0 - self.steady.x
        v0 = float(a @ oc.Xi1 @ a + 2 * a @ oc.Xi2 @ b + b @ oc.Xi3 @ b)     # V0 (any object with Xi1..Xi3)
        return v0 - float(self.steady.mu @ r0) + self.offset

    def gradient(self, r0: np.ndarray) -> np.ndarray:
        """``dV/dr0 = 2 (Xi3 r0 + h)``."""
        return 2.0 * (self.outer.Xi3 @ np.asarray(r0, dtype=float) + self.lin)

    def free_end(self, fe: Any) -> tuple[np.ndarray, float]:
        """``(m0, Omin)``: the minimiser over ``r0`` and the minimum, from the free-end data ``fe``
        (:class:`~twostage.linear.outer_cost.FreeEndCost` of ``V0``): ``m0 = x_s + N e0 + F F^T mu``,
        ``Omin = e0^T Fm e0 - 1/2 |F^T mu|^2 - mu^T (x_s + N e0 - x0) + t0 c_s``."""
        xs, mu = self.steady.x, self.steady.mu
        Ne0 = fe.N @ self.e0
        Ftm = fe.F.T @ mu
        m0 = xs + Ne0 + fe.F @ Ftm
        omin = float(self.e0 @ fe.Fm @ self.e0) - 0.5 * float(Ftm @ Ftm) - float(mu @ (xs + Ne0 - self.x0)) \
            + self.t0 * self.steady.cost_rate
        return m0, omin


def cost_to_go_gradient(oc: Any, steady: SteadyState, x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``grad_x`` of the cost-to-go from ``x`` to ``r`` over the horizon of ``oc``: ``2 Xi1 (x - x_s) + 2 Xi2 (r -
    x_s) + mu`` (the costate of the feedback law (4.35) with a reference state)."""
    xs = steady.x
    return 2.0 * (oc.Xi1 @ (x - xs) + oc.Xi2 @ (r - xs)) + steady.mu
