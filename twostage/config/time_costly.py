"""``problem: time_costly`` (thesis Chapter 4): the schema and the builder.

::

    problem: time_costly
    dynamics: {A: matrix, B: list of rows}   # or {preset: double_integrator, dim: 2 | 3}
    position: [i, j]             # indices in x of the positions y = C x (inferred for x = [x_p; x_v] only)
    weights: {Q: matrix (n x n, PSD), R: matrix (m x m, PD), x_ref: [n numbers]}   # x_ref optional (default 0)
    areas: {D_p: matrix (p x p, PD), d1: number, d2: number}   # d1 > d2 > 0, both centred at the origin
    # or areas: {area: {shape, radius, center}, target: {shape, radius, center}}   # (y - c)^T S (y - c) <= r^2
    x0: [n numbers]              # outside the time-costly area
    t0: number                   # switching time; or {min: a, max: b}: free in [a, b] (optimum over (t0, tf))
    T: number                    # maximal inner-stage duration, tf in (t0, t0 + T]
    time_cost: [c0, c1, ...]     # phi(t) = c0 + c1 t + ..., strictly increasing
    solver:                      # optional
      tolerance: 1.0e-4          # bisection stopping rule epsilon
      scan_points: 200           # least points of the initial grid of (t0, t0 + T]
      tf_rtol: 1.0e-6            # the proof that tf is global: best - lower bound <= tf_rtol |best|
      tf_budget: 20000           # (EP2) solves the branch and bound may add
      qc2qp: CLARABEL            # or SCS
      t0_points: 41              # free t0 only: least points of the t0 grid

Matrices may be written as a list of rows, a number ``s`` (``s I``) or a flat list (a diagonal). An
ellipsoid's ``shape`` defaults to the identity and its ``center`` to the origin; the target must lie
inside the area. The outer-stage cost ``(x - x_ref)^T Q (x - x_ref)`` is measured from ``weights.x_ref``
(default the origin of the state), wherever the areas are: put ``x_ref`` where the outer stage should pull
(any state; :mod:`twostage.timecostly.reference`).
``twostage schema time_costly`` prints every key with its type, default and meaning.
"""
from __future__ import annotations

import os
from typing import Mapping

from twostage.config.common import API_PATHS, areas_spec, dynamics_spec, position_spec, weights_spec, x0_spec
from twostage.config.loader import load_config
from twostage.config.schema import Const, Either, Integer, Number, Schema, Section, Vector, check_problem, reprefix
from twostage.defaults import CHOICES, TIME_COSTLY_SOLVER
from twostage.errors import ConfigError
from twostage.options import option_spec
from twostage.timecostly import TimeCost, TimeCostlyProblem
from twostage.timecostly.free_t0 import MAX_T0_GRID, T0_POINTS
from twostage.timecostly.tf_bound import TF_BUDGET, TF_RTOL

__all__ = ["NAME", "SCHEMA", "QC2QP_SOLVERS", "build_time_costly"]

NAME = "time_costly"
#: Conic solvers of the QC2QP relaxation (``solver.qc2qp``).
QC2QP_SOLVERS = CHOICES["qc2qp_solver"]

_AREA = "time-costly area"

SCHEMA = Schema(NAME, "thesis Chapter 4: reach a target inside a time-costly area (optimal terminal time)", Section(
    "a time_costly configuration", {
        "problem": Const(NAME, "the problem type", required=True),
        "dynamics": dynamics_spec(sampled=False),
        "position": position_spec(),
        "weights": weights_spec(sampled=False, reference=True),
        "areas": areas_spec(area=_AREA),
        "x0": x0_spec(area=_AREA),
        "t0": Either("switching time (s): a number (fixed), or {min, max} (free in [min, max]: the optimum over "
                     "(t0, tf), twostage.timecostly.free_t0)", alternatives=[
                         Number("fixed switching time (s)", gt=0, enforce=False),
                         Section("a free switching time", {
                             "min": Number("earliest switching time (s)", gt=0, enforce=False, required=True),
                             "max": Number("latest switching time (s), > min", gt=0, enforce=False, required=True)})],
                     fallback=0, required=True),
        "T": Number("maximal inner-stage duration: tf in (t0, t0 + T]", gt=0, enforce=False, required=True),
        "time_cost": Vector("phi(t) = c0 + c1 t + ... (ascending powers), strictly increasing on [0, T] (4.12)",
                            required=True),
        "solver": Section("the terminal-time search (optional; only the keys given are passed on)", {
            "tolerance": option_spec("tolerance", "bisection stopping rule epsilon (Section 4.3.3)",
                                     default=TIME_COSTLY_SOLVER["tolerance"]),
            "scan_points": option_spec("scan_points", "least points of the initial grid of (t0, t0 + T] (more when "
                                       "the fastest mode of A needs them)", default=TIME_COSTLY_SOLVER["scan_points"]),
            "qc2qp": option_spec("qc2qp_solver", "conic solver of the QC2QP relaxation (P4-1)",
                                 default=TIME_COSTLY_SOLVER["qc2qp_solver"], field="qc2qp_solver"),
            "tf_rtol": option_spec("tf_rtol", "relative precision of the proof that tf is global (branch and bound)",
                                   default=TF_RTOL),
            "tf_budget": option_spec("tf_budget", "(EP2) solves the branch and bound over tf may add to the initial "
                                     "grid", default=TF_BUDGET),
            "t0_points": Integer("least points of the t0 grid (free t0 only; more when the outer stage's time "
                                 "scales need them)", ge=3, le=MAX_T0_GRID, default=T0_POINTS),
        }, fill_defaults=False),
    }))


def build_time_costly(cfg: Mapping | str | os.PathLike) -> tuple[TimeCostlyProblem, dict]:
    """Configuration (mapping or YAML path) -> ``(TimeCostlyProblem, solve options)``.

    Parameters
    ----------
    cfg : mapping, str or path
        A ``time_costly`` configuration.

    Returns
    -------
    problem : TimeCostlyProblem
    options : dict
        Keyword arguments of :func:`twostage.timecostly.solve_time_costly`: only those the
        configuration's ``solver`` section sets (``tolerance``, ``scan_points``, ``qc2qp_solver``, ``tf_rtol``, ``tf_budget``).

    Raises
    ------
    ConfigError
        One line starting with the key path (the problem's argument-named errors are re-prefixed).
    """
    cfg = load_config(cfg)
    check_problem(cfg, [NAME])
    v = SCHEMA.walk(cfg)
    dyn, weights, areas = v["dynamics"], v["weights"], v["areas"]
    solver = v.get("solver", {})
    fields = SCHEMA.root.keys["solver"].keys
    options = {fields[k].field or k: val for k, val in solver.items()}
    extra = {"position": v["position"]} if "position" in v else {}
    if "x_ref" in weights:
        extra["x_ref"] = weights["x_ref"]
    try:
        time_cost = TimeCost.polynomial(v["time_cost"], "time_cost")
        problem = TimeCostlyProblem(system=dyn["system"], Q=weights["Q"], R=weights["R"], **areas, x0=v["x0"],
                                    t0=v["t0"], T=v["T"], time_cost=time_cost, **extra)
    except ConfigError as err:
        raise reprefix(err, API_PATHS) from None
    return problem, options
