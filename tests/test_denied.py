"""Denied-area problem (Chapter 5): (EP5), (P7), (P8), (P-MPC(Ns)), feasibility confirmation, p = 3.

Every optimiser result is compared with an independent computation:

* (EP5) against a condensed direct transcription of (P5) (inputs as variables) with the switching
  position scanned on the boundary and the rest solved in closed form (KKT, target multiplier by
  root finding);
* (P-MPC(Ns)) and (P8) against a scan of the boundary point ``r_s`` with, for each ``r_s``, the then
  convex remainder solved by cvxpy/CLARABEL, using maps from ``DiscreteLQ.transition``, the cost
  matrices of the sums (5.3) and hulls from scipy (not the package's set code); for ``h = 1`` the
  reachable switching states are parametrised by the input directly;
* lifted membership against an explicit 4-D hull of ``W^o``.
"""
import math
import warnings

import cvxpy as cp
import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar
from scipy.spatial import ConvexHull

from twostage import ConfigError
from twostage.denied import (DeniedAreaProblem, NominalController, PMPCSolver, RobustMPCController,
                             RobustPlanController, SequenceSampler, UniformSampler, VertexSampler, check_record,
                             example_3d, feasibility_oracle, simulate_trial, thesis_example)
from twostage.sets import Polytope


@pytest.fixture(scope="module")
def pr():
    return thesis_example()


@pytest.fixture(scope="module")
def solver(pr):
    return PMPCSolver(pr)


TIGHT = dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)


def rel(a, b):
    return abs(a - b) / max(1.0, abs(b))


# ============================================================================ validation
def test_problem_validation():
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    W = Polytope.box([0.1] * 4)
    base = dict(A=A, B=B, Ts=0.1, Q=np.eye(4), R=np.eye(2), D_p=np.eye(2), d1=4.0, d2=2.0,
                x0=[10.0, 0, 2, -5], W=W, Ns_max=30, inner_steps=5)
    DeniedAreaProblem(**base)

    def bad(match, **kw):
        with pytest.raises(ConfigError, match=match):
            DeniedAreaProblem(**{**base, **kw})

    bad("^d2", d2=4.0)
    bad("^x0", x0=[3.0, 0, 0, 0])
    bad("^x0", x0=[3.0, 0, 0])
    bad("^W: must contain the origin", W=Polytope.box([0.1] * 4, center=[0.2, 0, 0, 0]))
    bad("^W: dimension", W=Polytope.box([0.1] * 2))
    bad("^W: the predicted set of terminal states", W=Polytope.box([0.9] * 4))
    bad("^D_p", D_p=-np.eye(2))
    bad("^D_p", D_p=np.eye(3))
    bad("^A", A=np.zeros((2, 2)), B=np.zeros((2, 1)))
    bad("^Ns_max", Ns_max=0)
    bad("^inner_steps", inner_steps=1)
    bad("^Ts", Ts=-0.1)
    bad("^R", R=np.zeros((2, 2)))
    # W given as (G, g) and as vertices
    P1 = DeniedAreaProblem(**{**base, "W": (np.vstack([np.eye(4), -np.eye(4)]), np.full(8, 0.1))})
    P2 = DeniedAreaProblem(**{**base, "W": W.vertices})
    assert np.allclose(P1.outer_vertices(2), P2.outer_vertices(2))


