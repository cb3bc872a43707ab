"""The declarative configuration schema: one table per problem type, one walker.

A schema is a tree of specs. A :class:`Section` is a mapping of keys, each key a spec: :class:`Number`,
:class:`Integer`, :class:`Vector`, :class:`Matrix`, :class:`Choice`, :class:`Const`, :class:`Flag`, a
nested :class:`Section`, :class:`Forms` (a section written in one of several forms, e.g. ``dynamics``:
a preset or ``A`` and ``B``), :class:`Either` (a value of one of several kinds, e.g. ``"auto"`` or an
integer) or :class:`Opaque` (a mapping owned by someone else, e.g. the ``sweep`` section). Every spec
carries its one-line ``doc``, its ``default`` and its bounds; a key may be ``required`` and may be
allowed only ``when`` a sibling has some value.

:func:`walk` turns a configuration mapping into checked values in two phases:

1. the *structure*: every section's keys, recursively (unknown keys with a "did you mean", missing
   required keys, exactly-one-of groups), before any value is parsed, so that a missing key is
   reported at once even next to a 2000 x 2000 matrix;
2. the *values*, key by key in the declared order, each with its bounds and its ``check``; a section's
   ``build`` hook turns its values into an object (``dynamics`` -> an ``LTISystem``) and may record
   sizes in the context (``n``, ``m``, ``p``) that later shapes refer to (``Matrix(shape=("n", "n"))``).

Every error is a :class:`twostage.ConfigError` whose one-line message starts with the key path
(``weights.R: must be ...``). Rules that relate keys of different sections, or the built problem, stay
as code in the builders after the walk.

:meth:`Schema.lookup` gives the spec of a key path (``areas.d1``), :meth:`Schema.json_schema` a JSON
Schema (draft 2020-12) and :meth:`Schema.reference` the key reference that ``twostage schema`` prints.
"""
from __future__ import annotations

import difflib
import math
import re
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

from twostage.errors import ConfigError
from twostage.values import (as_list, check_keys, choice, flag, is_number, kind_of, parse_int, parse_matrix,
                             parse_number, parse_vector)

__all__ = ["MISSING", "Spec", "Number", "Integer", "Vector", "Matrix", "Choice", "Const", "Flag", "Section",
           "Forms", "Either", "Opaque", "When", "Schema", "walk", "reprefix", "check_problem", "JSON_SCHEMA_DRAFT"]

JSON_SCHEMA_DRAFT = "https://json-schema.org/draft/2020-12/schema"


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"

    def __bool__(self) -> bool:
        return False


#: The default of a key that has none.
MISSING: Any = _Missing()


def _join(prefix: str, key: Any) -> str:
    return f"{prefix}.{key}" if prefix else str(key)


def _fmt(x: Any) -> str:
    """A default or bound as the reference shows it."""
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, float):
        return f"{x:g}"
    if isinstance(x, tuple):
        return "[" + ", ".join(_fmt(v) for v in x) + "]"
    return str(x)


class When:
    """A key allowed only when a sibling key's (parsed) value is one of ``values``.

    Outside the condition the key must be absent (``message``, formatted with ``{value}``, the
    sibling's value) and gets no default.
    """

    def __init__(self, sibling: str, values: Iterable[Any], message: str):
        self.sibling, self.values, self.message = sibling, tuple(values), message

    def holds(self, siblings: Mapping) -> bool:
        return siblings.get(self.sibling) in self.values

    def text(self) -> str:
        return f"only when {self.sibling} is {' or '.join(_fmt(v) for v in self.values)}"


