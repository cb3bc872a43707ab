"""Exact switching-time feasibility (Definition 5.1) against a brute-force grid search."""
import numpy as np
import pytest

from twostage.denied.oracle import _disk_intersection_support, switching_feasibility


def brute_margin(V, rho, Dp, d1, n_theta=360, n_c=161):
    """max over a (theta, c) grid of the tangent-plane margin among the points meeting (5.44)."""
    L = np.linalg.cholesky(Dp)
    LinvT = np.linalg.inv(L).T
    g = np.linspace(-rho, rho, n_c)
    C = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    ball = rho - np.max(np.linalg.norm(C[:, None, :] + V[None], axis=2), axis=1)
    best = -np.inf
    for t in np.linspace(0, 2 * np.pi, n_theta, endpoint=False):
        r_s = d1 * LinvT @ np.array([np.cos(t), np.sin(t)])
        n = Dp @ r_s
        plane = (C @ n - r_s @ n + np.min(V @ n)) / np.linalg.norm(n)
        if np.any(ball >= 0):
            best = max(best, np.max(plane[ball >= 0]))
    return best


def test_disk_intersection_support_vs_sampling():
    rng = np.random.default_rng(1)
    for _ in range(20):
        centers = rng.normal(scale=0.5, size=(4, 2))
        rho = 1.5
        n = rng.normal(size=2)
        h, c = _disk_intersection_support(centers, rho, n)
        pts = rng.uniform(-3, 3, size=(200000, 2))
        inside = np.all(np.linalg.norm(pts[:, None] - centers[None], axis=2) <= rho, axis=1)
        assert np.any(inside)
        assert h >= np.max(pts[inside] @ n) - 1e-12
        assert h <= np.max(pts[inside] @ n) + 0.02 * np.linalg.norm(n)
        assert np.all(np.linalg.norm(c - centers, axis=1) <= rho + 1e-9)


@pytest.mark.parametrize("rho", [4.3, 4.6, 5.0, 6.0])
def test_feasibility_matches_brute_force(rho):
    V = np.array([[-0.3, -0.2], [0.3, -0.2], [0.3, 0.2], [-0.3, 0.2]])
    Dp = np.diag([1.0, 0.7])
    cert = switching_feasibility(V, rho, Dp, 4.0)
    brute = brute_margin(V, rho, Dp, 4.0)
    # the brute-force grid can only under-estimate the true maximum margin
    assert cert.margin >= brute - 1e-9
    assert cert.margin <= brute + 0.06  # grid spacing 2 rho / 160
    if cert.feasible:
        c, r_s = cert.c, cert.r_s
        assert r_s @ Dp @ r_s == pytest.approx(16.0)
        n = Dp @ r_s
        assert np.all((c + V - r_s) @ n >= -1e-9)  # (5.41)
        assert np.all(np.linalg.norm(c + V, axis=1) <= rho + 1e-9)  # (5.44)


def test_infeasible_when_set_too_big():
    # a PSSS wider than the annulus between the denied area (d1 = 4) and rho = 4.5
    V = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    cert = switching_feasibility(V, 4.5, np.eye(2), 4.0)
    assert not cert.feasible and cert.margin < 0
    assert brute_margin(V, 4.5, np.eye(2), 4.0) < 0
