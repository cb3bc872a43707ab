"""Numerically sound building blocks at large n (issue 18): the staircase reachability test, the
equilibrated gramian factor and the algebraic-Riccati route of the outer-stage matrices, each against an
independent reference (a PBH test computed here, the chain's gramian in closed form, the Riccati route
(4.33) and a direct transcription with Richardson extrapolation)."""
from __future__ import annotations

from math import factorial

import numpy as np
import pytest

import scipy.sparse as sp
import scipy.sparse.linalg as spla

from test_lq import _interval_matrices
from twostage.errors import SolverError
from twostage.linear import lq
from twostage.linear.lti import controllability_matrix, is_reachable, reachability_margin
from twostage.linear.riccati import riccati_outer_cost_matrices


def mechanical(n: int, actuated: int, seed: int):
    """``q'' = -K q - 0.2 q' + [u; 0]``: ``n = 2k`` states, the first ``actuated`` coordinates driven."""
    k = n // 2
    rng = np.random.default_rng(seed)
    Kr = rng.standard_normal((k, k))
    K = Kr @ Kr.T / k + 0.5 * np.eye(k)
    A = np.block([[np.zeros((k, k)), np.eye(k)], [-K, -0.2 * np.eye(k)]])
    Bu = np.zeros((k, actuated))
    Bu[:actuated, :actuated] = np.eye(actuated)
    return A, np.vstack([np.zeros((k, actuated)), Bu])


def chain(n: int):
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return A, B


def pbh(A, B) -> float:
    """min over the eigenvalues of A of sigma_min([A - lambda I, B]) (the reference test)."""
    n = A.shape[0]
    return min(np.linalg.svd(np.hstack([A - ev * np.eye(n), B]), compute_uv=False)[-1]
               for ev in np.linalg.eigvals(A))


@pytest.mark.parametrize("n, act", [(40, 6), (60, 10)])
def test_staircase_accepts_reachable_pairs_the_krylov_rank_refuses(n, act):
    A, B = mechanical(n, act, n)
    sv = np.linalg.svd(controllability_matrix(A, B), compute_uv=False)
    assert sv[-1] / sv[0] < 1e-14                 # the old rank test (rtol 1e-9) refused these
    assert pbh(A, B) > 1e-3                       # reachable, with a clear PBH margin
    margin, dim = reachability_margin(A, B)
    assert dim == n and margin > 1e-4
    assert is_reachable(A, B)


def test_staircase_on_chains_and_unreachable_pairs():
    A, B = chain(10)
    assert reachability_margin(A, B) == (pytest.approx(1.0), 10)
    B2 = np.zeros((10, 1))
    B2[-2, 0] = 1.0                               # drives x8 only: x9 is not reachable
    margin, dim = reachability_margin(A, B2)
    assert dim == 9 and margin == 0.0 and not is_reachable(A, B2)
    assert pbh(A, B2) < 1e-12
    A3, B3 = mechanical(30, 5, 1)
    B3[:, 0] = 0.0                                 # an actuator removed: still reachable through K
    assert is_reachable(A3, B3) == (pbh(A3, B3) > 1e-8)
    A4 = np.diag([1.0, 2.0, 3.0])                  # decoupled, one input on the first mode only
    B4 = np.array([[1.0], [0.0], [0.0]])
    assert not is_reachable(A4, B4) and pbh(A4, B4) < 1e-12


@pytest.mark.parametrize("tau", [0.01, 1.0, 3.0])
def test_gramian_factor_of_a_10_chain_against_its_closed_form(tau):
    """Delta_ij = tau^(2n-1-i-j) / ((n-1-i)! (n-1-j)! (2n-1-i-j)): entries spanning up to 40 orders of
    magnitude, reproduced to ~1e-12 each relative to sqrt(Delta_ii Delta_jj)."""
    n = 10
    A, B = chain(n)
    L = lq.gramian_factor(A, B, np.eye(1), tau)
    E = np.array([[tau ** (2 * n - 1 - i - j) / (factorial(n - 1 - i) * factorial(n - 1 - j) * (2 * n - 1 - i - j))
                   for j in range(n)] for i in range(n)])
    d = np.sqrt(np.diag(E))
    assert np.max(np.abs(L @ L.T - E) / np.outer(d, d)) < 1e-11
    assert np.allclose(np.tril(L), L)
    if tau < 0.1:  # there the plain gramian is not even numerically positive definite
        with pytest.raises(np.linalg.LinAlgError):
            np.linalg.cholesky(lq.reachability_gramian(A, B, np.eye(1), tau))


