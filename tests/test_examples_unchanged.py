"""A refactor keeps behaviour: the command line on every embedded example writes the same result.json
(volatile keys removed) and prints the same summary (timing lines removed) as the references saved
before the redesign (``python scripts/example_results.py save tests/data/examples``).

The references are exact change detectors made by the code itself, so each output is also checked
against something independent of it, in the same test: the thesis's numbers (thesis-ch4), the
closed-form discretisation and a re-simulation of every recorded trial from its states, controls and
perturbations with each flag recomputed (thesis-ch5), the flights' geometry (thesis-ch6), the rows'
flags and cells (sweep-ch5) and the table recounted from the trials (bat).
"""
from __future__ import annotations

import importlib.util
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("example_results", ROOT / "scripts" / "example_results.py")
example_results = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(example_results)


def check_thesis_ch4(files: dict) -> None:
    res = files["result.json"]
    # thesis Section 4.4: tf* = 3.417, r*(t0)_p = (3.963, -0.542), minimum cost 187.486
    assert res["tf"] == pytest.approx(3.417, abs=0.01)
    np.testing.assert_allclose(res["switching_state"][:2], [3.963, -0.542], atol=0.01)
    assert np.linalg.norm(res["switching_state"][:2]) == pytest.approx(4.0, abs=1e-6)    # on |x_p| = d1
    assert np.linalg.norm(res["terminal_state"][:2]) <= 1.0 + 1e-6                        # in |x_p| <= d2
    terms = res["cost_terms"]
    assert terms["outer"] + terms["inner"] + terms["time"] == pytest.approx(res["cost_total"], rel=1e-12)
    assert 150 < res["cost_total"] <= 187.486 + 1e-3 and res["certificate"]["strong_duality"] is True


def check_thesis_ch5(files: dict) -> None:
    res = files["result.json"]
    pd, cfg = res["problem_data"], res["config"]
    Ts, box = cfg["dynamics"]["Ts"], cfg["perturbation"]["box"]
    d1, d2, margin = cfg["areas"]["d1"], cfg["areas"]["d2"], cfg["simulation"]["switch_margin"]
    I, Z = np.eye(2), np.zeros((2, 2))
    Ad = np.block([[I, Ts * I], [Z, I]])                         # ZOH of the double integrator, closed form
    Bd = np.vstack([Ts ** 2 / 2 * I, Ts * I])
    np.testing.assert_allclose(pd["Ad"], Ad, atol=1e-12)
    np.testing.assert_allclose(pd["Bd"], Bd, atol=1e-12)
    assert res["trials"]
    for t in res["trials"]:
        X, U, W = np.array(t["states"]), np.array(t["controls"]), np.array(t["perturbations"])
        np.testing.assert_array_equal(X[0], cfg["x0"])
        np.testing.assert_allclose(X[1:], X[:-1] @ Ad.T + U @ Bd.T + W, atol=1e-9)
        assert np.abs(W).max() <= box * (1 + 1e-12)
        dist = np.linalg.norm(X[t["switch_step"], :2]) - d1
        target = bool(np.linalg.norm(X[-1, :2]) <= d2)
        assert t["switch_distance"] == pytest.approx(dist, abs=1e-9)
        assert t["terminal_norm"] == pytest.approx(np.linalg.norm(X[-1, :2]), abs=1e-9)
        assert (t["switched_outside"], t["target_reached"]) == (bool(dist >= 0), target)
        assert t["success"] == (dist >= 0 and target)
        assert t["near_boundary"] == (0 <= dist <= margin and target)
    assert res["summary"]["success_rate"] == pytest.approx(np.mean([t["success"] for t in res["trials"]]))


def check_thesis_ch6(files: dict) -> None:
    res = files["result.json"]
    pd = res["problem_data"]
    assert len(res["trials"]) == res["summary"]["trials"] == 2
    for t in res["trials"]:
        P = np.array(t["positions"])
        assert t["terminal_distance"] == pytest.approx(np.linalg.norm(t["terminal_position"]), abs=1e-12)
        assert t["switch_radius"] == pytest.approx(np.linalg.norm(P[t["switch_step"]]), abs=1e-12)
        assert t["t"][t["switch_step"]] == pytest.approx(pd["switch_time"], abs=1e-9)
        assert t["switch_outside"] == (t["switch_radius"] >= pd["d1"])
        if t["success"]:
            assert t["switch_outside"] and t["terminal_distance"] <= pd["d2"]
    assert res["summary"]["success_rate"] == np.mean([t["success"] for t in res["trials"]])


def check_sweep_ch5(files: dict) -> None:
    rows, camp = files["trials.jsonl"], files["campaign.json"]
    assert len(rows) == 4 and len({r["seed"] for r in rows}) == 4
    cells = {c["cell"]: c["params"] for c in camp["cells"]}
    for r in rows:
        assert r["params"] == cells[r["cell"]] and r["error"] is None
        assert r["success"] == (r["switched_outside"] and r["target_reached"])
        assert r["near_boundary"] == (r["proper_switch"] and r["target_reached"])
        assert r["switched_outside"] == (r["switch_distance"] >= 0)


def check_bat(files: dict) -> None:
    res = files["result.json"]
    trials = res["trials"]
    assert res["counts"]["analysed"] == len(trials) and res["counts"]["successful"] == sum(t["success"] for t in trials)
    count = Counter((t["radius"], t["speaker"], t["success"]) for t in trials)
    for row in res["table"]:
        for speaker in ("plays", "silent"):
            cell = row[f"speaker_{speaker}"]
            assert cell["successful"] == count[(row["radius"], speaker, True)]
            assert cell["total"] == count[(row["radius"], speaker, True)] + count[(row["radius"], speaker, False)]


CHECKS = {"thesis-ch4": check_thesis_ch4, "thesis-ch5": check_thesis_ch5, "thesis-ch6": check_thesis_ch6,
          "sweep-ch5": check_sweep_ch5, "bat": check_bat}


@pytest.mark.parametrize("name", list(example_results.CASES))
def test_independent_checks_pass_on_the_references(name):
    """The checks themselves, on the saved references (so a failure below is the output's, not theirs)."""
    files = json.loads((ROOT / "tests" / "data" / "examples" / f"{name}.json").read_text())["files"]
    assert files, name
    CHECKS[name](files)  # raises AssertionError on the first check that fails


@pytest.mark.parametrize("name", list(example_results.CASES))
def test_cli_output_unchanged(name, tmp_path):
    ref = json.loads((ROOT / "tests" / "data" / "examples" / f"{name}.json").read_text())
    got = json.loads(json.dumps(example_results.run_case(name, tmp_path), sort_keys=True))
    CHECKS[name](got["files"])                                       # independent of the reference
    assert got["files"] == ref["files"]
    assert got["stdout"] == ref["stdout"]
