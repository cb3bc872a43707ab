"""The result of the time-costly problem and the records it holds: (EP2) at one terminal time, the
bisection steps, the simulated trajectory; the human summary of its ``result.json``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence, TextIO

import numpy as np

from twostage.qc2qp import P4Result
from twostage.results import Result
from twostage.timecostly.problem import TimeCostlyProblem

__all__ = ["EP2Solution", "BisectionStep", "Trajectory", "TimeCostlyResult", "summarize_time_costly"]


# ----------------------------------------------------------------------------- records
@dataclass
class EP2Solution:
    """Solution of (EP2) for one terminal time (absolute ``tf``).

    ``cost`` is J*(tf) of (4.42) including the constant ``|x0|^2_Xi1``; ``objective`` adds
    ``phi(tf - t0)``; ``dcost`` is (4.43) and ``dobjective`` adds ``dphi``.

    Attributes
    ----------
    tf : the absolute terminal time.
    r0, rf : (n,) the switching state ``r*(t0)`` and the terminal state ``r*(tf)``.
    cost_outer, cost_inner, cost_time : the three terms of the objective of (P).
    dcost, dtime : ``dJ*/dtf`` (4.43) and ``dphi(tf - t0)``.
    lambda2 : the multiplier of the target constraint (4.44).
    p4 : the :class:`~twostage.qc2qp.P4Result` of (P4) (or of the general QC2QP) with its certificate.
    path : which formulation answered: ``"p4"`` (:func:`~twostage.qc2qp.solve_p4`, areas centred at the
        origin), ``"qc2qp"`` (the general QC2QP, :func:`~twostage.qc2qp.solve_qc2qp_boundary`) or
        ``"fallback"`` (the general QC2QP answered by the IPOPT multi-start); ``"reduced"`` (the reduced form
        over the positions of :meth:`~twostage.timecostly.TimeCostlySolver.reduced_data`, chosen when ``Xi3`` is
        ill-conditioned) or ``"reduced_fallback"`` (that form answered by IPOPT).
    nu : (n,) ``Delta^-1 (Phi r0 - rf)``, the inner stage's costate at ``tf`` up to sign (4.44).
    grad_outer : (n,) the gradient of the outer cost in ``r0`` (``2 Xi3 r0 + 2 Xi2^T x0``).
    """

    tf: float
    r0: np.ndarray
    rf: np.ndarray
    cost_outer: float
    cost_inner: float
    cost_time: float
    dcost: float
    dtime: float
    lambda2: float
    p4: P4Result
    path: str = "p4"
    nu: np.ndarray | None = None
    grad_outer: np.ndarray | None = None

    @property
    def cost(self) -> float:
        """``J*(tf)`` of (4.42): outer plus inner cost."""
        return self.cost_outer + self.cost_inner

    @property
    def objective(self) -> float:
        """``J*(tf) + phi(tf - t0)``, the objective of (P3)."""
        return self.cost + self.cost_time

    @property
    def dobjective(self) -> float:
        """The derivative of :attr:`objective` in ``tf`` (4.45)."""
        return self.dcost + self.dtime


@dataclass
class BisectionStep:
    """One iteration of the bisection of Section 4.3.3 (Fig. 4.3)."""

    tf: float
    cost: float
    derivative: float
    interval: tuple[float, float]


@dataclass
class Trajectory:
    """Simulated optimal trajectory: ``t`` (k,), ``x`` (k, n), ``u`` (k, m) and the recomputed costs.

    Attributes
    ----------
    t, x, u : the time grid (outer stage then inner stage), the states and the controls on it.
    cost_outer, cost_inner : the stage costs integrated along the simulation.
    switch_error, terminal_error : ``max |x(t0) - r*(t0)|`` and ``max |x(tf) - r*(tf)|`` (CVODES); relative to
        the state scale ``max(|x0|, |r0|, |rf|)`` (max norms) with the exponential propagation.
    method : ``"cvodes"`` (:func:`~twostage.timecostly.simulation.simulate`) or ``"expm"`` (the exact
        matrix-exponential propagation of :func:`~twostage.timecostly.simulation.propagate`, used when the
        cost-to-go matrices of the CVODES route are beyond double precision or the integrator fails).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    cost_outer: float
    cost_inner: float
    switch_error: float
    terminal_error: float
    method: str = "cvodes"


