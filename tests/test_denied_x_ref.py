"""A reference state x_ref in the denied area (issue 22, part 2).

The discrete outer stage of (5.3) with the stage cost ``1/2 (|u_k|^2_{R^D} + |x_k - x_ref|^2_{Q^D})`` over ``h``
steps from ``x`` to ``x_h = r`` has the exact value ``V0(x - x_s, r - x_s) - mu^T (r - x) + h c_s`` with the
discrete steady state ``(A^D - I) x_s + B^D u_s = 0`` (:func:`twostage.linear.affine.steady_state` with
``discrete=True``, :class:`~twostage.linear.affine.AffineOuter` with ``t0 = h``) and ``V0`` the thesis's
``Xi^D`` of :class:`twostage.linear.discrete.DiscreteLQ`; the optimal controls are the thesis's feedback
(5.27) about the steady state, ``u_k = u_s - H_k (x_k - x_s) - L_k (r - x_s)``.  Both are checked against the
equality-constrained QP of the same problem written out directly (the controls as unknowns, solved by its
KKT system), on a ZOH drag vehicle with a reference velocity (not a steady state) and with one that is, and
below the controllability index.  Then the problem: (EP5) and one (P-MPC(Ns)) by IPOPT with x_ref, their
values against the rollout of the documented cost along their own controls; the batched solver (its cost
coefficients with the affine part, its values with ``h c_s``) against IPOPT in a closed-loop trial.
"""
from __future__ import annotations

import numpy as np
import pytest

from twostage.linear.discrete import DiscreteLQ
from twostage.linear.lti import discretize_zoh
from twostage.linear.affine import AffineOuter, steady_state

TS = 0.2
A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -0.5, 0], [0, 0, 0, -0.5]], dtype=float)
B = np.array([[0, 0], [0, 0], [1, 0], [0, 1]], dtype=float)


def direct_qp(Ad, Bd, QD, RD, x0, r, h, x_ref):
    """min 1/2 sum_{k<h} |u_k|^2_RD + |x_k - x_ref|^2_QD  s.t. x_h = r, the controls as unknowns (KKT)."""
    n, m = Bd.shape
    # x_k = Ak x0 + Gk U (U stacked controls)
    Ak = [np.linalg.matrix_power(Ad, k) for k in range(h + 1)]
    G = [np.hstack([Ak[k - 1 - j] @ Bd if j < k else np.zeros((n, m)) for j in range(h)]) for k in range(h + 1)]
    Hq = np.kron(np.eye(h), RD) + sum(G[k].T @ QD @ G[k] for k in range(h))
    g = sum(G[k].T @ QD @ (Ak[k] @ x0 - x_ref) for k in range(h))
    c = 0.5 * sum((Ak[k] @ x0 - x_ref) @ QD @ (Ak[k] @ x0 - x_ref) for k in range(h))
    K = np.block([[Hq, G[h].T], [G[h], np.zeros((n, n))]])
    # least squares: below the controllability index the multiplier is not unique (r must be reachable)
    sol = np.linalg.lstsq(K, np.concatenate([-g, r - Ak[h] @ x0]), rcond=None)[0]
    U = sol[:h * m]
    assert np.abs(G[h] @ U + Ak[h] @ x0 - r).max() <= 1e-9 * max(1.0, np.abs(r).max())
    return float(0.5 * U @ Hq @ U + g @ U + c), U.reshape(h, m)


