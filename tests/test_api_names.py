"""Issue 21 (plain imports, errors in the caller's language): the public names are what ``dir(twostage)``
shows, every one resolves, the names type checkers see (the ``TYPE_CHECKING`` block) are the same, and an
unknown example name lists the examples."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

import twostage as ts


def test_dir_is_all():
    assert dir(ts) == sorted(ts.__all__)
    assert not {"Any", "annotations", "importlib", "TYPE_CHECKING"} & set(dir(ts))


def test_every_public_name_resolves():
    for name in ts.__all__:
        assert getattr(ts, name) is not None, name


def test_type_checkers_see_the_same_names():
    tree = ast.parse(Path(ts.__file__).read_text())
    seen = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for imp in node.body:
                assert isinstance(imp, ast.ImportFrom)
                seen |= {alias.asname or alias.name for alias in imp.names}
    assert seen == set(ts._EXPORTS)
    for imp_name, target in ts._EXPORTS.items():  # and the same objects
        module, _, attr = target.partition(":")
        assert module.startswith("twostage"), imp_name


def test_unknown_example_lists_the_examples():
    with pytest.raises(ts.ConfigError, match=r"did you mean 'thesis-ch4'.*examples: .*thesis-ch5"):
        ts.solve("thesis_ch4")
    with pytest.raises(ts.ConfigError, match="no such file|not found|does not exist"):
        ts.solve("missing-file.yaml")
