"""Issue 20, polynomial in n: a box (zonotope) W stays a zonotope through the propagation.

Every shadow is checked against the explicit vertex enumeration it replaces (the ``2^n`` vertices of the box
listed here with ``itertools.product``, mapped and hulled): equal up to rounding.  A general H-polytope keeps
the exact vertex path; the vertex sampler draws sign patterns (the same draws as indexing the listed vertices).
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from twostage import denied
from twostage.denied.simulation import VertexSampler
from twostage.errors import ConfigError
from twostage.sets import Polytope, PropagationTable, Zonotope, image_shadow
from twostage.sets.geometry import _hull_2d, polygon_minkowski_sum
from twostage.sets.sums import MinkowskiSumOfMaps


def _box_vertices(lo, hi):
    """The 2^n vertices, listed (the reference)."""
    return np.array([[h if b else l for l, h, b in zip(lo, hi, bits)]
                     for bits in itertools.product((0, 1), repeat=len(lo))], float)


def _same_points(A, B, atol=1e-12):
    A, B = np.asarray(A, float), np.asarray(B, float)
    assert A.shape == B.shape, (A.shape, B.shape)
    d = np.linalg.norm(A[:, None, :] - B[None, :, :], axis=2)
    assert d.min(axis=1).max() <= atol and d.min(axis=0).max() <= atol


def _maps(n, K, seed):
    rng = np.random.default_rng(seed)
    F = 0.9 * rng.standard_normal((K, n, n)) / np.sqrt(n)
    return F


@pytest.mark.parametrize("n,seed", [(4, 0), (5, 1), (7, 2)])
def test_propagation_shadows_equal_the_vertex_enumeration(n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = -rng.uniform(0.05, 0.2, n), rng.uniform(0.05, 0.2, n)      # an off-centre box
    W = Polytope.box(0.5 * (hi - lo), 0.5 * (hi + lo))
    K = 6
    F = _maps(n, K, seed)
    C = np.eye(n)[[1, 0]] if n == 4 else np.eye(n)[[0, 2]]
    t = PropagationTable(F, W, K, position_dims=C)
    V = _box_vertices(lo, hi)
    poly = np.zeros((1, 2))
    lo_ref, hi_ref = np.zeros(n), np.zeros(n)
    for h in range(K):
        img = V @ (C @ t.maps[h]).T
        poly = polygon_minkowski_sum([poly, _hull_2d(img)])
        _same_points(t.polygon_vertices(h + 1), poly)
        full = V @ t.maps[h].T
        lo_ref, hi_ref = lo_ref + full.min(axis=0), hi_ref + full.max(axis=0)
        np.testing.assert_allclose(t.interval_hull(h + 1), (lo_ref, hi_ref), atol=1e-14)
    # the thesis's problem: the sets it uses, against the enumeration
    pr = denied.thesis_example(Ns_max=8)
    V = pr.W.vertices
    for h in (1, 2, 5):
        pts = np.zeros((1, 2))
        for Mk in pr.sets.outer_maps[:h]:
            pts = polygon_minkowski_sum([pts, _hull_2d(V @ (pr.C @ Mk).T)])
        _same_points(pr.outer_vertices(h), pts)


@pytest.mark.parametrize("kind", ["generic", "parallel", "coplanar", "flat"])
def test_3d_shadow_of_a_box_equals_the_vertex_enumeration(kind):
    rng = np.random.default_rng({"generic": 0, "parallel": 1, "coplanar": 2, "flat": 3}[kind])
    n = 6
    M = rng.standard_normal((3, n))
    if kind == "parallel":
        M[:, 3] = 0.5 * M[:, 0]
        M[:, 4] = -2.0 * M[:, 1]
    if kind == "coplanar":
        M[:, 3] = M[:, 0] + M[:, 1]
        M[:, 4] = M[:, 0] - 0.3 * M[:, 1]
    if kind == "flat":
        M[2] = M[0] + M[1]
    lo, hi = -rng.uniform(0.05, 0.2, n), rng.uniform(0.05, 0.2, n)
    W = Polytope.box(0.5 * (hi - lo), 0.5 * (hi + lo))
    got = image_shadow(W, M)
    ref = Polytope(_box_vertices(lo, hi) @ M.T).vertices
    _same_points(got, ref, atol=1e-12)
    if kind == "generic":
        assert len(got) == len(ConvexHull(ref).vertices)


def test_2d_shadow_of_a_zonotope_polytope_and_a_general_polytope():
    rng = np.random.default_rng(4)
    Z = Zonotope(rng.standard_normal(5) * 0.1, rng.standard_normal((5, 7)) * 0.1)
    P = Z.to_polytope()
    assert P.zonotope_form is not None
    M = rng.standard_normal((2, 5))
    _same_points(image_shadow(P, M), _hull_2d(P.vertices @ M.T))
    # a rotated box given by its vertices is a general polytope here: the exact vertex path
    Q, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    G = Polytope(Polytope.box([0.1] * 4).vertices @ Q.T)
    assert G.zonotope_form is None
    _same_points(image_shadow(G, M[:, :4]), _hull_2d(G.vertices @ M[:, :4].T))
    # the closed-form support of a sum of maps of a box equals the vertex maximum
    W = Polytope.box([0.1, 0.2, 0.05, 0.3], [0.01, 0.0, -0.02, 0.0])
    S = MinkowskiSumOfMaps(list(_maps(4, 3, 5)), W, dim=4)
    D = rng.standard_normal((6, 4))
    ref = sum(np.max(D @ Mk @ W.vertices.T, axis=1) for Mk in S.maps)
    np.testing.assert_allclose(S.support(D), ref, atol=1e-14)


def test_a_large_box_never_lists_its_vertices():
    n = 24
    W = Polytope.box([0.1] * n)
    assert W.num_vertices == 2 ** n and W.is_box and W.zonotope_form[1].shape == (n, n)
    with pytest.raises(ConfigError, match="^W: a box with 24 non-degenerate coordinates has 2\\^24 vertices"):
        W.vertices
    np.testing.assert_allclose(W.support(np.ones(n)), 0.1 * n)
    np.testing.assert_allclose(W.interval_hull()[1], 0.1)
    assert W.volume == pytest.approx(0.2 ** n)
    # the rows of the listed order, from the index bits (checked on a box small enough to list)
    small = Polytope.box([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2], np.arange(12) * 0.01)
    ref = _box_vertices(small.box_bounds[0], small.box_bounds[1])
    idx = np.array([0, 1, 7, 1234, 4095])
    np.testing.assert_array_equal(small.vertex_rows(idx), ref[idx])
    np.testing.assert_array_equal(small.vertices, ref)
    np.testing.assert_array_equal(Polytope.box([0.1] * 4).vertices, _box_vertices([-0.1] * 4, [0.1] * 4))


def test_vertex_sampler_draws_the_same_vertices_without_the_list():
    W = Polytope.box([0.1, 0.2, 0.05, 0.3])
    s, V = VertexSampler(W), W.vertices
    r1, r2 = np.random.default_rng(7), np.random.default_rng(7)
    for k in range(50):
        np.testing.assert_array_equal(s(r1, k), V[r2.integers(len(V))])
    big = VertexSampler(Polytope.box([0.1] * 30))
    w = big(np.random.default_rng(0), 0)
    assert np.all(np.abs(np.abs(w) - 0.1) == 0.0) and big.describe() == f"vertex ({2 ** 30} vertices)"


def coupled_vehicle(n: int, Ns_max: int) -> "denied.DeniedAreaProblem":
    """A planar vehicle with n - 4 stable states coupled into its velocities and a box W (n >= 4); also the
    vehicle of benchmarks/pmpc_n_table.py."""
    A = np.zeros((n, n))
    A[0, 2] = A[1, 3] = 1.0
    B = np.zeros((n, n - 2))
    B[2, 0] = B[3, 1] = 1.0
    for i in range(n - 4):
        A[4 + i, 4 + i] = -0.5 - 0.02 * i
        A[2 + i % 2, 4 + i] = 0.2
        B[4 + i, 2 + i] = 1.0
    x0 = np.r_[10.0, 0.0, 2.0, -5.0, np.zeros(n - 4)]
    return denied.DeniedAreaProblem(A=A, B=B, Ts=0.1, Q=1, R=1, D_p=1, d1=4.0, d2=2.0, x0=x0,
                                    W=[0.1] * 4 + [0.02] * (n - 4), position=[0, 1], Ns_max=Ns_max)


def test_a_20_state_problem_builds_and_records_the_vertex_count():
    n = 20
    pr = coupled_vehicle(n, 10)
    W = pr.to_dict()["W"]
    assert W["vertices"] is None and W["num_vertices"] == 2 ** n
    # its shadows against the enumeration of the 16 position-velocity corners (the other generators map to
    # positions through the coupling only; check the full set's support in random position directions)
    rng = np.random.default_rng(0)
    for h in (1, 2, 6):
        D = rng.standard_normal((8, 2))
        sup = np.max(D @ pr.outer_vertices(h).T, axis=1)
        ref = sum(pr.W.support(D @ pr.C @ Mk) for Mk in pr.sets.outer_maps[:h])
        np.testing.assert_allclose(sup, ref, rtol=1e-12, atol=1e-15)