@pytest.mark.parametrize("x_ref", [[2.0, 1.0, 0.5, -0.3], [2.0, 1.0, 0.0, 0.0]])
@pytest.mark.parametrize("h", [3, 7, 15])
def test_discrete_affine_outer_value_and_controls(x_ref, h):
    Ad, Bd = discretize_zoh(A, B, TS)
    QD, RD = TS * np.diag([1, 1, 0.2, 0.2]), TS * np.eye(2)
    lq = DiscreteLQ(Ad, Bd, QD, RD, 20)
    x_ref = np.array(x_ref)
    st = steady_state(Ad, Bd, QD, RD, x_ref, discrete=True)
    np.testing.assert_allclose(Ad @ st.x + Bd @ st.u, st.x, atol=1e-12)
    x0 = np.array([8.0, -3.0, 0.0, 2.0])
    rng = np.random.default_rng(h)
    aff = AffineOuter(lq.outer_cost(h), st, x0, h)
    for r in [np.array([4.0, 0.5, -1.0, 1.0]), *rng.normal(scale=3.0, size=(3, 4))]:
        value, U = direct_qp(Ad, Bd, QD, RD, x0, r, h, x_ref)
        assert aff.cost(r) == pytest.approx(value, rel=1e-9, abs=1e-9)
        # the quadratic + linear + constant form of (EP5): r^T Xi3 r + 2 h^T r + kappa
        assert float(r @ lq.outer_cost(h).Xi3 @ r + 2 * aff.lin @ r + aff.const) == pytest.approx(value, rel=1e-9)
        # the feedback (5.27) about the steady state gives the QP's controls and reaches r
        Hs, Ls = lq.gains(h)
        x = x0.copy()
        for k in range(h):
            u = st.u - Hs[k] @ (x - st.x) - Ls[k] @ (r - st.x)
            np.testing.assert_allclose(u, U[k], atol=1e-8 * max(1.0, np.abs(U).max()))
            x = Ad @ x + Bd @ u
        np.testing.assert_allclose(x, r, atol=1e-8)


@pytest.mark.parametrize("h", [2, 3])
def test_short_horizons_below_the_controllability_index(h):
    """h < c (a single-input chain, c = 4): on the reachable switching states the pseudo-inverse terms of
    OuterTerms with the steady state give the direct QP's value."""
    from twostage.denied.problem import OuterTerms

    Ad, Bd = discretize_zoh(np.diag(np.ones(3), 1), np.array([[0], [0], [0], [1.0]]), 0.3)
    QD, RD = 0.3 * np.diag([1, 0.5, 0.2, 0.1]), 0.3 * np.eye(1)
    lq = DiscreteLQ(Ad, Bd, QD, RD, 10)
    assert lq.min_horizon == 4
    x_ref, x0 = np.array([1.0, 0.7, -0.4, 0.3]), np.array([3.0, -1, 0.5, 0.2])
    st = steady_state(Ad, Bd, QD, RD, x_ref, discrete=True)
    terms = OuterTerms.build(lq, h, np.eye(4)[:2])
    rng = np.random.default_rng(h)
    for _ in range(3):
        r = x0.copy()
        for _k in range(h):                                   # a reachable r: any controls applied for h steps
            r = Ad @ r + Bd @ rng.normal(size=1)
        assert np.abs(terms.reach_residual(x0, r)).max() <= 1e-12
        value, _ = direct_qp(Ad, Bd, QD, RD, x0, r, h, x_ref)
        assert AffineOuter(terms, st, x0, h).cost(r) == pytest.approx(value, rel=1e-9, abs=1e-12)


# ------------------------------------------------------------------------------- x_ref in the denied area
X_REF = [2.0, -1.0, 0.5, -0.5]          # a position and a velocity: not a steady state of the double integrator


@pytest.fixture(scope="module")
def problems():
    from twostage.denied.examples import thesis_example
    return thesis_example(Ns_max=20, x_ref=X_REF), thesis_example(Ns_max=20)


def _rollout_cost(pr, x, h, r_Ns):
    """The documented outer cost 1/2 sum_{k<h} |u_k|^2_RD + |x_k - x_ref|^2_QD along the feedback (5.27) from x."""
    xs = pr.outer_trajectory(x, h, r_Ns)
    us = [pr.outer_control(xs[k], h - k, r_Ns) for k in range(h)]
    d = xs[:h] - pr.x_ref
    return 0.5 * sum(u @ pr.RD @ u + e @ pr.QD @ e for u, e in zip(us, d)), xs[-1]


def test_nominal_plan_with_x_ref(problems):
    """(EP5) with the affine outer stage: certified, its value is the realised cost of its own noiseless controls
    (the documented formula with x_ref), which reach r_Ns and r_N; x_ref changes the answer."""
    pr, base = problems
    pl, pb = pr.nominal_plan(15), base.nominal_plan(15)
    assert pl.p4.strong_duality and pl.path == "p4"
    assert pl.value == pytest.approx(pr.realized_cost(pl.x, pl.u, 15), rel=1e-10)
    np.testing.assert_allclose(pl.x[15], pl.r_Ns, atol=1e-10)
    np.testing.assert_allclose(pl.x[-1], pl.r_N, atol=1e-10)
    assert abs(pl.value - pb.value) > 1.0
    assert pr.to_dict()["x_ref"] == X_REF and "x_ref" not in base.to_dict()


