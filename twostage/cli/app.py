"""Command line interface: ``twostage solve | examples | --version``.

The CLI only translates files to API calls: it loads a configuration
(:mod:`twostage.config.core`), dispatches on its ``problem`` key through
:data:`PROBLEM_KINDS`, prints a summary, and writes ``result.json`` and figures.

``twostage solve CONFIG|--example NAME [--out DIR] [--no-plots] [--trials N] [--seed S] [--workers W]``;
the last three override ``simulation.*`` of a ``denied_area`` configuration (an error for other
problem types).  For ``denied_area`` (Chapter 5) the solve is a Monte Carlo of the configured
controller under each sampler (and, on request, of the other switching rule and of the nominal
controller on the same seeds), with a one-line progress on stderr when it is a terminal.  Its
``result.json`` holds ``problem``, ``problem_data`` (with ``Ad``, ``Bd`` and ``W``), ``controller``,
``sampler``, ``summary``, ``timing``, ``trials`` (states, controls, perturbations per trial) of the
primary run, every run under ``runs``, ``plan`` for a nominal controller, ``featured_trial`` (its
per-step plans, Figs. 5.5-5.7), ``rule_comparison`` and ``recheck``.

Exit status: 0 success, 2 bad input (configuration or command line), 3 solver
failure, 130 interrupted, 1 internal error. Errors are one line on stderr, never a
traceback unless the environment variable ``TWOSTAGE_DEBUG=1`` is set.

Ctrl-C during a ``denied_area`` Monte Carlo still writes ``result.json``: the trials finished so far,
with ``"partial": true`` (a problem type's solve raises :class:`PartialResult` for that); exit 130.
Reproducibility: :func:`strip_volatile` removes the machine-dependent :data:`VOLATILE_KEYS` (timings,
worker counts); what remains is byte-identical for the same configuration and seed.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import traceback
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, TextIO

from twostage import __version__
from twostage.errors import ConfigError, SolverError
from twostage.jsonio import VOLATILE_KEYS, dumps as _dumps, strip_volatile, to_jsonable as _jsonable  # noqa: F401

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_SOLVER, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
PROG = "twostage"


class PartialResult(KeyboardInterrupt):
    """Raised by a problem type's ``solve`` interrupted by Ctrl-C that has something worth saving:
    ``result`` (exported like a complete result, ``result.json`` then has ``"partial": true``) and
    ``what`` (e.g. ``"3 finished trial(s)"``) for the one-line message. Exit status 130."""

    def __init__(self, result: Any, what: str):
        super().__init__(what)
        self.result, self.what = result, what


class _Interrupted(KeyboardInterrupt):
    """Ctrl-C after a partial result.json was written: ``str()`` is the one-line message."""


# ----------------------------------------------------------------------------- problem registry
@dataclass(frozen=True)
class ProblemKind:
    """How the CLI handles one ``problem:`` type.

    build : configuration mapping -> ``(problem, solve keyword options)``
    solve : ``(problem, **options)`` -> result object
    export : result object -> JSON-able dict (written to ``result.json``)
    summarize : ``(result dict, stream)`` -> prints the human summary
    plot : ``(result dict, out_dir)`` -> list of PNG paths written
    overrides : ``(solve options, {"trials": .., "seed": .., "workers": ..}) -> solve options`` for the
        command-line overrides ``--trials/--seed/--workers`` (None: the problem type takes none)
    """

    build: Callable[[Mapping], tuple[Any, dict]]
    solve: Callable[..., Any]
    export: Callable[[Any], dict]
    summarize: Callable[[Mapping, TextIO], None]
    plot: Callable[[Mapping, Path], list[Path]]
    overrides: Callable[[dict, dict], dict] | None = None


def _tc_build(cfg: Mapping) -> tuple[Any, dict]:
    from twostage.config.core import build_time_costly

    return build_time_costly(cfg)


def _tc_solve(problem: Any, **options: Any) -> Any:
    from twostage.timecostly.core import solve_time_costly

    return solve_time_costly(problem, **options)


def _tc_export(result: Any) -> dict:
    from twostage.config.core import problem_to_dict

    data = result.to_dict()
    data["problem_data"] = problem_to_dict(result.problem)
    return data


def _tc_plot(data: Mapping, out_dir: Path) -> list[Path]:
    from twostage.plotting.timecostly import plot_time_costly

    return plot_time_costly(data, out_dir)


def _fmt_vec(values: Sequence[float], digits: int = 4) -> str:
    return "[" + ", ".join(f"{float(v):.{digits}f}" for v in values) + "]"


def _yes(flag: Any) -> str:
    return "yes" if flag else "NO"


def summarize_time_costly(data: Mapping, out: TextIO) -> None:
    """Print the human summary of a time-costly ``result.json`` dict."""
    pd = data.get("problem_data", {})
    t0, tf = float(data["t0"]), float(data["tf"])
    n = len(data["switching_state"])
    T = pd.get("T")
    w = out.write
    w("Time-costly problem (thesis Chapter 4)\n")
    if T is not None:
        w(f"  n = {n} states, p = {n // 2} position coordinates, switching time t0 = {t0:g}, "
          f"tf in ({t0:g}, {t0 + float(T):g}]\n")
    w("\nOptimum\n")
    w(f"  terminal time        tf = {tf:.6f} (absolute); inner-stage duration tf - t0 = {tf - t0:.6f}\n")
    w(f"  switching state      r*(t0) = {_fmt_vec(data['switching_state'])}\n")
    w(f"  terminal state       r*(tf) = {_fmt_vec(data['terminal_state'])}\n")
    c = data["cost_terms"]
    w("\nCost\n")
    w(f"  outer stage          {c['outer']:14.6f}\n")
    w(f"  inner stage          {c['inner']:14.6f}\n")
    w(f"  time cost phi        {c['time']:14.6f}\n")
    w(f"  total                {data['cost_total']:14.6f}\n")
    cert = data["certificate"]
    w("\nCertificate of (EP2) at the reported tf\n")
    w(f"  branch {cert.get('branch')}, method {cert.get('method')}, strong duality: "
      f"{_yes(cert.get('strong_duality'))}, duality gap {float(cert.get('gap', math.nan)):.3g}\n")
    _summarize_search(data, w)
    _summarize_checks(data, w)
    tm = data.get("timing", {})
    if tm:
        w("\nTiming\n")
        w(f"  scan {tm.get('scan_s', 0):.2f} s, search {tm.get('search_s', 0):.2f} s, simulation "
          f"{tm.get('simulate_s', 0):.2f} s, total {tm.get('total_s', 0):.2f} s "
          f"({tm.get('ep2_solves', '?')} (EP2) solves)\n")
    if not cert.get("strong_duality"):
        w("\nWARNING: strong duality was not certified at the reported tf; the (EP2) solution may not be "
          "globally optimal.\n")


def _summarize_search(data: Mapping, w: Callable[[str], Any]) -> None:
    bis, steps = data["bisection_result"], data["bisection"]
    gs = data["global_search"]
    tf, cost = float(data["tf"]), float(data["cost_total"])
    w("\nTerminal-time search\n")
    w(f"  bisection (Sec. 4.3.3)  {len(steps)} iterations, tf = {bis['tf']:.6f}, cost {bis['cost']:.6f} "
      f"(right endpoint t_r = {bis['right_endpoint']:.6f})\n")
    cands = ", ".join(f"{t:.6f}" for t in gs["candidates"])
    w(f"  global scan             {len(gs['scan']['tf'])} points, local minima at tf = {cands}\n")
    sc = data.get("scan_certificates")
    if sc:
        unc = sc["uncertified_tf"]
        w(f"  certified (EP2) solves  {sc['certified']} of {sc['points']} scan points"
          + (f" (not certified at tf = {', '.join(f'{t:.4g}' for t in unc[:5])}{' ...' if len(unc) > 5 else ''})"
             if unc else "") + "\n")
    if sc and sc.get("failed"):
        f0 = sc["failed"][0]
        w(f"  FAILED (EP2) solves     {len(sc['failed'])} scan point(s) dropped from the search (first at "
          f"tf = {float(f0['tf']):.6g}: {_one_line(f0['error'])})\n")
    w(f"  reported                tf = {tf:.6f}, cost {cost:.6f}\n")
    dtf, dcost = float(bis["tf"]) - tf, float(bis["cost"]) - cost
    T = float(data.get("problem_data", {}).get("T", 1.0))
    if abs(dtf) > 1e-3 * T or dcost > 1e-6 * max(1.0, abs(cost)):
        w(f"  NOTE: the bisection result differs from the global one: bisection tf is {dtf:+.6f} away and "
          f"its cost is {dcost:+.6f} higher; the global minimiser is reported.\n")
    else:
        w(f"  the bisection result agrees with the global one (tf differs by {dtf:+.2e}, cost by {dcost:+.2e})\n")


def _summarize_checks(data: Mapping, w: Callable[[str], Any]) -> None:
    ch = data["checks"]
    w("\nSimulation checks (CasADi integration of the optimal controls)\n")
    w(f"  switching-state error {ch['switch_error']:.2e}, terminal-state error {ch['terminal_error']:.2e}\n")
    w(f"  simulated total cost {ch['cost_simulated']:.6f} (relative error {ch['cost_rel_error']:.2e})\n")
    bad = [k for k in ("switch_error", "terminal_error", "cost_rel_error") if not float(ch[k]) <= 1e-5]
    if bad:
        w(f"WARNING: simulation disagrees with the closed-form solution ({', '.join(bad)} > 1e-5)\n")


# ----------------------------------------------------------------------------- denied_area (Chapter 5)
def _da_build(cfg: Mapping) -> tuple[Any, dict]:
    from twostage.config.core import build_denied_area

    return build_denied_area(cfg)


def _da_overrides(options: dict, given: dict) -> dict:
    """Apply ``--trials/--seed/--workers`` to the ``simulation`` settings."""
    sim = dict(options["simulation"])
    sim.update({k: v for k, v in given.items() if v is not None})
    return dict(options, simulation=sim)


@dataclass
class DeniedRun:
    """One Monte Carlo run: a controller (``spec``: type, label, ...) under one sampler."""

    spec: dict
    sampler: str
    sampler_detail: str
    mc: Any                       # simulate.MonteCarloResult
    plan: dict | None = None      # the (EP5) plan of a nominal controller


@dataclass
class DeniedResult:
    """Everything ``twostage solve`` computes for a ``denied_area`` configuration."""

    problem: Any
    settings: dict
    runs: list
    featured: dict | None
    rule_comparison: dict | None
    recheck: dict
    wall_s: float
    notes: list
    partial: bool = False         # interrupted (Ctrl-C): only the trials finished so far


def _controller_label(spec: Mapping) -> str:
    t = spec["type"]
    if t == "robust_mpc":
        return f"robust_mpc ({spec['switch_rule']})"
    if spec.get("Ns") is not None:
        return f"{t} (Ns={spec['Ns']})"
    return t


def _controller_factory(spec: Mapping):
    import functools

    from twostage.denied import core as denied

    t = spec["type"]
    if t == "robust_mpc":
        return functools.partial(denied.RobustMPCController, switch_rule=spec["switch_rule"])
    if t == "robust_plan":
        return functools.partial(denied.RobustPlanController, Ns=spec.get("Ns"))
    return functools.partial(denied.NominalController, Ns=spec["Ns"], feedback=spec.get("feedback", True))


def _make_sampler(name: str, W: Any):
    from twostage.denied.simulation import UniformSampler, VertexSampler

    return UniformSampler(W) if name == "uniform" else VertexSampler(W)


def _nominal_plan_dict(plan: Any) -> dict:
    return {"Ns": int(plan.Ns), "N": int(plan.N), "switching_state": plan.r_Ns.tolist(),
            "terminal_state": plan.r_N.tolist(), "cost": float(plan.value), "outer_cost": float(plan.outer_cost),
            "inner_cost": float(plan.inner_cost), "states": plan.x.tolist(), "controls": plan.u.tolist(),
            "certificate": {"strong_duality": bool(plan.p4.strong_duality), "gap": float(plan.p4.gap),
                            "method": plan.p4.method, "branch": plan.p4.branch,
                            "verification": plan.p4.verification}}


def _step_plan_dict(pl: Any) -> dict:
    arr = lambda a: None if a is None else a.tolist()  # noqa: E731
    return {"j": int(pl.j), "x": pl.x.tolist(), "Ns_star": None if pl.Ns_star is None else int(pl.Ns_star),
            "cost": None if pl.cost is None else float(pl.cost), "switching_state": arr(pl.r_Ns),
            "r_s": arr(pl.r_s), "inner_initial_state": arr(pl.r0i), "terminal_state": arr(pl.r_N),
            "x_outer": arr(pl.x_outer), "x_inner": arr(pl.x_inner), "psss": arr(pl.psss), "psts": arr(pl.psts),
            "values": {str(k): float(v) for k, v in sorted(pl.values.items())}}


class _Progress:
    """One-line ``\\r`` progress of the Monte Carlo on ``stream``, only when it is a terminal."""

    def __init__(self, stream: TextIO):
        self.stream = stream
        try:
            self.tty = bool(stream.isatty())
        except (AttributeError, ValueError):
            self.tty = False
        self.label, self.t0, self.width = "", 0.0, 0

    def start(self, label: str) -> None:
        import time

        self.label, self.t0 = label, time.perf_counter()

    def __call__(self, done: int, total: int, record: Any = None) -> None:
        if not self.tty:
            return
        import time

        el = time.perf_counter() - self.t0
        eta = f", ~{el / done * (total - done):.0f} s left" if 0 < done < total else ""
        line = f"  {self.label}: {done}/{total} trials ({el:.0f} s{eta})"
        self.width = max(self.width, len(line))
        self.stream.write("\r" + line.ljust(self.width))
        self.stream.flush()

    def finish(self) -> None:
        if self.tty and self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()
        self.width = 0


def _resimulate(problem: Any, run: DeniedRun, index: int, settings: Mapping) -> tuple[Any, list, bool]:
    """Trial ``index`` of ``run`` again in this process, to get the controller's per-step plans."""
    import numpy as np

    from twostage.denied.simulation import simulate_trial, trial_rngs

    sim = settings["simulation"]
    ctrl = _controller_factory(run.spec)(problem)
    seeds = trial_rngs(sim["seed"], sim["trials"])
    rec = simulate_trial(problem, None, _make_sampler(run.sampler, problem.W), np.random.default_rng(seeds[index]),
                         controller=ctrl, switch_margin=sim["switch_margin"], index=index)
    return rec, [_step_plan_dict(pl) for pl in ctrl.plans], rec.same_as(run.mc.records[index])


