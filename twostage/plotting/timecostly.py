"""Figures of Chapter 4 (matplotlib object API: :class:`~matplotlib.figure.Figure`, no pyplot, no windows).

Every function takes the dict of ``result.json`` written by ``twostage solve`` for a ``time_costly``
configuration (which carries the problem data under ``problem_data``), or a result whose
``to_dict()`` is that dict, and returns the figure; nothing is written or shown.

* :func:`figure_trajectory` - Fig. 4.5, the trajectory in the position plane;
* :func:`figure_trajectory_3d` - the same in 3-D axes (position dimension p = 3);
* :func:`figure_objective` - Fig. 4.4, ``J*(tf) + phi(tf - t0)`` over the scan;
* :func:`figure_bisection` - Fig. 4.3, cost and terminal time per bisection iteration;
* :func:`twostage.plotting.series.figure_time_costly_series` - ``x(t)`` and ``u(t)``;
* :func:`figures_time_costly` - all that apply, keyed by their PNG file name (:data:`FIGURES`);
* :func:`plot_time_costly` - writes them into a directory.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from matplotlib.figure import Figure

from twostage.plotting._common import DPI, INNER_COLOR, OUTER_COLOR, figure_title, result_dict, write_figures
from twostage.plotting._geometry import (Area, areas_of, draw_ellipsoid, ellipse_points, equal_box_aspect,
                                         position_label, position_of, projected_shape)
from twostage.plotting.series import FILE, figure_time_costly_series

__all__ = ["FIGURES", "ellipse_points", "figure_bisection", "figure_objective", "figure_trajectory",
           "figure_trajectory_3d", "figure_t0_map", "figures_time_costly", "plot_time_costly", "projected_shape"]

#: figure -> PNG file name (the keys of :func:`figures_time_costly`)
FIGURES = {
    "trajectory": "fig4_5_trajectory.png",
    "trajectory_3d": "fig4_5_trajectory_3d.png",
    "objective": "fig4_4_objective.png",
    "bisection": "fig4_3_bisection.png",
    "time_series": FILE,
    "t0_map": "t0_map.png",
}


# ----------------------------------------------------------------------------- data access
def _areas(data: Mapping) -> tuple[Area, Area]:
    """The time-costly area and the target (``problem_data.area``/``target``, else ``D_p, d1, d2``)."""
    pd = data.get("problem_data")
    if not isinstance(pd, Mapping):
        raise ValueError("result has no problem_data (area and target, or D_p, d1, d2): pass the result.json "
                         "written by 'twostage solve' (or the result of twostage.solve)")
    return areas_of(pd)


def _trajectory(data: Mapping) -> tuple[np.ndarray, np.ndarray, float, list[int]]:
    """``t``, positions ``(k, p)`` (``x[:, position]``), ``t0`` and the position indices of a result dict."""
    t = np.asarray(data["trajectory"]["t"], dtype=float)
    x = np.asarray(data["trajectory"]["x"], dtype=float)
    pos = _position(data, x.shape[1])
    return t, x[:, pos], float(data["t0"]), pos


def _position(data: Mapping, n: int) -> list[int]:
    return position_of(data.get("problem_data") or {}, n)


def _split(t: np.ndarray, t0: float) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks of the outer (``t <= t0``) and inner (``t >= t0``) arcs; both hold the switch."""
    eps = 1e-9 * max(1.0, abs(t0))
    return t <= t0 + eps, t >= t0 - eps


