r"""
The QC2QP certificate: no gap and a gap (Chapter 3)
===================================================

Every inner sub-problem of the thesis - (EP2) in Chapter 4, (EP5) in Chapters 5 and 6 - is a
*QC2QP*: a possibly nonconvex quadratic objective under two quadratic constraints,

.. math::

    \min_z\; q_0(z) = z^T Q_0 z + 2 b_0^T z \quad\text{s.t.}\quad
    q_i(z) = z^T Q_i z + 2 b_i^T z + c_i \le 0,\ i = 1, 2 \qquad \text{(QP0)}

Its semidefinite relaxation (SP) and Lagrange dual (SD) are convex, and give a lower bound. The
question is when that bound is *tight* (strong duality), because then the SDP solution yields the
global minimum of the nonconvex problem together with a certificate.

**Theorem 3.2** answers it: with Slater's condition for (QP) and (SD), there is a duality gap
(``val(SP) < val(QP)``) *if and only if* the optimal pair ``(X^, Z^, y^)`` has **Property I+**
(Definition 3.2):

1. both multipliers are nonzero, ``y1 y2 != 0``;
2. ``rank Z^ = n - 1``;
3. ``rank X^ = 2`` with a decomposition ``X^ = x1 x1^T + x2 x2^T`` on which ``M(q1)`` vanishes
   (3.6) and ``M(q2)`` has opposite signs (3.7) - Property I of Ai and Zhang;
4. and the new condition ``M(q1) . x1 x2^T != 0``.

Why it works: when Property I+ fails, the proof of Theorem 3.2 constructs (in one of five cases) a
rank-one matrix ``x x^T`` that is also optimal for (SP), so ``x`` solves (QP0) and the dual value
certifies it. When it holds, no rank-one solution exists and the relaxation is strictly below.
:func:`twostage.solve_qc2qp` runs exactly this test; with a gap it falls back to a multi-start
IPOPT and reports the point as *not certified*.

Below: one instance of each kind, each checked against a brute-force grid search (independent of
the solver).
"""

# %%
import matplotlib.pyplot as plt
import numpy as np

import twostage as ts


def brute_force(Q0, b0, Q1, b1, c1, Q2, b2, c2, n=801, box=1.5):
    """The smallest q0 over a fine grid of the feasible set (independent of the solver)."""
    g = np.linspace(-box, box, n)
    Z = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)

    def q(Q, b, c):
        return np.einsum("ij,jk,ik->i", Z, Q, Z) + 2 * Z @ b + c

    feasible = (q(Q1, b1, c1) <= 0) & (q(Q2, b2, c2) <= 0)
    values = q(Q0, b0, 0.0)[feasible]
    return values.min(), Z[feasible][values.argmin()]


def show(title, data, res, ax):
    """Contours of q0 on the feasible set, the solver's point and the grid minimum."""
    Q0, b0, Q1, b1, c1, Q2, b2, c2 = data
    g = np.linspace(-1.3, 1.3, 300)
    X, Y = np.meshgrid(g, g)
    P = np.stack([X, Y], axis=-1)

    def q(Q, b, c):
        return np.einsum("...i,ij,...j->...", P, Q, P) + 2 * P @ b + c

    feasible = (q(Q1, b1, c1) <= 0) & (q(Q2, b2, c2) <= 0)
    cs = ax.contourf(X, Y, np.where(feasible, q(Q0, b0, 0.0), np.nan), levels=20, cmap="viridis")
    ax.contour(X, Y, q(Q1, b1, c1), levels=[0], colors="k", linewidths=1)
    ax.contour(X, Y, q(Q2, b2, c2), levels=[0], colors="k", linestyles="--", linewidths=1)
    ax.plot(*res.x, "r*", ms=14, label=f"solve_qc2qp: q0 = {res.value:.4f}")
    ax.set_title(title)
    ax.set_aspect("equal")
    ax.set_xlabel("z1")
    ax.set_ylabel("z2")
    ax.legend(loc="lower left", fontsize=8)
    ax.figure.colorbar(cs, ax=ax, shrink=0.8, label="objective q0 on the feasible set")


# %%
# No duality gap
# --------------
# ``min -|z|^2 + 0.8 z2`` over the unit disk (``q1``) cut by the half-plane ``z1 >= 1/2`` (``q2``,
# a linear "quadratic" constraint). Nonconvex objective, but both multipliers are positive and
# ``rank X^ = 1``: Property I+ fails, so strong duality holds and the SDP solution is the answer.
z2, Z2 = np.zeros(2), np.zeros((2, 2))
no_gap = (-np.eye(2), np.array([0.0, 0.4]),        # Q0, b0
          np.eye(2), z2, -1.0,                      # Q1, b1, c1:  |z|^2 - 1 <= 0
          Z2, np.array([-1.0, 0.0]), 1.0)           # Q2, b2, c2:  1 - 2 z1 <= 0
res = ts.solve_qc2qp(*no_gap)
best, where = brute_force(*no_gap)
print(f"x = {np.round(res.x, 6)}, value {res.value:.8f}; dual bound val(SD) = {res.dual_value:.8f}")
print(f"strong duality (certified): {res.strong_duality}; Property I+: {res.property_i_plus}; "
      f"rank X^ = {res.ranks[0]}, rank Z^ = {res.ranks[1]}; recovery: {res.method}, case {res.case}")
print(f"brute force on a grid: {best:.6f} at {np.round(where, 3)}")

# %%
# A duality gap
# -------------
# ``min -2 z1^2 + 2 z2^2 + 2 z1`` over the lens ``|z| <= 1``, ``|z - e1| <= 1``. On the lens
# ``z1`` is in ``[0, 1]``, so the objective is ``2 z1 (1 - z1) + 2 z2^2 >= 0``: the minimum 0 is at
# ``(0, 0)`` and ``(1, 0)``. The dual bound is -1: a gap of 1. The optimal pair has Property I+
# (rank X^ = 2, rank Z^ = n - 1, both multipliers 1, the cross term nonzero), so Theorem 3.2 says
# the relaxation cannot be tight - and the solver says so instead of returning a wrong certificate.
gap = (np.diag([-2.0, 2.0]), np.array([1.0, 0.0]),
       np.eye(2), z2, -1.0,                         # |z|^2 - 1 <= 0
       np.eye(2), np.array([-1.0, 0.0]), 0.0)       # |z|^2 - 2 z1 <= 0, i.e. |z - e1| <= 1
res_gap = ts.solve_qc2qp(*gap)
best_gap, where_gap = brute_force(*gap)
d = res_gap.property_details
print(f"x = {np.round(res_gap.x, 6)}, value {res_gap.value:.6f}; val(SP) = {res_gap.sdp_value:.6f}, "
      f"val(SD) = {res_gap.dual_value:.6f}, gap {res_gap.gap:.4f}")
print(f"Property I+: {res_gap.property_i_plus} (y1 y2 != 0: {d['y1y2_nonzero']}, rank Z^ = n-1: "
      f"{d['rank_Z_is_n_minus_1']}, opposite signs (3.7): {d['opposite_signs']}, "
      f"M(q1).x1x2^T != 0: {d['cross_term_nonzero']})")
print(f"answered by: {res_gap.method} (strong duality: {res_gap.strong_duality} - not certified)")
print(f"brute force on a grid: {best_gap:.6f} at {np.round(where_gap, 3)}")

# %%
# Both instances
# --------------
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.8), layout="constrained")
show("no gap: certified (Property I+ fails)", no_gap, res, ax1)
show("gap of 1: Property I+ holds, not certified", gap, res_gap, ax2)
