"""Polytopes, zonotopes and the propagated perturbation sets of Chapter 5 (Sections 5.3-5.4).

Modules: :mod:`~twostage.sets.ellipsoid` (:class:`Ellipsoid`, the areas and targets with an exact
containment test), :mod:`~twostage.sets.polytope`, :mod:`~twostage.sets.sums` (zonotopes and implicit Minkowski
sums), :mod:`~twostage.sets.propagation` (the sets of Chapter 5), :mod:`~twostage.sets.geometry`
(2-D hulls, polygon sums, the distance LP).  No I/O, no plotting.

Perturbed dynamics (5.6): ``x_{k+1} = A^D x_k + B^D u_k + w_k`` with ``w_k`` in a convex polytope
``W`` (5.7) that contains the origin.

Set classes
-----------
* :class:`Polytope` - immutable convex polytope with both representations, V (irredundant vertices)
  and H (``G x <= g``, unit-norm rows).  Lower-dimensional sets are supported (the H-rep then
  contains pairs of opposite rows describing the affine hull); 2-D polygons have their vertices in
  counter-clockwise order.  Low dimension only (pairwise vertex sums and Qhull).
* :class:`Zonotope` - ``{c + G xi : |xi|_inf <= 1}``; closed-form support function, exact 2-D
  projections in ``O(k log k)``.
* :class:`MinkowskiSumOfMaps` - ``offset + M_0 W (+) M_1 W (+) ... (+) M_{K-1} W`` for any polytope
  ``W``, kept *implicit*: support function ``sum_k h_W(M_k^T d)``, exact 2-D projections by
  merging polygon edge sequences, and the **lifted** membership form
  (:class:`LiftedMembership`): ``x`` belongs iff there are ``w_k in W`` with
  ``x = offset + sum_k M_k w_k``.  This is how the propagated sets are handed to the optimiser: the
  facet count of the 4-D sums grows like ``K^3`` (hundreds of thousands for ``K = 30``) and is
  never enumerated.

Propagated sets (Chapter 5): :class:`PropagatedSets` precomputes ``W^o`` (5.30) and ``W^i`` (5.15) for
every horizon, with the PSSS/PSTS constraint data (:class:`PSSSConstraints`, :class:`PSTSConstraints`);
what the thesis says and what is implemented is explained in :mod:`twostage.sets.propagation`.
"""
from twostage.sets.ellipsoid import Ellipsoid
from twostage.sets.geometry import polygon_minkowski_sum
from twostage.sets.polytope import Polytope
from twostage.sets.propagation import (
    PropagatedSets,
    PropagationTable,
    PSSSConstraints,
    PSTSConstraints,
    closed_loop_steps_to_go,
    inner_transition_maps,
    outer_transition_maps,
    propagated_inner_set,
    propagated_outer_set,
    psss,
    psts,
)
from twostage.sets.sums import LiftedMembership, MinkowskiSumOfMaps, Zonotope, image_shadow

__all__ = [
    "Ellipsoid",
    "Polytope",
    "Zonotope",
    "image_shadow",
    "MinkowskiSumOfMaps",
    "LiftedMembership",
    "PropagationTable",
    "PropagatedSets",
    "PSSSConstraints",
    "PSTSConstraints",
    "closed_loop_steps_to_go",
    "outer_transition_maps",
    "inner_transition_maps",
    "propagated_outer_set",
    "propagated_inner_set",
    "psss",
    "psts",
    "polygon_minkowski_sum",
]
