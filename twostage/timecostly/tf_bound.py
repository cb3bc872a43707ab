"""A proven global terminal time: branch and bound over ``tf in (t0, t0 + T]`` (issue 18).

The objective of (P3) is ``F(t) = J*(t) + phi(t - t0)`` with ``J*(t) = min_y f(t, y)``, ``f = outer(r0) +
V(t; r0, rf)`` over the fixed feasible set of (EP2) (``r0`` on the area's boundary, ``rf`` in the target) and
``V(tau; r0, rf) = 1/2 |Phi(tau) r0 - rf|^2_{Delta(tau)^-1}`` the minimum effort (EP1).

**Lower bound on an interval** ``[a, b]`` (semiconcavity).  With ``e = Phi r0 - rf``, ``nu = Delta^-1 e``
and ``Delta' = A Delta + Delta A^T + G`` (``G = B R^-1 B^T``), differentiating twice at fixed ``(r0, rf)``::

    V'  = nu^T A rf - 1/2 nu^T G nu                 (the envelope form of (4.43))
    V'' = w^T Delta^-1 w - nu^T A w,   w = A rf - G nu.

Let ``U`` be the best objective found (an upper bound) and ``Jh = U - phi(a - t0)``.  Every ``t`` of
``[a, b]`` with ``F(t) < U`` has ``J*(t) <= Jh``, so its minimiser lies in the set ``Y`` of pairs with
``outer(r0) <= Jh - V`` and ``V(t) <= Jh - min outer`` (the outer cost minimised over the area's boundary by its trust-region dual):
``r0`` in an ellipsoid, ``|nu(t)|`` and
``|Delta(t) nu(t)|`` bounded through ``lambda_min(Delta(a))``, ``lambda_max(Delta(b))`` (``Delta`` grows in
the Loewner order).  Norm bounds (in balanced coordinates, :func:`scipy.linalg.matrix_balance`) give
``M >= sup V''`` over ``[a, b] x Y``; then ``Jt(t) = min_{y in Y} f(t, y)`` is ``M``-semiconcave (an infimum
of functions whose second derivative is at most ``M``), equals ``J*`` wherever ``J* <= Jh`` and lies above
it elsewhere, so on ``[a, b]`` either ``F(t) >= U`` or::

    F(t) >= chord(t) - M/2 (t - a)(b - t),   chord through the certified lower bounds of F(a), F(b)

(``phi`` adds its own ``sup phi''``).  The lower bounds at the end points are the dual bounds of the
(EP2) certificates (:attr:`~twostage.qc2qp.P4Result.dual_bound`), never the primal values alone.  The
first interval ``(t0, b]`` has no ``F(t0)``: there ``|C e| >= gap - |C (Phi - I) r0|`` with ``gap`` the
distance between the area's boundary and the target, and ``V >= 1/2 |C e|^2 / lambda_max(C Delta(b) C^T)``.

**Branch and bound.** Start from a grid no coarser than a quarter of the half-period of the fastest mode
of ``A`` (the resolution below which ``J*`` cannot oscillate) and of the Hamiltonian; repeatedly split the
interval with the smallest lower bound at its midpoint (one certified (EP2) solve, which also lowers
``U``), until ``U - min(lower bounds) <= rtol |U|``, or an evaluation budget is spent (then the bracket is
reported as not proven).  All bounds are valid up to the accuracy of the (EP2) dual bounds and of
``expm``; the curvature bound is inflated by a small safety factor against rounding.
"""
from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla

from twostage.errors import SolverError
from twostage.linear.lq import gramian_factor, gramian_psd_factor, reachability_gramian, transition_matrix

__all__ = ["TfCertificate", "TfBounds", "certify_tf", "feasible", "mode_resolution", "TF_RTOL", "TF_BUDGET", "MAX_GRID"]

#: Default relative precision of the proof over ``tf`` (``solver.tf_rtol``).
TF_RTOL = 1e-6
#: Default number of (EP2) solves the branch and bound may add to the initial grid (``solver.tf_budget``).
TF_BUDGET = 20000
#: Largest initial grid the mode resolution may ask for.
MAX_GRID = 20000

#: The branch and bound is not started when a (coarse, pessimistic) estimate of the solves it needs exceeds
#: this multiple of the budget (e.g. gramians with condition 1e30: the bounds are useless there).
_HOPELESS = 100.0
#: Consecutive split points whose (EP2) fails before the branch and bound stops (no bound can be had there).
MAX_FAILED_SPLITS = 12
#: Safety factor on the curvature bound and relative slack on the end-point bounds (rounding).
_SAFETY = 1.0 + 1e-6
_SLACK = 1e-12


