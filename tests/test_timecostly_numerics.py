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


def test_large_n_ep2_against_the_angle_scan():
    """n = 30 (fully actuated, the full (P4) answers): certified and equal to the boundary scan."""
    pr = mechanical_problem(30, 15)
    sol = TimeCostlySolver(pr).solve(4.0)
    assert sol.path == "p4" and sol.p4.strong_duality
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


# ----------------------------------------------------------------------------- large n, ill-conditioned data
def two_stage_transcription(pr: TimeCostlyProblem, tf: float, N1: int, N2: int) -> np.ndarray:
    """The quadratic form ``T`` with ``J*(y0, yf) = [x0; y0; yf]^T T [x0; y0; yf]`` of the two-stage problem at
    fixed ``tf`` restricted to piecewise-constant inputs (``N1`` outer, ``N2`` inner intervals; exact ZOH steps
    and stage-cost integrals, states and inputs as variables, sparse KKT), ``y0, yf`` the positions at ``t0``
    and ``tf``: an independent route to (EP2) (no gramian, no Riccati equation, no Xi)."""
    from test_lq import _interval_matrices
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    A, B, Q, R = pr.system.A, pr.system.B, pr.Q, pr.R
    n, m = B.shape
    C = pr.selector
    p = C.shape[0]
    if np.ndim(N1) == 0:  # uniform meshes
        h1, h2 = np.full(N1, pr.t0 / N1), np.full(N2, (tf - pr.t0) / N2)
    else:                 # the interval lengths of each stage (graded meshes for stiff data)
        h1, h2 = np.asarray(N1, dtype=float), np.asarray(N2, dtype=float)
    N1, N2 = len(h1), len(h2)
    mats = {}
    for h, Qs in [(h, Q) for h in h1] + [(h, np.zeros_like(Q)) for h in h2]:
        key = (float(h), bool(np.any(Qs)))
        if key not in mats:
            mats[key] = _interval_matrices(A, B, Qs, R, h)
    steps = [mats[(float(h), bool(np.any(Q)))] for h in h1] + [mats[(float(h), False)] for h in h2]
    N = N1 + N2
    blk = n + m
    nz = (N + 1) * n + N * m
    Hs = sp.block_diag([sp.csr_matrix(st[2]) for st in steps] + [sp.csr_matrix((n, n))], format="csr")
    rows, cols, vals = [], [], []
    for k in range(N):
        Ad, Bd = steps[k][0], steps[k][1]
        step = np.hstack([-Ad, -Bd, np.eye(n)])       # x_{k+1} - Ad x_k - Bd u_k = 0
        r_i, c_j = np.nonzero(np.ones_like(step))
        rows.append(k * n + r_i)
        cols.append(k * blk + c_j)
        vals.append(step.ravel())
    dyn = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(N * n, nz))
    first = sp.hstack([sp.eye(n), sp.csr_matrix((n, nz - n))])
    sw = sp.hstack([sp.csr_matrix((p, N1 * blk)), sp.csr_matrix(C), sp.csr_matrix((p, nz - N1 * blk - n))])
    last = sp.hstack([sp.csr_matrix((p, nz - n)), sp.csr_matrix(C)])
    Cc = sp.vstack([first, dyn, sw, last], format="csc")
    nc = Cc.shape[0]
    KKT = sp.bmat([[Hs, Cc.T], [Cc, None]], format="csc")
    npar = n + 2 * p
    rhs = np.zeros((nz + nc, npar))
    rhs[nz:nz + n, :n] = np.eye(n)
    rhs[nz + n + N * n:nz + n + N * n + p, n:n + p] = np.eye(p)
    rhs[nz + nc - p:, n + p:] = np.eye(p)
    Z = spla.splu(KKT).solve(rhs)[:nz]
    T = 0.5 * Z.T @ (Hs @ Z)
    return 0.5 * (T + T.T)


