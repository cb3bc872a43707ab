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

__all__ = ["area_arg", "stated_size", "ellipsoid_areas", "check_shorthand_size", "format_point"]


def format_point(y: Any) -> str:
    """``[1.234, -5.678]``: a point in an error message (4 significant digits)."""
    return "[" + ", ".join(f"{float(t):.4g}" for t in np.asarray(y).ravel()) + "]"


def stated_size(shape: Any) -> int | None:
    """The size a shape value states by itself (rows or a flat diagonal), None for a number."""
    if isinstance(shape, np.ndarray):
        return int(shape.shape[0]) if shape.ndim >= 1 else None
    if isinstance(shape, (list, tuple)):
        return len(shape)
    return None


def area_arg(value: Any, name: str, p: int, explicit_position: bool) -> Ellipsoid:
    """``area`` / ``target``: an :class:`Ellipsoid` or a mapping ``{shape, radius, center}`` of dimension p.

    When ``position`` was given and the shape states another size, the error names ``position`` (the two
    disagree on p); otherwise the shape is checked against p.
    """
    if explicit_position:
        shape = value.shape if isinstance(value, Ellipsoid) else (value.get("shape") if isinstance(value, Mapping)
                                                                  else None)
        k = stated_size(shape)
        if k is not None and k != p:
            raise ConfigError(f"position: has {p} indices but {name}.shape is {k}x{k}; give one index per "
                              "position coordinate")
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
    if explicit_position:
        k = stated_size(D_p)
        if k is not None and k != p:
            raise ConfigError(f"position: has {p} indices but D_p is {k}x{k}; give one index per position "
                              "coordinate")
