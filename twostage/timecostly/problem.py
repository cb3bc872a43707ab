"""Problem (P) of Chapter 4: the data of the time-costly two-stage problem and its elapsed-time cost.

Steer ``x' = A x + B u`` from ``x0`` to the boundary of the time-costly area at the switching time ``t0``
(fixed, or free in a range: :mod:`twostage.timecostly.free_t0`) and then into the target at a free terminal
time ``tf in (t0, t0 + T]``, minimising

    1/2 int_0^t0 |u|_R^2 + |x - x_ref|_Q^2 dt + 1/2 int_t0^tf |u|_R^2 dt + phi(tf - t0)

(``x_ref = 0`` by default: the thesis's cost; :mod:`twostage.timecostly.reference`).

The area and the target are ellipsoids ``{y : (y - c)^T S (y - c) <= r^2}`` of the positions ``y = C x``
(:class:`twostage.sets.Ellipsoid`, :func:`twostage.linear.position_selector`); the thesis's
``|x_p|^2_{D_p} = d1^2``, ``|x_p|^2_{D_p} <= d2^2`` (4.4)-(4.7) is the concentric shorthand ``D_p, d1, d2``.

The constructor accepts the values of the YAML keys (:mod:`twostage.values`): ``Q=1`` (``1 * I``), a flat
list for a diagonal, ``time_cost=[0, 200]`` (polynomial coefficients), ``system=(A, B)`` and the areas as
mappings ``{shape, radius, center}``.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from twostage import values as v
from twostage.errors import ConfigError
from twostage.config.positions import warn_position
from twostage.linear.lti import LTISystem, is_reachable, position_indices
from twostage.sets.areas import check_shorthand_size, ellipsoid_areas, format_point
from twostage.sets.ellipsoid import Ellipsoid
from twostage.timecostly.reference import check_reference, x_ref_form
from twostage.values import kind_of, parse_matrix, parse_vector

__all__ = ["TimeCost", "TimeCostlyProblem"]


# ----------------------------------------------------------------------------- time cost
@dataclass(frozen=True)
class TimeCost:
    """Elapsed-time cost ``phi`` of (4.12): a strictly increasing C^1 function with derivative.

    Build it from polynomial coefficients with :meth:`polynomial` (ascending powers,
    ``[c0, c1, c2]`` means ``c0 + c1 t + c2 t^2``) or from any callable pair.

    Attributes
    ----------
    phi : callable, ``phi(t)`` for the inner-stage duration ``t = tf - t0``.
    dphi : callable, its derivative.
    coefficients : the polynomial coefficients (ascending powers), or None for a callable pair.
    """

    phi: Callable[[float], float]
    dphi: Callable[[float], float]
    coefficients: tuple[float, ...] | None = None

    @classmethod
    def polynomial(cls, coefficients: Sequence[float], name: str = "time_cost") -> "TimeCost":
        """The polynomial ``c0 + c1 t + c2 t^2 + ...``.

        Parameters
        ----------
        coefficients : sequence of floats, ascending powers (at least one).
        name : the argument name used in error messages.

        Returns
        -------
        TimeCost
        """
        c = v.vector(coefficients, name)
        if c.size == 0:
            raise ConfigError(f"{name}: needs at least one coefficient")
        poly = np.polynomial.Polynomial(c)
        dpoly = poly.deriv()
        return cls(lambda t: float(poly(t)), lambda t: float(dpoly(t)), tuple(float(x) for x in c))

    def check_increasing(self, T: float, name: str = "time_cost") -> None:
        """Reject ``phi`` that is not strictly increasing on ``[0, T]`` (needed by Remark 4.1).

        Parameters
        ----------
        T : float, the maximal inner-stage duration.
        name : the argument name used in error messages.

        Raises
        ------
        ConfigError
            ``phi`` is constant or decreasing somewhere on ``[0, T]``.
        """
        if self.coefficients is not None:
            dpoly = np.polynomial.Polynomial(self.coefficients).deriv()
            if len(self.coefficients) < 2 or not np.any(dpoly.coef):
                raise ConfigError(f"{name}: phi must be strictly increasing, got a constant")
            # dphi may touch 0 at isolated points and stay strictly increasing; it may not go negative
            pts = np.concatenate([[0.0, T], np.linspace(0.0, T, 201)])
            scale = float(np.max(np.abs(dpoly.coef)))
            try:  # normalised: tiny (denormal) leading coefficients would overflow the companion matrix
                roots = np.polynomial.Polynomial(dpoly.coef / scale).roots()
            except (np.linalg.LinAlgError, ValueError, FloatingPointError):
                roots = np.linspace(0.0, T, 20001)  # no reliable roots: a dense grid instead
            crit = [r.real for r in np.atleast_1d(roots) if abs(r.imag) < 1e-12 and 0 <= r.real <= T]
            pts = np.concatenate([pts, crit, np.array(crit) + 1e-9 * T, np.array(crit) - 1e-9 * T])
            pts = pts[(pts >= 0) & (pts <= T)]
            if np.min(dpoly(pts)) < 0:
                raise ConfigError(f"{name}: phi must be strictly increasing on [0, T]; its derivative is negative there")
        else:
            ts = np.linspace(0.0, T, 201)
            d = np.array([self.dphi(t) for t in ts])
            if not np.all(np.isfinite(d)) or np.min(d) < 0:
                raise ConfigError(f"{name}: phi must be strictly increasing on [0, T] (dphi < 0 somewhere)")


# ----------------------------------------------------------------------------- argument shortcuts
def _matrix_arg(value: Any, name: str, shape: tuple[int, int]) -> np.ndarray:
    """A 2-D array as given (today's checks), else a YAML-style value: a number ``s`` (``s I``), a flat
    list (diagonal) or a list of rows (:func:`twostage.values.parse_matrix`)."""
    if isinstance(value, np.ndarray) and value.ndim == 2:
        return v.matrix(value, name, shape)
    return parse_matrix(value, name, shape)


def _t0_range(t0: Any, given: Any) -> tuple[float, float] | None:
    """``(a, b)`` for a free switching time (``t0`` a pair or ``{min, max}``, or ``t0_range`` given), else None."""
    if given is not None:
        t0 = given
    if isinstance(t0, Mapping):
        extra = sorted(set(t0) - {"min", "max"})
        if extra or not {"min", "max"} <= set(t0):
            raise ConfigError(f"t0: a free switching time is {{min: a, max: b}}, got keys {sorted(t0)}")
        t0 = (t0["min"], t0["max"])
    elif isinstance(t0, (str, bytes)) or np.ndim(t0) == 0:
        return None
    if len(t0) != 2:
        raise ConfigError(f"t0: a number, or a free range (min, max) of two numbers, got {len(t0)} values")
    a, b = v.positive_scalar(t0[0], "t0.min"), v.positive_scalar(t0[1], "t0.max")
    if not a < b:
        raise ConfigError(f"t0.max: must be larger than t0.min = {a:g}, got {b:g}")
    return (a, b)


def _system_arg(value: Any) -> LTISystem:
    """An :class:`LTISystem` or a pair ``(A, B)`` of arrays (or lists of rows)."""
    if isinstance(value, LTISystem):
        return value
    if isinstance(value, (tuple, list)) and len(value) == 2:
        A, B = value
        return LTISystem(A, B)
    raise ConfigError("system: must be a twostage.linear.lti.LTISystem (e.g. double_integrator(2)) or a pair "
                      f"(A, B) of arrays, got {kind_of(value)}")


def _time_cost_arg(value: Any) -> TimeCost:
    """A :class:`TimeCost` or polynomial coefficients (ascending powers) as a list or 1-D array."""
    if isinstance(value, TimeCost):
        return value
    if isinstance(value, (list, tuple, np.ndarray)):
        return TimeCost.polynomial(parse_vector(value, "time_cost"), "time_cost")
    raise ConfigError("time_cost: must be a TimeCost or a list of polynomial coefficients (ascending powers, "
                      f"e.g. [0, 200]), got {kind_of(value)}")


# ----------------------------------------------------------------------------- problem
@dataclass(frozen=True, kw_only=True)
class TimeCostlyProblem:
    """Problem (P) of Section 4.2 for any linear vehicle, with elliptic areas of the positions ``y = C x``.

    The attributes hold the checked values (arrays, an :class:`LTISystem`, a :class:`TimeCost`, two
    :class:`~twostage.sets.Ellipsoid`).  Give the areas either as ``area`` and ``target`` (each with its own
    shape, radius and centre) or as the thesis's concentric shorthand ``D_p, d1, d2`` (then
    ``area = Ellipsoid(D_p, d1)``, ``target = Ellipsoid(D_p, d2)``, both centred at the origin).

    The outer-stage cost ``|x - x_ref|_Q^2`` is measured from ``x_ref`` (default the origin of the *state*),
    whatever the areas' centres: give ``x_ref`` where the outer stage should pull.

    Parameters
    ----------
    system : LTISystem with ``n`` states and ``m`` inputs, or a pair ``(A, B)``; stored as an LTISystem.
    Q : (n, n) PSD state weight of the outer stage; a number ``s`` means ``s I``, a flat list a diagonal.
    R : (m, m) PD input weight (same shortcuts).
    x0 : (n,) initial state, its position outside the time-costly area.
    x_ref : (n,) reference state of the outer-stage cost ``|x - x_ref|_Q^2`` (default: the origin), any state:
        an equilibrium of the free dynamics (``A x_ref = 0``) is solved in the deviation ``x - x_ref``, any
        other as an affine LQ about the cheapest steady state (both exact: :mod:`twostage.timecostly.reference`).
    t0 : switching time (> 0); a pair ``(a, b)`` with ``0 < a < b`` (or a mapping ``{min: a, max: b}``) makes it
        free in ``[a, b]`` (:func:`~twostage.timecostly.free_t0.solve_free_t0`): then ``t0_range = (a, b)``
        and ``t0`` holds ``a``.
    T : maximal inner-stage duration; ``tf in (t0, t0 + T]``.
    time_cost : :class:`TimeCost`, or its polynomial coefficients (``[0, 200]`` is ``phi(t) = 200 t``).
    position : indices of the ``p`` position coordinates in ``x`` (distinct, in ``[0, n)``); omitted, they are
        inferred only for a model in the thesis's kinematic form (``n = 2p``, ``x_p' = x_v``: see
        :func:`twostage.linear.position_indices`), otherwise a ConfigError asks for them.
    area : :class:`~twostage.sets.Ellipsoid` or mapping ``{shape, radius, center}``: the time-costly area
        ``{y : (y - c1)^T S1 (y - c1) <= r1^2}`` (4.4); the switching state lies on its boundary.
    target : the same for the target (4.7), which must lie inside the area (checked exactly,
        :meth:`~twostage.sets.Ellipsoid.containment_margin`).
    D_p : (p, p) PD shape of the concentric shorthand (same shortcuts as ``Q``).
    d1, d2 : radii of the shorthand's area and target, ``d1 > d2 > 0``.

    Attributes
    ----------
    position : tuple of int, the position indices.
    area, target : the two ellipsoids (also for the shorthand).
    D_p, d1, d2 : the shorthand's values; when ``area`` and ``target`` are given they are filled only if the
        two are concentric at the origin with one shape (else None).

    Raises
    ------
    ConfigError
        One line starting with the argument name (``Q: must be positive semidefinite ...``,
        ``target: must lie inside the area ...``).
    """

    system: LTISystem
    Q: np.ndarray
    R: np.ndarray
    D_p: np.ndarray | None = None
    d1: float | None = None
    d2: float | None = None
    x0: np.ndarray
    t0: float
    T: float
    time_cost: TimeCost
    position: tuple[int, ...] | None = None
    area: Ellipsoid | None = None
    target: Ellipsoid | None = None
    t0_range: tuple[float, float] | None = None
    x_ref: np.ndarray | None = None

    def __post_init__(self) -> None:
        set_ = lambda k, val: object.__setattr__(self, k, val)  # noqa: E731 (frozen dataclass)
        set_("system", _system_arg(self.system))
        n, m = self.system.n, self.system.m
        explicit = self.position is not None
        set_("position", position_indices(self.system.A, self.system.B, self.position))
        if explicit:        # velocities given as positions of a kinematic-form model: a warning
            warn_position(self.system.A, self.system.B, self.position, stacklevel=4)
        p = len(self.position)
        set_("Q", v.positive_semidefinite(_matrix_arg(self.Q, "Q", (n, n)), "Q"))
        set_("R", v.positive_definite(_matrix_arg(self.R, "R", (m, m)), "R"))
        self._set_areas(p, explicit)
        set_("x0", v.vector(self.x0, "x0", n))
        if self.x_ref is not None:
            set_("x_ref", check_reference(self.system.A, v.vector(self.x_ref, "x_ref", n)))
        set_("t0_range", _t0_range(self.t0, self.t0_range))
        set_("t0", self.t0_range[0] if self.t0_range is not None else v.positive_scalar(self.t0, "t0"))
        set_("T", v.positive_scalar(self.T, "T"))
        if not is_reachable(self.system.A, self.system.B):
            raise ConfigError("dynamics: (A, B) is not reachable (Assumption 4.1)")
        area = self.area
        xp = self.x0[list(self.position)]
        with np.errstate(over="ignore", invalid="ignore"):
            xDx = area.value(xp)
        if not np.isfinite(xDx):
            raise ConfigError("x0: too large (|x0_p|^2_D_p overflows)" if self.D_p is not None else
                              "x0: too large (its area value (y - c)^T S (y - c) overflows)")
        if xDx <= area.radius ** 2:
            if self.D_p is not None and area.is_centered:
                raise ConfigError(f"x0: must start outside the time-costly area (|x0_p|_D_p = {np.sqrt(xDx):.4g} "
                                  f"<= d1 = {self.d1})")
            raise ConfigError(f"x0: must start outside the time-costly area (its position {format_point(xp)} has "
                              f"|y - area.center|_S = {np.sqrt(xDx):.4g} <= area.radius = {area.radius:g})")
        set_("time_cost", _time_cost_arg(self.time_cost))
        self.time_cost.check_increasing(self.T)

    def _set_areas(self, p: int, explicit_position: bool) -> None:
        """``area``/``target`` from the ellipsoids or from the shorthand ``D_p, d1, d2`` (never both)."""
        set_ = lambda k, val: object.__setattr__(self, k, val)  # noqa: E731
        general = self.area is not None or self.target is not None
        shorthand = [k for k in ("D_p", "d1", "d2") if getattr(self, k) is not None]
        if general:
            area, target = ellipsoid_areas(self.area, self.target, shorthand, p, explicit_position)
            set_("area", area)
            set_("target", target)
            same = area.is_centered and target.is_centered and np.array_equal(area.shape, target.shape)
            set_("D_p", np.array(area.shape) if same else None)
            set_("d1", area.radius if same else None)
            set_("d2", target.radius if same else None)
            return
        missing = [k for k in ("D_p", "d1", "d2") if getattr(self, k) is None]
        if missing:
            raise ConfigError(f"{missing[0]}: missing (give D_p, d1, d2, or area and target)")
        check_shorthand_size(self.D_p, p, explicit_position)
        set_("D_p", v.positive_definite(_matrix_arg(self.D_p, "D_p", (p, p)), "D_p"))
        set_("d1", v.positive_scalar(self.d1, "d1"))
        set_("d2", v.positive_scalar(self.d2, "d2"))
        if not self.d2 < self.d1:
            raise ConfigError(f"d2: the target radius must be smaller than d1 = {self.d1}, got {self.d2}")
        if not np.isfinite(self.d1 * self.d1):
            raise ConfigError(f"d1: too large (d1^2 overflows), got {self.d1:g}")
        set_("area", Ellipsoid(self.D_p, self.d1, name="area"))
        set_("target", Ellipsoid(self.D_p, self.d2, name="target"))

    def __repr__(self) -> str:
        from twostage.reprs import ellipsoid_text, problem_repr
        tc = self.time_cost.coefficients
        return problem_repr("TimeCostlyProblem", n=self.system.n, m=self.system.m, p=self.p, position=self.position,
                            area=ellipsoid_text(self.area), target=ellipsoid_text(self.target), x0=self.x0,
                            t0=None if self.t0_range is not None else self.t0,
                            t0_range=None if self.t0_range is None else f"[{self.t0_range[0]:g}, {self.t0_range[1]:g}]",
                            T=self.T, time_cost="custom" if tc is None else np.asarray(tc, dtype=float))

    def with_t0(self, t0: float) -> "TimeCostlyProblem":
        """A copy with the switching time fixed at ``t0`` (``t0_range`` None; the checked data shared)."""
        out = copy.copy(self)
        object.__setattr__(out, "t0", v.positive_scalar(t0, "t0"))
        object.__setattr__(out, "t0_range", None)
        return out

    # -- derived data
    @property
    def p(self) -> int:
        """The number of position coordinates."""
        return len(self.position)

    @property
    def selector(self) -> np.ndarray:
        """(p, n) ``C`` with ``y = C x`` (:func:`twostage.linear.position_selector`)."""
        C = np.zeros((self.p, self.system.n))
        C[np.arange(self.p), list(self.position)] = 1.0
        return C

    @property
    def D(self) -> np.ndarray:
        """(n, n) ``C^T S1 C``, the area's shape in the state (``blkdiag(D_p, 0)`` of (4.5) for the thesis)."""
        C = self.selector
        return C.T @ self.area.shape @ C

    @property
    def D_target(self) -> np.ndarray:
        """(n, n) ``C^T S2 C``, the target's shape in the state."""
        C = self.selector
        return C.T @ self.target.shape @ C

    @property
    def p4_structure(self) -> bool:
        """Whether (EP2) has the (P4) form of Section 4.3.2: both ellipsoids centred at the origin (no linear
        terms in the constraints; their shapes may differ)."""
        return self.area.is_centered and self.target.is_centered

    def positions(self, x: Any) -> np.ndarray:
        """``C x`` for one state (n,) or for rows (k, n)."""
        x = np.asarray(x, dtype=float)
        return x[..., list(self.position)]

    def to_dict(self) -> dict:
        """The normalised problem data (``problem_data`` of ``result.json``).

        Returns
        -------
        dict
            ``A``, ``B``, ``Q``, ``R``, ``D_p`` (lists of rows), ``d1``, ``d2`` (None when the areas are not the
            concentric shorthand), ``x0``, ``t0``, ``T``, ``time_cost`` (the polynomial coefficients, or None for
            a callable time cost), ``position`` (the indices), ``area`` and ``target`` (``{shape, radius,
            center}``).
        """
        sysm = self.system
        coeffs = self.time_cost.coefficients
        return {
            "A": sysm.A.tolist(),
            "B": sysm.B.tolist(),
            "Q": np.asarray(self.Q).tolist(),
            "R": np.asarray(self.R).tolist(),
            "D_p": None if self.D_p is None else np.asarray(self.D_p).tolist(),
            "d1": None if self.d1 is None else float(self.d1),
            "d2": None if self.d2 is None else float(self.d2),
            "x0": np.asarray(self.x0).tolist(),
            "t0": float(self.t0),
            "T": float(self.T),
            "time_cost": list(coeffs) if coeffs is not None else None,
            "position": list(self.position),
            "area": self.area.to_dict(),
            "target": self.target.to_dict(),
            **({"t0_range": list(self.t0_range)} if self.t0_range is not None else {}),
            **({"x_ref": np.asarray(self.x_ref).tolist(), "x_ref_form": x_ref_form(self)}
               if self.x_ref is not None else {}),
        }
