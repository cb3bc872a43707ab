"""Figures of Chapter 4 (matplotlib object API: :class:`~matplotlib.figure.Figure`, no pyplot, no windows).

Every function takes the dict of ``result.json`` written by ``twostage solve`` for a ``time_costly``
configuration (which carries the problem data under ``problem_data``), or a result whose
``to_dict()`` is that dict, and returns the figure; nothing is written or shown.

* :func:`figure_trajectory` - Fig. 4.5, the trajectory in the position plane;
* :func:`figure_trajectory_3d` - the same in 3-D axes (position dimension p = 3);
* :func:`figure_objective` - Fig. 4.4, ``J*(tf) + phi(tf - t0)`` over the scan;
* :func:`figure_bisection` - Fig. 4.3, cost and terminal time per bisection iteration;
* :func:`figures_time_costly` - all that apply, keyed by their PNG file name (:data:`FIGURES`);
* :func:`plot_time_costly` - writes them into a directory.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from matplotlib.figure import Figure

from twostage.plotting._common import DPI, INNER_COLOR, OUTER_COLOR, result_dict, write_figures

__all__ = ["FIGURES", "ellipse_points", "figure_bisection", "figure_objective", "figure_trajectory",
           "figure_trajectory_3d", "figures_time_costly", "plot_time_costly", "projected_shape"]

#: figure -> PNG file name (the keys of :func:`figures_time_costly`)
FIGURES = {
    "trajectory": "fig4_5_trajectory.png",
    "trajectory_3d": "fig4_5_trajectory_3d.png",
    "objective": "fig4_4_objective.png",
    "bisection": "fig4_3_bisection.png",
}


# ----------------------------------------------------------------------------- data access
def _areas(data: Mapping) -> tuple[np.ndarray, float, float]:
    pd = data.get("problem_data")
    if not isinstance(pd, Mapping) or not {"D_p", "d1", "d2"} <= set(pd):
        raise ValueError("result has no problem_data (D_p, d1, d2): pass the result.json written by "
                         "'twostage solve' (or the result of twostage.solve)")
    return np.asarray(pd["D_p"], dtype=float), float(pd["d1"]), float(pd["d2"])


def _trajectory(data: Mapping) -> tuple[np.ndarray, np.ndarray, float, int]:
    """``t``, positions ``(k, p)``, ``t0`` and ``p`` from the trajectory of a result dict."""
    t = np.asarray(data["trajectory"]["t"], dtype=float)
    x = np.asarray(data["trajectory"]["x"], dtype=float)
    p = x.shape[1] // 2
    return t, x[:, :p], float(data["t0"]), p


def _split(t: np.ndarray, t0: float) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks of the outer (``t <= t0``) and inner (``t >= t0``) arcs; both hold the switch."""
    eps = 1e-9 * max(1.0, abs(t0))
    return t <= t0 + eps, t >= t0 - eps


def ellipse_points(D: np.ndarray, d: float, num: int = 400) -> np.ndarray:
    """Points of the ellipse ``{z : z^T D z = d^2}``.

    Parameters
    ----------
    D : (2, 2) array
        Symmetric positive definite shape matrix.
    d : float
        Level (the ellipse's "radius" in the ``D``-norm).
    num : int
        Number of points (the first and last coincide).

    Returns
    -------
    (num, 2) array
        The points, counter-clockwise.
    """
    w, V = np.linalg.eigh(0.5 * (D + D.T))
    theta = np.linspace(0.0, 2 * np.pi, num)
    circle = np.vstack([np.cos(theta), np.sin(theta)])
    return (d * V @ (circle / np.sqrt(w)[:, None])).T


def projected_shape(D_p: np.ndarray) -> np.ndarray:
    """Shape matrix of the x-y projection (shadow) of ``{z : z^T D_p z <= d^2}``.

    The ellipsoid is ``{z : z^T E^-1 z <= d^2}`` with ``E = D_p^-1``; its projection onto
    the first two coordinates is the ellipse with shape ``(E[:2, :2])^-1``.

    Parameters
    ----------
    D_p : (2, 2) or (3, 3) array
        Symmetric positive definite shape matrix of the area.

    Returns
    -------
    (2, 2) array
        ``D_p`` itself for p = 2, the shadow's shape for p = 3.
    """
    if D_p.shape == (2, 2):
        return D_p
    return np.linalg.inv(np.linalg.inv(D_p)[:2, :2])


