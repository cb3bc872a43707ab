"""A refactor keeps behaviour: the command line on every embedded example writes the same result.json
(volatile keys removed) and prints the same summary (timing lines removed) as the references saved
before the redesign (``python scripts/example_results.py save tests/data/examples``)."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("example_results", ROOT / "scripts" / "example_results.py")
example_results = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(example_results)


@pytest.mark.parametrize("name", list(example_results.CASES))
def test_cli_output_unchanged(name, tmp_path):
    ref = json.loads((ROOT / "tests" / "data" / "examples" / f"{name}.json").read_text())
    got = json.loads(json.dumps(example_results.run_case(name, tmp_path), sort_keys=True))
    assert got["files"] == ref["files"]
    assert got["stdout"] == ref["stdout"]
