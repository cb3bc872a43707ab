"""The declarative configuration schema: defaults from the one defaults table, key-path lookup, the walker's
structure-before-values order, the key reference and the JSON Schema (validated with ``jsonschema``
against every embedded example and a few broken ones), and the one registry of problem types."""
from __future__ import annotations

import argparse
import copy
import dataclasses
import io
import json
import time

import numpy as np
import pytest

jsonschema = pytest.importorskip("jsonschema")

from twostage import ConfigError  # noqa: E402
from twostage.cli import schema as cli_schema  # noqa: E402
from twostage.config import registry  # noqa: E402
from twostage.config.loader import load_config  # noqa: E402
from twostage.config.quadrotor import parse_settings  # noqa: E402
from twostage.config.schema import MISSING, Either, Forms, Matrix, Number, Section  # noqa: E402
from twostage.defaults import (DENIED_CONTROLLER, DENIED_SIMULATION, LIMITS, RELATIVE_SWITCH_MARGIN,  # noqa: E402
                               SWITCH_MARGIN, SWITCH_RULES, TIME_COSTLY_SOLVER)
from twostage.examples import example_path, list_examples  # noqa: E402
from twostage.quadrotor.settings import SIMULATION, ExperimentSettings  # noqa: E402

NAMES = ("time_costly", "denied_area", "quadrotor_denied_area")


def example(name: str) -> dict:
    return copy.deepcopy(load_config(example_path(name)))


def validator(problem: str):
    schema = registry.schema_for(problem).json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


# ----------------------------------------------------------------------------- the registry
def test_registry_has_one_entry_per_problem_type():
    assert tuple(registry.PROBLEMS) == NAMES
    for name, kind in registry.PROBLEMS.items():
        assert kind.name == name == kind.schema.name and kind.description == kind.schema.description
        assert registry.get(name) is kind and registry.get({"problem": name}) is kind
    import twostage.denied.study as study
    import twostage.quadrotor as quadrotor
    import twostage.timecostly as timecostly
    assert registry.PROBLEMS["time_costly"].solve is timecostly.solve_time_costly
    assert registry.PROBLEMS["denied_area"].solve is study.run_study
    assert registry.PROBLEMS["quadrotor_denied_area"].solve is quadrotor.solve_quadrotor_denied_area
    assert registry.PROBLEMS["time_costly"].overrides is None


@pytest.mark.parametrize("cfg, message", [
    ({}, "problem: missing required key (one of: time_costly, denied_area, quadrotor_denied_area)"),
    ({"problem": 3}, "problem: must be a problem name"),
    ({"problem": "denied"}, "problem: unknown problem type 'denied' (known: time_costly, denied_area, "
                            "quadrotor_denied_area); did you mean 'denied_area'?"),
])
def test_registry_get_rejects(cfg, message):
    with pytest.raises(ConfigError) as info:
        registry.get(cfg)
    assert str(info.value).startswith(message)


def test_overrides_map_the_command_line_into_the_options():
    da = registry.PROBLEMS["denied_area"]
    _, opts = da.build(example("thesis-ch5"))
    new = da.overrides(opts, {"trials": 3, "seed": None, "workers": 2})
    assert new["simulation"]["trials"] == 3 and new["simulation"]["workers"] == 2
    assert new["simulation"]["seed"] == opts["simulation"]["seed"] == 0
    assert opts["simulation"]["trials"] == 100                      # not modified in place
    with pytest.raises(ConfigError, match=r"^scheduler: denied_area runs its trials in worker processes only"):
        da.overrides(opts, {"scheduler": "local"})
    qd = registry.PROBLEMS["quadrotor_denied_area"]
    assert qd.overrides({"trials": 50, "seed": 0, "workers": 1}, {"trials": 2, "workers": None, "scheduler": "local"}) \
        == {"trials": 2, "seed": 0, "workers": 1, "scheduler": "local"}


