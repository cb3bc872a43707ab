"""Chapter 4 across the numerical range (issue 18): odd n with ``position``, a chain of integrators,
large n, and the answer rechecked in the problem's own coordinates.

References: (EP2) at fixed ``tf`` by the angle scan of :func:`test_timecostly_general.reference_ep2`
(the switching position on the area's boundary, the rest convex and solved exactly); the geometry by
evaluating the ellipsoids directly.
"""
from __future__ import annotations

import numpy as np
from test_lq_large import mechanical as lq_mechanical
import pytest

from test_timecostly_general import reference_ep2
from twostage.errors import ConfigError
from twostage.linear import LTISystem
from twostage.timecostly import TimeCostlyProblem, TimeCostlySolver, solve_time_costly


def n3_problem(**over) -> TimeCostlyProblem:
    """x = [px, vx, py]: px'' = u1, py' = u2 (n = 3, positions at states 0 and 2)."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    kw = dict(system=LTISystem(A, B), position=[0, 2], Q=1, R=1, D_p=1, d1=4.0, d2=1.0, x0=[8.0, 0.0, -3.0],
              t0=3.0, T=2.0, time_cost=[0, 200])
    kw.update(over)
    return TimeCostlyProblem(**kw)


def mechanical(n: int, actuated: int, seed: int) -> LTISystem:
    """The mechanical vehicle of test_lq_large.py (one definition) as an LTISystem."""
    return LTISystem(*lq_mechanical(n, actuated, seed))


def test_odd_n_needs_and_accepts_position():
    with pytest.raises(ConfigError, match="position: missing"):
        n3_problem(position=None)
    pr = n3_problem()
    assert pr.system.n == 3 and pr.position == (0, 2)


@pytest.mark.parametrize("tf", [3.3, 3.8, 4.6])
def test_odd_n_ep2_against_the_angle_scan(tf):
    pr = n3_problem()
    sol = TimeCostlySolver(pr).solve(tf)
    assert sol.p4.strong_duality
    ref = reference_ep2(pr, tf)
    assert sol.p4.value == pytest.approx(ref, rel=1e-7, abs=1e-9)


def test_odd_n_solves():
    """The full solve at n = 3 (a small branch-and-bound budget keeps it cheap: the bracket is valid
    whether or not it closes)."""
    res = solve_time_costly(n3_problem(), scan_points=16, tf_budget=60)
    tc = res.tf_certificate
    assert tc["lower_bound"] <= res.cost_total <= tc["upper_bound"] * (1 + 1e-12)
    assert res.checks()["ok"]
    # the reported tf is the best of a dense reference scan of the (EP2) values around it
    ts = np.linspace(res.tf - 0.05, res.tf + 0.05, 11)
    s = TimeCostlySolver(n3_problem())
    assert res.cost_total <= min(s.solve(t).objective for t in ts) * (1 + 1e-9)
    assert res.tf == pytest.approx(3.152186, abs=1e-4)  # the proven optimum (rtol 1e-6, 1515 solves)


@pytest.mark.parametrize("n, act", [(30, 15), (40, 6)])
def test_large_n_ep2_against_the_angle_scan(n, act):
    """n = 30 (fully actuated) and n = 40 (6 actuated coordinates: the closed form of the outer stage is
    rejected, the ARE route answers); positions are the first two coordinates."""
    x0 = np.zeros(n)
    x0[:2] = [8.0, -3.0]
    pr = TimeCostlyProblem(system=mechanical(n, act, n), position=[0, 1], Q=1, R=1, D_p=1, d1=4.0, d2=1.0, x0=x0,
                           t0=3.0, T=2.0, time_cost=[0, 200])
    s = TimeCostlySolver(pr)
    sol = s.solve(4.0)
    # n = 40: the value is right (to ~1e-10) but the QC2QP certificate is not obtained (Xi3 has condition
    # 5e10; the (P4-2) recovery fails its verification and IPOPT answers: twostage/qc2qp, issue 17)
    assert sol.p4.strong_duality or n == 40
    assert sol.p4.value == pytest.approx(reference_ep2(pr, 4.0, grid=90), rel=1e-8)


def test_geometry_check_in_the_problem_coordinates():
    """The switching position lies on the area's boundary and the terminal position in the target, measured
    directly on the ellipsoids; a perturbed answer fails the check and the summary says so."""
    pr = n3_problem(area={"shape": 1, "radius": 4.0, "center": [1.0, -0.5]},
                    target={"shape": 1, "radius": 1.0, "center": [1.5, -0.2]},
                    D_p=None, d1=None, d2=None)
    res = solve_time_costly(pr, scan_points=16, tf_budget=0)
    geo = res.checks()["geometry"]
    y0, yf = pr.positions(res.solution.r0), pr.positions(res.solution.rf)
    assert abs(np.linalg.norm(y0 - [1.0, -0.5]) - 4.0) / 4.0 == pytest.approx(geo["switch_on_area_boundary"],
                                                                              abs=1e-15)
    assert geo["ok"] and geo["switch_on_area_boundary"] < 1e-8
    assert np.linalg.norm(yf - [1.5, -0.2]) <= 1.0 * (1 + 1e-8)
    assert "in the problem's coordinates: switching position on the area boundary" in res.summary()
    res.solution.r0 = res.solution.r0 + np.array([1e-3, 0.0, 0.0])
    geo = res.checks()["geometry"]
    assert not geo["ok"] and geo["switch_on_area_boundary"] > 1e-6
    assert not res.checks()["ok"]
    assert "WARNING: the answer fails the geometry check in the problem's own coordinates" in res.summary()
