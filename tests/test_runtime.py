"""A runtime that never hangs (issue 19): the local pool on loky, worker deaths, Ctrl-C, progress.

Asserted, with real processes (each test a few seconds of a tiny denied-area problem):

* an unguarded script, the same script on standard input and a ``python -c`` one-liner, each with
  ``workers=2``, give byte for byte the study of ``workers=1`` (in this process; volatile keys aside),
  each within 2 minutes, and the script's top level runs once;
* a worker killed with SIGKILL during ``twostage sweep`` ends the run within 20 s with one line on
  stderr (no traceback), exit status 3 and the finished rows saved; in :func:`run_tasks` the dead
  worker is an :class:`ExecutorError` carrying the finished results and the other worker is gone;
* Ctrl-C (SIGINT) during a campaign of ``twostage sweep`` on a pool exits 130 within 10 s with every
  finished row in ``trials.jsonl`` (as many as the message says) and no worker left;
* a failing per-worker Setup raises its own exception in a pool, as in-process; the thread variables
  are set in the workers only; ``mp_context`` other than loky is refused;
* ``ts.sweep(..., progress=True|False|callable)`` like ``ts.solve``; Python errors name keywords,
  the command line's name options.
"""
from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest
import yaml

import twostage as ts
from twostage import ConfigError
from twostage import campaign as cp
from twostage import parallel
from twostage.cli import sweep as cli_sweep
from twostage.config import load_config
from twostage.examples import example_path


def tiny_config(trials: int = 2, ns_max: int = 8) -> dict:
    """thesis-ch5 from near the area with a short horizon: a trial takes a fraction of a second."""
    cfg = load_config(example_path("thesis-ch5"))
    cfg["x0"] = [7, 0, 1, -2]
    cfg["controller"]["Ns_max"] = ns_max
    cfg["simulation"] = {"trials": trials, "seed": 5, "sampler": "uniform", "compare_nominal": False,
                         "compare_rules": False, "workers": 1}
    return cfg


def campaign_config(replicates: int) -> dict:
    cfg = tiny_config()
    cfg["sweep"] = {"grid": {"box": [0.05, 0.1]}, "replicates": replicates}
    return cfg


def _workers(proc_pid: int) -> list[psutil.Process]:
    """The loky worker processes under ``proc_pid``."""
    try:
        kids = psutil.Process(proc_pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    out = []
    for p in kids:
        try:
            if "popen_loky" in " ".join(p.cmdline()) and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.Error:
            pass
    return out


def _alive(procs) -> list:
    left = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                left.append(p)
        except psutil.NoSuchProcess:
            pass
    return left


def _gone(procs, timeout: float = 10.0) -> bool:
    t0 = time.time()
    while _alive(procs) and time.time() - t0 < timeout:
        time.sleep(0.1)
    return not _alive(procs)


def _busy(procs) -> float:
    """CPU seconds the processes have used (those that exited count 0)."""
    total = 0.0
    for p in procs:
        try:
            total += p.cpu_times().user
        except psutil.Error:
            pass
    return total


def _rows(path: Path) -> list[dict]:
    return [json.loads(ln) for ln in path.read_text().splitlines()] if path.exists() else []


# ============================================================================ any __main__
SCRIPT = """\
import json, sys
import twostage as ts
from twostage.jsonio import strip_volatile
sys.stderr.write("TOP LEVEL RAN\\n")
study = ts.solve(json.loads({cfg!r}), workers={workers})
sys.stdout.write(json.dumps(strip_volatile(study.to_dict()), sort_keys=True))
"""


def _run(args, **kw) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=120, **kw)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_unguarded_script_stdin_and_c_match_workers_1(tmp_path):
    from twostage import codegen
    from twostage.jsonio import strip_volatile

    cfg = json.dumps(tiny_config(trials=3))
    codegen.reset_warnings()                    # warnings are issued once per process: as in a fresh one
    ref = json.dumps(strip_volatile(ts.solve(json.loads(cfg), workers=1).to_dict()), sort_keys=True)
    assert len(json.loads(ref)["trials"]) == 3
    two = SCRIPT.format(cfg=cfg, workers=2)
    (tmp_path / "two.py").write_text(two)
    for args, stdin in (([str(tmp_path / "two.py")], None), (["-"], two), (["-c", two], None)):
        t0 = time.time()
        got = _run(args, input=stdin, cwd=tmp_path)
        assert got.stdout == ref, args[0]                            # byte for byte
        assert got.stderr.count("TOP LEVEL RAN") == 1, got.stderr    # the workers never re-ran __main__
        assert time.time() - t0 < 120


# ============================================================================ dead workers
def _slow(state, x):
    time.sleep(0.3)
    return os.getpid(), x * state


