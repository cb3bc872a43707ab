"""Transitional facade of the configuration layer, for the importers that have not switched yet.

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
from twostage.config.registry import build, problem_name
from twostage.config.time_costly import build_time_costly

__all__ = ["build", "build_time_costly", "build_denied_area", "build_quadrotor_denied_area", "load_config",
           "problem_name"]
