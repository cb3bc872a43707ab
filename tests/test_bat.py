"""Chapter 2 bat analysis: smoothing, success and boundary points, curvature, Table 2.1, bad
files, the optimal inner-stage comparison and ``twostage bat`` end to end (synthetic example)."""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from twostage import ConfigError
from twostage.cli import bat as cli_bat
from twostage.bat.analysis import (
    TARGET_RADIUS,
    analyze_dataset,
    analyze_trajectory,
    curvature,
    first_inward_crossing,
    format_table,
    hausdorff_polylines,
    moving_average,
    optimal_inner_stage,
    success_table,
)
from twostage.bat.dataset import BadFile, TrialSpec, load_dataset, read_recording, read_trials_file

DT = 1.0 / 200.0
TARGET = np.array([0.3, -0.2, 1.0])


# ----------------------------------------------------------------------------- helpers
def line_flight(offset: float = 0.05, speed: float = 3.0, start: float = 2.0, duration: float = 1.0):
    """Straight flight along -x at height TARGET_z, passing ``offset`` m beside the target (in y)."""
    t = np.arange(0.0, duration, DT)
    xyz = TARGET + np.column_stack([start - speed * t, np.full_like(t, offset), np.zeros_like(t)])
    return t, xyz


def write_csv(path: Path, t, xyz, header: str = "t,x,y,z") -> None:
    rows = [header] + [f"{a:.6f},{b:.6f},{c:.6f},{d:.6f}" for a, (b, c, d) in zip(t, xyz)]
    path.write_text("# test data\n" + "\n".join(rows) + "\n", encoding="utf-8")


