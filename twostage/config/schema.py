"""The declarative configuration schema: one table per problem type, one walker.

A schema is a tree of specs (the leaves in :mod:`twostage.config.specs`, re-exported here): a
:class:`Section` maps keys to specs, a :class:`Forms` section is written in one of several forms
(``dynamics``: a preset or ``A`` and ``B``). Every spec carries its one-line ``doc``, its ``default`` and its
bounds; a key may be ``required`` and may be allowed only ``when`` a sibling has some value.

:func:`walk` checks a configuration in two phases: first the *structure* (every section's keys,
recursively: unknown keys with a "did you mean", missing required keys, exactly-one-of groups), so that a
missing key is reported at once even next to a 2000 x 2000 matrix; then the *values*, key by key in the
declared order, each with its bounds and ``check``. A section's ``build`` hook turns its values into an
object (``dynamics`` -> an ``LTISystem``) and may record sizes in the context (``n``, ``m``, ``p``) that later
shapes refer to (``Matrix(shape=("n", "n"))``). Every error is a :class:`twostage.ConfigError` whose one-line
message starts with the key path; rules between sections stay as code in the builders.

:meth:`Schema.lookup` gives the spec of a key path (``areas.d1``), :meth:`Schema.json_schema` a JSON
Schema (draft 2020-12) and :meth:`Schema.reference` the key reference that ``twostage schema`` prints.
"""
from __future__ import annotations

import difflib
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

from twostage.config.specs import (MISSING, Choice, Const, Either, Flag, Indices, Integer, Matrix, Number, Opaque, Spec,
                                   Vector, When)
from twostage.errors import ConfigError
from twostage.values import _join, check_keys, did_you_mean, is_mapping, kind_of, section

__all__ = ["MISSING", "Spec", "Number", "Integer", "Vector", "Matrix", "Choice", "Const", "Flag", "Indices",
           "Section", "Forms", "Either", "Opaque", "When", "Schema", "walk", "reprefix", "check_problem",
           "JSON_SCHEMA_DRAFT"]

JSON_SCHEMA_DRAFT = "https://json-schema.org/draft/2020-12/schema"


class Section(Spec):
    """A mapping of keys (``keys``: name -> spec, in the order of the "allowed" lists and of parsing).

    ``fill_defaults``: absent keys with a default get it in the walked values; ``build(values, key, ctx)``:
    the section's object from its walked values (it may record sizes in ``ctx``); ``order``: parse the keys
    in this order (a shape that depends on a later key, ``A`` on ``B``); ``exactly_one``: groups of keys of
    which exactly one must be given (``[("box",), ("G", "g"), ("vertices",)]``, ``exactly_one_message``),
    every key of the chosen group then required (``group_hint`` says so).
    """

    kind = "section"

    def __init__(self, doc: str = "", keys: Mapping[str, Spec] | None = None, *, fill_defaults: bool = True,
                 build: Callable[[dict, str, dict], Any] | None = None, order: Sequence[str] | None = None,
                 exactly_one: Sequence[tuple] | None = None, exactly_one_message: str = "",
                 group_hint: str = "", **kw):
        super().__init__(doc, **kw)
        self.keys = dict(keys or {})
        self.fill_defaults, self.build, self.order = fill_defaults, build, order
        self.exactly_one, self.exactly_one_message = tuple(exactly_one or ()), exactly_one_message
        self.group_hint = group_hint

    # -- structure
    def allowed(self) -> list[str]:
        keys = [(k, s) for k, s in self.keys.items() if s.listed]
        return [k for k, s in keys if s.required] + [k for k, s in keys if not s.required]

    def check_structure(self, value: Any, key: str, ctx: dict) -> None:
        section(value, key)
        allowed = self.allowed()
        required = [k for k in allowed if self.keys[k].required]
        check_keys(value, key, required, [k for k in allowed if k not in required],
                   hint={k: self.keys[k].missing for k in required})
        if self.exactly_one:
            self._check_groups(value, key)
        for k, v in value.items():
            self.keys[k].check_structure(v, _join(key, k), ctx)

    def _check_groups(self, value: Mapping, key: str) -> None:
        given = [g for g in self.exactly_one if any(k in value for k in g)]
        if len(given) != 1:
            what = "none" if not given else ", ".join(sorted(", ".join(g) for g in given))
            raise ConfigError(f"{key}: " + self.exactly_one_message.format(got=what))
        for k in given[0]:
            if k not in value:
                hint = f" ({self.group_hint})" if self.group_hint else ""
                raise ConfigError(f"{_join(key, k)}: missing required key{hint}")

    # -- values
    def _parse(self, value: Any, key: str, ctx: dict) -> Any:
        values: dict = {}
        outer = ctx.get("siblings", MISSING)
        ctx["siblings"] = values      # what the keys parsed so far are (for When and size rules)
        try:
            self._parse_keys(value, key, ctx, values)
        finally:
            if outer is MISSING:
                ctx.pop("siblings", None)
            else:
                ctx["siblings"] = outer
        if self.order:  # the declared order again
            values = {k: values[k] for k in self.keys if k in values}
        return values if self.build is None else self.build(values, key, ctx)

    def _parse_keys(self, value: Mapping, key: str, ctx: dict, values: dict) -> None:
        for k in (self.order or self.keys):
            spec = self.keys[k]
            path = _join(key, k)
            if spec.when is not None and not spec.when.holds(values):
                if k in value:
                    raise ConfigError(f"{path}: " + spec.when.message.format(value=values.get(spec.when.sibling)))
                continue
            if k in value:
                values[k] = spec.parse(value[k], path, ctx)
            elif self.fill_defaults and spec.default is not MISSING:
                values[k] = spec.default
            elif self.fill_defaults and isinstance(spec, Section):   # an optional section left out: its defaults
                values[k] = spec.parse({}, path, ctx)
            elif spec.absent is not None:
                out = spec.absent(path, ctx)
                if out is not MISSING:
                    values[k] = out

    matches = staticmethod(is_mapping)

    def children(self) -> Iterator[tuple[str, Spec]]:
        yield from self.keys.items()

    def _json(self) -> dict:
        out: dict = {"type": "object", "properties": {k: s.json() for k, s in self.keys.items()},
                     "additionalProperties": False}
        required = [k for k, s in self.keys.items() if s.required]
        if required:
            out["required"] = required
        rules = []
        for k, s in self.keys.items():
            if s.when is not None:
                rules.append({"if": {"not": {"required": [s.when.sibling],
                                             "properties": {s.when.sibling: {"enum": list(s.when.values)}}}},
                              "then": {"not": {"required": [k]}}})
        if self.exactly_one:
            out["oneOf"] = [{"required": list(g)} for g in self.exactly_one]
        if rules:
            out["allOf"] = rules
        return out


