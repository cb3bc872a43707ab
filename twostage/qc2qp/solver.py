"""Nonconvex QCQP with two quadratic constraints (QC2QP), Chapter 3 of the thesis.

The problem is (QP0)::

    minimize    q0(z) = z^T Q0 z + 2 b0^T z
    subject to  qi(z) = z^T Qi z + 2 bi^T z + ci <= 0,   i = 1, 2.

:func:`solve_qc2qp` solves the semidefinite relaxation (SP) with cvxpy, reads the
dual (SD) solution ``(y0, y1, y2, Z = M(q0) - y0 I00 + y1 M(q1) + y2 M(q2))`` from
the constraint duals, tests Property I+ (Definition 3.2) and, when strong duality
holds (Theorem 3.2), recovers a global minimiser through the constructive cases of
the proof of Theorem 3.2 (Cases 1-5, including the beta-rotation (3.24)-(3.27) and
the rank-one decomposition procedure of Sturm-Zhang / Ye-Zhang, reference [15]).
Every recovered point is *verified*: it is feasible and its value equals the dual
bound ``val(SD)`` within a tolerance, which by weak duality certifies global
optimality.  When Property I+ holds (a positive duality gap) or the recovery cannot
be verified, (QP0) is solved with IPOPT (CasADi ``nlpsol``) from several starts.

:func:`solve_p4` implements Algorithm 1 of Section 4.3.2 for problem (P4) on top of
:func:`solve_qc2qp`.

Numerical conventions
---------------------
Internally the homogenised matrices (3.1) are normalised to unit Frobenius norm
(``M~i = M(qi) / ||M(qi)||_F``); this does not change (SP) except for a positive
scaling of the objective and of the multipliers.  All tolerances below are
applied to the normalised problem and are recorded in the result:

* ``rank_tol`` -- an eigenvalue of X^ (resp. Z^) counts as non-zero when it is
  larger than ``rank_tol`` times the largest eigenvalue (for Z^ at least
  ``rank_tol`` in absolute normalised units, so ``Z^ = 0`` has rank 0).
* ``mult_tol`` -- a normalised multiplier ``y~i`` is "non-zero" when > mult_tol.
* ``sign_tol`` -- a value ``M~i . x x^T`` (for a piece ``x`` of a rank-one
  decomposition of X^) counts as non-zero when its modulus exceeds
  ``sign_tol * trace(X^)``; same for the cross term ``M~1 . x1 x2^T``.
* ``feas_tol`` -- a point is feasible when ``qi(z) <= feas_tol * ||M(qi)||_F * (1 + ||z||)^2``.
* ``gap_tol`` -- a feasible point is certified globally optimal when
  ``q0(z) - y0 <= gap_tol * ||M(q0)||_F * (1 + ||z||)^2``.
* ``psd_tol`` -- the dual slack must satisfy ``lambda_min(Z~) >= -psd_tol * max(1, lambda_max(Z~))``
  and the multipliers ``y~i >= -psd_tol`` (they are then clipped at 0), otherwise
  :class:`SolverError`.
"""
from __future__ import annotations

import math
import threading
import warnings
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.linalg.lapack import dpotrf as potrf, dpotrs as potrs

from twostage._validate import matrix, positive_definite, positive_semidefinite, positive_scalar, symmetric, vector
from twostage.errors import ConfigError, SolverError
from twostage.jsonio import to_jsonable as _plain

__all__ = [
    "QC2QPResult",
    "P4Result",
    "solve_qc2qp",
    "solve_p4",
    "homogenize",
    "rank_one_decomposition",
    "recover_rank_one",
    "DEFAULT_TOLERANCES",
    "P4_CHECK_TOLERANCES",
    "verify_p4_certificate",
]

#: Default tolerances per SDP solver (see the module docstring).
DEFAULT_TOLERANCES: dict[str, dict[str, float]] = {
    "CLARABEL": dict(rank_tol=1e-6, mult_tol=1e-7, sign_tol=1e-6, feas_tol=1e-8, gap_tol=1e-7, psd_tol=1e-6),
    "SCS": dict(rank_tol=1e-4, mult_tol=1e-5, sign_tol=1e-4, feas_tol=1e-8, gap_tol=1e-4, psd_tol=1e-4),
}

_SOLVER_OPTIONS: dict[str, dict[str, Any]] = {
    "CLARABEL": dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, tol_ktratio=1e-8),
    "SCS": dict(eps_abs=1e-9, eps_rel=1e-9, max_iters=200000),
}

# (P4-1) is a plain SOCP: the solver defaults are accurate enough (the primal is
# polished with the Lagrangian minimiser of the dual point anyway)
_P41_OPTIONS: dict[str, dict[str, Any]] = {
    "CLARABEL": dict(),
    "SCS": dict(eps_abs=1e-9, eps_rel=1e-9, max_iters=200000),
}

_LOCK = threading.Lock()
_SDP_CACHE: dict[tuple[int, str], Any] = {}
_NLP_CACHE: dict[int, Any] = {}
_P4_CACHE: dict[tuple[int, str], Any] = {}


# --------------------------------------------------------------------------- helpers


def homogenize(Q: np.ndarray, b: np.ndarray, c: float = 0.0) -> np.ndarray:
    """Homogenised matrix ``M(q) = [[c, b^T], [b, Q]]`` of (3.1), shape (n+1, n+1)."""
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




# --------------------------------------------------------------------------- rank-one decomposition


