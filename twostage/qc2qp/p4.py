"""Problem (P4) of Section 4.3.2 with a certificate: Algorithm 1 and a fast dual-Newton path.

(P4): minimize ``y^T M y + 2 q^T y`` s.t. ``y^T G1 y = d1^2``, ``y^T G2 y <= d2^2`` (``M`` positive
definite, ``G1, G2`` PSD).  :func:`solve_p4` first maximises the Lagrange dual directly by Newton's
method (:func:`_fast_p4`); otherwise Algorithm 1 solves the convex relaxation (P4-1) with cvxpy and, when
its first constraint is inactive, (P4-2) by :func:`twostage.qc2qp.relaxation.solve_qc2qp`.  Whatever the
path, the answer is re-verified from the point and the multipliers alone (:func:`verify_p4_certificate`).
"""
from __future__ import annotations

import math
import threading
import warnings
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.linalg.lapack import dpotrf as potrf, dpotrs as potrs

from twostage.values import matrix, positive_definite, positive_scalar, positive_semidefinite, vector
from twostage.errors import ConfigError, SolverError
from twostage.jsonio import to_jsonable as _plain
from twostage.qc2qp.problem import _LOCK, _check_solver, _dual
from twostage.qc2qp.relaxation import QC2QPResult, solve_qc2qp
from twostage.qc2qp.verify import lagrangian_bound_holds, term_size

__all__ = ["P4Result", "P4_CHECK_TOLERANCES", "solve_p4", "verify_p4_certificate"]

# (P4-1) is a plain SOCP: the solver defaults are accurate enough (the primal is
# polished with the Lagrangian minimiser of the dual point anyway)
_P41_OPTIONS: dict[str, dict[str, Any]] = {
    "CLARABEL": dict(),
    "SCS": dict(eps_abs=1e-9, eps_rel=1e-9, max_iters=200000),
}

_P4_CACHE: dict[tuple[int, str], Any] = {}


@dataclass
class P4Result:
    """Result of :func:`solve_p4` (Algorithm 1).

    Attributes
    ----------
    y : (m,) array, the returned point of (P4).
    value : y^T M y + 2 q^T y.
    branch : "P4-1" (the convex relaxation's first constraint is active) or "P4-2".
    strong_duality : True iff ``y`` is certified globally optimal for (P4).
    gap : value - (best dual lower bound).
    method : "convex" (P4-1), "rank_one" or "nlp_fallback" (P4-2 via :func:`solve_qc2qp`).
    qc2qp : the :class:`QC2QPResult` of (P4-2) or None.
    dual_bound : the lower bound used for ``gap``.
    constraint_residuals : (y^T G1 y - d1^2, y^T G2 y - d2^2).
    on_sphere : ``|y^T G1 y - d1^2| <= active_tol * d1^2`` (the equality constraint of (P4)).
    p41_value, p41_dual_bound, p41_multipliers : data of the convex relaxation (P4-1).
    dual_multipliers : ``(mu1, mu2)`` of the dual-Newton path (``mu1`` free, > 0 on branch P4-2); a
        warm start for a nearby instance (``solve_p4(..., warm_start=...)``).
    verification : the independent re-check of the certificate (:func:`verify_p4_certificate`):
        primal and dual feasibility, complementary slackness and the gap to the exact dual function,
        with the tolerances used; ``strong_duality`` is never True unless ``verification["certified"]``.
    """

    y: np.ndarray
    value: float
    branch: str
    strong_duality: bool
    gap: float
    method: str
    qc2qp: QC2QPResult | None
    dual_bound: float
    constraint_residuals: tuple[float, float]
    on_sphere: bool
    p41_value: float
    p41_dual_bound: float
    p41_multipliers: tuple[float, float]
    message: str = ""
    dual_multipliers: tuple[float, float] = (float("nan"), float("nan"))
    verification: dict = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python (JSON-able) view of the result (the nested QC2QP result included)."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "qc2qp"}
        d["qc2qp"] = None if self.qc2qp is None else self.qc2qp.to_dict()
        return _plain(d)


def _pgrad(grad, mu) -> float:
    """The norm of the projected gradient of the dual (``mu2 >= 0``)."""
    return float(np.hypot(grad[0], grad[1] if mu[1] > 0 else max(grad[1], 0.0)))


