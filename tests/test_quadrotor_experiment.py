"""Section 6.4.7 experiment: config builder, a short Monte Carlo run, result.json, figures."""
from __future__ import annotations

import copy
import io
import json
import re
import struct

import numpy as np
import pytest

from twostage import ConfigError
from twostage import codegen
from twostage.config.loader import load_config
from twostage.config.quadrotor import build_quadrotor_denied_area, override_quadrotor_denied_area
from twostage.denied import DeniedAreaProblem
from twostage.examples import example_description, example_path, list_examples
from twostage.jsonio import dumps, strip_volatile
from twostage.parallel import ExecutorError
from twostage.quadrotor import experiment as E
from twostage.quadrotor import problem as QP
from twostage.quadrotor import result as QR
from twostage.quadrotor.result import QuadrotorDeniedAreaResult
from twostage.results import PartialResult, Result


def example_cfg() -> dict:
    return copy.deepcopy(load_config(example_path("thesis-ch6")))


@pytest.fixture(scope="module")
def built():
    return build_quadrotor_denied_area(example_cfg())


@pytest.fixture(scope="module")
def run(built):
    problem, _ = built
    result = E.solve_quadrotor_denied_area(problem, trials=3, seed=0)
    return result, result.to_dict()


# ----------------------------------------------------------------------------- the example
def test_example_is_listed_and_builds(built):
    assert "thesis-ch6" in list_examples()
    assert "6.4.7" in example_description("thesis-ch6")
    problem, options = built
    assert options == {"trials": 50, "seed": 0, "workers": 1}
    st = problem.settings
    assert (st.Ns, st.N, st.inner_steps) == (75, 125, 50)
    assert (st.denied_radius, st.target_radius, st.set_horizon, st.set_kind) == (1.5, 0.6, 25, "approximate")
    np.testing.assert_array_equal(st.Q_matrix(), np.diag([1.0, 1.0, 10.0, 10.0]))
    np.testing.assert_array_equal(st.R_matrix(), np.eye(2))
    m = problem.model
    # the identified Ar.Drone: b ~ -+g (x'' = -g phi, y'' = g theta), drag ~ 0.3 1/s, 4 samples of delay
    assert m.b_x < 0 < m.b_y and abs(abs(m.b_x) / 9.81 - 1) < 0.1 and abs(abs(m.b_y) / 9.81 - 1) < 0.1
    assert -0.5 < m.a_x < 0 and -0.5 < m.a_y < 0
    assert m.delay_steps == 4 and problem.d == 4 and problem.Aa.shape == (12, 12)
    assert problem.identification["flights"] == 5 and problem.W.origin_inside
    # pW_bar_25 fits in the target polygon, pW_bar_50 would not
    sizes = {(z["set"], z["horizon"]): max(z["halfwidths"]) for z in problem.set_sizes}
    assert sizes[("approximate", 25)] < 0.5 < 0.6 < sizes[("approximate", 50)]
    assert problem.p9_margin > 0


def test_delay_augmented_model_matches_delayed_inputs():
    rng = np.random.default_rng(1)
    Ad, Bd = rng.normal(size=(4, 4)) * 0.3, rng.normal(size=(4, 2))
    d = 3
    Aa, Ba = QP.delay_augmented(Ad, Bd, d)
    U = rng.normal(size=(20, 2))
    s = rng.normal(size=4)
    hist = rng.normal(size=(d, 2))                        # u_{-1}, u_{-2}, u_{-3}
    z = np.concatenate([s] + list(hist))
    past = list(hist[::-1]) + list(U)                     # u_{-3} .. u_{19}
    for k in range(20):
        s = Ad @ s + Bd @ past[k]                         # u_{k-d}
        z = Aa @ z + Ba @ U[k]
        np.testing.assert_allclose(z[:4], s, atol=1e-12)
    A0, B0 = QP.delay_augmented(Ad, Bd, 0)
    np.testing.assert_array_equal(A0, Ad)
    np.testing.assert_array_equal(B0, Bd)


