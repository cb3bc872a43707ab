"""A reference state ``x_ref`` for the outer-stage cost of (P) (issue 22).

With ``weights: {Q, R, x_ref}`` the outer stage costs ``1/2 int_0^t0 |u|_R^2 + |x - x_ref|_Q^2 dt`` instead of
``|x|_Q^2`` (``x_ref = 0``, the default, is the thesis's problem, solved bit for bit as before).  Both cases are
exact; which one answered is recorded (``problem_data.x_ref_form`` of ``result.json``, the summary).

**An equilibrium: a change of coordinates** (``x_ref_form = "translation"``).  For ``A x_ref = 0`` (``x_ref`` an
equilibrium of the free dynamics: any position of a kinematic model ``x = [p; v]`` with zero velocity, e.g.
"stay near this corridor"), the deviation ``e = x - x_ref`` obeys ``e' = A e + B u`` exactly, and (P) in ``e``
is (P) with ``x0 - x_ref``, the areas' centres moved by ``-C x_ref`` and ``Q`` weighting ``e`` from the origin.
:func:`solve_with_reference` solves that problem (the areas off-centre: the general QC2QP path, with its frame
normalisation and certificate) and maps the answer back (``r0``, ``rf`` and the trajectory ``+ x_ref``; costs,
times and certificates are invariant).  The result keeps the user's problem, so its geometry checks recheck
the answer in the user's coordinates.

**Any other reference: an affine LQ** (``x_ref_form = "affine"``; e.g. a nonzero reference velocity of a drag
vehicle).  The outer value becomes quadratic + linear + constant in the switching state ``r0 = x(t0)``, with
the quadratic part the thesis's ``Xi`` (4.31) unchanged.  Let ``(x_s, u_s)`` be the cheapest steady state,
``min 1/2 (|u_s|_R^2 + |x_s - x_ref|_Q^2)`` subject to ``A x_s + B u_s = 0``, with multiplier ``mu``
(:func:`steady_state`: ``R u_s + B^T mu = 0``, ``Q (x_s - x_ref) + A^T mu = 0``; ``mu`` is unique for a
reachable pair).  In ``e = x - x_s``, ``v = u - u_s`` the dynamics are ``e' = A e + B v`` and the running cost is
``|v|_R^2 + |e|_Q^2 + 2 (u_s^T R v + (x_s - x_ref)^T Q e) + 2 c_s = |v|_R^2 + |e|_Q^2 - 2 mu^T e' + 2 c_s``: the
linear terms integrate to a boundary term.  Hence, exactly (:class:`AffineOuter`)::

    V(x0, r0) = V0(x0 - x_s, r0 - x_s) - mu^T (r0 - x0) + t0 c_s,    c_s = 1/2 (|u_s|_R^2 + |x_s - x_ref|_Q^2)

with ``V0(a, b) = a^T Xi1 a + 2 a^T Xi2 b + b^T Xi3 b`` the outer cost of (4.31) (any of its routes:
closed form, algebraic Riccati, Riccati integration).  As a function of ``r0`` it is ``r0^T Xi3 r0 + 2 h^T r0 +
kappa``: (EP2) keeps its matrix and only its linear term changes (``h`` replaces ``Xi2^T x0``), so the (P4) /
QC2QP solvers and their certificates see the whole objective; the reduced form gets the free-end optimum
``m0 = x_s + N (x0 - x_s) + (2 Xi3)^-1 mu`` and its value.  ``A x_ref = 0`` gives ``x_s = x_ref``, ``u_s = 0``,
``mu = 0``: the translation.  A far frame (the area's centre ``c`` with ``A C^T c = 0``) is first moved to the
area's centre, keeping ``x_ref - C^T c`` (exact: ``|x - x_ref|_Q`` is invariant under the joint shift).
"""
from __future__ import annotations

import copy
from dataclasses import replace
from typing import Any, Callable

import numpy as np