def _psd_factor(A: np.ndarray) -> np.ndarray:
    """F with F^T F = A for a PSD matrix A (square, via the eigen-decomposition)."""
    w, U = np.linalg.eigh(0.5 * (A + A.T))
    return (U * np.sqrt(np.maximum(w, 0.0))).T


def _p41_problem(m: int, solver: str):
    key = (m, solver)
    with _LOCK:
        entry = _P4_CACHE.get(key)
        if entry is None:
            import cvxpy as cp  # seconds to import: loaded on the first SDP/SOCP

            y = cp.Variable(m)
            L = cp.Parameter((m, m))
            F1 = cp.Parameter((m, m))
            F2 = cp.Parameter((m, m))
            q = cp.Parameter(m)
            e1 = cp.Parameter(nonneg=True)
            e2 = cp.Parameter(nonneg=True)
            cons = [cp.sum_squares(F1 @ y) <= e1, cp.sum_squares(F2 @ y) <= e2]
            prob = cp.Problem(cp.Minimize(cp.sum_squares(L @ y) + 2 * q @ y), cons)
            entry = (prob, y, (L, F1, F2, q, e1, e2), cons, threading.Lock())
            _P4_CACHE[key] = entry
    return entry


def _p41_dual(M, q, G1, G2, d1s, d2s, lam1, lam2) -> tuple[float, np.ndarray]:
    """Lagrange dual function of (P4-1): g(l) = -q^T H^-1 q - l1 d1^2 - l2 d2^2, H = M + l1 G1 + l2 G2."""
    H = M + lam1 * G1 + lam2 * G2
    try:
        c = np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        return -np.inf, np.full(q.shape, np.nan)
    yl = -np.linalg.solve(c.T, np.linalg.solve(c, q))
    return float(q @ yl) - lam1 * d1s - lam2 * d2s, yl


def _p41_polish(M, q, G1, G2, d1s, d2s, y, lam, iters: int = 8):
    """Newton polish of the KKT system of (P4-1) on its active set.

    ``(M + sum_A l_i G_i) y = -q`` and ``y^T G_i y = d_i^2`` (i in A); returns the
    polished ``(y, lam)`` or None when Newton does not converge to a KKT point.
    """
    Gs, ds = (G1, G2), (d1s, d2s)
    lmax = max(1.0, max(lam))
    A = [i for i in (0, 1) if lam[i] > 1e-8 * lmax or abs(float(y @ Gs[i] @ y) - ds[i]) <= 1e-6 * ds[i]]
    m = y.size
    for _ in range(3):  # active-set corrections
        yk = y.copy()
        lk = np.array([lam[i] for i in A], dtype=float)
        for _ in range(iters):
            H = M + sum(lk[j] * Gs[i] for j, i in enumerate(A))
            F = np.concatenate([H @ yk + q, [0.5 * (float(yk @ Gs[i] @ yk) - ds[i]) for i in A]])
            if np.linalg.norm(F) <= 1e-14 * (1.0 + np.linalg.norm(q) + sum(ds)):
                break
            C = np.column_stack([Gs[i] @ yk for i in A]) if A else np.zeros((m, 0))
            J = np.block([[H, C], [C.T, np.zeros((len(A), len(A)))]])
            try:
                step = np.linalg.solve(J, -F)
            except np.linalg.LinAlgError:
                return None
            yk = yk + step[:m]
            lk = lk + step[m:]
        if np.any(lk < -1e-10 * lmax):
            A = [i for j, i in enumerate(A) if lk[j] >= 0]
            continue
        lam_out = [0.0, 0.0]
        for j, i in enumerate(A):
            lam_out[i] = max(float(lk[j]), 0.0)
        viol = [float(yk @ Gs[i] @ yk) - ds[i] for i in (0, 1)]
        if all(viol[i] <= 1e-12 * ds[i] for i in (0, 1) if i not in A) and np.all(np.isfinite(yk)):
            return yk, tuple(lam_out)
        A = sorted(set(A) | {i for i in (0, 1) if viol[i] > 0})
    return None


