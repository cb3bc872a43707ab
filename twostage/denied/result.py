"""The result of the Chapter 5 study (:func:`twostage.denied.study.run_study`): runs, the featured trial,
the rule comparison, the recheck; its ``result.json`` content, summary text and figures.

``DeniedAreaResult.to_dict()`` (``_export``) is the ``result.json`` of ``twostage solve`` for a
``denied_area`` configuration: ``problem``, ``partial``, ``problem_data`` (with ``Ad``, ``Bd`` and
``W``, :meth:`DeniedAreaProblem.to_dict`), ``controller``, ``sampler``, ``simulation``, ``summary``,
``timing``, ``trials`` (states, controls, perturbations per trial) of the primary run, every run under
``runs``, ``plan`` for a nominal controller, ``featured_trial`` (its per-step plans, Figs. 5.5-5.7),
``rule_comparison`` (Fig. 5.9), ``recheck``, ``notes`` and ``wall_s``.
"""
from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence, TextIO

from twostage.denied.problem import DeniedAreaProblem, NominalPlan
from twostage.denied.simulation import MonteCarloResult, TrialRecord
from twostage.results import Result

__all__ = ["DeniedRun", "DeniedAreaResult", "summarize_denied_area", "controller_label"]


@dataclass
class DeniedRun:
    """One Monte Carlo run of the study: a controller under one sampler.

    Attributes
    ----------
    spec : dict
        The controller spec (``type``, ``Ns_max``, ``inner_steps``, ``Ns``, ``switch_rule``, ``feedback``,
        ``label``).
    sampler : str
        ``"uniform"`` or ``"vertex"``.
    sampler_detail : str
        The sampler's description (e.g. ``"uniform (box)"``).
    mc : MonteCarloResult
        The records and their summary.
    plan : dict or None
        The (EP5) plan of a nominal controller (the ``plan`` of ``result.json``).
    """

    spec: dict
    sampler: str
    sampler_detail: str
    mc: MonteCarloResult
    plan: dict | None = None

    @property
    def label(self) -> str:
        """``"<controller label> / <sampler>"``."""
        return f"{self.spec.get('label') or controller_label(self.spec)} / {self.sampler}"

    @property
    def success_rate(self) -> float | None:
        """Fraction of successful trials: switched outside and reached the target (None before any trial)."""
        return None if self.mc.summary is None else float(self.mc.summary["success_rate"])


