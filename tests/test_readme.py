"""The README works as written: its quick start and API tour run (in a scratch directory) and print
what they say, the install lines are the ones CI uses, and its links point at files that exist.
(A call of ``ts.solve`` that a block repeats with the same arguments is answered once per module.)"""
from __future__ import annotations

import contextlib
import io
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def _section(title: str) -> str:
    text = README.read_text(encoding="utf-8")
    start = text.index(f"## {title}")
    end = text.find("\n## ", start + 3)
    return text[start:] if end < 0 else text[start:end]


def _python_blocks(section: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def _tour_blocks() -> list[str]:
    return _python_blocks(_section("A short tour of the API"))


_SOLVED: dict = {}


def _solve_once(config, **options):
    """``twostage.solve`` that answers a repeated call (same example, same options) with the result of
    the first: the quick start and the tour both solve thesis-ch4; everything else runs as written."""
    import twostage.api

    key = (config, tuple(sorted(options.items()))) if isinstance(config, str) else None
    if key is None:
        return twostage.api.solve(config, **options)
    if key not in _SOLVED:
        _SOLVED[key] = twostage.api.solve(config, **options)
    return _SOLVED[key]


def _run(code: str, label: str) -> str:
    import twostage

    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.MonkeyPatch.context() as mp:
        mp.setattr(twostage, "solve", _solve_once)
        exec(compile(code, label, "exec"), {})
    return out.getvalue()


def test_the_tour_has_three_blocks():
    assert len(_tour_blocks()) == 3


@pytest.mark.parametrize("index", range(3))
def test_tour_block_runs(index, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = _run(_tour_blocks()[index], f"README tour block {index}")
    if index == 0:
        assert "<TimeCostlyResult time_costly: tf=3.42013" in text and "Time-costly problem" in text
    elif index == 1:
        assert (tmp_path / "out-ch5" / "result.json").is_file() and "Overview" in text
    else:
        assert (tmp_path / "sweep-out" / "trials.jsonl").is_file()


def test_quick_start_comes_first_and_installs_for_users():
    text = README.read_text(encoding="utf-8")
    headings = re.findall(r"^## (.+)$", text, flags=re.M)
    assert headings[0] == "Quick start", headings
    quick = _section("Quick start")
    assert re.search(r"^python -m pip install \.\s*$", quick, flags=re.M), "users install with plain `pip install .`"
    assert "[test]" not in quick and "[docs]" not in quick
    assert "twostage solve --example thesis-ch4" in quick


def test_quick_start_python_block_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (block,) = _python_blocks(_section("Quick start"))
    text = _run(block, "README quick start")
    assert "Time-costly problem" in text and "strong duality: yes" in text
    assert (tmp_path / "out" / "result.json").is_file() and list((tmp_path / "out").glob("*.png"))


def test_ci_installs_and_tests_as_the_readme_says():
    """Every install and test command of .ci/run is a line of the README (CI does what a developer is told)."""
    readme_lines = {line.split("#")[0].strip() for line in README.read_text(encoding="utf-8").splitlines()}
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    commands = [c.strip() for c in ci if c.strip().startswith(("python -m pip install", "python -m pytest"))
                and "--upgrade pip" not in c]
    assert 'python -m pip install ".[test]"' in commands and "python -m pytest" in commands, commands
    for command in commands:
        assert command in readme_lines, f"{command!r} (in .ci/run) is not a README line"
    assert "about 6 minutes" in _section("For developers")


def test_extras_the_readme_names_exist_and_test_builds_the_docs():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    extras = project["optional-dependencies"]
    for name in re.findall(r'pip install (?:-e )?"\.\[(\w+)\]"', README.read_text(encoding="utf-8")):
        assert name in extras, name
    names = lambda reqs: {re.split(r"[\[<>=! ]", r, maxsplit=1)[0].lower() for r in reqs}  # noqa: E731
    assert names(extras["docs"]) <= names(extras["test"]), "CI installs .[test] only and builds the docs"


def test_license_file_matches_pyproject():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert project["license"] == "MIT"
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License") and "Copyright (c) 2026 The twostage developers" in text


def test_relative_links_exist():
    text = README.read_text(encoding="utf-8")
    links = [t for t in re.findall(r"\]\(([^)\s]+)\)", text) if not re.match(r"[a-z]+:", t)]
    assert links, "the README links to the docs"
    for target in links:
        assert (ROOT / target.split("#")[0]).exists(), target
