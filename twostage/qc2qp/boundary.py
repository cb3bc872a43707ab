"""(EP2) and (EP5) with general ellipsoids: a strictly convex quadratic minimised with the switching point
on the boundary of one ellipsoid and the end point inside another.

The problem (a QC2QP whose first constraint is an equality)::

    minimize    q0(y) = y^T Q0 y + 2 b0^T y                 (Q0 positive definite)
    subject to  q1(y) = y^T Q1 y + 2 b1^T y + c1  = 0       (Q1 PSD: the area's boundary)
                q2(y) = y^T Q2 y + 2 b2^T y + c2 <= 0       (Q2 PSD: the target)

is (P4) of Section 4.3.2 when the ellipsoids are not centred at the origin of the positions or the problem
otherwise has linear terms.  :func:`solve_qc2qp_boundary` follows Algorithm 1 with the general data:

1. a dual-Newton path (the Lagrange dual maximised directly, ``mu1`` free, ``mu2 >= 0``), returned only when
   weak duality certifies it (``method="dual_newton"``);
2. else the convex relaxation ``q1 <= 0`` by :func:`~twostage.qc2qp.relaxation.solve_qc2qp`: when its first
   constraint is active the point is optimal (branch ``"P4-1"``);
3. else the reversed problem ``-q1 <= 0, q2 <= 0`` by :func:`~twostage.qc2qp.relaxation.solve_qc2qp`
   (Property I+, Theorem 3.2, the IPOPT multi-start fallback; branch ``"P4-2"``).  By strict convexity
   its optimum lies on ``q1 = 0`` (checked: ``on_sphere``).

Whatever the path, the point is re-verified from the multipliers alone by
:func:`verify_boundary_certificate` (the exact dual function, never a solver's claimed value).
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Sequence

import numpy as np
from scipy.linalg.lapack import dpotrf as potrf, dpotrs as potrs

from twostage.values import matrix, positive_definite, positive_scalar, positive_semidefinite, vector
from twostage.errors import ConfigError
from twostage.qc2qp.frame import shifted_terms
from twostage.qc2qp.p4 import P4_CHECK_TOLERANCES, P4Result, objective_unit, rescale_p4_result
from twostage.qc2qp.problem import _check_solver, _scalar
from twostage.qc2qp.relaxation import solve_qc2qp
from twostage.qc2qp.verify import lagrangian_bound_holds, term_size

__all__ = ["solve_qc2qp_boundary", "verify_boundary_certificate"]


class _Data:
    """The (validated) data; ``q(i, y)`` evaluates ``q0, q1, q2``; ``scales`` are the units of ``q1, q2``."""

    def __init__(self, Q, b, c, scales):
        self.Q, self.b, self.c, self.scales = Q, b, c, scales

    def q(self, i: int, y: np.ndarray) -> float:
        return float(y @ self.Q[i] @ y + 2 * self.b[i] @ y + self.c[i])

    def scaled(self, sc: np.ndarray) -> "_Data":
        """The data in the variables ``y = sc * ys``."""
        S = np.outer(sc, sc)
        return _Data([Q * S for Q in self.Q], [sc * b for b in self.b], list(self.c), self.scales)


def _pgrad(grad, mu) -> float:
    """The norm of the projected gradient of the dual (``mu2 >= 0``)."""
    return float(np.hypot(grad[0], grad[1] if mu[1] > 0 else max(grad[1], 0.0)))


def _translate(d: _Data) -> tuple[_Data, np.ndarray, float]:
    """The data in ``u = y - centre``, ``centre = -[Q1; Q2]^+ [b1; b2]`` (the centres of the area and the target
    in their coordinates), the objective's value at
    the centre taken out (``offset``); the shifted terms are correctly rounded (:func:`~twostage.qc2qp.frame.shifted_terms`), so an area far
    from the origin costs no more accuracy than the data's own rounding (issue 17: a vehicle in a far frame)."""
    # least squares over both constraints: the area's centre in its coordinates, the target's in its own
    centre = -np.linalg.lstsq(np.vstack([d.Q[1], d.Q[2]]), np.concatenate([d.b[1], d.b[2]]), rcond=None)[0]
    if not np.all(np.isfinite(centre)):
        centre = np.zeros_like(d.b[1])
    b, c = [], []
    for i in range(3):
        g, qc = shifted_terms(d.Q[i], d.b[i], d.c[i], centre)
        b.append(g)
        c.append(qc)
    offset = c[0]
    c[0] = 0.0
    return _Data(list(d.Q), b, c, d.scales), centre, offset


