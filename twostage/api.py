"""The front door: one call per thing the command line does.

``twostage solve``      -> :func:`solve`
``twostage sweep``      -> :func:`sweep`
``twostage bat``        -> :func:`analyze_bat`
``twostage examples``   -> :func:`list_examples`, :func:`example`

Every result has ``summary()`` (what the command line prints), ``to_dict()`` (exactly the
``result.json`` it writes), ``save(out_dir, plots=True)``, ``plot()`` (``{file name: Figure}``) and a
short repr (:class:`twostage.results.Result`).
"""
from __future__ import annotations

import os
import warnings as _warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from twostage import __version__
from twostage.config import registry
from twostage.config.loader import load_config as _load_config
from twostage.errors import ConfigError
from twostage.examples import example_description, example_path
from twostage.examples import list_examples as _names
from twostage.options import check_option
from twostage.parallel import ExecutorError
from twostage.progress import as_progress
from twostage.results import PartialResult, Result

__all__ = ["example", "list_examples", "load_config", "prepare", "Prepared", "solve", "sweep", "analyze_bat",
           "resolve_config",
           "count_warnings"]


def list_examples() -> dict[str, str]:
    """The embedded examples.

    Returns
    -------
    dict
        ``{name: one-line description}``; :func:`example` gives a configuration, :func:`solve` solves one.
    """
    return {name: example_description(name) for name in _names()}


def example(name: str) -> dict:
    """The configuration of an embedded example (a fresh dict: edit it and pass it to :func:`solve`).

    Parameters
    ----------
    name : str
        One of :func:`list_examples` (``thesis-ch4``, ``thesis-ch5``, ``thesis-ch6``, ``sweep-ch5``).

    Returns
    -------
    dict
        The parsed YAML mapping.
    """
    return _load_config(example_path(name))


def load_config(source: str | os.PathLike | Mapping) -> dict:
    """Read a configuration: a YAML file path or a mapping (copied).

    Parameters
    ----------
    source : str, path or mapping
        The YAML file, or a mapping (checked for nesting depth and copied).

    Returns
    -------
    dict
        The configuration, not yet validated against its problem type's schema.

    Raises
    ------
    ConfigError
        Unreadable or too large file, bad YAML, a top level that is not a mapping, too deep nesting.
    """
    return _load_config(source)


