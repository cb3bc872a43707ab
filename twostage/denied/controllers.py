"""The controllers of Chapter 5: nominal (5.5), robust plan (P8), variable-horizon robust MPC (Section 5.4).

Every controller has the interface of :class:`Controller`: ``reset(x0)`` and
``control(k, measurement) -> u_k``, where ``measurement`` is ``x_k`` while the controller has not
switched and ``None`` afterwards (the inner stage is open loop; no measurement inside the denied area).

* :class:`NominalController` - the (EP5) plan for a fixed ``Ns``, (5.5a) with the measured or planned
  state, (5.5b) open loop.
* :class:`RobustPlanController` - (P8) once at ``k = 0`` for a fixed ``Ns``, (5.25) with the measured
  state, then (P7) from the measured switching state and (5.26) open loop.
* :class:`RobustMPCController` - (P-MPC(Ns)) at every step, (5.59), (5.60), Definition 5.2,
  Proposition 5.1.

The switching rule
------------------
(5.60)/Definition 5.2: at step ``j`` the sub-problems are solved for ascending ``Ns``; the first one that
is *confirmed* infeasible stops the scan (Proposition 5.1); if the first candidate is infeasible the
controller switches.

Definition 5.2 can fail with exact solves.  It ends the outer stage only when *no* switching time is
feasible.  Nothing in (P-MPC) constrains the intermediate predicted states, and (5.60) picks the
cheapest feasible ``Ns``; after the agent has reached the PSSS it planned for, the cheapest feasible
plan can be one whose predicted path dives through the denied area and comes back out (or a one-step
dead-beat manoeuvre costing far more than the whole approach).  Applying its first control can put
``x_{j+1}`` inside the denied area, where nothing is feasible: the controller switches *inside*
(every sub-problem confirmed, no false infeasibility; see ``tests/test_simulate.py``).
``switch_rule="planned"`` (the default, :data:`twostage.defaults.DENIED_CONTROLLER`, as in the
configuration files) also switches when the planned ``Ns*`` is reached: ``x_j`` then lies in a PSSS
that (5.41) keeps outside the denied area.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from twostage.defaults import DENIED_CONTROLLER, PMPC_SOLVER, PMPC_SOLVERS, SWITCH_RULES
from twostage.denied.fast_pmpc import FastPMPCSolver
from twostage.denied.pmpc import PMPCSolver, SubproblemResult
from twostage.denied.problem import DeniedAreaProblem, P7Result
from twostage.errors import ConfigError
from twostage.options import check_option
from twostage.values import choice, flag, parse_vector

__all__ = ["Controller", "NominalController", "RobustPlanController", "RobustMPCController", "StepPlan"]


@dataclass
class StepPlan:
    """What a controller planned at step ``j`` (for figures like Figs. 5.6-5.7).

    ``x_outer`` (Ns*-j+1, n) planned states under (5.59)/(5.27); ``x_inner`` (T+1, n) planned inner
    states from ``r_0^i`` under (5.26); ``psss`` / ``psts`` position polygons (k, p) of
    ``r_Ns + W^o``, ``r_N + W^i``; ``values`` maps each solved ``Ns`` to ``J_MPC(Ns)`` (inf when
    infeasible).
    """

    j: int
    x: np.ndarray
    Ns_star: int | None
    cost: float | None
    r_Ns: np.ndarray | None = None
    r_s: np.ndarray | None = None
    r0i: np.ndarray | None = None
    r_N: np.ndarray | None = None
    x_outer: np.ndarray | None = None
    x_inner: np.ndarray | None = None
    psss: np.ndarray | None = None
    psts: np.ndarray | None = None
    values: dict = field(default_factory=dict)


class Controller:
    """Base class of the Chapter 5 controllers: ``reset(x0)``, ``control(k, measurement) -> u_k``.

    A subclass implements :meth:`control` (and extends :meth:`reset` for its own state); it ends the
    outer stage with ``_switch(k, reason, inner_controls)`` and then returns ``_inner(k)``.

    Parameters
    ----------
    problem : DeniedAreaProblem
        The problem controlled.

    Attributes
    ----------
    switched : bool
        The controller has switched to the (open-loop) inner stage.
    switch_step : int or None
        The step at which it switched (the inner stage starts from ``x_{switch_step}``).
    switch_reason : str
        Why it switched (planned switching time, Definition 5.2, ``Ns_max`` reached).
    N : int or None
        The terminal step ``switch_step + inner_steps``, known once switched.
    step_times, step_iterations : list
        Seconds (from the measurement to ``u_k``; the step's records are made after) and solver
        iterations per control call.
    plans : list of StepPlan
        What was planned at every outer step.
    false_infeasible : int
        Sub-problems reported infeasible by IPOPT but found feasible (and corrected).
    inner_plan : P7Result or None
        The inner-stage plan (P7) made at the switch (robust controllers).
    """

    name = "base"

    def __init__(self, problem: DeniedAreaProblem):
        self.problem = problem
        self.reset(problem.x0)

    def reset(self, x0=None) -> None:
        """Start a new run from ``x0`` (default: the problem's ``x0``)."""
        self.x0 = self.problem.x0 if x0 is None else parse_vector(x0, "x0", self.problem.n)
        self.switched = False
        self.switch_step: int | None = None
        self.switch_reason = ""
        self.N: int | None = None
        self.step_times: list[float] = []
        self.step_iterations: list[int] = []
        self.plans: list[StepPlan] = []
        self.false_infeasible = 0
        self._inner_u: np.ndarray | None = None
        self.inner_plan: P7Result | None = None

    def _switch(self, k: int, reason: str, inner_u: np.ndarray) -> None:
        self.switched = True
        self.switch_step = int(k)
        self.switch_reason = reason
        self.N = int(k) + self.problem.inner_steps
        self._inner_u = np.asarray(inner_u, float)

    def _inner(self, k: int) -> np.ndarray:
        i = k - self.switch_step
        if not 0 <= i < len(self._inner_u):
            raise ConfigError(f"k: {k} is beyond the terminal step N = {self.N}")
        return self._inner_u[i].copy()

    def control(self, k: int, measurement) -> np.ndarray:  # pragma: no cover - abstract
        """The control ``u_k`` (m,) at step ``k``.

        Parameters
        ----------
        k : int
            The step, from 0.
        measurement : array_like or None
            ``x_k`` while not switched, None afterwards.

        Returns
        -------
        numpy.ndarray
            ``u_k``.
        """
        raise NotImplementedError


class NominalController(Controller):
    """The nominal controller (5.5): the (EP5) plan for a fixed ``Ns``.

    Outer stage (5.5a) ``u_k = -H_k x_k - L_k rbar_Ns`` with the measured ``x_k`` (``feedback=True``,
    the form (5.8a)) or with the planned noiseless ``xbar_k`` (``feedback=False``, open loop); inner
    stage (5.5b) from the *planned* ``rbar_Ns`` to ``rbar_N`` (no measurement after switching).

    Parameters
    ----------
    problem : DeniedAreaProblem
        The problem (the plan is for its ``x0``).
    Ns : int, optional
        The switching time; default: the best (EP5) plan over ``Ns``.
    feedback : bool
        Measured (True, the default of ``DENIED_CONTROLLER``) or planned states in (5.5a).

    Attributes
    ----------
    plan : NominalPlan
        The (EP5) plan followed.
    """

    name = "nominal"

    def __init__(self, problem: DeniedAreaProblem, Ns: int | None = None, *,
                 feedback: bool = DENIED_CONTROLLER["feedback"]):
        self.plan = problem.best_nominal_plan() if Ns is None else problem.nominal_plan(Ns)
        self.feedback = flag(feedback, "feedback")
        super().__init__(problem)

    def reset(self, x0=None) -> None:
        super().reset(x0)
        if not np.allclose(self.x0, self.problem.x0):
            raise ConfigError("x0: NominalController plans for the problem's x0 only")

    def control(self, k: int, measurement) -> np.ndarray:
        t0 = time.perf_counter()
        pl, pr = self.plan, self.problem
        if self.switched:
            u = self._inner(k)
        elif k < pl.Ns:
            x = np.asarray(measurement, float) if self.feedback else pl.x[k]
            u = pr.outer_control(x, pl.Ns - k, pl.r_Ns)
            if k == 0:
                self.plans.append(StepPlan(0, self.x0.copy(), pl.Ns, pl.value, pl.r_Ns, None, pl.r_Ns, pl.r_N,
                                           pl.x[: pl.Ns + 1], pl.x[pl.Ns:], pr.positions(pl.r_Ns)[None, :],
                                           pr.positions(pl.r_N)[None, :]))
        else:
            self._switch(k, f"planned switching time Ns={pl.Ns} (EP5)", pl.u[pl.Ns:])
            u = self._inner(k)
        self.step_times.append(time.perf_counter() - t0)
        self.step_iterations.append(0)
        return u


class RobustPlanController(Controller):
    """The robust once-for-all plan: (P8) at ``k = 0``, (5.25) with the measured state, then (P7) from
    the measured switching state ``x_Ns`` and (5.26) open loop.

    Parameters
    ----------
    problem : DeniedAreaProblem
        The problem.
    Ns : int, optional
        The switching time; default: the best (P8) value over the candidate horizons.
    n_starts : int
        Cold starts of the multi-start (P8) solve.
    solver : PMPCSolver, optional
        A solver to share (default: a new one).

    Attributes
    ----------
    p8 : SubproblemResult or None
        The (P8) plan of the current run.
    """

    name = "robust-plan"

    def __init__(self, problem: DeniedAreaProblem, Ns: int | None = None, *, n_starts: int = 6,
                 solver: PMPCSolver | None = None):
        self.Ns_fixed = Ns
        self.n_starts = check_option("n_starts", n_starts)
        self.solver = solver or PMPCSolver(problem)
        self._cache: dict = {}
        super().__init__(problem)

    def plan_for(self, x0) -> SubproblemResult:
        key = tuple(np.round(np.asarray(x0, float), 15))
        if key not in self._cache:
            self._cache[key] = self.problem_p8(x0)
        return self._cache[key]

    def problem_p8(self, x0) -> SubproblemResult:
        pr = self.problem
        horizons = [self.Ns_fixed] if self.Ns_fixed is not None else list(pr.horizons)
        best, prev = None, None
        for h in horizons:
            extra = [] if prev is None else [np.concatenate([prev.z, np.zeros(pr.n)])]
            r = self.solver.solve_multistart(h, x0, ball=False, n_starts=self.n_starts, extra_starts=extra)
            prev = r
            if best is None or r.value < best.value:
                best = r
        return best

    def reset(self, x0=None) -> None:
        super().reset(x0)
        self.p8 = None

    def control(self, k: int, measurement) -> np.ndarray:
        t0 = time.perf_counter()
        pr = self.problem
        it = 0
        if self.switched:
            u = self._inner(k)
        else:
            if self.p8 is None:
                n0 = len(self.solver.log)
                self.p8 = self.plan_for(self.x0)
                it = sum(e["iterations"] for e in self.solver.log[n0:])
                p8 = self.p8
                Xo = pr.outer_trajectory(self.x0, p8.h, p8.r_Ns)
                ui, Xi = pr.inner_controls(p8.r0i, p8.r_N)
                self.plans.append(StepPlan(0, self.x0.copy(), p8.h, p8.value, p8.r_Ns, p8.r_s, p8.r0i, p8.r_N, Xo,
                                           Xi, pr.positions(p8.r_Ns) + pr.outer_vertices(p8.h),
                                           pr.positions(p8.r_N) + pr.inner_vertices))
            Ns = self.p8.h
            if k < Ns:
                u = pr.outer_control(np.asarray(measurement, float), Ns - k, self.p8.r_Ns)
            else:
                p7 = pr.solve_p7(np.asarray(measurement, float))
                self.inner_plan = p7
                it += p7.iterations
                self._switch(k, f"planned switching time Ns={Ns} (P8)", p7.u)
                u = self._inner(k)
        self.step_times.append(time.perf_counter() - t0)
        self.step_iterations.append(it)
        return u


class RobustMPCController(Controller):
    """Variable-horizon robust MPC of Section 5.4.

    At step ``j`` (not switched): solve (P-MPC(Ns)) for ``Ns = j+h``, ``h`` in ``problem.horizons``
    ascending, stop at the first confirmed infeasible one (Proposition 5.1), pick ``Ns*`` by (5.60) and
    apply (5.59).  If no candidate is feasible (Definition 5.2) or none is left (``j >= Ns_max``,
    "Ns_max reached"): switch, solve (P7) from ``x_j`` and apply (5.26) open loop for ``inner_steps``
    steps (``N = j + inner_steps``).

    ``warm_start=False`` keeps the primal seeds but uses cold IPOPT options; ``seed_starts=False``
    starts every sub-problem from the heuristic point (both for comparisons only).

    ``switch_rule="planned"`` (the default; not in the thesis) also switches when the previous step's
    plan had ``Ns* = j``, i.e. the agent has just arrived in the PSSS it planned for.  With the thesis's
    rule (``"definition-5.2"``) the outer stage goes on as long as *some* switching time is feasible,
    however expensive: near the boundary the only feasible plan is often a one-step (``h = 1``)
    dead-beat manoeuvre costing far more than the whole approach (see the module docstring).

    ``solver="fast"`` (the default, :data:`twostage.defaults.PMPC_SOLVER`) solves the candidate horizons
    of a step in one batched interior-point run (:class:`~twostage.denied.fast_pmpc.FastPMPCSolver`); a
    horizon it does not solve to the own check goes to the IPOPT path with its confirmation (oracle,
    re-solves), so no infeasibility is reported without confirmation, and layouts the batch does not
    cover are solved by IPOPT alone (counted in :attr:`fallbacks`; :attr:`solver_backend` says
    ``"ipopt"``).  ``n_starts``, ``early_stop``, ``seed_starts`` and ``warm_start`` act on both paths.
    ``solver="ipopt"`` is :class:`~twostage.denied.pmpc.PMPCSolver` throughout.  ``twostage bench pmpc`` measured the same
    decisions (benchmarks/README.md); the plans' boundary points ``r_s`` may differ (any point of the
    boundary arc that separates the PSSS is a valid one; the cost does not depend on it).

    ``nlp_solver="sqpmethod"`` solves the primary sub-problems with CasADi's SQP method instead of
    IPOPT (re-solves after a failure still use IPOPT).

    ``solves`` keeps, per step, the :meth:`SubproblemResult.summary` of every sub-problem (IPOPT
    iterations, kind of start, outcome); ``false_infeasible`` counts the corrected ones.

    Parameters
    ----------
    problem : DeniedAreaProblem
        The problem.
    switch_rule : {"planned", "definition-5.2"}
        Default ``DENIED_CONTROLLER["switch_rule"]`` = ``"planned"`` (what configurations default to).
    ipopt_options : dict, optional
        Options of the primary IPOPT solves (re-solves after a failure use the defaults).
    warm_start, seed_starts : bool
        See above (for comparisons).
    confirm : bool
        Confirm every failure (True) or trust the solver's status, as in the thesis (False).
    n_starts : int
        Cold starts of the first solve.
    early_stop : bool
        Stop the ``Ns`` scan at the first confirmed infeasible one (Proposition 5.1).
    build : bool
        ``solver.build_all()`` now: every IPOPT instance and, for ``"fast"``, the kernel, the horizon data
        and the first step from the problem's ``x0`` (else on first use).
    nlp_solver : {"ipopt", "sqpmethod"}
        The NLP solver of the primary IPOPT-path solves.
    solver : {"fast", "ipopt"} or PMPCSolver
        The sub-problem solver: a name of :data:`twostage.defaults.PMPC_SOLVERS` (default
        :data:`twostage.defaults.PMPC_SOLVER`), built with ``ipopt_options``, ``warm_start``, ``confirm`` and
        ``nlp_solver``, or a :class:`~twostage.denied.pmpc.PMPCSolver` (or subclass) of this problem,
        used as it is.

    Attributes
    ----------
    solver_name : str
        ``"fast"``, ``"ipopt"`` or, for a solver object, its class name (what ``result.json`` records).
    fallbacks : int
        Sub-problems of the current run that the fast path did not answer (handed to IPOPT, or the whole
        step for a layout it does not cover), the first step's included.  Always 0 for ``solver="ipopt"``.
    """

    name = "robust-mpc"

    def __init__(self, problem: DeniedAreaProblem, *, switch_rule: str = DENIED_CONTROLLER["switch_rule"],
                 ipopt_options: dict | None = None, warm_start: bool = True, confirm: bool = True,
                 n_starts: int = 6, early_stop: bool = True, build: bool = True, seed_starts: bool = True,
                 nlp_solver: str = "ipopt", solver: str | PMPCSolver = PMPC_SOLVER):
        switch_rule = choice(switch_rule, "switch_rule", SWITCH_RULES)
        n_starts = check_option("n_starts", n_starts)             # before anything is built
        if isinstance(solver, (PMPCSolver, FastPMPCSolver)):      # a solver strategy object
            if solver.pr is not problem:
                raise ConfigError("solver: the solver object is for another problem")
            self.solver, self.solver_name = solver, type(solver).__name__
        else:
            if not isinstance(solver, str):
                raise ConfigError(f"solver: must be one of {', '.join(PMPC_SOLVERS)} or a PMPCSolver, "
                                  f"got {type(solver).__name__}")
            name = choice(solver, "solver", PMPC_SOLVERS)
            kw = dict(ipopt_options=ipopt_options, warm_start=warm_start, confirm=confirm, nlp_solver=nlp_solver)
            if name == "fast":
                self.solver = FastPMPCSolver(problem, n_starts=n_starts, early_stop=early_stop,
                                             seed_starts=seed_starts, **kw)
            else:
                self.solver = PMPCSolver(problem, **kw)
            self.solver_name = name
        if isinstance(self.solver, FastPMPCSolver):
            S = self.solver
            if (S.n_starts, S.early_stop, S.seed_starts) != (int(n_starts), bool(early_stop), bool(seed_starts)):
                raise ConfigError(f"solver: the FastPMPCSolver object was built with n_starts={S.n_starts}, "
                                  f"early_stop={S.early_stop}, seed_starts={S.seed_starts}; give the controller "
                                  "the same (they act on its first step and batches)")
        self.n_starts = int(n_starts)
        self.early_stop = bool(early_stop)
        self.switch_rule = switch_rule
        self.seed_starts = bool(seed_starts)
        if build:
            self.solver.build_all()
        super().__init__(problem)

    def reset(self, x0=None) -> None:
        super().reset(x0)
        self.solves: list[list[dict]] = []
        self._prev: dict[int, SubproblemResult] = {}     # Ns -> result at the previous step
        self.fallbacks = 0
        self.solver.reset_counters()

    @property
    def solver_backend(self) -> str:
        """What answered the sub-problems of the current run: ``"c"`` or ``"numpy"`` (the fast path's
        backend), ``"ipopt"`` (``solver="ipopt"``, or a layout the fast path does not cover)."""
        return self.solver.backend_name if isinstance(self.solver, FastPMPCSolver) else "ipopt"

    def candidates(self, j: int) -> list[int]:
        """Switching times ``Ns > j`` with ``Ns - j`` a candidate horizon and ``Ns <= Ns_max``, ascending."""
        return [j + h for h in self.problem.horizons if j + h <= self.problem.Ns_max]

    def _step(self, j: int, x: np.ndarray) -> tuple[dict[int, SubproblemResult], int | None, str]:
        S = self.solver
        results: dict[int, SubproblemResult] = {}
        infeasible_at, note = None, ""
        prev_same_step: SubproblemResult | None = None
        for Ns in self.candidates(j):
            h = Ns - j
            start = None
            old = self._prev.get(Ns)
            if old is not None and old.feasible and old.h == h + 1 and old.z is not None:
                start = S.convert_start(old, h, kind="warm-shift")
            elif prev_same_step is not None and prev_same_step.feasible and prev_same_step.z is not None:
                start = S.convert_start(prev_same_step, h, kind="warm-Ns")
            if start is not None and not S.warm_start:
                start = {"z": start["z"], "kind": "cold"}          # primal seed, cold IPOPT options
            if not self.seed_starts:
                start = {"z": S.heuristic_start(h, x), "kind": "cold"}   # no seed at all (for comparisons)
            if start is None and j == 0 and not self._prev:
                r = S.solve_multistart(h, x, n_starts=self.n_starts, Ns=Ns)
            else:
                r = S.solve(h, x, start=start, Ns=Ns)
            results[Ns] = r
            prev_same_step = r
            if not r.feasible:
                infeasible_at = Ns
                note = f"confirmed infeasible at Ns={Ns} (margin {r.margin:.3g})" if r.margin is not None else \
                    f"infeasible at Ns={Ns} ({r.note})"
                if self.early_stop:
                    break
        return results, infeasible_at, note

    def control(self, k: int, measurement) -> np.ndarray:
        """``u_k`` from the measured state (see the class); the step's time (:attr:`step_times`) ends when
        ``u_k`` is known: the records of the step (the plan's trajectories and polygons, the sub-problem
        summaries in :attr:`solves`) are made after it."""
        t0 = time.perf_counter()
        pr = self.problem
        it = 0
        if self.switched:
            u = self._inner(k)
            self.step_times.append(time.perf_counter() - t0)
            self.step_iterations.append(it)
            self.solves.append([])
            return u
        x = np.asarray(measurement, float)
        last = self.plans[-1].Ns_star if self.plans else None
        if self.switch_rule == "planned" and last == k:
            results, infeasible_at, note = {}, None, f"planned switching time Ns*={k} reached"
        elif not self.candidates(k):
            results, infeasible_at, note = {}, None, "Ns_max reached"
        else:
            fi0 = self.solver.n_false_infeasible
            results, infeasible_at, note = self._step(k, x)
            self.false_infeasible += self.solver.n_false_infeasible - fi0
            if isinstance(self.solver, FastPMPCSolver):      # the first step's too (a batch as well)
                self.fallbacks += sum(1 for r in results.values() if r.outcome != "fast")
        it = sum(r.iterations for r in results.values())
        feas = {Ns: r for Ns, r in results.items() if r.feasible}
        values = {Ns: (r.value if r.feasible else math.inf) for Ns, r in results.items()}
        if feas:
            Ns_star = min(feas, key=lambda q: feas[q].value)                     # (5.60)
            r = feas[Ns_star]
            u = pr.outer_control(x, Ns_star - k, r.r_Ns)                         # (5.59)
            self._prev = feas
            dt = time.perf_counter() - t0
            ui, Xi = pr.inner_controls(r.r0i, r.r_N)
            self.plans.append(StepPlan(k, x.copy(), Ns_star, r.value, r.r_Ns, r.r_s, r.r0i, r.r_N,
                                       pr.outer_trajectory(x, Ns_star - k, r.r_Ns), Xi,
                                       pr.positions(r.r_Ns) + pr.outer_vertices(Ns_star - k),
                                       pr.positions(r.r_N) + pr.inner_vertices, values))
        else:
            reason = note or "no feasible switching time"
            if note.startswith("confirmed") or note.startswith("infeasible"):
                reason = f"Definition 5.2: {note}"
            p7 = pr.solve_p7(x)
            self.inner_plan = p7
            it += p7.iterations
            self._switch(k, reason, p7.u)
            u = self._inner(k)
            dt = time.perf_counter() - t0
            self.plans.append(StepPlan(k, x.copy(), None, None, values=values))
        self.step_times.append(dt)
        self.step_iterations.append(it)
        self.solves.append([r.summary() for r in results.values()])
        return u

