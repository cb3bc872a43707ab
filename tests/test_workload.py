"""Issue 21 (work estimates before work): sizes inside the documented ranges that would exhaust the machine are
refused in one line naming the key, within a second, before anything is allocated; the default example passes."""
from __future__ import annotations

import time

import pytest

import twostage as ts
from twostage.config.quadrotor import parse_settings


def _ch6(**sections):
    cfg = ts.example("thesis-ch6")
    for sec, vals in sections.items():
        node = cfg.setdefault(sec, {})
        for k, v in vals.items():
            if isinstance(v, dict):
                node.setdefault(k, {}).update(v)
            else:
                node[k] = v
    return cfg


@pytest.mark.parametrize("sections, key", [
    (dict(inner={"facets": 10_000_000}), "inner.facets"),
    (dict(model={"identification": {"duration": 1e9}}), "model.identification.duration"),
    (dict(timing={"Ts": 1e-6, "switch_time": 2.0, "terminal_time": 3.0}), "timing.Ts"),
])
def test_oversized_runs_are_refused_before_work(sections, key):
    parse_settings(_ch6())  # warm (imports); then the refusal itself allocates nothing and takes milliseconds
    t = time.perf_counter()
    with pytest.raises(ts.ConfigError, match=rf"^{key}: the run would need about .* over the limit"):
        parse_settings(_ch6(**sections))
    assert time.perf_counter() - t < 5.0  # a guard against allocating or solving first (loaded CI machines)


def test_limit_is_configurable(monkeypatch):
    monkeypatch.setenv("TWOSTAGE_MEMORY_LIMIT_GB", "1e-6")  # 1 kB: even the example is refused
    with pytest.raises(ts.ConfigError, match="over the limit of"):
        parse_settings(_ch6())
    monkeypatch.setenv("TWOSTAGE_MEMORY_LIMIT_GB", "lots")
    with pytest.raises(ts.ConfigError, match="TWOSTAGE_MEMORY_LIMIT_GB: must be a number"):
        parse_settings(_ch6())


def test_the_example_fits():
    kw, options = parse_settings(_ch6())
    assert kw["facets"] >= 3 and options["trials"] >= 1


# ----------------------------------------------------------------------------- the same estimates from Python
@pytest.mark.parametrize("field, value, key", [
    ("facets", 10_000_000, "facets"),
    ("ident_duration", 1e9, "ident_duration"),
])
def test_python_constructor_refuses_before_work(field, value, key, monkeypatch):
    import dataclasses

    from twostage.quadrotor import problem as qp
    from twostage.quadrotor.settings import ExperimentSettings

    monkeypatch.setattr(qp.QuadrotorDeniedAreaProblem, "_identify",
                        lambda self: (_ for _ in ()).throw(AssertionError("identification started")))
    st = dataclasses.replace(ExperimentSettings(), **{field: value})
    with pytest.raises(ts.ConfigError, match=rf"^{key}: the run would need about .* over the limit"):
        ts.QuadrotorDeniedAreaProblem(st)


@pytest.mark.parametrize("kw, message", [
    (dict(trials=10 ** 9), r"^trials: must be at most 1000000, got 1000000000$"),
    (dict(trials=0), r"^trials: must be at least 1, got 0$"),
    (dict(seed=-1), r"^seed: must be at least 0, got -1$"),
    (dict(workers=10 ** 5), r"^workers: must be at most 1024"),
])
def test_python_flights_refused_before_any_flight(kw, message, monkeypatch):
    """The counts of solve_quadrotor_denied_area as the YAML's simulation keys, before any flight (a problem
    object without its built parts: nothing else of it is read before the checks)."""
    from twostage.quadrotor import experiment
    from twostage.quadrotor.settings import ExperimentSettings

    monkeypatch.setattr(experiment, "run_tasks", lambda *a, **k: (_ for _ in ()).throw(AssertionError("flew")))
    pr = object.__new__(ts.QuadrotorDeniedAreaProblem)
    pr.settings = ExperimentSettings()
    with pytest.raises(ts.ConfigError, match=message):
        ts.solve_quadrotor_denied_area(pr, **kw)


def test_python_flight_logs_estimate(monkeypatch):
    import dataclasses

    from twostage.quadrotor import experiment
    from twostage.quadrotor.settings import ExperimentSettings

    monkeypatch.setattr(experiment, "run_tasks", lambda *a, **k: (_ for _ in ()).throw(AssertionError("flew")))
    pr = object.__new__(ts.QuadrotorDeniedAreaProblem)
    pr.settings = dataclasses.replace(ExperimentSettings(), hold_time=1e5)   # 5e6 samples per flight
    with pytest.raises(ts.ConfigError, match=r"^Ts: the run would need about .*5e\+06 samples per flight x 100 flights"):
        ts.solve_quadrotor_denied_area(pr, trials=100)