def _validate(Q0, b0, Q1, b1, c1, Q2, b2, c2, scales) -> _Data:
    Q0 = positive_definite(matrix(Q0, "Q0"), "Q0")
    n = Q0.shape[0]
    Q1 = positive_semidefinite(matrix(Q1, "Q1", (n, n)), "Q1")
    Q2 = positive_semidefinite(matrix(Q2, "Q2", (n, n)), "Q2")
    if not np.any(Q1):
        raise ConfigError("Q1: must be nonzero (q1(y) = 0 is an ellipsoid's boundary)")
    b = [vector(b0, "b0", n), vector(b1, "b1", n), vector(b2, "b2", n)]
    c = [0.0, _scalar(c1, "c1"), _scalar(c2, "c2")]
    if scales is None:
        scales = (max(1.0, abs(c[1])), max(1.0, abs(c[2])))
    scales = (positive_scalar(scales[0], "scales[0]"), positive_scalar(scales[1], "scales[1]"))
    return _Data([0.5 * (Q0 + Q0.T), 0.5 * (Q1 + Q1.T), 0.5 * (Q2 + Q2.T)], b, c, scales)


def _dual(d: _Data, mu1: float, mu2: float) -> float:
    """The Lagrange dual function ``g(mu) = min_y q0 - mu1 q1 + mu2 q2`` (exact, ``-inf`` when unbounded).

    With ``H = Q0 - mu1 Q1 + mu2 Q2`` positive definite and ``b = b0 - mu1 b1 + mu2 b2`` it is
    ``-b^T H^-1 b - mu1 c1 + mu2 c2``, a valid lower bound by weak duality for any ``mu2 >= 0`` (``mu1`` free:
    ``q1 = 0`` is an equality).  In the hard case (``H`` singular) ``mu1`` is shrunk slightly until ``H`` is
    positive definite, as in :func:`twostage.qc2qp.p4._p42_dual`.
    """
    for shrink in (0.0, 1e-12, 1e-10, 1e-8, 1e-6):
        m1 = mu1 * (1.0 - shrink)
        H = d.Q[0] - m1 * d.Q[1] + mu2 * d.Q[2]
        bb = d.b[0] - m1 * d.b[1] + mu2 * d.b[2]
        try:
            L = np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            continue
        z = np.linalg.solve(L, bb)
        return float(-z @ z) - m1 * d.c[1] + mu2 * d.c[2]
    return -math.inf


def verify_boundary_certificate(Q0, b0, Q1, b1, c1, Q2, b2, c2, y, multipliers: Sequence[Sequence[float]], *,
                                scales: tuple[float, float] | None = None) -> dict[str, Any]:
    """Re-verify a claimed global minimiser ``y`` of the problem of :func:`solve_qc2qp_boundary`.

    The checks of :func:`~twostage.qc2qp.p4.verify_p4_certificate` with the general data and the
    Lagrangian ``q0 - mu1 q1 + mu2 q2`` (tolerances :data:`~twostage.qc2qp.P4_CHECK_TOLERANCES`): primal
    feasibility ``|q1(y)| <= feas s1``, ``q2(y) <= feas s2``; dual feasibility (``mu2 >= 0`` and a finite
    exact dual bound); complementary slackness ``|mu2 q2(y)| <= comp max(1, |q0(y)|)``; the duality gap
    ``-gap_below <= q0(y) - g(mu) <= gap`` (times ``max(1, |q0(y)|)``).

    Parameters
    ----------
    Q0, b0, Q1, b1, c1, Q2, b2, c2 : the data.
    y : (n,) the claimed minimiser.
    multipliers : candidate pairs ``(mu1, mu2)``; the one with the largest exact dual bound is used.
    scales : ``(s1, s2)``, the units of ``q1`` and ``q2`` (for ellipsoids: their radius squared); default
        ``max(1, |ci|)``.

    Returns
    -------
    dict
        JSON-able, the keys of :func:`~twostage.qc2qp.p4.verify_p4_certificate`: ``certified``,
        ``primal_feasible``, ``dual_feasible``, ``complementary``, ``gap_ok``, ``value``, ``dual_bound``,
        ``gap``, ``residuals``, ``multipliers``, ``complementarity``, ``tolerances``.
    """
    td, centre, offset = _translate(_validate(Q0, b0, Q1, b1, c1, Q2, b2, c2, scales))
    return _shift_back(_verify(td, np.asarray(y, dtype=float) - centre, multipliers), offset)


def _shift_back(ver: dict[str, Any], offset: float) -> dict[str, Any]:
    """A verification of the translated problem in the original units (the gap and residuals are the same)."""
    return dict(ver, value=ver["value"] + offset, dual_bound=ver["dual_bound"] + offset, frame_offset=offset)


