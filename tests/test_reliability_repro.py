"""Reproducibility and interruption (issue "Reliability", part 4).

* The same configuration and seed give a byte-identical result.json once the machine-dependent fields
  (``twostage.jsonio.VOLATILE_KEYS``: wall/step times and worker counts) are removed, on repeated runs and
  for ``--workers 1`` and ``--workers 2``.
* Ctrl-C during a Monte Carlo leaves the finished trials in a valid result.json with ``"partial": true``
  (exit 130, one line on stderr): simulated by a progress callback raising KeyboardInterrupt after k
  trials, and with a real SIGINT sent to ``twostage solve --workers 2``.
"""
from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time

import pytest

import reliability_cases as rc
from twostage.progress import ProgressBar
from twostage.jsonio import VOLATILE_KEYS, dumps as _dumps, strip_volatile


def strict_json(path):
    def reject(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(path.read_text(encoding="utf-8"), parse_constant=reject)


def run(tmp_path, cfg, name, *extra):
    path = tmp_path / "cfg.yaml"
    path.write_text(rc.dump_yaml(cfg), encoding="utf-8")
    out = tmp_path / name
    code, stdout, err = rc.run_cli(["solve", str(path), "--out", str(out), "--no-plots", *extra])
    return code, stdout, err, out / "result.json"


def canonical(path) -> str:
    return _dumps(strip_volatile(strict_json(path)))


def da_cfg(trials=3, **sim):
    cfg = copy.deepcopy(rc.DA_BASE)
    cfg["simulation"].update(trials=trials, seed=7, **sim)
    return cfg


# ----------------------------------------------------------------------------- byte-identical results
def test_time_costly_repeated_runs_are_byte_identical(tmp_path):
    texts = []
    for i in range(2):
        code, _, err, path = run(tmp_path, rc.TC_BASE, f"run{i}")
        assert code == 0, err
        texts.append(canonical(path))
    assert texts[0] == texts[1]
    raw = [strict_json(tmp_path / f"run{i}" / "result.json") for i in range(2)]
    # only the timing fields and the environment record (versions, platform) are volatile
    assert set(raw[0]) - set(strip_volatile(raw[0])) == {"timing", "environment"}


def test_denied_area_identical_for_repeats_and_worker_counts(tmp_path):
    cfg = da_cfg(trials=3, sampler="both", compare_nominal=True)
    texts = {}
    for name, extra in (("w1a", ["--workers", "1"]), ("w1b", ["--workers", "1"]), ("w2", ["--workers", "2"])):
        code, _, err, path = run(tmp_path, cfg, name, *extra)
        assert code == 0, err
        texts[name] = canonical(path)
    assert texts["w1a"] == texts["w1b"] == texts["w2"]
    res = strict_json(tmp_path / "w2" / "result.json")
    assert len(res["runs"]) == 4 and res["runs"][0]["timing"]["workers"] == 2   # stripped, but present


def test_volatile_keys_are_only_timings_and_worker_counts():
    assert VOLATILE_KEYS == {
        # denied_area result.json
        "timing", "wall_s", "total_wall_s", "step_ms", "step_ms_median", "step_ms_max", "trial_s_median", "workers",
        # the software environment (package versions, Python, platform)
        "environment",
        # quadrotor flights (per-flight times, the (P9) build) and campaign rows
        "flight_s", "us", "ms", "seconds", "compile_s", "cached", "build_s", "library",
        "pid", "solve_ms_median", "solve_ms_mean", "solve_ms_max", "solve_ms_total"}
    rec = {"a": 1, "timing": {"x": 1}, "trials": [{"step_ms": [1.0], "cost": 2.0}], "simulation": {"workers": 2}}
    assert strip_volatile(rec) == {"a": 1, "trials": [{"cost": 2.0}], "simulation": {}}


# ----------------------------------------------------------------------------- Ctrl-C
@pytest.mark.parametrize("k", [1, 3])
def test_interrupt_keeps_exactly_the_finished_trials(tmp_path, monkeypatch, k):
    def progress(self, done, total, record=None):
        if done == k:
            raise KeyboardInterrupt
    monkeypatch.setattr(ProgressBar, "__call__", progress)
    code, out, err, path = run(tmp_path, da_cfg(trials=4), "int")
    assert code == 130
    line = rc.one_line(err)
    assert line == f"twostage: interrupted: stopped by the user; {k} finished trial(s) written to {path} (marked partial)"
    res = strict_json(path)
    assert res["partial"] is True and res["runs"][0]["partial"] is True
    assert [t["index"] for t in res["trials"]] == list(range(k))
    assert res["summary"]["trials"] == k and res["recheck"]["trials_checked"] == k
    assert "PARTIAL RESULT (interrupted)" in out and f"after {k} of 4 trials" in res["notes"][0]
    # the finished trials are the same as in an uninterrupted run
    monkeypatch.undo()
    code, _, err, full = run(tmp_path, da_cfg(trials=4), "full")
    assert code == 0, err
    ref = strip_volatile(strict_json(full))["trials"][:k]
    assert strip_volatile(res)["trials"] == ref


def test_interrupt_before_any_trial(tmp_path, monkeypatch):
    from twostage.denied import simulation as simulate

    def interrupted(problem, factory, sampler, n, **kw):
        raise simulate.MonteCarloInterrupted(simulate.MonteCarloResult([], None, kw["seed"], n, 1, 0.0, partial=True))
    monkeypatch.setattr(simulate, "run_monte_carlo", interrupted)
    code, _, err, path = run(tmp_path, da_cfg(), "none")
    assert code == 130 and "0 finished trial(s) written to" in rc.one_line(err)
    res = strict_json(path)
    assert res["partial"] is True and res["trials"] == [] and res["runs"] == []


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_real_sigint_with_two_workers(tmp_path):
    """SIGINT to 'twostage solve --workers 2' mid-run: exit 130, one line, a valid partial result.json
    whose trials are the finished ones (worker processes ignore the signal and are stopped)."""
    cfg = da_cfg(trials=80)  # more than can finish before the signal, even on a fast machine
    # IPOPT's path: no per-problem preparation before the pool starts, and trials slow enough that the
    # signal lands inside the Monte Carlo (the fast default can finish all 80 within the 6 s)
    cfg["controller"]["solver"] = "ipopt"
    path = tmp_path / "cfg.yaml"
    path.write_text(rc.dump_yaml(cfg), encoding="utf-8")
    out = tmp_path / "sig"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    # a runner started in the background (``cmd &``) ignores SIGINT, and Python then keeps it ignored in
    # the child: restore the default disposition so that the child installs its KeyboardInterrupt handler
    proc = subprocess.Popen([sys.executable, "-m", "twostage", "solve", str(path), "--out", str(out),
                             "--no-plots", "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    first = proc.stdout.readline()             # printed (and flushed) once the run has started
    assert "solving" in first
    time.sleep(6.0)                            # worker start-up plus a few trials
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    line = rc.one_line(stderr)
    assert line.startswith("twostage: interrupted: stopped by the user;") and "(marked partial)" in line
    res = strict_json(out / "result.json")
    assert res["partial"] is True
    idx = [t["index"] for t in res["trials"]]
    assert idx == sorted(set(idx)) and len(idx) < cfg["simulation"]["trials"]
    assert f"{len(idx)} finished trial(s)" in line
    assert res["recheck"]["trials_checked"] == len(idx)
