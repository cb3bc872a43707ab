"""Monte Carlo campaigns: a base ``denied_area`` configuration swept over a grid or random samples of
parameters, run as independent trials on any :mod:`twostage.parallel` executor, stored one JSON line
per trial so that a stopped campaign resumes where it stopped.

Campaign spec (the ``sweep`` section of a ``denied_area`` configuration, see ``docs/campaigns.md``)::

    sweep:
      grid:                      # cartesian product, last key fastest
        box: [0.05, 0.1, 0.15]   # perturbation.box (replaces the perturbation section)
        d2: [2, 2.5]             # areas.d2
      random:                    # optional: `samples` random draws (per grid cell)
        samples: 10
        x0: {uniform: [[8, -1, 0, -4], [11, 1, 3, -2]]}
      replicates: 5              # trials per cell (default 1)
      seed: 0                    # campaign seed (default simulation.seed, else 0)
      common_random_numbers: false
      workers: 4                 # default executor settings (the command line overrides them)
      scheduler: tcp://host:8786

Parameters (:data:`PARAMETERS`): ``x0``, ``box``, ``d1``, ``d2``, ``Ns_max``, ``inner_steps``,
``switch_rule``, ``controller`` (the controller type), ``sampler``, ``switch_margin``, or any key path
into the base configuration (``weights.R``, ``controller.Ns``).  Random distributions:
``{uniform: [lo, hi]}`` (numbers, or two lists for a vector parameter), ``{loguniform: [lo, hi]}``,
``{integers: [lo, hi]}`` (inclusive) and ``{choice: [v1, v2, ..]}``.

Trial identity and seeds: trial ``(cell, replicate)`` runs on ``numpy.random.default_rng(seed)``
with ``seed = SeedSequence(campaign_seed, spawn_key=(0, cell, replicate)).generate_state(1, uint64)``
(``spawn_key=(1, replicate)`` with ``common_random_numbers: true``: every cell then sees the same
perturbation draws for a replicate, which pairs the cells).  Random sample ``i`` is drawn from
``SeedSequence(campaign_seed, spawn_key=(2, i))``.  So a row depends only on the spec, never on the
executor, the worker count or the order of completion; its ``seed`` alone reproduces the trial.

Execution: :func:`run_trial` (the task function) builds the problem and controller of a cell once
per worker process (thread) and keeps the last :data:`CACHE_SIZE` of them: CasADi solvers are
built when a new cell (a new problem/controller configuration; a new ``x0`` alone reuses them,
except for the nominal controller, whose plan depends on ``x0``) first reaches that process.  A
failing trial is a row with ``error`` set (and ``success: false``), never a crash.

Store (:class:`TrialStore`): ``DIR/campaign.json`` (the manifest: base configuration, spec, cells)
and ``DIR/trials.jsonl`` (one row per finished trial, appended and fsync'ed as trials finish).  A
truncated last line (a crash mid-write) is dropped on resume; a resumed campaign checks that the
base configuration, the campaign seed and the parameters of every stored cell are unchanged (adding
replicates or random samples is allowed), then submits only the unfinished trials.

Summary: :func:`summarize_campaign` -> success rates per grid cell (:func:`format_summary`), and
:func:`plot_heatmap` draws them.
"""
from __future__ import annotations

import copy
import difflib
import hashlib
import itertools
import json
import math
import os
import socket
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from twostage.errors import ConfigError
from twostage.jsonio import to_jsonable as _jsonable

__all__ = [
    "PARAMETERS", "DISTRIBUTIONS", "TIMING_FIELDS", "ROW_FIELDS", "CACHE_SIZE",
    "Cell", "Trial", "Campaign", "load_campaign", "run_trial", "trial_task", "iter_rows", "TrialStore",
    "CampaignRun", "run_campaign", "comparable", "Axis", "CampaignSummary", "summarize_campaign",
    "format_summary", "plot_heatmap", "thesis_campaign", "bench_run", "clear_cache",
]

#: Sweep parameter aliases -> (configuration key path, kind).
PARAMETERS: dict[str, tuple[str, str]] = {
    "x0": ("x0", "vector"),
    "box": ("perturbation.box", "box"),
    "d1": ("areas.d1", "positive"),
    "d2": ("areas.d2", "positive"),
    "Ns_max": ("controller.Ns_max", "int"),
    "inner_steps": ("controller.inner_steps", "int"),
    "switch_rule": ("controller.switch_rule", "choice:planned,definition-5.2"),
    "controller": ("controller.type", "choice:robust_mpc,robust_plan,nominal"),
    "sampler": ("simulation.sampler", "choice:uniform,vertex"),
    "switch_margin": ("simulation.switch_margin", "positive"),
}
#: Random distributions of ``sweep.random``.
DISTRIBUTIONS = ("uniform", "loguniform", "integers", "choice")
#: Sections of the base configuration a key path may point into.
_SECTIONS = ("dynamics", "weights", "areas", "x0", "perturbation", "controller", "simulation")
_SWEEP_KEYS = ("grid", "random", "replicates", "seed", "common_random_numbers", "workers", "scheduler")

#: Row fields that depend on the machine or executor (left out of reproducibility comparisons).
TIMING_FIELDS = ("solve_ms_median", "solve_ms_mean", "solve_ms_max", "solve_ms_total", "build_s", "built",
                 "wall_s", "pid", "host", "executor")
#: Fields of a row, in order.
ROW_FIELDS = ("cell", "replicate", "seed", "params", "success", "proper_switch", "target_reached",
              "switched_outside", "switch_step", "N", "switch_reason", "switch_distance", "terminal_norm", "cost",
              "false_infeasible", "subproblems", "iterations", "solve_outcomes", *TIMING_FIELDS, "error")
_OUTCOME_FIELDS = ("proper_switch", "target_reached", "switched_outside", "switch_step", "N", "switch_reason",
                   "switch_distance", "terminal_norm", "cost", "false_infeasible", "subproblems", "iterations",
                   "solve_outcomes", "solve_ms_median", "solve_ms_mean", "solve_ms_max", "solve_ms_total")

#: Most trials one campaign may expand to (cells x replicates).
MAX_CAMPAIGN_TRIALS = 1_000_000

#: Problems/controllers kept per worker process (thread); least recently used ones are dropped.
CACHE_SIZE = 4

ROWS_FILE = "trials.jsonl"
MANIFEST_FILE = "campaign.json"
FORMAT_VERSION = 1


# ============================================================================ small helpers
def _kind(value: Any) -> str:
    from twostage.config.core import _kind as k  # the configuration layer's wording

    return k(value)




def _canon(obj: Any) -> str:
    return json.dumps(_jsonable(obj), sort_keys=True, separators=(",", ":"))


def _fmt_value(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_fmt_value(x) for x in v) + "]"
    return str(v)


def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


