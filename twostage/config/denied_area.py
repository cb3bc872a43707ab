"""``problem: denied_area`` (thesis Chapter 5): the schema and the builder.

::

    problem: denied_area
    dynamics: {A: matrix, B: list of rows, Ts: number}   # continuous (4.1); ZOH (5.2) with Ts
                                 # or {preset: double_integrator, dim: 2 | 3, Ts: number}; n = 4 or 6
                                 # or {Ad: matrix, Bd: list of rows, Ts: number}: discrete, used as given
    position: [i, j]             # indices in x of the positions y = C x (p = 2 or 3); inferred only for the
                                 # kinematic form x = [x_p; x_v] (a discrete model: its exact ZOH), else required
    weights: {Q: matrix (n x n, PSD), R: matrix (m x m, PD)}   # Q^D = Ts Q, R^D = Ts R
                                 # or {Qd: matrix, Rd: matrix}: the discrete Q^D, R^D as given
                                 # optional x_ref: [n numbers]: the cost |x_k - x_ref|^2_Q^D (default 0)
    areas: {D_p: matrix (p x p, PD), d1: number, d2: number}   # denied |y|_D_p <= d1, target <= d2
    # or areas: {area: {shape, radius, center}, target: {shape, radius, center}}   # (y - c)^T S (y - c) <= r^2
    x0: [n numbers]              # outside the denied area
    perturbation:                # the polytope W of (5.7); exactly one of
      box: 0.1                   #   [-0.1, 0.1]^n (or a list of n half-widths)
      # G: list of rows, g: list #   {w : G w <= g}
      # vertices: list of rows   #   convex hull of the rows
    controller:
      type: robust_mpc           # robust_mpc (Section 5.4) | robust_plan ((P8)) | nominal ((5.5), (EP5))
      Ns_max: 30                 # largest switching time (default 30)
      inner_steps: 5             # N - Ns (default 5)
      Ns: 19                     # nominal / robust_plan only: fixed switching time (default: best plan)
      switch_rule: planned       # robust_mpc only: planned (default) | definition-5.2
      solver: fast               # robust_mpc only: fast (default, batched interior point) | ipopt
      feedback: true             # nominal only: (5.5a) with the measured state (default) or open loop
    simulation:                  # optional
      trials: 100                # Monte Carlo trials per run (default 100)
      seed: 0                    # trial i uses SeedSequence(seed).spawn(trials)[i] (default 0)
      sampler: uniform           # uniform | vertex | both (one Monte Carlo per sampler)
      switch_margin: 1.5         # near boundary: d1 <= |x_s,p|_D_p <= d1 + margin (default 0.375 d1)
      workers: 1                 # worker processes (default 1)
      compare_nominal: false     # also run the nominal controller on the same seeds (Fig. 5.1)
      nominal_Ns: 19             # its switching time (default: best (EP5) plan); needs compare_nominal
      compare_rules: false       # robust_mpc: also run the other switching rule (Fig. 5.9)

An ellipsoid's ``shape`` defaults to the identity and its ``center`` to the origin; the target must lie
inside the area (checked exactly). The outer-stage cost ``(x - x_ref)^T Q (x - x_ref)`` is measured from
``weights.x_ref`` (default the origin of the state), wherever the areas are (``robust_mpc`` with ``x_ref``
needs ``solver: ipopt``).

A ``sweep`` section makes the configuration a campaign (``twostage sweep``, :mod:`twostage.campaign`).
``twostage schema denied_area`` prints every key with its type, default and meaning.
"""
from __future__ import annotations

import os
from typing import Any, Mapping

import numpy as np

from twostage.config.common import API_PATHS, areas_spec, dynamics_spec, position_spec, weights_spec, x0_spec
from twostage.config.loader import load_config
from twostage.config.schema import (Const, Either, Flag, Integer, Matrix, Number, Opaque, Schema, Section, Vector,
                                    When, check_problem, reprefix)
from twostage.defaults import CHOICES, DENIED_CONTROLLER, DENIED_SIMULATION, PMPC_SOLVER, RELATIVE_SWITCH_MARGIN
from twostage.denied import DeniedAreaProblem
from twostage.errors import ConfigError
from twostage.options import option_spec
from twostage.sets import Polytope

