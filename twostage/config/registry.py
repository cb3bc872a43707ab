"""The one registry of problem types: what ``problem:`` may say, and how each is built and solved.

Each :class:`ProblemType` holds the type's schema (:mod:`twostage.config.schema`), its builder
(configuration -> problem object and solve options), its solve function (problem, options -> a
:class:`twostage.results.Result`) and how the command line's ``--trials/--seed/--workers`` map into
its options. ``twostage solve``, :func:`twostage.solve`, ``twostage schema`` and the campaign layer
all read :data:`PROBLEMS`; a new problem type registers here and nowhere else.

>>> from twostage.config import registry
>>> sorted(registry.PROBLEMS)
['denied_area', 'quadrotor_denied_area', 'time_costly']
>>> registry.schema_for("denied_area").lookup("areas.d1").type_text()
'number > 0'
"""
from __future__ import annotations

import inspect
import os
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from twostage.config import denied_area, quadrotor, time_costly
from twostage.config.loader import load_config
from twostage.config.schema import Schema, check_problem
from twostage.denied.study import run_study
from twostage.errors import ConfigError
from twostage.quadrotor.experiment import solve_quadrotor_denied_area
from twostage.timecostly import solve_time_costly

__all__ = ["ProblemType", "PROBLEMS", "get", "problem_name", "schema_for", "build"]


@dataclass(frozen=True)
class ProblemType:
    """One ``problem:`` type: its ``name`` (the ``problem:`` value), a one-line ``description``, its ``schema``;
    ``build(cfg) -> (problem, options)`` (a mapping or YAML path to the problem object and the keyword options
    of ``solve``); ``solve(problem, progress=None, **options) -> Result``; ``overrides(options, given) ->
    options``: the command line's ``--trials/--seed/--workers`` (and the API's ``scheduler``) in ``given``
    (None values: not given) applied to the options, None when the problem type takes none of them.
    """

    name: str
    description: str
    schema: Schema
    build: Callable[[Any], tuple[Any, dict]]
    solve: Callable[..., Any]
    overrides: Callable[[dict, Mapping], dict] | None = None


def _entry(module: Any, build: Callable, solve: Callable, apply: Callable | None) -> ProblemType:
    """The type of a config module (its ``SCHEMA``); ``apply`` refuses a ``scheduler`` that ``solve`` cannot use."""
    schema: Schema = module.SCHEMA

    def overrides(options: dict, given: Mapping) -> dict:
        if given.get("scheduler") is not None and "scheduler" not in inspect.signature(solve).parameters:
            raise ConfigError(f"scheduler: {schema.name} runs its trials in worker processes only (use workers)")
        return apply(options, given)

    if apply is not None:
        overrides.__doc__ = apply.__doc__
    return ProblemType(schema.name, schema.description, schema, build, solve, None if apply is None else overrides)


#: ``problem:`` name -> :class:`ProblemType`.
PROBLEMS: dict[str, ProblemType] = {
    p.name: p for p in (
        _entry(time_costly, time_costly.build_time_costly, solve_time_costly, None),
        _entry(denied_area, denied_area.build_denied_area, run_study, denied_area.overrides),
        _entry(quadrotor, quadrotor.build_quadrotor_denied_area, solve_quadrotor_denied_area,
               quadrotor.override_quadrotor_denied_area),
    )
}


def problem_name(cfg: Mapping, known: Any = None) -> str:
    """The ``problem`` key of ``cfg``, checked against the registered types (or the names ``known``): a
    ConfigError ``problem: missing required key``, not a name, or an unknown type (with a "did you mean")."""
    return check_problem(cfg, PROBLEMS if known is None else known)


def get(name_or_cfg: str | Mapping) -> ProblemType:
    """The registered problem type of a name or of a configuration's ``problem`` key (an unknown or missing
    one: a ConfigError ``problem: ...``)."""
    cfg = {"problem": name_or_cfg} if isinstance(name_or_cfg, str) else name_or_cfg
    return PROBLEMS[problem_name(cfg)]


def schema_for(problem: str | Mapping) -> Schema:
    """The schema of a problem type (a name or a configuration); ``schema_for("denied_area").lookup("areas.d1")``
    is the spec of that key (type, bounds, default, doc)."""
    return get(problem).schema


def build(cfg: Mapping | str | os.PathLike) -> tuple[str, Any, dict]:
    """Dispatch on ``cfg["problem"]``: returns ``(problem name, problem, solve options)``."""
    cfg = load_config(cfg)
    kind = get(cfg)
    problem, options = kind.build(cfg)
    return kind.name, problem, options
