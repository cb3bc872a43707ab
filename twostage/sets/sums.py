"""Minkowski sums kept implicit: zonotopes (:class:`Zonotope`, sums of segments) and sums of linear
images of one polytope (:class:`MinkowskiSumOfMaps`) with their lifted membership form
(:class:`LiftedMembership`).

The facet count of the 4-D propagated sets grows like ``K^3`` (hundreds of thousands for ``K = 30``):
these classes never enumerate it.  Support functions are closed forms, 2-D projections are exact (edge
sequences merged by angle) and membership is an LP on the lifted form.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from twostage import values as v
from twostage.errors import ConfigError
from twostage.sets.geometry import _hull_2d, _lifted_distance_inf, _points, _projector, _ro, polygon_minkowski_sum
from twostage.sets.polytope import Polytope

__all__ = ["Zonotope", "LiftedMembership", "MinkowskiSumOfMaps", "image_shadow"]


def _zonotope_points_3d(c: np.ndarray, G: np.ndarray, rtol: float = 1e-12) -> np.ndarray:
    """A set of points of the 3-D zonotope ``{c + G xi : |xi|_inf <= 1}`` that contains its vertices.

    Every vertex lies on a facet spanned by (at least) two generators ``g_i, g_j``: with the normal
    ``d = g_i x g_j`` the facet is ``c + sum_{l out} sign(g_l^T d) g_l + Z_in`` where ``Z_in`` is the
    2-D zonotope of the generators in the facet's plane (``|g_l^T d|`` at round-off); its vertices are
    taken exactly (:meth:`Zonotope.polygon_vertices` in the plane).  ``O(k^3)`` for ``k`` generators,
    no ``2^k`` sign enumeration.
    """
    if G.shape[1]:
        scale = float(np.max(np.abs(G)))
        G = G[:, np.max(np.abs(G), axis=0) > rtol * scale] if scale > 0 else G[:, :0]
    k = G.shape[1]
    if k == 0:
        return c[None, :]
    if k == 1 or np.linalg.matrix_rank(G, tol=1e-9 * float(np.max(np.abs(G)))) < 3:
        # flat: the zonotope lies in a plane (or on a line); its 2-D shadow in that plane is exact
        U = np.linalg.svd(G, full_matrices=True)[0][:, :2]
        poly = Zonotope(np.zeros(2), U.T @ G).polygon_vertices((0, 1))
        return c + poly @ U.T
    norms = np.linalg.norm(G, axis=0)
    pts = []
    for i in range(k):
        for j in range(i + 1, k):
            d = np.cross(G[:, i], G[:, j])
            nd = float(np.linalg.norm(d))
            if nd <= 1e-9 * norms[i] * norms[j]:
                continue                                   # parallel: not a facet pair
            d /= nd
            proj = d @ G
            inplane = np.abs(proj) <= 1e-9 * norms
            out = ~inplane
            U = np.linalg.svd(G[:, inplane], full_matrices=True)[0][:, :2]
            poly = Zonotope(np.zeros(2), U.T @ G[:, inplane]).polygon_vertices((0, 1)) @ U.T
            for sgn in (1.0, -1.0):
                base = c + G[:, out] @ (sgn * np.sign(proj[out]))
                pts.append(base + poly)
    return np.vstack(pts)


def image_shadow(W: Polytope, M) -> np.ndarray:
    """The vertices of ``M W`` for a (p, n) map ``M``, p = 2 (CCW) or 3, exactly.

    A zonotope ``W`` (:attr:`Polytope.zonotope_form`: a box, or a zonotope's polytope) stays a zonotope:
    its image is ``{M c + M G xi}``, whose 2-D shadow has at most ``2 k`` vertices (``k`` generators) and
    3-D shadow ``O(k^2)``; no vertex of ``W`` is listed.  A general polytope maps its vertices.

    Parameters
    ----------
    W : Polytope
    M : (p, n) array, p in {2, 3}

    Returns
    -------
    (m, p) array
    """
    M = np.asarray(M, dtype=float)
    Z = W.zonotope_form
    if M.shape[0] == 2:
        if Z is not None:
            return Zonotope(M @ Z[0], M @ Z[1]).polygon_vertices((0, 1))
        return _hull_2d(W.vertices @ M.T)
    pts = _zonotope_points_3d(M @ Z[0], M @ Z[1]) if Z is not None else W.vertices @ M.T
    return np.asarray(Polytope(pts, rtol=1e-10).vertices, dtype=float)


class Zonotope:
    """Zonotope ``Z = {c + G xi : xi in [-1, 1]^k}``; ``center`` (d,), ``generators`` (d, k).

    Support function in closed form ``h_Z(h) = c^T h + sum_i |g_i^T h|``; linear maps and Minkowski
    sums are exact (generators mapped / concatenated).  :meth:`polygon` gives the exact 2-D projection
    in ``O(k log k)`` (generators sorted by angle; no hull of the ``2^k`` sign combinations).
    Membership uses an LP (HiGHS).

    Parameters
    ----------
    center : array_like, shape (d,)
        The centre ``c``.
    generators : array_like, shape (d, k)
        The generators ``g_i`` as columns (``k = 0`` is the point ``{c}``).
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
        """The box ``{x : |x_i - c_i| <= h_i}`` (one generator per positive half-width)."""
        h = v.vector(half_widths, "half_widths")
        if np.any(h < 0):
            raise ConfigError("half_widths: must be non-negative")
        c = np.zeros_like(h) if center is None else v.vector(center, "center", h.size)
        return cls(c, np.diag(h)[:, h > 0])

    @property
    def center(self) -> np.ndarray:
        """The center ``c``, (d,)."""
        return self._c

    @property
    def generators(self) -> np.ndarray:
        """(d, k)."""
        return self._Gen

    @property
    def dim(self) -> int:
        """The dimension ``d``."""
        return int(self._c.size)

    @property
    def num_generators(self) -> int:
        """The number ``k`` of generators."""
        return int(self._Gen.shape[1])

    def __repr__(self) -> str:
        return f"Zonotope(dim={self.dim}, generators={self.num_generators})"

    def support(self, direction):
        """``c^T h + sum |G^T h|``; (d,) -> float, (N, d) -> (N,)."""
        D, single = _points(direction, self.dim, "direction")
        h = D @ self._c + np.sum(np.abs(D @ self._Gen), axis=1)
        return float(h[0]) if single else h

    def linear_map(self, M) -> "Zonotope":
        """The image ``M Z`` for ``M`` (q, d) (exact)."""
        M = v.matrix(M, "M")
        if M.shape[1] != self.dim:
            raise ConfigError(f"M: expected {self.dim} columns, got shape {M.shape}")
        return Zonotope(M @ self._c, M @ self._Gen)

    def translate(self, t) -> "Zonotope":
        """``Z + t`` for ``t`` (d,)."""
        return Zonotope(self._c + v.vector(t, "t", self.dim), self._Gen)

    def minkowski_sum(self, other: "Zonotope") -> "Zonotope":
        """``Z (+) other`` (generators concatenated)."""
        if not isinstance(other, Zonotope) or other.dim != self.dim:
            raise ConfigError("other: must be a Zonotope of the same dimension")
        return Zonotope(self._c + other._c, np.hstack([self._Gen, other._Gen]))

    def project(self, dims) -> "Zonotope":
        """The projection onto the coordinates ``dims`` (or by a (q, d) matrix)."""
        return self.linear_map(_projector(dims, self.dim))

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)``, each (d,): ``c -+ sum_i |g_i|``."""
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
        P = Polytope(self._c + S @ self._Gen.T)
        P._Z = (self._c, self._Gen)            # it is known to be this zonotope (Polytope.zonotope_form)
        return P

    def as_sum_of_maps(self) -> "MinkowskiSumOfMaps":
        """``c (+) (+)_i g_i [-1, 1]`` as a :class:`MinkowskiSumOfMaps` over the segment ``[-1, 1]``."""
        seg = Polytope.box([1.0])
        maps = [self._Gen[:, i:i + 1] for i in range(self.num_generators)]
        return MinkowskiSumOfMaps(maps, seg, offset=self._c, dim=self.dim)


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
        """The dimension ``d`` of the set."""
        return int(self.M.shape[0])

    @property
    def num_variables(self) -> int:
        """The number ``K dw`` of lifted variables."""
        return self.K * self.dw

    def G_block(self, sparse: bool = False):
        """Block-diagonal ``kron(I_K, G_W)``, (K mW, K dw): all block constraints as ``G_block w <= g_block``.

        Parameters
        ----------
        sparse : return a ``scipy.sparse`` CSR matrix instead of a dense array.

        Returns
        -------
        (K mW, K dw) array or sparse matrix
        """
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
        """The polytope ``W``."""
        return self._W

    @property
    def offset(self) -> np.ndarray:
        """The translation, (d,)."""
        return self._offset

    @property
    def dim(self) -> int:
        """The dimension ``d`` of the set."""
        return int(self._maps.shape[1])

    @property
    def num_terms(self) -> int:
        """The number ``K`` of terms."""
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
            Z = self._W.zonotope_form
            if Z is not None:                                            # closed form: no vertex list
                h = h + (T @ Z[0]).sum(axis=1) + np.abs(T @ Z[1]).sum(axis=(1, 2))
            else:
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
        return [image_shadow(self._W, C @ Mk) for Mk in self._maps]

    def polygon_vertices(self, dims=(0, 1)) -> np.ndarray:
        """Exact CCW vertices (m, 2) of the 2-D projection ``C S`` (``dims`` indices or (2, d) matrix)."""
        C = _projector(dims, self.dim)
        polys = self.term_polygons(C) + [(C @ self._offset)[None, :]]
        return polygon_minkowski_sum(polys)

    def polygon(self, dims=(0, 1)) -> Polytope:
        """The 2-D projection ``C S`` as a :class:`Polytope` (exact vertices)."""
        return Polytope(self.polygon_vertices(dims))

    # ------------------------------------------------------------------ operations
    def linear_map(self, M) -> "MinkowskiSumOfMaps":
        """The image ``M S`` for ``M`` (q, d) (maps and offset multiplied)."""
        M = v.matrix(M, "M")
        if M.shape[1] != self.dim:
            raise ConfigError(f"M: expected {self.dim} columns, got shape {M.shape}")
        maps = np.einsum("ij,kjl->kil", M, self._maps)
        return MinkowskiSumOfMaps(list(maps), self._W, offset=M @ self._offset, dim=M.shape[0])

    def translate(self, t) -> "MinkowskiSumOfMaps":
        """``S + t`` for ``t`` (d,)."""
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
