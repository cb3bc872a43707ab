"""Figures of Chapter 5 (matplotlib object API: :class:`~matplotlib.figure.Figure`, no pyplot, no windows).

Every function takes the ``result.json`` dict written by ``twostage solve`` for a ``denied_area``
configuration (problem data under ``problem_data``, Monte Carlo runs under ``runs``), or a result
whose ``to_dict()`` is that dict, and returns the figure; nothing is written or shown.

The areas are drawn with their own shape, radius and centre (``problem_data.area``/``target`` =
``{shape, radius, center}``, else ``D_p, d1, d2`` at the origin); positions are ``x[position]``
(``problem_data.position``, else the first ``p`` states).  A 2-D position (p = 2) is drawn in the plane;
a 3-D one (p = 3) in 3-D axes: the areas as ellipsoids, the PSSS/PSTS as polytopes, equal axis scales.

* :func:`figure_trial` - Fig. 5.5, one successful trial (outer steps as small circles, inner stage red);
* :func:`figure_plans` - Fig. 5.6, the planned trajectories at every step with the predicted sets of
  switching states (PSSS, blue) and terminal states (PSTS, red), with an enlarged view;
* :func:`figure_ns_cost` - Fig. 5.7, ``N_s*`` and the (P-MPC) cost at every step;
* :func:`figure_all_trials` - Fig. 5.8, all trials of the primary controller (one panel per sampler);
* :func:`figure_nominal` - Fig. 5.1, the nominal controller (5.5): trajectories, (A) switching positions
  near the denied boundary, (B) terminal positions near the target, inside/outside coloured;
* :func:`figure_rule_comparison` - Definition 5.2 versus the ``planned`` safeguard on the same seeds
  (cf. Fig. 5.9: the plans of a trial that fails under Definition 5.2 and of the same trial under the
  safeguard);
* :func:`twostage.plotting.series.figure_denied_area_series` - ``x_k`` and ``u_k`` of every trial of a run;
* :func:`figures_denied_area` - all that apply, keyed by their PNG file name (:data:`FIGURES`);
* :func:`plot_denied_area` - writes them into a directory.

Titles cite the thesis's figure numbers only for the shipped example ``thesis-ch5``.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.patches import Polygon, Rectangle
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from twostage.plotting._common import (DPI, INNER_COLOR, OUTER_COLOR, PSSS, PSTS, figure_title, result_dict,
                                       write_figures)
from twostage.plotting._geometry import (Area, areas_of, box_edges, draw_ellipsoid, equal_box_aspect,
                                         polytope_faces, position_label, position_of)
from twostage.plotting.series import FILE, figure_denied_area_series
from twostage.sets import Polytope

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
    "time_series": FILE,
}
FAIL_COLOR = "black"
OK_SWITCH = "tab:green"
#: legend words (thesis equations spelled out)
OUTER_MPC = "outer stage: robust MPC, first control of each plan (5.59)"
INNER_OPEN = "inner stage: open-loop control (5.26)"


# ----------------------------------------------------------------------------- geometry of a result
class _View:
    """The areas and the position coordinates of a result, and whether they are drawn in 2-D or 3-D."""

    def __init__(self, data: Mapping) -> None:
        pd = data["problem_data"]
        n = int(pd["n"]) if pd.get("n") is not None else len(pd["x0"])
        self.position = position_of(pd, n)
        self.p = len(self.position)
        self.area, self.target = areas_of(pd, p=self.p)
        self.d = 3 if self.p == 3 else 2

    @property
    def kw(self) -> dict:
        """``subplot_kw`` of the position axes."""
        return {"projection": "3d"} if self.d == 3 else {}

    def states(self, X: Any) -> np.ndarray:
        """Positions ``(k, d)`` of state rows."""
        return np.atleast_2d(np.asarray(X, dtype=float))[:, self.position][:, :self.d]

    def point(self, x: Any) -> np.ndarray:
        """The position ``(d,)`` of one state."""
        return self.states(x)[0]

    def label(self, k: int) -> str:
        return position_label(self.position, k)


def _clip(ax) -> dict:
    """3-D artists are not clipped to the axes box unless asked (enlarged views)."""
    return {"axlim_clip": True} if ax.name == "3d" else {}


def _line(ax, P: np.ndarray, fmt: str = "-", **kw):
    P = np.atleast_2d(P)
    return ax.plot(*P.T, fmt, **kw, **_clip(ax))[0]


def _draw_area(ax, a: Area, color: str, style: str, fill: float, label: str | None) -> None:
    if ax.name == "3d":
        draw_ellipsoid(ax, a, color, style, 1.5 * fill, label, clip=True)
        return
    e = a.boundary()
    ax.fill(e[:, 0], e[:, 1], color=color, alpha=fill, lw=0)
    ax.plot(e[:, 0], e[:, 1], style, color=color, lw=1.6, label=label)


def _draw_areas(ax, v: _View, *, labels: bool = True) -> None:
    _draw_area(ax, v.area, OUTER_COLOR, "--", 0.07, "denied area" if labels else None)
    _draw_area(ax, v.target, INNER_COLOR, "-", 0.08, "target area" if labels else None)


def _finish(ax, v: _View, title: str | None = None, *, legend: bool = True, loc: str = "best") -> None:
    pad = {"labelpad": 10} if ax.name == "3d" else {}      # 3-D tick labels are slanted towards the label
    ax.set_xlabel(v.label(0), **pad)
    ax.set_ylabel(v.label(1), **pad)
    if ax.name == "3d":
        ax.set_zlabel(v.label(2))
        equal_box_aspect(ax, [ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()], zoom=0.85)
    else:
        ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    if legend:
        ax.legend(loc=loc, fontsize=7, framealpha=0.9)


def _hull(V: Any, d: int) -> np.ndarray | None:
    """The vertices of the hull of the first ``d`` columns of ``V`` (CCW for d = 2; None if empty)."""
    if V is None:
        return None
    V = np.asarray(V, dtype=float)
    if V.size == 0:
        return None
    return np.asarray(Polytope(V[:, :d]).vertices)


def _polygon(ax, V: Any, color: str, *, alpha: float = 0.06, label: str | None = None, lw: float = 0.8) -> None:
    """Filled (light) polygon (polytope in 3-D) with a visible edge: many overlapping ones stay readable."""
    d = 3 if ax.name == "3d" else 2
    H = _hull(V, d)
    if H is None:
        return
    if d == 3:
        faces = polytope_faces(H)
        if len(faces) == 1 and len(faces[0]) < 3:
            _line(ax, faces[0], "-", color=color, lw=lw, label=label)
            return
        ax.add_collection3d(Poly3DCollection(faces, facecolor=to_rgba(color, max(alpha, 0.05)),
                                             edgecolor=to_rgba(color, 0.5), lw=0.6 * lw, label=label,
                                             axlim_clip=True))
        return
    if len(H) < 3:
        ax.plot(H[:, 0], H[:, 1], "-", color=color, lw=lw, label=label)
        return
    ax.add_patch(Polygon(H, closed=True, facecolor=to_rgba(color, alpha), edgecolor=to_rgba(color, 0.85), lw=lw,
                         label=label))


def _run(data: Mapping, i: int) -> dict:
    return data["runs"][i]


def _trial_arrays(v: _View, tr: Mapping) -> tuple[np.ndarray, int]:
    return v.states(tr["states"]), int(tr["switch_step"])


def _draw_trial(ax, v: _View, tr: Mapping, *, labels: bool = False, circles: bool = False, alpha: float = 1.0,
                lw: float = 1.2, fail_style: bool = True) -> None:
    xp, s = _trial_arrays(v, tr)
    ok = bool(tr["success"])
    oc, ic = (OUTER_COLOR, INNER_COLOR) if ok or not fail_style else ("0.35", "0.35")
    _line(ax, xp[: s + 1], "-", color=oc, lw=lw, alpha=alpha, label=OUTER_MPC if labels else None)
    if circles:
        _line(ax, xp[:s], "o", color=oc, ms=4, mfc="none", mew=1.0,
              label="measured position at each outer step" if labels else None)
    _line(ax, xp[s:], "-", color=ic, lw=lw, alpha=alpha, label=INNER_OPEN if labels else None)


def _switch_marker(ax, xp_s: np.ndarray, *, label: str | None = "switching position", color: str = INNER_COLOR,
                   ms: float = 11) -> None:
    _line(ax, xp_s, "*", color=color, ms=ms, mec="k", mew=0.5, label=label, zorder=5)


def _limits(points: np.ndarray, pad_frac: float = 0.15, min_span: float = 0.2, *,
            square: bool = False) -> list[tuple[float, float]]:
    """Per-axis ranges around ``points`` (rows), padded, at least ``min_span`` wide (all equal if square)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = np.maximum(hi - lo, min_span)
    if square:
        span = np.full(len(span), span.max())
    c = 0.5 * (lo + hi)
    half = 0.5 * span * (1 + 2 * pad_frac)
    return [(float(a - h), float(a + h)) for a, h in zip(c, half)]


