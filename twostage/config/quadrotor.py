"""``problem: quadrotor_denied_area`` (thesis Section 6.4.7): the schema and the builder.

The defaults are those of :class:`~twostage.quadrotor.settings.ExperimentSettings` (the thesis's
values) and :data:`~twostage.quadrotor.settings.SIMULATION`; ``twostage/examples/thesis-ch6.yaml``
sets every key with comments, and ``twostage schema quadrotor_denied_area`` prints them all.
"""
from __future__ import annotations

import dataclasses
import os
from typing import Any, Mapping

import numpy as np

from twostage.config.loader import load_config
from twostage.config.schema import (Choice, Const, Either, Flag, Integer, Matrix, Number, Schema, Section, Vector,
                                    check_problem)
from twostage.defaults import LIMITS
from twostage.errors import ConfigError
from twostage.values import positive_definite
from twostage.workload import check_quadrotor
from twostage.quadrotor.p9 import BACKENDS
from twostage.quadrotor.problem import QuadrotorDeniedAreaProblem
from twostage.quadrotor.settings import NOISE_FIELDS, PROBLEM, SIMULATION, ExperimentSettings

__all__ = ["NAME", "SCHEMA", "build_quadrotor_denied_area", "override_quadrotor_denied_area"]

NAME = PROBLEM

#: ExperimentSettings field -> default
_D = {f.name: f.default for f in dataclasses.fields(ExperimentSettings)}

_CHOICE = "must be one of {known}, got {kind}"


def _choice(doc: str, choices, field: str, **kw) -> Choice:
    return Choice(doc, choices=choices, default=_D[field], message=_CHOICE, field=field, **kw)


def _definite(semi: bool):
    """The check of a weight: the one definiteness test of the other problem types (scale-free, same wording)."""
    return lambda M, key, ctx: positive_definite(M, key, semi=semi)


_noise_fields = {k: Number(f"standard deviation of the {k.replace('_', ' ')} noise", ge=0) for k in NOISE_FIELDS}

