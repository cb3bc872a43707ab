"""Configuration layer: matrix parsing, the time_costly builder, examples, and every bad input.

Each bad input is checked twice: through the CLI (exit status 2, exactly one line on
stderr naming the key, no traceback) and through the API (ConfigError with the same
message).
"""
from __future__ import annotations

import copy
import os
import time

import numpy as np
import pytest
import yaml

from twostage import ConfigError
from twostage.cli.app import main
from twostage.config.loader import load_config
from twostage.config.registry import PROBLEMS, build
from twostage.config.time_costly import build_time_costly
from twostage.values import parse_matrix, parse_vector
from twostage.examples import example_description, example_path, list_examples


# ----------------------------------------------------------------------------- helpers
def thesis_cfg() -> dict:
    """The embedded thesis-ch4 example as a fresh dict."""
    return copy.deepcopy(load_config(example_path("thesis-ch4")))


def write_yaml(tmp_path, cfg, name="cfg.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(cfg, sort_keys=False) if not isinstance(cfg, str) else cfg, encoding="utf-8")
    return path


def cli_error(capsys, argv) -> str:
    """Run the CLI expecting a bad-input failure; return its single stderr line."""
    capsys.readouterr()
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 2, captured
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err and "Traceback" not in captured.out
    assert lines[0].startswith("twostage: error: ")
    return lines[0]


def api_error(source) -> str:
    with pytest.raises(ConfigError) as info:
        build(load_config(source))  # the API counterpart of 'twostage solve': dispatch on 'problem'
    msg = str(info.value)
    assert "\n" not in msg
    return msg


# ----------------------------------------------------------------------------- matrix parsing
@pytest.mark.parametrize(
    "value, shape, expected",
    [
        (2, (3, 3), 2 * np.eye(3)),
        (1.5, (2, 2), 1.5 * np.eye(2)),
        (0, (2, 2), np.zeros((2, 2))),
        ([1, 2], (2, 2), np.diag([1.0, 2.0])),
        ([1, 2, 3, 4], (4, 4), np.diag([1.0, 2, 3, 4])),
        ([[1, 2], [3, 4]], (2, 2), np.array([[1.0, 2], [3, 4]])),
        ([[1, 2, 3]], (1, 3), np.array([[1.0, 2, 3]])),
        ([[0], [1]], None, np.array([[0.0], [1.0]])),
        ([1, 2], None, np.diag([1.0, 2.0])),
        (np.array([[1.0, 0.5], [0.5, 2.0]]), (2, 2), np.array([[1.0, 0.5], [0.5, 2.0]])),
    ],
)
def test_parse_matrix_forms(value, shape, expected):
    M = parse_matrix(value, "weights.Q", shape)
    assert M.dtype == float
    np.testing.assert_array_equal(M, expected)


@pytest.mark.parametrize(
    "value, shape, fragment",
    [
        ("eye", (2, 2), "weights.Q: must be a number (multiple of I), a flat list (diagonal) or a list of rows"),
        (True, (2, 2), "weights.Q: must be a number"),
        (None, (2, 2), "weights.Q: must be a number"),
        ({"a": 1}, (2, 2), "got a mapping"),
        ([], (2, 2), "weights.Q: must not be empty"),
        ([1, "a"], (2, 2), "weights.Q[1]: must be a number, got a string ('a')"),
        ([[1, 0], [0, None]], (2, 2), "weights.Q[1][1]: must be a number"),
        ([[1, 0], [0, True]], (2, 2), "weights.Q[1][1]: must be a number, got a boolean"),
        ([[1, 0], [0]], (2, 2), "weights.Q: ragged rows"),
        ([[1, 0], 3], (2, 2), "weights.Q: mixes numbers and lists"),
        ([[1, 0], []], (2, 2), "weights.Q[1]: row must not be empty"),
        ([[1, float("nan")], [0, 1]], (2, 2), "weights.Q[0][1]: must be finite, got nan"),
        ([1, float("inf")], (2, 2), "weights.Q[1]: must be finite, got inf"),
        ([1, 2, 3], (2, 2), "weights.Q: diagonal has 3 entries, expected 2"),
        ([[1, 0, 0], [0, 1, 0]], (2, 2), "weights.Q: expected shape (2, 2), got (2, 3)"),
        ([[[1]]], (1, 1), "weights.Q[0][0]: must be a number, got a list"),
        (2, (4, 2), "a single number means a multiple of I"),
        ([1, 2], (4, 2), "a flat list means a diagonal matrix"),
        (2, None, "a single number needs a known size"),
    ],
)
def test_parse_matrix_rejects(value, shape, fragment):
    with pytest.raises(ConfigError) as info:
        parse_matrix(value, "weights.Q", shape)
    assert fragment in str(info.value)
    assert str(info.value).startswith("weights.Q")


def test_parse_vector():
    np.testing.assert_array_equal(parse_vector([8, -3, 0, 2.5], "x0", 4), [8, -3, 0, 2.5])
    np.testing.assert_array_equal(parse_vector([[8], [-3], [0], [2.5]], "x0", 4), [8, -3, 0, 2.5])   # a column
    np.testing.assert_array_equal(parse_vector(np.array([[8.0], [-3], [0], [2.5]]), "x0", 4), [8, -3, 0, 2.5])
    for bad, fragment in [(3, "x0: must be a list of numbers"), ([1, 2], "x0: expected 4 entries"),
                          ([1, "2", 3, 4], "x0[1]: must be a number"), ([], "x0: must not be empty"),
                          ([[1, 2, 3, 4]], "x0[0]: must be a number, got a list")]:
        with pytest.raises(ConfigError) as info:
            parse_vector(bad, "x0", 4)
        assert fragment in str(info.value)


# ----------------------------------------------------------------------------- example and builder
def test_examples_listed_with_description():
    assert "thesis-ch4" in list_examples()
    desc = example_description("thesis-ch4")
    assert "4.4" in desc and not desc.startswith("#")


def test_thesis_example_matches_section_4_4():
    problem, options = build_time_costly(example_path("thesis-ch4"))
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 2)), np.zeros((2, 2))]])
    np.testing.assert_array_equal(problem.system.A, A)
    np.testing.assert_array_equal(problem.system.B, np.vstack([np.zeros((2, 2)), np.eye(2)]))
    np.testing.assert_array_equal(problem.Q, np.eye(4))
    np.testing.assert_array_equal(problem.R, np.eye(2))
    np.testing.assert_array_equal(problem.D_p, np.eye(2))
    assert (problem.d1, problem.d2, problem.t0, problem.T) == (4.0, 1.0, 3.0, 2.0)
    np.testing.assert_array_equal(problem.x0, [8, -3, 0, 2])
    assert problem.time_cost.phi(0.5) == pytest.approx(100.0)
    assert options == {"tolerance": 1e-4, "scan_points": 200, "qc2qp_solver": "CLARABEL"}