# ----------------------------------------------------------------------------- Fig. 4.5
def _draw_plane(ax, data: Mapping) -> None:
    D_p, d1, d2 = _areas(data)
    t, xp, t0, p = _trajectory(data)
    shape = projected_shape(D_p)
    outer, inner = _split(t, t0)
    e1, e2 = ellipse_points(shape, d1), ellipse_points(shape, d2)
    suffix = " (x-y projection)" if p == 3 else ""
    ax.plot(e1[:, 0], e1[:, 1], "--", color=OUTER_COLOR, lw=1.2, label=f"time-costly area boundary{suffix}")
    ax.plot(e2[:, 0], e2[:, 1], ":", color=INNER_COLOR, lw=1.6, label=f"target area boundary{suffix}")
    ax.plot(xp[outer, 0], xp[outer, 1], "-", color=OUTER_COLOR, lw=2, label="outer stage")
    ax.plot(xp[inner, 0], xp[inner, 1], "-", color=INNER_COLOR, lw=2, label="inner stage")
    sw = np.asarray(data["switching_state"], dtype=float)[:2]
    tf_state = np.asarray(data["terminal_state"], dtype=float)[:2]
    ax.plot(*xp[0, :2], "o", color=OUTER_COLOR, ms=8, label="initial position")
    ax.plot(*sw, "s", color=OUTER_COLOR, ms=8, label=f"switching position (t0 = {t0:g})")
    ax.plot(*tf_state, "^", color=INNER_COLOR, ms=9, label=f"terminal position (tf = {data['tf']:.4g})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("$x_1$ (position)")
    ax.set_ylabel("$x_2$ (position)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8, framealpha=0.9)


def figure_trajectory(result: Any) -> Figure:
    """Fig. 4.5: optimal trajectory in the position plane with the two area boundaries.

    Outer arc blue, inner arc red; time-costly boundary dashed, target boundary dotted
    (ellipses from ``D_p``, ``d1``, ``d2``); initial position a circle, switching
    position a square, terminal position a triangle. For p = 3 the x-y projection is
    drawn (the boundaries are the shadows of the ellipsoids).

    Parameters
    ----------
    result : mapping or result
        The ``result.json`` dict of a ``time_costly`` solve (or a result with ``to_dict()``).

    Returns
    -------
    matplotlib.figure.Figure
        One axes; its lines, in order: the two boundaries, the outer and inner arcs, then the
        initial, switching and terminal markers.
    """
    data = result_dict(result)
    fig = Figure(figsize=(7, 6.5), layout="constrained")
    ax = fig.add_subplot()
    _draw_plane(ax, data)
    ax.set_title("Optimal two-stage trajectory (cf. thesis Fig. 4.5)")
    return fig


def _ellipsoid_mesh(D_p: np.ndarray, d: float, nu: int = 40, nv: int = 20) -> tuple[np.ndarray, ...]:
    """``X, Y, Z`` mesh of the ellipsoid ``{z : z^T D_p z = d^2}`` (3x3 PD ``D_p``)."""
    w, V = np.linalg.eigh(0.5 * (D_p + D_p.T))
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, nu), np.linspace(0, np.pi, nv))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)])  # (3, nv, nu)
    xyz = d * np.einsum("ij,jkl->ikl", V / np.sqrt(w)[None, :], sphere)
    return xyz[0], xyz[1], xyz[2]


def _draw_ellipsoid(ax, D_p: np.ndarray, d: float, color: str, style: str, alpha: float) -> None:
    X, Y, Z = _ellipsoid_mesh(D_p, d)
    ax.plot_surface(X, Y, Z, color=color, alpha=alpha, linewidth=0, shade=False)
    ax.plot_wireframe(X, Y, Z, color=color, rcount=7, ccount=12, linewidth=0.5, linestyle=style, alpha=0.45)


