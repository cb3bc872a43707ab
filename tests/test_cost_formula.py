"""Issue 21: the documented cost of (P) (docs/concepts.md, with its factor 1/2) recomputed from the returned
trajectory of thesis-ch4 (Q = I, R = I): outer = 1/2 int_0^t0 (x'Qx + u'Ru) dt, inner = 1/2 int_t0^tf u'Ru dt,
by Simpson's rule on the returned samples (an independent quadrature of the reported controls and states)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import simpson

import twostage as ts


@pytest.fixture(scope="module")
def ch4():
    return ts.solve("thesis-ch4").to_dict()


def test_cost_terms_follow_the_documented_formula(ch4):
    tr = ch4["trajectory"]
    t, x, u = (np.asarray(tr[k], dtype=float) for k in ("t", "x", "u"))
    t0 = ch4["t0"]
    k0 = int(np.argmin(np.abs(t - t0)))
    assert t[k0] == pytest.approx(t0, abs=1e-12)
    outer = 0.5 * simpson(np.sum(x[:k0 + 1] ** 2, axis=1) + np.sum(u[:k0 + 1] ** 2, axis=1), x=t[:k0 + 1])
    inner = 0.5 * simpson(np.sum(u[k0:] ** 2, axis=1), x=t[k0:])
    terms = ch4["cost_terms"]
    assert outer == pytest.approx(terms["outer"], rel=1e-4)
    assert inner == pytest.approx(terms["inner"], rel=1e-4)
    # phi(t) = 200 t of the example, and the total is the sum of the three terms
    assert terms["time"] == pytest.approx(200.0 * (ch4["tf"] - t0), rel=1e-12)
    assert ch4["cost_total"] == pytest.approx(terms["outer"] + terms["inner"] + terms["time"], rel=1e-12)
