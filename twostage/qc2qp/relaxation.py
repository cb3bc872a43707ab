"""(QP0) by its semidefinite relaxation (SP) and dual (SD): Theorem 3.2 (Chapter 3).

:func:`solve_qc2qp` brings the problem to its normal frame (:mod:`twostage.qc2qp.frame`), solves (SP) there
(cvxpy with Clarabel or SCS; for n > 12 the three-variable (SD) directly, :mod:`twostage.qc2qp.sd_barrier`),
reads the dual (SD) solution ``(y0, y1, y2, Z = M(q0) - y0 I00 + y1 M(q1) + y2 M(q2))``, tests Property I+
(Definition 3.2) and, when strong duality holds, recovers a global minimiser through the constructive
cases of the proof of Theorem 3.2 (:mod:`twostage.qc2qp.rank_one`).  Every point is *verified* by the
separate verifier :mod:`twostage.qc2qp.verify` (feasibility, ``y >= 0``, a lower bound proven by a Cholesky
test with a rounding margin, the gap) with the (SD) multipliers and the KKT multipliers at the point;
``strong_duality`` is its verdict.  Otherwise (QP0) is solved by the IPOPT multi-start of
:mod:`twostage.qc2qp.fallback`.  Points, values and multipliers are mapped back to the caller's frame.
"""
from __future__ import annotations

import math
import threading
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twostage.values import positive_scalar
from twostage.errors import ConfigError, SolverError
from twostage.jsonio import to_jsonable as _plain
from twostage.qc2qp.fallback import _nlp_multistart, _randomised_starts
from twostage.qc2qp.problem import (_LOCK, _SOLVER_OPTIONS, DEFAULT_TOLERANCES, QC2QPData, _check_solver, _dual,
                                    _eig_desc, _validate_qc2qp, dual_function)
from twostage.qc2qp.frame import normal_frame
from twostage.qc2qp.rank_one import rank_one_decomposition, recover_rank_one
from twostage.qc2qp.sd_barrier import SDP_BARRIER_MIN_N, check_work, solve_sd_large
from twostage.qc2qp.verify import verify_certificate

__all__ = ["QC2QPResult", "solve_qc2qp"]

_SDP_CACHE: dict[tuple[int, str], Any] = {}


@dataclass
class QC2QPResult:
    """Result of :func:`solve_qc2qp`.

    Attributes
    ----------
    x : (n,) array, the returned point of (QP0).
    value : q0(x).
    sdp_value : val(SP), ``M(q0) . X^``.
    dual_value : val(SD) = y0^ (a lower bound on val(QP0) by weak duality).
    strong_duality : the verdict of :func:`twostage.qc2qp.verify.verify_certificate` in the normal frame
        (a certificate of global optimality; ``property_details["verification"]`` has its numbers).
    property_i_plus : the numerical outcome of the Property I+ test (Definition 3.2).
    method : "rank_one" (recovered from the SDP solution) or "nlp_fallback" (IPOPT).
    case : the case 1-5 of the proof of Theorem 3.2 used for the recovery, 0 for the fallback.
    ranks : (rank X^, rank Z^) with the tolerance ``rank_tol``.
    multipliers : (y1^, y2^) in the units of the input data.
    residuals : (q1(x), q2(x)).
    gap : value minus the verifier's proven lower bound when certified, else minus the exact dual function at
        the (SD) multipliers (``property_details["dual_function_bound"]``); never negative when certified.
    X, Z : optimal (SP) matrix X^ and dual slack Z^ = M(q0) - y0 I00 + y1 M(q1) + y2 M(q2), in the normal
        frame (``property_details["frame"]`` describes it).
    tolerances : the tolerances used (see the module docstring).
    property_details : the individual conditions of Property I+ and the measured values.
    eig_X, eig_Z : eigenvalues (descending) of X^ and Z^.
    solver, sdp_status, message : bookkeeping.
    """

    x: np.ndarray
    value: float
    sdp_value: float
    dual_value: float
    strong_duality: bool
    property_i_plus: bool
    method: str
    case: int
    ranks: tuple[int, int]
    multipliers: tuple[float, float]
    residuals: tuple[float, float]
    gap: float
    X: np.ndarray
    Z: np.ndarray
    tolerances: dict[str, float]
    property_details: dict[str, Any] = field(default_factory=dict)
    eig_X: np.ndarray | None = None
    eig_Z: np.ndarray | None = None
    solver: str = "CLARABEL"
    sdp_status: str = ""
    message: str = ""

    @property
    def y0(self) -> float:
        """The solver's ``val(SD)`` (same as :attr:`dual_value`)."""
        return self.dual_value

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python (JSON-able) view of the result."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        return _plain(d)


