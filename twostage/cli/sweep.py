"""``twostage sweep`` and ``twostage sweep-summary``: Monte Carlo campaigns (see ``docs/campaigns.md``).

``twostage sweep CONFIG.yaml|--example NAME [--out DIR] [--workers N | --scheduler local|ADDRESS]
[--resume] [--max-trials K] [--retry-errors] [--no-plots] [--progress SECONDS]`` expands the ``sweep``
section of a ``denied_area`` configuration into trials and runs the unfinished ones
(:func:`twostage.campaign.run_sweep`, which appends one row per trial to ``DIR/trials.jsonl``); then
prints the per-cell table and writes ``DIR/heatmap-success.png`` (:class:`~twostage.campaign.CampaignResult`).
This module only parses the options and prints.

Executor: ``--scheduler local`` starts a Dask LocalCluster of ``--workers N`` processes (default: one
per CPU); ``--scheduler tcp://HOST:PORT`` uses a running Dask cluster; otherwise ``--workers N``
processes in a local pool (default one per CPU; ``--workers 1``: in-process).  Without either option
``sweep.workers`` / ``sweep.scheduler`` of the file apply.

``twostage sweep-summary DIR [--out PNG] [--x AXIS] [--y AXIS] [--metric M] [--bins N] [--json PATH]
[--no-plot]`` prints the success rates per grid cell and draws them as a heat map.

Exit status: 0 (also when some trials failed: they are rows with an ``error``), 2 bad input (one line
on stderr naming the key or option, e.g. ``sweep.grid.d2[1]: ...``), 3 a worker process died or the
scheduler went away (finished rows are kept; continue with ``--resume``), 130 interrupted (likewise).

Wiring into :mod:`twostage.cli.app`: ``add_parsers(subparsers)`` adds both sub-commands;
``run_sweep(args, out)`` / ``run_summary(args, out)`` run them and return the exit status.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path
from typing import Any, Sequence, TextIO

from twostage import __version__, campaign
from twostage.errors import ConfigError
from twostage.examples import example_path
from twostage.parallel import ExecutorError
from twostage.results import PartialResult

__all__ = ["add_parsers", "run_sweep", "run_summary", "main", "DEFAULT_OUT"]

EXIT_OK, EXIT_USAGE, EXIT_EXECUTOR, EXIT_INTERRUPTED = 0, 2, 3, 130
DEFAULT_OUT = "sweep-out"


def add_parsers(subparsers: Any) -> tuple[argparse.ArgumentParser, argparse.ArgumentParser]:
    """Add ``sweep`` and ``sweep-summary`` to an ``argparse`` sub-parsers object; returns both parsers."""
    p = subparsers.add_parser(
        "sweep", help="run a Monte Carlo campaign (the sweep section of a denied_area config)",
        description="Expand the sweep section of a denied_area configuration into independent trials, run the "
                    "unfinished ones (in-process, process pool or Dask) and append one row per trial to "
                    "DIR/trials.jsonl; print the success rates per cell and write DIR/heatmap-success.png.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("config", nargs="?", metavar="CONFIG.yaml", help="configuration with a sweep section")
    src.add_argument("--example", metavar="NAME", help="embedded example (e.g. sweep-ch5)")
    p.add_argument("--out", metavar="DIR", default=DEFAULT_OUT, help=f"campaign directory (default: {DEFAULT_OUT}/)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes (local pool, or the LocalCluster with --scheduler local; default: one "
                        "per CPU; 1: in-process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask: 'local' (start a LocalCluster) or a scheduler address such as tcp://HOST:8786")
    p.add_argument("--resume", action="store_true", help="continue the campaign in DIR (skip finished trials)")
    p.add_argument("--max-trials", type=int, metavar="K", help="run at most K trials now (resume later)")
    p.add_argument("--retry-errors", action="store_true", help="with --resume: also rerun trials that failed")
    p.add_argument("--no-plots", action="store_true", help="do not write the heat map")
    p.add_argument("--progress", type=float, default=10.0, metavar="SECONDS",
                   help="print a progress line at most every SECONDS (default 10; 0: after every trial)")

    s = subparsers.add_parser(
        "sweep-summary", help="success rates per grid cell of a campaign, and a heat map",
        description="Print the success rates per grid cell of the campaign in DIR and draw them as a heat map.")
    s.add_argument("dir", metavar="DIR", help="campaign directory (written by 'twostage sweep')")
    s.add_argument("--out", metavar="PNG", help="heat map file (default: DIR/heatmap-METRIC.png)")
    s.add_argument("--x", metavar="AXIS", help="parameter on the horizontal axis (default: the first)")
    s.add_argument("--y", metavar="AXIS", help="parameter on the vertical axis (default: the second)")
    s.add_argument("--metric", default="success", choices=["success", "proper_switch", "target_reached"],
                   help="rate to draw (default: success)")
    s.add_argument("--bins", type=int, default=4, metavar="N",
                   help="bins per random parameter when the campaign has no grid (default 4)")
    s.add_argument("--json", metavar="PATH", help="also write the table as JSON")
    s.add_argument("--no-plot", action="store_true", help="print the table only")
    return p, s


# ----------------------------------------------------------------------------- helpers
def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


#: The Python keywords of :func:`twostage.campaign.run_sweep` / ``CampaignResult.from_directory`` and
#: the options that set them (the library's errors name keywords, the command line's name options).
FLAGS = {"out_dir": "--out", "workers": "--workers", "scheduler": "--scheduler", "resume": "--resume",
         "max_trials": "--max-trials", "retry_errors": "--retry-errors", "x": "--x", "y": "--y", "bins": "--bins",
         "metric": "--metric", "directory": "DIR"}
_NAMES = "|".join(sorted(FLAGS, key=len, reverse=True))
_ASSIGNED = re.compile(r"(?<![\w.-])(" + _NAMES + r")=(\S+?)(?=[\s;,)]|$)")      # workers=N, resume=True
_LEADING = re.compile(r"^(" + _NAMES + r"):")                                        # max_trials: ...
_COMPOUND = re.compile(r"(?<![\w.-])(" + "|".join(k for k in FLAGS if "_" in k) + r")\b")  # out_dir anywhere


def as_flags(message: Any) -> str:
    """A library message with its keywords as options: a leading ``max_trials:`` is ``--max-trials:``,
    ``resume=True`` is ``--resume``, ``scheduler=tcp://H:P`` is ``--scheduler tcp://H:P``, ``out_dir``
    is ``--out``; "pass resume=True" reads "add --resume"."""
    text = _one_line(message).replace("pass resume=True", "add --resume").replace("differ from x", "differ from --x")
    text = _ASSIGNED.sub(lambda m: FLAGS[m.group(1)] + ("" if m.group(2) == "True" else f" {m.group(2)}"), text)
    text = _LEADING.sub(lambda m: FLAGS[m.group(1)] + ":", text)
    return _COMPOUND.sub(lambda m: FLAGS[m.group(1)], text)


def _fail(prog: str, message: Any, err: TextIO, code: int = EXIT_USAGE) -> int:
    err.write(f"{prog}: error: {as_flags(message)}\n")
    err.flush()
    return code


def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def _source(args: argparse.Namespace):
    """The configuration the arguments name (``--example NAME`` is the example even if a file has that name)."""
    if args.example is not None:
        return campaign.load_campaign(example_path(args.example), label=f"example:{args.example}")
    if args.config is None:
        raise ConfigError("give a configuration file or --example NAME (see 'twostage sweep --help')")
    return campaign.load_campaign(args.config, label=str(args.config))


def _resume_hint(args: argparse.Namespace) -> str:
    src = f"--example {args.example}" if args.example is not None else str(args.config)
    return f"twostage sweep {src} --out {args.out} --resume"


class _Printer:
    """The progress of ``twostage sweep`` on ``out`` (the ``progress`` protocol of ``run_sweep``)."""

    def __init__(self, args: argparse.Namespace, out: TextIO):
        self.args, self.out = args, out
        self.t0, self.last, self.errors = time.perf_counter(), -math.inf, 0

    def begin(self, camp) -> None:
        self.out.write(f"twostage {__version__}: sweep {camp.source}\n")
        self.out.write(f"  campaign: {camp.describe()}\n")
        self.out.flush()

    def plan(self, info: dict) -> None:
        rows = Path(self.args.out) / campaign.ROWS_FILE
        if self.args.resume and info["finished_before"]:
            what = f"resuming: {info['finished_before']} finished, {info['to_run']} to run"
        else:
            what = f"{info['to_run']} to run"
        if info["dropped_partial"]:
            what += "; dropped a truncated last line"
        self.out.write(f"  store: {rows} ({what})\n")
        ex = info["executor"]
        if ex is not None:
            self.out.write(f"  executor: {ex.describe()}\n")
        self.out.flush()
        self.t0 = time.perf_counter()

    def __call__(self, done: int, total: int, row: dict) -> None:
        self.errors += row.get("error") is not None
        now = time.perf_counter()
        if done < total and now - self.last < self.args.progress:
            return
        self.last = now
        el = now - self.t0
        rate = done / el if el > 0 else math.nan
        eta = (total - done) / rate if rate > 0 else math.nan
        self.out.write(f"  [{done}/{total}] {100 * done / total:.0f}% | {rate:.3g} trials/s | elapsed {_duration(el)}"
                       f"{'' if done == total else ' | ETA ' + _duration(eta)} | {self.errors} error"
                       f"{'s' if self.errors != 1 else ''}\n")
        self.out.flush()


# ----------------------------------------------------------------------------- sweep
def _sweep(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    if args.progress < 0:
        raise ConfigError(f"--progress: must be >= 0 seconds, got {args.progress:g}")
    interrupted = False
    try:
        result = campaign.run_sweep(_source(args), args.out, workers=args.workers, scheduler=args.scheduler,
                                    resume=args.resume, max_trials=args.max_trials, retry_errors=args.retry_errors,
                                    progress=_Printer(args, out))
    except ExecutorError as exc:
        return _fail("twostage sweep", f"{exc}; finished trials are saved in {Path(args.out) / campaign.ROWS_FILE}; "
                     f"continue with: {_resume_hint(args)}", err, EXIT_EXECUTOR)
    except PartialResult as intr:
        result, interrupted = intr.result, True
    run = result.run
    out.write(result.summary())
    out.write(f"\nWrote {run.directory / campaign.ROWS_FILE}\n")
    for path in result.save(plots=not (args.no_plots or interrupted)):   # Ctrl-C: no figures, exit now
        out.write(f"Wrote {path}\n")
    if interrupted:
        return _fail("twostage sweep", f"interrupted: {run.ran} trial(s) of this run saved, {run.remaining} left; "
                     f"continue with: {_resume_hint(args)}", err, EXIT_INTERRUPTED)
    if run.remaining:
        out.write(f"{run.remaining} trial{'s' if run.remaining != 1 else ''} left; continue with: "
                  f"{_resume_hint(args)}\n")
    return EXIT_OK


def run_sweep(args: argparse.Namespace, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """Run ``twostage sweep`` for parsed ``args`` (from :func:`add_parsers`); returns the exit status."""
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    try:
        return _sweep(args, out, err)
    except ConfigError as exc:
        return _fail("twostage sweep", exc, err)
    except KeyboardInterrupt:
        return _fail("twostage sweep", "interrupted before the campaign started", err, EXIT_INTERRUPTED)


# ----------------------------------------------------------------------------- summary
def _summary(args: argparse.Namespace, out: TextIO) -> int:
    directory = Path(args.dir)
    if not directory.is_dir():
        raise ConfigError(f"DIR: {args.dir} is not a directory")
    result = campaign.CampaignResult.from_directory(directory, x=args.x, y=args.y, bins=args.bins)
    s = result.table
    m = s.manifest
    w = out.write
    w(f"twostage {__version__}: campaign {directory} ({m.get('source', '?')})\n")
    w(f"  {len(m['cells'])} cells x {m.get('replicates', 1)} replicates; {s.total['finished']}/{s.total['planned']} "
      f"trials finished, {s.total['errors']} with an error; rates over finished trials (an error counts as a "
      "failure)\n\n")
    w(result.summary())
    if args.json:
        try:
            Path(args.json).write_text(json.dumps(s.to_dict(), indent=1, allow_nan=False) + "\n", encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"--json: cannot write {args.json}: {exc.strerror or exc}") from None
        w(f"\nWrote {args.json}\n")
    if not args.no_plot:
        path = Path(args.out) if args.out else directory / f"heatmap-{args.metric}.png"
        if path.exists() and path.is_dir():
            raise ConfigError(f"--out: {path} is a directory (give a PNG file name)")
        try:
            written = result.save_heatmap(path, x=args.x, y=args.y, metric=args.metric)
        except OSError as exc:
            raise ConfigError(f"--out: cannot write {path}: {exc.strerror or exc}") from None
        w(f"{'' if args.json else chr(10)}Wrote {written}\n")
    return EXIT_OK


def run_summary(args: argparse.Namespace, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """Run ``twostage sweep-summary`` for parsed ``args``; returns the exit status."""
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    try:
        return _summary(args, out)
    except ConfigError as exc:
        return _fail("twostage sweep-summary", exc, err)


# ----------------------------------------------------------------------------- stand-alone entry point
class _ArgError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _ArgError(f"{message} (see '{self.prog} --help')")


def main(argv: Sequence[str] | None = None) -> int:
    """``main(["sweep", "CONFIG.yaml", ...])`` or ``main(["sweep-summary", "DIR", ...])``."""
    parser = _Parser(prog="twostage")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    add_parsers(sub)
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    except _ArgError as exc:
        return _fail("twostage", exc, sys.stderr)
    if args.command == "sweep":
        return run_sweep(args)
    if args.command == "sweep-summary":
        return run_summary(args)
    return _fail("twostage", "missing command: sweep or sweep-summary", sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