@dataclass
class TfCertificate:
    """The proof (or its failure) that the reported ``tf`` is global over ``(t0, t0 + T]``.

    Attributes
    ----------
    lower_bound, upper_bound : a valid lower bound of ``min F`` and the best objective found.
    proven : ``upper_bound - lower_bound <= rtol |upper_bound|``.
    rtol : the requested relative precision.
    intervals : the number of intervals of the final partition.
    evaluations : the (EP2) solves made by the branch and bound.
    resolution : the initial grid spacing (from the fastest mode).
    smallest_interval : the shortest interval that was split.
    reason : why no proof was obtained ("" when proven).
    tf : the best terminal time found.
    seconds : the wall time of the search (``wall_s`` in the dict, volatile).
    """

    lower_bound: float
    upper_bound: float
    proven: bool
    rtol: float
    intervals: int
    evaluations: int
    resolution: float
    smallest_interval: float
    reason: str = ""
    tf: float = math.nan
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"lower_bound": float(self.lower_bound), "upper_bound": float(self.upper_bound),
                "proven": bool(self.proven), "rtol": float(self.rtol), "intervals": int(self.intervals),
                "evaluations": int(self.evaluations), "resolution": float(self.resolution),
                "smallest_interval": float(self.smallest_interval), "reason": self.reason,
                "tf": float(self.tf), "wall_s": float(self.seconds)}


def mode_resolution(A: np.ndarray, Ham: np.ndarray | None, T: float) -> float:
    """A grid spacing no coarser than a quarter of the half-period of the fastest mode of ``A`` and of the
    Hamiltonian ``Ham`` (``|lambda|`` of each eigenvalue, oscillating or not), and at most ``T / 32``.

    Parameters
    ----------
    A : (n, n) array; Ham : (2n, 2n) array or None; T : the search length.

    Returns
    -------
    float
    """
    w = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
    if Ham is not None:
        w = max(w, float(np.max(np.abs(np.linalg.eigvals(Ham)))))
    h = T / 32.0
    if w > 0 and np.isfinite(w):
        h = min(h, math.pi / (4.0 * w))
    return h


def _poly_curvature(coeffs: tuple[float, ...] | None, ta: float, tb: float) -> float | None:
    """``max(0, sup phi'')`` on ``[ta, tb]`` for a polynomial (a bound by the coefficients), None otherwise."""
    if coeffs is None:
        return None
    s = max(abs(ta), abs(tb))
    tot = 0.0
    for k, c in enumerate(coeffs):
        if k >= 2 and c != 0.0:
            tot += abs(c) * k * (k - 1) * s ** (k - 2)
    return tot


def _exp(x: float) -> float:
    """``exp`` that saturates to ``inf`` instead of raising."""
    return math.exp(x) if x < 700 else math.inf


def _expm1(x: float) -> float:
    return math.expm1(x) if x < 700 else math.inf


def _norm(M: np.ndarray) -> float:
    return float(np.linalg.norm(M, 2)) if M.size else 0.0