def test_run_tasks_dead_worker_is_one_line_with_the_finished_results():
    done = []

    def progress(k, n, result):
        done.append(result)
        if len(done) == 3:                                           # kill the worker of a finished task
            os.kill(result[0], signal.SIGKILL)

    t0 = time.time()
    with pytest.raises(parallel.ExecutorError) as info:
        parallel.run_tasks(_slow, range(40), setup=parallel.Setup(int, "2"), workers=2, progress=progress)
    assert time.time() - t0 < 20
    msg = str(info.value)
    assert "\n" not in msg and "a worker process died" in msg and "SIGKILL" in msg
    assert len(info.value.results) >= 3
    assert all(info.value.results[i][1] == 2 * i for i in info.value.results)
    assert _gone(_workers(os.getpid()))


def _setup_fails():
    raise ValueError("the setup's own words")


def _env(state, name):
    return os.getpid(), os.environ.get(name)


@pytest.fixture(scope="module")
def pool():
    """One pool of 2 for the tests that only need live workers (each pool start imports the package twice).
    Its workers start while this process has the thread variables at "3" (tests/conftest.py sets them to
    "1" for the run): a worker's "1" is then the library's, not inherited; ``ex.started`` are their pids."""
    before = {k: os.environ.get(k) for k in parallel.THREAD_ENV}
    with parallel.make_executor(workers=2) as ex:
        with pytest.MonkeyPatch.context() as mp:
            for k in parallel.THREAD_ENV:
                mp.setenv(k, "3")
            parallel.run_tasks(_env, ["OMP_NUM_THREADS"] * 4, executor=ex)      # both workers start now
            ex.started = {p.pid for p in _workers(os.getpid())}
        assert len(ex.started) == 2
        ex.env_before = before
        yield ex


def test_failing_setup_raises_its_own_exception(pool):
    for executor in (None, pool):                                 # in-process, then in the pool's workers
        with pytest.raises(ValueError, match="^the setup's own words$"):
            parallel.run_tasks(_slow, range(4), setup=parallel.Setup(_setup_fails), executor=executor)
    assert parallel.run_tasks(_slow, [5], setup=parallel.Setup(int, "3"), executor=pool)[0][1] == 15  # pool usable


def test_thread_variables_only_in_the_workers(pool):
    for name in parallel.THREAD_ENV:
        answers = parallel.run_tasks(_env, [name] * 4, executor=pool)
        assert {value for _, value in answers} == {"1"}
        assert {pid for pid, _ in answers} <= pool.started                      # the workers started under "3"
    assert {k: os.environ.get(k) for k in parallel.THREAD_ENV} == pool.env_before    # this process: untouched
    with pytest.raises(ConfigError, match=r"^mp_context: only 'loky'"):
        parallel.PoolExecutor(2, mp_context="forkserver")