def rank_one_decomposition(X: np.ndarray, G: np.ndarray, *, rank_tol: float = 1e-9) -> np.ndarray:
    """Rank-one decomposition of Sturm and Zhang (used in Lemma 2.2 of [15]).

    Returns ``P`` of shape (n, r), ``r = rank(X)``, with ``X = sum_i p_i p_i^T`` and
    ``G . p_i p_i^T = (G . X) / r`` for every column ``p_i``.  In particular, if
    ``G . X = 0`` every piece satisfies ``G . p_i p_i^T = 0`` and if ``G . X <= 0``
    every piece satisfies ``G . p_i p_i^T <= 0``.

    Procedure: factor ``X = P P^T`` (eigen-decomposition, so that the columns are
    orthonormal in the ``X^+`` metric and stay so under the rotations below).  While
    some piece ``p_1`` has ``g_1 = G . p_1 p_1^T - delta != 0`` (``delta = G.X/r``)
    pick ``p_j`` with ``g_1 g_j < 0`` (it exists because the ``g`` sum to zero), solve
    ``(p_1 + gamma p_j)^T (G - delta X^+) (p_1 + gamma p_j) = 0`` for ``gamma`` and
    replace ``p_1, p_j`` by the rotated pair ``(p_1 + gamma p_j)/sqrt(1+gamma^2)``,
    ``(p_j - gamma p_1)/sqrt(1+gamma^2)``; the first is emitted (this is the
    beta-rotation (3.24)-(3.27)).
    """
    X = np.asarray(X, dtype=float)
    G = np.asarray(G, dtype=float)
    if X.ndim != 2 or X.shape[0] != X.shape[1]:
        raise ConfigError(f"X: must be square, got shape {X.shape}")
    if G.shape != X.shape:
        raise ConfigError(f"G: expected shape {X.shape}, got {G.shape}")
    X = 0.5 * (X + X.T)
    G = 0.5 * (G + G.T)
    w, U = _eig_desc(X)
    r = _num_rank(w, rank_tol)
    if r == 0:
        return np.zeros((X.shape[0], 0))
    P = U[:, :r] * np.sqrt(w[:r])
    delta = float(np.sum(G * (P @ P.T))) / r
    scale = max(float(np.linalg.norm(G, 2)), 1e-300) * float(np.sum(w[:r]))
    ztol = 1e-14 * scale
    rem = [P[:, i].copy() for i in range(r)]
    out: list[np.ndarray] = []
    while len(rem) > 1:
        g = np.array([_quad(G, p) - delta for p in rem])
        i0 = int(np.argmax(np.abs(g)))
        if abs(g[i0]) <= ztol:
            out.extend(rem)
            rem = []
            break
        opp = [j for j in range(len(rem)) if j != i0 and g[j] * g[i0] < 0]
        if not opp:  # only round-off left (the g sum to ~0): accept the pieces as they are
            out.extend(rem)
            rem = []
            break
        j = max(opp, key=lambda k: abs(g[k]))
        p1, pj = rem[i0], rem[j]
        a, bb, c = g[j], float(p1 @ G @ pj), g[i0]  # a gamma^2 + 2 bb gamma + c = 0
        disc = math.sqrt(max(bb * bb - a * c, 0.0))
        qq = -(bb + math.copysign(disc, bb))
        roots = [qq / a, c / qq] if qq != 0 else [math.sqrt(-c / a)]
        gamma = min(roots, key=abs)
        s = math.sqrt(1.0 + gamma * gamma)
        x = (p1 + gamma * pj) / s
        rem[j] = (pj - gamma * p1) / s
        del rem[i0]
        out.append(x)
    out.extend(rem)
    return np.column_stack(out)


# --------------------------------------------------------------------------- results


@dataclass
class QC2QPResult:
    """Result of :func:`solve_qc2qp`.

    Attributes
    ----------
    x : (n,) array, the returned point of (QP0).
    value : q0(x).
    sdp_value : val(SP), ``M(q0) . X^``.
    dual_value : val(SD) = y0^ (a lower bound on val(QP0) by weak duality).
    strong_duality : True iff ``x`` is verified feasible and ``value - dual_value``
        is within ``gap_tol`` (a certificate of global optimality).
    property_i_plus : the numerical outcome of the Property I+ test (Definition 3.2).
    method : "rank_one" (recovered from the SDP solution) or "nlp_fallback" (IPOPT).
    case : the case 1-5 of the proof of Theorem 3.2 used for the recovery, 0 for the fallback.
    ranks : (rank X^, rank Z^) with the tolerance ``rank_tol``.
    multipliers : (y1^, y2^) in the units of the input data.
    residuals : (q1(x), q2(x)).
    gap : value - dual_value.
    X, Z : optimal (SP) matrix X^ and dual slack Z^ = M(q0) - y0 I00 + y1 M(q1) + y2 M(q2).
    tolerances : the tolerances used (see the module docstring).
    property_details : the individual conditions of Property I+ and the measured values.
    eig_X, eig_Z : eigenvalues (descending) of X^ and Z^.
    solver, sdp_status, message : bookkeeping.
    """

    x: np.ndarray
    value: float
    sdp_value: float
    dual_value: float
    strong_duality: bool
    property_i_plus: bool
    method: str
    case: int
    ranks: tuple[int, int]
    multipliers: tuple[float, float]
    residuals: tuple[float, float]
    gap: float
    X: np.ndarray
    Z: np.ndarray
    tolerances: dict[str, float]
    property_details: dict[str, Any] = field(default_factory=dict)
    eig_X: np.ndarray | None = None
    eig_Z: np.ndarray | None = None
    solver: str = "CLARABEL"
    sdp_status: str = ""
    message: str = ""

    @property
    def y0(self) -> float:
        return self.dual_value

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python (JSON-able) view of the result."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        return _plain(d)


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
    on_sphere : |y^T G1 y - d1^2| <= active_tol * d1^2 (the equality constraint of (P4)).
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


# --------------------------------------------------------------------------- (SP) via cvxpy


def _sdp_problem(n: int, solver: str):
    key = (n, solver)
    with _LOCK:
        entry = _SDP_CACHE.get(key)
        if entry is None:
            import cvxpy as cp

            N = n + 1
            X = cp.Variable((N, N), symmetric=True)
            P0 = cp.Parameter((N, N), symmetric=True)
            P1 = cp.Parameter((N, N), symmetric=True)
            P2 = cp.Parameter((N, N), symmetric=True)
            cons = [cp.trace(P1 @ X) <= 0, cp.trace(P2 @ X) <= 0, X[0, 0] == 1, X >> 0]
            prob = cp.Problem(cp.Minimize(cp.trace(P0 @ X)), cons)
            entry = (prob, X, (P0, P1, P2), cons, threading.Lock())
            _SDP_CACHE[key] = entry
    return entry