def ep2_by_transcription(pr: TimeCostlyProblem, tf: float, N1: int, N2: int, grid: int = 120) -> tuple[float, np.ndarray]:
    """(EP2) at ``tf`` from :func:`two_stage_transcription` (Richardson-extrapolated from ``N`` and ``2N``): the
    switching position scanned over the area's boundary (angle grid, then a bounded scalar search), the terminal
    position minimised over the target for each (a 2-D convex problem, by bisection on its multiplier).
    Returns ``(J*, y0)`` (the cost without the time term, and the best switching position)."""
    from scipy.optimize import minimize_scalar

    if np.ndim(N1) == 0:
        T1, T2 = two_stage_transcription(pr, tf, N1, N2), two_stage_transcription(pr, tf, 2 * N1, 2 * N2)
    else:                 # every interval halved
        T1 = two_stage_transcription(pr, tf, N1, N2)
        T2 = two_stage_transcription(pr, tf, np.repeat(np.asarray(N1) / 2, 2), np.repeat(np.asarray(N2) / 2, 2))
    T = (4 * T2 - T1) / 3
    n, p = pr.system.n, pr.p
    x0 = np.asarray(pr.x0, dtype=float)
    Tyy = T[n:, n:]
    ty = T[n:, :n] @ x0
    c = float(x0 @ T[:n, :n] @ x0)
    a, t = pr.area, pr.target
    La = np.linalg.inv(np.linalg.cholesky(a.shape)).T
    S2 = np.asarray(t.shape, dtype=float)

    def inner(y0):  # min over yf in the target of [y0; yf]^T Tyy [y0; yf] + 2 ty^T [y0; yf] + c
        H = Tyy[p:, p:]
        g = Tyy[p:, :p] @ y0 + ty[p:]
        base = float(y0 @ Tyy[:p, :p] @ y0 + 2 * ty[:p] @ y0) + c

        def yf_of(lam):
            return np.linalg.solve(H + lam * S2, -(g - lam * S2 @ t.center))

        def out(yf):
            return float((yf - t.center) @ S2 @ (yf - t.center)) - t.radius ** 2

        yf = yf_of(0.0)
        if out(yf) > 0:
            lo, hi = 0.0, 1.0
            while out(yf_of(hi)) > 0:
                hi *= 2
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if not lo < mid < hi:   # adjacent doubles: every further halving leaves lo and hi as they are
                    break
                lo, hi = (mid, hi) if out(yf_of(mid)) > 0 else (lo, mid)
            yf = yf_of(hi)
        return base + float(yf @ H @ yf + 2 * g @ yf)

    if p == 1:  # the boundary is two points
        pts = [a.center + a.radius * La @ [sg] for sg in (-1.0, 1.0)]
        vals = [inner(y) for y in pts]
        k = int(np.argmin(vals))
        return vals[k], pts[k]

    def val(th):
        return inner(a.center + a.radius * La @ [np.cos(th), np.sin(th)])

    ths = np.linspace(0.0, 2 * np.pi, grid, endpoint=False)
    vals = [val(th) for th in ths]
    k, h = int(np.argmin(vals)), ths[1] - ths[0]
    r = minimize_scalar(val, bounds=(ths[k] - h, ths[k] + h), method="bounded", options={"xatol": 1e-12})
    th = r.x if r.fun <= vals[k] else ths[k]
    return min(float(r.fun), vals[k]), a.center + a.radius * La @ [np.cos(th), np.sin(th)]


def mechanical_problem(n: int, act: int, **over) -> TimeCostlyProblem:
    x0 = np.zeros(n)
    x0[:2] = [8.0, -3.0]
    kw = dict(system=mechanical(n, act, n), position=[0, 1], Q=1, R=1, D_p=1, d1=4.0, d2=1.0, x0=x0, t0=3.0, T=2.0,
              time_cost=[0, 200])
    kw.update(over)
    return TimeCostlyProblem(**kw)


@pytest.mark.parametrize("tf", [3.3, 3.8, 4.6])
def test_reduced_form_equals_the_full_form(tf):
    """The reduced (EP2) over the positions (forced) against the full (P4) on a well-conditioned problem: the
    same value, states and derivative (two formulations, two solvers)."""
    pr = n3_problem()
    full, red = TimeCostlySolver(pr).solve(tf), TimeCostlySolver(pr, ep2_form="reduced").solve(tf)
    assert full.path == "p4" and red.path == "reduced" and full.p4.strong_duality and red.p4.strong_duality
    assert red.objective == pytest.approx(full.objective, rel=1e-11)
    assert np.abs(red.r0 - full.r0).max() < 1e-9 and np.abs(red.rf - full.rf).max() < 1e-9
    assert red.dcost == pytest.approx(full.dcost, rel=1e-8)