@dataclass(repr=False)
class DeniedAreaResult(Result):
    """Everything the Chapter 5 study computes for a ``denied_area`` configuration.

    Attributes
    ----------
    problem : DeniedAreaProblem
        The problem.
    settings : dict
        ``{"controller": .., "simulation": ..}`` as given to :func:`twostage.denied.study.run_study`.
    runs : list of DeniedRun
        The Monte Carlo runs: the configured controller under each sampler first, then the other
        switching rule (``compare_rules``) and the nominal controller (``compare_nominal``).
    featured : dict or None
        The featured trial (Figs. 5.5-5.7): the first successful trial of the primary run, re-simulated
        for its per-step plans (``run``, ``controller``, ``sampler``, ``index``, ``success``, ``plans``).
    rule_comparison : dict or None
        Fig. 5.9: the first trial failing under Definition 5.2 and the same seed under the other rule.
    recheck : dict
        :func:`twostage.denied.simulation.check_record` over every trial: ``trials_checked``,
        ``max_dynamics_residual``, ``tolerance``, ``dynamics_ok``, ``all_w_in_W``, ``w_outside_W``.
    wall_s : float
        Seconds for the whole study.
    notes : list of str
        Remarks (an interruption, a re-simulation that differs from its record).
    partial : bool
        Interrupted (Ctrl-C): only the trials finished so far.
    """

    problem: DeniedAreaProblem
    settings: dict
    runs: list
    featured: dict | None
    rule_comparison: dict | None
    recheck: dict
    wall_s: float
    notes: list = field(default_factory=list)
    partial: bool = False

    kind = "denied_area"

    # ------------------------------------------------------------------ Result hooks
    def _export(self) -> dict:
        runs = [_run_dict(r) for r in self.runs]
        main = runs[0] if runs else {"controller": dict(self.settings["controller"]), "sampler": None,
                                     "summary": None, "timing": {}, "trials": []}  # interrupted before any trial
        data = {
            "problem": "denied_area",
            "partial": bool(self.partial),
            "problem_data": self.problem.to_dict(),
            "controller": dict(main["controller"]),
            "sampler": main["sampler"],
            "simulation": dict(self.settings["simulation"]),
            "summary": main["summary"],
            "timing": dict(main["timing"], total_wall_s=self.wall_s),
            "trials": main["trials"],
            "runs": runs,
            "featured_trial": self.featured,
            "rule_comparison": self.rule_comparison,
            "recheck": self.recheck,
            "notes": list(self.notes),
            "wall_s": self.wall_s,
        }
        if "plan" in main:
            data["plan"] = main["plan"]
        return _finite(data)

    def _summarize(self, data: Mapping, out: TextIO) -> None:
        summarize_denied_area(data, out)

    def _figures(self, data: Mapping) -> dict:
        from twostage.plotting.denied import figures_denied_area   # matplotlib: only when plotting

        return figures_denied_area(data)

    def _repr_fields(self) -> dict:
        fields = {"trials": self.n_trials, "runs": len(self.runs)}
        fields.update({run.label: run.success_rate for run in self.runs})
        if self.partial:
            fields["partial"] = True
        return fields

    # ------------------------------------------------------------------ views
    @property
    def n_trials(self) -> int:
        """Trials simulated over every run."""
        return sum(len(r.mc.records) for r in self.runs)

    @property
    def primary(self) -> DeniedRun | None:
        """The first run (the configured controller under the first sampler)."""
        return self.runs[0] if self.runs else None

    @property
    def records(self) -> list:
        """The :class:`TrialRecord` list of the primary run."""
        return list(self.runs[0].mc.records) if self.runs else []


# ============================================================================ result.json pieces
def controller_label(spec: Mapping) -> str:
    """The label of a controller spec: ``robust_mpc (planned)``, ``nominal (Ns=19)``, ``robust_plan``."""
    t = spec["type"]
    if t == "robust_mpc":
        return f"robust_mpc ({spec['switch_rule']})"
    if spec.get("Ns") is not None:
        return f"{t} (Ns={spec['Ns']})"
    return t



def nominal_plan_dict(plan: NominalPlan) -> dict:
    """The ``plan`` entry of a nominal run: the (EP5) plan with its certificate."""
    return {"Ns": int(plan.Ns), "N": int(plan.N), "switching_state": plan.r_Ns.tolist(),
            "terminal_state": plan.r_N.tolist(), "cost": float(plan.value), "outer_cost": float(plan.outer_cost),
            "inner_cost": float(plan.inner_cost), "states": plan.x.tolist(), "controls": plan.u.tolist(),
            "certificate": {"strong_duality": bool(plan.p4.strong_duality), "gap": float(plan.p4.gap),
                            "method": plan.p4.method, "branch": plan.p4.branch, "path": plan.path,
                            "verification": plan.p4.verification}}


def step_plan_dict(pl: Any) -> dict:
    """One :class:`twostage.denied.controllers.StepPlan` as JSON-able lists."""
    arr = lambda a: None if a is None else a.tolist()  # noqa: E731
    return {"j": int(pl.j), "x": pl.x.tolist(), "Ns_star": None if pl.Ns_star is None else int(pl.Ns_star),
            "cost": None if pl.cost is None else float(pl.cost), "switching_state": arr(pl.r_Ns),
            "r_s": arr(pl.r_s), "inner_initial_state": arr(pl.r0i), "terminal_state": arr(pl.r_N),
            "x_outer": arr(pl.x_outer), "x_inner": arr(pl.x_inner), "psss": arr(pl.psss), "psts": arr(pl.psts),
            "values": {str(k): float(v) for k, v in sorted(pl.values.items())}}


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
    return re.sub(r"\s*\(margin [^)]*\)", "", re.sub(r"(Ns\*?)=\d+", r"\1", reason)).strip()


