"""The Chapter 5 study: Monte Carlo runs of the configured controller under each sampler (and, on
request, of the other switching rule and of the nominal controller on the same seeds), the featured
trial's per-step plans, the rule comparison of Fig. 5.9 and an independent recheck of every record.

:func:`run_study` is what ``twostage solve`` runs for a ``denied_area`` configuration; its
``controller`` and ``simulation`` arguments are the settings :func:`twostage.config.core.build_denied_area`
returns.  :func:`make_controller_factory` and :func:`make_sampler` are the one place where
controllers and samplers are built from a controller spec and a sampler name.
"""
from __future__ import annotations

import functools
import math
import time
import warnings
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from twostage.defaults import CHOICES, DENIED_CONTROLLER, DENIED_SIMULATION, PMPC_SOLVER
from twostage.denied import simulation as _simulation
from twostage.denied.controllers import NominalController, RobustMPCController, RobustPlanController
from twostage.denied.problem import DeniedAreaProblem
from twostage.denied.result import DeniedAreaResult, DeniedRun, controller_label, nominal_plan_dict, step_plan_dict
from twostage.denied.simulation import UniformSampler, VertexSampler, check_record, simulate_trial, trial_rngs
from twostage.errors import ConfigError
from twostage.options import check_option
from twostage.parallel import ExecutorError
from twostage.results import PartialResult
from twostage.values import choice

__all__ = ["run_study", "make_controller_factory", "make_sampler", "controller_label", "CONTROLLER_TYPES",
           "SAMPLERS"]

#: ``controller.type`` values.
CONTROLLER_TYPES = CHOICES["controller_type"]
#: ``simulation.sampler`` values of one run (``"both"`` in a configuration runs the two).
SAMPLERS = tuple(s for s in CHOICES["sampler"] if s != "both")
#: Largest dynamics residual the recheck accepts.
RECHECK_TOLERANCE = 1e-9


def make_controller_factory(spec: Mapping) -> Callable[[DeniedAreaProblem], Any]:
    """A picklable ``factory(problem) -> controller`` from a controller spec.

    Parameters
    ----------
    spec : mapping
        ``{"type": "robust_mpc" | "robust_plan" | "nominal", "Ns_max", "inner_steps", "Ns",
        "switch_rule", "solver", "feedback"}`` (the ``controller`` settings of a configuration; ``Ns_max`` and
        ``inner_steps`` belong to the problem and are not used here).  Missing keys take the
        :data:`twostage.defaults.DENIED_CONTROLLER` defaults (``solver``: :data:`twostage.defaults.PMPC_SOLVER`);
        ``Ns`` None means the controller's own
        choice (best (EP5) / (P8) plan).

    Returns
    -------
    callable
        A ``functools.partial`` of the controller class (picklable, for worker processes).
    """
    ctype = check_option("controller_type", spec.get("type"), "type")
    if ctype == "robust_mpc":      # the names checked now, before any controller is built
        solver = spec.get("solver", PMPC_SOLVER)
        return functools.partial(RobustMPCController,
                                 switch_rule=check_option("switch_rule", spec.get("switch_rule",
                                                                                  DENIED_CONTROLLER["switch_rule"])),
                                 solver=solver if not isinstance(solver, str) else check_option("pmpc_solver", solver,
                                                                                                 "solver"))
    if ctype == "robust_plan":
        return functools.partial(RobustPlanController, Ns=spec.get("Ns"))
    return functools.partial(NominalController, Ns=spec.get("Ns"),
                             feedback=spec.get("feedback", DENIED_CONTROLLER["feedback"]))


def make_sampler(name: str, W: Any):
    """The perturbation sampler ``name`` on the polytope ``W``.

    Parameters
    ----------
    name : {"uniform", "vertex"}
        Uniform in ``W`` (:class:`UniformSampler`) or over its vertices (:class:`VertexSampler`).
    W : Polytope
        The perturbation polytope (``problem.W``).

    Returns
    -------
    UniformSampler or VertexSampler
    """
    name = choice(name, "sampler", SAMPLERS)
    return UniformSampler(W) if name == "uniform" else VertexSampler(W)