def _recheck(problem: Any, runs: Sequence[DeniedRun]) -> dict:
    """simulate.check_record on every trial: largest dynamics residual and whether every w_k is in W."""
    import numpy as np

    from twostage.denied.simulation import check_record

    worst, all_in, bad = 0.0, True, []
    count = 0
    for run in runs:
        for rec in run.mc.records:
            count += 1
            try:
                r = check_record(problem, rec, tol=math.inf)
            except AssertionError:
                all_in = False
                bad.append(f"{_controller_label(run.spec)}/{run.sampler}#{rec.index}")
                X, U, Wk = rec.states, rec.controls, rec.perturbations
                r = float(np.max(np.abs(X[1:] - X[:-1] @ problem.Ad.T - U @ problem.Bd.T - Wk)))
            worst = max(worst, r)
    return {"trials_checked": count, "max_dynamics_residual": worst, "tolerance": 1e-9,
            "dynamics_ok": bool(worst <= 1e-9), "all_w_in_W": all_in, "w_outside_W": bad}


def _da_solve(problem: Any, *, controller: Mapping, simulation: Mapping) -> DeniedResult:
    """Run the Monte Carlo of every (controller, sampler) pair the settings ask for."""
    import time

    from twostage.denied.simulation import MonteCarloInterrupted, run_monte_carlo

    t_all = time.perf_counter()
    sim = dict(simulation)
    settings = {"controller": dict(controller), "simulation": sim}
    samplers = ["uniform", "vertex"] if sim["sampler"] == "both" else [sim["sampler"]]
    primary = dict(controller)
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
    progress = _Progress(sys.stderr)
    runs: list[DeniedRun] = []
    for spec in specs:
        spec["label"] = _controller_label(spec)
        for name in samplers:
            sampler = _make_sampler(name, problem.W)
            # the nominal controller does no solving: worker processes would only add start-up time
            workers = 1 if spec["type"] == "nominal" else sim["workers"]
            plan = _nominal_plan_dict(problem.nominal_plan(spec["Ns"])) if spec["type"] == "nominal" else None
            progress.start(f"{spec['label']} / {name}")
            try:
                mc = run_monte_carlo(problem, _controller_factory(spec), sampler, sim["trials"], seed=sim["seed"],
                                     workers=workers, progress=progress, switch_margin=sim["switch_margin"])
            except MonteCarloInterrupted as intr:  # Ctrl-C: keep what has finished, marked partial
                progress.finish()
                if intr.result.records:
                    runs.append(DeniedRun(dict(spec), name, sampler.describe(), intr.result, plan))
                n_done = sum(len(r.mc.records) for r in runs)
                note = (f"interrupted during {spec['label']} / {name} after {len(intr.result.records)} of "
                        f"{sim['trials']} trials; {n_done} finished trial(s) kept")
                partial = DeniedResult(problem, settings, runs, None, None, _recheck(problem, runs),
                                       time.perf_counter() - t_all, [note], partial=True)
                raise PartialResult(partial, f"{n_done} finished trial(s)") from None
            finally:
                progress.finish()
            runs.append(DeniedRun(dict(spec), name, sampler.describe(), mc, plan))
    notes: list[str] = []
    # the featured trial (Figs. 5.5-5.7): the first successful trial of the primary run
    main = runs[0]
    idx = next((r.index for r in main.mc.records if r.success), 0)
    rec, plans, same = _resimulate(problem, main, idx, settings)
    if not same:
        notes.append(f"trial {idx} re-simulated for its plans differs from the Monte Carlo record")
    featured = {"run": 0, "controller": main.spec["label"], "sampler": main.sampler, "index": idx,
                "success": bool(rec.success), "plans": plans}
    # Fig. 5.9: the first trial that fails under Definition 5.2, with the same seed under the safeguard
    rule_cmp = None
    if sim.get("compare_rules"):
        by_rule = {(r.spec.get("switch_rule"), r.sampler): i for i, r in enumerate(runs) if r.spec["type"] == "robust_mpc"}
        for name in samplers:
            i_def, i_pl = by_rule.get(("definition-5.2", name)), by_rule.get(("planned", name))
            if i_def is None or i_pl is None:
                continue
            failed = [r.index for r in runs[i_def].mc.records if not r.success]
            if not failed:
                continue
            k = failed[0]
            plans_cmp = {}
            for rule, i in (("definition-5.2", i_def), ("planned", i_pl)):
                _, pls, same = _resimulate(problem, runs[i], k, settings)
                plans_cmp[rule] = {"run": i, "plans": pls, "success": bool(runs[i].mc.records[k].success)}
                if not same:
                    notes.append(f"{rule}/{name} trial {k} re-simulated for its plans differs from the record")
            rule_cmp = {"sampler": name, "index": k, "rules": plans_cmp}
            break
    recheck = _recheck(problem, runs)
    return DeniedResult(problem, settings, runs, featured, rule_cmp, recheck, time.perf_counter() - t_all, notes)


