"""Numerical edge cases (issue "Reliability", part 2) not already in test_edge_cases_timecostly.py:
each behaviour is asserted (the "Reliability" page of the documentation, docs/reliability.md, lists them).

time_costly: T below the resolution of t0, a very long inner horizon, t0 -> 0, overflowing weights.
denied_area: W not containing the origin, W too large for the target ((P7) infeasible: by how much),
x0 on the boundary, d2 close to d1, an unstable model that overflows the recursions.
"""
from __future__ import annotations

import copy
import json
import re

import pytest

import reliability_cases as rc


def solve(tmp_path, base, changes: dict):
    cfg = copy.deepcopy(base)
    for path, value in changes.items():
        cfg = rc.set_path(cfg, path, value)
    p = tmp_path / "cfg.yaml"
    p.write_text(rc.dump_yaml(cfg), encoding="utf-8")
    out = tmp_path / "out"
    code, stdout, err = rc.run_cli(["solve", str(p), "--out", str(out), "--no-plots"])
    assert "Traceback" not in err
    res = json.loads((out / "result.json").read_text()) if code == 0 else None
    return code, (rc.one_line(err) if code else ""), res


# ----------------------------------------------------------------------------- time_costly
def test_T_below_the_resolution_of_t0_is_a_config_error(tmp_path):
    code, line, _ = solve(tmp_path, rc.TC_BASE, {("T",): 1e-300})
    assert code == 2 and line.startswith("twostage: error: T: too small for t0 = 3: t0 + T / scan_points rounds to t0")


@pytest.mark.parametrize("T", [50.0, 1e4])
def test_very_long_inner_horizon_still_certified(tmp_path, T):
    code, _, res = solve(tmp_path, rc.TC_BASE, {("T",): T})
    assert code == 0
    assert res["certificate"]["strong_duality"] and res["checks"]["ok"]
    assert res["tf"] == pytest.approx(3.42013, abs=1e-4)        # the thesis optimum lies early in (t0, t0 + T]


def test_t0_to_zero_is_a_clear_solver_error(tmp_path):
    code, line, _ = solve(tmp_path, rc.TC_BASE, {("t0",): 1e-30})
    assert code == 3 and line.startswith("twostage: solver error: outer stage over [0, t0 = 1e-30]:")


@pytest.mark.parametrize("key, value", [(("weights", "Q"), 1e30), (("weights", "R"), 1e30), (("x0", 2), 1e30)])
def test_overflowing_magnitudes_are_solver_errors_not_answers(tmp_path, key, value):
    # without the branch and bound over tf (R = 1e30 fails at the check of the answer after the search: the
    # default budget only adds 300 (EP2) solves before the same error)
    code, line, _ = solve(tmp_path, rc.TC_BASE, {key: value, ("solver", "tf_budget"): 0})
    assert code == 3 and line.startswith("twostage: solver error: ")


@pytest.mark.parametrize("key, value, fragment", [
    (("areas", "d1"), 1e300, "areas.d1: too large (d1^2 overflows)"),
    (("x0", 0), 1e300, "x0: too large (|x0_p|^2_D_p overflows)"),
    (("t0",), 10 ** 400, "t0: must be finite, got an integer with 401 digits"),
    (("solver", "scan_points"), 10 ** 9, "solver.scan_points: must be at most 100000"),
])
def test_huge_values_name_the_key(tmp_path, key, value, fragment):
    code, line, _ = solve(tmp_path, rc.TC_BASE, {key: value})
    assert code == 2 and line.startswith(f"twostage: error: {fragment}"), line


# ----------------------------------------------------------------------------- denied_area
def test_W_not_containing_the_origin_says_by_how_much(tmp_path):
    G = [[1, 0, 0, 0], [-1, 0, 0, 0], [0, 1, 0, 0], [0, -1, 0, 0], [0, 0, 1, 0], [0, 0, -1, 0], [0, 0, 0, 1],
         [0, 0, 0, -1]]
    g = [0.1, -0.05, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]          # w1 in [0.05, 0.1]: 0 is 0.05 outside
    code, line, _ = solve(tmp_path, rc.DA_BASE, {("perturbation",): {"G": G, "g": g}})
    assert code == 2
    assert line.startswith("twostage: error: perturbation: must contain the origin (assumption after (5.7)); "
                           "the origin lies 0.05 outside W (beyond facet")


def test_W_too_large_for_the_target_says_by_how_much(tmp_path):
    code, line, _ = solve(tmp_path, rc.DA_BASE, {("perturbation", "box"): 0.5})
    assert code == 2
    m = re.search(r"needs radius ([0-9.]+) > d2 = 2, too large by ([0-9.]+) = ([0-9.]+)% of d2\); \(P7\) is infeasible",
                  line)
    assert m and line.startswith("twostage: error: perturbation: the predicted set of terminal states (5.14)")
    need, by, pct = map(float, m.groups())
    assert by == pytest.approx(need - 2, abs=0.01) and pct == pytest.approx(100 * by / 2, rel=0.01)


def test_x0_on_the_boundary_is_rejected(tmp_path):
    code, line, _ = solve(tmp_path, rc.DA_BASE, {("x0",): [4.0, 0.0, -1.0, 0.0]})
    assert code == 2 and line == "twostage: error: x0: must lie outside the denied area (|x0_p|_D_p > d1)"


def test_d2_close_to_d1(tmp_path):
    code, _, res = solve(tmp_path, rc.DA_BASE, {("areas", "d2"): 4 - 1e-9})
    assert code == 0 and res["summary"]["success_rate"] == 1.0
    assert res["trials"][0]["terminal_norm"] <= 4 - 1e-9


def test_unstable_model_overflowing_the_recursions_names_dynamics(tmp_path):
    # A[0, 0] != 0 leaves the kinematic form, so the position is stated (else that is the first error)
    code, line, _ = solve(tmp_path, rc.DA_BASE, {("dynamics", "A", 0, 0): 922.0, ("position",): [0, 1]})
    assert code == 2 and line.startswith("twostage: error: dynamics: the discrete LQ recursions (5.4) fail "
                                         "numerically over Ns_max = 8 steps")
