"""Polytopes, zonotopes and the propagated perturbation sets of Chapter 5 (Sections 5.3-5.4).

Perturbed dynamics (5.6): ``x_{k+1} = A^D x_k + B^D u_k + w_k`` with ``w_k`` in a convex polytope
``W`` (5.7) that contains the origin.

Set classes
-----------
* :class:`Polytope` - immutable convex polytope with both representations, V (irredundant vertices)
  and H (``G x <= g``, unit-norm rows).  Lower-dimensional sets are supported (the H-rep then
  contains pairs of opposite rows describing the affine hull); 2-D polygons have their vertices in
  counter-clockwise order.  Low dimension only (pairwise vertex sums and Qhull).
* :class:`Zonotope` - ``{c + G xi : |xi|_inf <= 1}``; closed-form support function, exact 2-D
  projections in ``O(k log k)``.
* :class:`MinkowskiSumOfMaps` - ``offset + M_0 W (+) M_1 W (+) ... (+) M_{K-1} W`` for any polytope
  ``W``, kept *implicit*: support function ``sum_k h_W(M_k^T d)``, exact 2-D projections by
  merging polygon edge sequences, and the **lifted** membership form
  (:class:`LiftedMembership`): ``x`` belongs iff there are ``w_k in W`` with
  ``x = offset + sum_k M_k w_k``.  This is how the propagated sets are handed to the optimiser: the
  facet count of the 4-D sums grows like ``K^3`` (hundreds of thousands for ``K = 30``) and is
  never enumerated.

Propagated sets (what the thesis says, and what is implemented)
---------------------------------------------------------------
Outer stage, (5.27)-(5.31).  Under the closed-loop control (5.27) the deviation of the perturbed
state from the deterministic one obeys ``e_{k+1} = (A^D - B^D H^D_{k[Ns]}) e_k + w_k``,
``e_j = 0``, hence

    W^o_{Ns|j} = (+)_{i=j}^{Ns-1} Phibar_[Ns](Ns, i+1) W                          (5.30)

with ``Phibar_[Ns](n2, n1) = (A^D - B^D H^D_{n2-1[Ns]}) ... (A^D - B^D H^D_{n1[Ns]})`` (5.31) (the
product is a state-transition matrix: later factors on the left).  The perturbation of the *last*
step enters with ``Phibar(Ns, Ns) = I``.  So W^o involves the **closed-loop** matrices, not only
``A^D``.  With the lookup (5.28), ``H^D_{k[Ns]} = H^D_{N_o-(Ns-k)}`` depends on the number of steps
to go ``m = Ns - k`` only; writing ``F_m = A^D - B^D H^D_{N_o-m}`` (``m = 1, 2, ...``) and

    Phi_0 = I,   Phi_h = F_1 F_2 ... F_h = Phi_{h-1} F_h,

(5.30) becomes ``W^o_{Ns|j} = (+)_{h=0}^{n-1} Phi_h W`` with ``n = Ns - j``: it depends on
``Ns - j`` only (Lemma 5.1, item 2), and horizon ``n + 1`` adds the single term ``Phi_n W`` to
horizon ``n`` (Lemma 5.1, items 1 and 3, since ``0 in W``).  Note that (5.9)/(5.11) write
``Phibar(Ns, k)`` for the perturbation ``w_k``; that is off by one (``w_k`` first enters
``x_{k+1}``), and (5.30) (``Phibar(Ns, i+1)``) is the correct form - it is what is implemented and
what the tests check against simulation of (5.6) under (5.27).

Inner stage, (5.12)-(5.15).  The inner control (5.8b) is open loop (it depends on ``x_0^i`` and
``r_N`` only), so the perturbations propagate through ``A^D`` alone:

    W^i_N = (+)_{k=Ns}^{N-1} (A^D)^{N-1-k} W = (+)_{h=0}^{N-Ns-1} (A^D)^h W         (5.15)

(powers ``0 .. N-Ns-1``; it depends on ``N - Ns`` only).

Dead-beat saturation.  The gains (5.4f) solve a *fixed-endpoint* problem: from any state at least
``c`` steps before ``Ns`` (``c`` = controllability index, 2 for the double integrator) the control
(5.27) reaches ``r_Ns`` exactly, so ``Phi_h = 0`` for ``h >= c`` (numerically ~1e-15) and
``W^o_{Ns|j} = W (+) F_1 W`` for every ``Ns - j >= 2``.  Lemma 5.1 holds (with equality), but the
PSSS does not keep growing with ``Ns`` as the text after Lemma 5.1 suggests.  Nothing here relies
on this: the code handles any closed loop (the tests also use generic, non-nilpotent ones).

PSSS / PSTS.  ``X^o_{Ns|j} = r_{Ns|j} (+) W^o_{Ns|j}`` (5.10)/(5.29) and
``X^i_N = r_N (+) W^i_N`` (5.14); see :func:`psss`, :func:`psts`.

How the optimisation uses them (exactly, with sets of the size of the problem)
------------------------------------------------------------------------------
* ``G^o (r_0^i - r_Ns) <= g^o`` of (P8)/(P-MPC) is ``r_0^i - r_Ns in W^o``: impose it in lifted form
  ``r_0^i - r_Ns = sum_h Phi_h w_h``, ``G_W w_h <= g_W`` (:meth:`MinkowskiSumOfMaps.lifted`).
* The vertex constraints (5.41), (5.44) and (5.24) see a vertex ``v`` only through its position
  ``C v`` (``D = C^T D_p C`` in (5.61a), ``|.|_p`` in (5.43)): (5.41) is affine in ``v`` and (5.44),
  (5.24) are convex in ``v``, so each holds for all of ``W^o`` (resp. ``W^i``) iff it holds at the
  vertices of the 2-D polygon ``C W^o`` (resp. ``C W^i``).  These polygons have few vertices
  (at most ``2 * 4 * n`` for a box ``W``) and are computed exactly
  (:class:`PSSSConstraints`, :class:`PSTSConstraints`).

Everything for ``N_s^max`` horizons is precomputed by :class:`PropagatedSets`.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from twostage import _validate as v
from twostage.errors import ConfigError, SolverError

__all__ = [
    "Polytope",
    "Zonotope",
    "MinkowskiSumOfMaps",
    "LiftedMembership",
    "PropagationTable",
    "PropagatedSets",
    "PSSSConstraints",
    "PSTSConstraints",
    "closed_loop_steps_to_go",
    "outer_transition_maps",
    "inner_transition_maps",
    "propagated_outer_set",
    "propagated_inner_set",
    "psss",
    "psts",
    "polygon_minkowski_sum",
]

_EPS = np.finfo(float).eps


# ============================================================================ small helpers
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
    each summand's vertex whose outgoing edge has the smallest angle.  Returns CCW vertices (m, 2).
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


# ============================================================================ Polytope
class Polytope:
    """Immutable convex polytope in ``R^d`` with V- and H-representations.

    Build it with ``Polytope(vertices)`` (any finite point set; the convex hull is taken),
    :meth:`from_halfspaces` (``G x <= g``, must be bounded and non-empty) or :meth:`box`.

    Attributes / shapes
    -------------------
    vertices : (nv, d) irredundant vertices.  For a 2-D polygon (full-dimensional in ``R^2``) they are
        in counter-clockwise order.  Vertices are rows of the input (no rounding) when built from
        points.
    H : tuple ``(G (m, d), g (m,))`` with unit-norm rows; ``x in P  <=>  G x <= g``.  For a
        lower-dimensional set the affine hull is described by pairs of opposite rows.
    dim : ambient dimension ``d``;  affine_dim : dimension of the affine hull (0..d).
    box_bounds : ``(lo, hi)`` if the polytope is an axis-aligned box (then H is exactly ``[I; -I]``),
        else ``None``.

    Methods ``contains`` and ``support`` are vectorised over rows of their argument.
    Minkowski sums and linear maps go through pairwise vertex sums and a re-hull: fine in low
    dimension and for few vertices; for the large propagated sets use :class:`MinkowskiSumOfMaps`.

    Lower-dimensional inputs: the points are expressed in an orthonormal basis of their affine hull
    (SVD, relative tolerance ``rtol``), the hull is taken there (monotone chain in 2-D, Qhull above,
    end points in 1-D) and mapped back.
    """

    __slots__ = ("_V", "_G", "_g", "_dim", "_adim", "_box", "_volume")

    def __init__(self, vertices, *, rtol: float = 1e-10) -> None:
        V = v.finite_array(vertices, "vertices")
        if V.ndim == 1:
            V = V[:, None]
        if V.ndim != 2 or V.shape[0] == 0 or V.shape[1] == 0:
            raise ConfigError(f"vertices: expected a non-empty (N, d) array, got shape {V.shape}")
        self._init_from_points(V, rtol)

    # ------------------------------------------------------------------ construction
    def _set(self, V, G, g, adim, box=None) -> None:
        self._V, self._G, self._g = _ro(V), _ro(np.asarray(G) + 0.0), _ro(np.asarray(g) + 0.0)
        self._dim = int(self._V.shape[1])
        self._adim = int(adim)
        self._box = None if box is None else (_ro(box[0]), _ro(box[1]))
        self._volume = None

    def _init_from_points(self, V: np.ndarray, rtol: float) -> None:
        N, d = V.shape
        c = V.mean(axis=0)
        Y0 = V - c
        scale = float(np.max(np.abs(Y0)))
        if scale == 0.0:
            self._set(V[:1], np.vstack([np.eye(d), -np.eye(d)]), np.concatenate([V[0], -V[0]]), 0)
            return
        if N > 1:
            _, s, Vt = np.linalg.svd(Y0, full_matrices=N < d)  # only Vt is needed: never an (N, N) U
            r = int(np.sum(s > rtol * scale * np.sqrt(N)))
        else:  # pragma: no cover - scale > 0 needs N > 1
            r, Vt = 0, np.eye(d)
        if r == d:
            U = np.eye(d)
            perp = np.zeros((0, d))
        else:
            U = Vt[:r].T              # (d, r) basis of the affine hull directions
            perp = Vt[r:]             # (d - r, d) normals of the affine hull
        Y = Y0 @ U                    # reduced coordinates (N, r)
        if r == 1:
            i_lo, i_hi = int(np.argmin(Y[:, 0])), int(np.argmax(Y[:, 0]))
            idx = np.array([i_lo, i_hi])
            normals = np.array([[-1.0], [1.0]])
        elif r == 2:
            H2 = _hull_2d(Y, rtol)
            # map hull points back to input rows (exact coordinates)
            idx = np.array([int(np.argmin(np.sum((Y - p) ** 2, axis=1))) for p in H2])
            P = Y[idx]
            E = np.roll(P, -1, axis=0) - P
            normals = np.column_stack([E[:, 1], -E[:, 0]])
            normals /= np.linalg.norm(normals, axis=1)[:, None]
        else:
            try:
                hull = ConvexHull(Y)
            except QhullError as exc:  # pragma: no cover - rank detection should prevent this
                raise SolverError(f"Qhull failed on a {r}-D point set: {exc}") from None
            idx = np.sort(hull.vertices)
            normals = _dedupe_rows(hull.equations[:, :-1], rtol=1e-9)
        # normals in ambient coordinates, snapped to exact zeros / +-1 where within round-off
        Gn = normals @ U.T if r < d else normals
        Gn = np.where(np.abs(Gn) < 1e-13, 0.0, Gn)
        Gn = np.where(np.abs(np.abs(Gn) - 1.0) < 1e-13, np.sign(Gn), Gn)
        Gn /= np.linalg.norm(Gn, axis=1)[:, None]
        if perp.shape[0]:
            Pp = np.where(np.abs(perp) < 1e-13, 0.0, perp)
            Pp = np.where(np.abs(np.abs(Pp) - 1.0) < 1e-13, np.sign(Pp), Pp)
            Pp /= np.linalg.norm(Pp, axis=1)[:, None]
            Gn = np.vstack([Gn, Pp, -Pp])
        Vv = V[idx]
        g = np.max(Vv @ Gn.T, axis=0)
        box = None
        if r == d and Vv.shape[0] == 2 ** d:
            lo, hi = Vv.min(axis=0), Vv.max(axis=0)
            tol = rtol * max(1.0, scale)
            at = (np.abs(Vv - lo) <= tol) | (np.abs(Vv - hi) <= tol)
            patterns = {tuple(row) for row in (np.abs(Vv - hi) <= tol)}
            if np.all(at) and len(patterns) == 2 ** d:
                box = (lo, hi)
                Gn = np.vstack([np.eye(d), -np.eye(d)])
                g = np.concatenate([hi, -lo])
        self._set(Vv, Gn, g, r, box)

    @classmethod
    def box(cls, half_widths, center=None) -> "Polytope":
        """Axis-aligned box ``{x : |x_i - c_i| <= h_i}``; ``half_widths`` (d,) >= 0, ``center`` (d,).

        Vertices (2^d of them for positive widths) and H-rep ``[I; -I] x <= [c + h; h - c]`` are exact.
        """
        h = v.vector(half_widths, "half_widths")
        if h.size == 0 or np.any(h < 0):
            raise ConfigError("half_widths: must be a non-empty vector of non-negative numbers")
        c = np.zeros_like(h) if center is None else v.vector(center, "center", h.size)
        d = h.size
        live = np.nonzero(h > 0)[0]
        corners = np.array(list(itertools.product((-1.0, 1.0), repeat=live.size))).reshape(-1, live.size)
        V = np.tile(c, (corners.shape[0], 1))
        V[:, live] += corners * h[live]
        if d == 2 and live.size == 2:
            V = V[[0, 2, 3, 1]]                 # CCW, like every 2-D polygon
        obj = cls.__new__(cls)
        obj._set(V, np.vstack([np.eye(d), -np.eye(d)]), np.concatenate([c + h, h - c]), live.size,
                 (c - h, c + h))
        return obj

    @classmethod
    def from_halfspaces(cls, G, g, *, tol: float = 1e-9) -> "Polytope":
        """Polytope ``{x : G x <= g}``; ``G`` (m, d), ``g`` (m,).  Must be non-empty and bounded.

        Vertices by :class:`scipy.spatial.HalfspaceIntersection` from the Chebyshev center (LP).  A
        set without interior (inscribed radius <= ``tol``) is reduced to its affine hull: implicit
        equalities are found by one LP per row and the enumeration is repeated in the reduced
        coordinates.  Axis-aligned boxes given by ``+-e_i`` rows are handled exactly.
        """
        G = v.matrix(G, "G")
        g = v.vector(g, "g", G.shape[0])
        d = G.shape[1]
        norms = np.linalg.norm(G, axis=1)
        zero = norms <= 1e-14 * max(1.0, float(np.max(norms, initial=0.0)))
        if np.any(g[zero] < -tol):
            raise ConfigError("G, g: the polytope is empty (a zero row with negative right-hand side)")
        G, g = G[~zero] / norms[~zero, None], g[~zero] / norms[~zero]
        if G.shape[0] == 0:
            raise ConfigError("G, g: the polyhedron is unbounded (no constraints)")
        # exact boxes: every row is +-e_i
        nz = np.abs(G) > 1e-15
        if np.all(nz.sum(axis=1) == 1):
            axis = np.argmax(nz, axis=1)
            sign = G[np.arange(G.shape[0]), axis]
            if np.all(np.abs(np.abs(sign) - 1.0) < 1e-15):
                hi = np.full(d, np.inf)
                lo = np.full(d, -np.inf)
                for a, s, b in zip(axis, sign, g):
                    if s > 0:
                        hi[a] = min(hi[a], b)
                    else:
                        lo[a] = max(lo[a], -b)
                if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
                    raise ConfigError("G, g: the polyhedron is unbounded")
                if np.any(lo > hi + tol):
                    raise ConfigError("G, g: the polytope is empty")
                hi = np.maximum(hi, lo)
                return cls.box(0.5 * (hi - lo), 0.5 * (hi + lo))
        return cls(_enumerate_vertices(G, g, tol))

    # ------------------------------------------------------------------ properties
    @property
    def vertices(self) -> np.ndarray:
        """(nv, d) irredundant vertices (CCW for 2-D polygons)."""
        return self._V

    @property
    def H(self) -> tuple[np.ndarray, np.ndarray]:
        """``(G, g)`` with ``x in P <=> G x <= g``, rows of unit norm; shapes (m, d), (m,)."""
        return self._G, self._g

    @property
    def dim(self) -> int:
        return self._dim

    @property
    def affine_dim(self) -> int:
        return self._adim

    @property
    def box_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        return self._box

    @property
    def is_box(self) -> bool:
        return self._box is not None

    @property
    def num_vertices(self) -> int:
        return int(self._V.shape[0])

    def __repr__(self) -> str:
        return (f"Polytope(dim={self._dim}, affine_dim={self._adim}, vertices={self.num_vertices}, "
                f"facets={self._G.shape[0]}{', box' if self.is_box else ''})")

    # ------------------------------------------------------------------ queries
    def contains(self, x, tol: float = 1e-9):
        """Membership ``G x <= g + tol``; ``x`` (d,) -> bool, (N, d) -> (N,) bool array."""
        X, single = _points(x, self._dim, "x")
        ok = np.all(X @ self._G.T <= self._g + tol, axis=1)
        return bool(ok[0]) if single else ok

    def contains_origin(self, tol: float = 1e-9) -> bool:
        return bool(np.all(self._g >= -tol))

    def support(self, direction):
        """Support function ``h_P(d) = max_{x in P} d^T x``; (d,) -> float, (N, d) -> (N,)."""
        D, single = _points(direction, self._dim, "direction")
        h = np.max(D @ self._V.T, axis=1)
        return float(h[0]) if single else h

    @property
    def volume(self) -> float:
        """Lebesgue measure in ``R^d`` (length in 1-D, area in 2-D); 0 for lower-dimensional sets."""
        if self._volume is None:
            if self._adim < self._dim:
                vol = 0.0
            elif self._dim == 1:
                vol = float(self._V.max() - self._V.min())
            elif self._dim == 2:
                P = self._V
                vol = 0.5 * abs(float(np.dot(P[:, 0], np.roll(P[:, 1], -1)) - np.dot(P[:, 1], np.roll(P[:, 0], -1))))
            else:
                vol = float(ConvexHull(self._V).volume)
            self._volume = vol
        return self._volume

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` per coordinate, each (d,)."""
        return self._V.min(axis=0), self._V.max(axis=0)

    # ------------------------------------------------------------------ operations
    def linear_map(self, M) -> "Polytope":
        """Image ``M P`` for ``M`` (q, d): vertices mapped, then re-hulled."""
        M = v.matrix(M, "M")
        if M.shape[1] != self._dim:
            raise ConfigError(f"M: expected {self._dim} columns, got shape {M.shape}")
        return Polytope(self._V @ M.T)

    def translate(self, t) -> "Polytope":
        t = v.vector(t, "t", self._dim)
        obj = Polytope.__new__(Polytope)
        box = None if self._box is None else (self._box[0] + t, self._box[1] + t)
        obj._set(self._V + t, self._G, self._g + self._G @ t, self._adim, box)
        return obj

    def minkowski_sum(self, other: "Polytope") -> "Polytope":
        """``P (+) Q`` by pairwise vertex sums and a re-hull (low dimension / few vertices only)."""
        if not isinstance(other, Polytope):
            raise ConfigError("other: must be a Polytope")
        if other.dim != self._dim:
            raise ConfigError(f"other: dimension {other.dim} differs from {self._dim}")
        if self._box is not None and other._box is not None:
            lo, hi = self._box[0] + other._box[0], self._box[1] + other._box[1]
            return Polytope.box(0.5 * (hi - lo), 0.5 * (hi + lo))
        if self._dim == 2 and self._adim == 2 and other._adim == 2:
            return Polytope(polygon_minkowski_sum([self._V, other._V]))
        S = (self._V[:, None, :] + other._V[None, :, :]).reshape(-1, self._dim)
        return Polytope(S)

    def project(self, dims) -> "Polytope":
        """Projection onto the coordinates ``dims`` (e.g. ``(0, 1)`` for the 2-D position)."""
        return self.linear_map(_projector(dims, self._dim))

    def equals(self, other: "Polytope", tol: float = 1e-8) -> bool:
        """Set equality up to ``tol`` (each contains the other's vertices)."""
        return bool(np.all(self.contains(other.vertices, tol)) and np.all(other.contains(self.vertices, tol)))


