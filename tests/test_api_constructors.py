"""The constructors read values as the YAML does (issue 21): ``t0="3"`` is refused in Python as in a file,
an (n, 1) column ``x0`` is the vector, area/target mappings without ``shape`` are the identity; the problems
built both ways are equal."""
from __future__ import annotations

import numpy as np
import pytest

import twostage as ts
from twostage.config import registry

A = [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]]
B = [[0, 0], [0, 0], [1, 0], [0, 1]]
BASE = dict(system=(A, B), Q=1, R=1, D_p=1, d1=4, d2=1, x0=[8, -3, 0, 2], t0=3, T=2, time_cost=[0, 200])


@pytest.mark.parametrize("key, value, message", [
    ("t0", "3", "t0: must be a number, got '3'"),
    ("T", "2", "T: must be a number, got '2'"),
    ("d1", True, "d1: must be a number, got True"),
])
def test_time_costly_refuses_strings_as_yaml(key, value, message):
    with pytest.raises(ts.ConfigError) as err:
        ts.TimeCostlyProblem(**{**BASE, key: value})
    assert str(err.value) == message and err.value.path == (key,)
    cfg = ts.example("thesis-ch4")
    if key == "d1":
        cfg["areas"]["d1"] = value
    else:
        cfg[key] = value
    with pytest.raises(ts.ConfigError) as yerr:
        registry.build(cfg)
    assert yerr.value.path[-1] == key            # the YAML names the same key (its path)


def test_time_costly_column_x0_and_mapping_areas():
    ref = ts.TimeCostlyProblem(**BASE)
    col = ts.TimeCostlyProblem(**{**BASE, "x0": np.array([[8.0], [-3], [0], [2]]), "D_p": None, "d1": None,
                                  "d2": None}, area={"radius": 4}, target={"radius": 1})
    np.testing.assert_array_equal(col.x0, ref.x0)
    np.testing.assert_array_equal(col.area.shape, ref.area.shape)
    assert (col.area.radius, col.target.radius) == (ref.area.radius, ref.target.radius)
    _, from_yaml, _ = registry.build(ts.example("thesis-ch4"))
    assert repr(from_yaml) == repr(ref)
    np.testing.assert_array_equal(from_yaml.Q, ref.Q)