# ============================================================================ specs
class Spec:
    """Base of the key specs.

    Parameters
    ----------
    doc : str
        One line: what the key means (thesis references welcome).
    default : object, optional
        The value used when the key is absent (:data:`MISSING`: none).
    required : bool
        The key must be given.
    when : When, optional
        The key is allowed only under this condition on a sibling.
    check : callable, optional
        ``check(value, key, ctx)`` after parsing: raises :class:`ConfigError` for values the type and
        bounds cannot express.
    missing : str, optional
        A hint appended to the "missing required key" message.
    field : str, optional
        The name the builder gives the value (a keyword argument), when it differs from the key.
    listed : bool
        False: a key the builder handles before the walk (``sweep``: refused by ``twostage solve``), left
        out of the "allowed" lists of the error messages (still in the reference and the JSON Schema).
    """

    #: the type's name in the reference
    kind = "value"

    def __init__(self, doc: str = "", *, default: Any = MISSING, required: bool = False, when: When | None = None,
                 check: Callable[[Any, str, dict], None] | None = None, missing: str = "", field: str | None = None,
                 listed: bool = True):
        self.doc, self.default, self.required, self.when = doc, default, required, when
        self.check, self.missing, self.field, self.listed = check, missing, field, listed

    # -- walking
    def parse(self, value: Any, key: str, ctx: dict) -> Any:
        out = self._parse(value, key, ctx)
        if self.check is not None:
            self.check(out, key, ctx)
        return out

    def _parse(self, value: Any, key: str, ctx: dict) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def check_structure(self, value: Any, key: str, ctx: dict) -> None:
        """Phase 1 of :func:`walk`: the keys of the sections inside ``value`` (nothing for plain values)."""

    def matches(self, value: Any) -> bool:
        """Whether ``value`` is of this spec's kind (used by :class:`Either` to pick an alternative)."""
        return True

    def validate(self, value: Any, key: str) -> Any:
        """Check a value on its own (no context: shapes that depend on the problem are not checked).

        Returns
        -------
        object
            The parsed value.
        """
        return self.parse(value, key, {})

    # -- describing
    def type_text(self) -> str:
        """The type, bounds and shape as the reference shows them (``number > 0``)."""
        return self.kind

    def default_text(self) -> str:
        if self.required:
            return "required"
        if self.default is MISSING:
            return "-"
        return _fmt(self.default)

    def json(self) -> dict:
        """This spec as a JSON Schema (draft 2020-12) fragment."""
        out = self._json()
        if self.doc:
            out["description"] = self.doc
        if self.default is not MISSING and _json_default(self.default) is not None:
            out["default"] = _json_default(self.default)
        return out

    def _json(self) -> dict:
        return {}

    def children(self) -> Iterator[tuple[str, "Spec"]]:
        """``(relative key path, spec)`` of the keys inside (sections only)."""
        return iter(())


