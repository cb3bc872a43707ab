"""A free switching time: the optimum of (P) over ``(t0, tf)`` with ``t0 in [a, b]`` (issue 22).

The thesis fixes ``t0`` (Sec. 4.2).  With ``TimeCostlyProblem(t0=(a, b))`` (YAML ``t0: {min: a, max: b}``)
the objective ``F(t0, tf) = J*(t0, tf) + phi(tf - t0)`` is minimised over ``a <= t0 <= b`` and
``tf - t0 in (0, T]``:

1. **The inner stage does not depend on t0.**  Its matrices ``Phi(tau)``, ``Delta(tau)`` are functions of the
   inner duration ``tau = tf - t0`` only, so one grid of ``tau`` serves every ``t0``: the solvers of the
   scan share one cache of the inner-stage factors (:meth:`TimeCostlySolver.share_inner`); only the outer
   stage (4.31)-(4.34), one Hamiltonian exponential per ``t0``, is computed per switching time.
2. **The (t0, tau) map.**  ``t0`` runs over a grid no coarser than the time scales of the outer stage
   (:func:`~twostage.timecostly.tf_bound.mode_resolution` of ``A`` and of the Hamiltonian with ``Q``, at
   least ``t0_points`` points) and ``tau`` over the grid of the fixed-``t0`` search (the fastest mode of
   ``A`` and of the inner Hamiltonian); at each ``t0``, ``J*(t0) = min_tf F`` is the best of the exact
   stationary points (4.45) next to the grid's best local minima.
3. **Refinement.**  Around the best local minima of ``J*(t0)`` on the grid, bounded Brent
   (:func:`scipy.optimize.minimize_scalar`); then the answer at ``t0*`` is solved in full by
   :func:`~twostage.timecostly.solve_time_costly`: bisection, the **proven** branch and bound over ``tf``,
   simulation and checks.

There is no rigorous lower bound over ``t0`` intervals, so the result says **"global over (t0, tf): not
proven"** (``t0_search.proven`` is False, with the reason); ``tf_certificate`` proves ``tf`` global at the
reported ``t0``.
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np
from scipy.optimize import minimize_scalar

from twostage.errors import ConfigError, SolverError
from twostage.linear.lq import hamiltonian_matrix
from twostage.timecostly.problem import TimeCostlyProblem
from twostage.timecostly.tf_bound import MAX_GRID, mode_resolution

__all__ = ["T0_POINTS", "solve_free_t0", "t0_grid", "best_over_tf"]

#: Least number of points of the ``t0`` grid (more when the outer stage's time scales need them).
T0_POINTS = 41
#: Best grid points around which ``J*(t0)`` is refined by Brent.
REFINE = 3
#: Largest ``t0`` grid.
MAX_T0_GRID = 2000


def t0_grid(problem: TimeCostlyProblem, points: int = T0_POINTS) -> np.ndarray:
    """The ``t0`` grid of ``[a, b]``: at least ``points`` points, spacing no coarser than
    :func:`~twostage.timecostly.tf_bound.mode_resolution` of ``A`` and of the outer stage's Hamiltonian."""
    a, b = problem.t0_range
    sysm = problem.system
    # the fastest mode's quarter half-period (mode_resolution without its cap at (b - a) / 32: t0_points sets that)
    h = mode_resolution(sysm.A, hamiltonian_matrix(sysm.A, sysm.B, problem.Q, problem.R), 32.0 * (b - a) + 1.0)
    k = int(max(points, min(math.ceil((b - a) / h) + 1, MAX_T0_GRID)))
    return np.linspace(a, b, k)


def _tau_grid(problem: TimeCostlyProblem) -> np.ndarray:
    """The inner durations of the map (shared by every ``t0``): the resolution of the fastest mode of ``A``
    and of the inner stage's Hamiltonian, as for the initial grid of the fixed-``t0`` branch and bound."""
    sysm = problem.system
    h = mode_resolution(sysm.A, hamiltonian_matrix(sysm.A, sysm.B, np.zeros_like(sysm.A), problem.R), problem.T)
    points = int(min(np.ceil(problem.T / h), MAX_GRID))
    return problem.T * np.arange(1, points + 1) / points


def best_over_tf(problem: TimeCostlyProblem, t0: float, tau: np.ndarray, *, make_solver: Callable,
                 polish: Callable, qc2qp_solver: str, inner: dict | None = None, minima: int = 3) -> dict:
    """``min over tf`` of ``F(t0, tf)`` at one switching time: (EP2) on the grid ``t0 + tau``, then the exact
    stationary point (4.45) next to each of the ``minima`` best local minima of the grid.  ``make_solver`` is
    :class:`~twostage.timecostly.TimeCostlySolver` and ``polish`` its stationary-point refinement (given by
    :func:`~twostage.timecostly.solve_time_costly`, which imports this module).

    Returns
    -------
    dict
        ``t0``, ``tf``, ``cost`` (the best objective found: an upper bound of ``min_tf F(t0, .)``), ``scan``
        (the objective on ``t0 + tau``, NaN where (EP2) failed), ``evaluations`` and ``error`` (None, or why
        no point could be solved).
    """
    out: dict[str, Any] = {"t0": float(t0), "tf": math.nan, "cost": math.inf, "scan": [math.nan] * len(tau),
                           "evaluations": 0, "error": None}
    try:
        solver = make_solver(problem.with_t0(t0), qc2qp_solver=qc2qp_solver)
    except SolverError as exc:
        out["error"] = str(exc)
        return out
    if inner is not None:
        solver.share_inner(inner)
    grid = t0 + tau
    for j, t in enumerate(grid):
        try:
            out["scan"][j] = solver.solve(float(t)).objective
        except SolverError:
            pass
    F = np.array(out["scan"])
    ok = np.flatnonzero(np.isfinite(F))
    if ok.size == 0:
        out["error"] = f"(EP2) failed at every tf of the grid for t0 = {t0:.9g}"
        return out
    loc = [int(i) for i in ok if (i == 0 or not F[i] > F[i - 1]) and (i == len(F) - 1 or not F[i] > F[i + 1])]
    for i in sorted(loc, key=lambda i: F[i])[:minima]:
        t = polish(solver, float(grid[i]))
        s = solver.solve(t)
        if s.objective < out["cost"]:
            out.update(tf=float(t), cost=float(s.objective))
    out["evaluations"] = len(solver._cache)
    return out