def test_problem_accepts_the_configuration_shortcuts():
    """Q=1, flat-list diagonals, D_p=1 and W as a box half-width mean what they mean in a YAML file."""
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    full = DeniedAreaProblem(A=A, B=B, Ts=0.1, Q=np.diag([1.0, 2, 3, 4]), R=2 * np.eye(2), D_p=np.eye(2), d1=4.0,
                             d2=2.0, x0=[10.0, 0, 2, -5], W=Polytope.box([0.1, 0.1, 0.05, 0.05]), Ns_max=12)
    short = DeniedAreaProblem(A=A.tolist(), B=B.tolist(), Ts=0.1, Q=[1, 2, 3, 4], R=2, D_p=1, d1=4, d2=2,
                              x0=[10, 0, 2, -5], W=[0.1, 0.1, 0.05, 0.05], Ns_max=12.0)
    assert short.to_dict() == full.to_dict()
    box = Polytope.box([0.1] * 4)
    ref = DeniedAreaProblem(A=A, B=B, Ts=0.1, Q=np.eye(4), R=np.eye(2), D_p=np.eye(2), d1=4.0, d2=2.0,
                            x0=[10.0, 0, 2, -5], W=box, Ns_max=12)
    for W in (0.1, [0.1] * 4, np.full(4, 0.1), {"box": 0.1}, {"vertices": box.vertices},
              {"G": box.H[0], "g": box.H[1]}):
        pr = DeniedAreaProblem(A=A, B=B, Ts=0.1, Q=1, R=1, D_p=1, d1=4, d2=2, x0=[10, 0, 2, -5], W=W, Ns_max=12)
        assert pr.W.box_bounds is not None
        np.testing.assert_allclose(pr.W.box_bounds, ref.W.box_bounds, atol=1e-15)
        assert pr.to_dict()["horizons"] == ref.to_dict()["horizons"]
    base = dict(A=A, B=B, Ts=0.1, Q=1, R=1, D_p=1, d1=4, d2=2, x0=[10, 0, 2, -5], W=0.1, Ns_max=12)

    def bad(match, **kw):
        with pytest.raises(ConfigError, match=match):
            DeniedAreaProblem(**{**base, **kw})

    bad(r"^Q: expected shape \(4, 4\) \(n = 4 states\), got \(2, 2\)", Q=[[1, 0], [0, 1]])
    bad("^Q: diagonal has 3 entries, expected 4", Q=[1, 1, 1])
    bad("^R: must be positive definite", R=0)
    bad(r"^D_p: must be a number \(multiple of I\), a flat list \(diagonal\) or a list of rows", D_p="1")
    bad("^W: box half-widths must be positive", W=-0.1)
    bad("^W: box half-widths must be positive", W=[0.1, 0.1, 0.0, 0.1])
    bad("^W: expected 4 entries", W=[0.1] * 3)
    bad("^W: must be a Polytope", W=True)
    bad("^W: a mapping needs exactly one of", W={"box": 0.1, "vertices": [[0, 0, 0, 0]]})
    bad("^Ns_max: must be an integer", Ns_max=12.5)
    bad("^Ns_max: must be at most 1000", Ns_max=10 ** 6)
    bad("^d1: must be a number", d1="4")
    bad("^x0: expected 4 entries", x0=[10, 0, 2])
    assert repr(ref).startswith("DeniedAreaProblem(n=4, m=2, p=2, position=(0, 1), Ts=0.1, area=r=4 at [0, 0], "
                                "target=r=2 at [0, 0]") and "\n" not in repr(ref)


# ============================================================================ (EP5) and (5.5)
def _condensed(pr, Ns):
    """(P5) with inputs as variables: cost 1/2 u^T H u + f^T u + const, x_k = Phi_k x0 + Gam_k u."""
    N = Ns + pr.inner_steps
    n, m = pr.n, pr.m
    Phi, Gam = [np.eye(n)], [np.zeros((n, N * m))]
    for k in range(N):
        Phi.append(pr.Ad @ Phi[-1])
        G = pr.Ad @ Gam[-1]
        G[:, k * m:(k + 1) * m] += pr.Bd
        Gam.append(G)
    H = np.kron(np.eye(N), pr.RD)
    f = np.zeros(N * m)
    const = 0.0
    for k in range(Ns):
        H += Gam[k].T @ pr.QD @ Gam[k]
        f += Gam[k].T @ pr.QD @ Phi[k] @ pr.x0
        const += 0.5 * pr.x0 @ Phi[k].T @ pr.QD @ Phi[k] @ pr.x0
    return Phi, Gam, H, f, const


