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

from twostage.errors import ConfigError, SolverError
from twostage.linear.outer_cost import FreeEndCost, OuterCost
from twostage.linear.riccati import riccati_outer_cost_matrices, riccati_solution

__all__ = ["OuterCost", "FreeEndCost", "MAX_E12_CONDITION", "transition_matrix", "reachability_gramian", "gramian_factor",
           "gramian_psd_factor", "gramian_psd_factor_scaled", "closed_loop_gramian_factor", "free_end_matrices",
           "hamiltonian_matrix",
           "outer_cost_matrices", "outer_cost_matrices_closed_form", "outer_cost_matrices_are", "MAX_RICCATI_N", "outer_cost_matrices_grid", "outer_costate0",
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


def _equilibrated_gramian(A: np.ndarray, B: np.ndarray, R: np.ndarray, tau: float, direct: bool = True,
                          sc0: np.ndarray | None = None):
    """``(sc, Delta1)`` with ``Delta(tau) = diag(sc) Delta1 diag(sc)`` and ``diag(Delta1)`` close to one: the
    gramian of the rescaled pair ``(S^-1 A S, S^-1 B)``, the state rescaled by the square root of the gramian's
    diagonal, recomputed in the new coordinates (see :func:`gramian_factor`).  ``sc`` is None when the plain
    gramian ``Delta1`` is already well scaled (diagonal spread below ``1e3``; only with ``direct``).  ``sc0``: the
    scaling to start from (e.g. that of a nearby ``tau``: then one exponential usually suffices)."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    sc = np.ones(A.shape[0]) if sc0 is None else np.asarray(sc0, dtype=float).copy()
    if sc0 is None:
        D = reachability_gramian(A, B, R, tau)
    else:
        D = reachability_gramian(A * (1.0 / sc)[:, None] * sc[None, :], B / sc[:, None], R, tau)
    d = np.diag(D)
    if direct and sc0 is None and np.all(d > 0) and np.max(d) <= _WELL_SCALED * np.min(d):  # comparable entries
        return None, D
    D1, fresh = D, True                      # D1 is the gramian at the current sc (no exponential repeated)
    for _ in range(_EQUILIBRATION_STEPS):
        if not fresh:
            Ab = A * (1.0 / sc)[:, None] * sc[None, :]
            D1 = reachability_gramian(Ab, B / sc[:, None], R, tau)
        d = np.diag(D1)
        if np.all(np.abs(d - 1.0) < 0.5) or not np.all(np.isfinite(d)):
            return sc, D1
        sc = sc * np.sqrt(np.maximum(d, np.finfo(float).tiny / np.finfo(float).eps))
        fresh = False
    Ab = A * (1.0 / sc)[:, None] * sc[None, :]
    return sc, reachability_gramian(Ab, B / sc[:, None], R, tau)


def gramian_factor(A: np.ndarray, B: np.ndarray, R: np.ndarray, tau: float) -> np.ndarray:
    """A lower-triangular factor ``L`` of the gramian of (EP1), ``Delta(tau) = L L^T``, accurate when the
    entries of ``Delta`` span many orders of magnitude (chains of integrators, short horizons).

    ``Delta(tau) = S Delta1 S`` with ``Delta1`` the gramian of the rescaled pair ``(S^-1 A S, S^-1 B)``,
    ``S`` diagonal: the state is rescaled by the square root of the gramian's diagonal, recomputed in the
    new coordinates, until that diagonal is close to one (equilibration).  Then the entries of ``Delta1``
    have comparable sizes, Van Loan's exponential computes each to a small *relative* error and its
    Cholesky factor exists whenever its condition number is below about ``1 / eps``; ``L = S chol(Delta1)``.
    A gramian whose diagonal spans less than ``1e3`` is factored directly (one exponential).

    Parameters
    ----------
    A : (n, n) array; B : (n, m) array; R : (m, m) symmetric PD; tau : float > 0.

    Returns
    -------
    (n, n) lower-triangular array.

    Raises
    ------
    numpy.linalg.LinAlgError
        ``Delta1`` is not numerically positive definite (the gramian is beyond double precision).
    """
    sc, D1 = _equilibrated_gramian(A, B, R, tau)
    if sc is None:
        try:
            return np.linalg.cholesky(D1)
        except np.linalg.LinAlgError:  # well scaled but indefinite in rounding: equilibrate anyway
            sc, D1 = _equilibrated_gramian(A, B, R, tau, direct=False)
    return sc[:, None] * np.linalg.cholesky(D1)


def gramian_psd_factor(A: np.ndarray, B: np.ndarray, R: np.ndarray, tau: float) -> np.ndarray:
    """A factor ``F`` (n, n) with ``Delta(tau) = F F^T`` that exists at any condition number: the equilibrated
    gramian of :func:`gramian_factor` factored by its eigen-decomposition, rounding-level negative eigenvalues
    set to zero.  For the quantities that need ``Delta`` but not its inverse (e.g. ``C Delta C^T`` of the
    positions, :meth:`twostage.timecostly.TimeCostlySolver.solve` in its reduced form), where a gramian with
    condition ``1e20`` is still an accurate PSD matrix.

    Parameters
    ----------
    A : (n, n) array; B : (n, m) array; R : (m, m) symmetric PD; tau : float > 0.

    Returns
    -------
    (n, n) array.
    """
    return gramian_psd_factor_scaled(A, B, R, tau)[0]


def gramian_psd_factor_scaled(A: np.ndarray, B: np.ndarray, R: np.ndarray, tau: float,
                              sc0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`gramian_psd_factor` and the diagonal scaling it used, starting from ``sc0`` (that of a nearby
    ``tau``, which saves the equilibration's exponentials).  Returns ``(F, sc)``."""
    sc, D1 = _equilibrated_gramian(A, B, R, tau, sc0=sc0)
    w, V = np.linalg.eigh(_sym(D1))
    F = V * np.sqrt(np.maximum(w, 0.0))[None, :]
    if sc is None:
        return F, np.ones(F.shape[0])
    return sc[:, None] * F, sc


#: Rescalings of the state by the square root of the gramian's diagonal in :func:`gramian_factor`.
_EQUILIBRATION_STEPS = 6
#: Spread of the gramian's diagonal below which :func:`gramian_factor` factors it directly.
_WELL_SCALED = 1e3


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


#: Largest state dimension for which the Riccati route (3 n^2 CVODES states) is still tried.
MAX_RICCATI_N = 12


def outer_cost_matrices(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, t0: float) -> OuterCost:
    """``Xi1, Xi2, Xi3`` of (4.31): closed form (:func:`outer_cost_matrices_closed_form`) when it is
    well conditioned, else the algebraic-Riccati route (:func:`outer_cost_matrices_are`), else (small ``n``
    only) the Riccati route (4.33) through a stiff CasADi/CVODES integrator
    (:func:`twostage.linear.riccati.riccati_outer_cost_matrices`).

    The Hamiltonian exponential overflows or becomes ill-conditioned when ``|Ham| t0`` is large (long
    horizons, a huge ``Q`` or a tiny ``R``) or when the gramians are ill-conditioned (large ``n``, chains of
    integrators); the algebraic-Riccati route stays well posed there.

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

    Raises
    ------
    SolverError
        No route gives finite, positive definite matrices (one line naming the cause).
    """
    oc = outer_cost_matrices_closed_form(A, B, Q, R, t0)
    if oc is not None:
        return oc
    oc = outer_cost_matrices_are(A, B, Q, R, t0)
    if isinstance(oc, OuterCost):
        return oc
    if A.shape[0] > MAX_RICCATI_N:
        raise SolverError(f"the outer-stage cost matrices (4.31) over t0 = {t0:g} are beyond double precision: {oc}")
    return riccati_outer_cost_matrices(A, B, Q, R, t0)


def closed_loop_gramian_factor(Acl: np.ndarray, B: np.ndarray, R: np.ndarray, t0: float,
                               Phi: np.ndarray) -> np.ndarray:
    """A factor ``L`` (``Gamma = L L^T``) of the gramian of a stable ``(Acl, B, R)`` over ``t0``, ``Phi = expm(Acl t0)``.

    For moderate ``|Acl| t0`` :func:`gramian_factor` (Van Loan, equilibrated); for stiff ones (``|Acl| t0 > 30``,
    where that exponential overflows) ``Gamma = Gamma_inf - Phi Gamma_inf Phi^T`` with the Lyapunov solution
    ``Gamma_inf`` computed in equilibrated coordinates: a Bartels-Stewart solution is accurate relative to the
    largest entry only, and the entries of a stiff closed loop's gramian span many orders (e.g. 5e-13 and 5e-7 for
    the double integrator with ``Q = 1e12``: the small one was 2e-5 off without the rescaling).

    Raises
    ------
    numpy.linalg.LinAlgError
        ``Gamma`` is not numerically positive definite.
    """
    if np.linalg.norm(Acl, 2) * t0 <= 30.0:
        return gramian_factor(Acl, B, R, t0)
    n = Acl.shape[0]
    G = B @ np.linalg.solve(R, B.T)
    sc = np.ones(n)
    Gi = _sym(sla.solve_continuous_lyapunov(Acl, -G))
    for _ in range(_EQUILIBRATION_STEPS):
        d = np.diag(Gi)
        if np.all(np.abs(d - 1.0) < 0.5) or not np.all(np.isfinite(d)):
            break
        sc = sc * np.sqrt(np.maximum(np.abs(d), np.finfo(float).tiny / np.finfo(float).eps))
        Gi = _sym(sla.solve_continuous_lyapunov(Acl * (1.0 / sc)[:, None] * sc[None, :], -G / np.outer(sc, sc)))
    Phib = Phi * (1.0 / sc)[:, None] * sc[None, :]
    Gam = _sym(Gi - Phib @ Gi @ Phib.T)
    d = np.sqrt(np.abs(np.diag(Gam)))
    d[d == 0] = 1.0
    return (sc * d)[:, None] * np.linalg.cholesky(Gam / np.outer(d, d))


def outer_cost_matrices_are(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                            t0: float) -> OuterCost | str:
    """``Xi1, Xi2, Xi3`` of (4.31) through the stabilising solution ``X`` of the algebraic Riccati equation.

    With ``A^T X + X A - X G X + Q = 0`` and ``u = -R^-1 B^T X x + v``,
    ``|u|_R^2 + |x|_Q^2 = |v|_R^2 - d/dt (x^T X x)`` along ``x' = Acl x + B v``, ``Acl = A - G X``; so the
    cost from ``x0`` to ``r`` in ``t0`` is ``1/2 (x0^T X x0 - r^T X r) + 1/2 |Phi x0 - r|^2_{Gamma^-1}`` with
    ``Phi = expm(Acl t0)`` and ``Gamma`` the gramian of ``(Acl, B, R)`` over ``t0``, factored by
    :func:`gramian_factor` (equilibrated) when ``|Acl| t0`` is moderate, else ``Gamma = Gamma_inf -
    Phi Gamma_inf Phi^T`` (Lyapunov).  Every step is well conditioned at any ``n``, for long horizons and
    for large ``|Q| / |R|`` (a stiff ``Acl`` only makes ``Phi`` small).  Hence::

        Xi1 = 1/2 (X + Phi^T Gamma^-1 Phi),  Xi2 = -1/2 Phi^T Gamma^-1,  Xi3 = 1/2 (Gamma^-1 - X).

    Parameters
    ----------
    A, B, Q, R : the outer-stage data; t0 : float > 0.

    Returns
    -------
    OuterCost or str
        The matrices, or one line naming why they cannot be had: the ARE has no stabilising solution (e.g.
        ``Q`` not detectable), or the gramian ``Gamma`` is beyond double precision.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    no_are = "the algebraic Riccati equation (Q, R) has no stabilising solution and the Hamiltonian exponential is " \
             "ill-conditioned: check the scale of Q, R and t0"
    try:
        with np.errstate(all="ignore"):
            X = _sym(sla.solve_continuous_are(A, B, Q, R))
    except (np.linalg.LinAlgError, ValueError):
        return no_are
    if not np.all(np.isfinite(X)):
        return no_are
    G = B @ np.linalg.solve(R, B.T)
    Acl = A - G @ X
    if np.max(np.linalg.eigvals(Acl).real) >= 0:
        return no_are
    try:
        with np.errstate(all="ignore"):
            Phi = sla.expm(Acl * t0)
            L = closed_loop_gramian_factor(Acl, B, R, t0, Phi)
    except (np.linalg.LinAlgError, ValueError):
        return (f"the gramian of (A, B) over t0 = {t0:g} has a condition number beyond 1e16 (some directions of the "
                "state cost over 1e16 times more than others to reach): the model (A, B) or t0 is beyond double "
                "precision")
    if not (np.all(np.isfinite(L)) and np.all(np.isfinite(Phi))):
        return "the exponential of the closed loop overflows: check the scale of A and t0"
    Y = sla.solve_triangular(L, Phi, lower=True)          # L^-1 Phi
    Z = sla.solve_triangular(L, np.eye(A.shape[0]), lower=True)
    Xi1 = _sym(0.5 * (X + Y.T @ Y))
    Xi2 = -0.5 * Y.T @ Z
    Xi3 = _sym(0.5 * (Z.T @ Z - X))
    if not all(np.all(np.isfinite(M)) for M in (Xi1, Xi2, Xi3)):
        return "the cost matrices overflow: check the scale of Q, R and t0"
    return OuterCost(Xi1, Xi2, Xi3, float(t0))


def free_end_matrices(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, t0: float,
                      outer: OuterCost | None = None) -> FreeEndCost:
    """The free-end form of the outer stage (:class:`~twostage.linear.outer_cost.FreeEndCost`) without
    inverting the ill-conditioned ``Xi3``.

    With the stabilising ARE solution ``X``, ``Acl = A - G X``, ``Phi = expm(Acl t0)`` and the closed-loop
    gramian ``Gamma = L L^T`` (the route of :func:`outer_cost_matrices_are`), ``2 Xi3 = Gamma^-1 - X``, so::

        (2 Xi3)^-1 = L (I - L^T X L)^-1 L^T,    m0 = (I - Gamma X)^-1 Phi x0,    Fm = 1/2 (X - N^T X Phi)

    (``N = (I - Gamma X)^-1 Phi``; the last from ``Omin = min_r`` of the ARE form of the cost).  ``I - L^T X L``
    has its eigenvalues in ``(0, 1]`` (``Gamma^-1 > X >= 0``) and is well conditioned where ``Xi3`` is not
    (e.g. eigenvalues 0.32 .. 1 against ``cond Xi3 = 5e10`` for the 40-state vehicle of the tests).  When the
    ARE has no stabilising solution, ``Xi3`` of ``outer`` is inverted after a diagonal equilibration.

    Parameters
    ----------
    A, B, Q, R : the outer-stage data; t0 : float > 0; outer : the :class:`OuterCost` (for the fallback).

    Returns
    -------
    FreeEndCost

    Raises
    ------
    SolverError
        Neither route applies (one line).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n = A.shape[0]
    try:
        with np.errstate(all="ignore"):
            X = _sym(sla.solve_continuous_are(A, B, Q, R))
            G = B @ np.linalg.solve(R, B.T)
            Acl = A - G @ X
            if not (np.all(np.isfinite(X)) and np.max(np.linalg.eigvals(Acl).real) < 0):
                raise ValueError("no stabilising solution")
            Phi = sla.expm(Acl * t0)
            L = closed_loop_gramian_factor(Acl, B, R, t0, Phi)
            U = np.linalg.cholesky(_sym(np.eye(n) - L.T @ X @ L))
            F = sla.solve_triangular(U, L.T, lower=True).T          # L U^-T
            N = np.linalg.solve(np.eye(n) - L @ (L.T @ X), Phi)
            Fm = _sym(0.5 * (X - N.T @ X @ Phi))
        if all(np.all(np.isfinite(M)) for M in (F, N, Fm)):
            return FreeEndCost(F, N, Fm, "are")
    except (np.linalg.LinAlgError, ValueError):
        pass
    if outer is None:
        outer = outer_cost_matrices(A, B, Q, R, t0)
    X3 = _sym(outer.Xi3)
    d = np.sqrt(np.abs(np.diag(X3)))
    d[d == 0] = 1.0
    try:
        Lx = np.linalg.cholesky(2.0 * X3 / np.outer(d, d))
    except np.linalg.LinAlgError:
        raise SolverError(f"the outer-stage cost matrix Xi3 (4.31) over t0 = {t0:g} is not positive definite in "
                          "double precision: check the scale of Q, R and t0") from None
    F = sla.solve_triangular(Lx, np.diag(1.0 / d), lower=True).T  # D^-1 Lx^-T
    N = -2.0 * F @ (F.T @ outer.Xi2.T)
    Fm = _sym(outer.Xi1 + outer.Xi2 @ N)
    return FreeEndCost(F, N, Fm, "inverse")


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

    Closed form for each time when it is well conditioned, else the algebraic-Riccati route
    (:func:`outer_cost_matrices_are`), else (small ``n`` only) one Riccati integration (4.33) that outputs
    them all.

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
    are = [oc if oc is not None else outer_cost_matrices_are(A, B, Q, R, t0 - t) for oc, t in zip(out, times)]
    if all(isinstance(oc, OuterCost) for oc in are):
        return are
    if A.shape[0] > MAX_RICCATI_N:
        bad = next(oc for oc in are if not isinstance(oc, OuterCost))
        raise SolverError(f"the outer-stage cost-to-go matrices are beyond double precision: {bad}")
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