# ============================================================================ spec parsing
def _check_value(name: str, kind: str, value: Any, key: str, n: int | None) -> Any:
    """One value of parameter ``name`` -> normalised JSON-able value (errors name ``key``)."""
    from twostage.config.core import parse_int, parse_number, parse_vector

    if kind == "vector":
        return parse_vector(value, key, n, what=f" (n = {n} states, like the base x0)" if n else "").tolist()
    if kind == "box":
        if isinstance(value, (list, tuple)):
            h = parse_vector(value, key, n, what=f" (n = {n} states; or one number)" if n else "")
            if np.any(h <= 0):
                raise ConfigError(f"{key}: half-widths must be positive, got {h.tolist()}")
            return h.tolist()
        x = parse_number(value, key)
        if x <= 0:
            raise ConfigError(f"{key}: must be positive, got {x:g}")
        return x
    if kind == "positive":
        x = parse_number(value, key)
        if x <= 0:
            raise ConfigError(f"{key}: must be positive, got {x:g}")
        return x
    if kind == "int":
        from twostage.config.core import MAX_STEPS

        return parse_int(value, key, minimum=1, maximum=MAX_STEPS)
    if kind.startswith("choice:"):
        choices = kind.split(":", 1)[1].split(",")
        if not isinstance(value, str) or value not in choices:
            shown = repr(value) if isinstance(value, str) else _kind(value)
            close = difflib.get_close_matches(value, choices, n=1) if isinstance(value, str) else []
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(f"{key}: must be one of {', '.join(choices)}, got {shown}{hint}")
        return value
    # a key path into the base configuration: any YAML value
    return json.loads(_canon(value))


def _param_kind(name: Any, key: str, base: Mapping) -> tuple[str, str]:
    """(config path, kind) of a sweep parameter name; checks key paths against the base config."""
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{key}: parameter names must be strings, got {_kind(name)}")
    if name == "seed":
        raise ConfigError(f"{key}.seed: the seed is not a grid parameter; set sweep.seed (the campaign seed) and "
                          "sweep.replicates (trials per cell, each with its own seed)")
    if name in PARAMETERS:
        return PARAMETERS[name]
    if "." not in name:
        close = difflib.get_close_matches(name, list(PARAMETERS), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"{key}.{name}: unknown parameter (one of {', '.join(PARAMETERS)}, or a key path "
                          f"into the base configuration such as areas.d2){hint}")
    parts = name.split(".")
    if parts[0] not in _SECTIONS or any(not p for p in parts):
        raise ConfigError(f"{key}.{name}: a key path must start with one of {', '.join(_SECTIONS)}")
    node: Any = base
    for i, p in enumerate(parts[:-1]):
        node = node.get(p) if isinstance(node, Mapping) else None
        if node is not None and not isinstance(node, Mapping):
            raise ConfigError(f"{key}.{name}: {'.'.join(parts[: i + 1])} is not a mapping in the base configuration")
    return name, "any"


def _parse_grid(sec: Any, base: Mapping, n: int | None) -> dict[str, list]:
    if not isinstance(sec, Mapping):
        raise ConfigError(f"sweep.grid: must be a mapping of parameter: [values], got {_kind(sec)}")
    grid: dict[str, list] = {}
    for name, values in sec.items():
        _, kind = _param_kind(name, "sweep.grid", base)
        key = f"sweep.grid.{name}"
        if not isinstance(values, (list, tuple)):
            raise ConfigError(f"{key}: must be a list of values, got {_kind(values)}")
        if len(values) == 0:
            raise ConfigError(f"{key}: must not be empty")
        if kind == "vector" and all(not isinstance(x, (list, tuple)) for x in values):
            raise ConfigError(f"{key}: must be a list of vectors (e.g. [[10, 0, 2, -5], [8, 0, 1, -3]])")
        vals = [_check_value(name, kind, x, f"{key}[{i}]", n) for i, x in enumerate(values)]
        seen: dict[str, int] = {}
        for i, x in enumerate(vals):
            c = _canon(x)
            if c in seen:
                raise ConfigError(f"{key}[{i}]: duplicate of {key}[{seen[c]}] ({_fmt_value(x)})")
            seen[c] = i
        grid[name] = vals
    return grid


def _parse_distribution(name: str, kind: str, spec: Any, key: str, n: int | None) -> dict:
    from twostage.config.core import parse_int, parse_number

    if not isinstance(spec, Mapping) or len(spec) != 1:
        raise ConfigError(f"{key}: must be one distribution, e.g. {{uniform: [lo, hi]}} (one of "
                          f"{', '.join(DISTRIBUTIONS)}), got {_kind(spec) if not isinstance(spec, Mapping) else 'a mapping with ' + str(len(spec)) + ' keys'}")
    (dist, args), = spec.items()
    if dist not in DISTRIBUTIONS:
        close = difflib.get_close_matches(str(dist), DISTRIBUTIONS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"{key}.{dist}: unknown distribution (one of {', '.join(DISTRIBUTIONS)}){hint}")
    dkey = f"{key}.{dist}"
    if dist == "choice":
        if not isinstance(args, (list, tuple)) or not args:
            raise ConfigError(f"{dkey}: must be a non-empty list of values")
        return {"choice": [_check_value(name, kind, x, f"{dkey}[{i}]", n) for i, x in enumerate(args)]}
    if kind.startswith("choice:"):
        raise ConfigError(f"{dkey}: {name} takes names; use {{choice: [...]}}")
    if not isinstance(args, (list, tuple)) or len(args) != 2:
        raise ConfigError(f"{dkey}: must be [lo, hi], got {_kind(args)}")
    if dist == "integers":
        if kind not in ("int", "any"):
            raise ConfigError(f"{dkey}: integers only for integer parameters (Ns_max, inner_steps)")
        lim = 2 ** 62  # numpy's integer draws
        lo, hi = (parse_int(a, f"{dkey}[{i}]", minimum=-lim, maximum=lim) for i, a in enumerate(args))
        if lo > hi:
            raise ConfigError(f"{dkey}: needs lo <= hi, got [{lo}, {hi}]")
        if kind == "int" and lo < 1:
            raise ConfigError(f"{dkey}[0]: must be at least 1, got {lo}")
        return {"integers": [lo, hi]}
    if kind == "int":
        raise ConfigError(f"{dkey}: {name} is an integer; use {{integers: [lo, hi]}} or {{choice: [...]}}")
    vector = isinstance(args[0], (list, tuple)) or isinstance(args[1], (list, tuple))
    if vector:
        if kind not in ("vector", "box", "any"):
            raise ConfigError(f"{dkey}: {name} is a number; give [lo, hi] as two numbers")
        if dist == "loguniform" and kind == "vector":
            raise ConfigError(f"{dkey}: loguniform is for positive numbers; use uniform for x0")
        from twostage.config.core import parse_vector

        lo = parse_vector(args[0], f"{dkey}[0]", n if kind != "any" else None)
        hi = parse_vector(args[1], f"{dkey}[1]", lo.size)
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            raise ConfigError(f"{dkey}: needs lo <= hi in every entry (entry {int(bad[0])}: "
                              f"{lo[bad[0]]:g} > {hi[bad[0]]:g})")
        lo_l, hi_l = lo.tolist(), hi.tolist()
    else:
        if kind == "vector":
            raise ConfigError(f"{dkey}: x0 is a vector; give [[lo entries], [hi entries]]")
        lo_l, hi_l = (parse_number(a, f"{dkey}[{i}]") for i, a in enumerate(args))
        if not lo_l < hi_l:
            raise ConfigError(f"{dkey}: needs lo < hi, got [{lo_l:g}, {hi_l:g}]")
    lo_arr = np.atleast_1d(np.asarray(lo_l, float))
    if (dist == "loguniform" or kind in ("positive", "box")) and np.any(lo_arr <= 0):
        raise ConfigError(f"{dkey}[0]: must be positive, got {lo_l}")
    return {dist: [lo_l, hi_l]}


