"""``twostage bat DATA_DIR [--out DIR]``: the bat experiment of thesis Chapter 2.

Reads the data set (:mod:`twostage.bat.dataset`, format in ``docs/bat.md``), analyses it
(:mod:`twostage.bat.analysis`), prints Table 2.1 and the per-trial metrics, and writes
``DIR/result.json`` and the figures (:mod:`twostage.plotting.bat`). ``--example`` runs the shipped
SYNTHETIC data set.

Exit status: 0 on success, even when some files were skipped (one line each on stderr,
``twostage bat: skipped <file>: <reason>``); 2 with one line on stderr when DATA_DIR is
missing/unreadable, the trials file is missing/malformed, the output directory cannot be
written, or the command line is wrong.

Wiring into :mod:`twostage.cli.app`: ``cli_bat.add_parser(subparsers)`` adds the sub-command and
``cli_bat.run(args)`` runs it and returns the exit status.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any, Sequence, TextIO

from twostage import __version__
from twostage.bat.study import SYNTHETIC_BANNER, analyze_bat
from twostage.errors import ConfigError

__all__ = ["add_parser", "run", "main", "PROG", "RESULT_KEYS"]

PROG = "twostage bat"
EXIT_OK, EXIT_USAGE = 0, 2
#: Top-level keys of ``result.json`` (documented in docs/bat.md).
RESULT_KEYS = ("analysis", "synthetic", "description", "data_dir", "trials_file", "processing", "table", "trials",
               "skipped", "counts", "figures", "warnings", "version", "environment", "command")


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``bat`` sub-command to an ``argparse`` sub-parsers object; returns its parser."""
    p = subparsers.add_parser(
        "bat", help="analyse the bat experiment of thesis Chapter 2 (Table 2.1, Fig. 2.4)",
        description="Analyse a bat data set (one CSV per trial plus trials.csv/trials.yaml; see docs/bat.md): "
                    "print Table 2.1 and per-trial metrics, compare each successful flight with the optimal "
                    "3-D inner stage, and write DIR/result.json and figures.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("data_dir", nargs="?", metavar="DATA_DIR",
                     help="directory with the trial CSVs and the trials file")
    src.add_argument("--example", action="store_true", help="analyse the shipped SYNTHETIC demo data set")
    p.add_argument("--out", metavar="DIR", default="out", help="output directory (default: out/)")
    p.add_argument("--no-plots", action="store_true", help="do not write PNG figures")
    return p


# ----------------------------------------------------------------------------- helpers
def _one_line(text: str) -> str:
    return " ".join(str(text).split())




def _prepare_out(out: str) -> Path:
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ConfigError(f"--out: {out} exists and is not a directory") from None
    except OSError as err:
        raise ConfigError(f"--out: cannot create directory {out}: {err.strerror or err}") from None
    if not os.access(path, os.W_OK):
        raise ConfigError(f"--out: directory {out} is not writable")
    return path


# ----------------------------------------------------------------------------- command
def _analyse(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    example = bool(getattr(args, "example", False))
    if not example and args.data_dir is None:
        raise ConfigError("give DATA_DIR or --example (see 'twostage bat --help')")
    source = "--example (shipped synthetic data set)" if example else str(args.data_dir)
    result = analyze_bat(None if example else args.data_dir, example=example)
    out_dir = _prepare_out(args.out)
    out.write(f"twostage {__version__}: bat experiment (thesis Chapter 2) - {source}\n")
    if result.dataset.synthetic:
        out.write(SYNTHETIC_BANNER + "\n")
        if result.dataset.description:
            out.write(f"  {_one_line(result.dataset.description)}\n")
    for line in result.skipped_lines:
        err.write(line + "\n")
    err.flush()
    out.write(result.summary())
    try:
        written = result.save(out_dir, plots=not args.no_plots)
    except OSError as e:
        raise ConfigError(f"--out: cannot write to {out_dir}: {e.strerror or e}") from None
    for p in written:
        out.write(("\n" if p.name == "result.json" else "") + f"Wrote {p}\n")
    if result.dataset.synthetic:
        out.write(SYNTHETIC_BANNER + "\n")
    return EXIT_OK


def run(args: argparse.Namespace, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """Run ``twostage bat`` for parsed ``args`` (from :func:`add_parser`); returns the exit status.

    Input problems (DATA_DIR, trials file, --out) are reported as one line on ``err`` and give 2;
    bad trial files are skipped (one line each) and do not change the exit status.
    """
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    try:
        return _analyse(args, out, err)
    except ConfigError as e:
        err.write(f"{PROG}: error: {_one_line(str(e))}\n")
        err.flush()
        return EXIT_USAGE


class _ArgError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _ArgError(f"{message} (see '{PROG} --help')")


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point: ``main(["DATA_DIR", "--out", "DIR"])`` (the arguments after ``bat``)."""
    parser = _Parser(prog="twostage")
    add_parser(parser.add_subparsers(dest="command"))
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(["bat", *argv])
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    except _ArgError as e:
        sys.stderr.write(f"{PROG}: error: {_one_line(str(e))}\n")
        return EXIT_USAGE
    return run(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