class TfBounds:
    """The data-only constants of the lower bounds of :mod:`twostage.timecostly.tf_bound` for one solver.

    Parameters
    ----------
    solver : :class:`~twostage.timecostly.TimeCostlySolver`.
    """

    def __init__(self, solver):
        pr = solver.problem
        self.solver = solver
        self.problem = pr
        A, B = pr.system.A, pr.system.B
        n = A.shape[0]
        # balanced coordinates x = S xb (S diagonal): the norms below are taken there
        _, (sc, perm) = sla.matrix_balance(A, permute=False, separate=True)
        S = np.diag(sc)
        Si = np.diag(1.0 / sc)
        self.S, self.Si = S, Si
        self.Ab = Si @ A @ S
        self.Bb = Si @ B
        self.Gb = self.Bb @ np.linalg.solve(pr.R, self.Bb.T)
        self.nA = _norm(self.Ab)
        self.nG = _norm(self.Gb)
        oc = solver.outer
        x0 = pr.x0
        Xi3b = S @ oc.Xi3 @ S
        Xi2b = oc.Xi2 @ S
        affine = getattr(solver, "affine", None) is not None      # a reference state x_ref (A x_ref != 0)
        self.c0 = float(x0 @ oc.Xi1 @ x0) if not affine else solver.outer_const
        lam3 = float(np.min(np.linalg.eigvalsh(0.5 * (Xi3b + Xi3b.T))))
        self.ok = lam3 > 0 and np.isfinite(lam3)
        self.reason = "" if self.ok else "the outer-stage matrix Xi3 is not positive definite"
        self.Omin, self.r0s_norm, self.lam3 = -math.inf, math.inf, lam3  # no bound unless Xi3 > 0
        fe = getattr(solver, "free_end", None)
        if fe is not None:  # the free-end data (no inverse of an ill-conditioned Xi3): Xi3 = 1/2 (F F^T)^-1
            sF = float(np.linalg.norm(Si @ fe.F, 2))
            lam3 = 0.5 / (sF * sF) if sF > 0 else math.inf
            self.ok = bool(np.isfinite(lam3) and lam3 > 0)
            self.reason = "" if self.ok else "the outer-stage matrix Xi3 is not positive definite"
            if self.ok:
                m0, self.Omin = solver.free_end_point(fe)
                self.r0s_norm = float(np.linalg.norm(Si @ m0))
                self.lam3 = lam3 / _SAFETY
        elif self.ok:
            linb = Xi2b.T @ x0 if not affine else S @ solver.outer_lin     # the linear term in balanced r0
            r0s = -np.linalg.solve(Xi3b, linb)
            self.r0s_norm = float(np.linalg.norm(r0s))
            self.Omin = self.c0 + (float(x0 @ Xi2b @ r0s) if not affine else float(linb @ r0s))
            self.lam3 = lam3
        self.Cb = pr.selector @ S
        self.Oarea = self._outer_on_area() if self.ok else -math.inf
        self.gap = self._gap()
        self.coeffs = pr.time_cost.coefficients
        self.n = n
        self._cache: dict[float, dict] = {}
        self.reduced = bool(getattr(solver, "reduced", False)) and fe is not None
        if self.reduced:
            self._init_reduced(fe)

    # ------------------------------------------------------------------ the reduced form's curvature bound
    def _init_reduced(self, fe) -> None:
        """Constants of :meth:`curvature_reduced` (unbalanced coordinates)."""
        pr = self.problem
        A = pr.system.A
        C = pr.selector
        self.rS0 = fe.F @ fe.F.T
        self.rm0 = self.solver.free_end_point(fe)[0]
        self.rmu0 = C @ self.rm0
        self.rnA = _norm(A)
        self.rnC = _norm(C)
        self.rnCA = _norm(C @ A)
        self.rnCA2 = _norm(C @ A @ A)
        G = pr.system.B @ np.linalg.solve(pr.R, pr.system.B.T)
        self.rnG = _norm(G)

        def reach(e, q):  # max |y - q| over the ellipsoid e
            w = np.linalg.eigvalsh(np.asarray(e.shape, dtype=float))
            return float(np.linalg.norm(np.asarray(e.center, dtype=float) - q)) + e.radius / math.sqrt(float(w[0]))

        self._reach = reach
        self.rD0 = reach(pr.area, self.rmu0)

    def _rpoint(self, tau: float) -> dict:
        """``Sigma_yy(tau)`` of the reduced form (its smallest eigenvalue), ``mu_f``, ``|Phi m0|``, ``|Phi S0 C^T|``
        and ``|Sigma_x|`` (``Sigma_x = Phi S0 Phi^T + Delta``), cached."""
        key = ("r", tau)
        d = self._cache.get(key)
        if d is not None:
            return d
        pr = self.problem
        A, C = pr.system.A, pr.selector
        known = getattr(self.solver, "_red_mats", {}).get(pr.t0 + tau)   # Phi, Delta's factor of a solve
        if known is not None:
            Phi, Fd = known
        else:
            Phi = transition_matrix(A, tau)
            Fd = gramian_psd_factor(A, pr.system.B, pr.R, tau)
        PS = Phi @ self.rS0
        Sx = PS @ Phi.T + Fd @ Fd.T
        Syy = np.block([[C @ self.rS0 @ C.T, (C @ PS @ C.T).T], [C @ PS @ C.T, C @ Sx @ C.T]])
        G = pr.system.B @ np.linalg.solve(pr.R, pr.system.B.T)
        Sxd = A @ Sx + Sx @ A.T + G                       # Sigma_x' (exact at tau)
        Syd = np.block([[np.zeros((len(self.rmu0),) * 2), (C @ A @ PS @ C.T).T], [C @ A @ PS @ C.T, C @ Sxd @ C.T]])
        d = {"lmin": float(np.min(np.linalg.eigvalsh(0.5 * (Syy + Syy.T)))), "muf": C @ (Phi @ self.rm0),
             "pm": float(np.linalg.norm(Phi @ self.rm0)), "ps": _norm(PS @ C.T), "sx": _norm(Sx),
             "sxd": _norm(Sxd), "syd": _norm(Syd), "dmuf": float(np.linalg.norm(C @ A @ Phi @ self.rm0))}
        self._cache[key] = d
        return d

    def curvature_reduced(self, a: float, b: float, limit: bool = False) -> float:
        """``M >= sup f_tt + sup phi''`` on ``[a, b]`` for the reduced form ``f(t, y) = Omin + 1/2 (y - mu)^T
        Sigma_yy^-1 (y - mu)`` (positions ``y`` on the area's boundary and in the target: a bounded set, no level
        set needed).  With ``P = Sigma_yy^-1``: ``f_tt = mu'^T P mu' - 2 d^T P' mu' - d^T P mu'' + 1/2 d^T P'' d``,
        ``P' = -P S' P``, ``P'' = 2 P S' P S' P - P S'' P``; over the interval ``|Phi(s)| <= |Phi(a)| e^{|A| h}``,
        ``Sigma_x(s) = Phi(s - a) Sigma_x(a) Phi(s - a)^T + Delta(s - a)``, ``Sigma_x' = A Sigma_x + Sigma_x A^T + G``
        and ``lambda_min(Sigma_yy(s)) >= lambda_min(Sigma_yy(a or b)) - h sup |Sigma_yy'|`` (``inf`` when not
        positive: near ``t0``).  ``limit``: the same with ``lambda_min`` at the ends only (what the constant
        tends to once the interval is split; for the work estimate, not a bound)."""
        pr = self.problem
        ta, tb = a - pr.t0, b - pr.t0
        h = b - a
        mphi = _poly_curvature(self.coeffs, ta, tb)
        if mphi is None:
            return math.inf
        pa, pb = self._rpoint(ta), self._rpoint(tb)
        eA = _exp(self.rnA * h)
        pm = eA * pa["pm"]
        ps = eA * pa["ps"]
        sx = eA * eA * (pa["sx"] + h * self.rnG)          # sup |Sigma_x| on [a, b]
        sxd = min(2 * self.rnA * sx + self.rnG, pa["sxd"] + 2 * self.rnA * h * (2 * self.rnA * sx + self.rnG))
        sxdd = 2 * self.rnA * sxd                         # sup |Sigma_x''|
        ddmu = self.rnCA2 * pm                            # sup |mu_f''|
        dmu = pa["dmuf"] + h * ddmu                       # sup |mu_f'|
        ddS = self.rnCA2 * ps + self.rnC ** 2 * sxdd      # sup |Sigma_yy''|
        dS = min(pa["syd"], pb["syd"]) + h * ddS          # sup |Sigma_yy'|
        ell = max(pa["lmin"] - h * pa["syd"], pb["lmin"] - h * pb["syd"]) - 0.5 * h * h * ddS
        if limit:
            ell = max(pa["lmin"], pb["lmin"])
        if not ell > 0:
            return math.inf
        nP = 1.0 / ell
        Df = self._reach(pr.target, pa["muf"]) + h * dmu
        D = math.hypot(self.rD0, Df)
        dP = nP * nP * dS
        ddP = 2 * nP ** 3 * dS * dS + nP * nP * ddS
        ftt = nP * dmu * dmu + 2 * D * dP * dmu + D * nP * ddmu + 0.5 * ddP * D * D
        M = (ftt + mphi) * _SAFETY
        return M if np.isfinite(M) else math.inf

    def _outer_on_area(self) -> float:
        """A lower bound of the outer cost over the switching states on the area's boundary (``>= Omin``).

        The non-position coordinates are minimised out exactly (a Schur complement of ``Xi3``), leaving
        ``f(y) = y^T H y + 2 g^T y + k`` over the boundary ``y = c1 + r1 S1^-1/2 u``, ``|u| = 1``; any
        ``lam < lambda_min(H)`` gives the weak-duality bound ``lam + k - g^T (H - lam I)^-1 g`` (the trust-region
        dual, exact at its maximiser), here maximised by a golden-section search."""
        pr, oc, x0 = self.problem, self.solver.outer, self.problem.x0
        n = pr.system.n
        pos = list(pr.position)
        oth = [i for i in range(n) if i not in pos]
        X3 = 0.5 * (oc.Xi3 + oc.Xi3.T)
        lin = self.solver.outer_lin                  # outer = c0 + 2 lin^T r0 + r0^T X3 r0
        Hy, gy = X3[np.ix_(pos, pos)], lin[pos]
        k = self.c0
        fe = getattr(self.solver, "free_end", None)
        if fe is not None:  # outer = Omin + (y - mu0)^T (2 S00)^-1 (y - mu0) over the positions y (reduced form)
            CF = pr.selector @ fe.F
            Hy = 0.5 * np.linalg.inv(CF @ CF.T)
            mu0 = pr.selector @ self.solver.free_end_point(fe)[0]
            gy, k = -Hy @ mu0, self.Omin + float(mu0 @ Hy @ mu0)
        elif oth:
            Xoo = X3[np.ix_(oth, oth)]
            Xop = X3[np.ix_(oth, pos)]
            try:
                cf = sla.cho_factor(Xoo)
            except np.linalg.LinAlgError:
                return self.Omin
            Hy = Hy - Xop.T @ sla.cho_solve(cf, Xop)
            gy = gy - Xop.T @ sla.cho_solve(cf, lin[oth])
            k = k - float(lin[oth] @ sla.cho_solve(cf, lin[oth]))
        a = pr.area
        w1, V1 = np.linalg.eigh(np.asarray(a.shape))
        Sih = V1 @ np.diag(1.0 / np.sqrt(w1)) @ V1.T
        P = a.radius * Sih                             # y = c1 + P u
        c1 = np.asarray(a.center)
        H = P.T @ Hy @ P
        g = P.T @ (Hy @ c1 + gy)
        k = k + float(c1 @ Hy @ c1 + 2 * gy @ c1)
        H = 0.5 * (H + H.T)
        hmin = float(np.min(np.linalg.eigvalsh(H)))

        def dual(lam: float) -> float:
            try:
                return lam + k - float(g @ np.linalg.solve(H - lam * np.eye(len(g)), g))
            except np.linalg.LinAlgError:
                return -math.inf

        scale = max(1.0, abs(hmin), float(np.linalg.norm(g)))
        lo, hi = hmin - 10 * scale - float(np.linalg.norm(g)), hmin - 1e-12 * scale
        for _ in range(200):                            # golden section on the concave dual
            m1, m2 = lo + 0.382 * (hi - lo), lo + 0.618 * (hi - lo)
            if dual(m1) < dual(m2):
                lo = m1
            else:
                hi = m2
        best = max(dual(lo), dual(hi), self.Omin)
        return best - _SLACK * abs(best) if np.isfinite(best) else self.Omin

    def _gap(self) -> float:
        """A lower bound of the distance between the area's boundary and the target (positions)."""
        pr = self.problem
        a, t = pr.area, pr.target
        S1, S2 = np.asarray(a.shape), np.asarray(t.shape)
        w1, V1 = np.linalg.eigh(S1)
        S1h = V1 @ np.diag(np.sqrt(w1)) @ V1.T
        w2, V2 = np.linalg.eigh(S2)
        S2ih = V2 @ np.diag(1.0 / np.sqrt(w2)) @ V2.T
        dc = np.asarray(t.center) - np.asarray(a.center)
        rho2 = float(np.sqrt(dc @ S1 @ dc)) + t.radius * _norm(S1h @ S2ih)
        return max(0.0, (a.radius - rho2) / float(np.sqrt(np.max(w1))))

    def _point(self, tau: float) -> dict:
        """The per-point data of the bounds (cached): ``Delta(tau)`` in balanced coordinates, its extreme
        eigenvalues, ``Delta^-1/2``, ``Delta^1/2``, ``|Phi(tau)|`` and ``lambda_max(C Delta C^T)``."""
        d = self._cache.get(tau)
        if d is not None:
            return d
        known = self.solver._mats.get(self.problem.t0 + tau)   # Phi, chol Delta of an (EP2) solve at tf
        try:
            if known is not None:  # the same matrices in the balanced coordinates x = S xb
                Phib, L = self.Si @ known[0] @ self.S, self.Si @ known[1]
            else:
                Phib = transition_matrix(self.Ab, tau)
                L = gramian_factor(self.Ab, self.Bb, self.problem.R, tau)
            V, sv, _ = np.linalg.svd(L)
            w = sv[::-1] ** 2
            V = V[:, ::-1]
        except np.linalg.LinAlgError:
            L, w, V = None, np.zeros(self.n), np.eye(self.n)
            Phib = transition_matrix(self.Ab, tau)
        D = L @ L.T if L is not None else reachability_gramian(self.Ab, self.Bb, self.problem.R, tau)
        d = {"D": D, "lmin": float(w[0]), "lmax": float(w[-1]), "phi": _norm(Phib)}
        d["Dh"] = V @ np.diag(np.sqrt(np.maximum(w, 0.0))) @ V.T
        d["DhAt"] = _norm(d["Dh"] @ self.Ab.T)
        if w[0] > 0:
            d["Dih"] = V @ np.diag(1.0 / np.sqrt(w)) @ V.T
            d["DihA"] = _norm(d["Dih"] @ self.Ab)
            d["DihG"] = _norm(d["Dih"] @ self.Gb)
        CDC = self.Cb @ D @ self.Cb.T
        d["cdc"] = float(np.max(np.linalg.eigvalsh(0.5 * (CDC + CDC.T))))
        self._cache[tau] = d
        return d

    def curvature(self, a: float, b: float, U: float) -> float:
        """``M >= sup V'' + sup phi''`` on ``[a, b]`` over the pairs that can be optimal where ``F < U``
        (``inf`` when no bound can be had, ``-1`` when ``F >= U`` on the whole interval); for the reduced form
        the smaller of this and :meth:`curvature_reduced`."""
        if self.reduced:
            Mr = self.curvature_reduced(a, b)
            Mf = self._curvature_full(a, b, U) if self.ok else math.inf
            return Mf if Mf < 0 else min(Mr, Mf)
        return self._curvature_full(a, b, U)

    def _curvature_full(self, a: float, b: float, U: float) -> float:
        if not self.ok:
            return math.inf  # no curvature bound without Xi3 > 0
        pr = self.problem
        ta, tb = a - pr.t0, b - pr.t0
        h = b - a
        Jh = U - pr.time_cost.phi(ta)
        W = Jh - self.Omin
        if not W > 0:
            return -1.0
        mphi = _poly_curvature(self.coeffs, ta, tb)
        if mphi is None:
            return math.inf
        pa, pb = self._point(ta), self._point(tb)
        la, Lb = pa["lmin"], pb["lmax"]
        if not la > 0:
            return math.inf
        dD = _norm(pb["D"] - pa["D"])
        Phm = math.sqrt(pa["phi"] * pb["phi"]) * _exp(self.nA * h / 2)   # sup |Phi| on [a, b]
        dPhi = Phm * _expm1(self.nA * h)                                   # sup |Phi(s) - Phi(t)|
        R0 = self.r0s_norm + math.sqrt(W / self.lam3)
        Wv = max(Jh - self.Oarea, 0.0)                  # V(t) <= Jh - (outer on the area's boundary)
        N = math.sqrt(2 * Wv / la)
        E = math.sqrt(2 * Wv * Lb)
        Rf = Phm * R0 + E
        Ns = min(N + (dD * N + dPhi * R0) / la, (E + dPhi * R0) / la)
        ww = pa["DihA"] * Rf + pa["DihG"] * Ns          # |Delta^-1/2 w| with Delta(sigma) >= Delta(a)
        mv = ww * ww + pb["DhAt"] * Ns * ww
        M = (mv + mphi) * _SAFETY
        return M if np.isfinite(M) else math.inf

    def near_start(self, a: float, b: float, U: float) -> float:
        """A lower bound of ``F`` on ``[a, b]`` (``a`` may be ``t0``) from the distance between the area's
        boundary and the target (useful for short inner stages; ``-inf`` when it gives nothing)."""
        pr = self.problem
        ta, tb = max(a - pr.t0, 0.0), b - pr.t0
        Jh = U - pr.time_cost.phi(ta)
        W = Jh - self.Omin
        if not W > 0:
            return U
        if self.gap <= 0:
            return -math.inf
        R0 = self.r0s_norm + math.sqrt(W / self.lam3)
        ce = self.gap - _norm(self.Cb) * _expm1(self.nA * tb) * R0
        if ce <= 0:
            return -math.inf
        lmax = self._point(tb)["cdc"]
        vlb = 0.5 * ce * ce / lmax / _SAFETY if lmax > 0 else math.inf
        return min(U, self.Oarea + vlb + pr.time_cost.phi(ta))

    def first_interval(self, b: float, U: float) -> float:
        """A lower bound of ``F`` on ``(t0, b]`` (``U`` when ``F >= U`` there)."""
        return self.near_start(self.problem.t0, b, U)

    def interval(self, a: float, b: float, Fa: float, Fb: float, U: float) -> float:
        """A lower bound of ``F`` on ``[a, b]`` from the lower bounds ``Fa, Fb`` at its ends (capped at ``U``)."""
        return max(_interval_lb(Fa, Fb, b - a, self.curvature(a, b, U), U), self.near_start(a, b, U))