def _finite(obj: Any) -> Any:
    """Non-finite floats -> None (strict JSON), recursively."""
    if isinstance(obj, Mapping):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return obj


def _reason_group(reason: str) -> str:
    """A switch reason without its numbers (``Ns*=17`` -> ``Ns*``), for the histogram."""
    import re

    return re.sub(r"\s*\(margin [^)]*\)", "", re.sub(r"(Ns\*?)=\d+", r"\1", reason)).strip()


def _trial_dict(rec: Any) -> dict:
    return {
        "index": int(rec.index), "success": bool(rec.success), "proper_switch": bool(rec.proper_switch),
        "target_reached": bool(rec.target_reached), "switched_outside": bool(rec.switched_outside),
        "switch_step": int(rec.switch_step), "switch_reason": rec.switch_reason,
        "switch_distance": float(rec.switch_distance), "terminal_norm": float(rec.terminal_norm), "N": int(rec.N),
        "cost": float(rec.cost), "states": rec.states.tolist(), "controls": rec.controls.tolist(),
        "perturbations": rec.perturbations.tolist(),
        "Ns_star": [None if v is None else int(v) for v in rec.Ns_star],
        "plan_costs": [None if v is None else float(v) for v in rec.plan_costs],
        "step_ms": [1000.0 * t for t in rec.step_times], "step_iterations": list(rec.step_iterations),
        "false_infeasible": int(rec.false_infeasible), "solve_outcomes": dict(rec.solve_outcomes),
        "wall_s": float(rec.wall_time), "error": rec.error or None,
    }


