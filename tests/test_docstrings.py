"""Every public name of ``twostage`` is documented the numpydoc way: a docstring, and a ``Parameters``
(or, for data classes, ``Attributes``) section when it takes arguments (cf. python-control's
docstrings_test)."""
from __future__ import annotations

import inspect

import pytest

import twostage as ts

PUBLIC = [n for n in ts.__all__ if inspect.isfunction(getattr(ts, n)) or inspect.isclass(getattr(ts, n))]


def _params(obj) -> list[str]:
    try:
        return [p for p in inspect.signature(obj).parameters if p != "self"]
    except (TypeError, ValueError):   # builtin exception classes
        return []


@pytest.mark.parametrize("name", PUBLIC)
def test_public_name_has_numpydoc(name):
    obj = getattr(ts, name)
    doc = inspect.getdoc(obj) or ""
    assert doc.strip(), f"{name}: no docstring"
    if inspect.isclass(obj):
        doc += "\n" + (inspect.getdoc(obj.__init__) or "")
    if _params(obj):
        assert "Parameters\n---" in doc or "Attributes\n---" in doc, f"{name}: no Parameters section"


@pytest.mark.parametrize("name", [n for n in PUBLIC if inspect.isfunction(getattr(ts, n))])
def test_public_function_says_what_it_returns(name):
    doc = inspect.getdoc(getattr(ts, name)) or ""
    sig = inspect.signature(getattr(ts, name))
    if sig.return_annotation in (None, "None"):
        return
    assert "Returns\n---" in doc or "Yields\n---" in doc, f"{name}: no Returns section"