def _dual(con) -> float:
    v = con.dual_value
    if v is None:
        raise SolverError("SDP relaxation (SP): solver returned no dual solution")
    return float(np.asarray(v, dtype=float).reshape(-1)[0])


def _solve_sp(M0n: np.ndarray, M1n: np.ndarray, M2n: np.ndarray, solver: str):
    """Solve (SP) for normalised data; return X^, (y0, y1, y2), status, value."""
    import cvxpy as cp

    n = M0n.shape[0] - 1
    prob, X, (P0, P1, P2), cons, lock = _sdp_problem(n, solver)
    with lock:  # the cached problem is shared: one solve at a time
        P0.value, P1.value, P2.value = M0n, M1n, M2n
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # inaccurate solutions are judged by the verification below
                prob.solve(solver=solver, **_SOLVER_OPTIONS[solver])
        except cp.error.SolverError as exc:  # pragma: no cover - solver crash
            raise SolverError(f"SDP relaxation (SP): {solver} failed: {str(exc).splitlines()[0]}") from None
        status = prob.status
        if status not in ("optimal", "optimal_inaccurate") or X.value is None:
            raise SolverError(
                f"SDP relaxation (SP) is {status} (solver {solver}); check feasibility/boundedness of (QP0)")
        Xv = 0.5 * (X.value + X.value.T)
        y1 = _dual(cons[0])
        y2 = _dual(cons[1])
        # cvxpy's equality dual nu enters the Lagrangian as + nu (X00 - 1); (SD) has -y0 (X00 - 1)
        y0 = -_dual(cons[2])
        Zsolver = cons[3].dual_value
        Zsolver = None if Zsolver is None else 0.5 * (np.asarray(Zsolver) + np.asarray(Zsolver).T)
        value = float(prob.value)
    return Xv, (y0, y1, y2), status, value, Zsolver


# --------------------------------------------------------------------------- recovery (proof of Theorem 3.2)


def _common_isotropic_3d(B1: np.ndarray, B2: np.ndarray, p: np.ndarray, tol: float) -> list[np.ndarray]:
    """Nonzero w in R^3 with w^T B1 w = w^T B2 w = 0, given p with p^T B1 p = 0.

    The conic {w^T B1 w = 0} is parametrised by the pencil of lines through ``p``:
    for a direction d (in the plane orthogonal to p, d = u + s v) the second
    intersection is ``w(s) = (d^T B1 d) p - 2 (p^T B1 d) d`` -- quadratic in ``s`` --
    so ``w(s)^T B2 w(s)`` is a quartic in ``s``, solved with :func:`numpy.roots`
    (plus ``s = inf``).  A sign-change scan along the same parametrisation with
    bisection is the verified numerical fallback.
    """
    p = p / np.linalg.norm(p)
    # orthonormal complement of p
    Q, _ = np.linalg.qr(np.column_stack([p, np.eye(3)]))
    u, v = Q[:, 1], Q[:, 2]

    def w_of(d: np.ndarray) -> np.ndarray:
        return float(d @ B1 @ d) * p - 2.0 * float(p @ B1 @ d) * d

    # w(s) = W0 + W1 s + W2 s^2 with d = u + s v
    a_uu, a_uv, a_vv = float(u @ B1 @ u), float(u @ B1 @ v), float(v @ B1 @ v)
    pu, pv = float(p @ B1 @ u), float(p @ B1 @ v)
    W0 = a_uu * p - 2 * pu * u
    W1 = 2 * a_uv * p - 2 * pu * v - 2 * pv * u
    W2 = a_vv * p - 2 * pv * v
    Ws = [W0, W1, W2]
    coeff = np.zeros(5)  # ascending powers
    for i in range(3):
        for j in range(3):
            coeff[i + j] += float(Ws[i] @ B2 @ Ws[j])
    cands: list[np.ndarray] = []
    c_desc = coeff[::-1]
    nz = np.flatnonzero(np.abs(c_desc) > 1e-14 * max(np.max(np.abs(c_desc)), 1e-300))
    if nz.size:
        roots = np.roots(c_desc[nz[0]:]) if nz[0] < 4 else np.array([])
        for s in roots:
            if abs(s.imag) <= 1e-7 * (1 + abs(s)):
                cands.append(w_of(u + s.real * v))
    cands.append(w_of(v))  # s = infinity
    good = [w for w in cands if _isotropic_ok(w, B1, B2, tol)]
    if good:
        return good
    # fallback: scan the angle parametrisation d = cos(phi) u + sin(phi) v
    phis = np.linspace(0.0, np.pi, 721)
    f = []
    for ph in phis:
        w = w_of(np.cos(ph) * u + np.sin(ph) * v)
        nw = np.linalg.norm(w)
        f.append(float(w @ B2 @ w) / nw**2 if nw > 0 else 0.0)
    f = np.asarray(f)
    out = []
    for k in range(len(phis) - 1):
        if f[k] == 0.0 or f[k] * f[k + 1] < 0:
            lo, hi = phis[k], phis[k + 1]
            flo = f[k]
            for _ in range(80):
                mid = 0.5 * (lo + hi)
                w = w_of(np.cos(mid) * u + np.sin(mid) * v)
                fm = float(w @ B2 @ w) / max(np.linalg.norm(w) ** 2, 1e-300)
                if flo * fm <= 0:
                    hi = mid
                else:
                    lo, flo = mid, fm
            w = w_of(np.cos(lo) * u + np.sin(lo) * v)
            if _isotropic_ok(w, B1, B2, tol):
                out.append(w)
    return out


def _isotropic_ok(w: np.ndarray, B1: np.ndarray, B2: np.ndarray, tol: float) -> bool:
    nw2 = float(w @ w)
    if not np.isfinite(nw2) or nw2 <= 1e-300:
        return False
    s1 = max(np.linalg.norm(B1, 2), 1e-300)
    s2 = max(np.linalg.norm(B2, 2), 1e-300)
    return abs(float(w @ B1 @ w)) <= tol * s1 * nw2 and abs(float(w @ B2 @ w)) <= tol * s2 * nw2