# ----------------------------------------------------------------------------- Fig. 4.5
def _draw_plane(ax, data: Mapping) -> None:
    area, target = _areas(data)
    t, xp, t0, pos = _trajectory(data)
    p = len(pos)
    outer, inner = _split(t, t0)
    e1, e2 = area.boundary(), target.boundary()
    suffix = " (x-y projection)" if p == 3 else ""
    ax.plot(e1[:, 0], e1[:, 1], "--", color=OUTER_COLOR, lw=1.2, label=f"time-costly area boundary{suffix}")
    ax.plot(e2[:, 0], e2[:, 1], ":", color=INNER_COLOR, lw=1.6, label=f"target area boundary{suffix}")
    ax.plot(xp[outer, 0], xp[outer, 1], "-", color=OUTER_COLOR, lw=2, label="outer stage")
    ax.plot(xp[inner, 0], xp[inner, 1], "-", color=INNER_COLOR, lw=2, label="inner stage")
    sw = np.asarray(data["switching_state"], dtype=float)[pos[:2]]
    tf_state = np.asarray(data["terminal_state"], dtype=float)[pos[:2]]
    ax.plot(*xp[0, :2], "o", color=OUTER_COLOR, ms=8, label="initial position")
    ax.plot(*sw, "s", color=OUTER_COLOR, ms=8, label=f"switching position (t0 = {t0:g})")
    ax.plot(*tf_state, "^", color=INNER_COLOR, ms=9, label=f"terminal position (tf = {data['tf']:.4g})")
    for k, (a, name) in enumerate(((area, "area"), (target, "target"))):
        if np.any(a.center[:2] != 0):
            ax.plot(*a.center[:2], "+", color=(OUTER_COLOR, INNER_COLOR)[k], ms=9, mew=1.5,
                    label=f"centre of the {('time-costly area', 'target area')[k]}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(position_label(pos, 0))
    ax.set_ylabel(position_label(pos, 1))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8, framealpha=0.9)


def _draw_line(ax, data: Mapping) -> None:
    """p = 1: the position against time, the area and the target as bands ``|y - c| <= r / sqrt(s)``."""
    area, target = _areas(data)
    t, xp, t0, pos = _trajectory(data)
    outer, inner = _split(t, t0)
    for a, color, name in ((area, OUTER_COLOR, "time-costly area"), (target, INNER_COLOR, "target area")):
        half = float(a.radius) / math.sqrt(float(np.asarray(a.shape).reshape(-1)[0]))
        c = float(np.asarray(a.center).reshape(-1)[0])
        ax.axhspan(c - half, c + half, color=color, alpha=0.12, label=name)
    ax.plot(t[outer], xp[outer, 0], "-", color=OUTER_COLOR, lw=2, label="outer stage")
    ax.plot(t[inner], xp[inner, 0], "-", color=INNER_COLOR, lw=2, label="inner stage")
    ax.plot(t0, float(np.asarray(data["switching_state"])[pos[0]]), "s", color=OUTER_COLOR, ms=8,
            label=f"switching position (t0 = {t0:g})")
    ax.plot(float(data["tf"]), float(np.asarray(data["terminal_state"])[pos[0]]), "^", color=INNER_COLOR, ms=9,
            label=f"terminal position (tf = {data['tf']:.4g})")
    ax.set_xlabel("time t")
    ax.set_ylabel(position_label(pos, 0))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8, framealpha=0.9)


def figure_trajectory(result: Any) -> Figure:
    """Fig. 4.5: optimal trajectory in the position plane with the two area boundaries.

    Outer arc blue, inner arc red; time-costly boundary dashed, target boundary dotted (each ellipse
    with its own shape, radius and centre: ``problem_data.area``/``target``, else ``D_p``, ``d1``, ``d2``
    at the origin); initial position a circle, switching position a square, terminal position a
    triangle, the centre of an off-centre area a plus. Positions are ``x[position]`` (default the first
    p states). For p = 3 the x-y projection is drawn (the boundaries are the shadows of the ellipsoids);
    for p = 1 the position against time, the area and the target as bands.

    Parameters
    ----------
    result : mapping or result
        The ``result.json`` dict of a ``time_costly`` solve (or a result with ``to_dict()``).

    Returns
    -------
    matplotlib.figure.Figure
        One axes; its lines, in order: the two boundaries, the outer and inner arcs, then the
        initial, switching and terminal markers (and the centres of off-centre areas).
    """
    data = result_dict(result)
    fig = Figure(figsize=(7, 6.5), layout="constrained")
    ax = fig.add_subplot()
    if len(_trajectory(data)[3]) == 1:
        _draw_line(ax, data)
    else:
        _draw_plane(ax, data)
    ax.set_title(figure_title(data, "Optimal two-stage trajectory", 4, "4.5"))
    return fig