# ----------------------------------------------------------------------------- planner
def test_planner_certified_and_lands_on_its_states(built):
    problem, _ = built
    st = problem.settings
    rng = np.random.default_rng(3)
    for _ in range(4):
        ang, rad = rng.uniform(0, 2 * np.pi), rng.uniform(*st.start_radius)
        s0 = np.array([rad * np.cos(ang), rad * np.sin(ang), 0.0, 0.0])
        plan = problem.plan(s0)
        assert plan.p4.strong_duality and plan.p4.gap <= 1e-6 * max(1.0, abs(plan.value))
        assert np.linalg.norm(plan.r_Ns[:2]) == pytest.approx(st.denied_radius + st.switch_margin, abs=1e-6)
        assert np.linalg.norm(plan.r_N[:2]) <= st.target_radius + 1e-6
        # (5.5a) and (5.5b) on the linear planner model reach r_Ns at Ns and r_N at N
        np.testing.assert_allclose(plan.outer_states[0], s0, atol=1e-12)
        np.testing.assert_allclose(plan.outer_states[st.Ns], plan.r_Ns, atol=1e-6)
        np.testing.assert_allclose(plan.inner_states[-1], plan.r_N, atol=1e-6)
        # the same (EP5) through DeniedAreaProblem's own cast into (P4)
        W = {"vertices": np.vstack([np.zeros(4), 1e-8 * np.eye(4), -1e-8 * np.eye(4)])}
        ref = DeniedAreaProblem(A=problem.A, B=problem.B, Ts=st.Ts, Q=st.Q_matrix(), R=st.R_matrix(), D_p=np.eye(2),
                                d1=problem.d1_plan, d2=st.target_radius, x0=s0, W=W, Ns_max=st.Ns,
                                inner_steps=st.inner_steps).nominal_plan(st.Ns)
        np.testing.assert_allclose(plan.r_Ns, ref.r_Ns, atol=1e-5)
        np.testing.assert_allclose(plan.r_N, ref.r_N, atol=1e-5)
        assert plan.value == pytest.approx(ref.value, rel=1e-6)


# ----------------------------------------------------------------------------- Monte Carlo
def test_three_flights_reach_the_target(run, built):
    result, data = run
    problem, _ = built
    assert len(result.records) == 3
    for r in result.records:
        assert r.switch_outside and r.success, (r.index, r.switch_radius, r.terminal_distance)
        assert r.p9_status == "optimal" and r.p4_certified
        assert not r.entered_denied_early and r.inside_psts
        # the predicted switching state used by (P9) is close to the true one
        assert np.linalg.norm(r.switch_state_used[:2] - r.switch_state_true[:2]) < 0.05
        # the last d inner commands are zero (they could only act after N)
        np.testing.assert_allclose(r.inner_commands[-problem.d:], 0.0, atol=1e-9)
        np.testing.assert_allclose(r.attitude_commands[problem.settings.Ns:problem.settings.N],
                                   r.inner_commands, atol=1e-12)
    s = data["summary"]
    assert s["trials"] == 3 and s["target_rate"] == 1.0 and s["switch_outside_rate"] == 1.0


def test_result_dict_keys_and_strict_json(run):
    _, data = run
    text = json.dumps(data, allow_nan=False)
    back = json.loads(text)
    for key in ("trials", "target_rate", "switch_outside_rate"):
        assert key in back["summary"]
    for key in ("planner_ms_median", "planner_ms_max", "p9_us_median", "p9_us_max", "p9_backend"):
        assert key in back["timing"]
    assert back["timing"]["p9_backend"] in ("compiled", "interpreted")
    assert back["timing"]["planner_ms_median"] > 0 and back["timing"]["p9_us_median"] > 0
    K = back["problem_data"]["N"] + back["problem_data"]["hold_steps"]
    for tr in back["trials"]:
        for key in ("success", "switch_time", "terminal_position", "t", "positions"):
            assert key in tr
        assert tr["switch_time"] == pytest.approx(1.5)
        assert len(tr["t"]) == K + 1 and np.shape(tr["positions"]) == (K + 1, 2)
        assert tr["terminal_position"] == tr["positions"][back["problem_data"]["N"]]