__all__ = ["NAME", "SCHEMA", "CONTROLLERS", "SAMPLERS", "build_denied_area"]

NAME = "denied_area"
#: ``controller.type`` names.
CONTROLLERS = CHOICES["controller_type"]
#: ``simulation.sampler`` names.
SAMPLERS = CHOICES["sampler"]

_AREA = "denied area"


def _check_rows(M: np.ndarray, key: str, ctx: dict) -> None:
    n = ctx.get("n")
    if n is not None and M.shape[1] != n:
        raise ConfigError(f"{key}: rows must have n = {n} entries, got {M.shape[1]}")


def _g_size(ctx: dict) -> int | None:
    G = ctx["siblings"].get("G")
    return None if G is None else G.shape[0]


_g_size.text = "one per row of G"  # type: ignore[attr-defined]


def _build_W(values: dict, key: str, ctx: dict) -> Polytope:
    """``perturbation`` -> :class:`~twostage.sets.Polytope` (origin/target checks come with the problem)."""
    n = ctx["n"]
    if "box" in values:
        h = values["box"]
        h = np.full(n, h) if np.ndim(h) == 0 else h
        if np.any(h <= 0):
            raise ConfigError(f"perturbation.box: half-widths must be positive, got {h.tolist()}")
    try:
        if "box" in values:
            return Polytope.box(h)
        if "vertices" in values:
            return Polytope(values["vertices"])
        return Polytope.from_halfspaces(values["G"], values["g"])
    except ConfigError as err:      # the set's argument names (vertices, G, g, half_widths) as key paths
        raise reprefix(err, API_PATHS) from None


def _check_n(dyn: dict, key: str, ctx: dict) -> None:
    """At least 4 states (p = 2 or 3 positions and more)."""
    n = ctx["n"]
    if n < 4:
        where = "dynamics.dim" if "preset" in dyn else "dynamics.Ad" if "Ad" in dyn else "dynamics.A"
        raise ConfigError(f"{where}: the state dimension must be 2p with p = 2 or 3 (n = 4 or 6), got n = {n}")




_dynamics = dynamics_spec(sampled=True, discrete=True)
_dynamics.check = _check_n