def _parse_random(sec: Any, base: Mapping, n: int | None, grid: Mapping) -> tuple[int, dict[str, dict]]:
    if not isinstance(sec, Mapping):
        raise ConfigError(f"sweep.random: must be a mapping (samples: K and parameter: distribution), got {_kind(sec)}")
    if "samples" not in sec:
        raise ConfigError("sweep.random.samples: missing required key (number of random draws)")
    from twostage.config.core import parse_int

    samples = parse_int(sec["samples"], "sweep.random.samples", minimum=1, maximum=MAX_CAMPAIGN_TRIALS)
    dists: dict[str, dict] = {}
    for name, spec in sec.items():
        if name == "samples":
            continue
        _, kind = _param_kind(name, "sweep.random", base)
        if name in grid:
            raise ConfigError(f"sweep.random.{name}: already in sweep.grid (a parameter is either swept or drawn)")
        dists[name] = _parse_distribution(name, kind, spec, f"sweep.random.{name}", n)
    if not dists:
        raise ConfigError("sweep.random: give at least one parameter: distribution besides samples")
    return samples, dists


def _draw(dist: dict, rng: np.random.Generator) -> Any:
    (name, args), = dist.items()
    if name == "choice":
        return copy.deepcopy(args[int(rng.integers(len(args)))])
    lo, hi = args
    if name == "integers":
        return int(rng.integers(lo, hi + 1))
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    if name == "uniform":
        x = rng.uniform(lo_a, hi_a)
    else:
        x = np.exp(rng.uniform(np.log(lo_a), np.log(hi_a)))
    return x.tolist() if isinstance(lo, list) else float(x)


def _set_path(cfg: dict, path: str, value: Any) -> None:
    parts = path.split(".")
    node = cfg
    for p in parts[:-1]:
        nxt = node.get(p)
        if not isinstance(nxt, dict):
            nxt = dict(nxt) if isinstance(nxt, Mapping) else {}
            node[p] = nxt
        node = nxt
    node[parts[-1]] = copy.deepcopy(value)


def _apply(cfg: dict, name: str, value: Any) -> None:
    """Set parameter ``name`` in a (deep-copied) configuration."""
    if name == "box":
        cfg["perturbation"] = {"box": copy.deepcopy(value)}
    elif name == "controller":
        sec = dict(cfg.get("controller") or {})
        sec["type"] = value
        drop = {"robust_mpc": ("Ns", "feedback"), "robust_plan": ("switch_rule", "feedback"),
                "nominal": ("switch_rule",)}[value]
        for k in drop:
            sec.pop(k, None)
        cfg["controller"] = sec
    else:
        _set_path(cfg, PARAMETERS[name][0] if name in PARAMETERS else name, value)


def _effective_base(cfg: Mapping) -> dict:
    """The base configuration without ``sweep`` and with only the per-trial ``simulation`` keys."""
    base = copy.deepcopy({k: v for k, v in cfg.items() if k != "sweep"})
    sim = base.get("simulation")
    if isinstance(sim, Mapping):
        base["simulation"] = {k: sim[k] for k in ("sampler", "switch_margin") if k in sim}
        if not base["simulation"]:
            del base["simulation"]
    return base


# ============================================================================ campaign
@dataclass(frozen=True)
class Cell:
    """One grid cell (or random sample): ``params`` (parameter -> value) and the expanded ``config``."""

    index: int
    params: dict
    config: dict

    @property
    def label(self) -> str:
        return " ".join(f"{k}={_fmt_value(v)}" for k, v in self.params.items()) or "base"


@dataclass(frozen=True)
class Trial:
    """Trial ``(cell, replicate)`` and its generator seed."""

    cell: int
    replicate: int
    seed: int

    @property
    def key(self) -> tuple[int, int]:
        return (self.cell, self.replicate)


@dataclass
class Campaign:
    """An expanded campaign (see the module docstring); ``cells`` in grid order (last key fastest),
    random samples innermost."""

    base: dict
    grid: dict
    random: dict
    samples: int
    replicates: int
    seed: int
    common_random_numbers: bool
    cells: list
    source: str = "<mapping>"
    workers: int | None = None
    scheduler: str | None = None

    @property
    def n_trials(self) -> int:
        return len(self.cells) * self.replicates

    @property
    def axes(self) -> list[str]:
        return list(self.grid)

    @property
    def base_hash(self) -> str:
        return hashlib.sha256(_canon(self.base).encode()).hexdigest()[:16]

    def trial_seed(self, cell: int, replicate: int) -> int:
        key = (1, replicate) if self.common_random_numbers else (0, cell, replicate)
        return int(np.random.SeedSequence(self.seed, spawn_key=key).generate_state(1, np.uint64)[0])

    def trials(self) -> list[Trial]:
        """Every trial, cell by cell (replicates innermost)."""
        return [Trial(c.index, r, self.trial_seed(c.index, r)) for c in self.cells for r in range(self.replicates)]

    def describe(self) -> str:
        parts = []
        if self.grid:
            parts.append(" x ".join(f"{k} ({len(v)})" for k, v in self.grid.items()))
        if self.random:
            parts.append(f"{self.samples} random draws of {', '.join(self.random)}")
        what = "; ".join(parts) or "the base configuration"
        return (f"{len(self.cells)} cell{'s' if len(self.cells) != 1 else ''} ({what}) x {self.replicates} "
                f"replicate{'s' if self.replicates != 1 else ''} = {self.n_trials} trials, campaign seed {self.seed}"
                + (", common random numbers" if self.common_random_numbers else ""))

    def manifest(self) -> dict:
        return _jsonable({
            "format": FORMAT_VERSION, "source": self.source, "base": self.base, "base_hash": self.base_hash,
            "grid": self.grid, "random": self.random, "samples": self.samples, "replicates": self.replicates,
            "seed": self.seed, "common_random_numbers": self.common_random_numbers,
            "cells": [{"cell": c.index, "params": c.params} for c in self.cells]})