def _verify(d: _Data, y, multipliers) -> dict[str, Any]:
    tol = P4_CHECK_TOLERANCES
    y = np.asarray(y, dtype=float)
    s1, s2 = d.scales
    out: dict[str, Any] = {"certified": False, "primal_feasible": False, "dual_feasible": False,
                           "complementary": False, "gap_ok": False, "value": math.nan, "dual_bound": -math.inf,
                           "gap": math.inf, "residuals": [math.nan, math.nan], "multipliers": [math.nan, math.nan],
                           "complementarity": math.nan, "tolerances": dict(tol)}
    if not np.all(np.isfinite(y)):
        return out
    val, r1, r2 = d.q(0, y), d.q(1, y), d.q(2, y)
    best, mu = -math.inf, (math.nan, math.nan)
    for cand in multipliers:
        m1, m2 = float(cand[0]), float(cand[1])
        if not (math.isfinite(m1) and math.isfinite(m2)) or m2 < 0:
            continue
        bound = _dual(d, m1, m2)
        if bound > best:
            best, mu = bound, (m1, m2)
    scale = term_size(d.Q[0], d.b[0], d.c[0], y) or 1e-300  # relative to the objective's terms at y
    gap = val - best
    comp = abs(mu[1] * r2) if math.isfinite(best) else math.inf
    rigorous = math.isfinite(best) and lagrangian_bound_holds(
        [(1.0, d.Q[0], d.b[0], d.c[0]), (-mu[0], d.Q[1], d.b[1], d.c[1]), (mu[1], d.Q[2], d.b[2], d.c[2])],
        val - tol["gap"] * scale)
    out.update(value=val, dual_bound=float(best), gap=float(gap), residuals=[r1, r2], multipliers=list(mu),
               complementarity=float(comp),
               primal_feasible=bool(abs(r1) <= tol["feasibility"] * s1 and r2 <= tol["feasibility"] * s2),
               dual_feasible=bool(math.isfinite(best)),
               complementary=bool(comp <= tol["complementarity"] * scale),
               gap_ok=bool(-tol["gap_below"] * scale <= gap <= tol["gap"] * scale),
               bound_proven=bool(rigorous))
    out["certified"] = bool(out["primal_feasible"] and out["dual_feasible"] and out["complementary"]
                            and out["gap_ok"] and out["bound_proven"])
    return out


def _dual_newton(d: _Data, mu0=None, max_iter: int = 60):
    """Maximise ``g(mu1, mu2)`` (``mu2 >= 0``) by a damped Newton method with an active set.

    On ``H(mu) > 0``: ``y = -H^-1 b(mu)``, ``grad g = (-q1(y), q2(y))`` and, with ``a_i = Q_i y + b_i``,
    ``hess g = [[-2 a1^T H^-1 a1, 2 a1^T H^-1 a2], [., -2 a2^T H^-1 a2]]`` (as in
    :func:`twostage.qc2qp.p4._dual_newton_p4`, which is the case ``b1 = b2 = 0``).  Returns
    ``(y, mu, g)`` at the last iterate (certified by the caller) or None on breakdown.
    """
    Q0, Q1, Q2 = d.Q
    b0, b1, b2 = d.b
    c1, c2 = d.c[1], d.c[2]
    s1, s2 = d.scales
    mu = np.array([0.0, 0.0]) if mu0 is None else np.array([float(mu0[0]), max(float(mu0[1]), 0.0)])

    def evaluate(mu):
        H = Q0 - mu[0] * Q1 + mu[1] * Q2
        ch, info = potrf(H, lower=1, clean=0)
        if info != 0:
            return None
        bb = b0 - mu[0] * b1 + mu[1] * b2
        y = -potrs(ch, bb, lower=1)[0]
        g = float(bb @ y) - mu[0] * c1 + mu[1] * c2
        a1, a2 = Q1 @ y + b1, Q2 @ y + b2
        q1 = float(y @ a1 + b1 @ y) + c1
        q2 = float(y @ a2 + b2 @ y) + c2
        Am = np.column_stack([a1, a2])
        S = Am.T @ potrs(ch, Am, lower=1)[0]
        hess = np.array([[-2 * S[0, 0], 2 * S[0, 1]], [2 * S[0, 1], -2 * S[1, 1]]])
        return y, g, np.array([-q1, q2]), hess

    cur = evaluate(mu)
    if cur is None:
        return None
    for _ in range(max_iter):
        y, g, grad, hess = cur
        free = [0] if (mu[1] <= 0 and grad[1] <= 0) else [0, 1]
        step = np.zeros(2)
        try:
            step[free] = np.linalg.solve(hess[np.ix_(free, free)], -grad[free])
        except np.linalg.LinAlgError:
            step[free] = grad[free]
        if step @ grad <= 0:  # not an ascent direction (numerical): gradient step
            step = np.where(np.isin([0, 1], free), grad, 0.0)
        t, accepted = 1.0, False
        for _ in range(60):
            trial = mu + t * step
            trial[1] = max(trial[1], 0.0)
            nxt = evaluate(trial)
            # an ascent step, up to the rounding of g (relative to its terms: no absolute 1), or a Newton step
            # that halves the projected gradient (g is flat at rounding level near the optimum)
            if nxt is not None and (nxt[1] >= g - 1e-13 * (abs(g) + abs(float(b0 @ y))
                                                      + abs(mu[0] * c1) + abs(mu[1] * c2))
                                    or (t == 1.0 and _pgrad(nxt[2], trial) <= 0.5 * _pgrad(grad, mu))):
                accepted = True
                break
            t *= 0.5
        if not accepted:
            break
        mu, cur = trial, nxt
        gr = cur[2]
        pg = np.array([gr[0], gr[1] if mu[1] > 0 else max(gr[1], 0.0)])
        if np.linalg.norm(pg) <= 1e-12 * (s1 + s2) and t == 1.0:
            break
    y, g, _, _ = cur
    return y, mu, g


