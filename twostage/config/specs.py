"""The key specs of the configuration schema (:mod:`twostage.config.schema`): one class per kind of value.

:class:`Spec` is the base (one-line ``doc``, ``default``, ``required``, ``when``, ``check`` ...);
:class:`Number`, :class:`Integer`, :class:`Vector`, :class:`Matrix`, :class:`Choice`, :class:`Const`,
:class:`Flag`, :class:`Indices` (distinct indices, e.g. the state indices of the positions),
:class:`Opaque` (a mapping owned by someone else) and :class:`Either` (a value of one of several kinds)
are the leaves; the sections (:class:`~twostage.config.schema.Section`,
:class:`~twostage.config.schema.Forms`) and the walker are in :mod:`twostage.config.schema`, which
re-exports these names. Every spec parses a value into a checked one (errors are one-line
:class:`twostage.ConfigError` messages starting with the key path) and describes itself for the key
reference (:meth:`Spec.type_text`, :meth:`Spec.default_text`) and the JSON Schema (:meth:`Spec.json`).
"""
from __future__ import annotations

import math
import re
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

from twostage.errors import ConfigError
from twostage.values import (_join, as_list, choice, flag, is_number, kind_of, parse_int, parse_matrix, parse_number,
                             parse_vector, section)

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
    shown : str, optional
        How the reference shows a default that depends on the problem (``"identity"``, ``"origin"``,
        ``"inferred"``); the builder or the problem fills it in (the JSON Schema gives no default).
    precheck : callable, optional
        ``precheck(value, key, ctx)`` before parsing: raises :class:`ConfigError` (naming the key at
        fault first) when the raw value contradicts a key parsed earlier (a matrix of another size than
        ``position`` has indices).
    absent : callable, optional
        ``absent(key, ctx)`` when the key is not given (and has no default): may record in the context
        what the key would have recorded (``position`` inferred from the model) or raise; returns the
        value to store, or :data:`MISSING` for none.
    """

    #: the type's name in the reference
    kind = "value"

    def __init__(self, doc: str = "", *, default: Any = MISSING, required: bool = False, when: When | None = None,
                 check: Callable[[Any, str, dict], None] | None = None, missing: str = "", field: str | None = None,
                 listed: bool = True, shown: str | None = None,
                 precheck: Callable[[Any, str, dict], None] | None = None,
                 absent: Callable[[str, dict], Any] | None = None):
        self.doc, self.default, self.required, self.when = doc, default, required, when
        self.check, self.missing, self.field, self.listed = check, missing, field, listed
        self.shown, self.precheck, self.absent = shown, precheck, absent

    # -- walking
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
        if self.shown is not None:
            return self.shown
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
        own = {b: getattr(self, b) if b in self.messages else None for b in ("ge", "le")}  # bounds worded here
        x = parse_int(value, key, minimum=None if own["ge"] is not None else self.ge,
                      maximum=None if own["le"] is not None else self.le)
        _bound_checks(x, key, None, own["ge"], None, own["le"], self.messages)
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
        if self.parser is not None:
            out = self.parser(value, key, ctx)
            if out is not None:
                return out
        value = as_list(value)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: must be a list of {self.what} (e.g. [0, 1]), got {kind_of(value)}")
        if not value:
            raise ConfigError(f"{key}: must not be empty")
        bound = _size(self.bound, ctx)
        out = tuple(parse_int(x, f"{key}[{i}]", minimum=0) for i, x in enumerate(value))
        for i, k in enumerate(out):
            if bound is not None and k >= bound:
                raise ConfigError(f"{key}: index {k} (entry {i}) is out of range ({self.bound} = {bound})")
            if k in out[:i]:
                raise ConfigError(f"{key}: index {k} appears more than once")
        return out

    def matches(self, value: Any) -> bool:
        return isinstance(as_list(value), (list, tuple))

    def type_text(self) -> str:
        return f"list of distinct {self.what} in [0, {_size_text(self.bound)})"

    def _json(self) -> dict:
        return {"type": "array", "items": {"type": "integer", "minimum": 0}, "minItems": 1, "uniqueItems": True}


class Opaque(Spec):
    """A mapping this schema does not describe (e.g. ``sweep``, checked by the campaign layer)."""

    kind = "mapping"

    def _parse(self, value: Any, key: str, ctx: dict) -> Any:
        section(value, key)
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
