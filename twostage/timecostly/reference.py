"""A reference state ``x_ref`` for the outer-stage cost of (P) (issue 22).

With ``weights: {Q, R, x_ref}`` the outer stage costs ``1/2 int_0^t0 |u|_R^2 + |x - x_ref|_Q^2 dt`` instead of
``|x|_Q^2`` (``x_ref = 0``, the default, is the thesis's problem, solved bit for bit as before).

**Exact, by a change of coordinates.**  For ``A x_ref = 0`` (``x_ref`` an equilibrium of the free dynamics:
any position of a kinematic model ``x = [p; v]`` with zero velocity, e.g. "stay near this corridor"), the
deviation ``e = x - x_ref`` obeys ``e' = A e + B u`` exactly, and (P) in ``e`` is (P) with ``x0 - x_ref``, the
areas' centres moved by ``-C x_ref`` and ``Q`` weighting ``e`` from the origin.  :func:`solve_with_reference`
solves that problem (the areas off-centre: the general QC2QP path, with its frame normalisation and
certificate) and maps the answer back (``r0``, ``rf`` and the trajectory ``+ x_ref``; costs, times and
certificates are invariant).  The result keeps the user's problem, so its geometry checks recheck the
answer in the user's coordinates.

A reference with ``A x_ref != 0`` makes the deviation dynamics affine (``e' = A e + A x_ref + B u``); that
case is refused with one line (a ``ConfigError`` naming ``weights.x_ref``) rather than answered
approximately.
"""
from __future__ import annotations

import copy
from dataclasses import replace
from typing import Any, Callable

import numpy as np

from twostage.errors import ConfigError
from twostage.sets.ellipsoid import Ellipsoid

__all__ = ["check_reference", "translated", "solve_with_reference"]

#: Relative size of ``A x_ref`` (to ``|A| |x_ref|``) below which ``x_ref`` counts as an equilibrium.
EQUILIBRIUM_RTOL = 1e-12


def check_reference(A: np.ndarray, x_ref: np.ndarray, name: str = "x_ref") -> np.ndarray | None:
    """``x_ref`` as an (n,) array, None when it is zero; a ConfigError unless ``A x_ref = 0``."""
    x_ref = np.asarray(x_ref, dtype=float)
    if not np.any(x_ref):
        return None
    r = float(np.linalg.norm(A @ x_ref))
    scale = float(np.linalg.norm(A, 2) * np.linalg.norm(x_ref))
    if r > EQUILIBRIUM_RTOL * scale:
        raise ConfigError(f"{name}: must be an equilibrium of the free dynamics (A x_ref = 0; got |A x_ref| = "
                          f"{r:.3g}): the deviation x - x_ref then follows x' = A x + B u exactly. For a kinematic "
                          "model give positions with zero velocities")
    return x_ref


def translated(problem: Any) -> Any:
    """The problem in ``e = x - x_ref``: ``x0 - x_ref``, the areas moved by ``-C x_ref``, ``x_ref = 0``."""
    x_ref = problem.x_ref
    dy = problem.positions(x_ref)
    out = copy.copy(problem)
    set_ = lambda k, val: object.__setattr__(out, k, val)  # noqa: E731 (frozen dataclass)
    set_("x_ref", None)
    set_("x0", np.asarray(problem.x0, dtype=float) - x_ref)
    for key in ("area", "target"):
        e = getattr(problem, key)
        set_(key, Ellipsoid(e.shape, e.radius, np.asarray(e.center, dtype=float) - dy, dim=problem.p, name=key))
    if np.any(dy):                       # the concentric shorthand no longer describes the moved areas
        for key in ("D_p", "d1", "d2"):
            set_(key, None)
    return out


def solve_with_reference(problem: Any, solve: Callable[..., Any], **options: Any) -> Any:
    """``solve(translated(problem), **options)`` with the answer mapped back to the user's coordinates."""
    x_ref = problem.x_ref
    res = solve(translated(problem), **options)
    sol = res.solution
    res.solution = replace(sol, r0=sol.r0 + x_ref, rf=sol.rf + x_ref)
    res.trajectory = replace(res.trajectory, x=res.trajectory.x + x_ref)
    # a free t0: the user's problem with the switching time found
    res.problem = problem.with_t0(res.problem.t0) if problem.t0_range is not None else problem
    return res