class Forms(Spec):
    """A section written in one of several forms (``dynamics``: ``preset`` or ``A`` and ``B``).

    ``select(keys) -> form name`` picks the form from the keys given (besides the ``common`` ones,
    which every form's section lists first); no such key at all is the error ``empty``. A required
    common key that is missing is reported first (with its ``missing`` hint). With ``mixed`` (formatted
    with ``{got}``, the keys given), keys of more than one form are that error (else the chosen form
    reports the others as unknown keys).
    """

    kind = "section"

    def __init__(self, doc: str = "", *, forms: Mapping[str, Section], select: Callable[[set], str],
                 empty: str, common: Sequence[str] = (), mixed: str = "", **kw):
        super().__init__(doc, **kw)
        self.forms, self.select, self.empty, self.common = dict(forms), select, empty, tuple(common)
        self.mixed = mixed

    def _form(self, value: Any, key: str) -> Section:
        section(value, key)
        first = next(iter(self.forms.values()))
        for k in self.common:
            spec = first.keys[k]
            if spec.required and k not in value:
                hint = f" ({spec.missing})" if spec.missing else ""
                raise ConfigError(f"{_join(key, k)}: missing required key{hint}")
        rest = {k for k in value if k not in self.common}
        if not rest:
            raise ConfigError(f"{key}: {self.empty}")
        if self.mixed:
            used = [name for name, form in self.forms.items() if rest & (set(form.keys) - set(self.common))]
            if len(used) > 1:
                got = ", ".join(str(k) for k in value if k not in self.common)
                raise ConfigError(f"{key}: " + self.mixed.format(got=got))
        return self.forms[self.select(rest)]

    def check_structure(self, value: Any, key: str, ctx: dict) -> None:
        self._form(value, key).check_structure(value, key, ctx)

    def _parse(self, value: Any, key: str, ctx: dict) -> Any:
        return self._form(value, key).parse(value, key, ctx)

    matches = staticmethod(is_mapping)

    def type_text(self) -> str:
        return "section: " + " | ".join(self.forms)

    def children(self) -> Iterator[tuple[str, Spec]]:
        merged: dict = {}
        for form in self.forms.values():
            for k, s in form.keys.items():
                merged.setdefault(k, s)
        yield from merged.items()

    def _json(self) -> dict:
        return {"type": "object", "oneOf": [{"title": name, **form.json()} for name, form in self.forms.items()]}


