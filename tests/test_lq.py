"""Cross-checks of the continuous fixed-endpoint LQ machinery (Section 4.3).

* :mod:`twostage.linear.lq` (closed forms through matrix exponentials) against
* :mod:`twostage.linear.riccati` (the Riccati route (4.33)-(4.34), CasADi integrator),
* numerical quadrature / ODE integration (scipy), and
* a fine direct transcription of the fixed-endpoint problem (sparse KKT system).
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.integrate import quad_vec, solve_ivp

from twostage.linear import lq
from twostage.errors import ConfigError, SolverError
from twostage.linear.riccati import (
    RiccatiSolution,
    riccati_feedback_gains,
    riccati_outer_cost_matrices,
    riccati_solution,
)
from twostage.linear.lti import double_integrator, is_reachable


def rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


def _random_case(seed: int = 3):
    rng = np.random.default_rng(seed)
    A = 0.6 * rng.normal(size=(4, 4))
    B = rng.normal(size=(4, 2))
    M = rng.normal(size=(3, 4))
    Q = M.T @ M                                   # PSD, rank 3, non-diagonal
    Rm = rng.normal(size=(2, 2))
    R = Rm @ Rm.T + 0.5 * np.eye(2)               # PD, non-diagonal
    assert is_reachable(A, B)
    assert np.linalg.eigvalsh(Q)[0] > -1e-12 and abs(Q[0, 1]) > 1e-3
    return A, B, Q, R, 2.0


def _cases():
    di2, di3 = double_integrator(2), double_integrator(3)
    return {
        "double_integrator_ex4.4": (di2.A, di2.B, np.eye(4), np.eye(2), 3.0),
        "double_integrator_3d": (di3.A, di3.B, np.eye(6), np.eye(3), 3.0),
        "random_reachable": _random_case(),
    }


CASES = _cases()
CASE_IDS = list(CASES)


# ---------------------------------------------------------------------------- gramian
@pytest.mark.parametrize("case", CASE_IDS)
@pytest.mark.parametrize("tau", [0.3, 2.5])
def test_gramian_vs_quadrature_and_lyapunov_ode(case, tau):
    A, B, _, R, _ = CASES[case]
    n = A.shape[0]
    G = B @ np.linalg.solve(R, B.T)
    D = lq.reachability_gramian(A, B, R, tau)

    Dq, _ = quad_vec(lambda s: sla.expm(A * s) @ G @ sla.expm(A.T * s), 0.0, tau, epsabs=0.0, epsrel=1e-13)
    assert rel(D, Dq) < 1e-8

    def lyap(_, d):
        X = d.reshape(n, n)
        return (A @ X + X @ A.T + G).ravel()

    sol = solve_ivp(lyap, (0.0, tau), np.zeros(n * n), method="DOP853", rtol=1e-13, atol=1e-15)
    assert sol.success
    assert rel(D, sol.y[:, -1].reshape(n, n)) < 1e-8
    assert np.allclose(D, D.T) and np.linalg.eigvalsh(D)[0] > 0


# ---------------------------------------------------------------------------- Xi: closed form vs Riccati
@pytest.mark.parametrize("case", CASE_IDS)
def test_outer_cost_matrices_closed_form_vs_riccati(case):
    A, B, Q, R, t0 = CASES[case]
    cf = lq.outer_cost_matrices(A, B, Q, R, t0)
    ri = riccati_outer_cost_matrices(A, B, Q, R, t0)
    for name in ("Xi1", "Xi2", "Xi3"):
        assert rel(getattr(ri, name), getattr(cf, name)) < 1e-6, name
        # reached: ~1e-10 or better
        assert rel(getattr(ri, name), getattr(cf, name)) < 1e-9, name
    assert ri.horizon == cf.horizon == t0
    # the quadratic form is the minimum cost, hence PSD in (x0, r); Xi3 > 0 (= -1/2 P^-1, P < 0 by (4.33d))
    M = np.block([[cf.Xi1, cf.Xi2], [cf.Xi2.T, cf.Xi3]])
    assert np.linalg.eigvalsh(M)[0] > -1e-9 * np.linalg.norm(M)
    assert np.linalg.eigvalsh(cf.Xi3)[0] > 0


def test_riccati_idas_matches_cvodes_and_P_negative_definite():
    A, B, Q, R, t0 = CASES["random_reachable"]
    s1 = riccati_solution(A, B, Q, R, t0, [0.0, 1.0])
    s2 = riccati_solution(A, B, Q, R, t0, [0.0, 1.0], solver="idas")
    assert isinstance(s1, RiccatiSolution)
    for f in ("S", "V", "P", "K", "H", "L"):
        assert rel(getattr(s2, f), getattr(s1, f)) < 1e-8, f
    for P in s1.P:
        assert np.linalg.eigvalsh(P)[-1] < 0          # (4.33d): P(t) < 0 for t < t0


def test_riccati_argument_errors():
    A, B, Q, R, t0 = CASES["double_integrator_ex4.4"]
    with pytest.raises(ConfigError):
        riccati_solution(A, B, Q, R, t0, [0.0, t0])
    with pytest.raises(ConfigError):
        riccati_solution(A, B, Q, R, t0, [0.0], solver="rk")
    with pytest.raises(ConfigError):
        riccati_solution(A, B, -np.eye(4), R, t0, [0.0])
    # unreachable pair: P(0) singular
    A_u = np.diag([-1.0, -2.0])
    B_u = np.array([[1.0], [0.0]])
    with pytest.raises(SolverError):
        riccati_outer_cost_matrices(A_u, B_u, np.eye(2), np.eye(1), 1.0)


# ---------------------------------------------------------------------------- direct transcription
def _interval_matrices(A, B, Q, R, h):
    """Exact ZOH step and exact integrated stage cost over one interval of length h.

    With z = [x; u], z' = C z on the interval: int_0^h z^T blkdiag(Q, 0) z + h u^T R u = z_k^T M z_k
    where int_0^h e^{C^T s} Qhat e^{C s} ds comes from Van Loan's exponential.
    """
    n, m = B.shape
    C = np.zeros((n + m, n + m))
    C[:n, :n], C[:n, n:] = A, B
    Qh = np.zeros((n + m, n + m))
    Qh[:n, :n] = Q
    E = sla.expm(np.block([[-C.T, Qh], [np.zeros_like(C), C]]) * h)
    F12, F22 = E[: n + m, n + m:], E[n + m:, n + m:]
    M = F22.T @ F12
    M[n:, n:] += h * R
    M = 0.5 * (M + M.T)
    return F22[:n, :n], F22[:n, n:], M


def transcription_quadratic_form(A, B, Q, R, t0, N):
    """2n x 2n matrix ``T`` with min cost = [x0; r]^T T [x0; r] of the problem restricted to
    piecewise-constant inputs on N intervals (states and inputs as variables, sparse KKT)."""
    n, m = B.shape
    h = t0 / N
    Ad, Bd, M = _interval_matrices(A, B, Q, R, h)
    nz = (N + 1) * n + N * m                     # z = [x0, u0, x1, u1, ..., x_N]
    blk = n + m
    Hs = sp.block_diag([sp.csr_matrix(M)] * N + [sp.csr_matrix((n, n))], format="csr")  # cost 1/2 z^T Hs z
    rows = []
    # x_0 = x0
    rows.append(sp.hstack([sp.eye(n), sp.csr_matrix((n, nz - n))]))
    # x_{k+1} - Ad x_k - Bd u_k = 0
    dyn = sp.lil_matrix((N * n, nz))
    for k in range(N):
        i, j = k * n, k * blk
        dyn[i:i + n, j:j + n] = -Ad
        dyn[i:i + n, j + n:j + blk] = -Bd
        dyn[i:i + n, j + blk:j + blk + n] = np.eye(n)
    rows.append(dyn.tocsr())
    # x_N = r
    rows.append(sp.hstack([sp.csr_matrix((n, nz - n)), sp.eye(n)]))
    Cc = sp.vstack(rows, format="csc")
    nc = Cc.shape[0]
    KKT = sp.bmat([[Hs, Cc.T], [Cc, None]], format="csc")
    rhs = np.zeros((nz + nc, 2 * n))
    rhs[nz:nz + n, :n] = np.eye(n)                # x0 columns
    rhs[nz + nc - n:, n:] = np.eye(n)             # r columns
    sol = spla.splu(KKT).solve(rhs)
    Z = sol[:nz]
    T = 0.5 * Z.T @ (Hs @ Z)
    return 0.5 * (T + T.T)


def _xi_matrix(oc):
    return np.block([[oc.Xi1, oc.Xi2], [oc.Xi2.T, oc.Xi3]])


@pytest.mark.parametrize("case", ["double_integrator_ex4.4", "random_reachable"])
def test_outer_cost_vs_direct_transcription_converges_like_1_over_N2(case):
    A, B, Q, R, t0 = CASES[case]
    Xi = _xi_matrix(lq.outer_cost_matrices(A, B, Q, R, t0))
    Ns = [500, 1000, 2000, 4000]
    errs, Ts = [], {}
    for N in Ns:
        Ts[N] = T = transcription_quadratic_form(A, B, Q, R, t0, N)
        errs.append(rel(T, Xi))
        # restricted input class: the transcription cost can only be larger (T - Xi PSD)
        assert np.linalg.eigvalsh(T - Xi)[0] > -1e-10 * np.linalg.norm(Xi)
    ratios = [errs[i] / errs[i + 1] for i in range(len(errs) - 1)]
    # reached, relative (Frobenius) error of the 2n x 2n quadratic form, N = 500 .. 4000:
    #   double integrator: 4.28e-6, 1.07e-6, 2.67e-7, 6.68e-8; random: 8.94e-6, 2.24e-6, 5.59e-7, 1.40e-7
    #   error ratios 4.000 per doubling, i.e. exactly O(1/N^2)
    assert errs[Ns.index(2000)] < 1e-6
    assert errs[-1] < 2e-7
    assert all(3.9 < q < 4.1 for q in ratios), (errs, ratios)
    # Richardson extrapolation of the O(h^2) error removes it almost completely (reached ~1e-12)
    T2 = Ts[4000]
    assert rel((4 * T2 - Ts[2000]) / 3, Xi) < 1e-10
    # one concrete cost |x0|^2_Xi1 + 2 x0^T Xi2 r + |r|^2_Xi3
    n = A.shape[0]
    rng = np.random.default_rng(0)
    w = rng.normal(size=2 * n)
    oc = lq.outer_cost_matrices(A, B, Q, R, t0)
    c = oc.cost(w[:n], w[n:])
    assert abs(w @ T2 @ w - c) / abs(c) < 5e-7


# ---------------------------------------------------------------------------- H(t), L(t)
@pytest.mark.parametrize("case", CASE_IDS)
def test_feedback_gains_closed_form_vs_riccati(case):
    A, B, Q, R, t0 = CASES[case]
    times = np.array([0.0, 0.4, 1.1, 0.5 * t0, t0 - 0.6, t0 - 0.1, t0 - 0.01])
    sol = riccati_solution(A, B, Q, R, t0, times)
    assert sol.H.shape == (len(times), B.shape[1], A.shape[0])
    for i, t in enumerate(times):
        H, L = lq.outer_feedback_gains(A, B, Q, R, t0, t)
        assert rel(sol.H[i], H) < 1e-6 and rel(sol.L[i], L) < 1e-6, t
        assert rel(sol.H[i], H) < 1e-8 and rel(sol.L[i], L) < 1e-8, t   # reached ~1e-10
    H1, L1 = riccati_feedback_gains(A, B, Q, R, t0, 1.1)
    assert np.allclose(H1, sol.H[2], rtol=1e-10) and np.allclose(L1, sol.L[2], rtol=1e-10)
    # the cost-to-go at time t has the matrices of horizon t0 - t (time invariance)
    oc_t = sol.outer_cost(3)
    cf_t = lq.outer_cost_matrices(A, B, Q, R, t0 - times[3])
    assert rel(_xi_matrix(oc_t), _xi_matrix(cf_t)) < 1e-8


@pytest.mark.parametrize("case", ["double_integrator_ex4.4", "random_reachable"])
def test_feedback_law_4_35_along_optimal_open_loop_arc(case):
    A, B, Q, R, t0 = CASES[case]
    n = A.shape[0]
    rng = np.random.default_rng(11)
    x0, r = rng.normal(size=n), rng.normal(size=n)
    lam0 = lq.outer_costate0(A, B, Q, R, t0, x0, r)
    Ham = lq.hamiltonian_matrix(A, B, Q, R)
    assert rel(sla.expm(Ham * t0)[:n] @ np.concatenate([x0, lam0]), r) < 1e-9   # arc ends on r
    # lambda(0) is the gradient of the cost |x0|^2_Xi1 + 2 x0^T Xi2 r + |r|^2_Xi3
    oc = lq.outer_cost_matrices(A, B, Q, R, t0)
    assert rel(2 * (oc.Xi1 @ x0 + oc.Xi2 @ r), lam0) < 1e-9
    times = np.array([0.0, 0.3, 1.0, 1.7, t0 - 0.2])
    sol = riccati_solution(A, B, Q, R, t0, times)
    RiBt = np.linalg.solve(R, B.T)
    for i, t in enumerate(times):
        z = sla.expm(Ham * t) @ np.concatenate([x0, lam0])
        x, lam = z[:n], z[n:]
        u_open = -RiBt @ lam
        H, L = lq.outer_feedback_gains(A, B, Q, R, t0, t)
        assert rel(-H @ x - L @ r, u_open) < 1e-8, t
        assert rel(-sol.H[i] @ x - sol.L[i] @ r, u_open) < 1e-8, t


# ---------------------------------------------------------------------------- inner stage
@pytest.mark.parametrize("case", ["double_integrator_ex4.4", "random_reachable"])
def test_inner_control_lands_on_rf_with_inner_cost(case):
    A, B, _, R, _ = CASES[case]
    n = A.shape[0]
    rng = np.random.default_rng(5)
    r0, rf = rng.normal(size=n), rng.normal(size=n)
    tau = 1.3

    def rhs(s, y):
        u = lq.inner_control(A, B, R, tau, r0, rf, np.array([s]))[0]
        return np.concatenate([A @ y[:n] + B @ u, [0.5 * u @ R @ u]])

    sol = solve_ivp(rhs, (0.0, tau), np.concatenate([r0, [0.0]]), method="DOP853", rtol=1e-12, atol=1e-13)
    assert sol.success
    xf, effort = sol.y[:n, -1], sol.y[n, -1]
    assert np.linalg.norm(xf - rf) < 1e-8 * np.linalg.norm(rf)
    assert abs(effort - lq.inner_cost(A, B, R, tau, r0, rf)) < 1e-8 * effort
    # vectorised evaluation is consistent and shaped (k, m)
    s = np.linspace(0.0, tau, 4, endpoint=False)
    U = lq.inner_control(A, B, R, tau, r0, rf, s)
    assert U.shape == (4, B.shape[1])


# ---------------------------------------------------------------------------- Q = 0
@pytest.mark.parametrize("case", CASE_IDS)
def test_zero_state_weight_reduces_to_min_energy(case):
    """Q = 0: outer cost = 1/2 |r - e^{A t0} x0|^2_{Delta^-1(t0)}; Riccati: S = 0, P(t) = -Delta(t0 - t)."""
    A, B, _, R, t0 = CASES[case]
    n = A.shape[0]
    Q0 = np.zeros((n, n))
    Phi = lq.transition_matrix(A, t0)
    D = lq.reachability_gramian(A, B, R, t0)
    Di = np.linalg.inv(D)
    cf = lq.outer_cost_matrices(A, B, Q0, R, t0)
    ri = riccati_outer_cost_matrices(A, B, Q0, R, t0)
    expected = (0.5 * Phi.T @ Di @ Phi, -0.5 * Phi.T @ Di, 0.5 * Di)
    for oc in (cf, ri):
        for got, want in zip((oc.Xi1, oc.Xi2, oc.Xi3), expected):
            assert rel(got, want) < 1e-8
    rng = np.random.default_rng(2)
    for _ in range(3):
        x0, r = rng.normal(size=n), rng.normal(size=n)
        e = r - Phi @ x0
        c = 0.5 * e @ np.linalg.solve(D, e)
        assert abs(cf.cost(x0, r) - c) < 1e-8 * c
        assert abs(lq.inner_cost(A, B, R, t0, x0, r) - c) < 1e-10 * c
    sol = riccati_solution(A, B, Q0, R, t0, [0.0, 1.0])
    assert np.max(np.abs(sol.S)) < 1e-12
    assert rel(sol.P[1], -lq.reachability_gramian(A, B, R, t0 - 1.0)) < 1e-9


# ---------------------------------------------------------------------------- long horizons
def _stable_xi2(A, B, Q, R, t0):
    """Xi2 = 1/2 E12^-1: equal to lq's 1/4 (E12^-1 - E21^T + (E22 E12^-1 E11)^T) by the symplectic
    identities E12^T E22 = E22^T E12 and E11^T E22 - E21^T E12 = I, without the cancellation."""
    n = A.shape[0]
    E = sla.expm(lq.hamiltonian_matrix(A, B, Q, R) * t0)
    return 0.5 * np.linalg.inv(E[:n, n:])


def test_riccati_route_accurate_on_long_horizon():
    A, B, Q, R, _ = CASES["double_integrator_ex4.4"]
    t0, n = 20.0, 4
    ri = riccati_outer_cost_matrices(A, B, Q, R, t0)
    T1 = transcription_quadratic_form(A, B, Q, R, t0, 2000)
    T2 = transcription_quadratic_form(A, B, Q, R, t0, 4000)
    Tx = (4 * T2 - T1) / 3                                       # Richardson-extrapolated transcription
    assert rel(_xi_matrix(ri), Tx) < 1e-8
    assert rel(ri.Xi2, Tx[:n, n:]) < 1e-6                         # |Xi2| ~ 2e-7: coupling decays with t0
    assert rel(ri.Xi2, _stable_xi2(A, B, Q, R, t0)) < 1e-8
    assert rel(_stable_xi2(A, B, Q, R, 3.0), lq.outer_cost_matrices(A, B, Q, R, 3.0).Xi2) < 1e-12


def test_closed_form_xi2_long_horizon():
    """Regression: the long form of Xi2 cancelled terms of size e^{2 lambda t0} (1.7e-2 error at t0 = 20)."""
    A, B, Q, R, _ = CASES["double_integrator_ex4.4"]
    t0 = 20.0
    cf = lq.outer_cost_matrices(A, B, Q, R, t0)
    assert rel(cf.Xi2, riccati_outer_cost_matrices(A, B, Q, R, t0).Xi2) < 1e-6
