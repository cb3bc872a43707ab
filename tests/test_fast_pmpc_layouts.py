"""Every layout takes the fast path (issue 20): the layouts of benchmarks/layouts/*.yaml, one trial each on a short
horizon, solver fast vs solver ipopt: the same decisions (switch step, reason, outcome, Ns* at every step) and at
least 80 % of the sub-problems answered by the batch (the first step's multistart included)."""
from __future__ import annotations

from pathlib import Path

import pytest

from twostage import api

LAYOUTS = Path(__file__).resolve().parents[1] / "benchmarks" / "layouts"
#: (file, Ns_max, inner_steps) - short horizons: seconds per layout
CASES = [("offcentre-target-discrete", 20, 5), ("velocity-first-offcentre", 20, 5), ("3d-ellipsoids-polytope", 14, 4)]


def _run(name: str, Ns_max: int, inner: int, solver: str):
    cfg = api.load_config(LAYOUTS / f"{name}.yaml")
    cfg["controller"].update(Ns_max=Ns_max, inner_steps=inner, solver=solver)
    cfg["simulation"] = dict(cfg.get("simulation", {}), trials=1, seed=0, sampler="uniform")
    res = api.solve(cfg)
    run = res.runs[0]
    return run.mc.records[0]


@pytest.mark.parametrize("name,Ns_max,inner", CASES)
def test_layout_fast_path_agrees_with_ipopt(name, Ns_max, inner):
    fast = _run(name, Ns_max, inner, "fast")
    ref = _run(name, Ns_max, inner, "ipopt")
    assert fast.error == "" and ref.error == ""
    assert (fast.switch_step, fast.switch_reason, fast.success, fast.switched_outside, fast.target_reached) == \
        (ref.switch_step, ref.switch_reason, ref.success, ref.switched_outside, ref.target_reached)
    assert fast.Ns_star == ref.Ns_star
    total = sum(fast.solve_outcomes.values())
    assert fast.solve_outcomes.get("fast", 0) >= 0.8 * total, fast.solve_outcomes
    assert fast.solver_backend in ("c", "numpy")


def test_warm_starts_near_the_switch_converge_on_the_batch():
    """Near the switch the separating direction moves between steps, so the previous step's multipliers
    belong to another active set: the Mehrotra corrector then made the direction an ascent direction of
    the merit and the method stalled (4-9 fallbacks to IPOPT per trial of this layout, 30-160 ms steps).
    With the safeguard (the plain centred direction) and the cold-multiplier retry, every sub-problem
    after the first step is the batch's, and at the last three steps before the switch every value is
    the one IPOPT's warm-started path finds from the same state (to 1e-6; the same local minimum: the
    direction ``r_s`` makes the sub-problem nonconvex, and both paths follow the previous step's)."""
    import numpy as np

    from twostage import denied
    from twostage.bench import _pmpc_problem

    pr, rule, _ = _pmpc_problem(LAYOUTS / "offcentre-target-discrete.yaml")
    ctrl = denied.RobustMPCController(pr, switch_rule=rule, solver="fast")
    for seed in (1, 2, 0):
        rec = denied.simulate_trial(pr, lambda _p: ctrl, denied.UniformSampler(pr.W), np.random.default_rng(seed))
        assert rec.success and ctrl.fallbacks == 0, (seed, rec.solve_outcomes)
    ipo = denied.RobustMPCController(pr, switch_rule=rule, solver="ipopt")
    ref = denied.simulate_trial(pr, lambda _p: ipo, denied.UniformSampler(pr.W), np.random.default_rng(0))
    s = rec.switch_step
    assert ref.switch_step == s and ref.Ns_star == rec.Ns_star
    for j in (s - 3, s - 2, s - 1):
        np.testing.assert_allclose(rec.states[j], ref.states[j], atol=1e-6)
        fast = {e["Ns"]: e for e in ctrl.solves[j]}
        slow = {e["Ns"]: e for e in ipo.solves[j]}
        assert {e["outcome"] for e in fast.values()} == {"fast"} and len(fast) >= 10
        assert set(slow) == set(fast)
        for Ns, e in fast.items():
            assert slow[Ns]["feasible"] and e["feasible"]
            assert e["value"] == pytest.approx(slow[Ns]["value"], rel=1e-6), (j, Ns)
