"""The certificate verifier of (QP0): separate from every solver, and short enough to read in one sitting.

(QP0) is ``min q0(z)`` s.t. ``qi(z) = z^T Qi z + 2 bi^T z + ci <= 0`` (i = 1, 2).  A certificate is a point
``z`` and multipliers ``y1, y2 >= 0``.  It proves global optimality within ``eps`` because, for a lower bound
``l`` with

    A(l) = M(q0) + y1 M(q1) + y2 M(q2) - l E00  positive semidefinite      (M(q) of (3.1), E00 = e0 e0^T),

every feasible ``x`` has ``q0(x) >= q0(x) + y1 q1(x) + y2 q2(x) = [1; x]^T A(l) [1; x] + l >= l`` (weak duality,
no solver involved).  :func:`verify_certificate` accepts when

1. ``z`` and the multipliers are finite and ``y >= 0``;
2. ``z`` is feasible: ``qi(z) <= feas_tol * m_i(z)``, with ``m_i(z) = |z|^T |Qi| |z| + 2 |bi|^T |z| + |ci|``
   the size of the terms that make up ``qi(z)`` (a tolerance relative to the data, not to an absolute 1);
3. ``A(l)`` is positive definite, shown by a floating-point Cholesky factorisation of ``A(l) - delta I``
   (Rump, "Verification of positive definiteness", BIT 46, 2006: if that factorisation runs to completion then
   ``A(l)`` is positive definite), with ``delta`` twice Rump's bound ``gamma_{N+1} / (1 - gamma_{N+1}) trace(A)``
   plus a bound on the rounding of forming ``A(l)`` from the data (``gamma_k = k u / (1 - k u)``, ``u = 2^-53``);
4. the gap ``q0(z) + err - l <= eps (1 + |q0(z)|)`` (``err`` bounds the rounding of evaluating ``q0(z)``);
5. where the feasible set is not known to be bounded (no ellipsoid contains it), ``||z|| <= max_norm``: a
   huge ``z`` signals an infimum that is not attained, never a certified minimiser.

Multipliers that make ``A(l)`` only *semi*definite (the hard case: ``Q0 + y1 Q1 + y2 Q2`` singular) cannot pass
3. with a margin; they are lifted by ``eta = eps (1 + |q0(z)|) / 8`` along a constraint, which costs at most
that much of the bound.  The tolerances are meant for data in the normal frame of :mod:`twostage.qc2qp.frame`
(unit-size data, the feasible set in the unit ball), where they are scale free; the verifier is still sound in
any frame (only less likely to accept).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from scipy.linalg.lapack import dpotrf

__all__ = ["Certificate", "VERIFY_TOLERANCES", "verify_certificate", "psd_with_margin", "term_size",
           "lagrangian_bound_holds"]

#: Default tolerances of :func:`verify_certificate` (relative: see the module docstring).
VERIFY_TOLERANCES: dict[str, float] = {"eps": 1e-7, "feas_tol": 1e-9, "max_norm": 1e4}

_U = 2.0 ** -53


def _gamma(k: int) -> float:
    return k * _U / (1.0 - k * _U)


def _homogenise(Q: np.ndarray, b: np.ndarray, c: float) -> np.ndarray:
    n = b.size
    M = np.empty((n + 1, n + 1))
    M[0, 0], M[0, 1:], M[1:, 0], M[1:, 1:] = c, b, b, Q
    return M


def psd_with_margin(terms: Sequence[tuple[float, np.ndarray]]) -> bool:
    """True only if ``sum_k w_k P_k`` (exact arithmetic) is positive definite: Rump's test (module docstring).

    ``terms`` are ``(w_k, P_k)`` with symmetric ``P_k`` of one size ``N``.
    """
    A = sum(w * P for w, P in terms)
    absA = sum(abs(w) * np.abs(P) for w, P in terms)
    N = A.shape[0]
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(absA))):
        return False
    forming = _gamma(len(terms) + 1) * float(np.linalg.norm(absA))  # |A_exact - A| <= gamma |w| |P| entrywise
    g = _gamma(N + 1)
    delta = 2.0 * g / (1.0 - g) * float(np.sum(np.abs(np.diag(A)))) + forming + 1e-300
    _, info = dpotrf(A - delta * np.eye(N), lower=1, clean=0, overwrite_a=1)
    return info == 0


def term_size(Q: np.ndarray, b: np.ndarray, c: float, z: np.ndarray) -> float:
    """``|z|^T |Q| |z| + 2 |b|^T |z| + |c|``: the size of the terms of ``q(z)``, the unit of its rounding error
    (and of every tolerance on it: it scales with the data, so no absolute threshold is involved)."""
    az = np.abs(np.asarray(z, dtype=float))
    return float(az @ np.abs(Q) @ az + 2.0 * np.abs(b) @ az + abs(c))


def lagrangian_bound_holds(terms: Sequence[tuple[float, np.ndarray, np.ndarray, float]], bound: float) -> bool:
    """True only if ``sum_k w_k q_k(z) >= bound`` for every ``z`` (exact arithmetic), where ``terms`` are
    ``(w_k, Q_k, b_k, c_k)``: the homogenised Lagrangian minus ``bound E00`` passes :func:`psd_with_margin`."""
    Ms = [(w, _homogenise(np.asarray(Q, float), np.asarray(b, float).reshape(-1), float(c))) for w, Q, b, c in terms]
    E00 = np.zeros_like(Ms[0][1])
    E00[0, 0] = 1.0
    return psd_with_margin(Ms + [(-float(bound), E00)])


@dataclass(frozen=True)
class Certificate:
    """What :func:`verify_certificate` found.  ``certified`` is the verdict; ``reason`` says why not."""

    certified: bool
    reason: str
    value: float
    lower_bound: float
    gap: float
    residuals: tuple[float, float]
    multipliers: tuple[float, float]
    tolerances: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able copy."""
        return {"certified": self.certified, "reason": self.reason, "value": self.value,
                "lower_bound": self.lower_bound, "gap": self.gap, "residuals": list(self.residuals),
                "multipliers": list(self.multipliers), "tolerances": dict(self.tolerances)}


