"""Tests of twostage.qc2qp: Theorem 3.2 (QC2QP strong duality) and Algorithm 1 for (P4).

Global minima are computed independently by brute force: a dense grid plus SLSQP
polishing (n = 2), SLSQP from hundreds of random starts (n = 3), and exact
enumeration / an angle scan for (P4).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq, minimize, minimize_scalar

from twostage import ConfigError, SolverError
from twostage.qc2qp import (
    homogenize,
    rank_one_decomposition,
    recover_rank_one,
    solve_p4,
    solve_qc2qp,
)

REL = 1e-5  # relative agreement required with the brute-force global minimum


# --------------------------------------------------------------------------- brute force


def qf(Q, b, c, Z):
    Z = np.asarray(Z, dtype=float)
    return np.einsum("...i,ij,...j->...", Z, Q, Z) + 2 * Z @ b + c


def constraints_of(data):
    Q0, b0, Q1, b1, c1, Q2, b2, c2 = data
    return [(Q1, b1, c1), (Q2, b2, c2)]


def objective(data, z):
    return float(qf(data[0], data[1], 0.0, z))


def max_violation(data, z):
    return max(float(qf(Q, b, c, z)) for Q, b, c in constraints_of(data))


def slsqp(data, z0):
    Q0, b0 = data[0], data[1]
    cons = [
        {"type": "ineq", "fun": (lambda z, Q=Q, b=b, c=c: -(z @ Q @ z + 2 * b @ z + c)),
         "jac": (lambda z, Q=Q, b=b: -2 * (Q @ z + b))}
        for Q, b, c in constraints_of(data)
    ]
    r = minimize(lambda z: z @ Q0 @ z + 2 * b0 @ z, z0, jac=lambda z: 2 * (Q0 @ z + b0),
                 constraints=cons, method="SLSQP", options={"ftol": 1e-14, "maxiter": 300})
    return r.x


def bounding_box(data, ybound):
    """Box around the ellipsoid {y1 q1 + y2 q2 <= 0} which contains the feasible set."""
    (Q1, b1, c1), (Q2, b2, c2) = constraints_of(data)
    Q = ybound[0] * Q1 + ybound[1] * Q2
    b = ybound[0] * b1 + ybound[1] * b2
    c = ybound[0] * c1 + ybound[1] * c2
    assert np.linalg.eigvalsh(Q)[0] > 0, "aggregated constraint must be an ellipsoid (compact feasible set)"
    zc = -np.linalg.solve(Q, b)
    r2 = float(b @ np.linalg.solve(Q, b) - c)
    half = np.sqrt(r2 * np.diag(np.linalg.inv(Q)))
    return zc - half, zc + half


def polish_candidates(data, starts):
    best, zbest = np.inf, None
    for z0 in starts:
        z = slsqp(data, z0)
        if max_violation(data, z) <= 1e-9:
            v = objective(data, z)
            if v < best:
                best, zbest = v, z
    return best, zbest


def brute_force_2d(data, ybound, N=501, k=25):
    lo, hi = bounding_box(data, ybound)
    g = [np.linspace(lo[i], hi[i], N) for i in range(2)]
    Z = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 2)
    feas = np.ones(len(Z), dtype=bool)
    for Q, b, c in constraints_of(data):
        feas &= qf(Q, b, c, Z) <= 0
    Z = Z[feas]
    assert len(Z) > 100
    f = qf(data[0], data[1], 0.0, Z)
    rng = np.random.default_rng(0)
    starts = list(Z[np.argsort(f)[:k]]) + list(Z[rng.choice(len(Z), min(len(Z), 25), replace=False)])
    best, zbest = polish_candidates(data, starts)
    assert best <= f.min() + 1e-12
    return best, zbest


def brute_force_nd(data, ybound, starts=200, seed=0):
    lo, hi = bounding_box(data, ybound)
    rng = np.random.default_rng(seed)
    return polish_candidates(data, [lo + (hi - lo) * rng.random(lo.size) for _ in range(starts)])


# --------------------------------------------------------------------------- random instances


def random_instance(n, kind, seed):
    """Indefinite Q0; kind "ellipsoid" (q1 an ellipsoid, q2 nonconvex) or "both"
    (both constraints nonconvex, q1 + q2 an ellipsoid).  Returns the data, a strictly
    feasible (Slater) point and multipliers whose aggregated constraint is an ellipsoid."""
    rng = np.random.default_rng(1000 * n + seed + (500 if kind == "both" else 0))

    def indefinite():
        while True:
            A = rng.standard_normal((n, n))
            Q = 0.5 * (A + A.T)
            e = np.linalg.eigvalsh(Q)
            if e[0] < -0.1 and e[-1] > 0.1:
                return Q

    Q0 = indefinite()
    b0 = rng.standard_normal(n)
    zs = rng.standard_normal(n)
    zs *= 0.5 * rng.random() / np.linalg.norm(zs)
    if kind == "ellipsoid":
        B = rng.standard_normal((n, n))
        Q1 = B @ B.T / n + 0.3 * np.eye(n)
        Q2 = indefinite()
        ybound = (1.0, 0.0)
    else:
        B = rng.standard_normal((n, n))
        S = B @ B.T / n + 0.5 * np.eye(n)
        while True:
            N = indefinite()
            N *= 1.5 * np.linalg.norm(S, 2) / np.linalg.norm(N, 2)
            Q1, Q2 = S + N, S - N
            if np.linalg.eigvalsh(Q1)[0] < -0.05 and np.linalg.eigvalsh(Q2)[0] < -0.05:
                break
        ybound = (1.0, 1.0)
    b1 = 0.3 * rng.standard_normal(n)
    b2 = 0.3 * rng.standard_normal(n)
    c1 = -float(zs @ Q1 @ zs + 2 * b1 @ zs) - rng.uniform(0.3, 1.0)
    c2 = -float(zs @ Q2 @ zs + 2 * b2 @ zs) - rng.uniform(0.1, 0.8)
    data = (Q0, b0, Q1, b1, c1, Q2, b2, c2)
    return data, zs, ybound


INSTANCES = [(2, "ellipsoid", s) for s in range(6)] + [(2, "both", s) for s in range(6)] + \
            [(3, "ellipsoid", s) for s in range(5)] + [(3, "both", s) for s in range(5)]


def close(a, b, rel=REL):
    return abs(a - b) <= rel * max(1.0, abs(b))


@pytest.mark.parametrize("n,kind,seed", INSTANCES)
def test_random_instances_against_brute_force(n, kind, seed):
    data, zs, ybound = random_instance(n, kind, seed)
    # Slater (3.2): an explicit strictly feasible point
    assert max_violation(data, zs) < 0
    if kind == "both":
        assert np.linalg.eigvalsh(data[2])[0] < 0 and np.linalg.eigvalsh(data[5])[0] < 0
    else:
        assert np.linalg.eigvalsh(data[5])[0] < 0 < np.linalg.eigvalsh(data[2])[0]
    best, _ = brute_force_2d(data, ybound) if n == 2 else brute_force_nd(data, ybound)
    res = solve_qc2qp(*data)
    scale = max(1.0, abs(best))
    # weak duality / relaxation: the SDP bound is below the global minimum
    assert res.sdp_value <= best + 1e-6 * scale
    assert res.dual_value <= best + 1e-6 * scale
    assert abs(res.sdp_value - res.dual_value) <= 1e-6 * scale
    # the returned point is feasible and cannot beat the global minimum
    assert max(res.residuals) <= 1e-7 * scale
    assert max_violation(data, res.x) <= 1e-7 * scale
    assert res.value >= best - 1e-7 * scale
    assert res.value == pytest.approx(objective(data, res.x), abs=1e-12 * scale)
    # sign conventions of the duals: Z^ from (y0, y1, y2) is the solver's PSD-cone dual
    assert res.property_details["dual_slack_mismatch"] < 1e-6
    assert min(res.multipliers) >= 0 and res.eig_Z[-1] >= -1e-6 * max(1.0, res.eig_Z[0])
    if res.strong_duality:
        assert close(res.value, best)
        assert res.gap <= 1e-5 * scale
        if res.method == "rank_one":
            assert res.case in (1, 2, 3, 4, 5)
    else:
        # Property I+ (positive gap): the IPOPT fallback still finds the global minimum
        assert res.method == "nlp_fallback" and res.case == 0
        assert res.property_i_plus
        assert res.gap > 0
        assert close(res.value, best)
    if res.property_i_plus:
        assert not res.strong_duality
        assert best - res.dual_value > 1e-6 * scale  # the gap is real (brute force)
    json.dumps(res.to_dict())


# --------------------------------------------------------------------------- cases of the proof of Theorem 3.2

Z2, z2 = np.zeros((2, 2)), np.zeros(2)


def test_case1_one_multiplier_zero_rank_two():
    """Hard-case trust region min -z2^2, |z| <= 1, plus an inactive z1 <= 0.9: y2 = 0,
    rank X^ = 2 (the SDP returns the average of (0, +-1)); Case 1 decomposes X^."""
    data = (np.diag([0.0, -1.0]), z2, np.eye(2), z2, -1.0, Z2, np.array([1.0, 0.0]), -1.8)
    res = solve_qc2qp(*data)
    assert res.case == 1 and res.method == "rank_one" and res.strong_duality
    assert res.ranks[0] == 2
    assert res.multipliers[1] == pytest.approx(0.0, abs=1e-7)
    assert res.multipliers[0] == pytest.approx(1.0, abs=1e-6)
    assert res.value == pytest.approx(-1.0, abs=1e-8)
    assert abs(res.x[0]) < 1e-6 and abs(abs(res.x[1]) - 1) < 1e-8


def test_case1_trust_region_random():
    rng = np.random.default_rng(7)
    A = rng.standard_normal((3, 3))
    Q0 = 0.5 * (A + A.T)
    data = (Q0, rng.standard_normal(3), np.eye(3), np.zeros(3), -1.0, np.zeros((3, 3)), np.array([1.0, 0, 0]), -10.0)
    res = solve_qc2qp(*data)
    best, _ = brute_force_nd(data, (1.0, 0.0), starts=100)
    assert res.case == 1 and res.strong_duality and close(res.value, best)


def test_case2_rank_one():
    """min -|z|^2 + 0.8 z2 over the unit disk cut by z1 >= 1/2: both constraints active,
    multipliers (1.462, 0.231) > 0, rank X^ = 1."""
    data = (-np.eye(2), np.array([0.0, 0.4]), np.eye(2), z2, -1.0, Z2, np.array([-1.0, 0.0]), 1.0)
    res = solve_qc2qp(*data)
    assert res.case == 2 and res.strong_duality and res.ranks == (1, 2)
    assert res.x == pytest.approx([0.5, -math.sqrt(0.75)], abs=1e-7)
    assert res.multipliers == pytest.approx((1 + 0.4 / math.sqrt(0.75), (0.4 / math.sqrt(0.75)) / 2), rel=1e-5)
    best, _ = brute_force_2d(data, (1.0, 0.0))
    assert close(res.value, best)


def test_case3_symmetric_lens():
    """min -z2^2 over two unit disks centred at 0 and (1, 0): optimal at (1/2, +-sqrt(3)/2),
    rank X^ = 2 and a decomposition with M(q1) = M(q2) = 0 on both pieces."""
    data = (np.diag([0.0, -1.0]), z2, np.eye(2), z2, -1.0, np.eye(2), np.array([-1.0, 0.0]), 0.0)
    res = solve_qc2qp(*data)
    assert res.case == 3 and res.strong_duality and res.ranks == (2, 1)
    assert res.x[0] == pytest.approx(0.5, abs=1e-8) and abs(res.x[1]) == pytest.approx(math.sqrt(0.75), abs=1e-8)
    assert res.value == pytest.approx(-0.75, abs=1e-8)


def test_case5_beta_rotation():
    """min z1^2 - 2 z2^2 s.t. z1 >= 1/2 (affine) and |z| <= 1: optimal at (1/2, +-sqrt(3)/2),
    y = (1.5, 2), rank X^ = 2, rank Z^ = n - 1, M(q1) vanishes on range(X^) so
    M(q1) . x1 x2^T = 0 and the beta-rotation (3.24)-(3.27) is used."""
    data = (np.diag([1.0, -2.0]), z2, Z2, np.array([-1.0, 0.0]), 1.0, np.eye(2), z2, -1.0)
    res = solve_qc2qp(*data)
    assert res.case == 5 and res.method == "rank_one" and res.strong_duality
    assert res.ranks == (2, 1) and not res.property_i_plus
    assert res.multipliers == pytest.approx((1.5, 2.0), abs=1e-5)
    d = res.property_details
    assert d["m2_products"][0] * d["m2_products"][1] < 0  # (3.25): opposite signs before the rotation
    assert res.x[0] == pytest.approx(0.5, abs=1e-8) and abs(res.x[1]) == pytest.approx(math.sqrt(0.75), abs=1e-8)
    assert res.value == pytest.approx(-1.25, abs=1e-8)


def test_case4_rank_z_deficient():
    """3-D: min -(z2^2 + z3^2) over two unit balls centred at 0 and e1: the optimal set is
    a circle, rank Z^ = 1 < n - 1 and the max-rank X^ has rank 3 (Case 4 in range(X^))."""
    data = (np.diag([0.0, -1.0, -1.0]), np.zeros(3), np.eye(3), np.zeros(3), -1.0, np.eye(3),
            np.array([-1.0, 0, 0]), 0.0)
    res = solve_qc2qp(*data)
    assert res.case == 4 and res.strong_duality and res.ranks[1] == 1 and res.ranks[0] >= 3
    assert res.x[0] == pytest.approx(0.5, abs=1e-8)
    assert res.x[1] ** 2 + res.x[2] ** 2 == pytest.approx(0.75, abs=1e-8)
    assert res.value == pytest.approx(-0.75, abs=1e-8)


def test_case4_augmentation_with_null_vector():
    """(3.17)-(3.18) directly: Z^ = 0 (q0 = -q1 - q2 + const), X^ = x1x1^T + x2x2^T (scaled)
    with M(q1).xi xi^T = 0 and M(q2) values of opposite signs; Case 4 adds y in
    null(X^) and finds x in range(X^ + yy^T) with M(q1).xx^T = M(q2).xx^T = 0 via the quartic."""
    M1 = homogenize(np.eye(2), z2, -1.0)  # unit disk
    M2 = homogenize(np.diag([4.0, 0.25]), z2, -1.0)  # ellipse
    x1, x2 = np.array([1.0, 1.0, 0.0]), np.array([2.0, 0.0, 2.0])
    X = (np.outer(x1, x1) + np.outer(x2, x2)) / 5.0
    assert np.sum(M1 * X) == pytest.approx(0) and np.sum(M2 * X) == pytest.approx(0)
    x, case, det = recover_rank_one(X, np.zeros((3, 3)), (1.0, 1.0), M1, M2)
    assert case == 4 and det["rank_X"] == 2 and det["rank_Z"] == 0 and det["opposite_signs"]
    assert x[0] == 1.0
    assert x @ M1 @ x == pytest.approx(0, abs=1e-12) and x @ M2 @ x == pytest.approx(0, abs=1e-12)
    # and through the full solver: every intersection point of the two boundaries is optimal
    res = solve_qc2qp(-np.diag([5.0, 1.25]), z2, np.eye(2), z2, -1.0, np.diag([4.0, 0.25]), z2, -1.0)
    assert res.strong_duality and res.case == 4 and res.ranks[1] == 0
    assert res.value == pytest.approx(-2.0, abs=1e-8)


# --------------------------------------------------------------------------- positive duality gap (Property I+)


GAP_INSTANCE = (np.diag([-2.0, 2.0]), np.array([1.0, 0.0]), np.eye(2), z2, -1.0, np.eye(2), np.array([-1.0, 0.0]), 0.0)


def test_positive_gap_property_i_plus():
    """CDT instance with a duality gap (constructed for this test suite, in the spirit of
    Ai & Zhang 2009, Sec. 4): min -2 z1^2 + 2 z2^2 + 2 z1 over the lens |z| <= 1,
    |z - e1| <= 1.  On the lens z1 in [0, 1], so q0 = 2 z1 (1 - z1) + 2 z2^2 >= 0 with
    minimum 0 at (0, 0) and (1, 0); (SD) gives y1 = y2 = 1, y0 = -1 (Z^ = diag(0, 0, 4),
    rank n - 1) and X^ = [[1, .5], [.5, 1]] (+) 0 has rank 2: val(SP) = -1 < val(QP0) = 0."""
    data = GAP_INSTANCE
    best, _ = brute_force_2d(data, (1.0, 0.0))
    assert best == pytest.approx(0.0, abs=1e-9)
    res = solve_qc2qp(*data)
    assert res.property_i_plus and not res.strong_duality
    assert res.method == "nlp_fallback" and res.case == 0
    assert res.sdp_value == pytest.approx(-1.0, abs=1e-7)
    assert res.dual_value == pytest.approx(-1.0, abs=1e-7)
    assert res.ranks == (2, 1)
    assert res.multipliers == pytest.approx((1.0, 1.0), abs=1e-5)
    d = res.property_details
    assert d["y1y2_nonzero"] and d["opposite_signs"] and d["cross_term_nonzero"] and d["rank_Z_is_n_minus_1"]
    assert res.value == pytest.approx(best, abs=1e-8)
    assert min(np.linalg.norm(res.x), np.linalg.norm(res.x - [1.0, 0.0])) < 1e-6
    assert res.gap == pytest.approx(1.0, abs=1e-6)


# --------------------------------------------------------------------------- rank-one decomposition


@pytest.mark.parametrize("seed", range(5))
def test_rank_one_decomposition(seed):
    rng = np.random.default_rng(seed)
    n, r = 6, 2 + seed % 4
    F = rng.standard_normal((n, r))
    X = F @ F.T
    A = rng.standard_normal((n, n))
    G = 0.5 * (A + A.T)
    G -= (np.sum(G * X) / np.sum(X * X)) * X  # G . X = 0
    assert abs(np.sum(G * X)) < 1e-10
    P = rank_one_decomposition(X, G)
    assert P.shape == (n, r)
    assert P @ P.T == pytest.approx(X, abs=1e-10)
    for i in range(r):
        assert P[:, i] @ G @ P[:, i] == pytest.approx(0.0, abs=1e-10)
    # G . X < 0: every piece gets G . X / r
    G2 = G - 0.3 * np.eye(n)
    P2 = rank_one_decomposition(X, G2)
    target = np.sum(G2 * X) / r
    assert P2 @ P2.T == pytest.approx(X, abs=1e-10)
    assert [P2[:, i] @ G2 @ P2[:, i] for i in range(r)] == pytest.approx([target] * r, abs=1e-10)


# --------------------------------------------------------------------------- (P4), Algorithm 1


def p4_matrices(p):
    D = np.diag([1.0] * p + [0.0] * p)
    O = np.zeros((2 * p, 2 * p))
    return np.block([[D, O], [O, O]]), np.block([[O, O], [O, D]])


def reduce_to_positions(M, q, pos):
    """Minimise y^T M y + 2 q^T y over the non-position entries: returns S, s, const with
    min = u^T S u + 2 s^T u + const for the position entries u."""
    free = [i for i in range(M.shape[0]) if i not in pos]
    Mff = M[np.ix_(free, free)]
    Mpf = M[np.ix_(pos, free)]
    S = M[np.ix_(pos, pos)] - Mpf @ np.linalg.solve(Mff, Mpf.T)
    s = q[pos] - Mpf @ np.linalg.solve(Mff, q[free])
    return S, s, -float(q[free] @ np.linalg.solve(Mff, q[free]))


def brute_p4_p1(M, q, d1, d2):
    """y = (r0 pos, r0 vel, rf pos, rf vel): r0 pos = +-d1, rf pos in [-d2, d2] (exact)."""
    S, s, c = reduce_to_positions(M, q, [0, 2])
    best = np.inf
    for a in (d1, -d1):
        w = float(np.clip(-(S[0, 1] * a + s[1]) / S[1, 1], -d2, d2))
        u = np.array([a, w])
        best = min(best, float(u @ S @ u + 2 * s @ u + c))
    return best


def brute_p4_p2(M, q, d1, d2, n_theta=720):
    """y in R^8: r0 pos = d1 (cos th, sin th) on a fine angle scan (refined by Brent), the
    remaining problem in rf pos is a convex ball-constrained quadratic solved exactly."""
    S, s, c = reduce_to_positions(M, q, [0, 1, 4, 5])
    Saa, Saw, Sww = S[:2, :2], S[:2, 2:], S[2:, 2:]

    def val(th):
        a = d1 * np.array([np.cos(th), np.sin(th)])
        g = Saw.T @ a + s[2:]
        w = -np.linalg.solve(Sww, g)
        if w @ w > d2 * d2:
            lam = brentq(lambda l: np.linalg.norm(np.linalg.solve(Sww + l * np.eye(2), g)) - d2, 0.0, 1e8, xtol=1e-15)
            w = -np.linalg.solve(Sww + lam * np.eye(2), g)
        return float(a @ Saa @ a + 2 * a @ Saw @ w + w @ Sww @ w + 2 * s[:2] @ a + 2 * s[2:] @ w + c)

    ths = np.linspace(0, 2 * np.pi, n_theta, endpoint=False)
    f = np.array([val(t) for t in ths])
    h = ths[1] - ths[0]
    best = f.min()
    for i in np.argsort(f)[:4]:
        r = minimize_scalar(val, bounds=(ths[i] - h, ths[i] + h), method="bounded", options={"xatol": 1e-12})
        best = min(best, r.fun)
    return best


def random_p4(p, seed, qscale):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((4 * p, 4 * p))
    M = A @ A.T / (4 * p) + 0.3 * np.eye(4 * p)
    q = qscale * rng.standard_normal(4 * p)
    return M, q


def check_p4(res, best, M, q, G1, G2, d1, d2):
    y = res.y
    scale = max(1.0, abs(best))
    assert res.value == pytest.approx(float(y @ M @ y + 2 * q @ y), abs=1e-12 * scale)
    assert abs(y @ G1 @ y - d1 * d1) <= 1e-6 * d1 * d1
    assert y @ G2 @ y <= d2 * d2 * (1 + 1e-7)
    assert res.on_sphere
    assert res.value >= best - 1e-7 * scale
    if res.strong_duality:
        assert abs(res.value - best) <= REL * scale
        assert res.gap <= 1e-5 * scale
    else:
        assert res.method == "nlp_fallback" and res.qc2qp.property_i_plus
        assert abs(res.value - best) <= REL * scale
    json.dumps(res.to_dict())


def test_p4_position_dim_1():
    G1, G2 = p4_matrices(1)
    branches = set()
    for seed, qscale, d1, d2 in [(0, 3.0, 1.0, 1.5), (1, 0.3, 1.0, 1.5), (2, 0.5, 2.0, 0.5), (3, 4.0, 0.5, 1.0),
                                 (4, 0.1, 1.0, 1.0), (5, 1.0, 1.0, 2.0), (6, 2.0, 1.0, 0.7), (7, 0.05, 0.8, 1.2)]:
        M, q = random_p4(1, seed, qscale)
        best = brute_p4_p1(M, q, d1, d2)
        res = solve_p4(M, q, G1, G2, d1, d2, fast=False)  # Algorithm 1 as in the thesis
        branches.add(res.branch)
        fast = solve_p4(M, q, G1, G2, d1, d2)  # the dual-Newton path when it can certify
        assert fast.strong_duality == res.strong_duality or fast.method != "dual_newton"
        check_p4(fast, best, M, q, G1, G2, d1, d2)
        if res.branch == "P4-1":
            assert res.method == "convex" and res.qc2qp is None
        else:
            assert res.qc2qp is not None and res.method in ("rank_one", "nlp_fallback")
            # the relaxation (P4-1) is strictly inside the first constraint
            assert res.p41_value <= res.value + 1e-9
        check_p4(res, best, M, q, G1, G2, d1, d2)
    assert branches == {"P4-1", "P4-2"}


def test_p4_positive_gap_instance():
    """A (P4-2) instance (p = 1) on which Property I+ holds: the SDP bound 1.8397 is below
    the exact global minimum 1.8679 (enumeration), Algorithm 1 falls back to IPOPT."""
    G1, G2 = p4_matrices(1)
    d1, d2 = 2.0394687748050404, 0.4334163837581057
    M, q = random_p4(1, 116, 0.963811135261588)
    best = brute_p4_p1(M, q, d1, d2)
    res = solve_p4(M, q, G1, G2, d1, d2, fast=False)
    assert res.branch == "P4-2" and res.method == "nlp_fallback" and not res.strong_duality
    assert res.qc2qp.property_i_plus and res.qc2qp.case == 0
    assert best == pytest.approx(1.867938, abs=1e-6)
    assert res.qc2qp.dual_value == pytest.approx(1.839697, abs=1e-5)
    assert res.gap == pytest.approx(best - res.qc2qp.dual_value, abs=1e-6)
    check_p4(res, best, M, q, G1, G2, d1, d2)
    # with a duality gap no multiplier can certify: the fast path must hand over to Algorithm 1
    fast = solve_p4(M, q, G1, G2, d1, d2)
    assert fast.method == "nlp_fallback" and not fast.strong_duality
    assert fast.value == pytest.approx(res.value, rel=1e-9)


def test_p4_fast_path_used_and_exact():
    """The dual-Newton path certifies most random (P4) instances and matches Algorithm 1 to 1e-9."""
    G1, G2 = p4_matrices(2)
    used = 0
    for seed in range(20, 32):
        M, q = random_p4(2, seed, 1.0 + 0.2 * seed)
        ref = solve_p4(M, q, G1, G2, 1.3, 0.6, fast=False)
        fast = solve_p4(M, q, G1, G2, 1.3, 0.6)
        if fast.method == "dual_newton":
            used += 1
            assert fast.strong_duality and abs(fast.gap) <= 1e-9 * max(1.0, abs(fast.value))
            if ref.strong_duality:
                assert fast.value == pytest.approx(ref.value, rel=1e-9, abs=1e-9)
            else:  # Algorithm 1's fallback is local: it can only be worse
                assert fast.value <= ref.value + 1e-9 * max(1.0, abs(ref.value))
    assert used >= 6


def test_p4_position_dim_2():
    G1, G2 = p4_matrices(2)
    branches = set()
    for seed, qscale, d1, d2 in [(10, 4.0, 1.0, 1.5), (11, 0.3, 1.0, 1.5), (12, 0.5, 1.5, 0.8)]:
        M, q = random_p4(2, seed, qscale)
        best = brute_p4_p2(M, q, d1, d2)
        res = solve_p4(M, q, G1, G2, d1, d2, fast=False)  # Algorithm 1 as in the thesis
        branches.add(res.branch)
        fast = solve_p4(M, q, G1, G2, d1, d2)  # the dual-Newton path when it can certify
        assert fast.strong_duality == res.strong_duality or fast.method != "dual_newton"
        check_p4(fast, best, M, q, G1, G2, d1, d2)
        check_p4(res, best, M, q, G1, G2, d1, d2)
    assert branches == {"P4-1", "P4-2"}


# --------------------------------------------------------------------------- solvers, degenerate and bad input


def test_scs_selectable():
    data = (-np.eye(2), np.array([0.0, 0.4]), np.eye(2), z2, -1.0, Z2, np.array([-1.0, 0.0]), 1.0)
    res = solve_qc2qp(*data, solver="scs")
    assert res.solver == "SCS"
    assert max(res.residuals) <= 1e-7
    assert res.value == pytest.approx(-1.0 + 0.8 * -math.sqrt(0.75), abs=1e-6)
    assert res.tolerances["rank_tol"] == 1e-4


def test_degenerate_sdp_raises_solver_error():
    # infeasible: |z|^2 + 1 <= 0
    with pytest.raises(SolverError):
        solve_qc2qp(-np.eye(2), z2, np.eye(2), z2, 1.0, Z2, z2, -1.0)
    # unbounded: -|z|^2 with only an affine constraint
    with pytest.raises(SolverError):
        solve_qc2qp(-np.eye(2), z2, Z2, np.array([1.0, 0.0]), -1.0, Z2, z2, -1.0)


def test_bad_input_raises_config_error():
    good = [np.diag([1.0, -1.0]), z2, np.eye(2), z2, -1.0, np.eye(2), z2, -1.0]
    cases = {
        0: (np.ones((2, 3)), "Q0"),
        1: (np.zeros(3), "b0"),
        2: (np.array([[1.0, 2.0], [0.0, 1.0]]), "Q1"),
        5: (np.eye(3), "Q2"),
        4: (np.array([1.0, 2.0]), "c1"),
        7: (float("nan"), "c2"),
        3: ([1.0, "a"], "b1"),
    }
    for idx, (bad, name) in cases.items():
        args = list(good)
        args[idx] = bad
        with pytest.raises(ConfigError, match=name):
            solve_qc2qp(*args)
    with pytest.raises(ConfigError, match="Q0"):
        solve_qc2qp(np.array([[0.0, 1.0], [-1.0, 0.0]]), *good[1:])
    with pytest.raises(ConfigError, match="solver"):
        solve_qc2qp(*good, solver="MOSEK_PLEASE")
    with pytest.raises(ConfigError, match="rank_tol"):
        solve_qc2qp(*good, rank_tol=-1.0)
    G1, G2 = p4_matrices(1)
    M, q = random_p4(1, 0, 1.0)
    with pytest.raises(ConfigError, match="M"):
        solve_p4(-M, q, G1, G2, 1.0, 1.0)
    with pytest.raises(ConfigError, match="Gamma1"):
        solve_p4(M, q, np.eye(3), G2, 1.0, 1.0)
    with pytest.raises(ConfigError, match="Gamma2"):
        solve_p4(M, q, G1, -G2, 1.0, 1.0)
    with pytest.raises(ConfigError, match="q"):
        solve_p4(M, q[:3], G1, G2, 1.0, 1.0)
    with pytest.raises(ConfigError, match="d2"):
        solve_p4(M, q, G1, G2, 1.0, 0.0)
    with pytest.raises(ConfigError, match="X"):
        rank_one_decomposition(np.ones((2, 3)), np.eye(2))


def test_perturbed_solver_output_is_rejected(monkeypatch):
    """Certificates are re-verified with the exact dual function: wrong multipliers from the SDP
    solver cannot produce a claimed strong-duality certificate, and an inflated dual value is ignored."""
    import twostage.qc2qp.relaxation as qmod  # solve_qc2qp looks _solve_sp up there

    inst, _, _ = random_instance(2, "ellipsoid", 0)
    good = solve_qc2qp(*inst)
    assert good.strong_duality and good.method == "rank_one"
    orig = qmod._solve_sp

    def wrong_multipliers(*a, **k):
        Xh, (y0, y1, y2), status, spval, Zs = orig(*a, **k)
        return Xh, (y0, 2.0 * y1 + 0.5, 2.0 * y2 + 0.5), status, spval, None

    monkeypatch.setattr(qmod, "_solve_sp", wrong_multipliers)
    bad = solve_qc2qp(*inst, psd_tol=10.0)  # let the perturbed dual through the PSD screen
    # the verifier never uses the wrong multipliers: it either rejects, or proves the bound with the KKT
    # multipliers of the point it checks (then the point is the brute-force-checked optimum of `good`)
    from twostage.qc2qp.frame import normal_frame
    from twostage.qc2qp.verify import verify_certificate

    f = normal_frame([inst[0], inst[2], inst[5]], [inst[1], inst[3], inst[6]], [0.0, inst[4], inst[7]])
    wrong = bad.property_details["sd_multipliers"]  # in the normal frame
    assert bad.property_details["dual_function_bound"] < good.value - 1e-3  # a loose bound at the wrong ones
    if bad.strong_duality:
        assert bad.value == pytest.approx(good.value, rel=1e-9, abs=1e-9)
        assert bad.multipliers == pytest.approx(good.multipliers, rel=1e-5, abs=1e-7)
        assert np.max(np.abs(np.subtract(bad.multipliers, f.multipliers(wrong)))) > 0.1
    assert not verify_certificate(f.Q, f.b, f.c, f.to_normal(good.x), [wrong]).certified

    def inflated_value(*a, **k):
        Xh, (y0, y1, y2), status, spval, Zs = orig(*a, **k)
        return Xh, (y0 + 1.0, y1, y2), status, spval + 1.0, None

    monkeypatch.setattr(qmod, "_solve_sp", inflated_value)
    res = solve_qc2qp(*inst, psd_tol=10.0)
    # the claimed val(SD) exceeds the optimum, but the certificate uses g(y1, y2) instead
    assert res.dual_value > good.value + 1e-3  # an impossible "lower bound" claimed by the solver
    assert res.value == pytest.approx(good.value, rel=1e-9, abs=1e-9)
    assert res.gap >= -1e-9 and res.gap <= 1e-6


# --------------------------------------------------------------------------- (P4) with linear terms


def _ellipse_constraint(S, c, r, idx, N):
    """q(y) = (y[idx] - c)^T S (y[idx] - c) - r^2 as (Q, b, const) of y in R^N."""
    E = np.zeros((len(idx), N))
    E[np.arange(len(idx)), idx] = 1.0
    return E.T @ S @ E, -E.T @ S @ c, float(c @ S @ c - r * r)


def brute_boundary(M, q, S1, c1, r1, S2, c2, r2, n_theta=360):
    """min y^T M y + 2 q^T y, (y[0:2] - c1)_S1 = r1, (y[4:6] - c2)_S2 <= r2 (y in R^8): an angle scan of
    y[0:2] on its ellipse, the rest a convex problem with one constraint solved through its multiplier."""
    L = np.linalg.inv(np.linalg.cholesky(S1)).T
    Q2, b2, k2 = _ellipse_constraint(S2, c2, r2, [4, 5], 8)
    fixed, free = np.array([0, 1]), np.arange(2, 8)

    def val(th):
        a = c1 + r1 * L @ [np.cos(th), np.sin(th)]
        Mz, cz = M[np.ix_(free, free)], M[np.ix_(free, fixed)] @ a + q[free]
        const = a @ M[np.ix_(fixed, fixed)] @ a + 2 * q[fixed] @ a
        Gz, gz = Q2[np.ix_(free, free)], b2[free]
        z_of = lambda mu: -np.linalg.solve(Mz + mu * Gz, cz + mu * gz)  # noqa: E731
        g = lambda mu: (lambda z: z @ Gz @ z + 2 * gz @ z + k2)(z_of(mu))  # noqa: E731
        mu = 0.0
        if g(0.0) > 0:
            mu = brentq(g, 0.0, 1e8, xtol=1e-15)
        z = z_of(mu)
        return float(z @ Mz @ z + 2 * cz @ z + const)

    ths = np.linspace(0, 2 * np.pi, n_theta, endpoint=False)
    f = np.array([val(t) for t in ths])
    h = ths[1] - ths[0]
    best = f.min()
    for i in np.argsort(f)[:4]:
        r = minimize_scalar(val, bounds=(ths[i] - h, ths[i] + h), method="bounded", options={"xatol": 1e-12})
        best = min(best, r.fun)
    return best


def test_boundary_qc2qp_without_linear_terms_is_p4():
    """Centred ellipsoids: solve_qc2qp_boundary on the (P4) data gives solve_p4's answer (both routes)."""
    from twostage.qc2qp import solve_qc2qp_boundary

    G1, G2 = p4_matrices(2)
    z = np.zeros(8)
    for seed, qscale, d1, d2 in [(10, 4.0, 1.0, 1.5), (11, 0.3, 1.0, 1.5), (12, 0.5, 1.5, 0.8), (13, 2.0, 1.3, 0.6)]:
        M, q = random_p4(2, seed, qscale)
        ref = solve_p4(M, q, G1, G2, d1, d2, fast=False)
        for fast in (True, False):
            res = solve_qc2qp_boundary(M, q, G1, z, -d1 * d1, G2, z, -d2 * d2, scales=(d1 * d1, d2 * d2), fast=fast)
            assert res.strong_duality == ref.strong_duality or res.method == "dual_newton"
            assert res.value == pytest.approx(ref.value, rel=1e-8, abs=1e-9)
            if res.strong_duality:
                assert res.verification["certified"] and res.branch == ref.branch