def write_trials_csv(path: Path, rows) -> None:
    lines = ["trial,radius,speaker,target_x,target_y,target_z"]
    for tid, radius, speaker in rows:
        lines.append(f"{tid},{radius},{'plays' if speaker else 'silent'},{TARGET[0]},{TARGET[1]},{TARGET[2]}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_trials_yaml(path: Path, rows) -> None:
    lines = ["synthetic: false", "trials:"]
    for tid, radius, speaker in rows:
        lines.append(f"  - {{id: {tid}, radius: {radius}, speaker: {str(bool(speaker)).lower()}, "
                     f"target: [{TARGET[0]}, {TARGET[1]}, {TARGET[2]}]}}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def spec(tid="a", radius=1.0, speaker=True) -> TrialSpec:
    return TrialSpec(tid, radius, speaker, TARGET.copy(), f"{tid}.csv")


def run_cli(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli_bat.main(argv)
    return code, out.getvalue(), err.getvalue()


def run_via_argparse(argv) -> tuple[int, str, str]:
    """The way twostage.cli.app wires the command: add_parser on its sub-parsers, then run(args)."""
    parser = argparse.ArgumentParser(prog="twostage")
    cli_bat.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["bat", *argv])
    out, err = io.StringIO(), io.StringIO()
    code = cli_bat.run(args, out, err)
    return code, out.getvalue(), err.getvalue()


# ----------------------------------------------------------------------------- smoothing
def test_moving_average_known_signals():
    n = 50
    assert np.allclose(moving_average(np.full(n, 2.5)), 2.5)
    ramp = np.arange(n, dtype=float)
    m = moving_average(ramp)
    # movmean(x, 10): samples k-5 .. k+4, so a unit ramp lags by half a sample inside
    assert np.allclose(m[5:n - 4], ramp[5:n - 4] - 0.5)
    # shrinking windows at the ends
    assert m[0] == pytest.approx(np.mean(ramp[0:5]))
    assert m[3] == pytest.approx(np.mean(ramp[0:8]))
    assert m[-1] == pytest.approx(np.mean(ramp[n - 6:]))
    # a sinusoid with a period of exactly 10 samples averages out wherever the window is full
    k = np.arange(n)
    sine = np.sin(2 * np.pi * k / 10 + 0.3)
    assert np.allclose(moving_average(sine)[5:n - 4], 0.0, atol=1e-12)
    # columns are smoothed independently; window 1 is the identity
    both = np.column_stack([ramp, 3 * sine])
    assert np.allclose(moving_average(both)[:, 1], 3 * moving_average(sine))
    assert np.allclose(moving_average(ramp, 1), ramp)
    # i.i.d. noise of 1 mm shrinks by about sqrt(10)
    noise = np.random.default_rng(0).normal(0, 1e-3, 20000)
    assert np.std(moving_average(noise)[10:-10]) == pytest.approx(1e-3 / np.sqrt(10), rel=0.05)


# ----------------------------------------------------------------------------- crossings, success
def test_straight_line_success_and_exact_boundary_points():
    t, xyz = line_flight(offset=0.05)
    ta = analyze_trajectory(spec(radius=1.0), t, xyz)
    assert ta.success
    entry = TARGET + np.array([math.sqrt(1.0 - 0.05**2), 0.05, 0.0])
    hit = TARGET + np.array([math.sqrt(0.1**2 - 0.05**2), 0.05, 0.0])
    assert np.allclose(ta.entry.position, entry, atol=1e-12)
    assert np.allclose(ta.target_point.position, hit, atol=1e-12)
    # the 10-sample movmean delays a constant-velocity flight by exactly half a sample
    t_entry = (2.0 - entry[0] + TARGET[0]) / 3.0 + DT / 2
    assert ta.entry.t == pytest.approx(t_entry, abs=1e-9)
    assert ta.target_point.t == pytest.approx((2.0 - hit[0] + TARGET[0]) / 3.0 + DT / 2, abs=1e-9)
    assert np.allclose(ta.entry.velocity, [-3.0, 0.0, 0.0], atol=1e-9)
    assert ta.min_distance == pytest.approx(0.05, abs=1e-3)  # closest sample
    ins = ta.inside
    assert ins.straightness == pytest.approx(1.0, abs=1e-12)
    assert ins.curvature_max < 1e-9
    assert ins.path_length == pytest.approx(entry[0] - hit[0], abs=1e-12)
    # the optimal inner stage of a ballistic flight that ends on the target is the flight itself
    assert ta.comparison.max_distance < 1e-9 and ta.comparison.hausdorff < 1e-9


def test_straight_line_miss():
    t, xyz = line_flight(offset=0.2)
    ta = analyze_trajectory(spec(radius=0.5), t, xyz)
    assert not ta.success and ta.target_point is None and ta.comparison is None
    assert ta.min_distance == pytest.approx(0.2, abs=1e-3)
    assert np.allclose(ta.entry.position, TARGET + [math.sqrt(0.25 - 0.04), 0.2, 0.0], atol=1e-12)
    # unsuccessful: the stretch inside the denied area ends at the closest approach
    assert np.allclose(ta.end.position, TARGET + [0.0, 0.2, 0.0], atol=0.02)


def test_crossing_notes():
    t, xyz = line_flight(offset=0.6)  # passes outside a 0.5 m denied ball
    ta = analyze_trajectory(spec(radius=0.5), t, xyz)
    assert not ta.success and ta.entry is None and ta.inside is None
    assert any("never inside" in n for n in ta.notes)
    t, xyz = line_flight(offset=0.05, start=0.8)  # starts inside the 1 m ball
    ta = analyze_trajectory(spec(radius=1.0), t, xyz)
    assert ta.success and ta.entry is None and ta.comparison is None
    assert any("from the start of the recording" in n for n in ta.notes)


def test_first_inward_crossing_chord():
    # segment from (2, 0.6) to (-2, 0.6) in the plane: enters the unit circle at (0.8, 0.6)
    t = np.linspace(0, 1, 3)
    rel = np.array([[2.0, 0.6, 0.0], [0.5, 0.6, 0.0], [-2.0, 0.6, 0.0]])
    bp = first_inward_crossing(t, rel, 1.0)
    assert np.allclose(bp.position, [0.8, 0.6, 0.0], atol=1e-14)
    assert bp.t == pytest.approx(0.5 * 1.2 / 1.5) and bp.index == 1
    assert first_inward_crossing(t, rel, 0.5) is None


# ----------------------------------------------------------------------------- curvature
@pytest.mark.parametrize("radius", [0.2, 0.5, 1.3])
def test_curvature_of_a_circle(radius):
    t = np.arange(0, 2.0, DT)
    w = 3.0 / radius  # 3 m/s
    # a circle in a tilted plane (3-D), so the cross product is not trivially along z
    e1 = np.array([1.0, 0.0, 0.0])
    e2 = np.array([0.0, np.cos(0.7), np.sin(0.7)])
    pos = radius * (np.cos(w * t)[:, None] * e1 + np.sin(w * t)[:, None] * e2)
    k = curvature(t, pos)
    assert np.allclose(k[2:-2], 1.0 / radius, rtol=1e-3)
    # a plane path given as (k, 2)
    flat = radius * np.column_stack([np.cos(w * t), np.sin(w * t)])
    assert np.allclose(curvature(t, flat)[2:-2], 1.0 / radius, rtol=1e-3)


def test_curvature_inside_denied_area_of_an_arc():
    # a flight that enters a 1 m ball and follows a circle of radius 0.8 m through the target
    R = 0.8
    t = np.arange(0, 1.5, DT)
    th = -1.6 + 2.5 * t / R  # 2.5 m/s
    centre = np.array([0.0, R, 0.0])
    rel = centre + R * np.column_stack([np.sin(th), -np.cos(th), np.zeros_like(th)])
    ta = analyze_trajectory(spec(radius=1.0), t, TARGET + rel)
    assert ta.success and ta.inside is not None
    assert ta.inside.curvature_mean == pytest.approx(1.0 / R, rel=2e-3)
    assert ta.inside.curvature_max == pytest.approx(1.0 / R, rel=5e-3)
    assert ta.inside.straightness < 0.99


# ----------------------------------------------------------------------------- optimal comparison
def test_optimal_inner_stage_starts_at_entry_and_ends_in_target():
    p0 = TARGET + np.array([0.7, 0.5, 0.3])
    v0 = np.array([-1.0, 2.0, 0.5])  # not aimed at the target: the optimal path must bend
    sol = optimal_inner_stage(p0, v0, TARGET, 0.4)
    assert np.allclose(sol.x[0], np.concatenate([p0, v0]), atol=1e-12)
    assert np.allclose(sol.x_entry, np.concatenate([p0, v0]))
    assert np.linalg.norm(sol.x[-1, :3] - TARGET) <= TARGET_RADIUS * (1 + 1e-9)
    assert sol.terminal_distance == pytest.approx(TARGET_RADIUS, rel=1e-12)  # constraint active
    assert np.allclose(sol.x[-1], sol.rf, atol=1e-10)
    assert sol.lam > 0
    # the arc obeys x'' = u and the cost is 1/2 int |u|^2
    acc = np.gradient(np.gradient(sol.x[:, :3], sol.t, axis=0), sol.t, axis=0)
    assert np.allclose(acc[3:-3], sol.u[3:-3], atol=1e-3 * np.max(np.abs(sol.u)))
    usq = np.sum(sol.u**2, axis=1)
    assert sol.cost == pytest.approx(0.5 * np.sum(0.5 * (usq[1:] + usq[:-1]) * np.diff(sol.t)), rel=1e-3)
    # the end point is optimal: no point of the target ball is reached with less effort
    from twostage.linear.lq import inner_cost
    from twostage.linear.lti import double_integrator

    sysm = double_integrator(3)
    r0 = np.concatenate([p0 - TARGET, v0])
    rf_rel = sol.rf - np.concatenate([TARGET, np.zeros(3)])
    rng = np.random.default_rng(1)
    for _ in range(50):
        d = rng.normal(size=3)
        cand = rf_rel.copy()
        cand[:3] = TARGET_RADIUS * rng.uniform() ** (1 / 3) * d / np.linalg.norm(d)
        cand[3:] = rf_rel[3:] + rng.normal(scale=0.5, size=3)
        assert inner_cost(sysm.A, sysm.B, np.eye(3), 0.4, r0, cand) >= sol.cost - 1e-9
    # derivative w.r.t. the duration (envelope form of (4.43)) against a central difference
    h = 1e-5
    cost = lambda tau: optimal_inner_stage(p0, v0, TARGET, tau).cost  # noqa: E731
    fd = (cost(0.4 + h) - cost(0.4 - h)) / (2 * h)
    assert sol.dcost_dtf == pytest.approx(fd, rel=1e-5)
    assert sol.implied_time_cost_slope == pytest.approx(-fd, rel=1e-5)


def test_optimal_inner_stage_ballistic_inside():
    p0 = TARGET + np.array([0.5, 0.0, 0.0])
    sol = optimal_inner_stage(p0, [-1.0, 0.0, 0.0], TARGET, 0.45)  # drifts to 0.05 m from the target
    assert sol.lam == 0.0 and sol.cost == pytest.approx(0.0, abs=1e-12)
    assert sol.terminal_distance == pytest.approx(0.05, abs=1e-12)


def test_comparison_of_a_successful_trial_and_distances():
    # curved synthetic flight that reaches the target
    t = np.arange(0, 1.0, DT)
    s = t / 0.9
    P0, P1, P2 = np.array([2.0, 0.8, 0.3]), np.array([0.5, -0.8, 0.0]), np.array([-0.1, 0.0, 0.0])
    rel = ((1 - s) ** 2)[:, None] * P0 + (2 * s * (1 - s))[:, None] * P1 + (s**2)[:, None] * P2
    ta = analyze_trajectory(spec(radius=1.0), t, TARGET + rel)
    cmp = ta.comparison
    assert ta.success and cmp is not None
    sol = cmp.solution
    assert np.allclose(sol.x[0, :3], ta.entry.position) and np.allclose(sol.x[0, 3:], ta.entry.velocity)
    assert sol.duration == pytest.approx(ta.target_point.t - ta.entry.t)
    assert sol.terminal_distance <= TARGET_RADIUS * (1 + 1e-9)
    assert np.allclose(cmp.bat[0], ta.entry.position) and np.allclose(cmp.bat[-1], ta.target_point.position)
    assert cmp.distance[0] == pytest.approx(0.0, abs=1e-12)
    assert 0 < cmp.mean_distance <= cmp.max_distance
    assert cmp.hausdorff <= cmp.max_distance + 1e-3  # Hausdorff never exceeds the matched-time distance
    d = cmp.to_dict()
    assert set(d["distance"]) == {"mean", "max", "hausdorff"}


def test_hausdorff_polylines():
    a = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    b = np.array([[0.0, 0.3, 0.0], [0.5, 0.3, 0.0], [1.0, 0.3, 0.0]])
    assert hausdorff_polylines(a, b) == pytest.approx(0.3)
    c = np.array([[0.0, 0.3, 0.0], [1.5, 0.3, 0.0]])  # overhangs by 0.5: farthest point (1.5, 0.3)
    assert hausdorff_polylines(a, c) == pytest.approx(math.hypot(0.5, 0.3))


# ----------------------------------------------------------------------------- Table 2.1
TABLE_ROWS = [  # (id, radius, speaker, offset of the straight flight: < 0.1 successful)
    ("a1", 0.5, True, 0.02), ("a2", 0.5, True, 0.3), ("a3", 0.5, False, 0.25),
    ("b1", 1.0, True, 0.05), ("b2", 1.0, False, 0.0), ("b3", 1.0, False, 0.08), ("b4", 1.0, False, 0.15),
]


def make_dataset(d: Path, fmt: str = "csv") -> Path:
    d.mkdir(parents=True, exist_ok=True)
    rows = [(tid, r, sp) for tid, r, sp, _ in TABLE_ROWS]
    (write_trials_csv if fmt == "csv" else write_trials_yaml)(d / f"trials.{fmt}", rows)
    for tid, r, sp, off in TABLE_ROWS:
        write_csv(d / f"{tid}.csv", *line_flight(offset=off))
    return d


@pytest.mark.parametrize("fmt", ["csv", "yaml"])
def test_table_counts(tmp_path, fmt):
    ds = load_dataset(make_dataset(tmp_path / "data", fmt))
    assert not ds.skipped and len(ds.recordings) == len(TABLE_ROWS)
    analysis = analyze_dataset(ds, compare=False)
    rows = [r.to_dict() for r in analysis.table]
    assert rows == [
        {"radius": 0.5, "speaker_plays": {"successful": 1, "total": 2},
         "speaker_silent": {"successful": 0, "total": 1}},
        {"radius": 1.0, "speaker_plays": {"successful": 1, "total": 1},
         "speaker_silent": {"successful": 2, "total": 3}},
    ]
    text = format_table(analysis.table)
    assert "0.5 m" in text and "1/2" in text and "2/3" in text and "SYNTHETIC" not in text
    assert "SYNTHETIC" in format_table(analysis.table, synthetic=True)
    # radii listed in the trials file but without analysable trials still get a row
    assert [r.radius for r in success_table(analysis.trials, [0.75])] == [0.5, 0.75, 1.0]


# ----------------------------------------------------------------------------- bad files
BAD_CASES = {
    "missing_columns": ("t,x,y\n0,1,2\n", "missing column(s) z"),
    "nan_rows": (None, "2 rows with NaN, missing or non-numeric values (first at line"),
    "too_few": (None, "too few samples: 12 (need at least 20)"),
    "not_increasing": (None, "not strictly increasing"),
    "empty": ("", "empty file"),
    "header_only": ("t,x,y,z\n", "too few samples: 0"),
    "text_value": (None, "1 row with NaN, missing or non-numeric values"),
}


def write_bad(path: Path, case: str) -> None:
    t, xyz = line_flight()
    text, _ = BAD_CASES[case]
    if text is not None:
        path.write_text(text, encoding="utf-8")
    elif case == "nan_rows":
        write_csv(path, t, xyz)
        lines = path.read_text().splitlines()
        lines[40] = "0.2,nan,0.1,1.0"
        lines[60] = "0.3,1.0,,1.0"
        path.write_text("\n".join(lines) + "\n")
    elif case == "too_few":
        write_csv(path, t[:12], xyz[:12])
    elif case == "not_increasing":
        t2 = t.copy()
        t2[30] = t2[29]
        write_csv(path, t2, xyz)
    elif case == "text_value":
        write_csv(path, t, xyz)
        lines = path.read_text().splitlines()
        lines[10] = "0.04,abc,0.1,1.0"
        path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_read_recording_rejects(tmp_path, case):
    p = tmp_path / "bad.csv"
    write_bad(p, case)
    with pytest.raises(BadFile, match=None) as info:
        read_recording(p)
    assert BAD_CASES[case][1] in str(info.value)
    assert "\n" not in str(info.value)


def test_read_recording_column_order_case_and_extra_columns(tmp_path):
    t, xyz = line_flight()
    p = tmp_path / "r.csv"
    rows = ["Z, frame, X ,Y,T"] + [f"{c},{i},{a},{b},{tt}" for i, (tt, (a, b, c)) in enumerate(zip(t, xyz))]
    p.write_text("\n".join(rows) + "\n")
    t2, xyz2, _ = read_recording(p)
    assert np.allclose(t2, t) and np.allclose(xyz2, xyz)


def test_bad_files_are_reported_and_skipped(tmp_path):
    d = tmp_path / "data"
    d.mkdir()
    listed = ["good", "nocols", "nans", "short", "missing"]
    write_trials_csv(d / "trials.csv", [(tid, 1.0, True) for tid in listed])
    write_csv(d / "good.csv", *line_flight(offset=0.03))
    write_bad(d / "nocols.csv", "missing_columns")
    write_bad(d / "nans.csv", "nan_rows")
    write_bad(d / "short.csv", "too_few")
    write_csv(d / "stranger.csv", *line_flight())  # unknown trial id
    (d / "notes.txt").write_text("ignored: not a CSV\n")
    out = tmp_path / "out"
    code, stdout, stderr = run_cli([str(d), "--out", str(out), "--no-plots"])
    assert code == 0, stderr
    lines = stderr.splitlines()
    assert len(lines) == 5, stderr
    expected = {
        "nocols.csv": "missing column(s) z",
        "nans.csv": "rows with NaN",
        "short.csv": "too few samples",
        "stranger.csv": "unknown trial id 'stranger'",
        "missing.csv": "listed in trials.csv but the file is missing",
    }
    for name, reason in expected.items():
        hits = [ln for ln in lines if ln.startswith(f"twostage bat: skipped {name}: ")]
        assert len(hits) == 1 and reason in hits[0], (name, stderr)
    data = json.loads((out / "result.json").read_text())
    assert {s["file"] for s in data["skipped"]} == set(expected)
    assert [t["trial"] for t in data["trials"]] == ["good"]
    assert data["table"] == [{"radius": 1.0, "speaker_plays": {"successful": 1, "total": 1},
                              "speaker_silent": {"successful": 0, "total": 0}}]
    assert data["counts"]["skipped_files"] == 5
    assert "1 analysed, 5 file(s) skipped" in stdout


def test_garbage_files_never_crash(tmp_path):
    d = tmp_path / "data"
    d.mkdir()
    write_trials_yaml(d / "trials.yaml", [("bin", 0.5, False), ("weird", 0.5, False), ("still", 0.5, True)])
    (d / "bin.csv").write_bytes(bytes(range(256)) * 4)
    (d / "weird.csv").write_text('t,x,y,z\n"1,2\n3,4,5,6,7\n')
    t = np.arange(0, 0.5, DT)
    write_csv(d / "still.csv", t, np.tile(TARGET + [0.6, 0, 0], (len(t), 1)))  # hovering bat: zero speed
    code, stdout, stderr = run_via_argparse([str(d), "--out", str(tmp_path / "o"), "--no-plots"])
    assert code == 0, stderr
    assert len(stderr.splitlines()) == 2 and "bin.csv" in stderr and "weird.csv" in stderr
    data = json.loads((tmp_path / "o" / "result.json").read_text())
    assert data["trials"][0]["trial"] == "still" and data["trials"][0]["success"] is False


# ----------------------------------------------------------------------------- usage errors (exit 2)
def _one_error(stderr: str) -> str:
    lines = stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


def test_usage_errors(tmp_path):
    code, _, err = run_cli([str(tmp_path / "nope"), "--out", str(tmp_path / "o")])
    assert code == 2 and "does not exist" in _one_error(err)
    f = tmp_path / "file.txt"
    f.write_text("x")
    code, _, err = run_cli([str(f), "--out", str(tmp_path / "o")])
    assert code == 2 and "not a directory" in _one_error(err)
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run_cli([str(empty), "--out", str(tmp_path / "o")])
    assert code == 2 and "no trials file" in _one_error(err)
    code, _, err = run_cli([])
    assert code == 2 and "DATA_DIR or --example" in _one_error(err)
    code, _, err = run_cli([str(empty), "--example"])
    assert code == 2 and _one_error(err).startswith("twostage bat: error:")
    good = make_dataset(tmp_path / "good")
    code, _, err = run_cli([str(good), "--out", str(f)])
    assert code == 2 and "--out" in _one_error(err)


@pytest.mark.parametrize("name, text, message", [
    ("trials.csv", "trial,radius,speaker,target_x,target_y\na,1,plays,0,0\n", "lacks column(s) target_z"),
    ("trials.csv", "trial,radius,speaker,target_x,target_y,target_z\na,big,plays,0,0,1\n", "radius: must be a number"),
    ("trials.csv", "trial,radius,speaker,target_x,target_y,target_z\na,1,maybe,0,0,1\n", "speaker must be"),
    ("trials.csv", "trial,radius,speaker,target_x,target_y,target_z\na,0.05,plays,0,0,1\n", "must exceed"),
    ("trials.csv", "trial,radius,speaker,target_x,target_y,target_z\na,1,1,0,0,1\na,1,0,0,0,1\n", "listed twice"),
    ("trials.csv", "trial,radius,speaker,target_x,target_y,target_z\n", "lists no trials"),
    ("trials.csv", "trial,radius,speaker,target_x,target_y,target_z\na,1,1,0,0\n", "expected 6 fields"),
    ("trials.yaml", "trials: [\n", "invalid YAML"),
    ("trials.yaml", "trials:\n  - {id: a, radius: 1, speaker: true, target: [0, 0]}\n", "target must be"),
    ("trials.yaml", "just text\n", "'trials' list"),
])
def test_malformed_trials_file_exits_2(tmp_path, name, text, message):
    d = tmp_path / "data"
    d.mkdir()
    (d / name).write_text(text)
    write_csv(d / "a.csv", *line_flight())
    with pytest.raises(ConfigError, match=None) as info:
        read_trials_file(d / name)
    assert message in str(info.value)
    code, _, err = run_cli([str(d), "--out", str(tmp_path / "o")])
    assert code == 2 and message in _one_error(err)
    assert not (tmp_path / "o" / "result.json").exists()


def test_two_trials_files_is_an_error(tmp_path):
    d = make_dataset(tmp_path / "data", "csv")
    write_trials_yaml(d / "trials.yaml", [("a1", 0.5, True)])
    code, _, err = run_cli([str(d), "--out", str(tmp_path / "o")])
    assert code == 2 and "more than one trials file" in _one_error(err)


# ----------------------------------------------------------------------------- the shipped example
@pytest.fixture(scope="module")
def example_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bat_example")
    code, stdout, stderr = run_cli(["--example", "--out", str(out)])
    return code, stdout, stderr, out


def test_example_end_to_end(example_run):
    code, stdout, stderr, out = example_run
    assert code == 0 and stderr == "", stderr
    assert "SYNTHETIC" in stdout and "Table 2.1" in stdout
    data = json.loads((out / "result.json").read_text(encoding="utf-8"),
                      parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    assert set(cli_bat.RESULT_KEYS) <= set(data)
    assert data["synthetic"] is True and "SYNTHETIC" in data["description"]
    assert data["skipped"] == []
    assert [r["radius"] for r in data["table"]] == [0.5, 0.75, 1.0]
    totals = [(r["speaker_plays"]["total"], r["speaker_silent"]["total"]) for r in data["table"]]
    assert totals == [(3, 3)] * 3
    # the generator's DESIGN table
    succ = [(r["speaker_plays"]["successful"], r["speaker_silent"]["successful"]) for r in data["table"]]
    assert succ == [(1, 2), (2, 1), (2, 1)]
    trials = data["trials"]
    assert len(trials) == 18 and all(t["trial"].startswith("syn-") for t in trials)
    for t in trials:
        assert t["entry"] is not None and t["inside_denied_area"]["curvature_mean"] > 0
        assert 0 < t["inside_denied_area"]["straightness"] <= 1
        if t["success"]:
            c = t["comparison"]
            assert set(c["distance"]) == {"mean", "max", "hausdorff"}
            assert c["terminal_distance_to_target"] <= 0.1 + 1e-9
            assert np.allclose(c["start_state"][:3], t["entry"]["position"])
            assert np.allclose(c["start_state"][3:], t["entry"]["velocity"])
            assert c["distance"]["mean"] < 0.1
        else:
            assert t["comparison"] is None
    figures = data["figures"]
    assert {"fig2_4_radius_0.5m.png", "fig2_4_radius_0.75m.png", "fig2_4_radius_1m.png"} <= set(figures)
    assert sum(f.startswith("comparison_") for f in figures) == sum(t["success"] for t in trials)
    for f in figures:
        assert (out / f).stat().st_size > 10_000 and (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_example_data_is_small_and_labelled():
    from twostage.bat.dataset import example_dir

    d = example_dir()
    files = sorted(p for p in d.iterdir() if p.is_file())
    assert sum(p.stat().st_size for p in files) < 300_000
    ds = load_dataset(d)
    assert ds.synthetic and not ds.skipped and len(ds.recordings) == 18
    for rec in ds.recordings:
        assert any("SYNTHETIC" in c for c in rec.comments)
        assert np.median(np.diff(rec.t)) == pytest.approx(DT)
