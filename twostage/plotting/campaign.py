"""The heat map of a campaign summary (matplotlib object API: :class:`~matplotlib.figure.Figure`, no pyplot).

:func:`figure_heatmap` draws a rate of :func:`twostage.campaign.summary.summarize_campaign`'s groups
over two axes of the summary, one panel per combination of the other axes; nothing is written or shown.
"""
from __future__ import annotations

import itertools
import math
from typing import Any, Mapping

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from twostage.errors import ConfigError

__all__ = ["DPI", "HEATMAP_METRICS", "figure_heatmap"]

#: rates a heat map can show: metric name -> key of a group's statistics
HEATMAP_METRICS = {"success": "success_rate", "proper_switch": "proper_switch_rate", "target_reached": "target_rate"}
#: resolution of the heat map PNG files (``twostage sweep`` / ``sweep-summary``)
DPI = 120


def _pct(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.1f}%"


def _axes_of(summary: Any) -> tuple[list[str], dict[str, list[str]], list, dict]:
    """``names``, ``labels`` per axis, ``groups`` and ``total`` of a summary object or its ``to_dict()``."""
    if isinstance(summary, Mapping):
        names = list(summary["axes"])
        groups, total = summary["groups"], summary["total"]
        labels: dict[str, list[str]] = {}
        for k, n in enumerate(names):
            found = {g["index"][k]: g["labels"][n] for g in groups}
            labels[n] = [found.get(i, "") for i in range(max(found, default=-1) + 1)]
        return names, labels, groups, total
    names = [ax.name for ax in summary.axes]
    return names, {ax.name: list(ax.labels) for ax in summary.axes}, summary.groups, summary.total


def figure_heatmap(summary: Any, *, x: str | None = None, y: str | None = None, metric: str = "success",
                   max_panels: int = 24) -> Figure:
    """Heat map of a rate over two axes of a campaign summary.

    Each cell is annotated with the rate and ``successes/finished`` (for ``success``; otherwise
    ``round(rate * finished)/finished``); grey: nothing finished yet (``-`` and ``0/planned``).

    Parameters
    ----------
    summary : CampaignSummary or mapping
        A :class:`~twostage.campaign.summary.CampaignSummary` (its ``axes``, ``groups``, ``total``), or
        its ``to_dict()`` (axis labels then come from the groups).
    x, y : str, optional
        The axes drawn as columns and rows; default: the first two axes not given. The remaining axes
        make one panel per combination of their labels.
    metric : {"success", "proper_switch", "target_reached"}
        The rate drawn.
    max_panels : int
        More panels than this is a ConfigError (pick other ``x``/``y``).

    Returns
    -------
    matplotlib.figure.Figure
        One image axes per panel (values: the rate per cell, NaN where nothing finished; rows ``y``,
        columns ``x``), unused grid cells switched off, a colour bar.

    Raises
    ------
    ConfigError
        Unknown metric or axis, ``x == y``, or too many panels (the message names ``--metric``,
        ``--x`` or ``--y``, the options of ``twostage sweep-summary``).
    """
    if metric not in HEATMAP_METRICS:
        raise ConfigError(f"--metric: must be one of {', '.join(HEATMAP_METRICS)}, got {metric!r}")
    names, labels, groups, tot = _axes_of(summary)
    for opt, val in (("--x", x), ("--y", y)):
        if val is not None and val not in names:
            raise ConfigError(f"{opt}: {val!r} is not an axis of this summary (axes: {', '.join(names) or 'none'})")
    if x is not None and x == y:
        raise ConfigError("--y: must differ from --x")
    rest = [n for n in names if n not in (x, y)]
    if x is None and rest:
        x = rest.pop(0)
    if y is None and rest:
        y = rest.pop(0)
    pos = {n: i for i, n in enumerate(names)}
    facets = list(itertools.product(*[range(len(labels[n])) for n in rest]))
    if len(facets) > max_panels:
        raise ConfigError(f"--x/--y: {len(facets)} panels for the other axes ({', '.join(rest)}); pick the two "
                          "axes to draw with --x and --y among fewer cells, or summarize fewer axes")
    key = HEATMAP_METRICS[metric]
    xl = labels[x] if x else [""]
    yl = labels[y] if y else [""]
    ncols = min(len(facets), 3)
    nrows = math.ceil(len(facets) / ncols)
    fw = max(3.2, 0.9 * len(xl) + 1.8)
    fh = max(2.4, 0.6 * len(yl) + 1.4)
    fig = Figure(figsize=(fw * ncols + 1.0, fh * nrows + 0.6), layout="constrained")
    axs = fig.subplots(nrows, ncols, squeeze=False)
    cmap = matplotlib.colormaps["RdYlGn"].with_extremes(bad="#d0d0d0")
    im = None
    count_key = {"success": "success", "proper_switch": None, "target_reached": None}[metric]
    for k, facet in enumerate(facets):
        a = axs[k // ncols][k % ncols]
        Z = np.full((len(yl), len(xl)), np.nan)
        text = [["" for _ in xl] for _ in yl]
        for g in groups:
            idx = g["index"]
            if any(idx[pos[n]] != facet[j] for j, n in enumerate(rest)):
                continue
            ix = idx[pos[x]] if x else 0
            iy = idx[pos[y]] if y else 0
            val = g[key]
            if g["finished"]:
                Z[iy, ix] = val
                hits = g["success"] if count_key else round(val * g["finished"])
                text[iy][ix] = f"{100 * val:.0f}%\n{hits}/{g['finished']}"
            else:
                text[iy][ix] = f"-\n0/{g['planned']}"
        im = a.imshow(np.ma.masked_invalid(Z), cmap=cmap, vmin=0.0, vmax=1.0, origin="lower", aspect="auto")
        for iy in range(len(yl)):
            for ix in range(len(xl)):
                a.text(ix, iy, text[iy][ix], ha="center", va="center", fontsize=8)
        a.set_xticks(range(len(xl)), xl, fontsize=8, rotation=30 if max(map(len, xl)) > 6 else 0)
        a.set_yticks(range(len(yl)), yl, fontsize=8)
        a.set_xlabel(x or "")
        a.set_ylabel(y or "")
        title = ", ".join(f"{n}={labels[n][facet[j]]}" for j, n in enumerate(rest))
        if title:
            a.set_title(title, fontsize=9)
    for k in range(len(facets), nrows * ncols):
        axs[k // ncols][k % ncols].axis("off")
    fig.suptitle(f"{metric.replace('_', ' ')} rate per cell ({tot['finished']}/{tot['planned']} trials finished, "
                 f"{_pct(tot[key])} overall)", fontsize=10)
    if im is not None:
        fig.colorbar(im, ax=axs.ravel().tolist(), shrink=0.85, label=f"{metric.replace('_', ' ')} rate")
    return fig