def load_campaign(source: Any, *, label: str | None = None) -> Campaign:
    """A configuration with a ``sweep`` section (YAML path, resource or mapping) -> :class:`Campaign`.

    Checks the spec (errors name the key: ``sweep.grid.d2[1]: must be a number, ...``) and the base
    configuration's structure; whether every cell is a valid problem is checked when it runs
    (:func:`run_campaign`)."""
    from twostage.config.core import load_config, parse_int, problem_name

    cfg = load_config(source)
    name = label or (str(source) if not isinstance(source, Mapping) else "<mapping>")
    problem_name(cfg, ["denied_area"])
    if "sweep" not in cfg:
        raise ConfigError("sweep: missing section (a campaign needs sweep.grid and/or sweep.random, or at least "
                          "sweep.replicates)")
    sec = cfg["sweep"]
    if not isinstance(sec, Mapping):
        raise ConfigError(f"sweep: must be a mapping of keys, got {_kind(sec)}")
    from twostage.config.core import check_keys

    check_keys(sec, "sweep", [], _SWEEP_KEYS)
    base = _effective_base(cfg)
    x0 = base.get("x0")
    n = len(x0) if isinstance(x0, (list, tuple)) and len(x0) in (4, 6) else None
    grid = _parse_grid(sec.get("grid", {}), base, n) if "grid" in sec else {}
    samples, random = _parse_random(sec["random"], base, n, grid) if "random" in sec else (0, {})
    replicates = parse_int(sec.get("replicates", 1), "sweep.replicates", minimum=1, maximum=MAX_CAMPAIGN_TRIALS)
    if "seed" in sec:
        seed = parse_int(sec["seed"], "sweep.seed", minimum=0)
    else:
        sim = cfg.get("simulation")
        seed = parse_int(sim["seed"], "simulation.seed", minimum=0) if isinstance(sim, Mapping) and "seed" in sim \
            else 0
    crn = sec.get("common_random_numbers", False)
    if not isinstance(crn, bool):
        raise ConfigError(f"sweep.common_random_numbers: must be true or false, got {_kind(crn)}")
    workers = parse_int(sec["workers"], "sweep.workers", minimum=1, maximum=1024) if "workers" in sec else None
    scheduler = sec.get("scheduler")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise ConfigError(f"sweep.scheduler: must be 'local' or an address such as tcp://HOST:8786, got "
                          f"{_kind(scheduler)}")

    n_cells = math.prod(len(v) for v in grid.values()) * (samples if random else 1)
    if n_cells * replicates > MAX_CAMPAIGN_TRIALS:
        raise ConfigError(f"sweep: {n_cells} cells x {replicates} replicates = {n_cells * replicates} trials, more "
                          f"than the limit of {MAX_CAMPAIGN_TRIALS}")
    draws = []
    for i in range(samples if random else 1):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2, i)))
        draws.append({k: _draw(d, rng) for k, d in random.items()})
    cells = []
    combos = list(itertools.product(*grid.values())) if grid else [()]
    for combo in combos:
        for draw in draws:
            params = dict(zip(grid, combo))
            params.update(draw)
            c = copy.deepcopy(base)
            for k, v in params.items():
                _apply(c, k, v)
            sim = c.get("simulation") or {}
            if sim.get("sampler") == "both":
                raise ConfigError("simulation.sampler: 'both' runs two Monte Carlos; in a sweep put "
                                  "sampler: [uniform, vertex] in sweep.grid (or pick one)")
            cells.append(Cell(len(cells), _jsonable(params), c))
    return Campaign(base=base, grid=grid, random=random, samples=samples if random else 0, replicates=replicates,
                    seed=seed, common_random_numbers=crn, cells=cells, source=name, workers=workers,
                    scheduler=scheduler)


# ============================================================================ the task (runs in workers)
_LOCAL = threading.local()


def clear_cache() -> None:
    """Drop this thread's cached problems and controllers."""
    _LOCAL.cache = OrderedDict()


def _cache() -> OrderedDict:
    c = getattr(_LOCAL, "cache", None)
    if c is None:
        c = _LOCAL.cache = OrderedDict()
    return c


def _make_controller(problem, spec: Mapping):
    from twostage.denied import core as denied

    t = spec["type"]
    if t == "robust_mpc":
        return denied.RobustMPCController(problem, switch_rule=spec["switch_rule"])
    if t == "robust_plan":
        return denied.RobustPlanController(problem, Ns=spec.get("Ns"))
    return denied.NominalController(problem, Ns=spec.get("Ns"), feedback=spec.get("feedback", True))


class _Setup:
    """A cell's problem, controller and samplers in one worker (``error``: the build failed)."""

    def __init__(self, cfg: Mapping):
        from twostage.config.core import build_denied_area

        t0 = time.perf_counter()
        self.error: str | None = None
        self.samplers: dict = {}
        try:
            self.problem, settings = build_denied_area(copy.deepcopy(cfg))
            self.controller_spec = settings["controller"]
            self.controller = _make_controller(self.problem, self.controller_spec)
        except Exception as exc:  # noqa: BLE001 - becomes the error of every trial of the cell
            self.error = _error_text(exc)
        self.build_s = time.perf_counter() - t0

    def sampler(self, name: str):
        if name not in self.samplers:
            from twostage.denied.simulation import UniformSampler, VertexSampler

            self.samplers[name] = UniformSampler(self.problem.W) if name == "uniform" else VertexSampler(self.problem.W)
        return self.samplers[name]


def _error_text(exc: BaseException) -> str:
    if isinstance(exc, ConfigError):
        return _one_line(exc)
    return _one_line(f"{type(exc).__name__}: {exc}")


def _setup_for(cfg: Mapping) -> tuple[_Setup, bool, Any]:
    """The cached setup of ``cfg`` -> (setup, built now, x0 to pass to the trial or None)."""
    cache = _cache()
    ctype = (cfg.get("controller") or {}).get("type") if isinstance(cfg.get("controller"), Mapping) else None
    solver_cfg = {k: v for k, v in cfg.items() if k != "simulation"}
    x0 = None
    if ctype != "nominal" and "x0" in solver_cfg:   # x0 only matters per trial (not for the nominal plan)
        x0 = solver_cfg.pop("x0")
    key = _canon(solver_cfg)
    full_key = _canon({k: v for k, v in cfg.items() if k != "simulation"})
    for k in (key, full_key):
        if k in cache:
            cache.move_to_end(k)
            return cache[k], False, x0
    setup = _Setup(cfg)
    cache[key if setup.error is None else full_key] = setup
    while len(cache) > max(1, int(CACHE_SIZE)):
        cache.popitem(last=False)
    return setup, True, x0


def _check_x0(problem, x0: Any) -> np.ndarray:
    """The builder's checks of ``x0`` for a problem built with another start state."""
    from twostage.config.core import parse_vector

    x = parse_vector(x0, "x0", problem.n, what=f" (n = {problem.n} states)")
    if problem.d_norm(x) <= problem.d1:
        raise ConfigError("x0: must lie outside the denied area (|x0_p|_D_p > d1)")
    return x


def trial_task(campaign: Campaign, trial: Trial) -> dict:
    """The picklable task of one trial (what :func:`run_trial` receives)."""
    cell = campaign.cells[trial.cell]
    return {"cell": trial.cell, "replicate": trial.replicate, "seed": trial.seed, "params": cell.params,
            "config": cell.config}


def _empty_row(task: Mapping) -> dict:
    row = dict.fromkeys(ROW_FIELDS)
    row.update(cell=int(task["cell"]), replicate=int(task["replicate"]), seed=int(task["seed"]),
               params=task["params"], success=False, built=False, build_s=0.0, pid=os.getpid(),
               host=socket.gethostname())
    return row