@pytest.mark.parametrize("n, act, tf", [(40, 6, 3.5), (60, 10, 3.5)])
def test_large_n_ep2_against_a_direct_transcription(n, act, tf):
    """n = 40 and 60 (6 and 10 of 20/30 coordinates actuated; Xi3 has condition ~1e10, the gramian 1e17 at
    tf - t0 = 1): the reduced form is certified and its cost equals the Richardson-extrapolated direct
    transcription of the two-stage problem with the switching position scanned over the area's boundary
    (reached: 1.3e-9 and 2.1e-9 relative with 100/50 intervals, 8e-11 and 1.3e-10 with 200/100)."""
    pr = mechanical_problem(n, act)
    s = TimeCostlySolver(pr)
    assert s.reduced and s.xi3_condition > 1e8
    sol = s.solve(tf)
    assert sol.path == "reduced" and sol.p4.strong_duality
    ref, y0 = ep2_by_transcription(pr, tf, 100, 50, grid=72)
    assert sol.cost == pytest.approx(ref, rel=2e-8)
    assert np.abs(pr.positions(sol.r0) - y0).max() < 1e-5


@pytest.fixture(scope="module")
def n40_result():
    """The full solve at n = 40 (shared by the tests below)."""
    return solve_time_costly(mechanical_problem(40, 6), scan_points=32, tf_budget=0)


def test_large_n_solve_is_checked_by_the_exact_propagation(n40_result):
    """n = 40: the fixed-end cost-to-go of the CVODES check is beyond double precision below a horizon of ~0.9
    (gramian condition > 1e16), so the optimal controls are propagated by matrix exponentials: they reach
    r*(t0) and r*(tf) and integrate to the reported cost (measured: 6e-15, 9e-15, 3e-15)."""
    res = n40_result
    ch = res.checks()
    assert ch["ok"] and ch["simulation"] == "expm" and res.trajectory.method == "expm"
    assert ch["switch_error"] < 1e-9 and ch["terminal_error"] < 1e-9 and ch["cost_rel_error"] < 1e-9
    assert res.certificate()["path"] == "reduced" and res.strong_duality
    assert "reduced form over the positions" in res.summary() and "matrix-exponential propagation" in res.summary()


def test_large_n_solve_against_a_direct_transcription(n40_result):
    """n = 40: the reported optimum against the direct transcription: its cost at the reported tf, and no
    better tf nearby (the transcription at tf +- 0.02 costs more)."""
    res = n40_result
    pr = res.problem
    tf = res.tf
    ref, _ = ep2_by_transcription(pr, tf, 100, 50, grid=72)
    assert res.solution.cost == pytest.approx(ref, rel=2e-8)
    for d in (-0.02, 0.02):
        other, _ = ep2_by_transcription(pr, tf + d, 100, 50, grid=72)
        assert other + pr.time_cost.phi(tf + d - pr.t0) > res.cost_total


def test_propagation_check_catches_a_wrong_switching_state(n40_result):
    """The exact propagation is a check that can fail: a perturbed r*(t0) is not reached."""
    from dataclasses import replace as dc_replace
    from twostage.timecostly.simulation import propagate

    res = n40_result
    sol = dc_replace(res.solution, r0=res.solution.r0 + 1e-4)
    tr = propagate(res.problem, sol)
    assert tr.switch_error > 1e-6


def graded_mesh(length: float, h_min: float, ratio: float = 1.1, h_max: float | None = None) -> np.ndarray:
    """Interval lengths over ``[0, length]`` growing geometrically from ``h_min`` at both ends (boundary layers
    of stiff optimal arcs) up to ``h_max``."""
    h_max = length / 100 if h_max is None else h_max
    side, h = [], h_min
    while sum(side) + h < 0.5 * length and h < h_max:
        side.append(h)
        h *= ratio
    mid = length - 2 * sum(side)
    k = max(1, int(np.ceil(mid / h_max)))
    return np.concatenate([side, np.full(k, mid / k), side[::-1]])


def thesis_problem(**over) -> TimeCostlyProblem:
    """The thesis's Chapter 4 problem (double integrator in the plane), with overrides."""
    from test_timecostly_general import double_integrator
    kw = dict(system=double_integrator(2), Q=1, R=1, D_p=1, d1=4.0, d2=1.0, x0=[8.0, -3.0, 0.0, 2.0], t0=3.0, T=2.0,
              time_cost=[0, 200])
    kw.update(over)
    return TimeCostlyProblem(**kw)


