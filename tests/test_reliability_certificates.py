"""Certificates are checked, not trusted (issue "Reliability", part 5).

Every (P4) certificate reported by :func:`twostage.qc2qp.solve_p4` - the fast dual-Newton path, the
convex branch (P4-1) and the SDP branch (P4-2) - is re-verified by
:func:`twostage.qc2qp.verify_p4_certificate` from the point and the multipliers alone (primal and dual
feasibility, complementary slackness, the gap to the exact dual function, tolerances
:data:`twostage.qc2qp.P4_CHECK_TOLERANCES`).  Perturbed solver output is rejected, and what
``result.json`` and the summaries report as ``strong_duality`` is the re-verified value (time-costly
certificate and scan, denied-area (EP5) plan).  The QC2QP re-verification itself is tested in
``test_qc2qp.py::test_perturbed_solver_output_is_rejected``.
"""
from __future__ import annotations

import copy
import dataclasses
import json

import numpy as np
import pytest

import reliability_cases as rc
import twostage.qc2qp.p4 as qmod  # solve_p4 looks its helpers (and solve_qc2qp) up there
from test_qc2qp import brute_p4_p1, p4_matrices, random_p4
from twostage.qc2qp import P4_CHECK_TOLERANCES, solve_p4, verify_p4_certificate

#: (seed, qscale, d1, d2) of p = 1 instances: P4-1 with the target inactive / both active, P4-2 likewise.
P41_FREE, P41_BOTH, P42_FREE, P42_BOTH = (0, 3.0, 1.0, 1.5), (3, 4.0, 0.5, 1.0), (2, 0.5, 2.0, 0.5), (6, 2.0, 1.0, 0.7)


def instance(spec):
    seed, qscale, d1, d2 = spec
    G1, G2 = p4_matrices(1)
    M, q = random_p4(1, seed, qscale)
    return M, q, G1, G2, d1, d2


def test_tolerances_are_stated():
    assert P4_CHECK_TOLERANCES == {"feasibility": 1e-8, "gap": 1e-6, "gap_below": 1e-9, "complementarity": 1e-6}


@pytest.mark.parametrize("spec", [P41_FREE, P41_BOTH, P42_FREE, P42_BOTH])
def test_every_reported_certificate_carries_its_verification(spec):
    """Every certificate re-verifies from its point and multipliers alone, and what it claims is true: the
    value is the exact global minimum (the p = 1 enumeration of test_qc2qp) and the proven bound lies below it."""
    data = instance(spec)
    best = brute_p4_p1(*data[:2], data[4], data[5])
    scale = max(1.0, abs(best))
    for fast in (True, False):
        res = solve_p4(*data, fast=fast)
        assert res.strong_duality and res.verification["certified"] and res.verification["bound_proven"]
        ver = verify_p4_certificate(*data, res.y, [res.verification["multipliers"]])
        assert ver["certified"]
        assert res.value == pytest.approx(best, abs=1e-7 * scale)  # independent: enumeration
        assert ver["dual_bound"] <= best + 1e-9 * scale  # a true lower bound
        assert 0.0 <= res.gap + 1e-12 * scale <= 1e-6 * scale
        json.dumps(res.to_dict(), allow_nan=False)


def test_perturbed_point_or_multipliers_fail_the_check():
    data = instance(P42_BOTH)
    res = solve_p4(*data)
    mu = np.array(res.dual_multipliers)
    assert verify_p4_certificate(*data, res.y, [mu])["certified"]
    bad_y = verify_p4_certificate(*data, res.y * (1 + 1e-6), [mu])
    assert not bad_y["certified"] and not bad_y["primal_feasible"]
    bad_mu = verify_p4_certificate(*data, res.y, [mu * 1.5])
    assert not bad_mu["certified"] and not bad_mu["gap_ok"] and bad_mu["gap"] > 1e-3
    neg = verify_p4_certificate(*data, res.y, [(mu[0], -0.1)])
    assert not neg["certified"] and not neg["dual_feasible"]
    nan = verify_p4_certificate(*data, np.full_like(res.y, np.nan), [mu])
    assert not nan["certified"]


def test_complementary_slackness_is_checked():
    data = instance(P42_FREE)                  # the target constraint is inactive: mu2 must be 0
    res = solve_p4(*data)
    assert res.constraint_residuals[1] < -0.1
    mu1, _ = res.dual_multipliers
    ver = verify_p4_certificate(*data, res.y, [(mu1, 0.5)])
    assert not ver["complementary"] and not ver["certified"]


def test_fast_path_with_wrong_multipliers_is_not_reported(monkeypatch):
    """The dual-Newton path returns its point with multipliers and a claimed dual value; with wrong
    multipliers (the claimed value kept) its own check passes, the re-verification does not, and
    Algorithm 1 answers instead."""
    data = instance(P42_BOTH)
    good = solve_p4(*data)
    assert good.method == "dual_newton"
    orig = qmod._dual_newton_p4

    def wrong(*a, **k):
        y, mu, g = orig(*a, **k)
        return y, mu * 1.5, g

    monkeypatch.setattr(qmod, "_dual_newton_p4", wrong)
    res = solve_p4(*data)
    assert res.method != "dual_newton"
    assert res.strong_duality and res.verification["certified"]      # certified by Algorithm 1, checked
    assert res.value == pytest.approx(good.value, rel=1e-9, abs=1e-9)


