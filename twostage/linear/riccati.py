"""Fixed-endpoint LQ by the Riccati route (4.33)-(4.34), integrated with CasADi.

This module is an *independent* implementation of the outer-stage quantities of
Section 4.3.2 (it shares only the :class:`~twostage.linear.outer_cost.OuterCost` container with
:mod:`twostage.linear.lq`, which computes the same objects through matrix exponentials and
falls back to this route when they are ill-conditioned); the tests compare the two.

Problem (outer stage of (P2)): from ``x(t) = x`` reach ``x(t0) = r`` minimising
``1/2 int_t^t0 |u|_R^2 + |x|_Q^2``, with ``x' = A x + B u``.

Equations (4.33), integrated *backwards* from ``t0`` with ``S(t0) = 0``,
``V(t0) = I``, ``P(t0) = 0``::

    -S' = A^T S + S A - S B R^-1 B^T S + Q        (4.33a)
     K  = R^-1 B^T S                                (4.33b)
    -V' = (A - B K)^T V                             (4.33c)
     P' = V^T B R^-1 B^T V                          (4.33d)

In the reversed time ``tau = t0 - t`` this is an initial-value problem
``dS/dtau = A^T S + S A - S G S + Q``, ``dV/dtau = (A - B K)^T V``,
``dP/dtau = -V^T G V`` (``G = B R^-1 B^T``), which is built symbolically in
CasADi and handed to ``casadi.integrator`` (CVODES or IDAS, tight tolerances).

Derivation of the cost-to-go (used for ``Xi1, Xi2, Xi3``)
---------------------------------------------------------
Let ``nu`` be the multiplier of the terminal constraint ``x(t0) = r``.  The
sweep ansatz ``lambda(t) = S(t) x(t) + V(t) nu`` satisfies the costate
equation ``lambda' = -Q x - A^T lambda`` with ``lambda(t0) = nu`` exactly
when (4.33a)-(4.33c) hold.  Along the optimal arc ``u = -R^-1 B^T lambda`` and

    d/dt (V^T x + P nu) = V'^T x + V^T x' + P' nu = 0      (by (4.33c)-(4.33d)),

so ``V^T(t) x(t) + P(t) nu = V^T(t0) x(t0) + 0 = r`` and, with ``P`` invertible,
``nu = P^-1 (r - V^T x)``.  The cost-to-go is therefore

    J(t, x) = 1/2 x^T S x + nu^T (V^T x - r) + 1/2 nu^T P nu |_{nu = P^-1 (r - V^T x)}
            = 1/2 x^T S x - 1/2 (V^T x - r)^T P^-1 (V^T x - r),

whose gradient ``S x + V P^-1 (r - V^T x) = S x + V nu`` is the costate, as it
must be.  By (4.33d) ``P(t) = -int_t^t0 V^T G V <= 0`` (negative definite for
``t < t0`` iff ``(A, B)`` is reachable), so with ``W = (-P)^-1 > 0``

    J = 1/2 x^T (S + V W V^T) x - x^T V W r + 1/2 r^T W r.

Matching ``|x|^2_Xi1 + 2 x^T Xi2 r + |r|^2_Xi3`` (the convention of (EP2), no
1/2 in front) at ``t = 0`` gives::

    Xi1 = 1/2 (S(0) - V(0) P(0)^-1 V(0)^T)
    Xi2 = 1/2 V(0) P(0)^-1
    Xi3 = -1/2 P(0)^-1

and the optimal control ``u = -R^-1 B^T (S x + V nu) = -H x - L r`` gives the
gains (4.34): ``H = K - R^-1 B^T V P^-1 V^T``, ``L = R^-1 B^T V P^-1`` (4.35).
Inverses of ``P`` are taken through a Cholesky factorisation of ``-P``.

Accuracy: relative errors ~1e-12 against the closed forms for moderate horizons.  Close to
``t0`` the gains (4.34) are intrinsically ill-conditioned (``P`` has eigenvalues of order
``(t0 - t)^3``): ~1e-8 at ``t0 - t = 0.01`` for a generic ``B``.  On long horizons this route
stays accurate (e.g. ``Xi2`` of the double integrator at ``t0 = 20`` to ~1e-9 relative although
``|Xi2| ~ 1e-7``), unlike formulas that subtract blocks of the Hamiltonian exponential.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla

from twostage import values as v
from twostage.errors import ConfigError, SolverError
from twostage.linear.outer_cost import OuterCost

__all__ = [
    "RiccatiSolution",
    "riccati_solution",
    "riccati_outer_cost_matrices",
    "riccati_feedback_gains",
]


@dataclass(frozen=True)
class RiccatiSolution:
    """Solution of (4.33)-(4.34) at the requested times (stacked along axis 0).

    Attributes
    ----------
    times : (k,) array, the requested times ``t < t0`` (in the order given).
    t0 : float, the boundary (switching) time of (4.33).
    S, V, P : (k, n, n) arrays, (4.33a), (4.33c), (4.33d); ``S`` symmetric, ``P`` symmetric negative definite.
    K : (k, m, n) array, (4.33b).
    H, L : (k, m, n) arrays, the feedback gains (4.34a)-(4.34b); ``u = -H x - L r`` (4.35).
    """

    times: np.ndarray
    t0: float
    S: np.ndarray
    V: np.ndarray
    P: np.ndarray
    K: np.ndarray
    H: np.ndarray
    L: np.ndarray

    def outer_cost(self, i: int = 0) -> OuterCost:
        """``Xi1, Xi2, Xi3`` of the cost-to-go from time ``times[i]`` to ``t0`` (horizon ``t0 - times[i]``).

        ``Xi1 = 1/2 (S - V P^-1 V^T)``, ``Xi2 = 1/2 V P^-1``, ``Xi3 = -1/2 P^-1`` (see the module docstring);
        for ``times[i] = 0`` these are (4.31a)-(4.31c).
        """
        S, V, W = self.S[i], self.V[i], _neg_inv(self.P[i])
        Xi1 = _sym(0.5 * (S + V @ W @ V.T))
        Xi2 = -0.5 * V @ W
        Xi3 = _sym(0.5 * W)
        return OuterCost(Xi1, Xi2, Xi3, float(self.t0 - self.times[i]))


def _sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


def _neg_inv(P: np.ndarray) -> np.ndarray:
    """``(-P)^-1`` for symmetric negative definite ``P`` (Cholesky of ``-P``)."""
    try:
        c = sla.cho_factor(-_sym(P), lower=True)
    except np.linalg.LinAlgError:
        raise SolverError(
            "P(t) of (4.33d) is not negative definite: (A, B) is not reachable over this horizon"
        ) from None
    return _sym(sla.cho_solve(c, np.eye(P.shape[0])))


def _check_system(A, B, Q, R):
    A = v.matrix(A, "A")
    if A.shape[0] != A.shape[1]:
        raise ConfigError(f"A: must be square, got shape {A.shape}")
    n = A.shape[0]
    B = v.matrix(B, "B")
    if B.shape[0] != n:
        raise ConfigError(f"B: expected {n} rows to match A, got {B.shape[0]}")
    m = B.shape[1]
    Q = v.positive_semidefinite(v.matrix(Q, "Q", (n, n)), "Q")
    R = v.positive_definite(v.matrix(R, "R", (m, m)), "R")
    return A, B, Q, R


def _riccati_integrator(A, B, Q, R, taus, *, solver, rtol, atol):
    """CasADi integrator of (4.33) in reversed time ``tau = t0 - t``; returns ``(nx, len(taus))``."""
    n, m = B.shape
    G = B @ np.linalg.solve(R, B.T)
    RiBt = np.linalg.solve(R, B.T)
    x = ca.SX.sym("x", 3 * n * n)
    S = ca.reshape(x[: n * n], n, n)
    V = ca.reshape(x[n * n: 2 * n * n], n, n)
    K = ca.mtimes(ca.DM(RiBt), S)                                       # (4.33b)
    Ac = ca.DM(A) - ca.mtimes(ca.DM(B), K)
    dS = ca.mtimes(ca.DM(A.T), S) + ca.mtimes(S, ca.DM(A)) \
        - ca.mtimes([S, ca.DM(G), S]) + ca.DM(Q)                          # (4.33a), reversed
    dV = ca.mtimes(Ac.T, V)                                             # (4.33c), reversed
    dP = -ca.mtimes([V.T, ca.DM(G), V])                                 # (4.33d), reversed
    ode = ca.vertcat(ca.vec(dS), ca.vec(dV), ca.vec(dP))
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 200000}
    if solver in ("cvodes", "idas"):  # SUNDIALS messages would spill onto stderr; failures raise anyway
        opts.update(disable_internal_warnings=True, show_eval_warnings=False)
    F = ca.integrator("riccati_433", solver, {"x": x, "ode": ode}, 0.0, list(taus), opts)
    x0 = np.concatenate([np.zeros(n * n), np.eye(n).ravel(order="F"), np.zeros(n * n)])
    try:
        out = F(x0=x0)
    except RuntimeError as exc:  # pragma: no cover - integrator failure
        raise SolverError(f"CasADi integrator ({solver}) failed on (4.33): {exc}") from None
    return np.array(out["xf"]).reshape(3 * n * n, len(taus))


def riccati_solution(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    t0: float,
    times,
    *,
    solver: str = "cvodes",
    rtol: float = 1e-13,
    atol: float = 1e-18,
) -> RiccatiSolution:
    """Integrate (4.33a)-(4.33d) backwards from ``t0`` and form the gains (4.34) at ``times``.

    Parameters
    ----------
    A, B : (n, n), (n, m) system matrices of (4.1).
    Q : (n, n) symmetric positive semidefinite state weight; R : (m, m) symmetric positive definite.
    t0 : float > 0, the boundary time where ``S = 0``, ``V = I``, ``P = 0``.
    times : scalar or (k,) array of times ``t < t0`` (any order, duplicates allowed).
    solver : ``"cvodes"`` (default) or ``"idas"``.
    rtol, atol : integrator tolerances.  ``atol`` is tiny on purpose: close to ``t0`` the entries of
        ``P`` shrink like ``(t0 - t)^3`` and ``P^-1`` amplifies absolute errors, so the step control
        must be (almost) purely relative.

    Returns
    -------
    RiccatiSolution with ``S, V, P, K, H, L`` stacked per requested time.

    Raises
    ------
    ConfigError for bad arguments (including ``t >= t0``); SolverError if ``P(t)`` is not
    negative definite (``(A, B)`` not reachable) or the integrator fails.
    """
    A, B, Q, R = _check_system(A, B, Q, R)
    t0 = v.positive_scalar(t0, "t0")
    if solver not in ("cvodes", "idas"):
        raise ConfigError(f"solver: must be 'cvodes' or 'idas', got {solver!r}")
    times = np.atleast_1d(v.finite_array(times, "times"))
    if times.ndim != 1 or times.size == 0:
        raise ConfigError(f"times: expected a non-empty 1-D array, got shape {times.shape}")
    if np.any(times >= t0):
        raise ConfigError(f"times: the gains (4.34) are defined for t < t0 = {t0}, got max {times.max()}")
    n, m = B.shape
    taus, inverse = np.unique(t0 - times, return_inverse=True)       # increasing reversed times
    X = _riccati_integrator(A, B, Q, R, taus, solver=solver, rtol=rtol, atol=atol)[:, inverse]
    k = times.size
    S = np.empty((k, n, n))
    V = np.empty((k, n, n))
    P = np.empty((k, n, n))
    K = np.empty((k, m, n))
    H = np.empty((k, m, n))
    L = np.empty((k, m, n))
    RiBt = np.linalg.solve(R, B.T)
    for i in range(k):
        col = X[:, i]
        S[i] = _sym(col[: n * n].reshape(n, n, order="F"))
        V[i] = col[n * n: 2 * n * n].reshape(n, n, order="F")
        P[i] = _sym(col[2 * n * n:].reshape(n, n, order="F"))
        K[i] = RiBt @ S[i]                                              # (4.33b)
        W = _neg_inv(P[i])                                              # -P^-1
        H[i] = K[i] + RiBt @ V[i] @ W @ V[i].T                          # (4.34a)
        L[i] = -RiBt @ V[i] @ W                                         # (4.34b)
    return RiccatiSolution(times.copy(), t0, S, V, P, K, H, L)


def riccati_outer_cost_matrices(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, t0: float, **kwargs
) -> OuterCost:
    """``Xi1, Xi2, Xi3`` of (4.31) from ``S(0), V(0), P(0)`` of (4.33) (cost-to-go, see module docstring).

    ``kwargs`` (``solver``, ``rtol``, ``atol``) are passed to :func:`riccati_solution`.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    Q : (n, n) symmetric PSD state weight
    R : (m, m) symmetric PD input weight
    t0 : float > 0, the outer-stage horizon.

    Returns
    -------
    OuterCost
    """
    return riccati_solution(A, B, Q, R, t0, [0.0], **kwargs).outer_cost(0)


def riccati_feedback_gains(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, t0: float, t: float, **kwargs
) -> tuple[np.ndarray, np.ndarray]:
    """Gains ``H(t), L(t)`` of (4.34) at one time ``t < t0``; control (4.35) ``u = -H x - L r``.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    Q : (n, n) symmetric PSD state weight
    R : (m, m) symmetric PD input weight
    t0 : float > 0, the boundary time.
    t : float < t0.

    Returns
    -------
    (H, L) : two (m, n) arrays.
    """
    sol = riccati_solution(A, B, Q, R, t0, [t], **kwargs)
    return sol.H[0], sol.L[0]
