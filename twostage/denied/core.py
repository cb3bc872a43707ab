"""Target reaching inside a denied area (Chapter 5): nominal plan (EP5), robust plan (P8), robust MPC.

Problem
-------
Discrete dynamics (5.1)/(5.6) ``x_{k+1} = A^D x_k + B^D u_k + w_k`` (ZOH (5.2), ``Q^D = Ts Q``,
``R^D = Ts R``), state ``x = [x_p; x_v]`` with the ``p``-dimensional position first (``p = 2`` or ``3``),
``D = blkdiag(D_p, 0)``.  The denied area is ``|x_p|_{D_p} <= d1``, the target ``|x_p|_{D_p} <= d2``
(``d1 > d2 > 0``); no measurement is available once the agent has switched to the inner stage.
``w_k`` lies in a polytope ``W`` (5.7) containing the origin.

What is implemented
-------------------
* :meth:`DeniedAreaProblem.nominal_plan` - (EP5) cast into (P4) exactly as (EP2) in
  :mod:`twostage.timecostly.core` (``M``, ``q`` of (4.36)-(4.37) with ``Xi^D``, ``(A^D)^{N-Ns}``,
  ``Delta^D``) and solved by Algorithm 1 (:func:`twostage.qc2qp.solver.solve_p4`, with certificate); the
  controls (5.5a)-(5.5b).
* :meth:`DeniedAreaProblem.solve_p7` - (P7), convex (IPOPT on a convex QCQP).
* :meth:`DeniedAreaProblem.solve_p8` - (P8), the robust once-for-all plan (multi-start IPOPT).
* :class:`PMPCSolver` - (P-MPC(Ns)) at a step ``j``, built symbolically once per horizon
  ``h = Ns - j`` (CasADi ``nlpsol`` + IPOPT, parameters ``x_j`` and the set data).
* Controllers :class:`NominalController` (5.5), :class:`RobustPlanController` (P8)+(5.25)-(5.26),
  :class:`RobustMPCController` (Section 5.4, (5.59), (5.60), Definition 5.2, Proposition 5.1).

The sub-problem (P-MPC(Ns)) as solved
-------------------------------------
Variables ``r = r_{Ns|j}`` (n), ``s`` = position of ``r_{s|j}`` (p; only the position of ``r_s``
enters (5.41)-(5.42) because ``D`` weighs positions only), ``r_0^i`` (n), ``r_N`` (n) and the lifted
perturbations ``w_0..w_{h-1}`` (each n), with ``r_0^i = r + sum_m M_m w_m``, ``M_m = Phibar_[Ns](Ns, Ns-m)``
(block ``m`` is the perturbation applied ``m + 1`` steps before switching; see :mod:`twostage.sets.core`):
the constraint ``G^o (r_0^i - r_Ns) <= g^o`` of (P-MPC) is imposed in this lifted form, with
``w_m in W`` (simple bounds for a box ``W``, ``G_W w_m <= g_W`` otherwise); the 4-D (6-D) facets of
``W^o`` are never enumerated.  The vertex constraints (5.41), (5.44),
(5.24) see a vertex only through its position, so they are imposed at the vertices of the exact
position projections of ``W^o`` (2-D polygons from :class:`twostage.sets.core.PropagatedSets` for
``p = 2``; for ``p = 3`` the 3-D projections are built here by Minkowski sums of the projected terms)
- equivalent to the thesis's 4-D vertex lists, since (5.41) is affine and (5.44), (5.24) convex in
the vertex.  Vertex lists are padded to one fixed count (over all horizons) with the polygon's
vertex mean, an interior point whose constraints are implied by the vertices (never active), so the
constraint vector has the same layout for every horizon and the duals carry over between horizons.

Deviations from the text (all deliberate)
------------------------------------------
* Horizons shorter than the controllability index ``c = DiscreteLQ.min_horizon`` (``c = 2`` for the
  double integrator, so ``Ns = j + 1``): the fixed-endpoint control (5.27) reaches only the affine set
  ``{r : N^T (r - V^T x_j) = 0}`` (``P`` singular); (P-MPC(Ns)) then gets these linear equalities and
  the cost matrices with the pseudo-inverse of ``P`` (exact on that set, see :class:`OuterTerms`).
  Such a horizon is a candidate only if every *position* is still reachable (true for the double
  integrator), so that the position-only feasibility test stays exact; ``problem.horizons`` lists the
  candidates.  (EP5) has a free full-state ``r_Ns`` and is only posed for ``Ns >= c``.
* Dead-beat saturation: the fixed-endpoint loop reaches ``r_Ns`` from any state ``c`` or more steps
  ahead, so ``M_m = 0`` for ``m >= c`` and ``W^o`` is the same set for every horizon ``h >= c``
  (Lemma 5.1 holds with equality beyond ``c``; for the thesis example ``W^o = W`` for ``h = 1`` and
  ``W (+) F_1 W`` for every ``h >= 2``).  So Proposition 5.1's early stop triggers at ``Ns = j + 1``,
  at ``Ns = j + 2`` or never.  The lifted variables of the (numerically ~1e-15) terms are kept, as the
  formulation requires.
* The vertex inequalities (5.41), (5.44), (5.24) are imposed with a relative back-off
  :data:`BACKOFF` (1e-7) so that IPOPT's tolerances cannot leave a PSSS vertex a hair inside the
  denied area (a vertex perturbation would land exactly there).
* (P-MPC(Ns)) at ``j`` uses ``Xi^D`` of the horizon ``Ns - j`` (cost-to-go from ``x_j``, lookup (5.28)).

Feasibility and the switching rule
----------------------------------
(5.60)/Definition 5.2: at step ``j`` the sub-problems are solved for ascending ``Ns``; the first one that
is *confirmed* infeasible stops the scan (Proposition 5.1); if the first candidate is infeasible the
controller switches.  An IPOPT failure is never trusted (cf. Fig. 5.9): the returned point is
checked against every constraint here; if it violates them, the exact solver-independent test of
(5.41)-(5.44) (:func:`twostage.denied.switching.switching_feasibility`, 2-D) decides.  If that test finds a
witness ``(c, r_s)``, (P-MPC(Ns)) is re-solved from it (and from other starts; finally with ``r_s``
fixed at the witness, which makes the problem convex, then polished with ``r_s`` free) and the event
is counted as a *false infeasibility*.  The other constraints of (P-MPC) are always satisfiable
(``r_0^i = r_Ns``, ``w = 0``; (5.24) is checked once when the problem is built).

For ``p = 3`` the exact 2-D oracle does not apply; :func:`feasibility_oracle` then scans ``r_s`` over a
Fibonacci grid of the ellipsoid ``|r_s|_{D_p} = d1`` (for fixed ``r_s`` the margin problem is convex
and solved by IPOPT) and refines the best grid points with ``r_s`` free.  This is a resolution-limited
search, not a proof: a feasible set thinner than the grid spacing can be missed (the result then
errs towards "infeasible", i.e. an early switch).

Can the switching rule fail with exact solves?  Yes
---------------------------------------------------
Definition 5.2 ends the outer stage only when *no* switching time is feasible.  Nothing in (P-MPC)
constrains the intermediate predicted states, and (5.60) picks the cheapest feasible ``Ns``; after the
agent has reached the PSSS it planned for, the cheapest feasible plan can be one whose predicted path
dives through the denied area and comes back out (or a one-step dead-beat manoeuvre costing far more
than the whole approach).  Applying its first control can put ``x_{j+1}`` inside the denied area,
where nothing is feasible: the controller switches *inside*.  On the thesis example (seed 0, every
sub-problem confirmed, no false infeasibility) this happened in 3/50 trials with uniform and 9/50 with
vertex perturbations, and about a third of the trials had a realised cost above 300 (median ~150).
``RobustMPCController(switch_rule="planned")`` also switches when the planned ``Ns*`` is reached
(then ``x_j`` lies in a PSSS that (5.41) keeps outside): 100/100 switched outside, within 1.5 of the
boundary, and reached the target (cost median ~126).  See ``tests/test_simulate.py``.

Warm starts
-----------
Across ``Ns`` at one step: the solution for ``Ns`` seeds ``Ns + 1`` (extra ``w = 0``).  Across steps:
the solution at ``j`` for a given ``Ns`` (horizon ``h + 1``) seeds ``(j + 1, Ns)`` (horizon ``h``) with
the block of the realised perturbation dropped, primal and dual (``x0, lam_x0, lam_g0`` with
``warm_start_init_point = yes``, small bound push/frac and ``mu_init = 1e-6``; not
``warm_start_same_structure``).  Warm and cold IPOPT instances are separate (options are fixed at
construction).  A failed warm solve is retried cold before anything else (not counted as a false
infeasibility unless that fails too).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from twostage import _validate as v
from twostage.errors import ConfigError, SolverError
from twostage.linear.discrete import DiscreteLQ
from twostage.linear.lti import is_reachable
from twostage.qc2qp.solver import P4Result, solve_p4
from twostage.sets.core import (PropagatedSets, Polytope, closed_loop_steps_to_go, inner_transition_maps,
                   outer_transition_maps)
from twostage.denied.switching import switching_feasibility

__all__ = [
    "DeniedAreaProblem",
    "OuterTerms",
    "BACKOFF",
    "thesis_example",
    "example_3d",
    "NominalPlan",
    "P7Result",
    "SubproblemResult",
    "FeasibilityResult",
    "feasibility_oracle",
    "PMPCSolver",
    "StepPlan",
    "NominalController",
    "RobustPlanController",
    "RobustMPCController",
    "IPOPT_DEFAULTS",
    "IPOPT_WARM",
    "SQP_DEFAULTS",
]

#: IPOPT options of every solve (cold).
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


def _int(value, name: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ConfigError(f"{name}: must be an integer >= {lo}, got {value!r}")
    return int(value)


def _as_polytope(W, n: int) -> Polytope:
    """``W`` from a Polytope, an (k, n) vertex array, a ``(G, g)`` pair or a dict with those keys."""
    try:
        if isinstance(W, Polytope):
            P = W
        elif isinstance(W, dict):
            if "vertices" in W:
                P = Polytope(W["vertices"])
            elif "G" in W and "g" in W:
                P = Polytope.from_halfspaces(W["G"], W["g"])
            else:
                raise ConfigError("W: a dict needs 'vertices' or 'G' and 'g'")
        elif isinstance(W, tuple) and len(W) == 2:
            P = Polytope.from_halfspaces(W[0], W[1])
        else:
            P = Polytope(W)
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith("W") else f"W: {msg}") from None
    if P.dim != n:
        raise ConfigError(f"W: dimension {P.dim} differs from the state dimension {n}")
    if not P.contains_origin():
        G, g = P.H                     # unit-norm rows: -g_i is the distance of 0 beyond facet i
        i = int(np.argmin(g))
        raise ConfigError(f"W: must contain the origin (assumption after (5.7)); the origin lies {-float(g[i]):.4g} "
                          f"outside W (beyond facet {i}: G[{i}] w <= {float(g[i]):.4g})")
    return P


# ============================================================================ set data
def _hull_vertices(points: np.ndarray, scale: float) -> np.ndarray:
    """Vertices of the hull of ``points`` (k, p), p = 2 or 3, robust to lower dimension."""
    return np.asarray(Polytope(points, rtol=1e-10).vertices, dtype=float)


def _projected_sum(maps: np.ndarray, W: Polytope, C: np.ndarray) -> list[np.ndarray]:
    """Vertices of ``C (+)_{m<h} M_m W`` for h = 0..len(maps) (any position dimension).

    Terms whose projected image is below 1e-13 of the running size are skipped (the dead-beat
    terms of the outer loop, ~1e-15): their contribution is below round-off.
    """
    Vw = W.vertices
    p = C.shape[0]
    out = [np.zeros((1, p))]
    cur = out[0]
    for Mk in maps:
        img = Vw @ (C @ Mk).T
        size = float(np.max(np.abs(img))) if img.size else 0.0
        ref = max(float(np.max(np.abs(cur))), float(np.max(np.abs(Vw))), 1e-300)
        if size > 1e-13 * ref:
            term = _hull_vertices(img, ref)
            pts = (cur[:, None, :] + term[None, :, :]).reshape(-1, p)
            cur = _hull_vertices(pts, ref)
        out.append(cur)
    return out


class _SetData:
    """Lifted maps and position-projection vertices of ``W^o`` (per horizon) and ``W^i``."""

    def __init__(self, lq: DiscreteLQ, W: Polytope, Ns_max: int, inner_steps: int, p: int):
        n = lq.n
        self.C = np.hstack([np.eye(p), np.zeros((p, n - p))])
        F = closed_loop_steps_to_go(lq.Ad, lq.Bd, lq.H)
        if p == 2:
            ps = PropagatedSets(W, Ns_max, closed_loop=F, Ad=lq.Ad, inner_max=inner_steps)
            self.outer_maps = np.array(ps.outer.maps)
            self.inner_maps = np.array(ps.inner.maps[:inner_steps])
            self.outer_vertices = [np.array(ps.outer.polygon_vertices(h)) for h in range(Ns_max + 1)]
            self.inner_vertices = np.array(ps.inner.polygon_vertices(inner_steps))
            self.propagated = ps
        else:
            self.outer_maps = outer_transition_maps(F, Ns_max)
            self.inner_maps = inner_transition_maps(lq.Ad, inner_steps)
            self.outer_vertices = _projected_sum(self.outer_maps, W, self.C)
            self.inner_vertices = _projected_sum(self.inner_maps, W, self.C)[-1]
            self.propagated = None
        self.m_outer = max(len(V) for V in self.outer_vertices[1:])
        self.m_inner = len(self.inner_vertices)

    def padded_outer(self, h: int) -> np.ndarray:
        V = self.outer_vertices[h]
        if len(V) == self.m_outer:
            return V
        return np.vstack([V, np.repeat(V.mean(axis=0, keepdims=True), self.m_outer - len(V), axis=0)])

    def lifted(self, h: int) -> np.ndarray:
        """``[M_0, .., M_{h-1}]`` (n, h n)."""
        maps = self.outer_maps[:h]
        n = maps.shape[1]
        return np.transpose(maps, (1, 0, 2)).reshape(n, h * maps.shape[2])


# ============================================================================ results
@dataclass
class NominalPlan:
    """(EP5) for one ``Ns`` and the controls (5.5a)-(5.5b) applied to the noiseless system (5.1).

    ``value`` is the total (P5) cost ``|x0|^2_Xi1 + y^T M y + 2 q^T y``; ``u`` (N, m) and ``x``
    (N+1, n) with ``x[Ns] = r_Ns``, ``x[N] = r_N``.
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
class FeasibilityResult:
    """Outcome of :func:`feasibility_oracle`: ``margin >= 0`` iff (5.41)-(5.44) are feasible.

    ``c`` (p,) and ``r_s`` (p,) form a witness when feasible; ``method`` is ``"exact-2d"`` or
    ``"scan-nlp"`` (p = 3, see the module docstring).
    """

    feasible: bool
    margin: float
    c: np.ndarray | None
    r_s: np.ndarray | None
    method: str