def _p42_dual(M, q, G1, G2, d1s, d2s, mu1, mu2) -> float:
    """Lagrange dual function of (P4-2) at given multipliers, evaluated exactly (not taken from a solver).

    ``L(y, mu) = y^T M y + 2 q^T y + mu1 (d1^2 - y^T G1 y) + mu2 (y^T G2 y - d2^2)`` is minimised by
    ``y = -H^-1 q`` with ``H = M - mu1 G1 + mu2 G2`` when ``H`` is positive definite, so
    ``g(mu) = -q^T H^-1 q + mu1 d1^2 - mu2 d2^2`` is a valid lower bound on (P4-2) by weak duality,
    whatever the accuracy of the SDP solver that produced ``mu``. When ``H`` is singular (the hard
    case) ``mu1`` is shrunk slightly until ``H`` is positive definite (``g`` is continuous there).
    Returns ``-inf`` when no positive definite ``H`` is found.
    """
    for shrink in (0.0, 1e-12, 1e-10, 1e-8, 1e-6):
        m1 = mu1 * (1.0 - shrink)
        H = M - m1 * G1 + mu2 * G2
        try:
            c = np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            continue
        yl = np.linalg.solve(c.T, np.linalg.solve(c, q))
        return float(-q @ yl) + m1 * d1s - mu2 * d2s
    return -np.inf


#: Tolerances of the re-verification of every (P4) certificate (:func:`verify_p4_certificate`): the
#: constraints relative to ``d_i^2``; the duality gap and complementary slackness relative to
#: ``max(1, |f(y)|)``; ``gap_below``: how far the exact dual bound may exceed ``f(y)`` (rounding).
P4_CHECK_TOLERANCES: dict[str, float] = {"feasibility": 1e-8, "gap": 1e-6, "gap_below": 1e-9,
                                          "complementarity": 1e-6}


def verify_p4_certificate(M, q, G1, G2, d1: float, d2: float, y, multipliers) -> dict[str, Any]:
    """Re-verify a claimed global minimiser ``y`` of (P4) from multipliers alone (no solver values).

    ``multipliers``: candidate pairs ``(mu1, mu2)`` of the Lagrangian
    ``L = y^T M y + 2 q^T y + mu1 (d1^2 - y^T G1 y) + mu2 (y^T G2 y - d2^2)`` (``mu1`` free: the first
    constraint is an equality; (P4-1) multipliers ``(l1, l2)`` enter as ``(-l1, l2)``).  The pair with
    the largest exact dual function :func:`_p42_dual` is used.  Checks (:data:`P4_CHECK_TOLERANCES`):

    * primal feasibility: ``|y^T G1 y - d1^2| <= feas d1^2`` and ``y^T G2 y - d2^2 <= feas d2^2``;
    * dual feasibility: ``mu2 >= 0`` and ``M - mu1 G1 + mu2 G2`` positive definite (a finite bound);
    * complementary slackness: ``|mu2 (y^T G2 y - d2^2)| <= comp max(1, |f(y)|)``;
    * duality gap: ``-gap_below <= f(y) - g(mu) <= gap`` (times ``max(1, |f(y)|)``).

    Parameters
    ----------
    M : (m, m) PD objective matrix; q : (m,) linear term.
    G1, G2 : (m, m) PSD constraint matrices; d1, d2 : the radii.
    y : (m,) the claimed minimiser.
    multipliers : iterable of candidate pairs ``(mu1, mu2)``.

    Returns
    -------
    dict
        JSON-able: ``certified`` (all four hold), ``primal_feasible``, ``dual_feasible``,
        ``complementary``, ``gap_ok``, the numbers (``value``, ``dual_bound``, ``gap``, ``residuals``,
        ``multipliers``, ``complementarity``) and the ``tolerances``.
    """
    tol = P4_CHECK_TOLERANCES
    y = np.asarray(y, dtype=float)
    d1s, d2s = float(d1) ** 2, float(d2) ** 2
    out: dict[str, Any] = {"certified": False, "primal_feasible": False, "dual_feasible": False,
                           "complementary": False, "gap_ok": False, "value": math.nan, "dual_bound": -math.inf,
                           "gap": math.inf, "residuals": [math.nan, math.nan], "multipliers": [math.nan, math.nan],
                           "complementarity": math.nan, "tolerances": dict(tol)}
    if not np.all(np.isfinite(y)):
        return out
    val = float(y @ M @ y + 2 * q @ y)
    c1, c2 = float(y @ G1 @ y) - d1s, float(y @ G2 @ y) - d2s
    best, mu = -math.inf, (math.nan, math.nan)
    for cand in multipliers:
        m1, m2 = float(cand[0]), float(cand[1])
        if not (math.isfinite(m1) and math.isfinite(m2)) or m2 < 0:
            continue
        b = _p42_dual(M, q, G1, G2, d1s, d2s, m1, m2)
        if b > best:
            best, mu = b, (m1, m2)
    # tolerances relative to the size of the objective's terms at y (scale free: no absolute 1)
    scale = term_size(M, q, 0.0, y) or 1e-300
    gap = val - best
    comp = abs(mu[1] * c2) if math.isfinite(best) else math.inf
    zero = np.zeros_like(q)
    rigorous = math.isfinite(best) and lagrangian_bound_holds(
        [(1.0, M, q, 0.0), (-mu[0], G1, zero, -d1s), (mu[1], G2, zero, -d2s)], val - tol["gap"] * scale)
    out.update(value=val, dual_bound=float(best), gap=float(gap), residuals=[c1, c2], multipliers=list(mu),
               complementarity=float(comp),
               primal_feasible=bool(abs(c1) <= tol["feasibility"] * d1s and c2 <= tol["feasibility"] * d2s),
               dual_feasible=bool(math.isfinite(best)),
               complementary=bool(comp <= tol["complementarity"] * scale),
               gap_ok=bool(-tol["gap_below"] * scale <= gap <= tol["gap"] * scale),
               bound_proven=bool(rigorous))
    out["certified"] = bool(out["primal_feasible"] and out["dual_feasible"] and out["complementary"]
                            and out["gap_ok"] and out["bound_proven"])
    return out


