"""Time of the proven terminal-time search against the fastest mode of A (issue 18).

The vehicle of the issue's reproduction: ``A = [[0, I], [-w^2 I, 0]]`` (an undamped 2-D oscillator of
``w`` rad/s; ``w = 0`` is the double integrator), position-weighted ``Q = diag(1, 1, 1e-3, 1e-3)``, the
target off-centre, ``tf in (1, 4]``, ``phi(t) = t``.  For each ``w`` it prints the search time (the
``search_s`` of the result: bisection plus branch and bound), the (EP2) solves, whether the bracket is
proven to 1e-6 and the reported ``tf`` and cost.  ``--dense K`` also evaluates (EP2) on a uniform grid of
``K`` points (the issue's check: 20 x the old 200-point scan, spacing 0.00075, is ``--dense 4000``) and
prints the best value found there against the reported one.

    python scripts/tf_search_timing.py --omega 0 30 100 200 400
    python scripts/tf_search_timing.py --omega 200 --dense 4000
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from twostage.linear import LTISystem
from twostage.timecostly import TimeCostlyProblem, TimeCostlySolver, solve_time_costly


def problem(omega: float) -> TimeCostlyProblem:
    w2 = omega * omega
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [-w2, 0, 0, 0], [0, -w2, 0, 0]], dtype=float)
    B = np.array([[0, 0], [0, 0], [1, 0], [0, 1]], dtype=float)
    return TimeCostlyProblem(system=LTISystem(A, B), position=[0, 1], Q=[1, 1, 0.001, 0.001], R=1,
                             area={"shape": 1, "radius": 4, "center": [0, 0]},
                             target={"shape": 1, "radius": 0.3, "center": [2.5, 0.5]},
                             x0=[8, -3, 0, 2], t0=1.0, T=3.0, time_cost=[0, 1.0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--omega", type=float, nargs="+", default=[0, 30, 100, 200])
    ap.add_argument("--dense", type=int, default=0, help="also scan (EP2) on this many uniform points")
    args = ap.parse_args()
    print("| omega (rad/s) | search (s) | total (s) | (EP2) solves | proven to 1e-6 | tf | cost | dense best |")
    print("|---|---|---|---|---|---|---|---|")
    for w in args.omega:
        pr = problem(w)
        t = time.perf_counter()
        res = solve_time_costly(pr)
        total = time.perf_counter() - t
        tc = res.tf_certificate
        dense = ""
        if args.dense:
            s = TimeCostlySolver(pr)
            grid = pr.t0 + pr.T * np.arange(1, args.dense + 1) / args.dense
            best = min(s.solve(t).objective for t in grid)
            dense = f"{best:.6f} ({(res.cost_total - best) / best:+.2e})"
        print(f"| {w:g} | {res.timing['search_s']:.1f} | {total:.1f} | {res.timing['ep2_solves']} | "
              f"{'yes' if tc['proven'] else 'NO: ' + tc['reason']} | {res.tf:.6f} | {res.cost_total:.6f} | {dense} |",
              flush=True)


if __name__ == "__main__":
    main()