def test_p9_runs_compiled(run):
    result, data = run
    if codegen.find_compiler() is None:
        pytest.skip("no C compiler: (P9) falls back to the interpreted backend")
    assert data["timing"]["p9_backend"] == "compiled"
    assert data["timing"]["p9_raw_us_median"] is not None
    assert all(r.p9_backend == "compiled" for r in result.records)


def test_trials_do_not_depend_on_workers(built, run):
    """The same flights (3 >= 2) in this process and in 2 worker processes: result.json byte-identical
    once the volatile keys (times, worker counts) are removed."""
    problem, _ = built
    result, data = run
    two = E.solve_quadrotor_denied_area(problem, trials=3, seed=0, workers=2)
    for a, b in zip(result.records, two.records):
        assert a.index == b.index
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-9)
        np.testing.assert_allclose(a.inner_commands, b.inner_commands, atol=1e-9)
    assert two.workers == 2 and data["timing"]["workers"] == 1
    assert dumps(strip_volatile(two.to_dict())) == dumps(strip_volatile(data))


def test_two_flights_identical_for_any_worker_count(built):
    problem, _ = built
    one = E.solve_quadrotor_denied_area(problem, trials=2, seed=5, workers=1)
    two = E.solve_quadrotor_denied_area(problem, trials=2, seed=5, workers=2)
    assert [r.index for r in two.records] == [0, 1]
    assert dumps(strip_volatile(one.to_dict())) == dumps(strip_volatile(two.to_dict()))


class _StopAfter:
    """A progress object that presses Ctrl-C after ``n`` finished flights (and records its calls)."""

    def __init__(self, n: int):
        self.n, self.calls = n, []

    def start(self, label):
        self.calls.append(("start", label))

    def __call__(self, done, total, record):
        self.calls.append(("done", done, total, record.index))
        if done >= self.n:
            raise KeyboardInterrupt

    def finish(self):
        self.calls.append(("finish",))


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_keeps_exactly_the_finished_flights(built, run, workers):
    problem, _ = built
    _, data = run
    progress = _StopAfter(1)
    with pytest.raises(PartialResult) as info:
        E.solve_quadrotor_denied_area(problem, trials=3, seed=0, workers=workers, progress=progress)
    partial = info.value.result
    assert isinstance(partial, QuadrotorDeniedAreaResult) and partial.partial
    assert info.value.what == "1 finished flight(s)"
    assert len(partial.records) == 1
    got = partial.to_dict()
    assert got["partial"] is True and "partial" not in data
    assert got["summary"]["trials"] == 1 and len(got["trials"]) == 1
    # the finished flight is the one the complete run has at that index
    index = got["trials"][0]["index"]
    assert progress.calls[0] == ("start", E.PROGRESS_LABEL) and progress.calls[-1] == ("finish",)
    assert progress.calls[1] == ("done", 1, 3, index)
    assert strip_volatile(got["trials"][0]) == strip_volatile(data["trials"][index])
    # its summary says what it is
    assert "partial result: interrupted by the user after 1 finished flight(s)" in partial.summary()


