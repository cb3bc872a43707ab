"""Figures: every plotting module returns ``{file name: Figure}`` built from real results, the axes
hold the result's data, and ``plot_*(data, dir)`` writes exactly those files at the documented dpi.

The Chapter 4-6 results are the embedded examples' ``result.json`` saved in ``tests/data/examples``
(what ``twostage solve --example NAME`` writes, minus timing keys); the bat analysis is run on a small
data set written here; the campaign summary and the bench records are written by hand.
"""
from __future__ import annotations

import ast
import copy
import json
import re
import struct
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from twostage import ConfigError
from twostage.bat.analysis import analyze_dataset
from twostage.bat.dataset import load_dataset
from twostage.bench import Record
from twostage.plotting import bat as pbat
from twostage.plotting import denied as pden
from twostage.plotting import quadrotor as pquad
from twostage.plotting import series as pser
from twostage.plotting import timecostly as ptc
from twostage.plotting.bench import figure_suite
from twostage.plotting._common import PSSS, problem_name
from twostage.plotting.campaign import figure_heatmap

EXAMPLES = Path(__file__).parent / "data" / "examples"
PLOTTING = Path(__file__).resolve().parents[1] / "twostage" / "plotting"


def example_result(name: str) -> dict:
    return json.loads((EXAMPLES / f"{name}.json").read_text())["files"]["result.json"]


@pytest.fixture(scope="module")
def ch4():
    return example_result("thesis-ch4")


@pytest.fixture(scope="module")
def ch5():
    return example_result("thesis-ch5")


@pytest.fixture(scope="module")
def ch6():
    return example_result("thesis-ch6")


# ----------------------------------------------------------------------------- helpers
def line(ax, label: str):
    """The one line of ``ax`` labelled ``label``."""
    found = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(found) == 1, (label, [ln.get_label() for ln in ax.get_lines()])
    return found[0]


def xy(ln) -> np.ndarray:
    return np.column_stack([ln.get_xdata(), ln.get_ydata()]).astype(float)


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def written(figs: dict, out: Path, dpi: int) -> tuple[list, list, list]:
    """What ``out`` should hold for ``figs`` and what it holds: ``(names, files in out, (name, expected px,
    written px) per file)``."""
    sizes = [(p.name, tuple(int(round(v * dpi)) for v in figs[p.name].get_size_inches()), png_size(p))
             for p in sorted(out.iterdir()) if p.name in figs]
    return list(figs), sorted(p.name for p in out.iterdir()), sizes


def on_ellipse(points: np.ndarray, D: np.ndarray, d: float) -> bool:
    return np.allclose(np.einsum("ij,jk,ik->i", points, D, points), d**2, rtol=1e-9)


