"""The denied-area problem of Chapter 5: data, precomputed sets, the nominal plan (EP5) and (P7).

Problem
-------
Discrete dynamics (5.1)/(5.6) ``x_{k+1} = A^D x_k + B^D u_k + w_k`` (ZOH (5.2), ``Q^D = Ts Q``,
``R^D = Ts R``, or a discrete model as given), positions ``y = C x`` (``p = 2`` or ``3``; the thesis's
``x = [x_p; x_v]`` has ``C = [I 0]``), ``D = C^T D_p C``.  The denied area is ``|y|_{D_p} <= d1``, the target
``|y|_{D_p} <= d2`` (``d1 > d2 > 0``), or two ellipsoids with their own shape and centre
(``(y - c)^T S (y - c) <= r^2``, the target inside the area); no measurement is available once the agent
has switched to the inner stage.
``w_k`` lies in a polytope ``W`` (5.7) containing the origin.

What is here
------------
* :class:`DeniedAreaProblem` - the data (accepting the configuration shortcuts of
  :mod:`twostage.values`: ``Q=1``, a flat list for a diagonal, ``W`` as a box half-width), the
  discrete LQ recursions, the propagated sets ``W^o`` / ``W^i`` (position projections), the
  candidate horizons, the residuals of (5.24), (5.41), (5.42), (5.44);
* :meth:`DeniedAreaProblem.nominal_plan` - the nominal plan (EP5) cast into (P4) exactly as (EP2) in
  :mod:`twostage.timecostly` (``M``, ``q`` of (4.36)-(4.37) with ``Xi^D``, ``(A^D)^{N-Ns}``,
  ``Delta^D``) and solved by Algorithm 1 (:func:`twostage.qc2qp.solve_p4`, with certificate);
  the controls (5.5a)-(5.5b);
* :meth:`DeniedAreaProblem.solve_p7` - the inner-stage plan (P7), convex (IPOPT on a convex QCQP);
* the IPOPT options shared by every solve of the chapter (:data:`IPOPT_DEFAULTS`, ...).

Short horizons and dead-beat saturation (deliberate deviations)
---------------------------------------------------------------
* Horizons shorter than the controllability index ``c = DiscreteLQ.min_horizon`` (``c = 2`` for the
  double integrator, so ``Ns = j + 1``): the fixed-endpoint control (5.27) reaches only the affine set
  ``{r : N^T (r - V^T x_j) = 0}`` (``P`` singular); (P-MPC(Ns)) then gets these linear equalities and
  the cost matrices with the pseudo-inverse of ``P`` (exact on that set, see :class:`OuterTerms`).
  Such a horizon is a candidate only if every *position* is still reachable (true for the double
  integrator), so that the position-only feasibility test stays exact; ``problem.horizons`` lists the
  candidates.  (EP5) has a free full-state ``r_Ns`` and is only posed for ``Ns >= c``.
* The fixed-endpoint loop reaches ``r_Ns`` from any state ``c`` or more steps ahead, so ``M_m = 0``
  for ``m >= c`` and ``W^o`` is the same set for every horizon ``h >= c`` (Lemma 5.1 holds with
  equality beyond ``c``; for the thesis example ``W^o = W`` for ``h = 1`` and ``W (+) F_1 W`` for every
  ``h >= 2``).  The position projections of ``W^o`` are exact polygons
  (:class:`twostage.sets.PropagatedSets`) for ``p = 2``; for ``p = 3`` they are built by
  Minkowski sums of the projected terms (:mod:`twostage.denied.perturbation`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from twostage import values as v
from twostage.defaults import DENIED_CONTROLLER, LIMITS
from twostage.denied.layout import _fmt, _selected, discrete_position_indices
from twostage.denied.perturbation import W_VERTICES_LISTED_DIM, _as_polytope, _describe_W, _SetData
from twostage.sets.areas import check_shorthand_size, ellipsoid_areas
from twostage.errors import ConfigError, SolverError
from twostage.config.positions import warn_position
from twostage.linear import DiscreteLQ, discretize_zoh, is_reachable, position_indices
from twostage.qc2qp import P4Result, solve_p4, solve_qc2qp_boundary
from twostage.linear.affine import AffineOuter, steady_state
from twostage.sets import Ellipsoid
from twostage.values import parse_int, parse_matrix, parse_number, parse_vector

__all__ = ["DeniedAreaProblem", "NominalPlan", "P7Result", "OuterTerms", "BACKOFF", "IPOPT_DEFAULTS",
           "IPOPT_WARM", "SQP_DEFAULTS", "discrete_position_indices"]

IPOPT_DEFAULTS: dict[str, Any] = {
    "print_level": 0,
    "sb": "yes",
    "tol": 1e-9,
    "acceptable_tol": 1e-6,
    "max_iter": 500,
}
#: CasADi ``sqpmethod`` options (the alternative NLP solver of :class:`PMPCSolver`): exact Hessian
#: regularised to be positive definite, ``qrqp`` QPs, quiet.
SQP_DEFAULTS: dict[str, Any] = {
    "qpsol": "qrqp",
    "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
    "convexify_strategy": "regularize",
    "max_iter": 100,
    "tol_pr": 1e-9,
    "tol_du": 1e-9,
    "print_header": False,
    "print_iteration": False,
    "print_status": False,
    "print_time": False,
    "error_on_fail": False,
}
#: Extra options of the warm-started instances (not ``warm_start_same_structure``, casadi#3666).
IPOPT_WARM: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    "mu_init": 1e-6,
}
_OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: Relative back-off of the vertex inequalities (5.41), (5.44), (5.24) in the IPOPT problems.
BACKOFF = 1e-7


def _sym(M):
    return 0.5 * (M + M.T)


def _positive(value, name: str) -> float:
    x = parse_number(value, name)
    if not x > 0:
        raise ConfigError(f"{name}: must be positive, got {x:g}")
    return x


def _int(value, name: str, lo: int) -> int:
    """An integer count ``>= lo`` (at most ``LIMITS["steps"]``); ``30.0`` is accepted, ``True`` is not."""
    return parse_int(value, name, minimum=lo, maximum=LIMITS["steps"])


# ============================================================================ results
@dataclass
class NominalPlan:
    """(EP5) for one ``Ns`` and the controls (5.5a)-(5.5b) applied to the noiseless system (5.1).

    ``value`` is the total (P5) cost ``|x0|^2_Xi1 + y^T M y + 2 q^T y``; ``u`` (N, m) and ``x``
    (N+1, n) with ``x[Ns] = r_Ns``, ``x[N] = r_N``.  ``path``: which formulation answered, ``"p4"``
    (:func:`~twostage.qc2qp.solve_p4`, both areas centred at the origin), ``"qc2qp"`` (the general QC2QP,
    :func:`~twostage.qc2qp.solve_qc2qp_boundary`) or ``"fallback"`` (that QC2QP answered by IPOPT).
    """

    Ns: int
    N: int
    r_Ns: np.ndarray
    r_N: np.ndarray
    value: float
    outer_cost: float
    inner_cost: float
    u: np.ndarray
    x: np.ndarray
    p4: P4Result
    path: str = "p4"


@dataclass
class P7Result:
    """(P7) from ``x0i``: ``r_N``, value, controls (5.26) (T, m) and planned states (T+1, n)."""

    r_N: np.ndarray
    value: float
    u: np.ndarray
    x: np.ndarray
    status: str
    iterations: int


@dataclass
class OuterTerms:
    """Outer stage with ``h`` steps to go, from the one-shot recursions (5.4) at ``k = N_o - h``.

    Cost-to-go ``|x|^2_Xi1 + 2 x^T Xi2 r + |r|^2_Xi3`` with ``Xi1 = 1/2 (S + V W V^T)``,
    ``Xi2 = -1/2 V W``, ``Xi3 = 1/2 W`` and ``W = (-P)^+`` (see :mod:`twostage.linear.discrete`).  For
    ``h >= c`` (controllability index) ``P`` is invertible and these are ``DiscreteLQ.outer_cost(h)``.
    For ``h < c`` only the affine set ``{r : N^T (r - V^T x) = 0}`` (``N`` a basis of the null space of
    ``P``) is reachable; on it the formula and the controls (5.27) (pseudo-inverse gains) are exact, so
    (P-MPC(Ns)) with ``Ns - j = h < c`` adds the linear equalities ``N^T (r - V^T x_j) = 0``.
    ``positions_reachable``: every position is reachable in ``h`` steps (rank ``C Y = p`` with ``Y`` a
    basis of the range of ``P``); only then is the position-only feasibility test of (5.41)-(5.44)
    exact for this horizon and only then is ``h`` a candidate.
    """

    h: int
    Xi1: np.ndarray
    Xi2: np.ndarray
    Xi3: np.ndarray
    Vt: np.ndarray          # V_k^T: r - Vt x must lie in range(P)
    N: np.ndarray           # (n, n - rank) null-space basis (empty for h >= c)
    Y: np.ndarray           # (n, rank) range basis
    positions_reachable: bool

    @classmethod
    def build(cls, lq: DiscreteLQ, h: int, C: np.ndarray) -> "OuterTerms":
        n = lq.n
        if not 1 <= h <= lq.N_o:
            raise ConfigError(f"h: must be in [1, {lq.N_o}], got {h}")
        k = lq.N_o - h
        rank = int(lq.P_rank[k])
        w, U = np.linalg.eigh(_sym(-lq.P[k]))
        Y, Nb = U[:, n - rank:], U[:, : n - rank]
        if rank == n:
            oc = lq.outer_cost(h)
            X1, X2, X3 = oc.Xi1, oc.Xi2, oc.Xi3
            Y, Nb = np.eye(n), np.zeros((n, 0))
        else:
            Wp = _sym((Y / w[n - rank:]) @ Y.T)
            S, V = lq.S[k], lq.V[k]
            X1, X2, X3 = _sym(0.5 * (S + V @ Wp @ V.T)), -0.5 * V @ Wp, _sym(0.5 * Wp)
        reach = bool(np.linalg.matrix_rank(C @ Y, tol=1e-9 * max(1.0, float(np.abs(C @ Y).max(initial=0.0)))) == C.shape[0])
        return cls(h, X1, X2, X3, lq.V[k].T.copy(), Nb, Y, reach)

    def reach_residual(self, x, r) -> np.ndarray:
        """``N^T (r - V^T x)`` (empty when every state is reachable)."""
        return self.N.T @ (np.asarray(r, float) - self.Vt @ np.asarray(x, float))


# ============================================================================ the problem
def _controllability_index(Ad: np.ndarray, Bd: np.ndarray) -> int | None:
    """The smallest ``k`` with ``rank [Bd, Ad Bd, ..., Ad^(k-1) Bd] = n`` (None: not reachable)."""
    n = Ad.shape[0]
    K, block = np.zeros((n, 0)), Bd
    for k in range(1, n + 1):
        K = np.hstack([K, block])
        if np.linalg.matrix_rank(K) == n:
            return k
        block = Ad @ block
    return None


@dataclass(eq=False, repr=False, kw_only=True)
class DeniedAreaProblem:
    """Problem data of Chapter 5 and everything precomputed once.

    The values are read like the keys of a ``denied_area`` configuration (:mod:`twostage.values`):
    a matrix is a list of rows, a number ``s`` (``s I``) or a flat list (a diagonal), so
    ``Q=1, R=1, D_p=1`` is the thesis example's weighting.  Errors are :class:`twostage.ConfigError`
    with a one-line message starting with the argument's name.  Every argument is a keyword (give only
    those used: ``DeniedAreaProblem(Ad=..., Bd=..., Ts=..., Qd=..., Rd=..., area=..., target=..., x0=...,
    W=...)``); ``Ts``, ``x0`` and ``W`` are required.

    Parameters
    ----------
    A, B : array_like or None
        Continuous ``(n, n)``, ``(n, m)``, discretised by the zero-order hold (5.2); None (both) when the
        discrete ``Ad, Bd`` are given.  The positions are ``y = C x`` (see ``position``).
    Ts : float
        Sampling time (of the zero-order hold, or of the given discrete model).
    Q, R : matrix or None
        ``Q`` (n, n) PSD, ``R`` (m, m) PD: ``Q^D = Ts Q``, ``R^D = Ts R``; None (both) when ``Qd, Rd``
        are given.
    D_p : matrix or None
        (p, p) PD shape of both areas of the concentric shorthand; ``D = C^T D_p C`` (``blkdiag(D_p, 0)``).
    d1, d2 : float or None
        Radii of the shorthand's denied area and target, ``d1 > d2 > 0``.  None (all three) when ``area``
        and ``target`` are given.
    x0 : array_like
        (n,) initial state, outside the denied area (``|C x0 - c_1|_{S_1} > d1``).
    W : Polytope, number, list, (G, g) or mapping
        The perturbation polytope (5.7), containing the origin: a
        :class:`twostage.sets.Polytope`; a box half-width (one number, or ``n`` numbers); a
        (k, n) vertex array; ``(G, g)``; or ``{"box": ..}`` / ``{"vertices": ..}`` /
        ``{"G": .., "g": ..}`` as in the ``perturbation`` section of a configuration.
    Ns_max : int
        Largest switching time (>= the controllability index); default
        ``twostage.defaults.DENIED_CONTROLLER["Ns_max"]``.
    inner_steps : int
        ``N - Ns``, the open-loop inner-stage steps; default ``DENIED_CONTROLLER["inner_steps"]``.
    feas_tol : float
        Absolute tolerance (position units) of the own constraint checks.
    Ad, Bd : array_like, optional
        A discrete model ``x_{k+1} = Ad x_k + Bd u_k + w_k`` used as given (no zero-order hold),
        instead of ``A, B`` (which are then None).
    Qd, Rd : matrix, optional
        The discrete weights ``Q^D`` (n, n) PSD and ``R^D`` (m, m) PD used as given, instead of ``Q, R``
        (which are then None).
    position : sequence of int, optional
        Indices of the ``p in {2, 3}`` position coordinates in ``x`` (``y = C x``).  Omitted, they are inferred
        only for the thesis's kinematic form (``n = 2p``, ``x_p' = x_v``: :func:`twostage.linear.position_indices`;
        a discrete model: its exact ZOH, :func:`discrete_position_indices`), otherwise a ConfigError asks for them.
    area, target : Ellipsoid or mapping ``{shape, radius, center}``, optional
        The denied area ``{y : (y - c_1)^T S_1 (y - c_1) <= r_1^2}`` and the target (inside the area, checked
        exactly by :meth:`twostage.sets.Ellipsoid.containment`), instead of ``D_p, d1, d2``.
    x_ref : array_like, optional
        (n,) reference state of the outer stage's cost: ``|x_k - x_ref|^2_{Q^D}`` instead of ``|x_k|^2_{Q^D}``
        wherever ``Q^D`` enters ((EP5), (P-MPC(Ns)), (P8), the feedback (5.27), the realised cost); default the
        origin (``None`` or zero: the thesis's problem, bit for bit).  Any state: with the discrete steady state
        ``(x_s, u_s)`` nearest ``x_ref`` (multiplier ``mu``, cost rate ``c_s``;
        :func:`twostage.linear.affine.steady_state`) the outer value over ``h`` steps is exactly
        ``V0(x - x_s, r - x_s) - mu^T (r - x) + h c_s`` and the feedback ``u = u_s - H (x - x_s) - L (r - x_s)``.
        Answered by IPOPT (``solver: ipopt``) and the nominal controller; the batched solver refuses it.

    Attributes
    ----------
    position, C : the position indices and the (p, n) selector.
    area, target : the two :class:`~twostage.sets.Ellipsoid` (also for the shorthand).
    D_p, d1, d2 : the area's shape and radius and the target's radius (always set; :meth:`to_dict` reports
        them only for the concentric shorthand).
    concentric : both centred at the origin with one shape (the thesis's layout).

    Notes
    -----
    Precomputed: ``lq`` (:class:`DiscreteLQ` with ``N_o = Ns_max``), ``Ad, Bd, QD, RD``, ``c``
    (controllability index = smallest candidate horizon), ``horizons`` (the candidate horizons
    ``Ns - j``), ``sets`` (lifted maps ``M_m`` and position vertices of ``W^o`` for horizons
    1..Ns_max and of ``W^i`` for ``inner_steps``), ``Delta``, ``Delta_inv`` and
    ``A_inner = (A^D)^{inner_steps}``.  :meth:`to_dict` gives the normalised data (``problem_data``
    of ``result.json``).
    """

    A: Any = None
    B: Any = None
    Ts: float = None
    Q: Any = None
    R: Any = None
    D_p: Any = None
    d1: float = None
    d2: float = None
    x0: Any = None
    W: Any = None
    Ns_max: int = DENIED_CONTROLLER["Ns_max"]
    inner_steps: int = DENIED_CONTROLLER["inner_steps"]
    feas_tol: float = 1e-6
    Ad: Any = None
    Bd: Any = None
    Qd: Any = None
    Rd: Any = None
    position: Any = None
    area: Any = None
    target: Any = None
    x_ref: Any = None

    def __post_init__(self) -> None:
        for name in ("Ts", "x0", "W"):
            if getattr(self, name) is None:
                raise ConfigError(f"{name}: missing required argument")
        discrete = self.Ad is not None or self.Bd is not None
        a, b = ("Ad", "Bd") if discrete else ("A", "B")
        if discrete and (self.A is not None or self.B is not None):
            raise ConfigError("Ad: give either the continuous A, B or the discrete Ad, Bd, not both")
        if discrete and (self.Ad is None or self.Bd is None):
            raise ConfigError(f"{'Bd' if self.Bd is None else 'Ad'}: the discrete model needs both Ad and Bd")
        A = v.matrix(self.Ad if discrete else self.A, a)
        if A.shape[0] != A.shape[1]:
            raise ConfigError(f"{a}: must be square, got shape {A.shape}")
        n = A.shape[0]
        B = v.matrix(self.Bd if discrete else self.B, b)
        if B.shape[0] != n:
            raise ConfigError(f"{b}: expected {n} rows to match {a}, got {B.shape[0]}")
        m = B.shape[1]
        Ts = _positive(self.Ts, "Ts")
        if not is_reachable(A, B):
            raise ConfigError(f"{a}, {b}: the pair must be reachable (Assumption 4.1)")
        explicit = self.position is not None
        if not explicit and n not in (4, 6):
            raise ConfigError(f"{a}: state dimension must be 2p with p = 2 or 3, got {n} (or give position: the "
                              "indices of the 2 or 3 position coordinates in x)")
        with np.errstate(all="ignore"):
            position = (discrete_position_indices(A, B, Ts, self.position) if discrete
                        else position_indices(A, B, self.position))
        if explicit:        # velocities given as positions of a kinematic-form model: a warning
            warn_position(A, B, position, Ts=Ts, discrete=discrete, stacklevel=4)
        p = len(position)
        if p not in (2, 3):
            raise ConfigError(f"position: the denied area needs p = 2 or 3 position coordinates, got {p} indices")
        weights_d = self.Qd is not None or self.Rd is not None
        q, r = ("Qd", "Rd") if weights_d else ("Q", "R")
        if weights_d and (self.Q is not None or self.R is not None):
            raise ConfigError("Qd: give either the weights Q, R or the discrete Qd, Rd, not both")
        if weights_d and (self.Qd is None or self.Rd is None):
            raise ConfigError(f"{'Rd' if self.Rd is None else 'Qd'}: the discrete weights need both Qd and Rd")
        Q = v.positive_semidefinite(parse_matrix(self.Qd if weights_d else self.Q, q, (n, n),
                                                 what=f" (n = {n} states)"), q)
        R = v.positive_definite(parse_matrix(self.Rd if weights_d else self.R, r, (m, m),
                                             what=f" (m = {m} inputs)"), r)
        area, target, shorthand = self._areas(p, explicit)
        x0 = parse_vector(self.x0, "x0", n, what=f" (n = {n} states)")
        y0 = x0[list(position)]
        with np.errstate(over="ignore", invalid="ignore"):
            level = float(area.value(y0))
        if not level > area.radius ** 2:            # NaN-safe
            if shorthand:
                raise ConfigError("x0: must lie outside the denied area (|x0_p|_D_p > d1)")
            raise ConfigError(f"x0: must lie outside the denied area (its position {_fmt(y0)} has |y - area.center|_S "
                              f"= {math.sqrt(max(level, 0.0)):.4g} <= area.radius = {area.radius:g})")
        Ns_max = _int(self.Ns_max, "Ns_max", 1)
        inner_steps = _int(self.inner_steps, "inner_steps", 1)
        self.feas_tol = _positive(self.feas_tol, "feas_tol")
        W = _as_polytope(self.W, n)
        self.discrete_model, self.discrete_weights = discrete, weights_d
        self.A, self.B = (None, None) if discrete else (A, B)
        self.Q, self.R = (None, None) if weights_d else (Q, R)
        self.Ts, self.x0, self.W = Ts, x0, W
        self.position, self.area, self.target = tuple(int(i) for i in position), area, target
        # the area's shape and radius and the target's radius (also for ellipsoids given with their own
        # centres; to_dict reports D_p, d1, d2 only for the concentric shorthand)
        self.D_p, self.d1, self.d2 = np.array(area.shape), float(area.radius), float(target.radius)
        self.concentric = bool(area.is_centered and target.is_centered
                               and np.array_equal(area.shape, target.shape))
        self.Ns_max, self.inner_steps = Ns_max, inner_steps
        self.n, self.m, self.p = n, m, p

        try:
            with np.errstate(over="ignore", invalid="ignore"):
                Ad, Bd = (A, B) if discrete else discretize_zoh(A, B, Ts)
                QD, RD = (Q, R) if weights_d else (Ts * Q, Ts * R)
                self.lq = DiscreteLQ(Ad, Bd, QD, RD, Ns_max)
                self.lq.Ts = Ts
        except (SolverError, np.linalg.LinAlgError, ConfigError, ValueError) as exc:  # e.g. huge unstable A
            if discrete:
                radius = float(np.max(np.abs(np.linalg.eigvals(A)))) if np.all(np.isfinite(A)) else math.inf
                size = f"max |eig(Ad)| = {radius:.3g}: the model is too unstable for this horizon"
            else:
                radius = float(np.max(np.abs(np.linalg.eigvals(A)))) * Ts if np.all(np.isfinite(A)) else math.inf
                size = (f"max |eig(A)| Ts = {radius:.3g}: the model is too fast or unstable for this sampling "
                        "time and horizon")
            raise ConfigError(f"{a}, {b}: the discrete LQ recursions (5.4) fail numerically over Ns_max = {Ns_max} "
                              f"steps ({' '.join(str(exc).split())}); {size}") from None
        self.Ad, self.Bd, self.QD, self.RD = self.lq.Ad, self.lq.Bd, self.lq.QD, self.lq.RD
        x_ref = None if self.x_ref is None else parse_vector(self.x_ref, "x_ref", n, what=f" (n = {n} states)")
        self.x_ref = x_ref if x_ref is not None and np.any(x_ref) else None
        #: the discrete steady state of the reference state (None without one): the affine outer stage
        self.steady = (None if self.x_ref is None else
                       steady_state(self.Ad, self.Bd, self.QD, self.RD, self.x_ref, discrete=True))
        c = self.lq.min_horizon
        if c is None:       # no invertible P within Ns_max steps: the index of (Ad, Bd) from the Krylov ranks
            c = _controllability_index(self.Ad, self.Bd)
            why = f"no horizon of at most {Ns_max} step{'s' if Ns_max != 1 else ''} has an invertible P of (5.4)"
            need = f"at least the controllability index {c}" if c is not None and c > Ns_max else "larger"
            raise ConfigError(f"Ns_max: must be {need} ({why}), got {Ns_max}")
        if Ns_max < c:
            raise ConfigError(f"Ns_max: must be at least the controllability index {c}, got {Ns_max}")
        if inner_steps < c:
            raise ConfigError(f"inner_steps: must be at least the controllability index {c} (Delta^D singular)")
        self.c = int(c)
        self._outer_terms: dict[int, "OuterTerms"] = {}
        # candidate horizons: h >= c, and shorter ones whose reachable switching states still cover
        # every position (rank C [B, AB, .., A^{h-1} B] = p), see OuterTerms
        self.D = _selected(area.shape, self.position, n)                 # C^T S_1 C (blkdiag(D_p, 0))
        self.D_target = _selected(target.shape, self.position, n)        # C^T S_2 C
        self.Delta = self.lq.delta(inner_steps)
        self.Delta_inv = _sym(np.linalg.inv(self.Delta))
        self.A_inner = np.linalg.matrix_power(self.Ad, inner_steps)
        with np.errstate(over="ignore", invalid="ignore"):
            self.sets = _SetData(self.lq, W, Ns_max, inner_steps, self.position)
        if not (np.all(np.isfinite(self.sets.inner_vertices))
                and all(np.all(np.isfinite(V)) for V in self.sets.outer_vertices)):
            raise ConfigError(f"W: too large: the propagated sets W^o, W^i overflow (max |w_i| = "
                              f"{float(np.max(np.abs(np.concatenate(W.interval_hull())))):.3g})")
        self.C = self.sets.C
        self.horizons = [h for h in range(1, Ns_max + 1) if h >= self.c or self.outer_terms(h).positions_reachable]
        # (5.24) must be satisfiable: the PSTS position set fits in the target
        rad = self._min_enclosing_radius(self.sets.inner_vertices)
        d2, r2 = self.d2, ("d2" if shorthand else "target.radius")
        if not rad <= d2 * (1 - 1e-9):           # NaN-safe
            raise ConfigError(f"W: the predicted set of terminal states (5.14) does not fit in the target "
                              f"(needs radius {rad:.4g} > {r2} = {d2:g}, too large by {rad - d2:.3g} = "
                              f"{100 * (rad - d2) / d2:.3g}% of {r2}); (P7) is infeasible")
        self._nominal_cache: dict[int, NominalPlan] = {}
        self._p7 = None

    def _areas(self, p: int, explicit: bool) -> tuple[Ellipsoid, Ellipsoid, bool]:
        """``(area, target, shorthand)`` from the ellipsoids or from the concentric ``D_p, d1, d2``."""
        shorthand = [k for k in ("D_p", "d1", "d2") if getattr(self, k) is not None]
        if self.area is not None or self.target is not None:
            area, target = ellipsoid_areas(self.area, self.target, shorthand, p, explicit)
            return area, target, False
        missing = [k for k in ("D_p", "d1", "d2") if getattr(self, k) is None]
        if missing:
            raise ConfigError(f"{missing[0]}: missing (give D_p, d1, d2, or area and target)")
        check_shorthand_size(self.D_p, p, explicit)
        D_p = v.positive_definite(parse_matrix(self.D_p, "D_p", (p, p), what=f" (p = {p} position coordinates)"),
                                  "D_p")
        d1 = _positive(self.d1, "d1")
        d2 = _positive(self.d2, "d2")
        if not d1 > d2:
            raise ConfigError(f"d2: must be smaller than d1 = {d1} (target inside the denied area), got {d2}")
        if not math.isfinite(d1 * d1):
            raise ConfigError(f"d1: too large (d1^2 overflows), got {d1:g}")
        return Ellipsoid(D_p, d1, name="area"), Ellipsoid(D_p, d2, name="target"), True

    # ------------------------------------------------------------------ pickling (solvers are rebuilt)
    def __getstate__(self):
        d = dict(self.__dict__)
        d["_p7"] = None
        return d

    # ------------------------------------------------------------------ views
    def __repr__(self) -> str:
        from twostage.reprs import ellipsoid_text, problem_repr
        return problem_repr("DeniedAreaProblem", n=self.n, m=self.m, p=self.p, position=self.position, Ts=self.Ts,
                            model="discrete (as given)" if self.discrete_model else None,
                            area=ellipsoid_text(self.area), target=ellipsoid_text(self.target), x0=self.x0,
                            W=_describe_W(self.W), Ns_max=self.Ns_max, inner_steps=self.inner_steps)

    def to_dict(self) -> dict:
        """The normalised problem data (``problem_data`` of ``result.json``), JSON-able lists.

        Returns
        -------
        dict
            ``A, B`` (None for a discrete model), ``Ts``, ``Ad, Bd`` (the discrete model: the ZOH (5.2)
            of ``A, B``, or as given), ``Q, R`` (None when ``Qd, Rd`` were given: then ``Qd, Rd``),
            ``D_p, d1, d2`` (None unless the areas are the concentric shorthand), ``x0``, ``W`` (``G``,
            ``g``, ``vertices`` and ``box`` = ``{lower, upper}`` or None), ``Ns_max``, ``inner_steps``,
            ``controllability_index``, ``horizons`` (candidate horizons), ``n, m, p``,
            ``psts_vertices`` (position vertices of ``W^i``), ``position`` (the indices of ``y = C x``) and
            ``area``, ``target`` (``{shape, radius, center}``).
        """
        G, g = self.W.H
        box = self.W.box_bounds
        # the vertex list of a box has 2^n rows: above 2^W_VERTICES_LISTED_DIM only their number is recorded
        few = self.W.num_vertices <= 2 ** W_VERTICES_LISTED_DIM
        W = {"G": np.asarray(G).tolist(), "g": np.asarray(g).tolist(),
             "vertices": np.asarray(self.W.vertices).tolist() if few else None,
             "box": None if box is None else {"lower": box[0].tolist(), "upper": box[1].tolist()}}
        if not few:
            W["num_vertices"] = int(self.W.num_vertices)
        d = {
            "A": None if self.A is None else self.A.tolist(),
            "B": None if self.B is None else self.B.tolist(),
            "Ts": float(self.Ts),
            "Ad": self.Ad.tolist(),
            "Bd": self.Bd.tolist(),
            "Q": None if self.Q is None else np.asarray(self.Q).tolist(),
            "R": None if self.R is None else np.asarray(self.R).tolist(),
            "D_p": np.asarray(self.D_p).tolist() if self.concentric else None,
            "d1": float(self.d1) if self.concentric else None,
            "d2": float(self.d2) if self.concentric else None,
            "x0": np.asarray(self.x0).tolist(),
            "W": W,
            "Ns_max": int(self.Ns_max),
            "inner_steps": int(self.inner_steps),
            "controllability_index": int(self.c),
            "horizons": [int(h) for h in self.horizons],
            "n": int(self.n),
            "m": int(self.m),
            "p": int(self.p),
            "psts_vertices": np.asarray(self.inner_vertices).tolist(),
            "position": list(self.position),
            "area": self.area.to_dict(),
            "target": self.target.to_dict(),
        }
        if self.x_ref is not None:
            d["x_ref"] = self.x_ref.tolist()
        if self.discrete_weights:                 # the weights as given (Q, R are None)
            d["Qd"], d["Rd"] = self.QD.tolist(), self.RD.tolist()
        return d

    # ------------------------------------------------------------------ small helpers
    def _min_enclosing_radius(self, V: np.ndarray) -> float:
        """``min_c max_k |c + v_k|_{S_2}`` (target shape; convex; Nelder-Mead on a convex function)."""
        Lc = np.linalg.cholesky(self.target.shape)
        f = lambda c: float(np.max(np.linalg.norm((c + V) @ Lc, axis=1)))
        best = minimize(f, -V.mean(axis=0), method="Nelder-Mead",
                        options=dict(xatol=1e-12, fatol=1e-14, maxiter=20000))
        return float(best.fun)

    def d_norm(self, x) -> float:
        """``|C x - c_1|_{S_1}``, the denied area's norm of the position (``|x_p|_{D_p}`` for the thesis);
        the state lies outside the area iff it exceeds ``d1`` (the area's radius)."""
        d = self.positions(x) - self.area.center
        return float(np.sqrt(d @ self.area.shape @ d))

    def target_norm(self, x) -> float:
        """``|C x - c_2|_{S_2}``, the target's norm of the position; inside the target iff ``<= d2``."""
        d = self.positions(x) - self.target.center
        return float(np.sqrt(d @ self.target.shape @ d))

    def positions(self, x) -> np.ndarray:
        """``C x``: the position coordinates of one state (n,) or of rows (k, n)."""
        return np.asarray(x, dtype=float)[..., list(self.position)]

    @property
    def selector(self) -> np.ndarray:
        """(p, n) ``C`` with ``y = C x``."""
        return self.C

    @property
    def p4_structure(self) -> bool:
        """Whether (EP5) has the (P4) form (Section 4.3.2): area and target centred at the origin (their
        shapes may differ); otherwise it is a general QC2QP (:func:`twostage.qc2qp.solve_qc2qp_boundary`)."""
        return bool(self.area.is_centered and self.target.is_centered)

    def outer_vertices(self, h: int) -> np.ndarray:
        """Exact vertices (k, p) of the position projection of ``W^o`` for horizon ``h = Ns - j``."""
        return self.sets.outer_vertices[h]

    @property
    def inner_vertices(self) -> np.ndarray:
        """Exact vertices (k, p) of the position projection of ``W^i`` (``inner_steps``)."""
        return self.sets.inner_vertices

    def gains_at(self, steps_to_go: int) -> tuple[np.ndarray, np.ndarray]:
        """``(H, L)`` of (5.28) for a step with ``steps_to_go = Ns - k`` left."""
        k = self.lq.N_o - int(steps_to_go)
        return self.lq.H[k], self.lq.L[k]

    def outer_control(self, x, steps_to_go: int, r_Ns) -> np.ndarray:
        """(5.27)/(5.59): ``u = -H_{k[Ns]} x - L_{k[Ns]} r_Ns`` with ``Ns - k = steps_to_go`` (with ``x_ref``: about
        the steady state, ``u_s - H (x - x_s) - L (r_Ns - x_s)``)."""
        H, L = self.gains_at(steps_to_go)
        if self.steady is not None:
            xs = self.steady.x
            return self.steady.u - H @ (np.asarray(x, dtype=float) - xs) - L @ (np.asarray(r_Ns, dtype=float) - xs)
        return -H @ np.asarray(x, dtype=float) - L @ np.asarray(r_Ns, dtype=float)

    def outer_trajectory(self, x, h: int, r_Ns) -> np.ndarray:
        """Planned (noiseless) states (h+1, n) under (5.27) from ``x`` with ``h`` steps to ``r_Ns``."""
        X = np.empty((h + 1, self.n))
        X[0] = x
        for i in range(h):
            X[i + 1] = self.Ad @ X[i] + self.Bd @ self.outer_control(X[i], h - i, r_Ns)
        return X

    def inner_controls(self, x0i, r_N) -> tuple[np.ndarray, np.ndarray]:
        """(5.26)/(5.8b) open-loop controls (T, m) from ``x0i`` to ``r_N`` and the noiseless states."""
        return self.lq.inner_controls(self.inner_steps, np.asarray(x0i, float), np.asarray(r_N, float))

    def outer_terms(self, h: int) -> "OuterTerms":
        """Cost matrices and reachable set of the outer stage with ``h`` steps to go (see :class:`OuterTerms`)."""
        h = int(h)
        if h not in self._outer_terms:
            self._outer_terms[h] = OuterTerms.build(self.lq, h, self.C)
        return self._outer_terms[h]

    def outer_affine(self, x, h: int, oc=None) -> AffineOuter | None:
        """The outer value from ``x`` over ``h`` steps with the reference state as ``r^T Xi3 r + 2 lin^T r + const``
        (:class:`~twostage.linear.affine.AffineOuter`; ``oc`` the cost terms, default :meth:`outer_terms`);
        None without ``x_ref``."""
        if self.steady is None:
            return None
        return AffineOuter(self.outer_terms(h) if oc is None else oc, self.steady, np.asarray(x, float), h)

    def outer_cost_value(self, x, h: int, r_Ns) -> float:
        oc = self.outer_terms(h)
        x = np.asarray(x, float)
        r = np.asarray(r_Ns, float)
        if self.steady is not None:
            return self.outer_affine(x, h, oc).cost(r)
        return float(x @ oc.Xi1 @ x + 2 * x @ oc.Xi2 @ r + r @ oc.Xi3 @ r)

    def inner_cost_value(self, x0i, r_N) -> float:
        e = self.A_inner @ np.asarray(x0i, float) - np.asarray(r_N, float)
        return 0.5 * float(e @ self.Delta_inv @ e)

    def realized_cost(self, x: np.ndarray, u: np.ndarray, switch_step: int) -> float:
        """The (P5) cost of a realised trajectory.

        ``1/2 sum_{k<Ns} (|u_k|^2_{R^D} + |x_k - x_ref|^2_{Q^D}) + 1/2 sum_{k>=Ns} |u_k|^2_{R^D}``.

        Parameters
        ----------
        x : (N+1, n) array
            The states.
        u : (N, m) array
            The controls.
        switch_step : int
            ``Ns``.

        Returns
        -------
        float
        """
        s = int(switch_step)
        if self.x_ref is not None:
            x = np.asarray(x, float) - self.x_ref
        outer = sum(u[k] @ self.RD @ u[k] + x[k] @ self.QD @ x[k] for k in range(s))
        inner = sum(u[k] @ self.RD @ u[k] for k in range(s, len(u)))
        return 0.5 * float(outer + inner)

    # ------------------------------------------------------------------ (EP5)
    def ep5_data(self, Ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``M, q, Gamma1, Gamma2`` of (P4) for (EP5) with switching time ``Ns`` (cf. (4.36)-(4.37))."""
        n = self.n
        oc = self.lq.outer_cost(Ns)
        Ap, Dinv = self.A_inner, self.Delta_inv
        M1 = oc.Xi3 + 0.5 * Ap.T @ Dinv @ Ap
        M2 = -0.5 * Ap.T @ Dinv
        M3 = 0.5 * Dinv
        M = _sym(np.block([[M1, M2], [M2.T, M3]]))
        aff = self.outer_affine(self.x0, Ns, oc)
        q = np.concatenate([oc.Xi2.T @ self.x0 if aff is None else aff.lin, np.zeros(n)])
        Z = np.zeros((n, n))
        G1 = np.block([[self.D, Z], [Z, Z]])
        G2 = np.block([[Z, Z], [Z, self.D_target]])
        return M, q, G1, G2

    def ep5_qc2qp(self, Ns: int) -> tuple:
        """(EP5) as a general QC2QP in ``y = [r_Ns; r_N]`` (the areas with their own centres and shapes).

        ``q0(y) = y^T M y + 2 q^T y`` (:meth:`ep5_data`), ``q1(y) = (C r_Ns - c1)^T S1 (C r_Ns - c1) - r1^2 = 0``,
        ``q2(y) = (C r_N - c2)^T S2 (C r_N - c2) - r2^2 <= 0``.

        Returns
        -------
        tuple
            ``(M, q, Q1, b1, c1, Q2, b2, c2)``, the arguments of :func:`twostage.qc2qp.solve_qc2qp_boundary`.
        """
        M, q, _, _ = self.ep5_data(Ns)
        Z = np.zeros_like(self.C)
        Q1, b1, c1 = self.area.quadratic(np.hstack([self.C, Z]))
        Q2, b2, c2 = self.target.quadratic(np.hstack([Z, self.C]))
        return M, q, Q1, b1, c1, Q2, b2, c2

    def nominal_plan(self, Ns: int) -> NominalPlan:
        """The nominal plan: (EP5) by Algorithm 1 for switching time ``Ns`` and the controls (5.5).

        Parameters
        ----------
        Ns : int
            The switching time, ``c <= Ns <= Ns_max`` (``N = Ns + inner_steps``).

        Returns
        -------
        NominalPlan
            The switching and terminal states, the costs, the noiseless controls and states and the
            (P4) certificate (cached per ``Ns``).
        """
        Ns = _int(Ns, "Ns", self.c)
        if Ns > self.Ns_max:
            raise ConfigError(f"Ns: must be <= Ns_max = {self.Ns_max}, got {Ns}")
        if Ns in self._nominal_cache:
            return self._nominal_cache[Ns]
        if self.p4_structure:
            M, q, G1, G2 = self.ep5_data(Ns)
            res = solve_p4(M, q, G1, G2, self.d1, self.d2)
            path = "p4"
        else:
            res = solve_qc2qp_boundary(*self.ep5_qc2qp(Ns), scales=(self.d1 ** 2, self.d2 ** 2))
            path = "fallback" if res.method == "nlp_fallback" else "qc2qp"
        n = self.n
        r_Ns, r_N = res.y[:n].copy(), res.y[n:].copy()
        if self.steady is None:
            uo, xo = self.lq.outer_controls(self.x0, Ns, r_Ns)
        else:                                   # the feedback (5.27) about the steady state
            xo = self.outer_trajectory(self.x0, Ns, r_Ns)
            uo = np.array([self.outer_control(xo[k], Ns - k, r_Ns) for k in range(Ns)])
        ui, xi = self.inner_controls(xo[-1], r_N)
        outer = self.outer_cost_value(self.x0, Ns, r_Ns)
        inner = self.inner_cost_value(r_Ns, r_N)
        const = (float(self.x0 @ self.lq.outer_cost(Ns).Xi1 @ self.x0) if self.steady is None
                 else self.outer_affine(self.x0, Ns, self.lq.outer_cost(Ns)).const)
        plan = NominalPlan(Ns, Ns + self.inner_steps, r_Ns, r_N, float(const + res.value),
                           outer, inner, np.vstack([uo, ui]), np.vstack([xo, xi[1:]]), res, path)
        self._nominal_cache[Ns] = plan
        return plan

    def best_nominal_plan(self) -> NominalPlan:
        """The nominal plan of the ``Ns in [c, Ns_max]`` with the smallest total cost.

        Returns
        -------
        NominalPlan
        """
        plans = [self.nominal_plan(Ns) for Ns in range(self.c, self.Ns_max + 1)]
        return min(plans, key=lambda pl: pl.value)

    # ------------------------------------------------------------------ (P7)
    def _p7_solver(self):
        if self._p7 is None:
            import casadi as ca
            n, p = self.n, self.p
            rN = ca.SX.sym("rN", n)
            a = ca.SX.sym("a", n)
            e = a - rN
            f = 0.5 * ca.mtimes([e.T, ca.DM(self.Delta_inv), e])
            Dp = ca.DM(self.target.shape)
            pos = rN[list(self.position)] if self.position != tuple(range(p)) else rN[:p]
            shift = -self.target.center if not self.target.is_centered else None
            g = []
            for vk in self.inner_vertices:
                y = pos + ca.DM(vk if shift is None else vk + shift)
                g.append(self.d2 ** 2 - ca.mtimes([y.T, Dp, y]))
            S = ca.nlpsol("p7", "ipopt", {"x": rN, "p": a, "f": f, "g": ca.vertcat(*g)},
                          {"ipopt": dict(IPOPT_DEFAULTS), "print_time": False})
            self._p7 = (S, len(g))
        return self._p7

    def solve_p7(self, x0i) -> P7Result:
        """The inner-stage plan (P7) from the inner-stage initial state ``x0i`` (convex) and its controls (5.26).

        Parameters
        ----------
        x0i : array_like
            (n,) the state at the switch.

        Returns
        -------
        P7Result
            ``r_N``, the value, the controls (T, m) and planned states (T+1, n).

        Raises
        ------
        twostage.SolverError
            If IPOPT returns a point that violates (5.24) (never accepted).
        """
        x0i = v.vector(x0i, "x0i", self.n)
        S, ng = self._p7_solver()
        a = self.A_inner @ x0i
        # start at the target centre with the velocity of the unconstrained optimum
        z0 = a.copy()
        z0[list(self.position)] = self.target.center - self.inner_vertices.mean(axis=0)
        out = S(x0=z0, p=a, lbg=BACKOFF * self.d2 ** 2, ubg=np.inf)
        st = S.stats()
        r_N = np.array(out["x"]).ravel()
        viol = float(np.max(-self.psts_residuals(r_N), initial=0.0)) if np.all(np.isfinite(r_N)) else math.inf
        if not viol <= self.feas_tol:  # NaN-safe: a non-finite point is never accepted
            what = f"violation {viol:.3g}" if math.isfinite(viol) else "a non-finite point"
            raise SolverError(f"(P7): IPOPT returned {st['return_status']} with {what}")
        u, x = self.inner_controls(x0i, r_N)
        return P7Result(r_N, self.inner_cost_value(x0i, r_N), u, x, st["return_status"], int(st["iter_count"]))

    # ------------------------------------------------------------------ residuals (own checks)
    def psts_residuals(self, r_N) -> np.ndarray:
        """(5.24) in distance units: ``d2 - |C r_N + v_k - c_2|_{S_2}`` over the PSTS vertices (>= 0 feasible)."""
        Lc = np.linalg.cholesky(self.target.shape)
        P = self.positions(r_N) + self.inner_vertices - self.target.center
        return self.d2 - np.linalg.norm(P @ Lc, axis=1)

    def psss_residuals(self, h: int, x_j, r_Ns, r_s, *, ball: bool = True) -> dict[str, np.ndarray]:
        """(5.41), (5.42), (5.44) in distance units (>= 0 / == 0 feasible) over the exact vertices.

        With the area ``(y - c_1)^T S_1 (y - c_1) <= d1^2`` (``c_1 = 0``, ``S_1 = D_p`` for the thesis) and the
        boundary point ``r_s`` (a position): ``sep``: ``(C r_Ns + v_k - r_s)^T S_1 (r_s - c_1) / |S_1 (r_s - c_1)|``;
        ``sphere``: ``|r_s - c_1|_{S_1} - d1``; ``ball``: ``|C x_j - c_1| - |C r_Ns + v_k - c_1|``.
        """
        V = self.outer_vertices(h)
        c1 = self.area.center
        c = self.positions(r_Ns)
        s = np.asarray(r_s, float)[: self.p]
        e = s - c1
        nvec = self.D_p @ e
        nn = max(float(np.linalg.norm(nvec)), 1e-300)
        out = {"sep": ((c + V - s) @ nvec) / nn,
               "sphere": np.array([float(np.sqrt(max(e @ self.D_p @ e, 0.0))) - self.d1])}
        if ball:
            rho = float(np.linalg.norm(self.positions(x_j) - c1))
            out["ball"] = rho - np.linalg.norm(c + V - c1, axis=1)
        return out

