"""Recovery of a global minimiser of (QP0) from the SDP solution: the constructive part of the proof of
Theorem 3.2 (Cases 1-5), with the rank-one decomposition of Sturm and Zhang (reference [15]) and the
beta-rotation (3.24)-(3.27).

The recovered candidates are not trusted: :func:`twostage.qc2qp.relaxation.solve_qc2qp` verifies each one
(feasibility, and its value against the exact dual bound).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from twostage.errors import ConfigError
from twostage.qc2qp.problem import _eig_desc, _num_rank, _quad

__all__ = ["rank_one_decomposition", "recover_rank_one"]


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

    Parameters
    ----------
    X : (n, n) symmetric PSD matrix.
    G : (n, n) symmetric matrix.
    rank_tol : relative eigenvalue threshold of the rank of ``X``.

    Returns
    -------
    (n, r) array
        The pieces ``p_i`` as columns (``r = 0``: ``X`` is numerically zero).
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

    Parameters
    ----------
    X : (n+1, n+1) optimal matrix of (SP).
    Z : (n+1, n+1) dual slack of (SD) (normalised data).
    y : ``(y1, y2)``, the multipliers of (SD).
    Mq1, Mq2 : (n+1, n+1) homogenised constraint matrices (3.1).
    rank_tol, mult_tol, sign_tol : tolerances (:mod:`twostage.qc2qp.problem`).
    z_ref : scale below which an eigenvalue of ``Z`` counts as zero (times ``rank_tol``).

    Returns
    -------
    (x, case, details)
        ``x`` (n+1,) homogenised candidate or None, ``case`` in 0-5, ``details`` a dict of the measured
        ranks, active constraints and the candidates tried.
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