def _p5_at_angle(pr, data, Ns, theta):
    """min of (P5) with the switching position fixed at angle theta (D_p = I): KKT, target by root finding."""
    Phi, Gam, H, f, const = data
    N = Ns + pr.inner_steps
    C = pr.C
    E = C @ Gam[Ns]
    e = pr.d1 * np.array([np.cos(theta), np.sin(theta)]) - C @ Phi[Ns] @ pr.x0
    T = C @ Gam[N]
    t0 = C @ Phi[N] @ pr.x0
    k = E.shape[0]

    def solve(lam):
        K = np.block([[H + 2 * lam * T.T @ T, E.T], [E, np.zeros((k, k))]])
        rhs = np.concatenate([-(f + 2 * lam * T.T @ t0), e])
        return np.linalg.solve(K, rhs)[: H.shape[0]]

    def excess(lam):
        return float(np.sum((t0 + T @ solve(lam)) ** 2) - pr.d2 ** 2)

    lam = 0.0
    if excess(0.0) > 0:
        hi = 1.0
        while excess(hi) > 0:
            hi *= 4
        lam = brentq(excess, 0.0, hi, xtol=1e-14, rtol=1e-14)
    u = solve(lam)
    return 0.5 * u @ H @ u + f @ u + const, u


@pytest.mark.parametrize("Ns", [19, 8, 26])
def test_ep5_equals_direct_transcription_of_p5(pr, Ns):
    plan = pr.nominal_plan(Ns)
    data = _condensed(pr, Ns)
    th = np.linspace(-np.pi, np.pi, 361)
    vals = np.array([_p5_at_angle(pr, data, Ns, t)[0] for t in th])
    i = int(np.argmin(vals))
    res = minimize_scalar(lambda t: _p5_at_angle(pr, data, Ns, t)[0], bounds=(th[i - 1], th[i + 1]),
                          method="bounded", options={"xatol": 1e-12})
    assert rel(plan.value, res.fun) < 1e-5
    assert plan.value >= res.fun - 1e-6 * abs(res.fun)       # EP5 is a certified global optimum
    assert plan.p4.strong_duality
    # the same switching state and terminal state
    _, u = _p5_at_angle(pr, data, Ns, res.x)
    Phi, Gam = data[0], data[1]
    xs = Phi[Ns] @ pr.x0 + Gam[Ns] @ u
    xN = Phi[-1] @ pr.x0 + Gam[-1] @ u
    np.testing.assert_allclose(plan.r_Ns, xs, atol=1e-4)
    np.testing.assert_allclose(plan.r_N, xN, atol=1e-4)


@pytest.mark.parametrize("feedback", [True, False])
def test_controls_5_5_land_on_the_planned_states(pr, feedback):
    plan = pr.best_nominal_plan()
    assert plan.Ns == 19                  # the (EP5) optimum over Ns for (5.61)-(5.63)
    ctrl = NominalController(pr, feedback=feedback)
    zeros = SequenceSampler(np.zeros((plan.N, pr.n)), pr.W)
    rec = simulate_trial(pr, None, zeros, np.random.default_rng(0), controller=ctrl)
    assert rec.switch_step == plan.Ns and rec.N == plan.N
    np.testing.assert_allclose(rec.states[plan.Ns], plan.r_Ns, atol=1e-8)
    np.testing.assert_allclose(rec.states[plan.N], plan.r_N, atol=1e-8)
    assert pr.d_norm(rec.states[plan.Ns]) == pytest.approx(pr.d1, abs=1e-8)
    assert pr.d_norm(rec.states[plan.N]) <= pr.d2 + 1e-8
    assert rec.cost == pytest.approx(plan.value, rel=1e-9)
    check_record(pr, rec)


# ============================================================================ independent (P-MPC) / (P8)
def _maps(pr, h):
    """Phibar_[Ns](Ns, i+1), i = 0..Ns-1 for Ns = h (j = 0), from DiscreteLQ.transition."""
    return [pr.lq.transition(h, h, i + 1) for i in range(h)]


def _hull2(points):
    h = ConvexHull(points)
    return points[h.vertices]


def _position_polygon(pr, maps):
    cur = np.zeros((1, 2))
    Vw = pr.W.vertices
    for M in maps:
        term = Vw @ (pr.C @ M).T
        if np.max(np.abs(term)) < 1e-12:
            continue
        cur = _hull2((cur[:, None, :] + term[None, :, :]).reshape(-1, 2))
    return cur


