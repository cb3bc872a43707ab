"""Simulation of the optimal controls of the time-costly problem with CasADi (CVODES) integrators: the
feedback law (4.35) over the outer stage, the open-loop control (4.13) over the inner stage.  The
simulated trajectory is the independent check of the closed-form solution (``checks`` of the result).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

import scipy.linalg as sla

from twostage.linear.lq import gramian_factor, outer_cost_matrices_grid, transition_matrix
from twostage.timecostly.problem import TimeCostlyProblem
from twostage.linear.affine import cost_to_go_gradient, steady_state
from twostage.timecostly.result import EP2Solution, Trajectory

__all__ = ["simulate", "propagate"]


def _arc_integrator(A, B, Q, R, grid, *, hamiltonian: bool, x_ref=None):
    """CasADi (CVODES) integrator of an optimal arc ``(x, lambda)`` with output on ``grid``.

    Outer arc (hamiltonian=True): ``x' = A x + B u``, ``lambda' = -Q (x - x_ref) - A^T lambda``; inner arc:
    ``lambda' = -A^T lambda`` (Q = 0 there). ``u = -R^-1 B^T lambda`` in both. The quadrature is the
    stage cost ``1/2 (|u|_R^2 + |x - x_ref|_Q^2)`` (``x_ref`` None: the origin).
    """
    n = A.shape[0]
    z = ca.SX.sym("z", 2 * n)
    x, lam = z[:n], z[n:]
    RiBt = np.linalg.solve(R, B.T)
    u = -ca.mtimes(RiBt, lam)
    Qa = Q if hamiltonian else np.zeros_like(Q)
    # entries far below the integrator's resolution (|Q_ij| < 1e-100) only stall CVODES (found by fuzzing:
    # Q = 1e-153 I gave CV_TOO_MUCH_WORK); they change nothing at tolerance 1e-12, so the simulation drops them
    Qa = np.where(np.abs(Qa) < 1e-100, 0.0, Qa)
    dev = x if x_ref is None or not hamiltonian else x - ca.DM(np.asarray(x_ref, dtype=float))
    ode = ca.vertcat(ca.mtimes(A, x) + ca.mtimes(B, u), -ca.mtimes(Qa, dev) - ca.mtimes(A.T, lam))
    quad = 0.5 * (ca.mtimes([u.T, R, u]) + ca.mtimes([dev.T, Qa, dev]))
    return ca.integrator("arc", "cvodes", {"x": z, "ode": ode, "quad": quad}, 0.0, list(grid),
                         {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 200000, "disable_internal_warnings": True,
                          "show_eval_warnings": False})


def simulate(problem: TimeCostlyProblem, sol: EP2Solution, *, points_outer: int = 301,
             points_inner: int = 101) -> Trajectory:
    """Simulate the optimal controls (4.35) then (4.13) with CasADi integrators.

    Outer stage: on each interval of a uniform grid the feedback law (4.35) is applied from the
    *current integrated state*: the costate is re-initialised as ``lambda = 2 (Xi1 x + Xi2 r*(t0))``
    with the cost-to-go matrices of the remaining horizon (with a reference state ``x_ref``: the gradient
    ``2 Xi1 (x - x_s) + 2 Xi2 (r - x_s) + mu`` of :func:`~twostage.linear.affine.cost_to_go_gradient`,
    the arc integrating ``|x - x_ref|_Q^2``), and the Hamiltonian system is integrated
    over the interval. This is the closed loop of (4.35) (exact along the optimal arc) and, unlike
    one forward integration of the Hamiltonian system, stays accurate on long or stiff horizons.
    Inner stage: the open-loop control (4.13) through its costate ``lambda' = -A^T lambda``.

    Parameters
    ----------
    problem : TimeCostlyProblem
    sol : EP2Solution, (EP2) at the terminal time to simulate.
    points_outer, points_inner : grid sizes of the two stages.

    Returns
    -------
    Trajectory
        States and controls on the grid, the integrated costs and the errors at ``t0`` and ``tf``.

    Raises
    ------
    RuntimeError
        The CasADi integrator failed (the caller turns it into a SolverError).
    """
    A, B, Q, R = problem.system.A, problem.system.B, problem.Q, problem.R
    n, t0 = problem.system.n, problem.t0
    t_o = np.linspace(0.0, t0, points_outer)
    dt = t_o[1] - t_o[0]
    x_ref = problem.x_ref
    steady = None if x_ref is None else steady_state(A, B, Q, R, x_ref)
    F = _arc_integrator(A, B, Q, R, [0.0, dt], hamiltonian=True, x_ref=x_ref)
    costs = outer_cost_matrices_grid(A, B, Q, R, t0, t_o[:-1])
    RiBt = np.linalg.solve(R, B.T)
    x_o = np.empty((points_outer, n))
    u_o = np.empty((points_outer, problem.system.m))
    x_o[0] = problem.x0
    c_o = 0.0
    for k, oc in enumerate(costs):
        if steady is None:
            lam = 2.0 * (oc.Xi1 @ x_o[k] + oc.Xi2 @ sol.r0)  # costate = gradient of the cost-to-go
        else:
            lam = cost_to_go_gradient(oc, steady, x_o[k], sol.r0)
        u_o[k] = -RiBt @ lam  # (4.35): u = -H x - L r with H = 2 R^-1 B^T Xi1, L = 2 R^-1 B^T Xi2
        out = F(x0=np.concatenate([x_o[k], lam]))
        x_o[k + 1] = np.array(out["xf"])[:n, -1]
        c_o += float(np.array(out["qf"]).ravel()[-1])
    tau = sol.tf - t0
    L = gramian_factor(A, B, R, tau)  # Delta = L L^T, accurate for ill-conditioned gramians
    nu = sla.cho_solve((L, True), transition_matrix(A, tau) @ sol.r0 - sol.rf)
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


#: Largest ``|lambda| h`` of a step of :func:`propagate` (the exponentials of a step stay well scaled).
_STEP_RATE = 0.5
#: Most steps :func:`propagate` takes per stage.
_MAX_STEPS = 400000


def _exact_arc(Acl, G, W, xi_end, x_start, tau, points):
    """The arc ``x' = Acl x + G xi``, ``xi(s) = expm(Acl^T (tau - s)) xi_end``, on a uniform grid, exactly.

    ``xi`` runs backwards from ``xi_end`` (stable where ``Acl`` is), ``x`` forwards by the exponential of
    ``[[Acl, G], [0, -Acl^T]]`` over one step, and the cost ``int z^T W z`` (``z = (x, xi)``) by Van Loan's
    integral of the same exponential.  Returns ``(s, x, xi, cost)`` with at most ``points`` output times."""
    n = Acl.shape[0]
    rho = float(np.max(np.abs(np.linalg.eigvals(Acl)))) if n else 0.0
    N = int(min(max(points - 1, math.ceil(tau * rho / _STEP_RATE)), _MAX_STEPS))
    h = tau / N
    Mz = np.block([[Acl, G], [np.zeros((n, n)), -Acl.T]])
    E = sla.expm(Mz * h)
    E11, E12 = E[:n, :n], E[:n, n:]
    V = sla.expm(np.block([[-Mz.T, W], [np.zeros((2 * n, 2 * n)), Mz]]) * h)
    Wh = V[2 * n:, 2 * n:].T @ V[:2 * n, 2 * n:]
    Wh = 0.5 * (Wh + Wh.T)
    Eb = sla.expm(Acl.T * h)
    xi = np.empty((N + 1, n))
    xi[N] = xi_end
    for k in range(N - 1, -1, -1):
        xi[k] = Eb @ xi[k + 1]
    x = np.empty((N + 1, n))
    x[0] = x_start
    cost = 0.0
    for k in range(N):
        z = np.concatenate([x[k], xi[k]])
        cost += float(z @ Wh @ z)
        x[k + 1] = E11 @ x[k] + E12 @ xi[k]
    keep = np.unique(np.linspace(0, N, min(points, N + 1)).round().astype(int))
    return np.arange(N + 1)[keep] * h, x[keep], xi[keep], cost, x[N]


def _exact_arc_reference(problem, sol, X, K, Acl, G, RiBt, points):
    """The outer arc of :func:`propagate` with a reference state: in ``e = x - x_s``, ``v = u - u_s`` (the steady
    state of :func:`~twostage.linear.affine.steady_state`) the arc is the homogeneous one, its costate
    end ``grad V0 = grad_outer + mu`` plus ``X (r0 - x_s)``.  The state is augmented by a constant 1, so that the
    exact integral of :func:`_exact_arc` gives the cost ``1/2 int |u|_R^2 + |x - x_ref|_Q^2`` of the control
    actually applied, ``u = u_s - K e + R^-1 B^T xi`` (not the boundary-term identity of the solver)."""
    A, B, Q, R = problem.system.A, problem.system.B, problem.Q, problem.R
    n, m = B.shape
    st = steady_state(A, B, Q, R, problem.x_ref)
    Z1 = np.zeros((n, 1))
    Acl_a = np.block([[Acl, Z1], [Z1.T, np.zeros((1, 1))]])
    G_a = np.block([[G, Z1], [Z1.T, np.zeros((1, 1))]])
    U = np.hstack([-K, st.u[:, None], RiBt, np.zeros((m, 1))])                     # u = U z
    Xd = np.hstack([np.eye(n), (st.x - problem.x_ref)[:, None], np.zeros((n, n + 1))])   # x - x_ref = Xd z
    W = 0.5 * (U.T @ R @ U + Xd.T @ Q @ Xd)
    xi_end = np.append(sol.grad_outer + st.mu + X @ (sol.r0 - st.x), 0.0)
    s_o, z_o, xi_o, c_o, zs = _exact_arc(Acl_a, G_a, W, xi_end, np.append(problem.x0 - st.x, 1.0),
                                         problem.t0, points)
    x_o = z_o[:, :n] + st.x
    u_o = st.u[None, :] - (K @ z_o[:, :n].T).T + (RiBt @ xi_o[:, :n].T).T
    return s_o, x_o, u_o, c_o, zs[:n] + st.x


def propagate(problem: TimeCostlyProblem, sol: EP2Solution, *, points_outer: int = 301,
              points_inner: int = 101) -> Trajectory:
    """The optimal controls of ``sol`` propagated exactly by matrix exponentials (``Trajectory.method`` ``"expm"``):
    sound for stiff weights and ill-conditioned gramians, where the CVODES route of :func:`simulate` needs
    fixed-endpoint cost-to-go matrices that are beyond double precision.

    Outer stage: with the stabilising ARE solution ``X`` (``Acl = A - G X``), the optimal control from ``x0`` to
    ``r0`` is ``u = -R^-1 B^T X x + R^-1 B^T xi``, ``xi(s) = expm(Acl^T (t0 - s)) w`` with ``w = g + X r0``, ``g`` the
    gradient of the outer cost at ``r0`` (:attr:`EP2Solution.grad_outer`; no gramian is inverted).  Inner stage:
    ``u = -R^-1 B^T expm(A^T (tf - s)) nu`` (:attr:`EP2Solution.nu`).  The states are propagated and the costs
    ``1/2 int |u|_R^2 + |x|_Q^2`` integrated exactly on a grid fine enough for the fastest mode
    (``|lambda| h <= 1/2``); the errors at ``t0`` and ``tf`` are relative to the state scale.

    Raises
    ------
    RuntimeError
        No stabilising ARE solution while ``Q != 0``, or ``sol`` carries no costates.
    """
    A, B, Q, R = problem.system.A, problem.system.B, problem.Q, problem.R
    n, t0 = problem.system.n, problem.t0
    if sol.nu is None or sol.grad_outer is None:
        raise RuntimeError("the (EP2) solution carries no costates")
    RiBt = np.linalg.solve(R, B.T)
    G = B @ RiBt
    try:
        with np.errstate(all="ignore"):
            X = sla.solve_continuous_are(A, B, Q, R)
        X = 0.5 * (X + X.T)
        ok = np.all(np.isfinite(X)) and np.max(np.linalg.eigvals(A - G @ X).real) < 0
    except (np.linalg.LinAlgError, ValueError):
        ok = False
    if not ok:
        if np.any(Q):
            raise RuntimeError("the algebraic Riccati equation has no stabilising solution")
        X = np.zeros((n, n))
    K = RiBt @ X
    Acl = A - B @ K
    if problem.x_ref is None:
        Wo = 0.5 * np.block([[Q + K.T @ R @ K, -K.T @ B.T], [-B @ K, G]])
        s_o, x_o, xi_o, c_o, xs = _exact_arc(Acl, G, Wo, sol.grad_outer + X @ sol.r0, problem.x0, t0, points_outer)
        u_o = -(K @ x_o.T).T + (RiBt @ xi_o.T).T
    else:
        s_o, x_o, u_o, c_o, xs = _exact_arc_reference(problem, sol, X, K, Acl, G, RiBt, points_outer)
    tau = sol.tf - t0
    Wi = 0.5 * np.block([[np.zeros((n, n)), np.zeros((n, n))], [np.zeros((n, n)), G]])
    s_i, x_i, xi_i, c_i, xe = _exact_arc(A, G, Wi, -sol.nu, xs, tau, points_inner)
    u_i = (RiBt @ xi_i.T).T
    scale = max(float(np.max(np.abs(problem.x0))), float(np.max(np.abs(sol.r0))), float(np.max(np.abs(sol.rf))))
    scale = scale if scale > 0 else 1.0
    t = np.concatenate([s_o, t0 + s_i[1:]])
    return Trajectory(t, np.vstack([x_o, x_i[1:]]), np.vstack([u_o[:-1], u_i]), c_o, c_i,
                      float(np.max(np.abs(xs - sol.r0))) / scale, float(np.max(np.abs(xe - sol.rf))) / scale,
                      method="expm")