# ----------------------------------------------------------------------------- defaults and lookup
def test_defaults_come_from_the_defaults_table():
    tc, da, qd = (registry.schema_for(n) for n in NAMES)
    for key, field in (("tolerance", "tolerance"), ("scan_points", "scan_points"), ("qc2qp", "qc2qp_solver")):
        assert tc.lookup(f"solver.{key}").default == TIME_COSTLY_SOLVER[field]
        assert (tc.lookup(f"solver.{key}").field or key) == field
    for key, value in DENIED_CONTROLLER.items():
        assert da.lookup(f"controller.{key}").default == value
    for key, value in DENIED_SIMULATION.items():
        assert da.lookup(f"simulation.{key}").default == value
    # the near-boundary margin is relative unless given: None (the study takes 0.375 d1, = 1.5 for d1 = 4)
    margin = da.lookup("simulation.switch_margin")
    assert margin.default is None and margin.default_text() == "0.375 d1" and "default" not in margin.json()
    assert RELATIVE_SWITCH_MARGIN * 4 == SWITCH_MARGIN == 1.5
    assert da.lookup("controller.switch_rule").choices == SWITCH_RULES
    assert da.lookup("simulation.trials").le == LIMITS["trials"] and da.lookup("controller.Ns_max").le == LIMITS["steps"]
    for key in ("trials", "seed", "workers"):
        assert qd.lookup(f"simulation.{key}").default == SIMULATION[key]


def test_quadrotor_defaults_are_the_experiment_settings():
    """A configuration with only the required keys builds ExperimentSettings' own defaults."""
    d = ExperimentSettings()
    cfg = {"problem": "quadrotor_denied_area",
           "timing": {"Ts": d.Ts, "switch_time": d.switch_time, "terminal_time": d.terminal_time},
           "areas": {"denied_radius": d.denied_radius, "target_radius": d.target_radius},
           "weights": {"Q": list(d.Q), "R": [list(r) for r in d.R]}}
    kw, options = parse_settings(cfg)
    Q = kw.pop("Q")
    np.testing.assert_array_equal(np.asarray(Q), np.diag(d.Q))
    assert ExperimentSettings(Q=d.Q, **kw) == d
    assert options == dict(SIMULATION)


def test_quadrotor_example_parses_to_its_settings():
    kw, options = parse_settings(example("thesis-ch6"))
    assert options == {"trials": 50, "seed": 0, "workers": 1}
    st = ExperimentSettings(**kw)
    assert (st.Ns, st.N, st.set_horizon, st.backend, st.noise, st.start_radius) == (75, 125, 25, "compiled", "default",
                                                                                    (2.5, 3.5))


def test_lookup_gives_the_spec_of_a_key_path():
    da = registry.schema_for("denied_area")
    d1 = da.lookup("areas.d1")
    assert isinstance(d1, Number) and d1.gt == 0 and d1.required and d1.type_text() == "number > 0"
    assert isinstance(da.lookup("perturbation.box"), Either)
    assert isinstance(da.lookup("dynamics.A"), Matrix) and isinstance(da.lookup("weights"), Forms)
    assert isinstance(registry.schema_for("time_costly").lookup("weights"), Section)
    assert isinstance(da.lookup("weights.Qd"), Matrix) and isinstance(da.lookup("dynamics.Ad"), Matrix)
    assert da.lookup("controller.Ns").when.values == ("nominal", "robust_plan")
    assert da.lookup("simulation.seed").validate(3, "sweep.grid.seed") == 3
    with pytest.raises(ConfigError, match=r"^sweep.grid.seed: must be at least 0, got -1"):
        da.lookup("simulation.seed").validate(-1, "sweep.grid.seed")
    with pytest.raises(ConfigError, match=r"^sweep.grid.switch_rule: must be one of planned, definition-5.2"):
        da.lookup("controller.switch_rule").validate("plannned", "sweep.grid.switch_rule")
    np.testing.assert_array_equal(da.lookup("weights.R").validate([1, 2], "R"), np.diag([1.0, 2.0]))
    with pytest.raises(KeyError, match=r"areas.D_q: not a key of denied_area .*did you mean 'areas.D_p'"):
        da.lookup("areas.D_q")
    with pytest.raises(KeyError, match="not a section"):
        da.lookup("x0.foo")
    qd = registry.schema_for("quadrotor_denied_area")
    assert qd.lookup("model.identification.duration").field == "ident_duration"
    assert qd.lookup("simulation.noise.position").ge == 0


def test_every_key_has_a_type_and_a_doc():
    for name in NAMES:
        for path, spec in registry.schema_for(name).paths():
            assert spec.doc and "\n" not in spec.doc, path
            assert spec.type_text(), path
            assert not (spec.required and spec.default is not MISSING), path