SCHEMA = Schema(NAME, "thesis Chapter 5: reach a target inside a denied area under bounded perturbations "
                      "(robust MPC, Monte Carlo)", Section(
    "a denied_area configuration", {
        "problem": Const(NAME, "the problem type", required=True),
        "dynamics": _dynamics,
        "position": position_spec(),
        "weights": weights_spec(sampled=True, discrete=True, reference=True),
        "areas": areas_spec(area=_AREA),
        "x0": x0_spec(area=_AREA),
        "perturbation": Section("the polytope W of (5.7) that every w_k lies in; exactly one form", {
            "box": Either("W = [-h, h]^n: one half-width h for every state, or n of them",
                          alternatives=[Number("", gt=0, enforce=False),
                                        Vector("", size="n", what=" (n = {n} states; or one number)")],
                          fallback=1),
            "G": Matrix("W = {w : G w <= g}: rows of n entries", check=_check_rows),
            "g": Vector("right-hand side, one entry per row of G", size=_g_size,
                        what=" (one per row of perturbation.G)"),
            "vertices": Matrix("W = convex hull of these rows (n entries each)", check=_check_rows),
        }, exactly_one=[("box",), ("G", "g"), ("vertices",)],
            exactly_one_message="give exactly one of box, G and g, or vertices (got {got})",
            group_hint="G and g go together", build=_build_W, required=True),
        "controller": Section("the controller of every trial", {
            "type": option_spec("controller_type", "robust_mpc (Section 5.4) | robust_plan ((P8), planned once) | "
                                "nominal ((5.5), (EP5))", required=True),
            "Ns_max": option_spec("Ns_max", "largest switching time Ns (steps)", default=DENIED_CONTROLLER["Ns_max"]),
            "inner_steps": option_spec("inner_steps", "inner-stage steps N - Ns",
                                       default=DENIED_CONTROLLER["inner_steps"]),
            "Ns": Integer("fixed switching time (default: the best plan's)", ge=1,
                          when=When("type", ("nominal", "robust_plan"),
                                    "only for type nominal or robust_plan (robust_mpc chooses Ns* at every step)")),
            "switch_rule": option_spec("switch_rule", "when the outer stage ends: planned (the plan's Ns* is reached, "
                                       "a safeguard beyond the thesis) | definition-5.2 (no Ns feasible any more)",
                                       default=DENIED_CONTROLLER["switch_rule"],
                                  when=When("type", ("robust_mpc",), "only for type robust_mpc, not {value}")),
            "solver": option_spec("pmpc_solver", "the (P-MPC(Ns)) solver: ipopt (IPOPT throughout) | fast (batched "
                                  "interior point, IPOPT with the confirmation as fallback; the same decisions)",
                             shown=PMPC_SOLVER,     # not filled in: the study records the default it uses
                             when=When("type", ("robust_mpc",), "only for type robust_mpc, not {value}")),
            "feedback": Flag("(5.5a) with the measured state (true) or open loop (false)",
                             default=DENIED_CONTROLLER["feedback"],
                             when=When("type", ("nominal",), "only for type nominal, not {value}")),
        }, required=True),
        "simulation": Section("the Monte Carlo (optional)", {
            "trials": option_spec("trials", "trials per run", default=DENIED_SIMULATION["trials"]),
            "seed": option_spec("seed", "trial i uses numpy SeedSequence(seed).spawn(trials)[i]",
                                default=DENIED_SIMULATION["seed"]),
            "sampler": option_spec("sampler", "the perturbations: uniform in W | uniform over its vertices | both "
                                   "(one run each)", default=DENIED_SIMULATION["sampler"]),
            "switch_margin": Number("near-boundary switch (the thesis's criterion; success needs only outside + "
                                    "target): d1 <= |x_s,p|_D_p <= d1 + switch_margin, absolute when given",
                                    gt=0, default=DENIED_SIMULATION["switch_margin"],
                                    shown=f"{RELATIVE_SWITCH_MARGIN:g} d1"),
            "workers": option_spec("workers", "worker processes (the records do not depend on it)",
                                   default=DENIED_SIMULATION["workers"]),
            "compare_nominal": Flag("also run the nominal controller on the same seeds (Fig. 5.1)",
                                    default=DENIED_SIMULATION["compare_nominal"]),
            "nominal_Ns": Integer("the nominal controller's switching time (default: the best (EP5) plan's)", ge=1,
                                  when=When("compare_nominal", (True,), "only with compare_nominal: true")),
            "compare_rules": Flag("robust_mpc: also run the other switching rule on the same seeds (Fig. 5.9)",
                                  default=DENIED_SIMULATION["compare_rules"]),
        }),
        "sweep": Opaque("a campaign over this configuration: run it with 'twostage sweep' (docs/campaigns.md)",
                        listed=False),
    }))


def _check_Ns(problem: DeniedAreaProblem, Ns: int, key: str, ctype: str) -> None:
    """A fixed switching time must be a valid horizon of the problem."""
    lo = problem.c if ctype == "nominal" else min(problem.horizons)
    if not lo <= Ns <= problem.Ns_max:
        why = " (controllability index; (EP5) needs Ns >= it)" if ctype == "nominal" else ""
        raise ConfigError(f"{key}: must be between {lo}{why} and controller.Ns_max = {problem.Ns_max}, got {Ns}")
    if ctype == "robust_plan" and Ns not in problem.horizons:
        raise ConfigError(f"{key}: {Ns} is not a candidate horizon (positions not all reachable in {Ns} steps)")


