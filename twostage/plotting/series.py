"""State and control time series of every solve (matplotlib object API: :class:`~matplotlib.figure.Figure`,
no pyplot, no windows); written as ``time_series.png`` (:data:`FILE`) next to each problem's other figures.

* :func:`figure_time_costly_series` - ``x(t)`` and ``u(t)`` of the optimal time-costly trajectory
  (``result.json`` ``trajectory``): positions, the other states, the controls, the two stages shaded;
* :func:`figure_denied_area_series` - ``x_k`` and ``u_k`` of every trial of one Monte Carlo run of a
  ``denied_area`` solve, one panel per coordinate, the featured trial drawn over the others;
* :func:`figure_quadrotor_series` - positions and attitude (with the attitude commands) over the whole of
  one flight of a ``quadrotor_denied_area`` run, the other flights' positions behind it;
* :func:`featured_flight` - the flight drawn by default.

Every function takes the ``result.json`` dict (or a result whose ``to_dict()`` is that dict); nothing is
written or shown.  Every line holds the recorded values themselves: a state line's y data is the
recorded state coordinate; a control is drawn as a step line (``drawstyle="steps-post"``) whose y data
are the recorded controls followed by the last one repeated (so the last step has a width).
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from twostage.plotting._common import INNER_COLOR, OUTER_COLOR, figure_title, result_dict
from twostage.plotting._geometry import position_of

__all__ = ["FILE", "featured_flight", "figure_denied_area_series", "figure_quadrotor_series",
           "figure_time_costly_series"]

#: PNG file name of the time-series figure of every problem type
FILE = "time_series.png"
OTHER_COLOR = "0.6"


def _state_name(i: int, position: Sequence[int]) -> str:
    return f"$x_{{{i + 1}}}$" + (" (position)" if i in position else "")


def _stages(ax, t_start: float, t_switch: float, t_end: float, *, labels: bool) -> None:
    """Shade the outer (blue) and inner (red) stage and mark the switch."""
    ax.axvspan(t_start, t_switch, color=OUTER_COLOR, alpha=0.05, lw=0, label="outer stage" if labels else None)
    ax.axvspan(t_switch, t_end, color=INNER_COLOR, alpha=0.06, lw=0, label="inner stage" if labels else None)
    ax.axvline(t_switch, color="0.3", ls=":", lw=1.0, label="switch between the stages" if labels else None)


def _steps(ax, t: np.ndarray, u: np.ndarray, **kw):
    """``u[k]`` held on ``[t[k], t[k+1])`` (``len(t) == len(u) + 1``); the y data are ``u`` then ``u[-1]``."""
    return ax.plot(t, np.r_[u, u[-1:]], drawstyle="steps-post", **kw)[0]


def _legend_right(ax, **kw) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, framealpha=0.9, borderaxespad=0.0, **kw)


# ----------------------------------------------------------------------------- time-costly
def figure_time_costly_series(result: Any) -> Figure:
    """``x(t)`` and ``u(t)`` of the optimal two-stage trajectory of a ``time_costly`` solve.

    Parameters
    ----------
    result : mapping or result
        The ``result.json`` dict of a ``time_costly`` solve (its ``trajectory`` ``t``, ``x``, ``u``; ``t0``,
        ``tf``; ``problem_data.position``, default the first ``n // 2`` states).

    Returns
    -------
    matplotlib.figure.Figure
        Axes sharing the time axis: the position coordinates, the other states (when there are any), the
        controls. One line per coordinate, labelled ``$x_i$ (position)``, ``$x_i$``, ``$u_j$``, whose data
        are ``(t, x[:, i-1])`` and ``(t, u[:, j-1])``; the outer stage ``[t[0], t0]`` and the inner stage
        ``[t0, tf]`` shaded.
    """
    data = result_dict(result)
    tr = data["trajectory"]
    t = np.asarray(tr["t"], dtype=float)
    x = np.asarray(tr["x"], dtype=float)
    u = np.asarray(tr["u"], dtype=float)
    pos = position_of(data.get("problem_data") or {}, x.shape[1])
    rest = [i for i in range(x.shape[1]) if i not in pos]
    groups = [("position", pos)] + ([("other states", rest)] if rest else [])
    fig = Figure(figsize=(9, 2.6 * (len(groups) + 1) + 0.6), layout="constrained")
    axes = fig.subplots(len(groups) + 1, 1, sharex=True)
    t0, tf = float(data["t0"]), float(data["tf"])
    for ax, (name, idx) in zip(axes, groups):
        _stages(ax, float(t[0]), t0, tf, labels=ax is axes[0])
        for i in idx:
            ax.plot(t, x[:, i], "-", lw=1.6, label=_state_name(i, pos))
        ax.set_ylabel("position coordinates" if name == "position" else "other state coordinates")
    ax = axes[-1]
    _stages(ax, float(t[0]), t0, tf, labels=False)
    for j in range(u.shape[1]):
        ax.plot(t, u[:, j], "-", lw=1.6, label=f"$u_{{{j + 1}}}$")
    ax.set_ylabel("controls")
    ax.set_xlabel("time $t$")
    for a in axes:
        a.grid(True, alpha=0.3)
        _legend_right(a)
    axes[0].set_title(figure_title(data, f"States and controls of the optimal trajectory (switch at t0 = {t0:g}, "
                                         f"terminal time tf = {tf:.4g})", 4), fontsize=10)
    return fig


# ----------------------------------------------------------------------------- denied area
def _denied_run(data: Mapping, run: int | None) -> tuple[int, int | None]:
    """The run drawn and its featured trial (the ``featured_trial`` when it belongs to the run)."""
    ft = data.get("featured_trial")
    if run is None:
        run = int(ft["run"]) if ft else 0
    index = int(ft["index"]) if ft and int(ft["run"]) == run else None
    return int(run), index


def figure_denied_area_series(data: Mapping, run: int | None = None) -> Figure:
    """``x_k`` and ``u_k`` of every trial of one Monte Carlo run of a ``denied_area`` solve.

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``denied_area`` solve (the trials' ``states`` ``(N + 1, n)`` and
        ``controls`` ``(N, m)``, ``switch_step``; ``problem_data.Ts`` and ``position``).
    run : int, optional
        Index into ``runs``; default the run of ``featured_trial`` (else the first run).

    Returns
    -------
    matplotlib.figure.Figure
        A grid: column one ``x_1 .. x_n``, column two ``u_1 .. u_m``, one panel per coordinate over the time
        ``t = k Ts``. In each panel every trial of the run is a thin grey line (label ``other trials`` on the
        first) and the featured trial (default: the run's first successful one, else its first) is drawn on
        top, split at its switching step ``s``: ``outer stage`` (states ``0..s``, controls ``0..s-1``) and
        ``inner stage`` (states ``s..N``, controls ``s..N-1``).
    """
    data = result_dict(data)
    pd = data["problem_data"]
    k_run, featured = _denied_run(data, run)
    r = data["runs"][k_run]
    trials = [tr for tr in r["trials"] if tr.get("states")]
    if not trials:
        raise ValueError(f"run {k_run} has no recorded trial states")
    if featured is None:
        featured = next((i for i, tr in enumerate(r["trials"]) if tr.get("success") and tr.get("states")),
                        r["trials"].index(trials[0]))
    main = r["trials"][featured]
    n = np.asarray(trials[0]["states"]).shape[1]
    m = np.asarray(trials[0]["controls"]).shape[1] if trials[0].get("controls") else 0
    pos = position_of(pd, n)
    Ts = float(pd["Ts"]) if pd.get("Ts") else 1.0
    unit = "time $t = k\\,T_s$" if pd.get("Ts") else "step $k$"
    fig = Figure(figsize=(12, 1.7 * max(n, m) + 1.2), layout="constrained")
    left, right = fig.subfigures(1, 2) if m else (fig, None)
    columns = [(0, np.atleast_1d(left.subplots(n, 1, sharex=True)), "states")]
    if m:
        columns.append((1, np.atleast_1d(right.subplots(m, 1, sharex=True)), "controls"))
    s = int(main["switch_step"])
    X = np.asarray(main["states"], dtype=float)
    U = np.asarray(main["controls"], dtype=float) if m else np.zeros((0, 0))
    t_main = Ts * np.arange(len(X))
    tag = f"trial {main['index']}"
    others = [tr for tr in trials if tr is not main]
    for col, axes, what in columns:
        for i, ax in enumerate(axes):
            first = i == 0
            for q, tr in enumerate(others):
                Y = np.asarray(tr["states" if col == 0 else "controls"], dtype=float)
                lab = "other trials of this run" if first and q == 0 else None
                if col == 0:
                    ax.plot(Ts * np.arange(len(Y)), Y[:, i], "-", color=OTHER_COLOR, lw=0.6, alpha=0.6, label=lab)
                else:
                    _steps(ax, Ts * np.arange(len(Y) + 1), Y[:, i], color=OTHER_COLOR, lw=0.6, alpha=0.6, label=lab)
            if col == 0:
                ax.plot(t_main[:s + 1], X[:s + 1, i], "-", color=OUTER_COLOR, lw=1.6,
                        label=f"{tag}: outer stage" if first else None)
                ax.plot(t_main[s:], X[s:, i], "-", color=INNER_COLOR, lw=1.6,
                        label=f"{tag}: inner stage" if first else None)
                ax.set_ylabel(_state_name(i, pos))
            else:
                if s > 0:
                    _steps(ax, t_main[:s + 1], U[:s, i], color=OUTER_COLOR, lw=1.6,
                           label=f"{tag}: outer stage" if first else None)
                if s < len(U):
                    _steps(ax, t_main[s:len(U) + 1], U[s:, i], color=INNER_COLOR, lw=1.6,
                           label=f"{tag}: inner stage" if first else None)
                ax.set_ylabel(f"$u_{{{i + 1}}}$")
            ax.axvline(Ts * s, color="0.3", ls=":", lw=1.0, label=f"{tag}: switch at step {s}" if first else None)
            ax.grid(True, alpha=0.3)
            if first:
                ax.legend(loc="best", fontsize=7, framealpha=0.9)
                ax.set_title(what, fontsize=10)
        axes[-1].set_xlabel(unit)
    label = f"{r['controller']['label']} / {r['sampler']}"
    fig.suptitle(figure_title(data, f"States and controls of every trial: {label}, {len(trials)} trials", 5),
                 fontsize=11)
    return fig


# ----------------------------------------------------------------------------- quadrotor
def featured_flight(data: Mapping) -> int:
    """The flight drawn by default in the quadrotor figures.

    Parameters
    ----------
    data : mapping
        The ``result.json`` dict of a ``quadrotor_denied_area`` run.

    Returns
    -------
    int
        Index into ``trials`` of the first flight that switched outside and reached the target, else 0.
    """
    for i, tr in enumerate(data["trials"]):
        if tr["success"] and tr["switch_outside"]:
            return i
    return 0


def figure_quadrotor_series(data: Mapping, index: int | None = None) -> Figure:
    """Positions and attitude over the whole of one flight of a ``quadrotor_denied_area`` run.

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``quadrotor_denied_area`` run (the flights' ``t``, ``positions``,
        ``attitude``, ``attitude_commands``, ``inner_commands``, ``planner.planned_positions``).
    index : int, optional
        The flight (index into ``trials``); default :func:`featured_flight`.

    Returns
    -------
    matplotlib.figure.Figure
        Four axes: ``x`` and ``y`` (m) over time (every flight thin grey, the drawn flight's outer stage,
        inner stage and hold, and the planned trajectory (EP5) of its outer stage), pitch ``phi`` and roll
        ``theta`` (deg): the vehicle's attitude and the applied attitude commands (a step line), with the
        open-loop commands (6.38) of the inner stage.
    """
    data = result_dict(data)
    pd = data["problem_data"]
    i = featured_flight(data) if index is None else int(index)
    tr = data["trials"][i]
    Ts, Ns, N = float(pd["Ts"]), int(pd["Ns"]), int(pd["N"])
    t = np.asarray(tr["t"], dtype=float)
    P = np.asarray(tr["positions"], dtype=float)
    fig = Figure(figsize=(13, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    for c, name in enumerate(("x", "y")):
        ax = axes[c, 0]
        _stages(ax, 0.0, Ns * Ts, N * Ts, labels=c == 0)
        for q, other in enumerate(data["trials"]):
            if q == i:
                continue
            Po = np.asarray(other["positions"], dtype=float)
            ax.plot(np.asarray(other["t"], dtype=float), Po[:, c], "-", color=OTHER_COLOR, lw=0.5, alpha=0.6,
                    label="other flights" if c == 0 and q == (1 if i == 0 else 0) else None)
        plan = np.asarray(tr["planner"]["planned_positions"], dtype=float)
        ax.plot(Ts * np.arange(len(plan)), plan[:, c], "--", color="navy", lw=1.2,
                label="planned outer trajectory (EP5)" if c == 0 else None)
        ax.plot(t[:Ns + 1], P[:Ns + 1, c], "-", color=OUTER_COLOR, lw=1.8,
                label="outer stage: following the plan" if c == 0 else None)
        ax.plot(t[Ns:N + 1], P[Ns:N + 1, c], "-", color=INNER_COLOR, lw=1.8,
                label="inner stage: open loop, no position feedback" if c == 0 else None)
        if len(P) > N + 1:
            ax.plot(t[N:], P[N:, c], "-", color="0.25", lw=1.2, label="hold (position controller)" if c == 0 else None)
        ax.set_ylabel(f"{name} (m)")
    att = np.degrees(np.asarray(tr["attitude"], dtype=float))
    C = np.degrees(np.asarray(tr["attitude_commands"], dtype=float))
    Ui = np.degrees(np.asarray(tr["inner_commands"], dtype=float))
    for c, (name, sym) in enumerate((("pitch", "phi"), ("roll", "theta"))):
        ax = axes[c, 1]
        _stages(ax, 0.0, Ns * Ts, N * Ts, labels=False)
        _steps(ax, Ts * np.arange(len(C) + 1), C[:, c], color="0.45", lw=1.0, ls="--",
               label=f"$\\{sym}_{{des}}$ applied (position controller, then open loop)" if c == 0 else None)
        _steps(ax, Ts * (Ns + np.arange(len(Ui) + 1)), Ui[:, c], color=INNER_COLOR, lw=1.6,
               label=f"$\\{sym}_{{des}}$ open-loop commands (6.38), solution of (P9)" if c == 0 else None)
        ax.plot(t, att[:, c], "-", color=OUTER_COLOR, lw=1.2, label=f"$\\{sym}$ of the vehicle" if c == 0 else None)
        ax.set_ylabel(f"{name} $\\{sym}$ (deg)")
    for a in axes.ravel():
        a.grid(True, alpha=0.3)
    for a in axes[1]:
        a.set_xlabel("t (s)")
    axes[0, 0].legend(loc="best", fontsize=7, framealpha=0.9)
    axes[0, 1].legend(loc="best", fontsize=7, framealpha=0.9)
    ok = "target reached" if tr["success"] and tr["switch_outside"] else "FAILED"
    fig.suptitle(figure_title(data, f"Flight {tr['index']} over time ({ok}): positions and attitude; "
                                    f"switch at {Ns * Ts:g} s, inner stage until {N * Ts:g} s", 6), fontsize=11)
    return fig
