"""Options checked before any work (issue 21): every solver, sampler, rule or type name and every
size-driving count of the public solve functions and constructors is refused in one line naming the
Python keyword, by the same check as the YAML key (twostage.options, one table in twostage.defaults),
before anything is solved or allocated (the solvers are replaced by tripwires here)."""
from __future__ import annotations

import pytest

import twostage as ts
from twostage.config import registry
from twostage.defaults import CHOICES, LIMITS
from twostage.options import OPTIONS, check_option
from twostage.timecostly import solver as tc_solver


@pytest.fixture(scope="module")
def ch4():
    return registry.build(ts.example("thesis-ch4"))[1]


@pytest.fixture(scope="module")
def ch5():
    return registry.build(ts.example("thesis-ch5"))[1]


def _tripwire(*a, **k):
    raise AssertionError("work started before the options were checked")


# (YAML key of thesis-ch4/ch5, keyword of the Python function, bad value)
PAIRS = [
    ("thesis-ch4", "solver.qc2qp", "qc2qp_solver", "banana"),
    ("thesis-ch4", "solver.scan_points", "scan_points", 10 ** 9),
    ("thesis-ch4", "solver.scan_points", "scan_points", 1),
    ("thesis-ch4", "solver.tolerance", "tolerance", "1e-4"),
    ("thesis-ch4", "solver.tolerance", "tolerance", 0),
    ("thesis-ch4", "solver.tf_rtol", "tf_rtol", -1.0),
    ("thesis-ch4", "solver.tf_budget", "tf_budget", 10 ** 12),
    ("thesis-ch4", "solver.tf_budget", "tf_budget", 2.5),
]


@pytest.mark.parametrize("example, key, kw, bad", PAIRS, ids=[f"{p[2]}={p[3]!r}" for p in PAIRS])
def test_solve_time_costly_checks_like_the_yaml(example, key, kw, bad, ch4, monkeypatch):
    cfg = ts.example(example)
    section, leaf = key.split(".")
    cfg.setdefault(section, {})[leaf] = bad
    with pytest.raises(ts.ConfigError) as yaml_err:
        registry.build(cfg)
    monkeypatch.setattr(tc_solver.TimeCostlySolver, "__init__", _tripwire)
    monkeypatch.setattr(tc_solver, "mode_resolution", _tripwire)
    with pytest.raises(ts.ConfigError) as py_err:
        ts.solve_time_costly(ch4, **{kw: bad})
    assert py_err.value.path == (kw,) and yaml_err.value.path == (section, leaf)
    # the same check: the same words after the key
    assert str(py_err.value)[len(kw):] == str(yaml_err.value)[len(key):]
    assert "\n" not in str(py_err.value)


def test_qc2qp_solver_of_the_solver_object(ch4):
    with pytest.raises(ts.ConfigError, match=r"^qc2qp_solver: unknown solver 'MOSEK' \(known: CLARABEL, SCS\)$"):
        tc_solver.TimeCostlySolver(ch4, qc2qp_solver="MOSEK")
    assert tc_solver.TimeCostlySolver(ch4, qc2qp_solver="scs").qc2qp_solver == "SCS"


def test_denied_area_names_checked_before_any_controller(ch5, monkeypatch):
    from twostage.denied import simulation

    with pytest.raises(ts.ConfigError, match=r"^solver: must be one of fast, ipopt, got 'banana'$"):
        ts.make_controller_factory({"type": "robust_mpc", "solver": "banana"})
    with pytest.raises(ts.ConfigError, match=r"^switch_rule: .*did you mean 'planned'\?$"):
        ts.make_controller_factory({"type": "robust_mpc", "switch_rule": "plan"})
    with pytest.raises(ts.ConfigError, match=r"^type: must be one of robust_mpc, robust_plan, nominal"):
        ts.make_controller_factory({"type": "mpc"})
    monkeypatch.setattr(simulation, "run_monte_carlo", _tripwire)
    for sim, key in [({"sampler": "gauss"}, "sampler"), ({"trials": LIMITS["trials"] + 1}, "trials"),
                     ({"workers": 10 ** 6}, "workers"), ({"seed": -1}, "seed")]:
        with pytest.raises(ts.ConfigError) as err:
            ts.run_denied_area_study(ch5, controller={"type": "nominal"}, simulation=sim)
        assert err.value.path == ("simulation", key), str(err.value)
    with pytest.raises(ts.ConfigError) as err:
        ts.run_denied_area_study(ch5, controller={"type": "robust_mpc", "solver": "banana"}, simulation={})
    assert err.value.path == ("controller", "solver")


def test_controller_n_starts_checked_before_anything_is_built(ch5, monkeypatch):
    """n_starts of the robust controllers: the table's bounds, named, before a solver is built."""
    from twostage.denied import controllers

    monkeypatch.setattr(controllers, "FastPMPCSolver", _tripwire)
    monkeypatch.setattr(controllers, "PMPCSolver", _tripwire)
    for bad, msg in ((0, "must be at least 1"), (LIMITS["n_starts"] + 1, f"must be at most {LIMITS['n_starts']}"),
                     ("6", "must be a number")):
        with pytest.raises(ts.ConfigError, match=rf"^n_starts: {msg}"):
            ts.RobustMPCController(ch5, n_starts=bad)
        with pytest.raises(ts.ConfigError, match=rf"^n_starts: {msg}"):
            ts.RobustPlanController(ch5, n_starts=bad)


def test_the_table_is_what_the_schemas_use():
    """Each schema key built from an option has the option's allowed values and bounds."""
    tc, da = registry.schema_for("time_costly"), registry.schema_for("denied_area")
    assert tc.lookup("solver.qc2qp").choices == CHOICES["qc2qp_solver"]
    assert da.lookup("controller.switch_rule").choices == CHOICES["switch_rule"]
    assert da.lookup("controller.solver").choices == CHOICES["pmpc_solver"]
    assert da.lookup("simulation.sampler").choices == CHOICES["sampler"]
    assert da.lookup("controller.type").choices == CHOICES["controller_type"]
    assert tc.lookup("solver.scan_points").le == LIMITS["scan_points"]
    assert da.lookup("simulation.trials").le == LIMITS["trials"]
    for name in OPTIONS:                      # every option refuses a value of the wrong kind
        with pytest.raises(ts.ConfigError, match=f"^{name}: "):
            check_option(name, [])