def test_a_dead_worker_keeps_exactly_the_finished_flights(built, run):
    """A flight worker SIGKILLed once the first flight is in: an ExecutorError (one line) whose
    ``partial`` holds the finished flights, each the one the complete run has at its index."""
    import os

    from test_runtime import _workers       # the live loky workers (a zombie or a vanished child skipped)

    problem, _ = built
    _, data = run

    def kill_a_worker(done, total, record):
        if done == 1:
            _workers(os.getpid())[0].kill()

    with pytest.raises(ExecutorError) as info:
        E.solve_quadrotor_denied_area(problem, trials=3, seed=0, workers=2, progress=kill_a_worker)
    assert "a worker process died" in str(info.value) and "\n" not in str(info.value)
    partial = info.value.partial
    assert isinstance(partial, QuadrotorDeniedAreaResult) and partial.partial
    k = len(partial.records)
    assert 1 <= k < 3 and info.value.what == f"{k} finished flight(s)"
    got = partial.to_dict()
    assert got["partial"] is True and got["partial_reason"] == "a worker process died"
    for t in got["trials"]:
        assert strip_volatile(t) == strip_volatile(data["trials"][t["index"]])
    assert f"partial result: a worker process died after {k} finished flight(s)" in partial.summary()


def test_result_face(run):
    result, data = run
    assert isinstance(result, Result) and result.kind == "quadrotor_denied_area"
    assert result.to_dict() == data and "partial" not in data
    text = repr(result)
    assert len(text) < 200 and "\n" not in text and "flights=3" in text and "targets_reached=3" in text
    assert result.statistics == data["summary"] and result.timing == data["timing"]
    buf = io.StringIO()
    QR.summarize_quadrotor_denied_area(data, buf)
    assert result.summary() == buf.getvalue()
    from matplotlib.figure import Figure

    figs = result.plot()
    assert sorted(figs) == sorted(["fig6_11_trajectory.png", "fig6_11_all_trials.png",
                                   "fig6_11_terminal_errors.png", "fig6_12_attitude.png", "time_series.png"])
    assert all(isinstance(f, Figure) for f in figs.values())


def test_summary_and_overrides(run):
    import io

    _, data = run
    buf = io.StringIO()
    QR.summarize_quadrotor_denied_area(data, buf)
    text = buf.getvalue()
    assert "target reached" in text and "3/3" in text and "switched outside" in text
    assert "planner (EP5, Algorithm 1)" in text and "(P9)" in text
    opts = override_quadrotor_denied_area({"trials": 50, "seed": 0, "workers": 1}, {"trials": 7, "workers": 2})
    assert opts == {"trials": 7, "seed": 0, "workers": 2}


