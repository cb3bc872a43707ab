"""Discrete-time fixed-endpoint LQ of Chapter 5: (5.2)-(5.5) and the lookups of Section 5.4.

Independent reference: direct transcription of (P5) (states and inputs as variables,
equality-constrained QP solved through its sparse KKT system with one right-hand side per
component of the fixed states, which yields the whole quadratic form of the minimum cost).
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from twostage.linear import lq
from twostage.errors import ConfigError
from twostage.linear.discrete import DiscreteLQ
from twostage.linear.lti import discretize_zoh, double_integrator, is_reachable


def rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


def _random_continuous(seed: int = 3):
    rng = np.random.default_rng(seed)
    A = 0.6 * rng.normal(size=(4, 4))
    B = rng.normal(size=(4, 2))
    M = rng.normal(size=(3, 4))
    Rm = rng.normal(size=(2, 2))
    assert is_reachable(A, B)
    return A, B, M.T @ M, Rm @ Rm.T + 0.5 * np.eye(2)


def _cases():
    di = double_integrator(2)
    Ar, Br, Qr, Rr = _random_continuous()
    return {
        "double_integrator": (di.A, di.B, np.eye(4), np.eye(2), 0.05),
        "random_reachable": (Ar, Br, Qr, Rr, 0.1),
    }


CASES = _cases()
N_O = 400


@pytest.fixture(scope="module", params=list(CASES))
def dlq(request) -> DiscreteLQ:
    A, B, Q, R, Ts = CASES[request.param]
    return DiscreteLQ.from_continuous(A, B, Q, R, Ts, N_O)


def kkt_quadratic_form(Ad, Bd, Qk, RD, N, fixed):
    """Min of 1/2 sum_{k<N} (|x_k|^2_{Qk[k]} + |u_k|^2_RD) s.t. x_{k+1} = Ad x_k + Bd u_k and
    x_j = w_i for (j, i) in ``fixed``; returns T with min cost = w^T T w, w = [w_0; w_1; ...]."""
    n, m = Bd.shape
    blk = n + m
    nz = N * blk + n                                   # z = [x0, u0, x1, u1, ..., x_N]
    Hs = sp.block_diag(
        [sp.csr_matrix(sp.block_diag([Qk[k], RD]).toarray()) for k in range(N)] + [sp.csr_matrix((n, n))],
        format="csr",
    )
    dyn = sp.lil_matrix((N * n, nz))
    for k in range(N):
        i, j = k * n, k * blk
        dyn[i:i + n, j:j + n] = -Ad
        dyn[i:i + n, j + n:j + blk] = -Bd
        dyn[i:i + n, j + blk:j + blk + n] = np.eye(n)
    fix = sp.lil_matrix((len(fixed) * n, nz))
    for r, (j, _) in enumerate(fixed):
        fix[r * n:(r + 1) * n, j * blk:j * blk + n] = np.eye(n)
    Cc = sp.vstack([dyn.tocsr(), fix.tocsr()], format="csc")
    nc = Cc.shape[0]
    KKT = sp.bmat([[Hs, Cc.T], [Cc, None]], format="csc")
    nw = 1 + max(i for _, i in fixed)
    rhs = np.zeros((nz + nc, nw * n))
    for r, (_, i) in enumerate(fixed):
        rhs[nz + N * n + r * n: nz + N * n + (r + 1) * n, i * n:(i + 1) * n] = np.eye(n)
    Z = spla.splu(KKT).solve(rhs)[:nz]
    T = 0.5 * Z.T @ (Hs @ Z)
    return 0.5 * (T + T.T)


def outer_transcription(d: DiscreteLQ, Ns: int) -> np.ndarray:
    return kkt_quadratic_form(d.Ad, d.Bd, [d.QD] * Ns, d.RD, Ns, [(0, 0), (Ns, 1)])


def xi_matrix(oc) -> np.ndarray:
    return np.block([[oc.Xi1, oc.Xi2], [oc.Xi2.T, oc.Xi3]])


# ---------------------------------------------------------------------------- recursions (5.4)
def test_boundary_conditions_and_structure_of_P(dlq):
    n = dlq.n
    assert np.all(dlq.S[N_O] == 0) and np.all(dlq.P[N_O] == 0) and np.array_equal(dlq.V[N_O], np.eye(n))
    assert dlq.S.shape == (N_O + 1, n, n) and dlq.H.shape == (N_O, dlq.m, n)
    # P_k <= 0, singular for the last steps: rank = rank [B, AB, ..., A^{j-1} B], j = steps to go
    assert list(dlq.P_rank[-3:]) == [4, 2, 0] and dlq.min_horizon == 2
    for k in (N_O - 1, N_O - 2, N_O - 10, 0):
        ev = np.linalg.eigvalsh(dlq.P[k])
        assert ev[-1] <= 1e-14 * max(1.0, abs(ev[0]))
    assert np.linalg.eigvalsh(dlq.P[N_O - 2])[-1] < 0
    assert np.linalg.eigvalsh(dlq.S[0])[0] >= -1e-12


def test_from_continuous_is_zoh_with_scaled_weights():
    A, B, Q, R, Ts = CASES["random_reachable"]
    d = DiscreteLQ.from_continuous(A, B, Q, R, Ts, 10)
    Ad, Bd = discretize_zoh(A, B, Ts)
    assert np.allclose(d.Ad, Ad) and np.allclose(d.Bd, Bd)
    assert np.allclose(d.QD, Ts * Q) and np.allclose(d.RD, Ts * R) and d.Ts == Ts


# ---------------------------------------------------------------------------- Xi^D vs transcription
@pytest.mark.parametrize("Ns", [2, 3, 17, 80, N_O])
def test_outer_cost_matrices_vs_direct_transcription(dlq, Ns):
    T = outer_transcription(dlq, Ns)
    oc = dlq.outer_cost(Ns)
    assert oc.horizon == Ns
    # reached: <= ~1e-12 (Ns >= 3), ~1e-11 at the shortest horizon Ns = 2 (ill-conditioned P)
    assert rel(xi_matrix(oc), T) < 1e-9
    # also the coupling block alone, although |Xi2| decays to ~2e-7 at Ns = N_o (reached <= 1e-13)
    n = dlq.n
    assert rel(oc.Xi2, T[:n, n:]) < 1e-9
    # the thesis's sums (5.3a)-(5.3c) (typo-corrected, see lq_discrete) give the same matrices
    assert rel(xi_matrix(dlq.outer_cost_sums(Ns)), T) < 1e-9


# ---------------------------------------------------------------------------- Remark 5.1 / (5.28)
def test_remark_5_1_and_lookup_5_28(dlq):
    # Remark 5.1: H_{k[Ns-1]} = H_{k+1[Ns]}, L_{k[Ns-1]} = L_{k+1[Ns]}
    for Ns in (3, 25, N_O):
        H1, L1 = dlq.gains(Ns - 1)
        H2, L2 = dlq.gains(Ns)
        assert H1.shape == (Ns - 1, dlq.m, dlq.n) and H2.shape == (Ns, dlq.m, dlq.n)
        assert np.array_equal(H1, H2[1:]) and np.array_equal(L1, L2[1:])
    # (5.28): a lookup in the long-horizon sequences equals solving (5.4) afresh with N_o = Ns
    for Ns in (2, 7, 60):
        fresh = DiscreteLQ(dlq.Ad, dlq.Bd, dlq.QD, dlq.RD, Ns)
        H, L = dlq.gains(Ns)
        assert np.allclose(fresh.H, H, rtol=1e-12, atol=1e-12 * np.abs(H).max())
        assert np.allclose(fresh.L, L, rtol=1e-12, atol=1e-12 * np.abs(L).max())
        assert rel(xi_matrix(fresh.outer_cost(Ns)), xi_matrix(dlq.outer_cost(Ns))) < 1e-12
    # consequence used in Section 5.4: re-planning from x_1 with Ns - 1 steps reproduces the tail
    rng = np.random.default_rng(4)
    x0, r = rng.normal(size=dlq.n), rng.normal(size=dlq.n)
    Ns = 30
    u, x = dlq.outer_controls(x0, Ns, r)
    u1, x1 = dlq.outer_controls(x[1], Ns - 1, r)
    assert rel(u1, u[1:]) < 1e-10 and rel(x1, x[1:]) < 1e-10


# ---------------------------------------------------------------------------- controls (5.5)
@pytest.mark.parametrize("Ns", [2, 9, 150])
def test_outer_control_5_5a_lands_on_switching_state(dlq, Ns):
    rng = np.random.default_rng(Ns)
    x0, r = rng.normal(size=dlq.n), rng.normal(size=dlq.n)
    u, x = dlq.outer_controls(x0, Ns, r)
    assert u.shape == (Ns, dlq.m) and x.shape == (Ns + 1, dlq.n)
    assert np.linalg.norm(x[Ns] - r) < 1e-9 * (np.linalg.norm(r) + np.linalg.norm(x0))
    # the cost of (P5)'s outer stage, 1/2 sum (|u|^2_RD + |x|^2_QD), equals the (EP5) quadratic form
    J = 0.5 * sum(u[k] @ dlq.RD @ u[k] + x[k] @ dlq.QD @ x[k] for k in range(Ns))
    assert abs(J - dlq.outer_cost(Ns).cost(x0, r)) < 1e-10 * J
    k = Ns // 2
    assert np.allclose(dlq.outer_control(k, x[k], Ns, r), u[k], rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("n_steps", [2, 5, 60, 100])
def test_inner_controls_5_5b_land_with_delta_cost(dlq, n_steps):
    rng = np.random.default_rng(n_steps)
    r_Ns, r_N = rng.normal(size=dlq.n), rng.normal(size=dlq.n)
    u, x = dlq.inner_controls(n_steps, r_Ns, r_N)
    assert u.shape == (n_steps, dlq.m) and np.array_equal(x[0], r_Ns)
    # open-loop arc: rounding is amplified by |A^j| (random case is unstable, |A^100| ~ 1e4)
    amp = max(1.0, np.linalg.norm(np.linalg.matrix_power(dlq.Ad, n_steps), 2))
    assert np.linalg.norm(x[-1] - r_N) < 1e-11 * amp * (np.linalg.norm(r_N) + np.linalg.norm(r_Ns))
    effort = 0.5 * sum(uk @ dlq.RD @ uk for uk in u)
    c = dlq.inner_cost(n_steps, r_Ns, r_N)
    # |effort - c| = 1/2 |nu^T (Delta nu - e)|: bounded by eps * cond(Delta) (cond up to 4e9 for the
    # unstable random system over 100 steps; reached 7e-9 there, <= 1e-13 for the double integrator)
    assert abs(effort - c) < (1e-10 + 1e-16 * np.linalg.cond(dlq.delta(n_steps))) * c
    # (5.3d) written out for (Ns, N) = (7, 7 + n_steps): depends on N - Ns only
    Ns, N = 7, 7 + n_steps
    RDi = np.linalg.inv(dlq.RD)
    Dsum = sum(
        np.linalg.matrix_power(dlq.Ad, N - 1 - k) @ dlq.Bd @ RDi @ dlq.Bd.T
        @ np.linalg.matrix_power(dlq.Ad.T, N - 1 - k)
        for k in range(Ns, N)
    )
    assert rel(dlq.delta(n_steps), Dsum) < 1e-10
    # independent: minimum-energy transcription (Q = 0) over n_steps
    if n_steps <= 60:
        T = kkt_quadratic_form(dlq.Ad, dlq.Bd, [np.zeros((dlq.n, dlq.n))] * n_steps, dlq.RD, n_steps,
                               [(0, 0), (n_steps, 1)])
        w = np.concatenate([r_Ns, r_N])
        assert abs(w @ T @ w - c) < 1e-9 * c


def test_two_stage_P5_transcription_equals_EP5_cost(dlq):
    """The 1/2 conventions of (P5) and (EP5)/(5.3) agree: whole-problem KKT with fixed r_Ns, r_N."""
    Ns, N = 40, 65
    n = dlq.n
    Qk = [dlq.QD] * Ns + [np.zeros((n, n))] * (N - Ns)            # no state cost in the inner stage
    T = kkt_quadratic_form(dlq.Ad, dlq.Bd, Qk, dlq.RD, N, [(0, 0), (Ns, 1), (N, 2)])
    oc = dlq.outer_cost(Ns)
    Di = np.linalg.inv(dlq.delta(N - Ns))
    Aj = np.linalg.matrix_power(dlq.Ad, N - Ns)
    Z = np.zeros((n, n))
    EP5 = np.block([
        [oc.Xi1, oc.Xi2, Z],
        [oc.Xi2.T, oc.Xi3 + 0.5 * Aj.T @ Di @ Aj, -0.5 * Aj.T @ Di],
        [Z, -0.5 * Di @ Aj, 0.5 * Di],
    ])
    assert rel(EP5, T) < 1e-9


# ---------------------------------------------------------------------------- conditioning / short horizons
def test_short_horizons_with_singular_P(dlq):
    with pytest.raises(ConfigError):
        dlq.outer_cost(1)                  # P_{N_o-1} singular: one step cannot reach an arbitrary state
    with pytest.raises(ConfigError):
        dlq.inner_cost(1, np.ones(dlq.n), np.zeros(dlq.n))
    with pytest.raises(ConfigError):
        dlq.outer_cost(N_O + 1)
    # the pseudo-inverse gains still give the exact (unique) control when r is one-step reachable
    rng = np.random.default_rng(8)
    x0, w = rng.normal(size=dlq.n), rng.normal(size=dlq.m)
    r = dlq.Ad @ x0 + dlq.Bd @ w
    u, x = dlq.outer_controls(x0, 1, r)
    assert np.allclose(u[0], w, rtol=1e-10, atol=1e-10) and np.allclose(x[1], r, rtol=1e-12, atol=1e-12)
    # all gains are finite, including the last (singular-P) steps
    assert np.all(np.isfinite(dlq.H)) and np.all(np.isfinite(dlq.L))


def test_argument_errors():
    A, B, Q, R, Ts = CASES["double_integrator"]
    Ad, Bd = discretize_zoh(A, B, Ts)
    with pytest.raises(ConfigError):
        DiscreteLQ(Ad, Bd, Ts * Q, Ts * R, 0)
    with pytest.raises(ConfigError):
        DiscreteLQ(Ad, Bd, Ts * Q, -R, 10)
    with pytest.raises(ConfigError):
        DiscreteLQ(Ad, Bd[:3], Ts * Q, Ts * R, 10)
    d = DiscreteLQ(Ad, Bd, Ts * Q, Ts * R, 10)
    with pytest.raises(ConfigError):
        d.gains(11)
    with pytest.raises(ConfigError):
        d.outer_control(5, np.zeros(4), 5, np.zeros(4))


# ---------------------------------------------------------------------------- continuous limit
def test_discrete_xi_converge_to_continuous_xi_first_order():
    """Q^D = Ts Q, R^D = Ts R: Xi^D(t0/Ts) -> Xi(t0) of (4.31) as Ts -> 0, error O(Ts) (rectangle rule)."""
    di = double_integrator(2)
    Q, R, t0 = np.eye(4), np.eye(2), 3.0
    Xi = xi_matrix(lq.outer_cost_matrices(di.A, di.B, Q, R, t0))
    errs = []
    for Ts in (0.02, 0.01, 0.005):
        Ns = int(round(t0 / Ts))
        d = DiscreteLQ.from_continuous(di.A, di.B, Q, R, Ts, Ns)
        errs.append(rel(xi_matrix(d.outer_cost(Ns)), Xi))
    assert errs[-1] < 5e-3
    assert all(1.8 < errs[i] / errs[i + 1] < 2.2 for i in range(2)), errs
