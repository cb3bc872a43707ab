"""Solving the time-costly problem (P): (EP2)/(P4) at a fixed terminal time, its derivative (4.43), the
bisection of Section 4.3.3 and the proven global search over the terminal time.

For a fixed ``tf`` the problem reduces to (EP2)/(P4), solved with a certificate by Algorithm 1
(:func:`twostage.qc2qp.solve_p4`). The terminal time is searched by the bisection of Section 4.3.3 on
the first-order condition (4.45), using the exact derivative (4.43), and by the branch and bound of
:mod:`twostage.timecostly.tf_bound`, whose lower bounds prove the reported ``tf`` global over
``(t0, t0 + T]`` to a stated relative precision (or say why they could not).
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any, Sequence

import numpy as np

from twostage import values as v
from twostage.defaults import TIME_COSTLY_SOLVER
from twostage.errors import ConfigError, SolverError
from twostage.options import check_option, check_options
from twostage.linear.lq import (OuterCost, free_end_matrices, gramian_factor, gramian_psd_factor,
                               gramian_psd_factor_scaled, hamiltonian_matrix, outer_cost_matrices,
                               reachability_gramian, transition_matrix)
from twostage.qc2qp import solve_p4, solve_qc2qp_boundary
from twostage.timecostly.problem import TimeCostlyProblem
from twostage.linear.affine import AffineOuter, steady_state
from twostage.timecostly.result import BisectionStep, EP2Solution, TimeCostlyResult
from twostage.timecostly.simulation import propagate, simulate
from twostage.timecostly.tf_bound import MAX_GRID, TF_BUDGET, TF_RTOL, certify_tf, feasible, mode_resolution

__all__ = ["TimeCostlySolver", "bisection_search", "frame_translation", "global_scan", "solve_time_costly"]


#: Spread of ``diag(Xi3)`` above which (EP2) is solved with ``r0`` rescaled to a unit-diagonal ``Xi3``.
SCALING_SPREAD = 1e4
#: Condition number of the equilibrated ``Xi3`` (or ratio of the outer and inner cost scales) above which (EP2)
#: is solved in its reduced form (the positions only, :meth:`TimeCostlySolver.reduced_data`): beyond it the full
#: (2n)-dimensional (P4) is not certified.  Below it, a full solve that fails or is not certified is retried in
#: the reduced form (``ep2_form="auto"``).
REDUCED_CONDITION = 1e8


# ----------------------------------------------------------------------------- (EP2) at fixed tf
class TimeCostlySolver:
    """Evaluates (EP2) and its derivative for any terminal time of one :class:`TimeCostlyProblem`.

    The outer-stage matrices ``Xi`` (4.31) depend only on ``t0`` and are computed once.  (EP2) is solved as
    (P4) by :func:`~twostage.qc2qp.solve_p4` when the area and the target are centred at the origin of the
    positions (:attr:`TimeCostlyProblem.p4_structure`), else posed as a general QC2QP and solved by
    :func:`~twostage.qc2qp.solve_qc2qp_boundary` (dual Newton, else :func:`~twostage.qc2qp.solve_qc2qp` with
    its Property I+ certificate and the IPOPT multi-start fallback).  Each :class:`EP2Solution` records the
    ``path`` that answered: ``"p4"``, ``"qc2qp"``, ``"fallback"`` (the general QC2QP answered by IPOPT), ``"reduced"``
    or ``"reduced_fallback"`` (the reduced form of :meth:`reduced_data`, chosen when ``Xi3`` is ill-conditioned).

    Parameters
    ----------
    problem : TimeCostlyProblem
    qc2qp_solver : ``"CLARABEL"`` or ``"SCS"``, the conic solver.
    ep2_form : ``"auto"`` ((P4) when it holds; the reduced form when ``Xi3`` is ill-conditioned), ``"qc2qp"``
        (always the general QC2QP) or ``"reduced"`` (always the reduced form of :meth:`reduced_data`).
    fast : try the dual-Newton paths first (``False``: the conic route of Algorithm 1 only).
    """

    def __init__(self, problem: TimeCostlyProblem, *, qc2qp_solver: str = TIME_COSTLY_SOLVER["qc2qp_solver"],
                 ep2_form: str = "auto", fast: bool = True):
        if ep2_form not in ("auto", "qc2qp", "reduced"):
            raise ConfigError(f"ep2_form: must be 'auto', 'qc2qp' or 'reduced', got {ep2_form!r}")
        self.problem = problem
        self.qc2qp_solver = check_option("qc2qp_solver", qc2qp_solver)
        self.general = ep2_form == "qc2qp" or not problem.p4_structure
        self.fast = bool(fast)
        sysm = problem.system
        try:
            self.outer: OuterCost = outer_cost_matrices(sysm.A, sysm.B, problem.Q, problem.R, problem.t0)
        except (SolverError, np.linalg.LinAlgError) as exc:
            raise SolverError(f"outer stage over [0, t0 = {problem.t0:.6g}]: {exc}") from None
        if not all(np.all(np.isfinite(X)) for X in (self.outer.Xi1, self.outer.Xi2, self.outer.Xi3)):
            raise SolverError(f"outer stage over [0, t0 = {problem.t0:.6g}]: the cost matrices Xi (4.31) are not "
                              "finite (overflow: weights or t0 too large?)")
        w3 = np.linalg.eigvalsh(0.5 * (self.outer.Xi3 + self.outer.Xi3.T))
        if not w3[0] > 1e-14 * abs(w3[-1]):  # strictly convex in r for a reachable pair: else numerics failed
            raise SolverError(f"outer stage over [0, t0 = {problem.t0:.6g}]: the cost matrix Xi3 (4.31) is not "
                              f"positive definite in double precision (eigenvalues {w3[0]:.3g} .. {w3[-1]:.3g}): "
                              "t0 too short for the scale of Q and R?")
        # a reference state that is not an equilibrium: the outer value gains a linear term and a constant in r0
        # (twostage.linear.affine.AffineOuter); else the thesis's Xi2^T x0 and |x0|^2_Xi1
        self.affine: AffineOuter | None = None
        if problem.x_ref is not None:
            self.affine = AffineOuter(self.outer, steady_state(sysm.A, sysm.B, problem.Q, problem.R, problem.x_ref),
                                      problem.x0, problem.t0)
        #: the linear term ``h`` of the outer cost ``r0^T Xi3 r0 + 2 h^T r0 + kappa`` and its constant ``kappa``
        self.outer_lin = self.outer.Xi2.T @ problem.x0 if self.affine is None else self.affine.lin
        self.outer_const = (float(problem.x0 @ self.outer.Xi1 @ problem.x0) if self.affine is None
                            else self.affine.const)
        n = sysm.n
        D = problem.D
        self.D_target = problem.D_target
        self.selector = problem.selector
        self.Gamma1 = np.block([[D, np.zeros((n, n))], [np.zeros((n, n)), np.zeros((n, n))]])
        self.Gamma2 = np.block([[np.zeros((n, n)), np.zeros((n, n))], [np.zeros((n, n)), self.D_target]])
        self.G = sysm.B @ np.linalg.solve(problem.R, sysm.B.T)
        d3 = np.abs(np.diag(self.outer.Xi3))
        self._scaling = None
        if np.min(d3) > 0 and np.max(d3) > SCALING_SPREAD * np.min(d3):
            self._scaling = np.concatenate([1.0 / np.sqrt(d3), np.ones(n)])
        with np.errstate(all="ignore"):
            X3s = self.outer.Xi3 / np.sqrt(np.outer(d3, d3)) if np.min(d3) > 0 else self.outer.Xi3
            self.xi3_condition = float(np.linalg.cond(0.5 * (X3s + X3s.T)))
        # the ratio of the outer and inner cost scales of the full (P4) objective blkdiag(Xi3, I)
        self.scale_ratio = float(max(w3[-1], 1.0) / min(w3[0], 1.0))
        self.reduced = ep2_form == "reduced" or (ep2_form == "auto" and not (
            self.xi3_condition <= REDUCED_CONDITION and self.scale_ratio <= REDUCED_CONDITION))
        self._auto = ep2_form == "auto"
        self.free_end = None
        self._red_sc = None      # the gramian's equilibration of the last tf (a warm start for the next)
        self._last_mu_red: tuple[float, float] | None = None
        self._red_mats: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        if self.reduced:
            self._init_reduced()
        self._cache: dict[float, EP2Solution] = {}
        self._mats: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._last_mu: tuple[float, float] | None = None

    #: The inner-stage factors shared with other solvers of the problem (:meth:`share_inner`), or None.
    _inner_cache: dict | None = None

    def share_inner(self, cache: dict) -> None:
        """Read and store the inner-stage factors (``Phi(tau)``, ``Delta(tau)`` and its factors) in ``cache``.

        They depend on the inner duration ``tau = tf - t0`` only, so solvers of one problem with other switching
        times can share them (:mod:`twostage.timecostly.free_t0`). The keys are ``tau`` to 13 significant
        digits (``tf - t0`` recovered from different ``t0`` differs in the last bits)."""
        self._inner_cache = cache

    def _inner(self, kind: str, tau: float) -> np.ndarray:
        """``Phi``, ``Delta``, ``factor`` (Cholesky) or ``psd_factor`` of the inner stage at ``tau``."""
        sysm, R = self.problem.system, self.problem.R
        make = {"Phi": lambda: transition_matrix(sysm.A, tau),
                "Delta": lambda: reachability_gramian(sysm.A, sysm.B, R, tau),
                "factor": lambda: gramian_factor(sysm.A, sysm.B, R, tau),
                "psd_factor": lambda: gramian_psd_factor(sysm.A, sysm.B, R, tau)}[kind]
        if self._inner_cache is None:
            return make()
        key = (kind, float(f"{tau:.13g}"))
        if key not in self._inner_cache:
            self._inner_cache[key] = make()
        return self._inner_cache[key]

    def p4_data(self, tf: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``M, q`` of (4.36)-(4.37) and ``Phi(tf, t0)``, ``Delta(tf)``.

        Parameters
        ----------
        tf : float, the absolute terminal time.

        Returns
        -------
        (M, q, Phi, Delta) : (2n, 2n), (2n,), (n, n), (n, n) arrays.
        """
        pr, sysm = self.problem, self.problem.system
        tau = tf - pr.t0
        Phi, Delta = self._inner("Phi", tau), self._inner("Delta", tau)
        Dinv_Phi = np.linalg.solve(Delta, Phi)
        M1 = self.outer.Xi3 + 0.5 * Phi.T @ Dinv_Phi  # (4.37a)
        M2 = -0.5 * Dinv_Phi.T  # (4.37b)  (Delta symmetric)
        M3 = 0.5 * np.linalg.inv(Delta)  # (4.37c)
        M = np.block([[M1, M2], [M2.T, M3]])
        M = 0.5 * (M + M.T)
        q = np.concatenate([self.outer_lin, np.zeros(sysm.n)])  # (4.36b): q^T y = x0^T Xi2 r0 (x_ref = 0)
        return M, q, Phi, Delta

    def p4_data_deviation(self, tf: float):
        """(P4) in the well-conditioned variables ``(r0, e~)`` with ``rf = Phi r0 + sqrt(2) C e~``.

        ``Delta(tf) = C C^T`` (Cholesky). The inner cost ``1/2 |Phi r0 - rf|^2_{Delta^-1}`` becomes
        ``|e~|^2``, so the objective matrix is ``blkdiag(Xi3, I)`` and does not blow up like
        ``(tf - t0)^-3`` as ``tf -> t0`` (the form (4.36)-(4.37) cancels huge terms there); the target
        constraint becomes ``|T y'|^2_D <= d2^2`` with ``T = [Phi, sqrt(2) C]``. Same minimiser.

        Parameters
        ----------
        tf : float, the absolute terminal time.

        Returns
        -------
        (M', q', Gamma1', Gamma2', T, C) : the (P4) data in the new variables, ``T`` (n, 2n) and the
            Cholesky factor ``C`` (n, n) of ``Delta(tf)``.
        """
        pr, sysm = self.problem, self.problem.system
        n = sysm.n
        tau = tf - pr.t0
        Phi, C = self._inner("Phi", tau), self._inner("factor", tau)
        self._mats[float(tf)] = (Phi, C)  # reused by the bounds of twostage.timecostly.tf_bound
        T = np.hstack([Phi, np.sqrt(2.0) * C])
        Z = np.zeros((n, n))
        M = np.block([[self.outer.Xi3, Z], [Z, np.eye(n)]])
        q = np.concatenate([self.outer_lin, np.zeros(n)])
        return M, q, self.Gamma1, T.T @ self.D_target @ T, T, C

    def ep2_data(self, tf: float):
        """(EP2) as a general QC2QP in the variables ``y = (r0, e~)`` of :meth:`p4_data_deviation`.

        ``q0(y) = y^T M' y + 2 q'^T y`` (the cost without the constant ``|x0|^2_Xi1``);
        ``q1(y) = (C r0 - c1)^T S1 (C r0 - c1) - r1^2 = 0`` (the switching position on the area's boundary);
        ``q2(y) = (C rf - c2)^T S2 (C rf - c2) - r2^2 <= 0`` with ``rf = T y`` (the terminal position in the
        target).  For ellipsoids centred at the origin this is (P4) of :meth:`p4_data_deviation`.

        Parameters
        ----------
        tf : float, the absolute terminal time.

        Returns
        -------
        (data, T, chol) : ``data = (Q0, b0, Q1, b1, c1, Q2, b2, c2)`` for
            :func:`~twostage.qc2qp.solve_qc2qp_boundary`, ``T`` (n, 2n) and the Cholesky factor of
            ``Delta(tf)``.
        """
        pr = self.problem
        n = pr.system.n
        M, q, _, _, T, chol = self.p4_data_deviation(tf)
        E1 = np.hstack([self.selector, np.zeros((pr.p, n))])
        Q1, b1, c1 = pr.area.quadratic(E1)
        Q2, b2, c2 = pr.target.quadratic(self.selector @ T)
        return (M, q, Q1, b1, c1, Q2, b2, c2), T, chol

    # -------------------------------------------------------------- the reduced form (positions only)
    def _init_reduced(self) -> None:
        """The data of the reduced (EP2) that depend on ``t0`` only (:meth:`reduced_data`)."""
        pr, sysm = self.problem, self.problem.system
        fe = free_end_matrices(sysm.A, sysm.B, pr.Q, pr.R, pr.t0, outer=self.outer)
        self.free_end = fe
        C = self.selector
        CF = C @ fe.F
        S00 = CF @ CF.T
        try:
            self._red_L00 = np.linalg.cholesky(0.5 * (S00 + S00.T))
        except np.linalg.LinAlgError:
            raise SolverError(f"outer stage over [0, t0 = {pr.t0:.6g}]: the switching positions are not free "
                              "(their covariance (2 Xi3)^-1 restricted to the positions is singular): check t0, "
                              "Q, R") from None
        Qb = np.linalg.qr(CF.T)[0]                       # range of F^T C^T (n, p)
        self._red_G0 = fe.F - (fe.F @ Qb) @ Qb.T         # a factor of the covariance of r0 given C r0
        self._red_m0, self._red_omin = self.free_end_point(fe)
        self._red_CF = CF

    def free_end_point(self, fe=None) -> tuple[np.ndarray, float]:
        """``(m0, Omin)``: the switching state minimising the outer cost and its value, from the free-end data
        (``fe``, default :attr:`free_end`): ``N x0``, ``x0^T Fm x0``, or those of :meth:`AffineOuter.free_end`."""
        fe = self.free_end if fe is None else fe
        if self.affine is not None:
            return self.affine.free_end(fe)
        x0 = self.problem.x0
        return fe.N @ x0, float(x0 @ fe.Fm @ x0)

    def reduced_data(self, tf: float, escale: str = "q0"):
        """(EP2) reduced to the positions: the variables ``v = (y0, e) / u`` (``2p`` of them, ``u`` the area's
        radius), ``y0 = C r0`` the switching position and ``e`` the standardised deviation of the terminal
        position ``yf = C rf`` from its best value given ``y0``.

        Reading ``z^T K z`` of (4.36) as a Gaussian exponent, the minimum over the states with given positions
        is a marginal: with ``S0 = (2 Xi3)^-1``, ``m0`` the free-end optimum (:func:`~twostage.linear.lq.
        free_end_matrices`) and ``Sigma = [[S0, S0 Phi^T], [Phi S0, Phi S0 Phi^T + Delta]]`` (no inverse of
        ``Delta`` or ``Xi3``)::

            J = Omin + 1/2 (y0 - mu0)^T S00^-1 (y0 - mu0) + |e|^2,   yf = a + K y0 + sqrt(2) Lc e,

        ``S00 = C S0 C^T``, ``K = C Phi S0 C^T S00^-1``, ``Lc Lc^T = C Delta C^T + C Phi S0|y0 Phi^T C^T`` (the
        conditional covariance, a sum of PSD terms), ``a = C Phi m0 - K C m0``.  The objective matrix is
        ``blkdiag((2 S00)^-1, I)`` (``p x p`` blocks): (EP2) has ``2p`` unknowns whatever ``n``, and its
        conditioning is that of the positions, not of ``Xi3`` (e.g. ``cond Xi3 = 5e10`` at n = 40).
        ``e = u s v1`` with ``s`` a power of two: ``escale="q0"`` gives both blocks of the objective one size,
        ``"T"`` the target constraint a unit coefficient in ``v1`` (:meth:`_solve_reduced` tries both).

        Returns
        -------
        (data, const, aux) : ``data = (Q0, b0, Q1, b1, c1, Q2, b2, c2)`` for
            :func:`~twostage.qc2qp.solve_qc2qp_boundary`, the constant of the objective and the matrices of
            the recovery of ``r0, rf`` (:meth:`_recover_reduced`).
        """
        pr, sysm = self.problem, self.problem.system
        p = pr.p
        tau = tf - pr.t0
        C = self.selector
        if self._inner_cache is None:   # no shared factors: the equilibration warm-started from the last tf
            Phi = transition_matrix(sysm.A, tau)
            Fd, self._red_sc = gramian_psd_factor_scaled(sysm.A, sysm.B, pr.R, tau, sc0=self._red_sc)
        else:
            Phi, Fd = self._inner("Phi", tau), self._inner("psd_factor", tau)
        self._red_mats[float(tf)] = (Phi, Fd)   # reused by the bounds of twostage.timecostly.tf_bound
        CFd, CPhi = C @ Fd, C @ Phi
        Rq = np.linalg.qr(np.hstack([CFd, CPhi @ self._red_G0]).T, mode="r")
        Lc = Rq[:p, :p].T                                           # Lc Lc^T = Sigma_c
        if not np.all(np.isfinite(Lc)) or np.min(np.abs(np.diag(Lc))) <= 1e-15 * np.max(np.abs(np.diag(Lc))):
            raise np.linalg.LinAlgError("the covariance of the terminal position is singular")
        L00 = self._red_L00
        Sf0 = (CPhi @ self.free_end.F) @ self._red_CF.T
        K = np.linalg.solve(L00 @ L00.T, Sf0.T).T                   # Sigma_f0 S00^-1
        mu0, muf = C @ self._red_m0, CPhi @ self._red_m0
        a = muf - K @ mu0
        u = pr.area.radius
        W00 = 0.5 * np.linalg.inv(L00 @ L00.T)
        W00 = 0.5 * (W00 + W00.T)
        Z = np.zeros((p, p))
        # e = u s v1 with s^2 a power of two near the mean diagonal of W00: both blocks of Q0 of one size (the
        # outer and inner cost scales differ by 1e12 at t0 = 1e-4)
        # escale "T": e = u s v1 with sqrt(2) s Lc of unit size (the target constraint unit-scaled in v1)
        if escale == "q0":
            s = float(2.0 ** round(0.5 * math.log2(float(np.mean(np.diag(W00))))))
        else:
            s = float(2.0 ** round(-math.log2(math.sqrt(2.0) * float(np.max(np.abs(np.diag(Lc)))))))
        Q0 = u * u * np.block([[W00, Z], [Z, s * s * np.eye(p)]])
        b0 = np.concatenate([-u * (W00 @ mu0), np.zeros(p)])
        const = float(mu0 @ W00 @ mu0) + self._red_omin
        Q1, b1, c1 = pr.area.quadratic(np.hstack([u * np.eye(p), Z]))
        T = np.hstack([u * K, np.sqrt(2.0) * u * s * Lc])
        S2, cc = np.asarray(pr.target.shape, dtype=float), np.asarray(pr.target.center, dtype=float) - a
        Q2, b2, c2 = T.T @ S2 @ T, -T.T @ (S2 @ cc), float(cc @ S2 @ cc) - pr.target.radius ** 2
        aux = {"Phi": Phi, "Fd": Fd, "CFd": CFd, "Lc": Lc, "K": K, "mu0": mu0, "u": u, "s": s, "escale": escale}
        return (Q0, b0, Q1, b1, c1, Q2, b2, c2), const, aux

    def _recover_reduced(self, v: np.ndarray, aux: dict):
        """``r0, rf``, the costs and ``nu = Delta^-1 (Phi r0 - rf)`` from the reduced variables: with
        ``k = Sigma_yy^-1 (y - mu)``, ``r0 = m0 + S0 (C^T k0 + Phi^T C^T kf)``, ``rf = Phi r0 + Delta C^T kf``,
        ``nu = -C^T kf``, outer ``Omin + 1/2 |F^T g|^2``, inner ``1/2 |(C Fd)^T kf|^2``."""
        p = self.problem.p
        u, Lc, K, Phi = aux["u"], aux["Lc"], aux["K"], aux["Phi"]
        y0, e = u * v[:p], u * aux["s"] * v[p:]
        kf = np.sqrt(2.0) * np.linalg.solve(Lc.T, e)
        L00 = self._red_L00
        k0 = np.linalg.solve(L00 @ L00.T, y0 - aux["mu0"]) - K.T @ kf
        C = self.selector
        g = C.T @ k0 + Phi.T @ (C.T @ kf)
        Ftg = self.free_end.F.T @ g
        r0 = self._red_m0 + self.free_end.F @ Ftg
        w = aux["CFd"].T @ kf
        rf = Phi @ r0 + aux["Fd"] @ w
        return r0, rf, self._red_omin + 0.5 * float(Ftg @ Ftg), 0.5 * float(w @ w), -(C.T @ kf), g

    def solve(self, tf: float) -> EP2Solution:
        """(EP2) at absolute terminal time ``tf in (t0, t0 + T]`` by Algorithm 1 (cached per ``tf``).

        Parameters
        ----------
        tf : float in ``(t0, t0 + T]``.

        Returns
        -------
        EP2Solution

        Raises
        ------
        SolverError
            ``Delta(tf)`` is not usable or (P4) could not be solved (the message names ``tf``).
        """
        key = float(tf)
        if key in self._cache:
            return self._cache[key]
        pr, sysm = self.problem, self.problem.system
        if not pr.t0 < tf <= pr.t0 + pr.T * (1 + 1e-12):
            raise ValueError(f"tf: must lie in (t0, t0 + T] = ({pr.t0}, {pr.t0 + pr.T}], got {tf}")
        if self.reduced:
            return self._solve_reduced(float(tf))
        try:
            sol = self._solve_full(tf)
        except SolverError as exc:
            alt = self._retry_reduced(key)
            if alt is None or not alt.p4.strong_duality:  # only a certified answer replaces the error
                self._cache.pop(key, None)
                raise exc from None
            return alt
        if not sol.p4.strong_duality:
            alt = self._retry_reduced(key)
            if alt is not None and alt.p4.strong_duality:
                return alt
            self._cache[key] = sol
        return sol

    def _retry_reduced(self, tf: float) -> EP2Solution | None:
        """The reduced form at ``tf`` after a failed or uncertified full solve (``ep2_form="auto"`` only; None when
        it fails too or does not apply)."""
        if not self._auto:
            return None
        try:
            if self.free_end is None:
                self._init_reduced()
            return self._solve_reduced(tf)
        except SolverError:
            return None

    def _solve_full(self, tf: float) -> EP2Solution:
        """(EP2) at ``tf`` as the full (P4) of :meth:`p4_data_deviation` or the general QC2QP of :meth:`ep2_data`."""
        key = float(tf)
        pr, sysm = self.problem, self.problem.system
        try:
            if self.general:
                data, T, C = self.ep2_data(tf)
            else:
                M, q, G1, G2, T, C = self.p4_data_deviation(tf)
        except np.linalg.LinAlgError as exc:  # Delta(tf) not numerically positive definite, or not finite
            raise SolverError(f"(EP2) at tf = {tf:.9g} (tf - t0 = {tf - pr.t0:.3g}): the reachability gramian "
                              f"Delta is beyond double precision ({exc}): check the scale of R and T") from None
        # y = Sf y^ with r0 rescaled by diag(Xi3)^-1/2 when its entries span many orders (large n, chains)
        Sf = self._scaling
        if Sf is not None:
            T = T * Sf[None, :]
            if self.general:
                data = tuple(X * Sf[:, None] * Sf[None, :] if i in (0, 2, 5) else
                             (X * Sf if i in (1, 3, 6) else X) for i, X in enumerate(data))
            else:
                M, q = M * Sf[:, None] * Sf[None, :], q * Sf
                G1, G2 = G1 * Sf[:, None] * Sf[None, :], G2 * Sf[:, None] * Sf[None, :]
        try:
            if self.general:
                res = solve_qc2qp_boundary(*data, scales=(pr.area.radius ** 2, pr.target.radius ** 2),
                                           solver=self.qc2qp_solver, fast=self.fast, warm_start=self._last_mu)
            else:
                res = solve_p4(M, q, G1, G2, pr.area.radius, pr.target.radius, solver=self.qc2qp_solver,
                               warm_start=self._last_mu, fast=self.fast)
        except (SolverError, ConfigError) as exc:  # ConfigError here: the (P4) data overflowed (not finite)
            cond = float(np.linalg.cond(C @ C.T)) if np.all(np.isfinite(C)) else float("inf")
            raise SolverError(f"(EP2) at tf = {tf:.9g} (tf - t0 = {tf - pr.t0:.3g}, cond Delta = {cond:.2g}): {exc}"
                              ) from None
        if res.method == "dual_newton":
            self._last_mu = res.dual_multipliers  # nearby terminal times have nearby multipliers
        path = "p4" if not self.general else ("fallback" if res.method == "nlp_fallback" else "qc2qp")
        n = sysm.n
        y = res.y if Sf is None else res.y * Sf
        r0, et = y[:n], y[n:]
        rf = T @ res.y
        x0 = pr.x0
        cost_outer = self.outer.cost(x0, r0) if self.affine is None else self.affine.cost(r0)
        cost_inner = float(et @ et)
        # nu = Delta^-1 (Phi r0 - rf) = -sqrt(2) C^-T e~ = 2 lambda2 D rf  (4.44)
        nu = -np.sqrt(2.0) * np.linalg.solve(C.T, et)
        # (4.43) in its general envelope form dV/dtau = nu^T A rf - 1/2 nu^T G nu, which equals
        # |rf|^2_Theta2 when nu = 2 lambda2 D rf and 0 when the target constraint is inactive.
        dcost = float(nu @ sysm.A @ rf - 0.5 * nu @ self.G @ nu)
        # nu = 2 lambda2 grad, grad = C^T S2 (C rf - c2) the half-gradient of the target constraint
        Drf = self.D_target @ rf
        if not pr.target.is_centered:
            Drf = Drf - self.selector.T @ (pr.target.shape @ pr.target.center)
        lam2 = float(Drf @ nu / (2 * Drf @ Drf)) if Drf @ Drf > 0 else 0.0
        tau = tf - pr.t0
        sol = EP2Solution(
            tf=float(tf),
            r0=r0,
            rf=rf,
            cost_outer=cost_outer,
            cost_inner=cost_inner,
            cost_time=pr.time_cost.phi(tau),
            dcost=dcost,
            dtime=pr.time_cost.dphi(tau),
            lambda2=lam2,
            p4=res,
            path=path,
            nu=nu,
            grad_outer=(2.0 * (self.outer.Xi3 @ r0 + self.outer.Xi2.T @ x0) if self.affine is None
                        else self.affine.gradient(r0)),
        )
        self._cache[key] = sol
        return sol

    def _solve_reduced(self, tf: float) -> EP2Solution:
        """(EP2) at ``tf`` in the reduced form of :meth:`reduced_data` (``path`` ``"reduced"``, or
        ``"reduced_fallback"`` when the IPOPT multi-start answered)."""
        pr, sysm = self.problem, self.problem.system
        first_error, res, aux, const = None, None, None, 0.0
        for escale in ("q0", "T"):   # the second scaling of v1 only when the first is not certified
            try:
                data, c_, a_ = self.reduced_data(tf, escale)
            except np.linalg.LinAlgError as exc:
                raise SolverError(f"(EP2) at tf = {tf:.9g} (tf - t0 = {tf - pr.t0:.3g}): the covariance of the "
                                  f"terminal position is singular in double precision ({exc}): check the scale of R "
                                  "and T") from None
            try:
                r_ = solve_qc2qp_boundary(*data, scales=(pr.area.radius ** 2, pr.target.radius ** 2),
                                          solver=self.qc2qp_solver, fast=self.fast,
                                          warm_start=self._last_mu_red if escale == "q0" else None)
            except (SolverError, ConfigError) as exc:
                first_error = first_error or exc
                continue
            if res is None or (r_.strong_duality and not res.strong_duality):
                res, aux, const = r_, a_, c_
            if res.strong_duality:
                break
        if res is None:
            raise SolverError(f"(EP2) at tf = {tf:.9g} (tf - t0 = {tf - pr.t0:.3g}, reduced form): {first_error}"
                              ) from None
        if res.method == "dual_newton" and aux["escale"] == "q0":
            self._last_mu_red = res.dual_multipliers  # the reduced form's own (other variables, other scale)
        r0, rf, cost_outer, cost_inner, nu, g = self._recover_reduced(res.y, aux)
        dcost = float(nu @ sysm.A @ rf - 0.5 * nu @ self.G @ nu)
        Drf = self.D_target @ rf
        if not pr.target.is_centered:
            Drf = Drf - self.selector.T @ (pr.target.shape @ pr.target.center)
        lam2 = float(Drf @ nu / (2 * Drf @ Drf)) if Drf @ Drf > 0 else 0.0
        # the objective's value and bound in the units of (P): the QC2QP's value plus the constant
        res = replace(res, value=float(res.value + const), dual_bound=float(res.dual_bound + const))
        sol = EP2Solution(tf=float(tf), r0=r0, rf=rf, cost_outer=cost_outer, cost_inner=cost_inner,
                          cost_time=pr.time_cost.phi(tf - pr.t0), dcost=dcost, dtime=pr.time_cost.dphi(tf - pr.t0),
                          lambda2=lam2, p4=res, path="reduced_fallback" if res.method == "nlp_fallback" else "reduced",
                          nu=nu, grad_outer=g)
        self._cache[float(tf)] = sol
        return sol

    def theta2(self, sol: EP2Solution) -> np.ndarray:
        """``Theta2 = -2 lambda2^2 D B R^-1 B^T D + lambda2 (A^T D + D A)`` of (4.43), ``D = C^T S2 C`` the
        target's shape (``dJ*/dtf = |rf|^2_Theta2`` when the target is centred at the origin).

        Parameters
        ----------
        sol : EP2Solution

        Returns
        -------
        (n, n) array
        """
        D, A, lam = self.D_target, self.problem.system.A, sol.lambda2
        return -2 * lam**2 * D @ self.G @ D + lam * (A.T @ D + D @ A)


