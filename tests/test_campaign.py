"""Monte Carlo campaigns (twostage.campaign, twostage.parallel, twostage sweep / sweep-summary).

Asserted:

* a small campaign (thesis-ch5 base with Ns_max = 12, 2 start states x 2 box sizes, 2 replicates)
  gives identical rows (timing/pid fields aside) in-process, in a process pool of 2 and on a Dask
  LocalCluster of 2; each row's seed reproduces it through simulate_trial directly; solvers are
  built once per process and solver configuration, not per trial; no worker process outlives its
  executor;
* resume: after an interruption (max_trials, Ctrl-C after k rows, a truncated last line) only the
  unfinished trials run and the final rows equal an uninterrupted run; changed grids/base configs
  are refused, added replicates are allowed;
* grid / random expansion counts, seed derivation, and every spec error names its key;
* the summary table matches a hand count on hand-written rows; the heat map is a PNG;
* run_sweep (the library call behind ``twostage sweep``) on sweep-ch5: its rows equal an independent
  re-run of a trial through simulate_trial and the CLI's rows; CampaignResult.summary() is what the
  CLI prints (timings aside); Ctrl-C gives a PartialResult holding the finished rows.
"""
from __future__ import annotations

import copy
import io
import json
import math
import os
import re
import time

import numpy as np
import pytest
from matplotlib.figure import Figure

from twostage import ConfigError
from twostage.results import PartialResult
from twostage import campaign as cp
from twostage.cli import sweep as cli_sweep
from twostage import parallel as ex
from twostage.config import build_denied_area, load_config
from twostage.denied import RobustMPCController, UniformSampler, simulate_trial
from twostage.examples import example_path

X_FAR, X_NEAR = [10, 0, 2, -5], [7, 0, 1, -2]


def base_config(**sweep) -> dict:
    """thesis-ch5 with Ns_max = 12 (about 0.3 s per trial): from X_FAR most trials fail (Ns_max is
    reached too far out), from X_NEAR they succeed."""
    cfg = load_config(example_path("thesis-ch5"))
    cfg["controller"]["Ns_max"] = 12
    cfg["simulation"] = {"sampler": "uniform", "seed": 3, "trials": 7, "workers": 3, "compare_rules": True}
    cfg["sweep"] = sweep or {"grid": {"x0": [X_FAR, X_NEAR], "box": [0.05, 0.15]}, "replicates": 2}
    return cfg


@pytest.fixture(scope="module")
def small():
    return cp.load_campaign(base_config())


def _sorted(rows):
    return sorted(rows, key=lambda r: (r["cell"], r["replicate"]))


def _children():
    import psutil

    return [p for p in psutil.Process().children(recursive=True)
            if p.is_running() and "resource_tracker" not in " ".join(p.cmdline())]


def _no_children(timeout=10.0):
    t0 = time.time()
    while _children() and time.time() - t0 < timeout:
        time.sleep(0.2)
    return not _children()


# ============================================================================ the three executors
@pytest.fixture(scope="module")
def runs(small, tmp_path_factory):
    """The small campaign on each executor: kind -> (rows in trial order, CampaignRun)."""
    out = {}
    for kind, workers in (("inprocess", 1), ("pool", 2), ("dask", 2)):
        if kind == "inprocess":
            cp.clear_cache()
        d = tmp_path_factory.mktemp(f"camp_{kind}")
        with ex.make_executor(kind, workers=workers) as e:
            run = cp.run_campaign(small, d, e)
        rows = _sorted(cp.TrialStore(d).read_rows())
        out[kind] = (rows, run, d)
    assert _no_children(), "worker processes left behind"
    return out


def test_rows_identical_across_executors(runs, small):
    ref = [cp.comparable(r) for r in runs["inprocess"][0]]
    assert len(ref) == small.n_trials == 8
    for kind in ("pool", "dask"):
        rows = runs[kind][0]
        assert [cp.comparable(r) for r in rows] == ref, kind
        assert {r["executor"] for r in rows} == {runs[kind][1].executor}
    assert runs["pool"][1].executor == "pool(2)" and runs["dask"][1].executor == "dask-local(2)"
    assert all(r["error"] is None for r in runs["inprocess"][0])
    # a campaign with both outcomes of the thesis's criterion (every agent here switches outside and reaches
    # the target, so the honest `success` of issue 12 is all true; near the boundary or not varies)
    near = {(r["cell"], r["replicate"]): r["near_boundary"] for r in runs["inprocess"][0]}
    assert any(near.values()) and not all(near.values())
    assert all(r["success"] == (r["switched_outside"] and r["target_reached"]) for r in runs["inprocess"][0])


def test_rows_fields_and_seeds(runs, small):
    rows = runs["inprocess"][0]
    for r in rows:
        assert tuple(r) == cp.ROW_FIELDS
        assert r["seed"] == small.trial_seed(r["cell"], r["replicate"])
        assert r["params"] == small.cells[r["cell"]].params
        assert r["solve_ms_median"] > 0 and r["solve_ms_max"] >= r["solve_ms_median"] and r["solve_ms_total"] > 0
        assert r["wall_s"] > 0 and r["host"] and r["pid"] == os.getpid()
        assert r["success"] == (r["switched_outside"] and r["target_reached"])   # issue 12: honest label
        assert r["near_boundary"] == (r["proper_switch"] and r["target_reached"])  # the thesis's criterion
    assert len({r["seed"] for r in rows}) == len(rows)
    json.dumps(rows, allow_nan=False)                                  # strict JSON


