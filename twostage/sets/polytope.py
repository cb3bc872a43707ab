"""Convex polytopes with both representations (:class:`Polytope`): V (irredundant vertices) and H
(``G x <= g``, unit-norm rows), lower-dimensional sets included.  Low dimension only (pairwise vertex
sums and Qhull); large Minkowski sums are kept implicit in :mod:`twostage.sets.sums`.
"""
from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from twostage import values as v
from twostage.errors import ConfigError, SolverError
from twostage.sets.geometry import _hull_2d, _linprog, _points, _projector, _ro, polygon_minkowski_sum

__all__ = ["Polytope"]


#: Boxes up to this many non-degenerate coordinates list their vertices when built (as always).
_EAGER_BOX_DIM = 10
#: :attr:`Polytope.vertices` of a box with more non-degenerate coordinates is refused (2^20 rows).
MAX_LISTED_BOX_DIM = 20


class Polytope:
    """Immutable convex polytope in ``R^d`` with V- and H-representations.

    Build it with ``Polytope(vertices)`` (any finite point set; the convex hull is taken),
    :meth:`from_halfspaces` (``G x <= g``, must be bounded and non-empty) or :meth:`box`.

    Parameters
    ----------
    vertices : array_like, shape (n, d)
        Any finite point set; the polytope is its convex hull.
    rtol : float
        Relative tolerance of the affine-hull detection (SVD) and of the hull.

    Attributes
    ----------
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

    __slots__ = ("_V", "_G", "_g", "_dim", "_adim", "_box", "_volume", "_Z")

    def __init__(self, vertices, *, rtol: float = 1e-10) -> None:
        V = v.finite_array(vertices, "vertices")
        if V.ndim == 1:
            V = V[:, None]
        if V.ndim != 2 or V.shape[0] == 0 or V.shape[1] == 0:
            raise ConfigError(f"vertices: expected a non-empty (N, d) array, got shape {V.shape}")
        self._init_from_points(V, rtol)

    # ------------------------------------------------------------------ construction
    def _set(self, V, G, g, adim, box=None, zonotope=None) -> None:
        """``V`` None: the vertices of a box are listed only when asked for (:attr:`vertices`)."""
        self._V = None if V is None else _ro(V)
        self._G, self._g = _ro(np.asarray(G) + 0.0), _ro(np.asarray(g) + 0.0)
        self._dim = int(self._G.shape[1])
        self._adim = int(adim)
        self._box = None if box is None else (_ro(box[0]), _ro(box[1]))
        if zonotope is None and self._box is not None:
            lo, hi = self._box
            live = hi - lo > 0
            zonotope = (0.5 * (lo + hi), np.diag(0.5 * (hi - lo))[:, live])
        self._Z = None if zonotope is None else (_ro(zonotope[0]), _ro(zonotope[1]))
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

        Parameters
        ----------
        half_widths : (d,) non-negative half-widths ``h``.
        center : (d,) center ``c`` (default 0).

        Returns
        -------
        Polytope
        """
        h = v.vector(half_widths, "half_widths")
        if h.size == 0 or np.any(h < 0):
            raise ConfigError("half_widths: must be a non-empty vector of non-negative numbers")
        c = np.zeros_like(h) if center is None else v.vector(center, "center", h.size)
        d = h.size
        live = np.nonzero(h > 0)[0]
        obj = cls.__new__(cls)
        obj._set(None, np.vstack([np.eye(d), -np.eye(d)]), np.concatenate([c + h, h - c]), live.size,
                 (c - h, c + h), (c, np.diag(h)[:, live]))
        if live.size <= _EAGER_BOX_DIM:
            obj._V = _ro(obj._box_vertices(np.arange(2 ** live.size)))
        return obj

    def _box_vertices(self, index) -> np.ndarray:
        """Rows ``index`` of the box's vertex list (the sign patterns of ``itertools.product((-1, 1),
        repeat=k)`` over its ``k`` non-degenerate coordinates, CCW for a 2-D box), computed from the
        indices' bits without listing the ``2^k`` vertices."""
        c, Gz = self._Z                       # the box's own centre and half-widths (exact: V = c +- h)
        h = np.abs(Gz).sum(axis=1)
        live = np.nonzero(h > 0)[0]
        k = live.size
        idx = np.asarray(index, dtype=np.int64).reshape(-1)
        if self._dim == 2 and k == 2:
            idx = np.array([0, 2, 3, 1])[idx]
        bits = (idx[:, None] >> np.arange(k - 1, -1, -1, dtype=np.int64)[None, :]) & 1
        V = np.tile(c, (idx.size, 1))
        V[:, live] += (2.0 * bits - 1.0) * h[live]
        return V

    def vertex_rows(self, index) -> np.ndarray:
        """``vertices[index]`` (an array of row indices), for a box without listing its ``2^k`` vertices.

        Parameters
        ----------
        index : int array
            Row indices in ``[0, num_vertices)``.

        Returns
        -------
        (len(index), d) array
        """
        if self._V is not None:
            return np.array(self._V[np.asarray(index, dtype=np.int64)])
        return self._box_vertices(index)

    @property
    def zonotope_form(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(c, G)`` with ``P = {c + G xi : |xi|_inf <= 1}`` when the polytope is known to be a zonotope
        (a box, or :meth:`twostage.sets.Zonotope.to_polytope`), else None.  Linear images and Minkowski
        sums of zonotopes stay zonotopes, whose 2-D (3-D) shadows have O(generators) (O(generators^2))
        vertices: :class:`twostage.sets.PropagationTable` uses this instead of the vertices."""
        return self._Z

    @classmethod
    def from_halfspaces(cls, G, g, *, tol: float = 1e-9) -> "Polytope":
        """Polytope ``{x : G x <= g}``; ``G`` (m, d), ``g`` (m,).  Must be non-empty and bounded.

        Vertices by :class:`scipy.spatial.HalfspaceIntersection` from the Chebyshev center (LP).  A
        set without interior (inscribed radius <= ``tol``) is reduced to its affine hull: implicit
        equalities are found by one LP per row and the enumeration is repeated in the reduced
        coordinates.  Axis-aligned boxes given by ``+-e_i`` rows are handled exactly.

        Parameters
        ----------
        G : (m, d) array; g : (m,) array.
        tol : inscribed-radius threshold below which the set is treated as lower-dimensional.

        Returns
        -------
        Polytope

        Raises
        ------
        ConfigError : the set is empty or unbounded.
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
        """(nv, d) irredundant vertices (CCW for 2-D polygons).

        A box lists its ``2^k`` vertices only here (on first use); more than ``2^MAX_LISTED_BOX_DIM`` is a
        ConfigError (use :meth:`vertex_rows`, :attr:`zonotope_form`, :meth:`support`).
        """
        if self._V is None:
            k = int(np.count_nonzero(self._box[1] > self._box[0]))
            if k > MAX_LISTED_BOX_DIM:
                raise ConfigError(f"W: a box with {k} non-degenerate coordinates has 2^{k} vertices; they are not "
                                  f"listed above 2^{MAX_LISTED_BOX_DIM} (use its zonotope form)")
            self._V = _ro(self._box_vertices(np.arange(2 ** k)))
        return self._V

    @property
    def H(self) -> tuple[np.ndarray, np.ndarray]:
        """``(G, g)`` with ``x in P <=> G x <= g``, rows of unit norm; shapes (m, d), (m,)."""
        return self._G, self._g

    @property
    def dim(self) -> int:
        """The ambient dimension ``d``."""
        return self._dim

    @property
    def affine_dim(self) -> int:
        """The dimension of the affine hull (0..d)."""
        return self._adim

    @property
    def box_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(lo, hi)`` if the polytope is an axis-aligned box, else None."""
        return self._box

    @property
    def is_box(self) -> bool:
        """Whether the polytope is an axis-aligned box."""
        return self._box is not None

    @property
    def num_vertices(self) -> int:
        """The number of (irredundant) vertices."""
        if self._V is None:
            return 2 ** int(np.count_nonzero(self._box[1] > self._box[0]))
        return int(self._V.shape[0])

    def __repr__(self) -> str:
        return (f"Polytope(dim={self._dim}, affine_dim={self._adim}, vertices={self.num_vertices}, "
                f"facets={self._G.shape[0]}{', box' if self.is_box else ''})")

    # ------------------------------------------------------------------ queries
    def contains(self, x, tol: float = 1e-9):
        """Membership ``G x <= g + tol``; ``x`` (d,) -> bool, (N, d) -> (N,) bool array.

        Parameters
        ----------
        x : (d,) point or (N, d) points.
        tol : slack of the inequalities.

        Returns
        -------
        bool or (N,) bool array
        """
        X, single = _points(x, self._dim, "x")
        ok = np.all(X @ self._G.T <= self._g + tol, axis=1)
        return bool(ok[0]) if single else ok

    def contains_origin(self, tol: float = 1e-9) -> bool:
        """Whether ``0 in P`` (up to ``tol``)."""
        return bool(np.all(self._g >= -tol))

    def support(self, direction):
        """Support function ``h_P(d) = max_{x in P} d^T x``; (d,) -> float, (N, d) -> (N,).

        Parameters
        ----------
        direction : (d,) or (N, d).

        Returns
        -------
        float or (N,) array
        """
        D, single = _points(direction, self._dim, "direction")
        if self._Z is not None:
            c, Gz = self._Z
            h = D @ c + np.abs(D @ Gz).sum(axis=1)
        else:
            h = np.max(D @ self._V.T, axis=1)
        return float(h[0]) if single else h

    @property
    def volume(self) -> float:
        """Lebesgue measure in ``R^d`` (length in 1-D, area in 2-D); 0 for lower-dimensional sets."""
        if self._volume is None:
            if self._adim < self._dim:
                vol = 0.0
            elif self._box is not None:
                vol = float(np.prod(self._box[1] - self._box[0]))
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
        if self._box is not None:
            return self._box[0].copy(), self._box[1].copy()
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    # ------------------------------------------------------------------ operations
    def linear_map(self, M) -> "Polytope":
        """Image ``M P`` for ``M`` (q, d): vertices mapped, then re-hulled.

        Parameters
        ----------
        M : (q, d) array.

        Returns
        -------
        Polytope in ``R^q``
        """
        M = v.matrix(M, "M")
        if M.shape[1] != self._dim:
            raise ConfigError(f"M: expected {self._dim} columns, got shape {M.shape}")
        return Polytope(self.vertices @ M.T)

    def translate(self, t) -> "Polytope":
        """``P + t`` for ``t`` (d,) (exact: no re-hull)."""
        t = v.vector(t, "t", self._dim)
        obj = Polytope.__new__(Polytope)
        box = None if self._box is None else (self._box[0] + t, self._box[1] + t)
        Z = None if self._Z is None else (self._Z[0] + t, self._Z[1])
        obj._set(None if self._V is None else self._V + t, self._G, self._g + self._G @ t, self._adim, box, Z)
        return obj

    def minkowski_sum(self, other: "Polytope") -> "Polytope":
        """``P (+) Q`` by pairwise vertex sums and a re-hull (low dimension / few vertices only).

        Parameters
        ----------
        other : Polytope of the same dimension.

        Returns
        -------
        Polytope
        """
        if not isinstance(other, Polytope):
            raise ConfigError("other: must be a Polytope")
        if other.dim != self._dim:
            raise ConfigError(f"other: dimension {other.dim} differs from {self._dim}")
        if self._box is not None and other._box is not None:
            lo, hi = self._box[0] + other._box[0], self._box[1] + other._box[1]
            return Polytope.box(0.5 * (hi - lo), 0.5 * (hi + lo))
        if self._dim == 2 and self._adim == 2 and other._adim == 2:
            return Polytope(polygon_minkowski_sum([self.vertices, other.vertices]))
        S = (self.vertices[:, None, :] + other.vertices[None, :, :]).reshape(-1, self._dim)
        return Polytope(S)

    def project(self, dims) -> "Polytope":
        """Projection onto the coordinates ``dims`` (e.g. ``(0, 1)`` for the 2-D position).

        Parameters
        ----------
        dims : tuple of coordinate indices, or a (q, d) matrix.

        Returns
        -------
        Polytope
        """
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
