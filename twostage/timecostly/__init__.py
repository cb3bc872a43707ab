"""Chapter 4: two-stage optimal control toward a target inside a time-costly area.

* :mod:`~twostage.timecostly.problem` - problem (P): :class:`TimeCostlyProblem`, :class:`TimeCost`;
* :mod:`~twostage.timecostly.solver` - (EP2)/(P4) at a fixed terminal time (:class:`TimeCostlySolver`),
  the bisection of Section 4.3.3, :func:`solve_time_costly`;
* :mod:`~twostage.timecostly.tf_bound` - the branch and bound that proves ``tf`` global (:func:`certify_tf`);
* :mod:`~twostage.timecostly.simulation` - the optimal controls (4.35), (4.13) simulated with CasADi;
* :mod:`~twostage.timecostly.result` - :class:`TimeCostlyResult` (a :class:`twostage.results.Result`) and
  the records it holds.

>>> from twostage.timecostly import TimeCostlyProblem, solve_time_costly
>>> from twostage.linear import double_integrator
>>> problem = TimeCostlyProblem(system=double_integrator(2), Q=1, R=1, D_p=1, d1=4.0, d2=1.0,
...                             x0=[8.0, -3.0, 0.0, 2.0], t0=3.0, T=2.0, time_cost=[0, 200])
>>> result = solve_time_costly(problem)          # doctest: +SKIP
>>> print(result.summary())                      # doctest: +SKIP

Any linear vehicle: name the position states and give the areas their own shapes and centres (the
target must lie inside the area; the outer-stage cost |x|_Q^2 still pulls toward the state's origin):

>>> problem = TimeCostlyProblem(system=(A, B), position=[0, 1], Q=1, R=1,                # doctest: +SKIP
...                             area={"shape": [[1, 0.2], [0.2, 0.8]], "radius": 4, "center": [0.5, 0.2]},
...                             target={"shape": [[2, 0.3], [0.3, 1]], "radius": 1, "center": [0.9, -0.4]},
...                             x0=[8, -3, 0, 2, 0, 0], t0=3.0, T=2.0, time_cost=[0, 200])
"""
from twostage.timecostly.problem import TimeCost, TimeCostlyProblem
from twostage.timecostly.result import BisectionStep, EP2Solution, TimeCostlyResult, Trajectory, summarize_time_costly
from twostage.timecostly.simulation import simulate
from twostage.timecostly.solver import TimeCostlySolver, bisection_search, global_scan, solve_time_costly

__all__ = [
    "TimeCost", "TimeCostlyProblem", "TimeCostlySolver", "solve_time_costly", "TimeCostlyResult",
    "EP2Solution", "BisectionStep", "Trajectory", "bisection_search", "global_scan", "simulate",
    "summarize_time_costly",
]
