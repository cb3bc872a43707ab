"""YAML configuration files -> problem objects (no solving, no output).

A configuration is a mapping whose ``problem`` key selects a builder from
:data:`BUILDERS`; each builder turns the rest of the mapping into a problem object
and a dict of keyword options for its solve function. Every error is a
:class:`twostage.ConfigError` with a one-line message that starts with the full key
path (``weights.R: must be positive definite ...``).

Matrices may be written three ways: a list of rows (a full matrix), a number ``s``
(``s * I`` of the size the context requires) or a flat list (a diagonal matrix).
Vectors are flat lists.

``time_costly`` keys (Chapter 4)::

    problem: time_costly
    dynamics: {A: matrix, B: list of rows}   # or {preset: double_integrator, dim: 2 | 3}
    weights: {Q: matrix (n x n, PSD), R: matrix (m x m, PD)}
    areas: {D_p: matrix (p x p, PD), d1: number, d2: number}   # d1 > d2 > 0
    x0: [n numbers]              # outside the time-costly area
    t0: number                   # switching time
    T: number                    # maximal inner-stage duration, tf in (t0, t0 + T]
    time_cost: [c0, c1, ...]     # phi(t) = c0 + c1 t + ..., strictly increasing
    solver:                      # optional
      tolerance: 1.0e-4          # bisection stopping rule epsilon
      scan_points: 200           # global scan of (t0, t0 + T]
      qc2qp: CLARABEL            # or SCS

``denied_area`` keys (Chapter 5; every section but ``simulation`` is required)::

    problem: denied_area
    dynamics: {A: matrix, B: list of rows, Ts: number}   # continuous (4.1); ZOH (5.2) with Ts
                                 # or {preset: double_integrator, dim: 2 | 3, Ts: number}; n = 4 or 6
    weights: {Q: matrix (n x n, PSD), R: matrix (m x m, PD)}   # Q^D = Ts Q, R^D = Ts R
    areas: {D_p: matrix (p x p, PD), d1: number, d2: number}   # denied |x_p|_D_p <= d1, target <= d2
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
      feedback: true             # nominal only: (5.5a) with the measured state (default) or open loop
    simulation:                  # optional
      trials: 100                # Monte Carlo trials per run (default 100)
      seed: 0                    # trial i uses SeedSequence(seed).spawn(trials)[i] (default 0)
      sampler: uniform           # uniform | vertex | both (one Monte Carlo per sampler)
      switch_margin: 1.5         # proper switch: d1 <= |x_s,p|_D_p <= d1 + margin (default 1.5)
      workers: 1                 # worker processes (default 1)
      compare_nominal: false     # also run the nominal controller on the same seeds (Fig. 5.1)
      nominal_Ns: 19             # its switching time (default: best (EP5) plan); needs compare_nominal
      compare_rules: false       # robust_mpc: also run the other switching rule (Fig. 5.9)

The builder returns the :class:`~twostage.denied.core.DeniedAreaProblem` and the run settings
(:func:`build_denied_area`).
"""
from __future__ import annotations

import difflib
import os
import re
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np
import yaml

from twostage.errors import ConfigError
from twostage.values import (_as_list, _choice, _flag, _is_number, _kind, _section, check_keys,
                             parse_int, parse_matrix, parse_number, parse_vector)

__all__ = [
    "BUILDERS",
    "build",
    "build_time_costly",
    "build_denied_area",
    "denied_problem_to_dict",
    "load_config",
    "parse_matrix",
    "parse_vector",
    "parse_number",
    "problem_name",
    "problem_to_dict",
]


#: Upper limits of the counts (a larger value is an error naming the key, not a hang or a crash).
MAX_SCAN_POINTS = 100_000
MAX_STEPS = 1000          # controller.Ns_max, controller.inner_steps
MAX_TRIALS = 1_000_000
MAX_WORKERS = 1024