def extent_along_axes(points: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Largest extent of ``points`` along each eigenvector of ``D`` (the semi-axes of a drawn ellipse)."""
    _, V = np.linalg.eigh(D)
    return np.abs(points @ V).max(axis=0)


SKEWED = [[1.5, 0.4], [0.4, 0.7]]


def with_shape(data: dict, D, p: int | None = None) -> dict:
    """``data`` (a copy) whose concentric areas have shape ``D`` (``D_p`` and ``area``/``target``) and, for
    ``p`` given, the position ``x[0:p]``."""
    data = copy.deepcopy(data)
    pd = data["problem_data"]
    D = np.asarray(D, dtype=float)
    pd["D_p"] = D.tolist()
    for key, radius in (("area", pd["d1"]), ("target", pd["d2"])):
        pd[key] = {"shape": D.tolist(), "radius": radius, "center": [0.0] * len(D)}
    if p is not None:
        pd["position"] = list(range(p))
    return data


# ----------------------------------------------------------------------------- Chapter 4
def test_time_costly_figures(ch4):
    figs = ptc.figures_time_costly(ch4)
    assert list(figs) == ["fig4_5_trajectory.png", "fig4_4_objective.png", "fig4_3_bisection.png", "time_series.png"]
    assert all(isinstance(f, Figure) for f in figs.values())
    # Fig. 4.5: the two arcs are the trajectory's positions, split at t0 (both hold the switching point)
    ax, = figs["fig4_5_trajectory.png"].axes
    t = np.asarray(ch4["trajectory"]["t"])
    x = np.asarray(ch4["trajectory"]["x"])[:, :2]
    outer, inner = xy(line(ax, "outer stage")), xy(line(ax, "inner stage"))
    k = len(outer)
    assert np.array_equal(outer, x[:k]) and np.array_equal(inner, x[k - 1:])
    assert t[k - 1] == pytest.approx(ch4["t0"])
    assert np.allclose(outer[-1], ch4["switching_state"][:2]) and np.allclose(inner[-1], ch4["terminal_state"][:2])
    pd = ch4["problem_data"]
    D = np.asarray(pd["D_p"])
    assert on_ellipse(xy(line(ax, "target area boundary")), D, pd["d2"])
    assert on_ellipse(xy(line(ax, "time-costly area boundary")), D, pd["d1"])
    # Fig. 4.4: the scan and the two optima
    ax, = figs["fig4_4_objective.png"].axes
    scan = ch4["global_search"]["scan"]
    curve = xy(ax.get_lines()[0])
    assert np.array_equal(curve, np.column_stack([scan["tf"], scan["cost"]]))
    bis = ch4["bisection_result"]
    assert np.array_equal(xy(ax.get_lines()[1]), [[bis["tf"], bis["cost"]]])
    assert np.array_equal(xy(ax.get_lines()[2]), [[ch4["tf"], ch4["cost_total"]]])
    # Fig. 4.3: one point per bisection step
    ax1, ax2 = figs["fig4_3_bisection.png"].axes
    steps = ch4["bisection"]
    assert np.array_equal(ax1.get_lines()[0].get_ydata(), [s["cost"] for s in steps])
    assert np.array_equal(ax2.get_lines()[0].get_ydata(), [s["tf"] for s in steps])


def test_time_costly_target_ellipse_follows_D_p(ch4):
    """A skewed D_p: the drawn target boundary is {z : z' D_p z = d2^2}, semi-axes d2 / sqrt(eig)."""
    data = with_shape(ch4, SKEWED)
    ax, = ptc.figure_trajectory(data).axes
    pts = xy(line(ax, "target area boundary"))
    D, d2 = np.asarray(SKEWED), data["problem_data"]["d2"]
    assert on_ellipse(pts, D, d2)
    assert np.allclose(extent_along_axes(pts, D), d2 / np.sqrt(np.linalg.eigvalsh(D)), rtol=1e-4)


def test_time_costly_3d_shadow_and_axes(ch4):
    """p = 3: the plane figure draws the x-y shadow of the ellipsoids, the 3-D figure the trajectory."""
    data = copy.deepcopy(ch4)
    x = np.asarray(data["trajectory"]["x"])
    z = np.linspace(1.0, 0.0, len(x))[:, None]
    x3 = np.hstack([x[:, :2], z, x[:, 2:], -np.ones_like(z)])
    data["trajectory"]["x"] = x3.tolist()
    i0 = int(np.argmin(np.abs(np.asarray(data["trajectory"]["t"]) - data["t0"])))
    data["switching_state"], data["terminal_state"] = x3[i0].tolist(), x3[-1].tolist()
    D = np.array([[1.5, 0.2, 0.3], [0.2, 0.8, 0.1], [0.3, 0.1, 2.0]])
    data = with_shape(data, D, p=3)
    figs = ptc.figures_time_costly(data)
    assert list(figs) == ["fig4_5_trajectory.png", "fig4_5_trajectory_3d.png", "fig4_4_objective.png",
                          "fig4_3_bisection.png", "time_series.png"]
    ax, = figs["fig4_5_trajectory.png"].axes
    pts = xy(line(ax, "target area boundary (x-y projection)"))
    # support of the shadow in direction e_1: max x over {z' D z <= d^2} = d sqrt((D^-1)_11)
    d2, Dinv = data["problem_data"]["d2"], np.linalg.inv(D)
    assert pts[:, 0].max() == pytest.approx(d2 * np.sqrt(Dinv[0, 0]), rel=1e-4)
    assert pts[:, 1].max() == pytest.approx(d2 * np.sqrt(Dinv[1, 1]), rel=1e-4)
    ax3, = figs["fig4_5_trajectory_3d.png"].axes
    outer, inner = line(ax3, "outer stage"), line(ax3, "inner stage")
    drawn = np.vstack([np.column_stack(outer.get_data_3d()), np.column_stack(inner.get_data_3d())[1:]])
    assert np.array_equal(drawn, x3[:, :3])
    with pytest.raises(ValueError, match="p = 3"):
        ptc.figure_trajectory_3d(ch4)


def test_time_costly_needs_problem_data(ch4):
    data = {k: v for k, v in ch4.items() if k != "problem_data"}
    with pytest.raises(ValueError, match="no problem_data"):
        ptc.figures_time_costly(data)


def test_plot_time_costly_writes_the_figures(ch4, tmp_path):
    out = tmp_path / "new" / "dir"
    paths = ptc.plot_time_costly(ch4, out)
    names, files, sizes = written(ptc.figures_time_costly(ch4), out, dpi=150)
    assert [p.name for p in paths] == names and all(p.parent == out for p in paths)   # in order, in out
    assert files == sorted(names)                                                # and nothing else
    assert all(want == got for _, want, got in sizes) and len(sizes) == len(names), sizes


# ----------------------------------------------------------------------------- Chapter 5
CH5_NAMES = ["fig5_5_trial.png", "fig5_6_plans.png", "fig5_7_ns_cost.png", "fig5_8_all_trials.png",
             "fig5_1_nominal.png", "fig5_9_rule_comparison.png", "time_series.png"]


def test_denied_area_figures(ch5):
    figs = pden.figures_denied_area(ch5)
    assert list(figs) == CH5_NAMES
    assert all(isinstance(f, Figure) for f in figs.values())
    ft = ch5["featured_trial"]
    tr = ch5["runs"][ft["run"]]["trials"][ft["index"]]
    X, s = np.asarray(tr["states"])[:, :2], tr["switch_step"]
    pd = ch5["problem_data"]
    # Fig. 5.5: the featured trial's stages, split at its switching step; the areas
    ax, = figs["fig5_5_trial.png"].axes
    assert np.array_equal(xy(line(ax, pden.OUTER_MPC)), X[:s + 1])
    assert np.array_equal(xy(line(ax, pden.INNER_OPEN)), X[s:])
    assert np.array_equal(xy(line(ax, f"switching position (step {s})")), X[s:s + 1])
    assert on_ellipse(xy(line(ax, "target area")), np.asarray(pd["D_p"]), pd["d2"])
    assert on_ellipse(xy(line(ax, "denied area")), np.asarray(pd["D_p"]), pd["d1"])
    # Fig. 5.7: N_s* and the cost of each feasible plan
    plans = [pl for pl in ft["plans"] if pl["Ns_star"] is not None]
    ax1, ax2 = figs["fig5_7_ns_cost.png"].axes
    assert np.array_equal(xy(ax1.get_lines()[0]), [[pl["j"], pl["Ns_star"]] for pl in plans])
    assert np.array_equal(xy(ax2.get_lines()[0]), [[pl["j"], pl["cost"]] for pl in plans])
    # Fig. 5.8: one panel per sampler of the primary controller
    primary = ch5["runs"][0]["controller"]["label"]
    n_primary = sum(r["controller"]["label"] == primary for r in ch5["runs"])
    assert len(figs["fig5_8_all_trials.png"].axes) == n_primary
    # Fig. 5.1: one row of three axes per nominal run; (A) holds the switching positions
    nominal = [r for r in ch5["runs"] if r["controller"]["type"] == "nominal"]
    axes = figs["fig5_1_nominal.png"].axes
    assert len(axes) == 3 * len(nominal)
    S = np.array([np.asarray(t["states"])[t["switch_step"], :2] for t in nominal[0]["trials"]])
    outside = np.array([t["switched_outside"] for t in nominal[0]["trials"]])
    ok = [ln for ln in axes[1].get_lines() if ln.get_label().startswith("outside the denied area")]
    assert len(ok) == 1 and np.array_equal(xy(ok[0]), S[outside])
    # rule comparison: two columns per sampler plus the Fig. 5.9 row
    assert len(figs["fig5_9_rule_comparison.png"].axes) == 2 * 2 + 2


def test_denied_area_ellipse_follows_D_p(ch5):
    data = with_shape(ch5, SKEWED)
    ax, = pden.figure_trial(data).axes
    pts, D, d2 = xy(line(ax, "target area")), np.asarray(SKEWED), data["problem_data"]["d2"]
    assert on_ellipse(pts, D, d2)
    assert np.allclose(extent_along_axes(pts, D), d2 / np.sqrt(np.linalg.eigvalsh(D)), rtol=1e-4)


def test_denied_area_figures_that_apply(ch5):
    """Without a featured trial, nominal runs or both switching rules, those figures are left out."""
    data = copy.deepcopy(ch5)
    data["runs"] = [r for r in data["runs"] if r["controller"].get("switch_rule") == "planned"]
    data["featured_trial"] = None
    data["rule_comparison"] = None
    assert list(pden.figures_denied_area(data)) == ["fig5_8_all_trials.png", "time_series.png"]
    with pytest.raises(ValueError, match="nominal"):
        pden.figure_nominal(data)
    with pytest.raises(ValueError, match="both switching rules"):
        pden.figure_rule_comparison(data)


def test_plot_denied_area_writes_the_figures(ch5, tmp_path):
    paths = pden.plot_denied_area(ch5, tmp_path)
    names, files, sizes = written(pden.figures_denied_area(ch5), tmp_path, dpi=150)
    assert [p.name for p in paths] == names and all(p.parent == tmp_path for p in paths)   # in order, in tmp_path
    assert files == sorted(names)                                                # and nothing else
    assert all(want == got for _, want, got in sizes) and len(sizes) == len(names), sizes


# ----------------------------------------------------------------------------- Chapter 6
CH6_NAMES = ["fig6_11_trajectory.png", "fig6_11_all_trials.png", "fig6_11_terminal_errors.png",
             "fig6_12_attitude.png", "time_series.png"]


def test_quadrotor_figures(ch6):
    figs = pquad.figures_quadrotor_denied_area(ch6)
    assert list(figs) == CH6_NAMES
    assert all(isinstance(f, Figure) for f in figs.values())
    pd = ch6["problem_data"]
    Ns, N = pd["Ns"], pd["N"]
    i = pquad.featured_flight(ch6)
    tr = ch6["trials"][i]
    assert tr["success"] and tr["switch_outside"]
    assert all(not (t["success"] and t["switch_outside"]) for t in ch6["trials"][:i])
    P = np.asarray(tr["positions"])
    # Fig. 6.11: flown stages, plan, prediction and the areas (circles of radius d1, d2)
    ax, = figs["fig6_11_trajectory.png"].axes
    assert np.array_equal(xy(line(ax, "outer stage (flown)")), P[:Ns + 1])
    assert np.array_equal(xy(line(ax, "inner stage (open loop)")), P[Ns:N + 1])
    assert np.array_equal(xy(line(ax, "planned trajectory (EP5)")), tr["planner"]["planned_positions"])
    assert np.array_equal(xy(line(ax, "(P9) model prediction: inner stage of the planner model")),
                          tr["predicted_inner_positions"])
    assert np.allclose(np.linalg.norm(xy(line(ax, "target area")), axis=1), pd["d2"], rtol=1e-12)
    assert np.allclose(np.linalg.norm(xy(line(ax, "denied area")), axis=1), pd["d1"], rtol=1e-12)
    # the predicted set of terminal states: the PSTS polygon moved to s_N
    poly, = ax.patches
    V = np.asarray(pd["psts_vertices"]) + np.asarray(tr["p9"]["s_N"][:2])
    assert np.allclose(poly.get_xy()[:len(V)], V)
    # all flights: two panels, each flight's stages drawn in both
    for panel in figs["fig6_11_all_trials.png"].axes:
        drawn = [xy(ln) for ln in panel.get_lines() if ln.get_linewidth() == 0.6]   # the stages of each flight
        assert len(drawn) == 2 * len(ch6["trials"])
        for k, t in enumerate(ch6["trials"]):
            P_k = np.asarray(t["positions"])
            assert np.array_equal(drawn[2 * k], P_k[:Ns + 1]) and np.array_equal(drawn[2 * k + 1], P_k[Ns:N + 1])
    # terminal errors: p_N - s_N against pW
    ax, = figs["fig6_11_terminal_errors.png"].axes
    E = np.array([np.asarray(t["terminal_position"]) - np.asarray(t["p9"]["s_N"][:2]) for t in ch6["trials"]])
    inside = np.array([t["inside_psts"] for t in ch6["trials"]])
    assert np.allclose(xy(line(ax, "inside the PSTS")), E[inside])
    # Fig. 6.12: the vehicle's attitude in degrees around the inner stage
    ax_phi, ax_theta = figs["fig6_12_attitude.png"].axes
    t = np.asarray(tr["t"])
    att = np.degrees(np.asarray(tr["attitude"]))
    sel = (t >= (Ns - 10) * pd["Ts"] - 1e-9) & (t <= min((N + 10) * pd["Ts"], t[-1]) + 1e-9)
    assert np.allclose(line(ax_phi, "phi (vehicle)").get_ydata(), att[sel, 0])
    assert np.allclose(line(ax_theta, "theta (vehicle)").get_ydata(), att[sel, 1])


def test_quadrotor_no_flights(ch6):
    assert pquad.figures_quadrotor_denied_area({**ch6, "trials": []}) == {}


def test_plot_quadrotor_writes_the_figures(ch6, tmp_path):
    paths = pquad.plot_quadrotor_denied_area(ch6, tmp_path)
    names, files, sizes = written(pquad.figures_quadrotor_denied_area(ch6), tmp_path, dpi=150)
    assert [p.name for p in paths] == names and all(p.parent == tmp_path for p in paths)   # in order, in tmp_path
    assert files == sorted(names)                                                # and nothing else
    assert all(want == got for _, want, got in sizes) and len(sizes) == len(names), sizes


# ----------------------------------------------------------------------------- Chapter 2
DT = 1.0 / 200.0
TARGET = np.array([0.3, -0.2, 1.0])
BAT_TRIALS = [("hit", 0.5, True, 0.02), ("miss", 0.5, False, 0.3), ("far", 1.0, True, 0.04)]


@pytest.fixture(scope="module")
def bat_analysis(tmp_path_factory):
    """Straight flights past the target (offset < 0.1 m: successful), two radii."""
    d = tmp_path_factory.mktemp("bat")
    lines = ["trial,radius,speaker,target_x,target_y,target_z"]
    t = np.arange(0.0, 1.0, DT)
    for tid, radius, speaker, offset in BAT_TRIALS:
        lines.append(f"{tid},{radius},{'plays' if speaker else 'silent'},{TARGET[0]},{TARGET[1]},{TARGET[2]}")
        xyz = TARGET + np.column_stack([2.0 - 3.0 * t, np.full_like(t, offset), np.zeros_like(t)])
        rows = ["t,x,y,z"] + [f"{a:.6f},{b:.6f},{c:.6f},{e:.6f}" for a, (b, c, e) in zip(t, xyz)]
        (d / f"{tid}.csv").write_text("\n".join(rows) + "\n")
    (d / "trials.csv").write_text("\n".join(lines) + "\n")
    return analyze_dataset(load_dataset(d))


def test_bat_figures(bat_analysis):
    figs = pbat.figures_bat(bat_analysis)
    assert list(figs) == ["fig2_4_radius_0.5m.png", "fig2_4_radius_1m.png", "comparison_hit.png",
                          "comparison_far.png"]
    assert all(isinstance(f, Figure) for f in figs.values())
    by_id = {tr.spec.id: tr for tr in bat_analysis.trials}
    ax, = figs["fig2_4_radius_0.5m.png"].axes
    hit = by_id["hit"]
    assert np.array_equal(xy(line(ax, f"hit ({hit.spec.condition})")), (hit.smooth - hit.spec.target)[:, :2])
    assert np.array_equal(xy(line(ax, "unsuccessful trials")), (by_id["miss"].smooth - TARGET)[:, :2])
    denied, target = ax.patches[:2]      # the two discs drawn by ax.fill
    assert np.allclose(np.linalg.norm(denied.get_xy(), axis=1), 0.5)
    assert np.allclose(np.linalg.norm(target.get_xy(), axis=1), 0.1)
    assert "SYNTHETIC" not in ax.get_title()
    # the comparison: bat inside the denied area, the optimal inner stage, the distance in cm
    top, side, dist = figs["comparison_hit.png"].axes
    inner = hit.inner_path()[1] - TARGET
    assert np.array_equal(xy(line(top, "bat inside the denied area")), inner[:, [0, 1]])
    assert np.array_equal(xy(line(side, "bat inside the denied area")), inner[:, [0, 2]])
    cmp = hit.comparison
    assert np.array_equal(xy(dist.get_lines()[0]), np.column_stack([cmp.s, 100 * cmp.distance]))
    assert pbat.figures_bat(SimpleNamespace(analysis=bat_analysis)).keys() == figs.keys()


def test_bat_figures_need_the_analysis(bat_analysis):
    with pytest.raises(TypeError, match="result.json does not hold"):
        pbat.figures_bat(bat_analysis.to_dict())


def test_plot_bat_writes_the_figures(bat_analysis, tmp_path):
    paths = pbat.plot_bat(bat_analysis, tmp_path)
    names, files, sizes = written(pbat.figures_bat(bat_analysis), tmp_path, dpi=130)
    assert [p.name for p in paths] == names and all(p.parent == tmp_path for p in paths)   # in order, in tmp_path
    assert files == sorted(names)                                                # and nothing else
    assert all(want == got for _, want, got in sizes) and len(sizes) == len(names), sizes


# ----------------------------------------------------------------------------- campaign heat map
def _group(index, labels, planned, finished, success, proper, target):
    rate = (lambda k: k / finished) if finished else (lambda k: float("nan"))
    return {"index": list(index), "labels": labels, "planned": planned, "finished": finished, "success": success,
            "success_rate": rate(success), "proper_switch_rate": rate(proper), "target_rate": rate(target)}


def hand_summary(third_axis: bool = False):
    """box (2 labels) x d2 (2 labels) [x seed (2 labels)]; the cell (box=0.1, d2=2.5) has nothing finished."""
    axes = [SimpleNamespace(name="box", labels=["0.05", "0.1"]), SimpleNamespace(name="d2", labels=["2", "2.5"])]
    if third_axis:
        axes.append(SimpleNamespace(name="seed", labels=["a", "b"]))
    groups = []
    for ib, b in enumerate(["0.05", "0.1"]):
        for i2, d2 in enumerate(["2", "2.5"]):
            for i3, sd in enumerate(["a", "b"] if third_axis else [None]):
                idx = [ib, i2] + ([i3] if third_axis else [])
                labels = {"box": b, "d2": d2, **({"seed": sd} if third_axis else {})}
                finished = 0 if (ib, i2) == (1, 1) else 4
                success = (ib + 2 * i2 + (i3 if third_axis else 0)) % 5 if finished else 0
                groups.append(_group(idx, labels, 4, finished, success, min(success + 1, finished), success))
    fin = sum(g["finished"] for g in groups)
    succ = sum(g["success"] for g in groups)
    total = {"planned": 4 * len(groups), "finished": fin, "success": succ, "success_rate": succ / fin,
             "proper_switch_rate": 0.5, "target_rate": succ / fin}
    return SimpleNamespace(axes=axes, groups=groups, total=total)


def _as_dict(s) -> dict:
    """What CampaignSummary.to_dict() gives: axis names only, NaN -> None."""
    def nan_none(g):
        return {k: (None if isinstance(v, float) and v != v else v) for k, v in g.items()}
    return {"axes": [a.name for a in s.axes], "groups": [nan_none(g) for g in s.groups], "total": s.total}


def test_heatmap_cells_hold_the_rates():
    s = hand_summary()
    fig = figure_heatmap(s)
    assert isinstance(fig, Figure)
    ax = fig.axes[0]                      # then the colour bar
    im, = ax.get_images()
    Z = im.get_array()
    expected = np.full((2, 2), np.nan)    # rows d2 (y), columns box (x)
    for g in s.groups:
        if g["finished"]:
            expected[g["index"][1], g["index"][0]] = g["success"] / g["finished"]
    assert np.array_equal(Z.mask, np.isnan(expected))
    assert np.allclose(Z.filled(np.nan)[~np.isnan(expected)], expected[~np.isnan(expected)])
    texts = {(round(t.get_position()[0]), round(t.get_position()[1])): t.get_text() for t in ax.texts}
    g00 = s.groups[0]
    assert texts[(0, 0)] == f"{100 * g00['success'] / 4:.0f}%\n{g00['success']}/4"
    assert texts[(1, 1)] == "-\n0/4"
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0.05", "0.1"] and ax.get_xlabel() == "box"
    assert [t.get_text() for t in ax.get_yticklabels()] == ["2", "2.5"] and ax.get_ylabel() == "d2"
    # the summary's to_dict() draws the same cells
    Zd = figure_heatmap(_as_dict(s)).axes[0].get_images()[0].get_array()
    assert np.array_equal(Zd.mask, Z.mask) and np.array_equal(Zd.filled(-1), Z.filled(-1))
    # swapped axes, another metric
    Zt = figure_heatmap(s, x="d2", y="box", metric="proper_switch").axes[0].get_images()[0].get_array()
    g = s.groups[1]                       # box 0.05, d2 2.5
    assert Zt[0, 1] == pytest.approx(g["proper_switch_rate"])


def test_heatmap_panels_and_errors():
    s = hand_summary(third_axis=True)
    fig = figure_heatmap(s, x="box", y="d2")
    panels = [a for a in fig.axes if a.get_images()]
    assert [a.get_title() for a in panels] == ["seed=a", "seed=b"]
    with pytest.raises(ConfigError, match=r"^--metric: must be one of success, proper_switch, target_reached"):
        figure_heatmap(s, metric="cost")
    with pytest.raises(ConfigError, match=r"^--x: 'foo' is not an axis of this summary"):
        figure_heatmap(s, x="foo")
    with pytest.raises(ConfigError, match=r"^--y: must differ from --x"):
        figure_heatmap(s, x="box", y="box")
    with pytest.raises(ConfigError, match=r"^--x/--y: 2 panels"):
        figure_heatmap(s, max_panels=1)


# ----------------------------------------------------------------------------- bench
def test_bench_suite_figure():
    recs = [Record("s", "reference", 1e-3, 1e-3, 2e-3, 9, 1.0, True, reference=True,
                   per_instance_median_s=[1e-3, 2e-3, 5e-4]),
            Record("s", "fast", 1e-4, 1e-4, 2e-4, 9, 0.1, False, reference=False,
                   per_instance_median_s=[1e-4, 3e-4, 2e-4])]
    for records in (recs, [asdict(r) for r in recs]):
        fig = figure_suite("s", records, description="three instances", instance_labels=["a", "b", "c"])
        ax, = fig.axes
        assert ax.get_yscale() == "log" and ax.get_title() == "s: three instances"
        assert [ln.get_label() for ln in ax.get_lines()] == ["reference", "fast (DISAGREES)"]
        for ln, r in zip(ax.get_lines(), recs):
            assert np.allclose(xy(ln), np.column_stack([np.arange(3), 1e3 * np.asarray(r.per_instance_median_s)]))
        assert [t.get_text() for t in ax.get_xticklabels()] == ["a", "b", "c"]
        assert ax.get_xlabel() == "benchmark instance"
        # the legend is the figure's, below the axes: it covers no data
        assert ax.get_legend() is None and len(fig.legends) == 1
        assert [t.get_text() for t in fig.legends[0].get_texts()] == ["reference", "fast (DISAGREES)"]
        renderer = FigureCanvasAgg(fig).get_renderer()
        fig.draw(renderer)
        leg, box = fig.legends[0].get_window_extent(renderer), ax.get_window_extent(renderer)
        assert leg.y1 <= box.y0
    ax, = figure_suite("s", recs, instance_name="initial state of the instance").axes
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0", "1", "2"]
    assert ax.get_xlabel() == "initial state of the instance"


# ----------------------------------------------------------------------------- issue 12: areas with a centre
OFF_AREA = {"shape": [[1.0, 0.2], [0.2, 0.8]], "radius": 4.0, "center": [0.5, 0.2]}
OFF_TARGET = {"shape": [[2.0, 0.3], [0.3, 1.0]], "radius": 1.0, "center": [0.9, -0.4]}


def on_level(points: np.ndarray, spec: dict) -> bool:
    """Every point satisfies ``(y - c)^T S (y - c) = r^2``."""
    S, c, r = np.asarray(spec["shape"]), np.asarray(spec["center"]), spec["radius"]
    z = np.asarray(points, dtype=float) - c
    return np.allclose(np.einsum("ij,jk,ik->i", z, S, z), r**2, rtol=1e-9)


def off_centre(data: dict, area: dict = OFF_AREA, target: dict = OFF_TARGET) -> dict:
    """``data`` with ``problem_data.area``/``target`` off the origin and no concentric shorthand."""
    data = copy.deepcopy(data)
    data["problem_data"].update(area=copy.deepcopy(area), target=copy.deepcopy(target), D_p=None, d1=None, d2=None)
    return data


def velocity_first(data: dict) -> dict:
    """A 4-state result with its states reordered to [v1, v2, p1, p2] and ``position: [2, 3]``."""
    data = copy.deepcopy(data)
    order = [2, 3, 0, 1]
    data["trajectory"]["x"] = np.asarray(data["trajectory"]["x"])[:, order].tolist()
    for key in ("switching_state", "terminal_state"):
        data[key] = np.asarray(data[key])[order].tolist()
    data["problem_data"]["position"] = [2, 3]
    return data


def test_time_costly_off_centre_areas(ch4):
    """Each ellipse is drawn at its own centre with its own shape: (y - c)' S (y - c) = r^2."""
    data = off_centre(ch4)
    ax, = ptc.figure_trajectory(data).axes
    assert on_level(xy(line(ax, "time-costly area boundary")), OFF_AREA)
    assert on_level(xy(line(ax, "target area boundary")), OFF_TARGET)
    pts = xy(line(ax, "target area boundary"))
    assert np.allclose(pts.mean(axis=0), OFF_TARGET["center"], atol=1e-2)       # centred there, not at the origin
    assert np.array_equal(xy(line(ax, "centre of the target area")), [OFF_TARGET["center"]])
    # the shorthand (no area/target keys) is the concentric one at the origin, as before
    ax, = ptc.figure_trajectory(ch4).axes
    assert on_level(xy(line(ax, "target area boundary")),
                    {"shape": ch4["problem_data"]["D_p"], "radius": ch4["problem_data"]["d2"], "center": [0, 0]})
    assert not [ln for ln in ax.get_lines() if ln.get_label().startswith("centre")]


def test_time_costly_positions_are_x_position(ch4):
    """``position: [2, 3]``: the arcs and markers are x[:, [2, 3]], the axes say x_3 and x_4."""
    data = velocity_first(ch4)
    ax, = ptc.figure_trajectory(data).axes
    x = np.asarray(data["trajectory"]["x"])[:, [2, 3]]
    outer, inner = xy(line(ax, "outer stage")), xy(line(ax, "inner stage"))
    assert np.array_equal(np.vstack([outer, inner[1:]]), x)
    assert np.array_equal(xy(line(ax, "switching position (t0 = 3)")), [np.asarray(data["switching_state"])[[2, 3]]])
    assert ax.get_xlabel() == "$x_{3}$ (position)" and ax.get_ylabel() == "$x_{4}$ (position)"
    # the same drawing as the thesis ordering
    ax0, = ptc.figure_trajectory(ch4).axes
    assert np.array_equal(xy(line(ax0, "outer stage")), outer)


def test_time_costly_3d_off_centre(ch4):
    """p = 3 with off-centre ellipsoids: the surfaces lie on (y - c)' S (y - c) = r^2; the shadow is centred at c."""
    data = copy.deepcopy(ch4)
    x = np.asarray(data["trajectory"]["x"])
    x3 = np.hstack([x[:, :2], np.linspace(1.0, 0.0, len(x))[:, None], x[:, 2:], np.zeros((len(x), 1))])
    data["trajectory"]["x"] = x3.tolist()
    data["switching_state"], data["terminal_state"] = x3[200].tolist(), x3[-1].tolist()
    area = {"shape": [[1.0, 0.2, 0.0], [0.2, 2.0, 0.0], [0.0, 0.0, 0.5]], "radius": 4.0, "center": [0.5, 0.2, -0.3]}
    target = {"shape": (1.5 * np.eye(3)).tolist(), "radius": 1.0, "center": [0.8, -0.3, 0.2]}
    data = off_centre(data, area, target)
    data["problem_data"]["position"] = [0, 1, 2]
    figs = ptc.figures_time_costly(data)
    assert "fig4_5_trajectory_3d.png" in figs
    ax3, = figs["fig4_5_trajectory_3d.png"].axes
    for gid, spec in (("time-costly area boundary", area), ("target area boundary", target)):
        wire = [ln for ln in ax3.get_lines() if ln.get_gid() == gid]
        assert len(wire) > 5 and wire[0].get_label() == gid
        for ln in wire:
            assert on_level(np.column_stack(ln.get_data_3d()), spec)
    ax, = figs["fig4_5_trajectory.png"].axes
    pts = xy(line(ax, "target area boundary (x-y projection)"))
    assert pts[:, 0].max() == pytest.approx(0.8 + np.sqrt(1 / 1.5), rel=1e-4)
    assert pts[:, 1].min() == pytest.approx(-0.3 - np.sqrt(1 / 1.5), rel=1e-4)


def test_denied_area_off_centre(ch5):
    data = off_centre(ch5)
    ax, = pden.figure_trial(data).axes
    assert on_level(xy(line(ax, "denied area")), OFF_AREA)
    assert on_level(xy(line(ax, "target area")), OFF_TARGET)
    axes = pden.figure_nominal(data).axes
    assert "radius 4" in axes[1].get_title() and "radius 1" in axes[2].get_title()


# ----------------------------------------------------------------------------- p = 3 denied area in 3-D
def _lift_state(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """(k, 4) states [p1, p2, v1, v2] -> (k, 6) [p1, p2, z, v1, v2, 0]."""
    x = np.atleast_2d(x)
    return np.column_stack([x[:, :2], z, x[:, 2:], np.zeros(len(x))])


def lift_3d(data: dict) -> dict:
    """A p = 3 denied-area result built from a 2-D one: a third position coordinate, prisms for the sets."""
    out = copy.deepcopy(data)

    def walk(node):
        if isinstance(node, dict):
            for k, v in node.items():
                if k in ("states", "x_outer", "x_inner") and v is not None:
                    X = np.asarray(v, dtype=float)
                    node[k] = _lift_state(X, 0.3 * np.sin(np.arange(len(X)) / 4.0)).tolist()
                elif k in ("x", "switching_state", "terminal_state", "inner_initial_state") and v is not None \
                        and np.ndim(v) == 1 and len(v) == 4:
                    node[k] = _lift_state(np.asarray(v, dtype=float), np.zeros(1))[0].tolist()
                elif k in ("psss", "psts") and v is not None:
                    V = np.asarray(v, dtype=float)
                    node[k] = np.vstack([np.column_stack([V, np.full(len(V), h)]) for h in (-0.05, 0.05)]).tolist()
                elif k == "controls" and v:
                    U = np.asarray(v, dtype=float)
                    node[k] = np.column_stack([U, np.zeros(len(U))]).tolist()
                else:
                    walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(out["runs"])
    walk(out["featured_trial"])
    walk(out["rule_comparison"])
    pd = out["problem_data"]
    pd.update(p=3, n=6, m=3, x0=_lift_state(np.asarray(pd["x0"]), np.zeros(1))[0].tolist())
    out = with_shape(out, np.diag([1.0, 1.0, 1.5]), p=3)
    return out


@pytest.fixture(scope="module")
def ch5_3d(ch5):
    return lift_3d(ch5)


def test_denied_area_3d(ch5_3d):
    """p = 3: every position figure is 3-D; its lines are the 3-D positions; the areas are the ellipsoids."""
    figs = pden.figures_denied_area(ch5_3d)
    assert list(figs) == CH5_NAMES
    ft = ch5_3d["featured_trial"]
    tr = ch5_3d["runs"][ft["run"]]["trials"][ft["index"]]
    X, s = np.asarray(tr["states"])[:, :3], tr["switch_step"]
    ax, = figs["fig5_5_trial.png"].axes
    assert ax.name == "3d"
    assert np.array_equal(np.column_stack(line(ax, pden.OUTER_MPC).get_data_3d()), X[:s + 1])
    assert np.array_equal(np.column_stack(line(ax, pden.INNER_OPEN).get_data_3d()), X[s:])
    D = np.diag([1.0, 1.0, 1.5])
    for gid, r in (("denied area", 4.0), ("target area", 2.0)):
        wire = [ln for ln in ax.get_lines() if ln.get_gid() == gid]
        assert len(wire) > 5
        for ln in wire:
            assert on_level(np.column_stack(ln.get_data_3d()), {"shape": D, "radius": r, "center": np.zeros(3)})
    for name in ("fig5_6_plans.png", "fig5_8_all_trials.png", "fig5_1_nominal.png", "fig5_9_rule_comparison.png"):
        assert all(a.name == "3d" for a in figs[name].axes), name
    assert figs["fig5_7_ns_cost.png"].axes[0].name != "3d"
    # the PSSS / PSTS are polytopes whose faces hold the hull's vertices (the prisms: 6 faces each)
    ax1 = figs["fig5_6_plans.png"].axes[0]
    psss = [c for c in ax1.collections if c.get_label().startswith(PSSS)]
    assert len(psss) == 1
    plan = next(pl for pl in ft["plans"] if pl["Ns_star"] is not None)
    faces = pden.polytope_faces(plan["psss"])
    assert len(faces) == 6 and all(len(f) == 4 for f in faces)
    V = np.asarray(plan["psss"])
    assert {tuple(np.round(p, 12)) for f in faces for p in f} == {tuple(np.round(p, 12)) for p in V}


def labels_outside_canvas(fig: Figure, labels) -> list:
    """The labels (text, window box) that are empty or not wholly inside the drawn figure."""
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    W, H = fig.bbox.width, fig.bbox.height
    boxes = [(lab.get_text(), lab.get_window_extent(renderer)) for lab in labels]
    return [(t, b) for t, b in boxes if not (t and 0 <= b.x0 and b.x1 <= W and 0 <= b.y0 and b.y1 <= H)]


def test_3d_axis_labels_inside_the_canvas(ch4, ch5_3d):
    data = copy.deepcopy(ch4)
    x = np.asarray(data["trajectory"]["x"])
    x3 = np.hstack([x[:, :2], np.linspace(1.0, 0.0, len(x))[:, None], x[:, 2:], np.zeros((len(x), 1))])
    data["trajectory"]["x"] = x3.tolist()
    data["switching_state"], data["terminal_state"] = x3[200].tolist(), x3[-1].tolist()
    data = with_shape(data, np.eye(3), p=3)
    fig = ptc.figure_trajectory_3d(data)
    ax, = fig.axes
    assert labels_outside_canvas(fig, [ax.xaxis.label, ax.yaxis.label, ax.zaxis.label]) == []
    fig = pden.figure_trial(ch5_3d)
    ax, = fig.axes
    assert labels_outside_canvas(fig, [ax.xaxis.label, ax.yaxis.label, ax.zaxis.label]) == []


# ----------------------------------------------------------------------------- x(t), u(t)
def test_time_costly_time_series(ch4):
    fig = ptc.figures_time_costly(ch4)["time_series.png"]
    t = np.asarray(ch4["trajectory"]["t"])
    x, u = np.asarray(ch4["trajectory"]["x"]), np.asarray(ch4["trajectory"]["u"])
    ax_p, ax_v, ax_u = fig.axes
    for i in range(4):
        ax = ax_p if i < 2 else ax_v
        name = f"$x_{{{i + 1}}}$" + (" (position)" if i < 2 else "")
        assert np.array_equal(xy(line(ax, name)), np.column_stack([t, x[:, i]]))
    for j in range(2):
        assert np.array_equal(xy(line(ax_u, f"$u_{{{j + 1}}}$")), np.column_stack([t, u[:, j]]))
    # the switch at t0
    assert line(ax_p, "switch between the stages").get_xdata()[0] == ch4["t0"]
    # position [2, 3]: the position panel holds x_3, x_4
    ax_p = pser.figure_time_costly_series(velocity_first(ch4)).axes[0]
    xv = np.asarray(velocity_first(ch4)["trajectory"]["x"])
    assert np.array_equal(line(ax_p, "$x_{3}$ (position)").get_ydata(), xv[:, 2])


def test_denied_area_time_series(ch5):
    fig = pser.figure_denied_area_series(ch5)
    ft = ch5["featured_trial"]
    run = ch5["runs"][ft["run"]]
    tr = run["trials"][ft["index"]]
    X, U, s = np.asarray(tr["states"]), np.asarray(tr["controls"]), tr["switch_step"]
    Ts = ch5["problem_data"]["Ts"]
    left, right = fig.subfigs
    assert len(left.axes) == X.shape[1] and len(right.axes) == U.shape[1]
    tag = f"trial {tr['index']}"
    for i, ax in enumerate(left.axes):
        outer, inner = [ln for ln in ax.get_lines() if ln.get_color() in (pden.OUTER_COLOR, pden.INNER_COLOR)]
        assert np.array_equal(np.r_[outer.get_ydata(), inner.get_ydata()[1:]], X[:, i])
        assert np.allclose(outer.get_xdata(), Ts * np.arange(s + 1))
        others = [ln for ln in ax.get_lines() if ln.get_color() == pser.OTHER_COLOR]
        rest = [t for t in run["trials"] if t is not tr]
        assert len(others) == len(rest)
        for ln, t in zip(others, rest):
            assert np.array_equal(ln.get_ydata(), np.asarray(t["states"])[:, i])
    assert line(left.axes[0], f"{tag}: outer stage") and left.axes[0].get_ylabel() == "$x_{1}$ (position)"
    for j, ax in enumerate(right.axes):
        outer, inner = [ln for ln in ax.get_lines() if ln.get_color() in (pden.OUTER_COLOR, pden.INNER_COLOR)]
        assert outer.get_drawstyle() == "steps-post"
        # a step line: the controls, then the last one repeated
        assert np.array_equal(outer.get_ydata()[:-1], U[:s, j]) and np.array_equal(inner.get_ydata()[:-1], U[s:, j])
        assert np.allclose(inner.get_xdata(), Ts * np.arange(s, len(U) + 1))


def test_quadrotor_time_series(ch6):
    fig = pser.figure_quadrotor_series(ch6)
    pd = ch6["problem_data"]
    Ns, N = pd["Ns"], pd["N"]
    i = pquad.featured_flight(ch6)
    tr = ch6["trials"][i]
    t, P = np.asarray(tr["t"]), np.asarray(tr["positions"])
    ax_x, ax_pitch, ax_y, ax_roll = fig.axes
    assert np.array_equal(xy(line(ax_x, "outer stage: following the plan")), np.column_stack([t, P[:, 0]])[:Ns + 1])
    assert np.array_equal(xy(line(ax_x, "inner stage: open loop, no position feedback")),
                          np.column_stack([t, P[:, 0]])[Ns:N + 1])
    assert np.array_equal(line(ax_x, "planned outer trajectory (EP5)").get_ydata(),
                          np.asarray(tr["planner"]["planned_positions"])[:, 0])
    assert np.array_equal(line(ax_pitch, "$\\phi$ of the vehicle").get_ydata(),
                          np.degrees(np.asarray(tr["attitude"]))[:, 0])
    steps = [ln for ln in ax_roll.get_lines() if ln.get_drawstyle() == "steps-post"]
    applied, inner = steps
    assert np.array_equal(applied.get_ydata()[:-1], np.degrees(np.asarray(tr["attitude_commands"]))[:, 1])
    assert np.array_equal(inner.get_ydata()[:-1], np.degrees(np.asarray(tr["inner_commands"]))[:, 1])
    assert np.allclose(inner.get_xdata()[0], Ns * pd["Ts"])


# ----------------------------------------------------------------------------- titles and legends
def _titles(fig: Figure) -> list[str]:
    out = [fig._suptitle.get_text()] if fig._suptitle is not None else []
    for f in [fig, *fig.subfigs]:
        out += [a.get_title() for a in f.axes if a.get_title()]
    return out


def _legend_texts(fig: Figure) -> list[str]:
    texts = []
    for f in [fig, *fig.subfigs]:
        for a in f.axes:
            leg = a.get_legend()
            if leg is not None:
                texts += [t.get_text() for t in leg.get_texts()]
    return texts


@pytest.mark.parametrize("name, chapter", [("thesis-ch4", 4), ("thesis-ch5", 5), ("thesis-ch6", 6)])
def test_titles_name_the_problem(name, chapter):
    """Thesis figure numbers only on the thesis examples; a user's file is named in every figure."""
    data = example_result(name)
    make = {4: ptc.figures_time_costly, 5: pden.figures_denied_area, 6: pquad.figures_quadrotor_denied_area}[chapter]
    assert data["config_source"] == f"example:{name}"
    thesis = make(data)
    assert any(f"cf. thesis Fig. {chapter}." in t for fig in thesis.values() for t in _titles(fig))
    figs = make({**data, "config_source": "/home/me/my problem.yaml"})
    assert list(figs) == list(thesis)
    for fname, fig in figs.items():
        titles = _titles(fig)
        assert titles and not [t for t in titles if "thesis" in t], (fname, titles)
        assert any(t.startswith("my problem.yaml: ") for t in titles), (fname, titles)
    # a mapping or no provenance: plain titles
    no_source = {k: v for k, v in data.items() if k != "config_source"}
    plain = [t for fig in make(no_source).values() for t in _titles(fig)]
    assert plain and not [t for t in plain if "thesis" in t or "my problem" in t]
    assert problem_name({"config_source": "mapping"}) == "" and problem_name(no_source) == ""
    assert problem_name({"config_source": "example:sweep-ch5"}) == "example sweep-ch5"


def test_legends_spell_out_the_glossary(ch5, ch6):
    texts = [t for fig in pden.figures_denied_area(ch5).values() for t in _legend_texts(fig)]
    texts += [t for fig in pquad.figures_quadrotor_denied_area(ch6).values() for t in _legend_texts(fig)]
    psss = [t for t in texts if "PSSS" in t]
    psts = [t for t in texts if "PSTS" in t and "inside the PSTS" not in t and "outside the PSTS" not in t]
    assert psss and all(t.startswith("predicted set of switching states (PSSS)") for t in psss)
    assert psts and all("predicted set of terminal states (PSTS)" in t for t in psts)
    # an equation number never stands alone: the label says what the equation is
    ref = r"\((?:[0-9]\.[0-9]+[ab]?|EP5|P9|P-MPC)\)"
    cited = [t for t in texts if re.search(ref, t)]
    assert len(cited) >= 8
    for t in cited:
        words = re.sub(ref + r"|\$[^$]*\$", "", t)
        assert len(re.findall(r"[A-Za-z]{3,}", words)) >= 2, t
    assert "outer stage: robust MPC, first control of each plan (5.59)" in texts
    assert "inner stage: open-loop control (5.26)" in texts


# ----------------------------------------------------------------------------- layering
def test_plotting_imports_no_chapter_config_cli_or_pyplot():
    code = ("import sys; import twostage.plotting.timecostly, twostage.plotting.denied, twostage.plotting.quadrotor, "
            "twostage.plotting.bat, twostage.plotting.campaign, twostage.plotting.bench, twostage.plotting.series; "
            "print(' '.join(sorted(m for m in sys.modules if m.startswith(('twostage', 'matplotlib.pyplot')))))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    forbidden = ("twostage.timecostly", "twostage.denied", "twostage.quadrotor", "twostage.bat", "twostage.config",
                 "twostage.campaign", "twostage.cli", "twostage.api", "matplotlib.pyplot")
    assert not [m for m in loaded if m.startswith(forbidden)], loaded
    for path in PLOTTING.glob("*.py"):
        tree = ast.parse(path.read_text())
        imported = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        imported += [f"{n.module}.{a.name}" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names]
        assert not [m for m in imported if "pyplot" in m], path.name
        calls = [ast.unparse(n.func) for n in ast.walk(tree) if isinstance(n, ast.Call)]
        assert "matplotlib.use" not in calls, path.name
