"""The benchmark runner: structure of its output and agreement of the contenders (no timing thresholds)."""
import csv
import json

import pytest

from twostage import bench
from twostage.cli.app import main
from twostage.defaults import PMPC_SOLVER


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    code = main(["bench", "--quick", "--out", str(out)])
    return code, out


def test_bench_quick_structure(quick_run):
    code, out = quick_run
    assert code == 0
    report = json.loads((out / "bench.json").read_text())
    assert report["quick"] is True
    assert {"cpu", "cores", "versions"} <= set(report["machine"])
    keys = {"suite", "contender", "median_s", "min_s", "max_s", "calls", "ratio_to_reference", "agrees"}
    suites = {r["suite"] for r in report["records"]}
    assert suites == set(bench.SUITES)
    for r in report["records"]:
        assert keys <= set(r)
        assert r["calls"] > 0 and r["min_s"] <= r["median_s"] <= r["max_s"]
    for s in suites:
        recs = [r for r in report["records"] if r["suite"] == s]
        assert sum(r["reference"] for r in recs) == 1
        assert [r for r in recs if r["reference"]][0]["ratio_to_reference"] == pytest.approx(1.0)
        assert (out / f"bench_{s}.png").stat().st_size > 0
    with open(out / "bench.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(report["records"]) and keys <= set(rows[0])


def test_bench_pmpc_default_path_and_latency(quick_run):
    """pmpc: the library's default path is flagged, every contender keeps its per-step latencies, the
    fast solver's decisions are compared with IPOPT's (switch step, Ns* at every step)."""
    _, out = quick_run
    report = json.loads((out / "bench.json").read_text())
    recs = {r["contender"]: r for r in report["records"] if r["suite"] == "pmpc"}
    default = {"fast": "batched interior point (FastPMPCSolver)", "ipopt": "IPOPT warm (primal+dual)"}
    assert [r["contender"] for r in recs.values() if r["default"]] == [default[PMPC_SOLVER]]
    assert recs["IPOPT warm (primal+dual)"]["reference"]                 # IPOPT stays the reference
    fast = recs["batched interior point (FastPMPCSolver)"]
    for r in recs.values():
        lat = r["latency"]
        assert lat["calls"] == r["calls"] == len(r["samples_s"])
        assert r["min_s"] <= lat["p50_s"] <= lat["p99_s"] <= lat["max_s"] == r["max_s"]
        assert r["details"][0]["Ns_star"] and r["details"][0]["switch_step"] is not None
    assert fast["details"][0]["Ns_star"] == recs["IPOPT warm (primal+dual)"]["details"][0]["Ns_star"]
    assert fast["details"][0]["outcomes"].get("fast", 0) > 0
    hist = report["latency_histograms"]["pmpc"]
    assert len(hist["edges_s"]) == len(next(iter(hist["counts"].values()))) + 1
    assert sum(hist["counts"][fast["contender"]]) == fast["calls"]
    assert (out / "bench_pmpc_latency.png").stat().st_size > 0
    assert "p99" in (out / "bench.md").read_text()


def test_same_decisions_rule():
    ref = {"success": True, "switch_step": 3, "Ns_star": [5, 5, 4, None], "plan_costs": [10.0, 9.0, 8.0, None]}
    assert bench._same_decisions(dict(ref), ref)
    tie = dict(ref, Ns_star=[5, 6, 4, None], plan_costs=[10.0, 9.0 + 1e-7, 8.0, None], switch_step=4)
    assert bench._same_decisions(tie, ref)
    other = dict(tie, plan_costs=[10.0, 9.1, 8.0, None])
    assert not bench._same_decisions(other, ref)
    assert not bench._same_decisions(dict(ref, success=False), ref)


def test_bench_contenders_agree(quick_run):
    _, out = quick_run
    report = json.loads((out / "bench.json").read_text())
    bad = [(r["suite"], r["contender"]) for r in report["records"] if not r["agrees"]]
    assert not bad


def test_disagreeing_contender_is_reported():
    suite = bench.Suite("toy", "x -> 2x", [1.0, 2.0],
                        [bench.Contender("exact", lambda x: 2 * x, reference=True),
                         bench.Contender("fast but wrong", lambda x: 2 * x + 1e-3),
                         bench.Contender("fails", lambda x: 1 / 0)],
                        agree=lambda a, b: abs(a - b) < 1e-9, rounds=2)
    recs = {r.contender: r for r in bench.run_suite(suite)}
    assert recs["exact"].agrees and not recs["fast but wrong"].agrees and not recs["fails"].agrees
    assert recs["fails"].errors and recs["fails"].calls == 0


def test_unknown_suite_is_a_usage_error(capsys, tmp_path):
    assert main(["bench", "nosuch", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nosuch" in err[0]


def test_bench_run_smoke():
    """The montecarlo suite's measurement: thesis-ch5 trials on a fresh executor, rows without timings."""
    res = bench.bench_run("inprocess", 1, 2, Ns_max=12)
    assert res["executor"] == "inprocess" and res["n_trials"] == 2 and res["builds"] == 1
    assert res["trials_per_s"] > 0 and res["errors"] == 0 and len(res["results"]) == 2
    assert all("wall_s" not in r for r in res["results"])
