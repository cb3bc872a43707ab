"""The normal frame of a QC2QP: every (QP0) is solved and verified in coordinates where its size is one.

A change of variable ``z = centre + L w`` and positive scalings of the functions do not change (QP0), but they
decide whether floating-point tolerances mean anything.  :func:`normal_frame` picks

* an ellipsoid that contains the feasible set: ``q1 <= 0`` if it is one, else ``q2 <= 0``, else a convex
  combination ``t q1 + (1 - t) q2 <= 0`` (implied by the constraints) whose matrix is positive definite;
* ``centre`` its centre and ``L`` the symmetric square root that maps it onto the unit ball, so the feasible set
  lies in ``||w|| <= 1`` (``bounded``);
* each constraint divided by the Frobenius norm of its homogenised matrix (3.1), and the objective, with its
  value at the centre ``offset`` taken out, divided by ``scale`` (the same norm).

When no such ellipsoid exists the frame is the identity with the scalings only (``bounded`` False).  The
translated data are evaluated in extended precision (``numpy.longdouble``), so a far centre costs no more than
the data's own rounding.  Values map back as ``offset + scale * value``, points as ``centre + L w`` and the
multipliers as ``y_i * scale / con_scales[i]``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["NormalFrame", "normal_frame"]


@dataclass(frozen=True)
class NormalFrame:
    """The frame of :func:`normal_frame` and the (QP0) data ``Q, b, c`` in it (lists of three)."""

    centre: np.ndarray
    L: np.ndarray
    offset: float
    scale: float
    con_scales: tuple[float, float]
    bounded: bool
    source: str
    Q: list
    b: list
    c: list

    def to_original(self, w: np.ndarray) -> np.ndarray:
        """``z = centre + L w``."""
        return self.centre + self.L @ np.asarray(w, dtype=float)

    def to_normal(self, z: np.ndarray) -> np.ndarray:
        """The inverse map ``w = L^-1 (z - centre)``."""
        return np.linalg.solve(self.L, np.asarray(z, dtype=float) - self.centre)

    def value(self, v: float) -> float:
        """An objective value of the normal frame in the original units."""
        return float(self.offset + self.scale * v)

    def multipliers(self, y) -> tuple[float, float]:
        """Multipliers of the normal frame in the original units."""
        return (float(y[0]) * self.scale / self.con_scales[0], float(y[1]) * self.scale / self.con_scales[1])

    def to_dict(self) -> dict:
        """A JSON-able summary (no matrices)."""
        return {"source": self.source, "bounded": self.bounded, "centre_norm": float(np.linalg.norm(self.centre)),
                "objective_scale": self.scale, "objective_offset": self.offset,
                "constraint_scales": list(self.con_scales)}


def _hnorm(Q, b, c) -> float:
    return float(np.sqrt(np.sum(np.square(Q)) + 2.0 * np.sum(np.square(b)) + c * c))


def _ellipsoid(Q: np.ndarray, b: np.ndarray, c: float):
    """``(centre, L)`` of ``{z^T Q z + 2 b^T z + c <= 0}`` mapped to the unit ball, or None (not an ellipsoid
    with an interior)."""
    w, U = np.linalg.eigh(0.5 * (Q + Q.T))
    if not (np.all(np.isfinite(w)) and w[0] > 1e-12 * max(abs(w[-1]), 1e-300)):
        return None
    centre = -(U @ ((U.T @ b) / w))
    r2 = -float(centre @ Q @ centre + 2 * b @ centre + c)
    if not (np.isfinite(r2) and r2 > 0):
        return None
    return centre, (U * np.sqrt(r2 / w)) @ U.T


def normal_frame(Q, b, c) -> NormalFrame:
    """The normal frame of (QP0) with data ``Q, b, c`` (lists of three; ``c[0]`` the objective's constant).

    Parameters
    ----------
    Q, b, c : ``Q[i]`` (n, n) symmetric, ``b[i]`` (n,), ``c[i]`` floats, for ``q0, q1, q2``.

    Returns
    -------
    NormalFrame
    """
    Q = [np.asarray(M, dtype=float) for M in Q]
    b = [np.asarray(v, dtype=float).reshape(-1) for v in b]
    c = [float(v) for v in c]
    n = b[0].size
    sig = [_hnorm(Q[i], b[i], c[i]) or 1.0 for i in (1, 2)]
    found, source = None, "identity"
    for t in (1.0, 0.0, 0.5, 0.25, 0.75, 0.1, 0.9):
        Qt = t * Q[1] / sig[0] + (1 - t) * Q[2] / sig[1]
        bt = t * b[1] / sig[0] + (1 - t) * b[2] / sig[1]
        ct = t * c[1] / sig[0] + (1 - t) * c[2] / sig[1]
        found = _ellipsoid(Qt, bt, ct)
        if found is not None:
            source = {1.0: "q1", 0.0: "q2"}.get(t, f"{t:g} q1 + {1 - t:g} q2")
            break
    centre, L = found if found is not None else (np.zeros(n), np.eye(n))
    ce = centre.astype(np.longdouble)
    Qn, bn, cn = [], [], []
    for i in range(3):
        Qi = Q[i].astype(np.longdouble)
        g = Qi @ ce + b[i].astype(np.longdouble)  # (Q c + b) and q(c) in extended precision
        qc = ce @ Qi @ ce + 2 * b[i].astype(np.longdouble) @ ce + c[i]
        Qn.append(L.T @ Q[i] @ L)
        bn.append(L.T @ np.asarray(g, dtype=float))
        cn.append(float(qc))
    offset = cn[0]
    cn[0] = 0.0
    scales = [_hnorm(Qn[i], bn[i], cn[i]) or 1.0 for i in range(3)]
    Qn = [0.5 * (M + M.T) / s for M, s in zip(Qn, scales)]
    bn = [v / s for v, s in zip(bn, scales)]
    cn = [v / s for v, s in zip(cn, scales)]
    return NormalFrame(centre=centre, L=L, offset=float(offset), scale=scales[0],
                       con_scales=(scales[1], scales[2]), bounded=found is not None, source=source,
                       Q=Qn, b=bn, c=cn)