def solve_qc2qp_boundary(Q0, b0, Q1, b1, c1, Q2, b2, c2, *, scales: tuple[float, float] | None = None,
                         solver: str = "CLARABEL", active_tol: float = 1e-6, fast: bool = True,
                         warm_start: tuple[float, float] | None = None, **qc2qp_options: Any) -> P4Result:
    """Minimise ``q0`` subject to ``q1(y) = 0``, ``q2(y) <= 0`` with a certificate (the module's steps 1-3).

    This is (P4) with general ellipsoids (linear terms): (EP2) of Chapter 4 for an area and a target
    with their own centres and shapes.  The variables are scaled by ``diag(Q0)^-1/2`` (as in
    :func:`~twostage.qc2qp.solve_p4`); values, residuals and the certificate are re-evaluated in the original
    coordinates.

    Parameters
    ----------
    Q0 : (n, n) symmetric positive definite; b0 : (n,), the objective ``y^T Q0 y + 2 b0^T y``.
    Q1, b1, c1 : the equality ``q1(y) = 0`` (Q1 PSD, nonzero).
    Q2, b2, c2 : the inequality ``q2(y) <= 0`` (Q2 PSD).
    scales : ``(s1, s2)``, the units of ``q1`` and ``q2`` for the feasibility tests (for ellipsoids their
        radius squared); default ``max(1, |ci|)``.
    solver : ``"CLARABEL"`` or ``"SCS"``, the conic solver of :func:`solve_qc2qp`.
    active_tol : relative tolerance of ``|q1(y)| / s1`` for the relaxation's branch and ``on_sphere``.
    fast : try the dual-Newton path first (``False``: the :func:`solve_qc2qp` route only).
    warm_start : ``(mu1, mu2)`` to start Newton from (``dual_multipliers`` of a nearby instance).
    **qc2qp_options : passed to :func:`solve_qc2qp` (tolerances, ``n_starts``, ``seed``).

    Returns
    -------
    P4Result
        ``y`` the point; ``branch`` ``"P4-1"`` (the relaxation's constraint ``q1 <= 0`` active, or ``mu1 <= 0``)
        or ``"P4-2"``; ``method`` ``"dual_newton"``, ``"rank_one"`` or ``"nlp_fallback"`` (how
        :func:`solve_qc2qp` answered); ``qc2qp`` its :class:`~twostage.qc2qp.QC2QPResult` (None on the
        dual-Newton path); ``dual_multipliers`` ``(mu1, mu2)`` of ``q0 - mu1 q1 + mu2 q2``; ``verification``
        the re-check (:func:`verify_boundary_certificate`); ``strong_duality`` only when it certifies ``y``.
        ``constraint_residuals`` are ``(q1(y), q2(y))``.

    Raises
    ------
    ConfigError : bad shapes, matrices not (semi)definite, non-finite data.
    SolverError : the conic solver failed, or no feasible point was found.
    """
    solver = _check_solver(solver)
    active_tol = positive_scalar(active_tol, "active_tol")
    data, centre, offset = _translate(_validate(Q0, b0, Q1, b1, c1, Q2, b2, c2, scales))
    s0 = objective_unit(data.Q[0])  # the objective at unit size by a power of two (exact)
    data = _Data([data.Q[0] / s0, data.Q[1], data.Q[2]], [data.b[0] / s0, data.b[1], data.b[2]], data.c,
                 data.scales)
    if warm_start is not None:
        warm_start = (warm_start[0] / s0, warm_start[1] / s0)
    res = rescale_p4_result(_solve_translated(data, solver, active_tol, fast, warm_start, qc2qp_options), s0)
    return replace(res, y=centre + res.y, value=res.value + offset, dual_bound=res.dual_bound + offset,
                   p41_value=res.p41_value + offset, p41_dual_bound=res.p41_dual_bound + offset,
                   verification=_shift_back(res.verification, offset))


