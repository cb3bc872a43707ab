"""The batched interior-point method behind :class:`~twostage.denied.fast_pmpc.FastPMPCSolver`.

One problem of the batch is the reduced (P-MPC(Ns)) of :mod:`twostage.denied.fast_pmpc` in
``z = [u (n), v (p), w (q n), r_N (n)]``::

    min  f0 + gf^T z + 1/2 z^T Hf z
    s.t. G(z) >= 0:   (5.41)  (c + V_k)^T L v / |v| - c1                      k < mo
                      (5.44)  (rho^2 - c2 - |c + V_k|^2) / (2 rho)              k < mo
                      (5.24)  (c3 - |L^T (r_N,p + Vi_k)|^2) / (2 d2)            k < mi
                      (W)     g_w - G_w w_b                                     b < q
    with c = Ca + CY u  (the position of the switching state).

Per problem: ``Hf, gf, f0, CY, Ca, Vo`` (the horizon and the state); shared by the batch: ``L``
(``D_p = L L^T``), ``D_p``, the PSTS vertices ``Vi``, ``(G_w, g_w)``, ``d2``, ``rho`` and the
back-off constants ``c1, c2, c3``.

The method (identical in both backends): slacks ``t`` and multipliers ``lam``; Newton on the
perturbed KKT conditions condensed to ``(W + J^T diag(lam/t) J) dz = rhs`` with ``W`` the Hessian of
the Lagrangian (plus a radial term and a small proximal term for ``v``, which enters through its
direction only and is normalised after every step); the condensed matrix is Jacobi-scaled and
factorised by Cholesky, shifted when the factorisation fails; Mehrotra predictor-corrector with the
complementarity target falling at most superlinearly (``mu^1.5``) and not below ``tol / 10``;
fraction to the boundary ``tau``; backtracking on the exact-penalty barrier merit
``f - mu sum log t + nu |G - t|_1``, a step also being taken when it reduces the KKT error by 10 %
(near the solution the merit alone rejects Newton steps, the Maratos effect).  Converged: the dual
residual relative to ``1 + |grad f|`` below ``dual_tol``, the primal residual and the mean
complementarity below ``tol``; after ``max_iter`` a point within ``acceptable`` times these is taken.

Backends: ``"c"`` - :mod:`twostage.denied.fast_kernel` (the kernel compiled once per machine with the
system C compiler, called through ``ctypes``, every array shape-checked; a compile error is a warning with
the compiler's first error line); every problem runs its own loop in C.  ``"numpy"`` - the same method on the whole batch with numpy's batched
linear algebra (the reference, and the fallback when there is no compiler).  ``"auto"``: C when it
builds.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twostage.denied import fast_kernel
from twostage.denied.fast_kernel import (KERNEL_FLAGS, KERNEL_SOURCE, KernelWarning, compiled_available,  # noqa: F401
                                         kernel_status)
from twostage.errors import ConfigError

__all__ = ["IPM_DEFAULTS", "IPMBatch", "IPMResult", "options", "solve_batch", "compiled_available", "kernel_status",
           "KERNEL_SOURCE", "KERNEL_FLAGS", "KernelWarning"]

#: Options of the interior-point method.
IPM_DEFAULTS = {
    "max_iter": 30,          # iterations before a problem is given up (handed to IPOPT by the caller)
    "tol": 1e-9,             # primal residual (distance units) and mean complementarity
    "dual_tol": 1e-8,        # dual residual relative to 1 + |grad f| (its floor is the conditioning)
    "acceptable": 100.0,     # after max_iter a point within this factor of every tolerance is taken
    "tau": 0.995,            # fraction to the boundary
    "warm_push": 1e-6,       # slack and multiplier push of a warm start
    "primal_push": 1e-6,     # slack push of a start with a primal point only ...
    "primal_lam": 1.0,       # ... and its multipliers
    "backtracks": 8,         # halvings of the step on the merit function
    "v_prox": 1e-3,          # proximal term of the direction v (it is free when no (5.41) row is active)
}
_OPTION_ORDER = ("tol", "dual_tol", "acceptable", "tau", "warm_push", "primal_push", "primal_lam", "backtracks",
                 "v_prox", "max_iter")


@dataclass
class IPMBatch:
    """The data of ``B`` problems (see the module docstring); per-problem arrays lead with ``B``."""

    n: int
    p: int
    q: int
    L: np.ndarray
    D_p: np.ndarray
    Vi: np.ndarray
    Gw: np.ndarray
    gw: np.ndarray
    d2: float
    rho: float
    c1: float
    c2: float
    c3: float
    Hf: np.ndarray
    gf: np.ndarray
    f0: np.ndarray
    CY: np.ndarray
    Ca: np.ndarray
    Vo: np.ndarray

    @property
    def nz(self) -> int:
        return 2 * self.n + self.p + self.q * self.n

    @property
    def mo(self) -> int:
        return self.Vo.shape[1]

    @property
    def m(self) -> int:
        return 2 * self.mo + len(self.Vi) + self.q * len(self.gw)

    @property
    def B(self) -> int:
        return self.Hf.shape[0]

    def subset(self, idx) -> "IPMBatch":
        return IPMBatch(self.n, self.p, self.q, self.L, self.D_p, self.Vi, self.Gw, self.gw, self.d2, self.rho,
                        self.c1, self.c2, self.c3, self.Hf[idx], self.gf[idx], self.f0[idx], self.CY[idx],
                        self.Ca[idx], self.Vo[idx])


@dataclass
class IPMResult:
    """``z, lam, t`` (B, ..) after the run, the normalised KKT ``error`` (<= 1: converged) and the
    ``iterations`` per problem; ``converged`` = ``error <= acceptable`` and finite."""

    z: np.ndarray
    lam: np.ndarray
    t: np.ndarray
    error: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    backend: str


def options(overrides: dict | None) -> dict:
    """:data:`IPM_DEFAULTS` with ``overrides``.

    Parameters
    ----------
    overrides : dict or None

    Returns
    -------
    dict

    Raises
    ------
    twostage.ConfigError
        An unknown option (one line naming ``ipm_options``).
    """
    unknown = set(overrides or {}) - set(IPM_DEFAULTS)
    if unknown:
        raise ConfigError(f"ipm_options: unknown option(s) {', '.join(sorted(unknown))}")
    return dict(IPM_DEFAULTS, **(overrides or {}))


def solve_batch(data: IPMBatch, z: np.ndarray, lam: np.ndarray, t: np.ndarray, opts: dict, *,
                backend: str = "auto", trace: list | None = None) -> IPMResult:
    """Run the interior-point method on every problem of ``data``.

    Parameters
    ----------
    data : IPMBatch
        The problems.
    z : (B, nz) array
        Primal starts (``v`` need not be normalised).
    lam, t : (B, m) arrays
        Multipliers and slacks of a warm start; a row with a non-finite entry starts from ``z`` alone.
    opts : dict
        :func:`options`.
    backend : {"auto", "c", "numpy"}
        See the module docstring (``"c"`` without a compiler falls back to numpy).
    trace : list, optional
        (numpy backend) receives the error of every iteration.

    Returns
    -------
    IPMResult
    """
    if backend not in ("auto", "c", "numpy"):
        raise ConfigError(f"backend: must be 'auto', 'c' or 'numpy', got {backend!r}")
    if backend != "numpy" and trace is None:
        out = fast_kernel.solve_c(data, z, lam, t, [float(opts[k]) for k in _OPTION_ORDER])
        if out is not None:
            z, lam, t, iters, err = out
            conv = (err <= opts["acceptable"]) & np.all(np.isfinite(z), axis=1)
            return IPMResult(z, lam, t, err, iters, conv, "c")
    return _solve_numpy(data, z, lam, t, opts, trace)


# ============================================================================ numpy backend
def _views(data: IPMBatch):
    n, p, q = data.n, data.p, data.q
    iu, iv = slice(0, n), slice(n, n + p)
    iw, ir = slice(n + p, n + p + q * n), slice(n + p + q * n, 2 * n + p + q * n)
    return iu, iv, iw, ir


def _constraints(data: IPMBatch, z: np.ndarray):
    """``G (B, m)``, ``J (B, m, nz)`` and the pieces of the Hessian."""
    n, p, q = data.n, data.p, data.q
    iu, iv, iw, ir = _views(data)
    mo, mi, mw = data.mo, len(data.Vi), len(data.gw)
    B, nz, m = z.shape[0], data.nz, data.m
    u, v = z[:, iu], z[:, iv]
    c = data.Ca + (data.CY @ u[:, :, None])[:, :, 0]
    nv = np.sqrt((v * v).sum(axis=1))
    us = v / nv[:, None]
    P = c[:, None, :] + data.Vo                               # (B, mo, p) PSSS vertex positions
    Y1 = P @ data.L                                           # rows (c + V_k)^T L
    g1 = (Y1 @ us[:, :, None])[:, :, 0]
    Lu = us @ data.L.T                                        # (L us)^T
    J = np.zeros((B, m, nz))
    J[:, :mo, iu] = Lu[:, None, :] @ data.CY
    J[:, :mo, iv] = (Y1 - g1[:, :, None] * us[:, None, :]) / nv[:, None, None]
    rho = data.rho
    G2 = (rho * rho - data.c2 - (P * P).sum(axis=2)) / (2 * rho)
    J[:, mo:2 * mo, iu] = -(P @ data.CY) / rho
    Q = z[:, None, ir][:, :, :p] + data.Vi                    # (B, mi, p) PSTS vertex positions
    QL = Q @ data.L
    G3 = (data.c3 - (QL * QL).sum(axis=2)) / (2 * data.d2)
    i3, r0 = 2 * mo, ir.start
    J[:, i3:i3 + mi, r0:r0 + p] = -(Q @ data.D_p) / data.d2
    G4 = np.tile(data.gw, q) - (z[:, iw].reshape(B, q, n) @ data.Gw.T).reshape(B, -1)
    for b in range(q):
        J[:, i3 + mi + b * mw:i3 + mi + (b + 1) * mw, n + p + b * n:n + p + (b + 1) * n] = -data.Gw
    return np.concatenate([g1 - data.c1, G2, G3, G4], axis=1), J, (Y1, us, nv)


def _hessian(data: IPMBatch, lam: np.ndarray, parts, v_prox: float) -> np.ndarray:
    """``Hf - sum_i lam_i hess G_i`` plus the radial and proximal terms of ``v``."""
    Y1, us, nv = parts
    p, mo, mi = data.p, data.mo, len(data.Vi)
    iu, iv, iw, ir = _views(data)
    W = data.Hf.copy()
    l1 = lam[:, :mo]
    l2 = lam[:, mo:2 * mo].sum(axis=1)
    l3 = lam[:, 2 * mo:2 * mo + mi].sum(axis=1)
    CYT = np.transpose(data.CY, (0, 2, 1))
    W[:, iu, iu] += (l2 / data.rho)[:, None, None] * (CYT @ data.CY)              # (5.44)
    r0 = ir.start
    W[:, r0:r0 + p, r0:r0 + p] += (l3 / data.d2)[:, None, None] * data.D_p       # (5.24)
    s1 = l1.sum(axis=1)                                                          # (5.41)
    uu = us[:, :, None] * us[:, None, :]
    Pv = np.eye(p) - uu
    cross = (CYT @ (data.L @ Pv)) * (-s1 / nv)[:, None, None]
    W[:, iu, iv] += cross
    W[:, iv, iu] += np.transpose(cross, (0, 2, 1))
    ybar = (l1[:, None, :] @ Y1)[:, 0, :]
    yu = (ybar * us).sum(axis=1)
    yuT = ybar[:, :, None] * us[:, None, :]
    hvv = -(yuT + np.transpose(yuT, (0, 2, 1))) + yu[:, None, None] * (3 * uu - np.eye(p))
    W[:, iv, iv] -= hvv / (nv * nv)[:, None, None]
    W[:, iv, iv] += (1.0 + np.abs(s1))[:, None, None] * uu + v_prox * Pv
    return W


def _error(data: IPMBatch, opts: dict, grad, rd, rp, t, lam) -> np.ndarray:
    err_d = np.abs(rd).max(axis=1) / (1.0 + np.abs(grad).max(axis=1))
    err_pc = np.maximum(np.abs(rp).max(axis=1), (t * lam).sum(axis=1) / data.m)
    return np.maximum(err_d / opts["dual_tol"], err_pc / opts["tol"])


def _gradient(data: IPMBatch, z):
    return data.gf + (data.Hf @ z[:, :, None])[:, :, 0]


def _merit(data: IPMBatch, z, t, G, mu, nu):
    f = data.f0 + (data.gf * z).sum(axis=1) + 0.5 * (z * (data.Hf @ z[:, :, None])[:, :, 0]).sum(axis=1)
    return f - mu * np.log(t).sum(axis=1) + nu * np.abs(G - t).sum(axis=1)


def _normalise_v(z, iv):
    v = z[:, iv]
    z[:, iv] = v / np.sqrt((v * v).sum(axis=1))[:, None]


def _solve_numpy(data: IPMBatch, z, lam, t, opts: dict, trace: list | None) -> IPMResult:
    tol, tau = opts["tol"], opts["tau"]
    B, m, nz = z.shape[0], data.m, data.nz
    iu, iv, iw, ir = _views(data)
    z = np.array(z, float)
    _normalise_v(z, iv)
    G, J, parts = _constraints(data, z)
    cold = ~np.all(np.isfinite(lam), axis=1) | ~np.all(np.isfinite(t), axis=1)
    t = np.where(cold[:, None], np.maximum(G, opts["primal_push"]), np.maximum(G, opts["warm_push"]))
    lam = np.where(cold[:, None], opts["primal_lam"], np.maximum(lam, opts["warm_push"]))
    done = np.zeros(B, bool)
    iters = np.zeros(B, int)
    eye = np.eye(nz)
    max_iter, backtracks = int(opts["max_iter"]), int(opts["backtracks"])
    for it in range(max_iter + 1):
        grad = _gradient(data, z)
        JT = np.transpose(J, (0, 2, 1))
        rd = grad - (JT @ lam[:, :, None])[:, :, 0]
        rp = G - t
        err = _error(data, opts, grad, rd, rp, t, lam)
        err[~(np.all(np.isfinite(z), axis=1) & np.all(np.isfinite(lam), axis=1))] = np.inf
        done |= (err <= 1.0) | ~np.isfinite(err)
        if trace is not None:
            trace.append(err.copy())
        if done.all() or it == max_iter:
            break
        act = np.flatnonzero(~done)
        iters[act] += 1
        sb = data.subset(act) if len(act) < B else data
        za, ta, la, Ga, Ja, JTa = z[act], t[act], lam[act], G[act], J[act], JT[act]
        rda, rpa = rd[act], rp[act]
        mua = (ta * la).sum(axis=1) / m
        Sig = la / ta
        K = _hessian(sb, la, tuple(a[act] for a in parts), opts["v_prox"]) + JTa @ (Sig[:, :, None] * Ja)
        Kinv = _inverse_pd(K, eye)
        base = -rda - (JTa @ (Sig * rpa)[:, :, None])[:, :, 0]

        def direction(rc):
            dz = (Kinv @ (base - (JTa @ (rc / ta)[:, :, None])[:, :, 0])[:, :, None])[:, :, 0]
            dt = (Ja @ dz[:, :, None])[:, :, 0] + rpa
            return dz, dt, -rc / ta - Sig * dt

        dz, dt, dl = direction(ta * la)                                   # predictor
        ap = _step_to_boundary(ta, dt, 1.0)
        ad = _step_to_boundary(la, dl, 1.0)
        mu_aff = ((ta + ap[:, None] * dt) * (la + ad[:, None] * dl)).sum(axis=1) / m
        sigma = np.clip((mu_aff / np.maximum(mua, 1e-300)) ** 3, 0.0, 1.0)
        mu_t = np.maximum(np.maximum(sigma * mua, np.minimum(0.2 * mua, mua ** 1.5)), 0.1 * tol)
        dz, dt, dl = direction(ta * la + dt * dl - mu_t[:, None])         # corrector
        ap = _step_to_boundary(ta, dt, tau)
        ad = _step_to_boundary(la, dl, tau)
        nu = 2.0 * np.maximum(1.0, np.abs(la + ad[:, None] * dl).max(axis=1))
        phi0 = _merit(sb, za, ta, Ga, mu_t, nu)
        dphi = (grad[act] * dz).sum(axis=1) - mu_t * (dt / ta).sum(axis=1) - nu * np.abs(rpa).sum(axis=1)
        err_a = err[act]
        alpha = ap.copy()
        for k in range(backtracks + 1):
            zn = za + alpha[:, None] * dz
            _normalise_v(zn, iv)
            tn = ta + alpha[:, None] * dt
            ln = la + (ad * alpha / np.maximum(ap, 1e-300))[:, None] * dl
            Gn, Jn, partsn = _constraints(sb, zn)
            phin = _merit(sb, zn, tn, Gn, mu_t, nu)
            ok = (phin <= phi0 + 1e-4 * alpha * np.minimum(dphi, 0.0) + 1e-13 * (1.0 + np.abs(phi0)))
            ok |= ~np.isfinite(phi0)
            grad_n = _gradient(sb, zn)
            rd_n = grad_n - (np.transpose(Jn, (0, 2, 1)) @ ln[:, :, None])[:, :, 0]
            ok |= _error(sb, opts, grad_n, rd_n, Gn - tn, tn, ln) <= 0.9 * err_a
            ok &= np.all(np.isfinite(zn), axis=1)
            if ok.all() or k == backtracks:
                break
            alpha = np.where(ok, alpha, 0.5 * alpha)
        z[act], t[act], lam[act] = zn, tn, ln
        G[act], J[act] = Gn, Jn
        for a, b in zip(parts, partsn):
            a[act] = b
    conv = (err <= opts["acceptable"]) & np.all(np.isfinite(z), axis=1)
    return IPMResult(z, lam, t, err, iters, conv, "numpy")


def _inverse_pd(K: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """Inverses of the symmetric ``K`` (B, n, n) through their Jacobi-scaled matrices; a scaled matrix
    whose Cholesky factorisation fails is shifted (``1e-10``, ``1e-9``, ...) until it succeeds."""
    d = 1.0 / np.sqrt(np.maximum(np.abs(np.einsum("bii->bi", K)), 1e-300))
    Ks = K * d[:, :, None] * d[:, None, :]
    try:
        np.linalg.cholesky(Ks)
    except np.linalg.LinAlgError:
        for b in range(Ks.shape[0]):
            shift = 0.0
            for _ in range(40):
                try:
                    np.linalg.cholesky(Ks[b] + shift * eye)
                    break
                except np.linalg.LinAlgError:
                    shift = 1e-10 if shift == 0.0 else 10.0 * shift
            Ks[b] += shift * eye
    return np.linalg.inv(Ks) * d[:, :, None] * d[:, None, :]


def _step_to_boundary(x: np.ndarray, dx: np.ndarray, tau: float) -> np.ndarray:
    """Largest ``a <= 1`` per row with ``x + a dx >= (1 - tau) x``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(dx < 0, -tau * x / dx, np.inf)
    return np.minimum(1.0, ratio.min(axis=1))
