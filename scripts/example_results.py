"""Run every embedded example through the CLI and save (or compare) its machine-independent output.

A refactor keeps behaviour: ``python scripts/example_results.py save DIR`` before it, then
``python scripts/example_results.py compare DIR`` after it. Each case runs the command line
(:func:`twostage.cli.app.main`) in this process, its output captured (``run_case(...,
subprocess=True)``: the installed ``twostage`` command in a subprocess); what is compared is
``result.json`` (or the campaign's ``trials.jsonl`` and ``campaign.json``) with the volatile keys
(timings, worker counts) removed, and the printed summary with its timing lines removed.

The reference copies used by ``tests/test_examples_unchanged.py`` live in ``tests/data/examples``.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import subprocess as _subprocess
import sys
import tempfile
from pathlib import Path

from twostage.jsonio import VOLATILE_KEYS

#: name -> command-line arguments (small trial counts so that the whole set runs in about a minute)
CASES = {
    "thesis-ch4": ["solve", "--example", "thesis-ch4", "--no-plots"],
    "thesis-ch5": ["solve", "--example", "thesis-ch5", "--trials", "3", "--workers", "2", "--no-plots"],
    "thesis-ch6": ["solve", "--example", "thesis-ch6", "--trials", "2", "--workers", "2", "--no-plots"],
    "sweep-ch5": ["sweep", "--example", "sweep-ch5", "--max-trials", "4", "--workers", "2", "--no-plots",
                  "--progress", "1000"],
    "bat": ["bat", "--example", "--no-plots"],
}

#: twostage.jsonio.VOLATILE_KEYS plus what else depends on the machine or the run directory
VOLATILE = set(VOLATILE_KEYS) | {"wall_time", "elapsed_s", "started", "finished", "data_dir", "directory",
                                 "command"}
_TIMING_LINE = re.compile(r"(ms|µs|us| s\b|Wall time|Wrote |elapsed|wall|took)", re.IGNORECASE)


def strip(record):
    """``record`` without the volatile keys, recursively."""
    if isinstance(record, dict):
        return {k: strip(v) for k, v in record.items() if k not in VOLATILE}
    if isinstance(record, list):
        return [strip(v) for v in record]
    return record


def _cli(args: list[str]) -> tuple[int, str, str]:
    """The command line in this process: (exit status, stdout, stderr)."""
    from twostage.cli.app import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(args)
    return code, out.getvalue(), err.getvalue()


def run_case(name: str, workdir: Path, *, subprocess: bool = False) -> dict:
    """Run one case in ``workdir``; returns {"files": {name: stripped JSON}, "stdout": [lines]}."""
    out = workdir / name
    args = list(CASES[name]) + ["--out", str(out)]
    if subprocess:
        proc = _subprocess.run([sys.executable, "-m", "twostage", *args], capture_output=True, text=True, check=False)
        code, stdout, stderr = proc.returncode, proc.stdout, proc.stderr
    else:
        code, stdout, stderr = _cli(args)
    if code != 0:
        raise RuntimeError(f"{name}: exit {code}: {stderr.strip()}")
    files = {}
    if (out / "result.json").exists():
        files["result.json"] = strip(json.loads((out / "result.json").read_text()))
    if (out / "trials.jsonl").exists():
        rows = [strip(json.loads(line)) for line in (out / "trials.jsonl").read_text().splitlines() if line]
        files["trials.jsonl"] = sorted(rows, key=lambda r: (r.get("cell"), r.get("replicate")))
    if (out / "campaign.json").exists():
        files["campaign.json"] = strip(json.loads((out / "campaign.json").read_text()))
    # a table row with rates ends in a timing column: drop that last field
    stdout = [" ".join(line.split()[:-1]) if "%" in line else line
              for line in stdout.replace(str(workdir), "WORKDIR").splitlines() if not _TIMING_LINE.search(line)]
    return {"files": files, "stdout": stdout}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("save", "compare"))
    ap.add_argument("dir", type=Path)
    ap.add_argument("--only", nargs="*", default=None)
    a = ap.parse_args(argv)
    names = a.only or list(CASES)
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            got = run_case(name, Path(tmp))  # paths in the output are replaced by WORKDIR
            ref_path = a.dir / f"{name}.json"
            if a.mode == "save":
                a.dir.mkdir(parents=True, exist_ok=True)
                ref_path.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
                print(f"saved {ref_path}")
                continue
            ref = json.loads(ref_path.read_text())
            got = json.loads(json.dumps(got, sort_keys=True))
            same_files = ref["files"] == got["files"]
            same_out = ref["stdout"] == got["stdout"]
            print(f"{name}: result {'same' if same_files else 'DIFFERENT'}, summary {'same' if same_out else 'DIFFERENT'}")
            bad += not (same_files and same_out)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