def _set_limits(ax, lims: Sequence[tuple[float, float]]) -> None:
    if ax.name == "3d":
        equal_box_aspect(ax, lims, zoom=0.85)
        return
    ax.set_xlim(*lims[0])
    ax.set_ylim(*lims[1])
    ax.set_aspect("equal", adjustable="box")


def _frame(ax, lims: Sequence[tuple[float, float]], name: str | None = None) -> None:
    """A dashed frame (a box in 3-D) around an enlarged region, with its name at the upper corner."""
    lo, hi = [a for a, _ in lims], [b for _, b in lims]
    if ax.name == "3d":
        E = box_edges(lo, hi)
        ax.plot(E[:, 0], E[:, 1], E[:, 2], "--", lw=0.8, color="0.3")
        if name:
            ax.text(hi[0], hi[1], hi[2], f"({name})", fontsize=9)
        return
    ax.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], fill=False, ls="--", lw=0.8, color="0.3"))
    if name:
        ax.annotate(f"({name})", (hi[0], hi[1]), fontsize=9, ha="left", va="bottom")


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
        One axes (3-D for p = 3): the two areas, the outer and inner stages of ``featured_trial`` (the
        positions of its ``states``), the markers.
    """
    data = result_dict(data)
    v = _View(data)
    ft = data["featured_trial"]
    run = _run(data, ft["run"])
    tr = run["trials"][ft["index"]]
    xp, s = _trial_arrays(v, tr)
    fig = Figure(figsize=(7, 6.5), layout="constrained")
    ax = fig.add_subplot(**v.kw)
    _draw_areas(ax, v)
    _draw_trial(ax, v, tr, labels=True, circles=True, lw=1.4, fail_style=False)
    _line(ax, xp[0], "o", color=OUTER_COLOR, ms=8, label="initial position")
    _switch_marker(ax, xp[s], label=f"switching position (step {s})")
    _line(ax, xp[-1], "^", color=INNER_COLOR, ms=8, label=f"terminal position (step {tr['N']})")
    ok = "successful" if tr["success"] else "UNSUCCESSFUL"
    _finish(ax, v, figure_title(data, f"Trajectory of a {ok} trial", 5, "5.5")
            + f"\n{_label(run)}, trial {ft['index']}, cost {tr['cost']:.1f}")
    return fig


# ----------------------------------------------------------------------------- Fig. 5.6
def _draw_plans(ax, v: _View, plans: Sequence[Mapping], xs: np.ndarray | None, *, labels: bool = True,
                highlight_last: bool = False) -> list[np.ndarray]:
    """Planned outer (blue) / inner (red) trajectories, PSSS / PSTS polygons; returns the polygon points.

    ``highlight_last``: draw the last plan (the one whose first control was applied before switching)
    in a heavy line."""
    pts = []
    first = True
    feasible = [pl for pl in plans if pl.get("Ns_star") is not None and pl.get("x_outer") is not None]
    if highlight_last and feasible:
        last = feasible[-1]
        _line(ax, v.states(last["x_outer"]), "-", color="navy", lw=2.2, zorder=3,
              label=f"last plan (step {last['j']}, switching time Ns* = {last['Ns_star']})" if labels else None)
    fill = max(0.015, min(0.08, 0.4 / max(1, len(feasible))))
    for pl in feasible:
        lab = labels and first
        _line(ax, v.states(pl["x_outer"]), "-", color=OUTER_COLOR, lw=0.8, alpha=0.7,
              label="planned outer trajectory: MPC feedback (5.59)" if lab else None)
        _line(ax, v.states(pl["x_inner"]), "-", color=INNER_COLOR, lw=0.8, alpha=0.7,
              label="planned inner trajectory: open-loop control (5.26)" if lab else None)
        _line(ax, v.point(pl["x"]), "o", color=OUTER_COLOR, ms=4, mfc="white", mew=1.0,
              label="measured position at step j" if lab else None, zorder=4)
        _polygon(ax, pl["psss"], OUTER_COLOR, alpha=fill, label=f"{PSSS} $\\mathcal{{X}}^o_{{N_s^*}}$" if lab else None)
        _polygon(ax, pl["psts"], INNER_COLOR, alpha=fill, label=f"{PSTS} $\\mathcal{{X}}^i_N$" if lab else None)
        for key in ("psss", "psts"):
            H = _hull(pl[key], v.d)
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
        Two axes (3-D for p = 3): the whole view with a frame around the enlarged region, the enlarged view.
    """
    data = result_dict(data)
    v = _View(data)
    ft = data["featured_trial"]
    run = _run(data, ft["run"])
    tr = run["trials"][ft["index"]]
    xp, s = _trial_arrays(v, tr)
    fig = Figure(figsize=(13, 6.2), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2, subplot_kw=v.kw)
    pts = []
    for ax in (ax1, ax2):
        _draw_areas(ax, v, labels=ax is ax1)
        _line(ax, xp, ":", color="0.4", lw=0.8, label="realised trajectory" if ax is ax1 else None)
        pts = _draw_plans(ax, v, ft["plans"], xp[s], labels=ax is ax1)
    n_plans = sum(1 for pl in ft["plans"] if pl.get("Ns_star") is not None)
    _finish(ax1, v, figure_title(data, f"Planned trajectories at all {n_plans} outer steps", 5, "5.6")
            + f"\n{_label(run)}, trial {ft['index']}", loc="upper left")
    if pts:
        lims = _limits(np.vstack(pts + [xp[s:s + 1]]), 0.08)
        _set_limits(ax2, lims)
        _frame(ax1, lims)
    _finish(ax2, v, "Enlarged: PSSS (blue) outside the denied area, PSTS (red) inside the target", legend=False)
    if pts:
        _set_limits(ax2, lims)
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
    ax1.plot(j, ns, "o-", color=OUTER_COLOR,
             label="$N_s^*$ chosen at step $j$: the cheapest feasible switching time (5.60)")
    ax1.plot(j, ns - j, "s--", color="0.5", ms=4, label="steps to go $N_s^* - j$")
    ax1.axvline(s, color=INNER_COLOR, ls=":", lw=1.2, label=f"switch at step {s}")
    ax1.set_ylabel("switching time")
    ax1.set_title(figure_title(data, "Optimal switching time and cost per step", 5, "5.7")
                  + f"\n{_label(run)}, trial {ft['index']}", fontsize=10)
    ax1.grid(True, alpha=0.3)
    ax1.legend(fontsize=8, loc="best")
    ax2.plot(j, cost, "o-", color=INNER_COLOR, label="$J_{MPC}(N_s^*)$: optimal cost of the robust MPC at step $j$")
    ax2.axvline(s, color=INNER_COLOR, ls=":", lw=1.2)
    ax2.set_xlabel("step $j$")
    ax2.set_ylabel("optimal cost of (P-MPC)")
    ax2.grid(True, alpha=0.3)
    ax2.legend(fontsize=8, loc="best")
    if len(j):
        ax2.set_xticks(np.arange(0, max(int(j.max()), s) + 1, 1 if max(int(j.max()), s) <= 25 else 2))
    return fig


