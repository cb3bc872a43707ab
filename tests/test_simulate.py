"""Monte Carlo simulation of the denied-area controllers on the thesis example (5.61)-(5.63).

Asserted (rates on fixed seeds; loose bounds that a broken controller cannot meet by accident):

* the robust MPC with ``switch_rule="planned"`` succeeds in every trial (uniform and vertex
  perturbations);
* the thesis's rule (Definition 5.2) always reaches the target ((P7) guarantees it) but can switch
  *inside* the denied area even though every sub-problem is solved and confirmed exactly: after the
  planned switching state is reached it keeps going with a plan whose predicted path crosses the
  denied area (nothing in (P-MPC) constrains intermediate states);
* the nominal controller (5.5) fails in a sizeable fraction (Fig. 5.1: about half switch inside);
* recorded data satisfy (5.6) with every ``w_k`` in ``W``; records do not depend on the worker count.
"""
import functools

import numpy as np
import pytest

from twostage import ConfigError
from twostage.defaults import DENIED_CONTROLLER
from twostage.denied import (NominalController, RobustMPCController, SequenceSampler, UniformSampler, VertexSampler,
                             check_record, run_monte_carlo, simulate_trial, summarize, thesis_example, trial_rngs)
from twostage.sets import Polytope


@pytest.fixture(scope="module")
def pr():
    return thesis_example()


PLANNED = functools.partial(RobustMPCController, switch_rule="planned")


# ============================================================================ samplers
def test_uniform_box_sampler(pr):
    s = UniformSampler(pr.W)
    assert s.method == "box"
    a = np.array([s(np.random.default_rng(5), k) for k in range(2000)])
    rng = np.random.default_rng(5)
    b = np.array([s(rng, k) for k in range(3)])
    np.testing.assert_array_equal(a[0], b[0])                 # same generator state -> same draw
    assert np.all(np.abs(a) <= 0.1)
    rng = np.random.default_rng(6)
    c = np.array([s(rng, k) for k in range(4000)])
    assert np.all(np.abs(c.mean(0)) < 4 * 0.2 / np.sqrt(12 * 4000))
    assert np.allclose(c.std(0), 0.2 / np.sqrt(12), rtol=0.05)


@pytest.mark.parametrize("method", ["rejection", "hit-and-run"])
def test_uniform_sampler_general_polytope(method):
    # a simplex containing the origin: its volume centroid is the vertex mean
    V = np.vstack([np.full(4, -0.1), -0.1 + 0.5 * np.eye(4)])
    W = Polytope(V)
    s = UniformSampler(W, method=method, burn_in=100)
    rng = np.random.default_rng(0)
    X = np.array([s(rng, k) for k in range(800)])
    assert np.all(W.contains(X, tol=1e-12))
    # uniform on a simplex: each barycentric coordinate is Beta(1, 4), sd sqrt(4/150) * 0.5 in x
    sd = 0.5 * np.sqrt(4 / 150)
    assert np.all(np.abs(X.mean(0) - V.mean(0)) < 5 * sd / np.sqrt(800))
    assert UniformSampler(W).method == "rejection"


def test_vertex_and_sequence_samplers(pr):
    s = VertexSampler(pr.W)
    rng = np.random.default_rng(1)
    X = np.array([s(rng, k) for k in range(3200)])
    assert np.all(np.abs(np.abs(X) - 0.1) < 1e-15)
    counts = np.unique(X, axis=0, return_counts=True)[1]
    assert len(counts) == 16 and counts.min() > 140
    seq = SequenceSampler(np.zeros((3, 4)), pr.W)
    np.testing.assert_array_equal(seq(None, 2), np.zeros(4))
    with pytest.raises(ConfigError, match="^sequence"):
        seq(None, 3)
    with pytest.raises(ConfigError, match="^sequence: entry 1"):
        SequenceSampler([[0, 0, 0, 0], [0.2, 0, 0, 0]], pr.W)


def test_trial_seeds_do_not_depend_on_the_number_of_trials():
    a = trial_rngs(7, 3)[2]
    b = trial_rngs(7, 10)[2]
    assert np.random.default_rng(a).random() == np.random.default_rng(b).random()


# ============================================================================ trial records
def test_trial_record_satisfies_the_dynamics(pr):
    ctrl = NominalController(pr)
    rec = simulate_trial(pr, None, UniformSampler(pr.W), np.random.default_rng(3), controller=ctrl, index=4)
    assert rec.states.shape == (rec.N + 1, 4) and rec.controls.shape == (rec.N, 2)
    assert rec.perturbations.shape == (rec.N, 4) and rec.index == 4
    assert check_record(pr, rec) <= 1e-9
    assert rec.cost == pytest.approx(pr.realized_cost(rec.states, rec.controls, rec.switch_step))
    assert rec.switch_distance == pytest.approx(np.linalg.norm(rec.states[rec.switch_step, :2]) - 4.0)
    assert rec.success == (rec.switched_outside and rec.target_reached)
    assert rec.near_boundary == (rec.proper_switch and rec.target_reached)
    assert rec.proper_switch == (0 <= rec.switch_distance <= 1.5)   # no margin given: 0.375 d1 = 1.5
    # a tampered record is caught
    bad = simulate_trial(pr, None, UniformSampler(pr.W), np.random.default_rng(3), controller=ctrl)
    bad.perturbations[2, 0] = 0.5
    with pytest.raises(AssertionError):
        check_record(pr, bad)
    with pytest.raises(ConfigError, match="^switch_margin"):
        simulate_trial(pr, None, VertexSampler(pr.W), np.random.default_rng(0), controller=ctrl, switch_margin=0)