# ============================================================================ the schema of a problem type
class Schema:
    """The schema of one problem type: its top-level :class:`Section` plus a name and a description."""

    def __init__(self, name: str, description: str, root: Section):
        self.name, self.description, self.root = name, description, root

    def walk(self, cfg: Mapping, ctx: dict | None = None) -> Any:
        """The walked values of ``cfg`` (:func:`walk`)."""
        return walk(self.root, cfg, ctx)

    def lookup(self, path: str) -> Spec:
        """The spec of a dotted key path (``"areas.d1"``); a KeyError (the keys at the level where it went
        wrong, with a "did you mean") for a path that is not a key of this problem type."""
        spec: Spec = self.root
        done = []
        for part in path.split("."):
            kids = dict(spec.children())
            if part not in kids:
                where = ".".join(done) or "the top level"
                close = difflib.get_close_matches(part, list(kids), n=1)
                hint = f"; did you mean {'.'.join(done + [close[0]])!r}?" if close else ""
                known = ", ".join(kids) if kids else "none (not a section)"
                raise KeyError(f"{path}: not a key of {self.name} (keys of {where}: {known}){hint}")
            spec = kids[part]
            done.append(part)
        return spec

    def paths(self) -> list[tuple[str, Spec]]:
        """Every key path with its spec, depth first in the declared order."""
        def visit(spec: Spec, prefix: str) -> Iterator[tuple[str, Spec]]:
            for k, s in spec.children():
                yield _join(prefix, k), s
                yield from visit(s, _join(prefix, k))

        return list(visit(self.root, ""))

    def _notes(self) -> dict[int, str]:
        """id(spec) -> ``"[form]"`` for the keys of one form of a :class:`Forms` section only."""
        notes: dict[int, str] = {}
        for _, spec in self.paths():
            if isinstance(spec, Forms):
                owners: dict[int, list[str]] = {}
                for name, form in spec.forms.items():
                    for s in form.keys.values():
                        owners.setdefault(id(s), []).append(name)
                for sid, names in owners.items():
                    if len(names) < len(spec.forms):
                        notes[sid] = f"[{' | '.join(names)}] "
        return notes

    def json_schema(self) -> dict:
        """A JSON Schema (draft 2020-12) of this configuration (for editors and validators); shapes that depend
        on the problem (``n x n``) and rules between sections are checked by the builders only."""
        body = self.root.json()
        body.pop("description", None)
        return {"$schema": JSON_SCHEMA_DRAFT, "$id": f"https://twostage.invalid/schema/{self.name}.json",
                "title": f"twostage {self.name} configuration", "description": self.description, **body}

    def reference(self) -> str:
        """The key reference: one line per key path (path, type and bounds, default, doc)."""
        notes = self._notes()
        rows = [(path, s.type_text(), s.default_text(),
                 notes.get(id(s), "") + s.doc + (f" ({s.when.text()})" if s.when is not None else ""))
                for path, s in self.paths()]
        w0 = max(len(r[0]) for r in rows)
        w1 = min(max(len(r[1]) for r in rows), 48)
        w2 = min(max(len(r[2]) for r in rows), 14)
        lines = [f"{self.name}: {self.description}", "",
                 f"  {'key':<{w0}}  {'type':<{w1}}  {'default':<{w2}}  description"]
        for path, typ, default, doc in rows:
            lines.append(f"  {path:<{w0}}  {typ:<{w1}}  {default:<{w2}}  {doc}".rstrip())
        return "\n".join(lines) + "\n"


def walk(root: Spec, cfg: Any, ctx: dict | None = None) -> Any:
    """Check a configuration (a mapping) against ``root`` (usually a problem type's top-level
    :class:`Section`): first the keys of every section, then the values. ``ctx``: sizes and objects known
    beforehand (the ``build`` hooks add theirs). Returns the checked values (sections as dicts or the objects
    their ``build`` hooks made, defaults filled in); raises :class:`ConfigError`, one line starting with the
    key path.
    """
    ctx = {} if ctx is None else ctx
    root.check_structure(cfg, "", ctx)
    return root.parse(cfg, "", ctx)


def reprefix(err: ConfigError, paths: Mapping[str, str]) -> ConfigError:
    """An error of the API named by an argument (``err.path``: ``("A",)``, ``("area", "shape")``) re-keyed to the
    configuration's key path (``paths``: argument -> key path, ``"dynamics.A: ..."``)."""
    msg = str(err)
    name = ".".join(map(str, err.path))            # an argument group ("A, B") is one element of the path
    if name not in paths:
        return ConfigError(msg, expected=err.expected)
    rest = msg[len(name):] if msg.startswith(name) else f": {msg}"
    return ConfigError(paths[name] + rest, expected=err.expected)


def check_problem(cfg: Mapping, known: Iterable[str]) -> str:
    """The ``problem`` key of ``cfg``, checked against the ``known`` problem types."""
    known = list(known)
    if "problem" not in cfg:
        raise ConfigError(f"problem: missing required key (one of: {', '.join(known)})")
    name = cfg["problem"]
    if not isinstance(name, str):
        raise ConfigError(f"problem: must be a problem name (one of: {', '.join(known)}), got {kind_of(name)}")
    if name not in known:
        raise ConfigError(f"problem: unknown problem type {name!r} (known: {', '.join(known)})"
                          + did_you_mean(name, known))
    return name
