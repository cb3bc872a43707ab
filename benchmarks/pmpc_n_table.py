"""Build time and step time of the robust MPC (solver fast) against the state dimension n (issue 20).

``python benchmarks/pmpc_n_table.py 4 8 12 16 20 24`` runs each n in its own process (peak RSS per n) and
prints one markdown row per n: a planar double integrator plus n - 4 first-order states coupled into the
velocities (the model of tests/test_sets_zonotope_shadows.py), a box W, Ns_max = 30, one trial (seed 0).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def one(n: int) -> dict:
    import resource
    import time

    import numpy as np

    from twostage import denied

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_sets_zonotope_shadows import coupled_vehicle

    t0 = time.perf_counter()
    pr = coupled_vehicle(n, 30)        # the vehicle of tests/test_sets_zonotope_shadows.py (one definition)
    t_prob = time.perf_counter() - t0
    t0 = time.perf_counter()
    c = denied.RobustMPCController(pr, switch_rule="planned", solver="fast", build=False)
    c.solver.build_all()
    t_ctrl = time.perf_counter() - t0
    t0 = time.perf_counter()
    rec = denied.simulate_trial(pr, lambda _p: c, denied.UniformSampler(pr.W), np.random.default_rng(0))
    t_trial = time.perf_counter() - t0
    S = c.solver
    outer = [t for k, t in enumerate(c.step_times) if k < (rec.switch_step or len(c.step_times))]
    oc = rec.solve_outcomes
    return dict(n=n, nz=S.nz, m=S.m, problem_s=t_prob, controller_s=t_ctrl, trial_s=t_trial,
                batch_median_ms=1e3 * float(np.median(S.batch_times)), median_ms=1e3 * float(np.median(outer)),
                worst_ms=1e3 * max(outer), fast=oc.get("fast", 0), all=sum(oc.values()), fallbacks=int(c.fallbacks),
                backend=c.solver_backend, switch=rec.switch_step,
                rss_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6)


def main(argv: list[str]) -> int:
    if argv[:1] == ["--one"]:
        print(json.dumps(one(int(argv[1]))))
        return 0
    print("| n | nz | m | problem build [s] | controller build [s] | trial [s] | batch median [ms] | median step [ms] "
          "| worst step [ms] | fast / all | fallbacks | backend | switch step | peak RSS [GB] |")
    print("|" + "---|" * 14)
    for n in map(int, argv or ["4", "8", "12", "16", "20", "24"]):
        out = subprocess.run([sys.executable, __file__, "--one", str(n)], capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"| {r['n']} | {r['nz']} | {r['m']} | {r['problem_s']:.2f} | {r['controller_s']:.1f} | {r['trial_s']:.2f} "
              f"| {r['batch_median_ms']:.1f} | {r['median_ms']:.1f} | {r['worst_ms']:.1f} | {r['fast']}/{r['all']} "
              f"| {r['fallbacks']} | {r['backend']} | {r['switch']} | {r['rss_gb']:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