# ----------------------------------------------------------------------------- terminal-time search
def bisection_search(solver: TimeCostlySolver, *, tolerance: float = TIME_COSTLY_SOLVER["tolerance"], scan: Sequence[float] | None = None,
                     max_iter: int = 60) -> tuple[float, list[BisectionStep], float]:
    """Bisection on (4.45) with the right-endpoint heuristic of Section 4.3.3.

    The right endpoint ``t_r`` is the first point of ``scan`` (ascending absolute times in
    ``(t0, t0 + T]``) where ``dJ*/dtf + dphi`` turns positive; the left endpoint is ``t0``
    (where ``J* -> inf``). Stops when two consecutive costs differ by at most ``tolerance``.
    If the derivative never turns positive, ``tf = t0 + T``.

    Parameters
    ----------
    solver : TimeCostlySolver
    tolerance : the stopping rule epsilon.
    scan : ascending absolute times for ``t_r`` (default: 40 uniform points).
    max_iter : largest number of bisection steps.

    Returns
    -------
    (tf, steps, t_r) : the answer, the list of :class:`BisectionStep`, the right endpoint.
    """
    pr = solver.problem
    if scan is None:
        scan = pr.t0 + pr.T * np.arange(1, 41) / 40
    t_r = None
    for t in scan:
        if solver.solve(t).dobjective > 0:
            t_r = float(t)
            break
    if t_r is None:
        end = pr.t0 + pr.T
        s = solver.solve(end)
        return end, [BisectionStep(end, s.objective, s.dobjective, (pr.t0, end))], end
    a, b = pr.t0, t_r
    steps: list[BisectionStep] = []
    prev = None
    for _ in range(max_iter):
        mid = 0.5 * (a + b)
        s = solver.solve(mid)
        steps.append(BisectionStep(mid, s.objective, s.dobjective, (a, b)))
        if s.dobjective > 0:
            b = mid
        else:
            a = mid
        if prev is not None and abs(s.objective - prev) <= tolerance:
            break
        prev = s.objective
    return steps[-1].tf, steps, t_r