def _sdp_problem(n: int, solver: str):
    key = (n, solver)
    with _LOCK:
        entry = _SDP_CACHE.get(key)
        if entry is None:
            import cvxpy as cp  # seconds to import: loaded on the first SDP/SOCP

            N = n + 1
            X = cp.Variable((N, N), symmetric=True)
            P0 = cp.Parameter((N, N), symmetric=True)
            P1 = cp.Parameter((N, N), symmetric=True)
            P2 = cp.Parameter((N, N), symmetric=True)
            cons = [cp.trace(P1 @ X) <= 0, cp.trace(P2 @ X) <= 0, X[0, 0] == 1, X >> 0]
            prob = cp.Problem(cp.Minimize(cp.trace(P0 @ X)), cons)
            entry = (prob, X, (P0, P1, P2), cons, threading.Lock())
            _SDP_CACHE[key] = entry
    return entry


def _solve_sp(M0n: np.ndarray, M1n: np.ndarray, M2n: np.ndarray, solver: str):
    """Solve (SP) for normalised data; return X^, (y0, y1, y2), status, value."""
    import cvxpy as cp

    n = M0n.shape[0] - 1
    prob, X, (P0, P1, P2), cons, lock = _sdp_problem(n, solver)
    with lock:  # the cached problem is shared: one solve at a time
        P0.value, P1.value, P2.value = M0n, M1n, M2n
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # inaccurate solutions are judged by the verification below
                prob.solve(solver=solver, warm_start=False, **_SOLVER_OPTIONS[solver])  # no state across calls
        except cp.error.SolverError as exc:  # pragma: no cover - solver crash
            raise SolverError(f"SDP relaxation (SP): {solver} failed: {str(exc).splitlines()[0]}") from None
        status = prob.status
        if status not in ("optimal", "optimal_inaccurate") or X.value is None:
            raise SolverError(
                f"SDP relaxation (SP) is {status} (solver {solver}); check feasibility/boundedness of (QP0)")
        Xv = 0.5 * (X.value + X.value.T)
        y1 = _dual(cons[0])
        y2 = _dual(cons[1])
        # cvxpy's equality dual nu enters the Lagrangian as + nu (X00 - 1); (SD) has -y0 (X00 - 1)
        y0 = -_dual(cons[2])
        Zsolver = cons[3].dual_value
        Zsolver = None if Zsolver is None else 0.5 * (np.asarray(Zsolver) + np.asarray(Zsolver).T)
        value = float(prob.value)
    return Xv, (y0, y1, y2), status, value, Zsolver


