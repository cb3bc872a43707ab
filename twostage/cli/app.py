"""The command line: ``twostage solve | examples | schema | bench | bat | sweep | sweep-summary | cache``.

The command line parses arguments, calls the public API (:mod:`twostage.api`) and prints; it holds no
mathematics and no problem-specific logic. ``twostage solve CONFIG|--example NAME [--out DIR]
[--no-plots] [--trials N] [--seed S] [--workers W]`` is :func:`twostage.api.prepare` then
:meth:`~twostage.api.Prepared.solve`; it prints ``result.summary()`` and writes ``result.save(DIR)``
(``result.json`` is ``result.to_dict()``). The last three options override ``simulation.*`` of a
Monte Carlo problem type (an error for the others).

Exit status: 0 success, 2 bad input (configuration or command line), 3 solver failure or a dead
worker process, 130 interrupted, 1 internal error. Errors are one line on stderr, never a traceback unless the environment
variable ``TWOSTAGE_DEBUG=1`` is set.

Ctrl-C during a Monte Carlo still writes ``result.json``: the trials finished so far, with
``"partial": true`` (the solve raises :class:`twostage.results.PartialResult`); exit 130.
Reproducibility: :func:`twostage.jsonio.strip_volatile` removes the machine-dependent
:data:`~twostage.jsonio.VOLATILE_KEYS` (timings, worker counts); what remains is byte-identical for
the same configuration and seed.
"""
from __future__ import annotations

import argparse
import os
import sys
import traceback
from pathlib import Path
from typing import Any, Callable, Sequence, TextIO

from twostage import __version__, api
from twostage.cli import bat as cli_bat
from twostage.cli import cache as cli_cache
from twostage.cli import schema as cli_schema
from twostage.cli import sweep as cli_sweep
from twostage.config import registry
from twostage.defaults import LIMITS
from twostage.errors import ConfigError, SolverError
from twostage.examples import example_description, example_path, list_examples
from twostage.parallel import ExecutorError
from twostage.progress import ProgressBar
from twostage.results import PartialResult

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_SOLVER, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
PROG = "twostage"


class _Interrupted(KeyboardInterrupt):
    """Ctrl-C after a partial result.json was written: ``str()`` is the one-line message."""


class _UsageError(Exception):
    """Command-line usage error (reported on one line, exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line (no usage dump) and never call sys.exit."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise _UsageError(f"{message} (see '{self.prog} --help')")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG,
        description="Two-stage optimal control toward a target inside a time-costly or denied area (Cheng, 2018).",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    solve = sub.add_parser("solve", help="solve a problem from a YAML file or an embedded example",
                           description="Solve a problem; print a summary and write DIR/result.json and figures.")
    src = solve.add_mutually_exclusive_group()
    src.add_argument("config", nargs="?", metavar="CONFIG.yaml", help="configuration file")
    src.add_argument("--example", metavar="NAME", help="embedded example (see 'twostage examples')")
    solve.add_argument("--out", metavar="DIR", default="out", help="output directory (default: out/)")
    solve.add_argument("--no-plots", action="store_true", help="do not write PNG figures")
    solve.add_argument("--trials", type=int, metavar="N", help="denied_area: Monte Carlo trials per run "
                       "(overrides simulation.trials)")
    solve.add_argument("--seed", type=int, metavar="S", help="denied_area: random seed (overrides simulation.seed)")
    solve.add_argument("--workers", type=int, metavar="W", help="denied_area: worker processes "
                       "(overrides simulation.workers)")

    ex = sub.add_parser("examples", help="list the embedded examples (or print one)",
                        description="List the embedded examples, or print the YAML of one of them.")
    ex.add_argument("name", nargs="?", metavar="NAME", help="print this example's YAML (to copy and edit)")

    bench = sub.add_parser("bench", help="time the solvers side by side (benchmark suites)",
                           description="Run benchmark suites; print a table, write DIR/bench.json, bench.csv and PNGs.")
    bench.add_argument("suites", nargs="*", metavar="SUITE", help="suites to run (default: all)")
    bench.add_argument("--quick", action="store_true",
                       help="small instances and few rounds, under 2 minutes (e.g. montecarlo: 2 trials of thesis-ch5 "
                            "with Ns_max = 12)")
    bench.add_argument("--out", metavar="DIR", default="bench-out", help="output directory (default: bench-out/)")
    bench.add_argument("--no-plots", action="store_true", help="do not write PNG figures")
    bench.add_argument("--config", metavar="FILE", default=None,
                       help="pmpc suite: time this denied_area configuration instead of thesis-ch5")

    cli_schema.add_parser(sub)
    cli_bat.add_parser(sub)
    cli_cache.add_parser(sub)
    cli_sweep.add_parsers(sub)
    return parser


# ----------------------------------------------------------------------------- commands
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


def _source(args: argparse.Namespace) -> tuple[Any, str]:
    if args.example is not None:
        return api.example(args.example), f"example:{args.example}"
    if args.config is None:
        raise _UsageError("give a configuration file or --example NAME (see 'twostage solve --help')")
    return args.config, str(args.config)


def cmd_solve(args: argparse.Namespace, out: TextIO) -> int:
    config, source = _source(args)
    cfg = api.load_config(config)
    kind = registry.get(cfg)
    given = {k: getattr(args, k, None) for k in ("trials", "seed", "workers")}
    given = {k: val for k, val in given.items() if val is not None}
    for key, val in given.items():
        if kind.overrides is None:
            raise _UsageError(f"--{key}: only for denied_area configurations (this one is {cfg['problem']})")
        if val < (0 if key == "seed" else 1):
            raise _UsageError(f"--{key}: must be at least {0 if key == 'seed' else 1}, got {val}")
        top = LIMITS.get(key)
        if top is not None and val > top:
            raise _UsageError(f"--{key}: must be at most {top}, got {val}")
    prepared = api.prepare(cfg, source=source, **given)
    out_dir = _prepare_out(args.out)
    out.write(f"{PROG} {__version__}: solving {source}\n\n")
    out.flush()
    progress = ProgressBar(sys.stderr, unit="flight" if cfg["problem"].startswith("quadrotor") else "trial")
    try:
        result = prepared.solve(progress=progress)
    except PartialResult as intr:  # Ctrl-C: save what has finished, marked partial, then exit 130
        json_path = _save_partial(intr.result, out_dir, out)
        raise _Interrupted(f"stopped by the user; {intr.what} written to {json_path} (marked partial)") from None
    except ExecutorError as err:   # a worker process died: save what has finished, marked partial, exit 3
        if err.partial is None:
            raise
        json_path = _save_partial(err.partial, out_dir, out)
        raise ExecutorError(f"{err}; {err.what} written to {json_path} (marked partial)") from None
    out.write(result.summary())
    paths = _save(result, out_dir, plots=not args.no_plots)
    out.write(f"\nWrote {paths[0]}\n")
    for path in paths[1:]:
        out.write(f"Wrote {path}\n")
    return EXIT_OK


def _save_partial(result: Any, out_dir: Path, out: TextIO) -> Path:
    """Write a partial result's ``result.json`` (no figures) and its summary; returns the path."""
    json_path = _save(result, out_dir, plots=False)[0]
    out.write(result.summary())
    out.write(f"\nWrote {json_path} (partial)\n")
    return json_path


