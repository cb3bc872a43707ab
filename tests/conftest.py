"""The test run is hermetic: its own compiled-code cache and output folders, nothing written outside
temporary directories.

* ``$TWOSTAGE_CACHE`` points at one directory of this run (shared by the xdist processes, under
  pytest's base temporary directory; the libraries are compiled once per run, never read from or
  written to ``~/.cache/twostage``). Subprocesses inherit it.
* hypothesis keeps no example database (no ``.hypothesis/`` in the checkout).
* ``MPLBACKEND=Agg``: no window, in this process and in subprocesses.
* Every test is checked not to leave new files in the working directory (the checkout): a relative
  ``out/`` or ``sweep-out/`` means a test forgot its ``tmp_path``.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

try:
    from hypothesis import settings as _hypothesis_settings
except ImportError:  # pragma: no cover - hypothesis is in the test extra
    _hypothesis_settings = None

if _hypothesis_settings is not None:
    _hypothesis_settings.register_profile("twostage-tests", database=None)
    _hypothesis_settings.load_profile("twostage-tests")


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
