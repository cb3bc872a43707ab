"""Figures of Chapter 2 (matplotlib object API: :class:`~matplotlib.figure.Figure`, no pyplot, no windows).

The figures need the analysed trajectories, which ``result.json`` does not hold: they take the
analysis (:class:`twostage.bat.analysis.BatAnalysis`, or the :class:`~twostage.bat.study.BatResult`
holding it) and return figures; nothing is written or shown.

* :func:`figure_radius` - Fig. 2.4 for one denied-area radius: horizontal projection of the
  smoothed trajectories, the denied ball and the 0.1 m target ball (centred on the target,
  drawn at the origin), entry points (diamonds) and target points (stars);
* :func:`figure_comparison` - one successful trial beside the optimal inner stage (Ch. 4/5
  machinery in 3-D): top view, side view and the distance between the paths;
* :func:`figures_bat` - all of them, keyed by their PNG file name (:func:`radius_figure_name`,
  :func:`comparison_figure_name`);
* :func:`plot_bat` - writes them into a directory (130 dpi).

Every figure of a synthetic data set says so in its title.
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from matplotlib.figure import Figure

from twostage.plotting._common import write_figures

__all__ = ["DPI", "comparison_figure_name", "figure_comparison", "figure_radius", "figures_bat", "plot_bat",
           "radius_figure_name"]

DENIED_COLOR = "tab:blue"
TARGET_COLOR = "tab:green"
BAT_COLOR = "tab:red"
OPTIMAL_COLOR = "k"
#: resolution of the PNG files of Chapter 2
DPI = 130


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text)


def radius_figure_name(radius: float) -> str:
    """The file name of Fig. 2.4 for the denied-area ``radius`` (m): ``fig2_4_radius_{radius:g}m.png``."""
    return f"fig2_4_radius_{radius:g}m.png"


def comparison_figure_name(trial_id: str) -> str:
    """The file name of a trial's optimal comparison: ``comparison_{id}.png`` (unsafe characters -> ``_``)."""
    return f"comparison_{_safe(trial_id)}.png"


def _circle(ax, r: float, **kw) -> None:
    th = np.linspace(0, 2 * np.pi, 361)
    ax.plot(r * np.cos(th), r * np.sin(th), **kw)


def _disc(ax, r: float, color: str, alpha: float, label: str) -> None:
    th = np.linspace(0, 2 * np.pi, 361)
    ax.fill(r * np.cos(th), r * np.sin(th), color=color, alpha=alpha, lw=0, label=label)


def _tag(synthetic: bool) -> str:
    return " - SYNTHETIC data" if synthetic else ""


