"""Numerical edge cases of the time-costly solver: each behaviour is checked, not just "runs"."""
import numpy as np
import pytest

from twostage import ConfigError, SolverError
from twostage.linear.lq import outer_cost_matrices, outer_cost_matrices_closed_form
from twostage.linear.riccati import riccati_outer_cost_matrices
from twostage.linear.lti import double_integrator
from twostage.timecostly import TimeCostlySolver, solve_time_costly
from tests.test_timecostly import reference_ep2, thesis_problem


def test_tf_close_to_t0_is_a_clear_solver_error_not_a_wrong_answer():
    s = TimeCostlySolver(thesis_problem())
    # at tf - t0 = 1e-3 the value is still right (IPOPT fallback), but not certified
    sol = s.solve(3.001)
    const = float(s.problem.x0 @ s.outer.Xi1 @ s.problem.x0)
    assert sol.cost == pytest.approx(reference_ep2(s.problem, 3.001) + const, rel=1e-8)
    # closer still the SDP cannot be solved: one clear error naming tf and the conditioning
    with pytest.raises(SolverError, match=r"tf - t0 = 1e-05.*cond Delta"):
        s.solve(3.0 + 1e-5)


@pytest.mark.parametrize("t0", [20.0, 40.0])
def test_long_outer_horizon(t0):
    pr = thesis_problem(t0=t0, x0=np.array([40.0, -3.0, 0.0, 2.0]))
    res = solve_time_costly(pr, scan_points=40, tf_budget=30)  # the proof is tested elsewhere
    d = res.to_dict()
    assert res.solution.p4.strong_duality
    assert d["checks"]["switch_error"] < 1e-6 and d["checks"]["terminal_error"] < 1e-6
    assert d["checks"]["cost_rel_error"] < 1e-6
    # the outer cost matrices agree with the independent Riccati route on the long horizon
    A, B = pr.system.A, pr.system.B
    cf, ri = outer_cost_matrices(A, B, pr.Q, pr.R, t0), riccati_outer_cost_matrices(A, B, pr.Q, pr.R, t0)
    for a, b in ((cf.Xi1, ri.Xi1), (cf.Xi3, ri.Xi3)):
        assert np.allclose(a, b, rtol=1e-6, atol=1e-9 * np.abs(b).max())


@pytest.mark.parametrize("Q, R", [(np.eye(4), 1e-6 * np.eye(2)), (1e6 * np.eye(4), np.eye(2))])
def test_badly_scaled_weights_fall_back_to_riccati(Q, R):
    A, B = double_integrator(2).A, double_integrator(2).B
    assert outer_cost_matrices_closed_form(A, B, Q, R, 3.0) is None  # the exponential overflows
    oc = outer_cost_matrices(A, B, Q, R, 3.0)
    assert np.all(np.isfinite(oc.Xi1)) and np.all(np.isfinite(oc.Xi3))
    res = solve_time_costly(thesis_problem(Q=Q, R=R), scan_points=30, tf_budget=30)
    d = res.to_dict()
    assert res.solution.p4.strong_duality
    assert d["checks"]["switch_error"] < 1e-4 and d["checks"]["cost_rel_error"] < 1e-6


def test_d2_close_to_d1():
    res = solve_time_costly(thesis_problem(d2=3.999), scan_points=30, tf_budget=30)
    r0, rf = res.solution.r0[:2], res.solution.rf[:2]
    assert np.linalg.norm(r0) == pytest.approx(4.0, abs=1e-7)
    assert np.linalg.norm(rf) <= 3.999 + 1e-7
    assert res.solution.p4.strong_duality


def test_x0_on_the_boundary_is_rejected():
    with pytest.raises(ConfigError, match="x0: must start outside"):
        thesis_problem(x0=np.array([4.0, 0.0, 0.0, 0.0]))
