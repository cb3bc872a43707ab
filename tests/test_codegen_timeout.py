"""A compile that hits its timeout kills the compiler's whole process group (issue 20 item 4): a fake
compiler that starts a child (as ``cc`` starts ``cc1``) and waits; after the timeout neither is left."""
from __future__ import annotations

import os
import subprocess
import sys
import time
import warnings

import pytest

from twostage import codegen

pytestmark = pytest.mark.skipif(os.name != "posix", reason="process groups")


def _fake_compiler(tmp_path):
    pidfile = tmp_path / "child.pid"
    script = tmp_path / "fakecc"
    script.write_text(f"#!/bin/sh\nsleep 300 &\necho $! > {pidfile}\nwait\n")
    script.chmod(0o755)
    return script, pidfile


def _gone(pid: int, within: float = 5.0) -> bool:
    end = time.monotonic() + within
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        # a zombie not yet reaped by init counts as gone only once reaped; check its state
        try:
            with open(f"/proc/{pid}/stat") as fh:
                if fh.read().split()[2] == "Z":
                    return True
        except OSError:
            return True
        time.sleep(0.05)
    return False


def _wait_for(pidfile, within: float = 5.0) -> int:
    end = time.monotonic() + within
    while time.monotonic() < end:
        if pidfile.exists() and pidfile.read_text().strip():
            return int(pidfile.read_text())
        time.sleep(0.02)
    raise AssertionError("the fake compiler did not start its child")


def test_run_compiler_kills_the_process_group_on_timeout(tmp_path):
    script, pidfile = _fake_compiler(tmp_path)
    t0 = time.monotonic()
    with pytest.raises(subprocess.TimeoutExpired):
        codegen.run_compiler([str(script)], timeout=1.0)
    assert time.monotonic() - t0 < 30                    # not the child's 300 s
    assert _gone(_wait_for(pidfile)), "the compiler's child is still running"


def test_build_timeout_is_a_warning_naming_it_and_leaves_no_process(tmp_path, monkeypatch):
    script, pidfile = _fake_compiler(tmp_path)
    monkeypatch.setattr(codegen, "COMPILE_TIMEOUT_S", 1)
    codegen.reset_warnings()
    codegen._compiler_version.cache_clear()
    t0 = time.monotonic()
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        info = codegen.build_shared_library("int f(void) { return 0; }\n", "timeout_probe",
                                            compiler=str(script), cache_dir=tmp_path / "cache")
    # the version probe (``fakecc --version`` hangs too) is bounded by the compile timeout as well:
    # it had waited 30 s and left its ``sleep`` child behind
    assert time.monotonic() - t0 < 20
    assert info is None
    msgs = [str(w.message) for w in rec if issubclass(w.category, codegen.CodegenWarning)]
    assert len(msgs) == 1 and "timed out after 1 s" in msgs[0], msgs
    assert "timed out" in codegen.build_errors["timeout_probe"]
    assert _gone(_wait_for(pidfile)), "the compiler's child is still running"


def test_run_compiler_returns_the_output_of_a_normal_run(tmp_path):
    proc = codegen.run_compiler([sys.executable, "-c", "import sys; print('out'); print('err', file=sys.stderr)"],
                                timeout=60)
    assert (proc.returncode, proc.stdout.strip(), proc.stderr.strip()) == (0, "out", "err")
