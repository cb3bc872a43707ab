"""Monte Carlo simulation of the denied-area controllers under the perturbed dynamics (5.6).

``x_{k+1} = A^D x_k + B^D u_k + w_k`` with ``w_k`` drawn from the perturbation polytope ``W`` by a
*sampler*; a controller from :mod:`twostage.denied.core` is asked for ``u_k`` at every step with the
measurement ``x_k`` while it has not switched and ``None`` afterwards (no measurement inside the
denied area).  The trial ends at the controller's terminal step ``N = switch_step + inner_steps``.

Samplers (``sampler(rng, k) -> w_k``, stateless, so every trial is reproducible from its own
``numpy.random.Generator``):

* :class:`UniformSampler` - uniform in ``W``: exact for a box; for a general polytope rejection from
  the bounding box (exact) or, when the acceptance rate is below ``min_acceptance``, independent
  hit-and-run chains from the Chebyshev centre (approximately uniform, ``burn_in`` steps per draw);
* :class:`VertexSampler` - uniform over the vertices of ``W``;
* :class:`SequenceSampler` - a user-given sequence (checked to lie in ``W``).

:func:`simulate_trial` runs one trial and returns a :class:`TrialRecord`; :func:`run_monte_carlo` runs
many, optionally in worker processes (``concurrent.futures.ProcessPoolExecutor``, each worker builds
its controller - and so its IPOPT instances - once).  Trial ``i`` always uses the generator of
``SeedSequence(seed).spawn(n_trials)[i]``, so the records do not depend on the worker count.
:func:`summarize` gives the rates and statistics.

Success criteria (per trial):

* proper switch: the switching position (the state at ``switch_step``, where the inner stage starts)
  is outside the denied area and within ``switch_margin`` of it:
  ``d1 <= |x_p|_{D_p} <= d1 + switch_margin`` (default :data:`DEFAULT_SWITCH_MARGIN`);
  ``switched_outside`` is the first inequality alone;
* target reached: ``|x_N,p|_{D_p} <= d2``;
* success: both.
"""
from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import multiprocessing as mp
import numpy as np

from twostage import _validate as v
from twostage.errors import ConfigError, SolverError
from twostage.sets.core import Polytope

__all__ = [
    "DEFAULT_SWITCH_MARGIN",
    "UniformSampler",
    "VertexSampler",
    "SequenceSampler",
    "TrialRecord",
    "MonteCarloResult",
    "MonteCarloInterrupted",
    "simulate_trial",
    "run_monte_carlo",
    "summarize",
    "trial_rngs",
    "check_record",
]


#: Default ``switch_margin`` (position units beyond ``d1``).  The optimisers place the PSSS where the
#: cost trade-off puts it - (5.41) is often inactive - up to ~1.1 beyond the boundary in the thesis
#: example; a margin of 1.5 accepts that and still flags switching far away (Fig. 5.9).  The summary
#: reports the switching-distance distribution and the plain "outside" rate as well.
DEFAULT_SWITCH_MARGIN = 1.5


# ============================================================================ samplers
def _polytope(W) -> Polytope:
    if not isinstance(W, Polytope):
        raise ConfigError("W: must be a twostage.sets.core.Polytope (e.g. problem.W)")
    return W


