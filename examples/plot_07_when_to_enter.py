"""
When should the vehicle enter? A free switching time
====================================================

The thesis fixes the switching time ``t0`` at which the vehicle reaches the time-costly area. A user's
first question is usually *when* to enter: entering early costs control effort, entering late costs state
cost in the outer stage (``Q``) and then time inside the area. Give ``t0`` as a range and twostage
minimises over ``(t0, tf)`` together.

Here a vehicle with linear drag (``v' = -0.5 v + u``) starts at ``(8, -3)`` and must reach a small target
inside an off-centre disc where every second costs 40.
"""

# %%
# The problem, with ``t0`` free in [1, 4]
# ---------------------------------------
# ``t0=(1, 4)`` (in YAML: ``t0: {min: 1, max: 4}``) makes the switching time a decision variable.
# Everything else is an ordinary ``time_costly`` problem.
import twostage as ts

problem = ts.TimeCostlyProblem(
    system=([[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -0.5, 0], [0, 0, 0, -0.5]],   # x = [position; velocity]
            [[0, 0], [0, 0], [1, 0], [0, 1]]),
    position=[0, 1],
    Q=[1, 1, 0.2, 0.2], R=1,
    area={"radius": 3, "center": [1, 0.5]}, target={"radius": 0.5, "center": [1.5, 0.5]},
    x0=[8, -3, 0, 2],
    t0=(1, 4),                  # free switching time
    T=2,                        # tf - t0 in (0, 2]
    time_cost=[0, 40],          # phi(t) = 40 t
)

# %%
# Solve
# -----
# ``t0_points`` is the least size of the ``t0`` grid (the outer stage's time scales may ask for more); at
# every grid point the best ``tf`` is found on the inner-stage grid, the best points are refined by Brent,
# and the answer at ``t0*`` is solved in full, with the proof that ``tf`` is global there.
sol = ts.solve_time_costly(problem, t0_points=9)
print(f"enter at t0* = {sol.problem.t0:.4f}, reach the target at tf* = {sol.tf:.4f}, cost {sol.cost_total:.4f}")
print(f"global over tf at t0*: {'proven' if sol.tf_certificate['proven'] else 'not proven'}")
print(f"global over (t0, tf): {'proven' if sol.t0_search['proven'] else 'not proven'} ({sol.t0_search['reason']})")

# %%
# What a fixed switching time would have cost: the scanned grid holds, for each ``t0``, the best cost over
# ``tf`` (the fixed-``t0`` problem's optimum on the inner-stage grid).
grid = sol.t0_search["grid"]
for t0, cost in zip(grid["t0"], grid["cost"]):
    print(f"t0 = {t0:.3f} fixed: cost {cost:9.4f} ({cost / sol.cost_total - 1:+6.1%})")

# %%
# The map
# -------
# ``t0_map.png``: the total cost over ``(t0, tf)`` on the scanned grid with the best ``tf`` per ``t0`` and
# the optimum (left), and the best cost over ``tf`` against ``t0`` (right).
_figures = sol.plot()
cost_map = _figures["t0_map.png"]

# %%
# A reference state
# -----------------
# ``Q`` weighs the state from the origin of the state space. To pull the outer stage towards an approach
# corridor instead, give ``x_ref`` (YAML ``weights.x_ref``): here the point ``(4, 0.5)`` in front of the area,
# flown at the cruise velocity ``(-1, 0)``. A nonzero velocity is no equilibrium of the drag dynamics
# (``A x_ref != 0``), so twostage solves the affine LQ about the cheapest steady state exactly
# (``problem_data.x_ref_form = "affine"``); the switching time is fixed at the ``t0*`` found above.
import numpy as np

corridor = ts.TimeCostlyProblem(
    system=problem.system, position=[0, 1], Q=[1, 1, 0.2, 0.2], R=1,
    area={"radius": 3, "center": [1, 0.5]}, target={"radius": 0.5, "center": [1.5, 0.5]},
    x0=[8, -3, 0, 2], t0=sol.problem.t0, T=2, time_cost=[0, 40],
    x_ref=[4, 0.5, -1, 0],
)
ref_sol = ts.solve_time_costly(corridor)
print(f"x_ref form: {ref_sol.to_dict()['problem_data']['x_ref_form']}")
print(f"switching point without x_ref: {np.round(sol.solution.r0[:2], 3)}, "
      f"with it: {np.round(ref_sol.solution.r0[:2], 3)} (cost {ref_sol.cost_total:.4f}, tf* = {ref_sol.tf:.4f})")