def _dedupe_rows(N: np.ndarray, rtol: float) -> np.ndarray:
    """Unique rows of (normalised) facet normals up to ``rtol`` (Qhull triangulates facets)."""
    N = N / np.linalg.norm(N, axis=1)[:, None]
    kept: list[np.ndarray] = []
    for row in N:
        if not kept or not np.any(np.all(np.abs(np.array(kept) - row) <= rtol, axis=1)):
            kept.append(row)
    return np.array(kept)


def _enumerate_vertices(G: np.ndarray, g: np.ndarray, tol: float) -> np.ndarray:
    """Vertices of the bounded, non-empty ``{x : G x <= g}`` (rows of ``G`` of unit norm)."""
    m, d = G.shape
    # boundedness and emptiness: bound every coordinate
    lo, hi = np.empty(d), np.empty(d)
    for i in range(d):
        for sgn in (1.0, -1.0):
            c = np.zeros(d)
            c[i] = -sgn
            res = _linprog(c, A_ub=G, b_ub=g, bounds=[(None, None)] * d)
            if res.status == 2:
                raise ConfigError("G, g: the polytope is empty")
            if res.status == 3:
                raise ConfigError("G, g: the polyhedron is unbounded")
            if res.status != 0:
                raise SolverError(f"bounding LP failed: {res.message}")
            if sgn > 0:
                hi[i] = res.x[i]
            else:
                lo[i] = res.x[i]
    if d == 1:
        return np.array([[lo[0]], [hi[0]]])
    # Chebyshev center
    c = np.zeros(d + 1)
    c[-1] = -1.0
    res = _linprog(c, A_ub=np.hstack([G, np.ones((m, 1))]), b_ub=g, bounds=[(None, None)] * d + [(0, None)])
    if res.status != 0:
        raise SolverError(f"Chebyshev-center LP failed: {res.message}")
    center, radius = res.x[:d], float(res.x[-1])
    scale = max(1.0, float(np.max(hi - lo)))
    if radius > tol * scale:
        try:
            hs = HalfspaceIntersection(np.hstack([G, -g[:, None]]), center)
        except QhullError as exc:  # pragma: no cover
            raise SolverError(f"halfspace intersection failed: {exc}") from None
        pts = hs.intersections
        return pts[np.all(np.isfinite(pts), axis=1)]
    # no interior: find the implicit equalities and recurse on the affine hull
    gap = np.empty(m)
    for i in range(m):
        r = _linprog(G[i], A_ub=G, b_ub=g, bounds=[(None, None)] * d)
        if r.status != 0:
            raise SolverError(f"implicit-equality LP failed: {r.message}")
        gap[i] = g[i] - r.fun
    eq = gap <= 4.0 * tol * scale
    if not np.any(eq):  # thin but full-dimensional: enumerate anyway
        hs = HalfspaceIntersection(np.hstack([G, -g[:, None]]), center)
        return hs.intersections
    E, e = G[eq], g[eq]
    xp = np.linalg.lstsq(E, e, rcond=None)[0]
    _, s, Vt = np.linalg.svd(E)
    rank = int(np.sum(s > 1e-10 * s[0]))
    Nb = Vt[rank:].T                          # (d, r) null-space basis
    if Nb.shape[1] == 0:
        return xp[None, :]
    # project xp onto the face (least-squares solution already satisfies E x = e for consistent data)
    Gr, gr = G[~eq] @ Nb, g[~eq] - G[~eq] @ xp
    nr = np.linalg.norm(Gr, axis=1)
    keep = nr > 1e-12
    Y = _enumerate_vertices(Gr[keep] / nr[keep, None], gr[keep] / nr[keep], tol)
    return xp + Y @ Nb.T


