"""A reference state x_ref that is not an equilibrium (A x_ref != 0): the affine LQ of the outer stage (issue 22).

The independent reference is the direct collocation transcription of (P) of tests/test_timecostly_free_t0.py
(imported, not copied; nothing of the package's closed forms is used by it), here with ``t0`` fixed.  Two
problems of our own where ``A x_ref != 0``: a drag vehicle pulled towards a nonzero reference *velocity*
(off-centre areas: the general QC2QP path) and a 1-D double integrator with a position-and-velocity reference
(concentric areas: the (P4) path).  Asserted: the cost within 1e-6 relative and tf within 1e-4 of the
transcription's; the (EP2) certificate and the tf proof hold; the three (EP2) forms (P4 / general QC2QP /
reduced) give one objective at the optimum's tf; the CVODES simulation and the exact propagation, which
integrate ``|x - x_ref|_Q^2`` along the control actually applied (not the solver's boundary-term identity),
give the closed-form cost; the affine route with an equilibrium x_ref equals the translation route;
translating every position (x0, the areas, the position part of x_ref) by 50 or 1e4 changes nothing.
"""
from __future__ import annotations

import io

import numpy as np
import pytest

from test_timecostly_free_t0 import problem_1d, problem_drag, transcription
from twostage.config.time_costly import build_time_costly
from twostage.timecostly import solve_time_costly
from twostage.linear.affine import steady_state
from twostage.timecostly.reference import translated
from twostage.timecostly.simulation import propagate, simulate
from twostage.timecostly.solver import TimeCostlySolver


def drag_velocity(shift=(0.0, 0.0)) -> dict:
    """The drag vehicle (x' = v, v' = -0.5 v + u) pulled towards x_ref with the velocity (0.5, -0.3): A x_ref != 0."""
    cfg = problem_drag()
    cfg.pop("solver")
    s = np.asarray(shift, dtype=float)
    cfg.update(t0=2.0, x0=[8 + s[0], -3 + s[1], 0, 2])
    cfg["weights"]["x_ref"] = [2 + s[0], 1 + s[1], 0.5, -0.3]
    for key in ("area", "target"):
        cfg["areas"][key]["center"] = (np.asarray(cfg["areas"][key]["center"]) + s).tolist()
    return cfg


def integrator_velocity() -> dict:
    """The 1-D double integrator pulled towards position 2 at velocity 0.5 (A x_ref = (0.5, 0) != 0)."""
    cfg = problem_1d()
    cfg.pop("solver")
    cfg["t0"] = 2.0
    cfg["weights"]["x_ref"] = [2, 0.5]
    return cfg


CASES = {"drag_velocity": (drag_velocity, "qc2qp"), "integrator_velocity": (integrator_velocity, "p4")}


@pytest.fixture(scope="module", params=list(CASES))
def solved(request):
    make, path = CASES[request.param]
    pr, opts = build_time_costly(make())
    res = solve_time_costly(pr, **opts)
    starts = [(pr.t0, s) for s in (0.25 * pr.T, 0.75 * pr.T)] + [(pr.t0, res.tf - pr.t0)]
    return request.param, path, pr, res, transcription(pr, starts)


def test_affine_x_ref_matches_the_direct_transcription(solved):
    name, path, pr, res, ref = solved
    assert np.linalg.norm(pr.system.A @ pr.x_ref) > 0.1                     # really not an equilibrium
    assert abs(res.cost_total - ref["cost"]) <= 1e-6 * abs(ref["cost"]), (name, res.cost_total, ref)
    assert abs(res.tf - ref["tf"]) <= 1e-4, (name, res.tf, ref)
    # (EP2) certified on its own path, tf proven global, the simulation's checks pass
    assert res.solution.path == path and res.strong_duality and res.tf_certificate["proven"]
    assert res.checks()["ok"] and res.checks()["cost_rel_error"] <= 1e-8
    d = res.to_dict()
    assert d["problem_data"]["x_ref"] == list(pr.x_ref) and d["problem_data"]["x_ref_form"] == "affine"
    out = io.StringIO()
    res._summarize(d, out)
    assert "A x_ref != 0: solved as an affine LQ about the cheapest steady state" in out.getvalue()


