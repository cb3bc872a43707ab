"""Chapter 4 for any linear vehicle (issue 12): a position selector, off-centre elliptic areas, checked
against independent computations.

References (none shares code with the solver):
* a direct transcription of (P): piecewise-constant controls on fine grids with exact ZOH steps and the
  exact (Van Loan) integral of the stage cost, the switching position on the area's boundary and the
  terminal position in the target as constraints, solved by CasADi/IPOPT from several starts; the
  terminal time by a grid plus a bounded scalar search over the transcription's own cost;
* (EP2) at a fixed ``tf`` by scanning the switching position on the area's boundary (an angle) and solving
  the remaining convex problem exactly through its single multiplier;
* the derivative (4.43) by central finite differences;
* the thesis problem with its states reordered (velocity first): the same numbers.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla
from scipy.optimize import minimize_scalar

from twostage.errors import ConfigError
from twostage.linear import LTISystem, double_integrator
from twostage.sets import Ellipsoid
from twostage.timecostly import TimeCostlyProblem, TimeCostlySolver, solve_time_costly

SCAN = 60  # scan points of the solver in these tests (the default 200 gives the same optimum, slower)

AREA = {"shape": [[1, 0.2], [0.2, 0.8]], "radius": 4, "center": [0.5, 0.2]}
TARGET = {"shape": [[2, 0.3], [0.3, 1]], "radius": 1, "center": [0.9, -0.4]}
THESIS = dict(Q=1, R=1, t0=3.0, T=2.0, time_cost=[0, 200])


def lag_model(tau: float = 0.3) -> LTISystem:
    """Double integrator with first-order actuator lag, state [px, py, vx, vy, ax, ay]."""
    A = np.zeros((6, 6))
    A[0, 2] = A[1, 3] = A[2, 4] = A[3, 5] = 1.0
    A[4, 4] = A[5, 5] = -1.0 / tau
    B = np.zeros((6, 2))
    B[4, 0] = B[5, 1] = 1.0 / tau
    return LTISystem(A, B)


def velocity_first() -> LTISystem:
    """The double integrator with the state [vx, vy, px, py]."""
    A = np.zeros((4, 4))
    A[2, 0] = A[3, 1] = 1.0
    B = np.zeros((4, 2))
    B[0, 0] = B[1, 1] = 1.0
    return LTISystem(A, B)


def lag_problem(**over) -> TimeCostlyProblem:
    kw = dict(system=lag_model(), position=[0, 1], Q=np.diag([1, 1, 1, 1, 0.1, 0.1]), R=1, D_p=1, d1=4.0, d2=1.0,
              x0=[8.0, -3.0, 0.0, 2.0, 0.0, 0.0], t0=3.0, T=2.0, time_cost=[0, 200])
    kw.update(over)
    return TimeCostlyProblem(**kw)


def velocity_first_problem() -> TimeCostlyProblem:
    return TimeCostlyProblem(system=velocity_first(), position=[2, 3], D_p=1, d1=4.0, d2=1.0,
                             x0=[0.0, 2.0, 8.0, -3.0], **THESIS)


def off_centre_problem(**over) -> TimeCostlyProblem:
    kw = dict(system=double_integrator(2), area=AREA, target=TARGET, x0=[8.0, -3.0, 0.0, 2.0], **THESIS)
    kw.update(over)
    return TimeCostlyProblem(**kw)


CASES = {"lag": lag_problem, "velocity_first": velocity_first_problem, "off_centre": off_centre_problem}
#: Solver options per case beyond ``scan_points``: the off-centre case with a small budget of the branch and bound
#: over tf (the default spent 351 general-QC2QP solves, most of this file's time, on a proof these tests do not
#: check; the proof on that path: tests/test_timecostly_free_t0.py, tests/test_timecostly_reference.py).  Its
#: answer moves by 2e-8 relative (the transcription's own error is 3e-5); velocity_first keeps the full search,
#: its tf is compared to 2e-6 with the thesis's.
OPTIONS = {"off_centre": dict(tf_budget=40)}


@pytest.fixture(scope="module")
def results():
    return {}


def _result(results, name):
    if name not in results:
        results[name] = solve_time_costly(CASES[name](), scan_points=SCAN, **OPTIONS.get(name, {}))
    return results[name]


# ----------------------------------------------------------------------------- direct transcription
def _zoh_with_cost(A, B, W, h):
    """Exact ZOH step of ``x' = A x + B u`` over ``h`` and the exact ``int_0^h z^T W z dt`` (z = [x; u],
    u constant), by the matrix exponentials of the augmented system (Van Loan)."""
    n, m = B.shape
    Az = np.zeros((n + m, n + m))
    Az[:n, :n], Az[:n, n:] = A, B
    E = sla.expm(Az * h)
    N = n + m
    F = sla.expm(np.block([[-Az.T, W], [np.zeros((N, N)), Az]]) * h)
    Wd = F[N:, N:].T @ F[:N, N:]
    return E[:n, :n], E[:n, n:], 0.5 * (Wd + Wd.T)


class Transcription:
    """(P) at a fixed ``tf`` over piecewise-constant controls (N1 steps on [0, t0], N2 on [t0, tf])."""

    def __init__(self, pr: TimeCostlyProblem, N1: int = 100, N2: int = 60):
        A, B, Q, R = pr.system.A, pr.system.B, pr.Q, pr.R
        n, m = B.shape
        self.pr, self.N1, self.N2, self.n, self.m = pr, N1, N2, n, m
        Ad1, Bd1, W1 = _zoh_with_cost(A, B, sla.block_diag(Q, R), pr.t0 / N1)
        opti = ca.Opti()
        X = opti.variable(n, N1 + N2 + 1)
        U = opti.variable(m, N1 + N2)
        Ad2, Bd2, W2 = opti.parameter(n, n), opti.parameter(n, m), opti.parameter(n + m, n + m)
        cost = 0
        opti.subject_to(X[:, 0] == pr.x0)
        for k in range(N1 + N2):
            z = ca.vertcat(X[:, k], U[:, k])
            Ad, Bd, W = (Ad1, Bd1, W1) if k < N1 else (Ad2, Bd2, W2)
            opti.subject_to(X[:, k + 1] == Ad @ X[:, k] + Bd @ U[:, k])
            cost += 0.5 * ca.bilin(W, z, z)
        idx = list(pr.position)
        a, t = pr.area, pr.target
        ys, yf = X[idx, N1] - a.center, X[idx, N1 + N2] - t.center
        opti.subject_to(ca.bilin(a.shape, ys, ys) == a.radius ** 2)
        opti.subject_to(ca.bilin(t.shape, yf, yf) <= t.radius ** 2)
        opti.minimize(cost)
        opti.solver("ipopt", {"expand": True, "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                              "ipopt.tol": 1e-12})
        self.opti, self.X, self.U, self.params, self.cost = opti, X, U, (Ad2, Bd2, W2), cost

    def _guesses(self, starts: int):
        pr, n = self.pr, self.n
        a, t = pr.area, pr.target
        idx = list(pr.position)
        Linv = np.linalg.inv(np.linalg.cholesky(a.shape)).T
        for th in np.linspace(0.0, 2 * np.pi, starts, endpoint=False):
            sw, end = np.array(pr.x0, dtype=float), np.zeros(n)
            sw[idx] = a.center + a.radius * Linv @ np.array([np.cos(th), np.sin(th)])
            end[idx] = t.center
            yield np.hstack([np.linspace(pr.x0, sw, self.N1 + 1).T, np.linspace(sw, end, self.N2 + 1)[1:].T])

    def solve(self, tf: float, *, starts: int = 4, guess=None):
        """``(cost of (P) at tf, states (n, N1 + N2 + 1))``: the best IPOPT run."""
        pr, n, m = self.pr, self.n, self.m
        vals = _zoh_with_cost(pr.system.A, pr.system.B, sla.block_diag(np.zeros((n, n)), pr.R),
                              (tf - pr.t0) / self.N2)
        for P, val in zip(self.params, vals):
            self.opti.set_value(P, val)
        best = None
        for X0 in ([guess] if guess is not None else self._guesses(starts)):
            self.opti.set_initial(self.X, X0)
            self.opti.set_initial(self.U, 0.0)
            try:
                sol = self.opti.solve()
            except RuntimeError:  # IPOPT did not converge from this start
                continue
            v = float(sol.value(self.cost))
            if best is None or v < best[0]:
                best = (v, np.asarray(sol.value(self.X)))
        assert best is not None, "the transcription found no solution"
        return best[0] + pr.time_cost.phi(tf - pr.t0), best[1]

    def optimum(self, *, grid: int = 6):
        """The transcription's own terminal-time search: a grid, then a bounded search in the best cells."""
        pr = self.pr
        tfs = pr.t0 + pr.T * np.arange(1, grid + 1) / grid
        runs = [self.solve(tf) for tf in tfs]
        k = int(np.argmin([r[0] for r in runs]))
        lo, hi = (tfs[k - 1] if k > 0 else pr.t0 + 1e-3 * pr.T), (tfs[k + 1] if k + 1 < grid else tfs[k])
        warm = runs[k][1]
        res = minimize_scalar(lambda tf: self.solve(tf, guess=warm)[0], bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-5})
        if res.fun < runs[k][0]:
            return float(res.x), float(res.fun), self.solve(float(res.x), guess=warm)[1]
        return float(tfs[k]), float(runs[k][0]), runs[k][1]


