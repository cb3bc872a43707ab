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


# ---------------------------------------------------------------- the vectorised scan against the loop
def loop_switching_feasibility(V, rho, D_p, d1, n_angles=720, xtol=1e-10):
    """The former one-angle-at-a-time implementation of switching_feasibility (test-only reference)."""
    from scipy.optimize import minimize_scalar

    L = np.linalg.cholesky(D_p)
    LinvT = np.linalg.inv(L).T
    centers = -V

    def margin(theta):
        r_s = d1 * LinvT @ np.array([np.cos(theta), np.sin(theta)])
        n = D_p @ r_s
        h, c = _disk_intersection_support(centers, rho, n)
        rhs = r_s @ n - np.min(V @ n)
        return (h - rhs) / np.linalg.norm(n), c, r_s

    thetas = np.linspace(0.0, 2 * np.pi, n_angles, endpoint=False)
    g = np.array([margin(t)[0] for t in thetas])
    if not np.any(np.isfinite(g)):
        return False, -np.inf, None, None, g
    best_theta, best_val = thetas[int(np.argmax(g))], float(np.max(g))
    step = 2 * np.pi / n_angles
    for i in np.argsort(-g)[:3]:
        if not np.isfinite(g[i]):
            continue
        res = minimize_scalar(lambda t: -margin(t)[0] if np.isfinite(margin(t)[0]) else 1e30,
                              bounds=(thetas[i] - step, thetas[i] + step), method="bounded",
                              options={"xatol": xtol})
        if -res.fun > best_val:
            best_theta, best_val = float(res.x), float(-res.fun)
    val, c, r_s = margin(best_theta)
    return bool(val >= 0), float(val), c, r_s, g


def _random_instance(rng):
    k = int(rng.integers(3, 13))
    ang = np.sort(rng.uniform(0, 2 * np.pi, k))
    V = np.stack([np.cos(ang), np.sin(ang)], 1) * rng.uniform(0.05, 1.2, (k, 1)) + rng.normal(scale=0.1, size=2)
    M = rng.normal(size=(2, 2))
    D_p = M @ M.T + 0.3 * np.eye(2)
    d1 = float(rng.uniform(1.0, 5.0))
    rho = d1 / np.sqrt(np.min(np.linalg.eigvalsh(D_p))) * float(rng.uniform(0.7, 1.8))
    return V, float(rho), D_p, d1


def _check_witness(cert, V, rho, D_p, d1):
    assert cert.r_s @ D_p @ cert.r_s == pytest.approx(d1 ** 2, rel=1e-9)      # (5.42)
    n = D_p @ cert.r_s
    assert np.min((cert.c + V - cert.r_s) @ n) / np.linalg.norm(n) >= cert.margin - 1e-9   # (5.41)
    assert np.max(np.linalg.norm(cert.c + V, axis=1)) <= rho + 1e-9                        # (5.44)


def test_vectorised_scan_matches_the_loop_on_random_instances():
    from twostage.denied.oracle import _BoundaryMargin

    rng = np.random.default_rng(7)
    verdicts = set()
    for _ in range(40):
        V, rho, D_p, d1 = _random_instance(rng)
        feas, val, c, r_s, g_loop = loop_switching_feasibility(V, rho, D_p, d1)
        thetas = np.linspace(0.0, 2 * np.pi, 720, endpoint=False)
        g_vec = _BoundaryMargin(V, rho, D_p, d1)(thetas)[0]
        assert np.array_equal(np.isfinite(g_vec), np.isfinite(g_loop))
        fin = np.isfinite(g_loop)
        assert np.allclose(g_vec[fin], g_loop[fin], rtol=0, atol=1e-12 * max(1.0, rho))
        cert = switching_feasibility(V, rho, D_p, d1)
        assert cert.feasible == feas
        verdicts.add(feas)
        if np.isfinite(val):
            # the loop's bounded Brent search can stop short of a kink; the grid refinement never does worse
            assert val - 1e-12 <= cert.margin <= val + 1e-6
        else:
            assert cert.margin == -np.inf
        if cert.feasible:
            _check_witness(cert, V, rho, D_p, d1)
    assert verdicts == {True, False}                    # both kinds of instance were drawn


def test_vectorised_scan_disks_do_not_intersect():
    V = np.array([[-3.0, 0.0], [3.0, 0.0], [0.0, 1.0]])           # no point within rho of every vertex
    cert = switching_feasibility(V, 2.0, np.eye(2), 1.0)
    assert loop_switching_feasibility(V, 2.0, np.eye(2), 1.0)[1] == -np.inf
    assert not cert.feasible and cert.margin == -np.inf and cert.c is None


@pytest.mark.parametrize("rho_scale", [1.02, 1.1, 1.4])
def test_problem_oracle_off_centre_matches_the_loop(rho_scale):
    """An off-centre area: problem_oracle (translated by the centre) against the loop about the centre."""
    from twostage import denied
    from twostage.denied.oracle import problem_oracle
    from twostage.sets import Ellipsoid

    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    centre = np.array([3.0, -2.0])
    S = np.array([[1.0, 0.3], [0.3, 0.6]])
    pr = denied.DeniedAreaProblem(A=A, B=B, Ts=0.1, Q=np.eye(4), R=np.eye(2), D_p=None, d1=None, d2=None,
                                  x0=[12.0, 1.0, 1.0, -3.0], W=0.08, Ns_max=8, area=Ellipsoid(S, 4.0, centre),
                                  target=Ellipsoid(S, 2.0, centre))
    for h in pr.horizons:
        d = np.array([np.cos(h), np.sin(h)])
        y = centre + rho_scale * 4.0 * d / np.sqrt(d @ S @ d)      # just outside the area along d
        x = np.concatenate([y, [0.0, 0.0]])
        res = problem_oracle(pr, h, x)
        V = pr.outer_vertices(h)
        rho = float(np.linalg.norm(y - centre))
        feas, val, *_ = loop_switching_feasibility(V, rho, S, 4.0)
        assert res.feasible == feas and res.method == "exact-2d"
        assert val - 1e-12 <= res.margin <= val + 1e-6
        if res.feasible:                                            # the witness is in absolute positions
            c, r_s = res.c - centre, res.r_s - centre
            assert r_s @ S @ r_s == pytest.approx(16.0, rel=1e-9)
            n = S @ r_s
            assert np.all((c + V - r_s) @ n >= -1e-9)
            assert np.all(np.linalg.norm(c + V, axis=1) <= rho + 1e-9)
