"""Figures of the Section 6.4.7 experiment (matplotlib object API: :class:`~matplotlib.figure.Figure`,
no pyplot, no windows).

Every function takes the ``result.json`` dict of a ``quadrotor_denied_area`` run (or a result whose
``to_dict()`` is that dict) and returns the figure; nothing is written or shown:

* :func:`figure_trajectory` - Fig. 6.11: one flight with the denied (blue) and target (red) circles, the
  start (pentagon), the planned outer trajectory (dashed) with the optimal switching position (circle)
  and planned terminal position (square), the flown outer stage (blue), the actual switching position
  (triangle), the (P9) predicted set of terminal states ``s_N,p + pW`` (red polygon), the open-loop inner
  stage (red), its model prediction (dotted) and the terminal position at ``N`` (asterisk);
* :func:`figure_all_trials` - every flight of the Monte Carlo run, terminal positions coloured by success;
* :func:`figure_terminal_errors` - ``p_N - s_N,p`` of every flight against the PSTS polygon ``pW``
  (does the propagated set cover the realised open-loop errors?);
* :func:`figure_attitude` - Fig. 6.12: the open-loop attitude commands ``(phi_des, theta_des)`` and the
  vehicle's attitude in the inner stage;
* :func:`twostage.plotting.series.figure_quadrotor_series` - positions and attitude over a whole flight;
* :func:`figures_quadrotor_denied_area` - all of them, keyed by their PNG file name (:data:`FIGURES`);
* :func:`plot_quadrotor_denied_area` - writes them into a directory.

The flight drawn in Figs. 6.11/6.12 is :func:`featured_flight` unless an index is given.  Titles cite
the thesis's figure numbers only for the shipped example ``thesis-ch6``.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from twostage.plotting._common import DPI, INNER_COLOR, OUTER_COLOR, PSTS, figure_title, result_dict, write_figures
from twostage.plotting._geometry import areas_of
from twostage.plotting.series import FILE, featured_flight, figure_quadrotor_series

__all__ = ["FIGURES", "featured_flight", "figure_all_trials", "figure_attitude", "figure_terminal_errors",
           "figure_trajectory", "figures_quadrotor_denied_area", "plot_quadrotor_denied_area"]

#: figure -> PNG file name (the keys of :func:`figures_quadrotor_denied_area`)
FIGURES = {
    "trajectory": "fig6_11_trajectory.png",
    "all_trials": "fig6_11_all_trials.png",
    "errors": "fig6_11_terminal_errors.png",
    "attitude": "fig6_12_attitude.png",
    "time_series": FILE,
}
OK_COLOR, FAIL_COLOR = "tab:green", "black"


def _circle(r: float, num: int = 400) -> np.ndarray:
    th = np.linspace(0.0, 2.0 * np.pi, num)
    return r * np.column_stack([np.cos(th), np.sin(th)])


def _draw_areas(ax, pd: Mapping, *, labels: bool = True) -> None:
    area, target = areas_of(pd, p=2)
    e1, e2 = area.boundary(), target.boundary()
    ax.plot(e1[:, 0], e1[:, 1], "-", color=OUTER_COLOR, lw=1.4, label="denied area" if labels else None)
    ax.plot(e2[:, 0], e2[:, 1], "-", color=INNER_COLOR, lw=1.4, label="target area" if labels else None)
    if pd.get("d1_plan") and pd["d1_plan"] > area.radius:
        e3 = _circle(pd["d1_plan"]) + area.center[:2]
        ax.plot(e3[:, 0], e3[:, 1], ":", color=OUTER_COLOR, lw=0.8,
                label="planned switching radius (denied radius + margin)" if labels else None)


def _stages(tr: Mapping, pd: Mapping) -> tuple[np.ndarray, int, int]:
    P = np.asarray(tr["positions"], dtype=float)
    return P, int(pd["Ns"]), int(pd["N"])


def figure_trajectory(data: Mapping, index: int | None = None) -> Figure:
    """Fig. 6.11: one flight with the areas, the plan, the (P9) prediction and its terminal set.

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``quadrotor_denied_area`` run (or a result with ``to_dict()``).
    index : int, optional
        The flight (index into ``trials``); default :func:`featured_flight`.

    Returns
    -------
    matplotlib.figure.Figure
        One axes: the denied and target circles, the planned trajectory (EP5), the flown outer and
        inner stages, the (P9) model prediction and its predicted set of terminal states (a polygon
        patch), the start, switching and terminal markers.
    """
    data = result_dict(data)
    pd = data["problem_data"]
    i = featured_flight(data) if index is None else int(index)
    tr = data["trials"][i]
    P, Ns, N = _stages(tr, pd)
    pl = tr["planner"]
    fig = Figure(figsize=(10.5, 7.0))
    ax = fig.add_subplot(1, 1, 1)
    _draw_areas(ax, pd)
    plan = np.asarray(pl["planned_positions"], dtype=float)
    ax.plot(plan[:, 0], plan[:, 1], "--", color=OUTER_COLOR, lw=1.4, label="planned trajectory (EP5)")
    ax.plot(P[:Ns + 1, 0], P[:Ns + 1, 1], "-", color=OUTER_COLOR, lw=2.0, label="outer stage (flown)")
    ax.plot(P[Ns:N + 1, 0], P[Ns:N + 1, 1], "-", color=INNER_COLOR, lw=2.0, label="inner stage (open loop)")
    if P.shape[0] > N + 1:
        ax.plot(P[N:, 0], P[N:, 1], "-", color="0.5", lw=1.0, label="hold (position controller)")
    pred = np.asarray(tr["predicted_inner_positions"], dtype=float)
    ax.plot(pred[:, 0], pred[:, 1], ":", color=INNER_COLOR, lw=1.2,
            label="(P9) model prediction: inner stage of the planner model")
    sN = tr["p9"]["s_N"]
    if sN is not None:
        V = np.asarray(pd["psts_vertices"], dtype=float) + np.asarray(sN[:2], dtype=float)
        ax.add_patch(Polygon(V, closed=True, fc=INNER_COLOR, ec=INNER_COLOR, alpha=0.15, lw=1.0,
                             label=f"{PSTS} about the (P9) nominal $s_N$: pW_{pd['psts_horizon']}"))
    ax.plot(*P[0], "p", color=OUTER_COLOR, ms=11, label="start")
    ax.plot(*np.asarray(pl["r_Ns"])[:2], "o", mfc="none", mec=OUTER_COLOR, mew=2, ms=10,
            label="optimal switching position")
    ax.plot(*np.asarray(pl["r_N"])[:2], "s", mfc="none", mec=INNER_COLOR, mew=2, ms=9,
            label="planned terminal position (EP5)")
    ax.plot(*P[Ns], "^", color=INNER_COLOR, ms=10, label=f"switch (t = {tr['switch_time']:g} s)")
    ax.plot(*np.asarray(tr["terminal_position"]), "*", color=INNER_COLOR, ms=14,
            label=f"position at t = {pd['terminal_time']:g} s")
    ok = tr["success"] and tr["switch_outside"]
    ax.set_title(figure_title(data, f"Flight {tr['index']}: {'target reached' if ok else 'FAILED'}", 6, "6.11")
                 + f"\nterminal distance to the centre {tr['terminal_distance']:.3f} m, switching radius "
                 f"{tr['switch_radius']:.3f} m", fontsize=10)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8, framealpha=0.85)
    fig.tight_layout()
    return fig


def figure_all_trials(data: Mapping) -> Figure:
    """Every flight: outer (blue) and inner (red) stages, switching and terminal positions.

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``quadrotor_denied_area`` run (or a result with ``to_dict()``).

    Returns
    -------
    matplotlib.figure.Figure
        Two axes: all flights, and the inner stage enlarged.
    """
    data = result_dict(data)
    pd, s = data["problem_data"], data["summary"]
    Ns, N = int(pd["Ns"]), int(pd["N"])
    fig = Figure(figsize=(12.0, 6.0))
    ax, az = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for a in (ax, az):
        _draw_areas(a, pd, labels=a is ax)
    for j, tr in enumerate(data["trials"]):
        P = np.asarray(tr["positions"], dtype=float)
        ok = tr["success"] and tr["switch_outside"]
        lab = j == 0
        for a in (ax, az):
            a.plot(P[:Ns + 1, 0], P[:Ns + 1, 1], "-", color=OUTER_COLOR, lw=0.6, alpha=0.6,
                   label="outer stage" if lab and a is ax else None)
            a.plot(P[Ns:N + 1, 0], P[Ns:N + 1, 1], "-", color=INNER_COLOR, lw=0.6, alpha=0.6,
                   label="inner stage" if lab and a is ax else None)
            a.plot(*P[Ns], "^", color=OUTER_COLOR if tr["switch_outside"] else FAIL_COLOR, ms=4,
                   label="switching position" if lab and a is ax else None)
            a.plot(*P[N], "*", color=OK_COLOR if ok else FAIL_COLOR, ms=7,
                   label=f"position at t = {pd['terminal_time']:g} s" if lab and a is ax else None)
    ax.plot([], [], "*", color=FAIL_COLOR, label="failed (target missed / switched inside)")
    ax.set_title(figure_title(data, f"{s['trials']} flights: target reached {s['targets_reached']}/{s['trials']}, "
                                    f"switched outside {s['switched_outside']}/{s['trials']}", 6), fontsize=10)
    lim = 1.15 * float(pd["d1_plan"])
    az.set_xlim(-lim, lim)
    az.set_ylim(-lim, lim)
    az.set_title("inner stage (enlarged)", fontsize=10)
    for a in (ax, az):
        a.set_xlabel("x (m)")
        a.set_ylabel("y (m)")
        a.set_aspect("equal", adjustable="box" if a is az else "datalim")
        a.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=7, framealpha=0.85)
    fig.tight_layout()
    return fig


def figure_terminal_errors(data: Mapping) -> Figure:
    """``p_N - s_N,p`` of every flight with the PSTS polygon ``pW`` (centred at the origin).

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``quadrotor_denied_area`` run (or a result with ``to_dict()``).

    Returns
    -------
    matplotlib.figure.Figure
        One axes: the polygon ``pW`` and the errors inside (dots) and outside (crosses) it.
    """
    data = result_dict(data)
    pd, s = data["problem_data"], data["summary"]
    V = np.asarray(pd["psts_vertices"], dtype=float)
    E = np.array([np.asarray(tr["terminal_position"]) - np.asarray(tr["p9"]["s_N"][:2])
                  for tr in data["trials"] if tr["p9"]["s_N"] is not None]).reshape(-1, 2)
    inside = np.array([tr["inside_psts"] for tr in data["trials"] if tr["p9"]["s_N"] is not None], dtype=bool)
    fig = Figure(figsize=(6.5, 6.0))
    ax = fig.add_subplot(1, 1, 1)
    ax.add_patch(Polygon(V, closed=True, fc=INNER_COLOR, ec=INNER_COLOR, alpha=0.15, lw=1.0,
                         label=f"{PSTS} pW_{pd['psts_horizon']} ({pd['psts_set']})"))
    if E.size:
        ax.plot(E[inside, 0], E[inside, 1], ".", color=OK_COLOR, ms=6, label="inside the PSTS")
        ax.plot(E[~inside, 0], E[~inside, 1], "x", color=FAIL_COLOR, ms=6, label="outside the PSTS")
        ax.plot([], [], " ", label="(flight's terminal position minus the (P9) nominal $s_N$)")
    ax.plot(0, 0, "+", color="k", ms=10)
    pts = np.vstack([V, E]) if E.size else V
    pad = 0.1 * float(np.ptp(pts, axis=0).max())
    ax.set_xlim(pts[:, 0].min() - pad, pts[:, 0].max() + pad)
    ax.set_ylim(pts[:, 1].min() - pad, pts[:, 1].max() + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x error (m)")
    ax.set_ylabel("y error (m)")
    ax.set_title(figure_title(data, f"Terminal position minus the (P9) nominal $s_N$: "
                                    f"{_pct(s['inside_psts_rate'])} inside the PSTS", 6), fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def _pct(x) -> str:
    return "-" if x is None else f"{100.0 * float(x):.0f} %"


def figure_attitude(data: Mapping, index: int | None = None) -> Figure:
    """Fig. 6.12: commanded and actual pitch ``phi`` and roll ``theta`` around the inner stage.

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``quadrotor_denied_area`` run (or a result with ``to_dict()``).
    index : int, optional
        The flight (index into ``trials``); default :func:`featured_flight`.

    Returns
    -------
    matplotlib.figure.Figure
        Two axes (pitch, roll) over time: the position controller's commands, the open-loop commands
        (6.38) and the vehicle's attitude, in degrees.
    """
    data = result_dict(data)
    pd = data["problem_data"]
    i = featured_flight(data) if index is None else int(index)
    tr = data["trials"][i]
    Ts, Ns, N = float(pd["Ts"]), int(pd["Ns"]), int(pd["N"])
    t = np.asarray(tr["t"], dtype=float)
    att = np.degrees(np.asarray(tr["attitude"], dtype=float))          # (K+1, 2): phi (pitch), theta (roll)
    U = np.degrees(np.asarray(tr["inner_commands"], dtype=float))       # (N-Ns, 2): phi_des, theta_des
    C = np.degrees(np.asarray(tr["attitude_commands"], dtype=float))    # (K, 2): applied, whole flight
    tu = (Ns + np.arange(U.shape[0] + 1)) * Ts
    tc = np.arange(C.shape[0] + 1) * Ts
    lo, hi = (Ns - 10) * Ts, min((N + 10) * Ts, t[-1])
    sel = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    kc = np.arange(C.shape[0])
    before = (kc >= Ns - 10) & (kc < Ns)
    after = (kc >= N) & (kc < N + 10)
    fig = Figure(figsize=(8.0, 6.0))
    names = (("pitch", "phi"), ("roll", "theta"))
    for j, (name, sym) in enumerate(names):
        ax = fig.add_subplot(2, 1, j + 1)
        ax.axvspan(Ns * Ts, N * Ts, color=INNER_COLOR, alpha=0.06, label="inner stage (open loop)")
        for m, lab in ((before, f"{sym}_des (position controller)"), (after, None)):
            if m.any():
                k = kc[m]
                ax.step(tc[np.r_[k, k[-1] + 1]], np.r_[C[k, j], C[k[-1], j]], where="post", color="0.45",
                        lw=1.2, ls="--", label=lab)
        ax.step(tu, np.r_[U[:, j], U[-1, j]], where="post", color=INNER_COLOR, lw=1.6,
                label=f"{sym}_des, open-loop commands (6.38) from (P9)")
        ax.plot(t[sel], att[sel, j], "-", color=OUTER_COLOR, lw=1.2, label=f"{sym} (vehicle)")
        ax.set_ylabel(f"{name} {sym} (deg)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        if j == 1:
            ax.set_xlabel("t (s)")
    fig.suptitle(figure_title(data, f"Flight {tr['index']}: attitude commands and attitude in the inner stage "
                                    f"({Ns * Ts:g} s to {N * Ts:g} s)", 6, "6.12"), fontsize=10)
    fig.tight_layout()
    return fig


def figures_quadrotor_denied_area(data: Mapping) -> dict[str, Figure]:
    """All figures of the run, keyed by their PNG file name.

    Parameters
    ----------
    data : mapping or result
        The ``result.json`` dict of a ``quadrotor_denied_area`` run (or a result with ``to_dict()``).

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        ``fig6_11_trajectory.png``, ``fig6_11_all_trials.png``, ``fig6_11_terminal_errors.png``,
        ``fig6_12_attitude.png``, ``time_series.png``; empty when there is no flight.
    """
    data = result_dict(data)
    if not data.get("trials"):
        return {}
    return {FIGURES["trajectory"]: figure_trajectory(data),
            FIGURES["all_trials"]: figure_all_trials(data),
            FIGURES["errors"]: figure_terminal_errors(data),
            FIGURES["attitude"]: figure_attitude(data),
            FIGURES["time_series"]: figure_quadrotor_series(data)}


def plot_quadrotor_denied_area(data: Mapping, out_dir: str | os.PathLike) -> list[Path]:
    """Write all figures of the run into ``out_dir`` (created if needed).

    Parameters
    ----------
    data : mapping or result
        As for :func:`figures_quadrotor_denied_area`.
    out_dir : path
        The directory.

    Returns
    -------
    list of Path
        The PNG files written (150 dpi), in the order of :func:`figures_quadrotor_denied_area`.
    """
    return write_figures(figures_quadrotor_denied_area(data), out_dir, DPI)