# ----------------------------------------------------------------------------- result
@dataclass(repr=False)
class TimeCostlyResult(Result):
    """Solution of (P) (:func:`~twostage.timecostly.solve_time_costly`), a :class:`twostage.results.Result`.

    Costs follow (P): ``cost_total = outer + inner + phi(tf - t0)`` with the constant ``|x0|^2_Xi1``
    included in ``outer``.  ``summary()``, ``to_dict()`` (the ``result.json`` of ``twostage solve``),
    ``plot()``, ``save()`` come from :class:`~twostage.results.Result`.

    Attributes
    ----------
    problem : the :class:`~twostage.timecostly.TimeCostlyProblem`.
    solution : the :class:`EP2Solution` at the reported ``tf``.
    bisection : the iterations of the bisection of Section 4.3.3 (:class:`BisectionStep`).
    bisection_tf, right_endpoint : the bisection's answer and its right endpoint ``t_r``.
    candidates : the best local minima among the evaluated terminal times (at most 24).
    scan_tf, scan_cost, scan_derivative : the scan grid and ``J* + phi``, its derivative there.
    trajectory : the simulated optimal trajectory (:class:`Trajectory`).
    tf_at_bound : (property) the optimum is at the search bound ``t0 + T``: ``T`` limits the answer.
    scan_certified : per scan point, whether (EP2) was certified.
    failed_scan_points : ``{"tf", "error"}`` of the scan points whose (EP2) solve failed.
    tf_certificate : the branch and bound over ``tf`` (:class:`~twostage.timecostly.tf_bound.TfCertificate`
        as a dict): ``lower_bound``, ``upper_bound``, ``proven``, ``intervals``, ``evaluations``, ...
    timing : seconds per phase and the number of (EP2) solves.
    t0_search : None for a fixed switching time; for a free one (:func:`~twostage.timecostly.free_t0.solve_free_t0`)
        the search over ``t0``: ``t0_range``, ``t0``, ``proven`` (False: no bound over ``t0``), ``reason``,
        ``grid`` (the best ``tf`` and cost per scanned ``t0``), ``map`` (the objective on the ``(t0, tau)``
        grid), ``refined``, ``evaluations``; the rest of the result is the fixed-``t0`` solve at ``t0*``.
    """

    kind = "time_costly"

    problem: TimeCostlyProblem
    solution: EP2Solution
    bisection: list[BisectionStep]
    bisection_tf: float
    right_endpoint: float
    candidates: list[float]
    scan_tf: np.ndarray
    scan_cost: np.ndarray
    scan_derivative: np.ndarray
    trajectory: Trajectory
    scan_certified: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    failed_scan_points: list = field(default_factory=list)
    timing: dict = field(default_factory=dict)
    tf_certificate: dict | None = None
    t0_search: dict | None = None

    @property
    def tf(self) -> float:
        """The reported (absolute) terminal time."""
        return self.solution.tf

    @property
    def cost_total(self) -> float:
        """The objective of (P) at :attr:`tf`."""
        return self.solution.objective

    @property
    def strong_duality(self) -> bool:
        """Whether (EP2) at :attr:`tf` is certified globally optimal."""
        return bool(self.solution.p4.strong_duality)

    #: Relative distance of ``tf`` to ``t0 + T`` (in units of ``T``) below which the optimum is at the bound.
    BOUND_TOL = 1e-9

    @property
    def tf_at_bound(self) -> bool:
        """Whether the reported ``tf`` is the search bound ``t0 + T`` (then ``T`` limits the answer)."""
        pr = self.problem
        return bool(abs(self.tf - (pr.t0 + pr.T)) <= self.BOUND_TOL * pr.T)

    @property
    def bisection_cost(self) -> float:
        """The objective at the bisection's answer."""
        return self.bisection[-1].cost

    def certificate(self) -> dict:
        """The certificate of (EP2) at :attr:`tf`: ``method``, ``strong_duality``, ``gap``, ``branch``,
        ``path`` (:attr:`EP2Solution.path`), ``details`` (the :class:`~twostage.qc2qp.P4Result` as a dict)."""
        p4 = self.solution.p4
        return {"method": p4.method, "strong_duality": bool(p4.strong_duality), "gap": float(p4.gap),
                "branch": p4.branch, "path": self.solution.path, "details": p4.to_dict()}

    #: Tolerance of the simulation checks (switching/terminal state error, relative cost error).
    CHECK_TOL = 1e-5

    def checks(self) -> dict:
        """The simulated trajectory against the closed form; ``ok`` is False when any error exceeds
        :attr:`CHECK_TOL` or is not finite (e.g. a NaN from the integrator)."""
        s, tr = self.solution, self.trajectory
        cost_sim = tr.cost_outer + tr.cost_inner + s.cost_time
        out = {"switch_error": tr.switch_error, "terminal_error": tr.terminal_error, "cost_simulated": cost_sim,
               "cost_rel_error": abs(cost_sim - s.objective) / abs(s.objective)}
        out["ok"] = bool(all(float(out[k]) <= self.CHECK_TOL for k in ("switch_error", "terminal_error",
                                                                       "cost_rel_error")))
        out["tolerance"] = self.CHECK_TOL
        if tr.method != "cvodes":  # which check was used (absent: the CVODES simulation)
            out["simulation"] = tr.method
        geo = self.geometry_checks()
        out["geometry"] = geo
        out["ok"] = bool(out["ok"] and geo["ok"])
        return out

    #: Relative tolerance of the geometry checks (in units of the area's and the target's radius).
    GEOMETRY_TOL = 1e-6

    def geometry_checks(self) -> dict:
        """The answer rechecked in the problem's own coordinates (whatever frame or scaling (EP2) was solved
        in): the switching position on the area's boundary, ``| |C r0 - c1|_S1 - r1 | / r1``, and the terminal
        position in the target, ``max(0, |C rf - c2|_S2 - r2) / r2``; ``ok`` when both are at most
        :attr:`GEOMETRY_TOL`."""
        pr, s = self.problem, self.solution
        with np.errstate(all="ignore"):
            a = math.sqrt(max(float(pr.area.value(pr.positions(s.r0))), 0.0))
            t = math.sqrt(max(float(pr.target.value(pr.positions(s.rf))), 0.0))
        on = abs(a - pr.area.radius) / pr.area.radius
        inside = max(0.0, t - pr.target.radius) / pr.target.radius
        ok = bool(on <= self.GEOMETRY_TOL and inside <= self.GEOMETRY_TOL)
        return {"switch_on_area_boundary": on, "terminal_outside_target": inside, "tolerance": self.GEOMETRY_TOL,
                "ok": ok}

    # -- the Result hooks
    def _export(self) -> dict:
        """The ``result.json`` content of ``twostage solve`` (besides the provenance)."""
        s, tr, pr = self.solution, self.trajectory, self.problem
        return {
            "problem": "time_costly",
            "tf": s.tf,
            "tf_at_bound": self.tf_at_bound,
            "t0": pr.t0,
            "switching_state": s.r0.tolist(),
            "terminal_state": s.rf.tolist(),
            "cost_total": s.objective,
            "cost_terms": {"outer": s.cost_outer, "inner": s.cost_inner, "time": s.cost_time},
            "derivative": {"dJ": s.dcost, "dphi": s.dtime, "lambda2": s.lambda2},
            "certificate": self.certificate(),
            "bisection": [{"tf": b.tf, "cost": b.cost, "derivative": b.derivative, "interval": list(b.interval)}
                          for b in self.bisection],
            "bisection_result": {"tf": self.bisection_tf, "cost": self.bisection_cost,
                                 "right_endpoint": self.right_endpoint},
            "scan_certificates": {
                "points": int(len(self.scan_tf)),
                "certified": int(np.sum(self.scan_certified)),
                "uncertified_tf": [float(t) for t, c in zip(self.scan_tf, self.scan_certified) if not c],
                "failed": list(self.failed_scan_points),
            },
            "global_search": {"candidates": list(self.candidates),
                              "scan": {"tf": self.scan_tf.tolist(), "cost": self.scan_cost.tolist(),
                                       "derivative": self.scan_derivative.tolist()}},
            "tf_certificate": None if self.tf_certificate is None else dict(self.tf_certificate),
            "checks": self.checks(),
            "trajectory": {"t": tr.t.tolist(), "x": tr.x.tolist(), "u": tr.u.tolist()},
            "timing": dict(self.timing),
            "problem_data": pr.to_dict(),
            **(self._t0_export() if self.t0_search is not None else {}),
        }

    def _t0_export(self) -> dict:
        """A free switching time: ``t0_range`` and ``t0_scan`` (the best cost per scanned ``t0``) and the search."""
        ts = self.t0_search
        g = ts["grid"]
        return {"t0_range": list(ts["t0_range"]),
                "t0_scan": {"t0": list(g["t0"]), "cost": list(g["cost"]), "tf": list(g["tf"])},
                "t0_search": {k: ts[k] for k in ("proven", "reason", "at_bound", "refined", "evaluations",
                                                  "inner_factors_shared", "map")}}

    def _summarize(self, data: Mapping, out: TextIO) -> None:
        summarize_time_costly(data, out)

    def _figures(self, data: Mapping) -> dict:
        from twostage.plotting.timecostly import figures_time_costly  # matplotlib: loaded on demand

        return figures_time_costly(data)

    def _repr_fields(self) -> dict:
        return {"tf": self.tf, "cost_total": self.cost_total, "strong_duality": self.strong_duality}