def _json_default(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_json_default(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (str, int, float, bool, list)) or value is None:
        return value
    return None


def _bound_checks(x: float, key: str, gt, ge, lt, le, messages: Mapping[str, str]) -> None:
    for name, bound, bad, default_msg in (
            ("gt", gt, lambda b: not x > b, "must be positive, got {x:g}" if gt == 0 else
             "must be greater than {bound:g}, got {x:g}"),
            ("ge", ge, lambda b: x < b, "must be non-negative, got {x:g}" if ge == 0 else
             "must be at least {bound:g}, got {x:g}"),
            ("lt", lt, lambda b: not x < b, "must be less than {bound:g}, got {x:g}"),
            ("le", le, lambda b: x > b, "must be at most {bound:g}, got {x:g}")):
        if bound is not None and bad(bound):
            raise ConfigError(f"{key}: " + messages.get(name, default_msg).format(x=x, bound=bound))


def _bounds_text(gt, ge, lt, le) -> str:
    """``> 0``, ``>= 1``, ``in [0, 0.5)`` (the tighter of two lower bounds)."""
    lo = hi = None
    if ge is not None and (gt is None or ge > gt):
        lo = ("[", ">=", ge)
    elif gt is not None:
        lo = ("(", ">", gt)
    if le is not None and (lt is None or le < lt):
        hi = ("]", "<=", le)
    elif lt is not None:
        hi = (")", "<", lt)
    if lo and hi:
        return f"in {lo[0]}{_fmt(lo[2])}, {_fmt(hi[2])}{hi[0]}"
    if lo or hi:
        b = lo or hi
        return f"{b[1]} {_fmt(b[2])}"
    return ""


def _bounds_json(gt, ge, lt, le) -> dict:
    out = {}
    if gt is not None:
        out["exclusiveMinimum"] = gt
    if ge is not None:
        out["minimum"] = ge
    if lt is not None:
        out["exclusiveMaximum"] = lt
    if le is not None:
        out["maximum"] = le
    return out


class Number(Spec):
    """A finite real number with optional bounds ``gt/ge/lt/le``.

    ``messages`` overrides the wording of a bound (``{"ge": "at least 10 s of data, got {x:g}"}``);
    ``enforce=False`` documents bounds that the problem object checks itself (with its own wording).
    """

    kind = "number"

    def __init__(self, doc: str = "", *, gt: float | None = None, ge: float | None = None, lt: float | None = None,
                 le: float | None = None, messages: Mapping[str, str] | None = None, enforce: bool = True, **kw):
        super().__init__(doc, **kw)
        self.gt, self.ge, self.lt, self.le = gt, ge, lt, le
        self.messages, self.enforce = dict(messages or {}), enforce

    def _parse(self, value: Any, key: str, ctx: dict) -> float:
        x = parse_number(value, key)
        if self.enforce:
            _bound_checks(x, key, self.gt, self.ge, self.lt, self.le, self.messages)
        return x

    def matches(self, value: Any) -> bool:
        return is_number(value)

    def type_text(self) -> str:
        b = _bounds_text(self.gt, self.ge, self.lt, self.le)
        return f"number {b}" if b else "number"

    def _json(self) -> dict:
        return {"type": "number", **_bounds_json(self.gt, self.ge, self.lt, self.le)}


class Integer(Spec):
    """An integer (an integral float such as ``200.0`` is accepted) with optional bounds ``ge/le``."""

    kind = "integer"

    def __init__(self, doc: str = "", *, ge: int | None = None, le: int | None = None,
                 messages: Mapping[str, str] | None = None, **kw):
        super().__init__(doc, **kw)
        self.ge, self.le, self.messages = ge, le, dict(messages or {})

    def _parse(self, value: Any, key: str, ctx: dict) -> int:
        if not self.messages:
            return parse_int(value, key, minimum=self.ge, maximum=self.le)
        x = parse_int(value, key, minimum=None if "ge" in self.messages else self.ge,
                      maximum=None if "le" in self.messages else self.le)
        if self.ge is not None and x < self.ge:
            raise ConfigError(f"{key}: " + self.messages["ge"].format(x=x, bound=self.ge))
        if self.le is not None and x > self.le:
            raise ConfigError(f"{key}: " + self.messages["le"].format(x=x, bound=self.le))
        return x

    def matches(self, value: Any) -> bool:
        return is_number(value)

    def type_text(self) -> str:
        b = _bounds_text(None, self.ge, None, self.le)
        return f"integer {b}" if b else "integer"

    def _json(self) -> dict:
        return {"type": "integer", **_bounds_json(None, self.ge, None, self.le)}


def _size(rule: Any, ctx: dict) -> int | None:
    """A size rule: an int, a context name (``"n"``), a callable of the context, or None (any)."""
    if rule is None or isinstance(rule, int):
        return rule
    if callable(rule):
        return rule(ctx)
    return ctx.get(rule)


def _size_text(rule: Any) -> str:
    if rule is None:
        return "any"
    if isinstance(rule, (int, str)):
        return str(rule)
    return getattr(rule, "text", "?")   # a callable rule says what it is (``_b_rows.text = "n"``)


def _what(what: str, ctx: dict, **sizes: Any) -> str:
    try:
        return what.format(**ctx, **sizes)
    except (KeyError, IndexError, ValueError):
        return ""


_NUMBERS = {"type": "array", "items": {"type": "number"}, "minItems": 1}


class Vector(Spec):
    """A non-empty flat list of finite numbers; ``size`` (an int, a context name such as ``"n"``, a callable
    of the context) fixes its length, ``what`` (formatted with the context) explains it in errors."""

    kind = "vector"

    def __init__(self, doc: str = "", *, size: Any = None, what: str = "", **kw):
        super().__init__(doc, **kw)
        self.size, self.what = size, what

    def _parse(self, value: Any, key: str, ctx: dict):
        size = _size(self.size, ctx)
        return parse_vector(value, key, size, what=_what(self.what, ctx, size=size))

    def matches(self, value: Any) -> bool:
        return isinstance(as_list(value), (list, tuple))

    def type_text(self) -> str:
        if self.size is None:
            return "vector"
        if isinstance(self.size, (int, str)):
            return f"vector of {self.size} numbers"
        return f"vector ({_size_text(self.size)})"

    def _json(self) -> dict:
        out = dict(_NUMBERS)
        if isinstance(self.size, int):
            out.update(minItems=self.size, maxItems=self.size)
        return out


class Matrix(Spec):
    """A matrix: a list of rows, a number ``s`` (``s I``) or a flat list (a diagonal matrix).

    ``shape`` is ``(rows, cols)``, each an int, a context name or None (any); ``what`` explains it in
    errors. ``rows_only`` accepts only a list of rows (``rows_message`` says why otherwise).
    """

    kind = "matrix"

    def __init__(self, doc: str = "", *, shape: tuple | None = None, what: str = "", rows_only: bool = False,
                 rows_message: str = "must be a list of rows", **kw):
        super().__init__(doc, **kw)
        self.shape, self.what, self.rows_only, self.rows_message = shape, what, rows_only, rows_message

    def _parse(self, value: Any, key: str, ctx: dict):
        if self.rows_only:
            raw = as_list(value)
            if is_number(raw) or (isinstance(raw, (list, tuple)) and raw and all(is_number(x) for x in raw)):
                raise ConfigError(f"{key}: {self.rows_message}")
        shape, rows, cols = None, None, None
        if self.shape is not None:
            rows, cols = (_size(s, ctx) for s in self.shape)
            shape = None if rows is None or cols is None else (rows, cols)
        return parse_matrix(value, key, shape, what=_what(self.what, ctx, rows=rows, cols=cols))

    def matches(self, value: Any) -> bool:
        v = as_list(value)
        return is_number(v) or isinstance(v, (list, tuple))

    def _square(self) -> bool:
        return self.shape is not None and self.shape[0] == self.shape[1]

    def type_text(self) -> str:
        if self.shape is None:
            return "matrix (rows)" if self.rows_only else "matrix"
        shape = f"{_size_text(self.shape[0])} x {_size_text(self.shape[1])}"
        return f"matrix {shape}" + (" (rows)" if self.rows_only or not self._square() else "")

    def _json(self) -> dict:
        rows = {"type": "array", "items": dict(_NUMBERS), "minItems": 1}
        if self.rows_only or (self.shape is not None and not self._square()):
            return rows
        forms = [rows, dict(_NUMBERS)]
        if self._square():
            forms.append({"type": "number"})
        return {"anyOf": forms}


class Choice(Spec):
    """One of a few names. ``upper`` compares case-insensitively and returns the upper-case name;
    ``message`` (formatted with ``{shown}``, ``{kind}``, ``{known}``) replaces the default wording
    ``must be one of ..., got ...; did you mean ...``."""

    kind = "choice"

    def __init__(self, doc: str = "", *, choices: Sequence[str], upper: bool = False, message: str | None = None,
                 **kw):
        super().__init__(doc, **kw)
        self.choices, self.upper, self.message = tuple(choices), upper, message

    def _parse(self, value: Any, key: str, ctx: dict) -> str:
        ok = isinstance(value, str) and (value.upper() if self.upper else value) in self.choices
        if ok:
            return value.upper() if self.upper else value
        if self.message is None:
            return choice(value, key, self.choices)
        shown = value if isinstance(value, str) else kind_of(value)
        raise ConfigError(f"{key}: " + self.message.format(shown=shown, kind=kind_of(value),
                                                           known=", ".join(self.choices)))

    def matches(self, value: Any) -> bool:
        return isinstance(value, str)

    def type_text(self) -> str:
        return "choice: " + " | ".join(self.choices) + (" (any case)" if self.upper else "")

    def _json(self) -> dict:
        if not self.upper:
            return {"enum": list(self.choices)}
        alts = "|".join("".join(f"[{c.upper()}{c.lower()}]" if c.isalpha() else re.escape(c) for c in name)
                        for name in self.choices)
        return {"type": "string", "pattern": f"^(?:{alts})$"}


class Const(Spec):
    """Exactly this value (the ``problem`` key; ``"auto"`` in :class:`Either`)."""

    kind = "constant"

    def __init__(self, value: Any, doc: str = "", **kw):
        super().__init__(doc, **kw)
        self.value = value

    def _parse(self, value: Any, key: str, ctx: dict) -> Any:
        if value != self.value or type(value) is not type(self.value):
            raise ConfigError(f"{key}: must be {_fmt(self.value)}, got {kind_of(value)}")
        return value

    def matches(self, value: Any) -> bool:
        return type(value) is type(self.value) and value == self.value

    def type_text(self) -> str:
        return repr(self.value) if isinstance(self.value, str) else _fmt(self.value)

    def _json(self) -> dict:
        return {"const": self.value}


class Flag(Spec):
    """``true`` or ``false``."""

    kind = "flag"

    def _parse(self, value: Any, key: str, ctx: dict) -> bool:
        return flag(value, key)

    def matches(self, value: Any) -> bool:
        return isinstance(value, bool)

    def type_text(self) -> str:
        return "flag (true | false)"

    def _json(self) -> dict:
        return {"type": "boolean"}


class Opaque(Spec):
    """A mapping this schema does not describe (e.g. ``sweep``, checked by the campaign layer)."""

    kind = "mapping"

    def _parse(self, value: Any, key: str, ctx: dict) -> Any:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: must be a mapping of keys, got {kind_of(value)}")
        return value

    def matches(self, value: Any) -> bool:
        return isinstance(value, Mapping)

    def type_text(self) -> str:
        return "mapping (see its documentation)"

    def _json(self) -> dict:
        return {"type": "object"}


class Either(Spec):
    """A value of one of several kinds, e.g. ``"auto"`` or an integer.

    The first alternative that :meth:`~Spec.matches` the value parses it. When none does, the
    alternative ``fallback`` (an index) parses it (and reports its own type error), or, without one,
    ``mismatch`` (formatted with ``{kind}``) is the error.
    """

    kind = "one of"

    def __init__(self, doc: str = "", *, alternatives: Sequence[Spec], fallback: int | None = None,
                 mismatch: str = "has the wrong type, got {kind}", **kw):
        super().__init__(doc, **kw)
        self.alternatives, self.fallback, self.mismatch = tuple(alternatives), fallback, mismatch

    def _pick(self, value: Any, key: str) -> Spec:
        for alt in self.alternatives:
            if alt.matches(value):
                return alt
        if self.fallback is not None:
            return self.alternatives[self.fallback]
        raise ConfigError(f"{key}: " + self.mismatch.format(kind=kind_of(value)))

    def _parse(self, value: Any, key: str, ctx: dict) -> Any:
        return self._pick(value, key).parse(value, key, ctx)

    def check_structure(self, value: Any, key: str, ctx: dict) -> None:
        for alt in self.alternatives:
            if alt.matches(value):
                alt.check_structure(value, key, ctx)
                return

    def matches(self, value: Any) -> bool:
        return any(alt.matches(value) for alt in self.alternatives)

    def type_text(self) -> str:
        return " or ".join(alt.type_text() for alt in self.alternatives)

    def _json(self) -> dict:
        return {"anyOf": [alt.json() for alt in self.alternatives]}

    def children(self) -> Iterator[tuple[str, Spec]]:
        for alt in self.alternatives:
            yield from alt.children()


class Section(Spec):
    """A mapping of keys (``keys``: name -> spec, in the order of the "allowed" lists and of parsing).

    Parameters
    ----------
    keys : dict
        The keys and their specs.
    fill_defaults : bool
        Absent keys with a default get it in the walked values (else only the keys given appear).
    build : callable, optional
        ``build(values, key, ctx) -> object``: the section's object from its walked values (it may record
        sizes in ``ctx``).
    order : sequence of str, optional
        Parse the keys in this order (when a shape depends on a later key, e.g. ``A`` on ``B``).
    exactly_one : sequence of tuples, optional
        Groups of keys of which exactly one must be given (``[("box",), ("G", "g"), ("vertices",)]``);
        every key of the chosen group is then required (``group_hint`` says so).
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
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: must be a mapping of keys, got {kind_of(value)}")
        check_keys(value, key, [], self.allowed())  # unknown keys (listing the allowed ones)
        missing = [k for k, s in self.keys.items() if s.required and k not in value]
        if missing:
            hint = self.keys[missing[0]].missing if len(missing) == 1 else ""
            noun = "missing required key" if len(missing) == 1 else "missing required keys"
            raise ConfigError(f"{', '.join(_join(key, k) for k in missing)}: {noun}{f' ({hint})' if hint else ''}")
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
        if self.build is not None:
            return self.build(values, key, ctx)
        return values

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

    def matches(self, value: Any) -> bool:
        return isinstance(value, Mapping)

    def type_text(self) -> str:
        return "section"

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
    common key that is missing is reported first (with its ``missing`` hint).
    """

    kind = "section"

    def __init__(self, doc: str = "", *, forms: Mapping[str, Section], select: Callable[[set], str],
                 empty: str, common: Sequence[str] = (), **kw):
        super().__init__(doc, **kw)
        self.forms, self.select, self.empty, self.common = dict(forms), select, empty, tuple(common)

    def _form(self, value: Any, key: str) -> Section:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: must be a mapping of keys, got {kind_of(value)}")
        first = next(iter(self.forms.values()))
        for k in self.common:
            spec = first.keys[k]
            if spec.required and k not in value:
                hint = f" ({spec.missing})" if spec.missing else ""
                raise ConfigError(f"{_join(key, k)}: missing required key{hint}")
        rest = {k for k in value if k not in self.common}
        if not rest:
            raise ConfigError(f"{key}: {self.empty}")
        return self.forms[self.select(rest)]

    def check_structure(self, value: Any, key: str, ctx: dict) -> None:
        self._form(value, key).check_structure(value, key, ctx)

    def _parse(self, value: Any, key: str, ctx: dict) -> Any:
        return self._form(value, key).parse(value, key, ctx)

    def matches(self, value: Any) -> bool:
        return isinstance(value, Mapping)

    def type_text(self) -> str:
        return "section: " + " | ".join(self.forms)

    def children(self) -> Iterator[tuple[str, Spec]]:
        seen = set()
        for form in self.forms.values():
            for k, s in form.keys.items():
                if k not in seen:
                    seen.add(k)
                    yield k, s

    def _json(self) -> dict:
        return {"type": "object", "oneOf": [{"title": name, **form.json()} for name, form in self.forms.items()]}


# ============================================================================ the schema of a problem type
class Schema:
    """The schema of one problem type: its top-level :class:`Section` plus a name and a description."""

    def __init__(self, name: str, description: str, root: Section):
        self.name, self.description, self.root = name, description, root

    def walk(self, cfg: Mapping, ctx: dict | None = None) -> Any:
        """Check ``cfg`` against the schema; returns the walked values (see :func:`walk`)."""
        return walk(self.root, cfg, ctx)

    def lookup(self, path: str) -> Spec:
        """The spec of a dotted key path (``"areas.d1"``, ``"controller.switch_rule"``).

        Raises
        ------
        KeyError
            ``path`` is not a key of this problem type (the message lists the keys at the level where it
            went wrong, with a "did you mean").
        """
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
        out: list[tuple[str, Spec]] = []

        def visit(spec: Spec, prefix: str) -> None:
            for k, s in spec.children():
                path = _join(prefix, k)
                out.append((path, s))
                visit(s, path)

        visit(self.root, "")
        return out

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
        """A JSON Schema (draft 2020-12) of this problem type's configuration (for editors and validators).

        Shapes that depend on the problem (``n x n``) and rules between keys of different sections are
        checked by the builders only.
        """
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
    """Check a configuration against ``root``: first the keys of every section, then the values.

    Parameters
    ----------
    root : Spec
        Usually a problem type's top-level :class:`Section`.
    cfg : mapping
        The configuration (as loaded from YAML, or given from Python).
    ctx : dict, optional
        Sizes and objects known beforehand (the walk adds what the ``build`` hooks record).

    Returns
    -------
    dict
        The checked values, key by key (sections as dicts, or the objects their ``build`` hooks made),
        defaults filled in where the section does so.

    Raises
    ------
    ConfigError
        One line starting with the key path.
    """
    ctx = {} if ctx is None else ctx
    root.check_structure(cfg, "", ctx)
    return root.parse(cfg, "", ctx)


def reprefix(err: ConfigError, paths: Mapping[str, str]) -> ConfigError:
    """Rewrite a ``"name: problem"`` message of the API (argument names) to ``"key.path: problem"``."""
    msg = str(err)
    head, sep, rest = msg.partition(":")
    if sep and head in paths:
        return ConfigError(f"{paths[head]}{sep}{rest}")
    return ConfigError(msg)


def check_problem(cfg: Mapping, known: Iterable[str]) -> str:
    """The ``problem`` key of ``cfg``, checked against the ``known`` problem types."""
    known = list(known)
    if "problem" not in cfg:
        raise ConfigError(f"problem: missing required key (one of: {', '.join(known)})")
    name = cfg["problem"]
    if not isinstance(name, str):
        raise ConfigError(f"problem: must be a problem name (one of: {', '.join(known)}), got {kind_of(name)}")
    if name not in known:
        close = difflib.get_close_matches(name, known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"problem: unknown problem type {name!r} (known: {', '.join(known)}){hint}")
    return name
