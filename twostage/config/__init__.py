"""Configuration: YAML files and mappings -> checked values -> problem objects (no solving, no output).

* :mod:`~twostage.config.loader` - :func:`load_config` (files over ``CONFIG_MAX_BYTES`` refused before
  reading, nesting beyond ``CONFIG_MAX_DEPTH`` and alias bombs refused, duplicate keys rejected);
* :mod:`~twostage.config.schema` - the declarative schema (keys, types, bounds, defaults, one-line docs)
  and its walker, the JSON Schema export and the key reference (the leaf specs in
  :mod:`~twostage.config.specs`);
* :mod:`~twostage.config.time_costly`, :mod:`~twostage.config.denied_area`,
  :mod:`~twostage.config.quadrotor` - one schema and one builder per problem type;
* :mod:`~twostage.config.registry` - :data:`~twostage.config.registry.PROBLEMS`, the one registry of
  problem types (schema, build, solve, command-line overrides).

Every error is a :class:`twostage.ConfigError` with a one-line message that starts with the key path
(``weights.R: must be positive definite ...``). The names below load their module on first use.
"""
from __future__ import annotations

from twostage._lazy import lazy_exports

#: public name -> submodule that defines it
_EXPORTS = {
    "load_config": "loader",
    "build_time_costly": "time_costly",
    "build_denied_area": "denied_area",
    "build_quadrotor_denied_area": "quadrotor",
    "PROBLEMS": "registry",
    "ProblemType": "registry",
    "get": "registry",
    "build": "registry",
    "problem_name": "registry",
    "schema_for": "registry",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
