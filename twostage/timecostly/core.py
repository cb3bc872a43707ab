"""Chapter 4: two-stage optimal control toward a target inside a time-costly area.

Problem (P): steer ``x' = A x + B u`` from ``x0`` to the boundary of the time-costly
ellipsoid ``|x_p|^2_{D_p} = d1^2`` at the fixed switching time ``t0`` and then into the
target ``|x_p|^2_{D_p} <= d2^2`` at a free terminal time ``tf in (t0, t0 + T]``, minimising

    1/2 int_0^t0 |u|_R^2 + |x|_Q^2 dt + 1/2 int_t0^tf |u|_R^2 dt + phi(tf - t0).

For a fixed ``tf`` the problem reduces to (EP2)/(P4), solved with a certificate by
Algorithm 1 (:func:`twostage.qc2qp.solver.solve_p4`). The terminal time is searched by the
bisection of Section 4.3.3 on the first-order condition (4.45), using the exact
derivative (4.43), and guarded by a scan of the whole interval so the reported ``tf`` is
the best local minimiser found on a uniform grid (not only the first one).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from twostage import _validate as v
from twostage.errors import ConfigError, SolverError
from twostage.linear.lq import OuterCost, outer_cost_matrices, reachability_gramian, transition_matrix
from twostage.linear.lti import LTISystem, is_reachable
from twostage.qc2qp.solver import P4Result, solve_p4


# ----------------------------------------------------------------------------- time cost
@dataclass(frozen=True)
class TimeCost:
    """Elapsed-time cost ``phi`` of (4.12): a strictly increasing C^1 function with derivative.

    Build it from polynomial coefficients with :meth:`polynomial` (ascending powers,
    ``[c0, c1, c2]`` means ``c0 + c1 t + c2 t^2``) or from any callable pair.
    """

    phi: Callable[[float], float]
    dphi: Callable[[float], float]
    coefficients: tuple[float, ...] | None = None

    @classmethod
    def polynomial(cls, coefficients: Sequence[float], name: str = "time_cost") -> "TimeCost":
        c = v.vector(coefficients, name)
        if c.size == 0:
            raise ConfigError(f"{name}: needs at least one coefficient")
        poly = np.polynomial.Polynomial(c)
        dpoly = poly.deriv()
        return cls(lambda t: float(poly(t)), lambda t: float(dpoly(t)), tuple(float(x) for x in c))

    def check_increasing(self, T: float, name: str = "time_cost") -> None:
        """Reject ``phi`` that is not strictly increasing on ``[0, T]`` (needed by Remark 4.1)."""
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


# ----------------------------------------------------------------------------- problem
@dataclass(frozen=True)
class TimeCostlyProblem:
    """Problem (P) of Section 4.2 in general form (position dimension p = 2 or 3).

    Attributes
    ----------
    system : LTISystem with ``n = 2p`` states (position block first) and ``m`` inputs.
    Q : (n, n) PSD state weight of the outer stage.
    R : (m, m) PD input weight.
    D_p : (p, p) PD shape of the areas (4.4)-(4.7).
    d1, d2 : radii of the time-costly area and the target, ``d1 > d2 > 0``.
    x0 : (n,) initial state, outside the time-costly area.
    t0 : switching time (fixed, > 0).
    T : maximal inner-stage duration; ``tf in (t0, t0 + T]``.
    time_cost : :class:`TimeCost`.
    """

    system: LTISystem
    Q: np.ndarray
    R: np.ndarray
    D_p: np.ndarray
    d1: float
    d2: float
    x0: np.ndarray
    t0: float
    T: float
    time_cost: TimeCost

    def __post_init__(self) -> None:
        if not isinstance(self.system, LTISystem):
            raise ConfigError(f"system: must be a twostage.linear.lti.LTISystem (e.g. double_integrator(2)), got "
                              f"{type(self.system).__name__}")
        n, m, p = self.system.n, self.system.m, self.system.p
        set_ = lambda k, val: object.__setattr__(self, k, val)  # noqa: E731 (frozen dataclass)
        set_("Q", v.positive_semidefinite(v.matrix(self.Q, "Q", (n, n)), "Q"))
        set_("R", v.positive_definite(v.matrix(self.R, "R", (m, m)), "R"))
        set_("D_p", v.positive_definite(v.matrix(self.D_p, "D_p", (p, p)), "D_p"))
        set_("d1", v.positive_scalar(self.d1, "d1"))
        set_("d2", v.positive_scalar(self.d2, "d2"))
        if not self.d2 < self.d1:
            raise ConfigError(f"d2: the target radius must be smaller than d1 = {self.d1}, got {self.d2}")
        set_("x0", v.vector(self.x0, "x0", n))
        set_("t0", v.positive_scalar(self.t0, "t0"))
        set_("T", v.positive_scalar(self.T, "T"))
        if not is_reachable(self.system.A, self.system.B):
            raise ConfigError("dynamics: (A, B) is not reachable (Assumption 4.1)")
        if not np.isfinite(self.d1 * self.d1):
            raise ConfigError(f"d1: too large (d1^2 overflows), got {self.d1:g}")
        xp = self.x0[:p]
        with np.errstate(over="ignore", invalid="ignore"):
            xDx = float(xp @ self.D_p @ xp)
        if not np.isfinite(xDx):
            raise ConfigError("x0: too large (|x0_p|^2_D_p overflows)")
        if xDx <= self.d1 * self.d1:
            raise ConfigError(
                f"x0: must start outside the time-costly area (|x0_p|_D_p = {np.sqrt(xp @ self.D_p @ xp):.4g} <= d1 = {self.d1})"
            )
        if not isinstance(self.time_cost, TimeCost):
            raise ConfigError("time_cost: must be a TimeCost")
        self.time_cost.check_increasing(self.T)

    @property
    def D(self) -> np.ndarray:
        """(n, n) ``blkdiag(D_p, 0)`` of (4.5)."""
        n, p = self.system.n, self.system.p
        D = np.zeros((n, n))
        D[:p, :p] = self.D_p
        return D


# ----------------------------------------------------------------------------- (EP2) at fixed tf
@dataclass
class EP2Solution:
    """Solution of (EP2) for one terminal time (absolute ``tf``).

    ``cost`` is J*(tf) of (4.42) including the constant ``|x0|^2_Xi1``; ``objective`` adds
    ``phi(tf - t0)``; ``dcost`` is (4.43) and ``dobjective`` adds ``dphi``.
    """

    tf: float
    r0: np.ndarray
    rf: np.ndarray
    cost_outer: float
    cost_inner: float
    cost_time: float
    dcost: float
    dtime: float
    lambda2: float
    p4: P4Result

    @property
    def cost(self) -> float:
        return self.cost_outer + self.cost_inner

    @property
    def objective(self) -> float:
        return self.cost + self.cost_time

    @property
    def dobjective(self) -> float:
        return self.dcost + self.dtime


class TimeCostlySolver:
    """Evaluates (EP2) and its derivative for any terminal time of one :class:`TimeCostlyProblem`.

    The outer-stage matrices ``Xi`` (4.31) depend only on ``t0`` and are computed once.
    """

    def __init__(self, problem: TimeCostlyProblem, *, qc2qp_solver: str = "CLARABEL"):
        self.problem = problem
        self.qc2qp_solver = qc2qp_solver
        sysm = problem.system
        try:
            self.outer: OuterCost = outer_cost_matrices(sysm.A, sysm.B, problem.Q, problem.R, problem.t0)
        except (SolverError, np.linalg.LinAlgError) as exc:
            raise SolverError(f"outer stage over [0, t0 = {problem.t0:.6g}]: {exc}") from None
        if not all(np.all(np.isfinite(X)) for X in (self.outer.Xi1, self.outer.Xi2, self.outer.Xi3)):
            raise SolverError(f"outer stage over [0, t0 = {problem.t0:.6g}]: the cost matrices Xi (4.31) are not "
                              "finite (overflow: weights or t0 too large?)")
        n = sysm.n
        D = problem.D
        self.Gamma1 = np.block([[D, np.zeros((n, n))], [np.zeros((n, n)), np.zeros((n, n))]])
        self.Gamma2 = np.block([[np.zeros((n, n)), np.zeros((n, n))], [np.zeros((n, n)), D]])
        self.G = sysm.B @ np.linalg.solve(problem.R, sysm.B.T)
        self._cache: dict[float, EP2Solution] = {}
        self._last_mu: tuple[float, float] | None = None

    def p4_data(self, tf: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``M, q`` of (4.36)-(4.37) and ``Phi(tf, t0)``, ``Delta(tf)``."""
        pr, sysm = self.problem, self.problem.system
        tau = tf - pr.t0
        Phi = transition_matrix(sysm.A, tau)
        Delta = reachability_gramian(sysm.A, sysm.B, pr.R, tau)
        Dinv_Phi = np.linalg.solve(Delta, Phi)
        M1 = self.outer.Xi3 + 0.5 * Phi.T @ Dinv_Phi  # (4.37a)
        M2 = -0.5 * Dinv_Phi.T  # (4.37b)  (Delta symmetric)
        M3 = 0.5 * np.linalg.inv(Delta)  # (4.37c)
        M = np.block([[M1, M2], [M2.T, M3]])
        M = 0.5 * (M + M.T)
        q = np.concatenate([self.outer.Xi2.T @ pr.x0, np.zeros(sysm.n)])  # (4.36b): q^T y = x0^T Xi2 r0
        return M, q, Phi, Delta

    def p4_data_deviation(self, tf: float):
        """(P4) in the well-conditioned variables ``(r0, e~)`` with ``rf = Phi r0 + sqrt(2) C e~``.

        ``Delta(tf) = C C^T`` (Cholesky). The inner cost ``1/2 |Phi r0 - rf|^2_{Delta^-1}`` becomes
        ``|e~|^2``, so the objective matrix is ``blkdiag(Xi3, I)`` and does not blow up like
        ``(tf - t0)^-3`` as ``tf -> t0`` (the form (4.36)-(4.37) cancels huge terms there); the target
        constraint becomes ``|T y'|^2_D <= d2^2`` with ``T = [Phi, sqrt(2) C]``. Same minimiser.
        Returns ``M', q', Gamma1', Gamma2', T, C``.
        """
        pr, sysm = self.problem, self.problem.system
        n = sysm.n
        tau = tf - pr.t0
        Phi = transition_matrix(sysm.A, tau)
        C = np.linalg.cholesky(reachability_gramian(sysm.A, sysm.B, pr.R, tau))
        T = np.hstack([Phi, np.sqrt(2.0) * C])
        Z = np.zeros((n, n))
        M = np.block([[self.outer.Xi3, Z], [Z, np.eye(n)]])
        q = np.concatenate([self.outer.Xi2.T @ pr.x0, np.zeros(n)])
        return M, q, self.Gamma1, T.T @ self.problem.D @ T, T, C

    def solve(self, tf: float) -> EP2Solution:
        """(EP2) at absolute terminal time ``tf in (t0, t0 + T]`` by Algorithm 1."""
        key = float(tf)
        if key in self._cache:
            return self._cache[key]
        pr, sysm = self.problem, self.problem.system
        if not pr.t0 < tf <= pr.t0 + pr.T * (1 + 1e-12):
            raise ValueError(f"tf: must lie in (t0, t0 + T] = ({pr.t0}, {pr.t0 + pr.T}], got {tf}")
        try:
            M, q, G1, G2, T, C = self.p4_data_deviation(tf)
        except np.linalg.LinAlgError as exc:  # Delta(tf) not numerically positive definite, or not finite
            raise SolverError(f"(EP2) at tf = {tf:.9g} (tf - t0 = {tf - pr.t0:.3g}): the reachability gramian "
                              f"Delta is not usable ({exc})") from None
        try:
            res = solve_p4(M, q, G1, G2, pr.d1, pr.d2, solver=self.qc2qp_solver, warm_start=self._last_mu)
        except (SolverError, ConfigError) as exc:  # ConfigError here: the (P4) data overflowed (not finite)
            cond = float(np.linalg.cond(C @ C.T)) if np.all(np.isfinite(C)) else float("inf")
            raise SolverError(f"(EP2) at tf = {tf:.9g} (tf - t0 = {tf - pr.t0:.3g}, cond Delta = {cond:.2g}): {exc}"
                              ) from None
        if res.method == "dual_newton":
            self._last_mu = res.dual_multipliers  # nearby terminal times have nearby multipliers
        n = sysm.n
        r0, et = res.y[:n], res.y[n:]
        rf = T @ res.y
        x0 = pr.x0
        cost_outer = self.outer.cost(x0, r0)
        cost_inner = float(et @ et)
        # nu = Delta^-1 (Phi r0 - rf) = -sqrt(2) C^-T e~ = 2 lambda2 D rf  (4.44)
        nu = -np.sqrt(2.0) * np.linalg.solve(C.T, et)
        # (4.43) in its general envelope form dV/dtau = nu^T A rf - 1/2 nu^T G nu, which equals
        # |rf|^2_Theta2 when nu = 2 lambda2 D rf and 0 when the target constraint is inactive.
        dcost = float(nu @ sysm.A @ rf - 0.5 * nu @ self.G @ nu)
        Drf = pr.D @ rf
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
        )
        self._cache[key] = sol
        return sol

    def theta2(self, sol: EP2Solution) -> np.ndarray:
        """``Theta2 = -2 lambda2^2 D B R^-1 B^T D + lambda2 (A^T D + D A)`` of (4.43)."""
        D, A, lam = self.problem.D, self.problem.system.A, sol.lambda2
        return -2 * lam**2 * D @ self.G @ D + lam * (A.T @ D + D @ A)