# ----------------------------------------------------------------------------- summary
def _fmt_vec(values: Sequence[float], digits: int = 4) -> str:
    return "[" + ", ".join(f"{float(v):.{digits}f}" for v in values) + "]"


def _fmt_rows(rows: Sequence[Sequence[float]]) -> str:
    return "[" + ", ".join(_fmt_vec(r, 3) for r in rows) + "]"


def _yes(flag: Any) -> str:
    return "yes" if flag else "NO"


def summarize_time_costly(data: Mapping, out: TextIO) -> None:
    """Write the human summary of a time-costly ``result.json`` dict (what ``twostage solve`` prints).

    Parameters
    ----------
    data : mapping, :meth:`TimeCostlyResult.to_dict` (or a ``result.json`` read back).
    out : text stream.
    """
    pd = data.get("problem_data", {})
    t0, tf = float(data["t0"]), float(data["tf"])
    n = len(data["switching_state"])
    T = pd.get("T")
    w = out.write
    w("Time-costly problem (thesis Chapter 4)\n")
    pos = pd.get("position")
    p = len(pos) if pos else n // 2
    if T is not None:
        used = pos if pos else range(p)          # the position coordinates y = C x, by state index
        which = f" y = ({', '.join(f'x{i}' for i in used)})"
        free = (f" (free in [{data['t0_range'][0]:g}, {data['t0_range'][1]:g}])" if data.get("t0_range") else "")
        w(f"  n = {n} states, p = {p} position coordinates{which}, switching time t0 = {t0:g}{free}, "
          f"tf in ({t0:g}, {t0 + float(T):g}]\n")
    if pd.get("x_ref") is not None:
        form = {"translation": " (A x_ref = 0: solved in the deviation x - x_ref)",
                "affine": " (A x_ref != 0: solved as an affine LQ about the cheapest steady state)"}
        w(f"  outer-stage state cost measured from x_ref = {_fmt_vec(pd['x_ref'])}"
          f"{form.get(pd.get('x_ref_form'), '')}\n")
    if pd.get("D_p") is None and pd.get("area") and pd.get("target"):
        for label, e in (("time-costly area", pd["area"]), ("target", pd["target"])):
            w(f"  {label:17s} center {_fmt_vec(e['center'])}, radius {float(e['radius']):g}, "
              f"shape {_fmt_rows(e['shape'])}\n")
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
    if str(cert.get("path", "p4")).startswith("reduced"):
        w("  (EP2) solved in its reduced form over the positions (2p unknowns; the outer-stage matrix Xi3 is "
          "ill-conditioned)" + (" (IPOPT multi-start)" if cert["path"] == "reduced_fallback" else "") + "\n")
    elif cert.get("path", "p4") != "p4":
        w(f"  (EP2) posed as a general QC2QP (areas not centred at the origin): path {cert['path']}"
          + (" (IPOPT multi-start)" if cert["path"] == "fallback" else "") + "\n")
    _summarize_search(data, w)
    if data.get("t0_range"):
        _summarize_t0(data, w)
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
    cands = ", ".join(f"{t:.6f}" for t in gs["candidates"][:6])
    more = f" (best 6 of {len(gs['candidates'])})" if len(gs["candidates"]) > 6 else ""
    w(f"  global search           {len(gs['scan']['tf'])} points evaluated, local minima at tf = {cands}{more}\n")
    tc = data.get("tf_certificate")
    if tc:
        def num(x: Any) -> str:  # -inf/nan are written as null in result.json
            return "-inf" if x is None else f"{float(x):.9g}"

        br = f"[{num(tc['lower_bound'])}, {num(tc['upper_bound'])}]"
        if tc.get("proven"):
            w(f"  global over t_f: proven to {_fmt_tol(float(tc['rtol']))} (bracket {br}, {tc['intervals']} intervals, "
              f"{tc['evaluations']} (EP2) solves)\n")
        else:
            w(f"  global over t_f: NOT proven ({tc.get('reason') or 'no bound'}); best found in {br} "
              f"({tc['evaluations']} (EP2) solves)\n")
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
    if data.get("tf_at_bound"):
        T0 = data.get("problem_data", {}).get("T")
        bound = f" = {float(data['t0']) + float(T0):g}" if T0 is not None else ""
        w(f"  NOTE: the optimum is at the search bound t0 + T{bound}: T limits the answer (the objective still "
          "decreases there; a larger T may give a lower cost)\n")
    dtf, dcost = float(bis["tf"]) - tf, float(bis["cost"]) - cost
    T = float(data.get("problem_data", {}).get("T", 1.0))
    if abs(dtf) > 1e-3 * T or dcost > 1e-6 * max(1.0, abs(cost)):
        w(f"  NOTE: the bisection result differs from the global one: bisection tf is {dtf:+.6f} away and "
          f"its cost is {dcost:+.6f} higher; the global minimiser is reported.\n")
    else:
        w(f"  the bisection result agrees with the global one (tf differs by {dtf:+.2e}, cost by {dcost:+.2e})\n")