def test_build_accepts_mapping_path_and_dispatches(tmp_path):
    cfg = thesis_cfg()
    cfg["dynamics"] = {"A": [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]],
                       "B": [[0, 0], [0, 0], [1, 0], [0, 1]]}
    cfg["weights"] = {"Q": [1, 1, 2, 2], "R": [[2, 0.5], [0.5, 1]]}
    cfg["areas"]["D_p"] = [[1, 0.2], [0.2, 2]]
    del cfg["solver"]
    p1, o1 = build_time_costly(cfg)
    p2, o2 = build_time_costly(write_yaml(tmp_path, cfg))
    name, p3, o3 = build(cfg)
    assert name == "time_costly" and set(PROBLEMS) >= {"time_costly"}
    assert o1 == o2 == o3 == {}
    for p in (p2, p3):
        np.testing.assert_array_equal(p.Q, p1.Q)
        np.testing.assert_array_equal(p.R, p1.R)
    np.testing.assert_array_equal(p1.Q, np.diag([1.0, 1, 2, 2]))
    np.testing.assert_array_equal(p1.D_p, [[1, 0.2], [0.2, 2]])
    d = p1.to_dict()
    assert d["D_p"] == [[1, 0.2], [0.2, 2]] and d["time_cost"] == [0.0, 200.0]


def test_yaml_1e_notation_is_a_number(tmp_path):
    text = example_path("thesis-ch4").read_text().replace("tolerance: 1.0e-4", "tolerance: 1e-4")
    assert "tolerance: 1e-4" in text
    _, options = build_time_costly(write_yaml(tmp_path, text))
    assert options["tolerance"] == 1e-4


def test_preset_3d_and_lowercase_solver():
    cfg = thesis_cfg()
    cfg["dynamics"] = {"preset": "double_integrator", "dim": 3}
    cfg["x0"] = [8, -3, 1, 0, 2, 0]
    cfg["solver"] = {"qc2qp": "scs"}
    problem, options = build_time_costly(cfg)
    assert (problem.system.n, problem.system.m, problem.Q.shape, problem.D_p.shape) == (6, 3, (6, 6), (3, 3))
    assert options == {"qc2qp_solver": "SCS"}


# ----------------------------------------------------------------------------- position and ellipsoids (issue 12)
#: a double integrator with first-order actuator lag: x = [px, py, vx, vy, ax, ay], a' = (u - a) / 0.5
LAG = {"A": [[0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1],
             [0, 0, 0, 0, -2, 0], [0, 0, 0, 0, 0, -2]],
       "B": [[0, 0], [0, 0], [0, 0], [0, 0], [2, 0], [0, 2]]}
#: the double integrator with the velocity first: x = [vx, vy, px, py]
VELOCITY_FIRST = {"A": [[0, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0]],
                  "B": [[1, 0], [0, 1], [0, 0], [0, 0]]}
AREA = {"shape": [[1, 0.2], [0.2, 0.8]], "radius": 4, "center": [0.5, 0.2]}
TARGET = {"shape": [[2, 0.3], [0.3, 1]], "radius": 1, "center": [0.9, -0.4]}


def _same_problem(got, want):
    """Two TimeCostlyProblems pose the same problem: every exported field, the ellipsoids, the selector."""
    assert got.to_dict() == want.to_dict()
    assert got.position == want.position and got.area == want.area and got.target == want.target
    np.testing.assert_array_equal(got.selector, want.selector)
    np.testing.assert_array_equal(got.D, want.D)
    np.testing.assert_array_equal(got.D_target, want.D_target)