@dataclass
class SubproblemResult:
    """One (P-MPC(Ns)) (or (P8)) solve, after confirmation.

    ``feasible``: confirmed (own constraint check on the returned point, or the oracle).
    ``outcome``: ``"ipopt"`` (first solve accepted), ``"warm-retry"`` (warm start failed, cold solve
    fine), ``"corrected"`` (false infeasibility detected and corrected), ``"infeasible"``
    (confirmed).  ``iterations``/``time`` cover every IPOPT call made for this sub-problem;
    ``first_iterations``/``first_status``/``first_kind`` describe the first call (``kind`` is
    ``"cold"``, ``"warm-Ns"`` or ``"warm-shift"``).  ``margin`` is the oracle margin when it ran.
    """

    h: int
    Ns: int
    feasible: bool
    value: float
    r_Ns: np.ndarray | None
    r_s: np.ndarray | None
    r_N: np.ndarray | None
    w: np.ndarray | None
    r0i: np.ndarray | None
    violation: float
    outcome: str
    first_kind: str
    first_status: str
    first_iterations: int
    iterations: int
    n_solves: int
    time: float
    margin: float | None = None
    note: str = ""
    z: np.ndarray | None = field(default=None, repr=False)
    lam_x: np.ndarray | None = field(default=None, repr=False)
    lam_g: np.ndarray | None = field(default=None, repr=False)

    def summary(self) -> dict:
        return dict(Ns=self.Ns, h=self.h, feasible=self.feasible, value=self.value, outcome=self.outcome,
                    first_kind=self.first_kind, first_status=self.first_status,
                    first_iterations=self.first_iterations, iterations=self.iterations,
                    n_solves=self.n_solves, time=self.time, margin=self.margin, note=self.note,
                    violation=self.violation)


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
@dataclass(eq=False)
class DeniedAreaProblem:
    """Problem data of Chapter 5 and everything precomputed once.

    Parameters
    ----------
    A, B : continuous ``(n, n)``, ``(n, m)`` with ``n = 2p``, ``p in {2, 3}`` (position block first).
    Ts : sampling time of (5.2).  Q (n, n) PSD, R (m, m) PD: ``Q^D = Ts Q``, ``R^D = Ts R``.
    D_p : (p, p) PD shape of the areas; ``D = blkdiag(D_p, 0)``.  d1 > d2 > 0: denied/target radii.
    x0 : (n,) initial state, outside the denied area (``|x0_p|_{D_p} > d1``).
    W : perturbation polytope (a :class:`twostage.sets.core.Polytope`, an (k, n) vertex array, ``(G, g)``
        or ``{"G": .., "g": ..}`` / ``{"vertices": ..}``); must contain the origin.
    Ns_max : largest switching time (>= the controllability index).  inner_steps : ``N - Ns``.
    feas_tol : absolute tolerance (position units) of the own constraint checks.

    Precomputed: ``lq`` (:class:`DiscreteLQ` with ``N_o = Ns_max``), ``Ad, Bd, QD, RD``, ``c``
    (controllability index = smallest candidate horizon), ``sets`` (lifted maps ``M_m`` and position
    vertices of ``W^o`` for horizons 1..Ns_max and of ``W^i`` for ``inner_steps``), ``Delta``,
    ``Delta_inv`` and ``A_inner = (A^D)^{inner_steps}``.
    """

    A: Any
    B: Any
    Ts: float
    Q: Any
    R: Any
    D_p: Any
    d1: float
    d2: float
    x0: Any
    W: Any
    Ns_max: int = 30
    inner_steps: int = 5
    feas_tol: float = 1e-6

    def __post_init__(self) -> None:
        A = v.matrix(self.A, "A")
        if A.shape[0] != A.shape[1]:
            raise ConfigError(f"A: must be square, got shape {A.shape}")
        n = A.shape[0]
        if n not in (4, 6):
            raise ConfigError(f"A: state dimension must be 2p with p = 2 or 3, got {n}")
        p = n // 2
        B = v.matrix(self.B, "B")
        if B.shape[0] != n:
            raise ConfigError(f"B: expected {n} rows to match A, got {B.shape[0]}")
        m = B.shape[1]
        Ts = v.positive_scalar(self.Ts, "Ts")
        Q = v.positive_semidefinite(v.matrix(self.Q, "Q", (n, n)), "Q")
        R = v.positive_definite(v.matrix(self.R, "R", (m, m)), "R")
        D_p = v.positive_definite(v.matrix(self.D_p, "D_p", (p, p)), "D_p")
        d1 = v.positive_scalar(self.d1, "d1")
        d2 = v.positive_scalar(self.d2, "d2")
        if not d1 > d2:
            raise ConfigError(f"d2: must be smaller than d1 = {d1} (target inside the denied area), got {d2}")
        x0 = v.vector(self.x0, "x0", n)
        if float(np.sqrt(x0[:p] @ D_p @ x0[:p])) <= d1:
            raise ConfigError("x0: must lie outside the denied area (|x0_p|_D_p > d1)")
        Ns_max = _int(self.Ns_max, "Ns_max", 1)
        inner_steps = _int(self.inner_steps, "inner_steps", 1)
        self.feas_tol = v.positive_scalar(self.feas_tol, "feas_tol")
        if not is_reachable(A, B):
            raise ConfigError("A, B: the pair must be reachable (Assumption 4.1)")
        W = _as_polytope(self.W, n)
        self.A, self.B, self.Ts, self.Q, self.R, self.D_p = A, B, Ts, Q, R, D_p
        self.d1, self.d2, self.x0, self.W = d1, d2, x0, W
        self.Ns_max, self.inner_steps = Ns_max, inner_steps
        self.n, self.m, self.p = n, m, p

        try:
            with np.errstate(over="ignore", invalid="ignore"):
                self.lq = DiscreteLQ.from_continuous(A, B, Q, R, Ts, Ns_max)
        except (SolverError, np.linalg.LinAlgError, ConfigError, ValueError) as exc:  # e.g. huge unstable A
            radius = float(np.max(np.abs(np.linalg.eigvals(A)))) * Ts if np.all(np.isfinite(A)) else math.inf
            raise ConfigError(f"A, B: the discrete LQ recursions (5.4) fail numerically over Ns_max = {Ns_max} "
                              f"steps ({' '.join(str(exc).split())}); max |eig(A)| Ts = {radius:.3g}: the model "
                              "is too fast or unstable for this sampling time and horizon") from None
        self.Ad, self.Bd, self.QD, self.RD = self.lq.Ad, self.lq.Bd, self.lq.QD, self.lq.RD
        c = self.lq.min_horizon
        if c is None or Ns_max < c:
            raise ConfigError(f"Ns_max: must be at least the controllability index {c}")
        if inner_steps < c:
            raise ConfigError(f"inner_steps: must be at least the controllability index {c} (Delta^D singular)")
        self.c = int(c)
        self._outer_terms: dict[int, "OuterTerms"] = {}
        # candidate horizons: h >= c, and shorter ones whose reachable switching states still cover
        # every position (rank C [B, AB, .., A^{h-1} B] = p), see OuterTerms
        self.D = np.zeros((n, n))
        self.D[:p, :p] = D_p
        self.Delta = self.lq.delta(inner_steps)
        self.Delta_inv = _sym(np.linalg.inv(self.Delta))
        self.A_inner = np.linalg.matrix_power(self.Ad, inner_steps)
        self.sets = _SetData(self.lq, W, Ns_max, inner_steps, p)
        self.C = self.sets.C
        self.horizons = [h for h in range(1, Ns_max + 1) if h >= self.c or self.outer_terms(h).positions_reachable]
        # (5.24) must be satisfiable: the PSTS position set fits in the target
        rad = self._min_enclosing_radius(self.sets.inner_vertices)
        if rad > d2 * (1 - 1e-9):
            raise ConfigError(f"W: the predicted set of terminal states (5.14) does not fit in the target "
                              f"(needs radius {rad:.4g} > d2 = {d2:g}, too large by {rad - d2:.3g} = "
                              f"{100 * (rad - d2) / d2:.3g}% of d2); (P7) is infeasible")
        self._nominal_cache: dict[int, NominalPlan] = {}
        self._p7 = None

    # ------------------------------------------------------------------ pickling (solvers are rebuilt)
    def __getstate__(self):
        d = dict(self.__dict__)
        d["_p7"] = None
        return d

    # ------------------------------------------------------------------ small helpers
    def _min_enclosing_radius(self, V: np.ndarray) -> float:
        """``min_c max_k |c + v_k|_{D_p}`` (convex; Nelder-Mead on a convex function, then polished)."""
        from scipy.optimize import minimize
        Lc = np.linalg.cholesky(self.D_p)
        f = lambda c: float(np.max(np.linalg.norm((c + V) @ Lc, axis=1)))
        best = minimize(f, -V.mean(axis=0), method="Nelder-Mead",
                        options=dict(xatol=1e-12, fatol=1e-14, maxiter=20000))
        return float(best.fun)

    def d_norm(self, x) -> float:
        """``|x_p|_{D_p}`` (equals ``sqrt(x^T D x)``)."""
        xp = np.asarray(x, dtype=float)[: self.p]
        return float(np.sqrt(xp @ self.D_p @ xp))

    def position(self, x) -> np.ndarray:
        return np.asarray(x, dtype=float)[..., : self.p]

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
        """(5.27)/(5.59): ``u = -H_{k[Ns]} x - L_{k[Ns]} r_Ns`` with ``Ns - k = steps_to_go``."""
        H, L = self.gains_at(steps_to_go)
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

    def outer_cost_value(self, x, h: int, r_Ns) -> float:
        oc = self.outer_terms(h)
        x = np.asarray(x, float)
        r = np.asarray(r_Ns, float)
        return float(x @ oc.Xi1 @ x + 2 * x @ oc.Xi2 @ r + r @ oc.Xi3 @ r)

    def inner_cost_value(self, x0i, r_N) -> float:
        e = self.A_inner @ np.asarray(x0i, float) - np.asarray(r_N, float)
        return 0.5 * float(e @ self.Delta_inv @ e)

    def realized_cost(self, x: np.ndarray, u: np.ndarray, switch_step: int) -> float:
        """``1/2 sum_{k<Ns} (|u_k|^2_{R^D} + |x_k|^2_{Q^D}) + 1/2 sum_{k>=Ns} |u_k|^2_{R^D}`` ((P5) cost)."""
        s = int(switch_step)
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
        q = np.concatenate([oc.Xi2.T @ self.x0, np.zeros(n)])
        Z = np.zeros((n, n))
        G1 = np.block([[self.D, Z], [Z, Z]])
        G2 = np.block([[Z, Z], [Z, self.D]])
        return M, q, G1, G2

    def nominal_plan(self, Ns: int) -> NominalPlan:
        """(EP5) by Algorithm 1 for switching time ``Ns`` (N = Ns + inner_steps) and the controls (5.5)."""
        Ns = _int(Ns, "Ns", self.c)
        if Ns > self.Ns_max:
            raise ConfigError(f"Ns: must be <= Ns_max = {self.Ns_max}, got {Ns}")
        if Ns in self._nominal_cache:
            return self._nominal_cache[Ns]
        M, q, G1, G2 = self.ep5_data(Ns)
        res = solve_p4(M, q, G1, G2, self.d1, self.d2)
        n = self.n
        r_Ns, r_N = res.y[:n].copy(), res.y[n:].copy()
        uo, xo = self.lq.outer_controls(self.x0, Ns, r_Ns)
        ui, xi = self.inner_controls(xo[-1], r_N)
        outer = self.outer_cost_value(self.x0, Ns, r_Ns)
        inner = self.inner_cost_value(r_Ns, r_N)
        plan = NominalPlan(Ns, Ns + self.inner_steps, r_Ns, r_N, float(self.x0 @ self.lq.outer_cost(Ns).Xi1 @ self.x0
                                                                        + res.value),
                           outer, inner, np.vstack([uo, ui]), np.vstack([xo, xi[1:]]), res)
        self._nominal_cache[Ns] = plan
        return plan

    def best_nominal_plan(self) -> NominalPlan:
        """The (EP5) plan of the ``Ns in [c, Ns_max]`` with the smallest total cost."""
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
            Dp = ca.DM(self.D_p)
            g = []
            for vk in self.inner_vertices:
                y = rN[:p] + ca.DM(vk)
                g.append(self.d2 ** 2 - ca.mtimes([y.T, Dp, y]))
            S = ca.nlpsol("p7", "ipopt", {"x": rN, "p": a, "f": f, "g": ca.vertcat(*g)},
                          {"ipopt": dict(IPOPT_DEFAULTS), "print_time": False})
            self._p7 = (S, len(g))
        return self._p7

    def solve_p7(self, x0i) -> P7Result:
        """(P7) from the inner-stage initial state ``x0i`` (convex), controls (5.26)."""
        x0i = v.vector(x0i, "x0i", self.n)
        S, ng = self._p7_solver()
        a = self.A_inner @ x0i
        # start at the target centre with the velocity of the unconstrained optimum
        z0 = a.copy()
        z0[: self.p] = -self.inner_vertices.mean(axis=0)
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
        """(5.24) in distance units: ``d2 - |r_N + v_k|_{D_p}`` over the PSTS vertices (>= 0 feasible)."""
        Lc = np.linalg.cholesky(self.D_p)
        P = np.asarray(r_N, float)[: self.p] + self.inner_vertices
        return self.d2 - np.linalg.norm(P @ Lc, axis=1)

    def psss_residuals(self, h: int, x_j, r_Ns, r_s, *, ball: bool = True) -> dict[str, np.ndarray]:
        """(5.41), (5.42), (5.44) in distance units (>= 0 / == 0 feasible) over the exact vertices.

        ``sep``: ``(r_Ns + v_k - r_s)^T D r_s / |D_p r_s|``; ``sphere``: ``|r_s|_{D_p} - d1``;
        ``ball``: ``|x_j|_p - |r_Ns + v_k|_p``.
        """
        V = self.outer_vertices(h)
        c = np.asarray(r_Ns, float)[: self.p]
        s = np.asarray(r_s, float)[: self.p]
        nvec = self.D_p @ s
        nn = max(float(np.linalg.norm(nvec)), 1e-300)
        out = {"sep": ((c + V - s) @ nvec) / nn,
               "sphere": np.array([float(np.sqrt(max(s @ self.D_p @ s, 0.0))) - self.d1])}
        if ball:
            rho = float(np.linalg.norm(np.asarray(x_j, float)[: self.p]))
            out["ball"] = rho - np.linalg.norm(c + V, axis=1)
        return out