# ----------------------------------------------------------------------------- terminal-time search
@dataclass
class BisectionStep:
    """One iteration of the bisection of Section 4.3.3 (Fig. 4.3)."""

    tf: float
    cost: float
    derivative: float
    interval: tuple[float, float]


def bisection_search(solver: TimeCostlySolver, *, tolerance: float = 1e-4, scan: Sequence[float] | None = None,
                     max_iter: int = 60) -> tuple[float, list[BisectionStep], float]:
    """Bisection on (4.45) with the right-endpoint heuristic of Section 4.3.3.

    The right endpoint ``t_r`` is the first point of ``scan`` (ascending absolute times in
    ``(t0, t0 + T]``) where ``dJ*/dtf + dphi`` turns positive; the left endpoint is ``t0``
    (where ``J* -> inf``). Stops when two consecutive costs differ by at most ``tolerance``.
    Returns ``(tf, steps, t_r)``; if the derivative never turns positive, ``tf = t0 + T``.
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
    derivative is still negative there. Returns the best candidate and all candidates.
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


# ----------------------------------------------------------------------------- trajectory
@dataclass
class Trajectory:
    """Simulated optimal trajectory: ``t`` (k,), ``x`` (k, n), ``u`` (k, m) and the recomputed costs."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    cost_outer: float
    cost_inner: float
    switch_error: float
    terminal_error: float