def chain_problem(n: int = 10) -> TimeCostlyProblem:
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return thesis_problem(system=LTISystem(A, B), position=[0], x0=[8.0] + [0.0] * (n - 1))


#: The issue's numerical-range cases: the problem and the smallest interval of the transcription's graded mesh.
RANGE_CASES = {
    "R1e-8": (lambda: thesis_problem(R=1e-8), 1e-6),
    "Q1e12": (lambda: thesis_problem(Q=1e12), 1e-8),
    "t0_1e-4": (lambda: thesis_problem(t0=1e-4), 1e-8),
    "chain10": (chain_problem, 1e-3),
}


def geometry_problem(eps: float = 1e-6) -> TimeCostlyProblem:
    return thesis_problem(d1=4.0 * eps, d2=1.0 * eps, x0=[8.0 * eps, -3.0 * eps, 0.0, 2.0 * eps])


def transcription_at(pr: TimeCostlyProblem, tf: float, h_min: float) -> float:
    """``J*(tf)`` by the graded-mesh direct transcription (every interval halved for Richardson)."""
    tau = tf - pr.t0
    m1 = graded_mesh(pr.t0, min(h_min, pr.t0 / 1000), 1.1, min(pr.t0 / 50, 0.015))
    m2 = graded_mesh(tau, min(h_min, tau / 1000), 1.1, min(tau / 50, 0.015))
    return ep2_by_transcription(pr, tf, m1, m2, grid=72)[0]


@pytest.fixture(scope="module")
def range_results():
    """The full solves of the numerical-range cases (a small search: the proof is tested elsewhere), shared."""
    return {k: solve_time_costly(make(), scan_points=32, tf_budget=0) for k, (make, _) in RANGE_CASES.items()}


@pytest.mark.parametrize("case", list(RANGE_CASES))
def test_numerical_range_answers_against_a_graded_transcription(case, range_results):
    """R = 1e-8 (Hamiltonian rates 1e4), Q = 1e12 (1e6), t0 = 1e-4 (outer and inner cost scales 1e12 apart), a
    chain of 10 integrators (gramian condition > 1e30): each answered, certified at the reported tf, its checks
    pass (the exact propagation where CVODES cannot follow), and its cost equals a direct transcription on a
    graded mesh (boundary layers of the stiff arcs resolved; reached 4.5e-10, 5.4e-10, 1.2e-9, 2e-8)."""
    res = range_results[case]
    ch = res.checks()
    assert ch["ok"], ch
    assert res.strong_duality
    ref = transcription_at(res.problem, res.tf, RANGE_CASES[case][1])
    assert res.solution.cost == pytest.approx(ref, rel=1e-7)


def test_stiff_weights_are_checked_by_the_exact_propagation(range_results):
    """R = 1e-8: the CVODES simulation of the controls cannot follow (it was the old 'needs a milder ratio of Q
    and R' error); the check used is the matrix-exponential propagation, and the summary says so."""
    res = range_results["R1e-8"]
    assert res.checks()["simulation"] == "expm"
    assert "matrix-exponential propagation" in res.summary()


@pytest.fixture(scope="module")
def unscaled_solves():
    """(EP2) of the unscaled thesis problem at the scale tests' tf (shared by both eps: tf = 3.001 goes through
    the IPOPT fallback, seconds)."""
    return {tf: TimeCostlySolver(thesis_problem()).solve(tf) for tf in (3.001, 3.3, 4.5)}


@pytest.mark.parametrize("eps", [1e-6, 1e3])
def test_geometry_scale_invariance(eps, unscaled_solves):
    """States and areas scaled by eps: J*(tf) scales by eps^2 exactly (a linear problem), at fixed tf."""
    scaled = thesis_problem(d1=4.0 * eps, d2=1.0 * eps, x0=[8.0 * eps, -3.0 * eps, 0.0, 2.0 * eps])
    for tf in (3.001, 3.3, 4.5):
        a, b = unscaled_solves[tf], TimeCostlySolver(scaled).solve(tf)
        assert b.p4.strong_duality
        assert b.cost == pytest.approx(eps * eps * a.cost, rel=1e-9)
        assert np.allclose(b.r0, eps * a.r0, rtol=1e-5, atol=1e-9 * eps)   # tf = 3.001: r0 to ~1e-7


