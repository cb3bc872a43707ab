"""Data of the nonconvex QCQP with two quadratic constraints (QP0), its tolerances and its Lagrange dual.

(QP0)::

    minimize    q0(z) = z^T Q0 z + 2 b0^T z
    subject to  qi(z) = z^T Qi z + 2 bi^T z + ci <= 0,   i = 1, 2.

Numerical conventions
---------------------
:func:`~twostage.qc2qp.solve_qc2qp` builds this data in the normal frame of :mod:`twostage.qc2qp.frame`
(unit-size functions, the feasible set in the unit ball), where the tolerances below are scale free; the
homogenised matrices (3.1) are normalised to unit Frobenius norm (``M~i = M(qi) / ||M(qi)||_F``).  The
verdict is the verifier's (:mod:`twostage.qc2qp.verify`); these tolerances steer the solver and the recovery:

* ``rank_tol`` -- an eigenvalue of X^ (resp. Z^) counts as non-zero when it is
  larger than ``rank_tol`` times the largest eigenvalue (for Z^ at least
  ``rank_tol`` in absolute normalised units, so ``Z^ = 0`` has rank 0).
* ``mult_tol`` -- a normalised multiplier ``y~i`` is "non-zero" when > mult_tol.
* ``sign_tol`` -- a value ``M~i . x x^T`` (for a piece ``x`` of a rank-one
  decomposition of X^) counts as non-zero when its modulus exceeds
  ``sign_tol * trace(X^)``; same for the cross term ``M~1 . x1 x2^T``.
* ``feas_tol`` -- the verifier's feasibility tolerance: ``qi(z) <= feas_tol * m_i(z)``, ``m_i(z)`` the size of
  the terms of ``qi(z)``; also the polishing steps' target.
* ``gap_tol`` -- the verifier's ``eps``: certified when ``q0(z) - l <= gap_tol (1 + |q0(z)|)`` for a proven
  lower bound ``l``.
* ``psd_tol`` -- the dual slack must satisfy ``lambda_min(Z~) >= -psd_tol * max(1, lambda_max(Z~))``
  and the multipliers ``y~i >= -psd_tol`` (they are then clipped at 0), otherwise
  :class:`SolverError`.
"""
from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np

from twostage.values import matrix, symmetric, vector
from twostage.errors import ConfigError, SolverError

__all__ = ["DEFAULT_TOLERANCES", "QC2QPData", "homogenize", "dual_function"]

#: Default tolerances per SDP solver (see the module docstring).
DEFAULT_TOLERANCES: dict[str, dict[str, float]] = {
    "CLARABEL": dict(rank_tol=1e-6, mult_tol=1e-7, sign_tol=1e-6, feas_tol=1e-8, gap_tol=1e-7, psd_tol=1e-6),
    "SCS": dict(rank_tol=1e-4, mult_tol=1e-5, sign_tol=1e-4, feas_tol=1e-8, gap_tol=1e-4, psd_tol=1e-4),
}

_SOLVER_OPTIONS: dict[str, dict[str, Any]] = {
    "CLARABEL": dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, tol_ktratio=1e-8),
    "SCS": dict(eps_abs=1e-9, eps_rel=1e-9, max_iters=200000),
}

#: One lock for the caches of compiled problems (cvxpy, CasADi) of this package.
_LOCK = threading.Lock()


def homogenize(Q: np.ndarray, b: np.ndarray, c: float = 0.0) -> np.ndarray:
    """Homogenised matrix ``M(q) = [[c, b^T], [b, Q]]`` of (3.1), shape (n+1, n+1).

    Parameters
    ----------
    Q : (n, n) array; b : (n,) array; c : float.

    Returns
    -------
    (n + 1, n + 1) symmetric array
    """
    Q = np.asarray(Q, dtype=float)
    b = np.asarray(b, dtype=float).reshape(-1)
    n = b.size
    M = np.empty((n + 1, n + 1))
    M[0, 0] = c
    M[0, 1:] = b
    M[1:, 0] = b
    M[1:, 1:] = Q
    return 0.5 * (M + M.T)


def _quad(M: np.ndarray, x: np.ndarray) -> float:
    return float(x @ M @ x)