def test_are_route_against_the_riccati_route():
    """n = 12, two actuated coordinates, t0 = 10: the ARE route matches the CVODES Riccati route (4.33) to
    ~1e-12; and a huge Q, where the Hamiltonian exponential overflows (closed form rejected), to ~1e-11."""
    A, B = mechanical(12, 2, 2)
    Q, R = np.eye(12), np.eye(2)
    a = lq.outer_cost_matrices_are(A, B, Q, R, 10.0)
    r = riccati_outer_cost_matrices(A, B, Q, R, 10.0)
    for X in ("Xi1", "Xi2", "Xi3"):
        assert np.abs(getattr(a, X) - getattr(r, X)).max() < 1e-9 * np.abs(getattr(r, X)).max()
    A2 = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
    B2 = np.vstack([np.zeros((2, 2)), np.eye(2)])
    Q2 = 1e6 * np.eye(4)
    assert lq.outer_cost_matrices_closed_form(A2, B2, Q2, np.eye(2), 3.0) is None
    a2 = lq.outer_cost_matrices_are(A2, B2, Q2, np.eye(2), 3.0)
    r2 = riccati_outer_cost_matrices(A2, B2, Q2, np.eye(2), 3.0)
    for X in ("Xi1", "Xi2", "Xi3"):
        assert np.abs(getattr(a2, X) - getattr(r2, X)).max() < 1e-8 * np.abs(getattr(r2, X)).max()


def _transcription(A, B, Q, R, t0, N):
    """The direct transcription of :func:`test_lq.transcription_quadratic_form` (piecewise-constant inputs,
    exact ZOH steps and stage-cost integrals, sparse KKT), assembled in one go for large n."""
    n, m = B.shape
    Ad, Bd, M = _interval_matrices(A, B, Q, R, t0 / N)
    blk = n + m
    nz = (N + 1) * n + N * m
    Hs = sp.block_diag([sp.csr_matrix(M)] * N + [sp.csr_matrix((n, n))], format="csr")
    step = np.hstack([-Ad, -Bd, np.eye(n)])                     # x_{k+1} - Ad x_k - Bd u_k = 0
    r_i, c_j = np.nonzero(np.ones_like(step))
    rows = (np.arange(N)[:, None] * n + r_i[None, :]).ravel()
    cols = (np.arange(N)[:, None] * blk + c_j[None, :]).ravel()
    dyn = sp.csr_matrix((np.tile(step.ravel(), N), (rows, cols)), shape=(N * n, nz))
    first = sp.hstack([sp.eye(n), sp.csr_matrix((n, nz - n))])
    last = sp.hstack([sp.csr_matrix((n, nz - n)), sp.eye(n)])
    Cc = sp.vstack([first, dyn, last], format="csc")
    nc = Cc.shape[0]
    KKT = sp.bmat([[Hs, Cc.T], [Cc, None]], format="csc")
    rhs = np.zeros((nz + nc, 2 * n))
    rhs[nz:nz + n, :n] = np.eye(n)
    rhs[nz + nc - n:, n:] = np.eye(n)
    Z = spla.splu(KKT).solve(rhs)[:nz]
    T = 0.5 * Z.T @ (Hs @ Z)
    return 0.5 * (T + T.T)


def test_are_route_at_n40_against_a_direct_transcription():
    """n = 40 (6 actuated coordinates; the closed form is rejected at every horizon): costs of random
    (x0, r) pairs from the ARE route against the Richardson-extrapolated direct transcription."""
    A, B = mechanical(40, 6, 40)
    Q, R, t0 = np.eye(40), np.eye(6), 3.0
    assert lq.outer_cost_matrices_closed_form(A, B, Q, R, t0) is None
    oc = lq.outer_cost_matrices(A, B, Q, R, t0)
    T1 = _transcription(A, B, Q, R, t0, 200)
    T2 = _transcription(A, B, Q, R, t0, 400)
    Tx = (4 * T2 - T1) / 3
    rng = np.random.default_rng(0)
    for _ in range(5):
        w = rng.normal(size=80)
        c = oc.cost(w[:40], w[40:])
        # reached: 1.8e-6, 5.7e-7, 2.7e-7 (the extrapolated transcription's own error, O(h^4))
        assert abs(w @ Tx @ w - c) <= 5e-6 * abs(c)
        assert abs(w @ T2 @ w - c) <= 1e-2 * abs(c) and w @ T2 @ w >= c * (1 - 1e-9)  # restricted inputs cost more


def test_beyond_double_precision_is_one_line_naming_the_cause():
    """n = 30 with two actuated coordinates: the gramian over t0 = 3 exceeds 1e16 in condition."""
    A, B = mechanical(30, 2, 30)
    msg = lq.outer_cost_matrices_are(A, B, np.eye(30), np.eye(2), 3.0)
    assert isinstance(msg, str) and "beyond double precision" in msg and "\n" not in msg
    with pytest.raises(SolverError, match="beyond double precision: the gramian of \\(A, B\\) over t0 = 3"):
        lq.outer_cost_matrices(A, B, np.eye(30), np.eye(2), 3.0)
