"""The proven global terminal time (issue 18): the lower bounds of :mod:`twostage.timecostly.tf_bound`
checked against an independent reference of ``F(tf) = J*(tf) + phi(tf - t0)`` on dense grids.

Reference (written here, sharing no code with the solver): the double integrator's transition matrix and
gramian in closed form (polynomials in ``tau``), the outer-stage matrices by the Riccati route (4.33)
(CasADi/CVODES, not the Hamiltonian exponential), and (EP2) at a fixed ``tf`` by scanning the switching
position on the area's circle (an angle, then a bounded scalar search) with the remaining convex problem
solved exactly through its single multiplier.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from twostage.linear.lti import double_integrator
from twostage.linear.riccati import riccati_outer_cost_matrices
from twostage.timecostly import TimeCostlyProblem, TimeCostlySolver, solve_time_costly
from twostage.timecostly.tf_bound import TfBounds, mode_resolution

X0 = np.array([8.0, -3.0, 0.0, 2.0])
D1, D2, T0, TT, C1 = 4.0, 1.0, 3.0, 2.0, 200.0


def thesis() -> TimeCostlyProblem:
    return TimeCostlyProblem(system=double_integrator(2), Q=1, R=1, D_p=1, d1=D1, d2=D2, x0=X0, t0=T0, T=TT,
                             time_cost=[0, C1])


class Reference:
    """``F(tf)`` of the thesis problem by an angle scan (see the module docstring)."""

    def __init__(self):
        A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
        B = np.vstack([np.zeros((2, 2)), np.eye(2)])
        self.oc = riccati_outer_cost_matrices(A, B, np.eye(4), np.eye(2), T0)

    def data(self, tau):
        I2 = np.eye(2)
        Phi = np.block([[I2, tau * I2], [0 * I2, I2]])
        Delta = np.block([[tau**3 / 3 * I2, tau**2 / 2 * I2], [tau**2 / 2 * I2, tau * I2]])
        Di = np.linalg.inv(Delta)
        oc = self.oc
        Q0 = np.block([[oc.Xi3 + 0.5 * Phi.T @ Di @ Phi, -0.5 * Phi.T @ Di], [-0.5 * Di @ Phi, 0.5 * Di]])
        b0 = np.concatenate([oc.Xi2.T @ X0, np.zeros(4)])
        return Q0, b0, float(X0 @ oc.Xi1 @ X0)

    @staticmethod
    def given_switch(Q0, b0, p0):
        """min over (v0, rf) with r0 = [p0, v0], |rf_p| <= d2 (exact: one multiplier, bisection)."""
        fixed, free = np.array([0, 1]), np.array([2, 3, 4, 5, 6, 7])
        Mz = Q0[np.ix_(free, free)]
        cz = Q0[np.ix_(free, fixed)] @ p0 + b0[free]
        const = p0 @ Q0[np.ix_(fixed, fixed)] @ p0 + 2 * b0[fixed] @ p0
        Gz = np.zeros((6, 6))
        Gz[2, 2] = Gz[3, 3] = 1.0  # rf positions inside z

        def z_of(mu):
            return -np.linalg.solve(Mz + mu * Gz, cz)

        def g(mu):
            z = z_of(mu)
            return z[2] ** 2 + z[3] ** 2 - D2**2

        mu = 0.0
        if g(0.0) > 0:
            lo, hi = 0.0, 1.0
            while g(hi) > 0:
                hi *= 4
            while hi - lo > 1e-15 * hi:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if g(mid) > 0 else (lo, mid)
            mu = hi
        z = z_of(mu)
        return float(z @ Mz @ z + 2 * cz @ z + const)

    def F(self, tf: float) -> float:
        tau = tf - T0
        Q0, b0, c = self.data(tau)

        def val(th):
            return self.given_switch(Q0, b0, D1 * np.array([np.cos(th), np.sin(th)]))

        ths = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        vals = [val(t) for t in ths]
        k, h = int(np.argmin(vals)), ths[1] - ths[0]
        r = minimize_scalar(val, bounds=(ths[k] - h, ths[k] + h), method="bounded", options={"xatol": 1e-12})
        return min(float(r.fun), vals[k]) + c + C1 * tau


@pytest.fixture(scope="module")
def ref():
    return Reference()


@pytest.fixture(scope="module")
def solver():
    return TimeCostlySolver(thesis())


def _lo(solver, t):
    """The lower bound of F(t) the branch and bound uses: the (EP2) certificate's dual bound."""
    s = solver.solve(t)
    b = TfBounds(solver)
    return min(s.p4.dual_bound + b.c0 + s.cost_time, s.objective)


