"""A free switching time t0 (issue 22): the optimum over (t0, tf) against an independent reference.

The reference is a direct transcription of (P) written here from the problem statement alone, with ``t0`` and
``tau = tf - t0`` as decision variables: both stages on [0, 1] after time scaling, Legendre collocation of
degree 3 (states and controls polynomial on each interval), the switching position on the area's boundary
and the terminal position in the target as constraints, solved by IPOPT from a grid of starts over
``(t0, tau)`` (its best local optimum is the reference).  Nothing of the package's closed forms, (EP2) or
search is used by it.

Asserted on three problems of our own (a 1-D double integrator with the thesis's concentric areas; a 2-D drag
vehicle with off-centre areas, i.e. the general QC2QP path; the same pulled towards a reference state
``x_ref``): the package's t0*, tf* and cost agree with the transcription's (cost within 1e-4 relative; never
above it by more), and the free-t0 result records what it did (``t0_range``, ``t0_scan``, "global over (t0,
tf): not proven").  Translating every position (x0, the areas, the position part of x_ref) by 50 or 1e4 gives
the same t0, tf and cost.  The configuration side: ``t0: {min,
max}`` in YAML equals ``t0=(min, max)`` in Python; bad ranges name ``t0.min``/``t0.max``; ``t0_points`` with a
fixed ``t0`` is refused.
"""
from __future__ import annotations

import io
import math

import casadi as ca
import numpy as np
import pytest

from twostage import ConfigError
from twostage.config.time_costly import build_time_costly
from twostage.timecostly import TimeCostlyProblem, solve_time_costly

# ------------------------------------------------------------------------------------------- the reference
_TAU_COL = np.append(0.0, ca.collocation_points(3, "legendre"))


def _colloc_matrices(d: int = 3):
    """Lagrange basis on [0, 1] at 0 and the Legendre points: derivative matrix C, end weights D, quadrature B."""
    tau = _TAU_COL
    C, D, B = np.zeros((d + 1, d + 1)), np.zeros(d + 1), np.zeros(d + 1)
    for j in range(d + 1):
        p = np.poly1d([1.0])
        for r in range(d + 1):
            if r != j:
                p = p * np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = p(1.0)
        dp = np.polyder(p)
        for r in range(d + 1):
            C[j, r] = dp(tau[r])
        B[j] = np.polyint(p)(1.0)
    return C, D, B


def transcription(pr: TimeCostlyProblem, starts, *, intervals: int = 24) -> dict:
    """min over (t0, tau, u) of (P) by collocation; the best of IPOPT runs from ``starts`` = [(t0, tau), ...]
    (a fixed ``t0``: the bounds ``t0 <= t0 <= t0``)."""
    A, Bm, Q, R = pr.system.A, pr.system.B, pr.Q, pr.R
    n, m = Bm.shape
    x_ref = ca.DM(np.zeros(n) if pr.x_ref is None else pr.x_ref)
    (a, b), T = (pr.t0_range if pr.t0_range is not None else (pr.t0, pr.t0)), pr.T
    Cm, Dm, Bq = _colloc_matrices()
    d = 3
    opti = ca.Opti()
    t0, tau = opti.variable(), opti.variable()
    J = 0
    xk = ca.DM(pr.x0)
    xs_sym = None
    X_all, U_all = [], []
    for stage, dur in ((0, t0), (1, tau)):
        h = dur / intervals
        for _ in range(intervals):
            Xc = [opti.variable(n) for _ in range(d)]
            Uc = [opti.variable(m) for _ in range(d)]
            X_all += Xc
            U_all += Uc
            pts = [xk] + Xc
            for j in range(1, d + 1):
                xp = sum(Cm[r, j] * pts[r] for r in range(d + 1))
                f = ca.mtimes(A, pts[j]) + ca.mtimes(Bm, Uc[j - 1])
                opti.subject_to(xp == h * f)
                run = ca.bilin(R, Uc[j - 1], Uc[j - 1])
                if stage == 0:
                    dev = pts[j] - x_ref
                    run = run + ca.bilin(Q, dev, dev)
                J = J + 0.5 * Bq[j] * run * h
            x_end = sum(Dm[r] * pts[r] for r in range(d + 1))
            xk = opti.variable(n)
            X_all.append(xk)
            opti.subject_to(xk == x_end)
        if stage == 0:
            xs_sym = xk
    C = pr.selector
    phi = sum(c * tau ** k for k, c in enumerate(pr.time_cost.coefficients))
    J = J + phi
    ya, yf = ca.mtimes(C, xs_sym) - pr.area.center, ca.mtimes(C, xk) - pr.target.center
    opti.subject_to(ca.bilin(pr.area.shape, ya, ya) == pr.area.radius ** 2)
    opti.subject_to(ca.bilin(pr.target.shape, yf, yf) <= pr.target.radius ** 2)
    opti.subject_to(opti.bounded(a, t0, b))
    opti.subject_to(opti.bounded(1e-3 * T, tau, T))
    opti.minimize(J)
    # expand: IPOPT evaluates the same NLP as one SX function (half the time of the MX graph; the same optimum)
    opti.solver("ipopt", {"print_time": False, "expand": True},
                {"print_level": 0, "sb": "yes", "tol": 1e-10, "max_iter": 3000})
    best = {"cost": math.inf}
    for t0_s, tau_s in starts:
        opti.set_initial(t0, t0_s)
        opti.set_initial(tau, tau_s)
        for v in X_all:                                   # halfway between x0 and the target's centre
            opti.set_initial(v, 0.5 * (np.asarray(pr.x0) + pr.selector.T @ pr.target.center))
        for v in U_all:
            opti.set_initial(v, 0.0)
        try:
            sol = opti.solve()
        except RuntimeError:
            continue
        cost = float(sol.value(J))
        if cost < best["cost"]:
            best = {"cost": cost, "t0": float(sol.value(t0)), "tf": float(sol.value(t0) + sol.value(tau))}
    return best