class UniformSampler:
    """Uniform distribution on the polytope ``W``.

    ``method``: ``"auto"`` (box -> ``"box"``; else ``"rejection"`` if its acceptance rate is at least
    ``min_acceptance``, otherwise ``"hit-and-run"``), or one of those names.
    """

    name = "uniform"

    def __init__(self, W: Polytope, *, method: str = "auto", min_acceptance: float = 0.02, burn_in: int = 200):
        self.W = _polytope(W)
        self.burn_in = int(burn_in)
        G, g = self.W.H
        self.G, self.g = np.asarray(G), np.asarray(g)
        lo = self.W.vertices.min(axis=0)
        hi = self.W.vertices.max(axis=0)
        self.lo, self.hi = lo, hi
        if method == "auto":
            if self.W.is_box:
                method = "box"
            else:
                test = np.random.default_rng(0).uniform(lo, hi, size=(4000, lo.size))
                acc = float(np.mean(np.all(test @ self.G.T <= self.g, axis=1)))
                method = "rejection" if acc >= min_acceptance else "hit-and-run"
        if method not in ("box", "rejection", "hit-and-run"):
            raise ConfigError(f"method: must be 'auto', 'box', 'rejection' or 'hit-and-run', got {method!r}")
        if method == "box" and not self.W.is_box:
            raise ConfigError("method: 'box' needs an axis-aligned box W")
        self.method = method
        if method == "hit-and-run":
            self.center = self._chebyshev_center()

    def _chebyshev_center(self) -> np.ndarray:
        from scipy.optimize import linprog
        G, g = self.G, self.g
        d = G.shape[1]
        norms = np.linalg.norm(G, axis=1)
        res = linprog(np.r_[np.zeros(d), -1.0], A_ub=np.c_[G, norms], b_ub=g,
                      bounds=[(None, None)] * d + [(0, None)], method="highs")
        if res.status != 0 or res.x[-1] <= 0:
            raise ConfigError("W: has no interior; uniform sampling is undefined (use VertexSampler)")
        return res.x[:d]

    def __call__(self, rng: np.random.Generator, k: int) -> np.ndarray:
        if self.method == "box":
            return rng.uniform(self.lo, self.hi)
        if self.method == "rejection":
            while True:
                x = rng.uniform(self.lo, self.hi)
                if np.all(self.G @ x <= self.g):
                    return x
        x = self.center.copy()
        for _ in range(self.burn_in):
            d = rng.standard_normal(x.size)
            d /= np.linalg.norm(d)
            a = self.G @ d
            b = self.g - self.G @ x
            with np.errstate(divide="ignore"):
                t = b / a
            tmax = np.min(t[a > 0]) if np.any(a > 0) else 0.0
            tmin = np.max(t[a < 0]) if np.any(a < 0) else 0.0
            x = x + rng.uniform(tmin, tmax) * d
        return x

    def describe(self) -> str:
        return f"uniform ({self.method})"


class VertexSampler:
    """Uniform over the vertices of ``W`` (the extreme perturbations)."""

    name = "vertex"

    def __init__(self, W: Polytope):
        self.W = _polytope(W)
        self.V = np.array(self.W.vertices)

    def __call__(self, rng: np.random.Generator, k: int) -> np.ndarray:
        return self.V[rng.integers(len(self.V))].copy()

    def describe(self) -> str:
        return f"vertex ({len(self.V)} vertices)"


class SequenceSampler:
    """A given sequence ``w_0, w_1, ..`` (K, n); every entry must lie in ``W`` (if given)."""

    name = "sequence"

    def __init__(self, sequence, W: Polytope | None = None, *, tol: float = 1e-9):
        S = v.finite_array(sequence, "sequence", ndim=2)
        if W is not None:
            inside = np.asarray(_polytope(W).contains(S, tol=tol))
            if not np.all(inside):
                raise ConfigError(f"sequence: entry {int(np.argmin(inside))} is not in W")
        self.seq = S

    def __call__(self, rng: np.random.Generator, k: int) -> np.ndarray:
        if k >= len(self.seq):
            raise ConfigError(f"sequence: has {len(self.seq)} entries, step {k} needs more")
        return self.seq[k].copy()

    def describe(self) -> str:
        return f"sequence ({len(self.seq)} steps)"


# ============================================================================ records
_TIMING_FIELDS = ("step_times", "wall_time")