def _normalise_t(cands: list[np.ndarray]) -> list[np.ndarray]:
    """Candidates ``x / t`` (t = first entry, ``|t| / ||x|| >= 1e-10``), by decreasing ``|t| / ||x||``."""
    scored = []
    for x in cands:
        nx = float(np.linalg.norm(x))
        if nx == 0 or not np.isfinite(nx):
            continue
        s = abs(x[0]) / nx
        if s >= 1e-10:
            scored.append((s, x / x[0]))
    scored.sort(key=lambda t: -t[0])
    return [x for _, x in scored]


def recover_rank_one(
    X: np.ndarray,
    Z: np.ndarray,
    y: tuple[float, float],
    Mq1: np.ndarray,
    Mq2: np.ndarray,
    *,
    rank_tol: float = 1e-6,
    mult_tol: float = 1e-7,
    sign_tol: float = 1e-6,
    z_ref: float = 1.0,
) -> tuple[np.ndarray | None, int, dict[str, Any]]:
    """Constructive part ("=>") of the proof of Theorem 3.2.

    Given an optimal pair X^ of (SP) and (Z^, y^) of (SD) (``y = (y1, y2)``),
    expressed for an objective scaled to ``||M(q0)||_F = 1`` (``Mq1``, ``Mq2`` may
    have any scaling, ``y_i ||M(q_i)||_F`` is compared with ``mult_tol``; an
    eigenvalue of Z^ below ``rank_tol * z_ref`` counts as zero), return
    ``(x, case, details)`` where ``x = [1; z]`` is a homogenised candidate optimal
    solution (None when Property I+ holds or the construction failed) and ``case``
    the case of the proof used:

    * Case 1 (y1 y2 = 0): rank-one decomposition of X^ w.r.t. ``G = M(qk) - (M(qk).X^) I00``
      for the active constraint k (Sturm-Zhang, [15]); a piece with ``t != 0`` that
      satisfies the other constraint is returned.
    * Case 2 (rank X^ = 1): ``X^ = x x^T``.
    * Case 3 (rank X^ = 2, a decomposition with M(qi) . x_j x_j^T = 0 for all i, j).
    * Case 4 (rank Z^ < n-1): y in null(X^) and null(Z^), X = X^ + y y^T (3.17);
      an x in range(X) with M(q1).xx^T = M(q2).xx^T = 0 (3.18) via a quartic.
      (rank X^ >= 3 is handled in the same way inside range(X^).)
    * Case 5: the beta-rotation (3.24)-(3.27).

    The caller must verify the returned point (feasibility and value).
    """
    X = 0.5 * (np.asarray(X, float) + np.asarray(X, float).T)
    Z = 0.5 * (np.asarray(Z, float) + np.asarray(Z, float).T)
    M1 = np.asarray(Mq1, float) / max(np.linalg.norm(Mq1), 1e-300)
    M2 = np.asarray(Mq2, float) / max(np.linalg.norm(Mq2), 1e-300)
    N = X.shape[0]
    n = N - 1
    wX, UX = _eig_desc(X)
    wZ, _ = _eig_desc(Z)
    rX = _num_rank(wX, rank_tol)
    zscale = max(float(wZ[0]), 0.0)
    # Z^ may vanish altogether: its eigenvalues are also compared with z_ref (the
    # scale of the normalised data, 1 by default)
    rZ = _num_rank(wZ, rank_tol, floor=rank_tol * z_ref)
    trX = float(np.sum(wX[:max(rX, 1)]))
    ynorm = (float(y[0]) * np.linalg.norm(Mq1), float(y[1]) * np.linalg.norm(Mq2))
    act = (ynorm[0] > mult_tol * 1.0, ynorm[1] > mult_tol * 1.0)
    act = (bool(act[0]), bool(act[1]))
    det: dict[str, Any] = dict(rank_X=rX, rank_Z=rZ, active=act, y1y2_nonzero=bool(act[0] and act[1]),
                               normalised_multipliers=(float(ynorm[0]), float(ynorm[1])))
    V = UX[:, :rX] * np.sqrt(np.maximum(wX[:rX], 0.0))
    I00 = np.zeros((N, N))
    I00[0, 0] = 1.0
    stol = sign_tol * trX

    def pick(cands):
        # all admissible candidates are kept (the caller keeps the best verified one)
        good = _normalise_t(cands)
        det["candidates"] = good
        return good[0] if good else None

    def feasible_pieces(pieces, checks):
        ok = []
        for k in range(pieces.shape[1]):
            x = pieces[:, k]
            if all(_quad(Mc, x) <= stol for Mc in checks):
                ok.append(x)
        return ok

    if rX == 0:
        return None, 0, det

    # ---------------- Case 1: y1 y2 = 0
    if not (act[0] and act[1]):
        orders = [(0, 1), (1, 0)] if act[0] or not act[1] else [(1, 0), (0, 1)]
        Ms = (M1, M2)
        cands: list[np.ndarray] = []
        for k, j in orders:
            Mk, Mj = Ms[k], Ms[j]
            G = Mk - float(np.sum(Mk * X)) * I00  # G . X^ = 0
            P = rank_one_decomposition(X, G, rank_tol=rank_tol)
            checks = [Mj] + ([Mk] if not act[k] else [])
            cands += feasible_pieces(P, checks)
            if act[k]:
                break  # only the active constraint may be used for the equality
        x = pick(cands)
        if x is None:
            # every admissible piece has t = 0: try the mean X^ e0 (feasible when the
            # constraints are affine in the range of X^)
            x = pick([X[:, 0]])
        return x, 1, det

    # both multipliers positive: complementarity gives M(qi) . X^ = 0 (3.16)
    if rX == 1:
        return pick([V[:, 0]]), 2, det

    if rX == 2:
        A1 = V.T @ M1 @ V
        A2 = V.T @ M2 @ V
        nA1 = float(np.linalg.norm(A1)) / trX
        nA2 = float(np.linalg.norm(A2)) / trX
        det.update(M1_on_range=nA1, M2_on_range=nA2)
        if nA1 <= sign_tol:
            if nA2 <= sign_tol:
                # every vector of range(X^) satisfies both constraints with equality
                return pick([X[:, 0], V[:, 0], V[:, 1]]), 3, det
            # Case 5: M(q1) . x1 x2^T = 0 -> beta-rotation (3.24)-(3.27) w.r.t. M(q2)
            x1, x2 = V[:, 0], V[:, 1]
            a, bb, c = _quad(M2, x1), float(x1 @ M2 @ x2), _quad(M2, x2)
            det.update(m2_products=(a / trX, c / trX), cross_M1=0.0)
            disc = bb * bb - a * c
            if abs(a) <= 1e-300 or disc < 0:
                return None, 5, det
            sq = math.sqrt(disc)
            cands = []
            for beta in ((-bb + sq) / a, (-bb - sq) / a):  # roots of (3.24)
                s = math.sqrt(beta * beta + 1.0)
                cands += [(beta * x1 + x2) / s, (-x1 + beta * x2) / s]  # (3.26), (3.27)
            return pick(cands), 5, det
        # decomposition w.r.t. M(q1): M(q1) . xi xi^T = 0 (3.6)
        P = rank_one_decomposition(X, M1 - float(np.sum(M1 * X)) * I00, rank_tol=rank_tol)
        x1, x2 = P[:, 0], P[:, 1]
        m21, m22 = _quad(M2, x1), _quad(M2, x2)
        cross = float(x1 @ M1 @ x2)
        det.update(m2_products=(m21 / trX, m22 / trX), cross_M1=cross / trX)
        if max(abs(m21), abs(m22)) <= stol:
            return pick([x1, x2]), 3, det
        opposite = m21 * m22 < 0
        det["opposite_signs"] = bool(opposite)
        det["cross_term_nonzero"] = bool(abs(cross) > stol)
        det["rank_Z_is_n_minus_1"] = rZ == n - 1
        if opposite and rZ == n - 1 and abs(cross) > stol:
            det["property_i_plus"] = True
            return None, 0, det
        if not opposite:
            return None, 0, det  # inconsistent with (3.16): numerical trouble
        if rZ >= n - 1:
            # cross term ~ 0 although M(q1) does not vanish on range: treat as Case 5
            a, bb, c = m21, float(x1 @ M2 @ x2), m22
            disc = max(bb * bb - a * c, 0.0)
            sq = math.sqrt(disc)
            cands = []
            for beta in ((-bb + sq) / a, (-bb - sq) / a):
                s = math.sqrt(beta * beta + 1.0)
                cands += [(beta * x1 + x2) / s, (-x1 + beta * x2) / s]
            return pick(cands), 5, det
        # Case 4: y in null(X^) and null(Z^), X = X^ + y y^T (3.17)
        S = X / max(wX[0], 1e-300) + (Z / zscale if zscale > 0 else 0.0 * Z)
        wS, US = np.linalg.eigh(S)
        yv = US[:, 0]
        det["null_XZ_eig"] = float(wS[0])
        W = np.column_stack([x1, x2, yv * math.sqrt(trX)])
        return pick(_case4(W, M1, M2, sign_tol)), 4, det

    # rank X^ >= 3 (only possible with rank Z^ <= n-2): Case 4 inside range(X^)
    P = rank_one_decomposition(X, M1 - float(np.sum(M1 * X)) * I00, rank_tol=rank_tol)
    m2 = np.array([_quad(M2, P[:, k]) for k in range(P.shape[1])])
    zero = [P[:, k] for k in range(P.shape[1]) if abs(m2[k]) <= stol]
    x = pick(zero) if zero else None
    if x is not None:
        return x, 4, det
    i, j = int(np.argmax(m2)), int(np.argmin(m2))
    cands = []
    for k in range(P.shape[1]):
        if k in (i, j):
            continue
        cands += _case4(np.column_stack([P[:, i], P[:, j], P[:, k]]), M1, M2, sign_tol)
    return pick(cands), 4, det


