"""The robust MPC sub-problem (P-MPC(Ns)) and the robust plan (P8): the NLP and its confirmed solver.

:class:`PMPCSolver` solves (P-MPC(Ns)) at a step ``j``, built symbolically once per horizon
``h = Ns - j`` (CasADi ``nlpsol`` + IPOPT, parameters ``x_j`` and the set data), and never trusts
an IPOPT failure without confirming it.

The sub-problem (P-MPC(Ns)) as solved
-------------------------------------
Variables ``r = r_{Ns|j}`` (n), ``s`` = position of ``r_{s|j}`` (p; only the position of ``r_s``
enters (5.41)-(5.42) because ``D`` weighs positions only), ``r_0^i`` (n), ``r_N`` (n) and the lifted
perturbations ``w_0..w_{h-1}`` (each n), with ``r_0^i = r + sum_m M_m w_m``, ``M_m = Phibar_[Ns](Ns, Ns-m)``
(block ``m`` is the perturbation applied ``m + 1`` steps before switching; see :mod:`twostage.sets`):
the constraint ``G^o (r_0^i - r_Ns) <= g^o`` of (P-MPC) is imposed in this lifted form, with
``w_m in W`` (simple bounds for a box ``W``, ``G_W w_m <= g_W`` otherwise); the 4-D (6-D) facets of
``W^o`` are never enumerated.  The vertex constraints (5.41), (5.44),
(5.24) see a vertex only through its position, so they are imposed at the vertices of the exact
position projections of ``W^o`` (2-D polygons from :class:`twostage.sets.PropagatedSets` for
``p = 2``; for ``p = 3`` the 3-D projections are built here by Minkowski sums of the projected terms)
- equivalent to the thesis's 4-D vertex lists, since (5.41) is affine and (5.44), (5.24) convex in
the vertex.  Vertex lists are padded to one fixed count (over all horizons) with the polygon's
vertex mean, an interior point whose constraints are implied by the vertices (never active), so the
constraint vector has the same layout for every horizon and the duals carry over between horizons.

Deviations from the text (all deliberate)
------------------------------------------
* Short horizons (``h < c``) get the reachability equalities of :class:`twostage.denied.problem.OuterTerms`.
* Dead-beat saturation (see :mod:`twostage.denied.problem`): ``W^o`` is the same set for every
  horizon ``h >= c``, so Proposition 5.1's early stop triggers at ``Ns = j + 1``, at ``Ns = j + 2`` or
  never.  The lifted variables of the (numerically ~1e-15) terms are fixed at ``w_m = 0`` (in ``W``),
  as in the fast path (:func:`kept_blocks`); the own check still uses the full lifted map.
* The vertex inequalities (5.41), (5.44), (5.24) are imposed with a relative back-off
  :data:`twostage.denied.problem.BACKOFF` (1e-7) so that IPOPT's tolerances cannot leave a PSSS
  vertex a hair inside the denied area (a vertex perturbation would land exactly there).
* (P-MPC(Ns)) at ``j`` uses ``Xi^D`` of the horizon ``Ns - j`` (cost-to-go from ``x_j``, lookup (5.28)).

Confirmation of an infeasibility
--------------------------------
An IPOPT failure is never trusted (cf. Fig. 5.9): the returned point is checked against every
constraint here; if it violates them, the solver-independent test of (5.41)-(5.44)
(:func:`twostage.denied.oracle.feasibility_oracle`; exact in 2-D) decides.  If that test finds a
witness ``(c, r_s)``, (P-MPC(Ns)) is re-solved from it (and from other starts; finally with ``r_s``
fixed at the witness, which makes the problem convex, then polished with ``r_s`` free) and the event
is counted as a *false infeasibility*.  The other constraints of (P-MPC) are always satisfiable
(``r_0^i = r_Ns``, ``w = 0``; (5.24) is checked once when the problem is built).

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
from typing import Sequence

import numpy as np

from twostage.denied import pmpc_model
from twostage.denied.oracle import FeasibilityResult, feasibility_oracle, problem_oracle  # noqa: F401
from twostage.denied.problem import BACKOFF, IPOPT_DEFAULTS, IPOPT_WARM, SQP_DEFAULTS, DeniedAreaProblem
from twostage.errors import ConfigError, SolverError

__all__ = ["PMPCSolver", "SubproblemResult", "kept_blocks", "resize_blocks", "DROP_TOL"]

#: IPOPT return statuses taken as a solve (the point is checked anyway).
_OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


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


def resize_blocks(v: np.ndarray, h: int, h_new: int, n: int) -> np.ndarray:
    """A vector in the IPOPT layout ``[head, w_0 .. w_{h-1}]`` (``n`` entries per block) resized to ``h_new``
    blocks: the first ``min(h, h_new)`` kept, the new ones zero.

    Parameters
    ----------
    v : (len(head) + h n,) array
        A primal point (or its bound multipliers) of horizon ``h``.
    h, h_new : int
        The old and the new horizon.
    n : int
        The state dimension (entries per block).

    Returns
    -------
    (len(head) + h_new n,) array
    """
    head = len(v) - h * n
    out = np.zeros(head + h_new * n)
    nb = head + n * min(h, h_new)
    out[:nb] = v[:nb]
    return out


#: Blocks ``M_m`` of the lifted map whose entries are below this fraction of the largest block's are
#: dropped (``w_m = 0``, which is in ``W``): the dead-beat blocks ``m >= c`` of the thesis's controller
#: (round-off of exact zeros).
DROP_TOL = 1e-12


def kept_blocks(M: np.ndarray, n: int) -> list[int]:
    """The blocks ``m`` of the lifted map ``M = [M_0 .. M_{h-1}]`` (n, h n) that are kept (largest entry
    above :data:`DROP_TOL` of the largest block's); the others are fixed at ``w_m = 0``.

    Parameters
    ----------
    M : (n, h n) array
    n : int

    Returns
    -------
    list of int
    """
    h = M.shape[1] // n
    norms = [float(np.max(np.abs(M[:, b * n:(b + 1) * n]))) for b in range(h)]
    top = max(norms, default=0.0)
    return [b for b in range(h) if norms[b] > DROP_TOL * top]


# ============================================================================ the NLP
class _NLP:
    """One CasADi/IPOPT instance of (P-MPC(Ns)) (``ball=True``) or (P8) (``ball=False``) for horizon h.

    ``z = [r (n), s (p), r_0^i (n), r_N (n), w (h n)]``; parameters ``x_j, Xi1, Xi2, Xi3, V^o, V^i``
    (and ``s`` when ``fixed_s``); the lifted maps ``M = [M_0 .. M_{h-1}]`` are constants of the
    instance.  Blocks whose map vanishes (:func:`kept_blocks`: the dead-beat blocks, ~1e-15) are fixed
    at ``w_m = 0`` and are not variables of the CasADi instance (``xsel``, ``gsel`` select its variables
    and rows from the full layout, in which everything else is written), so horizons with the same kept
    maps share one instance: the build no longer grows with ``Ns_max``.  ``g = [(5.41) m_o, (5.42) 1, (5.44) m_o (ball), (5.24) m_i,
    r_0^i - r - M w = 0 (n), (G_W w_m <= g_W) h mW (non-box W)]``; the ``h``-dependent rows come
    last, so the constraint layout (and the duals) carry over between horizons.  Keeping ``r_0^i``
    as a variable keeps the Hessian sparse (``w`` enters linearly through the equality only).
    """

    def __init__(self, pr: DeniedAreaProblem, h: int, *, ball: bool, warm: bool, fixed_s: bool,
                 ipopt_options: dict, nlp_solver: str = "ipopt", shared: dict | None = None):
        import casadi as ca
        n, p = pr.n, pr.p
        mo, mi = pr.sets.m_outer, pr.sets.m_inner
        self.h, self.ball, self.fixed_s = h, ball, fixed_s
        self.n, self.p = n, p
        Mfull = pr.sets.lifted(h)
        self.kept = kept_blocks(Mfull, n)     # w blocks of vanishing maps are fixed at 0 (in W: 0 in W)
        q = len(self.kept)
        terms = pr.outer_terms(h)
        self.n_reach = terms.N.shape[1]
        self.box = pr.W.box_bounds
        Gw, gw = pr.W.H
        self.mW = 0 if self.box is not None else Gw.shape[0]
        self._layout(pr, h, n, p, mo, mi, ball, fixed_s)
        Mk = np.hstack([Mfull[:, b * n:(b + 1) * n] for b in self.kept]) if q else np.zeros((n, 0))
        # the instance depends on h only through the kept maps and the reachability rows: horizons with the
        # same ones share one (every h >= c for a dead-beat loop)
        key = (Mk.tobytes(), terms.N.tobytes(), terms.Vt.tobytes() if self.n_reach else b"", ball, warm, fixed_s,
               tuple(sorted(ipopt_options.items())), nlp_solver)
        if shared is not None and key in shared:
            self.solver = shared[key]
            return
        r = ca.SX.sym("r", n)
        s = ca.SX.sym("s", p)
        r0 = ca.SX.sym("r0", n)
        rN = ca.SX.sym("rN", n)
        w = ca.SX.sym("w", q * n)
        x = ca.SX.sym("x", n)
        Xi1, Xi2, Xi3 = ca.SX.sym("Xi1", n, n), ca.SX.sym("Xi2", n, n), ca.SX.sym("Xi3", n, n)
        M = ca.DM(Mk)                           # the kept lifted maps: constants of the instance
        Vo = ca.SX.sym("Vo", mo, p)
        Vi = ca.SX.sym("Vi", mi, p)
        rows = pmpc_model.definition(                                        # the one definition of (P-MPC)
            pr, r=r, s=s, r0=r0, rN=rN, w=w, x=x, Xi1=Xi1, Xi2=Xi2, Xi3=Xi3, Vo=Vo, Vi=Vi, M=M if q else None,
            q=q, ball=ball, sphere=not fixed_s, W=(ca.DM(Gw), ca.DM(gw)) if self.box is None else None,
            reach=(ca.DM(terms.N.T), ca.DM(terms.Vt)) if self.n_reach else None)
        f, g = rows.f, rows.all()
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
        if shared is not None:
            shared[key] = self.solver

    def _layout(self, pr, h, n, p, mo, mi, ball, fixed_s):
        """Bounds in the full layout (every ``w`` block) and the indices of the instance's own variables
        and rows (``xsel``, ``gsel``: the kept blocks)."""
        self.n_g_fixed = mo + (0 if fixed_s else 1) + (mo if ball else 0) + mi + n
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
        head, nf = nz - h * n, self.n_g_fixed
        self.xsel = np.r_[np.arange(head), [head + b * n + i for b in self.kept for i in range(n)]].astype(int)
        self.gsel = np.r_[np.arange(nf), [nf + b * self.mW + i for b in self.kept for i in range(self.mW)],
                          np.arange(ng - self.n_reach, ng)].astype(int)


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
        self._solvers: dict = {}             # CasADi instances shared by horizons of the same structure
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
                                   nlp_solver=self.nlp_solver if primary else "ipopt", shared=self._solvers)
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
        c1 = pr.area.center
        xp = pr.positions(x_j) - c1
        u = xp / max(np.linalg.norm(xp), 1e-12)
        if angle_offset:
            cth, sth = math.cos(angle_offset), math.sin(angle_offset)
            u = u.copy()
            u[0], u[1] = cth * u[0] - sth * u[1], sth * u[0] + cth * u[1]
        s = pr.d1 * u / float(np.sqrt(u @ pr.D_p @ u))
        rho = float(np.linalg.norm(xp))
        rad = 0.5 * (np.linalg.norm(s) + rho)
        c = u * max(rad, np.linalg.norm(s) + 1e-3) - pr.outer_vertices(h).mean(axis=0)
        return self.seed_from_witness(h, x_j, c + c1, s + c1)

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
        n = self.pr.n
        h = res.h
        old = self.nlp(h, ball=ball)
        new = self.nlp(h_new, ball=ball)
        z = resize_blocks(res.z, h, h_new, n)
        if res.lam_x is None or res.lam_g is None:
            return {"z": z, "kind": "cold"}
        lam_x = resize_blocks(res.lam_x, h, h_new, n)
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
        xs, gs = nl.xsel, nl.gsel                 # the instance's variables and rows (kept w blocks)
        args = dict(x0=z0[xs], p=par, lbx=nl.lbx[xs], ubx=nl.ubx[xs], lbg=nl.lbg[gs], ubg=nl.ubg[gs])
        if warm:
            args.update(lam_x0=np.asarray(lam_x, float)[xs], lam_g0=np.asarray(lam_g, float)[gs])
        t0 = time.perf_counter()
        out = nl.solver(**args)
        dt = time.perf_counter() - t0
        st = nl.solver.stats()
        z = np.zeros(nl.nz)                       # the full layout: dropped blocks at w = 0
        z[xs] = np.array(out["x"]).ravel()
        sol = self.unpack(h, z, s_fixed=s_fixed)
        info = dict(status=str(st.get("return_status", "")), iter=int(st.get("iter_count", 0)), time=dt,
                    kind="warm" if warm else "cold")
        if s_fixed is not None:       # re-embed s into the full layout
            z = self.pack(sol["r"], sol["s"], sol["r0"], sol["rN"], sol["w"])
            lam_x_out = None
            lam_g_out = None
        else:
            lam_x_out, lam_g_out = np.zeros(nl.nz), np.zeros(nl.ng)
            lam_x_out[xs] = np.array(out["lam_x"]).ravel()
            lam_g_out[gs] = np.array(out["lam_g"]).ravel()
        return sol, info, z, lam_x_out, lam_g_out, st

    # ------------------------------------------------------------------ confirmed solve
    def solve(self, h: int, x_j, *, start: dict | None = None, ball: bool = True, Ns: int | None = None,
              witness_hint: FeasibilityResult | None = None) -> SubproblemResult:
        """(P-MPC(Ns)) with ``h = Ns - j`` from state ``x_j`` (``ball=False``: (P8)), confirmed.

        Parameters
        ----------
        h : int
            The horizon ``Ns - j`` (one of ``problem.horizons``).
        x_j : array_like
            The current state.
        start : dict, optional
            ``{"z": .., "lam_x": .., "lam_g": .., "kind": "warm-Ns" | "warm-shift"}`` (duals optional)
            or None (heuristic cold start).
        ball : bool
            Impose (5.44) (P-MPC) or not (P8).
        Ns : int, optional
            The switching time recorded in the result (default ``h``).
        witness_hint : FeasibilityResult, optional
            A precomputed oracle result to use instead of running :func:`feasibility_oracle` on failure.

        Returns
        -------
        SubproblemResult
            Feasible (confirmed by the own constraint check) with the solution, or confirmed infeasible.

        Raises
        ------
        twostage.SolverError
            The oracle finds the sub-problem feasible but no re-solve reaches a feasible point.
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
        if ball:
            cert = witness_hint or problem_oracle(pr, h, x_j)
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
        """Best of several cold starts (boundary angles spread around ``x_j``) - for first solves.

        Parameters
        ----------
        h, x_j, ball, Ns
            As for :meth:`solve`.
        n_starts : int
            Cold starts.
        extra_starts : sequence of arrays
            Further primal starts.

        Returns
        -------
        SubproblemResult
            The best feasible solve, or the first confirmed infeasible one.
        """
        offsets = np.linspace(-np.pi, np.pi, n_starts, endpoint=False) if n_starts > 1 else [0.0]
        best = None
        for z0 in [self.heuristic_start(h, x_j, angle_offset=float(a)) for a in offsets] + list(extra_starts):
            r = self.solve(h, x_j, start={"z": z0, "kind": "cold"}, ball=ball, Ns=Ns)
            if r.feasible and (best is None or r.value < best.value):
                best = r
            if not r.feasible:
                return r                      # confirmed infeasible: the same for every start
        return best