class IndependentPMPC:
    """(P-MPC(Ns)) at j = 0 (horizon h) with r_s fixed at angle theta solved by cvxpy; scan + refine."""

    def __init__(self, pr, h, x, *, ball=True, membership="lifted"):
        self.pr, self.h, self.x = pr, h, np.asarray(x, float)
        n, p = pr.n, pr.p
        maps = _maps(pr, h)
        Vo = _position_polygon(pr, maps)
        Vi = _position_polygon(pr, [np.linalg.matrix_power(pr.Ad, k) for k in range(pr.inner_steps)])
        self.nvec = cp.Parameter(p)
        r0, rN = cp.Variable(n), cp.Variable(n)
        x = self.x
        cons = []
        if h == 1:                         # r reachable in one step: r = A x + B u, cost 1/2 (|u|_R^2 + |x|_Q^2)
            u = cp.Variable(pr.m)
            r = pr.Ad @ x + pr.Bd @ u
            outer = 0.5 * cp.quad_form(u, pr.RD) + 0.5 * float(x @ pr.QD @ x)
        else:
            r = cp.Variable(n)
            oc = pr.lq.outer_cost_sums(h)
            outer = float(x @ oc.Xi1 @ x) + 2 * (oc.Xi2.T @ x) @ r + cp.quad_form(r, oc.Xi3)
        e = pr.A_inner @ r0 - rN
        obj = outer + 0.5 * cp.quad_form(e, pr.Delta_inv)
        c = pr.C @ r
        rho = float(np.linalg.norm(x[:p]))
        for v in Vo:
            cons.append((c + v) @ self.nvec >= pr.d1 ** 2)        # (5.41) with |r_s|_D = d1
            if ball:
                cons.append(cp.norm(c + v) <= rho)                 # (5.44)
        for v in Vi:
            cons.append(cp.norm(pr.C @ rN + v) <= pr.d2)           # (5.24) (D_p = I)
        if membership == "lifted":
            w = cp.Variable((h, n))
            cons += [r0 == r + sum(maps[i] @ w[h - 1 - i] for i in range(h)), w <= 0.1, w >= -0.1]
        else:                               # explicit H-representation of W^o (small h only)
            pts = np.zeros((1, n))
            for M in maps:
                pts = (pts[:, None, :] + (pr.W.vertices @ M.T)[None]).reshape(-1, n)
            hull = ConvexHull(pts)
            Aeq, beq = hull.equations[:, :-1], hull.equations[:, -1]
            cons.append(Aeq @ (r0 - r) + beq <= 0)
            self.hull = (Aeq, beq)
        self.prob = cp.Problem(cp.Minimize(obj), cons)
        self.r = r

    def value(self, theta):
        s = self.pr.d1 * np.array([np.cos(theta), np.sin(theta)])
        self.nvec.value = s
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")      # "inaccurate" at 1e-10 is still far below the 1e-5 asserted
                self.prob.solve(solver="CLARABEL", **TIGHT)
        except cp.error.SolverError:
            return math.inf
        return self.prob.value if self.prob.status in ("optimal", "optimal_inaccurate") else math.inf

    def minimum(self, n_scan=120):
        th = np.linspace(-np.pi, np.pi, n_scan, endpoint=False)
        vals = np.array([self.value(t) for t in th])
        if not np.any(np.isfinite(vals)):
            return math.inf, None
        i = int(np.argmin(vals))
        d = th[1] - th[0]
        res = minimize_scalar(self.value, bounds=(th[i] - d, th[i] + d), method="bounded",
                              options={"xatol": 1e-9})
        return min(res.fun, vals[i]), res.x


def _near_state(pr):
    """A state near the boundary where the ball constraint (5.44) binds (from the nominal plan)."""
    return pr.best_nominal_plan().x[18]


@pytest.mark.parametrize("case", [("x0", 16), ("x0", 2), ("x0", 1), ("near", 1), ("near", 3)])
def test_pmpc_matches_independent_scan(pr, solver, case):
    which, h = case
    x = pr.x0 if which == "x0" else _near_state(pr)
    ours = solver.solve_multistart(h, x, n_starts=6)
    ref, theta = IndependentPMPC(pr, h, x).minimum()
    assert ours.feasible and np.isfinite(ref)
    assert rel(ours.value, ref) < 1e-5
    assert ours.violation <= pr.feas_tol
    # the returned point satisfies every constraint of the thesis's formulation
    res = pr.psss_residuals(h, x, ours.r_Ns, ours.r_s)
    assert np.min(res["sep"]) >= -1e-6 and np.min(res["ball"]) >= -1e-6
    assert abs(res["sphere"][0]) <= 1e-6
    assert np.min(pr.psts_residuals(ours.r_N)) >= -1e-6