def solve_free_t0(problem: TimeCostlyProblem, *, solve: Callable, make_solver: Callable, polish: Callable,
                  t0_points: int = T0_POINTS, qc2qp_solver: str = "CLARABEL", scan_points: int = 200,
                  xtol: float = 1e-7, **options: Any):
    """Solve (P) with a free switching time ``t0 in problem.t0_range`` (see the module docstring).

    Parameters
    ----------
    problem : TimeCostlyProblem with ``t0_range`` set.
    solve, make_solver, polish : the fixed-``t0`` :func:`~twostage.timecostly.solve_time_costly`,
        :class:`~twostage.timecostly.TimeCostlySolver` and its stationary-point refinement (passed in by
        ``solve_time_costly``, the entry point for a free ``t0``: this module does not import the solver).
    t0_points : int >= 3, the least number of points of the ``t0`` grid.
    qc2qp_solver, scan_points : as for :func:`~twostage.timecostly.solve_time_costly` (the ``tau`` grid of
        the map has the fastest modes' resolution; ``scan_points`` applies to the final solve at ``t0*``).
    xtol : the refinement's tolerance on ``t0``, relative to ``b - a``.
    **options : passed to :func:`~twostage.timecostly.solve_time_costly` for the final solve at ``t0*``
        (``tolerance``, ``tf_rtol``, ``tf_budget``).

    Returns
    -------
    TimeCostlyResult
        The full fixed-``t0`` result at ``t0*`` with ``t0_search`` set: ``t0_range``, ``t0``, ``proven``
        (False: no bound over ``t0``), ``reason``, ``grid`` (per scanned ``t0``: the best ``tf`` and cost),
        ``map`` (``tau`` and the objective on the ``(t0, tau)`` grid), ``refined`` (the Brent evaluations),
        ``evaluations`` ((EP2) solves) and ``inner_factors_shared``.
    """
    if problem.t0_range is None:
        raise ConfigError("t0: is fixed (give t0 as a range (min, max) for a free switching time)")
    if isinstance(t0_points, bool) or not isinstance(t0_points, (int, np.integer)) or not 3 <= t0_points <= MAX_T0_GRID:
        raise ConfigError(f"t0_points: must be an integer in [3, {MAX_T0_GRID}], got {t0_points!r}")
    t_start = time.perf_counter()
    a, b = problem.t0_range
    grid = t0_grid(problem, int(t0_points))
    tau = _tau_grid(problem)
    inner: dict = {}
    rows = [best_over_tf(problem, t, tau, make_solver=make_solver, polish=polish, inner=inner,
                            qc2qp_solver=qc2qp_solver) for t in grid]
    costs = np.array([r["cost"] for r in rows])
    if not np.any(np.isfinite(costs)):
        raise SolverError(f"t0: no switching time of the grid over [{a:g}, {b:g}] could be solved; first: "
                          f"{rows[0]['error']}")
    t_scan = time.perf_counter()
    ok = [i for i in range(len(grid)) if np.isfinite(costs[i])]
    loc = [i for i in ok if (i == 0 or not costs[i] > costs[i - 1]) and (i == len(grid) - 1 or not costs[i] > costs[i + 1])]
    refined: list[dict] = []
    memo: dict[float, dict] = {}

    def J(t: float) -> float:
        t = float(min(max(t, a), b))
        if t not in memo:
            memo[t] = best_over_tf(problem, t, tau, make_solver=make_solver, polish=polish, inner=inner,
                            qc2qp_solver=qc2qp_solver)
            refined.append(memo[t])
        return memo[t]["cost"]

    for i in sorted(loc, key=lambda i: costs[i])[:REFINE]:
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        minimize_scalar(J, bounds=(lo, hi), method="bounded", options={"xatol": xtol * (b - a)})
    best = min((r for r in rows + refined if np.isfinite(r["cost"])), key=lambda r: r["cost"])
    t_refine = time.perf_counter()
    result = solve(problem.with_t0(best["t0"]), qc2qp_solver=qc2qp_solver, scan_points=scan_points, **options)
    at_end = best["t0"] in (a, b)
    result.t0_search = {
        "t0_range": [float(a), float(b)], "t0": float(best["t0"]), "at_bound": bool(at_end), "proven": False,
        "reason": ("no lower bound over t0 intervals: a t0 grid at the outer stage's time scales (spacing "
                   f"{grid[1] - grid[0]:.3g}) refined by Brent; tf is proven global at t0* only"),
        "grid": {"t0": [r["t0"] for r in rows], "tf": [r["tf"] for r in rows], "cost": [r["cost"] for r in rows]},
        "map": {"tau": tau.tolist(), "cost": [r["scan"] for r in rows]},
        "refined": [{"t0": r["t0"], "tf": r["tf"], "cost": r["cost"]} for r in refined],
        "evaluations": int(sum(r["evaluations"] for r in rows + refined)),
        "inner_factors_shared": len(inner),
    }
    result.timing = dict(result.timing, t0_scan_s=t_scan - t_start, t0_refine_s=t_refine - t_scan,
                         total_s=time.perf_counter() - t_start)
    return result