def test_row_reproduced_from_its_seed(runs, small):
    """Independent path: the builder + simulate_trial on default_rng(row['seed'])."""
    row = runs["dask"][0][-1]
    pr, settings = build_denied_area(copy.deepcopy(small.cells[row["cell"]].config))
    ctrl = RobustMPCController(pr, switch_rule=settings["controller"]["switch_rule"])
    rec = simulate_trial(pr, None, UniformSampler(pr.W), np.random.default_rng(row["seed"]), controller=ctrl,
                         switch_margin=settings["simulation"]["switch_margin"])
    assert (rec.success, rec.switch_step, rec.N) == (row["success"], row["switch_step"], row["N"])
    assert rec.cost == row["cost"] and rec.terminal_norm == row["terminal_norm"]


def test_solvers_built_once_per_process(runs, small):
    n_configs = len({json.dumps(c.params["box"]) for c in small.cells})    # x0 alone reuses the solvers
    assert n_configs == 2
    assert sum(r["built"] for r in runs["inprocess"][0]) == n_configs
    for kind in ("pool", "dask"):
        rows = runs[kind][0]
        pids = {r["pid"] for r in rows}
        assert os.getpid() not in pids and 1 <= len(pids) <= 2
        for pid in pids:
            assert sum(r["built"] for r in rows if r["pid"] == pid) <= n_configs
        assert all(r["build_s"] > 0 for r in rows if r["built"]) and all(r["build_s"] == 0 for r in rows
                                                                         if not r["built"])


