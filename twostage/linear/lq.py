"""Fixed-endpoint linear-quadratic machinery (continuous time, Section 4.3).

All costs follow the thesis's convention: ``1/2 * integral(|u|_R^2 + |x|_Q^2)``.

Closed forms use matrix exponentials (scipy.linalg.expm):

* the weighted reachability gramian ``Delta(tau)`` of (EP1) by Van Loan's block
  exponential;
* the outer-stage cost matrices ``Xi1, Xi2, Xi3`` of (4.31) through the
  Hamiltonian matrix ``[[A, -B R^-1 B^T], [-Q, -A^T]]``: along an optimal arc
  ``d/dt (lambda^T x) = -(|x|_Q^2 + |u|_R^2)``, so the optimal cost from ``x0``
  to ``r`` in time ``t0`` is ``1/2 (lambda(0)^T x0 - lambda(t0)^T r)``, a
  quadratic form in ``(x0, r)``.

The Riccati route (4.33)-(4.34) is implemented independently in
:mod:`twostage.linear.riccati`: it is the fallback when the exponential is ill-conditioned
(:func:`outer_cost_matrices`) and the tests' cross-check.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from twostage.errors import ConfigError
from twostage.linear.outer_cost import OuterCost
from twostage.linear.riccati import riccati_outer_cost_matrices, riccati_solution

__all__ = ["OuterCost", "MAX_E12_CONDITION", "transition_matrix", "reachability_gramian", "hamiltonian_matrix",
           "outer_cost_matrices", "outer_cost_matrices_closed_form", "outer_cost_matrices_grid", "outer_costate0",
           "outer_feedback_gains", "inner_cost", "inner_control"]


def _sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


def transition_matrix(A: np.ndarray, tau: float) -> np.ndarray:
    """State-transition matrix ``Phi(t0 + tau, t0) = expm(A tau)``, shape (n, n).

    Parameters
    ----------
    A : (n, n) array
    tau : float, elapsed time.

    Returns
    -------
    (n, n) array
    """
    return sla.expm(A * tau)


def reachability_gramian(A: np.ndarray, B: np.ndarray, R: np.ndarray, tau: float) -> np.ndarray:
    """Weighted reachability gramian of (EP1), shape (n, n).

    ``Delta(tau) = int_0^tau e^{A s} B R^-1 B^T e^{A^T s} ds`` by Van Loan's method:
    ``expm([[-A, G], [0, A^T]] tau) = [[*, F12], [0, F22]]`` and ``Delta = F22^T F12``.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    R : (m, m) symmetric PD input weight
    tau : float, the horizon.

    Returns
    -------
    (n, n) symmetric array ``Delta(tau)``.
    """
    n = A.shape[0]
    G = B @ np.linalg.solve(R, B.T)
    C = np.block([[-A, G], [np.zeros((n, n)), A.T]])
    E = sla.expm(C * tau)
    return _sym(E[n:, n:].T @ E[:n, n:])


def hamiltonian_matrix(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``[[A, -B R^-1 B^T], [-Q, -A^T]]`` for ``x' = A x + B u``, ``u = -R^-1 B^T lambda``.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    Q : (n, n) symmetric PSD state weight
    R : (m, m) symmetric PD input weight

    Returns
    -------
    (2n, 2n) array
    """
    G = B @ np.linalg.solve(R, B.T)
    return np.block([[A, -G], [-Q, -A.T]])


def _hamiltonian_blocks(A, B, Q, R, tau):
    n = A.shape[0]
    E = sla.expm(hamiltonian_matrix(A, B, Q, R) * tau)
    return E[:n, :n], E[:n, n:], E[n:, :n], E[n:, n:]


#: Largest condition number of ``E12`` accepted by the closed form before switching to the Riccati route.
MAX_E12_CONDITION = 1e10