def _refine(solver: TimeCostlySolver, a: float, b: float, *, xtol: float) -> float:
    """Root of the derivative of (P3) in ``[a, b]`` (sign change - to +) by bisection to ``xtol``."""
    while b - a > xtol:
        mid = 0.5 * (a + b)
        if solver.solve(mid).dobjective > 0:
            b = mid
        else:
            a = mid
    return 0.5 * (a + b)


def global_scan(solver: TimeCostlySolver, scan: np.ndarray, *, xtol: float = 1e-7) -> tuple[float, list[float]]:
    """Guard against a merely local ``tf``: evaluate (P3) on ``scan`` and refine every local minimum.

    Each grid cell where the derivative changes sign from - to + is refined by bisection
    on the exact derivative (4.43); the right end ``t0 + T`` is a candidate when the
    derivative is still negative there.

    Parameters
    ----------
    solver : TimeCostlySolver
    scan : ascending absolute times in ``(t0, t0 + T]``.
    xtol : the length of the refined intervals.

    Returns
    -------
    (best, candidates) : the best candidate ``tf`` and all of them.
    """
    pr = solver.problem
    d = np.array([solver.solve(t).dobjective for t in scan])
    candidates = []
    grid = np.concatenate([[pr.t0], scan])
    dgrid = np.concatenate([[-np.inf], d])
    for i in range(1, len(grid)):
        if dgrid[i - 1] <= 0 < dgrid[i]:
            candidates.append(_refine(solver, grid[i - 1] if i > 1 else pr.t0 + 1e-9 * pr.T, grid[i], xtol=xtol))
    if d[-1] <= 0:
        candidates.append(float(scan[-1]))
    if not candidates:  # derivative positive everywhere on the grid: minimum in the first cell
        candidates.append(_refine(solver, pr.t0 + 1e-9 * pr.T, float(scan[0]), xtol=xtol))
    best = min(candidates, key=lambda t: solver.solve(t).objective)
    return best, candidates


