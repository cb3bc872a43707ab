"""Command line: usage, exit codes, one-line errors, and end-to-end solves.

The thesis example is solved once per session (module fixture); it is the slowest test.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from twostage import ConfigError, SolverError, __version__
from twostage.cli import app as cli
from twostage.cli.app import main
from twostage.config import registry
from twostage.config.loader import load_config


def run(argv) -> tuple[int, str, str]:
    """Run the CLI in-process, capturing stdout and stderr (usable from module fixtures)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def one_error_line(err: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _strict_json(path):
    def reject(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(path.read_text(encoding="utf-8"), parse_constant=reject)


# ----------------------------------------------------------------------------- usage
def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"twostage {__version__}"


def test_help(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "solve" in out and "examples" in out


def test_examples_lists_descriptions():
    code, out, err = run(["examples"])
    assert code == 0 and err == ""
    line = next(ln for ln in out.splitlines() if ln.startswith("thesis-ch4"))
    assert "Section 4.4" in line


def test_examples_prints_yaml_that_loads(tmp_path):
    code, out, _ = run(["examples", "thesis-ch4"])
    assert code == 0
    path = tmp_path / "copy.yaml"
    path.write_text(out)
    assert load_config(path)["problem"] == "time_costly"


@pytest.mark.parametrize(
    "argv, fragment",
    [
        ([], "missing command"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
        (["solve"], "give a configuration file or --example NAME"),
        (["solve", "a.yaml", "--example", "thesis-ch4"], "not allowed with argument"),
        (["solve", "--example"], "argument --example: expected one argument"),
        (["solve", "--example", "thesis-ch4", "--bogus"], "unrecognized arguments: --bogus"),
    ],
)
def test_usage_errors_are_one_line(argv, fragment):
    code, out, err = run(argv)
    assert code == 2
    line = one_error_line(err)
    assert line.startswith("twostage: error: ") and fragment in line


def test_out_is_a_file(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run(["solve", "--example", "thesis-ch4", "--out", str(blocker)])
    assert code == 2
    assert one_error_line(err) == f"twostage: error: --out: {blocker} exists and is not a directory"


def test_cli_dispatches_through_the_one_registry():
    assert not hasattr(cli, "PROBLEM_KINDS") and cli.registry is registry


# ----------------------------------------------------------------------------- failure exit codes
def _patch_solve(monkeypatch, exc):
    def boom(problem, **options):
        raise exc
    kind = dataclasses.replace(registry.PROBLEMS["time_costly"], solve=boom)
    monkeypatch.setitem(registry.PROBLEMS, "time_costly", kind)


@pytest.mark.parametrize(
    "exc, code, prefix",
    [
        (SolverError("SDP relaxation failed:\n status infeasible"), 3,
         "twostage: solver error: SDP relaxation failed: status infeasible"),
        (KeyboardInterrupt(), 130, "twostage: interrupted"),
        (RuntimeError("boom"), 1, "twostage: internal error: RuntimeError: boom"),
        (ConfigError("tolerance: must be positive"), 2, "twostage: error: tolerance: must be positive"),
    ],
)
def test_failures_map_to_exit_codes(monkeypatch, tmp_path, exc, code, prefix):
    monkeypatch.delenv("TWOSTAGE_DEBUG", raising=False)
    _patch_solve(monkeypatch, exc)
    rc, _, err = run(["solve", "--example", "thesis-ch4", "--out", str(tmp_path)])
    assert rc == code
    assert one_error_line(err).startswith(prefix)
    assert not (tmp_path / "result.json").exists()


def test_debug_shows_traceback(monkeypatch, tmp_path):
    monkeypatch.setenv("TWOSTAGE_DEBUG", "1")
    _patch_solve(monkeypatch, RuntimeError("boom"))
    rc, _, err = run(["solve", "--example", "thesis-ch4", "--out", str(tmp_path)])
    assert rc == 1
    assert "Traceback" in err and err.splitlines()[-1] == "twostage: internal error: RuntimeError: boom"


# ----------------------------------------------------------------------------- end to end
RESULT_KEYS = {"problem", "tf", "switching_state", "terminal_state", "cost_total", "cost_terms", "certificate",
               "bisection", "trajectory", "config", "version"}


@pytest.fixture(scope="module")
def thesis_run(tmp_path_factory):
    """``twostage solve --example thesis-ch4`` once: (exit code, stdout, stderr, out dir)."""
    out_dir = tmp_path_factory.mktemp("thesis-ch4")
    code, out, err = run(["solve", "--example", "thesis-ch4", "--out", str(out_dir)])
    return code, out, err, out_dir


def test_thesis_example_exit_and_files(thesis_run):
    code, out, err, out_dir = thesis_run
    assert code == 0, err
    assert "Traceback" not in err
    for name in ("result.json", "fig4_3_bisection.png", "fig4_4_objective.png", "fig4_5_trajectory.png"):
        path = out_dir / name
        assert path.is_file() and path.stat().st_size > 1000, name
    assert not (out_dir / "fig4_5_trajectory_3d.png").exists()
    with open(out_dir / "fig4_5_trajectory.png", "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_thesis_example_result_json(thesis_run):
    *_, out_dir = thesis_run
    res = _strict_json(out_dir / "result.json")
    assert RESULT_KEYS <= set(res)
    assert res["problem"] == "time_costly" and res["version"] == __version__
    assert set(res["cost_terms"]) >= {"outer", "inner", "time"}
    assert set(res["certificate"]) >= {"method", "strong_duality", "gap"}
    assert set(res["trajectory"]) >= {"t", "x", "u"}
    assert res["bisection"] and all({"tf", "cost", "interval"} <= set(b) for b in res["bisection"])
    assert res["config"]["problem"] == "time_costly" and res["config"]["x0"] == [8, -3, 0, 2]
    # thesis Section 4.4: tf* = 3.417, r*(t0)_p = (3.963, -0.542), minimum cost 187.486
    assert abs(res["tf"] - 3.417) <= 0.01
    np.testing.assert_allclose(res["switching_state"][:2], [3.963, -0.542], atol=0.01)
    assert 150 < res["cost_total"] <= 187.486 + 1e-6
    terms = res["cost_terms"]
    assert terms["outer"] + terms["inner"] + terms["time"] == pytest.approx(res["cost_total"], rel=1e-12)
    assert terms["time"] == pytest.approx(200 * (res["tf"] - 3.0), rel=1e-12)
    assert res["certificate"]["strong_duality"] is True
    # the trajectory ends in the target, crossing the time-costly boundary at t0
    x = np.array(res["trajectory"]["x"])
    assert np.linalg.norm(x[-1, :2]) <= 1.0 + 1e-6
    assert np.linalg.norm(res["switching_state"][:2]) == pytest.approx(4.0, abs=1e-6)


def test_thesis_example_summary(thesis_run):
    code, out, _, out_dir = thesis_run
    assert code == 0
    for fragment in ("tf = 3.4", "inner-stage duration", "switching state", "terminal state", "outer stage",
                     "inner stage", "time cost", "total", "strong duality: yes", "bisection", "global search",
                     "Simulation checks", "Timing", str(out_dir / "result.json")):
        assert fragment in out, fragment


USER_3D = """\
# 3-D double integrator, elliptical areas
problem: time_costly
dynamics: {preset: double_integrator, dim: 3}
weights:
  Q: [1, 1, 1, 0.5, 0.5, 0.5]
  R: 1
areas:
  D_p: [[1.0, 0.2, 0.0], [0.2, 2.0, 0.0], [0.0, 0.0, 0.5]]
  d1: 4
  d2: 1
x0: [8, -3, 2, 0, 2, 0]
t0: 3
T: 2
time_cost: [0, 100]
solver: {tolerance: 1e-4, scan_points: 40}
"""


@pytest.fixture(scope="module")
def user_3d(tmp_path_factory):
    """``twostage solve my3d.yaml --no-plots`` once: (exit code, stdout, stderr, config path, out dir)."""
    work = tmp_path_factory.mktemp("user3d")
    cfg_path = work / "my3d.yaml"
    cfg_path.write_text(USER_3D)
    out_dir = work / "res"
    return (*run(["solve", str(cfg_path), "--out", str(out_dir), "--no-plots"]), cfg_path, out_dir)


def test_user_yaml_3d_no_plots(user_3d):
    code, out, err, cfg_path, out_dir = user_3d
    assert code == 0, err
    assert "Traceback" not in err
    res = _strict_json(out_dir / "result.json")
    assert list(out_dir.glob("*.png")) == []
    assert RESULT_KEYS <= set(res)
    D_p = np.array(yaml.safe_load(USER_3D)["areas"]["D_p"])
    r0, rf = np.array(res["switching_state"]), np.array(res["terminal_state"])
    assert len(r0) == 6 and len(rf) == 6
    assert r0[:3] @ D_p @ r0[:3] == pytest.approx(16.0, rel=1e-6)  # on the time-costly boundary
    assert rf[:3] @ D_p @ rf[:3] <= 1.0 + 1e-6  # inside the target
    assert 3.0 < res["tf"] <= 5.0
    assert res["config_source"] == str(cfg_path)
    assert "tf = " in out


def test_user_yaml_3d_plots(user_3d, tmp_path):
    """The plotting functions on a p = 3 result (the one of test_user_yaml_3d_no_plots): projection and
    3-D axes figures."""
    from twostage.plotting.timecostly import figures_time_costly, plot_time_costly

    code, _, err, _, out_dir = user_3d
    assert code == 0, err
    res = _strict_json(out_dir / "result.json")
    figs = figures_time_costly(res)
    assert list(figs) == ["fig4_5_trajectory.png", "fig4_5_trajectory_3d.png", "fig4_4_objective.png",
                          "fig4_3_bisection.png", "time_series.png"]
    ax3, = figs["fig4_5_trajectory_3d.png"].axes
    arcs = {ln.get_label(): np.column_stack(ln.get_data_3d()) for ln in ax3.get_lines()}
    x = np.array(res["trajectory"]["x"])[:, :3]
    k = len(arcs["outer stage"])
    assert np.array_equal(arcs["outer stage"], x[:k]) and np.array_equal(arcs["inner stage"], x[k - 1:])
    paths = plot_time_costly(res, tmp_path / "figs")
    assert [p.name for p in paths] == list(figs)
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == sorted(figs)
    assert all(p.stat().st_size > 1000 for p in paths)


def _console_command() -> list[str]:
    """The installed ``twostage`` console script next to this Python, else ``python -c main()``."""
    script = Path(sys.executable).with_name("twostage")
    if script.is_file():
        return [str(script)]
    return [sys.executable, "-c", "import sys; from twostage.cli.app import main; sys.exit(main())"]


def test_console_script_entry_point(tmp_path):
    """The console script: exit status and one-line stderr (one process start; the commands themselves
    are tested in-process above)."""
    env = {k: v for k, v in os.environ.items() if k != "TWOSTAGE_DEBUG"}
    bad = tmp_path / "bad.yaml"
    bad.write_text("- not a mapping\n")
    proc = subprocess.run(_console_command() + ["solve", str(bad)], capture_output=True, text=True, env=env,
                          timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip() == f"twostage: error: {bad}: the top level must be a mapping of keys, got a list"


def test_ctrl_c_inside_a_c_extension_is_an_interrupt(monkeypatch, tmp_path):
    """Ctrl-C while CasADi runs can surface as a SystemError chained to the KeyboardInterrupt."""
    def boom(problem, **options):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise SystemError("DM.__array__ returned a result with an exception set")
    monkeypatch.setitem(registry.PROBLEMS, "time_costly", dataclasses.replace(registry.PROBLEMS["time_costly"],
                                                                              solve=boom))
    code, _, err = run(["solve", "--example", "thesis-ch4", "--out", str(tmp_path)])
    assert code == 130 and one_error_line(err) == "twostage: interrupted: stopped by the user"
