"""The normal frame of a QC2QP: every (QP0) is solved and verified in coordinates where its size is one.

A change of variable ``z = centre + L w`` and positive scalings of the functions do not change (QP0), but they
decide whether floating-point tolerances mean anything.  :func:`normal_frame` picks

* an ellipsoid that contains the feasible set: ``q1 <= 0`` if it is one, else ``q2 <= 0``, else the convex
  combination ``t q1 / |Q1| + (1 - t) q2 / |Q2| <= 0`` (implied by the constraints) whose matrix has the largest
  smallest eigenvalue (a concave function of t), when that is positive;
* ``centre`` its centre and ``L`` the symmetric square root that maps it onto the unit ball, so the feasible set
  lies in ``||w|| <= 1`` (``bounded``);
* each constraint divided by the Frobenius norm of its homogenised matrix (3.1), and the objective, with its
  value at the centre ``offset`` taken out, divided by ``scale`` (the same norm).

When no such ellipsoid exists the frame is the identity with the scalings only (``bounded`` False).  The
translated terms ``Q c + b`` and ``q(c)`` are correctly rounded (error-free products, Dekker/Ogita-Rump-Oishi,
summed by ``math.fsum``): at a centre 1e6 away their terms are ~1e12 and cancel to O(1), which neither double
nor extended precision survives, so a far centre costs no more than the data's own rounding.  Values map back as ``offset + scale * value``, points as ``centre + L w`` and the
multipliers as ``y_i * scale / con_scales[i]``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import chain

import numpy as np

__all__ = ["NormalFrame", "normal_frame", "shifted_terms"]


def _split(a):
    c = 134217729.0 * a  # 2^27 + 1 (Dekker)
    hi = c - (c - a)
    return hi, a - hi


def _two_prod(a, b):
    """``p + e = a * b`` exactly (elementwise, no overflow assumed)."""
    p = a * b
    ah, al = _split(a)
    bh, bl = _split(b)
    return p, al * bl - (((p - ah * bh) - al * bh) - ah * bl)


def shifted_terms(Q: np.ndarray, b: np.ndarray, c: float, centre: np.ndarray) -> tuple[np.ndarray, float]:
    """``(Q x + b, x^T Q x + 2 b^T x + c)`` at ``x = centre``, each entry correctly rounded."""
    with np.errstate(all="ignore"):
        P, E = _two_prod(Q, centre[None, :])  # Q_ij x_j = P_ij + E_ij exactly
        g = np.array([math.fsum(chain(P[i], E[i], (b[i],))) for i in range(b.size)])
        P1, E1 = _two_prod(P, centre[:, None])
        P2, E2 = _two_prod(E, centre[:, None])
        Pb, Eb = _two_prod(b, centre)
        qc = math.fsum(chain(P1.ravel(), E1.ravel(), P2.ravel(), E2.ravel(), 2.0 * Pb, 2.0 * Eb, (c,)))
    if not (np.all(np.isfinite(g)) and math.isfinite(qc)):  # the splitting overflowed: plain arithmetic
        g, qc = Q @ centre + b, float(centre @ Q @ centre + 2 * b @ centre + c)
    return g, float(qc)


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
    # weights of the quadratic parts only: a translation does not change them, so neither does the choice
    sig = [float(np.linalg.norm(Q[i])) or 1.0 for i in (1, 2)]

    def combined(t):
        return (t * Q[1] / sig[0] + (1 - t) * Q[2] / sig[1], t * b[1] / sig[0] + (1 - t) * b[2] / sig[1],
                t * c[1] / sig[0] + (1 - t) * c[2] / sig[1])

    def lam_min(t):
        return float(np.linalg.eigvalsh(combined(t)[0])[0])

    found, source = None, "identity"
    candidates = [1.0, 0.0]
    if lam_min(1.0) <= 0 and lam_min(0.0) <= 0:  # lambda_min is concave in t: its maximiser, if positive
        from scipy.optimize import minimize_scalar

        opt = minimize_scalar(lambda t: -lam_min(t), bounds=(0.0, 1.0), method="bounded",
                              options={"xatol": 1e-10})
        candidates.append(float(opt.x))
    for t in candidates:
        found = _ellipsoid(*combined(t))
        if found is not None:
            source = {1.0: "q1", 0.0: "q2"}.get(t, f"{t:.6g} q1/|Q1| + {1 - t:.6g} q2/|Q2|")
            break
    centre, L = found if found is not None else (np.zeros(n), np.eye(n))
    Qn, bn, cn = [], [], []
    for i in range(3):
        g, qc = shifted_terms(Q[i], b[i], c[i], centre)
        Qn.append(L.T @ Q[i] @ L)
        bn.append(L.T @ g)
        cn.append(qc)
    offset = cn[0]
    cn[0] = 0.0
    scales = [_hnorm(Qn[i], bn[i], cn[i]) or 1.0 for i in range(3)]
    Qn = [0.5 * (M + M.T) / s for M, s in zip(Qn, scales)]
    bn = [v / s for v, s in zip(bn, scales)]
    cn = [v / s for v, s in zip(cn, scales)]
    return NormalFrame(centre=centre, L=L, offset=float(offset), scale=scales[0],
                       con_scales=(scales[1], scales[2]), bounded=found is not None, source=source,
                       Q=Qn, b=bn, c=cn)