@dataclass
class TrialRecord:
    """One simulated trial (arrays: ``states`` (N+1, n) = ``x_0..x_N``, ``controls`` (N, m),
    ``perturbations`` (N, n) with ``x_{k+1} = A^D x_k + B^D u_k + w_k``).

    ``switch_distance = |x_s,p|_{D_p} - d1`` at the switching position ``x_s = states[switch_step]``;
    ``terminal_norm = |x_N,p|_{D_p}``; ``cost`` is the (P5) cost of the realised trajectory;
    ``step_times`` (s) and ``step_iterations`` (IPOPT iterations) per control call;
    ``Ns_star``/``plan_costs`` per outer step; ``solve_kinds``/``solve_iterations`` the kind of start
    (``cold``/``warm-Ns``/``warm-shift``) and IPOPT iterations of the first call of every sub-problem;
    ``solve_outcomes`` counts the sub-problem outcomes (``ipopt``, ``warm-retry``, ``corrected``,
    ``infeasible``, see :class:`twostage.denied.core.SubproblemResult`).  ``error``: empty, or the one-line
    :class:`twostage.SolverError` that stopped the trial (then it is a failure: ``success``,
    ``proper_switch`` and ``target_reached`` are False, ``states`` end where it stopped and
    ``switch_step = N`` = the last step reached).
    """

    index: int
    controller: str
    sampler: str
    success: bool
    proper_switch: bool
    target_reached: bool
    switched_outside: bool
    switch_step: int
    switch_reason: str
    switch_distance: float
    terminal_norm: float
    N: int
    states: np.ndarray
    controls: np.ndarray
    perturbations: np.ndarray
    cost: float
    step_times: list
    step_iterations: list
    false_infeasible: int
    Ns_star: list = field(default_factory=list)
    plan_costs: list = field(default_factory=list)
    solve_kinds: list = field(default_factory=list)
    solve_iterations: list = field(default_factory=list)
    solve_outcomes: dict = field(default_factory=dict)
    wall_time: float = 0.0
    error: str = ""

    def comparable(self) -> dict:
        """Everything except the timings (for reproducibility checks)."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in _TIMING_FIELDS}

    def same_as(self, other: "TrialRecord") -> bool:
        a, b = self.comparable(), other.comparable()
        for k in a:
            x, y = a[k], b[k]
            if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
                if not np.array_equal(np.asarray(x), np.asarray(y)):
                    return False
            elif x != y:
                return False
        return True

    def to_dict(self) -> dict:
        out = {}
        for k in self.__dataclass_fields__:
            val = getattr(self, k)
            out[k] = val.tolist() if isinstance(val, np.ndarray) else val
        return out


def check_record(problem, record: TrialRecord, *, tol: float = 1e-9) -> float:
    """Largest dynamics residual ``|x_{k+1} - A^D x_k - B^D u_k - w_k|_inf``; raises if some ``w_k`` is
    not in ``W`` or the residual exceeds ``tol``."""
    X, U, Wk = record.states, record.controls, record.perturbations
    res = X[1:] - X[:-1] @ problem.Ad.T - U @ problem.Bd.T - Wk
    r = float(np.max(np.abs(res))) if res.size else 0.0
    if r > tol:
        raise AssertionError(f"trial {record.index}: dynamics residual {r:.3g} > {tol}")
    inside = np.asarray(problem.W.contains(Wk, tol=1e-9))
    if not np.all(inside):
        raise AssertionError(f"trial {record.index}: w_{int(np.argmin(inside))} is not in W")
    return r


# ============================================================================ one trial
def simulate_trial(problem, controller_factory: Callable | None, sampler: Callable, rng: np.random.Generator, *,
                   controller=None, x0=None, switch_margin: float = DEFAULT_SWITCH_MARGIN, index: int = 0,
                   max_steps: int | None = None, record_errors: bool = True) -> TrialRecord:
    """Run one trial of (5.6) under ``controller_factory(problem)`` (or a given ``controller``, which is
    reset).  ``sampler(rng, k)`` gives ``w_k``.  See the module docstring for the success criteria.

    A :class:`SolverError` during the trial (a sub-problem that cannot be solved, a non-finite control,
    no termination) ends it as a *failed* trial with ``error`` set (``record_errors=False``: raise it).
    """
    if controller is None:
        if controller_factory is None:
            raise ConfigError("controller_factory: give a factory or a controller")
        controller = controller_factory(problem)
    switch_margin = float(switch_margin)
    if not switch_margin > 0:
        raise ConfigError(f"switch_margin: must be positive, got {switch_margin}")
    x0 = problem.x0 if x0 is None else v.vector(x0, "x0", problem.n)
    limit = max_steps or (problem.Ns_max + problem.inner_steps + 2)
    t_start = time.perf_counter()
    controller.reset(x0)
    x = np.array(x0, dtype=float)
    X, U, Wk = [x.copy()], [], []
    k = 0
    error = ""
    try:
        while controller.N is None or k < controller.N:
            if k >= limit:
                raise SolverError(f"trial {index}: controller did not terminate within {limit} steps")
            meas = None if controller.switched else x.copy()
            u = np.asarray(controller.control(k, meas), dtype=float)
            if u.shape != (problem.m,) or not np.all(np.isfinite(u)):
                raise SolverError(f"trial {index}: the controller returned a non-finite control at step {k}")
            w = np.asarray(sampler(rng, k), dtype=float)
            x = problem.Ad @ x + problem.Bd @ u + w
            X.append(x.copy())
            U.append(u)
            Wk.append(w)
            k += 1
    except SolverError as exc:
        if not record_errors:
            raise
        error = " ".join(str(exc).split())
    X, U, Wk = np.array(X), np.array(U).reshape(k, problem.m), np.array(Wk).reshape(k, problem.n)
    if error:
        s = n_end = k
    else:
        s, n_end = int(controller.switch_step), int(controller.N)
    dist = problem.d_norm(X[s]) - problem.d1
    term = problem.d_norm(X[-1])
    proper = bool(0.0 <= dist <= switch_margin) and not error
    target = bool(term <= problem.d2) and not error
    solves = getattr(controller, "solves", None) or []
    kinds = [e["first_kind"] for step in solves for e in step]
    iters = [e["first_iterations"] for step in solves for e in step]
    outcomes: dict[str, int] = {}
    for step in solves:
        for e in step:
            outcomes[e["outcome"]] = outcomes.get(e["outcome"], 0) + 1
    return TrialRecord(
        index=int(index), controller=getattr(controller, "name", type(controller).__name__),
        sampler=sampler.describe() if hasattr(sampler, "describe") else type(sampler).__name__,
        success=proper and target, proper_switch=proper, target_reached=target, switched_outside=bool(dist >= 0),
        switch_step=s,
        switch_reason=f"solver failure: {error}" if error else str(controller.switch_reason),
        switch_distance=float(dist), terminal_norm=float(term),
        N=n_end, states=X, controls=U, perturbations=Wk,
        cost=problem.realized_cost(X, U, s), step_times=list(map(float, controller.step_times)),
        step_iterations=list(map(int, controller.step_iterations)),
        false_infeasible=int(getattr(controller, "false_infeasible", 0)),
        Ns_star=[pl.Ns_star for pl in controller.plans], plan_costs=[pl.cost for pl in controller.plans],
        solve_kinds=kinds, solve_iterations=iters, solve_outcomes=outcomes, wall_time=time.perf_counter() - t_start,
        error=error)


# ============================================================================ Monte Carlo
def trial_rngs(seed: int, n_trials: int) -> list[np.random.SeedSequence]:
    """``SeedSequence(seed).spawn(n_trials)``: trial ``i`` uses ``default_rng(children[i])``."""
    return np.random.SeedSequence(int(seed)).spawn(int(n_trials))


_WORKER: dict[str, Any] = {}


def _worker_init(problem, controller_factory, sampler, switch_margin, x0) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it keeps the finished trials
    _WORKER.update(problem=problem, controller=controller_factory(problem), sampler=sampler,
                   switch_margin=switch_margin, x0=x0)


def _worker_run(index: int, seedseq: np.random.SeedSequence) -> TrialRecord:
    W = _WORKER
    return simulate_trial(W["problem"], None, W["sampler"], np.random.default_rng(seedseq),
                          controller=W["controller"], x0=W["x0"], switch_margin=W["switch_margin"], index=index)


@dataclass
class MonteCarloResult:
    """Records (ordered by trial index), :func:`summarize` output and the run settings.

    ``partial``: the run was interrupted (:class:`MonteCarloInterrupted`); ``records`` are then the
    trials finished before the interruption (``summary`` is over them, None if there are none).
    """

    records: list
    summary: dict | None
    seed: int
    n_trials: int
    workers: int
    wall_time: float
    partial: bool = False

    def to_dict(self, with_records: bool = False) -> dict:
        d = dict(summary=self.summary, seed=self.seed, n_trials=self.n_trials, workers=self.workers,
                 wall_time=self.wall_time, partial=self.partial)
        if with_records:
            d["records"] = [r.to_dict() for r in self.records]
        return d


class MonteCarloInterrupted(KeyboardInterrupt):
    """Ctrl-C (``KeyboardInterrupt``) during :func:`run_monte_carlo`; ``result`` is the partial
    :class:`MonteCarloResult` with the trials finished so far (``partial=True``)."""

    def __init__(self, result: "MonteCarloResult"):
        super().__init__(f"interrupted after {len(result.records)} of {result.n_trials} trials")
        self.result = result


def _stop_pool(ex: ProcessPoolExecutor) -> None:
    """Cancel the queued trials and stop the worker processes now (the running trials are dropped)."""
    ex.shutdown(wait=False, cancel_futures=True)
    for proc in list((getattr(ex, "_processes", None) or {}).values()):
        try:
            proc.terminate()
        except Exception:  # noqa: BLE001 - already gone
            pass


def run_monte_carlo(problem, controller_factory: Callable, sampler: Callable, n_trials: int, *, seed: int = 0,
                    workers: int = 1, progress: Callable | None = None, mp_context: str = "spawn",
                    switch_margin: float = DEFAULT_SWITCH_MARGIN, x0=None) -> MonteCarloResult:
    """``n_trials`` trials; trial ``i`` uses ``default_rng(SeedSequence(seed).spawn(n_trials)[i])``.

    ``controller_factory(problem) -> controller`` is called once per process (in-process for
    ``workers == 1``); it, ``problem`` and ``sampler`` must be picklable for ``workers > 1`` (a
    controller class or a ``functools.partial`` of one is).  ``progress(done, total, record)`` is
    called after every trial (in completion order).  ``mp_context``: ``"spawn"`` or ``"fork"``.

    Ctrl-C (a ``KeyboardInterrupt`` in this process, also one raised by ``progress``) stops the run and
    raises :class:`MonteCarloInterrupted` carrying the trials finished so far (worker processes ignore
    SIGINT and are stopped).
    """
    n_trials = int(n_trials)
    if n_trials < 1:
        raise ConfigError(f"n_trials: must be >= 1, got {n_trials}")
    workers = int(workers)
    if workers < 1:
        raise ConfigError(f"workers: must be >= 1, got {workers}")
    if mp_context not in ("spawn", "fork", "forkserver"):
        raise ConfigError(f"mp_context: must be 'spawn', 'fork' or 'forkserver', got {mp_context!r}")
    seeds = trial_rngs(seed, n_trials)
    t0 = time.perf_counter()
    records: list[TrialRecord] = []

    def interrupted() -> MonteCarloInterrupted:
        done = sorted({r.index: r for r in records}.values(), key=lambda r: r.index)
        return MonteCarloInterrupted(MonteCarloResult(done, summarize(done) if done else None, int(seed), n_trials,
                                                      workers, time.perf_counter() - t0, partial=True))

    if workers == 1:
        try:
            ctrl = controller_factory(problem)
            for i, ss in enumerate(seeds):
                rec = simulate_trial(problem, None, sampler, np.random.default_rng(ss), controller=ctrl, x0=x0,
                                     switch_margin=switch_margin, index=i)
                records.append(rec)
                if progress is not None:
                    progress(len(records), n_trials, rec)
        except KeyboardInterrupt:
            raise interrupted() from None
    else:
        saved = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
        for k in saved:
            os.environ[k] = "1"          # one BLAS thread per worker (inherited by the children)
        ex, futs = None, []
        try:
            ex = ProcessPoolExecutor(max_workers=min(workers, n_trials), mp_context=mp.get_context(mp_context),
                                     initializer=_worker_init,
                                     initargs=(problem, controller_factory, sampler, switch_margin, x0))
            futs = [ex.submit(_worker_run, i, ss) for i, ss in enumerate(seeds)]
            for f in as_completed(futs):
                records.append(f.result())
                if progress is not None:
                    progress(len(records), n_trials, records[-1])
            ex.shutdown(wait=True)
            ex = None
        except KeyboardInterrupt:
            # keep every trial that has finished (also those not handed over yet), drop the rest
            for f in futs:
                if f.done() and not f.cancelled() and f.exception() is None:
                    records.append(f.result())
            if ex is not None:
                _stop_pool(ex)
                ex = None
            raise interrupted() from None
        finally:
            if ex is not None:              # an error other than Ctrl-C: do not wait for the queue
                _stop_pool(ex)
            for k, val in saved.items():
                if val is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = val
        records.sort(key=lambda r: r.index)
    return MonteCarloResult(records, summarize(records), int(seed), n_trials, workers, time.perf_counter() - t0)


# ============================================================================ summary
def _stats(a) -> dict:
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return dict(mean=math.nan, std=math.nan, min=math.nan, median=math.nan, max=math.nan)
    return dict(mean=float(a.mean()), std=float(a.std()), min=float(a.min()), median=float(np.median(a)),
                max=float(a.max()))


def summarize(records: Sequence[TrialRecord]) -> dict:
    """Rates and statistics over trials.

    ``step_ms_median``/``step_ms_max`` are over the outer-stage control calls (steps ``0..switch_step``,
    the ones that solve something); ``iterations`` gives the first-call IPOPT iterations of the
    sub-problems by kind of start.
    """
    n = len(records)
    if n == 0:
        raise ConfigError("records: empty")
    steps = [r.switch_step for r in records]
    hist: dict[int, int] = {}
    for s in steps:
        hist[s] = hist.get(s, 0) + 1
    reasons: dict[str, int] = {}
    for r in records:
        key = r.switch_reason.split(" (margin")[0]
        reasons[key] = reasons.get(key, 0) + 1
    outer_ms = [1000 * t for r in records for t in r.step_times[: r.switch_step + 1]]
    kinds: dict[str, list[int]] = {}
    for r in records:
        for k, it in zip(r.solve_kinds, r.solve_iterations):
            kinds.setdefault(k, []).append(it)
    return dict(
        n_trials=n,
        success_rate=sum(r.success for r in records) / n,
        proper_switch_rate=sum(r.proper_switch for r in records) / n,
        outside_rate=sum(r.switched_outside for r in records) / n,
        target_rate=sum(r.target_reached for r in records) / n,
        switch_step={int(k): c for k, c in sorted(hist.items())},
        switch_step_stats=_stats(steps),
        switch_distance=_stats([r.switch_distance for r in records]),
        terminal_norm=_stats([r.terminal_norm for r in records]),
        cost=_stats([r.cost for r in records]),
        step_ms_median=float(np.median(outer_ms)) if outer_ms else math.nan,
        step_ms_max=float(np.max(outer_ms)) if outer_ms else math.nan,
        iterations={k: dict(count=len(v_), median=float(np.median(v_)), mean=float(np.mean(v_)),
                            max=int(np.max(v_))) for k, v_ in sorted(kinds.items())},
        false_infeasible=int(sum(r.false_infeasible for r in records)),
        solver_failures=int(sum(bool(r.error) for r in records)),
        solver_errors=[f"trial {r.index}: {r.error}" for r in records if r.error][:5],
        solve_outcomes={k: sum(r.solve_outcomes.get(k, 0) for r in records)
                        for k in sorted({k for r in records for k in r.solve_outcomes})},
        switch_reasons=reasons,
    )


# ============================================================================ command line
def main(argv: Sequence[str] | None = None) -> int:
    """``python -m twostage.denied.simulation``: Monte Carlo on the thesis example (5.61)-(5.63)."""
    import argparse
    import functools
    import json

    from twostage.denied import core as denied

    ap = argparse.ArgumentParser(prog="python -m twostage.denied.simulation", description=main.__doc__)
    ap.add_argument("--controller", choices=["robust-mpc", "nominal", "robust-plan"], default="robust-mpc")
    ap.add_argument("--sampler", choices=["uniform", "vertex"], default="uniform")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--switch-margin", type=float, default=DEFAULT_SWITCH_MARGIN)
    ap.add_argument("--switch-rule", choices=["definition-5.2", "planned"], default="definition-5.2",
                    help="robust-mpc only: Definition 5.2 (thesis) or also switch when the planned Ns* is reached")
    ap.add_argument("--json", help="write the summary (and records) to this file")
    a = ap.parse_args(argv)
    pr = denied.thesis_example()
    factory = {"robust-mpc": denied.RobustMPCController, "nominal": denied.NominalController,
               "robust-plan": denied.RobustPlanController}[a.controller]
    sampler = UniformSampler(pr.W) if a.sampler == "uniform" else VertexSampler(pr.W)

    def progress(done, total, rec):
        print(f"\r{done}/{total} trials", end="", flush=True)

    kwargs = {"switch_rule": a.switch_rule} if a.controller == "robust-mpc" else {}
    res = run_monte_carlo(pr, functools.partial(factory, **kwargs), sampler, a.trials, seed=a.seed, workers=a.workers,
                          progress=progress, switch_margin=a.switch_margin)
    print()
    s = res.summary
    print(f"{a.controller}{' (' + a.switch_rule + ')' if kwargs else ''} / {sampler.describe()}: success {s['success_rate']:.3f}, proper switch "
          f"{s['proper_switch_rate']:.3f} (outside {s['outside_rate']:.3f}), target {s['target_rate']:.3f}; step ms median {s['step_ms_median']:.1f} "
          f"max {s['step_ms_max']:.1f}; false infeasibilities {s['false_infeasible']}; wall {res.wall_time:.1f} s")
    print(json.dumps({k: s[k] for k in ("switch_step", "switch_reasons", "iterations", "cost")}, indent=1))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res.to_dict(with_records=True), fh, default=float)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
