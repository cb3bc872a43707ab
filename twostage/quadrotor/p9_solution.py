"""Result type of the (P9) solvers (:mod:`twostage.quadrotor.p9`, :mod:`twostage.quadrotor.p9_realtime`)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["P9Solution", "DAQP_INFEASIBLE"]

#: DAQP's ``EXIT_INFEASIBLE`` (daqp/constants.h)
DAQP_INFEASIBLE = -1


@dataclass(frozen=True)
class P9Solution:
    """Result of :meth:`twostage.quadrotor.p9.P9Problem.solve`.

    status : ``"optimal"`` or ``"infeasible"`` (then ``s_N``, ``cost``, ``lam``, ``u`` are ``None``).
    s_N : (n,) optimal terminal state; cost : (P9) objective at ``s_N``;
    lam : (n_f,) multipliers of the facet rows ``A s_N <= b`` (>= 0);
    u : (N - Ns, m) open-loop controls (6.38), row ``j`` is ``u_{Ns+j}``;
    backend : backend that produced it; info : solver details (return codes, iterations).
    """

    status: str
    backend: str
    s_N: np.ndarray | None = None
    cost: float | None = None
    lam: np.ndarray | None = None
    u: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    @property
    def optimal(self) -> bool:
        return self.status == "optimal"