def test_weight_scale_invariance():
    """Q and R scaled by c: J*(tf) scales by c (c = 1e12: the outer and inner stage both stiff-free)."""
    c = 1e12
    for tf in (3.2, 4.0):
        a, b = TimeCostlySolver(thesis_problem()).solve(tf), TimeCostlySolver(thesis_problem(Q=c, R=c)).solve(tf)
        assert b.p4.strong_duality and b.cost == pytest.approx(c * a.cost, rel=1e-9)


def test_scaled_geometry_at_its_optimum_against_a_graded_transcription():
    """The geometry scaled by 1e-6 (equivalently: the time cost 2e14 times dearer): the optimum is 1.25e-3 after
    t0 (found by the full search: tf = 3.00125, cost 0.2500054); (EP2) there is certified in the reduced form
    and equals the transcription.  (A point with cost 0.00697 once reported as 'proven' was an infeasible IPOPT
    answer: such points are no longer upper bounds.)"""
    pr = geometry_problem()
    sol = TimeCostlySolver(pr).solve(3.00125)
    assert sol.p4.strong_duality
    assert sol.cost == pytest.approx(transcription_at(pr, 3.00125, 1e-7), rel=1e-7)
    assert sol.objective == pytest.approx(0.2500054, rel=1e-6)


def test_far_frame_is_solved_at_the_area_centre():
    """The layout translated to (1e4, 1e4) with the outer cost on the velocities only (so the translation is a
    symmetry: A e = 0, Q e = 0): the same tf, cost and proof as centred (before: cost 2e-7 off and the proof lost
    to the 600 s limit, the bounds not being translation-free); the answer is in the user's frame.  With Q on
    the positions the translation changes the problem and is not applied."""
    Q = np.diag([0.0, 0.0, 1.0, 1.0])
    c = [1e4, 1e4]
    far = thesis_problem(Q=Q, D_p=None, d1=None, d2=None, area={"radius": 4.0, "center": c},
                         target={"radius": 1.0, "center": c}, x0=[8 + 1e4, -3 + 1e4, 0, 2])
    from twostage.timecostly.solver import frame_translation
    assert np.allclose(frame_translation(far), [1e4, 1e4, 0, 0])
    assert frame_translation(thesis_problem(D_p=None, d1=None, d2=None, area={"radius": 4.0, "center": c},
                                            target={"radius": 1.0, "center": c})) is None
    # 32 initial scan points (not the default 200): the branch and bound refines the grid to the same proof
    a, b = (solve_time_costly(thesis_problem(Q=Q), scan_points=32, tf_budget=400),
            solve_time_costly(far, scan_points=32, tf_budget=400))
    assert b.problem is far and b.tf == pytest.approx(a.tf, abs=1e-9)
    assert b.cost_total == pytest.approx(a.cost_total, rel=1e-12)
    assert a.tf_certificate["proven"] and b.tf_certificate["proven"]
    assert np.allclose(b.solution.r0, a.solution.r0 + [1e4, 1e4, 0, 0], rtol=0, atol=1e-8)
    assert b.checks()["ok"] and b.checks()["geometry"]["switch_on_area_boundary"] < 1e-9


def test_reduced_curvature_bound_against_finite_differences():
    """The semiconcavity constant of the reduced form (the branch and bound's proof at n = 40: proven to 1e-6,
    436 solves) is above the curvature of J* measured by central differences of certified solves, and finite
    away from t0 (near t0 it is infinite until the interval is split)."""
    from twostage.timecostly.tf_bound import TfBounds

    pr = mechanical_problem(40, 6)
    s = TimeCostlySolver(pr)
    b = TfBounds(s)
    assert b.reduced
    for a in (3.8, 4.5):
        M = b.curvature_reduced(a, a + 0.01)
        assert np.isfinite(M)
        h = 1e-3
        J = [s.solve(a + 0.005 + k * h).objective for k in (-1, 0, 1)]
        assert all(s.solve(a + 0.005 + k * h).p4.strong_duality for k in (-1, 0, 1))
        assert (J[0] - 2 * J[1] + J[2]) / h ** 2 <= M
    assert not np.isfinite(b.curvature_reduced(3.05, 3.06))