SCHEMA = Schema(NAME, "thesis Section 6.4.7: the simulated Ar.Drone reaches a target inside a denied area "
                      "((EP5) planner, open-loop (P9)), as a Monte Carlo of flights", Section(
    "a quadrotor_denied_area configuration", {
        "problem": Const(NAME, "the problem type", required=True),
        "timing": Section("sampling and the two stages (6.4.7)", {
            "Ts": Number("sample time, s", gt=0, required=True),
            "switch_time": Number("switching time Ns Ts (a multiple of Ts, at least 3 samples), s", gt=0,
                                  required=True),
            "terminal_time": Number("terminal time N Ts (a multiple of Ts, at least 2 samples after the switch), s",
                                    gt=0, required=True),
            "hold_time": Number("closed-loop hold after N (a multiple of Ts), s", ge=0, default=_D["hold_time"]),
        }, required=True),
        "areas": Section("circles centred at the origin", {
            "denied_radius": Number("radius d1 of the denied circle, m", gt=0, required=True),
            "target_radius": Number("radius d2 < d1 of the target circle, m", gt=0, required=True),
            "altitude": Number("flight altitude (up), m", gt=0, default=_D["altitude"]),
            "yaw": Number("yaw, held by feedback during the whole flight, rad", default=_D["yaw"]),
        }, required=True),
        "weights": Section("cost weights (6.43); Q^D = Ts Q, R^D = Ts R", {
            "Q": Matrix("state weight on (x, y, x', y'), symmetric positive semidefinite", shape=(4, 4),
                        what=" (state (x, y, x', y'))", check=_definite(True), required=True),
            "R": Matrix("input weight on (phi_des, theta_des), symmetric positive definite", shape=(2, 2),
                        what=" (input (phi_des, theta_des))", check=_definite(False), required=True),
        }, required=True),
        "model": Section("the planner model (6.39)-(6.41) of (EP5) and (P9)", {
            "source": _choice("identified (fitted on a hover flight of the simulated truth) | thesis (the preset "
                              "(6.42))", ("identified", "thesis"), "model_source"),
            "delay": Either("input delay in samples, or auto (searched; identified model only); default: auto for "
                            "the identified model, 0 for the thesis's",
                            alternatives=[Const("auto"),
                                          Integer("", ge=0, le=10, messages={"le": "at most 10 samples, got {x}"})],
                            fallback=1),
            "delay_compensation": _choice("augment ((P9)/(6.38) on the delay-augmented state) | none",
                                          ("augment", "none"), "delay_compensation"),
            "identification": Section("the identification flights (one to fit, four more for W)", {
                "duration": Number("seconds per identification flight", gt=0, ge=10,
                                   messages={"ge": "at least 10 s of data, got {x:g}"}, default=_D["ident_duration"],
                                   field="ident_duration"),
                "seed": Integer("random seed of the identification flights", ge=0, default=_D["ident_seed"],
                                field="ident_seed"),
                "excitation": Number("amplitude of the random tilt-command steps, rad", gt=0, le=0.3,
                                     messages={"le": "at most 0.3 rad, got {x:g}"}, default=_D["excitation"]),
            }),
        }),
        "perturbation": Section("W (6.34) from the residuals (6.33) and the predicted set of terminal states", {
            "set": _choice("approximate (6.35) | exact (5.15) propagated set", ("approximate", "exact"), "set_kind"),
            "set_horizon": Integer("steps of the propagated set (at most the inner steps; the thesis: 25)", ge=1,
                                   default=_D["set_horizon"]),
            "velocity": _choice("velocity of the residuals: fir (measured, (6.32)) | truth", ("fir", "truth"),
                                "residual_velocity"),
        }),
        "planner": Section("(EP5), the outer-stage plan", {
            "solver": _choice("algorithm1 (Algorithm 1) | dual_newton (the certified fast path of solve_p4)",
                              ("algorithm1", "dual_newton"), "planner_solver"),
            "switch_margin": Number("plan r_Ns on the circle of radius d1 + switch_margin (not in the thesis), m",
                                    ge=0, default=_D["switch_margin"]),
            "qc2qp": _choice("conic solver of (P4-1)", ("CLARABEL", "SCS"), "qc2qp"),
        }),
        "inner": Section("(P9), the open-loop inner stage", {
            "facets": Integer("facets of the polygon inscribed in the target circle", ge=3, default=_D["facets"]),
            "backend": _choice("compiled (generated C; interpreted without a C compiler) | interpreted | osqp | "
                               "clarabel | cvxpy", BACKENDS, "backend"),
            "plugin": _choice("QP plugin of the CasADi backends", ("daqp", "osqp", "qrqp"), "plugin"),
        }),
        "outer": Section("outer-stage tracking by the position controller", {
            "acceleration_feedforward": Flag("the plan's accelerations as feed-forward",
                                             default=_D["acceleration_feedforward"]),
            "drag_feedforward": Either("drag feed-forward: identified (-(a_x + a_y)/2 of the model) or a number "
                                       "(1/s; 0 = (6.15) as printed)",
                                       alternatives=[Const("identified"), Number("", ge=0)], fallback=1,
                                       default=_D["drag_feedforward"]),
        }),
        "simulation": Section("the Monte Carlo of flights", {
            "trials": Integer("flights", ge=1, le=LIMITS["trials"], default=SIMULATION["trials"]),
            "seed": Integer("flight i uses numpy SeedSequence(seed).spawn(trials)[i]", ge=0,
                            default=SIMULATION["seed"]),
            "workers": Integer("worker processes (the flights do not depend on it)", ge=1, le=LIMITS["workers"],
                               default=SIMULATION["workers"]),
            "start_radius": Vector("[min, max] radius of the start position (uniform angle and radius), "
                                   "min > denied_radius + switch_margin, m", size=2, what=" ([min, max] in m)",
                                   default=_D["start_radius"]),
            "noise": Either("sensor noise: default | none | a mapping of standard deviations "
                            f"({', '.join(NOISE_FIELDS)})",
                            alternatives=[Choice("", choices=("default", "none"),
                                                 message="must be default, none or a mapping of "
                                                         f"{', '.join(NOISE_FIELDS)}, got {{kind}}"),
                                          Section("", _noise_fields, fill_defaults=False)],
                            mismatch="must be default, none or a mapping, got {kind}", default=_D["noise"]),
            "disturbance": Number("largest constant horizontal force per axis (uniform in [-F, F]^2), N", ge=0,
                                  le=0.5, messages={"le": "at most 0.5 N per axis, got {x:g}"},
                                  default=_D["disturbance"]),
            "packet_loss": Number("probability that a measurement packet is lost", ge=0, lt=0.5,
                                  messages={"lt": "must be in [0, 0.5), got {x:g}"}, default=_D["packet_loss"]),
        }),
    }))


def _steps(value: float, Ts: float, key: str) -> int:
    k = value / Ts
    if abs(k - round(k)) > 1e-9 * max(1.0, abs(k)):
        raise ConfigError(f"{key}: must be a multiple of timing.Ts = {Ts:g} s, got {value:g}")
    return int(round(k))


def _settings_keywords(values: dict, section: Section) -> dict:
    """The walked values -> ExperimentSettings keywords (sections flattened, keys renamed by ``field``)."""
    kw: dict = {}
    for k, val in values.items():
        spec = section.keys[k]
        if isinstance(spec, Section) and isinstance(val, dict):
            kw.update(_settings_keywords(val, spec))
        else:
            kw[spec.field or k] = val
    return kw


