"""Running a campaign: the trial task (one row per trial, solvers cached per worker) and
:func:`run_campaign`, which runs the unfinished trials on a :mod:`twostage.parallel` executor and
appends their rows to the store as they finish.

:func:`run_trial` builds the problem and controller of a cell once per worker process (thread) and
keeps the last :data:`CACHE_SIZE` of them: CasADi solvers are built when a new cell (a new
problem/controller configuration; a new ``x0`` alone reuses them, except for the nominal
controller, whose plan depends on ``x0``) first reaches that process.  A failing trial is a row with
``error`` set (and ``success: false``), never a crash.
"""
from __future__ import annotations

import copy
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

from twostage.campaign.spec import Campaign, Cell, Trial, canonical, one_line
from twostage.campaign.store import ROWS_FILE, TrialStore, check_resume, latest_rows
from twostage.config.denied_area import build_denied_area
from twostage.environment import environment
from twostage.denied import make_controller_factory, make_sampler, simulate_trial
from twostage.errors import ConfigError
from twostage.jsonio import to_jsonable
from twostage.parallel import InProcessExecutor
from twostage.values import parse_vector

__all__ = ["TIMING_FIELDS", "ROW_FIELDS", "CACHE_SIZE", "clear_cache", "trial_task", "run_trial", "comparable",
           "iter_rows", "CampaignRun", "run_campaign"]

#: Row fields that depend on the machine or executor (left out of reproducibility comparisons).
TIMING_FIELDS = ("solve_ms_median", "solve_ms_mean", "solve_ms_max", "solve_ms_total", "build_s", "built",
                 "wall_s", "pid", "host", "executor")
#: Fields of a row, in order.
ROW_FIELDS = ("cell", "replicate", "seed", "params", "success", "near_boundary", "proper_switch",
              "target_reached", "switched_outside", "switch_step", "N", "switch_reason", "switch_distance",
              "terminal_norm", "cost", "false_infeasible", "subproblems", "iterations", "solve_outcomes",
              *TIMING_FIELDS, "error")
_OUTCOME_FIELDS = ("near_boundary", "proper_switch", "target_reached", "switched_outside", "switch_step", "N",
                   "switch_reason", "switch_distance", "terminal_norm", "cost", "false_infeasible", "subproblems",
                   "iterations", "solve_outcomes", "solve_ms_median", "solve_ms_mean", "solve_ms_max",
                   "solve_ms_total")

#: Problems/controllers kept per worker process (thread); least recently used ones are dropped.
CACHE_SIZE = 4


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


class _Setup:
    """A cell's problem, controller and samplers in one worker (``error``: the build failed)."""

    def __init__(self, cfg: Mapping):
        t0 = time.perf_counter()
        self.error: str | None = None
        self.samplers: dict = {}
        try:
            self.problem, settings = build_denied_area(copy.deepcopy(cfg))
            self.controller_spec = settings["controller"]
            self.controller = make_controller_factory(self.controller_spec)(self.problem)
        except Exception as exc:  # noqa: BLE001 - becomes the error of every trial of the cell
            self.error = _error_text(exc)
        self.build_s = time.perf_counter() - t0

    def sampler(self, name: str):
        if name not in self.samplers:
            self.samplers[name] = make_sampler(name, self.problem.W)
        return self.samplers[name]


def _error_text(exc: BaseException) -> str:
    if isinstance(exc, ConfigError):
        return one_line(exc)
    return one_line(f"{type(exc).__name__}: {exc}")