def run_trial(task: Mapping) -> dict:
    """Run one trial (a :func:`trial_task` dict) -> its row.  Never raises for a failing trial: the row
    then has ``error`` (one line) and ``success: false``."""
    from twostage.denied.simulation import DEFAULT_SWITCH_MARGIN, simulate_trial

    t0 = time.perf_counter()
    row = _empty_row(task)
    try:
        cfg = task["config"]
        setup, built, x0 = _setup_for(cfg)
        row["built"], row["build_s"] = built, (setup.build_s if built else 0.0)
        if setup.error is not None:
            raise ConfigError(setup.error)
        pr = setup.problem
        if x0 is not None:
            x0 = _check_x0(pr, x0)
        sim = cfg.get("simulation") or {}
        sampler = setup.sampler(sim.get("sampler", "uniform"))
        margin = float(sim.get("switch_margin", DEFAULT_SWITCH_MARGIN))
        rec = simulate_trial(pr, None, sampler, np.random.default_rng(int(task["seed"])), controller=setup.controller,
                             x0=x0, switch_margin=margin, index=int(task["replicate"]), record_errors=False)
        outer = [1000.0 * t for t in rec.step_times[: rec.switch_step + 1]]
        row.update(
            success=rec.success, proper_switch=rec.proper_switch, target_reached=rec.target_reached,
            switched_outside=rec.switched_outside, switch_step=rec.switch_step, N=rec.N,
            switch_reason=rec.switch_reason, switch_distance=rec.switch_distance, terminal_norm=rec.terminal_norm,
            cost=rec.cost, false_infeasible=rec.false_infeasible, subproblems=len(rec.solve_kinds),
            iterations=int(sum(rec.step_iterations)), solve_outcomes=dict(sorted(rec.solve_outcomes.items())),
            solve_ms_median=float(np.median(outer)) if outer else None,
            solve_ms_mean=float(np.mean(outer)) if outer else None,
            solve_ms_max=float(np.max(outer)) if outer else None,
            solve_ms_total=float(np.sum(1000.0 * np.asarray(rec.step_times))))
    except Exception as exc:  # noqa: BLE001 - a failing trial is a row, not a crash
        for k in _OUTCOME_FIELDS:
            row[k] = None
        row["success"] = False
        row["error"] = _error_text(exc)
    row["wall_s"] = time.perf_counter() - t0
    return _jsonable(row)


def _failed_row(task: Mapping, exc: BaseException) -> dict:
    """The row of a task whose execution failed outside :func:`run_trial` (e.g. its worker died)."""
    row = _empty_row(task)
    row.update(pid=None, host=None, error=_error_text(exc))
    return _jsonable(row)


def comparable(row: Mapping) -> dict:
    """A row without the machine/executor dependent fields (:data:`TIMING_FIELDS`)."""
    return {k: v for k, v in row.items() if k not in TIMING_FIELDS}


def iter_rows(campaign: Campaign, executor, trials: Iterable[Trial] | None = None) -> Iterator[dict]:
    """Run ``trials`` (default: all) on ``executor``; yields rows as they finish (``executor`` field set)."""
    trials = campaign.trials() if trials is None else trials
    tasks = (trial_task(campaign, t) for t in trials)
    for row in executor.map_unordered(run_trial, tasks, on_error=_failed_row):
        row["executor"] = executor.label
        yield row