def build_denied_area(cfg: Mapping | str | os.PathLike) -> tuple[DeniedAreaProblem, dict]:
    """Configuration (mapping or YAML path) -> ``(DeniedAreaProblem, run settings)``.

    Parameters
    ----------
    cfg : mapping, str or path
        A ``denied_area`` configuration without a ``sweep`` section.

    Returns
    -------
    problem : DeniedAreaProblem
    settings : dict
        ``{"controller": {type, Ns_max, inner_steps, [Ns], [switch_rule], [solver], [feedback]}, "simulation":
        {trials, seed, sampler, switch_margin, workers, compare_nominal, [nominal_Ns], compare_rules}}``
        with every default filled in except ``solver`` (present only when given; the study takes
        :data:`twostage.defaults.PMPC_SOLVER` and records it); ``switch_margin`` is None when not given (the
        study then takes 0.375 x the area radius, :func:`twostage.denied.simulation.default_switch_margin`).

    Raises
    ------
    ConfigError
        One line starting with the key path (DeniedAreaProblem's argument-named errors are re-prefixed).
    """
    cfg = load_config(cfg)
    check_problem(cfg, [NAME])
    if "sweep" in cfg:
        raise ConfigError("sweep: this is a campaign (a swept denied_area configuration); run it with "
                          "'twostage sweep', or remove the sweep section to solve the base configuration")
    v = SCHEMA.walk(cfg)
    dyn, Ts = v["dynamics"], v["dynamics"]["Ts"]
    weights, areas, W = v["weights"], v["areas"], v["perturbation"]
    controller, simulation = v["controller"], v["simulation"]
    ctype = controller["type"]
    if simulation["compare_nominal"] and ctype == "nominal":
        raise ConfigError("simulation.compare_nominal: the controller is already nominal")
    if simulation["compare_rules"] and ctype != "robust_mpc":
        raise ConfigError(f"simulation.compare_rules: only for controller type robust_mpc, not {ctype}")
    extra = {}
    if "Ad" in dyn:                                    # a discrete model, used as given
        A = B = None
        extra.update(Ad=dyn["Ad"], Bd=dyn["Bd"])
    else:
        A, B = dyn["system"].A, dyn["system"].B
    Q, R = weights.get("Q"), weights.get("R")
    if "Qd" in weights:                                # the discrete weights, used as given
        extra.update(Qd=weights["Qd"], Rd=weights["Rd"])
    if "position" in v:
        extra["position"] = v["position"]
    if "x_ref" in weights:
        extra["x_ref"] = weights["x_ref"]
    if "area" in areas:                                # the ellipsoids, each with its shape and centre
        extra.update(area=areas["area"], target=areas["target"])
    try:
        problem = DeniedAreaProblem(A=A, B=B, Ts=Ts, Q=Q, R=R, D_p=areas.get("D_p"), d1=areas.get("d1"),
                                    d2=areas.get("d2"), x0=v["x0"], W=W, Ns_max=controller["Ns_max"],
                                    inner_steps=controller["inner_steps"], **extra)
    except ConfigError as err:
        raise reprefix(err, API_PATHS) from None
    if "Ns" in controller:
        _check_Ns(problem, controller["Ns"], "controller.Ns", ctype)
    if "nominal_Ns" in simulation:
        _check_Ns(problem, simulation["nominal_Ns"], "simulation.nominal_Ns", "nominal")
    n = problem.n
    if simulation["sampler"] in ("uniform", "both") and problem.W.affine_dim < n:
        raise ConfigError(f"perturbation: W has no interior (dimension {problem.W.affine_dim} < n = {n}); uniform "
                          "sampling is undefined (use simulation.sampler: vertex)")
    return problem, {"controller": controller, "simulation": simulation}


def overrides(options: dict, given: Mapping[str, Any]) -> dict:
    """The command line's ``--trials/--seed/--workers`` (and the API's ``scheduler``) over the settings.

    Parameters
    ----------
    options : dict
        The settings of :func:`build_denied_area`.
    given : mapping
        ``trials``, ``seed``, ``workers``, ``scheduler`` (None or absent: not given).

    Returns
    -------
    dict
        New settings; ``simulation`` updated, ``scheduler`` at the top level when given.
    """
    sim = dict(options["simulation"])
    sim.update({k: given[k] for k in ("trials", "seed", "workers") if given.get(k) is not None})
    out = dict(options, simulation=sim)
    if given.get("scheduler") is not None:
        out["scheduler"] = given["scheduler"]
    return out
