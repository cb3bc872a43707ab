"""Exact feasibility of a switching time (Definition 5.1), independent of any NLP solver.

For a switching horizon ``N_s`` at step ``j`` the constraints (5.41)-(5.44) ask for a
switching state ``r = r_{N_s|j}`` and a boundary point ``r_s`` (``|r_s|_D = d1``) such that
the predicted set of switching states ``r + W^o`` (PSSS, (5.29)) lies

* beyond the tangent plane of the denied area at ``r_s`` (5.41)-(5.42), and
* inside the ball of radius ``rho = |x_j|_p`` around the origin (5.44).

Only positions enter (``D = blkdiag(D_p, 0)``), so with ``P`` the position projection of
``W^o`` (vertices ``v_k``) and ``n = D_p r_s``:

    (5.41)  c^T n >= r_s^T n - min_k v_k^T n            (c = position of r)
    (5.44)  |c + v_k| <= rho  for all k                 (c in an intersection of equal disks)

For a fixed ``r_s`` this is convex in ``c``: it is feasible iff the support function of the
disk intersection ``K = cap_k B(-v_k, rho)`` in direction ``n`` reaches the right-hand side.
The *margin* ``g(r_s) = h_K(n) - r_s^T n + min_k v_k^T n`` (normalised by ``|n|``) is
continuous on the boundary ellipse, and the switching time is feasible iff ``max g >= 0``.
In 2-D ``h_K`` is computed exactly (extreme points of single disks and pairwise circle
intersections), so a scan of the boundary angle plus a local refinement decides
feasibility up to the refinement tolerance, and returns a witness ``(c, r_s)`` when feasible.
This is the independent check used before acting on an NLP solver's "infeasible"
(the false infeasibility of Fig. 5.9).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar


@dataclass(frozen=True)
class FeasibilityCertificate:
    """Outcome of :func:`switching_feasibility`.

    ``margin`` is ``max g`` in position units (>= 0 means feasible); when feasible, ``c``
    (p,) and ``r_s`` (p,) satisfy (5.41), (5.42) and (5.44) with that margin.
    """

    feasible: bool
    margin: float
    c: np.ndarray | None
    r_s: np.ndarray | None


def _disk_intersection_support(centers: np.ndarray, rho: float, n: np.ndarray) -> tuple[float, np.ndarray | None]:
    """Exact ``max c^T n`` over ``cap_k {|c - centers_k| <= rho}`` in 2-D; ``(-inf, None)`` if empty.

    The maximiser of a linear function over an intersection of disks is either the extreme
    point of one disk or an intersection point of two circles; both families are enumerated.
    """
    nn = n / np.linalg.norm(n)
    cands = [centers + rho * nn]
    k = len(centers)
    if k > 1:
        i, j = np.triu_indices(k, 1)
        a, b = centers[i], centers[j]
        d = np.linalg.norm(b - a, axis=1)
        ok = (d > 1e-15) & (d <= 2 * rho)
        a, b, d = a[ok], b[ok], d[ok]
        if d.size:
            mid = 0.5 * (a + b)
            h = np.sqrt(np.maximum(rho**2 - (0.5 * d) ** 2, 0.0))
            perp = np.stack([-(b - a)[:, 1], (b - a)[:, 0]], 1) / d[:, None]
            cands += [mid + h[:, None] * perp, mid - h[:, None] * perp]
    C = np.vstack(cands)
    dist = np.linalg.norm(C[:, None, :] - centers[None, :, :], axis=2)
    feas = np.all(dist <= rho * (1 + 1e-12) + 1e-12, axis=1)
    if not np.any(feas):
        return -np.inf, None
    vals = C[feas] @ n
    best = int(np.argmax(vals))
    return float(vals[best]), C[feas][best]


def switching_feasibility(vertices: np.ndarray, rho: float, D_p: np.ndarray, d1: float, *,
                          n_angles: int = 720, xtol: float = 1e-10) -> FeasibilityCertificate:
    """Decide (5.41)-(5.44) for one switching horizon (position dimension 2).

    Parameters
    ----------
    vertices : (k, 2) vertices of the position projection of the propagated set ``W^o``.
    rho : ``|x_j|_p``, the Euclidean position norm of the current state (5.43)-(5.44).
    D_p : (2, 2) shape of the denied area; ``d1`` its radius.
    n_angles : boundary angles scanned before the local refinement.
    """
    V = np.asarray(vertices, dtype=float)
    if V.ndim != 2 or V.shape[1] != 2:
        raise ValueError(f"vertices: expected shape (k, 2), got {V.shape}")
    L = np.linalg.cholesky(D_p)
    LinvT = np.linalg.inv(L).T  # boundary point r_s = d1 L^-T u(theta), |u| = 1
    centers = -V

    def margin(theta: float) -> tuple[float, np.ndarray | None, np.ndarray]:
        r_s = d1 * LinvT @ np.array([np.cos(theta), np.sin(theta)])
        n = D_p @ r_s
        h, c = _disk_intersection_support(centers, rho, n)
        rhs = r_s @ n - np.min(V @ n)
        return (h - rhs) / np.linalg.norm(n), c, r_s

    thetas = np.linspace(0.0, 2 * np.pi, n_angles, endpoint=False)
    g = np.array([margin(t)[0] for t in thetas])
    if not np.any(np.isfinite(g)):  # the disks do not even intersect: (5.44) alone is infeasible
        return FeasibilityCertificate(False, -np.inf, None, None)
    best_theta, best_val = thetas[int(np.argmax(g))], float(np.max(g))
    step = 2 * np.pi / n_angles
    for i in np.argsort(-g)[:3]:
        if not np.isfinite(g[i]):
            continue
        res = minimize_scalar(lambda t: -margin(t)[0] if np.isfinite(margin(t)[0]) else 1e30,
                              bounds=(thetas[i] - step, thetas[i] + step), method="bounded",
                              options={"xatol": xtol})
        if -res.fun > best_val:
            best_theta, best_val = float(res.x), float(-res.fun)
    val, c, r_s = margin(best_theta)
    feasible = bool(val >= 0)
    return FeasibilityCertificate(feasible, float(val), c if feasible else None, r_s if feasible else None)