# ----------------------------------------------------------------------------- the walker
def test_walker_checks_every_section_before_the_values():
    """A missing key is reported at once even next to a 2000 x 2000 matrix (the values are not parsed)."""
    big = [[0.0] * 2000 for _ in range(2000)]
    cfg = {"problem": "time_costly", "dynamics": {"preset": "double_integrator"}, "weights": {"Q": big, "R": 1},
           "areas": {"D_p": 1, "d1": 4}, "x0": [8, -3, 0, 2], "t0": 3, "T": 2, "time_cost": [0, 200],
           "solver": {"tolerance": 1e-3}}
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"^areas.d2: missing required key$"):
        registry.build(cfg)
    cfg["areas"]["d2"], cfg["solver"]["tol"] = 1, 1
    with pytest.raises(ConfigError, match=r"^solver.tol: unknown key"):
        registry.build(cfg)
    assert time.perf_counter() - t0 < 20     # parsing the 4e6 entries alone took about 100 s (loaded machine)


def test_walker_fills_defaults_and_conditional_keys():
    _, opts = registry.build(example("thesis-ch5"))[1:]
    assert opts["controller"] == {"type": "robust_mpc", "Ns_max": 30, "inner_steps": 5, "switch_rule": "planned"}
    cfg = example("thesis-ch5")
    cfg["controller"] = {"type": "nominal", "Ns_max": 30, "inner_steps": 5}
    del cfg["simulation"]
    _, _, opts = registry.build(cfg)
    assert opts["controller"] == {"type": "nominal", "Ns_max": 30, "inner_steps": 5, "feedback": True}
    assert opts["simulation"] == dict(DENIED_SIMULATION) and opts["simulation"]["switch_margin"] is None
    cfg["controller"]["switch_rule"] = "planned"
    with pytest.raises(ConfigError, match=r"^controller.switch_rule: only for type robust_mpc, not nominal$"):
        registry.build(cfg)


# ----------------------------------------------------------------------------- reference and JSON Schema
def _cli(argv) -> str:
    parser = argparse.ArgumentParser()
    cli_schema.add_parser(parser.add_subparsers(dest="command"))
    out = io.StringIO()
    assert cli_schema.run(parser.parse_args(argv), out) == 0
    return out.getvalue()


def test_reference_lists_every_key_with_type_default_and_doc():
    text = _cli(["schema"])
    for name in NAMES:
        assert f"{name}: " in text
        lines = {line.split()[0]: line for line in _cli(["schema", name]).splitlines()[3:]}
        for path, spec in registry.schema_for(name).paths():
            assert path in lines, (name, path)
            assert spec.type_text() in lines[path] and spec.doc in lines[path]
    line = next(ln for ln in _cli(["schema", "denied_area"]).splitlines() if ln.split()[:1] == ["simulation.trials"])
    assert line.split()[1:5] == ["integer", "in", "[1,", "1000000]"] and line.split()[5] == "100"


def test_cli_schema_errors():
    parser = argparse.ArgumentParser()
    cli_schema.add_parser(parser.add_subparsers(dest="command"))
    with pytest.raises(ConfigError, match=r"^PROBLEM: unknown problem type 'denied' .*did you mean 'denied_area'"):
        cli_schema.run(parser.parse_args(["schema", "denied"]), io.StringIO())
    with pytest.raises(ConfigError, match=r"^--json: give the problem type"):
        cli_schema.run(parser.parse_args(["schema", "--json"]), io.StringIO())