def test_monte_carlo_arguments(pr):
    with pytest.raises(ConfigError, match="^n_trials"):
        run_monte_carlo(pr, NominalController, VertexSampler(pr.W), 0)
    with pytest.raises(ConfigError, match="^workers"):
        run_monte_carlo(pr, NominalController, VertexSampler(pr.W), 2, workers=0)
    with pytest.raises(ConfigError, match="^workers"):
        run_monte_carlo(pr, NominalController, VertexSampler(pr.W), 2, workers=1.5)


def test_controller_defaults_are_the_configuration_defaults(pr):
    """RobustMPCController(problem) switches like a configuration without switch_rule: 'planned'."""
    assert DENIED_CONTROLLER["switch_rule"] == "planned"
    assert RobustMPCController(pr, build=False).switch_rule == "planned"
    assert NominalController(pr).feedback is DENIED_CONTROLLER["feedback"]
    with pytest.raises(ConfigError, match="^switch_rule: must be one of planned, definition-5.2"):
        RobustMPCController(pr, switch_rule="definition 5.2", build=False)


# ============================================================================ thesis example
def test_nominal_controller_fails_often(pr):
    """Fig. 5.1: with (5.5) about half of the switching positions are inside the denied area."""
    seen = []
    res = [run_monte_carlo(pr, NominalController, sam, 10, seed=11, progress=lambda d, t, r: seen.append(d))
           for sam in (UniformSampler(pr.W), VertexSampler(pr.W))]
    assert seen == list(range(1, 11)) * 2
    recs = res[0].records + res[1].records
    for r in recs:
        check_record(pr, r)
    fails = sum(not r.success for r in recs)
    inside = sum(not r.switched_outside for r in recs)
    assert fails >= 4 and inside >= 3, (fails, inside)
    assert fails <= 18                     # but not everything: the plan itself is right
    s = summarize(recs)
    assert s["n_trials"] == 20 and s["success_rate"] == pytest.approx(1 - fails / 20)
    assert set(s["switch_step"]) == {19}


def test_robust_mpc_planned_rule_succeeds_in_every_trial(pr):
    for sam in (UniformSampler(pr.W), VertexSampler(pr.W)):   # in this process (the pool: the test below)
        res = run_monte_carlo(pr, PLANNED, sam, 10, seed=21, workers=1)
        for r in res.records:
            check_record(pr, r)
            assert r.success, (sam.describe(), r.index, r.switch_distance, r.terminal_norm, r.switch_reason)
            assert r.switched_outside and 0 <= r.switch_distance <= 1.5
            assert r.switch_reason.startswith("planned switching time")
        s = res.summary
        assert s["success_rate"] == 1.0 and s["proper_switch_rate"] == 1.0 and s["target_rate"] == 1.0
        assert s["outside_rate"] == 1.0
        assert s["false_infeasible"] == 0
        assert s["iterations"]["warm-shift"]["median"] < s["iterations"]["cold"]["median"]
        assert np.isfinite(s["step_ms_median"]) and s["step_ms_max"] >= s["step_ms_median"]


def test_definition_5_2_rule_can_switch_inside_with_exact_solves(pr):
    """The thesis's switching rule, every (P-MPC(Ns)) confirmed: target always reached, but some
    trials switch inside the denied area after a plan whose predicted path crosses it."""
    ctrl = RobustMPCController(pr, switch_rule="definition-5.2")
    sam = VertexSampler(pr.W)
    n_inside = 0
    for i, ss in enumerate(trial_rngs(0, 10)):
        rec = simulate_trial(pr, None, sam, np.random.default_rng(ss), controller=ctrl, index=i)
        check_record(pr, rec)
        assert rec.target_reached                                    # (P7) at the switch guarantees it
        assert rec.false_infeasible == 0
        assert rec.switch_reason.startswith("Definition 5.2: confirmed infeasible at Ns=")
        if not rec.switched_outside:
            n_inside += 1
            assert rec.switch_distance < 0 and not rec.success
            last = ctrl.plans[-2]                                    # the last feasible step's plan
            path = [pr.d_norm(x) for x in last.x_outer]
            assert min(path) < pr.d1 < path[0], path
    assert n_inside >= 1


def test_records_do_not_depend_on_the_worker_count(pr):
    sam = UniformSampler(pr.W)
    one = run_monte_carlo(pr, PLANNED, sam, 3, seed=5, workers=1)
    two = run_monte_carlo(pr, PLANNED, sam, 3, seed=5, workers=2)
    assert [r.index for r in two.records] == [0, 1, 2]
    for a, b in zip(one.records, two.records):
        assert a.same_as(b)                                   # everything but the timings
        np.testing.assert_array_equal(a.states, b.states)
    d = two.to_dict(with_records=True)
    assert d["n_trials"] == 3 and len(d["records"]) == 3
