"""The README's API tour runs as written (in a scratch directory) and prints what it says."""
from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _tour_blocks() -> list[str]:
    text = README.read_text(encoding="utf-8")
    tour = text[text.index("## A short tour of the API"):]
    tour = tour[:tour.index("\n## ", 5)]
    return re.findall(r"```python\n(.*?)```", tour, flags=re.S)


def test_the_tour_has_three_blocks():
    assert len(_tour_blocks()) == 3


@pytest.mark.parametrize("index", range(3))
def test_tour_block_runs(index, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(_tour_blocks()[index], f"README tour block {index}", "exec"), {})
    text = out.getvalue()
    if index == 0:
        assert "<TimeCostlyResult time_costly: tf=3.42013" in text and "Time-costly problem" in text
    elif index == 1:
        assert (tmp_path / "out-ch5" / "result.json").is_file() and "Overview" in text
    else:
        assert (tmp_path / "sweep-out" / "trials.jsonl").is_file()
