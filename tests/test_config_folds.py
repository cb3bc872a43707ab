"""The one definitions of issue 21's configuration layer (the folds of the C21 clean-up), each checked against an
independent statement of what it must do: the YAML walk and the Python constructor give the same message for the
same mistake; ConfigError.path, not the message text, re-keys an API error; the shared helpers' edge cases."""
from __future__ import annotations

import numpy as np
import pytest

import twostage as ts
from twostage.config import registry
from twostage.config.schema import reprefix
from twostage.errors import ConfigError
from twostage.linear.lti import position_indices
from twostage.sets.areas import check_stated_size, stated_size
from twostage.values import did_you_mean, finite_array, parse_indices

DI_A = [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]]
DI_B = [[0, 0], [0, 0], [1, 0], [0, 1]]


def _message(build) -> str:
    with pytest.raises(ConfigError) as err:
        build()
    return str(err.value)


@pytest.mark.parametrize("D_p, p", [([[1, 0, 0], [0, 1, 0], [0, 0, 1]], 2), ([1, 1], 1)])
def test_position_against_D_p_is_one_message_from_yaml_and_python(D_p, p):
    position = list(range(p))
    cfg = ts.example("thesis-ch4")
    cfg["position"], cfg["areas"]["D_p"] = position, D_p
    yaml_msg = _message(lambda: registry.build(cfg))
    api_msg = _message(lambda: ts.TimeCostlyProblem(system=(DI_A, DI_B), Q=1, R=1, D_p=D_p, d1=4, d2=1,
                                                    x0=[8, -3, 0, 2], t0=3, T=2, time_cost=[0, 200],
                                                    position=position))
    k = len(D_p)
    noun = "index" if p == 1 else "indices"
    want = (f"position: has {p} {noun} but {{}} is {k}x{k}; give one index per position coordinate "
            f"(or a {p}x{p} {{}})")
    assert yaml_msg == want.format("areas.D_p", "areas.D_p")
    assert api_msg == want.format("D_p", "D_p")


def test_stated_size_is_the_size_a_square_value_states():
    assert [stated_size(v) for v in (np.eye(3), [1, 2], [[1, 0], [0, 1]], 2.0, [], [[1, 2, 3], [4, 5, 6]])] == \
        [3, 2, 2, None, None, None]
    check_stated_size([[1, 2, 3], [4, 5, 6]], "D_p", 3, True)     # not square: left to the shape check
    check_stated_size(np.eye(3), "D_p", 2, False)                  # position not given: nothing to blame
    with pytest.raises(ConfigError, match=r"^position: has 2 indices but D_p is 3x3"):
        check_stated_size(np.eye(3), "D_p", 2, True)


def test_position_indices_and_the_generic_indices_share_one_parser():
    A, B = np.zeros((4, 4)), np.zeros((4, 2))
    cases = {(0, 0): "position: index 0 appears more than once; each position coordinate is a different state",
             (0, 4): "position: index 4 (entry 1) is out of range for n = 4 states (indices 0..3)",
             (-1, 0): "position: index -1 (entry 0) is out of range for n = 4 states (indices 0..3)",
             (): "position: must not be empty (the indices of the position coordinates in x)"}
    for given, want in cases.items():
        assert _message(lambda: position_indices(A, B, list(given))) == want
    assert position_indices(A, B, np.array([3, 1])) == (3, 1)
    assert parse_indices([2, 0], "k", 3) == (2, 0)
    assert _message(lambda: parse_indices([1, 1], "k")) == "k: index 1 appears more than once"
    assert _message(lambda: parse_indices([-1], "k")) == "k[0]: must be at least 0, got -1"
    assert _message(lambda: parse_indices([3], "k", 3)) == "k: index 3 (entry 0) is out of range (n = 3)"
    assert _message(lambda: parse_indices("01", "k")) == "k: must be a list of indices (e.g. [0, 1]), got a string ('01')"


def test_reprefix_follows_the_error_path_not_the_message():
    paths = {"A": "dynamics.A", "A, B": "dynamics", "area.shape": "areas.area.shape"}
    assert str(reprefix(ConfigError("A: must be square"), paths)) == "dynamics.A: must be square"
    assert str(reprefix(ConfigError("area.shape: bad"), paths)) == "areas.area.shape: bad"
    assert str(reprefix(ConfigError("A, B: entries must be finite"), paths)) == "dynamics: entries must be finite"
    assert str(reprefix(ConfigError("A[0]: must be a number"), paths)) == "A[0]: must be a number"   # an entry
    # the path given as data wins over the message's wording
    moved = reprefix(ConfigError("the state matrix is not square", path=("A",), expected="square"), paths)
    assert str(moved) == "dynamics.A: the state matrix is not square" and moved.path == ("dynamics", "A")
    assert moved.expected == "square"


def test_a_ragged_list_is_one_line_not_a_traceback():
    assert _message(lambda: finite_array([[1, 2], [3]], "A")) == "A: must be numeric"
    assert _message(lambda: finite_array([[1, 2j]], "A")) == "A: must be real (complex entries given)"


def test_did_you_mean():
    assert did_you_mean("tolerence", ["tolerance", "scan_points"]) == "; did you mean 'tolerance'?"
    assert did_you_mean("zzz", ["tolerance"]) == ""


def test_the_quadrotor_weights_use_the_one_definiteness_check():
    from twostage.config.quadrotor import parse_settings
    Q = [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]      # eigenvalue -1: not semidefinite
    msgs = []
    for example in ("thesis-ch4", "thesis-ch6"):
        cfg = ts.example(example)
        cfg["weights"]["Q"] = Q
        msgs.append(_message(lambda: parse_settings(cfg) if example == "thesis-ch6" else registry.build(cfg)))
    assert msgs == ["weights.Q: must be positive semidefinite (smallest eigenvalue -1)"] * 2
    cfg = ts.example("thesis-ch6")
    cfg["weights"]["R"] = [[1, 0], [0, 0]]                               # semidefinite, not definite
    assert _message(lambda: parse_settings(cfg)) == "weights.R: must be positive definite (smallest eigenvalue 0)"
    cfg["weights"]["R"] = [[1, 0], [0, 1e-3]]
    assert parse_settings(cfg)[0]["R"] == ((1.0, 0.0), (0.0, 1e-3))
