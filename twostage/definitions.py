"""The outcome definitions of a denied-area trial, in one place (issue 21).

:data:`DEFINITIONS` is the table: each outcome's name (the field of a trial record, of ``result.json`` and
of a campaign row), the label the summaries print, the rate it is summarised by, and its definition.
:func:`outcome_flags` is the one place where ``success`` and ``near_boundary`` are derived from the three
measured flags; the simulation uses it. ``docs/campaigns.md`` carries one table row per outcome
(:func:`markdown_rows`) and ``docs/concepts.md`` the glossary between ``<!-- definitions:glossary -->``
markers (:func:`glossary`), generated and tested against the table (``tests/test_docs_definitions.py``;
``python -m twostage.definitions`` rewrites the two pages).

>>> outcome_flags(switched_outside=True, proper_switch=False, target_reached=True)
{'switched_outside': True, 'proper_switch': False, 'target_reached': True, 'success': True, 'near_boundary': False}
"""
from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

__all__ = ["Definition", "DEFINITIONS", "outcome_flags", "markdown_rows", "glossary", "update_docs"]


@dataclass(frozen=True)
class Definition:
    """One outcome: ``label`` (the summaries' column or phrase), ``rate`` (the summary key), ``text`` (markdown)."""

    name: str
    label: str
    rate: str
    text: str


_ALL = (
    Definition("switched_outside", "switched outside", "outside_rate",
               "the switching position (the state at `switch_step`, where the inner stage starts) is outside the "
               "denied area: `|C x_s - c_1|_{S_1} >= d1` (`|x_s,p|_{D_p} >= d1` for the concentric shorthand)"),
    Definition("proper_switch", "proper", "proper_switch_rate",
               "switched outside and within `switch_margin` of the boundary: `d1 <= |C x_s - c_1|_{S_1} <= d1 + "
               "switch_margin` (the thesis's \"sufficiently close to the boundary\", Section 5.5; the margin is "
               "absolute when given, else 0.375 d1)"),
    Definition("target_reached", "target", "target_rate",
               "the terminal position is in the target: `|C x_N - c_2|_{S_2} <= d2`"),
    Definition("success", "success", "success_rate",
               "`switched_outside` and `target_reached` (false for an error row)"),
    Definition("near_boundary", "near+tgt", "near_boundary_rate",
               "`proper_switch` and `target_reached`: the thesis's success criterion (Section 5.5)"),
)

#: name -> :class:`Definition`, in the order the documentation lists them.
DEFINITIONS = MappingProxyType({d.name: d for d in _ALL})


def outcome_flags(*, switched_outside: bool, proper_switch: bool, target_reached: bool) -> dict[str, bool]:
    """The five outcome flags of a trial from the three measured ones (``success``, ``near_boundary`` derived)."""
    out, prop, tgt = bool(switched_outside), bool(proper_switch), bool(target_reached)
    return {"switched_outside": out, "proper_switch": prop, "target_reached": tgt,
            "success": out and tgt, "near_boundary": prop and tgt}


def markdown_rows() -> str:
    """The rows of a markdown ``| field | meaning |`` table, one per outcome."""
    cell = lambda t: t.replace("|", "\\|")  # noqa: E731 (a pipe inside a cell, also in code)
    return "\n".join(f"| `{d.name}` | {cell(d.text)}; summarised as `{d.rate}` (label `{d.label}`) |" for d in _ALL)


def glossary() -> str:
    """A MyST definition list of the outcomes."""
    return "\n\n".join(f"`{d.name}`\n: {d.text[0].upper() + d.text[1:]}." for d in _ALL)


_GLOSSARY = re.compile(r"(<!-- definitions:glossary[^>]*-->\n)(?:.*?\n)??(<!-- /definitions -->)", re.S)


def _render(text: str) -> str:
    """The glossary between its markers, and each outcome's table row (``| `name` | ... |``) in place."""
    text = _GLOSSARY.sub(lambda m: m.group(1) + "\n" + glossary() + "\n\n" + m.group(2), text)
    rows = dict(zip(DEFINITIONS, markdown_rows().split("\n")))
    for name, row in rows.items():
        text = re.sub(rf"^\| `{name}` \|.*$", lambda m: row, text, flags=re.M)
    return text


def update_docs(root: str | Path, *, check: bool = False) -> list[str]:
    """Rewrite the generated blocks of ``docs/campaigns.md`` and ``docs/concepts.md`` under ``root``.

    Returns the pages that differed (with ``check=True`` nothing is written).
    """
    changed = []
    for page in ("docs/campaigns.md", "docs/concepts.md"):
        path = Path(root) / page
        text = path.read_text(encoding="utf-8")
        new = _render(text)
        if new != text:
            changed.append(page)
            if not check:
                path.write_text(new, encoding="utf-8")
    return changed


if __name__ == "__main__":  # pragma: no cover - the documentation's generator
    print("\n".join(update_docs(sys.argv[1] if len(sys.argv) > 1 else ".")) or "up to date")
