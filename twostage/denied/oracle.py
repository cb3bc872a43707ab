"""Solver-independent feasibility of a switching time (Definition 5.1): the oracle behind the
confirmation of every "infeasible" (P-MPC(Ns)).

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
(the false infeasibility of Fig. 5.9): :func:`switching_feasibility`.

For ``p = 3`` the exact 2-D test does not apply; :func:`feasibility_oracle` then scans ``r_s`` over a
Fibonacci grid of the ellipsoid ``|r_s|_{D_p} = d1`` (for fixed ``r_s`` the margin problem is convex
and solved by IPOPT) and refines the best grid points with ``r_s`` free.  This is a resolution-limited
search, not a proof: a feasible set thinner than the grid spacing can be missed (the result then
errs towards "infeasible", i.e. an early switch).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twostage.denied.problem import IPOPT_DEFAULTS
from twostage.errors import ConfigError

__all__ = ["FeasibilityResult", "FeasibilityCertificate", "feasibility_oracle", "switching_feasibility",
           "problem_oracle"]


@dataclass
class FeasibilityResult:
    """Outcome of :func:`feasibility_oracle`: ``margin >= 0`` iff (5.41)-(5.44) are feasible.

    ``c`` (p,) and ``r_s`` (p,) form a witness when feasible; ``method`` is ``"exact-2d"`` or
    ``"scan-nlp"`` (p = 3, see the module docstring).
    """

    feasible: bool
    margin: float
    c: np.ndarray | None
    r_s: np.ndarray | None
    method: str


# ============================================================================ exact 2-D test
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


def _pair_points(centers: np.ndarray, rho: float) -> np.ndarray:
    """The pairwise circle intersection points of the disks ``|c - centers_k| <= rho`` that lie in every
    disk (the direction-independent candidates of :func:`_disk_intersection_support`), (M, 2)."""
    k = len(centers)
    if k < 2:
        return np.zeros((0, 2))
    i, j = np.triu_indices(k, 1)
    a, b = centers[i], centers[j]
    d = np.linalg.norm(b - a, axis=1)
    ok = (d > 1e-15) & (d <= 2 * rho)
    a, b, d = a[ok], b[ok], d[ok]
    if not d.size:
        return np.zeros((0, 2))
    mid = 0.5 * (a + b)
    h = np.sqrt(np.maximum(rho**2 - (0.5 * d) ** 2, 0.0))
    perp = np.stack([-(b - a)[:, 1], (b - a)[:, 0]], 1) / d[:, None]
    C = np.vstack([mid + h[:, None] * perp, mid - h[:, None] * perp])
    dist = np.linalg.norm(C[:, None, :] - centers[None, :, :], axis=2)
    return C[np.all(dist <= rho * (1 + 1e-12) + 1e-12, axis=1)]


class _BoundaryMargin:
    """The margin ``g(theta)`` of :func:`switching_feasibility` for many boundary angles at once.

    The same candidates as :func:`_disk_intersection_support` (the extreme point of each disk in the
    direction ``n(theta)``, the pairwise circle intersections, which do not depend on ``theta``) and the
    same feasibility tolerance, evaluated with numpy over an array of angles.
    """

    def __init__(self, V: np.ndarray, rho: float, D_p: np.ndarray, d1: float):
        self.V, self.rho, self.D_p, self.d1 = V, float(rho), D_p, float(d1)
        self.LinvT = np.linalg.inv(np.linalg.cholesky(D_p)).T   # r_s = d1 L^-T u(theta), |u| = 1
        self.centers = -V
        self.pairs = _pair_points(self.centers, self.rho)

    def __call__(self, thetas: np.ndarray):
        """``(g, c, r_s)`` for the angles ``thetas`` (T,): margins (T,) (``-inf`` where the disks do not
        intersect), maximisers ``c`` (T, 2) (NaN there) and boundary points ``r_s`` (T, 2)."""
        th = np.atleast_1d(np.asarray(thetas, float))
        U = np.stack([np.cos(th), np.sin(th)], 1)
        r_s = self.d1 * U @ self.LinvT.T                             # (T, 2)
        n = r_s @ self.D_p.T                                         # (T, 2)
        nrm = np.linalg.norm(n, axis=1)
        nn = n / nrm[:, None]
        ext = self.centers[None, :, :] + self.rho * nn[:, None, :]  # (T, k, 2) extreme point of each disk
        dist = np.linalg.norm(ext[:, :, None, :] - self.centers[None, None, :, :], axis=3)
        ok = np.all(dist <= self.rho * (1 + 1e-12) + 1e-12, axis=2)  # (T, k)
        val_e = np.where(ok, np.einsum("tkp,tp->tk", ext, n), -np.inf)
        val_p = n @ self.pairs.T if len(self.pairs) else np.full((len(th), 0), -np.inf)
        vals = np.concatenate([val_e, val_p], axis=1)
        best = np.argmax(vals, axis=1)
        h = vals[np.arange(len(th)), best]
        C = np.concatenate([ext, np.broadcast_to(self.pairs, (len(th),) + self.pairs.shape)], axis=1)
        c = np.where(np.isfinite(h)[:, None], C[np.arange(len(th)), best], np.nan)
        rhs = (r_s * n).sum(axis=1) - np.min(n @ self.V.T, axis=1)
        return (h - rhs) / nrm, c, r_s



def _zoom(margin: _BoundaryMargin, centres: np.ndarray, step: float, xtol: float,
          points: int = 51) -> tuple[float, float]:
    """The best angle within ``step`` of each of ``centres``: a grid of ``points`` angles per bracket, all
    brackets in one evaluation, re-centred on the best grid angle and shrunk ``(points - 1) / 2``-fold until
    the grid spacing is below ``xtol``.  Returns ``(theta, g(theta))`` of the best angle seen."""
    c = np.asarray(centres, float)
    best_t, best_g = math.nan, -math.inf
    offsets = np.linspace(-1.0, 1.0, points)
    half = step
    while c.size:
        T = c[:, None] + half * offsets[None, :]                     # (brackets, points)
        g = margin(T.ravel())[0].reshape(T.shape)
        k = np.argmax(g, axis=1)
        c = T[np.arange(len(c)), k]
        gk = g[np.arange(len(c)), k]
        i = int(np.argmax(gk))
        if gk[i] > best_g:
            best_t, best_g = float(c[i]), float(gk[i])
        half = 2 * half / (points - 1)
        if half < xtol:
            break
    return best_t, best_g


def switching_feasibility(vertices: np.ndarray, rho: float, D_p: np.ndarray, d1: float, *,
                          n_angles: int = 720, xtol: float = 1e-10) -> FeasibilityCertificate:
    """Decide (5.41)-(5.44) for one switching horizon exactly (position dimension 2).

    The margin of every scanned boundary angle is evaluated at once (numpy over the angles, the exact
    support function of the disk intersection as in :func:`_disk_intersection_support`); the three best
    angles are refined together by a shrinking grid (:func:`_zoom`) down to ``xtol``.

    Parameters
    ----------
    vertices : (k, 2) array
        Vertices of the position projection of the propagated set ``W^o``.
    rho : float
        ``|x_j|_p``, the Euclidean position norm of the current state (5.43)-(5.44).
    D_p : (2, 2) array
        Shape of the denied area; ``d1`` its radius.
    d1 : float
        Radius of the denied area.
    n_angles : int
        Boundary angles scanned before the local refinement.
    xtol : float
        Angle tolerance of the refinement.

    Returns
    -------
    FeasibilityCertificate
        ``feasible``, the ``margin`` (position units) and, when feasible, the witness ``(c, r_s)``.
    """
    V = np.asarray(vertices, dtype=float)
    if V.ndim != 2 or V.shape[1] != 2:
        raise ValueError(f"vertices: expected shape (k, 2), got {V.shape}")
    margin = _BoundaryMargin(V, rho, np.asarray(D_p, float), d1)
    thetas = np.linspace(0.0, 2 * np.pi, n_angles, endpoint=False)
    g = margin(thetas)[0]
    if not np.any(np.isfinite(g)):  # the disks do not even intersect: (5.44) alone is infeasible
        return FeasibilityCertificate(False, -np.inf, None, None)
    best_theta, best_val = thetas[int(np.argmax(g))], float(np.max(g))
    top = [i for i in np.argsort(-g)[:3] if np.isfinite(g[i])]
    theta, val = _zoom(margin, thetas[top], 2 * np.pi / n_angles, xtol)
    if val > best_val:
        best_theta = theta
    gv, cv, sv = margin(np.array([best_theta]))
    val = float(gv[0])
    feasible = bool(val >= 0)
    return FeasibilityCertificate(feasible, val, cv[0] if feasible else None, sv[0] if feasible else None)


# ============================================================================ the oracle (p = 2 and 3)
_ORACLE_CACHE: dict = {}


def _oracle_solvers(k: int, p: int):
    key = (k, p)
    if key in _ORACLE_CACHE:
        return _ORACLE_CACHE[key]
    import casadi as ca
    c = ca.SX.sym("c", p)
    s = ca.SX.sym("s", p)
    t = ca.SX.sym("t")
    V = ca.SX.sym("V", k, p)
    rho = ca.SX.sym("rho")
    d1 = ca.SX.sym("d1")
    Dp = ca.SX.sym("Dp", p, p)
    nvec = ca.mtimes(Dp, s)
    scale1 = ca.sqrt(ca.sumsqr(nvec))
    g = []
    for i in range(k):
        y = c + V[i, :].T
        g.append(ca.dot(y - s, nvec) / scale1 - t)          # (5.41) normalised
        g.append((rho ** 2 - ca.sumsqr(y)) / (2 * rho) - t)  # (5.44), sign-equivalent to rho - |y|
    par_free = ca.vertcat(ca.vec(V), rho, d1, ca.vec(Dp))
    opts = {"ipopt": dict(IPOPT_DEFAULTS, max_iter=300), "print_time": False}
    free = ca.nlpsol("oracle_free", "ipopt",
                     {"x": ca.vertcat(c, s, t), "p": par_free, "f": -t,
                      "g": ca.vertcat(*g, ca.mtimes([s.T, Dp, s]) - d1 ** 2)}, opts)
    fixed = ca.nlpsol("oracle_fixed", "ipopt",
                      {"x": ca.vertcat(c, t), "p": ca.vertcat(par_free, s), "f": -t, "g": ca.vertcat(*g)}, opts)
    _ORACLE_CACHE[key] = (free, fixed)
    return free, fixed


def _fibonacci_sphere(N: int, p: int) -> np.ndarray:
    if p == 2:
        th = 2 * np.pi * np.arange(N) / N
        return np.stack([np.cos(th), np.sin(th)], 1)
    i = np.arange(N) + 0.5
    phi = np.arccos(1 - 2 * i / N)
    th = np.pi * (1 + 5 ** 0.5) * i
    return np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], 1)


def _scan_nlp_feasibility(V: np.ndarray, rho: float, D_p: np.ndarray, d1: float, n_grid: int) -> FeasibilityResult:
    k, p = V.shape
    free, fixed = _oracle_solvers(k, p)
    Lc = np.linalg.cholesky(D_p)
    LinvT = np.linalg.inv(Lc).T
    par = np.concatenate([V.T.ravel(), [rho, d1], D_p.T.ravel()])   # casadi vec is column-major
    lbg_fixed = np.zeros(2 * k)
    results = []
    for u in _fibonacci_sphere(n_grid, p):
        s = d1 * LinvT @ u
        c0 = s * 0.5 * (1 + rho / d1) - V.mean(axis=0)
        out = fixed(x0=np.concatenate([c0, [0.0]]), p=np.concatenate([par, s]), lbg=lbg_fixed, ubg=np.inf,
                    lbx=np.concatenate([-np.full(p, 4 * rho), [-np.inf]]),
                    ubx=np.concatenate([np.full(p, 4 * rho), [rho]]))
        z = np.array(out["x"]).ravel()
        results.append((_oracle_margin(V, rho, D_p, d1, z[:p], s), z[:p], s))
    results.sort(key=lambda r: -r[0])
    best = results[0]
    for m0, c0, s0 in results[:3]:
        out = free(x0=np.concatenate([c0, s0, [m0]]), p=par, lbg=np.concatenate([lbg_fixed, [0.0]]),
                   ubg=np.concatenate([np.full(2 * k, np.inf), [0.0]]),
                   lbx=np.concatenate([-np.full(2 * p, 4 * rho), [-np.inf]]),
                   ubx=np.concatenate([np.full(2 * p, 4 * rho), [rho]]))
        z = np.array(out["x"]).ravel()
        s = z[p:2 * p]
        s = s * d1 / float(np.sqrt(s @ D_p @ s))           # back onto the ellipsoid exactly
        m = _oracle_margin(V, rho, D_p, d1, z[:p], s)
        if m > best[0]:
            best = (m, z[:p], s)
    m, c, s = best
    feas = bool(m >= 0)
    return FeasibilityResult(feas, float(m), c if feas else None, s if feas else None, "scan-nlp")


def _oracle_margin(V, rho, D_p, d1, c, s) -> float:
    nvec = D_p @ s
    sep = float(np.min((c + V - s) @ nvec)) / float(np.linalg.norm(nvec))
    ball = rho - float(np.max(np.linalg.norm(c + V, axis=1)))
    return min(sep, ball)


def feasibility_oracle(vertices, rho: float, D_p, d1: float, *, method: str = "auto",
                       n_grid: int | None = None, center=None) -> FeasibilityResult:
    """Solver-independent test of (5.41)-(5.44) for one horizon.

    Parameters
    ----------
    vertices : (k, p) array
        Vertices of the position projection ``C W^o``.
    rho : float
        ``|x_j|_p`` (5.43)-(5.44) (``|C x_j - c_1|`` about the area's centre, see ``center``).
    D_p : (p, p) array
        Shape of the denied area.
    d1 : float
        Radius of the denied area.
    method : {"auto", "exact-2d", "scan-nlp"}
        ``"exact-2d"`` (default for p = 2): :func:`switching_feasibility`.  ``"scan-nlp"`` (default
        for p = 3): grid over ``r_s`` with a convex solve each, then local refinement with ``r_s`` free
        (see the module docstring; resolution-limited).
    n_grid : int, optional
        Grid points of ``"scan-nlp"`` (default 72 for p = 2, 160 for p = 3).
    center : (p,) array, optional
        The centre ``c_1`` of the denied area ``(y - c_1)^T D_p (y - c_1) <= d1^2`` (default: the origin).
        (5.41)-(5.44) are invariant under the translation by ``c_1``: ``rho`` is then ``|C x_j - c_1|`` and the
        witness ``(c, r_s)`` is returned in absolute positions.

    Returns
    -------
    FeasibilityResult
        ``feasible``, ``margin``, the witness ``(c, r_s)`` when feasible, and the ``method`` used.
    """
    V = np.asarray(vertices, dtype=float)
    p = V.shape[1]
    if center is not None and np.any(center):
        c0 = np.asarray(center, dtype=float).reshape(p)
        res = feasibility_oracle(V, rho, D_p, d1, method=method, n_grid=n_grid)
        shift = (lambda a: None if a is None else np.asarray(a, float) + c0)
        return FeasibilityResult(res.feasible, res.margin, shift(res.c), shift(res.r_s), res.method)
    D_p = np.asarray(D_p, dtype=float)
    if method == "auto":
        method = "exact-2d" if p == 2 else "scan-nlp"
    if method == "exact-2d":
        if p != 2:
            raise ConfigError("method: 'exact-2d' needs position dimension 2")
        cert = switching_feasibility(V, float(rho), D_p, float(d1))
        return FeasibilityResult(cert.feasible, float(cert.margin), cert.c, cert.r_s, "exact-2d")
    if method != "scan-nlp":
        raise ConfigError(f"method: must be 'auto', 'exact-2d' or 'scan-nlp', got {method!r}")
    return _scan_nlp_feasibility(V, float(rho), D_p, float(d1), n_grid or (72 if p == 2 else 160))


def problem_oracle(problem, h: int, x_j, **kw) -> FeasibilityResult:
    """:func:`feasibility_oracle` of (5.41)-(5.44) for one horizon of a :class:`DeniedAreaProblem`.

    The area's own shape, radius and centre are used: ``rho = |C x_j - c_1|`` (``y = C x`` the positions) and
    the witness ``(c, r_s)`` is in absolute positions.

    Parameters
    ----------
    problem : DeniedAreaProblem
    h : int
        The horizon ``Ns - j``.
    x_j : array_like
        The current state (n,).
    **kw
        Passed to :func:`feasibility_oracle` (``method``, ``n_grid``).

    Returns
    -------
    FeasibilityResult
    """
    area = problem.area
    rho = float(np.linalg.norm(problem.positions(x_j) - area.center))
    return feasibility_oracle(problem.outer_vertices(h), rho, area.shape, area.radius, center=area.center, **kw)
