"""Run the benchmark suites (same as ``twostage bench``): ``python benchmarks/run.py [SUITE ...] [--quick]``.

The suites themselves live in :mod:`twostage.bench` so that an installed wheel can run them too.
"""
import sys

from twostage.cli.app import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