def _dual_newton_p4(M, q, G1, G2, d1s, d2s, *, mu0=None, max_iter: int = 60):
    """Maximise the Lagrange dual of (P4) directly over ``(mu1, mu2)``, ``mu2 >= 0``.

    ``L(y, mu) = y^T M y + 2 q^T y + mu1 (d1^2 - y^T G1 y) + mu2 (y^T G2 y - d2^2)`` (``mu1`` free: the
    first constraint of (P4) is an equality). On ``H(mu) = M - mu1 G1 + mu2 G2 > 0`` the dual function
    ``g(mu) = -q^T H^-1 q + mu1 d1^2 - mu2 d2^2`` is smooth and concave with
    ``grad g = (d1^2 - y^T G1 y, y^T G2 y - d2^2)`` at ``y = -H^-1 q``; a damped, feasible Newton
    method with the constraint ``mu2 >= 0`` handled by an active set converges quadratically.
    Returns ``(y, mu, g)`` at the last iterate (the caller certifies it), or None on breakdown.
    The hard case (the dual optimum on the boundary ``det H = 0``) is left to the SDP path.
    """
    mu = np.array([0.0, 0.0]) if mu0 is None else np.array([float(mu0[0]), max(float(mu0[1]), 0.0)])

    def evaluate(mu):
        H = M - mu[0] * G1 + mu[1] * G2
        c, info = potrf(H, lower=1, clean=0)  # LAPACK directly: this runs ~20 times per solve
        if info != 0:
            return None
        y = -potrs(c, q, lower=1)[0]
        g = float(q @ y) + mu[0] * d1s - mu[1] * d2s
        A = np.column_stack([G1 @ y, G2 @ y])
        grad = np.array([d1s - y @ A[:, 0], y @ A[:, 1] - d2s])
        S = A.T @ potrs(c, A, lower=1)[0]
        hess = np.array([[-2 * S[0, 0], 2 * S[0, 1]], [2 * S[0, 1], -2 * S[1, 1]]])
        return y, g, grad, hess

    cur = evaluate(mu)
    if cur is None:
        return None
    for _ in range(max_iter):
        y, g, grad, hess = cur
        free = [0] if (mu[1] <= 0 and grad[1] <= 0) else [0, 1]
        step = np.zeros(2)
        Hf = hess[np.ix_(free, free)]
        try:
            step[free] = np.linalg.solve(Hf, -grad[free])
        except np.linalg.LinAlgError:
            step[free] = grad[free]
        if step @ grad <= 0:  # not an ascent direction (numerical): gradient step
            step = np.where(np.isin([0, 1], free), grad, 0.0)
        t, accepted = 1.0, False
        for _ in range(60):
            trial = mu + t * step
            trial[1] = max(trial[1], 0.0)
            nxt = evaluate(trial)
            # an ascent step, up to the rounding of g (relative to its terms: no absolute 1), or a Newton step
            # that halves the projected gradient (g is flat at rounding level near the optimum)
            if nxt is not None and (nxt[1] >= g - 1e-13 * (abs(g) + abs(float(q @ y))
                                                      + abs(mu[0]) * d1s + abs(mu[1]) * d2s)
                                    or (t == 1.0 and _pgrad(nxt[2], trial) <= 0.5 * _pgrad(grad, mu))):
                accepted = True
                break
            t *= 0.5
        if not accepted:
            break
        mu, cur = trial, nxt
        gr = cur[2]
        pg = np.array([gr[0], gr[1] if mu[1] > 0 else max(gr[1], 0.0)])
        if np.linalg.norm(pg) <= 1e-12 * (d1s + d2s) and t == 1.0:
            break
    y, g, _, _ = cur
    return y, mu, g


