"""The ``environment`` record of result.json / bench.json: the installed versions, read independently."""
from __future__ import annotations

import platform
import re
from importlib import metadata
from pathlib import Path

import casadi
import numpy as np
import scipy

import twostage as ts
from twostage.environment import environment, ipopt_version
from twostage.jsonio import strip_volatile


def test_versions_are_the_installed_ones():
    env = environment()
    assert env["python"] == platform.python_version()
    pk = env["packages"]
    assert pk["numpy"] == np.__version__ and pk["scipy"] == scipy.__version__
    assert pk["casadi"] == casadi.__version__
    assert pk["twostage"] == metadata.version("twostage")
    for name in ("cvxpy", "clarabel", "osqp"):
        assert pk[name] == metadata.version(name)


def test_ipopt_version_is_the_bundled_library():
    libs = [f.name for f in Path(casadi.__file__).parent.iterdir() if re.match(r"libipopt\.so\.\d+\.\d+\.\d+$", f.name)]
    v = ipopt_version()
    if libs:
        assert f"libipopt.so.{v}" in libs
    assert v is None or re.fullmatch(r"\d+\.\d+\.\d+", v)


def test_result_json_records_it_and_comparisons_drop_it():
    res = ts.solve("thesis-ch4")
    data = res.to_dict()
    assert data["environment"] == environment()
    assert "environment" not in strip_volatile(data)
