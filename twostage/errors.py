"""Exceptions shared by the whole toolkit."""
from __future__ import annotations

import re

_KEY = re.compile(r"^([A-Za-z_][\w-]*(?:\[\d+\])*(?:\.[A-Za-z_][\w-]*(?:\[\d+\])*)*):\s")


#: a group of arguments checked together (``"A, B: ..."``): one path element naming the group
_GROUP = re.compile(r"^([A-Za-z_]\w*(?:, [A-Za-z_]\w*)+):\s")


def _parse_path(message: str) -> tuple:
    """``"areas.area.center[1]: ..."`` -> ``("areas", "area", "center", 1)``; an argument group
    ``"A, B: ..."`` -> ``("A, B",)``; ``()`` without a key prefix."""
    g = _GROUP.match(message)
    if g:
        return (g.group(1),)
    m = _KEY.match(message)
    if not m:
        return ()
    out: list = []
    for part in m.group(1).split("."):
        name, *idx = re.split(r"\[(\d+)\]", part)
        out.append(name)
        out += [int(i) for i in idx if i != ""]
    return tuple(out)


class ConfigError(ValueError):
    """Invalid user input (config file or API argument).

    The message is one line that names the offending key or argument,
    e.g. ``"weights.R: must be positive definite"``.

    Attributes
    ----------
    path : tuple
        The key path as data, e.g. ``("weights", "R")`` or ``("areas", "area", "center", 1)`` (an argument group
        checked together: one element, ``("A, B",)``): given by the raiser, else read from the message's
        ``key.path[i]:`` prefix (``()`` when it has none).
    expected : str or None
        What was expected, when the raiser says so (e.g. ``"positive definite"``).
    """

    def __init__(self, message: str = "", *, path: tuple | None = None, expected: str | None = None):
        super().__init__(message)
        self.path = tuple(path) if path is not None else _parse_path(str(message))
        self.expected = expected


class SolverError(RuntimeError):
    """A numerical solver failed and no trustworthy answer is available."""