# ============================================================================ feasibility oracle
_ORACLE_CACHE: dict = {}


def _oracle_solvers(k: int, p: int):
    key = (k, p)
    if key in _ORACLE_CACHE:
        return _ORACLE_CACHE[key]
    import casadi as ca
    c = ca.SX.sym("c", p)
    s = ca.SX.sym("s", p)
    t = ca.SX.sym("t")
    V = ca.SX.sym("V", k, p)
    rho = ca.SX.sym("rho")
    d1 = ca.SX.sym("d1")
    Dp = ca.SX.sym("Dp", p, p)
    nvec = ca.mtimes(Dp, s)
    scale1 = ca.sqrt(ca.sumsqr(nvec))
    g = []
    for i in range(k):
        y = c + V[i, :].T
        g.append(ca.dot(y - s, nvec) / scale1 - t)          # (5.41) normalised
        g.append((rho ** 2 - ca.sumsqr(y)) / (2 * rho) - t)  # (5.44), sign-equivalent to rho - |y|
    par_free = ca.vertcat(ca.vec(V), rho, d1, ca.vec(Dp))
    opts = {"ipopt": dict(IPOPT_DEFAULTS, max_iter=300), "print_time": False}
    free = ca.nlpsol("oracle_free", "ipopt",
                     {"x": ca.vertcat(c, s, t), "p": par_free, "f": -t,
                      "g": ca.vertcat(*g, ca.mtimes([s.T, Dp, s]) - d1 ** 2)}, opts)
    fixed = ca.nlpsol("oracle_fixed", "ipopt",
                      {"x": ca.vertcat(c, t), "p": ca.vertcat(par_free, s), "f": -t, "g": ca.vertcat(*g)}, opts)
    _ORACLE_CACHE[key] = (free, fixed)
    return free, fixed


