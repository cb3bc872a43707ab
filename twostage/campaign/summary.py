"""Campaign summaries: success rates per grid cell (random draws and replicates pooled), from the
rows in a campaign directory, and the per-cell table ``twostage sweep`` and ``twostage
sweep-summary`` print.

Without a grid, the first two scalar random parameters are binned (equal-width bins, log-width for
``loguniform``; ``choice`` and small ``integers`` ranges use their values); vector parameters are
pooled.  Rates are over finished trials; a trial with an error counts as not successful.
"""
from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from twostage.campaign.spec import canonical, format_value
from twostage.campaign.store import MANIFEST_FILE, ROWS_FILE, TrialStore, latest_rows
from twostage.definitions import DEFINITIONS
from twostage.errors import ConfigError
from twostage.jsonio import to_jsonable

__all__ = ["Axis", "CampaignSummary", "summarize_campaign", "format_summary"]


@dataclass
class Axis:
    """A summary axis: ``name``, category ``labels`` and ``of(params) -> index or None``."""

    name: str
    labels: list
    of: Callable[[Mapping], int | None]
    binned: bool = False


def _grid_axis(name: str, values: list) -> Axis:
    index = {canonical(v): i for i, v in enumerate(values)}
    return Axis(name, [format_value(v) for v in values], lambda p, _n=name: index.get(canonical(p.get(_n))))


def _binned_axis(name: str, dist: Mapping, bins: int) -> Axis | None:
    (kind, args), = dist.items()
    if kind == "choice":
        return _grid_axis(name, list(args))
    lo, hi = args
    if isinstance(lo, list):
        return None
    if kind == "integers" and hi - lo + 1 <= bins:
        return _grid_axis(name, list(range(lo, hi + 1)))
    if kind == "loguniform":
        edges = np.geomspace(lo, hi, bins + 1)
    else:
        edges = np.linspace(lo, hi, bins + 1)
    labels = [f"[{edges[i]:.3g}, {edges[i + 1]:.3g}{']' if i == bins - 1 else ')'}" for i in range(bins)]

    def of(p, _n=name, _e=edges):
        x = p.get(_n)
        if not isinstance(x, (int, float)) or isinstance(x, bool):
            return None
        return int(min(max(np.searchsorted(_e, x, side="right") - 1, 0), bins - 1))

    return Axis(name, labels, of, binned=True)


@dataclass
class CampaignSummary:
    """The rates per group of a campaign directory (:func:`summarize_campaign`).

    Attributes
    ----------
    directory : Path
        The campaign directory.
    manifest : dict
        Its ``campaign.json``.
    axes : list of Axis
        The grouping axes (the other parameters are pooled).
    groups : list of dict
        One per combination of axis labels that has planned trials, in axis order: ``index`` (label
        index per axis), ``labels`` (axis name -> label), ``planned``/``finished`` trials, ``success``
        (count), ``success_rate`` (switched outside the denied area and reached the target),
        ``near_boundary_rate`` (the thesis's criterion: near the boundary and the target),
        ``proper_switch_rate``, ``target_rate`` (over finished trials; NaN
        when none finished), ``errors``, ``cost_median`` (over trials without an error),
        ``solve_ms_median`` (of the rows' per-step medians), ``wall_s_median``.
    total : dict
        The same statistics over all groups.
    notes : list of str
        Remarks for the reader (a truncated last line ignored, pooled parameters, rows outside the spec).
    available : list of str
        Every axis name the campaign offers (``axes`` may pick among them).
    """

    directory: Path
    manifest: dict
    axes: list
    groups: list
    total: dict
    notes: list = field(default_factory=list)
    available: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """``{"directory", "axes" (names), "groups", "total", "notes"}`` (JSON-able; NaN -> None): what
        ``twostage sweep-summary --json`` writes."""
        return to_jsonable({"directory": str(self.directory), "axes": [a.name for a in self.axes],
                            "groups": self.groups, "total": self.total, "notes": self.notes})


def _stats_of(rows: Sequence[Mapping], planned: int) -> dict:
    n = len(rows)
    ok = [r for r in rows if r.get("error") is None]

    def rate(key):
        return sum(bool(r.get(key)) for r in rows) / n if n else math.nan

    def med(key, source=ok):
        vals = [r[key] for r in source if isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool)]
        return float(np.median(vals)) if vals else math.nan

    return {"planned": planned, "finished": n, "success": sum(bool(r.get("success")) for r in rows),
            "success_rate": rate("success"), "near_boundary_rate": rate("near_boundary"),
            "proper_switch_rate": rate("proper_switch"),
            "target_rate": rate("target_reached"), "errors": n - len(ok), "cost_median": med("cost"),
            "solve_ms_median": med("solve_ms_median"), "wall_s_median": med("wall_s", rows)}