def _arc_integrator(A, B, Q, R, grid, *, hamiltonian: bool):
    """CasADi (CVODES) integrator of an optimal arc ``(x, lambda)`` with output on ``grid``.

    Outer arc (hamiltonian=True): ``x' = A x + B u``, ``lambda' = -Q x - A^T lambda``; inner arc:
    ``lambda' = -A^T lambda`` (Q = 0 there). ``u = -R^-1 B^T lambda`` in both. The quadrature is the
    stage cost ``1/2 (|u|_R^2 + |x|_Q^2)``.
    """
    import casadi as ca

    n = A.shape[0]
    z = ca.SX.sym("z", 2 * n)
    x, lam = z[:n], z[n:]
    RiBt = np.linalg.solve(R, B.T)
    u = -ca.mtimes(RiBt, lam)
    Qa = Q if hamiltonian else np.zeros_like(Q)
    # entries far below the integrator's resolution (|Q_ij| < 1e-100) only stall CVODES (found by fuzzing:
    # Q = 1e-153 I gave CV_TOO_MUCH_WORK); they change nothing at tolerance 1e-12, so the simulation drops them
    Qa = np.where(np.abs(Qa) < 1e-100, 0.0, Qa)
    ode = ca.vertcat(ca.mtimes(A, x) + ca.mtimes(B, u), -ca.mtimes(Qa, x) - ca.mtimes(A.T, lam))
    quad = 0.5 * (ca.mtimes([u.T, R, u]) + ca.mtimes([x.T, Qa, x]))
    return ca.integrator("arc", "cvodes", {"x": z, "ode": ode, "quad": quad}, 0.0, list(grid),
                         {"abstol": 1e-12, "reltol": 1e-12, "disable_internal_warnings": True,
                          "show_eval_warnings": False})


