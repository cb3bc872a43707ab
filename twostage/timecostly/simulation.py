"""Simulation of the optimal controls of the time-costly problem with CasADi (CVODES) integrators: the
feedback law (4.35) over the outer stage, the open-loop control (4.13) over the inner stage.  The
simulated trajectory is the independent check of the closed-form solution (``checks`` of the result).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

import scipy.linalg as sla

from twostage.linear.lq import gramian_factor, outer_cost_matrices_grid, transition_matrix
from twostage.timecostly.problem import TimeCostlyProblem
from twostage.timecostly.result import EP2Solution, Trajectory

__all__ = ["simulate"]


def _arc_integrator(A, B, Q, R, grid, *, hamiltonian: bool):
    """CasADi (CVODES) integrator of an optimal arc ``(x, lambda)`` with output on ``grid``.

    Outer arc (hamiltonian=True): ``x' = A x + B u``, ``lambda' = -Q x - A^T lambda``; inner arc:
    ``lambda' = -A^T lambda`` (Q = 0 there). ``u = -R^-1 B^T lambda`` in both. The quadrature is the
    stage cost ``1/2 (|u|_R^2 + |x|_Q^2)``.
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
    ode = ca.vertcat(ca.mtimes(A, x) + ca.mtimes(B, u), -ca.mtimes(Qa, x) - ca.mtimes(A.T, lam))
    quad = 0.5 * (ca.mtimes([u.T, R, u]) + ca.mtimes([x.T, Qa, x]))
    return ca.integrator("arc", "cvodes", {"x": z, "ode": ode, "quad": quad}, 0.0, list(grid),
                         {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 200000, "disable_internal_warnings": True,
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