def summarize_campaign(directory: str | os.PathLike, *, axes: Sequence[str] | None = None,
                       bins: int = 4) -> CampaignSummary:
    """Success rates per grid cell of the campaign in ``directory`` (rows: the last one per trial).

    Parameters
    ----------
    directory : str or os.PathLike
        A campaign directory (written by :func:`twostage.campaign.run_campaign`).
    axes : sequence of str, optional
        The grouping axes, in order (the others are pooled). Default: the grid parameters; without a
        grid, the first two scalar random parameters.
    bins : int
        Bins per random parameter without a grid: equal-width (log-width for ``loguniform``).

    Returns
    -------
    CampaignSummary
        Rates are over finished trials; a trial with an error counts as not successful.
    """
    store = TrialStore(directory)
    manifest = store.read_manifest()
    if manifest is None:
        raise ConfigError(f"DIR: {store.dir} holds no campaign (no {MANIFEST_FILE}; run 'twostage sweep' first)")
    rows = list(latest_rows(store.read_rows()).values())
    notes = []
    if store.dropped_partial:
        notes.append(f"ignored a truncated last line in {ROWS_FILE}")
    bins = int(bins)
    if bins < 1:
        raise ConfigError(f"bins: must be at least 1, got {bins}")
    all_axes: dict[str, Axis] = {k: _grid_axis(k, v) for k, v in (manifest.get("grid") or {}).items()}
    if not all_axes:
        for k, d in (manifest.get("random") or {}).items():
            ax = _binned_axis(k, d, bins)
            if ax is not None:
                all_axes[k] = ax
            else:
                notes.append(f"{k}: a vector parameter; pooled (not an axis)")
    if axes is not None:
        unknown = [a for a in axes if a not in all_axes]
        if unknown:
            raise ConfigError(f"axis {unknown[0]!r}: not a campaign axis (axes: {', '.join(all_axes) or 'none'})")
        chosen = [all_axes[a] for a in dict.fromkeys(axes)]
    elif manifest.get("grid"):
        chosen = list(all_axes.values())
    else:                                   # random draws: the first two parameters (others pooled)
        chosen = list(all_axes.values())[:2]
        if len(all_axes) > 2:
            notes.append(f"pooled over {', '.join(list(all_axes)[2:])} (pick the axes with --x/--y)")
    replicates = int(manifest.get("replicates", 1))
    planned: dict[tuple, int] = {}
    cell_group: dict[int, tuple] = {}
    for c in manifest["cells"]:
        g = tuple(ax.of(c["params"]) for ax in chosen)
        cell_group[int(c["cell"])] = g
        planned[g] = planned.get(g, 0) + replicates
    by_group: dict[tuple, list] = {}
    extra = 0
    for r in rows:
        g = cell_group.get(int(r["cell"]))
        if g is None or int(r["replicate"]) >= replicates:
            extra += 1
            continue
        by_group.setdefault(g, []).append(r)
    if extra:
        notes.append(f"{extra} stored row(s) outside the current spec (more replicates earlier) are left out")
    groups = []
    for combo in itertools.product(*[range(len(ax.labels)) for ax in chosen]):
        if combo not in planned:
            continue
        st = _stats_of(by_group.get(combo, []), planned[combo])
        st["index"] = list(combo)
        st["labels"] = {ax.name: ax.labels[i] for ax, i in zip(chosen, combo)}
        groups.append(st)
    counted = [r for g in by_group.values() for r in g]
    total = _stats_of(counted, sum(planned.values()))
    return CampaignSummary(store.dir, manifest, chosen, groups, total, notes, list(all_axes))


def _pct(x: float) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.1f}%"


def _num(x: float, fmt: str = ".4g") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, fmt)


#: The rate columns of the table, labelled and defined by :data:`twostage.definitions.DEFINITIONS`.
_RATE_COLUMNS = ("success", "near_boundary", "proper_switch", "target_reached")


def format_summary(s: CampaignSummary | Mapping) -> str:
    """The per-cell table (one line per group, then the total when there are several groups).

    Columns: trials (finished/planned), ``success`` (outside + target), ``near+tgt`` (the thesis's
    near-boundary criterion with the target, ``near_boundary_rate``), ``proper`` (near the boundary),
    ``target``, errors, the median cost and the median solve time.

    Parameters
    ----------
    s : CampaignSummary or mapping
        A summary, or its :meth:`CampaignSummary.to_dict` (``axes`` as names; rates may be None).

    Returns
    -------
    str
        The table, without a final newline.
    """
    if isinstance(s, CampaignSummary):
        names, groups, total = [ax.name for ax in s.axes], s.groups, s.total
    else:
        names, groups, total = list(s["axes"]), s["groups"], s["total"]
    widths = [max([len(n)] + [len(g["labels"][n]) for g in groups]) for n in names]
    head = "  ".join(f"{n:<{w}}" for n, w in zip(names, widths))
    cols = (f"{'trials':>9} " + " ".join(f"{DEFINITIONS[k].label:>8}" for k in _RATE_COLUMNS)
            + f" {'errors':>6} {'cost med':>9} {'solve ms':>9}")
    lines = [(head + "  " if head else "") + cols]
    lines.append("-" * len(lines[0]))

    def line(lbl: str, st: dict) -> str:
        tr = f"{st['finished']}/{st['planned']}"
        rates = " ".join(f"{_pct(st.get(DEFINITIONS[k].rate)):>8}" for k in _RATE_COLUMNS)
        return (f"{lbl}{tr:>9} {rates} {st['errors']:>6} {_num(st['cost_median']):>9} "
                f"{_num(st['solve_ms_median'], '.3g'):>9}")

    for g in groups:
        lbl = "  ".join(f"{g['labels'][n]:<{w}}" for n, w in zip(names, widths))
        lines.append(line(lbl + "  " if lbl else "", g))
    if len(groups) > 1 or not names:
        width = len(head) + 2 if head else 0
        lines.append(line(f"{'all':<{width}}", total))
    return "\n".join(lines)
