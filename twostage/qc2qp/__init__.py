"""Nonconvex QCQP with two quadratic constraints (QC2QP, Chapter 3) and problem (P4) of Section 4.3.2.

The problem is (QP0)::

    minimize    q0(z) = z^T Q0 z + 2 b0^T z
    subject to  qi(z) = z^T Qi z + 2 bi^T z + ci <= 0,   i = 1, 2.

* :func:`solve_qc2qp` (:mod:`~twostage.qc2qp.relaxation`) - the SDP relaxation (SP) and its dual (SD),
  the Property I+ test (Definition 3.2) and, when strong duality holds (Theorem 3.2), a global minimiser
  recovered through the cases of the proof (:mod:`~twostage.qc2qp.rank_one`); else IPOPT from several
  starts (:mod:`~twostage.qc2qp.fallback`).  Every point is verified against the exact Lagrange dual
  function (:func:`dual_function`), so a certificate never rests on a solver's claimed value.
* :func:`solve_p4` (:mod:`~twostage.qc2qp.p4`) - (P4) by a certified dual-Newton path or Algorithm 1,
  re-verified by :func:`verify_p4_certificate`.
* :func:`solve_qc2qp_boundary` (:mod:`~twostage.qc2qp.boundary`) - (P4) with linear terms (ellipsoids with
  their own centres and shapes): dual Newton, else the relaxation and the reversed problem by
  :func:`solve_qc2qp`; re-verified by :func:`verify_boundary_certificate`.
* Data, tolerances (:data:`DEFAULT_TOLERANCES`, :data:`P4_CHECK_TOLERANCES`) and the numerical
  conventions: :mod:`~twostage.qc2qp.problem`.

No I/O, no plotting.
"""
from twostage.qc2qp.boundary import solve_qc2qp_boundary, verify_boundary_certificate
from twostage.qc2qp.p4 import P4_CHECK_TOLERANCES, P4Result, solve_p4, verify_p4_certificate
from twostage.qc2qp.problem import DEFAULT_TOLERANCES, QC2QPData, dual_function, homogenize
from twostage.qc2qp.rank_one import rank_one_decomposition, recover_rank_one
from twostage.qc2qp.relaxation import QC2QPResult, solve_qc2qp

__all__ = [
    "solve_qc2qp", "QC2QPResult", "solve_p4", "P4Result", "verify_p4_certificate", "dual_function",
    "QC2QPData", "homogenize", "rank_one_decomposition", "recover_rank_one", "DEFAULT_TOLERANCES",
    "P4_CHECK_TOLERANCES", "solve_qc2qp_boundary", "verify_boundary_certificate",
]