# ----------------------------------------------------------------------------- loading
class _Loader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys and reads ``1e-4`` as a float (YAML 1.2)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def _construct_mapping(loader: _Loader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, "found an unhashable key", key_node.start_mark
            ) from None
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first on line {seen[key] + 1})", key_node.start_mark
            )
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _yaml_error_text(err: yaml.YAMLError) -> str:
    """One line from a PyYAML error: the problem and where it is."""
    problem = getattr(err, "problem", None) or str(err).splitlines()[0]
    mark = getattr(err, "problem_mark", None)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    return f"{problem}{where}"


def load_config(source: str | os.PathLike | Mapping | Any) -> dict:
    """Read a configuration: a YAML file path, a ``Traversable`` resource, or a mapping.

    A mapping is returned as a shallow ``dict`` copy. Unreadable or missing files,
    YAML syntax errors and a top level that is not a mapping raise
    :class:`twostage.ConfigError` naming the file.
    """
    if isinstance(source, Mapping):
        return dict(source)
    if isinstance(source, (str, os.PathLike)):
        resource: Any = Path(source)
    elif hasattr(source, "read_text"):
        resource = source
    else:
        raise ConfigError(f"config: expected a file path or a mapping, got {type(source).__name__}")
    label = str(resource)
    try:
        text = resource.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{label}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{label}: is a directory, not a YAML file") from None
    except (OSError, UnicodeDecodeError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        raise ConfigError(f"{label}: cannot read file: {reason}") from None
    try:
        data = yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
    except yaml.YAMLError as err:
        raise ConfigError(f"{label}: invalid YAML: {_yaml_error_text(err)}") from None
    if data is None:
        raise ConfigError(f"{label}: the file is empty (expected a mapping of keys such as 'problem: ...')")
    if not isinstance(data, dict):
        raise ConfigError(f"{label}: the top level must be a mapping of keys, got {_kind(data)}")
    return data


def _reprefixed(err: ConfigError, paths: Mapping[str, str]) -> ConfigError:
    """Rewrite a ``"name: problem"`` message from the API to ``"key.path: problem"``."""
    msg = str(err)
    head, sep, rest = msg.partition(":")
    if sep and head in paths:
        return ConfigError(f"{paths[head]}{sep}{rest}")
    return ConfigError(msg)


# ----------------------------------------------------------------------------- problem dispatch
def problem_name(cfg: Mapping, known: Iterable[str]) -> str:
    """The ``problem`` key of ``cfg``, checked against the ``known`` problem types."""
    known = list(known)
    if "problem" not in cfg:
        raise ConfigError(f"problem: missing required key (one of: {', '.join(known)})")
    name = cfg["problem"]
    if not isinstance(name, str):
        raise ConfigError(f"problem: must be a problem name (one of: {', '.join(known)}), got {_kind(name)}")
    if name not in known:
        close = difflib.get_close_matches(name, known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"problem: unknown problem type {name!r} (known: {', '.join(known)}){hint}")
    return name


# ----------------------------------------------------------------------------- time_costly
_TC_TOP_REQUIRED = ("problem", "dynamics", "weights", "areas", "x0", "t0", "T", "time_cost")
_TC_TOP_OPTIONAL = ("solver",)
_PRESETS = ("double_integrator",)
_QC2QP_SOLVERS = ("CLARABEL", "SCS")

#: API argument names of :class:`~twostage.timecostly.core.TimeCostlyProblem` -> YAML key paths.
_TC_PATHS = {
    "Q": "weights.Q",
    "R": "weights.R",
    "D_p": "areas.D_p",
    "d1": "areas.d1",
    "d2": "areas.d2",
    "x0": "x0",
    "t0": "t0",
    "T": "T",
    "time_cost": "time_cost",
    "A": "dynamics.A",
    "B": "dynamics.B",
    "A, B": "dynamics",
    "dim": "dynamics.dim",
    "dynamics": "dynamics",
    "tolerance": "solver.tolerance",
    "scan_points": "solver.scan_points",
}


def _build_dynamics(cfg: Any):
    """``dynamics`` section -> :class:`~twostage.linear.lti.LTISystem`."""
    from twostage.linear.lti import LTISystem, double_integrator

    sec = _section(cfg, "dynamics")
    if "preset" in sec:
        check_keys(sec, "dynamics", ["preset"], ["dim"])
        preset = sec["preset"]
        if preset not in _PRESETS:
            shown = preset if isinstance(preset, str) else _kind(preset)
            raise ConfigError(f"dynamics.preset: unknown preset {shown!r} (known: {', '.join(_PRESETS)})")
        dim = parse_int(sec.get("dim", 2), "dynamics.dim")
        if dim not in (2, 3):
            raise ConfigError(f"dynamics.dim: must be 2 or 3 (position dimension), got {dim}")
        return double_integrator(dim)
    if not sec:
        raise ConfigError("dynamics: give either A and B, or preset (e.g. preset: double_integrator)")
    check_keys(sec, "dynamics", ["A", "B"])
    B_raw = _as_list(sec["B"])
    if _is_number(B_raw) or (isinstance(B_raw, (list, tuple)) and B_raw and all(_is_number(x) for x in B_raw)):
        raise ConfigError("dynamics.B: must be a list of rows (n x m), e.g. [[0], [1]] for one input")
    B = parse_matrix(B_raw, "dynamics.B")
    n = B.shape[0]
    A = parse_matrix(sec["A"], "dynamics.A", (n, n), what=f" (dynamics.B has {n} rows)")
    try:
        return LTISystem(A, B)
    except ConfigError as err:
        raise _reprefixed(err, _TC_PATHS) from None


def _build_solver_options(cfg: Any) -> dict:
    """Optional ``solver`` section -> keyword arguments of ``solve_time_costly``."""
    sec = _section(cfg, "solver")
    check_keys(sec, "solver", [], ["tolerance", "scan_points", "qc2qp"])
    opts: dict = {}
    if "tolerance" in sec:
        tol = parse_number(sec["tolerance"], "solver.tolerance")
        if tol <= 0:
            raise ConfigError(f"solver.tolerance: must be positive, got {tol:g}")
        opts["tolerance"] = tol
    if "scan_points" in sec:
        opts["scan_points"] = parse_int(sec["scan_points"], "solver.scan_points", minimum=2, maximum=MAX_SCAN_POINTS)
    if "qc2qp" in sec:
        name = sec["qc2qp"]
        if not isinstance(name, str) or name.upper() not in _QC2QP_SOLVERS:
            shown = name if isinstance(name, str) else _kind(name)
            raise ConfigError(f"solver.qc2qp: unknown solver {shown!r} (known: {', '.join(_QC2QP_SOLVERS)})")
        opts["qc2qp_solver"] = name.upper()
    return opts


def _weights_areas_x0(cfg: Mapping, system) -> tuple:
    """``weights: {Q, R}``, ``areas: {D_p, d1, d2}`` and ``x0`` (shared by the problem types)."""
    n, m, p = system.n, system.m, system.p
    weights = _section(cfg["weights"], "weights")
    check_keys(weights, "weights", ["Q", "R"])
    Q = parse_matrix(weights["Q"], "weights.Q", (n, n), what=f" (n = {n} states)")
    R = parse_matrix(weights["R"], "weights.R", (m, m), what=f" (m = {m} inputs)")
    areas = _section(cfg["areas"], "areas")
    check_keys(areas, "areas", ["D_p", "d1", "d2"])
    D_p = parse_matrix(areas["D_p"], "areas.D_p", (p, p), what=f" (p = {p} position coordinates)")
    d1 = parse_number(areas["d1"], "areas.d1")
    d2 = parse_number(areas["d2"], "areas.d2")
    x0 = parse_vector(cfg["x0"], "x0", n, what=f" (n = {n} states)")
    return Q, R, D_p, d1, d2, x0


def build_time_costly(cfg: Mapping | str | os.PathLike) -> tuple[Any, dict]:
    """Configuration (mapping or YAML path) -> ``(TimeCostlyProblem, solve options)``.

    The options are keyword arguments of :func:`twostage.timecostly.core.solve_time_costly`
    (only those the configuration sets). Raises :class:`twostage.ConfigError` whose
    message starts with the YAML key path.
    """
    from twostage.timecostly.core import TimeCost, TimeCostlyProblem

    cfg = load_config(cfg)
    problem_name(cfg, ["time_costly"])
    check_keys(cfg, "", _TC_TOP_REQUIRED, _TC_TOP_OPTIONAL)
    system = _build_dynamics(cfg["dynamics"])
    Q, R, D_p, d1, d2, x0 = _weights_areas_x0(cfg, system)
    t0 = parse_number(cfg["t0"], "t0")
    T = parse_number(cfg["T"], "T")
    coeffs = parse_vector(cfg["time_cost"], "time_cost")
    options = _build_solver_options(cfg["solver"]) if "solver" in cfg else {}

    try:
        time_cost = TimeCost.polynomial(coeffs, "time_cost")
        problem = TimeCostlyProblem(system=system, Q=Q, R=R, D_p=D_p, d1=d1, d2=d2, x0=x0, t0=t0, T=T,
                                    time_cost=time_cost)
    except ConfigError as err:
        raise _reprefixed(err, _TC_PATHS) from None
    return problem, options


def problem_to_dict(problem: Any) -> dict:
    """Normalised data of a :class:`~twostage.timecostly.core.TimeCostlyProblem` (JSON-able lists)."""
    sysm = problem.system
    coeffs = problem.time_cost.coefficients
    return {
        "A": sysm.A.tolist(),
        "B": sysm.B.tolist(),
        "Q": np.asarray(problem.Q).tolist(),
        "R": np.asarray(problem.R).tolist(),
        "D_p": np.asarray(problem.D_p).tolist(),
        "d1": float(problem.d1),
        "d2": float(problem.d2),
        "x0": np.asarray(problem.x0).tolist(),
        "t0": float(problem.t0),
        "T": float(problem.T),
        "time_cost": list(coeffs) if coeffs is not None else None,
    }


# ----------------------------------------------------------------------------- denied_area
_DA_TOP_REQUIRED = ("problem", "dynamics", "weights", "areas", "x0", "perturbation", "controller")
_DA_TOP_OPTIONAL = ("simulation",)
_DA_CONTROLLERS = ("robust_mpc", "robust_plan", "nominal")
_DA_RULES = ("planned", "definition-5.2")
_DA_SAMPLERS = ("uniform", "vertex", "both")

#: API argument names of :class:`~twostage.denied.core.DeniedAreaProblem` (and the controllers and
#: :mod:`twostage.denied.simulation`) -> YAML key paths.
_DA_PATHS = {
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

#: Defaults of the ``simulation`` section.
DA_SIMULATION_DEFAULTS = {"trials": 100, "seed": 0, "sampler": "uniform", "workers": 1,
                          "compare_nominal": False, "compare_rules": False}


def _build_da_dynamics(cfg: Any) -> tuple[Any, float]:
    """``dynamics`` section of denied_area: the time_costly forms plus ``Ts``."""
    sec = _section(cfg, "dynamics")
    if "Ts" not in sec:
        raise ConfigError("dynamics.Ts: missing required key (sampling time of the ZOH discretisation (5.2))")
    Ts = parse_number(sec.pop("Ts"), "dynamics.Ts")
    if Ts <= 0:
        raise ConfigError(f"dynamics.Ts: must be positive, got {Ts:g}")
    try:
        system = _build_dynamics(sec)
    except ConfigError as err:
        msg = str(err)
        if msg.startswith("dynamics: give either"):
            raise ConfigError("dynamics: give A and B, or preset (e.g. preset: double_integrator), with Ts") \
                from None
        if "unknown key" in msg and "(allowed:" in msg:
            msg = msg.replace("(allowed: ", "(allowed: Ts, ")
        raise ConfigError(msg) from None
    if system.n not in (4, 6):
        key = "dynamics.dim" if "preset" in sec else "dynamics.A"
        raise ConfigError(f"{key}: the state dimension must be 2p with p = 2 or 3 (n = 4 or 6), got n = {system.n}")
    return system, Ts


def _build_perturbation(cfg: Any, n: int):
    """``perturbation`` section -> :class:`~twostage.sets.core.Polytope` (origin/target checks come later)."""
    from twostage.sets.core import Polytope

    sec = _section(cfg, "perturbation")
    forms = [k for k in ("box", "G", "g", "vertices") if k in sec]
    check_keys(sec, "perturbation", [], ["box", "G", "g", "vertices"])
    kinds = {"box" if k == "box" else "vertices" if k == "vertices" else "G, g" for k in forms}
    if len(kinds) != 1:
        what = "none" if not kinds else ", ".join(sorted(kinds))
        raise ConfigError(f"perturbation: give exactly one of box, G and g, or vertices (got {what})")
    try:
        if "box" in sec:
            raw = _as_list(sec["box"])
            if _is_number(raw):
                h = np.full(n, parse_number(raw, "perturbation.box"))
            else:
                h = parse_vector(raw, "perturbation.box", n, what=f" (n = {n} states; or one number)")
            if np.any(h <= 0):
                raise ConfigError(f"perturbation.box: half-widths must be positive, got {h.tolist()}")
            return Polytope.box(h)
        if "vertices" in sec:
            V = parse_matrix(sec["vertices"], "perturbation.vertices")
            if V.shape[1] != n:
                raise ConfigError(f"perturbation.vertices: rows must have n = {n} entries, got {V.shape[1]}")
            return Polytope(V)
        for k in ("G", "g"):
            if k not in sec:
                raise ConfigError(f"perturbation.{k}: missing required key (G and g go together)")
        G = parse_matrix(sec["G"], "perturbation.G")
        if G.shape[1] != n:
            raise ConfigError(f"perturbation.G: rows must have n = {n} entries, got {G.shape[1]}")
        g = parse_vector(sec["g"], "perturbation.g", G.shape[0], what=" (one per row of perturbation.G)")
        return Polytope.from_halfspaces(G, g)
    except ConfigError as err:
        msg = str(err)
        if msg.startswith("perturbation"):
            raise
        raise _reprefixed(err, _DA_PATHS) from None


def _build_da_controller(cfg: Any) -> dict:
    sec = _section(cfg, "controller")
    check_keys(sec, "controller", ["type"], ["Ns_max", "inner_steps", "Ns", "switch_rule", "feedback"])
    ctype = _choice(sec["type"], "controller.type", _DA_CONTROLLERS)
    out: dict = {"type": ctype,
                 "Ns_max": parse_int(sec.get("Ns_max", 30), "controller.Ns_max", minimum=1, maximum=MAX_STEPS),
                 "inner_steps": parse_int(sec.get("inner_steps", 5), "controller.inner_steps", minimum=1,
                                          maximum=MAX_STEPS)}
    if "Ns" in sec:
        if ctype == "robust_mpc":
            raise ConfigError("controller.Ns: only for type nominal or robust_plan (robust_mpc chooses Ns* "
                              "at every step)")
        out["Ns"] = parse_int(sec["Ns"], "controller.Ns", minimum=1)
    if "switch_rule" in sec and ctype != "robust_mpc":
        raise ConfigError(f"controller.switch_rule: only for type robust_mpc, not {ctype}")
    if ctype == "robust_mpc":
        out["switch_rule"] = _choice(sec.get("switch_rule", "planned"), "controller.switch_rule", _DA_RULES)
    if "feedback" in sec:
        if ctype != "nominal":
            raise ConfigError(f"controller.feedback: only for type nominal, not {ctype}")
        out["feedback"] = _flag(sec["feedback"], "controller.feedback")
    elif ctype == "nominal":
        out["feedback"] = True
    return out


def _build_da_simulation(cfg: Any, ctype: str) -> dict:
    sec = _section(cfg, "simulation")
    check_keys(sec, "simulation", [], ["trials", "seed", "sampler", "switch_margin", "workers",
                                       "compare_nominal", "nominal_Ns", "compare_rules"])
    from twostage.denied.simulation import DEFAULT_SWITCH_MARGIN

    out = dict(DA_SIMULATION_DEFAULTS, switch_margin=DEFAULT_SWITCH_MARGIN)
    if "trials" in sec:
        out["trials"] = parse_int(sec["trials"], "simulation.trials", minimum=1, maximum=MAX_TRIALS)
    if "seed" in sec:
        out["seed"] = parse_int(sec["seed"], "simulation.seed", minimum=0)
    if "workers" in sec:
        out["workers"] = parse_int(sec["workers"], "simulation.workers", minimum=1, maximum=MAX_WORKERS)
    if "sampler" in sec:
        out["sampler"] = _choice(sec["sampler"], "simulation.sampler", _DA_SAMPLERS)
    if "switch_margin" in sec:
        margin = parse_number(sec["switch_margin"], "simulation.switch_margin")
        if margin <= 0:
            raise ConfigError(f"simulation.switch_margin: must be positive, got {margin:g}")
        out["switch_margin"] = margin
    if "compare_nominal" in sec:
        out["compare_nominal"] = _flag(sec["compare_nominal"], "simulation.compare_nominal")
        if out["compare_nominal"] and ctype == "nominal":
            raise ConfigError("simulation.compare_nominal: the controller is already nominal")
    if "nominal_Ns" in sec:
        if not out["compare_nominal"]:
            raise ConfigError("simulation.nominal_Ns: only with compare_nominal: true")
        out["nominal_Ns"] = parse_int(sec["nominal_Ns"], "simulation.nominal_Ns", minimum=1)
    if "compare_rules" in sec:
        out["compare_rules"] = _flag(sec["compare_rules"], "simulation.compare_rules")
        if out["compare_rules"] and ctype != "robust_mpc":
            raise ConfigError(f"simulation.compare_rules: only for controller type robust_mpc, not {ctype}")
    return out


def _check_Ns(problem: Any, Ns: int, key: str, ctype: str) -> None:
    """A fixed switching time must be a valid horizon of the problem."""
    lo = problem.c if ctype == "nominal" else min(problem.horizons)
    if not lo <= Ns <= problem.Ns_max:
        why = " (controllability index; (EP5) needs Ns >= it)" if ctype == "nominal" else ""
        raise ConfigError(f"{key}: must be between {lo}{why} and controller.Ns_max = {problem.Ns_max}, got {Ns}")
    if ctype == "robust_plan" and Ns not in problem.horizons:
        raise ConfigError(f"{key}: {Ns} is not a candidate horizon (positions not all reachable in {Ns} steps)")


def build_denied_area(cfg: Mapping | str | os.PathLike) -> tuple[Any, dict]:
    """Configuration (mapping or YAML path) -> ``(DeniedAreaProblem, run settings)``.

    The settings are ``{"controller": {type, Ns_max, inner_steps, [Ns], [switch_rule], [feedback]},
    "simulation": {trials, seed, sampler, switch_margin, workers, compare_nominal, [nominal_Ns],
    compare_rules}}`` with every default filled in. Raises :class:`twostage.ConfigError` whose message
    starts with the YAML key path (DeniedAreaProblem's argument-named errors are re-prefixed).
    """
    from twostage.denied.core import DeniedAreaProblem

    cfg = load_config(cfg)
    problem_name(cfg, ["denied_area"])
    if "sweep" in cfg:
        raise ConfigError("sweep: this is a campaign (a swept denied_area configuration); run it with "
                          "'twostage sweep', or remove the sweep section to solve the base configuration")
    check_keys(cfg, "", _DA_TOP_REQUIRED, _DA_TOP_OPTIONAL)
    system, Ts = _build_da_dynamics(cfg["dynamics"])
    n = system.n
    Q, R, D_p, d1, d2, x0 = _weights_areas_x0(cfg, system)
    W = _build_perturbation(cfg["perturbation"], n)
    controller = _build_da_controller(cfg["controller"])
    simulation = _build_da_simulation(cfg.get("simulation", {}), controller["type"])

    try:
        problem = DeniedAreaProblem(system.A, system.B, Ts, Q, R, D_p, d1, d2, x0, W,
                                    Ns_max=controller["Ns_max"], inner_steps=controller["inner_steps"])
    except ConfigError as err:
        msg = str(err)
        if msg.startswith("Ns_max:") and msg.endswith("index None"):
            # DiscreteLQ finds no invertible P within Ns_max steps: the index exceeds Ns_max
            err = ConfigError(f"{msg[:-len(' None')]} (greater than {controller['Ns_max']} here)")
        raise _reprefixed(err, _DA_PATHS) from None
    if "Ns" in controller:
        _check_Ns(problem, controller["Ns"], "controller.Ns", controller["type"])
    if "nominal_Ns" in simulation:
        _check_Ns(problem, simulation["nominal_Ns"], "simulation.nominal_Ns", "nominal")
    if simulation["sampler"] in ("uniform", "both") and problem.W.affine_dim < n:
        raise ConfigError(f"perturbation: W has no interior (dimension {problem.W.affine_dim} < n = {n}); uniform "
                          "sampling is undefined (use simulation.sampler: vertex)")
    return problem, {"controller": controller, "simulation": simulation}


def _polytope_dict(W: Any) -> dict:
    G, g = W.H
    box = W.box_bounds
    return {"G": np.asarray(G).tolist(), "g": np.asarray(g).tolist(), "vertices": np.asarray(W.vertices).tolist(),
            "box": None if box is None else {"lower": box[0].tolist(), "upper": box[1].tolist()}}


def denied_problem_to_dict(problem: Any) -> dict:
    """Normalised data of a :class:`~twostage.denied.core.DeniedAreaProblem`, with the discretised model
    ``A^D, B^D`` (5.2) and ``W`` in both representations (JSON-able lists)."""
    return {
        "A": problem.A.tolist(),
        "B": problem.B.tolist(),
        "Ts": float(problem.Ts),
        "Ad": problem.Ad.tolist(),
        "Bd": problem.Bd.tolist(),
        "Q": np.asarray(problem.Q).tolist(),
        "R": np.asarray(problem.R).tolist(),
        "D_p": np.asarray(problem.D_p).tolist(),
        "d1": float(problem.d1),
        "d2": float(problem.d2),
        "x0": np.asarray(problem.x0).tolist(),
        "W": _polytope_dict(problem.W),
        "Ns_max": int(problem.Ns_max),
        "inner_steps": int(problem.inner_steps),
        "controllability_index": int(problem.c),
        "horizons": [int(h) for h in problem.horizons],
        "n": int(problem.n),
        "m": int(problem.m),
        "p": int(problem.p),
        "psts_vertices": np.asarray(problem.inner_vertices).tolist(),
    }


#: problem type -> builder ``cfg -> (problem, solve options)``; new problem types register here.
def _build_quadrotor_denied_area(cfg: Mapping) -> tuple[Any, dict]:
    from twostage.quadrotor.experiment import build_quadrotor_denied_area

    return build_quadrotor_denied_area(cfg)


BUILDERS: dict[str, Callable[[Mapping], tuple[Any, dict]]] = {
    "time_costly": build_time_costly,
    "denied_area": build_denied_area,
    "quadrotor_denied_area": _build_quadrotor_denied_area,
}


def build(cfg: Mapping | str | os.PathLike) -> tuple[str, Any, dict]:
    """Dispatch on ``cfg["problem"]``: returns ``(problem name, problem, solve options)``."""
    cfg = load_config(cfg)
    name = problem_name(cfg, BUILDERS)
    problem, options = BUILDERS[name](cfg)
    return name, problem, options
