"""Short reprs of the problems (issue 21): one line with the dimensions, the positions, the areas with their
centres and radii and the scalars; no arrays, no object addresses. Each repr is checked against the
problem's own attributes (the radii and centres it was built with)."""
from __future__ import annotations

import re

import numpy as np
import pytest

import twostage as ts
from twostage.config import registry
from twostage.sets import Ellipsoid


def _short(text: str) -> None:
    assert "\n" not in text and len(text) < 400, text
    assert "array(" not in text and not re.search(r"0x[0-9a-f]{6,}", text) and "lambda" not in text, text


def test_denied_area_repr_shows_centres_and_radii():
    _, base, _ = registry.build(ts.example("thesis-ch5"))
    area = Ellipsoid([1.0, 2.0], 4.0, [1.0, -0.5])
    target = Ellipsoid(np.eye(2), 1.5, [1.5, -0.5])
    pr = ts.DeniedAreaProblem(A=base.A, B=base.B, Ts=base.Ts, Q=base.Q, R=base.R, D_p=None, d1=None, d2=None,
                              x0=[10, 0, 2, -5], W=0.1, area=area, target=target)
    text = repr(pr)
    _short(text)
    assert text.startswith("DeniedAreaProblem(n=4, m=2, p=2, position=(0, 1), Ts=0.1, ")
    assert "area=r=4 at [1, -0.5], shape diag(1, 2)" in text
    assert "target=r=1.5 at [1.5, -0.5]," in text
    assert "x0=[10, 0, 2, -5]" in text and "W=box 0.1" in text and "Ns_max=30" in text
    # the values shown are the problem's
    assert pr.area.radius == 4.0 and pr.target.center.tolist() == [1.5, -0.5]


def test_time_costly_repr():
    cfg = ts.example("thesis-ch4")
    cfg["areas"] = {"area": {"radius": 4, "center": [0.5, 0]}, "target": {"radius": 1, "shape": [1, 2]}}
    _, pr, _ = registry.build(cfg)
    text = repr(pr)
    _short(text)
    assert text == ("TimeCostlyProblem(n=4, m=2, p=2, position=(0, 1), area=r=4 at [0.5, 0], target=r=1 at [0, 0], "
                    "shape diag(1, 2), x0=[8, -3, 0, 2], t0=3, T=2, time_cost=[0, 200])")
    assert pr.area.center.tolist() == [0.5, 0.0] and pr.t0 == 3.0 and pr.T == 2.0 and pr.x0.tolist() == [8, -3, 0, 2]


def test_quadrotor_repr():
    cfg = ts.example("thesis-ch6")
    cfg["model"] = {"source": "thesis"}          # no identification flights (a few seconds less)
    _, pr, _ = registry.build(cfg)
    text = repr(pr)
    _short(text)
    st = pr.settings
    assert text.startswith(f"QuadrotorDeniedAreaProblem(n={pr.Ad.shape[0]}, m={pr.Bd.shape[1]}, Ts=0.02, "
                           f"Ns={st.Ns}, N={st.N}, ")
    assert f"area=r={st.denied_radius:g} at [0, 0]" in text and f"target=r={st.target_radius:g} at [0, 0]" in text
    assert st.Ns == round(1.5 / 0.02) and "model=thesis" in text


@pytest.mark.parametrize("E, expected", [
    (Ellipsoid(np.eye(3), 2.0), "r=2 at [0, 0, 0]"),
    (Ellipsoid([[2.0, 1.0], [1.0, 2.0]], 1.0, [0.0, -0.0]), "r=1 at [0, 0], shape [[2, 1], [1, 2]]"),
])
def test_ellipsoid_text(E, expected):
    from twostage.reprs import ellipsoid_text

    assert ellipsoid_text(E) == expected
