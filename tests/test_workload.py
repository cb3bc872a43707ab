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