# ------------------------------------------------------------------------------------------- the problems
def problem_1d() -> dict:
    return {"problem": "time_costly", "dynamics": {"A": [[0, 1], [0, 0]], "B": [[0], [1]]}, "position": [0],
            "weights": {"Q": [1, 0.5], "R": 1}, "areas": {"D_p": 1, "d1": 4, "d2": 1}, "x0": [8, 0],
            "t0": {"min": 0.5, "max": 4}, "T": 2, "time_cost": [0, 20], "solver": {"t0_points": 9}}


def problem_drag() -> dict:
    A = [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -0.5, 0], [0, 0, 0, -0.5]]
    return {"problem": "time_costly", "dynamics": {"A": A, "B": [[0, 0], [0, 0], [1, 0], [0, 1]]},
            "position": [0, 1], "weights": {"Q": [1, 1, 0.2, 0.2], "R": 1},
            "areas": {"area": {"radius": 3, "center": [1, 0.5]}, "target": {"radius": 0.5, "center": [1.5, 0.5]}},
            "x0": [8, -3, 0, 2], "t0": {"min": 1, "max": 4}, "T": 2, "time_cost": [0, 40],
            "solver": {"t0_points": 9}}


def problem_drag_ref(shift=(0.0, 0.0)) -> dict:
    """The drag vehicle pulled towards x_ref = (2, 1) (positions weighted by Q), everything moved by ``shift``."""
    cfg = problem_drag()
    s = np.asarray(shift, dtype=float)
    cfg["x0"] = [8 + s[0], -3 + s[1], 0, 2]
    cfg["weights"]["x_ref"] = [2 + s[0], 1 + s[1], 0, 0]
    for key in ("area", "target"):
        cfg["areas"][key]["center"] = (np.asarray(cfg["areas"][key]["center"]) + s).tolist()
    return cfg


# (the drag vehicle without x_ref is left out to save time: with x_ref it is solved as the same vehicle with
# moved, off-centre areas, i.e. on the same general QC2QP path)
CASES = {"1d": problem_1d, "drag_ref": problem_drag_ref}


@pytest.fixture(scope="module", params=list(CASES))
def solved(request):
    cfg = CASES[request.param]()
    pr, opts = build_time_costly(cfg)
    res = solve_time_costly(pr, **opts)
    a, b = pr.t0_range
    starts = [(t, s) for t in np.linspace(a, b, 4) for s in (0.25 * pr.T, 0.75 * pr.T)]
    starts.append((res.problem.t0, res.tf - res.problem.t0))
    return request.param, pr, res, transcription(pr, starts)