@pytest.mark.parametrize("seed", range(6))
def test_boundary_qc2qp_with_linear_terms_against_brute_force(seed):
    from twostage.qc2qp import solve_qc2qp_boundary

    rng = np.random.default_rng(100 + seed)
    M, q = random_p4(2, 200 + seed, 1.0 + seed)
    S1 = np.array([[1.0, 0.2], [0.2, 0.8]]) + 0.1 * seed * np.eye(2)
    S2 = np.array([[2.0, 0.3], [0.3, 1.0]])
    c1, c2 = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
    r1, r2 = 1.5, 0.7
    Q1, b1, k1 = _ellipse_constraint(S1, c1, r1, [0, 1], 8)
    Q2, b2, k2 = _ellipse_constraint(S2, c2, r2, [4, 5], 8)
    best = brute_boundary(M, q, S1, c1, r1, S2, c2, r2)
    scale = max(1.0, abs(best))
    for fast in (True, False):
        res = solve_qc2qp_boundary(M, q, Q1, b1, k1, Q2, b2, k2, scales=(r1 * r1, r2 * r2), fast=fast)
        y = res.y
        assert abs((y[:2] - c1) @ S1 @ (y[:2] - c1) - r1 * r1) <= 1e-7 * r1 * r1 and res.on_sphere
        assert (y[4:6] - c2) @ S2 @ (y[4:6] - c2) <= r2 * r2 * (1 + 1e-7)
        assert res.value >= best - 1e-7 * scale
        if res.strong_duality:
            assert res.value == pytest.approx(best, rel=REL, abs=REL)
            assert res.gap <= 1e-6 * scale
        else:  # a positive duality gap (Property I+): the IPOPT multi-start answers, reported as not certified
            assert res.method == "nlp_fallback" and res.qc2qp.property_i_plus
            assert res.value == pytest.approx(best, rel=REL, abs=REL)
        json.dumps(res.to_dict())


