"""The fallback for (QP0) when Property I+ holds (a positive duality gap) or the recovery cannot be
verified: IPOPT (CasADi ``nlpsol``) from several starts built from the SDP solution (its rank-one
pieces, a Gaussian randomisation).  A fallback point is reported as certified only if the exact dual
bound matches it (checked by the caller, :func:`twostage.qc2qp.relaxation.solve_qc2qp`).
"""
from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from twostage.qc2qp.problem import _LOCK, QC2QPData

__all__: list[str] = []

_NLP_CACHE: dict[int, Any] = {}


def _nlp_solver(n: int):
    with _LOCK:
        S = _NLP_CACHE.get(n)
        if S is None:
            z = ca.SX.sym("z", n)
            npar = 3 * n * n + 3 * n + 2
            p = ca.SX.sym("p", npar)
            k = 0

            def take(m):
                nonlocal k
                out = p[k:k + m]
                k += m
                return out

            Q0 = ca.reshape(take(n * n), n, n)
            b0 = take(n)
            Q1 = ca.reshape(take(n * n), n, n)
            b1 = take(n)
            c1 = take(1)
            Q2 = ca.reshape(take(n * n), n, n)
            b2 = take(n)
            c2 = take(1)
            f = ca.dot(z, ca.mtimes(Q0, z)) + 2 * ca.dot(b0, z)
            g = ca.vertcat(
                ca.dot(z, ca.mtimes(Q1, z)) + 2 * ca.dot(b1, z) + c1,
                ca.dot(z, ca.mtimes(Q2, z)) + 2 * ca.dot(b2, z) + c2,
            )
            opts = {
                "ipopt.print_level": 0,
                "print_time": False,
                "ipopt.sb": "yes",
                "ipopt.tol": 1e-12,
                "ipopt.constr_viol_tol": 1e-12,
                "ipopt.max_iter": 500,
            }
            S = ca.nlpsol("qc2qp_nlp", "ipopt", {"x": z, "p": p, "f": f, "g": g}, opts)
            _NLP_CACHE[n] = S
    return S


def _randomised_starts(data: QC2QPData, Xh: np.ndarray, k: int, seed: int, n_samples: int = 256) -> list[np.ndarray]:
    """Gaussian randomisation of the SDP solution: z ~ N(mu, Sigma) with
    ``X^ = [[1, mu^T], [mu, Sigma + mu mu^T]]``, so ``E[qi(z)] = M(qi) . X^ <= 0``.
    Returns the ``k`` samples that are best (feasible with lowest q0 first, then least
    violating); a deterministic function of ``seed``."""
    if k <= 0:
        return []
    n = data.n
    mu = Xh[1:, 0]
    Sig = 0.5 * (Xh[1:, 1:] + Xh[1:, 1:].T) - np.outer(mu, mu)
    w, U = np.linalg.eigh(Sig)
    Lf = U * np.sqrt(np.maximum(w, 0.0))
    rng = np.random.default_rng(seed)
    Zs = mu + rng.standard_normal((n_samples, n)) @ Lf.T
    if np.max(w) <= 1e-12 * max(1.0, float(mu @ mu)):
        Zs = mu + 0.1 * (1 + np.linalg.norm(mu)) * rng.standard_normal((n_samples, n))
    viol = np.zeros(n_samples)
    for i in (1, 2):
        qi = np.einsum("ki,ij,kj->k", Zs, data.Q[i], Zs) + 2 * Zs @ data.b[i] + data.c[i]
        viol = np.maximum(viol, qi / data.sig[i])
    f0 = np.einsum("ki,ij,kj->k", Zs, data.Q[0], Zs) + 2 * Zs @ data.b[0]
    feas = viol <= 0
    order = list(np.flatnonzero(feas)[np.argsort(f0[feas])]) + list(np.flatnonzero(~feas)[np.argsort(viol[~feas])])
    half = max(1, k // 2)
    pick = order[:half]
    infeas = [i for i in order if not feas[i]]
    pick += [i for i in infeas[: k - len(pick)] if i not in pick]
    pick += [i for i in order if i not in pick][: max(0, k - len(pick))]
    return [Zs[i].copy() for i in pick[:k]]


def _nlp_multistart(data: QC2QPData, starts: list[np.ndarray], feas_tol: float):
    """IPOPT from every start; the best feasible (after polishing) point and its value."""
    n = data.n
    S = _nlp_solver(n)
    Qn = [data.Q[i] / data.sig[i] for i in range(3)]
    bn = [data.b[i] / data.sig[i] for i in range(3)]
    cn = [data.c[i] / data.sig[i] for i in range(3)]
    p = np.concatenate([Qn[0].ravel(order="F"), bn[0], Qn[1].ravel(order="F"), bn[1], [cn[1]],
                        Qn[2].ravel(order="F"), bn[2], [cn[2]]])
    best, fbest = None, np.inf
    for z0 in starts:
        if not np.all(np.isfinite(z0)):
            continue
        try:
            sol = S(x0=z0, p=p, lbg=-np.inf, ubg=0.0)
        except RuntimeError:  # pragma: no cover
            continue
        z = np.asarray(sol["x"]).reshape(-1)
        if not np.all(np.isfinite(z)):
            continue
        z = data.polish(z, (data.q(1, z) > -1e-9 * data.scale(1, z), data.q(2, z) > -1e-9 * data.scale(2, z)))
        if not data.feasible(z, feas_tol):
            continue
        f = data.q(0, z)
        if f < fbest:
            best, fbest = z, f
    return best, fbest
