"""``twostage schema [PROBLEM] [--json]``: the configuration keys of each problem type.

Without ``--json`` it prints the key reference of ``PROBLEM`` (every problem type when none is given):
one line per key path with its type and bounds, its default (``required`` when it has to be given)
and what it means. With ``--json`` it prints the JSON Schema (draft 2020-12) of ``PROBLEM``'s
configuration, e.g. for an editor's completion and validation of YAML files::

    twostage schema --json denied_area > denied_area.schema.json
    # VS Code (YAML extension):  # yaml-language-server: $schema=denied_area.schema.json

The schema comes from :mod:`twostage.config.registry`, the same tables that check the files.

Wiring into :mod:`twostage.cli.app`: ``cli_schema.add_parser(subparsers)`` adds the sub-command and
``cli_schema.run(args, out)`` runs it and returns the exit status; an unknown problem type raises
:class:`twostage.ConfigError` (one line, exit status 2 in the command line).
"""
from __future__ import annotations

import argparse
import json
from typing import Any, TextIO

from twostage.config.registry import PROBLEMS
from twostage.errors import ConfigError
from twostage.values import did_you_mean

__all__ = ["add_parser", "run"]

EXIT_OK = 0


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``schema`` sub-command to an ``argparse`` sub-parsers object; returns its parser."""
    p = subparsers.add_parser(
        "schema", help="print the configuration keys of a problem type (or its JSON Schema)",
        description="Print the configuration keys of a problem type: key path, type and bounds, default, "
                    "meaning; with --json the JSON Schema (draft 2020-12) of its configuration files.")
    p.add_argument("problem", nargs="?", metavar="PROBLEM",
                   help=f"problem type ({', '.join(PROBLEMS)}; default: all of them)")
    p.add_argument("--json", action="store_true", help="print the JSON Schema of PROBLEM instead")
    return p


def _problem(name: str):
    if name not in PROBLEMS:
        known = list(PROBLEMS)
        hint = did_you_mean(name, known)
        raise ConfigError(f"PROBLEM: unknown problem type {name!r} (known: {', '.join(known)}){hint}")
    return PROBLEMS[name]


def run(args: argparse.Namespace, out: TextIO) -> int:
    """Run ``twostage schema`` for parsed ``args`` (from :func:`add_parser`); returns the exit status.

    Raises
    ------
    ConfigError
        An unknown problem type, or ``--json`` without one.
    """
    if args.json:
        if args.problem is None:
            raise ConfigError(f"--json: give the problem type (one of: {', '.join(PROBLEMS)})")
        out.write(json.dumps(_problem(args.problem).schema.json_schema(), indent=2) + "\n")
        return EXIT_OK
    kinds = [_problem(args.problem)] if args.problem is not None else list(PROBLEMS.values())
    out.write("\n".join(kind.schema.reference() for kind in kinds))
    if args.problem is None:
        out.write("\nMatrices: a list of rows, a number s (s I) or a flat list (a diagonal matrix). "
                  "JSON Schema: twostage schema --json PROBLEM\n")
    return EXIT_OK