def test_ball_constraint_binds_at_the_near_state(pr, solver):
    x = _near_state(pr)
    free = IndependentPMPC(pr, 3, x, ball=False).minimum()[0]
    ours = solver.solve(3, x)
    assert ours.value > free + 1e-3          # (5.44) changes the optimum there: the test above is not vacuous
    assert np.min(pr.psss_residuals(3, x, ours.r_Ns, ours.r_s)["ball"]) < 1e-5


def test_lifted_membership_agrees_with_explicit_hull(pr, solver):
    h = 2
    x = pr.x0
    lifted = IndependentPMPC(pr, h, x)
    explicit = IndependentPMPC(pr, h, x, membership="explicit")
    for t in (-0.3, -0.1, 0.0, 0.2):
        assert explicit.value(t) == pytest.approx(lifted.value(t), rel=1e-8)
    ours = solver.solve_multistart(h, x)
    A, b = explicit.hull
    assert np.max(A @ (ours.r0i - ours.r_Ns) + b) <= 1e-7          # r0i - r_Ns in W^o (explicit hull)
    assert ours.value == pytest.approx(explicit.minimum()[0], rel=1e-5)


def test_p8_matches_independent_scan(pr):
    ctrl = RobustPlanController(pr, Ns=16)
    ours = ctrl.plan_for(pr.x0)
    ref = IndependentPMPC(pr, 16, pr.x0, ball=False).minimum()[0]
    assert rel(ours.value, ref) < 1e-5
    # (P8) has no (5.44): its optimum switches away from the boundary (a far PSSS is allowed)
    assert np.min(pr.psss_residuals(16, pr.x0, ours.r_Ns, ours.r_s, ball=False)["sep"]) > 0.1


def test_p7_matches_cvxpy(pr):
    rng = np.random.default_rng(3)
    for _ in range(4):
        x0i = np.r_[rng.uniform(-5, 5, 2), rng.uniform(-6, 6, 2)]
        ours = pr.solve_p7(x0i)
        rN = cp.Variable(pr.n)
        Vi = pr.inner_vertices
        prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(pr.A_inner @ x0i - rN, pr.Delta_inv)),
                          [cp.norm(pr.C @ rN + v) <= pr.d2 for v in Vi])
        prob.solve(solver="CLARABEL", **TIGHT)
        assert ours.value == pytest.approx(prob.value, rel=1e-6, abs=1e-8)
        # (5.26) lands on r_N
        np.testing.assert_allclose(ours.x[-1], ours.r_N, atol=1e-8)


# ============================================================================ short horizons (h < c)
def test_one_step_horizon_cost_and_control(pr):
    x = _near_state(pr)
    t = pr.outer_terms(1)
    assert t.N.shape == (4, 2) and t.positions_reachable
    u = np.array([0.7, -1.3])
    r = pr.Ad @ x + pr.Bd @ u
    assert pr.outer_cost_value(x, 1, r) == pytest.approx(0.5 * (u @ pr.RD @ u + x @ pr.QD @ x), rel=1e-10)
    np.testing.assert_allclose(pr.outer_control(x, 1, r), u, atol=1e-9)
    np.testing.assert_allclose(t.reach_residual(x, r), 0, atol=1e-12)


# ============================================================================ Lemma 5.1 / Proposition 5.1
def _states_near_boundary():
    out = []
    for rho in (4.12, 4.25, 4.33, 4.38, 4.45, 4.7):
        for ang, vel in ((0.0, (-1.0, 0.5)), (2.0, (0.0, 0.0)), (-1.0, (3.0, -2.0))):
            out.append(np.array([rho * np.cos(ang), rho * np.sin(ang), *vel]))
    return out


