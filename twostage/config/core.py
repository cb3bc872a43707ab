"""Transitional facade of the configuration layer (importers are switching to the modules below).

The layer itself: :mod:`~twostage.config.loader` (:func:`load_config`, size and nesting guards),
:mod:`~twostage.config.schema` (the declarative schema and its walker),
:mod:`~twostage.config.time_costly`, :mod:`~twostage.config.denied_area`,
:mod:`~twostage.config.quadrotor` (one schema and one builder per problem type) and
:mod:`~twostage.config.registry` (:data:`~twostage.config.registry.PROBLEMS`, the one registry).
"""
from __future__ import annotations

from twostage.config.denied_area import build_denied_area
from twostage.config.loader import load_config
from twostage.config.quadrotor import build_quadrotor_denied_area
from twostage.config.registry import PROBLEMS, build, problem_name
from twostage.config.time_costly import build_time_costly
from twostage.defaults import LIMITS
from twostage.values import check_keys, kind_of as _kind, parse_int, parse_matrix, parse_number, parse_vector

__all__ = ["BUILDERS", "build", "build_time_costly", "build_denied_area", "build_quadrotor_denied_area",
           "load_config", "parse_matrix", "parse_vector", "parse_number", "parse_int", "check_keys", "problem_name",
           "problem_to_dict", "denied_problem_to_dict"]

MAX_SCAN_POINTS, MAX_STEPS = LIMITS["scan_points"], LIMITS["steps"]
MAX_TRIALS, MAX_WORKERS = LIMITS["trials"], LIMITS["workers"]

#: problem type -> builder (a view of :data:`twostage.config.registry.PROBLEMS`).
BUILDERS = {name: p.build for name, p in PROBLEMS.items()}


def problem_to_dict(problem):
    """``problem.to_dict()`` (kept until the command line uses the results' ``to_dict``)."""
    return problem.to_dict()


denied_problem_to_dict = problem_to_dict
