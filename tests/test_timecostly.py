"""Chapter 4: the time-costly two-stage problem, checked against independent computations.

References used here (none of them shares code with the solver):
* (EP2) at fixed tf by scanning the switching position on the boundary of the time-costly
  ellipse (an angle, or two for p = 3) and solving the remaining convex problem exactly
  through its single multiplier (bisection on the target constraint);
* the derivative (4.43) by central finite differences of J*(tf);
* the thesis's own numbers (Section 4.4).
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize, minimize_scalar

from twostage.errors import ConfigError
from twostage.linear.lq import outer_feedback_gains
from twostage.linear.lti import LTISystem, double_integrator
from twostage.timecostly import (
    TimeCost,
    TimeCostlyProblem,
    TimeCostlySolver,
    bisection_search,
    solve_time_costly,
)


def thesis_problem(**over) -> TimeCostlyProblem:
    kw = dict(system=double_integrator(2), Q=np.eye(4), R=np.eye(2), D_p=np.eye(2), d1=4.0, d2=1.0,
              x0=np.array([8.0, -3.0, 0.0, 2.0]), t0=3.0, T=2.0, time_cost=TimeCost.polynomial([0, 200]))
    kw.update(over)
    return TimeCostlyProblem(**kw)


def problem_3d() -> TimeCostlyProblem:
    Dp = np.array([[1.0, 0.2, 0.0], [0.2, 0.8, 0.1], [0.0, 0.1, 1.5]])
    return TimeCostlyProblem(system=double_integrator(3), Q=0.5 * np.eye(6), R=np.diag([1.0, 2.0, 1.0]),
                             D_p=Dp, d1=3.0, d2=0.8, x0=np.array([6.0, -2.0, 3.0, 0.0, 1.0, -0.5]), t0=2.5,
                             T=2.0, time_cost=TimeCost.polynomial([0, 40, 10]))


# ----------------------------------------------------------------------------- reference (EP2)
def _fixed_switch_position(M, q, p, n, p0, Dp, d2):
    """min over (v0, rf) of y^T M y + 2 q^T y with y = [p0; v0; rf] and |rf_p|_Dp <= d2 (convex, exact)."""
    free = np.r_[np.arange(p, n), np.arange(n, 2 * n)]
    Mz = M[np.ix_(free, free)]
    c = M[np.ix_(free, np.arange(p))] @ p0 + q[free]
    const = p0 @ M[:p, :p] @ p0 + 2 * q[:p] @ p0
    Gam = np.zeros_like(Mz)
    k = n - p  # rf starts at index k inside z
    Gam[k:k + p, k:k + p] = Dp

    def z_of(mu):
        return -np.linalg.solve(Mz + mu * Gam, c)

    def g(mu):
        rp = z_of(mu)[k:k + p]
        return rp @ Dp @ rp - d2**2

    mu = 0.0
    if g(0.0) > 0:
        lo, hi = 0.0, 1.0
        while g(hi) > 0:
            hi *= 4
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            if not lo < mid < hi:   # adjacent doubles: every further halving leaves lo and hi as they are
                break
            lo, hi = (mid, hi) if g(mid) > 0 else (lo, mid)
        mu = hi
    z = z_of(mu)
    return float(z @ Mz @ z + 2 * c @ z + const)


def reference_ep2(problem: TimeCostlyProblem, tf: float) -> float:
    """Global value of (P4) (without the constant |x0|^2_Xi1) by scanning the switching position."""
    s = TimeCostlySolver(problem)
    M, q, _, _ = s.p4_data(tf)
    n, p = problem.system.n, problem.system.p
    L = np.linalg.cholesky(problem.D_p)  # D_p = L L^T; boundary p0 = d1 L^-T u, |u| = 1
    LinvT = np.linalg.inv(L).T

    def val(u):
        u = u / np.linalg.norm(u)
        return _fixed_switch_position(M, q, p, n, problem.d1 * LinvT @ u, problem.D_p, problem.d2)

    if p == 2:
        th = np.linspace(0, 2 * np.pi, 721)[:-1]
        f = np.array([val(np.array([np.cos(t), np.sin(t)])) for t in th])
        best = np.inf
        for i in np.argsort(f)[:4]:
            r = minimize_scalar(lambda t: val(np.array([np.cos(t), np.sin(t)])),
                                bounds=(th[i] - 0.01, th[i] + 0.01), method="bounded", options={"xatol": 1e-11})
            best = min(best, r.fun)
        return best
    th, ph = np.meshgrid(np.linspace(0, np.pi, 19), np.linspace(0, 2 * np.pi, 37)[:-1])
    U = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1).reshape(-1, 3)
    f = np.array([val(u) for u in U])
    best = np.inf
    for i in np.argsort(f)[:3]:
        r = minimize(val, U[i], method="Nelder-Mead", options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 1500})
        best = min(best, r.fun)
    return best


# ----------------------------------------------------------------------------- tests
@pytest.fixture(scope="module")
def thesis_result():
    return solve_time_costly(thesis_problem(), tolerance=1e-4)


def test_thesis_example_numbers(thesis_result):
    res = thesis_result
    assert abs(res.tf - 3.417) < 0.01
    assert np.allclose(res.solution.r0[:2], [3.963, -0.542], atol=0.01)
    # the thesis printed rf_p = (0.968, -0.125), slightly inside the target (|rf_p| = 0.976): an inexact
    # rank-one recovery; the exact optimum has rf_p on the boundary
    assert np.allclose(res.solution.rf[:2], [0.968, -0.125], atol=0.03)
    assert res.cost_total <= 187.486
    assert res.cost_total > 187.486 - 1.0  # an exact computation improves the thesis only slightly
    # the reported optimum is certified by Algorithm 1
    assert res.solution.p4.strong_duality
    # switching state on the boundary of the time-costly area, terminal state on the target boundary
    assert abs(np.linalg.norm(res.solution.r0[:2]) - 4.0) < 1e-6
    assert abs(np.linalg.norm(res.solution.rf[:2]) - 1.0) < 1e-6
    # first-order condition (4.45) at the interior optimum
    assert abs(res.solution.dobjective) < 1e-3 * 200


def test_thesis_bisection_log(thesis_result):
    steps = thesis_result.bisection
    assert 5 <= len(steps) <= 40
    for a, b in zip(steps, steps[1:]):  # nested intervals, halving each time
        assert b.interval[0] >= a.interval[0] - 1e-15 and b.interval[1] <= a.interval[1] + 1e-15
        assert np.isclose(b.interval[1] - b.interval[0], 0.5 * (a.interval[1] - a.interval[0]))
    assert abs(steps[-1].cost - steps[-2].cost) <= 1e-4
    assert abs(thesis_result.bisection_tf - 3.417) < 0.01


def test_global_optimum_over_dense_scan(thesis_result):
    res = thesis_result
    # the scan in the result is a uniform grid; nothing on it beats the reported optimum
    assert np.min(res.scan_cost) >= res.cost_total - 1e-9
    # the objective recomputed independently at the optimum and nearby is not lower
    pr = thesis_problem()
    const = float(pr.x0 @ TimeCostlySolver(pr).outer.Xi1 @ pr.x0)
    for dt in (-0.002, 0.0, 0.002):
        ref = reference_ep2(pr, res.tf + dt) + const + 200 * (res.tf + dt - 3.0)
        assert ref >= res.cost_total - 1e-6


@pytest.mark.parametrize("tf", [3.005, 3.01, 3.1, 3.417, 4.2, 5.0])  # near t0: Delta^-1 ~ (tf - t0)^-3
def test_ep2_matches_boundary_scan(tf):
    pr = thesis_problem()
    s = TimeCostlySolver(pr)
    sol = s.solve(tf)
    const = float(pr.x0 @ s.outer.Xi1 @ pr.x0)
    ref = reference_ep2(pr, tf) + const
    assert sol.cost == pytest.approx(ref, rel=1e-6)
    assert sol.p4.strong_duality


def test_ep2_3d_matches_boundary_scan():
    pr = problem_3d()
    s = TimeCostlySolver(pr)
    for tf in (2.9, 3.6):
        sol = s.solve(tf)
        ref = reference_ep2(pr, tf) + float(pr.x0 @ s.outer.Xi1 @ pr.x0)
        assert sol.cost == pytest.approx(ref, rel=1e-5)


@pytest.mark.parametrize("make", [thesis_problem, problem_3d])
def test_derivative_matches_finite_difference(make):
    pr = make()
    s = TimeCostlySolver(pr)
    for tf in pr.t0 + pr.T * np.array([0.1, 0.3, 0.7]):
        h = 1e-5
        fd = (s.solve(tf + h).cost - s.solve(tf - h).cost) / (2 * h)
        sol = s.solve(tf)
        assert sol.dcost == pytest.approx(fd, rel=2e-4, abs=1e-6)
        # the thesis's form |rf|^2_Theta2 of (4.43)
        assert sol.rf @ s.theta2(sol) @ sol.rf == pytest.approx(sol.dcost, rel=1e-6, abs=1e-8)


def test_trajectory_hits_states_and_cost(thesis_result):
    res = thesis_result
    tr = res.trajectory
    assert tr.switch_error < 1e-4 and tr.terminal_error < 1e-4
    k0 = np.searchsorted(tr.t, 3.0)
    assert np.allclose(tr.x[k0], res.solution.r0, atol=1e-4)
    assert np.allclose(tr.x[-1], res.solution.rf, atol=1e-4)
    assert tr.t[-1] == pytest.approx(res.tf)
    assert tr.cost_outer == pytest.approx(res.solution.cost_outer, rel=1e-4)
    assert tr.cost_inner == pytest.approx(res.solution.cost_inner, rel=1e-4)
    d = res.to_dict()
    assert d["checks"]["cost_rel_error"] < 1e-4


def test_feedback_law_435_along_trajectory(thesis_result):
    res, pr = thesis_result, thesis_problem()
    tr = res.trajectory
    for k in (0, 50, 150, 250):
        H, L = outer_feedback_gains(pr.system.A, pr.system.B, pr.Q, pr.R, pr.t0, tr.t[k])
        u_fb = -H @ tr.x[k] - L @ res.solution.r0
        assert np.allclose(u_fb, tr.u[k], atol=1e-6 * max(1, np.abs(tr.u[k]).max()))


def test_3d_instance_solves():
    pr = problem_3d()
    res = solve_time_costly(pr, scan_points=60, tf_budget=30)  # the proof: tests/test_timecostly_tf_bound.py
    assert pr.t0 < res.tf <= pr.t0 + pr.T
    r0p, rfp = res.solution.r0[:3], res.solution.rf[:3]
    assert r0p @ pr.D_p @ r0p == pytest.approx(pr.d1**2, rel=1e-6)
    assert rfp @ pr.D_p @ rfp <= pr.d2**2 * (1 + 1e-6)
    assert res.trajectory.switch_error < 1e-4 and res.trajectory.terminal_error < 1e-4
    assert res.to_dict()["checks"]["cost_rel_error"] < 1e-4
    assert np.min(res.scan_cost) >= res.cost_total - 1e-9


def test_global_guard_beats_a_local_bisection():
    """A time cost with a flat stretch creates two local minima of (P3); the scan keeps the best."""
    # phi' = 600 (t - 0.9)^2 + 1 > 0: strictly increasing, nearly free around t = 0.9
    pr = thesis_problem(time_cost=TimeCost.polynomial([0, 600 * 0.81 + 1, -600 * 0.9, 200]))
    res = solve_time_costly(pr, scan_points=120)
    s = TimeCostlySolver(pr)
    dense = pr.t0 + pr.T * np.linspace(0.005, 1, 400)
    brute = min(s.solve(t).objective for t in dense)
    assert res.cost_total <= brute + 1e-6
    assert len(res.candidates) >= 1
    tf_b, _, _ = bisection_search(s, scan=res.scan_tf)
    assert res.cost_total <= s.solve(tf_b).objective + 1e-12


def test_non_double_integrator_dynamics():
    """A damped point mass (A with friction) still satisfies Assumption 4.2; EP2 vs reference."""
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 2)), -0.3 * np.eye(2)]])
    B = np.vstack([np.zeros((2, 2)), np.array([[1.0, 0.2], [0.0, 1.0]])])
    pr = thesis_problem(system=LTISystem(A, B), D_p=np.diag([1.0, 0.5]))
    s = TimeCostlySolver(pr)
    sol = s.solve(3.6)
    assert sol.cost == pytest.approx(reference_ep2(pr, 3.6) + float(pr.x0 @ s.outer.Xi1 @ pr.x0), rel=1e-6)


# ----------------------------------------------------------------------------- constructor shortcuts
@pytest.mark.parametrize("short, explicit", [
    (dict(Q=1), dict(Q=np.eye(4))),
    (dict(Q=0.5), dict(Q=0.5 * np.eye(4))),
    (dict(Q=[1, 2, 3, 4]), dict(Q=np.diag([1.0, 2.0, 3.0, 4.0]))),
    (dict(Q=np.array([1.0, 2.0, 3.0, 4.0])), dict(Q=np.diag([1.0, 2.0, 3.0, 4.0]))),
    (dict(Q=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), dict(Q=np.eye(4))),
    (dict(R=1), dict(R=np.eye(2))),
    (dict(R=[2, 3]), dict(R=np.diag([2.0, 3.0]))),
    (dict(D_p=1), dict(D_p=np.eye(2))),
    (dict(D_p=[1, 0.5]), dict(D_p=np.diag([1.0, 0.5]))),
    (dict(time_cost=[0, 200]), dict(time_cost=TimeCost.polynomial([0, 200]))),
    (dict(time_cost=np.array([0.0, 40.0, 10.0])), dict(time_cost=TimeCost.polynomial([0, 40, 10]))),
    (dict(system=(double_integrator(2).A, double_integrator(2).B)), dict(system=double_integrator(2))),
    (dict(system=[[[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]], [[0, 0], [0, 0], [1, 0], [0, 1]]]),
     dict(system=double_integrator(2))),
])
def test_shortcut_forms_build_the_explicit_problem(short, explicit):
    """The YAML shortcuts (``Q: 1``, a flat list for a diagonal, ``time_cost: [0, 200]``, ``(A, B)``) give the
    problem the explicit arguments give: same data, same time cost, same (EP2) value."""
    a, b = thesis_problem(**short), thesis_problem(**explicit)
    assert a.to_dict() == b.to_dict()
    assert isinstance(a.system, LTISystem) and isinstance(a.time_cost, TimeCost)
    for name in ("Q", "R", "D_p"):
        assert isinstance(getattr(a, name), np.ndarray) and np.array_equal(getattr(a, name), getattr(b, name))
    assert all(a.time_cost.phi(t) == b.time_cost.phi(t) and a.time_cost.dphi(t) == b.time_cost.dphi(t)
               for t in (0.0, 0.3, 2.0))
    assert TimeCostlySolver(a).solve(3.5).objective == TimeCostlySolver(b).solve(3.5).objective


def test_scalar_shortcut_is_a_multiple_of_the_identity():
    pr = thesis_problem(Q=2.5, R=0.5, D_p=[1.0, 4.0])
    assert np.array_equal(pr.Q, np.diag([2.5] * 4)) and np.array_equal(pr.R, np.diag([0.5, 0.5]))
    assert np.array_equal(pr.D_p, np.diag([1.0, 4.0]))


_DI = double_integrator(2)


@pytest.mark.parametrize("over, message", [
    (dict(Q="x"), r"^Q: must be a number \(multiple of I\), a flat list \(diagonal\) or a list of rows, got a string"),
    (dict(Q=True), r"^Q: must be a number \(multiple of I\), a flat list"),
    (dict(Q=[1, 2]), r"^Q: diagonal has 2 entries, expected 4$"),
    (dict(Q=[[1, 2], [3]]), r"^Q: ragged rows"),
    (dict(Q=[1, "a", 1, 1]), r"^Q\[1\]: must be a number, got a string \('a'\)$"),
    (dict(Q=-1), r"^Q: must be positive semidefinite"),
    (dict(Q=float("nan")), r"^Q: must be finite"),
    (dict(Q=np.full((4, 4), np.inf)), r"^Q: contains NaN or inf$"),
    (dict(R=0), r"^R: must be positive definite"),
    (dict(R=[1, 2, 3]), r"^R: diagonal has 3 entries, expected 2$"),
    (dict(D_p=[[1, 0, 0]]), r"^D_p: expected shape \(2, 2\), got \(1, 3\)$"),
    (dict(D_p={"a": 1}), r"^D_p: must be a number .* got a mapping$"),
    (dict(time_cost=5), r"^time_cost: must be a TimeCost or a list of polynomial coefficients"),
    (dict(time_cost=None), r"^time_cost: must be a TimeCost or a list .* got nothing \(null\)$"),
    (dict(time_cost=[]), r"^time_cost: must not be empty$"),
    (dict(time_cost=[0, "a"]), r"^time_cost\[1\]: must be a number"),
    (dict(time_cost=[3]), r"^time_cost: phi must be strictly increasing, got a constant$"),
    (dict(time_cost=[0, -1]), r"^time_cost: phi must be strictly increasing on \[0, T\]"),
    (dict(system="double_integrator"), r"^system: must be a twostage.linear.lti.LTISystem .* or a pair \(A, B\)"),
    (dict(system=(_DI.A,)), r"^system: must be .* got a list$"),
    (dict(system=(_DI.A, _DI.B[:3])), r"^B: expected 4 rows to match A, got 3$"),
    (dict(system=(_DI.A[:, :3], _DI.B)), r"^A: must be square"),
    (dict(system=(np.zeros((4, 4)), _DI.B), position=[0, 1]), r"^dynamics: \(A, B\) is not reachable"),
    (dict(system=(np.zeros((4, 4)), _DI.B)), r"^position: missing: the model \(n = 4 states\) is not in the "
                                             r"kinematic form"),
])
def test_bad_arguments_are_one_line_errors_naming_the_argument(over, message):
    with pytest.raises(ConfigError, match=message) as err:
        thesis_problem(**over)
    assert "\n" not in str(err.value)


# ----------------------------------------------------------------------------- the result object
def test_result_is_a_front_door_result(thesis_result):
    """summary/to_dict/repr of the Result base, on the data of this result (the CLI's references are
    compared in tests/test_api.py and scripts/example_results.py)."""
    import json

    from twostage.results import Result

    res = thesis_result
    assert isinstance(res, Result) and res.kind == "time_costly"
    d = res.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["problem"] == "time_costly" and d["problem_data"] == res.problem.to_dict()
    assert d["tf"] == res.tf and d["cost_total"] == res.cost_total
    assert d["certificate"]["strong_duality"] is res.strong_duality is True
    assert d["trajectory"]["x"] == res.trajectory.x.tolist()
    text = repr(res)
    assert text.startswith("<TimeCostlyResult time_costly: tf=") and "\n" not in text and len(text) < 200
    assert f"strong_duality={res.strong_duality}" in text
    summary = res.summary()
    assert summary.startswith("Time-costly problem (thesis Chapter 4)\n")
    assert f"tf = {res.tf:.6f} (absolute)" in summary
    assert f"total                {res.cost_total:14.6f}" in summary
    assert "WARNING" not in summary


def test_summary_notes_a_bisection_that_differs_from_the_global_answer(thesis_result):
    """The summary compares the thesis's bisection (Sec. 4.3.3) with the reported global answer: they agree here;
    with the bisection's tf 0.1 away and its cost 1 higher (result.json's data altered), a NOTE says so."""
    import copy
    import io

    res = thesis_result
    assert "the bisection result agrees with the global one" in res.summary()
    d = copy.deepcopy(res.to_dict())
    d["bisection_result"] = dict(d["bisection_result"], tf=d["tf"] + 0.1, cost=d["cost_total"] + 1.0)
    out = io.StringIO()
    res._summarize(d, out)
    text = out.getvalue()
    assert ("NOTE: the bisection result differs from the global one: bisection tf is +0.100000 away and its cost "
            "is +1.000000 higher; the global minimiser is reported.") in text
    assert "the bisection result agrees" not in text