def verify_certificate(Q: Sequence[np.ndarray], b: Sequence[np.ndarray], c: Sequence[float], z,
                       multipliers: Sequence[Sequence[float]], *, bounded: bool = True,
                       eps: float | None = None, feas_tol: float | None = None,
                       max_norm: float | None = None) -> Certificate:
    """Check a claimed global minimiser ``z`` of (QP0) with candidate multiplier pairs (module docstring).

    Parameters
    ----------
    Q, b, c : the three functions ``q0, q1, q2`` (``c[0]`` is the objective's constant, usually 0).
    z : (n,) the claimed minimiser.
    multipliers : candidate pairs ``(y1, y2)``; the first that proves the bound is used.
    bounded : whether the feasible set is known to lie in a ball (the normal frame knows); if not, a point
        with ``||z|| > max_norm`` is not certified.
    eps, feas_tol, max_norm : tolerances, default :data:`VERIFY_TOLERANCES`.

    Returns
    -------
    Certificate
    """
    tol = dict(VERIFY_TOLERANCES)
    tol.update({k: float(v) for k, v in (("eps", eps), ("feas_tol", feas_tol), ("max_norm", max_norm))
                if v is not None})
    Q = [np.asarray(M, dtype=float) for M in Q]
    b = [np.asarray(v, dtype=float).reshape(-1) for v in b]
    c = [float(v) for v in c]
    z = np.asarray(z, dtype=float).reshape(-1)
    nan = math.nan

    def fail(reason, value=nan, res=(nan, nan), mult=(nan, nan)):
        return Certificate(False, reason, value, -math.inf, math.inf, res, mult, tol)

    if z.size != b[0].size or not np.all(np.isfinite(z)):
        return fail("the point is not a finite vector of the problem's size")
    az = np.abs(z)
    q = [float(z @ Q[i] @ z + 2.0 * b[i] @ z + c[i]) for i in range(3)]
    m = [float(az @ np.abs(Q[i]) @ az + 2.0 * np.abs(b[i]) @ az + abs(c[i])) for i in range(3)]
    err = [_gamma(2 * z.size + 3) * mi for mi in m]  # rounding of evaluating q_i(z)
    res = (q[1], q[2])
    if not all(math.isfinite(v) for v in q):
        return fail("the functions overflow at the point", res=res)
    for i in (1, 2):
        if q[i] > tol["feas_tol"] * m[i] + err[i]:
            return fail(f"infeasible: q{i}(z) = {q[i]:.3g} (terms of size {m[i]:.3g})", q[0], res)
    if not bounded and float(np.linalg.norm(z)) > tol["max_norm"]:
        return fail(f"|z| = {np.linalg.norm(z):.3g} in a feasible set not known to be bounded: the infimum may "
                    "not be attained", q[0], res)
    allowed = tol["eps"] * (1.0 + abs(q[0]))
    top = q[0] + err[0]  # the exact q0(z) is at most this
    Ms = [_homogenise(Q[i], b[i], c[i]) for i in range(3)]
    E00 = np.zeros_like(Ms[0])
    E00[0, 0] = 1.0
    eta = allowed / 8.0
    tried = []
    for pair in multipliers:
        y = [float(pair[0]), float(pair[1])]
        if not all(math.isfinite(v) for v in y) or min(y) < 0:
            continue
        for lift in ((0.0, 0.0), (eta, 0.0), (0.0, eta)):
            yy = (y[0] + lift[0], y[1] + lift[1])
            tried.append(yy)

            def proves(bound):
                return psd_with_margin([(1.0, Ms[0]), (yy[0], Ms[1]), (yy[1], Ms[2]), (-bound, E00)])

            lo = top - allowed
            if not proves(lo):
                continue
            hi = top  # tighten the reported bound (any l that passes is valid)
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                if hi - lo <= 1e-3 * allowed:
                    break
                if proves(mid):
                    lo = mid
                else:
                    hi = mid
            return Certificate(True, "", q[0], lo, max(top - lo, 0.0), res, yy, tol)
    if not tried:
        return fail("no finite nonnegative multipliers", q[0], res)
    return Certificate(False, f"no multipliers prove a lower bound within {tol['eps']:.0e} (1 + |value|) of the "
                       "value", q[0], -math.inf, math.inf, res, tried[0], tol)
