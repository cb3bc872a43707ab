"""Run the fuzzing tests (tests/test_reliability_fuzz.py) and print the cases tried per entry point.

    python scripts/fuzz_counts.py            # the documented numbers (scale 1; the test suite runs 0.25)
    python scripts/fuzz_counts.py --scale 10 # ten times as many examples per entry point

The examples are derandomized, so the same scale gives the same cases and counts on every run. Prints
a Markdown table (entry point, cases, outcomes) for the documentation's "Reliability" page (docs/reliability.md); the exit
status is pytest's.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.0, help="multiply the examples per test (default 1)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        counts = Path(tmp) / "counts.json"
        env = dict(os.environ, TWOSTAGE_FUZZ_SCALE=str(args.scale), TWOSTAGE_FUZZ_COUNTS=str(counts))
        rc = subprocess.call([sys.executable, "-m", "pytest", "-q", "-p", "no:warnings", "-p", "no:cacheprovider",
                              str(ROOT / "tests" / "test_reliability_fuzz.py")], cwd=ROOT, env=env)
        data = json.loads(counts.read_text()) if counts.exists() else {}
    print("\n| entry point | cases | outcomes |\n|---|---|---|")
    total = 0
    for entry, c in sorted(data.items()):
        n = c.pop("cases", 0)
        total += n
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(c.items(), key=lambda kv: -kv[1]))
        print(f"| {entry} | {n} | {outcomes} |")
    print(f"| **total** | **{total}** | |")
    return rc


if __name__ == "__main__":
    sys.exit(main())