@pytest.mark.parametrize("name", list(CASES))
def test_cost_matches_a_direct_transcription(results, name):
    res = _result(results, name)
    pr = res.problem
    assert res.strong_duality and res.checks()["ok"]
    tr = Transcription(pr)
    tf_ref, cost_ref, X = tr.optimum()
    assert abs(res.cost_total - cost_ref) <= 2e-3 * abs(cost_ref)
    assert res.cost_total <= cost_ref * (1 + 1e-6)  # piecewise-constant controls cannot do better
    assert abs(res.tf - tf_ref) <= 0.02 * pr.T
    # the switching positions agree (the optimum is unique here)
    idx = list(pr.position)
    assert np.linalg.norm(res.solution.r0[idx] - X[idx, tr.N1]) <= 2e-2 * pr.area.radius


@pytest.mark.parametrize("name", list(CASES))
def test_switch_on_the_area_boundary_and_end_in_the_target(results, name):
    res = _result(results, name)
    pr, s, tr = res.problem, res.solution, res.trajectory
    a, t = pr.area, pr.target
    assert abs(a.value(pr.positions(s.r0)) - a.radius ** 2) <= 1e-8 * a.radius ** 2
    assert t.value(pr.positions(s.rf)) <= t.radius ** 2 * (1 + 1e-8)
    # the simulated trajectory (CVODES from x0 with the optimal feedback and open-loop controls)
    k0 = int(np.argmin(np.abs(tr.t - pr.t0)))
    assert abs(a.value(pr.positions(tr.x[k0])) - a.radius ** 2) <= 1e-6 * a.radius ** 2
    assert t.value(pr.positions(tr.x[-1])) <= t.radius ** 2 * (1 + 1e-6)
    assert not a.contains(pr.positions(pr.x0))


