"""Shared geometry of :mod:`twostage.sets`: argument helpers, exact 2-D convex hulls and Minkowski sums
of polygons, and the LP (HiGHS) for the Chebyshev distance to a linear image of a polytope.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from twostage import values as v
from twostage.errors import ConfigError, SolverError

__all__ = ["polygon_minkowski_sum"]


def _ro(a) -> np.ndarray:
    """Read-only float copy."""
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _points(x, d: int, name: str) -> tuple[np.ndarray, bool]:
    """``x`` as an (N, d) array; second value says whether a single (d,) point was given."""
    arr = v.finite_array(x, name)
    if arr.ndim == 1:
        if arr.shape != (d,):
            raise ConfigError(f"{name}: expected length {d}, got shape {arr.shape}")
        return arr[None, :], True
    if arr.ndim != 2 or arr.shape[1] != d:
        raise ConfigError(f"{name}: expected shape ({d},) or (N, {d}), got {arr.shape}")
    return arr, False


def _int(value, name: str, lo: int = 0, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(f"{name}: must be an integer, got {value!r}")
    value = int(value)
    if value < lo or (hi is not None and value > hi):
        rng = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ConfigError(f"{name}: must be in {rng}, got {value}")
    return value


def _projector(dims_or_matrix, d: int, name: str = "dims") -> np.ndarray:
    """A (q, d) projection matrix from a tuple of coordinate indices or from a matrix."""
    arr = np.asarray(dims_or_matrix)
    if arr.ndim == 1 and (arr.size == 0 or np.issubdtype(arr.dtype, np.integer)):
        idx = [int(i) for i in arr]
        if len(set(idx)) != len(idx) or any(i < 0 or i >= d for i in idx):
            raise ConfigError(f"{name}: indices must be distinct and in [0, {d}), got {idx}")
        return np.eye(d)[idx]
    C = v.matrix(dims_or_matrix, name)
    if C.shape[1] != d:
        raise ConfigError(f"{name}: expected {d} columns, got shape {C.shape}")
    return C


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _seg_dist(p, a, b) -> float:
    """Distance from point ``p`` to the segment ``[a, b]``."""
    ab = (b[0] - a[0], b[1] - a[1])
    L2 = ab[0] * ab[0] + ab[1] * ab[1]
    t = 0.0 if L2 == 0.0 else min(1.0, max(0.0, ((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / L2))
    dx, dy = p[0] - a[0] - t * ab[0], p[1] - a[1] - t * ab[1]
    return float(np.hypot(dx, dy))


def _hull_2d(points: np.ndarray, rtol: float = 1e-12) -> np.ndarray:
    """Convex hull of 2-D points (Andrew's monotone chain), CCW, no collinear or repeated vertices.

    Returns (m, 2) with m >= 1: one row for a point, two for a segment (its end points).
    The chain uses the exact orientation sign (a tolerance there can delete true corners when
    lexicographic order and order along an edge disagree by round-off); afterwards a vertex is
    dropped when it lies within ``rtol * scale`` of the *segment* joining its neighbours, which
    changes the set by at most that distance.
    """
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    if P.shape[0] == 0:
        raise ConfigError("points: need at least one point")
    scale = float(np.max(np.abs(P - P[0]))) if P.shape[0] > 1 else 0.0
    if scale == 0.0:
        return P[:1].copy()
    tol = rtol * scale
    order = np.lexsort((P[:, 1], P[:, 0]))
    pts = [tuple(p) for p in P[order]]
    lower: list = []
    for p in pts:
        while len(lower) >= 2 and _cross(lower[-2], lower[-1], p) <= 0.0:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in reversed(pts):
        while len(upper) >= 2 and _cross(upper[-2], upper[-1], p) <= 0.0:
            upper.pop()
        upper.append(p)
    hull = lower[:-1] + upper[:-1]
    if not hull:
        hull = [pts[0]]
    # cyclic clean-up of near-duplicates and flat vertices (linear passes until stable)
    changed = True
    while changed and len(hull) >= 2:
        changed = False
        if len(hull) == 2:
            if _seg_dist(hull[1], hull[0], hull[0]) <= tol:
                del hull[1]
            break
        # a vertex is dropped only if both its neighbours survive this pass, so every decision is
        # taken against the final neighbours
        m = len(hull)
        drop = [False] * m
        for i in range(m):
            if drop[i - 1] or (i == m - 1 and drop[0]):
                continue
            if _seg_dist(hull[i], hull[i - 1], hull[(i + 1) % m]) <= tol:
                drop[i] = changed = True
        hull = [p for p, d_ in zip(hull, drop) if not d_]
    return np.array(hull, dtype=float)


def _angles(E: np.ndarray) -> np.ndarray:
    """Angles of 2-D vectors (rows) in [0, 2 pi)."""
    a = np.arctan2(E[:, 1], E[:, 0])
    return np.where(a < 0.0, a + 2.0 * np.pi, a)


def polygon_minkowski_sum(polygons: Sequence[np.ndarray], rtol: float = 1e-12) -> np.ndarray:
    """Exact Minkowski sum of convex polygons given by CCW vertex arrays (m_i, 2).

    Segments (2 vertices) and points (1 vertex) are allowed.  The edge vectors of all summands are
    merged by angle (one sort, ``O(M log M)`` for ``M`` edges in total) and traced from the sum of
    each summand's vertex whose outgoing edge has the smallest angle.

    Parameters
    ----------
    polygons : sequence of (m_i, 2) arrays, CCW vertices (a segment: 2 rows, a point: 1 row).
    rtol : relative tolerance of the final clean-up of flat or repeated vertices.

    Returns
    -------
    (m, 2) array, the CCW vertices of the sum.
    """
    if len(polygons) == 0:
        raise ConfigError("polygons: need at least one polygon")
    start = np.zeros(2)
    edges, angles = [], []
    for P in polygons:
        P = np.asarray(P, dtype=float).reshape(-1, 2)
        if P.shape[0] == 1:
            start += P[0]
            continue
        E = np.roll(P, -1, axis=0) - P
        a = _angles(E)
        i0 = int(np.argmin(a))
        start += P[i0]
        edges.append(E)
        angles.append(a)
    if not edges:
        return start[None, :]
    E = np.vstack(edges)
    a = np.concatenate(angles)
    order = np.argsort(a, kind="stable")
    trace = start + np.vstack([np.zeros((1, 2)), np.cumsum(E[order], axis=0)[:-1]])
    return _hull_2d(trace, rtol)


def _linprog(c, A_ub=None, b_ub=None, A_eq=None, b_eq=None, bounds=None):
    return linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")


def _lifted_distance_inf(M: np.ndarray, offset: np.ndarray, G: np.ndarray | None, g: np.ndarray | None,
                         lo: np.ndarray | None, hi: np.ndarray | None, X: np.ndarray) -> np.ndarray:
    """``min_w |offset + M w - x|_inf`` over ``w`` with ``G w <= g`` (block form) / ``lo <= w <= hi``.

    One HiGHS LP per row of ``X`` (N, d); returns (N,).  This is the Chebyshev distance from ``x``
    to the set ``{offset + M w}``.
    """
    d, nw = M.shape
    out = np.empty(X.shape[0])
    if nw == 0:
        return np.max(np.abs(X - offset), axis=1) if d else np.zeros(X.shape[0])
    ones = np.ones((d, 1))
    Ms = sp.csr_matrix(M)
    blocks = [[Ms, -ones], [-Ms, -ones]]
    if G is not None:
        blocks.append([sp.csr_matrix(G), sp.csr_matrix((G.shape[0], 1))])
    A_ub = sp.bmat(blocks, format="csr")
    c = np.zeros(nw + 1)
    c[-1] = 1.0
    if lo is not None:
        bounds = [(float(a), float(b)) for a, b in zip(lo, hi)] + [(0.0, None)]
    else:
        bounds = [(None, None)] * nw + [(0.0, None)]
    for i, x in enumerate(X):
        xr = x - offset
        b_ub = np.concatenate([xr, -xr] + ([g] if G is not None else []))
        res = _linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds)
        if res.status != 0:
            raise SolverError(f"lifted membership LP failed: {res.message}")
        out[i] = max(float(res.x[-1]), 0.0)
    return out