# ============================================================================ store
class TrialStore:
    """``DIR/campaign.json`` + ``DIR/trials.jsonl`` (one JSON object per line, appended, fsync'ed)."""

    def __init__(self, directory: str | os.PathLike, *, fsync: bool = True):
        self.dir = Path(directory)
        self.rows_path = self.dir / ROWS_FILE
        self.manifest_path = self.dir / MANIFEST_FILE
        self.fsync = fsync
        self._fh = None
        self.dropped_partial = False

    def exists(self) -> bool:
        return self.manifest_path.exists() or (self.rows_path.exists() and self.rows_path.stat().st_size > 0)

    # -- reading
    def read_manifest(self) -> dict | None:
        if not self.manifest_path.exists():
            return None
        try:
            data = json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise ConfigError(f"{self.manifest_path}: cannot read the campaign manifest ({_one_line(err)})") from None
        if not isinstance(data, dict) or "cells" not in data:
            raise ConfigError(f"{self.manifest_path}: not a campaign manifest")
        return data

    def _scan(self) -> tuple[list[dict], int, bool]:
        """Rows, the byte length of the part to keep, whether an incomplete last line was dropped.

        The last line may be cut off by a crash (no newline, or not valid JSON): it is dropped; a
        complete last row without its newline is kept.  A bad line before the last one is an error."""
        if not self.rows_path.exists():
            return [], 0, False
        try:
            data = self.rows_path.read_bytes()
        except OSError as err:
            raise ConfigError(f"{self.rows_path}: cannot read ({err.strerror or err})") from None
        rows: list[dict] = []
        pos, lineno = 0, 0
        while pos < len(data):
            nl = data.find(b"\n", pos)
            end = len(data) if nl < 0 else nl
            raw = data[pos:end]
            lineno += 1
            is_last = nl < 0 or not data[nl + 1:].strip()
            if raw.strip():
                try:
                    row = json.loads(raw.decode("utf-8"))
                    if not isinstance(row, dict) or "cell" not in row or "replicate" not in row:
                        raise ValueError("not a trial row")
                except (ValueError, UnicodeDecodeError) as err:
                    if is_last:
                        return rows, pos, True
                    raise ConfigError(f"{self.rows_path}: line {lineno} is not a trial row ({_one_line(err)}); "
                                      "only a truncated last line is tolerated") from None
                rows.append(row)
            if nl < 0:
                return rows, len(data), False
            pos = nl + 1
        return rows, pos, False

    def read_rows(self) -> list[dict]:
        """Every complete row in file order (a truncated last line is ignored)."""
        rows, _, partial = self._scan()
        self.dropped_partial = partial
        return rows

    # -- writing
    def write_manifest(self, manifest: Mapping) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        tmp = self.manifest_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(manifest, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        os.replace(tmp, self.manifest_path)

    def open(self) -> None:
        """Open for appending; a dropped partial last line is cut off, a complete one gets its newline."""
        self.dir.mkdir(parents=True, exist_ok=True)
        _, keep, _ = self._scan()
        if self.rows_path.exists():
            with open(self.rows_path, "r+b") as fh:
                fh.truncate(keep)
                if keep:
                    fh.seek(keep - 1)
                    if fh.read(1) != b"\n":
                        fh.seek(keep)
                        fh.write(b"\n")
        self._fh = open(self.rows_path, "a", encoding="utf-8")

    def append(self, row: Mapping) -> None:
        if self._fh is None:
            self.open()
        self._fh.write(json.dumps(row, allow_nan=False, separators=(",", ":")) + "\n")
        self._fh.flush()
        if self.fsync:
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> "TrialStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _latest(rows: Iterable[Mapping]) -> dict[tuple[int, int], dict]:
    """(cell, replicate) -> the last row written for it."""
    out: dict[tuple[int, int], dict] = {}
    for r in rows:
        out[(int(r["cell"]), int(r["replicate"]))] = dict(r)
    return out


def _check_resume(campaign: Campaign, store: TrialStore, manifest: Mapping | None, rows: Sequence[Mapping]) -> None:
    where = str(store.dir)
    if manifest is None:
        if rows:
            raise ConfigError(f"--resume: {store.rows_path} has rows but no {MANIFEST_FILE}; not a campaign directory")
        return
    if manifest.get("base_hash") != campaign.base_hash:
        raise ConfigError(f"--resume: {where} holds a campaign of another base configuration (the configuration "
                          "outside sweep changed); use a new --out")
    if manifest.get("seed") != campaign.seed or \
            bool(manifest.get("common_random_numbers")) != campaign.common_random_numbers:
        raise ConfigError(f"--resume: {where} was run with campaign seed {manifest.get('seed')} "
                          f"(common_random_numbers {str(bool(manifest.get('common_random_numbers'))).lower()}); "
                          "the seeds must not change within a campaign")
    old = {int(c["cell"]): c["params"] for c in manifest.get("cells", [])}
    for r in list(_latest(rows).values()):
        old.setdefault(int(r["cell"]), r.get("params"))
    for i, params in sorted(old.items()):
        if i >= len(campaign.cells) or _canon(campaign.cells[i].params) != _canon(params):
            now = campaign.cells[i].label if i < len(campaign.cells) else "not in the spec"
            was = Cell(i, params or {}, {}).label
            raise ConfigError(f"--resume: cell {i} of {where} was {was}, is now {now}; the grid changed "
                              "(only replicates and random samples may be added); use a new --out")


# ============================================================================ running a campaign
@dataclass
class CampaignRun:
    """What :func:`run_campaign` did."""

    directory: Path
    planned: int                 # trials in the spec
    finished_before: int         # already in the store (resume)
    ran: int                     # trials run now
    errors: int                  # of them with an error
    remaining: int               # unfinished after this run
    wall_s: float
    executor: str
    workers: int
    dropped_partial: bool = False
    interrupted: bool = False
    rows: list = field(default_factory=list)

    @property
    def trials_per_s(self) -> float:
        return self.ran / self.wall_s if self.wall_s > 0 else math.nan


def _check_cells(campaign: Campaign, trials: Sequence[Trial], store_rows: Sequence[Mapping]) -> None:
    """Fail early when the base configuration is broken: every pending cell (and no stored one) invalid."""
    from twostage.config.core import build_denied_area

    def error_of(cell: Cell) -> str | None:
        try:
            build_denied_area(copy.deepcopy(cell.config))
        except ConfigError as err:
            return _one_line(err)
        return None

    pending = list(dict.fromkeys(t.cell for t in trials))
    if not pending:
        return
    first = error_of(campaign.cells[pending[0]])
    if first is None:
        return
    if any(r.get("error") is None for r in store_rows):
        return
    errors: dict[str, list[int]] = {first: [pending[0]]}
    seen: dict[str, str | None] = {}
    for i in pending[1:]:
        cfg_key = _canon(campaign.cells[i].config)
        if cfg_key not in seen:
            seen[cfg_key] = error_of(campaign.cells[i])
        err = seen[cfg_key]
        if err is None:
            return
        errors.setdefault(err, []).append(i)
    if len(errors) == 1:
        raise ConfigError(first)
    c0 = campaign.cells[pending[0]]
    raise ConfigError(f"sweep: every cell is invalid; cell {c0.index} ({c0.label}): {first}")


def run_campaign(campaign: Campaign, directory: str | os.PathLike, executor=None, *, resume: bool = False,
                 max_trials: int | None = None, retry_errors: bool = False,
                 progress: Callable[[int, int, dict], Any] | None = None,
                 on_start: Callable[[dict], Any] | None = None, keep_rows: bool = False) -> CampaignRun:
    """Run the unfinished trials of ``campaign`` on ``executor``, appending rows to
    ``directory/trials.jsonl`` as they finish.

    ``executor``: an :class:`~twostage.parallel.Executor` (left open), a zero-argument factory of one
    (called only when there is something to run, after every check; closed afterwards) or None
    (in-process).  ``resume``: continue the campaign already in ``directory`` (else it must not hold
    one).  ``max_trials``: run at most this many now.  ``retry_errors``: also rerun trials whose stored
    row has an error (the new row supersedes it).  ``on_start(info)`` once the plan is known (``planned``,
    ``finished_before``, ``to_run``, ``dropped_partial``, ``executor``); ``progress(done, to_run, row)``
    after every row.  A ``KeyboardInterrupt`` stops the run cleanly (rows written so far are kept;
    ``interrupted`` is set).
    """
    from twostage import __version__
    from twostage.parallel import InProcessExecutor

    if max_trials is not None and int(max_trials) < 1:
        raise ConfigError(f"--max-trials: must be at least 1, got {max_trials}")
    store = TrialStore(directory)
    if store.exists() and not resume:
        n = len(store.read_rows())
        raise ConfigError(f"--out: {store.dir} already holds a campaign ({n} trial row{'s' if n != 1 else ''} in "
                          f"{ROWS_FILE}); add --resume to continue it, or choose another --out")
    manifest = store.read_manifest() if resume else None
    rows = store.read_rows() if resume else []
    dropped = store.dropped_partial
    if resume:
        _check_resume(campaign, store, manifest, rows)
    latest = _latest(rows)
    done = {k for k, r in latest.items() if not (retry_errors and r.get("error"))}
    todo = [t for t in campaign.trials() if t.key not in done]
    before = sum(1 for t in campaign.trials() if t.key in latest)
    if max_trials is not None:
        todo = todo[: int(max_trials)]
    _check_cells(campaign, todo, rows)

    own = executor is None or (callable(executor) and not hasattr(executor, "map_unordered"))
    ex = None
    if todo:
        ex = InProcessExecutor() if executor is None else executor() if own else executor
    label = ex.label if ex is not None else "-"
    t0 = time.perf_counter()
    ran = errors = 0
    kept: list[dict] = []
    interrupted = False
    try:
        if on_start is not None:
            on_start({"planned": campaign.n_trials, "finished_before": before, "to_run": len(todo),
                      "dropped_partial": dropped, "executor": ex})
        man = campaign.manifest()
        runs = list((manifest or {}).get("runs", []))
        if todo:
            runs.append({"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "executor": label, "trials": len(todo),
                         "version": __version__})
        man["runs"] = runs
        store.write_manifest(man)
        t0 = time.perf_counter()
        if ex is not None:
            store.open()
            for row in iter_rows(campaign, ex, todo):
                store.append(row)
                ran += 1
                errors += row.get("error") is not None
                if keep_rows:
                    kept.append(row)
                if progress is not None:
                    progress(ran, len(todo), row)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        store.close()
        if own and ex is not None:
            ex.close()
    wall = time.perf_counter() - t0
    finished = _latest(store.read_rows())
    remaining = sum(1 for t in campaign.trials() if t.key not in finished)
    return CampaignRun(store.dir, campaign.n_trials, before, ran, errors, remaining, wall, label,
                       ex.workers if ex is not None else 0, dropped, interrupted, kept)


# ============================================================================ summary
@dataclass
class Axis:
    """A summary axis: ``name``, category ``labels`` and ``of(params) -> index or None``."""

    name: str
    labels: list
    of: Callable[[Mapping], int | None]
    binned: bool = False


def _grid_axis(name: str, values: list) -> Axis:
    index = {_canon(v): i for i, v in enumerate(values)}
    return Axis(name, [_fmt_value(v) for v in values], lambda p, _n=name: index.get(_canon(p.get(_n))))


def _binned_axis(name: str, dist: Mapping, bins: int) -> Axis | None:
    (kind, args), = dist.items()
    if kind == "choice":
        return _grid_axis(name, list(args))
    lo, hi = args
    if isinstance(lo, list):
        return None
    if kind == "integers" and hi - lo + 1 <= bins:
        return _grid_axis(name, list(range(lo, hi + 1)))
    if kind == "loguniform":
        edges = np.geomspace(lo, hi, bins + 1)
    else:
        edges = np.linspace(lo, hi, bins + 1)
    labels = [f"[{edges[i]:.3g}, {edges[i + 1]:.3g}{']' if i == bins - 1 else ')'}" for i in range(bins)]

    def of(p, _n=name, _e=edges):
        x = p.get(_n)
        if not isinstance(x, (int, float)) or isinstance(x, bool):
            return None
        return int(min(max(np.searchsorted(_e, x, side="right") - 1, 0), bins - 1))

    return Axis(name, labels, of, binned=True)


@dataclass
class CampaignSummary:
    """Per-group counts (``groups``: list of dicts, one per combination of ``axes`` labels) and totals."""

    directory: Path
    manifest: dict
    axes: list
    groups: list
    total: dict
    notes: list = field(default_factory=list)
    available: list = field(default_factory=list)     # every axis name the campaign offers


def _stats_of(rows: Sequence[Mapping], planned: int) -> dict:
    n = len(rows)
    ok = [r for r in rows if r.get("error") is None]

    def rate(key):
        return sum(bool(r.get(key)) for r in rows) / n if n else math.nan

    def med(key, source=ok):
        vals = [r[key] for r in source if isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool)]
        return float(np.median(vals)) if vals else math.nan

    return {"planned": planned, "finished": n, "success": sum(bool(r.get("success")) for r in rows),
            "success_rate": rate("success"), "proper_switch_rate": rate("proper_switch"),
            "target_rate": rate("target_reached"), "errors": n - len(ok), "cost_median": med("cost"),
            "solve_ms_median": med("solve_ms_median"), "wall_s_median": med("wall_s", rows)}


