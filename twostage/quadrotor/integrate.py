"""Fixed-step integration of the quadrotor models: classical RK4 as CasADi Functions, fast sequences.

* :func:`rk4_step` - ``(x, u, h) -> x_next`` for any CasADi ODE ``f(x, u)`` (input held over the step).
* :func:`rk4_substeps` - the same over ``n`` equal sub-steps of one interval.
* :func:`simulate` - a whole input sequence in **one** call of a CasADi ``mapaccum`` (no Python loop over
  steps); returns the state trajectory as a NumPy array.
* :func:`closed_loop_block` - the multi-rate building block: an inner control law evaluated every inner
  step (e.g. the 1 kHz attitude loop) composed with the RK4 step of the plant, repeated ``n_sub``
  times by ``mapaccum``; one call advances a whole outer sample (e.g. 20 ms at 50 Hz).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from twostage import values as v
from twostage.errors import ConfigError

__all__ = ["rk4_step", "rk4_substeps", "simulate", "closed_loop_block"]


def _sym_like(f: ca.Function, i: int) -> ca.MX:
    return ca.MX.sym(f.name_in(i), f.size_in(i))


def rk4_step(f: ca.Function, name: str = "rk4") -> ca.Function:
    """Classical 4th-order Runge-Kutta step of ``x' = f(x, u)``.

    Parameters
    ----------
    f : casadi.Function
        Two inputs ``(x, u)``, one output of the size of ``x``.
    name : str
        Name of the returned Function.

    Returns
    -------
    casadi.Function
        ``(x, u, h) -> x_next``.
    """
    if f.n_in() != 2 or f.n_out() != 1:
        raise ConfigError("f: expected a CasADi Function f(x, u) -> xdot")
    x, u, h = _sym_like(f, 0), _sym_like(f, 1), ca.MX.sym("h")
    k1 = f(x, u)
    k2 = f(x + 0.5 * h * k1, u)
    k3 = f(x + 0.5 * h * k2, u)
    k4 = f(x + h * k3, u)
    xn = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return ca.Function(name, [x, u, h], [xn], ["x", "u", "h"], ["x_next"])


def rk4_substeps(f: ca.Function, n: int, name: str = "rk4n") -> ca.Function:
    """``n`` RK4 steps of size ``T/n`` with ``u`` held (for step-halving studies).

    Parameters
    ----------
    f : casadi.Function
        ``(x, u) -> x'``.
    n : int
    name : str

    Returns
    -------
    casadi.Function
        ``(x, u, T) -> x(T)``.
    """
    if int(n) < 1:
        raise ConfigError(f"n: must be a positive integer, got {n!r}")
    step = rk4_step(f)
    x, u, T = _sym_like(f, 0), _sym_like(f, 1), ca.MX.sym("T")
    F = step.mapaccum("acc", int(n), [0], [0])
    X = F(x, ca.repmat(u, 1, int(n)), ca.repmat(T / int(n), 1, int(n)))
    return ca.Function(name, [x, u, T], [X[:, -1]], ["x", "u", "T"], ["x_T"])


def simulate(f: ca.Function, x0, U, h: float) -> np.ndarray:
    """Integrate ``x' = f(x, u)`` with RK4 (one ``mapaccum`` Function call for the whole sequence).

    Parameters
    ----------
    f : casadi.Function
        ``(x, u) -> x'``.
    x0 : array_like
        (nx,) initial state.
    U : array_like
        (N, nu) inputs, each held for one step.
    h : float
        Step (s).

    Returns
    -------
    ndarray
        ``X`` (N + 1, nx) with ``X[0] = x0``.
    """
    step = rk4_step(f)
    nx, nu = f.size1_in(0), f.size1_in(1)
    x0 = v.vector(x0, "x0", nx)
    U = v.finite_array(U, "U")
    if U.ndim == 1 and nu == 1:
        U = U[:, None]
    if U.ndim != 2 or U.shape[1] != nu:
        raise ConfigError(f"U: expected shape (N, {nu}), got {U.shape}")
    N = U.shape[0]
    if N == 0:
        return x0[None, :].copy()
    h = v.positive_scalar(h, "h")
    F = step.mapaccum("sim", N, [0], [0])
    X = np.array(F(x0, U.T, h * np.ones((1, N))))
    return np.vstack([x0[None, :], X.T])


def closed_loop_block(f: ca.Function, law: ca.Function, n_sub: int, dt: float,
                      name: str = "block") -> ca.Function:
    """Multi-rate block: ``n_sub`` inner steps of ``law`` + RK4 of the plant ``f``, one Function.

    Parameters
    ----------
    f : plant ``f(x, u_plant) -> x'``; ``u_plant = [w (4), d (nd)]`` - rotor speeds followed by any
        exogenous plant input (e.g. the disturbance force), or just ``w``.
    law : inner control law ``law(x_meas, c) -> w`` evaluated at the start of every inner step;
        ``x_meas = x + n`` is the state seen by the onboard sensors.
    n_sub : inner steps per call; dt : inner step (s).

    Returns
    -------
    CasADi Function ``(x0, c, N, d) -> (X, Wr)``: ``c`` the command (held over the block), ``N``
    (nx, n_sub) sensor noise of each inner step, ``d`` (nd,) the exogenous plant input (held);
    ``X`` (nx, n_sub) the states at the *end* of each inner step and ``Wr`` (4, n_sub) the rotor speeds
    applied during each step.
    """
    n_sub = int(n_sub)
    if n_sub < 1:
        raise ConfigError(f"n_sub: must be a positive integer, got {n_sub!r}")
    dt = v.positive_scalar(dt, "dt")
    nx = f.size1_in(0)
    nd = f.size1_in(1) - 4
    if nd < 0 or law.size1_out(0) != 4 or law.size1_in(0) != nx:
        raise ConfigError("f, law: expected f(x, [w; d]) and law(x_meas, c) -> w (4,)")
    step = rk4_step(f)
    x = ca.MX.sym("x", nx)
    c = ca.MX.sym("c", law.size1_in(1))
    noise = ca.MX.sym("n", nx)
    d = ca.MX.sym("d", nd)
    w = law(x + noise, c)
    xn = step(x, ca.vertcat(w, d) if nd else w, dt)
    inner = ca.Function("inner", [x, c, noise, d], [xn, w])
    acc = inner.mapaccum("acc", n_sub, [0], [0])
    X0 = ca.MX.sym("x0", nx)
    C = ca.MX.sym("c", law.size1_in(1))
    Nz = ca.MX.sym("N", nx, n_sub)
    D = ca.MX.sym("d", nd)
    X, Wr = acc(X0, ca.repmat(C, 1, n_sub), Nz, ca.repmat(D, 1, n_sub))
    return ca.Function(name, [X0, C, Nz, D], [X, Wr], ["x0", "c", "noise", "d"], ["X", "W"])
