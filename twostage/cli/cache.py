"""``twostage cache info`` / ``twostage cache clear [--dir DIR]``: the compiled-code cache.

``info`` prints the cache directory (``$TWOSTAGE_CACHE``, else ``~/.cache/twostage/codegen``), its
libraries (size; ``untrusted`` for one that another user owns or others may write: it is never
loaded), the total size and the build directories left by killed builds. ``clear`` removes the
libraries, their C sources, build directories and lock files (nothing else). Both use
:mod:`twostage.codegen` (:func:`~twostage.codegen.cache_info`, :func:`~twostage.codegen.clear_cache`).

Wiring into :mod:`twostage.cli.app`: ``add_parser(subparsers)`` and ``run(args, out)``.
"""
from __future__ import annotations

import argparse
from typing import Any, TextIO

from twostage import codegen

__all__ = ["add_parser", "run"]

EXIT_OK = 0


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``cache`` sub-command to an ``argparse`` sub-parsers object; returns its parser."""
    p = subparsers.add_parser("cache", help="show or clear the compiled-code cache",
                              description="Show (info) or empty (clear) the cache of compiled C libraries "
                                          f"(${codegen.ENV_CACHE}, else ~/.cache/twostage/codegen).")
    p.add_argument("action", choices=["info", "clear"], help="info: what it holds; clear: remove it")
    p.add_argument("--dir", metavar="DIR", help=f"cache directory (default: ${codegen.ENV_CACHE} or "
                                                "~/.cache/twostage/codegen)")
    return p


def _bytes(n: int) -> str:
    for unit in ("B", "kB", "MB"):
        if n < 1000:
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} GB"


def run(args: argparse.Namespace, out: TextIO) -> int:
    """Run ``twostage cache`` for parsed ``args``; returns the exit status."""
    if args.action == "clear":
        done = codegen.clear_cache(args.dir)
        out.write(f"cache {done['directory']}: removed {done['removed']} file(s) and directories, "
                  f"{_bytes(done['bytes'])}\n")
        return EXIT_OK
    info = codegen.cache_info(args.dir)
    if not info["exists"]:
        out.write(f"cache {info['directory']}: does not exist (nothing compiled yet)\n")
        return EXIT_OK
    libs = info["libraries"]
    out.write(f"cache {info['directory']}: {len(libs)} librar{'y' if len(libs) == 1 else 'ies'}, "
              f"{_bytes(info['bytes'])} in all\n")
    for lib in libs:
        out.write(f"  {lib['name']}  {_bytes(lib['bytes'])}{'' if lib['trusted'] else '  untrusted (not loaded)'}\n")
    if info["builds"]:
        out.write(f"  {info['builds']} build director{'y' if info['builds'] == 1 else 'ies'} "
                  f"({info['stale_builds']} left by killed builds)\n")
    out.write("Remove it with: twostage cache clear\n")
    return EXIT_OK