def test_the_paths_that_answer(results):
    assert _result(results, "lag").solution.path == "p4"
    assert _result(results, "velocity_first").solution.path == "p4"
    off = _result(results, "off_centre")
    assert off.solution.path == "qc2qp" and off.to_dict()["certificate"]["path"] == "qc2qp"
    assert "posed as a general QC2QP" in off.summary()


def test_velocity_first_state_order_gives_the_thesis_numbers(results):
    """The thesis problem with the states reordered: same optimum (Section 4.4: tf = 3.4201, cost 186.69)."""
    res = _result(results, "velocity_first")
    assert res.tf == pytest.approx(3.420130, abs=2e-6)
    assert res.cost_total == pytest.approx(186.691991, rel=1e-7)
    thesis = TimeCostlyProblem(system=double_integrator(2), D_p=1, d1=4.0, d2=1.0, x0=[8.0, -3.0, 0.0, 2.0],
                               **THESIS)
    ref = TimeCostlySolver(thesis).solve(res.tf)
    perm = [2, 3, 0, 1]  # [vx, vy, px, py] -> [px, py, vx, vy]
    assert np.allclose(res.solution.r0[perm], ref.r0, atol=1e-8)
    assert np.allclose(res.solution.rf[perm], ref.rf, atol=1e-8)
    assert res.to_dict()["problem_data"]["position"] == [2, 3]
    assert "p = 2 position coordinates y = (x2, x3)" in res.summary()