def _eig_desc(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w, U = np.linalg.eigh(0.5 * (A + A.T))
    return w[::-1], U[:, ::-1]


def _num_rank(w_desc: np.ndarray, rel: float, floor: float = 0.0) -> int:
    top = max(float(w_desc[0]), 0.0) if w_desc.size else 0.0
    thr = max(rel * top, floor)
    return int(np.sum(w_desc > thr)) if top > floor else 0


def _scalar(value, name: str) -> float:
    try:
        v = float(np.asarray(value, dtype=float).reshape(()))
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: must be a finite scalar") from None
    if not math.isfinite(v):
        raise ConfigError(f"{name}: must be a finite scalar")
    return v


def _check_solver(solver: str) -> str:
    if not isinstance(solver, str) or solver.upper() not in DEFAULT_TOLERANCES:
        raise ConfigError(f"solver: must be one of {sorted(DEFAULT_TOLERANCES)}, got {solver!r}")
    return solver.upper()


def _dual(con) -> float:
    v = con.dual_value
    if v is None:
        raise SolverError("SDP relaxation (SP): solver returned no dual solution")
    return float(np.asarray(v, dtype=float).reshape(-1)[0])


class QC2QPData:
    """The data of (QP0): ``Q``, ``b``, ``c`` per function (``c[0] = 0``), the homogenised matrices (3.1)
    ``M`` and their normalised copies ``Mn = M / sig`` (unit Frobenius norm).  ``q``, ``grad``, ``feasible``
    evaluate the functions; ``polish`` and ``kkt_polish`` refine a recovered point."""

    def __init__(self, Q0, b0, Q1, b1, c1, Q2, b2, c2):
        self.Q = [Q0, Q1, Q2]
        self.b = [b0, b1, b2]
        self.c = [0.0, c1, c2]
        self.M = [homogenize(Q0, b0, 0.0), homogenize(Q1, b1, c1), homogenize(Q2, b2, c2)]
        self.sig = [float(np.linalg.norm(M)) or 1.0 for M in self.M]
        self.Mn = [M / s for M, s in zip(self.M, self.sig)]
        self.n = b0.size

    def q(self, i: int, z: np.ndarray) -> float:
        """``qi(z)`` (``i = 0`` the objective)."""
        return float(z @ self.Q[i] @ z + 2 * self.b[i] @ z + self.c[i])

    def grad(self, i: int, z: np.ndarray) -> np.ndarray:
        """The gradient of ``qi`` at ``z``, (n,)."""
        return 2 * (self.Q[i] @ z + self.b[i])

    def scale(self, i: int, z: np.ndarray) -> float:
        """``||M(qi)||_F (1 + ||z||)^2``, the unit of the feasibility and gap tolerances at ``z``."""
        return self.sig[i] * (1.0 + float(np.linalg.norm(z))) ** 2

    def polish(self, z: np.ndarray, active: tuple[bool, bool], iters: int = 8) -> np.ndarray:
        """Gauss-Newton projection onto the active (or violated) constraints."""
        z = z.copy()
        for _ in range(iters):
            rows, res = [], []
            for i in (1, 2):
                qi = self.q(i, z)
                if active[i - 1] or qi > 0:
                    rows.append(self.grad(i, z) / self.sig[i])
                    res.append(qi / self.sig[i])
            if not rows:
                break
            r = np.asarray(res)
            if np.max(np.abs(r)) <= 1e-15 * (1 + float(z @ z)):
                break
            J = np.asarray(rows)
            dz = -np.linalg.lstsq(J, r, rcond=None)[0]
            if not np.all(np.isfinite(dz)):
                break
            z = z + dz
        return z

    def kkt_polish(self, z: np.ndarray, mult: tuple[float, float], active: tuple[bool, bool],
                   feas_tol: float, iters: int = 10) -> np.ndarray:
        """Newton's method on the KKT system of (QP0) with the active set of ``active``.

        ``grad q0 + sum_A mu_i grad qi = 0``, ``qi(z) = 0`` (i in A), started from the
        (Gauss-Newton polished) recovered point and the (SD) multipliers.  The result is
        kept only if it is feasible, has ``mu >= 0`` and does not increase q0, so the
        verification that follows stays a rigorous weak-duality check.
        """
        A = [i for i in (1, 2) if active[i - 1]]
        n = self.n
        zk = z.copy()
        mu = np.array([mult[i - 1] for i in A], dtype=float)
        for _ in range(iters):
            H = self.Q[0] + sum(mu[j] * self.Q[i] for j, i in enumerate(A))
            C = np.column_stack([self.grad(i, zk) for i in A]) if A else np.zeros((n, 0))
            F = np.concatenate([self.grad(0, zk) + C @ mu, [self.q(i, zk) for i in A]])
            if np.linalg.norm(F) <= 1e-15 * self.sig[0] * (1.0 + float(zk @ zk)):
                break
            J = np.block([[2 * H, C], [C.T, np.zeros((len(A), len(A)))]])
            step = np.linalg.lstsq(J, -F, rcond=None)[0]
            if not np.all(np.isfinite(step)):
                return z
            zk = zk + step[:n]
            mu = mu + step[n:]
        if (np.all(np.isfinite(zk)) and np.all(mu >= -1e-12 * max(1.0, float(np.max(np.abs(mu), initial=0.0))))
                and self.feasible(zk, feas_tol) and self.q(0, zk) <= self.q(0, z)
                and np.linalg.norm(zk - z) <= 1e-3 * (1.0 + np.linalg.norm(z))):
            return zk
        return z

    def feasible(self, z: np.ndarray, feas_tol: float) -> bool:
        """Both constraints hold within ``feas_tol`` (relative to :meth:`scale`)."""
        return all(self.q(i, z) <= feas_tol * self.scale(i, z) for i in (1, 2))


def _validate_qc2qp(Q0, b0, Q1, b1, c1, Q2, b2, c2):
    Q0 = symmetric(matrix(Q0, "Q0"), "Q0")
    n = Q0.shape[0]
    if n < 1:
        raise ConfigError("Q0: must be at least 1x1")
    b0 = vector(np.asarray(b0, dtype=float).reshape(-1) if np.ndim(b0) == 2 and 1 in np.shape(b0) else b0, "b0", n)
    Q1 = symmetric(matrix(Q1, "Q1", (n, n)), "Q1")
    Q2 = symmetric(matrix(Q2, "Q2", (n, n)), "Q2")
    b1 = vector(np.asarray(b1, dtype=float).reshape(-1) if np.ndim(b1) == 2 and 1 in np.shape(b1) else b1, "b1", n)
    b2 = vector(np.asarray(b2, dtype=float).reshape(-1) if np.ndim(b2) == 2 and 1 in np.shape(b2) else b2, "b2", n)
    c1 = _scalar(c1, "c1")
    c2 = _scalar(c2, "c2")
    return Q0, b0, Q1, b1, c1, Q2, b2, c2


def dual_function(data: QC2QPData, mult: tuple[float, float]) -> float:
    """``g(y1, y2) = min_z q0(z) + y1 q1(z) + y2 q2(z)``, the Lagrange dual function of (QP0).

    Evaluated in closed form: with ``Q(y) = Q0 + y1 Q1 + y2 Q2`` and ``b(y) = b0 + y1 b1 + y2 b2``,
    ``g = y1 c1 + y2 c2 - b(y)^T Q(y)^+ b(y)`` when ``Q(y)`` is PSD and ``b(y)`` lies in its range
    (Schur complement of (3.4)); ``-inf`` otherwise. For ``y >= 0`` it is a lower bound on (QP0) by weak
    duality whatever produced ``y``; it is reported (``dual_function_bound``), while the certificate itself
    is :func:`twostage.qc2qp.verify.verify_certificate`'s. The PSD and range tests are relative (1e-9, 1e-7).

    Parameters
    ----------
    data : QC2QPData, the problem.
    mult : ``(y1, y2)``, clipped at 0.

    Returns
    -------
    float
        ``g(y1, y2)``, or ``-inf`` where the Lagrangian is unbounded below.
    """
    y1, y2 = max(float(mult[0]), 0.0), max(float(mult[1]), 0.0)
    Q = data.Q[0] + y1 * data.Q[1] + y2 * data.Q[2]
    b = data.b[0] + y1 * data.b[1] + y2 * data.b[2]
    w, U = np.linalg.eigh(0.5 * (Q + Q.T))
    # thresholds relative to the size of the terms that make up Q(y) and b(y) (no absolute 1)
    scale = (np.linalg.norm(data.Q[0], 2) + y1 * np.linalg.norm(data.Q[1], 2) + y2 * np.linalg.norm(data.Q[2], 2)
             ) or 1e-300
    bscale = (np.linalg.norm(data.b[0]) + y1 * np.linalg.norm(data.b[1]) + y2 * np.linalg.norm(data.b[2])) or 1e-300
    if w[0] < -1e-9 * scale:
        return -np.inf
    bt = U.T @ b
    small = w <= 1e-9 * scale
    if np.any(np.abs(bt[small]) > 1e-7 * bscale):
        return -np.inf  # b(y) not in the range of Q(y): the Lagrangian is unbounded below
    val = y1 * data.c[1] + y2 * data.c[2] - float(np.sum(bt[~small] ** 2 / w[~small]))
    return float(val)
