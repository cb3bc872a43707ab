"""The configuration reference, generated from the schema at build time (so it cannot drift).

At ``builder-inited`` this writes one page per registered problem type
(``twostage.config.registry.PROBLEMS``) to ``config/generated/<problem>.md``: its description, the
key table (the directive below) and the embedded example of that type. The directive

.. code-block:: markdown

    ```{twostage-config} denied_area
    ```

renders the key reference of ``twostage schema denied_area`` as a table: key path, type and bounds,
default (``required`` when it must be given), meaning (``[form]`` marks the keys of one form of a
section; ``only when ...`` the keys that apply to some values of a sibling).
"""
from __future__ import annotations

from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import Directive, directives

GENERATED = Path("config") / "generated"


def _problems():
    from twostage.config.registry import PROBLEMS

    return PROBLEMS


def _table(header: list[str], rows: list[list[nodes.Node]], widths: list[int]) -> nodes.table:
    table = nodes.table(classes=["twostage-config-table", "colwidths-given"])
    group = nodes.tgroup(cols=len(header))
    table += group
    for w in widths:
        group += nodes.colspec(colwidth=w)
    head = nodes.thead()
    group += head
    row = nodes.row()
    for h in header:
        row += nodes.entry("", nodes.paragraph(text=h))
    head += row
    body = nodes.tbody()
    group += body
    for cells in rows:
        row = nodes.row()
        for cell in cells:
            row += nodes.entry("", cell)
        body += row
    return table


def _literal_par(text: str) -> nodes.paragraph:
    return nodes.paragraph("", "", nodes.literal(text=text))


class ConfigReference(Directive):
    """``twostage-config PROBLEM``: the key table of one problem type."""

    required_arguments = 1
    has_content = False
    option_spec = {"class": directives.class_option}

    def run(self):
        problems = _problems()
        name = self.arguments[0]
        if name not in problems:
            raise self.error(f"twostage-config: unknown problem type {name!r} (known: {', '.join(problems)})")
        schema = problems[name].schema
        notes = schema._notes()
        rows = []
        for path, spec in schema.paths():
            doc = notes.get(id(spec), "") + spec.doc
            if spec.when is not None:
                doc += f" ({spec.when.text()})"
            rows.append([_literal_par(path), nodes.paragraph(text=spec.type_text()),
                         nodes.paragraph(text=spec.default_text()), nodes.paragraph(text=doc)])
        return [_table(["key", "type and bounds", "default", "meaning"], rows, [25, 17, 13, 45])]


def _example_of(problem: str) -> tuple[str, str] | None:
    """(name, YAML text) of the first embedded example of a problem type."""
    from twostage.examples import example_path, list_examples

    import twostage as ts

    for name in list_examples():
        cfg = ts.example(name)
        if cfg.get("problem") == problem and "sweep" not in cfg:
            return name, Path(example_path(name)).read_text(encoding="utf-8")
    return None


def _page(name: str, kind) -> str:
    lines = [f"# `{name}`", "", f"{kind.description[:1].upper()}{kind.description[1:]}.", "",
             f"Generated at build time from the schema (`twostage schema {name}` prints the same table; "
             f"`twostage schema --json {name}` a JSON Schema for editors). Matrices are a list of rows, "
             "a number `s` (`s I`) or a flat list (a diagonal matrix). Every malformed file ends with one "
             "line on stderr naming the key and exit status 2 (`ConfigError` in the API).", "",
             f"```{{twostage-config}} {name}", "```", ""]
    example = _example_of(name)
    if example is not None:
        ex, text = example
        lines += ["## Example", "", f"The embedded example `{ex}` (`twostage examples {ex}` prints it, "
                  f"`twostage solve --example {ex}` solves it, `ts.example(\"{ex}\")` returns it as a dict):",
                  "", "```yaml", text.rstrip("\n"), "```", ""]
    return "\n".join(lines)


def _generate(app) -> None:
    out = Path(app.srcdir) / GENERATED
    out.mkdir(parents=True, exist_ok=True)
    wanted = {f"{name}.md": _page(name, kind) for name, kind in _problems().items()}
    for stale in out.glob("*.md"):
        if stale.name not in wanted:
            stale.unlink()
    for fname, text in wanted.items():
        path = out / fname
        if not path.is_file() or path.read_text(encoding="utf-8") != text:   # unchanged: no rebuild
            path.write_text(text, encoding="utf-8")


def setup(app):
    app.add_directive("twostage-config", ConfigReference)
    app.connect("builder-inited", _generate)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