def _interval_lb(Fa: float, Fb: float, h: float, M: float, U: float) -> float:
    """``min_[a,b] chord - M/2 (t - a)(b - t)`` capped at ``U``."""
    if M < 0:
        return U
    if not (np.isfinite(Fa) and np.isfinite(Fb)) or not np.isfinite(M):
        return -math.inf
    q = M * h * h
    if q <= 0:
        return min(U, Fa, Fb)
    s = min(1.0, max(0.0, 0.5 - (Fb - Fa) / q))
    return min(U, Fa + (Fb - Fa) * s - 0.5 * q * s * (1 - s))


def _work_estimate(bounds: TfBounds, heap: list, lows: dict, U: float) -> tuple[float, float]:
    """Splits needed to bring every interval's chord bound within ``1e-3 |U|`` of its lower end values
    (``h sqrt(M / (8 max(min(F(a), F(b)) - U, 1e-3 |U|)))`` each) and the largest curvature bound."""
    need, worst = 0.0, 0.0
    for it in heap:
        if it.first or it.lb >= U:
            continue
        # the reduced form's constant near t0 is finite (and far smaller) only once split: its limit there
        M = bounds.curvature(it.a, it.b, U) if not bounds.reduced else bounds.curvature_reduced(it.a, it.b, True)
        if M <= 0 or not np.isfinite(M) and bounds.reduced:
            continue
        worst = max(worst, M)
        gap = max(min(lows[it.a], lows[it.b]) - U, 1e-3 * abs(U))
        need += (it.b - it.a) * math.sqrt(M / (8 * gap)) if np.isfinite(M) else math.inf
    return need, worst


