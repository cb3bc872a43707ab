"""The ``area`` / ``target`` arguments shared by the time-costly and the denied-area problems.

Both problems take the special area and the target either as two ellipsoids ``area``, ``target``
(:class:`~twostage.sets.Ellipsoid` or ``{shape, radius, center}`` mappings, of the positions
``y = C x``) or as the thesis's concentric shorthand ``D_p, d1, d2``; :func:`ellipsoid_areas` checks
the ellipsoid form (never both forms, both ellipsoids, the target exactly inside the area), and
:func:`check_shorthand_size` the shorthand's size against an explicit ``position``.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from twostage.errors import ConfigError
from twostage.sets.ellipsoid import Ellipsoid
from twostage.values import as_list, is_number

__all__ = ["area_arg", "stated_size", "check_stated_size", "ellipsoid_areas", "check_shorthand_size", "format_point"]


def format_point(y: Any) -> str:
    """``[1.234, -5.678]``: a point in an error message (4 significant digits)."""
    return "[" + ", ".join(f"{float(t):.4g}" for t in np.asarray(y).ravel()) + "]"


def stated_size(value: Any) -> int | None:
    """``k`` when a matrix value states its size by itself (``k`` rows of ``k``, or a flat diagonal of ``k``),
    else None (a number, rows of another length)."""
    value = as_list(value)
    if not isinstance(value, (list, tuple)) or not value:
        return None
    if all(is_number(x) for x in value):
        return len(value)
    rows = [as_list(r) for r in value]
    return len(value) if all(isinstance(r, (list, tuple)) and len(r) == len(value) for r in rows) else None


def check_stated_size(value: Any, key: str, p: int, explicit_position: bool) -> None:
    """With an explicit ``position`` (``p`` indices), a ``p x p`` matrix of the areas (``D_p``, a shape) that
    states another size is blamed on ``position`` (the two disagree on p): the one check of the YAML and the API."""
    k = stated_size(value) if explicit_position else None
    if k is not None and k != p:
        raise ConfigError(f"position: has {p} {'index' if p == 1 else 'indices'} but {key} is {k}x{k}; give one index "
                          f"per position coordinate (or a {p}x{p} {key})")


def area_arg(value: Any, name: str, p: int, explicit_position: bool) -> Ellipsoid:
    """``area`` / ``target``: an :class:`Ellipsoid` or a mapping ``{shape, radius, center}`` of dimension p.

    When ``position`` was given and the shape states another size, the error names ``position`` (the two
    disagree on p); otherwise the shape is checked against p.
    """
    shape = value.shape if isinstance(value, Ellipsoid) else value.get("shape") if isinstance(value, Mapping) else None
    check_stated_size(shape, f"{name}.shape", p, explicit_position)
    return Ellipsoid.from_value(value, name, p)


def ellipsoid_areas(area: Any, target: Any, shorthand: list[str], p: int,
                    explicit_position: bool) -> tuple[Ellipsoid, Ellipsoid]:
    """The checked ``(area, target)`` of the ellipsoid form.

    Parameters
    ----------
    area, target : Ellipsoid, mapping or None
        As given (at least one of them not None).
    shorthand : list of str
        The shorthand keys (``D_p``, ``d1``, ``d2``) also given: an error (one form only).
    p : int
        The position dimension.
    explicit_position : bool
        ``position`` was given (a shape of another size is then blamed on ``position``).

    Returns
    -------
    (Ellipsoid, Ellipsoid)

    Raises
    ------
    ConfigError
        Both forms given, one of the two ellipsoids missing, a bad ellipsoid, or a target not strictly
        inside the area (exact: :meth:`Ellipsoid.containment`), saying by how much.
    """
    if shorthand:
        raise ConfigError(f"{shorthand[0]}: give either area and target or the shorthand D_p, d1, d2, not both")
    missing = [k for k, val in (("area", area), ("target", target)) if val is None]
    if missing:
        raise ConfigError(f"{missing[0]}: missing (area and target go together; or use the shorthand D_p, d1, d2)")
    area = area_arg(area, "area", p, explicit_position)
    target = area_arg(target, "target", p, explicit_position)
    ratio, point = target.containment(area)
    if not ratio < 1.0:                       # NaN-safe
        raise ConfigError(
            f"target: must lie inside the area, but it reaches |y - area.center|_S = {ratio:.6g} area.radius "
            f"at y = {format_point(point)} ({100 * (ratio - 1):.3g} % of the area's radius beyond its boundary; "
            f"containment margin {1 - ratio:.3g})")
    return area, target


def check_shorthand_size(D_p: Any, p: int, explicit_position: bool) -> None:
    """With an explicit ``position``, a ``D_p`` that states another size than ``p`` is blamed on ``position``."""
    check_stated_size(D_p, "D_p", p, explicit_position)
