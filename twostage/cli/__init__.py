"""The command line: argument parsing and printing only; every command calls the public API.

:func:`main` is the console script ``twostage`` (and ``python -m twostage``); the commands live in
:mod:`twostage.cli.app`, loaded when ``main`` runs (so ``python -m twostage.cli.app`` works too).
"""
from __future__ import annotations

from typing import Sequence

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    try:
        from twostage.cli.app import main as run   # the entry point loads the commands
    except KeyboardInterrupt:                      # Ctrl-C while the libraries load: one line, no traceback
        import sys

        sys.stderr.write("twostage: interrupted: stopped by the user\n")
        return 130
    return run(argv)