def simulate(problem: TimeCostlyProblem, sol: EP2Solution, *, points_outer: int = 301,
             points_inner: int = 101) -> Trajectory:
    """Simulate the optimal controls (4.35) then (4.13) with CasADi integrators.

    Outer stage: on each interval of a uniform grid the feedback law (4.35) is applied from the
    *current integrated state*: the costate is re-initialised as ``lambda = 2 (Xi1 x + Xi2 r*(t0))``
    with the cost-to-go matrices of the remaining horizon, and the Hamiltonian system is integrated
    over the interval. This is the closed loop of (4.35) (exact along the optimal arc) and, unlike
    one forward integration of the Hamiltonian system, stays accurate on long or stiff horizons.
    Inner stage: the open-loop control (4.13) through its costate ``lambda' = -A^T lambda``.
    """
    from twostage.linear.lq import outer_cost_matrices_grid

    A, B, Q, R = problem.system.A, problem.system.B, problem.Q, problem.R
    n, t0 = problem.system.n, problem.t0
    t_o = np.linspace(0.0, t0, points_outer)
    dt = t_o[1] - t_o[0]
    F = _arc_integrator(A, B, Q, R, [0.0, dt], hamiltonian=True)
    costs = outer_cost_matrices_grid(A, B, Q, R, t0, t_o[:-1])
    RiBt = np.linalg.solve(R, B.T)
    x_o = np.empty((points_outer, n))
    u_o = np.empty((points_outer, problem.system.m))
    x_o[0] = problem.x0
    c_o = 0.0
    for k, oc in enumerate(costs):
        lam = 2.0 * (oc.Xi1 @ x_o[k] + oc.Xi2 @ sol.r0)  # costate = gradient of the cost-to-go
        u_o[k] = -RiBt @ lam  # (4.35): u = -H x - L r with H = 2 R^-1 B^T Xi1, L = 2 R^-1 B^T Xi2
        out = F(x0=np.concatenate([x_o[k], lam]))
        x_o[k + 1] = np.array(out["xf"])[:n, -1]
        c_o += float(np.array(out["qf"]).ravel()[-1])
    tau = sol.tf - t0
    Delta = reachability_gramian(A, B, R, tau)
    nu = np.linalg.solve(Delta, transition_matrix(A, tau) @ sol.r0 - sol.rf)
    lam_i = transition_matrix(A.T, tau) @ nu
    t_i = np.linspace(0.0, tau, points_inner)
    out = _arc_integrator(A, B, Q, R, t_i, hamiltonian=False)(x0=np.concatenate([x_o[-1], lam_i]))
    Z = np.array(out["xf"]).T
    x_i, u_i = Z[:, :n], -(RiBt @ Z[:, n:].T).T
    c_i = float(np.array(out["qf"]).ravel()[-1])
    t = np.concatenate([t_o, t0 + t_i[1:]])
    x = np.vstack([x_o, x_i[1:]])
    u = np.vstack([u_o[:-1], u_i])  # u at the switching instant is the inner control
    return Trajectory(t, x, u, c_o, c_i,
                      float(np.max(np.abs(x_o[-1] - sol.r0))), float(np.max(np.abs(x_i[-1] - sol.rf))))