# ============================================================================ Zonotope
class Zonotope:
    """Zonotope ``Z = {c + G xi : xi in [-1, 1]^k}``; ``center`` (d,), ``generators`` (d, k).

    Support function in closed form ``h_Z(h) = c^T h + sum_i |g_i^T h|``; linear maps and Minkowski
    sums are exact (generators mapped / concatenated).  :meth:`polygon` gives the exact 2-D projection
    in ``O(k log k)`` (generators sorted by angle; no hull of the ``2^k`` sign combinations).
    Membership uses an LP (HiGHS).
    """

    __slots__ = ("_c", "_Gen")

    def __init__(self, center, generators) -> None:
        c = v.vector(center, "center")
        Gen = v.finite_array(generators, "generators")
        if Gen.ndim == 1 and Gen.size == 0:
            Gen = np.zeros((c.size, 0))
        if Gen.ndim != 2 or Gen.shape[0] != c.size:
            raise ConfigError(f"generators: expected shape ({c.size}, k), got {Gen.shape}")
        self._c, self._Gen = _ro(c), _ro(Gen)

    @classmethod
    def from_box(cls, half_widths, center=None) -> "Zonotope":
        h = v.vector(half_widths, "half_widths")
        if np.any(h < 0):
            raise ConfigError("half_widths: must be non-negative")
        c = np.zeros_like(h) if center is None else v.vector(center, "center", h.size)
        return cls(c, np.diag(h)[:, h > 0])

    @property
    def center(self) -> np.ndarray:
        return self._c

    @property
    def generators(self) -> np.ndarray:
        """(d, k)."""
        return self._Gen

    @property
    def dim(self) -> int:
        return int(self._c.size)

    @property
    def num_generators(self) -> int:
        return int(self._Gen.shape[1])

    def __repr__(self) -> str:
        return f"Zonotope(dim={self.dim}, generators={self.num_generators})"

    def support(self, direction):
        """``c^T h + sum |G^T h|``; (d,) -> float, (N, d) -> (N,)."""
        D, single = _points(direction, self.dim, "direction")
        h = D @ self._c + np.sum(np.abs(D @ self._Gen), axis=1)
        return float(h[0]) if single else h

    def linear_map(self, M) -> "Zonotope":
        M = v.matrix(M, "M")
        if M.shape[1] != self.dim:
            raise ConfigError(f"M: expected {self.dim} columns, got shape {M.shape}")
        return Zonotope(M @ self._c, M @ self._Gen)

    def translate(self, t) -> "Zonotope":
        return Zonotope(self._c + v.vector(t, "t", self.dim), self._Gen)

    def minkowski_sum(self, other: "Zonotope") -> "Zonotope":
        if not isinstance(other, Zonotope) or other.dim != self.dim:
            raise ConfigError("other: must be a Zonotope of the same dimension")
        return Zonotope(self._c + other._c, np.hstack([self._Gen, other._Gen]))

    def project(self, dims) -> "Zonotope":
        return self.linear_map(_projector(dims, self.dim))

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        r = np.sum(np.abs(self._Gen), axis=1)
        return self._c - r, self._c + r

    def polygon_vertices(self, dims=(0, 1), rtol: float = 1e-12) -> np.ndarray:
        """Exact CCW vertices (m, 2) of the projection ``C Z`` (``dims`` indices or a (2, d) matrix).

        Generators are oriented into the upper half plane, sorted by angle; the boundary is
        ``c - sum g_i`` followed by the edges ``2 g_(1) .. 2 g_(k), -2 g_(1) .. -2 g_(k)``.
        """
        C = _projector(dims, self.dim)
        if C.shape[0] != 2:
            raise ConfigError(f"dims: need a 2-D projection, got {C.shape[0]} rows")
        c2 = C @ self._c
        P = (C @ self._Gen).T                      # (k, 2)
        if P.shape[0]:
            scale = float(np.max(np.abs(P)))
            P = P[np.max(np.abs(P), axis=1) > rtol * scale] if scale > 0 else P[:0]
        if P.shape[0] == 0:
            return c2[None, :]
        flip = (P[:, 1] < 0) | ((P[:, 1] == 0) & (P[:, 0] < 0))
        P = np.where(flip[:, None], -P, P)
        order = np.argsort(np.arctan2(P[:, 1], P[:, 0]), kind="stable")
        E = 2.0 * np.vstack([P[order], -P[order]])
        start = c2 - P.sum(axis=0)
        trace = start + np.vstack([np.zeros((1, 2)), np.cumsum(E, axis=0)[:-1]])
        return _hull_2d(trace, rtol)

    def polygon(self, dims=(0, 1)) -> Polytope:
        """The projection ``C Z`` as a 2-D :class:`Polytope` (exact vertices)."""
        return Polytope(self.polygon_vertices(dims))

    def contains(self, x, tol: float = 1e-7):
        """Membership by an LP (Chebyshev distance <= ``tol``); (d,) -> bool, (N, d) -> (N,)."""
        X, single = _points(x, self.dim, "x")
        k = self.num_generators
        dist = _lifted_distance_inf(np.asarray(self._Gen), np.asarray(self._c), None, None,
                                    -np.ones(k), np.ones(k), X)
        ok = dist <= tol
        return bool(ok[0]) if single else ok

    def to_polytope(self, max_generators: int = 14) -> Polytope:
        """Explicit hull of the ``2^k`` sign combinations (small ``k`` only; for tests)."""
        k = self.num_generators
        if k > max_generators:
            raise ConfigError(f"max_generators: {k} generators give 2^{k} points; raise the limit explicitly")
        if k == 0:
            return Polytope(self._c[None, :])
        S = np.array(list(itertools.product((-1.0, 1.0), repeat=k)))
        return Polytope(self._c + S @ self._Gen.T)

    def as_sum_of_maps(self) -> "MinkowskiSumOfMaps":
        """``c (+) (+)_i g_i [-1, 1]`` as a :class:`MinkowskiSumOfMaps` over the segment ``[-1, 1]``."""
        seg = Polytope.box([1.0])
        maps = [self._Gen[:, i:i + 1] for i in range(self.num_generators)]
        return MinkowskiSumOfMaps(maps, seg, offset=self._c, dim=self.dim)


