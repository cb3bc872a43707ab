"""Figures of Chapter 5 (matplotlib object API: :class:`~matplotlib.figure.Figure`, no pyplot, no windows).

Every function takes the ``result.json`` dict written by ``twostage solve`` for a ``denied_area``
configuration (problem data under ``problem_data``, Monte Carlo runs under ``runs``), or a result
whose ``to_dict()`` is that dict, and returns the figure; nothing is written or shown.  Positions are drawn in the ``x_1``-``x_2`` plane (for p = 3 the
projection; the areas are then the shadows of the ellipsoids and the polygons the projected hulls).

* :func:`figure_trial` - Fig. 5.5, one successful trial (outer steps as small circles, inner stage red);
* :func:`figure_plans` - Fig. 5.6, the planned trajectories at every step with the PSSS (blue) and
  PSTS (red) polygons, with an enlarged view;
* :func:`figure_ns_cost` - Fig. 5.7, ``N_s*`` and the (P-MPC) cost at every step;
* :func:`figure_all_trials` - Fig. 5.8, all trials of the primary controller (one panel per sampler);
* :func:`figure_nominal` - Fig. 5.1, the nominal controller (5.5): trajectories, (A) switching positions
  near the denied boundary, (B) terminal positions near the target, inside/outside coloured;
* :func:`figure_rule_comparison` - Definition 5.2 versus the ``planned`` safeguard on the same seeds
  (cf. Fig. 5.9: the plans of a trial that fails under Definition 5.2 and of the same trial under the
  safeguard);
* :func:`figures_denied_area` - all that apply, keyed by their PNG file name (:data:`FIGURES`);
* :func:`plot_denied_area` - writes them into a directory.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.patches import Polygon, Rectangle

from twostage.plotting._common import DPI, INNER_COLOR, OUTER_COLOR, result_dict, write_figures
from twostage.plotting.timecostly import ellipse_points, projected_shape
from twostage.sets.core import Polytope

__all__ = ["FIGURES", "figure_all_trials", "figure_nominal", "figure_ns_cost", "figure_plans",
           "figure_rule_comparison", "figure_trial", "figures_denied_area", "plot_denied_area"]

#: figure -> PNG file name (the keys of :func:`figures_denied_area`)
FIGURES = {
    "trial": "fig5_5_trial.png",
    "plans": "fig5_6_plans.png",
    "ns_cost": "fig5_7_ns_cost.png",
    "all_trials": "fig5_8_all_trials.png",
    "nominal": "fig5_1_nominal.png",
    "rules": "fig5_9_rule_comparison.png",
}
FAIL_COLOR = "black"
OK_SWITCH = "tab:green"


# ----------------------------------------------------------------------------- helpers
def _areas(data: Mapping) -> tuple[np.ndarray, float, float, int]:
    pd = data["problem_data"]
    D_p = np.asarray(pd["D_p"], dtype=float)
    return projected_shape(D_p), float(pd["d1"]), float(pd["d2"]), int(pd["p"])


def _dnorm(data: Mapping, xp: np.ndarray) -> np.ndarray:
    D_p = np.asarray(data["problem_data"]["D_p"], dtype=float)
    xp = np.atleast_2d(xp)
    return np.sqrt(np.einsum("ij,jk,ik->i", xp, D_p, xp))


def _draw_areas(ax, data: Mapping, *, labels: bool = True) -> None:
    shape, d1, d2, p = _areas(data)
    suffix = " (x-y shadow)" if p == 3 else ""
    e1, e2 = ellipse_points(shape, d1), ellipse_points(shape, d2)
    ax.fill(e1[:, 0], e1[:, 1], color=OUTER_COLOR, alpha=0.07, lw=0)
    ax.plot(e1[:, 0], e1[:, 1], "--", color=OUTER_COLOR, lw=1.6, label=f"denied area{suffix}" if labels else None)
    ax.fill(e2[:, 0], e2[:, 1], color=INNER_COLOR, alpha=0.08, lw=0)
    ax.plot(e2[:, 0], e2[:, 1], "-", color=INNER_COLOR, lw=1.6, label=f"target area{suffix}" if labels else None)


def _finish(ax, title: str | None = None, *, legend: bool = True, loc: str = "best") -> None:
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("$x_1$ (position)")
    ax.set_ylabel("$x_2$ (position)")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    if legend:
        ax.legend(loc=loc, fontsize=7, framealpha=0.9)


def _hull2(V: Any) -> np.ndarray | None:
    """CCW hull of the x-y projection of the vertex rows ``V`` (None if there are none)."""
    if V is None:
        return None
    V = np.asarray(V, dtype=float)
    if V.size == 0:
        return None
    return np.asarray(Polytope(V[:, :2]).vertices)


def _polygon(ax, V: Any, color: str, *, alpha: float = 0.06, label: str | None = None, lw: float = 0.8) -> None:
    """Filled (light) polygon with a visible edge: many overlapping ones stay readable."""
    H = _hull2(V)
    if H is None:
        return
    if len(H) < 3:
        ax.plot(H[:, 0], H[:, 1], "-", color=color, lw=lw, label=label)
        return
    ax.add_patch(Polygon(H, closed=True, facecolor=to_rgba(color, alpha), edgecolor=to_rgba(color, 0.85), lw=lw,
                         label=label))


def _run(data: Mapping, i: int) -> dict:
    return data["runs"][i]


def _trial_arrays(tr: Mapping) -> tuple[np.ndarray, int]:
    return np.asarray(tr["states"], dtype=float)[:, :2], int(tr["switch_step"])


def _draw_trial(ax, tr: Mapping, *, labels: bool = False, circles: bool = False, alpha: float = 1.0,
                lw: float = 1.2, fail_style: bool = True) -> None:
    xp, s = _trial_arrays(tr)
    ok = bool(tr["success"])
    oc, ic = (OUTER_COLOR, INNER_COLOR) if ok or not fail_style else ("0.35", "0.35")
    ax.plot(xp[: s + 1, 0], xp[: s + 1, 1], "-", color=oc, lw=lw, alpha=alpha,
            label="outer stage (5.59)" if labels else None)
    if circles:
        ax.plot(xp[:s, 0], xp[:s, 1], "o", color=oc, ms=4, mfc="none", mew=1.0,
                label="measured position at each outer step" if labels else None)
    ax.plot(xp[s:, 0], xp[s:, 1], "-", color=ic, lw=lw, alpha=alpha,
            label="inner stage (open loop)" if labels else None)


def _switch_marker(ax, xp_s: np.ndarray, *, label: str | None = "switching position", color: str = INNER_COLOR,
                   ms: float = 11) -> None:
    ax.plot(xp_s[0], xp_s[1], "*", color=color, ms=ms, mec="k", mew=0.5, label=label, zorder=5)


def _limits(points: np.ndarray, pad_frac: float = 0.15, min_span: float = 0.2, *,
            square: bool = False) -> tuple[tuple, tuple]:
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = np.maximum(hi - lo, min_span)
    if square:
        span = np.full(2, span.max())
    c = 0.5 * (lo + hi)
    half = 0.5 * span * (1 + 2 * pad_frac)
    return (c[0] - half[0], c[0] + half[0]), (c[1] - half[1], c[1] + half[1])


def _label(run: Mapping) -> str:
    return f"{run['controller']['label']} / {run['sampler']}"


def _rate_text(run: Mapping) -> str:
    s = run["summary"]
    n = s["trials"]
    return (f"{round(s['success_rate'] * n)}/{n} successful, {round(s['outside_rate'] * n)}/{n} switched outside, "
            f"{round(s['target_rate'] * n)}/{n} reached the target")


# ----------------------------------------------------------------------------- Fig. 5.5
def figure_trial(data: Mapping) -> Figure:
    """Fig. 5.5: the featured trial (the first successful one of the primary run).

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``denied_area`` solve (or a result with ``to_dict()``).

    Returns
    -------
    matplotlib.figure.Figure
        One axes: the two areas, the outer and inner stages of ``featured_trial`` (its ``states``), the markers.
    """
    data = result_dict(data)
    ft = data["featured_trial"]
    run = _run(data, ft["run"])
    tr = run["trials"][ft["index"]]
    xp, s = _trial_arrays(tr)
    fig = Figure(figsize=(7, 6.5), layout="constrained")
    ax = fig.add_subplot()
    _draw_areas(ax, data)
    _draw_trial(ax, tr, labels=True, circles=True, lw=1.4, fail_style=False)
    ax.plot(*xp[0], "o", color=OUTER_COLOR, ms=8, label="initial position")
    _switch_marker(ax, xp[s], label=f"switching position (step {s})")
    ax.plot(*xp[-1], "^", color=INNER_COLOR, ms=8, label=f"terminal position (step {tr['N']})")
    ok = "successful" if tr["success"] else "UNSUCCESSFUL"
    _finish(ax, f"Trajectory of a {ok} trial (cf. thesis Fig. 5.5)\n{_label(run)}, trial {ft['index']}, "
                f"cost {tr['cost']:.1f}")
    return fig


# ----------------------------------------------------------------------------- Fig. 5.6
def _draw_plans(ax, plans: Sequence[Mapping], xs: np.ndarray | None, *, labels: bool = True,
                highlight_last: bool = False) -> list[np.ndarray]:
    """Planned outer (blue) / inner (red) trajectories, PSSS / PSTS polygons; returns the polygon points.

    ``highlight_last``: draw the last plan (the one whose first control was applied before switching)
    in a heavy line."""
    pts = []
    first = True
    feasible = [pl for pl in plans if pl.get("Ns_star") is not None and pl.get("x_outer") is not None]
    if highlight_last and feasible:
        last = feasible[-1]
        xo = np.asarray(last["x_outer"], dtype=float)[:, :2]
        ax.plot(xo[:, 0], xo[:, 1], "-", color="navy", lw=2.2, zorder=3,
                label=f"last plan (step {last['j']}, Ns* = {last['Ns_star']})" if labels else None)
    for pl in plans:
        if pl.get("Ns_star") is None or pl.get("x_outer") is None:
            continue
        lab = labels and first
        xo = np.asarray(pl["x_outer"], dtype=float)[:, :2]
        xi = np.asarray(pl["x_inner"], dtype=float)[:, :2]
        ax.plot(xo[:, 0], xo[:, 1], "-", color=OUTER_COLOR, lw=0.8, alpha=0.7,
                label="planned outer trajectory (5.59)" if lab else None)
        ax.plot(xi[:, 0], xi[:, 1], "-", color=INNER_COLOR, lw=0.8, alpha=0.7,
                label="planned inner trajectory (5.26)" if lab else None)
        ax.plot(*np.asarray(pl["x"], dtype=float)[:2], "o", color=OUTER_COLOR, ms=4, mfc="white", mew=1.0,
                label="measured position at step j" if lab else None, zorder=4)
        fill = max(0.015, min(0.08, 0.4 / max(1, len(feasible))))
        _polygon(ax, pl["psss"], OUTER_COLOR, alpha=fill, label="PSSS $\\mathcal{X}^o_{N_s^*}$" if lab else None)
        _polygon(ax, pl["psts"], INNER_COLOR, alpha=fill, label="PSTS $\\mathcal{X}^i_N$" if lab else None)
        for key in ("psss", "psts"):
            H = _hull2(pl[key])
            if H is not None:
                pts.append(H)
        first = False
    if xs is not None:
        _switch_marker(ax, xs, label="switching position" if labels else None)
    return pts


def figure_plans(data: Mapping) -> Figure:
    """Fig. 5.6: the plans of every outer step of the featured trial, with an enlarged view.

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``denied_area`` solve (or a result with ``to_dict()``).

    Returns
    -------
    matplotlib.figure.Figure
        Two axes (whole view with a frame around the enlarged region, enlarged view).
    """
    data = result_dict(data)
    ft = data["featured_trial"]
    run = _run(data, ft["run"])
    tr = run["trials"][ft["index"]]
    xp, s = _trial_arrays(tr)
    fig = Figure(figsize=(13, 6.2), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    pts = []
    for ax in (ax1, ax2):
        _draw_areas(ax, data, labels=ax is ax1)
        ax.plot(xp[:, 0], xp[:, 1], ":", color="0.4", lw=0.8, label="realised trajectory" if ax is ax1 else None)
        pts = _draw_plans(ax, ft["plans"], xp[s], labels=ax is ax1)
    n_plans = sum(1 for pl in ft["plans"] if pl.get("Ns_star") is not None)
    _finish(ax1, f"Planned trajectories at all {n_plans} outer steps (cf. thesis Fig. 5.6)\n{_label(run)}, "
                 f"trial {ft['index']}", loc="upper left")
    if pts:
        allp = np.vstack(pts + [xp[s:s + 1]])
        xl, yl = _limits(allp, 0.08)
        ax2.set_xlim(*xl)
        ax2.set_ylim(*yl)
        ax1.add_patch(Rectangle((xl[0], yl[0]), xl[1] - xl[0], yl[1] - yl[0], fill=False, ls="--", lw=0.8,
                                color="0.3"))
    ax2.set_aspect("equal", adjustable="box")
    ax2.set_xlabel("$x_1$ (position)")
    ax2.set_ylabel("$x_2$ (position)")
    ax2.grid(True, alpha=0.3)
    ax2.set_title("Enlarged: PSSS (blue) outside the denied area, PSTS (red) inside the target", fontsize=10)
    return fig


# ----------------------------------------------------------------------------- Fig. 5.7
def figure_ns_cost(data: Mapping) -> Figure:
    """Fig. 5.7: ``N_s*`` and the optimal (P-MPC) cost at every step of the featured trial.

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``denied_area`` solve (or a result with ``to_dict()``).

    Returns
    -------
    matplotlib.figure.Figure
        Two axes sharing the step axis: ``N_s*`` and the steps to go (top), the (P-MPC) cost (bottom).
    """
    data = result_dict(data)
    ft = data["featured_trial"]
    run = _run(data, ft["run"])
    tr = run["trials"][ft["index"]]
    plans = [pl for pl in ft["plans"] if pl.get("Ns_star") is not None]
    j = np.array([pl["j"] for pl in plans])
    ns = np.array([pl["Ns_star"] for pl in plans], dtype=float)
    cost = np.array([pl["cost"] for pl in plans], dtype=float)
    s = int(tr["switch_step"])
    fig = Figure(figsize=(7, 6), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(j, ns, "o-", color=OUTER_COLOR, label="$N_s^*$ chosen at step $j$ (5.60)")
    ax1.plot(j, ns - j, "s--", color="0.5", ms=4, label="steps to go $N_s^* - j$")
    ax1.axvline(s, color=INNER_COLOR, ls=":", lw=1.2, label=f"switch at step {s}")
    ax1.set_ylabel("switching time")
    ax1.set_title(f"Optimal switching time and cost per step (cf. thesis Fig. 5.7)\n{_label(run)}, trial {ft['index']}",
                  fontsize=10)
    ax1.grid(True, alpha=0.3)
    ax1.legend(fontsize=8, loc="best")
    ax2.plot(j, cost, "o-", color=INNER_COLOR, label="$J_{MPC}(N_s^*)$ at step $j$")
    ax2.axvline(s, color=INNER_COLOR, ls=":", lw=1.2)
    ax2.set_xlabel("step $j$")
    ax2.set_ylabel("optimal cost of (P-MPC)")
    ax2.grid(True, alpha=0.3)
    ax2.legend(fontsize=8, loc="best")
    if len(j):
        ax2.set_xticks(np.arange(0, max(int(j.max()), s) + 1, 1 if max(int(j.max()), s) <= 25 else 2))
    return fig


# ----------------------------------------------------------------------------- Fig. 5.8
def _draw_all(ax, data: Mapping, run: Mapping, *, legend: bool = True) -> None:
    _draw_areas(ax, data, labels=legend)
    bad_drawn = ok_drawn = False
    for tr in run["trials"]:
        _draw_trial(ax, tr, alpha=0.55, lw=0.8)
    for tr in run["trials"]:
        xp, s = _trial_arrays(tr)
        if tr["switched_outside"]:
            ax.plot(*xp[s], "*", color=INNER_COLOR, ms=6, mec="k", mew=0.3, zorder=5,
                    label="switching position (outside)" if legend and not ok_drawn else None)
            ok_drawn = True
        else:
            ax.plot(*xp[s], "x", color=FAIL_COLOR, ms=7, mew=1.6, zorder=6,
                    label="switching position INSIDE" if legend and not bad_drawn else None)
            bad_drawn = True
    if legend:
        ax.plot([], [], "-", color=OUTER_COLOR, label="outer stage")
        ax.plot([], [], "-", color=INNER_COLOR, label="inner stage")
        if any(not tr["success"] for tr in run["trials"]):
            ax.plot([], [], "-", color="0.35", label="unsuccessful trial")


def figure_all_trials(data: Mapping) -> Figure:
    """Fig. 5.8: every trial of the primary controller, one panel per sampler.

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``denied_area`` solve (or a result with ``to_dict()``).

    Returns
    -------
    matplotlib.figure.Figure
        One axes per run of the first run's controller (one per sampler).
    """
    data = result_dict(data)
    label = data["runs"][0]["controller"]["label"]
    runs = [r for r in data["runs"] if r["controller"]["label"] == label]
    fig = Figure(figsize=(6.5 * len(runs), 6.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(runs)))
    for ax, run in zip(axes, runs):
        _draw_all(ax, data, run, legend=ax is axes[0])
        _finish(ax, f"{_label(run)}: {run['summary']['trials']} trials\n{_rate_text(run)}",
                legend=ax is axes[0], loc="upper left")
    fig.suptitle("All trials (cf. thesis Fig. 5.8)", fontsize=11)
    return fig


# ----------------------------------------------------------------------------- Fig. 5.1
def _zoom(ax, data: Mapping, P: np.ndarray, good: np.ndarray, *, which: str, ok_color: str) -> tuple:
    _draw_areas(ax, data, labels=False)
    n_in = int(np.sum(good))
    lab_ok = "outside the denied area (proper)" if which == "switch" else "inside the target (proper)"
    lab_bad = "inside the denied area" if which == "switch" else "outside the target"
    ax.plot(P[good, 0], P[good, 1], "o", color=ok_color, ms=4.5, mec="k", mew=0.3,
            label=f"{lab_ok}: {n_in}")
    ax.plot(P[~good, 0], P[~good, 1], "x", color=FAIL_COLOR, ms=5, mew=1.2, label=f"{lab_bad}: {len(P) - n_in}")
    d = float(data["problem_data"]["d1" if which == "switch" else "d2"])
    xl, yl = _limits(P, 0.12, 0.25 * d, square=True)
    ax.set_xlim(*xl)
    ax.set_ylim(*yl)
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    ax.legend(fontsize=7, loc="best", framealpha=0.9)
    return xl, yl


def figure_nominal(data: Mapping) -> Figure:
    """Fig. 5.1: the nominal controller (5.5) under perturbations, one row per sampler: all trajectories,
    (A) switching positions near the denied boundary, (B) terminal positions near the target.

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``denied_area`` solve (or a result with ``to_dict()``).

    Returns
    -------
    matplotlib.figure.Figure
        One row of three axes per nominal run. Raises ValueError when there is no nominal run.
    """
    data = result_dict(data)
    runs = [r for r in data["runs"] if r["controller"]["type"] == "nominal"]
    if not runs:
        raise ValueError("result has no nominal-controller run (set simulation.compare_nominal: true)")
    d1, d2 = float(data["problem_data"]["d1"]), float(data["problem_data"]["d2"])
    fig = Figure(figsize=(16, 5.6 * len(runs)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(runs), 3, gridspec_kw={"width_ratios": [1.3, 1, 1]}))
    for row, run in zip(axes, runs):
        ax, axA, axB = row
        _draw_areas(ax, data)
        for tr in run["trials"]:
            _draw_trial(ax, tr, alpha=0.5, lw=0.7, fail_style=False)
        ax.plot([], [], "-", color=OUTER_COLOR, label="outer stage (5.5a)")
        ax.plot([], [], "-", color=INNER_COLOR, label="inner stage (5.5b)")
        pl = run.get("plan")
        if pl is not None:
            xpl = np.asarray(pl["states"], dtype=float)[:, :2]
            ax.plot(xpl[:, 0], xpl[:, 1], "--", color="k", lw=1.0, label=f"(EP5) plan, Ns = {pl['Ns']}")
            ax.plot(*xpl[pl["Ns"]], "s", color="k", ms=5, mfc="none", label="planned switching position")
        S = np.array([np.asarray(tr["states"], dtype=float)[tr["switch_step"], :2] for tr in run["trials"]])
        T = np.array([np.asarray(tr["states"], dtype=float)[-1, :2] for tr in run["trials"]])
        outside = np.array([bool(tr["switched_outside"]) for tr in run["trials"]])
        reached = np.array([bool(tr["target_reached"]) for tr in run["trials"]])
        xlA, ylA = _zoom(axA, data, S, outside, which="switch", ok_color=OUTER_COLOR)
        xlB, ylB = _zoom(axB, data, T, reached, which="terminal", ok_color=INNER_COLOR)
        for (xl, yl), name in (((xlA, ylA), "A"), ((xlB, ylB), "B")):
            ax.add_patch(Rectangle((xl[0], yl[0]), xl[1] - xl[0], yl[1] - yl[0], fill=False, ls="--", lw=0.9,
                                   color="0.2"))
            ax.annotate(f"({name})", (xl[1], yl[1]), fontsize=9, ha="left", va="bottom")
        n = len(run["trials"])
        _finish(ax, f"{_label(run)}: {n} trials\n{_rate_text(run)}", loc="upper left")
        axA.set_title(f"(A) switching positions near the denied boundary (d1 = {d1:g})\n"
                      f"{int(np.sum(outside))}/{n} outside", fontsize=10)
        axB.set_title(f"(B) terminal positions near the target (d2 = {d2:g})\n{int(np.sum(reached))}/{n} inside",
                      fontsize=10)
    fig.suptitle("Failure of the nominal controller (5.5) under perturbations (cf. thesis Fig. 5.1)", fontsize=11)
    return fig


# ----------------------------------------------------------------------------- rule comparison (Fig. 5.9)
def _rule_runs(data: Mapping) -> dict:
    out: dict = {}
    for r in data["runs"]:
        c = r["controller"]
        if c["type"] == "robust_mpc":
            out.setdefault(c["switch_rule"], {})[r["sampler"]] = r
    return out


def figure_rule_comparison(data: Mapping) -> Figure:
    """Definition 5.2 (left) versus the ``planned`` safeguard (right) on the same seeds: every trial per
    sampler, and (last row, cf. Fig. 5.9) the plans of the first trial that fails under Definition 5.2
    next to the same trial under the safeguard.

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``denied_area`` solve (or a result with ``to_dict()``).

    Returns
    -------
    matplotlib.figure.Figure
        Two axes per sampler, plus a row for ``rule_comparison``. Raises ValueError without runs of both rules.
    """
    data = result_dict(data)
    rr = _rule_runs(data)
    if not {"definition-5.2", "planned"} <= set(rr):
        raise ValueError("result has no run of both switching rules (set simulation.compare_rules: true)")
    samplers = [s for s in ("uniform", "vertex") if s in rr["definition-5.2"] and s in rr["planned"]]
    cmp_ = data.get("rule_comparison")
    nrows = len(samplers) + (1 if cmp_ else 0)
    fig = Figure(figsize=(13, 6 * nrows), layout="constrained")
    axes = np.atleast_2d(fig.subplots(nrows, 2))
    for row, name in zip(axes, samplers):
        for ax, rule in zip(row, ("definition-5.2", "planned")):
            run = rr[rule][name]
            _draw_all(ax, data, run, legend=ax is axes[0][0])
            _finish(ax, f"{_label(run)}\n{_rate_text(run)}", legend=ax is axes[0][0], loc="upper left")
    if cmp_:
        row = axes[-1]
        k = cmp_["index"]
        for ax, rule in zip(row, ("definition-5.2", "planned")):
            entry = cmp_["rules"][rule]
            run = data["runs"][entry["run"]]
            tr = run["trials"][k]
            xp, s = _trial_arrays(tr)
            _draw_areas(ax, data, labels=False)
            ax.plot(xp[:, 0], xp[:, 1], ":", color="0.4", lw=0.8, label="realised trajectory")
            pts = _draw_plans(ax, entry["plans"], xp[s], labels=True, highlight_last=True)
            where = "outside" if tr["switched_outside"] else "INSIDE"
            _finish(ax, f"{_label(run)}, trial {k}: plans at every step\nswitch at step {s}, {where} the denied "
                        f"area (|x_s,p| - d1 = {tr['switch_distance']:+.2f}), cost {tr['cost']:.0f}",
                    legend=False)
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=3, fontsize=7)
            allp = np.vstack(pts + [xp[max(0, s - 3):]]) if pts else xp
            xl, yl = _limits(allp, 0.1)
            ax.set_xlim(*xl)
            ax.set_ylim(*yl)
            ax.set_aspect("equal", adjustable="box")
    fig.suptitle("Switching rule: Definition 5.2 (left) versus the 'planned' safeguard (right), same seeds "
                 "(cf. thesis Fig. 5.9)", fontsize=11)
    return fig


# ----------------------------------------------------------------------------- all
def figures_denied_area(data: Mapping) -> dict[str, Figure]:
    """Every Chapter 5 figure that ``data`` supports, keyed by its PNG file name.

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``denied_area`` solve (or a result with ``to_dict()``).

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        In this order: ``fig5_5_trial.png`` and ``fig5_6_plans.png`` (when there is a featured trial),
        ``fig5_7_ns_cost.png`` (when it has a feasible plan), ``fig5_8_all_trials.png``,
        ``fig5_1_nominal.png`` (with a nominal run), ``fig5_9_rule_comparison.png`` (with runs of both
        switching rules).
    """
    data = result_dict(data)
    figs = {}
    if data.get("featured_trial"):
        figs[FIGURES["trial"]] = figure_trial(data)
        figs[FIGURES["plans"]] = figure_plans(data)
        if any(pl.get("Ns_star") is not None for pl in data["featured_trial"]["plans"]):
            figs[FIGURES["ns_cost"]] = figure_ns_cost(data)
    figs[FIGURES["all_trials"]] = figure_all_trials(data)
    if any(r["controller"]["type"] == "nominal" for r in data["runs"]):
        figs[FIGURES["nominal"]] = figure_nominal(data)
    if {"definition-5.2", "planned"} <= set(_rule_runs(data)):
        figs[FIGURES["rules"]] = figure_rule_comparison(data)
    return figs


def plot_denied_area(data: Mapping, out_dir: str | os.PathLike) -> list[Path]:
    """Write every Chapter 5 figure that ``data`` supports into ``out_dir`` (created if needed).

    Parameters
    ----------
    data : mapping or result
        As for :func:`figures_denied_area`.
    out_dir : path
        The directory.

    Returns
    -------
    list of Path
        The PNG files written (150 dpi), in the order of :func:`figures_denied_area`.
    """
    return write_figures(figures_denied_area(data), out_dir, DPI)