def test_yaml_ellipsoids_and_position_build_the_api_problem(tmp_path):
    from twostage.linear.lti import double_integrator
    from twostage.sets import Ellipsoid
    from twostage.timecostly import TimeCostlyProblem

    cfg = thesis_cfg()
    cfg["position"] = [0, 1]
    cfg["areas"] = {"area": AREA, "target": TARGET}
    got, options = build_time_costly(write_yaml(tmp_path, cfg))
    want = TimeCostlyProblem(system=double_integrator(2), Q=np.eye(4), R=np.eye(2), position=[0, 1],
                             area=Ellipsoid(np.array(AREA["shape"]), 4.0, np.array(AREA["center"])),
                             target=dict(TARGET), x0=np.array([8.0, -3, 0, 2]), t0=3.0, T=2.0, time_cost=[0, 200])
    _same_problem(got, want)
    assert got.position == (0, 1) and got.D_p is None and got.d1 is None and not got.p4_structure
    assert got.area == Ellipsoid(AREA["shape"], 4, AREA["center"])
    assert options == {"tolerance": 1e-4, "scan_points": 200, "qc2qp_solver": "CLARABEL"}
    # shape and center omitted: the identity and the origin
    cfg["areas"] = {"area": {"radius": 4}, "target": {"radius": 1, "center": [0.5, 0]}}
    del cfg["position"]
    got, _ = build_time_costly(cfg)
    _same_problem(got, TimeCostlyProblem(system=double_integrator(2), Q=1, R=1, x0=[8, -3, 0, 2], t0=3, T=2,
                                         time_cost=[0, 200], area=Ellipsoid(np.eye(2), 4),
                                         target=Ellipsoid(np.eye(2), 1, [0.5, 0])))
    assert got.area.is_centered and not got.target.is_centered and got.position == (0, 1)


@pytest.mark.parametrize("dynamics, position, x0", [
    (LAG, [0, 1], [8, -3, 0, 2, 0, 0]),
    (VELOCITY_FIRST, [2, 3], [0, 2, 8, -3]),
])
def test_yaml_position_of_any_linear_vehicle_builds_the_api_problem(dynamics, position, x0):
    from twostage.timecostly import TimeCostlyProblem

    n = len(x0)
    cfg = thesis_cfg()
    cfg.update(dynamics=dynamics, position=position, x0=x0, weights={"Q": [1] * n, "R": [[1, 0], [0, 1]]})
    got, _ = build_time_costly(cfg)
    want = TimeCostlyProblem(system=(np.array(dynamics["A"], float), np.array(dynamics["B"], float)),
                             Q=np.eye(n), R=np.eye(2), D_p=np.eye(2), d1=4.0, d2=1.0, x0=np.array(x0, float),
                             t0=3.0, T=2.0, time_cost=[0, 200], position=tuple(position))
    _same_problem(got, want)
    C = np.zeros((2, n))
    C[[0, 1], position] = 1
    np.testing.assert_array_equal(got.selector, C)
    np.testing.assert_array_equal(got.D, C.T @ C)          # D = C^T D_p C (blkdiag(D_p, 0) for the thesis)
    # without position the model is not in the kinematic form: one line asking for it
    del cfg["position"]
    with pytest.raises(ConfigError, match=r"^position: missing: the model \(n = \d states\) is not in the kinematic "
                                          r"form .*give their indices in x, e.g. position: \[0, 1\]$"):
        build_time_costly(cfg)


def test_position_of_the_thesis_model_is_inferred_and_may_be_given():
    inferred, _ = build_time_costly(thesis_cfg())
    cfg = thesis_cfg()
    cfg["position"] = [0, 1]
    given, _ = build_time_costly(cfg)
    _same_problem(given, inferred)
    assert inferred.position == (0, 1) and inferred.to_dict()["position"] == [0, 1]
    # position [1, 0] reads y = (x[1], x[0]): with x0's two positions swapped, the same y0
    cfg["position"], cfg["x0"] = [1, 0], [-3, 8, 0, 2]
    swapped, _ = build_time_costly(cfg)
    assert swapped.position == (1, 0)
    np.testing.assert_array_equal(swapped.positions(swapped.x0), inferred.positions(inferred.x0))
    np.testing.assert_array_equal(swapped.selector, [[0, 1, 0, 0], [1, 0, 0, 0]])


# ----------------------------------------------------------------------------- bad inputs (CLI + API)
def _set(path, value):
    def mutate(cfg):
        *heads, last = path.split(".")
        node = cfg
        for h in heads:
            node = node[h]
        node[last] = value
    return mutate


def _del(path):
    def mutate(cfg):
        *heads, last = path.split(".")
        node = cfg
        for h in heads:
            node = node[h]
        del node[last]
    return mutate


def _unreachable(cfg):
    # the kinematic double integrator (positions inferred) with the second input missing
    cfg["dynamics"] = {"A": [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]],
                       "B": [[0, 0], [0, 0], [1, 0], [0, 0]]}