# ============================================================================ resume
def test_resume_after_max_trials_and_truncated_line(runs, small, tmp_path):
    ref = [cp.comparable(r) for r in runs["inprocess"][0]]
    d = tmp_path / "c"
    first = cp.run_campaign(small, d, max_trials=3)
    assert (first.ran, first.remaining, first.finished_before) == (3, 5, 0)
    path = d / cp.ROWS_FILE
    lines = path.read_text().splitlines(keepends=True)
    assert len(lines) == 3
    path.write_text("".join(lines[:2]) + lines[2][: len(lines[2]) // 2])      # a crash mid-write
    assert len(cp.TrialStore(d).read_rows()) == 2
    seen = []
    second = cp.run_campaign(small, d, resume=True, progress=lambda k, n, row: seen.append(
        (row["cell"], row["replicate"])))
    assert second.dropped_partial and (second.finished_before, second.ran, second.remaining) == (2, 6, 0)
    done_first = {(json.loads(x)["cell"], json.loads(x)["replicate"]) for x in lines[:2]}
    assert set(seen) == {t.key for t in small.trials()} - done_first      # only the unfinished ones
    rows = cp.TrialStore(d).read_rows()
    assert len(path.read_text().splitlines()) == 8 and [cp.comparable(r) for r in _sorted(rows)] == ref
    third = cp.run_campaign(small, d, resume=True)
    assert third.ran == 0 and third.remaining == 0


def test_resume_after_interrupt(runs, small, tmp_path):
    """Ctrl-C after 2 rows (a KeyboardInterrupt from the progress callback), in-process (a real SIGINT on a
    pool: test_runtime.py)."""
    ref = [cp.comparable(r) for r in runs["inprocess"][0]]

    def stop(k, n, row):
        if k == 2:
            raise KeyboardInterrupt

    run = cp.run_campaign(small, tmp_path, lambda: ex.make_executor("inprocess"), progress=stop)
    assert run.interrupted and run.ran == 2 and run.remaining == 6
    assert _no_children()
    again = cp.run_campaign(small, tmp_path, resume=True)
    assert again.ran == 6 and [cp.comparable(r) for r in _sorted(cp.TrialStore(tmp_path).read_rows())] == ref


def test_resume_after_sigkill(runs, tmp_path):
    """'twostage sweep' with a pool of 2 killed (SIGKILL) after 2 rows; its workers exit; resume."""
    import signal
    import subprocess
    import sys

    import psutil

    cfg = _write(tmp_path, base_config())
    out_dir = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "twostage.cli.sweep", "sweep", str(cfg), "--out", str(out_dir),
                             "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rows_path = out_dir / cp.ROWS_FILE
    t0 = time.time()
    try:
        while time.time() - t0 < 90 and proc.poll() is None:
            if rows_path.exists() and rows_path.read_text().count("\n") >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the campaign finished before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(30)
    killed = cp.TrialStore(out_dir).read_rows()
    assert 2 <= len(killed) < 8
    pids = {r["pid"] for r in killed}
    t0 = time.time()
    while time.time() - t0 < 10 and any(psutil.pid_exists(p) and psutil.Process(p).status() != "zombie"
                                        for p in pids):
        time.sleep(0.2)
    assert not any(psutil.pid_exists(p) and psutil.Process(p).status() != "zombie" for p in pids), \
        "pool workers outlived their killed parent"
    seen = []
    cp.run_campaign(cp.load_campaign(str(cfg)), out_dir, resume=True,
                    progress=lambda k, n, row: seen.append((row["cell"], row["replicate"])))
    assert len(seen) == 8 - len(killed) and not set(seen) & {(r["cell"], r["replicate"]) for r in killed}
    ref = [cp.comparable(r) for r in runs["inprocess"][0]]
    assert [cp.comparable(r) for r in _sorted(cp.TrialStore(out_dir).read_rows())] == ref


def test_resume_checks(small, tmp_path):
    cp.run_campaign(small, tmp_path, max_trials=1)
    with pytest.raises(ConfigError, match=r"^out_dir: .* already holds a campaign \(1 trial row in trials.jsonl\); "
                                          r"pass resume=True"):
        cp.run_campaign(small, tmp_path)
    changed = base_config(grid={"x0": [X_FAR, X_NEAR], "box": [0.1, 0.15]}, replicates=2)
    with pytest.raises(ConfigError, match=r"^resume: cell 0 of .* was x0=\[10,0,2,-5\] box=0.05, is now "
                                          r"x0=\[10,0,2,-5\] box=0.1; the grid changed"):
        cp.run_campaign(cp.load_campaign(changed), tmp_path, resume=True)
    other = base_config()
    other["weights"]["Q"] = 2
    with pytest.raises(ConfigError, match=r"^resume: .* another base configuration"):
        cp.run_campaign(cp.load_campaign(other), tmp_path, resume=True)
    reseeded = base_config()
    reseeded["sweep"]["seed"] = 4
    with pytest.raises(ConfigError, match=r"^resume: .* campaign seed 3"):
        cp.run_campaign(cp.load_campaign(reseeded), tmp_path, resume=True)
    # executor-only and per-run keys of the base may change; replicates may be added
    more = base_config(grid={"x0": [X_FAR, X_NEAR], "box": [0.05, 0.15]}, replicates=3, workers=2)
    more["simulation"]["trials"] = 99
    run = cp.run_campaign(cp.load_campaign(more), tmp_path, resume=True, max_trials=1)
    assert run.finished_before == 1 and run.ran == 1


def test_store_rejects_a_corrupt_middle_line(tmp_path):
    store = cp.TrialStore(tmp_path)
    (tmp_path / cp.ROWS_FILE).write_text('{"cell": 0, "replicate": 0}\n{"cell": 0, "rep\n{"cell": 1, "replicate": 0}\n')
    with pytest.raises(ConfigError, match=r"trials.jsonl: line 2 is not a trial row .*only a truncated last line"):
        store.read_rows()
    (tmp_path / cp.ROWS_FILE).write_text('{"cell": 0, "replicate": 0}\n{"cell": 1, "replicate": 0}')
    assert len(store.read_rows()) == 2 and not store.dropped_partial       # complete, only the newline missing
    store.open()
    store.append({"cell": 2, "replicate": 0})
    store.close()
    assert [json.loads(x)["cell"] for x in (tmp_path / cp.ROWS_FILE).read_text().splitlines()] == [0, 1, 2]


# ============================================================================ invalid cells / base
def test_invalid_cells_are_error_rows(tmp_path):
    cfg = base_config(grid={"x0": [X_NEAR], "d2": [2, 5]}, replicates=1)
    camp = cp.load_campaign(cfg)
    run = cp.run_campaign(camp, tmp_path, keep_rows=True)
    rows = _sorted(run.rows)
    assert run.errors == 1 and rows[0]["error"] is None
    bad = rows[1]
    assert bad["error"].startswith("areas.d2: must be smaller than d1") and bad["success"] is False
    assert bad["cost"] is None and bad["params"] == {"x0": [7.0, 0.0, 1.0, -2.0], "d2": 5.0}
    s = cp.summarize_campaign(tmp_path)
    assert [g["errors"] for g in s.groups] == [0, 1] and s.total["success_rate"] == 0.5 * rows[0]["success"]


def test_start_state_inside_denied_area_is_an_error_row(tmp_path):
    camp = cp.load_campaign(base_config(grid={"x0": [X_NEAR, [3, 0, 0, 0]]}))
    rows = _sorted(cp.run_campaign(camp, tmp_path, keep_rows=True).rows)
    assert rows[0]["error"] is None
    assert rows[1]["error"] == "x0: must lie outside the denied area (|x0_p|_D_p > d1)"


def test_broken_base_fails_before_running(tmp_path):
    cfg = base_config()
    cfg["weights"]["R"] = -1
    with pytest.raises(ConfigError, match=r"^weights.R: must be positive definite"):
        cp.run_campaign(cp.load_campaign(cfg), tmp_path)
    assert not (tmp_path / cp.ROWS_FILE).exists()


# ============================================================================ expansion and spec errors
def test_grid_expansion():
    camp = cp.load_campaign(base_config(grid={"box": [0.05, 0.1, 0.15], "d2": [2, 2.5],
                                              "switch_rule": ["planned", "definition-5.2"]}, replicates=4))
    assert len(camp.cells) == 12 and camp.n_trials == 48 and len(camp.trials()) == 48
    assert camp.seed == 3                                                 # simulation.seed
    assert [c.label for c in camp.cells[:3]] == ["box=0.05 d2=2 switch_rule=planned",
                                                 "box=0.05 d2=2 switch_rule=definition-5.2",
                                                 "box=0.05 d2=2.5 switch_rule=planned"]
    c = camp.cells[7].config
    assert c["perturbation"] == {"box": 0.1} and c["areas"]["d2"] == 2.5
    assert c["controller"]["switch_rule"] == "definition-5.2"
    assert c["simulation"] == {"sampler": "uniform"}                      # per-run keys dropped
    seeds = [t.seed for t in camp.trials()]
    assert len(set(seeds)) == 48
    assert seeds[5] == int(np.random.SeedSequence(3, spawn_key=(0, 1, 1)).generate_state(1, np.uint64)[0])
    crn = cp.load_campaign(base_config(grid={"d2": [2, 2.5]}, replicates=3, common_random_numbers=True))
    assert [t.seed for t in crn.trials()[:3]] == [t.seed for t in crn.trials()[3:]]
    single = cp.load_campaign(base_config(replicates=5))
    assert len(single.cells) == 1 and single.cells[0].label == "base" and single.n_trials == 5
    ctrl = cp.load_campaign(base_config(grid={"controller": ["robust_mpc", "nominal"]}))
    assert ctrl.cells[1].config["controller"] == {"type": "nominal", "Ns_max": 12, "inner_steps": 5}
    build_denied_area(copy.deepcopy(ctrl.cells[1].config))
    path = cp.load_campaign(base_config(grid={"weights.R": [1, 2]}))
    assert path.cells[1].config["weights"]["R"] == 2


def test_random_expansion():
    spec = {"random": {"samples": 6, "box": {"uniform": [0.05, 0.15]}, "Ns_max": {"integers": [10, 14]},
                       "sampler": {"choice": ["uniform", "vertex"]},
                       "x0": {"uniform": [[8, -1, 0, -4], [11, 1, 3, -2]]}},
            "grid": {"d2": [2, 2.5]}, "replicates": 2, "seed": 11}
    camp = cp.load_campaign(base_config(**spec))
    assert len(camp.cells) == 12 and camp.n_trials == 24
    draws = [c.params for c in camp.cells[:6]]
    assert [c.params for c in camp.cells[6:]] == [dict(p, d2=2.5) for p in [{k: v for k, v in d.items()
                                                                              if k != "d2"} for d in draws]]
    for p in draws:
        assert 0.05 <= p["box"] <= 0.15 and p["Ns_max"] in range(10, 15) and p["sampler"] in ("uniform", "vertex")
        assert np.all(np.array(p["x0"]) >= [8, -1, 0, -4]) and np.all(np.array(p["x0"]) <= [11, 1, 3, -2])
    assert len({p["box"] for p in draws}) == 6
    again = cp.load_campaign(base_config(**copy.deepcopy(spec)))
    assert [c.params for c in again.cells] == [c.params for c in camp.cells]
    spec2 = copy.deepcopy(spec)
    spec2.pop("grid")
    spec2["random"]["samples"] = 9
    longer = cp.load_campaign(base_config(**spec2))
    assert [c.params for c in longer.cells[:6]] == [{k: v for k, v in d.items() if k != "d2"} for d in draws]
    spec2["seed"] = 12
    assert cp.load_campaign(base_config(**spec2)).cells[0].params != longer.cells[0].params


@pytest.mark.parametrize("sweep, message", [
    ({"grid": {"d2": ["x"]}}, r"^sweep.grid.d2\[0\]: must be a number, got a string \('x'\)$"),
    ({"grid": {"d2": []}}, r"^sweep.grid.d2: must not be empty$"),
    ({"grid": {"d2": 2}}, r"^sweep.grid.d2: must be a list of values, got the number 2$"),
    ({"grid": {"Ns_maxx": [2]}}, r"^sweep.grid.Ns_maxx: unknown parameter \(one of x0, box, .*; did you mean 'Ns_max'\?$"),
    ({"grid": {"seed": [1, 2]}}, r"^sweep.grid.seed: the seed is not a grid parameter; set sweep.seed"),
    ({"grid": {"x0": [[1, 2, 3]]}}, r"^sweep.grid.x0\[0\]: expected 4 entries"),
    ({"grid": {"x0": [10, 0, 2, -5]}}, r"^sweep.grid.x0: must be a list of vectors"),
    ({"grid": {"box": [0.1, -0.1]}}, r"^sweep.grid.box\[1\]: must be positive, got -0.1$"),
    ({"grid": {"d2": [2, 2.0]}}, r"^sweep.grid.d2\[1\]: duplicate of sweep.grid.d2\[0\] \(2\)$"),
    ({"grid": {"switch_rule": ["plan"]}},
     r"^sweep.grid.switch_rule\[0\]: must be one of planned, definition-5.2, got 'plan'; did you mean 'planned'\?$"),
    ({"grid": {"Ns_max": [12.5]}}, r"^sweep.grid.Ns_max\[0\]: must be an integer, got 12.5$"),
    ({"grid": {"bogus.key": [1]}}, r"^sweep.grid.bogus.key: a key path must start with one of dynamics"),
    ({"grid": {"areas.d2.x": [1]}}, r"^sweep.grid.areas.d2.x: areas.d2 is not a mapping in the base"),
    ({"grid": {"weights.S": [1]}}, r"^sweep.grid.weights.S: not a key of denied_area \(keys of weights: Q, R, x_ref, Qd, Rd\)"),
    ({"random": {"samples": 2, "controller.Nss": {"integers": [15, 19]}}},
     r"^sweep.random.controller.Nss: not a key of denied_area \(keys of controller: type, .*; did you mean "
     r"'controller.Ns'\?$"),
    ({"grid": [1, 2]}, r"^sweep.grid: must be a mapping of parameter: \[values\], got a list$"),
    ({"replicates": 0}, r"^sweep.replicates: must be at least 1, got 0$"),
    ({"replicate": 2}, r"^sweep.replicate: unknown key .*; did you mean 'replicates'\?$"),
    ({"seed": -1}, r"^sweep.seed: must be at least 0, got -1$"),
    ({"common_random_numbers": "yes"}, r"^sweep.common_random_numbers: must be true or false"),
    ({"workers": 0}, r"^sweep.workers: must be at least 1, got 0$"),
    ({"random": {"box": {"uniform": [0.05, 0.1]}}}, r"^sweep.random.samples: missing required key"),
    ({"random": {"samples": 3}}, r"^sweep.random: give at least one parameter"),
    ({"random": {"samples": 3, "box": {"normal": [0, 1]}}},
     r"^sweep.random.box.normal: unknown distribution \(one of uniform, loguniform, integers, choice\)"),
    ({"random": {"samples": 3, "d2": {"uniform": [3, 2]}}}, r"^sweep.random.d2.uniform: needs lo < hi, got \[3, 2\]$"),
    ({"random": {"samples": 3, "d2": {"uniform": [0, 2]}}}, r"^sweep.random.d2.uniform\[0\]: must be positive"),
    ({"random": {"samples": 3, "Ns_max": {"uniform": [10, 20]}}},
     r"^sweep.random.Ns_max.uniform: Ns_max is an integer; use \{integers: \[lo, hi\]\}"),
    ({"random": {"samples": 3, "switch_rule": {"uniform": [0, 1]}}},
     r"^sweep.random.switch_rule.uniform: switch_rule takes names; use \{choice: \[...\]\}$"),
    ({"random": {"samples": 3, "x0": {"uniform": [0, 1]}}}, r"^sweep.random.x0.uniform: x0 is a vector"),
    ({"random": {"samples": 3, "x0": {"uniform": [[0, 0, 0], [1, 1, 1]]}}},
     r"^sweep.random.x0.uniform\[0\]: expected 4 entries"),
    ({"random": {"samples": 3, "d2": {"uniform": [2, 3], "choice": [2]}}}, r"^sweep.random.d2: must be one distribution"),
    ({"grid": {"d2": [2]}, "random": {"samples": 2, "d2": {"choice": [2, 3]}}},
     r"^sweep.random.d2: already in sweep.grid"),
    ({"grid": {"sampler": ["both"]}}, r"^sweep.grid.sampler\[0\]: must be one of uniform, vertex, got 'both'$"),
])
def test_spec_errors_name_the_key(sweep, message):
    with pytest.raises(ConfigError, match=message):
        cp.load_campaign(base_config(**sweep))


def test_spec_errors_outside_the_sweep():
    cfg = base_config()
    del cfg["sweep"]
    with pytest.raises(ConfigError, match=r"^sweep: missing section"):
        cp.load_campaign(cfg)
    cfg = base_config()
    cfg["simulation"]["sampler"] = "both"
    with pytest.raises(ConfigError, match=r"^simulation.sampler: 'both' runs two Monte Carlos; in a sweep put"):
        cp.load_campaign(cfg)
    cfg["sweep"]["grid"]["sampler"] = ["uniform", "vertex"]         # swept: fine
    assert len(cp.load_campaign(cfg).cells) == 8
    cfg = base_config()
    cfg["problem"] = "time_costly"
    with pytest.raises(ConfigError, match=r"^problem: unknown problem type 'time_costly'"):
        cp.load_campaign(cfg)


# ============================================================================ summary and heat map
def _hand_campaign(tmp_path, rows_spec, replicates=3):
    """A campaign directory with hand-written rows (no solving): grid box (2) x d2 (2)."""
    camp = cp.load_campaign(base_config(grid={"box": [0.05, 0.1], "d2": [2, 2.5]}, replicates=replicates))
    store = cp.TrialStore(tmp_path)
    store.write_manifest(camp.manifest())
    for cell, rep, success, error, cost in rows_spec:
        row = dict.fromkeys(cp.ROW_FIELDS)
        row.update(cell=cell, replicate=rep, seed=camp.trial_seed(cell, rep), params=camp.cells[cell].params,
                   success=success, proper_switch=success or error is None, target_reached=error is None,
                   near_boundary=success and rep == 0, error=error, cost=cost, solve_ms_median=10.0 + cell)
        store.append(row)
    store.close()
    return camp


def test_summary_matches_hand_count(tmp_path):
    spec = [(0, 0, True, None, 1.0), (0, 1, True, None, 3.0), (0, 2, False, None, 2.0),     # 2/3
            (1, 0, False, "x0: boom", None), (1, 1, True, None, 5.0),                         # 1/2, 1 error
            (2, 0, False, None, 4.0), (2, 0, True, None, 6.0),                                # retried: 1/1
            (3, 0, False, None, 7.0), (3, 1, False, None, 8.0), (3, 2, False, None, 9.0)]     # 0/3
    _hand_campaign(tmp_path, spec)
    s = cp.summarize_campaign(tmp_path)
    assert [a.name for a in s.axes] == ["box", "d2"]
    got = {tuple(g["labels"].values()): (g["finished"], g["planned"], g["success"], g["errors"]) for g in s.groups}
    assert got == {("0.05", "2"): (3, 3, 2, 0), ("0.05", "2.5"): (2, 3, 1, 1), ("0.1", "2"): (1, 3, 1, 0),
                   ("0.1", "2.5"): (3, 3, 0, 0)}
    g0 = s.groups[0]
    assert g0["success_rate"] == pytest.approx(2 / 3) and g0["cost_median"] == 2.0
    assert s.groups[1]["proper_switch_rate"] == 0.5 and s.groups[1]["target_rate"] == 0.5
    # the thesis's near-boundary criterion (issue 12) beside success: only replicate 0 of cell 0
    assert g0["near_boundary_rate"] == pytest.approx(1 / 3) and s.groups[1]["near_boundary_rate"] == 0.0
    assert s.total["finished"] == 9 and s.total["planned"] == 12 and s.total["success"] == 4
    assert s.total["success_rate"] == pytest.approx(4 / 9)
    table = cp.format_summary(s)
    lines = table.splitlines()
    assert lines[0].split()[:4] == ["box", "d2", "trials", "success"] and lines[0].split()[4] == "near+tgt"
    assert lines[2].split() == ["0.05", "2", "3/3", "66.7%", "33.3%", "100.0%", "100.0%", "0", "2", "10"]
    assert lines[3].split()[:6] == ["0.05", "2.5", "2/3", "50.0%", "0.0%", "50.0%"]
    assert lines[-1].split()[:3] == ["all", "9/12", "44.4%"]
    # pooled over d2: one axis
    s1 = cp.summarize_campaign(tmp_path, axes=["d2"])
    assert [(g["labels"]["d2"], g["success"], g["finished"]) for g in s1.groups] == [("2", 3, 4), ("2.5", 1, 5)]
    res = cp.CampaignResult(s)
    assert isinstance(res.heatmap(), Figure) and list(res.plot()) == ["heatmap-success.png"]
    written = res.save(tmp_path / "h")                          # another directory: the store is copied too
    assert [p.name for p in written] == [cp.MANIFEST_FILE, cp.ROWS_FILE, "heatmap-success.png"]
    assert written[-1].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ConfigError, match=r"^--x: 'foo' is not an axis"):
        res.heatmap(x="foo")
    # the result's data and text are the summary's
    data = cp.CampaignResult.from_directory(tmp_path).to_dict()
    assert data["groups"] == json.loads(json.dumps(s.to_dict()["groups"])) and data["run"] is None
    assert data["kind"] == "campaign" and data["campaign"]["trials"] == 12 and data["total"]["finished"] == 9
    assert cp.CampaignResult(s).summary() == table + "\n"


def test_summary_bins_random_parameters(tmp_path):
    camp = cp.load_campaign(base_config(random={"samples": 20, "box": {"uniform": [0.05, 0.15]},
                                                "x0": {"uniform": [[8, -1, 0, -4], [11, 1, 3, -2]]}}))
    store = cp.TrialStore(tmp_path)
    store.write_manifest(camp.manifest())
    for c in camp.cells:
        store.append({"cell": c.index, "replicate": 0, "params": c.params, "success": c.params["box"] < 0.1,
                      "error": None})
    store.close()
    s = cp.summarize_campaign(tmp_path, bins=2)
    assert [a.name for a in s.axes] == ["box"] and any("x0: a vector parameter" in n for n in s.notes)
    lo = sum(c.params["box"] < 0.1 for c in camp.cells)
    assert [(g["finished"], g["success"]) for g in s.groups] == [(lo, lo), (20 - lo, 0)]
    assert cp.CampaignResult(s).save() == [tmp_path / "heatmap-success.png"]
    # three scalar random parameters: the first two are the axes, the third is pooled (or picked)
    camp3 = cp.load_campaign(base_config(random={"samples": 4, "box": {"uniform": [0.05, 0.15]},
                                                 "d2": {"uniform": [2, 3]}, "Ns_max": {"integers": [10, 12]}}))
    d3 = tmp_path / "three"
    cp.TrialStore(d3).write_manifest(camp3.manifest())
    s3 = cp.summarize_campaign(d3)
    assert [a.name for a in s3.axes] == ["box", "d2"] and s3.available == ["box", "d2", "Ns_max"]
    assert any("pooled over Ns_max" in n for n in s3.notes)
    assert [a.labels for a in cp.summarize_campaign(d3, axes=["Ns_max"]).axes] == [["10", "11", "12"]]
    out = io.StringIO()
    assert cli_sweep.run_summary(_parse(["sweep-summary", str(d3), "--x", "Ns_max", "--no-plot"]), out) == 0
    assert out.getvalue().splitlines()[3].split()[:2] == ["Ns_max", "box"]


def test_summary_cli(tmp_path):
    _hand_campaign(tmp_path, [(0, 0, True, None, 1.0), (3, 1, False, None, 2.0)], replicates=2)
    out = io.StringIO()
    args = _parse(["sweep-summary", str(tmp_path), "--x", "d2", "--y", "box", "--json", str(tmp_path / "s.json"),
                   "--out", str(tmp_path / "map.png")])
    assert cli_sweep.run_summary(args, out) == 0
    text = out.getvalue()
    assert "2/8 trials finished" in text and "Wrote" in text and (tmp_path / "map.png").exists()
    data = json.loads((tmp_path / "s.json").read_text())
    assert data["axes"] == ["d2", "box"] and data["total"]["success"] == 1
    assert data["groups"][1]["success_rate"] is None                 # nothing finished: null, not NaN
    err = io.StringIO()
    assert cli_sweep.run_summary(_parse(["sweep-summary", str(tmp_path), "--x", "bogus"]), io.StringIO(), err) == 2
    assert err.getvalue() == ("twostage sweep-summary: error: --x: 'bogus' is not a parameter of this campaign "
                              "(axes: box, d2)\n")
    err = io.StringIO()
    assert cli_sweep.run_summary(_parse(["sweep-summary", str(tmp_path / "nope")]), io.StringIO(), err) == 2
    assert "is not a directory" in err.getvalue()
    empty = tmp_path / "empty"
    empty.mkdir()
    err = io.StringIO()
    assert cli_sweep.run_summary(_parse(["sweep-summary", str(empty)]), io.StringIO(), err) == 2
    assert "holds no campaign" in err.getvalue()


# ============================================================================ command line
def _parse(argv):
    import argparse

    parser = argparse.ArgumentParser(prog="twostage")
    cli_sweep.add_parsers(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def _write(tmp_path, cfg, name="camp.yaml"):
    import yaml

    p = tmp_path / name
    p.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return p


def test_sweep_cli_end_to_end(runs, tmp_path, capsys):
    cfg_path = _write(tmp_path, base_config())
    out_dir = tmp_path / "out"
    code = cli_sweep.main(["sweep", str(cfg_path), "--out", str(out_dir), "--workers", "1", "--max-trials", "3"])
    text = capsys.readouterr().out
    assert code == 0
    assert "campaign: 4 cells (x0 (2) x box (2)) x 2 replicates = 8 trials, campaign seed 3" in text
    assert "executor: in-process (1 worker)" in text and "ran 3 trials" in text
    assert f"5 trials left; continue with: twostage sweep {cfg_path} --out {out_dir} --resume" in text
    code = cli_sweep.main(["sweep", str(cfg_path), "--out", str(out_dir)])
    captured = capsys.readouterr()
    assert code == 2 and captured.err.startswith("twostage sweep: error: --out: ") and "add --resume" in captured.err
    code = cli_sweep.main(["sweep", str(cfg_path), "--out", str(out_dir), "--resume", "--workers", "1",
                           "--progress", "0"])
    text = capsys.readouterr().out
    assert code == 0 and "resuming: 3 finished, 5 to run" in text and "[5/5] 100%" in text
    assert (out_dir / "heatmap-success.png").exists()
    ref = [cp.comparable(r) for r in runs["inprocess"][0]]
    assert [cp.comparable(r) for r in _sorted(cp.TrialStore(out_dir).read_rows())] == ref
    table = text[text.index("\nx0 "):]
    assert [ln.split()[:2] for ln in table.splitlines() if ln.startswith("all")] == [["all", "8/8"]]
    code = cli_sweep.main(["sweep", str(cfg_path), "--out", str(out_dir), "--resume"])
    assert code == 0 and "nothing to run: every trial is finished" in capsys.readouterr().out
    code = cli_sweep.main(["sweep-summary", str(out_dir)])
    text = capsys.readouterr().out
    assert code == 0 and "8/8 trials finished, 0 with an error" in text


@pytest.mark.parametrize("argv, message", [
    (["sweep"], "give a configuration file or --example NAME"),
    (["sweep", "--example", "nope"], "example: unknown example 'nope'"),
    (["sweep", "{cfg}", "--workers", "0"], "--workers: must be at least 1, got 0"),
    (["sweep", "{cfg}", "--max-trials", "0"], "--max-trials: must be at least 1, got 0"),
    (["sweep", "{cfg}", "--retry-errors"], "--retry-errors: only with --resume"),
    (["sweep", "{cfg}", "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"],
     "--workers: not with --scheduler tcp://127.0.0.1:1"),
    (["sweep", "{bad}"], "sweep.grid.d2[1]: must be a number, got a string ('big')"),
    (["sweep", "{missing}"], "missing.yaml: no such file"),
])
def test_sweep_cli_errors(tmp_path, capsys, argv, message):
    cfg = _write(tmp_path, base_config())
    bad_cfg = base_config(grid={"d2": [2, "big"]})
    bad = _write(tmp_path, bad_cfg, "bad.yaml")
    argv = [a.format(cfg=cfg, bad=bad, missing=tmp_path / "missing.yaml") for a in argv]
    code = cli_sweep.main(argv + ["--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("twostage sweep: error: ") and message in err
    assert not (tmp_path / "o" / cp.ROWS_FILE).exists()


def test_sweep_cli_unreachable_scheduler(tmp_path, monkeypatch):
    monkeypatch.setattr(ex.DaskExecutor, "CONNECT_TIMEOUT", 2.0)
    cfg = _write(tmp_path, base_config())
    err = io.StringIO()
    t0 = time.time()
    args = _parse(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9"])
    assert cli_sweep.run_sweep(args, io.StringIO(), err) == 2
    assert err.getvalue().startswith("twostage sweep: error: --scheduler: cannot connect to tcp://127.0.0.1:9")
    assert err.getvalue().count("\n") == 1 and time.time() - t0 < 30
    assert not (tmp_path / "o" / cp.ROWS_FILE).exists()


def test_shipped_example_loads():
    camp = cp.load_campaign(example_path("sweep-ch5"))
    assert len(camp.cells) == 6 and camp.replicates == 5 and camp.n_trials == 30
    assert camp.axes == ["box", "d2"] and camp.grid["box"] == [0.05, 0.1, 0.15]
    for c in camp.cells:
        build_denied_area(copy.deepcopy(c.config))                    # every cell is a valid problem


# ============================================================================ executors
@pytest.mark.parametrize("kind", ["inprocess", "pool"])
def test_map_unordered(kind):
    with ex.make_executor(kind, workers=1 if kind == "inprocess" else 2) as e:
        assert sorted(e.map_unordered(abs, range(-4, 4))) == [0, 1, 1, 2, 2, 3, 3, 4]
        got = sorted(e.map_unordered(math.sqrt, [4.0, -1.0, 9.0], on_error=lambda item, exc: type(exc).__name__),
                     key=str)
        assert got == [2.0, 3.0, "ValueError"]
        with pytest.raises(ValueError):
            list(e.map_unordered(math.sqrt, [-1.0]))
        it = e.map_unordered(abs, range(100))
        next(it)
        it.close()                                                   # the queued ones are cancelled
        assert sorted(e.map_unordered(abs, [-7, 7])) == [7, 7]        # and the executor still works
    with pytest.raises(ex.ExecutorError, match="closed"):
        list(e.map_unordered(abs, [1]))
    assert _no_children()


def test_make_executor_errors():
    for kwargs, msg in [({"workers": 0}, r"^workers: must be at least 1, got 0$"),
                        ({"kind": "mpi"}, r"^executor: must be one of inprocess, pool, dask, got 'mpi'$"),
                        ({"kind": "pool", "scheduler": "local"}, r"^scheduler: only for the Dask executor"),
                        ({"kind": "inprocess", "workers": 2}, r"^workers: the in-process executor has 1"),
                        ({"scheduler": "not an address"}, r"^scheduler: must be 'local' or a scheduler address"),
                        ({"scheduler": "tcp://h:1", "workers": 2}, r"^workers: not with scheduler=tcp://h:1")]:
        with pytest.raises(ConfigError, match=msg):
            ex.make_executor(**kwargs)
    assert isinstance(ex.make_executor(workers=1), ex.InProcessExecutor)
    with ex.make_executor(workers=2) as p:
        assert isinstance(p, ex.PoolExecutor) and p.label == "pool(2)"
    assert _no_children()



# ============================================================================ run_sweep / CampaignResult
def _untimed(text: str) -> list[str]:
    """Lines without timings: the 'ran' line's duration/rate/executor, the table's solve-ms column."""
    out = []
    for ln in text.splitlines():
        if ln.startswith("ran "):
            ln = re.sub(r" in .*\);", " in T;", ln)
        elif "%" in ln:
            ln = " ".join(ln.split()[:-1])
        out.append(ln)
    return out


@pytest.fixture(scope="module")
def sweep_ch5(tmp_path_factory):
    """sweep-ch5, 4 trials: through run_sweep and through the CLI, both in-process (the executors are
    compared on the small campaign of ``runs``)."""
    d = tmp_path_factory.mktemp("sweep_ch5")
    result = cp.run_sweep("sweep-ch5", d / "api", workers=1, max_trials=4)
    out = io.StringIO()
    code = cli_sweep.run_sweep(_parse(["sweep", "--example", "sweep-ch5", "--out", str(d / "cli"), "--workers", "1",
                                       "--max-trials", "4", "--no-plots", "--progress", "1000"]), out)
    assert code == 0
    return result, out.getvalue(), d


def test_run_sweep_rows(sweep_ch5):
    result, _, d = sweep_ch5
    run = result.run
    assert (run.planned, run.ran, run.errors, run.remaining, run.executor) == (30, 4, 0, 26, "inprocess")
    rows = result.rows()
    assert [(r["cell"], r["replicate"]) for r in rows] == [(0, 0), (0, 1), (0, 2), (0, 3)]
    cli_rows = _sorted(cp.TrialStore(d / "cli").read_rows())
    assert [cp.comparable(r) for r in rows] == [cp.comparable(r) for r in cli_rows]      # any executor
    # trial (0, 2) re-run independently: the example's configuration with cell 0's parameters, the seed
    # derived by hand, the controller and sampler built directly
    row = rows[2]
    cfg = load_config(example_path("sweep-ch5"))
    del cfg["sweep"]
    cfg["perturbation"] = {"box": 0.05}
    cfg["areas"]["d2"] = 2.0
    assert row["params"] == {"box": 0.05, "d2": 2.0}
    seed = int(np.random.SeedSequence(0, spawn_key=(0, 0, 2)).generate_state(1, np.uint64)[0])
    assert row["seed"] == seed
    pr, _ = build_denied_area(cfg)
    rec = simulate_trial(pr, None, UniformSampler(pr.W), np.random.default_rng(seed),
                         controller=RobustMPCController(pr, switch_rule="planned"), switch_margin=1.5)
    assert (rec.success, rec.proper_switch, rec.target_reached, rec.switch_step, rec.N) == \
        (row["success"], row["proper_switch"], row["target_reached"], row["switch_step"], row["N"])
    assert rec.cost == row["cost"] and rec.terminal_norm == row["terminal_norm"]
    assert rec.switch_distance == row["switch_distance"] and rec.false_infeasible == row["false_infeasible"]


def test_run_sweep_result(sweep_ch5):
    result, cli_out, d = sweep_ch5
    data = result.to_dict()
    json.dumps(data, allow_nan=False)
    assert data["kind"] == "campaign" and data["axes"] == ["box", "d2"] and len(data["groups"]) == 6
    assert data["total"]["finished"] == 4 and data["total"]["planned"] == 30
    assert data["groups"][0]["finished"] == 4 and data["groups"][0]["success"] == sum(r["success"]
                                                                                     for r in result.rows())
    assert data["run"]["ran"] == 4 and data["run"]["remaining"] == 26 and data["campaign"]["trials"] == 30
    # summary() is what the CLI printed after its progress lines (timings aside), then the CLI's own lines
    api = _untimed(result.summary())
    cli = _untimed(cli_out)
    i = next(k for k, ln in enumerate(cli) if ln.startswith("ran "))
    assert cli[i:i + len(api)] == api
    assert cli[i + len(api):] == ["", f"Wrote {d / 'cli' / cp.ROWS_FILE}",
                                  f"26 trials left; continue with: twostage sweep --example sweep-ch5 --out "
                                  f"{d / 'cli'} --resume"]
    assert cli[:3] == ["twostage 0.1.0: sweep example:sweep-ch5",
                       "  campaign: 6 cells (box (3) x d2 (2)) x 5 replicates = 30 trials, campaign seed 0",
                       f"  store: {d / 'cli' / cp.ROWS_FILE} (4 to run)"]
    # plot / save / repr
    figs = result.plot()
    assert list(figs) == ["heatmap-success.png"] and isinstance(figs["heatmap-success.png"], Figure)
    written = result.save(d / "copy")
    assert [p.name for p in written] == [cp.MANIFEST_FILE, cp.ROWS_FILE, "heatmap-success.png"]
    assert (d / "copy" / cp.ROWS_FILE).read_bytes() == (d / "api" / cp.ROWS_FILE).read_bytes()
    assert result.save() == [d / "api" / "heatmap-success.png"]
    text = repr(result)
    assert text.startswith("<CampaignResult campaign:") and "\n" not in text and len(text) < 300


def test_run_sweep_interrupt_and_resume(tmp_path):
    """Ctrl-C (from the progress callback) -> PartialResult with the finished rows; resume continues."""
    def stop(done, total, row):
        if done == 2:
            raise KeyboardInterrupt

    cfg = base_config(grid={"x0": [X_NEAR]}, replicates=3)
    with pytest.raises(PartialResult) as info:
        cp.run_sweep(cfg, tmp_path, workers=1, progress=stop)
    res = info.value.result
    assert isinstance(res, cp.CampaignResult) and res.run.interrupted and res.run.ran == 2
    assert res.to_dict()["run"]["interrupted"] is True and res.table.total["finished"] == 2
    assert info.value.what == "2 trial(s) of this run saved, 1 left (continue with resume=True)"
    again = cp.run_sweep(cfg, tmp_path, workers=1, resume=True)
    assert again.run.finished_before == 2 and again.run.ran == 1 and again.table.total["finished"] == 3
    nothing = cp.run_sweep(cfg, tmp_path, workers=1, resume=True)
    assert nothing.run.ran == 0 and nothing.summary().startswith("nothing to run: every trial is finished\n\n")
    with pytest.raises(ConfigError, match=r"^retry_errors: only with resume=True$"):
        cp.run_sweep(cfg, tmp_path, retry_errors=True)
    with pytest.raises(ConfigError, match=r"^config: expected a campaign, a mapping"):
        cp.run_sweep(42, tmp_path)