def _fast_p4(M, q, G1, G2, d1, d2, active_tol, mu0=None):
    """Certified fast path for (P4): dual Newton (:func:`_dual_newton_p4`) plus an exact weak-duality check.

    The point ``y(mu)`` minimises the Lagrangian, so if it is feasible and complementary (gap
    ``f(y) - g(mu)`` at rounding level) it is a global minimiser of (P4) by weak duality. Returns a
    :class:`P4Result` with ``method="dual_newton"`` or None when the certificate does not hold (e.g. the
    hard case, where the dual optimum has a singular Hessian of the Lagrangian).
    """
    d1s, d2s = d1 * d1, d2 * d2
    out = _dual_newton_p4(M, q, G1, G2, d1s, d2s, mu0=mu0)
    if out is None and mu0 is not None:
        out = _dual_newton_p4(M, q, G1, G2, d1s, d2s)
    if out is None:
        return None
    y, mu, g = out
    val = float(y @ M @ y + 2 * q @ y)
    c1, c2 = float(y @ G1 @ y) - d1s, float(y @ G2 @ y) - d2s
    gap = val - g
    scale = term_size(M, q, 0.0, y) or 1e-300
    if not (abs(c1) <= 1e-9 * d1s and c2 <= 1e-9 * d2s and -1e-9 * scale <= gap <= 1e-9 * scale):
        return None
    branch = "P4-2" if mu[0] > 0 else "P4-1"
    return P4Result(
        y=y, value=val, branch=branch, strong_duality=True, gap=float(gap), method="dual_newton", qc2qp=None,
        dual_bound=float(g), constraint_residuals=(c1, c2), on_sphere=abs(c1) <= active_tol * d1s,
        p41_value=float("nan"), p41_dual_bound=float("nan"), p41_multipliers=(float(-min(mu[0], 0.0)), float(mu[1])),
        message=f"dual Newton: multipliers ({mu[0]:.6g}, {mu[1]:.6g}) certify global optimality by weak duality",
        dual_multipliers=(float(mu[0]), float(mu[1])),
    )


def objective_unit(M: np.ndarray) -> float:
    """The power of two nearest to the mean diagonal of the objective matrix ``M`` (PD): dividing by it is exact."""
    return float(2.0 ** round(math.log2(float(np.mean(np.diag(M))))))