def _save(result: Any, out_dir: Path, *, plots: bool) -> list[Path]:
    try:
        return result.save(out_dir, plots=plots)
    except OSError as err:
        raise ConfigError(f"--out: cannot write to {out_dir}: {err.strerror or err}") from None


def cmd_examples(args: argparse.Namespace, out: TextIO) -> int:
    if args.name is not None:
        out.write(example_path(args.name).read_text(encoding="utf-8"))
        return EXIT_OK
    names = list_examples()
    width = max((len(n) for n in names), default=0)
    for name in names:
        out.write(f"{name:<{width}}  {example_description(name)}\n")
    out.write("\nSolve one with: twostage solve --example NAME; print its YAML with: twostage examples NAME\n")
    return EXIT_OK


def cmd_bench(args: argparse.Namespace, out: TextIO) -> int:
    from twostage import bench   # the benchmark suites import every solver: loaded only for this command

    outdir = _prepare_out(args.out)
    report = bench.run(args.suites or None, quick=args.quick, out=outdir, plots=not args.no_plots,
                       log=lambda line: out.write(line + "\n"), config=args.config)
    out.write(f"\nWrote {outdir / 'bench.json'} and {outdir / 'bench.csv'} ({report['wall_s']:.1f} s)\n")
    bad = [r for r in report["records"] if not r["agrees"]]
    for r in bad:
        out.write(f"WARNING: {r['suite']}: '{r['contender']}' disagrees with the reference\n")
    return EXIT_OK


def cmd_bat(args: argparse.Namespace, out: TextIO) -> int:
    return cli_bat.run(args, out=out)


COMMANDS: dict[str, Callable[[argparse.Namespace, TextIO], int]] = {
    "solve": cmd_solve,
    "examples": cmd_examples,
    "bench": cmd_bench,
    "bat": cmd_bat,
    "schema": lambda args, out: cli_schema.run(args, out),
    "cache": lambda args, out: cli_cache.run(args, out),
    "sweep": lambda args, out: cli_sweep.run_sweep(args, out),
    "sweep-summary": lambda args, out: cli_sweep.run_summary(args, out),
}


# ----------------------------------------------------------------------------- entry point
def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _caused_by_interrupt(err: BaseException) -> bool:
    """A ``SystemError`` whose cause or context chain holds a ``KeyboardInterrupt``."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


def _fail(kind: str, message: str, code: int) -> int:
    if os.environ.get("TWOSTAGE_DEBUG") == "1":
        traceback.print_exc()
    sys.stderr.write(f"{PROG}: {kind}: {_one_line(message)}\n")
    sys.stderr.flush()
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help / --version
            return int(exc.code or 0)
        if args.command is None:
            raise _UsageError(f"missing command: one of {', '.join(COMMANDS)} (see 'twostage --help')")
        return COMMANDS[args.command](args, sys.stdout)
    except (_UsageError, ConfigError) as err:
        return _fail("error", str(err), EXIT_USAGE)
    except SolverError as err:
        return _fail("solver error", str(err), EXIT_SOLVER)
    except ExecutorError as err:        # a worker process died, the scheduler went away
        return _fail("error", str(err), EXIT_SOLVER)
    except KeyboardInterrupt as err:
        msg = str(err) if isinstance(err, _Interrupted) else "stopped by the user"
        return _fail("interrupted", msg, EXIT_INTERRUPTED)
    except BrokenPipeError:  # e.g. 'twostage examples | head -1': stop quietly
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - avoid a second error at interpreter exit
        return EXIT_OK
    except Exception as err:  # noqa: BLE001 - the CLI never shows a traceback unless debugging
        if _caused_by_interrupt(err):   # Ctrl-C inside a C extension (e.g. CasADi) surfaces as SystemError
            return _fail("interrupted", "stopped by the user", EXIT_INTERRUPTED)
        hint = "" if os.environ.get("TWOSTAGE_DEBUG") == "1" else " (set TWOSTAGE_DEBUG=1 for a traceback)"
        return _fail("internal error", f"{type(err).__name__}: {err}{hint}", EXIT_INTERNAL)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