@dataclass(order=True)
class _Item:
    lb: float
    a: float = field(compare=False)
    b: float = field(compare=False)
    first: bool = field(compare=False, default=False)


def feasible(sol) -> bool:
    """Whether an (EP2) solution may serve as an upper bound: certified, or primal feasible on re-verification
    (an IPOPT point that violates the constraints is never an upper bound)."""
    p4 = sol.p4
    return bool(p4.strong_duality or (p4.verification or {}).get("primal_feasible", False))


def certify_tf(solver, grid, *, rtol: float = 1e-6, max_evaluations: int = 4000,
               time_limit: float = 600.0) -> TfCertificate:
    """Branch and bound over ``tf in (t0, t0 + T]``: see the module docstring.

    Parameters
    ----------
    solver : :class:`~twostage.timecostly.TimeCostlySolver` (its cache is shared: grid points already solved
        cost nothing).
    grid : ascending absolute times in ``(t0, t0 + T]``, ending at ``t0 + T`` (the initial partition).
    rtol : the relative precision of the proof.
    max_evaluations : (EP2) solves allowed beyond the grid before the bracket is reported as not proven.
    time_limit : seconds allowed (likewise).

    Returns
    -------
    TfCertificate
    """
    t_start = time.perf_counter()
    pr = solver.problem
    bounds = TfBounds(solver)
    grid = np.asarray(grid, dtype=float)
    evals = 0
    lows: dict[float, float] = {}
    failed: list[float] = []

    def point(t: float) -> float:
        nonlocal evals
        if t in lows:
            return lows[t]
        if t not in solver._cache:
            evals += 1
        try:
            s = solver.solve(t)
        except SolverError:
            failed.append(t)
            lows[t] = -math.inf
            return -math.inf
        # the certified bound in the units of F: the objective less the (EP2) gap (value - dual bound), the
        # same for the full (P4), the general QC2QP and the reduced form (whose constants differ)
        if not np.isfinite(s.p4.dual_bound):
            lo = -math.inf
        elif s.path.startswith("reduced"):     # its value and bound include its constant
            lo = s.objective - max(s.p4.value - s.p4.dual_bound, 0.0)
        else:                                  # (P4)/QC2QP: the bound without the constant |x0|^2_Xi1
            lo = s.p4.dual_bound + bounds.c0 + s.cost_time
        lo = min(lo, s.objective)
        lows[t] = lo - _SLACK * abs(lo)
        return lows[t]

    for t in grid:
        point(float(t))

    def best() -> tuple[float, float]:
        ok = [t for t in lows if t in solver._cache and feasible(solver._cache[t])]
        if not ok:
            return math.nan, math.inf
        tb = min(ok, key=lambda t: solver._cache[t].objective)
        return tb, solver._cache[tb].objective

    def better(t: float, cur: tuple[float, float]) -> tuple[float, float]:
        s = solver._cache.get(t)
        return (t, s.objective) if s is not None and feasible(s) and s.objective < cur[1] else cur

    tf_best, U = best()
    reason = "" if bounds.ok else bounds.reason
    heap: list[_Item] = []

    def push(a: float, b: float, first: bool = False) -> None:
        if not bounds.ok:
            lb = -math.inf
        elif first:
            lb = bounds.first_interval(b, U)
        else:
            lb = bounds.interval(a, b, lows[a], lows[b], U)
        heapq.heappush(heap, _Item(lb, a, b, first))

    push(pr.t0, float(grid[0]), True)
    for a, b in zip(grid[:-1], grid[1:]):
        push(float(a), float(b))
    need, worst = _work_estimate(bounds, heap, lows, U)
    if bounds.ok and need > _HOPELESS * max(max_evaluations, 1):
        reason = (f"the lower bounds are too weak here: closing the bracket to 1e-3 alone would need about "
                  f"{need:.2g} (EP2) solves (curvature bound up to {worst:.2g}; budget {max_evaluations})")
        heap_lb = min([U] + [i.lb for i in heap])
        return TfCertificate(lower_bound=float(heap_lb), upper_bound=float(U), proven=False, rtol=rtol,
                             intervals=len(heap), evaluations=evals, resolution=float(np.min(np.diff(
                                 np.concatenate([[pr.t0], grid])))), smallest_interval=math.nan, reason=reason,
                             tf=float(tf_best), seconds=time.perf_counter() - t_start)
    smallest = float(np.min(np.diff(np.concatenate([[pr.t0], grid]))))
    resolution = smallest
    proven = False
    fails = 0
    while heap:
        it = heap[0]
        if U - it.lb <= rtol * abs(U):
            proven = True
            break
        if evals >= max_evaluations:
            reason = reason or f"evaluation budget spent ({max_evaluations} (EP2) solves)"
            break
        if time.perf_counter() - t_start > time_limit:
            reason = reason or f"time limit ({time_limit:g} s)"
            break
        if not bounds.ok:
            break
        heapq.heappop(heap)
        # re-bound with the current U first (it may have dropped since the push)
        lb = bounds.first_interval(it.b, U) if it.first else bounds.interval(it.a, it.b, lows[it.a], lows[it.b], U)
        if lb > it.lb:
            heapq.heappush(heap, _Item(lb, it.a, it.b, it.first))
            continue
        mid = 0.5 * (it.a + it.b)
        if not it.a < mid < it.b:
            reason = f"interval [{it.a:.17g}, {it.b:.17g}] cannot be split in double precision"
            heapq.heappush(heap, it)
            break
        smallest = min(smallest, it.b - it.a)
        point(mid)
        if np.isinf(lows[mid]) and lows[mid] < 0:
            fails += 1
            if not it.first:
                reason = f"(EP2) failed at tf = {mid:.9g}: no bound on that interval"
            if fails >= MAX_FAILED_SPLITS:  # splitting where (EP2) fails gives no bound: stop and say where
                reason = (f"(EP2) fails at {fails} consecutive split points, last at tf = {mid:.9g} (tf - t0 = "
                          f"{mid - pr.t0:.3g}): no lower bound there")
                push(it.a, mid, it.first)
                push(mid, it.b)
                break
        else:
            fails = 0
        tf_best, U = better(mid, (tf_best, U))
        push(it.a, mid, it.first)
        push(mid, it.b)
    lb = min([U] + [i.lb for i in heap])
    if failed and not reason:
        reason = f"(EP2) failed at {len(failed)} point(s)"
    return TfCertificate(lower_bound=float(lb), upper_bound=float(U), proven=proven, rtol=rtol,
                         intervals=len(heap), evaluations=evals, resolution=resolution,
                         smallest_interval=smallest, reason="" if proven else reason, tf=float(tf_best),
                         seconds=time.perf_counter() - t_start)