# ----------------------------------------------------------------------------- result
@dataclass
class TimeCostlyResult:
    """Solution of (P). Costs follow (P): ``cost_total = outer + inner + phi(tf - t0)``
    with the constant ``|x0|^2_Xi1`` included in ``outer``."""

    problem: TimeCostlyProblem
    solution: EP2Solution
    bisection: list[BisectionStep]
    bisection_tf: float
    right_endpoint: float
    candidates: list[float]
    scan_tf: np.ndarray
    scan_cost: np.ndarray
    scan_derivative: np.ndarray
    trajectory: Trajectory
    scan_certified: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    failed_scan_points: list = field(default_factory=list)
    timing: dict = field(default_factory=dict)

    @property
    def tf(self) -> float:
        return self.solution.tf

    @property
    def cost_total(self) -> float:
        return self.solution.objective

    @property
    def bisection_cost(self) -> float:
        return self.bisection[-1].cost

    def certificate(self) -> dict:
        p4 = self.solution.p4
        return {"method": p4.method, "strong_duality": bool(p4.strong_duality), "gap": float(p4.gap),
                "branch": p4.branch, "details": p4.to_dict()}

    #: Tolerance of the simulation checks (switching/terminal state error, relative cost error).
    CHECK_TOL = 1e-5

    def checks(self) -> dict:
        """The simulated trajectory against the closed form; ``ok`` is False when any error exceeds
        :attr:`CHECK_TOL` or is not finite (e.g. a NaN from the integrator)."""
        s, tr = self.solution, self.trajectory
        cost_sim = tr.cost_outer + tr.cost_inner + s.cost_time
        out = {"switch_error": tr.switch_error, "terminal_error": tr.terminal_error, "cost_simulated": cost_sim,
               "cost_rel_error": abs(cost_sim - s.objective) / abs(s.objective)}
        out["ok"] = bool(all(float(out[k]) <= self.CHECK_TOL for k in ("switch_error", "terminal_error",
                                                                       "cost_rel_error")))
        out["tolerance"] = self.CHECK_TOL
        return out

    def to_dict(self) -> dict:
        """JSON-able dict: the ``result.json`` of ``twostage solve``."""
        s, tr, pr = self.solution, self.trajectory, self.problem
        return {
            "problem": "time_costly",
            "tf": s.tf,
            "t0": pr.t0,
            "switching_state": s.r0.tolist(),
            "terminal_state": s.rf.tolist(),
            "cost_total": s.objective,
            "cost_terms": {"outer": s.cost_outer, "inner": s.cost_inner, "time": s.cost_time},
            "derivative": {"dJ": s.dcost, "dphi": s.dtime, "lambda2": s.lambda2},
            "certificate": self.certificate(),
            "bisection": [{"tf": b.tf, "cost": b.cost, "derivative": b.derivative, "interval": list(b.interval)}
                          for b in self.bisection],
            "bisection_result": {"tf": self.bisection_tf, "cost": self.bisection_cost,
                                 "right_endpoint": self.right_endpoint},
            "scan_certificates": {
                "points": int(len(self.scan_tf)),
                "certified": int(np.sum(self.scan_certified)),
                "uncertified_tf": [float(t) for t, c in zip(self.scan_tf, self.scan_certified) if not c],
                "failed": list(self.failed_scan_points),
            },
            "global_search": {"candidates": list(self.candidates),
                              "scan": {"tf": self.scan_tf.tolist(), "cost": self.scan_cost.tolist(),
                                       "derivative": self.scan_derivative.tolist()}},
            "checks": self.checks(),
            "trajectory": {"t": tr.t.tolist(), "x": tr.x.tolist(), "u": tr.u.tolist()},
            "timing": dict(self.timing),
        }