def _case4(W: np.ndarray, M1: np.ndarray, M2: np.ndarray, tol: float) -> list[np.ndarray]:
    """All x in span(W) (3 columns, the first with M1 . w1 w1^T = 0) solving (3.18)."""
    Wn = W / np.linalg.norm(W, axis=0)
    B1 = Wn.T @ M1 @ Wn
    B2 = Wn.T @ M2 @ Wn
    ws = _common_isotropic_3d(B1, B2, np.array([1.0, 0.0, 0.0]), max(tol, 1e-9))
    return [Wn @ w for w in ws]


# --------------------------------------------------------------------------- NLP fallback (IPOPT)


def _nlp_solver(n: int):
    with _LOCK:
        S = _NLP_CACHE.get(n)
        if S is None:
            import casadi as ca

            z = ca.SX.sym("z", n)
            npar = 3 * n * n + 3 * n + 2
            p = ca.SX.sym("p", npar)
            k = 0

            def take(m):
                nonlocal k
                out = p[k:k + m]
                k += m
                return out

            Q0 = ca.reshape(take(n * n), n, n)
            b0 = take(n)
            Q1 = ca.reshape(take(n * n), n, n)
            b1 = take(n)
            c1 = take(1)
            Q2 = ca.reshape(take(n * n), n, n)
            b2 = take(n)
            c2 = take(1)
            f = ca.dot(z, ca.mtimes(Q0, z)) + 2 * ca.dot(b0, z)
            g = ca.vertcat(
                ca.dot(z, ca.mtimes(Q1, z)) + 2 * ca.dot(b1, z) + c1,
                ca.dot(z, ca.mtimes(Q2, z)) + 2 * ca.dot(b2, z) + c2,
            )
            opts = {
                "ipopt.print_level": 0,
                "print_time": False,
                "ipopt.sb": "yes",
                "ipopt.tol": 1e-12,
                "ipopt.constr_viol_tol": 1e-12,
                "ipopt.max_iter": 500,
            }
            S = ca.nlpsol("qc2qp_nlp", "ipopt", {"x": z, "p": p, "f": f, "g": g}, opts)
            _NLP_CACHE[n] = S
    return S


# --------------------------------------------------------------------------- main entry