def _fibonacci_sphere(N: int, p: int) -> np.ndarray:
    if p == 2:
        th = 2 * np.pi * np.arange(N) / N
        return np.stack([np.cos(th), np.sin(th)], 1)
    i = np.arange(N) + 0.5
    phi = np.arccos(1 - 2 * i / N)
    th = np.pi * (1 + 5 ** 0.5) * i
    return np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], 1)


def _scan_nlp_feasibility(V: np.ndarray, rho: float, D_p: np.ndarray, d1: float, n_grid: int) -> FeasibilityResult:
    k, p = V.shape
    free, fixed = _oracle_solvers(k, p)
    Lc = np.linalg.cholesky(D_p)
    LinvT = np.linalg.inv(Lc).T
    par = np.concatenate([V.T.ravel(), [rho, d1], D_p.T.ravel()])   # casadi vec is column-major
    lbg_fixed = np.zeros(2 * k)
    results = []
    for u in _fibonacci_sphere(n_grid, p):
        s = d1 * LinvT @ u
        c0 = s * 0.5 * (1 + rho / d1) - V.mean(axis=0)
        out = fixed(x0=np.concatenate([c0, [0.0]]), p=np.concatenate([par, s]), lbg=lbg_fixed, ubg=np.inf,
                    lbx=np.concatenate([-np.full(p, 4 * rho), [-np.inf]]),
                    ubx=np.concatenate([np.full(p, 4 * rho), [rho]]))
        z = np.array(out["x"]).ravel()
        results.append((_oracle_margin(V, rho, D_p, d1, z[:p], s), z[:p], s))
    results.sort(key=lambda r: -r[0])
    best = results[0]
    for m0, c0, s0 in results[:3]:
        out = free(x0=np.concatenate([c0, s0, [m0]]), p=par, lbg=np.concatenate([lbg_fixed, [0.0]]),
                   ubg=np.concatenate([np.full(2 * k, np.inf), [0.0]]),
                   lbx=np.concatenate([-np.full(2 * p, 4 * rho), [-np.inf]]),
                   ubx=np.concatenate([np.full(2 * p, 4 * rho), [rho]]))
        z = np.array(out["x"]).ravel()
        s = z[p:2 * p]
        s = s * d1 / float(np.sqrt(s @ D_p @ s))           # back onto the ellipsoid exactly
        m = _oracle_margin(V, rho, D_p, d1, z[:p], s)
        if m > best[0]:
            best = (m, z[:p], s)
    m, c, s = best
    feas = bool(m >= 0)
    return FeasibilityResult(feas, float(m), c if feas else None, s if feas else None, "scan-nlp")


def _oracle_margin(V, rho, D_p, d1, c, s) -> float:
    nvec = D_p @ s
    sep = float(np.min((c + V - s) @ nvec)) / float(np.linalg.norm(nvec))
    ball = rho - float(np.max(np.linalg.norm(c + V, axis=1)))
    return min(sep, ball)


def feasibility_oracle(vertices, rho: float, D_p, d1: float, *, method: str = "auto",
                       n_grid: int | None = None) -> FeasibilityResult:
    """Solver-independent test of (5.41)-(5.44) for one horizon (vertices (k, p) of ``C W^o``).

    ``method="exact-2d"`` (default for p = 2): :func:`twostage.denied.switching.switching_feasibility`.
    ``method="scan-nlp"`` (default for p = 3): grid over ``r_s`` with a convex solve each, then local
    refinement with ``r_s`` free (see the module docstring; resolution-limited).
    """
    V = np.asarray(vertices, dtype=float)
    p = V.shape[1]
    D_p = np.asarray(D_p, dtype=float)
    if method == "auto":
        method = "exact-2d" if p == 2 else "scan-nlp"
    if method == "exact-2d":
        if p != 2:
            raise ConfigError("method: 'exact-2d' needs position dimension 2")
        cert = switching_feasibility(V, float(rho), D_p, float(d1))
        return FeasibilityResult(cert.feasible, float(cert.margin), cert.c, cert.r_s, "exact-2d")
    if method != "scan-nlp":
        raise ConfigError(f"method: must be 'auto', 'exact-2d' or 'scan-nlp', got {method!r}")
    return _scan_nlp_feasibility(V, float(rho), D_p, float(d1), n_grid or (72 if p == 2 else 160))