def test_lemma_5_1_sets_grow_then_saturate(pr):
    for h in range(1, 8):
        small, big = pr.outer_vertices(h), pr.outer_vertices(h + 1)
        hull = ConvexHull(big)
        assert np.max(small @ hull.equations[:, :-1].T + hull.equations[:, -1]) <= 1e-12
    # dead-beat: identical for h >= c = 2, strictly bigger than W at h = 2
    np.testing.assert_allclose(np.sort(pr.outer_vertices(2), 0), np.sort(pr.outer_vertices(9), 0), atol=1e-12)
    assert np.ptp(pr.outer_vertices(2)[:, 0]) > np.ptp(pr.outer_vertices(1)[:, 0]) + 0.1


def test_proposition_5_1_feasibility_monotone_in_Ns(pr, solver):
    seen_step = False
    for x in _states_near_boundary():
        rho = float(np.linalg.norm(x[:2]))
        feas = [feasibility_oracle(pr.outer_vertices(h), rho, pr.D_p, pr.d1).feasible for h in range(1, 7)]
        assert all(a or not b for a, b in zip(feas, feas[1:])), feas   # once infeasible, always infeasible
        seen_step |= feas[0] and not feas[1]
        # the confirmed IPOPT solves agree with the exact test
        for h in (1, 2, 3):
            r = solver.solve(h, x)
            assert r.feasible == feas[h - 1], (x, h, r.note)
    assert seen_step                       # some state where only Ns = j + 1 is feasible


def test_scan_oracle_agrees_with_exact_oracle_in_2d(pr):
    for x in _states_near_boundary()[::2]:
        rho = float(np.linalg.norm(x[:2]))
        for h in (1, 2):
            ex = feasibility_oracle(pr.outer_vertices(h), rho, pr.D_p, pr.d1)
            sc = feasibility_oracle(pr.outer_vertices(h), rho, pr.D_p, pr.d1, method="scan-nlp")
            if abs(ex.margin) > 2e-3:
                assert ex.feasible == sc.feasible, (rho, h, ex.margin, sc.margin)


# ============================================================================ false infeasibility
def test_false_infeasibility_from_a_terrible_start_is_corrected(pr, solver):
    ref = solver.solve_multistart(16, pr.x0)
    bad = PMPCSolver(pr, ipopt_options={"max_iter": 2})
    z = ref.z.copy()
    z[:] = 1e3
    r = bad.solve(16, pr.x0, start={"z": z, "kind": "cold"})
    assert r.first_status != "Solve_Succeeded"
    assert r.feasible and r.outcome == "corrected"
    assert bad.n_false_infeasible == 1 and bad.n_confirmed_infeasible == 0
    assert r.value == pytest.approx(ref.value, rel=1e-6)
    # trusting the solver (the thesis's behaviour) would have declared it infeasible
    trusting = PMPCSolver(pr, ipopt_options={"max_iter": 2}, confirm=False)
    assert not trusting.solve(16, pr.x0, start={"z": z, "kind": "cold"}).feasible


def test_false_infeasibility_in_the_controller_is_detected_and_corrected(pr):
    good = RobustMPCController(pr, solver="ipopt")                       # the IPOPT path's confirmation
    bad = RobustMPCController(pr, ipopt_options={"max_iter": 3}, solver="ipopt")
    naive = RobustMPCController(pr, ipopt_options={"max_iter": 3}, confirm=False, solver="ipopt")
    x = pr.x0.copy()
    for k in range(3):
        ug, ub = good.control(k, x), bad.control(k, x)
        np.testing.assert_allclose(ub, ug, rtol=1e-5, atol=1e-5)
        assert bad.plans[-1].Ns_star == good.plans[-1].Ns_star
        x = pr.Ad @ x + pr.Bd @ ug
    assert not bad.switched and bad.false_infeasible > 0 and good.false_infeasible == 0
    assert bad.solver.n_confirmed_infeasible == 0
    # without confirmation the controller switches at once, far from the denied area (Fig. 5.9)
    naive.control(0, pr.x0)
    assert naive.switched and naive.switch_step == 0 and "infeasible" in naive.switch_reason


