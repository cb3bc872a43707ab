"""Options checked before any work: one check per option, shared by the YAML schema and the Python API.

Each option that names a solver, a sampler, a rule or a type, or that drives the size of a run, is
defined once here: its kind (:mod:`twostage.config.specs`), its allowed values
(:data:`twostage.defaults.CHOICES`) and its bounds (:data:`twostage.defaults.LIMITS`). The schemas of the
problem types build their keys with :func:`option_spec` (``solver.qc2qp`` is ``option_spec("qc2qp_solver")``)
and the Python functions check their keywords with :func:`check_option` before they solve anything, so
``solve_time_costly(problem, qc2qp_solver="banana")`` and ``solver: {qc2qp: banana}`` are the same one-line
:class:`~twostage.errors.ConfigError`, the first naming the keyword and the second the key path.

>>> check_option("qc2qp_solver", "scs")
'SCS'
>>> check_option("scan_points", 10**9)
Traceback (most recent call last):
...
twostage.errors.ConfigError: scan_points: must be at most 100000, got 1000000000
"""
from __future__ import annotations

from types import MappingProxyType
from typing import Any

from twostage.config.specs import Choice, Integer, Number, Spec
from twostage.defaults import CHOICES, LIMITS

__all__ = ["OPTIONS", "option_spec", "check_option", "check_options"]

_SOLVER = "unknown solver {shown!r} (known: {known})"

#: option name -> (spec class, its parameters): the one definition of each option's check.
OPTIONS = MappingProxyType({
    # time_costly: solve_time_costly(...) and the YAML's solver section
    "qc2qp_solver": (Choice, {"choices": CHOICES["qc2qp_solver"], "upper": True, "message": _SOLVER}),
    "tolerance": (Number, {"gt": 0}),
    "scan_points": (Integer, {"ge": 2, "le": LIMITS["scan_points"]}),
    "tf_rtol": (Number, {"gt": 0}),
    "tf_budget": (Integer, {"ge": 0, "le": LIMITS["tf_budget"]}),
    # denied_area: the controllers, the study and the YAML's controller and simulation sections
    "controller_type": (Choice, {"choices": CHOICES["controller_type"]}),
    "switch_rule": (Choice, {"choices": CHOICES["switch_rule"]}),
    "pmpc_solver": (Choice, {"choices": CHOICES["pmpc_solver"]}),
    "sampler": (Choice, {"choices": CHOICES["sampler"]}),
    "Ns_max": (Integer, {"ge": 1, "le": LIMITS["steps"]}),
    "inner_steps": (Integer, {"ge": 1, "le": LIMITS["steps"]}),
    "n_starts": (Integer, {"ge": 1, "le": LIMITS["n_starts"]}),
    "trials": (Integer, {"ge": 1, "le": LIMITS["trials"]}),
    "seed": (Integer, {"ge": 0}),
    "workers": (Integer, {"ge": 1, "le": LIMITS["workers"]}),
})


def option_spec(name: str, doc: str = "", **kw: Any) -> Spec:
    """The spec of option ``name`` (a key of :data:`OPTIONS`), with a key's own ``doc``, ``default``, ``field``,
    ``when`` ... (for a schema)."""
    cls, params = OPTIONS[name]
    return cls(doc, **params, **kw)


def check_option(name: str, value: Any, key: str | None = None) -> Any:
    """``value`` checked as option ``name``; the error names ``key`` (default: ``name``, the Python keyword).

    Returns
    -------
    object
        The checked value (an ``int`` for integers, a ``float`` for numbers, the canonical name of a choice).

    Raises
    ------
    ConfigError
        One line naming ``key``: an unknown name (with the known ones), a wrong type, a bound.
    """
    return option_spec(name).validate(value, key or name)


def check_options(**values: Any) -> dict:
    """Several options by keyword (``check_options(tolerance=1e-4, scan_points=200)``), checked in order."""
    return {k: check_option(k, v) for k, v in values.items()}
