"""Every layout takes the fast path (issue 20): the layouts of benchmarks/layouts/*.yaml, one trial each on a short
horizon, solver fast vs solver ipopt: the same decisions (switch step, reason, outcome, Ns* at every step) and at
least 80 % of the sub-problems answered by the batch (the first step is IPOPT by design)."""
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