def test_boundary_certificate_rejects_a_wrong_point_or_multiplier():
    from twostage.qc2qp import solve_qc2qp_boundary, verify_boundary_certificate

    M, q = random_p4(2, 300, 2.0)
    S1, c1 = np.eye(2), np.array([0.3, -0.2])
    Q1, b1, k1 = _ellipse_constraint(S1, c1, 1.2, [0, 1], 8)
    Q2, b2, k2 = _ellipse_constraint(2 * np.eye(2), np.array([0.1, 0.1]), 0.5, [4, 5], 8)
    data = (M, q, Q1, b1, k1, Q2, b2, k2)
    res = solve_qc2qp_boundary(*data, scales=(1.44, 0.25))
    assert res.strong_duality
    mu = res.dual_multipliers
    assert verify_boundary_certificate(*data, res.y, [mu], scales=(1.44, 0.25))["certified"]
    off = verify_boundary_certificate(*data, res.y * (1 + 1e-3), [mu], scales=(1.44, 0.25))
    assert not off["certified"] and not off["primal_feasible"]
    loose = verify_boundary_certificate(*data, res.y, [(0.5 * mu[0], 2 * mu[1] + 1)], scales=(1.44, 0.25))
    assert not loose["certified"] and loose["gap"] > 1e-6