def summarize_campaign(directory: str | os.PathLike, *, axes: Sequence[str] | None = None,
                       bins: int = 4) -> CampaignSummary:
    """Success rates per grid cell of the campaign in ``directory`` (rows: the last one per trial).

    Groups are the grid cells (random draws and replicates pooled); without a grid, the first two
    scalar random parameters are binned into ``bins`` equal-width (log-width for loguniform) bins.  ``axes`` picks
    and orders the grouping axes (the others are pooled).  Rates are over finished trials; a trial
    with an error counts as not successful."""
    store = TrialStore(directory)
    manifest = store.read_manifest()
    if manifest is None:
        raise ConfigError(f"DIR: {store.dir} holds no campaign (no {MANIFEST_FILE}; run 'twostage sweep' first)")
    rows = list(_latest(store.read_rows()).values())
    notes = []
    if store.dropped_partial:
        notes.append(f"ignored a truncated last line in {ROWS_FILE}")
    bins = int(bins)
    if bins < 1:
        raise ConfigError(f"--bins: must be at least 1, got {bins}")
    all_axes: dict[str, Axis] = {k: _grid_axis(k, v) for k, v in (manifest.get("grid") or {}).items()}
    if not all_axes:
        for k, d in (manifest.get("random") or {}).items():
            ax = _binned_axis(k, d, bins)
            if ax is not None:
                all_axes[k] = ax
            else:
                notes.append(f"{k}: a vector parameter; pooled (not an axis)")
    if axes is not None:
        unknown = [a for a in axes if a not in all_axes]
        if unknown:
            raise ConfigError(f"axis {unknown[0]!r}: not a campaign axis (axes: {', '.join(all_axes) or 'none'})")
        chosen = [all_axes[a] for a in dict.fromkeys(axes)]
    elif manifest.get("grid"):
        chosen = list(all_axes.values())
    else:                                   # random draws: the first two parameters (others pooled)
        chosen = list(all_axes.values())[:2]
        if len(all_axes) > 2:
            notes.append(f"pooled over {', '.join(list(all_axes)[2:])} (pick the axes with --x/--y)")
    replicates = int(manifest.get("replicates", 1))
    planned: dict[tuple, int] = {}
    cell_group: dict[int, tuple] = {}
    for c in manifest["cells"]:
        g = tuple(ax.of(c["params"]) for ax in chosen)
        cell_group[int(c["cell"])] = g
        planned[g] = planned.get(g, 0) + replicates
    by_group: dict[tuple, list] = {}
    extra = 0
    for r in rows:
        g = cell_group.get(int(r["cell"]))
        if g is None or int(r["replicate"]) >= replicates:
            extra += 1
            continue
        by_group.setdefault(g, []).append(r)
    if extra:
        notes.append(f"{extra} stored row(s) outside the current spec (more replicates earlier) are left out")
    groups = []
    for combo in itertools.product(*[range(len(ax.labels)) for ax in chosen]):
        if combo not in planned:
            continue
        st = _stats_of(by_group.get(combo, []), planned[combo])
        st["index"] = list(combo)
        st["labels"] = {ax.name: ax.labels[i] for ax, i in zip(chosen, combo)}
        groups.append(st)
    counted = [r for g in by_group.values() for r in g]
    total = _stats_of(counted, sum(planned.values()))
    return CampaignSummary(store.dir, manifest, chosen, groups, total, notes, list(all_axes))


def _pct(x: float) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.1f}%"


def _num(x: float, fmt: str = ".4g") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, fmt)


def format_summary(s: CampaignSummary) -> str:
    """The per-cell table (one line per group, then the total)."""
    names = [ax.name for ax in s.axes]
    widths = [max([len(n)] + [len(g["labels"][n]) for g in s.groups]) for n in names]
    head = "  ".join(f"{n:<{w}}" for n, w in zip(names, widths))
    cols = f"{'trials':>9} {'success':>8} {'proper':>8} {'target':>8} {'errors':>6} {'cost med':>9} {'solve ms':>9}"
    lines = [(head + "  " if head else "") + cols]
    lines.append("-" * len(lines[0]))

    def line(lbl: str, st: dict) -> str:
        tr = f"{st['finished']}/{st['planned']}"
        return (f"{lbl}{tr:>9} {_pct(st['success_rate']):>8} {_pct(st['proper_switch_rate']):>8} "
                f"{_pct(st['target_rate']):>8} {st['errors']:>6} {_num(st['cost_median']):>9} "
                f"{_num(st['solve_ms_median'], '.3g'):>9}")

    for g in s.groups:
        lbl = "  ".join(f"{g['labels'][n]:<{w}}" for n, w in zip(names, widths))
        lines.append(line(lbl + "  " if lbl else "", g))
    if len(s.groups) > 1 or not names:
        width = len(head) + 2 if head else 0
        lines.append(line(f"{'all':<{width}}", s.total))
    return "\n".join(lines)


