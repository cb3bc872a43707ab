"""Monte Carlo simulation of the denied-area controllers under the perturbed dynamics (5.6).

``x_{k+1} = A^D x_k + B^D u_k + w_k`` with ``w_k`` drawn from the perturbation polytope ``W`` by a
*sampler*; a controller from :mod:`twostage.denied.controllers` is asked for ``u_k`` at every step with the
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
many through the one executor layer :func:`twostage.parallel.run_tasks` (in this process, a process
pool or Dask; each worker builds its controller - and so its IPOPT instances - once).  Trial ``i``
always uses the generator of ``SeedSequence(seed).spawn(n_trials)[i]``, so the records do not depend
on the worker count.  :func:`summarize` gives the rates and statistics.

Success criteria (per trial):

* ``switched_outside``: the switching position (the state at ``switch_step``, where the inner stage
  starts) is outside the denied area, ``|x_s,p|_{D_p} >= d1``; in general ``|C x_s - c_1|_{S_1} >= d1``
  with the area's own shape ``S_1``, centre ``c_1`` and radius ``d1`` (:meth:`DeniedAreaProblem.d_norm`);
* ``target_reached``: ``|x_N,p|_{D_p} <= d2``; in general ``|C x_N - c_2|_{S_2} <= d2``
  (:meth:`DeniedAreaProblem.target_norm`);
* ``success``: both (switched outside the denied area and reached the target);
* ``proper_switch``: outside and within ``switch_margin`` of the boundary,
  ``d1 <= |x_s,p|_{D_p} <= d1 + switch_margin`` - the thesis's "sufficiently close to the boundary";
  the margin is absolute when given, otherwise :func:`default_switch_margin` (``0.375 d1``, = 1.5 for
  the thesis's ``d1 = 4``);
* ``near_boundary``: ``proper_switch`` and ``target_reached`` (the thesis's success criterion; its
  rate is ``near_boundary_rate``).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from scipy.optimize import linprog

from twostage import values as v
from twostage import parallel
from twostage.definitions import outcome_flags
from twostage.defaults import LIMITS, SWITCH_MARGIN
from twostage.errors import ConfigError, SolverError
from twostage.sets import Polytope
from twostage.values import parse_int

__all__ = [
    "DEFAULT_SWITCH_MARGIN",
    "RELATIVE_SWITCH_MARGIN",
    "default_switch_margin",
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


#: The default ``switch_margin`` is :data:`twostage.defaults.SWITCH_MARGIN` (position units beyond
#: ``d1``): the optimisers place the PSSS where the cost trade-off puts it - (5.41) is often inactive -
#: somewhat beyond the boundary; the margin accepts that and still flags switching far away
#: (Fig. 5.9).  The summary reports the switching-distance distribution and the plain "outside" rate
#: as well.  (Kept under its old name until the configuration and campaign modules use the defaults.)
DEFAULT_SWITCH_MARGIN = SWITCH_MARGIN

#: The near-boundary margin relative to the denied area's radius when no ``switch_margin`` is given
#: (0.375 x 4 = 1.5 = :data:`DEFAULT_SWITCH_MARGIN` for the thesis's ``d1 = 4``).
RELATIVE_SWITCH_MARGIN = 0.375


def default_switch_margin(problem) -> float:
    """The near-boundary margin when none is given: ``RELATIVE_SWITCH_MARGIN`` x the area radius.

    Parameters
    ----------
    problem : DeniedAreaProblem
        The problem (its denied-area radius ``d1``).

    Returns
    -------
    float
        ``0.375 * problem.d1``.
    """
    return RELATIVE_SWITCH_MARGIN * float(problem.d1)


def _margin(problem, switch_margin) -> float:
    """The absolute near-boundary margin: the given one (checked positive) or the relative default."""
    if switch_margin is None:
        return default_switch_margin(problem)
    switch_margin = float(switch_margin)
    if not switch_margin > 0:
        raise ConfigError(f"switch_margin: must be positive, got {switch_margin}")
    return switch_margin


# ============================================================================ samplers
def _polytope(W) -> Polytope:
    if not isinstance(W, Polytope):
        raise ConfigError("W: must be a twostage.sets.Polytope (e.g. problem.W)")
    return W


class UniformSampler:
    """Uniform distribution on the polytope ``W``: ``sampler(rng, k) -> w_k``.

    Parameters
    ----------
    W : Polytope
        The perturbation polytope.
    method : {"auto", "box", "rejection", "hit-and-run"}
        ``"auto"``: a box -> ``"box"`` (exact); else ``"rejection"`` from the bounding box (exact) if its
        acceptance rate is at least ``min_acceptance``, otherwise ``"hit-and-run"`` (approximately
        uniform).
    min_acceptance : float
        Smallest acceptance rate of the rejection method under ``"auto"``.
    burn_in : int
        Hit-and-run steps per draw (from the Chebyshev centre).
    """

    name = "uniform"

    def __init__(self, W: Polytope, *, method: str = "auto", min_acceptance: float = 0.02, burn_in: int = 200):
        self.W = _polytope(W)
        self.burn_in = int(burn_in)
        G, g = self.W.H
        self.G, self.g = np.asarray(G), np.asarray(g)
        lo, hi = self.W.interval_hull()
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
    """Uniform over the vertices of ``W`` (the extreme perturbations): ``sampler(rng, k) -> w_k``.

    Parameters
    ----------
    W : Polytope
        The perturbation polytope.
    """

    name = "vertex"

    def __init__(self, W: Polytope):
        self.W = _polytope(W)
        self.count = int(self.W.num_vertices)

    def __call__(self, rng: np.random.Generator, k: int) -> np.ndarray:
        # a box draws its sign pattern (the bits of the index): no list of its 2^n vertices
        return self.W.vertex_rows([rng.integers(self.count)])[0]

    def describe(self) -> str:
        return f"vertex ({self.count} vertices)"


class SequenceSampler:
    """A given sequence ``w_0, w_1, ..``: ``sampler(rng, k) -> w_k`` (the generator is not used).

    Parameters
    ----------
    sequence : (K, n) array_like
        The perturbations.
    W : Polytope, optional
        If given, every entry must lie in it.
    tol : float
        Tolerance of that check.
    """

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
    ``terminal_norm = |x_N,p|_{D_p}`` (in general ``|C x_s - c_1|_{S_1} - d1`` and ``|C x_N - c_2|_{S_2}``); ``cost`` is the (P5) cost of the realised trajectory;
    ``step_times`` (s) and ``step_iterations`` (IPOPT iterations) per control call;
    ``Ns_star``/``plan_costs`` per outer step; ``solve_kinds``/``solve_iterations`` the kind of start
    (``cold``/``warm-Ns``/``warm-shift``) and IPOPT iterations of the first call of every sub-problem;
    ``solve_outcomes`` counts the sub-problem outcomes (``ipopt``, ``warm-retry``, ``corrected``,
    ``infeasible``, ``fast``, see :class:`twostage.denied.pmpc.SubproblemResult`); ``fallbacks`` the
    sub-problems the fast path handed to IPOPT and ``solver_backend`` what answered them
    (:attr:`twostage.denied.controllers.RobustMPCController.fallbacks`, ``solver_backend``; 0 and ``""``
    for the other controllers).  ``success``: switched outside
    the denied area and reached the target; ``proper_switch``: switched within the margin of the boundary;
    ``near_boundary``: ``proper_switch`` and target (the thesis's criterion).  ``error``: empty, or the one-line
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
    near_boundary: bool = False
    fallbacks: int = 0
    solver_backend: str = ""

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
    """Check a record against (5.6): ``x_{k+1} = A^D x_k + B^D u_k + w_k`` with every ``w_k`` in ``W``.

    Parameters
    ----------
    problem : DeniedAreaProblem
        Gives ``A^D``, ``B^D`` and ``W``.
    record : TrialRecord
        The trial.
    tol : float
        Largest accepted dynamics residual.

    Returns
    -------
    float
        The largest residual ``|x_{k+1} - A^D x_k - B^D u_k - w_k|_inf``.

    Raises
    ------
    AssertionError
        If some ``w_k`` is not in ``W`` or the residual exceeds ``tol``.
    """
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
                   controller=None, x0=None, switch_margin: float | None = None, index: int = 0,
                   max_steps: int | None = None, record_errors: bool = True) -> TrialRecord:
    """Run one trial of (5.6); see the module docstring for the success criteria.

    A :class:`SolverError` during the trial (a sub-problem that cannot be solved, a non-finite control,
    no termination) ends it as a *failed* trial with ``error`` set (``record_errors=False``: raise it).

    Parameters
    ----------
    problem : DeniedAreaProblem
        The problem.
    controller_factory : callable or None
        ``controller_factory(problem) -> controller`` (None when ``controller`` is given).
    sampler : callable
        ``sampler(rng, k) -> w_k``.
    rng : numpy.random.Generator
        The trial's generator.
    controller : Controller, optional
        A controller to reuse (it is reset).
    x0 : array_like, optional
        Initial state (default: the problem's).
    switch_margin : float, optional
        Proper (near-boundary) switch: ``d1 <= |x_s,p|_{D_p} <= d1 + switch_margin``; None:
        :func:`default_switch_margin` (``0.375 d1``).
    index : int
        The trial's index (recorded).
    max_steps : int, optional
        Give up (a failed trial) after this many steps (default ``Ns_max + inner_steps + 2``).
    record_errors : bool
        Record a solver error as a failed trial (True) or raise it.

    Returns
    -------
    TrialRecord
        States, controls, perturbations, the flags and the controller's statistics.
    """
    if controller is None:
        if controller_factory is None:
            raise ConfigError("controller_factory: give a factory or a controller")
        controller = controller_factory(problem)
    switch_margin = _margin(problem, switch_margin)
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
    dist = problem.d_norm(X[s]) - problem.d1          # |C x_s - c_1|_{S_1} - d1 (the area's own metric)
    term = problem.target_norm(X[-1])                  # |C x_N - c_2|_{S_2} (the target's)
    proper = bool(0.0 <= dist <= switch_margin) and not error
    target = bool(term <= problem.d2) and not error
    outside = bool(dist >= 0)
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
        **outcome_flags(switched_outside=outside, proper_switch=proper, target_reached=target),
        switch_step=s,
        switch_reason=f"solver failure: {error}" if error else str(controller.switch_reason),
        switch_distance=float(dist), terminal_norm=float(term),
        N=n_end, states=X, controls=U, perturbations=Wk,
        cost=problem.realized_cost(X, U, s), step_times=list(map(float, controller.step_times)),
        step_iterations=list(map(int, controller.step_iterations)),
        false_infeasible=int(getattr(controller, "false_infeasible", 0)),
        Ns_star=[pl.Ns_star for pl in controller.plans], plan_costs=[pl.cost for pl in controller.plans],
        solve_kinds=kinds, solve_iterations=iters, solve_outcomes=outcomes, wall_time=time.perf_counter() - t_start,
        error=error, fallbacks=int(getattr(controller, "fallbacks", 0)),
        solver_backend=str(getattr(controller, "solver_backend", "")))


# ============================================================================ Monte Carlo
def trial_rngs(seed: int, n_trials: int) -> list[np.random.SeedSequence]:
    """The trials' seed sequences: trial ``i`` uses ``default_rng(children[i])``.

    Parameters
    ----------
    seed : int
        The root seed.
    n_trials : int
        Number of trials.

    Returns
    -------
    list of numpy.random.SeedSequence
        ``SeedSequence(seed).spawn(n_trials)`` (trial ``i``'s does not depend on ``n_trials``).
    """
    return np.random.SeedSequence(int(seed)).spawn(int(n_trials))


class _TrialState:
    """What every worker builds once (:class:`twostage.parallel.Setup`): the controller and the run settings."""

    def __init__(self, problem, controller_factory, sampler, switch_margin, x0):
        self.problem, self.sampler, self.switch_margin, self.x0 = problem, sampler, switch_margin, x0
        self.controller = controller_factory(problem)


def _run_trial(state: _TrialState, item: tuple) -> "TrialRecord":
    """Task of :func:`run_monte_carlo`: trial ``index`` from its own seed sequence."""
    index, seedseq = item
    return simulate_trial(state.problem, None, state.sampler, np.random.default_rng(seedseq),
                          controller=state.controller, x0=state.x0, switch_margin=state.switch_margin, index=index)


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


def run_monte_carlo(problem, controller_factory: Callable, sampler: Callable, n_trials: int, *, seed: int = 0,
                    workers: int = 1, progress: Callable | None = None, switch_margin: float | None = None,
                    x0=None, executor: "parallel.Executor | None" = None, scheduler: Any = None) -> MonteCarloResult:
    """``n_trials`` trials of (5.6); trial ``i`` uses ``default_rng(SeedSequence(seed).spawn(n_trials)[i])``.

    Parameters
    ----------
    problem : DeniedAreaProblem
        The problem.
    controller_factory : callable
        ``controller_factory(problem) -> controller``, called once per worker (in this process for
        ``workers == 1``); with worker processes it, ``problem`` and ``sampler`` must be picklable (a
        controller class or a ``functools.partial`` of one is; see
        :func:`twostage.denied.study.make_controller_factory`).
    sampler : callable
        ``sampler(rng, k) -> w_k`` (:class:`UniformSampler`, :class:`VertexSampler`, ...).
    n_trials : int
        Number of trials.
    seed : int
        The root seed.
    workers : int
        Worker processes (1: this process).
    progress : callable, optional
        ``progress(done, total, record)`` after every trial (in completion order).
    switch_margin : float, optional
        Proper (near-boundary) switch: ``d1 <= |x_s,p|_{D_p} <= d1 + switch_margin``; None:
        :func:`default_switch_margin` (``0.375 d1``).
    x0 : array_like, optional
        Initial state (default: the problem's).
    executor, scheduler : optional
        An executor of :mod:`twostage.parallel` to run on, or a Dask scheduler (``"local"`` or an address).

    Returns
    -------
    MonteCarloResult
        The records in trial order (the same for any worker count), the summary and the settings.

    Raises
    ------
    MonteCarloInterrupted
        On Ctrl-C (a ``KeyboardInterrupt`` in this process, also one raised by ``progress``), carrying
        the trials finished so far (worker processes ignore SIGINT and are stopped).
    twostage.parallel.ExecutorError
        A worker process died; its ``partial`` is the :class:`MonteCarloResult` of the trials finished
        before (``partial=True``).
    """
    n_trials = parse_int(n_trials, "n_trials", minimum=1, maximum=LIMITS["trials"])
    workers = parse_int(workers, "workers", minimum=1, maximum=LIMITS["workers"])
    seeds = trial_rngs(seed, n_trials)
    t0 = time.perf_counter()
    setup = parallel.Setup(_TrialState, problem, controller_factory, sampler, switch_margin, x0)
    try:
        records = parallel.run_tasks(_run_trial, list(enumerate(seeds)), setup=setup, executor=executor,
                                     workers=None if scheduler is not None and workers == 1 else workers,
                                     scheduler=scheduler,
                                     progress=progress)
    except (parallel.Interrupted, parallel.ExecutorError) as stop:   # Ctrl-C, or a worker process died
        done = [stop.results[i] for i in sorted(stop.results)]
        partial = MonteCarloResult(done, summarize(done) if done else None, int(seed), n_trials, workers,
                                   time.perf_counter() - t0, partial=True)
        if isinstance(stop, parallel.ExecutorError):
            stop.partial = partial
            raise
        raise MonteCarloInterrupted(partial) from None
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

    Parameters
    ----------
    records : sequence of TrialRecord
        The trials (at least one).

    Returns
    -------
    dict
        ``n_trials``; ``success_rate`` (outside and target), ``near_boundary_rate`` (near the boundary and
        target: the thesis's success), ``proper_switch_rate``, ``outside_rate``, ``target_rate``;
        ``switch_step`` (histogram) and ``switch_step_stats``; ``switch_distance``, ``terminal_norm``,
        ``cost`` (mean, std, min, median, max); ``step_ms_median``/``step_ms_max`` over the outer-stage
        control calls (steps ``0..switch_step``, the ones that solve something); ``iterations`` (the
        first-call IPOPT iterations of the sub-problems by kind of start); ``false_infeasible``;
        ``solver_failures`` and the first ``solver_errors``; ``solve_outcomes``; ``fallbacks`` (sub-problems
        the fast path handed to IPOPT); ``switch_reasons``.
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
        near_boundary_rate=sum(r.near_boundary for r in records) / n,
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
        fallbacks=int(sum(r.fallbacks for r in records)),
        switch_reasons=reasons,
    )
