"""The test run is hermetic: its own compiled-code cache and output folders, nothing written outside
temporary directories.

* ``$TWOSTAGE_CACHE`` points at one directory of this run (shared by the xdist processes, under
  pytest's base temporary directory; the libraries are compiled once per run, never read from or
  written to ``~/.cache/twostage``). Subprocesses inherit it.
* hypothesis keeps no example database, and its other files (the constants cache) go to this run's
  directory (no ``.hypothesis/`` in the checkout).
* ``MPLBACKEND=Agg``: no window, in this process and in subprocesses.
* One BLAS/OpenMP thread (``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS`` = 1 unless
  set), in this process and in subprocesses, as :class:`twostage.parallel.PoolExecutor` gives its
  workers: the test processes already use both cores, and OpenBLAS's second thread on the small
  matrices here only waits for a core (``scipy.linalg.expm`` of an 8 x 8 matrix took 14 ms instead
  of 13 us on the loaded 2-core machine; a thesis-ch4 solve ~10 s instead of ~1.6 s). Set before
  numpy is imported (OpenBLAS reads them when it loads). tests/test_runtime.py starts its pool with
  other values, so the workers' ``1`` is still the library's.
* Every test is checked not to leave new files in the working directory (the checkout): a relative
  ``out/`` or ``sweep-out/`` means a test forgot its ``tmp_path``.
* The test files run heaviest first (``FILE_SECONDS``), so that with ``--dist loadfile
  --no-loadscope-reorder`` (pyproject.toml) the two xdist processes finish together: xdist's own
  order (most tests first) left the long files with few tests (the docs build, the benchmark runner,
  the examples) to the end, one process idle meanwhile.
"""
from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):    # before numpy loads
    os.environ.setdefault(_name, "1")

import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

try:
    from hypothesis import settings as _hypothesis_settings
except ImportError:  # pragma: no cover - hypothesis is in the test extra
    _hypothesis_settings = None

if _hypothesis_settings is not None:
    _hypothesis_settings.register_profile("twostage-tests", database=None)
    _hypothesis_settings.load_profile("twostage-tests")


#: Seconds per test file (setup + call + teardown of all its tests), from one ``-n 2`` run of 1448 tests
#: (a clean clone of 0bf2cfb, idle machine: 332 s); only the order matters. A file not listed counts
#: ``DEFAULT_SECONDS_PER_TEST`` per test. Re-measure (``--durations=0``) when a file grows a lot.
FILE_SECONDS: dict[str, float] = {
    "test_bench.py": 36, "test_plotting.py": 35, "test_api.py": 35, "test_runtime.py": 34, "test_docs.py": 33,
    "test_readme.py": 33, "test_denied.py": 30, "test_examples_unchanged.py": 29,
    "test_timecostly_numerics.py": 27, "test_quadrotor_experiment.py": 27, "test_campaign.py": 26,
    "test_denied_cli.py": 21, "test_fast_pmpc.py": 19, "test_reliability_fuzz.py": 18,
    "test_reliability_repro.py": 17, "test_timecostly_general.py": 13, "test_timecostly_free_t0.py": 12,
    "test_denied_general.py": 12, "test_qc2qp.py": 11, "test_switching.py": 11, "test_fast_pmpc_layouts.py": 11,
    "test_reliability_faults.py": 11, "test_edge_cases_timecostly.py": 10, "test_reliability_edges.py": 10,
    "test_bat.py": 10, "test_simulate.py": 10, "test_p9.py": 9, "test_denied_study.py": 9, "test_timecostly.py": 8,
    "test_timecostly_tf_bound.py": 7, "test_generic_ipm.py": 7, "test_fast_pmpc_records.py": 6, "test_cli.py": 6,
    "test_timecostly_reference.py": 6, "test_qc2qp_invariance.py": 5, "test_api_reprs.py": 4,
    "test_reliability_certificates.py": 4, "test_progress.py": 4, "test_lq.py": 4, "test_codegen_timeout.py": 3,
    "test_sets.py": 3, "test_pmpc_model.py": 2,
}
DEFAULT_SECONDS_PER_TEST = 0.05


def pytest_collection_modifyitems(session, config, items) -> None:
    """Heaviest test file first (a stable sort: the order inside a file is kept)."""
    count: dict[str, int] = {}
    for item in items:
        count[item.nodeid.split("::")[0]] = count.get(item.nodeid.split("::")[0], 0) + 1

    def weight(item) -> float:
        path = item.nodeid.split("::")[0]
        return -FILE_SECONDS.get(Path(path).name, DEFAULT_SECONDS_PER_TEST * count[path])

    items.sort(key=weight)


def _run_root(config) -> Path:
    """A directory shared by the xdist processes of this run (the controller's base temporary
    directory), or a new one without xdist."""
    factory = getattr(config, "_tmp_path_factory", None)
    if factory is not None:
        base = factory.getbasetemp()
        # xdist: each process's base is .../popen-gwN; their parent is the controller's
        root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
        return root
    return Path(tempfile.mkdtemp(prefix="twostage-tests-"))


@pytest.hookimpl(trylast=True)             # after the tmp_path plugin has set up its factory
def pytest_configure(config) -> None:
    os.environ.setdefault("MPLBACKEND", "Agg")
    cache = _run_root(config) / "twostage-codegen-cache"
    cache.mkdir(parents=True, exist_ok=True)
    os.environ["TWOSTAGE_CACHE"] = str(cache)
    # hypothesis's own files (its constants cache) in this run's directory, not ./.hypothesis
    home = _run_root(config) / "hypothesis"
    os.environ["HYPOTHESIS_STORAGE_DIRECTORY"] = str(home)
    try:
        from hypothesis.configuration import set_hypothesis_home_dir
    except ImportError:  # pragma: no cover - hypothesis is in the test extra
        return
    set_hypothesis_home_dir(home)


@pytest.fixture(autouse=True)
def _writes_nothing_in_the_checkout(request):
    """Fail a test that leaves a new file or folder in the working directory."""
    cwd = Path.cwd()
    before = set(os.listdir(cwd))
    yield
    if Path.cwd() != cwd:          # a test that chdir'ed (monkeypatch restores it afterwards)
        return
    new = sorted(set(os.listdir(cwd)) - before - {".pytest_cache", ".coverage"}
                 - {n for n in os.listdir(cwd) if n.startswith(".coverage.")})
    assert not new, f"the test wrote {new} into {cwd} (use tmp_path)"