def test_every_ep2_form_and_both_simulations_agree(solved):
    """At the optimum's tf: the full (P4)/QC2QP and the reduced form give one objective, each certified; the CVODES
    closed loop and the exact propagation integrate the documented cost along the applied control."""
    name, _, pr, res, _ = solved
    sols = {form: TimeCostlySolver(pr, ep2_form=form).solve(res.tf) for form in ("auto", "qc2qp", "reduced")}
    for form, s in sols.items():
        assert s.p4.strong_duality, (name, form)
        assert s.objective == pytest.approx(res.solution.objective, rel=1e-9), (name, form)
        np.testing.assert_allclose(s.r0, res.solution.r0, atol=1e-6)
        for tr in (simulate(pr, s), propagate(pr, s)):
            assert tr.cost_outer + tr.cost_inner == pytest.approx(s.cost, rel=1e-8), (name, form, tr.method)
            assert tr.switch_error <= 1e-8 and tr.terminal_error <= 1e-8


def test_the_steady_state_and_the_equilibrium_limit():
    """The KKT point of min |u_s|_R^2 + |x_s - x_ref|_Q^2 s.t. A x_s + B u_s = 0; for A x_ref = 0 the affine route
    (forced through TimeCostlySolver) and the translation route give one (EP2) objective."""
    pr, _ = build_time_costly(drag_velocity())
    A, B, Q, R = pr.system.A, pr.system.B, pr.Q, pr.R
    st = steady_state(A, B, Q, R, pr.x_ref)
    np.testing.assert_allclose(A @ st.x + B @ st.u, 0, atol=1e-12)
    np.testing.assert_allclose(R @ st.u + B.T @ st.mu, 0, atol=1e-12)
    np.testing.assert_allclose(Q @ (st.x - pr.x_ref) + A.T @ st.mu, 0, atol=1e-12)
    # no cheaper steady state: random points of the steady states {A x + B u = 0} (a null-space basis) near it
    from scipy.linalg import null_space
    n = A.shape[0]
    Nb = null_space(np.hstack([A, B]))
    rng = np.random.default_rng(0)
    for _ in range(400):
        z = np.concatenate([st.x, st.u]) + Nb @ rng.normal(scale=rng.choice([1e-3, 1e-1, 1.0]), size=Nb.shape[1])
        x, u = z[:n], z[n:]
        c = 0.5 * (u @ R @ u + (x - pr.x_ref) @ Q @ (x - pr.x_ref))
        assert c >= st.cost_rate - 1e-12
    cfg = drag_velocity()
    cfg["weights"]["x_ref"] = [2, 1, 0, 0]                           # an equilibrium
    eq, _ = build_time_costly(cfg)
    affine = TimeCostlySolver(eq)
    assert affine.affine is not None
    plain = TimeCostlySolver(translated(eq))
    for tf in (2.3, 2.8, 3.6):
        assert affine.solve(tf).objective == pytest.approx(plain.solve(tf).objective, rel=1e-10)


@pytest.mark.parametrize("shift", [(50.0, -50.0), (1e4, 1e4)])
def test_translating_every_position_keeps_the_affine_answer(solved, shift):
    name, _, pr, res, _ = solved
    if name != "drag_velocity":
        pytest.skip("the drag vehicle only")
    moved, opts = build_time_costly(drag_velocity(shift))
    got = solve_time_costly(moved, **opts)
    s = np.array([shift[0], shift[1], 0, 0])
    assert got.tf == pytest.approx(res.tf, rel=1e-9)
    assert got.cost_total == pytest.approx(res.cost_total, rel=1e-9)
    np.testing.assert_allclose(got.solution.r0 - s, res.solution.r0, atol=1e-8)
    assert got.checks()["ok"] and got.tf_certificate["proven"]
    assert got.to_dict()["problem_data"]["x_ref"] == drag_velocity(shift)["weights"]["x_ref"]


def test_x_ref_zero_is_the_thesis_problem():
    cfg = drag_velocity()
    cfg["weights"]["x_ref"] = [0, 0, 0, 0]
    pr, _ = build_time_costly(cfg)
    assert pr.x_ref is None and "x_ref" not in pr.to_dict() and TimeCostlySolver(pr).affine is None