def _kill_a_worker_when(args: list, ready) -> tuple:
    """Run ``python -m twostage ARGS``; once ``ready(pid)`` holds (within 90 s) SIGKILL one of its 2 workers.
    Returns ``(returncode, stdout, stderr, seconds from the kill to the exit, the workers)``."""
    proc = subprocess.Popen([sys.executable, "-m", "twostage", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        t0 = time.time()
        while time.time() - t0 < 90 and proc.poll() is None and not ready(proc.pid):
            time.sleep(0.05)
        workers = _workers(proc.pid)
        assert proc.poll() is None and len(workers) == 2, "the run ended before a worker could be killed"
        t_kill = time.time()
        workers[0].kill()
        stdout, stderr = proc.communicate(timeout=30)
        took = time.time() - t_kill
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, stdout, stderr, took, workers


def test_sweep_worker_sigkill_ends_in_one_line(tmp_path):
    cfg = tmp_path / "camp.yaml"
    cfg.write_text(yaml.safe_dump(campaign_config(replicates=20)))
    out = tmp_path / "out"
    code, stdout, stderr, took, workers = _kill_a_worker_when(
        ["sweep", str(cfg), "--out", str(out), "--workers", "2", "--no-plots"],
        lambda pid: len(_rows(out / cp.ROWS_FILE)) >= 2)
    assert took < 20 and code == 3, (took, code, stderr)
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1, stderr
    assert "a worker process died" in stderr and "continue with: twostage sweep" in stderr
    rows = _rows(out / cp.ROWS_FILE)
    assert 2 <= len(rows) < 40 and all(r["error"] is None for r in rows)
    assert _gone(workers)


def test_solve_worker_sigkill_saves_the_finished_trials(tmp_path):
    """``twostage solve`` of a Monte Carlo on 2 workers, one SIGKILLed once trials have finished: exit 3
    within 20 s, one line naming the death and the partial result.json, which holds exactly the trials
    the line counts, each equal to the same trial of an in-process run."""
    from twostage.jsonio import strip_volatile

    cfg = tmp_path / "mc.yaml"
    cfg.write_text(yaml.safe_dump(tiny_config(trials=2000)))
    out = tmp_path / "out"
    code, stdout, stderr, took, workers = _kill_a_worker_when(       # trials finish (a trial: ~0.1 s busy)
        ["solve", str(cfg), "--out", str(out), "--workers", "2", "--no-plots"],
        lambda pid: len(_workers(pid)) == 2 and _busy(_workers(pid)) >= 4)
    assert took < 20 and code == 3, (took, code, stderr)
    line = [ln for ln in stderr.splitlines() if ln.startswith("twostage:")]
    assert "Traceback" not in stderr and len(line) == 1, stderr
    assert "a worker process died" in line[0] and "(marked partial)" in line[0], line
    k = int(line[0].split("; ")[-1].split(" finished trial(s)")[0])
    data = json.loads((out / "result.json").read_text())
    assert data["partial"] is True and 1 <= k < 2000 and len(data["trials"]) == k
    assert data["notes"][0].startswith("a worker process died") and "PARTIAL RESULT (a worker process died)" in stdout
    assert _gone(workers)
    kept = [t for t in strip_volatile(data)["trials"] if t["index"] < 4]    # trial i's seed: independent of n
    ref = strip_volatile(ts.solve(tiny_config(trials=4), workers=1).to_dict())["trials"]
    assert kept and kept == [ref[t["index"]] for t in kept]


def test_api_worker_death_carries_the_partial_result(monkeypatch):
    """In Python the dead worker is the ExecutorError, with ``partial`` the study over the finished trials
    (its provenance recorded); the real death of a flight worker: tests/test_quadrotor_experiment.py."""
    from twostage.denied import simulation

    real = parallel.run_tasks

    def dies_after_two(fn, items, **kw):              # the first two tasks run, then the pool 'dies'
        items = list(items)
        done = dict(enumerate(real(fn, items[:2], **dict(kw, progress=None))))
        err = parallel.ExecutorError("pool(2): a worker process died (exit codes {9: 'SIGKILL'})")
        err.results = done
        raise err

    monkeypatch.setattr(simulation.parallel, "run_tasks", dies_after_two)
    with pytest.raises(parallel.ExecutorError) as info:
        ts.solve(tiny_config(trials=5))
    part = info.value.partial
    assert info.value.what == "2 finished trial(s)" and part.partial and part.n_trials == 2
    d = part.to_dict()
    assert d["partial"] is True and [t["index"] for t in d["trials"]] == [0, 1] and d["config_source"] == "mapping"
    assert "PARTIAL RESULT (a worker process died)" in part.summary()


# ============================================================================ Ctrl-C
def test_sweep_ctrl_c_exits_130_with_the_finished_rows(tmp_path):
    """SIGINT once a row is in (the workers are then busy with the next trials): exit 130 within 10 s,
    the rows kept."""
    cfg = tmp_path / "camp.yaml"
    cfg.write_text(yaml.safe_dump(campaign_config(replicates=20)))
    out = tmp_path / "out"
    # a runner started in the background ignores SIGINT and the child would inherit that: restore it
    proc = subprocess.Popen([sys.executable, "-m", "twostage", "sweep", str(cfg), "--out", str(out), "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        t0 = time.time()
        while time.time() - t0 < 90 and proc.poll() is None and not _rows(out / cp.ROWS_FILE):
            time.sleep(0.05)
        workers = _workers(proc.pid)
        assert proc.poll() is None and len(workers) == 2, "the campaign ended before Ctrl-C"
        t_int = time.time()
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
        took = time.time() - t_int
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and took < 10, (proc.returncode, took, stderr)
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1, stderr
    saved = int(stderr.split("interrupted: ")[1].split(" trial(s)")[0])
    rows = _rows(out / cp.ROWS_FILE)                              # every line complete JSON
    assert len(rows) == saved >= 1 and len({(r["cell"], r["replicate"]) for r in rows}) == saved
    assert f"continue with: twostage sweep {cfg} --out {out} --resume" in stderr
    assert not (out / "heatmap-success.png").exists()            # no figures after Ctrl-C
    assert _gone(workers)


# ============================================================================ Python and command-line options
def test_sweep_progress_true_false_callable(tmp_path, capsys):
    cfg = campaign_config(replicates=1)
    seen = []
    a = ts.sweep(cfg, tmp_path / "a", workers=1, progress=lambda k, n, row: seen.append((k, n, row["cell"])))
    assert [s[:2] for s in seen] == [(1, 2), (2, 2)] and sorted(s[2] for s in seen) == [0, 1]
    b = ts.sweep(cfg, tmp_path / "b", workers=1, progress=True)
    assert "sweep" in capsys.readouterr().err                     # the bar, on stderr
    c = ts.sweep(cfg, tmp_path / "c", workers=1, progress=False)
    assert capsys.readouterr().err == ""
    rows = [[cp.comparable(r) for r in sorted(_rows(d / cp.ROWS_FILE), key=lambda r: r["cell"])]
            for d in (tmp_path / "a", tmp_path / "b", tmp_path / "c")]
    assert rows[0] == rows[1] == rows[2] and a.run.ran == b.run.ran == c.run.ran == 2


def test_errors_name_keywords_in_python_and_options_on_the_command_line(tmp_path):
    cfg = campaign_config(replicates=1)
    ts.sweep(cfg, tmp_path, workers=1, max_trials=1)
    with pytest.raises(ConfigError, match=r"^out_dir: .* already holds a campaign .*; pass resume=True to continue "
                                          r"it, or choose another out_dir$"):
        ts.sweep(cfg, tmp_path, workers=1)
    with pytest.raises(ConfigError, match=r"^retry_errors: only with resume=True$"):
        ts.sweep(cfg, tmp_path, retry_errors=True)
    with pytest.raises(ConfigError, match=r"^max_trials: must be at least 1, got 0$"):
        ts.sweep(cfg, tmp_path, max_trials=0)
    for call, args in ((ts.sweep, (cfg, tmp_path / "p")), (ts.solve, (tiny_config(),))):
        with pytest.raises(ConfigError, match=r"^progress: expected True, False, None or a callable, got int$"):
            call(*args, progress=5)
    path = tmp_path / "camp.yaml"
    path.write_text(yaml.safe_dump(cfg))
    for argv, message in ((["--out", str(tmp_path)], f"--out: {tmp_path} already holds a campaign (1 trial row in "
                           "trials.jsonl); add --resume to continue it, or choose another --out"),
                          (["--out", str(tmp_path), "--retry-errors"], "--retry-errors: only with --resume"),
                          (["--out", str(tmp_path), "--max-trials", "0"], "--max-trials: must be at least 1, got 0")):
        err = io.StringIO()
        code = cli_sweep.run_sweep(cli_sweep_args(["sweep", str(path), *argv]), io.StringIO(), err)
        assert code == 2 and err.getvalue() == f"twostage sweep: error: {message}\n"


def cli_sweep_args(argv):
    import argparse

    parser = argparse.ArgumentParser()
    cli_sweep.add_parsers(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_as_flags_leaves_keys_of_the_file_alone():
    assert cli_sweep.as_flags("sweep.workers: must be at least 1, got 0") == "sweep.workers: must be at least 1, got 0"
    assert cli_sweep.as_flags("workers: not with scheduler=tcp://h:1 (the cluster's workers are used; workers=N "
                              "applies to the local pool or scheduler=local)") == \
        "--workers: not with --scheduler tcp://h:1 (the cluster's workers are used; --workers N applies to the " \
        "local pool or --scheduler local)"


# ============================================================================ compiled-code cache
def test_unwritable_cache_still_solves_with_one_warning(tmp_path):
    """``TWOSTAGE_CACHE`` below a regular file (unwritable even for root): the solve falls back to a
    private directory, warns once, and gives the trials of a normal run (the same compiled kernel)."""
    from twostage.jsonio import strip_volatile

    cfg = tiny_config(trials=1)
    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump(cfg))
    (tmp_path / "a-file").write_text("")
    env = dict(os.environ, TWOSTAGE_CACHE=str(tmp_path / "a-file" / "cache"))
    proc = subprocess.run([sys.executable, "-m", "twostage", "solve", str(path), "--out", str(tmp_path / "out"),
                           "--no-plots"], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr
    got = json.loads((tmp_path / "out" / "result.json").read_text())
    warned = [w for w in got["warnings"] if w["category"] == "CodegenWarning"]
    assert len(warned) == 1 and warned[0]["count"] == 1, got["warnings"]
    assert f"cache directory {tmp_path / 'a-file' / 'cache'} is not usable (Not a directory)" in warned[0]["message"]
    assert "1 x CodegenWarning" in proc.stdout                   # the summary says so too
    ref = strip_volatile(ts.solve(cfg).to_dict())                 # this run's own (writable) cache
    assert strip_volatile(got)["trials"] == json.loads(json.dumps(ref["trials"]))
    assert sum(t["solve_outcomes"].get("fast", 0) for t in got["trials"]) > 0