def outer_cost_matrices(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, t0: float) -> OuterCost:
    """``Xi1, Xi2, Xi3`` of (4.31): closed form (:func:`outer_cost_matrices_closed_form`) when it is
    well conditioned, else the Riccati route (4.33) through a stiff CasADi/CVODES integrator
    (:func:`twostage.linear.riccati.riccati_outer_cost_matrices`).

    The Hamiltonian exponential overflows or becomes ill-conditioned when ``|Ham| t0`` is large (long
    horizons, a huge ``Q`` or a tiny ``R``); the backward Riccati equations stay well posed there.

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
    oc = outer_cost_matrices_closed_form(A, B, Q, R, t0)
    if oc is not None:
        return oc
    return riccati_outer_cost_matrices(A, B, Q, R, t0)


def outer_cost_matrices_closed_form(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                                    t0: float) -> OuterCost | None:
    """``Xi1, Xi2, Xi3`` of (4.31) in closed form (Hamiltonian exponential); None when ill-conditioned.

    With ``expm(Ham t0) = [[E11, E12], [E21, E22]]`` and
    ``lambda(0) = E12^-1 (r - E11 x0)``, the cost ``1/2 (lambda(0)^T x0 - lambda(t0)^T r)`` gives
    ``Xi1 = -1/2 E12^-1 E11``, ``Xi3 = -1/2 E22 E12^-1`` and
    ``Xi2 = 1/4 (E12^-1 - E21^T + (E22 E12^-1 E11)^T) = 1/2 E12^-1`` by the symplectic identities
    (``E11^T E22 - E21^T E12 = I``, ``E12^T E22`` symmetric); the short form avoids cancelling
    terms of size ``e^{2 lambda t0}`` on long horizons.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    Q : (n, n) symmetric PSD state weight
    R : (m, m) symmetric PD input weight
    t0 : float > 0, the outer-stage horizon.

    Returns
    -------
    OuterCost or None
        None when the exponential overflows or ``cond(E12) > MAX_E12_CONDITION``.
    """
    with np.errstate(all="ignore"):
        E11, E12, _, E22 = _hamiltonian_blocks(A, B, Q, R, t0)
    if not (np.all(np.isfinite(E11)) and np.all(np.isfinite(E12)) and np.all(np.isfinite(E22))):
        return None
    if np.linalg.cond(E12) > MAX_E12_CONDITION:
        return None
    E12inv_E11 = np.linalg.solve(E12, E11)
    E22_E12inv = np.linalg.solve(E12.T, E22.T).T
    Xi1 = _sym(-0.5 * E12inv_E11)
    Xi3 = _sym(-0.5 * E22_E12inv)
    Xi2 = 0.5 * np.linalg.inv(E12)
    return OuterCost(Xi1, Xi2, Xi3, float(t0))


def outer_cost_matrices_grid(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, t0: float,
                             times) -> list[OuterCost]:
    """Cost-to-go matrices for the remaining horizons ``t0 - t`` at every ``t`` in ``times`` (< t0).

    Closed form for each time when all are well conditioned, else one Riccati integration (4.33) that
    outputs them all.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    Q : (n, n) symmetric PSD state weight
    R : (m, m) symmetric PD input weight
    t0 : float > 0, the boundary (switching) time.
    times : (k,) times in ``[0, t0)``.

    Returns
    -------
    list of OuterCost
        One per time, of horizon ``t0 - t``.
    """
    times = np.asarray(times, dtype=float)
    out = [outer_cost_matrices_closed_form(A, B, Q, R, t0 - t) for t in times]
    if all(oc is not None for oc in out):
        return out
    sol = riccati_solution(A, B, Q, R, t0, list(times))
    return [sol.outer_cost(i) for i in range(len(times))]


def outer_costate0(A, B, Q, R, t0: float, x0: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Initial costate ``lambda(0) = E12^-1 (r - E11 x0)`` of the optimal arc from ``x0`` to ``r``.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    Q : (n, n) symmetric PSD state weight
    R : (m, m) symmetric PD input weight
    t0 : float > 0, the horizon.
    x0, r : (n,) initial and final states.

    Returns
    -------
    (n,) array
    """
    E11, E12, _, _ = _hamiltonian_blocks(A, B, Q, R, t0)
    return np.linalg.solve(E12, r - E11 @ x0)


def outer_feedback_gains(A, B, Q, R, t0: float, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Feedback gains ``H(t), L(t)`` of (4.34) for ``t in [0, t0)``; control (4.35) ``u = -H x - L r``.

    The cost-to-go from ``(t, x)`` to ``r`` at ``t0`` is ``|x|^2_Xi1 + 2 x^T Xi2 r + |r|^2_Xi3`` with the
    matrices of horizon ``t0 - t``, so ``u = -R^-1 B^T grad_x J = -2 R^-1 B^T (Xi1 x + Xi2 r)``:
    ``H = 2 R^-1 B^T Xi1``, ``L = 2 R^-1 B^T Xi2``.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    Q : (n, n) symmetric PSD state weight
    R : (m, m) symmetric PD input weight
    t0 : float > 0, the boundary time.
    t : float in ``[0, t0)``.

    Returns
    -------
    (H, L) : two (m, n) arrays.
    """
    if not t < t0:
        raise ConfigError(f"t: the gains are defined for t < t0 = {t0}, got {t}")
    oc = outer_cost_matrices(A, B, Q, R, t0 - t)
    RiBt = np.linalg.solve(R, B.T)
    return 2 * RiBt @ oc.Xi1, 2 * RiBt @ oc.Xi2


def inner_cost(A, B, R, tau: float, r0: np.ndarray, rf: np.ndarray) -> float:
    """Minimum effort ``1/2 |Phi(tau) r0 - rf|^2_{Delta^-1(tau)}`` to go from ``r0`` to ``rf`` in ``tau`` (EP1).

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    R : (m, m) symmetric PD input weight
    tau : float > 0, the inner-stage duration.
    r0, rf : (n,) initial and final states.

    Returns
    -------
    float
    """
    e = transition_matrix(A, tau) @ r0 - rf
    return 0.5 * float(e @ np.linalg.solve(reachability_gramian(A, B, R, tau), e))


def inner_control(A, B, R, tau: float, r0: np.ndarray, rf: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Open-loop inner control (4.13) at elapsed times ``s`` (shape (k,)) in ``[0, tau)``; shape (k, m).

    ``u(s) = -R^-1 B^T e^{A^T (tau - s)} Delta^-1(tau) (Phi(tau) r0 - rf)``.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    R : (m, m) symmetric PD input weight
    tau : float > 0, the inner-stage duration.
    r0, rf : (n,) initial and final states.
    s : (k,) elapsed times.

    Returns
    -------
    (k, m) array
    """
    nu = np.linalg.solve(reachability_gramian(A, B, R, tau), transition_matrix(A, tau) @ r0 - rf)
    RiBt = np.linalg.solve(R, B.T)
    return np.array([-RiBt @ sla.expm(A.T * (tau - si)) @ nu for si in np.atleast_1d(s)])