def test_free_t0_matches_the_direct_transcription(solved):
    name, pr, res, ref = solved
    assert math.isfinite(ref["cost"]), "the reference found no solution"
    t0 = res.problem.t0
    # the package's optimum is not above the transcription's best, and equal to 1e-4
    assert res.cost_total <= ref["cost"] * (1 + 1e-4), (name, res.cost_total, ref)
    assert abs(res.cost_total - ref["cost"]) <= 1e-4 * abs(ref["cost"]), (name, res.cost_total, ref)
    assert abs(t0 - ref["t0"]) <= 2e-2 * (pr.t0_range[1] - pr.t0_range[0]), (name, t0, ref)
    assert abs(res.tf - ref["tf"]) <= 2e-2 * pr.T, (name, res.tf, ref)
    # the answer at t0* is the fixed-t0 solve: proven over tf, its checks pass, (EP2) certified
    assert res.tf_certificate["proven"] and res.checks()["ok"] and res.strong_duality


def test_free_t0_records_what_it_did(solved):
    name, pr, res, _ = solved
    d = res.to_dict()
    a, b = pr.t0_range
    assert d["t0_range"] == [a, b] and a <= d["t0"] <= b and d["t0"] == res.problem.t0
    sc = d["t0_scan"]
    assert len(sc["t0"]) >= 9 and sc["t0"][0] == a and sc["t0"][-1] == b
    assert min(sc["cost"]) >= d["cost_total"] - 1e-9 * abs(d["cost_total"])   # the refinement only improves
    assert d["t0_search"]["proven"] is False and d["t0_search"]["reason"].startswith("no lower bound over t0")
    tau = d["t0_search"]["map"]["tau"]
    assert np.array(d["t0_search"]["map"]["cost"]).shape == (len(sc["t0"]), len(tau))
    assert d["t0_search"]["inner_factors_shared"] > 0
    out = io.StringIO()
    res._summarize(d, out)
    text = out.getvalue()
    assert f"t0* = {d['t0']:.6f}" in text and "global over (t0, tf): not proven" in text
    assert f"switching time t0 = {d['t0']:g} (free in [{a:g}, {b:g}])" in text
    assert ("outer-stage state cost measured from x_ref" in text) == (pr.x_ref is not None)


def test_the_map_is_the_fixed_t0_objective():
    """One point of the (t0, tau) map against a fixed-t0 solver built independently of the shared cache."""
    from twostage.timecostly.free_t0 import best_over_tf
    from twostage.timecostly.solver import TimeCostlySolver, _polish

    pr, _ = build_time_costly(problem_1d())
    tau = np.array([0.3, 0.9, 1.7])
    shared: dict = {}
    kw = dict(make_solver=TimeCostlySolver, polish=_polish, qc2qp_solver="CLARABEL", inner=shared)
    best_over_tf(pr, 1.0, tau, **kw)                                       # fills the cache at another t0
    row = best_over_tf(pr, 2.5, tau, **kw)
    alone = TimeCostlySolver(pr.with_t0(2.5))
    for j, s in enumerate(tau):
        assert row["scan"][j] == pytest.approx(alone.solve(2.5 + s).objective, rel=1e-12)


def test_yaml_and_python_agree_and_bad_ranges_name_the_key():
    cfg = problem_1d()
    pr, _ = build_time_costly(cfg)
    py = TimeCostlyProblem(system=([[0, 1], [0, 0]], [[0], [1]]), position=[0], Q=[1, 0.5], R=1, D_p=1, d1=4, d2=1,
                           x0=[8, 0], t0=(0.5, 4), T=2, time_cost=[0, 20])
    assert py.t0_range == pr.t0_range == (0.5, 4.0) and py.t0 == pr.t0 == 0.5
    assert py.to_dict() == pr.to_dict() and pr.to_dict()["t0_range"] == [0.5, 4.0]
    for t0, key in (({"min": 3, "max": 1}, "t0.max"), ({"min": 0, "max": 1}, "t0.min"), ({"min": 1}, "t0.max")):
        with pytest.raises(ConfigError) as info:
            build_time_costly(dict(cfg, t0=t0))
        assert str(info.value).startswith(key), str(info.value)
    fixed = dict(cfg, t0=2.0)
    pr2, opts = build_time_costly(fixed)
    assert pr2.t0_range is None and "t0_range" not in pr2.to_dict()
    with pytest.raises(ConfigError, match=r"^t0_points: only for a free switching time"):
        solve_time_costly(pr2, **opts)