# ----------------------------------------------------------------------------- (EP2) at fixed tf
def _convex_given_switch(Q0, b0, Q2, b2, c2, fixed, value):
    """min q0 over the free coordinates with y[fixed] = value and q2 <= 0 (one multiplier, bisection)."""
    free = np.setdiff1d(np.arange(Q0.shape[0]), fixed)
    Mz, cz = Q0[np.ix_(free, free)], Q0[np.ix_(free, fixed)] @ value + b0[free]
    const = value @ Q0[np.ix_(fixed, fixed)] @ value + 2 * b0[fixed] @ value
    Gz, gz = Q2[np.ix_(free, free)], Q2[np.ix_(free, fixed)] @ value + b2[free]
    kz = value @ Q2[np.ix_(fixed, fixed)] @ value + 2 * b2[fixed] @ value + c2

    def z_of(mu):
        return -np.linalg.solve(Mz + mu * Gz, cz + mu * gz)

    def g(mu):
        z = z_of(mu)
        return z @ Gz @ z + 2 * gz @ z + kz

    mu = 0.0
    if g(0.0) > 0:
        lo, hi = 0.0, 1.0
        while g(hi) > 0:
            hi *= 4
        while hi - lo > 1e-14 * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if g(mid) > 0 else (lo, mid)
        mu = hi
    z = z_of(mu)
    return float(z @ Mz @ z + 2 * cz @ z + const)


def reference_ep2(pr: TimeCostlyProblem, tf: float, grid: int = 180, solver: TimeCostlySolver | None = None) -> float:
    """(EP2) without the constant: scan the switching position on the area's boundary (p = 2), on the QC2QP
    data of ``solver`` (default: a ``TimeCostlySolver(pr, ep2_form="qc2qp")``)."""
    solver = solver or TimeCostlySolver(pr, ep2_form="qc2qp")
    (Q0, b0, _, _, _, Q2, b2, c2), _, _ = solver.ep2_data(tf)
    a, idx = pr.area, np.array(pr.position)
    Linv = np.linalg.inv(np.linalg.cholesky(a.shape)).T

    def val(th):
        return _convex_given_switch(Q0, b0, Q2, b2, c2, idx, a.center + a.radius * Linv @ [np.cos(th), np.sin(th)])

    ths = np.linspace(0.0, 2 * np.pi, grid, endpoint=False)
    vals = [val(t) for t in ths]
    k, h = int(np.argmin(vals)), ths[1] - ths[0]
    r = minimize_scalar(val, bounds=(ths[k] - h, ths[k] + h), method="bounded", options={"xatol": 1e-12})
    return min(float(r.fun), vals[k])


@pytest.mark.parametrize("make, tfs", [
    (off_centre_problem, [3.04, 3.3, 3.42, 4.5]),
    (lambda: lag_problem(D_p=None, d1=None, d2=None, area=AREA, target=TARGET), [3.2, 3.6, 4.8]),
])
def test_general_ep2_matches_the_boundary_scan(make, tfs):
    pr = make()
    s = TimeCostlySolver(pr)
    for tf in tfs:
        sol = s.solve(tf)
        assert sol.path in ("qc2qp", "fallback")
        assert sol.p4.value == pytest.approx(reference_ep2(pr, tf), rel=1e-8)


def test_general_route_equals_p4_on_the_thesis_problem():
    """The general QC2QP (forced; dual Newton and the solve_qc2qp route) gives (P4)'s answer."""
    pr = TimeCostlyProblem(system=double_integrator(2), D_p=1, d1=4.0, d2=1.0, x0=[8.0, -3.0, 0.0, 2.0], **THESIS)
    p4, gen, sdp = (TimeCostlySolver(pr), TimeCostlySolver(pr, ep2_form="qc2qp"),
                    TimeCostlySolver(pr, ep2_form="qc2qp", fast=False))
    for tf in (3.2, 3.420130348, 4.7):
        a, b, c = p4.solve(tf), gen.solve(tf), sdp.solve(tf)
        assert a.path == "p4" and b.path == "qc2qp" and c.path == "qc2qp" and c.p4.method != "dual_newton"
        for other in (b, c):
            assert other.p4.strong_duality
            assert other.objective == pytest.approx(a.objective, rel=1e-9)
            assert other.dcost == pytest.approx(a.dcost, rel=1e-6)
            assert other.lambda2 == pytest.approx(a.lambda2, rel=1e-6)
            assert np.allclose(other.r0, a.r0, atol=1e-6) and np.allclose(other.rf, a.rf, atol=1e-6)


