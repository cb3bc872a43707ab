"""Chapter 2: analysis of the bat experiment (Section 2.3, Table 2.1, Fig. 2.4) and a
comparison with the two-stage optimal inner stage in 3-D.

Processing of one trial (positions relative to the trial's target, the mealworm):

1. *Smoothing* - :func:`moving_average`, a 10-sample moving average with MATLAB ``movmean``
   semantics (sample ``k`` averages samples ``k-5 .. k+4``; the window shrinks at both ends),
   as the thesis's offline MATLAB processing.
2. *Success* - the smoothed distance to the target drops below 0.1 m (the bat's body length).
3. *Boundary points* - the **target point** is the first point of the smoothed path on the
   target-area boundary (sphere of 0.1 m; Fig. 2.4's star); the **entry point** is where the path
   enters the denied ball for the last time before it (Fig. 2.4's diamond), i.e. the start of the
   stretch inside the denied area that ends on the target. For an unsuccessful trial the stretch
   is the one holding the closest approach to the target, and it ends there. Both points are
   exact intersections of the sample-to-sample segments with the spheres.
4. *Curvature inside the denied area* - ``kappa = |v x a| / |v|^3`` with ``v, a`` from second-order
   finite differences (:func:`numpy.gradient`) of the smoothed path, averaged (mean and max) over the
   samples between the entry point and the end of the stretch, plus the straightness
   ``chord / path length`` of that stretch (1 for a straight flight).
5. *Comparison with the optimal inner stage* (successful trials) - :func:`optimal_inner_stage`
   solves the thesis's inner-stage problem (P1)/(EP1) in 3-D (double integrator, ``R = I``): the
   minimum-effort open-loop transfer from the bat's entry state (entry point, smoothed velocity)
   into the target ball ``|x_p(tf)| <= 0.1`` with free terminal velocity, over the *bat's own*
   inner-flight duration (entry to target point). Fixing the duration to the observed one is the
   Chapter 4 inner stage at that ``tf``: by the first-order condition (4.45) it is the optimum of
   the full time-costly problem for a linear time cost whose slope equals
   ``-dJ_i*/dtf`` (reported as ``implied_time_cost_slope``), so no time-cost weight has to be
   invented. :func:`compare_paths` reports the mean and max distance between the two paths after
   normalising both to ``s = (t - t_entry) / duration in [0, 1]``, and their Hausdorff distance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np
from scipy.optimize import brentq

from twostage.bat.dataset import BatDataset, Recording, Skipped, TrialSpec
from twostage.linear.lq import inner_control, inner_cost, reachability_gramian, transition_matrix
from twostage.linear.lti import LTISystem, double_integrator

__all__ = [
    "SMOOTHING_WINDOW",
    "TARGET_RADIUS",
    "NOMINAL_RATE",
    "moving_average",
    "curvature",
    "BoundaryPoint",
    "first_inward_crossing",
    "PathMetrics",
    "path_metrics",
    "InnerStageSolution",
    "optimal_inner_stage",
    "PathComparison",
    "compare_paths",
    "hausdorff_polylines",
    "TrialAnalysis",
    "analyze_recording",
    "analyze_trajectory",
    "TableRow",
    "success_table",
    "format_table",
    "BatAnalysis",
    "analyze_dataset",
]

SMOOTHING_WINDOW = 10
TARGET_RADIUS = 0.1
NOMINAL_RATE = 200.0


# ----------------------------------------------------------------------------- signal processing
def moving_average(x: np.ndarray, window: int = SMOOTHING_WINDOW) -> np.ndarray:
    """Centred moving average along axis 0 with MATLAB ``movmean(x, window)`` semantics.

    Sample ``k`` is the mean of ``x[k - window//2 : k + (window - 1)//2 + 1]`` clipped to the
    data (the window shrinks at the ends), so the output has the input's length. For an even
    window (the thesis's 10) the window holds 5 samples before ``k``, ``k`` and 4 after.
    """
    x = np.asarray(x, dtype=float)
    window = int(window)
    if window < 1:
        raise ValueError(f"window: must be a positive integer, got {window}")
    n = x.shape[0]
    if n == 0:
        return x.copy()
    before, after = window // 2, (window - 1) // 2
    k = np.arange(n)
    lo = np.clip(k - before, 0, n)
    hi = np.clip(k + after + 1, 0, n)
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)], axis=0)
    counts = (hi - lo).reshape((n,) + (1,) * (x.ndim - 1))
    return (c[hi] - c[lo]) / counts


def _derivatives(t: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    edge = 2 if len(t) >= 3 else 1
    v = np.gradient(pos, t, axis=0, edge_order=edge)
    a = np.gradient(v, t, axis=0, edge_order=edge)
    return v, a


def curvature(t: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Curvature ``|v x a| / |v|^3`` (1/m) at every sample of a 3-D path (finite differences).

    ``pos`` is (k, 3) (a (k, 2) path is embedded in the plane z = 0). Samples with zero speed get NaN.
    """
    t = np.asarray(t, dtype=float)
    pos = np.asarray(pos, dtype=float)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3):
        raise ValueError(f"pos: expected shape (k, 2) or (k, 3), got {pos.shape}")
    if pos.shape[1] == 2:
        pos = np.hstack([pos, np.zeros((pos.shape[0], 1))])
    if len(t) < 3:
        return np.full(len(t), np.nan)
    v, a = _derivatives(t, pos)
    speed = np.linalg.norm(v, axis=1)
    cross = np.linalg.norm(np.cross(v, a), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = cross / speed**3
    kappa[~(speed > 1e-12)] = np.nan
    return kappa


# ----------------------------------------------------------------------------- boundary crossings
@dataclass(frozen=True)
class BoundaryPoint:
    """A point of the smoothed path: time, absolute position and smoothed velocity.

    ``index`` is the first sample after the point (the sample itself for a closest approach).
    """

    t: float
    position: np.ndarray
    velocity: np.ndarray
    index: int

    def to_dict(self) -> dict:
        return {"t": float(self.t), "position": _floats(self.position), "velocity": _floats(self.velocity)}


def _segment_sphere(p0: np.ndarray, p1: np.ndarray, radius: float) -> float:
    """Fraction ``s in [0, 1]`` where the segment ``p0 -> p1`` (``|p0| >= r > |p1|``) meets ``|p| = r``."""
    d = p1 - p0
    a, b, c = d @ d, 2 * p0 @ d, p0 @ p0 - radius**2
    # f(s) = a s^2 + b s + c with f(0) = c >= 0 > f(1) = a + b + c, hence b < 0 and one root in [0, 1]:
    # the smaller root, in the cancellation-free form 2c / (-b + sqrt(b^2 - 4ac))
    if a <= 0 or c <= 0:
        return 0.0
    den = -b + math.sqrt(max(b * b - 4 * a * c, 0.0))
    return min(max(2 * c / den, 0.0), 1.0) if den > 0 else 0.0


def first_inward_crossing(t: np.ndarray, rel: np.ndarray, radius: float, *, velocity: np.ndarray | None = None,
                          start: int = 0, stop: int | None = None, offset: np.ndarray | None = None
                          ) -> BoundaryPoint | None:
    """First point where the path ``rel`` (positions relative to the sphere's centre) enters the
    sphere ``|p| = radius``: samples ``k-1`` outside (``|p| >= r``), ``k`` inside (``|p| < r``),
    ``start < k <= stop``. The point is the exact segment/sphere intersection; the time and the
    velocity are interpolated linearly. Positions are returned with ``offset`` added (the centre)."""
    t, rel = np.asarray(t, float), np.asarray(rel, float)
    dist = np.linalg.norm(rel, axis=1)
    stop = len(t) - 1 if stop is None else stop
    if velocity is None:
        velocity, _ = _derivatives(t, rel)
    offset = np.zeros(rel.shape[1]) if offset is None else np.asarray(offset, float)
    for k in range(max(start, 0) + 1, stop + 1):
        if dist[k - 1] >= radius > dist[k]:
            s = _segment_sphere(rel[k - 1], rel[k], radius)
            p = rel[k - 1] + s * (rel[k] - rel[k - 1])
            vel = velocity[k - 1] + s * (velocity[k] - velocity[k - 1])
            return BoundaryPoint(float(t[k - 1] + s * (t[k] - t[k - 1])), p + offset, vel, k)
    return None


# ----------------------------------------------------------------------------- path metrics
@dataclass(frozen=True)
class PathMetrics:
    """Shape of the path inside the denied area (from the entry point to the end of the stretch)."""

    curvature_mean: float
    curvature_max: float
    straightness: float
    path_length: float
    chord: float
    duration: float
    samples: int

    def to_dict(self) -> dict:
        return {k: _num(getattr(self, k)) for k in
                ("curvature_mean", "curvature_max", "straightness", "path_length", "chord", "duration", "samples")}


def path_metrics(t: np.ndarray, pos: np.ndarray, start: BoundaryPoint, end: BoundaryPoint,
                 kappa: np.ndarray | None = None) -> PathMetrics:
    """Curvature (mean, max over the samples strictly between ``start`` and ``end``) and
    straightness (chord / length of the polyline ``start -> samples -> end``) of ``pos``."""
    t, pos = np.asarray(t, float), np.asarray(pos, float)
    if kappa is None:
        kappa = curvature(t, pos)
    mask = (t > start.t) & (t < end.t)
    poly = np.vstack([start.position[None, :], pos[mask], end.position[None, :]])
    length = float(np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1)))
    chord = float(np.linalg.norm(end.position - start.position))
    k = kappa[mask]
    k = k[np.isfinite(k)]
    return PathMetrics(
        curvature_mean=float(np.mean(k)) if k.size else math.nan,
        curvature_max=float(np.max(k)) if k.size else math.nan,
        straightness=chord / length if length > 0 else math.nan,
        path_length=length,
        chord=chord,
        duration=float(end.t - start.t),
        samples=int(np.sum(mask)),
    )


