"""One validation path (issue 21): each embedded example built three ways - from its YAML file, from the
mapping, and from the Python constructors given the same values by hand - gives equal problems, and 22
malformed variants give the same ConfigError.path from the file and the mapping and, through the
documented argument -> key table (twostage.config.common.API_PATHS), from the constructor.

The hand-written constructor values are the independent side: they are the example files' numbers typed
again, not read from the configuration layer."""
from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

import twostage as ts
from twostage.config import registry
from twostage.config.common import API_PATHS
from twostage.config.quadrotor import parse_settings
from twostage.quadrotor.settings import ExperimentSettings

DI_A = [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]]
DI_B = [[0, 0], [0, 0], [1, 0], [0, 1]]

# the examples' values, typed again as constructor keywords
CH4 = dict(system=(DI_A, DI_B), Q=1, R=1, D_p=1, d1=4, d2=1, x0=[8, -3, 0, 2], t0=3, T=2, time_cost=[0, 200])
CH5 = dict(A=DI_A, B=DI_B, Ts=0.1, Q=1, R=1, D_p=1, d1=4, d2=2, x0=[10, 0, 2, -5], W=0.1, Ns_max=30, inner_steps=5)
CH6 = dict(Ts=0.02, switch_time=1.5, terminal_time=2.5, hold_time=0.5, denied_radius=1.5, target_radius=0.6,
           altitude=1.0, yaw=0.0, Q=(1, 1, 10, 10), R=((1, 0), (0, 1)), model_source="identified", delay="auto",
           delay_compensation="augment", ident_duration=60, ident_seed=0, excitation=0.05, set_kind="approximate",
           set_horizon=25, residual_velocity="fir", planner_solver="algorithm1", switch_margin=0.1, qc2qp="CLARABEL",
           facets=16, backend="compiled", plugin="daqp", acceleration_feedforward=True,
           drag_feedforward="identified", start_radius=(2.5, 3.5), noise="default", disturbance=0.05,
           packet_loss=0.0)


def _from_file(cfg: dict, tmp_path: Path):
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    return registry.build(str(path))[1]


def _time_costly_data(pr) -> dict:
    return {"A": pr.system.A, "B": pr.system.B, "Q": pr.Q, "R": pr.R, "position": pr.position,
            "area": (pr.area.shape, pr.area.radius, pr.area.center),
            "target": (pr.target.shape, pr.target.radius, pr.target.center), "x0": pr.x0, "t0": pr.t0, "T": pr.T,
            "time_cost": pr.time_cost.coefficients}


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_equal(a[k], b[k], err_msg=k)


def test_thesis_ch4_three_ways(tmp_path):
    cfg = ts.example("thesis-ch4")
    by_file, by_map = _from_file(cfg, tmp_path), registry.build(cfg)[1]
    by_api = ts.TimeCostlyProblem(**CH4)
    ref = _time_costly_data(by_api)
    _assert_same(_time_costly_data(by_file), ref)
    _assert_same(_time_costly_data(by_map), ref)
    assert ref["time_cost"] == (0.0, 200.0) and ref["position"] == (0, 1)


@pytest.mark.parametrize("name", ["thesis-ch5", "sweep-ch5"])
def test_denied_area_three_ways(name, tmp_path):
    cfg = ts.example(name)
    cfg.pop("sweep", None)                         # the campaign's base configuration
    by_file, by_map = _from_file(cfg, tmp_path), registry.build(cfg)[1]
    by_api = ts.DeniedAreaProblem(**CH5)
    ref = by_api.to_dict()
    for other in (by_file, by_map):
        _assert_same(other.to_dict(), ref)
    assert ref["Ts"] == 0.1 and by_api.d1 == 4.0 and by_api.W.box_bounds[1].tolist() == [0.1] * 4