@pytest.mark.parametrize("h", [12, 15])
def test_pmpc_ipopt_path_with_x_ref(problems, h):
    """One (P-MPC(Ns)) by IPOPT at x0: feasible; its value is the documented cost of its plan (the feedback rolled
    out to r_Ns plus the inner cost); the definition's objective is that value less the constant h c_s."""
    import casadi as ca

    from twostage.denied import pmpc_model
    from twostage.denied.pmpc import PMPCSolver

    pr, _ = problems
    x = np.asarray(pr.x0, float)
    res = PMPCSolver(pr).solve(h, x)
    assert res.feasible and res.violation <= 1e-6
    outer, reached = _rollout_cost(pr, x, h, res.r_Ns)
    np.testing.assert_allclose(reached, res.r_Ns, atol=1e-10)
    assert res.value == pytest.approx(outer + pr.inner_cost_value(res.r0i, res.r_N), rel=1e-9)
    t = pr.outer_terms(h)
    D = lambda a: ca.DM(np.asarray(a, float))                                       # noqa: E731
    rows = pmpc_model.definition(pr, r=D(res.r_Ns), s=D(res.r_s), r0=D(res.r0i), rN=D(res.r_N), w=ca.DM.zeros(0),
                                 x=D(x), Xi1=D(t.Xi1), Xi2=D(t.Xi2), Xi3=D(t.Xi3), Vo=D(pr.outer_vertices(h)),
                                 Vi=D(pr.inner_vertices), M=None, q=0, ball=True)
    assert float(rows.f) == pytest.approx(res.value - h * pr.steady.cost_rate, rel=1e-9)


def test_the_batched_solver_takes_x_ref_and_agrees_with_ipopt(problems):
    """The fast path with x_ref: the same (P-MPC(Ns)) values as IPOPT from the same point at every candidate horizon of
    the first steps (the batch's value = the definition's cost + h c_s), then one closed-loop trial: the same plans
    (Ns* at every step), switch step and outcome, the states within 1e-6."""
    from twostage.denied import UniformSampler, simulate_trial
    from twostage.denied.controllers import RobustMPCController

    pr, _ = problems
    runs = {}
    for name in ("fast", "ipopt"):
        c = RobustMPCController(pr, solver=name)
        rec = simulate_trial(pr, lambda _p, c=c: c, UniformSampler(pr.W), np.random.default_rng(3))
        runs[name] = (c, rec)
    (cf, rf), (ci, ri) = runs["fast"], runs["ipopt"]
    assert cf.solver.n_fast > 0                                          # the batch answered
    assert [p.Ns_star for p in cf.plans] == [p.Ns_star for p in ci.plans]
    assert (rf.switch_step, rf.success) == (ri.switch_step, ri.success)
    np.testing.assert_allclose(rf.states, ri.states, atol=1e-6)
    # the last step's batch answers: each value is the documented cost of its own point (outer value with h c_s)
    last = [r for r in cf._prev.values() if r.outcome == "fast" and r.feasible]
    assert last
    for r in last:
        x_last = rf.states[r.Ns - r.h]                                   # the step j = Ns - h it was solved at
        want = pr.outer_cost_value(x_last, r.h, r.r_Ns) + pr.inner_cost_value(r.r0i, r.r_N)
        assert r.value == pytest.approx(want, rel=1e-9)
    for pf, pi in zip(cf.plans, ci.plans):
        if pf.cost is not None and pi.cost is not None:
            assert pf.cost == pytest.approx(pi.cost, rel=1e-6)


def test_the_config_takes_x_ref(problems):
    from twostage.config.denied_area import build_denied_area
    from twostage.examples import example_path

    import yaml
    cfg = yaml.safe_load(example_path("thesis-ch5").read_text())
    cfg["weights"]["x_ref"] = X_REF
    built, _ = build_denied_area(cfg)
    assert list(built.x_ref) == X_REF and built.to_dict()["x_ref"] == X_REF
    cfg["weights"]["x_ref"] = [0, 0, 0, 0]                   # zero: the thesis's problem
    assert build_denied_area(cfg)[0].x_ref is None