@pytest.mark.parametrize("make", [off_centre_problem, lag_problem,
                                  lambda: lag_problem(D_p=None, d1=None, d2=None, area=AREA, target=TARGET)])
def test_derivative_443_matches_finite_differences(make):
    pr = make()
    s = TimeCostlySolver(pr)
    for tf in (3.25, 3.5, 4.4):
        h = 1e-5
        fd = (s.solve(tf + h).cost - s.solve(tf - h).cost) / (2 * h)
        assert s.solve(tf).dcost == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_lambda2_is_the_target_multiplier_of_the_general_problem():
    """nu = 2 lambda2 C^T S2 (C rf - c2) at the optimum (4.44 with the target's gradient)."""
    pr = off_centre_problem()
    sol = TimeCostlySolver(pr).solve(3.42)
    assert sol.p4.dual_multipliers[1] == pytest.approx(sol.lambda2, rel=1e-6)


# ----------------------------------------------------------------------------- the search bound
def test_optimum_at_the_search_bound_is_reported():
    pr = TimeCostlyProblem(system=double_integrator(2), D_p=1, d1=4.0, d2=1.0, x0=[8.0, -3.0, 0.0, 2.0],
                           Q=1, R=1, t0=3.0, T=2.0, time_cost=[0, 0.5])
    res = solve_time_costly(pr, scan_points=20)
    assert res.tf == pr.t0 + pr.T and res.tf_at_bound
    assert res.to_dict()["tf_at_bound"] is True
    assert "the optimum is at the search bound t0 + T = 5: T limits the answer" in res.summary()


def test_interior_optimum_is_not_at_the_bound(results):
    res = _result(results, "off_centre")
    assert res.to_dict()["tf_at_bound"] is False and "search bound" not in res.summary()


# ----------------------------------------------------------------------------- the position and the areas
def test_position_is_required_unless_the_model_is_kinematic():
    """The silent misreading of issue 12: a 6-state lag model was read as p = 3 (px, py, vx)."""
    with pytest.raises(ConfigError, match=r"^position: missing: the model \(n = 6 states\) is not in the "
                                          r"kinematic form") as err:
        lag_problem(position=None)
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=r"^position: missing"):
        TimeCostlyProblem(system=velocity_first(), D_p=1, d1=4.0, d2=1.0, x0=[0.0, 2.0, 8.0, -3.0], **THESIS)
    pr = TimeCostlyProblem(system=double_integrator(3), D_p=1, d1=3.0, d2=1.0, x0=[5, 0, 0, 0, 0, 0], Q=1, R=1,
                           t0=2.0, T=2.0, time_cost=[0, 10])
    assert pr.position == (0, 1, 2) and pr.D_p.shape == (3, 3)
    assert np.array_equal(pr.selector, np.hstack([np.eye(3), np.zeros((3, 3))]))
    # an explicit position of any length is taken as given (D_p = 1 is then I of that size)
    assert lag_problem(position=[0, 1, 2]).p == 3


@pytest.mark.parametrize("over, message", [
    (dict(position=[0, 0]), r"^position: index 0 appears more than once"),
    (dict(position=[0, 6]), r"^position: index 6 \(entry 1\) is out of range for n = 6 states \(indices 0..5\)$"),
    (dict(position=[-1, 0]), r"^position: index -1 \(entry 0\) is out of range"),
    (dict(position=[0, 1.5]), r"^position\[1\]: must be an integer, got 1.5$"),
    (dict(position="01"), r"^position: must be a list of state indices"),
    (dict(position=[]), r"^position: must not be empty"),
    (dict(position=[0, 1, 2], D_p=[[1, 0], [0, 1]]), r"^position: has 3 indices but D_p is 2x2"),
    (dict(position=[0, 1, 2], D_p=[1, 1]), r"^position: has 3 indices but D_p is 2x2"),
    (dict(position=[0, 1, 2], D_p=None, d1=None, d2=None, area=AREA, target=TARGET),
     r"^position: has 3 indices but area.shape is 2x2"),
])
def test_bad_position_is_one_line_naming_the_key(over, message):
    with pytest.raises(ConfigError, match=message) as err:
        lag_problem(**over)
    assert "\n" not in str(err.value)


