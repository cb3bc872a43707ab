"""Chapter 4 across the numerical range (issue 18): the adversarial cases of the issue, each solved or
refused in one line, with the wall time.

    python scripts/tf_numerics_cases.py                 # every case
    python scripts/tf_numerics_cases.py n3 chain10      # some

Cases: the thesis problem with ``R = 1e-8``, ``Q = 1e12``, ``t0 = 1e-4`` and the geometry scaled by 1e-6;
``n = 3`` with ``position``; a chain of 10 integrators; mechanical models ``q'' = -K q - 0.2 q' + u``
with ``n = 30, 40, 60`` (``n/2``, 6 and 10 actuated coordinates) and ``n = 30`` with 2 (its gramian is
beyond double precision). Each row: exit (0 solved, 2 refused: ConfigError, 3 SolverError), seconds,
tf, cost, whether tf is proven global, and the first line of the message (for a solve: the check of the
controls, ``cvodes`` or ``expm`` (the exact propagation), and the (EP2) form at tf: ``p4``, ``qc2qp``,
``reduced``, ...).  Small matrices: run with ``OPENBLAS_NUM_THREADS=1`` on a shared machine (see
benchmarks/README.md).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from twostage.config.time_costly import build_time_costly
from twostage.errors import ConfigError, SolverError
from twostage.timecostly import solve_time_costly

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_lq_large import mechanical as lq_mechanical  # noqa: E402


def thesis(**over) -> dict:
    c = {"problem": "time_costly", "dynamics": {"preset": "double_integrator", "dim": 2},
         "weights": {"Q": 1, "R": 1}, "areas": {"D_p": 1, "d1": 4, "d2": 1}, "x0": [8, -3, 0, 2], "t0": 3, "T": 2,
         "time_cost": [0, 200]}
    c.update(over)
    return c


def mechanical(n: int, actuated: int, seed: int) -> dict:
    A, B = lq_mechanical(n, actuated, seed)  # the vehicle of tests/test_lq_large.py (one definition)
    x0 = np.zeros(n)
    x0[:2] = [8, -3]
    return thesis(dynamics={"A": A.tolist(), "B": B.tolist()}, position=[0, 1], x0=x0.tolist())


def chain(n: int = 10) -> dict:
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1
    return thesis(dynamics={"A": A.tolist(), "B": B.tolist()}, position=[0], x0=[8] + [0] * (n - 1))


CASES = {
    "R1e-8": lambda: thesis(weights={"Q": 1, "R": 1e-8}),
    "Q1e12": lambda: thesis(weights={"Q": 1e12, "R": 1}),
    "t0_1e-4": lambda: thesis(t0=1e-4),
    "geometry1e-6": lambda: thesis(areas={"D_p": 1, "d1": 4e-6, "d2": 1e-6}, x0=[8e-6, -3e-6, 0, 2e-6]),
    "n3": lambda: thesis(dynamics={"A": [[0, 1, 0], [0, 0, 0], [0, 0, 0]], "B": [[0, 0], [1, 0], [0, 1]]},
                         position=[0, 2], x0=[8, 0, -3]),
    "chain10": chain,
    "n30": lambda: mechanical(30, 15, 30),
    "n40": lambda: mechanical(40, 6, 40),
    "n60": lambda: mechanical(60, 10, 60),
    "n30_2inputs": lambda: mechanical(30, 2, 30),
}


def main(names: list[str]) -> None:
    print("| case | exit | seconds | tf | cost | global over tf | message |")
    print("|---|---|---|---|---|---|---|")
    for name in names or list(CASES):
        t = time.perf_counter()
        code, tf, cost, proof, msg = 0, "", "", "", ""
        try:
            pr, opts = build_time_costly(CASES[name]())
            res = solve_time_costly(pr, **opts)
            tc = res.tf_certificate
            tf, cost = f"{res.tf:.6f}", f"{res.cost_total:.9g}"
            proof = "proven to 1e-6" if tc["proven"] else "NOT proven: " + tc["reason"]
            ch = res.checks()
            msg = ("checks ok" if ch["ok"] else "CHECK FAILED") + f" ({ch.get('simulation', 'cvodes')})"
            msg += f"; (EP2) {res.solution.path}" + ("" if res.strong_duality else ", not certified at tf")
            msg += f"; {res.timing['ep2_solves']} solves"
        except ConfigError as exc:
            code, msg = 2, str(exc).splitlines()[0]
        except SolverError as exc:
            code, msg = 3, str(exc).splitlines()[0]
        print(f"| {name} | {code} | {time.perf_counter() - t:.1f} | {tf} | {cost} | {proof} | {msg} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