from twostage.linear.affine import AffineOuter, SteadyState, cost_to_go_gradient, steady_state
from twostage.sets.ellipsoid import Ellipsoid

__all__ = ["check_reference", "is_equilibrium", "steady_state", "SteadyState", "AffineOuter", "affine_frame",
           "translated", "solve_with_reference"]

#: Relative size of ``A x_ref`` (to ``|A| |x_ref|``) below which ``x_ref`` counts as an equilibrium.
EQUILIBRIUM_RTOL = 1e-12


def is_equilibrium(A: np.ndarray, x: np.ndarray) -> bool:
    """Whether ``A x = 0`` to :data:`EQUILIBRIUM_RTOL` relative to ``|A| |x|``."""
    x = np.asarray(x, dtype=float)
    r = float(np.linalg.norm(A @ x))
    return r <= EQUILIBRIUM_RTOL * float(np.linalg.norm(A, 2) * np.linalg.norm(x))


def check_reference(A: np.ndarray, x_ref: np.ndarray, name: str = "x_ref") -> np.ndarray | None:
    """``x_ref`` as an (n,) array, None when it is zero (the thesis's cost, bit for bit)."""
    x_ref = np.asarray(x_ref, dtype=float)
    if not np.any(x_ref):
        return None
    return x_ref


def x_ref_form(problem: Any) -> str | None:
    """``"translation"`` (``A x_ref = 0``), ``"affine"`` or None (no reference state)."""
    if getattr(problem, "x_ref", None) is None:
        return None
    return "translation" if is_equilibrium(problem.system.A, problem.x_ref) else "affine"


# ----------------------------------------------------------------------------- translations
def affine_frame(problem: Any) -> np.ndarray | None:
    """The state ``e = C^T c`` (``c`` the area's centre) when ``A e = 0`` and ``c != 0``, else None: the shift that
    puts an affine-``x_ref`` problem at the area's centre (exact, ``x_ref`` moves with it)."""
    c = np.asarray(problem.area.center, dtype=float)
    if not np.any(c):
        return None
    e = problem.selector.T @ c
    return e if is_equilibrium(problem.system.A, e) else None


def translated(problem: Any, by: np.ndarray | None = None) -> Any:
    """The problem in ``x - e`` for ``e = by`` (default ``x_ref``; ``A e = 0``): ``x0 - e``, the areas moved by
    ``-C e``, ``x_ref - e`` (None when zero)."""
    e = problem.x_ref if by is None else np.asarray(by, dtype=float)
    dy = problem.positions(e)
    out = copy.copy(problem)
    set_ = lambda k, val: object.__setattr__(out, k, val)  # noqa: E731 (frozen dataclass)
    x_ref = None if by is None else problem.x_ref - e
    set_("x_ref", x_ref if x_ref is not None and np.any(x_ref) else None)
    set_("x0", np.asarray(problem.x0, dtype=float) - e)
    for key in ("area", "target"):
        el = getattr(problem, key)
        set_(key, Ellipsoid(el.shape, el.radius, np.asarray(el.center, dtype=float) - dy, dim=problem.p, name=key))
    if np.any(dy):                       # the concentric shorthand no longer describes the moved areas
        for key in ("D_p", "d1", "d2"):
            set_(key, None)
    return out


def solve_with_reference(problem: Any, solve: Callable[..., Any], by: np.ndarray | None = None,
                         **options: Any) -> Any:
    """``solve(translated(problem, by), **options)`` with the answer mapped back to the user's coordinates."""
    e = problem.x_ref if by is None else np.asarray(by, dtype=float)
    res = solve(translated(problem, by), **options)
    sol = res.solution
    res.solution = replace(sol, r0=sol.r0 + e, rf=sol.rf + e)
    res.trajectory = replace(res.trajectory, x=res.trajectory.x + e)
    # a free t0: the user's problem with the switching time found
    res.problem = problem.with_t0(res.problem.t0) if problem.t0_range is not None else problem
    return res