@pytest.mark.parametrize("name", list_examples())
def test_json_schema_validates_every_example(name):
    cfg = example(name)
    printed = json.loads(_cli(["schema", "--json", cfg["problem"]]))
    assert printed == registry.schema_for(cfg["problem"]).json_schema()
    assert printed["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    errors = list(validator(cfg["problem"]).iter_errors(cfg))
    assert not errors, [e.message for e in errors]


def _edit(path, value):
    def edit(cfg):
        *heads, last = path.split(".")
        node = cfg
        for h in heads:
            node = node[h]
        if value is _DELETE:
            del node[last]
        else:
            node[last] = value
        return cfg
    return edit


_DELETE = object()

BROKEN = [
    ("thesis-ch4", _edit("horizon", 3)),                            # unknown top-level key
    ("thesis-ch4", _edit("weights.S", 1)),                          # unknown key in a section
    ("thesis-ch4", _edit("T", _DELETE)),                            # missing required key
    ("thesis-ch4", _edit("weights.Q", "identity")),                 # not a matrix
    ("thesis-ch4", _edit("dynamics.A", [[1]])),                     # preset and matrices mixed
    ("thesis-ch4", _edit("solver.scan_points", 1)),                 # below the bound
    ("thesis-ch4", _edit("solver.qc2qp", "MOSEK")),
    ("thesis-ch4", _edit("problem", "time_costy")),
    ("thesis-ch5", _edit("controller.type", "mpc")),
    ("thesis-ch5", _edit("controller.Ns", 19)),                     # only for nominal / robust_plan
    ("thesis-ch5", _edit("perturbation.vertices", [[0, 0, 0, 0]])),  # two forms of W
    ("thesis-ch5", _edit("perturbation.box", _DELETE)),             # no form of W
    ("thesis-ch5", _edit("simulation.compare_nominal", "yes")),
    ("thesis-ch5", _edit("simulation.trials", 0)),
    ("thesis-ch5", _edit("dynamics.Ts", _DELETE)),
    ("thesis-ch6", _edit("model.identification.durration", 30)),
    ("thesis-ch6", _edit("simulation.noise", "loud")),
    ("thesis-ch6", _edit("simulation.noise", {"positon": 1e-3})),
    ("thesis-ch6", _edit("inner.backend", "cvxgen")),
    ("thesis-ch6", _edit("simulation.packet_loss", 0.5)),
    ("thesis-ch6", _edit("model.delay", "sometimes")),
]


@pytest.mark.parametrize("name, edit", BROKEN, ids=[f"{n}-{i}" for i, (n, _) in enumerate(BROKEN)])
def test_json_schema_rejects_broken_configs(name, edit):
    cfg = example(name)
    problem = cfg["problem"]
    cfg = edit(cfg)
    assert list(validator(problem).iter_errors(cfg)), "the JSON Schema accepted a broken configuration"
    with pytest.raises(ConfigError):              # and so does the builder (it checks more)
        registry.PROBLEMS[problem].build(cfg) if name != "thesis-ch6" else parse_settings(cfg)


def test_json_schema_accepts_the_shortcuts():
    v = validator("denied_area")
    cfg = example("thesis-ch5")
    for Q in (1, [1, 1, 2, 2], [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]):
        cfg["weights"]["Q"] = Q
        assert not list(v.iter_errors(cfg))
    cfg["perturbation"] = {"G": [[1, 0, 0, 0]], "g": [1]}
    cfg["controller"] = {"type": "nominal", "Ns": 19, "feedback": False}
    cfg["simulation"] = {"sampler": "vertex"}
    assert not list(v.iter_errors(cfg))
    cfg["dynamics"] = {"preset": "double_integrator", "dim": 3, "Ts": 0.1}
    assert not list(v.iter_errors(cfg))
    tc = example("thesis-ch4")
    tc["solver"]["qc2qp"] = "scs"                 # any case, as the builder
    assert not list(validator("time_costly").iter_errors(tc))


# ----------------------------------------------------------------------------- issue 12: position, ellipsoids
ELLIPSOIDS = {"area": {"shape": [[1, 0.2], [0.2, 0.8]], "radius": 4, "center": [0.5, 0.2]},
              "target": {"shape": [[2, 0.3], [0.3, 1]], "radius": 1, "center": [0.9, -0.4]}}


def test_new_keys_are_in_the_schema_the_reference_and_the_json_schema():
    tc = registry.schema_for("time_costly")
    pos = tc.lookup("position")
    assert not pos.required and pos.default is MISSING and pos.default_text() == "inferred"
    assert pos.type_text() == "list of distinct state indices in [0, n)" and "kinematic form" in pos.doc
    assert pos.validate([2, 3], "sweep.grid.position") == (2, 3)          # no model known: the generic checks
    with pytest.raises(ConfigError, match=r"^sweep.grid.position: index 1 appears more than once$"):
        pos.validate([1, 1], "sweep.grid.position")
    for e in ("area", "target"):
        assert tc.lookup(f"areas.{e}").required
        assert tc.lookup(f"areas.{e}.radius").required and tc.lookup(f"areas.{e}.radius").gt == 0
        assert tc.lookup(f"areas.{e}.shape").default_text() == "identity"
        assert tc.lookup(f"areas.{e}.center").default_text() == "origin"
    lines = {ln.split()[0]: ln.split() for ln in _cli(["schema", "time_costly"]).splitlines()[3:]}
    assert lines["position"][1:10] == ["list", "of", "distinct", "state", "indices", "in", "[0,", "n)", "inferred"]
    assert lines["areas"][1:4] == ["section:", "shorthand", "|"] and "ellipsoids" in lines["areas"]
    assert "identity" in lines["areas.area.shape"] and "origin" in lines["areas.target.center"]
    assert "[ellipsoids]" in lines["areas.area"] and "[shorthand]" in lines["areas.D_p"]
    js = json.loads(_cli(["schema", "--json", "time_costly"]))
    assert js["properties"]["position"] == {
        "type": "array", "items": {"type": "integer", "minimum": 0}, "minItems": 1, "uniqueItems": True,
        "description": pos.doc}
    forms = {f["title"]: f for f in js["properties"]["areas"]["oneOf"]}
    assert set(forms) == {"shorthand", "ellipsoids"}
    assert forms["ellipsoids"]["required"] == ["area", "target"]
    assert forms["ellipsoids"]["properties"]["area"]["required"] == ["radius"]
    assert "default" not in forms["ellipsoids"]["properties"]["area"]["properties"]["shape"]


def test_json_schema_accepts_and_rejects_the_new_keys():
    v = validator("time_costly")
    cfg = example("thesis-ch4")
    cfg["position"] = [0, 1]
    assert not list(v.iter_errors(cfg))
    cfg["areas"] = copy.deepcopy(ELLIPSOIDS)
    assert not list(v.iter_errors(cfg))
    registry.build(cfg)                                        # and the builder accepts it too
    cfg["areas"] = {"area": {"radius": 4}, "target": {"radius": 1, "shape": 2}}
    assert not list(v.iter_errors(cfg))
    bad = [("position", [0, 0]), ("position", [-1, 1]), ("position", []), ("position", [0.5, 1]),
           ("position", "xy"), ("areas", dict(ELLIPSOIDS, D_p=1)), ("areas", {"area": {"radius": 4}}),
           ("areas", {"area": {"radius": 4, "centre": [0, 0]}, "target": {"radius": 1}}),
           ("areas", {"area": {"shape": 1}, "target": {"radius": 1}}),
           ("areas", {"area": {"radius": -4}, "target": {"radius": 1}})]
    for key, value in bad:
        broken = dict(cfg, **{key: value})
        assert list(v.iter_errors(broken)), (key, value)
        with pytest.raises(ConfigError, match=rf"^{key}"):
            registry.build(broken)


def test_json_schema_accepts_and_rejects_the_discrete_denied_area_keys():
    v = validator("denied_area")
    cfg = example("thesis-ch5")
    Ad = [[1, 0, 0.1, 0], [0, 1, 0, 0.1], [0, 0, 1, 0], [0, 0, 0, 1]]
    Bd = [[0.005, 0], [0, 0.005], [0.1, 0], [0, 0.1]]
    cfg["dynamics"] = {"Ad": Ad, "Bd": Bd, "Ts": 0.1}
    cfg["weights"] = {"Qd": 0.1, "Rd": [0.1, 0.1]}
    del cfg["simulation"]["switch_margin"]
    assert not list(v.iter_errors(cfg))
    registry.build(cfg)
    bad = [("dynamics", {"Ad": Ad, "Bd": Bd}), ("dynamics", {"Ad": Ad, "Bd": Bd, "A": Ad, "Ts": 0.1}),
           ("dynamics", {"Ad": Ad, "Ts": 0.1}), ("weights", {"Qd": 1, "R": 1}), ("weights", {"Qd": 1}),
           ("weights", {"Qd": "identity", "Rd": 1})]
    for key, value in bad:
        broken = dict(cfg, **{key: value})
        assert list(v.iter_errors(broken)), (key, value)
        with pytest.raises(ConfigError, match=rf"^{key}"):
            registry.build(broken)
    forms = {f["title"] for f in registry.schema_for("denied_area").json_schema()["properties"]["dynamics"]["oneOf"]}
    assert forms == {"preset", "matrices", "discrete"}


def test_problem_type_is_a_frozen_dataclass():
    kind = registry.PROBLEMS["time_costly"]
    assert dataclasses.replace(kind, solve=print).solve is print
    with pytest.raises(dataclasses.FrozenInstanceError):
        kind.solve = print  # type: ignore[misc]