_METRICS = {"success": "success_rate", "proper_switch": "proper_switch_rate", "target_reached": "target_rate"}


def plot_heatmap(s: CampaignSummary, path: str | os.PathLike, *, x: str | None = None, y: str | None = None,
                 metric: str = "success", max_panels: int = 24) -> Path:
    """Heat map of a rate (``metric``: success | proper_switch | target_reached) over two axes (``x``
    columns, ``y`` rows; defaults: the first two axes), one panel per combination of the other axes;
    each cell is annotated with the rate and ``successes/finished``; grey: nothing finished yet."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if metric not in _METRICS:
        raise ConfigError(f"--metric: must be one of {', '.join(_METRICS)}, got {metric!r}")
    names = [ax.name for ax in s.axes]
    for opt, val in (("--x", x), ("--y", y)):
        if val is not None and val not in names:
            raise ConfigError(f"{opt}: {val!r} is not an axis of this summary (axes: {', '.join(names) or 'none'})")
    if x is not None and x == y:
        raise ConfigError("--y: must differ from --x")
    rest = [n for n in names if n not in (x, y)]
    if x is None and rest:
        x = rest.pop(0)
    if y is None and rest:
        y = rest.pop(0)
    axis = {ax.name: ax for ax in s.axes}
    pos = {n: i for i, n in enumerate(names)}
    facets = list(itertools.product(*[range(len(axis[n].labels)) for n in rest]))
    if len(facets) > max_panels:
        raise ConfigError(f"--x/--y: {len(facets)} panels for the other axes ({', '.join(rest)}); pick the two "
                          "axes to draw with --x and --y among fewer cells, or summarize fewer axes")
    key = _METRICS[metric]
    xl = axis[x].labels if x else [""]
    yl = axis[y].labels if y else [""]
    ncols = min(len(facets), 3)
    nrows = math.ceil(len(facets) / ncols)
    fw = max(3.2, 0.9 * len(xl) + 1.8)
    fh = max(2.4, 0.6 * len(yl) + 1.4)
    fig, axs = plt.subplots(nrows, ncols, figsize=(fw * ncols + 1.0, fh * nrows + 0.6), squeeze=False,
                            layout="constrained")
    cmap = plt.get_cmap("RdYlGn").with_extremes(bad="#d0d0d0")
    im = None
    count_key = {"success": "success", "proper_switch": None, "target_reached": None}[metric]
    for k, facet in enumerate(facets):
        a = axs[k // ncols][k % ncols]
        Z = np.full((len(yl), len(xl)), np.nan)
        text = [["" for _ in xl] for _ in yl]
        for g in s.groups:
            idx = g["index"]
            if any(idx[pos[n]] != facet[j] for j, n in enumerate(rest)):
                continue
            ix = idx[pos[x]] if x else 0
            iy = idx[pos[y]] if y else 0
            val = g[key]
            if g["finished"]:
                Z[iy, ix] = val
                hits = g["success"] if count_key else round(val * g["finished"])
                text[iy][ix] = f"{100 * val:.0f}%\n{hits}/{g['finished']}"
            else:
                text[iy][ix] = f"-\n0/{g['planned']}"
        im = a.imshow(np.ma.masked_invalid(Z), cmap=cmap, vmin=0.0, vmax=1.0, origin="lower", aspect="auto")
        for iy in range(len(yl)):
            for ix in range(len(xl)):
                a.text(ix, iy, text[iy][ix], ha="center", va="center", fontsize=8)
        a.set_xticks(range(len(xl)), xl, fontsize=8, rotation=30 if max(map(len, xl)) > 6 else 0)
        a.set_yticks(range(len(yl)), yl, fontsize=8)
        a.set_xlabel(x or "")
        a.set_ylabel(y or "")
        title = ", ".join(f"{n}={axis[n].labels[facet[j]]}" for j, n in enumerate(rest))
        if title:
            a.set_title(title, fontsize=9)
    for k in range(len(facets), nrows * ncols):
        axs[k // ncols][k % ncols].axis("off")
    tot = s.total
    fig.suptitle(f"{metric.replace('_', ' ')} rate per cell ({tot['finished']}/{tot['planned']} trials finished, "
                 f"{_pct(tot[key])} overall)", fontsize=10)
    if im is not None:
        fig.colorbar(im, ax=axs.ravel().tolist(), shrink=0.85, label=f"{metric.replace('_', ' ')} rate")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# ============================================================================ benchmark helpers
def thesis_campaign(replicates: int, *, Ns_max: int | None = None, seed: int = 0) -> Campaign:
    """The thesis-ch5 example (robust MPC, planned rule, uniform perturbations) as a one-cell campaign."""
    from twostage.config.core import load_config
    from twostage.examples import example_path

    cfg = load_config(example_path("thesis-ch5"))
    cfg["simulation"] = {"sampler": "uniform", "seed": seed}
    if Ns_max is not None:
        cfg["controller"]["Ns_max"] = int(Ns_max)
    cfg["sweep"] = {"replicates": int(replicates)}
    return load_campaign(cfg, label="example:thesis-ch5")


def bench_run(kind: str, workers: int | None, n_trials: int, *, seed: int = 0, Ns_max: int | None = None,
              scheduler: Any = None) -> dict:
    """``n_trials`` thesis-ch5 trials on a fresh executor (``kind``: inprocess | pool | dask), closed
    afterwards.  Returns ``executor``, ``workers``, ``startup_s`` (executor start), ``run_s`` (first
    submit to last row: includes the per-process solver builds), ``trials_per_s = n / run_s``,
    ``builds`` (solver builds) and ``results`` (the rows without timing fields, in trial order)."""
    from twostage.parallel import make_executor

    camp = thesis_campaign(n_trials, Ns_max=Ns_max, seed=seed)
    t0 = time.perf_counter()
    ex = make_executor(kind, workers=workers, scheduler=scheduler if kind == "dask" else None)
    try:
        if kind == "inprocess":
            clear_cache()                                  # count the build like the other executors do
        t1 = time.perf_counter()
        rows = list(iter_rows(camp, ex))
        t2 = time.perf_counter()
        label, n_workers = ex.label, ex.workers
    finally:
        ex.close()
    rows.sort(key=lambda r: (r["cell"], r["replicate"]))
    return {"executor": label, "workers": n_workers, "n_trials": len(rows), "startup_s": t1 - t0,
            "run_s": t2 - t1, "trials_per_s": len(rows) / (t2 - t1), "builds": sum(bool(r["built"]) for r in rows),
            "errors": sum(r["error"] is not None for r in rows), "results": [comparable(r) for r in rows]}