def _solve_translated(data: _Data, solver: str, active_tol: float, fast: bool, warm_start, qc2qp_options
                      ) -> P4Result:
    """The steps 1-3 of the module docstring on the translated data (area centred at the origin)."""
    s1, s2 = data.scales
    sc = 1.0 / np.sqrt(np.diag(data.Q[0]))
    ds = data.scaled(sc)
    nan2 = (math.nan, math.nan)
    if fast:
        out = _dual_newton(ds, mu0=warm_start)
        if out is None and warm_start is not None:
            out = _dual_newton(ds)
        if out is not None:
            ys, mu, g = out
            y = sc * ys
            ver = _verify(data, y, [tuple(mu)])
            if ver["certified"]:
                r1, r2 = ver["residuals"]
                return P4Result(
                    y=y, value=ver["value"], branch="P4-2" if mu[0] > 0 else "P4-1", strong_duality=True,
                    gap=ver["gap"], method="dual_newton", qc2qp=None, dual_bound=ver["dual_bound"],
                    constraint_residuals=(r1, r2), on_sphere=abs(r1) <= active_tol * s1, p41_value=math.nan,
                    p41_dual_bound=math.nan, p41_multipliers=(float(-min(mu[0], 0.0)), float(mu[1])),
                    message=f"dual Newton: multipliers ({mu[0]:.6g}, {mu[1]:.6g}) certify global optimality by "
                            "weak duality",
                    dual_multipliers=(float(mu[0]), float(mu[1])), verification=ver)
    Q, b, c = ds.Q, ds.b, ds.c
    # step 2: the convex relaxation q1 <= 0 (its SDP relaxation is exact: a convex QCQP)
    relaxed = solve_qc2qp(Q[0], b[0], Q[1], b[1], c[1], Q[2], b[2], c[2], solver=solver, **qc2qp_options)
    y1 = sc * relaxed.x
    l1, l2 = (float(x) for x in relaxed.multipliers)
    g41 = _dual(data, -l1, l2) if l1 >= 0 and l2 >= 0 else -math.inf
    v41 = data.q(0, y1)
    if abs(data.q(1, y1)) <= active_tol * s1:
        res, y, branch = relaxed, y1, "P4-1"
        cands = [(-l1, l2)]
    else:  # step 3: the reversed constraint -q1 <= 0 (Theorem 3.2, Property I+, the IPOPT fallback)
        res = solve_qc2qp(Q[0], b[0], -Q[1], -b[1], -c[1], Q[2], b[2], c[2], solver=solver, **qc2qp_options)
        y, branch = sc * res.x, "P4-2"
        cands = [tuple(float(x) for x in res.multipliers), (-l1, l2)]
    ver = _verify(data, y, cands)
    r1, r2 = ver["residuals"]
    on_sphere = abs(r1) <= active_tol * s1
    cert = bool(res.strong_duality and on_sphere and ver["certified"])
    msg = res.message
    if branch == "P4-1":
        msg = (msg + "; " if msg else "") + "relaxation q1 <= 0: first constraint active, optimal"
    elif not on_sphere:
        msg = (msg + "; " if msg else "") + "warning: the solution is not on q1(y) = 0"
    if res.strong_duality and not ver["certified"]:
        failed = [k for k in ("primal_feasible", "dual_feasible", "complementary", "gap_ok", "bound_proven")
                  if not ver[k]]
        msg += f"; certificate rejected on re-check ({', '.join(failed)}: gap {ver['gap']:.3g})"
    return P4Result(
        y=y, value=ver["value"], branch=branch, strong_duality=cert, gap=float(ver["gap"]), method=res.method,
        qc2qp=res, dual_bound=float(ver["dual_bound"]), constraint_residuals=(r1, r2), on_sphere=bool(on_sphere),
        p41_value=float(v41), p41_dual_bound=float(g41), p41_multipliers=(l1, l2), message=msg,
        dual_multipliers=tuple(float(x) for x in ver["multipliers"]) if ver["dual_feasible"] else nan2,
        verification=ver)
