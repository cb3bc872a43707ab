"""Issue 21: ConfigError carries the key path as data (``.path``), the same from a YAML mapping and the API."""
from __future__ import annotations

import pickle

import pytest

import twostage as ts
from twostage.errors import ConfigError


@pytest.mark.parametrize("message, path", [
    ("areas.area.center[1]: must be finite", ("areas", "area", "center", 1)),
    ("weights.R: must be positive definite", ("weights", "R")),
    ("position[0]: must be an integer", ("position", 0)),
    ("Q0, b0: entries too large", ("Q0, b0",)),     # an argument group: one element naming it
    ("no key at all", ()),
])
def test_path_from_the_message(message, path):
    assert ConfigError(message).path == path
    assert pickle.loads(pickle.dumps(ConfigError(message))).path == path  # survives a worker process


def test_explicit_path_and_expected():
    err = ConfigError("weights.R: must be positive definite", path=("weights", "R"), expected="positive definite")
    assert err.path == ("weights", "R") and err.expected == "positive definite"


def test_yaml_mapping_error_has_the_path():
    cfg = ts.example("thesis-ch4")
    cfg["weights"]["R"] = -1
    with pytest.raises(ConfigError) as info:
        ts.solve(cfg)
    assert info.value.path[:2] == ("weights", "R"), str(info.value)