# ============================================================================ implicit sums
@dataclass(frozen=True, eq=False)
class LiftedMembership:
    """Lifted (exact, polynomial-size) description of ``S = offset (+) (+)_{k<K} M_k W``.

    ``x in S``  <=>  there is ``w = (w_0, ..., w_{K-1})`` in ``R^{K dw}`` with::

        x = offset + M @ w,      G_W @ w_k <= g_W   for every block k,

    where ``M = [M_0, ..., M_{K-1}]`` is (d, K dw).  For a box ``W`` the block constraints are the
    simple bounds ``w_lo <= w_k <= w_hi`` (:attr:`w_bounds`).  In (P8)/(P-MPC) use
    ``x = r_0^i - r_Ns`` and make the ``w_k`` decision variables (CasADi/IPOPT or cvxpy).

    Attributes
    ----------
    M : (d, K*dw);  offset : (d,);  G_W : (mW, dw);  g_W : (mW,);  K, dw : ints.
    w_bounds : ``(lo, hi)`` each (dw,) if ``W`` is a box, else ``None``.
    """

    M: np.ndarray
    offset: np.ndarray
    G_W: np.ndarray
    g_W: np.ndarray
    K: int
    dw: int
    w_bounds: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def dim(self) -> int:
        return int(self.M.shape[0])

    @property
    def num_variables(self) -> int:
        return self.K * self.dw

    def G_block(self, sparse: bool = False):
        """Block-diagonal ``kron(I_K, G_W)``, (K mW, K dw): all block constraints as ``G_block w <= g_block``."""
        Gb = sp.kron(sp.identity(self.K), sp.csr_matrix(self.G_W), format="csr")
        return Gb if sparse else Gb.toarray()

    def g_block(self) -> np.ndarray:
        """(K mW,) right-hand side matching :meth:`G_block`."""
        return np.tile(self.g_W, self.K)

    def bounds_block(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Tiled ``(lo, hi)``, each (K dw,), for a box ``W``; else ``None``."""
        if self.w_bounds is None:
            return None
        return np.tile(self.w_bounds[0], self.K), np.tile(self.w_bounds[1], self.K)

    def point(self, w) -> np.ndarray:
        """``offset + M w`` for ``w`` (K dw,) (or (K, dw))."""
        w = np.asarray(w, dtype=float).reshape(-1)
        if w.size != self.num_variables:
            raise ConfigError(f"w: expected {self.num_variables} entries, got {w.size}")
        return self.offset + self.M @ w

    def w_feasible(self, w, tol: float = 1e-9) -> bool:
        """All blocks ``w_k`` in ``W`` (up to ``tol``)."""
        w = np.asarray(w, dtype=float).reshape(self.K, self.dw)
        return bool(np.all(w @ self.G_W.T <= self.g_W + tol))

    def distance_inf(self, x) -> np.ndarray:
        """Chebyshev distance from each row of ``x`` (N, d) (or one (d,)) to ``S``, by LP."""
        X, single = _points(x, self.dim, "x")
        if self.w_bounds is not None:
            lo, hi = self.bounds_block()
            d = _lifted_distance_inf(self.M, self.offset, None, None, lo, hi, X)
        else:
            d = _lifted_distance_inf(self.M, self.offset, self.G_block(), self.g_block(), None, None, X)
        return float(d[0]) if single else d

    def contains(self, x, tol: float = 1e-7):
        """Membership via the lifted LP; (d,) -> bool, (N, d) -> (N,) bool."""
        d = self.distance_inf(x)
        return bool(d <= tol) if np.ndim(d) == 0 else d <= tol


class MinkowskiSumOfMaps:
    """``S = offset (+) M_0 W (+) ... (+) M_{K-1} W`` for a polytope ``W`` in ``R^dw``, kept implicit.

    Parameters
    ----------
    maps : sequence of K matrices (d, dw) or an array (K, d, dw); may be empty (then ``S = {offset}``,
        give ``dim``).
    W : :class:`Polytope` (V- and H-rep used).
    offset : (d,) translation (default 0).

    Exact operations without enumerating facets of ``S``: :meth:`support` (``sum_k h_W(M_k^T d)``),
    :meth:`polygon_vertices` (2-D projection by merging the edge sequences of the K small polygons
    ``C M_k W``), :meth:`lifted` (membership with the ``w_k`` as variables) and :meth:`contains` (LP on
    the lifted form).  :meth:`to_polytope` builds the explicit hull (small K only, for tests).
    """

    __slots__ = ("_maps", "_W", "_offset")

    def __init__(self, maps, W: Polytope, *, offset=None, dim: int | None = None) -> None:
        if not isinstance(W, Polytope):
            raise ConfigError("W: must be a Polytope")
        dw = W.dim
        arr = np.asarray(maps, dtype=float) if len(maps) else None
        if arr is None:
            if dim is None:
                dim = dw if offset is None else int(np.size(offset))
            arr = np.zeros((0, int(dim), dw))
        else:
            arr = v.finite_array(arr, "maps")
            if arr.ndim != 3 or arr.shape[2] != dw:
                raise ConfigError(f"maps: expected K matrices of shape (d, {dw}), got array shape {arr.shape}")
            if dim is not None and arr.shape[1] != dim:
                raise ConfigError(f"maps: expected {dim} rows, got {arr.shape[1]}")
        d = arr.shape[1]
        off = np.zeros(d) if offset is None else v.vector(offset, "offset", d)
        self._maps, self._W, self._offset = _ro(arr), W, _ro(off)

    # ------------------------------------------------------------------ properties
    @property
    def maps(self) -> np.ndarray:
        """(K, d, dw)."""
        return self._maps

    @property
    def W(self) -> Polytope:
        return self._W

    @property
    def offset(self) -> np.ndarray:
        return self._offset

    @property
    def dim(self) -> int:
        return int(self._maps.shape[1])

    @property
    def num_terms(self) -> int:
        return int(self._maps.shape[0])

    def __repr__(self) -> str:
        return f"MinkowskiSumOfMaps(dim={self.dim}, terms={self.num_terms}, W={self._W!r})"

    # ------------------------------------------------------------------ queries
    def support(self, direction):
        """``h_S(d) = offset^T d + sum_k max_{v in vert W} (M_k^T d)^T v``; (d,) -> float, (N, d) -> (N,)."""
        D, single = _points(direction, self.dim, "direction")
        h = D @ self._offset
        if self.num_terms:
            T = np.einsum("kij,ni->nkj", self._maps, D)                 # (N, K, dw) = M_k^T d
            h = h + np.max(T @ self._W.vertices.T, axis=2).sum(axis=1)
        return float(h[0]) if single else h

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` (each (d,)) from the support function in ``+-e_i``."""
        E = np.eye(self.dim)
        return -self.support(-E), self.support(E)

    def lifted(self) -> LiftedMembership:
        """The lifted membership data (see :class:`LiftedMembership`)."""
        K, d, dw = self._maps.shape
        M = np.transpose(self._maps, (1, 0, 2)).reshape(d, K * dw)
        G, g = self._W.H
        wb = self._W.box_bounds
        return LiftedMembership(_ro(M), self._offset, G, g, K, dw, wb)

    def contains(self, x, tol: float = 1e-7):
        """Membership by an LP on the lifted form; (d,) -> bool, (N, d) -> (N,) bool."""
        return self.lifted().contains(x, tol)

    def term_polygons(self, dims=(0, 1)) -> list[np.ndarray]:
        """CCW vertices of the K small polygons ``C M_k W`` (each (m_k, 2))."""
        C = _projector(dims, self.dim)
        if C.shape[0] != 2:
            raise ConfigError(f"dims: need a 2-D projection, got {C.shape[0]} rows")
        Vw = self._W.vertices
        return [_hull_2d(Vw @ (C @ Mk).T) for Mk in self._maps]

    def polygon_vertices(self, dims=(0, 1)) -> np.ndarray:
        """Exact CCW vertices (m, 2) of the 2-D projection ``C S`` (``dims`` indices or (2, d) matrix)."""
        C = _projector(dims, self.dim)
        polys = self.term_polygons(C) + [(C @ self._offset)[None, :]]
        return polygon_minkowski_sum(polys)

    def polygon(self, dims=(0, 1)) -> Polytope:
        return Polytope(self.polygon_vertices(dims))

    # ------------------------------------------------------------------ operations
    def linear_map(self, M) -> "MinkowskiSumOfMaps":
        M = v.matrix(M, "M")
        if M.shape[1] != self.dim:
            raise ConfigError(f"M: expected {self.dim} columns, got shape {M.shape}")
        maps = np.einsum("ij,kjl->kil", M, self._maps)
        return MinkowskiSumOfMaps(list(maps), self._W, offset=M @ self._offset, dim=M.shape[0])

    def translate(self, t) -> "MinkowskiSumOfMaps":
        t = v.vector(t, "t", self.dim)
        return MinkowskiSumOfMaps(list(self._maps), self._W, offset=self._offset + t, dim=self.dim)

    def minkowski_sum(self, other: "MinkowskiSumOfMaps") -> "MinkowskiSumOfMaps":
        """Concatenate the maps (both sums must be over the same ``W`` object)."""
        if not isinstance(other, MinkowskiSumOfMaps) or other.W is not self._W or other.dim != self.dim:
            raise ConfigError("other: must be a MinkowskiSumOfMaps over the same W and of the same dimension")
        return MinkowskiSumOfMaps(list(self._maps) + list(other._maps), self._W,
                                  offset=self._offset + other._offset, dim=self.dim)

    def to_zonotope(self) -> Zonotope:
        """Exact zonotope form when ``W`` is a box (generators ``M_k diag(h_W)``)."""
        if not self._W.is_box:
            raise ConfigError("W: to_zonotope needs a box W")
        lo, hi = self._W.box_bounds
        cw, hw = 0.5 * (lo + hi), 0.5 * (hi - lo)
        c = self._offset + np.einsum("kij,j->i", self._maps, cw) if self.num_terms else self._offset
        gens = [Mk * hw for Mk in self._maps]
        Gen = np.hstack(gens)[:, np.tile(hw > 0, self.num_terms)] if gens else np.zeros((self.dim, 0))
        return Zonotope(c, Gen)

    def to_polytope(self, max_points: int = 200_000) -> Polytope:
        """Explicit hull by repeated pairwise vertex sums with re-hulling (small K only; for tests)."""
        P = Polytope(self._offset[None, :])
        for Mk in self._maps:
            T = Polytope(self._W.vertices @ Mk.T)
            if P.num_vertices * T.num_vertices > max_points:
                raise ConfigError(f"max_points: explicit hull needs more than {max_points} candidate points")
            P = P.minkowski_sum(T)
        return P


# ============================================================================ propagation
def closed_loop_steps_to_go(Ad, Bd, H) -> np.ndarray:
    """Closed-loop factors by steps to go, ``F_m = A^D - B^D H^D_{N_o-m}``, m = 1..N_o; (N_o, n, n).

    ``H`` is the (N_o, m_u, n) gain sequence ``H^D_0 .. H^D_{N_o-1}`` of (5.4f) computed with boundary
    time ``N_o`` (e.g. ``twostage.linear.discrete.DiscreteLQ(...).H``).  By (5.28) the outer-stage factor
    applied at time ``k`` for switching time ``Ns`` is ``F_{Ns-k}``.
    """
    Ad = v.matrix(Ad, "Ad")
    n = Ad.shape[0]
    Bd = v.matrix(Bd, "Bd")
    if Bd.shape[0] != n:
        raise ConfigError(f"Bd: expected {n} rows, got {Bd.shape[0]}")
    H = v.finite_array(H, "H")
    if H.ndim != 3 or H.shape[1:] != (Bd.shape[1], n):
        raise ConfigError(f"H: expected shape (N_o, {Bd.shape[1]}, {n}), got {H.shape}")
    return Ad[None] - np.einsum("ij,kjl->kil", Bd, H[::-1])


def _factors(closed_loop, count: int, name: str) -> np.ndarray:
    """(count, n, n) factors F_1..F_count from a single matrix or a steps-to-go sequence."""
    arr = v.finite_array(closed_loop, name)
    if arr.ndim == 2:
        if arr.shape[0] != arr.shape[1]:
            raise ConfigError(f"{name}: must be square, got shape {arr.shape}")
        return np.broadcast_to(arr, (count,) + arr.shape)
    if arr.ndim != 3 or arr.shape[1] != arr.shape[2]:
        raise ConfigError(f"{name}: expected an (n, n) matrix or an (M, n, n) steps-to-go sequence, got {arr.shape}")
    if arr.shape[0] < count:
        raise ConfigError(f"{name}: need at least {count} steps-to-go factors, got {arr.shape[0]}")
    return arr[:count]


def outer_transition_maps(closed_loop, horizon: int) -> np.ndarray:
    """``Phi_0 = I, Phi_h = F_1 ... F_h`` for ``h = 0..horizon-1``; (horizon, n, n).

    ``Phi_h = Phibar_[Ns](Ns, Ns-h)`` of (5.31): the map of the perturbation applied ``h + 1`` steps
    before switching.  ``closed_loop`` is either the steps-to-go sequence ``F_m`` (M >= horizon-1,
    n, n) from :func:`closed_loop_steps_to_go` or one (n, n) matrix used for every step (e.g. ``A^D``
    for the open-loop variant, which is *not* (5.30) unless ``H = 0``).
    """
    horizon = _int(horizon, "horizon")
    arr = np.asarray(closed_loop, dtype=float)
    n = arr.shape[-1]
    F = _factors(closed_loop, max(horizon - 1, 0), "closed_loop")
    out = np.empty((horizon, n, n))
    if horizon:
        out[0] = np.eye(n)
    for h in range(1, horizon):
        out[h] = out[h - 1] @ F[h - 1]
    return out


def inner_transition_maps(Ad, horizon: int) -> np.ndarray:
    """``(A^D)^h`` for ``h = 0..horizon-1``; (horizon, n, n) - the maps of (5.15)."""
    Ad = v.matrix(Ad, "Ad")
    if Ad.shape[0] != Ad.shape[1]:
        raise ConfigError(f"Ad: must be square, got shape {Ad.shape}")
    return outer_transition_maps(Ad, horizon)


def _check_W(W, n: int) -> Polytope:
    if isinstance(W, Zonotope):
        raise ConfigError("W: give a Polytope (e.g. Polytope.box(half_widths))")
    if not isinstance(W, Polytope):
        raise ConfigError("W: must be a Polytope")
    if W.dim != n:
        raise ConfigError(f"W: dimension {W.dim} differs from the state dimension {n}")
    if not W.contains_origin():
        raise ConfigError("W: must contain the origin (assumption after (5.7))")
    return W


def propagated_outer_set(closed_loop, W: Polytope, horizon: int) -> MinkowskiSumOfMaps:
    """``W^o_{Ns|j} = (+)_{i=j}^{Ns-1} Phibar_[Ns](Ns, i+1) W`` (5.30) with ``horizon = Ns - j``.

    By Lemma 5.1 the set depends on ``Ns - j`` only; it is ``(+)_{h=0}^{horizon-1} Phi_h W`` with
    ``Phi_h`` from :func:`outer_transition_maps`.  ``closed_loop``: see there.
    """
    maps = outer_transition_maps(closed_loop, horizon)
    n = np.asarray(closed_loop).shape[-1]
    return MinkowskiSumOfMaps(list(maps), _check_W(W, n), dim=n)


def propagated_inner_set(Ad, W: Polytope, horizon: int) -> MinkowskiSumOfMaps:
    """``W^i_N = (+)_{k=Ns}^{N-1} (A^D)^{N-1-k} W`` (5.15) with ``horizon = N - Ns``."""
    maps = inner_transition_maps(Ad, horizon)
    n = np.asarray(Ad).shape[-1]
    return MinkowskiSumOfMaps(list(maps), _check_W(W, n), dim=n)


def psss(r_Ns, W_o: MinkowskiSumOfMaps) -> MinkowskiSumOfMaps:
    """Predicted set of switching states ``X^o_{Ns|j} = r_{Ns|j} (+) W^o_{Ns|j}`` (5.10)/(5.29)."""
    return W_o.translate(r_Ns)


def psts(r_N, W_i: MinkowskiSumOfMaps) -> MinkowskiSumOfMaps:
    """Predicted set of terminal states ``X^i_N = r_N (+) W^i_N`` (5.14)."""
    return W_i.translate(r_N)


def _position_weight(D, C: np.ndarray, name: str = "D") -> np.ndarray:
    """``D_p`` with ``D = C^T D_p C`` (D only weighs the projected coordinates), else ConfigError."""
    n = C.shape[1]
    D = v.matrix(D, name, (n, n))
    Dp = C @ D @ C.T
    if np.max(np.abs(C.T @ Dp @ C - D)) > 1e-12 * max(1.0, float(np.max(np.abs(D)))):
        raise ConfigError(f"{name}: must only weigh the position coordinates (D = C^T D_p C), "
                          "otherwise the 2-D position polygon is not enough")
    return Dp


@dataclass(frozen=True, eq=False)
class PSSSConstraints:
    """What (P8)/(P-MPC(Ns)) need from the PSSS ``X^o_{Ns|j} = r_{Ns|j} (+) W^o_{Ns|j}`` (5.29).

    * ``lifted`` - :class:`LiftedMembership` of ``W^o_{Ns|j}`` for ``G^o (r_0^i - r_Ns) <= g^o``:
      ``r_0^i - r_Ns = lifted.M @ w`` with ``w_h in W``.  Block ``h`` is the perturbation
      ``w_{Ns-1-h}`` (applied ``h + 1`` steps before switching).
    * ``position_vertices`` (m, 2) - CCW vertices of the position polygon ``C W^o_{Ns|j}``.  The
      vertex constraints (5.41) ``(r_Ns + v_k - r_s)^T D r_s >= 0`` and (5.44)
      ``|x_j|_p^2 >= |r_Ns + v_k|_p^2`` over the 4-D vertices ``v_k`` are equivalent to the same
      constraints over these m points (``D`` and ``|.|_p`` see positions only).
    * ``vertices_full`` (m, n) - the same points padded with zero velocity, usable verbatim in the
      thesis's 4-D formulas (they are *not* vertices of ``W^o``; see above).
    * ``position_polygon`` - the polygon as a 2-D :class:`Polytope` (H-rep via ``.H``).
    """

    horizon: int
    lifted: LiftedMembership
    position_vertices: np.ndarray
    vertices_full: np.ndarray
    position_polygon: Polytope
    position_projector: np.ndarray

    def separation_residuals(self, r_Ns, r_s, D) -> np.ndarray:
        """(5.41) left-hand sides ``(r_Ns + v_k - r_s)^T D r_s`` (feasible iff all >= 0); (m,)."""
        C = self.position_projector
        Dp = _position_weight(D, C)
        r_Ns = v.vector(r_Ns, "r_Ns", C.shape[1])
        r_s = v.vector(r_s, "r_s", C.shape[1])
        n_s = Dp @ (C @ r_s)
        return (C @ (r_Ns - r_s)) @ n_s + self.position_vertices @ n_s

    def ball_residuals(self, r_Ns, x_j) -> np.ndarray:
        """(5.44) ``|x_j|_p^2 - |r_Ns + v_k|_p^2`` (feasible iff all >= 0); (m,)."""
        C = self.position_projector
        r_Ns = v.vector(r_Ns, "r_Ns", C.shape[1])
        x_j = v.vector(x_j, "x_j", C.shape[1])
        P = C @ r_Ns + self.position_vertices
        return float(np.sum((C @ x_j) ** 2)) - np.sum(P ** 2, axis=1)


@dataclass(frozen=True, eq=False)
class PSTSConstraints:
    """What (P7)/(P8) need from the PSTS ``X^i_N = r_N (+) W^i_N`` (5.14).

    ``position_vertices`` (m, 2): CCW vertices of ``C W^i_N``; (5.24) ``|r_N + v_k|_D^2 <= d_2^2`` over
    the 4-D vertices is equivalent to the same constraint over these points.  ``vertices_full``: the
    same padded with zero velocity.  ``lifted``: membership of ``W^i_N`` (block ``h`` is ``w_{N-1-h}``).
    """

    horizon: int
    lifted: LiftedMembership
    position_vertices: np.ndarray
    vertices_full: np.ndarray
    position_polygon: Polytope
    position_projector: np.ndarray

    def target_residuals(self, r_N, D, d2: float) -> np.ndarray:
        """(5.24) ``d_2^2 - |r_N + v_k|_D^2`` (feasible iff all >= 0); (m,)."""
        C = self.position_projector
        Dp = _position_weight(D, C)
        r_N = v.vector(r_N, "r_N", C.shape[1])
        P = C @ r_N + self.position_vertices
        return float(d2) ** 2 - np.einsum("ki,ij,kj->k", P, Dp, P)


class PropagationTable:
    """The sums ``S_h = (+)_{i=0}^{h-1} Phi_i W`` for every horizon ``h = 0..N_max``, built incrementally.

    ``Phi_0 = I`` and ``Phi_i = Phi_{i-1} F_i``; horizon ``h + 1`` adds the single term ``Phi_h W`` to
    horizon ``h``.  Stored per horizon: the lifted map stack (a view of one (n, N_max dw) array), the
    exact position polygon (CCW vertices, ``polygon_{h+1} = polygon_h (+) C Phi_h W`` by edge
    merging) and the interval hull (support values in ``+-e_i``).  No 4-D facet is ever enumerated.

    Parameters
    ----------
    closed_loop : (n, n) matrix or (M, n, n) steps-to-go sequence ``F_1, F_2, ...`` (M >= N_max-1).
    W : :class:`Polytope` in ``R^n`` containing the origin.
    N_max : largest horizon.
    position_dims : coordinates of the position (default ``(0, 1)``) or a (2, n) matrix ``C``.
    """

    def __init__(self, closed_loop, W: Polytope, N_max: int, *, position_dims=(0, 1)) -> None:
        N_max = _int(N_max, "N_max", 0)
        arr = np.asarray(closed_loop, dtype=float)
        if arr.ndim not in (2, 3):
            raise ConfigError(f"closed_loop: expected (n, n) or (M, n, n), got shape {arr.shape}")
        n = arr.shape[-1]
        self.W = _check_W(W, n)
        self.N_max, self.n, self.dw = N_max, n, W.dim
        self.C = _ro(_projector(position_dims, n, "position_dims"))
        if self.C.shape[0] != 2:
            raise ConfigError(f"position_dims: need 2 position coordinates, got {self.C.shape[0]}")
        maps = outer_transition_maps(closed_loop, N_max)                # (N_max, n, n)
        self.maps = _ro(maps)
        self._M_all = _ro(np.transpose(maps, (1, 0, 2)).reshape(n, N_max * self.dw))
        Vw = W.vertices
        polys = [np.zeros((1, 2))]
        lo = [np.zeros(n)]
        hi = [np.zeros(n)]
        for h in range(N_max):
            term = _hull_2d(Vw @ (self.C @ maps[h]).T)
            polys.append(_ro(polygon_minkowski_sum([polys[-1], term])))
            img = Vw @ maps[h].T
            lo.append(lo[-1] + img.min(axis=0))
            hi.append(hi[-1] + img.max(axis=0))
        self._polys = polys
        self._lo, self._hi = _ro(lo), _ro(hi)

    def _h(self, horizon) -> int:
        return _int(horizon, "horizon", 0, self.N_max)

    def set(self, horizon: int) -> MinkowskiSumOfMaps:
        h = self._h(horizon)
        return MinkowskiSumOfMaps(list(self.maps[:h]), self.W, dim=self.n)

    def lifted(self, horizon: int) -> LiftedMembership:
        h = self._h(horizon)
        G, g = self.W.H
        return LiftedMembership(self._M_all[:, : h * self.dw], _ro(np.zeros(self.n)), G, g, h, self.dw,
                                self.W.box_bounds)

    def polygon_vertices(self, horizon: int) -> np.ndarray:
        """(m, 2) CCW vertices of ``C S_h``."""
        return self._polys[self._h(horizon)]

    def polygon(self, horizon: int) -> Polytope:
        return Polytope(self.polygon_vertices(horizon))

    def interval_hull(self, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        h = self._h(horizon)
        return self._lo[h], self._hi[h]

    def support(self, horizon: int, direction):
        return self.set(horizon).support(direction)

    def _vertices_full(self, P2: np.ndarray) -> np.ndarray:
        # points x with C x = p and zero components orthogonal to the position coordinates
        return P2 @ np.linalg.pinv(self.C).T


class PropagatedSets:
    """Precomputed propagated sets for the robust denied-area controller (Sections 5.3-5.4).

    * outer: ``W^o`` (5.30) for every horizon ``n = Ns - j`` in ``0..N_max`` (Lemma 5.1: it depends on
      ``Ns - j`` only), built from the closed-loop factors ``F_m = A^D - B^D H^D_{N_o-m}``;
    * inner: ``W^i`` (5.15) for every inner horizon ``N - Ns`` in ``0..inner_max`` (powers of ``A^D``).

    Parameters
    ----------
    W : :class:`Polytope` in ``R^n`` containing the origin (e.g. ``Polytope.box([0.1] * 4)``, (5.62)).
    N_max : largest outer horizon (``N_s^max`` for ``j = 0``).
    closed_loop : steps-to-go factors (M >= N_max-1, n, n) (:func:`closed_loop_steps_to_go`), or one (n, n)
        matrix for a time-invariant loop.  Use :meth:`from_lq` to take them from a
        :class:`twostage.linear.discrete.DiscreteLQ`.
    Ad : (n, n) ``A^D`` for the inner stage.
    inner_max : largest inner horizon (default ``N_max``).
    position_dims : position coordinates (default ``(0, 1)``) or a (2, n) matrix.
    """

    def __init__(self, W: Polytope, N_max: int, *, closed_loop, Ad, inner_max: int | None = None,
                 position_dims=(0, 1)) -> None:
        N_max = _int(N_max, "N_max", 0)
        Ad = v.matrix(Ad, "Ad")
        inner_max = N_max if inner_max is None else _int(inner_max, "inner_max", 0)
        self.outer = PropagationTable(closed_loop, W, N_max, position_dims=position_dims)
        if self.outer.n != Ad.shape[0]:
            raise ConfigError(f"Ad: expected shape ({self.outer.n}, {self.outer.n}), got {Ad.shape}")
        self.inner = PropagationTable(Ad, W, inner_max, position_dims=position_dims)
        self.W, self.N_max, self.inner_max, self.Ad = W, N_max, inner_max, _ro(Ad)

    @classmethod
    def from_lq(cls, lq, W: Polytope, N_max: int, *, inner_max: int | None = None,
                position_dims=(0, 1)) -> "PropagatedSets":
        """Take ``A^D, B^D, H^D`` from a ``DiscreteLQ`` (needs ``lq.N_o >= N_max``)."""
        if lq.N_o < N_max:
            raise ConfigError(f"N_max: {N_max} exceeds the LQ boundary time N_o = {lq.N_o}")
        F = closed_loop_steps_to_go(lq.Ad, lq.Bd, lq.H)
        return cls(W, N_max, closed_loop=F, Ad=lq.Ad, inner_max=inner_max, position_dims=position_dims)

    # ------------------------------------------------------------------ sets
    def outer_set(self, horizon: int) -> MinkowskiSumOfMaps:
        """``W^o_{Ns|j}`` with ``horizon = Ns - j`` (5.30)."""
        return self.outer.set(horizon)

    def outer_set_at(self, Ns: int, j: int) -> MinkowskiSumOfMaps:
        """``W^o_{Ns|j}`` by (Ns, j); equals :meth:`outer_set` ``(Ns - j)`` (Lemma 5.1, item 2)."""
        Ns, j = _int(Ns, "Ns", 0), _int(j, "j", 0)
        if j > Ns:
            raise ConfigError(f"j: must be <= Ns = {Ns}, got {j}")
        return self.outer_set(Ns - j)

    def inner_set(self, horizon: int) -> MinkowskiSumOfMaps:
        """``W^i_N`` with ``horizon = N - Ns`` (5.15)."""
        return self.inner.set(horizon)

    def psss_constraints(self, horizon: int) -> PSSSConstraints:
        """Constraint data of the PSSS for ``horizon = Ns - j`` ((P8), (P-MPC(Ns)))."""
        t = self.outer
        P2 = t.polygon_vertices(horizon)
        return PSSSConstraints(int(horizon), t.lifted(horizon), P2, _ro(t._vertices_full(P2)),
                               Polytope(P2), t.C)

    def psts_constraints(self, horizon: int) -> PSTSConstraints:
        """Constraint data of the PSTS for ``horizon = N - Ns`` ((P7), (P8))."""
        t = self.inner
        P2 = t.polygon_vertices(horizon)
        return PSTSConstraints(int(horizon), t.lifted(horizon), P2, _ro(t._vertices_full(P2)),
                               Polytope(P2), t.C)

    def psss(self, r_Ns, horizon: int) -> MinkowskiSumOfMaps:
        """``X^o_{Ns|j} = r_{Ns|j} (+) W^o_{Ns|j}`` (5.29), ``horizon = Ns - j``."""
        return psss(r_Ns, self.outer_set(horizon))

    def psts(self, r_N, horizon: int) -> MinkowskiSumOfMaps:
        """``X^i_N = r_N (+) W^i_N`` (5.14), ``horizon = N - Ns``."""
        return psts(r_N, self.inner_set(horizon))