def solve_qc2qp(
    Q0,
    b0,
    Q1,
    b1,
    c1,
    Q2,
    b2,
    c2,
    *,
    solver: str = "CLARABEL",
    rank_tol: float | None = None,
    mult_tol: float | None = None,
    sign_tol: float | None = None,
    feas_tol: float | None = None,
    gap_tol: float | None = None,
    psd_tol: float | None = None,
    n_starts: int = 8,
    seed: int = 0,
) -> QC2QPResult:
    """Solve (QP0) by the SDP relaxation (SP) / dual (SD) and Theorem 3.2.

    Parameters
    ----------
    Q0, b0 : objective ``q0(z) = z^T Q0 z + 2 b0^T z`` (Q0 symmetric (n, n), b0 (n,)).
    Q1, b1, c1, Q2, b2, c2 : constraints ``qi(z) = z^T Qi z + 2 bi^T z + ci <= 0``.
    solver : "CLARABEL" (default) or "SCS" for (SP).
    rank_tol, mult_tol, sign_tol, feas_tol, gap_tol, psd_tol : tolerances (module
        docstring); ``None`` takes :data:`DEFAULT_TOLERANCES` of the solver.
    n_starts : number of random IPOPT starts of the fallback (in addition to the
        starts built from the rank-2 factors of X^).
    seed : seed of the deterministic random starts.

    Returns
    -------
    QC2QPResult

    Raises
    ------
    ConfigError : bad shapes, non-symmetric matrices, non-finite data, bad options.
    SolverError : (SP) infeasible/unbounded or the solver failed, (SD) solution not
        dual feasible, or no feasible point could be produced.

    Notes
    -----
    Slater's condition for (QP0) (3.2) and for (SD) (3.3)-(3.4) is assumed as in
    Theorem 3.2; it is not checked (it holds e.g. when one constraint is an
    ellipsoid with non-empty interior, Prop. 2.1 of [15]).
    """
    solver = _check_solver(solver)
    tol = dict(DEFAULT_TOLERANCES[solver])
    for k, v in dict(rank_tol=rank_tol, mult_tol=mult_tol, sign_tol=sign_tol, feas_tol=feas_tol,
                     gap_tol=gap_tol, psd_tol=psd_tol).items():
        if v is not None:
            tol[k] = positive_scalar(v, k)
    if int(n_starts) < 0:
        raise ConfigError("n_starts: must be >= 0")
    with np.errstate(over="ignore", invalid="ignore"):
        orig = QC2QPData(*_validate_qc2qp(Q0, b0, Q1, b1, c1, Q2, b2, c2))
    for i, names in enumerate(("Q0, b0", "Q1, b1, c1", "Q2, b2, c2")):
        if not (math.isfinite(orig.sig[i]) and np.all(np.isfinite(orig.Mn[i]))):
            raise ConfigError(f"{names}: entries too large (the norm of the homogenised matrix overflows)")
    check_work(orig.n)
    # solve and verify in the normal frame (frame.py): the same problem at unit size, its feasible set in the
    # unit ball; everything is mapped back exactly at the end
    with np.errstate(over="ignore", invalid="ignore"):
        frame = normal_frame(orig.Q, orig.b, orig.c)
    if not all(np.all(np.isfinite(M)) for M in frame.Q + frame.b) or not np.all(np.isfinite(frame.c)):
        raise ConfigError("Q0, b0, Q1, b1, c1, Q2, b2, c2: the data overflow in the normal frame")
    data = QC2QPData(frame.Q[0], frame.b[0], frame.Q[1], frame.b[1], frame.c[1], frame.Q[2], frame.b[2],
                     frame.c[2])
    n = data.n
    M0n, M1n, M2n = data.Mn
    s0 = data.sig[0]

    if n > SDP_BARRIER_MIN_N:
        Xh, (y0n, y1n, y2n), status, spval, Zsolver = solve_sd_large(M0n, M1n, M2n)
        status, solver_used = status.split("/")
    else:
        Xh, (y0n, y1n, y2n), status, spval, Zsolver = _solve_sp(M0n, M1n, M2n, solver)
        solver_used = solver
    # (SD): multipliers must be >= 0, Z^ PSD
    if min(y1n, y2n) < -max(tol["psd_tol"], 1e-6):
        raise SolverError(f"dual (SD) solution has a negative multiplier ({y1n:.3g}, {y2n:.3g})")
    y1n, y2n = max(y1n, 0.0), max(y2n, 0.0)
    I00 = np.zeros((n + 1, n + 1))
    I00[0, 0] = 1.0
    Zn = M0n - y0n * I00 + y1n * M1n + y2n * M2n
    wZ = np.linalg.eigvalsh(Zn)[::-1]
    wX = np.linalg.eigvalsh(Xh)[::-1]
    if wZ[-1] < -tol["psd_tol"] * max(1.0, float(wZ[0])):
        raise SolverError(f"dual slack Z of (SD) is not PSD (min eigenvalue {wZ[-1]:.3g})")

    mult = (s0 * y1n / data.sig[1], s0 * y2n / data.sig[2])
    x_h, case, det = recover_rank_one(
        Xh, Zn, (y1n, y2n), M1n, M2n,
        rank_tol=tol["rank_tol"], mult_tol=tol["mult_tol"], sign_tol=tol["sign_tol"],
    )
    pip = bool(det.get("property_i_plus", False))
    det["dual_min_eig"] = float(wZ[-1])
    det["proof_case"] = int(case)
    # sign-convention check: Z^ built from (y0, y1, y2) equals the solver's PSD-cone dual
    det["dual_slack_mismatch"] = None if Zsolver is None else float(np.linalg.norm(Zn - Zsolver))
    det["sdp_dual_value_difference"] = float(spval - y0n)
    det["frame"] = frame.to_dict()
    det["sd_multipliers"] = mult
    det["sdp_solver"] = solver_used
    ranks = (int(det["rank_X"]), int(det["rank_Z"]))
    active = tuple(bool(a) for a in det["active"])
    det["dual_function_bound"] = frame.value(dual_function(data, mult))
    det["solver_dual_value"] = frame.value(s0 * y0n)

    def verify(z: np.ndarray):
        """The independent verifier (verify.py) with the (SD) multipliers and those of the KKT system at z."""
        return verify_certificate(data.Q, data.b, data.c, z, [mult, *_kkt_multipliers(data, z)],
                                  bounded=frame.bounded, eps=tol["gap_tol"], feas_tol=tol["feas_tol"])

    message = ""
    cands = det.pop("candidates", [])
    if x_h is not None and np.all(np.isfinite(x_h)):
        best = None
        for xc in cands or [x_h / x_h[0]]:
            z = data.polish(xc[1:], active)
            z = data.kkt_polish(z, mult, active, tol["feas_tol"])
            cert = verify(z)
            if cert.certified and (best is None or cert.value < best[1].value):
                best = (z, cert)
        det["n_candidates"] = len(cands)
        if best is not None:
            return _make_result(frame, data, best[0], best[1], spval, y0n, pip, "rank_one", case, ranks, Xh, Zn,
                                tol, det, wX, wZ, solver, status, "")
        message = f"case {case} recovery failed verification; "
    elif not pip:
        message = f"no rank-one recovery (case {case}); "

    # ---------------- fallback: IPOPT multi-start
    starts: list[np.ndarray] = []
    if x_h is not None and np.all(np.isfinite(x_h)):
        starts.append(x_h[1:] / x_h[0])
    w, U = _eig_desc(Xh)
    r = max(1, min(ranks[0], n + 1))
    V = U[:, :max(r, 2)] * np.sqrt(np.maximum(w[:max(r, 2)], 0.0))
    try:
        P = rank_one_decomposition(Xh, M1n - float(np.sum(M1n * Xh)) * I00, rank_tol=tol["rank_tol"])
    except Exception:  # pragma: no cover
        P = V
    for mat in (V, P):
        for k in range(mat.shape[1]):
            v = mat[:, k]
            if abs(v[0]) > 1e-8 * np.linalg.norm(v):
                starts.append(v[1:] / v[0])
    starts.append(Xh[1:, 0].copy())
    starts.append(np.zeros(n))
    starts += _randomised_starts(data, Xh, int(n_starts), seed)
    z_best, _ = _nlp_multistart(data, starts, tol["feas_tol"])
    if z_best is None:
        raise SolverError("QC2QP: IPOPT found no feasible point from any start")
    cert = verify(z_best)
    message += "Property I+ holds (positive duality gap); " if pip else ""
    message += "IPOPT multi-start result " + ("certified by the verifier" if cert.certified
                                              else f"not certified (local): {cert.reason}")
    return _make_result(frame, data, z_best, cert, spval, y0n, pip, "nlp_fallback", 0, ranks, Xh, Zn, tol,
                        det, wX, wZ, solver, status, message)