class _Data:
    """Normalised data of (QP0)."""

    def __init__(self, Q0, b0, Q1, b1, c1, Q2, b2, c2):
        self.Q = [Q0, Q1, Q2]
        self.b = [b0, b1, b2]
        self.c = [0.0, c1, c2]
        self.M = [homogenize(Q0, b0, 0.0), homogenize(Q1, b1, c1), homogenize(Q2, b2, c2)]
        self.sig = [float(np.linalg.norm(M)) or 1.0 for M in self.M]
        self.Mn = [M / s for M, s in zip(self.M, self.sig)]
        self.n = b0.size

    def q(self, i: int, z: np.ndarray) -> float:
        return float(z @ self.Q[i] @ z + 2 * self.b[i] @ z + self.c[i])

    def grad(self, i: int, z: np.ndarray) -> np.ndarray:
        return 2 * (self.Q[i] @ z + self.b[i])

    def scale(self, i: int, z: np.ndarray) -> float:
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


def solve_qc2qp(
    Q0,
    b0,
    Q1,
    b1,
    c1,
    Q2,
    b2,
    c2,
    *,
    solver: str = "CLARABEL",
    rank_tol: float | None = None,
    mult_tol: float | None = None,
    sign_tol: float | None = None,
    feas_tol: float | None = None,
    gap_tol: float | None = None,
    psd_tol: float | None = None,
    n_starts: int = 8,
    seed: int = 0,
) -> QC2QPResult:
    """Solve (QP0) by the SDP relaxation (SP) / dual (SD) and Theorem 3.2.

    Parameters
    ----------
    Q0, b0 : objective ``q0(z) = z^T Q0 z + 2 b0^T z`` (Q0 symmetric (n, n), b0 (n,)).
    Q1, b1, c1, Q2, b2, c2 : constraints ``qi(z) = z^T Qi z + 2 bi^T z + ci <= 0``.
    solver : "CLARABEL" (default) or "SCS" for (SP).
    rank_tol, mult_tol, sign_tol, feas_tol, gap_tol, psd_tol : tolerances (module
        docstring); ``None`` takes :data:`DEFAULT_TOLERANCES` of the solver.
    n_starts : number of random IPOPT starts of the fallback (in addition to the
        starts built from the rank-2 factors of X^).
    seed : seed of the deterministic random starts.

    Returns
    -------
    QC2QPResult

    Raises
    ------
    ConfigError : bad shapes, non-symmetric matrices, non-finite data, bad options.
    SolverError : (SP) infeasible/unbounded or the solver failed, (SD) solution not
        dual feasible, or no feasible point could be produced.

    Notes
    -----
    Slater's condition for (QP0) (3.2) and for (SD) (3.3)-(3.4) is assumed as in
    Theorem 3.2; it is not checked (it holds e.g. when one constraint is an
    ellipsoid with non-empty interior, Prop. 2.1 of [15]).
    """
    solver = _check_solver(solver)
    tol = dict(DEFAULT_TOLERANCES[solver])
    for k, v in dict(rank_tol=rank_tol, mult_tol=mult_tol, sign_tol=sign_tol, feas_tol=feas_tol,
                     gap_tol=gap_tol, psd_tol=psd_tol).items():
        if v is not None:
            tol[k] = positive_scalar(v, k)
    if int(n_starts) < 0:
        raise ConfigError("n_starts: must be >= 0")
    with np.errstate(over="ignore", invalid="ignore"):
        data = _Data(*_validate_qc2qp(Q0, b0, Q1, b1, c1, Q2, b2, c2))
    for i, names in enumerate(("Q0, b0", "Q1, b1, c1", "Q2, b2, c2")):
        if not (math.isfinite(data.sig[i]) and np.all(np.isfinite(data.Mn[i]))):
            raise ConfigError(f"{names}: entries too large (the norm of the homogenised matrix overflows)")
    n = data.n
    M0n, M1n, M2n = data.Mn
    s0 = data.sig[0]

    Xh, (y0n, y1n, y2n), status, spval, Zsolver = _solve_sp(M0n, M1n, M2n, solver)
    # (SD): multipliers must be >= 0, Z^ PSD
    if min(y1n, y2n) < -max(tol["psd_tol"], 1e-6):
        raise SolverError(f"dual (SD) solution has a negative multiplier ({y1n:.3g}, {y2n:.3g})")
    y1n, y2n = max(y1n, 0.0), max(y2n, 0.0)
    I00 = np.zeros((n + 1, n + 1))
    I00[0, 0] = 1.0
    Zn = M0n - y0n * I00 + y1n * M1n + y2n * M2n
    wZ = np.linalg.eigvalsh(Zn)[::-1]
    wX = np.linalg.eigvalsh(Xh)[::-1]
    if wZ[-1] < -tol["psd_tol"] * max(1.0, float(wZ[0])):
        raise SolverError(f"dual slack Z of (SD) is not PSD (min eigenvalue {wZ[-1]:.3g})")

    y0 = s0 * y0n
    mult = (s0 * y1n / data.sig[1], s0 * y2n / data.sig[2])
    sdp_value = s0 * spval
    X = Xh
    Z = s0 * Zn

    x_h, case, det = recover_rank_one(
        Xh, Zn, (y1n, y2n), M1n, M2n,
        rank_tol=tol["rank_tol"], mult_tol=tol["mult_tol"], sign_tol=tol["sign_tol"],
    )
    pip = bool(det.get("property_i_plus", False))
    det["dual_min_eig"] = float(wZ[-1])
    det["proof_case"] = int(case)
    # sign-convention check: Z^ built from (y0, y1, y2) equals the solver's PSD-cone dual
    det["dual_slack_mismatch"] = None if Zsolver is None else float(np.linalg.norm(Zn - Zsolver))
    det["sdp_dual_value_difference"] = float(spval - y0n)
    ranks = (int(det["rank_X"]), int(det["rank_Z"]))
    active = tuple(bool(a) for a in det["active"])

    # Re-verify, don't trust: the lower bound used by every certificate is the Lagrange dual function
    # evaluated exactly at the solver's multipliers (y1, y2 >= 0), not the solver's y0.
    bound = dual_function(data, mult)
    det["dual_function_bound"] = float(bound)
    det["solver_dual_value"] = float(y0)

    def certified(z: np.ndarray) -> bool:
        if not data.feasible(z, tol["feas_tol"]):
            return False
        gap_ok = data.q(0, z) - bound <= tol["gap_tol"] * data.scale(0, z)
        # complementary slackness y_i q_i(z) = 0 (implied by a zero gap; checked explicitly)
        comp = max(abs(mult[i - 1] * data.q(i, z)) for i in (1, 2))
        return bool(gap_ok and comp <= tol["gap_tol"] * data.scale(0, z))

    message = ""
    cands = det.pop("candidates", [])
    if x_h is not None and np.all(np.isfinite(x_h)):
        best = None
        for xc in cands or [x_h / x_h[0]]:
            z = data.polish(xc[1:], active)
            z = data.kkt_polish(z, mult, active, tol["feas_tol"])
            if certified(z) and (best is None or data.q(0, z) < data.q(0, best)):
                best = z
        det["n_candidates"] = len(cands)
        if best is not None:
            return _make_result(data, best, sdp_value, y0, True, pip, "rank_one", case, ranks, mult, X, Z, tol,
                                det, wX, s0 * wZ, solver, status, "")
        message = f"case {case} recovery failed verification; "
    elif not pip:
        message = f"no rank-one recovery (case {case}); "

    # ---------------- fallback: IPOPT multi-start
    starts: list[np.ndarray] = []
    if x_h is not None and np.all(np.isfinite(x_h)):
        starts.append(x_h[1:] / x_h[0])
    w, U = _eig_desc(Xh)
    r = max(1, min(ranks[0], n + 1))
    V = U[:, :max(r, 2)] * np.sqrt(np.maximum(w[:max(r, 2)], 0.0))
    try:
        P = rank_one_decomposition(Xh, M1n - float(np.sum(M1n * Xh)) * I00, rank_tol=tol["rank_tol"])
    except Exception:  # pragma: no cover
        P = V
    for mat in (V, P):
        for k in range(mat.shape[1]):
            v = mat[:, k]
            if abs(v[0]) > 1e-8 * np.linalg.norm(v):
                starts.append(v[1:] / v[0])
    starts.append(Xh[1:, 0].copy())
    starts.append(np.zeros(n))
    starts += _randomised_starts(data, Xh, int(n_starts), seed)
    z_best, _ = _nlp_multistart(data, starts, tol["feas_tol"])
    if z_best is None:
        raise SolverError("QC2QP: IPOPT found no feasible point from any start")
    cert = certified(z_best)
    case_out = 0
    message += "Property I+ holds (positive duality gap); " if pip else ""
    message += "IPOPT multi-start result " + ("certified by the dual bound" if cert else "not certified (local)")
    return _make_result(data, z_best, sdp_value, y0, cert, pip, "nlp_fallback", case_out, ranks, mult, X, Z, tol,
                        det, wX, s0 * wZ, solver, status, message)