def _controller_spec(controller: Mapping, problem: DeniedAreaProblem) -> dict:
    """The controller settings with the defaults filled in (keys the configuration gives keep their order)."""
    if not isinstance(controller, Mapping):
        raise ConfigError(f"controller: must be a mapping (type, Ns, switch_rule, feedback), got {type(controller).__name__}")
    spec = dict(controller)
    ctype = check_option("controller_type", spec.get("type"), "controller.type")
    spec.setdefault("Ns_max", problem.Ns_max)
    spec.setdefault("inner_steps", problem.inner_steps)
    for key in ("Ns_max", "inner_steps"):
        if spec[key] != getattr(problem, key):
            raise ConfigError(f"controller.{key}: {spec[key]!r} differs from the problem's {key} = "
                              f"{getattr(problem, key)} (build the problem with it)")
    if ctype == "robust_mpc":
        spec["switch_rule"] = check_option("switch_rule", spec.get("switch_rule", DENIED_CONTROLLER["switch_rule"]),
                                           "controller.switch_rule")
        spec["solver"] = check_option("pmpc_solver", spec.get("solver", PMPC_SOLVER), "controller.solver")
    if ctype == "nominal":
        spec.setdefault("feedback", DENIED_CONTROLLER["feedback"])
    return spec


def _simulation_settings(simulation: Mapping, problem: DeniedAreaProblem) -> dict:
    """The simulation settings with the defaults filled in (given keys keep their order); a missing or
    None ``switch_margin`` becomes the relative default (0.375 x the area radius)."""
    if not isinstance(simulation, Mapping):
        raise ConfigError(f"simulation: must be a mapping, got {type(simulation).__name__}")
    sim = dict(simulation)
    for key, value in DENIED_SIMULATION.items():
        sim.setdefault(key, value)
    if simulation.get("switch_margin") is None:   # (the key keeps its place)
        sim["switch_margin"] = _simulation.default_switch_margin(problem)
    for key in ("sampler", "trials", "seed", "workers"):      # checked before any trial runs
        sim[key] = check_option(key, sim[key], f"simulation.{key}")
    return sim