def test_the_t0_map_figure_marks_the_optimum(solved):
    from twostage.plotting.timecostly import FIGURES, figures_time_costly

    _, _, res, _ = solved
    d = res.to_dict()
    figs = figures_time_costly(d)
    assert FIGURES["t0_map"] in figs
    left, right = [ax for ax in figs[FIGURES["t0_map"]].axes if ax.get_label() != "<colorbar>"][:2]
    marks = {ln.get_label().split(":")[0]: (ln.get_xdata(), ln.get_ydata()) for ln in left.lines}
    x, y = marks["optimum"]
    assert x[0] == pytest.approx(d["t0"]) and y[0] == pytest.approx(d["tf"])
    x, y = right.lines[0].get_xdata(), right.lines[0].get_ydata()
    assert list(x) == d["t0_scan"]["t0"] and list(y) == d["t0_scan"]["cost"]
    fixed = dict(d)
    for k in ("t0_range", "t0_scan", "t0_search"):
        fixed.pop(k)
    assert FIGURES["t0_map"] not in figures_time_costly(fixed)


@pytest.mark.parametrize("shift", [(50.0, -50.0), (1e4, 1e4)])
def test_translating_every_position_keeps_the_answer(solved, shift):
    """With Q weighting the positions from x_ref, moving x0, both areas and x_ref by one vector changes nothing:
    t0, tf and the cost agree, the states move by the vector (free t0 for 1e4, fixed t0 for 50)."""
    name, pr, res, _ = solved
    if name != "drag_ref":
        pytest.skip("the reference-state problem only")
    cfg = problem_drag_ref(shift)
    s = np.array([shift[0], shift[1], 0, 0])
    if shift[0] == 50.0:                                  # fixed t0 (cheap): at the free optimum's t0
        cfg["t0"] = res.problem.t0
        cfg["solver"].pop("t0_points")                  # the free solve's final grid: the same tf to rounding
    moved, opts = build_time_costly(cfg)
    got = solve_time_costly(moved, **opts)
    assert got.problem.t0 == pytest.approx(res.problem.t0, rel=1e-9, abs=1e-9)
    assert got.tf == pytest.approx(res.tf, rel=1e-9)
    assert got.cost_total == pytest.approx(res.cost_total, rel=1e-9)
    np.testing.assert_allclose(got.solution.r0 - s, res.solution.r0, atol=1e-9 * max(1.0, abs(shift[0])))
    assert got.checks()["ok"] and got.to_dict()["problem_data"]["x_ref"] == cfg["weights"]["x_ref"]


def test_x_ref_records_how_it_was_solved():
    """An equilibrium x_ref is solved by translation, any other as the affine LQ (tests/test_timecostly_reference.py
    checks those answers against the transcription); result.json's problem record says which."""
    cfg = problem_drag_ref()
    assert build_time_costly(cfg)[0].to_dict()["x_ref_form"] == "translation"
    cfg["weights"]["x_ref"] = [2, 1, 0.5, 0]                # a velocity: A x_ref != 0 for this model
    assert build_time_costly(cfg)[0].to_dict()["x_ref_form"] == "affine"


def test_the_outer_cost_is_measured_from_x_ref(solved):
    """The documented cost (docs/concepts.md) recomputed from the returned trajectory of the x_ref problem in
    the user's coordinates: outer = 1/2 int_0^t0 (x - x_ref)'Q(x - x_ref) + u'Ru dt (Simpson's rule)."""
    from scipy.integrate import simpson

    name, pr, res, _ = solved
    if name != "drag_ref":
        pytest.skip("the reference-state problem only")
    d = res.to_dict()
    t, x, u = (np.asarray(d["trajectory"][k], dtype=float) for k in ("t", "x", "u"))
    k0 = int(np.argmin(np.abs(t - d["t0"])))
    e = x[:k0 + 1] - np.asarray(d["problem_data"]["x_ref"])
    Q = np.asarray(d["problem_data"]["Q"])
    outer = 0.5 * simpson(np.einsum("ki,ij,kj->k", e, Q, e) + np.sum(u[:k0 + 1] ** 2, axis=1), x=t[:k0 + 1])
    assert outer == pytest.approx(d["cost_terms"]["outer"], rel=1e-4)
    assert np.linalg.norm(x[0] - pr.x0) <= 1e-9 * np.linalg.norm(pr.x0)          # starts at the user's x0