def solve_time_costly(problem: TimeCostlyProblem, *, tolerance: float = 1e-4, scan_points: int = 200,
                      qc2qp_solver: str = "CLARABEL") -> TimeCostlyResult:
    """Solve (P): bisection of Section 4.3.3 plus a global scan of ``(t0, t0 + T]``.

    ``tolerance`` is the thesis's stopping rule epsilon for the bisection. The reported
    ``tf`` is the best of the bisection result and every refined local minimum of the
    scan (``scan_points`` uniform points), so a bisection that stops at a worse local
    minimum is overridden (and both are reported).
    """
    import time

    if scan_points < 2:
        raise ConfigError(f"scan_points: must be at least 2, got {scan_points}")
    tol = v.positive_scalar(tolerance, "tolerance")
    t_start = time.perf_counter()
    solver = TimeCostlySolver(problem, qc2qp_solver=qc2qp_solver)
    scan = problem.t0 + problem.T * np.arange(1, scan_points + 1) / scan_points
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
        raise SolverError(f"(EP2) failed at every scan point; first: {failed[0]['error']}")
    scan = np.array(ok)
    sols = [solver.solve(t) for t in scan]
    t_scan = time.perf_counter()
    tf_bis, steps, t_r = bisection_search(solver, tolerance=tol, scan=scan)
    best, candidates = global_scan(solver, scan)
    best = min([best, tf_bis], key=lambda t: solver.solve(t).objective)
    sol = solver.solve(best)
    t_search = time.perf_counter()
    try:
        traj = simulate(problem, sol)
    except RuntimeError as exc:  # CasADi/CVODES failure: no trustworthy check of the solution
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise SolverError(f"simulation of the optimal controls (CVODES) failed at tf = {sol.tf:.9g}: {first}") from None
    if not (np.all(np.isfinite(traj.x)) and np.all(np.isfinite(traj.u))
            and np.isfinite(traj.cost_outer + traj.cost_inner)):
        raise SolverError(f"simulation of the optimal controls (CVODES) returned non-finite values at "
                          f"tf = {sol.tf:.9g}; the solution cannot be checked")
    t_end = time.perf_counter()
    return TimeCostlyResult(
        problem=problem, solution=sol, bisection=steps, bisection_tf=tf_bis, right_endpoint=t_r,
        candidates=candidates, scan_tf=scan, scan_cost=np.array([s.objective for s in sols]),
        scan_derivative=np.array([s.dobjective for s in sols]), trajectory=traj,
        scan_certified=np.array([bool(s.p4.strong_duality) for s in sols]),
        timing={"scan_s": t_scan - t_start, "search_s": t_search - t_scan, "simulate_s": t_end - t_search,
                "total_s": t_end - t_start, "ep2_solves": len(solver._cache)},
        failed_scan_points=failed,
    )