def figure_trajectory_3d(result: Any) -> Figure:
    """Fig. 4.5 in 3-D axes (p = 3): trajectory and the two ellipsoids (at their centres), equal axis scales.

    Parameters
    ----------
    result : mapping or result
        The ``result.json`` dict of a ``time_costly`` solve with a 3-D position.

    Returns
    -------
    matplotlib.figure.Figure
        One 3-D axes: the two ellipsoids (surface and a wire of curves on the boundary, labelled and with the
        ``gid`` ``time-costly area boundary`` / ``target area boundary``), the outer and inner arcs, the markers.
    """
    data = result_dict(result)
    area, target = _areas(data)
    t, xp, t0, pos = _trajectory(data)
    if len(pos) != 3:
        raise ValueError(f"figure_trajectory_3d needs a 3-D position (p = 3), got p = {len(pos)}")
    outer, inner = _split(t, t0)
    fig = Figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    draw_ellipsoid(ax, area, OUTER_COLOR, "--", 0.06, "time-costly area boundary")
    draw_ellipsoid(ax, target, INNER_COLOR, ":", 0.25, "target area boundary")
    ax.plot(*xp[outer].T, "-", color=OUTER_COLOR, lw=2.2, label="outer stage")
    ax.plot(*xp[inner].T, "-", color=INNER_COLOR, lw=2.2, label="inner stage")
    sw = np.asarray(data["switching_state"], dtype=float)[pos]
    tf_state = np.asarray(data["terminal_state"], dtype=float)[pos]
    ax.scatter(*xp[0], marker="o", color=OUTER_COLOR, s=50, label="initial position", depthshade=False)
    ax.scatter(*sw, marker="s", color=OUTER_COLOR, s=50, label=f"switching position (t0 = {t0:g})",
               depthshade=False)
    ax.scatter(*tf_state, marker="^", color=INNER_COLOR, s=60, label=f"terminal position (tf = {data['tf']:.4g})",
               depthshade=False)
    # equal scales: axis ranges cover the trajectory and the time-costly ellipsoid's bounding box
    half = area.half_extent()
    lo = np.minimum(xp.min(axis=0), area.center - half)
    hi = np.maximum(xp.max(axis=0), area.center + half)
    pad = 0.05 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    equal_box_aspect(ax, list(zip(lo, hi)), zoom=0.88)
    ax.set_xlabel(position_label(pos, 0))
    ax.set_ylabel(position_label(pos, 1))
    ax.set_zlabel(position_label(pos, 2))
    ax.set_title(figure_title(data, "Optimal two-stage trajectory in 3-D", 4, "4.5"))
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, 1.0), fontsize=8, framealpha=0.9)
    # constrained layout ignores the 3-D axis labels (the x3 label was cut): fixed margins instead, and a
    # box zoomed to leave room for the labels inside the canvas
    fig.subplots_adjust(left=0.0, right=0.94, bottom=0.03, top=0.94)
    return fig


# ----------------------------------------------------------------------------- Fig. 4.4
def _objective_ylim(cost: np.ndarray, marks: list[float]) -> tuple[float, float]:
    """Y range that shows the minimum region: ``J*`` blows up as ``tf -> t0``, so clip the top."""
    low = min([float(np.min(cost))] + marks)
    span_ref = float(np.percentile(cost, 75)) - low
    high = min(float(np.max(cost)), low + max(3.0 * span_ref, 1e-9))
    high = max(high, max(marks))
    pad = 0.05 * (high - low if high > low else max(1.0, abs(low)))
    return low - pad, high + pad


