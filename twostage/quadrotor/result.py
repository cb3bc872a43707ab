"""Result of the Section 6.4.7 experiment: :class:`QuadrotorDeniedAreaResult` and its summary text."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, TextIO

import numpy as np

from twostage.jsonio import to_jsonable
from twostage.quadrotor.problem import QuadrotorDeniedAreaProblem
from twostage.quadrotor.settings import PROBLEM
from twostage.results import Result

__all__ = ["QuadrotorDeniedAreaResult", "summarize_quadrotor_denied_area", "plot_quadrotor_denied_area"]


def _stats(a, scale: float = 1.0) -> dict:
    a = np.asarray(a, dtype=float) * scale
    if a.size == 0:
        return {"median": None, "mean": None, "min": None, "max": None}
    return {"median": float(np.median(a)), "mean": float(a.mean()), "min": float(a.min()), "max": float(a.max())}


@dataclass(repr=False)
class QuadrotorDeniedAreaResult(Result):
    """The Monte Carlo flights of the Section 6.4.7 experiment (``problem: quadrotor_denied_area``).

    ``to_dict()`` is ``result.json``: ``problem``, ``summary`` (:attr:`statistics`), ``timing``
    (:attr:`timing`), ``problem_data`` (:meth:`QuadrotorDeniedAreaProblem.to_dict`), ``settings``
    (:meth:`ExperimentSettings.to_dict`), ``seed``, ``wall_s``, ``trials`` (one
    :meth:`TrialRecord.to_dict` per flight, by index) and, for a Ctrl-C'd run, ``partial: true``.
    ``summary()`` is what ``twostage solve`` prints, ``plot()`` the figures 6.11-6.12.

    Attributes
    ----------
    problem : QuadrotorDeniedAreaProblem
    records : list of TrialRecord
        The flights, ordered by trial index.
    seed, workers : int
        The Monte Carlo seed and the worker processes used.
    wall_time : float
        Seconds for the flights.
    p9_raw : dict or None
        Timing of the generated (P9) C code alone (:func:`~twostage.quadrotor.p9_timing.time_solves`).
    partial : bool
        True when the run stopped early: ``records`` holds exactly the finished flights.
    partial_reason : str
        Why it stopped early (``"interrupted by the user"`` or ``"a worker process died"``); in
        ``result.json`` when ``partial``.
    """

    kind = PROBLEM

    problem: QuadrotorDeniedAreaProblem
    records: list
    seed: int
    workers: int
    wall_time: float
    p9_raw: dict | None = None
    partial: bool = False
    partial_reason: str = "interrupted by the user"

    @property
    def statistics(self) -> dict:
        """The ``summary`` of ``result.json``: counts and rates of the outcomes, distance statistics."""
        R = self.records
        n = len(R)
        rate = lambda key: float(np.mean([getattr(r, key) for r in R])) if n else None   # noqa: E731
        terr = [r.terminal_error for r in R if r.terminal_error is not None]
        return to_jsonable({
            "trials": n, "target_rate": rate("success"), "switch_outside_rate": rate("switch_outside"),
            "success_rate": float(np.mean([r.success and r.switch_outside for r in R])) if n else None,
            "targets_reached": int(sum(r.success for r in R)),
            "switched_outside": int(sum(r.switch_outside for r in R)),
            "inside_psts_rate": rate("inside_psts"),
            "entered_denied_early": int(sum(r.entered_denied_early for r in R)),
            "planner_certified": int(sum(r.p4_certified for r in R)),
            "p9_optimal": int(sum(r.p9_status == "optimal" for r in R)),
            "terminal_distance": _stats([r.terminal_distance for r in R]),
            "terminal_error": _stats(terr),
            "switch_radius": _stats([r.switch_radius for r in R]),
            "switch_tracking_error": _stats([r.switch_tracking_error for r in R]),
            "failed_trials": [r.index for r in R if not (r.success and r.switch_outside)],
        })

    @property
    def timing(self) -> dict:
        """The ``timing`` of ``result.json``: planner and (P9) solve times, build and wall times."""
        R = self.records
        pl = np.array([r.planner_ms for r in R])
        p9 = np.array([r.p9_us for r in R])
        backends = sorted({r.p9_backend for r in R})
        raw = self.p9_raw or {}
        return to_jsonable({
            "planner_ms_median": float(np.median(pl)) if R else None,
            "planner_ms_max": float(pl.max()) if R else None, "planner_ms_mean": float(pl.mean()) if R else None,
            "p9_us_median": float(np.median(p9)) if R else None, "p9_us_max": float(p9.max()) if R else None,
            "p9_us_mean": float(p9.mean()) if R else None,
            "p9_us_p99": float(np.percentile(p9, 99)) if R else None,
            "p9_backend": backends[0] if len(backends) == 1 else ",".join(backends),
            "p9_call": ",".join(sorted({r.p9_call for r in R})) if R else None,
            "p9_plugin": self.problem.settings.plugin,
            "p9_raw_us_median": raw.get("median_us"), "p9_raw_us_max": raw.get("max_us"),
            "p9_raw_us_p99": raw.get("p99_us"), "p9_raw_solves": raw.get("n"),
            "flight_s_median": float(np.median([r.flight_s for r in R])) if R else None,
            "build_s": self.problem.build_seconds, "identification_s": self.problem.identification["seconds"],
            "wall_s": self.wall_time, "workers": self.workers,
        })

    # -- Result hooks
    def _export(self) -> dict:
        data = {
            "problem": PROBLEM, "summary": self.statistics, "timing": self.timing,
            "problem_data": self.problem.to_dict(), "settings": self.problem.settings.to_dict(),
            "seed": self.seed, "wall_s": self.wall_time,
            "trials": [r.to_dict() for r in self.records],
        }
        if self.partial:
            data["partial"] = True
            data["partial_reason"] = self.partial_reason
        return data

    def _summarize(self, data: Mapping, out: TextIO) -> None:
        summarize_quadrotor_denied_area(data, out)

    def _figures(self, data: Mapping) -> dict:
        from twostage.plotting.quadrotor import figures_quadrotor_denied_area   # matplotlib: only when plotting

        return figures_quadrotor_denied_area(data)

    def _repr_fields(self) -> dict:
        s = self.statistics
        fields = {"flights": s["trials"], "targets_reached": s["targets_reached"],
                  "switched_outside": s["switched_outside"], "seed": self.seed}
        if self.partial:
            fields["partial"] = True
        return fields


# ============================================================================ summary
def _f(x: Any, fmt: str = ".3g") -> str:
    return "-" if x is None else format(float(x), fmt)


def _pct(x: Any) -> str:
    return "-" if x is None else f"{100.0 * float(x):.1f} %"


def summarize_quadrotor_denied_area(data: Mapping, out: TextIO) -> None:
    """Write the human summary of a ``result.json`` dict (what ``twostage solve`` prints).

    Parameters
    ----------
    data : mapping
        :meth:`QuadrotorDeniedAreaResult.to_dict` (or a parsed ``result.json``).
    out : text stream
        Where the summary is written.
    """
    w = out.write
    pd, s, tm = data["problem_data"], data["summary"], data["timing"]
    md = pd["model"]
    w("Quadrotor denied-area experiment (thesis Section 6.4.7, simulated Ar.Drone)\n")
    w(f"  Ts = {pd['Ts']:g} s, switch at {pd['switch_time']:g} s (Ns = {pd['Ns']}), terminal time "
      f"{pd['terminal_time']:g} s (N = {pd['N']}), hold {pd['hold_steps'] * pd['Ts']:g} s\n")
    w(f"  denied radius {pd['d1']:g} m (planned switching radius {pd['d1_plan']:g} m), target radius "
      f"{pd['d2']:g} m, altitude {pd['altitude']:g} m, yaw {pd['yaw']:g}\n")
    w("\nPlanner model and perturbation set\n")
    w(f"  model ({md['source']}): a_x = {md['a_x']:.4g}, b_x = {md['b_x']:.4g}, a_y = {md['a_y']:.4g}, "
      f"b_y = {md['b_y']:.4g}, input delay {md['delay_steps']} samples; (P9) on {pd['p9_states']} states "
      f"(delay {pd['delay_steps_p9']})\n")
    w(f"  W (6.34): {md['residuals']} residuals from {md['flights']} flights, |w| <= "
      f"{_fmtv(np.maximum(np.abs(md['residual_min']), np.abs(md['residual_max'])))} "
      f"(x, y, x', y'), {md['W_vertices']} vertices\n")
    w(f"  PSTS: {pd['psts_set']} pW_{pd['psts_horizon']}, half-widths {_fmtv(pd['psts_halfwidths'])} m; "
      f"(P9) margin {pd['p9_margin']:.3g} m\n")
    for z in pd["set_sizes"]:
        w(f"    {z['set']:<11s} {z['horizon']:3d} steps: half-widths {_fmtv(z['halfwidths'])} m, "
          f"area {z['area']:.3g} m^2\n")
    w(f"\nMonte Carlo: {s['trials']} flights (seed {data.get('seed')})\n")
    w(f"  target reached at {pd['terminal_time']:g} s   {s['targets_reached']}/{s['trials']}  "
      f"({_pct(s['target_rate'])})\n")
    w(f"  switched outside           {s['switched_outside']}/{s['trials']}  ({_pct(s['switch_outside_rate'])})\n")
    w(f"  both                       {_pct(s['success_rate'])}\n")
    w(f"  terminal inside the PSTS   {_pct(s['inside_psts_rate'])}\n")
    w(f"  entered denied area before the switch: {s['entered_denied_early']}; (EP5) certified: "
      f"{s['planner_certified']}/{s['trials']}; (P9) optimal: {s['p9_optimal']}/{s['trials']}\n")
    td, te, sr, se = s["terminal_distance"], s["terminal_error"], s["switch_radius"], s["switch_tracking_error"]
    w(f"  terminal distance to the centre  median {_f(td['median'])} m, max {_f(td['max'])} m\n")
    w(f"  terminal error |p_N - s_N|       median {_f(te['median'])} m, max {_f(te['max'])} m\n")
    w(f"  switching radius                 min {_f(sr['min'])} m, median {_f(sr['median'])} m, "
      f"max {_f(sr['max'])} m\n")
    w(f"  switching position - plan        median {_f(se['median'])} m, max {_f(se['max'])} m\n")
    if s["failed_trials"]:
        w(f"  failed trials: {s['failed_trials']}\n")
    if data.get("partial"):
        w(f"  partial result: {data.get('partial_reason', 'interrupted by the user')} after {s['trials']} "
          "finished flight(s)\n")
    w("\nSolve times\n")
    w(f"  planner (EP5, Algorithm 1)  median {_f(tm['planner_ms_median'])} ms, max {_f(tm['planner_ms_max'])} ms\n")
    w(f"  (P9) {tm['p9_backend']} ({tm['p9_plugin']})   median {_f(tm['p9_us_median'])} us, max "
      f"{_f(tm['p9_us_max'])} us per in-loop call ({tm.get('p9_call') or 'P9Problem.solve'})")
    if tm.get("p9_raw_us_median") is not None:
        w(f"; generated C alone median {_f(tm['p9_raw_us_median'])} us, max {_f(tm['p9_raw_us_max'])} us "
          f"({tm['p9_raw_solves']} solves)")
    w("\n")
    w(f"  build {_f(tm['build_s'])} s (identification {_f(tm['identification_s'])} s), flights "
      f"{_f(tm['wall_s'])} s with {tm['workers']} worker(s), median {_f(tm['flight_s_median'])} s per flight\n")


def _fmtv(v) -> str:
    return "(" + ", ".join(f"{float(x):.3g}" for x in v) + ")"


def plot_quadrotor_denied_area(data: Mapping, out_dir: str | Path) -> list[Path]:
    """Write the figures 6.11 (one flight), all flights, the terminal errors and 6.12 (attitude).

    Parameters
    ----------
    data : mapping
        :meth:`QuadrotorDeniedAreaResult.to_dict`.
    out_dir : path
        An existing directory.

    Returns
    -------
    list of Path
        The PNG files written.
    """
    from twostage.plotting.quadrotor import plot_quadrotor_denied_area as plot   # matplotlib: only when plotting

    return plot(data, out_dir)
