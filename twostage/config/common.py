"""Schema parts shared by ``time_costly`` and ``denied_area``: ``dynamics``, ``weights``, ``areas``, ``x0``.

The ``dynamics`` section is built into a :class:`~twostage.linear.lti.LTISystem` during the walk and
records ``n``, ``m``, ``p`` (states, inputs, position coordinates) in the walk's context: the shapes
of ``weights.Q`` (``n x n``), ``weights.R`` (``m x m``), ``areas.D_p`` (``p x p``) and ``x0`` (``n``)
refer to them.
"""
from __future__ import annotations

from typing import Any

from twostage.config.schema import Forms, Integer, Matrix, Number, Section, Choice, Vector, reprefix
from twostage.errors import ConfigError
from twostage.linear.lti import LTISystem, double_integrator

__all__ = ["PRESETS", "API_PATHS", "dynamics_spec", "weights_spec", "areas_spec", "x0_spec"]

#: ``dynamics.preset`` names.
PRESETS = ("double_integrator",)

#: API argument names (of the problems, the controllers and the simulation) -> configuration key paths.
API_PATHS = {
    "A": "dynamics.A",
    "B": "dynamics.B",
    "A, B": "dynamics",
    "dim": "dynamics.dim",
    "dynamics": "dynamics",
    "Ts": "dynamics.Ts",
    "Q": "weights.Q",
    "R": "weights.R",
    "D_p": "areas.D_p",
    "d1": "areas.d1",
    "d2": "areas.d2",
    "x0": "x0",
    "t0": "t0",
    "T": "T",
    "time_cost": "time_cost",
    "tolerance": "solver.tolerance",
    "scan_points": "solver.scan_points",
    "W": "perturbation",
    "G, g": "perturbation",
    "G": "perturbation.G",
    "g": "perturbation.g",
    "vertices": "perturbation.vertices",
    "half_widths": "perturbation.box",
    "Ns_max": "controller.Ns_max",
    "inner_steps": "controller.inner_steps",
    "Ns": "controller.Ns",
    "switch_rule": "controller.switch_rule",
    "switch_margin": "simulation.switch_margin",
    "n_trials": "simulation.trials",
    "workers": "simulation.workers",
}


def _record_sizes(system: LTISystem, ctx: dict) -> None:
    ctx.update(n=system.n, m=system.m, p=system.p, system=system)


def _b_rows(ctx: dict) -> int | None:
    B = ctx["siblings"].get("B")
    return None if B is None else B.shape[0]


_b_rows.text = "n"  # type: ignore[attr-defined]


_DIM = "must be 2 or 3 (position dimension), got {x}"


def _build_preset(values: dict, key: str, ctx: dict) -> Any:
    system = double_integrator(values["dim"])
    _record_sizes(system, ctx)
    return dict(values, system=system)


def _build_matrices(values: dict, key: str, ctx: dict) -> Any:
    try:
        system = LTISystem(values["A"], values["B"])
    except ConfigError as err:
        raise reprefix(err, API_PATHS) from None
    _record_sizes(system, ctx)
    return dict(values, system=system)


def dynamics_spec(*, sampled: bool) -> Forms:
    """The ``dynamics`` section: ``{preset, dim}`` or ``{A, B}`` (plus ``Ts`` when ``sampled``).

    The walked value is a dict of the keys given plus ``system`` (the :class:`LTISystem`).
    """
    common: dict = {}
    if sampled:
        common["Ts"] = Number("sampling time of the zero-order-hold discretisation (5.2), s", gt=0, required=True,
                              missing="sampling time of the ZOH discretisation (5.2)")
    preset = Section(
        "a preset model", {
            **common,
            "preset": Choice("the model: double_integrator x_p'' = u (4.1), state x = [x_p; x_v]", choices=PRESETS,
                             required=True, message="unknown preset {shown!r} (known: {known})"),
            "dim": Integer("position dimension p (n = 2p states, m = p inputs)", default=2, ge=2, le=3,
                           messages={"ge": _DIM, "le": _DIM}),
        }, build=_build_preset)
    matrices = Section(
        "x' = A x + B u (4.1), position block first", {
            **common,
            "A": Matrix("state matrix (n x n), n = 2p, position block first", shape=(_b_rows, _b_rows),
                        what=" (dynamics.B has {rows} rows)", required=True),
            "B": Matrix("input matrix (n x m), a list of rows", rows_only=True, required=True,
                        rows_message="must be a list of rows (n x m), e.g. [[0], [1]] for one input"),
        }, order=[*common, "B", "A"], build=_build_matrices)
    empty = ("give A and B, or preset (e.g. preset: double_integrator), with Ts" if sampled else
             "give either A and B, or preset (e.g. preset: double_integrator)")
    doc = ("the linear model x' = A x + B u (4.1), discretised by zero-order hold with Ts (5.2)" if sampled else
           "the linear model x' = A x + B u (4.1)")
    return Forms(doc, forms={"preset": preset, "matrices": matrices},
                 select=lambda keys: "preset" if "preset" in keys else "matrices", empty=empty, common=list(common),
                 required=True)


def weights_spec(*, sampled: bool) -> Section:
    """``weights: {Q, R}`` (their definiteness is checked by the problem)."""
    scale = " (Q^D = Ts Q)" if sampled else ""
    return Section("cost weights (4.10)-(4.11)" + (", discretised Q^D = Ts Q, R^D = Ts R" if sampled else ""), {
        "Q": Matrix("state weight, symmetric positive semidefinite" + scale, shape=("n", "n"),
                    what=" (n = {n} states)", required=True),
        "R": Matrix("input weight, symmetric positive definite", shape=("m", "m"), what=" (m = {m} inputs)",
                    required=True),
    }, required=True)


def areas_spec(*, area: str) -> Section:
    """``areas: {D_p, d1, d2}``: the area ``|x_p|_D_p <= d1`` and the target ``|x_p|_D_p <= d2``."""
    return Section(f"the {area} |x_p|_D_p <= d1 and the target |x_p|_D_p <= d2 (4.4)-(4.7)", {
        "D_p": Matrix("shape of both areas, symmetric positive definite (p x p)", shape=("p", "p"),
                      what=" (p = {p} position coordinates)", required=True),
        "d1": Number(f"radius of the {area}", gt=0, enforce=False, required=True),
        "d2": Number("radius of the target, d2 < d1", gt=0, enforce=False, required=True),
    }, required=True)


def x0_spec(*, area: str) -> Vector:
    return Vector(f"initial state (n numbers), outside the {area}", size="n", what=" (n = {n} states)",
                  required=True)
