"""Issue 12 on the denied area: honest outcome labels and discrete models.

* ``success`` = switched outside the denied area AND reached the target; the thesis's "sufficiently
  close to the boundary" is ``near_boundary`` (rate ``near_boundary_rate``), its margin absolute when
  given, otherwise 0.375 x the area radius (1.5 for the thesis's d1 = 4).  The flags are recomputed
  here from the recorded states.
* A discrete model ``(Ad, Bd)`` with discrete weights ``(Qd, Rd)`` is used as given: the ZOH of the
  thesis model, computed here independently (Van Loan block exponential), with ``Qd = Ts Q``,
  ``Rd = Ts R`` reproduces the continuous problem's trials (same seeds) to rounding.
"""
from __future__ import annotations

import functools

import numpy as np
import pytest
import scipy.linalg as sla

from twostage import ConfigError
from twostage.denied import (DeniedAreaProblem, NominalController, RobustMPCController, VertexSampler,
                             run_monte_carlo, simulate_trial, summarize, thesis_example, trial_rngs)
from twostage.denied.simulation import default_switch_margin

PLANNED = functools.partial(RobustMPCController, switch_rule="planned")


def thesis_data(d1=4.0, d2=2.0):
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    return dict(A=A, B=B, Ts=0.1, Q=np.eye(4), R=np.eye(2), D_p=np.eye(2), d1=d1, d2=d2,
                x0=[10.0, 0.0, 2.0, -5.0], W=0.1)


def van_loan_zoh(A, B, Ts):
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = sla.expm(M * Ts)
    return E[:n, :n], E[:n, n:]


def flags(pr, rec, margin):
    """The outcome flags recomputed from the recorded states."""
    X = rec.states
    dist = float(np.sqrt(X[rec.switch_step, :2] @ pr.D_p @ X[rec.switch_step, :2])) - pr.d1
    term = float(np.sqrt(X[-1, :2] @ pr.D_p @ X[-1, :2]))
    outside, target, near = dist >= 0, term <= pr.d2, 0 <= dist <= margin
    return {"success": outside and target, "near_boundary": near and target, "proper_switch": near,
            "switched_outside": outside, "target_reached": target}


# ============================================================================ labels
def test_default_margin_is_relative_to_the_area():
    assert default_switch_margin(thesis_example()) == 1.5
    assert default_switch_margin(DeniedAreaProblem(**thesis_data(d1=3.0, d2=1.5))) == pytest.approx(1.125)


@pytest.mark.parametrize("margin", [None, 0.2, 50.0])
def test_flags_follow_their_definitions(margin):
    pr = DeniedAreaProblem(**thesis_data(d1=3.0, d2=1.5))
    ctrl = NominalController(pr)
    used = 0.375 * 3.0 if margin is None else margin
    recs = [simulate_trial(pr, None, VertexSampler(pr.W), np.random.default_rng(ss), controller=ctrl,
                           switch_margin=margin, index=i) for i, ss in enumerate(trial_rngs(3, 6))]
    for rec in recs:
        got = {k: getattr(rec, k) for k in ("success", "near_boundary", "proper_switch", "switched_outside",
                                            "target_reached")}
        assert got == flags(pr, rec, used), rec.index
    s = summarize(recs)
    assert s["success_rate"] == sum(r.switched_outside and r.target_reached for r in recs) / 6
    assert s["near_boundary_rate"] == sum(r.proper_switch and r.target_reached for r in recs) / 6
    if margin == 50.0:          # a margin wider than every switching distance: the two rates agree
        assert s["near_boundary_rate"] == s["success_rate"]


def test_success_does_not_need_the_near_boundary_margin():
    """Every trial switched outside and reached the target: success 100 % whatever the margin."""
    pr = thesis_example()
    res = run_monte_carlo(pr, PLANNED, VertexSampler(pr.W), 3, seed=21, switch_margin=1e-3)
    assert all(r.switched_outside and r.target_reached for r in res.records)
    assert res.summary["success_rate"] == 1.0
    assert res.summary["near_boundary_rate"] == sum(0 <= r.switch_distance <= 1e-3 for r in res.records) / 3


# ============================================================================ discrete models
@pytest.fixture(scope="module")
def pair():
    data = thesis_data()
    cont = DeniedAreaProblem(**data)
    Ad, Bd = van_loan_zoh(data["A"], data["B"], data["Ts"])
    disc = DeniedAreaProblem(A=None, B=None, Ts=data["Ts"], Q=None, R=None, D_p=data["D_p"], d1=data["d1"],
                             d2=data["d2"], x0=data["x0"], W=data["W"], Ad=Ad, Bd=Bd, Qd=data["Ts"] * data["Q"],
                             Rd=data["Ts"] * data["R"])
    return cont, disc, Ad, Bd


