"""The front door: every embedded example through ``import twostage as ts`` alone.

The references in tests/data/examples were written by the command line *before* the redesign
(``python scripts/example_results.py save``): ``result.json`` with the volatile keys removed and the
printed summary with its timing lines removed. ``result.to_dict()`` must equal that ``result.json``,
``result.summary()`` must be the printed summary, ``result.plot()`` must return Figures. The command
line itself is held to the same references in tests/test_examples_unchanged.py.
"""
from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pytest
from matplotlib.figure import Figure

import twostage as ts

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "tests" / "data" / "examples"
_spec = importlib.util.spec_from_file_location("example_results", ROOT / "scripts" / "example_results.py")
example_results = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(example_results)


def _reference(name: str) -> dict:
    return json.loads((REF / f"{name}.json").read_text())


def _normalised(data: dict) -> dict:
    """As the references store result.json: volatile keys removed, key order irrelevant."""
    return json.loads(json.dumps(example_results.strip(data), sort_keys=True))


def _summary_lines(text: str) -> list[str]:
    """The summary as the references store the CLI's stdout (timing lines dropped)."""
    return [" ".join(line.split()[:-1]) if "%" in line else line
            for line in text.splitlines() if not example_results._TIMING_LINE.search(line)]


def _cli_summary(ref: dict) -> list[str]:
    """The reference stdout without the header line, its blank line and the 'Wrote' lines."""
    lines = list(ref["stdout"])
    assert lines[0].startswith("twostage ") and lines[1] == ""
    lines = lines[2:]
    while lines and lines[-1] == "":
        lines.pop()
    return lines


@pytest.fixture(scope="module")
def results():
    """The three `solve` examples, each once (thesis-ch5: 3 trials; thesis-ch6: 2 flights), in this process
    (``workers=1``: the references were written with ``--workers 2``, which changes no trial; the worker
    count is not in the compared ``result.json`` and the summary says it, see :func:`_expected_summary`;
    the pool itself is held to the references in tests/test_examples_unchanged.py)."""
    return {
        "thesis-ch4": ts.solve("thesis-ch4"),
        "thesis-ch5": ts.solve("thesis-ch5", trials=3, workers=1),
        "thesis-ch6": ts.solve(ts.example("thesis-ch6"), trials=2, workers=1),
    }


def _expected_summary(name: str) -> list[str]:
    """The CLI's summary of the reference run (``--workers 2``) as it reads for ``workers=1``."""
    lines = _cli_summary(_reference(name))
    if name == "thesis-ch5":
        assert sum(", 2 worker(s)," in line for line in lines) == 1
        lines = [line.replace(", 2 worker(s),", ", 1 worker(s),") for line in lines]
    return lines


@pytest.mark.parametrize("name", ["thesis-ch4", "thesis-ch5", "thesis-ch6"])
def test_to_dict_is_the_cli_result_json(results, name):
    got = results[name].to_dict()
    ref = _reference(name)["files"]["result.json"]
    if name == "thesis-ch6":       # given as a mapping: the source label says so
        assert got["config_source"] == "mapping"
        got["config_source"] = ref["config_source"]
    assert _normalised(got) == ref


@pytest.mark.parametrize("name", ["thesis-ch4", "thesis-ch5", "thesis-ch6"])
def test_summary_is_what_the_cli_prints(results, name):
    got = _summary_lines(results[name].summary())
    while got and got[-1] == "":
        got.pop()
    assert got == _expected_summary(name)


@pytest.mark.parametrize("name", ["thesis-ch4", "thesis-ch5", "thesis-ch6"])
def test_plot_returns_figures_and_save_writes_them(results, name, tmp_path):
    res = results[name]
    figs = res.plot()
    assert figs and all(isinstance(f, Figure) for f in figs.values())
    assert all(k.endswith(".png") for k in figs)
    written = res.save(tmp_path)
    assert written[0] == tmp_path / "result.json"
    assert sorted(p.name for p in written[1:]) == sorted(figs)
    assert json.loads((tmp_path / "result.json").read_text()) == json.loads(json.dumps(res.to_dict()))


@pytest.mark.parametrize("name", ["thesis-ch4", "thesis-ch5", "thesis-ch6"])
def test_repr_is_short(results, name):
    text = repr(results[name])
    assert text.startswith("<") and "\n" not in text and len(text) < 300


def test_sweep_through_the_front_door(tmp_path):
    res = ts.sweep("sweep-ch5", tmp_path / "camp", max_trials=4, workers=2)
    ref = _reference("sweep-ch5")["files"]
    rows = [json.loads(line) for line in (tmp_path / "camp" / "trials.jsonl").read_text().splitlines() if line]
    rows = sorted((example_results.strip(r) for r in rows), key=lambda r: (r.get("cell"), r.get("replicate")))
    assert json.loads(json.dumps(rows, sort_keys=True)) == ref["trials.jsonl"]
    figs = res.plot()
    assert figs and all(isinstance(f, Figure) for f in figs.values())
    assert "success" in res.summary()


def test_defaults_are_shared():
    """The API's defaults are the command line's: one table."""
    import inspect

    sig = inspect.signature(ts.RobustMPCController)
    assert sig.parameters["switch_rule"].default == ts.defaults.DENIED_CONTROLLER["switch_rule"] == "planned"
    assert ts.defaults.TIME_COSTLY_SOLVER["tolerance"] == inspect.signature(ts.solve_time_costly).parameters[
        "tolerance"].default


def test_every_public_name_resolves():
    for name in ts.__all__:
        assert getattr(ts, name) is not None, name


def test_bad_arguments_are_one_line_config_errors():
    with pytest.raises(ts.ConfigError, match=r"^trials: only for Monte Carlo problem types"):
        ts.solve("thesis-ch4", trials=3)
    with pytest.raises(ts.ConfigError, match=r"^workers: must be at least 1"):
        ts.solve("thesis-ch5", workers=0)
    with pytest.raises(ts.ConfigError, match=r"^config: expected a file path, a mapping or an example name"):
        ts.solve(42)
    with pytest.raises(ts.ConfigError, match=r"no such file"):
        ts.solve("no-such-file.yaml")


def test_bat_through_the_front_door(tmp_path):
    res = ts.analyze_bat(example=True)
    ref = _reference("bat")
    got = res.to_dict()
    assert _normalised(got) == ref["files"]["result.json"]
    lines = [ln for ln in _summary_lines(res.summary())]
    assert all(ln in ref["stdout"] for ln in lines if ln)
    assert re.search(r"analysed, \d+ file\(s\) skipped", res.summary())
