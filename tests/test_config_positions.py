"""The position warning (issue 21): on a kinematic-form model, given ``position`` indices that are not the
integrated coordinates are warned about (PositionWarning, recorded with the build's warnings that
result.json keeps), from YAML and from Python; correct or non-kinematic positions give no warning. The
integrated coordinates are checked against the models' known layouts (double integrator, a permuted
one, a triple integrator, the exact zero-order hold of the double integrator)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

import twostage as ts
from twostage.config.positions import PositionWarning, integrated_coordinates, position_warning, warn_position
from twostage.linear.lti import discretize_zoh

Z, I = np.zeros((2, 2)), np.eye(2)
A_DI = np.block([[Z, I], [Z, Z]])
B_DI = np.vstack([Z, I])


def test_integrated_coordinates_of_known_layouts():
    assert integrated_coordinates(A_DI, B_DI) == (0, 1)
    P = np.eye(4)[[2, 3, 0, 1]]                        # [vx, vy, px, py]
    assert integrated_coordinates(P @ A_DI @ P.T, P @ B_DI) == (2, 3)
    A3 = np.diag([1.0, 1.0], 1)                        # triple integrator [p, v, a]
    assert integrated_coordinates(A3, np.array([[0.0], [0.0], [1.0]])) == (0,)
    A_damped = A_DI.copy()
    A_damped[2, 2] = A_damped[3, 3] = -0.5             # drag on the velocities: the positions stay 0, 1
    assert integrated_coordinates(A_damped, B_DI) == (0, 1)
    rng = np.random.default_rng(0)
    assert integrated_coordinates(rng.normal(size=(4, 4)), rng.normal(size=(4, 2))) == ()   # no structure


def test_warning_text_and_no_warning_cases():
    msg = position_warning(A_DI, B_DI, (2, 3))
    assert msg.startswith("position: states 2, 3 are not integrated coordinates") and "\n" not in msg
    assert "positions are states 0, 1" in msg
    assert position_warning(A_DI, B_DI, (0, 1)) is None and position_warning(A_DI, B_DI, (1, 0)) is None
    Ad, Bd = discretize_zoh(A_DI, B_DI, 0.1)
    assert warn_position(Ad, Bd, (0, 1), Ts=0.1, discrete=True) is None
    with pytest.warns(PositionWarning, match="state 3 is not an integrated coordinate"):
        warn_position(Ad, Bd, (0, 3), Ts=0.1, discrete=True)


def test_yaml_records_the_warning_time_costly():
    from twostage.api import prepare

    cfg = ts.example("thesis-ch4")
    cfg["dynamics"] = {"A": A_DI.tolist(), "B": B_DI.tolist()}
    assert not [w for w in prepare(cfg).warnings if w["category"] == "PositionWarning"]
    cfg["position"] = [2, 3]
    cfg["x0"] = [2.0, -5.0, 10.0, 0.0]          # its "positions" (states 2, 3) outside the area
    got = [w for w in prepare(cfg).warnings if w["category"] == "PositionWarning"]
    assert len(got) == 1 and got[0]["message"].startswith("position: states 2, 3 are not integrated")


def test_yaml_and_python_warn_denied_area():
    from twostage.api import prepare

    cfg = ts.example("thesis-ch5")
    cfg["position"] = [0, 3]
    got = [w for w in prepare(cfg).warnings if w["category"] == "PositionWarning"]
    assert len(got) == 1 and "state 3 is not an integrated coordinate" in got[0]["message"]
    with pytest.warns(PositionWarning, match="state 3"):
        ts.DeniedAreaProblem(A=A_DI, B=B_DI, Ts=0.1, Q=1, R=1, D_p=1, d1=4, d2=2, x0=[10, 0, 2, -5], W=0.1,
                             position=[0, 3])
    with warnings.catch_warnings():
        warnings.simplefilter("error", PositionWarning)
        ts.DeniedAreaProblem(A=A_DI, B=B_DI, Ts=0.1, Q=1, R=1, D_p=1, d1=4, d2=2, x0=[10, 0, 2, -5], W=0.1,
                             position=[0, 1])


def test_denied_area_constructor_defaults_like_the_schema():
    """Keywords only for what is used; area/target without shape (the identity); x0 as a column."""
    ref = ts.DeniedAreaProblem(A=A_DI, B=B_DI, Ts=0.1, Q=1, R=1, D_p=1, d1=4, d2=2, x0=[10, 0, 2, -5], W=0.1)
    Ad, Bd = discretize_zoh(A_DI, B_DI, 0.1)
    pr = ts.DeniedAreaProblem(Ad=Ad, Bd=Bd, Ts=0.1, Qd=0.1 * np.eye(4), Rd=0.1 * np.eye(2), area={"radius": 4},
                              target={"radius": 2, "center": [0, 0]}, x0=np.array([[10.0], [0], [2], [-5]]), W=0.1)
    np.testing.assert_array_equal(pr.x0, ref.x0)
    np.testing.assert_array_equal(pr.area.shape, np.eye(2))
    assert pr.area.radius == ref.area.radius and pr.target.radius == ref.target.radius
    np.testing.assert_allclose(pr.Ad, ref.Ad, rtol=0, atol=1e-15)
    np.testing.assert_allclose(pr.QD, ref.QD, rtol=0, atol=1e-15)
    with pytest.raises(ts.ConfigError, match="^W: missing required argument$") as err:
        ts.DeniedAreaProblem(A=A_DI, B=B_DI, Ts=0.1, Q=1, R=1, D_p=1, d1=4, d2=2, x0=[10, 0, 2, -5])
    assert err.value.path == ("W",)


def test_a_single_integrator_next_to_a_chain_is_a_position():
    """x0' = x1, x1' = u1, x2' = u2 (scripts/tf_numerics_cases.py's n = 3 model): states 0 and 2 are positions
    (nothing integrates state 2), state 1 is the velocity of state 0."""
    import warnings

    import numpy as np

    from twostage.config.positions import PositionWarning, position_warning, warn_position

    A = np.array([[0, 1, 0], [0, 0, 0], [0, 0, 0.0]])
    B = np.array([[0, 0], [1, 0], [0, 1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error", PositionWarning)
        assert warn_position(A, B, (0, 2)) is None
    msg = position_warning(A, B, (1, 2))
    assert msg is not None and msg.startswith("position: state 1 is not an integrated coordinate") and "x0' = x1" in msg