BAD_CONFIGS = [
    # (id, mutation, expected start of the message after "twostage: error: ")
    ("missing-top-key", _del("T"), "T: missing required key"),
    ("missing-problem", _del("problem"), "problem: missing required key"),
    ("missing-section-key", _del("weights.R"), "weights.R: missing required key"),
    ("missing-areas-key", _del("areas.d2"), "areas.d2: missing required key"),
    ("missing-dynamics-B", _set("dynamics", {"A": 0}), "dynamics.B: missing required key"),
    ("unknown-top-key", _set("horizon", 3), "horizon: unknown key"),
    ("unknown-section-key", _set("weights.S", 1), "weights.S: unknown key"),
    ("unknown-solver-key", _set("solver.tol", 1e-3), "solver.tol: unknown key"),
    ("unknown-dynamics-key", _set("dynamics.mass", 1), "dynamics.mass: unknown key"),
    ("unknown-problem", _set("problem", "time_costy"), "problem: unknown problem type 'time_costy'"),
    ("unknown-preset", _set("dynamics.preset", "unicycle"), "dynamics.preset: unknown preset 'unicycle'"),
    ("bad-dim", _set("dynamics.dim", 4), "dynamics.dim: must be 2 or 3"),
    ("section-not-mapping", _set("weights", 5), "weights: must be a mapping"),
    ("shape-Q", _set("weights.Q", [[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "weights.Q: expected shape (4, 4)"),
    ("shape-R-diagonal", _set("weights.R", [1, 1, 1]), "weights.R: diagonal has 3 entries, expected 2"),
    ("shape-D_p", _set("areas.D_p", [[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "areas.D_p: expected shape (2, 2)"),
    ("shape-x0", _set("x0", [8, -3, 0]), "x0: expected 4 entries"),
    ("shape-A", _set("dynamics", {"A": [[0, 1], [0, 0]], "B": [[0, 0], [0, 0], [1, 0], [0, 1]]}),
     "dynamics.A: expected shape (4, 4)"),
    ("B-flat", _set("dynamics", {"A": 0, "B": [0, 0, 1, 1]}), "dynamics.B: must be a list of rows"),
    ("A-odd-dimension", _set("dynamics", {"A": [1, 1, 1], "B": [[0], [0], [1]]}),
     "position: missing: the model (n = 3 states) is not in the kinematic form"),
    ("ragged-Q", _set("weights.Q", [[1, 0, 0, 0], [0, 1, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), "weights.Q: ragged rows"),
    ("R-not-PD", _set("weights.R", [[1, 0], [0, -1]]), "weights.R: must be positive definite (smallest eigenvalue -1)"),
    ("R-singular", _set("weights.R", [1, 0]), "weights.R: must be positive definite"),
    ("D_p-not-PD", _set("areas.D_p", [[1, 2], [2, 1]]), "areas.D_p: must be positive definite"),
    ("Q-not-PSD", _set("weights.Q", -1), "weights.Q: must be positive semidefinite"),
    ("Q-not-symmetric", _set("weights.Q", [[1, 1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
     "weights.Q: must be symmetric"),
    ("d2-equal-d1", _set("areas.d2", 4), "areas.d2: the target radius must be smaller than d1"),
    ("d2-above-d1", _set("areas.d2", 5.5), "areas.d2: the target radius must be smaller than d1"),
    ("d1-negative", _set("areas.d1", -4), "areas.d1: must be a positive finite number"),
    ("x0-inside", _set("x0", [1, 1, 0, 0]), "x0: must start outside the time-costly area"),
    ("x0-on-boundary", _set("x0", [4, 0, 0, 0]), "x0: must start outside the time-costly area"),
    ("unreachable", _unreachable, "dynamics: (A, B) is not reachable"),
    ("phi-decreasing", _set("time_cost", [0, -200]), "time_cost: phi must be strictly increasing"),
    ("phi-constant", _set("time_cost", [5]), "time_cost: phi must be strictly increasing"),
    ("phi-decreasing-later", _set("time_cost", [0, 10, -10]), "time_cost: phi must be strictly increasing"),
    ("t0-negative", _set("t0", -3), "t0: must be a positive finite number"),
    ("T-zero", _set("T", 0), "T: must be a positive finite number"),
    ("string-entry-x0", _set("x0", [8, "a", 0, 2]), "x0[1]: must be a number, got a string ('a')"),
    ("string-matrix", _set("weights.Q", "identity"), "weights.Q: must be a number (multiple of I)"),
    ("string-scalar", _set("t0", "3"), "t0: must be a number, got a string ('3')"),
    ("bool-scalar", _set("areas.d1", True), "areas.d1: must be a number, got a boolean (true)"),
    ("null-scalar", _set("T", None), "T: must be a number, got nothing (null)"),
    ("nan-entry", _set("time_cost", [0, float("nan")]), "time_cost[1]: must be finite, got nan"),
    ("inf-entry", _set("weights.R", [[1, 0], [0, float("inf")]]), "weights.R[1][1]: must be finite, got inf"),
    ("bool-in-matrix", _set("areas.D_p", [[1, 0], [0, False]]), "areas.D_p[1][1]: must be a number, got a boolean"),
    ("time-cost-scalar", _set("time_cost", 200), "time_cost: must be a list of numbers"),
    ("qc2qp-unknown", _set("solver.qc2qp", "MOSEK"), "solver.qc2qp: unknown solver 'MOSEK'"),
    ("scan-points-small", _set("solver.scan_points", 1), "solver.scan_points: must be at least 2"),
    ("scan-points-float", _set("solver.scan_points", 20.5), "solver.scan_points: must be an integer"),
    ("tolerance-negative", _set("solver.tolerance", -1e-4), "solver.tolerance: must be positive"),
    # position (issue 12): duplicates, out of range, wrong length for a shape, wrong type, needed but missing
    ("position-duplicate", _set("position", [0, 0]), "position: index 0 appears more than once"),
    ("position-out-of-range", _set("position", [0, 4]), "position: index 4 (entry 1) is out of range for n = 4"),
    ("position-negative", _set("position", [-1, 0]), "position: index -1 (entry 0) is out of range for n = 4"),
    ("position-float", _set("position", [0, 1.5]), "position[1]: must be an integer, got 1.5"),
    ("position-string", _set("position", "xy"), "position: must be a list of state indices (e.g. [0, 1]), got a "
                                                "string ('xy')"),
    ("position-null", _set("position", None), "position: must be a list of state indices (e.g. [0, 1]), got nothing"),
    ("position-empty", _set("position", []), "position: must not be empty"),
    ("position-vs-D_p", lambda c: c.update(position=[0, 1], areas={"D_p": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "d1": 4,
                                                                    "d2": 1}),
     "position: has 2 indices but areas.D_p is 3x3; give one index per position coordinate"),
    ("position-vs-D_p-diagonal", lambda c: c.update(position=[0], areas={"D_p": [1, 2], "d1": 4, "d2": 1}),
     "position: has 1 index but areas.D_p is 2x2"),
    ("position-vs-shape", lambda c: c.update(position=[0, 1], areas={"area": {"shape": [1, 1, 1], "radius": 4},
                                                                      "target": dict(TARGET)}),
     "position: has 2 indices but areas.area.shape is 3x3"),
    ("position-vs-target-shape", lambda c: c.update(position=[0, 1, 2], areas={"area": {"radius": 4},
                                                                                "target": dict(TARGET)}),
     "position: has 3 indices but areas.target.shape is 2x2"),
    ("position-missing-lag", lambda c: c.update(dynamics=LAG, x0=[8, -3, 0, 2, 0, 0]),
     "position: missing: the model (n = 6 states) is not in the kinematic form"),
    # areas as ellipsoids (issue 12)
    ("areas-mixed", _set("areas", {"D_p": 1, "d1": 4, "d2": 1, "area": AREA}),
     "areas: give either D_p, d1, d2 (the concentric shorthand) or area and target, not both (got D_p, d1, d2, area)"),
    ("areas-empty", _set("areas", {}), "areas: give D_p, d1, d2 (the concentric shorthand) or area and target"),
    ("areas-target-missing", _set("areas", {"area": AREA}), "areas.target: missing required key"),
    ("area-radius-missing", _set("areas", {"area": {"shape": 1}, "target": TARGET}),
     "areas.area.radius: missing required key"),
    ("area-unknown-key", _set("areas", {"area": {"radius": 4, "centre": [0, 0]}, "target": TARGET}),
     "areas.area.centre: unknown key (allowed: radius, shape, center); did you mean 'center'?"),
    ("area-not-mapping", _set("areas", {"area": 4, "target": TARGET}), "areas.area: must be a mapping of keys"),
    ("area-radius-negative", _set("areas", {"area": {"radius": -4}, "target": TARGET}),
     "areas.area.radius: must be positive, got -4"),
    ("area-radius-overflow", _set("areas", {"area": {"radius": 1e200}, "target": TARGET}),
     "areas.area.radius: too large (radius^2 overflows)"),
    ("area-shape-not-PD", _set("areas", {"area": {"radius": 4, "shape": [[1, 2], [2, 1]]}, "target": TARGET}),
     "areas.area.shape: must be positive definite"),
    ("area-shape-not-symmetric", _set("areas", {"area": {"radius": 4, "shape": [[1, 0.5], [0, 1]]}, "target": TARGET}),
     "areas.area.shape: must be symmetric"),
    ("target-center-length", _set("areas", {"area": AREA, "target": {"radius": 1, "center": [0, 0, 0]}}),
     "areas.target.center: expected 2 entries (one per position coordinate, p = 2), got 3"),
    ("target-center-nan", _set("areas", {"area": AREA, "target": {"radius": 1, "center": [0, float("nan")]}}),
     "areas.target.center[1]: must be finite, got nan"),
    ("target-outside-area", _set("areas", {"area": {"radius": 4}, "target": {"radius": 1, "center": [3.5, 0]}}),
     "areas.target: must lie inside the area, but it reaches |y - area.center|_S = 1.125 area.radius at y = [4.5, 0] "
     "(12.5 % of the area's radius beyond its boundary"),
    ("x0-inside-ellipsoid", lambda c: c.update(x0=[0.5, 0.2, 0, 0], areas={"area": AREA, "target": TARGET}),
     "x0: must start outside the time-costly area (its position [0.5, 0.2] has |y - area.center|_S = 0 <= "
     "area.radius = 4)"),
]


@pytest.mark.parametrize("mutate, expected", [c[1:] for c in BAD_CONFIGS], ids=[c[0] for c in BAD_CONFIGS])
def test_bad_config(tmp_path, capsys, mutate, expected):
    cfg = thesis_cfg()
    mutate(cfg)
    path = write_yaml(tmp_path, cfg)
    line = cli_error(capsys, ["solve", str(path), "--out", str(tmp_path / "out"), "--no-plots"])
    assert line.startswith(f"twostage: error: {expected}"), line
    assert line == f"twostage: error: {api_error(path)}"
    assert api_error(cfg) == api_error(path)  # mapping and file give the same message
    assert not (tmp_path / "out" / "result.json").exists()


BAD_FILES = [
    # (id, file text, expected fragment after the file name)
    ("not-a-mapping-list", "- 1\n- 2\n", ": the top level must be a mapping of keys, got a list"),
    ("not-a-mapping-scalar", "42\n", ": the top level must be a mapping of keys, got the number 42"),
    ("empty", "# nothing here\n", ": the file is empty"),
    ("yaml-syntax", "problem: time_costly\nweights: {Q: [1, 2\n", ": invalid YAML: "),
    ("yaml-tab-indent", "problem: time_costly\nweights:\n\tQ: 1\n", ": invalid YAML: "),
    ("duplicate-key", "problem: time_costly\nT: 2\nT: 3\n", ": invalid YAML: duplicate key 'T' (first on line 2)"),
]


@pytest.mark.parametrize("text, fragment", [c[1:] for c in BAD_FILES], ids=[c[0] for c in BAD_FILES])
def test_bad_file(tmp_path, capsys, text, fragment):
    path = write_yaml(tmp_path, text)
    line = cli_error(capsys, ["solve", str(path), "--out", str(tmp_path / "out")])
    assert line.startswith(f"twostage: error: {path}{fragment}"), line
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert line == f"twostage: error: {info.value}"


def test_missing_file(tmp_path, capsys):
    path = tmp_path / "nope.yaml"
    line = cli_error(capsys, ["solve", str(path)])
    assert line == f"twostage: error: {path}: no such file"
    with pytest.raises(ConfigError, match="nope.yaml: no such file"):
        load_config(path)


def test_directory_instead_of_file(tmp_path, capsys):
    line = cli_error(capsys, ["solve", str(tmp_path)])
    assert line == f"twostage: error: {tmp_path}: is a directory, not a YAML file"
    with pytest.raises(ConfigError, match="is a directory"):
        load_config(tmp_path)


def test_undecodable_file(tmp_path, capsys):
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"problem: \xff\xfe\x00time_costly\n")
    line = cli_error(capsys, ["solve", str(path)])
    assert line.startswith(f"twostage: error: {path}: ")
    with pytest.raises(ConfigError, match="binary.yaml"):
        load_config(path)


def test_unknown_example(capsys):
    line = cli_error(capsys, ["solve", "--example", "thesis-ch9"])
    assert line.startswith("twostage: error: example: unknown example 'thesis-ch9' (available: ")
    assert "thesis-ch4" in line and "thesis-ch5" in line
    with pytest.raises(ConfigError) as info:
        example_path("thesis-ch9")
    assert line == f"twostage: error: {info.value}"
    assert cli_error(capsys, ["examples", "thesis-ch9"]) == line


def test_load_config_rejects_other_types():
    with pytest.raises(ConfigError, match="config: expected a file path or a mapping"):
        load_config(42)


def test_thesis_ch5_example_matches_section_5_5():
    from twostage.config.denied_area import build_denied_area
    from twostage.linear.lti import discretize_zoh

    assert "thesis-ch5" in list_examples() and "5.5" in example_description("thesis-ch5")
    problem, settings = build_denied_area(example_path("thesis-ch5"))
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    np.testing.assert_array_equal(problem.A, A)
    np.testing.assert_array_equal(problem.B, B)
    Ad, Bd = discretize_zoh(A, B, 0.1)
    np.testing.assert_allclose(problem.Ad, Ad, atol=1e-15)
    np.testing.assert_allclose(problem.Bd, Bd, atol=1e-15)
    assert (problem.Ts, problem.d1, problem.d2, problem.Ns_max, problem.inner_steps) == (0.1, 4.0, 2.0, 30, 5)
    np.testing.assert_array_equal(problem.x0, [10, 0, 2, -5])
    assert problem.W.is_box
    np.testing.assert_array_equal(problem.W.box_bounds[1], [0.1] * 4)
    assert settings["controller"] == {"type": "robust_mpc", "Ns_max": 30, "inner_steps": 5, "switch_rule": "planned"}
    sim = settings["simulation"]
    assert (sim["sampler"], sim["compare_nominal"], sim["compare_rules"], sim["trials"]) == ("both", True, True, 100)


def _zoh_double_integrator(Ts: float):
    """The exact ZOH (5.2) of the 2-D double integrator: Ad = [[I, Ts I], [0, I]], Bd = [[Ts^2/2 I], [Ts I]]."""
    I, Z = np.eye(2), np.zeros((2, 2))
    return np.block([[I, Ts * I], [Z, I]]), np.vstack([0.5 * Ts ** 2 * I, Ts * I])


@pytest.mark.parametrize("dynamics, weights", [("discrete", "continuous"), ("continuous", "discrete"),
                                               ("discrete", "discrete")])
def test_yaml_discrete_model_and_weights_build_the_api_problem(dynamics, weights):
    """dynamics: {Ad, Bd, Ts} (used as given) and weights: {Qd, Rd}: the problem of the API call with
    Ad, Bd / Qd, Rd; with the ZOH of the thesis model and Qd = Ts Q, Rd = Ts R, the continuous problem."""
    from twostage.config.denied_area import build_denied_area
    from twostage.denied import DeniedAreaProblem
    from twostage.sets import Polytope

    cfg = copy.deepcopy(load_config(example_path("thesis-ch5")))
    Ts = cfg["dynamics"]["Ts"]
    Ad, Bd = _zoh_double_integrator(Ts)
    kw = {}
    if dynamics == "discrete":
        cfg["dynamics"] = {"Ad": Ad.tolist(), "Bd": Bd.tolist(), "Ts": Ts}
        A = B = None
        kw.update(Ad=Ad, Bd=Bd)
    else:
        A, B = np.array(cfg["dynamics"]["A"], float), np.array(cfg["dynamics"]["B"], float)
    Q = R = None
    if weights == "discrete":
        cfg["weights"] = {"Qd": Ts, "Rd": [Ts, Ts]}
        kw.update(Qd=Ts * np.eye(4), Rd=Ts * np.eye(2))
    else:
        Q, R = np.eye(4), np.eye(2)
    got, settings = build_denied_area(cfg)
    want = DeniedAreaProblem(A=A, B=B, Ts=Ts, Q=Q, R=R, D_p=np.eye(2), d1=4.0, d2=2.0, x0=np.array([10.0, 0, 2, -5]),
                             W=Polytope.box(np.full(4, 0.1)), Ns_max=30, inner_steps=5, **kw)
    assert got.to_dict() == want.to_dict()
    continuous, _ = build_denied_area(example_path("thesis-ch5"))
    for name in ("Ad", "Bd", "QD", "RD"):
        np.testing.assert_allclose(getattr(got, name), getattr(continuous, name), rtol=0, atol=1e-15)
    assert got.horizons == continuous.horizons and got.c == continuous.c
    np.testing.assert_allclose(got.inner_vertices, continuous.inner_vertices, rtol=0, atol=1e-12)
    assert (got.A is None) == (dynamics == "discrete") and (got.Q is None) == (weights == "discrete")
    assert settings["simulation"]["switch_margin"] == cfg["simulation"].get("switch_margin")   # None: 0.375 d1


DENIED_BAD = [
    ("dynamics-mixed", {"dynamics": {"A": 0, "Ad": 1, "Bd": [[0, 0], [0, 0], [1, 0], [0, 1]], "Ts": 0.1}},
     "dynamics: give one form: A and B (continuous), Ad and Bd (discrete) or preset, not several (got A, Ad, Bd)"),
    ("dynamics-Bd-missing", {"dynamics": {"Ad": 1, "Ts": 0.1}}, "dynamics.Bd: missing required key"),
    ("dynamics-Ts-missing", {"dynamics": {"Ad": 1, "Bd": [[0, 0], [0, 0], [1, 0], [0, 1]]}},
     "dynamics.Ts: missing required key (sampling time)"),
    ("dynamics-Ad-shape", {"dynamics": {"Ad": [[1, 0], [0, 1]], "Bd": [[0, 0], [0, 0], [1, 0], [0, 1]], "Ts": 0.1}},
     "dynamics.Ad: expected shape (4, 4) (dynamics.Bd has 4 rows), got (2, 2)"),
    ("dynamics-Bd-flat", {"dynamics": {"Ad": 1, "Bd": [1, 1, 1, 1], "Ts": 0.1}}, "dynamics.Bd: must be a list of rows"),
    ("dynamics-n-2", {"dynamics": {"Ad": [[1, 0.1], [0, 1]], "Bd": [[0], [0.1]], "Ts": 0.1}},
     "dynamics.Ad: the state dimension must be 2p with p = 2 or 3 (n = 4 or 6), got n = 2"),
    ("dynamics-discrete-unreachable", {"dynamics": {"Ad": 1, "Bd": [[0, 0], [0, 0], [1, 0], [0, 0]], "Ts": 0.1}},
     "dynamics: the pair must be reachable"),
    ("weights-mixed", {"weights": {"Q": 1, "Rd": 1}},
     "weights: give either Q and R or the discrete Qd and Rd, not both (got Q, Rd)"),
    ("weights-Rd-missing", {"weights": {"Qd": 0.1}}, "weights.Rd: missing required key"),
    ("weights-empty", {"weights": {}}, "weights: give Q and R, or the discrete Qd and Rd"),
    ("weights-Qd-not-PSD", {"weights": {"Qd": -1, "Rd": 1}}, "weights.Qd: must be positive semidefinite"),
    ("weights-Rd-singular", {"weights": {"Qd": 1, "Rd": [1, 0]}}, "weights.Rd: must be positive definite"),
    ("weights-Qd-shape", {"weights": {"Qd": [1, 1, 1], "Rd": 1}}, "weights.Qd: diagonal has 3 entries, expected 4"),
    ("switch-margin-zero", {"simulation": {"switch_margin": 0}}, "simulation.switch_margin: must be positive, got 0"),
]


@pytest.mark.parametrize("edit, expected", [c[1:] for c in DENIED_BAD], ids=[c[0] for c in DENIED_BAD])
def test_bad_denied_area_config(tmp_path, capsys, edit, expected):
    cfg = copy.deepcopy(load_config(example_path("thesis-ch5")))
    cfg.update(edit)
    path = write_yaml(tmp_path, cfg)
    line = cli_error(capsys, ["solve", str(path), "--out", str(tmp_path / "out"), "--no-plots"])
    assert line.startswith(f"twostage: error: {expected}"), line
    assert line == f"twostage: error: {api_error(path)}" and api_error(cfg) == api_error(path)


# ----------------------------------------------------------------------------- hostile input
def _nested(depth: int, leaf=1):
    value = leaf
    for _ in range(depth - 1):
        value = [value]
    return value


def test_file_over_the_size_limit_is_refused_before_reading(tmp_path, capsys, monkeypatch):
    from twostage.defaults import CONFIG_MAX_BYTES

    path = tmp_path / "huge.yaml"
    with open(path, "wb") as fh:            # sparse: no time spent writing it
        fh.truncate(CONFIG_MAX_BYTES + 1)
    line = cli_error(capsys, ["solve", str(path), "--out", str(tmp_path / "out")])
    assert line == (f"twostage: error: {path}: the file has {CONFIG_MAX_BYTES + 1} bytes, more than the "
                    f"{CONFIG_MAX_BYTES} bytes (5 MiB) a configuration may have; refused without reading it")
    import pathlib

    def no_reading(self, *args, **kwargs):
        raise AssertionError("the file was opened")

    monkeypatch.setattr(pathlib.Path, "open", no_reading)
    monkeypatch.setattr(pathlib.Path, "read_text", no_reading)
    with pytest.raises(ConfigError, match="refused without reading it"):
        load_config(path)


def test_big_matrix_file_is_refused_quickly(tmp_path, capsys):
    """The issue's case: a 2000 x 2000 matrix (8 MB of YAML) took minutes and GBs before an error."""
    row = "[" + ", ".join(["0"] * 2000) + "]"
    path = tmp_path / "big.yaml"
    path.write_text("problem: time_costly\nweights:\n  Q: [" + ", ".join([row] * 2000) + "]\n")
    t0 = time.perf_counter()
    line = cli_error(capsys, ["solve", str(path), "--out", str(tmp_path / "out")])
    assert time.perf_counter() - t0 < 5
    assert line.startswith(f"twostage: error: {path}: the file has ") and "refused without reading it" in line


def test_file_at_the_size_limit_is_read(tmp_path):
    from twostage.defaults import CONFIG_MAX_BYTES

    head = "problem: time_costly\n"
    path = tmp_path / "limit.yaml"
    path.write_text(head + "#" * (CONFIG_MAX_BYTES - len(head) - 1) + "\n")
    assert path.stat().st_size == CONFIG_MAX_BYTES
    assert load_config(path) == {"problem": "time_costly"}


def test_reading_stops_at_the_limit(tmp_path, monkeypatch):
    """A file that grows while it is read (or a device without a size) is cut off at the limit."""
    from twostage.config import loader

    monkeypatch.setattr(loader, "CONFIG_MAX_BYTES", 100)
    path = tmp_path / "grows.yaml"
    path.write_text("problem: time_costly\n" + "#" * 200 + "\n")
    monkeypatch.setattr(type(path), "stat", lambda self: os.stat_result((0o100644, 0, 0, 1, 0, 0, 10, 0, 0, 0)))
    with pytest.raises(ConfigError, match=r"grows.yaml: the file is larger than the 100 bytes .*; refused$"):
        load_config(path)


@pytest.mark.parametrize("depth", [13, 100, 5000, 100_000])
def test_deep_nesting_in_a_file_is_one_line(tmp_path, capsys, depth):
    path = write_yaml(tmp_path, "problem: time_costly\nx0: " + "[" * depth + "]" * depth + "\n")
    line = cli_error(capsys, ["solve", str(path), "--out", str(tmp_path / "out")])
    assert line.startswith(f"twostage: error: {path}: invalid YAML: "), line
    assert "nested deeper than 12 levels of mappings and lists" in line or "maximum nesting depth" in line
    assert "RecursionError" not in line and "internal error" not in line


def test_nesting_at_the_limit_is_accepted(tmp_path):
    path = write_yaml(tmp_path, "a: " + "[" * 11 + "]" * 11 + "\n")
    assert load_config(path) == {"a": _nested(11, [])}
    path = write_yaml(tmp_path, "a: " + "[" * 12 + "]" * 12 + "\n")
    with pytest.raises(ConfigError, match=r"a(\[0\]){10}: nested deeper than 12 levels .*\(line 1, column 15\)$"):
        load_config(path)


def test_deep_nesting_in_a_mapping_is_one_line():
    deep: dict = {}
    node = deep
    for _ in range(5000):
        node["a"] = {}
        node = node["a"]
    for cfg in (dict(thesis_cfg(), sweep=deep), dict(thesis_cfg(), x0=_nested(20))):
        with pytest.raises(ConfigError) as info:
            build(cfg)
        assert "nested deeper than 12 levels of mappings and lists" in str(info.value)
        assert str(info.value).startswith(("config: sweep.a.a.a", "config: x0[0][0]"))
    assert load_config({"a": _nested(11)}) == {"a": _nested(11)}


def test_structures_that_contain_themselves_are_refused(tmp_path):
    loop: list = []
    loop.append(loop)
    with pytest.raises(ConfigError, match=r"^config: x\[0\].*nested deeper than 12 levels"):
        load_config({"x": loop})
    path = write_yaml(tmp_path, "problem: time_costly\nx0: &a [1, *a]\n")
    with pytest.raises(ConfigError, match="nested deeper than 12 levels"):
        load_config(path)


def test_yaml_alias_bomb_is_refused_quickly(tmp_path):
    lines = ["a0: &a0 [0, 0, 0, 0, 0, 0, 0, 0, 0, 0]"]
    for i in range(1, 9):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    path = write_yaml(tmp_path, "\n".join(lines) + "\n")
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"cfg.yaml: more than \d+ values once YAML aliases are expanded"):
        load_config(path)
    assert time.perf_counter() - t0 < 5


def test_missing_key_next_to_a_big_aliased_matrix_is_quick(tmp_path, capsys):
    """A small file whose aliases make a 1000 x 1000 matrix: the missing key is reported before the
    matrix is parsed."""
    row = "[" + ", ".join(["0"] * 1000) + "]"
    cfg = thesis_cfg()
    del cfg["areas"]["d2"]
    text = yaml.safe_dump(dict(cfg, weights={"R": 1}), sort_keys=False)
    text = text.replace("weights:\n  R: 1\n", "weights:\n  R: 1\n  Q: [&r " + row + ", " + ", ".join(["*r"] * 999) + "]\n")
    path = write_yaml(tmp_path, text)
    assert path.stat().st_size < 10_000
    t0 = time.perf_counter()
    line = cli_error(capsys, ["solve", str(path), "--out", str(tmp_path / "out")])
    assert line == "twostage: error: areas.d2: missing required key"
    assert time.perf_counter() - t0 < 10
