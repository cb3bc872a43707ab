"""Linear systems and fixed-endpoint linear-quadratic control (the mathematics of Chapters 4-5).

* :mod:`~twostage.linear.lti` - :class:`LTISystem` ``x' = A x + B u`` (4.1), reachability, ZOH (5.2),
  the position selector ``y = C x``;
* :mod:`~twostage.linear.lq` - continuous-time closed forms: gramian of (EP1), outer-stage cost (4.31),
  gains (4.34), inner control (4.13);
* :mod:`~twostage.linear.riccati` - the Riccati route (4.33)-(4.34) (CasADi integrator);
* :mod:`~twostage.linear.discrete` - discrete-time recursions (5.4) with the lookup (5.28);
* :mod:`~twostage.linear.outer_cost` - :class:`OuterCost`, the quadratic cost-to-go they share.
* :mod:`~twostage.linear.affine` - a reference state ``x_ref``: the steady state and the affine outer value
  ``V0(x - x_s, r - x_s) - mu^T (r - x) + t c_s`` (continuous and discrete time).

No I/O, no plotting.
"""
from twostage.linear.discrete import DiscreteLQ
from twostage.linear.lq import (
    MAX_E12_CONDITION,
    gramian_factor,
    hamiltonian_matrix,
    inner_control,
    inner_cost,
    outer_cost_matrices,
    outer_cost_matrices_are,
    outer_cost_matrices_closed_form,
    outer_cost_matrices_grid,
    outer_costate0,
    outer_feedback_gains,
    reachability_gramian,
    transition_matrix,
)
from twostage.linear.lti import (
    LTISystem,
    controllability_matrix,
    discretize_zoh,
    double_integrator,
    REACHABILITY_MARGIN,
    is_reachable,
    position_indices,
    reachability_margin,
    position_selector,
)
from twostage.linear.outer_cost import OuterCost
from twostage.linear.riccati import (
    RiccatiSolution,
    riccati_feedback_gains,
    riccati_outer_cost_matrices,
    riccati_solution,
)

__all__ = [
    "LTISystem", "double_integrator", "controllability_matrix", "is_reachable", "reachability_margin",
    "REACHABILITY_MARGIN", "discretize_zoh",
    "position_selector", "position_indices",
    "OuterCost", "MAX_E12_CONDITION", "transition_matrix", "reachability_gramian", "gramian_factor", "hamiltonian_matrix",
    "outer_cost_matrices", "outer_cost_matrices_closed_form", "outer_cost_matrices_are", "outer_cost_matrices_grid", "outer_costate0",
    "outer_feedback_gains", "inner_cost", "inner_control",
    "RiccatiSolution", "riccati_solution", "riccati_outer_cost_matrices", "riccati_feedback_gains",
    "DiscreteLQ",
]