def _run_dict(run: DeniedRun) -> dict:
    s = dict(run.mc.summary)
    summary = {"trials": int(s["n_trials"]), **s,
               "switch_reason_groups": dict(Counter(_reason_group(r.switch_reason) for r in run.mc.records).most_common())}
    walls = sorted(r.wall_time for r in run.mc.records)
    timing = {"step_ms_median": s["step_ms_median"], "step_ms_max": s["step_ms_max"], "wall_s": run.mc.wall_time,
              "trial_s_median": walls[len(walls) // 2], "workers": int(run.mc.workers)}
    d = {"controller": dict(run.spec), "sampler": run.sampler, "sampler_detail": run.sampler_detail,
         "seed": int(run.mc.seed), "summary": summary, "timing": timing, "partial": bool(run.mc.partial),
         "trials": [_trial_dict(r) for r in run.mc.records]}
    if run.plan is not None:
        d["plan"] = run.plan
    return d


def _da_export(result: DeniedResult) -> dict:
    from twostage.config.core import denied_problem_to_dict

    runs = [_run_dict(r) for r in result.runs]
    main = runs[0] if runs else {"controller": dict(result.settings["controller"]), "sampler": None,
                                 "summary": None, "timing": {}, "trials": []}  # interrupted before any trial
    data = {
        "problem": "denied_area",
        "partial": bool(result.partial),
        "problem_data": denied_problem_to_dict(result.problem),
        "controller": dict(main["controller"]),
        "sampler": main["sampler"],
        "simulation": dict(result.settings["simulation"]),
        "summary": main["summary"],
        "timing": dict(main["timing"], total_wall_s=result.wall_s),
        "trials": main["trials"],
        "runs": runs,
        "featured_trial": result.featured,
        "rule_comparison": result.rule_comparison,
        "recheck": result.recheck,
        "notes": list(result.notes),
        "wall_s": result.wall_s,
    }
    if "plan" in main:
        data["plan"] = main["plan"]
    return _finite(data)


def _pct(x: Any) -> str:
    return "  n/a" if x is None else f"{100 * float(x):5.1f} %"


def _num(x: Any, fmt: str = ".4g") -> str:
    return "n/a" if x is None else format(float(x), fmt)


def summarize_denied_area(data: Mapping, out: TextIO) -> None:
    """Print the human summary of a denied-area ``result.json`` dict."""
    pd, sim = data["problem_data"], data["simulation"]
    w = out.write
    W = pd["W"]
    if W.get("box"):
        lo, hi = W["box"]["lower"], W["box"]["upper"]
        wdesc = (f"box [{lo[0]:g}, {hi[0]:g}]^{len(lo)}" if len(set(lo)) == 1 and len(set(hi)) == 1
                 else f"box {_fmt_vec(lo, 3)} .. {_fmt_vec(hi, 3)}")
    else:
        wdesc = f"polytope with {len(W['g'])} facets"
    if data.get("partial"):
        w("PARTIAL RESULT (interrupted): only the trials finished before the interruption\n\n")
    w("Denied area (thesis Chapter 5): robust target reaching under perturbations\n")
    w(f"  n = {pd['n']}, p = {pd['p']}, Ts = {pd['Ts']:g}, d1 = {pd['d1']:g}, d2 = {pd['d2']:g}, "
      f"Ns_max = {pd['Ns_max']}, inner_steps = {pd['inner_steps']}, x0 = {_fmt_vec(pd['x0'], 3)}\n")
    w(f"  W: {wdesc}, {len(W['vertices'])} vertices\n")
    w(f"  Monte Carlo: {sim['trials']} trials per run, seed {sim['seed']}, {sim['workers']} worker(s), "
      f"proper switch: d1 <= |x_s,p| <= d1 + {sim['switch_margin']:g}\n")
    for run in data["runs"]:
        s, tm = run["summary"], run["timing"]
        w(f"\n{run['controller']['label']} / {run['sampler_detail']}: {s['trials']} trials, {tm['wall_s']:.1f} s\n")
        w(f"  success {_pct(s['success_rate'])}   proper switch {_pct(s['proper_switch_rate'])} "
          f"(outside {_pct(s['outside_rate'])})   target {_pct(s['target_rate'])}\n")
        hist = ", ".join(f"{k}: {v}" for k, v in s["switch_step"].items())
        w(f"  switching step    {hist}\n")
        sd, tn, c = s["switch_distance"], s["terminal_norm"], s["cost"]
        w(f"  switch distance   |x_s,p| - d1: median {_num(sd['median'], '.3f')}, min {_num(sd['min'], '.3f')}, "
          f"max {_num(sd['max'], '.3f')}; terminal |x_N,p|: max {_num(tn['max'], '.3f')} (d2 = {pd['d2']:g})\n")
        w(f"  cost              median {_num(c['median'], '.2f')} (min {_num(c['min'], '.2f')}, "
          f"max {_num(c['max'], '.2f')})\n")
        w(f"  step time         median {_num(tm['step_ms_median'], '.2f')} ms, max {_num(tm['step_ms_max'], '.2f')} ms"
          f" (outer-stage control calls)\n")
        outc = ", ".join(f"{k} {v}" for k, v in s.get("solve_outcomes", {}).items())
        w(f"  false infeasible  {s['false_infeasible']} detected (and corrected)"
          + (f"; sub-problem outcomes: {outc}" if outc else "") + "\n")
        reasons = "; ".join(f"{k}: {v}" for k, v in s["switch_reason_groups"].items())
        w(f"  switch reasons    {reasons}\n")
        if s.get("solver_failures"):
            w(f"  SOLVER FAILURES   {s['solver_failures']} trial(s) stopped by a solver error (counted as failed); "
              f"first: {s['solver_errors'][0]}\n")
        if "plan" in run:
            pl = run["plan"]
            cert = pl.get("certificate") or {}
            w(f"  (EP5) plan        Ns = {pl['Ns']}, r_Ns = {_fmt_vec(pl['switching_state'], 3)}, "
              f"r_N = {_fmt_vec(pl['terminal_state'], 3)}, cost {pl['cost']:.3f}, strong duality: "
              f"{_yes(cert.get('strong_duality'))}\n")
    w("\nOverview\n")
    w(f"  {'controller':<30} {'sampler':<8} {'success':>8} {'proper':>8} {'target':>8} {'cost med':>9} "
      f"{'ms med':>7} {'ms max':>7}\n")
    for run in data["runs"]:
        s, tm = run["summary"], run["timing"]
        w(f"  {run['controller']['label']:<30} {run['sampler']:<8} {_pct(s['success_rate']):>8} "
          f"{_pct(s['proper_switch_rate']):>8} {_pct(s['target_rate']):>8} {_num(s['cost']['median'], '.1f'):>9} "
          f"{_num(tm['step_ms_median'], '.1f'):>7} {_num(tm['step_ms_max'], '.1f'):>7}\n")
    rc = data["recheck"]
    w(f"\nRecheck of the recorded data ({rc['trials_checked']} trials): max |x_k+1 - A^D x_k - B^D u_k - w_k| = "
      f"{rc['max_dynamics_residual']:.2e} (tolerance {rc['tolerance']:g}), every w_k in W: {_yes(rc['all_w_in_W'])}\n")
    if not (rc["dynamics_ok"] and rc["all_w_in_W"]):
        w("WARNING: the recorded trials do not satisfy (5.6) with w_k in W\n")
    for note in data.get("notes", []):
        w(f"NOTE: {note}\n")
    w(f"\nWall time {data['wall_s']:.1f} s\n")


def _da_plot(data: Mapping, out_dir: Path) -> list[Path]:
    from twostage.plotting.denied import plot_denied_area

    return plot_denied_area(data, out_dir)

#: ``problem:`` name -> handlers. A new problem type registers here and in
#: :data:`twostage.config.core.BUILDERS`.
PROBLEM_KINDS: dict[str, ProblemKind] = {
    "time_costly": ProblemKind(
        build=_tc_build, solve=_tc_solve, export=_tc_export, summarize=summarize_time_costly, plot=_tc_plot
    ),
    "denied_area": ProblemKind(
        build=_da_build, solve=_da_solve, export=_da_export, summarize=summarize_denied_area, plot=_da_plot,
        overrides=_da_overrides,
    ),
    "quadrotor_denied_area": ProblemKind(
        build=lambda cfg: _qx().build_quadrotor_denied_area(cfg),
        solve=lambda problem, **opts: _qx().solve_quadrotor_denied_area(problem, **opts),
        export=lambda result: result.to_dict(),
        summarize=lambda data, out: _qx().summarize_quadrotor_denied_area(data, out),
        plot=lambda data, out_dir: _qx().plot_quadrotor_denied_area(data, out_dir),
        overrides=lambda options, given: _qx().override_quadrotor_denied_area(options, given),
    ),
}


def _qx():
    from twostage.quadrotor import experiment

    return experiment


# ----------------------------------------------------------------------------- argument parsing
class _UsageError(Exception):
    """Command-line usage error (reported on one line, exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line (no usage dump) and never call sys.exit."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise _UsageError(f"{message} (see '{self.prog} --help')")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG,
        description="Two-stage optimal control toward a target inside a time-costly or denied area (Cheng, 2018).",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    solve = sub.add_parser("solve", help="solve a problem from a YAML file or an embedded example",
                           description="Solve a problem; print a summary and write DIR/result.json and figures.")
    src = solve.add_mutually_exclusive_group()
    src.add_argument("config", nargs="?", metavar="CONFIG.yaml", help="configuration file")
    src.add_argument("--example", metavar="NAME", help="embedded example (see 'twostage examples')")
    solve.add_argument("--out", metavar="DIR", default="out", help="output directory (default: out/)")
    solve.add_argument("--no-plots", action="store_true", help="do not write PNG figures")
    solve.add_argument("--trials", type=int, metavar="N", help="denied_area: Monte Carlo trials per run "
                       "(overrides simulation.trials)")
    solve.add_argument("--seed", type=int, metavar="S", help="denied_area: random seed (overrides simulation.seed)")
    solve.add_argument("--workers", type=int, metavar="W", help="denied_area: worker processes "
                       "(overrides simulation.workers)")

    ex = sub.add_parser("examples", help="list the embedded examples (or print one)",
                        description="List the embedded examples, or print the YAML of one of them.")
    ex.add_argument("name", nargs="?", metavar="NAME", help="print this example's YAML (to copy and edit)")

    bench = sub.add_parser("bench", help="time the solvers side by side (benchmark suites)",
                           description="Run benchmark suites; print a table, write DIR/bench.json, bench.csv and PNGs.")
    bench.add_argument("suites", nargs="*", metavar="SUITE", help="suites to run (default: all)")
    bench.add_argument("--quick", action="store_true", help="small instances and few rounds (under 2 minutes)")
    bench.add_argument("--out", metavar="DIR", default="bench-out", help="output directory (default: bench-out/)")
    bench.add_argument("--no-plots", action="store_true", help="do not write PNG figures")

    from twostage.cli import bat as cli_bat
    from twostage.cli import sweep as cli_sweep

    cli_bat.add_parser(sub)
    cli_sweep.add_parsers(sub)
    return parser


# ----------------------------------------------------------------------------- commands


def _prepare_out(out: str) -> Path:
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ConfigError(f"--out: {out} exists and is not a directory") from None
    except OSError as err:
        raise ConfigError(f"--out: cannot create directory {out}: {err.strerror or err}") from None
    if not os.access(path, os.W_OK):
        raise ConfigError(f"--out: directory {out} is not writable")
    return path


def _solve_recording_warnings(kind: ProblemKind, problem: Any, options: dict) -> tuple[Any, list[dict]]:
    """Solve, collecting library warnings (e.g. cvxpy's 'Solution may be inaccurate') instead of
    letting them spill multi-line text on stderr; returns the result and the distinct warnings."""
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        result = kind.solve(problem, **options)
    return result, _count_warnings(records)


def _count_warnings(records: Sequence[Any]) -> list[dict]:
    """Distinct warnings (category, one-line message, where) with their counts."""
    counts = Counter((w.category.__name__, _one_line(str(w.message)), Path(w.filename).name, w.lineno)
                     for w in records)
    return [{"category": c, "message": m, "where": f"{f}:{ln}", "count": k} for (c, m, f, ln), k in counts.items()]


def _summarize_warnings(caught: list[dict], out: TextIO) -> None:
    if not caught:
        return
    total = sum(w["count"] for w in caught)
    out.write(f"\nWarnings raised while solving ({total}; see 'warnings' in result.json)\n")
    for w in caught:
        out.write(f"  {w['count']} x {w['category']} at {w['where']}: {w['message']}\n")


def _load(args: argparse.Namespace) -> tuple[dict, str]:
    from twostage.config.core import load_config
    from twostage.examples import example_path

    if args.example is not None:
        return load_config(example_path(args.example)), f"example:{args.example}"
    if args.config is None:
        raise _UsageError("give a configuration file or --example NAME (see 'twostage solve --help')")
    return load_config(args.config), str(args.config)


def cmd_solve(args: argparse.Namespace, out: TextIO) -> int:
    from twostage.config.core import MAX_TRIALS, MAX_WORKERS, problem_name

    cfg, source = _load(args)
    name = problem_name(cfg, PROBLEM_KINDS)
    kind = PROBLEM_KINDS[name]
    given = {k: getattr(args, k, None) for k in ("trials", "seed", "workers")}
    given = {k: val for k, val in given.items() if val is not None}
    for key, val in given.items():
        if kind.overrides is None:
            raise _UsageError(f"--{key}: only for denied_area configurations (this one is {name})")
        if val < (0 if key == "seed" else 1):
            raise _UsageError(f"--{key}: must be at least {0 if key == 'seed' else 1}, got {val}")
        top = {"trials": MAX_TRIALS, "workers": MAX_WORKERS}.get(key)
        if top is not None and val > top:
            raise _UsageError(f"--{key}: must be at most {top}, got {val}")
    with warnings.catch_warnings(record=True) as build_records:  # e.g. numpy overflow on huge inputs:
        warnings.simplefilter("always")                          # recorded, never multi-line stderr
        problem, options = kind.build(cfg)
    build_warnings = _count_warnings(build_records)
    if given:
        options = kind.overrides(options, given)
    out_dir = _prepare_out(args.out)
    out.write(f"{PROG} {__version__}: solving {source}\n\n")
    out.flush()
    try:
        result, caught = _solve_recording_warnings(kind, problem, options)
    except PartialResult as intr:  # Ctrl-C: save what has finished, marked partial, then exit 130
        data = dict(kind.export(intr.result), partial=True)
        json_path = _write_result(data, build_warnings, cfg, source, out_dir)
        kind.summarize(data, out)
        out.write(f"\nWrote {json_path} (partial)\n")
        raise _Interrupted(f"stopped by the user; {intr.what} written to {json_path} (marked partial)") from None
    caught = build_warnings + caught
    data = kind.export(result)
    kind.summarize(data, out)
    _summarize_warnings(caught, out)
    json_path = _write_result(data, caught, cfg, source, out_dir)
    out.write(f"\nWrote {json_path}\n")
    if not args.no_plots:
        for path in kind.plot(data, out_dir):
            out.write(f"Wrote {path}\n")
    return EXIT_OK


def _write_result(data: Mapping, caught: list, cfg: Mapping, source: str, out_dir: Path) -> Path:
    """Write ``out_dir/result.json`` (strict JSON): the exported result plus warnings and provenance."""
    record = dict(data)
    record["warnings"] = caught
    record["version"] = __version__
    record["config"] = cfg
    record["config_source"] = source
    json_path = out_dir / "result.json"
    try:
        json_path.write_text(_dumps(_jsonable(record)) + "\n", encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"--out: cannot write {json_path}: {err.strerror or err}") from None
    return json_path


def cmd_examples(args: argparse.Namespace, out: TextIO) -> int:
    from twostage.examples import example_description, example_path, list_examples

    if args.name is not None:
        out.write(example_path(args.name).read_text(encoding="utf-8"))
        return EXIT_OK
    names = list_examples()
    width = max((len(n) for n in names), default=0)
    for name in names:
        out.write(f"{name:<{width}}  {example_description(name)}\n")
    out.write("\nSolve one with: twostage solve --example NAME; print its YAML with: twostage examples NAME\n")
    return EXIT_OK


def cmd_bench(args: argparse.Namespace, out: TextIO) -> int:
    from twostage import bench

    outdir = _prepare_out(args.out)
    report = bench.run(args.suites or None, quick=args.quick, out=outdir, plots=not args.no_plots,
                       log=lambda line: out.write(line + "\n"))
    out.write(f"\nWrote {outdir / 'bench.json'} and {outdir / 'bench.csv'} ({report['wall_s']:.1f} s)\n")
    bad = [r for r in report["records"] if not r["agrees"]]
    for r in bad:
        out.write(f"WARNING: {r['suite']}: '{r['contender']}' disagrees with the reference\n")
    return EXIT_OK


def cmd_bat(args: argparse.Namespace, out: TextIO) -> int:
    from twostage.cli import bat as cli_bat

    return cli_bat.run(args, out=out)


COMMANDS: dict[str, Callable[[argparse.Namespace, TextIO], int]] = {
    "solve": cmd_solve,
    "examples": cmd_examples,
    "bench": cmd_bench,
    "bat": cmd_bat,
    "sweep": lambda args, out: _sweep().run_sweep(args, out),
    "sweep-summary": lambda args, out: _sweep().run_summary(args, out),
}


def _sweep():
    from twostage.cli import sweep as cli_sweep

    return cli_sweep


# ----------------------------------------------------------------------------- entry point
def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _fail(kind: str, message: str, code: int) -> int:
    if os.environ.get("TWOSTAGE_DEBUG") == "1":
        traceback.print_exc()
    sys.stderr.write(f"{PROG}: {kind}: {_one_line(message)}\n")
    sys.stderr.flush()
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help / --version
            return int(exc.code or 0)
        if args.command is None:
            raise _UsageError(f"missing command: one of {', '.join(COMMANDS)} (see 'twostage --help')")
        return COMMANDS[args.command](args, sys.stdout)
    except (_UsageError, ConfigError) as err:
        return _fail("error", str(err), EXIT_USAGE)
    except SolverError as err:
        return _fail("solver error", str(err), EXIT_SOLVER)
    except KeyboardInterrupt as err:
        msg = str(err) if isinstance(err, _Interrupted) else "stopped by the user"
        return _fail("interrupted", msg, EXIT_INTERRUPTED)
    except BrokenPipeError:  # e.g. 'twostage examples | head -1': stop quietly
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - avoid a second error at interpreter exit
        return EXIT_OK
    except Exception as err:  # noqa: BLE001 - the CLI never shows a traceback unless debugging
        hint = "" if os.environ.get("TWOSTAGE_DEBUG") == "1" else " (set TWOSTAGE_DEBUG=1 for a traceback)"
        return _fail("internal error", f"{type(err).__name__}: {err}{hint}", EXIT_INTERNAL)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