# ----------------------------------------------------------------------------- optimal inner stage
@dataclass
class InnerStageSolution:
    """Minimum-effort inner stage (P1)/(EP1) from ``x_entry`` into the target ball in ``duration``.

    ``t`` (k,) absolute times from the entry time; ``x`` (k, 6) states with *absolute* positions;
    ``u`` (k, 3) controls (4.13); ``rf`` the terminal state (absolute position); ``cost`` the minimum
    effort ``1/2 int |u|^2``; ``lam`` the multiplier of the target constraint (0 when the ballistic
    flight already ends inside the target); ``dcost_dtf`` the derivative of the minimum effort with
    respect to the terminal time (envelope form of (4.43)), so ``-dcost_dtf`` is the slope of the
    linear time cost for which this duration satisfies (4.45).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    rf: np.ndarray
    x_entry: np.ndarray
    target: np.ndarray
    target_radius: float
    duration: float
    cost: float
    lam: float
    dcost_dtf: float

    @property
    def positions(self) -> np.ndarray:
        return self.x[:, :3]

    @property
    def implied_time_cost_slope(self) -> float:
        return -self.dcost_dtf

    @property
    def terminal_distance(self) -> float:
        return float(np.linalg.norm(self.rf[:3] - self.target))

    def states_at(self, s: np.ndarray) -> np.ndarray:
        """States (absolute positions) at elapsed times ``s`` in ``[0, duration]``."""
        return _inner_states(self._A, self._B, self._R, self.duration, self._r0, self._nu, np.asarray(s, float),
                             self.target)

    # private data for states_at (set by optimal_inner_stage)
    _A: np.ndarray = field(default=None, repr=False)
    _B: np.ndarray = field(default=None, repr=False)
    _R: np.ndarray = field(default=None, repr=False)
    _r0: np.ndarray = field(default=None, repr=False)
    _nu: np.ndarray = field(default=None, repr=False)


def _inner_states(A, B, R, tau, r0, nu, s, target) -> np.ndarray:
    """States along the arc of the control (4.13), ``x(s) = Phi(s) r0 - Delta(s) Phi(tau - s)^T nu``.

    Computed as the Hamiltonian flow ``z' = [[A, -G], [0, -A^T]] z`` of ``z = (x, lambda)`` with
    ``lambda(0) = Phi(tau)^T nu`` (so ``u = -R^-1 B^T lambda`` is (4.13)), stepping between the
    sorted requested times; equal steps (uniform grids) reuse one matrix exponential.
    """
    n = A.shape[0]
    G = B @ np.linalg.solve(R, B.T)
    H = np.block([[A, -G], [np.zeros((n, n)), -A.T]])
    s = np.clip(np.asarray(s, float), 0.0, tau)
    order = np.argsort(s, kind="stable")
    z = np.concatenate([r0, transition_matrix(A, tau).T @ nu])
    out = np.empty((len(s), n))
    prev, cache = 0.0, {}
    for i in order:
        h = float(s[i]) - prev
        if h > 0:
            key = round(h, 12)
            E = cache.get(key)
            if E is None:
                E = cache[key] = transition_matrix(H, h)
            z = E @ z
            prev = float(s[i])
        out[i] = z[:n]
    out[:, :3] += target
    return out


def optimal_inner_stage(entry_position: Sequence[float], entry_velocity: Sequence[float], target: Sequence[float],
                        duration: float, *, target_radius: float = TARGET_RADIUS, t_entry: float = 0.0,
                        system: LTISystem | None = None, R: np.ndarray | None = None,
                        n_points: int = 101) -> InnerStageSolution:
    """Solve the inner-stage problem (P1) in 3-D from the entry state over a fixed ``duration``.

    minimise ``1/2 int_0^tau |u|_R^2`` s.t. ``x' = A x + B u``, ``x(0) = [entry_position - target;
    entry_velocity]``, ``|x_p(tau)| <= target_radius``. By (EP1) this is
    ``min_rf 1/2 |Phi r0 - rf|^2_{Delta^-1}`` over the target ball, a convex problem with one
    quadratic constraint: ``rf = (I + 2 lam Delta D)^-1 Phi r0`` with ``lam >= 0`` the root of
    ``|rf_p(lam)| = target_radius`` (``lam = 0`` if the ballistic end point is already inside).
    The arc is the closed form of the control (4.13) from :mod:`twostage.linear.lq`.
    """
    system = double_integrator(3) if system is None else system
    if system.p != 3:
        raise ValueError(f"system: needs a 3-D position (p = 3), got p = {system.p}")
    A, B = system.A, system.B
    R = np.eye(system.m) if R is None else np.asarray(R, float)
    tau = float(duration)
    if not (math.isfinite(tau) and tau > 0):
        raise ValueError(f"duration: must be positive, got {duration}")
    target = np.asarray(target, float)
    r0 = np.concatenate([np.asarray(entry_position, float) - target, np.asarray(entry_velocity, float)])
    if not np.all(np.isfinite(r0)):
        raise ValueError("entry state: contains NaN or inf")
    n = A.shape[0]
    Phi = transition_matrix(A, tau)
    Delta = reachability_gramian(A, B, R, tau)
    D = np.zeros((n, n))
    D[:3, :3] = np.eye(3)
    z0 = Phi @ r0
    d2 = float(target_radius)

    def rf_of(lam: float) -> np.ndarray:
        return np.linalg.solve(np.eye(n) + 2 * lam * Delta @ D, z0)

    def g(lam: float) -> float:
        y = rf_of(lam)[:3]
        return float(y @ y) - d2**2

    if g(0.0) <= 0:
        lam = 0.0
    else:
        scale = 1.0 / max(float(np.max(np.linalg.eigvalsh(Delta[:3, :3]))), 1e-300)
        hi = scale
        while g(hi) > 0:
            hi *= 4.0
            if hi > 1e30 * scale:
                raise ValueError("inner stage: cannot bracket the target-constraint multiplier")
        lam = brentq(g, 0.0, hi, xtol=1e-14 * hi, rtol=1e-14, maxiter=500)
    rf = rf_of(lam)
    if lam > 0:  # put the end point exactly on the target sphere (removes the root-finding tolerance)
        rf[:3] *= d2 / np.linalg.norm(rf[:3])
    nu = np.linalg.solve(Delta, Phi @ r0 - rf)
    G = B @ np.linalg.solve(R, B.T)
    dcost = float(nu @ A @ rf - 0.5 * nu @ G @ nu)
    s = np.linspace(0.0, tau, int(n_points))
    x = _inner_states(A, B, R, tau, r0, nu, s, target)
    u = inner_control(A, B, R, tau, r0, rf, s)
    rf_abs = rf.copy()
    rf_abs[:3] += target
    x_entry = r0.copy()
    x_entry[:3] += target
    sol = InnerStageSolution(t=t_entry + s, x=x, u=u, rf=rf_abs, x_entry=x_entry, target=target, target_radius=d2,
                             duration=tau, cost=inner_cost(A, B, R, tau, r0, rf), lam=float(lam), dcost_dtf=dcost)
    sol._A, sol._B, sol._R, sol._r0, sol._nu = A, B, R, r0, nu
    return sol


# ----------------------------------------------------------------------------- path comparison
@dataclass
class PathComparison:
    """Bat path versus optimal path on the normalised time ``s in [0, 1]``.

    ``bat`` and ``optimal`` are (k, 3) absolute positions at ``s``; ``distance`` their pointwise
    distance; ``hausdorff`` the Hausdorff distance between the two paths as point sets.
    """

    s: np.ndarray
    bat: np.ndarray
    optimal: np.ndarray
    distance: np.ndarray
    mean_distance: float
    max_distance: float
    hausdorff: float
    solution: InnerStageSolution

    def to_dict(self) -> dict:
        sol = self.solution
        return {
            "problem": "inner stage (P1)/(EP1): minimum effort, fixed duration, target ball, R = I",
            "duration": sol.duration,
            "cost": sol.cost,
            "multiplier": sol.lam,
            "implied_time_cost_slope": sol.implied_time_cost_slope,
            "start_state": _floats(sol.x_entry),
            "terminal_state": _floats(sol.rf),
            "terminal_distance_to_target": sol.terminal_distance,
            "distance": {"mean": self.mean_distance, "max": self.max_distance, "hausdorff": self.hausdorff},
            "path": {"s": _floats(self.s), "optimal": [_floats(p) for p in self.optimal],
                     "bat": [_floats(p) for p in self.bat]},
        }


def _points_to_polyline(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Distance from each point of ``P`` (k, d) to the polyline through ``Q`` (j, d)."""
    if len(Q) == 1:
        return np.linalg.norm(P - Q[0], axis=1)
    a, b = Q[:-1], Q[1:]
    ab = b - a
    L2 = np.einsum("ij,ij->i", ab, ab)
    best = np.full(len(P), np.inf)
    for start in range(0, len(P), 256):  # chunks keep the (chunk, segments, d) array small
        p = P[start:start + 256, None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(L2 > 0, np.einsum("ijk,jk->ij", p - a[None], ab) / L2, 0.0)
        s = np.clip(s, 0.0, 1.0)
        d = np.linalg.norm(p - (a[None] + s[..., None] * ab[None]), axis=2)
        best[start:start + 256] = d.min(axis=1)
    return best


def _densify(P: np.ndarray, max_points: int = 2000) -> np.ndarray:
    """Polyline ``P`` with extra points on its segments (about ``max_points`` in all)."""
    if len(P) < 2:
        return P
    per = max(1, max_points // (len(P) - 1))
    s = np.linspace(0.0, 1.0, per, endpoint=False)
    pts = (P[:-1, None, :] + s[None, :, None] * (P[1:] - P[:-1])[:, None, :]).reshape(-1, P.shape[1])
    return np.vstack([pts, P[-1:]])


def hausdorff_polylines(P: np.ndarray, Q: np.ndarray) -> float:
    """Hausdorff distance between the polylines through ``P`` and ``Q`` (point-to-segment
    distances from densified copies, so it does not depend on how sparsely either is sampled)."""
    P, Q = np.asarray(P, float), np.asarray(Q, float)
    return float(max(np.max(_points_to_polyline(_densify(P), Q)), np.max(_points_to_polyline(_densify(Q), P))))


def compare_paths(t_bat: np.ndarray, pos_bat: np.ndarray, solution: InnerStageSolution, *,
                  n_points: int = 101) -> PathComparison:
    """Distances between the bat's inner flight (``t_bat`` from entry to target point, absolute
    positions ``pos_bat``) and the optimal inner stage ``solution`` of the same duration."""
    t_bat, pos_bat = np.asarray(t_bat, float), np.asarray(pos_bat, float)
    span = t_bat[-1] - t_bat[0]
    s = np.linspace(0.0, 1.0, int(n_points))
    sb = (t_bat - t_bat[0]) / span
    bat = np.column_stack([np.interp(s, sb, pos_bat[:, i]) for i in range(3)])
    opt = solution.states_at(s * solution.duration)[:, :3]
    dist = np.linalg.norm(bat - opt, axis=1)
    dense_opt = solution.states_at(np.linspace(0.0, solution.duration, 4 * int(n_points)))[:, :3]
    h = hausdorff_polylines(pos_bat, dense_opt)
    return PathComparison(s, bat, opt, dist, float(np.mean(dist)), float(np.max(dist)), float(h), solution)


# ----------------------------------------------------------------------------- one trial
@dataclass
class TrialAnalysis:
    """Result of processing one recording (see the module docstring for the definitions).

    ``t``, ``raw``, ``smooth`` (k, 3) absolute positions, ``velocity`` (k, 3) and ``distance`` (k,)
    smoothed distance to the target. ``end`` is the end of the stretch inside the denied area
    (the target point, or the closest approach of an unsuccessful trial).
    """

    spec: TrialSpec
    file: str
    t: np.ndarray
    raw: np.ndarray
    smooth: np.ndarray
    velocity: np.ndarray
    distance: np.ndarray
    success: bool
    min_distance: float
    t_min_distance: float
    target_point: BoundaryPoint | None
    entry: BoundaryPoint | None
    end: BoundaryPoint | None
    inside: PathMetrics | None
    comparison: PathComparison | None = None
    comparison_error: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def sample_rate(self) -> float:
        return float(1.0 / np.median(np.diff(self.t))) if len(self.t) > 1 else math.nan

    def inner_path(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(t, positions)`` of the smoothed path from the entry point to ``end`` (both included)."""
        if self.entry is None or self.end is None:
            return None
        mask = (self.t > self.entry.t) & (self.t < self.end.t)
        tt = np.concatenate([[self.entry.t], self.t[mask], [self.end.t]])
        pp = np.vstack([self.entry.position, self.smooth[mask], self.end.position])
        return tt, pp

    def to_dict(self) -> dict:
        s = self.spec
        return {
            "trial": s.id,
            "file": self.file,
            "radius": s.radius,
            "speaker": s.condition,
            "target": _floats(s.target),
            "samples": int(len(self.t)),
            "duration": float(self.t[-1] - self.t[0]),
            "sample_rate": _num(self.sample_rate),
            "success": bool(self.success),
            "min_distance": float(self.min_distance),
            "t_min_distance": float(self.t_min_distance),
            "entry": self.entry.to_dict() if self.entry is not None else None,
            "target_point": self.target_point.to_dict() if self.target_point is not None else None,
            "inside_end": ("target point" if self.success else "closest approach") if self.end is not None else None,
            "inner_duration": float(self.end.t - self.entry.t) if self.entry is not None and self.end is not None
            else None,
            "inside_denied_area": self.inside.to_dict() if self.inside is not None else None,
            "comparison": self.comparison.to_dict() if self.comparison is not None else None,
            "comparison_error": self.comparison_error,
            "notes": list(self.notes),
        }


def analyze_trajectory(spec: TrialSpec, t: np.ndarray, xyz: np.ndarray, *, file: str = "",
                       window: int = SMOOTHING_WINDOW, target_radius: float = TARGET_RADIUS, compare: bool = True,
                       n_points: int = 101) -> TrialAnalysis:
    """Process one trial given as arrays (times (k,), raw absolute positions (k, 3))."""
    t, raw = np.asarray(t, float), np.asarray(xyz, float)
    target = np.asarray(spec.target, float)
    smooth = moving_average(raw, window)
    rel = smooth - target
    vel, _ = _derivatives(t, smooth)
    dist = np.linalg.norm(rel, axis=1)
    kmin = int(np.argmin(dist))
    success = bool(dist[kmin] < target_radius)
    notes: list[str] = []
    rate = float(1.0 / np.median(np.diff(t)))
    if abs(rate - NOMINAL_RATE) > 0.05 * NOMINAL_RATE:
        notes.append(f"sampled at {rate:.4g} Hz, not the Vicon's {NOMINAL_RATE:g} Hz")
    target_point = first_inward_crossing(t, rel, target_radius, velocity=vel, offset=target) if success else None
    if success and target_point is None:
        notes.append("inside the target area from the start of the recording")
    # the stretch inside the denied area that ends on the target (or holds the closest approach)
    ref = target_point.index if target_point is not None else kmin
    entry = end = None
    if success and target_point is None:
        pass
    elif dist[ref] >= spec.radius:
        notes.append("never inside the denied area")
    else:
        k = ref
        while k > 0 and dist[k - 1] < spec.radius:
            k -= 1
        if k == 0:
            notes.append("inside the denied area from the start of the recording: no entry point")
        else:
            entry = first_inward_crossing(t, rel, spec.radius, velocity=vel, start=k - 1, stop=k, offset=target)
            end = target_point if target_point is not None else BoundaryPoint(float(t[kmin]), smooth[kmin].copy(),
                                                                                vel[kmin].copy(), kmin)
    inside = path_metrics(t, smooth, entry, end, curvature(t, smooth)) if entry is not None else None
    ta = TrialAnalysis(spec, file, t, raw, smooth, vel, dist, success, float(dist[kmin]), float(t[kmin]),
                       target_point, entry, end, inside, notes=notes)
    if compare and success and entry is not None and target_point is not None:
        try:
            tt, pp = ta.inner_path()
            sol = optimal_inner_stage(entry.position, entry.velocity, target, target_point.t - entry.t,
                                      target_radius=target_radius, t_entry=entry.t, n_points=n_points)
            ta.comparison = compare_paths(tt, pp, sol, n_points=n_points)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError, RuntimeError) as err:
            ta.comparison_error = f"{type(err).__name__}: {err}"
    return ta


def analyze_recording(rec: Recording, **kwargs) -> TrialAnalysis:
    """:func:`analyze_trajectory` of a parsed :class:`twostage.bat.dataset.Recording`."""
    return analyze_trajectory(rec.spec, rec.t, rec.xyz, file=rec.path.name, **kwargs)


# ----------------------------------------------------------------------------- Table 2.1
@dataclass(frozen=True)
class TableRow:
    """One row of Table 2.1: successful/total trials for one denied-area radius."""

    radius: float
    plays_successful: int
    plays_total: int
    silent_successful: int
    silent_total: int

    def to_dict(self) -> dict:
        return {"radius": self.radius,
                "speaker_plays": {"successful": self.plays_successful, "total": self.plays_total},
                "speaker_silent": {"successful": self.silent_successful, "total": self.silent_total}}


def success_table(trials: Iterable[TrialAnalysis], radii: Iterable[float] = ()) -> list[TableRow]:
    """Table 2.1 from analysed trials; ``radii`` adds rows (e.g. radii whose files were all skipped)."""
    trials = list(trials)
    keys = sorted({round(float(r), 9) for r in radii} | {round(tr.spec.radius, 9) for tr in trials})
    rows = []
    for r in keys:
        sel = [tr for tr in trials if round(tr.spec.radius, 9) == r]
        plays = [tr for tr in sel if tr.spec.speaker]
        silent = [tr for tr in sel if not tr.spec.speaker]
        rows.append(TableRow(r, sum(tr.success for tr in plays), len(plays),
                             sum(tr.success for tr in silent), len(silent)))
    return rows


def format_table(rows: Sequence[TableRow], *, synthetic: bool = False) -> str:
    """Table 2.1 as text."""
    title = "Table 2.1: successful/total trials per denied-area radius"
    if synthetic:
        title += " (SYNTHETIC data)"
    head = ("denied area radius", "speaker plays white noise", "speaker remains silent")
    body = [(f"{r.radius:g} m", f"{r.plays_successful}/{r.plays_total}", f"{r.silent_successful}/{r.silent_total}")
            for r in rows]
    tot = (sum(r.plays_successful for r in rows), sum(r.plays_total for r in rows),
           sum(r.silent_successful for r in rows), sum(r.silent_total for r in rows))
    body.append(("all", f"{tot[0]}/{tot[1]}", f"{tot[2]}/{tot[3]}"))
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    line = lambda cells: "  " + "   ".join(c.center(w) for c, w in zip(cells, widths))  # noqa: E731
    rule = "  " + "   ".join("-" * w for w in widths)
    return "\n".join([title, line(head), rule] + [line(b) for b in body[:-1]] + [rule, line(body[-1])]) + "\n"


# ----------------------------------------------------------------------------- data set
@dataclass
class BatAnalysis:
    """Analysis of a whole data set: per-trial results, Table 2.1 and the skipped files."""

    trials: list[TrialAnalysis]
    table: list[TableRow]
    skipped: list[Skipped]
    synthetic: bool = False
    description: str = ""
    source: str = ""
    trials_file: str = ""
    listed: int = 0

    def to_dict(self) -> dict:
        """JSON-able dict (the ``result.json`` of ``twostage bat``, without the run metadata)."""
        return {
            "analysis": "bat experiment (thesis Chapter 2, Section 2.3)",
            "synthetic": bool(self.synthetic),
            "description": self.description,
            "data_dir": self.source,
            "trials_file": self.trials_file,
            "processing": {"smoothing_window": SMOOTHING_WINDOW, "smoothing": "centred moving average (movmean)",
                           "target_radius": TARGET_RADIUS, "success": "smoothed distance to target < target_radius",
                           "comparison": "inner stage (P1)/(EP1) in 3-D, double integrator, R = I, "
                                         "duration = bat's entry-to-target time"},
            "table": [r.to_dict() for r in self.table],
            "trials": [tr.to_dict() for tr in self.trials],
            "skipped": [s.to_dict() for s in self.skipped],
            "counts": {"listed": self.listed,
                       "analysed": len(self.trials), "successful": sum(tr.success for tr in self.trials),
                       "skipped_files": len(self.skipped)},
        }


def analyze_dataset(dataset: BatDataset, *, compare: bool = True, n_points: int = 101) -> BatAnalysis:
    """Analyse every recording of a :class:`twostage.bat.dataset.BatDataset`.

    A trial whose processing fails unexpectedly is moved to ``skipped`` with the reason, so one
    odd recording never stops the analysis of the others.
    """
    trials, skipped = [], list(dataset.skipped)
    for rec in dataset.recordings:
        try:
            trials.append(analyze_recording(rec, compare=compare, n_points=n_points))
        except (ValueError, ArithmeticError, np.linalg.LinAlgError, FloatingPointError) as err:
            skipped.append(Skipped(rec.path.name, f"analysis failed: {type(err).__name__}: {err}", trial=rec.spec.id))
    order = {s.id: i for i, s in enumerate(dataset.specs)}
    trials.sort(key=lambda tr: order.get(tr.spec.id, len(order)))
    return BatAnalysis(trials, success_table(trials, [s.radius for s in dataset.specs]), skipped,
                       dataset.synthetic, dataset.description, str(dataset.directory), dataset.trials_file.name,
                       len(dataset.specs))


# ----------------------------------------------------------------------------- helpers
def _num(x) -> float | int | None:
    if isinstance(x, (int, np.integer)):
        return int(x)
    x = float(x)
    return x if math.isfinite(x) else None


def _floats(a) -> list[float]:
    return [float(v) for v in np.asarray(a, float).ravel()]