def resolve_config(config: Any) -> tuple[dict, str]:
    """``(configuration mapping, source label)`` from a path, a mapping or an example name.

    The label is what ``result.json`` records as ``config_source``: ``example:NAME``, the path, or
    ``mapping``.
    """
    if isinstance(config, Mapping):
        return _load_config(config), "mapping"
    if isinstance(config, str) and not os.path.exists(config) and config in _names():
        return example(config), f"example:{config}"
    if isinstance(config, str) and not os.path.exists(config) and "/" not in config and os.sep not in config \
            and not config.endswith((".yaml", ".yml")):
        # neither a file nor an example: a misspelt example name is the likely intent
        import difflib

        close = difflib.get_close_matches(config, _names(), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(f"config: {config!r} is neither a file nor an example{hint}; examples: "
                          f"{', '.join(_names())}")
    if isinstance(config, (str, os.PathLike)):
        return _load_config(config), str(config)
    raise ConfigError(f"config: expected a file path, a mapping or an example name, got {type(config).__name__}")


def count_warnings(records) -> list[dict]:
    """Distinct warnings (category, one-line message, where) with their counts, as ``result.json`` has them."""
    counts = Counter((w.category.__name__, " ".join(str(w.message).split()), Path(w.filename).name, w.lineno)
                     for w in records)
    return [{"category": c, "message": m, "where": f"{f}:{ln}", "count": k} for (c, m, f, ln), k in counts.items()]


@dataclass
class Prepared:
    """A configuration built into a problem, ready to solve (the first half of :func:`solve`).

    Attributes
    ----------
    name : str
        The problem type (``time_costly``, ``denied_area``, ``quadrotor_denied_area``).
    problem : object
        The problem object (``TimeCostlyProblem``, ``DeniedAreaProblem``, ...).
    options : dict
        The keyword options of the problem type's solve function, defaults filled in.
    config : dict
        The configuration as given.
    source : str
        Where it came from (``example:NAME``, a path, or ``mapping``).
    warnings : list of dict
        Warnings raised while building.
    """

    name: str
    kind: Any
    problem: Any
    options: dict
    config: dict
    source: str
    warnings: list = field(default_factory=list)

    def solve(self, *, progress: Any = None) -> Result:
        """Solve the problem; the result records the configuration and every warning raised.

        ``progress`` as in :func:`solve`.
        """
        try:
            with _warnings.catch_warnings(record=True) as records:
                _warnings.simplefilter("always")
                unit = "flight" if self.name.startswith("quadrotor") else "trial"
                result = self.kind.solve(self.problem, progress=as_progress(progress, unit=unit), **self.options)
        except (PartialResult, ExecutorError) as stop:    # Ctrl-C, or a worker died: the finished part
            part = stop.result if isinstance(stop, PartialResult) else stop.partial
            if part is not None:
                part.with_provenance(config=self.config, source=self.source, warnings=self.warnings,
                                     version=__version__)
            raise
        return result.with_provenance(config=self.config, source=self.source,
                                      warnings=self.warnings + count_warnings(records), version=__version__)


def prepare(config: Any, *, trials: int | None = None, seed: int | None = None, workers: int | None = None,
            scheduler: Any = None, source: str | None = None) -> Prepared:
    """Load and build a configuration without solving it (see :func:`solve` for the parameters).

    ``source`` overrides the label recorded as ``config_source``.
    """
    cfg, label = resolve_config(config)
    kind = registry.get(cfg)
    given = {k: v for k, v in (("trials", trials), ("seed", seed), ("workers", workers), ("scheduler", scheduler))
             if v is not None}
    if given and kind.overrides is None:
        key = next(iter(given))
        raise ConfigError(f"{key}: only for Monte Carlo problem types (denied_area, quadrotor_denied_area); "
                          f"this one is {cfg.get('problem')}")
    with _warnings.catch_warnings(record=True) as build_records:  # e.g. numpy overflow on huge inputs:
        _warnings.simplefilter("always")                           # recorded, never multi-line stderr
        problem, options = kind.build(cfg)
    if given:
        options = _overrides(kind, options, given)
    return Prepared(cfg["problem"], kind, problem, options, cfg, source or label, count_warnings(build_records))


def solve(config: Any, *, trials: int | None = None, seed: int | None = None, workers: int | None = None,
          scheduler: Any = None, progress: Any = None) -> Result:
    """Solve a configuration of any problem type, as ``twostage solve`` does.

    Parameters
    ----------
    config : str, path or mapping
        A YAML file, a configuration mapping, or the name of an embedded example.
    trials, seed, workers : int, optional
        Override ``simulation.trials``, ``simulation.seed``, ``simulation.workers`` (Monte Carlo problem
        types only, as the command-line options ``--trials/--seed/--workers``).
    scheduler : str or distributed.Client, optional
        Run the Monte Carlo trials on Dask (``"local"`` or a scheduler address).
    progress : bool or object, optional
        ``True``: a progress bar (:class:`twostage.progress.ProgressBar`, a widget in a notebook) for the
        Monte Carlo trials or the flights; or an object with ``__call__(done, total, record)`` and
        optionally ``start(label)``, ``finish()``, told about each finished trial.

    Returns
    -------
    Result
        The problem type's result (``TimeCostlyResult``, ``DeniedAreaResult``,
        ``QuadrotorDeniedAreaResult``), with the configuration and the warnings raised while solving
        recorded, so that ``result.to_dict()`` is the command line's ``result.json``.

    Raises
    ------
    ConfigError
        Invalid configuration or arguments (the message starts with the key path).
    SolverError
        A solver failed in a way that leaves no answer.
    PartialResult
        Ctrl-C during a Monte Carlo: ``.result`` holds the finished trials.
    twostage.parallel.ExecutorError
        A worker process died during a Monte Carlo: ``.partial`` holds the finished trials.
    """
    return prepare(config, trials=trials, seed=seed, workers=workers, scheduler=scheduler).solve(progress=progress)


def _overrides(kind: Any, options: dict, given: dict) -> dict:
    """Apply ``trials/seed/workers/scheduler`` to a Monte Carlo problem type's options (checked)."""
    given = {key: val if key == "scheduler" else check_option(key, val)     # as simulation.<key> is checked
             for key, val in given.items()}
    return kind.overrides(options, given)


def sweep(config: Any, out_dir: str | os.PathLike, *, workers: int | None = None, scheduler: Any = None,
          resume: bool = False, max_trials: int | None = None, retry_errors: bool = False,
          progress: Any = None):
    """Run a Monte Carlo campaign (a ``denied_area`` configuration with a ``sweep`` section), as
    ``twostage sweep`` does: rows go to ``out_dir/trials.jsonl`` as trials finish.

    Parameters
    ----------
    config : str, path or mapping
        The campaign configuration, or an example name (``sweep-ch5``).
    out_dir : path
        The campaign directory (``resume=True`` continues it).
    workers, scheduler : optional
        Worker processes / a Dask scheduler (``"local"`` or an address).
    resume, max_trials, retry_errors : optional
        As the command-line options ``--resume``, ``--max-trials``, ``--retry-errors``.
    progress : bool or callable, optional
        As for :func:`solve`: ``True`` a progress bar, ``False``/None nothing, or a callable
        ``progress(done, to_run, row)`` called as trials finish.

    Returns
    -------
    CampaignResult
        ``summary()`` is the table the command line prints; ``plot()`` the heat map.
    """
    from twostage.campaign import run_sweep

    return run_sweep(config, out_dir, workers=workers, scheduler=scheduler, resume=resume, max_trials=max_trials,
                     retry_errors=retry_errors, progress=progress)


def analyze_bat(data_dir: str | os.PathLike | None = None, *, example: bool = False):
    """Analyse a bat data set (thesis Chapter 2), as ``twostage bat`` does.

    Parameters
    ----------
    data_dir : path, optional
        One CSV per trial (``t, x, y, z``) and a trials file (format in ``docs/bat.md``).
    example : bool
        Analyse the shipped SYNTHETIC demo data set instead.

    Returns
    -------
    BatResult
        Table 2.1, the per-trial metrics and the optimal inner-stage comparison.
    """
    from twostage.bat.study import analyze_bat as _analyze

    return _analyze(data_dir, example=example)