def run_study(problem: DeniedAreaProblem, *, controller: Mapping, simulation: Mapping,
              progress: Any = None) -> DeniedAreaResult:
    """Run the Monte Carlo of every (controller, sampler) pair the settings ask for.

    Parameters
    ----------
    problem : DeniedAreaProblem
        The problem (its ``Ns_max`` and ``inner_steps`` are the controller's).
    controller : mapping
        The controller spec ``{type, Ns_max, inner_steps, [Ns], [switch_rule], [solver], [feedback]}``
        (:func:`make_controller_factory`).
    simulation : mapping
        ``{trials, seed, sampler ("uniform", "vertex" or "both"), switch_margin, workers,
        compare_nominal, [nominal_Ns], compare_rules}``; missing keys take the
        :data:`twostage.defaults.DENIED_SIMULATION` defaults, except ``switch_margin`` (absolute when
        given, else 0.375 x the area radius: :func:`twostage.denied.simulation.default_switch_margin`).
    progress : object, optional
        An object with ``start(label)``, ``__call__(done, total, record)`` and ``finish()`` (the
        command line's progress line), told about every run and trial.

    Returns
    -------
    DeniedAreaResult
        The runs (the configured controller under each sampler first), the featured trial, the rule
        comparison and the recheck.

    Raises
    ------
    twostage.results.PartialResult
        On Ctrl-C: its ``result`` holds exactly the trials finished so far (``partial=True``).
    twostage.parallel.ExecutorError
        A worker process died: its ``partial`` likewise holds the trials finished before.
    """
    t_all = time.perf_counter()
    spec0, sim = _controller_spec(controller, problem), _simulation_settings(simulation, problem)
    settings = {"controller": dict(spec0), "simulation": dict(sim)}
    samplers = list(SAMPLERS) if sim["sampler"] == "both" else [sim["sampler"]]
    if sim.get("compare_rules") and spec0["type"] != "robust_mpc":
        raise ConfigError(f"simulation.compare_rules: only for controller type robust_mpc, not {spec0['type']}")
    primary = dict(spec0)
    if primary["type"] == "nominal" and primary.get("Ns") is None:
        primary["Ns"] = int(problem.best_nominal_plan().Ns)
    specs = [primary]
    if sim.get("compare_rules"):
        other = "definition-5.2" if primary["switch_rule"] == "planned" else "planned"
        specs.append(dict(primary, switch_rule=other))
    if sim.get("compare_nominal"):
        Ns = sim.get("nominal_Ns") or int(problem.best_nominal_plan().Ns)
        specs.append({"type": "nominal", "Ns_max": primary["Ns_max"], "inner_steps": primary["inner_steps"],
                      "Ns": Ns, "feedback": True})
    progress = progress or _NoProgress()
    runs: list[DeniedRun] = []
    for spec in specs:
        spec["label"] = controller_label(spec)
        for name in samplers:
            sampler = make_sampler(name, problem.W)
            # the nominal controller does no solving: worker processes would only add start-up time
            workers = 1 if spec["type"] == "nominal" else sim["workers"]
            plan = nominal_plan_dict(problem.nominal_plan(spec["Ns"])) if spec["type"] == "nominal" else None
            progress.start(f"{spec['label']} / {name}")
            try:
                # looked up in the module at call time (tests replace run_monte_carlo there)
                mc = _simulation.run_monte_carlo(problem, make_controller_factory(spec), sampler, sim["trials"],
                                                 seed=sim["seed"], workers=workers, progress=progress,
                                                 switch_margin=sim["switch_margin"])
            except (_simulation.MonteCarloInterrupted, ExecutorError) as stop:  # keep what has finished
                progress.finish()
                died = isinstance(stop, ExecutorError)     # a worker process died (else Ctrl-C)
                mc_part = stop.partial if died else stop.result
                if mc_part is not None and mc_part.records:
                    runs.append(DeniedRun(dict(spec), name, sampler.describe(), mc_part, plan))
                n_done = sum(len(r.mc.records) for r in runs)
                k = len(mc_part.records) if mc_part is not None else 0
                note = (f"{'a worker process died' if died else 'interrupted'} during {spec['label']} / {name} "
                        f"after {k} of {sim['trials']} trials; {n_done} finished trial(s) kept")
                partial = DeniedAreaResult(problem, settings, runs, None, None, _recheck(problem, runs),
                                           time.perf_counter() - t_all, [note], partial=True)
                what = f"{n_done} finished trial(s)"
                if died:
                    stop.partial, stop.what = partial, what
                    raise
                raise PartialResult(partial, what) from None
            finally:
                progress.finish()
            runs.append(DeniedRun(dict(spec), name, sampler.describe(), mc, plan))
            _warn_fallbacks(spec, name, mc.summary)
    notes: list[str] = []
    # the featured trial (Figs. 5.5-5.7): the first trial of the primary run that meets the thesis's
    # criterion (near the boundary and target), else the first successful one
    main = runs[0]
    idx = next((r.index for r in main.mc.records if r.near_boundary),
               next((r.index for r in main.mc.records if r.success), 0))
    rec, plans, same = _resimulate(problem, main, idx, sim)
    if not same:
        notes.append(f"trial {idx} re-simulated for its plans differs from the Monte Carlo record")
    featured = {"run": 0, "controller": main.spec["label"], "sampler": main.sampler, "index": idx,
                "success": bool(rec.success), "plans": plans}
    # Fig. 5.9: the first trial that fails under Definition 5.2, with the same seed under the safeguard
    rule_cmp = None
    if sim.get("compare_rules"):
        by_rule = {(r.spec.get("switch_rule"), r.sampler): i for i, r in enumerate(runs)
                   if r.spec["type"] == "robust_mpc"}
        for name in samplers:
            i_def, i_pl = by_rule.get(("definition-5.2", name)), by_rule.get(("planned", name))
            if i_def is None or i_pl is None:
                continue
            failed = [r.index for r in runs[i_def].mc.records if not r.near_boundary]
            if not failed:
                continue
            k = failed[0]
            plans_cmp = {}
            for rule, i in (("definition-5.2", i_def), ("planned", i_pl)):
                _, pls, same = _resimulate(problem, runs[i], k, sim)
                plans_cmp[rule] = {"run": i, "plans": pls, "success": bool(runs[i].mc.records[k].success)}
                if not same:
                    notes.append(f"{rule}/{name} trial {k} re-simulated for its plans differs from the record")
            rule_cmp = {"sampler": name, "index": k, "rules": plans_cmp}
            break
    recheck = _recheck(problem, runs)
    return DeniedAreaResult(problem, settings, runs, featured, rule_cmp, recheck, time.perf_counter() - t_all, notes)