def figure_objective(result: Any) -> Figure:
    """Fig. 4.4: ``J*(tf) + phi(tf - t0)`` on the scan, with the bisection and global results.

    Parameters
    ----------
    result : mapping or result
        The ``result.json`` dict of a ``time_costly`` solve (``global_search.scan``, ``bisection_result``).

    Returns
    -------
    matplotlib.figure.Figure
        One axes: the scanned cost curve, the bisection result (circle), the global result (cross).
    """
    data = result_dict(result)
    scan = data["global_search"]["scan"]
    tf = np.asarray(scan["tf"], dtype=float)
    cost = np.asarray(scan["cost"], dtype=float)
    bis = data["bisection_result"]
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(tf, cost, "-", color="k", lw=1.5, label=r"$J^*(t_f) + \phi(t_f - t_0)$ over the scan of $t_f$" "\n"
            r"($J^*$: optimal control cost, $\phi$: time cost)")
    ax.plot(bis["tf"], bis["cost"], "o", color=OUTER_COLOR, ms=9, mfc="none", mew=2,
            label=f"bisection: $t_f$ = {bis['tf']:.4f}, cost {bis['cost']:.3f}")
    ax.plot(data["tf"], data["cost_total"], "x", color=INNER_COLOR, ms=10, mew=2,
            label=f"global: $t_f$ = {data['tf']:.4f}, cost {data['cost_total']:.3f}")
    ax.set_ylim(*_objective_ylim(cost, [float(bis["cost"]), float(data["cost_total"])]))
    ax.set_xlim(float(data["t0"]), float(tf[-1]))
    ax.set_xlabel("terminal time $t_f$")
    ax.set_ylabel("total cost: optimal value of (P3)")
    ax.set_title(figure_title(data, "Cost versus terminal time", 4, "4.4"))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    return fig


