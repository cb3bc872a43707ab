"""The benchmarks page, generated at build time from ``benchmarks/README.md`` (the one source).

Written to ``generated/benchmarks.md`` with the README's relative links (``latest/bench.json``)
pointing at the repository's files, which Sphinx then copies into the site as downloads.
"""
from __future__ import annotations

import re
from pathlib import Path

TARGET = Path("generated") / "benchmarks.md"


def _generate(app) -> None:
    readme = Path(app.srcdir).parent / "benchmarks" / "README.md"
    text = readme.read_text(encoding="utf-8")
    # relative links are relative to benchmarks/; the generated page lives in docs/generated/
    text = re.sub(r"\]\((?!https?:|mailto:|#|/)([^)\s]+)\)", lambda m: f"](../../benchmarks/{m.group(1)})", text)
    out = Path(app.srcdir) / TARGET
    out.parent.mkdir(parents=True, exist_ok=True)
    if not out.is_file() or out.read_text(encoding="utf-8") != text:
        out.write_text(text, encoding="utf-8")


def setup(app):
    app.connect("builder-inited", _generate)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