def figure_trajectory_3d(result: Any) -> Figure:
    """Fig. 4.5 in 3-D axes (p = 3): trajectory and the two ellipsoids, equal axis scales.

    Parameters
    ----------
    result : mapping or result
        The ``result.json`` dict of a ``time_costly`` solve with a 3-D position.

    Returns
    -------
    matplotlib.figure.Figure
        One 3-D axes: the two ellipsoids (surface and wireframe), the outer and inner arcs, the markers.
    """
    data = result_dict(result)
    D_p, d1, d2 = _areas(data)
    t, xp, t0, p = _trajectory(data)
    if p != 3:
        raise ValueError(f"figure_trajectory_3d needs a 3-D position (p = 3), got p = {p}")
    outer, inner = _split(t, t0)
    fig = Figure(figsize=(8, 7), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    _draw_ellipsoid(ax, D_p, d1, OUTER_COLOR, "--", 0.06)
    _draw_ellipsoid(ax, D_p, d2, INNER_COLOR, ":", 0.25)
    ax.plot(*xp[outer].T, "-", color=OUTER_COLOR, lw=2.2, label="outer stage")
    ax.plot(*xp[inner].T, "-", color=INNER_COLOR, lw=2.2, label="inner stage")
    sw = np.asarray(data["switching_state"], dtype=float)[:3]
    tf_state = np.asarray(data["terminal_state"], dtype=float)[:3]
    ax.scatter(*xp[0], marker="o", color=OUTER_COLOR, s=50, label="initial position", depthshade=False)
    ax.scatter(*sw, marker="s", color=OUTER_COLOR, s=50, label=f"switching position (t0 = {t0:g})",
               depthshade=False)
    ax.scatter(*tf_state, marker="^", color=INNER_COLOR, s=60, label=f"terminal position (tf = {data['tf']:.4g})",
               depthshade=False)
    ax.plot([], [], "--", color=OUTER_COLOR, lw=0.8, label="time-costly area boundary")
    ax.plot([], [], ":", color=INNER_COLOR, lw=1.2, label="target area boundary")
    # equal scales: axis ranges cover the trajectory and the time-costly ellipsoid's bounding box
    half = d1 * np.sqrt(np.diag(np.linalg.inv(D_p)))
    lo, hi = np.minimum(xp.min(axis=0), -half), np.maximum(xp.max(axis=0), half)
    pad = 0.05 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    ax.set_zlabel("$x_3$")
    ax.set_title("Optimal two-stage trajectory in 3-D (cf. thesis Fig. 4.5)")
    ax.legend(loc="upper left", fontsize=8)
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
    ax.plot(tf, cost, "-", color="k", lw=1.5, label=r"$J^*(t_f) + \phi(t_f - t_0)$ (scan)")
    ax.plot(bis["tf"], bis["cost"], "o", color=OUTER_COLOR, ms=9, mfc="none", mew=2,
            label=f"bisection: $t_f$ = {bis['tf']:.4f}, cost {bis['cost']:.3f}")
    ax.plot(data["tf"], data["cost_total"], "x", color=INNER_COLOR, ms=10, mew=2,
            label=f"global: $t_f$ = {data['tf']:.4f}, cost {data['cost_total']:.3f}")
    ax.set_ylim(*_objective_ylim(cost, [float(bis["cost"]), float(data["cost_total"])]))
    ax.set_xlim(float(data["t0"]), float(tf[-1]))
    ax.set_xlabel("terminal time $t_f$")
    ax.set_ylabel("optimal value of (P3)")
    ax.set_title("Cost versus terminal time (cf. thesis Fig. 4.4)")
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
    ax1.set_title(f"Bisection iterations (cf. thesis Fig. 4.3): {len(steps)} iterations")
    ax1.grid(True, alpha=0.3)
    ax2.errorbar(k, tf, yerr=[tf - lo, hi - tf], fmt="o-", color=INNER_COLOR, ecolor="0.4", elinewidth=1.2,
                 capsize=4, label="$t_f^{(k)}$ and bisection interval")
    ax2.set_xlabel("iteration $k$")
    ax2.set_ylabel("terminal time $t_f^{(k)}$")
    ax2.grid(True, alpha=0.3)
    ax2.legend(loc="best", fontsize=9)
    ax2.set_xticks(k if len(k) <= 30 else k[:: max(1, len(k) // 15)])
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
        ``fig4_4_objective.png``, ``fig4_3_bisection.png``, in that order.
    """
    data = result_dict(result)
    figs = {FIGURES["trajectory"]: figure_trajectory(data)}
    if len(data["switching_state"]) // 2 == 3:
        figs[FIGURES["trajectory_3d"]] = figure_trajectory_3d(data)
    figs[FIGURES["objective"]] = figure_objective(data)
    figs[FIGURES["bisection"]] = figure_bisection(data)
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