def _png_size(path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def test_figures_written(run, tmp_path):
    _, data = run
    paths = QR.plot_quadrotor_denied_area(data, tmp_path)
    names = sorted(p.name for p in paths)
    assert names == sorted(["fig6_11_trajectory.png", "fig6_11_all_trials.png", "fig6_11_terminal_errors.png",
                            "fig6_12_attitude.png", "time_series.png"])
    for p in paths:
        assert p.stat().st_size > 20_000
        w, h = _png_size(p)
        assert w > 500 and h > 500


# ----------------------------------------------------------------------------- configuration errors
def _set(cfg: dict, path: str, value) -> dict:
    keys = path.split(".")
    node = cfg
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    node[keys[-1]] = value
    return cfg


def _drop(cfg: dict, path: str) -> dict:
    keys = path.split(".")
    node = cfg
    for k in keys[:-1]:
        node = node[k]
    del node[keys[-1]]
    return cfg


@pytest.mark.parametrize("edit, key", [
    (lambda c: _set(c, "bogus", 1), "bogus"),
    (lambda c: _set(c, "planner.swich_margin", 0.1), "planner.swich_margin"),
    (lambda c: _set(c, "model.identification.durration", 30), "model.identification.durration"),
    (lambda c: _drop(c, "timing.Ts"), "timing.Ts"),
    (lambda c: _drop(c, "areas"), "areas"),
    (lambda c: _set(c, "problem", "quadrotor_denied"), "problem"),
    (lambda c: _set(c, "areas.target_radius", "big"), "areas.target_radius"),
    (lambda c: _set(c, "areas.target_radius", 2.0), "areas.target_radius"),
    (lambda c: _set(c, "timing.switch_time", 1.51), "timing.switch_time"),
    (lambda c: _set(c, "timing.terminal_time", 1.5), "timing.terminal_time"),
    (lambda c: _set(c, "weights.Q", [1, 1, 10]), "weights.Q"),
    (lambda c: _set(c, "weights.R", -1), "weights.R"),
    (lambda c: _set(c, "model.source", "sysid"), "model.source"),
    (lambda c: _set(_set(c, "model.source", "thesis"), "model.delay", "auto"), "model.delay"),
    (lambda c: _set(c, "perturbation.set_horizon", 51), "perturbation.set_horizon"),
    (lambda c: _set(c, "perturbation.set", "box"), "perturbation.set"),
    (lambda c: _set(c, "planner.solver", "sedumi"), "planner.solver"),
    (lambda c: _set(c, "inner.backend", "cvxgen"), "inner.backend"),
    (lambda c: _set(c, "inner.facets", 2), "inner.facets"),
    (lambda c: _set(c, "outer.acceleration_feedforward", "yes"), "outer.acceleration_feedforward"),
    (lambda c: _set(c, "simulation.trials", 0), "simulation.trials"),
    (lambda c: _set(c, "simulation.start_radius", [1.0, 3.0]), "simulation.start_radius"),
    (lambda c: _set(c, "simulation.noise", {"positon": 1e-3}), "simulation.noise.positon"),
    (lambda c: _set(c, "simulation.noise", "loud"), "simulation.noise"),
    (lambda c: _set(c, "simulation.disturbance", -0.1), "simulation.disturbance"),
])
def test_bad_config_names_the_key(edit, key):
    cfg = edit(example_cfg())
    with pytest.raises(ConfigError) as info:
        build_quadrotor_denied_area(cfg)
    assert str(info.value).startswith(key), str(info.value)


def test_psts_that_does_not_fit_is_a_config_error():
    # pW_bar_50 (6.35) is about twice the target radius: (P9) infeasible, reported at build time
    cfg = _set(example_cfg(), "perturbation.set_horizon", 50)
    cfg["model"]["identification"]["duration"] = 20
    with pytest.raises(ConfigError, match=r"^perturbation.set_horizon: the propagated set"):
        build_quadrotor_denied_area(cfg)


_TIMING_LINE = re.compile(r"(ms|us| s\b|Wall time|Wrote |wall)")


def _untimed(text: str) -> list[str]:
    return [line for line in text.splitlines() if not _TIMING_LINE.search(line)]


def test_cli_solves_the_thesis_ch6_example(tmp_path, capsys, built):
    """`twostage solve --example thesis-ch6` through the real CLI registry (2 flights); the library's
    result of the same flights has the same result.json (volatile keys aside) and prints the same
    summary (timing lines aside)."""
    from twostage.cli.app import main

    capsys.readouterr()
    assert main(["solve", "--example", "thesis-ch6", "--trials", "2", "--out", str(tmp_path), "--no-plots"]) == 0
    printed = capsys.readouterr().out
    data = json.loads((tmp_path / "result.json").read_text())
    problem, _ = built
    result = E.solve_quadrotor_denied_area(problem, trials=2, seed=0)
    summary = result.summary()
    assert summary.startswith("Quadrotor denied-area experiment") and "target reached" in summary
    body = printed[printed.index("Quadrotor denied-area experiment"):printed.index("\nWrote ")]
    assert _untimed(body) == _untimed(summary)
    assert len(_untimed(summary)) > 15
    mine = strip_volatile(result.to_dict())
    theirs = strip_volatile({k: v for k, v in data.items()
                             if k not in ("warnings", "version", "config", "config_source", "environment")})
    assert mine == theirs
    assert data["summary"]["trials"] == 2
    assert data["summary"]["target_rate"] == 1.0 and data["summary"]["switch_outside_rate"] == 1.0
    assert data["timing"]["p9_backend"] in ("compiled", "interpreted")
    assert {"success", "switch_time", "terminal_position", "t", "positions"} <= set(data["trials"][0])