def dual_function(data: "_Data", mult: tuple[float, float]) -> float:
    """``g(y1, y2) = min_z q0(z) + y1 q1(z) + y2 q2(z)``, the Lagrange dual function of (QP0).

    Evaluated in closed form: with ``Q(y) = Q0 + y1 Q1 + y2 Q2`` and ``b(y) = b0 + y1 b1 + y2 b2``,
    ``g = y1 c1 + y2 c2 - b(y)^T Q(y)^+ b(y)`` when ``Q(y)`` is PSD and ``b(y)`` lies in its range
    (Schur complement of (3.4)); ``-inf`` otherwise. For ``y >= 0`` it is a valid lower bound on
    (QP0) by weak duality whatever produced ``y`` — this is how certificates are re-verified. The
    PSD and range tests use a relative tolerance of 1e-9.
    """
    y1, y2 = max(float(mult[0]), 0.0), max(float(mult[1]), 0.0)
    Q = data.Q[0] + y1 * data.Q[1] + y2 * data.Q[2]
    b = data.b[0] + y1 * data.b[1] + y2 * data.b[2]
    w, U = np.linalg.eigh(0.5 * (Q + Q.T))
    scale = max(1.0, float(np.max(np.abs(w))))
    if w[0] < -1e-9 * scale:
        return -np.inf
    bt = U.T @ b
    small = w <= 1e-9 * scale
    if np.any(np.abs(bt[small]) > 1e-7 * max(1.0, float(np.linalg.norm(b)))):
        return -np.inf  # b(y) not in the range of Q(y): the Lagrangian is unbounded below
    val = y1 * data.c[1] + y2 * data.c[2] - float(np.sum(bt[~small] ** 2 / w[~small]))
    return float(val)


