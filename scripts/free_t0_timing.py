"""A free switching time against the same number of fixed-t0 solves (issue 22), on thesis-ch4 with t0 in [1, 6].

    python scripts/free_t0_timing.py [--t0-points N] [--fixed K]

Prints the free-t0 solve's wall time, t0*, tf*, cost and the number of switching times it evaluated, then the
wall time of ``K`` full fixed-t0 solves (``solve_time_costly`` with the example's solver settings, one per
evaluated t0, evenly chosen; default: all of them) and the ratio of the two per switching time.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from twostage.config.time_costly import build_time_costly
from twostage.examples import example_path
from twostage.config.loader import load_config
from twostage.timecostly import solve_time_costly


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t0-points", type=int, default=41)
    ap.add_argument("--fixed", type=int, default=0, help="fixed-t0 solves to time (0: one per evaluated t0)")
    args = ap.parse_args()
    cfg = load_config(example_path("thesis-ch4"))
    cfg["t0"] = {"min": 1, "max": 6}
    cfg.setdefault("solver", {})["t0_points"] = args.t0_points
    pr, opts = build_time_costly(cfg)
    t = time.perf_counter()
    res = solve_time_costly(pr, **opts)
    wall = time.perf_counter() - t
    ts = res.t0_search
    t0s = list(ts["grid"]["t0"]) + [r["t0"] for r in ts["refined"]]
    print(f"free t0 in [1, 6]: {wall:.1f} s; t0* = {res.problem.t0:.6f}, tf* = {res.tf:.6f}, cost {res.cost_total:.6f}; "
          f"{len(t0s)} switching times evaluated ({len(ts['grid']['t0'])} grid + {len(ts['refined'])} Brent), "
          f"{ts['evaluations']} (EP2) solves, {ts['inner_factors_shared']} shared inner-stage factors")
    k = len(t0s) if args.fixed <= 0 else min(args.fixed, len(t0s))
    pick = [t0s[i] for i in np.linspace(0, len(t0s) - 1, k).round().astype(int)]
    opts = {key: val for key, val in opts.items() if key != "t0_points"}
    t = time.perf_counter()
    for t0 in pick:
        solve_time_costly(pr.with_t0(t0), **opts)
    fixed = time.perf_counter() - t
    per = fixed / k
    print(f"{k} fixed-t0 solves: {fixed:.1f} s ({per:.2f} s each); the same number as evaluated: "
          f"{per * len(t0s):.1f} s, {per * len(t0s) / wall:.1f}x the free-t0 solve")


if __name__ == "__main__":
    main()