def test_sdp_branch_with_a_perturbed_point_is_rejected(monkeypatch):
    data = instance(P42_BOTH)
    orig = qmod.solve_qc2qp

    def perturbed(*a, **k):
        r = orig(*a, **k)
        return dataclasses.replace(r, x=r.x * (1 + 1e-7), strong_duality=True)  # on_sphere at 1e-6 passes

    monkeypatch.setattr(qmod, "solve_qc2qp", perturbed)
    res = solve_p4(*data, fast=False)
    assert res.branch == "P4-2" and not res.strong_duality
    assert "certificate rejected on re-check (primal_feasible" in res.message


def test_sdp_branch_with_wrong_multipliers_is_rejected(monkeypatch):
    data = instance(P42_BOTH)
    orig = qmod.solve_qc2qp

    def wrong(*a, **k):
        r = orig(*a, **k)
        y1, y2 = r.multipliers
        return dataclasses.replace(r, multipliers=(2 * y1 + 0.5, 2 * y2 + 0.5), strong_duality=True)

    monkeypatch.setattr(qmod, "solve_qc2qp", wrong)
    res = solve_p4(*data, fast=False)
    assert not res.strong_duality and "gap_ok" in res.message and res.gap > 1e-3


def test_convex_branch_with_a_claimed_bound_is_rejected(monkeypatch):
    """(P4-1): wrong multipliers and a dual value 'claimed' far above the primal value pass the old
    one-sided gap test; the exact dual function at those multipliers does not."""
    data = instance(P41_BOTH)
    orig = qmod._p41_polish

    def wrong(*a, **k):
        out = orig(*a, **k)
        if out is None:
            return None
        y, (l1, l2) = out
        return y, (3 * l1 + 1.0, l2)

    monkeypatch.setattr(qmod, "_p41_polish", wrong)
    monkeypatch.setattr(qmod, "_p41_dual", lambda *a, **k: (1e300, None))
    res = solve_p4(*data, fast=False)
    assert res.branch == "P4-1" and not res.strong_duality
    assert "certificate rejected on re-check" in res.message


# ----------------------------------------------------------------------------- what the CLI reports
def _never_certified(monkeypatch):
    orig = qmod.verify_p4_certificate

    def reject(*a, **k):
        return dict(orig(*a, **k), certified=False, gap_ok=False)

    monkeypatch.setattr(qmod, "verify_p4_certificate", reject)


def _solve(tmp_path, cfg):
    path = tmp_path / "cfg.yaml"
    path.write_text(rc.dump_yaml(cfg), encoding="utf-8")
    code, out, err = rc.run_cli(["solve", str(path), "--out", str(tmp_path / "o"), "--no-plots"])
    assert code == 0, err
    return json.loads((tmp_path / "o" / "result.json").read_text()), out


def test_time_costly_reports_the_verified_certificate(tmp_path, monkeypatch):
    res, out = _solve(tmp_path, rc.TC_BASE)
    assert res["certificate"]["strong_duality"] and res["certificate"]["details"]["verification"]["certified"]
    assert "strong duality: yes" in out
    _never_certified(monkeypatch)
    # an uncertified full (P4) is retried in the reduced (EP2) form, whose certificate has its own verifier
    (tmp_path / "retry").mkdir()                   # (no branch and bound: every point is a reduced retry)
    res, out = _solve(tmp_path / "retry", dict(rc.TC_BASE, solver=dict(rc.TC_BASE["solver"], tf_budget=0)))
    assert res["certificate"]["path"].startswith("reduced")
    assert res["certificate"]["strong_duality"] == res["certificate"]["details"]["verification"]["certified"]
    # without the retry, the verifier's rejection is what the result reports (a small branch-and-bound budget:
    # every point it adds is uncertified like the scan's, the default budget only repeats that to 346 points;
    # 60 is above the budget below which it is not started here, estimate ~4.7e3 solves / 100)
    from twostage.timecostly.solver import TimeCostlySolver

    monkeypatch.setattr(TimeCostlySolver, "_retry_reduced", lambda self, tf: None)
    res, out = _solve(tmp_path, dict(rc.TC_BASE, solver=dict(rc.TC_BASE["solver"], tf_budget=60)))
    assert res["tf_certificate"]["evaluations"] > 0              # the branch and bound ran on uncertified points
    assert res["certificate"]["strong_duality"] is False
    assert res["scan_certificates"]["certified"] == 0
    assert "strong duality: NO" in out and "WARNING: strong duality was not certified" in out


def test_denied_area_plan_reports_the_verified_certificate(tmp_path, monkeypatch):
    cfg = copy.deepcopy(rc.DA_BASE)
    cfg["controller"] = {"type": "nominal", "Ns_max": 8, "inner_steps": 5}
    res, out = _solve(tmp_path, cfg)
    cert = res["plan"]["certificate"]
    assert cert["strong_duality"] and cert["verification"]["certified"]
    assert "strong duality: yes" in out
    _never_certified(monkeypatch)
    res, out = _solve(tmp_path, cfg)
    assert res["plan"]["certificate"]["strong_duality"] is False and "strong duality: NO" in out