def test_reference_agrees_with_the_solver(ref, solver):
    """The reference and the solver agree at a few terminal times (so the reference is the same F)."""
    for t in (3.1, 3.42013, 4.2):
        assert ref.F(t) == pytest.approx(solver.solve(t).objective, rel=1e-9)


@pytest.mark.parametrize("a, b", [(3.40, 3.44), (3.415, 3.425), (3.4199, 3.4203), (3.2, 3.6), (3.05, 3.25),
                                  (4.0, 5.0)])
def test_interval_lower_bound_is_valid(ref, solver, a, b):
    """Every reference value on a dense grid of [a, b] is >= the interval's lower bound (or >= U)."""
    U = 186.6919913676  # the optimum to 1e-10 (the bound must hold for any U >= min F)
    bounds = TfBounds(solver)
    lb = bounds.interval(a, b, _lo(solver, a), _lo(solver, b), U)
    ts = np.linspace(a, b, 7)
    vals = np.array([ref.F(t) for t in ts])
    assert np.all(vals >= lb - 1e-9 * U)
    if a <= 3.42013 <= b and b - a <= 1e-3:  # the bound is also tight where it matters
        assert lb >= U - 1e-3 * U


def test_first_interval_bound_is_valid(ref, solver):
    """On (t0, t0 + 0.05] the gap bound proves F >= 1000 (capped at U = 1000); the reference agrees; on a
    longer first interval it proves less (and stays valid)."""
    bounds = TfBounds(solver)
    assert bounds.first_interval(T0 + 0.05, 1000.0) == 1000.0
    assert min(ref.F(T0 + s) for s in (1e-3, 0.01, 0.03, 0.05)) >= 1000.0
    lb = bounds.first_interval(T0 + 0.3, 1000.0)
    assert lb < 1000.0
    assert min(ref.F(T0 + s) for s in (0.1, 0.2, 0.3)) >= lb


@pytest.fixture(scope="module")
def solved():
    return solve_time_costly(thesis(), scan_points=32, tf_rtol=1e-5)


def test_certificate_brackets_the_dense_reference(ref, solved):
    """The bracket of the branch and bound contains the minimum of the reference over a dense grid (spacing
    5e-4 around the minimiser, 0.05 over the whole interval); the reported cost is within 1e-5 of it."""
    tc = solved.tf_certificate
    assert tc["proven"] and tc["reason"] == ""
    dense = np.concatenate([T0 + TT * np.arange(1, 41) / 40, np.linspace(3.41, 3.43, 41)])
    fmin = min(ref.F(t) for t in dense)
    assert tc["lower_bound"] <= fmin * (1 + 1e-10)
    assert solved.cost_total <= fmin * (1 + 1e-5)
    assert tc["upper_bound"] - tc["lower_bound"] <= 1e-5 * tc["upper_bound"]
    assert abs(solved.tf - 3.42013) < 5e-3


def test_mode_resolution_follows_the_fastest_mode():
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [-40000.0, 0, 0, 0], [0, -40000.0, 0, 0]])
    assert mode_resolution(A, None, 3.0) == pytest.approx(math.pi / 800)
    assert mode_resolution(np.zeros((2, 2)), None, 3.0) == pytest.approx(3.0 / 32)


def test_solve_reports_the_certificate(solved):
    """result.json records tf_certificate and the summary states the proof."""
    tc = solved.to_dict()["tf_certificate"]
    assert tc["proven"] and tc["lower_bound"] <= solved.cost_total <= tc["upper_bound"] * (1 + 1e-12)
    assert tc["intervals"] > 0 and tc["evaluations"] > 0
    assert "global over t_f: proven to 1e-5" in solved.summary()
    assert solved.cost_total == pytest.approx(186.691991, rel=1e-5)


def test_budget_exhausted_says_not_proven():
    res = solve_time_costly(thesis(), scan_points=8, tf_budget=3)
    tc = res.to_dict()["tf_certificate"]
    assert not tc["proven"] and tc["reason"]
    assert "global over t_f: NOT proven" in res.summary()
    assert tc["lower_bound"] < tc["upper_bound"]