def rescale_p4_result(res: "P4Result", s0: float) -> "P4Result":
    """A :class:`P4Result` of the objective ``q0 / s0`` in the units of ``q0`` (values and multipliers times
    ``s0``, exact for a power of two); the certificate's verdict is scale free (:func:`verify_p4_certificate`)."""
    ver = dict(res.verification)
    for k in ("value", "dual_bound", "gap", "complementarity"):
        if k in ver:
            ver[k] = ver[k] * s0
    if "multipliers" in ver:
        ver["multipliers"] = [v * s0 for v in ver["multipliers"]]

    def pair(p):
        return (p[0] * s0, p[1] * s0)

    return replace(res, value=res.value * s0, gap=res.gap * s0, dual_bound=res.dual_bound * s0,
                   p41_value=res.p41_value * s0, p41_dual_bound=res.p41_dual_bound * s0,
                   p41_multipliers=pair(res.p41_multipliers), dual_multipliers=pair(res.dual_multipliers),
                   verification=ver)


def solve_p4(
    M,
    q,
    Gamma1,
    Gamma2,
    d1,
    d2,
    *,
    solver: str = "CLARABEL",
    active_tol: float = 1e-6,
    fast: bool = True,
    warm_start: tuple[float, float] | None = None,
    **qc2qp_options: Any,
) -> P4Result:
    """Solve (P4) with a certificate: a fast dual path, else Algorithm 1 (see :func:`_solve_p4_scaled`).

    With ``fast=True`` the Lagrange dual of (P4) is first maximised directly by Newton's method
    (:func:`_fast_p4`, far cheaper than the SDP: see ``twostage bench qc2qp``); its answer is returned only when weak duality
    certifies it (``method="dual_newton"``). Otherwise, and always with ``fast=False``, Algorithm 1
    runs as in the thesis. ``warm_start`` = ``dual_multipliers`` of a nearby instance starts Newton there.

    The variables are scaled by ``S = diag(M)^-1/2`` so that the scaled ``M`` has a unit diagonal:
    near ``tf -> t0`` the entries of ``Delta^-1`` grow like ``(tf - t0)^-3`` and the unscaled SDP
    becomes inaccurate. Values, residuals and the certificate are re-evaluated in the original
    coordinates; the reported gap is ``value - g(mu)`` with the dual function evaluated exactly
    (:func:`_p42_dual`, or the (P4-1) dual), so a certificate never rests on a solver's claimed value.

    Parameters
    ----------
    M : (m, m) symmetric positive definite objective matrix.
    q : (m,) linear term of the objective ``y^T M y + 2 q^T y``.
    Gamma1, Gamma2 : (m, m) symmetric PSD matrices of ``y^T G1 y = d1^2`` and ``y^T G2 y <= d2^2``.
    d1, d2 : positive radii.
    solver : ``"CLARABEL"`` (default) or ``"SCS"``, the conic solver of Algorithm 1.
    active_tol : relative tolerance of ``|y^T G1 y - d1^2|`` for the (P4-1) branch and ``on_sphere``.
    fast : try the dual-Newton path first.
    warm_start : ``(mu1, mu2)`` to start Newton from.
    **qc2qp_options : passed to :func:`~twostage.qc2qp.relaxation.solve_qc2qp` (tolerances, ``n_starts``).

    Returns
    -------
    P4Result
        ``strong_duality`` is True only when :func:`verify_p4_certificate` certifies ``y``.

    Raises
    ------
    ConfigError : bad shapes, matrices not (semi)definite, non-positive radii.
    SolverError : the conic solver failed, or no feasible point was found.
    """
    M = positive_definite(matrix(M, "M"), "M")
    m = M.shape[0]
    q = vector(q, "q", m)
    G1 = positive_semidefinite(matrix(Gamma1, "Gamma1", (m, m)), "Gamma1")
    G2 = positive_semidefinite(matrix(Gamma2, "Gamma2", (m, m)), "Gamma2")
    d1, d2 = positive_scalar(d1, "d1"), positive_scalar(d2, "d2")
    # the objective at unit size by a power of two (exact): the same iterates at any objective scale
    s0 = objective_unit(M)
    if s0 != 1.0:
        res = solve_p4(M / s0, q / s0, G1, G2, d1, d2, solver=solver, active_tol=active_tol, fast=fast,
                       warm_start=None if warm_start is None else (warm_start[0] / s0, warm_start[1] / s0),
                       **qc2qp_options)
        return rescale_p4_result(res, s0)
    sc = 1.0 / np.sqrt(np.diag(M))
    Ms = M * np.outer(sc, sc)
    if fast:
        fr = _fast_p4(0.5 * (Ms + Ms.T), sc * q, G1 * np.outer(sc, sc), G2 * np.outer(sc, sc), d1, d2, active_tol,
                      mu0=warm_start)
        if fr is not None:
            y = sc * fr.y
            ver = verify_p4_certificate(M, q, G1, G2, d1, d2, y, [fr.dual_multipliers])
            if ver["certified"]:  # else Algorithm 1 below: the fast path never reports an unverified answer
                return replace(fr, y=y, value=ver["value"], constraint_residuals=tuple(ver["residuals"]),
                               gap=ver["gap"], dual_bound=ver["dual_bound"], verification=ver)
    res = _solve_p4_scaled(0.5 * (Ms + Ms.T), sc * q, G1 * np.outer(sc, sc), G2 * np.outer(sc, sc), d1, d2,
                           solver=solver, active_tol=active_tol, **qc2qp_options)
    y = sc * res.y
    # the (P4-1) multipliers (l1, l2) are (P4) multipliers (-l1, l2); on branch P4-2 those of (P4-2) too
    l1, l2 = res.p41_multipliers
    cands = [(-float(l1), float(l2))]
    if res.branch != "P4-1" and res.qc2qp is not None:
        cands.insert(0, tuple(res.qc2qp.multipliers))
    ver = verify_p4_certificate(M, q, G1, G2, d1, d2, y, cands)
    val, (c1, c2), gap = ver["value"], ver["residuals"], ver["gap"]
    cert = bool(res.strong_duality and ver["certified"])
    msg = res.message
    if res.strong_duality and not cert:
        failed = [k for k in ("primal_feasible", "dual_feasible", "complementary", "gap_ok", "bound_proven")
                  if not ver[k]]
        msg = (msg + "; " if msg else "") + (
            f"certificate rejected on re-check ({', '.join(failed)}: gap {gap:.3g}, residuals {c1:.3g}, {c2:.3g})")
    return P4Result(
        y=y, value=val, branch=res.branch, strong_duality=cert, gap=float(gap), method=res.method, qc2qp=res.qc2qp,
        dual_bound=float(ver["dual_bound"]), constraint_residuals=(c1, c2), on_sphere=res.on_sphere,
        p41_value=float(res.p41_value), p41_dual_bound=float(res.p41_dual_bound), p41_multipliers=res.p41_multipliers,
        message=msg, verification=ver,
    )


