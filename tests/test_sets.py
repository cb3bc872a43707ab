"""Tests of :mod:`twostage.sets`: polytopes, zonotopes, implicit Minkowski sums and the
propagated perturbation sets of Chapter 5 ((5.10), (5.14), (5.15), (5.30), Lemma 5.1).

Independent references used here: explicit Qhull hulls of all vertex sums / sign combinations,
LP membership in the V-representation (convex combinations), brute-force sampling, and
simulation of the perturbed dynamics (5.6) under the controls (5.27) and (5.8b).
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from twostage.errors import ConfigError
from twostage.linear.discrete import DiscreteLQ
from twostage.linear.lti import discretize_zoh, double_integrator
from twostage.sets import (
    LiftedMembership,
    MinkowskiSumOfMaps,
    Polytope,
    PropagatedSets,
    PropagationTable,
    Zonotope,
    closed_loop_steps_to_go,
    inner_transition_maps,
    outer_transition_maps,
    polygon_minkowski_sum,
    propagated_inner_set,
    propagated_outer_set,
    psss,
    psts,
)

TS = 0.1
D_THESIS = np.diag([1.0, 1.0, 0.0, 0.0])        # (5.61a)


# ----------------------------------------------------------------------------- helpers
def same_point_set(A, B, tol=1e-9) -> bool:
    A, B = np.atleast_2d(A), np.atleast_2d(B)
    if A.shape != B.shape:
        return False
    dist = np.linalg.norm(A[:, None, :] - B[None, :, :], axis=2)
    return bool(np.all(dist.min(axis=1) <= tol) and np.all(dist.min(axis=0) <= tol))


def signed_area(P) -> float:
    return 0.5 * float(np.dot(P[:, 0], np.roll(P[:, 1], -1)) - np.dot(P[:, 1], np.roll(P[:, 0], -1)))


def vrep_contains(V, x) -> bool:
    """Independent membership: x is a convex combination of the rows of V (LP)."""
    n = V.shape[0]
    A_eq = np.vstack([V.T, np.ones((1, n))])
    b_eq = np.concatenate([x, [1.0]])
    res = linprog(np.zeros(n), A_eq=A_eq, b_eq=b_eq, bounds=[(0, None)] * n, method="highs")
    return res.status == 0


def unit_dirs(rng, n, d):
    D = rng.normal(size=(n, d))
    return D / np.linalg.norm(D, axis=1)[:, None]


def explicit_hull(maps, W: Polytope) -> np.ndarray:
    """All sums of vertex images, reduced by Qhull after each term (independent of the package)."""
    pts = np.zeros((1, maps[0].shape[0]))
    for Mk in maps:
        S = (pts[:, None, :] + (W.vertices @ Mk.T)[None, :, :]).reshape(-1, pts.shape[1])
        try:
            pts = S[ConvexHull(S).vertices]
        except Exception:       # lower-dimensional partial sums: keep everything
            pts = np.unique(np.round(S, 14), axis=0)
    return pts


@pytest.fixture(scope="module")
def thesis_lq():
    s = double_integrator(2)
    return DiscreteLQ.from_continuous(s.A, s.B, np.eye(4), np.eye(2), TS, 40)


@pytest.fixture(scope="module")
def W_box():
    return Polytope.box([0.1] * 4)


def random_W(seed=0) -> Polytope:
    """A non-box polytope in R^4 with the origin in its interior."""
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(9, 4)) * np.array([0.1, 0.08, 0.12, 0.05])
    P = np.vstack([P, -0.5 * P[:3], [[0.1, 0.0, 0.0, 0.0]]])
    W = Polytope(P)
    assert W.contains_origin() and W.affine_dim == 4 and not W.is_box
    return W


# ============================================================================ hand-checked cases
class TestHandChecked:
    def test_unit_square(self):
        S = Polytope([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [1, 0.5]])
        assert S.num_vertices == 4 and S.is_box and S.affine_dim == 2
        assert same_point_set(S.vertices, [[0, 0], [1, 0], [1, 1], [0, 1]])
        assert signed_area(S.vertices) > 0                      # CCW
        G, g = S.H
        assert G.shape == (4, 2)
        assert same_point_set(np.column_stack([G, g]), [[1, 0, 1], [0, 1, 1], [-1, 0, 0], [0, -1, 0]], 0)
        assert S.volume == pytest.approx(1.0)
        assert S.support([1, 1]) == pytest.approx(2.0)
        assert S.support([-1, 0]) == pytest.approx(0.0)
        np.testing.assert_allclose(S.support(np.array([[1, 1], [-1, -1], [2, -1]])), [2, 0, 2])
        np.testing.assert_array_equal(S.contains(np.array([[0.5, 0.5], [1.0, 1.0], [1.01, 0.5], [-0.01, 0]])),
                                      [True, True, False, False])
        assert S.contains([0.2, 0.9]) is True

    def test_triangle(self):
        T = Polytope([[0, 0], [1, 0], [0, 1], [0.2, 0.2]])
        assert T.num_vertices == 3 and not T.is_box
        assert T.volume == pytest.approx(0.5)
        assert T.support([1, 1]) == pytest.approx(1.0)
        assert T.support([-1, -1]) == pytest.approx(0.0)
        G, g = T.H
        assert G.shape == (3, 2)
        # hypotenuse facet x + y <= 1 with unit normal
        i = int(np.argmax(G @ [1, 1]))
        np.testing.assert_allclose(G[i], [2 ** -0.5, 2 ** -0.5])
        assert g[i] == pytest.approx(2 ** -0.5)
        assert T.contains([0.5, 0.5]) and not T.contains([0.51, 0.5])

    def test_square_plus_triangle(self):
        S = Polytope.box([0.5, 0.5], [0.5, 0.5])
        T = Polytope([[0, 0], [1, 0], [0, 1]])
        M = S.minkowski_sum(T)
        assert same_point_set(M.vertices, [[0, 0], [2, 0], [2, 1], [1, 2], [0, 2]])
        assert M.volume == pytest.approx(3.5)
        assert signed_area(M.vertices) > 0
        rng = np.random.default_rng(1)
        D = rng.normal(size=(50, 2))
        np.testing.assert_allclose(M.support(D), S.support(D) + T.support(D), atol=1e-12)
        # the generic (pairwise sums + hull) path agrees with the edge-merge path
        M2 = Polytope((S.vertices[:, None] + T.vertices[None]).reshape(-1, 2))
        assert M2.equals(M, 1e-12)

    def test_segment_1d(self):
        L = Polytope([[0.0], [2.0], [1.0]])
        assert L.dim == 1 and L.affine_dim == 1 and L.num_vertices == 2
        assert same_point_set(L.vertices, [[0.0], [2.0]])
        assert L.volume == pytest.approx(2.0)
        assert L.support([1.0]) == 2.0 and L.support([-1.0]) == 0.0
        np.testing.assert_array_equal(L.contains(np.array([[1.5], [2.0], [2.1], [-0.1]])), [True, True, False, False])
        L2 = Polytope.from_halfspaces([[1.0], [-2.0]], [2.0, 0.0])
        assert L2.equals(L, 1e-12)
        L3 = Polytope.from_halfspaces([[1.0], [-1.0], [3.0]], [2.0, 0.0, 9.0])      # redundant row
        assert L3.equals(L, 1e-9)

    def test_segment_in_plane(self):
        L = Polytope([[0, 0], [1, 1], [3, 3], [2, 2]])
        assert L.affine_dim == 1 and L.volume == 0.0
        assert same_point_set(L.vertices, [[0, 0], [3, 3]])
        assert L.contains([1.5, 1.5]) and not L.contains([1.5, 1.6]) and not L.contains([3.1, 3.1])

    def test_flat_square_in_3d(self):
        V = np.array([[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1], [0.5, 0.5, 1]])
        F = Polytope(V)
        assert F.dim == 3 and F.affine_dim == 2 and F.num_vertices == 4 and F.volume == 0.0
        np.testing.assert_array_equal(F.contains(np.array([[0.5, 0.5, 1.0], [0.5, 0.5, 1.01], [1.2, 0.5, 1.0]])),
                                      [True, False, False])
        assert F.support([0, 0, 1]) == pytest.approx(1.0) and F.support([0, 0, -1]) == pytest.approx(-1.0)
        assert F.support([1, 1, 0]) == pytest.approx(2.0)
        F2 = Polytope.from_halfspaces(*F.H)
        assert F2.equals(F, 1e-9) and F2.affine_dim == 2

    def test_flat_triangle_from_halfspaces(self):
        # {x + y + z = 1, x, y, z >= 0}: no interior, found by the implicit-equality LPs
        G = [[1, 1, 1], [-1, -1, -1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]]
        T = Polytope.from_halfspaces(G, [1, -1, 0, 0, 0])
        assert T.affine_dim == 2 and same_point_set(T.vertices, np.eye(3), 1e-9)
        # a single point
        P = Polytope.from_halfspaces([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1]], [1, -1, 2, -2, 5])
        assert P.affine_dim == 0 and same_point_set(P.vertices, [[1, 2]], 1e-9)

    def test_boxes_exact(self):
        # (5.62)-(5.63): the thesis's W
        G = np.vstack([np.eye(4), -np.eye(4)])[[0, 4, 1, 5, 2, 6, 3, 7]]
        W = Polytope.from_halfspaces(G, 0.1 * np.ones(8))
        assert W.is_box and W.num_vertices == 16
        assert set(np.unique(W.vertices)) == {-0.1, 0.1}
        Gw, gw = W.H
        np.testing.assert_array_equal(Gw, np.vstack([np.eye(4), -np.eye(4)]))
        np.testing.assert_array_equal(gw, 0.1 * np.ones(8))
        # a box given by its corners is recognised and gets the exact H-rep
        Wv = Polytope(W.vertices)
        assert Wv.is_box
        np.testing.assert_array_equal(Wv.H[0], Gw)
        B = Polytope.box([1, 0, 2], center=[1, 1, 1])
        assert B.affine_dim == 2 and B.num_vertices == 4
        assert B.contains([1.5, 1.0, 2.5]) and not B.contains([1.5, 1.01, 2.5])
        assert Polytope.box([1.0, 2.0]).minkowski_sum(Polytope.box([0.5, 0.5])).equals(Polytope.box([1.5, 2.5]))

    def test_errors(self):
        with pytest.raises(ConfigError, match="empty"):
            Polytope.from_halfspaces([[1, 0], [-1, 0], [0, 1], [0, -1]], [1, -2, 1, 1])
        with pytest.raises(ConfigError, match="unbounded"):
            Polytope.from_halfspaces([[1, 0], [0, 1], [1, -1]], [1, 1, 1.5])
        with pytest.raises(ConfigError, match="unbounded"):
            Polytope.from_halfspaces([[1, 0], [-1, 0]], [1, 1])
        with pytest.raises(ConfigError):
            Polytope(np.zeros((0, 2)))
        with pytest.raises(ConfigError):
            Polytope([[0, np.nan]])
        with pytest.raises(ConfigError, match="x"):
            Polytope.box([1, 1]).contains([1, 2, 3])
        with pytest.raises(ConfigError, match="half_widths"):
            Polytope.box([-1, 1])
        with pytest.raises(ConfigError, match="origin"):
            propagated_inner_set(np.eye(2), Polytope.box([1, 1], [2, 0]), 3)

    def test_immutable(self):
        S = Polytope.box([1, 1])
        with pytest.raises(ValueError):
            S.vertices[0, 0] = 5.0
        with pytest.raises(ValueError):
            S.H[1][0] = 5.0


# ============================================================================ brute force
class TestBruteForce:
    def test_hrep_vrep_membership_3d(self):
        rng = np.random.default_rng(7)
        P = Polytope(rng.normal(size=(40, 3)))
        Q = Polytope.from_halfspaces(*P.H)
        assert Q.equals(P, 1e-8) and Q.num_vertices == P.num_vertices
        X = rng.uniform(-2.5, 2.5, size=(300, 3))
        G, g = P.H
        margin = np.min(g - X @ G.T, axis=1)
        X = X[np.abs(margin) > 1e-6]
        h_in = P.contains(X)
        assert 20 < h_in.sum() < len(X) - 20
        v_in = np.array([vrep_contains(P.vertices, x) for x in X])
        np.testing.assert_array_equal(h_in, v_in)
        np.testing.assert_array_equal(Q.contains(X), v_in)

    def test_support_equals_vertex_max_and_lp(self):
        rng = np.random.default_rng(8)
        P = Polytope(rng.normal(size=(25, 4)))
        D = rng.normal(size=(40, 4))
        np.testing.assert_allclose(P.support(D), np.max(D @ P.vertices.T, axis=1), atol=1e-12)
        G, g = P.H
        for d in D[:10]:
            res = linprog(-d, A_ub=G, b_ub=g, bounds=[(None, None)] * 4, method="highs")
            assert -res.fun == pytest.approx(P.support(d), abs=1e-7)

    def test_minkowski_sum_sampled(self):
        rng = np.random.default_rng(9)
        P = Polytope(rng.normal(size=(12, 3)))
        Q = Polytope(rng.normal(size=(8, 3)) * [1.0, 0.3, 2.0])
        S = P.minkowski_sum(Q)
        lam = rng.dirichlet(np.ones(P.num_vertices), size=500)
        mu = rng.dirichlet(np.ones(Q.num_vertices), size=500)
        X = lam @ P.vertices + mu @ Q.vertices
        assert np.all(S.contains(X, 1e-9))
        D = rng.normal(size=(60, 3))
        np.testing.assert_allclose(S.support(D), P.support(D) + Q.support(D), atol=1e-10)
        # points beyond a supporting plane are outside
        D = unit_dirs(rng, 60, 3)
        assert not np.any(S.contains(D * (S.support(D) + 1e-3)[:, None], 1e-9))

    def test_linear_map_rank_deficient_and_project(self):
        rng = np.random.default_rng(10)
        P = Polytope(rng.normal(size=(20, 3)))
        M = np.array([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 0.0]])      # rank 1
        Q = P.linear_map(M)
        assert Q.affine_dim == 1
        D = rng.normal(size=(30, 3))
        np.testing.assert_allclose(Q.support(D), P.support(D @ M), atol=1e-10)
        R = P.project((0, 2))
        D2 = rng.normal(size=(30, 2))
        np.testing.assert_allclose(R.support(D2), P.support(D2 @ np.eye(3)[[0, 2]]), atol=1e-10)
        assert signed_area(R.vertices) > 0
        T = P.translate([1.0, -2.0, 0.5])
        np.testing.assert_allclose(T.support(D), P.support(D) + D @ [1.0, -2.0, 0.5], atol=1e-12)

    def test_polygon_round_off_regressions(self):
        # lexicographic near-ties in x used to delete a true corner (tolerance in the chain)
        prev = np.array([[-1.08, -1.08], [1.08, -1.08], [1.08, 1.08], [-1.0800000000000003, 1.08]])
        S = polygon_minkowski_sum([prev, Polytope.box([0.18, 0.18]).vertices])
        assert same_point_set(S, [[-1.26, -1.26], [1.26, -1.26], [1.26, 1.26], [-1.26, 1.26]], 1e-12)
        # near-duplicate corners must leave the corner in place
        sq = np.array([[0, 0], [1e-17, 1e-17], [1, 0], [1, 1], [0, 1], [1, 1 - 1e-17], [0.5, 1.0]])
        P = Polytope(sq)
        assert same_point_set(P.vertices, [[0, 0], [1, 0], [1, 1], [0, 1]], 1e-12)
        assert P.volume == pytest.approx(1.0)

    @settings(max_examples=150, deadline=None)
    @given(st.integers(0, 10_000), st.integers(1, 4), st.integers(1, 7))
    def test_polygon_minkowski_sum_vs_hull(self, seed, n_polys, n_pts):
        rng = np.random.default_rng(seed)
        polys, pts = [], np.zeros((1, 2))
        for _ in range(n_polys):
            X = rng.normal(size=(n_pts, 2))
            u = rng.random()
            if u < 0.3:                                 # degenerate summands: segments
                X = np.outer(rng.normal(size=n_pts), rng.normal(size=2))
            elif u < 0.6:                               # grid points (collinear / repeated) + round-off noise
                X = np.round(2 * X) / 2 + 1e-16 * rng.normal(size=X.shape)
            P = Polytope(X)
            polys.append(P.vertices)
            pts = (pts[:, None] + P.vertices[None]).reshape(-1, 2)
        S = polygon_minkowski_sum(polys)
        # independent of the package's hull: every candidate sum lies in S, every vertex of S is
        # a candidate sum, and S is convex and CCW (then S = conv(candidates))
        dist = np.linalg.norm(S[:, None, :] - pts[None, :, :], axis=2).min(axis=1)
        assert np.all(dist <= 1e-12)
        if S.shape[0] >= 3:
            E = np.roll(S, -1, axis=0) - S
            cross = E[:, 0] * np.roll(E[:, 1], -1) - E[:, 1] * np.roll(E[:, 0], -1)
            assert np.all(cross > 0)
            normals = np.column_stack([E[:, 1], -E[:, 0]]) / np.linalg.norm(E, axis=1)[:, None]
            assert np.all(pts @ normals.T <= np.sum(normals * S, axis=1) + 1e-9)
            if np.linalg.matrix_rank(pts - pts[0], tol=1e-9) == 2:
                assert signed_area(S) == pytest.approx(ConvexHull(pts).volume, rel=1e-9, abs=1e-12)
        else:
            assert np.linalg.matrix_rank(pts - pts[0], tol=1e-9) <= 1
            assert Polytope(S).equals(Polytope(pts), 1e-9)


# ============================================================================ zonotopes
class TestZonotope:
    @pytest.mark.parametrize("k", [1, 2, 3, 5, 8, 10])
    def test_projection_vs_qhull_of_sign_combinations(self, k):
        rng = np.random.default_rng(100 + k)
        Gen = rng.normal(size=(4, k))
        if k >= 3:
            Gen[:, 1] = -2.5 * Gen[:, 0]            # anti-parallel in every projection
            Gen[:, 2] = 0.0                          # zero generator
        if k >= 5:
            Gen[:2, 4] = 0.0                         # vanishes in the position projection
        Z = Zonotope(rng.normal(size=4), Gen)
        S = np.array(list(itertools.product((-1.0, 1.0), repeat=k)))
        pts2 = (Z.center + S @ Gen.T)[:, :2]
        mine = Z.polygon_vertices((0, 1))
        if np.linalg.matrix_rank(pts2 - pts2[0], tol=1e-12) == 2:
            hull = ConvexHull(pts2)
            ref = pts2[hull.vertices]
            assert mine.shape == ref.shape
            assert same_point_set(mine, ref, 1e-10)
            assert signed_area(mine) > 0
            assert signed_area(mine) == pytest.approx(hull.volume, rel=1e-12)
        else:
            lo, hi = pts2.min(axis=0), pts2.max(axis=0)
            assert mine.shape[0] <= 2
            assert np.allclose(mine.min(axis=0), lo) and np.allclose(mine.max(axis=0), hi)

    def test_projection_matrix_and_degenerate(self):
        Z = Zonotope([1.0, 2.0, 3.0], np.array([[1.0, 2.0], [0.0, 0.0], [0.5, 1.0]]))
        P = Z.polygon_vertices(np.array([[1.0, 0, 0], [0, 0, 1.0]]))       # parallel generators: a segment
        assert same_point_set(P, [[-2.0, 1.5], [4.0, 4.5]], 1e-12)
        assert same_point_set(Zonotope([1.0, 2.0], np.zeros((2, 0))).polygon_vertices(), [[1.0, 2.0]])

    def test_support_and_membership(self):
        rng = np.random.default_rng(3)
        Z = Zonotope(rng.normal(size=3), rng.normal(size=(3, 6)))
        P = Z.to_polytope()
        D = rng.normal(size=(50, 3))
        np.testing.assert_allclose(Z.support(D), P.support(D), atol=1e-12)
        X = rng.normal(size=(60, 3)) * 2.5 + Z.center
        G, g = P.H
        X = X[np.abs(np.min(g - X @ G.T, axis=1)) > 1e-5]
        np.testing.assert_array_equal(Z.contains(X), P.contains(X))
        lo, hi = Z.interval_hull()
        np.testing.assert_allclose(lo, P.interval_hull()[0]) and np.testing.assert_allclose(hi, P.interval_hull()[1])

    def test_box_zonotope_and_sum_of_maps(self):
        rng = np.random.default_rng(4)
        W = Polytope.box([0.1, 0.2, 0.3], [0.01, 0.0, -0.02])
        maps = [rng.normal(size=(3, 3)) for _ in range(3)]
        S = MinkowskiSumOfMaps(maps, W, offset=[1.0, 2.0, 3.0])
        Z = S.to_zonotope()
        assert Z.num_generators == 9
        D = rng.normal(size=(40, 3))
        np.testing.assert_allclose(Z.support(D), S.support(D), atol=1e-12)
        assert same_point_set(Z.polygon_vertices(), S.polygon_vertices(), 1e-12)
        Zs = Z.as_sum_of_maps()
        np.testing.assert_allclose(Zs.support(D), Z.support(D), atol=1e-12)
        Z2 = Z.minkowski_sum(Z.linear_map(np.diag([1.0, -1.0, 2.0])))
        np.testing.assert_allclose(Z2.support(D), Z.support(D) + Z.support(D * [1.0, -1.0, 2.0]), atol=1e-12)


# ============================================================================ implicit sums / lifted form
def _near_boundary_points(rng, P_explicit: Polytope, n_dirs: int, rel: float = 0.02):
    """Points on rays from the origin just inside / outside the explicit hull (origin is interior)."""
    G, g = P_explicit.H
    D = unit_dirs(rng, n_dirs, P_explicit.dim)
    GD = D @ G.T
    tstar = np.min(np.where(GD > 1e-14, g / np.where(GD > 1e-14, GD, 1.0), np.inf), axis=1)
    inside = D * (tstar * (1 - rel))[:, None]
    outside = D * (tstar * (1 + rel))[:, None]
    # plus points displaced off the rays (still near the boundary)
    jitter = D * tstar[:, None] + rel * tstar[:, None] * unit_dirs(rng, n_dirs, P_explicit.dim)
    return np.vstack([inside, outside, jitter]), np.concatenate([np.ones(n_dirs, bool), np.zeros(n_dirs, bool)])


def _generic_factors(seed=5, count=4):
    """Time-varying, non-nilpotent closed-loop factors (so every horizon adds a full-rank term)."""
    rng = np.random.default_rng(seed)
    return np.array([0.8 * np.eye(4) + 0.3 * rng.normal(size=(4, 4)) for _ in range(count)])


class TestLifted:
    @pytest.mark.parametrize("case", ["thesis", "generic_box", "generic_W"])
    @pytest.mark.parametrize("horizon", [1, 2, 3])
    def test_lifted_membership_vs_explicit_hull(self, case, horizon, thesis_lq, W_box):
        rng = np.random.default_rng(horizon + 10 * len(case))
        if case == "thesis":
            F, W = closed_loop_steps_to_go(thesis_lq.Ad, thesis_lq.Bd, thesis_lq.H), W_box
        elif case == "generic_box":
            F, W = _generic_factors(), W_box
        else:
            F, W = _generic_factors(6), random_W(1)
        S = propagated_outer_set(F, W, horizon)
        maps = outer_transition_maps(F, horizon)
        E = Polytope(explicit_hull(list(maps), W))
        assert E.affine_dim == 4
        X, truth_io = _near_boundary_points(rng, E, 25)
        lifted = S.lifted()
        assert isinstance(lifted, LiftedMembership) and lifted.M.shape == (4, 4 * horizon)
        got = lifted.contains(X, 1e-7)
        ref = E.contains(X, 1e-9)
        np.testing.assert_array_equal(got, ref)
        np.testing.assert_array_equal(got[: 2 * 25], truth_io)
        # the support function and the 2-D position projection agree with the explicit hull
        D = rng.normal(size=(100, 4))
        np.testing.assert_allclose(S.support(D), E.support(D), atol=1e-10)
        ref_poly = Polytope(E.vertices[:, :2])
        mine = S.polygon_vertices((0, 1))
        assert mine.shape[0] == ref_poly.num_vertices
        assert same_point_set(mine, ref_poly.vertices, 1e-10)

    def test_lifted_data_semantics(self, W_box):
        F = _generic_factors()
        S = propagated_outer_set(F, W_box, 3)
        L = S.lifted()
        rng = np.random.default_rng(2)
        w = rng.uniform(-0.1, 0.1, size=(3, 4))
        x = L.point(w)
        np.testing.assert_allclose(x, sum(S.maps[k] @ w[k] for k in range(3)))
        assert L.w_feasible(w) and not L.w_feasible(w * 1.5 + 0.05)
        Gb, gb = L.G_block(), L.g_block()
        assert Gb.shape == (3 * 8, 12) and gb.shape == (24,)
        assert np.all(Gb @ w.reshape(-1) <= gb + 1e-12)
        lo, hi = L.bounds_block()
        np.testing.assert_allclose(lo, -0.1) and np.testing.assert_allclose(hi, 0.1)
        assert L.contains(x) and L.distance_inf(x) <= 1e-9
        # same answers through the general (G_W, g_W) path
        L2 = LiftedMembership(L.M, L.offset, L.G_W, L.g_W, L.K, L.dw, None)
        X = np.vstack([x, 3 * x, rng.normal(size=(5, 4)) * 0.3])
        np.testing.assert_allclose(L2.distance_inf(X), L.distance_inf(X), atol=1e-8)
        # horizon 0: the set {0}
        S0 = propagated_outer_set(F, W_box, 0)
        assert S0.num_terms == 0 and S0.contains(np.zeros(4)) and not S0.contains(np.full(4, 1e-3))
        assert S0.support(np.ones(4)) == 0.0
        assert same_point_set(S0.polygon_vertices(), [[0.0, 0.0]])

    def test_sum_of_maps_operations(self):
        rng = np.random.default_rng(12)
        W = random_W(3)
        S = MinkowskiSumOfMaps([rng.normal(size=(4, 4)) for _ in range(2)], W, offset=rng.normal(size=4))
        T = MinkowskiSumOfMaps([rng.normal(size=(4, 4))], W)
        D = rng.normal(size=(30, 4))
        np.testing.assert_allclose(S.minkowski_sum(T).support(D), S.support(D) + T.support(D), atol=1e-12)
        M = rng.normal(size=(2, 4))
        np.testing.assert_allclose(S.linear_map(M).support(D[:, :2]), S.support(D[:, :2] @ M), atol=1e-12)
        E = S.to_polytope()
        np.testing.assert_allclose(E.support(D), S.support(D), atol=1e-10)
        lo, hi = S.interval_hull()
        np.testing.assert_allclose(lo, E.interval_hull()[0], atol=1e-12)
        np.testing.assert_allclose(hi, E.interval_hull()[1], atol=1e-12)
        with pytest.raises(ConfigError):
            S.minkowski_sum(MinkowskiSumOfMaps([np.eye(4)], random_W(3)))    # different W object


# ============================================================================ propagation: (5.30), (5.15), Lemma 5.1
def _gains_with_boundary(Ns: int):
    """H_{k[Ns]} for k = 0..Ns-1 from (5.4) run with boundary time N_o = Ns (no lookup)."""
    s = double_integrator(2)
    lq = DiscreteLQ.from_continuous(s.A, s.B, np.eye(4), np.eye(2), TS, Ns)
    return lq.Ad, lq.Bd, lq.H


def _W_o_by_definition(Ns: int, j: int, W: Polytope) -> MinkowskiSumOfMaps:
    """(5.30)-(5.31) literally: (+)_{i=j}^{Ns-1} Phibar_[Ns](Ns, i+1) W."""
    Ad, Bd, H = _gains_with_boundary(Ns)
    maps = []
    for i in range(j, Ns):
        Phi = np.eye(4)
        for k in range(i + 1, Ns):                    # later factors on the left
            Phi = (Ad - Bd @ H[k]) @ Phi
        maps.append(Phi)
    return MinkowskiSumOfMaps(maps, W)


class TestPropagation:
    def test_outer_set_matches_definition_and_lemma_5_1(self, thesis_lq, W_box):
        ps = PropagatedSets.from_lq(thesis_lq, W_box, 12, inner_max=6)
        rng = np.random.default_rng(0)
        D = rng.normal(size=(200, 4))
        for Ns, j in [(3, 0), (5, 2), (6, 3), (7, 0), (10, 6), (12, 1)]:
            direct = _W_o_by_definition(Ns, j, W_box)
            np.testing.assert_allclose(ps.outer_set_at(Ns, j).support(D), direct.support(D), atol=1e-9)
            np.testing.assert_allclose(ps.outer_set(Ns - j).support(D), direct.support(D), atol=1e-9)
        # Lemma 5.1: 2. W^o_{Ns|j+1} = W^o_{Ns-1|j};  1./3. nesting in j and in Ns
        for Ns, j in [(6, 2), (9, 0), (12, 7)]:
            a = _W_o_by_definition(Ns, j + 1, W_box).support(D)
            b = _W_o_by_definition(Ns - 1, j, W_box).support(D)
            c = _W_o_by_definition(Ns, j, W_box).support(D)
            np.testing.assert_allclose(a, b, atol=1e-9)
            assert np.all(a <= c + 1e-12)
        for h in range(12):
            assert np.all(ps.outer_set(h).support(D) <= ps.outer_set(h + 1).support(D) + 1e-12)

    def test_fixed_endpoint_loop_saturates(self, thesis_lq, W_box):
        """With the fixed-endpoint gains (5.4f) the loop is dead-beat: Phibar(Ns, i+1) = 0 once
        Ns - i - 1 >= 2 (the controllability index), so W^o stops growing after horizon 2."""
        ps = PropagatedSets.from_lq(thesis_lq, W_box, 30, inner_max=5)
        assert np.max(np.abs(ps.outer.maps[2:])) < 1e-10
        D = np.random.default_rng(1).normal(size=(100, 4))
        np.testing.assert_allclose(ps.outer_set(30).support(D), ps.outer_set(2).support(D), atol=1e-10)
        assert same_point_set(ps.outer.polygon_vertices(30), ps.outer.polygon_vertices(2), 1e-10)

    def test_outer_set_by_simulation_of_5_6_under_5_27(self, thesis_lq, W_box):
        """x_{Ns} - r_{Ns} over perturbations in W fills W^o_{Ns|j}: random ones inside, extremal ones on
        the boundary (this is the check that (5.30)'s Phibar(Ns, i+1), not (5.11)'s Phibar(Ns, i), is right)."""
        lq = thesis_lq
        rng = np.random.default_rng(3)
        Ns, j = 9, 4
        H, L = lq.gains(Ns)
        x_j, r = rng.normal(size=4) * 5, rng.normal(size=4) * 3
        S = propagated_outer_set(closed_loop_steps_to_go(lq.Ad, lq.Bd, lq.H), W_box, Ns - j)

        def simulate(ws):
            x = x_j.copy()
            for k in range(j, Ns):
                u = -H[k] @ x - L[k] @ r                       # (5.27)
                x = lq.Ad @ x + lq.Bd @ u + ws[k - j]         # (5.6)
            return x

        np.testing.assert_allclose(simulate(np.zeros((Ns - j, 4))), r, atol=1e-8)
        E = np.array([simulate(rng.uniform(-0.1, 0.1, size=(Ns - j, 4))) - r for _ in range(30)])
        assert np.all(S.contains(E, 1e-7))
        for d in unit_dirs(rng, 10, 4):
            # extremal perturbation: w_k = argmax over vert W of (Phibar(Ns, k+1)^T d)^T w
            ws = []
            for k in range(j, Ns):
                Phi = lq.transition(Ns, Ns, k + 1)
                ws.append(W_box.vertices[np.argmax(W_box.vertices @ (Phi.T @ d))])
            assert d @ (simulate(np.array(ws)) - r) == pytest.approx(S.support(d), abs=1e-9)

    def test_inner_set_by_simulation_of_5_6_under_5_8b(self, thesis_lq, W_box):
        lq = thesis_lq
        rng = np.random.default_rng(4)
        n_in = 5
        x0i, rN = rng.normal(size=4) * 4, rng.normal(size=4)
        u, _ = lq.inner_controls(n_in, x0i, rN)                # open loop (5.8b)
        S = propagated_inner_set(lq.Ad, W_box, n_in)

        def simulate(ws):
            x = x0i.copy()
            for k in range(n_in):
                x = lq.Ad @ x + lq.Bd @ u[k] + ws[k]
            return x

        np.testing.assert_allclose(simulate(np.zeros((n_in, 4))), rN, atol=1e-8)
        E = np.array([simulate(rng.uniform(-0.1, 0.1, size=(n_in, 4))) - rN for _ in range(30)])
        assert np.all(S.contains(E, 1e-7))
        for d in unit_dirs(rng, 10, 4):
            ws = [W_box.vertices[np.argmax(W_box.vertices @ (np.linalg.matrix_power(lq.Ad, n_in - 1 - k).T @ d))]
                  for k in range(n_in)]
            assert d @ (simulate(np.array(ws)) - rN) == pytest.approx(S.support(d), abs=1e-9)
        # (5.15): powers 0 .. N-Ns-1 of A^D
        maps = inner_transition_maps(lq.Ad, n_in)
        for h in range(n_in):
            np.testing.assert_allclose(maps[h], np.linalg.matrix_power(lq.Ad, h), atol=1e-14)

    def test_table_polygons_vs_explicit_hull(self, W_box):
        s = double_integrator(2)
        Ad, _ = discretize_zoh(s.A, s.B, TS)
        F = _generic_factors(8, 6)
        for cl in (Ad, F):
            t = PropagationTable(cl, W_box, 3)
            for h in (1, 2, 3):
                E = explicit_hull(list(outer_transition_maps(cl, h)), W_box)
                ref = Polytope(E[:, :2])
                assert same_point_set(t.polygon_vertices(h), ref.vertices, 1e-10)
                lo, hi = t.interval_hull(h)
                np.testing.assert_allclose(lo, E.min(axis=0), atol=1e-12)
                np.testing.assert_allclose(hi, E.max(axis=0), atol=1e-12)

    def test_table_incremental_equals_direct(self, W_box):
        s = double_integrator(2)
        Ad, _ = discretize_zoh(s.A, s.B, TS)
        ps = PropagatedSets(W_box, 30, closed_loop=_generic_factors(9, 29) * 0.9, Ad=Ad, inner_max=8)
        rng = np.random.default_rng(5)
        D = rng.normal(size=(50, 4))
        for h in (0, 1, 7, 30):
            direct = propagated_outer_set(_generic_factors(9, 29) * 0.9, W_box, h)
            np.testing.assert_allclose(ps.outer_set(h).support(D), direct.support(D), rtol=1e-12, atol=1e-12)
            assert Polytope(ps.outer.polygon_vertices(h)).equals(Polytope(direct.polygon_vertices()), 1e-9)
            L = ps.outer.lifted(h)
            np.testing.assert_allclose(L.M, direct.lifted().M)
        for h in (0, 1, 5, 8):
            direct = propagated_inner_set(Ad, W_box, h)
            np.testing.assert_allclose(ps.inner_set(h).support(D), direct.support(D), atol=1e-12)
            assert Polytope(ps.inner.polygon_vertices(h)).equals(Polytope(direct.polygon_vertices()), 1e-9)
        with pytest.raises(ConfigError, match="horizon"):
            ps.outer_set(31)
        with pytest.raises(ConfigError, match="horizon"):
            ps.inner_set(9)
        with pytest.raises(ConfigError, match="j"):
            ps.outer_set_at(3, 4)

    def test_bad_arguments(self, W_box):
        with pytest.raises(ConfigError, match="closed_loop"):
            propagated_outer_set(np.zeros((2, 4, 4)), W_box, 5)          # too few steps-to-go factors
        with pytest.raises(ConfigError, match="W"):
            propagated_outer_set(np.eye(3), W_box, 2)
        with pytest.raises(ConfigError, match="horizon"):
            propagated_outer_set(np.eye(4), W_box, -1)
        with pytest.raises(ConfigError, match="H"):
            closed_loop_steps_to_go(np.eye(4), np.ones((4, 2)), np.zeros((3, 4, 4)))


# ============================================================================ PSSS / PSTS (5.10), (5.14)
class TestPSSSandPSTS:
    def test_psss_psts_sets(self, thesis_lq, W_box):
        ps = PropagatedSets.from_lq(thesis_lq, W_box, 10, inner_max=5)
        r = np.array([4.5, -1.0, 0.3, 0.2])
        X = ps.psss(r, 3)
        Wo = ps.outer_set(3)
        rng = np.random.default_rng(6)
        D = rng.normal(size=(20, 4))
        np.testing.assert_allclose(X.support(D), Wo.support(D) + D @ r, atol=1e-12)
        assert X.contains(r) and X.contains(r + Wo.lifted().point(rng.uniform(-0.1, 0.1, 12)))
        assert not X.contains(r + 2 * Wo.interval_hull()[1])
        Y = psts(r, ps.inner_set(5))
        np.testing.assert_allclose(Y.support(D), ps.inner_set(5).support(D) + D @ r, atol=1e-12)
        assert psss(r, Wo).contains(r)

    @pytest.mark.parametrize("case", ["thesis", "generic"])
    def test_vertex_constraints_equal_4d_vertex_constraints(self, case, thesis_lq, W_box):
        """(5.41), (5.44), (5.24) over the 2-D polygon vertices == over the vertices of the explicit 4-D set."""
        s = double_integrator(2)
        Ad, _ = discretize_zoh(s.A, s.B, TS)
        if case == "thesis":
            ps = PropagatedSets.from_lq(thesis_lq, W_box, 3, inner_max=3)
            F = closed_loop_steps_to_go(thesis_lq.Ad, thesis_lq.Bd, thesis_lq.H)
        else:
            F = _generic_factors(11, 3)
            ps = PropagatedSets(W_box, 3, closed_loop=F, Ad=Ad)
        rng = np.random.default_rng(7)
        for h in (1, 2, 3):
            c = ps.psss_constraints(h)
            V4 = explicit_hull(list(outer_transition_maps(F, h)), W_box)
            np.testing.assert_allclose(c.vertices_full[:, :2], c.position_vertices)
            np.testing.assert_allclose(c.vertices_full[:, 2:], 0.0)
            assert c.lifted.K == h and c.lifted.M.shape == (4, 4 * h)
            for _ in range(5):
                r_Ns, r_s, x_j = rng.normal(size=(3, 4)) * [4, 4, 1, 1]
                sep = c.separation_residuals(r_Ns, r_s, D_THESIS)
                sep4 = (r_Ns + V4 - r_s) @ (D_THESIS @ r_s)                   # (5.41) literally
                assert sep.min() == pytest.approx(sep4.min(), abs=1e-10)
                ball = c.ball_residuals(r_Ns, x_j)
                ball4 = x_j[:2] @ x_j[:2] - np.sum((r_Ns + V4)[:, :2] ** 2, axis=1)  # (5.44) literally
                assert ball.min() == pytest.approx(ball4.min(), abs=1e-10)
            t = ps.psts_constraints(h)
            V4i = explicit_hull(list(inner_transition_maps(Ad, h)), W_box)
            for _ in range(5):
                r_N = rng.normal(size=4)
                tgt = t.target_residuals(r_N, D_THESIS, 2.0)
                tgt4 = 4.0 - np.einsum("ki,ij,kj->k", r_N + V4i, D_THESIS, r_N + V4i)   # (5.24)
                assert tgt.min() == pytest.approx(tgt4.min(), abs=1e-10)
            # the polygon H-rep describes the same polygon
            Gp, gp = c.position_polygon.H
            assert np.all(c.position_vertices @ Gp.T <= gp + 1e-12)

    def test_weight_must_be_positional(self, thesis_lq, W_box):
        ps = PropagatedSets.from_lq(thesis_lq, W_box, 3)
        with pytest.raises(ConfigError, match="D"):
            ps.psss_constraints(2).separation_residuals(np.ones(4), np.ones(4), np.eye(4))


def test_precompute_thesis_scale_smoke(thesis_lq):
    """N_s^max = 30 with W = box(0.1) (5.62): everything is built; no timing asserted here."""
    W = Polytope.box([0.1] * 4)
    ps = PropagatedSets.from_lq(thesis_lq, W, 30, inner_max=5)
    s = double_integrator(2)
    Ad, _ = discretize_zoh(s.A, s.B, TS)
    ps_open = PropagatedSets(W, 30, closed_loop=Ad, Ad=Ad, inner_max=5)    # a loop whose sets keep growing
    for p in (ps, ps_open):
        c = p.psss_constraints(30)
        assert c.lifted.M.shape == (4, 120) and c.position_vertices.shape[0] <= 8 * 30
        assert p.psts_constraints(5).position_vertices.shape[0] >= 4
