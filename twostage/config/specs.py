"""The key specs of the configuration schema (:mod:`twostage.config.schema`): one class per kind of value.

:class:`Spec` is the base; :class:`Number`, :class:`Integer`, :class:`Vector`, :class:`Matrix`,
:class:`Choice`, :class:`Const`, :class:`Flag`, :class:`Indices`, :class:`Opaque` (a mapping owned by
someone else) and :class:`Either` (a value of one of several kinds) are the leaves. Every spec parses a
value into a checked one (one-line :class:`twostage.ConfigError` messages starting with the key path) and
describes itself for the key reference (:meth:`Spec.type_text`, :meth:`Spec.default_text`) and the JSON
Schema (:meth:`Spec.json`).
"""
from __future__ import annotations

import math
import operator
import re
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

from twostage.errors import ConfigError
from twostage.values import (as_list, choice, flag, is_mapping, is_number, kind_of, parse_indices, parse_int,
                             parse_matrix, parse_number, parse_vector, section)

__all__ = ["MISSING", "When", "Spec", "Number", "Integer", "Vector", "Matrix", "Choice", "Const", "Flag", "Indices",
           "Opaque", "Either"]


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"

    def __bool__(self) -> bool:
        return False


#: The default of a key that has none.
MISSING: Any = _Missing()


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
    """A key allowed only when a sibling key's (parsed) value is one of ``values``; outside the condition the
    key must be absent (``message``, formatted with ``{value}``, the sibling's value) and gets no default."""

    def __init__(self, sibling: str, values: Iterable[Any], message: str):
        self.sibling, self.values, self.message = sibling, tuple(values), message

    def holds(self, siblings: Mapping) -> bool:
        return siblings.get(self.sibling) in self.values

    def text(self) -> str:
        return f"only when {self.sibling} is {' or '.join(_fmt(v) for v in self.values)}"