def _randomised_starts(data: "_Data", Xh: np.ndarray, k: int, seed: int, n_samples: int = 256) -> list[np.ndarray]:
    """Gaussian randomisation of the SDP solution: z ~ N(mu, Sigma) with
    ``X^ = [[1, mu^T], [mu, Sigma + mu mu^T]]``, so ``E[qi(z)] = M(qi) . X^ <= 0``.
    Returns the ``k`` samples that are best (feasible with lowest q0 first, then least
    violating); a deterministic function of ``seed``."""
    if k <= 0:
        return []
    n = data.n
    mu = Xh[1:, 0]
    Sig = 0.5 * (Xh[1:, 1:] + Xh[1:, 1:].T) - np.outer(mu, mu)
    w, U = np.linalg.eigh(Sig)
    Lf = U * np.sqrt(np.maximum(w, 0.0))
    rng = np.random.default_rng(seed)
    Zs = mu + rng.standard_normal((n_samples, n)) @ Lf.T
    if np.max(w) <= 1e-12 * max(1.0, float(mu @ mu)):
        Zs = mu + 0.1 * (1 + np.linalg.norm(mu)) * rng.standard_normal((n_samples, n))
    viol = np.zeros(n_samples)
    for i in (1, 2):
        qi = np.einsum("ki,ij,kj->k", Zs, data.Q[i], Zs) + 2 * Zs @ data.b[i] + data.c[i]
        viol = np.maximum(viol, qi / data.sig[i])
    f0 = np.einsum("ki,ij,kj->k", Zs, data.Q[0], Zs) + 2 * Zs @ data.b[0]
    feas = viol <= 0
    order = list(np.flatnonzero(feas)[np.argsort(f0[feas])]) + list(np.flatnonzero(~feas)[np.argsort(viol[~feas])])
    half = max(1, k // 2)
    pick = order[:half]
    infeas = [i for i in order if not feas[i]]
    pick += [i for i in infeas[: k - len(pick)] if i not in pick]
    pick += [i for i in order if i not in pick][: max(0, k - len(pick))]
    return [Zs[i].copy() for i in pick[:k]]


def _nlp_multistart(data: _Data, starts: list[np.ndarray], feas_tol: float):
    """IPOPT from every start; the best feasible (after polishing) point and its value."""
    n = data.n
    S = _nlp_solver(n)
    Qn = [data.Q[i] / data.sig[i] for i in range(3)]
    bn = [data.b[i] / data.sig[i] for i in range(3)]
    cn = [data.c[i] / data.sig[i] for i in range(3)]
    p = np.concatenate([Qn[0].ravel(order="F"), bn[0], Qn[1].ravel(order="F"), bn[1], [cn[1]],
                        Qn[2].ravel(order="F"), bn[2], [cn[2]]])
    best, fbest = None, np.inf
    for z0 in starts:
        if not np.all(np.isfinite(z0)):
            continue
        try:
            sol = S(x0=z0, p=p, lbg=-np.inf, ubg=0.0)
        except RuntimeError:  # pragma: no cover
            continue
        z = np.asarray(sol["x"]).reshape(-1)
        if not np.all(np.isfinite(z)):
            continue
        z = data.polish(z, (data.q(1, z) > -1e-9 * data.scale(1, z), data.q(2, z) > -1e-9 * data.scale(2, z)))
        if not data.feasible(z, feas_tol):
            continue
        f = data.q(0, z)
        if f < fbest:
            best, fbest = z, f
    return best, fbest


def _make_result(data, z, sdp_value, y0, strong, pip, method, case, ranks, mult, X, Z, tol, det, wX, wZ,
                 solver, status, message) -> QC2QPResult:
    value = data.q(0, z)
    return QC2QPResult(
        x=np.asarray(z, dtype=float),
        value=float(value),
        sdp_value=float(sdp_value),
        dual_value=float(y0),
        strong_duality=bool(strong),
        property_i_plus=bool(pip),
        method=method,
        case=int(case),
        ranks=(int(ranks[0]), int(ranks[1])),
        multipliers=(float(mult[0]), float(mult[1])),
        residuals=(data.q(1, z), data.q(2, z)),
        gap=float(value - det.get("dual_function_bound", y0)),
        X=np.asarray(X),
        Z=np.asarray(Z),
        tolerances=dict(tol),
        property_details=det,
        eig_X=np.asarray(wX),
        eig_Z=np.asarray(wZ),
        solver=solver,
        sdp_status=status,
        message=message,
    )


# --------------------------------------------------------------------------- (P4), Algorithm 1


def _psd_factor(A: np.ndarray) -> np.ndarray:
    """F with F^T F = A for a PSD matrix A (square, via the eigen-decomposition)."""
    w, U = np.linalg.eigh(0.5 * (A + A.T))
    return (U * np.sqrt(np.maximum(w, 0.0))).T


def _p41_problem(m: int, solver: str):
    key = (m, solver)
    with _LOCK:
        entry = _P4_CACHE.get(key)
        if entry is None:
            import cvxpy as cp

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

    Returns a JSON-able dict: ``certified`` (all four hold), each check, the numbers, the tolerances.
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
    scale = max(1.0, abs(val))
    gap = val - best
    comp = abs(mu[1] * c2) if math.isfinite(best) else math.inf
    out.update(value=val, dual_bound=float(best), gap=float(gap), residuals=[c1, c2], multipliers=list(mu),
               complementarity=float(comp),
               primal_feasible=bool(abs(c1) <= tol["feasibility"] * d1s and c2 <= tol["feasibility"] * d2s),
               dual_feasible=bool(math.isfinite(best)),
               complementary=bool(comp <= tol["complementarity"] * scale),
               gap_ok=bool(-tol["gap_below"] * scale <= gap <= tol["gap"] * scale))
    out["certified"] = bool(out["primal_feasible"] and out["dual_feasible"] and out["complementary"]
                            and out["gap_ok"])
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
            if nxt is not None and nxt[1] >= g - 1e-14 * max(1.0, abs(g)):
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
    scale = max(1.0, abs(val))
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
    (:func:`_fast_p4`, ~100x cheaper than the SDP); its answer is returned only when weak duality
    certifies it (``method="dual_newton"``). Otherwise, and always with ``fast=False``, Algorithm 1
    runs as in the thesis. ``warm_start`` = ``dual_multipliers`` of a nearby instance starts Newton there.

    The variables are scaled by ``S = diag(M)^-1/2`` so that the scaled ``M`` has a unit diagonal:
    near ``tf -> t0`` the entries of ``Delta^-1`` grow like ``(tf - t0)^-3`` and the unscaled SDP
    becomes inaccurate. Values, residuals and the certificate are re-evaluated in the original
    coordinates; the reported gap is ``value - g(mu)`` with the dual function evaluated exactly
    (:func:`_p42_dual`, or the (P4-1) dual), so a certificate never rests on a solver's claimed value.
    """
    M = positive_definite(matrix(M, "M"), "M")
    m = M.shape[0]
    q = vector(q, "q", m)
    G1 = positive_semidefinite(matrix(Gamma1, "Gamma1", (m, m)), "Gamma1")
    G2 = positive_semidefinite(matrix(Gamma2, "Gamma2", (m, m)), "Gamma2")
    d1, d2 = positive_scalar(d1, "d1"), positive_scalar(d2, "d2")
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
        failed = [k for k in ("primal_feasible", "dual_feasible", "complementary", "gap_ok") if not ver[k]]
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
                prob.solve(solver=solver, **_P41_OPTIONS[solver])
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