def test_confirmed_infeasible_switch_records_reason(pr):
    ctrl = RobustMPCController(pr, switch_rule="definition-5.2")
    x = np.array([4.05, 0.0, -1.0, 0.0])      # annulus thinner than W: nothing feasible
    ctrl.reset(pr.x0)
    ctrl.control(0, x)
    assert ctrl.switched and ctrl.switch_step == 0
    assert ctrl.switch_reason.startswith("Definition 5.2: confirmed infeasible at Ns=1 (margin -")
    assert ctrl.N == pr.inner_steps and ctrl.false_infeasible == 0


def test_warm_starts_cut_iterations(pr):
    ctrl = RobustMPCController(pr, switch_rule="planned", solver="ipopt")       # IPOPT's warm starts
    zeros = SequenceSampler(np.zeros((40, pr.n)), pr.W)
    simulate_trial(pr, None, zeros, np.random.default_rng(0), controller=ctrl)
    kinds = {}
    for step in ctrl.solves:
        for e in step:
            kinds.setdefault(e["first_kind"], []).append(e["first_iterations"])
    assert set(kinds) == {"cold", "warm-Ns", "warm-shift"}
    assert np.median(kinds["warm-shift"]) < np.median(kinds["cold"])
    assert np.median(kinds["warm-Ns"]) < np.median(kinds["cold"])
    outcomes = {e["outcome"] for step in ctrl.solves for e in step}
    assert outcomes <= {"ipopt", "warm-retry"}


# ============================================================================ p = 3
@pytest.fixture(scope="module")
def pr3():
    return example_3d()


def test_3d_nominal_plan_and_landing(pr3):
    plan = pr3.best_nominal_plan()
    assert plan.p4.strong_duality
    ctrl = NominalController(pr3)
    rec = simulate_trial(pr3, None, SequenceSampler(np.zeros((plan.N, 6)), pr3.W), np.random.default_rng(0),
                         controller=ctrl)
    np.testing.assert_allclose(rec.states[plan.Ns], plan.r_Ns, atol=1e-8)
    np.testing.assert_allclose(rec.states[plan.N], plan.r_N, atol=1e-8)


def test_3d_projections_are_exact(pr3):
    # W^o for h = 2 projected on positions: compare with a brute-force hull of all vertex sums
    maps = [pr3.lq.transition(2, 2, i + 1) for i in range(2)]
    pts = np.zeros((1, 3))
    for M in maps:
        pts = (pts[:, None, :] + (pr3.W.vertices @ (pr3.C @ M).T)[None]).reshape(-1, 3)
    hull = ConvexHull(pts)
    ours = pr3.outer_vertices(2)
    assert np.max(ours @ hull.equations[:, :-1].T + hull.equations[:, -1]) <= 1e-12
    h2 = ConvexHull(ours)
    assert h2.volume == pytest.approx(hull.volume, rel=1e-10)


def test_3d_oracle_and_pmpc(pr3):
    S = PMPCSolver(pr3)
    far = pr3.x0
    r = S.solve_multistart(10, far)
    assert r.feasible and r.violation <= pr3.feas_tol
    for x, expect in ((np.array([4.03, 0.0, 0.0, -1.0, 0.0, 0.0]), False),
                      (np.array([4.6, 0.3, 0.2, -1.0, 0.0, 0.0]), True)):
        rho = float(np.linalg.norm(x[:3]))
        cert = feasibility_oracle(pr3.outer_vertices(2), rho, pr3.D_p, pr3.d1)
        assert cert.method == "scan-nlp" and cert.feasible == expect
        res = S.solve(2, x)
        assert res.feasible == expect
        if expect:
            V = pr3.outer_vertices(2)
            n = pr3.D_p @ cert.r_s
            assert np.all((cert.c + V - cert.r_s) @ n >= -1e-7)
            assert np.all(np.linalg.norm(cert.c + V, axis=1) <= rho + 1e-7)


def test_3d_robust_mpc_trial(pr3):
    ctrl = RobustMPCController(pr3, switch_rule="planned")
    for i, sam in enumerate((UniformSampler(pr3.W), VertexSampler(pr3.W))):
        rec = simulate_trial(pr3, None, sam, np.random.default_rng(i), controller=ctrl)
        check_record(pr3, rec)
        assert rec.success, (rec.switch_distance, rec.terminal_norm, rec.switch_reason)
        assert rec.states.shape[1] == 6 and rec.false_infeasible == 0
