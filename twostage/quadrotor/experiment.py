"""Section 6.4.7: the denied-area experiment on the simulated Ar.Drone, as a Monte Carlo study.

:func:`solve_quadrotor_denied_area` flies the Monte Carlo flights of a
:class:`~twostage.quadrotor.problem.QuadrotorDeniedAreaProblem` (the experiment itself is described
in :mod:`twostage.quadrotor.problem`) through the one executor layer, :func:`twostage.parallel.run_tasks`:
in this process or in worker processes (each builds the CasADi objects and warms the solvers up once;
the compiled (P9) library comes from the cache), with the same flights for any worker count.  Ctrl-C
raises :class:`twostage.results.PartialResult` holding exactly the finished flights.

Its configuration (``problem: quadrotor_denied_area``) is read by :mod:`twostage.config.quadrotor`.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from twostage.errors import ConfigError
from twostage.options import check_option
from twostage.parallel import ExecutorError, Interrupted, Setup, run_tasks
from twostage.quadrotor.p9_timing import time_solves
from twostage.quadrotor.problem import QuadrotorDeniedAreaProblem, TrialRecord
from twostage.quadrotor.result import QuadrotorDeniedAreaResult
from twostage.quadrotor.settings import SIMULATION
from twostage.results import PartialResult
from twostage.workload import check_quadrotor

__all__ = ["solve_quadrotor_denied_area"]

#: Label given to ``progress.start``.
PROGRESS_LABEL = "quadrotor flights"


# ============================================================================ Monte Carlo
def _warmed_up(problem: QuadrotorDeniedAreaProblem) -> QuadrotorDeniedAreaProblem:
    """Per-worker state of the flights: the problem with its solvers built and warmed up."""
    problem.warm_up()
    return problem


def _fly(problem: QuadrotorDeniedAreaProblem, task: tuple[int, np.random.SeedSequence]) -> TrialRecord:
    index, seedseq = task
    return problem.fly(index, seedseq)


def solve_quadrotor_denied_area(problem: QuadrotorDeniedAreaProblem, *, trials: int = SIMULATION["trials"],
                                seed: int = SIMULATION["seed"], workers: int = SIMULATION["workers"],
                                scheduler: Any = None, progress: Any = None) -> QuadrotorDeniedAreaResult:
    """Fly the Monte Carlo flights of the Section 6.4.7 experiment.

    Parameters
    ----------
    problem : QuadrotorDeniedAreaProblem
        The experiment (identified model, sets, (P9)).
    trials : int
        Number of flights; flight ``i`` draws from ``SeedSequence(seed).spawn(trials)[i]``.
    seed : int
        Monte Carlo seed (``>= 0``).
    workers : int
        Worker processes (1: this process).  The flights do not depend on it.
    scheduler : optional
        A Dask scheduler (``"local"`` or an address), as for :func:`twostage.parallel.make_executor`.
    progress : optional
        None, a callable ``progress(done, total, record)`` called after each flight, or an object that
        also has ``start(label)`` and ``finish()`` (called around the flights).

    Returns
    -------
    QuadrotorDeniedAreaResult
        The flights ordered by index.

    Raises
    ------
    twostage.results.PartialResult
        On Ctrl-C (also one raised by ``progress``): its ``result`` holds exactly the finished flights
        and exports ``"partial": true``.
    twostage.parallel.ExecutorError
        A worker process died: its ``partial`` holds the finished flights likewise.
    """
    if not isinstance(problem, QuadrotorDeniedAreaProblem):
        raise ConfigError("problem: must be a QuadrotorDeniedAreaProblem (see build_quadrotor_denied_area)")
    # the counts checked as the YAML's simulation keys, and the flight logs' memory, before any flight
    trials, seed, workers = (check_option(k, val) for k, val in (("trials", trials), ("seed", seed),
                                                                 ("workers", workers)))
    check_quadrotor(dataclasses.asdict(problem.settings), trials=trials)
    tasks = list(enumerate(np.random.SeedSequence(seed).spawn(trials)))
    start, finish = getattr(progress, "start", None), getattr(progress, "finish", None)
    if start is not None:
        start(PROGRESS_LABEL)
    t0 = time.perf_counter()
    try:
        records = run_tasks(_fly, tasks, setup=Setup(_warmed_up, problem), workers=workers, scheduler=scheduler,
                            progress=progress)
    except (Interrupted, ExecutorError) as stop:      # Ctrl-C, or a worker process died: keep the finished
        died = isinstance(stop, ExecutorError)
        done = [stop.results[i] for i in sorted(stop.results)]
        partial = QuadrotorDeniedAreaResult(problem, done, seed, workers, time.perf_counter() - t0, partial=True,
                                            partial_reason="a worker process died" if died
                                            else "interrupted by the user")
        what = f"{len(done)} finished flight(s)"
        if died:
            stop.partial, stop.what = partial, what
            raise
        raise PartialResult(partial, what) from None
    finally:
        if finish is not None:
            finish()
    wall = time.perf_counter() - t0
    raw = None
    p9 = problem.p9()
    if p9.build_info is not None and p9.backend == "compiled":
        states = np.array([r.switch_state_used for r in records])
        raw = time_solves(p9, 2000, backends=("compiled",), states=states).get("compiled")
    return QuadrotorDeniedAreaResult(problem, records, seed, workers, wall, raw)