def test_target_outside_the_area_is_one_line_with_the_margin():
    with pytest.raises(ConfigError) as err:
        off_centre_problem(target={"shape": [[2, 0.3], [0.3, 1]], "radius": 1, "center": [3.9, 0.0]})
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("target: must lie inside the area")
    # the reported reach: the largest area level over the target, checked by sampling its boundary
    t = Ellipsoid(TARGET["shape"], 1.0, [3.9, 0.0])
    a = Ellipsoid(AREA["shape"], AREA["radius"], AREA["center"])
    reach = float(np.max(a.level(t.boundary_points(20000))))
    assert f"containment margin {1 - reach:.3g}" in msg
    assert f"{reach:.6g} area.radius" in msg


@pytest.mark.parametrize("over, message", [
    (dict(x0=[0.5, 0.2, 0.0, 0.0]), r"^x0: must start outside the time-costly area \(its position \[0.5, 0.2\] "),
    (dict(D_p=1), r"^D_p: give either area and target or the shorthand D_p, d1, d2, not both$"),
    (dict(target=None), r"^target: missing \(area and target go together"),
    (dict(area={"shape": 1, "radius": 4, "centre": [0, 0]}), r"^area.centre: unknown key"),
    (dict(area={"shape": [[1, 2], [2, 1]], "radius": 4}), r"^area.shape: must be positive definite"),
    (dict(area={"shape": 1, "radius": -4}), r"^area.radius: must be positive"),
    (dict(target={"shape": 1, "radius": 1, "center": [0, 0, 0]}), r"^target.center: expected 2 entries"),
])
def test_bad_areas_are_one_line_errors(over, message):
    with pytest.raises(ConfigError, match=message) as err:
        off_centre_problem(**over)
    assert "\n" not in str(err.value)


def test_problem_data_has_position_and_areas():
    d = off_centre_problem().to_dict()
    assert d["position"] == [0, 1]
    assert d["area"] == {"shape": [[1.0, 0.2], [0.2, 0.8]], "radius": 4.0, "center": [0.5, 0.2]}
    assert d["target"] == {"shape": [[2.0, 0.3], [0.3, 1.0]], "radius": 1.0, "center": [0.9, -0.4]}
    assert d["D_p"] is None and d["d1"] is None and d["d2"] is None
    # concentric with one shape: the shorthand keys are filled too, the problem is the shorthand's
    same = off_centre_problem(area={"shape": [1, 2], "radius": 4}, target={"shape": [1, 2], "radius": 1})
    short = off_centre_problem(area=None, target=None, D_p=[1, 2], d1=4, d2=1)
    assert same.to_dict() == short.to_dict() and same.p4_structure


def test_centred_areas_of_different_shapes_use_p4_and_agree_with_the_general_route():
    """(P4) needs no common shape, only centres at the origin (no linear terms): both routes agree."""
    pr = off_centre_problem(area={"shape": AREA["shape"], "radius": 4}, target={"shape": TARGET["shape"], "radius": 1})
    assert pr.p4_structure and pr.D_p is None
    p4, gen = TimeCostlySolver(pr), TimeCostlySolver(pr, ep2_form="qc2qp")
    for tf in (3.1, 3.45, 4.6):
        a, b = p4.solve(tf), gen.solve(tf)
        assert a.path == "p4" and b.path == "qc2qp" and a.p4.strong_duality and b.p4.strong_duality
        assert b.objective == pytest.approx(a.objective, rel=1e-9)
        assert b.dcost == pytest.approx(a.dcost, rel=1e-6) and b.lambda2 == pytest.approx(a.lambda2, rel=1e-6)
        assert a.p4.value == pytest.approx(reference_ep2(pr, tf), rel=1e-8)