def _kkt_multipliers(data: QC2QPData, z: np.ndarray) -> list[tuple[float, float]]:
    """Nonnegative least-squares multipliers of ``grad q0 + y1 grad q1 + y2 grad q2 = 0`` at ``z``, over the
    constraints that are (nearly) active there; an extra candidate for the verifier (it checks any)."""
    act = [i for i in (1, 2) if data.q(i, z) >= -1e-6 * (1.0 + float(z @ z))]
    if not act:
        return [(0.0, 0.0)]
    from scipy.optimize import nnls

    G = np.column_stack([data.grad(i, z) for i in act])
    try:
        y, _ = nnls(G, -data.grad(0, z))
    except (ValueError, RuntimeError):  # pragma: no cover
        return []
    out = [0.0, 0.0]
    for k, i in enumerate(act):
        out[i - 1] = float(y[k])
    return [tuple(out)]


def _make_result(frame, data, z, cert, spval, y0n, pip, method, case, ranks, X, Z, tol, det, wX, wZ,
                 solver, status, message) -> QC2QPResult:
    """The result in the original units: the point ``centre + L w``, values ``offset + scale v``."""
    det["verification"] = cert.to_dict()
    tol = dict(tol, verify_eps=cert.tolerances.get("eps"), verify_feas_tol=cert.tolerances.get("feas_tol"))
    res_n = (data.q(1, z), data.q(2, z))
    mult = frame.multipliers(cert.multipliers if cert.certified else det["sd_multipliers"])
    return QC2QPResult(
        x=frame.to_original(z),
        value=frame.value(data.q(0, z)),
        sdp_value=frame.value(data.sig[0] * spval),
        dual_value=frame.value(data.sig[0] * y0n),
        strong_duality=bool(cert.certified),
        property_i_plus=bool(pip),
        method=method,
        case=int(case),
        ranks=(int(ranks[0]), int(ranks[1])),
        multipliers=mult,
        residuals=(frame.con_scales[0] * res_n[0], frame.con_scales[1] * res_n[1]),
        gap=float(frame.scale * cert.gap) if cert.certified else
        float(frame.value(data.q(0, z)) - det["dual_function_bound"]),
        X=np.asarray(X),
        Z=np.asarray(Z),
        tolerances=tol,
        property_details=det,
        eig_X=np.asarray(wX),
        eig_Z=np.asarray(wZ),
        solver=solver,
        sdp_status=status,
        message=message,
    )