def test_discrete_model_is_used_as_given(pair):
    cont, disc, Ad, Bd = pair
    np.testing.assert_array_equal(disc.Ad, Ad)
    np.testing.assert_array_equal(disc.Bd, Bd)
    np.testing.assert_allclose(cont.Ad, Ad, atol=1e-14)
    np.testing.assert_allclose(cont.Bd, Bd, atol=1e-14)
    np.testing.assert_array_equal(disc.QD, 0.1 * np.eye(4))
    np.testing.assert_array_equal(disc.RD, 0.1 * np.eye(2))
    d = disc.to_dict()
    assert d["A"] is None and d["B"] is None and d["Q"] is None and d["R"] is None
    assert d["Qd"] == (0.1 * np.eye(4)).tolist() and d["Ad"] == Ad.tolist()
    assert "Qd" not in cont.to_dict()
    assert disc.horizons == cont.horizons and disc.c == cont.c
    # the discrete model with the continuous weights Q, R (then Q^D = Ts Q as for a ZOH model)
    mixed = DeniedAreaProblem(A=None, B=None, Ts=0.1, Q=np.eye(4), R=np.eye(2), D_p=np.eye(2), d1=4.0, d2=2.0,
                              x0=[10.0, 0.0, 2.0, -5.0], W=0.1, Ad=Ad, Bd=Bd)
    np.testing.assert_allclose(mixed.QD, 0.1 * np.eye(4), rtol=1e-15)


def test_zoh_of_the_thesis_model_reproduces_the_continuous_trials(pair):
    cont, disc, _, _ = pair
    pc, pd_ = cont.best_nominal_plan(), disc.best_nominal_plan()
    assert pc.Ns == pd_.Ns and pc.value == pytest.approx(pd_.value, rel=1e-9)
    np.testing.assert_allclose(pd_.r_Ns, pc.r_Ns, atol=1e-8)
    runs = [run_monte_carlo(pr, PLANNED, VertexSampler(pr.W), 3, seed=5) for pr in (cont, disc)]
    for rc, rd in zip(runs[0].records, runs[1].records):
        assert (rc.switch_step, rc.N, rc.success, rc.near_boundary) == (rd.switch_step, rd.N, rd.success,
                                                                        rd.near_boundary)
        np.testing.assert_allclose(rd.states, rc.states, atol=1e-8)
        np.testing.assert_allclose(rd.controls, rc.controls, atol=1e-8)
        np.testing.assert_array_equal(rd.perturbations, rc.perturbations)       # same seeds
        assert rd.cost == pytest.approx(rc.cost, rel=1e-9)
        res = rd.states[1:] - rd.states[:-1] @ disc.Ad.T - rd.controls @ disc.Bd.T - rd.perturbations
        assert np.max(np.abs(res)) <= 1e-12


@pytest.mark.parametrize("kwargs, start", [
    (dict(A=np.zeros((4, 4)), Ad=np.eye(4), Bd=np.zeros((4, 2))), "Ad: give either"),
    (dict(A=None, B=None, Ad=np.eye(4)), "Bd: the discrete model needs both"),
    (dict(A=None, B=None, Bd=np.zeros((4, 2))), "Ad: the discrete model needs both"),
    (dict(A=None, B=None, Ad=np.eye(4), Bd=np.zeros((3, 2))), "Bd: expected 4 rows to match Ad"),
    (dict(A=None, B=None, Ad=np.eye(4), Bd=np.zeros((4, 2))), "Ad, Bd: the pair must be reachable"),
    (dict(Q=None, R=None, Qd=np.eye(4)), "Rd: the discrete weights need both"),
    (dict(Qd=np.eye(4), Rd=np.eye(2)), "Qd: give either"),
    (dict(Q=None, R=None, Qd=np.eye(4), Rd=-np.eye(2)), "Rd"),
])
def test_bad_discrete_keywords_are_one_line(kwargs, start):
    data = dict(thesis_data(), **kwargs)
    with pytest.raises(ConfigError) as exc:
        DeniedAreaProblem(**data)
    msg = str(exc.value)
    assert msg.startswith(start) and "\n" not in msg, msg