def _polish(solver: TimeCostlySolver, tf: float, *, xtol: float = 1e-7) -> float:
    """The stationary point (4.45) next to the branch and bound's best point ``tf``: bisection on the exact
    derivative between its evaluated neighbours when the derivative changes sign there (else ``tf``).
    It only adds evaluations, so the certificate's bracket stays valid."""
    ts = sorted(solver._cache)
    i = ts.index(tf)
    d = solver.solve(tf).dobjective
    lo = ts[i - 1] if d > 0 and i > 0 else tf
    hi = ts[i + 1] if d <= 0 and i + 1 < len(ts) else tf
    if lo == hi or not (solver.solve(lo).dobjective <= 0 < solver.solve(hi).dobjective):
        return tf
    try:
        return _refine(solver, lo, hi, xtol=xtol * solver.problem.T)
    except SolverError:
        return tf


# ----------------------------------------------------------------------------- (P)
#: Relative size of ``A e`` and ``Q e`` below which the translation ``e`` to the area's centre is a symmetry.
FRAME_RTOL = 1e-14


def frame_translation(problem: TimeCostlyProblem) -> np.ndarray | None:
    """The state ``e`` (positions at the area's centre, other coordinates zero) when translating the problem by
    ``-e`` changes nothing but the frame (``A e = 0``: an equilibrium, e.g. any position of a kinematic model;
    ``Q e = 0``: the outer cost does not weight those positions), else None.  Then (P) is solved about the
    area's centre (:func:`~twostage.timecostly.reference.solve_with_reference`) and its answer mapped back: a
    frame at 1e4 costs no accuracy (its outer cost would otherwise be ``|x0|^2 Xi`` terms of 1e8 cancelling to
    ~100) and keeps the bounds of the branch and bound translation-free."""
    c = np.asarray(problem.area.center, dtype=float)
    if not np.any(c):
        return None
    e = problem.selector.T @ c
    A, Q = problem.system.A, np.asarray(problem.Q, dtype=float)
    ne = float(np.linalg.norm(e))
    if float(np.linalg.norm(A @ e)) > FRAME_RTOL * float(np.linalg.norm(A, 2)) * ne:
        return None
    if float(np.linalg.norm(Q @ e)) > FRAME_RTOL * max(float(np.linalg.norm(Q, 2)), 1e-300) * ne:
        return None
    return e