# ============================================================================ (P-MPC(Ns)) / (P8)
class _NLP:
    """One CasADi/IPOPT instance of (P-MPC(Ns)) (``ball=True``) or (P8) (``ball=False``) for horizon h.

    ``z = [r (n), s (p), r_0^i (n), r_N (n), w (h n)]``; parameters ``x_j, Xi1, Xi2, Xi3, V^o, V^i``
    (and ``s`` when ``fixed_s``); the lifted maps ``M = [M_0 .. M_{h-1}]`` are constants of the
    instance (fixed per horizon).  ``g = [(5.41) m_o, (5.42) 1, (5.44) m_o (ball), (5.24) m_i,
    r_0^i - r - M w = 0 (n), (G_W w_m <= g_W) h mW (non-box W)]``; the ``h``-dependent rows come
    last, so the constraint layout (and the duals) carry over between horizons.  Keeping ``r_0^i``
    as a variable keeps the Hessian sparse (``w`` enters linearly through the equality only).
    """

    def __init__(self, pr: DeniedAreaProblem, h: int, *, ball: bool, warm: bool, fixed_s: bool,
                 ipopt_options: dict, nlp_solver: str = "ipopt"):
        import casadi as ca
        n, p = pr.n, pr.p
        mo, mi = pr.sets.m_outer, pr.sets.m_inner
        self.h, self.ball, self.fixed_s = h, ball, fixed_s
        self.n, self.p = n, p
        r = ca.SX.sym("r", n)
        s = ca.SX.sym("s", p)
        r0 = ca.SX.sym("r0", n)
        rN = ca.SX.sym("rN", n)
        w = ca.SX.sym("w", h * n)
        x = ca.SX.sym("x", n)
        Xi1, Xi2, Xi3 = ca.SX.sym("Xi1", n, n), ca.SX.sym("Xi2", n, n), ca.SX.sym("Xi3", n, n)
        M = ca.DM(pr.sets.lifted(h))         # constant of this horizon's instance (see class doc)
        Vo = ca.SX.sym("Vo", mo, p)
        Vi = ca.SX.sym("Vi", mi, p)
        Dp = ca.DM(pr.D_p)
        e = ca.mtimes(ca.DM(pr.A_inner), r0) - rN
        f = (ca.mtimes([x.T, Xi1, x]) + 2 * ca.mtimes([x.T, Xi2, r]) + ca.mtimes([r.T, Xi3, r])
             + 0.5 * ca.mtimes([e.T, ca.DM(pr.Delta_inv), e]))
        cpos = r[:p]
        nvec = ca.mtimes(Dp, s)
        g = [ca.dot(cpos + Vo[k, :].T - s, nvec) for k in range(mo)]           # (5.41)
        if not fixed_s:
            g.append(ca.mtimes([s.T, Dp, s]) - pr.d1 ** 2)                   # (5.42)
        if ball:
            rho2 = ca.sumsqr(x[:p])
            g += [rho2 - ca.sumsqr(cpos + Vo[k, :].T) for k in range(mo)]  # (5.44)
        for k in range(mi):                                                  # (5.24)
            y = rN[:p] + Vi[k, :].T
            g.append(pr.d2 ** 2 - ca.mtimes([y.T, Dp, y]))
        g += list(ca.vertsplit(r0 - r - ca.mtimes(M, w)))                    # lifted W^o membership
        self.box = pr.W.box_bounds
        Gw, gw = pr.W.H
        if self.box is None:
            for b in range(h):
                wb = w[b * n:(b + 1) * n]
                g += list(ca.vertsplit(ca.mtimes(ca.DM(Gw), wb) - ca.DM(gw)))
        terms = pr.outer_terms(h)
        self.n_reach = terms.N.shape[1]
        if self.n_reach:                                                     # h < c: reachable r only
            g += list(ca.vertsplit(ca.mtimes(ca.DM(terms.N.T), r - ca.mtimes(ca.DM(terms.Vt), x))))
        self.n_g_fixed = mo + (0 if fixed_s else 1) + (mo if ball else 0) + mi + n
        self.mW = 0 if self.box is not None else Gw.shape[0]
        par = [x, ca.vec(Xi1), ca.vec(Xi2), ca.vec(Xi3), ca.vec(Vo), ca.vec(Vi)]
        if fixed_s:
            zvars = ca.vertcat(r, r0, rN, w)
            par.append(s)
        else:
            zvars = ca.vertcat(r, s, r0, rN, w)
        nlp = {"x": zvars, "p": ca.vertcat(*par), "f": f, "g": ca.vertcat(*g)}
        if nlp_solver == "sqpmethod":  # alternative NLP solver: SQP with a dense active-set QP (qrqp)
            self.solver = ca.nlpsol(f"pmpc_sqp_h{h}", "sqpmethod", nlp, dict(SQP_DEFAULTS))
        else:
            opts = dict(IPOPT_DEFAULTS)
            opts.update(ipopt_options)
            if warm:
                opts.update(IPOPT_WARM)
            self.solver = ca.nlpsol(f"pmpc_h{h}", "ipopt", nlp, {"ipopt": opts, "print_time": False})
        ng = self.n_g_fixed + h * self.mW + self.n_reach
        self.lbg = np.zeros(ng)
        self.ubg = np.full(ng, np.inf)
        if not fixed_s:
            self.ubg[mo] = 0.0                                               # (5.42) equality
        self.ubg[self.n_g_fixed - n:self.n_g_fixed] = 0.0                    # membership equalities
        if self.box is None:
            self.lbg[self.n_g_fixed:self.n_g_fixed + h * self.mW] = -np.inf
            self.ubg[self.n_g_fixed:self.n_g_fixed + h * self.mW] = 0.0
        self.ubg[ng - self.n_reach:] = 0.0                                   # reachability equalities
        # small back-off of the vertex inequalities (relative BACKOFF): IPOPT's tolerances must not
        # leave a PSSS vertex 1e-9 inside the denied area (a vertex perturbation then lands there)
        i = 0
        self.lbg[i:i + mo] = BACKOFF * pr.d1 ** 2                            # (5.41)
        i += mo + (0 if fixed_s else 1)
        if ball:
            self.lbg[i:i + mo] = BACKOFF * pr.d1 ** 2                        # (5.44)
            i += mo
        self.lbg[i:i + mi] = BACKOFF * pr.d2 ** 2                            # (5.24)
        nz = n + (0 if fixed_s else p) + 2 * n + h * n
        self.lbx = np.full(nz, -np.inf)
        self.ubx = np.full(nz, np.inf)
        if self.box is not None:
            lo, hi = self.box
            self.lbx[nz - h * n:] = np.tile(lo, h)
            self.ubx[nz - h * n:] = np.tile(hi, h)
        self.nz, self.ng = nz, ng