# ----------------------------------------------------------------------------- Fig. 4.3
def figure_bisection(result: Any) -> Figure:
    """Fig. 4.3: minimum cost and terminal time per bisection iteration, with the intervals.

    Parameters
    ----------
    result : mapping or result
        The ``result.json`` dict of a ``time_costly`` solve (its ``bisection`` steps).

    Returns
    -------
    matplotlib.figure.Figure
        Two axes sharing the iteration axis: the cost per iteration (top), ``tf`` with its bisection
        interval as error bars (bottom).
    """
    data = result_dict(result)
    steps = data["bisection"]
    k = np.arange(1, len(steps) + 1)
    tf = np.array([s["tf"] for s in steps], dtype=float)
    cost = np.array([s["cost"] for s in steps], dtype=float)
    lo = np.array([s["interval"][0] for s in steps], dtype=float)
    hi = np.array([s["interval"][1] for s in steps], dtype=float)
    fig = Figure(figsize=(7, 6), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(k, cost, "o-", color=OUTER_COLOR)
    ax1.set_ylabel(r"$J^*(t_f^{(k)}) + \phi(t_f^{(k)} - t_0)$")
    ax1.set_title(figure_title(data, f"Bisection iterations: {len(steps)} iterations", 4, "4.3"))
    ax1.grid(True, alpha=0.3)
    ax2.errorbar(k, tf, yerr=[tf - lo, hi - tf], fmt="o-", color=INNER_COLOR, ecolor="0.4", elinewidth=1.2,
                 capsize=4, label="$t_f^{(k)}$ and bisection interval")
    ax2.set_xlabel("iteration $k$")
    ax2.set_ylabel("terminal time $t_f^{(k)}$")
    ax2.grid(True, alpha=0.3)
    ax2.legend(loc="best", fontsize=9)
    ax2.set_xticks(k if len(k) <= 30 else k[:: max(1, len(k) // 15)])
    return fig


# ----------------------------------------------------------------------------- a free t0
def figure_t0_map(result: Any) -> Figure:
    """A free switching time: the cost map ``J*(t0, tf) + phi`` and ``min over tf`` against ``t0``.

    Parameters
    ----------
    result : mapping or result
        The ``result.json`` dict of a ``time_costly`` solve with ``t0_range`` (``t0_scan``, ``t0_search.map``).

    Returns
    -------
    matplotlib.figure.Figure
        Left: filled contours of the objective over ``(t0, tf)`` on the scanned grid (NaN where (EP2) failed;
        the colour range clipped like Fig. 4.4 since the cost blows up as ``tf -> t0``), the best ``tf`` per
        ``t0`` and the optimum marked.  Right: ``J*(t0) = min over tf`` with the Brent refinements and the optimum.
    """
    data = result_dict(result)
    sc, ts = data["t0_scan"], data["t0_search"]
    t0 = np.asarray(sc["t0"], dtype=float)
    tau = np.asarray(ts["map"]["tau"], dtype=float)
    C = np.array(ts["map"]["cost"], dtype=float)
    TF = t0[:, None] + tau[None, :]
    T0 = np.repeat(t0[:, None], len(tau), axis=1)
    best = float(data["cost_total"])
    finite = C[np.isfinite(C)]
    lo, hi = float(min(np.min(finite), best)), _objective_ylim(finite, [best])[1]
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    ax, ax2 = fig.subplots(1, 2, width_ratios=[1.3, 1])
    levels = np.linspace(lo, hi, 25)
    cs = ax.contourf(T0, TF, np.clip(C, lo, hi), levels=levels, cmap="viridis")
    fig.colorbar(cs, ax=ax, label="total cost of (P)")
    ax.plot(t0, sc["tf"], ".-", color="w", lw=1, ms=4, label="best $t_f$ per $t_0$")
    ax.plot(data["t0"], data["tf"], "x", color=INNER_COLOR, ms=12, mew=3,
            label=f"optimum: $t_0$ = {data['t0']:.4f}, $t_f$ = {data['tf']:.4f}")
    ax.set_xlabel("switching time $t_0$")
    ax.set_ylabel("terminal time $t_f$")
    ax.set_title("Cost over $(t_0, t_f)$ (free switching time)")
    ax.legend(loc="upper left", fontsize=8)
    ref = ts.get("refined", [])
    ax2.plot(t0, sc["cost"], "o-", color="k", ms=4, label="best cost over $t_f$, on the $t_0$ grid")
    if ref:
        ax2.plot([r["t0"] for r in ref], [r["cost"] for r in ref], ".", color=OUTER_COLOR, ms=6,
                 label="refinement (Brent)")
    ax2.plot(data["t0"], best, "x", color=INNER_COLOR, ms=12, mew=3, label=f"optimum, cost {best:.4f}")
    ax2.set_xlabel("switching time $t_0$")
    ax2.set_ylabel("best total cost over $t_f$")
    ax2.set_title("When to enter: " + ("proven" if ts.get("proven") else "global over $t_0$ not proven"))
    ax2.grid(True, alpha=0.3)
    ax2.legend(loc="best", fontsize=8)
    return fig


# ----------------------------------------------------------------------------- all
def figures_time_costly(result: Any) -> dict[str, Figure]:
    """Every Chapter 4 figure of a result, keyed by its PNG file name.

    Parameters
    ----------
    result : mapping or result
        The ``result.json`` dict of a ``time_costly`` solve (or a result with ``to_dict()``).

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        ``fig4_5_trajectory.png``, ``fig4_5_trajectory_3d.png`` (only for p = 3),
        ``fig4_4_objective.png``, ``fig4_3_bisection.png``, ``time_series.png``
        (:func:`twostage.plotting.series.figure_time_costly_series`), in that order, and ``t0_map.png``
        (:func:`figure_t0_map`) for a free switching time.
    """
    data = result_dict(result)
    figs = {FIGURES["trajectory"]: figure_trajectory(data)}
    if len(_position(data, len(data["switching_state"]))) == 3:
        figs[FIGURES["trajectory_3d"]] = figure_trajectory_3d(data)
    figs[FIGURES["objective"]] = figure_objective(data)
    figs[FIGURES["bisection"]] = figure_bisection(data)
    figs[FIGURES["time_series"]] = figure_time_costly_series(data)
    if data.get("t0_range"):
        figs[FIGURES["t0_map"]] = figure_t0_map(data)
    return figs


def plot_time_costly(result: Any, out_dir: str | os.PathLike) -> list[Path]:
    """Write every Chapter 4 figure of ``result`` into ``out_dir`` (created if needed).

    Parameters
    ----------
    result : mapping or result
        As for :func:`figures_time_costly`.
    out_dir : path
        The directory.

    Returns
    -------
    list of Path
        The PNG files written (150 dpi), in the order of :func:`figures_time_costly`.
    """
    return write_figures(figures_time_costly(result), out_dir, DPI)