def parse_settings(cfg: Mapping) -> tuple[dict, dict]:
    """A ``quadrotor_denied_area`` configuration -> ``(settings, options)``, every rule checked: the keywords of
    :class:`~twostage.quadrotor.settings.ExperimentSettings` and the Monte Carlo options (``trials``, ``seed``,
    ``workers``) of :func:`~twostage.quadrotor.experiment.solve_quadrotor_denied_area`."""
    check_problem(cfg, [NAME])
    v = SCHEMA.walk(cfg)
    v.pop("problem")
    sim = v["simulation"]
    options = {k: sim.pop(k) for k in ("trials", "seed", "workers")}
    kw = _settings_keywords(v, SCHEMA.root)
    # ---- timing
    Ts, ts, tf, th = kw["Ts"], kw["switch_time"], kw["terminal_time"], kw["hold_time"]
    Ns = _steps(ts, Ts, "timing.switch_time")
    N = _steps(tf, Ts, "timing.terminal_time")
    _steps(th, Ts, "timing.hold_time")
    if N <= Ns + 1:
        raise ConfigError(f"timing.terminal_time: must be at least 2 samples after timing.switch_time "
                          f"({tf:g} <= {ts:g} + {Ts:g})")
    if Ns < 3:
        raise ConfigError(f"timing.switch_time: the outer stage needs at least 3 samples, got {Ns}")
    # ---- areas
    d1, d2 = kw["denied_radius"], kw["target_radius"]
    if not d2 < d1:
        raise ConfigError(f"areas.target_radius: must be smaller than areas.denied_radius = {d1:g}, got {d2:g}")
    # ---- weights
    kw["Q"], kw["R"] = (tuple(map(tuple, np.asarray(M).tolist())) for M in (kw["Q"], kw["R"]))
    # ---- model
    if "delay" not in kw:
        kw["delay"] = "auto" if kw["model_source"] == "identified" else 0
    elif kw["delay"] == "auto" and kw["model_source"] != "identified":
        raise ConfigError("model.delay: 'auto' needs model.source: identified (give an integer)")
    # ---- perturbation
    if kw["set_horizon"] > N - Ns:
        raise ConfigError(f"perturbation.set_horizon: at most the {N - Ns} inner steps, got {kw['set_horizon']}")
    # ---- simulation
    given = cfg.get("simulation") or {}
    lo = d1 + kw["switch_margin"]
    if "start_radius" in given:
        sr = kw["start_radius"]
        if not lo < sr[0] <= sr[1]:
            raise ConfigError(f"simulation.start_radius: need {lo:g} (denied radius + switch margin) < min <= max, "
                              f"got {sr.tolist()}")
        kw["start_radius"] = (float(sr[0]), float(sr[1]))
    elif not lo < 2.5:
        raise ConfigError("simulation.start_radius: required when areas.denied_radius + planner.switch_margin >= 2.5")
    if isinstance(kw["noise"], dict):
        kw["noise"] = tuple(sorted(kw["noise"].items()))
    check_quadrotor(kw, trials=options["trials"], keys=_WORK_KEYS)   # the estimates of the work, before any
    return kw, options


#: ExperimentSettings field -> the key path the estimates name (twostage.workload.check_quadrotor)
_WORK_KEYS = {"facets": "inner.facets", "Ts": "timing.Ts", "ident_duration": "model.identification.duration",
              "trials": "simulation.trials"}


def build_quadrotor_denied_area(cfg: Mapping | str | os.PathLike) -> tuple[QuadrotorDeniedAreaProblem, dict]:
    """Configuration (mapping or YAML path) -> ``(problem, options)``, the options (``trials``, ``seed``,
    ``workers``) of :func:`~twostage.quadrotor.experiment.solve_quadrotor_denied_area`. Builds the problem
    (identification flights, sets, (P9) compilation): a few seconds. A bad, unknown or missing key is a
    :class:`ConfigError` naming its key path."""
    cfg = load_config(cfg)
    kw, options = parse_settings(cfg)
    return QuadrotorDeniedAreaProblem(ExperimentSettings(**kw)), options


def override_quadrotor_denied_area(options: dict, given: Mapping[str, Any]) -> dict:
    """New options: the command line's ``--trials/--seed/--workers`` (and the API's ``scheduler``) in ``given``
    (None or absent: not given) over the ``options`` of :func:`build_quadrotor_denied_area`."""
    out = dict(options)
    for key in ("trials", "seed", "workers"):
        if given.get(key) is not None:
            out[key] = int(given[key])
    if given.get("scheduler") is not None:
        out["scheduler"] = given["scheduler"]
    return out