class PMPCSolver:
    """Solves (P-MPC(Ns)) (and (P8)) with cached IPOPT instances and confirmation of infeasibility.

    Parameters
    ----------
    problem : :class:`DeniedAreaProblem`.
    ipopt_options : options of the *primary* solves (e.g. ``{"max_iter": 3}`` to provoke failures);
        re-solves after a failure always use :data:`IPOPT_DEFAULTS`.
    warm_start : use warm-started instances when a seed with duals is given.
    confirm : run the confirmation (own check + oracle + re-solves) on failure (default True).  With
        ``confirm=False`` the solver's status is trusted, as in the thesis (for experiments).

    Counters: ``n_false_infeasible``, ``n_confirmed_infeasible``, ``n_warm_retries``, ``log`` (one
    :meth:`SubproblemResult.summary` per call).
    """

    def __init__(self, problem: DeniedAreaProblem, *, ipopt_options: dict | None = None,
                 warm_start: bool = True, confirm: bool = True, nlp_solver: str = "ipopt"):
        if nlp_solver not in ("ipopt", "sqpmethod"):
            raise ConfigError(f"nlp_solver: must be 'ipopt' or 'sqpmethod', got {nlp_solver!r}")
        self.nlp_solver = nlp_solver
        self.pr = problem
        self.ipopt_options = dict(ipopt_options or {})
        self.warm_start = bool(warm_start)
        self.confirm = bool(confirm)
        self._nlps: dict = {}
        self._params: dict = {}
        self.n_false_infeasible = 0
        self.n_confirmed_infeasible = 0
        self.n_warm_retries = 0
        self.log: list[dict] = []

    def reset_counters(self) -> None:
        self.n_false_infeasible = self.n_confirmed_infeasible = self.n_warm_retries = 0
        self.log = []

    # ------------------------------------------------------------------ instances and data
    def nlp(self, h: int, *, ball: bool = True, warm: bool = False, fixed_s: bool = False,
            primary: bool = True) -> _NLP:
        opts = self.ipopt_options if primary else {}
        key = (h, ball, warm, fixed_s, primary and bool(opts))
        if key not in self._nlps:
            self._nlps[key] = _NLP(self.pr, h, ball=ball, warm=warm, fixed_s=fixed_s, ipopt_options=opts,
                                   nlp_solver=self.nlp_solver if primary else "ipopt")
        return self._nlps[key]

    def build_all(self, ball: bool = True) -> None:
        """Build the cold and warm instances of every candidate horizon now (else lazily)."""
        for h in self.pr.horizons:
            self.nlp(h, ball=ball)
            if self.warm_start:
                self.nlp(h, ball=ball, warm=True)

    def _static_params(self, h: int) -> np.ndarray:
        if h not in self._params:
            pr = self.pr
            oc = pr.outer_terms(h)
            self._params[h] = np.concatenate([oc.Xi1.T.ravel(), oc.Xi2.T.ravel(), oc.Xi3.T.ravel(),
                                              pr.sets.padded_outer(h).T.ravel(),
                                              pr.inner_vertices.T.ravel()])
        return self._params[h]

    def params(self, h: int, x_j) -> np.ndarray:
        return np.concatenate([np.asarray(x_j, float), self._static_params(h)])

    # ------------------------------------------------------------------ packing
    def unpack(self, h: int, z: np.ndarray, *, s_fixed: np.ndarray | None = None) -> dict[str, np.ndarray]:
        n, p = self.pr.n, self.pr.p
        z = np.asarray(z, float).ravel()
        if s_fixed is None:
            r, s, z = z[:n], z[n:n + p], z[n + p:]
        else:
            r, z = z[:n], z[n:]
            s = np.asarray(s_fixed, float)
        r0, rN, w = z[:n], z[n:2 * n], z[2 * n:]
        return dict(r=r.copy(), s=s.copy(), r0=r0.copy(), rN=rN.copy(), w=w.reshape(h, n).copy())

    def pack(self, r, s, r0, rN, w) -> np.ndarray:
        return np.concatenate([np.asarray(r, float), np.asarray(s, float), np.asarray(r0, float),
                               np.asarray(rN, float), np.asarray(w, float).ravel()])

    def objective(self, h: int, x_j, sol: dict) -> float:
        return self.pr.outer_cost_value(x_j, h, sol["r"]) + self.pr.inner_cost_value(sol["r0"], sol["rN"])

    def violation(self, h: int, x_j, sol: dict, *, ball: bool = True) -> float:
        """Largest constraint violation (distance units) of a candidate, over every constraint (inf when
        the candidate is not finite, e.g. a NaN returned by the solver)."""
        pr = self.pr
        if not all(np.all(np.isfinite(sol[k])) for k in ("r", "s", "r0", "rN", "w")):
            return math.inf
        res = pr.psss_residuals(h, x_j, sol["r"], sol["s"], ball=ball)
        viol = [max(0.0, -float(np.min(res["sep"]))), abs(float(res["sphere"][0]))]
        if ball:
            viol.append(max(0.0, -float(np.min(res["ball"]))))
        viol.append(max(0.0, -float(np.min(pr.psts_residuals(sol["rN"])))))
        w = sol["w"]
        memb = sol["r0"] - sol["r"] - pr.sets.lifted(h) @ w.ravel()
        viol.append(float(np.max(np.abs(memb))))
        reach = pr.outer_terms(h).reach_residual(x_j, sol["r"])
        if reach.size:
            viol.append(float(np.max(np.abs(reach))))
        if w.size:
            G, g = pr.W.H
            viol.append(max(0.0, float(np.max(w @ G.T - g))))
        return float(max(viol))

    # ------------------------------------------------------------------ starts
    def heuristic_start(self, h: int, x_j, *, angle_offset: float = 0.0) -> np.ndarray:
        """A start with ``r_s`` on the boundary in the direction of ``x_j`` (rotated by ``angle_offset``
        in the first position plane) and the PSSS centred between the boundary and ``|x_j|_p``."""
        pr = self.pr
        p = pr.p
        xp = np.asarray(x_j, float)[:p]
        u = xp / max(np.linalg.norm(xp), 1e-12)
        if angle_offset:
            cth, sth = math.cos(angle_offset), math.sin(angle_offset)
            u = u.copy()
            u[0], u[1] = cth * u[0] - sth * u[1], sth * u[0] + cth * u[1]
        s = pr.d1 * u / float(np.sqrt(u @ pr.D_p @ u))
        rho = float(np.linalg.norm(xp))
        rad = 0.5 * (np.linalg.norm(s) + rho)
        c = u * max(rad, np.linalg.norm(s) + 1e-3) - pr.outer_vertices(h).mean(axis=0)
        return self.seed_from_witness(h, x_j, c, s)

    def seed_from_witness(self, h: int, x_j, c, s) -> np.ndarray:
        """Full start from a position witness ``(c, s)``: the switching state ``r`` with position ``c``
        that minimises the outer cost among the reachable ones, ``w = 0``, ``r_0^i = r`` and ``r_N``
        from (P7) at ``r``."""
        pr = self.pr
        n = pr.n
        t = pr.outer_terms(h)
        x_j = np.asarray(x_j, float)
        a = t.Vt @ x_j if t.N.size else np.zeros(n)          # r = a + Y y
        Y = t.Y
        # min (a+Yy)^T Xi3 (a+Yy) + 2 x^T Xi2 (a+Yy)  s.t.  C (a + Y y) = c   (KKT)
        Hq = Y.T @ t.Xi3 @ Y
        f = Y.T @ (t.Xi3 @ a + t.Xi2.T @ x_j)
        E = pr.C @ Y
        K = np.block([[2 * Hq, E.T], [E, np.zeros((E.shape[0], E.shape[0]))]])
        rhs = np.concatenate([-2 * f, np.asarray(c, float) - pr.C @ a])
        y = np.linalg.lstsq(K, rhs, rcond=None)[0][: Y.shape[1]]
        r = a + Y @ y
        try:
            rN = pr.solve_p7(r).r_N
        except SolverError:                                                # pragma: no cover
            rN = np.zeros(n)
        return self.pack(r, s, r, rN, np.zeros((h, n)))

    def convert_start(self, res: SubproblemResult, h_new: int, *, ball: bool = True, kind: str) -> dict:
        """Seed horizon ``h_new`` from a solution of horizon ``res.h`` (primal and dual).

        ``kind="warm-shift"`` (next step, same ``Ns``: ``h_new = h - 1``): the last ``w`` block (the
        realised perturbation ``w_j``) is dropped.  ``kind="warm-Ns"`` (same step, ``Ns + 1``:
        ``h_new = h + 1``): a zero block is appended.  Rows that exist in one layout only (the
        reachability equalities of short horizons) get zero multipliers.
        """
        pr = self.pr
        n = pr.n
        h = res.h
        old = self.nlp(h, ball=ball)
        new = self.nlp(h_new, ball=ball)
        nb = n * min(h, h_new)
        head = len(res.z) - h * n

        def resize_x(zv):
            out = np.zeros(new.nz)
            out[:head] = zv[:head]
            out[head:head + nb] = zv[head:head + nb]
            return out

        z = resize_x(res.z)
        if res.lam_x is None or res.lam_g is None:
            return {"z": z, "kind": "cold"}
        lam_x = resize_x(res.lam_x)
        lam_g = np.zeros(new.ng)
        nf = old.n_g_fixed
        lam_g[:nf] = res.lam_g[:nf]
        k = old.mW * min(h, h_new)
        lam_g[nf:nf + k] = res.lam_g[nf:nf + k]
        if old.n_reach == new.n_reach and new.n_reach:
            lam_g[new.ng - new.n_reach:] = res.lam_g[old.ng - old.n_reach:]
        return {"z": z, "lam_x": lam_x, "lam_g": lam_g, "kind": kind}

    # ------------------------------------------------------------------ one IPOPT call
    def _call(self, h: int, x_j, z0, *, ball: bool, lam_x=None, lam_g=None, primary: bool = True,
              s_fixed=None) -> tuple[dict, dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        warm = lam_x is not None and lam_g is not None and self.warm_start and s_fixed is None
        nl = self.nlp(h, ball=ball, warm=warm, fixed_s=s_fixed is not None, primary=primary)
        par = self.params(h, x_j)
        z0 = np.asarray(z0, float)
        if s_fixed is not None:
            n, p = self.pr.n, self.pr.p
            par = np.concatenate([par, s_fixed])
            z0 = np.concatenate([z0[:n], z0[n + p:]])
        z0 = np.clip(z0, nl.lbx, nl.ubx)
        args = dict(x0=z0, p=par, lbx=nl.lbx, ubx=nl.ubx, lbg=nl.lbg, ubg=nl.ubg)
        if warm:
            args.update(lam_x0=lam_x, lam_g0=lam_g)
        t0 = time.perf_counter()
        out = nl.solver(**args)
        dt = time.perf_counter() - t0
        st = nl.solver.stats()
        z = np.array(out["x"]).ravel()
        sol = self.unpack(h, z, s_fixed=s_fixed)
        info = dict(status=str(st.get("return_status", "")), iter=int(st.get("iter_count", 0)), time=dt,
                    kind="warm" if warm else "cold")
        if s_fixed is not None:       # re-embed s into the full layout
            z = self.pack(sol["r"], sol["s"], sol["r0"], sol["rN"], sol["w"])
            lam_x_out = None
            lam_g_out = None
        else:
            lam_x_out = np.array(out["lam_x"]).ravel()
            lam_g_out = np.array(out["lam_g"]).ravel()
        return sol, info, z, lam_x_out, lam_g_out, st

    # ------------------------------------------------------------------ confirmed solve
    def solve(self, h: int, x_j, *, start: dict | None = None, ball: bool = True, Ns: int | None = None,
              witness_hint: FeasibilityResult | None = None) -> SubproblemResult:
        """(P-MPC(Ns)) with ``h = Ns - j`` from state ``x_j`` (``ball=False``: (P8)), confirmed.

        ``start``: ``{"z": .., "lam_x": .., "lam_g": .., "kind": "warm-Ns" | "warm-shift"}`` (duals
        optional) or None (heuristic cold start).  ``witness_hint``: a precomputed
        :class:`FeasibilityResult` to use instead of running :func:`feasibility_oracle` on failure.
        """
        pr = self.pr
        x_j = np.asarray(x_j, float)
        h = int(h)
        if h not in pr.horizons:
            raise ConfigError(f"h: {h} is not a candidate horizon (see DeniedAreaProblem.horizons)")
        tol = pr.feas_tol
        total_iter, n_solves, t_all = 0, 0, 0.0
        if start is not None and start.get("z") is not None:
            z0 = start["z"]
            lam_x, lam_g = start.get("lam_x"), start.get("lam_g")
            kind = start.get("kind", "warm") if lam_x is not None else "cold"
        else:
            z0 = self.heuristic_start(h, x_j)
            lam_x = lam_g = None
            kind = "cold"

        def attempt(z_init, *, lx=None, lg=None, primary=True, s_fixed=None):
            nonlocal total_iter, n_solves, t_all
            sol, info, z, lxo, lgo, _ = self._call(h, x_j, z_init, ball=ball, lam_x=lx, lam_g=lg,
                                                   primary=primary, s_fixed=s_fixed)
            total_iter += info["iter"]
            n_solves += 1
            t_all += info["time"]
            viol = self.violation(h, x_j, sol, ball=ball)
            return sol, info, z, lxo, lgo, viol

        def done(sol, z, lxo, lgo, viol, outcome, info0, margin=None, note=""):
            res = SubproblemResult(h, Ns if Ns is not None else h, True, self.objective(h, x_j, sol), sol["r"],
                                   sol["s"], sol["rN"], sol["w"], sol["r0"], viol, outcome, kind,
                                   info0["status"], info0["iter"], total_iter, n_solves, t_all, margin, note,
                                   z, lxo, lgo)
            self.log.append(res.summary())
            return res

        sol, info0, z, lxo, lgo, viol = attempt(z0, lx=lam_x, lg=lam_g)
        ok = info0["status"] in _OK_STATUS and viol <= tol
        if ok or (not self.confirm and info0["status"] in _OK_STATUS):
            return done(sol, z, lxo, lgo, viol, "ipopt", info0)
        if not self.confirm:
            res = SubproblemResult(h, Ns or h, False, math.inf, None, None, None, None, None, viol,
                                   "infeasible", kind, info0["status"], info0["iter"], total_iter, n_solves,
                                   t_all, None, "solver status trusted (confirm=False)")
            self.log.append(res.summary())
            return res
        # 1. warm start failed: retry cold from the same primal point (routine, not a false infeasibility)
        if kind != "cold":
            self.n_warm_retries += 1
            sol, info, z, lxo, lgo, viol = attempt(z0, primary=True)
            if info["status"] in _OK_STATUS and viol <= tol:
                return done(sol, z, lxo, lgo, viol, "warm-retry", info0,
                            note=f"warm start {info0['status']}; cold retry ok")
        # 2. status says failure but is the returned point feasible?  polish it
        if viol <= tol:
            sol2, info, z2, lxo2, lgo2, viol2 = attempt(z, primary=False)
            self.n_false_infeasible += 1
            if info["status"] in _OK_STATUS and viol2 <= tol:
                return done(sol2, z2, lxo2, lgo2, viol2, "corrected", info0,
                            note=f"IPOPT {info0['status']} but its point is feasible; polished")
            return done(sol, z, lxo, lgo, viol, "corrected", info0,
                        note=f"IPOPT {info0['status']} but its point is feasible (violation {viol:.2g})")
        # 3. the solver-independent test of (5.41)-(5.44)
        rho = float(np.linalg.norm(x_j[:pr.p]))
        if ball:
            cert = witness_hint or feasibility_oracle(pr.outer_vertices(h), rho, pr.D_p, pr.d1)
        else:   # (P8): (5.41)-(5.42) alone are always feasible - a far-away PSSS
            cert = FeasibilityResult(True, math.inf, None, None, "trivial")
        if not cert.feasible:
            self.n_confirmed_infeasible += 1
            res = SubproblemResult(h, Ns if Ns is not None else h, False, math.inf, None, None, None, None, None,
                                   viol, "infeasible", kind, info0["status"], info0["iter"], total_iter,
                                   n_solves, t_all, cert.margin,
                                   f"IPOPT {info0['status']} (violation {viol:.2g}); {cert.method} margin "
                                   f"{cert.margin:.3g}")
            self.log.append(res.summary())
            return res
        self.n_false_infeasible += 1
        if cert.c is not None:
            starts = [self.seed_from_witness(h, x_j, cert.c, cert.r_s)]
        else:
            starts = []
        starts += [self.heuristic_start(h, x_j, angle_offset=a) for a in (0.0, 0.5, -0.5, 1.5, -1.5)]
        best = None
        for zs in starts:
            sol, info, z, lxo, lgo, viol = attempt(zs, primary=False)
            if info["status"] in _OK_STATUS and viol <= tol:
                return done(sol, z, lxo, lgo, viol, "corrected", info0, cert.margin,
                            f"IPOPT {info0['status']}; {cert.method} witness (margin {cert.margin:.3g}); re-solved")
            if viol <= tol and (best is None or self.objective(h, x_j, sol) < best[0]):
                best = (self.objective(h, x_j, sol), sol, z, lxo, lgo, viol)
        # 4. r_s fixed at the witness: convex; then polish with r_s free
        if cert.r_s is not None:
            sol, info, z, lxo, lgo, viol = attempt(starts[0], primary=False, s_fixed=cert.r_s)
            if viol <= tol:
                sol2, info2, z2, lxo2, lgo2, viol2 = attempt(z, primary=False)
                if info2["status"] in _OK_STATUS and viol2 <= tol and \
                        self.objective(h, x_j, sol2) <= self.objective(h, x_j, sol) + 1e-9:
                    return done(sol2, z2, lxo2, lgo2, viol2, "corrected", info0, cert.margin,
                                "witness r_s fixed (convex), then polished")
                return done(sol, z, None, None, viol, "corrected", info0, cert.margin,
                            "witness r_s fixed (convex); polish failed")
            sol = self.unpack(h, starts[0])
            viol = self.violation(h, x_j, sol, ball=ball)
            if viol <= tol:
                return done(sol, starts[0], None, None, viol, "corrected", info0, cert.margin,
                            "witness point itself (all re-solves failed)")
        if best is not None:
            return done(best[1], best[2], best[3], best[4], best[5], "corrected", info0, cert.margin,
                        "feasible non-converged point")
        raise SolverError(f"(P-MPC) h={h}: feasible by the oracle (margin {cert.margin:.3g}) but no feasible "
                          f"point was found")

    def solve_multistart(self, h: int, x_j, *, ball: bool = True, n_starts: int = 6, Ns: int | None = None,
                         extra_starts: Sequence[np.ndarray] = ()) -> SubproblemResult:
        """Best of several cold starts (boundary angles spread around ``x_j``) - for first solves."""
        offsets = np.linspace(-np.pi, np.pi, n_starts, endpoint=False) if n_starts > 1 else [0.0]
        best = None
        for z0 in [self.heuristic_start(h, x_j, angle_offset=float(a)) for a in offsets] + list(extra_starts):
            r = self.solve(h, x_j, start={"z": z0, "kind": "cold"}, ball=ball, Ns=Ns)
            if r.feasible and (best is None or r.value < best.value):
                best = r
            if not r.feasible:
                return r                      # confirmed infeasible: the same for every start
        return best


# ============================================================================ controllers
@dataclass
class StepPlan:
    """What a controller planned at step ``j`` (for figures like Figs. 5.6-5.7).

    ``x_outer`` (Ns*-j+1, n) planned states under (5.59)/(5.27); ``x_inner`` (T+1, n) planned inner
    states from ``r_0^i`` under (5.26); ``psss`` / ``psts`` position polygons (k, p) of
    ``r_Ns + W^o``, ``r_N + W^i``; ``values`` maps each solved ``Ns`` to ``J_MPC(Ns)`` (inf when
    infeasible).
    """

    j: int
    x: np.ndarray
    Ns_star: int | None
    cost: float | None
    r_Ns: np.ndarray | None = None
    r_s: np.ndarray | None = None
    r0i: np.ndarray | None = None
    r_N: np.ndarray | None = None
    x_outer: np.ndarray | None = None
    x_inner: np.ndarray | None = None
    psss: np.ndarray | None = None
    psts: np.ndarray | None = None
    values: dict = field(default_factory=dict)


class _ControllerBase:
    """Common interface: ``reset(x0)``, ``control(k, measurement) -> u_k``.

    ``measurement`` is ``x_k`` while the controller has not switched and ``None`` afterwards (the inner
    stage is open loop).  Attributes: ``switched``, ``switch_step``, ``switch_reason``, ``N``
    (terminal step, known once switched), ``step_times`` (s) and ``step_iterations`` (IPOPT
    iterations) per control call, ``plans`` (:class:`StepPlan` per outer step), ``false_infeasible``.
    """

    name = "base"

    def __init__(self, problem: DeniedAreaProblem):
        self.problem = problem
        self.reset(problem.x0)

    def reset(self, x0=None) -> None:
        self.x0 = self.problem.x0 if x0 is None else v.vector(x0, "x0", self.problem.n)
        self.switched = False
        self.switch_step: int | None = None
        self.switch_reason = ""
        self.N: int | None = None
        self.step_times: list[float] = []
        self.step_iterations: list[int] = []
        self.plans: list[StepPlan] = []
        self.false_infeasible = 0
        self._inner_u: np.ndarray | None = None
        self.inner_plan: P7Result | None = None

    def _switch(self, k: int, reason: str, inner_u: np.ndarray) -> None:
        self.switched = True
        self.switch_step = int(k)
        self.switch_reason = reason
        self.N = int(k) + self.problem.inner_steps
        self._inner_u = np.asarray(inner_u, float)

    def _inner(self, k: int) -> np.ndarray:
        i = k - self.switch_step
        if not 0 <= i < len(self._inner_u):
            raise ConfigError(f"k: {k} is beyond the terminal step N = {self.N}")
        return self._inner_u[i].copy()

    def control(self, k: int, measurement) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


class NominalController(_ControllerBase):
    """(5.5): the (EP5) plan for a fixed ``Ns`` (default: the best (EP5) over ``Ns``).

    Outer stage (5.5a) ``u_k = -H_k x_k - L_k rbar_Ns`` with the measured ``x_k`` (``feedback=True``,
    the form (5.8a)) or with the planned noiseless ``xbar_k`` (``feedback=False``, open loop); inner
    stage (5.5b) from the *planned* ``rbar_Ns`` to ``rbar_N`` (no measurement after switching).
    """

    name = "nominal"

    def __init__(self, problem: DeniedAreaProblem, Ns: int | None = None, *, feedback: bool = True):
        self.plan = problem.best_nominal_plan() if Ns is None else problem.nominal_plan(Ns)
        self.feedback = bool(feedback)
        super().__init__(problem)

    def reset(self, x0=None) -> None:
        super().reset(x0)
        if not np.allclose(self.x0, self.problem.x0):
            raise ConfigError("x0: NominalController plans for the problem's x0 only")

    def control(self, k: int, measurement) -> np.ndarray:
        t0 = time.perf_counter()
        pl, pr = self.plan, self.problem
        if self.switched:
            u = self._inner(k)
        elif k < pl.Ns:
            x = np.asarray(measurement, float) if self.feedback else pl.x[k]
            u = pr.outer_control(x, pl.Ns - k, pl.r_Ns)
            if k == 0:
                self.plans.append(StepPlan(0, self.x0.copy(), pl.Ns, pl.value, pl.r_Ns, None, pl.r_Ns, pl.r_N,
                                           pl.x[: pl.Ns + 1], pl.x[pl.Ns:], pr.position(pl.r_Ns)[None, :],
                                           pr.position(pl.r_N)[None, :]))
        else:
            self._switch(k, f"planned switching time Ns={pl.Ns} (EP5)", pl.u[pl.Ns:])
            u = self._inner(k)
        self.step_times.append(time.perf_counter() - t0)
        self.step_iterations.append(0)
        return u


class RobustPlanController(_ControllerBase):
    """(P8) once at ``k = 0`` for a fixed ``Ns`` (default: best (P8) value over ``Ns``), (5.25) with the
    measured state, then (P7) from the measured switching state ``x_Ns`` and (5.26) open loop."""

    name = "robust-plan"

    def __init__(self, problem: DeniedAreaProblem, Ns: int | None = None, *, n_starts: int = 6,
                 solver: PMPCSolver | None = None):
        self.Ns_fixed = Ns
        self.n_starts = n_starts
        self.solver = solver or PMPCSolver(problem)
        self._cache: dict = {}
        super().__init__(problem)

    def plan_for(self, x0) -> SubproblemResult:
        key = tuple(np.round(np.asarray(x0, float), 15))
        if key not in self._cache:
            self._cache[key] = self.problem_p8(x0)
        return self._cache[key]

    def problem_p8(self, x0) -> SubproblemResult:
        pr = self.problem
        horizons = [self.Ns_fixed] if self.Ns_fixed is not None else list(pr.horizons)
        best, prev = None, None
        for h in horizons:
            extra = [] if prev is None else [np.concatenate([prev.z, np.zeros(pr.n)])]
            r = self.solver.solve_multistart(h, x0, ball=False, n_starts=self.n_starts, extra_starts=extra)
            prev = r
            if best is None or r.value < best.value:
                best = r
        return best

    def reset(self, x0=None) -> None:
        super().reset(x0)
        self.p8 = None

    def control(self, k: int, measurement) -> np.ndarray:
        t0 = time.perf_counter()
        pr = self.problem
        it = 0
        if self.switched:
            u = self._inner(k)
        else:
            if self.p8 is None:
                n0 = len(self.solver.log)
                self.p8 = self.plan_for(self.x0)
                it = sum(e["iterations"] for e in self.solver.log[n0:])
                p8 = self.p8
                Xo = pr.outer_trajectory(self.x0, p8.h, p8.r_Ns)
                ui, Xi = pr.inner_controls(p8.r0i, p8.r_N)
                self.plans.append(StepPlan(0, self.x0.copy(), p8.h, p8.value, p8.r_Ns, p8.r_s, p8.r0i, p8.r_N, Xo,
                                           Xi, pr.position(p8.r_Ns) + pr.outer_vertices(p8.h),
                                           pr.position(p8.r_N) + pr.inner_vertices))
            Ns = self.p8.h
            if k < Ns:
                u = pr.outer_control(np.asarray(measurement, float), Ns - k, self.p8.r_Ns)
            else:
                p7 = pr.solve_p7(np.asarray(measurement, float))
                self.inner_plan = p7
                it += p7.iterations
                self._switch(k, f"planned switching time Ns={Ns} (P8)", p7.u)
                u = self._inner(k)
        self.step_times.append(time.perf_counter() - t0)
        self.step_iterations.append(it)
        return u


class RobustMPCController(_ControllerBase):
    """Variable-horizon robust MPC of Section 5.4.

    At step ``j`` (not switched): solve (P-MPC(Ns)) for ``Ns = j+h``, ``h`` in ``problem.horizons``
    ascending, stop at the first confirmed infeasible one (Proposition 5.1), pick ``Ns*`` by (5.60) and
    apply (5.59).  If no candidate is feasible (Definition 5.2) or none is left (``j >= Ns_max``,
    "Ns_max reached"): switch, solve (P7) from ``x_j`` and apply (5.26) open loop for ``inner_steps``
    steps (``N = j + inner_steps``).

    ``warm_start=False`` keeps the primal seeds but uses cold IPOPT options; ``seed_starts=False``
    starts every sub-problem from the heuristic point (both for comparisons only).

    ``switch_rule="planned"`` (not in the thesis) also switches when the previous step's plan had
    ``Ns* = j``, i.e. the agent has just arrived in the PSSS it planned for.  With the default rule
    (Definition 5.2) the outer stage goes on as long as *some* switching time is feasible, however
    expensive: near the boundary the only feasible plan is often a one-step (``h = 1``) dead-beat
    manoeuvre costing far more than the whole approach (see the report in the tests).

    ``nlp_solver="sqpmethod"`` solves the primary sub-problems with CasADi's SQP method instead of
    IPOPT (re-solves after a failure still use IPOPT).

    ``solves`` keeps, per step, the :meth:`SubproblemResult.summary` of every sub-problem (IPOPT
    iterations, kind of start, outcome); ``false_infeasible`` counts the corrected ones.
    """

    name = "robust-mpc"

    def __init__(self, problem: DeniedAreaProblem, *, ipopt_options: dict | None = None, warm_start: bool = True,
                 confirm: bool = True, n_starts: int = 6, early_stop: bool = True, build: bool = True,
                 switch_rule: str = "definition-5.2", seed_starts: bool = True, nlp_solver: str = "ipopt"):
        if switch_rule not in ("definition-5.2", "planned"):
            raise ConfigError(f"switch_rule: must be 'definition-5.2' or 'planned', got {switch_rule!r}")
        self.solver = PMPCSolver(problem, ipopt_options=ipopt_options, warm_start=warm_start, confirm=confirm,
                                 nlp_solver=nlp_solver)
        self.n_starts = int(n_starts)
        self.early_stop = bool(early_stop)
        self.switch_rule = switch_rule
        self.seed_starts = bool(seed_starts)
        if build:
            self.solver.build_all()
        super().__init__(problem)

    def reset(self, x0=None) -> None:
        super().reset(x0)
        self.solves: list[list[dict]] = []
        self._prev: dict[int, SubproblemResult] = {}     # Ns -> result at the previous step
        self.solver.reset_counters()

    def candidates(self, j: int) -> list[int]:
        """Switching times ``Ns > j`` with ``Ns - j`` a candidate horizon and ``Ns <= Ns_max``, ascending."""
        return [j + h for h in self.problem.horizons if j + h <= self.problem.Ns_max]

    def _step(self, j: int, x: np.ndarray) -> tuple[dict[int, SubproblemResult], int | None, str]:
        S = self.solver
        results: dict[int, SubproblemResult] = {}
        infeasible_at, note = None, ""
        prev_same_step: SubproblemResult | None = None
        for Ns in self.candidates(j):
            h = Ns - j
            start = None
            old = self._prev.get(Ns)
            if old is not None and old.feasible and old.h == h + 1 and old.z is not None:
                start = S.convert_start(old, h, kind="warm-shift")
            elif prev_same_step is not None and prev_same_step.feasible and prev_same_step.z is not None:
                start = S.convert_start(prev_same_step, h, kind="warm-Ns")
            if start is not None and not S.warm_start:
                start = {"z": start["z"], "kind": "cold"}          # primal seed, cold IPOPT options
            if not self.seed_starts:
                start = {"z": S.heuristic_start(h, x), "kind": "cold"}   # no seed at all (for comparisons)
            if start is None and j == 0 and not self._prev:
                r = S.solve_multistart(h, x, n_starts=self.n_starts, Ns=Ns)
            else:
                r = S.solve(h, x, start=start, Ns=Ns)
            results[Ns] = r
            prev_same_step = r
            if not r.feasible:
                infeasible_at = Ns
                note = f"confirmed infeasible at Ns={Ns} (margin {r.margin:.3g})" if r.margin is not None else \
                    f"infeasible at Ns={Ns} ({r.note})"
                if self.early_stop:
                    break
        return results, infeasible_at, note

    def control(self, k: int, measurement) -> np.ndarray:
        t0 = time.perf_counter()
        pr = self.problem
        it = 0
        if self.switched:
            u = self._inner(k)
            self.solves.append([])
        else:
            x = np.asarray(measurement, float)
            last = self.plans[-1].Ns_star if self.plans else None
            if self.switch_rule == "planned" and last == k:
                results, infeasible_at, note = {}, None, f"planned switching time Ns*={k} reached"
            elif not self.candidates(k):
                results, infeasible_at, note = {}, None, "Ns_max reached"
            else:
                fi0 = self.solver.n_false_infeasible
                results, infeasible_at, note = self._step(k, x)
                self.false_infeasible += self.solver.n_false_infeasible - fi0
            self.solves.append([r.summary() for r in results.values()])
            it = sum(r.iterations for r in results.values())
            feas = {Ns: r for Ns, r in results.items() if r.feasible}
            values = {Ns: (r.value if r.feasible else math.inf) for Ns, r in results.items()}
            if feas:
                Ns_star = min(feas, key=lambda q: feas[q].value)                     # (5.60)
                r = feas[Ns_star]
                u = pr.outer_control(x, Ns_star - k, r.r_Ns)                         # (5.59)
                ui, Xi = pr.inner_controls(r.r0i, r.r_N)
                self.plans.append(StepPlan(k, x.copy(), Ns_star, r.value, r.r_Ns, r.r_s, r.r0i, r.r_N,
                                           pr.outer_trajectory(x, Ns_star - k, r.r_Ns), Xi,
                                           pr.position(r.r_Ns) + pr.outer_vertices(Ns_star - k),
                                           pr.position(r.r_N) + pr.inner_vertices, values))
                self._prev = {Ns: r for Ns, r in results.items() if r.feasible}
            else:
                reason = note or "no feasible switching time"
                if note.startswith("confirmed") or note.startswith("infeasible"):
                    reason = f"Definition 5.2: {note}"
                p7 = pr.solve_p7(x)
                self.inner_plan = p7
                it += p7.iterations
                self.plans.append(StepPlan(k, x.copy(), None, None, values=values))
                self._switch(k, reason, p7.u)
                u = self._inner(k)
        self.step_times.append(time.perf_counter() - t0)
        self.step_iterations.append(it)
        return u


# ============================================================================ examples
def thesis_example(*, Ts: float = 0.1, Ns_max: int = 30, inner_steps: int = 5, **kwargs) -> DeniedAreaProblem:
    """Section 5.5, (5.61)-(5.63): double integrator, Q = I, R = I, d1 = 4, d2 = 2,
    x0 = [10, 0, 2, -5], W = [-0.1, 0.1]^4."""
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2)])
    G = np.vstack([np.eye(4), -np.eye(4)])[[0, 4, 1, 5, 2, 6, 3, 7]]          # (5.63) row order
    g = np.full(8, 0.1)
    return DeniedAreaProblem(A, B, Ts, np.eye(4), np.eye(2), np.eye(2), 4.0, 2.0, [10.0, 0.0, 2.0, -5.0],
                             (G, g), Ns_max=Ns_max, inner_steps=inner_steps, **kwargs)


def example_3d(*, Ts: float = 0.1, Ns_max: int = 20, inner_steps: int = 5, **kwargs) -> DeniedAreaProblem:
    """A 3-D analogue (p = 3) of the thesis example: 3-D double integrator, W = [-0.05, 0.05]^6."""
    Z, I = np.zeros((3, 3)), np.eye(3)
    A = np.block([[Z, I], [Z, Z]])
    B = np.vstack([Z, I])
    return DeniedAreaProblem(A, B, Ts, np.eye(6), np.eye(3), np.eye(3), 4.0, 2.0,
                             [8.0, 0.0, 1.0, 1.0, -3.0, 0.0], Polytope.box([0.05] * 6),
                             Ns_max=Ns_max, inner_steps=inner_steps, **kwargs)