# ----------------------------------------------------------------------------- Fig. 5.8
def _draw_all(ax, v: _View, run: Mapping, *, legend: bool = True) -> None:
    _draw_areas(ax, v, labels=legend)
    bad_drawn = ok_drawn = False
    for tr in run["trials"]:
        _draw_trial(ax, v, tr, alpha=0.55, lw=0.8)
    for tr in run["trials"]:
        xp, s = _trial_arrays(v, tr)
        if tr["switched_outside"]:
            _line(ax, xp[s], "*", color=INNER_COLOR, ms=6, mec="k", mew=0.3, zorder=5,
                  label="switching position (outside)" if legend and not ok_drawn else None)
            ok_drawn = True
        else:
            _line(ax, xp[s], "x", color=FAIL_COLOR, ms=7, mew=1.6, zorder=6,
                  label="switching position INSIDE" if legend and not bad_drawn else None)
            bad_drawn = True
    if legend:
        ax.plot([], [], "-", color=OUTER_COLOR, label=OUTER_MPC)
        ax.plot([], [], "-", color=INNER_COLOR, label=INNER_OPEN)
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
        One axes (3-D for p = 3) per run of the first run's controller (one per sampler).
    """
    data = result_dict(data)
    v = _View(data)
    label = data["runs"][0]["controller"]["label"]
    runs = [r for r in data["runs"] if r["controller"]["label"] == label]
    fig = Figure(figsize=(6.5 * len(runs), 6.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(runs), subplot_kw=v.kw))
    for ax, run in zip(axes, runs):
        _draw_all(ax, v, run, legend=ax is axes[0])
        _finish(ax, v, f"{_label(run)}: {run['summary']['trials']} trials\n{_rate_text(run)}",
                legend=ax is axes[0], loc="upper left")
    fig.suptitle(figure_title(data, "All trials", 5, "5.8"), fontsize=11)
    return fig


# ----------------------------------------------------------------------------- Fig. 5.1
def _zoom(ax, v: _View, P: np.ndarray, good: np.ndarray, *, which: str, ok_color: str) -> list:
    _draw_areas(ax, v, labels=False)
    n_in = int(np.sum(good))
    lab_ok = "outside the denied area (proper)" if which == "switch" else "inside the target (proper)"
    lab_bad = "inside the denied area" if which == "switch" else "outside the target"
    _line(ax, P[good], "o", color=ok_color, ms=4.5, mec="k", mew=0.3, label=f"{lab_ok}: {n_in}")
    _line(ax, P[~good], "x", color=FAIL_COLOR, ms=5, mew=1.2, label=f"{lab_bad}: {len(P) - n_in}")
    r = v.area.radius if which == "switch" else v.target.radius
    lims = _limits(P, 0.12, 0.25 * r, square=True)
    _finish(ax, v, legend=True)
    _set_limits(ax, lims)
    return lims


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
        One row of three axes (3-D for p = 3) per nominal run. Raises ValueError when there is no nominal run.
    """
    data = result_dict(data)
    v = _View(data)
    runs = [r for r in data["runs"] if r["controller"]["type"] == "nominal"]
    if not runs:
        raise ValueError("result has no nominal-controller run (set simulation.compare_nominal: true)")
    fig = Figure(figsize=(16, 5.6 * len(runs)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(runs), 3, gridspec_kw={"width_ratios": [1.3, 1, 1]}, subplot_kw=v.kw))
    for row, run in zip(axes, runs):
        ax, axA, axB = row
        _draw_areas(ax, v)
        for tr in run["trials"]:
            _draw_trial(ax, v, tr, alpha=0.5, lw=0.7, fail_style=False)
        ax.plot([], [], "-", color=OUTER_COLOR, label="outer stage: nominal feedback (5.5a)")
        ax.plot([], [], "-", color=INNER_COLOR, label="inner stage: nominal open loop (5.5b)")
        pl = run.get("plan")
        if pl is not None:
            xpl = v.states(pl["states"])
            _line(ax, xpl, "--", color="k", lw=1.0, label=f"nominal plan (EP5), switching step Ns = {pl['Ns']}")
            _line(ax, xpl[pl["Ns"]], "s", color="k", ms=5, mfc="none", label="planned switching position")
        S = np.array([v.point(np.asarray(tr["states"])[tr["switch_step"]]) for tr in run["trials"]])
        T = np.array([v.point(np.asarray(tr["states"])[-1]) for tr in run["trials"]])
        outside = np.array([bool(tr["switched_outside"]) for tr in run["trials"]])
        reached = np.array([bool(tr["target_reached"]) for tr in run["trials"]])
        limsA = _zoom(axA, v, S, outside, which="switch", ok_color=OUTER_COLOR)
        limsB = _zoom(axB, v, T, reached, which="terminal", ok_color=INNER_COLOR)
        n = len(run["trials"])
        _finish(ax, v, f"{_label(run)}: {n} trials\n{_rate_text(run)}", loc="upper left")
        for lims, name in ((limsA, "A"), (limsB, "B")):
            _frame(ax, lims, name)
        axA.set_title(f"(A) switching positions near the denied boundary (radius {v.area.radius:g})\n"
                      f"{int(np.sum(outside))}/{n} outside", fontsize=10)
        axB.set_title(f"(B) terminal positions near the target (radius {v.target.radius:g})\n"
                      f"{int(np.sum(reached))}/{n} inside", fontsize=10)
    fig.suptitle(figure_title(data, "Failure of the nominal controller (5.5) under perturbations", 5, "5.1"),
                 fontsize=11)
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
        Two axes (3-D for p = 3) per sampler, plus a row for ``rule_comparison``. Raises ValueError without
        runs of both rules.
    """
    data = result_dict(data)
    v = _View(data)
    rr = _rule_runs(data)
    if not {"definition-5.2", "planned"} <= set(rr):
        raise ValueError("result has no run of both switching rules (set simulation.compare_rules: true)")
    samplers = [s for s in ("uniform", "vertex") if s in rr["definition-5.2"] and s in rr["planned"]]
    cmp_ = data.get("rule_comparison")
    nrows = len(samplers) + (1 if cmp_ else 0)
    fig = Figure(figsize=(13, 6 * nrows), layout="constrained")
    axes = np.atleast_2d(fig.subplots(nrows, 2, subplot_kw=v.kw))
    for row, name in zip(axes, samplers):
        for ax, rule in zip(row, ("definition-5.2", "planned")):
            run = rr[rule][name]
            _draw_all(ax, v, run, legend=ax is axes[0][0])
            _finish(ax, v, f"{_label(run)}\n{_rate_text(run)}", legend=ax is axes[0][0], loc="upper left")
    if cmp_:
        row = axes[-1]
        k = cmp_["index"]
        for ax, rule in zip(row, ("definition-5.2", "planned")):
            entry = cmp_["rules"][rule]
            run = data["runs"][entry["run"]]
            tr = run["trials"][k]
            xp, s = _trial_arrays(v, tr)
            _draw_areas(ax, v, labels=False)
            _line(ax, xp, ":", color="0.4", lw=0.8, label="realised trajectory")
            pts = _draw_plans(ax, v, entry["plans"], xp[s], labels=True, highlight_last=True)
            where = "outside" if tr["switched_outside"] else "INSIDE"
            _finish(ax, v, legend=False)
            ax.set_title(f"{_label(run)}, trial {k}: plans at every step\nswitch at step {s}, {where} the denied "
                         f"area ({tr['switch_distance']:+.2f} from its boundary), cost {tr['cost']:.0f}", fontsize=9)
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, fontsize=7)
            allp = np.vstack(pts + [xp[max(0, s - 3):]]) if pts else xp
            _set_limits(ax, _limits(allp, 0.1))
    fig.suptitle(figure_title(data, "Switching rule: Definition 5.2 (left) versus the 'planned' safeguard (right), "
                                    "same seeds", 5, "5.9"), fontsize=11)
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
        switching rules), ``time_series.png`` (:func:`twostage.plotting.series.figure_denied_area_series`,
        when a trial recorded its states).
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
    ft = data.get("featured_trial")
    run = data["runs"][int(ft["run"])] if ft else (data["runs"][0] if data["runs"] else None)
    if run is not None and any(tr.get("states") for tr in run["trials"]):
        figs[FIGURES["time_series"]] = figure_denied_area_series(data)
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
