"""Campaign specs: the ``sweep`` section of a ``denied_area`` configuration, checked and expanded into
cells and trials, with the seed of every trial.

Spec (see ``docs/campaigns.md``)::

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
into the base configuration (``weights.R``, ``controller.Ns``).  Random distributions
(:data:`DISTRIBUTIONS`): ``{uniform: [lo, hi]}`` (numbers, or two lists for a vector parameter),
``{loguniform: [lo, hi]}``, ``{integers: [lo, hi]}`` (inclusive) and ``{choice: [v1, v2, ..]}``.

Trial identity and seeds: trial ``(cell, replicate)`` runs on ``numpy.random.default_rng(seed)``
with ``seed = SeedSequence(campaign_seed, spawn_key=(0, cell, replicate)).generate_state(1, uint64)``
(``spawn_key=(1, replicate)`` with ``common_random_numbers: true``: every cell then sees the same
perturbation draws for a replicate, which pairs the cells).  Random sample ``i`` is drawn from
``SeedSequence(campaign_seed, spawn_key=(2, i))``.  So a row depends only on the spec, never on the
executor, the worker count or the order of completion; its ``seed`` alone reproduces the trial.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from twostage.config.loader import load_config
from twostage.config.registry import problem_name, schema_for
from twostage.defaults import LIMITS
from twostage.errors import ConfigError
from twostage.jsonio import to_jsonable
from twostage.values import check_keys, choice, did_you_mean, flag, kind_of, parse_int, parse_number, parse_vector

__all__ = ["PARAMETERS", "DISTRIBUTIONS", "MAX_CAMPAIGN_TRIALS", "FORMAT_VERSION", "Cell", "Trial", "Campaign",
           "load_campaign"]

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

#: Most trials one campaign may expand to (cells x replicates).
MAX_CAMPAIGN_TRIALS = LIMITS["trials"]

#: Version of the manifest format (``campaign.json``).
FORMAT_VERSION = 1


# ============================================================================ small helpers
def canonical(obj: Any) -> str:
    """Canonical JSON text of ``obj`` (sorted keys, no spaces): equal values give equal text."""
    return json.dumps(to_jsonable(obj), sort_keys=True, separators=(",", ":"))


def format_value(v: Any) -> str:
    """A parameter value as cell labels show it (``0.05``, ``[10,0,2,-5]``, ``true``)."""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(format_value(x) for x in v) + "]"
    return str(v)


def one_line(text: Any) -> str:
    """``text`` with every run of white space (newlines too) replaced by one space."""
    return " ".join(str(text).split())


# ============================================================================ spec parsing
def _check_value(name: str, kind: str, value: Any, key: str, n: int | None) -> Any:
    """One value of parameter ``name`` -> normalised JSON-able value (errors name ``key``)."""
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
        return parse_int(value, key, minimum=1, maximum=LIMITS["steps"])
    if kind.startswith("choice:"):
        return choice(value, key, kind.split(":", 1)[1].split(","))
    # a key path into the base configuration: any YAML value
    return json.loads(canonical(value))


def _param_kind(name: Any, key: str, base: Mapping) -> tuple[str, str]:
    """(config path, kind) of a sweep parameter name; checks key paths against the base config."""
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{key}: parameter names must be strings, got {kind_of(name)}")
    if name == "seed":
        raise ConfigError(f"{key}.seed: the seed is not a grid parameter; set sweep.seed (the campaign seed) and "
                          "sweep.replicates (trials per cell, each with its own seed)")
    if name in PARAMETERS:
        return PARAMETERS[name]
    if "." not in name:
        hint = did_you_mean(name, PARAMETERS)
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
    try:                                    # a key of the configuration schema (its values: checked per cell)
        schema_for("denied_area").lookup(name)
    except KeyError as err:
        raise ConfigError(f"{key}.{err.args[0]}") from None
    return name, "any"


def _parse_grid(sec: Any, base: Mapping, n: int | None) -> dict[str, list]:
    if not isinstance(sec, Mapping):
        raise ConfigError(f"sweep.grid: must be a mapping of parameter: [values], got {kind_of(sec)}")
    grid: dict[str, list] = {}
    for name, values in sec.items():
        _, kind = _param_kind(name, "sweep.grid", base)
        key = f"sweep.grid.{name}"
        if not isinstance(values, (list, tuple)):
            raise ConfigError(f"{key}: must be a list of values, got {kind_of(values)}")
        if len(values) == 0:
            raise ConfigError(f"{key}: must not be empty")
        if kind == "vector" and all(not isinstance(x, (list, tuple)) for x in values):
            raise ConfigError(f"{key}: must be a list of vectors (e.g. [[10, 0, 2, -5], [8, 0, 1, -3]])")
        vals = [_check_value(name, kind, x, f"{key}[{i}]", n) for i, x in enumerate(values)]
        seen: dict[str, int] = {}
        for i, x in enumerate(vals):
            c = canonical(x)
            if c in seen:
                raise ConfigError(f"{key}[{i}]: duplicate of {key}[{seen[c]}] ({format_value(x)})")
            seen[c] = i
        grid[name] = vals
    return grid


def _parse_distribution(name: str, kind: str, spec: Any, key: str, n: int | None) -> dict:
    if not isinstance(spec, Mapping) or len(spec) != 1:
        raise ConfigError(f"{key}: must be one distribution, e.g. {{uniform: [lo, hi]}} (one of "
                          f"{', '.join(DISTRIBUTIONS)}), got {kind_of(spec) if not isinstance(spec, Mapping) else 'a mapping with ' + str(len(spec)) + ' keys'}")
    (dist, args), = spec.items()
    if dist not in DISTRIBUTIONS:
        hint = did_you_mean(dist, DISTRIBUTIONS)
        raise ConfigError(f"{key}.{dist}: unknown distribution (one of {', '.join(DISTRIBUTIONS)}){hint}")
    dkey = f"{key}.{dist}"
    if dist == "choice":
        if not isinstance(args, (list, tuple)) or not args:
            raise ConfigError(f"{dkey}: must be a non-empty list of values")
        return {"choice": [_check_value(name, kind, x, f"{dkey}[{i}]", n) for i, x in enumerate(args)]}
    if kind.startswith("choice:"):
        raise ConfigError(f"{dkey}: {name} takes names; use {{choice: [...]}}")
    if not isinstance(args, (list, tuple)) or len(args) != 2:
        raise ConfigError(f"{dkey}: must be [lo, hi], got {kind_of(args)}")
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
        raise ConfigError(f"sweep.random: must be a mapping (samples: K and parameter: distribution), got {kind_of(sec)}")
    if "samples" not in sec:
        raise ConfigError("sweep.random.samples: missing required key (number of random draws)")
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
    """One grid cell (or random sample).

    Attributes
    ----------
    index : int
        Position in :attr:`Campaign.cells` (the ``cell`` of its rows).
    params : dict
        Parameter name -> value of this cell (JSON-able).
    config : dict
        The base configuration with the parameters applied (a complete ``denied_area`` configuration).
    """

    index: int
    params: dict
    config: dict

    @property
    def label(self) -> str:
        """``box=0.05 d2=2`` (``base`` for a campaign without parameters)."""
        return " ".join(f"{k}={format_value(v)}" for k, v in self.params.items()) or "base"


@dataclass(frozen=True)
class Trial:
    """Trial ``(cell, replicate)`` and ``seed``, the seed of its ``numpy.random.default_rng``."""

    cell: int
    replicate: int
    seed: int

    @property
    def key(self) -> tuple[int, int]:
        """``(cell, replicate)``."""
        return (self.cell, self.replicate)


@dataclass
class Campaign:
    """An expanded campaign (see the module docstring), made by :func:`load_campaign`.

    Attributes
    ----------
    base : dict
        The effective base configuration: without ``sweep``, ``simulation`` reduced to the per-trial
        keys (``sampler``, ``switch_margin``).
    grid : dict
        Grid parameter -> list of its (checked) values.
    random : dict
        Random parameter -> its distribution (``{"uniform": [lo, hi]}``, ...).
    samples : int
        Random draws per grid cell (0 without ``random``).
    replicates : int
        Trials per cell.
    seed : int
        The campaign seed.
    common_random_numbers : bool
        Replicate ``r`` of every cell uses the same seed.
    cells : list of Cell
        In grid order (last key fastest), random samples innermost.
    source : str
        Where the configuration came from (a path, ``example:NAME``, ``<mapping>``).
    workers, scheduler : optional
        ``sweep.workers`` / ``sweep.scheduler`` (the executor defaults of the file).
    """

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
        """Cells x replicates."""
        return len(self.cells) * self.replicates

    @property
    def axes(self) -> list[str]:
        """The grid parameters."""
        return list(self.grid)

    @property
    def base_hash(self) -> str:
        """16 hex digits of the SHA-256 of the base configuration (a resumed campaign must keep it)."""
        return hashlib.sha256(canonical(self.base).encode()).hexdigest()[:16]

    def trial_seed(self, cell: int, replicate: int) -> int:
        """The seed of trial ``(cell, replicate)`` (see the module docstring)."""
        key = (1, replicate) if self.common_random_numbers else (0, cell, replicate)
        return int(np.random.SeedSequence(self.seed, spawn_key=key).generate_state(1, np.uint64)[0])

    def trials(self) -> list[Trial]:
        """Every trial, cell by cell (replicates innermost)."""
        return [Trial(c.index, r, self.trial_seed(c.index, r)) for c in self.cells for r in range(self.replicates)]

    def describe(self) -> str:
        """One line: ``6 cells (box (3) x d2 (2)) x 5 replicates = 30 trials, campaign seed 0``."""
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
        """The content of ``campaign.json`` (without ``runs``; see ``docs/campaigns.md``)."""
        return to_jsonable({
            "format": FORMAT_VERSION, "source": self.source, "base": self.base, "base_hash": self.base_hash,
            "grid": self.grid, "random": self.random, "samples": self.samples, "replicates": self.replicates,
            "seed": self.seed, "common_random_numbers": self.common_random_numbers,
            "cells": [{"cell": c.index, "params": c.params} for c in self.cells]})


def load_campaign(source: Any, *, label: str | None = None) -> Campaign:
    """Check and expand a ``denied_area`` configuration with a ``sweep`` section.

    Parameters
    ----------
    source : str, os.PathLike, resource or mapping
        The configuration (a YAML file, an embedded example's resource, or a mapping).
    label : str, optional
        What :attr:`Campaign.source` records (default: the path, or ``<mapping>``).

    Returns
    -------
    Campaign
        The cells (grid x random draws) and the trials' seeds.

    Raises
    ------
    ConfigError
        A spec error, naming its key (``sweep.grid.d2[1]: must be a number, ...``). Whether every cell
        is a valid problem is checked when it runs (:func:`twostage.campaign.run_campaign`).
    """
    cfg = load_config(source)
    name = label or (str(source) if not isinstance(source, Mapping) else "<mapping>")
    problem_name(cfg, ["denied_area"])
    if "sweep" not in cfg:
        raise ConfigError("sweep: missing section (a campaign needs sweep.grid and/or sweep.random, or at least "
                          "sweep.replicates)")
    sec = cfg["sweep"]
    if not isinstance(sec, Mapping):
        raise ConfigError(f"sweep: must be a mapping of keys, got {kind_of(sec)}")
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
    crn = flag(sec.get("common_random_numbers", False), "sweep.common_random_numbers")
    workers = (parse_int(sec["workers"], "sweep.workers", minimum=1, maximum=LIMITS["workers"])
               if "workers" in sec else None)
    scheduler = sec.get("scheduler")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise ConfigError(f"sweep.scheduler: must be 'local' or an address such as tcp://HOST:8786, got "
                          f"{kind_of(scheduler)}")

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
            cells.append(Cell(len(cells), to_jsonable(params), c))
    return Campaign(base=base, grid=grid, random=random, samples=samples if random else 0, replicates=replicates,
                    seed=seed, common_random_numbers=crn, cells=cells, source=name, workers=workers,
                    scheduler=scheduler)