def _summarize_t0(data: Mapping, w: Callable[[str], Any]) -> None:
    a, b = data["t0_range"]
    sc, ts = data["t0_scan"], data["t0_search"]
    w("\nSwitching-time search (t0 free)\n")
    w(f"  t0 in [{a:g}, {b:g}]: {len(sc['t0'])} grid points + {len(ts['refined'])} refinements "
      f"({ts['evaluations']} (EP2) solves)\n")
    w(f"  optimum                t0* = {float(data['t0']):.6f}, tf* = {float(data['tf']):.6f}, "
      f"cost {float(data['cost_total']):.6f}\n")
    if ts.get("at_bound"):
        w(f"  NOTE: t0* is at an end of [{a:g}, {b:g}]: the range limits the answer\n")
    w(f"  global over (t0, tf): {'proven' if ts.get('proven') else 'not proven'} ({ts.get('reason', '')})\n")


def _summarize_checks(data: Mapping, w: Callable[[str], Any]) -> None:
    ch = data["checks"]
    if ch.get("simulation") == "expm":
        w("\nSimulation checks (exact matrix-exponential propagation of the optimal controls: the CVODES route's "
          "fixed-end cost-to-go is beyond double precision here, or (EP2) was solved in its reduced form)\n")
        w(f"  switching-state error {ch['switch_error']:.2e}, terminal-state error {ch['terminal_error']:.2e} "
          "(relative to the state scale)\n")
    else:
        w("\nSimulation checks (CasADi integration of the optimal controls)\n")
        w(f"  switching-state error {ch['switch_error']:.2e}, terminal-state error {ch['terminal_error']:.2e}\n")
    w(f"  simulated total cost {ch['cost_simulated']:.6f} (relative error {ch['cost_rel_error']:.2e})\n")
    geo = ch.get("geometry")
    if geo:
        w(f"  in the problem's coordinates: switching position on the area boundary to "
          f"{float(geo['switch_on_area_boundary']):.1e} of its radius, terminal position "
          + ("inside the target" if float(geo["terminal_outside_target"]) == 0 else
             f"outside the target by {float(geo['terminal_outside_target']):.1e} of its radius") + "\n")
        if not geo["ok"]:
            w(f"WARNING: the answer fails the geometry check in the problem's own coordinates (relative tolerance "
              f"{float(geo['tolerance']):g}): the (EP2) solution does not satisfy the area/target constraints there\n")
    bad = [k for k in ("switch_error", "terminal_error", "cost_rel_error") if not float(ch[k]) <= 1e-5]
    if bad:
        w(f"WARNING: simulation disagrees with the closed-form solution ({', '.join(bad)} > 1e-5)\n")


def _fmt_tol(x: float) -> str:
    """``1e-6`` rather than ``1e-06``."""
    m, e = f"{x:.0e}".split("e")
    return f"{m}e{int(e)}"


def _one_line(text: str) -> str:
    return " ".join(str(text).split())

