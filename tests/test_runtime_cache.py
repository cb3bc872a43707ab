"""The compiled-code cache (twostage.codegen, issue 19): fallbacks that warn once, libraries loaded
only when trusted, stale builds removed, ``twostage cache info|clear``, loud compile errors.

Each build is a one-line C function (milliseconds to compile), loaded with ctypes and called, so a
test fails if the library that is returned is not the one that was built.
"""
from __future__ import annotations

import contextlib
import ctypes
import io
import os
import shutil
import time
import warnings

import pytest

from twostage import codegen
from twostage.cli import app as cli

pytestmark = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")

SOURCE = "int twostage_test_add(int x) { return x + %d; }\n"


@pytest.fixture(autouse=True)
def fresh_warnings(monkeypatch):
    monkeypatch.delenv(codegen.ENV_CC, raising=False)
    codegen.reset_warnings()
    yield
    codegen.reset_warnings()


def _call(info, x: int = 1) -> int:
    fn = ctypes.CDLL(str(info.path)).twostage_test_add
    fn.restype, fn.argtypes = ctypes.c_int, [ctypes.c_int]
    return fn(x)


def _build(k: int, cache, name: str = "tstadd"):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        info = codegen.build_shared_library(SOURCE % k, f"{name}{k}", cache_dir=cache)
    return info, [str(w.message) for w in rec if issubclass(w.category, codegen.CodegenWarning)]


def test_unusable_cache_falls_back_to_a_private_directory_with_one_warning(tmp_path):
    (tmp_path / "file").write_text("")
    bad = tmp_path / "file" / "cache"                         # below a regular file: unwritable for anyone
    first, w1 = _build(3, bad)
    again, w2 = _build(3, bad)
    assert _call(first) == 4 and again.cached and again.path == first.path
    assert first.path.parent != bad and first.path.parent.stat().st_mode & 0o077 == 0    # private (0700)
    assert len(w1) == 1 and not w2
    assert w1[0].startswith(f"cache directory {bad} is not usable (Not a directory); compiled code is cached in ")


def test_an_untrusted_library_is_not_loaded(tmp_path):
    cache = tmp_path / "cache"
    info, _ = _build(5, cache)
    assert codegen.trusted(info.path) and info.path.stat().st_mode & 0o777 == 0o755
    # another "library" under the same name, writable by the group: a shared-cache attack
    shutil.copy(info.path, tmp_path / "orig.so")
    os.chmod(info.path, 0o775)
    assert not codegen.trusted(info.path)
    before = codegen.stats["untrusted"]
    again, msgs = _build(5, cache)
    assert codegen.stats["untrusted"] == before + 1 and again.path.parent != cache and not again.cached
    assert len(msgs) == 1 and msgs[0].startswith(f"not loading {info.path}: writable by group or others")
    assert _call(again) == 6
    if hasattr(os, "chown") and os.getuid() == 0:             # root can make it another user's file
        os.chmod(info.path, 0o755)
        os.chown(info.path, 12345, -1)
        assert not codegen.trusted(info.path)
        assert "owned by user 12345" in codegen._distrust(info.path)


def test_stale_build_directories_are_removed(tmp_path):
    cache = tmp_path / "cache"
    cache.mkdir()
    old, new = cache / ".build-killed-1", cache / ".build-running-2"
    for d in (old, new):
        d.mkdir()
        (d / "x.c").write_text("int x;\n")
    past = time.time() - codegen.STALE_BUILD_S - 60
    os.utime(old, (past, past))
    info = codegen.cache_info(cache)
    assert (info["builds"], info["stale_builds"]) == (2, 1)
    built, _ = _build(7, cache)
    assert _call(built) == 8 and not old.exists() and new.exists()


def test_compile_error_warning_names_the_first_error_line(tmp_path, monkeypatch):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        assert codegen.build_shared_library("int f(void) { return y; }\n", "tstbad", cache_dir=tmp_path) is None
    (msg,) = [str(w.message) for w in rec]
    assert msg.startswith("compiling generated code 'tstbad' with ") and "tstbad.c:1:" in msg
    assert "error: " in msg and "'y' undeclared" in msg.replace("‘", "'").replace("’", "'")
    assert str(tmp_path) not in msg                                 # the build directory's path is cut
    monkeypatch.setenv(codegen.ENV_CC, "none")
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        assert codegen.build_shared_library("int g(void) { return 0; }\n", "tstnocc", cache_dir=tmp_path) is None
    assert [str(w.message) for w in rec][0].startswith("no C compiler found")


def _cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


def test_cache_info_and_clear(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv(codegen.ENV_CACHE, str(cache))
    assert _cli(["cache", "info"]) == (0, f"cache {cache}: does not exist (nothing compiled yet)\n", "")
    a, _ = _build(1, None)
    b, _ = _build(2, None)
    assert a.path.parent == b.path.parent == cache
    (cache / "notes.txt").write_text("not ours")
    os.chmod(b.path, 0o777)
    code, out, err = _cli(["cache", "info"])
    lines = out.splitlines()
    assert code == 0 and err == "" and lines[0].startswith(f"cache {cache}: 2 libraries, ")
    assert any(a.path.name in ln and "untrusted" not in ln for ln in lines)
    assert any(b.path.name in ln and "untrusted (not loaded)" in ln for ln in lines)
    size = codegen.cache_info(cache)["bytes"]
    assert size == sum(p.stat().st_size for p in cache.iterdir() if p.name != "notes.txt")
    code, out, err = _cli(["cache", "clear", "--dir", str(cache)])
    assert code == 0 and out.startswith(f"cache {cache}: removed 6 file(s) and directories")   # 2 x (.so .c .lock)
    assert sorted(p.name for p in cache.iterdir()) == ["notes.txt"]
    assert _cli(["cache", "info"])[1].startswith(f"cache {cache}: 0 libraries, 0 B in all")