def _setup_for(cfg: Mapping) -> tuple[_Setup, bool, Any]:
    """The cached setup of ``cfg`` -> (setup, built now, x0 to pass to the trial or None)."""
    cache = _cache()
    ctype = (cfg.get("controller") or {}).get("type") if isinstance(cfg.get("controller"), Mapping) else None
    solver_cfg = {k: v for k, v in cfg.items() if k != "simulation"}
    x0 = None
    if ctype != "nominal" and "x0" in solver_cfg:   # x0 only matters per trial (not for the nominal plan)
        x0 = solver_cfg.pop("x0")
    key = canonical(solver_cfg)
    full_key = canonical({k: v for k, v in cfg.items() if k != "simulation"})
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
        margin = sim.get("switch_margin")   # None: 0.375 x the area radius (simulate_trial)
        rec = simulate_trial(pr, None, sampler, np.random.default_rng(int(task["seed"])), controller=setup.controller,
                             x0=x0, switch_margin=margin, index=int(task["replicate"]), record_errors=False)
        outer = [1000.0 * t for t in rec.step_times[: rec.switch_step + 1]]
        row.update(
            success=rec.success, near_boundary=rec.near_boundary, proper_switch=rec.proper_switch,
            target_reached=rec.target_reached,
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
    return to_jsonable(row)


def _failed_row(task: Mapping, exc: BaseException) -> dict:
    """The row of a task whose execution failed outside :func:`run_trial` (e.g. its worker died)."""
    row = _empty_row(task)
    row.update(pid=None, host=None, error=_error_text(exc))
    return to_jsonable(row)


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
    def error_of(cell: Cell) -> str | None:
        try:
            build_denied_area(copy.deepcopy(cell.config))
        except ConfigError as err:
            return one_line(err)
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
        cfg_key = canonical(campaign.cells[i].config)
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

    Parameters
    ----------
    campaign : Campaign
        The expanded campaign (:func:`load_campaign`).
    directory : path
        The campaign directory (rows file and manifest).
    executor : Executor, callable or None
        An :class:`~twostage.parallel.Executor` (left open), a zero-argument factory of one (called only
        when there is something to run, after every check; closed afterwards) or None (in-process).
    resume : bool
        Continue the campaign already in ``directory`` (else it must not hold one).
    max_trials : int, optional
        Run at most this many now.
    retry_errors : bool
        Also rerun trials whose stored row has an error (the new row supersedes it).
    progress : callable, optional
        ``progress(done, to_run, row)`` after every row.
    on_start : callable, optional
        ``on_start(info)`` once the plan is known (``planned``, ``finished_before``, ``to_run``,
        ``dropped_partial``, ``executor``).
    keep_rows : bool
        Keep the new rows in the returned run.

    Returns
    -------
    CampaignRun
        What ran; a ``KeyboardInterrupt`` stops the run cleanly (rows written so far are kept and
        ``interrupted`` is set).
    """
    from twostage import __version__  # the package's __init__ (which imports this package lazily)

    if max_trials is not None and int(max_trials) < 1:
        raise ConfigError(f"max_trials: must be at least 1, got {max_trials}")
    store = TrialStore(directory)
    if store.exists() and not resume:
        n = len(store.read_rows())
        raise ConfigError(f"out_dir: {store.dir} already holds a campaign ({n} trial row{'s' if n != 1 else ''} in "
                          f"{ROWS_FILE}); pass resume=True to continue it, or choose another out_dir")
    manifest = store.read_manifest() if resume else None
    rows = store.read_rows() if resume else []
    dropped = store.dropped_partial
    if resume:
        check_resume(campaign, store, manifest, rows)
    latest = latest_rows(rows)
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
                         "version": __version__, "environment": environment()})
        man["runs"] = runs
        store.write_manifest(man)
        t0 = time.perf_counter()
        if ex is not None:
            store.open()
            rows_in = iter_rows(campaign, ex, todo)     # held: closed only after a terminate()
            try:
                for row in rows_in:
                    store.append(row)
                    ran += 1
                    errors += row.get("error") is not None
                    if keep_rows:
                        kept.append(row)
                    if progress is not None:
                        progress(ran, len(todo), row)
            except KeyboardInterrupt:
                if own:
                    ex.terminate()                  # kill the running trials now
                raise
            finally:
                rows_in.close()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        store.close()
        if own and ex is not None:
            ex.close()
    wall = time.perf_counter() - t0
    finished = latest_rows(store.read_rows())
    remaining = sum(1 for t in campaign.trials() if t.key not in finished)
    return CampaignRun(store.dir, campaign.n_trials, before, ran, errors, remaining, wall, label,
                       ex.workers if ex is not None else 0, dropped, interrupted, kept)
