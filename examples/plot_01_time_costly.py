"""
Your own time-costly problem (Chapter 4)
========================================

A vehicle with double-integrator dynamics starts outside an *elliptic* time-costly area and must
reach a small target inside it. Every second spent inside the area costs
``phi(tf - t0)``; before the switching time ``t0`` the vehicle flies the outer stage (a quadratic
cost), after it the inner stage (minimum effort) to the target, and the terminal time ``tf`` is free.
This is problem (P) of thesis Section 4.2, solved as in Section 4.3: for each ``tf`` the sub-problem
(EP2) is a QC2QP solved with a global-optimality certificate (Algorithm 1), and ``tf`` is chosen by
the bisection of Section 4.3.3 plus a global scan.

Chapter 4 is nondimensional: the numbers are in whatever units your model uses (here: any length
unit and seconds; the weights only need to be consistent).
"""

# %%
# The problem
# -----------
# ``TimeCostlyProblem`` takes the same shortcuts as the YAML configuration: ``Q=1`` is the identity,
# a flat list is a diagonal, ``time_cost=[c0, c1, c2]`` the polynomial ``c0 + c1 t + c2 t^2``.
# Here the areas are ellipses ``|x_p|^2_{D_p} <= d^2`` with a tilted ``D_p``.
import numpy as np

import twostage as ts

problem = ts.TimeCostlyProblem(
    system=ts.double_integrator(2),          # x = [position (2); velocity (2)], u = acceleration
    Q=1, R=1,                                # outer-stage weights (4.10)
    D_p=[[1.0, 0.3], [0.3, 2.0]], d1=3.0, d2=0.8,   # the time-costly area and the target (4.4)-(4.7)
    x0=[6.0, 4.0, -1.0, 0.0],                # start: outside the area
    t0=2.0,                                  # switching time: the vehicle enters the area at t0
    T=3.0,                                   # tf is searched in (t0, t0 + T]
    time_cost=[0, 30, 10],                   # phi(t) = 30 t + 10 t^2 for the time inside
)

# %%
# Solve it
# --------
# ``scan_points`` is lowered from the default 200 to keep the example fast; every scan point is one
# certified (EP2) solve.
sol = ts.solve_time_costly(problem, scan_points=60)
print(sol)

# %%
# Reading the result
# ------------------
# The summary is what ``twostage solve`` prints for the same problem. The fields are documented in
# :class:`twostage.TimeCostlyResult` and :class:`twostage.timecostly.result.EP2Solution`.
print(sol.summary())

# %%
# The numbers are attributes. ``certificate()`` tells whether the (EP2) solve at the reported ``tf``
# is certified globally optimal (strong duality, re-verified from the returned point and multipliers).
cert = sol.certificate()
print(f"tf = {sol.tf:.4f}, total cost = {sol.cost_total:.4f}")
print(f"switching state r*(t0) = {np.round(sol.solution.r0, 4)}")
print(f"terminal state  r*(tf) = {np.round(sol.solution.rf, 4)}")
print(f"certified: {cert['strong_duality']} (branch {cert['branch']}, gap {cert['gap']:.1e})")

# %%
# An independent check: the terminal position lies on the target's boundary
# (the minimum-effort inner stage stops as soon as it reaches the target, Remark 4.1) and the
# simulated trajectory ends there.
xf = sol.trajectory.x[-1]
D_p = np.array([[1.0, 0.3], [0.3, 2.0]])
print(f"|x_p(tf)|_D_p = {np.sqrt(xf[:2] @ D_p @ xf[:2]):.6f} (d2 = 0.8)")

# %%
# Figures
# -------
# ``plot()`` returns ``{file name: Figure}`` and writes nothing; ``save(out_dir)`` writes
# ``result.json`` and the PNG files. The trajectory (outer stage to the area's boundary, inner stage
# into the target), the objective over ``tf`` with the bisection's answer, and the states and
# controls over time:
_figures = sol.plot()
trajectory = _figures["fig4_5_trajectory.png"]

# %%
objective = _figures["fig4_4_objective.png"]

# %%
series = _figures["time_series.png"]
