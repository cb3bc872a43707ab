"""Schema parts shared by ``time_costly`` and ``denied_area``: ``dynamics``, ``position``, ``weights``,
``areas``, ``x0``.

The ``dynamics`` section is built into a :class:`~twostage.linear.lti.LTISystem` during the walk and
records ``n``, ``m``, ``p`` (states, inputs, position coordinates) in the walk's context; ``position``
(given, or inferred for the thesis's kinematic form by :func:`twostage.linear.position_indices`) records
``p`` again as its number of indices. The shapes of ``weights.Q`` (``n x n``), ``weights.R``
(``m x m``), ``areas.D_p``, ``areas.area.shape``, ``areas.target.shape`` (``p x p``), the centres
(``p``) and ``x0`` (``n``) refer to them. A matrix of the areas whose own size disagrees with the
indices given in ``position`` is an error naming ``position``.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from twostage.config.schema import MISSING, Choice, Forms, Indices, Integer, Matrix, Number, Section, Vector, reprefix
from twostage.errors import ConfigError
from twostage.linear import is_reachable, position_indices
from twostage.linear.lti import LTISystem, double_integrator
from twostage.sets import Ellipsoid
from twostage.sets.areas import check_stated_size
from twostage.values import as_list, kind_of

__all__ = ["PRESETS", "API_PATHS", "dynamics_spec", "position_spec", "weights_spec", "areas_spec", "x0_spec"]

#: ``dynamics.preset`` names.
PRESETS = ("double_integrator",)

#: API argument names (of the problems, the controllers and the simulation) -> configuration key paths.
API_PATHS = {
    "A": "dynamics.A",
    "B": "dynamics.B",
    "A, B": "dynamics",
    "Ad": "dynamics.Ad",
    "Bd": "dynamics.Bd",
    "Ad, Bd": "dynamics",
    "Qd": "weights.Qd",
    "Rd": "weights.Rd",
    "dim": "dynamics.dim",
    "dynamics": "dynamics",
    "Ts": "dynamics.Ts",
    "Q": "weights.Q",
    "R": "weights.R",
    "x_ref": "weights.x_ref",
    "D_p": "areas.D_p",
    "d1": "areas.d1",
    "d2": "areas.d2",
    "position": "position",
    **{f"{e}{part}": f"areas.{e}{part}" for e in ("area", "target") for part in ("", ".shape", ".radius", ".center")},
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
    ctx.update(n=system.n, m=system.m, p=system.p, system=system, discrete_model=None)


def _b_rows(ctx: dict) -> int | None:
    B = ctx["siblings"].get("B", ctx["siblings"].get("Bd"))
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


def _build_discrete(values: dict, key: str, ctx: dict) -> Any:
    Bd = values["Bd"]
    ctx.update(n=Bd.shape[0], m=Bd.shape[1], p=Bd.shape[0] // 2, system=None,
               discrete_model=(values["Ad"], Bd, values.get("Ts")))
    return dict(values)


def dynamics_spec(*, sampled: bool, discrete: bool = False) -> Forms:
    """The ``dynamics`` section: ``{preset, dim}`` or ``{A, B}`` (plus ``Ts`` when ``sampled``), and with
    ``discrete`` also ``{Ad, Bd, Ts}`` (a discrete model used as given, no zero-order hold).

    The walked value is a dict of the keys given plus ``system`` (the :class:`LTISystem` of a continuous
    model; the discrete form has none).
    """
    common: dict = {}
    if sampled:
        doc = ("sampling time, s: of the zero-order hold (5.2), or of the discrete model Ad, Bd" if discrete else
               "sampling time of the zero-order-hold discretisation (5.2), s")
        common["Ts"] = Number(doc, gt=0, required=True,
                              missing="sampling time" + ("" if discrete else " of the ZOH discretisation (5.2)"))
    preset = Section(
        "a preset model", {
            **common,
            "preset": Choice("the model: double_integrator x_p'' = u (4.1), state x = [x_p; x_v]", choices=PRESETS,
                             required=True, message="unknown preset {shown!r} (known: {known})"),
            "dim": Integer("position dimension p (n = 2p states, m = p inputs)", default=2, ge=2, le=3,
                           messages={"ge": _DIM, "le": _DIM}),
        }, build=_build_preset)
    matrices = Section(
        "x' = A x + B u (4.1)", {
            **common,
            "A": Matrix("state matrix (n x n); the positions: see position", shape=(_b_rows, _b_rows),
                        what=" (dynamics.B has {rows} rows)", required=True),
            "B": Matrix("input matrix (n x m), a list of rows", rows_only=True, required=True,
                        rows_message="must be a list of rows (n x m), e.g. [[0], [1]] for one input"),
        }, order=[*common, "B", "A"], build=_build_matrices)
    forms = {"preset": preset, "matrices": matrices}
    if discrete:
        forms["discrete"] = Section(
            "x_{k+1} = Ad x_k + Bd u_k + w_k (5.6), used as given (no zero-order hold)", {
                **common,
                "Ad": Matrix("discrete state matrix (n x n)", shape=(_b_rows, _b_rows),
                             what=" (dynamics.Bd has {rows} rows)", required=True),
                "Bd": Matrix("discrete input matrix (n x m), a list of rows", rows_only=True, required=True,
                             rows_message="must be a list of rows (n x m), e.g. [[0], [1]] for one input"),
            }, order=[*common, "Bd", "Ad"], build=_build_discrete)
    if discrete:
        empty = "give A and B (continuous), Ad and Bd (discrete) or preset (e.g. preset: double_integrator), with Ts"
    elif sampled:
        empty = "give A and B, or preset (e.g. preset: double_integrator), with Ts"
    else:
        empty = "give either A and B, or preset (e.g. preset: double_integrator)"
    if discrete:
        doc = ("the linear model: x' = A x + B u (4.1), discretised by zero-order hold with Ts (5.2), a preset, or "
               "the discrete Ad, Bd as given")
    elif sampled:
        doc = "the linear model x' = A x + B u (4.1), discretised by zero-order hold with Ts (5.2)"
    else:
        doc = "the linear model x' = A x + B u (4.1)"

    def select(keys: set) -> str:
        if "preset" in keys:
            return "preset"
        return "discrete" if discrete and keys & {"Ad", "Bd"} else "matrices"

    mixed = ("give one form: A and B (continuous), Ad and Bd (discrete) or preset, not several (got {got})"
             if discrete else "")
    return Forms(doc, forms=forms, select=select, empty=empty, common=list(common), mixed=mixed, required=True)


# ----------------------------------------------------------------------------- position
def _record_position(idx: tuple, ctx: dict, explicit: bool) -> None:
    ctx.update(p=len(idx), position=idx, explicit_position=explicit)


def _rekey(err: ConfigError, key: str) -> ConfigError:
    """``position...: x`` (the API's wording) as ``<key>...: x``."""
    if err.path[:1] != ("position",) or key == "position":
        return err
    return ConfigError(key + str(err)[len("position"):])


def _indices(raw: Any, key: str, ctx: dict) -> tuple:
    """The position indices (``raw`` given, or None to infer) of the continuous ``system`` or of the discrete
    model ``(Ad, Bd, Ts)`` in the walk's context, recorded for the sizes of the areas."""
    try:
        model = ctx.get("discrete_model")
        if model is not None:
            # only the denied_area schema has the discrete form; imported here so that the other problem
            # types do not load the denied-area package
            from twostage.denied.layout import discrete_position_indices
            idx = discrete_position_indices(*model, raw)
        else:
            system = ctx["system"]
            idx = position_indices(system.A, system.B, raw)
    except ConfigError as err:
        raise _rekey(err, key) from None
    _record_position(idx, ctx, explicit=raw is not None)
    return idx


def _parse_position(value: Any, key: str, ctx: dict) -> tuple | None:
    if ctx.get("system") is None and ctx.get("discrete_model") is None:
        return None             # checked on its own (a sweep value): the generic checks
    raw = as_list(value)
    if not isinstance(raw, (list, tuple)):
        raise ConfigError(f"{key}: must be a list of state indices (e.g. [0, 1]), got {kind_of(value)}")
    return _indices(raw, key, ctx)


def _infer_position(key: str, ctx: dict) -> Any:
    model = ctx.get("discrete_model")
    if model is not None:
        try:
            reachable = is_reachable(model[0], model[1])
        except ConfigError:          # overflowing entries: the problem reports them, naming Ad, Bd
            reachable = False
        if not reachable:
            return MISSING           # the problem reports the unreachable pair first
    _indices(None, key, ctx)
    return MISSING                   # the problem infers the same indices


def position_spec() -> Indices:
    """Top-level ``position``: the state indices of the position coordinates ``y = C x``.

    Omitted, the indices are inferred only for a model in the thesis's kinematic form (``n = 2p``,
    ``x_p' = x_v``; a discrete model ``{Ad, Bd, Ts}``: its exact zero-order hold,
    :func:`twostage.denied.layout.discrete_position_indices`); otherwise the walk stops with
    ``position: missing: ...`` (asking for them).
    """
    return Indices("indices in x of the position coordinates y = C x (the areas are sets of y); omitted: inferred "
                   "only for the kinematic form x = [x_p; x_v] (n = 2p, x_p' = x_v), else required",
                   bound="n", what="state indices", parser=_parse_position, absent=_infer_position, shown="inferred")


def _same_size_as_position(value: Any, key: str, ctx: dict) -> None:
    """A ``p x p`` matrix of the areas against the indices given in ``position`` (the error names ``position``;
    :func:`twostage.sets.areas.check_stated_size`, the API's check too)."""
    check_stated_size(value, key, ctx.get("p"), bool(ctx.get("explicit_position")))


# ----------------------------------------------------------------------------- weights, areas, x0
def weights_spec(*, sampled: bool, discrete: bool = False, reference: bool = False) -> Section | Forms:
    """``weights: {Q, R}`` (their definiteness is checked by the problem); with ``discrete`` also the
    discrete weights ``{Qd, Rd}`` used as given (a :class:`Forms`); with ``reference`` the optional reference
    state ``x_ref`` of the outer-stage cost."""
    scale = " (Q^D = Ts Q)" if sampled else ""
    continuous = _weights_section(sampled, scale, reference)
    if not discrete:
        return continuous
    keys = {
        "Qd": Matrix("discrete state weight Q^D, symmetric positive semidefinite; " + (
                     "(x - x_ref)^T Q^D (x - x_ref) is measured from x_ref (default the origin of the state)"
                     if reference else "x^T Q^D x is measured from the origin of the state"),
                     shape=("n", "n"), what=" (n = {n} states)", required=True),
        "Rd": Matrix("discrete input weight R^D, symmetric positive definite", shape=("m", "m"),
                     what=" (m = {m} inputs)", required=True),
    }
    if reference:
        keys["x_ref"] = _x_ref_spec(discrete=True)
    given = Section("the discrete weights Q^D, R^D of (5.3), used as given", keys)
    return Forms("cost weights: Q, R (4.10)-(4.11), discretised Q^D = Ts Q, R^D = Ts R, or the discrete Qd, Rd",
                 forms={"continuous": continuous, "discrete": given},
                 select=lambda keys: "discrete" if keys & {"Qd", "Rd"} else "continuous",
                 empty="give Q and R, or the discrete Qd and Rd",
                 mixed="give either Q and R or the discrete Qd and Rd, not both (got {got})",
                 common=("x_ref",) if reference else (), required=True)


def _weights_section(sampled: bool, scale: str, reference: bool = False) -> Section:
    origin = ("; (x - x_ref)^T Q (x - x_ref) is measured from x_ref (default the origin of the state)" if reference
              else "; x^T Q x is measured from the origin of the state, wherever the areas are")
    keys = {
        "Q": Matrix("state weight, symmetric positive semidefinite" + scale + origin, shape=("n", "n"),
                    what=" (n = {n} states)", required=True),
        "R": Matrix("input weight, symmetric positive definite", shape=("m", "m"), what=" (m = {m} inputs)",
                    required=True),
    }
    if reference:
        keys["x_ref"] = _x_ref_spec(discrete=sampled)
    return Section("cost weights (4.10)-(4.11)" + (", discretised Q^D = Ts Q, R^D = Ts R" if sampled else ""),
                   keys, required=True)


def _x_ref_spec(*, discrete: bool) -> Vector:
    """``weights.x_ref``: the reference state of the outer-stage cost (time_costly; denied_area, ``discrete``)."""
    if not discrete:
        doc = ("reference state of the outer-stage cost (x - x_ref)^T Q (x - x_ref), any state: an equilibrium of the "
               "free dynamics (A x_ref = 0, e.g. positions with zero velocities) is solved exactly in x - x_ref, any "
               "other (e.g. a nonzero reference velocity) exactly as an affine LQ about the cheapest steady state; "
               "default: the origin")
    else:
        doc = ("reference state of the outer stage's cost (x_k - x_ref)^T Q^D (x_k - x_ref), any state, wherever Q^D "
               "enters ((EP5), (P-MPC), (P8), the feedback (5.27), the realised cost): exact, about the discrete "
               "steady state nearest x_ref; needs controller.solver: ipopt for robust_mpc (the batched solver "
               "refuses it); default: the origin")
    return Vector(doc, size="n", what=" (n = {n} states)")


def _build_ellipsoid(values: dict, key: str, ctx: dict) -> Ellipsoid:
    shape = values.get("shape", np.eye(ctx["p"]))
    try:
        return Ellipsoid(shape, values["radius"], values.get("center"), dim=ctx["p"], name=key)
    except ConfigError as err:
        raise reprefix(err, API_PATHS) from None


def _ellipsoid_spec(doc: str, name: str) -> Section:
    return Section(doc, {
        "shape": Matrix("S of (y - c)^T S (y - c) <= r^2, symmetric positive definite (p x p)",
                        shape=("p", "p"), what=" (p = {p} position coordinates)", precheck=_same_size_as_position,
                        shown="identity"),
        "radius": Number(f"r, the radius of the {name}", gt=0, required=True),
        "center": Vector(f"c, the centre of the {name} (p numbers)", size="p",
                         what=" (one per position coordinate, p = {p})", shown="origin"),
    }, build=_build_ellipsoid, required=True)


def areas_spec(*, area: str, ellipsoids: bool = True) -> Forms | Section:
    """``areas``: the concentric shorthand ``{D_p, d1, d2}`` (the area ``|y|_D_p <= d1``, the target
    ``|y|_D_p <= d2``) or two ellipsoids ``{area: {shape, radius, center}, target: {...}}``.

    The walked value of the ellipsoid form is ``{"area": Ellipsoid, "target": Ellipsoid}`` (the target
    inside the area is checked by the problem); of the shorthand, ``{"D_p", "d1", "d2"}``. With
    ``ellipsoids=False`` only the shorthand (a section).
    """
    shorthand = Section(f"the {area} |y|_D_p <= d1 and the target |y|_D_p <= d2 (4.4)-(4.7), y = C x", {
        "D_p": Matrix("shape of both areas, symmetric positive definite (p x p)", shape=("p", "p"),
                      what=" (p = {p} position coordinates)", precheck=_same_size_as_position, required=True),
        "d1": Number(f"radius of the {area}", gt=0, enforce=False, required=True),
        "d2": Number("radius of the target, d2 < d1", gt=0, enforce=False, required=True),
    }, required=True)
    if not ellipsoids:
        return shorthand
    ellipsoids = Section(f"the {area} and the target as ellipsoids {{y : (y - c)^T S (y - c) <= r^2}}, y = C x", {
        "area": _ellipsoid_spec(f"the {area} (the switching state lies on its boundary)", area),
        "target": _ellipsoid_spec("the target, inside the area", "target"),
    })
    return Forms(f"the {area} and the target: the concentric shorthand D_p, d1, d2 or two ellipsoids area, target",
                 forms={"shorthand": shorthand, "ellipsoids": ellipsoids},
                 select=lambda keys: "ellipsoids" if keys & {"area", "target"} else "shorthand",
                 empty="give D_p, d1, d2 (the concentric shorthand) or area and target (ellipsoids)",
                 mixed="give either D_p, d1, d2 (the concentric shorthand) or area and target, not both (got {got})",
                 required=True)


def x0_spec(*, area: str) -> Vector:
    return Vector(f"initial state (n numbers), outside the {area}", size="n", what=" (n = {n} states)",
                  required=True)