def _trial_dict(rec: TrialRecord) -> dict:
    return {
        "index": int(rec.index), "success": bool(rec.success), "near_boundary": bool(rec.near_boundary),
        "proper_switch": bool(rec.proper_switch),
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
    spec = dict(run.spec)
    backends = sorted({r.solver_backend for r in run.mc.records if r.solver_backend})
    if backends:                    # what answered the sub-problems (c / numpy: the fast path; ipopt)
        spec["backend"] = backends[0] if len(backends) == 1 else "+".join(backends)
    d = {"controller": spec, "sampler": run.sampler, "sampler_detail": run.sampler_detail,
         "seed": int(run.mc.seed), "summary": summary, "timing": timing, "partial": bool(run.mc.partial),
         "trials": [_trial_dict(r) for r in run.mc.records]}
    if run.plan is not None:
        d["plan"] = run.plan
    return d


def _pct(x: Any) -> str:
    return "  n/a" if x is None else f"{100 * float(x):5.1f} %"


def _num(x: Any, fmt: str = ".4g") -> str:
    return "n/a" if x is None else format(float(x), fmt)


def summarize_denied_area(data: Mapping, out: TextIO) -> None:
    """Write the human summary of a denied-area ``result.json`` dict (what ``twostage solve`` prints).

    Parameters
    ----------
    data : mapping
        :meth:`DeniedAreaResult.to_dict` (or a parsed ``result.json``).
    out : text stream
        Where to write.
    """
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
        died = any(n.startswith("a worker process died") for n in data.get("notes", []))
        w(f"PARTIAL RESULT ({'a worker process died' if died else 'interrupted'}): only the trials finished "
          "before it\n\n")
    w("Denied area (thesis Chapter 5): robust target reaching under perturbations\n")
    concentric = pd.get("d1") is not None
    radii = (f"d1 = {pd['d1']:g}, d2 = {pd['d2']:g}" if concentric else
             f"area radius {pd['area']['radius']:g}, target radius {pd['target']['radius']:g}")
    used = ", ".join(f"x{i}" for i in pd.get("position", range(pd["p"])))
    w(f"  n = {pd['n']}, p = {pd['p']} (y = ({used})), Ts = {pd['Ts']:g}, {radii}, "
      f"Ns_max = {pd['Ns_max']}, inner_steps = {pd['inner_steps']}, x0 = {_fmt_vec(pd['x0'], 3)}\n")
    if pd.get("x_ref") is not None:
        w(f"  outer-stage state cost measured from x_ref = {_fmt_vec(pd['x_ref'], 3)}\n")
    if not concentric or list(pd.get("position", range(pd["p"]))) != list(range(pd["p"])):
        a, t = pd["area"], pd["target"]
        w(f"  positions y = x{list(pd['position'])}; denied area (y - c)^T S (y - c) <= r^2 with c = "
          f"{_fmt_vec(a['center'], 3)}, r = {a['radius']:g}; target c = {_fmt_vec(t['center'], 3)}, "
          f"r = {t['radius']:g}\n")
    nv = len(W["vertices"]) if W.get("vertices") is not None else W.get("num_vertices")
    # the norms of the outcome definitions (twostage.definitions): the shorthand's, or the ellipsoids' own
    dist, term = ("|x_s,p|", "|x_N,p|") if concentric else ("|y_s - c|_S", "|y_N - c_t|_S_t")
    w(f"  W: {wdesc}, {nv} vertices\n")
    w(f"  Monte Carlo: {sim['trials']} trials per run, seed {sim['seed']}, {sim['workers']} worker(s), "
      f"proper switch: d1 <= {dist} <= d1 + {sim['switch_margin']:g}\n")
    for run in data["runs"]:
        s, tm = run["summary"], run["timing"]
        w(f"\n{run['controller']['label']} / {run['sampler_detail']}: {s['trials']} trials, {tm['wall_s']:.1f} s\n")
        w(f"  success (outside + target) {_pct(s['success_rate'])}   near boundary + target "
          f"{_pct(s['near_boundary_rate'])}\n")
        w(f"  switched outside {_pct(s['outside_rate'])}   proper switch {_pct(s['proper_switch_rate'])}   "
          f"target {_pct(s['target_rate'])}\n")
        hist = ", ".join(f"{k}: {v}" for k, v in s["switch_step"].items())
        w(f"  switching step    {hist}\n")
        sd, tn, c = s["switch_distance"], s["terminal_norm"], s["cost"]
        w(f"  switch distance   {dist} - d1: median {_num(sd['median'], '.3f')}, min {_num(sd['min'], '.3f')}, "
          f"max {_num(sd['max'], '.3f')}; terminal {term}: max {_num(tn['max'], '.3f')} "
          f"({'d2' if concentric else 'target radius'} = {pd['target']['radius'] if pd.get('area') else pd['d2']:g})\n")
        w(f"  cost              median {_num(c['median'], '.2f')} (min {_num(c['min'], '.2f')}, "
          f"max {_num(c['max'], '.2f')})\n")
        w(f"  step time         median {_num(tm['step_ms_median'], '.2f')} ms, max {_num(tm['step_ms_max'], '.2f')} ms"
          f" (outer-stage control calls)\n")
        outc = ", ".join(f"{k} {v}" for k, v in s.get("solve_outcomes", {}).items())
        w(f"  false infeasible  {s['false_infeasible']} detected (and corrected)"
          + (f"; sub-problem outcomes: {outc}" if outc else "") + "\n")
        backend = run["controller"].get("backend")
        if backend is not None and run["controller"].get("solver") == "fast":
            total = sum(s.get("solve_outcomes", {}).values())
            fb = int(s.get("fallbacks", 0))
            w(f"  fast path         backend {backend}; {fb} of {total} sub-problems fell back to IPOPT "
              f"({_pct(fb / total if total else 0.0).strip()})\n")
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
    w(f"  {'controller':<30} {'sampler':<8} {'success':>8} {'near+tgt':>8} {'target':>8} {'cost med':>9} "
      f"{'ms med':>7} {'ms max':>7}\n")
    for run in data["runs"]:
        s, tm = run["summary"], run["timing"]
        w(f"  {run['controller']['label']:<30} {run['sampler']:<8} {_pct(s['success_rate']):>8} "
          f"{_pct(s['near_boundary_rate']):>8} {_pct(s['target_rate']):>8} {_num(s['cost']['median'], '.1f'):>9} "
          f"{_num(tm['step_ms_median'], '.1f'):>7} {_num(tm['step_ms_max'], '.1f'):>7}\n")
    rc = data["recheck"]
    w(f"\nRecheck of the recorded data ({rc['trials_checked']} trials): max |x_k+1 - A^D x_k - B^D u_k - w_k| = "
      f"{rc['max_dynamics_residual']:.2e} (tolerance {rc['tolerance']:g}), every w_k in W: {_yes(rc['all_w_in_W'])}\n")
    if not (rc["dynamics_ok"] and rc["all_w_in_W"]):
        w("WARNING: the recorded trials do not satisfy (5.6) with w_k in W\n")
    for note in data.get("notes", []):
        w(f"NOTE: {note}\n")
    w(f"\nWall time {data['wall_s']:.1f} s\n")



def _fmt_vec(values: Sequence[float], digits: int = 4) -> str:
    return "[" + ", ".join(f"{float(v):.{digits}f}" for v in values) + "]"


def _yes(flag: Any) -> str:
    return "yes" if flag else "NO"