def test_thesis_ch6_settings_three_ways(tmp_path):
    """The quadrotor problem is built from its ExperimentSettings; the three ways give equal settings."""
    cfg = ts.example("thesis-ch6")
    path = tmp_path / "ch6.yaml"
    path.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    from twostage.config.loader import load_config

    by_file = ExperimentSettings(**parse_settings(load_config(str(path)))[0])
    by_map = ExperimentSettings(**parse_settings(cfg)[0])
    by_api = ExperimentSettings(**CH6)
    for other in (by_file, by_map):
        for f in dataclasses.fields(ExperimentSettings):
            if f.name in ("Q", "R"):
                continue
            assert getattr(other, f.name) == getattr(by_api, f.name), f.name
        np.testing.assert_array_equal(other.Q_matrix(), np.diag([1.0, 1, 10, 10]))
        np.testing.assert_array_equal(other.R_matrix(), by_api.R_matrix())
    np.testing.assert_array_equal(by_api.Q_matrix(), np.diag([1.0, 1, 10, 10]))


def _set(cfg: dict, dotted: str, value):
    out = copy.deepcopy(cfg)
    *head, last = dotted.split(".")
    node = out
    for k in head:
        node = node[k]
    node[last] = value
    return out


# (example, YAML key, value, constructor keyword, value): the same mistake in the two languages
VARIANTS = [
    ("thesis-ch4", "weights.Q", -1, "Q", -1),
    ("thesis-ch4", "weights.R", 0, "R", 0),
    ("thesis-ch4", "weights.R", [[1, 0], [0, -1]], "R", [[1, 0], [0, -1]]),
    ("thesis-ch4", "areas.d1", -4, "d1", -4),
    ("thesis-ch4", "areas.d1", "4", "d1", "4"),
    ("thesis-ch4", "areas.d2", 5, "d2", 5),
    ("thesis-ch4", "areas.D_p", [[1, 2], [0, 1]], "D_p", [[1, 2], [0, 1]]),
    ("thesis-ch4", "x0", [1, 0, 0, 0], "x0", [1, 0, 0, 0]),
    ("thesis-ch4", "x0", [1, 2, 3], "x0", [1, 2, 3]),
    ("thesis-ch4", "t0", -3, "t0", -3),
    ("thesis-ch4", "t0", "3", "t0", "3"),
    ("thesis-ch4", "T", 0, "T", 0),
    ("thesis-ch4", "time_cost", [0, -200], "time_cost", [0, -200]),
    ("thesis-ch4", "position", [0, 7], "position", [0, 7]),
    ("thesis-ch5", "dynamics.Ts", -0.1, "Ts", -0.1),
    ("thesis-ch5", "controller.Ns_max", 1, "Ns_max", 1),
    ("thesis-ch5", "controller.Ns_max", 10 ** 6, "Ns_max", 10 ** 6),
    ("thesis-ch5", "controller.inner_steps", 0, "inner_steps", 0),
    ("thesis-ch5", "weights.Q", [1, 1, -1, 1], "Q", [1, 1, -1, 1]),
    ("thesis-ch5", "areas.d2", 4, "d2", 4),
    ("thesis-ch5", "x0", [1, 0, 0, 0], "x0", [1, 0, 0, 0]),
    ("thesis-ch5", "x0", [10, 0, 2], "x0", [10, 0, 2]),
]


@pytest.mark.parametrize("example, key, value, kw, kw_value", VARIANTS,
                         ids=[f"{v[0]}:{v[1]}={v[2]!r}" for v in VARIANTS])
def test_malformed_same_path_three_ways(example, key, value, kw, kw_value, tmp_path):
    bad = _set(ts.example(example), key, value)
    want = tuple(key.split("."))
    with pytest.raises(ts.ConfigError) as by_map:
        registry.build(bad)
    with pytest.raises(ts.ConfigError) as by_file:
        _from_file(bad, tmp_path)
    make = ts.TimeCostlyProblem if example == "thesis-ch4" else ts.DeniedAreaProblem
    with pytest.raises(ts.ConfigError) as by_api:
        make(**{**(CH4 if example == "thesis-ch4" else CH5), kw: kw_value})
    assert by_map.value.path == want, str(by_map.value)
    assert by_file.value.path == want and str(by_file.value) == str(by_map.value)
    assert by_api.value.path == (kw,), str(by_api.value)
    assert tuple(API_PATHS[kw].split(".")) == want
    for err in (by_map, by_file, by_api):
        assert "\n" not in str(err.value)