#: A run whose fast path handed more than this share of its sub-problems to IPOPT is warned about.
FALLBACK_WARN_SHARE = 0.05


class FallbackWarning(RuntimeWarning):
    """More than :data:`FALLBACK_WARN_SHARE` of a run's sub-problems fell back from the fast path to IPOPT."""


def _warn_fallbacks(spec: Mapping, sampler: str, summary: Mapping) -> None:
    total = sum(summary.get("solve_outcomes", {}).values())
    fb = int(summary.get("fallbacks", 0))
    if spec.get("solver") == "fast" and total and fb > FALLBACK_WARN_SHARE * total:
        warnings.warn(f"{spec.get('label', 'robust_mpc')} / {sampler}: {fb} of {total} sub-problems "
                      f"({100 * fb / total:.1f} %) fell back from the fast path to IPOPT", FallbackWarning,
                      stacklevel=3)


class _NoProgress:
    def start(self, label: str) -> None:
        pass

    def __call__(self, done: int, total: int, record: Any = None) -> None:
        pass

    def finish(self) -> None:
        pass


def _resimulate(problem: DeniedAreaProblem, run: DeniedRun, index: int, sim: Mapping) -> tuple[Any, list, bool]:
    """Trial ``index`` of ``run`` again in this process, to get the controller's per-step plans."""
    ctrl = make_controller_factory(run.spec)(problem)
    seeds = trial_rngs(sim["seed"], sim["trials"])
    rec = simulate_trial(problem, None, make_sampler(run.sampler, problem.W), np.random.default_rng(seeds[index]),
                         controller=ctrl, switch_margin=sim["switch_margin"], index=index)
    return rec, [step_plan_dict(pl) for pl in ctrl.plans], rec.same_as(run.mc.records[index])


def _recheck(problem: DeniedAreaProblem, runs: Sequence[DeniedRun]) -> dict:
    """:func:`check_record` on every trial: the largest dynamics residual and whether every w_k is in W."""
    worst, all_in, bad = 0.0, True, []
    count = 0
    for run in runs:
        for rec in run.mc.records:
            count += 1
            try:
                r = check_record(problem, rec, tol=math.inf)
            except AssertionError:
                all_in = False
                bad.append(f"{controller_label(run.spec)}/{run.sampler}#{rec.index}")
                X, U, Wk = rec.states, rec.controls, rec.perturbations
                r = float(np.max(np.abs(X[1:] - X[:-1] @ problem.Ad.T - U @ problem.Bd.T - Wk)))
            worst = max(worst, r)
    return {"trials_checked": count, "max_dynamics_residual": worst, "tolerance": RECHECK_TOLERANCE,
            "dynamics_ok": bool(worst <= RECHECK_TOLERANCE), "all_w_in_W": all_in, "w_outside_W": bad}