def _json_default(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_json_default(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value if isinstance(value, (str, int, float, bool, list)) or value is None else None


class Spec:
    """Base of the key specs.

    ``doc`` (one line: what the key means), ``default`` (:data:`MISSING`: none), ``required``, ``when``
    (allowed only under a condition on a sibling), ``missing`` (a hint appended to "missing required key"),
    ``field`` (the builder's keyword for the value, when it differs from the key). ``listed=False``: a key
    the builder handles before the walk (``sweep``), left out of the "allowed" lists of the errors.
    ``shown``: how the reference shows a default that depends on the problem (``"identity"``, ``"origin"``).
    The hooks, each raising :class:`ConfigError`: ``precheck(value, key, ctx)`` before parsing (a raw value
    that contradicts a key parsed earlier), ``check(value, key, ctx)`` after parsing (what the type and bounds
    cannot express), ``absent(key, ctx)`` when the key is not given and has no default (returns the value to
    store or :data:`MISSING`; e.g. ``position`` inferred from the model).
    """

    #: the type's name in the reference, and its JSON Schema
    kind, schema = "value", {}

    def __init__(self, doc: str = "", *, default: Any = MISSING, required: bool = False, when: When | None = None,
                 check: Callable[[Any, str, dict], None] | None = None, missing: str = "", field: str | None = None,
                 listed: bool = True, shown: str | None = None,
                 precheck: Callable[[Any, str, dict], None] | None = None,
                 absent: Callable[[str, dict], Any] | None = None):
        self.doc, self.default, self.required, self.when = doc, default, required, when
        self.check, self.missing, self.field, self.listed = check, missing, field, listed
        self.shown, self.precheck, self.absent = shown, precheck, absent

    def parse(self, value: Any, key: str, ctx: dict) -> Any:
        if self.precheck is not None:
            self.precheck(value, key, ctx)
        out = self._parse(value, key, ctx)
        if self.check is not None:
            self.check(out, key, ctx)
        return out

    def _parse(self, value: Any, key: str, ctx: dict) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def check_structure(self, value: Any, key: str, ctx: dict) -> None:
        """Phase 1 of :func:`~twostage.config.schema.walk`: the keys of the sections inside ``value``."""

    def matches(self, value: Any) -> bool:
        """Whether ``value`` is of this spec's kind (used by :class:`Either` to pick an alternative)."""
        return True

    def validate(self, value: Any, key: str) -> Any:
        """The parsed value, checked on its own (no context: shapes that depend on the problem are not checked)."""
        return self.parse(value, key, {})

    def type_text(self) -> str:
        """The type, bounds and shape as the reference shows them (``number > 0``)."""
        return self.kind

    def default_text(self) -> str:
        if self.required:
            return "required"
        if self.shown is not None:
            return self.shown
        return "-" if self.default is MISSING else _fmt(self.default)

    def json(self) -> dict:
        """This spec as a JSON Schema (draft 2020-12) fragment."""
        out = self._json()
        if self.doc:
            out["description"] = self.doc
        if self.default is not MISSING and _json_default(self.default) is not None:
            out["default"] = _json_default(self.default)
        return out

    def _json(self) -> dict:
        return dict(self.schema)

    def children(self) -> Iterator[tuple[str, "Spec"]]:
        """``(relative key path, spec)`` of the keys inside (sections only)."""
        return iter(())


#: bound -> (test that x passes it, reference symbol, interval bracket, JSON Schema keyword, default wording)
_BOUNDS = {
    "gt": (operator.gt, ">", "(", "exclusiveMinimum", ("must be greater than {bound:g}, got {x:g}",
                                                       "must be positive, got {x:g}")),
    "ge": (operator.ge, ">=", "[", "minimum", ("must be at least {bound:g}, got {x:g}",
                                               "must be non-negative, got {x:g}")),
    "lt": (operator.lt, "<", ")", "exclusiveMaximum", ("must be less than {bound:g}, got {x:g}",) * 2),
    "le": (operator.le, "<=", "]", "maximum", ("must be at most {bound:g}, got {x:g}",) * 2),
}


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
        self.bounds = {b: v for b, v in (("gt", gt), ("ge", ge), ("lt", lt), ("le", le)) if v is not None}
        self.messages, self.enforce = dict(messages or {}), enforce

    def _check_bounds(self, x: float, key: str, names: Iterable[str]) -> None:
        for name in names:
            bound = self.bounds.get(name)
            passes, *_, wording = _BOUNDS[name]
            if bound is not None and not passes(x, bound):
                msg = self.messages.get(name, wording[bound == 0])
                raise ConfigError(f"{key}: " + msg.format(x=x, bound=bound))

    def _parse(self, value: Any, key: str, ctx: dict) -> float:
        x = parse_number(value, key)
        if self.enforce:
            self._check_bounds(x, key, _BOUNDS)
        return x

    def matches(self, value: Any) -> bool:
        return is_number(value)

    def type_text(self) -> str:
        """``number > 0``, ``integer >= 1``, ``number in [0, 0.5)`` (the tighter of two lower bounds)."""
        b = self.bounds
        lo = "ge" if "ge" in b and ("gt" not in b or b["ge"] > b["gt"]) else "gt" if "gt" in b else None
        hi = "le" if "le" in b and ("lt" not in b or b["le"] < b["lt"]) else "lt" if "lt" in b else None
        if lo and hi:
            return f"{self.kind} in {_BOUNDS[lo][2]}{_fmt(b[lo])}, {_fmt(b[hi])}{_BOUNDS[hi][2]}"
        if lo or hi:
            return f"{self.kind} {_BOUNDS[lo or hi][1]} {_fmt(b[lo or hi])}"
        return self.kind

    def _json(self) -> dict:
        return {"type": self.kind, **{_BOUNDS[name][3]: v for name, v in self.bounds.items()}}


class Integer(Number):
    """An integer (an integral float such as ``200.0`` is accepted) with optional bounds ``ge/le``."""

    kind = "integer"

    def __init__(self, doc: str = "", *, ge: int | None = None, le: int | None = None,
                 messages: Mapping[str, str] | None = None, **kw):
        super().__init__(doc, ge=ge, le=le, messages=messages, **kw)

    def _parse(self, value: Any, key: str, ctx: dict) -> int:
        plain = {b: None if b in self.messages else self.bounds.get(b) for b in ("ge", "le")}  # parse_int's wording
        x = parse_int(value, key, minimum=plain["ge"], maximum=plain["le"])
        self._check_bounds(x, key, self.messages)
        return x


def _size(rule: Any, ctx: dict) -> int | None:
    """A size rule: an int, a context name (``"n"``), a callable of the context, or None (any)."""
    if rule is None or isinstance(rule, int):
        return rule
    return rule(ctx) if callable(rule) else ctx.get(rule)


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


def _is_list(value: Any) -> bool:
    return isinstance(as_list(value), (list, tuple))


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

    matches = staticmethod(_is_list)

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
        rows, cols = (None, None) if self.shape is None else (_size(s, ctx) for s in self.shape)
        shape = None if rows is None or cols is None else (rows, cols)
        return parse_matrix(value, key, shape, what=_what(self.what, ctx, rows=rows, cols=cols))

    def matches(self, value: Any) -> bool:
        return is_number(as_list(value)) or _is_list(value)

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
        return {"anyOf": [rows, dict(_NUMBERS)] + ([{"type": "number"}] if self._square() else [])}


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
        if isinstance(value, str) and (value.upper() if self.upper else value) in self.choices:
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
        if not self.matches(value):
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

    kind, schema = "flag (true | false)", {"type": "boolean"}

    def _parse(self, value: Any, key: str, ctx: dict) -> bool:
        return flag(value, key)

    def matches(self, value: Any) -> bool:
        return isinstance(value, bool)


class Indices(Spec):
    """A non-empty list of distinct integers in ``[0, bound)`` (``bound`` a context name such as ``"n"``).

    ``parser(value, key, ctx)`` replaces the generic parsing (e.g. the model's own check of the position
    indices): it returns the indices as a tuple, or None to leave the value to the generic checks (e.g.
    when the context does not know the model).
    """

    kind = "indices"

    def __init__(self, doc: str = "", *, bound: str = "n", what: str = "indices",
                 parser: Callable[[Any, str, dict], tuple] | None = None, **kw):
        super().__init__(doc, **kw)
        self.bound, self.what, self.parser = bound, what, parser

    def _parse(self, value: Any, key: str, ctx: dict) -> tuple:
        out = None if self.parser is None else self.parser(value, key, ctx)
        if out is not None:
            return out
        return parse_indices(value, key, _size(self.bound, ctx), what=self.what,
                             out_of_range=f" ({self.bound} = {{n}})")

    matches = staticmethod(_is_list)

    def type_text(self) -> str:
        return f"list of distinct {self.what} in [0, {_size_text(self.bound)})"

    def _json(self) -> dict:
        return {"type": "array", "items": {"type": "integer", "minimum": 0}, "minItems": 1, "uniqueItems": True}


class Opaque(Spec):
    """A mapping this schema does not describe (e.g. ``sweep``, checked by the campaign layer)."""

    kind, schema = "mapping (see its documentation)", {"type": "object"}

    def _parse(self, value: Any, key: str, ctx: dict) -> Any:
        section(value, key)
        return value

    matches = staticmethod(is_mapping)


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

    def _pick(self, value: Any) -> Spec | None:
        return next((alt for alt in self.alternatives if alt.matches(value)), None)

    def _parse(self, value: Any, key: str, ctx: dict) -> Any:
        alt = self._pick(value)
        if alt is None and self.fallback is None:
            raise ConfigError(f"{key}: " + self.mismatch.format(kind=kind_of(value)))
        return (alt or self.alternatives[self.fallback]).parse(value, key, ctx)

    def check_structure(self, value: Any, key: str, ctx: dict) -> None:
        alt = self._pick(value)
        if alt is not None:
            alt.check_structure(value, key, ctx)

    def matches(self, value: Any) -> bool:
        return self._pick(value) is not None

    def type_text(self) -> str:
        return " or ".join(alt.type_text() for alt in self.alternatives)

    def _json(self) -> dict:
        return {"anyOf": [alt.json() for alt in self.alternatives]}

    def children(self) -> Iterator[tuple[str, Spec]]:
        for alt in self.alternatives:
            yield from alt.children()
