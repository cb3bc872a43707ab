"""Issue 20: ``twostage bench pmpc --config FILE`` times any ``denied_area`` configuration, with the same
record fields as the thesis-ch5 default (checked here on a short off-centre layout), and refuses other files."""
from __future__ import annotations

import json

import pytest

from twostage import bench
from twostage.cli.app import main
from twostage.errors import ConfigError

CONFIG = """\
problem: denied_area
dynamics:
  A: [[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]]
  B: [[0, 0], [0, 0], [1, 0], [0, 1]]
  Ts: 0.1
weights: {Q: 1, R: 1}
areas:
  area: {shape: [[1.0, 0.2], [0.2, 0.8]], radius: 4.0, center: [0.5, 0.2]}
  target: {shape: [[2.0, 0.3], [0.3, 1.0]], radius: 1.5, center: [0.9, -0.4]}
x0: [8, 0, 0, -4]
perturbation: {box: 0.1}
controller: {type: robust_mpc, Ns_max: 6, inner_steps: 5, switch_rule: planned}
simulation: {trials: 1}
"""


def test_bench_pmpc_on_a_configuration(tmp_path):
    cfg = tmp_path / "offcentre.yaml"
    cfg.write_text(CONFIG)
    out = tmp_path / "bench"
    assert main(["bench", "pmpc", "--quick", "--config", str(cfg), "--out", str(out), "--no-plots"]) == 0
    report = json.loads((out / "bench.json").read_text())
    recs = {r["contender"]: r for r in report["records"]}
    assert set(recs) == {"IPOPT warm (primal+dual)", "IPOPT cold", "batched interior point (FastPMPCSolver)"}
    ref = json.loads(json.dumps([r for r in report["records"]]))
    keys = {"suite", "contender", "median_s", "calls", "ratio_to_reference", "agrees", "details", "latency",
            "samples_s", "default", "reference"}
    for r in ref:
        assert keys <= set(r) and r["suite"] == "pmpc" and r["calls"] > 0
    fast = recs["batched interior point (FastPMPCSolver)"]
    d = fast["details"][0]
    assert {"switch_step", "Ns_star", "outcomes", "backend", "fallbacks", "prepare_s", "kernel"} <= set(d)
    # the controller's own count: every sub-problem not answered by the batch (the first step's included)
    total = sum(d["outcomes"].values())
    assert d["fallbacks"] == total - d["outcomes"].get("fast", 0)
    assert fast["agrees"] and fast["default"]


def test_bench_config_errors(tmp_path):
    bad = tmp_path / "tc.yaml"
    bad.write_text("problem: time_costly\n")
    with pytest.raises(ConfigError, match="^--config: .* is not a denied_area configuration"):
        bench._pmpc_suite(True, bad)
    with pytest.raises(ConfigError, match=r"^--config: only for the pmpc suite"):
        bench.run(["sets"], quick=True, config=bad, log=lambda s: None)
    cfg = tmp_path / "nominal.yaml"
    cfg.write_text(CONFIG.replace("type: robust_mpc", "type: nominal").replace(", switch_rule: planned", ""))
    with pytest.raises(ConfigError, match="^--config: controller.type must be robust_mpc"):
        bench._pmpc_suite(True, cfg)
