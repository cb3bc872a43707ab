"""(SD) of a QC2QP by a primal-dual barrier method on its three variables: the large-n path of Chapter 3.

(SD) is ``max y0`` s.t. ``Z(y) = M0 - y0 E00 + y1 M1 + y2 M2 >= 0`` (PSD), ``y1, y2 >= 0``: three unknowns and
one linear matrix inequality of size ``N = n + 1``.  A general conic solver sees the ``N (N + 1) / 2`` entries
of the primal matrix (measured: Clarabel through cvxpy, n = 100, 96 s and 1.5 GB); here each Newton step of the
barrier ``-y0 / mu - log det Z(y) - log y1 - log y2`` costs one Cholesky factorisation and four triangular
solves, ``O(N^3)`` time and ``O(N^2)`` memory.  On the central path ``X = mu Z^-1`` is feasible for (SP) with
``X00 = 1`` and duality gap ``(N + 2) mu``, so the pair ``(X, Z)`` is handed to the same rank-one recovery and the
same verifier (:mod:`twostage.qc2qp.verify`) as the conic solver's: nothing here is trusted.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import cho_solve, solve_triangular
from scipy.linalg.lapack import dpotrf

from twostage.errors import ConfigError, SolverError

__all__ = ["SDP_BARRIER_MIN_N", "MAX_QC2QP_N", "check_work", "solve_sd_barrier", "solve_sd_large"]

#: (SP) goes to this barrier method above this n (cvxpy + Clarabel below, where it is fast).
SDP_BARRIER_MIN_N = 12
#: The largest n whose (SD) fits the work estimate of :func:`check_work` (about 10 N^2 doubles of memory and
#: 100 Newton steps of ~5 N^3 flops: n = 3000 is ~1 GB and tens of minutes on a laptop core).
MAX_QC2QP_N = 3000


def check_work(n: int) -> None:
    """Refuse, in one line, a QC2QP larger than the work estimate allows (before any allocation)."""
    if n > MAX_QC2QP_N:
        N = n + 1
        raise ConfigError(f"Q0: n = {n} is larger than the QC2QP limit {MAX_QC2QP_N} (estimate: "
                          f"{10 * N * N * 8 / 1e9:.1f} GB and {100 * 5 * N ** 3 / 1e10 / 60:.0f} min of (SD) work)")


def _chol(Z: np.ndarray):
    C, info = dpotrf(Z, lower=1, clean=1, overwrite_a=0)
    return C if info == 0 else None


def _start(M0, M1, M2):
    """A strictly feasible ``y``: ``y1, y2`` large enough that the lower-right block of Z is positive definite,
    ``y0`` below the Schur complement of its corner."""
    for t in (0.5, 0.9, 0.1, 0.99, 0.01):
        K = 1.0
        for _ in range(60):
            y1, y2 = K * t, K * (1.0 - t)
            B = M0[1:, 1:] + y1 * M1[1:, 1:] + y2 * M2[1:, 1:]
            C = _chol(B)
            if C is not None:
                g = M0[0, 1:] + y1 * M1[0, 1:] + y2 * M2[0, 1:]
                s = solve_triangular(C, g, lower=True)
                corner = M0[0, 0] + y1 * M1[0, 0] + y2 * M2[0, 0] - float(s @ s)
                return np.array([corner - 1.0 - abs(corner), y1, y2])
            K *= 2.0
    return None


def solve_sd_large(M0: np.ndarray, M1: np.ndarray, M2: np.ndarray):
    """(SD) for large n: the dual Newton path when it ends at a rank-one pair, else the barrier method.

    Returns the tuple of :func:`solve_sd_barrier`, its status ``"optimal/dual_newton"`` or ``"optimal/barrier"``.
    """
    out = _dual_newton(M0, M1, M2)
    if out is not None:
        y, x = out
        N = M0.shape[0]
        E = np.zeros((N, N))
        E[0, 0] = 1.0
        Z = M0 - y[0] * E + y[1] * M1 + y[2] * M2
        X = np.outer(x, x)
        return X, (float(y[0]), float(y[1]), float(y[2])), "optimal/dual_newton", float(x @ M0 @ x), 0.5 * (Z + Z.T)
    X, y, status, value, Z = solve_sd_barrier(M0, M1, M2)
    return X, y, status + "/barrier", value, Z


def _dual_newton(M0, M1, M2, max_iter: int = 80):
    """Maximise the Lagrange dual ``g(y1, y2) = min_z q0 + y1 q1 + y2 q2`` (y >= 0) by Newton's method where
    ``Q(y) = Q0 + y1 Q1 + y2 Q2`` is positive definite (one Cholesky factorisation per step).

    Returns ``((y0, y1, y2), x)`` with ``y0 = g(y)`` and ``x = [1; z(y)]``, ``z(y) = -Q(y)^-1 b(y)``, when
    ``z(y)`` is feasible and complementary (then ``x x^T`` solves (SP), rank one); None otherwise (the hard
    case, where ``Q(y)`` becomes singular at the optimum, or no convergence).
    """
    Q = [M[1:, 1:] for M in (M0, M1, M2)]
    b = [M[0, 1:] for M in (M0, M1, M2)]
    c = [M[0, 0] for M in (M0, M1, M2)]
    y0 = _start(M0, M1, M2)
    if y0 is None:
        return None
    y = np.array(y0[1:])

    def evaluate(y):
        C = _chol(Q[0] + y[0] * Q[1] + y[1] * Q[2])
        if C is None:
            return None
        bb = b[0] + y[0] * b[1] + y[1] * b[2]
        z = -cho_solve((C, True), bb)
        g = float(bb @ z) + y[0] * c[1] + y[1] * c[2] + c[0]
        a = [Q[i] @ z + b[i] for i in (1, 2)]
        q = np.array([float(z @ a[k] + b[k + 1] @ z) + c[k + 1] for k in (0, 1)])
        Am = np.column_stack(a)
        S = Am.T @ cho_solve((C, True), Am)
        return z, g, q, -2.0 * S

    cur = evaluate(y)
    if cur is None:
        return None
    for _ in range(max_iter):
        z, g, grad, hess = cur
        free = [k for k in (0, 1) if y[k] > 0 or grad[k] > 0]
        if not free:
            break
        step = np.zeros(2)
        try:
            step[free] = np.linalg.solve(hess[np.ix_(free, free)], -grad[free])
        except np.linalg.LinAlgError:
            step[free] = grad[free]
        if step @ grad <= 0:
            step = np.zeros(2)
            step[free] = grad[free]
        t, nxt = 1.0, None
        for _ in range(60):
            trial = np.maximum(y + t * step, 0.0)
            nxt = evaluate(trial)
            if nxt is not None and nxt[1] >= g - 1e-15 * (1.0 + abs(g)):
                break
            nxt = None
            t *= 0.5
        if nxt is None:
            break
        y, cur = trial, nxt
        z, g, grad, _ = cur
        pg = np.array([grad[k] if y[k] > 0 else max(grad[k], 0.0) for k in (0, 1)])
        if np.max(np.abs(pg)) <= 1e-13 and t == 1.0:
            break
    z, g, q, _ = cur
    scale = 1.0 + float(z @ z)
    if np.max(q) > 1e-9 * scale or np.max(np.abs(y * q)) > 1e-9 * scale:
        return None
    return (g, float(y[0]), float(y[1])), np.concatenate([[1.0], z])


def solve_sd_barrier(M0: np.ndarray, M1: np.ndarray, M2: np.ndarray, *, gap_tol: float = 1e-9,
                     max_newton: int = 400):
    """Solve (SD) / (SP) for homogenised data of unit size (normal frame).

    Returns ``(X, (y0, y1, y2), status, value, Z)`` like :func:`twostage.qc2qp.relaxation._solve_sp`: ``X`` the
    (SP) matrix ``mu Z^-1``, ``value = M0 . X``, ``status`` ``"optimal"``.

    Raises
    ------
    SolverError : no strictly feasible (SD) point (the relaxation is unbounded), or the method stalled.
    """
    N = M0.shape[0]
    E = np.zeros((N, N))
    E[0, 0] = 1.0
    A = (-E, M1, M2)
    y = _start(M0, M1, M2)
    if y is None:
        raise SolverError("SDP relaxation (SP) is unbounded: no multipliers make the Lagrangian bounded below; "
                          "check the boundedness of (QP0)")

    def slack(y):
        return M0 - y[0] * E + y[1] * M1 + y[2] * M2

    def phi(y, mu, C):
        return -y[0] / mu - 2.0 * float(np.sum(np.log(np.diag(C)))) - math.log(y[1]) - math.log(y[2])

    mu = 1.0
    C = _chol(slack(y))
    steps = 0
    while True:
        for _ in range(60):  # Newton on the barrier for this mu
            steps += 1
            if steps > max_newton:
                raise SolverError("SDP relaxation (SD): the barrier method did not converge")
            W = []
            for k in (1, 2):
                T = solve_triangular(C, A[k], lower=True)
                W.append(solve_triangular(C, T.T, lower=True))
            u = solve_triangular(C, E[:, 0], lower=True)
            W0 = -np.outer(u, u)
            Ws = [W0] + W
            grad = np.array([-1.0 / mu - np.trace(W0), -np.trace(Ws[1]) - 1.0 / y[1],
                             -np.trace(Ws[2]) - 1.0 / y[2]])
            H = np.array([[float(np.sum(Ws[k] * Ws[m])) for m in range(3)] for k in range(3)])
            H[1, 1] += 1.0 / y[1] ** 2
            H[2, 2] += 1.0 / y[2] ** 2
            try:
                step = -np.linalg.solve(H, grad)
            except np.linalg.LinAlgError:
                step = -grad
            dec = float(-grad @ step)
            if dec <= 1e-10:
                break
            f0, t = phi(y, mu, C), 1.0
            for _ in range(60):
                yt = y + t * step
                if yt[1] > 0 and yt[2] > 0:
                    Ct = _chol(slack(yt))
                    if Ct is not None and phi(yt, mu, Ct) <= f0 - 0.25 * t * dec:
                        break
                t *= 0.5
            else:
                break
            y, C = yt, Ct
        if (N + 2) * mu <= gap_tol * (1.0 + abs(y[0])):
            break
        mu *= 0.1
    Zinv = cho_solve((C, True), np.eye(N))
    X = mu * 0.5 * (Zinv + Zinv.T)
    X = X / X[0, 0]  # off the exact central path X00 = 1 holds only approximately: restore it (X stays PSD and
    # the inequality rows keep their sign under a positive scaling)
    Z = slack(y)
    return X, (float(y[0]), float(y[1]), float(y[2])), "optimal", float(np.sum(M0 * X)), 0.5 * (Z + Z.T)