def _solve_p4_scaled(
    M,
    q,
    Gamma1,
    Gamma2,
    d1,
    d2,
    *,
    solver: str = "CLARABEL",
    active_tol: float = 1e-6,
    **qc2qp_options: Any,
) -> P4Result:
    """Algorithm 1 (Section 4.3.2) for (P4).

    (P4): minimize ``y^T M y + 2 q^T y`` s.t. ``y^T G1 y = d1^2``, ``y^T G2 y <= d2^2``
    with ``M`` positive definite and ``G1, G2`` PSD (possibly singular).

    1. Solve the convex relaxation (P4-1) (``y^T G1 y <= d1^2``) with cvxpy; its
       certificate is convex duality: the multipliers give the dual bound
       ``g(l) = -q^T (M + l1 G1 + l2 G2)^-1 q - l1 d1^2 - l2 d2^2`` and the gap is
       recorded.  If the first constraint is active
       (``|y^T G1 y - d1^2| <= active_tol d1^2``) y is optimal for (P4) (branch "P4-1").
    2. Otherwise solve (P4-2) (``y^T G1 y >= d1^2``) with :func:`solve_qc2qp`
       (``Q0 = M, b0 = q, Q1 = -G1, c1 = d1^2, Q2 = G2, c2 = -d2^2``; its dual is
       (P4-2D) with the matrix (4.38), its relaxation (P4-2R)).  By strict convexity
       its optimum lies on ``y^T G1 y = d1^2``; this is checked (``on_sphere``).

    ``qc2qp_options`` are passed to :func:`solve_qc2qp` (tolerances, ``n_starts``).
    """
    solver = _check_solver(solver)
    M = positive_definite(matrix(M, "M"), "M")
    m = M.shape[0]
    q = vector(q, "q", m)
    G1 = positive_semidefinite(matrix(Gamma1, "Gamma1", (m, m)), "Gamma1")
    G2 = positive_semidefinite(matrix(Gamma2, "Gamma2", (m, m)), "Gamma2")
    d1 = positive_scalar(d1, "d1")
    d2 = positive_scalar(d2, "d2")
    active_tol = positive_scalar(active_tol, "active_tol")
    if not np.any(G1):
        raise ConfigError("Gamma1: must be nonzero (y^T Gamma1 y = d1^2 is infeasible otherwise)")
    d1s, d2s = d1 * d1, d2 * d2

    # ---------------- (P4-1): convex QCQP
    import cvxpy as cp

    prob, yv, (L, F1, F2, qp, e1, e2), cons, lock = _p41_problem(m, solver)
    with lock:
        L.value = np.linalg.cholesky(M).T
        F1.value = _psd_factor(G1)
        F2.value = _psd_factor(G2)
        qp.value = q
        e1.value = d1s
        e2.value = d2s
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "solution may be inaccurate": judged by the dual gap below
                prob.solve(solver=solver, warm_start=False, **_P41_OPTIONS[solver])  # no state across calls
        except cp.error.SolverError as exc:  # pragma: no cover
            raise SolverError(f"(P4-1): {solver} failed: {str(exc).splitlines()[0]}") from None
        if prob.status not in ("optimal", "optimal_inaccurate") or yv.value is None:
            raise SolverError(f"(P4-1) is {prob.status} (solver {solver})")
        y1 = np.asarray(yv.value, dtype=float).copy()
        lam = (max(_dual(cons[0]), 0.0), max(_dual(cons[1]), 0.0))
    obj = lambda y: float(y @ M @ y + 2 * q @ y)  # noqa: E731
    c1 = lambda y: float(y @ G1 @ y) - d1s  # noqa: E731
    c2 = lambda y: float(y @ G2 @ y) - d2s  # noqa: E731
    # Newton polish of the KKT system (the solver's primal is ~1e-8 accurate)
    pol = _p41_polish(M, q, G1, G2, d1s, d2s, y1, lam)
    if pol is not None:
        y1, lam = pol
    g41, _ = _p41_dual(M, q, G1, G2, d1s, d2s, *lam)
    v41 = obj(y1)
    scale = max(1.0, abs(v41), abs(g41))
    active = abs(c1(y1)) <= active_tol * d1s
    if active:
        gap = v41 - g41
        cert = gap <= 1e-6 * scale and c2(y1) <= 1e-8 * d2s and c1(y1) <= 1e-8 * d1s
        return P4Result(
            y=y1, value=v41, branch="P4-1", strong_duality=bool(cert), gap=float(gap), method="convex",
            qc2qp=None, dual_bound=float(g41), constraint_residuals=(c1(y1), c2(y1)), on_sphere=True,
            p41_value=v41, p41_dual_bound=float(g41), p41_multipliers=lam,
            message="(P4-1) first constraint active: optimal for (P4)",
        )

    # ---------------- (P4-2) via Theorem 3.2
    zero = np.zeros(m)
    res = solve_qc2qp(M, q, -G1, zero, d1s, G2, zero, -d2s, solver=solver, **qc2qp_options)
    y = res.x
    val = obj(y)
    bound = max(res.dual_value, g41)  # (P4-1) is also a relaxation of (P4)
    on_sphere = abs(c1(y)) <= active_tol * d1s
    msg = res.message
    if not on_sphere:
        msg = (msg + "; " if msg else "") + "warning: (P4-2) solution not on y^T G1 y = d1^2"
    return P4Result(
        y=y, value=val, branch="P4-2", strong_duality=bool(res.strong_duality and on_sphere), gap=float(val - bound),
        method=res.method, qc2qp=res, dual_bound=float(bound), constraint_residuals=(c1(y), c2(y)),
        on_sphere=bool(on_sphere), p41_value=v41, p41_dual_bound=float(g41), p41_multipliers=lam, message=msg,
    )
