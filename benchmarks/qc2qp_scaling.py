"""QC2QP time and memory against n (issue 17): ``python benchmarks/qc2qp_scaling.py [n ...]``.

The instance of the issue: ``Q0 = (A + A^T) / 2`` with ``A`` standard normal (seed 0), ``b0`` standard normal,
``|z| <= 1`` and ``|z - 0.3 u| <= sqrt(0.59)`` (``u = 1 / sqrt(n)``).  Each n runs in a fresh process, so the peak
resident memory (``ru_maxrss`` of the child) is that solve's alone (the import of the package included).  Prints a
markdown table: n, the (SD) path, wall and CPU time of ``solve_qc2qp`` (CPU time is the fairer number on a
loaded machine), peak memory, the verdict of the verifier, value.
"""
from __future__ import annotations

import json
import resource
import subprocess
import sys

CHILD = r"""
import json, sys, time
import numpy as np
from twostage.qc2qp import solve_qc2qp
n = int(sys.argv[1])
rng = np.random.default_rng(0)
A = rng.normal(size=(n, n))
Q0, b0, I = (A + A.T) / 2, rng.normal(size=n), np.eye(n)
t, c = time.perf_counter(), time.process_time()
r = solve_qc2qp(Q0, b0, I, np.zeros(n), -1.0, I, -0.3 * np.ones(n) / np.sqrt(n), -0.5)
dt, dc = time.perf_counter() - t, time.process_time() - c
print(json.dumps({"n": n, "seconds": dt, "cpu_seconds": dc, "certified": bool(r.strong_duality), "value": r.value,
                  "path": r.property_details.get("sdp_solver"), "method": r.method}))
"""


def run(n: int) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    out = subprocess.run([sys.executable, "-c", CHILD, str(n)], capture_output=True, text=True, check=True)
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    rec["peak_mb"] = max(peak, before) / 1024.0  # the largest child so far: sizes run in increasing order
    return rec


def main(argv=None) -> int:
    sizes = [int(a) for a in (argv if argv is not None else sys.argv[1:])] or [2, 5, 10, 20, 50, 100, 200, 400]
    print("| n | (SD) path | recovery | wall (s) | CPU (s) | peak memory (MB) | certified | value |")
    print("|---:|---|---|---:|---:|---:|---|---:|")
    for n in sorted(sizes):
        r = run(n)
        print(f"| {n} | {r['path']} | {r['method']} | {r['seconds']:.3f} | {r['cpu_seconds']:.3f} | {r['peak_mb']:.0f} | "
              f"{'yes' if r['certified'] else 'no'} | {r['value']:.6f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