def solve_time_costly(problem: TimeCostlyProblem, *, tolerance: float = TIME_COSTLY_SOLVER["tolerance"],
                      scan_points: int = TIME_COSTLY_SOLVER["scan_points"],
                      qc2qp_solver: str = TIME_COSTLY_SOLVER["qc2qp_solver"], tf_rtol: float = TF_RTOL,
                      tf_budget: int = TF_BUDGET, t0_points: int | None = None,
                      progress: Any = None) -> TimeCostlyResult:
    """Solve (P): the bisection of Section 4.3.3 and a proven global search over ``tf`` (branch and bound).

    The initial grid has ``scan_points`` points, or more when the fastest mode of ``A`` needs them
    (:func:`~twostage.timecostly.tf_bound.mode_resolution`); the branch and bound of
    :func:`~twostage.timecostly.tf_bound.certify_tf` refines it until the best objective found is within
    ``tf_rtol`` (relative) of a rigorous lower bound over ``(t0, t0 + T]``, or ``tf_budget`` (EP2) solves are
    spent (then ``tf_certificate.proven`` is False and the bracket is reported).  The reported ``tf`` is the
    best point found (the bisection's answer included).
    Defaults: :data:`twostage.defaults.TIME_COSTLY_SOLVER` (the ``solver`` section of the YAML).

    Parameters
    ----------
    problem : TimeCostlyProblem
    tolerance : float > 0, the thesis's stopping rule epsilon for the bisection.
    scan_points : int >= 2, the least number of points of the initial grid.
    qc2qp_solver : ``"CLARABEL"`` or ``"SCS"``, the conic solver of Algorithm 1.
    tf_rtol : float > 0, the relative precision of the proof over ``tf``.
    tf_budget : int >= 0, (EP2) solves allowed to the branch and bound beyond the initial grid.
    t0_points : int >= 3, for a free switching time (``problem.t0_range``): the least points of the ``t0``
        grid of :func:`~twostage.timecostly.free_t0.solve_free_t0` (default ``T0_POINTS``); refused for a fixed one.
    progress : accepted for a uniform call from the problem registry; not used.

    Returns
    -------
    TimeCostlyResult

    Raises
    ------
    ConfigError
        Bad options, or ``T`` too small for ``t0``.
    SolverError
        (EP2) failed at every scan point, or the simulation of the optimal controls failed.
    """
    if problem.x_ref is not None:
        from twostage.timecostly.reference import affine_frame, solve_with_reference, x_ref_form
        opts = dict(tolerance=tolerance, scan_points=scan_points, qc2qp_solver=qc2qp_solver, tf_rtol=tf_rtol,
                    tf_budget=tf_budget, t0_points=t0_points)
        if x_ref_form(problem) == "translation":   # an equilibrium: the same problem in the deviation x - x_ref
            return solve_with_reference(problem, solve_time_costly, **opts)
        shift = affine_frame(problem)
        if shift is not None:          # the affine LQ about the area's centre (x_ref moved with it), mapped back
            return solve_with_reference(problem, solve_time_costly, by=shift, **opts)
    shift = None if problem.x_ref is not None else frame_translation(problem)
    if shift is not None:              # a far frame that is a symmetry: solved at the area's centre, mapped back
        import copy

        from twostage.timecostly.reference import solve_with_reference
        moved = copy.copy(problem)
        object.__setattr__(moved, "x_ref", shift)   # |x - shift|_Q = |x|_Q and A shift = 0: the same problem
        res = solve_with_reference(moved, solve_time_costly, tolerance=tolerance, scan_points=scan_points,
                                   qc2qp_solver=qc2qp_solver, tf_rtol=tf_rtol, tf_budget=tf_budget,
                                   t0_points=t0_points)
        res.problem = problem if problem.t0_range is None else res.problem
        if problem.t0_range is not None:
            object.__setattr__(res.problem, "x_ref", None)
        return res
    if problem.t0_range is not None:   # a free switching time: the (t0, tf) search of free_t0
        from twostage.timecostly.free_t0 import solve_free_t0
        return solve_free_t0(problem, solve=solve_time_costly, make_solver=TimeCostlySolver, polish=_polish,
                             tolerance=tolerance, scan_points=scan_points, qc2qp_solver=qc2qp_solver,
                             tf_rtol=tf_rtol, tf_budget=tf_budget,
                             **({} if t0_points is None else {"t0_points": t0_points}))
    if t0_points is not None:
        raise ConfigError("t0_points: only for a free switching time (t0 given as a range (min, max))")
    # every option checked before any work, by the same check as the YAML's solver section (twostage.options)
    opts = check_options(tolerance=tolerance, scan_points=scan_points, qc2qp_solver=qc2qp_solver, tf_rtol=tf_rtol,
                         tf_budget=tf_budget)
    tol, scan_points, qc2qp_solver = opts["tolerance"], opts["scan_points"], opts["qc2qp_solver"]
    tf_rtol, tf_budget = opts["tf_rtol"], opts["tf_budget"]
    t_start = time.perf_counter()
    solver = TimeCostlySolver(problem, qc2qp_solver=qc2qp_solver)
    sysm = problem.system
    h = mode_resolution(sysm.A, hamiltonian_matrix(sysm.A, sysm.B, np.zeros_like(sysm.A), problem.R), problem.T)
    points = int(max(scan_points, min(np.ceil(problem.T / h), MAX_GRID)))
    scan = problem.t0 + problem.T * np.arange(1, points + 1) / points
    if not scan[0] > problem.t0:
        raise ConfigError(f"T: too small for t0 = {problem.t0:g}: t0 + T / scan_points rounds to t0 (T = {problem.T:g})")
    failed: list[dict] = []
    ok = []
    for t in scan:  # a failed (EP2) solve drops that scan point (reported) instead of the whole search
        try:
            solver.solve(t)
            ok.append(t)
        except SolverError as exc:
            failed.append({"tf": float(t), "error": str(exc)})
    if not ok:
        with np.errstate(all="ignore"):  # the (P4) objective blkdiag(Xi3, I): outer and inner cost scales
            w3 = np.linalg.eigvalsh(0.5 * (solver.outer.Xi3 + solver.outer.Xi3.T))
            c3 = float(max(w3[-1], 1.0) / min(w3[0], 1.0)) if w3[0] > 0 else float("inf")
        hint = (f" [the outer and inner stage costs differ by a factor {c3:.2g}: beyond the (EP2) solvers in double "
                f"precision; check t0 = {problem.t0:g} (the outer stage's duration) and the scale of Q, R]"
                ) if not c3 < 1e10 else ""
        raise SolverError(f"(EP2) failed at every scan point; first: {failed[0]['error']}{hint}")
    t_scan = time.perf_counter()
    cert = certify_tf(solver, scan, rtol=tf_rtol, max_evaluations=int(tf_budget))
    try:
        tf_bis, steps, t_r = bisection_search(solver, tolerance=tol, scan=np.array(ok))
    except SolverError as exc:  # the thesis's bisection hit an (EP2) failure: the branch and bound answers
        failed.append({"tf": math.nan, "error": f"bisection (Sec. 4.3.3): {exc}"})
        tf_bis = cert.tf if np.isfinite(cert.tf) else float(ok[0])
        s_b = solver.solve(tf_bis)
        steps, t_r = [BisectionStep(tf_bis, s_b.objective, s_b.dobjective, (problem.t0, tf_bis))], tf_bis
    cands = [tf_bis] + ([cert.tf, _polish(solver, cert.tf)] if np.isfinite(cert.tf) else [])
    # an infeasible (EP2) point (an uncertified IPOPT answer off the constraints) is never the answer if any is not
    cands = [t for t in cands if feasible(solver.solve(t))] or cands
    best = min(cands, key=lambda t: solver.solve(t).objective)
    evaluated = sorted(t for t in solver._cache)
    objs = np.array([solver._cache[t].objective for t in evaluated])
    # the local minima among the evaluated points (the best few), for the record
    loc = [i for i in range(len(evaluated)) if (i == 0 or objs[i] <= objs[i - 1])
           and (i == len(evaluated) - 1 or objs[i] <= objs[i + 1])]
    candidates = [float(evaluated[i]) for i in sorted(loc, key=lambda i: objs[i])[:24]]
    sol = solver.solve(best)
    cert_d = cert.to_dict()
    if sol.objective < cert_d["upper_bound"]:  # the polished point is a better (still valid) upper bound
        cert_d.update(upper_bound=float(sol.objective), tf=float(sol.tf))
    t_search = time.perf_counter()
    traj = None
    if not solver.reduced:  # the CVODES closed loop (needs the fixed-end cost-to-go at every horizon)
        try:
            traj = simulate(problem, sol)
        except RuntimeError:  # CasADi/CVODES failure or cost-to-go beyond double precision: the exact propagation
            traj = None
        if traj is not None and not (np.all(np.isfinite(traj.x)) and np.isfinite(traj.cost_outer + traj.cost_inner)):
            traj = None
    if traj is None:
        try:
            traj = propagate(problem, sol)
        except (RuntimeError, np.linalg.LinAlgError, ValueError) as exc:
            raise SolverError(f"check of the optimal controls at tf = {sol.tf:.9g}: neither the CVODES simulation "
                              f"nor the exact propagation applies ({exc}): check the scale of Q and R") from None
    if not (np.all(np.isfinite(traj.x)) and np.all(np.isfinite(traj.u))
            and np.isfinite(traj.cost_outer + traj.cost_inner)):
        raise SolverError(f"simulation of the optimal controls (CVODES) returned non-finite values at "
                          f"tf = {sol.tf:.9g}; the solution cannot be checked")
    t_end = time.perf_counter()
    sols = [solver._cache[t] for t in evaluated]
    return TimeCostlyResult(
        problem=problem, solution=sol, bisection=steps, bisection_tf=tf_bis, right_endpoint=t_r,
        candidates=candidates, scan_tf=np.array(evaluated), scan_cost=objs,
        scan_derivative=np.array([s.dobjective for s in sols]), trajectory=traj,
        scan_certified=np.array([bool(s.p4.strong_duality) for s in sols]),
        timing={"scan_s": t_scan - t_start, "search_s": t_search - t_scan, "simulate_s": t_end - t_search,
                "total_s": t_end - t_start, "ep2_solves": len(solver._cache)},
        failed_scan_points=failed, tf_certificate=cert_d,
    )