def figure_radius(analysis: Any, radius: float) -> Figure:
    """Fig. 2.4 for the trials of one denied-area radius (x-y projection relative to the target).

    Parameters
    ----------
    analysis : BatAnalysis
        The analysed data set (its ``trials`` and ``synthetic`` flag).
    radius : float
        The denied-area radius (m); the trials of that radius are drawn.

    Returns
    -------
    matplotlib.figure.Figure
        One axes: the denied and target discs, each trial's smoothed path relative to its target
        (successful ones coloured, the others dotted grey), entry points (diamonds) and target points
        (stars).
    """
    trials = [tr for tr in analysis.trials if abs(tr.spec.radius - radius) < 1e-9]
    fig = Figure(figsize=(7.5, 7), layout="constrained")
    ax = fig.add_subplot()
    _disc(ax, radius, DENIED_COLOR, 0.08, f"denied area (ball of {radius:g} m)")
    _circle(ax, radius, color=DENIED_COLOR, lw=1.2, ls="--")
    _disc(ax, 0.1, TARGET_COLOR, 0.6, "target area (ball of 0.1 m)")
    colors = iter(["tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan",
                   "tab:gray", "darkred", "navy"] * 10)
    first_fail = True
    for tr in trials:
        rel = tr.smooth - tr.spec.target
        if tr.success:
            c = next(colors)
            ax.plot(rel[:, 0], rel[:, 1], "-", color=c, lw=1.8, label=f"{tr.spec.id} ({tr.spec.condition})")
        else:
            c = "0.55"
            ax.plot(rel[:, 0], rel[:, 1], ":", color=c, lw=1.0,
                    label="unsuccessful trials" if first_fail else None)
            first_fail = False
        if tr.entry is not None:
            e = tr.entry.position - tr.spec.target
            ax.plot(e[0], e[1], "D", color=c, mec="k", ms=7, zorder=5)
        if tr.target_point is not None:
            p = tr.target_point.position - tr.spec.target
            ax.plot(p[0], p[1], "*", color=c, mec="k", ms=13, zorder=6)
    ax.plot([], [], "D", color="w", mec="k", label="entry point (denied-area boundary)")
    ax.plot([], [], "*", color="w", mec="k", ms=11, label="target point (target-area boundary)")
    n_ok = sum(tr.success for tr in trials)
    ax.set_title(f"Denied area radius {radius:g} m: {n_ok}/{len(trials)} successful (cf. thesis Fig. 2.4)"
                 f"{_tag(analysis.synthetic)}", fontsize=10)
    lim = max(1.25 * radius, *(float(np.max(np.abs(tr.smooth[:, :2] - tr.spec.target[:2]))) for tr in trials)) \
        if trials else 1.25 * radius
    lim = min(lim, 4.0 * radius)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("x - x_target (m)")
    ax.set_ylabel("y - y_target (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=7, framealpha=0.9)
    return fig


def figure_comparison(trial: Any, *, synthetic: bool = False) -> Figure:
    """A successful trial's path beside the optimal inner stage from its entry state.

    Parameters
    ----------
    trial : TrialAnalysis
        An analysed trial with an optimal ``comparison`` (ValueError otherwise).
    synthetic : bool
        Say "SYNTHETIC data" in the title.

    Returns
    -------
    matplotlib.figure.Figure
        Three axes: top view (x-y), side view (x-z), and the distance between the paths over the
        normalised time.
    """
    cmp = trial.comparison
    if cmp is None:
        raise ValueError(f"trial {trial.spec.id}: no optimal comparison to plot")
    tgt = trial.spec.target
    R = trial.spec.radius
    rel_all = trial.smooth - tgt
    inner = trial.inner_path()[1] - tgt
    opt = cmp.solution.states_at(np.linspace(0, cmp.solution.duration, 201))[:, :3] - tgt
    e = trial.entry.position - tgt
    p = trial.target_point.position - tgt
    rf = cmp.solution.rf[:3] - tgt
    fig = Figure(figsize=(13, 5.2), layout="constrained")
    axs = fig.subplots(1, 3)
    for ax, (i, j), name in ((axs[0], (0, 1), "top view (x-y)"), (axs[1], (0, 2), "side view (x-z)")):
        _disc(ax, R, DENIED_COLOR, 0.08, f"denied area ({R:g} m)")
        _circle(ax, R, color=DENIED_COLOR, lw=1.0, ls="--")
        _disc(ax, 0.1, TARGET_COLOR, 0.6, "target area (0.1 m)")
        ax.plot(rel_all[:, i], rel_all[:, j], ":", color=BAT_COLOR, lw=0.9, alpha=0.6, label="bat, whole recording")
        ax.plot(inner[:, i], inner[:, j], "-", color=BAT_COLOR, lw=2, label="bat inside the denied area")
        ax.plot(opt[:, i], opt[:, j], "--", color=OPTIMAL_COLOR, lw=1.8, label="optimal inner stage (P1), 3-D")
        ax.plot(e[i], e[j], "D", color=BAT_COLOR, mec="k", ms=7, label="entry point")
        ax.plot(p[i], p[j], "*", color=BAT_COLOR, mec="k", ms=13, label="bat target point")
        ax.plot(rf[i], rf[j], "^", color=OPTIMAL_COLOR, ms=7, label="optimal end point")
        pts = np.vstack([inner[:, [i, j]], opt[:, [i, j]], [[-0.1, -0.1], [0.1, 0.1]]])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        mid, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) + 0.12 * R
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_aspect("equal")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("x - x_target (m)")
        ax.set_ylabel(("y" if j == 1 else "z") + " - " + ("y" if j == 1 else "z") + "_target (m)")
        ax.grid(True, alpha=0.3)
    handles, labels = axs[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8, frameon=False)
    ax = axs[2]
    ax.plot(cmp.s, 100 * cmp.distance, "-", color=OPTIMAL_COLOR, lw=1.8)
    ax.axhline(100 * cmp.mean_distance, color="0.4", ls="--", lw=1, label=f"mean {100 * cmp.mean_distance:.1f} cm")
    ax.axhline(100 * cmp.hausdorff, color="tab:purple", ls=":", lw=1.2, label=f"Hausdorff {100 * cmp.hausdorff:.1f} cm")
    ax.set_xlabel("normalised time s = (t - t_entry) / duration")
    ax.set_ylabel("distance bat - optimal (cm)")
    ax.set_title(f"max {100 * cmp.max_distance:.1f} cm over {cmp.solution.duration:.3f} s", fontsize=10)
    ax.set_xlim(0, 1)
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(f"Trial {trial.spec.id} (radius {R:g} m, speaker {trial.spec.condition}): bat versus the "
                 f"minimum-effort inner stage from its entry state{_tag(synthetic)}", fontsize=11)
    return fig


def _analysis(analysis_or_result: Any) -> Any:
    if isinstance(analysis_or_result, Mapping):
        raise TypeError("the bat figures need the analysed trajectories, which result.json does not hold: pass "
                        "the BatAnalysis (or the result of twostage.analyze_bat)")
    return getattr(analysis_or_result, "analysis", analysis_or_result)


def figures_bat(analysis: Any) -> dict[str, Figure]:
    """Fig. 2.4 per radius and one comparison figure per successful trial, keyed by PNG file name.

    Parameters
    ----------
    analysis : BatAnalysis or BatResult
        The analysed data set, or the result holding it (its ``analysis``).

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        ``fig2_4_radius_{r}m.png`` per row of Table 2.1 (``analysis.table``), then
        ``comparison_{trial id}.png`` per trial with an optimal comparison.
    """
    analysis = _analysis(analysis)
    figs = {radius_figure_name(row.radius): figure_radius(analysis, row.radius) for row in analysis.table}
    for tr in analysis.trials:
        if tr.comparison is not None:
            figs[comparison_figure_name(tr.spec.id)] = figure_comparison(tr, synthetic=analysis.synthetic)
    return figs


def plot_bat(analysis: Any, out_dir: str | os.PathLike) -> list[Path]:
    """Write the figures of :func:`figures_bat` into ``out_dir`` (created if needed).

    Parameters
    ----------
    analysis : BatAnalysis or BatResult
        As for :func:`figures_bat`.
    out_dir : path
        The directory.

    Returns
    -------
    list of Path
        The PNG files written (130 dpi), in the order of :func:`figures_bat`.
    """
    return write_figures(figures_bat(analysis), out_dir, DPI)
