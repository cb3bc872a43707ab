"""The per-suite figure of ``twostage bench`` (matplotlib object API: :class:`~matplotlib.figure.Figure`, no pyplot).

:func:`figure_suite` draws the median time per call of every contender of one benchmark suite over
its instances; nothing is written or shown.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

__all__ = ["DPI", "figure_suite"]

#: resolution of the ``bench_SUITE.png`` files
DPI = 120


def _field(record: Any, name: str) -> Any:
    return record[name] if isinstance(record, Mapping) else getattr(record, name)


def figure_suite(suite_name: str, records: Sequence[Any], *, description: str = "",
                 instance_labels: Sequence[str] | None = None, instance_name: str = "benchmark instance") -> Figure:
    """Median time per call of each contender over the instances of one suite (log scale).

    Parameters
    ----------
    suite_name : str
        The suite (first part of the title).
    records : sequence of Record or mapping
        One per contender (:class:`twostage.bench.Record`, or its row of ``bench.json``): ``contender``,
        ``per_instance_median_s`` (seconds, one per instance) and ``agrees`` (a contender whose answers
        disagree with the reference is labelled ``(DISAGREES)``).
    description : str
        The suite's description (second part of the title).
    instance_labels : sequence of str, optional
        The x tick labels (the suite's instance labels); default ``0, 1, ...`` (as many as the first record
        has instances).
    instance_name : str
        The x axis label: what the instances are (e.g. ``"initial state of the (P9) instance"``).

    Returns
    -------
    matplotlib.figure.Figure
        One axes: a line per record (milliseconds per call, log scale) over the instances; the legend
        below the axes (outside the data).
    """
    if instance_labels:
        labels = list(instance_labels)
    else:
        n = len(_field(records[0], "per_instance_median_s")) if records else 0
        labels = [str(i) for i in range(n)]
    fig = Figure(figsize=(8, 5.0), layout="constrained")
    ax = fig.add_subplot()
    x = np.arange(len(labels))
    for r in records:
        y = np.array(_field(r, "per_instance_median_s"))
        ax.plot(x, y * 1e3, marker="o", label=_field(r, "contender") + ("" if _field(r, "agrees") else " (DISAGREES)"))
    ax.set_yscale("log")
    ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
    ax.set_xlabel(instance_name)
    ax.set_ylabel("median time per call [ms]")
    ax.set_title(f"{suite_name}: {description}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    return fig
