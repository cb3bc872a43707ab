"""Fail the (-W) build when a public name of ``twostage`` is missing from ``api.rst``.

Every name of ``twostage.__all__`` (the lazy ``_EXPORTS`` plus the errors) must be an autosummary
entry of ``api.rst``, so a new export cannot go undocumented.
"""
from __future__ import annotations

import re
from pathlib import Path

from sphinx.util import logging

logger = logging.getLogger(__name__)


def _check(app) -> None:
    import twostage

    text = (Path(app.srcdir) / "api.rst").read_text(encoding="utf-8")
    listed = set(re.findall(r"^ {3}([A-Za-z_][\w.]*)\s*$", text, flags=re.M))
    missing = [n for n in twostage.__all__ if n != "__version__" and n not in listed]
    if missing:
        logger.warning("api.rst: public names of twostage not in the API reference: %s", ", ".join(missing))


def setup(app):
    app.connect("builder-inited", _check)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
